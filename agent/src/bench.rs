//! `agent bench-forecast`: the forecaster's single-thread latency in tract and, through
//! `models/ort_reference.py`, in onnxruntime, on the same input in one run (medians); and per
//! sample at each batch size of `--batches`, the evaluation's question of whether batching the
//! vehicles of a frame pays.

use crate::forecaster::{ForecastShape, Forecaster, ForecasterError, NodeTime, softmax_classes};
use mate_scenario::Scenario;
use mate_sim::export::{ExportOptions, visit_episode};
use mate_sim::{GenerateError, GroundTruth, Sensors};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error(transparent)]
    Forecaster(#[from] ForecasterError),
    #[error(transparent)]
    Generate(#[from] GenerateError),
    #[error("{scenario}: seed {seed} has no sample to benchmark with")]
    NoSample { scenario: String, seed: u64 },
    #[error("onnxruntime bench: {0}")]
    Ort(String),
    #[error("interrupted; no figure kept")]
    Interrupted,
}

pub struct BenchOptions {
    pub model: PathBuf,
    pub runs: usize,
    /// Python with numpy and onnxruntime (models/requirements-ort.txt); None skips onnxruntime.
    pub python: Option<PathBuf>,
    /// Also time every node of tract's plan (one more pass of `runs`).
    pub profile: bool,
    /// Batch sizes to time per sample (empty: none).
    pub batches: Vec<usize>,
    /// Polled between runs; once it holds the bench ends with [`BenchError::Interrupted`].
    pub stop: fn() -> bool,
}

/// Median milliseconds of each engine, and tract's nodes when profiled.
pub struct BenchReport {
    pub model: PathBuf,
    pub runs: usize,
    pub logits_ms: f64,
    pub softmax_ms: f64,
    pub predict_ms: f64,
    pub ort_ms: Option<f64>,
    /// onnxruntime without its NCHWc layout transform (im2col + GEMM, like tract).
    pub ort_no_nchwc_ms: Option<f64>,
    pub nodes: Vec<NodeTime>,
    pub batches: Vec<BatchTime>,
}

/// Median milliseconds per sample of one batch size (logits only, as for batch 1 above).
pub struct BatchTime {
    pub batch: usize,
    pub tract_ms: f64,
    pub ort_ms: Option<f64>,
}

/// The first training sample of `sc`'s own seed: a realistic input.
pub fn sample_input(sc: &Scenario) -> Result<Vec<f32>, BenchError> {
    Ok(sample_inputs(sc, 1)?.remove(0))
}

/// The first `n` training samples of `sc`'s own seed (fewer if the episode has fewer).
pub fn sample_inputs(sc: &Scenario, n: usize) -> Result<Vec<Vec<f32>>, BenchError> {
    let gt = GroundTruth::generate(sc, sc.seed)?;
    let mut inputs = Vec::new();
    visit_episode(
        &gt,
        &mut Sensors::new(&sc.sensors),
        &ExportOptions::default(),
        sc.seed,
        |s| {
            if inputs.len() < n {
                inputs.push(s.input.to_vec());
            }
            Ok::<(), BenchError>(())
        },
    )?;
    if inputs.is_empty() {
        return Err(BenchError::NoSample {
            scenario: sc.name.clone(),
            seed: sc.seed,
        });
    }
    Ok(inputs)
}

pub fn run(sc: &Scenario, opts: &BenchOptions) -> Result<BenchReport, BenchError> {
    let forecaster = Forecaster::load(&opts.model, ForecastShape::of(sc))?;
    let input = sample_input(sc)?;
    let runs = opts.runs.max(1);
    for _ in 0..10 {
        forecaster.predict(&input)?;
    }
    let median_ms =
        |f: &mut dyn FnMut() -> Result<(), ForecasterError>| median_ms(runs, opts.stop, f);
    let logits_ms = median_ms(&mut || {
        std::hint::black_box(forecaster.logits(&input)?);
        Ok(())
    })?;
    let logits = forecaster.logits(&input)?;
    let softmax_ms = median_ms(&mut || {
        let mut v = logits.clone();
        softmax_classes(&mut v, sc.sensors.raster.grid().cells());
        std::hint::black_box(v);
        Ok(())
    })?;
    let predict_ms = median_ms(&mut || {
        std::hint::black_box(forecaster.predict(&input)?);
        Ok(())
    })?;
    if (opts.stop)() {
        return Err(BenchError::Interrupted);
    }
    let (ort_ms, ort_no_nchwc_ms) = match &opts.python {
        Some(python) => {
            let input = forecaster.network_input(&input)?;
            let (a, b) = onnxruntime_ms(python, &opts.model, &input, 1, runs)?;
            (Some(a), b)
        }
        None => (None, None),
    };
    let nodes = if opts.profile {
        forecaster.profile(&input, runs)?
    } else {
        Vec::new()
    };
    let batches = batch_times(sc, opts, runs)?;
    Ok(BenchReport {
        model: opts.model.clone(),
        runs,
        logits_ms,
        softmax_ms,
        predict_ms,
        ort_ms,
        ort_no_nchwc_ms,
        nodes,
        batches,
    })
}

/// Per-sample medians at each of `opts.batches`, on that many different samples; each batch
/// gets `runs / batch` runs (at least 10), so every size sees about as many samples.
fn batch_times(
    sc: &Scenario,
    opts: &BenchOptions,
    runs: usize,
) -> Result<Vec<BatchTime>, BenchError> {
    let largest = opts.batches.iter().copied().max().unwrap_or(0);
    if largest == 0 {
        return Ok(Vec::new());
    }
    let samples = sample_inputs(sc, largest)?;
    let mut out = Vec::new();
    for &batch in &opts.batches {
        let forecaster = Forecaster::load_batched(&opts.model, ForecastShape::of(sc), batch)?;
        // Cycle through the samples when the episode has fewer than the batch.
        let input: Vec<f32> = (0..batch)
            .flat_map(|i| samples[i % samples.len()].iter().copied())
            .collect();
        let batch_runs = (runs / batch).max(10);
        for _ in 0..3 {
            forecaster.logits(&input)?;
        }
        let tract = median_ms(batch_runs, opts.stop, &mut || {
            std::hint::black_box(forecaster.logits(&input)?);
            Ok(())
        })?;
        let ort = match &opts.python {
            Some(python) => {
                let input = forecaster.network_input(&input)?;
                Some(onnxruntime_ms(python, &opts.model, &input, batch, batch_runs)?.0)
            }
            None => None,
        };
        out.push(BatchTime {
            batch,
            tract_ms: tract / batch as f64,
            ort_ms: ort.map(|ms| ms / batch as f64),
        });
    }
    Ok(out)
}

fn median_ms(
    runs: usize,
    stop: fn() -> bool,
    f: &mut dyn FnMut() -> Result<(), ForecasterError>,
) -> Result<f64, BenchError> {
    let mut times = Vec::with_capacity(runs);
    for _ in 0..runs {
        if stop() {
            return Err(BenchError::Interrupted);
        }
        let t = Instant::now();
        f()?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    times.sort_by(f64::total_cmp);
    Ok(times[times.len() / 2])
}

/// onnxruntime's median per run on the very same input of `batch` samples, passed as raw
/// little-endian f32.
fn onnxruntime_ms(
    python: &Path,
    model: &Path,
    input: &[f32],
    batch: usize,
    runs: usize,
) -> Result<(f64, Option<f64>), BenchError> {
    let ort = |m: String| BenchError::Ort(m);
    let input_path =
        std::env::temp_dir().join(format!("mate-bench-input-{}.f32", std::process::id()));
    let bytes: Vec<u8> = input.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(&input_path, bytes)
        .map_err(|e| ort(format!("writing {}: {e}", input_path.display())))?;
    let out = std::process::Command::new(python)
        .args([
            "models/ort_reference.py",
            "bench",
            "--runs",
            &runs.to_string(),
            "--batch",
            &batch.to_string(),
        ])
        .arg("--model")
        .arg(model)
        .arg("--input")
        .arg(&input_path)
        .output();
    let _ = std::fs::remove_file(&input_path);
    let out = out.map_err(|e| ort(format!("running {}: {e}", python.display())))?;
    if !out.status.success() {
        return Err(ort(String::from_utf8_lossy(&out.stderr).into_owned()));
    }
    let report: serde_json::Value =
        serde_json::from_slice(&out.stdout).map_err(|e| ort(format!("reading its JSON: {e}")))?;
    let median = report["median_ms"]
        .as_f64()
        .ok_or_else(|| ort("no median_ms in its JSON".into()))?;
    Ok((median, report["median_ms_extended"].as_f64()))
}

/// The figures as `agent bench-forecast` prints them.
pub fn table(r: &BenchReport) -> String {
    let mut out = format!(
        "forecaster {} , one thread, {} runs, median latency\n",
        r.model.display(),
        r.runs
    );
    out += &format!("{:<28}{:>10}\n", "engine", "ms");
    out += &format!("{:<28}{:>10.2}\n", "tract, logits", r.logits_ms);
    out += &format!("{:<28}{:>10.2}\n", "softmax alone", r.softmax_ms);
    out += &format!(
        "{:<28}{:>10.2}\n",
        "tract + softmax (predict)", r.predict_ms
    );
    if let Some(ort) = r.ort_ms {
        out += &format!("{:<28}{:>10.2}\n", "onnxruntime, logits", ort);
        if let Some(ext) = r.ort_no_nchwc_ms {
            out += &format!("{:<28}{:>10.2}\n", "onnxruntime, no NCHWc", ext);
        }
        out += &format!("tract / onnxruntime (logits) = {:.2}\n", r.logits_ms / ort);
    }
    if !r.batches.is_empty() {
        out += &batch_table(&r.batches);
    }
    if !r.nodes.is_empty() {
        out += &profile_table(&r.nodes, r.runs);
    }
    out
}

fn batch_table(rows: &[BatchTime]) -> String {
    let mut out = "\nlogits per sample by batch size, median ms\n".to_string();
    out += &format!(
        "{:>6}{:>10}{:>14}{:>18}{:>20}\n",
        "batch", "tract", "onnxruntime", "tract / ort", "tract / tract at 1"
    );
    let first = rows.first().map(|r| r.tract_ms);
    for r in rows {
        let ort = r.ort_ms.map_or("-".into(), |v| format!("{v:.2}"));
        let ratio = r
            .ort_ms
            .map_or("-".into(), |v| format!("{:.2}", r.tract_ms / v));
        let speedup = first.map_or("-".into(), |f| format!("{:.2}", r.tract_ms / f));
        out += &format!(
            "{:>6}{:>10.2}{:>14}{:>18}{:>20}\n",
            r.batch, r.tract_ms, ort, ratio, speedup
        );
    }
    out
}

fn profile_table(nodes: &[NodeTime], runs: usize) -> String {
    let total: f64 = nodes.iter().map(|t| t.ms).sum();
    let shown: Vec<_> = nodes.iter().filter(|t| t.ms >= 0.005).collect();
    let width = shown.iter().map(|t| t.node.len()).max().unwrap_or(4) + 2;
    let mut out = format!("\ntract per node, mean over {runs} runs\n");
    out += &format!(
        "{:<width$}{:<18}{:>8}{:>8}\n",
        "node", "operator", "ms", "share"
    );
    for t in shown {
        let share = 100.0 * t.ms / total.max(f64::MIN_POSITIVE);
        out += &format!(
            "{:<width$}{:<18}{:>8.3}{:>7.1}%\n",
            t.node, t.op, t.ms, share
        );
        if !t.info.is_empty() {
            out += &format!("    {}\n", t.info);
        }
    }
    out += &format!("{:<width$}{:<18}{:>8.3}\n", "total", "", total);
    out
}
