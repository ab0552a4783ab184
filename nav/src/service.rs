//! The navigation service: the role of the thesis' ROS node `slicer_surnav_node` (§8,
//! Appendix B), one [`NavigationService::step`] per tracker frame.
//!
//! Slicer's scene frame is the robot base R, as in the thesis' node: it streams
//! `ReferenceToTracker` (K_T_Mi) and `StylusToTracker` (K_T_I) as tracked, `Reference` =
//! R_T_K·K_T_Mi·Mi_T_M, `Stylus` = R_T_K·K_T_I·I_T_U and `Current` = R_T_F·F_T_tool; a
//! `Target` received in the model frame M becomes, through core's [`NavigationChain`], the
//! flange commands R_T_F = R_T_K·K_T_Mi·Mi_T_M·M_T_tool·F_T_tool⁻¹ of its approach: PTP to a
//! stand-off back along the tool's axis, then LIN in (a tool resting on the model first
//! backs out along its own axis). A `RefCalib` or `StyCalib` received replaces Mi_T_M or
//! I_T_U and is saved to its file when `safety.accept_calibration_from_slicer` allows it (a
//! `RefCalib` then voids the verification); otherwise it is ignored and Slicer told.
//!
//! **A step** reads the tracker frame, streams the tracked transforms (before any robot
//! read), takes Slicer's messages, delivers an owed stop, reads the robot and streams
//! `Current`; then it runs the **frame gates** in this order, each passing, holding or
//! waiting ([`FRAME_GATES`], docs/live.md "The gates"):
//!
//! 1. *stale tracking* — the reference pose at most `fresh_tracking_ms` older than the frame
//!    and not newer (tracker clock), and received at most `fresh_wall_ms` before it is used
//!    (the injected [`Clock`]);
//! 2. *marker-error watch* — the reference body's mean marker error has not changed;
//! 3. *closed loop* (where the tool carries a marker, `[safety.closed_loop]`) — core's
//!    [`navtwin_core::closed_loop`]: the tracked sphere where `K_T_R·FK(q)` puts it, checked
//!    while the robot stands still; no leg goes before it passed at this standstill;
//! 4. *patient motion* — core's [`navtwin_core::motion_follow`]: follow the model within the
//!    envelope's follow bound (a re-target when the window's command moved beyond its own
//!    noise), or hold while it moves fast near the tool.
//!
//! A hold stops a running motion (once acknowledged), drops the pending target and tells
//! Slicer. Then the **motion bookkeeping**: the next leg of a running approach goes when the
//! robot is idle; a pending target goes when it has its **go** (`[navigation] confirm =
//! "slicer"`: a STRING named `navigation.go_name` from Slicer; `"none"`: at once) and passes
//! the **target gates** in this order, each refusing with a STATUS that names its reason
//! ([`Refusal`]): the calibration chain complete, its verification bound and passed, the
//! reference tracked; the **motion envelope** (core's [`navtwin_core::envelope`]: box,
//! depth, tilt, step, the path's clearance, the follow bound); the controller's mode,
//! override and stop distance; the KR6's reach for every leg. A new `Target` after the go
//! stops the motion and waits for the next go.
//!
//! Entering a hold (stale tracking, lost link) while a motion runs owes the robot a stop:
//! the service tries it once per step, for as long as it takes, and stays on hold until the
//! robot acknowledges it. The interrupted target is never re-sent: after the stop, Slicer is
//! told that a new `Target` is needed (no duplicated motion).

use crate::config::{Confirm, MotionKind, NavigationConfig, SafetyConfig};
use crate::error::LiveError;
use crate::kinematics::Kinematics;
use crate::motion_path::joint_path;
use crate::observe::{ToolPose, notify};
use nalgebra::{Point3, Vector3};
use navtwin_core::closed_loop::{ClosedLoop, LoopVerdict};
use navtwin_core::envelope::{Cuboid, Envelope, EnvelopeSettings, ToolAxis, Violation};
use navtwin_core::marker_error_watch::MeanErrorWatch;
use navtwin_core::motion_follow::{
    MotionDecision, MotionObservation, MotionState, ReferenceWindow, decide,
};
use navtwin_core::{CalibrationSet, CoreError, Unverified};
use navtwin_core::{
    CartesianTarget, Clock, DeviceError, DeviceErrorKind, Joints, MotionCommand, NavigationChain,
    PeerId, Pose, Received, Robot, RobotState, SlicerLink, SlicerMessage, Tracker, TrackerFrame,
};
use navtwin_devices::calibration_files::{ThesisCalibration, write_calibration};
use navtwin_devices::clock::SystemClock;
use navtwin_devices::openigtlink::{IncomingTransform, status_code};
use navtwin_model::ik::IkError;
use navtwin_model::mockup::NominalMockup;
use navtwin_model::phantom::NavigationModel;
use std::collections::VecDeque;
use std::path::PathBuf;
use std::time::Instant;
use thiserror::Error;

/// Why a target is refused (sent to Slicer as STATUS 13, not ready).
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum Refusal {
    /// A link of the calibration chain is unknown.
    #[error("calibration chain incomplete: {}", missing.join(", "))]
    ChainIncomplete {
        /// The missing links, named with their files.
        missing: Vec<&'static str>,
    },
    /// `Mi_T_M` has no passed verification within the service's band.
    #[error(transparent)]
    Unverified(#[from] Unverified),
    /// The verification is not bound to the reference file in use, or too old.
    #[error("Mi_T_M unverified: {0}")]
    VerificationRefused(String),
    /// The robot registration (`R_T_K`) is not the one its record dates, or too old.
    #[error("{0}")]
    EnvironmentRefused(String),
    /// `Mi_T_M` was replaced after its verification (a `RefCalib` from Slicer).
    #[error(
        "Mi_T_M unverified: replaced by a RefCalib from Slicer after its verification; verify the tracker calibration again (verification.toml) and restart"
    )]
    ReferenceReplaced,
    /// The mock-up marker Mi was never tracked.
    #[error("reference body never tracked")]
    ReferenceNeverTracked,
    /// The chain's poses do not compose (a degenerate pose).
    #[error("navigation chain: {0}")]
    Chain(#[from] CoreError),
    /// The robot's joints are not known yet.
    #[error("robot state unknown")]
    RobotStateUnknown,
    /// The motion leaves the envelope (the limit named).
    #[error("target refused: {0}")]
    Envelope(#[from] Violation),
    /// The tool would enter a phantom's solid, or pass too close to it (the limit and the
    /// phantom named).
    #[error("target refused: {violation} — the model is {model}")]
    PhantomEnvelope {
        /// The envelope's limit.
        violation: Violation,
        /// The phantom, as [`NavigationModel`] names it.
        model: String,
    },
    /// A phantom whose solid is unknown: nothing to keep the tool out of.
    #[error(
        "target refused: {model} has no solid navtwin could keep the tool out of: set [calibration] phantom_margin_mm (how far the phantom reaches beyond its fiducials' bounding box; docs/slicer.md) to navigate on it"
    )]
    NoSolid {
        /// The phantom, as [`NavigationModel`] names it.
        model: String,
    },
    /// The controller's mode and override could not be read.
    #[error("target refused: the controller's mode and override could not be read: {0}")]
    ControllerUnknown(String),
    /// The KR6 cannot take the flange pose of a leg.
    #[error("target out of reach ({leg}): {why}")]
    OutOfReach {
        /// Which leg (back-out, stand-off, target).
        leg: &'static str,
        /// Why.
        why: IkError,
    },
}

/// How the verification in use stands to the reference file in use (the session checks it
/// at start: [`crate::session::verification_binding`]).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum VerificationBinding {
    /// Not checked: the calibration was not read from files (measured in process).
    #[default]
    Unchecked,
    /// Bound to the reference file in use; usable until this time (s since the Unix epoch).
    Valid {
        /// When it becomes too old.
        expires_unix_s: u64,
    },
    /// Not usable, and why (another reference file, unbound, too old).
    Refused(String),
}

/// What the service needs besides the devices.
#[derive(Debug, Clone, PartialEq)]
pub struct ServiceSettings {
    /// Body names, tool, motion type, status name, the go.
    pub navigation: NavigationConfig,
    /// Safety limits.
    pub safety: SafetyConfig,
    /// The motion envelope's limits (in M).
    pub envelope: EnvelopeSettings,
    /// Where received `RefCalib`/`StyCalib` are saved (`None`: not saved).
    pub reference_file: Option<PathBuf>,
    /// Where received `StyCalib` is saved.
    pub stylus_file: Option<PathBuf>,
    /// The phantom navigated on instead of the thesis mock-up (`[calibration] phantom`).
    pub phantom: Option<PhantomSource>,
}

/// A phantom named by the configuration: its markups file (`[calibration] phantom`) and the
/// margin its solid reaches beyond its fiducials' bounding box (`phantom_margin_mm`; none:
/// its solid is unknown and every target is refused). docs/slicer.md, "The phantom as the
/// navigation model".
#[derive(Debug, Clone, PartialEq)]
pub struct PhantomSource {
    /// The markups file (`.mrk.json` or `.fcsv`).
    pub file: PathBuf,
    /// The stated margin (mm).
    pub margin_mm: Option<f64>,
}

impl PhantomSource {
    /// The phantom of a `[calibration]` section, if it names one.
    pub fn of(calibration: &crate::config::CalibrationConfig) -> Option<Self> {
        calibration.phantom.as_ref().map(|file| Self {
            file: file.clone(),
            margin_mm: calibration.phantom_margin_mm,
        })
    }

    /// The navigation model of `source`: its phantom, or the thesis mock-up without one.
    pub fn model(source: Option<&Self>) -> Result<NavigationModel, LiveError> {
        let Some(s) = source else {
            return Ok(NavigationModel::Mockup(NominalMockup::cnc()));
        };
        let config = |e: &dyn std::fmt::Display| LiveError::Config {
            path: s.file.clone(),
            message: format!("calibration.phantom: {e}"),
        };
        let phantom = navtwin_devices::markups::read_phantom(&s.file).map_err(|e| config(&e))?;
        let name = s.file.file_name().map_or_else(
            || s.file.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        );
        NavigationModel::phantom(name, phantom, s.margin_mm).map_err(|e| config(&e))
    }
}

/// Why no target may go to the robot now (a hold lasts until the cause goes away).
#[derive(Debug, Clone, PartialEq)]
pub enum Hold {
    /// No tracker frame this step.
    TrackerLost(String),
    /// The reference body's last valid pose is too old (ms), or it was never seen.
    TrackingStale(Option<f64>),
    /// The reference body's last valid pose was received too long ago by the service's
    /// clock (ms; a slow step, a tracker clock that does not run).
    TrackingLate(f64),
    /// The robot did not answer.
    RobotLinkLost(String),
    /// The Slicer link failed.
    SlicerLinkLost(String),
    /// The reference body's mean marker error changed (a knocked camera?): held for the
    /// rest of the session.
    MarkerErrorChanged(String),
    /// The tracked tool left `K_T_R·FK(q)` (the closed loop's alarm): held for the rest of
    /// the session.
    ClosedLoop(String),
    /// The model moves fast near the tool (its speed at the tool's point, mm/s, when the
    /// window is full enough to measure it): held until it has been calm for `settle_s`.
    ReferenceMoving(Option<f64>),
    /// Following the model would leave the envelope (beyond the follow bound, or a
    /// followed command that breaks another limit): the target is dropped.
    FollowRefused(String),
}

impl std::fmt::Display for Hold {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::TrackerLost(e) => write!(f, "tracker lost: {e}"),
            Self::TrackingStale(Some(age)) => {
                write!(f, "tracking stale: reference pose {age:.1} ms old")
            }
            Self::TrackingStale(None) => write!(f, "tracking stale: reference body not seen yet"),
            Self::TrackingLate(ms) => write!(
                f,
                "tracking late: reference pose received {ms:.1} ms ago (wall clock)"
            ),
            Self::RobotLinkLost(e) => write!(f, "robot link lost: {e}"),
            Self::ClosedLoop(e) => write!(
                f,
                "closed loop: {e}; check R_T_K (navtwin calibrate robot) and the cameras, then restart"
            ),
            Self::SlicerLinkLost(e) => write!(f, "Slicer link lost: {e}"),
            Self::MarkerErrorChanged(e) => write!(
                f,
                "{e}: a camera may have been knocked; verify the tracker calibration and restart"
            ),
            Self::ReferenceMoving(Some(v)) => write!(
                f,
                "the model moves at {v:.0} mm/s near the tool; waiting for it to settle"
            ),
            Self::ReferenceMoving(None) => {
                write!(f, "the model moved near the tool; waiting for it to settle")
            }
            Self::FollowRefused(why) => {
                write!(f, "not following the model: {why}; send a new Target")
            }
        }
    }
}

/// A command the service sent to the robot.
#[derive(Debug, Clone, PartialEq)]
pub struct IssuedCommand {
    /// Tracker frame of the step.
    pub frame_number: u64,
    /// The target as received (`M_T_target`).
    pub m_t_target: Pose,
    /// The command sent.
    pub command: MotionCommand,
    /// The robot's refusal, if it refused.
    pub robot_refusal: Option<String>,
}

/// What one step did. Two reports are equal when the steps decided and said the same:
/// the timings (wall-clock measurements of this run) are left out, so a replay equals the
/// session it replays.
#[derive(Debug, Clone, Default)]
pub struct StepReport {
    /// The tracker frame of the step (none when the tracker failed).
    pub frame_number: Option<u64>,
    /// The hold in force, if any.
    pub hold: Option<Hold>,
    /// The command sent this step.
    pub command: Option<IssuedCommand>,
    /// A target refused this step, with the reason.
    pub refused: Option<String>,
    /// Statuses sent to Slicer this step (code, message).
    pub statuses: Vec<(u16, String)>,
    /// Whether the robot acknowledged a stop this step (a running motion was stopped).
    pub stopped: bool,
    /// True when the tracker reported the end of its stream (a replay ran out).
    pub ended: bool,
    /// From the frame's arrival at the service to the tracked transforms sent to Slicer.
    pub streamed_after: Option<std::time::Duration>,
    /// From the frame's datagram reaching this host (the kernel's stamp,
    /// [`Tracker::arrival`]) to the tracked transforms sent to Slicer: also the wait for
    /// the service's thread to wake. `None` when the tracker knows no arrival.
    pub streamed_since_arrival: Option<std::time::Duration>,
    /// From the frame's arrival to the robot command sent (a step that commanded).
    pub commanded_after: Option<std::time::Duration>,
}

impl PartialEq for StepReport {
    fn eq(&self, other: &Self) -> bool {
        self.frame_number == other.frame_number
            && self.hold == other.hold
            && self.command == other.command
            && self.refused == other.refused
            && self.statuses == other.statuses
            && self.stopped == other.stopped
            && self.ended == other.ended
    }
}

/// One motion of an approach: the tool's pose in M it goes to, and how.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Leg {
    /// What the leg is, for messages.
    name: &'static str,
    /// Joint- or straight-line interpolated.
    motion: MotionKind,
    /// `M_T_tool` at its end.
    m_t_tool: Pose,
}

/// A confirmed target's approach under way.
#[derive(Debug, Clone, PartialEq)]
struct Plan {
    /// The target as received (`M_T_target`).
    m_t_target: Pose,
    /// The legs not yet sent.
    legs: VecDeque<Leg>,
    /// The leg running or last sent (followed while the model moves).
    current: Option<Leg>,
    /// `R_T_M` when the go came: the follow bound is measured from it.
    anchor_r_t_m: Pose,
    /// The flange pose of the command sent last: the next leg goes only once the robot
    /// stands there.
    sent_r_t_f: Option<Pose>,
}

/// How close the flange must stand to a leg's end for the next leg to go (mm): KUKA's
/// repeatability is ±0.03 mm; a leg that ended farther was cut short (a stop, a lost
/// heartbeat, a collision) and the approach is dropped.
const LEG_REACHED_MM: f64 = 0.5;

/// The navigation service over any tracker, robot and Slicer link.
pub struct NavigationService {
    tracker: Box<dyn Tracker + Send>,
    robot: Box<dyn Robot + Send>,
    slicer: Option<Box<dyn SlicerLink + Send>>,
    kinematics: Box<dyn Kinematics>,
    clock: Box<dyn Clock + Send>,
    calibration: CalibrationSet,
    settings: ServiceSettings,
    envelope: Envelope,
    f_t_tool: Pose,
    /// Last valid K_T_Mi, its tracker timestamp (s) and the service clock when its frame
    /// came (s).
    reference: Option<(Pose, f64, f64)>,
    /// The last frame's number and timestamp (s), to notice the tracker's clock going back.
    last_frame: Option<(u64, f64)>,
    /// A target received and not yet moved to.
    pending: Option<Pose>,
    /// Whether the pending target has its go.
    go: bool,
    /// The connection the pending target came on: its go must come on the same one.
    target_peer: Option<PeerId>,
    /// The approach under way.
    plan: Option<Plan>,
    hold: Option<Hold>,
    robot_state: Option<RobotState>,
    commands: Vec<IssuedCommand>,
    /// The target of the motion sent last, until the robot is seen idle.
    in_motion: Option<Pose>,
    /// A stop the robot has not acknowledged yet, and the target it interrupts.
    stop_owed: Option<OwedStop>,
    /// Whether this step already tried to deliver the owed stop.
    stop_tried: bool,
    /// `Mi_T_M` was replaced by Slicer after the verification: no motion.
    reference_replaced: bool,
    /// The verification's binding to the reference file.
    binding: VerificationBinding,
    /// The environment file's (`R_T_K`) binding to its record.
    environment: VerificationBinding,
    /// The Slicer link is down (logged once when it is no hold).
    slicer_lost: bool,
    /// The watch over the reference body's mean marker error (none: switched off).
    marker_watch: Option<MeanErrorWatch>,
    /// The closed loop over the tool's marker (none: the tool carries no marker).
    closed_loop: Option<ClosedLoop>,
    /// Whether Slicer was told that the tool's marker is not where the robot puts it
    /// (once until it is seen again).
    tool_marker_unseen_told: bool,
    /// The target of the last approach, until a hold or a stop: Slicer re-sends an
    /// unchanged `Target` whenever its parent transform moves, which is not a new target.
    last_sent: Option<Pose>,
    /// The reference's newest poses (`K_T_Mi`), emptied when tracking goes stale.
    window: ReferenceWindow,
    /// The follow/hold rule's state.
    motion: MotionState,
    /// The model navigated on (M): the envelope's blocks are its solid; a phantom without
    /// one refuses every target.
    model: NavigationModel,
    /// The service clock's Unix time when this step's frame came (s): the verification's
    /// expiry is judged at it.
    step_unix_s: f64,
}

/// A stop owed to the robot since a hold began during a motion.
#[derive(Debug, Clone, PartialEq)]
struct OwedStop {
    /// The interrupted target (`M_T_target`), if the service sent it.
    target: Option<Pose>,
    /// Whether Slicer was told that a delivery failed (once per owed stop).
    failure_told: bool,
}

/// OpenIGTLink STATUS code 7, time out (the specification's list; not in the codec's).
pub const STATUS_TIME_OUT: u16 = 7;
/// OpenIGTLink STATUS code 13, not ready.
pub const STATUS_NOT_READY: u16 = 13;

fn hold_code(h: &Hold) -> u16 {
    match h {
        Hold::TrackingStale(_) | Hold::TrackingLate(_) | Hold::TrackerLost(_) => STATUS_TIME_OUT,
        Hold::RobotLinkLost(_) | Hold::SlicerLinkLost(_) => status_code::DISABLED,
        Hold::MarkerErrorChanged(_)
        | Hold::ClosedLoop(_)
        | Hold::ReferenceMoving(_)
        | Hold::FollowRefused(_) => STATUS_NOT_READY,
    }
}

/// What a frame gate lets the step do.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// Go on to the next gate.
    Pass,
    /// Not yet (the reference's window is not full): no new motion this step, no hold.
    Wait,
    /// Hold.
    Hold(Hold),
}

/// What the frame gates see of a step.
pub struct FrameContext<'a> {
    /// The tracker frame.
    pub frame: &'a TrackerFrame,
}

/// A frame gate: one safety rule over the step's frame.
type FrameGate = fn(&mut NavigationService, &FrameContext<'_>, &mut StepReport) -> Verdict;

/// The frame gates in their order (module docs; docs/live.md "The gates"): a new rule is a
/// gate and its place in this list.
pub const FRAME_GATES: [(&str, FrameGate); 4] = [
    ("stale tracking", NavigationService::gate_fresh),
    ("marker-error watch", NavigationService::gate_marker_watch),
    ("closed loop", NavigationService::gate_closed_loop),
    ("patient motion", NavigationService::gate_patient_motion),
];

/// The leg to the stand-off.
const STANDOFF: &str = "stand-off";
/// The leg that lifts the tool straight up first, when the direct way passes too close.
const LIFT: &str = "lift";

/// The model's solid blocks as the envelope's model.
fn cuboids(model: &NavigationModel) -> Vec<Cuboid> {
    model
        .blocks()
        .iter()
        .map(|b| Cuboid {
            center: b.center,
            half_extents: b.half_extents,
        })
        .collect()
}

impl NavigationService {
    /// A service over these devices with a calibration to start from, on the wall clock.
    /// Refuses envelope settings that cannot be used (the envelope cannot be switched off).
    pub fn new(
        tracker: Box<dyn Tracker + Send>,
        robot: Box<dyn Robot + Send>,
        slicer: Option<Box<dyn SlicerLink + Send>>,
        kinematics: Box<dyn Kinematics>,
        calibration: CalibrationSet,
        settings: ServiceSettings,
    ) -> Result<Self, LiveError> {
        let f_t_tool =
            Pose::from_translation(Vector3::new(0.0, 0.0, settings.navigation.tool_length_mm));
        let model = PhantomSource::model(settings.phantom.as_ref())?;
        if !model.solid_known() {
            tracing::warn!("{model}: every target will be refused (no solid known)");
        }
        let envelope = Envelope::new(
            settings.envelope.clone(),
            cuboids(&model),
            settings.navigation.tool_length_mm,
        )
        .map_err(LiveError::Envelope)?;
        let closed_loop = settings
            .safety
            .closed_loop
            .map(|c| {
                let finite = c.marker_f_mm.iter().all(|v| v.is_finite())
                    && c.search_radius_mm.is_finite()
                    && c.search_radius_mm > 0.0;
                if !finite {
                    return Err(LiveError::ClosedLoop(CoreError::InvalidSetting(format!(
                        "marker_f_mm must be finite and search_radius_mm > 0, got {c:?}"
                    ))));
                }
                ClosedLoop::new(c.rule).map_err(LiveError::ClosedLoop)
            })
            .transpose()?;
        Ok(Self {
            tracker,
            robot,
            slicer,
            kinematics,
            clock: Box::new(SystemClock::default()),
            calibration,
            f_t_tool,
            envelope,
            reference: None,
            last_frame: None,
            pending: None,
            go: false,
            target_peer: None,
            plan: None,
            hold: None,
            robot_state: None,
            commands: Vec::new(),
            in_motion: None,
            stop_owed: None,
            stop_tried: false,
            reference_replaced: false,
            binding: VerificationBinding::Unchecked,
            environment: VerificationBinding::Unchecked,
            slicer_lost: false,
            marker_watch: settings
                .safety
                .watch_marker_error
                .then(|| MeanErrorWatch::new(settings.safety.marker_error_watch))
                .and_then(|w| {
                    w.map_err(|e| tracing::error!("marker error watch off: {e}"))
                        .ok()
                }),
            closed_loop,
            tool_marker_unseen_told: false,
            last_sent: None,
            window: ReferenceWindow::new(settings.navigation.patient_motion.average_frames),
            motion: MotionState::Idle,
            model,
            step_unix_s: 0.0,
            settings,
        })
    }

    /// The service deciding by this clock instead of the wall clock (a replay's recorded
    /// times, a test's).
    pub fn with_clock(mut self, clock: Box<dyn Clock + Send>) -> Self {
        self.clock = clock;
        self
    }

    /// Sets how the verification stands to the reference file in use: a refused one, or
    /// one past its expiry, refuses every target with the reason.
    pub fn bind_verification(&mut self, binding: VerificationBinding) {
        self.binding = binding;
    }

    /// Sets how the environment file (`R_T_K`) stands to its record: a refused one, or one
    /// past its expiry, refuses every target with the reason.
    pub fn bind_environment(&mut self, binding: VerificationBinding) {
        self.environment = binding;
    }

    /// The verification's binding.
    pub fn verification_binding(&self) -> &VerificationBinding {
        &self.binding
    }

    /// The calibration in use.
    pub fn calibration(&self) -> &CalibrationSet {
        &self.calibration
    }

    /// The motion envelope.
    pub fn envelope(&self) -> &Envelope {
        &self.envelope
    }

    /// Every command sent so far.
    pub fn commands(&self) -> &[IssuedCommand] {
        &self.commands
    }

    /// The robot state read in the last step.
    pub fn robot_state(&self) -> Option<&RobotState> {
        self.robot_state.as_ref()
    }

    /// The robot (e.g. to read its state in a test).
    pub fn robot_mut(&mut self) -> &mut (dyn Robot + Send) {
        self.robot.as_mut()
    }

    /// The tracker's nominal frame rate (Hz).
    pub fn frame_rate_hz(&self) -> f64 {
        self.tracker.frame_rate_hz()
    }

    /// Sets a target as if Slicer had sent it (for a session without Slicer): with
    /// `confirm = "slicer"` it waits for [`Self::confirm`].
    pub fn set_target(&mut self, m_t_target: Pose) {
        self.pending = Some(m_t_target);
        self.target_peer = None;
        self.go = self.settings.navigation.confirm == Confirm::None;
    }

    /// The go for the pending target, as if Slicer had sent it.
    pub fn confirm(&mut self) {
        self.go = self.pending.is_some();
    }

    fn status(&mut self, report: &mut StepReport, code: u16, message: String) {
        notify(|o| o.status(code, &message));
        if let Some(s) = self.slicer.as_mut()
            && let Err(e) = s.send_status(&self.settings.navigation.status_name, code, &message)
        {
            report
                .statuses
                .push((code, format!("{message} (not delivered: {e})")));
            return;
        }
        report.statuses.push((code, message));
    }

    /// Stops the robot now (the session ends): a pending target is dropped and the motion
    /// under way is not resumed. `Err` when the robot did not acknowledge.
    pub fn stop_robot(&mut self) -> Result<(), DeviceError> {
        self.pending = None;
        self.last_sent = None;
        self.plan = None;
        self.robot.stop()?;
        self.in_motion = None;
        self.stop_owed = None;
        Ok(())
    }

    /// True while a stop is owed to the robot (tried every step until acknowledged).
    pub fn stop_pending(&self) -> bool {
        self.stop_owed.is_some()
    }

    /// True when nothing more happens without a new request: no target waits, no stop is
    /// owed, the approach (if any) has sent its last leg, and the robot stands still where
    /// that leg ends. What a caller waits for before it measures or sends the next target.
    pub fn settled(&self) -> bool {
        let at_last_leg = |p: &Plan| {
            p.legs.is_empty()
                && match (p.sent_r_t_f, self.robot_state) {
                    (Some(sent), Some(s)) => {
                        (sent.translation() - s.r_t_f.translation()).norm() <= LEG_REACHED_MM
                    }
                    (None, _) => true,
                    (Some(_), None) => false,
                }
        };
        self.pending.is_none()
            && self.stop_owed.is_none()
            && !self.moving()
            && self.plan.as_ref().is_none_or(at_last_leg)
    }

    fn moving(&self) -> bool {
        self.in_motion.is_some() || self.robot_state.is_some_and(|s| s.moving)
    }

    /// Drops the approach under way; a running motion is owed a stop.
    fn drop_plan(&mut self) {
        self.plan = None;
        self.last_sent = None;
        if !matches!(self.motion, MotionState::Holding { .. }) {
            self.motion = MotionState::Idle;
        }
        if self.moving() && self.stop_owed.is_none() {
            self.stop_owed = Some(OwedStop {
                target: self.in_motion,
                failure_told: false,
            });
        }
    }

    /// Enters (or stays in) a hold: says so when its kind changes, owes a running motion a
    /// stop on entering, refuses a pending target.
    fn enter_hold(&mut self, hold: Hold, report: &mut StepReport) {
        let kind = std::mem::discriminant(&hold);
        let entering = self.hold.is_none();
        if self.hold.as_ref().map(std::mem::discriminant) != Some(kind) {
            self.status(
                report,
                hold_code(&hold),
                format!("navigation on hold: {hold}"),
            );
        }
        // After a hold the same target, sent again, is a new request, and the approach is
        // dropped (its motion is stopped, not resumed). A patient-motion hold in force
        // stays through another hold: it still needs its calm time.
        self.plan = None;
        self.last_sent = None;
        if !matches!(self.motion, MotionState::Holding { .. }) {
            self.motion = MotionState::Idle;
        }
        if entering
            && self.settings.safety.stop_on_hold
            && self.moving()
            && self.stop_owed.is_none()
        {
            self.stop_owed = Some(OwedStop {
                target: self.in_motion,
                failure_told: false,
            });
        }
        if self.pending.take().is_some() {
            let why = format!("target refused: {hold}");
            self.status(report, hold_code(&hold), why.clone());
            report.refused = Some(why);
        }
        report.hold = Some(hold.clone());
        self.hold = Some(hold);
    }

    fn leave_hold(&mut self, report: &mut StepReport) {
        if let Some(h) = self.hold.take() {
            self.status(
                report,
                status_code::OK,
                format!("navigation ready (was: {h})"),
            );
        }
    }

    /// Tries the owed stop, at most once a step. `Ok` when none is owed or the robot
    /// acknowledged it; then Slicer hears that the interrupted target will not be resumed.
    fn deliver_stop(&mut self, report: &mut StepReport) -> Result<(), DeviceError> {
        if self.stop_tried || self.stop_owed.is_none() {
            return Ok(());
        }
        self.stop_tried = true;
        match self.robot.stop() {
            Ok(()) => {
                report.stopped = true;
                self.in_motion = None;
                let interrupted = self.stop_owed.take().and_then(|o| o.target);
                let what = interrupted.map_or(String::from("the running motion"), |t| {
                    let p = t.translation();
                    format!(
                        "the motion to the target at ({:.1}, {:.1}, {:.1}) mm",
                        p.x, p.y, p.z
                    )
                });
                self.status(
                    report,
                    STATUS_NOT_READY,
                    format!("motion stopped: {what} was interrupted and will not be resumed; send a new Target"),
                );
                Ok(())
            }
            Err(e) => {
                if let Some(owed) = self.stop_owed.as_mut().filter(|o| !o.failure_told) {
                    owed.failure_told = true;
                    self.status(
                        report,
                        status_code::DISABLED,
                        format!("stop not acknowledged, retrying every frame: {e}"),
                    );
                }
                Err(e)
            }
        }
    }

    /// One tracker frame: read the frame, Slicer's messages and the robot state, stream the
    /// transforms, run the gates, and move on the approach if it is safe. An owed stop is
    /// tried once.
    pub fn step(&mut self) -> StepReport {
        let mut report = StepReport::default();
        self.stop_tried = false;
        self.advance(&mut report);
        // A hold entered this step, or one on the tracker or Slicer side, before the robot.
        let _ = self.deliver_stop(&mut report);
        report
    }

    fn advance(&mut self, report: &mut StepReport) {
        let frame = match self.tracker.next_frame() {
            Ok(f) => f,
            Err(e) => {
                report.ended = e.kind() == DeviceErrorKind::Disconnected;
                self.enter_hold(Hold::TrackerLost(e.to_string()), report);
                return;
            }
        };
        let arrived = Instant::now();
        let received_s = self.clock.monotonic_s();
        self.step_unix_s = self.clock.unix_s();
        report.frame_number = Some(frame.frame_number);
        let first = self.last_frame.is_none();
        notify(|o| o.tracker_frame(&frame, first));
        // A tracker whose frame number or clock goes back (Motive restarted, a replayed or
        // forged stream) makes every pose seen before meaningless: forget the reference.
        if let Some((n, t)) = self.last_frame
            && (frame.frame_number < n || frame.timestamp_s < t)
        {
            tracing::warn!(
                from_frame = n,
                to_frame = frame.frame_number,
                from_s = t,
                to_s = frame.timestamp_s,
                "tracker frame number or timestamp went back: reference pose forgotten"
            );
            self.reference = None;
            self.window.clear();
        }
        self.last_frame = Some((frame.frame_number, frame.timestamp_s));
        let nav = &self.settings.navigation;
        let k_t_mi = frame
            .body(&nav.reference_body)
            .filter(|b| b.tracking_valid)
            .map(|b| b.pose);
        let k_t_i = frame
            .body(&nav.stylus_body)
            .filter(|b| b.tracking_valid)
            .map(|b| b.pose);
        if let Some(p) = k_t_mi {
            self.reference = Some((p, frame.timestamp_s, received_s));
            self.window.push(frame.timestamp_s, p);
        }
        self.stream_tracked(k_t_mi, k_t_i);
        report.streamed_after = Some(arrived.elapsed());
        report.streamed_since_arrival = self
            .tracker
            .arrival()
            .and_then(|t| std::time::SystemTime::now().duration_since(t).ok());
        match self.receive(report) {
            Ok(()) => self.slicer_lost = false,
            Err(e) if self.settings.safety.hold_on_slicer_loss => {
                self.enter_hold(Hold::SlicerLinkLost(e.to_string()), report);
                return;
            }
            Err(e) => {
                if !std::mem::replace(&mut self.slicer_lost, true) {
                    tracing::warn!(error = %e, "Slicer link lost (no hold: safety.hold_on_slicer_loss = false)");
                }
            }
        }
        // The owed stop first: through a lost link it is this step's reconnection attempt.
        if let Err(e) = self.deliver_stop(report) {
            self.enter_hold(
                Hold::RobotLinkLost(format!("stop not acknowledged: {e}")),
                report,
            );
            return;
        }
        match self.robot.state() {
            Ok(s) => {
                if !s.moving {
                    self.in_motion = None;
                }
                if let Some(r_t_k) = self.calibration.r_t_k {
                    let k_t_tool = r_t_k.inverse() * s.r_t_f * self.f_t_tool;
                    notify(|o| o.tool_pose(ToolPose::Reached, &k_t_tool));
                }
                self.robot_state = Some(s);
            }
            Err(e) => {
                self.enter_hold(Hold::RobotLinkLost(e.to_string()), report);
                return;
            }
        }
        self.stream_current();
        let ctx = FrameContext { frame: &frame };
        let mut ready = true;
        for (_, gate) in FRAME_GATES {
            match gate(self, &ctx, report) {
                Verdict::Pass => {}
                Verdict::Wait => ready = false,
                Verdict::Hold(h) => {
                    self.enter_hold(h, report);
                    return;
                }
            }
        }
        self.leave_hold(report);
        if ready && self.robot_state.is_some_and(|s| !s.moving) && self.in_motion.is_none() {
            self.next_motion(frame.frame_number, report);
            if report.command.is_some() {
                report.commanded_after = Some(arrived.elapsed());
            }
        }
    }

    /// Gate 1, stale tracking: the reference pose fresh by the tracker's clock and by the
    /// service's.
    fn gate_fresh(&mut self, ctx: &FrameContext<'_>, _: &mut StepReport) -> Verdict {
        let safety = &self.settings.safety;
        let age_ms = self
            .reference
            .map(|(_, t, _)| (ctx.frame.timestamp_s - t) * 1000.0);
        if !fresh(age_ms, safety.fresh_tracking_ms) {
            // The window starts afresh once the reference is back.
            self.window.clear();
            return Verdict::Hold(Hold::TrackingStale(age_ms));
        }
        // After the Slicer and robot reads of this step: the pose's age when it is used.
        let now = self.clock.monotonic_s();
        let late_ms = self.reference.map_or(0.0, |(_, _, at)| (now - at) * 1000.0);
        if late_ms > self.settings.safety.fresh_wall_ms {
            return Verdict::Hold(Hold::TrackingLate(late_ms));
        }
        Verdict::Pass
    }

    /// Gate 2, the marker-error watch: the reference body's mean marker error unchanged.
    fn gate_marker_watch(&mut self, ctx: &FrameContext<'_>, _: &mut StepReport) -> Verdict {
        let Some(watch) = self.marker_watch.as_mut() else {
            return Verdict::Pass;
        };
        let body = &self.settings.navigation.reference_body;
        let error = ctx
            .frame
            .body(body)
            .filter(|b| b.tracking_valid)
            .map(|b| b.mean_error_mm);
        let alarm = error.and_then(|e| watch.observe(e)).or(watch.alarm());
        match alarm {
            Some(alarm) => {
                if self.hold.is_none() {
                    tracing::error!(%alarm, "reference body's mean marker error changed: holding");
                }
                Verdict::Hold(Hold::MarkerErrorChanged(format!("{body} {alarm}")))
            }
            None => Verdict::Pass,
        }
    }

    /// Gate 3, the closed loop (where the tool carries a marker): the sphere nearest
    /// `K_T_R·R_T_F(q)·p_F` within the search radius against that prediction, every frame
    /// the robot stands still. Until it has passed at this standstill no leg goes (the
    /// start-up check, and the check before every leg); an alarm holds for the session.
    fn gate_closed_loop(&mut self, ctx: &FrameContext<'_>, report: &mut StepReport) -> Verdict {
        let (Some(cfg), Some(r_t_k), Some(robot)) = (
            self.settings.safety.closed_loop,
            self.calibration.r_t_k,
            self.robot_state,
        ) else {
            // No marker, no check; no chain: the target gates refuse every target.
            return Verdict::Pass;
        };
        let still = !robot.moving && self.in_motion.is_none();
        let Some(check) = self.closed_loop.as_mut() else {
            return Verdict::Pass;
        };
        let predicted = r_t_k
            .inverse()
            .transform_point(&robot.r_t_f.transform_point(&Point3::from(cfg.marker_f_mm)));
        let measured = ctx
            .frame
            .unlabelled
            .iter()
            .map(|p| (p, (p - predicted).norm()))
            .filter(|(_, d)| *d <= cfg.search_radius_mm)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(p, _)| *p);
        let Some(measured) = measured else {
            if let Some(a) = check.alarm() {
                return Verdict::Hold(Hold::ClosedLoop(a.to_string()));
            }
            if still && !std::mem::replace(&mut self.tool_marker_unseen_told, true) {
                self.status(
                    report,
                    STATUS_NOT_READY,
                    format!(
                        "closed loop: the tool's marker is not seen within {} mm of K_T_R·FK(q) at ({:.1}, {:.1}, {:.1}) mm in K: no motion until it is (safety.closed_loop)",
                        cfg.search_radius_mm, predicted.x, predicted.y, predicted.z
                    ),
                );
            }
            return Verdict::Wait;
        };
        self.tool_marker_unseen_told = false;
        match check.observe(&measured, &predicted, still) {
            LoopVerdict::Warming => Verdict::Wait,
            LoopVerdict::Within { .. } => Verdict::Pass,
            LoopVerdict::Alarm(a) => {
                tracing::warn!(alarm = %a, "closed loop: holding");
                Verdict::Hold(Hold::ClosedLoop(a.to_string()))
            }
        }
    }

    /// Gate 4, patient motion (module docs): holds when the model moves fast near the tool,
    /// waits while the window is too short to command from, re-targets a followed leg that
    /// moved beyond the dead band (within the envelope's follow bound).
    fn gate_patient_motion(&mut self, ctx: &FrameContext<'_>, report: &mut StepReport) -> Verdict {
        let policy = self.settings.navigation.patient_motion;
        let (Some(r_t_k), Some(mi_t_m), Some(robot)) = (
            self.calibration.r_t_k,
            self.calibration.mi_t_m,
            self.robot_state,
        ) else {
            // No chain, no motion: the target gates refuse every target with the reason.
            return Verdict::Pass;
        };
        let holding = matches!(self.motion, MotionState::Holding { .. });
        let Some(k_t_mi) = self
            .window
            .mean()
            .filter(|_| self.window.len() >= policy.average_frames)
        else {
            if holding {
                return Verdict::Hold(Hold::ReferenceMoving(None));
            }
            return Verdict::Wait;
        };
        let k_t_m = k_t_mi * mi_t_m;
        let tool_f = Point3::from(self.f_t_tool.translation());
        let tool_k = r_t_k
            .inverse()
            .transform_point(&robot.r_t_f.transform_point(&tool_f));
        let tool_m = k_t_m.inverse().transform_point(&tool_k);
        let followed = self.plan.as_ref().and_then(|p| p.current);
        let command = followed.and_then(|leg| {
            NavigationChain::new(r_t_k.inverse(), k_t_mi, mi_t_m, self.f_t_tool)
                .and_then(|c| c.flange_command(&leg.m_t_tool))
                .ok()
        });
        let speed = self.window.speed_at(&mi_t_m.transform_point(&tool_m));
        let obs = MotionObservation {
            t_s: ctx.frame.timestamp_s,
            command,
            tool_point_f: tool_f,
            command_error_mm: followed.map_or(0.0, |leg| self.command_error_mm(&leg)),
            speed_mm_s: speed,
            tool_to_model_mm: self.envelope.signed_distance(&tool_m).max(0.0),
        };
        let before = self.motion;
        let (next, decision) = decide(&policy, self.motion, &obs);
        self.motion = next;
        match decision {
            MotionDecision::Keep | MotionDecision::Settled => Verdict::Pass,
            MotionDecision::Hold | MotionDecision::Held => {
                if decision == MotionDecision::Hold {
                    tracing::warn!(
                        speed_mm_s = speed,
                        "the model moves fast near the tool: holding"
                    );
                }
                Verdict::Hold(Hold::ReferenceMoving(Some(speed)))
            }
            MotionDecision::Retarget(new) => {
                let moved_mm = match before {
                    MotionState::Following { command } => {
                        (command.transform_point(&tool_f) - new.transform_point(&tool_f)).norm()
                    }
                    _ => 0.0,
                };
                self.retarget(ctx.frame.frame_number, moved_mm, report)
            }
        }
    }

    /// Re-targets the followed leg from the window: stops a running motion, then sends the
    /// leg again. A command beyond the follow bound, or one another limit refuses, holds.
    fn retarget(&mut self, frame_number: u64, moved_mm: f64, report: &mut StepReport) -> Verdict {
        let Some(leg) = self.plan.as_ref().and_then(|p| p.current) else {
            return Verdict::Pass;
        };
        let command = match self.leg_command(&leg) {
            Ok(c) => c,
            Err(why) => return Verdict::Hold(Hold::FollowRefused(why.to_string())),
        };
        if self.moving() {
            if let Err(e) = self.robot.stop() {
                return Verdict::Hold(Hold::RobotLinkLost(format!("stop not acknowledged: {e}")));
            }
            report.stopped = true;
            self.in_motion = None;
        }
        self.send(frame_number, command, report);
        if report
            .command
            .as_ref()
            .is_some_and(|c| c.robot_refusal.is_none())
        {
            self.status(
                report,
                status_code::OK,
                format!("following the reference: the target moved {moved_mm:.2} mm, re-targeted"),
            );
        } else {
            self.plan = None;
            self.motion = MotionState::Idle;
        }
        Verdict::Pass
    }

    /// The motion bookkeeping of an idle robot: the next leg of the approach, or a new
    /// approach for a pending target that has its go.
    fn next_motion(&mut self, frame_number: u64, report: &mut StepReport) {
        if self.pending.is_some() && self.go {
            let Some(target) = self.pending.take() else {
                return;
            };
            self.go = false;
            match self.plan_for(&target) {
                Ok(plan) => {
                    self.last_sent = Some(target);
                    self.plan = Some(plan);
                }
                Err(why) => {
                    let why = why.to_string();
                    self.status(report, STATUS_NOT_READY, why.clone());
                    report.refused = Some(why);
                    return;
                }
            }
        }
        let (Some(plan), Some(state)) = (self.plan.as_ref(), self.robot_state) else {
            return;
        };
        if let (Some(leg), Some(sent)) = (plan.current, plan.sent_r_t_f) {
            let short_mm = (sent.translation() - state.r_t_f.translation()).norm();
            if short_mm > LEG_REACHED_MM {
                self.plan = None;
                let why = format!(
                    "the {} leg ended {short_mm:.1} mm short of its end: approach dropped; send a new Target",
                    leg.name
                );
                self.status(report, STATUS_NOT_READY, why.clone());
                report.refused = Some(why);
                return;
            }
        }
        let Some(leg) = self.plan.as_mut().and_then(|p| p.legs.pop_front()) else {
            return;
        };
        let command = self.leg_command(&leg);
        match command {
            Ok(command) => {
                if let Some(p) = self.plan.as_mut() {
                    p.current = Some(leg);
                }
                self.send(frame_number, command, report);
                if report
                    .command
                    .as_ref()
                    .is_some_and(|c| c.robot_refusal.is_some())
                {
                    self.plan = None;
                } else if let Some(c) = &report.command
                    && let MotionCommand::Ptp(t) | MotionCommand::Lin(t) = c.command
                {
                    self.motion = MotionState::Following { command: t.r_t_f };
                }
            }
            Err(why) => {
                self.plan = None;
                let why = why.to_string();
                self.status(report, STATUS_NOT_READY, why.clone());
                report.refused = Some(why);
            }
        }
    }

    /// The chain the commands come from: complete, verified, bound, with the reference
    /// tracked (the first target gates).
    fn chain(&self) -> Result<NavigationChain, Refusal> {
        let (Some(r_t_k), Some(mi_t_m)) = (self.calibration.r_t_k, self.calibration.mi_t_m) else {
            return Err(Refusal::ChainIncomplete {
                missing: self.calibration.missing(),
            });
        };
        if self.reference_replaced {
            return Err(Refusal::ReferenceReplaced);
        }
        match &self.environment {
            VerificationBinding::Refused(why) => {
                return Err(Refusal::EnvironmentRefused(why.clone()));
            }
            VerificationBinding::Valid { expires_unix_s }
                if self.step_unix_s > *expires_unix_s as f64 =>
            {
                return Err(Refusal::EnvironmentRefused(format!(
                    "R_T_K expired {:.1} h ago (safety.environment_max_age_h = {})",
                    (self.step_unix_s - *expires_unix_s as f64) / 3600.0,
                    self.settings.safety.environment_max_age_h
                )));
            }
            _ => {}
        }
        match &self.binding {
            VerificationBinding::Refused(why) => {
                return Err(Refusal::VerificationRefused(why.clone()));
            }
            VerificationBinding::Valid { expires_unix_s } => {
                // The injected clock: a replay judges the expiry at the recorded time.
                let now = self.step_unix_s;
                let expires = *expires_unix_s as f64;
                if now > expires {
                    return Err(Refusal::VerificationRefused(format!(
                        "verification.toml expired {:.1} h ago (safety.verification_max_age_h = {})",
                        (now - expires) / 3600.0,
                        self.settings.safety.verification_max_age_h
                    )));
                }
            }
            VerificationBinding::Unchecked => {}
        }
        self.calibration
            .verified(&self.settings.safety.verification_limits())?;
        let k_t_mi = self
            .reference_pose()
            .ok_or(Refusal::ReferenceNeverTracked)?;
        Ok(NavigationChain::new(
            r_t_k.inverse(),
            k_t_mi,
            mi_t_m,
            self.f_t_tool,
        )?)
    }

    /// The approach to a confirmed target, every leg through the target gates: the chain,
    /// the envelope (box, depth, tilt, step, clearance), the controller's speed, the reach.
    fn plan_for(&mut self, m_t_target: &Pose) -> Result<Plan, Refusal> {
        let chain = self.chain()?;
        if !self.model.solid_known() {
            return Err(Refusal::NoSolid {
                model: self.model.to_string(),
            });
        }
        self.plan_through(chain, m_t_target)
            .map_err(|e| match (e, &self.model) {
                (
                    Refusal::Envelope(
                        violation @ (Violation::InsideModel { .. } | Violation::Clearance { .. }),
                    ),
                    NavigationModel::Phantom { .. },
                ) => Refusal::PhantomEnvelope {
                    violation,
                    model: self.model.to_string(),
                },
                (e, _) => e,
            })
    }

    /// [`Self::plan_for`] past the chain and the model's solid.
    fn plan_through(&mut self, chain: NavigationChain, m_t_target: &Pose) -> Result<Plan, Refusal> {
        let approach = self.envelope.approach(m_t_target)?;
        let state = self.robot_state.ok_or(Refusal::RobotStateUnknown)?;
        let speed = self
            .robot
            .controller_speed()
            .map_err(|e| Refusal::ControllerUnknown(e.to_string()))?;
        self.envelope.check_speed(&speed)?;
        let r_t_m = chain.r_t_m();
        let m_t_r = r_t_m.inverse();
        let m_t_tool_now = m_t_r * state.r_t_f * self.f_t_tool;
        // The direct way first; when it passes too close to the model, the tool is lifted
        // straight up to the top of the workspace box first.
        let legs = match self.legs(&m_t_tool_now, &approach, false) {
            Ok(legs) => self.check_legs(legs, &m_t_tool_now, &state.joints, &r_t_m),
            Err(e) => Err(e),
        };
        let legs = match legs {
            Err(Refusal::Envelope(Violation::Clearance { .. })) => self
                .legs(&m_t_tool_now, &approach, true)
                .and_then(|l| self.check_legs(l, &m_t_tool_now, &state.joints, &r_t_m))?,
            other => other?,
        };
        Ok(Plan {
            m_t_target: *m_t_target,
            legs,
            current: None,
            anchor_r_t_m: r_t_m,
            sent_r_t_f: None,
        })
    }

    /// The legs from the tool's pose now to an approach: a back-out along the tool's axis
    /// when it rests on the model, a lift straight up to the top of the workspace box when
    /// asked, the stand-off, the way in.
    fn legs(
        &self,
        m_t_tool_now: &Pose,
        approach: &navtwin_core::envelope::Approach,
        lift: bool,
    ) -> Result<VecDeque<Leg>, Refusal> {
        let e = &self.envelope;
        let now = e.axis(m_t_tool_now);
        let mut legs = VecDeque::with_capacity(4);
        let mut from = *m_t_tool_now;
        if e.signed_distance(&now.tip) < e.settings().clearance_mm {
            let z = m_t_tool_now.rotation_matrix().column(2).into_owned();
            let back = Pose::from_translation(-z * e.settings().standoff_mm) * *m_t_tool_now;
            e.check_sweep(&ToolAxis {
                flange: now.flange,
                tip: e.axis(&back).tip,
            })?;
            legs.push_back(Leg {
                name: "back-out",
                motion: MotionKind::Lin,
                m_t_tool: back,
            });
            from = back;
        }
        let top = e.settings().box_max_mm[2] - 1.0;
        if lift && from.translation().z < top {
            let up = Vector3::new(0.0, 0.0, top - from.translation().z);
            legs.push_back(Leg {
                name: LIFT,
                motion: MotionKind::Lin,
                m_t_tool: Pose::from_translation(up) * from,
            });
        }
        legs.push_back(Leg {
            name: STANDOFF,
            motion: self.settings.navigation.motion,
            m_t_tool: approach.standoff,
        });
        legs.push_back(Leg {
            name: "target",
            motion: MotionKind::Lin,
            m_t_tool: approach.target,
        });
        Ok(legs)
    }

    /// Every leg from the joints the previous one ends at: reach, step and, for the lift
    /// and the way to the stand-off, the path's clearance (the back-out and the way in move
    /// along the tool's axis and were checked as sweeps).
    fn check_legs(
        &self,
        legs: VecDeque<Leg>,
        m_t_tool_now: &Pose,
        joints_now: &Joints,
        r_t_m: &Pose,
    ) -> Result<VecDeque<Leg>, Refusal> {
        let m_t_r = r_t_m.inverse();
        let (mut from, mut joints) = (*m_t_tool_now, *joints_now);
        for leg in &legs {
            let r_t_f = *r_t_m * leg.m_t_tool * self.f_t_tool.inverse();
            let target = CartesianTarget {
                r_t_f,
                status: None,
                turn: None,
            };
            let solved = self
                .kinematics
                .solve(&target, &joints)
                .map_err(|why| Refusal::OutOfReach { leg: leg.name, why })?;
            let a = Point3::from(from.translation());
            let b = Point3::from(leg.m_t_tool.translation());
            self.envelope.check_step(&a, &b)?;
            if leg.name == STANDOFF || leg.name == LIFT {
                let path = match leg.motion {
                    MotionKind::Ptp => joint_path(
                        &*self.kinematics,
                        &self.envelope,
                        &m_t_r,
                        &self.f_t_tool,
                        &joints,
                        &solved.joints,
                    ),
                    MotionKind::Lin => self.line_path(&from, &leg.m_t_tool),
                };
                self.envelope.check_path(&path)?;
            }
            joints = solved.joints;
            from = leg.m_t_tool;
        }
        Ok(legs)
    }

    /// The tool's axis (in M) along a LIN from `a` to `b`: the tip on the line, the
    /// orientation slerped, a pose a millimetre of tip travel (at most 2048).
    fn line_path(&self, a: &Pose, b: &Pose) -> Vec<ToolAxis> {
        let n = ((b.translation() - a.translation()).norm().ceil() as usize).clamp(1, 2048);
        (0..=n)
            .map(|k| self.envelope.axis(&a.interpolate(b, k as f64 / n as f64)))
            .collect()
    }

    /// The command for a leg from the current chain: the envelope's follow bound checked
    /// against the go's, the reach from the current joints (with the branch's S and T).
    fn leg_command(&self, leg: &Leg) -> Result<MotionCommand, Refusal> {
        let chain = self.chain()?;
        let plan = self.plan.as_ref().ok_or(Refusal::RobotStateUnknown)?;
        let p = Point3::from(plan.m_t_target.translation());
        let confirmed = plan.anchor_r_t_m.transform_point(&p);
        self.envelope
            .check_follow(&confirmed, &chain.r_t_m().transform_point(&p))?;
        let r_t_f = chain.flange_command(&leg.m_t_tool)?;
        let current = self
            .robot_state
            .map(|s| s.joints)
            .ok_or(Refusal::RobotStateUnknown)?;
        let solved = self
            .kinematics
            .solve(
                &CartesianTarget {
                    r_t_f,
                    status: None,
                    turn: None,
                },
                &current,
            )
            .map_err(|why| Refusal::OutOfReach { leg: leg.name, why })?;
        Ok(match leg.motion {
            MotionKind::Ptp => MotionCommand::Ptp(solved.target),
            MotionKind::Lin => MotionCommand::Lin(solved.target),
        })
    }

    /// Handles what Slicer sent since the last step. A calibration is taken only with
    /// `safety.accept_calibration_from_slicer`; otherwise it is ignored, logged and Slicer
    /// told. A `RefCalib` taken voids the verification `Mi_T_M` rested on.
    fn receive(&mut self, report: &mut StepReport) -> Result<(), DeviceError> {
        let Some(slicer) = self.slicer.as_mut() else {
            return Ok(());
        };
        let messages = slicer.poll_from()?;
        let accept = self.settings.safety.accept_calibration_from_slicer;
        let names = self.settings.navigation.device_names();
        for Received { peer, message } in messages {
            let (name, pose) = match message {
                SlicerMessage::Transform { name, pose } => (name, pose),
                SlicerMessage::Text { name, .. } if name == self.settings.navigation.go_name => {
                    self.receive_go(peer, report);
                    continue;
                }
                _ => continue,
            };
            match names.incoming_transform(&name) {
                // An unchanged Target re-sent (Slicer does so whenever its parent moves) is
                // not a new request while its motion stands.
                Some(IncomingTransform::Target)
                    if self.last_sent.is_some_and(|p| same_target(&p, &pose)) => {}
                Some(IncomingTransform::Target) => self.receive_target(pose, peer, report),
                Some(IncomingTransform::RefCalib | IncomingTransform::StyCalib) if !accept => {
                    tracing::warn!(
                        name,
                        "calibration from Slicer ignored (safety.accept_calibration_from_slicer = false)"
                    );
                    self.status(
                        report,
                        STATUS_NOT_READY,
                        format!(
                            "{name} ignored: calibrations from Slicer are off (safety.accept_calibration_from_slicer = false)"
                        ),
                    );
                }
                Some(IncomingTransform::RefCalib) => {
                    self.calibration.mi_t_m = Some(pose);
                    if !self.reference_replaced {
                        self.reference_replaced = true;
                        tracing::warn!(
                            "Mi_T_M replaced by a RefCalib from Slicer: motion refused until verified again"
                        );
                        self.status(
                            report,
                            STATUS_NOT_READY,
                            Refusal::ReferenceReplaced.to_string(),
                        );
                    }
                    save(
                        self.settings.reference_file.as_ref(),
                        ThesisCalibration::Reference,
                        &pose,
                    );
                }
                Some(IncomingTransform::StyCalib) => {
                    self.calibration.i_t_u = Some(pose);
                    save(
                        self.settings.stylus_file.as_ref(),
                        ThesisCalibration::Stylus,
                        &pose,
                    );
                }
                _ => {}
            }
        }
        Ok(())
    }

    /// A new `Target`: pending. With `confirm = "slicer"` it waits for its go, and an
    /// approach under way is stopped (a dragged target must not drag the robot).
    fn receive_target(&mut self, pose: Pose, peer: Option<PeerId>, report: &mut StepReport) {
        if let (Some((k_t_mi, _, _)), Some(mi_t_m)) = (self.reference, self.calibration.mi_t_m) {
            let k_t_target = k_t_mi * mi_t_m * pose;
            notify(|o| o.tool_pose(ToolPose::Target, &k_t_target));
        }
        self.pending = Some(pose);
        self.target_peer = peer;
        match self.settings.navigation.confirm {
            Confirm::None => self.go = true,
            Confirm::Slicer => {
                self.go = false;
                if self.plan.is_some() || self.moving() {
                    self.drop_plan();
                }
                let p = pose.translation();
                let go = self.settings.navigation.go_name.clone();
                self.status(
                    report,
                    status_code::OK,
                    format!(
                        "target at ({:.1}, {:.1}, {:.1}) mm pending: send the STRING {go} to move",
                        p.x, p.y, p.z
                    ),
                );
            }
        }
    }

    /// The go from Slicer: the pending target may move (the target gates still apply). Only
    /// a go on the connection that sent the target counts: another Slicer, or the same one
    /// reconnected, must send the target again.
    fn receive_go(&mut self, peer: Option<PeerId>, report: &mut StepReport) {
        if self.settings.navigation.confirm == Confirm::None {
            return;
        }
        if self.pending.is_some() && peer != self.target_peer {
            self.status(
                report,
                STATUS_NOT_READY,
                "go ignored: it came on another connection than the pending Target's; send the Target again from the Slicer that sends the go".into(),
            );
        } else if self.pending.is_some() {
            self.go = true;
        } else {
            self.status(
                report,
                STATUS_NOT_READY,
                "go ignored: no target pending; send a Target first".into(),
            );
        }
    }

    /// Streams the tracked and calibrated transforms to Slicer (before any robot read: the
    /// tracker → Slicer path does not wait on the robot's link).
    fn stream_tracked(&mut self, k_t_mi: Option<Pose>, k_t_i: Option<Pose>) {
        let Some(slicer) = self.slicer.as_mut() else {
            return;
        };
        let c = self.calibration;
        let names = self.settings.navigation.device_names();
        let mut out: Vec<(&str, Pose)> = Vec::with_capacity(4);
        if let Some(p) = k_t_mi {
            out.push((&names.reference_to_tracker, p));
            if let (Some(r_t_k), Some(mi_t_m)) = (c.r_t_k, c.mi_t_m) {
                out.push((&names.reference, r_t_k * p * mi_t_m));
            }
        }
        if let Some(p) = k_t_i {
            out.push((&names.stylus_to_tracker, p));
            if let (Some(r_t_k), Some(i_t_u)) = (c.r_t_k, c.i_t_u) {
                out.push((&names.stylus, r_t_k * p * i_t_u));
            }
        }
        // One write for the frame's transforms. A server with no Slicer connected drops
        // them; that is not a hold.
        let _ = slicer.send_transforms(&out);
    }

    /// Streams the robot's tool pose (`Current`) to Slicer, once the robot answered.
    fn stream_current(&mut self) {
        if let (Some(slicer), Some(s)) = (self.slicer.as_mut(), self.robot_state) {
            let current = self.settings.navigation.device_names().current;
            let _ = slicer.send_transform(&current, &(s.r_t_f * self.f_t_tool));
        }
    }

    /// The reference pose commands are computed from: the window's mean (the newest pose
    /// when the reference was not seen this frame).
    /// The standard error (mm) of a leg's command at the tool's point, from the window's
    /// scatter of the reference (0 before the window has three frames).
    fn command_error_mm(&self, leg: &Leg) -> f64 {
        self.calibration.mi_t_m.map_or(0.0, |mi_t_m| {
            let tool_m = Point3::from(leg.m_t_tool.translation());
            self.window
                .mean_error_at(&mi_t_m.transform_point(&tool_m))
                .unwrap_or(0.0)
        })
    }

    fn reference_pose(&self) -> Option<Pose> {
        self.window
            .mean()
            .or(self.reference.map(|(pose, _, _)| pose))
    }

    /// Sends a command: a robot's refusal is told to Slicer; anything else may have started
    /// the motion.
    fn send(&mut self, frame_number: u64, command: MotionCommand, report: &mut StepReport) {
        let Some(m_t_target) = self.plan.as_ref().map(|p| p.m_t_target) else {
            return;
        };
        let result = self.robot.command(&command);
        // Only a refusal is sure not to have started the motion (a lost reply may hide a
        // running one).
        if !matches!(result, Err(ref e) if e.kind() == DeviceErrorKind::Refused) {
            self.in_motion = Some(m_t_target);
            if let (MotionCommand::Ptp(t) | MotionCommand::Lin(t), Some(r_t_k)) =
                (&command, self.calibration.r_t_k)
            {
                let k_t_tool = r_t_k.inverse() * t.r_t_f * self.f_t_tool;
                notify(|o| o.tool_pose(ToolPose::Commanded, &k_t_tool));
            }
            if let (MotionCommand::Ptp(t) | MotionCommand::Lin(t), Some(p)) =
                (&command, self.plan.as_mut())
            {
                p.sent_r_t_f = Some(t.r_t_f);
            }
        }
        let robot_refusal = result.err().map(|e| e.to_string());
        if let Some(r) = &robot_refusal {
            self.status(
                report,
                status_code::UNKNOWN_ERROR,
                format!("robot refused the target: {r}"),
            );
        }
        let issued = IssuedCommand {
            frame_number,
            m_t_target,
            command,
            robot_refusal,
        };
        self.commands.push(issued.clone());
        report.command = Some(issued);
    }
}

/// Two targets the same to the wire's float32 precision (0.1 µm at 1 m, a microradian):
/// Slicer re-sending one, not a new one.
fn same_target(a: &Pose, b: &Pose) -> bool {
    let (angle, dist) = a.distance(b);
    angle < 1e-6 && dist < 1e-4
}

/// Whether a reference pose `age_ms` old (tracker clock) may command the robot: seen, not
/// from the future (age ≥ 0), and at most `limit_ms` old (1 µs of slack above for the
/// timestamps' floating-point steps).
fn fresh(age_ms: Option<f64>, limit_ms: f64) -> bool {
    age_ms.is_some_and(|a| a >= 0.0 && a <= limit_ms + 1e-3)
}

fn save(path: Option<&PathBuf>, which: ThesisCalibration, pose: &Pose) {
    if let Some(p) = path
        && let Err(e) = write_calibration(p, pose)
    {
        tracing::warn!(file = which.file_name(), error = %e, "calibration not saved");
    }
}

impl IssuedCommand {
    /// One JSON line: frame, motion type, the KUKA pose (X, Y, Z mm; A, B, C degrees) and the
    /// robot's refusal if any (what `navtwin live` and `navtwin replay` print).
    pub fn to_json_line(&self) -> String {
        let (kind, r_t_f) = match &self.command {
            MotionCommand::Ptp(t) => ("ptp", Some(t.r_t_f)),
            MotionCommand::Lin(t) => ("lin", Some(t.r_t_f)),
            MotionCommand::PtpJoints(_) => ("ptp_joints", None),
        };
        let k = r_t_f.map(|p| p.to_kuka());
        serde_json::json!({
            "frame": self.frame_number,
            "motion": kind,
            "x": k.map(|k| k.x), "y": k.map(|k| k.y), "z": k.map(|k| k.z),
            "a": k.map(|k| k.a), "b": k.map(|k| k.b), "c": k.map(|k| k.c),
            "refused": self.robot_refusal,
        })
        .to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::Solved;
    use navtwin_core::envelope::{ControllerSpeed, OperatingMode};
    use navtwin_core::motion_follow::MotionPolicy;
    use navtwin_core::{RigidBodyState, TrackerFrame};
    use navtwin_devices::openigtlink::names;
    use navtwin_testkit::{FakeRobot, FakeSlicer, Journal, Motion};
    use std::collections::VecDeque;

    /// Frames (number, timestamp s, reference seen) in order; then the stream ends.
    struct Script(VecDeque<(u64, f64, bool)>);

    impl Tracker for Script {
        fn next_frame(&mut self) -> Result<TrackerFrame, DeviceError> {
            let (frame_number, timestamp_s, seen) = self
                .0
                .pop_front()
                .ok_or_else(|| DeviceError::disconnected("end"))?;
            let reference = RigidBodyState {
                id: 2,
                name: "Reference".into(),
                pose: Pose::identity(),
                markers: vec![],
                mean_error_mm: 0.0,
                tracking_valid: true,
            };
            Ok(TrackerFrame {
                frame_number,
                timestamp_s,
                latency_ms: 10.0,
                rigid_bodies: if seen { vec![reference] } else { vec![] },
                unlabelled: vec![],
            })
        }
        fn frame_rate_hz(&self) -> f64 {
            100.0
        }
    }

    /// Kinematics that reach every pose, with the flange 300 mm beside the model all along
    /// a PTP (so the path's clearance holds).
    struct Reaches;

    impl Kinematics for Reaches {
        fn solve(&self, target: &CartesianTarget, current: &Joints) -> Result<Solved, IkError> {
            Ok(Solved {
                joints: *current,
                target: *target,
            })
        }
        fn flange(&self, _: &Joints) -> Pose {
            Pose::from_translation(Vector3::new(-300.0, 0.0, 0.0))
        }
    }

    /// The tool pointing down (its z along −z of M) with its tip at (x, y, z) mm in M.
    fn down_at(x: f64, y: f64, z: f64) -> Pose {
        Pose::from_parts(
            nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI),
            Vector3::new(x, y, z),
        )
    }

    /// A target the envelope takes: the tool pointing down 30 mm over the highest tower.
    fn down() -> Pose {
        down_at(50.0, 50.0, 60.0)
    }

    fn transform(name: &str, pose: Pose) -> SlicerMessage {
        SlicerMessage::Transform {
            name: name.into(),
            pose,
        }
    }

    fn service(frames: &[(u64, f64, bool)]) -> NavigationService {
        service_with(frames, None, SafetyConfig::default())
    }

    fn service_with(
        frames: &[(u64, f64, bool)],
        slicer: Option<FakeSlicer>,
        safety: SafetyConfig,
    ) -> NavigationService {
        service_over(
            Box::new(Script(frames.iter().copied().collect())),
            Box::new(FakeRobot::new()),
            slicer.map(|s| Box::new(s) as Box<dyn SlicerLink + Send>),
            safety,
        )
    }

    /// A service for the tests of the rules other than patient motion: the command from
    /// the newest frame (a window of one, the thesis' node), so a target goes at once.
    fn service_over(
        tracker: Box<dyn Tracker + Send>,
        robot: Box<dyn Robot + Send>,
        slicer: Option<Box<dyn SlicerLink + Send>>,
        safety: SafetyConfig,
    ) -> NavigationService {
        let one_frame = MotionPolicy {
            average_frames: 1,
            ..MotionPolicy::default()
        };
        service_moving(
            tracker,
            robot,
            slicer,
            safety,
            one_frame,
            EnvelopeSettings::default(),
        )
    }

    /// A service over these devices with a complete, verified identity calibration (R = K,
    /// M = Mi) and this patient-motion policy.
    fn service_moving(
        tracker: Box<dyn Tracker + Send>,
        robot: Box<dyn Robot + Send>,
        slicer: Option<Box<dyn SlicerLink + Send>>,
        safety: SafetyConfig,
        patient_motion: MotionPolicy,
        envelope: EnvelopeSettings,
    ) -> NavigationService {
        let calibration = CalibrationSet {
            r_t_k: Some(Pose::identity()),
            mi_t_m: Some(Pose::identity()),
            i_t_u: None,
            verification: Some(navtwin_core::Verification::judge(
                36,
                0.2,
                0.2,
                navtwin_core::VerificationThresholds::default(),
                0,
            )),
        };
        NavigationService::new(
            tracker,
            robot,
            slicer,
            Box::new(Reaches),
            calibration,
            ServiceSettings {
                navigation: NavigationConfig {
                    patient_motion,
                    confirm: Confirm::None,
                    ..NavigationConfig::default()
                },
                safety,
                envelope,
                reference_file: None,
                stylus_file: None,
                phantom: None,
            },
        )
        .unwrap()
    }

    /// The report of the second of two frames, a target set after the first.
    fn second_step_with_a_target(frames: &[(u64, f64, bool)]) -> StepReport {
        let mut s = service(frames);
        s.step();
        s.set_target(down());
        s.step()
    }

    #[test]
    fn an_unchanged_target_resent_by_slicer_is_not_a_new_motion_until_a_hold() {
        let a = down_at(20.0, 20.0, 60.0);
        let b = down_at(60.0, 20.0, 60.0);
        let slicer = FakeSlicer::default();
        for target in [a, a, a, b, b] {
            slicer.then(Ok(vec![transform(names::TARGET, target)]));
        }
        // A gap in the reference (a hold), then `b` once more: a new request.
        let mut frames: Vec<(u64, f64, bool)> =
            (0..5).map(|i| (i, i as f64 * 0.01, true)).collect();
        frames.extend([(5, 0.05, false), (6, 0.06, false), (7, 0.07, false)]);
        frames.extend((8..12).map(|i| (i, i as f64 * 0.01, true)));
        let mut s = service_with(&frames, Some(slicer.clone()), SafetyConfig::default());
        for _ in 0..5 {
            s.step();
        }
        let sent: Vec<Pose> = s.commands().iter().map(|c| c.m_t_target).collect();
        assert_eq!(sent, vec![a, b], "one motion per target");
        for _ in 0..4 {
            s.step();
        }
        slicer.then(Ok(vec![transform(names::TARGET, b)]));
        for _ in 0..3 {
            s.step();
        }
        assert_eq!(
            s.commands().len(),
            3,
            "after a hold the same target goes again"
        );
    }

    /// Frames whose reference body has the given mean marker errors (mm), 100 Hz.
    struct Errors(VecDeque<f64>, u64);

    impl Tracker for Errors {
        fn next_frame(&mut self) -> Result<TrackerFrame, DeviceError> {
            let e = self
                .0
                .pop_front()
                .ok_or_else(|| DeviceError::disconnected("end"))?;
            self.1 += 1;
            Ok(TrackerFrame {
                frame_number: self.1,
                timestamp_s: self.1 as f64 * 0.01,
                latency_ms: 10.0,
                rigid_bodies: vec![RigidBodyState {
                    id: 2,
                    name: "Reference".into(),
                    pose: Pose::identity(),
                    markers: vec![],
                    mean_error_mm: e,
                    tracking_valid: true,
                }],
                unlabelled: vec![],
            })
        }
        fn frame_rate_hz(&self) -> f64 {
            100.0
        }
    }

    #[test]
    fn a_change_of_the_references_mean_marker_error_holds_navigation_for_good() {
        // 0.12 ± 0.02 mm for 1.5 s (the baseline is the first second), then 0.5 mm.
        let mut errors: VecDeque<f64> = (0..150)
            .map(|i| if i % 2 == 0 { 0.10 } else { 0.14 })
            .collect();
        errors.extend(std::iter::repeat_n(0.5, 50));
        errors.extend(std::iter::repeat_n(0.12, 50));
        let slicer = FakeSlicer::default();
        let mut s = service_over(
            Box::new(Errors(errors, 0)),
            Box::new(FakeRobot::new()),
            Some(Box::new(slicer.clone())),
            SafetyConfig::default(),
        );
        for _ in 0..150 {
            assert!(s.step().hold.is_none());
        }
        let r = s.step();
        assert!(matches!(r.hold, Some(Hold::MarkerErrorChanged(_))), "{r:?}");
        assert!(slicer.said("camera may have been knocked"));
        // Back to its old value, the error does not lift the hold: the camera may still be off.
        for _ in 0..98 {
            s.step();
        }
        s.set_target(down());
        let r = s.step();
        assert!(r.command.is_none() && r.refused.is_some(), "{r:?}");
        assert!(matches!(r.hold, Some(Hold::MarkerErrorChanged(_))));
    }

    #[test]
    fn the_tracked_transforms_leave_before_the_robot_is_read() {
        let order = Journal::default();
        let mut s = service_over(
            Box::new(Script(
                [(1, 0.0, true), (2, 0.01, true)].into_iter().collect(),
            )),
            Box::new(FakeRobot::new().journal(&order)),
            Some(Box::new(FakeSlicer::new().journal(&order))),
            SafetyConfig::default(),
        );
        let r = s.step();
        assert!(r.streamed_after.is_some());
        s.step();
        let reference = format!("slicer transform {}", names::REFERENCE_TO_TRACKER);
        let order: Vec<String> = order
            .entries()
            .into_iter()
            .filter(|e| *e == reference || e == "robot state")
            .collect();
        assert_eq!(
            order,
            [&reference, "robot state", &reference, "robot state"]
        );
    }

    #[test]
    fn a_fresh_reference_lets_a_target_go() {
        let r = second_step_with_a_target(&[(1, 0.00, true), (2, 0.01, true)]);
        assert!(r.command.is_some() && r.hold.is_none(), "{r:?}");
    }

    #[test]
    fn a_tracker_clock_or_frame_number_going_back_forgets_the_reference() {
        // Frame 2 does not see Mi. Stamped 4 s before frame 1, frame 1's reference would be
        // −4 s old (not fresh); with its number falling back (Motive restarted) while the
        // clock runs on, it would be 10 ms old (fresh, were it not forgotten).
        for frames in [
            [(1, 5.0, true), (2, 1.0, false)],
            [(500, 5.00, true), (3, 5.01, false)],
        ] {
            let r = second_step_with_a_target(&frames);
            assert!(r.command.is_none(), "{frames:?}: {r:?}");
            assert!(matches!(r.hold, Some(Hold::TrackingStale(None))), "{r:?}");
        }
    }

    #[test]
    fn calibrations_from_slicer_are_ignored_unless_accepted_and_a_refcalib_voids_the_verification()
    {
        let frames = [(1, 0.00, true), (2, 0.01, true), (3, 0.02, true)];
        let moved = Pose::from_translation(Vector3::new(5.0, 0.0, 0.0));
        let calib = || {
            Ok(vec![
                transform(names::REF_CALIB, moved),
                transform(names::STY_CALIB, moved),
            ])
        };
        // Off (the default): Mi_T_M and I_T_U stay, Slicer is told, motion still goes.
        let slicer = FakeSlicer::default();
        slicer.then(calib());
        let mut s = service_with(&frames, Some(slicer.clone()), SafetyConfig::default());
        s.step();
        assert_eq!(s.calibration().mi_t_m, Some(Pose::identity()));
        assert_eq!(s.calibration().i_t_u, None);
        assert!(slicer.said("RefCalib ignored"), "{:?}", slicer.statuses());
        s.set_target(down());
        assert!(s.step().command.is_some());
        // On: taken, and every target is refused until verified again.
        let slicer = FakeSlicer::default();
        slicer.then(calib());
        let safety = SafetyConfig {
            accept_calibration_from_slicer: true,
            ..SafetyConfig::default()
        };
        let mut s = service_with(&frames, Some(slicer.clone()), safety);
        s.step();
        assert_eq!(s.calibration().mi_t_m, Some(moved));
        assert_eq!(s.calibration().i_t_u, Some(moved));
        s.set_target(down());
        let r = s.step();
        assert!(r.command.is_none(), "{r:?}");
        let why = r.refused.unwrap_or_default();
        assert!(why.contains("replaced by a RefCalib"), "{why}");
    }

    /// A robot that moves from a command until stopped.
    fn arm() -> FakeRobot {
        FakeRobot::new().moving(Motion::UntilStopped)
    }

    /// (commands, stops, moving) of an [`arm`].
    fn arm_counts(arm: &FakeRobot) -> (usize, usize, bool) {
        (arm.commands().len(), arm.stops(), arm.is_moving())
    }

    #[test]
    fn a_lost_slicer_drops_the_target_stops_the_motion_and_is_announced_when_back() {
        let frames: Vec<(u64, f64, bool)> = (0..6).map(|i| (i, i as f64 * 0.01, true)).collect();
        let lost = || Err(DeviceError::disconnected("Slicer lost"));
        for hold_on_slicer_loss in [true, false] {
            let slicer = FakeSlicer::default();
            slicer.then(Ok(vec![transform(names::TARGET, down())]));
            slicer.then(lost());
            slicer.then(lost());
            let arm = arm();
            let mut s = service_with(
                &frames,
                Some(slicer.clone()),
                SafetyConfig {
                    hold_on_slicer_loss,
                    ..SafetyConfig::default()
                },
            );
            s.robot = Box::new(arm.clone());
            assert!(s.step().command.is_some());
            assert_eq!(arm_counts(&arm), (1, 0, true));
            // Slicer gone mid-motion: the motion is stopped.
            let r = s.step();
            // A target set while Slicer is gone is dropped.
            s.set_target(down());
            let r2 = s.step();
            let back = s.step();
            let again = s.step();
            if hold_on_slicer_loss {
                assert!(matches!(r.hold, Some(Hold::SlicerLinkLost(_))), "{r:?}");
                assert!(r.stopped, "{r:?}");
                assert!(r2.refused.is_some() && r2.command.is_none(), "{r2:?}");
                assert_eq!(arm_counts(&arm), (1, 1, false));
                assert!(back.hold.is_none(), "{back:?}");
                assert!(
                    back.statuses
                        .iter()
                        .any(|(c, m)| *c == status_code::OK && m.contains("was: Slicer link lost")),
                    "{back:?}"
                );
                assert!(again.command.is_none(), "the dropped target never goes");
            } else {
                assert!(r.hold.is_none() && !r.stopped, "{r:?}");
                assert_eq!(arm_counts(&arm).1, 0, "no stop");
            }
        }
    }

    #[test]
    fn only_a_seen_pose_neither_from_the_future_nor_too_old_is_fresh() {
        assert!(fresh(Some(0.0), 10.0) && fresh(Some(10.0), 10.0));
        assert!(!fresh(None, 10.0));
        assert!(
            !fresh(Some(-0.0005), 10.0),
            "half a microsecond in the future"
        );
        assert!(!fresh(Some(10.01), 10.0) && !fresh(Some(f64::NAN), 10.0));
    }

    #[test]
    fn a_pose_older_than_the_wall_clock_limit_when_used_holds() {
        let frames = [(1, 0.00, true), (2, 0.01, true)];
        let safety = SafetyConfig {
            fresh_wall_ms: 20.0,
            ..SafetyConfig::default()
        };
        // A robot read of 40 ms: the frame is 40 ms old by the time a command would go,
        // while the tracker clock calls it 0 ms old.
        let mut s = service_with(&frames, None, safety);
        // A robot whose state read takes 40 ms: the frame is late by the wall clock.
        s.robot = Box::new(FakeRobot::new().slowed(std::time::Duration::from_millis(40)));
        s.step();
        s.set_target(down());
        let r = s.step();
        assert!(r.command.is_none(), "{r:?}");
        assert!(
            matches!(r.hold, Some(Hold::TrackingLate(ms)) if ms >= 40.0),
            "{r:?}"
        );
        // The same with a prompt robot: commanded.
        let mut s = service_with(&frames, None, safety);
        s.robot = Box::new(FakeRobot::new());
        s.step();
        s.set_target(down());
        assert!(s.step().command.is_some());
    }

    #[test]
    fn a_refused_or_expired_binding_refuses_every_target_with_its_reason() {
        let frames = [(1, 0.00, true), (2, 0.01, true)];
        let now = navtwin_devices::clock::unix_now_s();
        for (binding, refused) in [
            (
                VerificationBinding::Refused("another reference file".into()),
                Some("another reference file"),
            ),
            (
                VerificationBinding::Valid {
                    expires_unix_s: now - 7200,
                },
                Some("expired 2.0 h ago"),
            ),
            (
                VerificationBinding::Valid {
                    expires_unix_s: now + 3600,
                },
                None,
            ),
            (VerificationBinding::Unchecked, None),
        ] {
            let mut s = service(&frames);
            s.bind_verification(binding.clone());
            s.step();
            s.set_target(down());
            let r = s.step();
            match refused {
                Some(why) => {
                    assert!(r.command.is_none(), "{binding:?}: {r:?}");
                    let said = r.refused.unwrap_or_default();
                    assert!(
                        said.contains("Mi_T_M unverified") && said.contains(why),
                        "{said}"
                    );
                }
                None => assert!(r.command.is_some(), "{binding:?}: {r:?}"),
            }
        }
    }

    /// Frame `n` at 100 Hz, the reference body tracked at `pose`.
    fn reference_frame(n: u64, pose: Pose) -> TrackerFrame {
        TrackerFrame {
            frame_number: n,
            timestamp_s: n as f64 * 0.01,
            latency_ms: 1.0,
            rigid_bodies: vec![RigidBodyState {
                id: 2,
                name: "Reference".into(),
                pose,
                markers: vec![],
                mean_error_mm: 0.0,
                tracking_valid: true,
            }],
            unlabelled: vec![],
        }
    }

    /// A reference tracked at 100 Hz whose pose at frame n is `pose(n)`, for `frames` frames.
    struct Moving {
        n: u64,
        frames: u64,
        pose: fn(u64) -> Pose,
    }

    impl Tracker for Moving {
        fn next_frame(&mut self) -> Result<TrackerFrame, DeviceError> {
            if self.n >= self.frames {
                return Err(DeviceError::disconnected("end"));
            }
            let n = self.n;
            self.n += 1;
            Ok(reference_frame(n, (self.pose)(n)))
        }
        fn frame_rate_hz(&self) -> f64 {
            100.0
        }
    }

    /// A robot whose flange (at joints 0) starts at `r_t_f` and jumps to each command's
    /// pose, moving for the first `busy` state reads after it; it records the commands
    /// and stops.
    fn parked(r_t_f: Pose, busy: usize) -> FakeRobot {
        FakeRobot::new()
            .at([0.0; 6], r_t_f)
            .following()
            .moving(Motion::Reads(busy))
    }

    /// A service with the default follow/hold policy over a reference moving as `pose`
    /// and a robot parked with its tool's point (100 mm along flange z) at `tool_k` in K.
    fn moving_service(
        pose: fn(u64) -> Pose,
        frames: u64,
        tool_k: Vector3<f64>,
        busy: usize,
    ) -> (NavigationService, FakeRobot) {
        let asked = parked(
            Pose::from_translation(tool_k - Vector3::new(0.0, 0.0, 100.0)),
            busy,
        );
        let robot = asked.clone();
        let s = service_moving(
            Box::new(Moving { n: 0, frames, pose }),
            Box::new(robot),
            None,
            SafetyConfig::default(),
            MotionPolicy::default(),
            // The slide below moves the model 5 mm, the default bound: these tests are of
            // following, the bound has its own.
            EnvelopeSettings {
                follow_bound_mm: 10.0,
                ..EnvelopeSettings::default()
            },
        );
        (s, asked)
    }

    /// The tool's point (mm, in R = K) that a command puts the 100 mm tool at.
    fn tool_of(c: &MotionCommand) -> Vector3<f64> {
        let (MotionCommand::Ptp(t) | MotionCommand::Lin(t)) = c else {
            panic!("{c:?}")
        };
        t.r_t_f
            .transform_point(&nalgebra::Point3::new(0.0, 0.0, 100.0))
            .coords
    }

    #[test]
    fn a_target_waits_for_a_full_window_of_the_reference() {
        let (mut s, asked) = moving_service(
            |_| Pose::identity(),
            20,
            Vector3::new(150.0, 50.0, 100.0),
            0,
        );
        s.set_target(down());
        let first = (0..20)
            .position(|_| s.step().command.is_some())
            .expect("a command");
        // The tenth frame fills the default window of ten.
        assert_eq!(first, 9);
        assert_eq!(asked.commands().len(), 1);
    }

    #[test]
    fn a_reference_sliding_far_from_the_tool_is_followed_beyond_the_dead_band() {
        // Static for 0.2 s, then sliding along x at 10 mm/s for 0.5 s (5 mm), then still.
        fn slide(n: u64) -> Pose {
            let x = 0.1 * (n.clamp(20, 70) - 20) as f64;
            Pose::from_translation(Vector3::new(x, 0.0, 0.0))
        }
        let target = down_at(50.0, 50.0, 40.0);
        let (mut s, asked) = moving_service(slide, 120, Vector3::new(150.0, 50.0, 100.0), 5);
        s.step();
        s.set_target(target);
        let reports: Vec<StepReport> = (1..120).map(|_| s.step()).collect();
        assert!(reports.iter().all(|r| r.hold.is_none()), "{reports:?}");
        let (commands, stops) = (asked.commands(), asked.stops());
        // The two legs of the approach (stand-off, then in), then the re-targets: 5 mm in
        // steps just over the 0.2 mm dead band, one command per ~0.2 mm, not one per frame
        // (50 frames of motion).
        let n = commands.len();
        let retargets = n - 2;
        assert!((9..=25).contains(&retargets), "{n} commands");
        let end = tool_of(commands.last().unwrap());
        let moved = Vector3::new(55.0, 50.0, 40.0);
        assert!((end - moved).norm() <= 0.2 + 1e-9, "{end:?}");
        let told = reports
            .iter()
            .flat_map(|r| &r.statuses)
            .filter(|(code, m)| *code == status_code::OK && m.contains("following the reference"))
            .count();
        assert_eq!(told, retargets, "one STATUS per re-target");
        // A re-target of a running motion stops it first.
        assert!(stops >= 1, "{stops} stops");
    }

    #[test]
    fn a_fast_nudge_near_the_model_holds_and_no_command_goes_until_it_settles() {
        // Still for 0.2 s, pushed 10 mm along x at 100 mm/s, then still.
        fn nudge(n: u64) -> Pose {
            Pose::from_translation(Vector3::new((n.clamp(20, 30) - 20) as f64, 0.0, 0.0))
        }
        // The tool's point 11 mm above the highest tower (29 mm) of the mock-up in M = K.
        let (mut s, asked) = moving_service(nudge, 100, Vector3::new(50.0, 50.0, 40.0), 1000);
        let target = down_at(50.0, 50.0, 40.0);
        s.set_target(target);
        let mut reports = Vec::new();
        for n in 0..100 {
            if n == 40 {
                s.set_target(target); // while held: refused
            }
            reports.push(s.step());
        }
        let held: Vec<usize> = (0..100).filter(|&n| reports[n].hold.is_some()).collect();
        let (&first, &last) = (held.first().expect("a hold"), held.last().unwrap());
        assert!(
            matches!(reports[first].hold, Some(Hold::ReferenceMoving(Some(v))) if v > 20.0),
            "{:?}",
            reports[first]
        );
        assert_eq!(held.len(), last - first + 1, "one hold, unbroken");
        // It starts within 30 ms of the push (frames 20–30): the window's speed lags the
        // push by a few frames, during which the rule follows what it has seen. It lasts
        // 0.3 s beyond the push's end.
        assert!((21..=23).contains(&first), "hold from frame {first}");
        assert!(last >= 30 + 30, "hold to frame {last}");
        let said: Vec<&(u16, String)> = reports[first].statuses.iter().collect();
        assert!(
            said.iter()
                .any(|(c, m)| *c == STATUS_NOT_READY && m.contains("mm/s near the tool")),
            "{said:?}"
        );
        // The running motion was stopped; the target set while held was refused.
        assert!(reports[first].stopped, "{:?}", reports[first]);
        assert!(reports[40].refused.is_some(), "{:?}", reports[40]);
        // No command from the hold on (none after it either: no new target came).
        let before = reports[..first]
            .iter()
            .filter(|r| r.command.is_some())
            .count();
        assert!(reports[first..].iter().all(|r| r.command.is_none()));
        assert_eq!(asked.commands().len(), before);
        // Released with STATUS OK once calm.
        assert!(
            reports[last + 1]
                .statuses
                .iter()
                .any(|(c, m)| *c == status_code::OK && m.contains("navigation ready")),
            "{:?}",
            reports[last + 1]
        );
    }

    /// A service over a still reference (identity chain: R = K = Mi = M) and a robot that
    /// jumps to each command, its tool's tip parked 40 mm over the model, with `confirm` and
    /// the default envelope; the robot's controller as given.
    fn gated(
        confirm: Confirm,
        controller: ControllerSpeed,
        slicer: Option<FakeSlicer>,
    ) -> (NavigationService, FakeRobot) {
        let asked = parked(
            down_at(50.0, 50.0, 70.0) * Pose::from_translation(-Vector3::z() * 100.0),
            0,
        )
        .with_controller(controller);
        let robot = asked.clone();
        let frames: Vec<(u64, f64, bool)> = (0..200).map(|i| (i, i as f64 * 0.01, true)).collect();
        let mut s = service_over(
            Box::new(Script(frames.into_iter().collect())),
            Box::new(robot),
            slicer.map(|s| Box::new(s) as Box<dyn SlicerLink + Send>),
            SafetyConfig::default(),
        );
        s.settings.navigation.confirm = confirm;
        (s, asked)
    }

    const T1_30: ControllerSpeed = ControllerSpeed {
        mode: OperatingMode::T1,
        override_percent: 30.0,
    };

    #[test]
    fn an_approach_goes_to_the_stand_off_then_in_along_the_tools_axis() {
        let (mut s, asked) = gated(Confirm::None, T1_30, None);
        s.step();
        let target = down_at(23.0, 23.0, 7.0); // the top of tower (2, 2), 7 mm high
        s.set_target(target);
        for _ in 0..4 {
            s.step();
        }
        let tips: Vec<(bool, Vector3<f64>)> = asked
            .commands()
            .iter()
            .map(|c| (matches!(c, MotionCommand::Lin(_)), tool_of(c)))
            .collect();
        assert_eq!(tips.len(), 2, "{tips:?}");
        assert!(!tips[0].0 && (tips[0].1 - Vector3::new(23.0, 23.0, 17.0)).norm() < 1e-9);
        assert!(tips[1].0 && (tips[1].1 - Vector3::new(23.0, 23.0, 7.0)).norm() < 1e-9);
    }

    #[test]
    fn each_limit_of_the_envelope_refuses_with_its_name_and_nothing_moves() {
        let tilted = Pose::from_parts(
            nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), 2.0),
            Vector3::new(50.0, 50.0, 60.0),
        );
        let cases = [
            // Ten millimetres inside the corner tower (1, 1), 19 mm high.
            (down_at(5.0, 5.0, 9.0), "envelope.max_depth_mm"),
            // 500 mm above the model.
            (
                down_at(50.0, 50.0, 500.0),
                "envelope.box_min_mm / box_max_mm",
            ),
            // Beside it, beyond the box.
            (
                down_at(-150.0, 50.0, 20.0),
                "envelope.box_min_mm / box_max_mm",
            ),
            // The tool pointing up out of the model: its axis runs through the model …
            (
                Pose::from_translation(Vector3::new(50.0, 50.0, 60.0)),
                "envelope.max_depth_mm",
            ),
            // … and high above it (its axis down a groove, clear of the model), still up.
            (
                Pose::from_translation(Vector3::new(50.0, 50.0, 120.0)),
                "envelope.max_tilt_deg",
            ),
            (tilted, "envelope.max_tilt_deg"),
        ];
        for (target, limit) in cases {
            let (mut s, asked) = gated(Confirm::None, T1_30, None);
            s.step();
            s.set_target(target);
            let r = s.step();
            let why = r.refused.clone().unwrap_or_default();
            assert!(why.contains(limit), "{limit}: {r:?}");
            assert!(
                r.statuses
                    .iter()
                    .any(|(c, m)| *c == STATUS_NOT_READY && m.contains(limit)),
                "{r:?}"
            );
            for _ in 0..3 {
                s.step();
            }
            assert!(asked.commands().is_empty(), "{limit}: moved");
        }
    }

    /// The `gated` service navigating on the phantom of a markups file (this crate's
    /// markups writer, LPS as Slicer writes): four fiducials spanning x, y ∈ [20, 80] mm,
    /// z ∈ [40, 50] mm in M — above the mock-up's towers (29 mm at most), so a target in it
    /// is one the mock-up would take.
    fn on_phantom(dir: &std::path::Path, margin_mm: Option<f64>) -> (NavigationService, FakeRobot) {
        let file = dir.join("phantom.mrk.json");
        let points = [
            Point3::new(20.0, 20.0, 40.0),
            Point3::new(80.0, 20.0, 50.0),
            Point3::new(80.0, 80.0, 40.0),
            Point3::new(20.0, 80.0, 45.0),
        ];
        navtwin_devices::markups::Markups::from_positions("phantom", &points)
            .write_mrk_json(&file)
            .unwrap();
        let (mut s, asked) = gated(Confirm::None, T1_30, None);
        s.settings.phantom = Some(PhantomSource { file, margin_mm });
        s.model = PhantomSource::model(s.settings.phantom.as_ref()).unwrap();
        s.envelope = Envelope::new(
            s.settings.envelope.clone(),
            cuboids(&s.model),
            s.settings.navigation.tool_length_mm,
        )
        .unwrap();
        (s, asked)
    }

    /// The first step's refusal of `target`, after three more steps with nothing sent.
    fn refusal_of(mut s: NavigationService, asked: &FakeRobot, target: Pose) -> String {
        s.step();
        s.set_target(target);
        let r = s.step();
        for _ in 0..3 {
            s.step();
        }
        assert!(asked.commands().is_empty(), "moved: {r:?}");
        r.statuses
            .iter()
            .find(|(c, _)| *c == STATUS_NOT_READY)
            .map(|(_, m)| m.clone())
            .unwrap_or_default()
    }

    #[test]
    fn a_target_inside_the_phantom_is_refused_naming_it_and_the_mockup_stays_the_default() {
        let d = tempfile::tempdir().unwrap();
        // 5 mm under the fiducials' top (z = 50 mm), 7 mm inside the box grown by 2 mm;
        // 16 mm above the mock-up's highest tower.
        let inside = down_at(50.0, 50.0, 45.0);
        let (s, asked) = on_phantom(d.path(), Some(2.0));
        let why = refusal_of(s, &asked, inside);
        assert!(
            why.contains("envelope.max_depth_mm")
                && why.contains(
                    "the phantom phantom.mrk.json (its fiducials' bounding box grown by 2 mm)"
                ),
            "{why}"
        );
        // Without a phantom (the default) the same target is between the mock-up's towers.
        let (mut s, asked) = gated(Confirm::None, T1_30, None);
        assert_eq!(s.model, NavigationModel::Mockup(NominalMockup::cnc()));
        s.step();
        s.set_target(inside);
        for _ in 0..4 {
            s.step();
        }
        assert!(!asked.commands().is_empty(), "the mock-up refused it");
        // Above the grown box (its top at z = 52 mm) the phantom takes a target …
        let (mut s, asked) = on_phantom(d.path(), Some(2.0));
        s.step();
        s.set_target(down_at(50.0, 50.0, 65.0));
        for _ in 0..4 {
            s.step();
        }
        assert_eq!(asked.commands().len(), 2, "stand-off and in");
        // … and a phantom of points only, no margin stated, takes none, saying why.
        let (s, asked) = on_phantom(d.path(), None);
        let why = refusal_of(s, &asked, down_at(50.0, 50.0, 65.0));
        assert!(
            why.contains("phantom.mrk.json (fiducials only, no solid)")
                && why.contains("calibration] phantom_margin_mm"),
            "{why}"
        );
    }

    #[test]
    fn a_controller_above_its_speed_bound_or_out_of_mode_moves_nothing() {
        for (controller, limit) in [
            (
                ControllerSpeed {
                    mode: OperatingMode::Aut,
                    override_percent: 100.0,
                },
                "envelope.max_stop_distance_mm",
            ),
            (
                ControllerSpeed {
                    mode: OperatingMode::Aut,
                    override_percent: 16.0,
                },
                "",
            ),
        ] {
            let (mut s, asked) = gated(Confirm::None, controller, None);
            s.step();
            s.set_target(down());
            let r = s.step();
            if limit.is_empty() {
                assert!(r.command.is_some(), "{r:?}");
            } else {
                assert!(r.refused.unwrap_or_default().contains(limit));
                assert!(asked.commands().is_empty());
            }
        }
    }

    #[test]
    fn a_target_without_a_go_does_not_move_and_a_new_one_after_the_go_stops_and_waits() {
        let slicer = FakeSlicer::default();
        let (mut s, asked) = gated(Confirm::Slicer, T1_30, Some(slicer.clone()));
        s.step();
        slicer.then(Ok(vec![transform(names::TARGET, down())]));
        for _ in 0..10 {
            assert!(s.step().command.is_none());
        }
        assert!(slicer.said("pending: send the STRING Go"));
        assert!(asked.commands().is_empty());
        let go = SlicerMessage::Text {
            name: "Go".into(),
            text: "1".into(),
        };
        slicer.then(Ok(vec![go.clone()]));
        assert!(s.step().command.is_some(), "the go moves it");
        // Busy now: a new target stops the motion and waits for its own go.
        let arm = arm();
        s.robot = Box::new(arm.clone());
        arm.set_moving(true);
        s.step();
        slicer.then(Ok(vec![transform(
            names::TARGET,
            down_at(40.0, 40.0, 60.0),
        )]));
        let r = s.step();
        assert!(r.stopped && r.command.is_none(), "{r:?}");
        assert_eq!(arm_counts(&arm), (0, 1, false));
        for _ in 0..5 {
            assert!(s.step().command.is_none());
        }
        // A go with nothing pending is refused, and said so.
        let (mut idle, _) = gated(Confirm::Slicer, T1_30, Some(slicer.clone()));
        slicer.then(Ok(vec![go]));
        idle.step();
        assert!(slicer.said("go ignored: no target pending"));
    }

    #[test]
    fn only_a_go_on_the_targets_connection_moves_it() {
        let slicer = FakeSlicer::default();
        let (mut s, asked) = gated(Confirm::Slicer, T1_30, Some(slicer.clone()));
        s.step();
        let (first, second) = (Some(PeerId(1)), Some(PeerId(2)));
        slicer.then_from(first, Ok(vec![transform(names::TARGET, down())]));
        s.step();
        let go = || {
            Ok(vec![SlicerMessage::Text {
                name: "Go".into(),
                text: "1".into(),
            }])
        };
        slicer.then_from(second, go());
        for _ in 0..5 {
            assert!(s.step().command.is_none(), "a go from another connection");
        }
        assert!(slicer.said("go ignored: it came on another connection"));
        assert!(asked.commands().is_empty());
        slicer.then_from(first, go());
        assert!(
            s.step().command.is_some(),
            "the target's own connection's go"
        );
    }

    /// The reference still at the identity and the tool's sphere where the flange of the
    /// robot's last command (or `start`) puts `marker_f`, moved by `off(n)` at frame n.
    struct ToolSeen {
        n: u64,
        start: Pose,
        marker_f: Point3<f64>,
        off: fn(u64) -> Vector3<f64>,
        asked: FakeRobot,
    }

    impl Tracker for ToolSeen {
        fn next_frame(&mut self) -> Result<TrackerFrame, DeviceError> {
            let n = self.n;
            self.n += 1;
            let flange = match self.asked.commands().last() {
                Some(MotionCommand::Ptp(t) | MotionCommand::Lin(t)) => t.r_t_f,
                _ => self.start,
            };
            let mut f = reference_frame(n, Pose::identity());
            f.unlabelled = vec![flange.transform_point(&self.marker_f) + (self.off)(n)];
            Ok(f)
        }
        fn frame_rate_hz(&self) -> f64 {
            100.0
        }
    }

    /// A service with the closed loop on (the sphere 60 mm along flange z) over [`ToolSeen`].
    fn closed_loop_service(
        off: fn(u64) -> Vector3<f64>,
        slicer: Option<FakeSlicer>,
    ) -> (NavigationService, FakeRobot) {
        let start = down_at(50.0, 50.0, 70.0) * Pose::from_translation(-Vector3::z() * 100.0);
        let asked = parked(start, 0);
        let safety = SafetyConfig {
            closed_loop: Some(crate::config::ClosedLoopConfig {
                marker_f_mm: [0.0, 0.0, 60.0],
                search_radius_mm: 10.0,
                rule: Default::default(),
            }),
            ..SafetyConfig::default()
        };
        let s = service_over(
            Box::new(ToolSeen {
                n: 0,
                start,
                marker_f: Point3::new(0.0, 0.0, 60.0),
                off,
                asked: asked.clone(),
            }),
            Box::new(asked.clone()),
            slicer.map(|s| Box::new(s) as Box<dyn SlicerLink + Send>),
            safety,
        );
        (s, asked)
    }

    #[test]
    fn the_closed_loop_passes_before_the_first_leg_and_holds_when_the_tool_leaves_the_prediction() {
        // ±0.05 mm of jitter and a 0.3 mm static chain error: a full window (10 frames) at
        // the start pose, then the first leg; the second leg after a window at the stand-off.
        fn jitter(n: u64) -> Vector3<f64> {
            Vector3::new(
                0.3 + if n.is_multiple_of(2) { 0.05 } else { -0.05 },
                0.0,
                0.0,
            )
        }
        let (mut s, asked) = closed_loop_service(jitter, None);
        s.step();
        s.set_target(down());
        let first = (0..30).position(|_| s.step().command.is_some());
        assert!(matches!(first, Some(k) if k >= 8), "{first:?}");
        for _ in 0..30 {
            s.step();
        }
        assert_eq!(asked.commands().len(), 2, "stand-off, then in");

        // The tool's marker 2 mm off the prediction (a bumped camera, a wrong R_T_K): the
        // band; no motion, and the hold stays when the marker comes back.
        fn off_band(n: u64) -> Vector3<f64> {
            Vector3::new(if n < 40 { 0.0 } else { 2.0 }, 0.0, 0.0)
        }
        let (mut s, asked) = closed_loop_service(off_band, None);
        let reports: Vec<StepReport> = (0..60).map(|_| s.step()).collect();
        let held = reports.iter().find_map(|r| r.hold.clone()).expect("a hold");
        assert!(
            matches!(&held, Hold::ClosedLoop(why) if why.contains("band_mm")),
            "{held:?}"
        );
        s.set_target(down());
        for _ in 0..20 {
            assert!(s.step().command.is_none());
        }
        assert!(asked.commands().is_empty());

        // A 0.4 mm jump while the robot stands still, inside the band: the change rule.
        fn jump(n: u64) -> Vector3<f64> {
            Vector3::new(0.0, if n < 40 { 0.0 } else { 0.4 }, 0.0)
        }
        let (mut s, _) = closed_loop_service(jump, None);
        let held = (0..60).find_map(|_| s.step().hold);
        assert!(
            matches!(&held, Some(Hold::ClosedLoop(why)) if why.contains("stood still")),
            "{held:?}"
        );
    }

    #[test]
    fn no_motion_while_the_tools_marker_is_not_seen_where_the_robot_puts_it() {
        // 30 mm off: outside the search radius, so not the tool's marker.
        fn far(_: u64) -> Vector3<f64> {
            Vector3::new(30.0, 0.0, 0.0)
        }
        let slicer = FakeSlicer::default();
        let (mut s, asked) = closed_loop_service(far, Some(slicer.clone()));
        s.step();
        s.set_target(down());
        for _ in 0..50 {
            assert!(s.step().command.is_none());
        }
        assert!(asked.commands().is_empty());
        assert!(slicer.said("the tool's marker is not seen within 10 mm"));
    }

    #[test]
    fn a_reference_creeping_beyond_the_follow_bound_holds() {
        // Still for 0.2 s, then creeping along x at 10 mm/s for 1 s (10 mm), far from the
        // tool: followed up to 5 mm (envelope.follow_bound_mm), then held.
        fn creep(n: u64) -> Pose {
            Pose::from_translation(Vector3::new(0.1 * (n.clamp(20, 120) - 20) as f64, 0.0, 0.0))
        }
        let asked = parked(Pose::from_translation(Vector3::new(150.0, 50.0, 0.0)), 0);
        let robot = asked.clone();
        let mut s = service_moving(
            Box::new(Moving {
                n: 0,
                frames: 160,
                pose: creep,
            }),
            Box::new(robot),
            None,
            SafetyConfig::default(),
            MotionPolicy::follow_only(),
            EnvelopeSettings::default(),
        );
        s.step();
        s.set_target(down_at(50.0, 50.0, 40.0));
        let reports: Vec<StepReport> = (1..160).map(|_| s.step()).collect();
        let first = reports
            .iter()
            .position(|r| matches!(r.hold, Some(Hold::FollowRefused(_))))
            .expect("a hold");
        assert!(
            format!("{:?}", reports[first].hold).contains("envelope.follow_bound_mm"),
            "{:?}",
            reports[first]
        );
        // No command after the hold, and none ever put the tip beyond the bound.
        assert!(reports[first..].iter().all(|r| r.command.is_none()));
        for c in &asked.commands() {
            let tip = tool_of(c);
            let confirmed = Vector3::new(50.0, 50.0, 40.0);
            let standoff = Vector3::new(50.0, 50.0, 50.0);
            let d = (tip - confirmed).norm().min((tip - standoff).norm());
            assert!(d <= 5.0 + 1e-9, "a command {d:.3} mm from its leg");
        }
    }

    /// A tracker whose reference jumps and creeps at random (a seeded draw), 100 Hz.
    struct Hostile {
        rng: navtwin_core::seeded::SeededRng,
        n: u64,
        offset: Vector3<f64>,
    }

    impl Tracker for Hostile {
        fn next_frame(&mut self) -> Result<TrackerFrame, DeviceError> {
            use rand::RngExt;
            self.n += 1;
            let r: f64 = self.rng.random();
            if r < 0.01 {
                self.offset = Vector3::from_fn(|_, _| self.rng.random_range(-200.0..200.0));
            } else if r < 0.5 {
                self.offset += Vector3::from_fn(|_, _| self.rng.random_range(-0.5..0.5));
            }
            Ok(reference_frame(self.n, Pose::from_translation(self.offset)))
        }
        fn frame_rate_hz(&self) -> f64 {
            100.0
        }
    }

    /// A Slicer that sends, each step, a hostile Target (any pose, NaN, huge, inside the
    /// model, behind the robot), a go, both or nothing, at random; it keeps the targets it
    /// sent a go for. Not testkit's `FakeSlicer`: the property below needs, beside each
    /// random poll, which target its go confirmed, drawn from its own seeded generator.
    struct HostileSlicer {
        rng: navtwin_core::seeded::SeededRng,
        last: Option<Pose>,
        confirmed: std::sync::Arc<std::sync::Mutex<Vec<Pose>>>,
    }

    impl HostileSlicer {
        fn target(&mut self) -> Pose {
            use rand::RngExt;
            let rng = &mut self.rng;
            let coord = |rng: &mut navtwin_core::seeded::SeededRng| match rng.random_range(0..10) {
                0 => f64::NAN,
                1 => 1e300,
                2 => rng.random_range(-1e4..1e4),
                _ => rng.random_range(-150.0..250.0),
            };
            let t = Vector3::new(coord(rng), coord(rng), coord(rng));
            let axis = Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0));
            let angle = if rng.random_range(0..2) == 0 {
                std::f64::consts::PI + rng.random_range(-0.8..0.8)
            } else {
                rng.random_range(-4.0..4.0)
            };
            let r = nalgebra::Rotation3::from_axis_angle(
                &nalgebra::Unit::new_normalize(
                    Vector3::new(axis.x, axis.y, 0.0) + Vector3::x() * 1e-3,
                ),
                angle,
            );
            Pose::from_parts(r, t)
        }
    }

    impl SlicerLink for HostileSlicer {
        fn send_transform(&mut self, _: &str, _: &Pose) -> Result<(), DeviceError> {
            Ok(())
        }
        fn send_points(&mut self, _: &str, _: &[nalgebra::Point3<f64>]) -> Result<(), DeviceError> {
            Ok(())
        }
        fn send_status(&mut self, _: &str, _: u16, _: &str) -> Result<(), DeviceError> {
            Ok(())
        }
        fn poll(&mut self) -> Result<Vec<SlicerMessage>, DeviceError> {
            use rand::RngExt;
            let mut out = Vec::new();
            let r: f64 = self.rng.random();
            if r < 0.3 {
                let t = self.target();
                self.last = Some(t);
                out.push(transform(names::TARGET, t));
            }
            if self.rng.random::<f64>() < 0.3 {
                if let Some(t) = self.last {
                    self.confirmed.lock().unwrap().push(t);
                }
                out.push(SlicerMessage::Text {
                    name: "Go".into(),
                    text: "go".into(),
                });
            }
            Ok(out)
        }
    }

    /// The property of the envelope and the go over a million hostile steps: every command
    /// sent is for a target that got a go after it was sent, and lies in the envelope in
    /// the model frame of the step that sent it (the box, outside the model, within the
    /// tilt and the follow bound).
    #[test]
    fn no_command_leaves_the_envelope_or_goes_without_a_go_under_a_million_hostile_steps() {
        use rand::SeedableRng;
        let confirmed = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let asked = parked(
            down_at(50.0, 50.0, 70.0) * Pose::from_translation(-Vector3::z() * 100.0),
            2,
        )
        .with_controller(T1_30);
        let robot = asked.clone();
        let mut s = service_moving(
            Box::new(Hostile {
                rng: navtwin_core::seeded::SeededRng::seed_from_u64(27),
                n: 0,
                offset: Vector3::zeros(),
            }),
            Box::new(robot),
            Some(Box::new(HostileSlicer {
                rng: navtwin_core::seeded::SeededRng::seed_from_u64(28),
                last: None,
                confirmed: confirmed.clone(),
            })),
            SafetyConfig::default(),
            MotionPolicy {
                average_frames: 1,
                hold: false,
                ..MotionPolicy::default()
            },
            EnvelopeSettings::default(),
        );
        s.settings.navigation.confirm = Confirm::Slicer;
        let e = s.envelope().clone();
        let settings = e.settings().clone();
        let mut sent = 0;
        for _ in 0..1_000_000 {
            let r = s.step();
            let Some(c) = r.command else { continue };
            sent += 1;
            assert!(
                confirmed.lock().unwrap().contains(&c.m_t_target),
                "a command without a go: {c:?}"
            );
            let (MotionCommand::Ptp(t) | MotionCommand::Lin(t)) = c.command else {
                panic!("{c:?}")
            };
            // The model frame of this step: R = K, M = Mi at the reference's pose.
            let m_t_r = s.reference_pose().unwrap().inverse();
            let m_t_tool = m_t_r * t.r_t_f * s.f_t_tool;
            let tip = nalgebra::Point3::from(m_t_tool.translation());
            for i in 0..3 {
                assert!(
                    tip[i] >= settings.box_min_mm[i] - 1e-6
                        && tip[i] <= settings.box_max_mm[i] + 1e-6,
                    "{tip}"
                );
            }
            assert!(
                e.signed_distance(&tip) >= -settings.max_depth_mm - 1e-6,
                "{tip}"
            );
            let z = m_t_tool.rotation_matrix().column(2).into_owned();
            assert!(z.angle(&-Vector3::z()).to_degrees() <= settings.max_tilt_deg + 1e-6);
        }
        assert!(sent > 1000, "the property was exercised: {sent} commands");
    }
}
