//! `coordinator export`: forecaster training samples from closed-loop episodes
//! (`mate_eval::samples`), where `sim-server export` cuts them from the ground truth.

use anyhow::{Context, Result, bail};
use mate_cli::{EpisodeArgs, ModelArgs, PlannerArgs, SampleArgs, ScenariosArg};
use mate_eval::drive::{DriveRules, Driver};
use mate_sim::export::ExportOptions;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Debug, clap::Args)]
pub struct ExportArgs {
    /// Give several to mix families in one directory (they must share raster and T⁻/T⁺).
    #[command(flatten)]
    scenarios: ScenariosArg,
    /// Output directory: X.npy, Y.npy and meta.json as `sim-server export` writes them, with
    /// meta.json's `episodes_from` saying who drove.
    #[arg(long)]
    out: PathBuf,
    /// What the other vehicles do, as `coordinator eval --closed-loop OTHERS`: `non-reactive`,
    /// `reactive` or `reserving`.
    #[arg(long, value_name = "OTHERS")]
    closed_loop: mate_sim::drive::Others,
    /// The planner whose drivers drive: mate, paper-eq6, ego-only, perfect-forecast,
    /// keep-speed or oracle.
    #[arg(long, default_value = "mate", value_parser = parse_driver)]
    driver: Driver,
    /// Communicating vehicles, the drivers among them; default: each file's largest n_com.
    #[arg(long, value_parser = mate_cli::parse_positive)]
    n_com: Option<usize>,
    /// Whether the drivers take their near ties toward their routes (`prefer`, as the
    /// evaluation does) or not (`off`).
    #[arg(long, value_name = "RULE", default_value_t = mate_exchange::choice::RouteRule::Prefer)]
    route_rule: mate_exchange::choice::RouteRule,
    #[command(flatten)]
    model: ModelArgs,
    /// What the drivers' planner forecasts with (as `coordinator eval --forecaster`).
    #[arg(long, value_enum, default_value_t)]
    forecaster: mate_agent::forecasters::ForecasterKind,
    /// Episodes driven at once.
    #[arg(long, default_value_t = 2, value_parser = mate_cli::parse_positive)]
    threads: usize,
    #[command(flatten, next_help_heading = "Samples")]
    samples: SampleArgs,
    #[command(
        flatten,
        next_help_heading = "Episodes (per scenario: --episodes is required, --seed defaults to 0; use training seeds, not a suite's)"
    )]
    episodes: EpisodeArgs,
    #[command(flatten, next_help_heading = "The `mate` planner")]
    planner: PlannerArgs,
}

fn parse_driver(name: &str) -> Result<Driver, String> {
    Driver::named(name).ok_or_else(|| {
        let known: Vec<&str> = Driver::ALL.iter().map(|d| d.name()).collect();
        format!("one of {}", known.join(", "))
    })
}

pub fn export_cmd(a: ExportArgs) -> Result<()> {
    let Some(episodes) = a.episodes.episodes else {
        bail!("--episodes: expected the number of episodes per scenario");
    };
    if a.forecaster.uses_network() && !a.model.model.exists() {
        bail!("--model {}: no such file", a.model.model.display());
    }
    let files = a
        .scenarios
        .files()
        .context("reading the scenario directories")?;
    let opts = mate_eval::EvalOptions {
        scenarios: files.clone(),
        out: a.out.clone(),
        model: a.model.model.clone(),
        forecaster: a.forecaster,
        episodes: None,
        first_seed: None,
        threads: a.threads,
        planner: a.planner.config(),
        oracle_cost: mate_sim::scoring::ORACLE_COST,
        cache: None,
        sets: a.scenarios.sets.clone(),
        share_frames: true,
    };
    let mut scenarios = Vec::new();
    let mut engines = Vec::new();
    for path in &files {
        let sc = mate_cli::load_with(path, &a.scenarios.sets)?;
        engines.push(opts.engine(&sc)?);
        scenarios.push((path.display().to_string(), sc));
    }
    let samples = ExportOptions {
        episodes,
        seed: a.episodes.seed.unwrap_or(0),
        stride: a.samples.stride,
        max_per_episode: a.samples.max_per_episode,
        include_arrived: a.samples.include_arrived,
        include_static: a.samples.include_static,
        prior: a.samples.prior,
        ..ExportOptions::default()
    };
    let forecaster = opts.forecaster_key()?;
    let drive = mate_eval::samples::Drive {
        engines: &engines,
        forecaster: &forecaster,
        driver: a.driver,
        rules: DriveRules {
            others: a.closed_loop,
            route: a.route_rule,
        },
        n_com: a.n_com,
        threads: a.threads,
    };
    let started = Instant::now();
    let summary = mate_eval::samples::export(
        &scenarios,
        drive,
        &samples,
        &a.out,
        &mate_cli::interrupt::requested,
        &mut |line| eprintln!("{line}"),
    )?;
    eprintln!(
        "wrote {} samples of episodes driven by {} to {} in {:.1} s{}",
        summary.samples,
        a.driver,
        a.out.display(),
        started.elapsed().as_secs_f64(),
        if summary.interrupted {
            " (interrupted: the episodes that finished; meta.json says so)"
        } else {
            ""
        }
    );
    Ok(())
}
