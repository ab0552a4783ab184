//! Event logs stamped on `CLOCK_MONOTONIC` for latency measured across processes: one text
//! line per event, `key monotonic_ns unix_ns`, the monotonic and wall-clock readings taken
//! just before the event (a datagram's `send_to`) or just after it (a request's `read`).
//! The Motive emulator logs each frame datagram it sends (key: the frame number,
//! [`natnet::EmulatorConfig::send_log`](crate::natnet::EmulatorConfig)), the KukaVarProxy
//! emulator each motion command's trigger it receives (key: the `COM_ACTION` value,
//! [`kukavarproxy::EmulatorConfig::command_log`](crate::kukavarproxy::EmulatorConfig)). A
//! peer that stamps the service's output on the same monotonic clock measures the live path
//! from outside the service (docs/latency.md, "From the datagram's send to the TRANSFORM's
//! receipt"); the wall-clock readings are what the service's OpenIGTLink timestamps are
//! compared with to tell which frame an output came from.
//!
//! The lines are buffered (1 MiB, about 25 000 lines: four minutes at 100 Hz) and written
//! when the buffer is full and when the log is finished, never between a clock reading and
//! its event, so logging costs a formatted line in memory per event.

use crate::clock::{monotonic_ns, unix_now};
use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

/// The writer's buffer.
const BUFFER_BYTES: usize = 1 << 20;

/// One event: its key and the two clocks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stamped {
    /// What the event was (a frame number, a `COM_ACTION` value).
    pub key: u64,
    /// `CLOCK_MONOTONIC` (ns), [`monotonic_ns`].
    pub monotonic_ns: u64,
    /// The wall clock (ns since the Unix epoch), read next to `monotonic_ns`.
    pub unix_ns: u64,
}

/// The two clock readings of an event.
#[derive(Debug, Clone, Copy)]
pub struct Stamp {
    monotonic_ns: u64,
    unix_ns: u64,
}

impl Stamp {
    /// Now: the wall clock first, so that the monotonic reading is the one nearest an event
    /// that follows.
    pub fn now() -> Self {
        let unix_ns = u64::try_from(unix_now().as_nanos()).unwrap_or(u64::MAX);
        Self {
            monotonic_ns: monotonic_ns(),
            unix_ns,
        }
    }
}

/// An open log.
#[derive(Debug)]
pub struct StampLog {
    writer: Option<BufWriter<File>>,
    path: PathBuf,
}

fn io_error(path: &Path, e: &std::io::Error) -> std::io::Error {
    std::io::Error::new(e.kind(), format!("stamp log {}: {e}", path.display()))
}

impl StampLog {
    /// Creates (truncates) the log at `path`; the error names it.
    pub fn create(path: &Path) -> std::io::Result<Self> {
        let file = File::create(path).map_err(|e| io_error(path, &e))?;
        Ok(Self {
            writer: Some(BufWriter::with_capacity(BUFFER_BYTES, file)),
            path: path.to_owned(),
        })
    }

    /// Records an event. A failed write is logged once and ends the log (the caller goes on).
    pub fn record(&mut self, key: u64, stamp: Stamp) {
        let Some(w) = &mut self.writer else {
            return;
        };
        if let Err(e) = writeln!(w, "{key} {} {}", stamp.monotonic_ns, stamp.unix_ns) {
            tracing::error!("{}; no more events are logged", io_error(&self.path, &e));
            self.writer = None;
        }
    }

    /// Writes out what is buffered.
    pub fn finish(mut self) {
        if let Some(Err(e)) = self.writer.take().map(|mut w| w.flush()) {
            tracing::error!("{}", io_error(&self.path, &e));
        }
    }
}

/// Reads a log, in the order written.
pub fn read_stamp_log(path: &Path) -> std::io::Result<Vec<Stamped>> {
    let file = File::open(path).map_err(|e| io_error(path, &e))?;
    let mut out = Vec::new();
    for (i, line) in BufReader::new(file).lines().enumerate() {
        let line = line.map_err(|e| io_error(path, &e))?;
        let fields: Option<Vec<u64>> = line
            .split_ascii_whitespace()
            .map(|f| f.parse().ok())
            .collect();
        let Some([key, monotonic_ns, unix_ns]) = fields.and_then(|f| <[u64; 3]>::try_from(f).ok())
        else {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!("stamp log {} line {}: not 3 numbers", path.display(), i + 1),
            ));
        };
        out.push(Stamped {
            key,
            monotonic_ns,
            unix_ns,
        });
    }
    Ok(out)
}
