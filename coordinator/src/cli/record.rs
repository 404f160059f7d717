//! Rerun recordings (`--record`, `coordinator recording`), behind the cargo feature `record`;
//! a default build refuses them and says how to build one that records.

use anyhow::Result;
use mate_coordinator::run::RunOptions;
#[cfg(feature = "record")]
use mate_eval as eval;
use mate_eval::EvalOptions;
use std::path::Path;

/// Why `--record` and `recording` fail in a default build.
#[cfg(not(feature = "record"))]
pub(super) const WITHOUT_RECORD: &str = "this coordinator was built without recordings: build it with \
     `cargo build --release -p mate-coordinator --features record` (docs/record.md)";

/// `run --record DIR`: the run's episodes again, in process, recorded.
#[cfg(feature = "record")]
pub(super) fn record_run(opts: &RunOptions, dir: &Path) -> Result<()> {
    // The recording shows the largest n_com only; fusing the others too would cost time.
    let mut sc = opts.scenario.clone();
    sc.communication.n_com = opts.sweep.iter().copied().max().into_iter().collect();
    let engine = eval::scenario_engine(
        &sc,
        opts.forecaster,
        &opts.model,
        opts.vehicle.planner,
        mate_sim::scoring::ORACLE_COST,
    )?;
    let seeds: Vec<u64> = (opts.seed..opts.seed + opts.episodes as u64).collect();
    eval::recording::record_seeds(&engine, &seeds, dir, &mut |l| eprintln!("{l}"))?;
    Ok(())
}

#[cfg(not(feature = "record"))]
pub(super) fn record_run(_: &RunOptions, _: &Path) -> Result<()> {
    anyhow::bail!("--record: {WITHOUT_RECORD}")
}

#[cfg(feature = "record")]
pub fn recording_cmd(file: &Path) -> Result<()> {
    let c = eval::recording::read_recording(file)?;
    println!(
        "{}: {:.2} MB, {} frames on {}",
        file.display(),
        c.bytes as f64 / 1e6,
        c.times,
        eval::recording::TIMELINE
    );
    for (entity, rows) in &c.entities {
        println!("{rows:>6}  {entity}");
    }
    Ok(())
}

#[cfg(not(feature = "record"))]
pub fn recording_cmd(_: &Path) -> Result<()> {
    anyhow::bail!("{WITHOUT_RECORD}")
}

/// `eval --record SEEDS`: those seeds of every family, recorded instead of evaluated.
#[cfg(feature = "record")]
pub(super) fn record_seeds(
    opts: &EvalOptions,
    seeds: &[u64],
    progress: &mut dyn FnMut(&str),
) -> Result<()> {
    eval::recording::record_families(opts, seeds, progress)?;
    Ok(())
}

#[cfg(not(feature = "record"))]
pub(super) fn record_seeds(_: &EvalOptions, _: &[u64], _: &mut dyn FnMut(&str)) -> Result<()> {
    anyhow::bail!("--record: {WITHOUT_RECORD}")
}
