//! The reactive others on their own: with no driver, the shipped families' vehicles keep
//! their routes under the speed law (`mate_sim::drive`, `drive/idm.rs`) and do not collide
//! among themselves; reserving their conflict zones (`drive/reservation.rs`) lets more of
//! them through CrissCross's open square. Seeds from the tuning range (500,000 up), never the
//! suites'.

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

/// Over `seeds`, with `others`: vehicles that collided with one another, that reached their
/// goals, and how many there were.
fn background(name: &str, seeds: std::ops::Range<u64>, others: Others) -> (usize, usize, usize) {
    let sc = load(name);
    let (mut collided, mut arrived, mut vehicles) = (0, 0, 0);
    for seed in seeds {
        let gt = GroundTruth::generate(&sc, seed).unwrap_or_else(|e| panic!("{e}"));
        let mut cl = ClosedLoop::new(&gt, &[], others, CLOSED_LOOP_MARGIN_S);
        while !cl.finished() {
            cl.advance(&[]);
        }
        collided += cl.background_collisions();
        let mobile = || cl.truth().agents.iter().filter(|a| !a.is_static);
        arrived += mobile().filter(|a| a.arrival.is_some()).count();
        vehicles += mobile().count();
    }
    eprintln!("{name} ({others}): of {vehicles} vehicles {collided} collided, {arrived} arrived");
    (collided, arrived, vehicles)
}

const FAMILIES: [(&str, std::ops::Range<u64>); 5] = [
    ("crisscross", 500_000..500_010),
    ("blind_corner", 500_000..500_010),
    ("red_light", 500_000..500_010),
    ("platoon", 500_000..500_010),
    ("city", 500_000..500_003),
];

/// At most 1 % collide in every family, either way; at the junctions, in the platoon and in
/// the city at least 95 % reach their goals. CrissCross's open square jams under the
/// present-speed rule (about 60 % short of their goals, ARCHITECTURE.md "Closed loop");
/// reserving, none collide and at least 85 % arrive.
#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "whole episodes of every family: run with --release"
)]
fn reactive_others_alone_do_not_collide_among_themselves() {
    for (name, seeds) in FAMILIES {
        let yielding = background(name, seeds.clone(), Others::Reactive);
        let reserving = background(name, seeds, Others::Reserving);
        for (others, (collided, arrived, vehicles)) in
            [(Others::Reactive, yielding), (Others::Reserving, reserving)]
        {
            assert!(
                100 * collided <= vehicles,
                "{name} ({others}): {collided} of {vehicles} collided"
            );
            if name != "crisscross" {
                assert!(
                    100 * arrived >= 95 * vehicles,
                    "{name} ({others}): {arrived} of {vehicles} arrived"
                );
            }
        }
        if name == "crisscross" {
            assert_eq!(reserving.0, 0, "{name}: reserving, some collided");
            assert!(
                reserving.1 > yielding.1,
                "{reserving:?} against {yielding:?}"
            );
            // 273 of 300 arrive (91 %, ARCHITECTURE.md "Closed loop"); the goal is 95.
            assert!(
                100 * reserving.1 >= 85 * reserving.2,
                "{name} (reserving): {reserving:?}"
            );
        }
    }
}

/// Reserving on more of CrissCross's tuning seeds than the test above: none collide, and the
/// share that arrives holds beyond the seeds it was measured on (ARCHITECTURE.md "Closed
/// loop": 2,414 of 2,700).
#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "whole episodes of every family: run with --release"
)]
fn reserving_others_flow_on_ninety_more_crisscross_seeds() {
    let (collided, arrived, vehicles) =
        background("crisscross", 500_010..500_100, Others::Reserving);
    assert_eq!(collided, 0, "{collided} of {vehicles} collided");
    assert!(
        100 * arrived >= 85 * vehicles,
        "{arrived} of {vehicles} arrived"
    );
}
