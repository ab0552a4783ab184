//! The navigation service in process on the simulated lab (config/live-sim.toml).

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

use nalgebra::{Rotation3, Vector3};
use navtwin_core::{MotionCommand, Pose};
use navtwin_lab::device_set::SlicerConfig;
use navtwin_lab::live::sections::LabSections;
use navtwin_lab::live::session::LabSession;
use navtwin_nav::config::LiveConfig;
use navtwin_nav::session::load_verification;
use std::path::{Path, PathBuf};

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// The shipped live-sim configuration, unpaced, no Slicer, calibration files in `dir`.
fn sim_config(dir: &Path) -> LiveConfig {
    let mut cfg = LiveConfig::load(&workspace().join("config/live-sim.toml")).unwrap();
    cfg.devices.slicer = SlicerConfig::None;
    cfg.calibration.environment = dir.join("environment_calib_trans.csv");
    cfg.calibration.reference = dir.join("reference_calib_trans.csv");
    cfg.calibration.stylus = dir.join("stylus_calib_trans.csv");
    cfg.calibration.verification = Some(dir.join("verification.toml"));
    let mut lab = LabSections::of(&cfg).unwrap();
    lab.sim.as_mut().unwrap().pace = false;
    lab.put(&mut cfg).unwrap();
    cfg
}

/// The tool over fiducial `i` of the design, `above_mm` higher, pointing down (−z of M).
fn over_fiducial(i: usize, above_mm: f64) -> Pose {
    let f = navtwin_lab::calibrated_tracker::mockup_fiducials_m()[i];
    Pose::from_parts(
        Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI),
        f.coords + Vector3::new(0.0, 0.0, above_mm),
    )
}

/// The thesis' navigation check (§8): the robot visits the four corner fiducials. Tolerance
/// 1 mm: the errors that add up are the two start-up registrations' TREs near the mock-up
/// (their FREs are ~0.05 mm here; the thesis' are 0.2–0.35 mm), one frame's K_T_Mi noise
/// carried over the ~100 mm from the marker to a corner (0.1–0.4 mm seen), and the robot's
/// 0.03 mm repeatability; 1 mm is below the "few mm" the break-away end-effector is built
/// to absorb, and far below what a wrong frame or a swapped transform would give (tens of mm).
#[test]
fn reaches_the_four_corner_fiducials_within_a_millimetre() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = sim_config(dir.path());
    let mut s = LabSession::open(&cfg, None, None).unwrap();
    let report = s.startup.clone().unwrap();
    eprintln!(
        "start-up: pivot mean {:.3} mm, mock-up FRE {:.3} mm, robot FRE {:.3} mm",
        report.pivot_mean_mm, report.mockup_fre_mm, report.robot_fre_mm
    );
    assert!(dir.path().join("environment_calib_trans.csv").exists());
    // The start-up verification (FRE of the 36 touches, TRE of random halves) passed, was
    // saved, and is what the service runs with.
    let v = s
        .session
        .service
        .calibration()
        .verification
        .expect("a verification");
    eprintln!(
        "start-up verification: FRE{} {:.3} mm, TRE {:.3} mm",
        v.fiducials, v.fre_mm, v.tre_mm
    );
    assert!(v.passed && v.fiducials == 36, "{v:?}");
    assert_eq!(
        load_verification(&dir.path().join("verification.toml")).unwrap(),
        v
    );
    for corner in [0, 5, 30, 35] {
        let target = over_fiducial(corner, 10.0);
        s.session.service.set_target(target);
        // The approach's two legs: PTP to the stand-off, then LIN in.
        let mut sent = 0;
        for _ in 0..1000 {
            let r = s.session.service.step();
            // The state a step reads predates its command: wait for a later idle state.
            if sent == 2 && s.session.service.robot_state().is_some_and(|st| !st.moving) {
                break;
            }
            sent += usize::from(r.command.is_some());
        }
        assert_eq!(sent, 2, "corner {corner}: the approach's legs");
        let r_t_f = s.sim_robot.as_ref().unwrap().lock().physical_r_t_f();
        let lab = s.sim.as_ref().unwrap();
        let err = (lab.tool_w(&r_t_f, 100.0) - lab.target_w(&target)).norm();
        eprintln!("corner {corner}: tip error {err:.3} mm");
        assert!(err < 1.0, "corner {corner}: {err} mm");
    }
    assert!(matches!(
        s.session.service.commands()[0].command,
        MotionCommand::Ptp(_)
    ));
}
