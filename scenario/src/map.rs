//! The static world: the rectangle `render` draws and the buildings, which occlude the lidar
//! and nothing else (they are not agents, so they are neither segmented nor scored).

use mate_wire::Pose2;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MapConfig {
    /// World rectangle drawn by `render`; purely for display.
    pub extent: Extent,
    /// Shorthand for a four-way junction whose corners are buildings.
    pub junction: Option<Junction>,
    /// Further buildings: they occlude lidar, nothing else.
    pub buildings: Vec<BuildingSpec>,
}

impl MapConfig {
    /// Every building of the map (junction corners first), world metres and radians.
    pub fn buildings(&self) -> Vec<Building> {
        let mut out = Vec::new();
        if let Some(j) = &self.junction {
            let near = j.road_half_width + j.sidewalk;
            let mid = near + j.block / 2.0;
            for (sx, sy) in [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)] {
                out.push(Building {
                    center: [j.center[0] + sx * mid, j.center[1] + sy * mid],
                    length: j.block,
                    width: j.block,
                    heading: 0.0,
                });
            }
        }
        out.extend(self.buildings.iter().map(|b| Building {
            center: b.center,
            length: b.size[0],
            width: b.size[1],
            heading: b.heading_deg.to_radians(),
        }));
        out
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Extent {
    pub min: [f64; 2],
    pub max: [f64; 2],
}

impl Default for Extent {
    fn default() -> Self {
        Self {
            min: [-60.0, -60.0],
            max: [60.0, 60.0],
        }
    }
}

/// Two perpendicular roads crossing at `center`, axis-aligned; the four corner blocks are
/// buildings of `block` × `block` metres set back `road_half_width + sidewalk` from the axes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Junction {
    #[serde(default)]
    pub center: [f64; 2],
    pub road_half_width: f64,
    #[serde(default = "default_sidewalk")]
    pub sidewalk: f64,
    #[serde(default = "default_block")]
    pub block: f64,
}

fn default_sidewalk() -> f64 {
    2.0
}

fn default_block() -> f64 {
    50.0
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BuildingSpec {
    pub center: [f64; 2],
    /// Extent along the heading and across it, metres.
    pub size: [f64; 2],
    #[serde(default)]
    pub heading_deg: f64,
}

/// A building in the world: an oriented box, world metres and radians.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Building {
    pub center: [f64; 2],
    pub length: f64,
    pub width: f64,
    pub heading: f64,
}

impl Building {
    pub fn pose(&self) -> Pose2 {
        Pose2::new(self.center[0], self.center[1], self.heading)
    }
}
