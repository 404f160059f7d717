//! `agent eval-forecast`: the Rust inference path (History → tract → softmax) scored against
//! ground truth on freshly generated episodes of a scenario family. Use seeds the forecaster
//! was not trained on: models/forecaster.json records the training and validation seeds.

pub mod reference;
pub mod tracking;

use crate::forecaster::ForecasterError;
use crate::forecasters::{self, ForecastShape, ForecasterKind};
use crate::quality::{Confusion, QualityReport};
use crate::vehicle::ForecastModel;
use mate_scenario::Scenario;
use mate_sim::export::{ExportOptions, visit_episode};
use mate_sim::{GenerateError, GroundTruth, Sensors};
use std::path::Path;
use std::sync::Arc;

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
    pub predictor: Predictor,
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

/// What forecasts: the model, or a reference made from the ground truth (`reference`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Predictor {
    /// The ONNX forecaster through the agent's own path (History → tract → softmax).
    #[default]
    Model,
    /// The true future of the agents the lidar sees now, nothing of the others (the
    /// evaluation's perfect forecast).
    SeenFuture,
    /// The agents the lidar sees now driven on at their exact speed and yaw rate: what knowing
    /// their motion, not their intent, gives.
    ConstantVelocity,
    /// No network and no ground truth: the objects of the vehicle's own lidar history tracked
    /// and rolled out at their estimated velocity (`track/src/kinematic.rs`).
    Kinematic,
    /// The model's forecast of the ego and, for the others, its union with the kinematic one
    /// (`agent run --forecaster combined`, agent/src/forecasters.rs).
    Combined,
}

/// Whose views are scored, and by what.
#[derive(Clone, Copy, Debug, Default)]
pub struct Scoring {
    pub views: Views,
    pub predictor: Predictor,
    /// The first frame scored (at least T⁻ − 1, the first with a full history).
    pub from_frame: usize,
}

enum Scorer {
    Model(Arc<dyn ForecastModel>),
    Reference(fn(&GroundTruth, usize, usize, &[usize]) -> Vec<u8>),
}

/// Scores `model` (or a reference, as `scoring` says) on episodes `seed .. seed + episodes` of
/// `scenario`, every agent of `scoring.views` at every frame with a full future (the frames
/// `sim-server export` would write). Checks `stop` before each episode and scores only the
/// episodes that finished once it says so.
pub fn evaluate(
    model: &Path,
    scenario: &Scenario,
    (episodes, seed): (usize, u64),
    scoring: Scoring,
    stop: &dyn Fn() -> bool,
    progress: &mut dyn FnMut(&str),
) -> Result<Evaluation, EvalError> {
    let t_future = scenario.timing.t_future;
    let views = scoring.views;
    let shape = ForecastShape::of(scenario);
    let scorer = match scoring.predictor {
        Predictor::Model => {
            Scorer::Model(forecasters::open(ForecasterKind::Network, model, shape)?)
        }
        Predictor::SeenFuture => Scorer::Reference(reference::seen_future),
        Predictor::ConstantVelocity => Scorer::Reference(reference::constant_velocity),
        Predictor::Kinematic => {
            Scorer::Model(forecasters::open(ForecasterKind::Kinematic, model, shape)?)
        }
        Predictor::Combined => {
            Scorer::Model(forecasters::open(ForecasterKind::Combined, model, shape)?)
        }
    };
    let mut sensors = Sensors::with_conditions(&scenario.sensors, &scenario.conditions);
    let mut confusion = Confusion::new(t_future);
    let opts = ExportOptions {
        include_static: views != Views::Mobile,
        include_mobile: views != Views::Static,
        first_frame: scoring.from_frame,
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
            match &scorer {
                Scorer::Model(forecaster) => {
                    confusion.add(forecaster.predict(sample.input)?.data(), sample.target)
                }
                Scorer::Reference(predict) => confusion.add_labels(
                    &predict(&gt, sample.agent, sample.frame, sample.visible),
                    sample.target,
                ),
            }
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
        predictor: scoring.predictor,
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
        "forecast quality{}, {} seeds {}..={} ({} samples), %\n",
        match eval.predictor {
            Predictor::Model => "",
            Predictor::SeenFuture => " of the seen-future reference",
            Predictor::ConstantVelocity => " of the constant-velocity reference",
            Predictor::Kinematic => " of the kinematic forecaster (own lidar tracks)",
            Predictor::Combined => " of the model combined with the kinematic forecaster",
        },
        eval.scenario,
        eval.seeds[0],
        eval.seeds[1],
        eval.samples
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

#[cfg(test)]
mod tests {
    use super::*;

    const CROSSING: &str = "
timing: {duration: 12}
groups:
  - {name: east, kind: car, speed: [8, 8], start: {point: [-25, 2]}, goal: {point: [25, 2]}}
  - {name: west, kind: car, speed: [7, 9], speed_change_every: 1.0, start: {point: [25, -2]}, goal: {point: [-25, -2]}}
  - {name: north, kind: car, speed: [6, 6], delay: [2, 2], start: {point: [4, -25]}, goal: {point: [4, 25]}}
";

    fn score(predictor: Predictor) -> Evaluation {
        let sc = Scenario::from_str(CROSSING, "crossing.yaml").unwrap();
        let scoring = Scoring {
            views: Views::Mobile,
            predictor,
            from_frame: 0,
        };
        evaluate(
            Path::new("unused.onnx"),
            &sc,
            (2, 7),
            scoring,
            &|| false,
            &mut |_| {},
        )
        .unwrap()
    }

    #[test]
    fn the_seen_future_forecasts_what_is_seen_exactly_and_misses_only_the_unseen() {
        let q = score(Predictor::SeenFuture).quality;
        let (ego, allo) = (1, 2);
        for t in 0..q.iou.len() {
            assert_eq!(q.iou[t][ego], 1.0, "t = {}", t + 1);
            // Nothing false is drawn, so allo IoU is allo recall.
            assert!((q.iou[t][allo] - q.recall[t][allo]).abs() < 1e-12);
            assert!(q.recall[t][allo] > 0.0);
        }
    }

    #[test]
    fn constant_velocity_drifts_from_the_truth_with_the_horizon() {
        let cv = score(Predictor::ConstantVelocity).quality;
        let seen = score(Predictor::SeenFuture).quality;
        let last = cv.recall.len() - 1;
        // The west car changes its speed every second, the north car starts after 2 s.
        assert!(cv.recall[last][2] < seen.recall[last][2]);
        assert!(cv.recall[0][2] >= cv.recall[last][2]);
    }
}
