//! Benchmarks of the core's hot paths: registration, pivot calibration, FWM prediction.

// A bench: its setup unwraps (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use navtwin_core::{PivotSettings, calibrate_pivot, predict};
use std::hint::black_box;

mod inputs;
use inputs::{pivot_poses, points, registration_transform};

/// `registration/svd/N` is [`navtwin_core::register`] (fit, residuals and FRE: what the
/// Python peers of docs/performance.md compute); the id is kept from when it was an SVD.
fn bench_registration(c: &mut Criterion) {
    let t = registration_transform();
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
    let poses = pivot_poses();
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
