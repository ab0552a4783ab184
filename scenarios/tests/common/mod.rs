//! Helpers the scenario tests share (each test binary uses its own part of them).
#![allow(dead_code)]

use navtwin_scenarios::{RunOptions, RunReport, Size, run_scenario};
use std::path::Path;

/// Runs the shipped scenario `file` (under `scenarios/`) at CI size, its outputs in `out`.
pub fn run_ci(file: &str, out: &Path) -> RunReport {
    run_scenario(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join(file),
        &RunOptions {
            out: Some(out.to_owned()),
            size: Size::Ci,
            ..RunOptions::default()
        },
    )
    .unwrap_or_else(|e| panic!("{file}: {e}"))
}
