//! Bad input on the wire and Zenoh's byte counters, against a real router and a real agent
//! node (in this process, with a stub forecast so that no model is needed).

use mate_agent::node;
use mate_coordinator::bench::{self, BenchConfig};
use mate_e2e::stub::{StubVehicle, node_config, stub_vehicle};
use mate_e2e::ztimeout;
use mate_planner::{FusionRule, PlannerConfig, ReplyEncoding};
use mate_wire::Pose2;
use mate_wire::keys;
use mate_wire::message::{self, Control, FrameId, Observation, Query};
use std::time::Duration;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn malformed_stale_and_out_of_range_input_is_dropped_without_panic() {
    let (router, net) = mate_net::loopback_router(&Default::default())
        .await
        .unwrap();
    let run = format!("faults{}", std::process::id());
    // `encoding`: the run's, as the ego's node decodes it.
    let StubVehicle {
        vehicle,
        set,
        encoding,
        grid,
    } = stub_vehicle(
        1,
        PlannerConfig {
            tolerance: 0.0,
            ..PlannerConfig::with_rule(FusionRule::SumCostOverEntropy)
        },
    );
    let id = set.for_speed(5.0).id().0;
    let node_cfg = node_config(&run, net.clone(), Duration::from_millis(500));
    let agent = tokio::spawn(node::run(node_cfg, vehicle, std::future::pending()));

    let s = zenoh::open(net.client_config().unwrap()).await.unwrap();
    // Wait for the agent's token.
    let alive = s
        .liveliness()
        .declare_subscriber(keys::alive(&run, 1))
        .history(true)
        .await
        .unwrap();
    ztimeout!(alive.recv_async()).unwrap();

    let obs = |frame: u32, hits: usize| Observation {
        at: FrameId { episode: 0, frame },
        seed: 0,
        scenario: 0,
        vehicle: 7,
        length: 4.5,
        width: 1.8,
        pose: Pose2::new(0.0, 0.0, 0.0).into(),
        hits: vec![0; hits],
        forecast: true,
        plan: false,
        route: None,
        speed: None,
        sent_us: 0,
        reply_deadline_us: None,
    };
    // Blocking, as the sim-server publishes: Zenoh's default drops a put when the link is busy,
    // and one lost frame leaves the agent's history short, so it never answers for frame 5.
    let put = |key: String, bytes: Vec<u8>| {
        let s = &s;
        async move {
            s.put(key, bytes)
                .congestion_control(zenoh::qos::CongestionControl::Block)
                .await
                .unwrap()
        }
    };
    // 1–3: garbage, a raster of the wrong size, a NaN pose.
    put(keys::obs(&run, 1), b"\xff\x00garbage".to_vec()).await;
    put(keys::obs(&run, 1), message::encode(&obs(4, 10))).await;
    let mut nan = obs(4, grid.cells());
    nan.pose.x = f64::NAN;
    put(keys::obs(&run, 1), message::encode(&nan)).await;
    // Good frames 0 to 5 (an agent answers once its history is whole: every frame of the
    // episode so far, or the last T⁻).
    for frame in 0..=5 {
        put(
            keys::obs(&run, 1),
            message::encode(&obs(frame, grid.cells())),
        )
        .await;
    }

    // Ego `ego`'s query; each ego asks once, so that none is dropped as a repeat. The timeout
    // is a hang guard: the agent answers, holds (until it has the frame) or drops each query.
    let ask = |ego: u32, q: Vec<u8>| {
        let s = &s;
        let run = run.clone();
        async move {
            let rx = s
                .get(keys::eval_all(&run, ego))
                .payload(q)
                .target(zenoh::query::QueryTarget::All)
                .consolidation(zenoh::query::ConsolidationMode::None)
                .timeout(Duration::from_secs(20))
                .await
                .unwrap();
            let mut n = Vec::new();
            while let Ok(r) = rx.recv_async().await {
                if let Ok(sample) = r.result() {
                    n.push(encoding.decode(&sample.payload().to_bytes(), 1200).unwrap());
                }
            }
            n
        }
    };
    let q = |ego: u32, frame: u32, x: f64| {
        message::encode(&Query {
            ego,
            at: FrameId { episode: 0, frame },
            pose: Pose2::new(x, 0.0, 0.0).into(),
            dictionary: id,
        })
    };
    // One good query first: the agent holds it until it has taken frame 5, so its answer says
    // that every observation above was handled.
    let good = ztimeout!(ask(0, q(0, 5, 10.0)));
    assert_eq!(good.len(), 1);
    assert_eq!(good[0].peer, 1);
    assert_eq!(good[0].at.frame, 5);
    // 4: a garbage query. Then: a stale frame, and out of range.
    assert!(ztimeout!(ask(0, b"nonsense".to_vec())).is_empty());
    assert!(
        ztimeout!(ask(2, q(2, 4, 10.0))).is_empty(),
        "frame 4 is over"
    );
    assert!(
        ztimeout!(ask(3, q(3, 5, 61.0))).is_empty(),
        "61 m is out of range"
    );
    // 5: a garbage control message; then the end of the run.
    put(keys::control(&run), vec![42, 42, 42]).await;
    put(keys::control(&run), message::encode(&Control::Done)).await;
    let report = ztimeout!(agent).unwrap().unwrap();
    assert!(report.completed);
    assert_eq!(report.malformed, 5, "{report:?}");
    assert_eq!(report.counters.answered, 1);
    assert_eq!(report.counters.ignored_out_of_range, 1);
    assert_eq!(report.counters.ignored_stale, 1);
    let reply_bytes = encoding.encode(&good[0]).len() as u64;
    assert!(report.wire.rx_bytes > 0 && report.wire.tx_bytes > reply_bytes);
    let _ = s.close().await;
    let _ = router.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn wire_counters_agree_with_a_known_payload() {
    // 100 rounds × 2 responders = 200 replies of ~9.6 KB each.
    let r = ztimeout!(bench::run(&BenchConfig {
        agents: 3,
        rounds: 100,
        interval: Duration::from_millis(2),
        query_deadline: Duration::from_secs(2),
        reply_encoding: ReplyEncoding::F32,
        tls: false,
    }))
    .unwrap();
    assert_eq!(r.replies, 200, "{r:?}");
    assert!(
        r.reply_payload_bytes > 9600 && r.reply_payload_bytes < 10_000,
        "{r:?}"
    );
    let tx = r.wire_tx_bytes_per_reply / r.reply_payload_bytes as f64;
    let rx = r.wire_rx_bytes_per_reply / r.reply_payload_bytes as f64;
    assert!(
        (1.0..1.05).contains(&tx),
        "responders' tx per reply {tx:.4} × payload: {r:?}"
    );
    assert!(
        (1.0..1.05).contains(&rx),
        "ego's rx per reply {rx:.4} × payload: {r:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_exchange_over_mutual_tls_gets_every_reply_at_a_few_more_bytes() {
    let cfg = |tls| BenchConfig {
        agents: 3,
        rounds: 50,
        interval: Duration::from_millis(2),
        query_deadline: Duration::from_secs(2),
        reply_encoding: ReplyEncoding::F32,
        tls,
    };
    let tcp = ztimeout!(bench::run(&cfg(false))).unwrap();
    let tls = ztimeout!(bench::run(&cfg(true))).unwrap();
    assert!(tls.tls && !tcp.tls);
    assert_eq!((tcp.replies, tls.replies), (100, 100), "{tls:?}");
    assert_eq!(tls.reply_payload_bytes, tcp.reply_payload_bytes);
    // Zenoh counts its own frames, below TLS: the same bytes either way.
    assert!(
        (tls.wire_tx_bytes_per_reply / tcp.wire_tx_bytes_per_reply - 1.0).abs() < 0.01,
        "{tcp:?} {tls:?}"
    );
}
