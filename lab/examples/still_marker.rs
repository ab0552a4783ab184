//! §7's still single-marker measurement (`CalibratedTracker::measure_single_marker`: a
//! tracker built, one sphere imaged, 100 frames averaged) as a plain loop, for instruction
//! counts:
//!
//! ```text
//! cargo build --release -p navtwin-lab --example still_marker
//! valgrind --tool=callgrind --toggle-collect='*still_marker::measure*' \
//!     target/release/examples/still_marker [perfect|wand] WARMUP N [FRAMES]
//! ```
//!
//! The shipped parameters' rig (its lens field included), `WARMUP` measurements first (the
//! centroid table renders its radius steps on first lookup), then `N` measurements of a
//! sphere at points of the robot grid's 220 mm cuboid about the rig's target, `FRAMES`
//! (default 100) frames each, each inside `measure`, the only function callgrind collects.
//! `wand` calibrates the rig first (the thesis run's state; `perfect`: the software believes
//! the true rig, lens field included). Prints a digest of every measured `PointSample`'s bits, so
//! that two builds can be compared to the last bit.

// An example: its setup unwraps (clippy.toml covers #[test] only); it prints its digest.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]

use nalgebra::Point3;
use navtwin_core::sampling::PointSample;
use navtwin_lab::calibrated_tracker::{CalibratedTracker, CalibrationState};
use navtwin_lab::params::ErrorParams;
use std::hash::{DefaultHasher, Hash, Hasher};

/// One measurement, as §7 runs it.
#[inline(never)]
fn measure(lab: &CalibratedTracker, i: usize, frames: usize) -> PointSample {
    let label = format!("grid/point/{i}");
    lab.measure_single_marker(point(i), 6.35, frames, 7, &label)
        .unwrap()
}

/// The `i`-th point: a 5 × 5 × 5 grid of the 220 mm cuboid, walked in order.
fn point(i: usize) -> Point3<f64> {
    let c = |k: usize| (k % 5) as f64 * 55.0 - 110.0;
    Point3::new(c(i), c(i / 5), c(i / 25))
}

/// A warm-up measurement, outside `measure`.
#[inline(never)]
fn warm_up(lab: &CalibratedTracker, i: usize, frames: usize) {
    let label = format!("grid/point/{i}");
    std::hint::black_box(lab.measure_single_marker(point(i), 6.35, frames, 7, &label)).ok();
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let state = match args.get(1).map(String::as_str) {
        Some("wand") => CalibrationState::Wand,
        _ => CalibrationState::Perfect,
    };
    let arg = |i: usize, d: usize| args.get(i).map_or(d, |s| s.parse().unwrap());
    let (warmup, n, frames) = (arg(2, 20), arg(3, 100), arg(4, 100));
    let params = ErrorParams::builtin().unwrap();
    let lab = CalibratedTracker::new(&params, state, 2021).unwrap();
    let mut hasher = DefaultHasher::new();
    let mut kept = 0;
    for i in 0..warmup + n {
        if i < warmup {
            warm_up(&lab, i, frames);
        } else {
            let s = measure(&lab, i, frames);
            kept += s.n;
            for v in s.mean.iter().chain(s.sd.iter()) {
                v.to_bits().hash(&mut hasher);
            }
            (s.rms_to_mean.to_bits(), s.n).hash(&mut hasher);
        }
    }
    println!(
        "{n} measurements, {kept} frames kept, digest {:016x}",
        hasher.finish()
    );
}
