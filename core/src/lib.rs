//! navtwin-core: the pure navigation core shared by the simulated and the live lab.
//!
//! No I/O, no clocks, no randomness of its own: poses and frames, registration,
//! calibration, error prediction, navigation, the tracker-calibration verification that gates
//! motion, and the device traits. Units: mm, radians. [`seeded::SeededRng`] names the one
//! seeded generator every crate of the workspace draws from (ChaCha12, a pinned stream).

#![warn(missing_docs)]

// First, so that its `avx2_kernel!` is in textual scope in the modules below (a path
// `crate::avx2_kernel!` from them is an import of the crate root: a module circle to
// scripts/module_cycles.py).
#[macro_use]
pub mod simd;
pub mod affine;
pub mod closed_loop;
pub mod device;
pub mod envelope;
pub mod error;
pub mod error_prediction;
pub mod finite;
pub mod formats;
pub mod frames;
pub mod marker_design;
pub mod marker_error_watch;
pub mod mockup;
pub mod motion_follow;
pub mod navigation;
pub mod pivot;
pub mod pose;
pub mod registration;
pub mod sampling;
pub mod seeded;
pub mod sincos;
pub mod slicerigt_2021;
pub mod spin;
pub mod sync;
pub mod verification;

pub use device::{
    CartesianTarget, Clock, DeviceError, DeviceErrorKind, Joints, MotionCommand, PeerId, Received,
    RigidBodyState, Robot, RobotState, SlicerLink, SlicerMessage, Tracker, TrackerFrame,
};
pub use error::{CoreError, Result};
pub use frames::{Frame, FrameGraph};
pub use pose::{KukaPose, Pose};
pub use registration::{Registration, fit_rigid, register};

pub use affine::{AffineDistortion, AffineFit, fit_affine};
pub use error_prediction::{FiducialLayout, Prediction, predict, predict_anisotropic};
pub use marker_design::{DesignSearch, MarkerDesignRules};
pub use navigation::NavigationChain;
pub use pivot::{PivotCalibration, PivotSettings, calibrate_pivot};
pub use registration::{HalfStudy, fit_rigid_svd, random_half_study, tre};
pub use sampling::{PointSample, summarize};
pub use spin::{SpinCalibration, SpinSettings, calibrate_spin, tip_frame};
pub use verification::{
    CalibrationSet, THESIS_HALVES, Unverified, Verification, VerificationFailed,
    VerificationThresholds,
};
