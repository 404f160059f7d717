//! Positioning noise: each vehicle's own pose estimate (what its GNSS and odometry report) is
//! the truth plus a per-episode bias and per-frame noise. The vehicle uses the estimate
//! everywhere it uses its pose (aligning its history, its query, the transform of a peer's
//! dictionary); collisions are scored on the truth.

use super::draw::{self, Domain};
use mate_wire::Pose2;
use serde::{Deserialize, Serialize};

/// The error of every vehicle's pose estimate: per position axis `sigma_m` metres and in
/// heading `sigma_deg` degrees (standard deviations). `bias_share` of the variance is a bias
/// drawn once per vehicle and episode, the rest is drawn afresh every frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PoseNoise {
    pub sigma_m: f64,
    pub sigma_deg: f64,
    pub bias_share: f64,
}

impl Default for PoseNoise {
    fn default() -> Self {
        Self {
            sigma_m: 0.0,
            sigma_deg: 0.0,
            bias_share: 0.5,
        }
    }
}

impl PoseNoise {
    /// Exact poses: every estimate is the truth.
    pub fn is_exact(&self) -> bool {
        self.sigma_m == 0.0 && self.sigma_deg == 0.0
    }

    /// The estimate vehicle `vehicle` makes of its `truth` at `frame` of the episode of
    /// `seed`. The same arguments give the same estimate in every run.
    pub fn estimate(&self, truth: Pose2, seed: u64, frame: u32, vehicle: u32) -> Pose2 {
        if self.is_exact() {
            return truth;
        }
        let share = self.bias_share.clamp(0.0, 1.0);
        let (bias, noise) = (share.sqrt(), (1.0 - share).sqrt());
        let episode = [seed, vehicle as u64];
        let this_frame = [seed, frame as u64, vehicle as u64];
        let error = |i: u64| {
            bias * draw::normal(Domain::PoseBias, &episode, i)
                + noise * draw::normal(Domain::PoseNoise, &this_frame, i)
        };
        Pose2::new(
            truth.x + self.sigma_m * error(0),
            truth.y + self.sigma_m * error(1),
            truth.theta + self.sigma_deg.to_radians() * error(2),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_poses_are_the_truth_and_noisy_ones_have_the_stated_spread() {
        let truth = Pose2::new(3.0, -2.0, 0.5);
        assert_eq!(PoseNoise::default().estimate(truth, 1, 2, 3), truth);
        let noise = PoseNoise {
            sigma_m: 0.5,
            sigma_deg: 2.0,
            bias_share: 0.5,
        };
        // Across vehicles and frames (bias and noise both vary): σ per axis.
        let errors: Vec<(f64, f64)> = (0..4000)
            .map(|i| {
                let e = noise.estimate(truth, 9, i % 40, i / 40);
                (e.x - truth.x, e.theta - truth.theta)
            })
            .collect();
        let rms = |f: fn(&(f64, f64)) -> f64| {
            (errors.iter().map(|e| f(e).powi(2)).sum::<f64>() / errors.len() as f64).sqrt()
        };
        assert!((rms(|e| e.0) - 0.5).abs() < 0.05, "{}", rms(|e| e.0));
        assert!((rms(|e| e.1) - 2f64.to_radians()).abs() < 0.004);
        assert_eq!(
            noise.estimate(truth, 9, 5, 1),
            noise.estimate(truth, 9, 5, 1)
        );
    }

    #[test]
    fn the_bias_stays_over_an_episode() {
        let truth = Pose2::new(0.0, 0.0, 0.0);
        let all_bias = PoseNoise {
            sigma_m: 1.0,
            sigma_deg: 0.0,
            bias_share: 1.0,
        };
        let a = all_bias.estimate(truth, 4, 0, 2);
        assert_eq!(a, all_bias.estimate(truth, 4, 17, 2));
        assert_ne!(a, all_bias.estimate(truth, 5, 0, 2));
        let no_bias = PoseNoise {
            bias_share: 0.0,
            ..all_bias
        };
        assert_ne!(
            no_bias.estimate(truth, 4, 0, 2),
            no_bias.estimate(truth, 4, 1, 2)
        );
    }
}
