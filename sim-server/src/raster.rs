//! The BEV lidar raster: u8 cells on the `mate_wire::BevGrid`, 1 where a lidar return lands
//! (on a vehicle or a building), 0 elsewhere, in the vehicle's own frame.

use crate::lidar::{Lidar, NO_HIT};
use mate_wire::BevGrid;

/// Marks the cell of every beam's return; beams that hit nothing leave no mark.
pub fn rasterize_hits(grid: &BevGrid, lidar: &Lidar, ranges: &[f64], ids: &[u32], out: &mut [u8]) {
    out.fill(0);
    for (i, (&r, &id)) in ranges.iter().zip(ids).enumerate() {
        if id == NO_HIT {
            continue;
        }
        let (dx, dy) = lidar.direction(i);
        if let Some((row, col)) = grid.cell_of(r * dx, r * dy) {
            out[row * grid.size + col] = 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mate_scenario::LidarConfig;

    #[test]
    fn a_return_ahead_lands_in_the_upper_half() {
        let grid = BevGrid::default();
        let lidar = Lidar::new(&LidarConfig {
            beams: 4,
            range: 20.0,
        });
        let mut out = vec![0u8; grid.cells()];
        rasterize_hits(
            &grid,
            &lidar,
            &[10.0, 20.0, 20.0, 5.0],
            &[0, NO_HIT, NO_HIT, 1],
            &mut out,
        );
        let marked: Vec<(usize, usize)> = (0..grid.cells())
            .filter(|&i| out[i] == 1)
            .map(|i| (i / grid.size, i % grid.size))
            .collect();
        // Beam 0 straight ahead 10 m, beam 3 to the right 5 m.
        assert_eq!(
            marked,
            vec![
                grid.cell_of(10.0, 0.0).unwrap(),
                grid.cell_of(0.0, -5.0).unwrap()
            ]
        );
        assert!(marked[0].0 < 48 && marked[1].1 > 48);
    }
}
