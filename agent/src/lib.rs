//! `mate-agent`: one MATE vehicle as a process. The mathematics lives in `mate-planner`; this
//! crate adds the learned perception and the exchange over Zenoh; the exchange's rules are
//! `mate-exchange`'s.
//!
//! # Layout
//! - [`forecaster`]: the ONNX occupancy forecaster Φ (paper eq. 1), run with tract.
//! - [`tracker`], [`kinematic`] (`mate-track`'s): the objects of the vehicle's own lidar,
//!   tracked, and a forecaster without a network, those tracks rolled out over the horizon;
//!   [`forecasters`]: which of them an agent plans with (`--forecaster
//!   network|kinematic|combined`).
//! - [`quality`]: forecast accuracy and mean IoU per future frame, as the paper reports them.
//! - [`vehicle`]: one vehicle's per-frame logic (forecast → maps, answer, fuse), Zenoh-free,
//!   shared by the agent process, the coordinator's in-process reference run and its evaluation.
//! - [`node`]: `agent run`, that vehicle as a Zenoh session (queryables, querier, liveliness).
//! - [`routing`]: which grid cells an agent serves, so that the router delivers a query only
//!   near its ego (spatial routing), or every query to every agent (flat).
//! - `eval` and `bench` (feature `sim`, default): `agent eval-forecast` and
//!   `agent bench-forecast`, the forecaster scored and timed on CoBEV-Sim episodes, and
//!   `eval::reference`, forecasts made from the ground truth and scored beside it. Without the
//!   feature the crate does not depend on the simulator.

#[cfg(feature = "sim")]
pub mod bench;
#[cfg(feature = "sim")]
pub mod eval;
pub mod forecaster;
pub mod forecasters;
pub mod node;
pub mod quality;
pub mod routing;
pub mod vehicle;

pub use forecaster::{Forecaster, ForecasterError};
/// The tracker and the kinematic forecaster live in `mate-track`, which the training export
/// shares.
pub use mate_track::{kinematic, tracker};
