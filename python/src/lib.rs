//! `mate._mate`: the workspace's own code behind the `mate` Python package (python/README.md).
//! Each class wraps one Rust type and converts at the boundary only: arrays go out as numpy
//! arrays, errors as Python exceptions carrying the Rust message (which names the file and the
//! field), outcomes as JSON that the Python side parses.

use mate_agent::forecaster::{ForecastShape, Forecaster};
use mate_agent::forecasters::ForecasterKind;
use mate_eval::drive::{DriveRules, Driver};
use mate_eval::stepper::Stepper;
use mate_exchange::choice::RouteRule;
use mate_scenario::Scenario;
use mate_sim::drive::Others;
use numpy::ndarray::{Array2, Array3};
use numpy::{IntoPyArray, PyArray2, PyArray5, PyReadonlyArray4};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use std::path::PathBuf;
use std::sync::Arc;

/// A Rust error as Python's ValueError, with its whole chain of causes.
fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

fn runtime_error(e: impl std::fmt::Display) -> PyErr {
    PyRuntimeError::new_err(e.to_string())
}

/// A scenario family: a YAML file with `--set`-style overrides, validated.
#[pyclass(name = "Scenario", module = "mate._mate", frozen)]
struct PyScenario {
    inner: Scenario,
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
fn ground_truth<'py>(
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

/// An ONNX occupancy forecaster run by tract, as the agent runs it.
#[pyclass(name = "Forecaster", module = "mate._mate", frozen)]
struct PyForecaster {
    inner: Forecaster,
}

#[pymethods]
impl PyForecaster {
    /// The model at `path` for `scenario`'s raster and timing, `batch` samples per run.
    #[new]
    #[pyo3(signature = (path, scenario, batch = 1))]
    fn new(path: PathBuf, scenario: &PyScenario, batch: usize) -> PyResult<Self> {
        let inner = Forecaster::load_batched(&path, ForecastShape::of(&scenario.inner), batch)
            .map_err(value_error)?;
        Ok(Self { inner })
    }

    #[getter]
    fn batch(&self) -> usize {
        self.inner.batch()
    }

    /// Class probabilities [B, T⁺, 3 (null, ego, allo), S, S] of inputs [B, 2·T⁻, S, S]
    /// (the History tensors, `Drive.observe(...)["input"]`).
    fn predict<'py>(
        &self,
        py: Python<'py>,
        inputs: PyReadonlyArray4<'py, f32>,
    ) -> PyResult<Bound<'py, PyArray5<f32>>> {
        let input = inputs.as_slice().map_err(value_error)?;
        let forecasts = py
            .detach(|| self.inner.predict_batch(input))
            .map_err(value_error)?;
        let s = self.inner.grid().size;
        let t = self.inner.t_future();
        let mut data = Vec::with_capacity(forecasts.len() * t * 3 * s * s);
        for f in &forecasts {
            data.extend_from_slice(f.data());
        }
        let array = numpy::ndarray::Array::from_shape_vec((forecasts.len(), t, 3, s, s), data)
            .map_err(runtime_error)?;
        Ok(array.into_pyarray(py))
    }
}

/// The planner set-up of a family: its scenario, forecaster and dictionaries, shared by the
/// episodes driven with it.
#[pyclass(name = "Engine", module = "mate._mate", frozen)]
struct PyEngine {
    inner: Arc<mate_eval::Engine>,
}

#[pymethods]
impl PyEngine {
    /// `forecaster`: "network" (the ONNX model at `model`), "kinematic" or "combined", as
    /// `coordinator eval --forecaster` takes it; the planner and the oracle are the
    /// evaluation's defaults.
    #[new]
    #[pyo3(signature = (scenario, model = PathBuf::from("models/forecaster.onnx"), forecaster = "network"))]
    fn new(scenario: &PyScenario, model: PathBuf, forecaster: &str) -> PyResult<Self> {
        let kind: ForecasterKind = clap::ValueEnum::from_str(forecaster, false)
            .map_err(|e| value_error(format!("forecaster `{forecaster}`: {e}")))?;
        let inner = mate_eval::scenario_engine(
            &scenario.inner,
            kind,
            &model,
            mate_planner::PlannerConfig::default(),
            mate_sim::scoring::ORACLE_COST,
        )
        .map_err(value_error)?;
        Ok(Self {
            inner: Arc::new(inner),
        })
    }

    /// The planners a driver can be: every planner's name, and "oracle".
    #[staticmethod]
    fn drivers() -> Vec<&'static str> {
        Driver::ALL.iter().map(|d| d.name()).collect()
    }
}

/// One closed-loop episode, stepped a frame at a time (`mate_eval::stepper`).
#[pyclass(name = "Drive", module = "mate._mate", unsendable)]
struct PyDrive {
    inner: Stepper,
}

fn driver_named(name: &str) -> PyResult<Driver> {
    Driver::named(name).ok_or_else(|| {
        value_error(format!(
            "unknown driver `{name}` (one of {})",
            PyEngine::drivers().join(", ")
        ))
    })
}

#[pymethods]
impl PyDrive {
    /// Episode `seed` with `n_com` communicating vehicles; the others `others`
    /// ("non-reactive", "reactive" or "reserving"), every driver's near ties taken toward
    /// its route unless `route` is False.
    #[new]
    #[pyo3(signature = (engine, seed, n_com, others = "reactive", route = true))]
    fn new(
        engine: &PyEngine,
        seed: u64,
        n_com: usize,
        others: &str,
        route: bool,
    ) -> PyResult<Self> {
        let others: Others = others.parse().map_err(value_error)?;
        let rules = DriveRules {
            others,
            route: if route {
                RouteRule::Prefer
            } else {
                RouteRule::Off
            },
        };
        let inner = Stepper::new(engine.inner.clone(), seed, n_com, rules).map_err(value_error)?;
        Ok(Self { inner })
    }

    #[getter]
    fn frame(&self) -> usize {
        self.inner.frame()
    }

    #[getter]
    fn frames(&self) -> usize {
        self.inner.frames()
    }

    #[getter]
    fn finished(&self) -> bool {
        self.inner.finished()
    }

    /// The drivers' agent ids, ascending.
    #[getter]
    fn drivers(&self) -> Vec<usize> {
        self.inner.drivers().to_vec()
    }

    /// What driver `agent` knows now: a dict with `plans` (whether it chooses a candidate this
    /// frame), `speed` (odometry, m/s), `route` [start x, start y, goal x, goal y, cruise
    /// speed], `candidates` (its dictionary's size), `dictionary` (its id) and `input` (the
    /// forecaster's input [2·T⁻, S, S], or None where it did not forecast).
    fn observe<'py>(
        &self,
        py: Python<'py>,
        agent: usize,
    ) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
        let v = self
            .inner
            .view(agent)
            .ok_or_else(|| value_error(format!("agent {agent} is not a driver")))?;
        let d = pyo3::types::PyDict::new(py);
        d.set_item("plans", v.plans)?;
        d.set_item("speed", v.speed)?;
        d.set_item(
            "route",
            v.route
                .map(|r| vec![r.start[0], r.start[1], r.goal[0], r.goal[1], r.speed]),
        )?;
        d.set_item("candidates", v.dictionary.candidates())?;
        d.set_item("dictionary", v.dictionary.id().0)?;
        let input = match v.input {
            Some(input) => {
                let size = self.inner.grid().size;
                let channels = input.len() / (size * size);
                let a = Array3::from_shape_vec((channels, size, size), input.to_vec())
                    .map_err(runtime_error)?;
                Some(a.into_pyarray(py))
            }
            None => None,
        };
        d.set_item("input", input)?;
        Ok(d)
    }

    /// What `driver` (a planner's name, or "oracle") would choose now: {agent: candidate}
    /// for every driver that plans this frame.
    fn choices(&mut self, driver: &str) -> PyResult<std::collections::BTreeMap<usize, usize>> {
        let driver = driver_named(driver)?;
        let chosen = self.inner.choices(driver).map_err(value_error)?;
        Ok(chosen.into_iter().map(|(a, _, c)| (a, c)).collect())
    }

    /// Executes {agent: candidate} for the drivers that plan this frame (others' picks are
    /// ignored) and moves to the next frame.
    fn step(&mut self, picks: std::collections::BTreeMap<usize, usize>) -> PyResult<()> {
        let picks: Vec<(usize, usize)> = picks.into_iter().collect();
        self.inner.step(&picks).map_err(value_error)
    }

    /// Every driver's outcome so far, in driver order, as JSON (`mate_sim::drive::Outcome`,
    /// with its driving score as `score`).
    fn outcomes_json(&self) -> PyResult<String> {
        let rows: Vec<serde_json::Value> = self
            .inner
            .outcomes()
            .iter()
            .map(|o| {
                let mut v = serde_json::to_value(o)?;
                v["score"] = serde_json::json!(o.score());
                Ok(v)
            })
            .collect::<Result<_, serde_json::Error>>()
            .map_err(runtime_error)?;
        serde_json::to_string(&rows).map_err(runtime_error)
    }

    /// Every agent's pose now [agents, 3] (x, y, yaw), the drivers' as driven.
    fn poses<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let gt = self.inner.truth();
        let k = self.inner.frame().min(gt.frames().saturating_sub(1));
        let mut a = Array2::<f64>::zeros((gt.agents.len(), 3));
        for i in 0..gt.agents.len() {
            let p = gt.pose_at_frame(i, k);
            a[[i, 0]] = p.x;
            a[[i, 1]] = p.y;
            a[[i, 2]] = p.theta;
        }
        a.into_pyarray(py)
    }
}

#[pymodule]
fn _mate(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyScenario>()?;
    m.add_class::<PyForecaster>()?;
    m.add_class::<PyEngine>()?;
    m.add_class::<PyDrive>()?;
    m.add_function(wrap_pyfunction!(ground_truth, m)?)?;
    Ok(())
}
