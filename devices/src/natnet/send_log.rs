//! The Motive emulator's send log ([`EmulatorConfig::send_log`](super::EmulatorConfig)):
//! one text line per frame datagram streamed, `frame_number monotonic_ns unix_ns`, the
//! `CLOCK_MONOTONIC` and wall-clock readings taken just before the datagram's `send_to`.
//! A peer that stamps its receipt of the frame's OpenIGTLink TRANSFORMs on the same
//! monotonic clock measures the live path from outside the service (docs/latency.md,
//! "From the datagram's send to the TRANSFORM's receipt"); the wall-clock reading is what
//! the service's OpenIGTLink timestamps are compared with to tell which frame a TRANSFORM
//! came from.
//!
//! The lines are buffered (1 MiB, about 25 000 lines: four minutes at 100 Hz) and written
//! when the buffer is full and when the stream ends, never between a clock reading and its
//! datagram, so logging costs the stream a formatted line in memory per frame.

use super::error::NatNetError;
use crate::clock::{monotonic_ns, unix_now};
use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

/// The writer's buffer.
const BUFFER_BYTES: usize = 1 << 20;

/// One datagram sent: its frame and the two clocks just before `send_to`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SentFrame {
    /// The tracker frame's number (NatNet's frame number).
    pub frame_number: u64,
    /// `CLOCK_MONOTONIC` (ns), [`monotonic_ns`].
    pub monotonic_ns: u64,
    /// The wall clock (ns since the Unix epoch), read just before `monotonic_ns`.
    pub unix_ns: u64,
}

/// The two clock readings of a datagram about to be sent.
#[derive(Debug, Clone, Copy)]
pub(super) struct Stamp {
    monotonic_ns: u64,
    unix_ns: u64,
}

impl Stamp {
    /// Now: the wall clock first, so that the monotonic reading is the one nearest the send.
    pub(super) fn now() -> Self {
        let unix_ns = u64::try_from(unix_now().as_nanos()).unwrap_or(u64::MAX);
        Self {
            monotonic_ns: monotonic_ns(),
            unix_ns,
        }
    }
}

/// The open log of a streaming emulator.
#[derive(Debug)]
pub(super) struct SendLog {
    writer: Option<BufWriter<File>>,
    path: PathBuf,
}

fn io_error(path: &Path, e: &std::io::Error) -> NatNetError {
    NatNetError::Io {
        message: format!("send log {}: {e}", path.display()),
        kind: e.kind(),
    }
}

impl SendLog {
    /// Creates (truncates) the log at `path`.
    pub(super) fn create(path: &Path) -> Result<Self, NatNetError> {
        let file = File::create(path).map_err(|e| io_error(path, &e))?;
        Ok(Self {
            writer: Some(BufWriter::with_capacity(BUFFER_BYTES, file)),
            path: path.to_owned(),
        })
    }

    /// Records a datagram sent with this stamp. A failed write is logged once and ends the
    /// log (the stream goes on).
    pub(super) fn record(&mut self, frame_number: u64, stamp: Stamp) {
        let Some(w) = &mut self.writer else {
            return;
        };
        if let Err(e) = writeln!(w, "{frame_number} {} {}", stamp.monotonic_ns, stamp.unix_ns) {
            tracing::error!("{}; no more sends are logged", io_error(&self.path, &e));
            self.writer = None;
        }
    }

    /// Writes out what is buffered (the stream ended).
    pub(super) fn finish(mut self) {
        if let Some(Err(e)) = self.writer.take().map(|mut w| w.flush()) {
            tracing::error!("{}", io_error(&self.path, &e));
        }
    }
}

/// Reads a send log, in the order written.
pub fn read_send_log(path: &Path) -> Result<Vec<SentFrame>, NatNetError> {
    let file = File::open(path).map_err(|e| io_error(path, &e))?;
    let mut out = Vec::new();
    for (i, line) in BufReader::new(file).lines().enumerate() {
        let line = line.map_err(|e| io_error(path, &e))?;
        let fields: Vec<u64> = line
            .split_ascii_whitespace()
            .map(str::parse)
            .collect::<Result<_, _>>()
            .map_err(|_| NatNetError::Io {
                message: format!("send log {} line {}: not numbers", path.display(), i + 1),
                kind: std::io::ErrorKind::InvalidData,
            })?;
        let [frame_number, monotonic_ns, unix_ns] = fields[..] else {
            return Err(NatNetError::Io {
                message: format!(
                    "send log {} line {}: {} fields, not 3",
                    path.display(),
                    i + 1,
                    fields.len()
                ),
                kind: std::io::ErrorKind::InvalidData,
            });
        };
        out.push(SentFrame {
            frame_number,
            monotonic_ns,
            unix_ns,
        });
    }
    Ok(out)
}
