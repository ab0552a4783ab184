//! One module per verb: its clap `Args` and a `run` that prints text or JSON.

pub mod calibrate;
pub mod demo;
pub mod emulate;
pub mod export;
pub mod import;
pub mod live;
pub mod marker;
pub mod merge;
pub mod pivot;
pub mod register;
pub mod replay;
pub mod run;
pub mod slicer_scene;
pub mod spin;
pub mod tre;
pub mod viz_flags;

use nalgebra::{Matrix3, Point3, Vector3};
use navtwin_core::CoreError;
use navtwin_lab::live::sections::LabSections;
use navtwin_nav::{LiveConfig, LiveError};
use serde_json::{Value, json};
use std::path::Path;

/// Why a verb failed (printed as one line on stderr, exit status 1).
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// A file or directory could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The path.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// A file could not be written.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The path.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// A file's content is invalid.
    #[error("{path}: {source}")]
    Input {
        /// The path.
        path: String,
        /// What is wrong.
        source: CoreError,
    },
    /// The computation refused the input.
    #[error(transparent)]
    Core(#[from] CoreError),
    /// A live session, replay or emulator failed.
    #[error(transparent)]
    Live(#[from] navtwin_nav::LiveError),
    /// A calibration failed or was refused by its gate (no file written).
    #[error(transparent)]
    Calibrate(#[from] navtwin_lab::live::calibrate::CalibrateError),
    /// A scenario run or merge failed.
    #[error(transparent)]
    Scenario(#[from] navtwin_scenarios::ScenarioError),
    /// A Slicer markups file could not be read or written.
    #[error(transparent)]
    Markups(#[from] navtwin_devices::markups::MarkupsError),
    /// A PLUS sequence file or a recording could not be read or written.
    #[error(transparent)]
    Sequence(#[from] navtwin_devices::plus_sequence::SequenceError),
    /// A check found a problem (the report is on stdout).
    #[error("check failed: {0}")]
    Check(String),
}

/// Result of a verb.
pub type VerbResult = Result<(), CliError>;

/// The live configuration at `path`: read and checked by nav ([`LiveConfig::load`]), and
/// its lab sections (`[sim]`, `[operator]`, `[procedures]`), which nav hands on unread, by
/// lab ([`LabSections::of`]). Every verb reads its configuration here, so a broken lab
/// section is refused by a verb that does not use it too (`replay`, `slicer-scene`,
/// `register`), as it was before nav stopped depending on lab, and in the words `navtwin
/// live` would use.
pub fn live_config(path: &Path) -> Result<LiveConfig, CliError> {
    let cfg = LiveConfig::load(path)?;
    LabSections::of(&cfg).map_err(LiveError::from)?;
    Ok(cfg)
}

/// A flag raised by SIGINT or SIGTERM, for a verb that must stop its devices before it
/// exits (SIGKILL cannot be caught: the motion program's heartbeat stops the robot then).
/// A handler that cannot be installed is said on stderr with `consequence`.
pub fn signal_flag(verb: &str, consequence: &str) -> std::sync::Arc<std::sync::atomic::AtomicBool> {
    let raised = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        if let Err(e) = signal_hook::flag::register(signal, std::sync::Arc::clone(&raised)) {
            eprintln!("navtwin {verb}: no handler for signal {signal} ({e}){consequence}");
        }
    }
    raised
}

/// A 3-vector as a JSON array.
pub fn vec3(v: &Vector3<f64>) -> Value {
    json!([v.x, v.y, v.z])
}

/// A point as a JSON array.
pub fn point3(p: &Point3<f64>) -> Value {
    vec3(&p.coords)
}

/// A 3×3 matrix as a JSON array of rows.
pub fn mat3(m: &Matrix3<f64>) -> Value {
    json!([
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
        [m[(2, 0)], m[(2, 1)], m[(2, 2)]]
    ])
}

/// Prints one JSON object on stdout.
pub fn print_json(v: &Value) {
    println!("{v}");
}
