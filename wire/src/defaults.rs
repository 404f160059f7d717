//! The design's starting values (docs/design.md, "Defaults"). Scenario files may
//! override the sensor and timing values; the model's tensor shapes follow from these.

/// Simulation step, seconds.
pub const SIM_DT: f64 = 0.1;
/// Perception frame period, seconds: one raster in, one forecast frame out.
pub const FRAME_DT: f64 = 0.5;
/// Past frames the forecaster sees (T⁻), including the current one.
pub const T_PAST: usize = 5;
/// Future frames the forecaster predicts (T⁺); horizon = T_FUTURE · FRAME_DT.
pub const T_FUTURE: usize = 5;
/// BEV raster side, cells.
pub const RASTER_SIZE: usize = 96;
/// BEV raster resolution, metres per cell.
pub const RASTER_RESOLUTION: f64 = 0.5;
/// Lidar beams per scan.
pub const LIDAR_BEAMS: usize = 360;
/// Lidar range, metres.
pub const LIDAR_RANGE: f64 = 20.0;
/// Radio range, metres: peers further apart than this do not hear each other.
pub const RADIO_RANGE: f64 = 60.0;
/// Trajectory dictionary: candidates × waypoints.
pub const CANDIDATES: usize = 80;
pub const WAYPOINTS: usize = 15;
/// Semantic classes of the forecast: null, ego, allo.
pub const CLASSES: usize = 3;
