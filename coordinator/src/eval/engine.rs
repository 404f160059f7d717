//! One episode of the evaluation, every n_com of the sweep and every planner at once, in stages
//! that take and return data: observe a frame, build the perfect-forecast maps (the
//! [`Contributor`]s), answer one ego's query ([`Exchange`], then the link conditions decide
//! which replies arrive), fuse per (n_com, planner) ([`Fused`]) and score ([`InstanceRow`]).
//! A caller that wants more than the record (the picture, an explanation, the exchange cache)
//! watches every scored [`Instance`] instead of steering the stages; [`Engine::replay`] runs
//! the last two stages on what the cache kept.
//!
//! Why at once: a vehicle's observation, forecast and maps do not depend on how many others
//! communicate (the communicating sets are nested, [`GroundTruth::communicating`]), and a
//! peer's reply to an ego depends only on the two of them. So each communicating vehicle of
//! the largest n_com forecasts once per frame, each peer answers each ego once per
//! self-exclusion mode, and each (n_com, planner) only re-fuses a subset of those replies.
//! Every planner is then scored on the very same instances, so the ablations are paired.
//!
//! The arithmetic is the runtime's own: [`Vehicle`] for history, forecast and maps and
//! [`VehicleConfig::in_range`] for who hears whom, the planner crate's [`Responder`] and [`plan`]
//! for replies and fusion, [`Scorer`] for the collisions. The in-process reference run
//! ([`crate::reference`]) and the distributed run produce the `mate` planner's rankings for one
//! n_com; a test checks that this engine gives the same.

use super::cache::{CachedInstance, EntryReader, Item};
use super::planner::{Exclusion, PerExclusion, PerPlanner, Planner};
use super::record::{EpisodeRecord, InstanceRow, RankCurve, ReplyTally, StageSeconds};
use mate_agent::quality::Confusion;
use mate_agent::vehicle::{ForecastModel, FrameState, Vehicle, VehicleConfig};
use mate_planner::distance::DistanceTransform;
use mate_planner::fusion::plan;
use mate_planner::pose::widen_entropy;
use mate_planner::sampling::sample_reply;
use mate_planner::{
    CostParams, Dictionary, DictionaryId, DictionarySet, Forecast, Maps, Occupancy, Plan,
    PlannerConfig, Reply, Responder, SelfExclusion,
};
use mate_scenario::{Fate, LinkKey, Scenario};
use mate_sim::scoring::{InstanceTruth, Scorer};
use mate_sim::segmentation::{future_segmentation, future_segmentation_of};
use mate_sim::{GroundTruth, Observation, Sensors};
use mate_wire::Pose2;
use mate_wire::compact::ReplyEncoding;
use mate_wire::message::{FrameId, Query, ReplyMsg};
use std::borrow::Borrow;
use std::ops::ControlFlow;
use std::sync::Arc;
use std::time::Instant;

/// Seconds since `started`.
fn since(started: Instant) -> f64 {
    started.elapsed().as_secs_f64()
}

/// The reference run's error: both wrap the same vehicle, generation, scoring and planner errors.
pub use crate::reference::ReferenceError as EngineError;

/// The fixed parts of an evaluation of one family.
pub struct Engine {
    pub scenario: Scenario,
    /// n_com values, ascending.
    pub sweep: Vec<usize>,
    model: Arc<dyn ForecastModel>,
    pub(super) vehicle_cfg: VehicleConfig,
    pub(super) set: Arc<DictionarySet>,
    pub(super) scorer: Scorer,
}

/// One episode's world and vehicles, advanced a frame at a time (stage 1).
pub struct Episode {
    pub seed: u64,
    /// The ground truth (or a closed loop's, `super::drive`) and the communicating vehicles
    /// of the largest n_com by slot.
    pub world: mate_sim::episode::Episode,
    /// Per n_com of the sweep: how many of `comm` communicate. The sets are nested prefixes,
    /// so slot s talks at n_com when s < size(n_com).
    sizes: Vec<usize>,
    vehicles: Vec<Vehicle>,
    /// By slot, rebuilt in place each frame (a fresh set per frame costs page faults).
    perfect: Vec<PerfectMaps>,
    pub(super) sensors: Sensors,
    pub(super) observations: Vec<Observation>,
}

/// A vehicle's maps of a perfect forecast of what it sees now: the true future of itself and
/// the vehicles in its lidar.
struct PerfectMaps {
    /// The frame they are of.
    at: Option<FrameId>,
    /// Every class an obstacle: what it answers from.
    served: Maps,
    /// Others only: what its own candidates are sampled against.
    own: Maps,
}

/// A vehicle with maps of the current frame: its forecast's and, once
/// [`Engine::build_perfect_maps`] has built them, its perfect forecast's.
pub struct Contributor<'a> {
    pub maps: FrameState<'a>,
    perfect: Option<&'a PerfectMaps>,
}

impl<'a> Contributor<'a> {
    fn perfect(&self) -> &'a PerfectMaps {
        self.perfect
            .expect("the perfect maps are built before an exchange that wants them")
    }
}

/// Which replies an exchange computes. The open-loop tables score every planner on one
/// exchange; a closed-loop driver fuses one planner's replies, and computing the others costs
/// it most of its time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Wanted {
    All,
    For(Planner),
}

impl Wanted {
    fn wants(self, f: impl Fn(Planner) -> bool) -> bool {
        match self {
            Wanted::All => true,
            Wanted::For(planner) => f(planner),
        }
    }

    /// The perfect maps and the replies sampled from them.
    pub(super) fn perfect(self) -> bool {
        self.wants(|p| p == Planner::PerfectForecast)
    }

    /// The peers' replies. Their forecast replies with footprint self-exclusion are computed
    /// whenever peers are: the link conditions charge their bytes, for every planner.
    fn peers(self) -> bool {
        self.wants(|p| !matches!(p, Planner::EgoOnly | Planner::KeepSpeed))
    }

    /// The ego's own forecast reply in self-exclusion `mode`.
    fn own_forecast(self, mode: Exclusion) -> bool {
        self.wants(|p| {
            !matches!(p, Planner::PerfectForecast | Planner::KeepSpeed) && p.exclusion() == mode
        })
    }

    /// The peers' forecast replies with self-exclusion off.
    fn peers_without_exclusion(self) -> bool {
        self.peers() && self.wants(|p| p.exclusion() == Exclusion::Off)
    }
}

/// A reply an exchange did not compute ([`Wanted`]): no candidates, so a fusion that took it
/// fails on its shape instead of ranking on it.
fn not_computed() -> Reply {
    Reply::new(0, 0)
}

/// Everything one ego's query gathers: its own map sampled, and the reply of every peer in
/// radio range, each in both self-exclusion modes and from the perfect forecast.
#[derive(Clone)]
pub struct Exchange {
    /// The querying ego's slot.
    pub(super) slot: usize,
    /// Where the ego was, as its query says (the link's distance, the pose uncertainty's
    /// lever arms).
    pub(super) ego_pose: Pose2,
    /// The dictionary the ego asked about.
    pub(super) dictionary: DictionaryId,
    pub(super) own: PerExclusion<Reply>,
    pub(super) own_perfect: Reply,
    /// By ascending slot: the fusion order, and the peers of a smaller n_com come first.
    pub(super) peers: Vec<PeerReplies>,
}

#[derive(Clone)]
pub(super) struct PeerReplies {
    pub(super) slot: usize,
    /// Where the peer was when it answered, as it estimated.
    pub(super) pose: Pose2,
    pub(super) forecast: PerExclusion<Reply>,
    pub(super) perfect: Reply,
    /// The link delivered its reply by the deadline ([`Engine::apply_link`]); a reply that did
    /// not is no contribution, to any planner.
    pub(super) arrived: bool,
}

/// What each peer has sent in one frame, bytes by slot: the send budget's queue.
#[derive(Default)]
pub(super) struct SendBudget {
    frame: Option<usize>,
    sent: std::collections::HashMap<usize, u64>,
}

impl SendBudget {
    pub(super) fn new(frame: usize) -> Self {
        Self {
            frame: Some(frame),
            sent: Default::default(),
        }
    }
}

/// `reply` of the peer `p` at `frame` as it travels.
fn reply_msg(p: &PeerReplies, reply: &Reply, frame: usize) -> ReplyMsg {
    let (cost, entropy) = reply.clone().into_parts();
    ReplyMsg {
        peer: p.slot as u32,
        at: frame_id(frame),
        pose: p.pose.into(),
        cost,
        entropy,
    }
}

/// The bytes `p`'s reply at `frame` takes on the wire, as the runtime encodes it.
pub(super) fn reply_wire_bytes(p: &PeerReplies, frame: usize, encoding: ReplyEncoding) -> u64 {
    encoding
        .encode(&reply_msg(p, &p.forecast.footprint, frame))
        .len() as u64
}

/// One reply in fusion order, and the slot of the vehicle that gave it.
#[derive(Clone, Copy)]
pub struct Contribution<'a> {
    pub slot: usize,
    pub reply: &'a Reply,
}

impl Borrow<Reply> for Contribution<'_> {
    fn borrow(&self) -> &Reply {
        self.reply
    }
}

impl Exchange {
    /// How many peers an ego hears when the first `size` slots communicate.
    pub fn heard(&self, size: usize) -> usize {
        self.peers.partition_point(|p| p.slot < size)
    }

    /// Of the first `heard` peers, those whose reply arrived.
    pub fn arrived(&self, heard: usize) -> usize {
        self.peers.iter().take(heard).filter(|p| p.arrived).count()
    }

    /// What `planner` fuses when the ego hears the first `heard` peers: its own map first, then
    /// the replies of those peers that arrived, by slot. Empty for keep speed, which fuses
    /// nothing.
    pub fn contributions(&self, planner: Planner, heard: usize) -> Vec<Contribution<'_>> {
        let own = |reply| Contribution {
            slot: self.slot,
            reply,
        };
        let peers = self.peers.iter().take(heard).filter(|p| p.arrived);
        let mode = planner.exclusion();
        let mut out = Vec::with_capacity(heard + 1);
        match planner {
            Planner::KeepSpeed => {}
            Planner::EgoOnly => out.push(own(self.own.get(mode))),
            Planner::PerfectForecast => {
                out.push(own(&self.own_perfect));
                out.extend(peers.map(|p| Contribution {
                    slot: p.slot,
                    reply: &p.perfect,
                }));
            }
            _ => {
                out.push(own(self.own.get(mode)));
                out.extend(peers.map(|p| Contribution {
                    slot: p.slot,
                    reply: p.forecast.get(mode),
                }));
            }
        }
        out
    }
}

/// One instance at one n_com: how many peers the ego heard and every planner's fused plan.
pub struct Fused {
    pub n_com: usize,
    /// The first `heard` peers of the [`Exchange`] are in the run...
    pub heard: usize,
    /// ...and this many of their replies arrived.
    pub replies: usize,
    /// None for keep speed, which fuses nothing.
    pub plans: PerPlanner<Option<Plan>>,
}

/// One scored instance as an observer sees it: what every stage produced for it.
pub struct Instance<'a> {
    pub episode: &'a Episode,
    pub frame: usize,
    pub slot: usize,
    /// The ego's agent id.
    pub vehicle: usize,
    pub dict: &'a Dictionary,
    pub ego: &'a Contributor<'a>,
    pub exchange: &'a Exchange,
    pub truth: &'a InstanceTruth,
    /// Per n_com of the sweep, in its order; None where the ego does not communicate.
    pub fused: &'a [Option<Fused>],
    pub row: &'a InstanceRow,
}

/// What a caller does with each instance once it is scored; `Break` ends the episode there.
pub type Observer<'o> = dyn FnMut(&Instance<'_>) -> ControlFlow<()> + 'o;

fn frame_id(k: usize) -> FrameId {
    FrameId {
        episode: 0,
        frame: k as u32,
    }
}

impl Episode {
    /// What the sensors and the scorer see now.
    pub fn gt(&self) -> &GroundTruth {
        self.world.truth()
    }

    /// The communicating vehicles (agent ids), by slot.
    pub fn comm(&self) -> &[usize] {
        &self.world.comm
    }

    /// Stage 1: every communicating vehicle observes frame `k`, forecasts and builds its maps
    /// when the scenario asks it to, and returns its query when it plans. Counts forecasts.
    pub(super) fn observe(
        &mut self,
        k: usize,
        forecasts: &mut u64,
    ) -> Result<Vec<(usize, Query)>, EngineError> {
        let mut queries = Vec::new();
        for slot in 0..self.world.comm.len() {
            let msg = self.world.observation(
                &mut self.sensors,
                slot,
                frame_id(k),
                &mut self.observations[slot],
            );
            if let Some(q) = self.vehicles[slot].on_observation(&msg)? {
                queries.push((slot, q));
            }
            *forecasts += msg.forecast as u64;
        }
        Ok(queries)
    }

    /// Every vehicle with both its maps and its perfect maps of frame `k`, by slot.
    pub(super) fn contributors(&self, k: usize) -> Vec<Option<Contributor<'_>>> {
        let at = frame_id(k);
        self.vehicles
            .iter()
            .zip(&self.perfect)
            .map(|(v, perfect)| {
                let maps = v.maps_of_frame(at)?;
                let perfect = (perfect.at == Some(at)).then_some(perfect);
                Some(Contributor { maps, perfect })
            })
            .collect()
    }

    /// The forecast confusion of every ego that plans at frame `k`.
    fn add_confusion(&self, k: usize, queries: &[(usize, Query)], confusion: &mut Confusion) {
        for &(slot, _) in queries {
            if let Some(state) = self.vehicles[slot].frame_state() {
                let labels = future_segmentation(self.gt(), self.comm()[slot], k);
                confusion.add(state.forecast.data(), &labels);
            }
        }
    }
}

impl Engine {
    pub fn new(
        scenario: Scenario,
        mut sweep: Vec<usize>,
        model: Arc<dyn ForecastModel>,
        planner: PlannerConfig,
        oracle_cost: CostParams,
    ) -> Result<Self, EngineError> {
        sweep.sort_unstable();
        sweep.dedup();
        let vehicle_cfg = VehicleConfig::from_scenario(&scenario, planner);
        Ok(Self {
            scenario,
            sweep,
            model,
            vehicle_cfg,
            set: Arc::new(DictionarySet::new(Default::default())?),
            scorer: Scorer::with_oracle_cost(oracle_cost)?,
        })
    }

    /// The cost the reference oracles plan with.
    pub fn oracle_cost(&self) -> CostParams {
        self.scorer.oracle_cost()
    }

    /// The runtime configuration the `mate` planner runs with.
    pub fn config(&self) -> &VehicleConfig {
        &self.vehicle_cfg
    }

    pub fn planners(&self) -> &'static [Planner] {
        &Planner::ALL
    }

    /// Runs episode `seed`.
    pub fn episode(&self, seed: u64) -> Result<EpisodeRecord, EngineError> {
        self.run(seed, &mut |_| ControlFlow::Continue(()))
    }

    /// Runs episode `seed`, showing `observer` every instance once it is scored; the record
    /// holds the instances up to the one the observer stopped at.
    pub fn run(&self, seed: u64, observer: &mut Observer) -> Result<EpisodeRecord, EngineError> {
        let mut episode = self.start(seed)?;
        let mut record = EpisodeRecord {
            seed,
            replies: Default::default(),
            instances: Vec::new(),
            confusion: Confusion::new(episode.gt().t_future),
            rank_curve: RankCurve::default(),
            seconds: StageSeconds::default(),
        };
        let seconds = &mut record.seconds;
        let mut responder = Responder::new();
        let mut edt = DistanceTransform::new();
        'frames: for k in 0..episode.gt().frames() {
            let started = Instant::now();
            let queries = episode.observe(k, &mut seconds.agent_frames)?;
            seconds.forecast += since(started);
            episode.add_confusion(k, &queries, &mut record.confusion);
            if queries.is_empty() {
                continue;
            }
            let started = Instant::now();
            let mut budget = SendBudget::new(k);
            self.build_perfect_maps(&mut episode, k, &mut edt)?;
            seconds.perfect_maps += since(started);
            let contributors = episode.contributors(k);
            for (slot, query) in queries {
                let Some(ego) = &contributors[slot] else {
                    continue;
                };
                let started = Instant::now();
                let vehicle = episode.comm()[slot];
                let id = DictionaryId(query.dictionary);
                let visible = &episode.observations[slot].visible;
                let truth = self.scorer.truth(episode.gt(), vehicle, k, id, visible)?;
                seconds.scoring += since(started);
                seconds.instances += 1;

                let started = Instant::now();
                let dict = self.set.get(id)?;
                let mut exchange = self.exchange(
                    dict,
                    slot,
                    &query.pose.pose(),
                    ego,
                    &contributors,
                    &mut responder,
                    Wanted::All,
                );
                self.apply_link(&mut exchange, episode.seed, &mut budget);
                let fused_from = self.as_received(&exchange, k, &mut record.replies)?;
                seconds.replies += since(started);
                let started = Instant::now();
                let (fused, row) = self.fuse_and_score(
                    (k, slot, vehicle),
                    &fused_from,
                    &truth,
                    (&episode.sizes, episode.gt()),
                    &mut record.rank_curve,
                )?;
                seconds.fusion += since(started);
                let flow = observer(&Instance {
                    episode: &episode,
                    frame: k,
                    slot,
                    vehicle,
                    dict,
                    ego,
                    exchange: &exchange,
                    truth: &truth,
                    fused: &fused,
                    row: &row,
                });
                record.instances.push(row);
                if flow.is_break() {
                    break 'frames;
                }
            }
        }
        for v in &episode.vehicles {
            record.seconds.vehicles.add(&v.times);
        }
        Ok(record)
    }

    fn start(&self, seed: u64) -> Result<Episode, EngineError> {
        let gt = GroundTruth::generate(&self.scenario, seed)?;
        let sizes = self
            .sweep
            .iter()
            .map(|&n| gt.communicating(n).len())
            .collect();
        let largest = self.sweep.last().copied().unwrap_or(0);
        self.start_with(
            seed,
            mate_sim::episode::Episode::new(gt, largest, None),
            sizes,
        )
    }

    /// An episode of `world`, whose communicating vehicles are the largest n_com's, nested as
    /// `sizes` says (one per n_com of the sweep).
    pub(super) fn start_with(
        &self,
        seed: u64,
        world: mate_sim::episode::Episode,
        sizes: Vec<usize>,
    ) -> Result<Episode, EngineError> {
        let comm = &world.comm;
        let vehicles = (0..comm.len() as u32)
            .map(|i| {
                Vehicle::new(
                    i,
                    self.vehicle_cfg.clone(),
                    self.set.clone(),
                    self.model.clone(),
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        let cfg = &self.vehicle_cfg;
        let perfect = (0..comm.len())
            .map(|_| {
                Ok(PerfectMaps {
                    at: None,
                    served: Maps::new(cfg.grid, cfg.planner.cost, Occupancy::EgoAndAllo)?,
                    own: Maps::new(cfg.grid, cfg.planner.cost, Occupancy::AlloOnly)?,
                })
            })
            .collect::<Result<Vec<_>, mate_planner::Error>>()?;
        Ok(Episode {
            seed,
            perfect,
            sensors: Sensors::with_conditions(&self.scenario.sensors, &self.scenario.conditions),
            observations: vec![Observation::default(); comm.len()],
            world,
            sizes,
            vehicles,
        })
    }

    /// Stage 2: the perfect-forecast maps of every vehicle with maps of frame `k`.
    pub(super) fn build_perfect_maps(
        &self,
        episode: &mut Episode,
        k: usize,
        edt: &mut DistanceTransform,
    ) -> Result<(), mate_planner::Error> {
        let at = frame_id(k);
        for (slot, v) in episode.vehicles.iter().enumerate() {
            if v.maps_of_frame(at).is_none() {
                continue;
            }
            let visible = &episode.observations[slot].visible;
            let labels = future_segmentation_of(episode.gt(), episode.comm()[slot], k, &|j| {
                visible.contains(&j)
            });
            let truth = Forecast::from_labels(self.vehicle_cfg.grid, &labels)?;
            let perfect = &mut episode.perfect[slot];
            perfect.served.update(&truth, edt);
            perfect.own.update_beside(&truth, edt, &perfect.served);
            perfect.at = Some(at);
        }
        Ok(())
    }

    /// Stage 3: the ego at `slot` (`own`, at world pose `ego` as its query says) samples its own
    /// maps, and every other contributor in radio range answers in both self-exclusion modes
    /// and from its perfect maps: those of the replies that `wanted` says, the rest
    /// [`not_computed`].
    #[allow(clippy::too_many_arguments)]
    pub(super) fn exchange(
        &self,
        dict: &Dictionary,
        slot: usize,
        ego: &Pose2,
        own: &Contributor,
        contributors: &[Option<Contributor>],
        responder: &mut Responder,
        wanted: Wanted,
    ) -> Exchange {
        let cfg = &self.vehicle_cfg;
        let new_reply = || Reply::new(dict.candidates(), dict.waypoints_per_candidate());
        let sampled = |wants: bool, maps: &Maps| {
            if !wants {
                return not_computed();
            }
            let mut reply = new_reply();
            sample_reply(dict, ego, ego, maps, &mut reply);
            reply
        };
        let own_replies = PerExclusion {
            footprint: sampled(wanted.own_forecast(Exclusion::Footprint), own.maps.own),
            off: sampled(wanted.own_forecast(Exclusion::Off), own.maps.served),
        };
        let own_perfect = if wanted.perfect() {
            sampled(true, &own.perfect().own)
        } else {
            not_computed()
        };
        let mut answer = |wants: bool, peer: &Pose2, maps: &Maps, exclusion: &SelfExclusion| {
            if !wants {
                return not_computed();
            }
            let mut reply = new_reply();
            responder.reply(dict, ego, peer, maps, exclusion, &mut reply);
            reply
        };
        let mut peers = Vec::new();
        for (j, c) in contributors.iter().enumerate() {
            let Some(c) = c
                .as_ref()
                .filter(|c| wanted.peers() && j != slot && cfg.in_range(ego, &c.maps.pose))
            else {
                continue;
            };
            let peer = &c.maps.pose;
            let off = wanted.peers_without_exclusion();
            let perfect = if wanted.perfect() {
                answer(true, peer, &c.perfect().served, &cfg.planner.exclusion)
            } else {
                not_computed()
            };
            peers.push(PeerReplies {
                slot: j,
                pose: *peer,
                arrived: true,
                forecast: PerExclusion {
                    footprint: answer(true, peer, c.maps.served, &cfg.planner.exclusion),
                    off: answer(off, peer, c.maps.served, &SelfExclusion::Off),
                },
                perfect,
            });
        }
        Exchange {
            slot,
            ego_pose: *ego,
            dictionary: dict.id(),
            own: own_replies,
            own_perfect,
            peers,
        }
    }

    /// Replays episode `seed` from its exchange cache entry: stages 4 and 5 only, on the
    /// exchanges and truths a run of [`Engine::run`] wrote. Gives that run's record but for
    /// the seconds. Stops between instances once `stop` holds (the record is then partial).
    pub fn replay(
        &self,
        seed: u64,
        entry: &mut EntryReader,
        stop: &dyn Fn() -> bool,
    ) -> anyhow::Result<EpisodeRecord> {
        let gt = GroundTruth::generate(&self.scenario, seed)?;
        let sizes: Vec<usize> = self
            .sweep
            .iter()
            .map(|&n| gt.communicating(n).len())
            .collect();
        let mut record = EpisodeRecord {
            seed,
            replies: Default::default(),
            instances: Vec::new(),
            confusion: Confusion::new(gt.t_future),
            rank_curve: RankCurve::default(),
            seconds: StageSeconds::default(),
        };
        let mut budget = SendBudget::default();
        loop {
            let started = Instant::now();
            let item = entry.next_item()?;
            record.seconds.cache += since(started);
            let mut cached = match item {
                Item::Instance(i) => i,
                Item::End(confusion) => {
                    record.confusion = confusion;
                    return Ok(record);
                }
            };
            let started = Instant::now();
            if budget.frame != Some(cached.frame) {
                budget = SendBudget::new(cached.frame);
            }
            self.apply_link(&mut cached.exchange, seed, &mut budget);
            let fused_from =
                self.as_received(&cached.exchange, cached.frame, &mut record.replies)?;
            let (_, row) = self.fuse_and_score(
                (cached.frame, cached.slot, cached.vehicle),
                &fused_from,
                &cached.truth,
                (&sizes, &gt),
                &mut record.rank_curve,
            )?;
            record.seconds.fusion += since(started);
            record.seconds.instances += 1;
            record.seconds.cached_instances += 1;
            record.instances.push(row);
            if stop() {
                return Ok(record);
            }
        }
    }

    /// Reads episode `seed`'s cache entry as [`Engine::replay`] does and shows `visit` every
    /// instance once the link has decided which replies arrived, with the sizes of the
    /// communicating sets by n_com of the sweep: for comparisons that fuse the same exchanges
    /// otherwise (`--compare-liars`, [`super::liars`]).
    pub(super) fn replay_exchanges(
        &self,
        seed: u64,
        entry: &mut EntryReader,
        visit: &mut dyn FnMut(&CachedInstance, &[usize]) -> anyhow::Result<()>,
    ) -> anyhow::Result<()> {
        let gt = GroundTruth::generate(&self.scenario, seed)?;
        let sizes: Vec<usize> = self
            .sweep
            .iter()
            .map(|&n| gt.communicating(n).len())
            .collect();
        let mut budget = SendBudget::default();
        loop {
            let mut cached = match entry.next_item()? {
                Item::Instance(i) => i,
                Item::End(_) => return Ok(()),
            };
            if budget.frame != Some(cached.frame) {
                budget = SendBudget::new(cached.frame);
            }
            self.apply_link(&mut cached.exchange, seed, &mut budget);
            visit(&cached, &sizes)?;
        }
    }

    /// Which of the exchange's replies the link delivers by the deadline: the same draw as
    /// the runtime's ([`VehicleConfig::link_fate`]), keyed by the episode's seed, the frame and
    /// the two slots, and the same send-budget queue (`budget`: what each peer has sent this
    /// frame, to egos of smaller slots, as the in-process run answers them). Applied after the
    /// exchange (and after a cache replay), since the link does not change what a peer
    /// answers, only whether it arrives. The egos before this one in slot order are in every
    /// run this ego is in (the communicating sets are prefixes), so the queue is the same at
    /// every n_com.
    pub(super) fn apply_link(&self, exchange: &mut Exchange, seed: u64, budget: &mut SendBudget) {
        let cfg = &self.vehicle_cfg;
        let frame = budget.frame.unwrap_or_default();
        for p in &mut exchange.peers {
            let key = LinkKey {
                seed,
                frame: frame as u32,
                ego: exchange.slot as u32,
                peer: p.slot as u32,
            };
            let Fate::Delayed {
                round_trip_ms,
                late,
            } = cfg.link_fate(key, &exchange.ego_pose, &p.pose)
            else {
                p.arrived = false;
                continue;
            };
            if cfg.link.send_budget_bps == 0.0 {
                p.arrived = !late;
                continue;
            }
            let sent = budget.sent.entry(p.slot).or_default();
            if !late && round_trip_ms + cfg.link.queue_ms(*sent) > cfg.link.deadline_ms {
                // Dropped unsent.
                p.arrived = false;
                continue;
            }
            *sent += reply_wire_bytes(p, frame, cfg.planner.reply_encoding);
            p.arrived = !late;
        }
    }

    /// What the fusion takes, as the ego's node receives it: every peer reply decoded from
    /// the run's encoding (`--reply-encoding`), then its entropy raised by the pose uncertainty
    /// the `mate` fusion knows ([`widen_entropy`]). The exchange itself with f32 replies and
    /// exact poses or `--plain-pose-fusion`; otherwise a copy, because the exchange as
    /// answered is what the observers (the cache above all) keep: a run with another encoding
    /// or fusion replays it. Adds the arrived replies at `frame` and their bytes to `tally`.
    pub(super) fn as_received<'e>(
        &self,
        exchange: &'e Exchange,
        frame: usize,
        tally: &mut ReplyTally,
    ) -> Result<std::borrow::Cow<'e, Exchange>, EngineError> {
        let encoding = self.vehicle_cfg.planner.reply_encoding;
        let sigma = self.vehicle_cfg.fusion_pose_sigma();
        let arrived = exchange.peers.iter().filter(|p| p.arrived);
        if encoding == ReplyEncoding::F32 {
            for p in arrived {
                tally.add(reply_wire_bytes(p, frame, encoding));
            }
            if sigma.is_exact() {
                return Ok(std::borrow::Cow::Borrowed(exchange));
            }
        }
        let mut exchange = exchange.clone();
        let dict = self.set.get(exchange.dictionary)?;
        let (w, n) = (dict.waypoints_per_candidate(), dict.candidates());
        let cost = &self.vehicle_cfg.planner.cost;
        let ego = exchange.ego_pose;
        for p in &mut exchange.peers {
            if encoding != ReplyEncoding::F32 {
                let decoded = |reply: &Reply| -> Result<(Reply, u64), EngineError> {
                    if reply.candidates() == 0 {
                        return Ok((not_computed(), 0));
                    }
                    let bytes = encoding.encode(&reply_msg(p, reply, frame));
                    // What this process encoded decodes; a failure would be a bug.
                    let back = encoding.decode(&bytes, n * w)?;
                    let reply = Reply::from_parts(n, w, back.cost, back.entropy)?;
                    Ok((reply, bytes.len() as u64))
                };
                let (footprint, bytes) = decoded(&p.forecast.footprint)?;
                let (off, _) = decoded(&p.forecast.off)?;
                let (perfect, _) = decoded(&p.perfect)?;
                (p.forecast.footprint, p.forecast.off, p.perfect) = (footprint, off, perfect);
                if p.arrived {
                    tally.add(bytes);
                }
            }
            if !sigma.is_exact() {
                for reply in [
                    &mut p.forecast.footprint,
                    &mut p.forecast.off,
                    &mut p.perfect,
                ] {
                    widen_entropy(reply, dict, &ego, &p.pose, sigma, cost);
                }
            }
        }
        Ok(std::borrow::Cow::Owned(exchange))
    }

    /// Stages 4 and 5 of one instance (`at`: frame, slot and agent id of the ego): every
    /// (n_com, planner) fused and scored; `mate` at the largest n_com joins `curve`. `world`:
    /// the [`Episode`]'s sizes and ground truth.
    fn fuse_and_score(
        &self,
        at: (usize, usize, usize),
        exchange: &Exchange,
        truth: &InstanceTruth,
        world: (&[usize], &GroundTruth),
        curve: &mut RankCurve,
    ) -> Result<(Vec<Option<Fused>>, InstanceRow), mate_planner::Error> {
        let (frame, slot, vehicle) = at;
        let (sizes, gt) = world;
        let fused = self.fuse_sweep(exchange, slot, sizes)?;
        let row = InstanceRow::score(frame, slot, vehicle, truth, &fused, gt);
        if let Some(Some(largest)) = fused.last()
            && let Some(mate) = &largest.plans[Planner::Mate]
        {
            curve.add(&mate.scores, &mate.ranking, truth);
        }
        Ok((fused, row))
    }

    /// Stage 4 for every n_com of the sweep (None where the ego at `slot` does not
    /// communicate); `sizes` as [`Episode`]'s.
    fn fuse_sweep(
        &self,
        exchange: &Exchange,
        slot: usize,
        sizes: &[usize],
    ) -> Result<Vec<Option<Fused>>, mate_planner::Error> {
        self.sweep
            .iter()
            .zip(sizes)
            .map(|(&n_com, &size)| {
                (slot < size)
                    .then(|| self.fuse(exchange, n_com, exchange.heard(size)))
                    .transpose()
            })
            .collect()
    }

    /// Stage 4: every planner's fused plan at `n_com`, the ego hearing the first `heard` peers.
    pub(super) fn fuse(
        &self,
        exchange: &Exchange,
        n_com: usize,
        heard: usize,
    ) -> Result<Fused, mate_planner::Error> {
        let mut plans = PerPlanner::default();
        for planner in Planner::ALL {
            plans[planner] = self.fuse_one(exchange, planner, heard)?;
        }
        Ok(Fused {
            n_com,
            heard,
            replies: exchange.arrived(heard),
            plans,
        })
    }

    /// Stage 4 for one planner; None for keep speed, which fuses nothing.
    pub(super) fn fuse_one(
        &self,
        exchange: &Exchange,
        planner: Planner,
        heard: usize,
    ) -> Result<Option<Plan>, mate_planner::Error> {
        let contributions = exchange.contributions(planner, heard);
        if contributions.is_empty() {
            return Ok(None);
        }
        let (rule, tolerance) = planner.fusion(&self.vehicle_cfg);
        plan(rule, rule.default_epsilon(), tolerance, &contributions).map(Some)
    }
}

#[cfg(test)]
pub(super) mod tests;
