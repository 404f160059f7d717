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
    /// and mean IoU per future frame, as in the paper's table.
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
    },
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
        Command::BenchForecast {
            model,
            scenario,
            runs,
            python,
        } => bench_forecast(model, scenario, runs, python),
    }
}

fn bench_forecast(
    model: PathBuf,
    scenario: PathBuf,
    runs: usize,
    python: Option<PathBuf>,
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
    let mut times = Vec::with_capacity(runs);
    for _ in 0..runs.max(1) {
        let t = Instant::now();
        std::hint::black_box(forecaster.predict(&input)?);
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    times.sort_by(f64::total_cmp);
    let tract_ms = times[times.len() / 2];
    println!(
        "forecaster {} , one thread, {} runs, median latency",
        model.display(),
        times.len()
    );
    println!("{:<24}{:>10}", "engine", "ms");
    println!("{:<24}{:>10.2}", "tract (incl. softmax)", tract_ms);
    if let Some(python) = python {
        let out = std::process::Command::new(&python)
            .args([
                "models/ort_reference.py",
                "bench",
                "--runs",
                &runs.to_string(),
                "--model",
            ])
            .arg(&model)
            .output()
            .with_context(|| format!("running {} models/ort_reference.py", python.display()))?;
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
        println!("{:<24}{:>10.2}", "onnxruntime (logits)", ort_ms);
        println!("tract / onnxruntime = {:.2}", tract_ms / ort_ms);
    }
    Ok(())
}
