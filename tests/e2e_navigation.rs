//! The whole lab in one test (issue 9): wand-calibrate the cameras; calibrate the pointer
//! (spin on A6, pivot by hand); verify the tracker calibration on the mock-up; compensate
//! the apparatus length and register the robot to the tracker; plan the four corner
//! fiducials as targets in the model frame M; navigate, twice: in process on the simulated
//! devices, and over the wire (Motive and KukaVarProxy emulators on 127.0.0.1, the
//! navigation service between them through NatNet, KukaVarProxy and OpenIGTLink, a scripted
//! Slicer peer sending the targets). The tip must reach every target and the runs agree.
//!
//! Sizes are the scenarios' CI sizes (pointer: 2 trials of 150 frames; verification: one
//! try, 36 fiducials at the CI frame count; apparatus length: a 4×4×4 grid, 0.1 mm sweep
//! step; robot registration: live-sim's 3×3×3 grid, 20 frames a point), not the thesis'.

// Test code: its helpers outside #[test] unwrap and print too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stderr)]

mod e2e_support;

use e2e_support::*;
use nalgebra::Point3;
use nalgebra::Rotation3;
use navtwin_core::CalibrationSet;
use navtwin_core::{Pose, SlicerLink};
use navtwin_devices::openigtlink::{IgtlSlicerLink, names};
use navtwin_lab::calibrated_tracker::{CalibratedTracker, CalibrationState};
use navtwin_lab::world::SimLab;
use navtwin_nav::config::LiveConfig;
use navtwin_scenarios::studies::apparatus_length::ApparatusLength;
use navtwin_scenarios::{Context, Scenario, Size};
use navtwin_testkit::ports::{port_of, udp_socket};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The verification's verdict threshold on FRE₃₆ and TRE₁₈ (mm). The thesis' intact
/// calibration gives FRE₃₆ 0.20–0.24 mm and TRE₁₈ 0.20–0.30 mm (Tables 6.6–6.7), its
/// broken one FRE₃₆ 2.18–2.85 mm (Table 6.8): 1 mm separates the two by a factor of three
/// or more on either side.
pub const VERIFICATION_LIMIT_MM: f64 = 1.0;

/// Target standoff above each corner fiducial along M's z (mm): the breakable tip stops
/// short of the tower top, as the thesis' visits did not press on the model.
const STANDOFF_MM: f64 = 10.0;

fn scenario(name: &str) -> Scenario {
    navtwin_scenarios::scenario::load(&workspace().join("scenarios").join(name)).unwrap()
}

/// What the calibration steps produced.
struct Calibrated {
    cfg: LiveConfig,
    lab: SimLab,
    calibration: CalibrationSet,
}

/// Every calibration step of the lab, with the scenarios' procedures, on one seed: the
/// studies' own labs are the same wanded lab as the navigation's (checked).
fn calibrate_lab(dir: &std::path::Path) -> Calibrated {
    let mut cfg = sim_config(dir);
    let seed = sim_of(&cfg).seed;

    // 1. Wanding (inside SimLab::new / Lab::new).
    let first = lab(&cfg);
    let wand = first.tracker.calibration.as_ref().expect("wanded");
    eprintln!(
        "wand: reprojection RMS {:.3} px after {} iterations",
        wand.reprojection_rms_px, wand.iterations
    );
    assert!(
        wand.reprojection_rms_px < 1.0,
        "wand calibration did not converge"
    );
    let same = CalibratedTracker::new(&first.params, CalibrationState::Wand, seed).unwrap();
    assert_eq!(
        same.k_t_w, first.tracker.k_t_w,
        "the studies' lab must be the navigation's lab"
    );

    // 2. Pointer: spin by hand and on A6, pivot by hand.
    let s = scenario("pointer_calibration.toml");
    let ctx = Context {
        scenario: &s,
        seed,
        size: Size::Ci,
    };
    let pointer = s.file.study.run(&ctx).unwrap();
    let get = |k: &str| pointer.get(k).unwrap_or_else(|| panic!("{k} missing"));
    eprintln!(
        "pointer: spin residual on A6 {:.5}, by hand {:.5}; pivot mean distance {:.4} mm, tip length off {:.4} mm",
        get("spin_rms_robot_mm"),
        get("spin_rms_hand_mm"),
        get("pivot_rms_mm"),
        get("pivot_tip_length_error_mm")
    );
    // A pivot residual or tip-length error of a few tenths of a millimetre would alone use
    // up the navigation's sub-millimetre budget.
    assert!(get("pivot_rms_mm") < 0.3 && get("pivot_tip_length_error_mm") < 0.3);
    assert!(get("spin_rms_robot_mm").is_finite() && get("spin_rms_hand_mm").is_finite());

    // 3. Verification on the fixed mock-up: must pass.
    let s = scenario("fixed_mockup.toml");
    let ctx = Context {
        scenario: &s,
        seed,
        size: Size::Ci,
    };
    let v = s.file.study.run(&ctx).unwrap();
    let (fre, tre) = (
        v.get("fixed_fre36_mm").unwrap(),
        v.get("fixed_tre18_mm").unwrap(),
    );
    eprintln!("verification: FRE36 {fre:.3} mm, TRE18 {tre:.3} mm");
    assert!(
        fre < VERIFICATION_LIMIT_MM && tre < VERIFICATION_LIMIT_MM,
        "verification failed"
    );

    // 4. Apparatus-length compensation (§7.1) on the navigation's lab.
    let s = scenario("apparatus_length.toml");
    let ctx = Context {
        scenario: &s,
        seed,
        size: Size::Ci,
    };
    let Some(study) = s.file.study.downcast_ref::<ApparatusLength>() else {
        panic!("not an apparatus study")
    };
    let (_, length) = study.calibrate(&ctx, &first.tracker).unwrap();
    let truth = first.params.robot.apparatus_true_mm;
    eprintln!("apparatus: effective length {length:.3} mm (true {truth} mm)");
    // The sweep's fit sits within a few hundredths of the truth at CI size; 0.3 mm of rod
    // error costs at most ~0.3 mm of K_T_R translation.
    assert!((length - truth).abs() < 0.3, "apparatus length {length} mm");

    // 5. Robot ↔ tracker registration with the compensated length, mock-up registration
    //    with the pivoted pointer (live's start-up procedure).
    let mut sections = navtwin_lab::live::sections::LabSections::of(&cfg).unwrap();
    sections.sim.as_mut().unwrap().apparatus_length_mm = length;
    sections.put(&mut cfg).unwrap();
    let lab = lab(&cfg);
    let report = lab.calibrate().unwrap();
    eprintln!(
        "start-up: pivot mean {:.3} mm, mock-up FRE {:.3} mm, robot FRE {:.3} mm",
        report.pivot_mean_mm, report.mockup_fre_mm, report.robot_fre_mm
    );
    assert!(
        report.mockup_fre_mm < VERIFICATION_LIMIT_MM && report.robot_fre_mm < VERIFICATION_LIMIT_MM
    );
    Calibrated {
        cfg,
        lab,
        calibration: report.calibration,
    }
}

/// In process: the lab's tracker drives the robot's clock; targets set directly.
fn navigate_in_process(c: &Calibrated, targets: &[Pose]) -> Vec<Point3<f64>> {
    let probe = Probe::clocked(&c.lab);
    let tracker = ClockedTracker {
        tracker: c.lab.tracker().unwrap(),
        probe: probe.clone(),
    };
    let mut s = service(
        &c.cfg,
        Box::new(tracker),
        Box::new(probe.clone()),
        None,
        c.calibration,
    );
    targets
        .iter()
        .enumerate()
        .map(|(k, t)| {
            s.set_target(*t);
            assert!(
                run_until_settled(&mut s, &probe, Duration::from_secs(60)),
                "target {k} not reached"
            );
            tip_w(&c.lab, &probe, c.cfg.navigation.tool_length_mm)
        })
        .collect()
}

/// Over the wire: Motive emulator → NatNet → service → KukaVarProxy → emulator; the
/// service serves OpenIGTLink, a scripted Slicer peer connects and sends the targets.
fn navigate_over_the_wire(c: &Calibrated, targets: &[Pose]) -> (Vec<Point3<f64>>, usize) {
    let data = udp_socket().unwrap();
    let motive = motive(&c.lab, port_of(&data).unwrap());
    let probe = Probe::wall(&c.lab);
    let proxy = kvp_emulator(&probe);
    let tracker = natnet(
        motive.command_address().port(),
        data,
        Duration::from_millis(500),
    );
    let robot = kuka(proxy.local_addr().port());
    let server = IgtlSlicerLink::serve("127.0.0.1:0".parse().unwrap()).unwrap();
    let addr = server.local_addr().unwrap();
    let mut s = service(
        &c.cfg,
        Box::new(tracker),
        Box::new(robot),
        Some(Box::new(server)),
        c.calibration,
    );
    let mut slicer = IgtlSlicerLink::connect(addr, Duration::from_secs(2)).unwrap();
    // The server accepts in the background: step until the service streams to the peer.
    let mut streamed = 0;
    for _ in 0..500 {
        s.step();
        streamed += slicer.poll().unwrap().len();
        if streamed > 0 {
            break;
        }
    }
    assert!(
        streamed > 0,
        "the Slicer peer never received the service's stream"
    );
    let tips = targets
        .iter()
        .enumerate()
        .map(|(k, t)| {
            let sent = probe.commands().len();
            slicer.send_transform(names::TARGET, t).unwrap();
            // The Target crosses a socket and the server's reader: the service is settled
            // until it has taken it, so wait for the robot's first command of this target.
            let end = Instant::now() + Duration::from_secs(30);
            while probe.commands().len() == sent && Instant::now() < end {
                s.step();
            }
            assert!(
                probe.commands().len() > sent,
                "target {k} never commanded over the wire"
            );
            assert!(
                run_until_settled(&mut s, &probe, Duration::from_secs(30)),
                "target {k} not reached over the wire"
            );
            let _ = slicer.poll();
            tip_w(&c.lab, &probe, c.cfg.navigation.tool_length_mm)
        })
        .collect();
    let frames = motive.stop();
    proxy.stop();
    (tips, frames as usize)
}

/// RMS (3-D) of the target's position in K as single frames of the reference body give it:
/// the command's frame-to-frame jitter (300 frames of the lab's tracker).
fn reference_jitter_mm(lab: &SimLab, target: &Pose) -> f64 {
    use navtwin_core::Tracker;
    let mut tracker = lab.tracker().unwrap();
    let p = Point3::from(target.translation());
    let points: Vec<Point3<f64>> = (0..300)
        .filter_map(|_| {
            let f = tracker.next_frame().ok()?;
            let mi = f.body(&navtwin_nav::config::NavigationConfig::default().reference_body)?;
            mi.tracking_valid.then(|| mi.pose.transform_point(&p))
        })
        .collect();
    assert!(
        points.len() > 250,
        "reference body lost in the jitter probe"
    );
    let mean = points
        .iter()
        .fold(nalgebra::Vector3::zeros(), |a, q| a + q.coords)
        / points.len() as f64;
    (points
        .iter()
        .map(|q| (q.coords - mean).norm_squared())
        .sum::<f64>()
        / points.len() as f64)
        .sqrt()
}

#[test]
fn whole_lab_navigates_to_the_corner_fiducials_in_process_and_over_the_wire() {
    let dir = tempfile::tempdir().unwrap();
    let c = calibrate_lab(dir.path());
    let targets: Vec<Pose> = CORNERS
        .iter()
        .map(|&i| over_fiducial(i, STANDOFF_MM))
        .collect();
    let truth: Vec<Point3<f64>> = targets.iter().map(|t| c.lab.target_w(t)).collect();

    let local = navigate_in_process(&c, &targets);
    let (wire, frames) = navigate_over_the_wire(&c, &targets);
    eprintln!("over the wire: {frames} NatNet frames streamed");

    // The tip's error budget: the calibration chain's error at the mock-up (the tracker's
    // residual-lens error at the target, ~0.3 mm, enters K_T_R and Mi_T_M alike; the two
    // registrations' FREs are 0.25 and 0.5 mm here, 0.2–0.35 mm in the thesis), the
    // single-frame jitter of K_T_Mi at the target (≤ 0.2 mm RMS) and the 0.03 mm
    // repeatability: this seed's corners come to 0.34–0.89 mm. The bound is the sub-
    // millimetre the breakable end-effector is designed around, not a fitted margin.
    let limit_mm = 1.0;
    for (k, corner) in CORNERS.iter().enumerate() {
        let (e_local, e_wire) = ((local[k] - truth[k]).norm(), (wire[k] - truth[k]).norm());
        let apart = (local[k] - wire[k]).norm();
        eprintln!(
            "corner {corner}: tip error in process {e_local:.3} mm, over the wire {e_wire:.3} mm, runs {apart:.3} mm apart"
        );
        assert!(e_local < limit_mm && e_wire < limit_mm, "corner {corner}");
        // Same calibration in both runs: they differ by which single frame of the reference
        // marker Mi set the command (the service takes K_T_Mi from the step's frame,
        // unfiltered), by the runs' independent repeatability draws (σ 0.03 mm per axis) and
        // by the E6POS text precision. Bound: 3 × the RMS of the difference of two such
        // independent draws, with the frame jitter measured on this tracker.
        let jitter = reference_jitter_mm(&c.lab, &targets[k]);
        let bound = 3.0 * (2.0 * jitter * jitter + 2.0 * 3.0 * 0.03f64.powi(2)).sqrt();
        eprintln!(
            "corner {corner}: single-frame jitter of the target in K {jitter:.3} mm RMS, agreement bound {bound:.3} mm"
        );
        assert!(
            apart < bound,
            "corner {corner}: runs {apart} mm apart (bound {bound} mm)"
        );
    }
}

/// The reference body as the tracker sees it after the mock-up slid by `d(t)` along M: its
/// pose moved by `Mi_T_M · T(d) · M_T_Mi`. The slide starts at the first frame after the
/// handle is set, so the test starts it once the robot stands at its target.
struct SlidingReference<T> {
    tracker: T,
    body: String,
    mi_t_m: Pose,
    velocity_m: nalgebra::Vector3<f64>,
    duration_s: f64,
    start: Arc<Mutex<Option<Option<f64>>>>,
}

impl<T: navtwin_core::Tracker> navtwin_core::Tracker for SlidingReference<T> {
    fn next_frame(&mut self) -> Result<navtwin_core::TrackerFrame, navtwin_core::DeviceError> {
        let mut f = self.tracker.next_frame()?;
        let mut start = self.start.lock().unwrap();
        if let Some(t0) = start.as_mut() {
            let t0 = *t0.get_or_insert(f.timestamp_s);
            let d = self.velocity_m * (f.timestamp_s - t0).clamp(0.0, self.duration_s);
            let moved = self.mi_t_m * Pose::from_translation(d) * self.mi_t_m.inverse();
            for b in f.rigid_bodies.iter_mut().filter(|b| b.name == self.body) {
                b.pose = b.pose * moved;
            }
        }
        Ok(f)
    }
    fn frame_rate_hz(&self) -> f64 {
        self.tracker.frame_rate_hz()
    }
}

/// The still mock-up: five minutes at 100 Hz at each target, the approach done, and no
/// command sent (the re-target threshold is a test on the window's mean: its standard error
/// grows with the target's lever from the reference, and the fixed 0.2 mm band re-targeted
/// a still mock-up up to 91 times in 10 s at 400 mm). Then a 10 mm/s slide along M's x for
/// 0.4 s (4 mm, inside the 5 mm follow bound) at a corner: followed, the tool ending where
/// the slid target is to within the dead band.
#[test]
fn a_still_mockup_is_not_retargeted_in_five_minutes_and_a_slide_is_followed() {
    let dir = tempfile::tempdir().unwrap();
    let c = calibrate_lab(dir.path());
    let down = Rotation3::from_axis_angle(&nalgebra::Vector3::y_axis(), std::f64::consts::PI);
    // The four corners 10 mm above their towers, and the envelope box's top corners (the
    // default box in M: x, y −100–200 mm, z −50–130 mm) 10 mm inside it.
    let mut targets: Vec<Pose> = CORNERS.iter().map(|&i| over_fiducial(i, 10.0)).collect();
    for (x, y) in [
        (-90.0, -90.0),
        (190.0, -90.0),
        (-90.0, 190.0),
        (190.0, 190.0),
    ] {
        targets.push(Pose::from_parts(down, nalgebra::Vector3::new(x, y, 120.0)));
    }
    let mi_t_m = c.calibration.mi_t_m.unwrap();
    let start = Arc::new(Mutex::new(None));
    let probe = Probe::clocked(&c.lab);
    let tracker = ClockedTracker {
        tracker: SlidingReference {
            tracker: c.lab.tracker().unwrap(),
            body: c.cfg.navigation.reference_body.clone(),
            mi_t_m,
            velocity_m: nalgebra::Vector3::new(10.0, 0.0, 0.0),
            duration_s: 0.4,
            start: start.clone(),
        },
        probe: probe.clone(),
    };
    let mut s = service(
        &c.cfg,
        Box::new(tracker),
        Box::new(probe.clone()),
        None,
        c.calibration,
    );
    let five_minutes = 5 * 60 * 100;
    for (k, t) in targets.iter().enumerate() {
        s.set_target(*t);
        assert!(
            run_until_settled(&mut s, &probe, Duration::from_secs(60)),
            "target {k} not reached"
        );
        let sent = s.commands().len();
        let mut said = Vec::new();
        for _ in 0..five_minutes {
            said.extend(s.step().statuses);
        }
        let retargets = s.commands().len() - sent;
        eprintln!(
            "target {k} at {:?} mm: {retargets} re-targets in 5 min",
            t.translation()
        );
        assert_eq!(retargets, 0, "target {k}: {said:?}");
    }

    // The slide, at corner 0.
    s.set_target(targets[0]);
    assert!(run_until_settled(&mut s, &probe, Duration::from_secs(60)));
    let tool = c.cfg.navigation.tool_length_mm;
    let before = tip_w(&c.lab, &probe, tool);
    let sent = s.commands().len();
    *start.lock().unwrap() = Some(None);
    for _ in 0..200 {
        s.step();
    }
    assert!(run_until_settled(&mut s, &probe, Duration::from_secs(60)));
    let moved = tip_w(&c.lab, &probe, tool) - before;
    let slide_w = c.lab.w_t_m().rotation_matrix() * nalgebra::Vector3::new(4.0, 0.0, 0.0);
    let off = (moved - slide_w).norm();
    eprintln!(
        "slide: {} re-targets, tool moved {:.3} mm, {off:.3} mm from the slid target",
        s.commands().len() - sent,
        moved.norm()
    );
    assert!(s.commands().len() > sent, "the slide was not followed");
    // Settled: the last command is within the dead band of the window's command, whose floor
    // is 0.2 mm and whose noise part at a corner is < 0.1 mm; plus the KR6's ±0.03 mm.
    assert!(off < 0.5, "tool {off} mm from the slid target");
}
