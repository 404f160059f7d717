//! The distributed run of one n_com: `sim-server serve` and `agent run` × n_com as child
//! processes on one Zenoh router. Children are killed when the run fails, is interrupted or
//! is dropped ([`Children`]); an agent that dies is reported, the run goes on without it.

use mate_agent::node::NodeReport;
use mate_sim::serve::ServeReport;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};
use tokio::io::AsyncReadExt;
use tokio::process::{Child, Command};

#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    #[error("starting {}: {error}", program.display())]
    Spawn {
        program: PathBuf,
        error: std::io::Error,
    },
    #[error("sim-server failed ({status}); its messages are above")]
    SimFailed { status: String },
    #[error("{}: {reason}", path.display())]
    Report { path: PathBuf, reason: String },
    #[error("waiting for a child: {0}")]
    Wait(std::io::Error),
}

/// What the child processes need to know.
#[derive(Clone, Debug)]
pub struct LaunchConfig {
    pub scenario: PathBuf,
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

/// Runs one n_com. `progress` gets the coordinator's own remarks (dead agents).
pub async fn run(
    cfg: &LaunchConfig,
    progress: &mut dyn FnMut(&str),
) -> Result<LaunchOutcome, LaunchError> {
    let started = Instant::now();
    std::fs::create_dir_all(&cfg.out_dir).map_err(|e| LaunchError::Report {
        path: cfg.out_dir.clone(),
        reason: e.to_string(),
    })?;
    let serve_out = cfg.out_dir.join(format!("serve-n{}.json", cfg.n_com));
    let _ = std::fs::remove_file(&serve_out);
    let scenario = cfg.scenario.display().to_string();
    let mut children = Children::default();
    let sim_args: Vec<String> = vec![
        "serve".into(),
        scenario.clone(),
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
    let sim_args = [sim_args, cfg.net_args.clone()].concat();
    let sim = spawn(&cfg.bin_dir.join("sim-server"), &sim_args, Stdio::null())?;
    children.push("sim-server".into(), sim);
    let mut readers = Vec::new();
    for slot in 0..cfg.n_com {
        let mut args: Vec<String> = vec![
            "run".into(),
            scenario.clone(),
            "--id".into(),
            slot.to_string(),
            "--run".into(),
            cfg.run.clone(),
            "--model".into(),
            cfg.model.display().to_string(),
            "--query-deadline-ms".into(),
            cfg.query_deadline_ms.to_string(),
        ];
        args.extend(cfg.net_args.iter().cloned());
        args.extend(cfg.agent_args.iter().cloned());
        let mut child = spawn(&cfg.bin_dir.join("agent"), &args, Stdio::piped())?;
        let stdout = child.stdout.take();
        readers.push(tokio::spawn(async move {
            let mut text = String::new();
            if let Some(mut out) = stdout {
                let _ = out.read_to_string(&mut text).await;
            }
            text
        }));
        children.push(format!("agent {slot}"), child);
    }

    // Watch every child until the sim-server is done.
    let mut exited: Vec<Option<std::process::ExitStatus>> = vec![None; children.list.len()];
    let sim_status = loop {
        for (i, (name, child)) in children.list.iter_mut().enumerate() {
            if exited[i].is_some() {
                continue;
            }
            if let Some(status) = child.try_wait().map_err(LaunchError::Wait)? {
                exited[i] = Some(status);
                if i > 0 && !status.success() {
                    progress(&format!(
                        "{name} exited during the run ({status}); going on without it"
                    ));
                }
            }
        }
        if let Some(s) = exited[0] {
            break s;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    if !sim_status.success() {
        return Err(LaunchError::SimFailed {
            status: sim_status.to_string(),
        });
    }
    // The agents exit on the sim-server's Done; give them a moment, then kill the rest.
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
    let text = std::fs::read_to_string(&serve_out).map_err(|e| LaunchError::Report {
        path: serve_out.clone(),
        reason: e.to_string(),
    })?;
    let serve: ServeReport = serde_json::from_str(&text).map_err(|e| LaunchError::Report {
        path: serve_out.clone(),
        reason: e.to_string(),
    })?;
    Ok(LaunchOutcome {
        serve,
        agents,
        dead,
        wall_s: started.elapsed().as_secs_f64(),
    })
}
