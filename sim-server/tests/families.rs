//! The shipped scenario families: ground truth collision-free and goal-reaching over many
//! seeds, deterministic per seed, nested communicating order, and communication-critical.

use mate_scenario::Scenario;
use mate_sim::GroundTruth;
use mate_sim::criticality::{Criticality, measure};
use std::path::Path;

const FAMILIES: [&str; 3] = ["crisscross", "red_light", "blind_corner"];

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
        for seed in 0..50 {
            let gt = GroundTruth::generate(&sc, seed).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(gt.agents.len(), sc.agent_count());
            assert_collision_free_and_goal_reaching(&gt, &sc);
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
