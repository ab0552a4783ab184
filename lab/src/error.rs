//! Typed errors of the lab: its parameter file, the simulated world, the device set and the
//! procedures run on it.

use navtwin_core::{CoreError, DeviceError};
use navtwin_model::ik::IkError;
use navtwin_model::kr6::RobotModelError;
use navtwin_sim::tracking_error::TrackingError;
use std::path::PathBuf;
use thiserror::Error;

/// What can go wrong in the lab.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum LabError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating-system error.
        source: std::io::Error,
    },
    /// A parameter or device file does not parse or has a wrong field.
    #[error("{path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// What is wrong (the TOML reader's message, with the key).
        message: String,
    },
    /// A parameter or device setting out of its valid range.
    #[error("invalid {what}: {message}")]
    Invalid {
        /// The parameter or setting.
        what: String,
        /// Why it is refused.
        message: String,
    },
    /// A live device selected where only the simulated lab can serve.
    #[error(
        "{device} `{kind}` is a live device, which this study or device set cannot use; use `sim`"
    )]
    LiveDeviceUnavailable {
        /// Which device slot (tracker, robot, slicer).
        device: &'static str,
        /// The selected kind.
        kind: &'static str,
    },
    /// The navigation core refused a computation.
    #[error("core: {0}")]
    Core(#[from] CoreError),
    /// A setting that is not a finite number in its range (named as its file spells it).
    #[error(transparent)]
    OutOfRange(#[from] navtwin_core::finite::OutOfRange),
    /// The simulated tracker failed (its calibration, a lost marker).
    #[error("simulated tracker: {0}")]
    Tracking(#[from] TrackingError),
    /// The simulated robot's model could not be built.
    #[error("simulated robot: {0}")]
    RobotModel(#[from] RobotModelError),
    /// The robot cannot reach a pose.
    #[error("robot refused {target}: {source}")]
    Unreachable {
        /// The refused flange pose, as text.
        target: String,
        /// Why.
        source: IkError,
    },
    /// The inverse kinematics could not be set up.
    #[error("inverse kinematics: {0}")]
    Ik(#[from] IkError),
    /// A device (sim or live) failed.
    #[error("{device}: {source}")]
    Device {
        /// Which device (tracker, robot).
        device: &'static str,
        /// The device's error.
        source: DeviceError,
    },
    /// A procedure could not measure what it needs (a marker never seen, no usable frame).
    #[error("{step}: {message}")]
    Procedure {
        /// The step (e.g. `fiducial 12`, `grid/point/40`).
        step: String,
        /// What went wrong.
        message: String,
    },
    /// A measurement of a step did not give what core needs (e.g. no frame under the
    /// one-marker rule).
    #[error("{step}: {source}")]
    Measure {
        /// The step (e.g. `grid/point/40`).
        step: String,
        /// Core's refusal.
        source: CoreError,
    },
    /// The operator could not be asked (standard input closed).
    #[error("operator: {0}")]
    Operator(String),
    /// The procedure was halted (SIGINT, SIGTERM) and the robot told to stop.
    #[error("halted by a signal: {robot}")]
    Halted {
        /// What became of the robot (its stop acknowledged, or why not).
        robot: String,
    },
}

impl LabError {
    /// An [`LabError::Invalid`] for `what`.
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

    /// A [`LabError::Parse`] refusal of the file `path`.
    pub fn parse(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Self::Parse {
            path: path.into(),
            message: message.into(),
        }
    }

    /// A [`LabError::Procedure`] failure of `step`.
    pub fn procedure(step: impl Into<String>, message: impl Into<String>) -> Self {
        Self::Procedure {
            step: step.into(),
            message: message.into(),
        }
    }

    /// A device's failure, named.
    pub fn device(device: &'static str) -> impl Fn(DeviceError) -> Self {
        move |source| Self::Device { device, source }
    }
}

/// Result alias of the crate.
pub type Result<T> = std::result::Result<T, LabError>;

impl From<navtwin_devices::device_set::SectionError> for LabError {
    fn from(e: navtwin_devices::device_set::SectionError) -> Self {
        use navtwin_devices::device_set::SectionError;
        match e {
            SectionError::Parse { path, message } => Self::Parse { path, message },
            SectionError::Invalid { key, message } => Self::Invalid {
                what: key.into(),
                message,
            },
        }
    }
}
