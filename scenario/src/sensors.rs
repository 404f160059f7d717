//! The egocentric sensors every vehicle carries: a 2D lidar and the BEV raster it is drawn
//! into (the forecaster's input grid, so its size must match the model).

use mate_wire::BevGrid;
use mate_wire::defaults as wire;
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    pub lidar: LidarConfig,
    pub raster: RasterConfig,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LidarConfig {
    /// Beams per scan, evenly spaced counter-clockwise from straight ahead.
    pub beams: usize,
    /// Range limit, metres.
    pub range: f64,
}

impl Default for LidarConfig {
    fn default() -> Self {
        Self {
            beams: wire::LIDAR_BEAMS,
            range: wire::LIDAR_RANGE,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RasterConfig {
    /// Cells per side.
    pub size: usize,
    /// Metres per cell.
    pub resolution: f64,
}

impl Default for RasterConfig {
    fn default() -> Self {
        Self {
            size: wire::RASTER_SIZE,
            resolution: wire::RASTER_RESOLUTION,
        }
    }
}

impl RasterConfig {
    pub fn grid(&self) -> BevGrid {
        BevGrid {
            size: self.size,
            resolution: self.resolution,
        }
    }
}
