//! The costmap (paper eq. 2): binarized occupancy B^t = max(P^t_ego, P^t_allo) > θ, its signed
//! distance field D^t in metres ([`crate::distance`]), and the cost C = cost(D):
//!
//! ```text
//! cost(D) = clamp((d_safe − D) / (d_safe − d_lethal), 0, 1)
//! ```
//!
//! 1 inside obstacles and within `d_lethal` of one, falling linearly to 0 at `d_safe`, 0 beyond.
//! Defaults d_lethal = 1.0 m (a car's half-width plus half a cell: closer is a collision from any
//! side) and d_safe = 2.0 m, short enough not to charge a candidate that passes a vehicle in the
//! next lane (3.5 m between centres); θ = 0.5 (tuning: docs/experiments.md). Lower is better,
//! so the argsort ranks the candidates that stay clear first. The cost has compact support
//! (exactly 0 beyond d_safe): that is what lets [`crate::exclusion`] recompute it in a window
//! instead of over the whole grid. Distances are to the car's footprint circles, not only its
//! centre: [`CostParams::footprint_offset`] and [`crate::sampling`].

use crate::distance::DistanceTransform;
use crate::error::Error;
use crate::forecast::Forecast;
use mate_wire::defaults::T_FUTURE;
use mate_wire::{BevGrid, Class};
use serde::{Deserialize, Serialize};

/// Parameters of B, C and of waypoints that fall outside a raster.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CostParams {
    /// θ of eq. 2: a cell is occupied when max(P_ego, P_allo) > θ.
    pub theta: f32,
    /// Distance at and below which the cost is 1, metres.
    pub lethal_distance: f32,
    /// Distance at and beyond which the cost is 0, metres.
    pub safe_distance: f32,
    /// Cost reported for a waypoint outside the raster (its entropy is ln 3). Not 0: unknown
    /// is not free. 0.5 is halfway between free and occupied.
    pub unknown_cost: f32,
    /// Metres ahead of and behind a waypoint, along its heading, where the cost is sampled
    /// too; the waypoint costs the largest of the three ([`crate::sampling`]). 0 samples the
    /// centre only, as the paper does. Default 1.5: three circles over a 4.5 m car.
    pub footprint_offset: f32,
}

impl Default for CostParams {
    fn default() -> Self {
        Self {
            theta: 0.5,
            lethal_distance: 1.0,
            safe_distance: 2.0,
            unknown_cost: 0.5,
            footprint_offset: 1.5,
        }
    }
}

impl CostParams {
    /// Names the first field that is out of range, with its value.
    pub fn validate(&self) -> Result<(), Error> {
        let problem = if !self.theta.is_finite() {
            format!("theta must be finite, got {}", self.theta)
        } else if self.lethal_distance.is_nan() || self.lethal_distance < 0.0 {
            format!("lethal_distance must be ≥ 0, got {}", self.lethal_distance)
        } else if !(self.safe_distance.is_finite() && self.safe_distance > self.lethal_distance) {
            format!(
                "safe_distance must be finite and larger than lethal_distance {}, got {}",
                self.lethal_distance, self.safe_distance
            )
        } else if !self.unknown_cost.is_finite() {
            format!("unknown_cost must be finite, got {}", self.unknown_cost)
        } else if !(self.footprint_offset.is_finite() && self.footprint_offset >= 0.0) {
            format!(
                "footprint_offset must be finite and ≥ 0, got {}",
                self.footprint_offset
            )
        } else {
            return Ok(());
        };
        Err(Error::InvalidCost(problem))
    }

    /// cost(D) of the module docs.
    #[inline(always)]
    pub fn cost_of_distance(&self, d: f32) -> f32 {
        ((self.safe_distance - d) * (1.0 / (self.safe_distance - self.lethal_distance)))
            .clamp(0.0, 1.0)
    }
}

/// Which classes make a cell occupied.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Occupancy {
    /// Eq. 2 as written: max(P_ego, P_allo) > θ. What a peer answers queries from: its own
    /// ego class is the peer itself, an obstacle for whoever asks.
    EgoAndAllo,
    /// P_allo > θ: a vehicle's own map for its own candidates when self-exclusion is on, so
    /// its predicted own occupancy does not count against its own candidates.
    AlloOnly,
}

/// A cell of B^t: 0 is free, any other value occupied. Bit [`OTHER`]: P_allo > θ, another
/// vehicle. Bit [`SELF`]: P_ego > θ, the map's own vehicle (only under
/// [`Occupancy::EgoAndAllo`]). A peer's self-exclusion clears only cells that are `OTHER` and
/// nothing else: the peer's own predicted footprint is never the querying ego, and clearing it
/// told an ego close behind the peer that the peer's place was free.
pub const OTHER: u8 = 1;
/// See [`OTHER`].
pub const SELF: u8 = 2;

/// B^t for one frame into `out` ([`OTHER`], [`SELF`]). NaN probabilities compare false: free
/// in B, but their cells carry maximum entropy in U.
pub fn binarize(forecast: &Forecast, t: usize, theta: f32, occupancy: Occupancy, out: &mut [u8]) {
    let allo = forecast.plane(t, Class::Allo);
    match occupancy {
        Occupancy::EgoAndAllo => {
            let ego = forecast.plane(t, Class::Ego);
            for ((o, &e), &a) in out.iter_mut().zip(ego).zip(allo) {
                *o = ((a > theta) as u8 * OTHER) | ((e > theta) as u8 * SELF);
            }
        }
        Occupancy::AlloOnly => {
            for (o, &a) in out.iter_mut().zip(allo) {
                *o = (a > theta) as u8 * OTHER;
            }
        }
    }
}

/// B, D and C for the T⁺ frames of one forecast, each [T⁺][S][S] row-major.
#[derive(Clone, Debug)]
pub struct CostMap {
    grid: BevGrid,
    params: CostParams,
    occupancy: Occupancy,
    occupied: Vec<u8>,
    distance: Vec<f32>,
    cost: Vec<f32>,
}

impl CostMap {
    /// An empty map (no obstacle) for `grid`.
    pub fn new(grid: BevGrid, params: CostParams, occupancy: Occupancy) -> Result<Self, Error> {
        params.validate()?;
        let n = T_FUTURE * grid.cells();
        Ok(Self {
            grid,
            params,
            occupancy,
            occupied: vec![0; n],
            distance: vec![crate::distance::NO_OBSTACLE; n],
            cost: vec![0.0; n],
        })
    }

    /// A map received whole, B and C of all T⁺ frames as [`CostMap::occupied_planes`] and
    /// [`CostMap::cost_planes`] give them (the dense baseline of `coordinator bench-exchange`).
    /// D is not part of it: [`CostMap::distance`] of such a map is NaN. Checks the lengths,
    /// that B holds only the [`OTHER`] and [`SELF`] bits and that C is finite.
    pub(crate) fn from_planes(
        grid: BevGrid,
        params: CostParams,
        occupancy: Occupancy,
        occupied: Vec<u8>,
        cost: Vec<f32>,
    ) -> Result<Self, Error> {
        params.validate()?;
        let n = T_FUTURE * grid.cells();
        if occupied.len() != n || cost.len() != n {
            return Err(Error::InvalidCost(format!(
                "{} occupancy and {} cost values, expected {n} = [{T_FUTURE}][{s}][{s}] each",
                occupied.len(),
                cost.len(),
                s = grid.size
            )));
        }
        if occupied.iter().any(|&b| b > OTHER | SELF) || cost.iter().any(|c| !c.is_finite()) {
            return Err(Error::InvalidCost(
                "occupancy cells may hold only the OTHER and SELF bits, and every cost must be finite".into(),
            ));
        }
        Ok(Self {
            grid,
            params,
            occupancy,
            occupied,
            distance: vec![f32::NAN; n],
            cost,
        })
    }

    /// Rebuilds every frame from `forecast` (eq. 2), without allocating when the grid is unchanged.
    pub fn update(&mut self, forecast: &Forecast, edt: &mut DistanceTransform) {
        let grid = *forecast.grid();
        let cells = grid.cells();
        self.grid = grid;
        for v in [&mut self.distance, &mut self.cost] {
            v.resize(T_FUTURE * cells, 0.0);
        }
        self.occupied.resize(T_FUTURE * cells, 0);
        let res = grid.resolution as f32;
        for t in 0..T_FUTURE {
            let span = t * cells..(t + 1) * cells;
            let occ = &mut self.occupied[span.clone()];
            binarize(forecast, t, self.params.theta, self.occupancy, occ);
            let d = &mut self.distance[span.clone()];
            edt.signed(grid.size, grid.size, occ, res, d);
            for (c, &d) in self.cost[span].iter_mut().zip(d.iter()) {
                *c = self.params.cost_of_distance(d);
            }
        }
    }

    pub fn grid(&self) -> &BevGrid {
        &self.grid
    }

    pub fn params(&self) -> &CostParams {
        &self.params
    }

    pub fn occupancy(&self) -> Occupancy {
        self.occupancy
    }

    /// B^t (`t` 0-based), cells as [`OTHER`] says.
    pub fn occupied(&self, t: usize) -> &[u8] {
        let cells = self.grid.cells();
        &self.occupied[t * cells..(t + 1) * cells]
    }

    /// D^t in metres (NaN in a map built by [`crate::Maps::from_planes`], which has no D).
    pub fn distance(&self, t: usize) -> &[f32] {
        let cells = self.grid.cells();
        &self.distance[t * cells..(t + 1) * cells]
    }

    /// C^t = cost(D^t).
    pub fn cost(&self, t: usize) -> &[f32] {
        let cells = self.grid.cells();
        &self.cost[t * cells..(t + 1) * cells]
    }

    /// C of all T⁺ frames, [T⁺][S][S] row-major.
    pub fn cost_planes(&self) -> &[f32] {
        &self.cost
    }

    /// B of all T⁺ frames, [T⁺][S][S] row-major, cells as [`OTHER`] says.
    pub fn occupied_planes(&self) -> &[u8] {
        &self.occupied
    }

    #[cfg(test)]
    pub(crate) fn cost_mut(&mut self, t: usize) -> &mut [f32] {
        let cells = self.grid.cells();
        &mut self.cost[t * cells..(t + 1) * cells]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mate_wire::defaults::CLASSES;

    #[test]
    fn cost_is_one_near_obstacles_and_zero_far_away() {
        let p = CostParams::default();
        assert_eq!(p.cost_of_distance(-3.0), 1.0);
        assert_eq!(p.cost_of_distance(0.0), 1.0);
        assert_eq!(p.cost_of_distance(1.0), 1.0);
        assert_eq!(p.cost_of_distance(1.5), 0.5);
        assert_eq!(p.cost_of_distance(2.0), 0.0);
        assert_eq!(p.cost_of_distance(crate::distance::NO_OBSTACLE), 0.0);
        assert!(
            CostParams {
                safe_distance: 0.5,
                ..p
            }
            .validate()
            .is_err()
        );
    }

    #[test]
    fn a_bad_cost_parameter_is_named_with_its_value() {
        assert!(CostParams::default().validate().is_ok());
        let message = |p: CostParams| p.validate().unwrap_err().to_string();
        let close = CostParams {
            safe_distance: 0.2,
            ..CostParams::default()
        };
        assert!(
            message(close).contains("safe_distance must be finite and larger than lethal_distance")
        );
        let backwards = CostParams {
            footprint_offset: -1.0,
            ..CostParams::default()
        };
        assert!(message(backwards).contains("footprint_offset must be finite and ≥ 0, got -1"));
    }

    #[test]
    fn occupancy_uses_max_of_ego_and_allo_over_theta() {
        let grid = BevGrid {
            size: 2,
            resolution: 0.5,
        };
        let cells = 4;
        let mut data = vec![0f32; T_FUTURE * CLASSES * cells];
        // cell 0: ego 0.6; cell 1: allo 0.7; cell 2: ego 0.4 + allo 0.4 (not over θ); cell 3: null.
        let set = |d: &mut Vec<f32>, c: Class, i: usize, v: f32| d[(c as usize) * cells + i] = v;
        set(&mut data, Class::Ego, 0, 0.6);
        set(&mut data, Class::Null, 0, 0.4);
        set(&mut data, Class::Allo, 1, 0.7);
        set(&mut data, Class::Null, 1, 0.3);
        set(&mut data, Class::Ego, 2, 0.4);
        set(&mut data, Class::Allo, 2, 0.4);
        set(&mut data, Class::Null, 2, 0.2);
        set(&mut data, Class::Null, 3, 1.0);
        let f = Forecast::new(grid, data).unwrap();
        let mut b = [0u8; 4];
        binarize(&f, 0, 0.5, Occupancy::EgoAndAllo, &mut b);
        assert_eq!(b, [SELF, OTHER, 0, 0]);
        binarize(&f, 0, 0.5, Occupancy::AlloOnly, &mut b);
        assert_eq!(b, [0, OTHER, 0, 0]);
        // Below θ = 0.5 a cell can be both.
        binarize(&f, 0, 0.35, Occupancy::EgoAndAllo, &mut b);
        assert_eq!(b, [SELF, OTHER, SELF | OTHER, 0]);
    }
}
