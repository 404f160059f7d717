//! The forecast P^{1:T⁺}_{null, ego, allo} (paper eq. 1): f32 class probabilities laid out
//! [T⁺][3][S][S] row-major (softmax already applied), every frame in the grid of the vehicle's
//! pose at planning time. [`Forecast::from_labels`] builds the one-hot forecast of a
//! ground-truth label raster, the input of the oracle.

use crate::error::Error;
use mate_wire::defaults::{CLASSES, T_FUTURE};
use mate_wire::{BevGrid, Class};

#[derive(Clone, Debug, PartialEq)]
pub struct Forecast {
    grid: BevGrid,
    data: Vec<f32>,
}

/// Values in a forecast of T⁺ frames on `grid`.
pub fn forecast_len(grid: &BevGrid) -> usize {
    T_FUTURE * CLASSES * grid.cells()
}

impl Forecast {
    /// Takes the model's output as it comes: [T⁺][3][S][S] probabilities.
    pub fn new(grid: BevGrid, data: Vec<f32>) -> Result<Self, Error> {
        let expected = forecast_len(&grid);
        if data.len() != expected {
            return Err(Error::ForecastShape {
                got: data.len(),
                expected,
                frames: T_FUTURE,
                size: grid.size,
            });
        }
        Ok(Self { grid, data })
    }

    /// The one-hot forecast of ground-truth class labels, u8 [T⁺][S][S] (values of [`Class`]).
    pub fn from_labels(grid: BevGrid, labels: &[u8]) -> Result<Self, Error> {
        let cells = grid.cells();
        if labels.len() != T_FUTURE * cells {
            return Err(Error::ForecastShape {
                got: labels.len() * CLASSES,
                expected: forecast_len(&grid),
                frames: T_FUTURE,
                size: grid.size,
            });
        }
        let mut data = vec![0f32; forecast_len(&grid)];
        for (t, frame) in labels.chunks_exact(cells).enumerate() {
            for (i, &label) in frame.iter().enumerate() {
                if label as usize >= CLASSES {
                    return Err(Error::BadLabel {
                        index: t * cells + i,
                        value: label,
                    });
                }
                data[(t * CLASSES + label as usize) * cells + i] = 1.0;
            }
        }
        Ok(Self { grid, data })
    }

    pub fn grid(&self) -> &BevGrid {
        &self.grid
    }

    /// T⁺.
    pub fn frames(&self) -> usize {
        T_FUTURE
    }

    /// The whole tensor, [T⁺][3][S][S].
    pub fn data(&self) -> &[f32] {
        &self.data
    }

    /// P^t_class as an S × S row-major plane (`t` 0-based).
    pub fn plane(&self, t: usize, class: Class) -> &[f32] {
        let cells = self.grid.cells();
        let start = (t * CLASSES + class as usize) * cells;
        &self.data[start..start + cells]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_become_one_hot_planes() {
        let grid = BevGrid {
            size: 4,
            resolution: 1.0,
        };
        let mut labels = vec![0u8; T_FUTURE * 16];
        labels[16 * 2 + 5] = 2;
        labels[16 * 4 + 15] = 1;
        let f = Forecast::from_labels(grid, &labels).unwrap();
        assert_eq!(f.plane(2, Class::Allo)[5], 1.0);
        assert_eq!(f.plane(2, Class::Null)[5], 0.0);
        assert_eq!(f.plane(4, Class::Ego)[15], 1.0);
        for t in 0..T_FUTURE {
            for i in 0..16 {
                let s: f32 = [Class::Null, Class::Ego, Class::Allo]
                    .iter()
                    .map(|&c| f.plane(t, c)[i])
                    .sum();
                assert_eq!(s, 1.0);
            }
        }
        labels[3] = 7;
        assert_eq!(
            Forecast::from_labels(grid, &labels),
            Err(Error::BadLabel { index: 3, value: 7 })
        );
        assert!(matches!(
            Forecast::new(grid, vec![0.0; 10]),
            Err(Error::ForecastShape { .. })
        ));
    }
}
