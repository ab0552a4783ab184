//! What a study is and what a trial of one runs with: the [`Study`] trait (validate, run,
//! run live), the loaded [`Scenario`] (its [`ScenarioFile`] and the [`Setting`] it gives
//! its study), the trial's [`Context`] and its [`Size`].
//!
//! The studies know this module and nothing of the registry of study kinds
//! ([`crate::scenario::AnyStudy`], which names every study): a scenario holds its study as
//! a `dyn Study`, and a study that runs other scenario files (a suite, variants, the
//! interval and rival-model studies) reads them with [`Setting::load`], through the
//! [`ReadFile`] its own scenario was read with. So a study that is added touches its own
//! module and one line of the registry, and no module imports back the one that imports it
//! (`scripts/module_cycles.py scenarios`).

use crate::error::Result;
use crate::outcome::Outcome;
use navtwin_lab::LabError;
use navtwin_lab::bench::LiveDevices;
use navtwin_lab::calibrated_tracker::CalibratedTracker;
use navtwin_lab::device_set::DeviceSet;
use navtwin_lab::params::{ErrorParams, read_table};
use serde::{Deserialize, Serialize};
use std::any::Any;
use std::fmt::Debug;
use std::ops::{Deref, DerefMut};
use std::path::{Path, PathBuf};

/// How big a run is: the thesis' full sampling, or a reduced one for CI.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Size {
    /// The thesis' sampling (grids, 100 frames a point, all trials).
    #[default]
    Full,
    /// Fewer grid points, frames and inner trials: every study in seconds, for CI.
    Ci,
}

impl Size {
    /// `full` at full size, `ci` at CI size.
    pub fn pick<T>(self, full: T, ci: T) -> T {
        match self {
            Size::Full => full,
            Size::Ci => ci,
        }
    }

    /// The name used in `run.json` and on the command line.
    pub fn as_str(self) -> &'static str {
        self.pick("full", "ci")
    }
}

/// A size name other than `full` and `ci`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown size `{0}` (full or ci)")]
pub struct UnknownSize(pub String);

impl std::str::FromStr for Size {
    type Err = UnknownSize;

    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        match s {
            "full" => Ok(Size::Full),
            "ci" => Ok(Size::Ci),
            _ => Err(UnknownSize(s.into())),
        }
    }
}

fn default_params_file() -> String {
    "params.toml".into()
}

/// A scenario file as written (but for its device sections), its study `S`: the
/// registry's [`crate::scenario::AnyStudy`] as read, a `Box<dyn Study>` once loaded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile<S> {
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
    pub study: S,
}

/// Reads a scenario file's table (its device sections taken out) at a path into the file
/// with its study: the registry's reader, [`crate::scenario::read_file`].
pub type ReadFile = fn(toml::Table, &Path) -> Result<ScenarioFile<Box<dyn Study>>>;

/// What a scenario gives its study: its name, devices, directory and parameter set, and
/// the reader of the scenario files its study may run.
#[derive(Debug, Clone)]
pub struct Setting {
    /// The scenario's name (also the report's title).
    pub name: String,
    /// The device set (`[tracker]`, `[robot]`, `[slicer]`, `[operator]`).
    pub devices: DeviceSet,
    /// Where the scenario was read from.
    pub path: PathBuf,
    /// The parameter file with the scenario's overrides applied.
    pub params: ErrorParams,
    /// How the scenario was read, and how the scenario files its study names are.
    pub read: ReadFile,
}

impl Setting {
    /// The directory the scenario was read from (sub-scenarios are relative to it).
    pub fn dir(&self) -> &Path {
        self.path.parent().unwrap_or(Path::new("."))
    }

    /// Reads and checks the scenario file `file`, relative to this scenario's directory.
    pub fn load(&self, file: impl AsRef<Path>) -> Result<Scenario> {
        Scenario::load(&self.dir().join(file), self.read)
    }
}

/// A loaded scenario: the file as written (but for its device sections), its study as a
/// [`Study`], and the setting its study runs in.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// The file as written (but for its device sections).
    pub file: ScenarioFile<Box<dyn Study>>,
    /// Its name, device set, directory, merged parameter set and reader.
    pub setting: Setting,
}

/// A scenario reads as its setting (`scenario.params`, `scenario.devices`, `scenario.dir()`).
impl Deref for Scenario {
    type Target = Setting;

    fn deref(&self) -> &Setting {
        &self.setting
    }
}

impl DerefMut for Scenario {
    fn deref_mut(&mut self) -> &mut Setting {
        &mut self.setting
    }
}

impl Scenario {
    /// Reads and checks a scenario file and its parameter file with `read`.
    pub fn load(path: &Path, read: ReadFile) -> Result<Self> {
        Self::from_table(read_table(path)?, path, read)
    }

    /// A scenario from its parsed table, as if read from `path` (the parameter file is
    /// found relative to it): the device sections taken out, the rest read by `read`, the
    /// parameter file merged with the overrides, the study checked.
    pub fn from_table(mut table: toml::Table, path: &Path, read: ReadFile) -> Result<Self> {
        let devices = DeviceSet::take_from(&mut table, path)?;
        let file = read(table, path)?;
        let params_path = path
            .parent()
            .unwrap_or(Path::new("."))
            .join(&file.params_file);
        let params = ErrorParams::load(&params_path, &file.params)?;
        file.study.validate()?;
        devices.refuse_live_robot_with_sim_tracker()?;
        devices.refuse_slicer()?;
        Ok(Self {
            setting: Setting {
                name: file.name.clone(),
                devices,
                path: path.to_owned(),
                params,
                read,
            },
            file,
        })
    }

    /// A trial of this scenario's study with `seed` at `size`.
    pub fn context(&self, seed: u64, size: Size) -> Context<'_> {
        Context {
            scenario: &self.setting,
            seed,
            size,
        }
    }
}

/// What a study trial runs with.
#[derive(Debug, Clone, Copy)]
pub struct Context<'a> {
    /// The scenario's setting (parameters, devices, directory).
    pub scenario: &'a Setting,
    /// The trial's seed; stages derive theirs with [`navtwin_lab::seeds::stage_seed`].
    pub seed: u64,
    /// Full or reduced size.
    pub size: Size,
}

impl Context<'_> {
    /// The trial's simulated lab: the scenario's parameters and calibration state, the
    /// trial's seed.
    pub fn lab(&self) -> Result<CalibratedTracker> {
        let params = &self.scenario.params;
        Ok(CalibratedTracker::new(
            params,
            params.calibration,
            self.seed,
        )?)
    }
}

/// What a scenario needs of any study beyond [`Study`]'s behaviour: to copy it (a study
/// re-running a scenario with other parameters) and to write it back as its `[study]`
/// table (the rival models' overrides start from it). Every study has it: it is `Clone`
/// and `Serialize`.
pub trait StudyValue {
    /// A copy of the study.
    fn clone_box(&self) -> Box<dyn Study>;

    /// The study's parameters as its `[study]` table reads them (without `kind`).
    fn to_toml(&self) -> std::result::Result<toml::Value, toml::ser::Error>;
}

impl<T: Study + Clone + Serialize> StudyValue for T {
    fn clone_box(&self) -> Box<dyn Study> {
        Box::new(self.clone())
    }

    fn to_toml(&self) -> std::result::Result<toml::Value, toml::ser::Error> {
        toml::Value::try_from(self)
    }
}

impl Clone for Box<dyn Study> {
    fn clone(&self) -> Self {
        self.clone_box()
    }
}

impl dyn Study {
    /// The study as a `T`, if it is one (a study that runs other scenarios asks what their
    /// studies are: an intact mock-up verification, a suite).
    pub fn downcast_ref<T: Study>(&self) -> Option<&T> {
        let any: &dyn Any = self;
        any.downcast_ref()
    }

    /// The study as a mutable `T`, if it is one.
    pub fn downcast_mut<T: Study>(&mut self) -> Option<&mut T> {
        let any: &mut dyn Any = self;
        any.downcast_mut()
    }
}

/// A study: its parameters checked when the scenario loads, one trial on the simulated lab,
/// and (for the calibrations) one trial on live devices.
pub trait Study: StudyValue + Any + Debug + Send + Sync {
    /// Checks the study's own parameters.
    fn validate(&self) -> Result<()>;

    /// Whether the study is one study and not one that runs other scenario files as its
    /// own (a suite, variants): only one study can be a variant's or a lens set's base.
    fn is_single(&self) -> bool {
        true
    }

    /// Runs one trial on the simulated lab.
    fn run(&self, ctx: &Context) -> Result<Outcome>;

    /// Whether [`Study::run_live`] runs on live devices (the calibrations do).
    fn runs_live(&self) -> bool {
        false
    }

    /// Runs one trial on live devices; a study that cannot is refused with
    /// [`LabError::LiveDeviceUnavailable`].
    fn run_live(&self, ctx: &Context, _live: &LiveDevices) -> Result<Outcome> {
        Err(LabError::LiveDeviceUnavailable {
            device: "tracker",
            kind: ctx.scenario.devices.tracker.kind(),
        }
        .into())
    }
}
