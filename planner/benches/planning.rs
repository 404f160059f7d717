//! Measures the planning core's three hot paths on realistic inputs (a softmaxed 5 × 3 × 96 × 96
//! forecast with a moving ego blob and eight moving vehicle blobs): (1) B, SDF, cost and entropy
//! maps for one forecast; (2) one peer's reply, R_e^a and bilinear sampling of 80 × 15 waypoints
//! for cost and entropy, without and with self-exclusion; (3) fusion and ranking of 14 replies.

use criterion::{Criterion, black_box, criterion_group, criterion_main};
use mate_planner::costmap::{CostParams, Occupancy};
use mate_planner::dictionary::{DictionarySet, DictionarySetParams};
use mate_planner::distance::DistanceTransform;
use mate_planner::entropy::EntropyMap;
use mate_planner::exclusion::SelfExclusion;
use mate_planner::forecast::Forecast;
use mate_planner::fusion::{FusionRule, fuse, rank};
use mate_planner::sampling::{Maps, Reply, Responder, relative_transform, sample_reply};
use mate_wire::defaults::{CLASSES, FRAME_DT, T_FUTURE};
use mate_wire::{BevGrid, Pose2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Logits: null everywhere with noise, "ego" blob ahead of the centre driving at `ego_speed`,
/// allo blobs for vehicles at `others` (pose in this grid, speed), blurred at their edges and
/// more so with look-ahead, then a per-cell softmax.
fn synthetic_forecast(
    grid: BevGrid,
    rng: &mut ChaCha8Rng,
    ego: (Pose2, f64),
    others: &[(Pose2, f64)],
) -> Forecast {
    let cells = grid.cells();
    let mut data = vec![0f32; T_FUTURE * CLASSES * cells];
    for t in 0..T_FUTURE {
        let tau = (t + 1) as f64 * FRAME_DT;
        let blob = |(p, v): &(Pose2, f64), x: f64, y: f64| {
            let c = p.compose(&Pose2::new(v * tau, 0.0, 0.0));
            let (lx, ly) = c.inverse_transform_point(x, y);
            let spread = 0.5 + 0.4 * tau;
            let out = ((lx.abs() - 2.25).max(0.0) / spread).powi(2)
                + ((ly.abs() - 0.9).max(0.0) / spread).powi(2);
            6.0 * (-out).exp()
        };
        for i in 0..cells {
            let (x, y) = grid.cell_center(i / grid.size, i % grid.size);
            let e = blob(&ego, x, y);
            let a = others.iter().map(|o| blob(o, x, y)).fold(0.0, f64::max);
            let logits = [3.0 + rng.random_range(-0.5..0.5), e - 1.0, a - 1.0];
            let m = logits.iter().cloned().fold(f64::MIN, f64::max);
            let z: f64 = logits.iter().map(|l| (l - m).exp()).sum();
            for (c, l) in logits.iter().enumerate() {
                data[(t * CLASSES + c) * cells + i] = ((l - m).exp() / z) as f32;
            }
        }
    }
    Forecast::new(grid, data).expect("forecast shape")
}

fn scene(rng: &mut ChaCha8Rng) -> Vec<(Pose2, f64)> {
    (0..8)
        .map(|_| {
            let p = Pose2::new(
                rng.random_range(-20.0..20.0),
                rng.random_range(-20.0..20.0),
                rng.random_range(-3.1..3.1),
            );
            (p, rng.random_range(0.0..10.0))
        })
        .collect()
}

fn benches(c: &mut Criterion) {
    let grid = BevGrid::default();
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let set = DictionarySet::new(DictionarySetParams::default()).expect("dictionary set");
    let dict = set.for_speed(9.2);
    let ego_world = Pose2::new(100.0, 40.0, 0.6);
    let peer_world = Pose2::new(112.0, 47.0, -2.0);
    let rel = relative_transform(&ego_world, &peer_world);

    // The peer's forecast shows its own blob, the querying ego (allo) and eight others.
    let mut others = scene(&mut rng);
    others.push((rel, dict.initial_speed()));
    let forecast = synthetic_forecast(grid, &mut rng, (Pose2::default(), 5.0), &others);
    let params = CostParams::default();
    let mut edt = DistanceTransform::new();
    let mut maps = Maps::build(&forecast, params, Occupancy::EgoAndAllo, &mut edt).expect("maps");

    c.bench_function("maps: B + SDF + cost + entropy, 5x96x96", |b| {
        b.iter(|| maps.update(black_box(&forecast), &mut edt));
    });

    // Its parts: entropy of all frames, and the signed SDF of one frame.
    let mut entropy = EntropyMap::from_forecast(&forecast);
    c.bench_function("maps part: entropy U, 5x96x96", |b| {
        b.iter(|| entropy.update(black_box(&forecast)))
    });
    let occupied = maps.cost_map().occupied(2).to_vec();
    let mut sdf = vec![0f32; grid.cells()];
    c.bench_function("maps part: signed SDF, one 96x96 frame", |b| {
        b.iter(|| {
            edt.signed(
                grid.size,
                grid.size,
                black_box(&occupied),
                grid.resolution as f32,
                &mut sdf,
            )
        })
    });

    let mut reply = Reply::new(dict.candidates(), dict.waypoints_per_candidate());
    c.bench_function("reply: R_e^a + sample 80x15 cost & entropy", |b| {
        b.iter(|| {
            sample_reply(
                dict,
                black_box(&ego_world),
                black_box(&peer_world),
                &maps,
                &mut reply,
            )
        });
    });
    let mut responder = Responder::new();
    let exclusion = SelfExclusion::default();
    c.bench_function("reply with footprint self-exclusion (windowed EDT)", |b| {
        b.iter(|| {
            responder.reply(
                dict,
                black_box(&ego_world),
                black_box(&peer_world),
                &maps,
                &exclusion,
                &mut reply,
            )
        });
    });

    // 14 replies from 14 peers around the ego.
    let replies: Vec<Reply> = (0..14)
        .map(|k| {
            let a = k as f64 * 0.45;
            let peer = ego_world.compose(&Pose2::new(15.0 * a.cos(), 15.0 * a.sin(), a * 2.0));
            let mut r = Reply::new(dict.candidates(), dict.waypoints_per_candidate());
            responder.reply(dict, &ego_world, &peer, &maps, &exclusion, &mut r);
            r
        })
        .collect();
    let mut scores = vec![0f32; dict.candidates()];
    for rule in FusionRule::ALL {
        c.bench_function(&format!("fusion + ranking, 14 replies, {rule}"), |b| {
            b.iter(|| {
                fuse(
                    rule,
                    rule.default_epsilon(),
                    black_box(&replies),
                    &mut scores,
                )
                .expect("fuse");
                rank(&scores)
            });
        });
    }

    c.bench_function("dictionary set: 20 bins x 80 x 15 (startup, once)", |b| {
        b.iter(|| DictionarySet::new(black_box(DictionarySetParams::default())));
    });
}

criterion_group!(planning, benches);
criterion_main!(planning);
