//! The one simulated world: the wand-calibrated tracker ([`CalibratedTracker`]), the
//! mock-up on its mobile mount with its marker Mi, the pointer and the KR6 of the robot cell
//! as built, all from the one parameter file and a seed — the same world every study meets
//! (navtwin-scenarios) and the one the navigation service, the emulators and `navtwin live`
//! run on (navtwin-nav).
//!
//! [`SimLab::calibrate`] is the start-up calibration done as the lab does it, from
//! measurements only, by the studies' own procedures ([`crate::procedures`]):
//! - `I_T_U`: define the pointer body, rock it about its tip by hand, pivot calibration;
//! - `Mi_T_M`: touch the first `fiducials` fiducials with the calibrated pointer,
//!   `frames_per_point` frames each, tip averaged in Mi, registered to the design (§6.5);
//!   the same points verify the tracker calibration (FRE of all, TRE of three random
//!   halves, judged against the default 1 mm band);
//! - `R_T_K`: the apparatus sphere visits an n×n×n grid in the registration cuboid (flange
//!   down, commanded with §7.1's compensated length) under the one-marker rule (§7).
//!
//! While a session runs, the in-process robot's clock follows the tracker's: each frame
//! advances the robot to the frame's timestamp ([`ClockedTracker`]), so a session is
//! deterministic for a seed. [`WallClockRobot`] is the same robot on wall-clock time, for
//! the KukaVarProxy emulator.

use crate::bench::Optics;
use crate::calibrated_tracker::{CalibratedTracker, CalibrationState};
use crate::error::{LabError, Result};
use crate::params::ErrorParams;
use crate::placement::{Mount, w_t_m};
use crate::procedures::fiducials::{MockupStation, TouchSettings};
use crate::procedures::pointer::define_pointer;
use crate::robot_cell::RobotCell;
use crate::scenes::ToolScene;
use crate::seeds::stage_seed;
use crate::startup;
use nalgebra::Point3;
use navtwin_core::{
    CalibrationSet, DeviceError, Joints, MotionCommand, Pose, Robot, RobotState, Tracker,
    TrackerFrame, VerificationThresholds,
};
use navtwin_devices::natnet::RigidBodyDescription;
use navtwin_model::tools::Pointer;
use navtwin_sim::controller::SimRobot;
use navtwin_sim::rigid_body::RigidBodyDef;
use navtwin_sim::scene::SphereScene;
use navtwin_sim::tracker::SimTracker;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Instant;

/// `[sim]` of a live configuration: the simulated world and its start-up calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimLabConfig {
    /// The shared parameter file (`scenarios/params.toml`).
    pub params: PathBuf,
    /// Seed of every random draw of the simulated lab.
    pub seed: u64,
    /// Tracker calibration state (wand, perfect, wand_then_bumped).
    pub calibration_state: CalibrationState,
    /// Tracker frames averaged per measured point in the start-up calibration.
    pub frames_per_point: usize,
    /// Robot registration grid: points per axis (n³ points).
    pub robot_grid: usize,
    /// Edge of the robot registration cube (mm), centred on the mock-up.
    pub robot_grid_mm: f64,
    /// Fiducials touched with the pointer for `Mi_T_M` and the verification (the first n of
    /// the 36; at least 6, for the verification's random halves).
    pub fiducials: usize,
    /// Apparatus length used to command the registration grid (mm): §7.1's compensated
    /// 56.156 mm.
    pub apparatus_length_mm: f64,
    /// Pace the in-process devices at the tracker's frame rate in wall-clock time.
    pub pace: bool,
}

impl Default for SimLabConfig {
    fn default() -> Self {
        Self {
            params: PathBuf::from("../scenarios/params.toml"),
            seed: 1,
            calibration_state: CalibrationState::Wand,
            frames_per_point: 20,
            robot_grid: 3,
            robot_grid_mm: 200.0,
            fiducials: 36,
            apparatus_length_mm: 56.156,
            pace: true,
        }
    }
}

impl From<&SimLabConfig> for startup::ProcedureSettings {
    /// The start-up calibration's settings of the simulated lab.
    fn from(c: &SimLabConfig) -> Self {
        Self {
            seed: c.seed,
            frames_per_point: c.frames_per_point,
            robot_grid: c.robot_grid,
            robot_grid_mm: c.robot_grid_mm,
            fiducials: c.fiducials,
            apparatus_length_mm: c.apparatus_length_mm,
        }
    }
}

impl SimLabConfig {
    /// The settings of the start-up calibration's procedures.
    pub fn procedures(&self) -> startup::ProcedureSettings {
        self.into()
    }

    /// Refuses a start-up calibration that cannot be done.
    pub fn validate(&self) -> Result<()> {
        if self.frames_per_point == 0 || self.robot_grid < 2 || self.fiducials < 6 {
            return Err(LabError::invalid(
                "sim",
                "frames_per_point ≥ 1, robot_grid ≥ 2 and fiducials ≥ 6 (the verification's halves) are needed",
            ));
        }
        Ok(())
    }
}

/// What the start-up calibration measured.
#[derive(Debug, Clone, PartialEq)]
pub struct StartupReport {
    /// The calibration found.
    pub calibration: CalibrationSet,
    /// Pivot calibration's mean tip-to-pivot distance (mm).
    pub pivot_mean_mm: f64,
    /// FRE of the mock-up registration (mm).
    pub mockup_fre_mm: f64,
    /// FRE of the robot ↔ tracker registration (mm).
    pub robot_fre_mm: f64,
}

/// The simulated world.
pub struct SimLab {
    /// The tracker (truth and calibration).
    pub tracker: CalibratedTracker,
    /// Shared parameters.
    pub params: ErrorParams,
    /// The robot as built and where it stands.
    pub cell: RobotCell,
    /// The mock-up on its mobile mount, its marker Mi defined.
    pub station: MockupStation,
    /// The pointer.
    pub pointer: Pointer,
    /// The pointer's body as defined in the tracker.
    pub stylus: RigidBodyDef,
    /// How the operator holds the pointer on a fiducial.
    pub touch: TouchSettings,
    cfg: SimLabConfig,
}

impl SimLab {
    /// Builds the world of `cfg` and defines both bodies in the tracker, as Motive's user
    /// does (the same definitions the procedures make).
    pub fn new(cfg: &SimLabConfig) -> Result<Self> {
        cfg.validate()?;
        let params = ErrorParams::load(&cfg.params, &toml::Table::new())?;
        let tracker = CalibratedTracker::new(&params, cfg.calibration_state, cfg.seed)?;
        let cell = RobotCell::lab_as_built(&params.robot.geometric, params.robot.as_built_seed)?;
        let pointer = params.pointer_tool();
        let mockup = params.cnc_mockup(stage_seed(cfg.seed, "mockup"));
        let optics = Optics::Sim(&tracker);
        let station = MockupStation::place(optics, mockup, Mount::Mobile, cfg.seed)?;
        let stylus = define_pointer(optics, &pointer, cfg.seed)?;
        Ok(Self {
            tracker,
            cell,
            station,
            pointer,
            stylus,
            touch: TouchSettings::default(),
            params,
            cfg: cfg.clone(),
        })
    }

    fn bodies(&self) -> Vec<RigidBodyDef> {
        std::iter::once(self.stylus.clone())
            .chain(self.station.reference.clone())
            .collect()
    }

    /// The rigid-body descriptions a Motive emulator announces for this world.
    pub fn body_descriptions(&self) -> Vec<RigidBodyDescription> {
        self.bodies()
            .iter()
            .map(|b| RigidBodyDescription {
                name: b.name.clone(),
                id: b.id,
                parent_id: -1,
                offset: [0.0; 3],
            })
            .collect()
    }

    /// The start-up calibration (module docs), from measurements only: the three
    /// procedures of [`crate::startup`] on the simulated lab.
    pub fn calibrate(&self) -> Result<StartupReport> {
        let optics = Optics::Sim(&self.tracker);
        let settings = self.cfg.procedures();
        let cal = startup::pointer(optics, &self.params, &self.pointer, settings)?;
        let mockup = startup::mockup(
            optics,
            &self.params,
            &self.station,
            &self.pointer,
            &cal,
            &self.touch,
            VerificationThresholds::default(),
            settings,
        )?;
        let robot = startup::robot(optics, &self.params, settings)?;
        Ok(StartupReport {
            calibration: CalibrationSet {
                r_t_k: Some(robot.r_t_k),
                mi_t_m: Some(mockup.mi_t_m),
                i_t_u: Some(startup::i_t_u(&cal)),
                verification: Some(mockup.verification),
            },
            pivot_mean_mm: cal.pivot_mean_mm,
            mockup_fre_mm: mockup.fre_mm,
            robot_fre_mm: robot.fre_mm,
        })
    }

    /// The session's tracker: the pointer resting on fiducial 0, the mock-up marker.
    pub fn tracker(&self) -> Result<SimTracker<ToolScene>> {
        let scene = self.station.touch_scene(
            &self.params,
            &self.pointer,
            &self.touch,
            0,
            self.cfg.seed,
            "session/touch",
        );
        self.tracker_over(scene)
    }

    /// A session tracker over any scene (the session's seed), both bodies defined as
    /// Motive's user defined them: the emulated lab's tracker films its stage with it.
    pub fn tracker_over<S: SphereScene>(&self, scene: S) -> Result<SimTracker<S>> {
        let mut t = self
            .tracker
            .tracker(scene, stage_seed(self.cfg.seed, "session"))?;
        for b in self.bodies() {
            t.define_rigid_body(b)?;
        }
        Ok(t)
    }

    /// The configuration the world was built from.
    pub fn config(&self) -> &SimLabConfig {
        &self.cfg
    }

    /// The session's robot at its home pose (its clock at 0): the controller plans with
    /// the nominal KR6, the flange physically goes where the as-built one takes it.
    pub fn robot(&self) -> Result<SimRobot> {
        self.cell.controller(
            self.params.robot.repeatability_mm,
            stage_seed(self.cfg.seed, "controller"),
        )
    }

    /// The in-process devices on one clock: the tracker, the robot, and a handle on the robot.
    pub fn devices(&self) -> Result<(ClockedTracker, SharedSimRobot)> {
        let robot = SharedSimRobot(Arc::new(Mutex::new(self.robot()?)));
        let tracker = ClockedTracker {
            tracker: self.tracker()?,
            robot: robot.clone(),
        };
        Ok((tracker, robot))
    }

    /// `W_T_M`: where the mock-up really stands.
    pub fn w_t_m(&self) -> Pose {
        w_t_m(self.station.mount)
    }

    /// Where a target in M really is in W (the truth a test compares with).
    pub fn target_w(&self, m_t_target: &Pose) -> Point3<f64> {
        self.w_t_m()
            .transform_point(&Point3::from(m_t_target.translation()))
    }

    /// Where the end-effector's point really is in W for a physical flange pose
    /// (`tool_length_mm` along flange z: the sim's navigation tip).
    pub fn tool_w(&self, r_t_f: &Pose, tool_length_mm: f64) -> Point3<f64> {
        self.cell
            .w_t_r
            .transform_point(&r_t_f.transform_point(&Point3::new(0.0, 0.0, tool_length_mm)))
    }

    /// Where the end-effector's point really is in W with the robot at `joints` (the
    /// as-built flange; the repeatability offset, not known from the joints, left out).
    pub fn tool_w_at(&self, joints: &Joints, tool_length_mm: f64) -> Point3<f64> {
        self.tool_w(&self.cell.as_built().fk(joints), tool_length_mm)
    }
}

/// The sim robot shared between the service and the tracker's clock.
#[derive(Clone)]
pub struct SharedSimRobot(Arc<Mutex<SimRobot>>);

impl SharedSimRobot {
    /// The robot (poisoning ignored: the robot has no invariant a panic could break).
    pub fn lock(&self) -> MutexGuard<'_, SimRobot> {
        navtwin_core::sync::lock(&self.0)
    }
}

impl Robot for SharedSimRobot {
    fn command(&mut self, cmd: &MotionCommand) -> std::result::Result<(), DeviceError> {
        self.lock().command(cmd)
    }
    fn state(&mut self) -> std::result::Result<RobotState, DeviceError> {
        self.lock().state()
    }
    fn wait_idle(&mut self, timeout_s: f64) -> std::result::Result<RobotState, DeviceError> {
        self.lock().wait_idle(timeout_s)
    }
    fn stop(&mut self) -> std::result::Result<(), DeviceError> {
        self.lock().stop()
    }
}

/// The sim tracker driving the sim robot's clock: each frame advances the robot to the
/// frame's timestamp.
pub struct ClockedTracker {
    tracker: SimTracker<ToolScene>,
    robot: SharedSimRobot,
}

impl Tracker for ClockedTracker {
    fn next_frame(&mut self) -> std::result::Result<TrackerFrame, DeviceError> {
        let f = self.tracker.next_frame()?;
        self.robot.lock().advance_to(f.timestamp_s);
        Ok(f)
    }
    fn frame_rate_hz(&self) -> f64 {
        self.tracker.frame_rate_hz()
    }
}

/// The sim robot on wall-clock time (docs/kukavarproxy.md's recipe): every call first
/// advances it to the time elapsed since it was wrapped.
pub struct WallClockRobot {
    robot: SimRobot,
    start: Instant,
}

impl WallClockRobot {
    /// Wraps a robot; its clock starts now.
    pub fn new(robot: SimRobot) -> Self {
        Self {
            robot,
            start: Instant::now(),
        }
    }

    /// The instant the robot's clock reads 0.
    pub fn started(&self) -> Instant {
        self.start
    }

    /// The robot as the cameras see it ([`crate::stage::FlangeView`]), standing at `w_t_r`.
    pub fn flange_view(&self, w_t_r: Pose) -> crate::stage::FlangeView {
        crate::stage::FlangeView {
            physical: std::sync::Arc::new(self.robot.physical().clone()),
            trajectory: self.robot.trajectory(),
            start: self.start,
            w_t_r,
        }
    }
    fn tick(&mut self) {
        let t = self.start.elapsed().as_secs_f64();
        self.robot.advance_to(t);
    }
}

impl Robot for WallClockRobot {
    fn command(&mut self, cmd: &MotionCommand) -> std::result::Result<(), DeviceError> {
        self.tick();
        self.robot.command(cmd)
    }
    fn state(&mut self) -> std::result::Result<RobotState, DeviceError> {
        self.tick();
        self.robot.state()
    }
    fn wait_idle(&mut self, timeout_s: f64) -> std::result::Result<RobotState, DeviceError> {
        let deadline = Instant::now() + std::time::Duration::from_secs_f64(timeout_s.max(0.0));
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
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
    }
    fn stop(&mut self) -> std::result::Result<(), DeviceError> {
        self.tick();
        self.robot.stop()
    }
}
