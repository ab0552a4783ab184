//! A live session built from a [`LiveConfig`]: the devices it names (the lab's over their
//! wires, or simulated ones from whoever links a simulator: [`SimDevices`]), the start-up
//! calibration (files or the simulated lab's procedures), the optional recording, and the
//! paced step loop of `navtwin live`.

use crate::config::{LiveConfig, StartupCalibration};
use crate::error::{LiveError, Result};
use crate::kinematics::Kr6Reach;
use crate::recording::{Recorded, RecordedClock};
use crate::service::{NavigationService, ServiceSettings, StepReport, VerificationBinding};
use navtwin_core::{
    CalibrationSet, DeviceError, DeviceErrorKind, Pose, Robot, SlicerLink, Tracker, Verification,
};
use navtwin_devices::calibration_files::{read_calibration, write_calibration};
use navtwin_devices::clock::{SystemClock, unix_now_s};
use navtwin_devices::device_set::{DeviceSections, RobotConfig, SlicerConfig, TrackerConfig};
use navtwin_devices::kukavarproxy::PolledRobot;
use navtwin_devices::openigtlink::IgtlSlicerLink;
use navtwin_devices::record::{
    Device, FileDigest, Header, Recorder, SharedRecorder, Tap, sha256_hex,
};
use std::fs::File;
use std::io::BufWriter;
use std::net::{SocketAddr, SocketAddrV4, UdpSocket};
use std::path::Path;
use std::time::{Duration, Instant};

/// Longest a session's end waits for the robot to acknowledge its stop.
pub const HALT_TIMEOUT: Duration = Duration::from_secs(2);

/// The simulated devices behind a configuration's `kind = "sim"` tracker or robot, from
/// whoever links a simulator (navtwin-lab's simulated lab, wired by the CLI): the service
/// takes them through core's traits like the lab's own, as PlusLib's device factory
/// registers devices it does not own.
pub trait SimDevices {
    /// The start-up calibration measured on the simulated lab (`calibration.startup = "sim"`).
    fn calibrate(&self) -> Result<CalibrationSet>;
    /// The simulated tracker and robot in process, in one world on one clock.
    fn tracker_and_robot(&self) -> Result<(Box<dyn Tracker + Send>, Box<dyn Robot + Send>)>;
    /// The simulated tracker alone (beside a robot over its wire).
    fn tracker(&self) -> Result<Box<dyn Tracker + Send>>;
    /// The simulated robot alone, on wall-clock time (beside a tracker over its wire).
    fn robot(&self) -> Result<Box<dyn Robot + Send>>;
    /// Serves the simulated devices of `devices` on loopback wires (a recorded session
    /// holds what the wires delivered).
    fn on_loopback(&self, devices: &DeviceSections) -> Result<Loopback>;
    /// Whether the in-process tracker is paced at its frame rate in wall-clock time.
    fn paced(&self) -> bool;
}

/// The loopback wires of a recorded session's simulated devices
/// ([`SimDevices::on_loopback`]).
pub struct Loopback {
    /// The servers; they stop when dropped.
    pub servers: Box<dyn std::any::Any + Send>,
    /// The sections that reach them (a wire device's unchanged).
    pub devices: DeviceSections,
    /// The NatNet tracker's data socket, bound before the emulator sends to it (the
    /// section's `data_port` is its port): the tracker receives on it, so the port is
    /// never released for another process to take between the two.
    pub tracker_data: Option<UdpSocket>,
}

/// A running session.
pub struct Session {
    /// The service.
    pub service: NavigationService,
    /// The Slicer link's bound address.
    pub slicer_addr: Option<SocketAddr>,
    recorder: Option<SharedRecorder<BufWriter<File>>>,
    _loopback: Option<Box<dyn std::any::Any + Send>>,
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

/// Writes a verification file (creating its folder) as it is: a verification that is not
/// bound to a reference file ([`Verification::reference_sha256`] `None`) is written so, and
/// a session refuses it; [`save_calibration`] binds it first.
pub fn save_verification(path: &Path, v: &Verification) -> Result<()> {
    if v.reference_sha256.is_none() {
        tracing::warn!(
            file = %path.display(),
            "verification saved without its reference file's SHA-256: a session will refuse it"
        );
    }
    let err = |message: String| LiveError::Config {
        path: path.to_owned(),
        message,
    };
    let text = toml::to_string(v).map_err(|e| err(e.to_string()))?;
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| err(e.to_string()))?;
    }
    navtwin_devices::calibration_files::write_text(
        path,
        &format!(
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

/// SHA-256 of a file, `None` when it does not exist.
pub fn file_sha256(path: &Path) -> Result<Option<[u8; 32]>> {
    Ok(FileDigest::of_file("reference", path)?.map(|d| d.sha256))
}

/// How the verification of `cal` (read from `cfg`'s files) stands to the reference file in
/// use at `now_unix_s`: bound to that file's SHA-256 and at most
/// `safety.verification_max_age_h` old, or refused with the reason. Unchecked without a
/// verification or without a reference file (nothing to bind: the service refuses then
/// for the missing link or verification).
pub fn verification_binding(
    cfg: &LiveConfig,
    cal: &CalibrationSet,
    now_unix_s: u64,
) -> Result<VerificationBinding> {
    let c = &cfg.calibration;
    let (Some(v), Some(digest)) = (cal.verification, file_sha256(&c.reference)?) else {
        return Ok(VerificationBinding::Unchecked);
    };
    let file = c.verification_file();
    let (vf, rf) = (file.display(), c.reference.display());
    let Some(recorded) = v.reference_sha256 else {
        return Ok(VerificationBinding::Refused(format!(
            "{vf} names no reference file (no reference_sha256): verify the tracker calibration again"
        )));
    };
    if recorded != digest {
        return Ok(VerificationBinding::Refused(format!(
            "{vf} was measured with another reference file (SHA-256 {}…; {rf} is {}…): verify the tracker calibration again",
            &sha256_hex(&recorded)[..12],
            &sha256_hex(&digest)[..12]
        )));
    }
    Ok(by_age(
        &vf.to_string(),
        v.when_unix_s,
        now_unix_s,
        ("verification_max_age_h", cfg.safety.verification_max_age_h),
        "verify the tracker calibration again",
    ))
}

/// A dated file's standing at `now_unix_s`: usable until `when_unix_s` plus the maximum
/// age (`(key, hours)` of `[safety]`), refused when older or dated more than a minute in
/// the future (a clock set wrong), saying what to do (`again`).
fn by_age(
    what: &str,
    when_unix_s: u64,
    now_unix_s: u64,
    (key, max_age_h): (&str, f64),
    again: &str,
) -> VerificationBinding {
    let expires_unix_s = when_unix_s.saturating_add((max_age_h * 3600.0) as u64);
    if now_unix_s > expires_unix_s {
        return VerificationBinding::Refused(format!(
            "{what} is {:.1} h old (safety.{key} = {max_age_h}): {again}",
            now_unix_s.saturating_sub(when_unix_s) as f64 / 3600.0,
        ));
    }
    if when_unix_s > now_unix_s.saturating_add(60) {
        return VerificationBinding::Refused(format!(
            "{what} is dated in the future (when_unix_s = {when_unix_s}): check the clocks, then {again}"
        ));
    }
    VerificationBinding::Valid { expires_unix_s }
}

/// `environment.toml`: when the robot registration in the environment file was measured,
/// and that file's SHA-256 (hex), so that a session uses `R_T_K` only while it is the one
/// measured and recent (docs/live.md).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvironmentRecord {
    /// When `R_T_K` was measured (s since the Unix epoch).
    pub when_unix_s: u64,
    /// SHA-256 of the environment file as written (hex).
    pub environment_sha256: String,
}

/// Dates and binds the environment file just written: a record that already names this
/// file's digest keeps its date (the same `R_T_K` written again), another gets now.
fn record_environment(cfg: &LiveConfig) -> Result<()> {
    let c = &cfg.calibration;
    let Some(digest) = file_sha256(&c.environment)? else {
        return Ok(());
    };
    let path = c.environment_record();
    let err = |message: String| LiveError::Config {
        path: path.clone(),
        message,
    };
    let same = std::fs::read_to_string(&path)
        .ok()
        .and_then(|t| toml::from_str::<EnvironmentRecord>(&t).ok())
        .is_some_and(|r| r.environment_sha256 == sha256_hex(&digest));
    if same {
        return Ok(());
    }
    let record = EnvironmentRecord {
        when_unix_s: unix_now_s(),
        environment_sha256: sha256_hex(&digest),
    };
    let text = toml::to_string(&record).map_err(|e| err(e.to_string()))?;
    navtwin_devices::calibration_files::write_text(
        &path,
        &format!(
            "# navtwin: when R_T_K was measured, and its file's SHA-256 (docs/live.md)\n{text}"
        ),
    )
    .map_err(|e| err(e.to_string()))
}

/// How the environment file in use stands to its record at `now_unix_s`: named by its
/// SHA-256 and at most `safety.environment_max_age_h` old, or refused with the reason.
/// Unchecked without an environment file (the chain's refusal names the missing link).
pub fn environment_binding(cfg: &LiveConfig, now_unix_s: u64) -> Result<VerificationBinding> {
    let c = &cfg.calibration;
    let Some(digest) = file_sha256(&c.environment)? else {
        return Ok(VerificationBinding::Unchecked);
    };
    let path = c.environment_record();
    let (rf, ef) = (path.display(), c.environment.display());
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(VerificationBinding::Refused(format!(
            "R_T_K: {rf} is missing (when {ef} was measured, and its SHA-256): register the robot again (navtwin calibrate robot)"
        )));
    };
    let record: EnvironmentRecord = toml::from_str(&text).map_err(|e| LiveError::Config {
        path: path.clone(),
        message: e.to_string(),
    })?;
    if record.environment_sha256 != sha256_hex(&digest) {
        return Ok(VerificationBinding::Refused(format!(
            "R_T_K: {ef} is not the file {rf} dates (SHA-256 {}…, recorded {}…): register the robot again",
            &sha256_hex(&digest)[..12],
            record.environment_sha256.get(..12).unwrap_or("?")
        )));
    }
    Ok(by_age(
        &format!("R_T_K: {ef}"),
        record.when_unix_s,
        now_unix_s,
        ("environment_max_age_h", cfg.safety.environment_max_age_h),
        "register the robot again (navtwin calibrate robot)",
    ))
}

/// Writes a calibration's known links and its verification to the configured files. The
/// verification is bound to the reference file as written (its SHA-256 recorded; without a
/// reference file it stays unbound) and dated now if it has no date.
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
    if cal.r_t_k.is_some() {
        record_environment(cfg)?;
    }
    if let Some(mut v) = cal.verification {
        if v.when_unix_s == 0 {
            v.when_unix_s = unix_now_s();
        }
        if let Some(digest) = file_sha256(&c.reference)? {
            v = v.bound_to(digest);
        }
        save_verification(&c.verification_file(), &v)?;
    }
    Ok(())
}

/// The service settings of a configuration.
pub fn settings(cfg: &LiveConfig) -> ServiceSettings {
    let save = cfg.calibration.save;
    ServiceSettings {
        navigation: cfg.navigation.clone(),
        safety: cfg.safety,
        envelope: cfg.envelope.clone(),
        reference_file: save.then(|| cfg.calibration.reference.clone()),
        stylus_file: save.then(|| cfg.calibration.stylus.clone()),
        phantom: crate::service::PhantomSource::of(&cfg.calibration),
    }
}

impl Session {
    /// Opens the devices, calibrates, and builds the service; `record` starts a recording
    /// (its header without the configuration file's digest: see
    /// [`Session::from_config_file`]); `sim` provides the simulated devices the
    /// configuration names (none: every device is on its wire).
    pub fn from_config(
        cfg: &LiveConfig,
        record: Option<&Path>,
        sim: Option<&dyn SimDevices>,
    ) -> Result<Self> {
        Self::from_config_file(cfg, None, record, sim)
    }

    /// [`Session::from_config`] of the configuration read from `config_file`, whose SHA-256
    /// a recording's header keeps beside the calibration files'.
    pub fn from_config_file(
        cfg: &LiveConfig,
        config_file: Option<&Path>,
        record: Option<&Path>,
        sim: Option<&dyn SimDevices>,
    ) -> Result<Self> {
        let sim = sim.filter(|_| cfg.uses_sim());
        let (calibration, from_files) = match cfg.calibration.startup {
            StartupCalibration::Files => (load_calibration(cfg)?, true),
            StartupCalibration::Sim => {
                let lab = sim.ok_or_else(|| LiveError::Config {
                    path: "[sim]".into(),
                    message: "calibration.startup = \"sim\" needs a [sim] section".into(),
                })?;
                let measured = lab.calibrate()?;
                // Saved, the session uses what the files hold (as a restart or a replay
                // will: reading re-orthonormalises the rotation in the last digits).
                let c = if cfg.calibration.save {
                    save_calibration(cfg, &measured)?;
                    load_calibration(cfg)?
                } else {
                    measured
                };
                (c, cfg.calibration.save)
            }
        };
        // A verification read from a file must be the reference file's, and recent.
        let binding = if from_files {
            verification_binding(cfg, &calibration, unix_now_s())?
        } else {
            VerificationBinding::Unchecked
        };
        if let VerificationBinding::Refused(why) = &binding {
            tracing::warn!(%why, "tracker-calibration verification refused: no target will be commanded");
        }
        let environment = if from_files {
            environment_binding(cfg, unix_now_s())?
        } else {
            VerificationBinding::Unchecked
        };
        if let VerificationBinding::Refused(why) = &environment {
            tracing::warn!(%why, "robot registration refused: no target will be commanded");
        }
        // After the start-up calibration: the header has the files the session starts from.
        let recorder = record
            .map(|p| {
                Recorder::create(p, &recording_header(cfg, config_file)?).map(SharedRecorder::new)
            })
            .transpose()?;
        let tap = recorder.as_ref().map(SharedRecorder::tap);
        // A recording holds what the wires delivered: simulated devices go on loopback.
        let (loopback, devices, tracker_data) = match (&tap, sim) {
            (Some(_), Some(lab)) => {
                let l = lab.on_loopback(&cfg.devices)?;
                (Some(l.servers), l.devices, l.tracker_data)
            }
            _ => (None, cfg.devices.clone(), None),
        };
        let (tracker, robot): (Box<dyn Tracker + Send>, Box<dyn Robot + Send>) =
            match (&devices.tracker, &devices.robot, sim) {
                (TrackerConfig::Sim, RobotConfig::Sim, Some(lab)) => lab.tracker_and_robot()?,
                (_, _, lab) => (
                    open_tracker(&devices, tracker_data, lab, tap.as_ref())?,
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
        let pace_hz = match (&devices.tracker, sim) {
            (TrackerConfig::Sim, Some(s)) if s.paced() => Some(tracker.frame_rate_hz()),
            _ => None,
        };
        let reach = Kr6Reach::load()?;
        let mut service = NavigationService::new(
            tracker,
            robot,
            slicer,
            Box::new(reach),
            calibration,
            settings(cfg),
        )?;
        // A recorded session records its clock's readings too: the replay decides on them.
        if let Some(t) = &tap {
            let clock = RecordedClock::new(Box::new(SystemClock::default()), t.clone());
            service = service.with_clock(Box::new(clock));
        }
        service.bind_verification(binding);
        service.bind_environment(environment);
        Ok(Self {
            service,
            slicer_addr,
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

/// The tracker of `devices`: the wire one it names (a NatNet one receiving on `data` when
/// given), or the simulated one.
fn open_tracker(
    devices: &DeviceSections,
    data: Option<UdpSocket>,
    lab: Option<&dyn SimDevices>,
    tap: Option<&Tap>,
) -> Result<Box<dyn Tracker + Send>> {
    if let (TrackerConfig::Natnet(n), Some(data)) = (&devices.tracker, data) {
        return Ok(Box::new(n.open_on(data, tap)));
    }
    if let Some(t) = devices.tracker.open(tap) {
        return Ok(t);
    }
    sim_world(lab)?.tracker()
}

/// The robot of `devices`: the wire one it names, or the simulated one on wall-clock time.
fn open_robot(
    devices: &DeviceSections,
    lab: Option<&dyn SimDevices>,
    tap: Option<&Tap>,
) -> Result<Box<dyn Robot + Send>> {
    if let Some(r) = devices.robot.open(tap) {
        // The robot's reads off the loop (issue 32.3), one per step: the heartbeat still
        // follows the loop. A recorded session reads in the loop, so that its replay
        // consumes the same replies at the same steps.
        if tap.is_some() {
            return Ok(r);
        }
        let polled = PolledRobot::spawn(r).map_err(|e| LiveError::Device {
            device: "robot",
            source: DeviceError::new(DeviceErrorKind::Io, format!("robot state thread: {e}")),
        })?;
        return Ok(Box::new(polled));
    }
    sim_world(lab)?.robot()
}

fn sim_world(lab: Option<&dyn SimDevices>) -> Result<&dyn SimDevices> {
    lab.ok_or_else(|| LiveError::Config {
        path: "[sim]".into(),
        message: "a `sim` device needs a [sim] section".into(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use navtwin_core::VerificationThresholds;

    fn config(dir: &Path) -> LiveConfig {
        LiveConfig::parse(
            "[tracker]\nkind = \"natnet\"\nserver = \"10.0.0.1\"\nlocal_address = \"10.0.0.2\"\n\
             [robot]\nkind = \"kukavarproxy\"\nhost = \"10.0.0.3\"\n\
             [calibration]\nstartup = \"files\"\nenvironment = \"e.csv\"\n\
             reference = \"reference_calib_trans.csv\"\nstylus = \"s.csv\"\n",
            dir,
        )
        .unwrap()
    }

    fn calibration(mi_x: f64, when_unix_s: u64) -> CalibrationSet {
        CalibrationSet {
            r_t_k: Some(Pose::identity()),
            mi_t_m: Some(Pose::from_translation(Vector3::new(mi_x, 0.0, 0.0))),
            i_t_u: None,
            verification: Some(Verification::judge(
                36,
                0.2,
                0.25,
                VerificationThresholds::default(),
                when_unix_s,
            )),
        }
    }

    #[test]
    fn save_calibration_binds_the_verification_to_the_reference_file_and_dates_it() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = config(dir.path());
        save_calibration(&cfg, &calibration(1.0, 0)).unwrap();
        let text = std::fs::read_to_string(cfg.calibration.verification_file()).unwrap();
        let digest = file_sha256(&cfg.calibration.reference).unwrap().unwrap();
        assert!(
            text.contains(&format!("reference_sha256 = \"{}\"", sha256_hex(&digest))),
            "{text}"
        );
        let loaded = load_calibration(&cfg).unwrap();
        let v = loaded.verification.unwrap();
        assert_eq!(v.reference_sha256, Some(digest));
        let now = unix_now_s();
        assert!(v.when_unix_s > 0 && v.when_unix_s <= now);
        assert!(matches!(
            verification_binding(&cfg, &loaded, now).unwrap(),
            VerificationBinding::Valid { expires_unix_s } if expires_unix_s == v.when_unix_s + 24 * 3600
        ));
    }

    #[test]
    fn a_verification_of_another_reference_file_or_too_old_or_unbound_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = config(dir.path());
        let now = unix_now_s();
        let refused = |why: &str| {
            let cal = load_calibration(&cfg).unwrap();
            match verification_binding(&cfg, &cal, now).unwrap() {
                VerificationBinding::Refused(said) => assert!(said.contains(why), "{said}"),
                other => panic!("not refused ({why}): {other:?}"),
            }
        };
        // Another Mi_T_M written over the reference file (a RefCalib saved, a file copied).
        save_calibration(&cfg, &calibration(1.0, now)).unwrap();
        write_calibration(
            &cfg.calibration.reference,
            &Pose::from_translation(Vector3::new(2.0, 0.0, 0.0)),
        )
        .unwrap();
        refused("measured with another reference file");
        // Bound, but measured 25 h ago.
        save_calibration(&cfg, &calibration(1.0, now - 25 * 3600)).unwrap();
        refused("25.0 h old");
        // Written without the binding.
        let unbound = calibration(1.0, now).verification.unwrap();
        save_verification(&cfg.calibration.verification_file(), &unbound).unwrap();
        refused("names no reference file");
        // Bound and recent: valid.
        save_calibration(&cfg, &calibration(1.0, now)).unwrap();
        let cal = load_calibration(&cfg).unwrap();
        assert!(matches!(
            verification_binding(&cfg, &cal, now).unwrap(),
            VerificationBinding::Valid { .. }
        ));
    }

    #[test]
    fn r_t_k_is_used_only_as_the_file_its_record_dates_and_while_recent() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = config(dir.path());
        let now = unix_now_s();
        let refused = |at: u64, why: &str| match environment_binding(&cfg, at).unwrap() {
            VerificationBinding::Refused(said) => assert!(said.contains(why), "{said}"),
            other => panic!("not refused ({why}): {other:?}"),
        };
        save_calibration(&cfg, &calibration(1.0, now)).unwrap();
        let record = cfg.calibration.environment_record();
        let first = std::fs::read_to_string(&record).unwrap();
        assert!(matches!(
            environment_binding(&cfg, now).unwrap(),
            VerificationBinding::Valid { expires_unix_s } if expires_unix_s >= now + 168 * 3600 - 5
        ));
        // The same R_T_K written again (another procedure's save) keeps its date.
        save_calibration(&cfg, &calibration(2.0, now)).unwrap();
        assert_eq!(std::fs::read_to_string(&record).unwrap(), first);
        // A week and a day later: too old.
        refused(
            now + 8 * 24 * 3600,
            "h old (safety.environment_max_age_h = 168)",
        );
        // Another R_T_K copied over the file, the record unchanged.
        write_calibration(
            &cfg.calibration.environment,
            &Pose::from_translation(Vector3::new(0.0, 3.0, 0.0)),
        )
        .unwrap();
        refused(now, "is not the file");
        // No record at all.
        std::fs::remove_file(&record).unwrap();
        refused(now, "is missing");
    }

    #[test]
    fn a_verification_file_keeps_its_reference_digest_through_a_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("verification.toml");
        let digest: [u8; 32] = std::array::from_fn(|i| (i * 9) as u8);
        let v = calibration(0.0, 1_797_156_000)
            .verification
            .unwrap()
            .bound_to(digest);
        save_verification(&path, &v).unwrap();
        assert_eq!(load_verification(&path).unwrap(), v);
        let text = std::fs::read_to_string(&path).unwrap();
        let hexed = sha256_hex(&digest);
        assert!(text.contains(&hexed), "{text}");
        std::fs::write(&path, text.replace(&hexed, &format!("zz{}", &hexed[2..]))).unwrap();
        assert!(load_verification(&path).is_err());
    }
}
