//! Processes that die in the middle of a `coordinator run`: agents killed with SIGKILL, with
//! and without `--restart on-failure` (the restarted agent rejoins and plans again once it has
//! T⁻ frames), and a killed sim-server, which ends the run with the figures of every whole
//! frame and nothing left running, in lockstep and on the clock. The figures print with `--nocapture`. (A restarted router
//! of the several-hosts recipe: tests/tests/hosts.rs.)

use mate_coordinator::{ConfigSummary, Summary};
use mate_e2e::{bin_dir, children_matching, model, processes_mentioning, read_json, scratch};
use std::io::BufRead;
use std::process::{Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

const SCENARIO: &str = "scenarios/crisscross.yaml";
const N_COM: usize = 15;
const EPISODES: usize = 6;
/// The stderr line after which the processes are killed: the second episode is over.
const KILL_AFTER: &str = "episode 2/6";
const TIMEOUT: Duration = Duration::from_secs(600);

/// `coordinator run` of the case into `out` with `extra` flags; once its stderr says
/// [`KILL_AFTER`], SIGKILL to its children matching each of `victims` (argument lists).
/// Returns its exit status, the seconds from the kill to its exit and its run name (every
/// child's `--run`).
fn run_killing(
    out: &std::path::Path,
    extra: &[&str],
    victims: &[Vec<&str>],
) -> (ExitStatus, f64, String) {
    let model = model().expect("the shipped model");
    let (out_s, model_s) = (out.display().to_string(), model.display().to_string());
    let n = N_COM.to_string();
    let episodes = EPISODES.to_string();
    let mut args = vec![
        "run",
        SCENARIO,
        "--episodes",
        &episodes,
        "--seed",
        "5",
        "--n-com",
        &n,
        "--out",
        &out_s,
        "--model",
        &model_s,
    ];
    args.extend_from_slice(extra);
    let mut child = Command::new(bin_dir().join("coordinator"))
        .args(&args)
        .current_dir(mate_e2e::workspace())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let rx = mate_e2e::when_stderr_says(&mut child, KILL_AFTER);
    let stdout = child.stdout.take().unwrap();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stdout)
            .lines()
            .map_while(Result::ok)
        {
            eprintln!("{line}");
        }
    });
    rx.recv_timeout(TIMEOUT)
        .expect("the second episode never ended");
    // Into the third episode (about 4 s on two cores), so that a restarted agent comes back
    // in the middle of one.
    std::thread::sleep(Duration::from_millis(1500));
    for needles in victims {
        let found = children_matching(pid, needles);
        assert_eq!(found.len(), 1, "one child {needles:?} of the coordinator");
        let killed = Command::new("kill")
            .args(["-9", &found[0].to_string()])
            .status();
        assert!(killed.is_ok_and(|s| s.success()));
    }
    let killed_at = Instant::now();
    let deadline = killed_at + TIMEOUT;
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(Instant::now() < deadline, "the run did not end");
        std::thread::sleep(Duration::from_millis(20));
    };
    (
        status,
        killed_at.elapsed().as_secs_f64(),
        format!("r{pid}n{N_COM}"),
    )
}

fn summary(out: &std::path::Path) -> (Summary, ConfigSummary) {
    let s: Summary = serde_json::from_value(read_json(&out.join("summary.json"))).unwrap();
    let c = s.configs[0].clone();
    (s, c)
}

#[test]
fn killed_agents_are_restarted_and_plan_again_within_t_past_frames() {
    if model().is_none() {
        return;
    }
    let t_past = mate_scenario::Scenario::load(mate_e2e::workspace().join(SCENARIO))
        .unwrap()
        .timing
        .t_past as u32;
    let mut figures = Vec::new();
    for slots in [vec![2], vec![1, 5, 9]] {
        let ids: Vec<String> = slots.iter().map(u32::to_string).collect();
        let victims: Vec<Vec<&str>> = ids.iter().map(|id| vec!["run", "--id", id]).collect();
        let mut lost = Vec::new();
        for restart in ["on-failure", "never"] {
            let out = scratch(&format!("restart-{restart}-{}", slots.len()));
            let (status, _, _) = run_killing(&out, &["--restart", restart], &victims);
            assert!(status.success(), "the run completes: {status:?}");
            let (_, c) = summary(&out);
            assert_eq!(c.lost_agents, slots, "{restart}");
            assert!(c.instances > 0);
            if restart == "on-failure" {
                assert_eq!(c.restarts.len(), slots.len());
                assert!(c.restarts.iter().all(|r| slots.contains(&r.slot)));
                for &slot in &slots {
                    let a = c.absences.iter().find(|a| a.slot == slot).unwrap();
                    let (back, planning) = (a.back.unwrap(), a.planning);
                    // A driver that is back in the middle of an episode plans again as soon as
                    // it has T⁻ frames: T⁻ − 1 frames after its first.
                    if let Some(p) = planning.filter(|p| p.episode == back.episode) {
                        assert!(
                            p.frame - back.frame < t_past + 1,
                            "agent {slot}: back at {back:?}, planning at {p:?}"
                        );
                    }
                    figures.push(format!(
                        "agent {slot} (of {} killed): back {} frame(s) after it went, planning {} \
                         frame(s) after that, {} instance(s) lost",
                        slots.len(),
                        frames_between(a.gone, back),
                        planning.map_or("never".into(), |p| frames_between(back, p).to_string()),
                        a.lost_instances
                    ));
                }
                assert!(
                    c.absences.iter().any(|a| a.planning.is_some()),
                    "a restarted agent plans again"
                );
            } else {
                assert!(c.restarts.is_empty() && c.absences.iter().all(|a| a.back.is_none()));
                let serve = read_json(&out.join(format!("serve-n{N_COM}.json")));
                let after_death = serve["instances"].as_array().unwrap().iter().any(|i| {
                    slots.contains(&(i["slot"].as_u64().unwrap() as u32))
                        && i["episode"].as_u64().unwrap() > 2
                });
                assert!(!after_death, "no plan of a dead agent after its death");
            }
            let eligible = c.instances + c.lost_instances;
            figures.push(format!(
                "{} agent(s) killed, --restart {restart}: {} of {eligible} instances lost",
                slots.len(),
                c.lost_instances
            ));
            lost.push(c.lost_instances);
            let _ = std::fs::remove_dir_all(out);
        }
        assert!(lost[0] < lost[1], "restarts lose fewer instances: {lost:?}");
    }
    eprintln!("\n{}", figures.join("\n"));
}

/// Frames from `a` to `b` of the same episode (else the frames of `b`'s episode so far).
fn frames_between(a: mate_wire::message::FrameId, b: mate_wire::message::FrameId) -> u32 {
    if a.episode == b.episode {
        b.frame - a.frame
    } else {
        b.frame
    }
}

#[test]
fn a_killed_sim_server_ends_the_run_with_its_whole_frames_and_nothing_left_running() {
    if model().is_none() {
        return;
    }
    // In lockstep, and on the clock at four times real time. Lockstep waits for every plan,
    // so all of its first two episodes' instances are scored; on the clock a machine too slow
    // for the frame period misses plans, and those instances are lost, not scored: there the
    // frames of the first two episodes must have been played.
    let first_two = sim_server_killed("lockstep", &[], None);
    sim_server_killed("clock ×4", &["--clock", "4"], Some(first_two));
}

/// Kills the sim-server of a run after its second episode and checks what the run kept;
/// returns how many instances the first two episodes had. `first_two`: that number of a
/// lockstep run of the same seeds, for a run on the clock.
fn sim_server_killed(case: &str, extra: &[&str], first_two: Option<usize>) -> usize {
    let out = scratch("sim-killed");
    let (status, secs, run) = run_killing(&out, extra, &[vec!["serve"]]);
    eprintln!("{case}: the run ended {secs:.2} s after the sim-server was killed");
    assert!(!status.success(), "a run whose sim-server died fails");
    assert!(secs < 5.0, "ended {secs:.2} s after the kill");
    let (s, c) = summary(&out);
    let failure = s.failure.expect("the summary says why it ended");
    assert!(
        failure.contains("sim-server") && failure.contains("died"),
        "{failure}"
    );
    assert!(s.interrupted);
    // Two episodes were over when it was killed, and whatever whole frames followed.
    let serve = read_json(&out.join(format!("serve-n{N_COM}.json")));
    assert_eq!(serve["interrupted"], true);
    let scored: Vec<u64> = serve["instances"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i["episode"].as_u64().unwrap())
        .collect();
    let in_first_two = scored.iter().filter(|&&e| e < 2).count();
    match first_two {
        None => assert!(
            scored.contains(&0) && scored.contains(&1),
            "{case}: scored episodes {:?}",
            scored.iter().collect::<std::collections::BTreeSet<_>>()
        ),
        Some(n) => {
            let eligible = serve["eligible"].as_u64().unwrap() as usize;
            assert!(
                eligible >= n,
                "{case}: {eligible} instances played, the first two episodes have {n}"
            );
        }
    }
    assert_eq!(
        c.instances as usize,
        serve["instances"].as_array().unwrap().len()
    );
    assert!(!out.join(format!("serve-n{N_COM}.journal")).exists());
    // The coordinator waited for its children; none may be left to init.
    let left = processes_mentioning(&run);
    assert!(left.is_empty(), "still running: {left:?}");
    let _ = std::fs::remove_dir_all(out);
    in_first_two
}
