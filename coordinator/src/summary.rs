//! The figures of a run, one [`ConfigSummary`] per n_com, and the table printed from them.

use mate_agent::node::NodeReport;
use mate_agent::vehicle::VehicleConfig;
use mate_planner::{CostParams, FusionRule, SelfExclusion};
use mate_sim::serve::ServeReport;
use mate_wire::message::FrameId;
use mate_wire::table::Table;
use serde::{Deserialize, Serialize};

/// `DIR/summary.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub scenario: String,
    /// The `--set` overrides of the scenario file the run used.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sets: Vec<String>,
    pub seed: u64,
    pub episodes: usize,
    pub mode: RunMode,
    /// What every agent planned with, so a summary says which planner produced its figures.
    pub planner: PlannerSettings,
    pub configs: Vec<ConfigSummary>,
    /// Stopped by a signal: the last config covers the frames scored until then, and the
    /// sweep's later n_com did not run.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub interrupted: bool,
    /// Why the run ended early when not by a signal (a sim-server that died).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failure: Option<String>,
    /// Every process authenticated and held to its role (`--secure`, mate_net::secure).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub secure: bool,
    /// Agents that flooded their peers with queries (`--flooders`), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flood: Option<Flood>,
    /// Agents stalled on every observation (`--stalled`), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stall: Option<Stall>,
    /// Closed loop (`--closed-loop`): how the vehicles that do not drive their plans behaved.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub closed_loop: Option<mate_sim::drive::Others>,
}

/// How a run's vehicles ran: each its own `agent` process over Zenoh, or all in the
/// coordinator's process, called in lockstep (`--in-process`, `mate_eval::reference`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RunMode {
    Distributed,
    InProcess,
}

impl std::fmt::Display for RunMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            RunMode::Distributed => "distributed",
            RunMode::InProcess => "in-process",
        })
    }
}

/// `--flooders K --flood-factor F [--no-query-limit]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Flood {
    /// Slots 0..flooders sent each query `factor` times.
    pub flooders: u32,
    pub factor: u32,
    /// Whether the agents limited each ego to one answer per frame.
    pub query_limit: bool,
}

/// `--stalled K --stall-ms MS`: slots 0..K stalled MS ms per observation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Stall {
    pub stalled: u32,
    pub stall_ms: u64,
}

/// The model and the planner settings of a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlannerSettings {
    pub model: String,
    pub fusion: FusionRule,
    pub tolerance: f32,
    pub exclusion: SelfExclusion,
    pub cost: CostParams,
    /// Whether the fusion treats pose noise as entropy (`--plain-pose-fusion` turns it off).
    #[serde(default = "yes")]
    pub pose_uncertainty: bool,
    /// How the peers' replies travelled (`--reply-encoding`); absent in summaries from before
    /// the flag, which are f32.
    #[serde(default = "f32_replies")]
    pub reply_encoding: mate_planner::ReplyEncoding,
    /// How many agents lied and how (`--liars K --lie MODE`, mate_exchange::lie); absent when
    /// every agent was honest.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lies: Option<mate_exchange::lie::Lies>,
    /// What the agents planned with (`--forecaster`); absent in summaries from before the
    /// flag, which ran the network.
    #[serde(default)]
    pub forecaster: mate_agent::forecasters::ForecasterKind,
}

fn yes() -> bool {
    true
}

fn f32_replies() -> mate_planner::ReplyEncoding {
    mate_planner::ReplyEncoding::F32
}

impl PlannerSettings {
    pub fn new(model: &std::path::Path, cfg: &VehicleConfig) -> Self {
        Self {
            model: model.display().to_string(),
            fusion: cfg.planner.rule,
            tolerance: cfg.planner.tolerance,
            exclusion: cfg.planner.exclusion,
            cost: cfg.planner.cost,
            pose_uncertainty: cfg.planner.pose_uncertainty,
            reply_encoding: cfg.planner.reply_encoding,
            lies: None,
            forecaster: Default::default(),
        }
    }

    /// The same, recording what the agents planned with.
    pub fn with_forecaster(self, forecaster: mate_agent::forecasters::ForecasterKind) -> Self {
        Self { forecaster, ..self }
    }

    /// The same, recording the run's liars (none when K = 0).
    pub fn with_lies(self, lies: Option<mate_exchange::lie::Lies>) -> Self {
        Self {
            lies: lies.filter(|l| l.liars > 0),
            ..self
        }
    }
}

/// One n_com of the sweep. Rates are fractions of `instances`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ConfigSummary {
    pub n_com: usize,
    /// Scored planning instances.
    pub instances: u64,
    pub top1_collision_rate: f64,
    pub top10_collision_rate: f64,
    pub random_collision_rate: f64,
    pub oracle_collision_rate: f64,
    pub visible_oracle_collision_rate: f64,
    /// Instances where every candidate collides.
    pub floor_rate: f64,
    /// Peer replies fused over all instances.
    pub replies: u64,
    /// Exchange payload (queries + fused replies), bytes.
    pub payload_bytes: u64,
    /// Payload of the fused replies alone, per reply (postcard: peer, frame, pose, 2 × 1200 f32).
    pub payload_bytes_per_reply: f64,
    /// Sum over agents of their Zenoh sessions' transport counters (everything an agent sent
    /// and received: observations, queries, replies, plans, declarations).
    pub wire_tx_bytes: u64,
    pub wire_rx_bytes: u64,
    /// wire_tx_bytes / replies: an upper bound of a reply's wire cost (includes queries, plans).
    pub wire_tx_bytes_per_reply: f64,
    /// Eligible instances without a scored plan (dead agent or missed deadline).
    pub lost_instances: u64,
    pub missed_deadlines: u64,
    /// Plans whose exchange ran to the query deadline (a peer that never answered or
    /// declined): what Zenoh would otherwise log as a "Timeout" warning per query.
    #[serde(default)]
    pub timed_out_queries: u64,
    /// Agent slots that died during the run (whether or not they were started again).
    pub lost_agents: Vec<u32>,
    /// Agents started again during the run (`--restart on-failure`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub restarts: Vec<crate::launch::Restart>,
    /// Each time an agent's liveliness token disappeared: when it came back, when it planned
    /// again, and the instances lost in between (`mate_sim::serve::presence`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub absences: Vec<mate_sim::serve::Absence>,
    /// Malformed payloads counted (and dropped) by the sim-server and the agents.
    pub malformed: u64,
    /// Queries, replies and plans whose payload named another agent than their key: dropped.
    #[serde(default)]
    pub impostors: u64,
    /// Queries the agents dropped because their ego was answered for that frame already.
    #[serde(default)]
    pub rate_limited: u64,
    /// Exchange round latency (query sent → fused ranking), ms; 0 in-process.
    pub latency_p50_ms: f64,
    pub latency_p99_ms: f64,
    pub wall_s: f64,
    /// What one agent received, sent and spent per frame, over the agents (0 in-process).
    #[serde(default)]
    pub per_agent: PerAgent,
    /// Closed loop: the drivers' outcomes over every episode (`mate_sim::drive::summary`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drive: Option<mate_sim::drive::Summary>,
    /// On the clock (`--clock`): plans on time and what the others came to; None in lockstep.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clock: Option<ClockSummary>,
    /// Where the frame's time went, over every scored plan (distributed runs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stages: Option<Stages>,
}

/// A run on the clock: rates are fractions of the planning instances the agents were asked
/// for (on time + missed).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ClockSummary {
    /// Real-time factor, reply share and the frame period they give.
    pub rate: f64,
    pub reply_share: f64,
    pub period_ms: f64,
    /// Plans in by the end of their frame (scored as in lockstep), and their share.
    pub on_time: u64,
    pub on_time_rate: f64,
    /// Instances whose plan missed its frame; of them, those that fell back on the previous
    /// plan, and the fallbacks whose continuation collides (open loop).
    pub missed: u64,
    pub fallbacks: u64,
    pub fallback_collision_rate: f64,
    /// Plans that came after their frame (counted in `missed` already).
    pub late_plans: u64,
    /// Replies that arrived while their ego waited, per plan on time.
    pub replies_in_time_per_plan: f64,
    /// Replies that came after their ego's reply deadline, never fused.
    pub late_replies: u64,
    /// Observations an agent took after their reply deadline (history only).
    pub late_observations: u64,
    /// Frames the sim-server began late.
    pub late_frames: u64,
}

impl ClockSummary {
    fn of(c: &mate_sim::serve::ClockReport, serve: &ServeReport, agents: &[NodeReport]) -> Self {
        let on_time = serve.tally.instances;
        let asked = on_time + c.missed_plans;
        let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { 0.0 };
        let replies: u64 = serve.stages.iter().map(|s| s.replies as u64).sum();
        Self {
            rate: c.rate,
            reply_share: c.reply_share,
            period_ms: 1e3 * c.period_s,
            on_time,
            on_time_rate: ratio(on_time as f64, asked as f64),
            missed: c.missed_plans,
            fallbacks: c.fallbacks,
            fallback_collision_rate: ratio(c.fallback_collisions as f64, c.fallbacks as f64),
            late_plans: c.late_plans,
            replies_in_time_per_plan: ratio(replies as f64, serve.stages.len() as f64),
            late_replies: agents.iter().map(|a| a.late_replies).sum(),
            late_observations: agents.iter().map(|a| a.late_observations).sum(),
            late_frames: c.late_frames,
        }
    }
}

/// Percentiles of each stage of the frame over a run's scored plans, ms
/// (`mate_sim::serve::StageTimes`), and each agent's medians.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Stages {
    /// Stage name → [p50, p90, p99].
    pub percentiles: Vec<(String, [f64; 3])>,
    /// Per agent slot: [p50 of each stage, in `percentiles`' order].
    pub per_agent: Vec<(u32, Vec<f64>)>,
}

/// The stages of [`Stages`], in the order a frame passes them.
pub const STAGES: [&str; 6] = ["delivery", "forecast", "wait", "fusion", "return", "total"];

impl Stages {
    fn of(stages: &[mate_sim::serve::StageTimes]) -> Option<Self> {
        if stages.is_empty() {
            return None;
        }
        let pick = |s: &mate_sim::serve::StageTimes| {
            [
                s.delivery_us as u64,
                s.forecast_us as u64,
                s.wait_us as u64,
                s.fusion_us as u64,
                s.return_us as u64,
                s.total_us(),
            ]
        };
        let column = |of: &[&mate_sim::serve::StageTimes], i: usize| -> Vec<u64> {
            of.iter().map(|s| pick(s)[i]).collect()
        };
        let all: Vec<_> = stages.iter().collect();
        let percentiles = STAGES
            .iter()
            .enumerate()
            .map(|(i, name)| {
                let v = column(&all, i);
                let q = |q| quantile_ms(&v, q);
                (name.to_string(), [q(0.5), q(0.9), q(0.99)])
            })
            .collect();
        let mut slots: Vec<u32> = stages.iter().map(|s| s.slot).collect();
        slots.sort_unstable();
        slots.dedup();
        let per_agent = slots
            .into_iter()
            .map(|slot| {
                let mine: Vec<_> = stages.iter().filter(|s| s.slot == slot).collect();
                let medians = (0..STAGES.len())
                    .map(|i| quantile_ms(&column(&mine, i), 0.5))
                    .collect();
                (slot, medians)
            })
            .collect();
        Some(Self {
            percentiles,
            per_agent,
        })
    }
}

/// Per agent and perception frame, the mean over the run's agents: what the routing delivered
/// and what it cost (`coordinator bench-scale` tabulates it against the fleet's size).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PerAgent {
    pub agents: usize,
    /// Peers' queries decided on, and replies received as an ego.
    pub queries: f64,
    pub replies: f64,
    /// Zenoh transport bytes, sent plus received.
    pub wire_bytes: f64,
    /// CPU of the whole agent process (all threads, Zenoh's included), ms.
    pub cpu_ms: f64,
    /// Wall time of the vehicle's stages, ms: input and forecaster, maps, answering, fusion.
    /// Equal to their CPU on an idle core; with more agents than cores they wait their turn.
    pub forecast_ms: f64,
    pub maps_ms: f64,
    pub answer_ms: f64,
    pub fuse_ms: f64,
    /// Peak resident memory of one agent process, MB: the mean and the largest.
    pub peak_rss_mb: f64,
    pub max_peak_rss_mb: f64,
}

impl PerAgent {
    pub fn of(agents: &[NodeReport]) -> Self {
        let frames: u64 = agents.iter().map(|a| a.counters.observations).sum();
        if frames == 0 {
            return Self::default();
        }
        let per_frame = |x: f64| x / frames as f64;
        let sum = |f: &dyn Fn(&NodeReport) -> f64| agents.iter().map(f).sum::<f64>();
        let rss: Vec<f64> = agents
            .iter()
            .map(|a| a.peak_rss_kb as f64 / 1024.0)
            .collect();
        Self {
            agents: agents.len(),
            queries: per_frame(sum(&|a| a.counters.queries_received as f64)),
            replies: per_frame(sum(&|a| a.counters.replies_received as f64)),
            wire_bytes: per_frame(sum(&|a| (a.wire.tx_bytes + a.wire.rx_bytes) as f64)),
            cpu_ms: per_frame(1e3 * sum(&|a| a.cpu_s)),
            forecast_ms: per_frame(1e3 * sum(&|a| a.times.input + a.times.forecast)),
            maps_ms: per_frame(1e3 * sum(&|a| a.times.maps)),
            answer_ms: per_frame(1e3 * sum(&|a| a.times.answer)),
            fuse_ms: per_frame(1e3 * sum(&|a| a.times.fuse)),
            peak_rss_mb: rss.iter().sum::<f64>() / rss.len() as f64,
            max_peak_rss_mb: rss.iter().copied().fold(0.0, f64::max),
        }
    }
}

/// The q-quantile (nearest rank) of `values` in µs, as ms.
pub fn quantile_ms(values: &[u64], q: f64) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    let mut v = values.to_vec();
    v.sort_unstable();
    let i = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1;
    v[i] as f64 / 1e3
}

impl ConfigSummary {
    pub fn from_reports(serve: &ServeReport, agents: &[NodeReport], wall_s: f64) -> Self {
        let t = &serve.tally;
        let (tx, rx) = agents.iter().fold((0, 0), |(tx, rx), a| {
            (tx + a.wire.tx_bytes, rx + a.wire.rx_bytes)
        });
        let per = |x: u64| {
            if t.replies == 0 {
                0.0
            } else {
                x as f64 / t.replies as f64
            }
        };
        Self {
            n_com: serve.n_com,
            instances: t.instances,
            top1_collision_rate: t.top1_rate(),
            top10_collision_rate: t.top10_rate(),
            random_collision_rate: t.random_rate(),
            oracle_collision_rate: t.oracle_rate(),
            visible_oracle_collision_rate: t.visible_oracle_rate(),
            floor_rate: t.floor_rate(),
            replies: t.replies,
            payload_bytes: t.payload_bytes,
            payload_bytes_per_reply: per(t.reply_bytes),
            wire_tx_bytes: tx,
            wire_rx_bytes: rx,
            wire_tx_bytes_per_reply: per(tx),
            lost_instances: serve.lost_instances,
            missed_deadlines: serve.missed_deadlines,
            timed_out_queries: serve.timed_out_queries,
            lost_agents: serve.lost_agents.clone(),
            restarts: Vec::new(),
            absences: serve.absences.clone(),
            malformed: serve.malformed + agents.iter().map(|a| a.malformed).sum::<u64>(),
            impostors: serve.impostor_plans + agents.iter().map(|a| a.impostors).sum::<u64>(),
            rate_limited: agents.iter().map(|a| a.rate_limited).sum(),
            latency_p50_ms: quantile_ms(&serve.latencies_us, 0.5),
            latency_p99_ms: quantile_ms(&serve.latencies_us, 0.99),
            wall_s,
            per_agent: PerAgent::of(agents),
            drive: (!serve.drives.is_empty()).then(|| {
                let outcomes: Vec<_> = serve
                    .drives
                    .iter()
                    .flat_map(|d| d.outcomes.iter().cloned())
                    .collect();
                mate_sim::drive::summary(&outcomes)
            }),
            clock: serve
                .clock
                .as_ref()
                .map(|c| ClockSummary::of(c, serve, agents)),
            stages: Stages::of(&serve.stages),
        }
    }
}

/// The paper-style table (Markdown), with the % change of top-1 from the first n_com.
pub fn table(s: &Summary) -> String {
    let mut out = format!(
        "{} ({}), seeds {}..{}, {} episode(s)\n\n",
        s.scenario,
        s.mode,
        s.seed,
        s.seed + s.episodes.saturating_sub(1) as u64,
        s.episodes
    );
    let p = &s.planner;
    out.push_str(&format!(
        "model {}, fusion {}, tolerance {}, d_safe {} m, d_lethal {} m, footprint offset {} m, self-exclusion {}\n\n",
        p.model,
        p.fusion,
        p.tolerance,
        p.cost.safe_distance,
        p.cost.lethal_distance,
        p.cost.footprint_offset,
        p.exclusion.name()
    ));
    if !s.sets.is_empty() {
        out.push_str(&format!("with --set {}\n\n", s.sets.join(" ")));
    }
    if let Some(st) = s.stall {
        out.push_str(&format!(
            "agents 0..{} stalled {} ms on every observation (--stalled)\n\n",
            st.stalled, st.stall_ms
        ));
    }
    let mut t = Table::new(&[
        "n_com",
        "instances",
        "top-1",
        "Δ top-1 vs first",
        "top-10",
        "random",
        "oracle",
        "visible oracle",
        "floor",
        "replies",
        "payload B/reply",
        "wire tx B",
        "wire rx B",
        "lost",
        "p50 ms",
        "p99 ms",
    ]);
    let pct = |x: f64| format!("{:.1} %", 100.0 * x);
    let base = s.configs.first().map(|c| c.top1_collision_rate);
    for c in &s.configs {
        let change = match base {
            Some(b) if b > 0.0 => format!("{:+.1} %", 100.0 * (c.top1_collision_rate - b) / b),
            _ => "–".into(),
        };
        t.push(vec![
            c.n_com.to_string(),
            c.instances.to_string(),
            pct(c.top1_collision_rate),
            change,
            pct(c.top10_collision_rate),
            pct(c.random_collision_rate),
            pct(c.oracle_collision_rate),
            pct(c.visible_oracle_collision_rate),
            pct(c.floor_rate),
            c.replies.to_string(),
            format!("{:.0}", c.payload_bytes_per_reply),
            c.wire_tx_bytes.to_string(),
            c.wire_rx_bytes.to_string(),
            c.lost_instances.to_string(),
            format!("{:.2}", c.latency_p50_ms),
            format!("{:.2}", c.latency_p99_ms),
        ]);
    }
    out.push_str(&t.markdown());
    for c in &s.configs {
        out.push_str(&absences(c));
    }
    out.push_str(&clock_table(s));
    out.push_str(&stage_table(s));
    if let Some(others) = s.closed_loop {
        out.push_str(&drive_table(s, others));
    }
    out
}

/// On the clock: how many plans made their frame, what replies the egos had by then, and what
/// the missed instances fell back on.
fn clock_table(s: &Summary) -> String {
    let clocked: Vec<(usize, &ClockSummary)> = s
        .configs
        .iter()
        .filter_map(|c| Some((c.n_com, c.clock.as_ref()?)))
        .collect();
    let Some((_, first)) = clocked.first() else {
        return String::new();
    };
    let mut out = format!(
        "\nOn the clock: real-time factor {}, frame period {:.0} ms, replies fused until {:.0} % \
         of the frame. Not reproducible: the same seeds give the same scenarios, not the same \
         outcomes.\n\n",
        first.rate,
        first.period_ms,
        100.0 * first.reply_share
    );
    let mut t = Table::new(&[
        "n_com",
        "plans on time",
        "missed",
        "late plans",
        "fallbacks",
        "fallback top-1",
        "replies in time / plan",
        "late replies",
        "late observations",
        "late frames",
    ]);
    for (n, c) in clocked {
        t.push(vec![
            n.to_string(),
            format!("{:.1} % ({})", 100.0 * c.on_time_rate, c.on_time),
            c.missed.to_string(),
            c.late_plans.to_string(),
            c.fallbacks.to_string(),
            format!("{:.1} %", 100.0 * c.fallback_collision_rate),
            format!("{:.2}", c.replies_in_time_per_plan),
            c.late_replies.to_string(),
            c.late_observations.to_string(),
            c.late_frames.to_string(),
        ]);
    }
    out.push_str(&t.markdown());
    out
}

/// Where the frame's time went, per n_com: each stage's p50 / p99 over the scored plans.
fn stage_table(s: &Summary) -> String {
    let staged: Vec<(usize, &Stages)> = s
        .configs
        .iter()
        .filter_map(|c| Some((c.n_com, c.stages.as_ref()?)))
        .collect();
    if staged.is_empty() {
        return String::new();
    }
    let mut header = vec!["n_com".to_string()];
    header.extend(STAGES.iter().map(|st| format!("{st} p50 / p99 ms")));
    let header: Vec<&str> = header.iter().map(String::as_str).collect();
    let mut t = Table::new(&header);
    for (n, st) in staged {
        let mut row = vec![n.to_string()];
        row.extend(
            st.percentiles
                .iter()
                .map(|(_, [p50, _, p99])| format!("{p50:.1} / {p99:.1}")),
        );
        t.push(row);
    }
    format!(
        "\nWhere the frame's time went (observation sent → plan received, by the stamps on \
         the wire):\n\n{}",
        t.markdown()
    )
}

/// One line per agent that went away during n_com's run: restarted or not, when it was back
/// and planned again, and what that cost.
fn absences(c: &ConfigSummary) -> String {
    let mut out = String::new();
    if !c.absences.is_empty() || !c.restarts.is_empty() {
        out.push_str(&format!(
            "\nn_com {}: {} restart(s), {} absence(s); episodes and frames counted from 0\n",
            c.n_com,
            c.restarts.len(),
            c.absences.len()
        ));
    }
    let frame = |f: Option<FrameId>| {
        f.map_or("never".to_string(), |f| {
            format!("episode {} frame {}", f.episode, f.frame)
        })
    };
    for a in &c.absences {
        out.push_str(&format!(
            "- agent {}: gone at episode {} frame {}, back at {}, planning again at {}; {} \
             instance(s) lost\n",
            a.slot,
            a.gone.episode,
            a.gone.frame,
            frame(a.back),
            frame(a.planning),
            a.lost_instances
        ));
    }
    out
}

/// The closed loop's table: what the drivers' episodes came to, per n_com.
fn drive_table(s: &Summary, others: mate_sim::drive::Others) -> String {
    let mut out = format!(
        "\nclosed loop, the others {others}: per driver and episode (the open-loop columns above \
         are scored against the closed loop's prediction)\n\n"
    );
    let mut t = Table::new(&[
        "n_com",
        "drivers",
        "driving score",
        "collided",
        "at fault",
        "success",
        "route completion",
        "mean delay s",
        "TTC ≤ 1 s",
        "hard brakes",
        "mean max abs jerk m/s³",
    ]);
    for c in &s.configs {
        let Some(d) = &c.drive else { continue };
        let pct = |x: usize| {
            let share = if d.drivers == 0 {
                0.0
            } else {
                100.0 * x as f64 / d.drivers as f64
            };
            format!("{share:.1} %")
        };
        t.push(vec![
            c.n_com.to_string(),
            d.drivers.to_string(),
            format!("{:.3}", d.mean_score),
            pct(d.collisions),
            pct(d.at_fault_collisions),
            pct(d.successes),
            format!("{:.1} %", 100.0 * d.mean_route_completion),
            d.mean_delay_s.map_or("–".into(), |v| format!("{v:.1}")),
            pct(d.ttc_below_1s),
            d.hard_brakes.to_string(),
            format!("{:.1}", d.mean_max_abs_jerk),
        ]);
    }
    out.push_str(&t.markdown());
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_use_nearest_rank() {
        let v: Vec<u64> = (1..=100).map(|x| x * 1000).collect();
        assert_eq!(quantile_ms(&v, 0.5), 50.0);
        assert_eq!(quantile_ms(&v, 0.99), 99.0);
        assert_eq!(quantile_ms(&[], 0.5), 0.0);
    }

    #[test]
    fn a_summary_records_its_liars_and_an_honest_one_says_nothing() {
        use mate_exchange::lie::{LieMode, Lies};
        let cfg = VehicleConfig::from_scenario(
            &mate_scenario::Scenario::from_str(
                "groups: [{name: a, kind: car, count: 2, speed: [5, 6], start: {point: [0, 0]}, goal: {point: [30, 0]}}]",
                "s.yaml",
            )
            .unwrap(),
            Default::default(),
        );
        let honest = PlannerSettings::new(std::path::Path::new("m.onnx"), &cfg);
        let json = serde_json::to_string(&honest.clone().with_lies(None)).unwrap();
        assert!(!json.contains("lies"), "{json}");
        let lies = Lies {
            liars: 2,
            mode: LieMode::Inverted,
        };
        let lying = honest.clone().with_lies(Some(lies));
        let json = serde_json::to_string(&lying).unwrap();
        assert!(
            json.contains(r#""lies":{"liars":2,"mode":"inverted"}"#),
            "{json}"
        );
        assert_eq!(
            serde_json::from_str::<PlannerSettings>(&json).unwrap(),
            lying
        );
        let none = Lies { liars: 0, ..lies };
        assert_eq!(honest.clone().with_lies(Some(none)), honest);
    }
}
