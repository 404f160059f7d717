//! The agent process over Zenoh: one [`Vehicle`] behind a subscriber (observations),
//! queryables (peers' queries), a querier (its own queries), a publisher (plans) and a
//! liveliness token. One task owns the vehicle; each exchange (query → replies) runs in a task
//! of its own, so a vehicle keeps answering peers while it waits for its own replies.
//!
//! Under spatial routing ([`crate::routing`], the default of `agent run`) the queryables are
//! one per grid cell near the vehicle, re-declared on every observation before anything else of
//! that frame, and an ego asks its own cell; under flat routing there is one queryable, and an
//! ego asks every agent of the run.
//!
//! A query for a frame this vehicle has not built maps for yet is held (the Zenoh query stays
//! open) and answered once the maps exist; queries for a frame that is over are dropped, which
//! tells Zenoh this queryable is done. The ego's reply stream therefore ends when every live
//! peer answered or declined, or at the query deadline.
//!
//! Identities come from the keys (`mate_wire::keys`, which a secure run's access control ties
//! to the credentials): a query whose payload names another ego than its key, or a reply
//! another peer, is an impostor's and dropped. An ego gets one answer per frame: a further
//! query of the same ego for that frame or an earlier one is dropped unanswered, and at most
//! one query per ego is held, so a peer that floods queries costs this vehicle a key lookup
//! per extra query, not a reply.
//!
//! On the clock (`sim-server serve --clock`) every observation carries a reply deadline on
//! the wall clock: the ego fuses what replies have come by then and sends its plan at once;
//! the replies still in flight are counted and dropped. An observation that arrives after
//! its deadline (a vehicle that fell behind) only extends the history, so that the vehicle
//! catches up with the frames instead of planning ever later. Every plan carries the
//! instance's stamps (`mate_wire::message::Stamps`).

use crate::routing::{self, Incoming, Queryables, Routing};
use crate::vehicle::{Answer, Vehicle, VehicleCounters, VehicleError, VehicleTimes};
use mate_net::{NetError, NetSettings, WireStats, wire_stats};
use mate_wire::keys;
use mate_wire::message::{self, Control, FrameId, Observation, Query, Stamps, now_us};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::future::Future;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tracing::warn;
use zenoh::query::{ConsolidationMode, QueryTarget};

#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    #[error(transparent)]
    Net(#[from] NetError),
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error(transparent)]
    Vehicle(#[from] VehicleError),
    #[error(
        "the sim-server runs another scenario (digest {theirs:016x}, this agent's {ours:016x}): \
         give every process of the run the same scenario file and the same --set flags"
    )]
    OtherScenario { ours: u64, theirs: u64 },
}

/// Queries held for a later frame, at most: one per ego of the largest fleet measured
/// (`docs/scaling.md`) with room to spare, so that claimed ids cannot grow it without bound.
const MAX_HELD: usize = 256;

fn zerr(e: impl std::fmt::Display) -> NodeError {
    NodeError::Zenoh(e.to_string())
}

#[derive(Clone, Debug)]
pub struct NodeConfig {
    /// Run name: the `<run>` of every key.
    pub run: String,
    pub net: NetSettings,
    /// How long an ego waits for replies.
    pub query_deadline: Duration,
    /// Raster cells (observation check) and N·W (reply check).
    pub cells: usize,
    pub reply_values: usize,
    /// `mate_scenario::Scenario::digest` of this agent's scenario; an observation of another
    /// ends the agent with [`NodeError::OtherScenario`].
    pub scenario: u64,
    /// Answer each ego once per frame and hold at most one of its queries (module docs);
    /// false only to measure what the limit is worth (`coordinator bench-flood`).
    pub query_limit: bool,
    /// Copies of each of its own queries this agent sends: 1 for an honest agent; more makes it
    /// the flooder of `coordinator bench-flood` (the copies' replies are dropped).
    pub flood: u32,
    /// How long this agent stalls after taking each observation, before it forecasts: zero
    /// for an honest agent, more to measure what a slow one costs (`--stalled`).
    pub stall: Duration,
}

/// What an agent reports when the run ends (one JSON line on stdout from `agent run`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct NodeReport {
    pub id: u32,
    pub counters: VehicleCounters,
    /// Seconds per stage of the vehicle's pipeline (forecast, maps, answering, fusion).
    #[serde(default)]
    pub times: VehicleTimes,
    /// Payloads that failed to decode or validate, on any key.
    pub malformed: u64,
    /// Queries and replies whose payload names another agent than the key they came on
    /// (which, in a secure run, only that agent may use): dropped.
    #[serde(default)]
    pub impostors: u64,
    /// Queries dropped because their ego was already answered for that frame, or already had
    /// one held (module docs).
    #[serde(default)]
    pub rate_limited: u64,
    /// Extra copies of its own queries this agent sent (`NodeConfig::flood`).
    #[serde(default)]
    pub flood_sent: u64,
    pub queries_timed_out: u64,
    /// On the clock: replies that arrived after their ego's reply deadline, never fused.
    #[serde(default)]
    pub late_replies: u64,
    /// On the clock: observations that arrived after their reply deadline and only extended
    /// the history (module docs).
    #[serde(default)]
    pub late_observations: u64,
    /// Exchange round latencies (query sent → fused ranking), microseconds.
    pub latencies_us: Vec<u64>,
    /// This session's transport counters at the end of the run.
    pub wire: WireStats,
    /// The sim-server said the run is over (false: interrupted).
    pub completed: bool,
    /// Cell queryables declared and undeclared over the run (spatial routing; 0 when flat).
    #[serde(default)]
    pub cell_declarations: u64,
    /// The agent process's peak resident memory at the end of the run, kB.
    #[serde(default)]
    pub peak_rss_kb: u64,
    /// CPU seconds the agent process used over the run, user and system, all threads.
    #[serde(default)]
    pub cpu_s: f64,
}

/// One finished exchange: the query and the raw replies that came back before the deadline,
/// each with the key it came on, and the stamps so far.
struct Exchange {
    query: Query,
    replies: Vec<(String, Vec<u8>)>,
    started: Instant,
    timed_out: bool,
    stamps: Stamps,
}

/// What an exchange task hands the node's loop.
enum FromExchange {
    /// The wait is over: fuse and plan.
    Done(Exchange),
    /// Replies that came after the reply deadline, once the query closed.
    Late(u64),
}

/// One frame's own query, as [`Node::on_observation`] returns it.
struct Asked {
    query: Query,
    /// The frame before was a planning frame of the same episode ([`routing::query_key`]).
    paced: bool,
    /// On the clock, when to stop waiting for replies, µs since the Unix epoch.
    reply_deadline_us: Option<u64>,
    stamps: Stamps,
}

/// The agent's Zenoh endpoints for one run.
struct Endpoints {
    observations:
        zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    control: zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    queryables: Queryables,
    queries: tokio::sync::mpsc::UnboundedReceiver<Incoming>,
    asker: Asker,
    plans: zenoh::pubsub::Publisher<'static>,
    /// Declared last: once the sim-server sees the token, everything above is routable.
    _alive: zenoh::liveliness::LivelinessToken,
}

impl Endpoints {
    async fn declare(
        session: &zenoh::Session,
        run: &str,
        id: u32,
        deadline: Duration,
        routing: Routing,
    ) -> Result<Self, NodeError> {
        let observations = session
            .declare_subscriber(keys::obs(run, id))
            .await
            .map_err(zerr)?;
        let control = session
            .declare_subscriber(keys::control(run))
            .await
            .map_err(zerr)?;
        let (queryables, queries) = Queryables::declare(session, run, id, routing)
            .await
            .map_err(zerr)?;
        let asker = match routing {
            Routing::Flat => Asker::Flat(Arc::new(
                session
                    .declare_querier(keys::eval_all(run, id))
                    .target(QueryTarget::All)
                    .consolidation(ConsolidationMode::None)
                    .timeout(deadline)
                    .await
                    .map_err(zerr)?,
            )),
            Routing::Spatial(_) => Asker::Spatial {
                session: session.clone(),
                run: run.to_string(),
                routing,
                deadline,
            },
        };
        let plans = session
            .declare_publisher(keys::plan(run, id))
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .await
            .map_err(zerr)?;
        let alive = session
            .liveliness()
            .declare_token(keys::alive(run, id))
            .await
            .map_err(zerr)?;
        Ok(Self {
            observations,
            control,
            queryables,
            queries,
            asker,
            plans,
            _alive: alive,
        })
    }
}

/// How an ego sends its query: one querier on every agent's key, or a get on its own cell.
#[derive(Clone)]
enum Asker {
    Flat(Arc<zenoh::query::Querier<'static>>),
    Spatial {
        session: zenoh::Session,
        run: String,
        routing: Routing,
        deadline: Duration,
    },
}

impl Asker {
    async fn ask(
        &self,
        q: &Query,
        after_planning_frame: bool,
    ) -> zenoh::Result<zenoh::handlers::FifoChannelHandler<zenoh::query::Reply>> {
        let payload = message::encode(q);
        match self {
            Self::Flat(querier) => querier.get().payload(payload).await,
            Self::Spatial {
                session,
                run,
                routing,
                deadline,
            } => {
                // The cell of the pose the peers see in the query, so that theirs and ours agree.
                let ego = (q.ego, &q.pose.pose());
                let key = routing::query_key(routing, run, ego, after_planning_frame);
                session
                    .get(key)
                    .target(QueryTarget::All)
                    .consolidation(ConsolidationMode::None)
                    .timeout(*deadline)
                    .payload(payload)
                    .await
            }
        }
    }
}

/// The vehicle with what its event handlers share.
struct Node {
    vehicle: Vehicle,
    cfg: NodeConfig,
    /// Queries for a frame whose maps are still to come, with the key to reply on.
    pending: Vec<(Query, zenoh::query::Query, String)>,
    /// The last frame each ego was answered for (or has a query held for).
    answered: BTreeMap<u32, FrameId>,
    /// The last frame taken, and whether it was a planning frame (`Observation::forecast`).
    last_frame: Option<(FrameId, bool)>,
    report: NodeReport,
}

/// Runs the agent of `vehicle` with flat routing until the sim-server's `Done` or `shutdown`
/// (see [`run_routed`]).
pub async fn run(
    cfg: NodeConfig,
    vehicle: Vehicle,
    shutdown: impl Future<Output = ()>,
) -> Result<NodeReport, NodeError> {
    run_routed(cfg, Routing::Flat, vehicle, shutdown).await
}

/// Runs the agent of `vehicle`, its queries and queryables routed as `routing` says, until the
/// sim-server's `Done` or `shutdown`. Every agent of a run must route alike.
pub async fn run_routed(
    cfg: NodeConfig,
    routing: Routing,
    vehicle: Vehicle,
    shutdown: impl Future<Output = ()>,
) -> Result<NodeReport, NodeError> {
    let id = vehicle.id();
    let session = zenoh::open(cfg.net.client_config()?).await.map_err(zerr)?;
    let mut ends = Endpoints::declare(&session, &cfg.run, id, cfg.query_deadline, routing).await?;
    let mut node = Node {
        report: NodeReport {
            id,
            ..NodeReport::default()
        },
        vehicle,
        cfg,
        pending: Vec::new(),
        answered: BTreeMap::new(),
        last_frame: None,
    };
    let (done_tx, mut done_rx) = tokio::sync::mpsc::unbounded_channel::<FromExchange>();
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => break,
            sample = ends.control.recv_async() => {
                let Ok(sample) = sample else { break };
                if node.on_control(&sample.payload().to_bytes()) {
                    break;
                }
            }
            sample = ends.observations.recv_async() => {
                let Ok(sample) = sample else { break };
                let bytes = sample.payload().to_bytes();
                if let Some(asked) = node.on_observation(&bytes, &mut ends.queryables).await? {
                    for _ in 1..node.cfg.flood {
                        spawn_flood(ends.asker.clone(), asked.query, asked.paced);
                        node.report.flood_sent += 1;
                    }
                    spawn_exchange(ends.asker.clone(), asked, node.cfg.query_deadline, done_tx.clone());
                }
            }
            incoming = ends.queries.recv() => {
                let Some(incoming) = incoming else { break };
                node.on_query(incoming, &ends.queryables).await;
            }
            Some(from) = done_rx.recv() => match from {
                FromExchange::Done(ex) => node.on_exchange(ex, &ends.plans).await,
                FromExchange::Late(n) => node.report.late_replies += n,
            },
        }
    }
    let Node {
        vehicle,
        mut report,
        pending,
        ..
    } = node;
    drop(pending);
    report.counters = vehicle.counters;
    report.times = vehicle.times;
    report.cell_declarations = ends.queryables.changes;
    report.peak_rss_kb = peak_rss_kb();
    report.cpu_s = process_cpu_s();
    report.wire = wire_stats(&session, "client").await.unwrap_or_else(|e| {
        warn!(agent = id, "{e}");
        WireStats::default()
    });
    drop(ends);
    let _ = session.close().await;
    Ok(report)
}

/// This process's peak resident memory (`VmHWM` of /proc/self/status), kB; 0 where there is
/// no such file.
fn peak_rss_kb() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or(0)
}

/// CPU seconds (user and system) this process has used, all threads; 0 off Linux.
fn process_cpu_s() -> f64 {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: getrusage only writes the struct it is given.
        let mut u: libc::rusage = unsafe { std::mem::zeroed() };
        if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } == 0 {
            let s = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
            return s(u.ru_utime) + s(u.ru_stime);
        }
    }
    0.0
}

/// Sends a copy of `q` to the peers and drops what comes back (a flooder's extra query).
fn spawn_flood(asker: Asker, q: Query, after_planning_frame: bool) {
    tokio::spawn(async move {
        if let Ok(rx) = asker.ask(&q, after_planning_frame).await {
            while rx.recv_async().await.is_ok() {}
        }
    });
}

/// Sends the query to the peers and hands what came back by the deadline to the node's loop,
/// so that the vehicle keeps answering its peers meanwhile. On the clock the wait also ends
/// at the reply deadline; what comes after it is counted, not fused.
fn spawn_exchange(
    asker: Asker,
    asked: Asked,
    deadline: Duration,
    done: tokio::sync::mpsc::UnboundedSender<FromExchange>,
) {
    tokio::spawn(async move {
        let Asked {
            query: q,
            paced,
            reply_deadline_us,
            mut stamps,
        } = asked;
        let started = Instant::now();
        stamps.queried_us = now_us();
        // The wall-clock deadline as a point of the monotonic clock the wait runs on.
        let until = reply_deadline_us.map(|d| {
            tokio::time::Instant::now() + Duration::from_micros(d.saturating_sub(now_us()))
        });
        let mut replies = Vec::new();
        let mut late = None;
        match asker.ask(&q, paced).await {
            Ok(rx) => loop {
                let next = match until {
                    Some(t) => match tokio::time::timeout_at(t, rx.recv_async()).await {
                        Ok(r) => r,
                        Err(_) => {
                            late = Some(rx);
                            break;
                        }
                    },
                    None => rx.recv_async().await,
                };
                let Ok(reply) = next else { break };
                if let Ok(s) = reply.result() {
                    let key = s.key_expr().as_str().to_string();
                    replies.push((key, s.payload().to_bytes().into_owned()));
                    stamps.replies_us.push(started.elapsed().as_micros() as u32);
                }
            },
            Err(e) => warn!(agent = q.ego, "query failed: {e}"),
        }
        stamps.fusing_us = now_us();
        let timed_out = late.is_some() || started.elapsed() + Duration::from_millis(2) >= deadline;
        let _ = done.send(FromExchange::Done(Exchange {
            query: q,
            replies,
            started,
            timed_out,
            stamps,
        }));
        if let Some(rx) = late {
            let mut n = 0;
            while let Ok(reply) = rx.recv_async().await {
                n += reply.result().is_ok() as u64;
            }
            if n > 0 {
                let _ = done.send(FromExchange::Late(n));
            }
        }
    });
}

impl Node {
    fn id(&self) -> u32 {
        self.vehicle.id()
    }

    /// Whether the sim-server ended the run.
    fn on_control(&mut self, bytes: &[u8]) -> bool {
        match Control::decode(bytes) {
            Ok(Control::Done) => {
                self.report.completed = true;
                true
            }
            Err(e) => {
                self.report.malformed += 1;
                warn!(agent = self.id(), "dropped a control message: {e}");
                false
            }
        }
    }

    /// Takes a frame: serves the cells around its pose first (spatial routing), then runs the
    /// vehicle, answers the queries held for the frame and returns this vehicle's own query,
    /// with whether the frame before was a planning frame of the same episode (which routes
    /// it spatially, [`routing::query_key`]). An observation of another scenario is an error:
    /// this agent would draw other conditions.
    async fn on_observation(
        &mut self,
        bytes: &[u8],
        queryables: &mut Queryables,
    ) -> Result<Option<Asked>, NodeError> {
        let observed_us = now_us();
        let mut obs = match Observation::decode(bytes, self.cfg.cells) {
            Ok(o) => o,
            Err(e) => {
                self.report.malformed += 1;
                warn!(agent = self.id(), "dropped an observation: {e}");
                return Ok(None);
            }
        };
        if obs.scenario != self.cfg.scenario {
            return Err(NodeError::OtherScenario {
                ours: self.cfg.scenario,
                theirs: obs.scenario,
            });
        }
        if let Err(e) = queryables.follow(&obs.pose.pose()).await {
            warn!(
                agent = self.id(),
                "frame {:?}: cells not (un)declared: {e}", obs.at
            );
        }
        if !self.cfg.stall.is_zero() {
            tokio::time::sleep(self.cfg.stall).await;
        }
        if obs.reply_deadline_us.is_some_and(|d| now_us() >= d) {
            // Too late to plan or to answer for this frame: keep the history whole only.
            self.report.late_observations += 1;
            obs.forecast = false;
            obs.plan = false;
        }
        let query = match self.vehicle.on_observation(&obs) {
            Ok(q) => q,
            Err(e) => {
                warn!(agent = self.id(), "frame {:?}: {e}", obs.at);
                None
            }
        };
        for (q, zq, key) in std::mem::take(&mut self.pending) {
            self.answer(q, zq, key).await;
        }
        let paced = self.last_frame.is_some_and(|(at, planning)| {
            planning && at.episode == obs.at.episode && at.frame + 1 == obs.at.frame
        });
        self.last_frame = Some((obs.at, obs.forecast));
        Ok(query.map(|query| Asked {
            query,
            paced,
            reply_deadline_us: obs.reply_deadline_us,
            stamps: Stamps {
                observed_us,
                ..Stamps::default()
            },
        }))
    }

    async fn on_query(&mut self, incoming: Incoming, queryables: &Queryables) {
        let Incoming { cell, query: zq } = incoming;
        match zq.payload().map(|p| Query::decode(&p.to_bytes())) {
            Some(Ok(q)) if keys::asker_of(zq.key_expr().as_str()) != Some(q.ego) => {
                self.report.impostors += 1;
                warn!(
                    agent = self.id(),
                    "dropped a query on {} that claims to be ego {}",
                    zq.key_expr(),
                    q.ego
                );
            }
            Some(Ok(q))
                if self.cfg.query_limit
                    && self.answered.get(&q.ego).is_some_and(|last| q.at <= *last) =>
            {
                self.report.rate_limited += 1;
            }
            Some(Ok(q)) => {
                // `None`: the same query, come through another of our cells, answers there.
                if let Some(key) = queryables.reply_key(cell, (q.ego, &q.pose.pose())) {
                    self.answer(q, zq, key).await;
                }
            }
            Some(Err(e)) => {
                self.report.malformed += 1;
                warn!(agent = self.id(), "dropped a query: {e}");
            }
            None => {
                self.report.malformed += 1;
                warn!(agent = self.id(), "dropped a query without payload");
            }
        }
    }

    /// Answers `zq` now, or holds it when its frame's maps are still to come. Dropping a
    /// query without a reply finalises it for the querier. A reply the link conditions delay
    /// is sent that much later, from a task of its own (the vehicle goes on meanwhile); a lost
    /// one, or one the send budget drops, is never sent, so the wire carries what a real radio
    /// would.
    async fn answer(&mut self, q: Query, zq: zenoh::query::Query, key: String) {
        let (bytes, after_ms) = match self.vehicle.answer(&q) {
            Answer::Reply { bytes, after_ms } | Answer::Late { bytes, after_ms } => {
                (bytes, after_ms)
            }
            Answer::NotYet => {
                let held =
                    self.pending.len() >= MAX_HELD || self.pending.iter().any(|p| p.0.ego == q.ego);
                if self.cfg.query_limit && held {
                    self.report.rate_limited += 1;
                } else {
                    self.answered.insert(q.ego, q.at);
                    self.pending.push((q, zq, key));
                }
                return;
            }
            Answer::Lost
            | Answer::OverBudget
            | Answer::Own
            | Answer::Stale
            | Answer::OutOfRange
            | Answer::UnknownDictionary => return,
        };
        self.answered.insert(q.ego, q.at);
        let id = self.id();
        let send = async move {
            if let Err(e) = zq.reply(&key, bytes).await {
                warn!(agent = id, "reply not sent: {e}");
            }
        };
        if after_ms > 0.0 {
            tokio::spawn(async move {
                tokio::time::sleep(Duration::from_secs_f64(after_ms / 1e3)).await;
                send.await;
            });
        } else {
            send.await;
        }
    }

    /// Fuses an exchange's replies and publishes the plan. A reply's peer is the one its key
    /// names; a payload that claims another is an impostor's.
    async fn on_exchange(&mut self, ex: Exchange, plans: &zenoh::pubsub::Publisher<'_>) {
        let mut replies = Vec::with_capacity(ex.replies.len());
        let receipt = self.vehicle.config().receipt();
        for (key, bytes) in &ex.replies {
            match receipt.decode(bytes, self.cfg.reply_values) {
                Ok(r) if keys::agent_id_of(key) != Some(r.reply.peer) => {
                    self.report.impostors += 1;
                    warn!(
                        agent = self.id(),
                        "dropped a reply on {key} that claims to be peer {}", r.reply.peer
                    );
                }
                Ok(r) => replies.push(r),
                Err(e) => {
                    self.report.malformed += 1;
                    warn!(agent = self.id(), "dropped a reply: {e}");
                }
            }
        }
        self.report.queries_timed_out += ex.timed_out as u64;
        match self.vehicle.plan(&ex.query, replies) {
            Ok(mut plan) => {
                // Query sent → ranking ready: the exchange's wait and the fusion.
                plan.latency_us = ex.started.elapsed().as_micros() as u64;
                plan.timed_out = ex.timed_out;
                plan.stamps = ex.stamps;
                plan.stamps.sent_us = now_us();
                self.report.latencies_us.push(plan.latency_us);
                if let Err(e) = plans.put(message::encode(&plan)).await {
                    warn!(agent = plan.agent, "plan not sent: {e}");
                }
            }
            Err(e) => warn!(agent = self.id(), "frame {:?}: no plan: {e}", ex.query.at),
        }
    }
}
