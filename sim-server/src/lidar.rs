//! 2D lidar: `beams` rays from the vehicle's centre, beam i at angle i·2π/beams
//! counter-clockwise from straight ahead (ego +x), each stopping at the first vehicle or
//! building it meets, or at the range limit. Occlusion is exactly this first-hit rule.

use crate::footprint::Obb;
use mate_scenario::LidarConfig;

/// Marks a beam that hit nothing within range.
pub const NO_HIT: u32 = u32::MAX;
/// Marks a spurious return, from nothing (`mate_scenario::LidarConditions::spurious`).
pub const CLUTTER: u32 = u32::MAX - 1;

#[derive(Clone, Debug)]
pub struct Lidar {
    pub beams: usize,
    pub range: f64,
    /// Unit direction of each beam in the sensor frame.
    dirs: Vec<(f64, f64)>,
    step: f64,
}

impl Lidar {
    pub fn new(cfg: &LidarConfig) -> Self {
        let step = std::f64::consts::TAU / cfg.beams as f64;
        let dirs = (0..cfg.beams)
            .map(|i| (i as f64 * step).sin_cos())
            .map(|(s, c)| (c, s))
            .collect();
        Self {
            beams: cfg.beams,
            range: cfg.range,
            dirs,
            step,
        }
    }

    /// Angle of beam `i`, radians, in the sensor frame.
    pub fn beam_angle(&self, i: usize) -> f64 {
        i as f64 * self.step
    }

    pub fn direction(&self, i: usize) -> (f64, f64) {
        self.dirs[i]
    }

    /// Casts every beam against `obstacles` (boxes in the sensor frame, each with an id).
    /// Writes the range of each beam (the range limit where nothing was hit) and the id hit.
    ///
    /// Only the beams inside each box's angular span are tested, and boxes beyond the range are
    /// skipped, so the cost grows with what is near rather than with beams × boxes.
    pub fn scan(&self, obstacles: &[(Obb, u32)], ranges: &mut [f64], ids: &mut [u32]) {
        ranges.fill(self.range);
        ids.fill(NO_HIT);
        let n = self.beams as i64;
        for (b, id) in obstacles {
            let dist = b.cx.hypot(b.cy);
            if dist - b.radius >= self.range || b.contains(0.0, 0.0) {
                continue;
            }
            let (lo, hi) = if dist <= b.radius {
                // The sensor is within the bounding circle: the span is hard to bound, test all.
                (0, n - 1)
            } else {
                let centre = b.cy.atan2(b.cx);
                let (mut dmin, mut dmax) = (f64::INFINITY, f64::NEG_INFINITY);
                for (px, py) in b.corners() {
                    // Corner bearing relative to the centre's bearing, in (−π, π).
                    let d = (b.cx * py - b.cy * px).atan2(b.cx * px + b.cy * py);
                    dmin = dmin.min(d);
                    dmax = dmax.max(d);
                }
                (
                    ((centre + dmin) / self.step).ceil() as i64,
                    ((centre + dmax) / self.step).floor() as i64,
                )
            };
            for k in lo..=hi.min(lo + n - 1) {
                let i = k.rem_euclid(n) as usize;
                let (dx, dy) = self.dirs[i];
                if let Some(t) = b.ray_entry(0.0, 0.0, dx, dy)
                    && t < ranges[i]
                {
                    ranges[i] = t;
                    ids[i] = *id;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mate_wire::Pose2;
    use rand::{Rng, SeedableRng};

    fn lidar() -> Lidar {
        Lidar::new(&LidarConfig {
            beams: 360,
            range: 20.0,
        })
    }

    /// Reference: every beam against every box.
    fn brute(l: &Lidar, obstacles: &[(Obb, u32)]) -> Vec<(f64, u32)> {
        (0..l.beams)
            .map(|i| {
                let (dx, dy) = l.direction(i);
                obstacles
                    .iter()
                    .filter(|(b, _)| !b.contains(0.0, 0.0))
                    .filter_map(|(b, id)| b.ray_entry(0.0, 0.0, dx, dy).map(|t| (t, *id)))
                    .filter(|(t, _)| *t < l.range)
                    .fold(
                        (l.range, NO_HIT),
                        |best, hit| if hit.0 < best.0 { hit } else { best },
                    )
            })
            .collect()
    }

    #[test]
    fn angular_culling_matches_brute_force() {
        let l = lidar();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for _ in 0..200 {
            let obstacles: Vec<(Obb, u32)> = (0..15)
                .map(|id| {
                    let p = Pose2::new(
                        rng.random_range(-25.0..25.0),
                        rng.random_range(-25.0..25.0),
                        rng.random_range(-3.2..3.2),
                    );
                    (
                        Obb::new(&p, rng.random_range(0.5..9.0), rng.random_range(0.5..3.0)),
                        id,
                    )
                })
                .collect();
            let (mut r, mut ids) = (vec![0.0; 360], vec![0; 360]);
            l.scan(&obstacles, &mut r, &mut ids);
            for (i, (t, id)) in brute(&l, &obstacles).into_iter().enumerate() {
                assert_eq!(ids[i], id, "beam {i}");
                assert!((r[i] - t).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn beam_zero_looks_forward_and_beams_turn_left() {
        let l = lidar();
        let ahead = [(Obb::new(&Pose2::new(10.0, 0.0, 0.0), 2.0, 2.0), 7)];
        let (mut r, mut ids) = (vec![0.0; 360], vec![0; 360]);
        l.scan(&ahead, &mut r, &mut ids);
        assert_eq!(ids[0], 7);
        assert!((r[0] - 9.0).abs() < 1e-9);
        assert_eq!(ids[180], NO_HIT);
        assert_eq!(r[180], 20.0);
        let left = [(Obb::new(&Pose2::new(0.0, 10.0, 0.0), 2.0, 2.0), 3)];
        l.scan(&left, &mut r, &mut ids);
        assert_eq!(ids[90], 3);
        assert_eq!(ids[270], NO_HIT);
    }
}
