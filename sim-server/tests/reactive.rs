//! The reactive others on their own: with no driver, the shipped families' vehicles keep
//! their routes under the speed law (`mate_sim::drive`, `drive/idm.rs`) and do not collide
//! among themselves. Seeds from the tuning range (500,000 up), never the suites'.

use mate_scenario::Scenario;
use mate_sim::GroundTruth;
use mate_sim::drive::{ClosedLoop, Others};
use mate_sim::episode::CLOSED_LOOP_MARGIN_S;
use std::path::Path;

fn load(name: &str) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../scenarios")
        .join(format!("{name}.yaml"));
    Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

/// Over `seeds`: vehicles that collided with one another, that reached their goals, and how
/// many there were.
fn background_collisions(name: &str, seeds: std::ops::Range<u64>) -> (usize, usize, usize) {
    let sc = load(name);
    let (mut collided, mut arrived, mut vehicles) = (0, 0, 0);
    for seed in seeds {
        let gt = GroundTruth::generate(&sc, seed).unwrap_or_else(|e| panic!("{e}"));
        let mut cl = ClosedLoop::new(&gt, &[], Others::Reactive, CLOSED_LOOP_MARGIN_S);
        while !cl.finished() {
            cl.advance(&[]);
        }
        collided += cl.background_collisions();
        let mobile = || cl.truth().agents.iter().filter(|a| !a.is_static);
        arrived += mobile().filter(|a| a.arrival.is_some()).count();
        vehicles += mobile().count();
    }
    (collided, arrived, vehicles)
}

/// At most 1 % collide in every family; at the junctions at least 95 % reach their goals.
/// CrissCross's open square jams: a vehicle waiting for a crosser stands in a third one's
/// corridor, and about 60 % of them are still short of their goals when the episode ends
/// (ARCHITECTURE.md, "Closed loop").
#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "whole episodes of every family: run with --release"
)]
fn reactive_others_alone_do_not_collide_among_themselves() {
    for (name, seeds, arrive) in [
        ("crisscross", 500_000..500_010, false),
        ("blind_corner", 500_000..500_010, true),
        ("red_light", 500_000..500_010, true),
        ("city", 500_000..500_003, true),
    ] {
        let (collided, arrived, vehicles) = background_collisions(name, seeds);
        eprintln!("{name}: of {vehicles} vehicles {collided} collided, {arrived} arrived");
        assert!(
            100 * collided <= vehicles,
            "{name}: {collided} of {vehicles} collided"
        );
        if arrive {
            assert!(
                100 * arrived >= 95 * vehicles,
                "{name}: {arrived} of {vehicles} arrived"
            );
        }
    }
}
