//! Collision-free ground truth, made the paper's way: every vehicle gets a randomised
//! straight-line speed profile, and a vehicle whose profile collides with a neighbour draws
//! again until every vehicle reaches its goal without collision.
//!
//! Concretely, per attempt: (1) place static vehicles, then starts and goals of mobile ones,
//! rejecting overlaps and paths through buildings or static vehicles; (2) assign profiles in
//! order (static first, then mobile ones in file order), each vehicle re-drawing until it is
//! collision-free against every vehicle already assigned and arrives before the episode
//! ends. That is the paper's re-draw with a fixed priority: of a colliding pair, the later one
//! re-draws. A vehicle that exhausts `generation.max_redraws` gets a fresh route (start and
//! goal) up to `generation.max_replacements` times; then the attempt restarts with fresh
//! positions for everyone, and after `generation.max_attempts` attempts generation fails with
//! an error that says so. Placement already rejects route pairs that no timing can separate
//! (see `Route::can_pass`), so re-draws are spent only where timing can help.
//!
//! A vehicle that reached its goal stays parked there, as an obstacle, until the episode ends,
//! so every agent has one pose per sim step for the whole episode.

use crate::footprint::Obb;
use crate::profile::SpeedProfile;
use mate_scenario::{AgentKind, Building, Extent, Group, Scenario, SensorConfig};
use mate_wire::Pose2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// One agent's whole episode. Poses are world metres and radians, one per sim step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Agent {
    pub id: usize,
    pub kind: AgentKind,
    /// The scenario group it was drawn from.
    pub group: String,
    pub length: f64,
    pub width: f64,
    /// Whether it may communicate at all (it is in the communicating order).
    pub communicating: bool,
    /// Position in the communicating order: a run with n_com = n uses ranks 0..n.
    pub comm_rank: Option<usize>,
    #[serde(rename = "static")]
    pub is_static: bool,
    /// Time it reached its goal and parked, seconds; None for static agents.
    pub arrival: Option<f64>,
    #[serde(with = "pose_rows")]
    pub poses: Vec<Pose2>,
}

impl Agent {
    pub fn footprint(&self, pose: &Pose2) -> Obb {
        Obb::new(pose, self.length, self.width)
    }

    /// Whether it has reached its goal by time `t` (static agents never "arrive").
    pub fn arrived_by(&self, t: f64) -> bool {
        self.arrival.is_some_and(|a| a <= t + 1e-9)
    }
}

/// The whole ground truth of one scenario instance (also the `gt.json` schema).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GroundTruth {
    pub scenario: String,
    pub seed: u64,
    /// Sim step, seconds.
    pub dt: f64,
    /// Perception frame period, seconds (a whole number of steps).
    pub frame_dt: f64,
    pub t_past: usize,
    pub t_future: usize,
    pub radio_range: f64,
    pub n_com: Vec<usize>,
    pub sensors: SensorConfig,
    pub extent: Extent,
    pub agents: Vec<Agent>,
    pub buildings: Vec<Building>,
}

/// Why a scenario could not be turned into ground truth.
#[derive(Debug, thiserror::Error)]
pub enum GenerateError {
    #[error(
        "scenario `{scenario}` seed {seed}: could not place vehicle {index} of group `{group}` in {tries} \
         tries, in each of {attempts} attempts: its start, goal or route overlapped a building, a parked \
         vehicle or another's start or goal, or shared a route with another that no timing can \
         separate; widen its start or goal region, reduce `count`, or lower `generation.clearance`"
    )]
    Placement {
        scenario: String,
        seed: u64,
        group: String,
        index: usize,
        tries: usize,
        attempts: usize,
    },
    #[error(
        "scenario `{scenario}` seed {seed}: no collision-free, goal-reaching speed profile for vehicle \
         {index} of group `{group}` in {attempts} attempts (each vehicle {redraws} re-draws per route, \
         {replacements} fresh routes); widen its `speed` or `delay` range or its regions, lengthen \
         `timing.duration`, or reduce `count`"
    )]
    NotCollisionFree {
        scenario: String,
        seed: u64,
        group: String,
        index: usize,
        attempts: usize,
        redraws: usize,
        replacements: usize,
    },
}

/// Why a `gt.json` could not be read.
#[derive(Debug, thiserror::Error)]
pub enum GroundTruthError {
    #[error("{file}: {error}")]
    Io { file: String, error: std::io::Error },
    #[error("{file}: line {} column {}: {error}", error.line(), error.column())]
    Json {
        file: String,
        error: serde_json::Error,
    },
    #[error("{file}: {message}")]
    Inconsistent { file: String, message: String },
}

impl GroundTruth {
    /// Generates the ground truth of `scenario` for `seed`; same inputs, same output.
    pub fn generate(scenario: &Scenario, seed: u64) -> Result<GroundTruth, GenerateError> {
        Generator::new(scenario, seed).run()
    }

    /// Sim steps (poses per agent).
    pub fn steps(&self) -> usize {
        self.agents.first().map_or(0, |a| a.poses.len())
    }

    /// Episode length, seconds.
    pub fn duration(&self) -> f64 {
        self.steps().saturating_sub(1) as f64 * self.dt
    }

    /// Sim steps per perception frame.
    pub fn frame_steps(&self) -> usize {
        (self.frame_dt / self.dt).round().max(1.0) as usize
    }

    /// Perception frames: frame k is at time k · frame_dt.
    pub fn frames(&self) -> usize {
        self.steps().saturating_sub(1) / self.frame_steps() + 1
    }

    pub fn frame_time(&self, frame: usize) -> f64 {
        frame as f64 * self.frame_dt
    }

    /// Pose of `agent` at perception frame `frame` (clamped to the last frame).
    pub fn pose_at_frame(&self, agent: usize, frame: usize) -> Pose2 {
        let poses = &self.agents[agent].poses;
        poses[(frame * self.frame_steps()).min(poses.len() - 1)]
    }

    /// Pose of `agent` at time `t` seconds: linear between sim steps, clamped at both ends.
    pub fn pose_at(&self, agent: usize, t: f64) -> Pose2 {
        interpolate(&self.agents[agent].poses, t / self.dt)
    }

    /// The agents that communicate when `n_com` may: ids in communicating order.
    pub fn communicating(&self, n_com: usize) -> Vec<usize> {
        let mut ranked: Vec<(usize, usize)> = self
            .agents
            .iter()
            .filter_map(|a| a.comm_rank.filter(|&r| r < n_com).map(|r| (r, a.id)))
            .collect();
        ranked.sort_unstable();
        ranked.into_iter().map(|(_, id)| id).collect()
    }

    /// Building footprints, world frame.
    pub fn building_boxes(&self) -> Vec<Obb> {
        self.buildings
            .iter()
            .map(|b| Obb::new(&b.pose(), b.length, b.width))
            .collect()
    }

    pub fn to_json(&self) -> String {
        // Serialising plain numbers and strings cannot fail.
        serde_json::to_string(self).unwrap_or_default()
    }

    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), GroundTruthError> {
        let path = path.as_ref();
        std::fs::write(path, self.to_json()).map_err(|error| GroundTruthError::Io {
            file: path.display().to_string(),
            error,
        })
    }

    /// Reads a `gt.json` and checks that it is usable (equal pose counts, sane timing).
    pub fn load(path: impl AsRef<Path>) -> Result<GroundTruth, GroundTruthError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|error| GroundTruthError::Io {
            file: file.clone(),
            error,
        })?;
        Self::from_json(&text, &file)
    }

    pub fn from_json(text: &str, file: &str) -> Result<GroundTruth, GroundTruthError> {
        let gt: GroundTruth =
            serde_json::from_str(text).map_err(|error| GroundTruthError::Json {
                file: file.to_string(),
                error,
            })?;
        let bad = |message: String| GroundTruthError::Inconsistent {
            file: file.to_string(),
            message,
        };
        if !(gt.dt > 0.0 && gt.frame_dt >= gt.dt) {
            return Err(bad(format!(
                "`dt` {} and `frame_dt` {} must be positive, frame_dt >= dt",
                gt.dt, gt.frame_dt
            )));
        }
        let steps = gt.steps();
        if steps == 0 {
            return Err(bad(
                "`agents` must hold at least one agent with at least one pose".into(),
            ));
        }
        for (i, a) in gt.agents.iter().enumerate() {
            if a.id != i {
                return Err(bad(format!(
                    "agents[{i}].id is {}, expected {i} (ids are indices)",
                    a.id
                )));
            }
            if a.poses.len() != steps {
                return Err(bad(format!(
                    "agents[{i}].poses has {} poses, agents[0] has {steps}",
                    a.poses.len()
                )));
            }
        }
        if gt.sensors.raster.size == 0 || gt.sensors.lidar.beams == 0 {
            return Err(bad(
                "`sensors` must have at least one beam and one raster cell".into(),
            ));
        }
        Ok(gt)
    }
}

/// Pose at fractional step `u` of a pose sequence, clamped at both ends.
pub(crate) fn interpolate(poses: &[Pose2], u: f64) -> Pose2 {
    let last = poses.len() - 1;
    if last == 0 || u <= 0.0 {
        return poses[0];
    }
    if u >= last as f64 {
        return poses[last];
    }
    let i = u.floor() as usize;
    poses[i].lerp(&poses[i + 1], u - i as f64)
}

/// A vehicle's place in the scenario: its group and index within it.
#[derive(Clone, Copy, Debug)]
struct Slot {
    group: usize,
    index: usize,
}

/// One placed vehicle: where it starts and ends.
#[derive(Clone, Copy, Debug)]
struct Placement {
    start: Pose2,
    goal: Pose2,
}

enum Failure {
    Placement(Slot),
    Profile(Slot),
}

struct Generator<'a> {
    sc: &'a Scenario,
    seed: u64,
    rng: ChaCha8Rng,
    slots: Vec<Slot>,
    buildings: Vec<Obb>,
    steps: usize,
    margin: f64,
}

impl<'a> Generator<'a> {
    fn new(sc: &'a Scenario, seed: u64) -> Self {
        let slots = sc
            .groups
            .iter()
            .enumerate()
            .flat_map(|(group, g)| (0..g.count).map(move |index| Slot { group, index }))
            .collect();
        let buildings = sc
            .buildings()
            .iter()
            .map(|b| Obb::new(&b.pose(), b.length, b.width))
            .collect();
        Self {
            sc,
            seed,
            rng: ChaCha8Rng::seed_from_u64(seed),
            slots,
            buildings,
            steps: sc.timing.steps(),
            // Each footprint grows by half the clearance, so two never come closer than it.
            margin: sc.generation.clearance / 2.0,
        }
    }

    fn group(&self, slot: Slot) -> &'a Group {
        &self.sc.groups[slot.group]
    }

    fn run(mut self) -> Result<GroundTruth, GenerateError> {
        let cfg = self.sc.generation;
        let mut last = Failure::Profile(Slot { group: 0, index: 0 });
        for _ in 0..cfg.max_attempts {
            match self.attempt() {
                Ok(poses) => return Ok(self.assemble(poses)),
                Err(f) => last = f,
            }
        }
        let (scenario, seed) = (self.sc.name.clone(), self.seed);
        let name = |s: Slot| {
            self.sc
                .groups
                .get(s.group)
                .map(|g| g.name.clone())
                .unwrap_or_default()
        };
        Err(match last {
            Failure::Placement(s) => GenerateError::Placement {
                scenario,
                seed,
                group: name(s),
                index: s.index,
                tries: cfg.placement_tries,
                attempts: cfg.max_attempts,
            },
            Failure::Profile(s) => GenerateError::NotCollisionFree {
                scenario,
                seed,
                group: name(s),
                index: s.index,
                attempts: cfg.max_attempts,
                redraws: cfg.max_redraws,
                replacements: cfg.max_replacements,
            },
        })
    }

    /// Static vehicles first (everything else must avoid them), then mobile ones in file order.
    fn order(&self) -> Vec<usize> {
        let (mut statics, mobiles): (Vec<usize>, Vec<usize>) =
            (0..self.slots.len()).partition(|&i| self.group(self.slots[i]).is_static());
        statics.extend(mobiles);
        statics
    }

    /// One attempt: placements, then profiles. Returns every vehicle's poses by slot.
    fn attempt(&mut self) -> Result<Vec<Vec<Pose2>>, Failure> {
        let order = self.order();
        let mut placed: Vec<Option<Placement>> = vec![None; self.slots.len()];
        for &i in &order {
            placed[i] = Some(self.place(i, &placed)?);
        }
        let n = self.slots.len();
        let mut near: Vec<Vec<Option<(f64, f64)>>> = (0..n)
            .map(|i| (0..n).map(|j| self.near_window(i, j, &placed)).collect())
            .collect();
        let mut poses: Vec<Option<Vec<Pose2>>> = vec![None; n];
        let mut boxes: Vec<Option<Vec<Obb>>> = vec![None; n];
        let mut profiles: Vec<Option<SpeedProfile>> = vec![None; n];
        for &i in &order {
            let slot = self.slots[i];
            let g = self.group(slot);
            let (l, w) = g.footprint();
            let Some(p) = placed[i] else {
                return Err(Failure::Placement(slot));
            };
            if g.is_static() {
                poses[i] = Some(vec![p.start; self.steps]);
                boxes[i] = Some(vec![
                    Obb::new(&p.start, l, w).inflated(self.margin);
                    self.steps
                ]);
                continue;
            }
            let mut accepted = None;
            for round in 0..=self.sc.generation.max_replacements {
                if round > 0 {
                    // This route admits no collision-free timing among those drawn: move it.
                    placed[i] = None;
                    placed[i] = Some(self.place(i, &placed)?);
                    near[i] = (0..n).map(|j| self.near_window(i, j, &placed)).collect();
                    for (j, row) in near.iter_mut().enumerate() {
                        row[i] = self.near_window(j, i, &placed);
                    }
                }
                accepted = self.draw_until_clear(i, &placed, &near[i], &boxes, &profiles);
                if accepted.is_some() {
                    break;
                }
            }
            let (Some((profile, own)), Some(p)) = (accepted, placed[i]) else {
                return Err(Failure::Profile(slot));
            };
            poses[i] = Some(
                own.iter()
                    .map(|b| Pose2::new(b.cx, b.cy, p.start.theta))
                    .collect(),
            );
            boxes[i] = Some(own);
            profiles[i] = Some(profile);
        }
        // Every slot was assigned above, in `order`, which covers all of them.
        Ok(poses.into_iter().map(Option::unwrap_or_default).collect())
    }

    /// Draws profiles for mobile slot `i` until one arrives in time and is collision-free
    /// against every vehicle assigned so far; returns it with its footprints per step.
    fn draw_until_clear(
        &mut self,
        i: usize,
        placed: &[Option<Placement>],
        near: &[Option<(f64, f64)>],
        boxes: &[Option<Vec<Obb>>],
        profiles: &[Option<SpeedProfile>],
    ) -> Option<(SpeedProfile, Vec<Obb>)> {
        let p = placed[i]?;
        let (l, w) = self.group(self.slots[i]).footprint();
        let (dt, last_step, margin) = (self.sc.timing.dt, self.steps - 1, self.margin);
        let (c, sn) = (p.start.theta.cos(), p.start.theta.sin());
        let box_at = |profile: &SpeedProfile, k: usize| {
            let d = profile.distance(k as f64 * dt);
            Obb::new(
                &Pose2::new(p.start.x + c * d, p.start.y + sn * d, p.start.theta),
                l,
                w,
            )
            .inflated(margin)
        };
        for _ in 0..self.sc.generation.max_redraws {
            let Some(profile) = self.draw_profile(i, placed, profiles) else {
                continue;
            };
            if profile.arrival() > self.sc.timing.duration + 1e-9 {
                continue;
            }
            // Only the steps where this vehicle is on the stretch of its route near the
            // other's route can collide: test those, exactly, and nothing else.
            let collides = near.iter().zip(boxes).any(|(window, other)| {
                let (Some((u_lo, u_hi)), Some(other)) = (window, other) else {
                    return false;
                };
                let k_lo = if *u_lo <= 0.0 {
                    0
                } else {
                    (profile.time_at(*u_lo) / dt).floor().max(0.0) as usize
                };
                let k_hi = if *u_hi >= profile.length {
                    last_step
                } else {
                    ((profile.time_at(*u_hi) / dt).ceil().max(0.0) as usize).min(last_step)
                };
                (k_lo..=k_hi).any(|k| box_at(&profile, k).overlaps(&other[k]))
            });
            if !collides {
                let own = (0..self.steps).map(|k| box_at(&profile, k)).collect();
                return Some((profile, own));
            }
        }
        None
    }

    /// The stretch [u_lo, u_hi] of mobile i's route (arc length, metres) where i's footprint
    /// could touch j's at any point of j's route; None if nowhere (or i is static). The
    /// distance from a point moving along a segment to another segment is convex, so the
    /// stretch is one interval; sampling every `h` metres with the threshold raised by h/2
    /// keeps it conservative.
    fn near_window(&self, i: usize, j: usize, placed: &[Option<Placement>]) -> Option<(f64, f64)> {
        if i == j || self.group(self.slots[i]).is_static() {
            return None;
        }
        let h = 0.25;
        let reach = |k: usize| {
            let (l, w) = self.group(self.slots[k]).footprint();
            (l / 2.0 + self.margin).hypot(w / 2.0 + self.margin)
        };
        let (pi, pj) = (placed[i]?, placed[j]?);
        let (a, b) = (pi.start, pi.goal);
        let len = a.distance(&b).max(1e-12);
        let steps = (len / h).ceil().max(1.0) as usize;
        let limit = reach(i) + reach(j) + h / 2.0;
        let (mut first, mut last) = (None, None);
        for k in 0..=steps {
            let u = len * k as f64 / steps as f64;
            let (x, y) = (a.x + (b.x - a.x) * u / len, a.y + (b.y - a.y) * u / len);
            if point_segment_distance(x, y, &pj.start, &pj.goal) <= limit {
                first.get_or_insert(u);
                last = Some(u);
            }
        }
        Some((first? - h / 2.0, last? + h / 2.0))
    }

    /// Draws start and goal (or the parking pose) of slot `i` clear of what is placed.
    fn place(&mut self, i: usize, placed: &[Option<Placement>]) -> Result<Placement, Failure> {
        let slot = self.slots[i];
        let g = self.group(slot);
        let (l, w) = g.footprint();
        let m = self.margin;
        let clear_of_buildings = |b: &Obb| !self.buildings.iter().any(|o| b.overlaps(o));
        let mut statics = Vec::new();
        let mut mobile_ends = Vec::new();
        for (j, p) in placed.iter().enumerate() {
            let Some(p) = p else { continue };
            let gj = self.group(self.slots[j]);
            let (lj, wj) = gj.footprint();
            if gj.is_static() {
                statics.push(Obb::new(&p.start, lj, wj).inflated(m));
            } else {
                mobile_ends.push(Route {
                    start: p.start,
                    goal: p.goal,
                    length: lj,
                    width: wj,
                });
            }
        }
        for _ in 0..self.sc.generation.placement_tries {
            let (sx, sy) = g.start.sample(&mut self.rng, slot.index, (0.0, 0.0));
            if g.is_static() {
                let pose = Pose2::new(sx, sy, g.heading_deg.unwrap_or(0.0).to_radians());
                let b = Obb::new(&pose, l, w).inflated(m);
                if clear_of_buildings(&b) && !statics.iter().any(|o| b.overlaps(o)) {
                    return Ok(Placement {
                        start: pose,
                        goal: pose,
                    });
                }
                continue;
            }
            let Some(goal_region) = &g.goal else {
                return Err(Failure::Placement(slot));
            };
            let (gx, gy) = goal_region.sample(&mut self.rng, slot.index, (sx, sy));
            let length = (gx - sx).hypot(gy - sy);
            if length < 0.5 {
                continue;
            }
            let heading = (gy - sy).atan2(gx - sx);
            let start = Pose2::new(sx, sy, heading);
            let goal = Pose2::new(gx, gy, heading);
            let me = Route {
                start,
                goal,
                length: l,
                width: w,
            };
            let (sb, gb) = (me.at_start(m), me.at_goal(m));
            if mobile_ends
                .iter()
                .any(|o| sb.overlaps(&o.at_start(m)) || gb.overlaps(&o.at_goal(m)))
            {
                continue;
            }
            // The swept path must miss buildings and parked vehicles.
            let path_clear = me
                .sweep(m)
                .all(|b| clear_of_buildings(&b) && !statics.iter().any(|o| b.overlaps(o)));
            if path_clear && mobile_ends.iter().all(|o| me.can_pass(o, m)) {
                return Ok(Placement { start, goal });
            }
        }
        Err(Failure::Placement(slot))
    }

    /// A fresh random profile for slot `i`; None when pacing cannot be satisfied.
    fn draw_profile(
        &mut self,
        i: usize,
        placed: &[Option<Placement>],
        profiles: &[Option<SpeedProfile>],
    ) -> Option<SpeedProfile> {
        let slot = self.slots[i];
        let g = self.group(slot);
        let [vmin, vmax] = g.speed?;
        let p = placed[i]?;
        let length = p.start.distance(&p.goal);
        let speed = |rng: &mut ChaCha8Rng| {
            if vmax > vmin {
                rng.random_range(vmin..=vmax)
            } else {
                vmin
            }
        };
        let (interval, speeds) = match g.speed_change_every {
            Some(k) => {
                // Enough knots to cover the segment at the slowest speed, and the episode.
                let span = (length / vmin).max(self.sc.timing.duration) * 2.0;
                let n = ((span / k).ceil() as usize + 2).min(10_000);
                (k, (0..n).map(|_| speed(&mut self.rng)).collect())
            }
            None => (f64::INFINITY, vec![speed(&mut self.rng)]),
        };
        let depart = match (&g.pace, g.delay) {
            (Some(pace), _) => {
                let offset = uniform(&mut self.rng, pace.offset);
                let r = self
                    .slots
                    .iter()
                    .position(|s| self.group(*s).name == pace.with)?;
                let reference = profiles[r].as_ref()?;
                let t_ref = reference.time_at(closest_along(&placed[r]?, pace.at));
                let own = SpeedProfile::new(0.0, interval, speeds.clone(), length);
                t_ref + offset - own.time_at(closest_along(&p, pace.at))
            }
            (None, Some(d)) => uniform(&mut self.rng, d),
            (None, None) => 0.0,
        };
        Some(SpeedProfile::new(depart, interval, speeds, length))
    }

    fn assemble(&mut self, poses: Vec<Vec<Pose2>>) -> GroundTruth {
        let sc = self.sc;
        // Communicating order: by group priority, ties shuffled with a stream of its own so
        // that the order never shifts the trajectories drawn from the main stream.
        let mut order_rng = ChaCha8Rng::seed_from_u64(self.seed);
        order_rng.set_stream(1);
        let mut eligible: Vec<(u32, u64, usize)> = self
            .slots
            .iter()
            .enumerate()
            .filter(|(_, s)| s.index < self.group(**s).communicating())
            .map(|(id, s)| (self.group(*s).comm_priority, order_rng.random::<u64>(), id))
            .collect();
        eligible.sort_unstable();
        let mut rank = vec![None; self.slots.len()];
        for (r, &(_, _, id)) in eligible.iter().enumerate() {
            rank[id] = Some(r);
        }
        let dt = sc.timing.dt;
        let agents = self
            .slots
            .iter()
            .zip(poses)
            .enumerate()
            .map(|(id, (slot, poses))| {
                let g = self.group(*slot);
                let (length, width) = g.footprint();
                let arrival = (!g.is_static()).then(|| {
                    let last = poses[poses.len() - 1];
                    let k = poses
                        .iter()
                        .position(|p| p.distance(&last) < 1e-9)
                        .unwrap_or(poses.len() - 1);
                    k as f64 * dt
                });
                Agent {
                    id,
                    kind: g.kind,
                    group: g.name.clone(),
                    length,
                    width,
                    communicating: rank[id].is_some(),
                    comm_rank: rank[id],
                    is_static: g.is_static(),
                    arrival,
                    poses,
                }
            })
            .collect();
        GroundTruth {
            scenario: sc.name.clone(),
            seed: self.seed,
            dt,
            frame_dt: sc.timing.frame_dt,
            t_past: sc.timing.t_past,
            t_future: sc.timing.t_future,
            radio_range: sc.communication.radio_range,
            n_com: sc.communication.n_com.clone(),
            sensors: sc.sensors,
            extent: sc.map.extent,
            agents,
            buildings: sc.buildings(),
        }
    }
}

/// A mobile vehicle's straight route and footprint, for placement checks.
#[derive(Clone, Copy, Debug)]
struct Route {
    start: Pose2,
    goal: Pose2,
    length: f64,
    width: f64,
}

impl Route {
    fn at_start(&self, margin: f64) -> Obb {
        Obb::new(&self.start, self.length, self.width).inflated(margin)
    }

    fn at_goal(&self, margin: f64) -> Obb {
        Obb::new(&self.goal, self.length, self.width).inflated(margin)
    }

    /// Footprints along the route, every half metre, ends included.
    fn sweep(&self, margin: f64) -> impl Iterator<Item = Obb> + '_ {
        let d = self.start.distance(&self.goal);
        let n = (d / 0.5).ceil().max(1.0) as usize;
        let (c, s) = (self.start.theta.cos(), self.start.theta.sin());
        (0..=n).map(move |k| {
            let t = d * k as f64 / n as f64;
            let p = Pose2::new(self.start.x + c * t, self.start.y + s * t, self.start.theta);
            Obb::new(&p, self.length, self.width).inflated(margin)
        })
    }

    fn sweep_hits(&self, target: &Obb, margin: f64) -> bool {
        // Cheap reject: the target's circle is far from the segment.
        let (ax, ay) = (self.start.x, self.start.y);
        let (dx, dy) = (self.goal.x - ax, self.goal.y - ay);
        let len2 = (dx * dx + dy * dy).max(1e-12);
        let u = (((target.cx - ax) * dx + (target.cy - ay) * dy) / len2).clamp(0.0, 1.0);
        let gap = (ax + u * dx - target.cx).hypot(ay + u * dy - target.cy);
        let reach = target.radius + (self.length / 2.0 + margin).hypot(self.width / 2.0 + margin);
        gap <= reach && self.sweep(margin).any(|b| b.overlaps(target))
    }

    /// Whether some timing lets both routes be driven without collision. In the plane of
    /// arc lengths (s_self, s_other) the set where the footprints overlap is convex (boxes
    /// moving on straight lines), so it blocks every monotone schedule exactly when it touches
    /// both the upper-left border (self waits at its start, or other is parked at its goal)
    /// and the lower-right one (other waits at its start, or self is parked at its goal).
    fn can_pass(&self, other: &Route, margin: f64) -> bool {
        let upper_left = other.sweep_hits(&self.at_start(margin), margin)
            || self.sweep_hits(&other.at_goal(margin), margin);
        let lower_right = self.sweep_hits(&other.at_start(margin), margin)
            || other.sweep_hits(&self.at_goal(margin), margin);
        !(upper_left && lower_right)
    }
}

fn point_segment_distance(x: f64, y: f64, a: &Pose2, b: &Pose2) -> f64 {
    let (dx, dy) = (b.x - a.x, b.y - a.y);
    let len2 = dx * dx + dy * dy;
    let u = if len2 < 1e-12 {
        0.0
    } else {
        (((x - a.x) * dx + (y - a.y) * dy) / len2).clamp(0.0, 1.0)
    };
    (a.x + u * dx - x).hypot(a.y + u * dy - y)
}

fn uniform(rng: &mut ChaCha8Rng, [lo, hi]: [f64; 2]) -> f64 {
    if hi > lo {
        rng.random_range(lo..=hi)
    } else {
        lo
    }
}

/// Distance along a placement's segment to the point closest to `at`.
fn closest_along(p: &Placement, at: [f64; 2]) -> f64 {
    let (c, s) = (p.start.theta.cos(), p.start.theta.sin());
    let d = (at[0] - p.start.x) * c + (at[1] - p.start.y) * s;
    d.clamp(0.0, p.start.distance(&p.goal))
}

/// `[[x, y, theta], ...]` rows for pose lists in JSON.
mod pose_rows {
    use mate_wire::Pose2;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(poses: &[Pose2], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(poses.iter().map(|p| [p.x, p.y, p.theta]))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<Pose2>, D::Error> {
        let rows: Vec<[f64; 3]> = Vec::deserialize(d)?;
        Ok(rows
            .into_iter()
            .map(|[x, y, t]| Pose2::new(x, y, t))
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LANE: &str = "
timing: {duration: 12}
groups:
  - name: ego
    kind: car
    speed: [8, 12]
    speed_change_every: 2
    start: {box: {center: [0, -40], size: [0.5, 4]}}
    goal: {box: {center: [0, 40], size: [0.5, 4]}}
  - name: crosser
    kind: car
    speed: [8, 12]
    start: {box: {center: [40, 0], size: [4, 0.5]}}
    goal: {box: {center: [-40, 0], size: [4, 0.5]}}
    pace: {with: ego, at: [0, 0], offset: [-1, 1]}
  - name: post
    kind: infrastructure
    start: {point: [5, 5]}
";

    fn lane() -> Scenario {
        Scenario::from_str(LANE, "lane.yaml").unwrap()
    }

    #[test]
    fn pacing_brings_the_crosser_close_but_not_into_the_ego() {
        let sc = lane();
        for seed in 0..20 {
            let gt = GroundTruth::generate(&sc, seed).unwrap();
            let closest = (0..gt.steps())
                .map(|k| gt.agents[0].poses[k].distance(&gt.agents[1].poses[k]))
                .fold(f64::INFINITY, f64::min);
            assert!(
                closest < 15.0,
                "seed {seed}: paced crosser never came near ({closest} m)"
            );
            for k in 0..gt.steps() {
                let a = gt.agents[0].footprint(&gt.agents[0].poses[k]);
                let b = gt.agents[1].footprint(&gt.agents[1].poses[k]);
                assert!(!a.overlaps(&b));
            }
        }
    }

    #[test]
    fn interpolation_and_frames() {
        let gt = GroundTruth::generate(&lane(), 3).unwrap();
        assert_eq!(gt.steps(), 121);
        assert_eq!(gt.frames(), 25);
        let (p0, p1) = (gt.agents[0].poses[10], gt.agents[0].poses[11]);
        let mid = gt.pose_at(0, 1.05);
        assert!((mid.y - (p0.y + p1.y) / 2.0).abs() < 1e-9);
        assert_eq!(gt.pose_at(0, -5.0), gt.agents[0].poses[0]);
        assert_eq!(gt.pose_at(0, 99.0), *gt.agents[0].poses.last().unwrap());
        assert_eq!(gt.pose_at_frame(0, 2), gt.agents[0].poses[10]);
        let post = &gt.agents[2];
        assert!(
            post.is_static
                && post.arrival.is_none()
                && post.poses.iter().all(|p| *p == post.poses[0])
        );
    }

    #[test]
    fn json_round_trips_and_rejects_inconsistent_files() {
        let gt = GroundTruth::generate(&lane(), 5).unwrap();
        let back = GroundTruth::from_json(&gt.to_json(), "gt.json").unwrap();
        assert_eq!(back, gt);
        let v: serde_json::Value = serde_json::from_str(&gt.to_json()).unwrap();
        assert_eq!(v["agents"][0]["poses"][0].as_array().unwrap().len(), 3);
        assert_eq!(v["agents"][2]["kind"], "infrastructure");
        let mut broken = gt.clone();
        broken.agents[1].poses.pop();
        let e = GroundTruth::from_json(&broken.to_json(), "gt.json")
            .unwrap_err()
            .to_string();
        assert!(e.contains("agents[1].poses"), "{e}");
        let e = GroundTruth::from_json("{\"dt\": 0.1,", "gt.json")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("gt.json: line 1"), "{e}");
    }

    #[test]
    fn impossible_scenario_is_an_error_not_a_hang() {
        // Two vehicles that must swap places on one lane: no timing can separate them.
        let text = "
timing: {duration: 10}
generation: {max_attempts: 3, max_redraws: 20}
groups:
  - {name: a, kind: car, speed: [5, 6], start: {point: [-20, 0]}, goal: {point: [20, 0]}}
  - {name: b, kind: car, speed: [5, 6], start: {point: [20.0, 0.1]}, goal: {point: [-20, 0.1]}}
";
        let sc = Scenario::from_str(text, "swap.yaml").unwrap();
        let e = GroundTruth::generate(&sc, 0).unwrap_err().to_string();
        assert!(
            e.contains("could not place vehicle 0 of group `b`") && e.contains("no timing"),
            "{e}"
        );
        // Too slow to arrive in time: no goal-reaching profile exists.
        let text = "
timing: {duration: 5}
groups:
  - {name: slow, kind: pedestrian, speed: [1, 1.5], start: {point: [0, 0]}, goal: {point: [30, 0]}}
";
        let sc = Scenario::from_str(text, "slow.yaml").unwrap();
        let e = GroundTruth::generate(&sc, 0).unwrap_err().to_string();
        assert!(
            e.contains("no collision-free, goal-reaching") && e.contains("group `slow`"),
            "{e}"
        );
        let crowded = "
groups:
  - {name: a, kind: truck, count: 5, static: true, start: {point: [0, 0]}}
";
        let sc = Scenario::from_str(crowded, "crowded.yaml").unwrap();
        let e = GroundTruth::generate(&sc, 0).unwrap_err().to_string();
        assert!(e.contains("could not place vehicle 1 of group `a`"), "{e}");
    }

    #[test]
    fn communicating_order_is_nested_and_respects_priority() {
        let text = "
communication: {n_com: [1, 3]}
groups:
  - {name: late, kind: car, count: 2, comm_priority: 5, speed: [5, 6], start: {box: {center: [-30, 0], size: [0, 20]}}, goal: {box: {center: [30, 0], size: [0, 20]}}}
  - {name: first, kind: infrastructure, comm_priority: 0, start: {point: [0, 30]}}
  - {name: silent, kind: car, communicating: 0, speed: [5, 6], start: {point: [0, -30]}, goal: {point: [0, -50]}}
";
        let sc = Scenario::from_str(text, "order.yaml").unwrap();
        let gt = GroundTruth::generate(&sc, 9).unwrap();
        assert_eq!(gt.communicating(1), vec![2]);
        let three = gt.communicating(3);
        assert_eq!(three.len(), 3);
        assert_eq!(three[0], 2);
        assert!(!gt.agents[3].communicating && gt.agents[3].comm_rank.is_none());
        assert_eq!(gt.communicating(10), three);
    }
}
