//! `coordinator run`: one scenario's n_com sweep, distributed (a router, the sim-server and one
//! agent process per communicating vehicle, [`crate::launch`]) or in this process
//! (`mate_eval::reference`), summarised into `DIR/summary.json`.

use crate::launch::{self, LaunchConfig};
use crate::summary::{ConfigSummary, PlannerSettings, RunMode, Summary};
use anyhow::{Context, Result};
use mate_agent::vehicle::VehicleConfig;
use mate_eval::reference;
use mate_net::NetSettings;
use mate_scenario::Scenario;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// What to run, resolved against the scenario file.
pub struct RunOptions {
    pub scenario_file: PathBuf,
    /// `--set` overrides, already applied to `scenario`; the children apply them too.
    pub sets: Vec<mate_scenario::Override>,
    pub scenario: Scenario,
    /// Episode e uses seed `seed + e`.
    pub seed: u64,
    pub episodes: usize,
    /// n_com values, each at most the scenario's vehicles that may communicate.
    pub sweep: Vec<usize>,
    /// `summary.json`, one `serve-n<N>.json` per n_com and, distributed, the agents' reports
    /// `agents-n<N>.json`.
    pub out: PathBuf,
    pub model: PathBuf,
    /// What the agents plan with; `--forecaster` is already in `agent_args`.
    pub forecaster: mate_agent::forecasters::ForecasterKind,
    pub vehicle: VehicleConfig,
    pub mode: RunMode,
    /// Every child's Zenoh session; without `connect` a router is embedded on a free loopback
    /// port.
    pub net: NetSettings,
    /// The planner's arguments, passed to every agent.
    pub agent_args: Vec<String>,
    /// The sim-server's arguments beyond the run's (`--closed-loop`, `--clock`).
    pub sim_args: Vec<String>,
    /// Where the `sim-server` and `agent` executables are.
    pub bin_dir: PathBuf,
    pub frame_deadline_ms: u64,
    pub query_deadline_ms: u64,
    /// The run's liars (`--liars K --lie MODE`), already in `agent_args`; recorded in the
    /// summary.
    pub lies: Option<mate_exchange::lie::Lies>,
    /// Authenticate every child, as this says, and hold it to its role (`mate_net::secure`):
    /// fresh credentials in `out/credentials`, and the embedded router's access control.
    pub secure: Option<mate_net::secure::Auth>,
    /// The run's flooders (`--flooders`), already in `agent_args`; recorded in the summary.
    pub flood: Option<crate::summary::Flood>,
    /// The run's stalled agents (`--stalled`), already in `agent_args`; recorded in the summary.
    pub stall: Option<crate::summary::Stall>,
    /// Closed loop (`mate_sim::drive`): how the vehicles that do not drive their plans behave.
    pub closed_loop: Option<mate_sim::drive::Others>,
    /// How many times each agent that fails during a distributed run is started again.
    pub max_restarts: u32,
}

/// Runs the sweep and writes `summary.json`. `stop` is polled: once it holds, the n_com in
/// flight ends early, keeping what it scored, and the summary says `interrupted`.
pub async fn run(
    opts: &RunOptions,
    stop: &dyn Fn() -> bool,
    progress: &mut dyn FnMut(&str),
) -> Result<Summary> {
    // Load the model once here, so that a missing or unusable file fails now, with the
    // agent's own message, and not in every child while the sim-server waits for them.
    let shape = mate_agent::forecasters::ForecastShape::of(&opts.scenario);
    let model =
        mate_agent::forecasters::open(opts.forecaster, &opts.model, shape).context("--model")?;
    let out = &opts.out;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let (configs, failure) = match opts.mode {
        RunMode::InProcess => (in_process(opts, model, stop, progress)?, None),
        RunMode::Distributed => {
            drop(model);
            distributed(opts, stop, progress).await?
        }
    };
    let summary = Summary {
        scenario: opts.scenario.name.clone(),
        sets: opts.sets.iter().map(ToString::to_string).collect(),
        seed: opts.seed,
        episodes: opts.episodes,
        mode: opts.mode,
        planner: PlannerSettings::new(&opts.model, &opts.vehicle)
            .with_lies(opts.lies)
            .with_forecaster(opts.forecaster),
        configs,
        interrupted: stop() || failure.is_some(),
        failure,
        secure: opts.secure.is_some() && opts.mode == RunMode::Distributed,
        flood: opts.flood,
        stall: opts.stall,
        closed_loop: opts.closed_loop,
    };
    write_json(&out.join("summary.json"), &summary)?;
    Ok(summary)
}

fn in_process(
    opts: &RunOptions,
    model: Arc<dyn mate_agent::vehicle::ForecastModel>,
    stop: &dyn Fn() -> bool,
    progress: &mut dyn FnMut(&str),
) -> Result<Vec<ConfigSummary>> {
    let mut configs = Vec::new();
    for &n in &opts.sweep {
        let started = Instant::now();
        let run = reference::Run {
            scenario: &opts.scenario,
            episodes: opts.episodes,
            seed: opts.seed,
            n_com: n,
            closed_loop: opts.closed_loop,
        };
        let report = reference::run_until(&run, &opts.vehicle, model.clone(), stop, progress)?;
        write_json(&opts.out.join(format!("serve-n{n}.json")), &report)?;
        configs.push(ConfigSummary::from_reports(
            &report,
            &[],
            started.elapsed().as_secs_f64(),
        ));
        if report.interrupted {
            break;
        }
    }
    Ok(configs)
}

/// The configs of the sweep, and why it ended early if a sim-server died.
async fn distributed(
    opts: &RunOptions,
    stop: &dyn Fn() -> bool,
    progress: &mut dyn FnMut(&str),
) -> Result<(Vec<ConfigSummary>, Option<String>)> {
    let credentials = match opts.secure {
        Some(auth) => {
            let agents = opts.sweep.iter().copied().max().unwrap_or(0) as u32;
            let dir = opts.out.join("credentials");
            Some(mate_net::secure::write_credentials(
                &dir,
                agents,
                auth,
                &[],
            )?)
        }
        None => None,
    };
    // The router lives as long as this binding.
    let (net, _router) = if opts.net.connect.is_empty() {
        let router = NetSettings {
            secure: credentials.clone(),
            ..opts.net.clone()
        };
        let (router, reach) = mate_net::loopback_router(&router)
            .await
            .context("the embedded router")?;
        let net = NetSettings {
            connect: reach.connect,
            ..opts.net.clone()
        };
        (net, Some(router))
    } else {
        (opts.net.clone(), None)
    };
    progress(&format!("router: {}", net.connect.join(", ")));
    let mut configs = Vec::new();
    for &n in &opts.sweep {
        if stop() {
            break;
        }
        let cfg = LaunchConfig {
            scenario: opts.scenario_file.clone(),
            sets: opts.sets.clone(),
            run: format!("r{}n{n}", std::process::id()),
            n_com: n,
            episodes: opts.episodes,
            seed: opts.seed,
            net_args: mate_cli::NetArgs::from(&net).to_args(),
            model: opts.model.clone(),
            bin_dir: opts.bin_dir.clone(),
            out_dir: opts.out.clone(),
            frame_deadline_ms: opts.frame_deadline_ms,
            query_deadline_ms: opts.query_deadline_ms,
            agent_args: opts.agent_args.clone(),
            sim_args: opts.sim_args.clone(),
            credentials: credentials.clone(),
            max_restarts: opts.max_restarts,
        };
        let outcome = launch::run(&cfg, stop, progress).await?;
        write_json(&opts.out.join(format!("agents-n{n}.json")), &outcome.agents)?;
        let mut c = ConfigSummary::from_reports(&outcome.serve, &outcome.agents, outcome.wall_s);
        c.restarts = outcome.restarts;
        if let Some(death) = outcome.sim_death {
            let at = death.last_frame;
            let why = format!(
                "the sim-server of n_com {n} died ({}); the summary holds every frame until \
                 episode {} frame {} (counted from 0)",
                death.status, at.episode, at.frame
            );
            progress(&why);
            configs.push(c);
            return Ok((configs, Some(why)));
        }
        if outcome.serve.interrupted {
            // Agents stopped by the same signal are not lost.
            configs.push(c);
            break;
        }
        for (slot, how) in &outcome.dead {
            progress(&format!("n_com {n}: agent {slot} lost ({how})"));
            if !c.lost_agents.contains(slot) {
                c.lost_agents.push(*slot);
            }
        }
        c.lost_agents.sort_unstable();
        configs.push(c);
    }
    Ok((configs, None))
}

fn write_json(path: &Path, value: &impl serde::Serialize) -> Result<()> {
    std::fs::write(path, serde_json::to_string_pretty(value)?)
        .with_context(|| format!("writing {}", path.display()))
}
