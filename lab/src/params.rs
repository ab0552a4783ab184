//! The one shared set of physical error parameters (`scenarios/params.toml`), read by every
//! scenario and overridable key by key from a scenario's `[params]` table.
//!
//! Each field is a physical quantity of the lab with its unit in the name; the file
//! documents where each value comes from. There is no per-experiment fudge factor.

use crate::error::{LabError, Result};
use crate::occlusion::OcclusionParams;
use navtwin_core::Pose;
use navtwin_core::finite;
use navtwin_model::mockup::MockupVariant;
use navtwin_model::tools::{MARKER_SPHERE_RADIUS_MM, MarkerLayout, Pointer};
use navtwin_sim::geometric_errors::{GeometricErrorParams, ThermalDriftParams};
use navtwin_sim::lens_residual::LensResidualParams;
use navtwin_sim::mockup::Mockup;
use navtwin_sim::rig::RigLayout;
use navtwin_sim::tracker::TrackerParams;
use navtwin_sim::wand_calibration::WandingParams;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The intentional break of the tracker calibration (thesis Table 6.8): a camera bumped
/// after wanding.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BrokenCalibrationParams {
    /// Index of the bumped camera.
    pub camera: usize,
    /// Rotation of the bump about the camera's own axes x, y, z (radians).
    pub rotation_rad: [f64; 3],
    /// Translation of the bump (mm).
    pub translation_mm: [f64; 3],
    /// A drifting extrinsic instead of (or after) a one-off knock: how much further the
    /// camera turns per try of a verification, about its own axes (radians). Try `t`
    /// (counted from 0) sees `rotation_rad + t · drift_rotation_rad_per_try` (see
    /// [`BrokenCalibrationParams::at_try`]); a creeping tripod or a mount warming up drifts
    /// so. Default none: the knock stands still.
    #[serde(default)]
    pub drift_rotation_rad_per_try: [f64; 3],
    /// The same for the camera's position (mm per try, camera frame). Default none.
    #[serde(default)]
    pub drift_translation_mm_per_try: [f64; 3],
}

impl BrokenCalibrationParams {
    /// Whether the break drifts from try to try.
    pub fn drifts(&self) -> bool {
        self.drift_rotation_rad_per_try
            .iter()
            .chain(&self.drift_translation_mm_per_try)
            .any(|v| *v != 0.0)
    }

    /// The break as it stands during try `t` (from 0): the knock plus `t` tries of drift,
    /// with no further drift.
    pub fn at_try(&self, t: usize) -> Self {
        let k = t as f64;
        let add = |a: [f64; 3], d: [f64; 3]| [a[0] + k * d[0], a[1] + k * d[1], a[2] + k * d[2]];
        Self {
            camera: self.camera,
            rotation_rad: add(self.rotation_rad, self.drift_rotation_rad_per_try),
            translation_mm: add(self.translation_mm, self.drift_translation_mm_per_try),
            drift_rotation_rad_per_try: [0.0; 3],
            drift_translation_mm_per_try: [0.0; 3],
        }
    }
}

/// A hand holding the pointer (pivot and spin by hand, touching fiducials).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HandParams {
    /// Physiological tremor of a hand-held tool at the marker, per axis (mm RMS: eight
    /// sinusoids near `tremor_hz` with seeded phases and frequencies).
    pub tremor_mm: f64,
    /// Dominant tremor frequency (Hz).
    pub tremor_hz: f64,
    /// Wobble of the shaft axis when spinning by hand (radians): the amplitude of two slow
    /// sinusoids about the tip's x and y (RMS `spin_wobble_rad`/√2 per axis).
    pub spin_wobble_rad: f64,
    /// Half-angle of the cone swept when pivoting by hand (radians).
    pub pivot_cone_rad: f64,
    /// The hand and the pointer's shaft hiding spheres, and a new grip and cone every trial
    /// (issue 29.4's rival model, [`crate::occlusion`]); absent or not enabled: neither.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub occlusion: Option<OcclusionParams>,
}

impl HandParams {
    /// Where and how wide a pivot trial rocks (`{label}/cone`, see
    /// [`OcclusionParams::pivot_cone`]): `station` and `pivot_cone_rad` when the occlusion
    /// model is off.
    pub fn pivot_of_trial(&self, station: Pose, seed: u64, label: &str) -> (Pose, f64) {
        match &self.occlusion {
            Some(o) => o.pivot_cone(station, self.pivot_cone_rad, seed, label),
            None => (station, self.pivot_cone_rad),
        }
    }
}

/// The tracked pointer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointerParams {
    /// Where the tip actually sits in a 0.025 mm centre-drill mark, per axis (mm, 1σ).
    pub tip_seat_mm: f64,
    /// Use the true tip instead of the pivot calibration's (switches the pointer
    /// calibration error off, for the error budget). Default false.
    #[serde(default)]
    pub perfect_calibration: bool,
    /// The lever: the marker centroid to tip distance (mm). The thesis' drawing of the
    /// redesigned pointer (Figure 6.23) did not survive the OCR; default 110 mm, the sim's
    /// pointer (`navtwin_model::tools::Pointer`). Honoured by the pointer-calibration and
    /// mock-up-verification studies (the rival-model study scans it).
    #[serde(default = "default_tip_distance_mm")]
    pub tip_distance_mm: f64,
}

fn default_tip_distance_mm() -> f64 {
    Pointer::default().tip_distance_mm
}

impl PointerParams {
    /// The sim's pointer with this lever.
    pub fn pointer(&self) -> Pointer {
        Pointer {
            tip_distance_mm: self.tip_distance_mm,
            ..Pointer::default()
        }
    }
}

/// The passive spheres and the designs of the two markers, I (pointer) and Mi (mock-up):
/// the thesis designed both to its rules (Table 6.3) but its drawing (Figure 6.15) is lost, so
/// these are the sim's designs to the same rules (unsourced; `scenarios/priors.toml` gives
/// their ranges).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MarkerParams {
    /// Radius of the markers' passive spheres (mm).
    pub sphere_radius_mm: f64,
    /// Marker I's sphere centres as designed (mm; the body frame is their centroid, the
    /// shaft runs along +y towards the marker).
    pub pointer_layout_mm: Vec<[f64; 3]>,
    /// Marker Mi's sphere centres as designed (mm; the body frame is their centroid).
    pub mockup_layout_mm: Vec<[f64; 3]>,
}

impl Default for MarkerParams {
    /// The sim's designs (`navtwin_model::tools::MarkerLayout::{pointer, mockup}`), 12.7 mm
    /// spheres.
    fn default() -> Self {
        let design = |m: MarkerLayout| m.spheres.iter().map(|p| [p.x, p.y, p.z]).collect();
        Self {
            sphere_radius_mm: MARKER_SPHERE_RADIUS_MM,
            pointer_layout_mm: design(MarkerLayout::pointer()),
            mockup_layout_mm: design(MarkerLayout::mockup()),
        }
    }
}

impl MarkerParams {
    fn layout(&self, name: &str, design: &[[f64; 3]]) -> MarkerLayout {
        MarkerLayout {
            sphere_radius_mm: self.sphere_radius_mm,
            ..MarkerLayout::centred(name, design)
        }
    }

    /// Marker I (named as the sim's, `Stylus`).
    pub fn pointer(&self) -> MarkerLayout {
        self.layout(&MarkerLayout::pointer().name, &self.pointer_layout_mm)
    }

    /// Marker Mi (named as the sim's, `Reference`).
    pub fn mockup(&self) -> MarkerLayout {
        self.layout(&MarkerLayout::mockup().name, &self.mockup_layout_mm)
    }

    /// Refuses a radius that is not > 0 and a layout of fewer than 3 finite points.
    pub fn validate(&self) -> Result<()> {
        finite::positive("markers.sphere_radius_mm", self.sphere_radius_mm)?;
        for (what, layout) in [
            ("markers.pointer_layout_mm", &self.pointer_layout_mm),
            ("markers.mockup_layout_mm", &self.mockup_layout_mm),
        ] {
            if layout.len() < 3 || layout.iter().flatten().any(|v| !v.is_finite()) {
                return Err(LabError::invalid(what, "needs at least 3 finite points"));
            }
        }
        Ok(())
    }
}

impl ErrorParams {
    /// The pointer: its lever (`pointer.tip_distance_mm`) and its marker I
    /// (`markers.pointer_layout_mm`, `markers.sphere_radius_mm`).
    pub fn pointer_tool(&self) -> Pointer {
        Pointer {
            marker: self.markers.pointer(),
            ..self.pointer.pointer()
        }
    }

    /// The CNC mock-up (third prototype, its machining tolerance drawn from `seed`) with
    /// marker Mi (`markers.mockup_layout_mm`, `markers.sphere_radius_mm`) on its post.
    pub fn cnc_mockup(&self, seed: u64) -> Mockup {
        let mut mockup = Mockup::new(MockupVariant::CncTowers, self.mockup.cnc_tolerance_mm, seed);
        mockup.nominal.marker = self.markers.mockup();
        mockup
    }
}

/// The CNC mock-up.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MockupParams {
    /// Machining tolerance of each fiducial, per axis (mm): a bound, each coordinate drawn
    /// uniform in ±tolerance (a machining tolerance is a band, not a spread).
    pub cnc_tolerance_mm: f64,
}

/// The KR6 R900 sixx and its apparatus.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotParams {
    /// Pose repeatability, per axis (mm, taken as 1σ of a Gaussian: the sim's controller and
    /// the robot cell draw it so).
    pub repeatability_mm: f64,
    /// Apparatus length the scripts assume (caliper, mm).
    pub apparatus_nominal_mm: f64,
    /// Apparatus length of the simulated rod (mm).
    pub apparatus_true_mm: f64,
    /// Geometric errors of the as-built robot (joint zero offsets, joint positions and
    /// tilts); absent: none.
    #[serde(default = "GeometricErrorParams::none")]
    pub geometric: GeometricErrorParams,
    /// Which as-built robot (the seed its geometric errors are drawn from): the lab has one
    /// robot, so every scenario sharing this file meets the same one.
    #[serde(default)]
    pub as_built_seed: u64,
    /// Thermal growth of the arm over a session (the links expanding as the motors warm);
    /// absent: none.
    #[serde(default)]
    pub thermal: ThermalDriftParams,
}

/// The three V100:R2 lenses as built: what they displace beyond their Brown–Conrady model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct LensParams {
    /// The residual distortion field's statistics (one field per lens).
    pub residual: LensResidualParams,
    /// Which lenses (the seed their fields are drawn from): the lab has one set of
    /// cameras, so every scenario sharing this file meets the same lenses.
    pub seed: u64,
}

/// How a point is measured: frames averaged at the tracker's rate (`tracker.frame_rate_hz`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SamplingParams {
    /// Tracker frames averaged per measured point.
    pub frames_per_point: usize,
    /// Frames averaged per point at CI size.
    pub frames_per_point_ci: usize,
}

/// The state of the tracker's calibration a study runs with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum CalibrationState {
    /// Wanded as the lab does (`[wand]`): the software believes the bundle adjustment's
    /// estimate, with its own small errors.
    #[default]
    Wand,
    /// Wanded, then one camera is knocked (`[broken_calibration]`) without telling the
    /// software (thesis Table 6.8).
    WandThenBumped,
    /// The software knows the true camera parameters (K = W): calibration error switched
    /// off, for the error-budget study.
    Perfect,
}

/// The whole parameter set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ErrorParams {
    /// The tracker's calibration: `wand` (default), or `perfect` to switch the calibration
    /// error off (error budget).
    #[serde(default)]
    pub calibration: CalibrationState,
    /// The simulated tracker: frame rate, latency, drops, blob centroid noise,
    /// reconstruction and labelling tolerances (navtwin-sim's own settings).
    pub tracker: TrackerParams,
    /// Where the three cameras stand (navtwin-sim's rig layout; lenses are the sim's
    /// `lab_lenses`, each with its own true distortion).
    pub rig: RigLayout,
    /// The lenses' residual distortion beyond their model; absent: none.
    #[serde(default)]
    pub lenses: LensParams,
    /// Wand calibration (navtwin-sim's wanding settings; its `sensor` is always taken
    /// from `tracker.sensor`: the same cameras wave and track).
    pub wand: WandingParams,
    /// The intentional calibration break.
    pub broken_calibration: BrokenCalibrationParams,
    /// The hand.
    pub hand: HandParams,
    /// The pointer.
    pub pointer: PointerParams,
    /// The markers' spheres and designs; absent: the sim's.
    #[serde(default)]
    pub markers: MarkerParams,
    /// The mock-up.
    pub mockup: MockupParams,
    /// The robot.
    pub robot: RobotParams,
    /// Point sampling.
    pub sampling: SamplingParams,
}

/// Overwrites `base` with `over`, recursing into tables: a key present in `over` wins.
pub fn merge_tables(base: &mut toml::Table, over: &toml::Table) {
    for (k, v) in over {
        match (base.get_mut(k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge_tables(b, o),
            _ => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
}

/// Reads a TOML file into a table.
pub fn read_table(path: &Path) -> Result<toml::Table> {
    let text = std::fs::read_to_string(path).map_err(|e| LabError::io(path, e))?;
    text.parse::<toml::Table>().map_err(|e| LabError::Parse {
        path: path.to_owned(),
        message: e.to_string(),
    })
}

/// A configuration type from a table read from `path`; what does not fit (a wrong value, an
/// unknown key) is refused with the reader's message naming the key.
pub fn from_table<T: serde::de::DeserializeOwned>(table: toml::Table, path: &Path) -> Result<T> {
    toml::Value::Table(table)
        .try_into()
        .map_err(|e: toml::de::Error| LabError::parse(path, e.to_string()))
}

impl ErrorParams {
    /// The parameter file `path` with `overrides` applied, checked for range.
    pub fn load(path: &Path, overrides: &toml::Table) -> Result<Self> {
        let mut table = read_table(path)?;
        merge_tables(&mut table, overrides);
        let params: ErrorParams = from_table(table, path)?;
        params.validate()?;
        Ok(params)
    }

    /// The shipped parameter file (`scenarios/params.toml`, built in): the hand, pointer,
    /// mock-up and apparatus a procedure assumes when a configuration names no `[sim]`
    /// (the real lab, where they only describe the steps the operator is asked to do).
    pub fn builtin() -> Result<Self> {
        const SHIPPED: &str = include_str!("../../scenarios/params.toml");
        let path = Path::new("scenarios/params.toml (built in)");
        let table = SHIPPED
            .parse::<toml::Table>()
            .map_err(|e| LabError::parse(path, e.to_string()))?;
        let params: ErrorParams = from_table(table, path)?;
        params.validate()?;
        Ok(params)
    }

    /// Refuses negative spreads, non-finite values and empty sampling.
    pub fn validate(&self) -> Result<()> {
        self.markers.validate()?;
        if let Some(o) = &self.hand.occlusion {
            o.validate()?;
        }
        self.tracker
            .validate()
            .map_err(|e| LabError::invalid("tracker", e.to_string()))?;
        self.lenses
            .residual
            .validate()
            .map_err(|e| LabError::invalid("lenses.residual", e.to_string()))?;
        let non_negative = [
            ("hand.tremor_mm", self.hand.tremor_mm),
            ("hand.tremor_hz", self.hand.tremor_hz),
            ("hand.spin_wobble_rad", self.hand.spin_wobble_rad),
            ("hand.pivot_cone_rad", self.hand.pivot_cone_rad),
            ("pointer.tip_seat_mm", self.pointer.tip_seat_mm),
            ("mockup.cnc_tolerance_mm", self.mockup.cnc_tolerance_mm),
            ("robot.repeatability_mm", self.robot.repeatability_mm),
            (
                "robot.thermal.strain_per_motion",
                self.robot.thermal.strain_per_motion,
            ),
        ];
        for (what, v) in non_negative {
            finite::non_negative(what, v)?;
        }
        let positive = [
            (
                "robot.apparatus_nominal_mm",
                self.robot.apparatus_nominal_mm,
            ),
            ("robot.apparatus_true_mm", self.robot.apparatus_true_mm),
            ("pointer.tip_distance_mm", self.pointer.tip_distance_mm),
        ];
        for (what, v) in positive {
            finite::positive(what, v)?;
        }
        if self.sampling.frames_per_point == 0
            || self.sampling.frames_per_point_ci == 0
            || self.wand.samples == 0
        {
            return Err(LabError::invalid(
                "sampling.frames_per_point(_ci)",
                "must be at least 1",
            ));
        }
        let finite = self
            .broken_calibration
            .rotation_rad
            .iter()
            .chain(&self.broken_calibration.translation_mm)
            .chain(&self.broken_calibration.drift_rotation_rad_per_try)
            .chain(&self.broken_calibration.drift_translation_mm_per_try)
            .all(|v| v.is_finite());
        if !finite {
            return Err(LabError::invalid("broken_calibration", "non-finite value"));
        }
        Ok(())
    }
}
