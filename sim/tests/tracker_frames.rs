//! Frames of the simulated tracker: triangulation accuracy, labelling, determinism, timing.

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

mod tracker_common;

use nalgebra::{Point3, UnitQuaternion};
use navtwin_core::Pose;
use navtwin_core::seeded::SeededRng;
use navtwin_sim::camera::SensorParams;
use navtwin_sim::centroiding::PixelParams;
use navtwin_sim::lens_residual::LensResidualParams;
use navtwin_sim::rig::Rig;
use navtwin_sim::rigid_body::RigidBodyDef;
use navtwin_sim::scene::{Sphere, SphereScene, StaticScene};
use navtwin_sim::tracker::{SimTracker, TrackerParams};
use rand::SeedableRng;
use tracker_common::{RADIUS_MM, TwoMarkers};

fn spheres(points: &[Point3<f64>]) -> StaticScene {
    StaticScene {
        spheres: points
            .iter()
            .map(|&center| Sphere {
                center,
                radius_mm: RADIUS_MM,
            })
            .collect(),
    }
}

/// RMS 3-D error (mm) of single spheres over `frames` frames, imaged by `truth` and
/// reconstructed with `calibrated` posed in the same frame (K = W): only imaging errors and
/// what the calibration does not know of its lenses remain.
fn triangulation_rms(
    truth: &Rig,
    calibrated: &Rig,
    noise_px: f64,
    pixels: bool,
    frames: usize,
) -> f64 {
    let pts = [
        Point3::new(0.0, 0.0, 0.0),
        Point3::new(-100.0, 60.0, 80.0),
        Point3::new(90.0, -70.0, -60.0),
    ];
    let params = TrackerParams {
        sensor: SensorParams {
            centroid_noise_px: noise_px,
            pixels: PixelParams {
                enabled: pixels,
                ..PixelParams::default()
            },
            ..SensorParams::default()
        },
        ..TrackerParams::default()
    };
    let mut tracker = SimTracker::new(spheres(&pts), truth, calibrated, params, 9).unwrap();
    let (mut sq, mut n) = (0.0, 0);
    for _ in 0..frames {
        let frame = tracker.frame().unwrap();
        assert_eq!(frame.unlabelled.len(), pts.len());
        for m in tracker.last_markers() {
            assert_eq!(m.rays, 3);
            assert!(m.residual_mm < 1.0);
            let d = pts
                .iter()
                .map(|p| (p - m.position).norm())
                .fold(f64::INFINITY, f64::min);
            sq += d * d;
            n += 1;
        }
    }
    (sq / n as f64).sqrt()
}

#[test]
fn triangulation_error_follows_the_centroid_noise() {
    let lab = Rig::lab_default().unwrap();
    // Without noise and pixel grid only the sphere-centroid bias (~0.01 px) and the
    // refinement remain.
    let clean = triangulation_rms(&lab, &lab, 0.0, false, 1);
    assert!(clean < 0.02, "{clean}");
    // 0.1 px at 1.4 m and f = 750 px is 0.19 mm across each ray; three rays converging at
    // 50–100° put the RMS 3-D error between about a half and twice that.
    let noisy = triangulation_rms(&lab, &lab, 0.1, false, 200);
    println!("3-D RMS error: noiseless {clean:.4} mm, 0.1 px noise {noisy:.4} mm");
    assert!((0.08..0.4).contains(&noisy), "{noisy}");
}

#[test]
fn the_pixel_grid_adds_a_systematic_error_of_hundredths_of_a_mm() {
    let lab = Rig::lab_default().unwrap();
    // 12.7 mm spheres image at r ≈ 3.4 px at 1.4 m; thresholded centroiding errs by a few
    // hundredths of a px there (centroiding.rs), i.e. ~0.02–0.1 mm across each ray. The same
    // in every noiseless frame: it is a bias, not noise.
    let one = triangulation_rms(&lab, &lab, 0.0, true, 1);
    let many = triangulation_rms(&lab, &lab, 0.0, true, 20);
    println!("pixel-grid 3-D error {one:.4} mm");
    assert!((0.01..0.15).contains(&one), "{one}");
    assert!((one - many).abs() < 1e-9, "{one} vs {many}");
}

#[test]
fn residual_lens_distortion_is_a_bias_that_only_knowing_the_lenses_removes() {
    let residual = LensResidualParams {
        rms_px: 0.29,
        correlation_px: 45.0,
    };
    let model = Rig::lab_default().unwrap();
    let lenses = model
        .clone()
        .with_lens_residuals(&residual, &mut SeededRng::seed_from_u64(11))
        .unwrap();
    // A tracker that knows its lenses exactly undoes the field: only the ~0.01 mm
    // sphere-centroid bias is left, as without it.
    let known = triangulation_rms(&lenses, &lenses, 0.0, false, 1);
    assert!(known < 0.02, "{known}");
    // One that models them as Brown–Conrady only: 0.29 px is 0.54 mm across a ray at 1.4 m,
    // three converging rays average part of it; the same in every noiseless frame.
    let unknown = triangulation_rms(&lenses, &model, 0.0, false, 1);
    let many = triangulation_rms(&lenses, &model, 0.0, false, 20);
    println!("lens residual 3-D error: known {known:.4} mm, unknown {unknown:.4} mm");
    assert!((0.1..1.0).contains(&unknown), "{unknown}");
    assert!((unknown - many).abs() < 1e-9, "{unknown} vs {many}");
}

/// `K_T_body(t)` for a body defined at t = 0 from its true spheres, with K = W.
fn expected_pose(
    w_t_design: impl Fn(f64) -> nalgebra::Isometry3<f64>,
    k_t_b0: Pose,
    t: f64,
) -> Pose {
    Pose::from(w_t_design(t) * w_t_design(0.0).inverse()) * k_t_b0
}

#[test]
fn two_markers_are_labelled_with_one_partly_occluded() {
    let rig = Rig::lab_default().unwrap();
    let (a0, b0) = TwoMarkers::truth(0.0);
    let scene = TwoMarkers {
        hidden_b: vec![2],
        stray: true,
    };
    let mut tracker = SimTracker::new(scene, &rig, &rig, TrackerParams::default(), 21).unwrap();
    // A hand between camera 0 and A's first sphere.
    let cam0 = Point3::from(rig.cameras[0].pose.translation());
    let hand = cam0 + (a0[0] - cam0) * 0.7;
    tracker.set_occluders(vec![Sphere {
        center: hand,
        radius_mm: 15.0,
    }]);
    let (def_a, k_t_a0) = RigidBodyDef::from_markers(1, "A", &a0).unwrap();
    let (def_b, k_t_b0) = RigidBodyDef::from_markers(2, "B", &b0).unwrap();
    tracker.define_rigid_body(def_a).unwrap();
    tracker.define_rigid_body(def_b).unwrap();
    for _ in 0..10 {
        let frame = tracker.frame().unwrap();
        let t = frame.timestamp_s;
        let a = frame.body("A").unwrap();
        let b = frame.body("B").unwrap();
        assert!(a.tracking_valid && b.tracking_valid);
        assert_eq!(a.markers.len(), 4);
        assert_eq!(b.markers.len(), 3);
        assert_eq!(frame.unlabelled.len(), 1, "the stray sphere");
        assert!((frame.unlabelled[0] - Point3::new(0.0, -150.0, 110.0)).norm() < 1.0);
        for (state, want) in [
            (a, expected_pose(|t| TwoMarkers::poses(t).0, k_t_a0, t)),
            (b, expected_pose(|t| TwoMarkers::poses(t).1, k_t_b0, t)),
        ] {
            let delta = want.inverse() * state.pose;
            assert!(
                delta.translation().norm() < 0.5,
                "{}: {}",
                state.name,
                delta.translation().norm()
            );
            // Per-frame noise of ~0.26 mm per sphere over a ~60 mm lever: σ ≈ 0.25°; 1° is 4σ.
            let deg = delta.iso.rotation.angle().to_degrees();
            assert!(deg < 1.0, "{}: {deg}°", state.name);
            assert!(state.mean_error_mm < 0.5);
        }
    }
    // No two blobs merged in this scene: every ray meets its point closely.
    assert!(tracker.last_markers().iter().all(|m| m.residual_mm < 1.0));
    // The occluded sphere is still reconstructed, from the two cameras that see it.
    let rays_a0 = tracker
        .last_markers()
        .iter()
        .find(|m| (m.position - TwoMarkers::truth(0.09).0[0]).norm() < 2.0)
        .map(|m| m.rays);
    assert_eq!(rays_a0, Some(2));
}

#[test]
fn a_body_out_of_view_is_reported_invalid() {
    let rig = Rig::lab_default().unwrap();
    let (a0, _) = TwoMarkers::truth(0.0);
    let (def, _) = RigidBodyDef::from_markers(1, "A", &a0).unwrap();
    let mut tracker = SimTracker::new(
        StaticScene::default(),
        &rig,
        &rig,
        TrackerParams::default(),
        1,
    )
    .unwrap();
    tracker.define_rigid_body(def).unwrap();
    let frame = tracker.frame().unwrap();
    let a = frame.body("A").unwrap();
    assert!(!a.tracking_valid);
    assert!(a.markers.is_empty());
}

#[test]
fn one_seed_gives_bit_identical_frames() {
    let rig = Rig::lab_default().unwrap();
    let params = TrackerParams {
        drop_probability: 0.1,
        ..TrackerParams::default()
    };
    let run = |seed| {
        let scene = TwoMarkers {
            hidden_b: vec![],
            stray: true,
        };
        let mut tracker = SimTracker::new(scene, &rig, &rig, params, seed).unwrap();
        let (a0, b0) = TwoMarkers::truth(0.0);
        tracker
            .define_rigid_body(RigidBodyDef::from_markers(1, "A", &a0).unwrap().0)
            .unwrap();
        tracker
            .define_rigid_body(RigidBodyDef::from_markers(2, "B", &b0).unwrap().0)
            .unwrap();
        (0..200)
            .map(|_| tracker.frame().unwrap())
            .collect::<Vec<_>>()
    };
    let first = run(77);
    assert_eq!(first, run(77));
    assert_ne!(first, run(78));
    // Dropped frames leave gaps in the frame numbers; time follows the 100 Hz clock.
    assert!(first.last().unwrap().frame_number > 200);
    for f in &first {
        assert!((f.timestamp_s - f.frame_number as f64 / 100.0).abs() < 1e-12);
        assert_eq!(f.latency_ms, 10.0);
    }
}

#[test]
fn frames_are_in_the_calibrated_frame_not_the_world() {
    // A calibration that believes the whole rig stands 100 mm higher and turned by 30°:
    // the tracker reports in that K, the frame its software knows.
    let truth = Rig::lab_default().unwrap();
    let k_t_w = Pose::from(nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::new(0.0, 0.0, 100.0),
        UnitQuaternion::from_euler_angles(0.0, 0.0, 0.5),
    ));
    let mut believed = truth.clone();
    for cam in &mut believed.cameras {
        cam.pose = k_t_w * cam.pose;
    }
    let p = Point3::new(20.0, -30.0, 40.0);
    let mut tracker = SimTracker::new(
        spheres(&[p]),
        &truth,
        &believed,
        TrackerParams::default(),
        2,
    )
    .unwrap();
    let frame = tracker.frame().unwrap();
    assert!((frame.unlabelled[0] - k_t_w.transform_point(&p)).norm() < 0.5);
    let mut out = Vec::new();
    tracker.scene().spheres_at(0.0, &mut out);
    assert_eq!(out.len(), 1);
}
