//! The egocentric bird's-eye-view grid. Every raster in the project (lidar hits, semantic
//! segmentation, forecasts, cost and entropy maps) uses this geometry:
//! - centred on the vehicle, heading up: row 0 is the far front, column 0 the far left;
//! - cell (r, c) has its centre at ego x = (S/2 − r − ½)·res forward, y = (S/2 − c − ½)·res left;
//! - row-major, index r·S + c.

use crate::pose::Pose2;
use serde::{Deserialize, Serialize};

/// Semantic class of a cell (paper eq. 1): nothing, the vehicle itself, any other agent.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[repr(u8)]
pub enum Class {
    Null = 0,
    Ego = 1,
    Allo = 2,
}

/// Square egocentric grid: `size` × `size` cells of `resolution` metres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BevGrid {
    pub size: usize,
    pub resolution: f64,
}

impl Default for BevGrid {
    fn default() -> Self {
        Self {
            size: crate::defaults::RASTER_SIZE,
            resolution: crate::defaults::RASTER_RESOLUTION,
        }
    }
}

impl BevGrid {
    pub fn cells(&self) -> usize {
        self.size * self.size
    }

    /// Half the side length in metres: the grid covers [−h, h]² around the vehicle.
    pub fn half_extent(&self) -> f64 {
        self.size as f64 * self.resolution / 2.0
    }

    /// Ego-frame centre of cell (r, c), metres.
    pub fn cell_center(&self, r: usize, c: usize) -> (f64, f64) {
        let h = self.size as f64 / 2.0;
        (
            (h - r as f64 - 0.5) * self.resolution,
            (h - c as f64 - 0.5) * self.resolution,
        )
    }

    /// Continuous (row, col) of an ego-frame point, with cell centres at whole numbers: the
    /// coordinates bilinear sampling works in.
    pub fn continuous_index(&self, x: f64, y: f64) -> (f64, f64) {
        let h = self.size as f64 / 2.0 - 0.5;
        (h - x / self.resolution, h - y / self.resolution)
    }

    /// The cell that contains an ego-frame point, if it is on the grid.
    pub fn cell_of(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        let h = self.size as f64 / 2.0;
        let r = (h - x / self.resolution).floor();
        let c = (h - y / self.resolution).floor();
        let s = self.size as f64;
        (r >= 0.0 && c >= 0.0 && r < s && c < s).then_some((r as usize, c as usize))
    }

    /// Sets to `value` every cell whose centre lies inside an oriented box (centre and heading
    /// in this grid's ego frame). A box too small to cover any centre still marks the cell
    /// that holds its centre, so a pedestrian never vanishes from a raster.
    pub fn fill_box(&self, center: &Pose2, length: f64, width: f64, value: u8, out: &mut [u8]) {
        debug_assert_eq!(out.len(), self.cells());
        let (hl, hw) = (length / 2.0, width / 2.0);
        let (s, c) = center.theta.sin_cos();
        let reach = hl.hypot(hw);
        let (u0, v0) = self.continuous_index(center.x + reach, center.y + reach);
        let (u1, v1) = self.continuous_index(center.x - reach, center.y - reach);
        let max = self.size as f64 - 1.0;
        let (r_lo, r_hi) = (u0.floor().max(0.0), u1.ceil().min(max));
        let (c_lo, c_hi) = (v0.floor().max(0.0), v1.ceil().min(max));
        if r_lo > r_hi || c_lo > c_hi {
            return;
        }
        for r in r_lo as usize..=r_hi as usize {
            for col in c_lo as usize..=c_hi as usize {
                let (x, y) = self.cell_center(r, col);
                let (dx, dy) = (x - center.x, y - center.y);
                let along = c * dx + s * dy;
                let across = -s * dx + c * dy;
                if along.abs() <= hl && across.abs() <= hw {
                    out[r * self.size + col] = value;
                }
            }
        }
        if let Some((r, col)) = self.cell_of(center.x, center.y) {
            out[r * self.size + col] = value;
        }
    }

    /// Re-projects a raster taken at world pose `from` into the grid of world pose `to`
    /// (nearest cell). Cells of `to` that `from` did not cover become 0.
    pub fn align(&self, src: &[u8], from: &Pose2, to: &Pose2, out: &mut [u8]) {
        debug_assert_eq!(src.len(), self.cells());
        debug_assert_eq!(out.len(), self.cells());
        // A point p in `to`'s frame is rel · p in `from`'s frame.
        let rel = to.relative_to(from);
        let (s, c) = rel.theta.sin_cos();
        // The sums of `cell_center` and `cell_of` in their own order, each term computed once
        // per row or column: the same cells as the plain per-cell loop, bit for bit
        // (`align_is_the_per_cell_reprojection`); the per-cell loop and its `floor` calls
        // were a tenth of a closed-loop run.
        let n = self.size;
        let (half, size) = (n as f64 / 2.0, n as f64);
        let centre = |i: usize| (half - i as f64 - 0.5) * self.resolution;
        let (ys_c, ys_s): (Vec<f64>, Vec<f64>) =
            (0..n).map(|j| (c * centre(j), s * centre(j))).unzip();
        // Floor of a value known to be in [0, size) is its truncation.
        let index = |v: f64| (v >= 0.0 && v < size).then_some(v as usize);
        for (r, row) in out.chunks_exact_mut(n).enumerate() {
            let x = centre(r);
            let (fx0, fy0) = (rel.x + c * x, rel.y + s * x);
            for (col, cell) in row.iter_mut().enumerate() {
                let fx = fx0 - ys_s[col];
                let fy = fy0 + ys_c[col];
                let sr = index(half - fx / self.resolution);
                let sc = index(half - fy / self.resolution);
                *cell = match (sr, sc) {
                    (Some(sr), Some(sc)) => src[sr * n + sc],
                    _ => 0,
                };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cell_center_and_cell_of_agree() {
        let g = BevGrid::default();
        for (r, c) in [(0, 0), (47, 48), (95, 3), (12, 95)] {
            let (x, y) = g.cell_center(r, c);
            assert_eq!(g.cell_of(x, y), Some((r, c)));
            let (u, v) = g.continuous_index(x, y);
            assert!((u - r as f64).abs() < 1e-12 && (v - c as f64).abs() < 1e-12);
        }
        assert_eq!(g.cell_of(24.01, 0.0), None);
        assert_eq!(g.cell_of(0.0, -24.01), None);
        // Forward is up, left is left.
        let (r, c) = g.cell_of(10.0, 5.0).unwrap();
        assert!(r < 48 && c < 48);
    }

    #[test]
    fn box_covers_its_area() {
        let g = BevGrid::default();
        let mut out = vec![0u8; g.cells()];
        g.fill_box(&Pose2::new(3.0, -2.0, 0.4), 4.5, 1.8, 2, &mut out);
        let n = out.iter().filter(|&&v| v == 2).count() as f64;
        let expected = 4.5 * 1.8 / (g.resolution * g.resolution);
        assert!(
            (n - expected).abs() / expected < 0.25,
            "{n} cells for {expected}"
        );
        let mut tiny = vec![0u8; g.cells()];
        g.fill_box(&Pose2::new(0.1, 0.1, 0.0), 0.2, 0.2, 1, &mut tiny);
        assert_eq!(tiny.iter().filter(|&&v| v == 1).count(), 1);
    }

    /// The reprojection as `cell_center` and `cell_of` define it, a cell at a time.
    fn align_per_cell(g: &BevGrid, src: &[u8], from: &Pose2, to: &Pose2) -> Vec<u8> {
        let rel = to.relative_to(from);
        let (s, c) = rel.theta.sin_cos();
        let mut out = vec![0u8; g.cells()];
        for r in 0..g.size {
            for col in 0..g.size {
                let (x, y) = g.cell_center(r, col);
                let (fx, fy) = (rel.x + c * x - s * y, rel.y + s * x + c * y);
                if let Some((sr, sc)) = g.cell_of(fx, fy) {
                    out[r * g.size + col] = src[sr * g.size + sc];
                }
            }
        }
        out
    }

    #[test]
    fn align_is_the_per_cell_reprojection() {
        let g = BevGrid::default();
        // Every cell its own value, so that any cell taken from elsewhere shows.
        let src: Vec<u8> = (0..g.cells()).map(|i| (i % 251) as u8 + 1).collect();
        let mut out = vec![0u8; g.cells()];
        let mut x = 0.37_f64;
        for i in 0..200 {
            // Poses a frame or a few apart, and cell-aligned ones where ties are exact.
            x = (x * 3.9 * (1.0 - x)).clamp(1e-3, 1.0 - 1e-3);
            let from = Pose2::new(10.0 * x, -4.0 * x, x - 0.5);
            let to = if i % 4 == 0 {
                Pose2::new(from.x + g.resolution * (i % 7) as f64, from.y, from.theta)
            } else {
                Pose2::new(
                    from.x + 3.0 * x - 1.0,
                    from.y + x,
                    from.theta + 0.2 * x - 0.1,
                )
            };
            g.align(&src, &from, &to, &mut out);
            assert_eq!(
                out,
                align_per_cell(&g, &src, &from, &to),
                "{from:?} → {to:?}"
            );
        }
    }

    #[test]
    fn align_moves_content_with_the_vehicle() {
        let g = BevGrid::default();
        let mut src = vec![0u8; g.cells()];
        let from = Pose2::new(0.0, 0.0, 0.0);
        // An obstacle 10 m ahead of `from`.
        let (r, c) = g.cell_of(10.0, 0.0).unwrap();
        src[r * g.size + c] = 1;
        // The vehicle drove 4 m forward and turned left by 90°: the obstacle is now 6 m to its right.
        let to = Pose2::new(4.0, 0.0, std::f64::consts::FRAC_PI_2);
        let mut out = vec![0u8; g.cells()];
        g.align(&src, &from, &to, &mut out);
        let (cx, cy) = g.cell_center(r, c);
        let (tx, ty) = to.inverse_transform_point(cx, cy);
        assert!((tx - 0.0).abs() < 0.5 && (ty + 6.0).abs() < 0.5);
        let (r2, c2) = g.cell_of(tx, ty).unwrap();
        let hits: Vec<usize> = (0..g.cells()).filter(|&i| out[i] == 1).collect();
        assert_eq!(hits, vec![r2 * g.size + c2]);
    }
}
