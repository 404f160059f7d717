//! The engine against the in-process reference run, its observers and its cache replay, on
//! four cars and a fixed forecast.

use super::*;
use crate::drive::DriveRules;
use crate::explain::{self, Decision, InstanceKey};
use crate::record::ReplyTally;
use mate_agent::forecaster::ForecasterError;
use mate_exchange::choice::RouteRule;
use mate_sim::scoring::ORACLE_COST;
use mate_wire::Pose2;
use mate_wire::{BevGrid, Class};

/// A forecaster that always sees one car 8 m ahead and 2 m left: cheap and deterministic,
/// yet it gives every contributor a different cost per candidate.
struct Fixed(Forecast);

impl ForecastModel for Fixed {
    fn predict(&self, _: &[f32]) -> Result<Forecast, ForecasterError> {
        Ok(self.0.clone())
    }
}

pub(crate) fn model() -> Arc<dyn ForecastModel> {
    let grid = BevGrid::default();
    let cells = grid.cells();
    let mut labels = vec![Class::Null as u8; 5 * cells];
    for t in 0..5 {
        grid.fill_box(
            &Pose2::new(8.0, 2.0, 0.3),
            4.5,
            1.8,
            Class::Allo as u8,
            &mut labels[t * cells..(t + 1) * cells],
        );
    }
    Arc::new(Fixed(Forecast::from_labels(grid, &labels).unwrap()))
}

pub(crate) const FOUR_CARS: &str = "
timing: {duration: 8}
communication: {n_com: [1, 3]}
groups:
  - {name: traffic, kind: car, count: 4, speed: [6, 9], start: {circle: {center: [0, 0], radius: 25}}, goal: {across: {center: [0, 0], radius: 25, spread_deg: 60}}}
";

#[test]
fn per_planner_follows_the_order_of_all() {
    for (i, p) in Planner::ALL.into_iter().enumerate() {
        assert_eq!(p as usize, i, "{p:?}");
    }
    let names = PerPlanner::from_fn(Planner::name);
    assert!(names.iter().all(|(p, &name)| names[p] == name));
}

pub(crate) fn four_cars(sweep: Vec<usize>) -> (Scenario, Engine) {
    let sc = Scenario::from_str(FOUR_CARS, "four.yaml").unwrap();
    let engine = Engine::new(
        sc.clone(),
        sweep,
        model(),
        PlannerConfig::default(),
        ORACLE_COST,
    )
    .unwrap();
    (sc, engine)
}

#[test]
fn mate_matches_the_reference_run_and_ablations_are_paired() {
    let (sc, engine) = four_cars(vec![3, 1]);
    assert_eq!(engine.sweep, vec![1, 3]);
    let seed = 7;
    let rec = engine.episode(seed).unwrap();
    assert!(!rec.instances.is_empty());
    for (pos, n) in [(0, 1), (1, 3)] {
        let reference =
            crate::reference::run(&sc, 1, seed, n, &engine.vehicle_cfg, model(), &mut |_| {})
                .unwrap();
        let ours: Vec<_> = rec
            .instances
            .iter()
            .filter_map(|i| Some((i.frame, i.vehicle, i.outcome(pos, Planner::Mate)?.top1)))
            .collect();
        let theirs: Vec<_> = reference
            .instances
            .iter()
            .map(|i| (i.frame, i.vehicle, i.score.top1))
            .collect();
        assert_eq!(ours, theirs, "n_com {n}");
        assert!(!ours.is_empty());
    }
    for inst in &rec.instances {
        // At n_com = 1 nobody answers, so exchange equals the ego alone.
        if let Some(at_1) = inst.at(0) {
            assert_eq!(at_1.replies, 0);
            assert_eq!(
                at_1.outcomes[Planner::Mate],
                at_1.outcomes[Planner::EgoOnly]
            );
        }
        // A top-1 collision names the group it hit (the only one here).
        for planned in inst.per_n_com.iter().flatten() {
            for outcome in planned.outcomes.values() {
                let expected = outcome.top1.then(|| "traffic".to_string());
                assert_eq!(outcome.partner, expected);
            }
        }
    }
    assert!(rec.seconds.instances as usize == rec.instances.len());
}

/// (frame, vehicle, mate's top-1 collision, replies) of every instance.
type Figures = Vec<(u32, u32, bool, u32)>;

/// Episode 7 of the four cars under `sets`, here and in the in-process reference run at
/// n_com = 3: (frame, vehicle, mate's top-1 collision, replies) of every instance, and the
/// replies fused in all.
fn here_and_in_the_reference_run(sets: &[&str], planner: PlannerConfig) -> (Figures, Figures) {
    let (sc, _) = four_cars(vec![1, 3]);
    let sets: Vec<_> = sets.iter().map(|s| s.parse().unwrap()).collect();
    let sc = sc.with_overrides("four.yaml", &sets).unwrap();
    let engine = Engine::new(sc.clone(), vec![1, 3], model(), planner, ORACLE_COST).unwrap();
    let seed = 7;
    let rec = engine.episode(seed).unwrap();
    let reference =
        crate::reference::run(&sc, 1, seed, 3, &engine.vehicle_cfg, model(), &mut |_| {}).unwrap();
    let ours = rec
        .instances
        .iter()
        .filter_map(|i| {
            let at = i.at(1)?;
            Some((
                i.frame,
                i.vehicle,
                at.outcomes[Planner::Mate].top1,
                at.replies,
            ))
        })
        .collect();
    let theirs = reference
        .instances
        .iter()
        .map(|i| (i.frame, i.vehicle, i.score.top1, i.replies))
        .collect();
    (ours, theirs)
}

/// Episode `seed` run by `writer` into a fresh cache entry, and that entry replayed by
/// `reader`; the cache directory (named after `name`) is removed.
fn written_and_replayed(
    sc: &Scenario,
    writer: &Engine,
    reader: &Engine,
    seed: u64,
    name: &str,
) -> (EpisodeRecord, EpisodeRecord) {
    let dir = std::env::temp_dir().join(format!("mate-cache-{name}-{}", std::process::id()));
    let planner = &writer.config().planner;
    let key = crate::cache::Key::new(sc, "model", 3, planner, ORACLE_COST).unwrap();
    let (cache, _) = crate::cache::Cache::open(&dir, &key).unwrap();
    let mut entry_writer = cache.writer(seed).unwrap();
    let written = writer
        .run(seed, &mut |i| {
            entry_writer.add(i).unwrap();
            ControlFlow::Continue(())
        })
        .unwrap();
    entry_writer.finish(&written.confusion).unwrap();
    let mut entry = cache.reader(seed).unwrap().expect("the entry");
    let replayed = reader.replay(seed, &mut entry, &|| false).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    (written, replayed)
}

/// The default planner with f32 replies.
fn f32_replies() -> PlannerConfig {
    PlannerConfig {
        reply_encoding: mate_planner::ReplyEncoding::F32,
        ..Default::default()
    }
}

fn replies(instances: &Figures) -> u32 {
    instances.iter().map(|i| i.3).sum()
}

#[test]
fn a_lossy_late_link_drops_the_same_replies_here_as_in_the_reference_run() {
    let lossy = [
        "conditions.link.loss=0.25",
        "conditions.link.latency_ms=60",
        "conditions.link.jitter_ms=100",
    ];
    let (ours, theirs) = here_and_in_the_reference_run(&lossy, PlannerConfig::default());
    assert_eq!(ours, theirs);
    // Some replies were lost or late, and none was invented.
    let (ideal, _) = here_and_in_the_reference_run(&[], PlannerConfig::default());
    assert!(
        replies(&ours) < replies(&ideal),
        "{} of {}",
        replies(&ours),
        replies(&ideal)
    );
    assert!(replies(&ours) > 0);
}

#[test]
fn a_send_budget_drops_the_same_replies_here_as_in_the_reference_run() {
    // An f32 reply is about 9.6 kB: at 40 kB/s a peer's second reply of a frame would wait
    // 240 ms, past the 200 ms deadline (at n_com = 3 a peer answers at most two egos).
    let (ours, theirs) =
        here_and_in_the_reference_run(&["conditions.link.send_budget_bps=40000"], f32_replies());
    assert_eq!(ours, theirs);
    let (ideal, _) = here_and_in_the_reference_run(&[], f32_replies());
    assert!(replies(&ours) < replies(&ideal) && replies(&ours) > 0);
}

#[test]
fn noisy_poses_and_a_degraded_lidar_give_the_reference_run_figures_with_either_fusion() {
    let noisy = [
        "conditions.pose_noise.sigma_m=1.0",
        "conditions.pose_noise.sigma_deg=5",
        "conditions.lidar.range_m=12",
        "conditions.lidar.dropout=0.3",
        "conditions.lidar.spurious=0.05",
    ];
    for pose_uncertainty in [true, false] {
        let planner = PlannerConfig {
            pose_uncertainty,
            ..Default::default()
        };
        let (ours, theirs) = here_and_in_the_reference_run(&noisy, planner);
        assert_eq!(ours, theirs, "pose uncertainty {pose_uncertainty}");
        assert!(replies(&ours) > 0);
    }
}

/// Every reply decoded from a coarse encoding, as the ego's node decodes it; under a send
/// budget that an f32 reply overruns and a compact one does not.
#[test]
fn compact_replies_give_the_reference_run_figures_and_fit_a_budget_f32_does_not() {
    let coarse = PlannerConfig {
        reply_encoding: "q3+zstd".parse().unwrap(),
        ..Default::default()
    };
    let (ours, theirs) = here_and_in_the_reference_run(&[], coarse);
    assert_eq!(ours, theirs);
    let budget = ["conditions.link.send_budget_bps=40000"];
    let (ours, theirs) = here_and_in_the_reference_run(&budget, coarse);
    assert_eq!(ours, theirs);
    let (f32_ours, _) = here_and_in_the_reference_run(&budget, f32_replies());
    let (ideal, _) = here_and_in_the_reference_run(&[], coarse);
    assert!(replies(&f32_ours) < replies(&ours));
    assert_eq!(replies(&ours), replies(&ideal));
}

/// The cache keeps f32 replies, so a compact encoding replayed from an f32 run's entry equals
/// that encoding computed from scratch, and the record counts its bytes.
#[test]
fn a_cache_written_with_f32_replies_replays_a_compact_encoding() {
    let (sc, _) = four_cars(vec![1, 3]);
    let f32_engine =
        Engine::new(sc.clone(), vec![1, 3], model(), f32_replies(), ORACLE_COST).unwrap();
    let compact = Engine::new(
        sc.clone(),
        vec![1, 3],
        model(),
        PlannerConfig {
            reply_encoding: "q4+zstd".parse().unwrap(),
            ..Default::default()
        },
        ORACLE_COST,
    )
    .unwrap();
    let seed = 7;
    let (written, replayed) = written_and_replayed(&sc, &f32_engine, &compact, seed, "encoding");
    let computed = compact.episode(seed).unwrap();
    assert_eq!(replayed.instances, computed.instances);
    assert_eq!(replayed.replies, computed.replies);
    let (f32_bytes, compact_bytes) = (written.replies.mean_bytes(), computed.replies.mean_bytes());
    assert_eq!(written.replies.replies, computed.replies.replies);
    assert!(compact_bytes.unwrap() < f32_bytes.unwrap() / 4.0);
}

/// An empty cache for `engine`'s inputs in a directory of its own (named after `name`).
fn fresh_cache(
    sc: &Scenario,
    engine: &Engine,
    name: &str,
) -> (crate::cache::Cache, std::path::PathBuf) {
    let dir = std::env::temp_dir().join(format!("mate-cache-{name}-{}", std::process::id()));
    let planner = &engine.config().planner;
    let key = crate::cache::Key::new(sc, "model", 3, planner, engine.oracle_cost()).unwrap();
    (crate::cache::Cache::open(&dir, &key).unwrap().0, dir)
}

#[test]
fn an_episode_replayed_from_the_cache_equals_the_run_that_wrote_it() {
    let (sc, engine) = four_cars(vec![1, 3]);
    let (cache, dir) = fresh_cache(&sc, &engine, "replay");
    let seed = 7;
    let mut writer = cache.writer(seed).unwrap();
    let run = engine
        .run(seed, &mut |i| {
            writer.add(i).unwrap();
            ControlFlow::Continue(())
        })
        .unwrap();
    assert!(!cache.has(seed), "visible only once finished");
    writer.finish(&run.confusion).unwrap();
    let mut entry = cache.reader(seed).unwrap().expect("the entry");
    let replayed = engine.replay(seed, &mut entry, &|| false).unwrap();
    assert!(
        run.instances
            .iter()
            .any(|i| i.at(1).is_some_and(|p| p.replies > 0))
    );
    assert_eq!(replayed.instances, run.instances);
    assert_eq!(replayed.confusion, run.confusion);
    assert_eq!(replayed.rank_curve, run.rank_curve);
    let s = replayed.seconds;
    assert_eq!(
        (s.instances, s.cached_instances, s.agent_frames),
        (run.seconds.instances, run.seconds.instances, 0)
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A damaged entry (here cut in half, as by a full disk) is not an error of the evaluation:
/// the episode runs again, gives the figures of an undamaged run and rewrites the entry.
#[test]
fn a_damaged_cache_entry_is_run_again_and_rewritten() {
    let (sc, engine) = four_cars(vec![1, 3]);
    let (cache, dir) = fresh_cache(&sc, &engine, "damaged");
    let seed = 7;
    let (first, replayed) = crate::cached_episode(&engine, seed, Some(&cache), &|| false).unwrap();
    assert!(!replayed && !first.instances.is_empty());
    let path = cache
        .reader(seed)
        .unwrap()
        .expect("the entry")
        .path()
        .to_owned();
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let mut entry = cache.reader(seed).unwrap().expect("the damaged entry");
    let err = engine.replay(seed, &mut entry, &|| false).unwrap_err();
    assert!(matches!(err, crate::EvalError::CacheEntry { .. }), "{err}");
    let (again, replayed) = crate::cached_episode(&engine, seed, Some(&cache), &|| false).unwrap();
    assert!(!replayed, "the damaged entry is run, not replayed");
    assert_eq!(again.instances, first.instances);
    let (third, replayed) = crate::cached_episode(&engine, seed, Some(&cache), &|| false).unwrap();
    assert!(replayed, "the rewritten entry replays");
    assert_eq!(third.instances, first.instances);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The cache keeps the replies as answered, so a run with the plain fusion replayed from a
/// pose-aware run's entry equals the plain run computed from scratch.
#[test]
fn under_pose_noise_a_cache_written_with_one_fusion_replays_the_other() {
    let (sc, _) = four_cars(vec![1, 3]);
    let noisy = [
        "conditions.pose_noise.sigma_m=1",
        "conditions.pose_noise.sigma_deg=5",
    ]
    .map(|s| s.parse().unwrap());
    let sc = sc.with_overrides("four.yaml", &noisy).unwrap();
    let engine = |pose_uncertainty| {
        let planner = PlannerConfig {
            pose_uncertainty,
            ..Default::default()
        };
        Engine::new(sc.clone(), vec![1, 3], model(), planner, ORACLE_COST).unwrap()
    };
    let (aware, plain) = (engine(true), engine(false));
    let seed = 7;
    let (_, replayed) = written_and_replayed(&sc, &aware, &plain, seed, "pose");
    assert_eq!(replayed.instances, plain.episode(seed).unwrap().instances);
}

#[test]
fn an_observer_sees_every_scored_instance_and_can_stop_the_episode() {
    let (_, engine) = four_cars(vec![1, 3]);
    let whole = engine.episode(7).unwrap();
    let mut seen = Vec::new();
    let stopped = engine
        .run(7, &mut |i| {
            seen.push(i.row.clone());
            if seen.len() == 3 {
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            }
        })
        .unwrap();
    assert_eq!(seen, whole.instances[..3]);
    assert_eq!(stopped.instances, seen);
}

#[test]
fn an_explained_instance_shows_the_decisions_the_episode_scored() {
    let (_, engine) = four_cars(vec![1, 3]);
    let seed = 7;
    let rec = engine.episode(seed).unwrap();
    // An instance with replies at n_com = 3, so peers show among the contributors.
    let inst = rec
        .instances
        .iter()
        .find(|i| i.at(1).is_some_and(|at| at.replies > 0))
        .expect("an instance with replies");
    let key = InstanceKey {
        frame: inst.frame,
        vehicle: Some(inst.vehicle),
    };
    let decisions = explain::decisions(&engine, seed, key).unwrap();
    for (pos, n) in [(0, 1), (1, 3)] {
        let Some(planned) = inst.at(pos) else {
            continue;
        };
        let at_n: Vec<&Decision> = decisions.iter().filter(|d| d.n_com == n).collect();
        // Every planner with a fused cost, once; keep speed has none.
        let planners: Vec<Planner> = at_n.iter().map(|d| d.planner).collect();
        let expected: Vec<Planner> = Planner::ALL
            .into_iter()
            .filter(|&p| p != Planner::KeepSpeed)
            .collect();
        assert_eq!(planners, expected, "n_com {n}");
        for d in at_n {
            assert_eq!(d.best[0].collides, planned.outcomes[d.planner].top1);
            let peers = if d.planner == Planner::EgoOnly {
                0
            } else {
                planned.replies as usize
            };
            assert_eq!(d.contributors.len(), 1 + peers, "{:?}", d.planner);
            assert!(d.contributors[0].0.starts_with("own map"));
        }
    }
    // A vehicle that never plans there has nothing to explain.
    let none = InstanceKey {
        frame: 0,
        vehicle: Some(inst.vehicle),
    };
    assert!(explain::decisions(&engine, seed, none).unwrap().is_empty());
}

#[test]
fn driving_mate_here_drives_the_reference_run_and_every_planner_drives() {
    use crate::drive::Driver;
    use mate_sim::drive::Others;
    let (sc, engine) = four_cars(vec![1, 3]);
    let seed = 7;
    for others in Others::ALL {
        let run = crate::reference::Run {
            scenario: &sc,
            episodes: 1,
            seed,
            n_com: 3,
            closed_loop: Some(others),
        };
        let reference =
            crate::reference::run_until(&run, &engine.vehicle_cfg, model(), &|| false, &mut |_| {})
                .unwrap();
        let rules = DriveRules {
            others,
            route: RouteRule::Prefer,
        };
        let ours = engine.drive(seed, 3, Driver::MATE, rules).unwrap();
        assert_eq!(reference.drives.len(), 1);
        assert_eq!(ours.outcomes, reference.drives[0].outcomes, "{others}");
        assert_eq!(ours.outcomes.len(), 3, "three mobile drivers");
        let (shared, sharing) = engine.drive_all(seed, 3, &Driver::ALL, rules).unwrap();
        for (driver, together) in Driver::ALL.into_iter().zip(&shared) {
            let run = engine.drive(seed, 3, driver, rules).unwrap();
            assert_eq!(run.outcomes.len(), 3, "{driver}");
            for o in &run.outcomes {
                assert!((0.0..=1.0).contains(&o.route_completion), "{driver}: {o:?}");
                assert!(o.route_completion > 0.0, "{driver} drove: {o:?}");
            }
            // Driving every planner at once in shared frames changes nothing for any of them.
            assert_eq!(together, &run, "{others}: {driver}");
        }
        let gt = mate_sim::GroundTruth::generate(&sc, seed).unwrap();
        let frames = mate_sim::episode::Episode::new(gt, 3, Some(others)).frames();
        assert_eq!(sharing.driver_frames, Driver::ALL.len() * frames);
        assert!(
            sharing.stepped_frames < sharing.driver_frames,
            "{others}: the drivers share their first frames ({sharing:?})"
        );
    }
}

#[test]
fn an_exchange_of_one_planners_replies_fuses_to_that_planners_plan_from_every_reply() {
    // What a closed-loop driver computes (`Wanted::For`) against what the tables score
    // (`Wanted::All`): with compact replies, and with noisy poses, whose decoding and
    // widening touch every reply.
    let mut compared = 0;
    for sets in [
        vec![],
        vec!["conditions.pose_noise.sigma_m=0.5".parse().unwrap()],
    ] {
        let (sc, _) = four_cars(vec![1, 3]);
        let sc = sc.with_overrides("four.yaml", &sets).unwrap();
        let engine = Engine::new(
            sc,
            vec![1, 3],
            model(),
            PlannerConfig::default(),
            ORACLE_COST,
        )
        .unwrap();
        let mut episode = engine.start(7).unwrap();
        let (mut responder, mut edt) = (Responder::new(), DistanceTransform::new());
        let mut tally = ReplyTally::default();
        for k in 0..episode.gt().frames() {
            let queries = episode.observe(k, &mut 0).unwrap();
            engine
                .build_perfect_maps(&mut episode, k, &mut edt)
                .unwrap();
            let contributors = episode.contributors(k);
            for (slot, query) in queries {
                let Some(ego) = &contributors[slot] else {
                    continue;
                };
                let dict = engine.set.get(DictionaryId(query.dictionary)).unwrap();
                let pose = query.pose.pose();
                let mut received = |wanted| {
                    let exchange = engine.exchange(
                        dict,
                        slot,
                        &pose,
                        ego,
                        &contributors,
                        &mut responder,
                        wanted,
                    );
                    engine
                        .as_received(&exchange, k, &mut tally)
                        .unwrap()
                        .into_owned()
                };
                let all = received(Wanted::All);
                let heard = all.heard(episode.comm().len());
                let fused = engine.fuse(&all, 3, heard).unwrap();
                for planner in Planner::ALL {
                    let one = received(Wanted::For(planner));
                    let plan = engine.fuse_one(&one, planner, heard).unwrap();
                    assert_eq!(plan, fused.plans[planner], "{planner:?} at frame {k}");
                    compared += 1;
                }
            }
        }
    }
    assert!(compared > 100, "{compared} plans compared");
}

/// The cache's [`FORMAT`](crate::cache::FORMAT) and the digest of what it keeps of
/// episode 7 of the four cars (every reply of every exchange, and which candidates collide).
/// The cache's key names inputs, not code: a change to the code that produces the replies
/// (maps, sampling, self-exclusion, the responder, the collision check) changes the digest
/// without changing the key, and would replay stale entries. Bump `FORMAT` with it and record
/// the new digest here.
const CACHED_OF_FORMAT: (u32, u64) = (3, 0xa6b0_1737_5902_ca02);

#[test]
fn the_cache_format_changes_with_what_the_cache_keeps() {
    let (_, engine) = four_cars(vec![1, 3]);
    let mut kept = Vec::new();
    let mut push = |reply: &mate_planner::Reply| {
        for v in reply.cost().iter().chain(reply.entropy()) {
            kept.extend_from_slice(&v.to_bits().to_le_bytes());
        }
    };
    let mut collides = Vec::new();
    engine
        .run(7, &mut |i: &Instance| {
            let ex = i.exchange;
            push(&ex.own.footprint);
            push(&ex.own.off);
            push(&ex.own_perfect);
            for p in &ex.peers {
                push(&p.forecast.footprint);
                push(&p.forecast.off);
                push(&p.perfect);
            }
            collides.extend(i.truth.collides.iter().map(|&c| c as u8));
            ControlFlow::Continue(())
        })
        .unwrap();
    assert!(!collides.is_empty());
    kept.extend(collides);
    let digest = mate_planner::dictionary::fnv1a64(&kept);
    assert_eq!(
        (crate::cache::FORMAT, digest),
        CACHED_OF_FORMAT,
        "what the cache keeps changed: bump cache::FORMAT and record {digest:#018x} here"
    );
}
