//! Which candidates lead a closed-loop driver along its route.
//!
//! The paper ranks by fused cost alone (eq. 7), which is all an open-loop instance asks. A
//! vehicle that drives its plans must also get somewhere: after swerving it has to come back
//! to its route, and after braking it has to speed up again. So among the candidates whose
//! fused cost is within the rule's tolerance of the best (the near ties
//! [`crate::fusion::rank_within`] takes in dictionary order), a driver takes the one whose end
//! of horizon is nearest its route ([`route_penalty`], then dictionary order). Costs that
//! differ beyond the tolerance still decide alone, so the route never outweighs a warning.

use crate::dictionary::Dictionary;
use mate_wire::Pose2;
pub use mate_wire::message::Route;
use mate_wire::pose::wrap_angle;

/// Penalty per metre that the end of a candidate lies beside the route's line.
pub const LATERAL_WEIGHT: f64 = 1.0;
/// Penalty per radian between the end's heading and the heading toward the route ahead.
pub const HEADING_WEIGHT: f64 = 2.0;
/// Penalty per m/s between the end's speed and the route's cruise speed.
pub const SPEED_WEIGHT: f64 = 0.5;
/// How far ahead along the route, from the end's projection, the end should head to, metres
/// (pure pursuit: a swerved vehicle rejoins its route over this distance).
pub const LOOKAHEAD_M: f64 = 10.0;

/// Per candidate of `dict` planned from world pose `ego`: how far its end (the last waypoint)
/// leads off `route`, in the weights above; lower is better, 0 on the route at cruise speed.
pub fn route_penalty(dict: &Dictionary, ego: &Pose2, route: &Route) -> Vec<f32> {
    let (sx, sy) = (route.start[0], route.start[1]);
    let (dx, dy) = (route.goal[0] - sx, route.goal[1] - sy);
    let length = dx.hypot(dy);
    let w = dict.waypoints_per_candidate();
    (0..dict.candidates())
        .map(|i| {
            if length < 1e-6 {
                return 0.0;
            }
            let (ux, uy) = (dx / length, dy / length);
            let end = dict.waypoint(i, w - 1);
            let p = ego.compose(&end.pose);
            let (rx, ry) = (p.x - sx, p.y - sy);
            let along = rx * ux + ry * uy;
            let lateral = (ux * ry - uy * rx).abs();
            let target = (along + LOOKAHEAD_M).clamp(0.0, length);
            let (tx, ty) = (sx + ux * target - p.x, sy + uy * target - p.y);
            let heading = if tx.hypot(ty) > 1e-6 {
                wrap_angle(p.theta - ty.atan2(tx)).abs()
            } else {
                0.0
            };
            let speed = (end.speed - route.speed).abs();
            (LATERAL_WEIGHT * lateral + HEADING_WEIGHT * heading + SPEED_WEIGHT * speed) as f32
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dictionary::DictionarySet;
    use crate::fusion::rank_toward;

    fn route(speed: f64) -> Route {
        Route {
            start: [0.0, 0.0],
            goal: [200.0, 0.0],
            speed,
        }
    }

    #[test]
    fn on_the_route_at_cruise_speed_keeping_speed_is_best() {
        let set = DictionarySet::new(Default::default()).unwrap();
        let dict = set.for_speed(9.6);
        let speed = dict.initial_speed();
        let penalty = route_penalty(dict, &Pose2::new(10.0, 0.0, 0.0), &route(speed));
        assert!(penalty[0] < 1e-6, "{}", penalty[0]);
        let ranking = rank_toward(&vec![0.0; penalty.len()], 0.2, &penalty);
        assert_eq!(ranking[0], 0);
    }

    #[test]
    fn a_swerved_driver_turns_back_toward_its_route() {
        let set = DictionarySet::new(Default::default()).unwrap();
        let dict = set.for_speed(8.0);
        let speed = dict.initial_speed();
        // 3 m left of the route, heading 0.3 rad further left.
        let ego = Pose2::new(20.0, 3.0, 0.3);
        let penalty = route_penalty(dict, &ego, &route(speed));
        let ranking = rank_toward(&vec![0.0; penalty.len()], 0.2, &penalty);
        let best = ranking[0];
        let end =
            |i: usize| ego.compose(&dict.waypoint(i, dict.waypoints_per_candidate() - 1).pose);
        assert!(
            dict.maneuver(best).turn < 0.0,
            "turns right, toward the route"
        );
        assert!(end(best).y < end(0).y);
    }

    #[test]
    fn a_slow_driver_speeds_up_when_nothing_is_in_the_way() {
        let set = DictionarySet::new(Default::default()).unwrap();
        let dict = set.for_speed(0.0);
        let penalty = route_penalty(dict, &Pose2::new(0.0, 0.0, 0.0), &route(10.0));
        let best = rank_toward(&vec![0.0; penalty.len()], 0.2, &penalty)[0];
        let last = dict.waypoints_per_candidate() - 1;
        assert!(dict.waypoint(best, last).speed > dict.waypoint(0, last).speed + 1.0);
    }

    #[test]
    fn a_cost_beyond_the_tolerance_outweighs_the_route() {
        let set = DictionarySet::new(Default::default()).unwrap();
        let dict = set.for_speed(0.0);
        let penalty = route_penalty(dict, &Pose2::new(0.0, 0.0, 0.0), &route(10.0));
        // Every accelerating candidate is warned against: the driver keeps its crawl.
        let scores: Vec<f32> = (0..dict.candidates())
            .map(|i| {
                if dict.maneuver(i).accel > 0.0 {
                    1.0
                } else {
                    0.0
                }
            })
            .collect();
        let best = rank_toward(&scores, 0.2, &penalty)[0];
        assert!(dict.maneuver(best).accel <= 0.0);
    }
}
