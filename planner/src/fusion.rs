//! Uncertainty-aware multi-agent cost fusion (paper eq. 6) and trajectory prioritisation
//! (eq. 7). The contributors are every responding peer plus the ego's own map; the sums run over
//! all W waypoints of a candidate (the paper writes t = 1..T⁺; a waypoint is our time step).
//!
//! Rules, selectable by name ([`FusionRule::from_str`]):
//! - `sum-cost-over-entropy`, eq. 6: F_i = Σ_a Σ_k C / (U + ε), ε = 0.01 nats by default. U of
//!   a confident cell is ~0 (exactly 0 for the oracle's one-hot maps), so ε bounds one
//!   waypoint's weight at 1/ε = 100 times that of a waypoint at U = 1 nat.
//! - `entropy-weighted-mean`: F_i = Σ_a Σ_k w C / Σ_a Σ_k w with w = 1 − U / ln 3 + ε,
//!   ε = 0.01 by default: a weight in [ε, 1 + ε]. Scale-free: F stays in the cost's range
//!   whatever the number of peers.
//! - `waypoint-weighted-mean` (the default): per waypoint k the same weighted mean over the
//!   contributors, F_i = Σ_k (Σ_a w C / Σ_a w). A threat that one peer sees at two waypoints
//!   keeps its weight against the contributors that know that place, instead of being averaged
//!   with every waypoint of every contributor as in `entropy-weighted-mean`. F ∈ [0, W].
//! - `robust-waypoint-mean`: `waypoint-weighted-mean` made robust to lying peers
//!   ([`RobustParams`]); the first reply must be the ego's own. A peer whose costs disagree
//!   with the ego's where both know the waypoint (the mean of |C_peer − C_ego| weighted by
//!   both confidences, 1 − U / ln 3) by more than the gate is left out, and at every waypoint
//!   F_k ≥ floor · C_ego · (1 − U_ego / ln 3): no peer can cancel the ego's own confident
//!   cost. With the ego alone it equals `waypoint-weighted-mean`.
//!
//! Unknown waypoints in the weighted means: a contributor reports U = ln 3 (and the unknown
//! cost, 0.5) for a waypoint outside its raster. Such a contribution counts only where no
//! contributor knows the waypoint, and then with weight ε, so a waypoint nobody sees costs the
//! mean of the unknown costs (unknown is not free), while a peer out of range of a candidate
//! cannot dilute what the contributors that know it report.
//!
//! Ranking ([`rank_within`]): candidates within a tolerance of the best F are taken in dictionary
//! order (keep speed first); tolerance 0 is the paper's plain argsort. The tolerance absorbs the
//! leftovers of the querying ego's own predicted occupancy beside the self-exclusion box
//! ([`crate::exclusion`]), which would otherwise decide between near-free candidates.
//! How the rules and tolerances were chosen: docs/experiments.md.
//!
//! U is clamped to [0, ln 3] before use. A NaN sample makes its candidate's F NaN, and the
//! ranking puts NaN after every number, so it never ranks first; [`crate::sampling::Reply::from_parts`]
//! rejects such replies before they get here.

use crate::entropy::MAX_ENTROPY;
use crate::error::Error;
use crate::sampling::Reply;
use serde::{Deserialize, Serialize};
use std::borrow::Borrow;
use std::cmp::Ordering;
use std::str::FromStr;

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FusionRule {
    /// Eq. 6: Σ C / (U + ε).
    SumCostOverEntropy,
    /// Σ w C / Σ w with w = 1 − U / ln 3 + ε.
    EntropyWeightedMean,
    /// Per waypoint the entropy-weighted mean over contributors, summed over waypoints.
    #[default]
    WaypointWeightedMean,
    /// `WaypointWeightedMean` with [`RobustParams::DEFAULT`]: peers inconsistent with the
    /// ego's own map left out, the ego's confident cost a floor.
    RobustWaypointMean,
}

/// What makes `robust-waypoint-mean` robust (module docs). Chosen on tuning seeds, never the
/// suites (docs/experiments.md, "Robust fusion against lying peers").
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobustParams {
    /// A peer whose confidence-weighted mean |C_peer − C_ego| exceeds this is left out;
    /// infinity keeps every peer.
    pub gate: f32,
    /// F_k ≥ floor · C_ego · (1 − U_ego / ln 3) at every waypoint; 0 is no floor.
    pub floor: f32,
}

impl RobustParams {
    pub const DEFAULT: RobustParams = RobustParams {
        gate: 0.45,
        floor: 1.0,
    };
    /// No gate and no floor: `waypoint-weighted-mean`.
    pub const OFF: RobustParams = RobustParams {
        gate: f32::INFINITY,
        floor: 0.0,
    };
}

impl Default for RobustParams {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl std::fmt::Display for RobustParams {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "gate={},floor={}", self.gate, self.floor)
    }
}

impl FromStr for RobustParams {
    type Err = Error;
    /// `gate=G,floor=F`, either part optional (the default's value), `gate=inf` for none.
    fn from_str(s: &str) -> Result<Self, Error> {
        let bad = || {
            Error::UnknownFusionRule(format!("robust parameters `{s}`: expected gate=G,floor=F"))
        };
        let mut p = Self::DEFAULT;
        for part in s.split(',').filter(|p| !p.is_empty()) {
            let (k, v) = part.split_once('=').ok_or_else(bad)?;
            let v: f32 = v.parse().map_err(|_| bad())?;
            match k {
                "gate" if v >= 0.0 => p.gate = v,
                "floor" if (0.0..=1.0).contains(&v) => p.floor = v,
                _ => return Err(bad()),
            }
        }
        Ok(p)
    }
}

impl FusionRule {
    pub const ALL: [FusionRule; 4] = [
        FusionRule::SumCostOverEntropy,
        FusionRule::EntropyWeightedMean,
        FusionRule::WaypointWeightedMean,
        FusionRule::RobustWaypointMean,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Self::SumCostOverEntropy => "sum-cost-over-entropy",
            Self::EntropyWeightedMean => "entropy-weighted-mean",
            Self::WaypointWeightedMean => "waypoint-weighted-mean",
            Self::RobustWaypointMean => "robust-waypoint-mean",
        }
    }

    /// Rank tolerance of the rule ([`rank_within`]), in units of its F.
    pub fn default_tolerance(self) -> f32 {
        match self {
            // The paper's argsort as written.
            Self::SumCostOverEntropy => 0.0,
            // Both chosen on tuning seeds, never the suite (docs/experiments.md).
            Self::EntropyWeightedMean => 0.2,
            Self::WaypointWeightedMean => 0.2,
            // Its F is that of the waypoint mean.
            Self::RobustWaypointMean => 0.2,
        }
    }

    /// ε of the rule (module docs).
    pub fn default_epsilon(self) -> f32 {
        match self {
            Self::SumCostOverEntropy => 0.01,
            Self::EntropyWeightedMean => 0.01,
            Self::WaypointWeightedMean => 0.01,
            Self::RobustWaypointMean => 0.01,
        }
    }
}

impl std::fmt::Display for FusionRule {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for FusionRule {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self, Error> {
        Self::ALL
            .into_iter()
            .find(|r| r.name() == s)
            .ok_or_else(|| Error::UnknownFusionRule(s.to_string()))
    }
}

/// F_i for every candidate into `out` (length N). All replies must share one shape.
pub fn fuse<R: Borrow<Reply>>(
    rule: FusionRule,
    epsilon: f32,
    replies: &[R],
    out: &mut [f32],
) -> Result<(), Error> {
    fuse_with(rule, RobustParams::DEFAULT, epsilon, replies, out)
}

/// Which replies `robust-waypoint-mean` with `params` fuses: the first (the ego's own) always,
/// a peer when its confidence-weighted mean |C − C_ego| over the waypoints both know is at
/// most the gate (also when they share no known waypoint: nothing contradicts it).
pub fn consistent<R: Borrow<Reply>>(params: RobustParams, replies: &[R]) -> Vec<bool> {
    let Some(ego) = replies.first().map(Borrow::borrow) else {
        return Vec::new();
    };
    let conf = |u: f32| {
        let u = u.clamp(0.0, MAX_ENTROPY);
        (u < MAX_ENTROPY) as u32 as f32 * (1.0 - u * (1.0 / MAX_ENTROPY))
    };
    let mut keep = vec![true; replies.len()];
    for (k, r) in keep.iter_mut().zip(replies).skip(1) {
        let r = r.borrow();
        if !params.gate.is_finite() || r.cost().len() != ego.cost().len() {
            continue;
        }
        let (mut num, mut den) = (0f32, 0f32);
        let ours = ego.cost().iter().zip(ego.entropy());
        for ((&ce, &ue), (&c, &u)) in ours.zip(r.cost().iter().zip(r.entropy())) {
            let m = conf(ue) * conf(u);
            num += m * (c - ce).abs();
            den += m;
        }
        *k = den <= 1e-6 || num <= params.gate * den;
    }
    keep
}

/// [`fuse`], with `robust-waypoint-mean`'s parameters given (other rules ignore them).
pub fn fuse_with<R: Borrow<Reply>>(
    rule: FusionRule,
    robust: RobustParams,
    epsilon: f32,
    replies: &[R],
    out: &mut [f32],
) -> Result<(), Error> {
    let Some(first) = replies.first() else {
        return Err(Error::NoContributions);
    };
    let (n, w) = (first.borrow().candidates(), first.borrow().waypoints());
    if out.len() != n {
        return Err(Error::FusionShape(format!(
            "output has {} slots for {n} candidates",
            out.len()
        )));
    }
    if let Some(bad) = replies
        .iter()
        .map(Borrow::borrow)
        .find(|r| r.candidates() != n || r.waypoints() != w)
    {
        return Err(Error::FusionShape(format!(
            "a reply is {} × {}, the first {n} × {w}",
            bad.candidates(),
            bad.waypoints()
        )));
    }
    match rule {
        FusionRule::SumCostOverEntropy => sum_cost_over_entropy(epsilon, replies, w, out),
        FusionRule::EntropyWeightedMean => {
            let (num, den) = weighted_sums(epsilon, replies, n * w);
            for (i, o) in out.iter_mut().enumerate() {
                let (a, d) = (&num[i * w..(i + 1) * w], &den[i * w..(i + 1) * w]);
                *o = a.iter().sum::<f32>() / d.iter().sum::<f32>();
            }
        }
        FusionRule::WaypointWeightedMean => {
            let (num, den) = weighted_sums(epsilon, replies, n * w);
            let per_waypoint: Vec<f32> = num.iter().zip(&den).map(|(a, d)| a / d).collect();
            sum_per_candidate(&per_waypoint, w, out);
        }
        FusionRule::RobustWaypointMean => robust_waypoint_mean(robust, epsilon, replies, w, out),
    }
    Ok(())
}

/// Eq. 6. Accumulates per waypoint across replies (contiguous, vectorises), reduces per
/// candidate last.
fn sum_cost_over_entropy<R: Borrow<Reply>>(epsilon: f32, replies: &[R], w: usize, out: &mut [f32]) {
    let mut num = vec![0f32; out.len() * w];
    for r in replies {
        let (c, u) = (r.borrow().cost(), r.borrow().entropy());
        for ((a, &c), &u) in num.iter_mut().zip(c).zip(u) {
            *a += c / (u.clamp(0.0, MAX_ENTROPY) + epsilon);
        }
    }
    sum_per_candidate(&num, w, out);
}

/// `robust-waypoint-mean` (module docs): the waypoint mean of the consistent replies, floored
/// by the ego's own confident cost. `replies` is non-empty, the ego's own first.
fn robust_waypoint_mean<R: Borrow<Reply>>(
    robust: RobustParams,
    epsilon: f32,
    replies: &[R],
    w: usize,
    out: &mut [f32],
) {
    let keep = consistent(robust, replies);
    let kept: Vec<&Reply> = replies
        .iter()
        .zip(&keep)
        .filter(|(_, k)| **k)
        .map(|(r, _)| r.borrow())
        .collect();
    let (num, den) = weighted_sums(epsilon, &kept, out.len() * w);
    let ego = replies[0].borrow();
    let floor = ego.cost().iter().zip(ego.entropy()).map(|(&c, &u)| {
        let u = u.clamp(0.0, MAX_ENTROPY);
        robust.floor * c * (1.0 - u * (1.0 / MAX_ENTROPY))
    });
    let mut per_waypoint: Vec<f32> = num.iter().zip(&den).map(|(a, d)| a / d).collect();
    for (f, floor) in per_waypoint.iter_mut().zip(floor) {
        *f = f.max(floor);
    }
    sum_per_candidate(&per_waypoint, w, out);
}

/// F_i = Σ_k of candidate i's `w` waypoint values, for every candidate.
fn sum_per_candidate(per_waypoint: &[f32], w: usize, out: &mut [f32]) {
    for (i, o) in out.iter_mut().enumerate() {
        *o = per_waypoint[i * w..(i + 1) * w].iter().sum();
    }
}

/// The weighted means' numerators and denominators per waypoint (`len` = N·W).
fn weighted_sums<R: Borrow<Reply>>(
    epsilon: f32,
    replies: &[R],
    len: usize,
) -> (Vec<f32>, Vec<f32>) {
    // Contributions that know the waypoint (U < ln 3) in num/den; unknown ones (outside the
    // contributor's raster, U = ln 3) only as their cost sum and count, used where nobody
    // knows the waypoint (module docs).
    let (mut num, mut den) = (vec![0f32; len], vec![0f32; len]);
    let mut unknown_sum = vec![0f32; len];
    let mut unknown_count = vec![0f32; len];
    for r in replies {
        let (c, u) = (r.borrow().cost(), r.borrow().entropy());
        // Branch-free, so the loop vectorises: `known` is 1 or 0.
        let sums = num.iter_mut().zip(den.iter_mut());
        let unknowns = unknown_sum.iter_mut().zip(unknown_count.iter_mut());
        for (((a, d), (us, uc)), (&c, &u)) in sums.zip(unknowns).zip(c.iter().zip(u)) {
            let u = u.clamp(0.0, MAX_ENTROPY);
            let known = (u < MAX_ENTROPY) as u32 as f32;
            let wt = known * (1.0 - u * (1.0 / MAX_ENTROPY) + epsilon);
            *a += wt * c;
            *d += wt;
            *us += (1.0 - known) * c;
            *uc += 1.0 - known;
        }
    }
    for k in 0..len {
        if den[k] == 0.0 {
            (num[k], den[k]) = (epsilon * unknown_sum[k], epsilon * unknown_count[k]);
        }
    }
    (num, den)
}

/// Eq. 7: candidate indices by ascending score. Stable: equal scores keep index order (−0 and
/// +0 are equal); NaN scores come after every number.
pub fn rank(scores: &[f32]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..scores.len()).collect();
    order.sort_by(|&a, &b| {
        let (x, y) = (scores[a], scores[b]);
        match (x.is_nan(), y.is_nan()) {
            (false, false) => x.partial_cmp(&y).unwrap_or(Ordering::Equal),
            (a_nan, b_nan) => a_nan.cmp(&b_nan),
        }
    });
    order
}

/// As [`rank`], then the candidates whose score is within `tolerance` of the best are put in
/// index order (the dictionary's order: keep speed first, then ever harsher manoeuvres, see
/// [`crate::dictionary`]). Differences smaller than the tolerance are forecast noise, not
/// information; index order is the planner's prior for what to do when the costs do not tell.
pub fn rank_within(scores: &[f32], tolerance: f32) -> Vec<usize> {
    let mut order = rank(scores);
    let tied = near_ties(scores, &order, tolerance);
    order[..tied].sort_unstable();
    order
}

/// As [`rank_within`], but the near ties are taken by ascending `preference` (one per
/// candidate; a closed-loop driver's [`crate::route::route_penalty`]), then in index order.
pub fn rank_toward(scores: &[f32], tolerance: f32, preference: &[f32]) -> Vec<usize> {
    let mut order = rank(scores);
    let tied = near_ties(scores, &order, tolerance);
    let key = |i: usize| preference.get(i).copied().unwrap_or(f32::INFINITY);
    order[..tied].sort_unstable_by(|&a, &b| key(a).total_cmp(&key(b)).then(a.cmp(&b)));
    order
}

/// How many of `order` (ascending, NaN last) are within `tolerance` of the best: a prefix.
fn near_ties(scores: &[f32], order: &[usize], tolerance: f32) -> usize {
    order.first().map_or(0, |&best| {
        let (best, tolerance) = (scores[best], tolerance.max(0.0));
        order.partition_point(|&i| scores[i] - best <= tolerance)
    })
}

/// The `k` best candidates (fewer if there are fewer).
pub fn top_k(ranking: &[usize], k: usize) -> &[usize] {
    &ranking[..k.min(ranking.len())]
}

/// Fused scores and their ranking.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    pub rule: FusionRule,
    /// F_i, by candidate index.
    pub scores: Vec<f32>,
    /// Candidate indices, best first.
    pub ranking: Vec<usize>,
}

impl Plan {
    pub fn best(&self) -> Option<usize> {
        self.ranking.first().copied()
    }

    pub fn top_k(&self, k: usize) -> &[usize] {
        top_k(&self.ranking, k)
    }

    /// Re-ranks the near ties of `tolerance` by `preference` ([`rank_toward`]).
    pub fn toward(mut self, tolerance: f32, preference: &[f32]) -> Self {
        self.ranking = rank_toward(&self.scores, tolerance, preference);
        self
    }
}

/// Fuses `replies` (the ego's own first; only `robust-waypoint-mean` depends on it, the other
/// rules are symmetric) and ranks.
pub fn plan<R: Borrow<Reply>>(
    rule: FusionRule,
    epsilon: f32,
    tolerance: f32,
    replies: &[R],
) -> Result<Plan, Error> {
    plan_with(rule, RobustParams::DEFAULT, epsilon, tolerance, replies)
}

/// [`plan`], with `robust-waypoint-mean`'s parameters given.
pub fn plan_with<R: Borrow<Reply>>(
    rule: FusionRule,
    robust: RobustParams,
    epsilon: f32,
    tolerance: f32,
    replies: &[R],
) -> Result<Plan, Error> {
    let n = replies.first().map_or(0, |r| r.borrow().candidates());
    let mut scores = vec![0f32; n];
    fuse_with(rule, robust, epsilon, replies, &mut scores)?;
    let ranking = rank_within(&scores, tolerance);
    Ok(Plan {
        rule,
        scores,
        ranking,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::costmap::CostParams;

    fn reply(cost: &[f32], entropy: &[f32], w: usize) -> Reply {
        Reply::from_parts(cost.len() / w, w, cost.to_vec(), entropy.to_vec()).unwrap()
    }

    #[test]
    fn fusion_matches_hand_computed_values() {
        // Two candidates × two waypoints, two contributors.
        let a = reply(&[1.0, 0.5, 0.0, 0.2], &[0.0, 0.5, 1.0, MAX_ENTROPY], 2);
        let b = reply(&[0.25, 0.0, 1.0, 1.0], &[0.99, 0.2, 0.09, 0.49], 2);
        let eps = 0.01;
        let mut f = [0f32; 2];
        fuse(FusionRule::SumCostOverEntropy, eps, &[&a, &b], &mut f).unwrap();
        let f0 = 1.0 / 0.01 + 0.5 / 0.51 + 0.25 / 1.0 + 0.0;
        let f1 = 0.0 + 0.2 / (MAX_ENTROPY + 0.01) + 1.0 / 0.1 + 1.0 / 0.5;
        assert!(
            (f[0] - f0).abs() < 1e-4 && (f[1] - f1).abs() < 1e-5,
            "{f:?} vs {f0} {f1}"
        );

        fuse(FusionRule::EntropyWeightedMean, eps, &[&a, &b], &mut f).unwrap();
        let w = |u: f32| 1.0 - u / MAX_ENTROPY + eps;
        let m0 =
            (w(0.0) * 1.0 + w(0.5) * 0.5 + w(0.99) * 0.25) / (w(0.0) + w(0.5) + w(0.99) + w(0.2));
        // a's unknown waypoint (U = ln 3) drops out: b knows that waypoint.
        let m1 = (w(0.09) + w(0.49)) / (w(1.0) + w(0.09) + w(0.49));
        assert!(
            (f[0] - m0).abs() < 1e-6 && (f[1] - m1).abs() < 1e-6,
            "{f:?} vs {m0} {m1}"
        );

        // Per waypoint, then summed: one contributor's confident threat at waypoint 0 of
        // candidate 1 is not diluted by the other waypoints.
        fuse(FusionRule::WaypointWeightedMean, eps, &[&a, &b], &mut f).unwrap();
        let k = |c0: f32, u0: f32, c1: f32, u1: f32| (w(u0) * c0 + w(u1) * c1) / (w(u0) + w(u1));
        let p0 = k(1.0, 0.0, 0.25, 0.99) + k(0.5, 0.5, 0.0, 0.2);
        let p1 = k(0.0, 1.0, 1.0, 0.09) + 1.0;
        assert!(
            (f[0] - p0).abs() < 1e-6 && (f[1] - p1).abs() < 1e-6,
            "{f:?} vs {p0} {p1}"
        );
    }

    #[test]
    fn unknown_waypoints_count_only_where_nobody_knows_them() {
        // One candidate × two waypoints. The ego is unsure but clear at both; a peer out of
        // range of both reports them unknown; a second peer knows waypoint 1 is clear.
        let unknown = CostParams::default().unknown_cost;
        let ego = reply(&[0.0, 0.0], &[0.9, 0.9], 2);
        let far = reply(&[unknown, unknown], &[MAX_ENTROPY, MAX_ENTROPY], 2);
        let near = reply(&[unknown, 0.0], &[MAX_ENTROPY, 0.1], 2);
        for rule in [
            FusionRule::EntropyWeightedMean,
            FusionRule::WaypointWeightedMean,
        ] {
            let mut alone = [0f32; 1];
            let mut with_peers = [0f32; 1];
            fuse(rule, 0.01, &[&ego], &mut alone).unwrap();
            fuse(rule, 0.01, &[&ego, &far, &near], &mut with_peers).unwrap();
            assert_eq!(alone, [0.0], "{rule}");
            assert_eq!(
                with_peers,
                [0.0],
                "{rule}: peers that do not see a waypoint add nothing"
            );
            // Nobody knows the waypoints: they cost the unknown cost each.
            fuse(rule, 0.01, &[&far, &far], &mut with_peers).unwrap();
            let expected = if rule == FusionRule::WaypointWeightedMean {
                2.0 * unknown
            } else {
                unknown
            };
            assert!(
                (with_peers[0] - expected).abs() < 1e-6,
                "{rule}: {with_peers:?}"
            );
        }
    }

    #[test]
    fn a_confident_free_liar_cannot_cancel_the_egos_confident_cost() {
        // One candidate × two waypoints: the ego is sure waypoint 0 is lethal and waypoint 1
        // free; a liar says both are free, and is sure.
        let ego = reply(&[1.0, 0.0], &[0.0, 0.2], 2);
        let liar = reply(&[0.0, 0.0], &[0.0, 0.0], 2);
        let mut f = [0f32; 1];
        fuse(
            FusionRule::WaypointWeightedMean,
            0.01,
            &[&ego, &liar],
            &mut f,
        )
        .unwrap();
        assert!((f[0] - 0.5).abs() < 1e-6, "today's mean halves it: {f:?}");
        // The floor alone keeps the lethal waypoint at its cost, whatever the liars.
        let floor_only = RobustParams {
            gate: f32::INFINITY,
            floor: 1.0,
        };
        for liars in 1..4 {
            let mut all = vec![&ego];
            all.extend(std::iter::repeat_n(&liar, liars));
            for params in [floor_only, RobustParams::DEFAULT] {
                fuse_with(FusionRule::RobustWaypointMean, params, 0.01, &all, &mut f).unwrap();
                assert!(f[0] >= 1.0, "{params}, {liars} liars: {f:?}");
            }
        }
        // The gate leaves the liar out: it contradicts the ego where both know.
        assert_eq!(
            consistent(RobustParams::DEFAULT, &[&ego, &liar]),
            vec![true, false]
        );
    }

    #[test]
    fn the_gate_drops_an_inverted_liar_and_keeps_an_honest_warning() {
        // The ego knows waypoint 0 is clear and not waypoint 1 (off its raster); an honest peer
        // agrees at 0 and warns at 1; an inverted liar claims 0 is lethal and 1 clear.
        let unknown = CostParams::default().unknown_cost;
        let ego = reply(&[0.0, unknown], &[0.1, MAX_ENTROPY], 2);
        let honest = reply(&[0.0, 1.0], &[0.2, 0.0], 2);
        let inverted = reply(&[1.0, 0.0], &[0.0, 0.0], 2);
        let p = RobustParams::DEFAULT;
        let all = [&ego, &honest, &inverted];
        assert_eq!(consistent(p, &all), vec![true, true, false]);
        let mut f = [0f32; 1];
        fuse_with(FusionRule::RobustWaypointMean, p, 0.01, &all, &mut f).unwrap();
        let mut honest_only = [0f32; 1];
        fuse(
            FusionRule::WaypointWeightedMean,
            0.01,
            &[&ego, &honest],
            &mut honest_only,
        )
        .unwrap();
        assert_eq!(f, honest_only);
        assert!(f[0] >= 1.0, "the warning stands: {f:?}");
        fuse(FusionRule::WaypointWeightedMean, 0.01, &all, &mut f).unwrap();
        assert!(f[0] < 1.0, "today's mean lets the liar halve it: {f:?}");
    }

    #[test]
    fn robust_fusion_of_the_ego_alone_is_the_waypoint_mean() {
        let unknown = CostParams::default().unknown_cost;
        let ego = reply(
            &[0.3, 1.0, unknown, 0.0, 0.7, 0.2],
            &[0.5, 0.0, MAX_ENTROPY, 1.0, 0.05, 0.9],
            3,
        );
        let (mut a, mut b) = ([0f32; 2], [0f32; 2]);
        fuse(FusionRule::WaypointWeightedMean, 0.01, &[&ego], &mut a).unwrap();
        fuse(FusionRule::RobustWaypointMean, 0.01, &[&ego], &mut b).unwrap();
        assert_eq!(a, b);
        // Without gate and floor it is the waypoint mean with peers too.
        let peer = reply(&[0.0, 0.0, 1.0, 0.5, 0.5, 0.5], &[0.0; 6], 3);
        fuse(
            FusionRule::WaypointWeightedMean,
            0.01,
            &[&ego, &peer],
            &mut a,
        )
        .unwrap();
        fuse_with(
            FusionRule::RobustWaypointMean,
            RobustParams::OFF,
            0.01,
            &[&ego, &peer],
            &mut b,
        )
        .unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn robust_parameters_parse() {
        let p: RobustParams = "gate=0.3,floor=0.5".parse().unwrap();
        assert_eq!((p.gate, p.floor), (0.3, 0.5));
        let p: RobustParams = "gate=inf".parse().unwrap();
        assert_eq!(
            (p.gate, p.floor),
            (f32::INFINITY, RobustParams::DEFAULT.floor)
        );
        assert_eq!(p.to_string().parse::<RobustParams>().unwrap(), p);
        for bad in ["gate", "gate=-1", "floor=2", "trust=1"] {
            assert!(bad.parse::<RobustParams>().is_err(), "{bad}");
        }
    }

    #[test]
    fn rank_tolerance_takes_near_ties_in_dictionary_order() {
        let scores = [0.5, 0.1, 0.3, f32::NAN, 0.05, 2.0];
        assert_eq!(rank_within(&scores, 0.0), vec![4, 1, 2, 0, 5, 3]);
        // Within 0.3 of the best (0.05): 0.1, 0.3, 0.05 → index order 1, 2, 4.
        assert_eq!(rank_within(&scores, 0.3), vec![1, 2, 4, 0, 5, 3]);
        // An infinite tolerance is the dictionary order, NaN still last.
        assert_eq!(rank_within(&scores, f32::INFINITY), vec![0, 1, 2, 4, 5, 3]);
        assert!(rank_within(&[], 1.0).is_empty());
    }

    #[test]
    fn one_contributor_with_zero_entropy_ranks_by_summed_cost() {
        let r = reply(&[0.3, 0.3, 0.1, 0.0, 0.9, 0.0], &[0.0; 6], 2);
        for rule in FusionRule::ALL {
            let p = plan(rule, rule.default_epsilon(), 0.0, std::slice::from_ref(&r)).unwrap();
            assert_eq!(p.ranking, vec![1, 0, 2], "{rule}");
            assert_eq!(p.best(), Some(1));
            assert_eq!(p.top_k(2), &[1, 0]);
            assert_eq!(p.top_k(9), &[1, 0, 2]);
        }
    }

    #[test]
    fn ranking_is_stable_under_ties_and_puts_nan_last() {
        assert_eq!(rank(&[1.0, 0.0, 1.0, 0.0, -0.0]), vec![1, 3, 4, 0, 2]);
        assert_eq!(
            rank(&[f32::NAN, 2.0, f32::NAN, f32::INFINITY, -1.0]),
            vec![4, 1, 3, 0, 2]
        );
        assert_eq!(rank(&[-f32::NAN, 0.0]), vec![1, 0]);
        assert_eq!(rank(&[5.0; 6]), (0..6).collect::<Vec<_>>());
        assert!(rank(&[]).is_empty());
    }

    #[test]
    fn rules_parse_by_name_and_bad_input_is_refused() {
        for rule in FusionRule::ALL {
            assert_eq!(rule.name().parse::<FusionRule>().unwrap(), rule);
            assert_eq!(rule.to_string(), rule.name());
        }
        assert!(matches!(
            "sum".parse::<FusionRule>(),
            Err(Error::UnknownFusionRule(_))
        ));
        let a = reply(&[0.0; 4], &[0.0; 4], 2);
        let b = reply(&[0.0; 6], &[0.0; 6], 2);
        let mut f = [0f32; 2];
        assert!(matches!(
            fuse(FusionRule::SumCostOverEntropy, 0.01, &[&a, &b], &mut f),
            Err(Error::FusionShape(_))
        ));
        let none: [&Reply; 0] = [];
        assert_eq!(
            fuse(FusionRule::SumCostOverEntropy, 0.01, &none, &mut f),
            Err(Error::NoContributions)
        );
    }

    /// The whole exchange on one-hot forecasts: the ego sees nothing ahead, a peer sees a
    /// crosser beyond the ego's raster; with the peer's reply the ego's plan avoids it.
    #[test]
    fn a_peers_reply_moves_the_ego_off_a_collision_course() {
        use crate::costmap::{CostParams, Occupancy};
        use crate::dictionary::{Dictionary, DictionaryParams, Limits};
        use crate::distance::DistanceTransform;
        use crate::exclusion::SelfExclusion;
        use crate::forecast::Forecast;
        use crate::sampling::{Maps, Responder, sample_reply};
        use mate_wire::defaults::{FRAME_DT, T_FUTURE};
        use mate_wire::{BevGrid, Class, Pose2};

        let grid = BevGrid::default();
        let cells = grid.cells();
        let dict = Dictionary::new(DictionaryParams {
            initial_speed: 12.5,
            limits: Limits::default(),
            substeps: 4,
        })
        .unwrap();
        let ego = Pose2::new(0.0, 0.0, 0.0);
        let peer = Pose2::new(30.0, 8.0, -1.2);
        // World: the ego drives along +x; a crosser reaches (25, 0) at 2 s, heading −y.
        let crosser = |tau: f64| Pose2::new(25.0, 8.0 * (2.0 - tau), -std::f64::consts::FRAC_PI_2);
        let labels = |who: &Pose2, with_crosser: bool| {
            let mut l = vec![Class::Null as u8; T_FUTURE * cells];
            for t in 0..T_FUTURE {
                let tau = (t + 1) as f64 * FRAME_DT;
                let frame = &mut l[t * cells..(t + 1) * cells];
                let me = if who == &ego {
                    Pose2::new(12.5 * tau, 0.0, 0.0)
                } else {
                    *who
                };
                grid.fill_box(&me.relative_to(who), 4.5, 1.8, Class::Ego as u8, frame);
                if with_crosser {
                    grid.fill_box(
                        &crosser(tau).relative_to(who),
                        4.5,
                        1.8,
                        Class::Allo as u8,
                        frame,
                    );
                }
                if who != &ego {
                    // The peer also sees the ego, as allo.
                    grid.fill_box(
                        &Pose2::new(12.5 * tau, 0.0, 0.0).relative_to(who),
                        4.5,
                        1.8,
                        Class::Allo as u8,
                        frame,
                    );
                }
            }
            Forecast::from_labels(grid, &l).unwrap()
        };
        let mut edt = DistanceTransform::new();
        let exclusion = SelfExclusion::default();
        let params = CostParams::default();
        // The ego's raster (24 m ahead) does not reach the crosser's path at x = 25 m.
        let own = Maps::build(
            &labels(&ego, true),
            params,
            exclusion.own_occupancy(),
            &mut edt,
        )
        .unwrap();
        let mut own_reply = Reply::new(0, 0);
        sample_reply(&dict, &ego, &ego, &own, &mut own_reply);
        let mut responder = Responder::new();
        let mut peer_reply = |with_crosser: bool| {
            let served = Maps::build(
                &labels(&peer, with_crosser),
                params,
                Occupancy::EgoAndAllo,
                &mut edt,
            )
            .unwrap();
            let mut r = Reply::new(0, 0);
            responder.reply(&dict, &ego, &peer, &served, &exclusion, &mut r);
            r
        };
        let (quiet, warning) = (peer_reply(false), peer_reply(true));
        // Closest approach of a candidate's centre to the crosser's, metres.
        let miss = |i: usize| {
            dict.trajectory(i)
                .iter()
                .map(|w| w.pose.distance(&crosser(w.time_s)))
                .fold(f64::INFINITY, f64::min)
        };
        assert!(miss(0) < 1.0, "keep speed meets the crosser");
        for rule in FusionRule::ALL {
            let eps = rule.default_epsilon();
            let before = plan(rule, eps, 0.0, &[&own_reply, &quiet]).unwrap();
            let after = plan(rule, eps, 0.0, &[&own_reply, &warning]).unwrap();
            let rank_of = |p: &Plan| p.ranking.iter().position(|&i| i == 0).unwrap();
            let (b, a) = (rank_of(&before), rank_of(&after));
            // Keep speed ends in the bottom 30 of 80. Under eq. 6 it starts there without the
            // warning (its far waypoints are off both rasters, which eq. 6 charges), so only
            // the means must move it down.
            assert!(a >= 50, "{rule}: keep speed ranked {b} → {a}");
            assert!(a > b || b >= 50, "{rule}: keep speed ranked {b} → {a}");
            // Clear of the crosser: its half-length plus the ego's half-width is 3.15 m, and
            // the cost is 0 from d_safe = 2 m off its box.
            for &i in after.top_k(5) {
                assert!(
                    miss(i) > 3.4,
                    "{rule}: candidate {i} in the top 5 passes {} m from the crosser",
                    miss(i)
                );
            }
        }
    }
}
