//! The distributed run of one n_com: `sim-server serve` and `agent run` × n_com as child
//! processes on one Zenoh router, supervised ([`supervise`]). Children are killed when the run
//! fails, is interrupted or is dropped. A child that fails before frame 0 ends the run at once;
//! an agent that dies later is started again (`max_restarts` times), and rejoins at the next
//! frame (`mate_sim::serve::presence`), or the run goes on without it. Asked to stop, the run
//! tells the sim-server (SIGINT), which ends the run for its agents and writes what it scored.
//! A sim-server that dies ends the run: its journal gives the report of every whole frame.

mod supervise;

pub use supervise::Restart;

use mate_agent::node::NodeReport;
use mate_sim::serve::ServeReport;
use mate_wire::message::FrameId;
use std::path::{Path, PathBuf};
use std::process::ExitStatus;
use std::time::Instant;
use supervise::{SimEnd, Supervisor};

#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    #[error("starting {}: {error}", program.display())]
    Spawn {
        program: PathBuf,
        error: std::io::Error,
    },
    #[error("sim-server failed ({status}); its messages are above")]
    SimFailed { status: String },
    #[error("sim-server died ({status}) before it finished a frame; its messages are above")]
    SimDiedEarly { status: String },
    #[error("{name} exited before the run started ({status}); its messages are above")]
    EarlyExit { name: String, status: String },
    #[error("{}: {reason}", path.display())]
    Report { path: PathBuf, reason: String },
    #[error("waiting for a child: {0}")]
    Wait(std::io::Error),
}

/// What the child processes need to know.
#[derive(Clone, Debug)]
pub struct LaunchConfig {
    pub scenario: PathBuf,
    /// `--set` overrides of the scenario, passed to every child.
    pub sets: Vec<mate_scenario::Override>,
    pub run: String,
    pub n_com: usize,
    pub episodes: usize,
    pub seed: u64,
    /// Every child's Zenoh arguments (`--connect` to the run's router, and any `--cfg`).
    pub net_args: Vec<String>,
    pub model: PathBuf,
    /// Directory of the `sim-server` and `agent` executables.
    pub bin_dir: PathBuf,
    pub out_dir: PathBuf,
    pub frame_deadline_ms: u64,
    pub query_deadline_ms: u64,
    /// Extra arguments for every agent (the planner's, e.g. `--exclusion off`).
    pub agent_args: Vec<String>,
    /// Extra arguments for the sim-server (`--closed-loop`).
    pub sim_args: Vec<String>,
    /// A secure run's credentials directory (`mate_net::secure`): each child gets its own
    /// `--credentials` file from it.
    pub credentials: Option<PathBuf>,
    /// How many times each agent that fails during the run is started again (0: never).
    pub max_restarts: u32,
}

/// What came back: the sim-server's report, every agent report that arrived, and the agents
/// that exited before the end.
#[derive(Debug)]
pub struct LaunchOutcome {
    pub serve: ServeReport,
    pub agents: Vec<NodeReport>,
    /// (slot, how it ended) of agents that exited before the run was over or sent no report.
    pub dead: Vec<(u32, String)>,
    pub restarts: Vec<Restart>,
    /// The sim-server died ([`SimDeath`]); `serve` is then its journal's, marked interrupted.
    pub sim_death: Option<SimDeath>,
    pub wall_s: f64,
}

/// How a sim-server that died mid-run ended, and the last frame its journal holds.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SimDeath {
    pub status: String,
    pub last_frame: FrameId,
}

/// The line `sim-server serve` prints on stdout once every agent is alive and frame 0 begins.
pub const STARTED: &str = mate_sim::serve::STARTED_LINE;

/// Runs one n_com. `progress` gets the coordinator's own remarks (dead agents); `stop` is
/// polled, and once it holds the sim-server is asked to end the run early.
pub async fn run(
    cfg: &LaunchConfig,
    stop: &dyn Fn() -> bool,
    progress: &mut dyn FnMut(&str),
) -> Result<LaunchOutcome, LaunchError> {
    let started = Instant::now();
    std::fs::create_dir_all(&cfg.out_dir).map_err(|e| LaunchError::Report {
        path: cfg.out_dir.clone(),
        reason: e.to_string(),
    })?;
    let serve_out = cfg.out_dir.join(format!("serve-n{}.json", cfg.n_com));
    let journal = cfg.out_dir.join(format!("serve-n{}.journal", cfg.n_com));
    let _ = std::fs::remove_file(&serve_out);
    let agent_cfg = cfg.clone();
    let agent = move |slot| {
        (
            agent_cfg.bin_dir.join("agent"),
            agent_args(&agent_cfg, slot),
        )
    };
    let supervisor = Supervisor::start(
        (
            &cfg.bin_dir.join("sim-server"),
            sim_args(cfg, &serve_out, &journal),
        ),
        cfg.n_com,
        agent,
        cfg.max_restarts,
    )?;
    let watched = supervisor.watch(stop, progress).await?;
    let (agents, dead) = agent_reports(&watched.stdout, &watched.agents);
    let (serve, sim_death) = match watched.sim {
        SimEnd::Finished => (read_serve_report(&serve_out)?, None),
        SimEnd::Failed(status) => {
            let replayed = mate_sim::serve::replay(&journal).map_err(|e| LaunchError::Report {
                path: journal.clone(),
                reason: e.to_string(),
            })?;
            let Some((last_frame, serve)) = replayed else {
                return Err(LaunchError::SimDiedEarly { status });
            };
            // The out directory then reads as that of an interrupted run.
            let text = serde_json::to_string(&serve).map_err(|e| LaunchError::Report {
                path: serve_out.clone(),
                reason: e.to_string(),
            })?;
            std::fs::write(&serve_out, text).map_err(|e| LaunchError::Report {
                path: serve_out.clone(),
                reason: e.to_string(),
            })?;
            let _ = std::fs::remove_file(&journal);
            (serve, Some(SimDeath { status, last_frame }))
        }
    };
    Ok(LaunchOutcome {
        serve,
        agents,
        dead,
        restarts: watched.restarts,
        sim_death,
        wall_s: started.elapsed().as_secs_f64(),
    })
}

fn sim_args(cfg: &LaunchConfig, serve_out: &Path, journal: &Path) -> Vec<String> {
    let args: Vec<String> = vec![
        "serve".into(),
        cfg.scenario.display().to_string(),
        "--run".into(),
        cfg.run.clone(),
        "--n-com".into(),
        cfg.n_com.to_string(),
        "--episodes".into(),
        cfg.episodes.to_string(),
        "--seed".into(),
        cfg.seed.to_string(),
        "--frame-deadline-ms".into(),
        cfg.frame_deadline_ms.to_string(),
        "--out".into(),
        serve_out.display().to_string(),
        "--journal".into(),
        journal.display().to_string(),
    ];
    [
        args,
        mate_cli::set_args(&cfg.sets),
        cfg.net_args.clone(),
        cfg.sim_args.clone(),
        credential_args(cfg, mate_net::secure::SIM_SERVER),
    ]
    .concat()
}

/// `--credentials FILE` of `user` in a secure run, else nothing.
fn credential_args(cfg: &LaunchConfig, user: &str) -> Vec<String> {
    cfg.credentials
        .iter()
        .flat_map(|dir| {
            let file = mate_net::secure::credential_file(dir, user);
            ["--credentials".to_string(), file.display().to_string()]
        })
        .collect()
}

fn agent_args(cfg: &LaunchConfig, slot: usize) -> Vec<String> {
    let args: Vec<String> = vec![
        "run".into(),
        cfg.scenario.display().to_string(),
        "--id".into(),
        slot.to_string(),
        "--run".into(),
        cfg.run.clone(),
        "--model".into(),
        cfg.model.display().to_string(),
        "--query-deadline-ms".into(),
        cfg.query_deadline_ms.to_string(),
    ];
    [
        args,
        mate_cli::set_args(&cfg.sets),
        cfg.net_args.clone(),
        credential_args(cfg, &mate_net::secure::agent_user(slot as u32)),
        cfg.agent_args.clone(),
    ]
    .concat()
}

/// Each agent's report (the last process of its slot), and (slot, how it ended) of those
/// that sent none for a whole run.
fn agent_reports(
    stdout: &[String],
    exited: &[Option<ExitStatus>],
) -> (Vec<NodeReport>, Vec<(u32, String)>) {
    let mut agents = Vec::new();
    let mut dead = Vec::new();
    for (slot, text) in stdout.iter().enumerate() {
        match text
            .lines()
            .rev()
            .find_map(|l| serde_json::from_str::<NodeReport>(l).ok())
        {
            Some(r) if r.completed => agents.push(r),
            other => {
                let how = exited[slot]
                    .map(|s| s.to_string())
                    .unwrap_or_else(|| "killed at the end".into());
                if let Some(r) = other {
                    agents.push(r);
                }
                dead.push((slot as u32, how));
            }
        }
    }
    (agents, dead)
}

fn read_serve_report(path: &Path) -> Result<ServeReport, LaunchError> {
    let report = |reason: String| LaunchError::Report {
        path: path.to_owned(),
        reason,
    };
    let text = std::fs::read_to_string(path).map_err(|e| report(e.to_string()))?;
    serde_json::from_str(&text).map_err(|e| report(e.to_string()))
}
