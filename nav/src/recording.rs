//! Session recording (`navtwin live --record FILE`, format in `docs/recording.md`): the
//! receive taps of the session's links write the bytes they receive into one file, the
//! wrappers here add the device calls that failed (a timeout has no bytes) and every
//! reading of the service's clock ([`RecordedClock`]); the simulated devices of a recorded
//! session are put on loopback wires by their provider
//! ([`crate::session::SimDevices::on_loopback`]), so that what a recording holds is always
//! what a wire delivered.
//!
//! Every record is written by the service's thread during the device call that consumed
//! it (an OpenIGTLink message when the poll drains it), so the file is in the order the
//! service used its inputs, which is what makes [`super::replay`] deterministic.

use nalgebra::Point3;
use navtwin_core::{
    Clock, DeviceError, MotionCommand, Pose, Robot, RobotState, SlicerLink, SlicerMessage, Tracker,
    TrackerFrame,
};
use navtwin_devices::record::{Channel, ClockReading, Device, Failure, Tap};
use std::time::Instant;

/// A device whose failed calls go to the recording (its successful ones are in the bytes
/// its link's tap recorded).
pub struct Recorded<T: ?Sized> {
    device: Device,
    tap: Tap,
    inner: Box<T>,
}

impl<T: ?Sized> Recorded<T> {
    /// Wraps a device.
    pub fn new(device: Device, inner: Box<T>, tap: Tap) -> Self {
        Self { device, tap, inner }
    }

    fn note<R>(
        &self,
        r: std::result::Result<R, DeviceError>,
    ) -> std::result::Result<R, DeviceError> {
        if let Err(error) = &r {
            let failure = Failure {
                device: self.device,
                error: error.clone(),
            };
            (self.tap)(Channel::Failure, Instant::now(), &failure.encode());
        }
        r
    }
}

impl Tracker for Recorded<dyn Tracker + Send> {
    fn next_frame(&mut self) -> std::result::Result<TrackerFrame, DeviceError> {
        let r = self.inner.next_frame();
        self.note(r)
    }
    fn frame_rate_hz(&self) -> f64 {
        self.inner.frame_rate_hz()
    }
    fn arrival(&self) -> Option<std::time::SystemTime> {
        self.inner.arrival()
    }
}

impl Robot for Recorded<dyn Robot + Send> {
    fn command(&mut self, cmd: &MotionCommand) -> std::result::Result<(), DeviceError> {
        let r = self.inner.command(cmd);
        self.note(r)
    }
    fn state(&mut self) -> std::result::Result<RobotState, DeviceError> {
        let r = self.inner.state();
        self.note(r)
    }
    fn wait_idle(&mut self, timeout_s: f64) -> std::result::Result<RobotState, DeviceError> {
        let r = self.inner.wait_idle(timeout_s);
        self.note(r)
    }
    fn stop(&mut self) -> std::result::Result<(), DeviceError> {
        let r = self.inner.stop();
        self.note(r)
    }
    fn controller_speed(
        &mut self,
    ) -> std::result::Result<navtwin_core::envelope::ControllerSpeed, DeviceError> {
        let r = self.inner.controller_speed();
        self.note(r)
    }
}

impl SlicerLink for Recorded<dyn SlicerLink + Send> {
    fn send_transform(&mut self, name: &str, pose: &Pose) -> std::result::Result<(), DeviceError> {
        self.inner.send_transform(name, pose)
    }
    fn send_transforms(
        &mut self,
        transforms: &[(&str, Pose)],
    ) -> std::result::Result<(), DeviceError> {
        self.inner.send_transforms(transforms)
    }
    fn send_points(
        &mut self,
        name: &str,
        points: &[Point3<f64>],
    ) -> std::result::Result<(), DeviceError> {
        self.inner.send_points(name, points)
    }
    fn send_status(
        &mut self,
        name: &str,
        code: u16,
        message: &str,
    ) -> std::result::Result<(), DeviceError> {
        self.inner.send_status(name, code, message)
    }
    fn poll(&mut self) -> std::result::Result<Vec<SlicerMessage>, DeviceError> {
        let r = self.inner.poll();
        self.note(r)
    }
    fn poll_from(&mut self) -> std::result::Result<Vec<navtwin_core::Received>, DeviceError> {
        let r = self.inner.poll_from();
        self.note(r)
    }
}

/// A clock whose every reading goes to the recording, so that a replay decides by the
/// times the live service decided by ([`navtwin_devices::replay::ReplayClock`]).
pub struct RecordedClock {
    inner: Box<dyn Clock + Send>,
    tap: Tap,
}

impl RecordedClock {
    /// Wraps a clock (the session's `SystemClock`).
    pub fn new(inner: Box<dyn Clock + Send>, tap: Tap) -> Self {
        Self { inner, tap }
    }

    fn note(&self, reading: ClockReading) {
        (self.tap)(Channel::Clock, Instant::now(), &reading.encode());
    }
}

impl Clock for RecordedClock {
    fn monotonic_s(&mut self) -> f64 {
        let s = self.inner.monotonic_s();
        self.note(ClockReading::Monotonic(s));
        s
    }
    fn unix_s(&mut self) -> f64 {
        let s = self.inner.unix_s();
        self.note(ClockReading::Unix(s));
        s
    }
}
