//! Collision scoring of candidate trajectories (docs/design.md, "Metrics"): a candidate
//! collides when the ego's footprint at any waypoint overlaps any other agent's ground-truth
//! footprint at the waypoint's time (poses interpolated between sim steps). Exact footprints,
//! no clearance; buildings are not scored (they are not agents, see `segmentation`).

use crate::footprint::Obb;
use crate::groundtruth::GroundTruth;
use mate_wire::Pose2;

/// Scores many candidates of one ego at one time against the same waypoint times: the other
/// agents' footprints are interpolated once, then each candidate costs only its overlap tests.
#[derive(Clone, Debug)]
pub struct CollisionScorer {
    origin: Pose2,
    length: f64,
    width: f64,
    /// `others[j]`: footprints of every other agent at waypoint time j.
    others: Vec<Vec<(usize, Obb)>>,
}

impl CollisionScorer {
    /// `times` are waypoint offsets in seconds after `t0`.
    pub fn new(gt: &GroundTruth, ego: usize, t0: f64, times: &[f64]) -> Self {
        let me = &gt.agents[ego];
        let others = times
            .iter()
            .map(|&dt| {
                gt.agents
                    .iter()
                    .enumerate()
                    .filter(|&(j, _)| j != ego)
                    .map(|(j, a)| (j, a.footprint(&gt.pose_at(j, t0 + dt))))
                    .collect()
            })
            .collect();
        Self {
            origin: gt.pose_at(ego, t0),
            length: me.length,
            width: me.width,
            others,
        }
    }

    /// Number of waypoint times this scorer was built for.
    pub fn waypoints(&self) -> usize {
        self.others.len()
    }

    /// First (waypoint index, agent id) where the candidate overlaps another agent.
    /// `waypoints[j]` is the ego pose at time j, in the ego frame at t0; extra waypoints
    /// beyond the scorer's times are ignored.
    pub fn first_collision(&self, waypoints: &[Pose2]) -> Option<(usize, usize)> {
        for (j, (wp, others)) in waypoints.iter().zip(&self.others).enumerate() {
            let ego = Obb::new(&self.origin.compose(wp), self.length, self.width);
            if let Some(&(id, _)) = others.iter().find(|(_, b)| ego.overlaps(b)) {
                return Some((j, id));
            }
        }
        None
    }

    pub fn collides(&self, waypoints: &[Pose2]) -> bool {
        self.first_collision(waypoints).is_some()
    }
}

/// Whether a candidate of `ego` planned at `t0` collides: `waypoints` are (time offset in
/// seconds, pose in the ego frame at t0). For many candidates with shared times use
/// [`CollisionScorer`].
pub fn candidate_collides(
    gt: &GroundTruth,
    ego: usize,
    t0: f64,
    waypoints: &[(f64, Pose2)],
) -> bool {
    let origin = gt.pose_at(ego, t0);
    let me = &gt.agents[ego];
    waypoints.iter().any(|(dt, wp)| {
        let ego_box = Obb::new(&origin.compose(wp), me.length, me.width);
        gt.agents
            .iter()
            .enumerate()
            .any(|(j, a)| j != ego && ego_box.overlaps(&a.footprint(&gt.pose_at(j, t0 + dt))))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use mate_scenario::Scenario;

    fn crossing() -> GroundTruth {
        // Ego drives east at 10 m/s; a car drives north through (30, 0) and passes it safely.
        let text = "
timing: {duration: 8}
groups:
  - {name: ego, kind: car, speed: [10, 10], start: {point: [0, 0]}, goal: {point: [70, 0]}}
  - {name: cross, kind: car, speed: [10, 10], delay: [0, 0], start: {point: [30, -40]}, goal: {point: [30, 40]}}
";
        GroundTruth::generate(&Scenario::from_str(text, "cross.yaml").unwrap(), 0).unwrap()
    }

    #[test]
    fn following_the_ground_truth_is_clear_but_slowing_into_the_crosser_collides() {
        let gt = crossing();
        let times: Vec<f64> = (1..=15).map(|j| j as f64 * 2.5 / 15.0).collect();
        // The crosser reaches y = 0 at t = 4 s; the ego reaches x = 30 at t = 3 s.
        let t0 = 1.5;
        let follow: Vec<(f64, Pose2)> = times
            .iter()
            .map(|&dt| (dt, gt.pose_at(0, t0 + dt).relative_to(&gt.pose_at(0, t0))))
            .collect();
        assert!(!candidate_collides(&gt, 0, t0, &follow));
        // Slowing to 6 m/s puts the ego at x = 30 just as the crosser passes.
        let slow: Vec<(f64, Pose2)> = times
            .iter()
            .map(|&dt| (dt, Pose2::new(6.0 * dt, 0.0, 0.0)))
            .collect();
        let scorer = CollisionScorer::new(&gt, 0, t0, &times);
        let poses: Vec<Pose2> = slow.iter().map(|(_, p)| *p).collect();
        assert_eq!(
            candidate_collides(&gt, 0, t0, &slow),
            scorer.collides(&poses)
        );
        assert!(scorer.collides(&poses));
        let (j, id) = scorer.first_collision(&poses).unwrap();
        assert_eq!(id, 1);
        assert!(times[j] > 2.0);
        let follow_poses: Vec<Pose2> = follow.iter().map(|(_, p)| *p).collect();
        assert!(!scorer.collides(&follow_poses));
    }
}
