//! The `navtwin` command line: parse, call the libraries, print.
//!
//! Every verb is one module under `verbs/` and one variant of [`Verb`]. Exit status: 0 on
//! success, 1 when the input is bad or a check or calibration is refused (one line on
//! stderr says why), 2 on a usage error (clap).

#![warn(missing_docs)]
// The CLI is the one place that prints: reports on stdout, refusals on stderr.
#![allow(clippy::print_stdout, clippy::print_stderr)]

mod input;
mod verbs;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// Digital twin and test harness for optical surgical navigation with a robot arm.
#[derive(Parser)]
#[command(name = "navtwin", version, about)]
struct Cli {
    #[command(subcommand)]
    verb: Verb,
}

/// The verbs of the command line.
#[derive(Subcommand)]
enum Verb {
    /// Paired-point registration: fixed ≈ R·moving + t.
    Register(verbs::register::Args),
    /// Pivot calibration of a tracked pointer from its marker poses.
    Pivot(verbs::pivot::Args),
    /// Spin calibration: the pointer's shaft axis in its marker frame.
    Spin(verbs::spin::Args),
    /// Expected FRE and TRE (Fitzpatrick–West–Maurer) for a fiducial layout.
    Tre(verbs::tre::Args),
    /// Rigid-body marker design: check markers, or design distinguishable ones.
    Marker(verbs::marker::Args),
    /// Built-in example: register the mock-up's 36 fiducials against a perturbed copy.
    Demo(verbs::demo::Args),
    /// Live navigation service on the devices a configuration names (sim or lab).
    Live(verbs::live::Args),
    /// Drives the navigation service from a recording of `navtwin live --record`.
    Replay(verbs::replay::Args),
    /// Emulates the lab's device servers (Motive, KukaVarProxy, or the whole lab at once).
    Emulate(verbs::emulate::Args),
    /// One of the lab's calibrations (pointer, mock-up, robot) on a configuration's devices.
    Calibrate(verbs::calibrate::Args),
    /// Runs a scenario (default: every thesis experiment) and prints twin vs thesis.
    Run(verbs::run::Args),
    /// Joins the shard outputs of one Monte Carlo run.
    Merge(verbs::merge::Args),
    /// Writes the Slicer scene (models and transforms) for navigating with `navtwin live`.
    SlicerScene(verbs::slicer_scene::Args),
    /// Writes a recording's tracked bodies as a PLUS sequence file (`--plus out.igs.mha`).
    Export(verbs::export::Args),
    /// Reads a PLUS sequence file as a tracker stream: its bodies, one body's poses as CSV.
    Import(verbs::import::Args),
}

/// The libraries' warnings and errors (tracing) on stderr; `RUST_LOG` chooses more or less
/// (`RUST_LOG=info`, `RUST_LOG=navtwin_nav=debug`), default `warn`.
fn init_logs() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    // A subscriber set already (none is) would keep the first: nothing to report.
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

fn main() -> ExitCode {
    init_logs();
    let cli = Cli::parse();
    let result = match cli.verb {
        Verb::Register(a) => verbs::register::run(a),
        Verb::Pivot(a) => verbs::pivot::run(a),
        Verb::Spin(a) => verbs::spin::run(a),
        Verb::Tre(a) => verbs::tre::run(a),
        Verb::Marker(a) => verbs::marker::run(a),
        Verb::Demo(a) => verbs::demo::run(a),
        Verb::Live(a) => verbs::live::run(a),
        Verb::Replay(a) => verbs::replay::run(a),
        Verb::Emulate(a) => verbs::emulate::run(a),
        Verb::Calibrate(a) => verbs::calibrate::run(a),
        Verb::Run(a) => verbs::run::run(a),
        Verb::Merge(a) => verbs::merge::run(a),
        Verb::SlicerScene(a) => verbs::slicer_scene::run(a),
        Verb::Export(a) => verbs::export::run(a),
        Verb::Import(a) => verbs::import::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("navtwin: {e}");
            ExitCode::from(1)
        }
    }
}
