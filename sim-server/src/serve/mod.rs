//! `sim-server serve`: lockstep frames over Zenoh (docs/design.md, "Processes"). Per frame k
//! it publishes each live agent's observation, waits for the plan of every live agent that is
//! a planning instance (or the frame deadline), scores them with [`Scorer`], and advances. Who
//! is alive comes from the agents' liveliness tokens ([`presence`]): a killed agent's token
//! disappears, it is no longer waited for and its instances are counted as lost; a token that
//! comes back (a restarted agent) takes part again once its history is whole. Malformed or
//! stale plans are counted and dropped. Stopped by `shutdown`, it discards the frame in
//! flight, tells the agents the run is over and returns what it scored so far, marked
//! `interrupted`. With a [`journal`], every finished frame is also on disk as it ends, so
//! that a killed sim-server's run keeps what it scored.
//!
//! With a [`clock`] the frames run on the wall clock instead of waiting for the plans; every
//! scored plan's stage times ([`StageTimes`]) are kept in either mode.

pub mod clock;
mod journal;
pub mod presence;
mod stages;

pub use clock::{Clock, ClockReport};
pub use journal::replay;
pub use presence::Absence;
pub use stages::StageTimes;

use crate::drive::{Others, Outcome};
use crate::episode::Episode;
use crate::groundtruth::{GenerateError, GroundTruth};
use crate::scoring::{InstanceRecord, ScoreError, Scorer, Tally};
use crate::sensors::{Observation, Sensors};
use clock::{LastPlan, Schedule, Slot};
use journal::Journal;
use mate_net::{NetError, NetSettings};
use mate_planner::DictionaryId;
use mate_scenario::Scenario;
use mate_wire::keys;
use mate_wire::message::{self, Control, FrameId, PlanMsg, now_us};
use presence::{Presence, Role};
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;
use std::future::Future;
use std::path::PathBuf;
use std::pin::Pin;
use std::time::{Duration, Instant};
use tracing::warn;
use zenoh::Session;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::CongestionControl;
use zenoh::sample::{Sample, SampleKind};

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
    /// `shutdown` resolved; [`run`] turns it into a report marked `interrupted`.
    #[error("interrupted")]
    Interrupted,
    #[error("journal {}: {error}", path.display())]
    Journal {
        path: PathBuf,
        error: std::io::Error,
    },
}

/// What [`run`] tells its caller as it goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ServeEvent<'a> {
    /// Every agent that will take part is alive; frame 0 is next.
    Started { alive: usize },
    /// A line for the user (an episode done, an agent gone).
    Progress(&'a str),
}

/// What `sim-server serve` prints on stdout at [`ServeEvent::Started`], so that a parent can
/// tell a child that dies at start-up from one that dies during the run.
pub const STARTED_LINE: &str = "started";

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
    /// Closed loop (`drive`): the drivers execute their plans, the others behave so; None is
    /// the paper's open loop.
    pub closed_loop: Option<Others>,
    /// Where to journal every finished frame ([`journal`]); the caller removes it once it
    /// has the report.
    pub journal: Option<PathBuf>,
    /// Frames on the wall clock ([`clock`]); None is lockstep.
    pub clock: Option<Clock>,
}

/// One closed-loop episode's outcome for every driver.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DriveRecord {
    pub episode: u32,
    pub seed: u64,
    /// How the others behaved.
    pub others: Others,
    /// By driver (agent id ascending).
    pub outcomes: Vec<Outcome>,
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
    /// Slots whose liveliness token disappeared during the run (whether or not they came
    /// back).
    pub lost_agents: Vec<u32>,
    /// Each time a slot's token disappeared, when it came back and planned again, and the
    /// instances that cost.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub absences: Vec<Absence>,
    pub malformed: u64,
    /// Plans whose payload names another agent than the key they came on (which, in a secure
    /// run, only that agent may publish on): dropped.
    #[serde(default)]
    pub impostor_plans: u64,
    pub stale_plans: u64,
    /// Plans whose exchange ended by the query deadline.
    pub timed_out_queries: u64,
    pub instances: Vec<InstanceRecord>,
    /// Exchange round latency of every scored plan, microseconds.
    pub latencies_us: Vec<u64>,
    /// Every scored plan's stage times, in the order of `instances`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub stages: Vec<StageTimes>,
    /// On the clock: what it measured beyond the lockstep figures; None in lockstep.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clock: Option<ClockReport>,
    pub wall_s: f64,
    /// Stopped before its last episode: the figures cover the frames scored until then.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub interrupted: bool,
    /// Closed loop: each finished episode's outcomes (the instances above are then scored
    /// against the closed loop's prediction, `drive`'s module doc).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub drives: Vec<DriveRecord>,
}

/// Runs the episodes of one n_com against the agents of `cfg.run`.
pub async fn run(
    cfg: ServeConfig,
    events: &mut dyn FnMut(ServeEvent<'_>),
    shutdown: impl Future<Output = ()>,
) -> Result<ServeReport, ServeError> {
    let started = Instant::now();
    let endpoints = Endpoints::open(&cfg).await?;
    tokio::pin!(shutdown);
    let alive = match endpoints.wait_for_agents(&cfg, &mut shutdown).await {
        Ok(alive) => alive,
        Err(ServeError::Interrupted) => BTreeSet::new(),
        Err(e) => return Err(e),
    };
    let mut server = Server::new(&cfg, alive, started)?;
    let mut interrupted = server.presence.alive().is_empty();
    if !interrupted {
        events(ServeEvent::Started {
            alive: server.presence.alive().len(),
        });
    }
    let mut progress = |line: &str| events(ServeEvent::Progress(line));
    for e in 0..cfg.episodes {
        if interrupted {
            break;
        }
        match server
            .episode(&endpoints, e, &mut progress, &mut shutdown)
            .await
        {
            Err(ServeError::Interrupted) => interrupted = true,
            other => other?,
        }
    }
    endpoints.announce_done(&cfg.run).await?;
    server.update_presence();
    let mut report = server.report;
    report.wall_s = started.elapsed().as_secs_f64();
    report.interrupted = interrupted;
    let _ = endpoints.session.close().await;
    Ok(report)
}

/// The run's Zenoh session and what it declared: every agent's plans and liveliness, and one
/// observation publisher per slot.
struct Endpoints {
    session: Session,
    plans: Subscriber<FifoChannelHandler<Sample>>,
    alive: Subscriber<FifoChannelHandler<Sample>>,
    observations: Vec<Publisher<'static>>,
}

impl Endpoints {
    async fn open(cfg: &ServeConfig) -> Result<Self, ServeError> {
        let run = cfg.run.as_str();
        let session = zenoh::open(cfg.net.client_config()?).await.map_err(zerr)?;
        let plans = session
            .declare_subscriber(keys::plan_all(run))
            .await
            .map_err(zerr)?;
        let alive = session
            .liveliness()
            .declare_subscriber(keys::alive_all(run))
            .history(true)
            .await
            .map_err(zerr)?;
        let mut observations = Vec::with_capacity(cfg.n_com);
        for slot in 0..cfg.n_com as u32 {
            observations.push(
                session
                    .declare_publisher(keys::obs(run, slot))
                    .congestion_control(CongestionControl::Block)
                    .await
                    .map_err(zerr)?,
            );
        }
        Ok(Self {
            session,
            plans,
            alive,
            observations,
        })
    }

    /// Start-up: collects the slots whose token appears before `cfg.startup_timeout`, until
    /// all n_com are alive. Fewer is a warning, none an error.
    async fn wait_for_agents<F: Future<Output = ()>>(
        &self,
        cfg: &ServeConfig,
        shutdown: &mut Pin<&mut F>,
    ) -> Result<BTreeSet<u32>, ServeError> {
        let n = cfg.n_com;
        let mut alive: BTreeSet<u32> = BTreeSet::new();
        let until = tokio::time::Instant::now() + cfg.startup_timeout;
        while alive.len() < n {
            tokio::select! {
                _ = shutdown.as_mut() => return Err(ServeError::Interrupted),
                _ = tokio::time::sleep_until(until) => break,
                s = self.alive.recv_async() => {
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
                "run {}: only {} of {n} agents alive at the start",
                cfg.run,
                alive.len()
            );
        }
        Ok(alive)
    }

    /// End of run: tells the agents to exit.
    async fn announce_done(&self, run: &str) -> Result<(), ServeError> {
        let control = self
            .session
            .declare_publisher(keys::control(run))
            .congestion_control(CongestionControl::Block)
            .await
            .map_err(zerr)?;
        if let Err(err) = control.put(message::encode(&Control::Done)).await {
            warn!("end of run not announced: {err}");
        }
        // Let the announcement leave before the session closes.
        tokio::time::sleep(Duration::from_millis(200)).await;
        Ok(())
    }
}

/// What a run carries from frame to frame: who is alive, the sensors and the report.
struct Server<'c> {
    started: Instant,
    journal: Option<Journal>,
    cfg: &'c ServeConfig,
    scorer: Scorer,
    sensors: Sensors,
    /// Each slot's latest sensor output; its `visible` list feeds the visible-only oracle.
    observations: Vec<Observation>,
    /// `Scenario::digest` of the run's scenario, sent with every observation.
    digest: u64,
    presence: Presence,
    report: ServeReport,
    /// On the clock: the frames' times.
    schedule: Option<Schedule>,
    /// Each slot's last scored plan, which a plan that misses its frame falls back on.
    last_plans: Vec<Option<LastPlan>>,
    /// When each slot's observation of the frame in flight was sent, µs since the epoch.
    sent_us: Vec<u64>,
}

impl<'c> Server<'c> {
    fn new(
        cfg: &'c ServeConfig,
        alive: BTreeSet<u32>,
        started: Instant,
    ) -> Result<Self, ServeError> {
        let n = cfg.n_com;
        let journal = match &cfg.journal {
            Some(path) => Some(Journal::create(path).map_err(|error| ServeError::Journal {
                path: path.clone(),
                error,
            })?),
            None => None,
        };
        Ok(Self {
            started,
            journal,
            cfg,
            scorer: Scorer::new()?,
            sensors: Sensors::with_conditions(&cfg.scenario.sensors, &cfg.scenario.conditions),
            observations: vec![Observation::default(); n],
            digest: cfg.scenario.digest(),
            presence: Presence::new(n, cfg.scenario.timing.t_past, alive),
            report: ServeReport {
                n_com: n,
                episodes: cfg.episodes,
                seed: cfg.seed,
                clock: cfg
                    .clock
                    .map(|c| ClockReport::new(c, cfg.scenario.timing.frame_dt)),
                ..ServeReport::default()
            },
            schedule: cfg
                .clock
                .map(|c| Schedule::new(c, cfg.scenario.timing.frame_dt)),
            last_plans: vec![None; n],
            sent_us: vec![0; n],
        })
    }

    async fn episode<F: Future<Output = ()>>(
        &mut self,
        endpoints: &Endpoints,
        e: usize,
        progress: &mut dyn FnMut(&str),
        shutdown: &mut Pin<&mut F>,
    ) -> Result<(), ServeError> {
        let n = self.cfg.n_com;
        let seed = self.cfg.seed.wrapping_add(e as u64);
        let gt = GroundTruth::generate(&self.cfg.scenario, seed)?;
        let mut episode = Episode::new(gt, n, self.cfg.closed_loop);
        let frames = episode.frames();
        // On the clock each episode's frame 0 starts once its world exists.
        if let Some(s) = self.schedule.as_mut() {
            s.restart();
        }
        let episode_start = Instant::now();
        let before = self.report.tally.instances;
        for k in 0..frames {
            let at = FrameId {
                episode: e as u32,
                frame: k as u32,
            };
            // Tokens that came and went since the last wait (frames outside the planning
            // window wait for nothing), so that a slot's absence begins when it began.
            while let Ok(Some(s)) = endpoints.alive.try_recv() {
                self.on_liveliness(&s, at, &mut BTreeSet::new(), progress);
            }
            if self.presence.alive().is_empty() {
                self.wait_for_return(endpoints, at, progress, shutdown)
                    .await?;
                if let Some(s) = self.schedule.as_mut() {
                    s.restart();
                }
            }
            let slot = self.start_frame(shutdown).await?;
            let reply_deadline_us = slot.as_ref().map(|s| s.reply_deadline_us);
            let expected = self
                .publish_observations(endpoints, &episode, at, reply_deadline_us)
                .await;
            let frame_end = slot.as_ref().map(|s| s.end);
            let scored = self
                .collect_plans(
                    endpoints, &episode, at, expected, frame_end, progress, shutdown,
                )
                .await?;
            self.drive(&mut episode, &scored)?;
            self.tally(scored);
            if k + 1 == frames {
                self.record_drives(&episode, e, seed);
            }
            self.journal(at)?;
            if k % 10 == 9 {
                tracing::info!(
                    "n_com {n}: episode {}/{} frame {k}/{frames}",
                    e + 1,
                    self.cfg.episodes,
                );
            }
        }
        progress(&format!(
            "n_com {n}: episode {}/{} (seed {seed}): {} instances scored, {} lost so far, {:.1} s",
            e + 1,
            self.cfg.episodes,
            self.report.tally.instances - before,
            self.report.lost_instances,
            episode_start.elapsed().as_secs_f64()
        ));
        Ok(())
    }

    /// On the clock, waits for the next frame's start and returns its times; in lockstep,
    /// None at once.
    async fn start_frame<F: Future<Output = ()>>(
        &mut self,
        shutdown: &mut Pin<&mut F>,
    ) -> Result<Option<Slot>, ServeError> {
        let Some(schedule) = self.schedule.as_mut() else {
            return Ok(None);
        };
        let slot = schedule.next();
        if tokio::time::Instant::now() > slot.start + schedule.slack()
            && let Some(c) = self.report.clock.as_mut()
        {
            c.late_frames += 1;
        }
        tokio::select! {
            _ = shutdown.as_mut() => return Err(ServeError::Interrupted),
            _ = tokio::time::sleep_until(slot.start) => {}
        }
        Ok(Some(slot))
    }

    /// No agent is alive (all died, or the router is down and every token with it): rather
    /// than run through the frames with no one to plan them, waits up to the start-up
    /// timeout for one to come (back).
    async fn wait_for_return<F: Future<Output = ()>>(
        &mut self,
        endpoints: &Endpoints,
        at: FrameId,
        progress: &mut dyn FnMut(&str),
        shutdown: &mut Pin<&mut F>,
    ) -> Result<(), ServeError> {
        let secs = self.cfg.startup_timeout.as_secs();
        progress(&format!(
            "no agent alive at episode {} frame {}: waiting up to {secs} s for one",
            at.episode, at.frame
        ));
        let until = tokio::time::Instant::now() + self.cfg.startup_timeout;
        while self.presence.alive().is_empty() {
            tokio::select! {
                _ = shutdown.as_mut() => return Err(ServeError::Interrupted),
                _ = tokio::time::sleep_until(until) => {
                    progress(&format!("no agent came back within {secs} s: going on without"));
                    break;
                }
                s = endpoints.alive.recv_async() => {
                    let Ok(s) = s else { break };
                    self.on_liveliness(&s, at, &mut BTreeSet::new(), progress);
                }
            }
        }
        Ok(())
    }

    /// A closed-loop episode's outcomes, once its last frame is driven.
    fn record_drives(&mut self, episode: &Episode, e: usize, seed: u64) {
        if let Some(outcomes) = episode.outcome()
            && let Some(others) = self.cfg.closed_loop
        {
            self.report.drives.push(DriveRecord {
                episode: e as u32,
                seed,
                others,
                outcomes,
            });
        }
    }

    fn update_presence(&mut self) {
        self.report.lost_agents = self.presence.departed();
        self.report.absences = self.presence.absences().to_vec();
        self.report.wall_s = self.started.elapsed().as_secs_f64();
    }

    /// Writes finished frame `at` to the journal, if there is one.
    fn journal(&mut self, at: FrameId) -> Result<(), ServeError> {
        self.update_presence();
        let Some(journal) = self.journal.as_mut() else {
            return Ok(());
        };
        journal
            .frame(at, &mut self.report)
            .map_err(|error| ServeError::Journal {
                path: journal.path().to_owned(),
                error,
            })
    }

    /// Senses every slot's vehicle and sends the live ones their observation; returns the
    /// slots whose plan is awaited ([`Role::Plans`]). The instances of a slot away or
    /// rebuilding its history count as lost.
    async fn publish_observations(
        &mut self,
        endpoints: &Endpoints,
        episode: &Episode,
        at: FrameId,
        reply_deadline_us: Option<u64>,
    ) -> BTreeSet<u32> {
        let mut expected = BTreeSet::new();
        for slot in 0..episode.comm.len() {
            let slot_id = slot as u32;
            let mut msg =
                episode.observation(&mut self.sensors, slot, at, &mut self.observations[slot]);
            msg.scenario = self.digest;
            msg.reply_deadline_us = reply_deadline_us;
            self.report.eligible += msg.plan as u64;
            let role = self.presence.role(slot_id, at, msg.plan);
            match role {
                Role::Plans => {
                    expected.insert(slot_id);
                }
                Role::Rebuilding => {
                    self.report.lost_instances += 1;
                    msg.plan = false;
                }
                Role::Away if msg.plan => self.report.lost_instances += 1,
                _ => {}
            }
            if !role.is_sent() {
                continue;
            }
            msg.sent_us = now_us();
            self.sent_us[slot] = msg.sent_us;
            if let Err(err) = endpoints.observations[slot]
                .put(message::encode(&msg))
                .await
            {
                warn!("observation for agent {slot} not sent: {err}");
            }
        }
        expected
    }

    /// Waits until every `expected` slot has planned, died or missed the frame deadline (in
    /// lockstep) or the frame's end (`frame_end`, on the clock); returns the scored plans with
    /// their reply bytes, in arrival order.
    #[allow(clippy::too_many_arguments)]
    async fn collect_plans<F: Future<Output = ()>>(
        &mut self,
        endpoints: &Endpoints,
        episode: &Episode,
        at: FrameId,
        mut expected: BTreeSet<u32>,
        frame_end: Option<tokio::time::Instant>,
        progress: &mut dyn FnMut(&str),
        shutdown: &mut Pin<&mut F>,
    ) -> Result<Vec<(u64, InstanceRecord)>, ServeError> {
        let deadline =
            frame_end.unwrap_or_else(|| tokio::time::Instant::now() + self.cfg.frame_deadline);
        let mut scored = Vec::new();
        while !expected.is_empty() {
            tokio::select! {
                _ = shutdown.as_mut() => return Err(ServeError::Interrupted),
                _ = tokio::time::sleep_until(deadline), if frame_end.is_some() => {
                    for slot in std::mem::take(&mut expected) {
                        self.fall_back(episode, slot, at);
                    }
                }
                _ = tokio::time::sleep_until(deadline), if frame_end.is_none() => {
                    warn!("episode {} frame {}: no plan from agents {expected:?} by the deadline", at.episode, at.frame);
                    self.report.missed_deadlines += expected.len() as u64;
                    self.report.lost_instances += expected.len() as u64;
                    for &slot in &expected {
                        self.presence.charge(slot);
                    }
                    break;
                }
                s = endpoints.alive.recv_async() => {
                    let Ok(s) = s else { continue };
                    self.on_liveliness(&s, at, &mut expected, progress);
                }
                s = endpoints.plans.recv_async() => {
                    let Ok(s) = s else { continue };
                    if let Some(record) = self.on_plan(&s, episode, at, &mut expected) {
                        scored.push(record);
                    }
                }
            }
        }
        Ok(scored)
    }

    /// A token that disappears loses its slot (and the instance it owed) until it appears
    /// again ([`presence`]).
    fn on_liveliness(
        &mut self,
        s: &Sample,
        at: FrameId,
        expected: &mut BTreeSet<u32>,
        progress: &mut dyn FnMut(&str),
    ) {
        let Some(id) = keys::agent_id_of(s.key_expr().as_str()) else {
            return;
        };
        match s.kind() {
            SampleKind::Delete => {
                let owed = expected.remove(&id);
                if self.presence.gone(id, at, owed) {
                    progress(&format!(
                        "agent {id} is gone (liveliness token lost) at episode {} frame {}",
                        at.episode, at.frame
                    ));
                    self.report.lost_instances += owed as u64;
                }
            }
            SampleKind::Put => {
                if !self.presence.alive().contains(&id) && (id as usize) < self.cfg.n_com {
                    progress(&format!(
                        "agent {id} is alive at episode {} frame {}: it takes part from the \
                         next frame",
                        at.episode, at.frame
                    ));
                }
                self.presence.arrived(id);
            }
        }
    }

    /// Decodes and scores one plan of frame `at`. A plan that does not decode or score is
    /// malformed, one for another frame or from a slot not awaited is stale; both are dropped.
    fn on_plan(
        &mut self,
        s: &Sample,
        episode: &Episode,
        at: FrameId,
        expected: &mut BTreeSet<u32>,
    ) -> Option<(u64, InstanceRecord)> {
        let report = &mut self.report;
        let plan = match PlanMsg::decode(&s.payload().to_bytes(), mate_wire::defaults::CANDIDATES) {
            Ok(p) => p,
            Err(err) => {
                report.malformed += 1;
                warn!("dropped a plan on {}: {err}", s.key_expr());
                return None;
            }
        };
        if keys::agent_id_of(s.key_expr().as_str()) != Some(plan.agent) {
            report.impostor_plans += 1;
            warn!(
                "dropped a plan on {} that claims to be agent {}",
                s.key_expr(),
                plan.agent
            );
            return None;
        }
        if let Some(c) = report.clock.as_mut()
            && plan.at < at
        {
            // On the clock a plan of a frame that is over missed it; it fell back already.
            c.late_plans += 1;
            return None;
        }
        if plan.at != at || !expected.remove(&plan.agent) {
            warn!(
                "ignored a plan of agent {} for {:?} at {at:?} (exchange {} µs, timed out: {})",
                plan.agent, plan.at, plan.latency_us, plan.timed_out
            );
            report.stale_plans += 1;
            return None;
        }
        let slot = plan.agent as usize;
        let vehicle = episode.comm[slot];
        let score = match self.scorer.score(
            episode.truth(),
            vehicle,
            at.frame as usize,
            DictionaryId(plan.dictionary),
            &plan.ranking,
            &self.observations[slot].visible,
        ) {
            Ok(s) => s,
            Err(err) => {
                report.malformed += 1;
                report.lost_instances += 1;
                self.presence.charge(plan.agent);
                warn!("agent {slot}: unscorable plan: {err}");
                return None;
            }
        };
        self.presence.planned(plan.agent, at);
        if let Some(&top) = plan.ranking.first() {
            self.last_plans[slot] = Some(LastPlan {
                at,
                dictionary: DictionaryId(plan.dictionary),
                top: top as usize,
            });
        }
        report.stages.push(StageTimes::of(
            plan.agent,
            self.sent_us[slot],
            &plan.stamps,
            now_us(),
        ));
        report.timed_out_queries += plan.timed_out as u64;
        report.latencies_us.push(plan.latency_us);
        let reply_bytes = plan.reply_bytes;
        Some((reply_bytes, InstanceRecord::of_plan(plan, vehicle, score)))
    }

    /// On the clock: `slot`'s plan of frame `at` is not in by the frame's end. It falls back on
    /// its last plan of the episode ([`clock`]); without one, the instance is lost.
    fn fall_back(&mut self, episode: &Episode, slot: u32, at: FrameId) {
        let vehicle = episode.comm[slot as usize];
        let last = self.last_plans[slot as usize].filter(|l| l.at.episode == at.episode);
        let outcome = match last {
            Some(_) if episode.is_closed_loop() => Some(false),
            Some(l) => self
                .scorer
                .dictionary(l.dictionary)
                .ok()
                .and_then(|d| clock::continuation_collides(episode.truth(), vehicle, d, l, at)),
            None => None,
        };
        let Some(c) = self.report.clock.as_mut() else {
            return;
        };
        c.missed_plans += 1;
        match outcome {
            Some(collides) => {
                c.fallbacks += 1;
                c.fallback_collisions += collides as u64;
            }
            None => self.report.lost_instances += 1,
        }
    }

    /// Ends the frame: in a closed loop, each scored plan's vehicle drives its top-1 candidate
    /// (a vehicle without one goes on with what it had).
    fn drive(
        &self,
        episode: &mut Episode,
        scored: &[(u64, InstanceRecord)],
    ) -> Result<(), ServeError> {
        if !episode.is_closed_loop() {
            return Ok(());
        }
        let plans = scored
            .iter()
            .filter_map(|(_, r)| {
                Some((
                    r.vehicle as usize,
                    DictionaryId(r.dictionary),
                    *r.ranking.first()?,
                ))
            })
            .map(|(v, id, top)| Ok((v, self.scorer.dictionary(id)?, top as usize)))
            .collect::<Result<Vec<_>, ScoreError>>()?;
        episode.advance(&plans);
        Ok(())
    }

    /// Adds one frame's scored plans to the report.
    fn tally(&mut self, mut scored: Vec<(u64, InstanceRecord)>) {
        // In slot order, whatever the arrival order: the tallies' float sums then match the
        // in-process run bit for bit.
        scored.sort_by_key(|(_, r)| r.slot);
        for (reply_bytes, r) in scored {
            self.report
                .tally
                .add(&r.score, r.replies, r.payload_bytes, reply_bytes);
            self.report.instances.push(r);
        }
    }
}
