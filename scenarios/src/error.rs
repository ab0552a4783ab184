//! Typed errors of scenario loading, running, merging and reporting.

use navtwin_core::CoreError;
use navtwin_lab::LabError;
use std::path::PathBuf;
use thiserror::Error;

/// What can go wrong with a scenario.
#[derive(Debug, Error)]
pub enum ScenarioError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating-system error.
        source: std::io::Error,
    },
    /// A scenario, parameter or output file does not parse or has a wrong field.
    #[error("{path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A parameter or option out of its valid range.
    #[error("invalid {what}: {message}")]
    Invalid {
        /// The parameter or option.
        what: String,
        /// Why it is refused.
        message: String,
    },
    /// The navigation core refused a computation.
    #[error("core: {0}")]
    Core(#[from] CoreError),
    /// The lab failed: its parameters, a device (sim or live), a procedure, the operator.
    #[error(transparent)]
    Lab(#[from] LabError),
    /// The Rerun recording (`--rrd`, `--viewer`, `--connect`) failed.
    #[error("--rrd: {0}")]
    Viz(#[from] navtwin_viz::VizError),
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
    /// An [`ScenarioError::Invalid`] for `what`.
    pub fn invalid(what: impl Into<String>, message: impl Into<String>) -> Self {
        Self::Invalid {
            what: what.into(),
            message: message.into(),
        }
    }

    /// Wraps an I/O error with the file it concerns.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }
}

/// Result alias of the crate.
pub type Result<T> = std::result::Result<T, ScenarioError>;
