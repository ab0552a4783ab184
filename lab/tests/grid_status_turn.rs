//! The robot grid's Status and Turn (issue 28): the 1728-point grid of
//! `config/live-lab.toml` (flange straight down, A4 = 0° at every point) planned with the
//! model's IK, each target written as KRL text through KukaVarProxy to the emulated
//! `navtwin_server` over the simulated KR6: the program takes the model's S/T at every
//! point and moves to the joints the model checked; a wrong Turn is refused (status 14).

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

use navtwin_core::device::KUKA_ZERO_BAND_RAD;
use navtwin_core::{
    CartesianTarget, DeviceError, DeviceErrorKind, Joints, MotionCommand, Robot, RobotState,
};
use navtwin_devices::kukavarproxy::{
    ClientConfig, E6Pos, EmulatorConfig, EmulatorHandle, KrlValue, KukaRobot, KukaRobotConfig,
    KukaVarProxyEmulator,
};
use navtwin_lab::procedures::robot_grid::GridSettings;
use navtwin_lab::robot_cell::RobotCell;
use navtwin_model::ik::Kr6Ik;
use navtwin_model::kr6::Kr6;
use navtwin_sim::controller::{ControllerConfig, SimRobot, TrajectoryHandle};
use serde::Deserialize;
use std::sync::Arc;

#[derive(Deserialize)]
struct Procedures {
    robot_grid: GridSettings,
}

#[derive(Deserialize)]
struct LiveLab {
    procedures: Procedures,
}

/// `[procedures.robot_grid]` of config/live-lab.toml (12 × 12 × 12 points).
fn live_lab_grid() -> GridSettings {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/live-lab.toml");
    let text = std::fs::read_to_string(path).unwrap();
    toml::from_str::<LiveLab>(&text)
        .unwrap()
        .procedures
        .robot_grid
}

/// A planned grid point: the target with the model's S/T and the joints it checked.
struct Planned {
    target: CartesianTarget,
    joints: Joints,
}

/// The grid in visiting order, each point solved from the previous one's joints (from
/// home), as `calibrate robot --plan` does.
fn plan(kr6: &Kr6, ik: &Kr6Ik, grid: &GridSettings, home: Joints) -> Vec<Planned> {
    let mut q = home;
    grid.grid()
        .poses(0)
        .unwrap()
        .iter()
        .map(|pose| {
            let s = ik
                .choose(kr6, &pose.flange_target(grid.apparatus_length_mm), &q)
                .unwrap();
            q = s.joints;
            Planned {
                target: CartesianTarget {
                    status: Some(s.status),
                    turn: Some(s.turn),
                    ..pose.flange_target(grid.apparatus_length_mm)
                },
                joints: s.joints,
            }
        })
        .collect()
}

/// The simulated KR6 whose motions end at once (the emulator's poll sees them done). Not
/// testkit's `FakeRobot`: the branch the KR6's own IK takes for each command is what
/// these tests compare, so the robot must be the simulated one.
struct Instant(SimRobot);

impl Robot for Instant {
    fn command(&mut self, cmd: &MotionCommand) -> Result<(), DeviceError> {
        self.0.command(cmd)
    }
    fn state(&mut self) -> Result<RobotState, DeviceError> {
        let end = self.0.motion_end_s();
        self.0.advance_to(end);
        self.0.state()
    }
    fn wait_idle(&mut self, timeout_s: f64) -> Result<RobotState, DeviceError> {
        self.0.wait_idle(timeout_s)
    }
    fn stop(&mut self) -> Result<(), DeviceError> {
        self.0.stop()
    }
}

/// The emulated program over the simulated KR6 (no repeatability noise: the branch is what
/// is compared) at `home`, `$POS_ACT`'s Status from the model, and a client to it.
fn emulated(kr6: &Arc<Kr6>, ik: &Arc<Kr6Ik>, home: Joints) -> (EmulatorHandle, KukaRobot) {
    let sim = SimRobot::new(
        Arc::clone(kr6),
        Arc::clone(ik),
        ControllerConfig {
            repeatability_mm: 0.0,
            ..ControllerConfig::default()
        },
        home,
        TrajectoryHandle::at_rest(home),
    )
    .unwrap();
    let speed = sim.speed_scale();
    let (kr6_s, ik_s) = (Arc::clone(kr6), Arc::clone(ik));
    let emu = KukaVarProxyEmulator::bind(
        EmulatorConfig {
            port: 0,
            poll_interval_ms: 1,
            override_percent: 30,
            ..EmulatorConfig::default()
        },
        Box::new(Instant(sim)),
    )
    .unwrap()
    .with_speed_scale(Box::new(move |s| speed.set(s)))
    .with_status_bits(Box::new(move |q| ik_s.status(&kr6_s, q)))
    .spawn()
    .unwrap();
    let robot = KukaRobot::new(KukaRobotConfig {
        client: ClientConfig {
            port: emu.local_addr().port(),
            ..ClientConfig::default()
        },
        poll_interval_ms: 1,
        ..KukaRobotConfig::default()
    });
    (emu, robot)
}

fn pos_act(robot: &mut KukaRobot) -> E6Pos {
    robot.client_mut().read_value("$POS_ACT").unwrap()
}

#[test]
fn the_emulated_program_takes_the_models_status_and_turn_at_every_point_of_the_1728_point_grid() {
    let kr6 = Arc::new(Kr6::load().unwrap());
    let ik = Arc::new(Kr6Ik::new(&kr6).unwrap());
    let home = RobotCell::lab().unwrap().home;
    let grid = live_lab_grid();
    let planned = plan(&kr6, &ik, &grid, home);
    assert_eq!(planned.len(), 1728);
    // The case: flange down puts A4 at 0° at every point (|A4| within the band, so its
    // Turn bit is KUKA's 0° one, not the solver's rounding).
    let on_zero = planned
        .iter()
        .filter(|p| p.joints[3].abs() < KUKA_ZERO_BAND_RAD)
        .count();
    assert_eq!(on_zero, planned.len());
    // The band covers the wire: the target written as KRL text (6 decimals) and read back
    // solves, with its S/T, to the same joints within a tenth of the band.
    let mut worst = 0.0_f64;
    let mut flipped = 0;
    let mut q = home;
    for p in &planned {
        let wire = E6Pos::parse_krl(&E6Pos::from_target(&p.target).unwrap().to_krl().unwrap())
            .unwrap()
            .to_target()
            .unwrap();
        let s = ik.choose(&kr6, &wire, &q).unwrap();
        worst = (0..6).fold(worst, |w, i| w.max((s.joints[i] - p.joints[i]).abs()));
        // What the strict sign (no band) would read: A4's bit on either side of the wire.
        flipped += usize::from((s.joints[3] < 0.0) != (p.joints[3] < 0.0));
        q = s.joints;
    }
    eprintln!(
        "text round trip: worst joint change {worst:.2e} rad; A4's strict sign flipped at {flipped} of {} points",
        planned.len()
    );
    assert!(worst < KUKA_ZERO_BAND_RAD / 10.0, "{worst:e} rad");

    let (emu, mut robot) = emulated(&kr6, &ik, home);
    for (i, p) in planned.iter().enumerate() {
        robot
            .command(&MotionCommand::Ptp(p.target))
            .unwrap_or_else(|e| {
                panic!("point {i} ({:?}/{:?}): {e}", p.target.status, p.target.turn)
            });
        let reached = robot.wait_idle(5.0).unwrap();
        // $AXIS_ACT is KRL text too: 6 decimals of a degree, 1e-8 rad; another branch or
        // a 360° copy would be radians away.
        let off = (0..6).fold(0.0_f64, |w, k| {
            w.max((reached.joints[k] - p.joints[k]).abs())
        });
        assert!(
            off < KUKA_ZERO_BAND_RAD,
            "point {i}: {off:e} rad from the plan"
        );
        let now = pos_act(&mut robot);
        assert_eq!(
            (now.s, now.t),
            (p.target.status, p.target.turn),
            "point {i}"
        );
    }
    emu.stop();
}

#[test]
fn a_target_with_a_wrong_turn_is_refused_with_status_14_and_the_robot_stays() {
    let kr6 = Arc::new(Kr6::load().unwrap());
    let ik = Arc::new(Kr6Ik::new(&kr6).unwrap());
    let home = RobotCell::lab().unwrap().home;
    let planned = plan(&kr6, &ik, &live_lab_grid(), home);
    // A point where A1 is clearly negative: its Turn bit 0 cleared asks for A1 ≥ 0°, which
    // only A1 + 360° gives, outside A1's ±170°: INVERSE finds no solution, nt_check
    // returns 14 and the program does not move (krl/navtwin_server.src).
    let p = planned
        .iter()
        .find(|p| p.joints[0] < -5f64.to_radians())
        .unwrap();
    let (emu, mut robot) = emulated(&kr6, &ik, home);
    let before = robot.state().unwrap().joints;
    let wrong = CartesianTarget {
        turn: p.target.turn.map(|t| t & !1),
        ..p.target
    };
    let err = robot.command(&MotionCommand::Ptp(wrong)).unwrap_err();
    assert!(
        err.kind() == DeviceErrorKind::Refused && err.context().contains("= 14"),
        "{err}"
    );
    // And A4's bit set at A4 = 0° (KUKA's 0° has bit 0): refused too — the emulator is the
    // model's reading of the rule; T1 checklist step 9 checks a real KRC4's.
    let a4 = CartesianTarget {
        turn: p.target.turn.map(|t| t | 8),
        ..p.target
    };
    let err = robot.command(&MotionCommand::Ptp(a4)).unwrap_err();
    assert!(
        err.kind() == DeviceErrorKind::Refused && err.context().contains("= 14"),
        "{err}"
    );
    let after = robot.state().unwrap().joints;
    assert_eq!(before, after);
    // The right one runs.
    robot.command(&MotionCommand::Ptp(p.target)).unwrap();
    robot.wait_idle(5.0).unwrap();
    emu.stop();
}
