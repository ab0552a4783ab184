//! The wand calibration's bundle adjustment on a few seeded wandings, for profiling
//! (callgrind with `--toggle-collect` on `calibrate`) and for comparing two builds' results:
//! writes each calibration's `Debug` (every parameter at full precision) to stdout.
//!
//! `cargo run --release -p navtwin-sim --example wanding -- <default|lab> <first seed> <count>`
//! - `default`: [`WandingParams::default`] (1500 samples) on [`Rig::lab_default`];
//! - `lab`: the thesis' wanding (scenarios/params.toml `[wand]`: 600 samples) on that rig
//!   with the lab's residual lens field (`[lenses]`: 0.29 px RMS, 45 px correlation, set 11).

// An example: its setup unwraps (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use navtwin_core::seeded::SeededRng;
use navtwin_sim::lens_residual::LensResidualParams;
use navtwin_sim::rig::Rig;
use navtwin_sim::wand_calibration::{WandingParams, wand_calibrate};
use rand::SeedableRng;
use std::io::Write;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let config = args.get(1).map_or("default", String::as_str);
    let first: u64 = args.get(2).map_or(1, |s| s.parse().expect("a seed"));
    let count: u64 = args.get(3).map_or(1, |s| s.parse().expect("a count"));
    let model = Rig::lab_default().unwrap();
    let (truth, params) = match config {
        "default" => (model, WandingParams::default()),
        "lab" => {
            let lab = LensResidualParams {
                rms_px: 0.29,
                correlation_px: 45.0,
            };
            let truth = model
                .with_lens_residuals(&lab, &mut SeededRng::seed_from_u64(11))
                .unwrap();
            let params = WandingParams {
                samples: 600,
                ..WandingParams::default()
            };
            (truth, params)
        }
        other => panic!("unknown configuration {other}: default or lab"),
    };
    let mut out = std::io::stdout().lock();
    for seed in first..first + count {
        let cal = wand_calibrate(&truth, &params, seed).unwrap();
        writeln!(out, "seed {seed}: {cal:?}").unwrap();
    }
}
