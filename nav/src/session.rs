//! A live session built from a [`LiveConfig`]: the devices it names (simulated in process or
//! the lab's), the start-up calibration (files or the simulated lab's procedures), the
//! optional recording, and the paced step loop of `navtwin live`.

use crate::config::{LiveConfig, StartupCalibration};
use crate::error::{LiveError, Result};
use crate::recording::{LoopbackSim, Recorded};
use crate::service::{Kr6Reach, NavigationService, ServiceSettings, StepReport};
use navtwin_core::{CalibrationSet, DeviceError, Pose, Robot, SlicerLink, Tracker, Verification};
use navtwin_devices::calibration_files::{read_calibration, write_calibration};
use navtwin_devices::openigtlink::IgtlSlicerLink;
use navtwin_devices::record::{Device, FileDigest, Header, Recorder, SharedRecorder, Tap};
use navtwin_lab::device_set::{DeviceSet, RobotConfig, SlicerConfig, TrackerConfig};
use navtwin_lab::world::{SharedSimRobot, SimLab, StartupReport, WallClockRobot};
use std::fs::File;
use std::io::BufWriter;
use std::net::{SocketAddr, SocketAddrV4};
use std::path::Path;
use std::time::{Duration, Instant};

/// Longest a session's end waits for the robot to acknowledge its stop.
pub const HALT_TIMEOUT: Duration = Duration::from_secs(2);

/// A running session.
pub struct Session {
    /// The service.
    pub service: NavigationService,
    /// The simulated lab, when a device is simulated.
    pub sim: Option<SimLab>,
    /// The in-process robot, when both tracker and robot are simulated (tests read its truth).
    pub sim_robot: Option<SharedSimRobot>,
    /// The Slicer link's bound address.
    pub slicer_addr: Option<SocketAddr>,
    /// What the simulated start-up calibration measured.
    pub startup: Option<StartupReport>,
    recorder: Option<SharedRecorder<BufWriter<File>>>,
    _loopback: Option<LoopbackSim>,
    pace_hz: Option<f64>,
}

fn device(device: &'static str) -> impl Fn(navtwin_core::DeviceError) -> LiveError {
    move |source| LiveError::Device { device, source }
}

/// Reads a verification file (`verification.toml`, docs/live.md); a file that does not
/// parse, or whose `passed` flag is not the verdict of its errors and band, is refused.
pub fn load_verification(path: &Path) -> Result<Verification> {
    let err = |message: String| LiveError::Config {
        path: path.to_owned(),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
    let v: Verification = toml::from_str(&text).map_err(|e| err(e.to_string()))?;
    if !v.is_consistent() {
        return Err(err(format!(
            "passed = {} is not the verdict of FRE {} mm and TRE {} mm against the band {:?}",
            v.passed, v.fre_mm, v.tre_mm, v.thresholds
        )));
    }
    Ok(v)
}

/// Writes a verification file (creating its folder).
pub fn save_verification(path: &Path, v: &Verification) -> Result<()> {
    let err = |message: String| LiveError::Config {
        path: path.to_owned(),
        message,
    };
    let text = toml::to_string(v).map_err(|e| err(e.to_string()))?;
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| err(e.to_string()))?;
    }
    std::fs::write(
        path,
        format!(
            "# navtwin: tracker-calibration verification on the mock-up (docs/live.md)\n{text}"
        ),
    )
    .map_err(|e| err(e.to_string()))
}

/// Loads the calibration files that exist; a corrupt file is refused.
pub fn load_calibration(cfg: &LiveConfig) -> Result<CalibrationSet> {
    let c = &cfg.calibration;
    let read = |p: &Path| -> Result<Option<Pose>> {
        if p.exists() {
            Ok(Some(read_calibration(p)?))
        } else {
            Ok(None)
        }
    };
    let verification = c.verification_file();
    Ok(CalibrationSet {
        r_t_k: read(&c.environment)?,
        mi_t_m: read(&c.reference)?,
        i_t_u: read(&c.stylus)?,
        verification: verification
            .exists()
            .then(|| load_verification(&verification))
            .transpose()?,
    })
}

/// Writes a calibration's known links and its verification to the configured files.
pub fn save_calibration(cfg: &LiveConfig, cal: &CalibrationSet) -> Result<()> {
    let c = &cfg.calibration;
    for (path, pose) in [
        (&c.environment, cal.r_t_k),
        (&c.reference, cal.mi_t_m),
        (&c.stylus, cal.i_t_u),
    ] {
        if let Some(p) = pose {
            if let Some(dir) = path.parent() {
                std::fs::create_dir_all(dir).map_err(|e| LiveError::Config {
                    path: dir.to_owned(),
                    message: e.to_string(),
                })?;
            }
            write_calibration(path, &p)?;
        }
    }
    if let Some(v) = &cal.verification {
        save_verification(&c.verification_file(), v)?;
    }
    Ok(())
}

/// The service settings of a configuration.
pub fn settings(cfg: &LiveConfig) -> ServiceSettings {
    let save = cfg.calibration.save;
    ServiceSettings {
        navigation: cfg.navigation.clone(),
        safety: cfg.safety,
        reference_file: save.then(|| cfg.calibration.reference.clone()),
        stylus_file: save.then(|| cfg.calibration.stylus.clone()),
    }
}

impl Session {
    /// Opens the devices, calibrates, and builds the service; `record` starts a recording
    /// (its header without the configuration file's digest: see
    /// [`Session::from_config_file`]).
    pub fn from_config(cfg: &LiveConfig, record: Option<&Path>) -> Result<Self> {
        Self::from_config_file(cfg, None, record)
    }

    /// [`Session::from_config`] of the configuration read from `config_file`, whose SHA-256
    /// a recording's header keeps beside the calibration files'.
    pub fn from_config_file(
        cfg: &LiveConfig,
        config_file: Option<&Path>,
        record: Option<&Path>,
    ) -> Result<Self> {
        let sim = match &cfg.sim {
            Some(s) if cfg.uses_sim() => Some(SimLab::new(s)?),
            _ => None,
        };
        let (startup, calibration) = match cfg.calibration.startup {
            StartupCalibration::Files => (None, load_calibration(cfg)?),
            StartupCalibration::Sim => {
                let lab = sim.as_ref().ok_or_else(|| LiveError::Config {
                    path: "[sim]".into(),
                    message: "calibration.startup = \"sim\" needs a [sim] section".into(),
                })?;
                let report = lab.calibrate()?;
                // Saved, the session uses what the files hold (as a restart or a replay
                // will: reading re-orthonormalises the rotation in the last digits).
                let c = if cfg.calibration.save {
                    save_calibration(cfg, &report.calibration)?;
                    load_calibration(cfg)?
                } else {
                    report.calibration
                };
                (Some(report), c)
            }
        };
        // After the start-up calibration: the header has the files the session starts from.
        let recorder = record
            .map(|p| {
                Recorder::create(p, &recording_header(cfg, config_file)?).map(SharedRecorder::new)
            })
            .transpose()?;
        let tap = recorder.as_ref().map(SharedRecorder::tap);
        // A recording holds what the wires delivered: simulated devices go on loopback.
        let (loopback, devices) = match (&tap, sim.as_ref()) {
            (Some(_), Some(lab)) => {
                let (l, d) = LoopbackSim::start(&cfg.devices, lab)?;
                (Some(l), d)
            }
            _ => (None, cfg.devices.clone()),
        };
        let mut sim_robot = None;
        let (tracker, robot): (Box<dyn Tracker + Send>, Box<dyn Robot + Send>) =
            match (&devices.tracker, &devices.robot, sim.as_ref()) {
                (TrackerConfig::Sim, RobotConfig::Sim, Some(lab)) => {
                    let (t, r) = lab.devices()?;
                    sim_robot = Some(r.clone());
                    (Box::new(t), Box::new(r))
                }
                (_, _, lab) => (
                    open_tracker(&devices, lab, tap.as_ref())?,
                    open_robot(&devices, lab, tap.as_ref())?,
                ),
            };
        let (slicer, slicer_addr): (Option<Box<dyn SlicerLink + Send>>, _) =
            match &cfg.devices.slicer {
                SlicerConfig::None => (None, None),
                SlicerConfig::Openigtlink { bind, port } => {
                    let mut link = IgtlSlicerLink::serve_with(
                        SocketAddrV4::new(*bind, *port).into(),
                        cfg.slicer_access.limits(),
                    )
                    .map_err(|e| device("slicer")(e.into()))?;
                    if let Some(t) = &tap {
                        link.set_tap(t.clone());
                    }
                    let addr = link.local_addr();
                    (Some(Box::new(link)), addr)
                }
            };
        let (tracker, robot, slicer) = match &tap {
            None => (tracker, robot, slicer),
            Some(t) => (
                Box::new(Recorded::new(Device::Tracker, tracker, t.clone()))
                    as Box<dyn Tracker + Send>,
                Box::new(Recorded::new(Device::Robot, robot, t.clone())) as Box<dyn Robot + Send>,
                slicer.map(|s| {
                    Box::new(Recorded::new(Device::Slicer, s, t.clone()))
                        as Box<dyn SlicerLink + Send>
                }),
            ),
        };
        let pace_hz = match (&devices.tracker, &cfg.sim) {
            (TrackerConfig::Sim, Some(s)) if s.pace => Some(tracker.frame_rate_hz()),
            _ => None,
        };
        let reach = Kr6Reach::load()?;
        let service = NavigationService::new(
            tracker,
            robot,
            slicer,
            Box::new(reach),
            calibration,
            settings(cfg),
        );
        Ok(Self {
            service,
            sim,
            sim_robot,
            slicer_addr,
            startup,
            recorder,
            _loopback: loopback,
            pace_hz,
        })
    }

    /// Steps until `duration_s` has passed (forever when `None`) or `on_step` says stop;
    /// an in-process simulated tracker is paced at its frame rate in wall-clock time. A
    /// session that fails (its recording cannot be written) stops the robot before it
    /// returns the error; the caller stops it at a normal end ([`Session::halt`]).
    pub fn run(
        &mut self,
        duration_s: Option<f64>,
        on_step: impl FnMut(&StepReport) -> bool,
    ) -> Result<()> {
        let result = self.steps(duration_s, on_step);
        if let Err(e) = &result {
            match self.halt(HALT_TIMEOUT) {
                Ok(after) => tracing::error!(error = %e, ?after, "session failed: robot stopped"),
                Err(stop) => {
                    tracing::error!(error = %e, %stop, "session failed: robot stop NOT acknowledged")
                }
            }
        }
        result
    }

    /// Stops the robot at the session's end (its duration over, a signal, an error) and
    /// waits, at most `timeout`, for the robot to acknowledge, asking again every 20 ms: a
    /// motion must not go on once nobody watches the tracking. How long the acknowledgement
    /// took, or the robot's last answer when none came in time.
    pub fn halt(&mut self, timeout: Duration) -> std::result::Result<Duration, DeviceError> {
        let start = Instant::now();
        loop {
            match self.service.stop_robot() {
                Ok(()) => return Ok(start.elapsed()),
                Err(e) if start.elapsed() >= timeout => return Err(e),
                Err(_) => std::thread::sleep(Duration::from_millis(20)),
            }
        }
    }

    fn steps(
        &mut self,
        duration_s: Option<f64>,
        mut on_step: impl FnMut(&StepReport) -> bool,
    ) -> Result<()> {
        let start = Instant::now();
        let end = duration_s.map(|d| start + Duration::from_secs_f64(d.max(0.0)));
        let mut n: u32 = 0;
        while end.is_none_or(|e| Instant::now() < e) {
            let report = self.service.step();
            if !on_step(&report) || report.ended {
                break;
            }
            n = n.saturating_add(1);
            if let Some(hz) = self.pace_hz {
                let due = start + Duration::from_secs_f64(f64::from(n) / hz);
                let now = Instant::now();
                if due > now {
                    std::thread::sleep(due - now);
                }
            }
            // Flushed every step: a session killed between steps leaves whole records.
            if let Some(r) = &self.recorder {
                r.flush()?;
                if let Some(e) = r.take_error() {
                    return Err(e.into());
                }
            }
        }
        self.flush()
    }

    /// Flushes the recording and `fsync`s it (also done when the session is dropped).
    pub fn flush(&self) -> Result<()> {
        if let Some(r) = &self.recorder {
            r.sync()?;
        }
        Ok(())
    }
}

/// A recording's header: navtwin's version, the wall clock now, and the SHA-256 of the
/// configuration file and of each calibration file that exists (roles `config`,
/// `environment`, `reference`, `stylus`, `verification`).
pub fn recording_header(
    cfg: &LiveConfig,
    config_file: Option<&Path>,
) -> std::result::Result<Header, navtwin_devices::record::RecordError> {
    let c = &cfg.calibration;
    let verification = c.verification_file();
    let mut files = Vec::new();
    for (role, path) in config_file.map(|p| ("config", p)).into_iter().chain([
        ("environment", c.environment.as_path()),
        ("reference", c.reference.as_path()),
        ("stylus", c.stylus.as_path()),
        ("verification", verification.as_path()),
    ]) {
        files.extend(FileDigest::of_file(role, path)?);
    }
    Ok(Header::new(env!("CARGO_PKG_VERSION"), files))
}

/// The tracker of `devices`: the live one it names, or the simulated world's.
fn open_tracker(
    devices: &DeviceSet,
    lab: Option<&SimLab>,
    tap: Option<&Tap>,
) -> Result<Box<dyn Tracker + Send>> {
    if let Some(t) = devices.tracker.open(tap) {
        return Ok(t);
    }
    Ok(Box::new(sim_world(lab)?.tracker()?))
}

/// The robot of `devices`: the live one it names, or the simulated world's on wall-clock time.
fn open_robot(
    devices: &DeviceSet,
    lab: Option<&SimLab>,
    tap: Option<&Tap>,
) -> Result<Box<dyn Robot + Send>> {
    if let Some(r) = devices.robot.open(tap) {
        return Ok(r);
    }
    Ok(Box::new(WallClockRobot::new(sim_world(lab)?.robot()?)))
}

fn sim_world(lab: Option<&SimLab>) -> Result<&SimLab> {
    lab.ok_or_else(|| LiveError::Config {
        path: "[sim]".into(),
        message: "a `sim` device needs a [sim] section".into(),
    })
}
