//! Receipt: a peer's reply as the querying ego takes it in. The ego's node, the in-process
//! run and the evaluation all go through here, so the ego fuses the same values whichever ran:
//! - decoded from the run's reply encoding ([`Receipt::decode`]), which validates it;
//! - accepted only when it answers this query ([`accept`]): the query's frame, another vehicle
//!   in radio range, the dictionary's shape, one reply per peer, in ascending peer order (the
//!   fusion's order, so the ranking does not depend on the order replies arrived in);
//! - its entropy raised by the pose uncertainty the fusion knows ([`Receipt::widen`],
//!   `mate_planner::pose`), unless the planner fuses as if poses were exact.

use crate::delivery::in_range;
use mate_planner::pose::widen_entropy;
use mate_planner::{CostParams, Dictionary, PlannerConfig, PoseSigma, Reply};
use mate_wire::Pose2;
use mate_wire::compact::ReplyEncoding;
use mate_wire::message::{DecodeError, FrameId, ReplyMsg};

/// A peer's reply as the ego received it: decoded from the run's encoding, and its size.
#[derive(Clone, Debug, PartialEq)]
pub struct Received {
    pub reply: ReplyMsg,
    /// Payload bytes as it arrived.
    pub bytes: u64,
}

/// How an ego takes replies in: the run's encoding and the pose uncertainty it fuses with.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Receipt {
    pub encoding: ReplyEncoding,
    /// The pose spread the fusion treats as entropy of the peers' samples (exact: none).
    pub sigma: PoseSigma,
    /// The maps' cost: its ramp is the distance over which a misalignment matters.
    pub cost: CostParams,
}

impl Receipt {
    /// How a vehicle planning with `planner` takes replies in, when every pose estimate is off
    /// by `pose_noise`: the noise, unless the planner fuses as if poses were exact
    /// (`pose_uncertainty` off, `--plain-pose-fusion`).
    pub fn of(planner: &PlannerConfig, pose_noise: PoseSigma) -> Self {
        Self {
            encoding: planner.reply_encoding,
            sigma: if planner.pose_uncertainty {
                pose_noise
            } else {
                PoseSigma::default()
            },
            cost: planner.cost,
        }
    }

    /// Whether the ego fuses a reply exactly as the peer computed it (f32 replies, exact
    /// poses): a caller holding the peer's values may then skip the encoding's round trip.
    pub fn keeps_values(&self) -> bool {
        self.encoding == ReplyEncoding::F32 && self.sigma.is_exact()
    }

    /// Decodes and validates a reply with `values` (N·W) values of C and of U.
    pub fn decode(&self, bytes: &[u8], values: usize) -> Result<Received, DecodeError> {
        Ok(Received {
            reply: self.encoding.decode(bytes, values)?,
            bytes: bytes.len() as u64,
        })
    }

    /// `reply` as it arrives after the run's encoding, and its size on the wire.
    pub fn through_wire(&self, reply: &ReplyMsg) -> Result<Received, DecodeError> {
        let bytes = self.encoding.encode(reply);
        if self.encoding == ReplyEncoding::F32 {
            // Lossless: decoding would give `reply` back, bit for bit.
            return Ok(Received {
                reply: reply.clone(),
                bytes: bytes.len() as u64,
            });
        }
        self.decode(&bytes, reply.cost.len())
    }

    /// [`Receipt::through_wire`] for a caller that needs only the values: a lossless encoding
    /// then costs nothing.
    pub fn values_through_wire(&self, reply: ReplyMsg) -> Result<ReplyMsg, DecodeError> {
        if self.encoding == ReplyEncoding::F32 {
            return Ok(reply);
        }
        Ok(self.through_wire(&reply)?.reply)
    }

    /// Raises the entropy of the reply of a peer at world pose `peer` to the ego at `ego`
    /// (both as estimated) by the pose uncertainty; a no-op for exact poses.
    pub fn widen(&self, reply: &mut Reply, dict: &Dictionary, ego: &Pose2, peer: &Pose2) {
        widen_entropy(reply, dict, ego, peer, self.sigma, &self.cost);
    }

    /// An accepted reply ([`accept`]) to the ego at `ego` over `dict`, as the fusion takes it.
    pub fn take_in(
        &self,
        r: ReplyMsg,
        dict: &Dictionary,
        ego: &Pose2,
    ) -> Result<Reply, mate_planner::Error> {
        let peer = r.pose.pose();
        let (n, w) = (dict.candidates(), dict.waypoints_per_candidate());
        let mut reply = Reply::from_parts(n, w, r.cost, r.entropy)?;
        self.widen(&mut reply, dict, ego, &peer);
        Ok(reply)
    }
}

/// What an ego's query was: whose, of which frame, from where, over how many values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Asked {
    pub ego: u32,
    pub at: FrameId,
    pub pose: Pose2,
    /// N·W of the query's dictionary.
    pub values: usize,
}

/// Keeps of `replies` those that answer `asked` (module docs), one per peer in ascending
/// peer order; returns how many it dropped.
pub fn accept(replies: &mut Vec<Received>, asked: &Asked, radio_range: f64) -> usize {
    let before = replies.len();
    replies.retain(|Received { reply: r, .. }| {
        r.at == asked.at
            && r.peer != asked.ego
            && in_range(radio_range, &r.pose.pose(), &asked.pose)
            && r.cost.len() == asked.values
    });
    replies.sort_by_key(|r| r.reply.peer);
    replies.dedup_by_key(|r| r.reply.peer);
    before - replies.len()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reply(peer: u32, frame: u32, x: f64, values: usize) -> Received {
        Received {
            reply: ReplyMsg {
                peer,
                at: FrameId { episode: 0, frame },
                pose: Pose2::new(x, 0.0, 0.0).into(),
                cost: vec![0.5; values],
                entropy: vec![0.1; values],
            },
            bytes: 10,
        }
    }

    #[test]
    fn accepts_one_reply_per_peer_of_the_query_in_peer_order() {
        let asked = Asked {
            ego: 0,
            at: FrameId {
                episode: 0,
                frame: 3,
            },
            pose: Pose2::new(0.0, 0.0, 0.0),
            values: 4,
        };
        let mut got = vec![
            reply(2, 3, 10.0, 4),
            reply(1, 3, 10.0, 4),
            reply(2, 3, 10.0, 4), // a duplicate
            reply(3, 2, 10.0, 4), // another frame
            reply(0, 3, 0.0, 4),  // the ego's own
            reply(4, 3, 80.0, 4), // out of range
            reply(5, 3, 10.0, 3), // another dictionary's shape
        ];
        assert_eq!(accept(&mut got, &asked, 50.0), 5);
        let peers: Vec<u32> = got.iter().map(|r| r.reply.peer).collect();
        assert_eq!(peers, [1, 2]);
    }

    #[test]
    fn lossless_receipt_keeps_the_values_and_a_lossy_one_says_so() {
        let mut planner = PlannerConfig {
            reply_encoding: ReplyEncoding::F32,
            ..Default::default()
        };
        let noisy = PoseSigma {
            metres: 0.5,
            radians: 0.01,
        };
        assert!(Receipt::of(&planner, PoseSigma::default()).keeps_values());
        assert!(!Receipt::of(&planner, noisy).keeps_values());
        planner.pose_uncertainty = false;
        assert!(Receipt::of(&planner, noisy).keeps_values());
        let r = reply(1, 0, 5.0, 6).reply;
        let back = Receipt::of(&planner, noisy).through_wire(&r).unwrap();
        assert_eq!(back.reply, r);
        assert!(back.bytes > 0);
    }
}
