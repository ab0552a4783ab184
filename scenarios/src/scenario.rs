//! The registry of the studies a scenario file can name: [`AnyStudy`], whose `kind`
//! selects one of [`crate::studies`], and the reader of scenario files ([`read_file`],
//! [`load`]). A loaded [`Scenario`] (in [`crate::study`], beside [`Study`] and its
//! context) is a [`crate::study::Setting`] (devices, parameters, directory, this reader) and
//! its study as a `dyn Study`; the studies that run other scenario files read them through
//! the setting's reader, so this module imports every study and none imports it.
//!
//! ```toml
//! name = "fixed_mockup"
//! description = "Calibration verification on the fixed mock-up (thesis Table 6.6)"
//! seed = 606
//! params_file = "params.toml"          # relative to this file; the default
//! [tracker]                            # navtwin-lab's device set, as in a live configuration;
//! kind = "sim"                         # absent sections: sim tracker and robot, no Slicer,
//! [operator]                           # a prompting operator
//! kind = "timed"
//! dwell_s = 3.0
//! [params.camera]                      # optional overrides of params.toml
//! centroid_noise_px = 0.05
//! [study]
//! kind = "mockup_verification"
//! mount = "fixed"
//! ```

use crate::error::Result;
use crate::studies;
use crate::study::{self, Scenario, Study};
use navtwin_lab::params;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A scenario file as written, its study as the registry reads it.
pub type ScenarioFile = study::ScenarioFile<AnyStudy>;

/// Reads a scenario file's table (its device sections taken out) at `path`: the
/// [`study::ReadFile`] of every scenario this registry loads, and so of the scenarios their
/// studies load in turn.
pub fn read_file(table: toml::Table, path: &Path) -> Result<study::ScenarioFile<Box<dyn Study>>> {
    let file: ScenarioFile = params::from_table(table, path)?;
    Ok(study::ScenarioFile {
        name: file.name,
        description: file.description,
        seed: file.seed,
        params_file: file.params_file,
        params: file.params,
        study: file.study.into_study(),
    })
}

/// Reads and checks a scenario file and its parameter file, its study any of the registry's.
pub fn load(path: &Path) -> Result<Scenario> {
    Scenario::load(path, read_file)
}

/// A scenario from its parsed table, as if read from `path` (the parameter file is found
/// relative to it).
pub fn from_table(table: toml::Table, path: &Path) -> Result<Scenario> {
    Scenario::from_table(table, path, read_file)
}

/// The study of a scenario and its parameters (`[study]`, selected by `kind`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum AnyStudy {
    /// TRE against the number and layout of fiducials, next to the FWM prediction.
    FiducialLayout(studies::fiducial_layout::FiducialLayout),
    /// Robot ↔ tracker registration K_T_R on a grid (thesis §7).
    RobotRegistration(studies::robot_registration::RobotRegistration),
    /// Apparatus-length compensation: sweep, polynomial fit, joint offset fit (§7.1).
    ApparatusLength(studies::apparatus_length::ApparatusLength),
    /// Pointer calibration: spin by hand and on A6, pivot by hand (§6.3).
    PointerCalibration(studies::pointer_calibration::PointerCalibration),
    /// Calibration verification on the mock-up: FRE₃₆ and random halves (§6.5).
    MockupVerification(studies::mockup_verification::MockupVerification),
    /// Wand calibration: Motive's result screen and the calibrated volume's accuracy.
    WandCalibration(studies::wand_calibration::WandCalibration),
    /// Navigation to the corner fiducials through the whole calibration chain (§8).
    Navigation(Box<studies::navigation::Navigation>),
    /// Navigation to the corner fiducials while the mock-up is nudged (follow; issue 19).
    PatientMotion(Box<studies::patient_motion::PatientMotion>),
    /// One scenario re-run with overrides (error budget, markers, camera layouts).
    Variants(studies::variants::Variants),
    /// Several scenario files run as one (e.g. `thesis.toml`).
    Suite(studies::suite::Suite),
    /// A knocked camera seen (or not) by the bodies' mean marker error while tracking.
    KnockDetection(studies::knock_detection::KnockDetection),
    /// TRE₁₈/FRE₃₆ of the full physics against FWM and the thesis, over lens sets.
    TreFreRatio(studies::tre_fre_ratio::TreFreRatio),
    /// The thesis script's analysis (fixed half, best_sorted[:35], points2remove) beside the
    /// twin's, on the same touches.
    ThesisAnalysis(studies::thesis_analysis::ThesisAnalysis),
    /// The lens field identified from one figure, the other predicted (cross-validation).
    LensCrossValidation(studies::lens_cross_validation::LensCrossValidation),
    /// The lens field's identification rerun: scan, fit, medoid lens set.
    Identification(studies::identification::Identification),
    /// Rival explanations of the out-of-band figures, scored on the thesis' patterns.
    RivalModels(Box<studies::rival_models::RivalModels>),
    /// The thesis suite over draws of the unsourced parameters (one draw a trial).
    ParameterIntervals(studies::parameter_intervals::ParameterIntervals),
    /// The thesis suite over draws with the fitted parameters re-identified per draw: the
    /// predicted figures conditioned on the lab.
    ConditionedIntervals(studies::conditioned_intervals::ConditionedIntervals),
}

impl AnyStudy {
    /// The study behind the `kind`, as a scenario holds it.
    pub fn into_study(self) -> Box<dyn Study> {
        match self {
            AnyStudy::FiducialLayout(s) => Box::new(s),
            AnyStudy::RobotRegistration(s) => Box::new(s),
            AnyStudy::ApparatusLength(s) => Box::new(s),
            AnyStudy::PointerCalibration(s) => Box::new(s),
            AnyStudy::MockupVerification(s) => Box::new(s),
            AnyStudy::WandCalibration(s) => Box::new(s),
            AnyStudy::Navigation(s) => s,
            AnyStudy::PatientMotion(s) => s,
            AnyStudy::Variants(s) => Box::new(s),
            AnyStudy::Suite(s) => Box::new(s),
            AnyStudy::KnockDetection(s) => Box::new(s),
            AnyStudy::TreFreRatio(s) => Box::new(s),
            AnyStudy::ThesisAnalysis(s) => Box::new(s),
            AnyStudy::LensCrossValidation(s) => Box::new(s),
            AnyStudy::Identification(s) => Box::new(s),
            AnyStudy::RivalModels(s) => s,
            AnyStudy::ParameterIntervals(s) => Box::new(s),
            AnyStudy::ConditionedIntervals(s) => Box::new(s),
        }
    }
}
