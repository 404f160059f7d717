//! The world beyond the ideal one: what the vehicles' links, positioning and lidars suffer.
//! Absent, every field takes its default, which is the ideal world (lossless, instant links,
//! exact poses, the sensor as built), so every figure published without a `conditions:`
//! section stays what it was.
//!
//! Every random draw is a pure function of the episode's seed, the frame and whom it is for
//! (`draw`), so the evaluation, the in-process run and the distributed run draw the same.
//!
//! - `link`: [`LinkConditions`] and one reply's [`Fate`].
//! - `pose`: [`PoseNoise`], each vehicle's pose estimate.
//! - `lidar`: [`LidarConditions`], one scan's [`Beam`]s.

mod draw;
mod lidar;
mod link;
mod pose;

pub use lidar::{Beam, LidarConditions};
pub use link::{Fate, LinkConditions, LinkKey};
pub use pose::PoseNoise;

use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Conditions {
    pub link: LinkConditions,
    pub pose_noise: PoseNoise,
    pub lidar: LidarConditions,
}
