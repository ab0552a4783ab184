//! The live configuration (TOML): the devices a session uses (navtwin-devices' `[tracker]`,
//! `[robot]`, `[slicer]`, the same sections as a scenario file's), the calibration files and
//! the safety limits. The lab's sections — the simulated world (`[sim]`), the operator
//! (`[operator]`) and the procedures (`[procedures]`) — are kept as written
//! ([`LiveConfig::lab`]) for navtwin-lab, which opens the simulated devices and runs the
//! procedures: the service reads none of them. `config/live-sim.toml` and
//! `config/live-lab.toml` are the two shipped files; every field is described in
//! `docs/live.md`. Relative paths are relative to the configuration file.

use crate::error::{LiveError, Result};
use navtwin_core::VerificationThresholds;
use navtwin_core::closed_loop::ClosedLoopSettings;
use navtwin_core::envelope::{Cuboid, Envelope, EnvelopeSettings};
use navtwin_core::finite;
use navtwin_core::marker_error_watch::WatchSettings;
use navtwin_core::motion_follow::MotionPolicy;
use navtwin_devices::device_set::{DeviceSections, SlicerConfig, TrackerConfig};
use navtwin_devices::openigtlink::{
    DEFAULT_MAX_PEERS, DEFAULT_MAX_QUEUED_BYTES, DeviceNames, NameOverrides, NamePreset,
    ServerLimits,
};
use serde::{Deserialize, Serialize};
use std::net::IpAddr;
use std::path::{Path, PathBuf};

/// A whole live configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveConfig {
    /// The devices (`[tracker]`, `[robot]`, `[slicer]`).
    pub devices: DeviceSections,
    /// Who may connect to the Slicer server (`[slicer]`'s `allowed_peers`, `max_peers`,
    /// `max_queued_bytes`).
    pub slicer_access: SlicerAccess,
    /// Calibration files and where the start-up calibration comes from.
    pub calibration: CalibrationConfig,
    /// Safety limits.
    pub safety: SafetyConfig,
    /// Body names, tool and motion type.
    pub navigation: NavigationConfig,
    /// The motion envelope (`[envelope]`, core's [`EnvelopeSettings`]): it cannot be
    /// switched off, only set.
    pub envelope: EnvelopeSettings,
    /// The lab's sections ([`LAB_SECTIONS`]) as written, for navtwin-lab: the simulated
    /// world (`[sim]`, needed when a device is `sim`), the operator and the procedures.
    pub lab: toml::Table,
    /// The folder relative paths of [`LiveConfig::lab`] are relative to (the
    /// configuration file's).
    pub base: PathBuf,
    /// The file the configuration was read from (the folder of a parsed text): what an
    /// error in [`LiveConfig::lab`] names.
    pub path: PathBuf,
}

/// The sections of a live configuration the service does not read, handed on as written
/// in [`LiveConfig::lab`]: `[sim]` (the simulated world), `[operator]` (who does the
/// hand-held steps of a procedure) and `[procedures]` (how `navtwin calibrate` drives the
/// lab's own devices).
pub const LAB_SECTIONS: [&str; 3] = ["sim", "operator", "procedures"];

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
    /// The motion envelope.
    #[serde(default)]
    pub envelope: EnvelopeSettings,
}

/// The address the Slicer server binds when `[slicer]` names none: this machine only.
pub const DEFAULT_SLICER_BIND: &str = "127.0.0.1";

/// The keys of `[slicer]` that say who may drive the robot through it (read here, beside
/// the device set's `kind`, `bind` and `port`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SlicerAccess {
    /// The addresses allowed to connect (the Slicer PC); empty: any that reaches `bind`,
    /// which only a loopback `bind` accepts.
    pub allowed_peers: Vec<IpAddr>,
    /// Peers connected at once.
    pub max_peers: usize,
    /// Bytes a peer may have waiting for the service; a peer over it is dropped.
    pub max_queued_bytes: usize,
}

impl Default for SlicerAccess {
    fn default() -> Self {
        Self {
            allowed_peers: Vec::new(),
            max_peers: DEFAULT_MAX_PEERS,
            max_queued_bytes: DEFAULT_MAX_QUEUED_BYTES,
        }
    }
}

impl SlicerAccess {
    /// The OpenIGTLink server's limits.
    pub fn limits(&self) -> ServerLimits {
        ServerLimits {
            allowed_peers: self.allowed_peers.clone(),
            max_peers: self.max_peers,
            max_queued_bytes: self.max_queued_bytes,
        }
    }

    /// Takes the access keys out of a `[slicer]` table and gives it the default `bind`
    /// when it names none (the rest is the device set's).
    fn take_from(table: &mut toml::Table) -> std::result::Result<Self, toml::de::Error> {
        let Some(slicer) = table.get_mut("slicer").and_then(toml::Value::as_table_mut) else {
            return Ok(Self::default());
        };
        let mut own = toml::Table::new();
        for key in ["allowed_peers", "max_peers", "max_queued_bytes"] {
            if let Some(v) = slicer.remove(key) {
                own.insert(key.to_owned(), v);
            }
        }
        if slicer.get("kind").and_then(toml::Value::as_str) == Some("openigtlink")
            && !slicer.contains_key("bind")
        {
            slicer.insert("bind".into(), DEFAULT_SLICER_BIND.into());
        }
        toml::Value::Table(own).try_into()
    }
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
    /// A phantom of one's own: a Slicer markups file (`.mrk.json` or `.fcsv`) whose
    /// fiducials `navtwin calibrate mockup` touches, registers and verifies instead of the
    /// thesis mock-up's (`--phantom` overrides it); absent: the thesis mock-up.
    #[serde(default)]
    pub phantom: Option<PathBuf>,
    /// How far the phantom's solid reaches beyond its fiducials' bounding box (mm): the
    /// service keeps the tool out of that grown box; absent, a phantom's solid is unknown and
    /// the service refuses every target on it (docs/slicer.md).
    #[serde(default)]
    pub phantom_margin_mm: Option<f64>,
}

impl CalibrationConfig {
    /// The record that dates the environment file and binds it by SHA-256:
    /// `environment.toml` beside it.
    pub fn environment_record(&self) -> PathBuf {
        self.environment.with_file_name("environment.toml")
    }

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
    /// … and received by the service at most this long before it is used (ms, wall clock).
    pub fresh_wall_ms: f64,
    /// Stop a running motion when tracking goes stale or a link is lost.
    pub stop_on_hold: bool,
    /// Largest FRE of the tracker-calibration verification that lets `Mi_T_M` be used (mm).
    pub verification_fre_max_mm: f64,
    /// Largest TRE of the same verification (mm).
    pub verification_tre_max_mm: f64,
    /// Oldest verification that lets `Mi_T_M` drive the robot (hours since it was
    /// measured, `verification.toml`'s `when_unix_s`).
    pub verification_max_age_h: f64,
    /// Oldest robot registration (`R_T_K`) that drives the robot (hours since
    /// `environment.toml`'s `when_unix_s`, which also binds the environment file by SHA-256).
    pub environment_max_age_h: f64,
    /// Take `RefCalib`/`StyCalib` from Slicer (default false: ignored, and Slicer told). A
    /// `RefCalib` taken replaces `Mi_T_M` and voids the verification: no motion until the
    /// tracker calibration is verified again.
    pub accept_calibration_from_slicer: bool,
    /// A lost Slicer (its peer gone, a client link down) is a hold: the pending target is
    /// dropped, a running motion stopped, and STATUS sent when Slicer is back.
    pub hold_on_slicer_loss: bool,
    /// Watch the reference body's mean marker error for a change (a knocked camera, a moved
    /// marker; core's `marker_error_watch`): once it alarms, navigation holds for the rest
    /// of the session (`scenarios/knock_detection.toml` measures what it sees).
    pub watch_marker_error: bool,
    /// The watch's settings (`[safety.marker_error_watch]`, core's defaults).
    pub marker_error_watch: WatchSettings,
    /// Where the tool carries a marker: the closed loop (`[safety.closed_loop]`); unset, the
    /// tool is not checked against the robot's kinematics.
    pub closed_loop: Option<ClosedLoopConfig>,
}

/// `[safety.closed_loop]`: the tool carries one sphere (streamed as an unlabelled marker),
/// checked against `K_T_R · R_T_F(q) · p_F` at every frame the robot stands still (core's
/// `closed_loop`): before the first motion (the start-up check) and before every leg.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClosedLoopConfig {
    /// The sphere's centre in the flange frame F (mm).
    pub marker_f_mm: [f64; 3],
    /// The unlabelled marker nearest the prediction, within this distance, is the tool's (mm).
    #[serde(default = "default_search_radius_mm")]
    pub search_radius_mm: f64,
    /// The rule (`[safety.closed_loop.rule]`, core's defaults).
    #[serde(default)]
    pub rule: ClosedLoopSettings,
}

/// Default of [`ClosedLoopConfig::search_radius_mm`]: ten times the rule's 1 mm band, and
/// well under the spacing of the markers near the tool (the reference body's spheres are
/// tens of mm apart).
fn default_search_radius_mm() -> f64 {
    10.0
}

/// Default of [`SafetyConfig::environment_max_age_h`]: a week. The robot's base and the
/// camera rig stay put between sessions more often than the daily verification assumes;
/// our choice, made before any measurement, as a bound on how long an unseen drift can last.
pub const DEFAULT_ENVIRONMENT_MAX_AGE_H: f64 = 168.0;

/// Default of [`SafetyConfig::verification_max_age_h`]: a day. Motive 1.7.2 has no
/// continuous calibration and a knocked camera is only seen by the next verification
/// (thesis §6.5), so each day of navigation starts with one.
pub const DEFAULT_VERIFICATION_MAX_AGE_H: f64 = 24.0;

/// Default of [`SafetyConfig::fresh_wall_ms`]: ten frame periods at 100 fps. A step whose
/// robot or Slicer reads take longer than this (a link near its timeout) uses no pose.
pub const DEFAULT_FRESH_WALL_MS: f64 = 100.0;

/// The NatNet stall timeout when `[tracker] timeout_ms` is not given: this many frame
/// periods of `frame_rate_hz` (30 ms at 100 fps) without a frame make the step a silent
/// tracker (a hold).
pub const STALL_FRAMES: f64 = 3.0;

/// The stall timeout of a tracker at `frame_rate_hz` ([`STALL_FRAMES`] periods, whole ms).
pub fn stall_timeout_ms(frame_rate_hz: f64) -> u64 {
    ((STALL_FRAMES * 1000.0 / frame_rate_hz).ceil() as u64).max(1)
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
            fresh_wall_ms: DEFAULT_FRESH_WALL_MS,
            stop_on_hold: true,
            verification_fre_max_mm: band.fre_max_mm,
            verification_tre_max_mm: band.tre_max_mm,
            verification_max_age_h: DEFAULT_VERIFICATION_MAX_AGE_H,
            environment_max_age_h: DEFAULT_ENVIRONMENT_MAX_AGE_H,
            accept_calibration_from_slicer: false,
            hold_on_slicer_loss: true,
            watch_marker_error: true,
            marker_error_watch: WatchSettings::default(),
            closed_loop: None,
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

/// Whether a target waits for an explicit go (`[navigation] confirm`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Confirm {
    /// A `Target` is pending until Slicer sends the STRING `go_name` (docs/slicer.md).
    #[default]
    Slicer,
    /// A `Target` moves as soon as the robot is idle (the thesis' node; the lab in a box).
    None,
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
    /// Device name of the STATUS messages sent to Slicer (the `status` role of
    /// [`Self::device_names`]).
    pub status_name: String,
    /// What navigation does when the reference moves (`[navigation.patient_motion]`,
    /// core's [`MotionPolicy`]: follow and hold by default).
    pub patient_motion: MotionPolicy,
    /// Whether a target waits for a go from Slicer (default: it does).
    pub confirm: Confirm,
    /// The device name of the STRING message that is the go (any text; the `go` role of
    /// [`Self::device_names`]).
    pub go_name: String,
    /// The preset of the other OpenIGTLink device names: `"thesis"` (default) or
    /// `"slicerigt"` (docs/slicer.md, "Device names").
    pub names: NamePreset,
    /// Per-role names replacing the preset's (`[navigation.device_names]`; `status` and
    /// `go` are `status_name` and `go_name`).
    pub device_names: NameOverrides,
}

/// Default of [`NavigationConfig::go_name`].
pub const DEFAULT_GO_NAME: &str = "Go";

impl Default for NavigationConfig {
    fn default() -> Self {
        Self {
            reference_body: "Reference".into(),
            stylus_body: "Stylus".into(),
            tool_length_mm: 100.0,
            motion: MotionKind::Ptp,
            status_name: "Navigation".into(),
            patient_motion: MotionPolicy::default(),
            confirm: Confirm::Slicer,
            go_name: DEFAULT_GO_NAME.into(),
            names: NamePreset::Thesis,
            device_names: NameOverrides::default(),
        }
    }
}

impl NavigationConfig {
    /// Every device name the service uses: the preset's, `status_name` and `go_name`, then
    /// the per-role overrides.
    pub fn device_names(&self) -> DeviceNames {
        let preset = DeviceNames {
            status: self.status_name.clone(),
            go: self.go_name.clone(),
            ..self.names.names()
        };
        self.device_names.apply(preset)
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
        let slicer_access =
            SlicerAccess::take_from(table).map_err(|e| err(format!("[slicer]: {e}")))?;
        let timeout_given = table
            .get("tracker")
            .and_then(toml::Value::as_table)
            .is_some_and(|t| t.contains_key("timeout_ms"));
        let mut devices = DeviceSections::take_from(table, path)?;
        if let TrackerConfig::Natnet(n) = &mut devices.tracker {
            let derived = stall_timeout_ms(n.frame_rate_hz);
            if !timeout_given {
                n.timeout_ms = derived;
            } else if n.timeout_ms > 10 * derived / 3 {
                tracing::warn!(
                    timeout_ms = n.timeout_ms,
                    frame_rate_hz = n.frame_rate_hz,
                    "tracker.timeout_ms is over ten frame periods: a stalled stream goes unnoticed that long"
                );
            }
        }
        let mut lab = toml::Table::new();
        for key in LAB_SECTIONS {
            if let Some(v) = table.remove(key) {
                lab.insert(key.to_owned(), v);
            }
        }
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
        if let Some(p) = c.phantom.as_mut() {
            resolve(p);
        }
        let cfg = Self {
            devices,
            slicer_access,
            calibration: service.calibration,
            safety: service.safety,
            navigation: service.navigation,
            envelope: service.envelope,
            lab,
            base: base.to_owned(),
            path: path.to_owned(),
        };
        cfg.validate()?;
        Ok(cfg)
    }

    /// Reads and checks a configuration file.
    pub fn load(path: &Path) -> Result<Self> {
        let err = |message: String| LiveError::Config {
            path: path.to_owned(),
            message,
        };
        let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
        let mut table: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| err(e.to_string()))?;
        let base = path.parent().unwrap_or(Path::new("."));
        Self::from_table(&mut table, base, path)
    }

    /// The guards this configuration switches off, each named by its key: `navtwin live`
    /// warns of each at start (the envelope cannot be switched off).
    pub fn switched_off_guards(&self) -> Vec<&'static str> {
        let s = &self.safety;
        let p = &self.navigation.patient_motion;
        [
            (!s.stop_on_hold, "safety.stop_on_hold = false: a hold does not stop a running motion"),
            (!s.hold_on_slicer_loss, "safety.hold_on_slicer_loss = false: a lost Slicer is no hold"),
            (!s.watch_marker_error, "safety.watch_marker_error = false: a knocked camera goes unseen"),
            (s.closed_loop.is_none(), "safety.closed_loop not set: the tracked tool is not checked against K_T_R·FK(q) (a tool without a marker)"),
            (s.accept_calibration_from_slicer, "safety.accept_calibration_from_slicer = true: Slicer may replace Mi_T_M and I_T_U"),
            (!p.hold, "navigation.patient_motion.hold = false: a fast-moving model near the tool is no hold"),
            (p.follow, "navigation.patient_motion.follow = true: the robot follows the tracked reference without a new Target (within envelope.follow_bound_mm)"),
            (self.navigation.confirm == Confirm::None, "navigation.confirm = \"none\": every Target moves the robot without a go"),
        ]
        .into_iter()
        .filter_map(|(off, what)| off.then_some(what))
        .collect()
    }

    /// True when the tracker or the robot is simulated.
    pub fn uses_sim(&self) -> bool {
        self.devices.uses_sim()
    }

    /// Refuses combinations that cannot work.
    fn validate(&self) -> Result<()> {
        let invalid = |message: String| LiveError::Config {
            path: self.path.clone(),
            message,
        };
        let positive = |name: &str, value: f64| {
            finite::positive(name, value).map_err(|e| invalid(e.to_string()))
        };
        if self.uses_sim() && !self.lab.contains_key("sim") {
            return Err(invalid("a `sim` device needs a [sim] section".into()));
        }
        if self.calibration.startup == StartupCalibration::Sim && !self.devices.all_sim() {
            return Err(invalid(
                "calibration.startup = \"sim\" needs the simulated tracker and robot".into(),
            ));
        }
        let s = &self.safety;
        positive("safety.fresh_tracking_ms", s.fresh_tracking_ms)?;
        positive("safety.fresh_wall_ms", s.fresh_wall_ms)?;
        s.marker_error_watch
            .validate()
            .map_err(|e| invalid(format!("safety.marker_error_watch: {e}")))?;
        self.navigation
            .patient_motion
            .validate()
            .map_err(|e| invalid(format!("navigation.patient_motion: {e}")))?;
        positive("safety.environment_max_age_h", s.environment_max_age_h)?;
        positive("safety.verification_max_age_h", s.verification_max_age_h)?;
        if !s.verification_limits().is_valid() {
            return Err(invalid(
                "safety.verification_fre_max_mm and verification_tre_max_mm must be > 0".into(),
            ));
        }
        if let SlicerConfig::Openigtlink { bind, .. } = self.devices.slicer {
            let a = &self.slicer_access;
            if !bind.is_loopback() && a.allowed_peers.is_empty() {
                return Err(invalid(format!(
                    "slicer.bind = \"{bind}\" reaches other machines: name the Slicer PC in slicer.allowed_peers"
                )));
            }
            if a.max_peers == 0 || a.max_queued_bytes == 0 {
                return Err(invalid(
                    "slicer.max_peers and slicer.max_queued_bytes must be > 0".into(),
                ));
            }
        }
        if !self.navigation.tool_length_mm.is_finite() {
            return Err(invalid("navigation.tool_length_mm must be finite".into()));
        }
        // The envelope's own checks, over no model (its limits do not depend on it).
        Envelope::new(
            self.envelope.clone(),
            Vec::<Cuboid>::new(),
            self.navigation.tool_length_mm,
        )
        .map_err(|e| invalid(e.to_string()))?;
        if self.navigation.device_names.status.is_some()
            || self.navigation.device_names.go.is_some()
        {
            return Err(invalid("navigation.device_names: the STATUS and the go are navigation.status_name and go_name".into()));
        }
        self.navigation
            .device_names()
            .validate()
            .map_err(|e| invalid(format!("navigation device names: {e}")))?;
        Ok(())
    }

    /// The Slicer link.
    pub fn slicer(&self) -> &SlicerConfig {
        &self.devices.slicer
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::net::Ipv4Addr;

    const LIVE_DEVICES: &str = "[tracker]\nkind = \"natnet\"\nserver = \"10.0.0.1\"\n\
        local_address = \"10.0.0.2\"\n[robot]\nkind = \"kukavarproxy\"\nhost = \"10.0.0.3\"\n";
    const CALIBRATION: &str = "[calibration]\nstartup = \"files\"\nenvironment = \"e.csv\"\n\
        reference = \"r.csv\"\nstylus = \"s.csv\"\n";

    fn parse(slicer: &str) -> Result<LiveConfig> {
        LiveConfig::parse(
            &format!(
                "{LIVE_DEVICES}[slicer]\nkind = \"openigtlink\"\nport = 0\n{slicer}{CALIBRATION}"
            ),
            Path::new("."),
        )
    }

    /// A shipped configuration, as shipped.
    pub(crate) fn shipped(name: &str) -> LiveConfig {
        LiveConfig::load(
            &Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../config")
                .join(name),
        )
        .unwrap()
    }

    #[test]
    fn the_slicer_server_binds_loopback_unless_told_and_other_machines_must_be_named() {
        let cfg = parse("").unwrap();
        assert_eq!(
            cfg.slicer(),
            &SlicerConfig::Openigtlink {
                bind: Ipv4Addr::LOCALHOST,
                port: 0
            }
        );
        assert_eq!(cfg.slicer_access, SlicerAccess::default());
        let e = parse("bind = \"0.0.0.0\"\n").unwrap_err().to_string();
        assert!(e.contains("allowed_peers"), "{e}");
        let cfg = parse(
            "bind = \"192.0.2.20\"\nallowed_peers = [\"192.0.2.40\"]\nmax_peers = 1\nmax_queued_bytes = 4096\n",
        )
        .unwrap();
        let limits = cfg.slicer_access.limits();
        assert_eq!(
            limits.allowed_peers,
            ["192.0.2.40".parse::<IpAddr>().unwrap()]
        );
        assert_eq!((limits.max_peers, limits.max_queued_bytes), (1, 4096));
        assert!(parse("max_peers = 0\n").is_err());
        let e = parse("allowed_peer = []\n").unwrap_err().to_string();
        assert!(e.contains("allowed_peer"), "{e}");
    }

    #[test]
    fn the_shipped_configurations_let_no_other_machine_drive_the_robot() {
        for name in ["live-lab.toml", "live-sim.toml"] {
            let cfg = shipped(name);
            let SlicerConfig::Openigtlink { bind, .. } = *cfg.slicer() else {
                panic!("{name}: no Slicer server");
            };
            assert!(!bind.is_unspecified(), "{name} binds {bind}");
            assert!(
                bind.is_loopback() || !cfg.slicer_access.allowed_peers.is_empty(),
                "{name}"
            );
            assert!(!cfg.safety.accept_calibration_from_slicer, "{name}");
            assert!(cfg.safety.hold_on_slicer_loss, "{name}");
        }
        let lab = shipped("live-lab.toml");
        // The stall timeout as shipped: three frame periods of the configured rate.
        let TrackerConfig::Natnet(n) = &lab.devices.tracker else {
            panic!("live-lab.toml: not NatNet");
        };
        assert_eq!((n.frame_rate_hz, n.timeout_ms), (100.0, 30));
        assert_eq!(lab.safety.fresh_wall_ms, DEFAULT_FRESH_WALL_MS);
        assert!(
            lab.slicer_access
                .allowed_peers
                .iter()
                .all(|p| !p.is_unspecified() && !p.is_loopback()),
            "the lab names the Slicer PC: {:?}",
            lab.slicer_access.allowed_peers
        );
    }
}
