//! `coordinator eval --closed-loop OTHERS`: the planners drive. Open-loop, every planner is
//! scored on the same instances; closed-loop, each (planner, n_com) drives an episode of its
//! own, since where the vehicles are depends on what they chose. Each communicating mobile
//! vehicle executes the first frame of its top-1 plan (`mate_sim::drive`), the others replay
//! their ground truth or react to the drivers, and the outcome is per driver and episode:
//! collision (any, at fault), success, route completion, delay, time-to-collision, comfort.
//!
//! The stages are [`Engine`]'s own (observe, perfect maps, exchange, link, fusion); only the
//! top-1 is taken, re-ranked among its near ties toward the driver's route
//! (`mate_planner::route`), and the world advances. The oracle plans on the closed loop's
//! truth, which after the current frame is a prediction (`mate_sim::drive`'s module doc).

use super::engine::{Engine, EngineError, Episode};
use super::exchange::{SendBudget, Wanted};
use super::planner::Planner;
use super::record::ReplyTally;
use mate_exchange::choice::toward_route;
use mate_planner::distance::DistanceTransform;
use mate_planner::{Dictionary, DictionaryId, Responder};
use mate_sim::GroundTruth;
use mate_sim::drive::{Others, Outcome};
use mate_wire::message::FrameId;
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
    fn exchanges(self) -> bool {
        matches!(self, Driver::Planner(p) if p != Planner::KeepSpeed)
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

impl Engine {
    /// Episode `seed` driven closed-loop by `driver` with `n_com` communicating vehicles, the
    /// others behaving as `others` says.
    pub fn drive(
        &self,
        seed: u64,
        n_com: usize,
        driver: Driver,
        others: Others,
    ) -> Result<DriveRun, EngineError> {
        Ok(self.drive_with_paths(seed, n_com, driver, others)?.0)
    }

    /// [`Engine::drive`], with the episode as driven: every agent's pose at every step.
    pub fn drive_with_paths(
        &self,
        seed: u64,
        n_com: usize,
        driver: Driver,
        others: Others,
    ) -> Result<(DriveRun, GroundTruth), EngineError> {
        let gt = GroundTruth::generate(&self.scenario, seed)?;
        let world = mate_sim::episode::Episode::new(gt, n_com, Some(others));
        let size = world.comm.len();
        let mut episode = self.start_with(seed, world, vec![size])?;
        let mut responder = Responder::new();
        let mut edt = DistanceTransform::new();
        let mut tally = ReplyTally::default();
        let mut forecasts = 0;
        for k in 0..episode.gt().frames() {
            let chosen = if driver.exchanges() {
                self.exchange_and_choose(
                    &mut episode,
                    k,
                    driver,
                    &mut responder,
                    &mut edt,
                    &mut tally,
                    &mut forecasts,
                )?
            } else {
                self.choose_without_maps(&mut episode, k, driver)?
            };
            let plans: Vec<(usize, &Dictionary, usize)> = chosen
                .into_iter()
                .map(|(vehicle, id, top)| Ok((vehicle, self.set.get(id)?, top)))
                .collect::<Result<_, mate_planner::Error>>()?;
            episode.world.advance(&plans);
        }
        let run = DriveRun {
            n_com,
            driver,
            outcomes: episode.world.outcome().unwrap_or_default(),
            background_collisions: episode.world.background_collisions(),
        };
        Ok((run, episode.gt().clone()))
    }

    /// Frame `k` for a planner that exchanges: every vehicle observes and forecasts, every
    /// planning ego asks its peers and fuses as `driver` does. Returns each ego's (agent id,
    /// dictionary, top-1).
    #[allow(clippy::too_many_arguments)]
    fn exchange_and_choose(
        &self,
        episode: &mut Episode,
        k: usize,
        driver: Driver,
        responder: &mut Responder,
        edt: &mut DistanceTransform,
        tally: &mut ReplyTally,
        forecasts: &mut u64,
    ) -> Result<Vec<(usize, DictionaryId, usize)>, EngineError> {
        let queries = episode.observe(k, forecasts)?;
        if queries.is_empty() {
            return Ok(Vec::new());
        }
        let Some(planner) = driver.planner() else {
            return Ok(Vec::new());
        };
        let wanted = Wanted::For(planner);
        if wanted.perfect() {
            self.build_perfect_maps(episode, k, edt)?;
        }
        let mut budget = SendBudget::new(k);
        let contributors = episode.contributors(k);
        let mut chosen = Vec::new();
        for (slot, query) in queries {
            let Some(ego) = &contributors[slot] else {
                continue;
            };
            let id = DictionaryId(query.dictionary);
            let dict = self.set.get(id)?;
            let pose = query.pose.pose();
            let mut exchange =
                self.exchange(dict, slot, &pose, ego, &contributors, responder, wanted);
            self.apply_link(&mut exchange, episode.seed, &mut budget);
            let received = self.as_received(&exchange, k, tally)?;
            let heard = received.heard(episode.comm().len());
            let tolerance = planner.fusion(&self.vehicle_cfg).tolerance;
            let route = episode.world.route(slot);
            let top = match self.fuse_one(&received, planner, heard)? {
                Some(plan) => toward_route(plan, tolerance, dict, &pose, route.as_ref())
                    .best()
                    .unwrap_or(0),
                // Keep speed fuses nothing: the dictionary's first candidate.
                None => 0,
            };
            chosen.push((episode.comm()[slot], id, top));
        }
        Ok(chosen)
    }

    /// Frame `k` for keep-speed and the oracle: every vehicle observes (no forecast), every
    /// planning ego takes the dictionary of its true speed and keeps speed, or plans on the
    /// truth.
    fn choose_without_maps(
        &self,
        episode: &mut Episode,
        k: usize,
        driver: Driver,
    ) -> Result<Vec<(usize, DictionaryId, usize)>, EngineError> {
        let at = FrameId {
            episode: 0,
            frame: k as u32,
        };
        let mut chosen = Vec::new();
        for slot in 0..episode.comm().len() {
            let msg = episode.world.observation(
                &mut episode.sensors,
                slot,
                at,
                &mut episode.observations[slot],
            );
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
                    let route = msg.route.as_ref();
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
