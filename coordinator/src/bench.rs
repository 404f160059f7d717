//! `coordinator bench-exchange`: one exchange round over real Zenoh sessions on loopback TCP,
//! in one process — a router, one ego and `agents − 1` responding peers in radio range, each
//! with its own session and a real [`Vehicle`] (maps from a fixed synthetic forecast, footprint
//! self-exclusion). Measures query sent → fused ranking (p50, p99), and bytes per reply: the
//! postcard payload, and on the wire from the responders' own transport counters (tx) and the
//! ego's (rx), as deltas over the measured rounds.
//!
//! [`Mode::Dense`] is the baseline the bandwidth claim is measured against: each peer answers
//! with its whole cost, entropy and occupancy maps of the frame ([`DenseReplyMsg`]) instead of
//! the 80 × 15 samples, and the ego samples them itself with the same arithmetic
//! ([`sample_dense`]), so both modes plan identically and only the bytes differ. The wire bytes
//! are counted by the same transport counters in both modes.

use mate_agent::forecaster::ForecasterError;
use mate_agent::routing::SpatialRouting;
use mate_agent::vehicle::{Answer, ForecastModel, Vehicle, VehicleConfig, VehicleError};
use mate_exchange::Received;
use mate_net::{NetError, WireStats, wire_stats};
use mate_planner::{
    DictionaryId, DictionarySet, Forecast, FusionRule, Maps, Occupancy, PlannerConfig, Reply,
    ReplyEncoding, Responder,
};
use mate_wire::keys;
use mate_wire::message::{self, DenseReplyMsg, FrameId, Observation, Query, ReplyMsg};
use mate_wire::table::Table;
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
    /// How the peers encode their sampled replies (the dense baseline is always f32).
    pub reply_encoding: ReplyEncoding,
    /// Every session over mutual TLS with a certificate of its own, and the router's access
    /// control (`--secure`'s links, `mate_net::secure`), instead of plain TCP.
    pub tls: bool,
}

/// What the responding peers send.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// The exchange as run: C and U sampled at the ego's N × W waypoints ([`ReplyMsg`]).
    #[default]
    Sampled,
    /// The baseline: the whole maps of the frame ([`DenseReplyMsg`]), sampled by the ego.
    Dense,
}

impl Mode {
    pub fn name(self) -> &'static str {
        match self {
            Self::Sampled => "sampled",
            Self::Dense => "dense",
        }
    }
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct BenchReport {
    /// "sampled" or "dense".
    pub mode: Mode,
    /// Over mutual TLS ([`BenchConfig::tls`]), else plain TCP.
    pub tls: bool,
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

/// What every vehicle of the bench shares: config, dictionaries, the fixed forecast.
struct Fleet {
    vcfg: VehicleConfig,
    set: Arc<DictionarySet>,
    model: Arc<dyn ForecastModel>,
}

fn fleet(reply_encoding: ReplyEncoding) -> Result<Fleet, BenchError> {
    let grid = BevGrid::default();
    let t_past = mate_wire::defaults::T_PAST;
    let vcfg = VehicleConfig {
        grid,
        t_past,
        frame_dt: mate_wire::defaults::FRAME_DT,
        radio_range: mate_wire::defaults::RADIO_RANGE,
        link: Default::default(),
        pose_sigma: Default::default(),
        planner: PlannerConfig {
            tolerance: 0.0,
            reply_encoding,
            ..PlannerConfig::with_rule(FusionRule::SumCostOverEntropy)
        },
    };
    let model: Arc<dyn ForecastModel> = Arc::new(FixedForecast(synthetic_forecast(
        grid,
        mate_wire::defaults::T_FUTURE,
    )?));
    let set = Arc::new(DictionarySet::new(Default::default())?);
    Ok(Fleet { vcfg, set, model })
}

/// Vehicle `i`'s observation of the bench's one frame: the ego (0) at the origin, the peers on
/// a 25 m circle around it, facing outwards.
fn observation(grid: BevGrid, agents: usize, i: usize) -> Observation {
    let at = FrameId {
        episode: 0,
        frame: 0,
    };
    let a = i as f64 * std::f64::consts::TAU / agents.max(1) as f64;
    let r = if i == 0 { 0.0 } else { 25.0 };
    Observation {
        at,
        seed: 0,
        scenario: 0,
        vehicle: i as u32,
        length: 4.5,
        width: 1.8,
        pose: Pose2::new(r * a.cos(), r * a.sin(), a).into(),
        hits: vec![0; grid.cells()],
        forecast: true,
        plan: i == 0,
        route: None,
        speed: None,
        sent_us: 0,
        reply_deadline_us: None,
    }
}

/// The dense baseline's peer side: under the conditions [`Vehicle::answer`] replies on (not
/// its own query, the query's frame, maps built, in radio range), `v`'s whole served maps of
/// the frame (what it would have sampled) with its pose, instead of the sampled reply.
pub fn dense_answer(v: &Vehicle, q: &Query) -> Option<DenseReplyMsg> {
    let fs = v.maps_of_frame(q.at)?;
    if q.ego == v.id() || !v.config().in_range(&q.pose.pose(), &fs.pose) {
        return None;
    }
    let c = fs.served.cost_map();
    Some(DenseReplyMsg {
        peer: v.id(),
        at: fs.at,
        pose: fs.pose.into(),
        cost: c.cost_planes().to_vec(),
        entropy: fs.served.entropy_map().data().to_vec(),
        occupied: DenseReplyMsg::pack_cells(c.occupied_planes()),
    })
}

/// The dense baseline's ego side: rebuilds the peer's maps from `d` and samples them along the
/// candidates of `query`'s dictionary exactly as the peer's [`Vehicle::answer`] does (R_e^a =
/// peer⁻¹ ∘ ego, bilinear sampling, self-exclusion as the fleet's `vcfg` says): the
/// [`ReplyMsg`] that peer would have sent, bit for bit.
pub fn sample_dense(
    d: DenseReplyMsg,
    query: &Query,
    set: &DictionarySet,
    vcfg: &VehicleConfig,
    responder: &mut Responder,
) -> Result<ReplyMsg, BenchError> {
    let dict = set.get(DictionaryId(query.dictionary))?;
    let occupied = d.occupied_cells(mate_wire::defaults::T_FUTURE * vcfg.grid.cells());
    let maps = Maps::from_planes(
        vcfg.grid,
        vcfg.planner.cost,
        Occupancy::EgoAndAllo,
        occupied,
        d.cost,
        d.entropy,
    )?;
    let mut reply = Reply::new(dict.candidates(), dict.waypoints_per_candidate());
    responder.reply(
        dict,
        &query.pose.pose(),
        &d.pose.pose(),
        &maps,
        &vcfg.planner.exclusion,
        &mut reply,
    );
    let (cost, entropy) = reply.into_parts();
    Ok(ReplyMsg {
        peer: d.peer,
        at: d.at,
        pose: d.pose,
        cost,
        entropy,
    })
}

/// The exchange as run ([`Mode::Sampled`]).
pub async fn run(cfg: &BenchConfig) -> Result<BenchReport, BenchError> {
    run_mode(cfg, Mode::Sampled).await
}

/// `cfg.rounds` measured rounds, the responders answering as `mode` says.
pub async fn run_mode(cfg: &BenchConfig, mode: Mode) -> Result<BenchReport, BenchError> {
    let fleet = fleet(cfg.reply_encoding)?;
    let Fleet { vcfg, set, model } = &fleet;
    let grid = vcfg.grid;
    let links = Links::new(cfg)?;
    let (router, net) = mate_net::loopback_router(&links.router()).await?;
    let net = &links.with(net);
    let run = format!("bench{}", std::process::id());
    let observation = |i: usize| observation(grid, cfg.agents, i);
    // Spatial routing's keys (`mate_agent::routing`; these vehicles do not move, hence 1 m of
    // reach): of the cells the rule gives a peer, the ego asks its own only, so each peer
    // declares that one.
    let range = vcfg.radio_range;
    let rule = SpatialRouting::new(range, 1.0, range / SpatialRouting::DEFAULT_CELLS_PER_RANGE)
        .map_err(zerr)?;
    let ego_cell = rule.cell_of(&observation(0).pose.pose());

    debug_assert!(
        (1..cfg.agents).all(|i| rule.served(&observation(i).pose.pose()).contains(&ego_cell))
    );
    let (peers, tasks) =
        serve_peers(cfg.agents, mode, &fleet, net, &run, ego_cell, &observation).await?;
    let mut ego = Vehicle::new(0, vcfg.clone(), set.clone(), model.clone())?;
    let query = ego
        .on_observation(&observation(0))?
        .ok_or_else(|| zerr("the ego does not plan"))?;
    let session = zenoh::open(net(0).client_config()?).await.map_err(zerr)?;
    let querier = session
        .declare_querier(keys::eval_cell_query(&run, ego_cell, 0))
        .target(QueryTarget::All)
        .consolidation(ConsolidationMode::None)
        .timeout(cfg.query_deadline)
        .await
        .map_err(zerr)?;
    let values = mate_wire::defaults::CANDIDATES * mate_wire::defaults::WAYPOINTS;
    let cells = mate_wire::defaults::T_FUTURE * grid.cells();
    let mut responder = Responder::new();
    // One query; every reply that decodes (dense ones sampled by the ego), and the payload
    // size of the last.
    let receipt = vcfg.receipt();
    let mut exchange = async |reply_bytes: &mut usize| -> Result<Vec<Received>, BenchError> {
        match mode {
            Mode::Sampled => Ok(round(&querier, &query, reply_bytes, |b| {
                receipt.decode(b, values).ok()
            })
            .await),
            Mode::Dense => round(&querier, &query, reply_bytes, |b| {
                DenseReplyMsg::decode(b, cells).ok().map(|d| (d, b.len()))
            })
            .await
            .into_iter()
            .map(|(d, bytes)| {
                let reply = sample_dense(d, &query, set, vcfg, &mut responder)?;
                Ok(Received {
                    reply,
                    bytes: bytes as u64,
                })
            })
            .collect(),
        }
    };
    // Let the declarations settle, then warm up.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let mut reply_bytes = 0usize;
    for _ in 0..10 {
        let replies = exchange(&mut reply_bytes).await?;
        ego.plan(&query, replies)?;
    }
    let before = total_wire_stats(&peers).await?;
    let ego_before = wire_stats(&session, "client").await?;
    let Rounds {
        latencies,
        replies: replies_total,
        timed_out,
    } = measure(cfg, &mut ego, &query, &mut exchange, &mut reply_bytes).await?;
    let ego_after = wire_stats(&session, "client").await?;
    let (b, a) = (before, total_wire_stats(&peers).await?);
    // Bytes per reply; 0 without replies.
    let per = |x: u64| (replies_total > 0).then(|| x as f64 / replies_total as f64);
    for t in tasks {
        t.abort();
    }
    for s in peers.into_iter().chain([session, router]) {
        let _ = s.close().await;
    }
    Ok(BenchReport {
        mode,
        tls: cfg.tls,
        agents: cfg.agents,
        rounds: cfg.rounds,
        replies: replies_total,
        query_payload_bytes: message::encode(&query).len(),
        reply_payload_bytes: reply_bytes,
        wire_tx_bytes_per_reply: per(a.tx_bytes - b.tx_bytes).unwrap_or(0.0),
        wire_rx_bytes_per_reply: per(ego_after.rx_bytes - ego_before.rx_bytes).unwrap_or(0.0),
        latency_p50_ms: crate::summary::quantile_ms(&latencies, 0.5),
        latency_p99_ms: crate::summary::quantile_ms(&latencies, 0.99),
        timed_out_rounds: timed_out,
    })
}

/// What the measured rounds saw.
struct Rounds {
    /// Query sent → ranking ready, µs, per round.
    latencies: Vec<u64>,
    replies: u64,
    timed_out: usize,
}

/// `cfg.rounds` rounds, `cfg.interval` apart, of `exchange` (one query and its decoded
/// replies) and the ego's fusion of them.
async fn measure(
    cfg: &BenchConfig,
    ego: &mut Vehicle,
    query: &Query,
    exchange: &mut impl AsyncFnMut(&mut usize) -> Result<Vec<Received>, BenchError>,
    reply_bytes: &mut usize,
) -> Result<Rounds, BenchError> {
    let mut latencies = Vec::with_capacity(cfg.rounds);
    let (mut replies_total, mut timed_out) = (0u64, 0usize);
    for _ in 0..cfg.rounds {
        tokio::time::sleep(cfg.interval).await;
        let t = Instant::now();
        let replies = exchange(reply_bytes).await?;
        if t.elapsed() + Duration::from_millis(2) >= cfg.query_deadline {
            timed_out += 1;
        }
        replies_total += replies.len() as u64;
        std::hint::black_box(ego.plan(query, replies)?);
        latencies.push(t.elapsed().as_micros() as u64);
    }
    Ok(Rounds {
        latencies,
        replies: replies_total,
        timed_out,
    })
}

/// Peers 1..`agents` of `fleet`, each with its maps of `observation(i)` built and a Zenoh
/// session that answers queries on `ego_cell` of `run` as `mode` says: their sessions and
/// serving tasks.
async fn serve_peers(
    agents: usize,
    mode: Mode,
    fleet: &Fleet,
    net: &dyn Fn(usize) -> mate_net::NetSettings,
    run: &str,
    ego_cell: mate_agent::routing::Cell,
    observation: &dyn Fn(usize) -> Observation,
) -> Result<(Vec<zenoh::Session>, Vec<tokio::task::JoinHandle<()>>), BenchError> {
    let Fleet { vcfg, set, model } = fleet;
    let mut peers = Vec::new();
    let mut tasks = Vec::new();
    for i in 1..agents {
        let mut v = Vehicle::new(i as u32, vcfg.clone(), set.clone(), model.clone())?;
        v.on_observation(&observation(i))?;
        let session = zenoh::open(net(i).client_config()?).await.map_err(zerr)?;
        let key = keys::eval_cell(run, ego_cell, i as u32);
        let queryable = session.declare_queryable(&key).await.map_err(zerr)?;
        let run = run.to_owned();
        tasks.push(tokio::spawn(async move {
            while let Ok(zq) = queryable.recv_async().await {
                let Some(Ok(q)) = zq.payload().map(|p| Query::decode(&p.to_bytes())) else {
                    continue;
                };
                let payload = match mode {
                    Mode::Sampled => match v.answer(&q) {
                        Answer::Reply { bytes, .. } => Some(bytes),
                        _ => None,
                    },
                    Mode::Dense => dense_answer(&v, &q).map(|d| message::encode(&d)),
                };
                if let Some(payload) = payload {
                    let to = keys::eval_cell_reply(&run, ego_cell, i as u32, q.ego);
                    let _ = zq.reply(to, payload).await;
                }
            }
        }));
        peers.push(session);
    }
    Ok((peers, tasks))
}

/// What `sessions` have sent and received so far, summed.
async fn total_wire_stats(sessions: &[zenoh::Session]) -> Result<WireStats, BenchError> {
    let mut total = WireStats::default();
    for s in sessions {
        let w = wire_stats(s, "client").await?;
        total.tx_bytes += w.tx_bytes;
        total.rx_bytes += w.rx_bytes;
    }
    Ok(total)
}

/// What one reply holds, for the tables.
fn reply_contents(mode: Mode) -> String {
    let (t, s) = (mate_wire::defaults::T_FUTURE, BevGrid::default().size);
    match mode {
        Mode::Sampled => format!(
            "{} × {} cost + entropy, f32, postcard",
            mate_wire::defaults::CANDIDATES,
            mate_wire::defaults::WAYPOINTS
        ),
        Mode::Dense => format!("{t} × {s} × {s} cost + entropy f32, occupancy bits, postcard"),
    }
}

/// The bench's links: plain TCP, or mutual TLS with fresh credentials in a temporary
/// directory, removed on drop.
struct Links {
    credentials: Option<std::path::PathBuf>,
}

impl Links {
    fn new(cfg: &BenchConfig) -> Result<Self, BenchError> {
        if !cfg.tls {
            return Ok(Self { credentials: None });
        }
        let dir = std::env::temp_dir().join(format!("mate-bench-tls-{}", std::process::id()));
        let auth = mate_net::secure::Auth::Tls;
        mate_net::secure::write_credentials(&dir, cfg.agents as u32, auth, &[])?;
        Ok(Self {
            credentials: Some(dir),
        })
    }

    fn router(&self) -> mate_net::NetSettings {
        mate_net::NetSettings {
            secure: self.credentials.clone(),
            ..Default::default()
        }
    }

    /// Agent K's session settings, reaching the router of `net`.
    fn with(&self, net: mate_net::NetSettings) -> impl Fn(usize) -> mate_net::NetSettings {
        let dir = self.credentials.clone();
        move |k| mate_net::NetSettings {
            credential: dir.as_ref().map(|d| {
                mate_net::secure::credential_file(d, &mate_net::secure::agent_user(k as u32))
            }),
            ..net.clone()
        }
    }
}

impl Drop for Links {
    fn drop(&mut self) {
        if let Some(dir) = &self.credentials {
            let _ = std::fs::remove_dir_all(dir);
        }
    }
}

/// The bench's table.
pub fn table(r: &BenchReport) -> String {
    let how = match r.mode {
        Mode::Sampled => "each peer samples its maps at the ego's waypoints",
        Mode::Dense => "each peer sends its whole maps, the ego samples them",
    };
    let share = |wire: f64| wire / r.reply_payload_bytes.max(1) as f64;
    let mut t = Table::new(&["measured", "value"]);
    for (what, value) in [
        ("mode".to_string(), format!("{} ({how})", r.mode.name())),
        (
            "replies per round".into(),
            format!("{:.1}", r.replies as f64 / r.rounds.max(1) as f64),
        ),
        (
            "query payload".into(),
            format!("{} B", r.query_payload_bytes),
        ),
        (
            format!("reply payload ({})", reply_contents(r.mode)),
            format!("{} B", r.reply_payload_bytes),
        ),
        (
            "reply on the wire, responders' tx".into(),
            format!(
                "{:.0} B ({:.4} × payload)",
                r.wire_tx_bytes_per_reply,
                share(r.wire_tx_bytes_per_reply)
            ),
        ),
        (
            "reply on the wire, ego's rx".into(),
            format!(
                "{:.0} B ({:.4} × payload)",
                r.wire_rx_bytes_per_reply,
                share(r.wire_rx_bytes_per_reply)
            ),
        ),
        (
            "query sent → fused ranking, p50".into(),
            format!("{:.2} ms", r.latency_p50_ms),
        ),
        (
            "query sent → fused ranking, p99".into(),
            format!("{:.2} ms", r.latency_p99_ms),
        ),
        (
            "rounds ended by the deadline".into(),
            r.timed_out_rounds.to_string(),
        ),
    ] {
        t.push(vec![what, value]);
    }
    let link = if r.tls {
        "loopback mutual TLS"
    } else {
        "loopback tcp"
    };
    format!(
        "exchange round over Zenoh ({link}, one router), {} vehicles, {} rounds, {} replies\n\n{}",
        r.agents,
        r.rounds,
        r.mode.name(),
        t.markdown()
    )
}

/// Dense over sampled, side by side: the measured bandwidth ratio.
pub fn comparison(sampled: &BenchReport, dense: &BenchReport) -> String {
    let title = format!(
        "dense baseline vs sampled replies, {} vehicles, {} rounds each",
        sampled.agents, sampled.rounds
    );
    side_by_side(&title, ["sampled", "dense"], sampled, dense)
}

/// TLS over plain TCP, side by side: what encryption costs the round and the wire.
pub fn tls_comparison(tcp: &BenchReport, tls: &BenchReport) -> String {
    let title = format!(
        "mutual TLS vs plain TCP, {} replies, {} vehicles, {} rounds each",
        tcp.mode.name(),
        tcp.agents,
        tcp.rounds
    );
    side_by_side(&title, ["tcp", "tls"], tcp, tls)
}

/// Two reports' figures in columns `names`, with their ratio (second over first).
fn side_by_side(
    title: &str,
    names: [&str; 2],
    sampled: &BenchReport,
    dense: &BenchReport,
) -> String {
    let ratio = |d: f64, s: f64| {
        if s > 0.0 {
            format!("{:.2} ×", d / s)
        } else {
            "–".into()
        }
    };
    let per_round = |r: &BenchReport| r.replies as f64 / r.rounds.max(1) as f64;
    let per_round_bytes = |r: &BenchReport, per_reply: f64| per_reply * per_round(r);
    let ratio_name = format!("{} / {}", names[1], names[0]);
    let mut t = Table::new(&["measured", names[0], names[1], &ratio_name]);
    for (what, s, d, unit, digits) in [
        (
            "replies per round",
            per_round(sampled),
            per_round(dense),
            "",
            1,
        ),
        (
            "reply payload",
            sampled.reply_payload_bytes as f64,
            dense.reply_payload_bytes as f64,
            " B",
            0,
        ),
        (
            "reply on the wire, responders' tx",
            sampled.wire_tx_bytes_per_reply,
            dense.wire_tx_bytes_per_reply,
            " B",
            0,
        ),
        (
            "reply on the wire, ego's rx",
            sampled.wire_rx_bytes_per_reply,
            dense.wire_rx_bytes_per_reply,
            " B",
            0,
        ),
        (
            "ego's rx per round",
            per_round_bytes(sampled, sampled.wire_rx_bytes_per_reply),
            per_round_bytes(dense, dense.wire_rx_bytes_per_reply),
            " B",
            0,
        ),
        (
            "query sent → fused ranking, p50",
            sampled.latency_p50_ms,
            dense.latency_p50_ms,
            " ms",
            2,
        ),
        (
            "query sent → fused ranking, p99",
            sampled.latency_p99_ms,
            dense.latency_p99_ms,
            " ms",
            2,
        ),
    ] {
        t.push(vec![
            what.to_string(),
            format!("{s:.digits$}{unit}"),
            format!("{d:.digits$}{unit}"),
            ratio(d, s),
        ]);
    }
    format!("{title}\n\n{}", t.markdown())
}

/// One query; every reply that `decode` accepts, and the payload size of the last in `bytes`.
async fn round<T>(
    querier: &zenoh::query::Querier<'_>,
    query: &Query,
    bytes: &mut usize,
    decode: impl Fn(&[u8]) -> Option<T>,
) -> Vec<T> {
    let mut replies = Vec::new();
    if let Ok(rx) = querier.get().payload(message::encode(query)).await {
        while let Ok(reply) = rx.recv_async().await {
            if let Ok(s) = reply.result() {
                let payload = s.payload().to_bytes();
                if let Some(r) = decode(&payload) {
                    *bytes = payload.len();
                    replies.push(r);
                }
            }
        }
    }
    replies
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bench's fleet and frame, without Zenoh: every peer's sampled reply, and its dense
    /// reply through encode → decode → [`sample_dense`] on the ego, agree bit for bit, and so do
    /// the fused rankings. One extra peer sees the ego inside a vehicle of its forecast, so
    /// self-exclusion has something to clear and the shipped occupancy bits matter.
    #[test]
    fn the_dense_baseline_plans_exactly_as_the_sampled_exchange() {
        // f32: the dense baseline's sampling gives the very same values.
        let Fleet { vcfg, set, model } = fleet(ReplyEncoding::F32).unwrap();
        let (grid, agents) = (vcfg.grid, 15);
        let cells = mate_wire::defaults::T_FUTURE * grid.cells();
        let values = mate_wire::defaults::CANDIDATES * mate_wire::defaults::WAYPOINTS;
        let vehicle = |i: usize| Vehicle::new(i as u32, vcfg.clone(), set.clone(), model.clone());
        let mut peers = Vec::new();
        for i in 1..agents {
            let mut v = vehicle(i).unwrap();
            v.on_observation(&observation(grid, agents, i)).unwrap();
            peers.push(v);
        }
        // The synthetic forecast has a vehicle at (−4.5, 10) heading 0 in frame 0: put the
        // extra peer where the ego (the origin, heading 0) is exactly there.
        let mut extra = vehicle(agents).unwrap();
        let mut o = observation(grid, agents, 1);
        o.vehicle = agents as u32;
        o.pose = Pose2::new(4.5, -10.0, 0.0).into();
        extra.on_observation(&o).unwrap();
        peers.push(extra);
        let mut ego = vehicle(0).unwrap();
        let query = ego
            .on_observation(&observation(grid, agents, 0))
            .unwrap()
            .unwrap();
        assert_eq!(
            dense_answer(&ego, &query),
            None,
            "the ego does not answer itself"
        );

        let sampled: Vec<ReplyMsg> = peers
            .iter_mut()
            .map(|p| match p.answer(&query) {
                Answer::Reply { bytes, .. } => ReplyMsg::decode(&bytes, values).unwrap(),
                other => panic!("peer {}: {other:?}", p.id()),
            })
            .collect();
        let mut responder = Responder::new();
        let mut dense_bytes = 0;
        let dense: Vec<ReplyMsg> = peers
            .iter()
            .map(|p| {
                let d = dense_answer(p, &query).unwrap();
                let bytes = message::encode(&d);
                dense_bytes = bytes.len();
                let back = DenseReplyMsg::decode(&bytes, cells).unwrap();
                assert_eq!(back, d);
                sample_dense(back, &query, &set, &vcfg, &mut responder).unwrap()
            })
            .collect();
        assert_eq!(dense, sampled);
        // Two f32 planes per cell plus two bits: ~39× the sampled reply.
        assert!(dense_bytes > 8 * cells + cells / 4 && dense_bytes < 8 * cells + cells / 4 + 64);
        assert!(message::encode(&sampled[0]).len() < 9700);

        // Self-exclusion did act on the extra peer's reply: without it, that reply differs.
        let mut off = vcfg.clone();
        off.planner.exclusion = mate_planner::SelfExclusion::Off;
        let last = peers.last().unwrap();
        let unexcluded = sample_dense(
            dense_answer(last, &query).unwrap(),
            &query,
            &set,
            &off,
            &mut responder,
        )
        .unwrap();
        assert_ne!(unexcluded.cost, sampled.last().unwrap().cost);

        let received = |replies: Vec<ReplyMsg>| {
            let bytes = 0;
            replies
                .into_iter()
                .map(|reply| Received { reply, bytes })
                .collect()
        };
        let from_sampled = ego.plan(&query, received(sampled)).unwrap();
        let from_dense = ego.plan(&query, received(dense)).unwrap();
        assert_eq!(from_sampled.replies, agents as u32);
        assert_eq!(from_dense.ranking, from_sampled.ranking);
    }

    #[test]
    fn tables_say_which_mode() {
        let s = BenchReport {
            rounds: 2,
            replies: 28,
            reply_payload_bytes: 9_638,
            wire_rx_bytes_per_reply: 9_700.0,
            ..BenchReport::default()
        };
        let d = BenchReport {
            mode: Mode::Dense,
            reply_payload_bytes: 374_446,
            wire_rx_bytes_per_reply: 377_000.0,
            ..s.clone()
        };
        assert!(table(&s).contains("| mode | sampled"));
        assert!(table(&s).contains("80 × 15 cost + entropy, f32, postcard"));
        assert!(table(&d).contains("| mode | dense"));
        assert!(table(&d).contains("5 × 96 × 96 cost + entropy"));
        assert!(
            comparison(&s, &d)
                .contains("| reply on the wire, ego's rx | 9700 B | 377000 B | 38.87 × |")
        );
        assert_eq!(
            serde_json::to_value(&d).unwrap()["mode"],
            serde_json::Value::from("dense")
        );
    }
}
