//! Seeded Monte Carlo check of the Fitzpatrick–West–Maurer prediction on the mock-up layout.
use nalgebra::{Isometry3, Point3, Vector3};
use navtwin_core::seeded::SeededRng;
use navtwin_core::{mockup, predict, register, registration::residuals};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

#[test]
fn fwm_agrees_with_monte_carlo_within_5_percent() {
    let m = mockup::fiducials();
    let k_t_m = Isometry3::new(
        Vector3::new(250.0, -80.0, -1400.0),
        Vector3::new(0.4, -1.9, 0.7),
    );
    let fixed_true: Vec<Point3<f64>> = m.iter().map(|p| k_t_m * p).collect();
    // Targets: the centroid, the block's far corner, and a point 150 mm below the block
    // (as a deep anatomical target would be).
    let targets = [
        Point3::new(50.0, 50.0, 15.0),
        Point3::new(100.0, 100.0, 70.0),
        Point3::new(50.0, 50.0, -150.0),
    ];
    let fle_rms = 0.3;
    let per_axis = Normal::new(0.0, fle_rms / 3f64.sqrt()).unwrap();
    let mut rng = SeededRng::seed_from_u64(2021);
    let trials = 2000;
    let mut tre_sq = [0.0; 3];
    let mut fre_sq = 0.0;
    for _ in 0..trials {
        let fixed: Vec<_> = fixed_true
            .iter()
            .map(|p| p + Vector3::from_fn(|_, _| per_axis.sample(&mut rng)))
            .collect();
        let reg = register(&fixed, &m).unwrap();
        fre_sq += reg.fre_rms * reg.fre_rms;
        let truth: Vec<_> = targets.iter().map(|p| k_t_m * p).collect();
        for (k, e) in residuals(&reg.fixed_t_moving, &truth, &targets)
            .iter()
            .enumerate()
        {
            tre_sq[k] += e * e;
        }
    }
    let pred = predict(&m, fle_rms, &targets).unwrap();
    let fre_mc = (fre_sq / trials as f64).sqrt();
    assert!(
        (fre_mc / pred.fre_rms - 1.0).abs() < 0.05,
        "FRE {fre_mc} vs {}",
        pred.fre_rms
    );
    for (k, (sq, p)) in tre_sq.iter().zip(&pred.tre_rms).enumerate() {
        let mc = (sq / trials as f64).sqrt();
        assert!((mc / p - 1.0).abs() < 0.05, "target {k}: TRE {mc} vs {p}");
    }
}

#[test]
fn anisotropic_prediction_agrees_with_monte_carlo() {
    let m = mockup::fiducials();
    let sd = Vector3::new(0.05, 0.1, 0.4); // depth-dominated FLE, as optical trackers show
    let cov = nalgebra::Matrix3::from_diagonal(&sd.component_mul(&sd));
    let targets = [
        Point3::new(50.0, 50.0, -150.0),
        Point3::new(0.0, 100.0, 70.0),
    ];
    let normal = Normal::new(0.0, 1.0).unwrap();
    let mut rng = SeededRng::seed_from_u64(7);
    let trials = 2000;
    let mut tre_sq = [0.0; 2];
    for _ in 0..trials {
        let fixed: Vec<_> = m
            .iter()
            .map(|p| p + Vector3::from_fn(|i, _| sd[i] * normal.sample(&mut rng)))
            .collect();
        let reg = register(&fixed, &m).unwrap();
        for (k, e) in residuals(&reg.fixed_t_moving, &targets, &targets)
            .iter()
            .enumerate()
        {
            tre_sq[k] += e * e;
        }
    }
    let pred = navtwin_core::predict_anisotropic(&m, &cov, &targets).unwrap();
    for (k, (sq, p)) in tre_sq.iter().zip(&pred).enumerate() {
        let mc = (sq / trials as f64).sqrt();
        assert!(
            (mc / p.tre_rms - 1.0).abs() < 0.05,
            "target {k}: TRE {mc} vs {}",
            p.tre_rms
        );
    }
}
