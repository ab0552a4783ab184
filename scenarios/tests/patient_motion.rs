//! The mock-up moves (issue 19, point 5): navigation follows a nudged mock-up to within
//! 1 mm of the moved target, holds for a nudge with the tool near the model and still ends
//! there, and a robot push on the mock-up shows up in the tracker (Mi moves) and in the
//! contact force. The study's figures (tip error against nudge size and
//! timing) are reported by `navtwin run scenarios/patient_motion.toml`, not asserted here.

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

use nalgebra::{Point3, Rotation3, Vector3};
use navtwin_core::{CartesianTarget, MotionCommand, Pose, Robot};
use navtwin_lab::bench::Optics;
use navtwin_lab::calibrated_tracker::{CalibratedTracker, CalibrationState};
use navtwin_lab::measure::MOCKUP_BODY;
use navtwin_lab::params::ErrorParams;
use navtwin_lab::placement::{Mount, w_t_m};
use navtwin_lab::procedures::fiducials::MockupStation;
use navtwin_lab::robot_cell::RobotCell;
use navtwin_model::tools::{FlangeTool, NavigationTip};
use navtwin_scenarios::{RunOptions, Size, run_scenario};
use navtwin_sim::controller::ControllerConfig;
use navtwin_sim::mockup::Mockup;
use navtwin_sim::physics::{Physics, PhysicsConfig};
use navtwin_sim::world::{World, WorldConfig};
use std::path::Path;

fn scenarios_dir() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The shipped scenario with its nudges forced into `phase` and `nudge_mm`, at CI size.
fn run_with(phase: [f64; 2], nudge_mm: [f64; 2]) -> navtwin_scenarios::RunReport {
    let text = std::fs::read_to_string(scenarios_dir().join("patient_motion.toml")).unwrap();
    let mut table: toml::Table = text.parse().unwrap();
    let params = scenarios_dir().join("params.toml");
    table.insert("params_file".into(), params.display().to_string().into());
    let study = table["study"].as_table().cloned().unwrap();
    let mut study = study;
    study.insert("phase".into(), toml::Value::try_from(phase).unwrap());
    study.insert("nudge_mm".into(), toml::Value::try_from(nudge_mm).unwrap());
    study.insert("nudges_ci".into(), 1.into());
    table.insert("study".into(), study.into());
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("patient_motion.toml");
    std::fs::write(&file, toml::to_string(&table).unwrap()).unwrap();
    run_scenario(
        &file,
        &RunOptions {
            out: Some(dir.path().join("out")),
            size: Size::Ci,
            ..RunOptions::default()
        },
    )
    .unwrap()
}

#[test]
fn a_nudge_during_the_approach_ends_within_1_mm_of_the_moved_target() {
    // 8 mm nudges halfway through each corner's approach.
    let r = run_with([0.4, 0.6], [8.0, 8.0]);
    let m = |k: &str| r.trials.value(0, k).unwrap_or_else(|| panic!("no {k}"));
    // The target really moved (Coulomb sizing within 10 %, the study reports the slide) …
    let moved = m("patient_motion_target_moved_mean_mm");
    assert!((7.2..8.8).contains(&moved), "{moved} mm");
    // … the first command would have left the point that far off …
    assert!(m("patient_motion_unfollowed_error_max_mm") > 6.0);
    // … and following ends within 1 mm of the moved target at every corner: the
    // navigation budget (thesis §8's corners 0.69 mm worst without motion, the dead band
    // 0.2 mm and the command's averaging lag stay under it).
    let worst = m("patient_motion_tip_error_max_mm");
    assert!(worst < 1.0, "{worst} mm");
    // Unmoved, the same chain lands within its own static error, below the followed one
    // plus the dead band.
    assert!(m("patient_motion_static_tip_error_max_mm") < worst + 0.2);
}

#[test]
fn the_shipped_scenario_runs_at_ci_size_and_reports_the_holds() {
    let dir = tempfile::tempdir().unwrap();
    let r = run_scenario(
        &scenarios_dir().join("patient_motion.toml"),
        &RunOptions {
            out: Some(dir.path().to_owned()),
            size: Size::Ci,
            ..RunOptions::default()
        },
    )
    .unwrap();
    assert!(
        r.trials
            .value(0, "patient_motion_tip_error_max_mm")
            .is_some()
    );
    let report = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
    assert!(report.contains("navigation held in"), "{report}");
    // Unnudged approaches never hold: the window's speed noise (~1 mm/s) is far below 20.
    assert_eq!(r.trials.value(0, "patient_motion_static_holds"), Some(0.0));
    let table = std::fs::read_to_string(dir.path().join("trial0/patient_motion.csv")).unwrap();
    // Four corners, one approach without a nudge and one with, each.
    assert_eq!(table.lines().count(), 1 + 4 * 2);
}

#[test]
fn a_nudge_with_the_tool_at_the_target_holds_and_the_target_is_reached_again() {
    // Nudges after arrival (phase 1.2–1.4): the tool stands 10 mm above its fiducial,
    // within the 30 mm hold distance, and a 4–6 mm Coulomb slide starts at ~150 mm/s.
    let r = run_with([1.2, 1.4], [4.0, 6.0]);
    let m = |k: &str| r.trials.value(0, k).unwrap_or_else(|| panic!("no {k}"));
    assert_eq!(m("patient_motion_held_fraction"), 1.0, "every nudge held");
    // The hold lasts the slide (~0.1 s) plus the 0.3 s of calm, and not much more.
    let (mean, max) = (
        m("patient_motion_held_mean_s"),
        m("patient_motion_held_max_s"),
    );
    assert!(
        mean >= 0.3 && max < 1.0,
        "held {mean} s on average, {max} s at most"
    );
    // Sent again after the hold, the target is reached within the navigation budget.
    let worst = m("patient_motion_tip_error_max_mm");
    assert!(worst < 1.0, "{worst} mm");
}

/// The lab's parameters with a perfect tracker calibration (K = W), the mobile mock-up
/// placed (seed 5) and the nominal robot cell.
fn perfect_lab() -> (CalibratedTracker, MockupStation, RobotCell) {
    let params =
        ErrorParams::load(&scenarios_dir().join("params.toml"), &toml::Table::new()).unwrap();
    let tracker = CalibratedTracker::new(&params, CalibrationState::Perfect, 5).unwrap();
    let station =
        MockupStation::place(Optics::Sim(&tracker), Mockup::cnc(5), Mount::Mobile, 5).unwrap();
    (tracker, station, RobotCell::lab().unwrap())
}

#[test]
fn a_robot_push_on_the_mockup_shows_in_the_tracker_and_in_the_contact_force() {
    // A perfect tracker calibration: K = W, so Mi's motion in K is its motion in W.
    let (tracker, station, cell) = perfect_lab();
    let world = World::new(
        WorldConfig {
            w_t_r: cell.w_t_r,
            w_t_m: w_t_m(Mount::Mobile),
            tool: FlangeTool::Navigation(NavigationTip::default()),
        },
        station.mockup.clone(),
        cell.home,
    )
    .unwrap();
    let ctl = ControllerConfig {
        repeatability_mm: 0.0,
        lin_speed_mm_s: 10.0,
        ..ControllerConfig::default()
    };
    let mut robot = world.physical_robot(ctl, cell.home).unwrap();
    let mut physics = Physics::new(&world, &robot, PhysicsConfig::default()).unwrap();
    let mut tr = tracker.tracker(world.scene(), 9).unwrap();
    tr.define_rigid_body(station.reference.clone().unwrap())
        .unwrap();
    let mut mi = |physics: &mut Physics, robot: &mut navtwin_sim::controller::SimRobot| {
        // The mean of 20 frames (per-frame noise ~0.05 mm at Mi's centre).
        let mut sum = Vector3::zeros();
        for _ in 0..20 {
            let t = tr.next_exposure_s();
            physics.drive(robot, t).unwrap();
            let f = tr.frame().unwrap();
            let b = f.body(MOCKUP_BODY).filter(|b| b.tracking_valid).unwrap();
            sum += b.pose.translation();
        }
        sum / 20.0
    };
    let w_t_m0 = world.state().w_t_m;
    let down = Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI);
    let tip_at = |m: Point3<f64>| CartesianTarget {
        r_t_f: cell.w_t_r.inverse()
            * Pose::from_parts(down, (w_t_m0 * m).coords + Vector3::new(0.0, 0.0, 100.0)),
        status: None,
        turn: None,
    };
    // Beside tower (1, 1), 5 mm below its top; then 15 mm along M's x: 5 mm into it.
    robot
        .command(&MotionCommand::Ptp(tip_at(Point3::new(-10.0, 5.0, 14.0))))
        .unwrap();
    let before = mi(&mut physics, &mut robot);
    let t = robot.motion_end_s();
    physics.drive(&mut robot, t).unwrap();
    assert!(physics.events().is_empty(), "{:?}", physics.events());
    let at_rest = mi(&mut physics, &mut robot);
    assert!((at_rest - before).norm() < 0.1);
    robot
        .command(&MotionCommand::Lin(tip_at(Point3::new(5.0, 5.0, 14.0))))
        .unwrap();
    let t = robot.motion_end_s() + 0.3;
    physics.drive(&mut robot, t).unwrap();
    let after = mi(&mut physics, &mut robot);
    let truth = (physics.w_t_m() * station.mockup.nominal.m_t_mi).translation()
        - (w_t_m0 * station.mockup.nominal.m_t_mi).translation();
    let seen = after - at_rest;
    // The push moved the block ~4-5 mm; the tracker sees Mi move as rapier moved it
    // (within 0.2 mm: the 20-frame means and the labelling's noise).
    assert!(truth.norm() > 2.0, "{truth:?}");
    assert!(
        (seen - truth).norm() < 0.2,
        "seen {seen:?}, truth {truth:?}"
    );
    // The contact force: at least the friction it overcame, below the 30 N breakaway.
    let peak = physics.peak_force_n();
    let friction = 0.35 * physics.mockup_mass_kg() * 9.81;
    assert!(peak > 0.8 * friction && peak < 30.0, "{peak} N");
    assert!(physics.events().iter().all(|e| !e.stopped));
    assert!(!world.state().tool_broken);
}

/// Collects the broken-off end-effector's poses an approach reports.
#[derive(Default)]
struct BrokenOffSeen(std::sync::Mutex<Vec<Pose>>);

impl navtwin_lab::observe::Observer for BrokenOffSeen {
    fn tool_pose(&self, which: navtwin_lab::observe::ToolPose, world_t_tool: &Pose) {
        if which == navtwin_lab::observe::ToolPose::BrokenOff {
            self.0.lock().unwrap().push(*world_t_tool);
        }
    }
}

#[test]
fn a_target_inside_the_mockup_stops_the_robot_and_reports_the_broken_off_end_effector() {
    use navtwin_lab::patient_motion::{Chain, FollowSettings, NudgeSpec, approach};
    // A perfect tracker (K = W) and the true chain: the tool goes where it is sent.
    let (tracker, station, cell) = perfect_lab();
    let chain = Chain {
        k_t_r: cell.w_t_r,
        mi_t_m: station.mockup.nominal.m_t_mi.inverse(),
    };
    // 5 mm below the top of corner fiducial (1, 1): the tool presses into its tower.
    let f = station.mockup.nominal.fiducials[0];
    let down = Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI);
    let into = Pose::from_parts(down, f.coords - Vector3::new(0.0, 0.0, 5.0));
    let still = NudgeSpec {
        phase: 0.0,
        distance_mm: 0.0,
        direction_rad: 0.0,
    };
    let seen = std::sync::Arc::new(BrokenOffSeen::default());
    navtwin_lab::observe::set_thread_observer(Some(seen.clone()));
    let r = approach(
        &tracker,
        &station,
        &cell,
        &chain,
        &into,
        &still,
        &FollowSettings::default(),
        3,
    )
    .unwrap();
    navtwin_lab::observe::set_thread_observer(None);
    // The KRC4's collision stop ended the approach short of the point inside the tower.
    assert!(r.collided, "{r:?}");
    assert!(r.tip_error_mm > 1.0, "{r:?}");
    // The end-effector broke off (> 30 N) and is reported, a free body, every frame of the
    // second after the stop (the Rerun recording's `world/navigation/broken_off`). How it
    // falls is sim::physics' own test (a slow press: it stays, topples, comes to rest on
    // the mock-up); after this fast PTP rapier ejects it from the tower it has entered, and
    // it falls without coming to rest (docs/lab.md: a known defect, left).
    let poses = seen.0.lock().unwrap();
    assert!(poses.len() >= 90, "{} poses", poses.len());
}
