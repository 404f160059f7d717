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
//! - [`compact`]: the reply encodings (f32, or quantised and compressed), validated on decode.
//! - [`table`]: the one writer of tables (Markdown, CSV) every command prints.

pub mod bev;
pub mod compact;
pub mod defaults;
pub mod history;
pub mod keys;
pub mod message;
pub mod pose;
pub mod table;

pub use bev::{BevGrid, Class};
pub use pose::Pose2;

/// FNV-1a, 64 bit (offset basis 0xcbf29ce484222325, prime 0x100000001b3): the digests that
/// name a dictionary, a scenario or a cache's inputs.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}
