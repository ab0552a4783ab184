//! The bench a procedure runs on, chosen by the device set ([`crate::device_set`]) alone: the
//! simulated lab, or a live tracker (Motive over NatNet) and robot (KukaVarProxy) reached
//! through core's [`Tracker`] and [`Robot`] traits, with an [`Operator`] doing the hand-held
//! steps.
//!
//! A procedure asks [`Optics`] for tracker frames of a [`Step`] and [`Arm`] to place the
//! robot's flange. Simulated, a step is acted by the simulated hand (a fresh tracker over
//! the step's scene, seeded by its label) and points run in parallel. Live, the
//! operator is told what to do (a prompt or a timed dwell), frames queued while the operator
//! or the robot moved are dropped, and the tracker is sampled; points run one after
//! another, in the procedure's order.

use crate::calibrated_tracker::CalibratedTracker;
use crate::device_set::{DeviceSet, OperatorConfig};
use crate::error::{LabError, Result};
use crate::measure;
use crate::operator::{Act, Dwell, Dwelling, Operator, Prompt, Step, Timed};
use crate::params::RobotParams;
use crate::robot_cell::RobotCell;
use crate::scenes::{Motion, ToolScene};
use nalgebra::{Point3, Rotation3};
use navtwin_core::envelope::ControllerSpeed;
use navtwin_core::sampling::{PointSample, single_marker};
use navtwin_core::sync::lock;
use navtwin_core::{
    CartesianTarget, DeviceError, DeviceErrorKind, MotionCommand, Pose, Robot, RobotState, Tracker,
    TrackerFrame,
};
use navtwin_sim::controller::SimRobot;
use navtwin_sim::geometric_errors::ThermalDriftParams;
use navtwin_sim::rigid_body::RigidBodyDef;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

/// Longest a robot motion may take before the procedure gives up (s).
pub const MOTION_TIMEOUT_S: f64 = 120.0;

/// Longest the procedure waits for the tracker to catch up after the operator or the robot
/// moved, dropping queued frames (s).
const DRAIN_TIMEOUT: Duration = Duration::from_secs(10);

/// How often a procedure beats the robot's heartbeat while it records or waits
/// ([`LiveDevices::keep_alive`]): a quarter of the KRL program's 200 ms `NT_HB_TIMEOUT_MS`
/// (krl/navtwin_server.dat), as krl/README.md's T1 checklist beats.
pub const HEARTBEAT_PERIOD: Duration = Duration::from_millis(50);

/// How often a motion's end and the halt flag are polled while the robot moves.
const MOTION_POLL_S: f64 = 0.02;

/// How long a procedure waits through a silent tracker before it fails: a measurement of
/// a still scene loses nothing by waiting for the next frame (a dropped or late datagram
/// on a busy network or machine), unlike navigation, which holds within three frames.
const PROCEDURE_STALL_TIMEOUT: Duration = Duration::from_secs(1);

/// The next frame, waiting through tracker time-outs for up to
/// [`PROCEDURE_STALL_TIMEOUT`]; any other error, or a longer silence, fails.
fn next_frame_waiting(tracker: &mut dyn Tracker) -> Result<TrackerFrame> {
    let deadline = Instant::now() + PROCEDURE_STALL_TIMEOUT;
    loop {
        match tracker.next_frame() {
            Err(why) if why.kind() == DeviceErrorKind::Timeout && Instant::now() < deadline => {
                tracing::warn!(%why, "tracker silent during a procedure: waiting for the next frame");
            }
            other => return other.map_err(LabError::device("tracker")),
        }
    }
}

/// The names a live tracker streams the lab's two bodies under: the pointer
/// ([`measure::POINTER_BODY`] in the procedures) and the mock-up's marker
/// ([`measure::MOCKUP_BODY`]); Motive's rigid-body names, a live configuration's
/// `[navigation] stylus_body` and `reference_body`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BodyNames {
    /// The pointer's.
    pub pointer: String,
    /// The mock-up marker's.
    pub mockup: String,
}

impl Default for BodyNames {
    /// The lab's own names.
    fn default() -> Self {
        Self {
            pointer: measure::POINTER_BODY.into(),
            mockup: measure::MOCKUP_BODY.into(),
        }
    }
}

impl BodyNames {
    /// The name the tracker streams the lab's body `name` under (another name as it is).
    pub fn streamed<'a>(&'a self, name: &'a str) -> &'a str {
        match name {
            measure::POINTER_BODY => &self.pointer,
            measure::MOCKUP_BODY => &self.mockup,
            other => other,
        }
    }

    /// The lab's name of a streamed body, when it is one of the two.
    pub fn lab_name(&self, streamed: &str) -> Option<&'static str> {
        if streamed == self.pointer {
            Some(measure::POINTER_BODY)
        } else if streamed == self.mockup {
            Some(measure::MOCKUP_BODY)
        } else {
            None
        }
    }

    /// The configuration key that names the lab's body `name`.
    fn key(&self, name: &str) -> &'static str {
        if name == measure::MOCKUP_BODY {
            "reference_body"
        } else {
            "stylus_body"
        }
    }
}

/// A live tracker whose two named bodies carry the lab's names ([`BodyNames`]).
struct Renamed {
    inner: Box<dyn Tracker + Send>,
    names: BodyNames,
}

impl Tracker for Renamed {
    fn next_frame(&mut self) -> std::result::Result<TrackerFrame, DeviceError> {
        let mut f = self.inner.next_frame()?;
        for b in &mut f.rigid_bodies {
            if let Some(lab) = self.names.lab_name(&b.name) {
                b.name = lab.into();
            }
        }
        Ok(f)
    }
    fn frame_rate_hz(&self) -> f64 {
        self.inner.frame_rate_hz()
    }
}

/// The operator a scenario's `[devices] operator` names.
pub fn operator_of(mode: &OperatorConfig) -> Box<dyn Operator> {
    match mode {
        OperatorConfig::Prompt => Box::new(Prompt),
        OperatorConfig::Dwell(d) => Box::new(Dwelling(*d)),
        OperatorConfig::Timed { dwell_s } => Box::new(Timed { dwell_s: *dwell_s }),
        OperatorConfig::Scripted { stand_in } => {
            Box::new(crate::stand_in::ScriptedOperator::new(*stand_in))
        }
    }
}

/// The live devices of a run: the tracker, the robot (if any) and the operator, and the
/// flag that halts the run (a signal handler's, [`LiveDevices::with_halt`]).
pub struct LiveDevices {
    tracker: Mutex<Box<dyn Tracker + Send>>,
    names: BodyNames,
    robot: Option<Mutex<Box<dyn Robot + Send>>>,
    operator: Mutex<Box<dyn Operator>>,
    halt: Arc<AtomicBool>,
    stopped: OnceLock<String>,
}

impl LiveDevices {
    /// Devices given directly (a tracker, an optional robot, the operator).
    pub fn new(
        tracker: Box<dyn Tracker + Send>,
        robot: Option<Box<dyn Robot + Send>>,
        operator: Box<dyn Operator>,
    ) -> Self {
        Self {
            tracker: Mutex::new(tracker),
            names: BodyNames::default(),
            robot: robot.map(Mutex::new),
            operator: Mutex::new(operator),
            halt: Arc::new(AtomicBool::new(false)),
            stopped: OnceLock::new(),
        }
    }

    /// The devices halted when `flag` is raised (SIGINT, SIGTERM): every frame, motion poll
    /// and step checks it, stops the robot and ends the procedure with
    /// [`LabError::Halted`]; [`LiveDevices::keep_alive`] stops the robot within a beat.
    pub fn with_halt(mut self, flag: Arc<AtomicBool>) -> Self {
        self.halt = flag;
        self
    }

    /// The devices of a tracker that streams the pointer and the mock-up's marker under
    /// `names` (a live configuration's `[navigation] stylus_body` / `reference_body`): its
    /// frames reach the procedures with the lab's names. Called once, on the devices as
    /// opened.
    pub fn with_body_names(mut self, names: BodyNames) -> Self {
        let inner = navtwin_core::sync::into_inner(self.tracker);
        self.tracker = Mutex::new(Box::new(Renamed {
            inner,
            names: names.clone(),
        }));
        self.names = names;
        self
    }

    /// Stops the robot once (a second call reports the first stop's outcome) and says how
    /// it went.
    pub fn stop_robot(&self) -> String {
        self.stopped
            .get_or_init(|| match &self.robot {
                None => "no robot to stop".into(),
                Some(robot) => match lock(robot).stop() {
                    Ok(()) => "robot stop acknowledged".into(),
                    Err(e) => format!("robot stop NOT acknowledged: {e}"),
                },
            })
            .clone()
    }

    /// [`LabError::Halted`], the robot stopped, once the halt flag is raised.
    fn check_halt(&self) -> Result<()> {
        if self.halt.load(Ordering::SeqCst) {
            return Err(LabError::Halted {
                robot: self.stop_robot(),
            });
        }
        Ok(())
    }

    /// Beats the robot's heartbeat (a state read: the KukaVarProxy robot writes
    /// `COM_HEARTBEAT` first) every [`HEARTBEAT_PERIOD`] until `done`, so the KRL program's
    /// watchdog stays armed while the procedure records or waits; when the halt flag is
    /// raised it stops the robot at once and returns. A failed beat is logged (the
    /// procedure's own next robot call fails on a lost link).
    pub fn keep_alive(&self, done: &AtomicBool) {
        let Some(robot) = &self.robot else { return };
        while !done.load(Ordering::SeqCst) {
            if self.halt.load(Ordering::SeqCst) {
                let robot = self.stop_robot();
                tracing::warn!(%robot, "procedure halted by a signal");
                return;
            }
            if let Err(e) = lock(robot).state() {
                tracing::warn!(error = %e, "heartbeat during the procedure failed");
            }
            std::thread::sleep(HEARTBEAT_PERIOD);
        }
    }

    /// Waits `time` (the robot standing still before it is measured), the halt flag
    /// checked every poll.
    pub fn settle(&self, time: Duration) -> Result<()> {
        let end = Instant::now() + time;
        loop {
            self.check_halt()?;
            let now = Instant::now();
            if now >= end {
                return Ok(());
            }
            std::thread::sleep((end - now).min(Duration::from_secs_f64(MOTION_POLL_S)));
        }
    }

    /// Opens the live devices of `devices` (both connect at their first request); `None`
    /// when the tracker is simulated.
    pub fn open(devices: &DeviceSet, operator: Box<dyn Operator>) -> Result<Option<Self>> {
        devices.refuse_live_robot_with_sim_tracker()?;
        let Some(tracker) = devices.tracker.open(None) else {
            return Ok(None);
        };
        Ok(Some(Self::new(tracker, devices.robot.open(None), operator)))
    }

    /// Has the operator do `step`; with a [`Dwell`] rule, waits until the tracker shows the
    /// hand-held step being done.
    pub fn perform(&self, step: &Step) -> Result<()> {
        self.check_halt()?;
        let mut operator = lock(&self.operator);
        operator.perform(step)?;
        self.check_halt()?;
        let Some(rule) = operator.dwell() else {
            return Ok(());
        };
        let (body, still) = match &step.act {
            Act::Hand(scene) => (
                measure::POINTER_BODY,
                matches!(scene.motion, Motion::Held { .. }),
            ),
            Act::Stand(_) => (measure::MOCKUP_BODY, true),
            Act::OnFlange { .. } | Act::Clear => return Ok(()),
        };
        self.wait_for_dwell(body, still, &rule)
    }

    /// Reads frames until `body` has been tracked (and, `still`, held still) for the dwell.
    fn wait_for_dwell(&self, body: &str, still: bool, rule: &Dwell) -> Result<()> {
        let mut tracker = lock(&self.tracker);
        let frames = (rule.dwell_s * tracker.frame_rate_hz()).ceil().max(1.0) as usize;
        let deadline = Instant::now() + Duration::from_secs_f64(rule.timeout_s);
        let mut window = std::collections::VecDeque::with_capacity(frames);
        while Instant::now() < deadline {
            self.check_halt()?;
            let f = next_frame_waiting(tracker.as_mut())?;
            match f.body(body).filter(|b| b.tracking_valid) {
                Some(b) => window.push_back(Point3::from(b.pose.translation())),
                None => window.clear(),
            }
            if window.len() > frames {
                window.pop_front();
            }
            if window.len() == frames && rule.holds(window.make_contiguous(), still) {
                return Ok(());
            }
        }
        Err(LabError::procedure(
            body,
            format!(
                "not {} for {:.1} s within {:.0} s",
                if still {
                    "tracked and held still"
                } else {
                    "tracked"
                },
                rule.dwell_s,
                rule.timeout_s
            ),
        ))
    }

    /// Drops the frames queued while nobody read (a frame that arrives at once was
    /// waiting in the socket); returns once a frame had to be waited for.
    fn drain(&self, tracker: &mut dyn Tracker) -> Result<()> {
        let half_period = Duration::from_secs_f64(0.5 / tracker.frame_rate_hz().max(1.0));
        let deadline = Instant::now() + DRAIN_TIMEOUT;
        while Instant::now() < deadline {
            self.check_halt()?;
            let asked = Instant::now();
            next_frame_waiting(tracker)?;
            if asked.elapsed() >= half_period {
                return Ok(());
            }
        }
        Err(LabError::procedure(
            "tracker",
            format!("frames kept arriving faster than its rate for {DRAIN_TIMEOUT:?}"),
        ))
    }

    /// `frames` consecutive tracker frames from now on (older queued frames dropped).
    pub fn record(&self, frames: usize) -> Result<Vec<TrackerFrame>> {
        let mut tracker = lock(&self.tracker);
        self.drain(tracker.as_mut())?;
        (0..frames)
            .map(|_| {
                self.check_halt()?;
                next_frame_waiting(tracker.as_mut())
            })
            .collect()
    }

    /// Runs a motion to its end and returns where the robot stands; the halt flag is
    /// checked every 20 ms of the motion (the robot lock is released between
    /// polls, so [`LiveDevices::keep_alive`] can stop it meanwhile).
    pub fn move_robot(&self, cmd: &MotionCommand) -> Result<RobotState> {
        let robot = self.robot.as_ref().ok_or_else(|| {
            LabError::procedure("robot", "this procedure needs a robot: set [robot] kind")
        })?;
        self.check_halt()?;
        lock(robot)
            .command(cmd)
            .map_err(LabError::device("robot"))?;
        let deadline = Instant::now() + Duration::from_secs_f64(MOTION_TIMEOUT_S);
        loop {
            self.check_halt()?;
            match lock(robot).wait_idle(MOTION_POLL_S) {
                Err(ref e) if e.kind() == DeviceErrorKind::Timeout && Instant::now() < deadline => {
                }
                other => return other.map_err(LabError::device("robot")),
            }
        }
    }

    /// Where the robot stands now (none without a robot).
    pub fn robot_state(&self) -> Result<Option<RobotState>> {
        self.robot
            .as_ref()
            .map(|r| lock(r).state().map_err(LabError::device("robot")))
            .transpose()
    }

    /// The controller's mode and override (none without a robot).
    pub fn controller_speed(&self) -> Result<Option<ControllerSpeed>> {
        self.robot
            .as_ref()
            .map(|r| {
                lock(r)
                    .controller_speed()
                    .map_err(LabError::device("robot"))
            })
            .transpose()
    }

    /// True when a robot is connected.
    pub fn has_robot(&self) -> bool {
        self.robot.is_some()
    }
}

/// Where a procedure's tracker frames come from.
#[derive(Clone, Copy)]
pub enum Optics<'a> {
    /// The simulated tracker of a trial.
    Sim(&'a CalibratedTracker),
    /// The live tracker and the operator.
    Live(&'a LiveDevices),
}

impl Optics<'_> {
    /// True when points may be measured in parallel (the sim: each has its own tracker).
    pub fn parallel(&self) -> bool {
        matches!(self, Optics::Sim(_))
    }

    /// True for live devices.
    pub fn is_live(&self) -> bool {
        matches!(self, Optics::Live(_))
    }

    /// Has the operator do a step that records nothing by itself (mounting a tool); the
    /// simulated lab needs no telling.
    pub fn perform(&self, step: &Step) -> Result<()> {
        match self {
            Optics::Sim(_) => Ok(()),
            Optics::Live(live) => live.perform(step),
        }
    }

    /// Lets the robot stand still for `time` before a measurement (live; the sim's robot
    /// does not ring).
    pub fn settle(&self, time: Duration) -> Result<()> {
        match self {
            Optics::Sim(_) => Ok(()),
            Optics::Live(live) => live.settle(time),
        }
    }

    /// `frames` tracker frames while `step` is done, with `bodies` defined: simulated, a
    /// fresh tracker over the step's scene drawing from `label`'s stream
    /// ([`measure::record`]); live, the operator does the step, then the tracker is
    /// sampled (its bodies are Motive's).
    pub fn record(
        &self,
        step: &Step,
        bodies: &[RigidBodyDef],
        frames: usize,
        seed: u64,
        label: &str,
    ) -> Result<Vec<TrackerFrame>> {
        match self {
            Optics::Sim(lab) => {
                measure::record(lab, hand_scene(step)?, bodies, frames, seed, label)
            }
            Optics::Live(live) => {
                live.perform(step)?;
                let rec = live.record(frames)?;
                crate::observe::notify(|o| o.tracker_frames(&rec));
                Ok(rec)
            }
        }
    }

    /// Defines a rigid body: simulated, from the first frame showing all of the step's
    /// tool spheres ([`measure::define_body`]); live, the body Motive streams under
    /// `name` (defined there by its user), its spheres taken into its own frame.
    pub fn define_body(
        &self,
        step: &Step,
        known: &[RigidBodyDef],
        id: i32,
        name: &str,
        seed: u64,
    ) -> Result<RigidBodyDef> {
        match self {
            Optics::Sim(lab) => measure::define_body(lab, hand_scene(step)?, known, id, name, seed),
            Optics::Live(live) => {
                live.perform(step)?;
                let frames = live.record(100)?;
                let b = frames
                    .iter()
                    .filter_map(|f| f.body(name))
                    .find(|b| b.tracking_valid && b.markers.len() >= 3)
                    .ok_or_else(|| {
                        let mut streamed: Vec<&str> = frames
                            .iter()
                            .flat_map(|f| {
                                f.rigid_bodies.iter().map(|b| live.names.streamed(&b.name))
                            })
                            .collect();
                        streamed.sort_unstable();
                        streamed.dedup();
                        let motive = live.names.streamed(name);
                        LabError::procedure(
                            motive,
                            format!(
                                "not tracked in 100 frames: define a rigid body named `{motive}` in Motive, or name Motive's in [navigation] {} (Motive streams: {})",
                                live.names.key(name),
                                if streamed.is_empty() {
                                    "no rigid body".to_owned()
                                } else {
                                    streamed.join(", ")
                                }
                            ),
                        )
                    })?;
                let body_t_k = b.pose.inverse();
                Ok(RigidBodyDef {
                    id: b.id,
                    name: name.to_owned(),
                    markers_b: b
                        .markers
                        .iter()
                        .map(|m| body_t_k.transform_point(m))
                        .collect(),
                })
            }
        }
    }

    /// Measures the apparatus sphere where `placed` left it, by the one-marker rule
    /// (core's `sampling::single_marker`): simulated, a sphere standing at the true centre; live, the
    /// tracker's frames now.
    pub fn measure_single_marker(
        &self,
        placed: &Placed,
        radius_mm: f64,
        frames: usize,
        seed: u64,
        label: &str,
    ) -> Result<PointSample> {
        match self {
            Optics::Sim(lab) => {
                let truth = placed.truth_w.ok_or_else(|| {
                    LabError::procedure(label, "a simulated visit without its truth")
                })?;
                lab.measure_single_marker(truth, radius_mm, frames, seed, label)
            }
            Optics::Live(live) => {
                let rec = live.record(frames)?;
                crate::observe::notify(|o| o.tracker_frames(&rec));
                single_marker(&rec).map_err(|source| LabError::Measure {
                    step: label.to_owned(),
                    source,
                })
            }
        }
    }

    /// `f(i)` for every `i < n`, in parallel on the sim (with the `parallel` feature), one
    /// after another (in order) live; results in index order either way, and the same
    /// results either way (each point draws from its own stream).
    pub fn for_each<T: Send>(
        &self,
        n: usize,
        f: impl Fn(usize) -> Result<T> + Sync + Send,
    ) -> Result<Vec<T>> {
        #[cfg(feature = "parallel")]
        if self.parallel() {
            use rayon::prelude::*;
            return (0..n).into_par_iter().map(f).collect();
        }
        (0..n).map(f).collect()
    }
}

fn hand_scene(step: &Step) -> Result<ToolScene> {
    match &step.act {
        Act::Hand(scene) | Act::Stand(scene) => Ok(scene.clone()),
        Act::OnFlange { .. } | Act::Clear => Err(LabError::procedure(
            step.instruction.clone(),
            "a step without a tool in view has no scene to measure",
        )),
    }
}

/// Where the robot put the apparatus: what was commanded and, simulated, the truth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placed {
    /// The commanded flange pose `R_T_F`.
    pub r_t_f: Pose,
    /// The sphere centre the script intended, in R (what the registration assumes).
    pub intended_r: Point3<f64>,
    /// Where the sphere really was, in W (the sim's ground truth; `None` live).
    pub truth_w: Option<Point3<f64>>,
}

/// The simulated robot of a procedure: the world's KR6 behind core's [`Robot`] trait (the
/// sim's controller planning with the nominal model, the flange going where the as-built
/// robot takes it, its repeatability drawn per motion), and the rod it carries.
pub struct SimArm {
    robot: Mutex<SimRobot>,
    w_t_r: Pose,
    true_mm: f64,
    thermal: ThermalDriftParams,
    motions: AtomicUsize,
}

impl SimArm {
    /// The simulated robot of `robot` (the as-built KR6, its repeatability, the rod of
    /// `apparatus_true_mm`, its thermal growth from this arm's first motion on) at its
    /// home pose, its repeatability drawn from `seed`'s stream one motion after another.
    pub fn new(robot: &RobotParams, seed: u64) -> Result<Self> {
        let cell = RobotCell::lab_as_built(&robot.geometric, robot.as_built_seed)?;
        robot
            .thermal
            .validate()
            .map_err(|e| LabError::invalid("robot.thermal", e.to_string()))?;
        Ok(Self {
            robot: Mutex::new(cell.controller(robot.repeatability_mm, seed)?),
            w_t_r: cell.w_t_r,
            true_mm: robot.apparatus_true_mm,
            thermal: robot.thermal,
            motions: AtomicUsize::new(0),
        })
    }

    /// `W_T_R`: where the robot stands.
    pub fn w_t_r(&self) -> Pose {
        self.w_t_r
    }

    /// Runs a PTP to the flange pose `r_t_f` to its end; returns where the robot reports
    /// itself and the physical flange `R_T_F` (the sim's ground truth, grown by the arm's
    /// warming over the motions before this one, `robot.thermal`).
    pub fn reach(&self, r_t_f: &Pose) -> Result<(RobotState, Pose)> {
        let mut robot = lock(&self.robot);
        let before = self.motions.fetch_add(1, Ordering::SeqCst);
        robot
            .command(&MotionCommand::Ptp(CartesianTarget {
                r_t_f: *r_t_f,
                status: None,
                turn: None,
            }))
            .map_err(LabError::device("robot"))?;
        let state = robot
            .wait_idle(MOTION_TIMEOUT_S)
            .map_err(LabError::device("robot"))?;
        crate::observe::notify(|o| o.robot_joints(robot.model(), &self.w_t_r, &state.joints));
        Ok((state, self.thermal.grown(&robot.physical_r_t_f(), before)))
    }
}

/// What moves the apparatus.
pub enum Arm<'a> {
    /// The simulated KR6 (the robot cell's kinematics and repeatability).
    Sim(Box<SimArm>),
    /// The live robot through core's [`Robot`] trait.
    Live(&'a LiveDevices),
}

impl<'a> Arm<'a> {
    /// The simulated robot of `robot` ([`SimArm::new`]).
    pub fn sim(robot: &RobotParams, seed: u64) -> Result<Self> {
        Ok(Arm::Sim(Box::new(SimArm::new(robot, seed)?)))
    }

    /// The arm of a set of optics: the live robot with live optics, else the sim's.
    pub fn of(optics: Optics<'a>, robot: &RobotParams, seed: u64) -> Result<Self> {
        match optics {
            Optics::Sim(_) => Self::sim(robot, seed),
            Optics::Live(live) => Ok(Arm::Live(live)),
        }
    }

    /// Moves the sphere to `intended_r` with the flange at `rotation`, commanding with a
    /// rod of `nominal_mm` along flange z: a PTP set-point and a wait until the robot stands
    /// still, through core's [`Robot`] trait on the sim as live (the sim also returns where
    /// the sphere really is).
    pub fn place(
        &self,
        intended_r: &Point3<f64>,
        rotation: &Rotation3<f64>,
        nominal_mm: f64,
    ) -> Result<Placed> {
        let target = CartesianTarget {
            r_t_f: RobotCell::flange_for(intended_r, rotation, nominal_mm),
            status: None,
            turn: None,
        };
        self.place_at(intended_r, &target)
    }

    /// Moves the sphere to `intended_r` by the flange target `target` (a PTP; live with
    /// the Status and Turn it carries, so the controller takes the branch that was
    /// checked; the sim's controller takes the nearest one).
    pub fn place_at(&self, intended_r: &Point3<f64>, target: &CartesianTarget) -> Result<Placed> {
        let r_t_f = target.r_t_f;
        match self {
            Arm::Sim(s) => {
                let (_, physical) = s.reach(&r_t_f)?;
                let actual_r = physical.transform_point(&Point3::new(0.0, 0.0, s.true_mm));
                Ok(Placed {
                    r_t_f,
                    intended_r: *intended_r,
                    truth_w: Some(s.w_t_r.transform_point(&actual_r)),
                })
            }
            Arm::Live(live) => {
                live.move_robot(&MotionCommand::Ptp(*target))?;
                Ok(Placed {
                    r_t_f,
                    intended_r: *intended_r,
                    truth_w: None,
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use navtwin_core::{DeviceError, RigidBodyState};

    /// A pointer carried for `moving` frames, then held (tremor of ±`tremor_mm`), at
    /// `rate_hz` paced in wall-clock time.
    struct Hand {
        n: u64,
        moving: u64,
        tremor_mm: f64,
        rate_hz: f64,
    }

    impl Tracker for Hand {
        fn next_frame(&mut self) -> std::result::Result<TrackerFrame, DeviceError> {
            std::thread::sleep(Duration::from_secs_f64(1.0 / self.rate_hz));
            self.n += 1;
            let x = if self.n < self.moving {
                self.n as f64 * 2.0
            } else {
                self.tremor_mm * if self.n.is_multiple_of(2) { 1.0 } else { -1.0 }
            };
            Ok(TrackerFrame {
                frame_number: self.n,
                timestamp_s: self.n as f64 / self.rate_hz,
                latency_ms: 0.0,
                rigid_bodies: vec![RigidBodyState {
                    id: 1,
                    name: measure::POINTER_BODY.into(),
                    pose: Pose::from_translation(Vector3::new(x, 0.0, 0.0)),
                    markers: vec![],
                    mean_error_mm: 0.1,
                    tracking_valid: true,
                }],
                unlabelled: vec![],
            })
        }
        fn frame_rate_hz(&self) -> f64 {
            self.rate_hz
        }
    }

    fn held_step() -> Step {
        Step::hand(
            "hold it",
            ToolScene {
                spheres_i: vec![],
                radius_mm: 4.0,
                u_t_i: Pose::identity(),
                motion: Motion::Held {
                    w_t_u: Pose::identity(),
                    tremor: crate::scenes::Tremor::none(),
                },
                fixed: vec![],
                grip: None,
            },
        )
    }

    /// A tracker streaming two bodies under Motive names of a lab's own choosing.
    struct Streams(Vec<&'static str>);

    impl Tracker for Streams {
        fn next_frame(&mut self) -> std::result::Result<TrackerFrame, DeviceError> {
            std::thread::sleep(Duration::from_millis(5));
            Ok(TrackerFrame {
                frame_number: 1,
                timestamp_s: 0.0,
                latency_ms: 0.0,
                rigid_bodies: self
                    .0
                    .iter()
                    .enumerate()
                    .map(|(i, name)| RigidBodyState {
                        id: i as i32 + 1,
                        name: (*name).into(),
                        pose: Pose::identity(),
                        markers: vec![],
                        mean_error_mm: 0.1,
                        tracking_valid: true,
                    })
                    .collect(),
                unlabelled: vec![],
            })
        }
        fn frame_rate_hz(&self) -> f64 {
            100.0
        }
    }

    #[test]
    fn the_configured_body_names_reach_the_procedures_as_the_labs_and_errors_say_them() {
        let names = BodyNames {
            pointer: "Pointer".into(),
            mockup: "Phantom".into(),
        };
        let live = LiveDevices::new(
            Box::new(Streams(vec!["Phantom", "Pointer", "Other"])),
            None,
            Box::new(Timed { dwell_s: 0.0 }),
        )
        .with_body_names(names);
        let f = live.record(1).unwrap().remove(0);
        let got: Vec<&str> = f.rigid_bodies.iter().map(|b| b.name.as_str()).collect();
        assert_eq!(got, [measure::MOCKUP_BODY, measure::POINTER_BODY, "Other"]);
        // A lab that streams only the mock-up: the pointer's refusal names Motive's name
        // and the key, and lists what Motive streams under Motive's names.
        let live = LiveDevices::new(
            Box::new(Streams(vec!["Phantom"])),
            None,
            Box::new(Timed { dwell_s: 0.0 }),
        )
        .with_body_names(BodyNames {
            pointer: "Pointer".into(),
            mockup: "Phantom".into(),
        });
        let e = Optics::Live(&live)
            .define_body(&held_step(), &[], 1, measure::POINTER_BODY, 1)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("`Pointer`") && e.contains("stylus_body") && e.contains("streams: Phantom"),
            "{e}"
        );
    }

    #[test]
    fn a_held_step_starts_once_the_tool_is_still_not_while_it_is_carried() {
        let rule = Dwell {
            still_mm: 1.0,
            dwell_s: 0.1,
            timeout_s: 5.0,
        };
        let hand = Hand {
            n: 0,
            moving: 60,
            tremor_mm: 0.05,
            rate_hz: 200.0,
        };
        let live = LiveDevices::new(Box::new(hand), None, Box::new(Dwelling(rule)));
        live.perform(&held_step()).unwrap();
        // 60 frames carried, then 20 frames (0.1 s) still.
        let n = lock(&live.tracker).next_frame().unwrap().frame_number;
        assert!((80..=82).contains(&n), "recording starts at frame {n}");
    }

    #[test]
    fn a_tool_never_held_still_times_out_with_the_reason() {
        let rule = Dwell {
            still_mm: 1.0,
            dwell_s: 0.1,
            timeout_s: 0.3,
        };
        let hand = Hand {
            n: 0,
            moving: u64::MAX,
            tremor_mm: 0.0,
            rate_hz: 200.0,
        };
        let live = LiveDevices::new(Box::new(hand), None, Box::new(Dwelling(rule)));
        let e = live.perform(&held_step()).unwrap_err().to_string();
        assert!(e.contains("held still"), "{e}");
    }

    #[test]
    fn a_timed_operator_gives_the_mounting_step_its_configured_time() {
        // `navtwin calibrate robot`'s mounting step through the live devices, as with
        // `[operator] kind = "timed"`: the step returns only after dwell_s.
        let hand = Hand {
            n: 0,
            moving: 0,
            tremor_mm: 0.0,
            rate_hz: 200.0,
        };
        let live = LiveDevices::new(Box::new(hand), None, Box::new(Timed { dwell_s: 0.3 }));
        let mount = Step {
            instruction: "Mount the apparatus".into(),
            act: Act::OnFlange {
                spheres_f: vec![Point3::new(0.0, 0.0, 56.0)],
                radius_mm: 6.35,
            },
        };
        let start = Instant::now();
        live.perform(&mount).unwrap();
        let took = start.elapsed();
        assert!(
            took >= Duration::from_millis(300),
            "returned after {took:?}"
        );
    }

    #[test]
    fn a_raised_halt_flag_ends_a_recording_with_the_robots_stop() {
        let hand = Hand {
            n: 0,
            moving: 0,
            tremor_mm: 0.0,
            rate_hz: 200.0,
        };
        let halt = Arc::new(AtomicBool::new(false));
        let live = LiveDevices::new(Box::new(hand), None, Box::new(Timed { dwell_s: 0.0 }))
            .with_halt(Arc::clone(&halt));
        assert_eq!(live.record(3).unwrap().len(), 3);
        halt.store(true, Ordering::SeqCst);
        let e = live.record(3).unwrap_err();
        assert!(
            matches!(&e, LabError::Halted { robot } if robot == "no robot to stop"),
            "{e}"
        );
    }

    #[test]
    fn a_dwell_is_a_still_window_of_tracked_origins() {
        let rule = Dwell::default();
        let p = |x: f64| Point3::new(x, 0.0, 0.0);
        assert!(rule.holds(&[p(0.0), p(0.5), p(1.0)], true));
        assert!(!rule.holds(&[p(0.0), p(0.5), p(3.0)], true));
        assert!(
            rule.holds(&[p(0.0), p(30.0)], false),
            "pivoting only needs tracking"
        );
        assert!(!rule.holds(&[], false));
    }

    /// A tracker that times out `silent` times (30 ms each, as NatNet's stall timeout),
    /// then is a still hand.
    struct Stalling {
        silent: usize,
        hand: Hand,
    }

    impl Tracker for Stalling {
        fn next_frame(&mut self) -> std::result::Result<TrackerFrame, DeviceError> {
            if self.silent > 0 {
                self.silent -= 1;
                std::thread::sleep(Duration::from_millis(30));
                return Err(DeviceError::timeout("no NatNet frame within 30ms"));
            }
            self.hand.next_frame()
        }
        fn frame_rate_hz(&self) -> f64 {
            self.hand.frame_rate_hz()
        }
    }

    #[test]
    fn a_recording_waits_through_a_short_tracker_stall_but_not_a_long_one() {
        let hand = || Hand {
            n: 0,
            moving: 0,
            tremor_mm: 0.0,
            rate_hz: 200.0,
        };
        // Three stalls (90 ms) in the recording: it waits and gets its frames.
        let live = LiveDevices::new(
            Box::new(Stalling {
                silent: 3,
                hand: hand(),
            }),
            None,
            Box::new(Dwelling(Dwell::default())),
        );
        assert_eq!(live.record(5).unwrap().len(), 5);
        // Silent for longer than PROCEDURE_STALL_TIMEOUT (1 s): the time-out is the error.
        let live = LiveDevices::new(
            Box::new(Stalling {
                silent: 50,
                hand: hand(),
            }),
            None,
            Box::new(Dwelling(Dwell::default())),
        );
        let e = live.record(5).unwrap_err().to_string();
        assert!(e.contains("timeout"), "{e}");
    }
}
