//! `agent eval-tracker`: the tracker (`mate_track::tracker`) against the simulator's truth, on
//! the samples `agent eval-forecast` scores. At each sample the tracker runs over the input
//! tensor's T⁻ lidar rasters, as the kinematic forecaster and the prior do, and its tracks are
//! matched one to one, nearest first, to the agents whose centre lies within the gate of a
//! track. The truth's velocity and yaw rate are over the last frame.
//!
//! - **missed**: agents the lidar returns from now that no track matches;
//! - **duplicate**: tracks seen now, unmatched, within the gate of an agent another track
//!   matched (one agent's returns split into two clusters);
//! - **false**: tracks seen now with no agent within the gate (a building's corner);
//! - **velocity error**: |track velocity − true velocity| of the matched tracks, by the frames
//!   the track has been seen (a track seen once has no velocity yet);
//! - **yaw rate**: the filter is constant-velocity and estimates none, so its error is the
//!   truth's |yaw rate|;
//! - **cost**: wall time of one tracker run over an input, per agent-frame (this run's).

use super::EvalError;
use mate_scenario::Scenario;
use mate_sim::export::{ExportOptions, visit_episode};
use mate_sim::{GroundTruth, Sensors};
use mate_track::Kinematic;
use serde::Serialize;
use std::time::Instant;

/// A track within this of an agent's centre is that agent's, metres (the tracker's own gate:
/// a cluster's centroid is on the faces the lidar sees, up to half a car from the centre).
pub const MATCH_GATE_M: f64 = 3.0;

/// Quantiles of one error, over the matched tracks.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Spread {
    pub count: usize,
    pub median: f64,
    pub p90: f64,
    pub max: f64,
}

impl Spread {
    fn of(mut values: Vec<f64>) -> Self {
        values.sort_by(f64::total_cmp);
        let at = |q: f64| {
            if values.is_empty() {
                0.0
            } else {
                values[((values.len() - 1) as f64 * q).round() as usize]
            }
        };
        Spread {
            count: values.len(),
            median: at(0.5),
            p90: at(0.9),
            max: values.last().copied().unwrap_or(0.0),
        }
    }
}

/// The tracker's figures on a family's samples.
#[derive(Clone, Debug, Serialize)]
pub struct TrackerReport {
    pub scenario: String,
    pub seeds: [u64; 2],
    /// Agent-frames scored.
    pub samples: usize,
    /// Agents the lidar returned from, over the samples.
    pub seen_agents: usize,
    pub missed: usize,
    /// Tracks seen at the sample's frame; of them the unmatched ones near a matched agent,
    /// and those with no agent near.
    pub tracks: usize,
    pub duplicate_tracks: usize,
    pub false_tracks: usize,
    /// Velocity error, m/s, by the frames the track was seen: 1, 2, 3, 4, 5 or more.
    pub velocity_error_by_seen: Vec<Spread>,
    /// Velocity error of the tracks seen at least three times, m/s.
    pub velocity_error: Spread,
    /// |true yaw rate| of the matched agents, rad/s: the error of a filter that estimates none.
    pub yaw_rate_error: Spread,
    /// One tracker run over an input, µs.
    pub cost_us: Spread,
}

/// Scores the tracker on episodes `seed .. seed + episodes` of `scenario`: every mobile
/// vehicle's view at every frame with a full history and future, as `agent eval-forecast`.
pub fn evaluate(
    scenario: &Scenario,
    (episodes, seed): (usize, u64),
    stop: &dyn Fn() -> bool,
    progress: &mut dyn FnMut(&str),
) -> Result<TrackerReport, EvalError> {
    let grid = scenario.sensors.raster.grid();
    let dt = scenario.timing.frame_dt;
    let kinematic = Kinematic::new(grid, scenario.timing.t_past, dt);
    let mut sensors = Sensors::with_conditions(&scenario.sensors, &scenario.conditions);
    let opts = ExportOptions::default();
    let mut r = TrackerReport {
        scenario: scenario.name.clone(),
        seeds: [seed, seed],
        samples: 0,
        seen_agents: 0,
        missed: 0,
        tracks: 0,
        duplicate_tracks: 0,
        false_tracks: 0,
        velocity_error_by_seen: Vec::new(),
        velocity_error: Spread::default(),
        yaw_rate_error: Spread::default(),
        cost_us: Spread::default(),
    };
    let (mut by_seen, mut settled) = (vec![Vec::new(); 5], Vec::new());
    let (mut yaw, mut cost) = (Vec::new(), Vec::new());
    for e in 0..episodes {
        if stop() {
            break;
        }
        let episode_seed = seed.wrapping_add(e as u64);
        let gt = GroundTruth::generate(scenario, episode_seed)?;
        visit_episode(&gt, &mut sensors, &opts, episode_seed, |sample| {
            let started = Instant::now();
            let tracks = kinematic.tracks(sample.input);
            cost.push(started.elapsed().as_secs_f64() * 1e6);
            let truth = others(&gt, sample.agent, sample.frame, dt);
            r.samples += 1;
            r.seen_agents += sample.visible.len();
            // Every (track, agent) pair within the gate, nearest first, taken one to one.
            let mut pairs = Vec::new();
            for (t, track) in tracks.iter().enumerate() {
                let (x, y) = track.position();
                for (j, other) in truth.iter().enumerate() {
                    let d = (x - other.position.0).hypot(y - other.position.1);
                    if d <= MATCH_GATE_M {
                        pairs.push((d, t, j));
                    }
                }
            }
            pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
            let (mut track_of, mut agent_of) = (vec![None; truth.len()], vec![None; tracks.len()]);
            let mut near = vec![false; tracks.len()];
            for &(_, t, _) in &pairs {
                near[t] = true;
            }
            for (_, t, j) in pairs {
                if track_of[j].is_none() && agent_of[t].is_none() {
                    track_of[j] = Some(t);
                    agent_of[t] = Some(j);
                }
            }
            for (j, other) in truth.iter().enumerate() {
                let visible = sample.visible.contains(&other.agent);
                match track_of[j] {
                    None if visible => r.missed += 1,
                    None => {}
                    Some(t) => {
                        let track = &tracks[t];
                        let (vx, vy) = track.velocity();
                        let error = (vx - other.velocity.0).hypot(vy - other.velocity.1);
                        by_seen[track.seen.clamp(1, 5) - 1].push(error);
                        if track.seen >= 3 {
                            settled.push(error);
                        }
                        yaw.push(other.yaw_rate.abs());
                    }
                }
            }
            for (t, _) in tracks.iter().enumerate().filter(|(_, t)| t.missed == 0) {
                r.tracks += 1;
                if agent_of[t].is_none() {
                    if near[t] {
                        r.duplicate_tracks += 1;
                    } else {
                        r.false_tracks += 1;
                    }
                }
            }
            Ok::<(), EvalError>(())
        })?;
        r.seeds[1] = episode_seed;
        progress(&format!(
            "{}: episode {}/{episodes} (seed {episode_seed}), {} samples",
            scenario.name,
            e + 1,
            r.samples
        ));
    }
    r.velocity_error_by_seen = by_seen.into_iter().map(Spread::of).collect();
    r.velocity_error = Spread::of(settled);
    r.yaw_rate_error = Spread::of(yaw);
    r.cost_us = Spread::of(cost);
    Ok(r)
}

/// Another agent as the vehicle's frame at the sample sees it.
struct Other {
    agent: usize,
    position: (f64, f64),
    velocity: (f64, f64),
    yaw_rate: f64,
}

/// Every agent but `agent` at `frame`, in `agent`'s frame then, with its motion over the last
/// frame.
fn others(gt: &GroundTruth, agent: usize, frame: usize, dt: f64) -> Vec<Other> {
    let me = gt.pose_at_frame(agent, frame);
    let (sin, cos) = me.theta.sin_cos();
    (0..gt.agents.len())
        .filter(|&j| j != agent)
        .map(|j| {
            let now = gt.pose_at_frame(j, frame);
            let before = gt.pose_at_frame(j, frame.saturating_sub(1));
            let rel = now.relative_to(&me);
            let (wx, wy) = ((now.x - before.x) / dt, (now.y - before.y) / dt);
            let turn = (now.theta - before.theta + std::f64::consts::PI)
                .rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            Other {
                agent: j,
                position: (rel.x, rel.y),
                velocity: (cos * wx + sin * wy, -sin * wx + cos * wy),
                yaw_rate: turn / dt,
            }
        })
        .collect()
}

/// The report as a markdown table.
pub fn table(r: &TrackerReport) -> String {
    let pct = |a: usize, b: usize| 100.0 * a as f64 / b.max(1) as f64;
    let mut out = format!(
        "tracker against the truth, {} seeds {}..={} ({} agent-frames)\n\n",
        r.scenario, r.seeds[0], r.seeds[1], r.samples
    );
    out.push_str("| measure | value |\n|---|---|\n");
    out.push_str(&format!(
        "| missed: seen agents without a track | {:.1} % of {} |\n",
        pct(r.missed, r.seen_agents),
        r.seen_agents
    ));
    let per_frame = |n: usize| n as f64 / r.samples.max(1) as f64;
    out.push_str(&format!(
        "| duplicate: a second track of one agent | {:.1} % of {} tracks ({:.2} per agent-frame) |\n",
        pct(r.duplicate_tracks, r.tracks),
        r.tracks,
        per_frame(r.duplicate_tracks)
    ));
    out.push_str(&format!(
        "| false: no agent within {MATCH_GATE_M} m | {:.1} % of {} tracks ({:.2} per agent-frame) |\n",
        pct(r.false_tracks, r.tracks),
        r.tracks,
        per_frame(r.false_tracks)
    ));
    let spread = |s: &Spread, unit: &str| {
        format!(
            "median {:.2} {unit}, p90 {:.2} {unit} ({} tracks)",
            s.median, s.p90, s.count
        )
    };
    for (i, s) in r.velocity_error_by_seen.iter().enumerate() {
        let seen = if i == 4 {
            "5 or more".to_string()
        } else {
            (i + 1).to_string()
        };
        out.push_str(&format!(
            "| velocity error, seen {seen} × | {} |\n",
            spread(s, "m/s")
        ));
    }
    out.push_str(&format!(
        "| velocity error, seen 3 × or more | {} |\n",
        spread(&r.velocity_error, "m/s")
    ));
    out.push_str(&format!(
        "| yaw-rate error (none estimated: the truth's) | {}, max {:.2} rad/s |\n",
        spread(&r.yaw_rate_error, "rad/s"),
        r.yaw_rate_error.max
    ));
    out.push_str(&format!(
        "| cost per agent-frame (T⁻ frames tracked) | median {:.0} µs, p90 {:.0} µs |\n",
        r.cost_us.median, r.cost_us.p90
    ));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    // Two cars in neighbouring lanes, one slowly overtaking the other.
    const LANES: &str = "
timing: {duration: 12}
groups:
  - {name: fast, kind: car, speed: [8, 8], start: {point: [-40, 3]}, goal: {point: [40, 3]}}
  - {name: slow, kind: car, speed: [6, 6], start: {point: [-30, -3]}, goal: {point: [35, -3]}}
";

    #[test]
    fn two_cars_on_open_road_are_tracked_at_their_speed_and_nothing_else_is() {
        let sc = Scenario::from_str(LANES, "lanes.yaml").unwrap();
        let r = evaluate(&sc, (1, 3), &|| false, &mut |_| {}).unwrap();
        assert!(r.samples > 0 && r.seen_agents > 0);
        // No building: every track is near a car.
        assert_eq!(r.false_tracks, 0, "{}", table(&r));
        assert!(r.duplicate_tracks < r.tracks / 2, "{}", table(&r));
        assert!(r.missed * 10 <= r.seen_agents, "{}", table(&r));
        // Straight at a constant speed: a settled track's velocity is close, no turn.
        assert!(r.velocity_error.count > 0);
        assert!(r.velocity_error.median < 1.0, "{}", table(&r));
        assert_eq!(r.yaw_rate_error.p90, 0.0);
    }
}
