//! The agent process over Zenoh: one [`Vehicle`] behind a subscriber (observations), a
//! queryable (peers' queries), a querier (its own queries to every peer), a publisher (plans)
//! and a liveliness token. One task owns the vehicle; each exchange (query → replies) runs in
//! a task of its own, so a vehicle keeps answering peers while it waits for its own replies.
//!
//! A query for a frame this vehicle has not built maps for yet is held (the Zenoh query stays
//! open) and answered once the maps exist; queries for a frame that is over are dropped, which
//! tells Zenoh this queryable is done. The ego's reply stream therefore ends when every live
//! peer answered or declined, or at the query deadline.

use crate::vehicle::{Answer, Vehicle, VehicleCounters, VehicleError};
use mate_wire::keys;
use mate_wire::message::{self, Control, Observation, PlanMsg, Query, ReplyMsg};
use mate_wire::net::{CommonArgs, NetError, WireStats, wire_stats};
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
}

fn zerr(e: impl std::fmt::Display) -> NodeError {
    NodeError::Zenoh(e.to_string())
}

#[derive(Clone, Debug)]
pub struct NodeConfig {
    /// Run name: the `<run>` of every key.
    pub run: String,
    pub net: CommonArgs,
    /// How long an ego waits for replies.
    pub query_deadline: Duration,
    /// Raster cells (observation check) and N·W (reply check).
    pub cells: usize,
    pub reply_values: usize,
    pub candidates: usize,
}

/// What an agent reports when the run ends (one JSON line on stdout from `agent run`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct NodeReport {
    pub id: u32,
    pub counters: VehicleCounters,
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

struct Exchange {
    query: Query,
    replies: Vec<Vec<u8>>,
    started: Instant,
    timed_out: bool,
}

/// Runs the agent of `vehicle` until the sim-server's `Done` or `shutdown`.
pub async fn run(
    cfg: NodeConfig,
    mut vehicle: Vehicle,
    shutdown: impl Future<Output = ()>,
) -> Result<NodeReport, NodeError> {
    let id = vehicle.id();
    let run = cfg.run.as_str();
    let session = zenoh::open(cfg.net.client_config()?).await.map_err(zerr)?;
    let obs_sub = session
        .declare_subscriber(keys::obs(run, id))
        .await
        .map_err(zerr)?;
    let control_sub = session
        .declare_subscriber(keys::control(run))
        .await
        .map_err(zerr)?;
    let my_eval = keys::eval(run, id);
    let queryable = session.declare_queryable(&my_eval).await.map_err(zerr)?;
    let querier = Arc::new(
        session
            .declare_querier(keys::eval_all(run))
            .target(QueryTarget::All)
            .consolidation(ConsolidationMode::None)
            .timeout(cfg.query_deadline)
            .await
            .map_err(zerr)?,
    );
    let plan_pub = session
        .declare_publisher(keys::plan(run, id))
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .await
        .map_err(zerr)?;
    // Declared last: once the sim-server sees the token, everything above is routable.
    let token = session
        .liveliness()
        .declare_token(keys::alive(run, id))
        .await
        .map_err(zerr)?;

    let mut report = NodeReport {
        id,
        ..NodeReport::default()
    };
    let (done_tx, mut done_rx) = tokio::sync::mpsc::unbounded_channel::<Exchange>();
    let mut pending: Vec<(Query, zenoh::query::Query)> = Vec::new();
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => break,
            sample = control_sub.recv_async() => {
                let Ok(sample) = sample else { break };
                match Control::decode(&sample.payload().to_bytes()) {
                    Ok(Control::Done) => {
                        report.completed = true;
                        break;
                    }
                    Err(e) => {
                        report.malformed += 1;
                        warn!(agent = id, "dropped a control message: {e}");
                    }
                }
            }
            sample = obs_sub.recv_async() => {
                let Ok(sample) = sample else { break };
                let obs = match Observation::decode(&sample.payload().to_bytes(), cfg.cells) {
                    Ok(o) => o,
                    Err(e) => {
                        report.malformed += 1;
                        warn!(agent = id, "dropped an observation: {e}");
                        continue;
                    }
                };
                let query = match vehicle.on_observation(&obs) {
                    Ok(q) => q,
                    Err(e) => {
                        warn!(agent = id, "frame {:?}: {e}", obs.at);
                        None
                    }
                };
                // Queries that arrived before these maps existed.
                let held = std::mem::take(&mut pending);
                for (q, zq) in held {
                    if let Some(back) = answer(&mut vehicle, &my_eval, q, zq).await {
                        pending.push(back);
                    }
                }
                if let Some(q) = query {
                    let querier = querier.clone();
                    let tx = done_tx.clone();
                    let deadline = cfg.query_deadline;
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
                        let _ = tx.send(Exchange { query: q, replies, started, timed_out });
                    });
                }
            }
            zq = queryable.recv_async() => {
                let Ok(zq) = zq else { break };
                let decoded = zq.payload().map(|p| Query::decode(&p.to_bytes()));
                match decoded {
                    Some(Ok(q)) => {
                        if let Some(back) = answer(&mut vehicle, &my_eval, q, zq).await {
                            pending.push(back);
                        }
                    }
                    Some(Err(e)) => {
                        report.malformed += 1;
                        warn!(agent = id, "dropped a query: {e}");
                    }
                    None => {
                        report.malformed += 1;
                        warn!(agent = id, "dropped a query without payload");
                    }
                }
            }
            Some(ex) = done_rx.recv() => {
                let mut replies = Vec::with_capacity(ex.replies.len());
                for bytes in &ex.replies {
                    match ReplyMsg::decode(bytes, cfg.reply_values) {
                        Ok(r) => replies.push(r),
                        Err(e) => {
                            report.malformed += 1;
                            warn!(agent = id, "dropped a reply: {e}");
                        }
                    }
                }
                report.queries_timed_out += ex.timed_out as u64;
                let latency = ex.started.elapsed().as_micros() as u64;
                match vehicle.plan(&ex.query, replies, latency, ex.timed_out) {
                    Ok(mut plan) => {
                        plan.latency_us = ex.started.elapsed().as_micros() as u64;
                        report.latencies_us.push(plan.latency_us);
                        publish_plan(&plan_pub, &plan).await;
                    }
                    Err(e) => warn!(agent = id, "frame {:?}: no plan: {e}", ex.query.at),
                }
            }
        }
    }
    drop(pending);
    report.counters = vehicle.counters;
    report.wire = wire_stats(&session, "client").await.unwrap_or_else(|e| {
        warn!(agent = id, "{e}");
        WireStats::default()
    });
    drop(token);
    let _ = session.close().await;
    Ok(report)
}

async fn publish_plan(publisher: &zenoh::pubsub::Publisher<'_>, plan: &PlanMsg) {
    if let Err(e) = publisher.put(message::encode(plan)).await {
        warn!(agent = plan.agent, "plan not sent: {e}");
    }
}

/// Answers `zq` now, or hands it back when its frame's maps are still to come. Dropping a
/// query without a reply finalises it for the querier.
async fn answer(
    vehicle: &mut Vehicle,
    my_eval: &str,
    q: Query,
    zq: zenoh::query::Query,
) -> Option<(Query, zenoh::query::Query)> {
    match vehicle.answer(&q) {
        (Answer::Reply, Some(reply)) => {
            if let Err(e) = zq.reply(my_eval, message::encode(&reply)).await {
                warn!(agent = vehicle.id(), "reply not sent: {e}");
            }
            None
        }
        (Answer::NotYet, _) => Some((q, zq)),
        _ => None,
    }
}
