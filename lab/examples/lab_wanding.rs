//! The thesis run's wand calibrations outside the run, for comparing two builds' rigs: the
//! shipped parameters (`ErrorParams::builtin`, the lab's lens field included), each suite
//! member's wanding seeded as `navtwin run scenarios/thesis.toml` seeds it (trial `t`'s seed
//! `trial_seed(2021, t)`, the member's `stage_seed` of its scenario name, the wanding's
//! `stage_seed(…, "wand")` inside `CalibratedTracker::new`). Writes each calibration's
//! `Debug` (every parameter at full precision) to stdout.
//!
//! ```text
//! cargo build --release -p navtwin-lab --example lab_wanding
//! target/release/examples/lab_wanding FIRST_TRIAL TRIALS
//! ```

// An example: its setup unwraps (clippy.toml covers #[test] only); it prints its results.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]

use navtwin_lab::calibrated_tracker::{CalibratedTracker, CalibrationState};
use navtwin_lab::params::ErrorParams;
use navtwin_lab::seeds::{stage_seed, trial_seed};

/// The members of scenarios/thesis.toml, by scenario name, in suite order.
const MEMBERS: [&str; 8] = [
    "wand_calibration",
    "pointer_calibration",
    "fixed_mockup",
    "mobile_mockup",
    "broken_calibration",
    "robot_registration",
    "apparatus_length",
    "navigation",
];

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let arg = |i: usize, d: u64| args.get(i).map_or(d, |s| s.parse().unwrap());
    let (first, trials) = (arg(1, 0), arg(2, 1));
    let params = ErrorParams::builtin().unwrap();
    for t in first..first + trials {
        for name in MEMBERS {
            let seed = stage_seed(trial_seed(2021, t), name);
            let lab = CalibratedTracker::new(&params, CalibrationState::Wand, seed).unwrap();
            println!("trial {t} {name}: {:?}", lab.calibration.unwrap());
        }
    }
}
