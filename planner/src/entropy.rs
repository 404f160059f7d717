//! The uncertainty map U^t (paper eq. 3): Shannon entropy over the three softmaxed classes of
//! each cell, in nats, so 0 ≤ u ≤ ln 3. Terms with p ≤ 0 count as 0 (0 ln 0 = 0); a sum that
//! rounding or unnormalised input pushes outside [0, ln 3] is clamped back, and a cell with a
//! NaN probability gets ln 3 (nothing is known about it).

use crate::error::Error;
use crate::forecast::Forecast;
use mate_wire::defaults::T_FUTURE;
use mate_wire::{BevGrid, Class};

/// ln 3, the entropy of the uniform distribution over the three classes: the value of every
/// unknown cell or waypoint.
pub const MAX_ENTROPY: f32 = mate_wire::compact::UNKNOWN_ENTROPY;

/// Smallest probability whose p·ln p is evaluated; below it the term is 0 (|p ln p| < 7e-29).
const TINY: f32 = 1e-30;

/// Natural logarithm of a normal positive f32, to about 2 ulp: exponent split, then
/// ln m = 2·atanh((m−1)/(m+1)) as an odd series, with m ∈ [√½, √2). Branch-free so the entropy
/// loop vectorises (libm's logf does not).
#[inline(always)]
pub fn ln(x: f32) -> f32 {
    let bits = x.to_bits();
    let mut e = ((bits >> 23) & 0xff) as i32 - 127;
    let mut m = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000);
    let big = m > std::f32::consts::SQRT_2;
    m = if big { m * 0.5 } else { m };
    e += big as i32;
    let s = (m - 1.0) / (m + 1.0);
    let s2 = s * s;
    let series = 1.0 + s2 * (1.0 / 3.0 + s2 * (1.0 / 5.0 + s2 * (1.0 / 7.0 + s2 * (1.0 / 9.0))));
    e as f32 * std::f32::consts::LN_2 + 2.0 * s * series
}

#[inline(always)]
fn term(p: f32) -> f32 {
    // A compare-and-select (one maxps) rather than f32::max; NaN p selects TINY, and −NaN · ln
    // stays NaN for `finish` to catch.
    let clamped = if p > TINY { p } else { TINY };
    -p * ln(clamped)
}

#[inline(always)]
fn finish(u: f32) -> f32 {
    let u = u.clamp(0.0, MAX_ENTROPY);
    if u.is_nan() { MAX_ENTROPY } else { u }
}

/// Eq. 3 for one cell: u = −Σ_c p(c) ln p(c).
pub fn cell_entropy(p: [f32; 3]) -> f32 {
    finish(term(p[0]) + term(p[1]) + term(p[2]))
}

/// U^{1:T⁺}, [T⁺][S][S] row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct EntropyMap {
    grid: BevGrid,
    data: Vec<f32>,
}

impl EntropyMap {
    pub fn new(grid: BevGrid) -> Self {
        Self {
            grid,
            data: vec![MAX_ENTROPY; T_FUTURE * grid.cells()],
        }
    }

    /// A map received whole, U of all T⁺ frames as [`EntropyMap::data`] gives it (the dense
    /// baseline of `coordinator bench-exchange`). Checks the length and that every value is
    /// finite.
    pub(crate) fn from_planes(grid: BevGrid, data: Vec<f32>) -> Result<Self, Error> {
        let n = T_FUTURE * grid.cells();
        if data.len() != n {
            return Err(Error::InvalidCost(format!(
                "{} entropy values, expected {n} = [{T_FUTURE}][{s}][{s}]",
                data.len(),
                s = grid.size
            )));
        }
        if data.iter().any(|u| !u.is_finite()) {
            return Err(Error::InvalidCost(
                "every entropy value must be finite".into(),
            ));
        }
        Ok(Self { grid, data })
    }

    pub fn from_forecast(forecast: &Forecast) -> Self {
        let mut m = Self::new(*forecast.grid());
        m.update(forecast);
        m
    }

    /// Recomputes every frame from `forecast` without allocating (same grid expected).
    pub fn update(&mut self, forecast: &Forecast) {
        let cells = forecast.grid().cells();
        self.grid = *forecast.grid();
        self.data.resize(T_FUTURE * cells, MAX_ENTROPY);
        for (t, out) in self.data.chunks_exact_mut(cells).enumerate() {
            let (p0, p1, p2) = (
                forecast.plane(t, Class::Null),
                forecast.plane(t, Class::Ego),
                forecast.plane(t, Class::Allo),
            );
            let (p0, p1, p2) = (&p0[..cells], &p1[..cells], &p2[..cells]);
            for i in 0..cells {
                out[i] = finish(term(p0[i]) + term(p1[i]) + term(p2[i]));
            }
        }
    }

    pub fn grid(&self) -> &BevGrid {
        &self.grid
    }

    /// U^t as an S × S plane (`t` 0-based).
    pub fn frame(&self, t: usize) -> &[f32] {
        let cells = self.grid.cells();
        &self.data[t * cells..(t + 1) * cells]
    }

    /// U of all T⁺ frames, [T⁺][S][S] row-major.
    pub fn data(&self) -> &[f32] {
        &self.data
    }

    #[cfg(test)]
    pub(crate) fn frame_mut(&mut self, t: usize) -> &mut [f32] {
        let cells = self.grid.cells();
        &mut self.data[t * cells..(t + 1) * cells]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ln_matches_std() {
        let mut x = 1e-30f32;
        while x < 4.0 {
            let (a, b) = (ln(x), x.ln());
            assert!(
                (a - b).abs() <= 2e-7 * b.abs().max(1.0),
                "ln({x}) = {a}, std {b}"
            );
            x *= 1.0137;
        }
        assert_eq!(ln(1.0), 0.0);
    }

    #[test]
    fn entropy_is_zero_for_one_hot_and_ln3_for_uniform() {
        for hot in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]] {
            assert_eq!(cell_entropy(hot), 0.0);
        }
        let third = 1.0f32 / 3.0;
        let u = cell_entropy([third, third, third]);
        assert!((u - 3f32.ln()).abs() < 1e-6 && u <= MAX_ENTROPY, "{u}");
        assert!((MAX_ENTROPY as f64 - 3f64.ln()).abs() < 1e-7);
        let half = cell_entropy([0.5, 0.5, 0.0]);
        assert!((half - 2f32.ln()).abs() < 1e-6);
        // Out-of-range inputs stay within the bounds.
        assert_eq!(cell_entropy([0.4, 0.4, 0.4]), MAX_ENTROPY);
        assert_eq!(cell_entropy([f32::NAN, 0.5, 0.5]), MAX_ENTROPY);
        assert!(cell_entropy([-1e-7, 1.0, 0.0]) >= 0.0);
    }

    #[test]
    fn map_matches_cellwise_formula() {
        let grid = BevGrid {
            size: 6,
            resolution: 0.5,
        };
        let cells = grid.cells();
        let mut data = vec![0f32; T_FUTURE * 3 * cells];
        for t in 0..T_FUTURE {
            for i in 0..cells {
                let a = ((t * 7 + i * 13) % 10) as f32 / 10.0;
                let b = (1.0 - a) * ((i % 3) as f32 / 3.0);
                let p = [a, b, 1.0 - a - b];
                for (c, v) in p.iter().enumerate() {
                    data[(t * 3 + c) * cells + i] = *v;
                }
            }
        }
        let f = Forecast::new(grid, data).unwrap();
        let m = EntropyMap::from_forecast(&f);
        for t in 0..T_FUTURE {
            for i in 0..cells {
                let p = [
                    f.plane(t, Class::Null)[i],
                    f.plane(t, Class::Ego)[i],
                    f.plane(t, Class::Allo)[i],
                ];
                let exact: f64 = p
                    .iter()
                    .filter(|&&p| p > 0.0)
                    .map(|&p| -(p as f64) * (p as f64).ln())
                    .sum();
                let u = m.frame(t)[i];
                assert!((u as f64 - exact).abs() < 1e-6 && (0.0..=MAX_ENTROPY).contains(&u));
            }
        }
    }
}
