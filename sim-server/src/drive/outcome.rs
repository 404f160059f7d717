//! What a closed-loop episode did for each driver: collision and fault, success, progress,
//! time-to-collision and comfort. The rules are in the module doc of [`super`].

use crate::footprint::Obb;
use mate_wire::Pose2;
use serde::{Deserialize, Serialize};

/// Speed below which a party to a collision counts as stopped, m/s.
pub(super) const STOPPED_SPEED: f64 = 0.3;
/// A moving party drove into the other when the other's centre lies within this bearing of
/// its heading, radians (60°): its front met the other.
const AHEAD: f64 = std::f64::consts::FRAC_PI_3;
/// Agents farther than this from the driver's centre are left out of the time-to-collision.
const TTC_RADIUS_M: f64 = 40.0;
/// The time-to-collision rollout: steps of `TTC_STEP_S` up to `TTC_HORIZON_S`.
const TTC_STEP_S: f64 = 0.1;
const TTC_HORIZON_S: f64 = 3.0;
/// A frame whose mean deceleration exceeds this is a hard brake, m/s².
const HARD_BRAKE: f64 = 4.0;

/// A driver's first collision.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Collision {
    /// Episode clock, seconds.
    pub time_s: f64,
    /// The agent id it overlapped.
    pub other: usize,
    /// This driver's share of the fault (see the module doc of `drive`).
    pub at_fault: bool,
}

/// How smoothly a driver drove while it executed its plans.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Comfort {
    /// Largest |jerk|, m/s³, from the driven speed per sim step (v = displacement / dt,
    /// a = Δv / dt, jerk = Δa / dt); 0 when too short to tell.
    pub max_abs_jerk: f64,
    /// Mean |jerk|, m/s³.
    pub mean_abs_jerk: f64,
    /// Frames whose mean deceleration exceeds 4 m/s².
    pub hard_brakes: usize,
}

/// One driver's episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Outcome {
    pub agent: usize,
    /// The first collision, if any (also one suffered while parked).
    pub collision: Option<Collision>,
    /// Reached its goal, with no collision before, within the episode and its margin.
    pub success: bool,
    /// Progress along the route projected onto the segment, over its length, in [0, 1]: at the
    /// end, or where it stopped after a collision.
    pub route_completion: f64,
    /// When it parked at its goal, episode clock, seconds.
    pub time_to_goal_s: Option<f64>,
    /// When its ground truth parked there, for comparison.
    pub gt_arrival_s: Option<f64>,
    /// The smallest time-to-collision at any frame boundary while it executed plans, seconds;
    /// None if never at most 3 s.
    pub min_ttc_s: Option<f64>,
    pub comfort: Comfort,
}

/// Outcomes of many drivers (one episode or several) in a few numbers.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub drivers: usize,
    pub collisions: usize,
    pub at_fault_collisions: usize,
    pub successes: usize,
    pub mean_route_completion: f64,
    /// Mean of (time to goal − ground-truth arrival) over the drivers that arrived.
    pub mean_delay_s: Option<f64>,
    /// Drivers whose time-to-collision ever fell to 1 s or less (a near miss, or the hit).
    pub ttc_below_1s: usize,
    /// Mean over drivers of their largest and their mean |jerk|, m/s³.
    pub mean_max_abs_jerk: f64,
    pub mean_abs_jerk: f64,
    pub hard_brakes: usize,
}

/// Aggregates outcomes; the rates are the counts over `drivers`.
pub fn summary(outcomes: &[Outcome]) -> Summary {
    let n = outcomes.len();
    let mean = |f: &dyn Fn(&Outcome) -> f64| {
        if n == 0 {
            0.0
        } else {
            outcomes.iter().map(f).sum::<f64>() / n as f64
        }
    };
    let delays: Vec<f64> = outcomes
        .iter()
        .filter_map(|o| Some(o.time_to_goal_s? - o.gt_arrival_s?))
        .collect();
    Summary {
        drivers: n,
        collisions: outcomes.iter().filter(|o| o.collision.is_some()).count(),
        at_fault_collisions: outcomes
            .iter()
            .filter(|o| o.collision.is_some_and(|c| c.at_fault))
            .count(),
        successes: outcomes.iter().filter(|o| o.success).count(),
        mean_route_completion: mean(&|o| o.route_completion),
        mean_delay_s: (!delays.is_empty())
            .then(|| delays.iter().sum::<f64>() / delays.len() as f64),
        ttc_below_1s: outcomes
            .iter()
            .filter(|o| o.min_ttc_s.is_some_and(|t| t <= 1.0))
            .count(),
        mean_max_abs_jerk: mean(&|o| o.comfort.max_abs_jerk),
        mean_abs_jerk: mean(&|o| o.comfort.mean_abs_jerk),
        hard_brakes: outcomes.iter().map(|o| o.comfort.hard_brakes).sum(),
    }
}

/// One party to a first overlap, as the attribution sees it at that step.
#[derive(Clone, Copy, Debug)]
pub(super) struct Party {
    pub pose: Pose2,
    /// Speed over the step, m/s.
    pub speed: f64,
    /// Parked, static, or already stopped by an earlier collision.
    pub stopped: bool,
}

/// Whether `x` is at fault in its first overlap with `other`.
pub(super) fn at_fault(x: &Party, other: &Party) -> bool {
    let still = |p: &Party| p.stopped || p.speed < STOPPED_SPEED;
    if still(x) {
        return false;
    }
    let (rx, ry) = x.pose.inverse_transform_point(other.pose.x, other.pose.y);
    still(other) || ry.atan2(rx).abs() < AHEAD
}

/// A body for the time-to-collision rollout: footprint at the frame and world velocity, m/s.
#[derive(Clone, Copy, Debug)]
pub(super) struct Mover {
    pub footprint: Obb,
    pub velocity: (f64, f64),
}

/// First time, in (0, 3] s at 0.1 s steps, at which `me` rolled forward at constant velocity
/// overlaps any of `others` (those within 40 m) doing the same.
pub(super) fn time_to_collision(me: &Mover, others: &[Mover]) -> Option<f64> {
    let near: Vec<&Mover> = others
        .iter()
        .filter(|o| {
            (o.footprint.cx - me.footprint.cx).hypot(o.footprint.cy - me.footprint.cy)
                <= TTC_RADIUS_M
        })
        .collect();
    if near.is_empty() {
        return None;
    }
    let at = |m: &Mover, t: f64| Obb {
        cx: m.footprint.cx + m.velocity.0 * t,
        cy: m.footprint.cy + m.velocity.1 * t,
        ..m.footprint
    };
    let steps = (TTC_HORIZON_S / TTC_STEP_S).round() as usize;
    (1..=steps).map(|k| k as f64 * TTC_STEP_S).find(|&t| {
        let mine = at(me, t);
        near.iter().any(|o| mine.overlaps(&at(o, t)))
    })
}

/// Comfort from the driven speed at consecutive sim steps: `samples` are (step, speed m/s).
pub(super) fn comfort(samples: &[(usize, f64)], dt: f64, frame_steps: usize) -> Comfort {
    let accel: Vec<(usize, f64)> = samples
        .windows(2)
        .filter(|w| w[1].0 == w[0].0 + 1)
        .map(|w| (w[1].0, (w[1].1 - w[0].1) / dt))
        .collect();
    let jerk: Vec<f64> = accel
        .windows(2)
        .filter(|w| w[1].0 == w[0].0 + 1)
        .map(|w| ((w[1].1 - w[0].1) / dt).abs())
        .collect();
    // Accelerations grouped by the frame their step ends in (step s is in frame (s − 1) / fs).
    let mut hard_brakes = 0;
    let mut i = 0;
    while i < accel.len() {
        let frame = (accel[i].0 - 1) / frame_steps;
        let group: Vec<f64> = accel[i..]
            .iter()
            .take_while(|(s, _)| (s - 1) / frame_steps == frame)
            .map(|&(_, a)| a)
            .collect();
        i += group.len();
        if -group.iter().sum::<f64>() / group.len() as f64 > HARD_BRAKE {
            hard_brakes += 1;
        }
    }
    Comfort {
        max_abs_jerk: jerk.iter().copied().fold(0.0, f64::max),
        mean_abs_jerk: if jerk.is_empty() {
            0.0
        } else {
            jerk.iter().sum::<f64>() / jerk.len() as f64
        },
        hard_brakes,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn party(x: f64, y: f64, heading_deg: f64, speed: f64) -> Party {
        Party {
            pose: Pose2::new(x, y, heading_deg.to_radians()),
            speed,
            stopped: false,
        }
    }

    #[test]
    fn attribution_rules() {
        // Rear-end: the hitter behind is at fault, the one hit from behind is not.
        let (hitter, hit) = (party(0.0, 0.0, 0.0, 10.0), party(4.4, 0.2, 10.0, 3.0));
        assert!(at_fault(&hitter, &hit));
        assert!(!at_fault(&hit, &hitter));
        // A stopped or parked party is never at fault, from any side.
        let waiting = party(0.0, 3.0, -90.0, 0.1);
        let side = party(0.0, 0.0, 0.0, 8.0);
        assert!(!at_fault(&waiting, &side) && at_fault(&side, &waiting));
        let parked = Party {
            stopped: true,
            ..party(0.0, 3.0, -90.0, 5.0)
        };
        assert!(!at_fault(&parked, &side));
        // Crossing: both.
        let (east, north) = (party(0.0, 0.0, 0.0, 8.0), party(2.0, -2.0, 90.0, 8.0));
        assert!(at_fault(&east, &north) && at_fault(&north, &east));
        // Hit in the side while moving: the one whose front met the other is at fault.
        let (through, hitter) = (party(0.0, 0.0, 0.0, 8.0), party(0.5, -2.5, 90.0, 8.0));
        assert!(at_fault(&hitter, &through) && !at_fault(&through, &hitter));
        // Head-on: both.
        let (a, b) = (party(0.0, 0.0, 0.0, 5.0), party(4.4, 0.3, 180.0, 5.0));
        assert!(at_fault(&a, &b) && at_fault(&b, &a));
    }

    #[test]
    fn time_to_collision_of_a_closing_pair_and_comfort_of_a_brake() {
        let car = |x: f64, vx: f64| Mover {
            footprint: Obb::new(&Pose2::new(x, 0.0, 0.0), 4.5, 1.8),
            velocity: (vx, 0.0),
        };
        // 9.95 m apart bumper to bumper, closing at 10 m/s: contact in the step ending at 1 s.
        let ttc = time_to_collision(&car(0.0, 10.0), &[car(14.45, 0.0)]).unwrap();
        assert!((ttc - 1.0).abs() < 1e-9, "{ttc}");
        assert_eq!(time_to_collision(&car(0.0, 10.0), &[car(50.0, 0.0)]), None);
        assert_eq!(time_to_collision(&car(0.0, 1.0), &[car(14.5, 0.0)]), None);
        // Steady speed, then braking at 5 m/s² for a frame: one hard brake, jerk 50 m/s³ once.
        let mut samples: Vec<(usize, f64)> = (1..=5).map(|s| (s, 10.0)).collect();
        samples.extend((6..=10).map(|s| (s, 10.0 - 0.5 * (s - 5) as f64)));
        let c = comfort(&samples, 0.1, 5);
        assert_eq!(c.hard_brakes, 1);
        assert!((c.max_abs_jerk - 50.0).abs() < 1e-9, "{c:?}");
        assert_eq!(comfort(&samples[..2], 0.1, 5), Comfort::default());
    }
}
