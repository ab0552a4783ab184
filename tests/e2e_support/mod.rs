//! Shared pieces of the end-to-end and fault tests: the simulated lab of
//! `config/live-sim.toml` with the calibration steps of the scenarios, a probe on the
//! simulated robot (its physical pose and every command it got), and the wire set-up
//! (Motive and KukaVarProxy emulators, NatNetTracker, KukaRobot, OpenIGTLink) on loopback.
#![allow(dead_code)] // each test binary uses part of it

use nalgebra::{Point3, Rotation3, Vector3};
use navtwin_core::CalibrationSet;
use navtwin_core::{DeviceError, MotionCommand, Pose, Robot, RobotState, Tracker, TrackerFrame};
use navtwin_devices::kukavarproxy::{
    ClientConfig, EmulatorConfig as KvpEmulatorConfig, EmulatorHandle, KukaRobot, KukaRobotConfig,
    KukaVarProxyEmulator,
};
use navtwin_devices::natnet::{EmulatorConfig, MotiveEmulator, NatNetConfig, NatNetTracker};
use navtwin_lab::device_set::SlicerConfig;
use navtwin_lab::live::sections::LabSections;
use navtwin_lab::world::SimLab;
use navtwin_nav::config::LiveConfig;
use navtwin_nav::kinematics::Kr6Reach;
use navtwin_nav::service::{NavigationService, ServiceSettings};
use navtwin_nav::session::settings;
use navtwin_sim::controller::SimRobot;
use std::net::{Ipv4Addr, SocketAddrV4, UdpSocket};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// The repository root.
pub fn workspace() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The shipped live-sim configuration, unpaced, no Slicer, calibration files in `dir`.
pub fn sim_config(dir: &Path) -> LiveConfig {
    let mut cfg = LiveConfig::load(&workspace().join("config/live-sim.toml")).unwrap();
    cfg.devices.slicer = SlicerConfig::None;
    cfg.calibration.environment = dir.join("environment_calib_trans.csv");
    cfg.calibration.reference = dir.join("reference_calib_trans.csv");
    cfg.calibration.stylus = dir.join("stylus_calib_trans.csv");
    let mut sections = LabSections::of(&cfg).unwrap();
    sections.sim.as_mut().unwrap().pace = false;
    sections.put(&mut cfg).unwrap();
    cfg
}

/// The simulated lab of a configuration.
pub fn lab(cfg: &LiveConfig) -> SimLab {
    SimLab::new(&sim_of(cfg)).unwrap()
}

/// The `[sim]` section of a configuration.
pub fn sim_of(cfg: &LiveConfig) -> navtwin_lab::world::SimLabConfig {
    LabSections::of(cfg).unwrap().sim.unwrap()
}

/// The tool over fiducial `i` of the design, `above_mm` higher along M's z, pointing down
/// (flange z along −z of M): a target in the model frame as Slicer sends it.
pub fn over_fiducial(i: usize, above_mm: f64) -> Pose {
    let f = navtwin_lab::calibrated_tracker::mockup_fiducials_m()[i];
    Pose::from_parts(
        Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI),
        f.coords + Vector3::new(0.0, 0.0, above_mm),
    )
}

/// The four corner fiducials (x/y ranks 1 and 6).
pub const CORNERS: [usize; 4] = [0, 5, 30, 35];

/// How the probe's robot keeps time.
enum Clock {
    /// Advanced by [`ClockedTracker`] to each frame's timestamp.
    Tracker,
    /// Wall-clock time since the probe was made.
    Wall(Instant),
}

struct ProbeInner {
    robot: SimRobot,
    clock: Clock,
    commands: Vec<MotionCommand>,
    stops: Vec<Instant>,
}

/// The simulated KR6 with a record of what it was told: every motion command and stop, and
/// where its flange physically is (commanded pose plus the repeatability error). Not
/// testkit's `FakeRobot` wrapping a `SimRobot`: the tests read the simulated robot's own
/// truth through it (physical flange, contact events), advance it on the tracker's clock
/// and time each stop.
#[derive(Clone)]
pub struct Probe(Arc<Mutex<ProbeInner>>);

impl Probe {
    fn new(robot: SimRobot, clock: Clock) -> Self {
        Self(Arc::new(Mutex::new(ProbeInner {
            robot,
            clock,
            commands: Vec::new(),
            stops: Vec::new(),
        })))
    }

    /// A probe on the lab's robot at home, on the tracker's clock.
    pub fn clocked(lab: &SimLab) -> Self {
        Self::new(lab.robot().unwrap(), Clock::Tracker)
    }

    /// A probe on the lab's robot at home, on wall-clock time (for the proxy emulator).
    pub fn wall(lab: &SimLab) -> Self {
        Self::new(lab.robot().unwrap(), Clock::Wall(Instant::now()))
    }

    /// A probe on a given robot, on wall-clock time (for the proxy emulator).
    pub fn wall_with(robot: SimRobot) -> Self {
        Self::new(robot, Clock::Wall(Instant::now()))
    }

    /// A probe on a given robot (e.g. one watched by the world's contacts), on the
    /// tracker's clock.
    pub fn clocked_with(robot: SimRobot) -> Self {
        Self::new(robot, Clock::Tracker)
    }

    fn lock(&self) -> MutexGuard<'_, ProbeInner> {
        let mut g = navtwin_core::sync::lock(&self.0);
        if let Clock::Wall(start) = g.clock {
            let t = start.elapsed().as_secs_f64();
            g.robot.advance_to(t);
        }
        g
    }

    /// Every motion command the robot accepted or refused, in order.
    pub fn commands(&self) -> Vec<MotionCommand> {
        self.lock().commands.clone()
    }

    /// When each stop was received.
    pub fn stops(&self) -> Vec<Instant> {
        self.lock().stops.clone()
    }

    /// `R_T_F` of the physical flange now.
    pub fn physical_r_t_f(&self) -> Pose {
        self.lock().robot.physical_r_t_f()
    }

    /// True while the robot moves.
    pub fn moving(&self) -> bool {
        let mut g = self.lock();
        g.robot.state().is_ok_and(|s| s.moving)
    }

    /// Contact events of the robot's motion guard so far.
    pub fn events(&self) -> Vec<navtwin_sim::controller::ContactEvent> {
        self.lock().robot.events().to_vec()
    }

    fn advance_to(&self, t_s: f64) {
        self.lock().robot.advance_to(t_s);
    }
}

impl Robot for Probe {
    fn command(&mut self, cmd: &MotionCommand) -> Result<(), DeviceError> {
        let mut g = self.lock();
        g.commands.push(*cmd);
        g.robot.command(cmd)
    }
    fn state(&mut self) -> Result<RobotState, DeviceError> {
        self.lock().robot.state()
    }
    fn wait_idle(&mut self, timeout_s: f64) -> Result<RobotState, DeviceError> {
        let deadline = Instant::now() + Duration::from_secs_f64(timeout_s.clamp(0.0, 60.0));
        loop {
            let s = self.state()?;
            if !s.moving {
                return Ok(s);
            }
            if Instant::now() >= deadline {
                return Err(DeviceError::timeout(format!(
                    "still moving after {timeout_s} s"
                )));
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    fn stop(&mut self) -> Result<(), DeviceError> {
        let mut g = self.lock();
        g.stops.push(Instant::now());
        g.robot.stop()
    }
}

/// A tracker that advances a probe's robot to each frame's timestamp (one clock in process).
pub struct ClockedTracker<T> {
    /// The tracker.
    pub tracker: T,
    /// The robot it drives.
    pub probe: Probe,
}

impl<T: Tracker> Tracker for ClockedTracker<T> {
    fn next_frame(&mut self) -> Result<TrackerFrame, DeviceError> {
        let f = self.tracker.next_frame()?;
        self.probe.advance_to(f.timestamp_s);
        Ok(f)
    }
    fn frame_rate_hz(&self) -> f64 {
        self.tracker.frame_rate_hz()
    }
}

/// Where the end-effector's point physically is in W.
pub fn tip_w(lab: &SimLab, probe: &Probe, tool_length_mm: f64) -> Point3<f64> {
    lab.tool_w(&probe.physical_r_t_f(), tool_length_mm)
}

/// A service over these devices with the configuration's settings and the KR6 model.
pub fn service(
    cfg: &LiveConfig,
    tracker: Box<dyn Tracker + Send>,
    robot: Box<dyn Robot + Send>,
    slicer: Option<Box<dyn navtwin_core::SlicerLink + Send>>,
    calibration: CalibrationSet,
) -> NavigationService {
    service_with(tracker, robot, slicer, calibration, settings(cfg))
}

/// A service with explicit settings.
pub fn service_with(
    tracker: Box<dyn Tracker + Send>,
    robot: Box<dyn Robot + Send>,
    slicer: Option<Box<dyn navtwin_core::SlicerLink + Send>>,
    calibration: CalibrationSet,
    settings: ServiceSettings,
) -> NavigationService {
    let reach = Kr6Reach::load().unwrap();
    NavigationService::new(
        tracker,
        robot,
        slicer,
        Box::new(reach),
        calibration,
        settings,
    )
    .unwrap()
}

/// A Motive emulator streaming the lab's tracker unicast to `destination` on loopback.
pub fn motive(lab: &SimLab, destination: u16) -> MotiveEmulator {
    MotiveEmulator::start(
        Box::new(lab.tracker().unwrap()),
        lab.body_descriptions(),
        EmulatorConfig {
            local_address: Ipv4Addr::LOCALHOST,
            command_port: 0,
            destination: SocketAddrV4::new(Ipv4Addr::LOCALHOST, destination),
            ..EmulatorConfig::default()
        },
    )
    .unwrap()
}

/// A NatNet client of a Motive emulator on loopback, receiving unicast on `data` (bound by
/// the test, `navtwin_testkit::ports::udp_socket`, and handed over bound: its port is never
/// free for another process before the frames come).
pub fn natnet(command_port: u16, data: UdpSocket, timeout: Duration) -> NatNetTracker {
    let data_port = data.local_addr().unwrap().port();
    NatNetTracker::on_socket(
        NatNetConfig {
            server_address: Ipv4Addr::LOCALHOST,
            command_port,
            data_port,
            local_address: Ipv4Addr::LOCALHOST,
            multicast_group: None,
            timeout,
            ..NatNetConfig::default()
        },
        data,
    )
}

/// A KukaVarProxy emulator over a probe, on an ephemeral loopback port.
pub fn kvp_emulator(probe: &Probe) -> EmulatorHandle {
    let cfg = KvpEmulatorConfig {
        bind: "127.0.0.1".into(),
        port: 0,
        ..KvpEmulatorConfig::default()
    };
    KukaVarProxyEmulator::bind(cfg, Box::new(probe.clone()))
        .and_then(KukaVarProxyEmulator::spawn)
        .unwrap()
}

/// A KukaVarProxy robot client of `port` on loopback.
pub fn kuka(port: u16) -> KukaRobot {
    KukaRobot::new(KukaRobotConfig {
        client: ClientConfig {
            host: "127.0.0.1".into(),
            port,
            connect_timeout_ms: 500,
            reply_timeout_ms: 500,
            ..ClientConfig::default()
        },
        ..KukaRobotConfig::default()
    })
}

/// Steps the service until it has settled (the approach's last leg sent and reached, nothing
/// pending or owed: `NavigationService::settled`) with the probe's robot standing still, or
/// the bounds run out (steps and wall time); returns whether it got there. A target refused
/// settles too: the caller's measurement then says how far off the tip is.
pub fn run_until_settled(service: &mut NavigationService, probe: &Probe, wall: Duration) -> bool {
    let end = Instant::now() + wall;
    for _ in 0..5_000 {
        service.step();
        if service.settled() && !probe.moving() {
            return true;
        }
        if Instant::now() > end {
            break;
        }
    }
    false
}
