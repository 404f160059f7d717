//! The world's one step function, shared by the actual run and the prediction: everyone
//! moves, drivers park at their goals, overlaps stop vehicles (rules in the module doc of
//! [`super`]).

use super::outcome::{self, Party};
use super::reservation::{Place, Reservations, Zones};
use super::{Collision, GOAL_TOLERANCE_M, Route, idm};
use crate::footprint::Obb;
use crate::groundtruth::GroundTruth;
use mate_planner::dictionary::{CandidateMotion, HORIZON_S};
use mate_wire::Pose2;
use mate_wire::pose::wrap_angle;

/// Who an agent is in the closed loop; fixed for the episode.
#[derive(Clone, Debug)]
pub(super) enum Role {
    Static,
    Driver,
    Replay,
    Reactive(idm::Profile),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Status {
    Moving,
    /// At its goal (static agents are parked from the start).
    Parked,
    /// Stopped by a collision.
    Collided,
}

/// How a moving agent's next pose comes about.
#[derive(Clone, Copy, Debug)]
pub(super) enum Motion {
    Hold,
    /// Its (extended) ground truth.
    Replay,
    /// A candidate planned at `start_step` from `origin`, the true pose then.
    Plan {
        origin: Pose2,
        motion: CandidateMotion,
        start_step: usize,
    },
    /// Constant speed and yaw rate: a planned driver inside the prediction.
    Coast {
        speed: f64,
        yaw_rate: f64,
    },
    /// Arc length, speed, and whether it has left its start.
    Idm {
        s: f64,
        v: f64,
        departed: bool,
    },
}

#[derive(Clone, Debug)]
pub(super) struct Body {
    pub pose: Pose2,
    /// The pose one step before.
    pub prev: Pose2,
    pub status: Status,
    pub motion: Motion,
    /// Step at which it parked at its goal.
    pub parked_at: Option<usize>,
    pub collision: Option<Collision>,
}

impl Body {
    /// World velocity over the last step, m/s.
    pub fn velocity(&self, dt: f64) -> (f64, f64) {
        (
            (self.pose.x - self.prev.x) / dt,
            (self.pose.y - self.prev.y) / dt,
        )
    }

    pub fn speed(&self, dt: f64) -> f64 {
        self.pose.distance(&self.prev) / dt
    }

    fn park(&mut self, step: usize, at: Pose2) {
        self.pose = at;
        self.status = Status::Parked;
        self.parked_at = Some(step);
    }
}

/// What does not change during an episode.
#[derive(Clone, Debug)]
pub(super) struct Scene {
    /// The ground truth extended by the margin.
    pub base: GroundTruth,
    pub roles: Vec<Role>,
    pub routes: Vec<Route>,
    /// The reactive agents' conflict zones.
    pub zones: Zones,
}

/// Everyone's state at one step: the actual world, or a copy run on as the prediction.
#[derive(Clone, Debug)]
pub(super) struct World {
    pub step: usize,
    pub bodies: Vec<Body>,
    /// The reactive agents' plans through their conflict zones.
    pub reservations: Reservations,
}

impl World {
    pub fn start(scene: &Scene) -> World {
        let bodies = scene
            .base
            .agents
            .iter()
            .zip(&scene.roles)
            .zip(&scene.routes)
            .map(|((a, role), route)| {
                let pose = a.poses[0];
                let mut b = Body {
                    pose,
                    prev: pose,
                    status: Status::Moving,
                    motion: Motion::Replay,
                    parked_at: None,
                    collision: None,
                };
                match role {
                    Role::Static => {
                        b.status = Status::Parked;
                        b.motion = Motion::Hold;
                    }
                    Role::Driver | Role::Replay => {
                        if a.arrived_by(0.0) {
                            b.park(0, pose);
                        }
                    }
                    Role::Reactive(p) => {
                        let v = if p.moving_at_start {
                            p.desired_speed(0.0)
                        } else {
                            0.0
                        };
                        b.motion = Motion::Idm {
                            s: 0.0,
                            v,
                            departed: p.moving_at_start,
                        };
                        if route.length() < 1e-9 {
                            b.park(0, pose);
                        }
                    }
                }
                b
            })
            .collect();
        World {
            step: 0,
            bodies,
            reservations: Reservations::new(&scene.zones),
        }
    }

    /// The prediction's starting point: drivers executing a plan coast from here on.
    pub fn coasting(&self, dt: f64) -> World {
        let mut w = self.clone();
        for b in &mut w.bodies {
            if b.status == Status::Moving && matches!(b.motion, Motion::Plan { .. }) {
                let step = b.pose.relative_to(&b.prev);
                b.motion = Motion::Coast {
                    speed: (step.x / dt).max(0.0),
                    yaw_rate: wrap_angle(b.pose.theta - b.prev.theta) / dt,
                };
            }
        }
        w
    }

    /// Steps once: everyone moves (reactive speeds from the state before the step), drivers
    /// park at their goals, then overlaps stop vehicles.
    pub fn step(&mut self, scene: &Scene) {
        let s = self.step + 1;
        let dt = scene.base.dt;
        let agents = &scene.base.agents;
        let reactive = self.reactive_steps(scene);
        for (i, b) in self.bodies.iter_mut().enumerate() {
            b.prev = b.pose;
            if b.status != Status::Moving {
                continue;
            }
            let route = &scene.routes[i];
            match b.motion {
                Motion::Hold => {}
                Motion::Replay => {
                    b.pose = agents[i].poses[s];
                    if agents[i].arrived_by(s as f64 * dt) {
                        b.park(s, b.pose);
                    }
                }
                Motion::Plan {
                    origin,
                    motion,
                    start_step,
                } => {
                    b.pose = plan_pose(&origin, &motion, (s - start_step) as f64 * dt);
                    park_if_at_goal(b, route, s);
                }
                Motion::Coast { speed, yaw_rate } => {
                    b.pose = b.pose.compose(&arc(speed, yaw_rate, dt));
                    park_if_at_goal(b, route, s);
                }
                Motion::Idm { .. } => {
                    if let Some(next @ Motion::Idm { s: arc, .. }) = reactive[i] {
                        b.motion = next;
                        b.pose = route.pose_at(arc);
                        // A replayed plan ends where the ground truth's progress does, which
                        // rounding can leave a hair short of the route's length.
                        if arc >= route.length() - ARRIVED_WITHIN_M {
                            b.park(s, route.goal);
                        }
                    }
                }
            }
        }
        self.step = s;
        self.collide(scene);
    }

    /// The next IDM state of every moving reactive agent (None for everyone else), all from
    /// the poses before this step.
    fn reactive_steps(&mut self, scene: &Scene) -> Vec<Option<Motion>> {
        let n = self.bodies.len();
        let moving_reactive =
            |(b, r): (&Body, &Role)| b.status == Status::Moving && matches!(r, Role::Reactive(_));
        if !self.bodies.iter().zip(&scene.roles).any(moving_reactive) {
            return vec![None; n];
        }
        let dt = scene.base.dt;
        let agents = &scene.base.agents;
        let boxes: Vec<Obb> = self
            .bodies
            .iter()
            .zip(agents)
            .map(|(b, a)| a.footprint(&b.pose))
            .collect();
        let velocities: Vec<(f64, f64)> = self.bodies.iter().map(|b| b.velocity(dt)).collect();
        let places = self.places(scene);
        let now = self.step as f64 * dt;
        let profiles: Vec<Option<&idm::Profile>> = scene
            .roles
            .iter()
            .map(|r| match r {
                Role::Reactive(p) => Some(p),
                _ => None,
            })
            .collect();
        self.reservations
            .update(&scene.zones, &places, &profiles, now);
        // A vehicle whose granted plan keeps clear of another already (reservation.rs,
        // `foreseen`) neither follows nor yields to it; anyone else, by the speed law.
        let foreseen = self.reservations.foreseen(&scene.zones, &places);
        let traffic = idm::Traffic {
            boxes: &boxes,
            velocities: &velocities,
            foreseen: &foreseen,
        };
        let steps: Vec<(Option<Motion>, bool)> = self
            .bodies
            .iter()
            .zip(&scene.roles)
            .enumerate()
            .map(|(i, (b, role))| match (role, b.status, b.motion) {
                (Role::Reactive(p), Status::Moving, Motion::Idm { s, v, departed }) => {
                    let (route, dims) = (&scene.routes[i], (agents[i].length, agents[i].width));
                    if let Some(plan) = self.reservations.plan(i)
                        && !idm::must_brake(
                            i,
                            route,
                            (s, v, plan.at(p, now + 1.0, dt).1),
                            dims,
                            &traffic,
                        )
                    {
                        let (s, v) = plan.at(p, now + dt, dt);
                        let s = s.min(route.length());
                        return (
                            Some(Motion::Idm {
                                s,
                                v,
                                departed: true,
                            }),
                            false,
                        );
                    }
                    let wait = self.reservations.stop(i);
                    let (s, v, departed) = idm::advance(
                        p,
                        (route, wait),
                        i,
                        dims,
                        (s, v, departed),
                        self.step,
                        &traffic,
                        dt,
                    );
                    let gave_up = self.reservations.plan(i).is_some();
                    (Some(Motion::Idm { s, v, departed }), gave_up)
                }
                _ => (None, false),
            })
            .collect();
        for (i, &(_, gave_up)) in steps.iter().enumerate() {
            if gave_up {
                self.reservations.give_up(i, now);
            }
        }
        steps.into_iter().map(|(m, _)| m).collect()
    }

    /// Where each reactive agent is on its route, for the reservations.
    pub(super) fn places(&self, scene: &Scene) -> Vec<Option<Place>> {
        self.bodies
            .iter()
            .zip(&scene.roles)
            .zip(&scene.routes)
            .map(|((b, role), route)| match (role, b.motion) {
                (Role::Reactive(p), Motion::Idm { s, v, departed }) => {
                    let moving = b.status == Status::Moving;
                    Some(Place {
                        s: if b.status == Status::Parked {
                            route.length()
                        } else {
                            s
                        },
                        // One still at its start leaves at its desired speed, as its ground
                        // truth does.
                        v: if departed && s > 0.0 {
                            v
                        } else {
                            p.desired_speed(s)
                        },
                        cruise: route.cruise_speed.max(p.desired_speed(s)),
                        top: p.top_speed(),
                        departing: moving && (departed || self.step >= p.depart_step),
                        waiting: moving && !departed && self.step < p.depart_step,
                    })
                }
                _ => None,
            })
            .collect()
    }

    /// Footprint overlaps after the step's moves: both parties stop, each keeps its first.
    fn collide(&mut self, scene: &Scene) {
        let dt = scene.base.dt;
        let boxes: Vec<Obb> = self
            .bodies
            .iter()
            .zip(&scene.base.agents)
            .map(|(b, a)| a.footprint(&b.pose))
            .collect();
        let moved: Vec<bool> = self.bodies.iter().map(|b| b.pose != b.prev).collect();
        let mut hits = Vec::new();
        for i in 0..boxes.len() {
            for j in i + 1..boxes.len() {
                if (moved[i] || moved[j]) && boxes[i].overlaps(&boxes[j]) {
                    hits.push((i, j));
                }
            }
        }
        if hits.is_empty() {
            return;
        }
        let parties: Vec<Party> = self
            .bodies
            .iter()
            .zip(boxes)
            .zip(&scene.routes)
            .map(|((b, footprint), route)| Party {
                footprint,
                speed: b.speed(dt),
                stopped: b.status != Status::Moving,
                off_route: !route.holds(&footprint),
            })
            .collect();
        let time_s = self.step as f64 * dt;
        for (i, j) in hits {
            for (x, y) in [(i, j), (j, i)] {
                let b = &mut self.bodies[x];
                if b.collision.is_none() {
                    let kind = outcome::classify(&parties[x], &parties[y]);
                    b.collision = Some(Collision {
                        time_s,
                        other: y,
                        kind,
                        at_fault: outcome::at_fault(kind, &parties[x]),
                    });
                }
                if b.status == Status::Moving {
                    b.status = Status::Collided;
                }
            }
        }
    }
}

/// A reactive agent this close to the end of its route has arrived, metres.
const ARRIVED_WITHIN_M: f64 = 1e-6;

/// A driver executing a plan parks at its goal when close to it or past it along the route.
fn park_if_at_goal(b: &mut Body, route: &Route, step: usize) {
    if b.pose.distance(&route.goal) < GOAL_TOLERANCE_M || route.progress(&b.pose) >= route.length()
    {
        b.park(step, route.goal);
    }
}

/// Where a plan made from `origin` puts the vehicle `tau` seconds later: the candidate, then
/// past its horizon a coast at its final speed and yaw rate.
fn plan_pose(origin: &Pose2, motion: &CandidateMotion, tau: f64) -> Pose2 {
    if tau <= HORIZON_S + 1e-9 {
        return origin.compose(&motion.pose_at(tau));
    }
    let end = motion.state_at(HORIZON_S);
    origin
        .compose(&end.pose)
        .compose(&arc(end.speed, end.yaw_rate, tau - HORIZON_S))
}

/// The pose after `t` seconds at constant speed and yaw rate, in the starting pose's frame.
fn arc(speed: f64, yaw_rate: f64, t: f64) -> Pose2 {
    let turn = yaw_rate * t;
    if yaw_rate.abs() < 1e-9 {
        Pose2::new(speed * t, 0.0, 0.0)
    } else {
        let r = speed / yaw_rate;
        Pose2::new(r * turn.sin(), r * (1.0 - turn.cos()), turn)
    }
}
