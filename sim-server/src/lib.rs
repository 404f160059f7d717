//! CoBEV-Sim, the Collaborative Bird's-Eye-View simulator of the paper (Dataset section):
//! scenario families with collision-free ground truth, egocentric sensing, collision scoring.
//!
//! # Layout
//! The scenario files themselves (schema, defaults, validation) are the `mate-scenario` crate.
//!
//! - [`footprint`]: oriented boxes (overlap, ray entry) shared by everything below.
//! - [`profile`]: randomised straight-line speed profiles.
//! - [`groundtruth`]: collision-free ground truth by re-drawing profiles; the `gt.json` schema.
//! - [`lidar`], [`raster`], [`segmentation`]: the three egocentric views, combined per agent
//!   and instant by [`sensors`].
//! - [`collision`]: candidate-trajectory scoring against ground-truth footprints.
//! - [`drive`]: closed-loop driving: drivers execute their plans, the others replay or react (IDM).
//! - [`criticality`]: how often an ego meets a vehicle it cannot see but a peer can.
//! - [`export`]: forecaster training tensors (.npy via [`npy`]), built with `mate_wire::history`.
//! - [`render`]: a PNG of one frame, to check the simulator by eye.
//! - [`episode`]: one episode as the lockstep loops step it, open- or closed-loop.
//! - [`scoring`]: planning instances and their collision scores (top-1, top-10, random,
//!   oracles, floor), shared by `serve` and the coordinator's in-process run.
//! - `serve` (feature `net`, default): `sim-server serve`, lockstep frames over Zenoh.
//!
//! The `sim-server` binary (`src/main.rs`, `src/cli.rs`) only parses arguments and calls these.

pub mod collision;
pub mod criticality;
pub mod drive;
pub mod episode;
pub mod export;
pub mod footprint;
pub mod groundtruth;
pub mod lidar;
pub mod npy;
pub mod profile;
pub mod raster;
pub mod render;
pub mod scoring;
pub mod segmentation;
pub mod sensors;
#[cfg(feature = "net")]
pub mod serve;

pub use collision::{CollisionScorer, candidate_collides};
pub use groundtruth::{Agent, GenerateError, GroundTruth, GroundTruthError};
pub use segmentation::{future_segmentation, future_segmentation_of};
pub use sensors::{Observation, Sensors, render_observation};
