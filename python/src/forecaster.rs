//! The ONNX forecaster, run by tract as the agent runs it.

use crate::scenario::PyScenario;
use crate::{runtime_error, value_error};
use mate_agent::forecaster::{ForecastShape, Forecaster};
use numpy::{IntoPyArray, PyArray5, PyReadonlyArray4};
use pyo3::prelude::*;
use std::path::PathBuf;

/// An ONNX occupancy forecaster run by tract, as the agent runs it.
#[pyclass(name = "Forecaster", module = "mate._mate", frozen)]
pub(crate) struct PyForecaster {
    pub(crate) inner: Forecaster,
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
