//! `coordinator eval --closed-loop OTHERS`: the planners drive. Open-loop, every planner is
//! scored on the same instances; closed-loop, each (planner, n_com) drives an episode of its
//! own, since where the vehicles are depends on what they chose. Each communicating mobile
//! vehicle executes the first frame of its top-1 plan (`mate_sim::drive`), the others replay
//! their ground truth or react to the drivers, and the outcome is per driver and episode:
//! collision (its nuPlan class, at fault), success, route completion, delay,
//! time-to-collision, comfort and the driving score.
//!
//! The stages are [`Engine`]'s own (observe, perfect maps, exchange, link, fusion); only the
//! top-1 is taken, re-ranked among its near ties toward the driver's route
//! (`mate_planner::route`, unless [`DriveRules::route`] is off), and the world advances. The
//! oracle plans on the closed loop's truth, which after the current frame is a prediction
//! (`mate_sim::drive`'s module doc).
//!
//! The planners' episodes of one seed and n_com start alike, and stay alike for as long as
//! their drivers choose the same plans: [`Engine::drive_all`] steps them as one [`Branch`],
//! sensing and forecasting once, and copies the world where their choices part.

use super::engine::{Engine, EngineError, Episode, Forecasting, Observed};
use super::exchange::{SendBudget, Wanted};
use super::planner::Planner;
use super::record::ReplyTally;
use mate_exchange::choice::{RouteRule, toward_route};
use mate_planner::distance::DistanceTransform;
use mate_planner::{Dictionary, DictionaryId, Responder};
use mate_sim::GroundTruth;
use mate_sim::drive::{Others, Outcome};
use mate_wire::message::{self, Query};
use serde::{Deserialize, Serialize};

/// A planner that drives: one of the evaluation's, or the oracle. Written by name (`mate`,
/// `oracle`, …) in the stored runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Driver {
    Planner(Planner),
    /// The reference oracle (true future of every other vehicle, the closed loop's
    /// prediction after the current frame).
    Oracle,
}

impl Driver {
    pub const MATE: Driver = Driver::Planner(Planner::Mate);

    /// In the order of the tables: the planners that change what is exchanged or fused, then
    /// keep speed and the oracle (the tolerance and self-exclusion ablations are open-loop's).
    pub const ALL: [Driver; 6] = [
        Driver::MATE,
        Driver::Planner(Planner::PaperEq6),
        Driver::Planner(Planner::EgoOnly),
        Driver::Planner(Planner::PerfectForecast),
        Driver::Planner(Planner::KeepSpeed),
        Driver::Oracle,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Driver::Planner(p) => p.name(),
            Driver::Oracle => "oracle",
        }
    }

    /// The driver named `name`: any planner's name, or `oracle`.
    pub fn named(name: &str) -> Option<Driver> {
        let planner = Planner::ALL.into_iter().find(|p| p.name() == name);
        match planner {
            Some(p) => Some(Driver::Planner(p)),
            None => (name == "oracle").then_some(Driver::Oracle),
        }
    }

    /// The evaluation's planner it drives with; None for the oracle.
    fn planner(self) -> Option<Planner> {
        match self {
            Driver::Planner(p) => Some(p),
            Driver::Oracle => None,
        }
    }

    /// Whether its vehicles need their forecasts and the exchange (keep-speed needs no map,
    /// the oracle only the truth).
    pub(super) fn exchanges(self) -> bool {
        matches!(self, Driver::Planner(p) if p != Planner::KeepSpeed)
    }

    /// Whether it plans on the perfect forecast's maps.
    pub(super) fn wants_perfect_maps(self) -> bool {
        self.planner().is_some_and(|p| Wanted::For(p).perfect())
    }
}

impl std::fmt::Display for Driver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl Serialize for Driver {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for Driver {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let name = String::deserialize(d)?;
        Driver::named(&name).ok_or_else(|| {
            let known: Vec<&str> = Driver::ALL.iter().map(|d| d.name()).collect();
            serde::de::Error::custom(format!(
                "unknown driver `{name}` (one of {})",
                known.join(", ")
            ))
        })
    }
}

/// The rules of a closed-loop evaluation: what the others do, and whether every driver takes
/// its near ties toward its route.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct DriveRules {
    pub others: Others,
    pub route: RouteRule,
}

impl DriveRules {
    /// The evaluation's folder under OUT: `closed-loop-<others>`, `-route-off` for the ablation.
    pub fn dir_name(self) -> String {
        match self.route {
            RouteRule::Prefer => format!("closed-loop-{}", self.others),
            RouteRule::Off => format!("closed-loop-{}-route-off", self.others),
        }
    }
}

impl std::fmt::Display for DriveRules {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.route {
            RouteRule::Prefer => write!(f, "the others {}", self.others),
            RouteRule::Off => write!(f, "the others {}, no route preference", self.others),
        }
    }
}

/// One closed-loop episode of one (driver, n_com).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DriveRun {
    pub n_com: usize,
    pub driver: Driver,
    /// By driver, agent id ascending.
    pub outcomes: Vec<Outcome>,
    /// Others that collided with one another (`ClosedLoop::background_collisions`).
    #[serde(default)]
    pub background_collisions: usize,
}

/// A driver's choice at one frame: each planning ego's (agent id, dictionary, top-1).
pub type Choices = Vec<(usize, DictionaryId, usize)>;

/// One planning ego's exchange of a frame, as it received it ([`Engine::for_each_exchange`]).
pub(super) struct Received<'a> {
    pub slot: usize,
    pub dict: &'a Dictionary,
    /// Where the ego was, as its query says.
    pub pose: mate_wire::Pose2,
    pub received: &'a super::exchange::Exchange,
    /// How many of its peers are in the run (the first `heard` of the exchange).
    pub heard: usize,
}

/// Drivers whose episodes have been the same so far: one world for all of them.
struct Branch {
    drivers: Vec<Driver>,
    episode: Episode,
}

/// How much driving the drivers of one seed and n_com shared.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Sharing {
    /// Frames each driver's episode has (frames × drivers).
    pub driver_frames: usize,
    /// Frames stepped: one per branch and frame.
    pub stepped_frames: usize,
}

impl std::ops::AddAssign for Sharing {
    fn add_assign(&mut self, other: Sharing) {
        self.driver_frames += other.driver_frames;
        self.stepped_frames += other.stepped_frames;
    }
}

impl Engine {
    /// Episode `seed` driven closed-loop by `driver` with `n_com` communicating vehicles, by
    /// `rules`.
    pub fn drive(
        &self,
        seed: u64,
        n_com: usize,
        driver: Driver,
        rules: DriveRules,
    ) -> Result<DriveRun, EngineError> {
        Ok(self.drive_with_paths(seed, n_com, driver, rules)?.0)
    }

    /// [`Engine::drive`], with the episode as driven: every agent's pose at every step.
    pub fn drive_with_paths(
        &self,
        seed: u64,
        n_com: usize,
        driver: Driver,
        rules: DriveRules,
    ) -> Result<(DriveRun, GroundTruth), EngineError> {
        let (mut branches, _) = self.drive_branches(seed, n_com, &[driver], rules)?;
        let b = branches.pop().expect("one driver drives one branch");
        Ok((run_of(&b.episode, n_com, driver), b.episode.gt().clone()))
    }

    /// Episode `seed` driven by each of `drivers` at `n_com`, in `drivers` order: what
    /// [`Engine::drive`] gives for each, computed once for as long as their choices agree.
    /// While every driver has chosen the same plans, their worlds are the same, so the frame
    /// is sensed and forecast once and only the choices are computed per driver; where they
    /// part, the world is copied for each group that chose alike.
    pub fn drive_all(
        &self,
        seed: u64,
        n_com: usize,
        drivers: &[Driver],
        rules: DriveRules,
    ) -> Result<(Vec<DriveRun>, Sharing), EngineError> {
        let (branches, sharing) = self.drive_branches(seed, n_com, drivers, rules)?;
        let runs = drivers
            .iter()
            .map(|d| {
                let b = branches
                    .iter()
                    .find(|b| b.drivers.contains(d))
                    .expect("every driver ends in a branch");
                run_of(&b.episode, n_com, *d)
            })
            .collect();
        Ok((runs, sharing))
    }

    fn drive_branches(
        &self,
        seed: u64,
        n_com: usize,
        drivers: &[Driver],
        rules: DriveRules,
    ) -> Result<(Vec<Branch>, Sharing), EngineError> {
        let gt = GroundTruth::generate(&self.scenario, seed)?;
        let world = mate_sim::episode::Episode::new(gt, n_com, Some(rules.others));
        let size = world.comm.len();
        let mut branches = vec![Branch {
            drivers: drivers.to_vec(),
            episode: self.start_with(seed, world, vec![size])?,
        }];
        let frames = branches[0].episode.gt().frames();
        let mut sharing = Sharing {
            driver_frames: frames * drivers.len(),
            ..Sharing::default()
        };
        for k in 0..frames {
            let mut next = Vec::with_capacity(branches.len());
            for mut b in branches {
                sharing.stepped_frames += 1;
                let chosen = self.choose(&mut b.episode, k, &b.drivers, rules.route)?;
                // Drivers that chose alike stay together; the last group keeps this world.
                let mut groups: Vec<(Choices, Vec<Driver>)> = Vec::new();
                for (driver, choices) in b.drivers.iter().zip(chosen) {
                    match groups.iter_mut().find(|(c, _)| *c == choices) {
                        Some((_, ds)) => ds.push(*driver),
                        None => groups.push((choices, vec![*driver])),
                    }
                }
                let (last_choices, last_drivers) = groups.pop().expect("a branch has drivers");
                for (choices, drivers) in groups {
                    let mut episode = b.episode.clone();
                    self.advance(&mut episode, &choices)?;
                    next.push(Branch { drivers, episode });
                }
                self.advance(&mut b.episode, &last_choices)?;
                b.drivers = last_drivers;
                next.push(b);
            }
            branches = next;
        }
        Ok((branches, sharing))
    }

    /// Executes each ego's chosen plan for one frame.
    pub(super) fn advance(
        &self,
        episode: &mut Episode,
        chosen: &Choices,
    ) -> Result<(), EngineError> {
        let plans: Vec<(usize, &Dictionary, usize)> = chosen
            .iter()
            .map(|&(vehicle, id, top)| Ok((vehicle, self.set.get(id)?, top)))
            .collect::<Result<_, mate_planner::Error>>()?;
        episode.world.advance(&plans);
        Ok(())
    }

    /// Frame `k` of one branch: every vehicle observes once (and forecasts, if a driver
    /// exchanges and some driver plans), then each driver chooses.
    fn choose(
        &self,
        episode: &mut Episode,
        k: usize,
        drivers: &[Driver],
        route_rule: RouteRule,
    ) -> Result<Vec<Choices>, EngineError> {
        let forecasting = if drivers.iter().any(|d| d.exchanges()) {
            Forecasting::WhereSomeonePlans
        } else {
            Forecasting::Off
        };
        let observed = episode.observe_all(k, forecasting)?;
        if drivers.iter().any(|d| d.wants_perfect_maps()) {
            self.build_perfect_maps_for(episode, k, &observed)?;
        }
        let mut responder = Responder::new();
        drivers
            .iter()
            .map(|&driver| {
                self.choices_of(episode, k, driver, &observed, &mut responder, route_rule)
            })
            .collect()
    }

    /// The perfect-forecast maps of frame `k`, where some ego plans.
    pub(super) fn build_perfect_maps_for(
        &self,
        episode: &mut Episode,
        k: usize,
        observed: &Observed,
    ) -> Result<(), EngineError> {
        if !observed.queries.is_empty() {
            self.build_perfect_maps(episode, k, &mut DistanceTransform::new())?;
        }
        Ok(())
    }

    /// `driver`'s choices at frame `k`, once every vehicle has observed it (`observed`, with
    /// forecasts if the driver exchanges, and the perfect maps if it wants them).
    pub(super) fn choices_of(
        &self,
        episode: &Episode,
        k: usize,
        driver: Driver,
        observed: &Observed,
        responder: &mut Responder,
        route_rule: RouteRule,
    ) -> Result<Choices, EngineError> {
        match driver.planner() {
            Some(planner) if driver.exchanges() => self.exchange_and_choose(
                episode,
                k,
                planner,
                &observed.queries,
                responder,
                route_rule,
            ),
            _ => self.choose_without_maps(episode, k, driver, &observed.observations, route_rule),
        }
    }

    /// Frame `k` for a planner that exchanges: every planning ego (`queries`) asks its peers
    /// and fuses as `planner` does, then takes its near ties toward its route.
    fn exchange_and_choose(
        &self,
        episode: &Episode,
        k: usize,
        planner: Planner,
        queries: &[(usize, Query)],
        responder: &mut Responder,
        route_rule: RouteRule,
    ) -> Result<Choices, EngineError> {
        let mut chosen = Vec::new();
        self.for_each_exchange(episode, k, planner, queries, responder, &mut |e| {
            let tolerance = planner.fusion(&self.vehicle_cfg).tolerance;
            let route = episode.world.route(e.slot);
            let route = route_rule.route(route.as_ref());
            let top = match self.fuse_one(e.received, planner, e.heard)? {
                Some(plan) => toward_route(plan, tolerance, e.dict, &e.pose, route)
                    .best()
                    .unwrap_or(0),
                // Keep speed fuses nothing: the dictionary's first candidate.
                None => 0,
            };
            chosen.push((episode.comm()[e.slot], e.dict.id(), top));
            Ok(())
        })?;
        Ok(chosen)
    }

    /// Frame `k`'s exchange of every planning ego (`queries`) as `planner` wants it, shown to
    /// `visit` as the ego received it, in query order.
    pub(super) fn for_each_exchange(
        &self,
        episode: &Episode,
        k: usize,
        planner: Planner,
        queries: &[(usize, Query)],
        responder: &mut Responder,
        visit: &mut dyn FnMut(Received<'_>) -> Result<(), EngineError>,
    ) -> Result<(), EngineError> {
        let wanted = Wanted::For(planner);
        let mut budget = SendBudget::new(k);
        let contributors = episode.contributors(k);
        let mut tally = ReplyTally::default();
        for (slot, query) in queries {
            let Some(ego) = &contributors[*slot] else {
                continue;
            };
            let dict = self.set.get(DictionaryId(query.dictionary))?;
            let pose = query.pose.pose();
            let mut exchange =
                self.exchange(dict, *slot, &pose, ego, &contributors, responder, wanted);
            self.apply_link(&mut exchange, episode.seed, &mut budget);
            let received = self.as_received(&exchange, k, &mut tally)?;
            let heard = received.heard(episode.comm().len());
            visit(Received {
                slot: *slot,
                dict,
                pose,
                received: &received,
                heard,
            })?;
        }
        Ok(())
    }

    /// Frame `k` for keep-speed and the oracle: every planning ego takes the dictionary of its
    /// odometry speed and keeps speed, or plans on the truth, its exact ties toward its route
    /// (the oracle's costs are exact: its rank tolerance is 0).
    fn choose_without_maps(
        &self,
        episode: &Episode,
        k: usize,
        driver: Driver,
        observations: &[message::Observation],
        route_rule: RouteRule,
    ) -> Result<Choices, EngineError> {
        let mut chosen = Vec::new();
        for (slot, msg) in observations.iter().enumerate() {
            if !msg.plan {
                continue;
            }
            let vehicle = episode.comm()[slot];
            let gt = episode.gt();
            let pose = gt.pose_at_frame(vehicle, k);
            let speed = msg.speed.map_or(0.0, f64::from);
            let dict = self.set.for_speed(speed);
            let top = match driver {
                Driver::Oracle => {
                    let plan = self.scorer.oracle_plan(gt, vehicle, k, dict.id())?;
                    let route = route_rule.route(msg.route.as_ref());
                    toward_route(plan, 0.0, dict, &pose, route)
                        .best()
                        .unwrap_or(0)
                }
                _ => 0,
            };
            chosen.push((vehicle, dict.id(), top));
        }
        Ok(chosen)
    }
}

/// What `driver`'s episode came to.
pub(super) fn run_of(episode: &Episode, n_com: usize, driver: Driver) -> DriveRun {
    DriveRun {
        n_com,
        driver,
        outcomes: episode.world.outcome().unwrap_or_default(),
        background_collisions: episode.world.background_collisions(),
    }
}
