//! Regions: where each vehicle of a group draws its start or goal, and the draw itself. Read
//! by hand from a one-key map, because yaml_serde (like serde_yaml 0.9) reads enums only from `!tags`.

use rand::Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};
use std::fmt;

/// Where a start or goal is drawn, world metres. Written as a one-key map, e.g.
/// `{box: {center: [0, -40], size: [0.4, 10]}}`.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Region {
    /// Exactly this point.
    Point([f64; 2]),
    /// Uniform in an axis-aligned rectangle.
    Box { center: [f64; 2], size: [f64; 2] },
    /// Uniform inside a disc.
    Disc { center: [f64; 2], radius: f64 },
    /// Uniform on a circle (its boundary), optionally only on an arc of angles in degrees.
    Circle {
        center: [f64; 2],
        radius: f64,
        arc_deg: Option<[f64; 2]>,
    },
    /// The i-th vehicle of the group at `origin + i·step`, jittered by ±`jitter` metres
    /// along `step`: queues and rows of parked vehicles.
    Row {
        origin: [f64; 2],
        step: [f64; 2],
        jitter: f64,
    },
    /// The i-th vehicle of the group uniform in a box of `size` centred on grid point
    /// `origin + (i mod columns)·step + (i div columns)·row_step`: one vehicle per junction of
    /// a street grid, filled row by row, so a smaller `count` is a smaller grid.
    Grid {
        origin: [f64; 2],
        step: [f64; 2],
        columns: usize,
        row_step: [f64; 2],
        size: [f64; 2],
    },
    /// Goals only: on the circle of `radius` around `center`, opposite the start's bearing
    /// from `center`, ± half of `spread_deg`.
    Across {
        center: [f64; 2],
        radius: f64,
        spread_deg: f64,
    },
}

impl Region {
    /// Draws a point for the `index`-th vehicle of its group; `start` is that vehicle's start
    /// (used by `across`).
    pub fn sample<R: Rng>(&self, rng: &mut R, index: usize, start: (f64, f64)) -> (f64, f64) {
        let mut uniform = |lo: f64, hi: f64| {
            if hi > lo {
                rng.random_range(lo..hi)
            } else {
                lo
            }
        };
        match *self {
            Region::Point([x, y]) => (x, y),
            Region::Box { center, size } => (
                center[0] + uniform(-size[0] / 2.0, size[0] / 2.0),
                center[1] + uniform(-size[1] / 2.0, size[1] / 2.0),
            ),
            Region::Disc { center, radius } => {
                let r = radius * uniform(0.0, 1.0).sqrt();
                let a = uniform(0.0, TAU);
                (center[0] + r * a.cos(), center[1] + r * a.sin())
            }
            Region::Circle {
                center,
                radius,
                arc_deg,
            } => {
                let [lo, hi] = arc_deg.unwrap_or([0.0, 360.0]);
                let a = uniform(lo, hi).to_radians();
                (center[0] + radius * a.cos(), center[1] + radius * a.sin())
            }
            Region::Row {
                origin,
                step,
                jitter,
            } => {
                let norm = step[0].hypot(step[1]).max(1e-12);
                let j = uniform(-jitter, jitter);
                let k = index as f64;
                (
                    origin[0] + k * step[0] + j * step[0] / norm,
                    origin[1] + k * step[1] + j * step[1] / norm,
                )
            }
            Region::Grid {
                origin,
                step,
                columns,
                row_step,
                size,
            } => {
                let (c, r) = (
                    (index % columns.max(1)) as f64,
                    (index / columns.max(1)) as f64,
                );
                (
                    origin[0]
                        + c * step[0]
                        + r * row_step[0]
                        + uniform(-size[0] / 2.0, size[0] / 2.0),
                    origin[1]
                        + c * step[1]
                        + r * row_step[1]
                        + uniform(-size[1] / 2.0, size[1] / 2.0),
                )
            }
            Region::Across {
                center,
                radius,
                spread_deg,
            } => {
                let bearing = (start.1 - center[1]).atan2(start.0 - center[0]);
                let half = spread_deg.to_radians() / 2.0;
                let a = bearing + PI + uniform(-half, half);
                (center[0] + radius * a.cos(), center[1] + radius * a.sin())
            }
        }
    }
}

/// yaml_serde (like serde_yaml 0.9) reads enums only from `!tags`; this reads the one-key map instead, inside
/// the map itself, so every error in a region keeps its path and line.
impl<'de> Deserialize<'de> for Region {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_map(RegionVisitor)
    }
}

/// The key of the one-key map; its variants name the region kinds in error messages.
#[derive(Deserialize)]
#[serde(rename_all = "snake_case")]
enum Key {
    Point,
    Box,
    Disc,
    Circle,
    Row,
    Grid,
    Across,
}

// One struct per variant, so that each denies unknown fields and has its own defaults.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct BoxSpec {
    center: [f64; 2],
    size: [f64; 2],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct DiscSpec {
    center: [f64; 2],
    radius: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CircleSpec {
    center: [f64; 2],
    radius: f64,
    #[serde(default)]
    arc_deg: Option<[f64; 2]>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RowSpec {
    origin: [f64; 2],
    step: [f64; 2],
    #[serde(default)]
    jitter: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct GridSpec {
    origin: [f64; 2],
    step: [f64; 2],
    columns: usize,
    row_step: [f64; 2],
    #[serde(default)]
    size: [f64; 2],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct AcrossSpec {
    center: [f64; 2],
    radius: f64,
    spread_deg: f64,
}

struct RegionVisitor;

impl<'de> serde::de::Visitor<'de> for RegionVisitor {
    type Value = Region;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(
            "a region: a map with one key of `point`, `box`, `disc`, `circle`, `row`, `grid`, `across`",
        )
    }

    fn visit_map<A: serde::de::MapAccess<'de>>(self, mut map: A) -> Result<Region, A::Error> {
        use serde::de::Error;
        let Some(key) = map.next_key::<Key>()? else {
            return Err(A::Error::custom(
                "an empty region; expected one key of `point`, `box`, `disc`, `circle`, `row`, `grid`, `across`",
            ));
        };
        let region = match key {
            Key::Point => Region::Point(map.next_value()?),
            Key::Box => {
                let BoxSpec { center, size } = map.next_value()?;
                Region::Box { center, size }
            }
            Key::Disc => {
                let DiscSpec { center, radius } = map.next_value()?;
                Region::Disc { center, radius }
            }
            Key::Circle => {
                let CircleSpec {
                    center,
                    radius,
                    arc_deg,
                } = map.next_value()?;
                Region::Circle {
                    center,
                    radius,
                    arc_deg,
                }
            }
            Key::Row => {
                let RowSpec {
                    origin,
                    step,
                    jitter,
                } = map.next_value()?;
                Region::Row {
                    origin,
                    step,
                    jitter,
                }
            }
            Key::Grid => {
                let GridSpec {
                    origin,
                    step,
                    columns,
                    row_step,
                    size,
                } = map.next_value()?;
                Region::Grid {
                    origin,
                    step,
                    columns,
                    row_step,
                    size,
                }
            }
            Key::Across => {
                let AcrossSpec {
                    center,
                    radius,
                    spread_deg,
                } = map.next_value()?;
                Region::Across {
                    center,
                    radius,
                    spread_deg,
                }
            }
        };
        if let Some(extra) = map.next_key::<String>()? {
            return Err(A::Error::custom(format!(
                "a region with exactly one key, `{extra}` is a second one"
            )));
        }
        Ok(region)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn regions_sample_inside_themselves() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let across = Region::Across {
            center: [0.0, 0.0],
            radius: 50.0,
            spread_deg: 0.0,
        };
        let (x, y) = across.sample(&mut rng, 0, (50.0, 0.0));
        assert!((x + 50.0).abs() < 1e-9 && y.abs() < 1e-9);
        let row = Region::Row {
            origin: [5.0, -10.0],
            step: [0.0, -10.0],
            jitter: 0.0,
        };
        assert_eq!(row.sample(&mut rng, 2, (0.0, 0.0)), (5.0, -30.0));
        let grid = Region::Grid {
            origin: [1.75, -100.0],
            step: [50.0, 0.0],
            columns: 5,
            row_step: [0.0, 50.0],
            size: [0.0, 0.0],
        };
        assert_eq!(grid.sample(&mut rng, 0, (0.0, 0.0)), (1.75, -100.0));
        assert_eq!(grid.sample(&mut rng, 7, (0.0, 0.0)), (101.75, -50.0));
        let boxed = Region::Grid {
            origin: [1.75, -100.0],
            step: [50.0, 0.0],
            columns: 5,
            row_step: [0.0, 50.0],
            size: [0.4, 6.0],
        };
        for i in 0..20 {
            let (x, y) = boxed.sample(&mut rng, i, (0.0, 0.0));
            let (cx, cy) = (1.75 + 50.0 * (i % 5) as f64, -100.0 + 50.0 * (i / 5) as f64);
            assert!(
                (x - cx).abs() <= 0.2 && (y - cy).abs() <= 3.0,
                "{i}: {x}, {y}"
            );
        }
        let circle = Region::Circle {
            center: [1.0, 1.0],
            radius: 3.0,
            arc_deg: None,
        };
        for _ in 0..10 {
            let (x, y) = circle.sample(&mut rng, 0, (0.0, 0.0));
            assert!(((x - 1.0).hypot(y - 1.0) - 3.0).abs() < 1e-9);
        }
    }
}
