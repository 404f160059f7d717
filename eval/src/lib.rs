//! `mate-eval`: what `coordinator eval` and `coordinator explain` run. Every family's suite
//! over its n_com sweep, every planner ([`planner`]) on the same instances ([`engine`]), one
//! [`record`] per episode, resumable ([`store`]), tabulated ([`report`]) and drawn ([`plot`],
//! one instance of each family chosen by [`picture`]); `coordinator explain` ([`explain`])
//! reads one instance's decisions off the same engine. The exchange's rules are
//! `mate_exchange`'s, called here as the vehicles call them.
//!
//! # Layout
//! - [`engine`] (its stages: [`exchange`], fusion, scoring) and [`reference`], the in-process
//!   reference run the engine is checked against (and `coordinator run --in-process`).
//! - [`cache`]: every episode's replies and collision truth, replayed by runs that change only
//!   what comes after the exchange.
//! - The comparisons: [`closed_loop`] (with [`drive`] and [`paths`]), [`sweep`] (conditions),
//!   [`encodings`], [`liars`]; `recording` (feature `record`).
//! - Output: [`record`], [`store`], [`report`], [`plot`], [`picture`], [`explain`]; [`rate_plot`]
//!   draws `coordinator bench-clock`'s figure.

pub mod bootstrap;
pub mod cache;
pub mod closed_loop;
pub mod drive;
pub mod encodings;
pub mod engine;
pub mod error;
pub mod exchange;
pub mod explain;
pub mod liars;
pub mod paths;
pub mod picture;
pub mod planner;
pub mod plot;
pub mod rate_plot;
pub mod record;
#[cfg(feature = "record")]
pub mod recording;
pub mod reference;
pub mod report;
pub mod samples;
pub mod stepper;
pub mod store;
pub mod sweep;

pub use engine::Engine;
pub use error::{EvalError, Result};
pub use picture::Picture;
pub use planner::Planner;
pub use record::EpisodeRecord;

use error::{At, OnFile};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;
use std::time::Instant;

/// What one suite run did: every record of the suite in seed order, the [`Picture`] of the
/// first seed, and what the run itself spent.
pub struct SuiteRun {
    pub records: Vec<EpisodeRecord>,
    pub picture: Option<Picture>,
    pub seconds: report::SuiteSeconds,
}

/// Runs the episodes of `seeds` that `store` does not hold yet on `threads` threads, appending
/// each as it finishes. An episode `cache` holds is replayed from it; one it does not is run
/// and written to it. The first seed is always run in full, for its picture (recomputed if
/// that episode was already stored).
pub fn run_suite(
    engine: &Engine,
    seeds: &[u64],
    store: &mut store::Store,
    cache: Option<&cache::Cache>,
    threads: usize,
    stop: &Stop,
    progress: &mut dyn FnMut(&str),
) -> Result<SuiteRun> {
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
    if let Some(c) = cache {
        let held = todo
            .iter()
            .filter(|&&s| Some(s) != first && c.has(s))
            .count();
        if held > 0 {
            progress(&format!(
                "{name}: replaying {held} of them from the exchange cache in {}",
                c.dir().display()
            ));
        }
    }
    let started = Instant::now();
    let mut seconds = report::SuiteSeconds::default();
    let mut shown = None;
    let mut done = 0;
    let work = |seed: u64| -> Result<_> {
        if Some(seed) == first {
            let (r, p) = picture::episode_with_picture(engine, seed, stop)?;
            Ok((r, p, false))
        } else {
            cached_episode(engine, seed, cache, stop).map(|(r, c)| (r, None, c))
        }
    };
    in_parallel(&todo, threads, stop, &work, &mut |(
        record,
        pic,
        replayed,
    )| {
        if pic.is_some() {
            shown = pic;
        }
        let t = Instant::now();
        store.append(&record)?;
        seconds.store += t.elapsed().as_secs_f64();
        if replayed {
            seconds.replayed += 1;
        } else {
            seconds.computed += 1;
        }
        done += 1;
        let elapsed = started.elapsed().as_secs_f64();
        let eta = elapsed / done as f64 * (todo.len() - done) as f64;
        progress(&format!(
            "{name}: episode {done}/{} (seed {}, {} instances{}) {elapsed:.0} s, ~{eta:.0} s left",
            todo.len(),
            record.seed,
            record.instances.len(),
            if replayed { ", from the cache" } else { "" }
        ));
        Ok(())
    })
    .at(|| format!("{name}: episode"))?;
    seconds.wall = started.elapsed().as_secs_f64();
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
            .at(|| format!("{name}: picture of episode seed {seed}"))?;
    }
    Ok(SuiteRun {
        records: store.records(seeds)?,
        picture: shown,
        seconds,
    })
}

/// Runs `work` on every seed of `todo` on `threads` threads and hands each result to `done`
/// on this thread as it arrives. A seed whose work fails or is cut short by `stop` ends the
/// run: no later seed starts, and the error (naming the seed) is returned.
pub fn in_parallel<T: Send>(
    todo: &[u64],
    threads: usize,
    stop: &Stop,
    work: &(dyn Fn(u64) -> Result<T> + Sync),
    done: &mut dyn FnMut(T) -> Result<()>,
) -> Result<()> {
    let next = AtomicUsize::new(0);
    let (tx, rx) = mpsc::channel();
    std::thread::scope(|scope| -> Result<()> {
        for _ in 0..threads.max(1).min(todo.len().max(1)) {
            let tx = tx.clone();
            let next = &next;
            scope.spawn(move || {
                while let Some(&seed) = todo.get(next.fetch_add(1, Ordering::Relaxed)) {
                    let result = work(seed);
                    // Work cut short by a stop is not a result.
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
        for (seed, result) in rx {
            done(result.at(|| format!("seed {seed}"))?)?;
        }
        Ok(())
    })
}

/// Episode `seed`, replayed from `cache` when it holds it (true), else run and written to it.
/// An entry that cannot be read is deleted and the episode run instead.
fn cached_episode(
    engine: &Engine,
    seed: u64,
    cache: Option<&cache::Cache>,
    stop: &Stop,
) -> Result<(EpisodeRecord, bool)> {
    if let Some(mut entry) = cache.map(|c| c.reader(seed)).transpose()?.flatten() {
        // An entry that does not decode (a foreign or damaged file) is run again; any other
        // failure would fail the run as well.
        match engine.replay(seed, &mut entry, stop) {
            Ok(record) => return Ok((record, true)),
            Err(e @ EvalError::CacheEntry { .. }) => {
                tracing::warn!("{e}; running the episode instead");
                let _ = std::fs::remove_file(entry.path());
            }
            Err(e) => return Err(e),
        }
    }
    let mut writer = cache.map(|c| c.writer(seed)).transpose()?;
    let (mut written, mut write_error) = (0.0, None);
    let mut observe = |i: &engine::Instance<'_>| {
        if let Some(w) = writer.as_mut() {
            let t = Instant::now();
            if let Err(e) = w.add(i) {
                write_error = Some(e);
                return std::ops::ControlFlow::Break(());
            }
            written += t.elapsed().as_secs_f64();
        }
        if stop() {
            std::ops::ControlFlow::Break(())
        } else {
            std::ops::ControlFlow::Continue(())
        }
    };
    let mut record = engine.run(seed, &mut observe)?;
    if let Some(e) = write_error {
        return Err(e).at(|| "writing the exchange cache (--no-cache runs without it)".into());
    }
    if let Some(w) = writer.filter(|_| !stop()) {
        let t = Instant::now();
        w.finish(&record.confusion)?;
        written += t.elapsed().as_secs_f64();
    }
    record.seconds.cache += written;
    Ok((record, false))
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
    /// What forecasts: the network at `model`, the kinematic roll-out of the tracks, or both.
    pub forecaster: mate_agent::forecasters::ForecasterKind,
    /// Run only the first N seeds of each suite.
    pub episodes: Option<usize>,
    /// Another seed range than the suite's (tuning runs: keep them off the suite).
    pub first_seed: Option<u64>,
    pub threads: usize,
    /// What the `mate` planner plans with.
    pub planner: mate_planner::PlannerConfig,
    /// The reference oracles' cost ([`mate_sim::scoring::ORACLE_COST`] unless asked).
    pub oracle_cost: mate_planner::CostParams,
    /// Where the exchange cache lives (`DIR/<family>/cache/<digest>`); None runs without one.
    pub cache: Option<std::path::PathBuf>,
    /// `--set` overrides applied to every scenario file.
    pub sets: Vec<mate_scenario::Override>,
    /// Closed loop: drive the planners of one seed and n_com in shared frames until their
    /// choices part (`Engine::drive_all`); false drives each in an episode of its own (the
    /// same outcomes, for measuring what sharing saves).
    pub share_frames: bool,
}

/// Runs every family and writes `OUT/<family>/` (episodes.jsonl, result.json, the tables as
/// Markdown and CSV and the plots as PNG, [`plot`]). Once `stop` holds it returns
/// [`Interrupted`], every finished episode kept in its family's store.
pub fn evaluate(
    opts: &EvalOptions,
    stop: &Stop,
    progress: &mut dyn FnMut(&str),
) -> Result<Vec<report::FamilyResult>> {
    let model_hash = opts.forecaster_key()?;
    let mut results = Vec::new();
    for path in &opts.scenarios {
        let (sc, seeds, engine) = family_engine(opts, path)?;
        let dir = opts.out.join(&sc.name);
        let header = store_header(opts, path, &engine, &model_hash)?;
        let opened = Instant::now();
        let mut store = store::Store::open(&dir.join("episodes.jsonl"), &header)?;
        let opened = opened.elapsed().as_secs_f64();
        let cache = match &opts.cache {
            Some(root) => Some(open_cache(root, &sc, &engine, &model_hash, progress)?),
            None => None,
        };
        let run = run_suite(
            &engine,
            &seeds,
            &mut store,
            cache.as_ref(),
            opts.threads,
            stop,
            progress,
        )?;
        let mut result = report::aggregate(&sc.name, &engine.sweep, &run.records);
        result.payload.reply_encoding = engine.config().planner.reply_encoding;
        result.suite = run.seconds;
        result.suite.store += opened;
        let written = Instant::now();
        write_family(&dir, &result, run.picture.as_ref())?;
        progress(&format!(
            "{}: tables and plots written in {:.1} s",
            sc.name,
            written.elapsed().as_secs_f64()
        ));
        results.push(result);
    }
    Ok(results)
}

/// What the episodes of the family of `path` are computed with (the store refuses others).
fn store_header(
    opts: &EvalOptions,
    path: &std::path::Path,
    engine: &Engine,
    model_hash: &str,
) -> Result<store::Header> {
    let planner = &engine.config().planner;
    Ok(store::Header {
        format: store::FORMAT,
        family: engine.scenario.name.clone(),
        scenario_hash: store::hash_file(path)?,
        sets: opts.sets.iter().map(ToString::to_string).collect(),
        model_hash: model_hash.to_string(),
        sweep: engine.sweep.clone(),
        planners: engine.planners().to_vec(),
        rule: planner.rule,
        tolerance: planner.tolerance,
        cost: planner.cost,
        exclusion: planner.exclusion,
        oracle_cost: engine.oracle_cost(),
        pose_uncertainty: planner.pose_uncertainty,
        reply_encoding: planner.reply_encoding,
        closed_loop: None,
        drivers: Vec::new(),
        route_rule: None,
        drive_rules: None,
        reserving_rules: None,
    })
}

/// The family of scenario file `path` as `opts` evaluates it: the scenario, its seeds and
/// its engine.
fn family_engine(
    opts: &EvalOptions,
    path: &std::path::Path,
) -> Result<(mate_scenario::Scenario, Vec<u64>, Engine)> {
    let sc = mate_cli::load_with(path, &opts.sets)?;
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
        return Err(EvalError::Unsupported(format!(
            "--first-seed: seeds up to {last} reach the forecaster's training and validation \
             seeds (from {}); pick a range below it",
            mate_scenario::FIRST_TRAINING_SEED
        )));
    }
    let engine = opts.engine(&sc)?;
    Ok((sc, seeds, engine))
}

impl EvalOptions {
    /// The engine of `sc` with these options' forecaster, planner and oracle cost.
    pub fn engine(&self, sc: &mate_scenario::Scenario) -> Result<Engine> {
        scenario_engine(
            sc,
            self.forecaster,
            &self.model,
            self.planner,
            self.oracle_cost,
        )
    }

    /// What the stores and caches know the forecaster by: the network file's hash (for the
    /// network alone, as before the choice existed, so that their entries stay valid), or the
    /// kind with it and the kinematic roll-out's version (`mate_track::kinematic::VERSION`;
    /// none for version 1, whose entries were written before it existed).
    pub fn forecaster_key(&self) -> Result<String> {
        use mate_agent::forecasters::ForecasterKind;
        let version = match mate_track::kinematic::VERSION {
            1 => String::new(),
            v => format!("-v{v}"),
        };
        Ok(match self.forecaster {
            ForecasterKind::Network => store::hash_file(&self.model)?,
            ForecasterKind::Kinematic => format!("kinematic{version}"),
            ForecasterKind::Combined => {
                format!("combined{version}-{}", store::hash_file(&self.model)?)
            }
        })
    }
}

/// The engine of scenario `sc` over its own n_com sweep, forecasting with `forecaster` (the
/// network at `model` where it needs one).
pub fn scenario_engine(
    sc: &mate_scenario::Scenario,
    forecaster: mate_agent::forecasters::ForecasterKind,
    model: &std::path::Path,
    planner: mate_planner::PlannerConfig,
    oracle_cost: mate_planner::CostParams,
) -> Result<Engine> {
    let shape = mate_agent::forecasters::ForecastShape::of(sc);
    let model = mate_agent::forecasters::open(forecaster, model, shape)?;
    let sweep = sc.communication.n_com.clone();
    Ok(Engine::new(sc.clone(), sweep, model, planner, oracle_cost)?)
}

/// [`family_engine`] with its exchange cache, for comparisons that replay it
/// ([`liars`]).
fn engine_for(
    opts: &EvalOptions,
    path: &std::path::Path,
    progress: &mut dyn FnMut(&str),
) -> Result<(Engine, Vec<u64>, cache::Cache)> {
    let (sc, seeds, engine) = family_engine(opts, path)?;
    let root = opts.cache.as_ref().ok_or_else(|| {
        EvalError::Unsupported("the comparison replays the exchange cache: drop --no-cache".into())
    })?;
    let model_hash = opts.forecaster_key()?;
    let cache = open_cache(root, &sc, &engine, &model_hash, progress)?;
    Ok((engine, seeds, cache))
}

/// `root/<family>/cache/<digest of the key>`: this family's inputs have a directory of their own.
fn open_cache(
    root: &std::path::Path,
    sc: &mate_scenario::Scenario,
    engine: &Engine,
    model_hash: &str,
    progress: &mut dyn FnMut(&str),
) -> Result<cache::Cache> {
    let largest = engine.sweep.last().copied().unwrap_or(0);
    let key = cache::Key::new(
        sc,
        model_hash,
        largest,
        &engine.config().planner,
        engine.oracle_cost(),
    )?;
    let dir = root.join(&sc.name).join("cache").join(key.digest()?);
    let (cache, opened) = cache::Cache::open(&dir, &key)?;
    if let cache::Opened::Emptied(n) = opened {
        progress(&format!(
            "{}: the exchange cache in {} was of other inputs; {n} entries deleted",
            sc.name,
            cache.dir().display()
        ));
    }
    Ok(cache)
}

fn write_family(
    dir: &std::path::Path,
    r: &report::FamilyResult,
    picture: Option<&Picture>,
) -> Result<()> {
    let write = |name: &str, text: String| {
        let p = dir.join(name);
        std::fs::write(&p, text).on_file("writing", &p)
    };
    for (name, table) in r.tables() {
        write(&format!("{name}.md"), table.markdown())?;
        write(&format!("{name}.csv"), table.csv())?;
    }
    write("result.json", serde_json::to_string_pretty(r)?)?;
    plot::write_all(dir, r, picture)
}
