//! Closed-loop driving: the communicating mobile vehicles ("drivers") drive the plans they
//! choose, and the world answers. Everyone else replays its ground truth
//! ([`Others::NonReactive`]: blind, it may hit a driver) or keeps the straight route of its
//! ground truth with an intelligent-driver-model speed law that also yields at crossings
//! ([`Others::Reactive`], nuPlan's reactive agents, here pedestrians too; the law is in
//! `drive/idm.rs`), or does so having reserved its way through the conflict zones of its
//! route first ([`Others::Reserving`], `drive/reservation.rs`). Static agents never move.
//! Deterministic.
//!
//! One frame k → k + 1 is `frame_steps` sim steps. A driver drives from the frame its ground
//! truth leaves its start (before, it replays its wait). One that planned at k executes its
//! chosen candidate's manoeuvre (acceleration and turn, the dictionary's motion model) from its
//! true pose and speed at k, so a vehicle whose speed is its dictionary bin's centre follows
//! the candidate exactly, and one half a bin off stays smooth; one without a new plan continues the plan
//! it had (past the plan's 2.5 s at the plan's final speed and yaw rate); one that never
//! planned replays its ground truth (its forecaster has no history before T⁻ − 1). Per step
//! everyone moves, then every pair with a mover is tested for footprint overlap (exact
//! footprints, buildings not scored, as `collision`). A vehicle that collides stops and holds
//! its pose for the rest of the episode, still an obstacle; the others go on. A driver executing
//! a plan within [`GOAL_TOLERANCE_M`] of its goal, or past it along its route, parks at its goal
//! and stops driving. The episode is the ground truth's plus a margin in which everyone holds
//! its last ground-truth pose, so that a delayed driver can still arrive.
//!
//! # The truth
//! [`ClosedLoop::truth`] is what the sensors, the scorer and the closed-loop oracles see: a
//! [`GroundTruth`] of the extended episode, every agent one pose per step. Up to the current
//! frame's step it is what happened. After it, a prediction: the same world rules (the same
//! step function) run on from the current state, with every driver that has planned coasting at
//! the constant speed and yaw rate of its last executed step (one that has not planned yet
//! replays its ground truth), for T⁺ + 1 frames; every later step holds the last predicted
//! pose. Collisions inside the prediction stop vehicles there too. This is "the true future"
//! of the closed-loop oracles and of the perfect-forecast planner. An agent's `arrival` in it is
//! when it parks in it (None if it does not).
//!
//! # Collisions and fault
//! At the first overlap step of A and B, each party X's side of it takes one of nuPlan's
//! classes ([`CollisionKind`]), tested in this order: *stopped ego* (X stood still: stopped,
//! parked, static, or under 0.3 m/s over that step), *stopped track* (X moved, the other stood
//! still), *active front* (X's front bumper, the segment between its front corners, meets the
//! other's footprint), *active rear* (its rear bumper does), else *active lateral*. X is at
//! fault for stopped track and active front, and for active lateral only if it had left its
//! route's corridor (any corner of its footprint more than [`CORRIDOR_HALF_WIDTH_M`] from the
//! route's line: out of the one lane the route keeps). Both can be at fault (head-on, or two
//! fronts meeting at a crossing). Each agent keeps its first collision.
//!
//! # Metrics
//! [`Outcome`], per driver: first collision and its fault; success (parked at its goal with no
//! collision before, within the extended episode); route completion (progress projected onto
//! the segment over its length, at the end or where it stopped); arrival against the ground
//! truth's; the smallest time-to-collision at frame boundaries (everyone within 40 m rolled on
//! at constant velocity, 0.1 s steps up to 3 s); comfort (|jerk| from the driven speed per sim
//! step, frames braking harder than 4 m/s² on average). Time-to-collision and comfort count
//! from a driver's first plan until it stops: the ground-truth replay before is not its driving.
//! A replan restarts at the speed bin's centre (`DictionarySet::for_speed`), which can jump the
//! speed by up to 0.5 m/s; that is part of the model and shows in the jerk.
//!
//! The driving score ([`Outcome::score`]), nuPlan's closed-loop score without its speed-limit
//! term: zero for an at-fault collision or under 20 % of the route, else the weighted mean of
//! route completion (5), a time-to-collision never under 0.95 s (5) and no hard brake (2).

mod idm;
mod outcome;
mod reservation;
mod world;

pub use outcome::{Collision, CollisionKind, Comfort, Outcome, Summary, summary};

use crate::groundtruth::{Agent, GroundTruth};
use mate_planner::dictionary::{Dictionary, HORIZON_S};
use mate_wire::Pose2;
use outcome::Mover;
use serde::{Deserialize, Serialize};
use world::{Motion, Role, Scene, Status, World};

/// A driver this close to its goal parks there, metres.
pub const GOAL_TOLERANCE_M: f64 = 1.5;
/// Half the width of a route's corridor: one 3.5 m lane centred on the route's line, metres.
pub const CORRIDOR_HALF_WIDTH_M: f64 = 1.75;

/// What everybody but the drivers does.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Others {
    /// Replay the ground truth exactly.
    #[default]
    NonReactive,
    /// Keep the ground truth's route, speed by the intelligent-driver model.
    Reactive,
    /// As `Reactive`, and reserve their way through the conflict zones of their routes before
    /// entering them (`drive/reservation.rs`): crossing traffic that does not lock up.
    Reserving,
}

impl Others {
    pub const ALL: [Others; 3] = [Others::NonReactive, Others::Reactive, Others::Reserving];

    pub fn name(self) -> &'static str {
        match self {
            Others::NonReactive => "non-reactive",
            Others::Reactive => "reactive",
            Others::Reserving => "reserving",
        }
    }
}

impl std::fmt::Display for Others {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is not one of [`Others::ALL`].
#[derive(Debug, PartialEq, Eq, thiserror::Error)]
#[error(
    "unknown behaviour of the others `{0}`: expected `non-reactive`, `reactive` or `reserving`"
)]
pub struct UnknownOthers(pub String);

impl std::str::FromStr for Others {
    type Err = UnknownOthers;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Others::ALL
            .into_iter()
            .find(|o| o.name() == s)
            .ok_or_else(|| UnknownOthers(s.to_string()))
    }
}

/// An agent's route: the straight segment from its first ground-truth pose to its last.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Route {
    /// World frame.
    pub start: Pose2,
    pub goal: Pose2,
    /// Mean ground-truth speed while moving, m/s (0 for an agent that never moves).
    pub cruise_speed: f64,
}

impl Route {
    fn of(agent: &Agent, dt: f64) -> Route {
        let poses = &agent.poses;
        let (start, goal) = (poses[0], poses[poses.len() - 1]);
        let (moved, steps) = poses
            .windows(2)
            .map(|w| w[0].distance(&w[1]))
            .filter(|&d| d > 1e-9)
            .fold((0.0, 0usize), |(sum, n), d| (sum + d, n + 1));
        Route {
            start,
            goal,
            cruise_speed: if steps > 0 {
                moved / (steps as f64 * dt)
            } else {
                0.0
            },
        }
    }

    /// Metres, start to goal.
    pub fn length(&self) -> f64 {
        self.start.distance(&self.goal)
    }

    /// Unit vector start → goal (the start's heading for a route of no length).
    pub fn direction(&self) -> (f64, f64) {
        let l = self.length();
        if l > 1e-9 {
            (
                (self.goal.x - self.start.x) / l,
                (self.goal.y - self.start.y) / l,
            )
        } else {
            (self.start.theta.cos(), self.start.theta.sin())
        }
    }

    /// Arc length of `pose`'s projection onto the route's line, metres from the start (negative
    /// behind it, beyond the length past the goal).
    pub fn progress(&self, pose: &Pose2) -> f64 {
        let (dx, dy) = self.direction();
        (pose.x - self.start.x) * dx + (pose.y - self.start.y) * dy
    }

    /// Whether all of `footprint` lies in the route's corridor: within
    /// [`CORRIDOR_HALF_WIDTH_M`] of the route's line on either side.
    pub fn holds(&self, footprint: &crate::footprint::Obb) -> bool {
        let (dx, dy) = self.direction();
        footprint.corners().iter().all(|&(x, y)| {
            let lateral = (y - self.start.y) * dx - (x - self.start.x) * dy;
            lateral.abs() <= CORRIDOR_HALF_WIDTH_M
        })
    }

    /// Progress over length, in [0, 1] (1 for a route of no length).
    pub fn completion(&self, pose: &Pose2) -> f64 {
        let l = self.length();
        if l > 1e-9 {
            (self.progress(pose) / l).clamp(0.0, 1.0)
        } else {
            1.0
        }
    }

    /// The point at arc length `s` along the route's line.
    fn point(&self, s: f64) -> (f64, f64) {
        let (dx, dy) = self.direction();
        (self.start.x + s * dx, self.start.y + s * dy)
    }

    /// The pose at arc length `s`, with the start's heading (as in the ground truth).
    fn pose_at(&self, s: f64) -> Pose2 {
        let (x, y) = self.point(s);
        Pose2::new(x, y, self.start.theta)
    }
}

/// What one driver's driving left behind, for its [`Outcome`].
#[derive(Clone, Debug, Default)]
struct DriverLog {
    /// (step, speed m/s) at every step it drove under a plan and still drove after.
    speeds: Vec<(usize, f64)>,
    min_ttc_s: Option<f64>,
}

/// One closed-loop episode. See the module doc for the rules.
#[derive(Clone, Debug)]
pub struct ClosedLoop {
    scene: Scene,
    world: World,
    truth: GroundTruth,
    frame: usize,
    drivers: Vec<usize>,
    logs: Vec<DriverLog>,
}

impl ClosedLoop {
    /// `base`: the episode's ground truth; `drivers`: the agents that drive their plans (static
    /// ones, unknown ids and repeats are ignored); `margin_s`: seconds appended to the episode
    /// so that a delayed driver can still arrive (everyone holds its last ground-truth pose in
    /// them; rounded up so that the episode ends on a frame).
    pub fn new(base: &GroundTruth, drivers: &[usize], others: Others, margin_s: f64) -> Self {
        let base = extended(base, margin_s);
        let mut chosen: Vec<usize> = drivers
            .iter()
            .copied()
            .filter(|&d| base.agents.get(d).is_some_and(|a| !a.is_static))
            .collect();
        chosen.sort_unstable();
        chosen.dedup();
        let routes: Vec<Route> = base.agents.iter().map(|a| Route::of(a, base.dt)).collect();
        let roles: Vec<Role> = base
            .agents
            .iter()
            .zip(&routes)
            .map(|(a, route)| {
                if a.is_static {
                    Role::Static
                } else if chosen.binary_search(&a.id).is_ok() {
                    Role::Driver
                } else {
                    match others {
                        Others::NonReactive => Role::Replay,
                        Others::Reactive | Others::Reserving => {
                            Role::Reactive(idm::Profile::new(&a.poses, route, base.dt))
                        }
                    }
                }
            })
            .collect();
        let zones = match others {
            Others::Reserving => reservation::Zones::new(&reservers(&base, &roles, &routes)),
            Others::NonReactive | Others::Reactive => reservation::Zones::none(base.agents.len()),
        };
        let scene = Scene {
            base,
            roles,
            routes,
            zones,
        };
        let world = World::start(&scene);
        let mut closed = ClosedLoop {
            truth: scene.base.clone(),
            logs: vec![DriverLog::default(); chosen.len()],
            drivers: chosen,
            scene,
            world,
            frame: 0,
        };
        closed.predict();
        closed
    }

    /// The world as the sensors, the scorer and the oracles see it at the current frame: what
    /// happened up to the current frame's step, the prediction after it (module doc).
    pub fn truth(&self) -> &GroundTruth {
        &self.truth
    }

    /// The current frame k.
    pub fn frame(&self) -> usize {
        self.frame
    }

    /// The drivers, ascending ids.
    pub fn drivers(&self) -> &[usize] {
        &self.drivers
    }

    /// Whether `agent` is a driver that drives its plans now: its ground truth has left its
    /// start (a mission begins when the scenario says, so a driver replays its wait), and it
    /// has not collided or parked.
    pub fn drives(&self, agent: usize) -> bool {
        matches!(self.scene.roles.get(agent), Some(Role::Driver))
            && self.world.bodies[agent].status == Status::Moving
            && self.departed(agent)
    }

    /// Whether `agent`'s ground truth has moved by the current step.
    fn departed(&self, agent: usize) -> bool {
        let poses = &self.scene.base.agents[agent].poses;
        let s = (self.world.step + 1).min(poses.len() - 1);
        poses[..=s].windows(2).any(|w| w[0] != w[1])
    }

    /// Speed of `agent` now, m/s: its plan's, its ground truth's over the next step while it
    /// replays, else over the last step.
    pub fn speed(&self, agent: usize) -> f64 {
        let dt = self.scene.base.dt;
        let (b, now) = (&self.world.bodies[agent], self.world.step);
        match b.motion {
            Motion::Plan {
                motion, start_step, ..
            } => {
                let t = ((now - start_step) as f64 * dt).min(HORIZON_S);
                motion.state_at(t).speed
            }
            Motion::Replay => {
                let poses = &self.scene.base.agents[agent].poses;
                poses
                    .get(now + 1)
                    .map_or(b.speed(dt), |next| poses[now].distance(next) / dt)
            }
            _ => b.speed(dt),
        }
    }

    /// The route of `agent`.
    pub fn route(&self, agent: usize) -> Route {
        self.scene.routes[agent]
    }

    /// Whether the last frame is reached.
    pub fn finished(&self) -> bool {
        self.frame + 1 >= self.truth.frames()
    }

    /// Executes frame k → k + 1. `plans`: (agent, dictionary, candidate index) of the drivers
    /// that planned at frame k, in the ego frame of the driver's true pose at k; plans of agents
    /// that do not drive, or with no such candidate, are ignored. Does nothing once finished.
    pub fn advance(&mut self, plans: &[(usize, &Dictionary, usize)]) {
        if self.finished() {
            return;
        }
        let now = self.world.step;
        for &(agent, dictionary, i) in plans {
            if self.drives(agent) && i < dictionary.candidates() {
                // The manoeuvre goes on from the speed the vehicle has: the dictionary starts
                // at its bin's centre, up to half a bin away.
                let mut motion = dictionary.motion(i);
                motion.initial_speed = self.speed(agent);
                let b = &mut self.world.bodies[agent];
                b.motion = Motion::Plan {
                    origin: b.pose,
                    motion,
                    start_step: now,
                };
            }
        }
        let dt = self.scene.base.dt;
        for _ in 0..self.scene.base.frame_steps() {
            self.world.step(&self.scene);
            let s = self.world.step;
            for (a, b) in self.truth.agents.iter_mut().zip(&self.world.bodies) {
                a.poses[s] = b.pose;
            }
            for (&d, log) in self.drivers.iter().zip(&mut self.logs) {
                let b = &self.world.bodies[d];
                if b.status == Status::Moving && matches!(b.motion, Motion::Plan { .. }) {
                    log.speeds.push((s, b.speed(dt)));
                }
            }
        }
        self.frame += 1;
        self.note_time_to_collision();
        self.predict();
    }

    /// Every driver's outcome so far (final once [`finished`](Self::finished)), in driver order.
    pub fn outcome(&self) -> Vec<Outcome> {
        let dt = self.scene.base.dt;
        let fs = self.scene.base.frame_steps();
        self.drivers
            .iter()
            .zip(&self.logs)
            .map(|(&agent, log)| {
                let b = &self.world.bodies[agent];
                let arrival = b.parked_at.map(|k| k as f64 * dt);
                Outcome {
                    agent,
                    collision: b.collision,
                    success: arrival.is_some_and(|t| b.collision.is_none_or(|c| c.time_s > t)),
                    route_completion: self.scene.routes[agent].completion(&b.pose),
                    time_to_goal_s: arrival,
                    gt_arrival_s: self.scene.base.agents[agent].arrival,
                    min_ttc_s: log.min_ttc_s,
                    comfort: outcome::comfort(&log.speeds, dt, fs),
                }
            })
            .collect()
    }

    /// How many agents that are not drivers have collided with another such agent so far:
    /// zero when they replay their collision-free ground truth; for reactive others, how
    /// often the speed law fails without any driver to blame.
    pub fn background_collisions(&self) -> usize {
        let background = |i: usize| !matches!(self.scene.roles[i], Role::Driver);
        (0..self.world.bodies.len())
            .filter(|&i| {
                background(i)
                    && self.world.bodies[i]
                        .collision
                        .is_some_and(|c| background(c.other))
            })
            .count()
    }

    /// Time-to-collision at this frame boundary of every driver executing a plan.
    fn note_time_to_collision(&mut self) {
        let dt = self.scene.base.dt;
        let movers: Vec<Mover> = self
            .world
            .bodies
            .iter()
            .zip(&self.scene.base.agents)
            .map(|(b, a)| Mover {
                footprint: a.footprint(&b.pose),
                velocity: b.velocity(dt),
            })
            .collect();
        for (&d, log) in self.drivers.iter().zip(&mut self.logs) {
            let b = &self.world.bodies[d];
            if b.status != Status::Moving || !matches!(b.motion, Motion::Plan { .. }) {
                continue;
            }
            let others: Vec<Mover> = movers
                .iter()
                .enumerate()
                .filter(|&(j, _)| j != d)
                .map(|(_, m)| *m)
                .collect();
            if let Some(t) = outcome::time_to_collision(&movers[d], &others) {
                log.min_ttc_s = Some(log.min_ttc_s.map_or(t, |m: f64| m.min(t)));
            }
        }
    }

    /// Rebuilds the truth after the current step (module doc, "The truth").
    fn predict(&mut self) {
        let scene = &self.scene;
        let last = self.truth.steps().saturating_sub(1);
        let horizon = (scene.base.t_future + 1) * scene.base.frame_steps();
        let end = (self.world.step + horizon).min(last);
        let mut future = self.world.coasting(scene.base.dt);
        while future.step < end {
            future.step(scene);
            for (a, b) in self.truth.agents.iter_mut().zip(&future.bodies) {
                a.poses[future.step] = b.pose;
            }
        }
        let dt = scene.base.dt;
        for ((a, b), role) in self
            .truth
            .agents
            .iter_mut()
            .zip(&future.bodies)
            .zip(&scene.roles)
        {
            let held = a.poses[end];
            a.poses[end + 1..].fill(held);
            a.arrival = match role {
                Role::Static => None,
                _ => b.parked_at.map(|k| k as f64 * dt),
            };
        }
    }
}

/// The agents that reserve their conflict zones: the reactive ones.
fn reservers<'a>(
    base: &GroundTruth,
    roles: &[Role],
    routes: &'a [Route],
) -> Vec<Option<reservation::Reserver<'a>>> {
    base.agents
        .iter()
        .zip(roles)
        .zip(routes)
        .map(|((a, role), route)| {
            matches!(role, Role::Reactive(_)).then_some(reservation::Reserver {
                route,
                half_length: a.length / 2.0,
                half_width: a.width / 2.0,
            })
        })
        .collect()
}

/// `base` with `margin_s` more seconds (rounded up to end on a frame) in which every agent
/// holds its last pose.
fn extended(base: &GroundTruth, margin_s: f64) -> GroundTruth {
    let mut gt = base.clone();
    let steps = base.steps();
    if steps == 0 {
        return gt;
    }
    let fs = base.frame_steps();
    let margin_s = if margin_s.is_finite() {
        margin_s.max(0.0)
    } else {
        0.0
    };
    let mut extra = (margin_s / base.dt - 1e-9).ceil().max(0.0) as usize;
    extra += (fs - (steps - 1 + extra) % fs) % fs;
    for a in &mut gt.agents {
        let last = a.poses[a.poses.len() - 1];
        a.poses.resize(a.poses.len() + extra, last);
    }
    gt
}

#[cfg(test)]
mod tests;
