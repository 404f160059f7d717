//! `coordinator bench-clock`: one scenario in lockstep and then on the clock at several
//! real-time factors (`--clock`, docs/clock.md), the same seeds and n_com each time. One
//! [`ClockRow`] per run: the share of plans on time, the replies an ego had by its deadline,
//! the collisions (top-1 in open loop, at fault in a closed loop) and where the frame's time
//! went.

use crate::summary::{ConfigSummary, STAGES};
use serde::{Deserialize, Serialize};

/// One run of the bench: lockstep (`rate` None) or one real-time factor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClockRow {
    pub rate: Option<f64>,
    pub n_com: usize,
    /// Planning instances asked for: scored, fallen back (on the clock) and lost.
    pub asked: u64,
    /// Plans scored; on the clock, those in by the end of their frame.
    pub on_time: u64,
    pub on_time_rate: f64,
    /// Replies fused per scored plan (on the clock, all of them came by the reply deadline).
    pub replies_per_plan: f64,
    /// Top-1 collision rate of the plans on time; open loop, that of the fallbacks' continuations
    /// (a closed loop drives them, and its collisions are the drivers').
    pub top1_collision_rate: f64,
    pub fallbacks: u64,
    pub fallback_collision_rate: f64,
    /// Closed loop: drivers, and the share at fault in a collision.
    pub drivers: usize,
    pub at_fault_rate: Option<f64>,
    pub late_replies: u64,
    /// p50 and p99 of observation sent → plan received, ms.
    pub total_p50_ms: f64,
    pub total_p99_ms: f64,
    /// p50 of each stage, ms, in the order of `summary::STAGES`.
    #[serde(default)]
    pub stages_p50_ms: Vec<f64>,
    pub wall_s: f64,
}

impl ClockRow {
    pub fn of(rate: Option<f64>, c: &ConfigSummary) -> Self {
        let clock = c.clock.as_ref();
        // Every eligible instance is scored, fell back on its previous plan, or is lost.
        let fallbacks = clock.map_or(0, |k| k.fallbacks);
        let asked = c.instances + fallbacks + c.lost_instances;
        let total = c
            .stages
            .as_ref()
            .and_then(|s| s.percentiles.iter().find(|(n, _)| n == STAGES[5]))
            .map_or([0.0; 3], |(_, p)| *p);
        // On the clock every fused reply came by its deadline.
        let replies_per_plan = if c.instances > 0 {
            c.replies as f64 / c.instances as f64
        } else {
            0.0
        };
        Self {
            rate,
            n_com: c.n_com,
            asked,
            on_time: c.instances,
            on_time_rate: if asked > 0 {
                c.instances as f64 / asked as f64
            } else {
                0.0
            },
            replies_per_plan,
            top1_collision_rate: c.top1_collision_rate,
            fallbacks,
            fallback_collision_rate: clock.map_or(0.0, |k| k.fallback_collision_rate),
            drivers: c.drive.as_ref().map_or(0, |d| d.drivers),
            at_fault_rate: c
                .drive
                .as_ref()
                .filter(|d| d.drivers > 0)
                .map(|d| d.at_fault_collisions as f64 / d.drivers as f64),
            late_replies: clock.map_or(0, |k| k.late_replies),
            total_p50_ms: total[0],
            total_p99_ms: total[2],
            stages_p50_ms: c.stages.as_ref().map_or(Vec::new(), |s| {
                s.percentiles.iter().map(|(_, p)| p[0]).collect()
            }),
            wall_s: c.wall_s,
        }
    }

    pub fn name(&self) -> String {
        match self.rate {
            None => "lockstep".into(),
            Some(r) => format!("clock ×{r}"),
        }
    }
}

/// The largest factor whose runs had at least `share` of their plans on time.
pub fn largest_on_time(rows: &[ClockRow], share: f64) -> Option<f64> {
    rows.iter()
        .filter(|r| r.on_time_rate >= share)
        .filter_map(|r| r.rate)
        .fold(None, |best, r| Some(best.map_or(r, |b: f64| b.max(r))))
}

pub fn table(rows: &[ClockRow]) -> String {
    let mut t = mate_wire::table::Table::new(&[
        "run",
        "n_com",
        "plans on time",
        "replies fused / plan",
        "top-1 (on time)",
        "fallbacks",
        "fallback top-1",
        "at fault (drivers)",
        "late replies",
        "sent → plan p50 / p99 ms",
        "wall s",
    ]);
    let pct = |x: f64| format!("{:.1} %", 100.0 * x);
    for r in rows {
        t.push(vec![
            r.name(),
            r.n_com.to_string(),
            format!("{} ({} of {})", pct(r.on_time_rate), r.on_time, r.asked),
            format!("{:.2}", r.replies_per_plan),
            if r.on_time > 0 {
                pct(r.top1_collision_rate)
            } else {
                "–".into()
            },
            r.fallbacks.to_string(),
            match (r.fallbacks, r.at_fault_rate) {
                (0, _) => "–".into(),
                // Driven on in a closed loop: its collisions are the drivers'.
                (_, Some(_)) => "driven".into(),
                (_, None) => pct(r.fallback_collision_rate),
            },
            r.at_fault_rate
                .map_or("–".into(), |f| format!("{} ({})", pct(f), r.drivers)),
            r.late_replies.to_string(),
            format!("{:.0} / {:.0}", r.total_p50_ms, r.total_p99_ms),
            format!("{:.0}", r.wall_s),
        ]);
    }
    let mut out = t.markdown();
    out.push_str(&match largest_on_time(rows, 0.99) {
        Some(r) => format!("\nLargest factor with at least 99 % of plans on time: {r}\n"),
        None => "\nNo factor had 99 % of its plans on time.\n".into(),
    });
    out
}

/// `clock.png`: plans on time, collisions (top-1 in open loop, at fault in a closed loop) and
/// each stage's p50 against the factor, lockstep dashed.
pub fn plot(
    rows: &[ClockRow],
    caption: &str,
    path: &std::path::Path,
) -> Result<(), mate_eval::error::EvalError> {
    use mate_eval::rate_plot::{RatePanel, RateSeries, rate_panels};
    let clocked: Vec<&ClockRow> = rows.iter().filter(|r| r.rate.is_some()).collect();
    let lockstep = rows.iter().find(|r| r.rate.is_none());
    // A rate where a figure has nothing to count (no plan on time, no fallback) has no point.
    let line = |name: &str, f: &dyn Fn(&ClockRow) -> Option<f64>| RateSeries {
        name: name.to_string(),
        points: clocked
            .iter()
            .filter_map(|r| Some((r.rate.unwrap_or(1.0), f(r)?)))
            .collect(),
        reference: false,
    };
    let reference = |name: &str, f: &dyn Fn(&ClockRow) -> Option<f64>| {
        lockstep.and_then(|r| {
            Some(RateSeries {
                name: name.to_string(),
                points: vec![(1.0, f(r)?)],
                reference: true,
            })
        })
    };
    let closed = rows.iter().any(|r| r.at_fault_rate.is_some());
    let mut collisions = Vec::new();
    if closed {
        let at_fault = |r: &ClockRow| r.at_fault_rate.map(|f| 100.0 * f);
        collisions.push(line("drivers at fault", &at_fault));
        collisions.extend(reference("lockstep", &at_fault));
    } else {
        let top1 = |r: &ClockRow| (r.on_time > 0).then_some(100.0 * r.top1_collision_rate);
        collisions.push(line("top-1, plans on time", &top1));
        collisions.push(line("top-1, fallbacks", &|r| {
            (r.fallbacks > 0).then_some(100.0 * r.fallback_collision_rate)
        }));
        collisions.extend(reference("lockstep top-1", &top1));
    }
    let on_time = |r: &ClockRow| Some(100.0 * r.on_time_rate);
    let mut timely = vec![line("plans on time", &on_time)];
    timely.extend(reference("lockstep", &on_time));
    let stages = STAGES[..5]
        .iter()
        .enumerate()
        .map(|(i, name)| line(name, &|r: &ClockRow| r.stages_p50_ms.get(i).copied()))
        .collect();
    let panels = [
        RatePanel {
            title: "plans on time".into(),
            y_desc: "% of planning instances".into(),
            series: timely,
        },
        RatePanel {
            title: if closed {
                "drivers at fault"
            } else {
                "top-1 collisions"
            }
            .into(),
            y_desc: if closed {
                "% of drivers"
            } else {
                "% of instances"
            }
            .into(),
            series: collisions,
        },
        RatePanel {
            title: "where the frame went (p50)".into(),
            y_desc: "ms".into(),
            series: stages,
        },
    ];
    rate_panels(caption, &panels, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(rate: Option<f64>, on_time_rate: f64) -> ClockRow {
        ClockRow {
            rate,
            n_com: 15,
            asked: 100,
            on_time: (100.0 * on_time_rate) as u64,
            on_time_rate,
            replies_per_plan: 0.0,
            top1_collision_rate: 0.0,
            fallbacks: 0,
            fallback_collision_rate: 0.0,
            drivers: 0,
            at_fault_rate: None,
            late_replies: 0,
            total_p50_ms: 0.0,
            total_p99_ms: 0.0,
            stages_p50_ms: Vec::new(),
            wall_s: 0.0,
        }
    }

    #[test]
    fn the_largest_factor_on_time_skips_lockstep_and_the_late_factors() {
        let rows = [
            row(None, 1.0),
            row(Some(0.5), 1.0),
            row(Some(1.0), 0.995),
            row(Some(2.0), 0.9),
            row(Some(4.0), 0.4),
        ];
        assert_eq!(largest_on_time(&rows, 0.99), Some(1.0));
        assert_eq!(largest_on_time(&rows[3..], 0.99), None);
    }
}
