//! `navtwin live CONFIG [--duration S] [--record FILE]`: the navigation service on the
//! devices the configuration names (docs/live.md). Each command sent to the robot is one
//! JSON line on stdout; start-up figures and the STATUS messages sent to Slicer go to stderr.
//! However the session ends — its duration over, SIGINT or SIGTERM, an error — the robot is
//! stopped and the acknowledgement awaited (at most 2 s) before the process exits, and
//! stderr says so. `--rrd FILE | --viewer` records the session for Rerun.

use super::VerbResult;
use navtwin_lab::live::session::LabSession;
use navtwin_lab::observe::{Observer, set_thread_observer};
use navtwin_nav::session::HALT_TIMEOUT;
use navtwin_scenarios::rerun_log::{LIVE_VIZ_EVERY, Recording};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::Ordering;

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
    /// Rerun recording of the session in the tracker frame K (`--rrd FILE`, `--viewer`,
    /// `--connect URL`, `--viz-every N`, default every 10th frame): the tracked bodies and
    /// markers, the targets, the commanded and the reached tool poses, STATUS events.
    #[command(flatten)]
    viz: super::viz_flags::VizFlags,
}

/// Runs the verb.
pub fn run(a: Args) -> VerbResult {
    let cfg = super::live_config(&a.config)?;
    // The envelope cannot be switched off; every guard that can is named at start.
    for guard in cfg.switched_off_guards() {
        eprintln!("navtwin live: warning: guard off: {guard}");
    }
    // SIGINT and SIGTERM end the step loop; the robot is stopped below. (SIGKILL cannot be
    // caught: the motion program's heartbeat is what stops the robot then, issue 16.)
    let signalled = super::signal_flag("live", ": it will not stop the robot");
    // The simulated devices it names come from the lab of its [sim] section.
    let mut lab = LabSession::open(&cfg, Some(&a.config), a.record.as_deref())?;
    let session = &mut lab.session;
    // The service reports to the observer of the thread it runs on: this one.
    let recording = Recording::open_sampled("navtwin live", &a.viz.options(), LIVE_VIZ_EVERY)?;
    set_thread_observer(recording.clone().map(|r| r as Arc<dyn Observer>));
    if let Some(r) = &lab.startup {
        eprintln!(
            "navtwin live: start-up calibration: pivot mean {:.3} mm, mock-up FRE {:.3} mm, robot FRE {:.3} mm",
            r.pivot_mean_mm, r.mockup_fre_mm, r.robot_fre_mm
        );
    }
    if let Some(addr) = session.slicer_addr {
        eprintln!("navtwin live: OpenIGTLink server on {addr}");
    }
    let (mut streamed, mut since_arrival, mut commanded) = (Vec::new(), Vec::new(), Vec::new());
    let ran = session.run(a.duration, |report| {
        streamed.extend(report.streamed_after);
        since_arrival.extend(report.streamed_since_arrival);
        commanded.extend(report.commanded_after);
        for (code, message) in &report.statuses {
            eprintln!("navtwin live: STATUS {code}: {message}");
        }
        if let Some(c) = &report.command {
            println!("{}", c.to_json_line());
        }
        !signalled.load(Ordering::SeqCst)
    });
    if ran.is_ok() {
        let why = if signalled.load(Ordering::SeqCst) {
            "signal received"
        } else {
            "session over"
        };
        match session.halt(HALT_TIMEOUT) {
            Ok(after) => eprintln!(
                "navtwin live: {why}: robot stop acknowledged after {} ms",
                after.as_millis()
            ),
            Err(e) => eprintln!(
                "navtwin live: {why}: robot stop NOT acknowledged within {} s: {e}",
                HALT_TIMEOUT.as_secs()
            ),
        }
    }
    for (from, what, mut took) in [
        ("frame arrival", "tracked transforms to Slicer", streamed),
        ("frame arrival", "robot command", commanded),
        (
            "datagram arrival (kernel stamp)",
            "tracked transforms to Slicer",
            since_arrival,
        ),
    ] {
        if let Some(line) = latency_line(&mut took) {
            eprintln!("navtwin live: {from} → {what}: {line}");
        }
    }
    set_thread_observer(None);
    if let Some(r) = recording {
        r.finish()?;
    }
    ran?;
    Ok(())
}

/// p50 / p99 / p99.9 / max of step latencies, in µs, and how many; none when there are none.
fn latency_line(took: &mut [std::time::Duration]) -> Option<String> {
    if took.is_empty() {
        return None;
    }
    took.sort();
    let at = |q: f64| took[((took.len() - 1) as f64 * q).round() as usize].as_secs_f64() * 1e6;
    Some(format!(
        "p50 {:.0} µs, p99 {:.0} µs, p99.9 {:.0} µs, max {:.0} µs over {}",
        at(0.5),
        at(0.99),
        at(0.999),
        at(1.0),
        took.len()
    ))
}
