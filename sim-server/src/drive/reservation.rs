//! Reactive others reserve their way through the conflict zones of their routes before they
//! enter them, first come first served, as in autonomous intersection management (Dresner &
//! Stone, "A Multiagent Approach to Autonomous Intersection Management", JAIR 2008), so that
//! crossing traffic flows instead of locking up.
//!
//! A *conflict zone* of two reactive routes is where they meet: the stretch of each route over
//! which the vehicle's footprint meets the other's corridor (its footprint swept along its
//! route, [`MARGIN_M`] wider on each side), in centre arc length. Routes driven the same way
//! within 3° of parallel are one lane and have none: their vehicles follow one another by the
//! footprint rule of `idm.rs`.
//!
//! A vehicle's *crossing* runs from the entry of the first zone ahead of it to the exit of
//! the last. Once it is within its request reach of the crossing (`max(10 m, 4 s · v,
//! v²/(2b) + s0)`, so that it can still stop) it asks for a *plan* to the crossing's end,
//! trying in turn: its ground truth's progress from where it is (as late as it now is; only
//! where that starts within [`REPLAY_DV`] of its present speed, since from a standstill it
//! would jump to the ground truth's), then from its speed to its desired speed at
//! [`PLAN_ACCEL`], then to a quarter more (capped at its top speed); one still waiting at
//! its start asks only for its ground truth's, departure included. A plan gives the time
//! window in which the vehicle is in each zone (to the end of the episode for a zone it
//! parks in); the first plan whose windows all keep [`BUFFER_S`] clear of the windows
//! granted to each zone's other vehicle, where that one, if it has no plan, can still stop
//! comfortably before the zone (it does not stand in it waiting at its start, parked,
//! collided or having given its plan up, nor run into it, a plan given up too late), is
//! granted. A vehicle with a plan drives it exactly; one without waits before its next zone
//! as behind a stopped leader and asks again at every step, so its windows move later until
//! they fit. A vehicle still at its start leaves at its desired speed, as its ground truth
//! does.
//!
//! Drivers and replayed agents take no part; the reactive ones yield to them by the
//! present-speed rule of `idm.rs`. A vehicle with a plan neither follows nor yields to a
//! reactive one its plan has foreseen ([`Reservations::foreseen`]: one with a plan, or one
//! without that can still stop before their zone), since it would give its plan up for a
//! vehicle that is about to wait for it; any other it treats by the speed law. One with a
//! plan that must brake for something it did not foresee (a driver, one ahead on its lane,
//! one without a plan in its way) gives the plan up, with its windows not yet begun, and
//! drives by the speed law again. Without reservations, by the present-speed rule alone, a
//! vehicle waiting for one crosser stood in a third one's corridor, and about 60 % of
//! CrissCross's reactive vehicles were short of their goals when the episode ended
//! (docs/experiments.md).

use super::Route;
use super::idm::Profile;
use crate::footprint::Obb;
use mate_wire::Pose2;

/// Lateral clearance of a corridor, metres (as the leader search's).
pub(super) const MARGIN_M: f64 = 0.3;
/// Routes driven the same way closer to parallel than this have no zone (sin 3°): they are
/// one lane, and its vehicles follow one another by the footprint rule. Those that meet at a
/// shallower angle than the crossing rule of `idm.rs` sees (15°) do have one.
const MIN_CROSSING_SIN: f64 = 0.052_336;
/// Standstill gap, metres, and comfortable deceleration, m/s² (the speed law's).
const S0: f64 = 2.0;
const B_COMFORT: f64 = 2.0;
/// A ground-truth plan starts at most this far from the vehicle's speed, m/s.
const REPLAY_DV: f64 = 1.0;
/// A plan speeds up at this rate, m/s².
pub(super) const PLAN_ACCEL: f64 = 1.5;
/// The cruise speeds a plan is tried at after its ground truth's progress, as shares of the
/// vehicle's desired speed (capped at its top desired speed), in order. Slower plans hold
/// their zones longer and let fewer through (docs/experiments.md).
const PLAN_SPEEDS: [f64; 2] = [1.0, 1.25];
/// Two windows on one zone keep at least this far apart, seconds.
pub(super) const BUFFER_S: f64 = 0.3;
/// A vehicle asks for its plan at least this far ahead, metres, and this long ahead at its
/// present speed, seconds.
const REQUEST_MIN_M: f64 = 10.0;
const REQUEST_S: f64 = 4.0;

/// One vehicle's share of a conflict zone.
#[derive(Clone, Debug)]
struct Zone {
    /// The pair of routes, an index into the windows.
    pair: usize,
    /// Centre arc lengths along this route over which the footprint meets the other corridor.
    enter: f64,
    exit: f64,
    other: usize,
    /// The other's arc lengths of the same zone.
    other_enter: f64,
    other_exit: f64,
    /// The zone reaches this route's goal: a vehicle that enters it parks in it for good.
    to_goal: bool,
}

/// Every reactive route's conflict zones, in order along it; fixed for the episode.
#[derive(Clone, Debug, Default)]
pub(super) struct Zones {
    along: Vec<Vec<Zone>>,
    pairs: usize,
}

/// What the zones need of an agent: its route and footprint, for those that take part.
pub(super) struct Reserver<'a> {
    pub route: &'a Route,
    pub half_length: f64,
    pub half_width: f64,
}

impl Zones {
    /// No zones for any of `n` agents: nobody reserves anything.
    pub fn none(n: usize) -> Zones {
        Zones {
            along: vec![Vec::new(); n],
            pairs: 0,
        }
    }

    /// The zones of every pair of `reservers` (None: takes no part).
    pub fn new(reservers: &[Option<Reserver>]) -> Zones {
        let n = reservers.len();
        let mut along: Vec<Vec<Zone>> = vec![Vec::new(); n];
        let mut pairs = 0;
        for i in 0..n {
            for j in i + 1..n {
                let (Some(a), Some(b)) = (&reservers[i], &reservers[j]) else {
                    continue;
                };
                let Some((za, zb)) = zone_of(a, b) else {
                    continue;
                };
                let pair = pairs;
                pairs += 1;
                let zone =
                    |other, (enter, exit): (f64, f64), (other_enter, other_exit), r: &Reserver| {
                        Zone {
                            pair,
                            enter,
                            exit,
                            other,
                            other_enter,
                            other_exit,
                            to_goal: exit >= r.route.length(),
                        }
                    };
                along[i].push(zone(j, za, zb, a));
                along[j].push(zone(i, zb, za, b));
            }
        }
        for zones in &mut along {
            zones.sort_by(|a, b| a.enter.total_cmp(&b.enter).then(a.other.cmp(&b.other)));
        }
        Zones { along, pairs }
    }
}

/// The centre arc-length intervals along `a`'s and `b`'s routes over which they conflict
/// (module doc), if they do: crossing routes, and near-parallel ones driven in opposite
/// directions whose corridors overlap. Routes driven the same way within 15° of each other
/// follow one another by the footprint rule instead.
fn zone_of(a: &Reserver, b: &Reserver) -> Option<((f64, f64), (f64, f64))> {
    let ((dx, dy), (ux, uy)) = (a.route.direction(), b.route.direction());
    let sin = (dx * uy - dy * ux).abs();
    if sin < MIN_CROSSING_SIN && dx * ux + dy * uy > 0.0 {
        return None;
    }
    let (ca, cb) = (a.corridor(), b.corridor());
    if (ca.cx - cb.cx).hypot(ca.cy - cb.cy) > ca.radius + cb.radius {
        return None;
    }
    Some((a.stretch_in(&cb)?, b.stretch_in(&ca)?))
}

/// Arc lengths are sampled this finely, and each stretch widened by as much, metres.
const SAMPLE_M: f64 = 0.25;

impl Reserver<'_> {
    /// Everything its footprint covers along its route, widened by [`MARGIN_M`] on each side.
    fn corridor(&self) -> Obb {
        let (dx, dy) = self.route.direction();
        let (l, mid) = (
            self.route.length(),
            self.route.point(self.route.length() / 2.0),
        );
        Obb::new(
            &Pose2::new(mid.0, mid.1, dy.atan2(dx)),
            l + 2.0 * self.half_length,
            2.0 * (self.half_width + MARGIN_M),
        )
    }

    /// The arc lengths at which its footprint meets `corridor` (an interval: both are convex
    /// and the footprint moves along a line), if any.
    fn stretch_in(&self, corridor: &Obb) -> Option<(f64, f64)> {
        let l = self.route.length();
        let (mut first, mut last) = (None, None);
        for k in 0..=(l / SAMPLE_M).ceil() as usize {
            let s = (k as f64 * SAMPLE_M).min(l);
            let p = self.route.pose_at(s);
            if Obb::new(&p, 2.0 * self.half_length, 2.0 * self.half_width).overlaps(corridor) {
                first.get_or_insert(s);
                last = Some(s);
            }
        }
        Some((first? - SAMPLE_M, last? + SAMPLE_M))
    }
}

/// Where a taking-part vehicle is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Place {
    /// Centre arc length, metres, and speed, m/s (a departing vehicle's: the speed it leaves
    /// at).
    pub s: f64,
    pub v: f64,
    /// Its desired speed there, and its top desired speed, m/s.
    pub cruise: f64,
    pub top: f64,
    /// It moves or leaves its start this step: it may ask for any plan. One that waits for
    /// its departure may ask for its ground truth's; one that has parked or collided asks for
    /// none, but it stands where it stands.
    pub departing: bool,
    pub waiting: bool,
}

impl Place {
    /// Without a plan, it can still stop comfortably before arc length `enter` (one at its
    /// start leaves only as fast as it can stop: `idm::departure_speed`).
    fn waits_before(&self, enter: f64) -> bool {
        let v = if self.s == 0.0 { 0.0 } else { self.v };
        self.s + v * v / (2.0 * B_COMFORT) <= enter
    }
}

/// A granted plan, until arc length `until`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Plan {
    pub until: f64,
    how: How,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum How {
    /// The ground truth's progress from where the vehicle is, `lag` seconds behind it.
    Replay {
        lag: f64,
    },
    Speed(SpeedPlan),
}

impl Plan {
    /// Arc length and speed at time `t`.
    pub fn at(&self, profile: &Profile, t: f64, dt: f64) -> (f64, f64) {
        match self.how {
            How::Replay { lag } => {
                let s = profile.arc_at(t - lag);
                (s, (s - profile.arc_at(t - lag - dt)) / dt)
            }
            How::Speed(p) => p.at(t),
        }
    }

    /// When it reaches arc length `s`.
    fn time_at(&self, profile: &Profile, s: f64) -> f64 {
        match self.how {
            How::Replay { lag } => profile.time_leaving(s) + lag,
            How::Speed(p) => p.time_at(s),
        }
    }
}

/// A ground-truth plan from where `p` is would start at about its present speed (from a
/// standstill it would jump to the ground truth's), or `p` leaves its start as its ground
/// truth does.
fn replays_smoothly(profile: &Profile, p: &Place) -> bool {
    p.s == 0.0 || (profile.desired_speed(p.s) - p.v).abs() <= REPLAY_DV
}

/// From arc length `s0` at time `t0` and speed `v0`, change speed at [`PLAN_ACCEL`] to
/// `cruise`, then keep it.
#[derive(Clone, Copy, Debug, PartialEq)]
struct SpeedPlan {
    t0: f64,
    s0: f64,
    v0: f64,
    cruise: f64,
}

impl SpeedPlan {
    /// From `p` at time `now` to `cruise` (at least 0.5 m/s).
    fn new(now: f64, p: &Place, cruise: f64) -> SpeedPlan {
        SpeedPlan {
            t0: now,
            s0: p.s,
            v0: p.v,
            cruise: cruise.max(0.5),
        }
    }

    /// The signed rate to its cruise speed, the seconds to reach it, and the metres it takes.
    fn changing(&self) -> (f64, f64, f64) {
        let a = if self.cruise >= self.v0 {
            PLAN_ACCEL
        } else {
            -PLAN_ACCEL
        };
        let t = (self.cruise - self.v0) / a;
        (a, t, self.v0 * t + 0.5 * a * t * t)
    }

    /// Arc length and speed at time `t`.
    fn at(&self, t: f64) -> (f64, f64) {
        let tau = (t - self.t0).max(0.0);
        let (a, t_change, d_change) = self.changing();
        if tau <= t_change {
            (
                self.s0 + self.v0 * tau + 0.5 * a * tau * tau,
                self.v0 + a * tau,
            )
        } else {
            (
                self.s0 + d_change + self.cruise * (tau - t_change),
                self.cruise,
            )
        }
    }

    /// When it reaches arc length `s` (its start time if it is there already).
    fn time_at(&self, s: f64) -> f64 {
        let d = (s - self.s0).max(0.0);
        let (a, t_change, d_change) = self.changing();
        let tau = if d <= d_change {
            ((self.v0 * self.v0 + 2.0 * a * d).max(0.0).sqrt() - self.v0) / a
        } else {
            t_change + (d - d_change) / self.cruise
        };
        self.t0 + tau
    }
}

/// The plans granted so far and their windows, and where each vehicle without one stops; part
/// of the world's state.
#[derive(Clone, Debug, Default)]
pub(super) struct Reservations {
    /// Per pair of routes: (vehicle, entry, exit), absolute seconds.
    windows: Vec<Vec<(usize, f64, f64)>>,
    plans: Vec<Option<Plan>>,
    stops: Vec<Option<f64>>,
}

impl Reservations {
    pub fn new(zones: &Zones) -> Reservations {
        let n = zones.along.len();
        Reservations {
            windows: vec![Vec::new(); zones.pairs],
            plans: vec![None; n],
            stops: vec![None; n],
        }
    }

    /// Grants the plans that fit, at time `now` (seconds), and finds where the others stop.
    /// `profiles`: each vehicle's ground truth along its route.
    pub fn update(
        &mut self,
        zones: &Zones,
        places: &[Option<Place>],
        profiles: &[Option<&Profile>],
        now: f64,
    ) {
        for (i, p) in places.iter().enumerate() {
            self.stops[i] = None;
            let Some(p) = p.filter(|p| p.departing || p.waiting) else {
                self.plans[i] = None;
                continue;
            };
            if self.plans[i].is_some_and(|plan| p.s < plan.until) {
                continue;
            }
            self.plans[i] = None;
            let ahead: Vec<&Zone> = zones.along[i].iter().filter(|z| z.exit > p.s).collect();
            let Some(enter) = ahead.iter().map(|z| z.enter).reduce(f64::min) else {
                continue;
            };
            let reach = REQUEST_MIN_M
                .max(REQUEST_S * p.v)
                .max(p.v * p.v / (2.0 * B_COMFORT) + S0);
            if enter - p.s > reach {
                continue;
            }
            let until = ahead.iter().map(|z| z.exit).fold(p.s, f64::max);
            // Its ground truth's progress from here, else its desired speed, else faster up to
            // its top speed: the first plan whose windows fit. One waiting at its start asks
            // for its ground truth's, departure included, and for nothing else.
            let Some(profile) = profiles[i] else { continue };
            let lag = (now - profile.time_leaving(p.s)).max(0.0);
            let speeds = if p.departing { &PLAN_SPEEDS[..] } else { &[] };
            let hows = std::iter::once(How::Replay { lag })
                .filter(|_| lag.is_finite() && replays_smoothly(profile, &p))
                .chain(speeds.iter().map(|&f| {
                    How::Speed(SpeedPlan::new(
                        now,
                        &p,
                        (f * p.cruise).min(p.top.max(p.cruise)),
                    ))
                }));
            let granted = hows.map(|how| Plan { until, how }).find_map(|plan| {
                let windows = self.windows_of(&plan, profile, &ahead);
                let fits = ahead.iter().zip(&windows).all(|(z, &(_, t_in, t_out))| {
                    self.fits(z, (t_in, t_out), places[z.other].as_ref(), now)
                });
                fits.then_some((plan, windows))
            });
            if let Some((plan, windows)) = granted {
                for (pair, t_in, t_out) in windows {
                    self.windows[pair].push((i, t_in, t_out));
                }
                self.plans[i] = Some(plan);
            } else if p.departing {
                // Before the next zone it is not in yet: stopping inside one blocks its other
                // vehicle for good.
                self.stops[i] = ahead
                    .iter()
                    .map(|z| z.enter)
                    .filter(|&e| e > p.s)
                    .reduce(f64::min)
                    .map(|e| e - p.s);
            }
        }
    }

    /// `plan`'s window on each zone of `ahead`: (pair, entry, exit), absolute seconds; one that
    /// parks in a zone stays in it.
    fn windows_of(
        &self,
        plan: &Plan,
        profile: &Profile,
        ahead: &[&Zone],
    ) -> Vec<(usize, f64, f64)> {
        ahead
            .iter()
            .map(|z| {
                let exit = if z.to_goal {
                    f64::INFINITY
                } else {
                    plan.time_at(profile, z.exit)
                };
                (z.pair, plan.time_at(profile, z.enter), exit)
            })
            .collect()
    }

    /// Whether a window on zone `z` fits with what its other vehicle holds or does there.
    fn fits(&self, z: &Zone, (t_in, t_out): (f64, f64), other: Option<&Place>, now: f64) -> bool {
        let stands_in = other.is_some_and(|o| {
            self.plans[z.other].is_none() && o.s < z.other_exit && !o.waits_before(z.other_enter)
        });
        let clear = self.windows[z.pair].iter().all(|&(who, a, b)| {
            who != z.other || b < now || t_out + BUFFER_S < a || b + BUFFER_S < t_in
        });
        clear && !stands_in
    }

    /// For every ordered pair (`me`, `j`), flat `me * n + j`: whether `me`'s granted plan
    /// keeps clear of `j` by itself. So it does where `j` holds a plan (the windows keep them
    /// apart), and where `j` has none but can still stop before their zone: it will wait
    /// there, since its request would not fit, or stand where it stands.
    pub fn foreseen(&self, zones: &Zones, places: &[Option<Place>]) -> Vec<bool> {
        let n = self.plans.len();
        let mut out = vec![false; n * n];
        for me in (0..n).filter(|&i| self.plans[i].is_some()) {
            for z in &zones.along[me] {
                let j = z.other;
                out[me * n + j] = self.plans[j].is_some()
                    || places[j].is_some_and(|o| o.waits_before(z.other_enter));
            }
        }
        out
    }

    /// Vehicle `i`'s granted plan, while it drives one.
    pub fn plan(&self, i: usize) -> Option<Plan> {
        self.plans[i]
    }

    /// Gives up vehicle `i`'s plan at time `now` (it had to brake for something the plan did
    /// not foresee), and its windows not yet begun: it will not keep them, and one to the end
    /// of the episode would shut its zone for good. Where it stands, it still blocks the zone.
    pub fn give_up(&mut self, i: usize, now: f64) {
        self.plans[i] = None;
        for windows in &mut self.windows {
            windows.retain(|w| w.0 != i || w.1 <= now);
        }
    }

    /// How far vehicle `i`, without a plan, may go along its route from where it was at the
    /// last update, metres (None: as far as it likes).
    pub fn stop(&self, i: usize) -> Option<f64> {
        self.stops[i]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.1;

    fn route(from: (f64, f64), to: (f64, f64)) -> Route {
        let theta = (to.1 - from.1).atan2(to.0 - from.0);
        Route {
            start: Pose2::new(from.0, from.1, theta),
            goal: Pose2::new(to.0, to.1, theta),
            cruise_speed: 10.0,
        }
    }

    /// A ground truth along `route` at 10 m/s, leaving at `depart_s`.
    fn driven(route: &Route, depart_s: f64) -> Profile {
        let steps = ((route.length() / 10.0 + depart_s) / DT) as usize + 2;
        let poses: Vec<Pose2> = (0..steps)
            .map(|k| {
                let t = (k as f64 * DT - depart_s).max(0.0);
                route.pose_at((10.0 * t).min(route.length()))
            })
            .collect();
        Profile::new(&poses, route, DT)
    }

    fn car(route: &Route) -> Option<Reserver<'_>> {
        Some(Reserver {
            route,
            half_length: 2.25,
            half_width: 0.9,
        })
    }

    fn zones_of(routes: &[Route]) -> Zones {
        Zones::new(&routes.iter().map(car).collect::<Vec<_>>())
    }

    fn at(s: f64, v: f64) -> Option<Place> {
        Some(Place {
            s,
            v,
            cruise: 10.0,
            top: 10.0,
            departing: true,
            waiting: false,
        })
    }

    /// Two routes crossing at right angles 40 m from their starts: one zone each, 2 × (0.9 +
    /// 0.3) + 2 × 2.25 long around 40 m (a right angle adds nothing for the corners). One lane
    /// has none; a shallow merge and a head-on pair have one.
    #[test]
    fn zones_are_where_a_footprint_meets_the_other_corridor() {
        let (a, b) = (
            route((-40.0, 0.0), (40.0, 0.0)),
            route((0.0, -40.0), (0.0, 40.0)),
        );
        let zones = zones_of(&[a, b]);
        for i in 0..2 {
            let z = &zones.along[i][0];
            assert!((z.enter - (40.0 - 1.2 - 2.25)).abs() <= SAMPLE_M, "{z:?}");
            assert!((z.exit - (40.0 + 1.2 + 2.25)).abs() <= SAMPLE_M, "{z:?}");
            assert_eq!(z.other, 1 - i);
        }
        let beside = route((-40.0, 5.0), (40.0, 5.0));
        let lane = route((-30.0, 1.0), (50.0, 1.0));
        let merge = route((-40.0, 8.0), (40.0, -6.0));
        let against = route((40.0, 1.0), (-40.0, 1.0));
        assert!(zones_of(&[a, beside]).along[0].is_empty());
        assert!(zones_of(&[a, lane]).along[0].is_empty());
        assert_eq!(zones_of(&[a, merge]).along[0].len(), 1);
        assert_eq!(zones_of(&[a, against]).along[0].len(), 1);
    }

    /// A speed plan passes each arc length at the time it says it does, speeding up or
    /// slowing down; a ground-truth plan replays the ground truth as late as the vehicle is.
    #[test]
    fn plans_are_where_they_say_when_they_say() {
        let p = Place {
            s: 5.0,
            v: 2.0,
            ..at(0.0, 0.0).unwrap()
        };
        for cruise in [12.0, 1.0] {
            let plan = SpeedPlan::new(3.0, &p, cruise);
            for t in [3.0, 4.0, 9.0, 20.0] {
                let (s, _) = plan.at(t);
                assert!((plan.time_at(s) - t).abs() < 1e-9, "{cruise} {t}");
            }
            assert_eq!(plan.at(30.0).1, cruise);
        }
        let r = route((0.0, 0.0), (80.0, 0.0));
        let gt = driven(&r, 1.0);
        let late = Plan {
            until: 80.0,
            how: How::Replay { lag: 2.0 },
        };
        let (s, v) = late.at(&gt, 5.0, DT);
        assert!(
            (s - 20.0).abs() < 1e-9 && (v - 10.0).abs() < 1e-9,
            "{s} {v}"
        );
        assert!((late.time_at(&gt, 20.0) - 5.0).abs() < 1e-9);
    }

    /// Two routes crossing at right angles 40 m from their starts, driven at 10 m/s, the
    /// second leaving `b_departs` seconds after the first.
    fn crossing(b_departs: f64) -> (Zones, [Profile; 2]) {
        let (a, b) = (
            route((-40.0, 0.0), (40.0, 0.0)),
            route((0.0, -40.0), (0.0, 40.0)),
        );
        let gts = [driven(&a, 0.0), driven(&b, b_departs)];
        (zones_of(&[a, b]), gts)
    }

    /// Of two whose ground truths pass one zone 3 s apart, each gets its ground truth. When
    /// the first is 3 s late, the second, asking first, gets the zone; the first's windows
    /// no longer fit, it waits before the zone, and gets a plan once the second is through.
    #[test]
    fn the_first_to_ask_gets_the_zone_and_the_other_waits_its_turn() {
        let (zones, gts) = crossing(3.0);
        let profiles = [Some(&gts[0]), Some(&gts[1])];
        let mut on_time = Reservations::new(&zones);
        on_time.update(&zones, &[at(30.0, 10.0), at(0.0, 10.0)], &profiles, 3.0);
        assert!(on_time.plan(0).is_some() && on_time.plan(1).is_some());
        let mut late = Reservations::new(&zones);
        late.update(&zones, &[None, at(0.0, 10.0)], &profiles, 3.0);
        assert!(late.plan(1).is_some());
        late.update(&zones, &[at(0.0, 10.0), at(1.0, 10.0)], &profiles, 3.1);
        assert_eq!(late.plan(0), None);
        assert_eq!(late.stop(0), Some(zones.along[0][0].enter));
        late.update(&zones, &[at(20.0, 5.0), at(60.0, 10.0)], &profiles, 8.0);
        assert!(late.plan(0).is_some());
    }

    /// A plan given up before its zone frees the zone's window for the other vehicle.
    #[test]
    fn a_plan_given_up_frees_its_windows() {
        let (zones, gts) = crossing(0.0);
        let profiles = [Some(&gts[0]), Some(&gts[1])];
        let mut r = Reservations::new(&zones);
        r.update(&zones, &[at(0.0, 10.0), None], &profiles, 0.0);
        assert!(r.plan(0).is_some());
        r.update(&zones, &[at(1.0, 10.0), at(1.0, 10.0)], &profiles, 0.1);
        assert_eq!(r.plan(1), None, "vehicle 0 holds the zone");
        r.give_up(0, 0.2);
        r.update(&zones, &[None, at(2.0, 10.0)], &profiles, 0.2);
        assert!(r.plan(1).is_some());
    }

    /// One without a plan that can no longer stop comfortably before the zone (it gave its
    /// plan up too late) keeps the zone as one standing in it does; one that can still stop is
    /// foreseen by the other's plan, which then neither follows nor yields to it.
    #[test]
    fn one_without_a_plan_keeps_a_zone_it_cannot_stop_before() {
        let (zones, gts) = crossing(0.0);
        let profiles = [Some(&gts[0]), Some(&gts[1])];
        let enter = zones.along[0][0].enter;
        for (s, stops) in [(enter - 30.0, true), (enter - 10.0, false)] {
            // Not departing: it asks for nothing and holds no plan.
            let no_plan = Some(Place {
                departing: false,
                ..at(s, 10.0).unwrap()
            });
            let mut r = Reservations::new(&zones);
            let places = [no_plan, at(0.0, 10.0)];
            r.update(&zones, &places, &profiles, 0.0);
            assert_eq!(r.plan(1).is_some(), stops, "{s}");
            if stops {
                assert!(
                    r.foreseen(&zones, &places)[2],
                    "vehicle 1 foresees vehicle 0"
                );
            }
        }
    }

    /// Late and standing, a vehicle is not granted its ground truth's progress (it would jump
    /// to the ground truth's speed) but a plan that speeds up from its own.
    #[test]
    fn a_standing_vehicle_starts_its_plan_from_its_own_speed() {
        let (zones, gts) = crossing(0.0);
        let profiles = [Some(&gts[0]), Some(&gts[1])];
        let mut r = Reservations::new(&zones);
        r.update(&zones, &[at(30.0, 0.0), None], &profiles, 5.0);
        let plan = r.plan(0).expect("a plan");
        let (_, v) = plan.at(&gts[0], 5.0 + DT, DT);
        assert!(v <= PLAN_ACCEL * DT + 1e-9, "{v}");
    }

    /// One standing in a zone without a plan (here stopped at its start) keeps every plan out
    /// of the zone; a vehicle that parks in a zone holds it to the end of the episode.
    #[test]
    fn a_vehicle_standing_or_parking_in_a_zone_keeps_it() {
        let a = route((-40.0, 0.0), (40.0, 0.0));
        let (start_in, goal_in) = (
            route((0.0, -1.0), (0.0, 80.0)),
            route((0.0, -80.0), (0.0, 1.0)),
        );
        for (other, waiting) in [(start_in, true), (goal_in, false)] {
            let zones = zones_of(&[a, other]);
            let gts = [
                driven(&a, 0.0),
                driven(&other, if waiting { 20.0 } else { 0.0 }),
            ];
            let profiles = [Some(&gts[0]), Some(&gts[1])];
            let mut r = Reservations::new(&zones);
            let there = if waiting {
                Some(Place {
                    departing: false,
                    waiting: false,
                    ..at(0.0, 10.0).unwrap()
                })
            } else {
                r.update(&zones, &[None, at(70.0, 10.0)], &profiles, 7.0);
                assert!(r.plan(1).is_some());
                at(75.0, 10.0)
            };
            r.update(&zones, &[at(20.0, 10.0), there], &profiles, 2.0 + 7.0);
            assert_eq!(r.plan(0), None, "{waiting}");
            assert!(r.stop(0).is_some());
        }
    }
}
