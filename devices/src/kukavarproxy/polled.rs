//! A robot whose state is read on a thread of its own, one read per step of the caller's
//! loop, so that the loop's step (the tracker → Slicer stream) never waits for the robot's
//! round trips (issue 32.3: `KukaRobot::state` is four KukaVarProxy requests over TCP).
//!
//! The heartbeat stays tied to the loop's progress: the thread reads (and `KukaRobot::state`
//! beats) only after the loop has asked for a state since its last read, so a loop that
//! hangs asks nothing, the heartbeat stops changing and the KRL program's watch brakes the
//! robot (`NT_HB_TIMEOUT_MS`, krl/README.md). What the loop gets is the newest state read:
//! one read older than a synchronous read would give, marked `moving` while it may predate
//! the last command or stop; when the newest read is older than [`PolledRobot::STALE`] (after
//! a pause of the loop, or a link that hangs inside a read) it waits that long for a new one,
//! then fails (the service holds on it). Commands, stops and the
//! other calls go to the robot at once, on the caller's thread.

use navtwin_core::envelope::ControllerSpeed;
use navtwin_core::sync::lock;
use navtwin_core::{DeviceError, MotionCommand, Robot, RobotState};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// What the reading thread and the loop share.
struct Shared {
    robot: Mutex<Box<dyn Robot + Send>>,
    latest: Mutex<Latest>,
    asked: Condvar,
    read: Condvar,
    stop: AtomicBool,
}

#[derive(Default)]
struct Latest {
    /// The newest read (none before the first).
    state: Option<Result<RobotState, DeviceError>>,
    /// When it was read.
    read_at: Option<Instant>,
    /// The commands (and stops) sent so far; `state_commands` is this count when the read began.
    commands: u64,
    state_commands: u64,
    /// The loop's state requests, and the request count the last read served.
    asked: u64,
    served: u64,
}

/// A [`Robot`] whose `state()` returns at once with the newest state read by its thread.
pub struct PolledRobot {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

impl PolledRobot {
    /// A state older than this is not handed out: `state()` waits this long for a newer one.
    pub const STALE: Duration = Duration::from_millis(500);
    /// How long the first `state()` waits for the thread's first read.
    pub const FIRST_READ: Duration = Duration::from_secs(2);

    /// Starts the reading thread over `robot`.
    pub fn spawn(robot: Box<dyn Robot + Send>) -> std::io::Result<Self> {
        let shared = Arc::new(Shared {
            robot: Mutex::new(robot),
            latest: Mutex::new(Latest::default()),
            asked: Condvar::new(),
            read: Condvar::new(),
            stop: AtomicBool::new(false),
        });
        let reader = Arc::clone(&shared);
        let thread = std::thread::Builder::new()
            .name("robot-state".into())
            .spawn(move || read_on_request(&reader))?;
        Ok(Self {
            shared,
            thread: Some(thread),
        })
    }

    /// Runs `f` on the robot and counts it as a command: reads begun before it returned
    /// report `moving` until a read begun after it.
    fn commanding<T>(
        &mut self,
        f: impl FnOnce(&mut dyn Robot) -> Result<T, DeviceError>,
    ) -> Result<T, DeviceError> {
        let mut robot = lock(&self.shared.robot);
        let out = f(robot.as_mut());
        lock(&self.shared.latest).commands += 1;
        out
    }
}

/// The thread: one read for each request of the loop's, none without one.
fn read_on_request(shared: &Shared) {
    loop {
        let commands = {
            let mut latest = lock(&shared.latest);
            while latest.asked == latest.served && !shared.stop.load(Ordering::SeqCst) {
                latest = shared.asked.wait(latest).unwrap_or_else(|p| p.into_inner());
            }
            if shared.stop.load(Ordering::SeqCst) {
                return;
            }
            latest.served = latest.asked;
            latest.commands
        };
        let state = lock(&shared.robot).state();
        let mut latest = lock(&shared.latest);
        latest.state = Some(state);
        latest.read_at = Some(Instant::now());
        latest.state_commands = commands;
        shared.read.notify_all();
    }
}

impl Robot for PolledRobot {
    fn command(&mut self, cmd: &MotionCommand) -> Result<(), DeviceError> {
        self.commanding(|r| r.command(cmd))
    }

    /// The newest state read, and a request for the next read (the heartbeat of a
    /// `KukaRobot`). It waits only when the newest read is older than [`PolledRobot::STALE`]
    /// (the first call, a step after a pause of the loop, a read that hangs): for a read
    /// that ends within `STALE` (the first: [`PolledRobot::FIRST_READ`]), else an error.
    fn state(&mut self) -> Result<RobotState, DeviceError> {
        let shared = &self.shared;
        let asked_at = Instant::now();
        let mut latest = lock(&shared.latest);
        latest.asked += 1;
        shared.asked.notify_one();
        let wait = if latest.state.is_none() {
            Self::FIRST_READ
        } else {
            Self::STALE
        };
        let deadline = asked_at + wait;
        let recent = |l: &Latest| {
            l.read_at
                .is_some_and(|t| asked_at.saturating_duration_since(t) <= Self::STALE)
        };
        while !recent(&latest) {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(DeviceError::timeout(match latest.read_at {
                    Some(t) => format!("robot state not read for {} ms", t.elapsed().as_millis()),
                    None => format!("robot state: no first read within {} ms", wait.as_millis()),
                }));
            }
            latest = shared
                .read
                .wait_timeout(latest, left)
                .map(|(g, _)| g)
                .unwrap_or_else(|p| p.into_inner().0);
        }
        let predates_command = latest.state_commands != latest.commands;
        match latest.state.clone() {
            Some(Ok(mut s)) => {
                s.moving |= predates_command;
                Ok(s)
            }
            Some(Err(e)) => Err(e),
            None => Err(DeviceError::timeout("robot state: none read")),
        }
    }

    fn wait_idle(&mut self, timeout_s: f64) -> Result<RobotState, DeviceError> {
        lock(&self.shared.robot).wait_idle(timeout_s)
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        self.commanding(|r| r.stop())
    }

    fn controller_speed(&mut self) -> Result<ControllerSpeed, DeviceError> {
        lock(&self.shared.robot).controller_speed()
    }
}

impl Drop for PolledRobot {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        {
            let _latest = lock(&self.shared.latest);
            self.shared.asked.notify_all();
        }
        if let Some(t) = self.thread.take() {
            // A reading thread that panicked has nothing left to clean up.
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use navtwin_core::DeviceErrorKind;
    use navtwin_testkit::{FakeRobot, Motion};

    /// A polled robot over one whose every state read takes `delay_ms`, moving from a
    /// command until stopped; the fake counts the reads.
    fn slow(delay_ms: u64) -> (PolledRobot, FakeRobot) {
        let robot = FakeRobot::new()
            .moving(Motion::UntilStopped)
            .slowed(Duration::from_millis(delay_ms));
        (PolledRobot::spawn(Box::new(robot.clone())).unwrap(), robot)
    }

    #[test]
    fn a_state_after_the_first_does_not_wait_for_the_robots_read() {
        let (mut robot, _) = slow(20);
        robot.state().unwrap();
        // 20 ms a read; a step's state returns at once (bound: a tenth of a read, far
        // above a mutex and a clone, far below the read).
        for _ in 0..10 {
            let t = Instant::now();
            robot.state().unwrap();
            assert!(t.elapsed() < Duration::from_millis(2), "{:?}", t.elapsed());
        }
    }

    #[test]
    fn no_step_no_read_so_a_hung_loop_stops_the_heartbeat() {
        let (mut robot, reads) = slow(1);
        robot.state().unwrap();
        std::thread::sleep(Duration::from_millis(50));
        let after_one = reads.reads();
        // One request, one read (the first call's), however long the loop then hangs.
        assert_eq!(after_one, 1);
        std::thread::sleep(Duration::from_millis(200));
        assert_eq!(reads.reads(), 1);
        robot.state().unwrap();
        std::thread::sleep(Duration::from_millis(50));
        assert_eq!(reads.reads(), 2);
    }

    #[test]
    fn a_state_read_before_a_command_reports_moving() {
        let (mut robot, _) = slow(30);
        assert!(!robot.state().unwrap().moving);
        robot.command(&MotionCommand::PtpJoints([0.0; 6])).unwrap();
        // The read that was running began before the command: moving, whatever it read.
        assert!(robot.state().unwrap().moving);
        robot.stop().unwrap();
        assert!(robot.state().unwrap().moving);
        // Reads begun after the stop: the robot's own answer.
        std::thread::sleep(Duration::from_millis(100));
        robot.state().unwrap();
        std::thread::sleep(Duration::from_millis(100));
        assert!(!robot.state().unwrap().moving);
    }

    #[test]
    fn after_a_pause_of_the_loop_the_state_is_read_again_not_refused() {
        let (mut robot, reads) = slow(5);
        robot.state().unwrap();
        std::thread::sleep(PolledRobot::STALE + Duration::from_millis(100));
        robot.state().unwrap();
        assert_eq!(reads.reads(), 2);
    }

    #[test]
    fn a_read_that_hangs_is_an_error_once_the_newest_is_stale() {
        // Each read takes 1.5 s: the first is within FIRST_READ, the second still runs
        // when the newest is 600 ms old, and 500 ms more do not end it.
        let (mut robot, _) = slow(1500);
        robot.state().unwrap();
        robot.state().unwrap();
        std::thread::sleep(Duration::from_millis(600));
        let err = robot.state().unwrap_err();
        assert!(err.kind() == DeviceErrorKind::Timeout, "{err}");
    }
}
