//! `coordinator explain`: why each planner chose what it chose on one planning instance. For
//! every planner it shows the best candidates by fused cost and whether they collide, and, per
//! contributor (the ego's own map, then each peer heard), what that contributor reported for
//! the chosen candidate and for keeping speed: where a peer's confident "free" overrides the
//! ego's caution, this shows it. The decisions are read off the very stages that score the
//! instance in `coordinator eval` ([`decisions`]).

use super::engine::{Engine, EngineError, Instance};
use super::planner::Planner;
use crate::error::{EvalError, Result};
use mate_planner::entropy::MAX_ENTROPY;
use mate_planner::{Plan, PlannerConfig, Reply};
use std::fmt::Write;
use std::ops::ControlFlow;
use std::path::Path;
use std::sync::Arc;

/// Runs episode `seed` of `scenario` up to the instance and renders its decisions at `n_com`
/// (default: the largest of the file's sweep).
pub fn explain(
    scenario: &Path,
    sets: &[mate_scenario::Override],
    model: &Path,
    planner: PlannerConfig,
    seed: u64,
    key: InstanceKey,
    n_com: Option<usize>,
) -> Result<String> {
    let sc = mate_cli::load_with(scenario, sets)?;
    let sweep = sc.communication.n_com.clone();
    let n = n_com
        .or(sweep.iter().copied().max())
        .ok_or_else(|| EvalError::Unsupported("the scenario has no n_com".into()))?;
    if !sweep.contains(&n) {
        return Err(EvalError::Unsupported(format!(
            "--n-com {n}: not in {}'s sweep {sweep:?}",
            scenario.display()
        )));
    }
    let forecaster =
        mate_agent::Forecaster::load(model, mate_agent::forecaster::ForecastShape::of(&sc))?;
    let engine = Engine::new(
        sc.clone(),
        sweep,
        Arc::new(forecaster),
        planner,
        mate_sim::scoring::ORACLE_COST,
    )?;
    let decisions: Vec<Decision> = decisions(&engine, seed, key)?
        .into_iter()
        .filter(|d| d.n_com == n)
        .collect();
    let vehicle = key
        .vehicle
        .map_or("the designed ego".to_string(), |v| format!("vehicle {v}"));
    let Some(mate) = decisions.first() else {
        return Err(EvalError::Unsupported(format!(
            "{vehicle} does not plan at frame {} of seed {seed} with n_com {n} (a `coordinator \
             eval` run lists its instances in OUT/{}/episodes.jsonl)",
            key.frame, sc.name
        )));
    };
    let heard = mate.contributors.len().saturating_sub(1);
    let title = format!(
        "{} seed {seed}, frame {}, {vehicle}, n_com {n}, peers heard: {heard}",
        sc.name, key.frame
    );
    Ok(render(&title, &decisions))
}

/// The instance to explain: the vehicle (a scenario agent id) planning at `frame`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct InstanceKey {
    pub frame: u32,
    /// None: the first of the communicating order (the designed ego).
    pub vehicle: Option<u32>,
}

impl InstanceKey {
    fn is(&self, i: &Instance) -> bool {
        i.frame == self.frame as usize
            && match self.vehicle {
                Some(v) => i.vehicle == v as usize,
                None => i.slot == 0,
            }
    }
}

/// Every planner's decision at every n_com on instance `key` of episode `seed`, running the
/// episode only up to it; empty when that vehicle does not plan at that frame.
pub fn decisions(
    engine: &Engine,
    seed: u64,
    key: InstanceKey,
) -> Result<Vec<Decision>, EngineError> {
    let mut decisions = Vec::new();
    engine.run(seed, &mut |i| {
        if key.is(i) {
            decisions = Decision::all(i);
            return ControlFlow::Break(());
        }
        if i.frame > key.frame as usize {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    })?;
    Ok(decisions)
}

/// What one contributor reported for one candidate, over its waypoints.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Report {
    pub mean_cost: f32,
    pub mean_entropy: f32,
    /// Waypoints outside the contributor's raster (U = ln 3), which the fusion counts only
    /// where nobody knows them.
    pub unknown: usize,
}

impl Report {
    fn of(reply: &Reply, candidate: usize) -> Self {
        let w = reply.waypoints();
        let span = candidate * w..(candidate + 1) * w;
        let (cost, entropy) = (&reply.cost()[span.clone()], &reply.entropy()[span]);
        Self {
            mean_cost: cost.iter().sum::<f32>() / w as f32,
            mean_entropy: entropy.iter().sum::<f32>() / w as f32,
            unknown: entropy.iter().filter(|&&u| u >= MAX_ENTROPY).count(),
        }
    }
}

/// A candidate as a decision shows it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ranked {
    pub index: usize,
    /// Fused cost F.
    pub score: f32,
    pub collides: bool,
    /// Longitudinal acceleration, m/s², and turn fraction (+ left) of its manoeuvre.
    pub accel: f64,
    pub turn: f64,
}

/// One planner's decision on the instance at one n_com.
#[derive(Clone, Debug, PartialEq)]
pub struct Decision {
    pub n_com: usize,
    pub planner: Planner,
    /// The best candidates, best first (the first is the plan).
    pub best: Vec<Ranked>,
    /// Keeping speed, candidate 0: what the rank tolerance falls back to.
    pub keep: Ranked,
    /// Per contributor, in fusion order: who, and its report on the plan and on keeping speed.
    pub contributors: Vec<(String, Report, Report)>,
}

/// How many of the best candidates a decision lists.
const SHOWN: usize = 5;

impl Decision {
    /// Every planner's decision at every n_com of instance `i`, in sweep and [`Planner::ALL`]
    /// order.
    fn all(i: &Instance) -> Vec<Self> {
        let name = |slot: usize| {
            let v = i.episode.comm()[slot];
            let group = &i.episode.gt().agents[v].group;
            if slot == i.slot {
                format!("own map, {group} (vehicle {v})")
            } else {
                format!("{group} (vehicle {v})")
            }
        };
        let mut out = Vec::new();
        for fused in i.fused.iter().flatten() {
            for (planner, plan) in fused.plans.iter() {
                let Some(plan) = plan else { continue };
                let contributors: Vec<(String, &Reply)> = i
                    .exchange
                    .contributions(planner, fused.heard)
                    .into_iter()
                    .map(|c| (name(c.slot), c.reply))
                    .collect();
                out.push(Self::new(fused.n_com, planner, plan, i, &contributors));
            }
        }
        out
    }

    /// `planner`'s decision from its `fused` plan on instance `i`; `contributors` named, in
    /// fusion order.
    fn new(
        n_com: usize,
        planner: Planner,
        fused: &Plan,
        i: &Instance,
        contributors: &[(String, &Reply)],
    ) -> Self {
        let ranked = |index: usize| {
            let m = i.dict.maneuver(index);
            Ranked {
                index,
                score: fused.scores[index],
                collides: i.truth.collides[index],
                accel: m.accel,
                turn: m.turn,
            }
        };
        let plan = fused.ranking[0];
        Self {
            n_com,
            planner,
            best: fused
                .ranking
                .iter()
                .take(SHOWN)
                .map(|&i| ranked(i))
                .collect(),
            keep: ranked(0),
            contributors: contributors
                .iter()
                .map(|(name, r)| (name.clone(), Report::of(r, plan), Report::of(r, 0)))
                .collect(),
        }
    }
}

/// The decisions at one n_com as text: a table of the plans, then the contributors' reports.
pub fn render(title: &str, decisions: &[Decision]) -> String {
    let mut out = format!("{title}\n\n");
    let mark = |c: &Ranked| if c.collides { " X" } else { "" };
    let _ = writeln!(
        out,
        "{:<17} {:>5} {:>6} {:>5} {:>8}  {:>12}  best {SHOWN}, F (X collides)",
        "planner", "plan", "accel", "turn", "F", "keep speed F"
    );
    for d in decisions {
        let plan = &d.best[0];
        let best: Vec<String> = d
            .best
            .iter()
            .map(|c| format!("{}:{:.3}{}", c.index, c.score, mark(c)))
            .collect();
        let _ = writeln!(
            out,
            "{:<17} {:>5} {:>6.1} {:>5.2} {:>6.3}{:<2}  {:>10.3}{:<2}  {}",
            d.planner.name(),
            plan.index,
            plan.accel,
            plan.turn,
            plan.score,
            mark(plan),
            d.keep.score,
            mark(&d.keep),
            best.join(" ")
        );
    }
    let _ = writeln!(
        out,
        "\nper contributor, over the plan's waypoints | keep speed's: mean cost, mean entropy \
         (nats), waypoints outside its raster"
    );
    for d in decisions {
        for (name, plan, keep) in &d.contributors {
            let _ = writeln!(
                out,
                "{:<17} {:<28} {:.2} {:.2} {:>2} | {:.2} {:.2} {:>2}",
                d.planner.name(),
                name,
                plan.mean_cost,
                plan.mean_entropy,
                plan.unknown,
                keep.mean_cost,
                keep.mean_entropy,
                keep.unknown
            );
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_report_averages_one_candidates_waypoints_and_counts_the_unknown() {
        let (n, w) = (2, 3);
        let cost = vec![0.0, 0.0, 0.0, 0.2, 0.4, 0.5];
        let entropy = vec![0.0, 0.0, 0.0, 0.3, 0.6, MAX_ENTROPY];
        let reply = Reply::from_parts(n, w, cost, entropy).unwrap();
        let r = Report::of(&reply, 1);
        assert!((r.mean_cost - 1.1 / 3.0).abs() < 1e-6);
        assert!((r.mean_entropy - (0.9 + MAX_ENTROPY) / 3.0).abs() < 1e-6);
        assert_eq!(r.unknown, 1);
        assert_eq!(Report::of(&reply, 0).unknown, 0);
    }
}
