//! `sim-server serve`: lockstep frames over Zenoh (DESIGN.md, "Processes"). Per frame k it
//! publishes each live agent's observation, waits for the plan of every live agent that is a
//! planning instance (or the frame deadline), scores them with [`Scorer`], and advances. Who is
//! alive comes from the agents' liveliness tokens: a killed agent's token disappears and it is
//! not waited for again; its instances are counted as lost. Malformed or stale plans are
//! counted and dropped.

use crate::groundtruth::{GenerateError, GroundTruth};
use crate::scoring::{InstanceRecord, ScoreError, Scorer, Tally, observation_message};
use crate::sensors::{Observation, Sensors};
use mate_net::{NetError, NetSettings};
use mate_planner::DictionaryId;
use mate_scenario::Scenario;
use mate_wire::keys;
use mate_wire::message::{self, Control, FrameId, PlanMsg};
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;
use std::future::Future;
use std::time::{Duration, Instant};
use tracing::warn;
use zenoh::qos::CongestionControl;
use zenoh::sample::SampleKind;

#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error(transparent)]
    Net(#[from] NetError),
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error(transparent)]
    Generate(#[from] GenerateError),
    #[error(transparent)]
    Score(#[from] ScoreError),
    #[error("no agent of run `{run}` became alive within {secs} s (expected {expected})")]
    NoAgents {
        run: String,
        secs: u64,
        expected: usize,
    },
    #[error("interrupted")]
    Interrupted,
}

fn zerr(e: impl std::fmt::Display) -> ServeError {
    ServeError::Zenoh(e.to_string())
}

#[derive(Clone, Debug)]
pub struct ServeConfig {
    pub run: String,
    pub scenario: Scenario,
    pub episodes: usize,
    /// Episode e uses seed `seed + e`.
    pub seed: u64,
    pub n_com: usize,
    /// Longest wait for the plans of one frame.
    pub frame_deadline: Duration,
    /// Longest wait for the agents' liveliness tokens at the start.
    pub startup_timeout: Duration,
    pub net: NetSettings,
}

/// Everything one `serve` run measured.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ServeReport {
    pub n_com: usize,
    pub episodes: usize,
    pub seed: u64,
    pub tally: Tally,
    /// Planning instances the episodes contained (scored + lost).
    pub eligible: u64,
    /// Instances without a scored plan: the ego was dead or missed the frame deadline.
    pub lost_instances: u64,
    pub missed_deadlines: u64,
    /// Slots whose liveliness token disappeared during the run.
    pub lost_agents: Vec<u32>,
    pub malformed: u64,
    pub stale_plans: u64,
    /// Plans whose exchange ended by the query deadline.
    pub timed_out_queries: u64,
    pub instances: Vec<InstanceRecord>,
    /// Exchange round latency of every scored plan, microseconds.
    pub latencies_us: Vec<u64>,
    pub wall_s: f64,
}

/// Runs the episodes of one n_com against the agents of `cfg.run`.
pub async fn run(
    cfg: ServeConfig,
    progress: &mut dyn FnMut(&str),
    shutdown: impl Future<Output = ()>,
) -> Result<ServeReport, ServeError> {
    let started = Instant::now();
    let run = cfg.run.as_str();
    let n = cfg.n_com;
    let session = zenoh::open(cfg.net.client_config()?).await.map_err(zerr)?;
    let plans = session
        .declare_subscriber(keys::plan_all(run))
        .await
        .map_err(zerr)?;
    let alive_sub = session
        .liveliness()
        .declare_subscriber(keys::alive_all(run))
        .history(true)
        .await
        .map_err(zerr)?;
    let mut obs_pub = Vec::with_capacity(n);
    for slot in 0..n as u32 {
        obs_pub.push(
            session
                .declare_publisher(keys::obs(run, slot))
                .congestion_control(CongestionControl::Block)
                .await
                .map_err(zerr)?,
        );
    }
    tokio::pin!(shutdown);

    // Start-up: wait for every agent's token.
    let mut alive: BTreeSet<u32> = BTreeSet::new();
    let until = tokio::time::Instant::now() + cfg.startup_timeout;
    while alive.len() < n {
        tokio::select! {
            _ = &mut shutdown => return Err(ServeError::Interrupted),
            _ = tokio::time::sleep_until(until) => break,
            s = alive_sub.recv_async() => {
                let Ok(s) = s else { break };
                if let Some(id) = keys::agent_id_of(s.key_expr().as_str()).filter(|&i| (i as usize) < n) {
                    match s.kind() {
                        SampleKind::Put => { alive.insert(id); }
                        SampleKind::Delete => { alive.remove(&id); }
                    }
                }
            }
        }
    }
    if alive.is_empty() {
        return Err(ServeError::NoAgents {
            run: cfg.run.clone(),
            secs: cfg.startup_timeout.as_secs(),
            expected: n,
        });
    }
    if alive.len() < n {
        warn!(
            "run {run}: only {} of {n} agents alive at the start",
            alive.len()
        );
    }

    let scorer = Scorer::new()?;
    let mut sensors = Sensors::new(&cfg.scenario.sensors);
    let mut report = ServeReport {
        n_com: n,
        episodes: cfg.episodes,
        seed: cfg.seed,
        ..ServeReport::default()
    };
    let mut observations: Vec<Observation> = vec![Observation::default(); n];
    let mut lost_agents: BTreeSet<u32> = (0..n as u32).filter(|i| !alive.contains(i)).collect();
    for e in 0..cfg.episodes {
        let seed = cfg.seed.wrapping_add(e as u64);
        let gt = GroundTruth::generate(&cfg.scenario, seed)?;
        let comm = gt.communicating(n);
        let episode_start = Instant::now();
        let before = report.tally.instances;
        for k in 0..gt.frames() {
            let at = FrameId {
                episode: e as u32,
                frame: k as u32,
            };
            let mut expected: BTreeSet<u32> = BTreeSet::new();
            for (slot, &vehicle) in comm.iter().enumerate() {
                let slot_id = slot as u32;
                let msg =
                    observation_message(&gt, &mut sensors, vehicle, at, &mut observations[slot]);
                if !alive.contains(&slot_id) {
                    report.eligible += msg.plan as u64;
                    report.lost_instances += msg.plan as u64;
                    continue;
                }
                if msg.plan {
                    report.eligible += 1;
                    expected.insert(slot_id);
                }
                if let Err(err) = obs_pub[slot].put(message::encode(&msg)).await {
                    warn!("observation for agent {slot} not sent: {err}");
                }
            }
            let deadline = tokio::time::Instant::now() + cfg.frame_deadline;
            let mut scored: Vec<(u64, InstanceRecord)> = Vec::new();
            while !expected.is_empty() {
                tokio::select! {
                    _ = &mut shutdown => return Err(ServeError::Interrupted),
                    _ = tokio::time::sleep_until(deadline) => {
                        warn!("episode {e} frame {k}: no plan from agents {expected:?} by the deadline");
                        report.missed_deadlines += expected.len() as u64;
                        report.lost_instances += expected.len() as u64;
                        break;
                    }
                    s = alive_sub.recv_async() => {
                        let Ok(s) = s else { continue };
                        let Some(id) = keys::agent_id_of(s.key_expr().as_str()) else { continue };
                        match s.kind() {
                            SampleKind::Delete if alive.remove(&id) => {
                                progress(&format!("agent {id} is gone (liveliness token lost) at episode {e} frame {k}"));
                                lost_agents.insert(id);
                                if expected.remove(&id) {
                                    report.lost_instances += 1;
                                }
                            }
                            SampleKind::Put if (id as usize) < n && !lost_agents.contains(&id) => {
                                alive.insert(id);
                            }
                            _ => {}
                        }
                    }
                    s = plans.recv_async() => {
                        let Ok(s) = s else { continue };
                        let plan = match PlanMsg::decode(&s.payload().to_bytes(), mate_wire::defaults::CANDIDATES) {
                            Ok(p) => p,
                            Err(err) => {
                                report.malformed += 1;
                                warn!("dropped a plan on {}: {err}", s.key_expr());
                                continue;
                            }
                        };
                        if plan.at != at || !expected.remove(&plan.agent) {
                            warn!("ignored a plan of agent {} for {:?} at {at:?} (exchange {} µs, timed out: {})", plan.agent, plan.at, plan.latency_us, plan.timed_out);
                            report.stale_plans += 1;
                            continue;
                        }
                        let slot = plan.agent as usize;
                        let vehicle = comm[slot];
                        let score = match scorer.score(&gt, vehicle, k, DictionaryId(plan.dictionary), &plan.ranking, &observations[slot].visible) {
                            Ok(s) => s,
                            Err(err) => {
                                report.malformed += 1;
                                report.lost_instances += 1;
                                warn!("agent {slot}: unscorable plan: {err}");
                                continue;
                            }
                        };
                        report.timed_out_queries += plan.timed_out as u64;
                        report.latencies_us.push(plan.latency_us);
                        scored.push((plan.reply_bytes, InstanceRecord {
                            episode: at.episode,
                            frame: at.frame,
                            slot: plan.agent,
                            vehicle: vehicle as u32,
                            ranking: plan.ranking,
                            replies: plan.replies,
                            payload_bytes: plan.payload_bytes,
                            score,
                        }));
                    }
                }
            }
            // In slot order, whatever the arrival order: the tallies' float sums then match the
            // in-process run bit for bit.
            scored.sort_by_key(|(_, r)| r.slot);
            for (reply_bytes, r) in scored {
                report
                    .tally
                    .add(&r.score, r.replies, r.payload_bytes, reply_bytes);
                report.instances.push(r);
            }
            if k % 10 == 9 {
                tracing::info!(
                    "n_com {n}: episode {}/{} frame {k}/{}",
                    e + 1,
                    cfg.episodes,
                    gt.frames()
                );
            }
        }
        progress(&format!(
            "n_com {n}: episode {}/{} (seed {seed}): {} instances scored, {} lost so far, {:.1} s",
            e + 1,
            cfg.episodes,
            report.tally.instances - before,
            report.lost_instances,
            episode_start.elapsed().as_secs_f64()
        ));
    }
    let control = session
        .declare_publisher(keys::control(run))
        .congestion_control(CongestionControl::Block)
        .await
        .map_err(zerr)?;
    if let Err(err) = control.put(message::encode(&Control::Done)).await {
        warn!("end of run not announced: {err}");
    }
    // Let the announcement leave before the session closes.
    tokio::time::sleep(Duration::from_millis(200)).await;
    report.lost_agents = lost_agents.into_iter().collect();
    report.wall_s = started.elapsed().as_secs_f64();
    let _ = session.close().await;
    Ok(report)
}
