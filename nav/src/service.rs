//! The navigation service: the role of the thesis' ROS node `slicer_surnav_node` (§8,
//! Appendix B), one [`NavigationService::step`] per tracker frame.
//!
//! Slicer's scene frame is the robot base R, as in the thesis' node: it streams
//! `ReferenceToTracker` (K_T_Mi) and `StylusToTracker` (K_T_I) as tracked, `Reference` =
//! R_T_K·K_T_Mi·Mi_T_M, `Stylus` = R_T_K·K_T_I·I_T_U and `Current` = R_T_F·F_T_tool; a
//! `Target` received in the model frame M becomes the flange command
//! R_T_F = R_T_K·K_T_Mi·Mi_T_M·M_T_target·F_T_tool⁻¹ (core's [`NavigationChain`]); a
//! `RefCalib` or `StyCalib` received replaces Mi_T_M or I_T_U and is saved to its file, when
//! `safety.accept_calibration_from_slicer` allows it (a `RefCalib` then voids the
//! verification: no motion until verified again); otherwise it is ignored and Slicer told.
//!
//! Safety: a target goes to the robot only when (1) this step got a tracker frame and the
//! reference pose used is at most `fresh_tracking_ms` older than it and not newer (tracker
//! clock; a tracker whose frame number or clock goes back — Motive restarted — forgets every
//! pose seen before, and says so in the log) and was received at most `fresh_wall_ms` before
//! it is used (wall clock), (2) the calibration chain is complete and its `Mi_T_M` rests on a
//! passed tracker-calibration [`navtwin_core::Verification`] (mock-up FRE/TRE within the
//! band, thesis §6.5) that is bound to the reference file in use and recent enough
//! ([`VerificationBinding`], set by the session), (3) the KR6 model reaches
//! the pose from the current joints, and (4) the robot and Slicer links answered this step
//! (a Slicer that was connected and is gone is a lost link: with `safety.hold_on_slicer_loss`
//! the pending target is dropped, a running motion stopped, and STATUS sent when it is back).
//! Otherwise the target is refused and Slicer gets a STATUS saying why. A target arriving
//! while the robot moves waits, the newest replacing older ones, and goes when the robot is
//! idle.
//!
//! Patient motion (`[navigation.patient_motion]`, core's [`navtwin_core::motion_follow`]):
//! the command comes from the mean of the reference's newest `average_frames` poses, and a
//! target goes only once that window is full (0.1 s of tracking after the reference
//! appears). While a target is followed — from its command until a new target, a hold or a
//! stop, the motion's end included — each frame recomputes its command from the window; one
//! that moves the tool's point beyond the dead band re-targets the robot (stop, then the new
//! command; STATUS OK says by how much). When the model moves faster than the limit at the
//! tool's point while the tool is within the hold distance of the mock-up, navigation holds
//! (STATUS 13, the running motion stopped, the target dropped) until the model has been
//! calm for `settle_s`; then a new `Target` is needed.
//!
//! Entering a hold (stale tracking, lost link) while a motion runs owes the robot a stop:
//! the service tries it once per step, for as long as it takes (a stop through a link that
//! has just failed is lost; the client reconnects at the next request), and stays on hold
//! until the robot acknowledges it. The interrupted target is never re-sent: after the stop,
//! Slicer is told that a new `Target` is needed (no duplicated motion).

use crate::config::{MotionKind, NavigationConfig, SafetyConfig};
use crate::error::LiveError;
use nalgebra::Vector3;
use navtwin_core::marker_error_watch::MeanErrorWatch;
use navtwin_core::motion_follow::{
    MotionDecision, MotionObservation, MotionState, ReferenceWindow, decide,
};
use navtwin_core::{CalibrationSet, CoreError, Unverified};
use navtwin_core::{
    CartesianTarget, DeviceError, Joints, MotionCommand, NavigationChain, Pose, Robot, RobotState,
    SlicerLink, SlicerMessage, Tracker,
};
use navtwin_devices::calibration_files::{ThesisCalibration, write_calibration};
use navtwin_devices::openigtlink::{names, status_code};
use navtwin_lab::observe::{ToolPose, notify};
use navtwin_sim::ik::IkError;
use navtwin_sim::mockup::Mockup;
use std::path::PathBuf;
use std::time::Instant;
use thiserror::Error;

/// Checks that the robot can take a flange pose from its current joints.
pub trait Reachability: Send {
    /// `Err(why)` when the pose is out of reach or out of the joint limits.
    fn check(&self, target: &CartesianTarget, current: &Joints) -> Result<(), IkError>;
}

/// The KR6 R900 sixx's kinematic model (navtwin-sim's URDF and analytic IK) as the check.
pub struct Kr6Reach {
    kr6: navtwin_sim::kr6::Kr6,
    ik: navtwin_sim::ik::Kr6Ik,
}

impl Kr6Reach {
    /// Loads the model.
    pub fn load() -> Result<Self, LiveError> {
        let kr6 = navtwin_sim::kr6::Kr6::load()?;
        let ik = navtwin_sim::ik::Kr6Ik::new(&kr6)?;
        Ok(Self { kr6, ik })
    }
}

impl Reachability for Kr6Reach {
    fn check(&self, target: &CartesianTarget, current: &Joints) -> Result<(), IkError> {
        self.ik.choose(&self.kr6, target, current).map(|_| ())
    }
}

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
    /// The KR6 cannot take the flange pose.
    #[error("target out of reach: {0}")]
    OutOfReach(#[from] IkError),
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
    /// Body names, tool, motion type, status name.
    pub navigation: NavigationConfig,
    /// Safety limits.
    pub safety: SafetyConfig,
    /// Where received `RefCalib`/`StyCalib` are saved (`None`: not saved).
    pub reference_file: Option<PathBuf>,
    /// Where received `StyCalib` is saved.
    pub stylus_file: Option<PathBuf>,
}

/// Why no target may go to the robot now (a hold lasts until the cause goes away).
#[derive(Debug, Clone, PartialEq)]
pub enum Hold {
    /// No tracker frame this step.
    TrackerLost(String),
    /// The reference body's last valid pose is too old (ms), or it was never seen.
    TrackingStale(Option<f64>),
    /// The reference body's last valid pose was received too long ago by the wall clock
    /// (ms; a slow step, a tracker clock that does not run).
    TrackingLate(f64),
    /// The robot did not answer.
    RobotLinkLost(String),
    /// The Slicer link failed.
    SlicerLinkLost(String),
    /// The reference body's mean marker error changed (a knocked camera?): held for the
    /// rest of the session.
    MarkerErrorChanged(String),
    /// The model moves fast near the tool (its speed at the tool's point, mm/s, when the
    /// window is full enough to measure it): held until it has been calm for `settle_s`.
    ReferenceMoving(Option<f64>),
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

/// The navigation service over any tracker, robot and Slicer link.
pub struct NavigationService {
    tracker: Box<dyn Tracker + Send>,
    robot: Box<dyn Robot + Send>,
    slicer: Option<Box<dyn SlicerLink + Send>>,
    reach: Box<dyn Reachability>,
    calibration: CalibrationSet,
    settings: ServiceSettings,
    f_t_tool: Pose,
    /// Last valid K_T_Mi, its tracker timestamp (s) and when the service got its frame.
    reference: Option<(Pose, f64, Instant)>,
    /// The last frame's number and timestamp (s), to notice the tracker's clock going back.
    last_frame: Option<(u64, f64)>,
    pending: Option<Pose>,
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
    /// The Slicer link is down (logged once when it is no hold).
    slicer_lost: bool,
    /// The watch over the reference body's mean marker error (none: switched off).
    marker_watch: Option<MeanErrorWatch>,
    /// The target of the last command sent, until a hold or a stop: Slicer re-sends an
    /// unchanged `Target` whenever its parent transform moves, which is not a new target.
    last_sent: Option<Pose>,
    /// The reference's newest poses (`K_T_Mi`), emptied when tracking goes stale.
    window: ReferenceWindow,
    /// The follow/hold rule's state.
    motion: MotionState,
    /// The target (`M_T_target`) being followed, from its command until a new target, a
    /// hold or a stop.
    following: Option<Pose>,
    /// The mock-up (its nominal blocks in M): the hold distance is measured to it.
    model: Mockup,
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
        Hold::MarkerErrorChanged(_) | Hold::ReferenceMoving(_) => STATUS_NOT_READY,
    }
}

impl NavigationService {
    /// A service over these devices with a calibration to start from.
    pub fn new(
        tracker: Box<dyn Tracker + Send>,
        robot: Box<dyn Robot + Send>,
        slicer: Option<Box<dyn SlicerLink + Send>>,
        reach: Box<dyn Reachability>,
        calibration: CalibrationSet,
        settings: ServiceSettings,
    ) -> Self {
        let f_t_tool =
            Pose::from_translation(Vector3::new(0.0, 0.0, settings.navigation.tool_length_mm));
        Self {
            tracker,
            robot,
            slicer,
            reach,
            calibration,
            f_t_tool,
            reference: None,
            last_frame: None,
            pending: None,
            hold: None,
            robot_state: None,
            commands: Vec::new(),
            in_motion: None,
            stop_owed: None,
            stop_tried: false,
            reference_replaced: false,
            binding: VerificationBinding::Unchecked,
            slicer_lost: false,
            marker_watch: settings
                .safety
                .watch_marker_error
                .then(|| MeanErrorWatch::new(settings.safety.marker_error_watch))
                .and_then(|w| {
                    w.map_err(|e| tracing::error!("marker error watch off: {e}"))
                        .ok()
                }),
            last_sent: None,
            window: ReferenceWindow::new(settings.navigation.patient_motion.average_frames),
            motion: MotionState::Idle,
            following: None,
            model: Mockup::cnc(0),
            settings,
        }
    }

    /// Sets how the verification stands to the reference file in use: a refused one, or
    /// one past its expiry, refuses every target with the reason.
    pub fn bind_verification(&mut self, binding: VerificationBinding) {
        self.binding = binding;
    }

    /// The verification's binding.
    pub fn verification_binding(&self) -> &VerificationBinding {
        &self.binding
    }

    /// The calibration in use.
    pub fn calibration(&self) -> &CalibrationSet {
        &self.calibration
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

    /// Sets a target as if Slicer had sent it (for a session without Slicer).
    pub fn set_target(&mut self, m_t_target: Pose) {
        self.pending = Some(m_t_target);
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
        self.following = None;
        self.robot.stop()?;
        self.in_motion = None;
        self.stop_owed = None;
        Ok(())
    }

    /// True while a stop is owed to the robot (tried every step until acknowledged).
    pub fn stop_pending(&self) -> bool {
        self.stop_owed.is_some()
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
        // After a hold the same target, sent again, is a new request, and the one followed
        // is dropped (its motion is stopped, not resumed). A patient-motion hold in force
        // stays through another hold: it still needs its calm time.
        self.last_sent = None;
        self.following = None;
        if !matches!(self.motion, MotionState::Holding { .. }) {
            self.motion = MotionState::Idle;
        }
        let moving = self.in_motion.is_some() || self.robot_state.is_some_and(|s| s.moving);
        if entering && self.settings.safety.stop_on_hold && moving && self.stop_owed.is_none() {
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
    /// transforms, and send a pending target if it is safe. An owed stop is tried once.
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
                report.ended = matches!(e, DeviceError::Disconnected(_));
                self.enter_hold(Hold::TrackerLost(e.to_string()), report);
                return;
            }
        };
        let received = Instant::now();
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
            self.reference = Some((p, frame.timestamp_s, received));
            self.window.push(frame.timestamp_s, p);
        }
        self.stream_tracked(k_t_mi, k_t_i);
        report.streamed_after = Some(received.elapsed());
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
        if let Some(watch) = self.marker_watch.as_mut() {
            let error = frame
                .body(&self.settings.navigation.reference_body)
                .filter(|b| b.tracking_valid)
                .map(|b| b.mean_error_mm);
            let alarm = error.and_then(|e| watch.observe(e)).or(watch.alarm());
            if let Some(alarm) = alarm {
                if self.hold.is_none() {
                    tracing::error!(%alarm, "reference body's mean marker error changed: holding");
                }
                self.enter_hold(
                    Hold::MarkerErrorChanged(format!(
                        "{} {alarm}",
                        self.settings.navigation.reference_body
                    )),
                    report,
                );
                return;
            }
        }
        let safety = &self.settings.safety;
        let age_ms = self
            .reference
            .map(|(_, t, _)| (frame.timestamp_s - t) * 1000.0);
        if !fresh(age_ms, safety.fresh_tracking_ms) {
            // The window starts afresh once the reference is back.
            self.window.clear();
            self.enter_hold(Hold::TrackingStale(age_ms), report);
            return;
        }
        // After the Slicer and robot reads of this step: the pose's age when it is used.
        let late_ms = self
            .reference
            .map_or(0.0, |(_, _, at)| at.elapsed().as_secs_f64() * 1000.0);
        if late_ms > safety.fresh_wall_ms {
            self.enter_hold(Hold::TrackingLate(late_ms), report);
            return;
        }
        let ready = match self.patient_motion(frame.frame_number, frame.timestamp_s, report) {
            MotionFlow::Held => return,
            MotionFlow::Go => true,
            MotionFlow::Wait => false,
        };
        self.leave_hold(report);
        if ready
            && self.robot_state.is_some_and(|s| !s.moving)
            && let Some(target) = self.pending.take()
        {
            self.send_target(frame.frame_number, target, report);
            if report.command.is_some() {
                report.commanded_after = Some(received.elapsed());
            }
        }
    }

    /// Handles what Slicer sent since the last step. A calibration is taken only with
    /// `safety.accept_calibration_from_slicer`; otherwise it is ignored, logged and Slicer
    /// told. A `RefCalib` taken voids the verification `Mi_T_M` rested on.
    fn receive(&mut self, report: &mut StepReport) -> Result<(), DeviceError> {
        let Some(slicer) = self.slicer.as_mut() else {
            return Ok(());
        };
        let messages = slicer.poll()?;
        let accept = self.settings.safety.accept_calibration_from_slicer;
        for m in messages {
            let SlicerMessage::Transform { name, pose } = m else {
                continue;
            };
            match name.as_str() {
                // An unchanged Target re-sent (Slicer does so whenever its parent moves) is
                // not a new request while its motion stands.
                names::TARGET if self.last_sent.is_some_and(|p| same_target(&p, &pose)) => {}
                names::TARGET => {
                    if let (Some((k_t_mi, _, _)), Some(mi_t_m)) =
                        (self.reference, self.calibration.mi_t_m)
                    {
                        let k_t_target = k_t_mi * mi_t_m * pose;
                        notify(|o| o.tool_pose(ToolPose::Target, &k_t_target));
                    }
                    self.pending = Some(pose);
                }
                names::REF_CALIB | names::STY_CALIB if !accept => {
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
                names::REF_CALIB => {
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
                names::STY_CALIB => {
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

    /// Streams the tracked and calibrated transforms to Slicer (before any robot read: the
    /// tracker → Slicer path does not wait on the robot's link).
    fn stream_tracked(&mut self, k_t_mi: Option<Pose>, k_t_i: Option<Pose>) {
        let Some(slicer) = self.slicer.as_mut() else {
            return;
        };
        let c = self.calibration;
        let mut out: Vec<(&str, Pose)> = Vec::with_capacity(4);
        if let Some(p) = k_t_mi {
            out.push((names::REFERENCE_TO_TRACKER, p));
            if let (Some(r_t_k), Some(mi_t_m)) = (c.r_t_k, c.mi_t_m) {
                out.push((names::REFERENCE, r_t_k * p * mi_t_m));
            }
        }
        if let Some(p) = k_t_i {
            out.push((names::STYLUS_TO_TRACKER, p));
            if let (Some(r_t_k), Some(i_t_u)) = (c.r_t_k, c.i_t_u) {
                out.push((names::STYLUS, r_t_k * p * i_t_u));
            }
        }
        for (name, pose) in out {
            // A server with no Slicer connected drops the message; that is not a hold.
            let _ = slicer.send_transform(name, &pose);
        }
    }

    /// Streams the robot's tool pose (`Current`) to Slicer, once the robot answered.
    fn stream_current(&mut self) {
        if let (Some(slicer), Some(s)) = (self.slicer.as_mut(), self.robot_state) {
            let _ = slicer.send_transform(names::CURRENT, &(s.r_t_f * self.f_t_tool));
        }
    }

    /// The flange command for a target, or why it is refused.
    pub fn command_for(&self, m_t_target: &Pose) -> Result<MotionCommand, Refusal> {
        let (Some(r_t_k), Some(mi_t_m)) = (self.calibration.r_t_k, self.calibration.mi_t_m) else {
            return Err(Refusal::ChainIncomplete {
                missing: self.calibration.missing(),
            });
        };
        if self.reference_replaced {
            return Err(Refusal::ReferenceReplaced);
        }
        match &self.binding {
            VerificationBinding::Refused(why) => {
                return Err(Refusal::VerificationRefused(why.clone()));
            }
            VerificationBinding::Valid { expires_unix_s } => {
                let now = unix_now_s();
                if now > *expires_unix_s {
                    return Err(Refusal::VerificationRefused(format!(
                        "verification.toml expired {:.1} h ago (safety.verification_max_age_h = {})",
                        (now - expires_unix_s) as f64 / 3600.0,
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
        let chain = NavigationChain::new(r_t_k.inverse(), k_t_mi, mi_t_m, self.f_t_tool)?;
        let r_t_f = chain.flange_command(m_t_target)?;
        let target = CartesianTarget {
            r_t_f,
            status: None,
            turn: None,
        };
        let current = self
            .robot_state
            .map(|s| s.joints)
            .ok_or(Refusal::RobotStateUnknown)?;
        self.reach.check(&target, &current)?;
        Ok(match self.settings.navigation.motion {
            MotionKind::Ptp => MotionCommand::Ptp(target),
            MotionKind::Lin => MotionCommand::Lin(target),
        })
    }

    /// The reference pose commands are computed from: the window's mean (the newest pose
    /// when the reference was not seen this frame).
    fn reference_pose(&self) -> Option<Pose> {
        self.window
            .mean()
            .or(self.reference.map(|(pose, _, _)| pose))
    }

    /// The follow/hold rule for this frame (module docs): `Held` when navigation holds for
    /// patient motion, `Wait` while the window is too short to command from, else `Go`
    /// (after a re-target, if the rule asked for one).
    fn patient_motion(
        &mut self,
        frame_number: u64,
        t_s: f64,
        report: &mut StepReport,
    ) -> MotionFlow {
        let policy = self.settings.navigation.patient_motion;
        let (Some(r_t_k), Some(mi_t_m), Some(robot)) = (
            self.calibration.r_t_k,
            self.calibration.mi_t_m,
            self.robot_state,
        ) else {
            // No chain, no motion: `command_for` refuses every target with the reason.
            return MotionFlow::Go;
        };
        let holding = matches!(self.motion, MotionState::Holding { .. });
        let Some(k_t_mi) = self
            .window
            .mean()
            .filter(|_| self.window.len() >= policy.average_frames)
        else {
            if holding {
                self.enter_hold(Hold::ReferenceMoving(None), report);
                return MotionFlow::Held;
            }
            return MotionFlow::Wait;
        };
        let k_t_m = k_t_mi * mi_t_m;
        let tool_f = nalgebra::Point3::from(self.f_t_tool.translation());
        let tool_k = r_t_k
            .inverse()
            .transform_point(&robot.r_t_f.transform_point(&tool_f));
        let tool_m = k_t_m.inverse().transform_point(&tool_k);
        let command = self.following.and_then(|m_t_target| {
            NavigationChain::new(r_t_k.inverse(), k_t_mi, mi_t_m, self.f_t_tool)
                .and_then(|c| c.flange_command(&m_t_target))
                .ok()
        });
        let speed = self.window.speed_at(&mi_t_m.transform_point(&tool_m));
        let obs = MotionObservation {
            t_s,
            command,
            tool_point_f: tool_f,
            speed_mm_s: speed,
            tool_to_model_mm: self.model.distance_mm(&tool_m),
        };
        let before = self.motion;
        let (next, decision) = decide(&policy, self.motion, &obs);
        self.motion = next;
        match decision {
            MotionDecision::Keep | MotionDecision::Settled => MotionFlow::Go,
            MotionDecision::Hold | MotionDecision::Held => {
                if decision == MotionDecision::Hold {
                    tracing::warn!(
                        speed_mm_s = speed,
                        "the model moves fast near the tool: holding"
                    );
                }
                self.enter_hold(Hold::ReferenceMoving(Some(speed)), report);
                MotionFlow::Held
            }
            MotionDecision::Retarget(new) => {
                let moved_mm = match before {
                    MotionState::Following { command } => {
                        (command.transform_point(&tool_f) - new.transform_point(&tool_f)).norm()
                    }
                    _ => 0.0,
                };
                self.retarget(frame_number, moved_mm, report);
                MotionFlow::Go
            }
        }
    }

    /// Re-targets the followed target from the window: stops a running motion, then sends
    /// the new command (a refused one leaves the robot stopped and the target dropped).
    fn retarget(&mut self, frame_number: u64, moved_mm: f64, report: &mut StepReport) {
        let Some(m_t_target) = self.following else {
            return;
        };
        if self.robot_state.is_some_and(|s| s.moving) || self.in_motion.is_some() {
            if let Err(e) = self.robot.stop() {
                self.enter_hold(
                    Hold::RobotLinkLost(format!("stop not acknowledged: {e}")),
                    report,
                );
                return;
            }
            report.stopped = true;
            self.in_motion = None;
        }
        self.send_target(frame_number, m_t_target, report);
        if report.command.is_some() {
            self.status(
                report,
                status_code::OK,
                format!("following the reference: the target moved {moved_mm:.2} mm, re-targeted"),
            );
        } else {
            self.following = None;
            self.motion = MotionState::Idle;
        }
    }

    fn send_target(&mut self, frame_number: u64, m_t_target: Pose, report: &mut StepReport) {
        match self.command_for(&m_t_target) {
            Ok(command) => {
                let result = self.robot.command(&command);
                // Only a refusal is sure not to have started the motion (a lost reply may
                // hide a running one).
                if !matches!(result, Err(DeviceError::Refused(_))) {
                    self.in_motion = Some(m_t_target);
                    self.last_sent = Some(m_t_target);
                    if let MotionCommand::Ptp(t) | MotionCommand::Lin(t) = &command {
                        self.following = Some(m_t_target);
                        self.motion = MotionState::Following { command: t.r_t_f };
                    }
                    if let (MotionCommand::Ptp(t) | MotionCommand::Lin(t), Some(r_t_k)) =
                        (&command, self.calibration.r_t_k)
                    {
                        let k_t_tool = r_t_k.inverse() * t.r_t_f * self.f_t_tool;
                        notify(|o| o.tool_pose(ToolPose::Commanded, &k_t_tool));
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
            Err(why) => {
                let why = why.to_string();
                self.status(report, STATUS_NOT_READY, why.clone());
                report.refused = Some(why);
            }
        }
    }
}

/// What the follow/hold rule lets a step do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum MotionFlow {
    /// Navigation may command.
    Go,
    /// Not yet: the reference's window is not full.
    Wait,
    /// Held for patient motion.
    Held,
}

/// Two targets the same to the wire's float32 precision (0.1 µm at 1 m, a microradian):
/// Slicer re-sending one, not a new one.
fn same_target(a: &Pose, b: &Pose) -> bool {
    let (angle, dist) = a.distance(b);
    angle < 1e-6 && dist < 1e-4
}

/// Seconds since the Unix epoch now (0 for a clock before 1970).
pub fn unix_now_s() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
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
    use navtwin_core::motion_follow::MotionPolicy;
    use navtwin_core::{RigidBodyState, TrackerFrame};
    use std::collections::VecDeque;

    /// Frames (number, timestamp s, reference seen) in order; then the stream ends.
    struct Script(VecDeque<(u64, f64, bool)>);

    impl Tracker for Script {
        fn next_frame(&mut self) -> Result<TrackerFrame, DeviceError> {
            let (frame_number, timestamp_s, seen) = self
                .0
                .pop_front()
                .ok_or_else(|| DeviceError::Disconnected("end".into()))?;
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

    /// A robot standing still that counts the commands it gets.
    struct Still(usize);

    impl Robot for Still {
        fn command(&mut self, _: &MotionCommand) -> Result<(), DeviceError> {
            self.0 += 1;
            Ok(())
        }
        fn state(&mut self) -> Result<RobotState, DeviceError> {
            Ok(RobotState {
                joints: [0.0; 6],
                r_t_f: Pose::identity(),
                moving: false,
                time_s: 0.0,
            })
        }
        fn wait_idle(&mut self, _: f64) -> Result<RobotState, DeviceError> {
            self.state()
        }
        fn stop(&mut self) -> Result<(), DeviceError> {
            Ok(())
        }
    }

    struct Reaches;

    impl Reachability for Reaches {
        fn check(&self, _: &CartesianTarget, _: &Joints) -> Result<(), IkError> {
            Ok(())
        }
    }

    /// What a scripted Slicer was told, and what its polls return in turn (then nothing).
    #[derive(Default)]
    struct SlicerScript {
        polls: VecDeque<Result<Vec<SlicerMessage>, DeviceError>>,
        statuses: Vec<(u16, String)>,
    }

    /// A Slicer link playing a [`SlicerScript`] the test keeps a handle on.
    #[derive(Clone, Default)]
    struct ScriptedSlicer(std::sync::Arc<std::sync::Mutex<SlicerScript>>);

    impl ScriptedSlicer {
        fn then(&self, poll: Result<Vec<SlicerMessage>, DeviceError>) {
            self.0.lock().unwrap().polls.push_back(poll);
        }
        fn said(&self, text: &str) -> bool {
            self.0
                .lock()
                .unwrap()
                .statuses
                .iter()
                .any(|(_, m)| m.contains(text))
        }
    }

    impl SlicerLink for ScriptedSlicer {
        fn send_transform(&mut self, _: &str, _: &Pose) -> Result<(), DeviceError> {
            Ok(())
        }
        fn send_points(&mut self, _: &str, _: &[nalgebra::Point3<f64>]) -> Result<(), DeviceError> {
            Ok(())
        }
        fn send_status(&mut self, _: &str, code: u16, message: &str) -> Result<(), DeviceError> {
            self.0
                .lock()
                .unwrap()
                .statuses
                .push((code, message.to_owned()));
            Ok(())
        }
        fn poll(&mut self) -> Result<Vec<SlicerMessage>, DeviceError> {
            self.0
                .lock()
                .unwrap()
                .polls
                .pop_front()
                .unwrap_or(Ok(vec![]))
        }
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
        slicer: Option<ScriptedSlicer>,
        safety: SafetyConfig,
    ) -> NavigationService {
        service_over(
            Box::new(Script(frames.iter().copied().collect())),
            Box::new(Still(0)),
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
        service_moving(tracker, robot, slicer, safety, one_frame)
    }

    /// A service over these devices with a complete, verified identity calibration (R = K,
    /// M = Mi) and this patient-motion policy.
    fn service_moving(
        tracker: Box<dyn Tracker + Send>,
        robot: Box<dyn Robot + Send>,
        slicer: Option<Box<dyn SlicerLink + Send>>,
        safety: SafetyConfig,
        patient_motion: MotionPolicy,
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
                    ..NavigationConfig::default()
                },
                safety,
                reference_file: None,
                stylus_file: None,
            },
        )
    }

    /// The report of the second of two frames, a target set after the first.
    fn second_step_with_a_target(frames: &[(u64, f64, bool)]) -> StepReport {
        let mut s = service(frames);
        s.step();
        s.set_target(Pose::identity());
        s.step()
    }

    #[test]
    fn an_unchanged_target_resent_by_slicer_is_not_a_new_motion_until_a_hold() {
        let a = Pose::from_translation(Vector3::new(1.0, 2.0, 3.0));
        let b = Pose::from_translation(Vector3::new(4.0, 2.0, 3.0));
        let slicer = ScriptedSlicer::default();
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
                .ok_or_else(|| DeviceError::Disconnected("end".into()))?;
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
        let slicer = ScriptedSlicer::default();
        let mut s = service_over(
            Box::new(Errors(errors, 0)),
            Box::new(Still(0)),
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
        s.set_target(Pose::identity());
        let r = s.step();
        assert!(r.command.is_none() && r.refused.is_some(), "{r:?}");
        assert!(matches!(r.hold, Some(Hold::MarkerErrorChanged(_))));
    }

    /// When the Slicer link got `Reference` and when the robot was asked its state.
    #[derive(Clone, Default)]
    struct Order(std::sync::Arc<std::sync::Mutex<Vec<&'static str>>>);

    struct OrderedSlicer(Order);

    impl SlicerLink for OrderedSlicer {
        fn send_transform(&mut self, name: &str, _: &Pose) -> Result<(), DeviceError> {
            if name == names::REFERENCE_TO_TRACKER {
                self.0.0.lock().unwrap().push("reference sent");
            }
            Ok(())
        }
        fn send_points(&mut self, _: &str, _: &[nalgebra::Point3<f64>]) -> Result<(), DeviceError> {
            Ok(())
        }
        fn send_status(&mut self, _: &str, _: u16, _: &str) -> Result<(), DeviceError> {
            Ok(())
        }
        fn poll(&mut self) -> Result<Vec<SlicerMessage>, DeviceError> {
            Ok(vec![])
        }
    }

    struct OrderedRobot(Order);

    impl Robot for OrderedRobot {
        fn command(&mut self, _: &MotionCommand) -> Result<(), DeviceError> {
            Ok(())
        }
        fn state(&mut self) -> Result<RobotState, DeviceError> {
            self.0.0.lock().unwrap().push("robot read");
            Still(0).state()
        }
        fn wait_idle(&mut self, _: f64) -> Result<RobotState, DeviceError> {
            self.state()
        }
        fn stop(&mut self) -> Result<(), DeviceError> {
            Ok(())
        }
    }

    #[test]
    fn the_tracked_transforms_leave_before_the_robot_is_read() {
        let order = Order::default();
        let mut s = service_over(
            Box::new(Script(
                [(1, 0.0, true), (2, 0.01, true)].into_iter().collect(),
            )),
            Box::new(OrderedRobot(order.clone())),
            Some(Box::new(OrderedSlicer(order.clone()))),
            SafetyConfig::default(),
        );
        let r = s.step();
        assert!(r.streamed_after.is_some());
        s.step();
        assert_eq!(
            *order.0.lock().unwrap(),
            [
                "reference sent",
                "robot read",
                "reference sent",
                "robot read"
            ]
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
        let slicer = ScriptedSlicer::default();
        slicer.then(calib());
        let mut s = service_with(&frames, Some(slicer.clone()), SafetyConfig::default());
        s.step();
        assert_eq!(s.calibration().mi_t_m, Some(Pose::identity()));
        assert_eq!(s.calibration().i_t_u, None);
        assert!(
            slicer.said("RefCalib ignored"),
            "{:?}",
            slicer.0.lock().unwrap().statuses
        );
        s.set_target(Pose::identity());
        assert!(s.step().command.is_some());
        // On: taken, and every target is refused until verified again.
        let slicer = ScriptedSlicer::default();
        slicer.then(calib());
        let safety = SafetyConfig {
            accept_calibration_from_slicer: true,
            ..SafetyConfig::default()
        };
        let mut s = service_with(&frames, Some(slicer.clone()), safety);
        s.step();
        assert_eq!(s.calibration().mi_t_m, Some(moved));
        assert_eq!(s.calibration().i_t_u, Some(moved));
        s.set_target(Pose::identity());
        let r = s.step();
        assert!(r.command.is_none(), "{r:?}");
        let why = r.refused.unwrap_or_default();
        assert!(why.contains("replaced by a RefCalib"), "{why}");
    }

    /// A robot that moves from a command until stopped; counts both.
    #[derive(Clone, Default)]
    struct Arm(std::sync::Arc<std::sync::Mutex<(usize, usize, bool)>>);

    impl Arm {
        /// (commands, stops, moving).
        fn get(&self) -> (usize, usize, bool) {
            *self.0.lock().unwrap()
        }
    }

    impl Robot for Arm {
        fn command(&mut self, _: &MotionCommand) -> Result<(), DeviceError> {
            let mut g = self.0.lock().unwrap();
            g.0 += 1;
            g.2 = true;
            Ok(())
        }
        fn state(&mut self) -> Result<RobotState, DeviceError> {
            Ok(RobotState {
                joints: [0.0; 6],
                r_t_f: Pose::identity(),
                moving: self.0.lock().unwrap().2,
                time_s: 0.0,
            })
        }
        fn wait_idle(&mut self, _: f64) -> Result<RobotState, DeviceError> {
            self.state()
        }
        fn stop(&mut self) -> Result<(), DeviceError> {
            let mut g = self.0.lock().unwrap();
            g.1 += 1;
            g.2 = false;
            Ok(())
        }
    }

    #[test]
    fn a_lost_slicer_drops_the_target_stops_the_motion_and_is_announced_when_back() {
        let frames: Vec<(u64, f64, bool)> = (0..6).map(|i| (i, i as f64 * 0.01, true)).collect();
        let lost = || Err(DeviceError::Disconnected("Slicer lost".into()));
        for hold_on_slicer_loss in [true, false] {
            let slicer = ScriptedSlicer::default();
            slicer.then(Ok(vec![transform(names::TARGET, Pose::identity())]));
            slicer.then(lost());
            slicer.then(lost());
            let arm = Arm::default();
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
            assert_eq!(arm.get(), (1, 0, true));
            // Slicer gone mid-motion: the motion is stopped.
            let r = s.step();
            // A target set while Slicer is gone is dropped.
            s.set_target(Pose::identity());
            let r2 = s.step();
            let back = s.step();
            let again = s.step();
            if hold_on_slicer_loss {
                assert!(matches!(r.hold, Some(Hold::SlicerLinkLost(_))), "{r:?}");
                assert!(r.stopped, "{r:?}");
                assert!(r2.refused.is_some() && r2.command.is_none(), "{r2:?}");
                assert_eq!(arm.get(), (1, 1, false));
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
                assert_eq!(arm.get().1, 0, "no stop");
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

    /// A tracker whose every frame sees the reference, taking `delay` to deliver the
    /// second frame on (the service's frame arrives late by the wall clock only if
    /// something else in the step is slow: here the robot).
    struct SlowState(std::time::Duration);

    impl Robot for SlowState {
        fn command(&mut self, _: &MotionCommand) -> Result<(), DeviceError> {
            Ok(())
        }
        fn state(&mut self) -> Result<RobotState, DeviceError> {
            std::thread::sleep(self.0);
            Still(0).state()
        }
        fn wait_idle(&mut self, _: f64) -> Result<RobotState, DeviceError> {
            self.state()
        }
        fn stop(&mut self) -> Result<(), DeviceError> {
            Ok(())
        }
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
        s.robot = Box::new(SlowState(std::time::Duration::from_millis(40)));
        s.step();
        s.set_target(Pose::identity());
        let r = s.step();
        assert!(r.command.is_none(), "{r:?}");
        assert!(
            matches!(r.hold, Some(Hold::TrackingLate(ms)) if ms >= 40.0),
            "{r:?}"
        );
        // The same with a prompt robot: commanded.
        let mut s = service_with(&frames, None, safety);
        s.robot = Box::new(SlowState(std::time::Duration::ZERO));
        s.step();
        s.set_target(Pose::identity());
        assert!(s.step().command.is_some());
    }

    #[test]
    fn a_refused_or_expired_binding_refuses_every_target_with_its_reason() {
        let frames = [(1, 0.00, true), (2, 0.01, true)];
        let now = unix_now_s();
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
            s.set_target(Pose::identity());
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

    /// A reference tracked at 100 Hz whose pose at frame n is `pose(n)`, for `frames` frames.
    struct Moving {
        n: u64,
        frames: u64,
        pose: fn(u64) -> Pose,
    }

    impl Tracker for Moving {
        fn next_frame(&mut self) -> Result<TrackerFrame, DeviceError> {
            if self.n >= self.frames {
                return Err(DeviceError::Disconnected("end".into()));
            }
            let n = self.n;
            self.n += 1;
            Ok(TrackerFrame {
                frame_number: n,
                timestamp_s: n as f64 * 0.01,
                latency_ms: 1.0,
                rigid_bodies: vec![RigidBodyState {
                    id: 2,
                    name: "Reference".into(),
                    pose: (self.pose)(n),
                    markers: vec![],
                    mean_error_mm: 0.0,
                    tracking_valid: true,
                }],
                unlabelled: vec![],
            })
        }
        fn frame_rate_hz(&self) -> f64 {
            100.0
        }
    }

    /// What a [`Parked`] robot was asked.
    #[derive(Default)]
    struct Asked {
        commands: Vec<MotionCommand>,
        stops: usize,
    }

    /// A robot whose flange stays at one pose (moving while a command is fresh: the first
    /// `busy` state reads after it), recording the commands and stops.
    struct Parked {
        r_t_f: Pose,
        busy: usize,
        reads_left: usize,
        asked: std::sync::Arc<std::sync::Mutex<Asked>>,
    }

    impl Robot for Parked {
        fn command(&mut self, c: &MotionCommand) -> Result<(), DeviceError> {
            self.asked.lock().unwrap().commands.push(*c);
            self.reads_left = self.busy;
            Ok(())
        }
        fn state(&mut self) -> Result<RobotState, DeviceError> {
            let moving = self.reads_left > 0;
            self.reads_left = self.reads_left.saturating_sub(1);
            Ok(RobotState {
                joints: [0.0; 6],
                r_t_f: self.r_t_f,
                moving,
                time_s: 0.0,
            })
        }
        fn wait_idle(&mut self, _: f64) -> Result<RobotState, DeviceError> {
            self.state()
        }
        fn stop(&mut self) -> Result<(), DeviceError> {
            self.asked.lock().unwrap().stops += 1;
            self.reads_left = 0;
            Ok(())
        }
    }

    /// A service with the default follow/hold policy over a reference moving as `pose`
    /// and a robot parked with its tool's point (100 mm along flange z) at `tool_k` in K.
    fn moving_service(
        pose: fn(u64) -> Pose,
        frames: u64,
        tool_k: Vector3<f64>,
        busy: usize,
    ) -> (NavigationService, std::sync::Arc<std::sync::Mutex<Asked>>) {
        let asked = std::sync::Arc::new(std::sync::Mutex::new(Asked::default()));
        let robot = Parked {
            r_t_f: Pose::from_translation(tool_k - Vector3::new(0.0, 0.0, 100.0)),
            busy,
            reads_left: 0,
            asked: asked.clone(),
        };
        let s = service_moving(
            Box::new(Moving { n: 0, frames, pose }),
            Box::new(robot),
            None,
            SafetyConfig::default(),
            MotionPolicy::default(),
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
        let (mut s, asked) =
            moving_service(|_| Pose::identity(), 20, Vector3::new(500.0, 0.0, 0.0), 0);
        s.set_target(Pose::identity());
        let first = (0..20)
            .position(|_| s.step().command.is_some())
            .expect("a command");
        // The tenth frame fills the default window of ten.
        assert_eq!(first, 9);
        assert_eq!(asked.lock().unwrap().commands.len(), 1);
    }

    #[test]
    fn a_reference_sliding_far_from_the_tool_is_followed_beyond_the_dead_band() {
        // Static for 0.2 s, then sliding along x at 10 mm/s for 0.5 s (5 mm), then still.
        fn slide(n: u64) -> Pose {
            let x = 0.1 * (n.clamp(20, 70) - 20) as f64;
            Pose::from_translation(Vector3::new(x, 0.0, 0.0))
        }
        let target = Pose::from_translation(Vector3::new(50.0, 50.0, 40.0));
        let (mut s, asked) = moving_service(slide, 120, Vector3::new(500.0, 0.0, 0.0), 5);
        s.step();
        s.set_target(target);
        let reports: Vec<StepReport> = (1..120).map(|_| s.step()).collect();
        assert!(reports.iter().all(|r| r.hold.is_none()), "{reports:?}");
        let asked = asked.lock().unwrap();
        let n = asked.commands.len();
        // 5 mm in steps just over the 0.2 mm dead band: one command per ~0.2 mm, not one
        // per frame (50 frames of motion).
        assert!((10..=26).contains(&n), "{n} commands");
        let end = tool_of(asked.commands.last().unwrap());
        let moved = Vector3::new(55.0, 50.0, 40.0);
        assert!((end - moved).norm() <= 0.2 + 1e-9, "{end:?}");
        let told = reports
            .iter()
            .flat_map(|r| &r.statuses)
            .filter(|(code, m)| *code == status_code::OK && m.contains("following the reference"))
            .count();
        assert_eq!(told, n - 1, "one STATUS per re-target");
        // A re-target of a running motion stops it first.
        assert!(asked.stops >= 1, "{} stops", asked.stops);
    }

    #[test]
    fn a_fast_nudge_near_the_model_holds_and_no_command_goes_until_it_settles() {
        // Still for 0.2 s, pushed 10 mm along x at 100 mm/s, then still.
        fn nudge(n: u64) -> Pose {
            Pose::from_translation(Vector3::new((n.clamp(20, 30) - 20) as f64, 0.0, 0.0))
        }
        // The tool's point 11 mm above the highest tower (29 mm) of the mock-up in M = K.
        let (mut s, asked) = moving_service(nudge, 100, Vector3::new(50.0, 50.0, 40.0), 1000);
        let target = Pose::from_translation(Vector3::new(50.0, 50.0, 40.0));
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
        assert_eq!(asked.lock().unwrap().commands.len(), before);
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
}
