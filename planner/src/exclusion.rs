//! Self-exclusion. A peer's forecast shows the querying ego too (as "allo"), right where the
//! ego's keep-speed candidates go; sampled as is, it penalises the ego for its own predicted
//! occupancy and pushes it off its own path. [`SelfExclusion::Footprint`] removes it:
//!
//! - On the peer, per query and frame t (τ = t · 0.5 s): the ego is extrapolated at constant
//!   velocity from the pose in the query, at the speed its dictionary id implies (the bin
//!   centre), straight ahead. Cells of B^t that hold another vehicle ([`OTHER`] only) and whose
//!   centres lie in the ego's footprint grown by `margin` on every side and by
//!   `along_growth · τ` more front and back (speed-bin and forecast error grow with τ) are
//!   cleared, and the cost is recomputed. The peer's own predicted footprint (its ego class,
//!   [`crate::costmap::SELF`]) is never cleared: it cannot be the querying ego, and clearing it
//!   told an ego following the peer that the peer's place was free.
//! - On the ego itself, its own map uses [`Occupancy::AlloOnly`]: its forecast already splits
//!   off the ego class, so nothing needs guessing.
//!
//! Why clear B rather than mask the sampled costs: the ego's blob also raises the cost of every
//! cell within d_safe of it, which only a new distance field removes; and clearing cells leaves
//! every other obstacle's cost exact. The price is that a real vehicle inside the grown box
//! (one driving bumper to bumper with the ego, or close beside it) is cleared too; `margin`
//! and `along_growth` trade that against leftovers of the ego's own blob, which the rank
//! tolerance absorbs ([`crate::fusion`]). The box's sizes were tuned on tuning seeds, with the
//! margin capped by the collision-course test (docs/experiments.md).
//!
//! Cost: exact without a whole-grid SDF per query. cost(D) is 0 beyond d_safe, so clearing a
//! box changes the cost only within d_safe of it, and those cells only depend on obstacles
//! within d_safe of them: per frame, with R the cleared cells, an EDT of the window
//! "bbox(R) + 2·⌈d_safe/res⌉ + 1 cells" gives the exact new cost of the inner window
//! "bbox(R) + ⌈d_safe/res⌉ + 1 cells" (an overlay; only its rows get the EDT's row pass);
//! waypoints whose 2 × 2 interpolation block lies in it read the overlay. Frames whose box holds
//! no other vehicle's cell cost nothing. Entropy is left as is.

use crate::costmap::{CostMap, OTHER, Occupancy};
use crate::distance::{DistanceTransform, Seeds};
use crate::error::Error;
use crate::sampling::Corner;
use mate_wire::Pose2;
use mate_wire::defaults::{FRAME_DT, T_FUTURE};
use serde::{Deserialize, Serialize};
use std::str::FromStr;

/// How a peer keeps the querying ego out of the ego's costs.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "method", rename_all = "kebab-case", deny_unknown_fields)]
pub enum SelfExclusion {
    /// Eq. 2 as written: the ego's own predicted occupancy counts against it, in peers' maps
    /// and in its own.
    Off,
    /// Clear the constant-velocity footprint box (module docs).
    Footprint(FootprintExclusion),
}

impl Default for SelfExclusion {
    fn default() -> Self {
        Self::Footprint(FootprintExclusion::default())
    }
}

impl SelfExclusion {
    /// The occupancy the ego's own map must be built with.
    pub fn own_occupancy(&self) -> Occupancy {
        match self {
            Self::Off => Occupancy::EgoAndAllo,
            Self::Footprint(_) => Occupancy::AlloOnly,
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            Self::Off => "off",
            Self::Footprint(_) => "footprint",
        }
    }

    pub fn validate(&self) -> Result<(), Error> {
        match self {
            Self::Off => Ok(()),
            Self::Footprint(f) => f.validate(),
        }
    }
}

/// "off" or "footprint" (with the default footprint parameters).
impl FromStr for SelfExclusion {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self, Error> {
        match s {
            "off" => Ok(Self::Off),
            "footprint" => Ok(Self::Footprint(FootprintExclusion::default())),
            other => Err(Error::UnknownSelfExclusion(other.to_string())),
        }
    }
}

/// The box a peer clears, in metres and metres per second.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FootprintExclusion {
    /// Length of the querying vehicle (default: a car, 4.5 m).
    pub length: f64,
    /// Width of the querying vehicle (default 1.8 m).
    pub width: f64,
    /// Growth on every side, m (default 1.0: a peer's learned blob of the ego is wider than
    /// the car). Wider boxes also clear a vehicle crossing the ego's path: from 1.2 m the
    /// fusion test `a_peers_reply_moves_the_ego_off_a_collision_course` fails, because what
    /// is left of the crosser lies beyond d_safe of the path.
    pub margin: f64,
    /// Further growth front and back per second of look-ahead, m/s (default 4.0: the speed
    /// bin's ±0.5 m/s, speed changes within the horizon, and the learned blob's spread along
    /// the path, which grows with τ). At +2.5 s the box is 26.5 m long, so a car in the ego's
    /// lane within about 13 m of where the ego would be is cleared from a peer's answer too;
    /// the ego's own map still holds it when the ego sees it.
    pub along_growth: f64,
}

impl Default for FootprintExclusion {
    fn default() -> Self {
        Self {
            length: 4.5,
            width: 1.8,
            // Tuned on tuning seeds (docs/experiments.md), the margin capped by the
            // collision-course test (field docs).
            margin: 1.0,
            along_growth: 4.0,
        }
    }
}

impl FootprintExclusion {
    pub fn validate(&self) -> Result<(), Error> {
        let ok = self.length > 0.0
            && self.width > 0.0
            && self.margin >= 0.0
            && self.along_growth >= 0.0
            && [self.length, self.width, self.margin, self.along_growth]
                .iter()
                .all(|v| v.is_finite());
        if ok {
            Ok(())
        } else {
            Err(Error::InvalidExclusion(format!(
                "need length, width > 0 and margin, along_growth ≥ 0: {self:?}"
            )))
        }
    }

    /// The cleared box of frame `t` (0-based) for an ego at `ego_in_peer` driving at `speed`:
    /// centre pose in the peer's frame, half-length, half-width.
    pub fn region(&self, ego_in_peer: &Pose2, speed: f64, t: usize) -> (Pose2, f64, f64) {
        let tau = (t + 1) as f64 * FRAME_DT;
        let centre = ego_in_peer.compose(&Pose2::new(speed * tau, 0.0, 0.0));
        let hl = self.length / 2.0 + self.margin + self.along_growth * tau;
        let hw = self.width / 2.0 + self.margin;
        (centre, hl, hw)
    }
}

/// One frame's recomputed cost window.
#[derive(Clone, Debug, Default)]
pub struct Patch {
    active: bool,
    r0: usize,
    c0: usize,
    rows: usize,
    cols: usize,
    cleared: usize,
    cost: Vec<f32>,
}

impl Patch {
    /// Whether this frame's box held occupied cells (and so the patch overrides the cost).
    pub fn is_active(&self) -> bool {
        self.active
    }

    /// Occupied cells the box cleared.
    pub fn cleared(&self) -> usize {
        self.cleared
    }

    /// (first row, first column, rows, columns) of the window in the grid.
    pub fn window(&self) -> (usize, usize, usize, usize) {
        (self.r0, self.c0, self.rows, self.cols)
    }
}

/// The per-query cost overlays of all T⁺ frames, with their scratch buffers.
#[derive(Clone, Debug, Default)]
pub struct Overlay {
    patches: Vec<Patch>,
    mask: Vec<u8>,
    squared: Vec<f32>,
}

impl Overlay {
    pub fn patch(&self, t: usize) -> Option<&Patch> {
        self.patches.get(t).filter(|p| p.active)
    }

    /// The overlay cost at a waypoint of frame `t`, if its interpolation block lies in the window.
    #[inline(always)]
    pub(crate) fn sample(&self, t: usize, corner: &Corner) -> Option<f32> {
        let p = self.patches.get(t)?;
        let inside = p.active
            && corner.r >= p.r0
            && corner.r + 1 < p.r0 + p.rows
            && corner.c >= p.c0
            && corner.c + 1 < p.c0 + p.cols;
        inside.then(|| corner.bilinear_at(&p.cost, p.cols, p.r0, p.c0))
    }

    /// Recomputes the overlays for an ego at `ego_in_peer` (R_e^a) driving at `speed` m/s.
    pub fn compute(
        &mut self,
        costmap: &CostMap,
        ego_in_peer: &Pose2,
        speed: f64,
        fx: &FootprintExclusion,
        edt: &mut DistanceTransform,
    ) {
        let grid = *costmap.grid();
        let (size, res) = (grid.size, grid.resolution);
        let params = *costmap.params();
        let reach = (params.safe_distance as f64 / res).ceil() as usize;
        self.patches.resize_with(T_FUTURE, Patch::default);
        for t in 0..T_FUTURE {
            let patch = &mut self.patches[t];
            patch.active = false;
            patch.cleared = 0;
            let occupied = costmap.occupied(t);
            let (centre, hl, hw) = fx.region(ego_in_peer, speed, t);
            let (s, c) = centre.theta.sin_cos();
            let inside = |r: usize, col: usize| {
                let (x, y) = grid.cell_center(r, col);
                let (dx, dy) = (x - centre.x, y - centre.y);
                (c * dx + s * dy).abs() <= hl && (-s * dx + c * dy).abs() <= hw
            };
            // Bounding box of the box in cells, one cell generous; the exact test is `inside`.
            let ext_r = (c.abs() * hl + s.abs() * hw) / res;
            let ext_c = (s.abs() * hl + c.abs() * hw) / res;
            let (u, v) = grid.continuous_index(centre.x, centre.y);
            let span = |mid: f64, ext: f64| -> Option<(usize, usize)> {
                let (lo, hi) = ((mid - ext).floor() - 1.0, (mid + ext).ceil() + 1.0);
                let top = (size - 1) as f64;
                (hi >= 0.0 && lo <= top && lo.is_finite() && hi.is_finite())
                    .then(|| (lo.max(0.0) as usize, hi.min(top) as usize))
            };
            let (Some((br0, br1)), Some((bc0, bc1))) = (span(u, ext_r), span(v, ext_c)) else {
                continue;
            };
            // R: the occupied cells inside the box, and their bounding box.
            let (mut rr0, mut rr1, mut rc0, mut rc1) = (usize::MAX, 0, usize::MAX, 0);
            for r in br0..=br1 {
                for col in bc0..=bc1 {
                    if occupied[r * size + col] == OTHER && inside(r, col) {
                        (rr0, rr1, rc0, rc1) = (rr0.min(r), rr1.max(r), rc0.min(col), rc1.max(col));
                        patch.cleared += 1;
                    }
                }
            }
            if patch.cleared == 0 {
                continue;
            }
            // Output window: bbox(R) + reach + 1; input window: output + reach.
            let grow =
                |lo: usize, hi: usize, by: usize| (lo.saturating_sub(by), (hi + by).min(size - 1));
            let (or0, or1) = grow(rr0, rr1, reach + 1);
            let (oc0, oc1) = grow(rc0, rc1, reach + 1);
            let (ir0, ir1) = grow(or0, or1, reach);
            let (ic0, ic1) = grow(oc0, oc1, reach);
            let (ih, iw) = (ir1 - ir0 + 1, ic1 - ic0 + 1);
            self.mask.resize(ih * iw, 0);
            for r in ir0..=ir1 {
                let src = &occupied[r * size + ic0..=r * size + ic1];
                self.mask[(r - ir0) * iw..(r - ir0 + 1) * iw].copy_from_slice(src);
            }
            for r in rr0..=rr1 {
                for col in rc0..=rc1 {
                    let m = &mut self.mask[(r - ir0) * iw + (col - ic0)];
                    if *m == OTHER && inside(r, col) {
                        *m = 0;
                    }
                }
            }
            self.squared.resize(ih * iw, 0.0);
            edt.squared_rows(
                ih,
                iw,
                &self.mask,
                Seeds::Nonzero,
                or0 - ir0..or1 - ir0 + 1,
                &mut self.squared,
            );
            let (oh, ow) = (or1 - or0 + 1, oc1 - oc0 + 1);
            patch.cost.resize(oh * ow, 0.0);
            let resf = res as f32;
            for r in 0..oh {
                let src = &self.squared[(r + or0 - ir0) * iw + (oc0 - ic0)..][..ow];
                for (o, &d2) in patch.cost[r * ow..(r + 1) * ow].iter_mut().zip(src) {
                    // Occupied cells have d2 = 0 → D = 0 → cost 1, as inside the full SDF.
                    *o = params.cost_of_distance(d2.sqrt() * resf);
                }
            }
            (patch.r0, patch.c0, patch.rows, patch.cols) = (or0, oc0, oh, ow);
            patch.active = true;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::costmap::CostParams;
    use crate::dictionary::{Dictionary, DictionaryParams, Limits};
    use crate::forecast::Forecast;
    use crate::sampling::{Maps, Reply, Responder, relative_transform, sample_reply};
    use mate_wire::BevGrid;
    use mate_wire::defaults::{CLASSES, WAYPOINTS};

    type Boxes = Vec<(Pose2, f64, f64)>;

    fn dictionary(initial_speed: f64) -> Dictionary {
        Dictionary::new(DictionaryParams {
            initial_speed,
            limits: Limits::default(),
            substeps: 4,
        })
        .unwrap()
    }

    /// A forecast with `allo` boxes per frame (centre pose in the grid's frame, length, width).
    fn forecast_with(grid: BevGrid, boxes: impl Fn(usize) -> Boxes) -> Forecast {
        forecast_of(grid, boxes, |_| Vec::new())
    }

    /// A forecast with `allo` boxes and boxes of the map's own vehicle (`ego` class, which wins
    /// where both overlap) per frame.
    fn forecast_of(
        grid: BevGrid,
        allo: impl Fn(usize) -> Boxes,
        own: impl Fn(usize) -> Boxes,
    ) -> Forecast {
        let cells = grid.cells();
        let mut data = vec![0f32; T_FUTURE * CLASSES * cells];
        for t in 0..T_FUTURE {
            let mut mask = vec![0u8; cells];
            for (p, l, w) in allo(t) {
                grid.fill_box(&p, l, w, 1, &mut mask);
            }
            for (p, l, w) in own(t) {
                grid.fill_box(&p, l, w, 2, &mut mask);
            }
            for i in 0..cells {
                let (ego, allo) = match mask[i] {
                    1 => (0.01, 0.9),
                    2 => (0.9, 0.01),
                    _ => (0.01, 0.02),
                };
                data[(t * CLASSES) * cells + i] = 1.0 - ego - allo;
                data[(t * CLASSES + 1) * cells + i] = ego;
                data[(t * CLASSES + 2) * cells + i] = allo;
            }
        }
        Forecast::new(grid, data).unwrap()
    }

    #[test]
    fn overlay_equals_a_full_recomputation_without_the_box() {
        let grid = BevGrid::default();
        let fx = FootprintExclusion::default();
        let mut edt = DistanceTransform::new();
        let mut responder = Responder::new();
        // (ego speed, ego pose, peer pose): the ego ahead, beside, near the raster's edge, and
        // leaving it.
        let cases = [
            (
                6.5,
                Pose2::new(50.0, 20.0, 0.3),
                Pose2::new(58.0, 14.0, 1.9),
            ),
            (12.5, Pose2::new(0.0, 0.0, 0.0), Pose2::new(-3.0, 4.0, -0.4)),
            (3.5, Pose2::new(10.0, -5.0, 2.5), Pose2::new(-8.0, 9.0, 0.1)),
            (18.5, Pose2::new(0.0, 0.0, 1.0), Pose2::new(-6.0, -8.0, 0.9)),
        ];
        for (v, ego, peer) in cases {
            let dict = dictionary(v);
            let rel = relative_transform(&ego, &peer);
            // The peer sees the ego driving on (as allo), a crosser near its path, a parked truck.
            let f = forecast_with(grid, |t| {
                let tau = (t + 1) as f64 * FRAME_DT;
                vec![
                    (rel.compose(&Pose2::new(v * tau, 0.0, 0.0)), 4.5, 1.8),
                    (
                        rel.compose(&Pose2::new(12.0, 9.0 - 4.0 * tau, -1.5)),
                        4.5,
                        1.8,
                    ),
                    (rel.compose(&Pose2::new(v * tau + 3.0, 2.4, 0.1)), 4.5, 1.8),
                    (Pose2::new(-6.0, 3.0, 0.2), 8.0, 2.5),
                ]
            });
            let maps =
                Maps::build(&f, CostParams::default(), Occupancy::EgoAndAllo, &mut edt).unwrap();
            let mut got = Reply::new(0, 0);
            responder.reply(
                &dict,
                &ego,
                &peer,
                &maps,
                &SelfExclusion::Footprint(fx),
                &mut got,
            );
            assert!(
                responder
                    .overlay()
                    .patch(0)
                    .is_some_and(|p| p.cleared() > 0)
            );

            // Reference: clear the same boxes from B and rebuild D and C over the whole grid.
            let mut reference = maps.clone();
            for t in 0..T_FUTURE {
                let (centre, hl, hw) = fx.region(&rel, v, t);
                let mut b = maps.cost_map().occupied(t).to_vec();
                let mut boxmask = vec![0u8; grid.cells()];
                grid.fill_box(&centre, 2.0 * hl, 2.0 * hw, 1, &mut boxmask);
                for (o, m) in b.iter_mut().zip(&boxmask) {
                    if *o == crate::costmap::OTHER && *m != 0 {
                        *o = 0;
                    }
                }
                let mut d = vec![0f32; grid.cells()];
                edt.signed(grid.size, grid.size, &b, grid.resolution as f32, &mut d);
                let costs = reference.cost_map_mut().cost_mut(t);
                for (c, d) in costs.iter_mut().zip(&d) {
                    *c = CostParams::default().cost_of_distance(*d);
                }
            }
            let mut want = Reply::new(0, 0);
            sample_reply(&dict, &ego, &peer, &reference, &mut want);
            for (i, (a, b)) in got.cost().iter().zip(want.cost()).enumerate() {
                assert!(
                    (a - b).abs() < 1e-6,
                    "v {v} waypoint {i}: overlay {a}, full recomputation {b}"
                );
            }
            assert_eq!(got.entropy(), want.entropy());
        }
    }

    #[test]
    fn exclusion_removes_the_ego_from_its_keep_speed_candidate_only() {
        let grid = BevGrid::default();
        let dict = dictionary(5.5);
        let ego = Pose2::new(0.0, 0.0, 0.0);
        let peer = Pose2::new(5.0, 12.0, -0.7);
        let rel = relative_transform(&ego, &peer);
        let v = dict.initial_speed();
        let ego_blob = |t: usize| {
            (
                rel.compose(&Pose2::new(v * (t + 1) as f64 * FRAME_DT, 0.0, 0.0)),
                4.5,
                1.8,
            )
        };
        let crosser = (rel.compose(&Pose2::new(30.0, -6.0, 1.57)), 4.5, 1.8);
        let f = forecast_with(grid, |t| vec![ego_blob(t), crosser]);
        let mut edt = DistanceTransform::new();
        let maps = Maps::build(&f, CostParams::default(), Occupancy::EgoAndAllo, &mut edt).unwrap();
        let mut responder = Responder::new();
        let (mut off, mut on) = (Reply::new(0, 0), Reply::new(0, 0));
        responder.reply(&dict, &ego, &peer, &maps, &SelfExclusion::Off, &mut off);
        responder.reply(
            &dict,
            &ego,
            &peer,
            &maps,
            &SelfExclusion::default(),
            &mut on,
        );
        let keep = |r: &Reply| r.cost()[..WAYPOINTS].iter().sum::<f32>();
        assert!(
            keep(&off) > 10.0,
            "without exclusion the ego collides with itself: {}",
            keep(&off)
        );
        assert_eq!(keep(&on), 0.0);
        // The crosser still costs what it did wherever the ego's box is far from it.
        let total = |r: &Reply| r.cost().iter().sum::<f32>();
        assert!(total(&on) > 0.0 && total(&on) < total(&off));
        assert_eq!(SelfExclusion::Off.own_occupancy(), Occupancy::EgoAndAllo);
        assert_eq!(
            SelfExclusion::default().own_occupancy(),
            Occupancy::AlloOnly
        );
    }

    #[test]
    fn a_peer_never_clears_its_own_footprint() {
        // The ego drives at the peer, which stands 7 m ahead in its lane: the grown box around
        // the ego's extrapolated path covers the peer, whose own forecast holds it as `ego`.
        let grid = BevGrid::default();
        let dict = dictionary(5.5);
        let ego = Pose2::new(0.0, 0.0, 0.0);
        let peer = Pose2::new(7.0, 0.0, 0.0);
        let rel = relative_transform(&ego, &peer);
        let v = dict.initial_speed();
        let ego_blob = |t: usize| {
            let tau = (t + 1) as f64 * FRAME_DT;
            vec![(rel.compose(&Pose2::new(v * tau, 0.0, 0.0)), 4.5, 1.8)]
        };
        let itself = |_| vec![(Pose2::new(0.0, 0.0, 0.0), 4.5, 1.8)];
        let mut edt = DistanceTransform::new();
        let mut responder = Responder::new();
        let mut reply_to = |f: &Forecast| {
            let maps = Maps::build(f, CostParams::default(), Occupancy::EgoAndAllo, &mut edt);
            let mut r = Reply::new(0, 0);
            let exclusion = SelfExclusion::default();
            responder.reply(&dict, &ego, &peer, &maps.unwrap(), &exclusion, &mut r);
            r
        };
        let with_blob = reply_to(&forecast_of(grid, ego_blob, itself));
        let peer_only = reply_to(&forecast_of(grid, |_| Vec::new(), itself));
        // The ego's blob is cleared, the peer is not: as if the peer had only seen itself.
        for (i, (a, b)) in with_blob.cost().iter().zip(peer_only.cost()).enumerate() {
            assert!((a - b).abs() < 1e-6, "waypoint {i}: {a} against {b}");
        }
        let keep = with_blob.cost()[..WAYPOINTS].iter().sum::<f32>();
        assert!(keep > 5.0, "keep speed runs into the peer: {keep}");
    }

    #[test]
    fn exclusion_config_reads_from_json_and_rejects_typos() {
        let on: SelfExclusion =
            serde_json::from_str(r#"{"method": "footprint", "margin": 0.8}"#).unwrap();
        assert_eq!(
            on,
            SelfExclusion::Footprint(FootprintExclusion {
                margin: 0.8,
                ..Default::default()
            })
        );
        let off: SelfExclusion = serde_json::from_str(r#"{"method": "off"}"#).unwrap();
        assert_eq!(off, SelfExclusion::Off);
        assert!(
            serde_json::from_str::<SelfExclusion>(r#"{"method": "footprint", "margn": 1.0}"#)
                .is_err()
        );
        let cost: CostParams = serde_json::from_str(r#"{"theta": 0.4}"#).unwrap();
        assert_eq!(
            cost,
            CostParams {
                theta: 0.4,
                ..Default::default()
            }
        );
        assert!(serde_json::from_str::<CostParams>(r#"{"thetta": 0.4}"#).is_err());
        let rule: crate::fusion::FusionRule =
            serde_json::from_str(r#""entropy-weighted-mean""#).unwrap();
        assert_eq!(rule, crate::fusion::FusionRule::EntropyWeightedMean);
    }

    #[test]
    fn exclusion_parses_and_validates() {
        assert_eq!("off".parse::<SelfExclusion>().unwrap(), SelfExclusion::Off);
        assert_eq!(
            "footprint".parse::<SelfExclusion>().unwrap().name(),
            "footprint"
        );
        assert!("nope".parse::<SelfExclusion>().is_err());
        let bad = SelfExclusion::Footprint(FootprintExclusion {
            margin: -1.0,
            ..Default::default()
        });
        assert!(bad.validate().is_err());
        let _ = Maps::new(
            BevGrid::default(),
            CostParams::default(),
            Occupancy::AlloOnly,
        )
        .unwrap();
    }
}
