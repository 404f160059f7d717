//! A compact reply ranks as the f32 one wherever its stated error cannot change the order:
//! the default fusion (the waypoint-weighted mean) is run on f32 replies and on the same
//! replies through each quantised encoding, and every pair of candidates whose fused scores lie
//! further apart than the error bound derived from `ReplyEncoding::max_error` keeps its order.

use mate_planner::entropy::MAX_ENTROPY;
use mate_planner::fusion::{FusionRule, fuse, rank};
use mate_planner::{Reply, ReplyEncoding};
use mate_wire::Pose2;
use mate_wire::message::{FrameId, ReplyMsg};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const CANDIDATES: usize = 80;
const WAYPOINTS: usize = 15;

/// A contributor's reply like a peer's: a third of the waypoints unknown (outside its raster);
/// of the rest, candidate i runs into something on a share (i mod 8)/7 of them (costs up to
/// lethal) and is free or nearly so elsewhere, with confident and unsure entropies alike.
fn reply(rng: &mut ChaCha8Rng) -> Reply {
    let n = CANDIDATES * WAYPOINTS;
    let (mut cost, mut entropy) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for v in 0..n {
        if rng.random_bool(0.3) {
            cost.push(0.5);
            entropy.push(MAX_ENTROPY);
            continue;
        }
        let danger = ((v / WAYPOINTS) % 8) as f64 / 7.0;
        cost.push(if rng.random_bool(danger) {
            rng.random_range(0.5..=1.0)
        } else if rng.random_bool(0.5) {
            0.0
        } else {
            rng.random_range(0.0..0.2)
        });
        entropy.push(rng.random_range(0.0..MAX_ENTROPY * 0.95));
    }
    Reply::from_parts(CANDIDATES, WAYPOINTS, cost, entropy).unwrap()
}

fn through(encoding: ReplyEncoding, r: &Reply) -> Reply {
    let (cost, entropy) = r.clone().into_parts();
    let msg = ReplyMsg {
        peer: 1,
        at: FrameId {
            episode: 0,
            frame: 3,
        },
        pose: Pose2::default().into(),
        cost,
        entropy,
    };
    let back = encoding
        .decode(&encoding.encode(&msg), CANDIDATES * WAYPOINTS)
        .unwrap();
    Reply::from_parts(CANDIDATES, WAYPOINTS, back.cost, back.entropy).unwrap()
}

/// How far the waypoint-weighted mean of candidate `i` can move when every C moves by at most
/// `dc` and every U by at most `du` (known stays known, so each known weight w = 1 − U/ln 3 + ε
/// moves by at most dw = du / ln 3). Per waypoint, with m the mean: C moves it by at most `dc`;
/// and Σ w (m' − m) = Σ Δw (C − m'), so the weights move it by at most A·dw / Σ w over the A
/// contributors that know the waypoint. A waypoint nobody knows is the mean of the unknown
/// costs: `dc`.
fn bound(replies: &[Reply], i: usize, (dc, du): (f32, f32), epsilon: f32) -> f32 {
    let dw = du / MAX_ENTROPY;
    (0..WAYPOINTS)
        .map(|k| {
            let at = i * WAYPOINTS + k;
            let known: Vec<f32> = replies
                .iter()
                .filter(|r| r.entropy()[at] < MAX_ENTROPY)
                .map(|r| 1.0 - r.entropy()[at] / MAX_ENTROPY + epsilon)
                .collect();
            if known.is_empty() {
                return dc;
            }
            let from_weights = known.len() as f32 * dw / known.iter().sum::<f32>();
            (dc + from_weights).min(1.0)
        })
        .sum()
}

#[test]
fn a_compact_reply_ranks_as_the_f32_one_where_its_error_cannot_change_the_order() {
    let rule = FusionRule::WaypointWeightedMean;
    let epsilon = rule.default_epsilon();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for encoding in ReplyEncoding::MEASURED {
        let (mut checked, mut kept) = (0usize, 0usize);
        for _ in 0..20 {
            let replies: Vec<Reply> = (0..4).map(|_| reply(&mut rng)).collect();
            let compact: Vec<Reply> = replies.iter().map(|r| through(encoding, r)).collect();
            let (mut f, mut q) = (vec![0f32; CANDIDATES], vec![0f32; CANDIDATES]);
            fuse(rule, epsilon, &replies, &mut f).unwrap();
            fuse(rule, epsilon, &compact, &mut q).unwrap();
            if encoding.max_error() == (0.0, 0.0) {
                // Lossless: the very same scores.
                assert_eq!(q, f, "{encoding}");
            }
            let delta: Vec<f32> = (0..CANDIDATES)
                .map(|i| bound(&replies, i, encoding.max_error(), epsilon) + 1e-4)
                .collect();
            for i in 0..CANDIDATES {
                assert!((q[i] - f[i]).abs() <= delta[i], "{encoding}: candidate {i}");
            }
            let position = |order: &[usize]| {
                let mut at = vec![0; CANDIDATES];
                for (p, &c) in order.iter().enumerate() {
                    at[c] = p;
                }
                at
            };
            let (pf, pq) = (position(&rank(&f)), position(&rank(&q)));
            for i in 0..CANDIDATES {
                for j in 0..CANDIDATES {
                    if f[i] + delta[i] < f[j] - delta[j] {
                        checked += 1;
                        kept += (pf[i] < pf[j] && pq[i] < pq[j]) as usize;
                    }
                }
            }
        }
        assert_eq!(kept, checked, "{encoding}");
        // The bound is not vacuous: pairs are separated by more than it (coarser encodings
        // separate fewer).
        assert!(
            checked > 100,
            "{encoding}: only {checked} pairs are separated"
        );
    }
}
