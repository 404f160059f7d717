//! The bounds of ground-truth generation: the clearance it keeps and how often it may re-draw
//! before it gives up with an error, so an impossible scenario never hangs.

use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GenerationConfig {
    /// Minimum gap between any two footprints in the ground truth, metres.
    pub clearance: f64,
    /// Speed-profile draws per vehicle and route before its route is re-drawn.
    pub max_redraws: usize,
    /// Route re-draws (fresh start and goal) per vehicle before the attempt restarts.
    pub max_replacements: usize,
    /// Whole-scenario attempts (fresh start and goal positions) before giving up.
    pub max_attempts: usize,
    /// Position draws per vehicle when placing starts and goals.
    pub placement_tries: usize,
}

impl Default for GenerationConfig {
    fn default() -> Self {
        Self {
            clearance: 0.5,
            max_redraws: 300,
            max_replacements: 5,
            max_attempts: 20,
            placement_tries: 200,
        }
    }
}
