//! Aggregates a family's episodes into the evaluation tables (docs/design.md, "Metrics").
//!
//! Two comparisons across n_com, both printed:
//! - the paper's: every communicating ego at each n_com (so each row averages over a different,
//!   growing set of egos), Δ against the n_com = 1 row;
//! - the paired one: the same instances planned by the ego alone (`ego-only`), Δ against that.
//!   It removes the ego-set difference between rows, which at our suite sizes is as large as the
//!   effect being measured. The instances where only one of the two collides, and the exact
//!   McNemar p of their split, say whether the paired Δ is more than chance.

use super::planner::{PerPlanner, Planner};
use super::record::{EpisodeRecord, InstanceRow, Planned, RankCurve, ReplyTally, StageSeconds};
use mate_agent::quality::{Confusion, QualityReport};
use serde::Serialize;
use std::collections::BTreeMap;

/// One n_com of one family.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    pub n_com: usize,
    pub instances: u64,
    /// Mean replies an ego fused.
    pub replies_per_instance: f64,
    /// Per planner: top-1 and top-k collision rates.
    pub top1: PerPlanner<f64>,
    pub topk: PerPlanner<f64>,
    /// Top-1 rate of each planner on the instances of the first ego in the communication
    /// order only (the same ego at every n_com).
    pub first_ego_top1: PerPlanner<f64>,
    pub first_ego_instances: u64,
    /// Instances where `mate` collides (top-1) and `ego-only` does not, and the other way round.
    pub only_with_exchange: u64,
    pub only_without_exchange: u64,
    /// Per planner: top-1 collision rate split by the scenario group of the vehicle hit.
    pub partners: PerPlanner<BTreeMap<String, f64>>,
    pub random: f64,
    pub oracle: f64,
    pub visible_oracle: f64,
    pub floor: f64,
    /// Planning egos per frame that had any (the links one frame of exchange uses).
    pub egos_per_frame: f64,
}

/// One ego of the communication order at the largest n_com: who collides, and whether the
/// references would have (the rows average over different egos, and these tell them apart).
#[derive(Clone, Debug, Default, Serialize)]
pub struct EgoRow {
    /// Slot in the communication order (the scenario file lists it); 0 is the designed ego.
    /// Called rank in `result.json` and `egos.md`.
    pub rank: u32,
    pub instances: u64,
    /// Per planner: top-1 collision rate.
    pub top1: PerPlanner<f64>,
    pub oracle: f64,
    pub floor: f64,
}

impl Row {
    fn empty(n_com: usize) -> Self {
        Self {
            n_com,
            instances: 0,
            replies_per_instance: 0.0,
            top1: PerPlanner::default(),
            topk: PerPlanner::default(),
            first_ego_top1: PerPlanner::default(),
            first_ego_instances: 0,
            only_with_exchange: 0,
            only_without_exchange: 0,
            partners: PerPlanner::default(),
            random: 0.0,
            oracle: 0.0,
            visible_oracle: 0.0,
            floor: 0.0,
            egos_per_frame: 0.0,
        }
    }

    /// Sums one instance planned at this n_com.
    fn add(&mut self, inst: &InstanceRow, planned: &Planned) {
        self.instances += 1;
        self.replies_per_instance += planned.replies as f64;
        self.random += inst.random as f64;
        self.oracle += inst.oracle as u64 as f64;
        self.visible_oracle += inst.visible_oracle as u64 as f64;
        self.floor += inst.floor as u64 as f64;
        let first = inst.slot == 0;
        self.first_ego_instances += first as u64;
        for (p, o) in planned.outcomes.iter() {
            self.top1[p] += o.top1 as u64 as f64;
            self.topk[p] += o.topk as f64;
            if let Some(group) = &o.partner {
                *self.partners[p].entry(group.clone()).or_default() += 1.0;
            }
            if first {
                self.first_ego_top1[p] += o.top1 as u64 as f64;
            }
        }
        let mate = planned.outcomes[Planner::Mate].top1;
        let ego = planned.outcomes[Planner::EgoOnly].top1;
        self.only_with_exchange += (mate && !ego) as u64;
        self.only_without_exchange += (ego && !mate) as u64;
    }

    /// From sums to means; `frames`: how many frames had an instance at this n_com.
    fn average(&mut self, frames: usize) {
        self.egos_per_frame = self.instances as f64 / frames.max(1) as f64;
        let n = self.instances.max(1) as f64;
        self.replies_per_instance /= n;
        self.random /= n;
        self.oracle /= n;
        self.visible_oracle /= n;
        self.floor /= n;
        for v in self.top1.values_mut().chain(self.topk.values_mut()) {
            *v /= n;
        }
        for v in self.partners.values_mut().flat_map(|m| m.values_mut()) {
            *v /= n;
        }
        let f = self.first_ego_instances.max(1) as f64;
        for v in self.first_ego_top1.values_mut() {
            *v /= f;
        }
    }
}

impl EgoRow {
    /// Sums one instance of this ego at the largest n_com.
    fn add(&mut self, inst: &InstanceRow, planned: &Planned) {
        self.instances += 1;
        self.oracle += inst.oracle as u64 as f64;
        self.floor += inst.floor as u64 as f64;
        for (p, o) in planned.outcomes.iter() {
            self.top1[p] += o.top1 as u64 as f64;
        }
    }

    fn average(mut self) -> Self {
        let n = self.instances.max(1) as f64;
        for v in self
            .top1
            .values_mut()
            .chain([&mut self.oracle, &mut self.floor])
        {
            *v /= n;
        }
        self
    }
}

/// The planners the breakdown tables show: the method, its two baselines of information
/// (no exchange, perfect forecasts) and doing nothing.
const BREAKDOWN: [Planner; 4] = [
    Planner::Mate,
    Planner::EgoOnly,
    Planner::PerfectForecast,
    Planner::KeepSpeed,
];

/// Payload sizes as the runtime encodes them (postcard), for the dictionary's N × W.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Payload {
    pub query_bytes: usize,
    /// An f32 reply's size, or in a compressed encoding the mean over the suite's replies.
    pub reply_bytes: usize,
    /// Values in one reply (cost and entropy at every waypoint).
    pub reply_values: usize,
    pub reply_encoding: mate_planner::ReplyEncoding,
}

impl Payload {
    pub fn of(candidates: usize, waypoints: usize) -> Self {
        use mate_wire::message::{FrameId, Query, ReplyMsg, encode};
        let values = candidates * waypoints;
        let at = FrameId {
            episode: 99,
            frame: 40,
        };
        let reply = ReplyMsg {
            peer: 14,
            at,
            pose: mate_wire::Pose2::default().into(),
            cost: vec![0.5; values],
            entropy: vec![0.5; values],
        };
        let query = Query {
            ego: 14,
            at,
            pose: mate_wire::Pose2::default().into(),
            dictionary: u64::MAX / 3,
        };
        Self {
            query_bytes: encode(&query).len(),
            reply_bytes: encode(&reply).len(),
            reply_values: 2 * values,
            reply_encoding: Default::default(),
        }
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct FamilyResult {
    pub family: String,
    pub seeds: [u64; 2],
    pub episodes: usize,
    /// [`Planner::ALL`]: the order of every per-planner array in `result.json`.
    pub planners: Vec<Planner>,
    pub rows: Vec<Row>,
    /// Per ego at the largest n_com, in communication order.
    pub egos: Vec<EgoRow>,
    pub forecast: QualityReport,
    pub forecast_samples: u64,
    pub rank_curve: RankCurve,
    pub seconds: StageSeconds,
    /// What the suite's main thread spent (see [`SuiteSeconds`]).
    pub suite: SuiteSeconds,
    pub payload: Payload,
    /// The episodes behind the tables, for comparisons paired across runs.
    #[serde(skip)]
    pub records: Vec<EpisodeRecord>,
}

/// The suite's own costs beside its episodes', in the run that wrote the tables.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct SuiteSeconds {
    /// Appending episodes to `episodes.jsonl` (and reading it at the start).
    pub store: f64,
    /// From the start of the suite to its last stored episode.
    pub wall: f64,
    /// Episodes computed, and replayed from the exchange cache, in that run.
    pub computed: usize,
    pub replayed: usize,
}

/// The tables' figures of `records`, one row per n_com of `sweep`.
pub fn aggregate(family: &str, sweep: &[usize], records: &[EpisodeRecord]) -> FamilyResult {
    let payload = Payload::of(80, mate_wire::defaults::WAYPOINTS);
    let mut rows: Vec<Row> = sweep.iter().map(|&n_com| Row::empty(n_com)).collect();
    let mut frames = vec![std::collections::BTreeSet::new(); sweep.len()];
    let mut egos: BTreeMap<u32, EgoRow> = BTreeMap::new();
    let mut confusion = Confusion::new(mate_wire::defaults::T_FUTURE);
    let mut rank_curve = RankCurve::default();
    let mut seconds = StageSeconds::default();
    let mut forecast_samples = 0;
    let mut replies = ReplyTally::default();
    for rec in records {
        replies.merge(&rec.replies);
        confusion.merge(&rec.confusion);
        rank_curve.merge(&rec.rank_curve);
        seconds.add(&rec.seconds);
        for inst in &rec.instances {
            // Every communicating ego is scored once per frame it plans in.
            forecast_samples += 1;
            if let Some(planned) = sweep.len().checked_sub(1).and_then(|last| inst.at(last)) {
                let ego = egos.entry(inst.slot).or_insert_with(|| EgoRow {
                    rank: inst.slot,
                    ..EgoRow::default()
                });
                ego.add(inst, planned);
            }
            for (pos, row) in rows.iter_mut().enumerate() {
                if let Some(planned) = inst.at(pos) {
                    row.add(inst, planned);
                    frames[pos].insert((rec.seed, inst.frame));
                }
            }
        }
    }
    for (row, frames) in rows.iter_mut().zip(&frames) {
        row.average(frames.len());
    }
    let seeds = [
        records.iter().map(|r| r.seed).min().unwrap_or(0),
        records.iter().map(|r| r.seed).max().unwrap_or(0),
    ];
    FamilyResult {
        family: family.to_string(),
        seeds,
        episodes: records.len(),
        planners: Planner::ALL.to_vec(),
        rows,
        egos: egos.into_values().map(EgoRow::average).collect(),
        forecast: confusion.report(),
        forecast_samples,
        rank_curve,
        seconds,
        suite: SuiteSeconds::default(),
        payload: Payload {
            reply_bytes: replies
                .mean_bytes()
                .map_or(payload.reply_bytes, |b| b.round() as usize),
            ..payload
        },
        records: records.to_vec(),
    }
}

/// Exact two-sided McNemar p: the chance of a split at least this uneven if each of the
/// `b + c` discordant instances went either way with probability ½. It takes the instances as
/// independent; consecutive frames of one episode are not, so the true p is larger.
pub fn mcnemar_p(b: u64, c: u64) -> f64 {
    let n = b + c;
    if n == 0 {
        return 1.0;
    }
    // Σ_{i ≤ min(b, c)} C(n, i) / 2ⁿ in logs (2ⁿ underflows from n = 1075).
    let (mut ln_choose, mut tail) = (0.0f64, f64::NEG_INFINITY);
    for i in 0..=b.min(c) {
        if i > 0 {
            ln_choose += ((n - i + 1) as f64).ln() - (i as f64).ln();
        }
        let term = ln_choose - n as f64 * std::f64::consts::LN_2;
        let (hi, lo) = (tail.max(term), tail.min(term));
        tail = hi + (lo - hi).exp().ln_1p();
    }
    (2.0 * tail.exp()).min(1.0)
}

pub(super) fn p_value(p: f64) -> String {
    if p < 0.001 {
        "<0.001".into()
    } else {
        format!("{p:.3}")
    }
}

pub(super) fn pct(x: f64) -> String {
    format!("{:.1}", 100.0 * x)
}

pub(super) fn change(x: f64, base: f64) -> String {
    if base > 0.0 {
        format!("{:+.1}", 100.0 * (x - base) / base)
    } else {
        "–".into()
    }
}

impl FamilyResult {
    /// The collision table (rates in %), the paper's columns first.
    /// Its tables by the name of their files (`collisions` for collisions.md, …).
    pub fn tables(&self) -> [(&'static str, Table); 8] {
        [
            ("collisions", self.collision_table()),
            ("ablations", self.ablation_table()),
            ("headroom", self.headroom_table()),
            ("partners", self.partner_table()),
            ("egos", self.ego_table()),
            ("forecast", self.forecast_table()),
            ("bandwidth", self.bandwidth_table()),
            ("timing", self.timing_table()),
        ]
    }

    pub fn collision_table(&self) -> Table {
        let (mate, ego) = (Planner::Mate, Planner::EgoOnly);
        let base = self.rows.first().map_or(0.0, |r| r.top1[mate]);
        let first_base = self.rows.first().map_or(0.0, |r| r.first_ego_top1[mate]);
        let mut t = Table::new(&[
            "n_com",
            "instances",
            "top-1",
            "Δ vs n_com=1 %",
            "top-10",
            "random",
            "oracle",
            "visible oracle",
            "floor",
            "ego-only top-1 (same instances)",
            "Δ vs ego-only %",
            "only with / only without exchange",
            "McNemar p",
            "first ego top-1",
            "Δ first ego %",
            "replies/ego",
        ]);
        for r in &self.rows {
            t.push(vec![
                r.n_com.to_string(),
                r.instances.to_string(),
                pct(r.top1[mate]),
                change(r.top1[mate], base),
                pct(r.topk[mate]),
                pct(r.random),
                pct(r.oracle),
                pct(r.visible_oracle),
                pct(r.floor),
                pct(r.top1[ego]),
                change(r.top1[mate], r.top1[ego]),
                format!("{} / {}", r.only_with_exchange, r.only_without_exchange),
                p_value(mcnemar_p(r.only_with_exchange, r.only_without_exchange)),
                pct(r.first_ego_top1[mate]),
                change(r.first_ego_top1[mate], first_base),
                format!("{:.1}", r.replies_per_instance),
            ]);
        }
        t
    }

    /// The goals' two figures for `mate` and for the references on the same instances: per
    /// n_com, the top-1 (%) of mate, of exchange with perfect forecasts, of the oracle and the
    /// floor, each as Δ against mate's n_com = 1 row (the paper's "% change") and as a
    /// multiple of the oracle. A goal that perfect-forecast exchange or the oracle also miss
    /// asks mate for more than those references get from knowing the future.
    pub fn headroom_table(&self) -> Table {
        let mate = Planner::Mate;
        let base = self.rows.first().map_or(0.0, |r| r.top1[mate]);
        let ratio = |x: f64, oracle: f64| {
            if oracle > 0.0 {
                format!("{:.2}", x / oracle)
            } else {
                "–".into()
            }
        };
        let mut t = Table::new(&[
            "n_com",
            "mate top-1",
            "mate Δ %",
            "mate ÷ oracle",
            "perfect-forecast top-1",
            "perfect-forecast Δ %",
            "perfect-forecast ÷ oracle",
            "oracle top-1",
            "oracle Δ %",
            "floor",
            "floor Δ %",
        ]);
        for r in &self.rows {
            let mut cells = vec![
                r.n_com.to_string(),
                pct(r.top1[mate]),
                change(r.top1[mate], base),
                ratio(r.top1[mate], r.oracle),
            ];
            let perfect = r.top1[Planner::PerfectForecast];
            cells.extend([
                pct(perfect),
                change(perfect, base),
                ratio(perfect, r.oracle),
            ]);
            cells.extend([
                pct(r.oracle),
                change(r.oracle, base),
                pct(r.floor),
                change(r.floor, base),
            ]);
            t.push(cells);
        }
        t
    }

    /// Top-1 (%) of every planner on the same instances.
    pub fn ablation_table(&self) -> Table {
        let mut head = vec!["n_com".to_string(), "instances".to_string()];
        head.extend(Planner::ALL.iter().map(|p| p.name().to_string()));
        head.extend(["oracle".to_string(), "visible oracle".to_string()]);
        let mut t = Table::with_head(head);
        for r in &self.rows {
            let mut cells = vec![r.n_com.to_string(), r.instances.to_string()];
            cells.extend(r.top1.values().map(|&x| pct(x)));
            cells.extend([pct(r.oracle), pct(r.visible_oracle)]);
            t.push(cells);
        }
        t
    }

    /// What the top-1 collisions hit: per n_com and planner, the rate (%) split by the
    /// scenario group of the vehicle hit first (the columns sum to top-1).
    pub fn partner_table(&self) -> Table {
        let groups: std::collections::BTreeSet<&String> = self
            .rows
            .iter()
            .flat_map(|r| r.partners.values().flat_map(|m| m.keys()))
            .collect();
        let mut head = vec![
            "n_com".to_string(),
            "planner".to_string(),
            "top-1".to_string(),
        ];
        head.extend(groups.iter().map(|g| format!("hits {g}")));
        let mut t = Table::with_head(head);
        for r in &self.rows {
            for p in BREAKDOWN {
                let mut cells = vec![r.n_com.to_string(), p.name().to_string(), pct(r.top1[p])];
                cells.extend(
                    groups
                        .iter()
                        .map(|g| pct(r.partners[p].get(*g).copied().unwrap_or(0.0))),
                );
                t.push(cells);
            }
        }
        t
    }

    /// Top-1 (%) per ego of the communication order at the largest n_com, with the oracle and
    /// the floor on that ego's instances.
    pub fn ego_table(&self) -> Table {
        let mut head = vec!["rank".to_string(), "instances".to_string()];
        head.extend(BREAKDOWN.iter().map(|p| p.name().to_string()));
        head.extend(["oracle".to_string(), "floor".to_string()]);
        let mut t = Table::with_head(head);
        for e in &self.egos {
            let mut cells = vec![e.rank.to_string(), e.instances.to_string()];
            cells.extend(BREAKDOWN.iter().map(|&p| pct(e.top1[p])));
            cells.extend([pct(e.oracle), pct(e.floor)]);
            t.push(cells);
        }
        t
    }

    /// Payload bytes per reply, per ego per frame (its query and the replies it fused) and over
    /// all links of one frame, with log2 of the per-ego figure (the scale the field compares).
    pub fn bandwidth_table(&self) -> Table {
        let p = &self.payload;
        let mut t = Table::new(&[
            "n_com",
            "replies/ego",
            "B/reply",
            "values/reply",
            "B/ego/frame",
            "log2 B/ego/frame",
            "egos/frame",
            "B/frame, all links",
        ]);
        for r in &self.rows {
            let per_ego = p.query_bytes as f64 + r.replies_per_instance * p.reply_bytes as f64;
            t.push(vec![
                r.n_com.to_string(),
                format!("{:.1}", r.replies_per_instance),
                p.reply_bytes.to_string(),
                p.reply_values.to_string(),
                format!("{per_ego:.0}"),
                format!("{:.1}", per_ego.max(1.0).log2()),
                format!("{:.1}", r.egos_per_frame),
                format!("{:.0}", per_ego * r.egos_per_frame),
            ]);
        }
        t
    }

    /// Where the evaluation's time went (summed over the worker threads): per agent-frame
    /// the forecast (sensing, history, tract, softmax, maps); per instance the perfect-forecast
    /// maps, the collision truth, the replies (every peer in both exclusion modes and from its
    /// perfect forecast), the fusion of every n_com and planner, and the exchange cache; then
    /// what the suite's main thread spent storing episodes. Instances replayed from the cache
    /// count only in the fusion and cache rows.
    pub fn timing_table(&self) -> Table {
        let s = &self.seconds;
        let per = |x: f64, n: u64| format!("{:.2}", 1e3 * x / n.max(1) as f64);
        let mut t = Table::new(&["stage", "total s", "count", "ms each"]);
        let v = &s.vehicles;
        let sensing = s.forecast - v.input - v.forecast - v.maps;
        let computed = s.instances - s.cached_instances;
        for (name, secs, n) in [
            (
                "sensing + forecast + maps (per agent-frame)",
                s.forecast,
                s.agent_frames,
            ),
            ("… sensing: lidar, raster", sensing, s.agent_frames),
            ("… history and input tensor", v.input, s.agent_frames),
            ("… forecaster: tract + softmax", v.forecast, s.agent_frames),
            ("… maps: B, SDF, cost, entropy", v.maps, s.agent_frames),
            (
                "perfect-forecast maps (per computed instance)",
                s.perfect_maps,
                computed,
            ),
            (
                "collision scoring + oracles (per computed instance)",
                s.scoring,
                computed,
            ),
            (
                "replies: own map and every peer's (per computed instance)",
                s.replies,
                computed,
            ),
            (
                "fusion + ranking, every n_com and planner (per instance)",
                s.fusion,
                s.instances,
            ),
            (
                "exchange cache: write or read (per instance)",
                s.cache,
                s.instances,
            ),
            (
                "store: episodes.jsonl (per episode)",
                self.suite.store,
                self.episodes as u64,
            ),
        ] {
            t.push(vec![
                name.into(),
                format!("{secs:.1}"),
                n.to_string(),
                per(secs, n),
            ]);
        }
        t
    }

    /// Mean class accuracy and mIoU (%) per future frame and their average, then per-class
    /// recall and IoU.
    pub fn forecast_table(&self) -> Table {
        let q = &self.forecast;
        let mut head = vec!["metric".to_string()];
        head.extend((1..=q.accuracy.len()).map(|t| format!("t={t}")));
        head.push("avg".into());
        let mut t = Table::with_head(head);
        for (name, values, avg) in q.rows() {
            let mut cells = vec![name];
            cells.extend(values.iter().map(|&v| pct(v)));
            cells.push(pct(avg));
            t.push(cells);
        }
        t
    }
}

pub use mate_wire::table::Table;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::Outcome;

    fn outcome(partner: Option<&str>) -> Outcome {
        Outcome {
            top1: partner.is_some(),
            topk: 0.0,
            partner: partner.map(str::to_string),
        }
    }

    #[test]
    fn mcnemar_p_matches_the_binomial_tail() {
        assert_eq!(mcnemar_p(0, 0), 1.0);
        assert_eq!(mcnemar_p(6, 6), 1.0);
        // 0 of 10 one way: 2 · 2⁻¹⁰.
        assert!((mcnemar_p(0, 10) - 2.0 / 1024.0).abs() < 1e-12);
        // 15 against 7: 2 · Σ_{i ≤ 7} C(22, i) / 2²² = 0.1338…
        let want = 2.0
            * [1, 22, 231, 1540, 7315, 26334, 74613, 170544]
                .iter()
                .sum::<u64>() as f64
            / (1u64 << 22) as f64;
        assert!((mcnemar_p(15, 7) - want).abs() < 1e-12);
        assert_eq!(mcnemar_p(7, 15), mcnemar_p(15, 7));
        // Thousands of instances: no underflow, and a lopsided split is tiny but positive.
        let p = mcnemar_p(902, 1997);
        assert!(p > 0.0 && p < 1e-50, "{p}");
        assert!((mcnemar_p(1500, 1500) - 1.0).abs() < 1e-9);
    }

    /// Instance `k` at every n_com of `per_n_com` (replies, or None where it does not plan),
    /// planner `p` colliding with group `hit(n_com position, p)` if any.
    fn instance(
        k: usize,
        slot: u32,
        per_n_com: &[Option<u32>],
        hit: impl Fn(usize, Planner) -> Option<&'static str>,
    ) -> InstanceRow {
        let planned = |(pos, replies): (usize, &Option<u32>)| {
            replies.map(|replies| Planned {
                replies,
                outcomes: PerPlanner::from_fn(|p| outcome(hit(pos, p))),
            })
        };
        InstanceRow {
            frame: k as u32,
            vehicle: 0,
            slot,
            random: 0.5,
            oracle: false,
            visible_oracle: false,
            floor: false,
            per_n_com: per_n_com.iter().enumerate().map(planned).collect(),
        }
    }

    fn record(instances: Vec<InstanceRow>) -> EpisodeRecord {
        EpisodeRecord {
            seed: 3,
            replies: Default::default(),
            instances,
            confusion: Confusion::new(5),
            rank_curve: RankCurve::default(),
            seconds: StageSeconds::default(),
        }
    }

    #[test]
    fn paired_counts_take_the_instances_where_only_one_collides() {
        let (mate, ego) = (Planner::Mate, Planner::EgoOnly);
        // (mate collides, ego-only collides) on four instances.
        let cases = [(true, false), (false, true), (false, true), (true, true)];
        let instances = cases
            .iter()
            .enumerate()
            .map(|(k, &(m, e))| {
                let hit = |p: Planner| (p == mate && m) || (p == ego && e);
                instance(k, 0, &[Some(1)], |_, p| hit(p).then_some("x"))
            })
            .collect();
        let r = aggregate("f", &[2], &[record(instances)]);
        let row = &r.rows[0];
        assert_eq!((row.only_with_exchange, row.only_without_exchange), (1, 2));
        let t = r.collision_table();
        let col = |name: &str| t.head.iter().position(|h| h == name).unwrap();
        assert_eq!(t.rows[0][col("only with / only without exchange")], "1 / 2");
        assert_eq!(t.rows[0][col("McNemar p")], "1.000");
    }

    #[test]
    fn headroom_takes_every_reference_against_mates_single_ego() {
        let perfect = Planner::PerfectForecast;
        // n_com 1: mate collides on 2 of 4. n_com 2: mate on 1 of 4, perfect forecasts on none;
        // the oracle collides on 1 of the 4 instances, the floor on none.
        let instances = (0..4)
            .map(|k| {
                let at = |pos: usize, p: Planner| match p {
                    Planner::Mate => (pos == 0 && k < 2) || (pos == 1 && k == 0),
                    q => q == perfect && pos == 0 && k < 2,
                };
                InstanceRow {
                    oracle: k == 3,
                    ..instance(k, 0, &[Some(0), Some(1)], |pos, p| {
                        at(pos, p).then_some("x")
                    })
                }
            })
            .collect();
        let r = aggregate("f", &[1, 2], &[record(instances)]);
        let t = r.headroom_table();
        let col = |name: &str| t.head.iter().position(|h| h == name).unwrap();
        let last = &t.rows[1];
        assert_eq!(last[col("mate top-1")], "25.0");
        assert_eq!(last[col("mate Δ %")], "-50.0");
        assert_eq!(last[col("mate ÷ oracle")], "1.00");
        assert_eq!(last[col("perfect-forecast top-1")], "0.0");
        assert_eq!(last[col("perfect-forecast Δ %")], "-100.0");
        assert_eq!(last[col("oracle Δ %")], "-50.0");
        assert_eq!(last[col("floor Δ %")], "-100.0");
        assert_eq!(t.rows[0][col("mate Δ %")], "+0.0");
    }

    #[test]
    fn ego_table_splits_the_largest_n_com_by_communication_slot() {
        // Ego 0 plans at both n_com, ego 1 only at n_com 2; mate collides on one of ego 0's
        // two instances, the oracle on ego 1's one.
        let row = |k: usize, slot: u32, mate_hits: bool| {
            let per_n_com = [(slot == 0).then_some(0), Some(1)];
            InstanceRow {
                oracle: slot == 1,
                ..instance(k, slot, &per_n_com, |_, p| {
                    (p == Planner::Mate && mate_hits).then_some("x")
                })
            }
        };
        let instances = vec![row(0, 0, true), row(1, 0, false), row(0, 1, false)];
        let r = aggregate("f", &[1, 2], &[record(instances)]);
        let t = r.ego_table();
        assert_eq!(
            t.head,
            [
                "rank",
                "instances",
                "mate",
                "ego-only",
                "perfect-forecast",
                "keep-speed",
                "oracle",
                "floor"
            ]
        );
        assert_eq!(
            t.rows[0],
            ["0", "2", "50.0", "0.0", "0.0", "0.0", "0.0", "0.0"]
        );
        assert_eq!(
            t.rows[1],
            ["1", "1", "0.0", "0.0", "0.0", "0.0", "100.0", "0.0"]
        );
    }

    #[test]
    fn partner_table_splits_top1_by_the_group_hit() {
        // Four instances at one n_com: mate hits the trailing car once and a crosser once.
        let instances = [Some("trailing"), Some("crosser"), None, None]
            .into_iter()
            .enumerate()
            .map(|(k, hit)| instance(k, 0, &[Some(0)], |_, _| hit))
            .collect();
        let r = aggregate("f", &[1], &[record(instances)]);
        let t = r.partner_table();
        assert_eq!(
            t.head,
            ["n_com", "planner", "top-1", "hits crosser", "hits trailing"]
        );
        assert_eq!(t.rows[0], ["1", "mate", "50.0", "25.0", "25.0"]);
        assert_eq!(
            t.rows.len(),
            4,
            "mate, ego-only, perfect-forecast, keep-speed"
        );
    }
}
