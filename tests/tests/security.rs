//! Attacks on a secure run (mate_net::secure), each of which must fail: against a real router
//! with the run's credentials and access control on loopback, and a real agent node (in this
//! process, with a stub forecast so that no model is needed).
//!
//! - A client without valid credentials cannot open a session: without a certificate, with
//!   one of another run's authority, with an expired one; by password, with a wrong password
//!   or another user's. A client with an agent's certificate cannot act as the sim-server.
//! - A credentialed agent cannot publish an observation or control for the sim-server, read
//!   another agent's observations, serve or reply on another agent's key, or publish a plan
//!   for another slot.
//! - A credentialed agent cannot ask as another ego; a query or a reply whose payload claims
//!   another agent than its key is counted and dropped by a real node; a flood of queries is
//!   answered once; and the ego's plan equals the plan of the same frame without the attacker.
//! - A plan on an agent's own key that claims another slot is counted and dropped by a real
//!   sim-server, whose scores equal those of the run without it.

use mate_agent::node::{self, NodeReport};
use mate_e2e::stub::{StubVehicle, node_config, stub_vehicle};
use mate_e2e::ztimeout;
use mate_net::NetSettings;
use mate_net::secure::{self, SIM_SERVER, agent_user, credential_file};
use mate_planner::{DictionarySet, FusionRule, PlannerConfig};
use mate_wire::defaults::{CANDIDATES, WAYPOINTS};
use mate_wire::keys;
use mate_wire::message::{self, Control, FrameId, Observation, PlanMsg, Query, ReplyMsg};
use mate_wire::{BevGrid, Pose2};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;
use zenoh::handlers::FifoChannelHandler;
use zenoh::sample::Sample;

/// A query's timeout: every reply the router lets through comes well within it on loopback; a
/// query it refuses may get no end of replies, and ends there.
const QUERY_TIMEOUT: Duration = Duration::from_millis(1200);

/// A secure router on loopback with credentials for the sim-server and agents 0..3, in a
/// directory removed on drop.
struct SecureRun {
    router: zenoh::Session,
    net: NetSettings,
    dir: PathBuf,
}

/// A fresh scratch directory for `name`.
fn scratch_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("mate-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

impl SecureRun {
    /// Over mutual TLS, the default.
    async fn start(name: &str) -> Self {
        let dir = scratch_dir(name);
        secure::write_credentials(&dir, 3, secure::Auth::Tls, &[]).unwrap();
        Self::with_credentials(dir).await
    }

    async fn with_password(name: &str) -> Self {
        let dir = scratch_dir(name);
        secure::write_credentials(&dir, 3, secure::Auth::Password, &[]).unwrap();
        Self::with_credentials(dir).await
    }

    async fn with_credentials(dir: PathBuf) -> Self {
        let (router, net) = mate_net::loopback_router(&NetSettings {
            secure: Some(dir.clone()),
            ..NetSettings::default()
        })
        .await
        .unwrap();
        Self { router, net, dir }
    }

    fn settings(&self, user: &str) -> NetSettings {
        NetSettings {
            credential: Some(credential_file(&self.dir, user)),
            ..self.net.clone()
        }
    }

    async fn session(&self, user: &str) -> zenoh::Session {
        let cfg = self.settings(user).client_config().unwrap();
        ztimeout!(zenoh::open(cfg)).unwrap()
    }

    async fn close(self) {
        let _ = self.router.close().await;
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

async fn opens(cfg: zenoh::Config) -> bool {
    match ztimeout!(zenoh::open(cfg)) {
        Ok(s) => {
            let _ = s.close().await;
            true
        }
        Err(_) => false,
    }
}

fn write(path: &Path, text: &str) -> PathBuf {
    std::fs::write(path, text).unwrap();
    path.to_path_buf()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_without_a_certificate_of_the_run_cannot_connect() {
    use secure::tls::{Authority, Validity};
    let dir = scratch_dir("certs");
    let ca = Authority::new("the run", Validity::days_from_now(1)).unwrap();
    secure::write_tls_credentials(&dir, 3, &ca, &[], Validity::days_from_now(1)).unwrap();
    let run = SecureRun::with_credentials(dir).await;
    assert!(run.net.connect[0].starts_with("tls/"), "{:?}", run.net);
    assert!(opens(run.settings(SIM_SERVER).client_config().unwrap()).await);
    // No certificate: the run's traffic is TLS, and the router asks for one.
    let mut plain = run.net.client_config().unwrap();
    let ca_file = run.dir.join(secure::tls::CA).display().to_string();
    plain
        .insert_json5(
            "transport/link/tls/root_ca_certificate",
            &serde_json::to_string(&ca_file).unwrap(),
        )
        .unwrap();
    assert!(
        !opens(plain).await,
        "a client without a certificate connected"
    );
    // Each holds the run's authority, so that the client trusts the router, and a
    // certificate for agent 1.
    let expired = Validity {
        not_before: Validity::days_from_now(0).not_before - time::Duration::days(10),
        not_after: Validity::days_from_now(0).not_before,
    };
    let other_run = Authority::new("another run", Validity::days_from_now(1)).unwrap();
    // The first, the run's own and valid, shows the set-up itself connects.
    let cases = [
        ("valid", &ca, Validity::days_from_now(1), true),
        (
            "another-authority",
            &other_run,
            Validity::days_from_now(1),
            false,
        ),
        ("expired", &ca, expired, false),
    ];
    for (case, authority, validity, connects) in cases {
        let dir = run.dir.join(case);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::copy(run.dir.join(secure::tls::CA), dir.join(secure::tls::CA)).unwrap();
        let issued = authority.issue(&agent_user(1), &[], validity).unwrap();
        secure::write_issued(&dir, &agent_user(1), &issued).unwrap();
        let cfg = NetSettings {
            credential: Some(dir.join("agent-1.pem")),
            ..run.net.clone()
        };
        assert_eq!(
            opens(cfg.client_config().unwrap()).await,
            connects,
            "{case}"
        );
    }
    run.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_agents_certificate_cannot_act_as_the_sim_server() {
    let secure = SecureRun::start("as-sim").await;
    let run = "as-sim";
    // Agent 2's certificate and key under the sim-server's file names: the router goes by
    // the certificate's name, not the file's.
    let dir = secure.dir.join("impostor");
    std::fs::create_dir_all(&dir).unwrap();
    for (from, to) in [
        ("ca.pem", "ca.pem"),
        ("agent-2.pem", "sim-server.pem"),
        ("agent-2.key", "sim-server.key"),
    ] {
        std::fs::copy(secure.dir.join(from), dir.join(to)).unwrap();
    }
    let cfg = NetSettings {
        credential: Some(dir.join("sim-server.pem")),
        ..secure.net.clone()
    };
    let impostor = ztimeout!(zenoh::open(cfg.client_config().unwrap())).unwrap();
    let sim = secure.session(SIM_SERVER).await;
    let victim = secure.session(&agent_user(1)).await;
    let obs = victim.declare_subscriber(keys::obs(run, 1)).await.unwrap();
    let control = victim.declare_subscriber(keys::control(run)).await.unwrap();
    let plans = impostor
        .declare_subscriber(keys::plan_all(run))
        .await
        .unwrap();
    declared(&sim, &victim, 1).await;
    declared(&sim, &impostor, 2).await;
    impostor.put(keys::obs(run, 1), "forged").await.unwrap();
    impostor.put(keys::control(run), "forged").await.unwrap();
    fence(&impostor, 2).await;
    sim.put(keys::obs(run, 1), "real").await.unwrap();
    sim.put(keys::control(run), "real").await.unwrap();
    assert_eq!(until(&obs, b"real").await, [b"real".to_vec()]);
    assert_eq!(until(&control, b"real").await, [b"real".to_vec()]);
    victim.put(keys::plan(run, 1), "plan").await.unwrap();
    fence(&victim, 1).await;
    fence(&impostor, 2).await;
    assert!(drain(&plans).is_empty(), "the impostor read a plan");
    for s in [impostor, sim, victim] {
        let _ = s.close().await;
    }
    secure.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_without_valid_credentials_cannot_connect() {
    let run = SecureRun::with_password("auth").await;
    assert!(opens(run.settings(SIM_SERVER).client_config().unwrap()).await);
    let none = run.net.client_config().unwrap();
    assert!(!opens(none).await, "a client without credentials connected");
    let good = secure::Credential::read(&credential_file(&run.dir, &agent_user(1))).unwrap();
    let wrong_password = write(&run.dir.join("wrong.cred"), "agent-1:not-the-password");
    let stolen_name = write(
        &run.dir.join("stranger.cred"),
        &format!("agent-9:{}", good.password),
    );
    for file in [wrong_password, stolen_name] {
        let cfg = NetSettings {
            credential: Some(file.clone()),
            ..run.net.clone()
        };
        assert!(
            !opens(cfg.client_config().unwrap()).await,
            "{} connected",
            file.display()
        );
    }
    run.close().await;
}

type Subscriber = zenoh::pubsub::Subscriber<FifoChannelHandler<Sample>>;

/// The payloads `sub` received until `last` (included).
async fn until(sub: &Subscriber, last: &[u8]) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    while out.last().is_none_or(|p: &Vec<u8>| p != last) {
        let s = ztimeout!(sub.recv_async()).unwrap();
        out.push(s.payload().to_bytes().into_owned());
    }
    out
}

/// The payloads `sub` has received so far.
fn drain(sub: &Subscriber) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    while let Ok(Some(s)) = sub.try_recv() {
        out.push(s.payload().to_bytes().into_owned());
    }
    out
}

/// Waits until the router has handled (granted or refused) every declaration that `sim` (the
/// sim-server's session) and `agent` (agent `slot`'s) made so far: `agent` declares a
/// liveliness token after them, on a key of its own, and `sim` a liveliness subscriber after
/// its own, which gets the token once the router has both. A session's declarations reach the
/// router in the order it made them.
async fn declared(sim: &zenoh::Session, agent: &zenoh::Session, slot: u32) {
    static FENCES: AtomicU32 = AtomicU32::new(0);
    let run = format!("declared{}", FENCES.fetch_add(1, Ordering::Relaxed));
    let key = keys::alive(&run, slot);
    let token = agent.liveliness().declare_token(&key).await.unwrap();
    let seen = sim
        .liveliness()
        .declare_subscriber(&key)
        .history(true)
        .await
        .unwrap();
    ztimeout!(seen.recv_async()).unwrap();
    let _ = token.undeclare().await;
}

/// Waits until the router has routed (or refused) everything agent `slot`'s `session` sent so
/// far, and `session` has got everything the router sent it before: a query of its own on a
/// key nobody serves, which the router ends at once, after what came before it on each link.
async fn fence(session: &zenoh::Session, slot: u32) {
    let key = keys::eval_all("fence", slot);
    let replies = session.get(&key).timeout(QUERY_TIMEOUT).await.unwrap();
    let mut got = Vec::new();
    while let Ok(r) = ztimeout!(replies.recv_async()) {
        got.push(
            r.result()
                .map(|s| s.key_expr().to_string())
                .map_err(|e| format!("{e:?}")),
        );
    }
    assert!(
        got.is_empty(),
        "{key}: the router did not end the query: {got:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_credentialed_agent_is_held_to_its_role() {
    let secure = SecureRun::start("roles").await;
    let run = "roles";
    let sim = secure.session(SIM_SERVER).await;
    let ego = secure.session(&agent_user(0)).await;
    let victim = secure.session(&agent_user(1)).await;
    let attacker = secure.session(&agent_user(2)).await;

    // Observations and control: only the sim-server's reach the agent, and only its own.
    let obs = victim.declare_subscriber(keys::obs(run, 1)).await.unwrap();
    let control = victim.declare_subscriber(keys::control(run)).await.unwrap();
    let snooped = attacker
        .declare_subscriber(keys::obs(run, 1))
        .await
        .unwrap();
    // The router has the subscriptions above, the attacker's granted or refused.
    declared(&sim, &victim, 1).await;
    declared(&sim, &attacker, 2).await;
    attacker.put(keys::obs(run, 1), "forged").await.unwrap();
    attacker.put(keys::control(run), "forged").await.unwrap();
    // Routed, were they let through, before the sim-server's: they would come first.
    fence(&attacker, 2).await;
    sim.put(keys::obs(run, 1), "real").await.unwrap();
    sim.put(keys::control(run), "real").await.unwrap();
    assert_eq!(until(&obs, b"real").await, [b"real".to_vec()]);
    assert_eq!(until(&control, b"real").await, [b"real".to_vec()]);
    // Its own forged put reaches its own subscriber inside its session; the router sends it
    // nothing (after the fence, it would have sent the real one).
    fence(&attacker, 2).await;
    assert_eq!(
        drain(&snooped),
        [b"forged".to_vec()],
        "agent 2 read agent 1's observations"
    );

    // Plans: agent 2 cannot publish one on agent 1's key.
    let plans = sim.declare_subscriber(keys::plan_all(run)).await.unwrap();
    declared(&sim, &victim, 1).await; // the router has the sim-server's subscription
    attacker.put(keys::plan(run, 1), "forged").await.unwrap();
    fence(&attacker, 2).await;
    victim.put(keys::plan(run, 1), "real").await.unwrap();
    assert_eq!(until(&plans, b"real").await, [b"real".to_vec()]);

    // Replies: agent 2 can neither serve agent 1's key nor reply on it from its own.
    let to_ego = |peer| keys::eval_reply(run, peer, 0);
    let honest = serve(&victim, keys::eval(run, 1), vec![to_ego(1)]).await;
    // In a session of its own: a session hands a query it receives to each of its queryables
    // that match, whichever let it in.
    let squatting = secure.session(&agent_user(2)).await;
    let squatter = serve(&squatting, keys::eval(run, 1), vec![to_ego(1)]).await;
    let forger = serve(&attacker, keys::eval(run, 2), vec![to_ego(1)]).await;
    // The router has the three queryables, the squatter's granted or refused.
    for (agent, slot) in [(&victim, 1), (&squatting, 2), (&attacker, 2)] {
        declared(&sim, agent, slot).await;
    }
    // It ends once every queryable the router routed it to is done with it.
    let replies = ask(&ego, &keys::eval_all(run, 0)).await;
    assert_eq!(
        replies,
        [(to_ego(1), to_ego(1).into_bytes())],
        "only agent 1's own reply arrives"
    );
    assert_eq!(honest.stop().await, 1);
    assert_eq!(
        squatter.stop().await,
        0,
        "a queryable on another's key was routed"
    );
    assert_eq!(forger.stop().await, 1, "the forger saw the query");

    // Queries: agent 2 cannot ask as agent 0.
    let asked = serve(&victim, keys::eval(run, 1), vec![to_ego(1)]).await;
    declared(&sim, &victim, 1).await;
    assert!(ask(&attacker, &keys::eval_all(run, 0)).await.is_empty());
    assert_eq!(asked.stop().await, 0, "a query as another ego was routed");

    for s in [sim, ego, victim, attacker, squatting] {
        let _ = s.close().await;
    }
    secure.close().await;
}

/// A queryable that [`serve`] answers with, until [`Served::stop`].
struct Served {
    stop: tokio::sync::oneshot::Sender<()>,
    task: tokio::task::JoinHandle<u32>,
}

impl Served {
    /// Undeclares the queryable; returns the queries it got.
    async fn stop(self) -> u32 {
        let _ = self.stop.send(());
        ztimeout!(self.task).unwrap()
    }
}

/// Serves `key`, replying to each query once on each of `reply_on` with that key as the
/// payload. A query is done with (and its querier told) once its replies are sent.
async fn serve(session: &zenoh::Session, key: String, reply_on: Vec<String>) -> Served {
    let q = session.declare_queryable(key).await.unwrap();
    let (stop, mut stopped) = tokio::sync::oneshot::channel();
    let task = tokio::spawn(async move {
        let mut got = 0;
        loop {
            let query = tokio::select! {
                query = q.recv_async() => query,
                _ = &mut stopped => break,
            };
            let Ok(query) = query else { break };
            got += 1;
            for k in &reply_on {
                let _ = query.reply(k.clone(), k.clone().into_bytes()).await;
            }
        }
        got + std::iter::from_fn(|| q.try_recv().ok().flatten()).count() as u32
    });
    Served { stop, task }
}

/// Every (key, payload) that answers a query on `key`.
async fn ask(session: &zenoh::Session, key: &str) -> Vec<(String, Vec<u8>)> {
    ask_with(session, key, Vec::new()).await
}

async fn ask_with(session: &zenoh::Session, key: &str, payload: Vec<u8>) -> Vec<(String, Vec<u8>)> {
    let rx = session
        .get(key)
        .payload(payload)
        .target(zenoh::query::QueryTarget::All)
        .consolidation(zenoh::query::ConsolidationMode::None)
        .timeout(QUERY_TIMEOUT)
        .await
        .unwrap();
    let mut out = Vec::new();
    while let Ok(r) = ztimeout!(rx.recv_async()) {
        if let Ok(s) = r.result() {
            out.push((
                s.key_expr().as_str().to_string(),
                s.payload().to_bytes().into_owned(),
            ));
        }
    }
    out
}

/// Queries the attacker sends as itself for one frame.
const FLOOD: u64 = 10;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_impostor_reply_is_dropped_and_the_plan_unchanged() {
    let (honest_plan, honest_report) = ego_plan(false).await;
    let (attacked_plan, attacked_report) = ego_plan(true).await;
    assert_eq!(honest_plan.replies, 1, "{honest_plan:?}");
    // Keeping speed ranks first on free maps: the forged reply, fused, would push it down.
    assert_eq!(honest_plan.ranking[0], 0);
    assert_eq!(honest_report.impostors, 0);
    assert_eq!(honest_report.rate_limited, 0);
    // Its reply claiming agent 1, and its query claiming ego 1.
    assert_eq!(attacked_report.impostors, 2, "{attacked_report:?}");
    assert_eq!(attacked_report.rate_limited, FLOOD - 1);
    assert_eq!(attacked_report.malformed, 0);
    assert_eq!(attacked_plan.replies, 1);
    assert_eq!(attacked_plan.ranking, honest_plan.ranking);
    assert_eq!(attacked_plan.reply_bytes, honest_plan.reply_bytes);
}

/// Agent 0 as a real node plans frame 5 with agent 1's honest reply. With `attack`, agent 2
/// also replies, once on its own key claiming to be agent 1, once on agent 1's key (its reply
/// makes the keep-speed candidate lethal, so that fusing it would change the ranking); asks
/// agent 0 once as itself claiming to be ego 1; and asks it [`FLOOD`] times for frame 5 as
/// itself, which must be answered once.
async fn ego_plan(attack: bool) -> (PlanMsg, NodeReport) {
    let secure = SecureRun::start(if attack { "impostor" } else { "honest" }).await;
    let run = "impostor";
    let StubVehicle {
        vehicle,
        encoding,
        grid,
        ..
    } = stub_vehicle(
        0,
        PlannerConfig {
            tolerance: 0.0,
            ..PlannerConfig::with_rule(FusionRule::WaypointWeightedMean)
        },
    );
    let node_cfg = node_config(
        run,
        secure.settings(&agent_user(0)),
        Duration::from_millis(1500),
    );
    let agent = tokio::spawn(node::run(node_cfg, vehicle, std::future::pending()));

    let sim = secure.session(SIM_SERVER).await;
    let alive = sim
        .liveliness()
        .declare_subscriber(keys::alive(run, 0))
        .history(true)
        .await
        .unwrap();
    ztimeout!(alive.recv_async()).unwrap();
    let plans = sim.declare_subscriber(keys::plan_all(run)).await.unwrap();

    let reply = |peer: u32, q: &Query, lethal_keep_speed: bool| {
        let mut cost = vec![0.0f32; CANDIDATES * WAYPOINTS];
        if lethal_keep_speed {
            cost[..WAYPOINTS].fill(1.0);
        }
        encoding.encode(&ReplyMsg {
            peer,
            at: q.at,
            pose: Pose2::new(10.0, 0.0, 0.0).into(),
            cost,
            entropy: vec![0.0; CANDIDATES * WAYPOINTS],
        })
    };
    let peer = secure.session(&agent_user(1)).await;
    let attacker = secure.session(&agent_user(2)).await;
    let honest_q = peer.declare_queryable(keys::eval(run, 1)).await.unwrap();
    let forged_q = attacker
        .declare_queryable(keys::eval(run, 2))
        .await
        .unwrap();
    // Before the observations that make agent 0 ask: the router has both queryables by then,
    // and has told agent 0's querier of them.
    declared(&sim, &peer, 1).await;
    declared(&sim, &attacker, 2).await;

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
            sent_us: 0,
            reply_deadline_us: None,
        };
        sim.put(keys::obs(run, 0), message::encode(&o))
            .await
            .unwrap();
    }
    let zq = ztimeout!(honest_q.recv_async()).unwrap();
    let q = Query::decode(&zq.payload().unwrap().to_bytes()).unwrap();
    zq.reply(keys::eval_reply(run, 1, 0), reply(1, &q, false))
        .await
        .unwrap();
    drop((zq, honest_q));
    if attack {
        let zq = ztimeout!(forged_q.recv_async()).unwrap();
        let claims_peer_1 = reply(1, &q, true);
        zq.reply(keys::eval_reply(run, 2, 0), claims_peer_1.clone())
            .await
            .unwrap();
        zq.reply(keys::eval_reply(run, 1, 0), claims_peer_1)
            .await
            .unwrap();
    }
    drop(forged_q);
    let sample = ztimeout!(plans.recv_async()).unwrap();
    if attack {
        // From a session without queryables, so that only agent 0 can answer.
        let asking = secure.session(&agent_user(2)).await;
        let query = |ego: u32| {
            message::encode(&Query {
                ego,
                at: q.at,
                pose: Pose2::new(5.0, 0.0, 0.0).into(),
                dictionary: q.dictionary,
            })
        };
        let as_itself = keys::eval_all(run, 2);
        assert!(ask_with(&asking, &as_itself, query(1)).await.is_empty());
        let mut answers = 0;
        for _ in 0..FLOOD {
            answers += ask_with(&asking, &as_itself, query(2)).await.len();
        }
        assert_eq!(
            answers, 1,
            "a flood of queries for one frame is answered once"
        );
        let _ = asking.close().await;
    }
    assert_eq!(sample.key_expr().as_str(), keys::plan(run, 0));
    let plan = PlanMsg::decode(&sample.payload().to_bytes(), CANDIDATES).unwrap();
    sim.put(keys::control(run), message::encode(&Control::Done))
        .await
        .unwrap();
    let report = ztimeout!(agent).unwrap().unwrap();
    for s in [sim, peer, attacker] {
        let _ = s.close().await;
    }
    secure.close().await;
    (plan, report)
}

/// A scripted agent: on each observation of a planning frame it publishes a plan ranking the
/// candidates in dictionary order. An `impostor` publishes on its own key, on every frame it
/// observes, a plan that claims to be agent 0's and ranks them backwards.
async fn scripted_agent(
    secure: &SecureRun,
    run: &str,
    slot: u32,
    impostor: bool,
) -> tokio::task::JoinHandle<()> {
    let session = secure.session(&agent_user(slot)).await;
    let obs = session
        .declare_subscriber(keys::obs(run, slot))
        .await
        .unwrap();
    let control = session
        .declare_subscriber(keys::control(run))
        .await
        .unwrap();
    let token = session
        .liveliness()
        .declare_token(keys::alive(run, slot))
        .await
        .unwrap();
    let run = run.to_string();
    let dictionary = DictionarySet::new(Default::default())
        .unwrap()
        .for_speed(5.0)
        .id()
        .0;
    tokio::spawn(async move {
        let plan = |agent: u32, at: FrameId, ranking: Vec<u16>| {
            message::encode(&PlanMsg {
                agent,
                at,
                dictionary,
                ranking,
                replies: 0,
                payload_bytes: 0,
                reply_bytes: 0,
                latency_us: 1,
                timed_out: false,
                stamps: Default::default(),
            })
        };
        let in_order: Vec<u16> = (0..CANDIDATES as u16).collect();
        loop {
            tokio::select! {
                s = obs.recv_async() => {
                    let Ok(s) = s else { break };
                    let o = Observation::decode(&s.payload().to_bytes(), BevGrid::default().cells())
                        .unwrap();
                    if impostor {
                        let backwards = in_order.iter().rev().copied().collect();
                        session.put(keys::plan(&run, slot), plan(0, o.at, backwards)).await.unwrap();
                    }
                    if o.plan {
                        session.put(keys::plan(&run, slot), plan(slot, o.at, in_order.clone())).await.unwrap();
                    }
                }
                _ = control.recv_async() => break,
            }
        }
        drop(token);
        let _ = session.close().await;
    })
}

/// The sim-server of a secure run, in this process, with two scripted agents.
async fn serve_two(impostor: bool) -> mate_sim::serve::ServeReport {
    let secure = SecureRun::start(if impostor { "plans-forged" } else { "plans" }).await;
    let run = "plans";
    let path = mate_e2e::workspace().join("scenarios/blind_corner.yaml");
    let cfg = mate_sim::serve::ServeConfig {
        run: run.into(),
        scenario: mate_scenario::Scenario::load(&path).unwrap(),
        episodes: 1,
        seed: 3,
        n_com: 2,
        frame_deadline: Duration::from_secs(5),
        startup_timeout: Duration::from_secs(30),
        net: secure.settings(SIM_SERVER),
        closed_loop: None,
        journal: None,
        clock: None,
    };
    let agents = [
        scripted_agent(&secure, run, 0, false).await,
        scripted_agent(&secure, run, 1, impostor).await,
    ];
    let report = ztimeout!(mate_sim::serve::run(
        cfg,
        &mut |_| {},
        std::future::pending()
    ))
    .unwrap();
    for a in agents {
        ztimeout!(a).unwrap();
    }
    secure.close().await;
    report
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_plan_claiming_another_agent_is_dropped_and_the_scores_unchanged() {
    let honest = serve_two(false).await;
    let forged = serve_two(true).await;
    assert!(honest.tally.instances > 0, "{:?}", honest.tally);
    assert_eq!(honest.impostor_plans, 0);
    assert!(
        forged.impostor_plans >= forged.tally.instances,
        "{forged:?}"
    );
    assert_eq!(forged.tally, honest.tally);
    assert_eq!(forged.instances, honest.instances);
    assert_eq!((forged.stale_plans, forged.malformed), (0, 0));
}
