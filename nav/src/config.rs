//! The live configuration (TOML): the device set a session uses (navtwin-lab's `[tracker]`,
//! `[robot]`, `[slicer]`, `[operator]`, the same sections as a scenario file's), the
//! calibration files, the safety limits, and the simulated world when devices are simulated.
//! `config/live-sim.toml` and `config/live-lab.toml` are the two shipped files; every field
//! is described in `docs/live.md`. Relative paths are relative to the configuration file.

use crate::error::{LiveError, Result};
use navtwin_core::VerificationThresholds;
use navtwin_lab::device_set::{DeviceSet, SlicerConfig};
use navtwin_lab::params::read_table;
use navtwin_lab::world::SimLabConfig;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A whole live configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveConfig {
    /// The devices (`[tracker]`, `[robot]`, `[slicer]`, `[operator]`).
    pub devices: DeviceSet,
    /// Calibration files and where the start-up calibration comes from.
    pub calibration: CalibrationConfig,
    /// Safety limits.
    pub safety: SafetyConfig,
    /// Body names, tool and motion type.
    pub navigation: NavigationConfig,
    /// The simulated world (needed when a device is `sim`).
    pub sim: Option<SimLabConfig>,
}

/// The sections of a live configuration besides the device set, as written.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct ServiceFile {
    /// Calibration files and where the start-up calibration comes from.
    pub calibration: CalibrationConfig,
    /// Safety limits.
    #[serde(default)]
    pub safety: SafetyConfig,
    /// Body names, tool and motion type.
    #[serde(default)]
    pub navigation: NavigationConfig,
    /// The simulated world (needed when a device is `sim`).
    #[serde(default)]
    pub sim: Option<SimLabConfig>,
}

/// Where the start-up calibration comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StartupCalibration {
    /// Load the three files (a missing file leaves its link open: no targets until Slicer
    /// sends it, or for `environment`, until the file exists).
    Files,
    /// Run the simulated lab's procedures at start-up (sim devices only).
    Sim,
}

/// `[calibration]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationConfig {
    /// Load the files or calibrate the simulated lab.
    pub startup: StartupCalibration,
    /// `R_T_K` file (the thesis' `environment_calib_trans.csv`; `.tfm` also read).
    pub environment: PathBuf,
    /// `Mi_T_M` file (`reference_calib_trans.csv`, Slicer's `RefCalib`).
    pub reference: PathBuf,
    /// `I_T_U` file (`stylus_calib_trans.csv`, Slicer's `StyCalib`).
    pub stylus: PathBuf,
    /// The tracker-calibration verification (`verification.toml`, FRE/TRE of the mock-up
    /// check); absent: `verification.toml` beside the `reference` file.
    #[serde(default)]
    pub verification: Option<PathBuf>,
    /// Write the start-up calibration and every `RefCalib`/`StyCalib` received to the files.
    #[serde(default = "yes")]
    pub save: bool,
}

impl CalibrationConfig {
    /// The verification file: `verification`, or `verification.toml` beside `reference`.
    pub fn verification_file(&self) -> PathBuf {
        self.verification.clone().unwrap_or_else(|| {
            self.reference
                .parent()
                .unwrap_or(Path::new("."))
                .join("verification.toml")
        })
    }
}

fn yes() -> bool {
    true
}

/// `[safety]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// A target is commanded only from a reference pose at most this old (ms, tracker clock).
    pub fresh_tracking_ms: f64,
    /// Stop a running motion when tracking goes stale or a link is lost.
    pub stop_on_hold: bool,
    /// Largest FRE of the tracker-calibration verification that lets `Mi_T_M` be used (mm).
    pub verification_fre_max_mm: f64,
    /// Largest TRE of the same verification (mm).
    pub verification_tre_max_mm: f64,
}

impl SafetyConfig {
    /// The verification band the service demands.
    pub fn verification_limits(&self) -> VerificationThresholds {
        VerificationThresholds {
            fre_max_mm: self.verification_fre_max_mm,
            tre_max_mm: self.verification_tre_max_mm,
        }
    }
}

impl Default for SafetyConfig {
    /// One frame period at the lab's 100 fps: the pose of the previous frame is still
    /// accepted, two frames without the reference stop the commands. The verification band
    /// is [`VerificationThresholds::default`] (1 mm on FRE and TRE).
    fn default() -> Self {
        let band = VerificationThresholds::default();
        Self {
            fresh_tracking_ms: 10.0,
            stop_on_hold: true,
            verification_fre_max_mm: band.fre_max_mm,
            verification_tre_max_mm: band.tre_max_mm,
        }
    }
}

/// Motion type of the commands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum MotionKind {
    /// Joint-interpolated (the thesis' node).
    #[default]
    Ptp,
    /// Straight line.
    Lin,
}

/// `[navigation]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NavigationConfig {
    /// The mock-up marker's rigid-body name in Motive (Mi).
    pub reference_body: String,
    /// The pointer's rigid-body name (I).
    pub stylus_body: String,
    /// `F_T_tool`: the end-effector's point in the flange, along flange z (mm).
    pub tool_length_mm: f64,
    /// PTP or LIN.
    pub motion: MotionKind,
    /// Device name of the STATUS messages sent to Slicer.
    pub status_name: String,
}

impl Default for NavigationConfig {
    fn default() -> Self {
        Self {
            reference_body: "Reference".into(),
            stylus_body: "Stylus".into(),
            tool_length_mm: 100.0,
            motion: MotionKind::Ptp,
            status_name: "Navigation".into(),
        }
    }
}

impl LiveConfig {
    /// Parses a configuration text; `base` resolves relative paths.
    pub fn parse(text: &str, base: &Path) -> Result<Self> {
        let mut table: toml::Table =
            text.parse()
                .map_err(|e: toml::de::Error| LiveError::Config {
                    path: base.to_owned(),
                    message: e.to_string(),
                })?;
        Self::from_table(&mut table, base, base)
    }

    /// A configuration from its parsed table read from `path`; `base` resolves relative
    /// paths.
    fn from_table(table: &mut toml::Table, base: &Path, path: &Path) -> Result<Self> {
        let err = |message: String| LiveError::Config {
            path: path.to_owned(),
            message,
        };
        let devices = DeviceSet::take_from(table, path)?;
        let mut service: ServiceFile = toml::Value::Table(std::mem::take(table))
            .try_into()
            .map_err(|e: toml::de::Error| err(e.to_string()))?;
        let resolve = |p: &mut PathBuf| {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        };
        let c = &mut service.calibration;
        resolve(&mut c.environment);
        resolve(&mut c.reference);
        resolve(&mut c.stylus);
        if let Some(v) = c.verification.as_mut() {
            resolve(v);
        }
        if let Some(s) = service.sim.as_mut() {
            resolve(&mut s.params);
        }
        let cfg = Self {
            devices,
            calibration: service.calibration,
            safety: service.safety,
            navigation: service.navigation,
            sim: service.sim,
        };
        cfg.validate().map_err(err)?;
        Ok(cfg)
    }

    /// Reads and checks a configuration file.
    pub fn load(path: &Path) -> Result<Self> {
        let base = path.parent().unwrap_or(Path::new("."));
        Self::from_table(&mut read_table(path)?, base, path)
    }

    /// True when the tracker or the robot is simulated.
    pub fn uses_sim(&self) -> bool {
        self.devices.uses_sim()
    }

    /// Refuses combinations that cannot work.
    fn validate(&self) -> std::result::Result<(), String> {
        if self.uses_sim() && self.sim.is_none() {
            return Err("a `sim` device needs a [sim] section".into());
        }
        if self.calibration.startup == StartupCalibration::Sim && !self.devices.all_sim() {
            return Err(
                "calibration.startup = \"sim\" needs the simulated tracker and robot".into(),
            );
        }
        let s = &self.safety;
        if !(s.fresh_tracking_ms.is_finite() && s.fresh_tracking_ms > 0.0) {
            return Err(format!(
                "safety.fresh_tracking_ms = {} must be > 0",
                s.fresh_tracking_ms
            ));
        }
        if !s.verification_limits().is_valid() {
            return Err(
                "safety.verification_fre_max_mm and verification_tre_max_mm must be > 0".into(),
            );
        }
        if !self.navigation.tool_length_mm.is_finite() {
            return Err("navigation.tool_length_mm must be finite".into());
        }
        if let Some(sim) = &self.sim {
            sim.validate().map_err(|e| e.to_string())?;
        }
        Ok(())
    }

    /// The Slicer link.
    pub fn slicer(&self) -> &SlicerConfig {
        &self.devices.slicer
    }
}
