//! Where one scored plan's frame went ([`StageTimes`]), from the stamps on the wire.

use mate_wire::message::Stamps;
use serde::{Deserialize, Serialize};

/// Where one scored plan's frame went, µs, from the stamps ([`Stamps`]): the observation's
/// trip to the agent, its forecast and maps, the wait for replies, the fusion, and the plan's
/// trip back. Across hosts whose clocks disagree a trip can come out 0.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct StageTimes {
    pub slot: u32,
    pub delivery_us: u32,
    pub forecast_us: u32,
    pub wait_us: u32,
    pub fusion_us: u32,
    pub return_us: u32,
    /// Replies that arrived while the ego waited (fused or not).
    pub replies: u32,
}

impl StageTimes {
    pub(super) fn of(slot: u32, sent_us: u64, s: &Stamps, received_us: u64) -> Self {
        let span = |from: u64, to: u64| to.saturating_sub(from).min(u32::MAX as u64) as u32;
        Self {
            slot,
            delivery_us: span(sent_us, s.observed_us),
            forecast_us: span(s.observed_us, s.queried_us),
            wait_us: span(s.queried_us, s.fusing_us),
            fusion_us: span(s.fusing_us, s.sent_us),
            return_us: span(s.sent_us, received_us),
            replies: s.replies_us.len() as u32,
        }
    }

    /// Observation sent → plan received.
    pub fn total_us(&self) -> u64 {
        [
            self.delivery_us,
            self.forecast_us,
            self.wait_us,
            self.fusion_us,
            self.return_us,
        ]
        .iter()
        .map(|&t| t as u64)
        .sum()
    }
}
