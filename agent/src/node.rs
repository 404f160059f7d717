//! The agent process over Zenoh: one [`Vehicle`] behind a subscriber (observations), a
//! queryable (peers' queries), a querier (its own queries to every peer), a publisher (plans)
//! and a liveliness token. One task owns the vehicle; each exchange (query → replies) runs in
//! a task of its own, so a vehicle keeps answering peers while it waits for its own replies.
//!
//! A query for a frame this vehicle has not built maps for yet is held (the Zenoh query stays
//! open) and answered once the maps exist; queries for a frame that is over are dropped, which
//! tells Zenoh this queryable is done. The ego's reply stream therefore ends when every live
//! peer answered or declined, or at the query deadline.

use crate::vehicle::{Answer, Vehicle, VehicleCounters, VehicleError, VehicleTimes};
use mate_net::{NetError, NetSettings, WireStats, wire_stats};
use mate_wire::keys;
use mate_wire::message::{self, Control, Observation, Query, ReplyMsg};
use serde::{Deserialize, Serialize};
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
    pub queries_timed_out: u64,
    /// Exchange round latencies (query sent → fused ranking), microseconds.
    pub latencies_us: Vec<u64>,
    /// This session's transport counters at the end of the run.
    pub wire: WireStats,
    /// The sim-server said the run is over (false: interrupted).
    pub completed: bool,
}

/// One finished exchange: the query and the raw replies that came back before the deadline.
struct Exchange {
    query: Query,
    replies: Vec<Vec<u8>>,
    started: Instant,
    timed_out: bool,
}

/// The agent's Zenoh endpoints for one run.
struct Endpoints {
    observations:
        zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    control: zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    queries: zenoh::query::Queryable<zenoh::handlers::FifoChannelHandler<zenoh::query::Query>>,
    querier: Arc<zenoh::query::Querier<'static>>,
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
    ) -> Result<Self, NodeError> {
        let observations = session
            .declare_subscriber(keys::obs(run, id))
            .await
            .map_err(zerr)?;
        let control = session
            .declare_subscriber(keys::control(run))
            .await
            .map_err(zerr)?;
        let queries = session
            .declare_queryable(keys::eval(run, id))
            .await
            .map_err(zerr)?;
        let querier = session
            .declare_querier(keys::eval_all(run))
            .target(QueryTarget::All)
            .consolidation(ConsolidationMode::None)
            .timeout(deadline)
            .await
            .map_err(zerr)?;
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
            queries,
            querier: Arc::new(querier),
            plans,
            _alive: alive,
        })
    }
}

/// The vehicle with what its event handlers share.
struct Node {
    vehicle: Vehicle,
    cfg: NodeConfig,
    /// This agent's reply key.
    my_eval: String,
    /// Queries for a frame whose maps are still to come.
    pending: Vec<(Query, zenoh::query::Query)>,
    report: NodeReport,
}

/// Runs the agent of `vehicle` until the sim-server's `Done` or `shutdown`.
pub async fn run(
    cfg: NodeConfig,
    vehicle: Vehicle,
    shutdown: impl Future<Output = ()>,
) -> Result<NodeReport, NodeError> {
    let id = vehicle.id();
    let session = zenoh::open(cfg.net.client_config()?).await.map_err(zerr)?;
    let ends = Endpoints::declare(&session, &cfg.run, id, cfg.query_deadline).await?;
    let mut node = Node {
        my_eval: keys::eval(&cfg.run, id),
        report: NodeReport {
            id,
            ..NodeReport::default()
        },
        vehicle,
        cfg,
        pending: Vec::new(),
    };
    let (done_tx, mut done_rx) = tokio::sync::mpsc::unbounded_channel::<Exchange>();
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
                if let Some(q) = node.on_observation(&sample.payload().to_bytes()).await? {
                    spawn_exchange(ends.querier.clone(), q, node.cfg.query_deadline, done_tx.clone());
                }
            }
            zq = ends.queries.recv_async() => {
                let Ok(zq) = zq else { break };
                node.on_query(zq).await;
            }
            Some(ex) = done_rx.recv() => node.on_exchange(ex, &ends.plans).await,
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
    report.wire = wire_stats(&session, "client").await.unwrap_or_else(|e| {
        warn!(agent = id, "{e}");
        WireStats::default()
    });
    drop(ends);
    let _ = session.close().await;
    Ok(report)
}

/// Sends `q` to every peer and hands what came back by the deadline to the node's loop, so
/// that the vehicle keeps answering its peers meanwhile.
fn spawn_exchange(
    querier: Arc<zenoh::query::Querier<'static>>,
    q: Query,
    deadline: Duration,
    done: tokio::sync::mpsc::UnboundedSender<Exchange>,
) {
    tokio::spawn(async move {
        let started = Instant::now();
        let mut replies = Vec::new();
        match querier.get().payload(message::encode(&q)).await {
            Ok(rx) => {
                while let Ok(reply) = rx.recv_async().await {
                    if let Ok(s) = reply.result() {
                        replies.push(s.payload().to_bytes().into_owned());
                    }
                }
            }
            Err(e) => warn!(agent = q.ego, "query failed: {e}"),
        }
        let timed_out = started.elapsed() + Duration::from_millis(2) >= deadline;
        let _ = done.send(Exchange {
            query: q,
            replies,
            started,
            timed_out,
        });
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

    /// Takes a frame; answers the queries held for it; returns this vehicle's own query. An
    /// observation of another scenario is an error: this agent would draw other conditions.
    async fn on_observation(&mut self, bytes: &[u8]) -> Result<Option<Query>, NodeError> {
        let obs = match Observation::decode(bytes, self.cfg.cells) {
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
        let query = match self.vehicle.on_observation(&obs) {
            Ok(q) => q,
            Err(e) => {
                warn!(agent = self.id(), "frame {:?}: {e}", obs.at);
                None
            }
        };
        for (q, zq) in std::mem::take(&mut self.pending) {
            self.answer(q, zq).await;
        }
        Ok(query)
    }

    async fn on_query(&mut self, zq: zenoh::query::Query) {
        match zq.payload().map(|p| Query::decode(&p.to_bytes())) {
            Some(Ok(q)) => self.answer(q, zq).await,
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
    async fn answer(&mut self, q: Query, zq: zenoh::query::Query) {
        let (reply, after_ms) = match self.vehicle.answer(&q) {
            Answer::Reply { reply, after_ms } | Answer::Late { reply, after_ms } => {
                (reply, after_ms)
            }
            Answer::NotYet => return self.pending.push((q, zq)),
            Answer::Lost
            | Answer::OverBudget
            | Answer::Own
            | Answer::Stale
            | Answer::OutOfRange
            | Answer::UnknownDictionary => return,
        };
        let (key, bytes, id) = (self.my_eval.clone(), message::encode(&reply), self.id());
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

    /// Fuses an exchange's replies and publishes the plan.
    async fn on_exchange(&mut self, ex: Exchange, plans: &zenoh::pubsub::Publisher<'_>) {
        let mut replies = Vec::with_capacity(ex.replies.len());
        for bytes in &ex.replies {
            match ReplyMsg::decode(bytes, self.cfg.reply_values) {
                Ok(r) => replies.push(r),
                Err(e) => {
                    self.report.malformed += 1;
                    warn!(agent = self.id(), "dropped a reply: {e}");
                }
            }
        }
        self.report.queries_timed_out += ex.timed_out as u64;
        let latency = ex.started.elapsed().as_micros() as u64;
        match self.vehicle.plan(&ex.query, replies, latency, ex.timed_out) {
            Ok(mut plan) => {
                plan.latency_us = ex.started.elapsed().as_micros() as u64;
                self.report.latencies_us.push(plan.latency_us);
                if let Err(e) = plans.put(message::encode(&plan)).await {
                    warn!(agent = plan.agent, "plan not sent: {e}");
                }
            }
            Err(e) => warn!(agent = self.id(), "frame {:?}: no plan: {e}", ex.query.at),
        }
    }
}
