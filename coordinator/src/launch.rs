//! The distributed run of one n_com: `sim-server serve` and `agent run` × n_com as child
//! processes on one Zenoh router. Children are killed when the run fails, is interrupted or
//! is dropped ([`Children`]). A child that fails before frame 0 ends the run at once; an agent
//! that dies later is reported, and the run goes on without it. Asked to stop, the run tells
//! the sim-server (SIGINT), which ends the run for its agents and writes what it scored.

use mate_agent::node::NodeReport;
use mate_sim::serve::ServeReport;
use std::path::{Path, PathBuf};
use std::process::{ExitStatus, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use tokio::io::{AsyncBufReadExt, AsyncReadExt, BufReader};
use tokio::process::{Child, ChildStdout, Command};

#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    #[error("starting {}: {error}", program.display())]
    Spawn {
        program: PathBuf,
        error: std::io::Error,
    },
    #[error("sim-server failed ({status}); its messages are above")]
    SimFailed { status: String },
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
}

/// What came back: the sim-server's report, every agent report that arrived, and the agents
/// that exited before the end.
#[derive(Debug)]
pub struct LaunchOutcome {
    pub serve: ServeReport,
    pub agents: Vec<NodeReport>,
    /// (slot, how it ended) of agents that exited before the run was over or sent no report.
    pub dead: Vec<(u32, String)>,
    pub wall_s: f64,
}

/// Child processes, killed on drop.
#[derive(Default)]
pub struct Children {
    list: Vec<(String, Child)>,
}

impl Children {
    fn push(&mut self, name: String, child: Child) {
        self.list.push((name, child));
    }

    pub fn kill_all(&mut self) {
        for (_, c) in &mut self.list {
            let _ = c.start_kill();
        }
    }
}

/// Drop and Ctrl-C kill the children, but a coordinator killed with SIGKILL runs no code: on
/// Linux the kernel then sends each child SIGKILL itself (PR_SET_PDEATHSIG).
#[cfg(target_os = "linux")]
fn die_with_parent(cmd: &mut Command) {
    let parent = std::process::id() as libc::pid_t;
    // SAFETY: between fork and exec only async-signal-safe calls (prctl, getppid, _exit).
    unsafe {
        cmd.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // The parent may have died before the prctl took effect.
            if libc::getppid() != parent {
                libc::_exit(1);
            }
            Ok(())
        });
    }
}

#[cfg(not(target_os = "linux"))]
fn die_with_parent(_cmd: &mut Command) {}

impl Drop for Children {
    fn drop(&mut self) {
        self.kill_all();
    }
}

/// Asks `child` to stop as a user's Ctrl-C would (SIGINT), so that it can keep what it did.
#[cfg(target_os = "linux")]
fn interrupt(child: &mut Child) {
    if let Some(pid) = child.id() {
        // SAFETY: kill(2) on the pid of a child this process spawned and has not reaped.
        unsafe {
            libc::kill(pid as libc::pid_t, libc::SIGINT);
        }
    }
}

#[cfg(not(target_os = "linux"))]
fn interrupt(child: &mut Child) {
    let _ = child.start_kill();
}

fn spawn(program: &Path, args: &[String], stdout: Stdio) -> Result<Child, LaunchError> {
    let mut cmd = Command::new(program);
    die_with_parent(&mut cmd);
    cmd.args(args)
        .stdin(Stdio::null())
        .stdout(stdout)
        .stderr(Stdio::inherit())
        .kill_on_drop(true)
        .spawn()
        .map_err(|error| LaunchError::Spawn {
            program: program.to_owned(),
            error,
        })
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
    let _ = std::fs::remove_file(&serve_out);
    let mut children = Children::default();
    let mut sim = spawn(
        &cfg.bin_dir.join("sim-server"),
        &sim_args(cfg, &serve_out),
        Stdio::piped(),
    )?;
    let run_started = watch_for_start(sim.stdout.take());
    children.push("sim-server".into(), sim);
    let mut readers = Vec::new();
    for slot in 0..cfg.n_com {
        let mut child = spawn(
            &cfg.bin_dir.join("agent"),
            &agent_args(cfg, slot),
            Stdio::piped(),
        )?;
        readers.push(read_all(child.stdout.take()));
        children.push(format!("agent {slot}"), child);
    }
    let exited = watch(&mut children, &run_started, stop, progress).await?;
    let (agents, dead) = collect_agent_reports(readers, &exited).await;
    let serve = read_serve_report(&serve_out)?;
    Ok(LaunchOutcome {
        serve,
        agents,
        dead,
        wall_s: started.elapsed().as_secs_f64(),
    })
}

fn sim_args(cfg: &LaunchConfig, serve_out: &Path) -> Vec<String> {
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

/// Set once the sim-server says frame 0 begins ([`STARTED`] on its stdout).
fn watch_for_start(stdout: Option<ChildStdout>) -> Arc<AtomicBool> {
    let started = Arc::new(AtomicBool::new(false));
    let flag = started.clone();
    tokio::spawn(async move {
        let Some(out) = stdout else { return };
        let mut lines = BufReader::new(out).lines();
        while let Ok(Some(line)) = lines.next_line().await {
            if line.trim() == STARTED {
                flag.store(true, Ordering::Release);
            }
        }
    });
    started
}

/// Everything a child writes on stdout (an agent's report line).
fn read_all(stdout: Option<ChildStdout>) -> tokio::task::JoinHandle<String> {
    tokio::spawn(async move {
        let mut text = String::new();
        if let Some(mut out) = stdout {
            let _ = out.read_to_string(&mut text).await;
        }
        text
    })
}

/// Watches every child until the sim-server is done, then gives the agents a moment to
/// exit on its `Done` and kills the rest. A child that fails before the run started ends the
/// run at once: nothing would come of waiting for it.
async fn watch(
    children: &mut Children,
    run_started: &AtomicBool,
    stop: &dyn Fn() -> bool,
    progress: &mut dyn FnMut(&str),
) -> Result<Vec<Option<ExitStatus>>, LaunchError> {
    let mut exited: Vec<Option<ExitStatus>> = vec![None; children.list.len()];
    let mut stopping: Option<Instant> = None;
    let sim_status = loop {
        if stopping.is_none() && stop() {
            stopping = Some(Instant::now());
            if let Some((_, sim)) = children.list.first_mut() {
                interrupt(sim);
            }
        }
        // A sim-server that does not end the run promptly is killed; its report is lost.
        if stopping.is_some_and(|t| t.elapsed() > Duration::from_secs(3)) {
            children.kill_all();
        }
        for (i, (name, child)) in children.list.iter_mut().enumerate() {
            if exited[i].is_some() {
                continue;
            }
            let Some(status) = child.try_wait().map_err(LaunchError::Wait)? else {
                continue;
            };
            exited[i] = Some(status);
            if i > 0 && !status.success() && stopping.is_none() {
                if !run_started.load(Ordering::Acquire) {
                    // Dropping `children` at the caller kills the rest.
                    return Err(LaunchError::EarlyExit {
                        name: name.clone(),
                        status: status.to_string(),
                    });
                }
                progress(&format!(
                    "{name} exited during the run ({status}); going on without it"
                ));
            }
        }
        if let Some(s) = exited[0] {
            break s;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    // Stopped on request, the sim-server ends with the signal's status but wrote its report.
    if !sim_status.success() && stopping.is_none() {
        return Err(LaunchError::SimFailed {
            status: sim_status.to_string(),
        });
    }
    let until = Instant::now() + Duration::from_secs(20);
    while Instant::now() < until && exited.iter().skip(1).any(|e| e.is_none()) {
        for (i, (_, child)) in children.list.iter_mut().enumerate().skip(1) {
            if exited[i].is_none()
                && let Some(status) = child.try_wait().map_err(LaunchError::Wait)?
            {
                exited[i] = Some(status);
            }
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    children.kill_all();
    Ok(exited)
}

/// Each agent's report, and (slot, how it ended) of those that sent none for a whole run.
async fn collect_agent_reports(
    readers: Vec<tokio::task::JoinHandle<String>>,
    exited: &[Option<ExitStatus>],
) -> (Vec<NodeReport>, Vec<(u32, String)>) {
    let mut agents = Vec::new();
    let mut dead = Vec::new();
    for (slot, reader) in readers.into_iter().enumerate() {
        let text = reader.await.unwrap_or_default();
        match text
            .lines()
            .rev()
            .find_map(|l| serde_json::from_str::<NodeReport>(l).ok())
        {
            Some(r) if r.completed => agents.push(r),
            other => {
                let how = exited[slot + 1]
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
