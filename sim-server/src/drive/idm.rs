//! The reactive others' speed law: the intelligent-driver model (Treiber et al.) along the
//! straight route of their ground truth.
//!
//! State: arc length s along the route and speed v. Desired speed v0(s) is the ground truth's
//! speed when it passed s (at least 0.5 m/s, so nobody deadlocks on a profile knot);
//! a = a_max · [1 − (v/v0)⁴ − (s*/gap)²] against the nearest leader, with
//! s* = s0 + max(0, v·T + v·Δv / (2·√(a_max·b))), deceleration at most 8 m/s², v ≥ 0, and s
//! clamped to the route's length (then the vehicle parks). Semi-implicit Euler per sim step.
//! It waits at its start until its ground truth departs and leaves at the ground truth's speed,
//! capped at the speed from which it could still stop comfortably s0 behind its leader (the
//! ground truth jumps to speed at departure; starting from rest would put a reactive agent
//! seconds behind its own ground truth); one that enters the episode driving starts at the
//! ground truth's speed.
//!
//! The leader is the nearest other agent that does not cross the route (below) whose
//! footprint, inflated by 0.3 m more than half this vehicle's width, meets the route ahead of
//! the front bumper within max(30 m, 4 s · v);
//! the gap is the route distance to it (exact: the box's entry along the route's centre line),
//! its speed its velocity projected on the route, clamped at ≥ 0 (a vehicle across the path
//! counts as stopped).
//!
//! A vehicle that will cross the route is a leader too, before it is on it: where the two
//! corridors (footprint width plus 0.3 m on each side, straight ahead along the route and
//! along the other's velocity) overlap is a conflict zone, and whoever reaches it first at its
//! present speed goes first (ties to the smaller id). The other waits: a stopped leader at the
//! zone's entry, until the one going first has left it, or unless this vehicle would only
//! arrive 0.5 s after that. Crossings within 15° of parallel are left to the footprint rule, as
//! are vehicles slower than 0.3 m/s. Without it a crosser that enters late cannot be avoided:
//! with no driver at all, 15 % of CrissCross's reactive vehicles collided with one another on
//! tuning seeds (`cargo test --release -p mate-sim --test reactive`).

use super::Route;
use crate::footprint::Obb;
use mate_wire::Pose2;

/// Largest acceleration, m/s².
const A_MAX: f64 = 1.5;
/// Comfortable deceleration, m/s².
const B_COMFORT: f64 = 2.0;
/// Standstill gap, metres.
const S0: f64 = 2.0;
/// Time headway, seconds.
const HEADWAY_S: f64 = 1.2;
/// Hardest braking, m/s².
const MAX_DECEL: f64 = 8.0;
/// Desired speed once departed, at least, m/s.
const MIN_DESIRED: f64 = 0.5;
/// Lookahead: max(LOOKAHEAD_M, LOOKAHEAD_S · v).
const LOOKAHEAD_M: f64 = 30.0;
const LOOKAHEAD_S: f64 = 4.0;
/// Lateral clearance added to half the vehicle's width when looking for a leader, metres.
const LATERAL_MARGIN: f64 = 0.3;

/// The nearest agent on the route ahead.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Leader {
    /// Route distance from the front bumper, metres.
    pub gap: f64,
    /// Speed along the route, m/s, ≥ 0.
    pub speed: f64,
}

/// What the IDM needs from one reactive agent's ground truth.
#[derive(Clone, Debug)]
pub(super) struct Profile {
    /// Last step at which it waits at its start (it moves from this step to the next).
    pub depart_step: usize,
    /// Whether it is already moving at step 0 (entered the episode driving).
    pub moving_at_start: bool,
    /// Arc length along the route at every step, non-decreasing.
    arc: Vec<f64>,
    dt: f64,
}

impl Profile {
    pub fn new(poses: &[Pose2], route: &Route, dt: f64) -> Self {
        let mut arc = Vec::with_capacity(poses.len());
        let mut top = 0.0f64;
        for p in poses {
            top = top.max(route.progress(p).clamp(0.0, route.length()));
            arc.push(top);
        }
        let first_move = arc.windows(2).position(|w| w[1] > w[0] + 1e-9);
        Self {
            depart_step: first_move.unwrap_or(usize::MAX),
            moving_at_start: first_move == Some(0),
            arc,
            dt,
        }
    }

    /// The fastest desired speed anywhere along the route, m/s.
    pub fn top_speed(&self) -> f64 {
        let speeds = self.arc.windows(2).map(|w| (w[1] - w[0]) / self.dt);
        speeds.fold(0.0, f64::max).max(MIN_DESIRED)
    }

    /// The ground truth's arc length at time `t`, seconds (linear between steps).
    pub fn arc_at(&self, t: f64) -> f64 {
        let x = (t / self.dt).max(0.0);
        let k = x.floor() as usize;
        match (self.arc.get(k), self.arc.get(k + 1)) {
            (Some(&a), Some(&b)) => a + (b - a) * (x - k as f64),
            (Some(&a), None) => a,
            _ => self.arc.last().copied().unwrap_or(0.0),
        }
    }

    /// The time at which the ground truth leaves arc length `s` behind, seconds (infinite if
    /// it never gets past it).
    pub fn time_leaving(&self, s: f64) -> f64 {
        let k = self.arc.partition_point(|&a| a <= s);
        if k == 0 {
            return 0.0;
        }
        if k >= self.arc.len() {
            return f64::INFINITY;
        }
        let (a, b) = (self.arc[k - 1], self.arc[k]);
        (k as f64 - 1.0 + (s - a) / (b - a)) * self.dt
    }

    /// v0(s): the ground truth's speed over the step in which it passed arc length `s`.
    pub fn desired_speed(&self, s: f64) -> f64 {
        let k = self.arc.partition_point(|&a| a <= s);
        let speed = |k: usize| (self.arc[k] - self.arc[k - 1]) / self.dt;
        let v = if k < self.arc.len() {
            speed(k.max(1))
        } else {
            // Past the last sample: the last moving step's speed.
            (1..self.arc.len())
                .rev()
                .map(speed)
                .find(|&v| v > 0.0)
                .unwrap_or(0.0)
        };
        v.max(MIN_DESIRED)
    }
}

/// a(v, v0, leader), m/s², braking clamped at [`MAX_DECEL`].
pub(super) fn acceleration(v: f64, v0: f64, leader: Option<Leader>) -> f64 {
    let free = 1.0 - (v / v0).powi(4);
    let interaction = leader.map_or(0.0, |l| {
        let dynamic = v * HEADWAY_S + v * (v - l.speed) / (2.0 * (A_MAX * B_COMFORT).sqrt());
        let s_star = S0 + dynamic.max(0.0);
        (s_star / l.gap.max(1e-3)).powi(2)
    });
    (A_MAX * (free - interaction)).max(-MAX_DECEL)
}

/// The speed a vehicle leaves its start at: the ground truth's (`cruise`), but no faster than
/// it could still stop from at the comfortable deceleration s0 behind the leader (or follow
/// it, if the leader is moving): √(v_l² + 2·b·(gap − s0)).
pub(super) fn departure_speed(cruise: f64, leader: Option<Leader>) -> f64 {
    leader.map_or(cruise, |l| {
        let room = (l.gap - S0).max(0.0);
        cruise.min((l.speed * l.speed + 2.0 * B_COMFORT * room).sqrt())
    })
}

/// Crossing angles closer to parallel than this are not conflicts, radians (15°).
const MIN_CROSSING_SIN: f64 = 0.258_819;
/// A vehicle slower than this does not claim a conflict zone, m/s.
const MIN_CROSSER_SPEED: f64 = 0.3;
/// A vehicle arriving this long after the one going first has left the zone need not wait.
const CLEAR_AFTER_S: f64 = 0.5;

/// The everyone-else view a leader search reads: each agent's footprint and velocity (world
/// m/s) at the current step.
pub(super) struct Traffic<'a> {
    pub boxes: &'a [Obb],
    pub velocities: &'a [(f64, f64)],
    /// `foreseen[me * n + j]`: `me` drives a granted plan (`reservation.rs`) that already
    /// keeps clear of `j` (`j` holds a plan too, or will wait outside their conflict zone), so
    /// `me` does not yield to `j` by the present-speed rule.
    pub foreseen: &'a [bool],
}

/// The nearest leader of agent `me`, a `length` × `width` vehicle at arc length `s` of `route`
/// driving at `v`.
pub(super) fn leader(
    me: usize,
    route: &Route,
    s: f64,
    v: f64,
    (length, width): (f64, f64),
    traffic: &Traffic,
) -> Option<Leader> {
    // The front bumper travels at most to the goal's front bumper: the route length minus s.
    let reach = LOOKAHEAD_M.max(LOOKAHEAD_S * v).min(route.length() - s);
    if reach < 0.0 {
        return None;
    }
    let (dx, dy) = route.direction();
    let bumper = route.point(s + length / 2.0);
    let inflate = width / 2.0 + LATERAL_MARGIN;
    let mut best: Option<Leader> = None;
    for (j, b) in traffic.boxes.iter().enumerate() {
        if j == me
            || crosses(traffic.velocities[j], (dx, dy)).is_some()
            || traffic.foreseen[me * traffic.boxes.len() + j]
        {
            continue;
        }
        let grown = b.inflated(inflate);
        // Centre-distance pre-filter: farther than the reach plus the box's radius, no contact.
        if (b.cx - bumper.0).hypot(b.cy - bumper.1) > reach + grown.radius {
            continue;
        }
        let Some(gap) = grown.ray_entry(bumper.0, bumper.1, dx, dy) else {
            continue;
        };
        if gap > reach || best.is_some_and(|l| l.gap <= gap) {
            continue;
        }
        let (vx, vy) = traffic.velocities[j];
        best = Some(Leader {
            gap,
            speed: (vx * dx + vy * dy).max(0.0),
        });
    }
    let ahead = Ahead {
        me,
        bumper,
        direction: (dx, dy),
        v,
        half_width: width / 2.0,
        length,
        reach,
    };
    match (best, yield_point(&ahead, traffic)) {
        (Some(l), Some(y)) if y.gap < l.gap => Some(y),
        (None, y) => y,
        (l, _) => l,
    }
}

/// The searching vehicle, as the conflict rule sees it.
struct Ahead {
    me: usize,
    /// Front bumper, world metres, and the route's unit direction.
    bumper: (f64, f64),
    direction: (f64, f64),
    v: f64,
    half_width: f64,
    length: f64,
    reach: f64,
}

/// A vehicle moving at `velocity` crosses a route along `direction` (module doc): its speed
/// and unit direction if so.
fn crosses((vx, vy): (f64, f64), (dx, dy): (f64, f64)) -> Option<(f64, (f64, f64))> {
    let v = vx.hypot(vy);
    if v < MIN_CROSSER_SPEED {
        return None;
    }
    let u = (vx / v, vy / v);
    ((dx * u.1 - dy * u.0).abs() >= MIN_CROSSING_SIN).then_some((v, u))
}

/// The nearest conflict zone ahead whose other vehicle goes first (module doc): a stopped
/// leader at its entry.
fn yield_point(me: &Ahead, traffic: &Traffic) -> Option<Leader> {
    let (dx, dy) = me.direction;
    let mut best: Option<Leader> = None;
    for (j, b) in traffic.boxes.iter().enumerate() {
        let Some((vj, (ux, uy))) = crosses(traffic.velocities[j], me.direction) else {
            continue;
        };
        if j == me.me || traffic.foreseen[me.me * traffic.boxes.len() + j] {
            continue;
        }
        let cross = dx * uy - dy * ux;
        // Where the centre lines meet: a metres along the route from the bumper, b along the
        // other's velocity from its centre.
        let (rx, ry) = (b.cx - me.bumper.0, b.cy - me.bumper.1);
        let a = (rx * uy - ry * ux) / cross;
        let bj = (rx * dy - ry * dx) / cross;
        let (sin, tan) = (
            cross.abs(),
            cross.abs() / (dx * ux + dy * uy).abs().max(1e-9),
        );
        // The zone along each centre line: the other's corridor, widened by one's own corners.
        let mine = (b.hw + LATERAL_MARGIN) / sin + me.half_width / tan;
        let theirs = (me.half_width + LATERAL_MARGIN) / sin + b.hw / tan;
        let (a_in, a_out) = (a - mine, a + mine + me.length);
        let (b_in, b_out) = (bj - theirs - b.hl, bj + theirs + b.hl);
        if b_out <= 0.0 || a_out <= 0.0 || a_in > me.reach || a_in <= 0.0 {
            // It has passed, the zone is behind, too far, or this vehicle is in it already.
            continue;
        }
        let t_me = a_in / me.v.max(1e-3);
        let (t_in, t_out) = (b_in / vj, b_out / vj);
        let first = t_in < t_me || (t_in == t_me && j < me.me);
        if !first || t_me > t_out + CLEAR_AFTER_S || best.is_some_and(|l| l.gap <= a_in) {
            continue;
        }
        best = Some(Leader {
            gap: a_in,
            speed: 0.0,
        });
    }
    best
}

/// Whether agent `me` at arc length `s` and speed `v`, driving a reserved plan that will have
/// it at `v_soon` a second from now, must brake for a leader the plan did not foresee (a
/// driver, one ahead on its lane, one in the way): it could not stop comfortably behind it
/// from the faster of the two speeds, or it closes in on it with less than [`PLAN_TTC_S`] to
/// go.
pub(super) fn must_brake(
    me: usize,
    route: &Route,
    (s, v, v_soon): (f64, f64, f64),
    dims: (f64, f64),
    traffic: &Traffic,
) -> bool {
    let fast = v.max(v_soon);
    leader(me, route, s, fast, dims, traffic).is_some_and(|l| {
        let room = l.gap - S0;
        let stopping = (fast * fast - l.speed * l.speed).max(0.0) / (2.0 * B_COMFORT);
        room < 0.5 * fast + stopping || (fast > l.speed && room / (fast - l.speed) < PLAN_TTC_S)
    })
}

/// A plan is given up for a leader it would reach within this many seconds, s.
const PLAN_TTC_S: f64 = 3.0;

/// One semi-implicit Euler step of agent `me` (a `length` × `width` vehicle) taken from step
/// `from`: its new (arc length, speed, departed). It waits at its start until its ground truth
/// departs, then leaves at [`departure_speed`].
#[allow(clippy::too_many_arguments)]
pub(super) fn advance(
    p: &Profile,
    (route, wait): (&Route, Option<f64>),
    me: usize,
    dims: (f64, f64),
    (s, v, departed): (f64, f64, bool),
    from: usize,
    traffic: &Traffic,
    dt: f64,
) -> (f64, f64, bool) {
    // A zone it may not enter yet (reservation.rs) is a stopped leader at its entry.
    let nearest = |v| {
        let hold = wait.map(|gap| Leader { gap, speed: 0.0 });
        match (leader(me, route, s, v, dims, traffic), hold) {
            (Some(l), Some(h)) if h.gap < l.gap => Some(h),
            (l, h) => l.or(h),
        }
    };
    let v = if departed {
        v
    } else if from < p.depart_step {
        return (s, 0.0, false);
    } else {
        let cruise = p.desired_speed(s);
        departure_speed(cruise, nearest(cruise))
    };
    let ahead = nearest(v);
    let a = acceleration(v, p.desired_speed(s), ahead);
    let v1 = (v + a * dt).max(0.0);
    ((s + v1 * dt).min(route.length()), v1, true)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn free_road_tracks_the_desired_speed_and_a_close_stopped_leader_brakes_hard() {
        assert!((acceleration(0.0, 10.0, None) - A_MAX).abs() < 1e-12);
        assert!(acceleration(10.0, 10.0, None).abs() < 1e-12);
        assert!(acceleration(12.0, 10.0, None) < 0.0);
        let stopped = |gap| Some(Leader { gap, speed: 0.0 });
        assert_eq!(acceleration(12.0, 12.0, stopped(5.0)), -MAX_DECEL);
        // At standstill the leader at s0 balances the free-road term.
        assert!(acceleration(0.0, 10.0, stopped(S0)).abs() < 1e-12);
        // A faster leader never makes s* smaller than s0.
        let fast = Some(Leader {
            gap: 50.0,
            speed: 30.0,
        });
        assert!(acceleration(10.0, 12.0, fast) > 0.0);
        assert_eq!(departure_speed(10.0, None), 10.0);
        assert_eq!(departure_speed(10.0, stopped(S0 + 4.0)), 4.0);
        assert_eq!(departure_speed(10.0, stopped(1.0)), 0.0);
        assert_eq!(departure_speed(10.0, fast), 10.0);
    }
}
