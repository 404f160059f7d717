//! Suite metrics: the figures and tables `coordinator eval` writes, of a family's episodes
//! run here, and the closed-loop figures of any policy's outcomes.

use crate::evaluation::PyEngine;
use crate::{runtime_error, value_error};
use mate_eval::closed_loop::{DriveEpisode, DriveFigures, FamilyDrive};
use mate_eval::drive::DriveRules;
use mate_exchange::choice::RouteRule;
use mate_sim::drive::{Others, Outcome};
use pyo3::prelude::*;
use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// A suite's figures as `result.json` has them, and its tables in markdown by the name of
/// their file (`collisions` for collisions.md, …).
type SuiteFigures = (String, BTreeMap<String, String>);

/// Runs `work` on every seed, `threads` at a time (every core by default), and returns the
/// results in seed order. `progress(done, total)` is called after each seed; Ctrl-C stops the
/// run once the seeds under way finish.
fn over_seeds<T: Send>(
    py: Python<'_>,
    seeds: &[u64],
    threads: Option<usize>,
    progress: Option<&Bound<'_, PyAny>>,
    work: &(dyn Fn(u64) -> mate_eval::Result<T> + Sync),
) -> PyResult<Vec<T>> {
    let threads = threads.unwrap_or_else(|| {
        std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
    });
    let progress = progress.map(|p| p.clone().unbind());
    // `in_parallel` takes a stop flag that outlives any borrow.
    let stopped = Arc::new(AtomicBool::new(false));
    let stop = {
        let stopped = stopped.clone();
        move || stopped.load(Ordering::Relaxed)
    };
    let mut interrupt: Option<PyErr> = None;
    let mut results = Vec::with_capacity(seeds.len());
    let total = seeds.len();
    let run = py.detach(|| {
        mate_eval::in_parallel(seeds, threads, &stop, work, &mut |r| {
            results.push(r);
            let reported = Python::attach(|py| {
                py.check_signals()?;
                if let Some(p) = &progress {
                    p.call1(py, (results.len(), total))?;
                }
                Ok::<_, PyErr>(())
            });
            if let Err(e) = reported {
                stopped.store(true, Ordering::Relaxed);
                interrupt = Some(e);
                return Err(mate_eval::EvalError::Stopped);
            }
            Ok(())
        })
    });
    if let Some(e) = interrupt {
        return Err(e);
    }
    run.map_err(value_error)?;
    Ok(results)
}

fn seeds_or_suite(engine: &PyEngine, seeds: Option<Vec<u64>>) -> Vec<u64> {
    let mut seeds = seeds.unwrap_or_else(|| engine.inner.scenario.suite.seeds());
    seeds.sort_unstable();
    seeds.dedup();
    seeds
}

/// The open-loop suite of `engine`'s family on `seeds` (its held-out suite by default):
/// `coordinator eval`'s result.json as JSON, and its tables. Every n_com of the scenario's
/// sweep, every planner; the run-time figures (`seconds`, the timing table) are this run's.
#[pyfunction]
#[pyo3(signature = (engine, seeds = None, *, threads = None, progress = None))]
pub(crate) fn evaluate_suite(
    py: Python<'_>,
    engine: &PyEngine,
    seeds: Option<Vec<u64>>,
    threads: Option<usize>,
    progress: Option<&Bound<'_, PyAny>>,
) -> PyResult<SuiteFigures> {
    let e = &engine.inner;
    let seeds = seeds_or_suite(engine, seeds);
    let records = over_seeds(py, &seeds, threads, progress, &|seed| Ok(e.episode(seed)?))?;
    let r = mate_eval::report::aggregate(&e.scenario.name, &e.sweep, &records);
    let tables = markdown(r.tables());
    let json = serde_json::to_string(&r).map_err(runtime_error)?;
    Ok((json, tables))
}

/// The closed-loop suite of `engine`'s family on `seeds`: every planner driving every n_com
/// of the sweep, as `coordinator eval --closed-loop OTHERS` (with `--route-rule off` where
/// `route` is False) writes result.json, and its tables.
#[pyfunction]
#[pyo3(signature = (engine, seeds = None, *, others = "reactive", route = true, threads = None, progress = None))]
pub(crate) fn drive_suite(
    py: Python<'_>,
    engine: &PyEngine,
    seeds: Option<Vec<u64>>,
    others: &str,
    route: bool,
    threads: Option<usize>,
    progress: Option<&Bound<'_, PyAny>>,
) -> PyResult<SuiteFigures> {
    let e = &engine.inner;
    let rules = DriveRules {
        others: others.parse::<Others>().map_err(value_error)?,
        route: if route {
            RouteRule::Prefer
        } else {
            RouteRule::Off
        },
    };
    let seeds = seeds_or_suite(engine, seeds);
    // Frames shared among the drivers, as `coordinator eval` does by default.
    let drive_seed = |seed: u64| DriveEpisode::drive(e, seed, rules, true, &|| false);
    let records = over_seeds(py, &seeds, threads, progress, &drive_seed)?;
    let r = FamilyDrive::of(&e.scenario.name, rules, &e.sweep, &records);
    let json = serde_json::to_string(&r).map_err(runtime_error)?;
    Ok((json, markdown(r.tables())))
}

fn markdown<const N: usize>(
    tables: [(&str, mate_eval::report::Table); N],
) -> BTreeMap<String, String> {
    tables
        .into_iter()
        .map(|(name, t)| (name.to_string(), t.markdown()))
        .collect()
}

/// The closed-loop figures of drivers' outcomes (JSON: one list of `mate_sim::drive::Outcome`
/// per episode, as `Drive.outcomes_json` gives them), as a row of the drive table: its
/// summary, the 95 % interval of the mean score and the collisions by class, as JSON.
#[pyfunction]
pub(crate) fn summarize_json(episodes: &str) -> PyResult<String> {
    let episodes: Vec<Vec<Outcome>> =
        serde_json::from_str(episodes).map_err(|e| value_error(format!("outcomes: {e}")))?;
    let by_ref: Vec<Vec<&Outcome>> = episodes.iter().map(|os| os.iter().collect()).collect();
    serde_json::to_string(&DriveFigures::of(&by_ref)).map_err(runtime_error)
}
