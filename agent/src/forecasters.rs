//! The forecasters an agent can plan with (`--forecaster`): the ONNX network, the kinematic
//! roll-out of its own lidar tracks ([`crate::kinematic`]), or the two combined. All three read
//! the same input tensor and give occupancy in the same {null, ego, allo} format, so that the
//! planner, the exchange and the evaluation run unchanged on each.

pub use crate::forecaster::ForecastShape;
use crate::forecaster::{Forecaster, ForecasterError};
use crate::kinematic::Kinematic;
use crate::vehicle::ForecastModel;
use mate_planner::Forecast;
use mate_wire::Class;
use std::path::Path;
use std::sync::Arc;

/// Which forecaster plans.
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    clap::ValueEnum,
    serde::Serialize,
    serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum ForecasterKind {
    /// The ONNX network (`--model`), run with tract.
    #[default]
    Network,
    /// No network: the objects of the vehicle's own lidar history, tracked and rolled out at
    /// their estimated velocity (track/src/kinematic.rs).
    Kinematic,
    /// The network's own future for the vehicle itself, and for everything else the union of
    /// the two: a cell is free only if both forecasters say so.
    Combined,
}

impl ForecasterKind {
    /// The name on the command line.
    pub fn flag(self) -> &'static str {
        match self {
            Self::Network => "network",
            Self::Kinematic => "kinematic",
            Self::Combined => "combined",
        }
    }

    /// Whether it runs the network, so that `--model` must be a usable file.
    pub fn uses_network(self) -> bool {
        self != Self::Kinematic
    }
}

/// `kind` for inputs of `shape`, with the network at `model` where it needs one.
pub fn open(
    kind: ForecasterKind,
    model: &Path,
    shape: ForecastShape,
) -> Result<Arc<dyn ForecastModel>, ForecasterError> {
    let network = || Forecaster::load(model, shape);
    let kinematic = || Kinematic::new(shape.grid, shape.t_past, shape.frame_dt);
    Ok(match kind {
        ForecasterKind::Network => Arc::new(network()?),
        ForecasterKind::Kinematic => Arc::new(kinematic()),
        ForecasterKind::Combined => Arc::new(Combined {
            network: network()?,
            kinematic: kinematic(),
        }),
    })
}

impl ForecastModel for Kinematic {
    fn predict(&self, input: &[f32]) -> Result<Forecast, ForecasterError> {
        Kinematic::predict(self, input).map_err(|e| match e {
            mate_track::KinematicError::InputSize { got, expected } => {
                ForecasterError::InputSize { got, expected }
            }
            e => ForecasterError::Run(e.to_string()),
        })
    }
}

/// [`ForecasterKind::Combined`].
pub struct Combined {
    network: Forecaster,
    kinematic: Kinematic,
}

impl ForecastModel for Combined {
    fn predict(&self, input: &[f32]) -> Result<Forecast, ForecasterError> {
        let net = self.network.predict(input)?;
        let kin = ForecastModel::predict(&self.kinematic, input)?;
        combine(&net, &kin)
    }
}

/// Per frame and cell: ego from `network`; allo the probability that either forecast has
/// another agent there, 1 − (1 − a)(1 − b), capped so that the three classes still sum to one.
pub fn combine(network: &Forecast, kinematic: &Forecast) -> Result<Forecast, ForecasterError> {
    let grid = *network.grid();
    let mut data = Vec::with_capacity(network.data().len());
    for t in 0..network.frames() {
        let ego = network.plane(t, Class::Ego);
        let allo = network
            .plane(t, Class::Allo)
            .iter()
            .zip(kinematic.plane(t, Class::Allo))
            .zip(ego)
            .map(|((a, b), e)| (1.0 - (1.0 - a) * (1.0 - b)).min(1.0 - e))
            .collect::<Vec<f32>>();
        let null = ego.iter().zip(&allo).map(|(e, a)| (1.0 - e - a).max(0.0));
        // [T⁺][3][S][S], in Class order: null, ego, allo.
        data.extend(null);
        data.extend_from_slice(ego);
        data.extend(allo);
    }
    Forecast::new(grid, data).map_err(|e| ForecasterError::Run(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use mate_wire::BevGrid;

    fn grid() -> BevGrid {
        BevGrid {
            size: 4,
            ..BevGrid::default()
        }
    }

    /// A forecast whose every frame has, per cell, these (null, ego, allo).
    fn uniform(cells: &[(f32, f32, f32)]) -> Forecast {
        let g = grid();
        assert_eq!(cells.len(), g.cells());
        let mut data = Vec::new();
        for _ in 0..mate_wire::defaults::T_FUTURE {
            data.extend(cells.iter().map(|c| c.0));
            data.extend(cells.iter().map(|c| c.1));
            data.extend(cells.iter().map(|c| c.2));
        }
        Forecast::new(g, data).unwrap()
    }

    #[test]
    fn the_union_keeps_the_networks_ego_and_either_forecasts_others() {
        let n = grid().cells();
        let mut net = vec![(1.0, 0.0, 0.0); n];
        let mut kin = vec![(1.0, 0.0, 0.0); n];
        net[0] = (0.5, 0.0, 0.5); // the network alone sees someone
        kin[1] = (0.2, 0.0, 0.8); // the tracks alone
        (net[2], kin[2]) = ((0.5, 0.0, 0.5), (0.5, 0.0, 0.5)); // both, half sure
        (net[3], kin[3]) = ((0.1, 0.9, 0.0), (0.0, 0.0, 1.0)); // the ego, and a track on it
        kin[4] = (0.0, 1.0, 0.0); // the roll-out's own ego is ignored
        let c = combine(&uniform(&net), &uniform(&kin)).unwrap();
        for t in 0..c.frames() {
            let (null, ego, allo) = (
                c.plane(t, Class::Null),
                c.plane(t, Class::Ego),
                c.plane(t, Class::Allo),
            );
            let near = |x: f32, y: f32| (x - y).abs() < 1e-6;
            assert!(near(allo[0], 0.5) && near(allo[1], 0.8) && near(allo[2], 0.75));
            assert!(near(ego[3], 0.9) && near(allo[3], 0.1) && near(null[3], 0.0));
            assert!(near(ego[4], 0.0) && near(null[4], 1.0));
            for k in 0..n {
                assert!(near(null[k] + ego[k] + allo[k], 1.0), "cell {k}");
            }
        }
    }
}
