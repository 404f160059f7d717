//! SIGINT and SIGTERM partway through a long command: it exits promptly with the signal's
//! status, leaves no child behind, and keeps what it finished.

use mate_e2e::{
    bin_dir, model, processes_mentioning, read_json, scratch, wait_until, wait_with_timeout,
    when_stderr_says,
};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A hang guard; the exits measured here take well under a second.
const EXIT_GUARD: Duration = Duration::from_secs(5);
const PROGRESS_GUARD: Duration = Duration::from_secs(300);

/// Starts `program args`, waits until a stderr line contains `ready`, sends `signal`, and
/// returns the exit status and the seconds from the signal to the exit.
fn signal_partway(program: &Path, args: &[&str], ready: &str, signal: &str) -> (i32, f64) {
    let mut child: Child = Command::new(program)
        .args(args)
        .current_dir(mate_e2e::workspace())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("starting {}: {e}", program.display()));
    let rx = when_stderr_says(&mut child, ready);
    if rx.recv_timeout(PROGRESS_GUARD).is_err() {
        let _ = child.kill();
        panic!("{args:?}: never reached a line with {ready:?}");
    }
    let sent = Instant::now();
    let pid = child.id().to_string();
    let killed = Command::new("kill").args([signal, &pid]).status();
    assert!(killed.is_ok_and(|s| s.success()), "kill {signal} {pid}");
    let o = wait_with_timeout(child, EXIT_GUARD);
    let secs = sent.elapsed().as_secs_f64();
    eprintln!(
        "{args:?} after {signal}: exit {:?} in {secs:.2} s",
        o.status
    );
    (o.status.code().unwrap_or(-1), secs)
}

/// Checks that no process mentioning `dir` outlives [`EXIT_GUARD`] (the children the command
/// killed on its way out may take a moment to go).
fn assert_nothing_left(dir: &Path) {
    let dir = dir.display().to_string();
    wait_until(EXIT_GUARD, || processes_mentioning(&dir).is_empty());
    let left = processes_mentioning(&dir);
    assert!(left.is_empty(), "still running: {left:?}");
}

#[test]
fn an_interrupted_run_writes_a_partial_summary_and_leaves_no_child() {
    let Some(model) = model() else { return };
    for (signal, status) in [("-INT", 130), ("-TERM", 143)] {
        let out = scratch(&format!("run{signal}"));
        let (out_s, model_s) = (out.display().to_string(), model.display().to_string());
        let args = [
            "run",
            "scenarios/blind_corner.yaml",
            "--episodes",
            "4",
            "--n-com",
            "2,4",
            "--out",
            &out_s,
            "--model",
            &model_s,
        ];
        let coordinator = bin_dir().join("coordinator");
        let (code, _) = signal_partway(&coordinator, &args, "n_com 2: episode 1/4", signal);
        assert_eq!(code, status, "{signal}");
        let s = read_json(&out.join("summary.json"));
        assert_eq!(s["interrupted"], true, "{s}");
        let configs = s["configs"].as_array().unwrap();
        assert_eq!(configs.len(), 1, "the sweep stops at the interrupted n_com");
        assert!(configs[0]["instances"].as_u64().unwrap() > 0, "{s}");
        assert_eq!(configs[0]["lost_agents"], serde_json::json!([]), "{s}");
        let serve = read_json(&out.join("serve-n2.json"));
        assert_eq!(serve["interrupted"], true);
        assert_nothing_left(&out);
        let _ = std::fs::remove_dir_all(&out);
    }
}

#[test]
fn an_interrupted_export_closes_consistent_files() {
    for (signal, status) in [("-INT", 130), ("-TERM", 143)] {
        let out = scratch(&format!("export{signal}"));
        let out_s = out.display().to_string();
        let args = [
            "export",
            "scenarios/crisscross.yaml",
            "--episodes",
            "200",
            "--out",
            &out_s,
        ];
        let sim = bin_dir().join("sim-server");
        let (code, _) = signal_partway(&sim, &args, "episode 2/200", signal);
        assert_eq!(code, status, "{signal}");
        let meta = read_json(&out.join("meta.json"));
        assert_eq!(meta["interrupted"], true);
        let n = meta["x"]["shape"][0].as_u64().unwrap();
        assert!(n > 0);
        let x = std::fs::metadata(out.join("X.npy")).unwrap().len();
        assert_eq!(
            x,
            128 + n * 10 * 96 * 96,
            "X.npy holds exactly the samples its header says"
        );
        let y = std::fs::metadata(out.join("Y.npy")).unwrap().len();
        assert_eq!(y, 128 + n * 5 * 96 * 96);
        assert_nothing_left(&out);
        let _ = std::fs::remove_dir_all(&out);
    }
}

#[test]
fn an_interrupted_eval_keeps_its_episodes_and_resumes_to_the_same_tables() {
    let Some(model) = model() else { return };
    let model_s = model.display().to_string();
    let coordinator = bin_dir().join("coordinator");
    let args = |out: &str| {
        [
            "eval",
            "scenarios/blind_corner.yaml",
            "--episodes",
            "8",
            "--threads",
            "1",
            "--model",
            &model_s,
            "--out",
            out,
        ]
        .map(str::to_string)
    };
    let whole = scratch("eval-whole");
    let whole_s = whole.display().to_string();
    let whole_args = args(&whole_s);
    let refs: Vec<&str> = whole_args.iter().map(String::as_str).collect();
    let o = mate_e2e::run_with_timeout(&coordinator, &refs, PROGRESS_GUARD);
    assert!(o.status.success());
    let expected = mate_e2e::eval_outputs(&whole.join("blind_corner"));
    assert!(expected.len() > 10, "{expected:?}");
    for (signal, status) in [("-INT", 130), ("-TERM", 143)] {
        let out = scratch(&format!("eval{signal}"));
        let out_s = out.display().to_string();
        let a = args(&out_s);
        let refs: Vec<&str> = a.iter().map(String::as_str).collect();
        let (code, _) = signal_partway(&coordinator, &refs, "episode 2/8", signal);
        assert_eq!(code, status, "{signal}");
        let store = std::fs::read_to_string(out.join("blind_corner/episodes.jsonl")).unwrap();
        let kept = store.lines().count() - 1; // the header line
        assert!((2..8).contains(&kept), "{kept} episodes kept");
        assert!(store.ends_with('\n'), "no torn line");
        assert_nothing_left(&out);
        let o = mate_e2e::run_with_timeout(&coordinator, &refs, PROGRESS_GUARD);
        assert!(o.status.success(), "the rerun resumes");
        assert_eq!(
            mate_e2e::eval_outputs(&out.join("blind_corner")),
            expected,
            "{signal}"
        );
        let _ = std::fs::remove_dir_all(&out);
    }
    let _ = std::fs::remove_dir_all(&whole);
}
