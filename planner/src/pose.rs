//! Pose uncertainty as entropy. A peer samples its maps where it believes the ego's waypoints
//! are: with noisy poses on both sides, a sample sits off the true place by the two position
//! errors plus each heading error times the distance it turns over (the ego's about the ego,
//! the peer's about the peer). The ego knows the spread of those errors (a GNSS receiver
//! reports its accuracy), so it raises the entropy of each peer sample to what the expected
//! misalignment E|δ|² means for a cost that changes from lethal to free over
//! ℓ = safe − lethal distance:
//!
//! U' = max(U, ln 3 · (1 − exp(−E|δ|² / 2ℓ²))),  E|δ|² = 4σ² + σ_θ² (r_ego² + r_peer²)
//!
//! with σ per position axis and r the waypoint's distance from each vehicle. A peer's samples
//! far from both vehicles, or under large errors, then weigh less against the ego's own map,
//! which its own lidar aligns. The ego's own samples are left as they are.

use crate::costmap::CostParams;
use crate::dictionary::Dictionary;
use crate::entropy::MAX_ENTROPY;
use crate::sampling::Reply;
use mate_wire::Pose2;

/// The standard deviations of every vehicle's pose estimate: per position axis, metres, and
/// in heading, radians.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PoseSigma {
    pub metres: f64,
    pub radians: f64,
}

impl PoseSigma {
    pub fn is_exact(&self) -> bool {
        self.metres == 0.0 && self.radians == 0.0
    }
}

/// Raises `reply`'s entropy (a peer at world pose `peer` answering the ego at `ego`, both as
/// estimated, over `dict`) to the pose uncertainty's at every waypoint. A no-op for exact poses.
pub fn widen_entropy(
    reply: &mut Reply,
    dict: &Dictionary,
    ego: &Pose2,
    peer: &Pose2,
    sigma: PoseSigma,
    cost: &CostParams,
) {
    if sigma.is_exact() {
        return;
    }
    let ramp = f64::from(cost.safe_distance - cost.lethal_distance).max(1e-3);
    let (px, py) = ego.inverse_transform_point(peer.x, peer.y);
    let (s2, t2) = (sigma.metres.powi(2), sigma.radians.powi(2));
    let scale = -1.0 / (2.0 * ramp * ramp);
    for (u, p) in reply.entropy_mut().iter_mut().zip(dict.positions_f32()) {
        let (x, y) = (f64::from(p[0]), f64::from(p[1]));
        let r_ego = x * x + y * y;
        let r_peer = (x - px).powi(2) + (y - py).powi(2);
        let misalignment = 4.0 * s2 + t2 * (r_ego + r_peer);
        let pose_entropy = MAX_ENTROPY * (1.0 - (misalignment * scale).exp()) as f32;
        *u = u.max(pose_entropy);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dictionary::{DictionarySet, DictionarySetParams};

    fn reply_of(dict: &Dictionary) -> Reply {
        Reply::new(dict.candidates(), dict.waypoints_per_candidate())
    }

    #[test]
    fn exact_poses_change_nothing_and_larger_errors_raise_the_entropy_more() {
        let set = DictionarySet::new(DictionarySetParams::default()).unwrap();
        let dict = set.for_speed(10.0);
        let (ego, peer) = (Pose2::new(0.0, 0.0, 0.0), Pose2::new(20.0, 5.0, 1.0));
        let cost = CostParams::default();
        let mut exact = reply_of(dict);
        widen_entropy(&mut exact, dict, &ego, &peer, PoseSigma::default(), &cost);
        assert_eq!(exact, reply_of(dict));
        let mean = |sigma: PoseSigma| {
            let mut r = reply_of(dict);
            widen_entropy(&mut r, dict, &ego, &peer, sigma, &cost);
            assert!(r.entropy().iter().all(|u| (0.0..=MAX_ENTROPY).contains(u)));
            r.entropy().iter().sum::<f32>() / r.entropy().len() as f32
        };
        let small = mean(PoseSigma {
            metres: 0.25,
            radians: 1f64.to_radians(),
        });
        let large = mean(PoseSigma {
            metres: 1.0,
            radians: 5f64.to_radians(),
        });
        assert!(
            0.0 < small && small < large && large < MAX_ENTROPY,
            "{small} {large}"
        );
    }

    #[test]
    fn a_heading_error_weighs_on_the_far_waypoints_and_an_unknown_sample_stays_unknown() {
        let set = DictionarySet::new(DictionarySetParams::default()).unwrap();
        let dict = set.for_speed(10.0);
        let ego = Pose2::new(0.0, 0.0, 0.0);
        let heading_only = PoseSigma {
            metres: 0.0,
            radians: 2f64.to_radians(),
        };
        let mut r = reply_of(dict);
        let n = r.entropy().len();
        r.entropy_mut()[n - 1] = MAX_ENTROPY;
        widen_entropy(
            &mut r,
            dict,
            &ego,
            &ego,
            heading_only,
            &CostParams::default(),
        );
        let w = dict.waypoints_per_candidate();
        // Candidate 0 keeps speed: its last waypoint is the farthest from the ego.
        assert!(r.entropy()[0] < r.entropy()[w - 1]);
        assert_eq!(r.entropy()[n - 1], MAX_ENTROPY);
    }
}
