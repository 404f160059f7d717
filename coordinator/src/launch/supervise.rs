//! The run's child processes and their supervision: each child dies with the coordinator, a
//! child that fails before frame 0 ends the run, and an agent that fails during the run is
//! started again, a bounded number of times ([`Restart`]), while the sim-server runs. A
//! sim-server that fails ends the run: the agents are asked to stop, and killed after a grace
//! period.

use super::LaunchError;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::process::{ExitStatus, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use tokio::io::{AsyncBufReadExt, AsyncReadExt, BufReader};
use tokio::process::{Child, ChildStdout, Command};
use tokio::task::JoinHandle;

/// How long agents have to exit once the sim-server is done (they exit on its `Done`) or
/// failed (they are asked to stop), before they are killed.
const AGENTS_GRACE_DONE: Duration = Duration::from_secs(20);
const AGENTS_GRACE_FAILED: Duration = Duration::from_secs(2);

/// An agent started again during the run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Restart {
    pub slot: u32,
    /// How the process before it ended.
    pub status: String,
    /// Seconds into the run.
    pub at_s: f64,
}

/// How the sim-server ended.
pub enum SimEnd {
    /// It exited by itself, or on the stop request: its report is written.
    Finished,
    /// It failed or was killed: no report, only its journal.
    Failed(String),
}

/// What [`Supervisor::watch`] saw.
pub struct Watched {
    pub sim: SimEnd,
    /// By slot: how its last process ended (None: killed at the end).
    pub agents: Vec<Option<ExitStatus>>,
    /// By slot: everything its last process wrote on stdout (its report line).
    pub stdout: Vec<String>,
    pub restarts: Vec<Restart>,
}

/// A child process, killed on drop.
struct Proc {
    name: String,
    child: Child,
    exited: Option<ExitStatus>,
}

/// The sim-server and one agent per slot.
pub struct Supervisor {
    sim: Proc,
    started: Arc<AtomicBool>,
    agents: Vec<Proc>,
    stdout: Vec<JoinHandle<String>>,
    /// Starts slot K's agent again.
    respawn: Box<dyn Fn(usize) -> Result<Child, LaunchError> + Send>,
    /// Restarts left per slot; 0 everywhere is `--restart never`.
    restarts_left: Vec<u32>,
    restarts: Vec<Restart>,
    began: Instant,
}

impl Supervisor {
    /// Starts the sim-server with `sim`, then `agents` agents with `agent(K)`; each agent may
    /// be restarted `max_restarts` times.
    pub fn start(
        sim: (&Path, Vec<String>),
        agents: usize,
        agent: impl Fn(usize) -> (std::path::PathBuf, Vec<String>) + Send + 'static,
        max_restarts: u32,
    ) -> Result<Self, LaunchError> {
        let mut child = spawn(sim.0, &sim.1)?;
        let started = watch_for_start(child.stdout.take());
        let sim = Proc {
            name: "sim-server".into(),
            child,
            exited: None,
        };
        let respawn = Box::new(move |slot: usize| {
            let (program, args) = agent(slot);
            spawn(&program, &args)
        });
        let mut s = Self {
            sim,
            started,
            agents: Vec::with_capacity(agents),
            stdout: Vec::with_capacity(agents),
            respawn,
            restarts_left: vec![max_restarts; agents],
            restarts: Vec::new(),
            began: Instant::now(),
        };
        for slot in 0..agents {
            let mut child = (s.respawn)(slot)?;
            s.stdout.push(read_all(child.stdout.take()));
            s.agents.push(Proc {
                name: format!("agent {slot}"),
                child,
                exited: None,
            });
        }
        Ok(s)
    }

    fn kill_all(&mut self) {
        let _ = self.sim.child.start_kill();
        for a in &mut self.agents {
            let _ = a.child.start_kill();
        }
    }

    /// Watches every child until the sim-server ends, then gives the agents a moment to exit
    /// and kills the rest. `stop` is polled: once it holds the sim-server is asked to end the
    /// run (SIGINT), and killed if it takes more than 3 s.
    pub async fn watch(
        mut self,
        stop: &dyn Fn() -> bool,
        progress: &mut dyn FnMut(&str),
    ) -> Result<Watched, LaunchError> {
        let mut stopping: Option<Instant> = None;
        let sim_status = loop {
            if stopping.is_none() && stop() {
                stopping = Some(Instant::now());
                interrupt(&mut self.sim.child);
            }
            // A sim-server that does not end the run promptly is killed; its report is lost.
            if stopping.is_some_and(|t| t.elapsed() > Duration::from_secs(3)) {
                self.kill_all();
            }
            for slot in 0..self.agents.len() {
                self.check_agent(slot, stopping.is_some(), progress)?;
            }
            if let Some(status) = self.sim.child.try_wait().map_err(LaunchError::Wait)? {
                break status;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        };
        self.sim.exited = Some(sim_status);
        // Stopped on request, the sim-server ends with the signal's status but wrote its report.
        let sim = if sim_status.success() || stopping.is_some() {
            SimEnd::Finished
        } else if !self.started.load(Ordering::Acquire) {
            return Err(LaunchError::SimFailed {
                status: sim_status.to_string(),
            });
        } else {
            for a in &mut self.agents {
                interrupt(&mut a.child);
            }
            SimEnd::Failed(sim_status.to_string())
        };
        let grace = match sim {
            SimEnd::Finished => AGENTS_GRACE_DONE,
            SimEnd::Failed(_) => AGENTS_GRACE_FAILED,
        };
        let until = Instant::now() + grace;
        while Instant::now() < until && self.agents.iter().any(|a| a.exited.is_none()) {
            for a in &mut self.agents {
                if a.exited.is_none() {
                    a.exited = a.child.try_wait().map_err(LaunchError::Wait)?;
                }
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        self.kill_all();
        let mut stdout = Vec::with_capacity(self.stdout.len());
        for reader in std::mem::take(&mut self.stdout) {
            stdout.push(reader.await.unwrap_or_default());
        }
        Ok(Watched {
            sim,
            agents: self.agents.iter().map(|a| a.exited).collect(),
            stdout,
            restarts: std::mem::take(&mut self.restarts),
        })
    }

    /// Notes an agent that exited; restarts it if it failed during the run and may be.
    fn check_agent(
        &mut self,
        slot: usize,
        stopping: bool,
        progress: &mut dyn FnMut(&str),
    ) -> Result<(), LaunchError> {
        let a = &mut self.agents[slot];
        if a.exited.is_some() {
            return Ok(());
        }
        let Some(status) = a.child.try_wait().map_err(LaunchError::Wait)? else {
            return Ok(());
        };
        a.exited = Some(status);
        if status.success() || stopping {
            return Ok(());
        }
        if !self.started.load(Ordering::Acquire) {
            // Dropping the supervisor at the caller kills the rest.
            return Err(LaunchError::EarlyExit {
                name: a.name.clone(),
                status: status.to_string(),
            });
        }
        if self.restarts_left[slot] == 0 {
            progress(&format!(
                "{} exited during the run ({status}); going on without it",
                a.name
            ));
            return Ok(());
        }
        self.restarts_left[slot] -= 1;
        let mut child = (self.respawn)(slot)?;
        self.stdout[slot] = read_all(child.stdout.take());
        let a = &mut self.agents[slot];
        a.child = child;
        a.exited = None;
        self.restarts.push(Restart {
            slot: slot as u32,
            status: status.to_string(),
            at_s: self.began.elapsed().as_secs_f64(),
        });
        progress(&format!(
            "{} exited during the run ({status}); started again ({} restart(s) left)",
            a.name, self.restarts_left[slot]
        ));
        Ok(())
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        self.kill_all();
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

fn spawn(program: &Path, args: &[String]) -> Result<Child, LaunchError> {
    let mut cmd = Command::new(program);
    die_with_parent(&mut cmd);
    cmd.args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .kill_on_drop(true)
        .spawn()
        .map_err(|error| LaunchError::Spawn {
            program: program.to_owned(),
            error,
        })
}

/// Set once the sim-server says frame 0 begins ([`super::STARTED`] on its stdout).
fn watch_for_start(stdout: Option<ChildStdout>) -> Arc<AtomicBool> {
    let started = Arc::new(AtomicBool::new(false));
    let flag = started.clone();
    tokio::spawn(async move {
        let Some(out) = stdout else { return };
        let mut lines = BufReader::new(out).lines();
        while let Ok(Some(line)) = lines.next_line().await {
            if line.trim() == super::STARTED {
                flag.store(true, Ordering::Release);
            }
        }
    });
    started
}

/// Everything a child writes on stdout (an agent's report line).
fn read_all(stdout: Option<ChildStdout>) -> JoinHandle<String> {
    tokio::spawn(async move {
        let mut text = String::new();
        if let Some(mut out) = stdout {
            let _ = out.read_to_string(&mut text).await;
        }
        text
    })
}
