//! The link between two vehicles: loss, distance loss, latency, jitter, the query deadline
//! and the answering vehicle's send budget. [`LinkConditions::fate`] draws one reply's fate
//! from the episode's seed, the frame and the two vehicles' slots in the communicating order,
//! so the evaluation, the in-process run and the distributed run agree draw for draw.

use super::draw::{self, Domain};
use serde::{Deserialize, Serialize};

/// Every query an ego sends a peer and the peer's reply back are one message each. Each is lost
/// with [`LinkConditions::loss_at`] and delayed by `latency_ms` plus a uniform draw from
/// `[0, jitter_ms]`. A reply whose round trip exceeds `deadline_ms` reaches the ego too late to
/// plan with, which is the same to the ego as a lost one: no contribution.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkConditions {
    /// One-way delay of every message, milliseconds.
    pub latency_ms: f64,
    /// Extra one-way delay per message, uniform in [0, jitter_ms].
    pub jitter_ms: f64,
    /// Probability that a message is lost, whatever the distance.
    pub loss: f64,
    /// Extra loss probability at the radio range, growing linearly with the distance from 0 at
    /// 0 m (a radio's fading towards the edge of its range).
    pub loss_at_range: f64,
    /// The ego plans with the replies whose round trip took at most this, milliseconds.
    pub deadline_ms: f64,
    /// What each vehicle's radio can send, bytes per second; 0, no limit. A vehicle's replies
    /// of one frame queue behind each other ([`LinkConditions::queue_ms`]); one the queue would
    /// make late is dropped unsent.
    pub send_budget_bps: f64,
}

impl Default for LinkConditions {
    fn default() -> Self {
        Self {
            latency_ms: 0.0,
            jitter_ms: 0.0,
            loss: 0.0,
            loss_at_range: 0.0,
            deadline_ms: 200.0,
            send_budget_bps: 0.0,
        }
    }
}

/// Which reply a fate is drawn for: the same key draws the same fate in every run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LinkKey {
    /// The episode's seed.
    pub seed: u64,
    pub frame: u32,
    /// Slots in the communicating order of the querying ego and of the answering peer.
    pub ego: u32,
    pub peer: u32,
}

/// What became of one reply.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Fate {
    /// The query or the reply was lost: the peer sends nothing.
    Lost,
    /// The reply arrives after this round trip (query and reply), milliseconds; `late` when
    /// that is beyond the deadline.
    Delayed { round_trip_ms: f64, late: bool },
}

impl Fate {
    /// Whether the ego plans with the reply.
    pub fn arrives(&self) -> bool {
        matches!(self, Fate::Delayed { late: false, .. })
    }
}

impl LinkConditions {
    /// The ideal link: nothing lost, nothing delayed, no budget.
    pub fn is_ideal(&self) -> bool {
        self.latency_ms == 0.0
            && self.jitter_ms == 0.0
            && self.loss == 0.0
            && self.loss_at_range == 0.0
            && self.send_budget_bps == 0.0
    }

    /// How long a reply waits for the radio behind `bytes_ahead` bytes this vehicle already
    /// sends this frame, milliseconds (0 without a send budget).
    pub fn queue_ms(&self, bytes_ahead: u64) -> f64 {
        if self.send_budget_bps > 0.0 {
            1000.0 * bytes_ahead as f64 / self.send_budget_bps
        } else {
            0.0
        }
    }

    /// Loss probability of one message between vehicles `distance` metres apart.
    pub fn loss_at(&self, distance: f64, radio_range: f64) -> f64 {
        let edge = if radio_range > 0.0 {
            (distance / radio_range).clamp(0.0, 1.0)
        } else {
            1.0
        };
        let keep = (1.0 - self.loss) * (1.0 - self.loss_at_range * edge);
        (1.0 - keep).clamp(0.0, 1.0)
    }

    /// The fate of the reply `key` names, between vehicles `distance` metres apart.
    pub fn fate(&self, key: LinkKey, distance: f64, radio_range: f64) -> Fate {
        if self.is_ideal() {
            return Fate::Delayed {
                round_trip_ms: 0.0,
                late: false,
            };
        }
        let p = self.loss_at(distance, radio_range);
        let fields = [key.seed, key.frame as u64, key.ego as u64, key.peer as u64];
        let draw = |i: u64| draw::uniform(Domain::Link, &fields, i);
        // Draws 0 and 1: the query and the reply lost; 2 and 3: their jitter.
        if draw(0) < p || draw(1) < p {
            return Fate::Lost;
        }
        let round_trip_ms = 2.0 * self.latency_ms + self.jitter_ms * (draw(2) + draw(3));
        Fate::Delayed {
            round_trip_ms,
            late: round_trip_ms > self.deadline_ms,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key(i: u32) -> LinkKey {
        LinkKey {
            seed: 7,
            frame: i / 16,
            ego: i % 4,
            peer: i % 16 / 4,
        }
    }

    #[test]
    fn the_ideal_link_delivers_everything_at_once() {
        let link = LinkConditions::default();
        assert!(link.is_ideal());
        assert_eq!(link.queue_ms(1_000_000), 0.0);
        for i in 0..100 {
            let fate = link.fate(key(i), 40.0, 50.0);
            assert_eq!(
                fate,
                Fate::Delayed {
                    round_trip_ms: 0.0,
                    late: false
                }
            );
        }
    }

    #[test]
    fn loss_applies_to_both_messages_and_is_the_same_for_the_same_key() {
        let link = LinkConditions {
            loss: 0.3,
            ..Default::default()
        };
        let n = 20_000;
        let arrived = (0..n)
            .filter(|&i| link.fate(key(i), 10.0, 50.0).arrives())
            .count();
        // Both messages must get through: 0.7² = 49 %.
        let share = arrived as f64 / n as f64;
        assert!((share - 0.49).abs() < 0.02, "{share}");
        assert_eq!(link.fate(key(5), 10.0, 50.0), link.fate(key(5), 10.0, 50.0));
    }

    #[test]
    fn a_send_budget_queues_replies_behind_each_other() {
        let link = LinkConditions {
            send_budget_bps: 100_000.0,
            ..Default::default()
        };
        // 10 kB ahead at 100 kB/s: 100 ms.
        assert!((link.queue_ms(10_000) - 100.0).abs() < 1e-9);
        assert_eq!(link.queue_ms(0), 0.0);
    }

    #[test]
    fn loss_grows_towards_the_radio_range() {
        let link = LinkConditions {
            loss_at_range: 0.5,
            ..Default::default()
        };
        assert_eq!(link.loss_at(0.0, 50.0), 0.0);
        assert!((link.loss_at(25.0, 50.0) - 0.25).abs() < 1e-12);
        assert!((link.loss_at(80.0, 50.0) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn a_round_trip_beyond_the_deadline_is_late() {
        let link = LinkConditions {
            latency_ms: 60.0,
            jitter_ms: 100.0,
            deadline_ms: 200.0,
            ..Default::default()
        };
        let fates: Vec<Fate> = (0..2000).map(|i| link.fate(key(i), 10.0, 50.0)).collect();
        let mut late = 0;
        for f in &fates {
            let Fate::Delayed {
                round_trip_ms,
                late: is_late,
            } = *f
            else {
                panic!("nothing is lost without loss");
            };
            assert!((120.0..=320.0).contains(&round_trip_ms), "{round_trip_ms}");
            assert_eq!(is_late, round_trip_ms > 200.0);
            late += is_late as usize;
        }
        // 120 + U(0,100) + U(0,100) > 200 ⇔ the two draws sum beyond 80: 68 %.
        let share = late as f64 / fates.len() as f64;
        assert!((share - 0.68).abs() < 0.04, "{share}");
    }
}
