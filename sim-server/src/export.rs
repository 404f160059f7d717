//! Forecaster training data: for a mobile vehicle v at perception frame k, input X is
//! `mate_wire::history::History` over frames k−T⁻+1..k (lidar rasters aligned to the pose at
//! k, interleaved with v's own footprint), target Y the segmentation of frames k+1..k+T⁺ in
//! the frame of v's pose at k. Both are stored as u8 (X holds only 0 and 1: cast to float32
//! for the model), in `X.npy` [N, 2·T⁻, S, S] and `Y.npy` [N, T⁺, S, S], with `meta.json`.
//!
//! Seeds: episode e (0-based) of every scenario uses seed `seed + e`, so a held-out
//! evaluation suite is any seed range the export did not cover. `--max-per-episode` draws its
//! subset with the episode's seed, so the same command writes the same bytes.

use crate::groundtruth::{GenerateError, GroundTruth};
use crate::npy::NpyWriter;
use crate::segmentation::future_segmentation;
use crate::sensors::{Observation, Sensors};
use mate_scenario::Scenario;
use mate_wire::history::{History, input_channels};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde_json::json;
use std::path::Path;

#[derive(Clone, Debug)]
pub struct ExportOptions {
    /// Episodes per scenario.
    pub episodes: usize,
    /// Episode e uses seed `seed + e`.
    pub seed: u64,
    /// Keep every `stride`-th eligible frame of each vehicle.
    pub stride: usize,
    /// Keep at most this many samples per episode (a seeded random subset).
    pub max_per_episode: Option<usize>,
    /// Also keep frames after the vehicle parked at its goal.
    pub include_arrived: bool,
    /// Also keep the views of static agents (a roadside unit, a parked truck). They contribute
    /// to the exchange like any peer, so a forecaster that never saw their viewpoint answers
    /// for them out of its training distribution.
    pub include_static: bool,
    /// Keep the views of mobile vehicles (off: static agents' views alone, for scoring them).
    pub include_mobile: bool,
    /// No frame before this one (beside the first with a full history, T⁻ − 1): forecasters
    /// of different T⁻ then see the same samples.
    pub first_frame: usize,
    /// Write the kinematic prior's T⁺ channels after the History's (`mate_track::prior`).
    pub prior: bool,
}

impl Default for ExportOptions {
    fn default() -> Self {
        Self {
            episodes: 1,
            seed: 0,
            stride: 1,
            max_per_episode: None,
            include_arrived: false,
            include_static: false,
            include_mobile: true,
            first_frame: 0,
            prior: false,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error("{path}: {error}")]
    Io { path: String, error: std::io::Error },
    #[error(transparent)]
    Generate(#[from] GenerateError),
    #[error("{file}: {message}")]
    Mismatch { file: String, message: String },
    /// Asked to stop while an episode's world was being made: the export keeps the episodes
    /// before it.
    #[error("stopped on request")]
    Stopped,
    /// An episode's world could not be made (a closed loop's drive, [`Source`]); the message
    /// names the seed.
    #[error("{file}: {message}")]
    Episode { file: String, message: String },
}

/// Episode `seed`'s world for the scenario of index `family`: every agent's pose at every step,
/// what the samples are cut from.
pub type EpisodeTruth<'a> =
    dyn FnMut(usize, &Scenario, u64) -> Result<GroundTruth, ExportError> + 'a;

/// Where an export's episodes come from: each seed's ground truth ([`Source::ground_truth`]),
/// or the same episode as something else made it: `coordinator export --closed-loop` gives the
/// world as a planner's drivers drove it, so that a driver's history is one its own plans made.
pub struct Source<'a> {
    /// What `meta.json` says the episodes are (`episodes_from`); None for the ground truth,
    /// whose files say nothing.
    pub describe: Option<serde_json::Value>,
    pub truth: Box<EpisodeTruth<'a>>,
}

impl Source<'_> {
    pub fn ground_truth() -> Source<'static> {
        Source {
            describe: None,
            truth: Box::new(|_, sc, seed| Ok(GroundTruth::generate(sc, seed)?)),
        }
    }
}

/// What an export wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct ExportSummary {
    pub samples: usize,
    /// (scenario name, samples) per scenario reached.
    pub per_scenario: Vec<(String, usize)>,
    /// Stopped before the last episode: the files hold the episodes that finished.
    pub interrupted: bool,
}

/// One exported sample's provenance, stored in `meta.json`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SampleInfo {
    /// The scenario's index among those exported.
    pub family: usize,
    pub episode: usize,
    pub seed: u64,
    pub agent: usize,
    pub frame: usize,
}

/// What [`scenario_samples`] hands each sample to: (x bytes, y labels, provenance).
pub type EmitSample<'a> = dyn FnMut(&[u8], &[u8], SampleInfo) -> Result<(), ExportError> + 'a;

/// Every sample of `opts`'s episodes of `sc`, as X.npy and Y.npy hold them: `emit(x, y,
/// provenance)` with x the input's bytes [channels, S, S] (the History's 0 or 1, then the
/// prior's if `opts.prior`) and y the labels [T⁺, S, S]; `family` is left 0. `episode_done(e,
/// seed)` follows each episode. Checks `stop` before each episode and returns how many it
/// finished. `export` writes these; the Python package hands them to `models/train.py`.
pub fn scenario_samples(
    sc: &Scenario,
    opts: &ExportOptions,
    stop: &dyn Fn() -> bool,
    emit: &mut EmitSample<'_>,
    episode_done: &mut dyn FnMut(usize, u64),
) -> Result<usize, ExportError> {
    let mut truth = |seed| Ok(GroundTruth::generate(sc, seed)?);
    samples_from(sc, opts, stop, &mut truth, emit, episode_done)
}

/// [`scenario_samples`] cut from the worlds `truth(seed)` gives.
fn samples_from(
    sc: &Scenario,
    opts: &ExportOptions,
    stop: &dyn Fn() -> bool,
    truth: &mut dyn FnMut(u64) -> Result<GroundTruth, ExportError>,
    emit: &mut EmitSample<'_>,
    episode_done: &mut dyn FnMut(usize, u64),
) -> Result<usize, ExportError> {
    let grid = sc.sensors.raster.grid();
    let t_past = sc.timing.t_past;
    let history_len = input_channels(t_past) * grid.cells();
    let mut x_bytes = vec![0u8; x_channels(t_past, opts) * grid.cells()];
    let mut sensors = Sensors::new(&sc.sensors);
    let kinematic = opts
        .prior
        .then(|| mate_track::Kinematic::new(grid, t_past, sc.timing.frame_dt));
    for episode in 0..opts.episodes {
        if stop() {
            return Ok(episode);
        }
        let seed = opts.seed.wrapping_add(episode as u64);
        let gt = match truth(seed) {
            Err(ExportError::Stopped) => return Ok(episode),
            gt => gt?,
        };
        visit_episode(&gt, &mut sensors, opts, seed, |sample| {
            let (history, prior) = x_bytes.split_at_mut(history_len);
            for (b, &v) in history.iter_mut().zip(sample.input) {
                *b = v as u8;
            }
            if let Some(k) = &kinematic {
                mate_track::prior::bytes(k, sample.input, prior).map_err(|e| {
                    ExportError::Mismatch {
                        file: sc.name.clone(),
                        message: e.to_string(),
                    }
                })?;
            }
            let from = SampleInfo {
                family: 0,
                episode,
                seed,
                agent: sample.agent,
                frame: sample.frame,
            };
            emit(&x_bytes, sample.target, from)
        })?;
        episode_done(episode, seed);
    }
    Ok(opts.episodes)
}

/// Writes `X.npy`, `Y.npy` and `meta.json` into `out` for every scenario × episode.
/// `scenarios` are (file, scenario); they must share raster size and T⁻/T⁺. Checks `stop`
/// before each episode; once it says so, the files are closed over the finished episodes (a
/// consistent, smaller export whose `meta.json` says `interrupted`).
pub fn export(
    scenarios: &[(String, Scenario)],
    opts: &ExportOptions,
    out: &Path,
    stop: &dyn Fn() -> bool,
    progress: &mut dyn FnMut(&str),
) -> Result<ExportSummary, ExportError> {
    export_from(scenarios, opts, out, stop, progress, Source::ground_truth())
}

/// [`export`] of the episodes `source` makes.
pub fn export_from(
    scenarios: &[(String, Scenario)],
    opts: &ExportOptions,
    out: &Path,
    stop: &dyn Fn() -> bool,
    progress: &mut dyn FnMut(&str),
    mut source: Source<'_>,
) -> Result<ExportSummary, ExportError> {
    let (grid, t_past, t_future) = common_shape(scenarios)?;
    let io = |path: &Path| {
        let path = path.display().to_string();
        move |error| ExportError::Io {
            path: path.clone(),
            error,
        }
    };
    std::fs::create_dir_all(out).map_err(io(out))?;
    let (x_path, y_path) = (out.join("X.npy"), out.join("Y.npy"));
    let s = grid.size;
    let channels = x_channels(t_past, opts);
    let mut xw = NpyWriter::create(&x_path, &[channels, s, s]).map_err(io(&x_path))?;
    let mut yw = NpyWriter::create(&y_path, &[t_future, s, s]).map_err(io(&y_path))?;

    let mut samples: Vec<SampleInfo> = Vec::new();
    // (name, samples, episodes) of every scenario reached.
    let mut per_scenario: Vec<(String, usize, usize)> = Vec::new();
    let mut interrupted = false;
    for (family, (_, sc)) in scenarios.iter().enumerate() {
        if interrupted {
            break;
        }
        let before = samples.len();
        let total = std::cell::Cell::new(before);
        let reached = samples_from(
            sc,
            opts,
            stop,
            &mut |seed| (source.truth)(family, sc, seed),
            &mut |x, y, from| {
                xw.push(x).map_err(io(&x_path))?;
                yw.push(y).map_err(io(&y_path))?;
                samples.push(SampleInfo { family, ..from });
                total.set(total.get() + 1);
                Ok(())
            },
            &mut |episode, seed| {
                progress(&format!(
                    "{}: episode {}/{} (seed {seed}), {} samples in total",
                    sc.name,
                    episode + 1,
                    opts.episodes,
                    total.get()
                ))
            },
        )?;
        interrupted = reached < opts.episodes;
        per_scenario.push((sc.name.clone(), samples.len() - before, reached));
    }
    let n = xw.finish().map_err(io(&x_path))?;
    yw.finish().map_err(io(&y_path))?;

    let mut meta = meta(scenarios, opts, n, &samples, &per_scenario, interrupted);
    if let Some(from) = source.describe {
        meta["episodes_from"] = from;
    }
    let meta_path = out.join("meta.json");
    let text = serde_json::to_string_pretty(&meta).unwrap_or_default();
    std::fs::write(&meta_path, text).map_err(io(&meta_path))?;
    Ok(ExportSummary {
        samples: n,
        per_scenario: per_scenario
            .into_iter()
            .map(|(name, count, _)| (name, count))
            .collect(),
        interrupted,
    })
}

/// The raster and T⁻/T⁺ every scenario of `scenarios` shares (the tensors' shape), or which
/// one differs from the first.
fn common_shape(
    scenarios: &[(String, Scenario)],
) -> Result<(mate_wire::BevGrid, usize, usize), ExportError> {
    let Some((first_file, first)) = scenarios.first() else {
        return Err(ExportError::Mismatch {
            file: "-".into(),
            message: "no scenario to export".into(),
        });
    };
    let (grid, t_past, t_future) = (
        first.sensors.raster.grid(),
        first.timing.t_past,
        first.timing.t_future,
    );
    for (file, sc) in scenarios {
        if sc.sensors.raster.grid() != grid
            || sc.timing.t_past != t_past
            || sc.timing.t_future != t_future
        {
            return Err(ExportError::Mismatch {
                file: file.clone(),
                message: format!(
                    "raster {}x{} @ {} m and T⁻/T⁺ {}/{} differ from {first_file}'s; export them separately",
                    sc.sensors.raster.size,
                    sc.sensors.raster.size,
                    sc.sensors.raster.resolution,
                    sc.timing.t_past,
                    sc.timing.t_future
                ),
            });
        }
    }
    Ok((grid, t_past, t_future))
}

/// Channels of one input in X.npy: the History's, and the prior's if asked.
fn x_channels(t_past: usize, opts: &ExportOptions) -> usize {
    input_channels(t_past)
        + if opts.prior {
            mate_track::prior::CHANNELS
        } else {
            0
        }
}

/// `meta.json`: the tensors' layout and every sample's provenance. `per_scenario` is (name,
/// samples, episodes) of every scenario reached.
fn meta(
    scenarios: &[(String, Scenario)],
    opts: &ExportOptions,
    n: usize,
    samples: &[SampleInfo],
    per_scenario: &[(String, usize, usize)],
    interrupted: bool,
) -> serde_json::Value {
    let first = &scenarios[0].1;
    let grid = first.sensors.raster.grid();
    let (s, t_past, t_future) = (grid.size, first.timing.t_past, first.timing.t_future);
    let mut meta = json!({
        "format": "mate-sim export 1",
        "x": {
            "file": "X.npy",
            "dtype": "uint8",
            "shape": [n, x_channels(t_past, opts), s, s],
            "channels": "2k: lidar hits of past frame k (k = 0 oldest, k = T⁻−1 current), re-projected into the \
                         current pose's grid; 2k+1: the vehicle's own footprint at frame k, same grid",
            "values": "0 or 1; cast to float32 for the model (mate_wire::history::History::write_input)",
            "prior": opts.prior.then(|| json!({
                "kind": "kinematic",
                "first_channel": input_channels(t_past),
                "channels": mate_track::prior::CHANNELS,
                "levels": mate_track::prior::LEVELS,
                "values": "channel 2·T⁻ + t: the kinematic roll-out's probability of another agent at future frame t + 1, \
                           as round(p · levels); the model reads byte / levels (mate_track::prior)",
            })),
        },
        "y": {
            "file": "Y.npy",
            "dtype": "uint8",
            "shape": [n, t_future, s, s],
            "classes": {"0": "null", "1": "ego", "2": "allo"},
            "times_s": (1..=t_future).map(|t| t as f64 * first.timing.frame_dt).collect::<Vec<_>>(),
            "frame": "every target in the frame of the vehicle's pose at the input's current frame",
        },
        "grid": {"size": s, "resolution": grid.resolution, "layout": "row 0 = far front, col 0 = far left (mate_wire::BevGrid)"},
        "t_past": t_past,
        "t_future": t_future,
        "frame_dt": first.timing.frame_dt,
        "seed": opts.seed,
        "episodes": opts.episodes,
        "seed_rule": "episode e (0-based) of every scenario uses seed `seed + e`",
        "stride": opts.stride.max(1),
        "max_per_episode": opts.max_per_episode,
        "include_arrived": opts.include_arrived,
        "include_static": opts.include_static,
        "scenarios": scenarios.iter().zip(per_scenario).map(|((file, sc), (_, count, episodes))| json!({
            "name": sc.name,
            "file": file,
            "samples": count,
            "seeds": [opts.seed, opts.seed.wrapping_add(episodes.saturating_sub(1) as u64)],
        })).collect::<Vec<_>>(),
        "samples": {
            "family": samples.iter().map(|s| s.family).collect::<Vec<_>>(),
            "episode": samples.iter().map(|s| s.episode).collect::<Vec<_>>(),
            "seed": samples.iter().map(|s| s.seed).collect::<Vec<_>>(),
            "agent": samples.iter().map(|s| s.agent).collect::<Vec<_>>(),
            "frame": samples.iter().map(|s| s.frame).collect::<Vec<_>>(),
        },
    });
    if interrupted {
        meta["interrupted"] = json!(true);
    }
    meta
}

/// One sample: the forecaster's input for vehicle `agent` at perception frame `frame`, and the
/// ground-truth segmentation of the T⁺ frames that follow, in that frame's pose.
pub struct Sample<'a> {
    pub agent: usize,
    pub frame: usize,
    /// [2·T⁻, S, S], 0.0 or 1.0, exactly as `History::write_input` gives it to the model.
    pub input: &'a [f32],
    /// [T⁺, S, S] class labels.
    pub target: &'a [u8],
    /// Ids of the other agents the vehicle's lidar returns from at `frame`, ascending.
    pub visible: &'a [usize],
}

/// Visits one episode's chosen samples in (agent, frame) order, building each input with the
/// same `History` the live agent uses. `export` writes them to disk; `agent eval-forecast`
/// scores the forecaster on them.
pub fn visit_episode<E>(
    gt: &GroundTruth,
    sensors: &mut Sensors,
    opts: &ExportOptions,
    seed: u64,
    mut visit: impl FnMut(Sample<'_>) -> Result<(), E>,
) -> Result<(), E> {
    let grid = gt.sensors.raster.grid();
    let mut input = vec![0f32; input_channels(gt.t_past) * grid.cells()];
    let mut obs = Observation::default();
    let chosen = choose_samples(gt, opts, opts.stride.max(1), seed);
    for (agent, frames) in group_by_agent(&chosen) {
        let a = &gt.agents[agent];
        let mut history = History::new(grid, gt.t_past, a.length, a.width);
        let last = frames.last().copied().unwrap_or(0);
        let mut next = frames.iter().peekable();
        for k in 0..=last {
            sensors.observe(gt, agent, k, &mut obs);
            history.push(obs.pose, &obs.hits);
            if next.peek() == Some(&&k) {
                next.next();
                history.write_input(&mut input);
                let target = future_segmentation(gt, agent, k);
                visit(Sample {
                    agent,
                    frame: k,
                    input: &input,
                    target: &target,
                    visible: &obs.visible,
                })?;
            }
        }
    }
    Ok(())
}

/// Eligible (agent, frame) pairs of one episode, after stride and the per-episode cap,
/// sorted by agent then frame.
fn choose_samples(
    gt: &GroundTruth,
    opts: &ExportOptions,
    stride: usize,
    seed: u64,
) -> Vec<(usize, usize)> {
    let frames = gt.frames();
    let first = (gt.t_past - 1).max(opts.first_frame);
    let mut chosen = Vec::new();
    for (v, a) in gt.agents.iter().enumerate() {
        let wanted = if a.is_static {
            opts.include_static
        } else {
            opts.include_mobile
        };
        if !wanted {
            continue;
        }
        for k in (first..frames.saturating_sub(gt.t_future)).step_by(stride) {
            if opts.include_arrived || !a.arrived_by(gt.frame_time(k)) {
                chosen.push((v, k));
            }
        }
    }
    if let Some(max) = opts.max_per_episode
        && chosen.len() > max
    {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(2);
        chosen.shuffle(&mut rng);
        chosen.truncate(max);
        chosen.sort_unstable();
    }
    chosen
}

fn group_by_agent(chosen: &[(usize, usize)]) -> Vec<(usize, Vec<usize>)> {
    let mut out: Vec<(usize, Vec<usize>)> = Vec::new();
    for &(v, k) in chosen {
        match out.last_mut() {
            Some((last, frames)) if *last == v => frames.push(k),
            _ => out.push((v, vec![k])),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use mate_wire::Class;

    const TWO_CARS: &str = "
timing: {duration: 10}
groups:
  - {name: a, kind: car, speed: [8, 8], start: {point: [-30, 0]}, goal: {point: [30, 0]}}
  - {name: b, kind: car, speed: [8, 8], start: {point: [-30, 6]}, goal: {point: [30, 6]}}
";

    /// Car a's History input at `frame`, built as the agent builds it.
    fn history_input(sc: &Scenario, gt: &GroundTruth, frame: usize) -> Vec<f32> {
        let grid = sc.sensors.raster.grid();
        let mut h = History::new(grid, 5, 4.5, 1.8);
        let mut obs = Observation::default();
        let mut sensors = Sensors::new(&sc.sensors);
        for k in 0..=frame {
            sensors.observe(gt, 0, k, &mut obs);
            h.push(obs.pose, &obs.hits);
        }
        let mut input = vec![0f32; 10 * grid.cells()];
        h.write_input(&mut input);
        input
    }

    #[test]
    fn a_stopped_export_keeps_the_finished_episodes_in_consistent_files() {
        let sc = Scenario::from_str(TWO_CARS, "two.yaml").unwrap();
        let dir = std::env::temp_dir().join(format!("mate-export-stop-{}", std::process::id()));
        let opts = ExportOptions {
            episodes: 3,
            seed: 40,
            stride: 3,
            ..ExportOptions::default()
        };
        // Asked to stop after the first episode.
        let checks = std::cell::Cell::new(0);
        let stop = || {
            checks.set(checks.get() + 1);
            checks.get() > 1
        };
        let summary = export(&[("two.yaml".into(), sc)], &opts, &dir, &stop, &mut |_| {}).unwrap();
        assert!(summary.interrupted);
        assert_eq!(
            summary.samples,
            2 * 4,
            "one episode: two cars, four frames each"
        );
        let meta: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("meta.json")).unwrap()).unwrap();
        assert_eq!(meta["interrupted"], true);
        assert_eq!(meta["scenarios"][0]["seeds"], json!([40, 40]));
        assert_eq!(meta["x"]["shape"][0], 8);
        let x = std::fs::read(dir.join("X.npy")).unwrap();
        assert_eq!(
            x.len(),
            128 + 8 * 10 * 96 * 96,
            "the header counts what was written"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn export_writes_consistent_tensors_and_meta() {
        let sc = Scenario::from_str(TWO_CARS, "two.yaml").unwrap();
        let dir = std::env::temp_dir().join(format!("mate-export-{}", std::process::id()));
        let opts = ExportOptions {
            episodes: 2,
            seed: 40,
            stride: 3,
            ..ExportOptions::default()
        };
        let mut lines = Vec::new();
        let summary = export(
            &[("two.yaml".into(), sc.clone())],
            &opts,
            &dir,
            &|| false,
            &mut |l| lines.push(l.to_string()),
        )
        .unwrap();
        assert_eq!(lines.len(), 2);
        // 21 frames, samples at k = 4, 7, 10, 13 (k + 5 <= 20); both cars arrive at 7.5 s (frame 15).
        assert_eq!(summary.samples, 2 * 2 * 4);
        let meta: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("meta.json")).unwrap()).unwrap();
        assert_eq!(meta["x"]["shape"], json!([16, 10, 96, 96]));
        assert_eq!(meta["y"]["shape"], json!([16, 5, 96, 96]));
        assert_eq!(meta["samples"]["seed"][15], 41);
        assert_eq!(meta["samples"]["frame"][1], 7);
        let x = std::fs::read(dir.join("X.npy")).unwrap();
        let y = std::fs::read(dir.join("Y.npy")).unwrap();
        let cells = 96 * 96;
        assert_eq!(x.len(), 128 + 16 * 10 * cells);
        assert_eq!(y.len(), 128 + 16 * 5 * cells);

        // Sample 0 is car a at frame 4: its input's last footprint channel is centred, its
        // target's ego class moves forward 4 m per frame, car b stays 6 m to its left.
        let gt = GroundTruth::generate(&sc, 40).unwrap();
        let grid = sc.sensors.raster.grid();
        let x0 = &x[128..128 + 10 * cells];
        assert!(x0.iter().all(|&v| v <= 1));
        let input = history_input(&sc, &gt, 4);
        assert!(
            x0.iter().zip(&input).all(|(&b, &f)| b as f32 == f),
            "X is History's tensor"
        );
        let y0 = &y[128..128 + 5 * cells];
        let centroid = |plane: &[u8], class: Class| {
            let (mut sx, mut sy, mut n) = (0.0, 0.0, 0.0);
            for (i, &v) in plane.iter().enumerate() {
                if v == class as u8 {
                    let (cx, cy) = grid.cell_center(i / 96, i % 96);
                    sx += cx;
                    sy += cy;
                    n += 1.0;
                }
            }
            (sx / n, sy / n)
        };
        for t in 0..5 {
            let (ex, ey) = centroid(&y0[t * cells..(t + 1) * cells], Class::Ego);
            assert!(
                (ex - 4.0 * (t + 1) as f64).abs() < 0.3 && ey.abs() < 0.3,
                "t {t}: ego at {ex}, {ey}"
            );
            let (ax, ay) = centroid(&y0[t * cells..(t + 1) * cells], Class::Allo);
            assert!((ax - 4.0 * (t + 1) as f64).abs() < 0.3 && (ay - 6.0).abs() < 0.3);
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_prior_follows_the_history_as_mate_track_computes_it() {
        let sc = Scenario::from_str(TWO_CARS, "two.yaml").unwrap();
        let dir = std::env::temp_dir().join(format!("mate-export-prior-{}", std::process::id()));
        let opts = ExportOptions {
            episodes: 1,
            seed: 40,
            stride: 3,
            prior: true,
            ..ExportOptions::default()
        };
        let summary = export(
            &[("two.yaml".into(), sc.clone())],
            &opts,
            &dir,
            &|| false,
            &mut |_| {},
        )
        .unwrap();
        let meta: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("meta.json")).unwrap()).unwrap();
        assert_eq!(meta["x"]["shape"], json!([summary.samples, 15, 96, 96]));
        assert_eq!(meta["x"]["prior"]["first_channel"], 10);
        let x = std::fs::read(dir.join("X.npy")).unwrap();
        let cells = 96 * 96;
        assert_eq!(x.len(), 128 + summary.samples * 15 * cells);
        // Sample 1 is car a at frame 7, car b 6 m to its left and seen for five frames.
        let gt = GroundTruth::generate(&sc, 40).unwrap();
        let grid = sc.sensors.raster.grid();
        let input = history_input(&sc, &gt, 7);
        let x1 = &x[128 + 15 * cells..128 + 2 * 15 * cells];
        let mut prior = vec![0u8; 5 * cells];
        let k = mate_track::Kinematic::new(grid, 5, sc.timing.frame_dt);
        mate_track::prior::bytes(&k, &input, &mut prior).unwrap();
        assert!(
            x1[..10 * cells]
                .iter()
                .zip(&input)
                .all(|(&b, &f)| b as f32 == f)
        );
        assert_eq!(&x1[10 * cells..], &prior[..]);
        assert!(prior.iter().any(|&b| b > 128), "car b is in the prior");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn static_agents_views_are_kept_only_when_asked() {
        let with_unit = format!(
            "{TWO_CARS}  - {{name: unit, kind: infrastructure, start: {{point: [0, 12]}}}}\n"
        );
        let sc = Scenario::from_str(&with_unit, "unit.yaml").unwrap();
        let gt = GroundTruth::generate(&sc, 1).unwrap();
        let unit = gt.agents.iter().position(|a| a.is_static).unwrap();
        let moving = choose_samples(&gt, &ExportOptions::default(), 1, 1);
        assert!(moving.iter().all(|&(v, _)| v != unit));
        let all = choose_samples(
            &gt,
            &ExportOptions {
                include_static: true,
                ..Default::default()
            },
            1,
            1,
        );
        let unit_frames = all.iter().filter(|&&(v, _)| v == unit).count();
        assert_eq!(
            unit_frames,
            21 - 5 - 4,
            "every frame with a full history and future"
        );
        assert_eq!(all.len(), moving.len() + unit_frames);
        let only_unit = choose_samples(
            &gt,
            &ExportOptions {
                include_static: true,
                include_mobile: false,
                ..Default::default()
            },
            1,
            1,
        );
        assert!(only_unit.len() == unit_frames && only_unit.iter().all(|&(v, _)| v == unit));
    }

    #[test]
    fn a_first_frame_past_the_history_drops_the_frames_before_it() {
        let sc = Scenario::from_str(TWO_CARS, "two.yaml").unwrap();
        let gt = GroundTruth::generate(&sc, 1).unwrap();
        let all = choose_samples(&gt, &ExportOptions::default(), 1, 1);
        let late = ExportOptions {
            first_frame: 7,
            ..Default::default()
        };
        let from_7 = choose_samples(&gt, &late, 1, 1);
        let expected: Vec<_> = all.iter().copied().filter(|&(_, k)| k >= 7).collect();
        assert!(!from_7.is_empty() && from_7.len() < all.len());
        assert_eq!(from_7, expected);
    }

    #[test]
    fn parked_frames_are_skipped_and_the_cap_is_a_seeded_subset() {
        let sc = Scenario::from_str(TWO_CARS, "two.yaml").unwrap();
        let gt = GroundTruth::generate(&sc, 1).unwrap();
        let all = choose_samples(
            &gt,
            &ExportOptions {
                include_arrived: true,
                ..Default::default()
            },
            1,
            1,
        );
        assert_eq!(all.len(), 2 * (21 - 5 - 4));
        let moving = choose_samples(&gt, &ExportOptions::default(), 1, 1);
        assert!(moving.iter().all(|&(_, k)| k < 15) && moving.len() < all.len());
        let capped = choose_samples(
            &gt,
            &ExportOptions {
                max_per_episode: Some(5),
                ..Default::default()
            },
            1,
            1,
        );
        assert_eq!(capped.len(), 5);
        assert_eq!(
            capped,
            choose_samples(
                &gt,
                &ExportOptions {
                    max_per_episode: Some(5),
                    ..Default::default()
                },
                1,
                1
            )
        );
        assert!(capped.windows(2).all(|w| w[0] < w[1]));
    }
}
