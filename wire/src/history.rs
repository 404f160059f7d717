//! The forecaster's input, X^{T⁻:0} (paper eq. 1): the last T⁻ lidar rasters, each
//! re-projected into the current pose's grid, interleaved with the vehicle's own footprint at
//! each of those times. The footprint channel is what lets the model see the vehicle's own
//! motion in open space, where lidar alone shows nothing static to move against. The agent
//! knows its own pose history, so this uses no information a real vehicle would lack.
//!
//! `sim-server export` and the agent both build inputs with [`History`], so training and
//! inference see exactly the same tensor.

use crate::bev::BevGrid;
use crate::pose::Pose2;
use std::collections::VecDeque;

/// Channels of the input tensor for `t_past` frames.
pub const fn input_channels(t_past: usize) -> usize {
    2 * t_past
}

/// The last `t_past` (pose, lidar raster) pairs of one vehicle, oldest first.
#[derive(Clone, Debug)]
pub struct History {
    grid: BevGrid,
    t_past: usize,
    length: f64,
    width: f64,
    frames: VecDeque<(Pose2, Vec<u8>)>,
}

impl History {
    /// `length` and `width` are the vehicle's own footprint in metres.
    pub fn new(grid: BevGrid, t_past: usize, length: f64, width: f64) -> Self {
        Self {
            grid,
            t_past,
            length,
            width,
            frames: VecDeque::with_capacity(t_past + 1),
        }
    }

    pub fn clear(&mut self) {
        self.frames.clear();
    }

    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// True once `t_past` frames have been seen.
    pub fn is_full(&self) -> bool {
        self.frames.len() == self.t_past
    }

    /// Adds the newest frame: the world pose it was taken at and its lidar-hit raster.
    pub fn push(&mut self, pose: Pose2, hits: &[u8]) {
        assert_eq!(
            hits.len(),
            self.grid.cells(),
            "raster size does not match the grid"
        );
        if self.frames.len() == self.t_past {
            self.frames.pop_front();
        }
        self.frames.push_back((pose, hits.to_vec()));
    }

    /// The newest pose, if any frame was pushed.
    pub fn current_pose(&self) -> Option<Pose2> {
        self.frames.back().map(|(p, _)| *p)
    }

    /// Writes the input tensor [2·T⁻, S, S] (channel 2k: hits of frame k, 2k+1: own footprint
    /// at frame k; k = 0 the oldest) into `out`, as 0.0 / 1.0. Until `t_past` frames exist the
    /// oldest frame is repeated, as for a vehicle that stood still before the episode began.
    pub fn write_input(&self, out: &mut [f32]) {
        let cells = self.grid.cells();
        assert_eq!(
            out.len(),
            input_channels(self.t_past) * cells,
            "input buffer has the wrong size"
        );
        let Some((current, _)) = self.frames.back() else {
            out.fill(0.0);
            return;
        };
        let missing = self.t_past - self.frames.len();
        let mut aligned = vec![0u8; cells];
        let mut footprint = vec![0u8; cells];
        for k in 0..self.t_past {
            let (pose, hits) = &self.frames[k.saturating_sub(missing)];
            self.grid.align(hits, pose, current, &mut aligned);
            footprint.fill(0);
            self.grid.fill_box(
                &pose.relative_to(current),
                self.length,
                self.width,
                1,
                &mut footprint,
            );
            let (a, b) = out[2 * k * cells..(2 * k + 2) * cells].split_at_mut(cells);
            for (o, &v) in a.iter_mut().zip(&aligned) {
                *o = v as f32;
            }
            for (o, &v) in b.iter_mut().zip(&footprint) {
                *o = v as f32;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn footprints_trail_behind_a_vehicle_driving_forward() {
        let grid = BevGrid::default();
        let mut h = History::new(grid, 3, 4.5, 1.8);
        let empty = vec![0u8; grid.cells()];
        for k in 0..3 {
            h.push(Pose2::new(5.0 * k as f64, 0.0, 0.0), &empty);
        }
        let mut input = vec![0f32; input_channels(3) * grid.cells()];
        h.write_input(&mut input);
        let cells = grid.cells();
        let centroid_x = |k: usize| {
            let ch = &input[(2 * k + 1) * cells..(2 * k + 2) * cells];
            let (mut sum, mut n) = (0.0, 0.0);
            for (i, &v) in ch.iter().enumerate() {
                if v > 0.0 {
                    sum += grid.cell_center(i / grid.size, i % grid.size).0;
                    n += 1.0;
                }
            }
            sum / n
        };
        assert!((centroid_x(0) + 10.0).abs() < 0.5);
        assert!((centroid_x(1) + 5.0).abs() < 0.5);
        assert!(centroid_x(2).abs() < 0.5);
    }

    #[test]
    fn short_history_repeats_the_oldest_frame() {
        let grid = BevGrid {
            size: 8,
            resolution: 1.0,
        };
        let mut h = History::new(grid, 4, 1.0, 1.0);
        let mut hits = vec![0u8; grid.cells()];
        hits[3] = 1;
        h.push(Pose2::default(), &hits);
        let mut input = vec![0f32; input_channels(4) * grid.cells()];
        h.write_input(&mut input);
        for k in 0..4 {
            assert_eq!(input[2 * k * grid.cells() + 3], 1.0);
        }
    }
}
