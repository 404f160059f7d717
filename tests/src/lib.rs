//! Helpers of the end-to-end tests (tests/*.rs): where the binaries and the model are, and
//! running a child with a deadline so that a hang fails fast.
//!
//! # Layout
//! - [`workspace`], [`bin_dir`]: paths; `bin_dir` builds the binaries once (a no-op when
//!   they are fresh), because `cargo test` only builds the binaries of the package under test.
//! - [`model`]: the forecaster the tests use (models/forecaster.onnx); [`skip`]: a test that
//!   cannot run here says so, and fails under CI.
//! - [`run_with_timeout`]: a child process that is killed at its deadline; [`wait_until`],
//!   [`retry`]: polling for a condition with a deadline, instead of sleeping and hoping.
//! - [`scored_rows`], [`scored_eval_store`]: what two runs compare, checked to be there.
//! - [`children_matching`], [`processes_mentioning`], [`is_dead`]: who is still running;
//!   [`when_stderr_says`]: when a child reached a point of its run.
//! - [`stub`]: an agent node in the test process with a stub forecaster, and [`ztimeout!`].

pub mod stub;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// The workspace root.
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from(".."))
}

/// The directory holding `coordinator`, `sim-server` and `agent` of this test's profile,
/// after building them.
pub fn bin_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        // The test executable is <target>/<profile>/deps/<name>-<hash>.
        let exe = std::env::current_exe().unwrap_or_default();
        let profile_dir = exe
            .parent()
            .and_then(Path::parent)
            .map(Path::to_path_buf)
            .unwrap_or_else(|| workspace().join("target/release"));
        let target = profile_dir
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_else(|| workspace().join("target"));
        let release = profile_dir.file_name().is_some_and(|n| n == "release");
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let mut cmd = Command::new(cargo);
        cmd.current_dir(workspace())
            // The workspace's default members with their test targets: the feature set of
            // the README's `cargo test --release`, whose artifacts this then reuses. Building
            // only the three packages resolves the dev-dependencies' features apart and
            // compiles zenoh a second time (about 5 minutes of CI). The default members leave
            // out the Python package's module, which needs an interpreter to build.
            .args(["build", "--bins", "--tests"])
            .arg("--target-dir")
            .arg(&target);
        if release {
            cmd.arg("--release");
        }
        // `cargo test` runs this process with the test package's own variables
        // (CARGO_MANIFEST_DIR, CARGO_PKG_*, OUT_DIR, …). Build scripts that watch them (ring's
        // `rerun-if-env-changed=CARGO_MANIFEST_DIR`) would see them changed and rebuild ring,
        // rustls and zenoh here, and again at the next plain `cargo` command (about 6 minutes
        // of CI each way).
        for (key, _) in std::env::vars_os() {
            if key.to_str().is_some_and(set_by_cargo_for_the_test) {
                cmd.env_remove(key);
            }
        }
        let status = cmd.status();
        assert!(
            status.as_ref().is_ok_and(ExitStatus::success),
            "building the binaries failed: {status:?}"
        );
        profile_dir
    })
}

/// Whether `cargo test` sets the variable for the test process only: the package's metadata and
/// build-script output, not the user's cargo configuration (CARGO, CARGO_HOME, CARGO_TARGET_DIR,
/// CARGO_BUILD_*, …), which the nested build must keep.
fn set_by_cargo_for_the_test(key: &str) -> bool {
    key == "OUT_DIR"
        || key == "CARGO_PRIMARY_PACKAGE"
        || key == "CARGO_TARGET_TMPDIR"
        || [
            "CARGO_MANIFEST_",
            "CARGO_PKG_",
            "CARGO_CRATE_",
            "CARGO_BIN_",
        ]
        .iter()
        .any(|prefix| key.starts_with(prefix))
}

/// The forecaster to run with: $MATE_TEST_MODEL, or models/forecaster.onnx. Without one a
/// test is skipped on a developer's machine, saying so loudly, and fails under CI (`CI` set),
/// where a missing model means a broken checkout.
pub fn model() -> Option<PathBuf> {
    let p = std::env::var_os("MATE_TEST_MODEL")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace().join("models/forecaster.onnx"));
    if p.exists() {
        return Some(p);
    }
    skip(
        &format!("no forecaster at {} (set MATE_TEST_MODEL)", p.display()),
        "CI runs with the shipped model",
    );
    None
}

/// Says loudly on stderr that a test is skipped and why; under CI (`CI` set), where every test
/// must run, fails instead, with `under_ci` saying why it cannot be skipped there.
pub fn skip(why: &str, under_ci: &str) {
    assert!(std::env::var_os("CI").is_none(), "{why}: {under_ci}");
    eprintln!("\n*** SKIPPED: {why} ***\n");
}

/// A fresh, empty directory under the target dir.
pub fn scratch(name: &str) -> PathBuf {
    let dir = workspace()
        .join("target")
        .join("e2e")
        .join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::create_dir_all(&dir);
    dir
}

/// Starts `program` with `args` from the workspace root (stdout piped, stderr inherited).
pub fn start(program: &Path, args: &[&str]) -> Child {
    Command::new(program)
        .args(args)
        .current_dir(workspace())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap_or_else(|e| panic!("starting {}: {e}", program.display()))
}

/// Runs `program args` to the end within `timeout`, its stderr captured too (for runs that
/// print little: a full pipe would stall the child).
pub fn run_capturing(program: &Path, args: &[&str], timeout: Duration) -> Output {
    let child = Command::new(program)
        .args(args)
        .current_dir(workspace())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("starting {}: {e}", program.display()));
    wait_with_timeout(child, timeout)
}

/// How often [`wait_until`] and [`retry`] try again.
pub const POLL_EVERY: Duration = Duration::from_millis(20);

/// The most tries a poll `within` a deadline makes: one at once, then one every [`POLL_EVERY`].
fn tries(within: Duration) -> u128 {
    within.as_millis() / POLL_EVERY.as_millis() + 1
}

/// Whether `cond` came to hold within `within`: it is tested at once, then every
/// [`POLL_EVERY`] until it holds or the deadline passes (so at most `within / POLL_EVERY + 2`
/// times). A test waits for what it waits for, and a condition that never comes fails it in
/// bounded time.
pub fn wait_until(within: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let until = Instant::now() + within;
    for _ in 0..tries(within) {
        if cond() {
            return true;
        }
        if Instant::now() >= until {
            break;
        }
        std::thread::sleep(POLL_EVERY);
    }
    cond()
}

/// [`wait_until`] for an asynchronous test: the first `Some` of `attempt`, tried at once and
/// then [`POLL_EVERY`] after each `None` (at most `within / POLL_EVERY + 1` tries, none begun
/// after `within`); `None` if none came.
pub async fn retry<T, F, Fut>(within: Duration, mut attempt: F) -> Option<T>
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = Option<T>>,
{
    let until = Instant::now() + within;
    for _ in 0..tries(within) {
        if let Some(t) = attempt().await {
            return Some(t);
        }
        if Instant::now() >= until {
            break;
        }
        tokio::time::sleep(POLL_EVERY).await;
    }
    None
}

/// Waits for `child`, killing it and panicking at `timeout`.
pub fn wait_with_timeout(mut child: Child, timeout: Duration) -> Output {
    // Done polling once it exited, or once it cannot be asked (then it is killed below).
    wait_until(timeout, || !matches!(child.try_wait(), Ok(None)));
    if !matches!(child.try_wait(), Ok(Some(_))) {
        let _ = child.kill();
        let _ = child.wait();
        panic!("child did not finish within {timeout:?}");
    }
    child
        .wait_with_output()
        .unwrap_or_else(|e| panic!("collecting a child's output: {e}"))
}

/// Runs `program args` to the end within `timeout`.
pub fn run_with_timeout(program: &Path, args: &[&str], timeout: Duration) -> Output {
    wait_with_timeout(start(program, args), timeout)
}

/// Every table and plot of `coordinator eval` in `dir` (one family's) but the wall-clock ones.
pub fn eval_outputs(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            let name = p.file_name().unwrap().to_string_lossy();
            !name.starts_with("timing")
                && (name.ends_with(".md") || name.ends_with(".csv") || name.ends_with(".png"))
        })
        .map(|p| {
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read(&p).unwrap(),
            )
        })
        .collect();
    files.sort();
    files
}

/// The episodes of `coordinator eval`'s store `path` (`<family>/episodes.jsonl`) by seed, each
/// without its wall-clock seconds, and the header line.
pub fn eval_store(path: &Path) -> (String, Vec<serde_json::Value>) {
    let text =
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    let mut lines = text.lines();
    let header = lines.next().unwrap_or_default().to_string();
    let mut episodes: Vec<serde_json::Value> = lines
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l)
                .unwrap_or_else(|e| panic!("parsing {}: {e}", path.display()));
            v.as_object_mut().map(|o| o.remove("seconds"));
            v
        })
        .collect();
    episodes.sort_by_key(|e| e["seed"].as_u64());
    (header, episodes)
}

/// The rows of `key` (`configs`: one per n_com) of the summaries of runs to compare, row by
/// row: after checking that every run has as many rows, at least one, and that each row
/// scored something (its `scored` count, e.g. `instances`, above 0), so that runs that scored
/// nothing cannot pass for equal.
pub fn scored_rows<'a, const N: usize>(
    runs: [&'a serde_json::Value; N],
    key: &str,
    scored: &str,
) -> Vec<[&'a serde_json::Value; N]> {
    let rows = runs.map(|run| {
        run[key]
            .as_array()
            .unwrap_or_else(|| panic!("no array {key} in {run}"))
    });
    let n = rows[0].len();
    assert!(n > 0, "no {key}: {}", runs[0]);
    for (run, r) in runs.iter().zip(&rows) {
        assert_eq!(r.len(), n, "runs with different numbers of {key}: {run}");
        for row in r.iter() {
            assert!(
                row[scored].as_u64().is_some_and(|c| c > 0),
                "a row of {key} without {scored}: {row}"
            );
        }
    }
    (0..n).map(|i| rows.map(|r| &r[i])).collect()
}

/// [`eval_store`], after checking it holds `episodes` episodes and that they scored some
/// planning instances, so that equal stores compare something.
pub fn scored_eval_store(path: &Path, episodes: usize) -> (String, Vec<serde_json::Value>) {
    let store = eval_store(path);
    assert_eq!(store.1.len(), episodes, "{}", path.display());
    let instances: usize = store
        .1
        .iter()
        .map(|e| e["instances"].as_array().map_or(0, Vec::len))
        .sum();
    assert!(instances > 0, "{}: no scored instance", path.display());
    store
}

/// `DIR/summary.json`.
pub fn read_json(path: &Path) -> serde_json::Value {
    let text =
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("parsing {}: {e}", path.display()))
}

/// The pids of the processes (`/proc`), each with its parent pid and its arguments.
fn processes() -> Vec<(u32, Option<u32>, Vec<String>)> {
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for e in entries.flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
            continue;
        };
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
        // Field 4 (after the parenthesised name) is the parent pid.
        let ppid = stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().nth(1))
            .and_then(|p| p.parse::<u32>().ok());
        let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
        let args = cmd
            .split(|&b| b == 0)
            .map(|s| String::from_utf8_lossy(s).into_owned())
            .collect();
        out.push((pid, ppid, args));
    }
    out
}

/// Direct children of `pid` whose command line contains every one of `needles`.
pub fn children_matching(pid: u32, needles: &[&str]) -> Vec<u32> {
    processes()
        .into_iter()
        .filter(|(_, ppid, args)| {
            *ppid == Some(pid) && needles.iter().all(|n| args.iter().any(|a| a == n))
        })
        .map(|(p, _, _)| p)
        .collect()
}

/// Live processes with an argument that contains `needle` (e.g. a test's scratch directory).
pub fn processes_mentioning(needle: &str) -> Vec<u32> {
    processes()
        .into_iter()
        .filter(|(p, _, args)| !is_dead(*p) && args.iter().any(|a| a.contains(needle)))
        .map(|(p, _, _)| p)
        .collect()
}

/// Gone, or a zombie nobody reaps (the child of a dead parent, re-parented to init).
pub fn is_dead(pid: u32) -> bool {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    stat.rsplit_once(')')
        .and_then(|(_, rest)| rest.split_whitespace().next())
        .is_none_or(|state| state == "Z" || state == "X")
}

/// Echoes `child`'s stderr (piped) and signals the returned channel once per line that
/// contains `needle`: a point of its run to act at.
pub fn when_stderr_says(child: &mut Child, needle: &str) -> std::sync::mpsc::Receiver<()> {
    use std::io::BufRead;
    let stderr = child.stderr.take().expect("stderr piped");
    let needle = needle.to_string();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stderr)
            .lines()
            .map_while(Result::ok)
        {
            eprintln!("{line}");
            if line.contains(&needle) {
                let _ = tx.send(());
            }
        }
    });
    rx
}
