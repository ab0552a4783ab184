//! [`FakeRobot`]: the robot of the tests that need one which reports a pose and records
//! what it is asked, not a simulated KR6.

use crate::{Journal, lock};
use navtwin_core::envelope::{ControllerSpeed, OperatingMode};
use navtwin_core::{DeviceError, Joints, MotionCommand, Pose, Robot, RobotState};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// When a [`FakeRobot`] reports itself moving.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Motion {
    /// Never: every motion ends at once.
    #[default]
    Never,
    /// From a command until a stop.
    UntilStopped,
    /// For this many state reads after each command (a stop ends it).
    Reads(usize),
}

/// What a [`FakeRobot`] does and what it was asked.
struct Inner {
    joints: Joints,
    r_t_f: Pose,
    time_s: f64,
    motion: Motion,
    moving: bool,
    reads_left: usize,
    follow: bool,
    delay: Duration,
    refusal: Option<DeviceError>,
    cut: Option<DeviceError>,
    controller: ControllerSpeed,
    wrapped: Option<Box<dyn Robot + Send>>,
    journal: Option<Journal>,
    commands: Vec<MotionCommand>,
    stops: usize,
    reads: usize,
}

impl Default for Inner {
    fn default() -> Self {
        Self {
            joints: [0.0; 6],
            r_t_f: Pose::identity(),
            time_s: 0.0,
            motion: Motion::Never,
            moving: false,
            reads_left: 0,
            follow: false,
            delay: Duration::ZERO,
            refusal: None,
            cut: None,
            controller: ControllerSpeed {
                mode: OperatingMode::Simulated,
                override_percent: 100.0,
            },
            wrapped: None,
            journal: None,
            commands: Vec::new(),
            stops: 0,
            reads: 0,
        }
    }
}

impl Inner {
    fn note(&self, entry: &str) {
        if let Some(j) = &self.journal {
            j.note(entry);
        }
    }

    /// The cut link's error, if the link is cut.
    fn link(&self) -> Result<(), DeviceError> {
        self.cut.clone().map_or(Ok(()), Err)
    }

    /// One state read: the wrapped robot's, or this robot's pose and motion.
    fn read(&mut self) -> Result<RobotState, DeviceError> {
        self.note("robot state");
        self.link()?;
        self.reads += 1;
        if let Some(w) = self.wrapped.as_mut() {
            return w.state();
        }
        let moving = match self.motion {
            Motion::Never => false,
            Motion::UntilStopped => self.moving,
            Motion::Reads(_) => {
                let moving = self.reads_left > 0;
                self.reads_left = self.reads_left.saturating_sub(1);
                moving
            }
        };
        Ok(RobotState {
            joints: self.joints,
            r_t_f: self.r_t_f,
            moving,
            time_s: self.time_s,
        })
    }
}

/// A configurable robot for tests: at joints 0 and `R_T_F` = identity unless placed
/// ([`FakeRobot::at`]), never moving unless told ([`FakeRobot::moving`]), answering at
/// once unless slowed ([`FakeRobot::slowed`]). It records every command it accepts and
/// counts the stops and state reads; [`FakeRobot::cut`] makes every call fail as a lost
/// link does. Clones share one robot: the test keeps a clone to inspect and steer the
/// one it hands to the code under test.
#[derive(Clone, Default)]
pub struct FakeRobot(Arc<Mutex<Inner>>);

impl FakeRobot {
    /// A robot at joints 0, `R_T_F` = identity, never moving.
    pub fn new() -> Self {
        Self::default()
    }

    /// Placed at `joints` with the flange at `r_t_f`.
    pub fn at(self, joints: Joints, r_t_f: Pose) -> Self {
        {
            let mut g = lock(&self.0);
            g.joints = joints;
            g.r_t_f = r_t_f;
        }
        self
    }

    /// Reporting `time_s` as its device time.
    pub fn at_time(self, time_s: f64) -> Self {
        lock(&self.0).time_s = time_s;
        self
    }

    /// Moving after a command as `motion` says.
    pub fn moving(self, motion: Motion) -> Self {
        lock(&self.0).motion = motion;
        self
    }

    /// Its flange jumps to each Cartesian command's `R_T_F` (PTP or LIN; the joints stay).
    pub fn following(self) -> Self {
        lock(&self.0).follow = true;
        self
    }

    /// Each state read (and wait) takes `delay` (outside the robot's lock: the test can
    /// inspect it meanwhile).
    pub fn slowed(self, delay: Duration) -> Self {
        lock(&self.0).delay = delay;
        self
    }

    /// Refusing every command with `error` (nothing is recorded).
    pub fn refusing(self, error: DeviceError) -> Self {
        lock(&self.0).refusal = Some(error);
        self
    }

    /// Its controller in `speed`'s mode and override.
    pub fn with_controller(self, speed: ControllerSpeed) -> Self {
        lock(&self.0).controller = speed;
        self
    }

    /// Around `robot`: commands, state, waits, stops and the controller speed are
    /// `robot`'s, recorded, counted and cut by this one.
    pub fn wrapping(self, robot: Box<dyn Robot + Send>) -> Self {
        lock(&self.0).wrapped = Some(robot);
        self
    }

    /// Writing each call to `journal`: "robot command", "robot state", "robot stop".
    pub fn journal(self, journal: &Journal) -> Self {
        lock(&self.0).journal = Some(journal.clone());
        self
    }

    /// Cuts the link: every call fails with `error` (a stop asked is still counted)
    /// until [`FakeRobot::restore`].
    pub fn cut(&self, error: DeviceError) {
        lock(&self.0).cut = Some(error);
    }

    /// Brings the link back.
    pub fn restore(&self) {
        lock(&self.0).cut = None;
    }

    /// Sets a [`Motion::UntilStopped`] robot moving (or not) as a command (or a stop)
    /// would, without being one: a motion already on when the code under test takes the
    /// robot over.
    pub fn set_moving(&self, moving: bool) {
        lock(&self.0).moving = moving;
    }

    /// The commands accepted, in order.
    pub fn commands(&self) -> Vec<MotionCommand> {
        lock(&self.0).commands.clone()
    }

    /// How many stops were asked (also while the link was cut).
    pub fn stops(&self) -> usize {
        lock(&self.0).stops
    }

    /// How many state reads (and waits) were answered.
    pub fn reads(&self) -> usize {
        lock(&self.0).reads
    }

    /// True while a [`Motion::UntilStopped`] motion is on.
    pub fn is_moving(&self) -> bool {
        lock(&self.0).moving
    }

    /// The flange pose it reports now (`R_T_F`).
    pub fn r_t_f(&self) -> Pose {
        lock(&self.0).r_t_f
    }

    fn read_slowly(&self) -> Result<RobotState, DeviceError> {
        let delay = lock(&self.0).delay;
        if !delay.is_zero() {
            std::thread::sleep(delay);
        }
        lock(&self.0).read()
    }
}

impl Robot for FakeRobot {
    fn command(&mut self, cmd: &MotionCommand) -> Result<(), DeviceError> {
        let mut g = lock(&self.0);
        g.note("robot command");
        g.link()?;
        if let Some(e) = &g.refusal {
            return Err(e.clone());
        }
        if let Some(w) = g.wrapped.as_mut() {
            w.command(cmd)?;
        }
        g.commands.push(*cmd);
        g.moving = g.motion == Motion::UntilStopped;
        if let Motion::Reads(n) = g.motion {
            g.reads_left = n;
        }
        if g.follow
            && let MotionCommand::Ptp(t) | MotionCommand::Lin(t) = cmd
        {
            g.r_t_f = t.r_t_f;
        }
        Ok(())
    }

    fn state(&mut self) -> Result<RobotState, DeviceError> {
        self.read_slowly()
    }

    fn wait_idle(&mut self, timeout_s: f64) -> Result<RobotState, DeviceError> {
        let mut g = lock(&self.0);
        if g.wrapped.is_some() {
            g.note("robot wait");
            g.link()?;
            g.reads += 1;
            if let Some(w) = g.wrapped.as_mut() {
                return w.wait_idle(timeout_s);
            }
        }
        drop(g);
        self.read_slowly()
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        let mut g = lock(&self.0);
        g.note("robot stop");
        g.stops += 1;
        g.link()?;
        if let Some(w) = g.wrapped.as_mut() {
            w.stop()?;
        }
        g.moving = false;
        g.reads_left = 0;
        Ok(())
    }

    fn controller_speed(&mut self) -> Result<ControllerSpeed, DeviceError> {
        let mut g = lock(&self.0);
        g.link()?;
        match g.wrapped.as_mut() {
            Some(w) => w.controller_speed(),
            None => Ok(g.controller),
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use nalgebra::Vector3;
    use navtwin_core::CartesianTarget;

    /// A lost link's error (built from an I/O error: the same in every `DeviceError` shape).
    pub(crate) fn lost() -> DeviceError {
        std::io::Error::from(std::io::ErrorKind::ConnectionReset).into()
    }

    fn ptp(x: f64) -> MotionCommand {
        MotionCommand::Ptp(CartesianTarget {
            r_t_f: Pose::from_translation(Vector3::new(x, 0.0, 0.0)),
            status: None,
            turn: None,
        })
    }

    #[test]
    fn it_moves_as_told_records_commands_and_stops_and_fails_while_cut() -> Result<(), DeviceError>
    {
        let fake = FakeRobot::new().moving(Motion::UntilStopped).following();
        let mut robot = fake.clone();
        assert!(!robot.state()?.moving);
        robot.command(&ptp(5.0))?;
        let s = robot.state()?;
        assert!(s.moving && (s.r_t_f.translation().x - 5.0).abs() < 1e-12);
        robot.stop()?;
        assert!(!robot.state()?.moving);
        assert_eq!(
            (fake.commands(), fake.stops(), fake.reads()),
            (vec![ptp(5.0)], 1, 3)
        );
        fake.cut(lost());
        assert!(robot.state().is_err() && robot.command(&ptp(1.0)).is_err());
        assert!(robot.stop().is_err());
        assert_eq!((fake.commands().len(), fake.stops()), (1, 2));
        fake.restore();
        assert!(robot.state().is_ok());
        Ok(())
    }

    #[test]
    fn a_motion_of_some_reads_ends_after_them() -> Result<(), DeviceError> {
        let mut robot = FakeRobot::new().moving(Motion::Reads(2));
        robot.command(&ptp(1.0))?;
        let moving: Vec<bool> = (0..3)
            .map(|_| robot.state().map(|s| s.moving))
            .collect::<Result<_, _>>()?;
        assert_eq!(moving, [true, true, false]);
        Ok(())
    }
}
