//! Spatial routing over a real router on loopback (`mate_agent::routing`): peers serve the
//! cells the rule gives them at chosen positions, and an ego's query on its own cell reaches
//! every peer in radio range and none far outside it; flat routing reaches them all.

use mate_agent::routing::{self, Incoming, Queryables, Routing, SpatialRouting};
use mate_e2e::ztimeout;
use mate_net::NetSettings;
use mate_wire::keys;
use mate_wire::message::{self, FrameId, Query};
use mate_wire::{Pose2, message::WirePose};
use std::collections::BTreeSet;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

/// How long the declarations of a test's peers may take to reach the router.
const DECLARED: Duration = Duration::from_secs(20);

/// A peer: its session, its queryables and how many queries reached it.
struct Peer {
    session: zenoh::Session,
    queryables: Arc<tokio::sync::Mutex<Queryables>>,
    received: Arc<AtomicU64>,
}

/// Declares peer `id` at `pose` and answers every query it should with its id.
async fn peer(net: &NetSettings, run: &str, id: u32, routing: Routing, pose: Pose2) -> Peer {
    let session = zenoh::open(net.client_config().unwrap()).await.unwrap();
    let (mut qs, mut rx) = Queryables::declare(&session, run, id, routing)
        .await
        .unwrap();
    qs.follow(&pose).await.unwrap();
    let queryables = Arc::new(tokio::sync::Mutex::new(qs));
    let received = Arc::new(AtomicU64::new(0));
    let (qs, count) = (queryables.clone(), received.clone());
    tokio::spawn(async move {
        while let Some(Incoming { cell, query }) = rx.recv().await {
            count.fetch_add(1, Ordering::Relaxed);
            let q = Query::decode(&query.payload().unwrap().to_bytes()).unwrap();
            let key = qs.lock().await.reply_key(cell, (q.ego, &q.pose.pose()));
            if let Some(key) = key {
                query.reply(key, id.to_le_bytes().to_vec()).await.unwrap();
            }
        }
    });
    Peer {
        session,
        queryables,
        received,
    }
}

/// The peers that answered `selector`, read from the reply keys (and checked against the
/// payloads); a peer answering twice would show as a duplicate.
async fn ask(ego: &zenoh::Session, selector: String, from: Pose2) -> Vec<u32> {
    let q = Query {
        ego: 0,
        at: FrameId {
            episode: 0,
            frame: 0,
        },
        pose: WirePose::from(from),
        dictionary: 0,
    };
    let rx = ego
        .get(selector)
        .payload(message::encode(&q))
        .target(zenoh::query::QueryTarget::All)
        .consolidation(zenoh::query::ConsolidationMode::None)
        .timeout(Duration::from_secs(5))
        .await
        .unwrap();
    let mut ids = Vec::new();
    while let Ok(reply) = rx.recv_async().await {
        let sample = reply.result().unwrap();
        let id = keys::agent_id_of(sample.key_expr().as_str()).unwrap();
        let bytes: [u8; 4] = sample.payload().to_bytes().as_ref().try_into().unwrap();
        assert_eq!(u32::from_le_bytes(bytes), id);
        ids.push(id);
    }
    ids.sort_unstable();
    ids
}

/// Asks `selector` until exactly `expected` answer, within [`DECLARED`]; panics otherwise.
/// A peer's reply passes the router after every declaration the peer made before it, so a
/// reply from each says that the router routes by their latest queryables.
async fn ask_until(ego: &zenoh::Session, selector: &str, from: Pose2, expected: &[u32]) {
    let answered = mate_e2e::retry(DECLARED, move || async move {
        let heard = ask(ego, selector.to_string(), from).await;
        (heard == expected).then_some(())
    })
    .await;
    assert!(
        answered.is_some(),
        "{selector}: {expected:?} did not all answer within {DECLARED:?}: {:?}",
        ask(ego, selector.to_string(), from).await
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_query_reaches_the_peers_in_range_and_none_far_outside() {
    let (router, net) = mate_net::loopback_router(&Default::default())
        .await
        .unwrap();
    let run = format!("routing{}", std::process::id());
    let rule = SpatialRouting::new(60.0, 8.0, 30.0).unwrap();
    let spatial = Routing::Spatial(rule);
    // Far: beyond range + reach + a cell's diagonal (110.4 m), so no cell of theirs is ours.
    let far = rule.radio_range + rule.reach + rule.cell_m * std::f64::consts::SQRT_2;
    let ego_pose = Pose2::new(-17.0, 44.0, 0.3);
    let at = |d: f64, deg: f64| {
        let a = deg.to_radians();
        Pose2::new(ego_pose.x + d * a.cos(), ego_pose.y + d * a.sin(), 0.0)
    };
    let positions = [
        (1, at(5.0, 10.0)),
        (2, at(59.9, 135.0)),
        (3, at(59.9, -60.0)),
        (4, at(35.0, 250.0)),
        (5, at(90.0, 0.0)), // between: may hear, declines by the range check
        (6, at(far + 1.0, 45.0)),
        (7, at(far + 1.0, 200.0)),
        (8, at(400.0, 300.0)),
    ];
    let in_range: Vec<u32> = positions
        .iter()
        .filter(|(_, p)| p.distance(&ego_pose) <= rule.radio_range)
        .map(|&(id, _)| id)
        .collect();
    assert_eq!(in_range, [1, 2, 3, 4]);
    let mut peers = Vec::new();
    for &(id, pose) in &positions {
        peers.push(ztimeout!(peer(&net, &run, id, spatial, pose)));
    }
    let ego = zenoh::open(net.client_config().unwrap()).await.unwrap();
    // Every agent serves the flat key: once each answers it, the router has all their cells.
    let every = (1..=8).collect::<Vec<u32>>();
    let flat = keys::eval_all(&run, 0);
    ztimeout!(ask_until(&ego, &flat, ego_pose, &every));
    let reached = |id: u32| peers[id as usize - 1].received.load(Ordering::Relaxed);
    let counts = |ids: [u32; 3]| ids.map(reached);
    let far = counts([6, 7, 8]);

    let own_cell = routing::query_key(&spatial, &run, (0, &ego_pose), true);
    let heard = ztimeout!(ask(&ego, own_cell.clone(), ego_pose));
    for id in &in_range {
        assert!(
            heard.contains(id),
            "peer {id} in range not reached: {heard:?}"
        );
    }
    assert_eq!(counts([6, 7, 8]), far, "a peer far away got the query");
    for id in [6, 7, 8] {
        assert!(!heard.contains(&id), "{heard:?}");
    }

    // Every peer in range moves by up to `reach` and follows; the ego's cell stays served,
    // and the far ones still hear nothing.
    for (k, &id) in in_range.iter().enumerate() {
        let a = (k as f64 * 97.0).to_radians();
        let p = positions[id as usize - 1].1;
        let moved = Pose2::new(p.x + rule.reach * a.cos(), p.y + rule.reach * a.sin(), 0.0);
        let qs = &peers[id as usize - 1].queryables;
        ztimeout!(async { qs.lock().await.follow(&moved).await }).unwrap();
    }
    // Their answers on the flat key come after their new cells.
    ztimeout!(ask_until(&ego, &flat, ego_pose, &every));
    let far = counts([6, 7, 8]);
    let again = ztimeout!(ask(&ego, own_cell, ego_pose));
    for id in &in_range {
        assert!(again.contains(id), "peer {id} lost after moving: {again:?}");
    }
    assert_eq!(counts([6, 7, 8]), far, "a peer far away got the query");

    // A query over every cell comes through each of a peer's cells, and is answered once,
    // from the ego's cell: the served peers exactly, without duplicates.
    let everywhere = ztimeout!(ask(&ego, format!("mate/{run}/eval/*/*/*/0"), ego_pose));
    let ego_cell = rule.cell_of(&ego_pose);
    let mut serving = Vec::new();
    for (i, p) in peers.iter().enumerate() {
        if p.queryables
            .lock()
            .await
            .served_cells()
            .any(|c| c == ego_cell)
        {
            serving.push(i as u32 + 1);
        }
    }
    assert_eq!(everywhere, serving);
    assert!(reached(8) > far[2], "the wildcard reaches the far ones too");

    // An episode's first planning frame asks flat: every agent serves that key too, once.
    let first = routing::query_key(&spatial, &run, (0, &ego_pose), false);
    assert_eq!(first, flat);
    assert_eq!(ztimeout!(ask(&ego, first, ego_pose)), every);

    for p in peers {
        let _ = p.session.close().await;
    }
    let _ = ego.close().await;
    let _ = router.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn flat_routing_reaches_every_peer() {
    let (router, net) = mate_net::loopback_router(&Default::default())
        .await
        .unwrap();
    let run = format!("flat{}", std::process::id());
    let ego_pose = Pose2::new(0.0, 0.0, 0.0);
    let mut peers = Vec::new();
    for (id, x) in [(1, 10.0), (2, 500.0), (3, -3000.0)] {
        let pose = Pose2::new(x, 0.0, 0.0);
        peers.push(ztimeout!(peer(&net, &run, id, Routing::Flat, pose)));
    }
    let ego = zenoh::open(net.client_config().unwrap()).await.unwrap();
    let key = routing::query_key(&Routing::Flat, &run, (0, &ego_pose), true);
    assert_eq!(key, keys::eval_all(&run, 0));
    // Until the peers' queryables reach the router, fewer answer.
    ztimeout!(ask_until(&ego, &key, ego_pose, &[1, 2, 3]));
    let heard: BTreeSet<u32> = ztimeout!(ask(&ego, key, ego_pose)).into_iter().collect();
    assert_eq!(heard, BTreeSet::from([1, 2, 3]));
    for p in peers {
        let _ = p.session.close().await;
    }
    let _ = ego.close().await;
    let _ = router.close().await;
}
