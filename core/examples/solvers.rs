//! The core solvers on the benches' inputs, for instruction counts (callgrind) and timing:
//! `solvers register N` runs `register` on 36 points N times, `solvers pivot N` runs
//! `calibrate_pivot` on 1000 poses N times (core/benches/registration.rs builds the same
//! inputs; scripts/perf/peers.py times the Python peers on them). Prints a checksum so the
//! work is not optimised away.

// An example: it prints its checksum and its usage.
#![allow(clippy::print_stdout, clippy::print_stderr)]

use navtwin_core::{PivotSettings, calibrate_pivot, register};
use std::hint::black_box;
use std::process::ExitCode;

#[path = "../benches/inputs/mod.rs"]
mod inputs;
use inputs::{pivot_poses, points, registration_transform};

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let count: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(1);
    let mut sum = 0.0;
    match args.first().map(String::as_str) {
        Some("register") => {
            let t = registration_transform();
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
