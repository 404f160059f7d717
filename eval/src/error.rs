//! What can go wrong in an evaluation, and where: the file, family or seed a failure is about
//! comes first in its message, the cause after it (as the other libraries of the workspace
//! write theirs, so a `{:#}` chain does not repeat it).

use crate::reference::ReferenceError;
use std::path::{Path, PathBuf};

pub type Result<T, E = EvalError> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// Reading, writing, creating or removing a file or directory.
    #[error("{doing} {}: {error}", path.display())]
    File {
        doing: &'static str,
        path: PathBuf,
        error: std::io::Error,
    },
    /// A store, cache entry or recording whose contents are not what the evaluation writes.
    #[error("{}: {what}", path.display())]
    Contents { path: PathBuf, what: String },
    /// A cache entry that does not decode; the episode is run again instead.
    #[error("{}: not a readable cache entry: {what}", path.display())]
    CacheEntry { path: PathBuf, what: String },
    /// Options or a scenario the evaluation cannot run with.
    #[error("{0}")]
    Unsupported(String),
    /// Drawing a plot.
    #[error("{0}")]
    Plot(String),
    /// Stopped on request by a comparison that keeps nothing of an unfinished run.
    #[error("stopped on request")]
    Stopped,
    #[error(transparent)]
    Interrupted(#[from] crate::Interrupted),
    /// A failure within one family, episode or seed: where, then what.
    #[error("{place}: {error}")]
    At {
        place: String,
        error: Box<EvalError>,
    },
    #[error(transparent)]
    Scenario(#[from] mate_scenario::ScenarioError),
    #[error(transparent)]
    Generate(#[from] mate_sim::GenerateError),
    #[error(transparent)]
    Score(#[from] mate_sim::scoring::ScoreError),
    #[error(transparent)]
    Export(#[from] mate_sim::export::ExportError),
    #[error(transparent)]
    Planner(#[from] mate_planner::Error),
    #[error(transparent)]
    Forecaster(#[from] mate_agent::ForecasterError),
    #[error(transparent)]
    Vehicle(#[from] mate_agent::vehicle::VehicleError),
    #[error(transparent)]
    Reference(#[from] ReferenceError),
    #[error(transparent)]
    Reply(#[from] mate_wire::message::DecodeError),
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    /// Logging to a Rerun recording.
    #[cfg(feature = "record")]
    #[error(transparent)]
    Rerun(#[from] rerun::RecordingStreamError),
}

impl EvalError {
    /// The interruption this error is or wraps, if it is one.
    pub fn interrupted(&self) -> Option<&crate::Interrupted> {
        match self {
            Self::Interrupted(i) => Some(i),
            Self::At { error, .. } => error.interrupted(),
            _ => None,
        }
    }
}

/// Names the file an I/O error is about.
pub(crate) trait OnFile<T> {
    fn on_file(self, doing: &'static str, path: &Path) -> Result<T>;
}

impl<T> OnFile<T> for std::io::Result<T> {
    fn on_file(self, doing: &'static str, path: &Path) -> Result<T> {
        self.map_err(|error| EvalError::File {
            doing,
            path: path.to_owned(),
            error,
        })
    }
}

/// Names the family, episode or seed a failure happened in.
pub(crate) trait At<T> {
    fn at(self, place: impl FnOnce() -> String) -> Result<T>;
}

impl<T, E: Into<EvalError>> At<T> for std::result::Result<T, E> {
    fn at(self, place: impl FnOnce() -> String) -> Result<T> {
        self.map_err(|e| EvalError::At {
            place: place(),
            error: Box::new(e.into()),
        })
    }
}
