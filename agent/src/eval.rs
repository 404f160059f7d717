//! `agent eval-forecast`: the Rust inference path (History → tract → softmax) scored against
//! ground truth on freshly generated episodes of a scenario family. Use seeds the forecaster
//! was not trained on: models/forecaster.json records the training and validation seeds.

use crate::forecaster::{Forecaster, ForecasterError};
use crate::quality::{Confusion, QualityReport};
use mate_scenario::Scenario;
use mate_sim::export::{ExportOptions, visit_episode};
use mate_sim::{GenerateError, GroundTruth, Sensors};
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Forecaster(#[from] ForecasterError),
    #[error(transparent)]
    Generate(#[from] GenerateError),
}

/// What was scored: the family, the seeds and how many samples.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Evaluation {
    pub scenario: String,
    pub seeds: [u64; 2],
    /// Episodes scored: all asked for, or those that finished before a stop.
    #[serde(skip)]
    pub episodes: usize,
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub interrupted: bool,
    pub samples: usize,
    #[serde(flatten)]
    pub quality: QualityReport,
}

/// Whose views are scored.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Views {
    /// Every vehicle that moves.
    #[default]
    Mobile,
    /// Only static agents: roadside units, parked vehicles.
    Static,
    /// Both.
    All,
}

/// Scores `model` on episodes `seed .. seed + episodes` of `scenario`, every agent of `views`
/// at every frame with a full future (the frames `sim-server export` would write). Checks
/// `stop` before each episode and scores only the episodes that finished once it says so.
pub fn evaluate(
    model: &Path,
    scenario: &Scenario,
    (episodes, seed): (usize, u64),
    views: Views,
    stop: &dyn Fn() -> bool,
    progress: &mut dyn FnMut(&str),
) -> Result<Evaluation, EvalError> {
    let grid = scenario.sensors.raster.grid();
    let (t_past, t_future) = (scenario.timing.t_past, scenario.timing.t_future);
    let forecaster = Forecaster::load(model, grid, t_past, t_future)?;
    let mut sensors = Sensors::with_conditions(&scenario.sensors, &scenario.conditions);
    let mut confusion = Confusion::new(t_future);
    let opts = ExportOptions {
        include_static: views != Views::Mobile,
        ..ExportOptions::default()
    };
    let mut samples = 0;
    let mut done: usize = 0;
    for e in 0..episodes {
        if stop() {
            break;
        }
        let episode_seed = seed.wrapping_add(e as u64);
        let gt = GroundTruth::generate(scenario, episode_seed)?;
        visit_episode(&gt, &mut sensors, &opts, episode_seed, |sample| {
            if views == Views::Static && !gt.agents[sample.agent].is_static {
                return Ok(());
            }
            let forecast = forecaster.predict(sample.input)?;
            confusion.add(forecast.data(), sample.target);
            samples += 1;
            Ok::<(), EvalError>(())
        })?;
        done += 1;
        progress(&format!(
            "{}: episode {}/{episodes} (seed {episode_seed}), {samples} samples",
            scenario.name,
            e + 1
        ));
    }
    Ok(Evaluation {
        scenario: scenario.name.clone(),
        seeds: [seed, seed.wrapping_add(done.saturating_sub(1) as u64)],
        episodes: done,
        interrupted: done < episodes,
        samples,
        quality: confusion.report(),
    })
}

/// The paper's table: one row per metric, one column per future frame, then the average.
pub fn table(eval: &Evaluation) -> String {
    let q = &eval.quality;
    let mut out = format!(
        "forecast quality, {} seeds {}..={} ({} samples), %\n",
        eval.scenario, eval.seeds[0], eval.seeds[1], eval.samples
    );
    out.push_str(&format!("{:<14}", ""));
    for t in 1..=q.accuracy.len() {
        out.push_str(&format!("{:>7}", format!("t={t}")));
    }
    out.push_str(&format!("{:>7}\n", "avg"));
    for (name, values, avg) in q.rows() {
        out.push_str(&format!("{name:<14}"));
        for v in values {
            out.push_str(&format!("{:>7.1}", 100.0 * v));
        }
        out.push_str(&format!("{:>7.1}\n", 100.0 * avg));
    }
    out
}
