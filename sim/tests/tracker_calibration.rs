//! Wand calibration: recovery of the true rig, and the "broken calibration" events.

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

use nalgebra::{Point3, Vector3};
use navtwin_core::seeded::SeededRng;
use navtwin_core::{Pose, fit_rigid};
use navtwin_sim::rig::Rig;
use navtwin_sim::scene::{Sphere, StaticScene};
use navtwin_sim::tracker::{SimTracker, TrackerParams};
use navtwin_sim::tracking_error::TrackingError;
use navtwin_sim::wand_calibration::{Calibration, WandingParams, wand_calibrate};
use rand::{RngExt, SeedableRng};

/// Pose error of every camera (mm, degrees) after aligning K to W: K is arbitrary after
/// wanding, so the estimated rig is rigidly fitted to the true one (camera centres and
/// points 100 mm along each camera's axes) before comparing.
fn rig_errors(cal: &Calibration, truth: &Rig) -> Vec<(f64, f64)> {
    let frame_points = |rig: &Rig| -> Vec<Point3<f64>> {
        rig.cameras
            .iter()
            .flat_map(|c| {
                [Vector3::zeros(), Vector3::x(), Vector3::y(), Vector3::z()]
                    .map(|a| c.pose.transform_point(&Point3::from(a * 100.0)))
            })
            .collect()
    };
    let k_t_w = fit_rigid(&frame_points(&cal.rig), &frame_points(truth)).unwrap();
    cal.rig
        .cameras
        .iter()
        .zip(&truth.cameras)
        .map(|(est, tru)| {
            let expected = k_t_w * tru.pose;
            let delta = expected.inverse() * est.pose;
            (
                delta.translation().norm(),
                delta.iso.rotation.angle().to_degrees(),
            )
        })
        .collect()
}

#[test]
fn wand_calibration_recovers_the_true_rig() {
    let truth = Rig::lab_default().unwrap();
    let cal = wand_calibrate(&truth, &WandingParams::default(), 11).unwrap();
    for (c, r) in cal.reports.iter().enumerate() {
        println!(
            "camera {c}: {} samples, {:.4} px, wand {:.4} mm",
            r.samples, r.reprojection_rms_px, r.wand_error_mm
        );
    }
    let errors = rig_errors(&cal, &truth);
    println!(
        "pose errors (mm, deg): {errors:?}; {} iterations",
        cal.iterations
    );
    let k_t_w = cal.k_t_w(&truth);
    for (est, tru) in cal.rig.cameras.iter().zip(&truth.cameras) {
        let d = (k_t_w * tru.pose).inverse() * est.pose;
        println!(
            "  by the camera-0 gauge alone: {:.3} mm",
            d.translation().norm()
        );
    }
    for (mm, deg) in &errors {
        assert!(*mm < 1.0, "camera position off by {mm} mm");
        assert!(*deg < 0.1, "camera rotation off by {deg}°");
    }
    for (est, tru) in cal.rig.cameras.iter().zip(&truth.cameras) {
        println!("f {:.2} vs {:.2}", est.intrinsics.f_px, tru.intrinsics.f_px);
    }
    // The solver must explain the blobs to the centroid noise (0.1 px per axis).
    assert!(
        cal.reprojection_rms_px < 0.15,
        "{}",
        cal.reprojection_rms_px
    );
    for r in &cal.reports {
        assert!(r.samples > 100);
        assert!(r.wand_error_mm < 0.5, "{}", r.wand_error_mm);
    }
}

/// Single spheres filling the working volume: a 90 mm grid, each point jittered by up to
/// ±15 mm, keeping only points whose images stay 25 px from every other kept point's in
/// every camera (merged blobs make bad points, a different matter from calibration).
fn grid(truth: &Rig) -> Vec<Point3<f64>> {
    let views = truth.views();
    let mut rng = SeededRng::seed_from_u64(99);
    let mut jitter = || (rng.random::<f64>() - 0.5) * 30.0;
    let mut pts: Vec<Point3<f64>> = Vec::new();
    for i in -1..=1 {
        for j in -1..=1 {
            for k in -1..=1 {
                let (dx, dy, dz) = (jitter(), jitter(), jitter());
                let p = Point3::new(
                    i as f64 * 90.0 + dx,
                    j as f64 * 90.0 + dy,
                    k as f64 * 90.0 + dz,
                );
                let apart = pts.iter().all(|q| {
                    views
                        .iter()
                        .all(|v| (v.project(&p).unwrap() - v.project(q).unwrap()).norm() > 25.0)
                });
                if apart {
                    pts.push(p);
                }
            }
        }
    }
    pts
}

/// The grid as the tracker sees it, averaged over `frames` frames: (measured in K, true in
/// W) for every point seen in every frame.
fn averaged_grid(
    truth: &Rig,
    cal: &Calibration,
    frames: usize,
) -> (Vec<Point3<f64>>, Vec<Point3<f64>>) {
    let pts = grid(&Rig::lab_default().unwrap());
    let scene = StaticScene {
        spheres: pts
            .iter()
            .map(|&center| Sphere {
                center,
                radius_mm: 6.35,
            })
            .collect(),
    };
    let mut tracker = SimTracker::new(scene, truth, &cal.rig, TrackerParams::default(), 5).unwrap();
    let k_t_w = cal.k_t_w(truth);
    let mut sums = vec![(Vector3::zeros(), 0usize); pts.len()];
    for _ in 0..frames {
        let frame = tracker.frame().unwrap();
        for m in &frame.unlabelled {
            let (i, d) = pts
                .iter()
                .enumerate()
                .map(|(i, p)| (i, (k_t_w.transform_point(p) - m).norm()))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap();
            if d < 20.0 {
                sums[i].0 += m.coords;
                sums[i].1 += 1;
            }
        }
    }
    let seen: (Vec<_>, Vec<_>) = sums
        .iter()
        .zip(&pts)
        .filter(|((_, n), _)| *n == frames)
        .map(|((s, n), p)| (Point3::from(s / *n as f64), *p))
        .unzip();
    assert!(
        seen.0.len() > pts.len() / 2,
        "only {} of {} grid points seen",
        seen.0.len(),
        pts.len()
    );
    seen
}

/// RMS distance (mm) between measured points and true ones mapped by `k_t_w`.
fn rms_error(k_t_w: &Pose, measured: &[Point3<f64>], true_w: &[Point3<f64>]) -> f64 {
    let sq: f64 = measured
        .iter()
        .zip(true_w)
        .map(|(k, w)| (k - k_t_w.transform_point(w)).norm_squared())
        .sum();
    (sq / measured.len() as f64).sqrt()
}

#[test]
fn a_camera_bumped_after_calibration_raises_the_3d_error_tenfold() {
    let truth = Rig::lab_default().unwrap();
    let cal = wand_calibrate(&truth, &WandingParams::default(), 3).unwrap();
    // The lab registers the volume once with the good calibration (as for a fixed mock-up)...
    let (measured, true_w) = averaged_grid(&truth, &cal, 20);
    let registration = fit_rigid(&measured, &true_w).unwrap();
    let good = rms_error(&registration, &measured, &true_w);
    // ...then camera 2 is knocked by 0.2° about its vertical axis and 1 mm sideways.
    let bumped = truth
        .bumped(
            2,
            Vector3::new(0.0, 0.2_f64.to_radians(), 0.0),
            Vector3::new(1.0, 0.0, 0.0),
        )
        .unwrap();
    let (measured_b, true_b) = averaged_grid(&bumped, &cal, 20);
    let broken = rms_error(&registration, &measured_b, &true_b);
    let refit = rms_error(
        &fit_rigid(&measured_b, &true_b).unwrap(),
        &measured_b,
        &true_b,
    );
    println!(
        "3-D error: calibrated {good:.4} mm, bumped {broken:.4} mm (re-registered FRE {refit:.4} mm)"
    );
    assert!(good < 0.2, "{good}");
    assert!(broken > 10.0 * good, "{broken} vs {good}");
}

#[test]
fn a_wrong_wand_length_scales_the_volume_unnoticed() {
    let truth = Rig::lab_default().unwrap();
    let params = WandingParams {
        declared_length_mm: Some(255.0),
        samples: 300,
        ..WandingParams::default()
    };
    let cal = wand_calibrate(&truth, &params, 4).unwrap();
    // Motive compares with the declared length, so its wand error looks fine...
    assert!(cal.reports.iter().all(|r| r.wand_error_mm < 0.5));
    // ...but every distance in K is 2 % too long: camera 1 sits 2 % farther from camera 0.
    let base_true =
        (truth.cameras[1].pose.translation() - truth.cameras[0].pose.translation()).norm();
    let base_est =
        (cal.rig.cameras[1].pose.translation() - cal.rig.cameras[0].pose.translation()).norm();
    let ratio = base_est / base_true;
    assert!((ratio - 255.0 / 250.0).abs() < 0.002, "{ratio}");
}

#[test]
fn too_few_wand_samples_are_refused_or_worse() {
    let truth = Rig::lab_default().unwrap();
    let few = WandingParams {
        samples: 10,
        ..WandingParams::default()
    };
    assert!(matches!(
        wand_calibrate(&truth, &few, 1),
        Err(TrackingError::TooFew { .. })
    ));
    let sparse = WandingParams {
        samples: 25,
        ..WandingParams::default()
    };
    let cal = wand_calibrate(&truth, &sparse, 1).unwrap();
    let full = wand_calibrate(&truth, &WandingParams::default(), 1).unwrap();
    let worst = |c: &Calibration| {
        rig_errors(c, &truth)
            .iter()
            .map(|e| e.0)
            .fold(0.0, f64::max)
    };
    println!(
        "worst camera error: 25 samples {:.3} mm, 1500 samples {:.3} mm",
        worst(&cal),
        worst(&full)
    );
    assert!(worst(&cal) > worst(&full));
}
