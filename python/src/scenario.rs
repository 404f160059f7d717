//! Scenarios, their ground truth and training samples.

use crate::{ArrayPair, runtime_error, value_error};
use mate_scenario::Scenario;
use numpy::ndarray::Array3;
use numpy::{IntoPyArray, PyArray4};
use pyo3::prelude::*;
use std::path::PathBuf;

/// A scenario family: a YAML file with `--set`-style overrides, validated.
#[pyclass(name = "Scenario", module = "mate._mate", frozen)]
pub(crate) struct PyScenario {
    pub(crate) inner: Scenario,
}

#[pymethods]
impl PyScenario {
    /// Loads `path` and applies `overrides` ("KEY=VALUE", as `--set` takes them). A bad file
    /// or field raises ValueError naming the file and the field.
    #[staticmethod]
    #[pyo3(signature = (path, overrides = Vec::new()))]
    fn load(path: PathBuf, overrides: Vec<String>) -> PyResult<Self> {
        let sets = overrides
            .iter()
            .map(|s| {
                s.parse()
                    .map_err(|e: String| value_error(format!("override `{s}`: {e}")))
            })
            .collect::<PyResult<Vec<_>>>()?;
        let inner = mate_cli::load_with(&path, &sets).map_err(value_error)?;
        Ok(Self { inner })
    }

    #[getter]
    fn name(&self) -> &str {
        &self.inner.name
    }

    /// The n_com sweep, ascending.
    #[getter]
    fn n_com(&self) -> Vec<usize> {
        let mut n = self.inner.communication.n_com.clone();
        n.sort_unstable();
        n
    }

    /// The held-out suite's seeds (what `coordinator eval` runs by default).
    #[getter]
    fn suite_seeds(&self) -> Vec<u64> {
        self.inner.suite.seeds()
    }

    #[getter]
    fn t_past(&self) -> usize {
        self.inner.timing.t_past
    }

    #[getter]
    fn t_future(&self) -> usize {
        self.inner.timing.t_future
    }

    /// Seconds between frames.
    #[getter]
    fn frame_dt(&self) -> f64 {
        self.inner.timing.frame_dt
    }

    /// S: the BEV raster's cells per side.
    #[getter]
    fn grid_size(&self) -> usize {
        self.inner.sensors.raster.grid().size
    }

    /// Metres per cell.
    #[getter]
    fn cell_size(&self) -> f64 {
        self.inner.sensors.raster.grid().resolution
    }

    /// The scenario as JSON, defaults filled in.
    fn to_json(&self) -> PyResult<String> {
        serde_json::to_string(&self.inner).map_err(runtime_error)
    }

    fn __repr__(&self) -> String {
        format!("Scenario({:?})", self.inner.name)
    }
}

/// The ground truth of episode `seed`, as a dict: `poses` [agents, steps, 3] (x, y, yaw of
/// every agent at every simulation step), `lengths` and `widths` (m), `steps_per_frame`.
#[pyfunction]
pub(crate) fn ground_truth<'py>(
    py: Python<'py>,
    scenario: &PyScenario,
    seed: u64,
) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
    let gt = mate_sim::GroundTruth::generate(&scenario.inner, seed).map_err(value_error)?;
    let steps = gt.agents.iter().map(|a| a.poses.len()).max().unwrap_or(0);
    let mut poses = Array3::<f64>::zeros((gt.agents.len(), steps, 3));
    for (i, a) in gt.agents.iter().enumerate() {
        for (s, p) in a.poses.iter().enumerate() {
            poses[[i, s, 0]] = p.x;
            poses[[i, s, 1]] = p.y;
            poses[[i, s, 2]] = p.theta;
        }
    }
    let d = pyo3::types::PyDict::new(py);
    d.set_item("poses", poses.into_pyarray(py))?;
    d.set_item(
        "lengths",
        gt.agents.iter().map(|a| a.length).collect::<Vec<_>>(),
    )?;
    d.set_item(
        "widths",
        gt.agents.iter().map(|a| a.width).collect::<Vec<_>>(),
    )?;
    d.set_item("steps_per_frame", scenario.inner.timing.frame_steps())?;
    Ok(d)
}

/// Training samples of `episodes` episodes of `scenario` from seed `seed`, exactly as
/// `sim-server export` writes them (`mate_sim::export::scenario_samples`, the same options):
/// (X uint8 [N, C, S, S], Y uint8 [N, T⁺, S, S]), with C = 2·T⁻ (+ T⁺ with `prior`).
#[pyfunction]
#[pyo3(signature = (scenario, episodes, seed, *, stride = 1, max_per_episode = None, include_arrived = false, include_static = false, prior = false))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn export_samples<'py>(
    py: Python<'py>,
    scenario: &PyScenario,
    episodes: usize,
    seed: u64,
    stride: usize,
    max_per_episode: Option<usize>,
    include_arrived: bool,
    include_static: bool,
    prior: bool,
) -> PyResult<ArrayPair<'py, PyArray4<u8>>> {
    if stride == 0 {
        return Err(value_error("stride: expected at least 1"));
    }
    let opts = mate_sim::export::ExportOptions {
        episodes,
        seed,
        stride,
        max_per_episode,
        include_arrived,
        include_static,
        prior,
        ..Default::default()
    };
    let sc = &scenario.inner;
    let (mut x, mut y, mut n) = (Vec::new(), Vec::new(), 0usize);
    py.detach(|| {
        mate_sim::export::scenario_samples(
            sc,
            &opts,
            &|| false,
            &mut |xs, ys, _| {
                x.extend_from_slice(xs);
                y.extend_from_slice(ys);
                n += 1;
                Ok(())
            },
            &mut |_, _| {},
        )
    })
    .map_err(value_error)?;
    let s = sc.sensors.raster.grid().size;
    let channels = x.len() / (n.max(1) * s * s);
    let x =
        numpy::ndarray::Array4::from_shape_vec((n, channels, s, s), x).map_err(runtime_error)?;
    let y = numpy::ndarray::Array4::from_shape_vec((n, sc.timing.t_future, s, s), y)
        .map_err(runtime_error)?;
    Ok((x.into_pyarray(py), y.into_pyarray(py)))
}
