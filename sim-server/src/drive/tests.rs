use super::*;
use crate::profile::SpeedProfile;
use mate_planner::{DictionarySet, DictionarySetParams};
use mate_scenario::{AgentKind, Scenario};
use mate_wire::pose::wrap_angle;
use std::sync::OnceLock;

const DT: f64 = 0.1;

fn set() -> &'static DictionarySet {
    static SET: OnceLock<DictionarySet> = OnceLock::new();
    SET.get_or_init(|| DictionarySet::new(DictionarySetParams::default()).unwrap())
}

/// A mobile (or static) agent of a hand-made ground truth; its arrival as `assemble` finds it.
fn agent(id: usize, kind: AgentKind, is_static: bool, poses: Vec<Pose2>) -> Agent {
    let (length, width) = kind.footprint();
    let last = poses[poses.len() - 1];
    let arrival = (!is_static).then(|| {
        poses
            .iter()
            .position(|p| p.distance(&last) < 1e-9)
            .unwrap_or(poses.len() - 1) as f64
            * DT
    });
    Agent {
        id,
        kind,
        group: format!("g{id}"),
        length,
        width,
        communicating: true,
        comm_rank: Some(id),
        is_static,
        arrival,
        poses,
    }
}

fn car(id: usize, poses: Vec<Pose2>) -> Agent {
    agent(id, AgentKind::Car, false, poses)
}

fn parked_car(id: usize, at: Pose2, steps: usize) -> Agent {
    agent(id, AgentKind::Car, true, vec![at; steps])
}

/// `steps` poses of a straight drive from `start` along its heading under `profile`.
fn drive(start: Pose2, profile: &SpeedProfile, steps: usize) -> Vec<Pose2> {
    let (c, s) = (start.theta.cos(), start.theta.sin());
    (0..steps)
        .map(|k| {
            let d = profile.distance(k as f64 * DT);
            Pose2::new(start.x + c * d, start.y + s * d, start.theta)
        })
        .collect()
}

/// Constant `speed` from `depart` seconds on, for `length` metres.
fn constant(start: Pose2, speed: f64, depart: f64, length: f64, steps: usize) -> Vec<Pose2> {
    drive(
        start,
        &SpeedProfile::new(depart, f64::INFINITY, vec![speed], length),
        steps,
    )
}

fn world(agents: Vec<Agent>) -> GroundTruth {
    GroundTruth {
        scenario: "hand".into(),
        seed: 0,
        dt: DT,
        frame_dt: 0.5,
        t_past: 5,
        t_future: 5,
        radio_range: 60.0,
        n_com: vec![1],
        sensors: Default::default(),
        extent: Default::default(),
        agents,
        buildings: vec![],
    }
}

fn run_to_end(cl: &mut ClosedLoop) {
    while !cl.finished() {
        cl.advance(&[]);
    }
}

fn same(a: &Pose2, b: &Pose2, tol: f64) -> bool {
    a.distance(b) <= tol && wrap_angle(a.theta - b.theta).abs() <= tol
}

#[test]
fn others_parse_print_and_serialise_by_name() {
    for o in Others::ALL {
        assert_eq!(o.to_string().parse::<Others>(), Ok(o));
        assert_eq!(
            serde_json::to_string(&o).unwrap(),
            format!("\"{}\"", o.name())
        );
    }
    assert_eq!("reactive".parse(), Ok(Others::Reactive));
    let e = "idm".parse::<Others>().unwrap_err().to_string();
    assert!(e.contains("`idm`") && e.contains("non-reactive"), "{e}");
}

#[test]
fn one_frame_of_a_plan_ends_at_its_third_waypoint() {
    let start = Pose2::new(3.0, -2.0, 0.4);
    let gt = world(vec![car(0, constant(start, 10.5, 0.0, 150.0, 121))]);
    let mut replayed = ClosedLoop::new(&gt, &[0], Others::NonReactive, 5.0);
    for _ in 0..4 {
        replayed.advance(&[]);
    }
    assert_eq!(replayed.frame(), 4);
    let origin = replayed.truth().pose_at_frame(0, 4);
    assert_eq!(origin, gt.agents[0].poses[20]);
    let d = set().for_speed(replayed.speed(0));
    assert_eq!(d.initial_speed(), 10.5);
    for i in [0, 7, 15, 16, 45, 62, 79] {
        let mut cl = replayed.clone();
        cl.advance(&[(0, d, i)]);
        let poses = &cl.truth().agents[0].poses;
        let want = origin.compose(&d.waypoint(i, 2).pose);
        assert!(same(&poses[25], &want, 1e-12), "candidate {i}");
        for j in 1..=5 {
            let at = origin.compose(&d.pose_at(i, j as f64 * DT));
            assert!(same(&poses[20 + j], &at, 1e-12), "candidate {i} step {j}");
        }
        assert!(cl.drives(0));
    }
}

#[test]
fn a_plan_goes_on_from_the_speed_the_vehicle_has() {
    let start = Pose2::new(3.0, -2.0, 0.4);
    let gt = world(vec![car(0, constant(start, 10.2, 0.0, 150.0, 121))]);
    let mut cl = ClosedLoop::new(&gt, &[0], Others::NonReactive, 5.0);
    for _ in 0..4 {
        cl.advance(&[]);
    }
    let origin = cl.truth().pose_at_frame(0, 4);
    let d = set().for_speed(cl.speed(0));
    assert_eq!(d.initial_speed(), 10.5);
    let mut motion = d.motion(7);
    motion.initial_speed = cl.speed(0);
    cl.advance(&[(0, d, 7)]);
    let poses = &cl.truth().agents[0].poses;
    for j in 1..=5 {
        let at = origin.compose(&motion.pose_at(j as f64 * DT));
        assert!(same(&poses[20 + j], &at, 1e-9), "step {j}");
    }
    assert!((cl.speed(0) - motion.state_at(0.5).speed).abs() < 1e-9);
}

#[test]
fn a_driver_waits_at_its_start_until_its_ground_truth_departs() {
    let start = Pose2::new(0.0, 0.0, 0.0);
    // Waits 3 s, then drives: it first moves in the step after 3.0 s.
    let gt = world(vec![car(0, constant(start, 8.0, 3.0, 100.0, 130))]);
    let mut cl = ClosedLoop::new(&gt, &[0], Others::NonReactive, 5.0);
    let mut first = None;
    for k in 0..10 {
        if cl.drives(0) && first.is_none() {
            first = Some(k);
        }
        cl.advance(&[]);
    }
    // Frame 6 (t = 3.0 s) is the first whose frame it moves in.
    assert_eq!(first, Some(6));
}

#[test]
fn plan_after_plan_of_keep_speed_reproduces_the_dictionary_then_parks() {
    let start = Pose2::new(-20.0, 5.0, 0.7);
    let gt = world(vec![car(0, constant(start, 10.5, 0.0, 150.0, 161))]);
    let mut cl = ClosedLoop::new(&gt, &[0], Others::NonReactive, 5.0);
    let d = set().for_speed(10.5);
    assert_eq!(d.initial_speed(), 10.5);
    for m in 1..=5 {
        cl.advance(&[(0, d, 0)]);
        let now = cl.truth().pose_at_frame(0, m);
        let want = start.compose(&d.waypoint(0, 3 * m - 1).pose);
        assert!(same(&now, &want, 1e-9), "frame {m}");
        // The prediction: the last step's speed and yaw rate, held.
        let ahead = cl.truth().agents[0].poses[5 * m + 5];
        assert!(same(
            &ahead,
            &now.compose(&Pose2::new(5.25, 0.0, 0.0)),
            1e-9
        ));
    }
    while !cl.finished() {
        let plan = cl.drives(0).then_some((0, d, 0));
        cl.advance(plan.as_slice());
    }
    let [o] = cl.outcome().try_into().unwrap();
    assert!(o.success && o.collision.is_none(), "{o:?}");
    assert_eq!(o.route_completion, 1.0);
    let (t, gt_t) = (o.time_to_goal_s.unwrap(), o.gt_arrival_s.unwrap());
    assert!(t <= gt_t && t >= gt_t - 0.2, "{t} vs {gt_t}");
    assert_eq!(
        *cl.truth().agents[0].poses.last().unwrap(),
        cl.route(0).goal
    );
    assert_eq!(o.min_ttc_s, None);
    assert!(o.comfort.max_abs_jerk < 1e-6 && o.comfort.hard_brakes == 0);
    // The mean over moving steps, the last (partial) one included.
    assert!((cl.route(0).cruise_speed - 10.5).abs() < 0.05);
}

const CROSSING: &str = "
timing: {duration: 10}
groups:
  - {name: east, kind: car, speed: [8, 12], speed_change_every: 2, start: {point: [-40, 0]}, goal: {point: [40, 0]}}
  - {name: north, kind: car, speed: [8, 12], start: {point: [0, -40]}, goal: {point: [0, 40]}, pace: {with: east, at: [0, 0], offset: [-1.5, 1.5]}}
  - {name: west, kind: car, speed: [6, 9], delay: [0, 2], start: {point: [40, 10]}, goal: {point: [-30, 10]}}
  - {name: walker, kind: pedestrian, speed: [1, 1.5], start: {point: [-10, -8]}, goal: {point: [-10, -18]}}
  - {name: post, kind: infrastructure, start: {point: [15, -15]}}
";

#[test]
fn without_plans_non_reactive_replays_the_ground_truth_exactly() {
    let sc = Scenario::from_str(CROSSING, "crossing.yaml").unwrap();
    for seed in 0..3 {
        let gt = GroundTruth::generate(&sc, seed).unwrap();
        let mut cl = ClosedLoop::new(&gt, &[0, 1, 4], Others::NonReactive, 3.0);
        assert_eq!(cl.drivers(), &[0, 1], "the static post cannot drive");
        let horizon = (gt.t_future + 1) * gt.frame_steps();
        loop {
            let known = cl.frame() * gt.frame_steps() + horizon;
            for (a, b) in cl.truth().agents.iter().zip(&gt.agents) {
                for (k, p) in a.poses.iter().enumerate().take(known + 1) {
                    assert_eq!(
                        *p,
                        b.poses[k.min(gt.steps() - 1)],
                        "agent {} step {k}",
                        a.id
                    );
                }
            }
            if cl.finished() {
                break;
            }
            cl.advance(&[]);
        }
        assert_eq!(cl.truth().steps(), gt.steps() + 30);
        for o in cl.outcome() {
            assert!(o.success && o.collision.is_none(), "seed {seed}: {o:?}");
            assert_eq!(o.time_to_goal_s, o.gt_arrival_s);
            assert_eq!(o.route_completion, 1.0);
        }
        for (a, b) in cl.truth().agents.iter().zip(&gt.agents) {
            assert_eq!(a.arrival, b.arrival);
        }
    }
}

#[test]
fn reactive_others_reach_their_goals_on_an_empty_road() {
    // Parallel lanes, changing speeds and late departures; agent 0 drives but never plans.
    let steps = 151;
    let lane = |id: usize, depart: f64, speeds: Vec<f64>| {
        let start = Pose2::new(0.0, 8.0 * id as f64, 0.0);
        car(
            id,
            drive(start, &SpeedProfile::new(depart, 2.0, speeds, 90.0), steps),
        )
    };
    let gt = world(vec![
        lane(0, 0.0, vec![9.0]),
        lane(1, 0.0, vec![6.0, 12.0, 8.0, 10.0, 9.0, 11.0, 12.0]),
        lane(2, 1.5, vec![12.0, 7.0, 9.0, 12.0, 8.0, 10.0, 12.0]),
        lane(3, 3.0, vec![10.0, 10.0, 12.0, 12.0, 12.0, 12.0, 12.0]),
        agent(
            4,
            AgentKind::Pedestrian,
            false,
            constant(Pose2::new(0.0, -10.0, 0.0), 1.2, 0.0, 12.0, steps),
        ),
    ]);
    let mut cl = ClosedLoop::new(&gt, &[0], Others::Reactive, 10.0);
    while !cl.finished() {
        cl.advance(&[]);
        // Nobody leaves before its ground truth does.
        assert_eq!(cl.truth().agents[3].poses[29], gt.agents[3].poses[0]);
    }
    let truth = cl.truth();
    for a in &truth.agents {
        let route = cl.route(a.id);
        assert_eq!(*a.poses.last().unwrap(), route.goal, "agent {}", a.id);
        let arrival = a.arrival.unwrap();
        assert!(arrival <= truth.duration(), "agent {} at {arrival}", a.id);
        assert!(arrival >= gt.agents[a.id].arrival.unwrap() - 1.0);
        // The route is the ground truth's straight segment.
        assert!(a.poses.iter().all(|p| (p.y - route.start.y).abs() < 1e-9));
    }
    assert!(cl.outcome()[0].success);
}

#[test]
fn the_reactive_follower_stops_behind_a_stopped_car() {
    let steps = 201;
    for (speed, gap) in [
        (12.0, 15.0),
        (12.0, 25.0),
        (12.0, 45.0),
        (6.0, 8.0),
        (15.0, 25.0),
    ] {
        for waiting in [false, true] {
            // Bumper to bumper `gap` metres at t = 0; the ground truth drives through it.
            let follower = car(
                1,
                constant(Pose2::new(0.0, 0.0, 0.0), speed, 0.0, 150.0, steps),
            );
            let at = Pose2::new(4.5 + gap, 0.0, 0.0);
            let ahead = if waiting {
                // Waits until 9 s, then leaves at 6 m/s for beyond the follower's goal.
                car(0, constant(at, 6.0, 9.0, 200.0, steps))
            } else {
                parked_car(0, at, steps)
            };
            let gt = world(vec![ahead, follower]);
            let mut cl = ClosedLoop::new(&gt, &[], Others::Reactive, 0.0);
            let mut closest = f64::INFINITY;
            while !cl.finished() {
                cl.advance(&[]);
                let s = cl.frame() * 5;
                for k in s - 4..=s {
                    let [lead, follow] = [0, 1].map(|i| cl.truth().agents[i].poses[k]);
                    closest = closest.min(lead.x - follow.x - 4.5);
                }
            }
            let case = format!("{speed} m/s, gap {gap} m, waiting {waiting}");
            assert!(closest > 0.5, "{case}: closest {closest}");
            let truth = cl.truth();
            let end = truth.agents[1].poses[truth.steps() - 1];
            if waiting {
                assert!(end.x > at.x + 10.0, "{case}: the follower went on");
            } else {
                let before = truth.agents[1].poses[truth.steps() - 2];
                assert!(end.x - before.x < 0.05 * DT, "{case}: stopped");
                assert!(at.x - end.x - 4.5 < 4.0, "{case}: close behind");
            }
            // Blind, the same follower runs into it.
            let mut blind = ClosedLoop::new(&gt, &[1], Others::NonReactive, 0.0);
            run_to_end(&mut blind);
            let c = blind.outcome()[0].collision.expect("a blind rear-end");
            assert!(c.at_fault && c.other == 0, "{case}");
        }
    }
}

#[test]
fn reactive_crossers_take_turns_at_a_crossing() {
    // Ground truths that meet at the origin at the same time, at right angles and at 60°.
    let steps = 151;
    for angle in [90f64.to_radians(), 60f64.to_radians()] {
        for (speed_a, speed_b) in [(10.0, 10.0), (10.0, 8.0), (12.0, 6.0)] {
            let meet = 4.0;
            let from = |speed: f64, theta: f64| {
                let d = speed * meet;
                Pose2::new(-d * theta.cos(), -d * theta.sin(), theta)
            };
            let a = car(0, constant(from(speed_a, 0.0), speed_a, 0.0, 80.0, steps));
            let b = car(1, constant(from(speed_b, angle), speed_b, 0.0, 80.0, steps));
            let gt = world(vec![a, b]);
            let case = format!("{:.0}°, {speed_a} and {speed_b} m/s", angle.to_degrees());
            // Blind, they collide.
            let mut blind = ClosedLoop::new(&gt, &[0, 1], Others::NonReactive, 0.0);
            run_to_end(&mut blind);
            assert!(blind.outcome()[0].collision.is_some(), "{case}");
            let mut cl = ClosedLoop::new(&gt, &[], Others::Reactive, 5.0);
            run_to_end(&mut cl);
            assert_eq!(cl.background_collisions(), 0, "{case}");
            for agent in &cl.truth().agents {
                assert!(
                    agent.arrival.is_some(),
                    "{case}: agent {} arrives",
                    agent.id
                );
            }
        }
    }
}

/// Two drivers that never plan, replaying ground truths that collide.
fn collide(a: Vec<Pose2>, b: Vec<Pose2>) -> [Outcome; 2] {
    let gt = world(vec![car(0, a), car(1, b)]);
    let mut cl = ClosedLoop::new(&gt, &[0, 1], Others::NonReactive, 0.0);
    run_to_end(&mut cl);
    cl.outcome().try_into().unwrap()
}

#[test]
fn attribution_of_constructed_collisions() {
    use super::CollisionKind::*;
    let steps = 101;
    let east = |x: f64, speed: f64, depart: f64| {
        constant(Pose2::new(x, 0.0, 0.0), speed, depart, 150.0, steps)
    };
    // Rear-end: 10 m/s into a car 15.5 m ahead at 3 m/s; contact after 15.5 / 7 s.
    let [hitter, hit] = collide(east(0.0, 10.0, 0.0), east(20.0, 3.0, 0.0));
    let (ch, cv) = (hitter.collision.unwrap(), hit.collision.unwrap());
    assert!(ch.at_fault && !cv.at_fault, "{ch:?} {cv:?}");
    assert_eq!((ch.kind, cv.kind), (ActiveFront, ActiveRear));
    assert_eq!((ch.other, cv.other), (1, 0));
    assert!((ch.time_s - 2.3).abs() < 1e-9 && ch.time_s == cv.time_s);
    assert!(!hitter.success && !hit.success);
    // A car waiting at its start, hit in the side: not at fault.
    let waiting = constant(
        Pose2::new(20.0, -1.0, std::f64::consts::FRAC_PI_2),
        8.0,
        9.0,
        60.0,
        steps,
    );
    let [side, stopped] = collide(east(0.0, 10.0, 0.0), waiting);
    let (cs, cw) = (side.collision.unwrap(), stopped.collision.unwrap());
    assert!(cs.at_fault && !cw.at_fault);
    assert_eq!((cs.kind, cw.kind), (StoppedTrack, StoppedEgo));
    // T-bone at a crossing, both moving: both at fault.
    let north = constant(
        Pose2::new(0.0, -30.0, std::f64::consts::FRAC_PI_2),
        10.0,
        0.0,
        60.0,
        steps,
    );
    let [a, b] = collide(east(-30.0, 10.0, 0.0), north.clone());
    assert!(a.collision.unwrap().at_fault && b.collision.unwrap().at_fault);
    assert_eq!(a.collision.unwrap().kind, ActiveFront);
    // The eastbound car is through the crossing when the northbound one meets its side, in its
    // lane: only the one whose front met the other is at fault.
    let [through, late] = collide(east(-27.0, 10.0, 0.0), north);
    let (ct, cl) = (through.collision.unwrap(), late.collision.unwrap());
    assert!(!ct.at_fault && cl.at_fault);
    assert_eq!((ct.kind, cl.kind), (ActiveLateral, ActiveFront));
}

#[test]
fn a_collision_stops_both_and_the_others_go_on() {
    let steps = 121;
    let gt = world(vec![
        car(
            0,
            constant(Pose2::new(-30.0, 0.0, 0.0), 10.0, 0.0, 60.0, steps),
        ),
        car(
            1,
            constant(
                Pose2::new(0.0, -30.0, std::f64::consts::FRAC_PI_2),
                10.0,
                0.0,
                60.0,
                steps,
            ),
        ),
        car(
            2,
            constant(Pose2::new(-30.0, 20.0, 0.0), 8.0, 0.0, 80.0, steps),
        ),
    ]);
    for others in Others::ALL {
        let mut cl = ClosedLoop::new(&gt, &[0, 1], others, 2.0);
        let d = set().for_speed(10.0);
        while !cl.finished() {
            // Keep speed straight on: the plans drive the ground truth's collision course.
            let plans: Vec<_> = [0, 1]
                .into_iter()
                .filter(|&i| cl.drives(i) && cl.frame() >= 4)
                .map(|i| (i, d, 0))
                .collect();
            cl.advance(&plans);
        }
        let out = cl.outcome();
        let t = out[0].collision.unwrap().time_s;
        assert_eq!(out[1].collision.unwrap().time_s, t);
        assert!(!cl.drives(0) && !cl.drives(1));
        let k = (t / DT).round() as usize;
        for i in [0, 1] {
            let poses = &cl.truth().agents[i].poses;
            assert!(
                poses[k..].iter().all(|p| *p == poses[k]),
                "{others}: {i} holds"
            );
            assert!(out[i].route_completion > 0.4 && out[i].route_completion < 0.6);
            assert!(out[i].min_ttc_s.is_some_and(|t| t <= 3.0));
        }
        // The third car never noticed, and arrives as its ground truth did (reactive: about).
        let third = &cl.truth().agents[2];
        assert_eq!(*third.poses.last().unwrap(), gt.agents[2].poses[steps - 1]);
        let (got, want) = (third.arrival.unwrap(), gt.agents[2].arrival.unwrap());
        assert!((got - want).abs() <= 0.2, "{others}: {got} vs {want}");
    }
}
