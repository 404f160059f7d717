//! `mate-track`: what a vehicle can tell of the objects around it from its own sensing alone,
//! with no network and no ground truth. Shared by the agent (its kinematic forecaster, and the
//! prior a network reads) and by `sim-server export` (the same prior in the training data), so
//! that training and inference compute it with one piece of code.
//!
//! # Layout
//! - [`tracker`]: clusters of the lidar's hit cells, associated across frames and filtered
//!   by a constant-velocity Kalman filter.
//! - [`kinematic`]: those tracks rolled out over the T⁺ future frames, as occupancy in the
//!   forecaster's {null, ego, allo} format.
//! - [`prior`]: the roll-out's allo planes as extra input channels of a network, quantised
//!   alike for the export's bytes and the agent's floats.

pub mod kinematic;
pub mod prior;
pub mod tracker;

pub use kinematic::{Kinematic, KinematicError, KinematicParams};
