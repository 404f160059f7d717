//! `mate-agent`: one MATE vehicle as a process. The mathematics lives in `mate-planner`
//! (agent/planner); this crate adds the learned perception and, later, the exchange.
//!
//! # Layout
//! - [`forecaster`]: the ONNX occupancy forecaster Φ (paper eq. 1), run with tract.
//! - [`quality`]: forecast accuracy and mean IoU per future frame, as the paper reports them.
//! - [`eval`]: `agent eval-forecast`, the forecaster scored on held-out CoBEV-Sim episodes.

pub mod eval;
pub mod forecaster;
pub mod quality;

pub use forecaster::{Forecaster, ForecasterError};
