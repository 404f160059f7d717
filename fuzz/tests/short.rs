//! The short run CI makes: every decoder on a few thousand inputs (the long documented run is
//! `mate-fuzz --inputs 1000000`, fuzz/README.md), and every seed accepted as it is.

use mate_fuzz::corpus::seeds;
use mate_fuzz::{Config, Decoder, Verdict, run};

/// Inputs per decoder: enough to reach every decoder's rejections and a few properties, and
/// under a minute for all of them in a debug build.
const INPUTS: u64 = 2000;

#[test]
fn every_seed_is_accepted() {
    for d in Decoder::all() {
        let seeds = seeds(d);
        assert!(!seeds.is_empty(), "{}: no seeds", d.name());
        for (i, s) in seeds.iter().enumerate() {
            assert_eq!(d.check(s), Verdict::Decoded, "{} seed {i}", d.name());
        }
    }
}

#[test]
fn every_decoder_survives_a_short_run() {
    let config = Config {
        inputs: INPUTS,
        seed: 19,
        finding_dir: std::env::temp_dir().join(format!("mate-fuzz-{}", std::process::id())),
    };
    let reports: Vec<_> = Decoder::all()
        .into_iter()
        .map(|d| run(d, &config, &mut |_| {}))
        .collect();
    let table = mate_fuzz::report::markdown(&reports);
    for r in &reports {
        assert!(r.passed(), "{}: findings\n{table}", r.target);
        assert_eq!(r.inputs, INPUTS);
        assert!(
            r.decoded > 0 && r.rejected > 0,
            "{}: one-sided\n{table}",
            r.target
        );
    }
}

#[test]
fn the_same_seed_gives_the_same_run() {
    let config = Config {
        inputs: 500,
        seed: 5,
        finding_dir: std::env::temp_dir(),
    };
    let a = run(Decoder::Plan, &config, &mut |_| {});
    let b = run(Decoder::Plan, &config, &mut |_| {});
    assert_eq!(
        (a.decoded, a.rejected, a.peak_alloc),
        (b.decoded, b.rejected, b.peak_alloc)
    );
}
