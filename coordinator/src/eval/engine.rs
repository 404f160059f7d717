//! One episode of the evaluation, every n_com of the sweep and every planner at once.
//!
//! Why at once: a vehicle's observation, forecast and maps do not depend on how many others
//! communicate (the communicating sets are nested, [`GroundTruth::communicating`]), and a
//! peer's reply to an ego depends only on the two of them. So each communicating vehicle of
//! the largest n_com forecasts once per frame, each peer answers each ego once per
//! self-exclusion mode, and each (n_com, planner) only re-fuses a subset of those replies.
//! Every planner is then scored on the very same instances, so the ablations are paired.
//!
//! The arithmetic is the runtime's own: [`Vehicle`] for history, forecast and maps, the
//! planner crate's [`Responder`] and [`plan`] for replies and fusion, [`Scorer`] for the
//! collisions. The in-process reference run ([`crate::reference`]) and the distributed run
//! produce the `mate` planner's rankings for one n_com; a test checks that this engine gives
//! the same.

use super::explain::{Decision, InstanceKey};
use mate_agent::quality::Confusion;
use mate_agent::vehicle::{ForecastModel, Vehicle, VehicleConfig};
use mate_planner::distance::DistanceTransform;
use mate_planner::fusion::plan;
use mate_planner::sampling::sample_reply;
use mate_planner::{
    CostParams, DictionaryId, DictionarySet, Forecast, FusionRule, Maps, Occupancy, PlannerConfig,
    Reply, Responder, SelfExclusion,
};
use mate_scenario::Scenario;
use mate_sim::scoring::{InstanceTruth, Scorer, TOP_K, observation_message};
use mate_sim::segmentation::future_segmentation_of;
use mate_sim::{GroundTruth, Observation, Sensors};
use mate_wire::defaults::T_FUTURE;
use mate_wire::message::FrameId;
use mate_wire::{Class, Pose2};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use std::time::Instant;

/// A planner of the evaluation tables: who contributes to the fused cost and how. Each
/// ablation changes one thing of `mate`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Planner {
    /// What `agent run` does by default: the ego's map and every peer in radio range, the
    /// default fusion rule with its rank tolerance, footprint self-exclusion.
    Mate,
    /// The paper's eq. 6 as written: Σ C/U, plain argsort, same contributors.
    PaperEq6,
    /// `mate` without the rank tolerance (plain argsort).
    NoTolerance,
    /// `mate` with self-exclusion off: peers' maps still hold the querying ego.
    NoExclusion,
    /// `mate` with the ego's own map only: no exchange.
    EgoOnly,
    /// `mate` with every contributor's forecast replaced by the true future of what it sees
    /// now (itself and the vehicles in its lidar): exchange with a perfect forecaster.
    PerfectForecast,
    /// No map at all: always the dictionary's first candidate (keep speed). What the rank
    /// tolerance falls back to; shows how much a family rewards doing nothing.
    KeepSpeed,
}

impl Planner {
    /// Position in [`Planner::ALL`] (and in every instance's outcomes).
    pub fn index(self) -> usize {
        self as usize
    }

    pub const ALL: [Planner; 7] = [
        Planner::Mate,
        Planner::PaperEq6,
        Planner::NoTolerance,
        Planner::NoExclusion,
        Planner::EgoOnly,
        Planner::PerfectForecast,
        Planner::KeepSpeed,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Self::Mate => "mate",
            Self::PaperEq6 => "paper-eq6",
            Self::NoTolerance => "no-tolerance",
            Self::NoExclusion => "no-exclusion",
            Self::EgoOnly => "ego-only",
            Self::PerfectForecast => "perfect-forecast",
            Self::KeepSpeed => "keep-speed",
        }
    }

    /// Rule and rank tolerance, from the runtime's configuration.
    fn fusion(self, cfg: &VehicleConfig) -> (FusionRule, f32) {
        match self {
            Self::PaperEq6 => (FusionRule::SumCostOverEntropy, 0.0),
            Self::NoTolerance => (cfg.planner.rule, 0.0),
            _ => (cfg.planner.rule, cfg.planner.tolerance),
        }
    }

    fn exclusion(self) -> Exclusion {
        match self {
            Self::NoExclusion => Exclusion::Off,
            _ => Exclusion::Footprint,
        }
    }
}

/// The two self-exclusion modes replies are computed in (index into per-peer reply arrays).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Exclusion {
    Footprint = 0,
    Off = 1,
}

/// Wall time per stage, summed over an episode.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StageSeconds {
    /// History, forecaster and maps of every communicating vehicle.
    pub forecast: f64,
    /// Replies of every peer to every ego and the fusion of every (n_com, planner).
    pub exchange: f64,
    /// Collision checks and reference planners (oracles), once per instance.
    pub scoring: f64,
    /// The perfect-forecast planner's ground-truth maps (diagnostic, not part of MATE).
    pub perfect_maps: f64,
    pub agent_frames: u64,
    pub instances: u64,
}

impl StageSeconds {
    pub fn add(&mut self, o: &StageSeconds) {
        self.forecast += o.forecast;
        self.exchange += o.exchange;
        self.scoring += o.scoring;
        self.perfect_maps += o.perfect_maps;
        self.agent_frames += o.agent_frames;
        self.instances += o.instances;
    }
}

/// What one planner did on one instance at one n_com.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Outcome {
    pub top1: bool,
    /// Colliding share of the top-k ([`TOP_K`]).
    pub topk: f32,
    /// The scenario group of the vehicle the top-1 candidate hits first.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub partner: Option<String>,
}

impl Outcome {
    fn of(truth: &InstanceTruth, ranking: &[u16], gt: &GroundTruth) -> Self {
        let (top1, topk) = truth.top1_topk(ranking, TOP_K);
        let partner = ranking
            .first()
            .and_then(|&i| truth.partner[i as usize])
            .map(|id| gt.agents[id as usize].group.clone());
        Self {
            top1,
            topk: topk as f32,
            partner,
        }
    }
}

/// One ego at one frame, scored for every n_com at which it communicates.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InstanceRow {
    pub frame: u32,
    pub vehicle: u32,
    /// Its position in the communication order: it communicates at every n_com > rank.
    pub rank: u32,
    pub random: f32,
    pub oracle: bool,
    pub visible_oracle: bool,
    pub floor: bool,
    /// Per n_com of the sweep (None where the ego does not communicate): replies it fused.
    pub replies: Vec<Option<u32>>,
    /// Per n_com of the sweep, per planner: the outcome.
    pub outcomes: Vec<Option<Vec<Outcome>>>,
}

/// Mean over instances of the fused cost and of collisions at each rank position, for the
/// `mate` planner at the largest n_com (the paper's rank-versus-cost figure). Costs are
/// normalised per instance by the largest finite F, so instances with many and few
/// contributors share one scale.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RankCurve {
    pub instances: u64,
    pub cost_sum: Vec<f64>,
    pub collisions: Vec<u64>,
}

impl RankCurve {
    fn add(&mut self, scores: &[f32], ranking: &[usize], truth: &InstanceTruth) {
        let n = ranking.len();
        if self.cost_sum.len() != n {
            self.cost_sum = vec![0.0; n];
            self.collisions = vec![0; n];
        }
        let max = scores
            .iter()
            .copied()
            .filter(|s| s.is_finite())
            .fold(0f32, f32::max);
        let scale = if max > 0.0 { 1.0 / max as f64 } else { 0.0 };
        for (r, &i) in ranking.iter().enumerate() {
            self.cost_sum[r] += scores[i] as f64 * scale;
            self.collisions[r] += truth.collides[i] as u64;
        }
        self.instances += 1;
    }

    pub fn merge(&mut self, o: &RankCurve) {
        if self.cost_sum.is_empty() {
            *self = o.clone();
            return;
        }
        for (a, b) in self.cost_sum.iter_mut().zip(&o.cost_sum) {
            *a += b;
        }
        for (a, b) in self.collisions.iter_mut().zip(&o.collisions) {
            *a += b;
        }
        self.instances += o.instances;
    }
}

/// Everything one episode contributes to the evaluation (one line of `episodes.jsonl`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EpisodeRecord {
    pub seed: u64,
    pub instances: Vec<InstanceRow>,
    /// Forecast confusion of every communicating vehicle at every instance frame.
    pub confusion: Confusion,
    pub rank_curve: RankCurve,
    pub seconds: StageSeconds,
}

/// One planning instance as pictures show it (`bev.png`): the ego's forecast, own cost map and
/// entropy map at the last forecast frame t = T⁺, its candidates and their fused cost under the
/// `mate` planner at the largest n_com. Planes are S × S row-major in the ego's grid (row 0 far
/// front, column 0 far left). Kept in memory only, not in `episodes.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Picture {
    pub seed: u64,
    pub frame: u32,
    pub vehicle: u32,
    pub n_com: usize,
    /// Peer replies fused into `scores`.
    pub replies: u32,
    pub grid: mate_wire::BevGrid,
    /// The forecast frame of the planes (0-based; T⁺ − 1).
    pub t: usize,
    /// max(P_ego, P_allo) at frame `t`.
    pub forecast: Vec<f32>,
    /// C^t of the ego's own map (others only, as the ego fuses it).
    pub cost: Vec<f32>,
    /// U^t.
    pub entropy: Vec<f32>,
    /// Ego-frame waypoint positions (x forward, y left, metres), candidate-major.
    pub positions: Vec<[f32; 2]>,
    pub waypoints: usize,
    /// Fused cost F per candidate (may be infinite).
    pub scores: Vec<f32>,
    /// The `mate` planner's ranking (best first).
    pub ranking: Vec<usize>,
}

/// The reference run's error: both wrap the same vehicle, generation, scoring and planner errors.
pub use crate::reference::ReferenceError as EngineError;

/// The fixed parts of an evaluation of one family.
pub struct Engine {
    pub scenario: Scenario,
    /// n_com values, ascending.
    pub sweep: Vec<usize>,
    model: Arc<dyn ForecastModel>,
    vehicle_cfg: VehicleConfig,
    set: Arc<DictionarySet>,
    scorer: Scorer,
}

/// One communicating vehicle's contribution at the current frame.
struct Contributor {
    pose: Pose2,
    /// Perfect-forecast maps: served (every class) and own (others only).
    perfect: Option<(Maps, Maps)>,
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
        Ok(self.run(seed, Capture::None)?.record)
    }

    /// Every planner's decision at every n_com on one instance of episode `seed` (stops after
    /// its frame); empty when that vehicle does not plan at that frame.
    pub fn explain(&self, seed: u64, key: InstanceKey) -> Result<Vec<Decision>, EngineError> {
        Ok(self.run(seed, Capture::Explain(key))?.decisions)
    }

    /// Runs episode `seed` and captures a [`Picture`] at the largest n_com: the first instance
    /// where the exchange avoided a collision the ego-only map chose, else the first instance
    /// with at least one reply.
    pub fn episode_with_picture(
        &self,
        seed: u64,
    ) -> Result<(EpisodeRecord, Option<Picture>), EngineError> {
        let run = self.run(seed, Capture::Picture)?;
        Ok((run.record, run.picture))
    }

    /// Only the [`Picture`] of episode `seed` (stops at the first telling instance).
    pub fn picture(&self, seed: u64) -> Result<Option<Picture>, EngineError> {
        Ok(self.run(seed, Capture::PictureOnly)?.picture)
    }

    fn run(&self, seed: u64, capture: Capture) -> Result<Run, EngineError> {
        // `picture` is a telling instance, `fallback` the first with a reply (see below).
        let mut picture: Option<Picture> = None;
        let mut fallback: Option<Picture> = None;
        let gt = GroundTruth::generate(&self.scenario, seed)?;
        let max_n = self.sweep.last().copied().unwrap_or(0);
        let comm = gt.communicating(max_n);
        let mut decisions = Vec::new();
        let explained = match capture {
            Capture::Explain(key) => Some((
                key.frame as usize,
                key.vehicle
                    .map_or(comm.first().copied(), |v| Some(v as usize)),
            )),
            _ => None,
        };
        // The sets are nested prefixes of `comm`: slot s talks at n_com when s < size(n_com).
        let sizes: Vec<usize> = self
            .sweep
            .iter()
            .map(|&n| gt.communicating(n).len())
            .collect();
        let mut vehicles = (0..comm.len() as u32)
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
        let mut sensors = Sensors::new(&self.scenario.sensors);
        let mut observations = vec![Observation::default(); comm.len()];
        let mut confusion = Confusion::new(gt.t_future);
        let mut rank_curve = RankCurve::default();
        let mut seconds = StageSeconds::default();
        let mut rows = Vec::new();
        let mut responder = Responder::new();
        let mut edt = DistanceTransform::new();
        let grid = cfg.grid;
        for k in 0..gt.frames() {
            if explained.is_some_and(|(frame, _)| k > frame) {
                break;
            }
            let at = FrameId {
                episode: 0,
                frame: k as u32,
            };
            // Observe, forecast, build maps.
            let started = Instant::now();
            let mut queries = Vec::new();
            for (slot, &vehicle) in comm.iter().enumerate() {
                let msg =
                    observation_message(&gt, &mut sensors, vehicle, at, &mut observations[slot]);
                if let Some(q) = vehicles[slot].on_observation(&msg)? {
                    queries.push((slot, q));
                }
                if msg.forecast {
                    seconds.agent_frames += 1;
                }
            }
            seconds.forecast += started.elapsed().as_secs_f64();
            for &(slot, _) in &queries {
                if let Some(state) = vehicles[slot].frame_state() {
                    let labels = mate_sim::segmentation::future_segmentation(&gt, comm[slot], k);
                    confusion.add(state.forecast.data(), &labels);
                }
            }
            if queries.is_empty() {
                continue;
            }
            // Perfect-forecast maps of every vehicle with maps this frame.
            let started = Instant::now();
            let mut contributors: Vec<Option<Contributor>> = Vec::with_capacity(comm.len());
            for (slot, v) in vehicles.iter().enumerate() {
                let Some(state) = v.frame_state().filter(|s| s.at == at) else {
                    contributors.push(None);
                    continue;
                };
                let visible = &observations[slot].visible;
                let labels = future_segmentation_of(&gt, comm[slot], k, &|j| visible.contains(&j));
                let truth = Forecast::from_labels(grid, &labels)?;
                let served =
                    Maps::build(&truth, cfg.planner.cost, Occupancy::EgoAndAllo, &mut edt)?;
                let own = Maps::build(&truth, cfg.planner.cost, Occupancy::AlloOnly, &mut edt)?;
                contributors.push(Some(Contributor {
                    pose: state.pose,
                    perfect: Some((served, own)),
                }));
            }
            seconds.perfect_maps += started.elapsed().as_secs_f64();

            for (slot, q) in queries {
                let started = Instant::now();
                let vehicle = comm[slot];
                let id = DictionaryId(q.dictionary);
                let truth = self
                    .scorer
                    .truth(&gt, vehicle, k, id, &observations[slot].visible)?;
                seconds.scoring += started.elapsed().as_secs_f64();
                seconds.instances += 1;

                let started = Instant::now();
                let dict = self.set.get(id)?;
                let ego = q.pose.pose();
                let (n_cand, w) = (dict.candidates(), dict.waypoints_per_candidate());
                let identity: Vec<u16> = (0..n_cand as u16).collect();
                let Some(own_state) = vehicles[slot].frame_state() else {
                    continue;
                };
                // The ego's own contributions: forecast (self-excluded or not) and perfect.
                let mut own = [Reply::new(n_cand, w), Reply::new(n_cand, w)];
                sample_reply(
                    dict,
                    &ego,
                    &ego,
                    own_state.own,
                    &mut own[Exclusion::Footprint as usize],
                );
                sample_reply(
                    dict,
                    &ego,
                    &ego,
                    own_state.served,
                    &mut own[Exclusion::Off as usize],
                );
                let mut own_perfect = Reply::new(n_cand, w);
                if let Some(Some(Contributor {
                    perfect: Some((_, own_maps)),
                    ..
                })) = contributors.get(slot)
                {
                    sample_reply(dict, &ego, &ego, own_maps, &mut own_perfect);
                }
                // Every peer in radio range answers once per mode.
                struct PeerReplies {
                    rank: usize,
                    forecast: [Reply; 2],
                    perfect: Reply,
                }
                let mut peers: Vec<PeerReplies> = Vec::new();
                for (j, v) in vehicles.iter().enumerate() {
                    if j == slot {
                        continue;
                    }
                    let (Some(state), Some(Some(c))) = (v.frame_state(), contributors.get(j))
                    else {
                        continue;
                    };
                    if state.at != at || ego.distance(&c.pose) > cfg.radio_range {
                        continue;
                    }
                    let mut forecast = [Reply::new(n_cand, w), Reply::new(n_cand, w)];
                    responder.reply(
                        dict,
                        &ego,
                        &c.pose,
                        state.served,
                        &cfg.planner.exclusion,
                        &mut forecast[Exclusion::Footprint as usize],
                    );
                    responder.reply(
                        dict,
                        &ego,
                        &c.pose,
                        state.served,
                        &SelfExclusion::Off,
                        &mut forecast[Exclusion::Off as usize],
                    );
                    let mut perfect = Reply::new(n_cand, w);
                    if let Some((served, _)) = &c.perfect {
                        responder.reply(
                            dict,
                            &ego,
                            &c.pose,
                            served,
                            &cfg.planner.exclusion,
                            &mut perfect,
                        );
                    }
                    peers.push(PeerReplies {
                        rank: j,
                        forecast,
                        perfect,
                    });
                }
                let explaining = explained == Some((k, Some(vehicle)));
                let name_of = |slot: usize| {
                    let v = comm[slot];
                    format!("{} (vehicle {v})", gt.agents[v].group)
                };
                // Fuse per n_com and planner.
                let mut replies = Vec::with_capacity(self.sweep.len());
                let mut outcomes = Vec::with_capacity(self.sweep.len());
                for (si, &n) in self.sweep.iter().enumerate() {
                    if slot >= sizes[si] {
                        replies.push(None);
                        outcomes.push(None);
                        continue;
                    }
                    let heard: Vec<&PeerReplies> =
                        peers.iter().filter(|p| p.rank < sizes[si]).collect();
                    replies.push(Some(heard.len() as u32));
                    let mut per_planner = Vec::with_capacity(Planner::ALL.len());
                    let mut mate_at_largest = None;
                    for planner in Planner::ALL {
                        if planner == Planner::KeepSpeed {
                            per_planner.push(Outcome::of(&truth, &identity, &gt));
                            continue;
                        }
                        let mode = planner.exclusion() as usize;
                        let mut contributions: Vec<&Reply> = Vec::with_capacity(heard.len() + 1);
                        match planner {
                            Planner::PerfectForecast => {
                                contributions.push(&own_perfect);
                                contributions.extend(heard.iter().map(|p| &p.perfect));
                            }
                            Planner::EgoOnly | Planner::KeepSpeed => contributions.push(&own[mode]),
                            _ => {
                                contributions.push(&own[mode]);
                                contributions.extend(heard.iter().map(|p| &p.forecast[mode]));
                            }
                        }
                        let (rule, tolerance) = planner.fusion(cfg);
                        let fused = plan(rule, rule.default_epsilon(), tolerance, &contributions)?;
                        let ranking: Vec<u16> = fused.ranking.iter().map(|&i| i as u16).collect();
                        per_planner.push(Outcome::of(&truth, &ranking, &gt));
                        if explaining {
                            // Names in fusion order: the ego's own map, then the peers heard.
                            let mut names = vec![format!("own map, {}", name_of(slot))];
                            if contributions.len() > 1 {
                                names.extend(heard.iter().map(|h| name_of(h.rank)));
                            }
                            decisions.push(Decision::new(
                                n,
                                planner,
                                &fused,
                                &truth.collides,
                                dict,
                                &contributions,
                                &names,
                            ));
                        }
                        if planner == Planner::Mate && Some(&n) == self.sweep.last() {
                            rank_curve.add(&fused.scores, &fused.ranking, &truth);
                            let pictured =
                                matches!(capture, Capture::Picture | Capture::PictureOnly);
                            if pictured && picture.is_none() && !heard.is_empty() {
                                mate_at_largest = Some(fused);
                            }
                        }
                    }
                    // The picture: preferably an instance where the exchange avoided the
                    // collision the ego's own map would have chosen, else the first with a reply.
                    if let Some(fused) = mate_at_largest.take() {
                        let top1 = |p: Planner| per_planner[p.index()].top1;
                        let telling = !top1(Planner::Mate) && top1(Planner::EgoOnly);
                        if telling || fallback.is_none() {
                            let t = T_FUTURE - 1;
                            let fc = own_state.forecast;
                            let forecast = fc
                                .plane(t, Class::Ego)
                                .iter()
                                .zip(fc.plane(t, Class::Allo))
                                .map(|(a, b)| a.max(*b))
                                .collect();
                            let shot = Picture {
                                seed,
                                frame: k as u32,
                                vehicle: vehicle as u32,
                                n_com: n,
                                replies: heard.len() as u32,
                                grid: *own_state.own.grid(),
                                t,
                                forecast,
                                cost: own_state.own.cost_map().cost(t).to_vec(),
                                entropy: own_state.own.entropy_map().frame(t).to_vec(),
                                positions: dict.positions_f32().to_vec(),
                                waypoints: w,
                                scores: fused.scores,
                                ranking: fused.ranking,
                            };
                            if telling {
                                picture = Some(shot);
                            } else {
                                fallback = Some(shot);
                            }
                        }
                    }
                    outcomes.push(Some(per_planner));
                }
                seconds.exchange += started.elapsed().as_secs_f64();
                rows.push(InstanceRow {
                    frame: k as u32,
                    vehicle: vehicle as u32,
                    rank: slot as u32,
                    random: truth.random() as f32,
                    oracle: truth.oracle,
                    visible_oracle: truth.visible_oracle,
                    floor: truth.floor(),
                    replies,
                    outcomes,
                });
                if capture == Capture::PictureOnly && picture.is_some() {
                    break;
                }
            }
            if capture == Capture::PictureOnly && picture.is_some() {
                break;
            }
        }
        let record = EpisodeRecord {
            seed,
            instances: rows,
            confusion,
            rank_curve,
            seconds,
        };
        Ok(Run {
            record,
            picture: picture.or(fallback),
            decisions,
        })
    }
}

/// What [`Engine::run`] captures besides the record: a [`Picture`] (and whether it stops once
/// it has one), or the decisions on one instance (and stops after its frame).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Capture {
    None,
    Picture,
    PictureOnly,
    Explain(InstanceKey),
}

/// One run of [`Engine::run`].
struct Run {
    record: EpisodeRecord,
    picture: Option<Picture>,
    decisions: Vec<Decision>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use mate_agent::forecaster::ForecasterError;
    use mate_sim::scoring::ORACLE_COST;
    use mate_wire::{BevGrid, Class};

    /// A forecaster that always sees one car 8 m ahead and 2 m left: cheap and deterministic,
    /// yet it gives every contributor a different cost per candidate.
    struct Fixed(Forecast);

    impl ForecastModel for Fixed {
        fn predict(&self, _: &[f32]) -> Result<Forecast, ForecasterError> {
            Ok(self.0.clone())
        }
    }

    fn model() -> Arc<dyn ForecastModel> {
        let grid = BevGrid::default();
        let cells = grid.cells();
        let mut labels = vec![Class::Null as u8; 5 * cells];
        for t in 0..5 {
            grid.fill_box(
                &Pose2::new(8.0, 2.0, 0.3),
                4.5,
                1.8,
                Class::Allo as u8,
                &mut labels[t * cells..(t + 1) * cells],
            );
        }
        Arc::new(Fixed(Forecast::from_labels(grid, &labels).unwrap()))
    }

    const FOUR_CARS: &str = "
timing: {duration: 8}
communication: {n_com: [1, 3]}
groups:
  - {name: traffic, kind: car, count: 4, speed: [6, 9], start: {circle: {center: [0, 0], radius: 25}}, goal: {across: {center: [0, 0], radius: 25, spread_deg: 60}}}
";

    #[test]
    fn mate_matches_the_reference_run_and_ablations_are_paired() {
        let sc = Scenario::from_str(FOUR_CARS, "four.yaml").unwrap();
        let engine = Engine::new(
            sc.clone(),
            vec![3, 1],
            model(),
            PlannerConfig::default(),
            ORACLE_COST,
        )
        .unwrap();
        assert_eq!(engine.sweep, vec![1, 3]);
        let seed = 7;
        let rec = engine.episode(seed).unwrap();
        assert!(!rec.instances.is_empty());
        for (si, n) in [(0, 1), (1, 3)] {
            let reference =
                crate::reference::run(&sc, 1, seed, n, &engine.vehicle_cfg, model(), &mut |_| {})
                    .unwrap();
            let ours: Vec<_> = rec
                .instances
                .iter()
                .filter_map(|i| {
                    let o = i.outcomes[si].as_ref()?;
                    Some((i.frame, i.vehicle, o[0].top1))
                })
                .collect();
            let theirs: Vec<_> = reference
                .instances
                .iter()
                .map(|i| (i.frame, i.vehicle, i.score.top1))
                .collect();
            assert_eq!(ours, theirs, "n_com {n}");
            assert!(!ours.is_empty());
        }
        for inst in &rec.instances {
            // At n_com = 1 nobody answers, so exchange equals the ego alone.
            if let Some(o) = &inst.outcomes[0] {
                assert_eq!(inst.replies[0], Some(0));
                assert_eq!(o[0], o[Planner::EgoOnly.index()]);
            }
            // Every planner was scored on every instance it exists at, and a top-1 collision
            // names the group it hit (the only one here).
            for o in inst.outcomes.iter().flatten() {
                assert_eq!(o.len(), Planner::ALL.len());
                for outcome in o {
                    let expected = outcome.top1.then(|| "traffic".to_string());
                    assert_eq!(outcome.partner, expected);
                }
            }
        }
        assert!(rec.seconds.instances as usize == rec.instances.len());
    }

    #[test]
    fn an_explained_instance_shows_the_decisions_the_episode_scored() {
        let sc = Scenario::from_str(FOUR_CARS, "four.yaml").unwrap();
        let engine = Engine::new(
            sc,
            vec![1, 3],
            model(),
            PlannerConfig::default(),
            ORACLE_COST,
        )
        .unwrap();
        let seed = 7;
        let rec = engine.episode(seed).unwrap();
        // An instance with replies at n_com = 3, so peers show among the contributors.
        let inst = rec
            .instances
            .iter()
            .find(|i| i.replies[1].is_some_and(|r| r > 0))
            .expect("an instance with replies");
        let key = InstanceKey {
            frame: inst.frame,
            vehicle: Some(inst.vehicle),
        };
        let decisions = engine.explain(seed, key).unwrap();
        for (si, n) in [(0, 1), (1, 3)] {
            let Some(outcomes) = &inst.outcomes[si] else {
                continue;
            };
            let at_n: Vec<&Decision> = decisions.iter().filter(|d| d.n_com == n).collect();
            // Every planner with a fused cost, once; keep speed has none.
            let planners: Vec<Planner> = at_n.iter().map(|d| d.planner).collect();
            let expected: Vec<Planner> = Planner::ALL
                .into_iter()
                .filter(|&p| p != Planner::KeepSpeed)
                .collect();
            assert_eq!(planners, expected, "n_com {n}");
            for d in at_n {
                assert_eq!(d.best[0].collides, outcomes[d.planner.index()].top1);
                let peers = if d.planner == Planner::EgoOnly {
                    0
                } else {
                    inst.replies[si].unwrap() as usize
                };
                assert_eq!(d.contributors.len(), 1 + peers, "{:?}", d.planner);
                assert!(d.contributors[0].0.starts_with("own map"));
            }
        }
        // A vehicle that never plans there has nothing to explain.
        let none = InstanceKey {
            frame: 0,
            vehicle: Some(inst.vehicle),
        };
        assert!(engine.explain(seed, none).unwrap().is_empty());
    }
}
