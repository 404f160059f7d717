//! Measures the simulator's hot paths on CrissCross (`scenarios/crisscross.yaml`, 30 vehicles):
//! - `render/agent_frame`: one agent's lidar scan + BEV lidar raster + BEV segmentation at a
//!   busy mid-episode frame, for every agent in turn (throughput in agent-frames per second);
//! - `generate/crisscross`: one collision-free CrissCross ground truth, seeds cycling.
//! - `collision/instance_80x15`: scoring one planning instance, 80 candidates × 15 waypoints.

use criterion::{Criterion, Throughput, black_box, criterion_group, criterion_main};
use mate_scenario::Scenario;
use mate_sim::{CollisionScorer, GroundTruth, Observation, Sensors};
use mate_wire::Pose2;
use std::path::Path;

fn crisscross() -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/crisscross.yaml");
    match Scenario::load(&path) {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    }
}

fn render(c: &mut Criterion) {
    let sc = crisscross();
    let gt = GroundTruth::generate(&sc, 1).unwrap_or_else(|e| panic!("{e}"));
    let frame = gt.frames() / 3;
    let mut sensors = Sensors::new(&gt.sensors);
    let mut obs = Observation::default();
    let n = gt.agents.len();
    let mut group = c.benchmark_group("render");
    group.throughput(Throughput::Elements(n as u64));
    group.bench_function("agent_frame", |b| {
        b.iter(|| {
            for agent in 0..n {
                sensors.observe(&gt, agent, frame, &mut obs);
                black_box(&obs);
            }
        })
    });
    group.finish();
}

fn generate(c: &mut Criterion) {
    let sc = crisscross();
    let mut seed = 0u64;
    c.bench_function("generate/crisscross", |b| {
        b.iter(|| {
            seed += 1;
            black_box(GroundTruth::generate(&sc, seed).unwrap_or_else(|e| panic!("{e}")))
        })
    });
}

fn score(c: &mut Criterion) {
    let sc = crisscross();
    let gt = GroundTruth::generate(&sc, 1).unwrap_or_else(|e| panic!("{e}"));
    let times: Vec<f64> = (1..=15).map(|j| j as f64 * 2.5 / 15.0).collect();
    // 80 straight candidates fanning out over ±40° at 0–14 m/s.
    let candidates: Vec<Vec<Pose2>> = (0..80)
        .map(|i| {
            let (speed, yaw) = ((i % 8) as f64 * 2.0, ((i / 8) as f64 - 4.5) * 0.15);
            times
                .iter()
                .map(|&t| Pose2::new(speed * t * yaw.cos(), speed * t * yaw.sin(), yaw))
                .collect()
        })
        .collect();
    let t0 = gt.frame_time(gt.frames() / 3);
    c.bench_function("collision/instance_80x15", |b| {
        b.iter(|| {
            let scorer = CollisionScorer::new(&gt, 0, t0, &times);
            black_box(candidates.iter().filter(|c| scorer.collides(c)).count())
        })
    });
}

criterion_group!(benches, render, generate, score);
criterion_main!(benches);
