//! Helpers of the end-to-end tests (tests/*.rs): where the binaries and the model are, and
//! running a child with a deadline so that a hang fails fast.
//!
//! # Layout
//! - [`workspace`], [`bin_dir`]: paths; `bin_dir` builds the three binaries once (a no-op when
//!   they are fresh), because `cargo test` only builds the binaries of the package under test.
//! - [`model`]: the forecaster the tests use (models/forecaster.onnx).
//! - [`run_with_timeout`]: a child process that is killed at its deadline.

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
            .args([
                "build",
                "--bins",
                "-p",
                "mate-coordinator",
                "-p",
                "mate-agent",
                "-p",
                "mate-sim",
            ])
            .arg("--target-dir")
            .arg(&target);
        if release {
            cmd.arg("--release");
        }
        let status = cmd.status();
        assert!(
            status.as_ref().is_ok_and(ExitStatus::success),
            "building the binaries failed: {status:?}"
        );
        profile_dir
    })
}

/// The forecaster to run with: models/forecaster.onnx, or $MATE_TEST_MODEL.
pub fn model() -> Option<PathBuf> {
    if let Ok(p) = std::env::var("MATE_TEST_MODEL") {
        return Some(PathBuf::from(p));
    }
    let p = workspace().join("models/forecaster.onnx");
    p.exists().then_some(p)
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

/// Waits for `child`, killing it and panicking at `timeout`.
pub fn wait_with_timeout(mut child: Child, timeout: Duration) -> Output {
    let until = Instant::now() + timeout;
    loop {
        match child.try_wait() {
            Ok(Some(_)) => break,
            Ok(None) if Instant::now() < until => std::thread::sleep(Duration::from_millis(100)),
            _ => {
                let _ = child.kill();
                let _ = child.wait();
                panic!("child did not finish within {timeout:?}");
            }
        }
    }
    child
        .wait_with_output()
        .unwrap_or_else(|e| panic!("collecting a child's output: {e}"))
}

/// Runs `program args` to the end within `timeout`.
pub fn run_with_timeout(program: &Path, args: &[&str], timeout: Duration) -> Output {
    wait_with_timeout(start(program, args), timeout)
}

/// `DIR/summary.json`.
pub fn read_json(path: &Path) -> serde_json::Value {
    let text =
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("parsing {}: {e}", path.display()))
}
