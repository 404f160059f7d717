//! Delivery: whether a peer's reply reaches the querying ego by its deadline. Three rules, in
//! this order, each a pure function of its inputs, so that the runtime and the evaluation
//! decide alike reply for reply:
//! - the radio ([`in_range`]): a peer answers, and is heard, only within the radio range of
//!   the ego (world poses of the same frame);
//! - the link ([`fate`]): the scenario's `conditions.link` loses the query or the reply, or
//!   delays the round trip, drawn from the episode's seed, the frame and the two slots;
//! - the send budget ([`SendQueue`]): a peer's replies of one frame queue behind each other on
//!   its radio; one the queue would make late is dropped unsent, and every reply sent (late
//!   ones too: a real radio still transmits them) adds its bytes to the queue.

use mate_scenario::{Fate, LinkConditions, LinkKey};
use mate_wire::Pose2;

/// The radio rule: two vehicles hear each other when their world poses of the same frame are
/// at most `radio_range` metres apart.
pub fn in_range(radio_range: f64, a: &Pose2, b: &Pose2) -> bool {
    a.distance(b) <= radio_range
}

/// The link's fate of the reply `key` names, between an ego at `ego` and a peer at `peer`.
pub fn fate(
    link: &LinkConditions,
    radio_range: f64,
    key: LinkKey,
    ego: &Pose2,
    peer: &Pose2,
) -> Fate {
    link.fate(key, ego.distance(peer), radio_range)
}

/// What becomes of one reply.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Delivery {
    /// Sent, and it arrives `after_ms` from the query (link round trip and send queue), in
    /// time for the ego's plan.
    Arrives { after_ms: f64 },
    /// Sent, but the round trip alone overruns the deadline: the ego plans without it.
    Late { after_ms: f64 },
    /// The link lost the query or the reply: nothing is sent.
    Lost,
    /// The send queue would make it late: dropped unsent.
    OverBudget,
}

impl Delivery {
    /// Whether the peer transmits it (and so its bytes join its send queue).
    pub fn is_sent(&self) -> bool {
        matches!(self, Delivery::Arrives { .. } | Delivery::Late { .. })
    }

    /// Whether the ego plans with it.
    pub fn arrives(&self) -> bool {
        matches!(self, Delivery::Arrives { .. })
    }
}

/// The bytes one peer has sent in the current frame: its send budget's queue. Start a new one
/// each frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SendQueue {
    bytes: u64,
}

impl SendQueue {
    /// Whether the queue depends on the replies' sizes at all (a send budget is set): a caller
    /// that must encode a reply to learn its size can skip that otherwise.
    pub fn counts_bytes(link: &LinkConditions) -> bool {
        link.send_budget_bps > 0.0
    }

    /// What becomes of the next reply of a link `fate` behind this queue.
    pub fn deliver(&self, link: &LinkConditions, fate: Fate) -> Delivery {
        let Fate::Delayed {
            round_trip_ms,
            late,
        } = fate
        else {
            return Delivery::Lost;
        };
        let after_ms = round_trip_ms + link.queue_ms(self.bytes);
        if late {
            Delivery::Late { after_ms }
        } else if after_ms > link.deadline_ms {
            Delivery::OverBudget
        } else {
            Delivery::Arrives { after_ms }
        }
    }

    /// A reply of `bytes` was sent.
    pub fn push(&mut self, bytes: u64) {
        self.bytes += bytes;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn link(send_budget_bps: f64) -> LinkConditions {
        LinkConditions {
            latency_ms: 20.0,
            deadline_ms: 100.0,
            send_budget_bps,
            ..Default::default()
        }
    }

    const ON_TIME: Fate = Fate::Delayed {
        round_trip_ms: 40.0,
        late: false,
    };

    #[test]
    fn the_queue_delays_then_drops_and_late_replies_still_fill_it() {
        // 10 kB/s: 1 ms per 10 bytes.
        let link = link(10_000.0);
        let mut q = SendQueue::default();
        assert_eq!(
            q.deliver(&link, ON_TIME),
            Delivery::Arrives { after_ms: 40.0 }
        );
        q.push(500);
        assert_eq!(
            q.deliver(&link, ON_TIME),
            Delivery::Arrives { after_ms: 90.0 }
        );
        q.push(200);
        // 40 + 70 ms overruns the 100 ms deadline: dropped unsent.
        assert_eq!(q.deliver(&link, ON_TIME), Delivery::OverBudget);
        let late = Fate::Delayed {
            round_trip_ms: 150.0,
            late: true,
        };
        let d = q.deliver(&link, late);
        assert_eq!(d, Delivery::Late { after_ms: 220.0 });
        assert!(d.is_sent() && !d.arrives());
        assert_eq!(q.deliver(&link, Fate::Lost), Delivery::Lost);
    }

    #[test]
    fn without_a_budget_the_queue_never_drops() {
        let link = link(0.0);
        assert!(!SendQueue::counts_bytes(&link));
        let mut q = SendQueue::default();
        q.push(u32::MAX as u64);
        assert_eq!(
            q.deliver(&link, ON_TIME),
            Delivery::Arrives { after_ms: 40.0 }
        );
    }

    #[test]
    fn the_radio_range_is_inclusive() {
        let (a, b) = (Pose2::new(0.0, 0.0, 0.0), Pose2::new(30.0, 40.0, 1.0));
        assert!(in_range(50.0, &a, &b) && !in_range(49.9, &a, &b));
    }
}
