//! `PolledRobot` over `KukaRobot` over the emulated `navtwin_server` (issue 32.3): the
//! robot's reads run on their own thread, and a loop that stops stepping still stops the
//! robot — the heartbeat follows the loop's steps, not the thread.

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

use navtwin_core::{MotionCommand, Pose, Robot};
use navtwin_devices::kukavarproxy::{
    ClientConfig, EmulatorConfig, KrlValue, KukaRobot, KukaRobotConfig, KukaVarProxyEmulator,
    PolledRobot, ProgramStatus,
};
use navtwin_testkit::{FakeRobot, Motion};
use std::time::{Duration, Instant};

#[test]
fn a_loop_that_stops_stepping_stops_the_robot_though_the_reads_run_on_a_thread() {
    // Moves from a command until stopped, at joints the emulator can report.
    let mover = FakeRobot::new()
        .at([0.0, -1.5, 1.5, 0.0, 1.0, 0.0], Pose::identity())
        .moving(Motion::UntilStopped);
    let emu = KukaVarProxyEmulator::bind(
        EmulatorConfig {
            port: 0,
            ..EmulatorConfig::default()
        },
        Box::new(mover.clone()),
    )
    .and_then(KukaVarProxyEmulator::spawn)
    .unwrap();
    let client = ClientConfig {
        port: emu.local_addr().port(),
        ..ClientConfig::default()
    };
    let mut robot = PolledRobot::spawn(Box::new(KukaRobot::new(KukaRobotConfig {
        client: client.clone(),
        ..KukaRobotConfig::default()
    })))
    .unwrap();
    // A step loop at 100 Hz: each step's state() is one read, one beat.
    let step_for = |robot: &mut PolledRobot, d: Duration| {
        let end = Instant::now() + d;
        while Instant::now() < end {
            robot.state().unwrap();
            std::thread::sleep(Duration::from_millis(10));
        }
    };
    step_for(&mut robot, Duration::from_millis(100));
    robot
        .command(&MotionCommand::PtpJoints([0.0, -1.5, 1.5, 0.0, 1.0, 0.0]))
        .unwrap();
    // Stepping: the motion runs well past the heartbeat's 200 ms.
    step_for(&mut robot, Duration::from_millis(600));
    assert!(mover.is_moving(), "stopped while the loop stepped");
    assert!(robot.state().unwrap().moving);
    assert_eq!(emu.heartbeat_stops(), 0);
    // The loop hangs (no state() for 1 s): the thread reads nothing, nothing beats, the
    // program brakes after NT_HB_TIMEOUT_MS (200 ms) and reports status 4.
    std::thread::sleep(Duration::from_secs(1));
    assert!(!mover.is_moving(), "still moving with the loop hung");
    assert_eq!(emu.heartbeat_stops(), 1);
    let mut watch = navtwin_devices::kukavarproxy::KukaVarProxyClient::new(client);
    let status = i32::parse_krl(&watch.read("COM_STATUS").unwrap()).unwrap();
    assert_eq!(status, ProgramStatus::HeartbeatLost.code());
    drop(robot);
    emu.stop();
}
