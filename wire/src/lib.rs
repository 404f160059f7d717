//! Conventions that every MATE process must agree on, so that a raster rendered by
//! `sim-server` and a waypoint sampled by an `agent` mean the same place.
//!
//! # Layout
//! - [`pose`]: SE(2) poses in world metres and radians, relative transforms (R_e^a).
//! - [`bev`]: the egocentric BEV grid (size, resolution, which cell is where), oriented-box
//!   rasterisation and re-projection of a raster from one pose to another.
//! - [`history`]: the forecaster's input tensor, built the same way for training export and
//!   for live inference.
//! - [`defaults`]: the numbers the design starts from, in one place.
//! - [`keys`]: the Zenoh key expressions of a run.
//! - [`message`]: the postcard messages on those keys (observation, query, reply, plan), validated
//!   on decode.

pub mod bev;
pub mod defaults;
pub mod history;
pub mod keys;
pub mod message;
pub mod pose;

pub use bev::{BevGrid, Class};
pub use pose::Pose2;
