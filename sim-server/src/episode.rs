//! One episode as the lockstep loops step it: `serve`, the coordinator's in-process run and
//! its closed-loop evaluation. Open-loop (the paper's), the ground truth replays and plans are
//! only scored; closed-loop ([`crate::drive`]), every communicating mobile vehicle drives its
//! top-1 plan and the world answers. Either way the loops sense, score and plan against
//! [`Episode::truth`], so the two modes share every line but [`Episode::advance`].

use crate::drive::{ClosedLoop, Others, Outcome};
use crate::groundtruth::GroundTruth;
use crate::scoring::observation_message;
use crate::sensors::{Observation, Sensors};
use mate_planner::Dictionary;
use mate_wire::message::{self, FrameId, Route};

/// Seconds a closed-loop episode runs past its ground truth's end, so that a driver that
/// braked can still arrive (its success counts within them; docs/design.md, "Metrics").
pub const CLOSED_LOOP_MARGIN_S: f64 = 5.0;

/// One episode: who sits in which slot, and its world.
#[derive(Clone)]
pub struct Episode {
    /// The communicating vehicles by slot (`comm[slot]` is the agent id).
    pub comm: Vec<usize>,
    world: World,
}

#[derive(Clone)]
enum World {
    Open(GroundTruth),
    Closed(Box<ClosedLoop>),
}

impl Episode {
    /// The episode of `gt` with `n_com` communicating vehicles; closed-loop with the others
    /// behaving as `closed_loop` says, else open-loop.
    pub fn new(gt: GroundTruth, n_com: usize, closed_loop: Option<Others>) -> Self {
        let comm = gt.communicating(n_com);
        let world = match closed_loop {
            None => World::Open(gt),
            Some(others) => World::Closed(Box::new(ClosedLoop::new(
                &gt,
                &comm,
                others,
                CLOSED_LOOP_MARGIN_S,
            ))),
        };
        Self { comm, world }
    }

    /// What the sensors, the scorer and the oracles see now: the ground truth, or the closed
    /// loop's past and prediction ([`ClosedLoop::truth`]).
    pub fn truth(&self) -> &GroundTruth {
        match &self.world {
            World::Open(gt) => gt,
            World::Closed(c) => c.truth(),
        }
    }

    pub fn frames(&self) -> usize {
        self.truth().frames()
    }

    pub fn is_closed_loop(&self) -> bool {
        matches!(self.world, World::Closed(_))
    }

    /// The observation of the vehicle in `slot` at `at` ([`observation_message`]); in a closed
    /// loop a driver plans only while it drives, and is told its route.
    pub fn observation(
        &self,
        sensors: &mut Sensors,
        slot: usize,
        at: FrameId,
        obs: &mut Observation,
    ) -> message::Observation {
        let vehicle = self.comm[slot];
        let mut msg = observation_message(self.truth(), sensors, vehicle, at, obs);
        if let World::Closed(c) = &self.world {
            msg.plan &= c.drives(vehicle);
            msg.route = self.route(slot);
            msg.speed = Some(c.speed(vehicle) as f32);
        }
        msg
    }

    /// The drivers of a closed loop, ascending agent ids; none open-loop.
    pub fn drivers(&self) -> &[usize] {
        match &self.world {
            World::Open(_) => &[],
            World::Closed(c) => c.drivers(),
        }
    }

    /// Where the vehicle in `slot` drives to, in a closed loop where it is a driver.
    pub fn route(&self, slot: usize) -> Option<Route> {
        let World::Closed(c) = &self.world else {
            return None;
        };
        let vehicle = *self.comm.get(slot)?;
        c.drivers().contains(&vehicle).then(|| {
            let r = c.route(vehicle);
            Route {
                start: [r.start.x, r.start.y],
                goal: [r.goal.x, r.goal.y],
                speed: r.cruise_speed,
            }
        })
    }

    /// Ends the current frame: in a closed loop, each driver of `plans` (agent id, the
    /// dictionary it planned with, its top-1 candidate) executes the plan's first frame, the
    /// others what they had ([`ClosedLoop::advance`]). Open-loop, nothing moves but the clock.
    pub fn advance(&mut self, plans: &[(usize, &Dictionary, usize)]) {
        if let World::Closed(c) = &mut self.world {
            c.advance(plans);
        }
    }

    /// Others that collided with one another ([`ClosedLoop::background_collisions`]); 0
    /// open-loop.
    pub fn background_collisions(&self) -> usize {
        match &self.world {
            World::Open(_) => 0,
            World::Closed(c) => c.background_collisions(),
        }
    }

    /// Every driver's outcome, in driver order; None open-loop.
    pub fn outcome(&self) -> Option<Vec<Outcome>> {
        match &self.world {
            World::Open(_) => None,
            World::Closed(c) => Some(c.outcome()),
        }
    }
}
