//! Encoding and decoding one reply in each measured encoding (`ReplyEncoding::MEASURED`), on a
//! reply shaped like a CrissCross peer's: two thirds of the waypoints outside its raster, a
//! quarter of the rest free, the others smooth along each candidate.

use criterion::{Criterion, black_box, criterion_group, criterion_main};
use mate_wire::Pose2;
use mate_wire::compact::{ReplyEncoding, UNKNOWN_ENTROPY};
use mate_wire::defaults::{CANDIDATES, WAYPOINTS};
use mate_wire::message::{FrameId, ReplyMsg};

fn reply() -> ReplyMsg {
    let n = CANDIDATES * WAYPOINTS;
    let (mut cost, mut entropy) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for v in 0..n {
        let (c, k) = (v / WAYPOINTS, v % WAYPOINTS);
        // Later waypoints of the harsher manoeuvres leave the raster first.
        if k + c / 10 > 12 || (c * 7 + k * 3) % 3 != 0 {
            cost.push(0.5);
            entropy.push(UNKNOWN_ENTROPY);
        } else if (c + k) % 4 == 0 {
            cost.push(0.0);
            entropy.push(0.02);
        } else {
            let x = (c as f32 * 0.37 + k as f32 * 0.11).sin().abs();
            cost.push(x);
            entropy.push(0.2 + 0.6 * x);
        }
    }
    ReplyMsg {
        peer: 3,
        at: FrameId {
            episode: 1,
            frame: 20,
        },
        pose: Pose2::new(5.0, -3.0, 0.4).into(),
        cost,
        entropy,
    }
}

fn bench(c: &mut Criterion) {
    let r = reply();
    let values = CANDIDATES * WAYPOINTS;
    for e in ReplyEncoding::MEASURED {
        let bytes = e.encode(&r);
        c.bench_function(&format!("encode {e} ({} B)", bytes.len()), |b| {
            b.iter(|| black_box(e.encode(black_box(&r))))
        });
        c.bench_function(&format!("decode {e}"), |b| {
            b.iter(|| black_box(e.decode(black_box(&bytes), values).unwrap()))
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
