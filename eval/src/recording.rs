//! `--record`: one Rerun recording (`.rrd`) of an episode, run by the evaluation's engine, for
//! the Rerun viewer (docs/record.md says how to open one). Built with the cargo feature
//! `record`.
//!
//! One timeline, `sim_time` (seconds). The entity paths follow the data flow:
//! - `world/buildings` (static), `world/vehicles`: every footprint with its id and group,
//!   the communicating vehicles in their own colour;
//! - `world/lidar/<vehicle>`: each planning ego's lidar returns, world frame;
//! - `maps/<vehicle>/{forecast,cost,entropy}`: what its forecaster predicts for t = T⁺ (the
//!   larger of the two vehicle classes), its own cost map and entropy map there, as images
//!   in its own grid (row 0 far ahead, column 0 far left);
//! - `world/exchange/<vehicle>`: an arrow from every peer in radio range to the ego, labelled
//!   with the bytes its reply takes on the wire, grey where the link lost it;
//! - `world/plans/<vehicle>/candidates`: the 80 candidates coloured by the `mate` planner's
//!   fused cost at the largest n_com (green cheap, red dear, grey infinite), and
//!   `world/plans/<vehicle>/chosen`, its top-1;
//! - `events`: a log line and `world/collisions` a marker wherever `mate`'s top-1 collides
//!   (open loop: the instance's collision).

use super::EvalOptions;
use super::engine::{Engine, Instance};
use super::exchange::reply_wire_bytes;
use super::planner::Planner;
use crate::error::{EvalError, OnFile, Result};
use mate_sim::GroundTruth;
use mate_wire::Pose2;
use mate_wire::defaults::T_FUTURE;
use rerun::{
    Arrows2D, Color, Image, LineStrips2D, Points2D, RecordingStream, RecordingStreamBuilder,
    TextLog,
};
use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The one timeline.
pub const TIMELINE: &str = "sim_time";

const BUILDING: [u8; 3] = [110, 110, 120];
const SILENT: [u8; 3] = [150, 150, 150];
const COMMUNICATING: [u8; 3] = [40, 120, 230];
const LIDAR: [u8; 3] = [240, 170, 30];
const ARRIVED: [u8; 3] = [60, 180, 90];
const LOST: [u8; 3] = [170, 170, 170];
const INFINITE: [u8; 3] = [120, 120, 120];
const CHOSEN: [u8; 3] = [255, 255, 255];
const COLLISION: [u8; 3] = [230, 30, 30];

/// One recording written.
#[derive(Clone, Debug)]
pub struct Recorded {
    pub path: PathBuf,
    pub bytes: u64,
    pub seconds: f64,
}

/// `coordinator eval --record SEEDS`: every family of `opts` records `seeds` to
/// `OUT/<family>/recordings/<family>-seed-<S>.rrd`.
pub fn record_families(
    opts: &EvalOptions,
    seeds: &[u64],
    progress: &mut dyn FnMut(&str),
) -> Result<Vec<Recorded>> {
    let mut out = Vec::new();
    for path in &opts.scenarios {
        let sc = mate_cli::load_with(path, &opts.sets)?;
        if let Some(&s) = seeds
            .iter()
            .find(|&&s| s >= mate_scenario::FIRST_TRAINING_SEED)
        {
            return Err(EvalError::Unsupported(format!(
                "--record {s}: seeds from {} are the forecaster's training and validation seeds",
                mate_scenario::FIRST_TRAINING_SEED
            )));
        }
        let engine = opts.engine(&sc)?;
        let dir = opts.out.join(&sc.name).join("recordings");
        out.extend(record_seeds(&engine, seeds, &dir, progress)?);
    }
    Ok(out)
}

/// Records each of `seeds` to `dir/<family>-seed-<S>.rrd` ([`record_episode`]).
pub fn record_seeds(
    engine: &Engine,
    seeds: &[u64],
    dir: &Path,
    progress: &mut dyn FnMut(&str),
) -> Result<Vec<Recorded>> {
    let mut out = Vec::new();
    for &seed in seeds {
        let path = dir.join(format!("{}-seed-{seed}.rrd", engine.scenario.name));
        let started = Instant::now();
        let bytes = record_episode(engine, seed, &path)?;
        let r = Recorded {
            path,
            bytes,
            seconds: started.elapsed().as_secs_f64(),
        };
        progress(&format!(
            "recorded {} ({:.1} MB, {:.1} s)",
            r.path.display(),
            r.bytes as f64 / 1e6,
            r.seconds
        ));
        out.push(r);
    }
    Ok(out)
}

fn rgb([r, g, b]: [u8; 3]) -> Color {
    Color::from_rgb(r, g, b)
}

/// Records episode `seed` of `engine` to `path`: the world at every frame, and every planning
/// instance as it is scored. Returns the file's size in bytes.
pub fn record_episode(engine: &Engine, seed: u64, path: &Path) -> Result<u64> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).on_file("creating", &dir)?;
    }
    let rec = RecordingStreamBuilder::new("mate")
        .recording_name(format!("{} seed {seed}", engine.scenario.name))
        .save(path)
        .map_err(|e| unreadable(path, "creating", e))?;
    rec.set_log_time_enabled(false);
    let gt = GroundTruth::generate(&engine.scenario, seed)?;
    let largest = engine.sweep.last().copied().unwrap_or(0);
    log_world(&rec, &gt, &gt.communicating(largest))?;
    let mut failed = None;
    engine.run(seed, &mut |i| match log_instance(&rec, engine, i) {
        Ok(()) => ControlFlow::Continue(()),
        Err(e) => {
            failed = Some(e);
            ControlFlow::Break(())
        }
    })?;
    if let Some(e) = failed {
        return Err(e);
    }
    rec.flush_blocking()
        .map_err(|e| unreadable(path, "writing", e))?;
    drop(rec);
    Ok(std::fs::metadata(path).on_file("reading", path)?.len())
}

fn at_frame(rec: &RecordingStream, gt: &GroundTruth, k: usize) {
    rec.set_duration_secs(TIMELINE, k as f64 * gt.frame_dt);
}

fn outline(corners: [(f64, f64); 4]) -> Vec<[f32; 2]> {
    let mut strip: Vec<[f32; 2]> = corners.iter().map(|&(x, y)| [x as f32, y as f32]).collect();
    strip.push(strip[0]);
    strip
}

/// The buildings once, every vehicle's footprint at every frame.
fn log_world(rec: &RecordingStream, gt: &GroundTruth, communicating: &[usize]) -> Result<()> {
    let buildings: Vec<Vec<[f32; 2]>> = gt
        .building_boxes()
        .iter()
        .map(|b| outline(b.corners()))
        .collect();
    if !buildings.is_empty() {
        rec.log_static(
            "world/buildings",
            &LineStrips2D::new(buildings).with_colors([rgb(BUILDING)]),
        )?;
    }
    for k in 0..gt.frames() {
        at_frame(rec, gt, k);
        let (mut strips, mut colors, mut labels) = (Vec::new(), Vec::new(), Vec::new());
        for a in &gt.agents {
            let pose = gt.pose_at_frame(a.id, k);
            strips.push(outline(a.footprint(&pose).corners()));
            let talks = communicating.contains(&a.id);
            colors.push(if talks {
                rgb(COMMUNICATING)
            } else {
                rgb(SILENT)
            });
            labels.push(format!("{} {}", a.id, a.group));
        }
        rec.log(
            "world/vehicles",
            &LineStrips2D::new(strips)
                .with_colors(colors)
                .with_labels(labels),
        )?;
    }
    Ok(())
}

fn world_point(pose: &Pose2, x: f64, y: f64) -> [f32; 2] {
    let (s, c) = pose.theta.sin_cos();
    [
        (pose.x + c * x - s * y) as f32,
        (pose.y + s * x + c * y) as f32,
    ]
}

/// 0..1 → green..red.
fn cheap_to_dear(t: f32) -> Color {
    let t = t.clamp(0.0, 1.0);
    Color::from_rgb((40.0 + 215.0 * t) as u8, (200.0 - 170.0 * t) as u8, 60)
}

fn grey_image(plane: &[f32], size: u32, scale: f32) -> Image {
    let bytes: Vec<u8> = plane
        .iter()
        .map(|v| (255.0 * (v / scale).clamp(0.0, 1.0)) as u8)
        .collect();
    Image::from_l8(bytes, [size, size])
}

/// One planning instance: the ego's lidar, maps, exchange and candidates.
fn log_instance(rec: &RecordingStream, engine: &Engine, i: &Instance) -> Result<()> {
    at_frame(rec, i.episode.gt(), i.frame);
    log_lidar(rec, i)?;
    log_maps(rec, i)?;
    log_exchange(rec, engine, i)?;
    log_plans(rec, i)
}

/// The ego's lidar returns, in the world.
fn log_lidar(rec: &RecordingStream, i: &Instance) -> Result<()> {
    let v = i.vehicle;
    let obs = &i.episode.observations[i.slot];
    let range = i.episode.gt().sensors.lidar.range as f32;
    let beams = obs.scan.len().max(1);
    let returns: Vec<[f32; 2]> = obs
        .scan
        .iter()
        .enumerate()
        .filter(|&(_, &r)| r < range)
        .map(|(b, &r)| {
            let angle = b as f64 * std::f64::consts::TAU / beams as f64;
            let r = r as f64;
            world_point(&obs.pose, r * angle.cos(), r * angle.sin())
        })
        .collect();
    rec.log(
        format!("world/lidar/{v}"),
        &Points2D::new(returns)
            .with_colors([rgb(LIDAR)])
            .with_radii([0.15]),
    )?;
    Ok(())
}

/// The ego's forecast occupancy, cost and entropy at the last future frame.
fn log_maps(rec: &RecordingStream, i: &Instance) -> Result<()> {
    let v = i.vehicle;
    let maps = &i.ego.maps;
    let grid = maps.own.grid();
    let size = grid.size as u32;
    let t = T_FUTURE - 1;
    let fc = maps.forecast;
    let occupancy: Vec<f32> = fc
        .plane(t, mate_wire::Class::Ego)
        .iter()
        .zip(fc.plane(t, mate_wire::Class::Allo))
        .map(|(a, b)| a.max(*b))
        .collect();
    rec.log(
        format!("maps/{v}/forecast"),
        &grey_image(&occupancy, size, 1.0),
    )?;
    let cost = maps.own.cost_map().cost(t);
    let top = cost.iter().copied().fold(f32::MIN_POSITIVE, f32::max);
    rec.log(format!("maps/{v}/cost"), &grey_image(cost, size, top))?;
    rec.log(
        format!("maps/{v}/entropy"),
        &grey_image(maps.own.entropy_map().frame(t), size, 1.0),
    )?;
    Ok(())
}

/// Who answered the ego, each reply's bytes, and whether it arrived.
fn log_exchange(rec: &RecordingStream, engine: &Engine, i: &Instance) -> Result<()> {
    let v = i.vehicle;
    let ego = &i.exchange.ego_pose;
    let encoding = engine.config().planner.reply_encoding;
    let (mut origins, mut vectors, mut colors, mut labels) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for p in &i.exchange.peers {
        origins.push([p.pose.x as f32, p.pose.y as f32]);
        vectors.push([(ego.x - p.pose.x) as f32, (ego.y - p.pose.y) as f32]);
        colors.push(if p.arrived { rgb(ARRIVED) } else { rgb(LOST) });
        labels.push(format!("{} B", reply_wire_bytes(p, i.frame, encoding)));
    }
    rec.log(
        format!("world/exchange/{v}"),
        &Arrows2D::from_vectors(vectors)
            .with_origins(origins)
            .with_colors(colors)
            .with_labels(labels),
    )?;
    Ok(())
}

/// The candidates by `mate`'s fused cost at the largest n_com, its choice, and whether that
/// collides.
fn log_plans(rec: &RecordingStream, i: &Instance) -> Result<()> {
    let v = i.vehicle;
    let ego = &i.exchange.ego_pose;
    let Some(Some(largest)) = i.fused.last() else {
        return Ok(());
    };
    let Some(mate) = &largest.plans[Planner::Mate] else {
        return Ok(());
    };
    let w = i.dict.waypoints_per_candidate();
    let positions = i.dict.positions_f32();
    let finite = mate.scores.iter().copied().filter(|s| s.is_finite());
    let (lo, hi) = finite.fold((f32::MAX, f32::MIN), |(lo, hi), s| (lo.min(s), hi.max(s)));
    let strip = |c: usize| -> Vec<[f32; 2]> {
        std::iter::once([ego.x as f32, ego.y as f32])
            .chain(
                positions[c * w..(c + 1) * w]
                    .iter()
                    .map(|p| world_point(ego, p[0] as f64, p[1] as f64)),
            )
            .collect()
    };
    let strips: Vec<Vec<[f32; 2]>> = (0..i.dict.candidates()).map(strip).collect();
    let colors: Vec<Color> = mate
        .scores
        .iter()
        .map(|&s| {
            if s.is_finite() {
                cheap_to_dear((s - lo) / (hi - lo).max(1e-6))
            } else {
                rgb(INFINITE)
            }
        })
        .collect();
    rec.log(
        format!("world/plans/{v}/candidates"),
        &LineStrips2D::new(strips)
            .with_colors(colors)
            .with_radii([0.05]),
    )?;
    let Some(best) = mate.best() else {
        return Ok(());
    };
    rec.log(
        format!("world/plans/{v}/chosen"),
        &LineStrips2D::new([strip(best)])
            .with_colors([rgb(CHOSEN)])
            .with_radii([0.2]),
    )?;
    let pos = i.fused.len() - 1;
    if i.row.outcome(pos, Planner::Mate).is_some_and(|o| o.top1) {
        rec.log(
            "events",
            &TextLog::new(format!(
                "vehicle {v}: mate's top-1 collides (n_com {}, {} replies)",
                largest.n_com, largest.replies
            ))
            .with_level(rerun::TextLogLevel::WARN),
        )?;
        rec.log(
            format!("world/collisions/{v}"),
            &Points2D::new([[ego.x as f32, ego.y as f32]])
                .with_colors([rgb(COLLISION)])
                .with_radii([1.5]),
        )?;
    }
    Ok(())
}

/// What a recording holds: per entity path, its chunks' rows; the distinct times on
/// [`TIMELINE`]; the file's size.
#[derive(Debug, Default)]
pub struct RecordingContents {
    pub entities: BTreeMap<String, usize>,
    pub times: usize,
    pub bytes: u64,
}

/// A recording Rerun could not write or read back.
fn unreadable(path: &Path, doing: &str, e: impl std::fmt::Display) -> EvalError {
    EvalError::Contents {
        path: path.to_owned(),
        what: format!("{doing} the recording: {e}"),
    }
}

/// Reads `path` back with Rerun's own decoder.
pub fn read_recording(path: &Path) -> Result<RecordingContents> {
    let file = std::fs::File::open(path).on_file("opening", &path)?;
    let bytes = file.metadata().on_file("reading", path)?.len();
    let mut contents = RecordingContents {
        bytes,
        ..Default::default()
    };
    let mut times = std::collections::BTreeSet::new();
    let messages = re_log_encoding::rrd::DecoderApp::decode_lazy(std::io::BufReader::new(file));
    for msg in messages {
        let msg = msg.map_err(|e| unreadable(path, "decoding", e))?;
        let re_log_types::LogMsg::ArrowMsg(_, arrow) = msg else {
            continue;
        };
        let chunk = re_chunk::Chunk::from_arrow_msg(&arrow)
            .map_err(|e| unreadable(path, "decoding a chunk", e))?;
        let entity = chunk.entity_path().to_string();
        if entity.starts_with("/__") {
            // Rerun's own properties of the recording.
            continue;
        }
        *contents.entities.entry(entity).or_default() += chunk.num_rows();
        for (name, column) in chunk.timelines() {
            if name.as_str() == TIMELINE {
                times.extend(column.times_raw().iter().copied());
            }
        }
    }
    contents.times = times.len();
    Ok(contents)
}

#[cfg(test)]
mod tests {
    use super::super::engine::tests::four_cars;
    use super::*;

    #[test]
    fn a_recording_reads_back_with_the_world_at_every_frame_and_every_instance() {
        let (_, engine) = four_cars(vec![1, 3]);
        let dir = std::env::temp_dir().join(format!("mate-recording-{}", std::process::id()));
        let path = dir.join("four.rrd");
        let bytes = record_episode(&engine, 0, &path).unwrap();
        let c = read_recording(&path).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(c.bytes, bytes);
        let gt = GroundTruth::generate(&engine.scenario, 0).unwrap();
        assert_eq!(c.times, gt.frames(), "{c:?}");
        assert_eq!(c.entities["/world/vehicles"], gt.frames());
        // Every instance logs its ego's lidar, three maps, exchange and plans, under the
        // ego's id.
        let record = engine.episode(0).unwrap();
        assert!(!record.instances.is_empty());
        let rows = |prefix: &str, leaf: &str| -> usize {
            c.entities
                .iter()
                .filter(|(e, _)| e.starts_with(prefix) && e.ends_with(leaf))
                .map(|(_, n)| n)
                .sum()
        };
        let n = record.instances.len();
        assert_eq!(rows("/world/lidar/", ""), n);
        for leaf in ["/forecast", "/cost", "/entropy"] {
            assert_eq!(rows("/maps/", leaf), n, "{leaf}");
        }
        assert_eq!(rows("/world/exchange/", ""), n);
        assert_eq!(rows("/world/plans/", "/candidates"), n);
        assert_eq!(rows("/world/plans/", "/chosen"), n);
        let collided = record
            .instances
            .iter()
            .filter(|i| i.outcome(1, Planner::Mate).is_some_and(|o| o.top1))
            .count();
        assert_eq!(rows("/world/collisions/", ""), collided);
        assert_eq!(c.entities.get("/events").copied().unwrap_or(0), collided);
        for i in &record.instances {
            assert!(
                c.entities
                    .contains_key(&format!("/maps/{}/cost", i.vehicle))
            );
        }
    }
}
