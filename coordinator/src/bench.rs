//! `coordinator bench-exchange`: one exchange round over real Zenoh sessions on loopback TCP,
//! in one process — a router, one ego and `agents − 1` responding peers in radio range, each
//! with its own session and a real [`Vehicle`] (maps from a fixed synthetic forecast, footprint
//! self-exclusion). Measures query sent → fused ranking (p50, p99), and bytes per reply: the
//! postcard payload, and on the wire from the responders' own transport counters (tx) and the
//! ego's (rx), as deltas over the measured rounds.

use mate_agent::forecaster::ForecasterError;
use mate_agent::vehicle::{Answer, ForecastModel, Vehicle, VehicleConfig, VehicleError};
use mate_planner::{CostParams, DictionarySet, Forecast, FusionRule, SelfExclusion};
use mate_wire::keys;
use mate_wire::message::{self, FrameId, Observation, Query, ReplyMsg};
use mate_wire::net::{CommonArgs, NetError, WireStats, free_loopback_endpoint, wire_stats};
use mate_wire::{BevGrid, Class, Pose2};
use serde::Serialize;
use std::sync::Arc;
use std::time::{Duration, Instant};
use zenoh::query::{ConsolidationMode, QueryTarget};

#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error(transparent)]
    Net(#[from] NetError),
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error(transparent)]
    Vehicle(#[from] VehicleError),
    #[error(transparent)]
    Planner(#[from] mate_planner::Error),
}

fn zerr(e: impl std::fmt::Display) -> BenchError {
    BenchError::Zenoh(e.to_string())
}

#[derive(Clone, Debug)]
pub struct BenchConfig {
    /// Vehicles, the ego included.
    pub agents: usize,
    pub rounds: usize,
    /// Pause between rounds (a real run paces one round per frame).
    pub interval: Duration,
    pub query_deadline: Duration,
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct BenchReport {
    pub agents: usize,
    pub rounds: usize,
    pub replies: u64,
    pub query_payload_bytes: usize,
    pub reply_payload_bytes: usize,
    /// Responders' tx bytes per reply (their only traffic is replies and query finals).
    pub wire_tx_bytes_per_reply: f64,
    /// Ego's rx bytes per reply.
    pub wire_rx_bytes_per_reply: f64,
    pub latency_p50_ms: f64,
    pub latency_p99_ms: f64,
    pub timed_out_rounds: usize,
}

/// A fixed forecast: a few vehicles around the grid's centre, softened so entropy is not 0.
struct FixedForecast(Forecast);

impl ForecastModel for FixedForecast {
    fn predict(&self, _input: &[f32]) -> Result<Forecast, ForecasterError> {
        Ok(self.0.clone())
    }
}

fn synthetic_forecast(grid: BevGrid, t_future: usize) -> Result<Forecast, mate_planner::Error> {
    let cells = grid.cells();
    let mut labels = vec![Class::Null as u8; t_future * cells];
    for t in 0..t_future {
        let frame = &mut labels[t * cells..(t + 1) * cells];
        let tau = (t + 1) as f64 * 0.5;
        grid.fill_box(
            &Pose2::new(4.0 * tau, 0.0, 0.0),
            4.5,
            1.8,
            Class::Ego as u8,
            frame,
        );
        for (x, y, h) in [(12.0, -8.0, 1.5), (-6.0, 10.0, 0.0), (18.0, 14.0, 3.0)] {
            grid.fill_box(
                &Pose2::new(x + 3.0 * tau * f64::cos(h), y + 3.0 * tau * f64::sin(h), h),
                4.5,
                1.8,
                Class::Allo as u8,
                frame,
            );
        }
    }
    let hard = Forecast::from_labels(grid, &labels)?;
    let soft: Vec<f32> = hard.data().iter().map(|&p| 0.05 + 0.85 * p).collect();
    Forecast::new(grid, soft)
}

pub async fn run(cfg: &BenchConfig) -> Result<BenchReport, BenchError> {
    let grid = BevGrid::default();
    let t_past = mate_wire::defaults::T_PAST;
    let vcfg = VehicleConfig {
        grid,
        t_past,
        frame_dt: mate_wire::defaults::FRAME_DT,
        radio_range: mate_wire::defaults::RADIO_RANGE,
        cost: CostParams::default(),
        exclusion: SelfExclusion::default(),
        rule: FusionRule::SumCostOverEntropy,
    };
    let model: Arc<dyn ForecastModel> = Arc::new(FixedForecast(synthetic_forecast(
        grid,
        mate_wire::defaults::T_FUTURE,
    )?));
    let set = Arc::new(DictionarySet::new(Default::default())?);
    let endpoint = free_loopback_endpoint()?;
    let router = zenoh::open(
        CommonArgs {
            listen: vec![endpoint.clone()],
            ..CommonArgs::default()
        }
        .router_config()?,
    )
    .await
    .map_err(zerr)?;
    let net = CommonArgs::connecting_to(&endpoint);
    let run = format!("bench{}", std::process::id());
    let at = FrameId {
        episode: 0,
        frame: 0,
    };
    let observation = |i: usize| {
        let a = i as f64 * std::f64::consts::TAU / cfg.agents.max(1) as f64;
        let r = if i == 0 { 0.0 } else { 25.0 };
        Observation {
            at,
            vehicle: i as u32,
            length: 4.5,
            width: 1.8,
            pose: Pose2::new(r * a.cos(), r * a.sin(), a).into(),
            hits: vec![0; grid.cells()],
            forecast: true,
            plan: i == 0,
        }
    };

    let mut peers = Vec::new();
    let mut tasks = Vec::new();
    for i in 1..cfg.agents {
        let mut v = Vehicle::new(i as u32, vcfg.clone(), set.clone(), model.clone())?;
        v.on_observation(&observation(i))?;
        let session = zenoh::open(net.client_config()?).await.map_err(zerr)?;
        let key = keys::eval(&run, i as u32);
        let queryable = session.declare_queryable(&key).await.map_err(zerr)?;
        tasks.push(tokio::spawn(async move {
            while let Ok(zq) = queryable.recv_async().await {
                let Some(Ok(q)) = zq.payload().map(|p| Query::decode(&p.to_bytes())) else {
                    continue;
                };
                if let (Answer::Reply, Some(r)) = v.answer(&q) {
                    let _ = zq.reply(&key, message::encode(&r)).await;
                }
            }
        }));
        peers.push(session);
    }
    let mut ego = Vehicle::new(0, vcfg.clone(), set.clone(), model.clone())?;
    let query = ego
        .on_observation(&observation(0))?
        .ok_or_else(|| zerr("the ego does not plan"))?;
    let session = zenoh::open(net.client_config()?).await.map_err(zerr)?;
    let querier = session
        .declare_querier(keys::eval_all(&run))
        .target(QueryTarget::All)
        .consolidation(ConsolidationMode::None)
        .timeout(cfg.query_deadline)
        .await
        .map_err(zerr)?;
    let values = mate_wire::defaults::CANDIDATES * mate_wire::defaults::WAYPOINTS;
    // Let the declarations settle, then warm up.
    tokio::time::sleep(Duration::from_millis(300)).await;
    for _ in 0..10 {
        let replies = round(&querier, &query, values).await;
        ego.plan(&query, replies, 0, false)?;
    }
    let sum = |v: &[WireStats]| {
        v.iter().fold(WireStats::default(), |a, s| WireStats {
            tx_bytes: a.tx_bytes + s.tx_bytes,
            rx_bytes: a.rx_bytes + s.rx_bytes,
        })
    };
    let mut before = Vec::new();
    for p in &peers {
        before.push(wire_stats(p, "client").await?);
    }
    let ego_before = wire_stats(&session, "client").await?;
    let mut latencies = Vec::with_capacity(cfg.rounds);
    let (mut replies_total, mut timed_out, mut reply_bytes) = (0u64, 0usize, 0usize);
    for _ in 0..cfg.rounds {
        tokio::time::sleep(cfg.interval).await;
        let t = Instant::now();
        let replies = round(&querier, &query, values).await;
        if t.elapsed() + Duration::from_millis(2) >= cfg.query_deadline {
            timed_out += 1;
        }
        replies_total += replies.len() as u64;
        if let Some(r) = replies.first() {
            reply_bytes = message::encode(r).len();
        }
        std::hint::black_box(ego.plan(&query, replies, 0, false)?);
        latencies.push(t.elapsed().as_micros() as u64);
    }
    let ego_after = wire_stats(&session, "client").await?;
    let mut after = Vec::new();
    for p in &peers {
        after.push(wire_stats(p, "client").await?);
    }
    let (b, a) = (sum(&before), sum(&after));
    let per = |x: u64| {
        if replies_total == 0 {
            0.0
        } else {
            x as f64 / replies_total as f64
        }
    };
    for t in tasks {
        t.abort();
    }
    for p in peers {
        let _ = p.close().await;
    }
    let _ = session.close().await;
    let _ = router.close().await;
    Ok(BenchReport {
        agents: cfg.agents,
        rounds: cfg.rounds,
        replies: replies_total,
        query_payload_bytes: message::encode(&query).len(),
        reply_payload_bytes: reply_bytes,
        wire_tx_bytes_per_reply: per(a.tx_bytes - b.tx_bytes),
        wire_rx_bytes_per_reply: per(ego_after.rx_bytes - ego_before.rx_bytes),
        latency_p50_ms: crate::summary::quantile_ms(&latencies, 0.5),
        latency_p99_ms: crate::summary::quantile_ms(&latencies, 0.99),
        timed_out_rounds: timed_out,
    })
}

/// The bench's table.
pub fn table(r: &BenchReport) -> String {
    format!(
        "exchange round over Zenoh (loopback tcp, one router), {} vehicles, {} rounds\n\n\
         | measured | value |\n|---|---|\n\
         | replies per round | {:.1} |\n\
         | query payload | {} B |\n\
         | reply payload (80 × 15 cost + entropy, f32, postcard) | {} B |\n\
         | reply on the wire, responders' tx | {:.0} B ({:.4} × payload) |\n\
         | reply on the wire, ego's rx | {:.0} B ({:.4} × payload) |\n\
         | query sent → fused ranking, p50 | {:.2} ms |\n\
         | query sent → fused ranking, p99 | {:.2} ms |\n\
         | rounds ended by the deadline | {} |\n",
        r.agents,
        r.rounds,
        r.replies as f64 / r.rounds.max(1) as f64,
        r.query_payload_bytes,
        r.reply_payload_bytes,
        r.wire_tx_bytes_per_reply,
        r.wire_tx_bytes_per_reply / r.reply_payload_bytes.max(1) as f64,
        r.wire_rx_bytes_per_reply,
        r.wire_rx_bytes_per_reply / r.reply_payload_bytes.max(1) as f64,
        r.latency_p50_ms,
        r.latency_p99_ms,
        r.timed_out_rounds,
    )
}

/// One query; every reply that decodes.
async fn round(querier: &zenoh::query::Querier<'_>, query: &Query, values: usize) -> Vec<ReplyMsg> {
    let mut replies = Vec::new();
    if let Ok(rx) = querier.get().payload(message::encode(query)).await {
        while let Ok(reply) = rx.recv_async().await {
            if let Ok(s) = reply.result()
                && let Ok(r) = ReplyMsg::decode(&s.payload().to_bytes(), values)
            {
                replies.push(r);
            }
        }
    }
    replies
}
