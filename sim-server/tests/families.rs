//! The shipped scenario families: ground truth collision-free and goal-reaching over many
//! seeds, deterministic per seed and unchanged from the published figures' ground truth,
//! nested communicating order, and communication-critical; the city's every suite seed
//! generates, and a smaller `count` is a smaller city. The platoon, held out from training
//! and tuning, is checked like the others.

use mate_scenario::Scenario;
use mate_sim::GroundTruth;
use mate_sim::criticality::{Criticality, measure};
use std::path::Path;

const FAMILIES: [&str; 5] = ["crisscross", "red_light", "blind_corner", "city", "platoon"];

fn load(name: &str) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../scenarios")
        .join(format!("{name}.yaml"));
    Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

/// Independent check, without the generator's clearance: exact footprints at every sim step
/// and half-way between steps (interpolated, as collision scoring samples them).
fn assert_collision_free_and_goal_reaching(gt: &GroundTruth, sc: &Scenario) {
    let n = gt.agents.len();
    for s2 in 0..2 * gt.steps() - 1 {
        let t = s2 as f64 * gt.dt / 2.0;
        let boxes: Vec<_> = (0..n)
            .map(|j| gt.agents[j].footprint(&gt.pose_at(j, t)))
            .collect();
        for a in 0..n {
            for b in a + 1..n {
                assert!(
                    !boxes[a].overlaps(&boxes[b]),
                    "{} seed {}: agents {a} and {b} collide at t = {t}",
                    sc.name,
                    gt.seed
                );
            }
        }
    }
    for a in &gt.agents {
        assert_eq!(a.poses.len(), gt.steps());
        if a.is_static {
            assert!(a.poses.iter().all(|p| *p == a.poses[0]));
            continue;
        }
        let arrival = a.arrival.unwrap_or(f64::INFINITY);
        assert!(
            arrival <= gt.duration() + 1e-9,
            "{} seed {}: agent {} never arrives",
            sc.name,
            gt.seed,
            a.id
        );
        // Parked at the goal from its arrival on; the route is straight.
        let last = a.poses[a.poses.len() - 1];
        let k = (arrival / gt.dt).round() as usize;
        assert!(a.poses[k..].iter().all(|p| p.distance(&last) < 1e-9));
        let first = a.poses[0];
        for p in &a.poses {
            let cross = (p.x - first.x) * first.theta.sin() - (p.y - first.y) * first.theta.cos();
            assert!(cross.abs() < 1e-6 && (p.theta - first.theta).abs() < 1e-12);
        }
    }
    // Buildings: no footprint ever inside one.
    let buildings = gt.building_boxes();
    for a in &gt.agents {
        for p in a.poses.iter().step_by(2) {
            let fp = a.footprint(p);
            assert!(
                buildings.iter().all(|b| !b.overlaps(&fp)),
                "{} seed {}: agent {} in a building",
                sc.name,
                gt.seed,
                a.id
            );
        }
    }
}

#[test]
fn ground_truth_is_collision_free_and_goal_reaching_over_many_seeds() {
    for name in FAMILIES {
        let sc = load(name);
        // The city's 100 cars make each check ~25 times the junctions'; its every suite seed
        // is generated below.
        let seeds = if name == "city" { 0..10 } else { 0..50 };
        for seed in seeds {
            let gt = GroundTruth::generate(&sc, seed).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(gt.agents.len(), sc.agent_count());
            assert_collision_free_and_goal_reaching(&gt, &sc);
        }
    }
}

/// FNV-1a of `gt.json` (`GroundTruth::to_json`) of the three published families, as
/// generated at commit f3381ba: every published figure depends on these ground truths, so a
/// change to generation (a faster index, a new region) must leave them bit-identical. Only a
/// deliberate change of the `gt.json` schema may update these numbers, after checking that
/// every pose is unchanged.
#[test]
fn published_ground_truth_is_unchanged() {
    let pinned: [(&str, u64, u64); 12] = [
        ("crisscross", 0, 0x2de2_6d05_ced7_16e7),
        ("crisscross", 1, 0x98fc_3005_7d84_fbe7),
        ("crisscross", 2, 0x07cb_be72_abcb_2cfd),
        ("crisscross", 99, 0x2899_e1b6_cf61_f5c2),
        ("red_light", 0, 0x34bf_94a2_2cc4_043f),
        ("red_light", 1, 0x0bfd_978b_202e_c870),
        ("red_light", 2, 0xbee2_7e73_e02d_fae8),
        ("red_light", 99, 0xe3cd_e53d_73f9_3937),
        ("blind_corner", 0, 0xb247_e6f7_8fd3_1f22),
        ("blind_corner", 1, 0x3021_6624_a967_d9ac),
        ("blind_corner", 2, 0x0951_cd09_8ec2_cb68),
        ("blind_corner", 99, 0x8587_4546_3dcf_af8a),
    ];
    for (name, seed, want) in pinned {
        let gt = GroundTruth::generate(&load(name), seed).unwrap_or_else(|e| panic!("{e}"));
        let got = mate_wire::fnv1a64(gt.to_json().as_bytes());
        assert_eq!(
            got, want,
            "{name} seed {seed}: {got:#018x}, pinned {want:#018x}"
        );
    }
}

/// Every seed of the city's suite generates (each in about 0.1 s in release; in debug this is
/// minutes, so only release runs it).
#[test]
#[cfg_attr(debug_assertions, ignore = "100 seeds of 100 cars: run with --release")]
fn city_generates_every_suite_seed() {
    let sc = load("city");
    assert_eq!(sc.suite.first_seed, 0);
    for seed in 0..sc.suite.episodes as u64 {
        let gt = GroundTruth::generate(&sc, seed).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(gt.agents.len(), 100);
        assert_eq!(gt.communicating(100).len(), 100);
    }
}

/// N = 10, 25, 50 at the density of 100: `--set groups.K.count=J` on every group takes the
/// first J junctions of the grid, row by row (the `grid` region), so the smaller city's
/// vehicles start and end where the full city's do around those junctions.
#[test]
fn city_at_fewer_vehicles_is_a_prefix_of_the_grid() {
    use mate_scenario::Override;
    let sc = load("city");
    assert_eq!(sc.groups.len(), 5);
    assert!(sc.groups.iter().all(|g| g.count == 20));
    for (n, junctions) in [(10, 2), (25, 5), (50, 10)] {
        // The sweep must fit the smaller city, so it is set too.
        let sets: Vec<Override> = (0..sc.groups.len())
            .map(|k| format!("groups.{k}.count={junctions}"))
            .chain([format!("communication.n_com=[1, {n}]")])
            .map(|s| s.parse().unwrap())
            .collect();
        let small = sc
            .with_overrides("city.yaml", &sets)
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(small.agent_count(), n);
        for seed in 0..3 {
            let gt = GroundTruth::generate(&small, seed).unwrap_or_else(|e| panic!("{e}"));
            assert_collision_free_and_goal_reaching(&gt, &small);
            // Every car crosses exactly one junction, one of the first `junctions` of the
            // grid (x from -80 every 40 m, five to a row; y from -60 every 40 m).
            for a in &gt.agents {
                let (p, q) = (a.poses[0], a.poses[a.poses.len() - 1]);
                let crossed: Vec<usize> = (0..20)
                    .filter(|j| {
                        let (x, y) = (-80.0 + 40.0 * (j % 5) as f64, -60.0 + 40.0 * (j / 5) as f64);
                        let (dx, dy) = (q.x - p.x, q.y - p.y);
                        let u = (((x - p.x) * dx + (y - p.y) * dy) / (dx * dx + dy * dy))
                            .clamp(0.0, 1.0);
                        (p.x + u * dx - x).hypot(p.y + u * dy - y) < 2.0
                    })
                    .collect();
                assert!(
                    crossed.len() == 1 && crossed[0] < junctions,
                    "N = {n} seed {seed}: agent {} crosses junctions {crossed:?}",
                    a.id
                );
            }
        }
    }
}

#[test]
fn shipped_families_match_the_paper() {
    let cc = load("crisscross");
    // The paper has 20 agents; 30 brings random candidates near the paper's collision rate
    // (RESULTS.md, "Calibration").
    assert_eq!(cc.agent_count(), 30);
    assert_eq!(cc.communication.n_com, vec![1, 5, 10, 15]);
    let city = load("city");
    assert_eq!(city.agent_count(), 100);
    assert_eq!(
        city.eligible_count(),
        100,
        "every car of the city may communicate"
    );
    assert_eq!(city.communication.n_com, vec![1, 10, 25, 50, 100]);
    assert_eq!(
        city.buildings().len(),
        30,
        "6 x 5 blocks around 5 x 4 junctions"
    );
    for name in ["red_light", "blind_corner"] {
        let sc = load(name);
        assert_eq!(sc.agent_count(), 8, "{name}");
        assert_eq!(sc.communication.n_com, vec![1, 2, 4, 8], "{name}");
        assert!(
            sc.groups.iter().any(|g| g.is_static()),
            "{name} has static vehicles"
        );
        assert!(
            sc.groups.iter().any(|g| g.name == "trailing"),
            "{name} has a trailing vehicle"
        );
        assert!(!sc.buildings().is_empty(), "{name} has occluding buildings");
    }
}

#[test]
fn generation_is_deterministic_per_seed() {
    for name in FAMILIES {
        let sc = load(name);
        let a = GroundTruth::generate(&sc, 7).unwrap_or_else(|e| panic!("{e}"));
        let b = GroundTruth::generate(&sc, 7).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(a.to_json(), b.to_json(), "{name}");
        let c = GroundTruth::generate(&sc, 8).unwrap_or_else(|e| panic!("{e}"));
        assert_ne!(a.agents[0].poses, c.agents[0].poses, "{name}: seeds differ");
    }
}

#[test]
fn communicating_order_is_nested_across_the_sweep() {
    for name in FAMILIES {
        let sc = load(name);
        for seed in 0..5 {
            let gt = GroundTruth::generate(&sc, seed).unwrap_or_else(|e| panic!("{e}"));
            let sweep = &gt.n_com;
            for w in sweep.windows(2) {
                let (small, large) = (gt.communicating(w[0]), gt.communicating(w[1]));
                assert_eq!(small.len(), w[0]);
                assert_eq!(&large[..w[0]], &small[..], "{name} seed {seed}");
            }
        }
    }
    // The junction families put the ego first, then the occluding truck or roadside unit.
    let gt = GroundTruth::generate(&load("red_light"), 3).unwrap_or_else(|e| panic!("{e}"));
    let order: Vec<&str> = gt
        .communicating(8)
        .iter()
        .map(|&i| gt.agents[i].group.as_str())
        .collect();
    assert_eq!(&order[..3], &["ego", "lead_truck", "waiting_car"]);
    let gt = GroundTruth::generate(&load("blind_corner"), 3).unwrap_or_else(|e| panic!("{e}"));
    let order: Vec<&str> = gt
        .communicating(2)
        .iter()
        .map(|&i| gt.agents[i].group.as_str())
        .collect();
    assert_eq!(order, ["ego", "roadside_unit"]);
}

#[test]
fn every_family_is_communication_critical() {
    for name in FAMILIES {
        let sc = load(name);
        let n_max = sc.communication.n_com.iter().copied().max().unwrap_or(1);
        let (mut alone, mut full) = (Criticality::default(), Criticality::default());
        for seed in 0..8 {
            let gt = GroundTruth::generate(&sc, seed).unwrap_or_else(|e| panic!("{e}"));
            let ego = gt.communicating(1);
            alone.add(&measure(&gt, 1, Some(&ego), 5.0));
            full.add(&measure(&gt, n_max, Some(&ego), 5.0));
        }
        // Regularly a vehicle the ego cannot see will come within 5 m of it in 2.5 s…
        assert!(alone.fraction(alone.hidden) > 0.15, "{name}: {alone:?}");
        assert_eq!(alone.hidden_seen_by_peer, 0);
        // …and usually some peer sees it.
        assert!(
            full.fraction(full.hidden_seen_by_peer) > 0.15,
            "{name}: {full:?}"
        );
        assert!(
            full.hidden_seen_by_peer as f64 > 0.7 * full.hidden as f64,
            "{name}: {full:?}"
        );
    }
}
