//! The paper's mathematics: dictionaries, maps, sampling, the fusion rules and the rank
//! tolerance.

use crate::scenario::PyScenario;
use crate::{ArrayPair, runtime_error, value_error};
use numpy::ndarray::{Array2, Array3};
use numpy::{IntoPyArray, PyArray2, PyArray3, PyUntypedArrayMethods};
use pyo3::prelude::*;
use std::sync::Arc;

/// The trajectory dictionary of a speed: the candidates a vehicle driving at `speed` m/s plans
/// with, from the set every agent holds.
#[pyclass(name = "Dictionary", module = "mate._mate", frozen)]
pub(crate) struct PyDictionary {
    set: Arc<mate_planner::DictionarySet>,
    bin: usize,
}

impl PyDictionary {
    /// The dictionary `id` of `set`, if it holds one.
    pub(crate) fn of_id(set: &Arc<mate_planner::DictionarySet>, id: u64) -> Option<Self> {
        let bin = set.iter().position(|d| d.id().0 == id)?;
        Some(Self {
            set: set.clone(),
            bin,
        })
    }

    pub(crate) fn get(&self) -> &mate_planner::Dictionary {
        self.set
            .iter()
            .nth(self.bin)
            .expect("the bin is one of the set's")
    }
}

#[pymethods]
impl PyDictionary {
    #[new]
    fn new(speed: f64) -> PyResult<Self> {
        let set = mate_planner::DictionarySet::new(Default::default()).map_err(value_error)?;
        let bin = set.bin_of(speed);
        Ok(Self {
            set: Arc::new(set),
            bin,
        })
    }

    /// Its stable id (what a query names).
    #[getter]
    fn id(&self) -> u64 {
        self.get().id().0
    }

    #[getter]
    fn candidates(&self) -> usize {
        self.get().candidates()
    }

    #[getter]
    fn waypoints(&self) -> usize {
        self.get().waypoints_per_candidate()
    }

    /// The candidates' waypoints [K, W, 3]: x, y (m, ego frame at planning time: +x forward,
    /// +y left) and heading (rad).
    fn poses<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<f64>> {
        let d = self.get();
        let (k, w) = (d.candidates(), d.waypoints_per_candidate());
        let mut a = Array3::<f64>::zeros((k, w, 3));
        for i in 0..k {
            for (j, p) in d.trajectory(i).iter().enumerate() {
                a[[i, j, 0]] = p.pose.x;
                a[[i, j, 1]] = p.pose.y;
                a[[i, j, 2]] = p.pose.theta;
            }
        }
        a.into_pyarray(py)
    }
}

/// A vehicle's cost and entropy maps of one forecast (paper eq. 2 and 3), with the cost
/// parameters of the planner's defaults.
#[pyclass(name = "Maps", module = "mate._mate", frozen)]
pub(crate) struct PyMaps {
    pub(crate) inner: mate_planner::sampling::Maps,
}

#[pymethods]
impl PyMaps {
    /// From class probabilities [T⁺, 3, S, S] (one sample of `Forecaster.predict`) on
    /// `scenario`'s raster. `occupancy`: "ego-and-allo" (what a peer answers from) or
    /// "allo-only" (a vehicle's own map under self-exclusion).
    #[new]
    #[pyo3(signature = (forecast, scenario, occupancy = "ego-and-allo"))]
    fn new(
        forecast: numpy::PyReadonlyArray4<'_, f32>,
        scenario: &PyScenario,
        occupancy: &str,
    ) -> PyResult<Self> {
        let occupancy = match occupancy {
            "ego-and-allo" => mate_planner::Occupancy::EgoAndAllo,
            "allo-only" => mate_planner::Occupancy::AlloOnly,
            other => {
                return Err(value_error(format!(
                    "occupancy `{other}`: expected ego-and-allo or allo-only"
                )));
            }
        };
        let grid = scenario.inner.sensors.raster.grid();
        let data = forecast.as_slice().map_err(value_error)?.to_vec();
        let forecast = mate_planner::Forecast::new(grid, data).map_err(value_error)?;
        let params = mate_planner::PlannerConfig::default().cost;
        let inner = mate_planner::sampling::Maps::build(
            &forecast,
            params,
            occupancy,
            &mut mate_planner::distance::DistanceTransform::new(),
        )
        .map_err(value_error)?;
        Ok(Self { inner })
    }

    /// The cost map C [T⁺, S, S].
    fn cost<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<f32>>> {
        planes(
            py,
            self.inner.cost_map().cost_planes(),
            self.inner.grid().size,
        )
    }

    /// The entropy map U [T⁺, S, S].
    fn entropy<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<f32>>> {
        planes(py, self.inner.entropy_map().data(), self.inner.grid().size)
    }

    /// The reply (C, U), each [K, W], of a vehicle at world pose `peer` (x, y, yaw) with these
    /// maps to an ego at `ego` planning with `dictionary`: eq. 4–5, without self-exclusion.
    /// The same pose twice is the ego's own contribution.
    fn sample<'py>(
        &self,
        py: Python<'py>,
        dictionary: &PyDictionary,
        ego: (f64, f64, f64),
        peer: (f64, f64, f64),
    ) -> PyResult<ArrayPair<'py, PyArray2<f32>>> {
        let d = dictionary.get();
        let mut reply = mate_planner::Reply::new(d.candidates(), d.waypoints_per_candidate());
        mate_planner::sampling::sample_reply(
            d,
            &mate_wire::Pose2::new(ego.0, ego.1, ego.2),
            &mate_wire::Pose2::new(peer.0, peer.1, peer.2),
            &self.inner,
            &mut reply,
        );
        let shape = (d.candidates(), d.waypoints_per_candidate());
        let c = Array2::from_shape_vec(shape, reply.cost().to_vec()).map_err(runtime_error)?;
        let u = Array2::from_shape_vec(shape, reply.entropy().to_vec()).map_err(runtime_error)?;
        Ok((c.into_pyarray(py), u.into_pyarray(py)))
    }
}

/// [T⁺][S][S] values as an array.
fn planes<'py>(py: Python<'py>, data: &[f32], size: usize) -> PyResult<Bound<'py, PyArray3<f32>>> {
    let t = data.len() / (size * size);
    let a = Array3::from_shape_vec((t, size, size), data.to_vec()).map_err(runtime_error)?;
    Ok(a.into_pyarray(py))
}

/// What a planner fuses with: its rule, ε, rank tolerance and robust parameters.
pub(crate) fn fusion_dict<'py>(
    py: Python<'py>,
    spec: &mate_exchange::choice::FusionSpec,
) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
    let d = pyo3::types::PyDict::new(py);
    let rule = serde_json::to_value(spec.rule).map_err(runtime_error)?;
    d.set_item("rule", rule.as_str().unwrap_or_default())?;
    d.set_item("epsilon", spec.epsilon)?;
    d.set_item("tolerance", spec.tolerance)?;
    d.set_item("gate", spec.robust.gate)?;
    d.set_item("floor", spec.robust.floor)?;
    Ok(d)
}

pub(crate) fn planner_named(name: &str) -> PyResult<mate_eval::Planner> {
    mate_eval::Planner::ALL
        .into_iter()
        .find(|p| p.name() == name)
        .ok_or_else(|| {
            let known: Vec<&str> = mate_eval::Planner::ALL.iter().map(|p| p.name()).collect();
            value_error(format!(
                "unknown planner `{name}` (one of {})",
                known.join(", ")
            ))
        })
}

/// Fuses replies as the planner does and ranks the candidates: `costs` and `entropies`
/// [contributors, K, W] (the ego's own first), `rule` one of the fusion rules
/// ("sum-cost-over-entropy", "entropy-weighted-mean", "waypoint-weighted-mean",
/// "robust-waypoint-mean"), `tolerance` the rank tolerance (0: plain argsort). Returns (F [K],
/// the candidates best first).
#[pyfunction]
#[pyo3(signature = (costs, entropies, rule = "waypoint-weighted-mean", epsilon = None, tolerance = 0.0, gate = None, floor = None))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn fuse<'py>(
    py: Python<'py>,
    costs: numpy::PyReadonlyArray3<'py, f32>,
    entropies: numpy::PyReadonlyArray3<'py, f32>,
    rule: &str,
    epsilon: Option<f32>,
    tolerance: f32,
    gate: Option<f32>,
    floor: Option<f32>,
) -> PyResult<(Bound<'py, numpy::PyArray1<f32>>, Vec<usize>)> {
    let rule: mate_planner::FusionRule = serde_json::from_value(serde_json::json!(rule))
        .map_err(|e| value_error(format!("rule `{rule}`: {e}")))?;
    let shape = costs.shape().to_vec();
    if entropies.shape() != shape.as_slice() {
        return Err(value_error(format!(
            "costs {:?} and entropies {:?} differ in shape",
            shape,
            entropies.shape()
        )));
    }
    let (n, k, w) = (shape[0], shape[1], shape[2]);
    let (c, u) = (
        costs.as_slice().map_err(value_error)?,
        entropies.as_slice().map_err(value_error)?,
    );
    let replies = (0..n)
        .map(|i| {
            let at = i * k * w..(i + 1) * k * w;
            mate_planner::Reply::from_parts(k, w, c[at.clone()].to_vec(), u[at].to_vec())
        })
        .collect::<Result<Vec<_>, _>>()
        .map_err(value_error)?;
    let default = mate_planner::fusion::RobustParams::DEFAULT;
    let robust = mate_planner::fusion::RobustParams {
        gate: gate.unwrap_or(default.gate),
        floor: floor.unwrap_or(default.floor),
    };
    let plan = mate_planner::fusion::plan_with(
        rule,
        robust,
        epsilon.unwrap_or(rule.default_epsilon()),
        tolerance,
        &replies,
    )
    .map_err(value_error)?;
    Ok((plan.scores.into_pyarray(py), plan.ranking))
}
