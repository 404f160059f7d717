//! `agent`: one MATE vehicle. Subcommands parse arguments and call the library.

use anyhow::Result;
use clap::{Parser, Subcommand};
use mate_agent::forecasters::{self, ForecastShape, ForecasterKind};
use mate_agent::node::{self, NodeConfig};
use mate_agent::routing::{Routing, SpatialRouting};
use mate_agent::vehicle::{Vehicle, VehicleConfig};
use mate_cli::{ModelArgs, NetArgs, PlannerArgs, ScenarioArg};
use mate_planner::{DictionarySet, DictionarySetParams};
use mate_scenario::Scenario;
use std::sync::Arc;
use std::time::Duration;

#[derive(Debug, Parser)]
#[command(
    name = "agent",
    version,
    about = "A MATE vehicle: forecaster, costmap and entropy map, trajectory exchange"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// One agent of a distributed run (normally started by `coordinator run`): receives its
    /// observations, forecasts, answers peers in radio range, queries them, fuses, sends its
    /// ranking; prints one JSON report line on stdout when the sim-server ends the run.
    Run(Box<RunArgs>),
    /// Score the forecaster (Rust inference path) on held-out episodes: mean class accuracy
    /// and mean IoU per future frame, as in the paper's table, then recall and IoU per class.
    /// Default episodes: 20 from seed 0; keep them outside the training and validation seeds of
    /// models/forecaster.json (training uses ≥ 900000).
    #[cfg(feature = "sim")]
    EvalForecast(EvalForecastArgs),
    /// Score the tracker of the kinematic forecaster and the prior against the truth on the
    /// samples `eval-forecast` scores: missed, duplicate and false tracks, velocity and
    /// yaw-rate error, its cost per agent-frame (agent/src/eval/tracking.rs). Default
    /// episodes: 20 from seed 0.
    #[cfg(feature = "sim")]
    EvalTracker(EvalTrackerArgs),
    /// Median single-thread latency of the forecaster in tract and in onnxruntime (through
    /// models/ort_reference.py), on the same input (the scenario's first sample), in one run.
    #[cfg(feature = "sim")]
    BenchForecast(BenchForecastArgs),
}

#[derive(Debug, clap::Args)]
struct RunArgs {
    /// Scenario file of the run (grid, T⁻, frame period, radio range).
    #[command(flatten)]
    scenario: ScenarioArg,
    /// Communicating slot of this agent: 0 is the first of the communicating order.
    #[arg(long)]
    id: u32,
    /// Run name, the `<run>` in every key (`mate/<run>/agent/<id>/…`).
    #[arg(long)]
    run: String,
    #[command(
        flatten,
        next_help_heading = "A flooding peer (coordinator bench-flood)"
    )]
    flood: mate_cli::FloodArgs,
    #[command(flatten, next_help_heading = "A slow agent (coordinator run --clock)")]
    stall: mate_cli::StallArgs,
    #[command(flatten)]
    model: ModelArgs,
    /// What this agent plans with: the network (--model), the kinematic roll-out of its own
    /// lidar tracks, or the two combined (agent/src/forecasters.rs).
    #[arg(long, value_enum, default_value_t)]
    forecaster: ForecasterKind,
    /// How long this agent waits for its peers' replies, ms.
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..))]
    query_deadline_ms: u64,
    #[command(flatten, next_help_heading = "Planner")]
    planner: PlannerArgs,
    #[command(flatten, next_help_heading = "Zenoh")]
    net: NetArgs,
    /// The run's number of liars (mate_exchange::lie): this agent lies in the episodes whose
    /// seed draws its slot among them; it still plans honestly.
    #[arg(long, default_value_t = 0, requires = "lie")]
    liars: usize,
    /// What the liars send: free | random | inverted | replay.
    #[arg(long, requires = "liars")]
    lie: Option<mate_exchange::lie::LieMode>,
}

#[cfg(feature = "sim")]
#[derive(Debug, clap::Args)]
struct EvalForecastArgs {
    /// Scenario family to generate episodes from.
    #[command(flatten)]
    scenario: ScenarioArg,
    #[command(flatten)]
    model: ModelArgs,
    /// Also write {"accuracy": [...], "miou": [...], "accuracy_avg", "miou_avg"} here.
    #[arg(long)]
    json: Option<std::path::PathBuf>,
    /// Whose views to score: static agents (a roadside unit) answer peers like any vehicle.
    #[arg(long, value_enum, default_value_t)]
    views: mate_agent::eval::Views,
    /// What forecasts: the model, or a reference made from the ground truth, scored on the
    /// same samples to show what limits the model (no --model needed).
    #[arg(long, value_enum, default_value_t)]
    predictor: mate_agent::eval::Predictor,
    /// Score only frames K and later (the first with a full history is T⁻ − 1): models of
    /// different timing.t_past then score the same samples.
    #[arg(long, value_name = "K", default_value_t = 0)]
    from_frame: usize,
    #[command(flatten, next_help_heading = "Episodes (default: 20 from seed 0)")]
    episodes: mate_cli::EpisodeArgs,
}

#[cfg(feature = "sim")]
#[derive(Debug, clap::Args)]
struct EvalTrackerArgs {
    /// Scenario family to generate episodes from.
    #[command(flatten)]
    scenario: ScenarioArg,
    /// Also write the figures as JSON here.
    #[arg(long)]
    json: Option<std::path::PathBuf>,
    #[command(flatten, next_help_heading = "Episodes (default: 20 from seed 0)")]
    episodes: mate_cli::EpisodeArgs,
}

#[cfg(feature = "sim")]
#[derive(Debug, clap::Args)]
struct BenchForecastArgs {
    /// Scenario file (YAML) whose first sample is the input.
    #[arg(value_name = "SCENARIO", default_value = "scenarios/crisscross.yaml")]
    scenario: std::path::PathBuf,
    /// Replace one field of the scenario, e.g. `--set timing.t_past=8` for a model of a
    /// longer history (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<mate_scenario::Override>,
    #[command(flatten)]
    model: ModelArgs,
    #[arg(long, default_value_t = 200, value_parser = mate_cli::parse_positive)]
    runs: usize,
    /// Python with numpy and onnxruntime (models/requirements-ort.txt); skip onnxruntime
    /// when not given.
    #[arg(long)]
    python: Option<std::path::PathBuf>,
    /// Also print tract's time per node of the optimised plan (one more pass of `--runs` runs).
    #[arg(long)]
    profile: bool,
    /// Also time the logits per sample at each of these batch sizes, e.g. `1,4,8,16`
    /// (onnxruntime's side needs the `onnx` package, models/requirements-ort.txt).
    #[arg(long, value_delimiter = ',', value_parser = mate_cli::parse_positive)]
    batches: Vec<usize>,
}

fn main() {
    let cli = Cli::parse();
    if let Err(e) = mate_cli::interrupt::install()
        .map_err(anyhow::Error::msg)
        .and_then(|()| run(cli))
    {
        eprintln!("error: {e:#}");
        std::process::exit(mate_cli::interrupt::exit_status().unwrap_or(1));
    }
    if let Some(status) = mate_cli::interrupt::exit_status() {
        std::process::exit(status);
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Run(a) => run_agent(*a),
        #[cfg(feature = "sim")]
        Command::EvalForecast(a) => eval_forecast(a),
        #[cfg(feature = "sim")]
        Command::EvalTracker(a) => eval_tracker(a),
        #[cfg(feature = "sim")]
        Command::BenchForecast(a) => {
            let sc = mate_cli::load_with(&a.scenario, &a.sets)?;
            let opts = mate_agent::bench::BenchOptions {
                model: a.model.model,
                runs: a.runs,
                python: a.python,
                profile: a.profile,
                batches: a.batches,
                stop: mate_cli::interrupt::requested,
            };
            let report = mate_agent::bench::run(&sc, &opts)?;
            print!("{}", mate_agent::bench::table(&report));
            Ok(())
        }
    }
}

#[cfg(feature = "sim")]
fn eval_forecast(a: EvalForecastArgs) -> Result<()> {
    use mate_agent::eval;
    let sc = a.scenario.load()?;
    let (episodes, seed) = (
        a.episodes.episodes.unwrap_or(20),
        a.episodes.seed.unwrap_or(0),
    );
    let stop = mate_cli::interrupt::requested;
    let result = eval::evaluate(
        &a.model.model,
        &sc,
        (episodes, seed),
        eval::Scoring {
            views: a.views,
            predictor: a.predictor,
            from_frame: a.from_frame,
        },
        &stop,
        &mut |line| eprintln!("{line}"),
    )?;
    if result.samples == 0 && !result.interrupted {
        anyhow::bail!(
            "{}: no sample to score in seeds {}..={}: no {} view has a full history and future \
             from frame {} (check --views and --from-frame)",
            a.scenario.scenario.display(),
            result.seeds[0],
            result.seeds[1],
            clap::ValueEnum::to_possible_value(&a.views)
                .map_or_else(String::new, |v| v.get_name().to_string()),
            a.from_frame.max(sc.timing.t_past - 1)
        );
    }
    if result.interrupted {
        eprintln!(
            "interrupted: the table covers the {} episodes that finished",
            result.episodes
        );
    }
    print!("{}", eval::table(&result));
    if let Some(path) = a.json {
        let text = serde_json::to_string_pretty(&result)?;
        std::fs::write(&path, text)
            .map_err(|e| anyhow::anyhow!("writing {}: {e}", path.display()))?;
    }
    Ok(())
}

#[cfg(feature = "sim")]
fn eval_tracker(a: EvalTrackerArgs) -> Result<()> {
    use mate_agent::eval::tracking;
    let sc = a.scenario.load()?;
    let (episodes, seed) = (
        a.episodes.episodes.unwrap_or(20),
        a.episodes.seed.unwrap_or(0),
    );
    let report = tracking::evaluate(
        &sc,
        (episodes, seed),
        &mate_cli::interrupt::requested,
        &mut |line| eprintln!("{line}"),
    )?;
    print!("{}", tracking::table(&report));
    if let Some(path) = a.json {
        let text = serde_json::to_string_pretty(&report)?;
        std::fs::write(&path, text)
            .map_err(|e| anyhow::anyhow!("writing {}: {e}", path.display()))?;
    }
    Ok(())
}

fn run_agent(a: RunArgs) -> Result<()> {
    mate_cli::init_logging();
    let sc = a.scenario.load()?;
    let cfg = VehicleConfig::from_scenario(&sc, a.planner.config());
    let shape = ForecastShape::of(&sc);
    let forecaster = forecasters::open(a.forecaster, &a.model.model, shape)?;
    // One inference before joining, so the first planning frame does not pay for tract's
    // first-run allocations with every agent at once.
    forecaster.predict(&vec![
        0.0;
        mate_wire::history::input_channels(shape.t_past)
            * shape.grid.cells()
    ])?;
    let set = Arc::new(DictionarySet::new(DictionarySetParams::default())?);
    let d = set.for_speed(0.0);
    // Under link conditions the ego plans with what arrived by the scenario's deadline, as a
    // vehicle that must plan on time; the flag stays the limit of an ideal link.
    let mut query_deadline = Duration::from_millis(a.query_deadline_ms);
    if !cfg.link.is_ideal() {
        query_deadline = query_deadline.min(Duration::from_secs_f64(cfg.link.deadline_ms / 1e3));
    }
    let node_cfg = NodeConfig {
        run: a.run,
        net: a.net.settings(),
        query_deadline,
        cells: cfg.grid.cells(),
        reply_values: d.candidates() * d.waypoints_per_candidate(),
        scenario: sc.digest(),
        query_limit: !a.flood.no_query_limit,
        flood: a.flood.copies(a.id),
        stall: a.stall.of(a.id),
    };
    let routing = routing(&a.net, &sc)?;
    let mut vehicle = Vehicle::new(a.id, cfg, set, forecaster)?;
    let lies = a.lie.map(|mode| mate_exchange::lie::Lies {
        liars: a.liars,
        mode,
    });
    vehicle.set_lies(lies, mate_exchange::lie::Lies::pool(&sc));
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let report = rt.block_on(node::run_routed(
        node_cfg,
        routing,
        vehicle,
        mate_cli::interrupt::wait(),
    ))?;
    println!("{}", serde_json::to_string(&report)?);
    Ok(())
}

/// `--routing` and `--routing-cell-m` against the scenario.
fn routing(net: &NetArgs, sc: &Scenario) -> Result<Routing> {
    Ok(match net.routing.unwrap_or_default() {
        mate_cli::Routing::Flat => Routing::Flat,
        mate_cli::Routing::Spatial => Routing::Spatial(
            SpatialRouting::from_scenario(sc, net.routing_cell_m)
                .map_err(|e| anyhow::anyhow!("--routing-cell-m: {e}"))?,
        ),
    })
}
