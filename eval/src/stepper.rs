//! One closed-loop episode stepped by its caller, a frame at a time: the vehicles observe, the
//! caller chooses each planning driver's candidate (its own policy, or any evaluation
//! planner's choice, [`Stepper::choices`]), and the world executes them. This is what
//! [`Engine::drive`] does with the choices made outside: the Python environment
//! (`python/`) is built on it, and driving it with a planner's own choices gives that
//! planner's `coordinator eval --closed-loop` episode (tested below).

use super::drive::{Choices, DriveRules, DriveRun, Driver, run_of};
use super::engine::{Engine, EngineError, Episode, Forecasting, Observed};
use super::planner::Planner;
use mate_planner::{Dictionary, Reply, Responder};
use mate_sim::GroundTruth;
use mate_sim::drive::Outcome;
use mate_wire::message::Route;
use std::sync::Arc;

/// A closed-loop episode at its current frame, observed.
pub struct Stepper {
    engine: Arc<Engine>,
    episode: Episode,
    rules: DriveRules,
    n_com: usize,
    frame: usize,
    /// The current frame's observations, with every communicating vehicle's forecast if
    /// `forecast`.
    observed: Observed,
    forecast: bool,
    /// Whether the perfect-forecast maps of the current frame are built.
    perfect_maps: bool,
}

/// What a driver knows of the current frame.
pub struct DriverView<'a> {
    /// Its agent id.
    pub agent: usize,
    /// Whether it plans this frame; a driver that does not replays its ground truth (before
    /// its mission starts, or once it has parked or collided).
    pub plans: bool,
    /// Its odometry speed, m/s: the dictionary it plans with is this speed's.
    pub speed: f64,
    pub route: Option<Route>,
    pub dictionary: &'a Dictionary,
    /// The forecaster's input tensor, [2·T⁻, S, S]; None where it did not forecast.
    pub input: Option<&'a [f32]>,
    /// This frame's lidar-hit raster, [S, S], 0 or 1.
    pub hits: &'a [u8],
    /// This frame's lidar ranges, metres per beam (the range limit where nothing returned).
    pub scan: &'a [f32],
    /// The agents at least one beam returned from, ascending ids.
    pub visible: &'a [usize],
    /// This frame's BEV segmentation from the truth, [S, S] of `mate_wire::Class` (null, ego,
    /// allo), in the driver's frame: the label a forecast of this frame is scored against.
    pub segmentation: &'a [u8],
}

/// A planning driver's replies of one frame ([`Stepper::replies`]): its agent id, and its
/// contributors' (agent id, reply), its own first.
pub type DriverReplies = (usize, Vec<(usize, Reply)>);

/// A pick that the episode cannot execute.
#[derive(Debug, thiserror::Error)]
pub enum StepError {
    #[error("agent {agent} plans at frame {frame} but was given no candidate")]
    Missing { agent: usize, frame: usize },
    #[error("agent {agent}: candidate {candidate} is not in its dictionary of {candidates}")]
    OutOfRange {
        agent: usize,
        candidate: usize,
        candidates: usize,
    },
    #[error("the episode has ended (frame {0})")]
    Ended(usize),
    #[error("{0} plans on forecasts, and this episode forecasts nothing")]
    NoForecasts(Driver),
    #[error(transparent)]
    Engine(#[from] EngineError),
}

impl Stepper {
    /// Episode `seed` with `n_com` communicating vehicles under `rules`, at its first frame.
    /// Without `forecast`, no vehicle forecasts: the drivers plan (their picks are executed) but
    /// have no input tensor, and only the planners that need no maps (keep speed, the oracle)
    /// choose.
    pub fn new(
        engine: Arc<Engine>,
        seed: u64,
        n_com: usize,
        rules: DriveRules,
        forecast: bool,
    ) -> Result<Self, EngineError> {
        let gt = GroundTruth::generate(&engine.scenario, seed)?;
        let world = mate_sim::episode::Episode::new(gt, n_com, Some(rules.others));
        let size = world.comm.len();
        let mut episode = engine.start_with(seed, world, vec![size])?;
        let observed = episode.observe_all(0, forecasting(forecast))?;
        Ok(Self {
            engine,
            episode,
            rules,
            n_com,
            frame: 0,
            observed,
            forecast,
            perfect_maps: false,
        })
    }

    pub fn frame(&self) -> usize {
        self.frame
    }

    pub fn frames(&self) -> usize {
        self.episode.gt().frames()
    }

    pub fn finished(&self) -> bool {
        self.frame >= self.frames()
    }

    /// The raster every input and forecast is on.
    pub fn grid(&self) -> mate_wire::BevGrid {
        self.engine.config().grid
    }

    /// T⁻: the frames of history an input tensor holds.
    pub fn t_past(&self) -> usize {
        self.engine.scenario.timing.t_past
    }

    /// The communicating vehicles' agent ids, by slot.
    pub fn communicating(&self) -> &[usize] {
        self.episode.comm()
    }

    /// The drivers: the communicating mobile vehicles, ascending agent ids.
    pub fn drivers(&self) -> &[usize] {
        self.episode.world.drivers()
    }

    /// What driver `agent` knows of the current frame; None for an agent that is not a driver.
    pub fn view(&self, agent: usize) -> Option<DriverView<'_>> {
        if !self.drivers().contains(&agent) {
            return None;
        }
        let slot = self.episode.comm().iter().position(|&a| a == agent)?;
        let msg = &self.observed.observations[slot];
        let speed = msg.speed.map_or(0.0, f64::from);
        let vehicle = self.episode.vehicle(slot);
        let sensed = &self.episode.observations[slot];
        Some(DriverView {
            agent,
            plans: msg.plan && !self.finished(),
            speed,
            route: msg.route,
            dictionary: self.engine.set.for_speed(speed),
            input: vehicle.forecast_input(),
            hits: &msg.hits,
            scan: &sensed.scan,
            visible: &sensed.visible,
            segmentation: &sensed.segmentation,
        })
    }

    /// What `driver` would choose now, for every driver that plans.
    pub fn choices(&mut self, driver: Driver) -> Result<Choices, StepError> {
        if self.finished() {
            return Err(StepError::Ended(self.frame));
        }
        if driver.exchanges() && !self.forecast {
            return Err(StepError::NoForecasts(driver));
        }
        self.perfect_maps_if(driver)?;
        Ok(self.engine.choices_of(
            &self.episode,
            self.frame,
            driver,
            &self.observed,
            &mut Responder::new(),
            self.rules.route,
        )?)
    }

    /// Builds this frame's perfect-forecast maps, once, if `driver` plans on them.
    fn perfect_maps_if(&mut self, driver: Driver) -> Result<(), StepError> {
        if driver.wants_perfect_maps() && !self.perfect_maps {
            self.engine
                .build_perfect_maps_for(&mut self.episode, self.frame, &self.observed)?;
            self.perfect_maps = true;
        }
        Ok(())
    }

    /// The replies each planning driver receives this frame when it plans with `planner`:
    /// (its agent id, its contributions in fusion order, its own first, each as (contributor's
    /// agent id, reply)). What `planner` fuses, through the link and the reply encoding.
    pub fn replies(&mut self, planner: Planner) -> Result<Vec<DriverReplies>, StepError> {
        let driver = Driver::Planner(planner);
        if self.finished() {
            return Err(StepError::Ended(self.frame));
        }
        if !driver.exchanges() {
            return Ok(Vec::new());
        }
        if !self.forecast {
            return Err(StepError::NoForecasts(driver));
        }
        self.perfect_maps_if(driver)?;
        let comm = self.episode.comm();
        let mut out = Vec::new();
        self.engine.for_each_exchange(
            &self.episode,
            self.frame,
            planner,
            &self.observed.queries,
            &mut Responder::new(),
            &mut |e| {
                let contributions = e
                    .received
                    .contributions(planner, e.heard)
                    .into_iter()
                    .map(|c| (comm[c.slot], c.reply.clone()))
                    .collect();
                out.push((comm[e.slot], contributions));
                Ok(())
            },
        )?;
        Ok(out)
    }

    /// Executes `picks` (agent id, candidate) of the drivers that plan this frame, and
    /// observes the next frame. Picks of drivers that do not plan are ignored.
    pub fn step(&mut self, picks: &[(usize, usize)]) -> Result<(), StepError> {
        if self.finished() {
            return Err(StepError::Ended(self.frame));
        }
        let mut chosen: Choices = Vec::new();
        for &agent in self.drivers() {
            let Some(view) = self.view(agent).filter(|v| v.plans) else {
                continue;
            };
            let Some(&(_, candidate)) = picks.iter().find(|(a, _)| *a == agent) else {
                return Err(StepError::Missing {
                    agent,
                    frame: self.frame,
                });
            };
            let candidates = view.dictionary.candidates();
            if candidate >= candidates {
                return Err(StepError::OutOfRange {
                    agent,
                    candidate,
                    candidates,
                });
            }
            chosen.push((agent, view.dictionary.id(), candidate));
        }
        self.execute(&chosen)
    }

    /// Executes choices as [`Stepper::choices`] gives them, and observes the next frame.
    pub fn execute(&mut self, chosen: &Choices) -> Result<(), StepError> {
        if self.finished() {
            return Err(StepError::Ended(self.frame));
        }
        self.engine.advance(&mut self.episode, chosen)?;
        self.frame += 1;
        self.perfect_maps = false;
        if !self.finished() {
            self.observed = self
                .episode
                .observe_all(self.frame, forecasting(self.forecast))?;
        }
        Ok(())
    }

    /// Every driver's outcome so far, in driver order (final once [`Stepper::finished`]).
    pub fn outcomes(&self) -> Vec<Outcome> {
        self.episode.world.outcome().unwrap_or_default()
    }

    /// Drives the rest of the episode with `driver`'s choices; returns the frames stepped.
    pub fn drive_to_end(&mut self, driver: Driver) -> Result<usize, StepError> {
        let from = self.frame;
        while !self.finished() {
            let chosen = self.choices(driver)?;
            self.execute(&chosen)?;
        }
        Ok(self.frame - from)
    }

    /// The episode as `driver`'s run, as [`Engine::drive`] reports it.
    pub fn run(&self, driver: Driver) -> DriveRun {
        run_of(&self.episode, self.n_com, driver)
    }

    /// The world as driven so far (every agent's pose at every step, the rest predicted).
    pub fn truth(&self) -> &GroundTruth {
        self.episode.gt()
    }
}

/// With `forecast`, every vehicle forecasts where the scenario asks it to, also in frames in
/// which no driver plans: the caller sees each driver's input tensor at every frame.
fn forecasting(forecast: bool) -> Forecasting {
    if forecast {
        Forecasting::AsAsked
    } else {
        Forecasting::Off
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::tests::four_cars;
    use mate_exchange::choice::RouteRule;
    use mate_sim::drive::Others;

    fn rules(others: Others) -> DriveRules {
        DriveRules {
            others,
            route: RouteRule::Prefer,
        }
    }

    #[test]
    fn stepping_with_a_planners_choices_drives_that_planners_episode() {
        let (_, engine) = four_cars(vec![1, 3]);
        let engine = Arc::new(engine);
        let seed = 7;
        for others in [Others::NonReactive, Others::Reactive] {
            for driver in Driver::ALL {
                let mut s = Stepper::new(engine.clone(), seed, 3, rules(others), true).unwrap();
                assert_eq!(s.drivers().len(), 3);
                let mut planned = 0;
                while !s.finished() {
                    let chosen = s.choices(driver).unwrap();
                    planned += chosen.len();
                    s.execute(&chosen).unwrap();
                }
                assert!(planned > 0, "{driver} planned");
                let run = engine.drive(seed, 3, driver, rules(others)).unwrap();
                assert_eq!(s.run(driver), run, "{others}: {driver}");
            }
        }
    }

    #[test]
    fn fusing_a_drivers_replies_as_mate_does_gives_mates_choice() {
        let (_, engine) = four_cars(vec![1, 3]);
        let engine = Arc::new(engine);
        let spec = Planner::Mate.fusion(engine.config());
        let mut s = Stepper::new(engine, 7, 3, rules(Others::NonReactive), true).unwrap();
        let mut compared = 0;
        while !s.finished() {
            let replies = s.replies(Planner::Mate).unwrap();
            let chosen = s.choices(Driver::MATE).unwrap();
            assert_eq!(replies.len(), chosen.len());
            for ((agent, contributions), &(chooser, _, top)) in replies.iter().zip(&chosen) {
                assert_eq!(*agent, chooser);
                assert_eq!(contributions[0].0, *agent, "its own reply first");
                let view = s.view(*agent).unwrap();
                let own: Vec<&Reply> = contributions.iter().map(|(_, r)| r).collect();
                let plan = spec.plan(&own).unwrap();
                // The route's re-ranking moves a top-1 only among near ties.
                let route = mate_exchange::choice::toward_route(
                    plan,
                    spec.tolerance,
                    view.dictionary,
                    &s.truth().pose_at_frame(*agent, s.frame()),
                    view.route.as_ref(),
                );
                assert_eq!(route.best(), Some(top));
                compared += 1;
            }
            s.execute(&chosen).unwrap();
        }
        assert!(compared > 0);
    }

    #[test]
    fn picks_by_candidate_drive_as_the_choices_they_name() {
        let (_, engine) = four_cars(vec![1, 3]);
        let engine = Arc::new(engine);
        let mut s = Stepper::new(engine.clone(), 7, 3, rules(Others::Reactive), true).unwrap();
        let mut inputs = 0;
        while !s.finished() {
            let mut picks = Vec::new();
            for &agent in s.drivers() {
                let view = s.view(agent).unwrap();
                if view.plans {
                    let input = view.input.expect("a planning driver forecast");
                    assert_eq!(input.len(), engine.config().grid.cells() * 10);
                    inputs += 1;
                    // Keep speed's choice: the first candidate of the speed's dictionary.
                    picks.push((agent, 0));
                }
            }
            s.step(&picks).unwrap();
        }
        assert!(inputs > 0);
        let keep_speed = Driver::Planner(crate::Planner::KeepSpeed);
        let run = engine
            .drive(7, 3, keep_speed, rules(Others::Reactive))
            .unwrap();
        assert_eq!(s.run(keep_speed), run);
        assert!(matches!(s.step(&[]), Err(StepError::Ended(_))));
    }

    #[test]
    fn without_forecasts_keep_speed_drives_its_episode_and_mate_is_refused() {
        let (_, engine) = four_cars(vec![1, 3]);
        let engine = Arc::new(engine);
        let keep_speed = Driver::Planner(crate::Planner::KeepSpeed);
        let mut s = Stepper::new(engine.clone(), 7, 3, rules(Others::Reactive), false).unwrap();
        assert!(matches!(
            s.choices(Driver::MATE),
            Err(StepError::NoForecasts(_))
        ));
        assert!(s.drive_to_end(keep_speed).unwrap() > 0);
        let run = engine
            .drive(7, 3, keep_speed, rules(Others::Reactive))
            .unwrap();
        assert_eq!(s.run(keep_speed), run);
    }

    #[test]
    fn a_drivers_segmentation_is_the_truths_at_its_pose_and_its_lidar_what_it_saw() {
        let (_, engine) = four_cars(vec![1, 3]);
        let grid = engine.config().grid;
        let mut s = Stepper::new(Arc::new(engine), 7, 3, rules(Others::Reactive), true).unwrap();
        let mut seen = 0;
        while !s.finished() {
            let gt = s.truth();
            let poses: Vec<_> = (0..gt.agents.len())
                .map(|j| gt.pose_at_frame(j, s.frame()))
                .collect();
            let mut picks = Vec::new();
            for &agent in s.drivers() {
                let view = s.view(agent).unwrap();
                let mut truth = vec![0u8; grid.cells()];
                mate_sim::segmentation::segment(
                    gt,
                    &grid,
                    agent,
                    &poses[agent],
                    &poses,
                    &|_| true,
                    &mut truth,
                );
                assert_eq!(view.segmentation, &truth[..], "frame {}", s.frame());
                assert!(!view.visible.contains(&agent));
                assert!(!view.scan.is_empty());
                // A hit where the truth draws another vehicle: the lidar saw one.
                let on_allo = view
                    .hits
                    .iter()
                    .zip(view.segmentation)
                    .any(|(&h, &c)| h == 1 && c == mate_wire::Class::Allo as u8);
                if on_allo {
                    assert!(!view.visible.is_empty());
                    seen += 1;
                }
                picks.push((agent, 0));
            }
            s.step(&picks).unwrap();
        }
        assert!(seen > 0, "the drivers saw one another");
    }

    #[test]
    fn a_missing_or_unknown_pick_is_refused_and_the_frame_kept() {
        let (_, engine) = four_cars(vec![1, 3]);
        let mut s = Stepper::new(Arc::new(engine), 7, 3, rules(Others::Reactive), true).unwrap();
        while s.drivers().iter().all(|&a| !s.view(a).unwrap().plans) {
            s.step(&[]).unwrap();
        }
        let frame = s.frame();
        let planner = *s
            .drivers()
            .iter()
            .find(|&&a| s.view(a).unwrap().plans)
            .unwrap();
        assert!(matches!(s.step(&[]), Err(StepError::Missing { agent, .. }) if agent == planner));
        let far: Vec<_> = s.drivers().iter().map(|&a| (a, 10_000)).collect();
        assert!(matches!(s.step(&far), Err(StepError::OutOfRange { .. })));
        assert_eq!(s.frame(), frame);
        assert!(s.view(10_000).is_none());
    }
}
