//! Typed errors of scenario loading, running, merging and reporting.

use navtwin_core::CoreError;
use navtwin_lab::LabError;
use std::path::PathBuf;
use thiserror::Error;

/// What can go wrong with a scenario.
#[derive(Debug, Error)]
pub enum ScenarioError {
    /// The navigation core refused a computation.
    #[error("core: {0}")]
    Core(#[from] CoreError),
    /// A file could not be read, written or parsed, a setting is out of range (the lab's
    /// file and setting errors serve the scenario's too), or the lab failed: a device (sim or
    /// live), a procedure, the operator.
    #[error(transparent)]
    Lab(#[from] LabError),
    /// The Rerun recording (`--rrd`, `--viewer`, `--connect`) failed.
    #[error("--rrd: {0}")]
    Viz(#[from] navtwin_viz::VizError),
    /// A priors file (`scenarios/priors.toml`) that cannot be drawn from.
    #[error("priors: {0}")]
    Prior(#[from] crate::studies::parameter_intervals::PriorError),
    /// Shard outputs that do not fit together.
    #[error("merge: {0}")]
    Merge(String),
    /// A plot could not be drawn.
    #[error("plot {path}: {message}")]
    Plot {
        /// The output file.
        path: PathBuf,
        /// The backend's message.
        message: String,
    },
}

impl ScenarioError {
    /// A [`LabError::Invalid`] for `what`.
    pub fn invalid(what: impl Into<String>, message: impl Into<String>) -> Self {
        Self::Lab(LabError::invalid(what, message))
    }

    /// A [`LabError::Io`] of the file it concerns.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Lab(LabError::io(path, source))
    }

    /// A [`LabError::Parse`] refusal of the file `path`.
    pub fn parse(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Self::Lab(LabError::parse(path, message))
    }
}

/// Result alias of the crate.
pub type Result<T> = std::result::Result<T, ScenarioError>;
