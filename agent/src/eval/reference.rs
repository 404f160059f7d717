//! Reference forecasts made from the ground truth instead of a model. `agent eval-forecast
//! --predictor` scores them like the model, on the same samples, to show what limits a
//! forecast from one vehicle's view: the agents it cannot see yet (`SeenFuture` misses only
//! those) and the speed changes it cannot know (`ConstantVelocity` knows every seen agent's
//! exact motion now, not its intent).

use mate_sim::GroundTruth;
use mate_sim::segmentation::{future_segmentation_of, segment};
use mate_wire::Pose2;

/// The true future of the agents in `seen` (ids ascending: those the vehicle's lidar returned
/// from at `frame`) and of the vehicle itself, nothing of the others. [T⁺, S, S] labels.
pub fn seen_future(gt: &GroundTruth, agent: usize, frame: usize, seen: &[usize]) -> Vec<u8> {
    future_segmentation_of(gt, agent, frame, &|j| seen.binary_search(&j).is_ok())
}

/// The agents in `seen` and the vehicle itself driven on from their exact poses at `frame`,
/// each with the speed and yaw rate of its last simulation step held constant. [T⁺, S, S]
/// labels in the vehicle's frame at `frame`, as the forecast targets are.
pub fn constant_velocity(gt: &GroundTruth, agent: usize, frame: usize, seen: &[usize]) -> Vec<u8> {
    let grid = gt.sensors.raster.grid();
    let cells = grid.cells();
    let now = gt.frame_time(frame);
    let origin = gt.pose_at_frame(agent, frame);
    let mut poses: Vec<Pose2> = (0..gt.agents.len()).map(|j| gt.pose_at(j, now)).collect();
    // Each agent's last step in its own frame: composing it again and again is a constant
    // speed and yaw rate (a straight line or a circle arc).
    let step: Vec<Pose2> = poses
        .iter()
        .enumerate()
        .map(|(j, p)| p.relative_to(&gt.pose_at(j, now - gt.dt)))
        .collect();
    let include = |j: usize| seen.binary_search(&j).is_ok();
    let mut out = vec![0u8; gt.t_future * cells];
    for frame_out in out.chunks_exact_mut(cells) {
        for _ in 0..gt.frame_steps() {
            for (p, s) in poses.iter_mut().zip(&step) {
                *p = p.compose(s);
            }
        }
        segment(gt, &grid, agent, &origin, &poses, &include, frame_out);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use mate_scenario::Scenario;
    use mate_sim::segmentation::future_segmentation;

    /// Two cars at constant speed on straight lines, passing each other.
    const STEADY: &str = "
timing: {duration: 10}
groups:
  - {name: east, kind: car, speed: [7.7, 7.7], start: {point: [-20.3, 3.1]}, goal: {point: [30, 3.1]}}
  - {name: west, kind: car, speed: [6.3, 6.3], start: {point: [20.1, -2.9]}, goal: {point: [-30, -2.9]}}
";

    #[test]
    fn constant_velocity_is_the_truth_for_steady_straight_motion() {
        let sc = Scenario::from_str(STEADY, "steady.yaml").unwrap();
        let gt = GroundTruth::generate(&sc, 1).unwrap();
        let frame = gt.t_past;
        let truth = future_segmentation(&gt, 0, frame);
        let cv = constant_velocity(&gt, 0, frame, &[1]);
        let differ = truth.iter().zip(&cv).filter(|(a, b)| a != b).count();
        // Off-grid positions and speeds: rounding in the composed steps moves no box edge
        // across a cell centre.
        assert_eq!(differ, 0);
        assert!(cv.contains(&(mate_wire::Class::Allo as u8)));
    }

    #[test]
    fn unseen_agents_are_left_out_of_both_references() {
        let sc = Scenario::from_str(STEADY, "steady.yaml").unwrap();
        let gt = GroundTruth::generate(&sc, 1).unwrap();
        let frame = gt.t_past;
        let allo = mate_wire::Class::Allo as u8;
        assert!(seen_future(&gt, 0, frame, &[1]).contains(&allo));
        assert!(!seen_future(&gt, 0, frame, &[]).contains(&allo));
        assert!(!constant_velocity(&gt, 0, frame, &[]).contains(&allo));
        assert_eq!(
            seen_future(&gt, 0, frame, &[1]),
            future_segmentation(&gt, 0, frame)
        );
    }
}
