//! Frames on the wall clock (`sim-server serve --clock RATE`): frame k of an episode starts
//! k · period after its first, period = the scenario's frame period / RATE, whatever the
//! agents do. Each observation tells its ego when to stop waiting for replies (a share of the
//! frame); the frame ends when the next one starts, and a plan not in by then missed it. A
//! missed plan falls back on the vehicle's previous one: in a closed loop the vehicle drives
//! on with it, in open loop the instance is scored as that plan's continuation and counted
//! apart from the plans on time ([`ClockReport`]). Lockstep stays the default; this mode is not
//! reproducible (the same seed gives the same scenario, not the same outcomes).

use crate::collision::candidate_collides;
use crate::groundtruth::GroundTruth;
use mate_planner::dictionary::waypoint_time;
use mate_planner::{Dictionary, DictionaryId};
use mate_wire::message::FrameId;
use serde::{Deserialize, Serialize};
use std::time::Duration;
use tokio::time::Instant;

/// The real-time factor and the share of each frame an ego waits for replies.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Clock {
    /// 1 is real time, 2 twice as fast.
    pub rate: f64,
    /// In (0, 1): after this share of the frame an ego fuses what it has.
    pub reply_share: f64,
}

impl Clock {
    pub fn period(&self, frame_dt: f64) -> Duration {
        Duration::from_secs_f64(frame_dt / self.rate)
    }
}

/// What a run on the clock measured beyond lockstep's figures.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ClockReport {
    pub rate: f64,
    pub reply_share: f64,
    pub period_s: f64,
    /// Frames the sim-server itself began more than 5 % of the period late: the frame before
    /// took it longer than the period (sensing, scoring, a busy CPU).
    pub late_frames: u64,
    /// Plans that came after their frame ended: counted, never scored.
    pub late_plans: u64,
    /// Planning instances with no plan in by the end of their frame.
    pub missed_plans: u64,
    /// Of those, the ones with a previous plan of the episode to fall back on (the others
    /// count as lost).
    pub fallbacks: u64,
    /// Open loop: fallbacks whose continuation collides.
    pub fallback_collisions: u64,
}

impl ClockReport {
    pub fn new(clock: Clock, frame_dt: f64) -> Self {
        Self {
            rate: clock.rate,
            reply_share: clock.reply_share,
            period_s: clock.period(frame_dt).as_secs_f64(),
            ..Self::default()
        }
    }
}

/// When each frame of a run starts, ends and stops its egos' waits.
pub(super) struct Schedule {
    clock: Clock,
    period: Duration,
    /// Frame 0's start, on the monotonic clock and on the wall clock (µs since the epoch).
    start: Instant,
    start_us: u64,
    next: u32,
}

/// One frame's times.
pub(super) struct Slot {
    pub start: Instant,
    pub end: Instant,
    /// Wall clock, µs since the epoch: sent to the egos.
    pub reply_deadline_us: u64,
}

impl Schedule {
    pub fn new(clock: Clock, frame_dt: f64) -> Self {
        Self {
            clock,
            period: clock.period(frame_dt),
            start: Instant::now(),
            start_us: mate_wire::message::now_us(),
            next: 0,
        }
    }

    /// Starts the schedule again from now: at an episode's start, and after a wait for agents
    /// (which no frame keeps).
    pub fn restart(&mut self) {
        self.start = Instant::now();
        self.start_us = mate_wire::message::now_us();
        self.next = 0;
    }

    /// How late a frame may start before it counts as late: 5 % of the period. A frame whose
    /// plans came in until its very end is closed (tallied, journaled) after it, which is
    /// the sim-server's bookkeeping, not a late frame.
    pub fn slack(&self) -> Duration {
        self.period.mul_f64(0.05)
    }

    /// The next frame's times.
    pub fn next(&mut self) -> Slot {
        let g = self.next;
        self.next += 1;
        let offset = self.period * g;
        let reply_after = self.period.mul_f64(self.clock.reply_share);
        Slot {
            start: self.start + offset,
            end: self.start + offset + self.period,
            reply_deadline_us: self.start_us + (offset + reply_after).as_micros() as u64,
        }
    }
}

/// An ego's last scored plan: the frame, and the top-1 candidate of its dictionary.
#[derive(Clone, Copy, Debug)]
pub(super) struct LastPlan {
    pub at: FrameId,
    pub dictionary: DictionaryId,
    pub top: usize,
}

/// Whether the continuation of `last` (its candidate `top` of `dict`, planned at `last.at`)
/// collides from frame `now` on: the candidate's waypoints after `now`, checked against the
/// truth as planned. None when none is left (the plan is used up) or `last` is of another
/// episode.
pub(super) fn continuation_collides(
    truth: &GroundTruth,
    vehicle: usize,
    dict: &Dictionary,
    last: LastPlan,
    now: FrameId,
) -> Option<bool> {
    if last.at.episode != now.episode || last.at.frame >= now.frame || last.top >= dict.candidates()
    {
        return None;
    }
    let frames_on = truth.frame_time(now.frame as usize) - truth.frame_time(last.at.frame as usize);
    let rest: Vec<_> = dict
        .trajectory(last.top)
        .iter()
        .enumerate()
        .map(|(j, wp)| (waypoint_time(j), wp.pose))
        .filter(|&(t, _)| t > frames_on + 1e-9)
        .collect();
    if rest.is_empty() {
        return None;
    }
    Some(candidate_collides(
        truth,
        vehicle,
        truth.frame_time(last.at.frame as usize),
        &rest,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::collision::candidate_collides;
    use crate::scoring::tests::ONCOMING;
    use mate_planner::{DictionarySet, DictionarySetParams};
    use mate_scenario::Scenario;

    #[test]
    fn a_continuation_is_checked_from_now_on_and_only_while_the_plan_lasts() {
        let sc = Scenario::from_str(ONCOMING, "oncoming.yaml").unwrap();
        let gt = GroundTruth::generate(&sc, 0).unwrap();
        let set = DictionarySet::new(DictionarySetParams::default()).unwrap();
        let dict = set.for_speed(8.0);
        let at = |frame| FrameId { episode: 0, frame };
        let plan = |frame, top| LastPlan {
            at: at(frame),
            dictionary: dict.id(),
            top,
        };
        // Keep speed (candidate 0) is a's own ground truth: its continuation never collides.
        assert_eq!(
            continuation_collides(&gt, 0, dict, plan(4, 0), at(5)),
            Some(false)
        );
        // A candidate that meets b only after the first frame of its plan collides when it
        // is continued; the waypoints already driven are not checked again.
        let frame_dt = gt.frame_time(5) - gt.frame_time(4);
        let t0 = gt.frame_time(4);
        let late_hit = (0..dict.candidates()).find(|&i| {
            let wps: Vec<_> = dict
                .trajectory(i)
                .iter()
                .enumerate()
                .map(|(j, wp)| (waypoint_time(j), wp.pose))
                .collect();
            let (early, late): (Vec<_>, Vec<_>) =
                wps.iter().partition(|&&(t, _)| t <= frame_dt + 1e-9);
            !candidate_collides(&gt, 0, t0, &early) && candidate_collides(&gt, 0, t0, &late)
        });
        let i = late_hit.expect("some candidate swerves into b after its first frame");
        assert_eq!(
            continuation_collides(&gt, 0, dict, plan(4, i), at(5)),
            Some(true)
        );
        // A plan of another episode, of this frame, or used up gives no fallback.
        let other = LastPlan {
            at: FrameId {
                episode: 1,
                frame: 4,
            },
            ..plan(4, 0)
        };
        assert_eq!(continuation_collides(&gt, 0, dict, other, at(5)), None);
        assert_eq!(continuation_collides(&gt, 0, dict, plan(5, 0), at(5)), None);
        assert_eq!(continuation_collides(&gt, 0, dict, plan(0, 0), at(9)), None);
    }

    #[test]
    fn frames_follow_the_period_and_the_reply_deadline_its_share() {
        let clock = Clock {
            rate: 2.0,
            reply_share: 0.5,
        };
        let mut s = Schedule::new(clock, 0.5);
        assert_eq!(s.period, Duration::from_millis(250));
        let a = s.next();
        let b = s.next();
        assert_eq!(b.start - a.start, Duration::from_millis(250));
        assert_eq!(a.end, b.start);
        assert_eq!(b.reply_deadline_us - a.reply_deadline_us, 250_000);
        assert_eq!(a.reply_deadline_us - s.start_us, 125_000);
    }
}
