//! Benchmarks of the core's hot paths: registration, pivot calibration, FWM prediction.

// A bench: its setup unwraps (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use nalgebra::{Isometry3, Point3, Rotation3, UnitQuaternion, Vector3};
use navtwin_core::{PivotSettings, Pose, calibrate_pivot, predict};
use std::hint::black_box;

/// A deterministic spread of `n` points in the mock-up's 100×100×70 mm block.
fn points(n: usize) -> Vec<Point3<f64>> {
    (0..n)
        .map(|i| {
            let f = i as f64;
            Point3::new((f * 37.3) % 100.0, (f * 61.7) % 100.0, (f * 23.9) % 70.0)
        })
        .collect()
}

/// `registration/svd/N` is [`navtwin_core::register`] (fit, residuals and FRE: what the
/// Python peers of docs/performance.md compute); the id is kept from when it was an SVD.
fn bench_registration(c: &mut Criterion) {
    let t = Isometry3::new(
        Vector3::new(10.0, -20.0, 30.0),
        Vector3::new(0.3, -0.2, 1.1),
    );
    let mut group = c.benchmark_group("registration");
    for n in [4usize, 36, 1728] {
        let moving = points(n);
        let fixed: Vec<_> = moving.iter().map(|p| t * p).collect();
        group.bench_with_input(BenchmarkId::new("svd", n), &n, |b, _| {
            b.iter(|| navtwin_core::register(black_box(&fixed), black_box(&moving)).unwrap())
        });
        // The solver alone (Horn's quaternion, QCP's Newton step), without residuals.
        group.bench_with_input(BenchmarkId::new("qcp_fit", n), &n, |b, _| {
            b.iter(|| navtwin_core::fit_rigid(black_box(&fixed), black_box(&moving)).unwrap())
        });
        // The same minimiser by nalgebra's 3×3 SVD, without residuals: for comparison.
        group.bench_with_input(BenchmarkId::new("nalgebra_svd_fit", n), &n, |b, _| {
            b.iter(|| navtwin_core::fit_rigid_svd(black_box(&fixed), black_box(&moving)).unwrap())
        });
    }
    group.finish();
}

fn bench_pivot(c: &mut Criterion) {
    let tip = Vector3::new(2.0, -3.0, 140.0);
    let pivot = Vector3::new(100.0, 50.0, -1200.0);
    let poses: Vec<Pose> = (0..1000)
        .map(|i| {
            let phi = i as f64 * 0.37;
            let axis = Vector3::new(phi.cos(), phi.sin(), 0.0);
            let rot = Rotation3::new(axis * (0.2 + 0.3 * ((i % 7) as f64 / 7.0)));
            let t = pivot - rot * tip
                + Vector3::new((i as f64).sin(), (i as f64 * 1.3).cos(), 0.0) * 0.05;
            Pose::from(Isometry3::from_parts(
                t.into(),
                UnitQuaternion::from_rotation_matrix(&rot),
            ))
        })
        .collect();
    let settings = PivotSettings::default();
    c.bench_function("pivot/1000_poses", |b| {
        b.iter(|| calibrate_pivot(black_box(&poses), &settings).unwrap())
    });
}

fn bench_fwm(c: &mut Criterion) {
    let fiducials = points(36);
    let targets: Vec<_> = points(1000)
        .iter()
        .map(|p| p + Vector3::new(0.0, 0.0, 30.0))
        .collect();
    c.bench_function("fwm/36_fiducials_1000_targets", |b| {
        b.iter(|| predict(black_box(&fiducials), 0.3, black_box(&targets)).unwrap())
    });
}

criterion_group!(benches, bench_registration, bench_pivot, bench_fwm);
criterion_main!(benches);
