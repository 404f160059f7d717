//! One closed-loop episode, stepped from Python.

use crate::evaluation::PyEngine;
use crate::planner::planner_named;
use crate::{runtime_error, value_error};
use mate_eval::drive::{DriveRules, Driver};
use mate_eval::stepper::Stepper;
use mate_exchange::choice::RouteRule;
use mate_sim::drive::Others;
use numpy::ndarray::{Array2, Array3};
use numpy::{IntoPyArray, PyArray2};
use pyo3::prelude::*;

/// One closed-loop episode, stepped a frame at a time (`mate_eval::stepper`).
#[pyclass(name = "Drive", module = "mate._mate", unsendable)]
pub(crate) struct PyDrive {
    pub(crate) inner: Stepper,
}

pub(crate) fn driver_named(name: &str) -> PyResult<Driver> {
    Driver::named(name).ok_or_else(|| {
        value_error(format!(
            "unknown driver `{name}` (one of {})",
            Driver::ALL.map(|d| d.name()).join(", ")
        ))
    })
}

#[pymethods]
impl PyDrive {
    /// Episode `seed` with `n_com` communicating vehicles; the others `others`
    /// ("non-reactive", "reactive" or "reserving"), every driver's near ties taken toward
    /// its route unless `route` is False. Without `forecast`, no vehicle forecasts: there are
    /// no input tensors, and only keep-speed and the oracle can choose.
    #[new]
    #[pyo3(signature = (engine, seed, n_com, others = "reactive", route = true, forecast = true))]
    fn new(
        engine: &PyEngine,
        seed: u64,
        n_com: usize,
        others: &str,
        route: bool,
        forecast: bool,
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
        let inner = Stepper::new(engine.inner.clone(), seed, n_com, rules, forecast)
            .map_err(value_error)?;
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

    /// Every driver's view at once, by `drivers` order, in arrays: `plans` bool [D], `speed`
    /// float32 [D], `route` float32 [D, 5] (zeros without a route), `input` float32
    /// [D, 2·T⁻, S, S] (zeros where the driver did not forecast; None where none did) and
    /// `forecast` bool [D], whether it did. One copy of the inputs for all drivers: what the
    /// environment reads.
    fn observe_all<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
        let drivers = self.inner.drivers();
        let size = self.inner.grid().size;
        let channels = 2 * self.inner.t_past();
        let per = channels * size * size;
        let views = drivers
            .iter()
            .map(|&agent| {
                self.inner
                    .view(agent)
                    .ok_or_else(|| runtime_error(format!("driver {agent} has no view")))
            })
            .collect::<PyResult<Vec<_>>>()?;
        let any_input = views.iter().any(|v| v.input.is_some());
        // Without a forecast this frame the zeros are not built (a fifth of a frame's time at
        // 30 drivers without the forecaster).
        let mut input = vec![0f32; if any_input { drivers.len() * per } else { 0 }];
        let (mut plans, mut forecast) = (Vec::new(), Vec::new());
        let (mut speed, mut route) = (Vec::new(), vec![0f32; drivers.len() * 5]);
        for (i, v) in views.iter().enumerate() {
            plans.push(v.plans);
            speed.push(v.speed as f32);
            if let Some(r) = v.route {
                let values = [r.start[0], r.start[1], r.goal[0], r.goal[1], r.speed];
                for (o, x) in route[i * 5..(i + 1) * 5].iter_mut().zip(values) {
                    *o = x as f32;
                }
            }
            forecast.push(v.input.is_some());
            if let Some(x) = v.input {
                input[i * per..(i + 1) * per].copy_from_slice(x);
            }
        }
        let n = drivers.len();
        let d = pyo3::types::PyDict::new(py);
        d.set_item("plans", numpy::PyArray1::from_vec(py, plans))?;
        d.set_item("forecast", numpy::PyArray1::from_vec(py, forecast))?;
        d.set_item("speed", numpy::PyArray1::from_vec(py, speed))?;
        let route = Array2::from_shape_vec((n, 5), route).map_err(runtime_error)?;
        d.set_item("route", route.into_pyarray(py))?;
        if any_input {
            let input = numpy::ndarray::Array4::from_shape_vec((n, channels, size, size), input)
                .map_err(runtime_error)?;
            d.set_item("input", input.into_pyarray(py))?;
        } else {
            d.set_item("input", py.None())?;
        }
        Ok(d)
    }

    /// What driver `agent` knows now: a dict with `plans` (whether it chooses a candidate this
    /// frame), `speed` (odometry, m/s), `route` [start x, start y, goal x, goal y, cruise
    /// speed], `candidates` (its dictionary's size), `waypoints` (a reply's per candidate),
    /// `dictionary` (its id), `input` (the forecaster's input [2·T⁻, S, S], or None where it
    /// did not forecast), `hits` (this frame's lidar raster [S, S], uint8 0 or 1), `scan`
    /// (its lidar ranges per beam, m, float32), `visible` (the agents its lidar returned
    /// from) and `segmentation` (the BEV segmentation from the truth in its frame [S, S],
    /// uint8: 0 null, 1 ego, 2 allo; what a forecast of this frame is scored against).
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
        d.set_item("waypoints", v.dictionary.waypoints_per_candidate())?;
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
        let size = self.inner.grid().size;
        let hits = Array2::from_shape_vec((size, size), v.hits.to_vec()).map_err(runtime_error)?;
        d.set_item("hits", hits.into_pyarray(py))?;
        d.set_item("scan", numpy::PyArray1::from_slice(py, v.scan))?;
        d.set_item("visible", v.visible.to_vec())?;
        let seg =
            Array2::from_shape_vec((size, size), v.segmentation.to_vec()).map_err(runtime_error)?;
        d.set_item("segmentation", seg.into_pyarray(py))?;
        Ok(d)
    }

    /// What `driver` (a planner's name, or "oracle") would choose now: {agent: candidate}
    /// for every driver that plans this frame.
    fn choices(&mut self, driver: &str) -> PyResult<std::collections::BTreeMap<usize, usize>> {
        let driver = driver_named(driver)?;
        let chosen = self.inner.choices(driver).map_err(value_error)?;
        Ok(chosen.into_iter().map(|(a, _, c)| (a, c)).collect())
    }

    /// Drives the rest of the episode with `driver`'s choices without returning to Python
    /// (the Rust loop the environment's rate is compared with); returns the frames stepped.
    fn drive_to_end(&mut self, py: Python<'_>, driver: &str) -> PyResult<usize> {
        let driver = driver_named(driver)?;
        let inner = &mut self.inner;
        py.detach(|| inner.drive_to_end(driver))
            .map_err(value_error)
    }

    /// The communicating vehicles' agent ids, by slot (the drivers and any static
    /// contributors).
    #[getter]
    fn communicating(&self) -> Vec<usize> {
        self.inner.communicating().to_vec()
    }

    /// The replies each driver that plans this frame receives when it plans with `planner`:
    /// {agent: {"from": [contributor ids, its own first], "costs": [n, K, W], "entropies":
    /// [n, K, W]}}, what `planner` fuses (through the link and the reply encoding).
    #[pyo3(signature = (planner = "mate"))]
    fn replies<'py>(
        &mut self,
        py: Python<'py>,
        planner: &str,
    ) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
        let planner = planner_named(planner)?;
        let all = self.inner.replies(planner).map_err(value_error)?;
        let out = pyo3::types::PyDict::new(py);
        for (agent, contributions) in all {
            let (k, w) = contributions
                .first()
                .map_or((0, 0), |(_, r)| (r.candidates(), r.waypoints()));
            let n = contributions.len();
            let mut costs = Vec::with_capacity(n * k * w);
            let mut entropies = Vec::with_capacity(n * k * w);
            for (_, r) in &contributions {
                costs.extend_from_slice(r.cost());
                entropies.extend_from_slice(r.entropy());
            }
            let d = pyo3::types::PyDict::new(py);
            d.set_item(
                "from",
                contributions.iter().map(|(a, _)| *a).collect::<Vec<_>>(),
            )?;
            let c = Array3::from_shape_vec((n, k, w), costs).map_err(runtime_error)?;
            let u = Array3::from_shape_vec((n, k, w), entropies).map_err(runtime_error)?;
            d.set_item("costs", c.into_pyarray(py))?;
            d.set_item("entropies", u.into_pyarray(py))?;
            out.set_item(agent, d)?;
        }
        Ok(out)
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
