//! KukaVarProxy over loopback: our client and `KukaRobot` against our emulator (the state
//! machine of `krl/navtwin_server.src`: stop and resume, the heartbeat armed at start, the
//! stop-then-command re-target, refusals through `COM_STATUS`, the override scaling the
//! speed, the approach), the variable interface against `krl/navtwin_server.dat`, a lost
//! reply mid-move (no duplicated motion), and py-openshowvar 1.1.7 against the emulator.

// Test code: its helpers outside #[test] unwrap and print too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used, clippy::print_stderr)]

use navtwin_core::envelope::OperatingMode;
use navtwin_core::{
    CartesianTarget, DeviceError, DeviceErrorKind, Joints, KukaPose, MotionCommand, Pose, Robot,
    RobotState,
};
use navtwin_devices::clock::monotonic_ns;
use navtwin_devices::kukavarproxy::codec::{MODE_WRITE, decode_request, split_frame};
use navtwin_devices::kukavarproxy::robot::{KrlType, Writer, names};
use navtwin_devices::kukavarproxy::{
    ClientConfig, E6Axis, E6Pos, EmulatorConfig, EmulatorHandle, KrcVariables, KrlValue, KukaRobot,
    KukaRobotConfig, KukaVarProxyClient, KukaVarProxyEmulator, KvpError, ProgramSettings,
    ProgramStatus, VARIABLES,
};
use navtwin_devices::stamp_log::read_stamp_log;
use std::collections::BTreeSet;
use std::io::{Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Test-only kinematic stand-in for a robot (not a KUKA model): joints 1–3 are the flange
/// position in metres, joints 4–6 its KUKA A, B, C in radians, all moving synchronously at
/// `SPEED` rad/s times the speed scale (set through the emulator) on the wall clock, with
/// no ramp. Targets beyond `REACH_MM` from the base are refused. Not testkit's
/// `FakeRobot`: these tests time motions and the speed scale the emulator sets, and read a
/// pose that follows the joints, which a fake that reports a fixed pose cannot give.
struct StandIn {
    from: Joints,
    to: Joints,
    t0: Instant,
    duration_s: f64,
    commands: Commands,
    scale: Arc<AtomicU64>,
}

/// The commands a stand-in was given, in order.
type Commands = Arc<Mutex<Vec<MotionCommand>>>;

fn count(commands: &Commands) -> usize {
    commands.lock().unwrap().len()
}

const SPEED: f64 = 0.5;
const REACH_MM: f64 = 900.0;
const HOME: Joints = [0.4, 0.0, 0.5, 0.0, 0.5, 0.0];

impl StandIn {
    fn new(commands: Commands) -> Self {
        Self {
            from: HOME,
            to: HOME,
            t0: Instant::now(),
            duration_s: 0.0,
            commands,
            scale: Arc::new(AtomicU64::new(1.0f64.to_bits())),
        }
    }

    fn joints_now(&self) -> (Joints, bool) {
        let s = if self.duration_s > 0.0 {
            (self.t0.elapsed().as_secs_f64() / self.duration_s).min(1.0)
        } else {
            1.0
        };
        let mut j = self.from;
        for (k, v) in j.iter_mut().enumerate() {
            *v += s * (self.to[k] - self.from[k]);
        }
        (j, s < 1.0)
    }

    fn pose(j: &Joints) -> Pose {
        let k = KukaPose {
            x: j[0] * 1000.0,
            y: j[1] * 1000.0,
            z: j[2] * 1000.0,
            a: j[3].to_degrees(),
            b: j[4].to_degrees(),
            c: j[5].to_degrees(),
        };
        Pose::from_kuka(&k).unwrap()
    }

    fn inverse(t: &CartesianTarget) -> Result<Joints, DeviceError> {
        let k = t.r_t_f.to_kuka();
        if t.r_t_f.translation().norm() > REACH_MM {
            return Err(DeviceError::refused("out of reach"));
        }
        Ok([
            k.x / 1000.0,
            k.y / 1000.0,
            k.z / 1000.0,
            k.a.to_radians(),
            k.b.to_radians(),
            k.c.to_radians(),
        ])
    }
}

impl Robot for StandIn {
    fn command(&mut self, cmd: &MotionCommand) -> Result<(), DeviceError> {
        let to = match cmd {
            MotionCommand::PtpJoints(j) => *j,
            MotionCommand::Ptp(t) | MotionCommand::Lin(t) => Self::inverse(t)?,
        };
        let (now, _) = self.joints_now();
        let span = now
            .iter()
            .zip(&to)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        self.commands.lock().unwrap().push(*cmd);
        self.from = now;
        self.to = to;
        self.t0 = Instant::now();
        self.duration_s = span / (SPEED * f64::from_bits(self.scale.load(Ordering::SeqCst)));
        Ok(())
    }

    fn state(&mut self) -> Result<RobotState, DeviceError> {
        let (joints, moving) = self.joints_now();
        Ok(RobotState {
            joints,
            r_t_f: Self::pose(&joints),
            moving,
            time_s: self.t0.elapsed().as_secs_f64(),
        })
    }

    fn wait_idle(&mut self, _timeout_s: f64) -> Result<RobotState, DeviceError> {
        self.state()
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        let (now, _) = self.joints_now();
        self.from = now;
        self.to = now;
        self.duration_s = 0.0;
        Ok(())
    }
}

/// An emulator over a stand-in whose speed follows the emulator's speed scale.
fn emulator_with(config: EmulatorConfig) -> (EmulatorHandle, Commands) {
    let commands = Commands::default();
    let robot = StandIn::new(commands.clone());
    let scale = robot.scale.clone();
    let emu = KukaVarProxyEmulator::bind(config, Box::new(robot))
        .unwrap()
        .with_speed_scale(Box::new(move |s| {
            scale.store(s.to_bits(), Ordering::SeqCst);
            Ok(())
        }))
        .spawn()
        .unwrap();
    (emu, commands)
}

fn emulator() -> (EmulatorHandle, Commands) {
    emulator_with(EmulatorConfig {
        port: 0,
        ..EmulatorConfig::default()
    })
}

/// A raw client that has told the program its tool and base and beats once: what a
/// KRL-aware script does before a command.
fn ready_client(addr: SocketAddr) -> KukaVarProxyClient {
    let mut c = KukaVarProxyClient::new(client_config(addr));
    c.write(names::COM_TOOL_NO, "0").unwrap();
    c.write(names::COM_BASE_NO, "0").unwrap();
    c.write(names::COM_HEARTBEAT, "1").unwrap();
    c
}

fn status(c: &mut KukaVarProxyClient) -> ProgramStatus {
    let code = c.read_value::<i32>(names::COM_STATUS).unwrap();
    ProgramStatus::from_code(code).unwrap()
}

fn client_config(addr: SocketAddr) -> ClientConfig {
    ClientConfig {
        host: addr.ip().to_string(),
        port: addr.port(),
        reply_timeout_ms: 2000,
        ..ClientConfig::default()
    }
}

fn robot(addr: SocketAddr) -> KukaRobot {
    KukaRobot::new(KukaRobotConfig {
        client: client_config(addr),
        ..KukaRobotConfig::default()
    })
}

#[test]
fn client_reads_and_writes_the_emulator() {
    let (emu, _) = emulator();
    let mut c = KukaVarProxyClient::new(client_config(emu.local_addr()));
    let pos: E6Pos = c.read_value("$POS_ACT").unwrap();
    assert!((pos.pose.x - 400.0).abs() < 1e-6 && (pos.pose.z - 500.0).abs() < 1e-6);
    assert!((pos.pose.b - 0.5_f64.to_degrees()).abs() < 1e-6);
    // Turn bits: no axis negative; Status bit 2: A5 > 0.
    assert_eq!((pos.s, pos.t), (Some(0), Some(0)));
    let axes: E6Axis = c.read_value("$axis_act").unwrap();
    assert!((axes.a[4] - 0.5_f64.to_degrees()).abs() < 1e-6);
    assert_eq!(c.read_value::<i32>("$OV_PRO").unwrap(), 100);
    assert_eq!(c.write("$OV_PRO", "35").unwrap(), "35");
    assert_eq!(c.read_value::<i32>("$OV_PRO").unwrap(), 35);
    assert_eq!(c.read("PING").unwrap(), "PONG");
    assert_eq!(
        c.read_value::<OperatingMode>("$MODE_OP").unwrap(),
        OperatingMode::T1
    );
    assert_eq!(status(&mut c), ProgramStatus::Idle);
    // An unknown action is a command the program refuses, not a refused write.
    assert_eq!(c.write("COM_ACTION", "7").unwrap(), "7");
    assert_eq!(c.read("COM_ACTION").unwrap(), "0");
    assert_eq!(status(&mut c), ProgramStatus::UnknownAction);
    for refused in [
        c.read("$NO_SUCH_VAR").err(),
        c.write("$NO_SUCH_VAR", "1").err(),
        c.write("$POS_ACT", "{E6POS: X 0}").err(),
        c.write("$OV_PRO", "150").err(),
        c.write("COM_E6POS", "{E6POS: X 1}").err(),
        c.write("$MODE_OP", "#AUT").err(),
        c.write("COM_STATUS", "2").err(),
        c.write("NT_VEL_CP", "2.0").err(),
    ] {
        assert!(
            matches!(refused, Some(KvpError::Refused { .. })),
            "{refused:?}"
        );
    }
    // One connection served all of it, with increasing message ids.
    assert_eq!(c.connection_count(), 1);
    emu.stop();
}

#[test]
fn a_reply_tap_records_every_reply_of_a_session() {
    use navtwin_devices::kukavarproxy::codec::decode_reply;
    use navtwin_devices::record::{Channel, RecordReader, Recorder, SharedRecorder};
    let (emu, _) = emulator();
    let shared = SharedRecorder::new(Recorder::new(Vec::new()).unwrap());
    let mut c = KukaVarProxyClient::new(client_config(emu.local_addr()));
    c.set_reply_tap(shared.tap());
    c.read("$POS_ACT").unwrap();
    c.write("$OV_PRO", "20").unwrap();
    assert!(c.read("$NO_SUCH_VAR").is_err());
    drop(c);
    let bytes = shared.into_recorder().unwrap().finish().unwrap();
    let replies: Vec<_> = RecordReader::new(bytes.as_slice())
        .unwrap()
        .map(|r| {
            let r = r.unwrap();
            assert_eq!(r.channel, Channel::KukaVarProxy);
            decode_reply(&r.bytes).unwrap()
        })
        .collect();
    let oks: Vec<bool> = replies.iter().map(|r| r.ok).collect();
    assert_eq!(oks, [true, true, false]);
    assert_eq!(replies[1].value, "20");
    emu.stop();
}

#[test]
fn kuka_robot_moves_at_the_robots_speed_and_refuses_the_unreachable() {
    let (emu, commands) = emulator();
    let mut r = robot(emu.local_addr());
    let target: Joints = [0.5, 0.1, 0.4, 0.2, 0.3, -0.1];
    let t0 = Instant::now();
    r.command(&MotionCommand::PtpJoints(target)).unwrap();
    assert!(r.state().unwrap().moving);
    // Busy: a second trigger while the first runs is refused, not queued or lost.
    let busy = r.command(&MotionCommand::PtpJoints(HOME));
    assert!(
        matches!(busy, Err(ref e) if e.kind() == DeviceErrorKind::Refused),
        "{busy:?}"
    );
    let done = r.wait_idle(5.0).unwrap();
    let took = t0.elapsed().as_secs_f64();
    // Largest joint step 0.2 rad at 0.5 rad/s: 0.4 s, never less; polling (20 ms) and a
    // loaded CI machine add a little.
    assert!((0.4..2.0).contains(&took), "took {took} s");
    // The wire carries degrees with 6 decimals: 5e-7° ≈ 1e-8 rad.
    for (a, b) in done.joints.iter().zip(&target) {
        assert!((a - b).abs() < 2e-8);
    }
    assert!(!done.moving);

    // LIN to a Cartesian target: arrives at that flange pose.
    let goal = Pose::from_kuka(&KukaPose {
        x: 450.0,
        y: 50.0,
        z: 420.0,
        a: 10.0,
        b: 20.0,
        c: -5.0,
    })
    .unwrap();
    let cart = CartesianTarget {
        r_t_f: goal,
        status: Some(2),
        turn: Some(0),
    };
    r.command(&MotionCommand::Lin(cart)).unwrap();
    let done = r.wait_idle(5.0).unwrap();
    let (angle, dist) = done.r_t_f.distance(&goal);
    assert!(dist < 1e-3 && angle < 1e-6, "{dist} mm, {angle} rad");

    // Out of reach: refused by the controller, COM_ACTION stays 0, the robot does not move.
    let far = CartesianTarget {
        r_t_f: Pose::from_translation([2000.0, 0.0, 0.0].into()),
        status: None,
        turn: None,
    };
    let before = count(&commands);
    let refused = r.command(&MotionCommand::Ptp(far));
    assert!(
        matches!(refused, Err(ref e) if e.kind() == DeviceErrorKind::Refused),
        "{refused:?}"
    );
    assert_eq!(count(&commands), before);
    assert!(!r.state().unwrap().moving);
    emu.stop();
}

#[test]
fn variable_names_come_from_the_configuration() {
    let json = r#"{"client": {"host": "127.0.0.1", "port": 7000},
                   "variables": {"com_e6axis": "NT_AXIS", "com_action": "NT_ACTION"}}"#;
    let mut config: KukaRobotConfig = serde_json::from_str(json).unwrap();
    assert_eq!(
        config.variables.com_e6pos, "COM_E6POS",
        "unnamed ones keep their default"
    );
    let commands = Commands::default();
    let emu_config = EmulatorConfig {
        port: 0,
        variables: config.variables.clone(),
        ..EmulatorConfig::default()
    };
    let emu = KukaVarProxyEmulator::bind(emu_config, Box::new(StandIn::new(commands.clone())))
        .unwrap()
        .spawn()
        .unwrap();
    config.client = client_config(emu.local_addr());
    let mut r = KukaRobot::new(config);
    let target: Joints = [0.42, 0.0, 0.5, 0.0, 0.5, 0.0];
    r.command(&MotionCommand::PtpJoints(target)).unwrap();
    let done = r.wait_idle(5.0).unwrap();
    assert!((done.joints[0] - target[0]).abs() < 2e-8);
    // An adapter expecting the default names finds no such program variables.
    let mut default_names = robot(emu.local_addr());
    let e = default_names.command(&MotionCommand::PtpJoints(HOME));
    assert!(
        matches!(e, Err(ref e) if e.kind() == DeviceErrorKind::Refused),
        "{e:?}"
    );
    assert_eq!(count(&commands), 1);
    emu.stop();
}

#[test]
fn stop_brakes_and_clears_the_trigger() {
    let (emu, _) = emulator();
    let mut r = robot(emu.local_addr());
    r.command(&MotionCommand::PtpJoints([0.8, 0.0, 0.5, 0.0, 0.5, 0.0]))
        .unwrap();
    std::thread::sleep(Duration::from_millis(100));
    r.stop().unwrap();
    let s = r.state().unwrap();
    assert!(!s.moving);
    // Stopped part-way (about 0.05 rad along the 0.4 rad move; the whole move takes 0.8 s).
    assert!(s.joints[0] > 0.4 && s.joints[0] < 0.75, "{}", s.joints[0]);
    let later = r.wait_idle(1.0).unwrap();
    assert!((later.joints[0] - s.joints[0]).abs() < 1e-9);
    emu.stop();
}

/// Polls until `COM_ACTION` reads 0 (bounded: the generous limit is for a loaded CI machine).
fn until_idle(c: &mut KukaVarProxyClient, limit: Duration) {
    let t0 = Instant::now();
    while c.read(names::COM_ACTION).unwrap() != "0" {
        assert!(t0.elapsed() < limit, "COM_ACTION never returned to 0");
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn axis_text(j: &Joints) -> String {
    E6Axis::from_joints(j).unwrap().to_krl().unwrap()
}

#[test]
fn a_stop_brakes_with_the_trigger_still_set_then_the_program_takes_the_next_command() {
    // A long braking window and heartbeat timeout, so that the checks inside them hold on a
    // loaded machine; the state machine is the same at the defaults.
    let (emu, commands) = emulator_with(EmulatorConfig {
        port: 0,
        brake_ms: 500,
        settings: ProgramSettings {
            heartbeat_timeout_ms: 10_000,
            ..ProgramSettings::default()
        },
        ..EmulatorConfig::default()
    });
    let mut c = ready_client(emu.local_addr());
    c.write(
        names::COM_E6AXIS,
        &axis_text(&[0.8, 0.0, 0.5, 0.0, 0.5, 0.0]),
    )
    .unwrap();
    c.write(names::COM_ACTION, "2").unwrap();
    assert_eq!(status(&mut c), ProgramStatus::Running);
    std::thread::sleep(Duration::from_millis(100));
    c.write(names::COM_STOP, "TRUE").unwrap();
    // As on the KRC4: until the interrupt routine has braked, COM_ACTION and COM_STOP stay
    // set; the robot already stands.
    assert_eq!(c.read(names::COM_ACTION).unwrap(), "2");
    assert!(c.read_value::<bool>(names::COM_STOP).unwrap());
    let braking: E6Axis = c.read_value(names::AXIS_ACT).unwrap();
    until_idle(&mut c, Duration::from_secs(5));
    assert!(!c.read_value::<bool>(names::COM_STOP).unwrap());
    assert_eq!(status(&mut c), ProgramStatus::Stopped);
    let stopped: E6Axis = c.read_value(names::AXIS_ACT).unwrap();
    assert_eq!(stopped, braking);
    // Stopped part-way along the 0.4 rad move (0.05 rad after 0.1 s; the move takes 0.8 s).
    assert!((0.42..0.75).contains(&stopped.joints()[0]), "{stopped:?}");
    // RESUME took the program back to its loop: the next command runs to its end.
    c.write(names::COM_E6AXIS, &axis_text(&HOME)).unwrap();
    c.write(names::COM_ACTION, "2").unwrap();
    assert_eq!(status(&mut c), ProgramStatus::Running);
    until_idle(&mut c, Duration::from_secs(5));
    assert_eq!(status(&mut c), ProgramStatus::Done);
    let home: E6Axis = c.read_value(names::AXIS_ACT).unwrap();
    // The wire carries degrees with 6 decimals: 5e-7° ≈ 1e-8 rad.
    assert!((home.joints()[0] - HOME[0]).abs() < 2e-8);
    assert_eq!(count(&commands), 2);
    emu.stop();
}

#[test]
fn a_stop_during_a_motion_then_a_new_command_runs_the_new_command() {
    // The service's re-target: stop, then at once the new target.
    let (emu, commands) = emulator();
    let mut r = robot(emu.local_addr());
    r.command(&MotionCommand::PtpJoints([0.8, 0.0, 0.5, 0.0, 0.5, 0.0]))
        .unwrap();
    std::thread::sleep(Duration::from_millis(100));
    r.stop().unwrap();
    let target: Joints = [0.5, 0.05, 0.45, 0.0, 0.5, 0.0];
    r.command(&MotionCommand::PtpJoints(target)).unwrap();
    let done = r.wait_idle(5.0).unwrap();
    for (a, b) in done.joints.iter().zip(&target) {
        assert!((a - b).abs() < 2e-8, "{:?}", done.joints);
    }
    assert_eq!(count(&commands), 2);
    let mut c = KukaVarProxyClient::new(client_config(emu.local_addr()));
    assert_eq!(status(&mut c), ProgramStatus::Done);
    emu.stop();
}

#[test]
fn a_silent_heartbeat_at_start_refuses_the_trigger_and_says_so() {
    let (emu, commands) = emulator();
    let mut c = KukaVarProxyClient::new(client_config(emu.local_addr()));
    c.write(names::COM_TOOL_NO, "0").unwrap();
    c.write(names::COM_BASE_NO, "0").unwrap();
    c.write(
        names::COM_E6AXIS,
        &axis_text(&[0.5, 0.0, 0.5, 0.0, 0.5, 0.0]),
    )
    .unwrap();
    // No beat since the program started: the write is taken, the command refused, reported.
    assert_eq!(c.write(names::COM_ACTION, "2").unwrap(), "2");
    assert_eq!(c.read(names::COM_ACTION).unwrap(), "0");
    assert_eq!(status(&mut c), ProgramStatus::HeartbeatSilent);
    assert_eq!(count(&commands), 0);
    let still: E6Axis = c.read_value(names::AXIS_ACT).unwrap();
    assert!((still.joints()[0] - HOME[0]).abs() < 2e-8);
    // KukaRobot beats before every command: the same command runs.
    let mut r = robot(emu.local_addr());
    r.command(&MotionCommand::PtpJoints([0.5, 0.0, 0.5, 0.0, 0.5, 0.0]))
        .unwrap();
    assert_eq!(count(&commands), 1);
    r.wait_idle(5.0).unwrap();
    emu.stop();
}

fn refused_with(result: Result<(), DeviceError>, code: ProgramStatus) {
    match result {
        Err(why) if why.kind() == DeviceErrorKind::Refused => assert!(
            why.context().contains(&format!("= {}:", code.code()))
                && why.context().contains(code.meaning()),
            "{why}"
        ),
        other => panic!("expected a refusal {code:?}, got {other:?}"),
    }
}

#[test]
fn refusals_come_back_through_com_status_with_their_reason() {
    let (emu, commands) = emulator_with(EmulatorConfig {
        port: 0,
        override_percent: 50,
        settings: ProgramSettings {
            ov_pro_max_percent: 30,
            ..ProgramSettings::default()
        },
        ..EmulatorConfig::default()
    });
    let step = MotionCommand::PtpJoints([0.45, 0.0, 0.5, 0.0, 0.5, 0.0]);
    let mut r = robot(emu.local_addr());
    refused_with(r.command(&step), ProgramStatus::OverrideTooHigh);
    r.set_override_percent(30).unwrap();
    let mut other_tool = KukaRobot::new(KukaRobotConfig {
        client: client_config(emu.local_addr()),
        tool_no: 1,
        ..KukaRobotConfig::default()
    });
    refused_with(other_tool.command(&step), ProgramStatus::ToolBaseMismatch);
    // Out of the stand-in's reach: the robot refuses, the program reports 14.
    let far = CartesianTarget {
        r_t_f: Pose::from_translation([2000.0, 0.0, 0.0].into()),
        status: Some(2),
        turn: Some(0),
    };
    refused_with(
        r.command(&MotionCommand::Ptp(far)),
        ProgramStatus::Unreachable,
    );
    // A stand-off in another Status branch: the program refuses (16); the client already
    // refuses it before writing anything.
    let mut c = ready_client(emu.local_addr());
    let mut standoff = E6Pos::from_target(&far).unwrap();
    standoff.s = Some(3);
    c.write(names::COM_STANDOFF, &standoff.to_krl().unwrap())
        .unwrap();
    c.write(names::COM_ACTION, "4").unwrap();
    assert_eq!(status(&mut c), ProgramStatus::BranchMismatch);
    let other_branch = CartesianTarget {
        status: Some(3),
        ..far
    };
    assert!(matches!(
        r.approach(&other_branch, &far),
        Err(ref e) if e.kind() == DeviceErrorKind::Refused
    ));
    assert_eq!(count(&commands), 0, "no refused command reached the robot");
    r.command(&step).unwrap();
    r.wait_idle(5.0).unwrap();
    assert_eq!(count(&commands), 1);
    emu.stop();
}

#[test]
fn controller_mode_reads_the_mode_the_override_and_the_programs_settings() {
    let settings = ProgramSettings {
        tool_no: 0,
        base_no: 0,
        vel_cp_mm_s: 120.0,
        acc_cp_mm_s2: 800.0,
        vel_axis_percent: 15,
        acc_axis_percent: 25,
        ov_pro_max_percent: 40,
        heartbeat_timeout_ms: 150,
    };
    let (emu, _) = emulator_with(EmulatorConfig {
        port: 0,
        mode: OperatingMode::Aut,
        override_percent: 25,
        settings,
        ..EmulatorConfig::default()
    });
    let mut r = robot(emu.local_addr());
    let m = r.controller_mode().unwrap();
    assert_eq!((m.mode, m.override_percent), (OperatingMode::Aut, 25));
    // m/s on the wire with 6 decimals: 1e-6 m/s = 1e-3 mm/s at most.
    assert!((m.settings.vel_cp_mm_s - 120.0).abs() < 1e-3);
    assert!((m.settings.acc_cp_mm_s2 - 800.0).abs() < 1e-3);
    let exact = ProgramSettings {
        vel_cp_mm_s: 120.0,
        acc_cp_mm_s2: 800.0,
        ..m.settings
    };
    assert_eq!(exact, settings);
    assert_eq!(m.watch_last_beat, r.heartbeat_value());
    // The core's speed reading, for the service's envelope.
    let speed = r.controller_speed().unwrap();
    assert_eq!(
        (speed.mode, speed.override_percent),
        (OperatingMode::Aut, 25.0)
    );
    emu.stop();
}

/// The speed of joint 1 over about 0.4 s of a long move, at an override, measured from the
/// client: state reads every 20 ms (they beat, too), distance over elapsed time between
/// the first and the last.
fn joint_speed_at(percent: i32) -> f64 {
    let (emu, _) = emulator_with(EmulatorConfig {
        port: 0,
        override_percent: percent,
        ..EmulatorConfig::default()
    });
    let mut r = robot(emu.local_addr());
    // 1 rad: 2 s at full speed, longer than the measurement at any override.
    let mut far = HOME;
    far[0] += 1.0;
    r.command(&MotionCommand::PtpJoints(far)).unwrap();
    let first = (r.state().unwrap(), Instant::now());
    let mut last = first;
    while last.1 - first.1 < Duration::from_millis(400) {
        std::thread::sleep(Duration::from_millis(20));
        last = (r.state().unwrap(), Instant::now());
    }
    assert!(last.0.moving, "the move outlasts the measurement");
    r.stop().unwrap();
    emu.stop();
    (last.0.joints[0] - first.0.joints[0]) / (last.1 - first.1).as_secs_f64()
}

#[test]
fn the_override_scales_the_speed() {
    let full = joint_speed_at(100);
    let slow = joint_speed_at(30);
    // The stand-in moves at 0.5 rad/s times the scale, without a ramp. Each measurement's
    // error is the time between a reply and its timestamp over 0.4 s: ~1 % here, up to
    // tens of ms on a loaded CI machine; ±25 % on the ratio covers that.
    assert!((full - 0.5).abs() < 0.5 * 0.25, "{full} rad/s at 100 %");
    let ratio = slow / full;
    assert!(
        (ratio - 0.3).abs() < 0.3 * 0.25,
        "30 % override: ratio {ratio}"
    );
}

#[test]
fn the_approach_drives_to_the_standoff_then_in_to_the_target() {
    let (emu, commands) = emulator();
    let mut r = robot(emu.local_addr());
    let pose = |z: f64| {
        Pose::from_kuka(&KukaPose {
            x: 450.0,
            y: 20.0,
            z,
            a: 10.0,
            b: 25.0,
            c: 0.0,
        })
        .unwrap()
    };
    let at = |z: f64| CartesianTarget {
        r_t_f: pose(z),
        status: Some(2),
        turn: Some(0),
    };
    let (standoff, target) = (at(470.0), at(420.0));
    r.approach(&standoff, &target).unwrap();
    let done = r.wait_idle(10.0).unwrap();
    let (angle, dist) = done.r_t_f.distance(&target.r_t_f);
    assert!(dist < 1e-3 && angle < 1e-6, "{dist} mm, {angle} rad");
    // A PTP to the stand-off, then a LIN to the target, both with the S/T written.
    let log = commands.lock().unwrap().clone();
    assert_eq!(log.len(), 2, "{log:?}");
    let MotionCommand::Ptp(first) = log[0] else {
        panic!("{log:?}")
    };
    let MotionCommand::Lin(second) = log[1] else {
        panic!("{log:?}")
    };
    assert!(first.r_t_f.distance(&standoff.r_t_f).1 < 1e-3);
    assert!(second.r_t_f.distance(&target.r_t_f).1 < 1e-3);
    assert_eq!((first.status, first.turn), (Some(2), Some(0)));
    assert_eq!((second.status, second.turn), (Some(2), Some(0)));
    let mut c = KukaVarProxyClient::new(client_config(emu.local_addr()));
    assert_eq!(status(&mut c), ProgramStatus::Done);
    emu.stop();
}

/// The `DECL` lines of `krl/navtwin_server.dat`: (name, type), upper case.
fn dat_declarations() -> BTreeSet<(String, String)> {
    let text = krl_file("navtwin_server.dat");
    let mut out = BTreeSet::new();
    for line in text.lines().map(str::trim) {
        let mut words = line.split_whitespace();
        if !words.next().is_some_and(|w| w.eq_ignore_ascii_case("DECL")) {
            continue;
        }
        let mut ty = words.next().unwrap().to_ascii_uppercase();
        if ty == "GLOBAL" {
            ty = words.next().unwrap().to_ascii_uppercase();
        }
        let name = words
            .next()
            .unwrap()
            .trim_end_matches('=')
            .to_ascii_uppercase();
        assert!(out.insert((name.clone(), ty)), "{name} declared twice");
    }
    out
}

/// A relay that records the name of every request passing from the client to `upstream`.
fn spy(upstream: SocketAddr) -> (SocketAddr, Arc<Mutex<BTreeSet<String>>>) {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap();
    let seen = Arc::new(Mutex::new(BTreeSet::new()));
    let log = seen.clone();
    std::thread::spawn(move || {
        for conn in listener.incoming().take(4) {
            let (Ok(mut down), Ok(mut up)) = (conn, TcpStream::connect(upstream)) else {
                return;
            };
            let (mut up_r, mut down_w) = (up.try_clone().unwrap(), down.try_clone().unwrap());
            std::thread::spawn(move || std::io::copy(&mut up_r, &mut down_w));
            let log = log.clone();
            std::thread::spawn(move || {
                let (mut buf, mut chunk) = (Vec::new(), [0u8; 4096]);
                while let Ok(n @ 1..) = down.read(&mut chunk) {
                    buf.extend_from_slice(&chunk[..n]);
                    while let Some((_, frame, len)) = split_frame(&buf) {
                        if let Ok(req) = decode_request(frame) {
                            log.lock().unwrap().insert(req.name.to_ascii_uppercase());
                        }
                        if up.write_all(frame).is_err() {
                            return;
                        }
                        buf.drain(..len);
                    }
                }
            });
        }
    });
    (addr, seen)
}

/// A file of `krl/`.
fn krl_file(name: &str) -> String {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../krl")
        .join(name);
    std::fs::read_to_string(path).unwrap()
}

#[test]
fn the_status_codes_are_the_programs_and_the_readmes() {
    let codes: BTreeSet<(i32, String)> = ProgramStatus::ALL
        .iter()
        .map(|s| (s.code(), format!("{s:?}")))
        .collect();
    assert_eq!(codes.len(), ProgramStatus::ALL.len(), "codes are distinct");
    for s in ProgramStatus::ALL {
        assert_eq!(ProgramStatus::from_code(s.code()), Some(s));
    }
    // krl/README.md's table: `| code | `Name` | meaning | COM_ACTION |`.
    let readme: BTreeSet<(i32, String)> = krl_file("README.md")
        .lines()
        .filter_map(|l| {
            let mut cells = l.split('|').map(str::trim).skip(1);
            let code = cells.next()?.parse().ok()?;
            let name = cells.next()?.strip_prefix('`')?.strip_suffix('`')?;
            Some((code, name.to_string()))
        })
        .collect();
    assert_eq!(
        readme, codes,
        "krl/README.md's COM_STATUS table vs ProgramStatus"
    );
    // navtwin_server.src sets exactly these codes: every refusal is an nt_check RETURN (or
    // 14 from nt_axis_within_limits), the others COM_STATUS assignments; 1 is also nt_check's
    // "run".
    let src = krl_file("navtwin_server.src");
    let numbers_after = |prefix: &str| -> BTreeSet<i32> {
        src.lines()
            .filter_map(|l| l.trim().strip_prefix(prefix)?.trim().parse().ok())
            .collect()
    };
    let mut set = numbers_after("RETURN ");
    set.extend(numbers_after("COM_STATUS = "));
    let all: BTreeSet<i32> = codes.iter().map(|(c, _)| *c).collect();
    assert_eq!(
        set, all,
        "the codes navtwin_server.src sets vs ProgramStatus"
    );
}

#[test]
fn the_dat_file_declares_exactly_the_variables_client_and_emulator_use() {
    let upper = |s: &str| s.to_ascii_uppercase();
    // 1. The table's program variables are the .dat's declarations, names and types.
    let table: BTreeSet<(String, String)> = VARIABLES
        .iter()
        .filter(|v| v.in_dat())
        .map(|v| (upper(v.name), v.krl_type.krl_name().to_string()))
        .collect();
    assert_eq!(
        table,
        dat_declarations(),
        "VARIABLES vs krl/navtwin_server.dat"
    );
    let all: BTreeSet<String> = VARIABLES.iter().map(|v| upper(v.name)).collect();
    // 2. The configurable names default to the table's; the settings keep theirs.
    let mut defaults: BTreeSet<String> = KrcVariables::default()
        .names()
        .iter()
        .map(|n| upper(n))
        .collect();
    defaults.extend(
        VARIABLES
            .iter()
            .filter(|v| matches!(v.writer, Writer::Lab | Writer::Submit))
            .map(|v| upper(v.name)),
    );
    assert_eq!(defaults, all, "KrcVariables' defaults vs VARIABLES");
    // 3. The client asks for declared names only, and for every one of them.
    let (emu, _) = emulator();
    let (relay, seen) = spy(emu.local_addr());
    let mut r = robot(relay);
    r.controller_mode().unwrap();
    r.set_override_percent(100).unwrap();
    r.command(&MotionCommand::PtpJoints([0.8, 0.0, 0.5, 0.0, 0.5, 0.0]))
        .unwrap();
    r.stop().unwrap();
    let near = |z: f64| CartesianTarget {
        r_t_f: StandIn::pose(&[0.45, 0.0, z, 0.0, 0.5, 0.0]),
        status: Some(2),
        turn: Some(0),
    };
    r.command(&MotionCommand::Lin(near(0.45))).unwrap();
    r.wait_idle(5.0).unwrap();
    r.approach(&near(0.5), &near(0.45)).unwrap();
    r.wait_idle(5.0).unwrap();
    let asked = seen.lock().unwrap().clone();
    assert_eq!(
        asked, all,
        "the names KukaRobot reads and writes vs VARIABLES"
    );
    // 4. The emulator serves every one of them with its type, and nothing else.
    let mut c = KukaVarProxyClient::new(client_config(emu.local_addr()));
    for v in VARIABLES {
        let text = c.read(v.name).unwrap();
        let parsed = match v.krl_type {
            KrlType::Int => i32::parse_krl(&text).map(|_| ()),
            KrlType::Real => f64::parse_krl(&text).map(|_| ()),
            KrlType::Bool => bool::parse_krl(&text).map(|_| ()),
            KrlType::E6Pos => E6Pos::parse_krl(&text).map(|_| ()),
            KrlType::E6Axis => E6Axis::parse_krl(&text).map(|_| ()),
            KrlType::ModeOp => OperatingMode::parse_krl(&text).map(|_| ()),
        };
        assert!(parsed.is_ok(), "{} = {text}", v.name);
    }
    assert!(matches!(
        c.read("COM_NOT_DECLARED"),
        Err(KvpError::Refused { .. })
    ));
    emu.stop();
}

#[test]
fn client_reconnects_after_the_proxy_restarts_and_gives_up_in_bounded_time() {
    let (emu, _) = emulator();
    let addr = emu.local_addr();
    let mut c = KukaVarProxyClient::new(client_config(addr));
    assert_eq!(c.read("PING").unwrap(), "PONG");
    emu.stop();
    let t0 = Instant::now();
    let down = c.read("PING");
    // Nothing listens on the port now: the connection is refused, and a caller tells that
    // from a timeout or a reset link by its kind, through to the device error.
    assert!(
        matches!(
            down,
            Err(KvpError::Connect {
                kind: std::io::ErrorKind::ConnectionRefused,
                ..
            })
        ),
        "{down:?}"
    );
    let device = DeviceError::from(down.unwrap_err());
    assert_eq!(device.kind(), DeviceErrorKind::Disconnected);
    assert_eq!(
        device.io_kind(),
        Some(std::io::ErrorKind::ConnectionRefused)
    );
    // 4 attempts with 50, 100, 200 ms pauses: about 0.35 s, never the reply timeout.
    assert!(t0.elapsed() < Duration::from_secs(2));
    let commands = Commands::default();
    let config = EmulatorConfig {
        bind: addr.ip().to_string(),
        port: addr.port(),
        ..EmulatorConfig::default()
    };
    let again = KukaVarProxyEmulator::bind(config, Box::new(StandIn::new(commands)))
        .unwrap()
        .spawn()
        .unwrap();
    assert_eq!(c.read("PING").unwrap(), "PONG");
    assert_eq!(c.connection_count(), 2);
    again.stop();
}

/// How the relay loses the first `COM_ACTION` write.
const PASS: u8 = 0;
const DROP_REPLY: u8 = 1;
const DROP_REQUEST: u8 = 2;

/// A loopback relay that, once, loses the first write to `COM_ACTION`: either its reply
/// (the request reaches the emulator, the client sees the link drop before any answer) or
/// the request itself.
fn faulty_relay(upstream: SocketAddr, fault: Arc<AtomicU8>) -> SocketAddr {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap();
    std::thread::spawn(move || {
        // Serves a bounded number of connections; the test process ends the thread.
        for conn in listener.incoming().take(8) {
            let Ok(down) = conn else { return };
            let Ok(up) = TcpStream::connect(upstream) else {
                return;
            };
            let (mut down_r, mut up_w) = (down.try_clone().unwrap(), up.try_clone().unwrap());
            let (mut up_r, mut down_w) = (up, down);
            let mute = Arc::new(AtomicBool::new(false));
            let muted = mute.clone();
            std::thread::spawn(move || {
                let mut chunk = [0u8; 4096];
                while let Ok(n @ 1..) = up_r.read(&mut chunk) {
                    if muted.load(Ordering::SeqCst) || down_w.write_all(&chunk[..n]).is_err() {
                        break;
                    }
                }
                let _ = down_w.shutdown(Shutdown::Both);
            });
            let fault = fault.clone();
            std::thread::spawn(move || {
                let mut buf = Vec::new();
                let mut chunk = [0u8; 4096];
                while let Ok(n @ 1..) = down_r.read(&mut chunk) {
                    buf.extend_from_slice(&chunk[..n]);
                    while let Some((_, frame, len)) = split_frame(&buf) {
                        let trigger = frame.get(4) == Some(&MODE_WRITE)
                            && frame.windows(10).any(|w| w == b"COM_ACTION");
                        let mode = if trigger {
                            fault.swap(PASS, Ordering::SeqCst)
                        } else {
                            PASS
                        };
                        if mode == DROP_REQUEST {
                            let _ = down_r.shutdown(Shutdown::Both);
                            let _ = up_w.shutdown(Shutdown::Both);
                            return;
                        }
                        mute.store(mode == DROP_REPLY, Ordering::SeqCst);
                        if up_w.write_all(frame).is_err() {
                            return;
                        }
                        buf.drain(..len);
                    }
                }
                let _ = up_w.shutdown(Shutdown::Both);
            });
        }
    });
    addr
}

#[test]
fn a_lost_trigger_reply_never_duplicates_or_loses_the_motion() {
    for mode in [DROP_REPLY, DROP_REQUEST] {
        let (emu, commands) = emulator();
        let fault = Arc::new(AtomicU8::new(mode));
        let relay = faulty_relay(emu.local_addr(), fault.clone());
        let mut r = robot(relay);
        let target: Joints = [0.45, -0.05, 0.45, 0.1, 0.4, 0.05];
        r.command(&MotionCommand::PtpJoints(target)).unwrap();
        assert_eq!(fault.load(Ordering::SeqCst), PASS, "the fault was injected");
        let done = r.wait_idle(5.0).unwrap();
        assert_eq!(count(&commands), 1, "mode {mode}");
        for (a, b) in done.joints.iter().zip(&target) {
            assert!((a - b).abs() < 2e-8, "mode {mode}");
        }
        assert_eq!(r.client_mut().connection_count(), 2);
        emu.stop();
    }
}

/// The interpreter of the interop tests: `NAVTWIN_PYTHON`, else the workspace venv.
fn python() -> Option<std::path::PathBuf> {
    if let Some(p) = std::env::var_os("NAVTWIN_PYTHON") {
        return Some(p.into());
    }
    let venv = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python");
    if venv.exists() {
        return Some(venv);
    }
    assert!(
        std::env::var_os("CI").is_none(),
        "no Python for the interop test (set NAVTWIN_PYTHON)"
    );
    eprintln!("skipping: no Python interpreter (set NAVTWIN_PYTHON or create .venv)");
    None
}

/// py-openshowvar as a KRL-aware script uses it: beats, names its tool and base, moves.
const PY_OPENSHOWVAR: &str = r#"
import json, sys, time
from py_openshowvar import openshowvar
port = int(sys.argv[1])
c = openshowvar('127.0.0.1', port)
assert c.can_connect            # leaves an idle extra connection open
other = openshowvar('127.0.0.1', port)
out = {}
out['pos'] = c.read('$POS_ACT', debug=False).decode()
out['axis'] = other.read('$AXIS_ACT', debug=False).decode()
out['ov_write'] = c.write('$OV_PRO', '50', debug=False).decode()
out['ov'] = c.read('$OV_PRO', debug=False).decode()
out['unknown'] = c.read('$NO_SUCH_VAR', debug=False)
out['silent'] = c.write('COM_ACTION', '2', debug=False).decode()
out['silent_status'] = c.read('COM_STATUS', debug=False).decode()
c.write('COM_TOOL_NO', '0', debug=False)
c.write('COM_BASE_NO', '0', debug=False)
c.write('COM_HEARTBEAT', '1', debug=False)
c.write('COM_E6AXIS', '{E6AXIS: A1 30, A2 0, A3 25, A4 5, A5 20, A6 0}', debug=False)
out['trigger'] = c.write('COM_ACTION', '2', debug=False).decode()
out['during'] = c.read('COM_ACTION', debug=False).decode()
for beat in range(2, 500):
    c.write('COM_HEARTBEAT', str(beat), debug=False)
    if c.read('COM_ACTION', debug=False) == b'0':
        break
    time.sleep(0.01)
out['after'] = c.read('COM_ACTION', debug=False).decode()
out['status'] = c.read('COM_STATUS', debug=False).decode()
out['axis_after'] = other.read('$AXIS_ACT', debug=False).decode()
print(json.dumps(out))
"#;

#[test]
fn py_openshowvar_reads_writes_and_moves_the_emulator() {
    let Some(py) = python() else { return };
    let (emu, commands) = emulator();
    let mut child = std::process::Command::new(py)
        .arg("-c")
        .arg(PY_OPENSHOWVAR)
        .arg(emu.local_addr().port().to_string())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(30);
    while child.try_wait().unwrap().is_none() {
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("py-openshowvar did not finish in 30 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "python failed: {stderr}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let text = |k: &str| v[k].as_str().unwrap_or_default().to_string();

    let pos = E6Pos::parse_krl(&text("pos")).unwrap();
    assert!((pos.pose.x - 400.0).abs() < 1e-6);
    let axis = E6Axis::parse_krl(&text("axis")).unwrap();
    assert!((axis.a[2] - 0.5_f64.to_degrees()).abs() < 1e-6);
    assert_eq!((text("ov_write"), text("ov")), ("50".into(), "50".into()));
    assert!(
        v["unknown"].is_null(),
        "an unknown variable must fail: {}",
        v["unknown"]
    );
    // Before any heartbeat the write is taken and the command refused, visibly (status 10).
    assert_eq!(text("silent"), "2");
    assert_eq!(text("silent_status"), "10");
    assert_eq!(text("trigger"), "2");
    assert_eq!(text("during"), "2");
    assert_eq!(text("after"), "0");
    assert_eq!(text("status"), "2");
    let after = E6Axis::parse_krl(&text("axis_after")).unwrap();
    for (a, b) in after.a.iter().zip([30.0, 0.0, 25.0, 5.0, 20.0, 0.0]) {
        assert!((a - b).abs() < 1e-6, "{a} vs {b}");
    }
    assert_eq!(count(&commands), 1);
    emu.stop();
}

#[test]
fn connections_beyond_the_limit_are_closed_at_once() {
    let config = EmulatorConfig {
        port: 0,
        max_clients: 2,
        ..EmulatorConfig::default()
    };
    let commands = Commands::default();
    let emu = KukaVarProxyEmulator::bind(config, Box::new(StandIn::new(commands)))
        .unwrap()
        .spawn()
        .unwrap();
    let addr = emu.local_addr();
    let mut first = KukaVarProxyClient::new(client_config(addr));
    let mut second = KukaVarProxyClient::new(client_config(addr));
    assert_eq!(first.read("PING").unwrap(), "PONG");
    assert_eq!(second.read("PING").unwrap(), "PONG");
    let mut third = TcpStream::connect(addr).unwrap();
    third
        .set_read_timeout(Some(Duration::from_secs(2)))
        .unwrap();
    let mut b = [0u8; 1];
    assert_eq!(third.read(&mut b).unwrap_or(0), 0, "closed by the emulator");
    drop(second);
    let t0 = Instant::now();
    while emu.client_count() > 1 && t0.elapsed() < Duration::from_secs(2) {
        std::thread::sleep(Duration::from_millis(5));
    }
    let mut again = KukaVarProxyClient::new(client_config(addr));
    assert_eq!(
        again.read("PING").unwrap(),
        "PONG",
        "a freed slot is reused"
    );
    emu.stop();
}

/// `EmulatorHandle::stop` returns promptly even with idle connections open.
#[test]
fn stop_closes_idle_connections() {
    let (emu, _) = emulator();
    let idle: Vec<TcpStream> = (0..3)
        .map(|_| TcpStream::connect(emu.local_addr()).unwrap())
        .collect();
    let t0 = Instant::now();
    while emu.client_count() < 3 && t0.elapsed() < Duration::from_secs(2) {
        std::thread::sleep(Duration::from_millis(5));
    }
    assert_eq!(emu.client_count(), 3);
    let t0 = Instant::now();
    emu.stop();
    assert!(t0.elapsed() < Duration::from_secs(1));
    let mut b = [0u8; 1];
    let mut s = &idle[0];
    s.set_read_timeout(Some(Duration::from_secs(1))).unwrap();
    assert_eq!(s.read(&mut b).unwrap_or(0), 0, "closed by the emulator");
    drop(idle);
}

/// The command log has one line per motion command's trigger as it arrived (a non-zero
/// `COM_ACTION`, keyed by its value; refused ones too: the log is of arrivals, not
/// outcomes), none for other writes, reads or a `COM_ACTION` of 0, each stamped between
/// the client's clock before the request and after its reply.
#[test]
fn the_command_log_stamps_each_trigger_as_it_arrives() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("commands.log");
    let (emu, _) = emulator_with(EmulatorConfig {
        port: 0,
        command_log: Some(path.clone()),
        ..EmulatorConfig::default()
    });
    let mut c = ready_client(emu.local_addr());
    let mut windows = Vec::new();
    for (name, value) in [
        (names::COM_ACTION, "7"),
        (names::COM_ACTION, "0"),
        ("$OV_PRO", "50"),
        ("com_action", "2"),
    ] {
        let before = monotonic_ns();
        c.write(name, value).unwrap();
        windows.push((value, before, monotonic_ns()));
        c.read(names::COM_ACTION).unwrap();
    }
    emu.stop();
    let log = read_stamp_log(&path).unwrap();
    let want: Vec<_> = windows
        .iter()
        .filter(|(v, ..)| *v == "7" || *v == "2")
        .collect();
    assert_eq!(log.len(), want.len(), "{log:?}");
    for (line, (value, before, after)) in log.iter().zip(want) {
        assert_eq!(line.key.to_string(), *value);
        assert!(
            (*before..=*after).contains(&line.monotonic_ns),
            "{before} {} {after}",
            line.monotonic_ns
        );
    }
}
