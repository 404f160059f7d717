//! Wrong input to `coordinator run` ends the run at once with a message that names the cause,
//! and leaves no child behind.

use mate_e2e::{bin_dir, processes_mentioning, run_capturing, scratch, wait_until};
use std::path::Path;
use std::time::{Duration, Instant};

/// A hang guard, not a benchmark: every case below ends in well under a second here.
const TIMEOUT: Duration = Duration::from_secs(20);
/// How long the children of a run that failed may take to go after it.
const CHILDREN_GONE: Duration = Duration::from_secs(5);

/// Runs `coordinator run` with `args`, expects it to fail, and returns its stderr. Checks that
/// nothing started for the run in `out` is still alive.
fn failing_run(out: &Path, args: &[&str]) -> String {
    let out_s = out.display().to_string();
    let mut all = vec!["run"];
    all.extend_from_slice(args);
    all.extend_from_slice(&["--out", &out_s]);
    let started = Instant::now();
    let o = run_capturing(&bin_dir().join("coordinator"), &all, TIMEOUT);
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    eprintln!(
        "{all:?}: {:.2} s\n{stderr}",
        started.elapsed().as_secs_f64()
    );
    assert!(!o.status.success(), "{all:?} succeeded");
    // A child killed by the coordinator on its way out may take a moment to go.
    wait_until(CHILDREN_GONE, || processes_mentioning(&out_s).is_empty());
    let left = processes_mentioning(&out_s);
    assert!(left.is_empty(), "{all:?} left {left:?} running");
    stderr
}

#[test]
fn more_communicating_vehicles_than_the_scenario_has_is_refused() {
    let out = scratch("n-com-99");
    let e = failing_run(
        &out,
        &[
            "scenarios/crisscross.yaml",
            "--n-com",
            "99",
            "--episodes",
            "1",
        ],
    );
    assert!(e.contains("--n-com 99") && e.contains("at most 30"), "{e}");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_corrupt_or_missing_model_is_refused_before_any_child_starts() {
    let out = scratch("bad-model");
    let corrupt = out.join("bad.onnx");
    std::fs::write(&corrupt, b"not an onnx file").unwrap();
    let corrupt_s = corrupt.display().to_string();
    let e = failing_run(&out, &["scenarios/crisscross.yaml", "--model", &corrupt_s]);
    assert!(
        e.contains("--model") && e.contains("not a usable forecaster"),
        "{e}"
    );
    let missing = out.join("missing.onnx").display().to_string();
    let e = failing_run(&out, &["scenarios/crisscross.yaml", "--model", &missing]);
    assert!(
        e.contains("missing.onnx: cannot read the forecaster model"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&out);
}

#[cfg(unix)]
#[test]
fn an_agent_that_dies_before_frame_0_ends_the_run_with_its_message() {
    use std::os::unix::fs::PermissionsExt;
    let Some(model) = mate_e2e::model() else {
        return;
    };
    let out = scratch("early-death");
    // A bin dir with the real sim-server and an agent that refuses to start.
    let bins = out.join("bin");
    std::fs::create_dir_all(&bins).unwrap();
    std::os::unix::fs::symlink(bin_dir().join("sim-server"), bins.join("sim-server")).unwrap();
    let agent = bins.join("agent");
    std::fs::write(
        &agent,
        "#!/bin/sh\necho 'agent: this agent refuses to start' >&2\nexit 3\n",
    )
    .unwrap();
    std::fs::set_permissions(&agent, std::fs::Permissions::from_mode(0o755)).unwrap();
    let (bins_s, model_s) = (bins.display().to_string(), model.display().to_string());
    let e = failing_run(
        &out,
        &[
            "scenarios/blind_corner.yaml",
            "--n-com",
            "2",
            "--model",
            &model_s,
            "--bin-dir",
            &bins_s,
        ],
    );
    assert!(e.contains("this agent refuses to start"), "{e}");
    assert!(e.contains("exited before the run started"), "{e}");
    let _ = std::fs::remove_dir_all(&out);
}
