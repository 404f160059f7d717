//! Trajectory exchange, the replying side (paper eq. 4–5): a peer maps the ego's dictionary into
//! its own frame with R_e^a = peer⁻¹ ∘ ego, then samples its cost map C and entropy map U at
//! every waypoint, waypoint k in forecast frame [`waypoint_frame`]`(k)` (the paper's ⌈j/3⌉).
//!
//! Sampling is bilinear in the grid's continuous (row, col) coordinates
//! ([`BevGrid::continuous_index`], cell centres at whole numbers): exact at cell centres, linear
//! between them. A waypoint is on the raster when it lies inside the square the cells cover,
//! −½ ≤ row, col < S − ½ (in the outer half cell it takes the edge value); anywhere else it is
//! unknown: cost = [`CostParams::unknown_cost`], entropy = ln 3, never free space.
//!
//! The footprint cost: a waypoint's cost is the largest of C at its centre and at the points
//! [`CostParams::footprint_offset`] (1.5 m) ahead and behind it along its heading, three
//! circles that cover a 4.5 m car. The centre alone is 2.25 m behind the front bumper, so with
//! d_safe = 2 m it saw a car directly ahead only on contact, while a car in the next lane is as
//! far from all three points as from the centre. Its entropy is the centre's: what the peer
//! knows of the place. The reply keeps its size.
//!
//! The reply is `cost[N·W]` and `entropy[N·W]`, candidate-major (i·W + k): the 2400 floats of
//! the paper's bandwidth section.

use crate::costmap::{CostMap, CostParams, Occupancy};
use crate::dictionary::{Dictionary, waypoint_frame};
use crate::distance::DistanceTransform;
use crate::entropy::{EntropyMap, MAX_ENTROPY};
use crate::error::Error;
use crate::exclusion::{Overlay, SelfExclusion};
use crate::forecast::Forecast;
use mate_wire::defaults::WAYPOINTS;
use mate_wire::{BevGrid, Pose2};

/// R_e^a: the ego's frame expressed in the peer's frame, peer⁻¹ ∘ ego (both world poses).
/// A point p in the ego's frame is at R_e^a · p in the peer's.
pub fn relative_transform(ego_world: &Pose2, peer_world: &Pose2) -> Pose2 {
    ego_world.relative_to(peer_world)
}

/// Everything a vehicle samples from for one frame: its cost map and entropy map.
#[derive(Clone, Debug)]
pub struct Maps {
    cost: CostMap,
    entropy: EntropyMap,
}

impl Maps {
    /// Empty maps (no obstacle, maximum entropy) for `grid`.
    pub fn new(grid: BevGrid, params: CostParams, occupancy: Occupancy) -> Result<Self, Error> {
        check_grid(&grid)?;
        Ok(Self {
            cost: CostMap::new(grid, params, occupancy)?,
            entropy: EntropyMap::new(grid),
        })
    }

    /// Maps received whole from a peer (the dense baseline of `coordinator bench-exchange`):
    /// B, C and U of all T⁺ frames, [T⁺][S][S] row-major each, as
    /// [`CostMap::occupied_planes`], [`CostMap::cost_planes`] and [`EntropyMap::data`] give
    /// them, with the `params` and `occupancy` the peer built them with. Sampling them
    /// ([`Responder::reply`], self-exclusion included) gives exactly the peer's reply. D is
    /// not carried ([`CostMap::distance`] is NaN); shapes and finiteness are checked.
    pub fn from_planes(
        grid: BevGrid,
        params: CostParams,
        occupancy: Occupancy,
        occupied: Vec<u8>,
        cost: Vec<f32>,
        entropy: Vec<f32>,
    ) -> Result<Self, Error> {
        check_grid(&grid)?;
        Ok(Self {
            cost: CostMap::from_planes(grid, params, occupancy, occupied, cost)?,
            entropy: EntropyMap::from_planes(grid, entropy)?,
        })
    }

    /// B, D, C and U of a forecast (eq. 2 and 3).
    pub fn build(
        forecast: &Forecast,
        params: CostParams,
        occupancy: Occupancy,
        edt: &mut DistanceTransform,
    ) -> Result<Self, Error> {
        let mut m = Self::new(*forecast.grid(), params, occupancy)?;
        m.update(forecast, edt);
        Ok(m)
    }

    /// Rebuilds from a new forecast, reusing the buffers.
    pub fn update(&mut self, forecast: &Forecast, edt: &mut DistanceTransform) {
        self.cost.update(forecast, edt);
        self.entropy.update(forecast);
    }

    /// [`Maps::update`] for a second map of the same `forecast` (another occupancy rule):
    /// U depends on the forecast alone, so it is copied from `built`, a map already updated
    /// from it, instead of computed again (a fifth of a map's time).
    pub fn update_beside(
        &mut self,
        forecast: &Forecast,
        edt: &mut DistanceTransform,
        built: &Maps,
    ) {
        self.cost.update(forecast, edt);
        self.entropy.clone_from(&built.entropy);
    }

    pub fn grid(&self) -> &BevGrid {
        self.cost.grid()
    }

    pub fn cost_map(&self) -> &CostMap {
        &self.cost
    }

    pub fn entropy_map(&self) -> &EntropyMap {
        &self.entropy
    }

    #[cfg(test)]
    pub(crate) fn cost_map_mut(&mut self) -> &mut CostMap {
        &mut self.cost
    }

    /// (C, U) at a point (x, y) metres of this map's frame in frame `t` (0-based), or the
    /// unknown values off the raster. The reference the fast reply loop is tested against.
    pub fn sample(&self, t: usize, x: f64, y: f64) -> (f32, f32) {
        let g = self.grid();
        let (u, v) = g.continuous_index(x, y);
        match Corner::of(u as f32, v as f32, g.size) {
            Some(k) => (
                k.bilinear(self.cost.cost(t), g.size),
                k.bilinear(self.entropy.frame(t), g.size),
            ),
            None => (self.cost.params().unknown_cost, MAX_ENTROPY),
        }
    }

    /// (C, U) of a waypoint at `pose` of this map's frame in frame `t`: unknown when its
    /// centre is off the raster, else U at the centre and C the largest over the centre and
    /// the points [`CostParams::footprint_offset`] ahead and behind it that lie on the raster.
    /// The reference for [`Responder::reply`] without self-exclusion.
    pub fn sample_waypoint(&self, t: usize, pose: &Pose2) -> (f32, f32) {
        let (mut cost, entropy) = self.sample(t, pose.x, pose.y);
        let offset = self.cost.params().footprint_offset as f64;
        if self.on_raster(pose.x, pose.y) && offset > 0.0 {
            for s in [1.0, -1.0] {
                let end = pose.compose(&Pose2::new(s * offset, 0.0, 0.0));
                if self.on_raster(end.x, end.y) {
                    cost = cost.max(self.sample(t, end.x, end.y).0);
                }
            }
        }
        (cost, entropy)
    }

    fn on_raster(&self, x: f64, y: f64) -> bool {
        let g = self.grid();
        let (u, v) = g.continuous_index(x, y);
        Corner::of(u as f32, v as f32, g.size).is_some()
    }
}

fn check_grid(grid: &BevGrid) -> Result<(), Error> {
    if grid.size < 2 || !(grid.resolution.is_finite() && grid.resolution > 0.0) {
        return Err(Error::InvalidCost(format!(
            "grid {grid:?} needs size ≥ 2 and a resolution > 0"
        )));
    }
    Ok(())
}

/// The top-left cell of the 2 × 2 block a point interpolates in, and its fractions.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Corner {
    pub(crate) r: usize,
    pub(crate) c: usize,
    fr: f32,
    fc: f32,
}

impl Corner {
    /// `None` off the raster (NaN included).
    #[inline(always)]
    pub(crate) fn of(u: f32, v: f32, size: usize) -> Option<Corner> {
        let hi = size as f32 - 0.5;
        if !(u >= -0.5 && u < hi && v >= -0.5 && v < hi) {
            return None;
        }
        let last = (size - 1) as f32;
        let (u, v) = (u.clamp(0.0, last), v.clamp(0.0, last));
        let r = (u as usize).min(size - 2);
        let c = (v as usize).min(size - 2);
        Some(Corner {
            r,
            c,
            fr: u - r as f32,
            fc: v - c as f32,
        })
    }

    /// Bilinear value in a plane of row stride `stride` whose (0, 0) is cell (r0, c0).
    #[inline(always)]
    pub(crate) fn bilinear_at(&self, plane: &[f32], stride: usize, r0: usize, c0: usize) -> f32 {
        let i = (self.r - r0) * stride + (self.c - c0);
        let (a, b) = (plane[i], plane[i + 1]);
        let (c, d) = (plane[i + stride], plane[i + stride + 1]);
        let top = a + self.fc * (b - a);
        let bottom = c + self.fc * (d - c);
        top + self.fr * (bottom - top)
    }

    #[inline(always)]
    fn bilinear(&self, plane: &[f32], size: usize) -> f32 {
        self.bilinear_at(plane, size, 0, 0)
    }
}

/// One peer's answer to one query: C^{a,i}_k and U^{a,i}_k for every candidate i and waypoint k.
#[derive(Clone, Debug, PartialEq)]
pub struct Reply {
    candidates: usize,
    waypoints: usize,
    cost: Vec<f32>,
    entropy: Vec<f32>,
}

impl Reply {
    /// A zeroed reply of `candidates` × `waypoints`.
    pub fn new(candidates: usize, waypoints: usize) -> Self {
        let n = candidates * waypoints;
        Self {
            candidates,
            waypoints,
            cost: vec![0.0; n],
            entropy: vec![0.0; n],
        }
    }

    /// A reply received from a peer: checks the shape and that every value is finite.
    pub fn from_parts(
        candidates: usize,
        waypoints: usize,
        cost: Vec<f32>,
        entropy: Vec<f32>,
    ) -> Result<Self, Error> {
        let expected = candidates * waypoints;
        if cost.len() != expected || entropy.len() != expected {
            return Err(Error::ReplyShape {
                got: cost.len(),
                got_entropy: entropy.len(),
                expected,
                candidates,
                waypoints,
            });
        }
        if let Some(index) = cost
            .iter()
            .zip(&entropy)
            .position(|(c, u)| !(c.is_finite() && u.is_finite()))
        {
            return Err(Error::ReplyNotFinite {
                index,
                cost: cost[index],
                entropy: entropy[index],
            });
        }
        Ok(Self {
            candidates,
            waypoints,
            cost,
            entropy,
        })
    }

    pub fn candidates(&self) -> usize {
        self.candidates
    }

    pub fn waypoints(&self) -> usize {
        self.waypoints
    }

    /// C, candidate-major.
    pub fn cost(&self) -> &[f32] {
        &self.cost
    }

    /// U, candidate-major.
    pub fn entropy(&self) -> &[f32] {
        &self.entropy
    }

    /// U, candidate-major, to revise (`crate::pose::widen_entropy`); values stay in [0, ln 3].
    pub fn entropy_mut(&mut self) -> &mut [f32] {
        &mut self.entropy
    }

    pub fn into_parts(self) -> (Vec<f32>, Vec<f32>) {
        (self.cost, self.entropy)
    }

    fn reshape(&mut self, candidates: usize, waypoints: usize) {
        self.candidates = candidates;
        self.waypoints = waypoints;
        self.cost.resize(candidates * waypoints, 0.0);
        self.entropy.resize(candidates * waypoints, 0.0);
    }
}

/// Eq. 4–5 without self-exclusion: the reply of the peer at `peer_world` to the ego at
/// `ego_world` planning with `dict`. Pass the same pose twice for the ego's own contribution.
pub fn sample_reply(
    dict: &Dictionary,
    ego_world: &Pose2,
    peer_world: &Pose2,
    maps: &Maps,
    out: &mut Reply,
) {
    sample_into(
        dict,
        &relative_transform(ego_world, peer_world),
        maps,
        None,
        out,
    );
}

/// R_e^a folded with the grid's continuous index: (row, col) = (u0, v0) + M · (x, y), f32.
struct Affine {
    u0: f32,
    ux: f32,
    uy: f32,
    v0: f32,
    vx: f32,
    vy: f32,
}

impl Affine {
    fn new(grid: &BevGrid, rel: &Pose2) -> Self {
        // continuous_index(X, Y) = (h − X/res, h − Y/res), h = S/2 − ½, with
        // X = rel.x + cos·x − sin·y and Y = rel.y + sin·x + cos·y.
        let h = grid.size as f64 / 2.0 - 0.5;
        let inv = 1.0 / grid.resolution;
        let (s, c) = rel.theta.sin_cos();
        Self {
            u0: (h - rel.x * inv) as f32,
            ux: (-c * inv) as f32,
            uy: (s * inv) as f32,
            v0: (h - rel.y * inv) as f32,
            vx: (-s * inv) as f32,
            vy: (-c * inv) as f32,
        }
    }
}

pub(crate) fn sample_into(
    dict: &Dictionary,
    rel: &Pose2,
    maps: &Maps,
    overlay: Option<&Overlay>,
    out: &mut Reply,
) {
    let n = dict.candidates();
    out.reshape(n, WAYPOINTS);
    let grid = *maps.grid();
    let size = grid.size;
    let a = Affine::new(&grid, rel);
    let params = maps.cost_map().params();
    let (unknown, offset) = (params.unknown_cost, params.footprint_offset);
    let frames: [usize; WAYPOINTS] = std::array::from_fn(waypoint_frame);
    let xy = dict.positions_f32();
    let heading = dict.headings_f32();
    let (cost_out, entropy_out) = (&mut out.cost, &mut out.entropy);
    for ((((chunk, dirs), c_out), u_out), _) in xy
        .chunks_exact(WAYPOINTS)
        .zip(heading.chunks_exact(WAYPOINTS))
        .zip(cost_out.chunks_exact_mut(WAYPOINTS))
        .zip(entropy_out.chunks_exact_mut(WAYPOINTS))
        .zip(0..n)
    {
        for k in 0..WAYPOINTS {
            let [x, y] = chunk[k];
            let u = a.u0 + a.ux * x + a.uy * y;
            let v = a.v0 + a.vx * x + a.vy * y;
            let t = frames[k];
            let cost_at = |corner: &Corner| match overlay.and_then(|o| o.sample(t, corner)) {
                Some(c) => c,
                None => corner.bilinear(maps.cost.cost(t), size),
            };
            match Corner::of(u, v, size) {
                None => {
                    c_out[k] = unknown;
                    u_out[k] = MAX_ENTROPY;
                }
                Some(corner) => {
                    let mut cost = cost_at(&corner);
                    if offset > 0.0 {
                        // The footprint's front and rear points, ± offset along the heading;
                        // one that falls off the raster adds nothing.
                        let [cx, sy] = dirs[k];
                        let du = offset * (a.ux * cx + a.uy * sy);
                        let dv = offset * (a.vx * cx + a.vy * sy);
                        for s in [1.0f32, -1.0] {
                            if let Some(end) = Corner::of(u + s * du, v + s * dv, size) {
                                cost = cost.max(cost_at(&end));
                            }
                        }
                    }
                    c_out[k] = cost;
                    u_out[k] = corner.bilinear(maps.entropy.frame(t), size);
                }
            }
        }
    }
}

/// A peer's query handler: owns the scratch buffers that self-exclusion needs, so answering
/// allocates nothing once warm.
#[derive(Clone, Debug, Default)]
pub struct Responder {
    edt: DistanceTransform,
    overlay: Overlay,
}

impl Responder {
    pub fn new() -> Self {
        Self::default()
    }

    /// The reply of the peer at `peer_world` (whose maps are `maps`, built with
    /// [`Occupancy::EgoAndAllo`]) to the ego at `ego_world` planning with `dict`, with the
    /// querying ego kept out of the cost as `exclusion` says.
    pub fn reply(
        &mut self,
        dict: &Dictionary,
        ego_world: &Pose2,
        peer_world: &Pose2,
        maps: &Maps,
        exclusion: &SelfExclusion,
        out: &mut Reply,
    ) {
        let rel = relative_transform(ego_world, peer_world);
        match exclusion {
            SelfExclusion::Off => sample_into(dict, &rel, maps, None, out),
            SelfExclusion::Footprint(fx) => {
                self.overlay.compute(
                    maps.cost_map(),
                    &rel,
                    dict.initial_speed(),
                    fx,
                    &mut self.edt,
                );
                sample_into(dict, &rel, maps, Some(&self.overlay), out);
            }
        }
    }

    /// The overlay of the last [`Responder::reply`] with self-exclusion (for inspection).
    pub fn overlay(&self) -> &Overlay {
        &self.overlay
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dictionary::{DictionaryParams, Limits};
    use mate_wire::Class;
    use mate_wire::defaults::T_FUTURE;
    use mate_wire::pose::wrap_angle;

    fn close(a: &Pose2, b: &Pose2) -> bool {
        (a.x - b.x).abs() < 1e-9
            && (a.y - b.y).abs() < 1e-9
            && wrap_angle(a.theta - b.theta).abs() < 1e-9
    }

    #[test]
    fn relative_transform_round_trips_and_composes() {
        let ego = Pose2::new(12.0, -3.0, 0.9);
        let a = Pose2::new(-5.0, 20.0, -2.4);
        let b = Pose2::new(30.0, 1.0, 3.0);
        let r_ea = relative_transform(&ego, &a);
        // R_e^a maps ego-frame points to a-frame points that are the same world points.
        let w = Pose2::new(7.0, 1.5, 0.3);
        let in_a = r_ea.compose(&w);
        assert!(close(&a.compose(&in_a), &ego.compose(&w)));
        // Inverse: R_a^e = (R_e^a)⁻¹; composition: R_e^b = R_a^b ∘ R_e^a.
        assert!(close(&relative_transform(&a, &ego), &r_ea.inverse()));
        assert!(close(
            &relative_transform(&a, &b).compose(&r_ea),
            &relative_transform(&ego, &b)
        ));
        assert!(close(&relative_transform(&ego, &ego), &Pose2::default()));
        // And with nalgebra directly.
        let iso = a.iso().inverse() * ego.iso();
        assert!(close(&Pose2::from_iso(&iso), &r_ea));
    }

    #[test]
    fn a_map_built_beside_another_equals_one_built_alone() {
        let grid = BevGrid::default();
        let cells = grid.cells();
        // A confident car ahead and a vague one behind: U is not zero everywhere.
        let mut probs = vec![0.0f32; T_FUTURE * 3 * cells];
        for t in 0..T_FUTURE {
            for i in 0..cells {
                let base = t * 3 * cells;
                let (ego, allo) = match i % 97 {
                    0..=3 => (0.05, 0.9),
                    4..=9 => (0.6, 0.2),
                    _ => (0.01, 0.02),
                };
                probs[base + i] = 1.0 - ego - allo;
                probs[base + cells + i] = ego;
                probs[base + 2 * cells + i] = allo;
            }
        }
        let forecast = Forecast::new(grid, probs).unwrap();
        let mut edt = DistanceTransform::new();
        let params = CostParams::default();
        let served = Maps::build(&forecast, params, Occupancy::EgoAndAllo, &mut edt).unwrap();
        let alone = Maps::build(&forecast, params, Occupancy::AlloOnly, &mut edt).unwrap();
        let mut beside = Maps::new(grid, params, Occupancy::AlloOnly).unwrap();
        beside.update_beside(&forecast, &mut edt, &served);
        assert_eq!(beside.entropy, alone.entropy);
        assert_eq!(beside.cost.cost_planes(), alone.cost.cost_planes());
        assert_ne!(served.cost.cost_planes(), alone.cost.cost_planes());
    }

    /// Maps whose frame-t cost and entropy at cell i are known closed forms.
    fn ramp_maps(grid: BevGrid) -> Maps {
        ramp_maps_with(grid, CostParams::default())
    }

    fn ramp_maps_with(grid: BevGrid, params: CostParams) -> Maps {
        let mut m = Maps::new(grid, params, Occupancy::EgoAndAllo).unwrap();
        let cells = grid.cells();
        for t in 0..T_FUTURE {
            for i in 0..cells {
                let (r, c) = ((i / grid.size) as f32, (i % grid.size) as f32);
                m.cost.cost_mut(t)[i] = 0.01 * r + 0.001 * c + t as f32;
                m.entropy.frame_mut(t)[i] = ((r * 7.0 + c * 3.0) % 11.0) / 10.0;
            }
        }
        m
    }

    #[test]
    fn sampling_is_exact_at_centres_and_linear_between() {
        let grid = BevGrid::default();
        let m = ramp_maps(grid);
        let s = grid.size;
        for t in 0..T_FUTURE {
            for (r, c) in [(0, 0), (0, 95), (95, 0), (95, 95), (47, 48), (10, 70)] {
                let (x, y) = grid.cell_center(r, c);
                assert_eq!(
                    m.sample(t, x, y),
                    (m.cost.cost(t)[r * s + c], m.entropy.frame(t)[r * s + c])
                );
            }
            // Halfway and a quarter of the way between centres: the linear mix.
            for (r, c) in [(3, 4), (60, 20), (94, 94)] {
                let (x0, y0) = grid.cell_center(r, c);
                let (x1, y1) = grid.cell_center(r + 1, c + 1);
                for f in [0.25, 0.5, 0.75] {
                    let (x, y) = (x0 + f * (x1 - x0), y0 + f * (y1 - y0));
                    let (cost, u) = m.sample(t, x, y);
                    let e = m.entropy.frame(t);
                    let ff = f as f32;
                    let mix = |a: f32, b: f32| a + ff * (b - a);
                    let want_u = mix(
                        mix(e[r * s + c], e[r * s + c + 1]),
                        mix(e[(r + 1) * s + c], e[(r + 1) * s + c + 1]),
                    );
                    let want_c = 0.01 * (r as f32 + ff) + 0.001 * (c as f32 + ff) + t as f32;
                    assert!((cost - want_c).abs() < 1e-4 && (u - want_u).abs() < 1e-6);
                }
            }
        }
    }

    #[test]
    fn off_raster_is_unknown_never_free() {
        let grid = BevGrid::default();
        let m = Maps::new(grid, CostParams::default(), Occupancy::EgoAndAllo).unwrap();
        let unknown = (CostParams::default().unknown_cost, MAX_ENTROPY);
        assert_eq!(m.sample(0, 24.01, 0.0), unknown);
        assert_eq!(m.sample(0, 0.0, -24.01), unknown);
        assert_eq!(m.sample(0, f64::NAN, 0.0), unknown);
        // Inside the outer half cell: the edge value, not unknown.
        assert_eq!(m.sample(0, 23.9, 0.0), (0.0, MAX_ENTROPY));
        assert_ne!(m.sample(0, 23.9, 0.0).0, unknown.0);
    }

    #[test]
    fn reply_equals_pointwise_sampling_of_transformed_waypoints() {
        let grid = BevGrid::default();
        let dict = Dictionary::new(DictionaryParams {
            initial_speed: 8.5,
            limits: Limits::default(),
            substeps: 4,
        })
        .unwrap();
        let ego = Pose2::new(100.0, 50.0, 0.4);
        let mut reply = Reply::new(0, 0);
        for footprint_offset in [0.0, 1.5] {
            let m = ramp_maps_with(
                grid,
                CostParams {
                    footprint_offset,
                    ..Default::default()
                },
            );
            let (mut seen_unknown, mut seen_end_higher) = (false, false);
            for peer in [
                Pose2::new(110.0, 58.0, -1.1),
                ego,
                Pose2::new(90.0, 40.0, 2.8),
            ] {
                sample_reply(&dict, &ego, &peer, &m, &mut reply);
                assert_eq!((reply.candidates(), reply.waypoints()), (80, 15));
                let rel = relative_transform(&ego, &peer);
                for i in 0..dict.candidates() {
                    for k in 0..WAYPOINTS {
                        let t = waypoint_frame(k);
                        let p = rel.compose(&dict.waypoint(i, k).pose);
                        let (c, u) = m.sample_waypoint(t, &p);
                        let (gc, gu) = (
                            reply.cost()[i * WAYPOINTS + k],
                            reply.entropy()[i * WAYPOINTS + k],
                        );
                        // f32 transform vs f64: equal up to a few 1e-5 cells of position.
                        assert!(
                            (gc - c).abs() < 1e-4 && (gu - u).abs() < 1e-3,
                            "offset {footprint_offset} i {i} k {k}: {gc} {c} {gu} {u}"
                        );
                        seen_unknown |= u == MAX_ENTROPY && c == CostParams::default().unknown_cost;
                        seen_end_higher |= c > m.sample(t, p.x, p.y).0 + 1e-3;
                    }
                }
            }
            assert!(seen_unknown, "fast candidates leave a peer's raster");
            // The ramp rises along rows and columns: with an offset some end point costs more.
            assert_eq!(seen_end_higher, footprint_offset > 0.0);
        }
    }

    #[test]
    fn the_footprint_cost_sees_a_car_ahead_and_still_ignores_the_next_lane() {
        let grid = BevGrid::default();
        // The ego at the origin heading +x, 4.5 m long: a car 0.5 m beyond its front bumper,
        // and a car beside it in the next lane, 3.5 m between centres.
        let cost_of = |other: Pose2, footprint_offset: f32| {
            let mut labels = vec![0u8; T_FUTURE * grid.cells()];
            for frame in labels.chunks_exact_mut(grid.cells()) {
                grid.fill_box(&other, 4.5, 1.8, Class::Allo as u8, frame);
            }
            let params = CostParams {
                footprint_offset,
                ..Default::default()
            };
            let forecast = Forecast::from_labels(grid, &labels).unwrap();
            let m = Maps::build(
                &forecast,
                params,
                Occupancy::AlloOnly,
                &mut DistanceTransform::new(),
            )
            .unwrap();
            m.sample_waypoint(0, &Pose2::default()).0
        };
        let (ahead, beside) = (Pose2::new(5.0, 0.0, 0.0), Pose2::new(0.0, 3.5, 0.0));
        assert_eq!(
            cost_of(ahead, 0.0),
            0.0,
            "the centre is 2.75 m from its rear"
        );
        assert!(
            cost_of(ahead, 1.5) > 0.5,
            "the front point is 1.25 m from it"
        );
        assert_eq!(cost_of(beside, 0.0), 0.0);
        assert_eq!(cost_of(beside, 1.5), 0.0);
    }

    #[test]
    fn maps_from_planes_answer_exactly_as_the_originals() {
        let grid = BevGrid::default();
        let cells = grid.cells();
        // In the peer's frame: a vehicle where the querying ego is, and another one.
        let ego_in_peer = Pose2::new(6.0, 2.0, 0.3);
        let mut labels = vec![mate_wire::Class::Null as u8; T_FUTURE * cells];
        for frame in labels.chunks_exact_mut(cells) {
            let allo = mate_wire::Class::Allo as u8;
            grid.fill_box(&ego_in_peer, 4.5, 1.8, allo, frame);
            grid.fill_box(&Pose2::new(-8.0, -5.0, 1.0), 4.5, 1.8, allo, frame);
        }
        let forecast = Forecast::from_labels(grid, &labels).unwrap();
        let mut edt = DistanceTransform::new();
        let params = CostParams::default();
        let m = Maps::build(&forecast, params, Occupancy::EgoAndAllo, &mut edt).unwrap();
        let c = m.cost_map();
        let planes = |m: &Maps| {
            (
                m.cost_map().occupied_planes().to_vec(),
                m.cost_map().cost_planes().to_vec(),
                m.entropy_map().data().to_vec(),
            )
        };
        let (b, cost, u) = planes(&m);
        assert_eq!(
            (b.len(), cost.len(), u.len()),
            (T_FUTURE * cells, T_FUTURE * cells, T_FUTURE * cells)
        );
        let copy = Maps::from_planes(
            grid,
            *c.params(),
            c.occupancy(),
            b.clone(),
            cost.clone(),
            u.clone(),
        )
        .unwrap();
        assert!(copy.cost_map().distance(0).iter().all(|d| d.is_nan()));
        let dict = Dictionary::new(DictionaryParams {
            initial_speed: 8.5,
            limits: Limits::default(),
            substeps: 4,
        })
        .unwrap();
        let peer = Pose2::new(50.0, 20.0, 0.7);
        let ego = peer.compose(&ego_in_peer);
        let (mut responder, mut a, mut z) = (Responder::new(), Reply::new(0, 0), Reply::new(0, 0));
        for exclusion in [SelfExclusion::Off, SelfExclusion::default()] {
            responder.reply(&dict, &ego, &peer, &m, &exclusion, &mut a);
            responder.reply(&dict, &ego, &peer, &copy, &exclusion, &mut z);
            assert_eq!(a, z, "{exclusion:?}");
        }
        // The exclusion did clear the ego's own blob, from the shipped B.
        assert!(
            responder
                .overlay()
                .patch(0)
                .is_some_and(|p| p.cleared() > 0)
        );
        // Wrong shapes and values are refused.
        let bad = |b: Vec<u8>, c: Vec<f32>, u: Vec<f32>| {
            Maps::from_planes(grid, params, Occupancy::EgoAndAllo, b, c, u).is_err()
        };
        assert!(bad(b[1..].to_vec(), cost.clone(), u.clone()));
        assert!(bad(b.clone(), cost[1..].to_vec(), u.clone()));
        assert!(bad(b.clone(), cost.clone(), u[1..].to_vec()));
        let mut four = b.clone();
        four[5] = 4;
        assert!(bad(four, cost.clone(), u.clone()));
        let mut nan = u.clone();
        nan[9] = f32::NAN;
        assert!(bad(b.clone(), cost.clone(), nan));
        let mut inf = cost.clone();
        inf[3] = f32::INFINITY;
        assert!(bad(b, inf, u));
    }

    #[test]
    fn reply_checks_shape_and_finiteness() {
        assert!(Reply::from_parts(2, 3, vec![0.0; 6], vec![0.0; 6]).is_ok());
        assert!(matches!(
            Reply::from_parts(2, 3, vec![0.0; 5], vec![0.0; 6]),
            Err(Error::ReplyShape { .. })
        ));
        let mut u = vec![0.0; 6];
        u[4] = f32::NAN;
        assert!(matches!(
            Reply::from_parts(2, 3, vec![0.0; 6], u),
            Err(Error::ReplyNotFinite { index: 4, .. })
        ));
    }
}
