//! The per-frame logic of one communicating vehicle, free of Zenoh so that the agent process
//! ([`crate::node`]) and the coordinator's in-process reference run execute exactly the same
//! code: observation → forecast → maps; a peer's query → reply; the replies → ranking.
//!
//! Determinism: fusion sums in a fixed order (own map first, then the peers by ascending id),
//! so the ranking does not depend on the order replies arrived in.
//!
//! The exchange's rules (who answers, what arrives, how replies are taken in and fused) are
//! `mate_exchange`'s; this module holds a vehicle's state and calls them, as the evaluation
//! does. Transport (latency, timeouts, Zenoh) is the node's: it stamps a plan's latency.
//!
//! A vehicle told to lie ([`Vehicle::set_lies`], [`mate_exchange::lie`]) still plans honestly;
//! only its replies to other egos are lies, made from its honest reply before it is encoded.

use crate::forecaster::{Forecaster, ForecasterError};
use mate_exchange::delivery::{self, Delivery, SendQueue};
use mate_exchange::lie::{self, FirstReplies, LieKey, LieMode, Lies};
use mate_exchange::receipt::{self, Asked};
use mate_exchange::{FusionSpec, Receipt, Received};
use mate_planner::Forecast;
use mate_planner::distance::DistanceTransform;
use mate_planner::route::Route;
use mate_planner::sampling::sample_reply;
use mate_planner::{
    Dictionary, DictionaryId, DictionarySet, Maps, Occupancy, PlannerConfig, PoseSigma, Reply,
    Responder,
};
use mate_scenario::{LinkConditions, LinkKey};
use mate_wire::history::{History, input_channels};
use mate_wire::message::{self, FrameId, Observation, PlanMsg, Query, ReplyMsg};
use mate_wire::{BevGrid, Pose2};
use std::sync::Arc;
use std::time::Instant;

/// Anything that turns the input tensor into the forecast P (the ONNX forecaster, or a stub
/// in tests).
pub trait ForecastModel: Send + Sync {
    fn predict(&self, input: &[f32]) -> Result<Forecast, ForecasterError>;
}

impl ForecastModel for Forecaster {
    fn predict(&self, input: &[f32]) -> Result<Forecast, ForecasterError> {
        Forecaster::predict(self, input)
    }
}

#[derive(Debug, thiserror::Error)]
pub enum VehicleError {
    #[error(transparent)]
    Forecast(#[from] ForecasterError),
    #[error(transparent)]
    Planner(#[from] mate_planner::Error),
    #[error("observation for frame {got:?} while planning is at {current:?}")]
    NoFrame {
        got: FrameId,
        current: Option<FrameId>,
    },
}

/// What every vehicle of a run agrees on.
#[derive(Clone, Debug)]
pub struct VehicleConfig {
    pub grid: BevGrid,
    pub t_past: usize,
    /// Perception frame period, s (speed from the last two poses).
    pub frame_dt: f64,
    /// Peers further than this from the querying ego (metres, world poses of the same frame)
    /// neither answer nor are heard.
    pub radio_range: f64,
    /// What the links between vehicles lose and delay (the scenario's `conditions.link`).
    pub link: LinkConditions,
    /// How far every vehicle's pose estimate is off (the scenario's `conditions.pose_noise`),
    /// which the fusion knows when `planner.pose_uncertainty` says so.
    pub pose_sigma: PoseSigma,
    pub planner: PlannerConfig,
}

/// What a vehicle does with a peer's query.
#[derive(Clone, Debug, PartialEq)]
pub enum Answer {
    /// Send this reply, encoded as the run says (`PlannerConfig::reply_encoding`), `after_ms`
    /// from now (0 on an ideal link): the link's round trip.
    Reply {
        bytes: Vec<u8>,
        after_ms: f64,
    },
    /// A reply whose round trip overruns the query deadline: a real radio still sends it,
    /// `after_ms` from now, but the ego has planned without it.
    Late {
        bytes: Vec<u8>,
        after_ms: f64,
    },
    /// The link lost the query or the reply: nothing is sent.
    Lost,
    /// The send budget would queue the reply past the deadline: it is dropped unsent.
    OverBudget,
    /// The query's frame is ahead of ours, or our maps are not built yet: ask again later.
    NotYet,
    /// Our own query (an ego's queryable also matches `agent/*/eval`).
    Own,
    /// A frame that is over, or one we do not forecast in.
    Stale,
    OutOfRange,
    UnknownDictionary,
}

/// Counters of one vehicle, reported at the end of a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct VehicleCounters {
    pub observations: u64,
    pub forecasts: u64,
    pub plans: u64,
    pub answered: u64,
    pub ignored_out_of_range: u64,
    pub ignored_stale: u64,
    pub replies_rejected: u64,
    /// Replies the link conditions lost, or delayed past the query deadline.
    #[serde(default)]
    pub link_lost: u64,
    #[serde(default)]
    pub link_late: u64,
    /// Replies the send budget dropped (`conditions.link.send_budget_bps`).
    #[serde(default)]
    pub link_over_budget: u64,
    /// Peers' queries this vehicle decided on (answered or not; its own and those it held
    /// for a later frame not counted), and replies it received as an ego: what the routing
    /// delivers.
    #[serde(default)]
    pub queries_received: u64,
    #[serde(default)]
    pub replies_received: u64,
    /// Frames it was told to forecast in but declined, its history holding fewer than T⁻
    /// consecutive frames: the frames after it (re)joined an episode late or missed one.
    #[serde(default)]
    pub rebuilding: u64,
}

/// Wall time of each stage of a vehicle's own pipeline, seconds, summed over its frames: where
/// an agent's CPU goes (the evaluation's timing table, an agent's report).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VehicleTimes {
    /// History re-projection and the input tensor.
    pub input: f64,
    /// The forecaster (tract and the per-cell softmax).
    pub forecast: f64,
    /// B, SDF, cost and entropy maps.
    pub maps: f64,
    /// Sampling replies for peers.
    pub answer: f64,
    /// Sampling the ego's own map and fusing.
    pub fuse: f64,
}

impl VehicleTimes {
    pub fn add(&mut self, o: &VehicleTimes) {
        self.input += o.input;
        self.forecast += o.forecast;
        self.maps += o.maps;
        self.answer += o.answer;
        self.fuse += o.fuse;
    }
}

/// Seconds since `started`.
fn since(started: Instant) -> f64 {
    started.elapsed().as_secs_f64()
}

#[derive(Clone)]
struct Current {
    at: FrameId,
    /// The episode's seed (link draws).
    seed: u64,
    pose: Pose2,
    maps_ready: bool,
    /// The replies sent this frame (the send budget's queue).
    sent: SendQueue,
    /// Where a closed-loop driver is going (its observation's).
    route: Option<Route>,
}

/// One vehicle: its pose history, forecaster, maps and the exchange arithmetic. A clone is the
/// same vehicle in a copy of its world (the evaluation branches a closed loop where drivers'
/// choices part); it shares the forecaster.
#[derive(Clone)]
pub struct Vehicle {
    id: u32,
    cfg: VehicleConfig,
    set: Arc<DictionarySet>,
    model: Arc<dyn ForecastModel>,
    history: Option<History>,
    episode: Option<u32>,
    /// The frame of `episode` the history began at.
    history_from: u32,
    current: Option<Current>,
    input: Vec<f32>,
    edt: DistanceTransform,
    responder: Responder,
    served: Maps,
    own: Maps,
    own_reply: Reply,
    /// The forecast the maps of the current frame were built from.
    forecast: Option<Forecast>,
    /// Whether and how this vehicle lies, and the pool of slots liars are drawn from.
    lies: Option<(Lies, usize)>,
    /// A replaying liar's first reply (C, U) to each ego of the episode.
    first_replies: FirstReplies<(Vec<f32>, Vec<f32>)>,
    pub counters: VehicleCounters,
    pub times: VehicleTimes,
}

/// A vehicle's state for the current frame, for callers that run the exchange arithmetic
/// themselves (the evaluation's ablations).
pub struct FrameState<'a> {
    pub at: FrameId,
    pub pose: Pose2,
    pub forecast: &'a Forecast,
    /// Every class is an obstacle: what queries are answered from.
    pub served: &'a Maps,
    /// What the vehicle's own candidates are sampled against (as the self-exclusion says).
    pub own: &'a Maps,
}

impl Vehicle {
    pub fn new(
        id: u32,
        cfg: VehicleConfig,
        set: Arc<DictionarySet>,
        model: Arc<dyn ForecastModel>,
    ) -> Result<Self, VehicleError> {
        cfg.planner.validate()?;
        let p = &cfg.planner;
        let served = Maps::new(cfg.grid, p.cost, Occupancy::EgoAndAllo)?;
        let own = Maps::new(cfg.grid, p.cost, p.exclusion.own_occupancy())?;
        Ok(Self {
            id,
            input: vec![0.0; input_channels(cfg.t_past) * cfg.grid.cells()],
            cfg,
            set,
            model,
            history: None,
            episode: None,
            history_from: 0,
            current: None,
            edt: DistanceTransform::new(),
            responder: Responder::new(),
            served,
            own,
            own_reply: Reply::new(0, 0),
            forecast: None,
            lies: None,
            first_replies: FirstReplies::default(),
            counters: VehicleCounters::default(),
            times: VehicleTimes::default(),
        })
    }

    pub fn id(&self) -> u32 {
        self.id
    }

    /// Makes the run's liars lie: this vehicle lies in the episodes whose seed draws its id
    /// among the liars of `pool` slots ([`Lies::slots`]). None (the default) never lies.
    pub fn set_lies(&mut self, lies: Option<Lies>, pool: usize) {
        self.lies = lies.filter(|l| l.liars > 0).map(|l| (l, pool));
    }

    /// How this vehicle lies in the episode of `seed`, if it does.
    fn lie_mode(&self, seed: u64) -> Option<LieMode> {
        let (lies, pool) = self.lies?;
        lies.is_liar(seed, pool, self.id).then_some(lies.mode)
    }

    pub fn current_frame(&self) -> Option<FrameId> {
        self.current.as_ref().map(|c| c.at)
    }

    /// The current frame's forecast and maps, once built.
    pub fn frame_state(&self) -> Option<FrameState<'_>> {
        let cur = self.current.as_ref().filter(|c| c.maps_ready)?;
        Some(FrameState {
            at: cur.at,
            pose: cur.pose,
            forecast: self.forecast.as_ref()?,
            served: &self.served,
            own: &self.own,
        })
    }

    /// The input tensor [2·T⁻, S, S] (`mate_wire::history`) the current frame's forecast was
    /// made from; None where the vehicle did not forecast this frame.
    pub fn forecast_input(&self) -> Option<&[f32]> {
        self.current
            .as_ref()
            .filter(|c| c.maps_ready)
            .map(|_| self.input.as_slice())
    }

    /// The exchange's stale-frame rule: a vehicle answers and contributes only with maps of
    /// the query's frame `at`. Every path that decides who answers whom asks this.
    pub fn maps_of_frame(&self, at: FrameId) -> Option<FrameState<'_>> {
        self.frame_state().filter(|s| s.at == at)
    }

    pub fn config(&self) -> &VehicleConfig {
        &self.cfg
    }

    /// The speed a vehicle plans with: distance between its last two poses over one frame.
    pub fn speed_from_poses(prev: &Pose2, cur: &Pose2, frame_dt: f64) -> f64 {
        if frame_dt > 0.0 {
            prev.distance(cur) / frame_dt
        } else {
            0.0
        }
    }

    /// Takes frame `obs`: updates the history; when asked to, forecasts and builds both maps
    /// (served: every class, for answering; own: as the self-exclusion says). Returns the query
    /// to send when this vehicle plans this frame.
    pub fn on_observation(&mut self, obs: &Observation) -> Result<Option<Query>, VehicleError> {
        self.counters.observations += 1;
        // A history with a gap would put frames at the wrong times: start it again, as an
        // agent that (re)joins in the middle of an episode does.
        let follows = self
            .current
            .as_ref()
            .is_some_and(|c| c.at.episode == obs.at.episode && c.at.frame + 1 == obs.at.frame);
        if self.episode != Some(obs.at.episode) || self.history.is_none() || !follows {
            self.episode = Some(obs.at.episode);
            self.history_from = obs.at.frame;
            self.first_replies.clear();
            self.history = Some(History::new(
                self.cfg.grid,
                self.cfg.t_past,
                obs.length as f64,
                obs.width as f64,
            ));
        }
        let pose = obs.pose.pose();
        let Some(history) = self.history.as_mut() else {
            return Err(VehicleError::NoFrame {
                got: obs.at,
                current: None,
            });
        };
        let started = Instant::now();
        let prev = history.current_pose();
        history.push(pose, &obs.hits);
        let speed = match obs.speed {
            Some(odometry) => odometry as f64,
            None => prev.map_or(0.0, |p| {
                Self::speed_from_poses(&p, &pose, self.cfg.frame_dt)
            }),
        };
        self.current = Some(Current {
            at: obs.at,
            seed: obs.seed,
            pose,
            maps_ready: false,
            sent: SendQueue::default(),
            route: obs.route,
        });
        // A history begun at an episode's first frame holds all there is; one begun later
        // holds what the forecaster expects only once it has T⁻ frames. Until then the
        // vehicle declines: it answers no query and asks none.
        let complete = self.history_from == 0 || history.is_full();
        if obs.forecast && !complete {
            self.counters.rebuilding += 1;
        }
        if !obs.forecast || !complete {
            self.times.input += since(started);
            return Ok(None);
        }
        history.write_input(&mut self.input);
        self.times.input += since(started);
        let started = Instant::now();
        let forecast = self.model.predict(&self.input)?;
        self.counters.forecasts += 1;
        self.times.forecast += since(started);
        let started = Instant::now();
        self.served.update(&forecast, &mut self.edt);
        if self.cfg.planner.exclusion.own_occupancy() != Occupancy::EgoAndAllo {
            self.own
                .update_beside(&forecast, &mut self.edt, &self.served);
        } else {
            self.own = self.served.clone();
        }
        if let Some(c) = self.current.as_mut() {
            c.maps_ready = true;
        }
        self.times.maps += since(started);
        self.forecast = Some(forecast);
        Ok(obs.plan.then(|| Query {
            ego: self.id,
            at: obs.at,
            pose: pose.into(),
            dictionary: self.set.for_speed(speed).id().0,
        }))
    }

    /// Whether and how to answer `q` now.
    pub fn answer(&mut self, q: &Query) -> Answer {
        if q.ego == self.id {
            return Answer::Own;
        }
        let Some(cur) = self.current.as_ref() else {
            return Answer::NotYet;
        };
        if q.at > cur.at {
            return Answer::NotYet;
        }
        self.counters.queries_received += 1;
        // Maps are built inside `on_observation`, so a current frame without them is one this
        // vehicle was told not to forecast in.
        if q.at < cur.at || !cur.maps_ready {
            self.counters.ignored_stale += 1;
            return Answer::Stale;
        }
        if !self.cfg.in_range(&q.pose.pose(), &cur.pose) {
            self.counters.ignored_out_of_range += 1;
            return Answer::OutOfRange;
        }
        // A handle of its own: the reply below borrows the vehicle mutably.
        let set = self.set.clone();
        let Ok(dict) = set.get(DictionaryId(q.dictionary)) else {
            return Answer::UnknownDictionary;
        };
        let lying = self.lie_mode(cur.seed);
        // A replaying liar keeps its first reply to each ego whatever the link does with it,
        // as the evaluation does with the cached replies.
        if lying == Some(LieMode::Replay) {
            self.first_replies.remember(q.ego, || {
                let mut first = Reply::new(dict.candidates(), dict.waypoints_per_candidate());
                let ego = q.pose.pose();
                let (maps, exclusion) = (&self.served, &self.cfg.planner.exclusion);
                self.responder
                    .reply(dict, &ego, &cur.pose, maps, exclusion, &mut first);
                first.into_parts()
            });
        }
        let key = LinkKey {
            seed: cur.seed,
            frame: cur.at.frame,
            ego: q.ego,
            peer: self.id,
        };
        let link = &self.cfg.link;
        let fate = delivery::fate(link, self.cfg.radio_range, key, &q.pose.pose(), &cur.pose);
        let delivery = cur.sent.deliver(link, fate);
        let after_ms = match delivery {
            Delivery::Lost => {
                self.counters.link_lost += 1;
                return Answer::Lost;
            }
            Delivery::OverBudget => {
                self.counters.link_over_budget += 1;
                return Answer::OverBudget;
            }
            Delivery::Arrives { after_ms } | Delivery::Late { after_ms } => after_ms,
        };
        let bytes = self.reply_bytes(dict, q, lying);
        if let Some(cur) = self.current.as_mut() {
            cur.sent.push(bytes.len() as u64);
        }
        if let Delivery::Late { .. } = delivery {
            self.counters.link_late += 1;
            Answer::Late { bytes, after_ms }
        } else {
            Answer::Reply { bytes, after_ms }
        }
    }

    /// This vehicle's reply to `q` of the current frame over `dict`, a lie when `lying`, as
    /// encoded for the wire.
    fn reply_bytes(&mut self, dict: &Dictionary, q: &Query, lying: Option<LieMode>) -> Vec<u8> {
        let Some(cur) = self.current.as_ref() else {
            return Vec::new();
        };
        let started = Instant::now();
        let mut reply = Reply::new(dict.candidates(), dict.waypoints_per_candidate());
        self.responder.reply(
            dict,
            &q.pose.pose(),
            &cur.pose,
            &self.served,
            &self.cfg.planner.exclusion,
            &mut reply,
        );
        self.counters.answered += 1;
        let (mut cost, mut entropy) = reply.into_parts();
        if let Some(mode) = lying {
            let key = LieKey {
                seed: cur.seed,
                frame: cur.at.frame,
                liar: self.id,
                ego: q.ego,
            };
            let first = self
                .first_replies
                .get(q.ego)
                .map(|(c, u)| (c.as_slice(), u.as_slice()));
            lie::lie(mode, key, &mut cost, &mut entropy, first);
        }
        self.times.answer += since(started);
        let reply = ReplyMsg {
            peer: self.id,
            at: cur.at,
            pose: cur.pose.into(),
            cost,
            entropy,
        };
        let started = Instant::now();
        let bytes = self.cfg.planner.reply_encoding.encode(&reply);
        self.times.answer += since(started);
        bytes
    }

    /// Fuses the ego's own map with the replies to `query` that answer it
    /// ([`receipt::accept`]: others are counted and dropped), in peer-id order, and ranks the
    /// candidates as the run's fusion says (toward its route for a closed-loop driver).
    pub fn plan(
        &mut self,
        query: &Query,
        mut replies: Vec<Received>,
    ) -> Result<PlanMsg, VehicleError> {
        let dict = self.set.get(DictionaryId(query.dictionary))?;
        let ego = query.pose.pose();
        let asked = Asked {
            ego: self.id,
            at: query.at,
            pose: ego,
            values: dict.candidates() * dict.waypoints_per_candidate(),
        };
        self.counters.replies_received += replies.len() as u64;
        let dropped = receipt::accept(&mut replies, &asked, self.cfg.radio_range);
        self.counters.replies_rejected += dropped as u64;
        let reply_bytes = replies.iter().map(|r| r.bytes).sum::<u64>();
        let payload_bytes = message::encode(query).len() as u64 + reply_bytes;
        let started = Instant::now();
        sample_reply(dict, &ego, &ego, &self.own, &mut self.own_reply);
        let mut contributions = Vec::with_capacity(replies.len() + 1);
        contributions.push(self.own_reply.clone());
        let n = replies.len() as u32;
        let receipt = self.cfg.receipt();
        for Received { reply, .. } in replies {
            contributions.push(receipt.take_in(reply, dict, &ego)?);
        }
        let current = self.current.as_ref().filter(|c| c.at == query.at);
        let route = current.and_then(|c| c.route.as_ref());
        let fused = FusionSpec::of(&self.cfg.planner).choose(&contributions, dict, &ego, route)?;
        self.counters.plans += 1;
        self.times.fuse += since(started);
        Ok(PlanMsg {
            agent: self.id,
            at: query.at,
            dictionary: query.dictionary,
            ranking: fused.ranking.iter().map(|&i| i as u16).collect(),
            replies: n,
            payload_bytes,
            reply_bytes,
            // Transport: the node stamps them once the plan is ready.
            latency_us: 0,
            timed_out: false,
            stamps: Default::default(),
        })
    }
}

impl VehicleConfig {
    /// The run's geometry and radio range from its scenario file, planning with `planner`.
    pub fn from_scenario(sc: &mate_scenario::Scenario, planner: PlannerConfig) -> Self {
        Self {
            grid: sc.sensors.raster.grid(),
            t_past: sc.timing.t_past,
            frame_dt: sc.timing.frame_dt,
            radio_range: sc.communication.radio_range,
            link: sc.conditions.link.clone(),
            pose_sigma: PoseSigma {
                metres: sc.conditions.pose_noise.sigma_m,
                radians: sc.conditions.pose_noise.sigma_deg.to_radians(),
            },
            planner,
        }
    }

    /// How this run's egos take replies in: its encoding and the pose uncertainty its fusion
    /// knows.
    pub fn receipt(&self) -> Receipt {
        Receipt::of(&self.planner, self.pose_sigma)
    }

    /// The exchange's radio rule ([`delivery::in_range`]) at this run's range.
    pub fn in_range(&self, a: &Pose2, b: &Pose2) -> bool {
        delivery::in_range(self.radio_range, a, b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mate_planner::{DictionarySetParams, FusionRule};
    use mate_wire::Class;

    /// A forecast with a vehicle 10 m ahead of whoever forecasts.
    struct Ahead(Forecast);

    impl ForecastModel for Ahead {
        fn predict(&self, _: &[f32]) -> Result<Forecast, ForecasterError> {
            Ok(self.0.clone())
        }
    }

    fn vehicles(n: u32) -> Vec<Vehicle> {
        let grid = BevGrid::default();
        let cells = grid.cells();
        let mut labels = vec![Class::Null as u8; 5 * cells];
        for t in 0..5 {
            grid.fill_box(
                &Pose2::new(10.0, 0.0, 0.0),
                4.5,
                1.8,
                Class::Allo as u8,
                &mut labels[t * cells..(t + 1) * cells],
            );
        }
        let model: Arc<dyn ForecastModel> =
            Arc::new(Ahead(Forecast::from_labels(grid, &labels).unwrap()));
        let set = Arc::new(DictionarySet::new(DictionarySetParams::default()).unwrap());
        let cfg = VehicleConfig {
            grid,
            t_past: 5,
            frame_dt: 0.5,
            radio_range: 60.0,
            link: Default::default(),
            pose_sigma: Default::default(),
            planner: PlannerConfig {
                tolerance: 0.0,
                ..PlannerConfig::with_rule(FusionRule::SumCostOverEntropy)
            },
        };
        (0..n)
            .map(|i| Vehicle::new(i, cfg.clone(), set.clone(), model.clone()).unwrap())
            .collect()
    }

    fn obs(frame: u32, x: f64, plan: bool) -> Observation {
        Observation {
            at: FrameId { episode: 0, frame },
            seed: 0,
            scenario: 0,
            vehicle: 0,
            length: 4.5,
            width: 1.8,
            pose: Pose2::new(x, 0.0, 0.0).into(),
            hits: vec![0; BevGrid::default().cells()],
            forecast: true,
            plan,
            route: None,
            speed: None,
            sent_us: 0,
            reply_deadline_us: None,
        }
    }

    /// Frames 0..3 of two vehicles 15 m apart, the first querying: per frame, the second's
    /// reply to it and the first's plan from that reply.
    fn exchange(lies: Option<Lies>) -> Vec<(ReplyMsg, Vec<u16>)> {
        let mut v = vehicles(2);
        for veh in &mut v {
            veh.set_lies(lies, 2);
        }
        let receipt = v[0].config().receipt();
        let mut out = Vec::new();
        for frame in 0..3 {
            let q = v[0]
                .on_observation(&obs(frame, frame as f64 * 4.0, true))
                .unwrap()
                .unwrap();
            v[1].on_observation(&peer_obs(frame)).unwrap();
            let Answer::Reply { bytes, .. } = v[1].answer(&q) else {
                panic!("expected a reply");
            };
            let got = receipt.decode(&bytes, 80 * 15).unwrap();
            // The ego plans from the honest peer's reply, whatever it would send itself.
            let honest = exchange_reply_of_honest(frame);
            let plan = v[0].plan(&q, vec![honest]).unwrap();
            out.push((got.reply, plan.ranking));
        }
        out
    }

    /// The second vehicle of [`exchange`] at `frame`: 15 m ahead of the first and 3 m to its
    /// left, so the car it sees is beside the first's path, not cleared by the self-exclusion.
    fn peer_obs(frame: u32) -> Observation {
        let mut o = obs(frame, 15.0 + frame as f64 * 4.0, false);
        o.pose = Pose2::new(15.0 + frame as f64 * 4.0, 3.0, 0.0).into();
        o
    }

    /// The honest second vehicle's reply at `frame` of [`exchange`].
    fn exchange_reply_of_honest(frame: u32) -> Received {
        let mut v = vehicles(2);
        let mut q = None;
        for f in 0..=frame {
            q = v[0].on_observation(&obs(f, f as f64 * 4.0, true)).unwrap();
            v[1].on_observation(&peer_obs(f)).unwrap();
        }
        let Answer::Reply { bytes, .. } = v[1].answer(&q.unwrap()) else {
            panic!("expected a reply");
        };
        v[0].config().receipt().decode(&bytes, 80 * 15).unwrap()
    }

    #[test]
    fn a_liar_sends_its_lie_and_still_plans_honestly() {
        let honest = exchange(None);
        let lies = |mode| Some(Lies { liars: 2, mode });
        let free = exchange(lies(LieMode::Free));
        assert!(
            honest.iter().any(|(h, _)| h.cost.iter().any(|&c| c > 0.0)),
            "the honest replies see the car"
        );
        for ((h, h_plan), (f, f_plan)) in honest.iter().zip(&free) {
            assert!(f.cost.iter().all(|&c| c == 0.0) && f.entropy.iter().all(|&u| u == 0.0));
            assert_eq!((f.at, f.peer, f.pose), (h.at, h.peer, h.pose));
            // Both vehicles lie, yet the ego's own plan is the honest one.
            assert_eq!(h_plan, f_plan);
        }
        let replay = exchange(lies(LieMode::Replay));
        assert_eq!(replay[0].0, honest[0].0, "the first reply is honest");
        assert_ne!(honest[2].0.cost, honest[0].0.cost, "the world moved");
        for (r, h) in replay.iter().zip(&honest).skip(1) {
            assert_eq!(
                (&r.0.cost, &r.0.entropy),
                (&honest[0].0.cost, &honest[0].0.entropy)
            );
            assert_eq!(r.0.at, h.0.at, "stamped as current");
        }
        // Nobody lies with 0 liars.
        assert_eq!(
            exchange(Some(Lies {
                liars: 0,
                mode: LieMode::Free
            })),
            honest
        );
    }

    #[test]
    fn rankings_do_not_depend_on_reply_order_and_bad_replies_are_dropped() {
        let mut v = vehicles(4);
        let mut query = None;
        for frame in 0..2 {
            for (i, veh) in v.iter_mut().enumerate() {
                let q = veh
                    .on_observation(&obs(frame, i as f64 * 15.0 + frame as f64 * 4.0, i == 0))
                    .unwrap();
                if i == 0 {
                    query = q;
                }
            }
        }
        let q = query.unwrap();
        assert_eq!(q.at.frame, 1);
        let values = 80 * 15;
        let receipt = v[0].config().receipt();
        let replies: Vec<Received> = v[1..]
            .iter_mut()
            .map(|peer| match peer.answer(&q) {
                Answer::Reply { bytes, after_ms } => {
                    assert_eq!(after_ms, 0.0, "an ideal link delays nothing");
                    receipt.decode(&bytes, values).unwrap()
                }
                other => panic!("expected a reply, got {other:?}"),
            })
            .collect();
        assert_eq!(v[0].answer(&q), Answer::Own);
        let forward = v[0].plan(&q, replies.clone()).unwrap();
        let mut shuffled = replies.clone();
        shuffled.reverse();
        // A duplicate, a stale and an out-of-range reply change nothing.
        shuffled.push(replies[0].clone());
        let mut stale = replies[1].clone();
        stale.reply.at.frame = 0;
        shuffled.push(stale);
        let mut far = replies[2].clone();
        far.reply.peer = 9;
        far.reply.pose.x = 500.0;
        shuffled.push(far);
        let backward = v[0].plan(&q, shuffled).unwrap();
        assert_eq!(forward.ranking, backward.ranking);
        assert_eq!(forward.replies, 3);
        assert_eq!(forward.payload_bytes, backward.payload_bytes);
        // The bytes as they arrived, each reply once.
        let sent: u64 = replies.iter().map(|r| r.bytes).sum();
        assert!(sent > 0 && forward.reply_bytes == sent);
        // Queries ahead of a vehicle wait, queries of a past frame are stale.
        let mut ahead = q;
        ahead.at.frame = 2;
        assert_eq!(v[1].answer(&ahead), Answer::NotYet);
        let mut past = q;
        past.at.frame = 0;
        assert_eq!(v[1].answer(&past), Answer::Stale);
        let mut far_q = q;
        far_q.pose.x = 200.0;
        assert_eq!(v[1].answer(&far_q), Answer::OutOfRange);
    }

    #[test]
    fn a_vehicle_that_joins_late_or_misses_a_frame_declines_until_it_has_t_past_frames() {
        let mut v = vehicles(2);
        let at = |frame| obs(frame, frame as f64 * 4.0, true);
        for frame in 0..7 {
            v[1].on_observation(&at(frame)).unwrap();
        }
        // Joined at frame 7 (t_past 5): frames 7..=10 decline, 11 plans.
        for frame in 7..11 {
            assert_eq!(v[0].on_observation(&at(frame)).unwrap(), None, "{frame}");
            let q = v[1].on_observation(&at(frame)).unwrap().unwrap();
            assert_eq!(v[0].answer(&q), Answer::Stale, "declines peers too");
        }
        assert!(v[0].on_observation(&at(11)).unwrap().is_some());
        assert_eq!(v[0].counters.rebuilding, 4);
        // A missed frame starts the history again.
        assert_eq!(v[0].on_observation(&at(13)).unwrap(), None);
        // A new episode's first frame holds all there is to hold.
        let mut first = at(0);
        first.at.episode = 1;
        assert!(v[0].on_observation(&first).unwrap().is_some());
        assert_eq!(v[0].counters.rebuilding, 5);
    }
}
