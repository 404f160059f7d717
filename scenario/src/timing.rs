//! The clocks of an episode: simulation step, perception frame, length, and the forecaster's
//! past and future horizons, all in seconds or frames.

use mate_wire::defaults as wire;
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Timing {
    /// Simulation step, seconds: one ground-truth pose per step.
    pub dt: f64,
    /// Perception frame period, seconds; a whole multiple of `dt`.
    pub frame_dt: f64,
    /// Episode length, seconds: every vehicle must reach its goal by then.
    pub duration: f64,
    /// Past frames the forecaster sees (T⁻) and future frames it predicts (T⁺).
    pub t_past: usize,
    pub t_future: usize,
}

impl Default for Timing {
    fn default() -> Self {
        Self {
            dt: wire::SIM_DT,
            frame_dt: wire::FRAME_DT,
            duration: 20.0,
            t_past: wire::T_PAST,
            t_future: wire::T_FUTURE,
        }
    }
}

impl Timing {
    /// Sim steps per perception frame.
    pub fn frame_steps(&self) -> usize {
        (self.frame_dt / self.dt).round().max(1.0) as usize
    }

    /// Poses per agent: t = 0, dt, …, duration.
    pub fn steps(&self) -> usize {
        (self.duration / self.dt).round() as usize + 1
    }
}
