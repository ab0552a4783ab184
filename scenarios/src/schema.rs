//! The scenario file: the device set, seed, parameter file and overrides, and the study.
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
use navtwin_lab::device_set::DeviceSet;
use navtwin_lab::params::{ErrorParams, from_table, read_table};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

fn default_params_file() -> String {
    "params.toml".into()
}

/// A scenario file as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    /// Short name (also the report's title).
    pub name: String,
    /// What the scenario reproduces or studies.
    #[serde(default)]
    pub description: String,
    /// Seed of the run (trial seeds derive from it, see [`navtwin_lab::seeds`]).
    #[serde(default)]
    pub seed: u64,
    /// The shared parameter file, relative to this file.
    #[serde(default = "default_params_file")]
    pub params_file: String,
    /// Overrides of the parameter file, key by key.
    #[serde(default)]
    pub params: toml::Table,
    /// The study and its parameters.
    pub study: crate::studies::Study,
}

/// A loaded scenario: the file, its device set, its directory and the merged parameter set.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// The file as written (but for its device sections).
    pub file: ScenarioFile,
    /// The device set (`[tracker]`, `[robot]`, `[slicer]`, `[operator]`).
    pub devices: DeviceSet,
    /// Where it was read from.
    pub path: PathBuf,
    /// The parameter file with the scenario's overrides applied.
    pub params: ErrorParams,
}

impl Scenario {
    /// Reads and checks a scenario file and its parameter file.
    pub fn load(path: &Path) -> Result<Self> {
        Self::from_table(read_table(path)?, path)
    }

    /// A scenario from its parsed table, as if read from `path` (the parameter file is
    /// found relative to it).
    pub fn from_table(mut table: toml::Table, path: &Path) -> Result<Self> {
        let devices = DeviceSet::take_from(&mut table, path)?;
        let file: ScenarioFile = from_table(table, path)?;
        let params_path = path
            .parent()
            .unwrap_or(Path::new("."))
            .join(&file.params_file);
        let params = ErrorParams::load(&params_path, &file.params)?;
        file.study.validate()?;
        devices.refuse_live_robot_with_sim_tracker()?;
        devices.refuse_slicer()?;
        Ok(Self {
            file,
            devices,
            path: path.to_owned(),
            params,
        })
    }

    /// The directory the scenario was read from (sub-scenarios are relative to it).
    pub fn dir(&self) -> &Path {
        self.path.parent().unwrap_or(Path::new("."))
    }
}
