//! Planning instances and their scores, shared by `sim-server serve` and the coordinator's
//! in-process reference run, so the two can only differ in what the agents sent.
//!
//! A planning instance is one communicating, mobile ego at one perception frame k with
//! T⁻ − 1 ≤ k and k + T⁺ inside the episode, before it parks (the eligibility of
//! `sim-server export`). Each gets: does its top-1 candidate collide, the colliding share of its
//! top-10 and of all N (random), and on the same instance the oracle's top-1 (ground-truth
//! future of every vehicle), the visible-only oracle's (only the vehicles in the ego's lidar at
//! k) and the dictionary floor (every candidate collides).

use crate::collision::CollisionScorer;
use crate::groundtruth::GroundTruth;
use crate::segmentation::{future_segmentation, future_segmentation_of};
use crate::sensors::{Observation, Sensors};
use mate_planner::dictionary::waypoint_time;
use mate_planner::oracle::oracle_plan;
use mate_planner::{CostParams, DictionaryId, DictionarySet, DictionarySetParams, FusionRule};
use mate_wire::Pose2;
use mate_wire::message::{self, FrameId, PlanMsg, WirePose};
use serde::{Deserialize, Serialize};

/// k of the top-k rate.
pub const TOP_K: usize = 10;

#[derive(Debug, thiserror::Error)]
pub enum ScoreError {
    #[error(transparent)]
    Planner(#[from] mate_planner::Error),
    #[error("ranking of {got} candidates, the dictionary has {expected}")]
    Ranking { got: usize, expected: usize },
}

/// True for frames inside some ego's planning window: every communicating agent forecasts
/// then, so it can answer.
pub fn in_planning_window(gt: &GroundTruth, frame: usize) -> bool {
    frame + 1 >= gt.t_past && frame + gt.t_future < gt.frames()
}

/// True when `agent` at `frame` is a planning instance.
pub fn is_instance(gt: &GroundTruth, agent: usize, frame: usize) -> bool {
    let a = &gt.agents[agent];
    in_planning_window(gt, frame) && !a.is_static && !a.arrived_by(gt.frame_time(frame))
}

/// The observation message of the vehicle in `slot` (`vehicle`) at `frame`; `obs` keeps the
/// sensor output (its `visible` list is what the visible-only oracle uses).
pub fn observation_message(
    gt: &GroundTruth,
    sensors: &mut Sensors,
    slot_vehicle: usize,
    at: FrameId,
    obs: &mut Observation,
) -> message::Observation {
    let frame = at.frame as usize;
    sensors.observe(gt, slot_vehicle, frame, obs);
    let a = &gt.agents[slot_vehicle];
    message::Observation {
        at,
        seed: gt.seed,
        scenario: 0,
        vehicle: slot_vehicle as u32,
        length: a.length as f32,
        width: a.width as f32,
        // What the vehicle believes; the scoring keeps the truth.
        pose: WirePose::from(obs.estimate),
        hits: obs.hits.clone(),
        forecast: in_planning_window(gt, frame),
        plan: is_instance(gt, slot_vehicle, frame),
        route: None,
        speed: None,
        sent_us: 0,
        reply_deadline_us: None,
    }
}

/// The scores of one planning instance.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct InstanceScore {
    pub top1: bool,
    /// Colliding share of the top-10.
    pub top10: f64,
    /// Colliding share of all N candidates.
    pub random: f64,
    pub oracle: bool,
    pub visible_oracle: bool,
    /// Every candidate collides.
    pub floor: bool,
}

/// The reference planners' cost: the footprint cost (1.5 m circles, as the planner's) with a
/// tight d_safe = 1.25 m, since with exact maps a tight margin is the stronger reference. A
/// constant, so tuning the planner cannot move the reference (chosen in RESULTS.md, "Planner
/// choices").
pub const ORACLE_COST: CostParams = CostParams {
    theta: 0.5,
    lethal_distance: 1.0,
    safe_distance: 1.25,
    unknown_cost: 0.5,
    footprint_offset: 1.5,
};

/// Scores rankings against the ground truth. Holds the dictionary set every agent holds.
pub struct Scorer {
    set: DictionarySet,
    params: CostParams,
    rule: FusionRule,
}

impl Scorer {
    pub fn new() -> Result<Self, ScoreError> {
        Self::with_oracle_cost(ORACLE_COST)
    }

    /// A scorer whose oracles plan with `params` instead of [`ORACLE_COST`] (`coordinator
    /// eval --oracle-…`: how strong the reference is for other costs).
    pub fn with_oracle_cost(params: CostParams) -> Result<Self, ScoreError> {
        params.validate()?;
        Ok(Self {
            set: DictionarySet::new(DictionarySetParams::default())?,
            params,
            rule: FusionRule::SumCostOverEntropy,
        })
    }

    /// The oracle's plan for `agent` at `frame` with dictionary `id`: the same cost as
    /// [`Scorer::truth`]'s oracle, from the true future of every other vehicle.
    pub fn oracle_plan(
        &self,
        gt: &GroundTruth,
        agent: usize,
        frame: usize,
        id: DictionaryId,
    ) -> Result<mate_planner::Plan, ScoreError> {
        let dict = self.set.get(id)?;
        let labels = future_segmentation(gt, agent, frame);
        let grid = gt.sensors.raster.grid();
        Ok(oracle_plan(dict, grid, &labels, self.params, self.rule)?)
    }

    /// The oracles' rule and rank tolerance (the paper's Σ C / U, plain argsort).
    pub fn oracle_rule(&self) -> FusionRule {
        self.rule
    }

    /// The dictionary `id` of the set every agent holds.
    pub fn dictionary(&self, id: DictionaryId) -> Result<&mate_planner::Dictionary, ScoreError> {
        Ok(self.set.get(id)?)
    }

    pub fn oracle_cost(&self) -> CostParams {
        self.params
    }

    /// Scores `ranking` (best first) of ego `agent` at `frame`, planned with dictionary `id`;
    /// `visible` are the vehicles in the ego's lidar at `frame`.
    pub fn score(
        &self,
        gt: &GroundTruth,
        agent: usize,
        frame: usize,
        id: DictionaryId,
        ranking: &[u16],
        visible: &[usize],
    ) -> Result<InstanceScore, ScoreError> {
        self.truth(gt, agent, frame, id, visible)?.score(ranking)
    }

    /// Everything about one instance that does not depend on the ranking: which candidates
    /// collide and the reference planners' picks. Compute once, score many rankings.
    pub fn truth(
        &self,
        gt: &GroundTruth,
        agent: usize,
        frame: usize,
        id: DictionaryId,
        visible: &[usize],
    ) -> Result<InstanceTruth, ScoreError> {
        let dict = self.set.get(id)?;
        let n = dict.candidates();
        let w = dict.waypoints_per_candidate();
        let times: Vec<f64> = (0..w).map(waypoint_time).collect();
        let scorer = CollisionScorer::new(gt, agent, gt.frame_time(frame), &times);
        let mut poses: Vec<Pose2> = Vec::with_capacity(w);
        let partner: Vec<Option<u32>> = (0..n)
            .map(|i| {
                poses.clear();
                poses.extend(dict.trajectory(i).iter().map(|wp| wp.pose));
                scorer.first_collision(&poses).map(|(_, id)| id as u32)
            })
            .collect();
        let collides: Vec<bool> = partner.iter().map(Option::is_some).collect();
        let grid = gt.sensors.raster.grid();
        let oracle = oracle_plan(
            dict,
            grid,
            &future_segmentation(gt, agent, frame),
            self.params,
            self.rule,
        )?;
        let visible_labels = future_segmentation_of(gt, agent, frame, &|j| visible.contains(&j));
        let visible_oracle = oracle_plan(dict, grid, &visible_labels, self.params, self.rule)?;
        let hit = |i: Option<usize>| i.is_none_or(|i| collides.get(i).copied().unwrap_or(true));
        Ok(InstanceTruth {
            oracle: hit(oracle.best()),
            visible_oracle: hit(visible_oracle.best()),
            collides,
            partner,
        })
    }
}

/// The ranking-independent part of an instance ([`Scorer::truth`]).
#[derive(Clone, Debug, PartialEq)]
pub struct InstanceTruth {
    /// Per candidate: its rollout overlaps another vehicle's true footprint.
    pub collides: Vec<bool>,
    /// Per candidate: the vehicle its rollout hits first (None when it is clear).
    pub partner: Vec<Option<u32>>,
    pub oracle: bool,
    pub visible_oracle: bool,
}

impl InstanceTruth {
    fn hit(&self, i: usize) -> bool {
        self.collides.get(i).copied().unwrap_or(true)
    }

    /// Colliding share of all N candidates (the random-candidate rate).
    pub fn random(&self) -> f64 {
        let colliding = self.collides.iter().filter(|&&c| c).count();
        colliding as f64 / self.collides.len().max(1) as f64
    }

    /// Every candidate collides.
    pub fn floor(&self) -> bool {
        self.collides.iter().all(|&c| c)
    }

    /// Whether the best of `ranking` collides, and the colliding share of its top-k.
    pub fn top1_topk(&self, ranking: &[u16], k: usize) -> (bool, f64) {
        let k = k.min(ranking.len()).max(1);
        let top1 = ranking.first().is_none_or(|&i| self.hit(i as usize));
        let hits = ranking
            .iter()
            .take(k)
            .filter(|&&i| self.hit(i as usize))
            .count();
        (top1, hits as f64 / k as f64)
    }

    pub fn score(&self, ranking: &[u16]) -> Result<InstanceScore, ScoreError> {
        let n = self.collides.len();
        if ranking.len() != n {
            return Err(ScoreError::Ranking {
                got: ranking.len(),
                expected: n,
            });
        }
        let (top1, top10) = self.top1_topk(ranking, TOP_K);
        Ok(InstanceScore {
            top1,
            top10,
            random: self.random(),
            oracle: self.oracle,
            visible_oracle: self.visible_oracle,
            floor: self.floor(),
        })
    }
}

/// Sums over instances; rates are fractions of `instances`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Tally {
    pub instances: u64,
    pub top1: u64,
    pub top10: f64,
    pub random: f64,
    pub oracle: u64,
    pub visible_oracle: u64,
    pub floor: u64,
    pub replies: u64,
    pub payload_bytes: u64,
    pub reply_bytes: u64,
}

impl Tally {
    pub fn add(&mut self, s: &InstanceScore, replies: u32, payload_bytes: u64, reply_bytes: u64) {
        self.instances += 1;
        self.top1 += s.top1 as u64;
        self.top10 += s.top10;
        self.random += s.random;
        self.oracle += s.oracle as u64;
        self.visible_oracle += s.visible_oracle as u64;
        self.floor += s.floor as u64;
        self.replies += replies as u64;
        self.payload_bytes += payload_bytes;
        self.reply_bytes += reply_bytes;
    }

    fn rate(&self, x: f64) -> f64 {
        if self.instances == 0 {
            0.0
        } else {
            x / self.instances as f64
        }
    }

    pub fn top1_rate(&self) -> f64 {
        self.rate(self.top1 as f64)
    }
    pub fn top10_rate(&self) -> f64 {
        self.rate(self.top10)
    }
    pub fn random_rate(&self) -> f64 {
        self.rate(self.random)
    }
    pub fn oracle_rate(&self) -> f64 {
        self.rate(self.oracle as f64)
    }
    pub fn visible_oracle_rate(&self) -> f64 {
        self.rate(self.visible_oracle as f64)
    }
    pub fn floor_rate(&self) -> f64 {
        self.rate(self.floor as f64)
    }
}

/// One scored instance, as both modes record it (the rankings are what the equality test
/// compares).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InstanceRecord {
    pub episode: u32,
    pub frame: u32,
    pub slot: u32,
    pub vehicle: u32,
    /// The dictionary the ranking is of (`DictionaryId`).
    #[serde(default)]
    pub dictionary: u64,
    pub ranking: Vec<u16>,
    pub replies: u32,
    pub payload_bytes: u64,
    pub score: InstanceScore,
}

impl InstanceRecord {
    /// What a run keeps of `plan`, the plan of the agent whose vehicle is `vehicle`, scored
    /// `score`. Every run (sim-server, in-process) records its instances with it.
    pub fn of_plan(plan: PlanMsg, vehicle: usize, score: InstanceScore) -> Self {
        Self {
            episode: plan.at.episode,
            frame: plan.at.frame,
            slot: plan.agent,
            vehicle: vehicle as u32,
            dictionary: plan.dictionary,
            ranking: plan.ranking,
            replies: plan.replies,
            payload_bytes: plan.payload_bytes,
            score,
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use mate_scenario::Scenario;

    /// a drives east at a constant 8 m/s; b comes the other way 6 m to its left (two cars on
    /// one lane in opposite directions cannot be collision-free). Also serve/clock.rs's.
    pub(crate) const ONCOMING: &str = "
timing: {duration: 10}
groups:
  - {name: a, kind: car, speed: [8, 8], start: {point: [-30, 0]}, goal: {point: [30, 0]}}
  - {name: b, kind: car, speed: [8, 8], start: {point: [30, 6]}, goal: {point: [-30, 6]}}
";

    #[test]
    fn keep_speed_passes_an_oncoming_car_and_rates_stay_fractions() {
        // a drives at a constant 8 m/s, so keep speed (candidate 0) is its own ground truth.
        let sc = Scenario::from_str(ONCOMING, "oncoming.yaml").unwrap();
        let gt = GroundTruth::generate(&sc, 0).unwrap();
        let scorer = Scorer::new().unwrap();
        let set = DictionarySet::new(DictionarySetParams::default()).unwrap();
        let id = set.for_speed(8.0).id();
        let ranking: Vec<u16> = (0..80).collect();
        let mut tally = Tally::default();
        for k in 0..gt.frames() {
            if !is_instance(&gt, 0, k) {
                continue;
            }
            let s = scorer.score(&gt, 0, k, id, &ranking, &[]).unwrap();
            assert!(!s.top1, "keep speed collides at frame {k}");
            assert!(
                !s.oracle || s.floor,
                "the oracle only collides on floor instances"
            );
            tally.add(&s, 0, 0, 0);
        }
        assert!(tally.instances > 0);
        assert!(tally.random > 0.0, "no candidate swerves into b");
        for r in [tally.top1_rate(), tally.top10_rate(), tally.random_rate()] {
            assert!((0.0..=1.0).contains(&r));
        }
        assert!(scorer.score(&gt, 0, 4, id, &ranking[..3], &[]).is_err());
    }
}
