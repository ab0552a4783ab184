//! Property tests of the invariants users rely on.
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, UnitQuaternion, Vector3};
use navtwin_core::seeded::SeededRng;
use navtwin_core::{PivotSettings, Pose, calibrate_pivot, fit_rigid, predict, register};
use proptest::prelude::*;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

fn point() -> impl Strategy<Value = Point3<f64>> {
    (-100.0..100.0f64, -100.0..100.0f64, -100.0..100.0f64)
        .prop_map(|(x, y, z)| Point3::new(x, y, z))
}

fn rigid() -> impl Strategy<Value = Isometry3<f64>> {
    (
        (-1000.0..1000.0f64, -1000.0..1000.0f64, -1000.0..1000.0f64),
        (-3.1..3.1f64, -3.1..3.1f64, -3.1..3.1f64),
    )
        .prop_map(|((x, y, z), (a, b, c))| {
            Isometry3::new(Vector3::new(x, y, z), Vector3::new(a, b, c))
        })
}

/// A point set that fixes a rotation: at least 4 points, not nearly collinear.
fn layout() -> impl Strategy<Value = Vec<Point3<f64>>> {
    prop::collection::vec(point(), 4..40).prop_filter("spread", |p| {
        let c = navtwin_core::registration::centroid(p);
        let s = p
            .iter()
            .fold(Matrix3::zeros(), |a, q| a + (q - c) * (q - c).transpose());
        let mut ev: Vec<f64> = s.symmetric_eigenvalues().iter().copied().collect();
        ev.sort_by(|a, b| b.total_cmp(a));
        ev[1] > 1e-3 * ev[0]
    })
}

proptest! {
    #[test]
    fn rigid_motion_is_recovered(moving in layout(), t in rigid()) {
        let fixed: Vec<_> = moving.iter().map(|p| t * p).collect();
        let reg = register(&fixed, &moving).unwrap();
        prop_assert!((reg.fixed_t_moving.to_matrix4() - t.to_homogeneous()).amax() < 1e-9);
        prop_assert!((reg.fixed_t_moving.rotation_matrix().determinant() - 1.0).abs() < 1e-12);
        prop_assert!(reg.fre_rms < 1e-9);
    }

    #[test]
    fn point_order_does_not_matter(moving in layout(), t in rigid(), seed in any::<u64>()) {
        use rand::seq::SliceRandom;
        let mut rng = SeededRng::seed_from_u64(seed);
        let noise = Normal::new(0.0, 0.5).unwrap();
        let fixed: Vec<_> = moving
            .iter()
            .map(|p| t * p + Vector3::from_fn(|_, _| noise.sample(&mut rng)))
            .collect();
        let mut order: Vec<usize> = (0..moving.len()).collect();
        order.shuffle(&mut rng);
        let a = fit_rigid(&fixed, &moving).unwrap();
        let fixed2: Vec<_> = order.iter().map(|&i| fixed[i]).collect();
        let moving2: Vec<_> = order.iter().map(|&i| moving[i]).collect();
        let b = fit_rigid(&fixed2, &moving2).unwrap();
        prop_assert!((a.to_matrix4() - b.to_matrix4()).amax() < 1e-9);
        let svd = navtwin_core::fit_rigid_svd(&fixed, &moving).unwrap();
        prop_assert!((a.to_matrix4() - svd.to_matrix4()).amax() < 1e-8);
    }

    #[test]
    fn fwm_is_invariant_to_rigid_motion(fid in layout(), targets in prop::collection::vec(point(), 1..5), t in rigid(), fle in 0.01..2.0f64) {
        let a = predict(&fid, fle, &targets).unwrap();
        let fid2: Vec<_> = fid.iter().map(|p| t * p).collect();
        let targets2: Vec<_> = targets.iter().map(|p| t * p).collect();
        let b = predict(&fid2, fle, &targets2).unwrap();
        prop_assert!((a.fre_rms - b.fre_rms).abs() < 1e-12);
        for (x, y) in a.tre_rms.iter().zip(&b.tre_rms) {
            prop_assert!((x - y).abs() < 1e-9 * x.max(1.0), "{} vs {}", x, y);
        }
    }

    #[test]
    fn pivot_recovers_the_tip_within_its_expected_error(
        tip in (-20.0..20.0f64, -20.0..20.0f64, 80.0..200.0f64),
        seed in any::<u64>(),
        sigma in 0.0..0.2f64,
    ) {
        let tip = Vector3::new(tip.0, tip.1, tip.2);
        let pivot = Vector3::new(300.0, -200.0, -1500.0);
        let mut rng = SeededRng::seed_from_u64(seed);
        let tilt = Normal::new(0.0, 0.35).unwrap();
        let noise = Normal::new(0.0, 1.0).unwrap();
        let rots: Vec<Rotation3<f64>> = (0..60)
            .map(|_| Rotation3::new(Vector3::new(tilt.sample(&mut rng), tilt.sample(&mut rng), 3.0 * tilt.sample(&mut rng))))
            .collect();
        let poses: Vec<Pose> = rots
            .iter()
            .map(|r| {
                let e = Vector3::from_fn(|_, _| sigma * noise.sample(&mut rng));
                let t = pivot - r * tip + e;
                Pose::from(Isometry3::from_parts(t.into(), UnitQuaternion::from_rotation_matrix(r)))
            })
            .collect();
        let cal = calibrate_pivot(&poses, &PivotSettings { outlier_factor: 1e9, ..PivotSettings::default() }).unwrap();
        // Least squares: cov(tip) = σ²·M⁻¹, M = Σ(Rᵢ − R̄)ᵀ(Rᵢ − R̄); allow 5 standard deviations.
        let mean = rots.iter().fold(Matrix3::zeros(), |a, r| a + r.matrix()) / rots.len() as f64;
        let m = rots.iter().fold(Matrix3::zeros(), |a, r| {
            let d = r.matrix() - mean;
            a + d.transpose() * d
        });
        let expected = (sigma * sigma * m.try_inverse().unwrap().trace()).sqrt();
        let err = (cal.tip_in_marker - tip).norm();
        prop_assert!(err <= 5.0 * expected + 1e-9, "tip error {} vs expected {}", err, expected);
    }
}
