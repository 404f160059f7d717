//! `coordinator eval`: every family's suite over its n_com sweep, every planner ([`planner`])
//! on the same instances ([`engine`]), one [`record`] per episode, resumable ([`store`]),
//! tabulated ([`report`]) and drawn ([`plot`],
//! one instance of each family chosen by [`picture`]). `coordinator explain` ([`explain`])
//! reads one instance's decisions off the same engine.

pub mod engine;
pub mod explain;
pub mod picture;
pub mod planner;
pub mod plot;
pub mod record;
pub mod report;
pub mod store;

pub use engine::Engine;
pub use picture::Picture;
pub use planner::Planner;
pub use record::EpisodeRecord;

use anyhow::{Context, Result};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;
use std::time::Instant;

/// Runs the episodes of `seeds` that `store` does not hold yet on `threads` threads, appending
/// each as it finishes, and returns every record of the suite in seed order, with the
/// [`Picture`] of the first seed (recomputed if that episode was already stored).
pub fn run_suite(
    engine: &Engine,
    seeds: &[u64],
    store: &mut store::Store,
    threads: usize,
    stop: &Stop,
    progress: &mut dyn FnMut(&str),
) -> Result<(Vec<EpisodeRecord>, Option<Picture>)> {
    let first = seeds.first().copied();
    let todo: Vec<u64> = seeds.iter().copied().filter(|s| !store.has(*s)).collect();
    let name = engine.scenario.name.clone();
    if todo.len() < seeds.len() {
        progress(&format!(
            "{name}: {} of {} episodes already in {}, running {}",
            seeds.len() - todo.len(),
            seeds.len(),
            store.path().display(),
            todo.len()
        ));
    }
    let started = Instant::now();
    let next = AtomicUsize::new(0);
    let mut shown = None;
    let (tx, rx) = mpsc::channel();
    std::thread::scope(|scope| -> Result<()> {
        for _ in 0..threads.max(1).min(todo.len().max(1)) {
            let tx = tx.clone();
            let (next, todo) = (&next, &todo);
            scope.spawn(move || {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&seed) = todo.get(i) else { break };
                    let result = if Some(seed) == first {
                        picture::episode_with_picture(engine, seed, stop)
                    } else {
                        let mut until_stopped = |_: &engine::Instance<'_>| {
                            if stop() {
                                std::ops::ControlFlow::Break(())
                            } else {
                                std::ops::ControlFlow::Continue(())
                            }
                        };
                        engine.run(seed, &mut until_stopped).map(|r| (r, None))
                    };
                    // An episode cut short by a stop is not a record.
                    if stop() {
                        break;
                    }
                    let failed = result.is_err();
                    if tx.send((seed, result)).is_err() || failed {
                        break;
                    }
                }
            });
        }
        drop(tx);
        let mut done = 0;
        for (seed, result) in rx {
            let (record, pic) = result.with_context(|| format!("{name}: episode seed {seed}"))?;
            if pic.is_some() {
                shown = pic;
            }
            store.append(&record)?;
            done += 1;
            let elapsed = started.elapsed().as_secs_f64();
            let eta = elapsed / done as f64 * (todo.len() - done) as f64;
            progress(&format!(
                "{name}: episode {done}/{} (seed {seed}, {} instances) {elapsed:.0} s, ~{eta:.0} s left",
                todo.len(),
                record.instances.len()
            ));
        }
        Ok(())
    })?;
    if stop() {
        return Err(Interrupted {
            family: name,
            kept: seeds.iter().filter(|s| store.has(**s)).count(),
            of: seeds.len(),
            store: store.path().to_owned(),
        }
        .into());
    }
    if let Some(seed) = first.filter(|s| !todo.contains(s)) {
        shown = picture::picture(engine, seed)
            .with_context(|| format!("{name}: picture of episode seed {seed}"))?;
    }
    Ok((store.records(seeds)?, shown))
}

/// Polled by the evaluation's threads; once it holds, no episode is started or stored.
pub type Stop = dyn Fn() -> bool + Sync;

/// The evaluation stopped on request, keeping every finished episode in its store.
#[derive(Debug, thiserror::Error)]
#[error(
    "interrupted: {family} keeps {kept} of its {of} episodes in {}; the same command resumes from there",
    store.display()
)]
pub struct Interrupted {
    pub family: String,
    pub kept: usize,
    pub of: usize,
    pub store: std::path::PathBuf,
}

/// What `coordinator eval` was asked to do.
#[derive(Clone, Debug)]
pub struct EvalOptions {
    /// Scenario files, one per family.
    pub scenarios: Vec<std::path::PathBuf>,
    pub out: std::path::PathBuf,
    pub model: std::path::PathBuf,
    /// Run only the first N seeds of each suite.
    pub episodes: Option<usize>,
    /// Another seed range than the suite's (tuning runs: keep them off the suite).
    pub first_seed: Option<u64>,
    pub threads: usize,
    /// What the `mate` planner plans with.
    pub planner: mate_planner::PlannerConfig,
    /// The reference oracles' cost ([`mate_sim::scoring::ORACLE_COST`] unless asked).
    pub oracle_cost: mate_planner::CostParams,
}

/// Runs every family and writes `OUT/<family>/` (episodes.jsonl, result.json, the tables as
/// Markdown and CSV and the plots as PNG, [`plot`]). Once `stop` holds it returns
/// [`Interrupted`], every finished episode kept in its family's store.
pub fn evaluate(
    opts: &EvalOptions,
    stop: &Stop,
    progress: &mut dyn FnMut(&str),
) -> Result<Vec<report::FamilyResult>> {
    let model_hash = store::hash_file(&opts.model)?;
    let mut results = Vec::new();
    for path in &opts.scenarios {
        let sc = mate_scenario::Scenario::load(path)?;
        let mut suite = sc.suite;
        if let Some(first) = opts.first_seed {
            suite.first_seed = first;
        }
        let mut seeds = suite.seeds();
        if let Some(n) = opts.episodes {
            seeds.truncate(n);
        }
        // The file's own suite was checked when it loaded; an override must not reach the
        // seeds the forecaster was trained or validated on either.
        if let Some(&last) = seeds.last()
            && last >= mate_scenario::FIRST_TRAINING_SEED
        {
            anyhow::bail!(
                "--first-seed: seeds up to {last} reach the forecaster's training and validation \
                 seeds (from {}); pick a range below it",
                mate_scenario::FIRST_TRAINING_SEED
            );
        }
        let grid = sc.sensors.raster.grid();
        let model = std::sync::Arc::new(mate_agent::Forecaster::load(
            &opts.model,
            grid,
            sc.timing.t_past,
            sc.timing.t_future,
        )?);
        let sweep = sc.communication.n_com.clone();
        let engine = Engine::new(sc.clone(), sweep, model, opts.planner, opts.oracle_cost)?;
        let dir = opts.out.join(&sc.name);
        let header = store::Header {
            format: store::FORMAT,
            family: sc.name.clone(),
            scenario_hash: store::hash_file(path)?,
            model_hash: model_hash.clone(),
            sweep: engine.sweep.clone(),
            planners: engine.planners().to_vec(),
            rule: engine.config().planner.rule,
            tolerance: engine.config().planner.tolerance,
            cost: engine.config().planner.cost,
            exclusion: engine.config().planner.exclusion,
            oracle_cost: engine.oracle_cost(),
        };
        let mut store = store::Store::open(&dir.join("episodes.jsonl"), &header)?;
        let (records, picture) =
            run_suite(&engine, &seeds, &mut store, opts.threads, stop, progress)?;
        let result = report::aggregate(&sc.name, &engine.sweep, &records);
        write_family(&dir, &result, picture.as_ref())?;
        results.push(result);
    }
    Ok(results)
}

fn write_family(
    dir: &std::path::Path,
    r: &report::FamilyResult,
    picture: Option<&Picture>,
) -> Result<()> {
    let write = |name: &str, text: String| {
        let p = dir.join(name);
        std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))
    };
    for (name, table) in [
        ("collisions", r.collision_table()),
        ("ablations", r.ablation_table()),
        ("headroom", r.headroom_table()),
        ("partners", r.partner_table()),
        ("egos", r.ego_table()),
        ("forecast", r.forecast_table()),
        ("bandwidth", r.bandwidth_table()),
        ("timing", r.timing_table()),
    ] {
        write(&format!("{name}.md"), table.markdown())?;
        write(&format!("{name}.csv"), table.csv())?;
    }
    write("result.json", serde_json::to_string_pretty(r)?)?;
    plot::write_all(dir, r, picture)
}
