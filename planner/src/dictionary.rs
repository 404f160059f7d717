//! The trajectory dictionary 𝕊 = {S^i} (paper, "Trajectory Generation"): N = 80 candidates ×
//! W = 15 waypoints, generated from linear and angular acceleration limits. Every agent builds
//! the same [`DictionarySet`], so a query carries only the ego's pose and a [`DictionaryId`].
//!
//! A candidate is a unicycle driven by a constant longitudinal acceleration `a` (speed clamped
//! at 0: a vehicle stops and holds, it never reverses) and a yaw rate that tracks a fixed
//! fraction `f` of the largest admissible yaw rate, `ω_lim(v) = min(a_lat / v, κ_max · v)`, at
//! no more than `α_max` rad/s². Initial yaw rate is 0. The state is integrated with `substeps`
//! midpoint steps per waypoint interval.
//!
//! Index order (fixed; ties in the ranking go to the lower index, so the mildest manoeuvre
//! comes first):
//! - 0..16, straight (`f = 0`): `a` = 0, −0.1·b, +0.2·a⁺, −0.2·b, +0.4·a⁺, −0.3·b, +0.6·a⁺, −0.4·b,
//!   +0.8·a⁺, −0.5·b, +1.0·a⁺, −0.6·b, −0.7·b, −0.8·b, −0.9·b, −1.0·b, with a⁺ the acceleration
//!   and b the braking limit (defaults: 0, −0.6, +0.6, −1.2, +1.2, …, +3.0, −3.6, …, −6.0 m/s²);
//! - 16..80, turns: index 16 + 8·m + n, with turn `m` in (left ¼, right ¼, left ½, right ½,
//!   left ¾, right ¾, left 1, right 1) and longitudinal level `n` in
//!   (0, −0.2·b, +0.4·a⁺, −0.4·b, +0.8·a⁺, −0.6·b, −0.8·b, −1.0·b).
//!
//! Speed is binned: bin `b` covers [b·w, (b+1)·w) m/s (w = 1 m/s, 20 bins, faster vehicles use
//! the last) and its dictionary starts at the bin centre (b + ½)·w, so even bin 0 moves and its
//! 80 candidates stay distinct.

use crate::error::Error;
use mate_wire::Pose2;
use mate_wire::defaults::{CANDIDATES, FRAME_DT, T_FUTURE, WAYPOINTS};
use serde::{Deserialize, Serialize};

/// Planning horizon in seconds: T⁺ · frame period (2.5 s).
pub const HORIZON_S: f64 = T_FUTURE as f64 * FRAME_DT;

/// Time in seconds of waypoint index `k` (0-based; the paper's j = k + 1): (k + 1) · H / W.
pub fn waypoint_time(k: usize) -> f64 {
    (k + 1) as f64 * HORIZON_S / WAYPOINTS as f64
}

/// Forecast frame index (0-based) that waypoint index `k` (0-based) samples: the paper's
/// t = ⌈j · T⁺ / W⌉ = ⌈j / 3⌉ with j = k + 1, the first frame at or after the waypoint's time.
pub fn waypoint_frame(k: usize) -> usize {
    ((k + 1) * T_FUTURE).div_ceil(WAYPOINTS) - 1
}

/// Straight longitudinal levels, in index order: (sign, fraction of the limit). Sign +1 uses the
/// acceleration limit, −1 the braking limit.
const STRAIGHT: [(f64, f64); 16] = [
    (0.0, 0.0),
    (-1.0, 0.1),
    (1.0, 0.2),
    (-1.0, 0.2),
    (1.0, 0.4),
    (-1.0, 0.3),
    (1.0, 0.6),
    (-1.0, 0.4),
    (1.0, 0.8),
    (-1.0, 0.5),
    (1.0, 1.0),
    (-1.0, 0.6),
    (-1.0, 0.7),
    (-1.0, 0.8),
    (-1.0, 0.9),
    (-1.0, 1.0),
];
/// Turn families, in index order: signed fraction of ω_lim (+ left).
const TURNS: [f64; 8] = [0.25, -0.25, 0.5, -0.5, 0.75, -0.75, 1.0, -1.0];
/// Longitudinal levels used with turns, in index order.
const TURN_LEVELS: [(f64, f64); 8] = [
    (0.0, 0.0),
    (-1.0, 0.2),
    (1.0, 0.4),
    (-1.0, 0.4),
    (1.0, 0.8),
    (-1.0, 0.6),
    (-1.0, 0.8),
    (-1.0, 1.0),
];

const _: () = assert!(STRAIGHT.len() + TURNS.len() * TURN_LEVELS.len() == CANDIDATES);

/// Version of the candidate layout above; part of every id, bump it when the layout changes.
const LAYOUT_TAG: &[u8] = b"mate-dictionary/layout-1";

/// Kinematic limits every candidate respects.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Limits {
    /// Largest forward acceleration, m/s².
    pub max_accel: f64,
    /// Largest braking deceleration (a magnitude), m/s².
    pub max_brake: f64,
    /// Largest lateral acceleration v·|ω|, m/s².
    pub max_lateral_accel: f64,
    /// Largest curvature |ω| / v, 1/m (1 / minimum turning radius).
    pub max_curvature: f64,
    /// Largest yaw acceleration |ω̇|, rad/s².
    pub max_yaw_accel: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_accel: 3.0,
            max_brake: 6.0,
            max_lateral_accel: 4.0,
            max_curvature: 0.2,
            max_yaw_accel: 1.5,
        }
    }
}

impl Limits {
    fn validate(&self) -> Result<(), Error> {
        let named = [
            ("max_accel", self.max_accel),
            ("max_brake", self.max_brake),
            ("max_lateral_accel", self.max_lateral_accel),
            ("max_curvature", self.max_curvature),
            ("max_yaw_accel", self.max_yaw_accel),
        ];
        for (name, v) in named {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::InvalidDictionary(format!(
                    "limits.{name} = {v} must be finite and > 0"
                )));
            }
        }
        // ω_lim(v) changes at most κ_max·|v̇| rad/s² (both branches), so the yaw rate can follow
        // it within α_max only if κ_max · max(a⁺, b) ≤ α_max.
        let need = self.max_curvature * self.max_accel.max(self.max_brake);
        if need > self.max_yaw_accel {
            return Err(Error::InvalidDictionary(format!(
                "limits.max_yaw_accel = {} must be ≥ max_curvature · max(max_accel, max_brake) = {need}",
                self.max_yaw_accel
            )));
        }
        Ok(())
    }

    /// ω_lim(v) = min(a_lat / v, κ_max · v), rad/s.
    fn yaw_rate_limit(&self, v: f64) -> f64 {
        let by_curvature = self.max_curvature * v;
        if v > 0.0 {
            by_curvature.min(self.max_lateral_accel / v)
        } else {
            0.0
        }
    }
}

/// Everything a dictionary is a function of. Its [`DictionaryId`] hashes all of it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DictionaryParams {
    /// Speed at planning time, m/s (a bin centre in a [`DictionarySet`]).
    pub initial_speed: f64,
    pub limits: Limits,
    /// Integration steps per waypoint interval.
    pub substeps: u32,
}

/// Stable identity of a dictionary: FNV-1a (64 bit) over its canonical encoding (see
/// [`DictionaryParams::id`]). Identical in every process and on every platform.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct DictionaryId(pub u64);

impl std::fmt::Display for DictionaryId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:016x}", self.0)
    }
}

pub use mate_wire::fnv1a64;

impl DictionaryParams {
    /// The canonical encoding: the layout tag, then little-endian u32 candidates, waypoints,
    /// substeps, then the IEEE-754 bits (little-endian u64) of horizon, initial speed,
    /// max_accel, max_brake, max_lateral_accel, max_curvature, max_yaw_accel.
    pub fn canonical_bytes(&self) -> Vec<u8> {
        let mut b = Vec::with_capacity(LAYOUT_TAG.len() + 12 + 7 * 8);
        b.extend_from_slice(LAYOUT_TAG);
        for v in [CANDIDATES as u32, WAYPOINTS as u32, self.substeps] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        let l = &self.limits;
        for v in [
            HORIZON_S,
            self.initial_speed,
            l.max_accel,
            l.max_brake,
            l.max_lateral_accel,
            l.max_curvature,
            l.max_yaw_accel,
        ] {
            b.extend_from_slice(&v.to_bits().to_le_bytes());
        }
        b
    }

    pub fn id(&self) -> DictionaryId {
        DictionaryId(fnv1a64(&self.canonical_bytes()))
    }
}

/// What one candidate does: constant longitudinal acceleration and a turn fraction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Maneuver {
    /// Longitudinal acceleration until the vehicle stops, m/s².
    pub accel: f64,
    /// Signed fraction of ω_lim the yaw rate tracks (+ left, − right, 0 straight).
    pub turn: f64,
}

/// The maneuver of candidate `i` under `limits` (the index order of the module docs).
pub fn maneuver(i: usize, limits: &Limits) -> Option<Maneuver> {
    let level = |(sign, frac): (f64, f64)| {
        if sign > 0.0 {
            frac * limits.max_accel
        } else {
            -frac * limits.max_brake
        }
    };
    if i < STRAIGHT.len() {
        return Some(Maneuver {
            accel: level(STRAIGHT[i]),
            turn: 0.0,
        });
    }
    let m = i - STRAIGHT.len();
    let (turn, lon) = (m / TURN_LEVELS.len(), m % TURN_LEVELS.len());
    (turn < TURNS.len()).then(|| Maneuver {
        accel: level(TURN_LEVELS[lon]),
        turn: TURNS[turn],
    })
}

/// One waypoint of one candidate, in the ego's frame at planning time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Waypoint {
    /// Seconds after planning time.
    pub time_s: f64,
    /// Pose in the ego frame at planning time (+x forward, +y left), metres and radians.
    pub pose: Pose2,
    /// Speed, m/s.
    pub speed: f64,
    /// Yaw rate, rad/s (+ counter-clockwise).
    pub yaw_rate: f64,
}

/// One speed bin's N × W candidates. Waypoint (i, k) is stored at i·W + k.
#[derive(Clone, Debug)]
pub struct Dictionary {
    params: DictionaryParams,
    id: DictionaryId,
    maneuvers: Vec<Maneuver>,
    waypoints: Vec<Waypoint>,
    /// Positions as f32 for the sampling loop.
    xy: Vec<[f32; 2]>,
    /// Heading directions (cos θ, sin θ) as f32, for the footprint's sample points.
    heading: Vec<[f32; 2]>,
}

impl Dictionary {
    pub fn new(params: DictionaryParams) -> Result<Self, Error> {
        params.limits.validate()?;
        if !(params.initial_speed.is_finite() && params.initial_speed >= 0.0) {
            return Err(Error::InvalidDictionary(format!(
                "initial_speed = {} must be finite and ≥ 0",
                params.initial_speed
            )));
        }
        if params.substeps == 0 {
            return Err(Error::InvalidDictionary("substeps must be ≥ 1".into()));
        }
        let limits = &params.limits;
        let maneuvers: Vec<Maneuver> = (0..CANDIDATES)
            .filter_map(|i| maneuver(i, limits))
            .collect();
        let mut waypoints = Vec::with_capacity(CANDIDATES * WAYPOINTS);
        let dt = substep(params.substeps);
        let substeps = params.substeps as usize;
        for m in &maneuvers {
            integrate(
                m,
                limits,
                params.initial_speed,
                dt,
                WAYPOINTS * substeps,
                0.0,
                |n, u| {
                    if n % substeps == 0 {
                        waypoints.push(u.waypoint(waypoint_time(n / substeps - 1)));
                    }
                },
            );
        }
        let xy = waypoints
            .iter()
            .map(|p| [p.pose.x as f32, p.pose.y as f32])
            .collect();
        let heading = waypoints
            .iter()
            .map(|p| [p.pose.theta.cos() as f32, p.pose.theta.sin() as f32])
            .collect();
        Ok(Self {
            id: params.id(),
            params,
            maneuvers,
            waypoints,
            xy,
            heading,
        })
    }

    pub fn id(&self) -> DictionaryId {
        self.id
    }

    pub fn params(&self) -> &DictionaryParams {
        &self.params
    }

    /// Initial speed the candidates start from, m/s.
    pub fn initial_speed(&self) -> f64 {
        self.params.initial_speed
    }

    /// N.
    pub fn candidates(&self) -> usize {
        self.maneuvers.len()
    }

    /// W.
    pub fn waypoints_per_candidate(&self) -> usize {
        WAYPOINTS
    }

    pub fn maneuver(&self, i: usize) -> &Maneuver {
        &self.maneuvers[i]
    }

    /// Waypoint `k` (0-based) of candidate `i`.
    pub fn waypoint(&self, i: usize, k: usize) -> &Waypoint {
        &self.waypoints[i * WAYPOINTS + k]
    }

    /// The W waypoints of candidate `i`.
    pub fn trajectory(&self, i: usize) -> &[Waypoint] {
        &self.waypoints[i * WAYPOINTS..(i + 1) * WAYPOINTS]
    }

    /// Candidate `i` as a motion in continuous time, without the dictionary around it.
    pub fn motion(&self, i: usize) -> CandidateMotion {
        CandidateMotion {
            maneuver: self.maneuvers[i],
            initial_speed: self.params.initial_speed,
            limits: self.params.limits,
            substeps: self.params.substeps,
        }
    }

    /// State of candidate `i` at `t` seconds after planning time, in the ego frame at planning
    /// time (see [`CandidateMotion::state_at`]); at a waypoint's time it is that waypoint.
    pub fn state_at(&self, i: usize, t: f64) -> Waypoint {
        self.motion(i).state_at(t)
    }

    /// Pose of candidate `i` at `t` seconds after planning time, ego frame at planning time.
    pub fn pose_at(&self, i: usize, t: f64) -> Pose2 {
        self.motion(i).state_at(t).pose
    }

    /// All N·W waypoints, candidate-major.
    pub fn all_waypoints(&self) -> &[Waypoint] {
        &self.waypoints
    }

    /// Ego-frame positions as f32, candidate-major (the sampler's input).
    pub fn positions_f32(&self) -> &[[f32; 2]] {
        &self.xy
    }

    /// Ego-frame heading directions (cos θ, sin θ) as f32, candidate-major.
    pub fn headings_f32(&self) -> &[[f32; 2]] {
        &self.heading
    }
}

/// One candidate of a [`Dictionary`] as a motion in continuous time: its manoeuvre and what
/// the dictionary integrates it with. Small and `Copy`, so a vehicle can keep executing a plan
/// after the dictionary it came from is gone.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CandidateMotion {
    pub maneuver: Maneuver,
    /// Speed at planning time, m/s.
    pub initial_speed: f64,
    pub limits: Limits,
    /// Integration steps per waypoint interval.
    pub substeps: u32,
}

impl CandidateMotion {
    /// State at `t` seconds after planning time, in the ego frame at planning time: the
    /// dictionary's own integrator run for the whole substeps before `t`, then one partial
    /// step to `t`. At a waypoint's time it reproduces the stored waypoint; before 0 it is the
    /// start; past the horizon the manoeuvre simply goes on.
    pub fn state_at(&self, t: f64) -> Waypoint {
        let t = t.max(0.0);
        let dt = substep(self.substeps);
        let u = t / dt;
        let near = u.round();
        // A time on the substep grid (every waypoint's) takes exactly the dictionary's steps.
        let (steps, rest) = if (u - near).abs() < 1e-9 {
            (near as usize, 0.0)
        } else {
            let whole = u.floor();
            (whole as usize, t - whole * dt)
        };
        let state = integrate(
            &self.maneuver,
            &self.limits,
            self.initial_speed,
            dt,
            steps,
            rest,
            |_, _| {},
        );
        state.waypoint(t)
    }

    /// Pose at `t` seconds after planning time, ego frame at planning time.
    pub fn pose_at(&self, t: f64) -> Pose2 {
        self.state_at(t).pose
    }
}

/// Length of one integration step, seconds.
fn substep(substeps: u32) -> f64 {
    HORIZON_S / (WAYPOINTS as f64 * substeps as f64)
}

/// The candidate's unicycle state, ego frame at planning time.
#[derive(Clone, Copy, Debug)]
struct Unicycle {
    x: f64,
    y: f64,
    theta: f64,
    v: f64,
    w: f64,
}

impl Unicycle {
    /// One midpoint step of `h` seconds.
    fn step(&mut self, m: &Maneuver, limits: &Limits, h: f64) {
        let v1 = (self.v + m.accel * h).max(0.0);
        let lim = limits.yaw_rate_limit(v1);
        let step = limits.max_yaw_accel * h;
        // Track the target within α_max; the clamp to ±ω_lim never binds when the limits
        // validate (see Limits::validate), it only guards rounding.
        let w1 = (self.w + (m.turn * lim - self.w).clamp(-step, step)).clamp(-lim, lim);
        let (vm, wm) = (0.5 * (self.v + v1), 0.5 * (self.w + w1));
        let thm = self.theta + 0.5 * wm * h;
        self.x += vm * thm.cos() * h;
        self.y += vm * thm.sin() * h;
        self.theta += wm * h;
        (self.v, self.w) = (v1, w1);
    }

    fn waypoint(&self, time_s: f64) -> Waypoint {
        Waypoint {
            time_s,
            pose: Pose2::new(self.x, self.y, self.theta),
            speed: self.v,
            yaw_rate: self.w,
        }
    }
}

/// The one integrator of every candidate: `steps` whole steps of `dt` from rest at the origin
/// (speed `v0`, yaw rate 0), `visit` seeing the state after each (counted from 1), then one
/// partial step of `rest` seconds when `rest` > 0.
fn integrate(
    m: &Maneuver,
    limits: &Limits,
    v0: f64,
    dt: f64,
    steps: usize,
    rest: f64,
    mut visit: impl FnMut(usize, &Unicycle),
) -> Unicycle {
    let mut u = Unicycle {
        x: 0.0,
        y: 0.0,
        theta: 0.0,
        v: v0,
        w: 0.0,
    };
    for n in 1..=steps {
        u.step(m, limits, dt);
        visit(n, &u);
    }
    if rest > 0.0 {
        u.step(m, limits, rest);
    }
    u
}

/// How a [`DictionarySet`] bins speeds.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DictionarySetParams {
    /// Width of a speed bin, m/s.
    pub bin_width: f64,
    /// Number of bins; speeds ≥ bins · bin_width use the last one.
    pub bins: usize,
    pub limits: Limits,
    pub substeps: u32,
}

impl Default for DictionarySetParams {
    fn default() -> Self {
        Self {
            bin_width: 1.0,
            bins: 20,
            limits: Limits::default(),
            substeps: 20,
        }
    }
}

/// One dictionary per speed bin; every agent holds the same set.
#[derive(Clone, Debug)]
pub struct DictionarySet {
    params: DictionarySetParams,
    dictionaries: Vec<Dictionary>,
}

impl DictionarySet {
    pub fn new(params: DictionarySetParams) -> Result<Self, Error> {
        if !(params.bin_width.is_finite() && params.bin_width > 0.0) || params.bins == 0 {
            return Err(Error::InvalidDictionary(format!(
                "bin_width = {} must be finite and > 0 and bins = {} ≥ 1",
                params.bin_width, params.bins
            )));
        }
        let dictionaries = (0..params.bins)
            .map(|b| {
                Dictionary::new(DictionaryParams {
                    initial_speed: (b as f64 + 0.5) * params.bin_width,
                    limits: params.limits,
                    substeps: params.substeps,
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        for (i, a) in dictionaries.iter().enumerate() {
            if dictionaries[..i].iter().any(|b| b.id == a.id) {
                return Err(Error::InvalidDictionary(format!(
                    "two bins share the id {}",
                    a.id
                )));
            }
        }
        Ok(Self {
            params,
            dictionaries,
        })
    }

    pub fn params(&self) -> &DictionarySetParams {
        &self.params
    }

    /// The bin of a speed in m/s: ⌊v / w⌋, clamped to the bins (negative or NaN: bin 0).
    pub fn bin_of(&self, speed: f64) -> usize {
        let b = (speed / self.params.bin_width).floor();
        if b >= 0.0 {
            (b as usize).min(self.params.bins - 1)
        } else {
            0
        }
    }

    /// The dictionary a vehicle driving at `speed` m/s plans with.
    pub fn for_speed(&self, speed: f64) -> &Dictionary {
        &self.dictionaries[self.bin_of(speed)]
    }

    /// The dictionary a query names.
    pub fn get(&self, id: DictionaryId) -> Result<&Dictionary, Error> {
        self.dictionaries
            .iter()
            .find(|d| d.id == id)
            .ok_or(Error::UnknownDictionary(id.0))
    }

    pub fn iter(&self) -> impl Iterator<Item = &Dictionary> {
        self.dictionaries.iter()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::OnceLock;

    fn set() -> &'static DictionarySet {
        static SET: OnceLock<DictionarySet> = OnceLock::new();
        SET.get_or_init(|| DictionarySet::new(DictionarySetParams::default()).unwrap())
    }

    #[test]
    fn waypoint_frame_is_ceil_j_over_3() {
        let frames: Vec<usize> = (0..WAYPOINTS).map(waypoint_frame).collect();
        assert_eq!(frames, [0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 3, 3, 4, 4, 4]);
        for k in 0..WAYPOINTS {
            let t = waypoint_time(k);
            let frame_time = (waypoint_frame(k) + 1) as f64 * FRAME_DT;
            assert!(
                frame_time >= t - 1e-12 && frame_time - t < FRAME_DT,
                "waypoint {k}"
            );
        }
        assert!((waypoint_time(WAYPOINTS - 1) - 2.5).abs() < 1e-12);
    }

    #[test]
    fn fnv1a_matches_reference_vectors() {
        assert_eq!(fnv1a64(b""), 0xcbf29ce484222325);
        assert_eq!(fnv1a64(b"a"), 0xaf63dc4c8601ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x85944171f73967e8);
    }

    #[test]
    fn ids_are_stable_and_rebuild_the_same_waypoints() {
        let s = set();
        let d = s.for_speed(12.3);
        assert_eq!(s.bin_of(12.3), 12);
        assert_eq!(d.initial_speed(), 12.5);
        assert_eq!(s.get(d.id()).unwrap().id(), d.id());
        // A receiver rebuilding from the same parameters gets the same id and waypoints.
        let again = Dictionary::new(*d.params()).unwrap();
        assert_eq!(again.id(), d.id());
        assert_eq!(again.all_waypoints(), d.all_waypoints());
        // Any parameter changes the id.
        let mut p = *d.params();
        p.limits.max_brake = 5.0;
        assert_ne!(p.id(), d.id());
        assert!(s.get(DictionaryId(p.id().0)).is_err());
        assert_eq!(s.bin_of(-1.0), 0);
        assert_eq!(s.bin_of(f64::NAN), 0);
        assert_eq!(s.bin_of(99.0), 19);
    }

    #[test]
    fn index_order_starts_with_keep_speed_and_covers_the_maneuvers() {
        let l = Limits::default();
        let m: Vec<Maneuver> = (0..CANDIDATES).map(|i| maneuver(i, &l).unwrap()).collect();
        assert!(maneuver(CANDIDATES, &l).is_none());
        assert_eq!(
            m[0],
            Maneuver {
                accel: 0.0,
                turn: 0.0
            }
        );
        assert!(m.iter().any(|m| m.turn == 0.0 && m.accel == 3.0));
        assert!(m.iter().any(|m| m.turn == 0.0 && m.accel == -6.0));
        assert_eq!(m.iter().filter(|m| m.turn > 0.0).count(), 32);
        assert_eq!(m.iter().filter(|m| m.turn < 0.0).count(), 32);
        assert_eq!(
            m[16],
            Maneuver {
                accel: 0.0,
                turn: 0.25
            }
        );
        assert_eq!(
            m[79],
            Maneuver {
                accel: -6.0,
                turn: -1.0
            }
        );
        for (i, a) in m.iter().enumerate() {
            assert!(m[..i].iter().all(|b| b != a), "maneuver {i} repeats");
        }
    }

    #[test]
    fn keep_speed_drives_straight_and_stop_holds_at_zero() {
        let d = set().for_speed(10.0);
        let keep = d.trajectory(0).last().unwrap();
        assert!((keep.pose.x - 10.5 * 2.5).abs() < 1e-9 && keep.pose.y.abs() < 1e-12);
        // Hardest straight brake from 10.5 m/s stops after 10.5²/12 m and stays there.
        let stop = d.trajectory(15);
        assert_eq!(stop.last().unwrap().speed, 0.0);
        assert!((stop.last().unwrap().pose.x - 10.5 * 10.5 / 12.0).abs() < 1e-3);
        assert!(stop.windows(2).all(|p| p[1].pose.x >= p[0].pose.x));
        // Turns are mirror images.
        let (l, r) = (
            d.trajectory(16 + 6 * 8).last().unwrap(),
            d.trajectory(16 + 7 * 8).last().unwrap(),
        );
        assert!(
            l.pose.y > 1.0
                && (l.pose.y + r.pose.y).abs() < 1e-9
                && (l.pose.x - r.pose.x).abs() < 1e-9
        );
    }

    #[test]
    fn every_bin_has_n_distinct_candidates_that_respect_the_limits() {
        let l = Limits::default();
        let dt = HORIZON_S / WAYPOINTS as f64;
        let tol = 1e-6;
        for d in set().iter() {
            assert_eq!(d.candidates(), CANDIDATES);
            assert_eq!(d.all_waypoints().len(), CANDIDATES * WAYPOINTS);
            for i in 0..CANDIDATES {
                let mut prev = Waypoint {
                    time_s: 0.0,
                    pose: Pose2::default(),
                    speed: d.initial_speed(),
                    yaw_rate: 0.0,
                };
                for p in d.trajectory(i) {
                    let (v, w) = (p.speed, p.yaw_rate);
                    assert!(v >= 0.0, "reversing");
                    let acc = (v - prev.speed) / dt;
                    assert!(
                        acc <= l.max_accel + tol && acc >= -l.max_brake - tol,
                        "accel {acc}"
                    );
                    assert!(
                        v * w.abs() <= l.max_lateral_accel + tol,
                        "lateral {}",
                        v * w.abs()
                    );
                    assert!(w.abs() <= l.max_curvature * v + tol, "curvature");
                    let yaw_acc = (w - prev.yaw_rate).abs() / dt;
                    assert!(yaw_acc <= l.max_yaw_accel + tol, "yaw accel {yaw_acc}");
                    // The poses move as the speeds say (average speed over the interval).
                    let step = p.pose.distance(&prev.pose);
                    assert!(
                        step <= v.max(prev.speed) * dt + 1e-9
                            && step >= v.min(prev.speed) * dt * 0.995 - 1e-9
                    );
                    let peak = (l.max_lateral_accel * l.max_curvature).sqrt();
                    assert!((p.pose.theta - prev.pose.theta).abs() <= peak * dt + 1e-9);
                    assert!((p.time_s - prev.time_s - dt).abs() < 1e-12);
                    prev = *p;
                }
            }
            // Distinct: any two candidates differ somewhere by more than 0.1 mm or 0.1 mrad.
            for i in 0..CANDIDATES {
                for j in 0..i {
                    let diff = d
                        .trajectory(i)
                        .iter()
                        .zip(d.trajectory(j))
                        .map(|(a, b)| {
                            a.pose
                                .distance(&b.pose)
                                .max((a.pose.theta - b.pose.theta).abs())
                        })
                        .fold(0.0, f64::max);
                    assert!(
                        diff > 1e-4,
                        "bin v0={}: candidates {i} and {j} coincide",
                        d.initial_speed()
                    );
                }
            }
        }
    }

    #[test]
    fn state_at_reproduces_every_waypoint_and_moves_between_them() {
        for speed in [0.0, 4.2, 11.0, 19.9] {
            let d = set().for_speed(speed);
            let mut worst: f64 = 0.0;
            for i in 0..d.candidates() {
                let start = d.state_at(i, 0.0);
                assert_eq!(start.pose, Pose2::default());
                assert_eq!(start.speed, d.initial_speed());
                for (k, w) in d.trajectory(i).iter().enumerate() {
                    let s = d.state_at(i, waypoint_time(k));
                    worst = worst
                        .max(s.pose.distance(&w.pose))
                        .max((s.pose.theta - w.pose.theta).abs())
                        .max((s.speed - w.speed).abs())
                        .max((s.yaw_rate - w.yaw_rate).abs());
                }
                // Off the substep grid: between its neighbours, close to both (a partial step).
                let (a, b) = (d.waypoint(i, 3), d.waypoint(i, 4));
                let mid = d.state_at(i, 0.5 * (a.time_s + b.time_s));
                let gap = a.pose.distance(&b.pose);
                assert!(
                    mid.pose.distance(&a.pose) <= gap + 1e-9
                        && mid.pose.distance(&b.pose) <= gap + 1e-9,
                    "candidate {i}"
                );
                assert!(mid.speed >= a.speed.min(b.speed) - 1e-12);
                assert!(mid.speed <= a.speed.max(b.speed) + 1e-12);
                assert_eq!(d.pose_at(i, 1.3), d.motion(i).state_at(1.3).pose);
            }
            assert!(worst < 1e-9, "bin {}: {worst}", d.initial_speed());
        }
        // A partial step is continuous with the whole ones: just short of a grid time is
        // almost the grid state.
        let d = set().for_speed(7.0);
        let w = d.waypoint(40, 5);
        let near = d.state_at(40, w.time_s - 1e-7);
        assert!(near.pose.distance(&w.pose) < 1e-5);
    }

    #[test]
    fn bad_parameters_are_refused() {
        let mut p = DictionarySetParams::default();
        p.limits.max_yaw_accel = 0.5;
        assert!(matches!(
            DictionarySet::new(p),
            Err(Error::InvalidDictionary(_))
        ));
        p = DictionarySetParams {
            bins: 0,
            ..Default::default()
        };
        assert!(DictionarySet::new(p).is_err());
        let bad = DictionaryParams {
            initial_speed: -1.0,
            limits: Limits::default(),
            substeps: 4,
        };
        assert!(Dictionary::new(bad).is_err());
    }
}
