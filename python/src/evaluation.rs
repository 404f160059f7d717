//! A family's evaluation engine and its open-loop episodes.

use crate::planner::{PyDictionary, fusion_dict, planner_named};
use crate::scenario::PyScenario;
use crate::{runtime_error, value_error};
use mate_agent::forecasters::ForecasterKind;
use mate_eval::drive::Driver;
use mate_sim::segmentation::future_segmentation;
use numpy::IntoPyArray;
use numpy::PyUntypedArrayMethods;
use numpy::ndarray::Array3;
use pyo3::prelude::*;
use std::path::PathBuf;
use std::sync::Arc;

/// The planner set-up of a family: its scenario, forecaster and dictionaries, shared by the
/// episodes driven with it.
#[pyclass(name = "Engine", module = "mate._mate", frozen)]
pub(crate) struct PyEngine {
    pub(crate) inner: Arc<mate_eval::Engine>,
}

#[pymethods]
impl PyEngine {
    /// `forecaster`: "network" (the ONNX model at `model`), "kinematic" or "combined", as
    /// `coordinator eval --forecaster` takes it; `reply_encoding` as `--reply-encoding` ("f32",
    /// "q6+zstd", …; the evaluation's default without). The rest of the planner and the oracle
    /// are the evaluation's defaults.
    #[new]
    #[pyo3(signature = (scenario, model = PathBuf::from("models/forecaster.onnx"), forecaster = "network", reply_encoding = None))]
    fn new(
        scenario: &PyScenario,
        model: PathBuf,
        forecaster: &str,
        reply_encoding: Option<&str>,
    ) -> PyResult<Self> {
        let kind: ForecasterKind = clap::ValueEnum::from_str(forecaster, false)
            .map_err(|e| value_error(format!("forecaster `{forecaster}`: {e}")))?;
        let mut planner = mate_planner::PlannerConfig::default();
        if let Some(e) = reply_encoding {
            planner.reply_encoding = e
                .parse()
                .map_err(|m| value_error(format!("reply_encoding `{e}`: {m}")))?;
        }
        let inner = mate_eval::scenario_engine(
            &scenario.inner,
            kind,
            &model,
            planner,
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

    /// The open-loop evaluation's planners and ablations, in its tables' order.
    #[staticmethod]
    fn planners() -> Vec<&'static str> {
        mate_eval::Planner::ALL.iter().map(|p| p.name()).collect()
    }

    /// How `planner` fuses and ranks: {rule, epsilon, tolerance, gate, floor}, what
    /// `mate.fuse` takes.
    fn fusion<'py>(
        &self,
        py: Python<'py>,
        planner: &str,
    ) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
        fusion_dict(py, &planner_named(planner)?.fusion(self.inner.config()))
    }

    /// The oracle's ranking of `dictionary`'s candidates, best first, against `labels`: the
    /// true future uint8 [T⁺, S, S] of everything around the ego (0 null, 1 ego, 2 allo, in its
    /// frame: `plan_episode`'s `labels`, `export_samples`' Y). The tables' oracle, with its
    /// cost and rule.
    fn oracle(
        &self,
        dictionary: &PyDictionary,
        labels: numpy::PyReadonlyArray3<'_, u8>,
    ) -> PyResult<Vec<usize>> {
        let grid = self.inner.config().grid;
        let expected = [self.inner.scenario.timing.t_future, grid.size, grid.size];
        if labels.shape() != expected {
            return Err(value_error(format!(
                "labels: expected shape {expected:?}, got {:?}",
                labels.shape()
            )));
        }
        let labels = labels.as_slice().map_err(value_error)?;
        let plan = self
            .inner
            .oracle_plan(dictionary.get(), labels)
            .map_err(value_error)?;
        Ok(plan.ranking)
    }
}

/// One scored open-loop instance, gathered while the episode runs.
struct PlannedInstance {
    frame: usize,
    vehicle: usize,
    dictionary: u64,
    labels: Vec<u8>,
    oracle_collides: bool,
    visible_oracle_collides: bool,
    shape: [usize; 3],
    costs: Vec<f32>,
    entropies: Vec<f32>,
    collides: Vec<bool>,
    top1: Vec<(&'static str, Option<usize>)>,
}

/// Open-loop episode `seed` as `coordinator eval` scores it, at `n_com` (the largest by
/// default): per planning instance a dict with `frame`, `vehicle`, the replies `planner` fuses
/// as the ego received them (`costs`, `entropies` [contributors, K, W], the ego's own first;
/// through the reply encoding and the pose widening), `collides` [K] (each
/// candidate against the truth), `top1` (every planner's choice; None for keep speed's
/// nothing fused), the ego's `dictionary`, `labels` (the true future [T⁺, S, S]) and whether
/// the oracle's top-1 collides (`oracle_collides`; `visible_oracle_collides` for the oracle
/// of what the ego's lidar sees). Fusing the replies with `Engine.fusion(planner)` gives its
/// `top1`; `Engine.oracle(dictionary, labels)` the oracle's ranking.
#[pyfunction]
#[pyo3(signature = (engine, seed, n_com = None, planner = "mate"))]
pub(crate) fn plan_episode<'py>(
    py: Python<'py>,
    engine: &PyEngine,
    seed: u64,
    n_com: Option<usize>,
    planner: &str,
) -> PyResult<Vec<Bound<'py, pyo3::types::PyDict>>> {
    let planner = planner_named(planner)?;
    let e = &engine.inner;
    let n_com = n_com.unwrap_or_else(|| e.sweep.last().copied().unwrap_or(0));
    let at = e.sweep.iter().position(|&n| n == n_com).ok_or_else(|| {
        value_error(format!(
            "n_com {n_com} is not in the scenario's sweep {:?}",
            e.sweep
        ))
    })?;
    let mut gathered = Vec::new();
    py.detach(|| {
        e.run(seed, &mut |i: &mate_eval::engine::Instance<'_>| {
            if let Some(Some(fused)) = i.fused.get(at) {
                let replies = i.received.contributions(planner, fused.heard);
                let (k, w) = replies
                    .first()
                    .map_or((0, 0), |r| (r.reply.candidates(), r.reply.waypoints()));
                let mut costs = Vec::with_capacity(replies.len() * k * w);
                let mut entropies = Vec::with_capacity(replies.len() * k * w);
                for r in &replies {
                    costs.extend_from_slice(r.reply.cost());
                    entropies.extend_from_slice(r.reply.entropy());
                }
                gathered.push(PlannedInstance {
                    frame: i.frame,
                    vehicle: i.vehicle,
                    dictionary: i.dict.id().0,
                    labels: future_segmentation(i.episode.gt(), i.vehicle, i.frame),
                    oracle_collides: i.truth.oracle,
                    visible_oracle_collides: i.truth.visible_oracle,
                    shape: [replies.len(), k, w],
                    costs,
                    entropies,
                    collides: i.truth.collides.clone(),
                    top1: fused
                        .plans
                        .iter()
                        .map(|(p, plan)| (p.name(), plan.as_ref().and_then(|p| p.best())))
                        .collect(),
                });
            }
            std::ops::ControlFlow::Continue(())
        })
    })
    .map_err(value_error)?;
    let set =
        Arc::new(mate_planner::DictionarySet::new(Default::default()).map_err(runtime_error)?);
    let (t, s) = (e.scenario.timing.t_future, e.config().grid.size);
    gathered
        .into_iter()
        .map(|g| {
            let d = pyo3::types::PyDict::new(py);
            d.set_item("frame", g.frame)?;
            d.set_item("vehicle", g.vehicle)?;
            let dictionary = PyDictionary::of_id(&set, g.dictionary).ok_or_else(|| {
                runtime_error(format!("dictionary {} is not the set's", g.dictionary))
            })?;
            d.set_item("dictionary", Py::new(py, dictionary)?)?;
            let labels = Array3::from_shape_vec((t, s, s), g.labels).map_err(runtime_error)?;
            d.set_item("labels", labels.into_pyarray(py))?;
            d.set_item("oracle_collides", g.oracle_collides)?;
            d.set_item("visible_oracle_collides", g.visible_oracle_collides)?;
            let c = Array3::from_shape_vec(g.shape, g.costs).map_err(runtime_error)?;
            let u = Array3::from_shape_vec(g.shape, g.entropies).map_err(runtime_error)?;
            d.set_item("costs", c.into_pyarray(py))?;
            d.set_item("entropies", u.into_pyarray(py))?;
            d.set_item("collides", g.collides)?;
            let top1 = pyo3::types::PyDict::new(py);
            for (name, best) in g.top1 {
                top1.set_item(name, best)?;
            }
            d.set_item("top1", top1)?;
            Ok(d)
        })
        .collect()
}
