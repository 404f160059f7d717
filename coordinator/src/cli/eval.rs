//! `coordinator eval` (the suites with every planner, and its comparisons) and
//! `coordinator explain` (one instance's decisions).

use super::record;
use anyhow::{Context, Result, bail};
use mate_cli::interrupt;
use mate_cli::{
    EpisodeArgs, ModelArgs, PlannerArgs, ScenarioArg, ScenariosArg, parse_non_negative,
    parse_safe_distance,
};
use mate_eval as eval;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// One family per file, e.g. scenarios/ for all of them.
    #[command(flatten)]
    scenarios: ScenariosArg,
    #[arg(long, default_value = "results")]
    out: PathBuf,
    #[command(flatten)]
    model: ModelArgs,
    /// What every planner that forecasts plans with: the network (--model), the kinematic
    /// roll-out of each vehicle's own lidar tracks, or the two combined (agent/src/forecasters.rs).
    #[arg(long, value_enum, default_value_t)]
    forecaster: mate_agent::forecasters::ForecasterKind,
    /// Episodes evaluated in parallel.
    #[arg(long, default_value_t = 2, value_parser = mate_cli::parse_positive)]
    threads: usize,
    /// The reference oracles' d_safe, metres. Default 1.25 (mate_sim::scoring::ORACLE_COST).
    /// For checking how strong the reference is with another cost; the tables are for the
    /// default.
    #[arg(long, value_parser = parse_safe_distance)]
    oracle_safe_distance: Option<f32>,
    /// The reference oracles' footprint offset, metres. Default 1.5 (ORACLE_COST).
    #[arg(long, value_parser = parse_non_negative)]
    oracle_footprint_offset: Option<f64>,
    /// Where the exchange cache lives: DIR/<family>/cache holds every episode's replies and
    /// collision truth, which no fusion rule, tolerance or link setting changes; a run with
    /// other such settings (and another --out) replays them instead of forecasting again.
    /// Default: --out. 1.4 GB for the three shipped suites.
    #[arg(long, value_name = "DIR", conflicts_with = "no_cache")]
    cache: Option<PathBuf>,
    /// Run without the exchange cache: neither read nor write it.
    #[arg(long)]
    no_cache: bool,
    /// Evaluate once per value of one scenario field, e.g. `conditions.link.loss=0,0.1,0.3`:
    /// each point is a `--set` with its store in OUT/conditions/<KEY>=<V>/, and
    /// OUT/conditions/<family>/<KEY>.md|csv|png puts the largest n_com against the value.
    /// Link conditions, and a point equal to a run already cached, replay the exchange cache;
    /// any other point computes (and caches) its exchanges.
    /// Given several times with as many values each, the fields vary together (point i sets
    /// every key's i-th value; tables OUT/conditions/<family>/<KEY1>+<KEY2>.*).
    #[arg(long, value_name = "KEY=V1,V2,...")]
    sweep: Vec<eval::sweep::Sweep>,
    /// Evaluate once per reply encoding (see --reply-encoding), e.g.
    /// `f32,q8+zstd,q4+zstd`: each with its store in OUT/encodings/<E>/, replaying one exchange
    /// cache; OUT/encodings/<family>.md|csv puts each encoding's bytes per reply and top-1 at
    /// the largest n_com against the first's, paired on the same instances.
    #[arg(
        long,
        value_name = "E1,E2,...",
        value_delimiter = ',',
        conflicts_with = "sweep"
    )]
    compare_encodings: Vec<mate_planner::ReplyEncoding>,
    /// Lying peers (exchange/src/lie.rs): for each number of liars, e.g. `0,1,2,4`, and each
    /// mode of --lie, make that many communicating vehicles lie and fuse with today's rule
    /// (--fusion), the robust rule (--robust) and the ego's own map, paired on the same
    /// instances at the largest n_com, replaying one exchange cache; writes
    /// OUT/liars/<family>.md|csv (and the plain evaluation in OUT/liars/plain/).
    #[arg(
        long,
        value_name = "K1,K2,...",
        value_delimiter = ',',
        conflicts_with_all = ["sweep", "compare_encodings"]
    )]
    compare_liars: Vec<usize>,
    /// Closed loop (eval/src/closed_loop.rs): every planner (mate, paper-eq6, ego-only,
    /// perfect-forecast, keep-speed and the oracle) drives each suite episode at every n_com,
    /// each communicating mobile vehicle executing the first frame of its top-1 plan; the
    /// others `non-reactive`ly replay their ground truth, keep their routes `reactive`ly, or
    /// keep them reactively `reserving` their conflict zones first (traffic that does not jam).
    /// Resumable; writes OUT/closed-loop-<OTHERS>/<family>/ (drive.md|csv, paired.md|csv,
    /// score_vs_ncom.png, success_vs_ncom.png, at_fault_vs_ncom.png, and paths.png: the first
    /// seed driven by mate at the largest n_com). Each driver is scored per episode: its
    /// collision's nuPlan class and fault, success, progress, time-to-collision, comfort and
    /// nuPlan's driving score (sim-server/src/drive/mod.rs).
    #[arg(
        long,
        value_name = "OTHERS",
        conflicts_with_all = ["sweep", "compare_encodings", "compare_liars"]
    )]
    closed_loop: Option<mate_sim::drive::Others>,
    /// With --closed-loop: whether every driver, whatever its planner, takes the candidate
    /// that leads back to its route among its near ties (`prefer`, as `agent run` does), or
    /// the ablation `off`: each planner's ranking alone. `off` writes
    /// OUT/closed-loop-<OTHERS>-route-off/.
    #[arg(
        long,
        value_name = "RULE",
        default_value_t = mate_exchange::choice::RouteRule::Prefer,
        requires = "closed_loop"
    )]
    route_rule: mate_exchange::choice::RouteRule,
    /// With --closed-loop: drive each planner in an episode of its own instead of sharing
    /// the frames in which every planner's drivers chose alike. The outcomes are the same;
    /// it is slower, and there to measure what sharing saves.
    #[arg(long, requires = "closed_loop")]
    unshared_frames: bool,
    /// Instead of evaluating, record these seeds of every family for the Rerun viewer, e.g.
    /// `0,7`: one OUT/<family>/recordings/<family>-seed-<S>.rrd each, the episode open-loop
    /// with the world, each ego's lidar, forecast, cost and entropy maps, the exchange with
    /// its bytes, the candidates by fused cost and the collisions (docs/record.md). Needs a
    /// coordinator built with `--features record`.
    #[arg(
        long,
        value_name = "SEEDS",
        value_delimiter = ',',
        conflicts_with_all = ["sweep", "compare_encodings", "compare_liars", "closed_loop"]
    )]
    record: Vec<u64>,
    /// With --compare-liars: the lie modes, e.g. `free,inverted` (default: all four).
    #[arg(
        long = "lie",
        value_name = "MODES",
        value_delimiter = ',',
        requires = "compare_liars"
    )]
    lie_modes: Vec<mate_exchange::lie::LieMode>,
    /// With --compare-liars: parameters of the robust rule `robust-waypoint-mean` to measure,
    /// `gate=G,floor=F` (repeatable; default its own, planner/src/fusion.rs `RobustParams`).
    #[arg(long, value_name = "gate=G,floor=F", requires = "compare_liars")]
    robust: Vec<mate_planner::fusion::RobustParams>,
    #[command(
        flatten,
        next_help_heading = "Episodes (default: each file's suite; --episodes N runs its first N seeds, --seed S starts at S, for tuning on seeds the tables never use)"
    )]
    episodes: EpisodeArgs,
    #[command(flatten, next_help_heading = "The `mate` planner")]
    planner: PlannerArgs,
}

#[derive(Debug, clap::Args)]
pub struct ExplainArgs {
    #[command(flatten)]
    scenario: ScenarioArg,
    /// Episode seed (`seed` in OUT/<family>/episodes.jsonl).
    #[arg(long)]
    seed: u64,
    /// Perception frame of the instance (`frame` there).
    #[arg(long)]
    frame: u32,
    /// The planning vehicle (`vehicle` there); default: the designed ego, the first of the
    /// communicating order.
    #[arg(long)]
    vehicle: Option<u32>,
    /// The n_com to show; default: the largest of the file's sweep.
    #[arg(long)]
    n_com: Option<usize>,
    #[command(flatten)]
    model: ModelArgs,
    #[command(flatten, next_help_heading = "The `mate` planner")]
    planner: PlannerArgs,
}

pub async fn explain_cmd(a: ExplainArgs) -> Result<()> {
    let key = eval::explain::InstanceKey {
        frame: a.frame,
        vehicle: a.vehicle,
    };
    let text = tokio::task::spawn_blocking(move || {
        eval::explain::explain(
            &a.scenario.scenario,
            &a.scenario.sets,
            &a.model.model,
            a.planner.config(),
            a.seed,
            key,
            a.n_com,
        )
    })
    .await??;
    print!("{text}");
    Ok(())
}

/// `--oracle-safe-distance` and `--oracle-footprint-offset` over ORACLE_COST.
fn oracle_cost(a: &EvalArgs) -> Result<mate_planner::CostParams> {
    let mut cost = mate_sim::scoring::ORACLE_COST;
    cost.safe_distance = a.oracle_safe_distance.unwrap_or(cost.safe_distance);
    if let Some(o) = a.oracle_footprint_offset {
        cost.footprint_offset = o as f32;
    }
    // The flags are checked where they are parsed; this guards the constant they start from.
    cost.validate().context("mate_sim::scoring::ORACLE_COST")?;
    Ok(cost)
}

pub fn eval_cmd(a: EvalArgs) -> Result<()> {
    let scenarios = a
        .scenarios
        .files()
        .context("reading the scenario directories")?;
    if scenarios.is_empty() {
        bail!("no scenario files in {:?}", a.scenarios.scenarios);
    }
    if a.forecaster.uses_network() && !a.model.model.exists() {
        bail!("--model {}: no such file", a.model.model.display());
    }
    let opts = eval::EvalOptions {
        scenarios,
        out: a.out.clone(),
        model: a.model.model.clone(),
        forecaster: a.forecaster,
        episodes: a.episodes.episodes,
        first_seed: a.episodes.seed,
        threads: a.threads,
        planner: a.planner.config(),
        oracle_cost: oracle_cost(&a)?,
        cache: (!a.no_cache).then(|| a.cache.clone().unwrap_or_else(|| a.out.clone())),
        sets: a.scenarios.sets.clone(),
        share_frames: !a.unshared_frames,
    };
    let started = Instant::now();
    let progress = &mut |l: &str| eprintln!("{l}");
    let stop = &interrupt::requested;
    let mode = EvalMode::of(&a)?;
    let what = mode.name();
    let dir = match mode {
        EvalMode::Record(seeds) => return record::record_seeds(&opts, &seeds, progress),
        EvalMode::ClosedLoop(rules) => {
            for f in &eval::closed_loop::evaluate(&opts, rules, stop, progress)? {
                println!(
                    "\n## {}: closed loop, {rules} (seeds {}–{})\n\n{}\n{}",
                    f.family,
                    f.seeds[0],
                    f.seeds[1],
                    f.drive_table().markdown(),
                    f.paired_table().markdown()
                );
            }
            a.out.join(rules.dir_name())
        }
        EvalMode::Sweep(sweep) => {
            for f in &eval::sweep::run(&opts, &sweep, stop, progress)? {
                println!(
                    "\n## {}: {} at the largest n_com\n\n{}",
                    f.family,
                    sweep.title(),
                    eval::sweep::table(&sweep.title(), &f.points).markdown()
                );
            }
            a.out.join("conditions")
        }
        EvalMode::Liars(spec) => {
            for f in &eval::liars::run(&opts, &spec, stop, progress)? {
                println!(
                    "\n## {}: lying peers at n_com = {}\n\n{}",
                    f.family,
                    f.n_com,
                    eval::liars::table(f).markdown()
                );
            }
            a.out.join("liars")
        }
        EvalMode::Encodings(encodings) => {
            for f in &eval::encodings::run(&opts, &encodings, stop, progress)? {
                println!(
                    "\n## {}: reply encodings at the largest n_com\n\n{}",
                    f.family,
                    eval::encodings::table(&f.points).markdown()
                );
            }
            a.out.join("encodings")
        }
        EvalMode::Suites => {
            for r in &eval::evaluate(&opts, stop, progress)? {
                println!(
                    "\n## {} (seeds {}..={}, {} episodes)\n\n{}\n{}\n{}",
                    r.family,
                    r.seeds[0],
                    r.seeds[1],
                    r.episodes,
                    r.collision_table().markdown(),
                    r.ablation_table().markdown(),
                    r.forecast_table().markdown()
                );
            }
            a.out.clone()
        }
    };
    eprintln!(
        "{what} took {:.0} s; tables in {}",
        started.elapsed().as_secs_f64(),
        dir.display()
    );
    Ok(())
}

/// What `coordinator eval` does: the suites, or one of its comparisons. The flags that pick
/// one conflict with each other (clap refuses two), so at most one is set.
enum EvalMode {
    Suites,
    ClosedLoop(eval::drive::DriveRules),
    Sweep(eval::sweep::Joint),
    Liars(eval::liars::LiarSpec),
    Encodings(Vec<mate_planner::ReplyEncoding>),
    Record(Vec<u64>),
}

impl EvalMode {
    fn of(a: &EvalArgs) -> Result<Self> {
        Ok(if !a.record.is_empty() {
            Self::Record(a.record.clone())
        } else if let Some(others) = a.closed_loop {
            Self::ClosedLoop(eval::drive::DriveRules {
                others,
                route: a.route_rule,
            })
        } else if !a.sweep.is_empty() {
            let sweep = eval::sweep::Joint::new(a.sweep.clone()).map_err(anyhow::Error::msg)?;
            Self::Sweep(sweep)
        } else if !a.compare_liars.is_empty() {
            Self::Liars(liar_spec(a))
        } else if !a.compare_encodings.is_empty() {
            Self::Encodings(a.compare_encodings.clone())
        } else {
            Self::Suites
        })
    }

    /// For the closing line.
    fn name(&self) -> &'static str {
        match self {
            Self::Suites => "evaluation",
            Self::ClosedLoop(_) => "closed loop",
            Self::Sweep(_) => "sweep",
            Self::Liars(_) | Self::Encodings(_) => "comparison",
            Self::Record(_) => "recording",
        }
    }
}

/// `--compare-liars` with `--lie` and `--robust`, their defaults filled in.
fn liar_spec(a: &EvalArgs) -> eval::liars::LiarSpec {
    eval::liars::LiarSpec {
        counts: a.compare_liars.clone(),
        modes: if a.lie_modes.is_empty() {
            mate_exchange::lie::LieMode::ALL.to_vec()
        } else {
            a.lie_modes.clone()
        },
        robust: if a.robust.is_empty() {
            vec![mate_planner::fusion::RobustParams::DEFAULT]
        } else {
            a.robust.clone()
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Cli, Command};
    use clap::Parser;

    #[test]
    fn bad_oracle_flags_are_refused_by_name() {
        for (flag, bad) in [
            ("--oracle-safe-distance", "0.2"),
            ("--oracle-safe-distance", "NaN"),
            ("--oracle-footprint-offset", "-1"),
        ] {
            let arg = format!("{flag}={bad}");
            let e = Cli::try_parse_from(["coordinator", "eval", "scenarios/", arg.as_str()])
                .err()
                .unwrap();
            assert!(e.to_string().contains(flag), "{arg}: {e}");
        }
        let Command::Eval(a) = Cli::try_parse_from([
            "coordinator",
            "eval",
            "scenarios/",
            "--oracle-safe-distance",
            "1.5",
            "--oracle-footprint-offset",
            "0",
        ])
        .unwrap()
        .command
        else {
            panic!("not eval")
        };
        let cost = oracle_cost(&a).unwrap();
        assert_eq!((cost.safe_distance, cost.footprint_offset), (1.5, 0.0));
    }
}
