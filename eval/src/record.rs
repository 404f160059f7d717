//! What one episode contributes to the evaluation, one line of `episodes.jsonl`: every
//! instance scored per n_com and planner, the forecast confusion, the rank curve and the time
//! per stage.

use super::engine::Fused;
use super::planner::{PerPlanner, Planner};
use mate_agent::quality::Confusion;
use mate_agent::vehicle::VehicleTimes;
use mate_sim::GroundTruth;
use mate_sim::scoring::{InstanceTruth, TOP_K};
use serde::{Deserialize, Serialize};

/// Wall time per stage, summed over an episode.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StageSeconds {
    /// Sensing, history, forecaster and maps of every communicating vehicle.
    pub forecast: f64,
    /// The vehicles' own share of `forecast`: input, forecaster and maps (the rest is the
    /// simulator's sensing).
    #[serde(default)]
    pub vehicles: VehicleTimes,
    /// Every ego's own map sampled and every peer's replies to it (both self-exclusion modes
    /// and the perfect forecast's).
    pub replies: f64,
    /// The fusion of every (n_com, planner) and the scoring of its ranking.
    pub fusion: f64,
    /// Collision checks and reference planners (oracles), once per instance.
    pub scoring: f64,
    /// The perfect-forecast planner's ground-truth maps (diagnostic, not part of MATE).
    pub perfect_maps: f64,
    /// Writing an episode to the exchange cache, or reading it back ([`super::cache`]).
    pub cache: f64,
    pub agent_frames: u64,
    pub instances: u64,
    /// Of `instances`, those replayed from the exchange cache (no forecast, replies or
    /// collision checks of their own).
    pub cached_instances: u64,
}

impl StageSeconds {
    pub fn add(&mut self, o: &StageSeconds) {
        self.forecast += o.forecast;
        self.vehicles.add(&o.vehicles);
        self.replies += o.replies;
        self.fusion += o.fusion;
        self.scoring += o.scoring;
        self.perfect_maps += o.perfect_maps;
        self.cache += o.cache;
        self.agent_frames += o.agent_frames;
        self.instances += o.instances;
        self.cached_instances += o.cached_instances;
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
    pub(super) fn of(truth: &InstanceTruth, ranking: &[u16], gt: &GroundTruth) -> Self {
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
    /// Its slot in the communication order: it communicates at every n_com > slot.
    pub slot: u32,
    pub random: f32,
    pub oracle: bool,
    pub visible_oracle: bool,
    pub floor: bool,
    /// Per n_com of the sweep, in its order; None where the ego does not communicate.
    pub per_n_com: Vec<Option<Planned>>,
}

/// One instance at one n_com: the replies the ego fused and what every planner did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Planned {
    pub replies: u32,
    pub outcomes: PerPlanner<Outcome>,
}

impl InstanceRow {
    /// The last stage: every planner's ranking at every n_com scored against the truth.
    pub(super) fn score(
        frame: usize,
        slot: usize,
        vehicle: usize,
        truth: &InstanceTruth,
        fused: &[Option<Fused>],
        gt: &GroundTruth,
    ) -> Self {
        // Keep speed fuses nothing: dictionary order.
        let keep_speed: Vec<u16> = (0..truth.collides.len() as u16).collect();
        let planned = |f: &Fused| Planned {
            replies: f.replies as u32,
            outcomes: PerPlanner::from_fn(|p| match &f.plans[p] {
                Some(plan) => {
                    let ranking: Vec<u16> = plan.ranking.iter().map(|&i| i as u16).collect();
                    Outcome::of(truth, &ranking, gt)
                }
                None => Outcome::of(truth, &keep_speed, gt),
            }),
        };
        Self {
            frame: frame as u32,
            vehicle: vehicle as u32,
            slot: slot as u32,
            random: truth.random() as f32,
            oracle: truth.oracle,
            visible_oracle: truth.visible_oracle,
            floor: truth.floor(),
            per_n_com: fused.iter().map(|f| f.as_ref().map(planned)).collect(),
        }
    }

    /// What the ego did at position `pos` of the sweep (None where it does not communicate).
    pub fn at(&self, pos: usize) -> Option<&Planned> {
        self.per_n_com.get(pos)?.as_ref()
    }

    /// `planner`'s outcome at position `pos` of the sweep.
    pub fn outcome(&self, pos: usize, planner: Planner) -> Option<&Outcome> {
        Some(&self.at(pos)?.outcomes[planner])
    }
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
    pub(super) fn add(&mut self, scores: &[f32], ranking: &[usize], truth: &InstanceTruth) {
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

/// Peer replies that arrived at the largest n_com and their payload bytes, in the run's
/// reply encoding.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ReplyTally {
    pub replies: u64,
    pub bytes: u64,
}

impl ReplyTally {
    pub fn add(&mut self, bytes: u64) {
        self.replies += 1;
        self.bytes += bytes;
    }

    pub fn merge(&mut self, o: &ReplyTally) {
        self.replies += o.replies;
        self.bytes += o.bytes;
    }

    /// Mean payload bytes per reply, None without replies.
    pub fn mean_bytes(&self) -> Option<f64> {
        (self.replies > 0).then(|| self.bytes as f64 / self.replies as f64)
    }
}

/// Everything one episode contributes to the evaluation (one line of `episodes.jsonl`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EpisodeRecord {
    pub seed: u64,
    pub instances: Vec<InstanceRow>,
    /// Absent in stores from before it was counted.
    #[serde(default)]
    pub replies: ReplyTally,
    /// Forecast confusion of every communicating vehicle at every instance frame.
    pub confusion: Confusion,
    pub rank_curve: RankCurve,
    pub seconds: StageSeconds,
}
