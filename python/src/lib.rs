//! `mate._mate`: the workspace's own code behind the `mate` Python package (python/README.md).
//! Each class wraps one Rust type and converts at the boundary only: arrays go out as numpy
//! arrays, errors as Python exceptions carrying the Rust message (which names the file and the
//! field), outcomes as JSON that the Python side parses.

mod drive;
mod evaluation;
mod forecaster;
mod planner;
mod scenario;
mod suite;

use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;

/// A Rust error as Python's ValueError, with its whole chain of causes.
pub(crate) fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// Two arrays of one kind, e.g. costs and entropies.
pub(crate) type ArrayPair<'py, A> = (Bound<'py, A>, Bound<'py, A>);

/// A Rust error that is the binding's own, not the caller's, as RuntimeError.
pub(crate) fn runtime_error(e: impl std::fmt::Display) -> PyErr {
    PyRuntimeError::new_err(e.to_string())
}

#[pymodule]
fn _mate(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<scenario::PyScenario>()?;
    m.add_class::<forecaster::PyForecaster>()?;
    m.add_class::<evaluation::PyEngine>()?;
    m.add_class::<drive::PyDrive>()?;
    m.add_class::<planner::PyDictionary>()?;
    m.add_class::<planner::PyMaps>()?;
    m.add_function(wrap_pyfunction!(scenario::ground_truth, m)?)?;
    m.add_function(wrap_pyfunction!(scenario::export_samples, m)?)?;
    m.add_function(wrap_pyfunction!(planner::fuse, m)?)?;
    m.add_function(wrap_pyfunction!(evaluation::plan_episode, m)?)?;
    m.add_function(wrap_pyfunction!(suite::evaluate_suite, m)?)?;
    m.add_function(wrap_pyfunction!(suite::drive_suite, m)?)?;
    m.add_function(wrap_pyfunction!(suite::summarize_json, m)?)?;
    Ok(())
}
