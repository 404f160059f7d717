//! The held-out evaluation suite of a family: a seed range that must stay below the seeds
//! training draws, so no model is evaluated on what it was trained on.

use serde::{Deserialize, Serialize};

/// Seeds `first_seed .. first_seed + episodes`. Training and validation seeds start at
/// [`FIRST_TRAINING_SEED`] (models/README.md), so a suite must end below it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Suite {
    pub first_seed: u64,
    pub episodes: usize,
}

/// The lowest seed models/train.py draws (its validation seeds; training seeds are higher).
pub const FIRST_TRAINING_SEED: u64 = 900_000;

impl Default for Suite {
    fn default() -> Self {
        Self {
            first_seed: 0,
            episodes: 100,
        }
    }
}

impl Suite {
    pub fn seeds(&self) -> Vec<u64> {
        (0..self.episodes as u64)
            .map(|e| self.first_seed + e)
            .collect()
    }
}
