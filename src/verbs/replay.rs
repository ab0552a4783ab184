//! `navtwin replay FILE --config CONFIG [--expect COMMANDS]`: drives the navigation service
//! from a recording of `navtwin live --record` (the bytes its links received, decoded as
//! live; docs/recording.md), deterministically, with the configuration's settings and
//! calibration files; prints the commands as `navtwin live` does and, with `--expect`,
//! checks them against a saved list (the live session's stdout).

use super::{CliError, VerbResult};
use navtwin_devices::replay::Feed;
use navtwin_nav::LiveConfig;
use navtwin_nav::replay::replay;
use navtwin_nav::session::{load_calibration, recording_header, settings};
use std::path::{Path, PathBuf};

/// Arguments of `navtwin replay`.
#[derive(clap::Args)]
pub struct Args {
    /// The recording.
    file: PathBuf,
    /// The live configuration of the recorded session.
    #[arg(long)]
    config: PathBuf,
    /// The commands the live session printed (one JSON line each); any difference fails.
    #[arg(long)]
    expect: Option<PathBuf>,
}

/// Runs the verb.
pub fn run(a: Args) -> VerbResult {
    let cfg = super::live_config(&a.config)?;
    let calibration = load_calibration(&cfg)?;
    // A recorded simulated tracker went over the wire at the sim's 100 fps.
    let rate = cfg.devices.tracker.frame_rate_hz().unwrap_or(100.0);
    let feed = Feed::open(&a.file).map_err(navtwin_nav::LiveError::from)?;
    warn_of_changed_files(&feed, &cfg, &a.config)?;
    if let Some(offset) = feed.cut_at() {
        eprintln!("navtwin replay: last record (byte {offset}) cut short, dropped");
    }
    let replayed = replay(feed, calibration, settings(&cfg), rate)?;
    let lines: Vec<String> = replayed.commands.iter().map(|c| c.to_json_line()).collect();
    for l in &lines {
        println!("{l}");
    }
    if let Some(path) = a.expect {
        let text = std::fs::read_to_string(&path).map_err(|source| CliError::Io {
            path: path.display().to_string(),
            source,
        })?;
        let expected: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
        if expected != lines {
            let first = expected
                .iter()
                .zip(&lines)
                .position(|(e, l)| e != l)
                .unwrap_or(expected.len().min(lines.len()));
            return Err(CliError::Check(format!(
                "replay gave {} commands, {} expected; first difference at command {}",
                lines.len(),
                expected.len(),
                first + 1
            )));
        }
        eprintln!("navtwin replay: {} commands identical", lines.len());
    }
    Ok(())
}

/// Says on stderr which of the configuration and calibration files differ from the ones the
/// recorded session ran with (their SHA-256 in the recording's header): a replay with other
/// calibrations gives other commands.
fn warn_of_changed_files(feed: &Feed, cfg: &LiveConfig, config: &Path) -> VerbResult {
    let Some(recorded) = feed.header() else {
        return Ok(());
    };
    let now = recording_header(cfg, Some(config)).map_err(navtwin_nav::LiveError::from)?;
    for role in [
        "config",
        "environment",
        "reference",
        "stylus",
        "verification",
    ] {
        let (was, is) = (recorded.file(role), now.file(role));
        if was.map(|f| f.sha256_hex()) != is.map(|f| f.sha256_hex()) {
            let path = is.or(was).map_or("(none)", |f| f.path.as_str());
            eprintln!("navtwin replay: the {role} file {path} is not the one the session recorded");
        }
    }
    Ok(())
}
