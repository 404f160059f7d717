//! The oracle: the planning pipeline fed with ground-truth future occupancy instead of a
//! forecast, the upper bound beside every table. The labels are u8 [T⁺][S][S] class rasters
//! (0 null, 1 ego, 2 allo) in the grid of the ego's pose at planning time, as the simulator
//! renders them: every vehicle for the full oracle, only those in the ego's lidar for the
//! visible-only oracle.
//!
//! The one-hot forecast goes through the same B, D, C and sampling as a forecast, with
//! [`Occupancy::AlloOnly`]: the ego's true future is never an obstacle to itself. Its entropy is
//! 0 on the raster, so both fusion rules rank by the summed cost (unknown waypoints off the
//! raster still count, as for any contributor).

use crate::costmap::{CostParams, Occupancy};
use crate::dictionary::Dictionary;
use crate::distance::DistanceTransform;
use crate::error::Error;
use crate::forecast::Forecast;
use crate::fusion::{FusionRule, Plan, plan};
use crate::sampling::{Maps, Reply, sample_reply};
use mate_wire::{BevGrid, Pose2};

/// The oracle's maps for one planning instance.
pub fn oracle_maps(grid: BevGrid, labels: &[u8], params: CostParams) -> Result<Maps, Error> {
    let forecast = Forecast::from_labels(grid, labels)?;
    Maps::build(
        &forecast,
        params,
        Occupancy::AlloOnly,
        &mut DistanceTransform::new(),
    )
}

/// The oracle's ranking of `dict`'s candidates for one planning instance.
pub fn oracle_plan(
    dict: &Dictionary,
    grid: BevGrid,
    labels: &[u8],
    params: CostParams,
    rule: FusionRule,
) -> Result<Plan, Error> {
    let maps = oracle_maps(grid, labels, params)?;
    let mut reply = Reply::new(dict.candidates(), dict.waypoints_per_candidate());
    let origin = Pose2::default();
    sample_reply(dict, &origin, &origin, &maps, &mut reply);
    plan(rule, rule.default_epsilon(), 0.0, &[reply])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dictionary::{DictionaryParams, Limits};
    use mate_wire::Class;
    use mate_wire::defaults::{FRAME_DT, T_FUTURE};

    #[test]
    fn oracle_avoids_a_true_crosser_and_ignores_the_ego_label() {
        let grid = BevGrid::default();
        let dict = Dictionary::new(DictionaryParams {
            initial_speed: 8.5,
            limits: Limits::default(),
            substeps: 4,
        })
        .unwrap();
        // The ego keeps 8.5 m/s (its own label), a crosser passes 14 m ahead at 1.5 s.
        let cells = grid.cells();
        let mut labels = vec![Class::Null as u8; T_FUTURE * cells];
        for t in 0..T_FUTURE {
            let tau = (t + 1) as f64 * FRAME_DT;
            let frame = &mut labels[t * cells..(t + 1) * cells];
            grid.fill_box(
                &Pose2::new(8.5 * tau, 0.0, 0.0),
                4.5,
                1.8,
                Class::Ego as u8,
                frame,
            );
            grid.fill_box(
                &Pose2::new(12.75, 8.0 * (1.5 - tau), -std::f64::consts::FRAC_PI_2),
                4.5,
                1.8,
                Class::Allo as u8,
                frame,
            );
        }
        for rule in FusionRule::ALL {
            let p = oracle_plan(&dict, grid, &labels, CostParams::default(), rule).unwrap();
            let keep = p.ranking.iter().position(|&i| i == 0).unwrap();
            assert!(
                keep > 40,
                "{rule}: keep speed meets the crosser, ranked {keep}"
            );
            let best = dict.maneuver(p.best().unwrap());
            assert!(best.accel < 0.0, "{rule}: best is {best:?}");
        }
        labels[5] = 9;
        assert!(
            oracle_plan(
                &dict,
                grid,
                &labels,
                CostParams::default(),
                FusionRule::SumCostOverEntropy
            )
            .is_err()
        );
    }
}
