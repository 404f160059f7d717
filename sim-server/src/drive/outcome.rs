//! What a closed-loop episode did for each driver: collision, its class and fault, success,
//! progress, time-to-collision, comfort, and one driving score. The rules are in the module doc
//! of [`super`].

use crate::footprint::Obb;
use serde::{Deserialize, Serialize};

/// Speed below which a party to a collision counts as stopped, m/s.
pub(super) const STOPPED_SPEED: f64 = 0.3;
/// Agents farther than this from the driver's centre are left out of the time-to-collision.
const TTC_RADIUS_M: f64 = 40.0;
/// The time-to-collision rollout: steps of `TTC_STEP_S` up to `TTC_HORIZON_S`.
const TTC_STEP_S: f64 = 0.1;
const TTC_HORIZON_S: f64 = 3.0;
/// A frame whose mean deceleration exceeds this is a hard brake, m/s².
const HARD_BRAKE: f64 = 4.0;
/// The driving score's thresholds and weights, nuPlan's closed-loop score's: no progress below
/// 20 % of the route; a time-to-collision under 0.95 s; progress and time-to-collision weigh 5,
/// comfort 2 (nuPlan's speed-limit term, weight 4, has no counterpart here: no speed limits).
const SCORE_MIN_PROGRESS: f64 = 0.2;
const SCORE_MIN_TTC_S: f64 = 0.95;
const SCORE_WEIGHTS: [f64; 3] = [5.0, 5.0, 2.0];

/// How a collision happened, from one party's side, in nuPlan's classes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CollisionKind {
    /// This party stood still: never at fault.
    StoppedEgo,
    /// It moved and the other stood still (stopped, parked, static): at fault.
    StoppedTrack,
    /// Both moved and its front bumper met the other: at fault.
    ActiveFront,
    /// Both moved and the other met its rear bumper: not at fault.
    ActiveRear,
    /// Both moved and they met side to side: at fault only if it had left its route's corridor.
    ActiveLateral,
}

/// A driver's first collision.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Collision {
    /// Episode clock, seconds.
    pub time_s: f64,
    /// The agent id it overlapped.
    pub other: usize,
    pub kind: CollisionKind,
    /// This driver's share of the fault, from `kind` (see the module doc of `drive`).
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

impl Outcome {
    /// The driving score in [0, 1], in the manner of nuPlan's closed-loop score: zero for an
    /// at-fault collision or for a route completion below 20 % (the ground truth completes its
    /// route, so this is nuPlan's progress against the expert's); otherwise the weighted mean
    /// of route completion (weight 5), a time-to-collision never below 0.95 s (5, 1 or 0) and
    /// comfort (2, 1 or 0: no hard brake; nuPlan bounds deceleration at 4.05 m/s²). The jerk is
    /// left out of it: the replans' speed-bin restarts put one in every planner's driving
    /// (module doc of [`super`]).
    pub fn score(&self) -> f64 {
        if self.collision.is_some_and(|c| c.at_fault) || self.route_completion < SCORE_MIN_PROGRESS
        {
            return 0.0;
        }
        let ttc = self.min_ttc_s.is_none_or(|t| t >= SCORE_MIN_TTC_S);
        let comfortable = self.comfort.hard_brakes == 0;
        let terms = [
            self.route_completion,
            f64::from(u8::from(ttc)),
            f64::from(u8::from(comfortable)),
        ];
        let [wp, wt, wc] = SCORE_WEIGHTS;
        (wp * terms[0] + wt * terms[1] + wc * terms[2]) / (wp + wt + wc)
    }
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
    /// Mean driving score ([`Outcome::score`]).
    #[serde(default)]
    pub mean_score: f64,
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
        mean_score: mean(&|o| o.score()),
    }
}

/// One party to a first overlap, as the classification sees it at that step.
#[derive(Clone, Copy, Debug)]
pub(super) struct Party {
    pub footprint: Obb,
    /// Speed over the step, m/s.
    pub speed: f64,
    /// Parked, static, or already stopped by an earlier collision.
    pub stopped: bool,
    /// Its footprint reaches out of its route's corridor ([`super::Route::holds`]).
    pub off_route: bool,
}

impl Party {
    fn still(&self) -> bool {
        self.stopped || self.speed < STOPPED_SPEED
    }
}

/// `x`'s side of its first overlap with `other`, nuPlan's order of tests: stopped ego, stopped
/// track, then which of `x`'s bumpers meets `other` (front first), else lateral.
pub(super) fn classify(x: &Party, other: &Party) -> CollisionKind {
    let [front_left, rear_left, rear_right, front_right] = x.footprint.corners();
    if x.still() {
        CollisionKind::StoppedEgo
    } else if other.still() {
        CollisionKind::StoppedTrack
    } else if other.footprint.meets_segment(front_left, front_right) {
        CollisionKind::ActiveFront
    } else if other.footprint.meets_segment(rear_left, rear_right) {
        CollisionKind::ActiveRear
    } else {
        CollisionKind::ActiveLateral
    }
}

/// Whether a party of class `kind` is at fault: it hit a still one or hit with its front, or
/// met the other side to side out of its route's corridor.
pub(super) fn at_fault(kind: CollisionKind, x: &Party) -> bool {
    match kind {
        CollisionKind::StoppedEgo | CollisionKind::ActiveRear => false,
        CollisionKind::StoppedTrack | CollisionKind::ActiveFront => true,
        CollisionKind::ActiveLateral => x.off_route,
    }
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
    use mate_wire::Pose2;

    fn party(x: f64, y: f64, heading_deg: f64, speed: f64) -> Party {
        Party {
            footprint: Obb::new(&Pose2::new(x, y, heading_deg.to_radians()), 4.5, 1.8),
            speed,
            stopped: false,
            off_route: false,
        }
    }

    /// Both sides of a first overlap: (class, at fault) of `a`, then of `b`.
    fn sides(a: &Party, b: &Party) -> [(CollisionKind, bool); 2] {
        [(a, b), (b, a)].map(|(x, o)| {
            let kind = classify(x, o);
            (kind, at_fault(kind, x))
        })
    }

    use CollisionKind::*;

    #[test]
    fn rear_end_stopped_and_head_on_collisions_are_classified_as_nuplan_does() {
        // Rear-end: the hitter's front bumper met the other, whose rear bumper it was.
        let (hitter, hit) = (party(0.0, 0.0, 0.0, 10.0), party(4.4, 0.2, 10.0, 3.0));
        assert_eq!(
            sides(&hitter, &hit),
            [(ActiveFront, true), (ActiveRear, false)]
        );
        // A party standing still (too slow, or parked) is never at fault; the mover is.
        let (waiting, side) = (party(0.0, 3.0, -90.0, 0.1), party(0.0, 0.0, 0.0, 8.0));
        assert_eq!(
            sides(&waiting, &side),
            [(StoppedEgo, false), (StoppedTrack, true)]
        );
        let parked = Party {
            stopped: true,
            ..party(0.0, 3.0, -90.0, 5.0)
        };
        assert_eq!(sides(&parked, &side)[0], (StoppedEgo, false));
        // Head-on, and two fronts meeting at a crossing: both at fault.
        let (a, b) = (party(0.0, 0.0, 0.0, 5.0), party(4.4, 0.3, 180.0, 5.0));
        assert_eq!(sides(&a, &b), [(ActiveFront, true); 2]);
        let (east, north) = (party(0.0, 0.0, 0.0, 8.0), party(2.0, -2.0, 90.0, 8.0));
        assert_eq!(sides(&east, &north), [(ActiveFront, true); 2]);
    }

    #[test]
    fn a_side_impact_is_at_fault_only_out_of_the_route_corridor() {
        // Hit in the side while driving: the hitter's front met it, it met the hitter laterally.
        let (through, hitter) = (party(0.0, 0.0, 0.0, 8.0), party(0.5, -2.5, 90.0, 8.0));
        assert_eq!(
            sides(&through, &hitter),
            [(ActiveLateral, false), (ActiveFront, true)]
        );
        // The same impact on a driver that had swerved out of its corridor: its fault too.
        let swerved = Party {
            off_route: true,
            ..through
        };
        assert_eq!(sides(&swerved, &hitter)[0], (ActiveLateral, true));
    }

    #[test]
    fn the_corridor_is_a_lane_around_the_route_line() {
        let route = super::super::Route {
            start: Pose2::new(0.0, 0.0, 0.0),
            goal: Pose2::new(50.0, 0.0, 0.0),
            cruise_speed: 8.0,
        };
        let car = |y: f64, heading_deg: f64| {
            Obb::new(&Pose2::new(20.0, y, heading_deg.to_radians()), 4.5, 1.8)
        };
        // A 1.8 m wide car has 0.85 m either side in a 3.5 m lane.
        assert!(route.holds(&car(0.0, 0.0)) && route.holds(&car(-0.8, 0.0)));
        assert!(!route.holds(&car(0.9, 0.0)));
        // Turned across the lane, its corners leave it.
        assert!(!route.holds(&car(0.0, 30.0)));
    }

    #[test]
    fn the_driving_score_zeroes_at_fault_and_no_progress_and_weighs_the_rest() {
        let clean = Outcome {
            agent: 3,
            collision: None,
            success: true,
            route_completion: 1.0,
            time_to_goal_s: Some(20.0),
            gt_arrival_s: Some(19.0),
            min_ttc_s: None,
            comfort: Comfort::default(),
        };
        assert_eq!(clean.score(), 1.0);
        let hit = |at_fault| Outcome {
            collision: Some(Collision {
                time_s: 5.0,
                other: 1,
                kind: if at_fault { ActiveFront } else { ActiveRear },
                at_fault,
            }),
            success: false,
            route_completion: 0.5,
            ..clean.clone()
        };
        assert_eq!(hit(true).score(), 0.0);
        // Hit from behind at half way: progress 0.5, time-to-collision and comfort in order.
        assert!((hit(false).score() - (5.0 * 0.5 + 5.0 + 2.0) / 12.0).abs() < 1e-12);
        let stuck = Outcome {
            route_completion: 0.19,
            success: false,
            ..clean.clone()
        };
        assert_eq!(stuck.score(), 0.0);
        let close_call = Outcome {
            min_ttc_s: Some(0.9),
            comfort: Comfort {
                hard_brakes: 1,
                ..Comfort::default()
            },
            ..clean.clone()
        };
        assert!((close_call.score() - 5.0 / 12.0).abs() < 1e-12);
        // A time-to-collision at the threshold is not under it.
        let at_threshold = Outcome {
            min_ttc_s: Some(1.0),
            ..clean
        };
        assert_eq!(at_threshold.score(), 1.0);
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
