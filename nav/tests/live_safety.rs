//! Safety rules of the navigation service on the simulated lab: stale tracking stops the
//! commands within two tracker frames and says so to Slicer; a stop lost with the robot link
//! is retried every step until acknowledged and the interrupted target is not resumed;
//! unreachable targets, an incomplete calibration chain and an unverified tracker
//! calibration are refused; verification files round-trip; the shipped configurations parse.

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

use nalgebra::{Rotation3, Vector3};
use navtwin_core::CalibrationSet;
use navtwin_core::{DeviceError, MotionCommand, Pose, Robot, SlicerMessage, Tracker, TrackerFrame};
use navtwin_core::{Verification, VerificationThresholds};
use navtwin_lab::device_set::{RobotConfig, TrackerConfig};
use navtwin_lab::live::sections::LabSections;
use navtwin_lab::robot_cell::RobotCell;
use navtwin_lab::world::SimLab;
use navtwin_nav::config::LiveConfig;
use navtwin_nav::kinematics::Kr6Reach;
use navtwin_nav::service::{Hold, NavigationService, STATUS_TIME_OUT, StepReport};
use navtwin_nav::session::{load_verification, save_verification, settings};
use navtwin_testkit::{FakeRobot, FakeSlicer};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn sim_config() -> LiveConfig {
    LiveConfig::load(&workspace().join("config/live-sim.toml")).unwrap()
}

/// The service settings of `config/live-sim.toml` without the patient-motion rule, as the
/// thesis' node: the command from the newest frame, no following, no motion hold. These
/// tests time holds, stops and refusals in frames from the first one; the rule's own wait (a
/// target goes once ten frames of the reference are in), its re-targets and its hold are
/// tested by the service's unit tests and end to end (`tests/lab_in_a_box.rs`).
fn thesis_node_settings() -> navtwin_nav::service::ServiceSettings {
    let mut s = settings(&sim_config());
    let m = &mut s.navigation.patient_motion;
    (m.average_frames, m.follow, m.hold) = (1, false, false);
    s
}

/// The simulated lab and its start-up calibration, built once for the whole file.
fn lab() -> &'static (SimLab, CalibrationSet) {
    static LAB: OnceLock<(SimLab, CalibrationSet)> = OnceLock::new();
    LAB.get_or_init(|| {
        let cfg = sim_config();
        let lab = SimLab::new(&LabSections::of(&cfg).unwrap().sim.unwrap()).unwrap();
        let cal = lab.calibrate().unwrap().calibration;
        (lab, cal)
    })
}

/// What the tracker does from a frame on.
#[derive(Clone, Copy, PartialEq)]
enum Fault {
    /// The reference body is not tracked (occluded).
    Occluded,
    /// No frame at all (the tracker times out).
    Silent,
}

/// The sim tracker with a fault between two step indices.
struct FaultyTracker {
    inner: Box<dyn Tracker + Send>,
    step: usize,
    fault: (usize, usize, Fault),
}

impl Tracker for FaultyTracker {
    fn next_frame(&mut self) -> Result<TrackerFrame, DeviceError> {
        let i = self.step;
        self.step += 1;
        let mut f = self.inner.next_frame()?;
        let (from, to, kind) = self.fault;
        if (from..to).contains(&i) {
            match kind {
                Fault::Silent => return Err(DeviceError::timeout("no frame")),
                Fault::Occluded => {
                    for b in f.rigid_bodies.iter_mut().filter(|b| b.name == "Reference") {
                        b.tracking_valid = false;
                    }
                }
            }
        }
        Ok(f)
    }
    fn frame_rate_hz(&self) -> f64 {
        self.inner.frame_rate_hz()
    }
}

/// A Slicer that sends a target at every poll — moved 1 µm along x each time, so that each
/// is a new request (an unchanged target re-sent is not) — and keeps the statuses it gets.
fn streaming(target: Pose) -> FakeSlicer {
    FakeSlicer::new().streaming(move |poll| {
        let step = Pose::from_translation(Vector3::new(1e-3 * poll as f64, 0.0, 0.0));
        vec![SlicerMessage::Transform {
            name: "Target".into(),
            pose: target * step,
        }]
    })
}

fn over_fiducial(i: usize, above_mm: f64) -> Pose {
    let f = navtwin_lab::calibrated_tracker::mockup_fiducials_m()[i];
    Pose::from_parts(
        Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI),
        f.coords + Vector3::new(0.0, 0.0, above_mm),
    )
}

fn service(
    fault: (usize, usize, Fault),
    target: Pose,
    calibration: CalibrationSet,
) -> (NavigationService, FakeSlicer) {
    let (s, slicer, _) = service_with_link(fault, target, calibration);
    (s, slicer)
}

fn service_with_link(
    fault: (usize, usize, Fault),
    target: Pose,
    calibration: CalibrationSet,
) -> (NavigationService, FakeSlicer, FakeRobot) {
    let (lab, _) = lab();
    let tracker = FaultyTracker {
        inner: Box::new(lab.tracker().unwrap()),
        step: 0,
        fault,
    };
    // Idle at home.
    let cell = RobotCell::lab().unwrap();
    let robot = FakeRobot::new().at(cell.home, cell.fk(&cell.home));
    let slicer = streaming(target);
    let s = NavigationService::new(
        Box::new(tracker),
        Box::new(robot.clone()),
        Some(Box::new(slicer.clone())),
        Box::new(Kr6Reach::load().unwrap()),
        calibration,
        thesis_node_settings(),
    )
    .unwrap();
    (s, slicer, robot)
}

fn run(s: &mut NavigationService, steps: usize) -> Vec<StepReport> {
    (0..steps).map(|_| s.step()).collect()
}

#[test]
fn stale_tracking_stops_commands_within_two_frames_and_tells_slicer() {
    let (_, cal) = lab();
    let (from, to) = (20, 40);
    for fault in [Fault::Occluded, Fault::Silent] {
        let (mut s, statuses) = service((from, to, fault), over_fiducial(0, 10.0), *cal);
        let reports = run(&mut s, 60);
        let commanded: Vec<bool> = reports.iter().map(|r| r.command.is_some()).collect();
        // Fresh tracking: a command at every step (the target is streamed every frame).
        assert!(commanded[..from].iter().all(|c| *c), "before the fault");
        let stopped_at = (from..to).find(|i| !commanded[*i]).unwrap();
        eprintln!(
            "fault {}: commands stopped {} frame(s) after the fault began",
            fault as u8,
            stopped_at - from
        );
        assert!(
            stopped_at - from < 2,
            "still commanding {} frames into the fault",
            stopped_at - from
        );
        assert!(
            commanded[stopped_at..to].iter().all(|c| !c),
            "a command during the fault"
        );
        assert!(reports[stopped_at].hold.is_some());
        let st = statuses.statuses();
        assert!(
            st.iter()
                .any(|(code, m)| *code == STATUS_TIME_OUT && m.contains("hold")),
            "no hold STATUS: {st:?}"
        );
        // Tracking back: commands resume, and Slicer hears that navigation is ready.
        assert!(commanded[to + 1..].iter().all(|c| *c), "after the fault");
        assert!(st.iter().any(|(code, m)| *code == 1 && m.contains("ready")));
    }
}

#[test]
fn a_lost_robot_link_stops_commands_and_tells_slicer() {
    let (_, cal) = lab();
    let (mut s, statuses, robot) =
        service_with_link((0, 0, Fault::Occluded), over_fiducial(0, 10.0), *cal);
    assert!(run(&mut s, 5).iter().all(|r| r.command.is_some()));
    robot.cut(DeviceError::disconnected("proxy closed the connection"));
    let lost = run(&mut s, 5);
    assert!(lost.iter().all(|r| r.command.is_none() && r.hold.is_some()));
    let announced = statuses
        .statuses()
        .iter()
        .filter(|(code, m)| *code == 15 && m.contains("on hold: robot link lost"))
        .count();
    assert_eq!(announced, 1, "the hold is announced once");
    robot.restore();
    assert!(run(&mut s, 3).iter().all(|r| r.command.is_some()));
}

#[test]
fn a_hold_stops_a_running_motion() {
    let (lab, cal) = lab();
    let (tracker, robot) = lab.devices().unwrap();
    let tracker = FaultyTracker {
        inner: Box::new(tracker),
        step: 0,
        fault: (15, 1000, Fault::Occluded),
    };
    let slicer = streaming(over_fiducial(35, 10.0));
    let mut s = NavigationService::new(
        Box::new(tracker),
        Box::new(robot.clone()),
        Some(Box::new(slicer)),
        Box::new(Kr6Reach::load().unwrap()),
        *cal,
        thesis_node_settings(),
    )
    .unwrap();
    let reports = run(&mut s, 30);
    assert!(
        reports[0].command.is_some(),
        "the target goes out on the first frame"
    );
    let stopped: Vec<usize> = (0..30).filter(|i| reports[*i].stopped).collect();
    assert_eq!(stopped, [16], "one stop, on entering the hold");
    assert!(
        reports[15].hold.is_none() && reports[14].command.is_none(),
        "moving, not held"
    );
    // The trajectory ends where it was braked: the robot is idle, short of the target.
    let mut r = robot.clone();
    let state = r.state().unwrap();
    assert!(!state.moving);
    let MotionCommand::Ptp(t) = s.commands()[0].command else {
        panic!("not a PTP")
    };
    let short = (state.r_t_f.translation() - t.r_t_f.translation()).norm();
    assert!(short > 1.0, "braked {short:.1} mm before the target");
}

#[test]
fn a_target_outside_the_envelope_and_an_incomplete_chain_are_refused() {
    let (_, cal) = lab();
    // 3 m above the model, tool up: beyond the KR6's reach, and first beyond the envelope's
    // box, the gate before the reach.
    let far = Pose::from_translation(Vector3::new(0.0, 0.0, 3000.0));
    let (mut s, statuses) = service((0, 0, Fault::Occluded), far, *cal);
    let reports = run(&mut s, 5);
    assert!(reports.iter().all(|r| r.command.is_none()));
    assert!(
        reports[4]
            .refused
            .as_deref()
            .unwrap()
            .contains("envelope.box_min_mm / box_max_mm")
    );
    assert!(
        statuses
            .statuses()
            .iter()
            .any(|(_, m)| m.contains("envelope.box_min_mm / box_max_mm"))
    );

    let incomplete = CalibrationSet {
        mi_t_m: None,
        ..*cal
    };
    let (mut s, statuses) = service((0, 0, Fault::Occluded), over_fiducial(0, 10.0), incomplete);
    let reports = run(&mut s, 5);
    assert!(reports.iter().all(|r| r.command.is_none()));
    let why = reports[4].refused.clone().unwrap();
    assert!(why.contains("Mi_T_M"), "{why}");
    assert!(
        statuses
            .statuses()
            .iter()
            .any(|(_, m)| m.contains("Mi_T_M"))
    );
}

#[test]
fn shipped_configurations_parse_and_bad_ones_are_refused() {
    let sim = sim_config();
    assert!(matches!(sim.devices.tracker, TrackerConfig::Sim));
    assert!(matches!(sim.devices.robot, RobotConfig::Sim));
    let lab = LiveConfig::load(&workspace().join("config/live-lab.toml")).unwrap();
    let TrackerConfig::Natnet(n) = &lab.devices.tracker else {
        panic!("lab tracker is not natnet")
    };
    assert_eq!(n.multicast, Some("239.255.42.99".parse().unwrap()));
    let RobotConfig::Kukavarproxy(k) = &lab.devices.robot else {
        panic!("lab robot is not kukavarproxy")
    };
    assert_eq!(k.port, 7000);
    assert!(LabSections::of(&lab).unwrap().sim.is_none());
    let text = std::fs::read_to_string(workspace().join("config/live-sim.toml")).unwrap();
    let base = workspace().join("config");
    for (from, to) in [
        ("fresh_tracking_ms = 10.0", "fresh_tracking_ms = 0.0"),
        ("stop_on_hold = true", "stop_on_hold = true\nspeed = 3"),
        ("[sim]", "[simulation]"),
    ] {
        assert!(
            LiveConfig::parse(&text.replace(from, to), &base).is_err(),
            "{to}"
        );
    }
}

#[test]
fn a_stop_lost_with_the_robot_link_is_retried_every_step_and_the_target_not_resumed() {
    let (lab, cal) = lab();
    let (tracker, robot) = lab.devices().unwrap();
    // The simulated robot behind a link that can be cut, counting the stops asked.
    let flaky = FakeRobot::new().wrapping(Box::new(robot.clone()));
    // A Slicer that sends nothing and keeps the statuses it gets.
    let statuses = FakeSlicer::new();
    let mut s = NavigationService::new(
        Box::new(tracker),
        Box::new(flaky.clone()),
        Some(Box::new(statuses.clone())),
        Box::new(Kr6Reach::load().unwrap()),
        *cal,
        thesis_node_settings(),
    )
    .unwrap();
    let target = over_fiducial(35, 10.0);
    s.set_target(target);
    let first = run(&mut s, 10);
    assert!(first[0].command.is_some(), "the target goes out at once");
    assert!(robot.clone().state().unwrap().moving, "a far move runs");
    // The link drops mid-move for 10 steps: on hold, one stop attempt a step, none passes.
    flaky.cut(DeviceError::disconnected("proxy link cut"));
    let lost = run(&mut s, 10);
    assert!(
        lost.iter()
            .all(|r| matches!(r.hold, Some(Hold::RobotLinkLost(_))) && !r.stopped)
    );
    assert_eq!(flaky.stops(), 10, "one stop attempt per step");
    assert!(s.stop_pending());
    assert!(robot.clone().state().unwrap().moving, "nothing stopped it");
    // The link is back: the first step delivers the stop, then leaves the hold.
    flaky.restore();
    let back = run(&mut s, 20);
    assert!(back[0].stopped && back[0].hold.is_none(), "{:?}", back[0]);
    assert!(back[1..].iter().all(|r| !r.stopped && r.command.is_none()));
    assert_eq!(flaky.stops(), 11);
    assert!(!s.stop_pending());
    // No duplicated motion: one command in all, the robot idle short of the target.
    assert_eq!(s.commands().len(), 1);
    let state = robot.clone().state().unwrap();
    let MotionCommand::Ptp(t) = s.commands()[0].command else {
        panic!("not a PTP")
    };
    assert!(!state.moving);
    assert!((state.r_t_f.translation() - t.r_t_f.translation()).norm() > 1.0);
    let st = statuses.statuses();
    let count = |text: &str| st.iter().filter(|(_, m)| m.contains(text)).count();
    assert_eq!(count("on hold: robot link lost"), 1, "{st:?}");
    assert_eq!(count("stop not acknowledged, retrying"), 1, "{st:?}");
    assert_eq!(count("will not be resumed; send a new Target"), 1, "{st:?}");
}

#[test]
fn an_unverified_or_failed_verification_refuses_every_target() {
    let (_, cal) = lab();
    let band = VerificationThresholds::default();
    for (verification, expect) in [
        (None, "no tracker-calibration verification"),
        // Thesis Table 6.8, try 1: the knocked camera.
        (
            Some(Verification::judge(36, 2.8454, 2.6212, band, 0)),
            "FRE36 2.845 mm (max 1.000 mm) FAILED, TRE 2.621 mm (max 1.000 mm) FAILED",
        ),
        // Passed against a looser band than the service's.
        (
            Some(Verification::judge(
                36,
                0.2,
                1.5,
                VerificationThresholds {
                    fre_max_mm: 2.0,
                    tre_max_mm: 2.0,
                },
                0,
            )),
            "TRE 1.500 mm (max 1.000 mm) FAILED",
        ),
    ] {
        let unverified = CalibrationSet {
            verification,
            ..*cal
        };
        let (mut s, statuses) =
            service((0, 0, Fault::Occluded), over_fiducial(0, 10.0), unverified);
        let reports = run(&mut s, 5);
        assert!(reports.iter().all(|r| r.command.is_none()));
        for r in &reports {
            let why = r.refused.as_deref().unwrap_or_default();
            assert!(
                why.contains("Mi_T_M unverified") && why.contains(expect),
                "{why}"
            );
        }
        assert!(
            statuses
                .statuses()
                .iter()
                .any(|(code, m)| *code == 13 && m.contains(expect))
        );
    }
}

#[test]
fn a_verification_file_round_trips_and_an_inconsistent_one_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("calibration/verification.toml");
    let (_, cal) = lab();
    let v = cal.verification.unwrap();
    save_verification(&path, &v).unwrap();
    assert_eq!(load_verification(&path).unwrap(), v);
    let text = std::fs::read_to_string(&path).unwrap();
    // A failed verdict edited into a pass, a missing field, an unknown key: refused.
    let failed = Verification::judge(36, 2.8454, 2.6212, VerificationThresholds::default(), 0);
    save_verification(&path, &failed).unwrap();
    let failed_text = std::fs::read_to_string(&path).unwrap();
    assert_eq!(load_verification(&path).unwrap(), failed);
    for bad in [
        failed_text.replace("passed = false", "passed = true"),
        text.lines()
            .filter(|l| !l.starts_with("tre_mm"))
            .collect::<Vec<_>>()
            .join("\n"),
        format!("{text}\nmargin = 2\n"),
    ] {
        std::fs::write(&path, &bad).unwrap();
        assert!(load_verification(&path).is_err(), "{bad}");
    }
}
