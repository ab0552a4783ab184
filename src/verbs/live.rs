//! `navtwin live CONFIG [--duration S] [--record FILE]`: the navigation service on the
//! devices the configuration names (docs/live.md). Each command sent to the robot is one
//! JSON line on stdout; start-up figures and the STATUS messages sent to Slicer go to stderr.

use super::VerbResult;
use navtwin_nav::LiveConfig;
use navtwin_nav::session::Session;
use std::path::PathBuf;

/// Arguments of `navtwin live`.
#[derive(clap::Args)]
pub struct Args {
    /// The live configuration (e.g. config/live-sim.toml).
    config: PathBuf,
    /// Stop after this many seconds (default: run until killed).
    #[arg(long)]
    duration: Option<f64>,
    /// Record everything the session receives into this file (replay with `navtwin replay`).
    #[arg(long)]
    record: Option<PathBuf>,
}

/// Runs the verb.
pub fn run(a: Args) -> VerbResult {
    let cfg = LiveConfig::load(&a.config)?;
    let mut session = Session::from_config(&cfg, a.record.as_deref())?;
    if let Some(r) = &session.startup {
        eprintln!(
            "navtwin live: start-up calibration: pivot mean {:.3} mm, mock-up FRE {:.3} mm, robot FRE {:.3} mm",
            r.pivot_mean_mm, r.mockup_fre_mm, r.robot_fre_mm
        );
    }
    if let Some(addr) = session.slicer_addr {
        eprintln!("navtwin live: OpenIGTLink server on {addr}");
    }
    session.run(a.duration, |report| {
        for (code, message) in &report.statuses {
            eprintln!("navtwin live: STATUS {code}: {message}");
        }
        if let Some(c) = &report.command {
            println!("{}", c.to_json_line());
        }
        true
    })?;
    Ok(())
}
