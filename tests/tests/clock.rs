//! Frames on the clock (`--clock`, docs/clock.md): a reply that comes after its ego's reply
//! deadline is counted and never fused, and a deliberately slow agent makes only its own plans
//! late. (A killed clocked sim-server: tests/tests/supervision.rs.)

use mate_agent::node;
use mate_coordinator::Summary;
use mate_e2e::stub::{StubVehicle, node_config, stub_vehicle};
use mate_e2e::{bin_dir, model, read_json, run_with_timeout, scratch, ztimeout};
use mate_planner::{FusionRule, PlannerConfig};
use mate_wire::Pose2;
use mate_wire::defaults::{CANDIDATES, WAYPOINTS};
use mate_wire::keys;
use mate_wire::message::{self, Control, FrameId, Observation, PlanMsg, Query, ReplyMsg, now_us};
use std::collections::BTreeMap;
use std::time::Duration;
use zenoh::qos::CongestionControl;

/// Ego 0, a real node with a stub forecast, plans frame 5 with a reply deadline 1 s after the
/// observation is sent. Peer 1 answers at once, peer 2 only 300 ms after the plan went out.
/// (The deadline and the query's 5 s timeout are loose so that a loaded machine keeps the
/// order of events.)
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_reply_after_the_reply_deadline_is_counted_and_never_fused() {
    let (router, net) = mate_net::loopback_router(&Default::default())
        .await
        .unwrap();
    let run = format!("clock{}", std::process::id());
    let StubVehicle {
        vehicle,
        encoding,
        grid,
        ..
    } = stub_vehicle(
        0,
        PlannerConfig::with_rule(FusionRule::WaypointWeightedMean),
    );
    let node_cfg = node_config(&run, net.clone(), Duration::from_secs(5));
    let agent = tokio::spawn(node::run(node_cfg, vehicle, std::future::pending()));

    let sim = zenoh::open(net.client_config().unwrap()).await.unwrap();
    let alive = sim
        .liveliness()
        .declare_subscriber(keys::alive(&run, 0))
        .history(true)
        .await
        .unwrap();
    ztimeout!(alive.recv_async()).unwrap();
    let plans = sim.declare_subscriber(keys::plan_all(&run)).await.unwrap();
    let prompt = zenoh::open(net.client_config().unwrap()).await.unwrap();
    let slow = zenoh::open(net.client_config().unwrap()).await.unwrap();
    let prompt_q = prompt.declare_queryable(keys::eval(&run, 1)).await.unwrap();
    let slow_q = slow.declare_queryable(keys::eval(&run, 2)).await.unwrap();
    // Both queryables reach the router before the ego asks: each session's liveliness token
    // arrives after its declaration.
    for (session, slot) in [(&prompt, 1), (&slow, 2)] {
        let key = keys::alive(&format!("{run}-fence"), slot);
        let token = session.liveliness().declare_token(&key).await.unwrap();
        let seen = sim
            .liveliness()
            .declare_subscriber(&key)
            .history(true)
            .await
            .unwrap();
        ztimeout!(seen.recv_async()).unwrap();
        let _ = token.undeclare().await;
    }

    let reply_deadline_us = now_us() + 1_000_000;
    for frame in 0..=5 {
        let o = Observation {
            at: FrameId { episode: 0, frame },
            seed: 0,
            scenario: 0,
            vehicle: 3,
            length: 4.5,
            width: 1.8,
            pose: Pose2::new(frame as f64 * 2.5, 0.0, 0.0).into(),
            hits: vec![0; grid.cells()],
            forecast: frame == 5,
            plan: frame == 5,
            route: None,
            speed: None,
            sent_us: now_us(),
            reply_deadline_us: Some(reply_deadline_us),
        };
        sim.put(keys::obs(&run, 0), message::encode(&o))
            .congestion_control(CongestionControl::Block)
            .await
            .unwrap();
    }
    let reply = |peer: u32, q: &Query| {
        encoding.encode(&ReplyMsg {
            peer,
            at: q.at,
            pose: Pose2::new(10.0, 0.0, 0.0).into(),
            cost: vec![0.0; CANDIDATES * WAYPOINTS],
            entropy: vec![0.0; CANDIDATES * WAYPOINTS],
        })
    };
    let zq = ztimeout!(prompt_q.recv_async()).unwrap();
    let q = Query::decode(&zq.payload().unwrap().to_bytes()).unwrap();
    zq.reply(keys::eval_reply(&run, 1, 0), reply(1, &q))
        .await
        .unwrap();
    drop(zq);
    let late_q = ztimeout!(slow_q.recv_async()).unwrap();

    let sample = ztimeout!(plans.recv_async()).unwrap();
    let plan = PlanMsg::decode(&sample.payload().to_bytes(), CANDIDATES).unwrap();
    let received_us = now_us();
    // The slow peer answers only now, after the deadline and after the plan went out.
    tokio::time::sleep(Duration::from_millis(300)).await;
    late_q
        .reply(keys::eval_reply(&run, 2, 0), reply(2, &q))
        .await
        .unwrap();
    drop(late_q);
    // The ego's exchange task counts the late reply once the query closes (both peers have
    // finished it); a hang guard, not a measurement.
    tokio::time::sleep(Duration::from_millis(1000)).await;
    sim.put(keys::control(&run), message::encode(&Control::Done))
        .congestion_control(CongestionControl::Block)
        .await
        .unwrap();
    let report = ztimeout!(agent).unwrap().unwrap();

    assert_eq!(plan.replies, 1, "only the prompt peer's reply is fused");
    let s = &plan.stamps;
    assert_eq!(s.replies_us.len(), 1, "{s:?}");
    assert!(
        s.observed_us <= s.queried_us && s.queried_us <= s.fusing_us && s.fusing_us <= s.sent_us,
        "{s:?}"
    );
    assert!(
        s.fusing_us >= reply_deadline_us && s.sent_us <= received_us,
        "the ego waited for the deadline, then planned: {s:?}"
    );
    assert!(plan.timed_out, "the wait ended at the deadline");
    assert_eq!(report.late_replies, 1, "{report:?}");
    assert_eq!(report.latencies_us.len(), 1);
    for s in [sim, prompt, slow] {
        let _ = s.close().await;
    }
    let _ = router.close().await;
}

/// `coordinator run` of BlindCorner, four agents, on the clock at real time, into `out`, with
/// `extra` flags; returns its summary and its scored instances per slot.
fn clocked_run(out: &std::path::Path, extra: &[&str]) -> (Summary, BTreeMap<u64, usize>) {
    let model = model().expect("the shipped model");
    let (out_s, model_s) = (out.display().to_string(), model.display().to_string());
    let mut args = vec![
        "run",
        "scenarios/blind_corner.yaml",
        "--episodes",
        "2",
        "--n-com",
        "4",
        "--clock",
        "1",
        "--out",
        &out_s,
        "--model",
        &model_s,
    ];
    args.extend_from_slice(extra);
    let o = run_with_timeout(
        &bin_dir().join("coordinator"),
        &args,
        Duration::from_secs(300),
    );
    eprintln!("{}", String::from_utf8_lossy(&o.stdout));
    assert!(o.status.success(), "coordinator run {args:?} failed");
    let s: Summary = serde_json::from_value(read_json(&out.join("summary.json"))).unwrap();
    let serve = read_json(&out.join("serve-n4.json"));
    let mut per_slot = BTreeMap::new();
    for i in serve["instances"].as_array().unwrap() {
        *per_slot.entry(i["slot"].as_u64().unwrap()).or_default() += 1;
    }
    (s, per_slot)
}

#[test]
fn a_slow_agent_makes_only_its_own_plans_late() {
    if model().is_none() {
        return;
    }
    let out = scratch("clock-slow");
    let (honest, honest_slots) = clocked_run(&out.join("honest"), &[]);
    // Slot 0 stalls past the reply deadline (400 ms of the 500 ms frame) on every frame.
    let (stalled, stalled_slots) = clocked_run(
        &out.join("stalled"),
        &["--stalled", "1", "--stall-ms", "450"],
    );
    let clock = |s: &Summary| s.configs[0].clock.clone().expect("a clocked run");
    let (h, st) = (clock(&honest), clock(&stalled));
    eprintln!(
        "on time: honest {:.3}, with a slow agent {:.3}",
        h.on_time_rate, st.on_time_rate
    );
    assert_eq!(
        h.missed, 0,
        "every plan is on time without a slow agent: {h:?}"
    );
    assert!(!honest_slots.is_empty());
    assert_eq!(
        stalled_slots.get(&0),
        None,
        "the slow agent plans nothing on time"
    );
    for (slot, n) in &honest_slots {
        if *slot != 0 {
            assert_eq!(
                stalled_slots.get(slot),
                Some(n),
                "slot {slot} plans as often on time beside a slow agent"
            );
        }
    }
    let slow_instances = honest_slots.get(&0).copied().unwrap_or(0) as u64;
    assert_eq!(st.missed, slow_instances, "{st:?}");
    assert!(st.late_observations > 0, "{st:?}");
    // The others waited for the slow agent's reply up to the deadline and no longer.
    let stages = stalled.configs[0].stages.clone().unwrap();
    let wait_p99 = stages
        .percentiles
        .iter()
        .find(|(n, _)| n == "wait")
        .unwrap()
        .1[2];
    assert!(wait_p99 <= 400.0 + 50.0, "wait p99 {wait_p99} ms");
    let _ = std::fs::remove_dir_all(out);
}
