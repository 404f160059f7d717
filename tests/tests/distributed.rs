//! `coordinator run` with real processes over Zenoh, against the in-process reference run.

use mate_e2e::{
    bin_dir, children_matching, is_dead, model, read_json, run_with_timeout, scored_rows, scratch,
};
use serde_json::Value;
use std::time::Duration;

const SCENARIO: &str = "scenarios/blind_corner.yaml";
const TIMEOUT: Duration = Duration::from_secs(600);

fn coordinator(out: &std::path::Path, model: &std::path::Path, extra: &[&str]) -> Value {
    let coordinator = bin_dir().join("coordinator");
    let (out_s, model_s) = (out.display().to_string(), model.display().to_string());
    let mut args = vec![
        "run",
        SCENARIO,
        "--episodes",
        "1",
        "--seed",
        "3",
        "--n-com",
        "1,4",
        "--out",
        &out_s,
        "--model",
        &model_s,
    ];
    args.extend_from_slice(extra);
    let o = run_with_timeout(&coordinator, &args, TIMEOUT);
    assert!(
        o.status.success(),
        "coordinator {args:?} failed: {:?}",
        o.status
    );
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(table.contains("| n_com |"), "no table printed: {table}");
    read_json(&out.join("summary.json"))
}

/// The summary rows (one per n_com) of `runs`, paired, each checked to have scored instances.
fn rows<const N: usize>(runs: [&Value; N]) -> Vec<[&Value; N]> {
    scored_rows(runs, "configs", "instances")
}

fn f(v: &Value, k: &str) -> f64 {
    v[k].as_f64()
        .unwrap_or_else(|| panic!("summary field {k} missing: {v}"))
}

#[test]
fn distributed_run_reports_real_bytes_and_matches_the_in_process_run() {
    let Some(model) = model() else { return };
    let (dist_dir, ref_dir) = (scratch("distributed"), scratch("in-process"));
    let dist = coordinator(&dist_dir, &model, &[]);
    let reference = coordinator(&ref_dir, &model, &["--in-process"]);
    assert_eq!(dist["scenario"], "blind_corner");
    assert_eq!(
        dist["planner"], reference["planner"],
        "both modes plan alike"
    );
    assert_eq!(
        dist["planner"]["cost"]["safe_distance"], 2.0,
        "{}",
        dist["planner"]
    );
    let rows = rows([&dist, &reference]);
    assert_eq!(rows.len(), 2, "n_com 1 and 4");
    for &[d, r] in &rows {
        for k in [
            "top1_collision_rate",
            "top10_collision_rate",
            "random_collision_rate",
            "oracle_collision_rate",
            "visible_oracle_collision_rate",
            "floor_rate",
        ] {
            assert!((0.0..=1.0).contains(&f(d, k)), "{k} = {}", d[k]);
        }
        assert!(f(d, "payload_bytes") > 0.0, "{d}");
        assert!(f(d, "wire_tx_bytes") > f(d, "payload_bytes"), "{d}");
        assert!(f(d, "wire_rx_bytes") > f(d, "payload_bytes"), "{d}");
        assert_eq!(d["lost_instances"], 0, "{d}");
        same_figures((d, &dist_dir), (r, &ref_dir));
    }
    let n4 = rows[1][0];
    assert!(
        f(n4, "replies") > 0.0,
        "with 4 communicating someone answers: {n4}"
    );
    let per_reply = f(n4, "payload_bytes_per_reply");
    // The default encoding (q6+zstd): at least four times smaller than an f32 reply (9,631 B).
    assert!(per_reply > 0.0 && per_reply < 9631.0 / 4.0, "{per_reply}");
}

/// Checks that one n_com's summary row `d` of the distributed run (written in its directory)
/// gives the in-process row `r`'s figures and rankings, and no deadline was missed; returns
/// the n_com.
fn same_figures(
    (d, dist_dir): (&Value, &std::path::Path),
    (r, ref_dir): (&Value, &std::path::Path),
) -> u64 {
    assert_eq!(
        d["missed_deadlines"], 0,
        "equality needs every deadline met: {d}"
    );
    for k in [
        "n_com",
        "instances",
        "top1_collision_rate",
        "top10_collision_rate",
        "random_collision_rate",
        "oracle_collision_rate",
        "visible_oracle_collision_rate",
        "floor_rate",
        "replies",
        "payload_bytes",
    ] {
        assert_eq!(d[k], r[k], "{k} differs: distributed {d}\nin-process {r}");
    }
    // Rankings, instance by instance.
    let n = d["n_com"].as_u64().unwrap();
    let a = read_json(&dist_dir.join(format!("serve-n{n}.json")));
    let b = read_json(&ref_dir.join(format!("serve-n{n}.json")));
    assert!(
        a["instances"].as_array().is_some_and(|v| !v.is_empty()),
        "n_com {n}: no ranked instance in {}",
        dist_dir.display()
    );
    assert_eq!(a["instances"], b["instances"], "n_com {n}: rankings differ");
    n
}

#[test]
fn a_closed_loop_run_drives_the_in_process_trajectories() {
    let Some(model) = model() else { return };
    let (dist_dir, ref_dir) = (scratch("closed-distributed"), scratch("closed-in-process"));
    let closed = ["--closed-loop", "reactive"];
    let dist = coordinator(&dist_dir, &model, &closed);
    let reference = coordinator(&ref_dir, &model, &[&closed[..], &["--in-process"]].concat());
    assert_eq!(dist["closed_loop"], "reactive", "{dist}");
    let rows = rows([&dist, &reference]);
    assert_eq!(rows.len(), 2, "n_com 1 and 4");
    for [d, r] in rows {
        let n = same_figures((d, &dist_dir), (r, &ref_dir));
        assert_eq!(d["drive"], r["drive"], "n_com {n}: outcomes differ");
        let a = read_json(&dist_dir.join(format!("serve-n{n}.json")));
        let b = read_json(&ref_dir.join(format!("serve-n{n}.json")));
        let drives = a["drives"].as_array().unwrap();
        assert_eq!(drives.len(), 1, "one episode");
        assert_eq!(
            a["drives"], b["drives"],
            "n_com {n}: drivers' outcomes differ"
        );
        let outcomes = drives[0]["outcomes"].as_array().unwrap();
        assert!(!outcomes.is_empty());
        for o in outcomes {
            let completion = o["route_completion"].as_f64().unwrap();
            assert!(completion > 0.0 && completion <= 1.0, "{o}");
        }
    }
}

/// `--forecaster` reaches every agent process: planning on the kinematic roll-out of their
/// own tracks, the agents rank as the in-process run with the same forecaster does, and not
/// as the network's in-process run.
#[test]
fn agents_plan_with_the_kinematic_forecaster_as_the_in_process_run_does() {
    let Some(model) = model() else { return };
    let (dist_dir, ref_dir) = (
        scratch("kinematic-distributed"),
        scratch("kinematic-in-process"),
    );
    let kinematic = ["--forecaster", "kinematic"];
    let dist = coordinator(&dist_dir, &model, &kinematic);
    let reference = coordinator(
        &ref_dir,
        &model,
        &[&kinematic[..], &["--in-process"]].concat(),
    );
    assert_eq!(
        dist["planner"]["forecaster"], "kinematic",
        "{}",
        dist["planner"]
    );
    assert_eq!(dist["planner"], reference["planner"]);
    let rows = rows([&dist, &reference]);
    assert_eq!(rows.len(), 2, "n_com 1 and 4");
    for [d, r] in rows {
        same_figures((d, &dist_dir), (r, &ref_dir));
    }
    let net_dir = scratch("network-in-process");
    coordinator(&net_dir, &model, &["--in-process"]);
    let ranked = |dir: &std::path::Path| read_json(&dir.join("serve-n4.json"))["instances"].clone();
    assert_ne!(
        ranked(&dist_dir),
        ranked(&net_dir),
        "the network ranks otherwise"
    );
}

#[test]
fn a_secure_run_gives_the_in_process_figures_with_private_credentials() {
    let Some(model) = model() else { return };
    let (secure_dir, ref_dir) = (scratch("secure-distributed"), scratch("secure-in-process"));
    let secure = coordinator(&secure_dir, &model, &["--secure"]);
    let reference = coordinator(&ref_dir, &model, &["--in-process"]);
    let rows = rows([&secure, &reference]);
    assert_eq!(rows.len(), 2, "n_com 1 and 4");
    for &[d, r] in &rows {
        same_figures((d, &secure_dir), (r, &ref_dir));
    }
    assert!(f(rows[1][0], "replies") > 0.0, "{}", rows[1][0]);
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let creds = secure_dir.join("credentials");
        let mode = |p: &std::path::Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&creds), 0o700);
        for user in ["sim-server", "agent-0", "agent-3", "router"] {
            assert_eq!(mode(&creds.join(format!("{user}.key"))), 0o600, "{user}");
        }
    }
}

#[test]
fn a_lossy_late_link_gives_the_in_process_figures_and_fewer_bytes() {
    let Some(model) = model() else { return };
    let link = [
        "--set",
        "conditions.link.loss=0.3",
        "--set",
        "conditions.link.latency_ms=50",
    ];
    let (lossy_dir, ref_dir, ideal_dir) = (
        scratch("lossy-distributed"),
        scratch("lossy-in-process"),
        scratch("ideal-distributed"),
    );
    let lossy = coordinator(&lossy_dir, &model, &link);
    let reference = coordinator(&ref_dir, &model, &[&link[..], &["--in-process"]].concat());
    let ideal = coordinator(&ideal_dir, &model, &[]);
    assert_eq!(
        lossy["sets"],
        serde_json::json!(["conditions.link.loss=0.3", "conditions.link.latency_ms=50"])
    );
    let rows = rows([&lossy, &reference, &ideal]);
    assert_eq!(rows.len(), 2, "n_com 1 and 4");
    for [d, r, i] in rows {
        assert_eq!(
            d["timed_out_queries"], 0,
            "a 100 ms round trip meets 200 ms: {d}"
        );
        let n = same_figures((d, &lossy_dir), (r, &ref_dir));
        if n > 1 {
            assert!(f(d, "replies") < f(i, "replies"), "lossy {d}\nideal {i}");
            assert!(f(d, "replies") > 0.0, "{d}");
            assert!(
                f(d, "wire_tx_bytes") < f(i, "wire_tx_bytes"),
                "a lost reply is never sent: lossy {d}\nideal {i}"
            );
        }
    }
    for dir in [lossy_dir, ref_dir, ideal_dir] {
        let _ = std::fs::remove_dir_all(dir);
    }
}

#[test]
fn noisy_poses_and_a_degraded_lidar_give_the_in_process_figures() {
    let Some(model) = model() else { return };
    let world = [
        "--set",
        "conditions.pose_noise.sigma_m=0.5",
        "--set",
        "conditions.pose_noise.sigma_deg=2",
        "--set",
        "conditions.lidar.dropout=0.3",
        "--set",
        "conditions.lidar.range_m=15",
    ];
    let (dist_dir, ref_dir) = (scratch("noisy-distributed"), scratch("noisy-in-process"));
    let dist = coordinator(&dist_dir, &model, &world);
    let reference = coordinator(&ref_dir, &model, &[&world[..], &["--in-process"]].concat());
    let rows = rows([&dist, &reference]);
    assert_eq!(rows.len(), 2, "n_com 1 and 4");
    for [d, r] in rows {
        same_figures((d, &dist_dir), (r, &ref_dir));
    }
    for dir in [dist_dir, ref_dir] {
        let _ = std::fs::remove_dir_all(dir);
    }
}

#[cfg(target_os = "linux")]
#[test]
fn children_die_with_a_coordinator_killed_by_sigkill() {
    let Some(model) = model() else { return };
    let out = scratch("sigkill");
    let (out_s, model_s) = (out.display().to_string(), model.display().to_string());
    let mut child = std::process::Command::new(bin_dir().join("coordinator"))
        .args([
            "run",
            SCENARIO,
            "--episodes",
            "3",
            "--n-com",
            "3",
            "--out",
            &out_s,
            "--model",
            &model_s,
        ])
        .current_dir(mate_e2e::workspace())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let rx = mate_e2e::when_stderr_says(&mut child, "episode 1/3");
    rx.recv_timeout(TIMEOUT)
        .expect("the first episode never ended");
    let children = children_matching(pid, &[]);
    assert_eq!(children.len(), 4, "sim-server and 3 agents: {children:?}");
    child.kill().unwrap(); // SIGKILL: the coordinator runs no cleanup of its own
    child.wait().unwrap();
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    while !children.iter().all(|&c| is_dead(c)) && std::time::Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
    }
    let alive: Vec<u32> = children.into_iter().filter(|&c| !is_dead(c)).collect();
    assert!(alive.is_empty(), "orphans still running: {alive:?}");
}
