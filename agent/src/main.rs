//! `agent`: one MATE vehicle. Subcommands parse arguments and call the library.

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use mate_agent::{Forecaster, eval};
use mate_sim::Scenario;
use mate_sim::export::{ExportOptions, visit_episode};
use mate_sim::{GroundTruth, Sensors};
use std::path::PathBuf;
use std::time::Instant;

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
    /// Score the forecaster (Rust inference path) on held-out episodes: mean class accuracy
    /// and mean IoU per future frame, as in the paper's table, then recall and IoU per class.
    EvalForecast {
        /// ONNX forecaster, e.g. models/forecaster.onnx.
        #[arg(long)]
        model: PathBuf,
        /// Scenario family to generate episodes from, e.g. scenarios/crisscross.yaml.
        #[arg(long)]
        scenario: PathBuf,
        /// Number of episodes; episode e uses seed S + e.
        #[arg(long, default_value_t = 20)]
        episodes: usize,
        /// First seed S. Keep it outside the training and validation seeds of
        /// models/forecaster.json (the default suite starts at 0; training uses ≥ 900000).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Also write {"accuracy": [...], "miou": [...], "accuracy_avg", "miou_avg"} here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// One agent of a distributed run (normally started by `coordinator run`): receives its
    /// observations, forecasts, answers peers in radio range, queries them, fuses, sends its
    /// ranking; prints one JSON report line on stdout when the sim-server ends the run.
    Run(RunArgs),
    /// Median single-thread latency of the forecaster in tract and in onnxruntime (through
    /// models/ort_reference.py), on the same input, in one run.
    BenchForecast {
        #[arg(long, default_value = "models/forecaster.onnx")]
        model: PathBuf,
        /// Scenario whose first sample is the input.
        #[arg(long, default_value = "scenarios/crisscross.yaml")]
        scenario: PathBuf,
        #[arg(long, default_value_t = 200)]
        runs: usize,
        /// Python with numpy and onnxruntime (models/requirements-ort.txt); skip onnxruntime
        /// when not given.
        #[arg(long)]
        python: Option<PathBuf>,
        /// Also print tract's time per node of the optimised plan (one more pass of `--runs` runs).
        #[arg(long)]
        profile: bool,
    },
}

#[derive(Debug, clap::Args)]
struct RunArgs {
    /// Scenario file of the run (grid, T⁻, frame period, radio range).
    #[arg(long)]
    scenario: PathBuf,
    /// Communicating slot of this agent: 0 is the first of the communicating order.
    #[arg(long)]
    id: u32,
    /// Run name, the `<run>` in every key (`mate/<run>/agent/<id>/…`).
    #[arg(long)]
    run: String,
    /// ONNX forecaster.
    #[arg(long, default_value = "models/forecaster.onnx")]
    model: PathBuf,
    /// How long this agent waits for its peers' replies, ms.
    #[arg(long, default_value_t = 1000)]
    query_deadline_ms: u64,
    /// Self-exclusion of the querying ego in peers' maps: off | footprint.
    #[arg(long, default_value = "footprint")]
    exclusion: String,
    #[command(flatten)]
    planner: mate_agent::args::PlannerArgs,
    #[command(flatten)]
    net: mate_wire::net::CommonArgs,
}

fn main() {
    if let Err(e) = run(Cli::parse()) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::EvalForecast {
            model,
            scenario,
            episodes,
            seed,
            json,
        } => {
            let sc = Scenario::load(&scenario)?;
            let result =
                eval::evaluate(&model, &sc, episodes, seed, &mut |line| eprintln!("{line}"))?;
            print!("{}", eval::table(&result));
            if let Some(path) = json {
                let text = serde_json::to_string_pretty(&result)?;
                std::fs::write(&path, text)
                    .with_context(|| format!("writing {}", path.display()))?;
            }
            Ok(())
        }
        Command::Run(args) => run_agent(args),
        Command::BenchForecast {
            model,
            scenario,
            runs,
            python,
            profile,
        } => bench_forecast(model, scenario, runs, python, profile),
    }
}

fn bench_forecast(
    model: PathBuf,
    scenario: PathBuf,
    runs: usize,
    python: Option<PathBuf>,
    profile: bool,
) -> Result<()> {
    let sc = Scenario::load(&scenario)?;
    let grid = sc.sensors.raster.grid();
    let forecaster = Forecaster::load(&model, grid, sc.timing.t_past, sc.timing.t_future)?;
    let gt = GroundTruth::generate(&sc, sc.seed)?;
    let mut input = Vec::new();
    visit_episode(
        &gt,
        &mut Sensors::new(&sc.sensors),
        &ExportOptions::default(),
        sc.seed,
        |s| {
            if input.is_empty() {
                input = s.input.to_vec();
            }
            Ok::<(), anyhow::Error>(())
        },
    )?;
    if input.is_empty() {
        bail!(
            "{}: seed {} has no sample to benchmark with",
            scenario.display(),
            sc.seed
        );
    }
    for _ in 0..10 {
        forecaster.predict(&input)?;
    }
    let median_ms = |f: &mut dyn FnMut() -> Result<()>| -> Result<f64> {
        let mut times = Vec::with_capacity(runs.max(1));
        for _ in 0..runs.max(1) {
            let t = Instant::now();
            f()?;
            times.push(t.elapsed().as_secs_f64() * 1e3);
        }
        times.sort_by(f64::total_cmp);
        Ok(times[times.len() / 2])
    };
    let logits_ms = median_ms(&mut || {
        std::hint::black_box(forecaster.logits(&input)?);
        Ok(())
    })?;
    let logits = forecaster.logits(&input)?;
    let softmax_ms = median_ms(&mut || {
        let mut v = logits.clone();
        mate_agent::forecaster::softmax_classes(&mut v, grid.cells());
        std::hint::black_box(v);
        Ok(())
    })?;
    let tract_ms = median_ms(&mut || {
        std::hint::black_box(forecaster.predict(&input)?);
        Ok(())
    })?;
    println!(
        "forecaster {} , one thread, {} runs, median latency",
        model.display(),
        runs.max(1)
    );
    println!("{:<28}{:>10}", "engine", "ms");
    println!("{:<28}{:>10.2}", "tract, logits", logits_ms);
    println!("{:<28}{:>10.2}", "softmax alone", softmax_ms);
    println!("{:<28}{:>10.2}", "tract + softmax (predict)", tract_ms);
    if let Some(python) = python {
        // onnxruntime gets the very same input, as raw little-endian f32.
        let input_path =
            std::env::temp_dir().join(format!("mate-bench-input-{}.f32", std::process::id()));
        let bytes: Vec<u8> = input.iter().flat_map(|v| v.to_le_bytes()).collect();
        std::fs::write(&input_path, bytes)
            .with_context(|| format!("writing {}", input_path.display()))?;
        let out = std::process::Command::new(&python)
            .args([
                "models/ort_reference.py",
                "bench",
                "--runs",
                &runs.to_string(),
                "--model",
            ])
            .arg(&model)
            .arg("--input")
            .arg(&input_path)
            .output()
            .with_context(|| format!("running {} models/ort_reference.py", python.display()))?;
        let _ = std::fs::remove_file(&input_path);
        if !out.status.success() {
            bail!(
                "onnxruntime bench failed: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        let report: serde_json::Value =
            serde_json::from_slice(&out.stdout).context("reading the onnxruntime bench's JSON")?;
        let ort_ms = report["median_ms"]
            .as_f64()
            .context("onnxruntime bench printed no median_ms")?;
        println!("{:<28}{:>10.2}", "onnxruntime, logits", ort_ms);
        if let Some(extended_ms) = report["median_ms_extended"].as_f64() {
            // onnxruntime without its NCHWc layout transform: im2col + GEMM, like tract.
            println!("{:<28}{:>10.2}", "onnxruntime, no NCHWc", extended_ms);
        }
        println!("tract / onnxruntime (logits) = {:.2}", logits_ms / ort_ms);
    }
    if profile {
        let nodes = forecaster.profile(&input, runs)?;
        let total: f64 = nodes.iter().map(|t| t.ms).sum();
        let shown: Vec<_> = nodes.iter().filter(|t| t.ms >= 0.005).collect();
        let width = shown.iter().map(|t| t.node.len()).max().unwrap_or(4) + 2;
        println!("\ntract per node, mean over {} runs", runs.max(1));
        println!(
            "{:<width$}{:<18}{:>8}{:>8}",
            "node", "operator", "ms", "share"
        );
        for t in shown {
            let share = 100.0 * t.ms / total.max(f64::MIN_POSITIVE);
            println!("{:<width$}{:<18}{:>8.3}{:>7.1}%", t.node, t.op, t.ms, share);
            if !t.info.is_empty() {
                println!("    {}", t.info);
            }
        }
        println!("{:<width$}{:<18}{:>8.3}", "total", "", total);
    }
    Ok(())
}

fn run_agent(a: RunArgs) -> Result<()> {
    use mate_agent::node::{self, NodeConfig};
    use mate_agent::vehicle::{Vehicle, VehicleConfig};
    use mate_planner::{DictionarySet, DictionarySetParams};
    use std::sync::Arc;
    mate_wire::net::init_logging();
    let sc = Scenario::load(&a.scenario)?;
    let exclusion = a.exclusion.parse().context("--exclusion")?;
    let mut cfg = VehicleConfig::from_scenario(&sc, exclusion, a.planner.fusion);
    a.planner.apply(&mut cfg);
    let forecaster = Forecaster::load(&a.model, cfg.grid, sc.timing.t_past, sc.timing.t_future)?;
    // One inference before joining, so the first planning frame does not pay for tract's
    // first-run allocations with every agent at once.
    forecaster.predict(&vec![0.0; forecaster.input_len()])?;
    let set = Arc::new(DictionarySet::new(DictionarySetParams::default())?);
    let d = set.for_speed(0.0);
    let node_cfg = NodeConfig {
        run: a.run,
        net: a.net,
        query_deadline: std::time::Duration::from_millis(a.query_deadline_ms),
        cells: cfg.grid.cells(),
        reply_values: d.candidates() * d.waypoints_per_candidate(),
        candidates: d.candidates(),
    };
    let vehicle = Vehicle::new(a.id, cfg, set, Arc::new(forecaster))?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let report = rt.block_on(node::run(node_cfg, vehicle, async {
        let _ = tokio::signal::ctrl_c().await;
    }))?;
    println!("{}", serde_json::to_string(&report)?);
    Ok(())
}
