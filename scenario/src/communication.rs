//! Who can talk: the radio range between peers and the n_com sweep of a family.

use mate_wire::defaults as wire;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Communication {
    /// Peers further apart than this (metres) do not hear each other.
    pub radio_range: f64,
    /// The n_com sweep: a run with n_com = n lets the first n of the communicating order talk.
    pub n_com: Vec<usize>,
}

impl Default for Communication {
    fn default() -> Self {
        Self {
            radio_range: wire::RADIO_RANGE,
            n_com: vec![1],
        }
    }
}
