//! The in-process reference run: the same [`Vehicle`] per slot and the same [`Scorer`] as the
//! distributed run, called directly in lockstep (every vehicle builds its maps, then every ego
//! queries every other vehicle and fuses). It produces the same [`ServeReport`] as
//! `sim-server serve`, so for one seed and no missed deadline both runs must agree exactly.

use mate_agent::vehicle::{Answer, ForecastModel, Vehicle, VehicleConfig, VehicleError};
use mate_planner::{Dictionary, DictionaryId, DictionarySet};
use mate_scenario::Scenario;
use mate_sim::drive::Others;
use mate_sim::episode::Episode;
use mate_sim::scoring::{InstanceRecord, ScoreError, Scorer};
use mate_sim::serve::{DriveRecord, ServeReport};
use mate_sim::{GenerateError, GroundTruth, Observation, Sensors};
use mate_wire::message::{FrameId, PlanMsg, Query};
use std::sync::Arc;
use std::time::Instant;

#[derive(Debug, thiserror::Error)]
pub enum ReferenceError {
    #[error(transparent)]
    Vehicle(#[from] VehicleError),
    #[error(transparent)]
    Generate(#[from] GenerateError),
    #[error(transparent)]
    Score(#[from] ScoreError),
    #[error(transparent)]
    Planner(#[from] mate_planner::Error),
    /// A reply this process encoded does not decode: a bug of the encoding.
    #[error(transparent)]
    Reply(#[from] mate_wire::message::DecodeError),
}

/// Runs `episodes` episodes of `scenario` with `n_com` communicating vehicles.
pub fn run(
    scenario: &Scenario,
    episodes: usize,
    seed: u64,
    n_com: usize,
    vehicle_cfg: &VehicleConfig,
    model: Arc<dyn ForecastModel>,
    progress: &mut dyn FnMut(&str),
) -> Result<ServeReport, ReferenceError> {
    let run = Run {
        scenario,
        episodes,
        seed,
        n_com,
        closed_loop: None,
    };
    run_until(&run, vehicle_cfg, model, &|| false, progress)
}

/// What to run: `episodes` episodes of `scenario` from `seed`, `n_com` communicating,
/// open-loop or closed-loop (`mate_sim::drive`).
pub struct Run<'a> {
    pub scenario: &'a Scenario,
    pub episodes: usize,
    pub seed: u64,
    pub n_com: usize,
    pub closed_loop: Option<Others>,
}

/// [`run`], checking `stop` before every frame: once it holds, the frame is not started and
/// the report covers the frames before it, marked `interrupted` (as the sim-server's).
pub fn run_until(
    run: &Run,
    vehicle_cfg: &VehicleConfig,
    model: Arc<dyn ForecastModel>,
    stop: &dyn Fn() -> bool,
    progress: &mut dyn FnMut(&str),
) -> Result<ServeReport, ReferenceError> {
    let &Run {
        scenario,
        episodes,
        seed,
        n_com,
        closed_loop,
    } = run;
    let started = Instant::now();
    let set = Arc::new(DictionarySet::new(Default::default())?);
    let scorer = Scorer::new()?;
    let mut vehicles = (0..n_com as u32)
        .map(|i| Vehicle::new(i, vehicle_cfg.clone(), set.clone(), model.clone()))
        .collect::<Result<Vec<_>, _>>()?;
    let mut sensors = Sensors::with_conditions(&scenario.sensors, &scenario.conditions);
    let mut observations = vec![Observation::default(); n_com];
    let mut report = ServeReport {
        n_com,
        episodes,
        seed,
        ..ServeReport::default()
    };
    for e in 0..episodes {
        let seed_e = seed.wrapping_add(e as u64);
        let gt = GroundTruth::generate(scenario, seed_e)?;
        let mut episode = Episode::new(gt, n_com, closed_loop);
        let comm = episode.comm.clone();
        let before = report.tally.instances;
        for k in 0..episode.frames() {
            if stop() {
                report.interrupted = true;
                report.wall_s = started.elapsed().as_secs_f64();
                return Ok(report);
            }
            let at = FrameId {
                episode: e as u32,
                frame: k as u32,
            };
            let mut queries: Vec<(usize, Query)> = Vec::new();
            let mut plans = Vec::new();
            for slot in 0..comm.len() {
                let msg = episode.observation(&mut sensors, slot, at, &mut observations[slot]);
                report.eligible += msg.plan as u64;
                if let Some(q) = vehicles[slot].on_observation(&msg)? {
                    queries.push((slot, q));
                }
            }
            for (slot, q) in queries {
                let dict = set.get(DictionaryId(q.dictionary))?;
                let plan = ask_and_plan(&mut vehicles[..comm.len()], slot, &q, dict)?;
                let vehicle = comm[slot];
                let score = scorer.score(
                    episode.truth(),
                    vehicle,
                    k,
                    DictionaryId(plan.dictionary),
                    &plan.ranking,
                    &observations[slot].visible,
                )?;
                report
                    .tally
                    .add(&score, plan.replies, plan.payload_bytes, plan.reply_bytes);
                if let Some(&top) = plan.ranking.first() {
                    plans.push((vehicle, dict, top as usize));
                }
                report
                    .instances
                    .push(InstanceRecord::of_plan(plan, vehicle, score));
            }
            episode.advance(&plans);
        }
        if let (Some(outcomes), Some(others)) = (episode.outcome(), closed_loop) {
            report.drives.push(DriveRecord {
                episode: e as u32,
                seed: seed_e,
                others,
                outcomes,
            });
        }
        progress(&format!(
            "n_com {n_com} (in-process): episode {}/{episodes} (seed {seed_e}): {} instances",
            e + 1,
            report.tally.instances - before
        ));
    }
    report.wall_s = started.elapsed().as_secs_f64();
    Ok(report)
}

/// The ego at `slot` asks every other vehicle of `vehicles` (the communicating ones) about
/// `q` over `dict` and fuses the replies that arrive by the deadline, decoded as its node
/// decodes them.
fn ask_and_plan(
    vehicles: &mut [Vehicle],
    slot: usize,
    q: &Query,
    dict: &Dictionary,
) -> Result<PlanMsg, ReferenceError> {
    let values = dict.candidates() * dict.waypoints_per_candidate();
    let receipt = vehicles[slot].config().receipt();
    let replies = vehicles
        .iter_mut()
        .enumerate()
        .filter(|&(j, _)| j != slot)
        .filter_map(|(_, v)| match v.answer(q) {
            // Late and lost replies never reach the ego's plan.
            Answer::Reply { bytes, .. } => Some(bytes),
            _ => None,
        })
        .map(|bytes| receipt.decode(&bytes, values))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(vehicles[slot].plan(q, replies)?)
}
