//! The core solvers on the benches' inputs, for instruction counts (callgrind) and timing:
//! `solvers register N` runs `register` on 36 points N times, `solvers pivot N` runs
//! `calibrate_pivot` on 1000 poses N times (core/benches/registration.rs builds the same
//! inputs; scripts/perf/peers.py times the Python peers on them). Prints a checksum so the
//! work is not optimised away.

// An example: it prints its checksum and its usage.
#![allow(clippy::print_stdout, clippy::print_stderr)]

use nalgebra::{Isometry3, Point3, Rotation3, UnitQuaternion, Vector3};
use navtwin_core::{PivotSettings, Pose, calibrate_pivot, register};
use std::hint::black_box;
use std::process::ExitCode;

/// The benches' deterministic spread of `n` points in the mock-up's 100×100×70 mm block.
fn points(n: usize) -> Vec<Point3<f64>> {
    (0..n)
        .map(|i| {
            let f = i as f64;
            Point3::new((f * 37.3) % 100.0, (f * 61.7) % 100.0, (f * 23.9) % 70.0)
        })
        .collect()
}

/// The benches' 1000 rocking poses: tip (2, −3, 140), pivot 1.2 m away, 0.05 mm wobble.
fn pivot_poses() -> Vec<Pose> {
    let tip = Vector3::new(2.0, -3.0, 140.0);
    let pivot = Vector3::new(100.0, 50.0, -1200.0);
    (0..1000)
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
        .collect()
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let count: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(1);
    let mut sum = 0.0;
    match args.first().map(String::as_str) {
        Some("register") => {
            let t = Isometry3::new(
                Vector3::new(10.0, -20.0, 30.0),
                Vector3::new(0.3, -0.2, 1.1),
            );
            let moving = points(36);
            let fixed: Vec<_> = moving.iter().map(|p| t * p).collect();
            for _ in 0..count {
                match register(black_box(&fixed), black_box(&moving)) {
                    Ok(r) => sum += r.fre_rms,
                    Err(e) => {
                        eprintln!("{e}");
                        return ExitCode::FAILURE;
                    }
                }
            }
        }
        Some("pivot") => {
            let poses = pivot_poses();
            let settings = PivotSettings::default();
            for _ in 0..count {
                match calibrate_pivot(black_box(&poses), &settings) {
                    Ok(c) => sum += c.rms_distance,
                    Err(e) => {
                        eprintln!("{e}");
                        return ExitCode::FAILURE;
                    }
                }
            }
        }
        _ => {
            eprintln!("usage: solvers register|pivot [N]");
            return ExitCode::FAILURE;
        }
    }
    println!("{sum:e}");
    ExitCode::SUCCESS
}
