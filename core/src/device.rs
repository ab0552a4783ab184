//! The device interface every tracker, robot and Slicer link implements, simulated or live,
//! and the frame and state types they exchange. Units: mm and radians.

use crate::envelope::{ControllerSpeed, OperatingMode};
use crate::pose::Pose;
use nalgebra::Point3;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// One tracked rigid body in one tracker frame (Motive's rigid-body data).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RigidBodyState {
    /// Streaming id of the body.
    pub id: i32,
    /// Name as defined in the tracker.
    pub name: String,
    /// `K_T_body`: the body's pose in the tracker frame (origin at the spheres' centroid at definition).
    pub pose: Pose,
    /// The body's sphere positions in K (mm), as reconstructed this frame.
    pub markers: Vec<Point3<f64>>,
    /// Mean distance between the reconstructed spheres and the fitted definition (mm).
    pub mean_error_mm: f64,
    /// Whether the tracker considers the pose valid this frame.
    pub tracking_valid: bool,
}

/// One frame of the tracker: what the sim tracker and the live NatNet client both yield.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackerFrame {
    /// Tracker frame number.
    pub frame_number: u64,
    /// Tracker timestamp (s).
    pub timestamp_s: f64,
    /// Latency from exposure to this frame's output (ms).
    pub latency_ms: f64,
    /// The rigid bodies defined in the tracker.
    pub rigid_bodies: Vec<RigidBodyState>,
    /// Reconstructed markers that belong to no rigid body (K, mm).
    pub unlabelled: Vec<Point3<f64>>,
}

impl TrackerFrame {
    /// The rigid body with this name, if it is in the frame.
    pub fn body(&self, name: &str) -> Option<&RigidBodyState> {
        self.rigid_bodies.iter().find(|b| b.name == name)
    }
}

/// Six joint angles (radians), A1…A6.
pub type Joints = [f64; 6];

/// A Cartesian robot target: the flange pose in the robot base, `R_T_F`, with optional
/// KUKA Status and Turn bits to choose the inverse-kinematics branch.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CartesianTarget {
    /// `R_T_F` (mm).
    pub r_t_f: Pose,
    /// KUKA Status bits (branch), if given.
    pub status: Option<u8>,
    /// KUKA Turn bits (sign of each joint), if given.
    pub turn: Option<u8>,
}

/// Within this of 0° (rad) a joint counts as exactly 0° for KUKA's sign bits (Turn, and
/// Status bit 2 for A5), whose rule at 0° is "≥ 0° → 0". A flange pointing straight down
/// puts A4 (and often A6) at 0° exactly, which floating-point IK returns as ±1e-16: without
/// the band its Turn bit depends on rounding, and an E6POS written as KRL text (6 decimals
/// of mm and degrees) solves on the other side of 0 on the controller. 1e-6 rad (5.7e-5°)
/// is well above that text's rounding at a joint (model/tests/status_turn.rs measures it
/// over lab-in-a-box's grid) and 300× inside KUKA's own wrist-singularity band for A5 at a
/// PTP end point, ±0.01812° (KUKA, *Expert Programming, KSS Release 5.2*, 2003, "Singularities").
pub const KUKA_ZERO_BAND_RAD: f64 = 1e-6;

/// KUKA's Turn bits of A1…A6: bit i−1 is 1 when Ai < 0°, 0 when Ai ≥ 0° (KUKA, *Expert
/// Programming, KSS Release 5.2*, "Status and Turn", table 2; the same table in the KSS 8.x
/// *Operating and Programming Instructions for System Integrators*), a joint within
/// [`KUKA_ZERO_BAND_RAD`] of 0° counting as 0°.
pub fn kuka_turn(joints: &Joints) -> u8 {
    joints
        .iter()
        .enumerate()
        .filter(|(_, a)| **a < -KUKA_ZERO_BAND_RAD)
        .fold(0, |t, (i, _)| t | (1 << i))
}

/// KUKA's Status bit 2 (the wrist) from A5 (rad): 0 for 0° ≤ A5 < 180° or A5 < −180°, 1
/// for −180° ≤ A5 < 0° or A5 ≥ 180° (the same manuals, "Status", table 3), A5 within
/// [`KUKA_ZERO_BAND_RAD`] of 0° counting as 0°.
pub fn kuka_wrist_bit(a5: f64) -> u8 {
    let pi = std::f64::consts::PI;
    u8::from((a5 >= -pi && a5 < -KUKA_ZERO_BAND_RAD) || a5 >= pi) << 2
}

/// A motion the robot is asked to make.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum MotionCommand {
    /// Joint-interpolated motion to joint angles.
    PtpJoints(Joints),
    /// Joint-interpolated motion to a Cartesian target.
    Ptp(CartesianTarget),
    /// Straight-line Cartesian motion to a target.
    Lin(CartesianTarget),
}

/// What the robot reports.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RobotState {
    /// Joint angles (radians).
    pub joints: Joints,
    /// `R_T_F`, the flange in the base (mm).
    pub r_t_f: Pose,
    /// True while a motion is in progress.
    pub moving: bool,
    /// Device time (s).
    pub time_s: f64,
}

/// A message a Slicer link delivers (OpenIGTLink TRANSFORM, POINT, STRING).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum SlicerMessage {
    /// A named transform (e.g. `Target`, `RefCalib`, `StyCalib`).
    Transform {
        /// Device name on the wire.
        name: String,
        /// The transform (mm).
        pose: Pose,
    },
    /// Named points (e.g. planned fiducials).
    Points {
        /// Device name on the wire.
        name: String,
        /// The points (mm).
        points: Vec<Point3<f64>>,
    },
    /// A text message.
    Text {
        /// Device name on the wire.
        name: String,
        /// The text.
        text: String,
    },
}

/// The class of a device failure: what a caller decides by (a timeout is waited out, a
/// lost link ends a session, a refusal is reported to the operator).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DeviceErrorKind {
    /// No answer in time.
    Timeout,
    /// The link is down.
    Disconnected,
    /// The peer sent something the protocol does not allow.
    Protocol,
    /// The device refused the request (out of reach, limits, unknown variable…).
    Refused,
    /// The data is too old to act on.
    Stale,
    /// An operating-system I/O error.
    Io,
}

impl std::fmt::Display for DeviceErrorKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Timeout => "timeout",
            Self::Disconnected => "disconnected",
            Self::Protocol => "protocol error",
            Self::Refused => "refused",
            Self::Stale => "stale",
            Self::Io => "i/o",
        })
    }
}

/// How a device failed: its class ([`DeviceError::kind`]), what failed in words
/// ([`DeviceError::context`]), and, when an operating-system error caused it, that error's
/// [`std::io::ErrorKind`] ([`DeviceError::io_kind`]: a refused connection told from a
/// reset one or a timeout without reading the text).
///
/// The I/O error's own text is part of the context and the error has no `source()`: a
/// `DeviceError` is cloned into reports, compared in tests and written into recordings
/// (class and text; [`std::io::Error`] is neither `Clone` nor comparable), and its one
/// line is what a hold reason or a STATUS message says.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("{kind}: {context}")]
pub struct DeviceError {
    kind: DeviceErrorKind,
    context: String,
    io: Option<std::io::ErrorKind>,
}

impl DeviceError {
    /// A failure of class `kind`, said by `context`.
    pub fn new(kind: DeviceErrorKind, context: impl Into<String>) -> Self {
        Self {
            kind,
            context: context.into(),
            io: None,
        }
    }

    /// No answer in time.
    pub fn timeout(context: impl Into<String>) -> Self {
        Self::new(DeviceErrorKind::Timeout, context)
    }

    /// The link is down.
    pub fn disconnected(context: impl Into<String>) -> Self {
        Self::new(DeviceErrorKind::Disconnected, context)
    }

    /// The peer broke the protocol.
    pub fn protocol(context: impl Into<String>) -> Self {
        Self::new(DeviceErrorKind::Protocol, context)
    }

    /// The device refused the request.
    pub fn refused(context: impl Into<String>) -> Self {
        Self::new(DeviceErrorKind::Refused, context)
    }

    /// The data is too old to act on.
    pub fn stale(context: impl Into<String>) -> Self {
        Self::new(DeviceErrorKind::Stale, context)
    }

    /// This failure, caused by an operating-system error of kind `io`.
    pub fn with_io_kind(mut self, io: std::io::ErrorKind) -> Self {
        self.io = Some(io);
        self
    }

    /// The class of the failure.
    pub fn kind(&self) -> DeviceErrorKind {
        self.kind
    }

    /// What failed, in words (the text after the class in [`std::fmt::Display`]).
    pub fn context(&self) -> &str {
        &self.context
    }

    /// The operating-system error kind that caused it, if one did.
    pub fn io_kind(&self) -> Option<std::io::ErrorKind> {
        self.io
    }
}

impl From<std::io::Error> for DeviceError {
    /// A timeout for `TimedOut` and `WouldBlock` (a socket's read timeout), an I/O failure
    /// otherwise; the error's kind kept.
    fn from(e: std::io::Error) -> Self {
        let kind = match e.kind() {
            std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock => {
                DeviceErrorKind::Timeout
            }
            _ => DeviceErrorKind::Io,
        };
        Self::new(kind, e.to_string()).with_io_kind(e.kind())
    }
}

/// An optical tracker: a source of frames.
pub trait Tracker {
    /// Blocks until the next frame (live) or produces it (sim, advancing sim time by one period).
    fn next_frame(&mut self) -> Result<TrackerFrame, DeviceError>;
    /// Nominal frame rate (Hz).
    fn frame_rate_hz(&self) -> f64;
    /// When the last frame's data reached this host, as the kernel stamped its arrival
    /// (a live tracker on Linux); `None` when nothing stamps it (a simulation, a replay).
    fn arrival(&self) -> Option<std::time::SystemTime> {
        None
    }
}

/// A robot arm commanded by motion targets.
pub trait Robot {
    /// Starts a motion; refused with the reason if the target is unreachable or out of limits.
    fn command(&mut self, cmd: &MotionCommand) -> Result<(), DeviceError>;
    /// The current state.
    fn state(&mut self) -> Result<RobotState, DeviceError>;
    /// Waits until the current motion has ended (sim: advances sim time), up to `timeout_s`.
    fn wait_idle(&mut self, timeout_s: f64) -> Result<RobotState, DeviceError>;
    /// Stops any motion.
    fn stop(&mut self) -> Result<(), DeviceError>;
    /// The controller's operating mode and speed override (KUKA `$MODE_OP`, `$OV_PRO`),
    /// which bound how far the robot can travel before a stop halts it
    /// ([`crate::envelope::Envelope::check_speed`]). A robot without a controller (an
    /// in-process simulation) is [`OperatingMode::Simulated`] at 100 %; an adapter of a real
    /// controller must read them.
    fn controller_speed(&mut self) -> Result<ControllerSpeed, DeviceError> {
        Ok(ControllerSpeed {
            mode: OperatingMode::Simulated,
            override_percent: 100.0,
        })
    }
}

/// The time a service decides by: injected, so that a replay supplies the recorded times
/// and reproduces every decision on any machine, however fast.
pub trait Clock {
    /// Seconds on a monotonic clock (any origin).
    fn monotonic_s(&mut self) -> f64;
    /// Seconds since the Unix epoch (wall clock).
    fn unix_s(&mut self) -> f64;
}

/// A link to the visualisation and planning side (3D Slicer over OpenIGTLink).
pub trait SlicerLink {
    /// Sends a named transform.
    fn send_transform(&mut self, name: &str, pose: &Pose) -> Result<(), DeviceError>;
    /// Sends named transforms, in order (a frame's tracked transforms). A link may write
    /// them in one go; the default sends each with [`SlicerLink::send_transform`], all of
    /// them even if one fails, and returns the first error.
    fn send_transforms(&mut self, transforms: &[(&str, Pose)]) -> Result<(), DeviceError> {
        let mut result = Ok(());
        for (name, pose) in transforms {
            let sent = self.send_transform(name, pose);
            if result.is_ok() {
                result = sent;
            }
        }
        result
    }
    /// Sends named points.
    fn send_points(&mut self, name: &str, points: &[Point3<f64>]) -> Result<(), DeviceError>;
    /// Sends a status (OpenIGTLink STATUS: code 1 = OK; other codes are errors) with a message.
    fn send_status(&mut self, name: &str, code: u16, message: &str) -> Result<(), DeviceError>;
    /// Everything received since the last call (never blocks).
    fn poll(&mut self) -> Result<Vec<SlicerMessage>, DeviceError>;
    /// As [`SlicerLink::poll`], each message with the connection it came on, so that a go
    /// is taken only from the connection that sent its target. The default, for links with
    /// one peer (a client link, a replay, a test's script), tags none.
    fn poll_from(&mut self) -> Result<Vec<Received>, DeviceError> {
        Ok(self
            .poll()?
            .into_iter()
            .map(|message| Received {
                peer: None,
                message,
            })
            .collect())
    }
}

/// A connection of a Slicer link: a server link's serial number of the accepted connection
/// (a peer that reconnects is another connection).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct PeerId(pub u64);

/// A message with the connection it came on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Received {
    /// The connection; `None` on a link with one peer.
    pub peer: Option<PeerId>,
    /// The message.
    pub message: SlicerMessage,
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{Error, ErrorKind};

    #[test]
    fn an_io_error_keeps_its_kind_and_says_its_text_once() {
        let refused =
            DeviceError::from(Error::new(ErrorKind::ConnectionRefused, "refused by peer"));
        assert_eq!(refused.kind(), DeviceErrorKind::Io);
        assert_eq!(refused.io_kind(), Some(ErrorKind::ConnectionRefused));
        assert_eq!(refused.to_string(), "i/o: refused by peer");
        assert!(std::error::Error::source(&refused).is_none());
        let slow = DeviceError::from(Error::new(ErrorKind::WouldBlock, "no data"));
        assert_eq!(slow.kind(), DeviceErrorKind::Timeout);
        assert_eq!(slow.io_kind(), Some(ErrorKind::WouldBlock));
        assert_eq!(DeviceError::refused("busy").to_string(), "refused: busy");
        assert_eq!(DeviceError::refused("busy").io_kind(), None);
    }
}
