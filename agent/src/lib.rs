//! `mate-agent`: one MATE vehicle as a process. The mathematics lives in `mate-planner`
//! (agent/planner); this crate adds the learned perception and, later, the exchange.
//!
//! # Layout
//! - [`forecaster`]: the ONNX occupancy forecaster Φ (paper eq. 1), run with tract.
//! - [`quality`]: forecast accuracy and mean IoU per future frame, as the paper reports them.
//! - [`eval`]: `agent eval-forecast`, the forecaster scored on held-out CoBEV-Sim episodes.
//! - [`vehicle`]: one vehicle's per-frame logic (forecast → maps, answer, fuse), Zenoh-free,
//!   shared by the agent process and the coordinator's in-process reference run.
//! - [`args`]: the `--fusion`/`--tolerance`/`--safe-distance` arguments every planning binary
//!   shares.
//! - [`node`]: `agent run`, that vehicle as a Zenoh session (queryable, querier, liveliness).

pub mod args;
pub mod eval;
pub mod forecaster;
pub mod node;
pub mod quality;
pub mod vehicle;

pub use forecaster::{Forecaster, ForecasterError};
