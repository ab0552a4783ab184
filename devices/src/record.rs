//! Session recording: the exact bytes a live session receives (NatNet datagrams of the data
//! and command sockets, KukaVarProxy reply frames, OpenIGTLink messages with their header),
//! each with its receive time on one monotonic session clock, in one file; the outcome of a
//! device call that failed (no bytes to record); and a reader that iterates the file.
//!
//! The links deliver what they receive to a [`Tap`] before decoding it; a
//! [`SharedRecorder`] hands one tap to every link of a session. See `docs/recording.md`.
//!
//! Format (little-endian), version 4: the 8-byte magic `NAVTWREC`, a `u16` version (4);
//! the [`Header`] — `header_len: u32` (at most [`MAX_HEADER_BYTES`]), that many bytes
//! (navtwin's version, the wall-clock start, the SHA-256 of the configuration and
//! calibration files), a CRC-32 over length and bytes; then records
//! `channel: u8, t_ns: u64, length: u32, bytes, crc: u32`, the CRC-32 (ISO-HDLC, the zlib
//! one) over channel, time, length and bytes. Records are in the order the session consumed
//! them; `t_ns` is the receive time in ns since the recording started (an OpenIGTLink
//! message, received by a reader thread and consumed at the next poll, may be stamped
//! before the record preceding it). Lengths are at most [`MAX_RECORD_BYTES`].
//!
//! The reader checks every field, never trusts a length for an allocation, and stops at the
//! first bad record: a record whose CRC does not match is [`RecordError::Damaged`] (its
//! index, counting the records after the header from 0, and offset), a CRC-valid record
//! with a field no valid record has is [`RecordError::Corrupt`], a file ending inside a
//! record (a session killed while writing) is [`RecordError::Truncated`]. Version 4 added
//! the [`Channel::Clock`] records (the readings of the service's clock, [`ClockReading`]);
//! version 3 files, which have none, are read as before. Versions 1 and 2 (no CRCs, no
//! header) are refused as [`RecordError::Version`]. The recorder flushes and
//! `fsync`s a file when it finishes or is dropped.

use crc::{CRC_32_ISO_HDLC, Crc};
use navtwin_core::{DeviceError, DeviceErrorKind};
use sha2::{Digest, Sha256};
use std::io::{BufReader, BufWriter, ErrorKind, Read, Write};
use std::path::Path;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Instant;
use thiserror::Error;

/// File magic.
pub const MAGIC: [u8; 8] = *b"NAVTWREC";
/// Format version written (and the newest read).
pub const VERSION: u16 = 4;
/// The oldest format version read (3: the same records without [`Channel::Clock`]).
pub const OLDEST_VERSION: u16 = 3;
/// Largest record payload (bytes): above any NatNet packet or OpenIGTLink message we take.
pub const MAX_RECORD_BYTES: u32 = 16 << 20;
/// Largest header (bytes, without its length and CRC).
pub const MAX_HEADER_BYTES: u32 = 1 << 20;
/// Largest text field of the header (bytes of UTF-8): the version, a role, a path.
pub const MAX_HEADER_TEXT: usize = 4096;
/// Most files the header names.
pub const MAX_HEADER_FILES: usize = 64;
/// Bytes of a record before its payload: channel, time, length.
const RECORD_HEAD_LEN: u64 = 1 + 8 + 4;
/// Bytes of a record's CRC, after its payload.
const RECORD_CRC_LEN: u64 = 4;
/// Bytes of magic and version.
const PREAMBLE_LEN: u64 = 10;
/// The CRC of records and header: CRC-32/ISO-HDLC (zlib's, PNG's).
const CRC32: Crc<u32> = Crc::<u32>::new(&CRC_32_ISO_HDLC);

/// A file the recorded session started from, by its SHA-256.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FileDigest {
    /// What the file is to the session: `config`, `environment`, `reference`, `stylus`,
    /// `verification`.
    pub role: String,
    /// The path the session read it from (as configured, lossy UTF-8).
    pub path: String,
    /// SHA-256 of its bytes when the recording started.
    pub sha256: [u8; 32],
}

impl FileDigest {
    /// The digest of a file, `None` if it does not exist.
    pub fn of_file(role: &str, path: &Path) -> Result<Option<Self>, RecordError> {
        let mut file = match std::fs::File::open(path) {
            Ok(f) => f,
            Err(e) if e.kind() == ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(RecordError::Io(format!("{}: {e}", path.display()))),
        };
        let mut hasher = Sha256::new();
        let mut buf = [0u8; 8192];
        loop {
            match file.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => hasher.update(&buf[..n]),
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => return Err(RecordError::Io(format!("{}: {e}", path.display()))),
            }
        }
        Ok(Some(Self {
            role: role.to_owned(),
            path: path.to_string_lossy().into_owned(),
            sha256: hasher.finalize().into(),
        }))
    }

    /// The SHA-256 of bytes.
    pub fn of_bytes(role: &str, path: &str, bytes: &[u8]) -> Self {
        Self {
            role: role.to_owned(),
            path: path.to_owned(),
            sha256: Sha256::digest(bytes).into(),
        }
    }

    /// The SHA-256 in lower-case hex (as `sha256sum` prints it).
    pub fn sha256_hex(&self) -> String {
        sha256_hex(&self.sha256)
    }
}

/// A SHA-256 in lower-case hex (as `sha256sum` prints it): sha2's digest output, formatted
/// by its `LowerHex`.
pub fn sha256_hex(sha256: &[u8; 32]) -> String {
    format!("{:x}", sha2::digest::Output::<Sha256>::from(*sha256))
}

/// What a recording says about the session it is of: the first thing in the file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Header {
    /// navtwin's version (the recording program's `CARGO_PKG_VERSION`).
    pub navtwin_version: String,
    /// Wall-clock start: ns since the Unix epoch (0 if the clock is before it).
    pub started_unix_ns: u64,
    /// The configuration and calibration files that existed at the start.
    pub files: Vec<FileDigest>,
}

impl Header {
    /// A header stamped with the wall clock now.
    pub fn new(navtwin_version: &str, files: Vec<FileDigest>) -> Self {
        let started_unix_ns =
            u64::try_from(crate::clock::unix_now().as_nanos()).unwrap_or(u64::MAX);
        Self {
            navtwin_version: navtwin_version.to_owned(),
            started_unix_ns,
            files,
        }
    }

    /// The digest of the file of a role, if the header has one.
    pub fn file(&self, role: &str) -> Option<&FileDigest> {
        self.files.iter().find(|f| f.role == role)
    }

    /// The header's bytes (without length and CRC); refused if a field exceeds its bound.
    pub fn encode(&self) -> Result<Vec<u8>, RecordError> {
        fn text(out: &mut Vec<u8>, what: &str, s: &str) -> Result<(), RecordError> {
            let len = u16::try_from(s.len())
                .ok()
                .filter(|l| usize::from(*l) <= MAX_HEADER_TEXT)
                .ok_or_else(|| {
                    RecordError::BadHeader(format!(
                        "{what} of {} bytes exceeds {MAX_HEADER_TEXT}",
                        s.len()
                    ))
                })?;
            out.extend_from_slice(&len.to_le_bytes());
            out.extend_from_slice(s.as_bytes());
            Ok(())
        }
        let count = u16::try_from(self.files.len())
            .ok()
            .filter(|n| usize::from(*n) <= MAX_HEADER_FILES)
            .ok_or_else(|| {
                RecordError::BadHeader(format!(
                    "{} files exceed {MAX_HEADER_FILES}",
                    self.files.len()
                ))
            })?;
        let mut out = Vec::new();
        text(&mut out, "version", &self.navtwin_version)?;
        out.extend_from_slice(&self.started_unix_ns.to_le_bytes());
        out.extend_from_slice(&count.to_le_bytes());
        for f in &self.files {
            text(&mut out, "role", &f.role)?;
            text(&mut out, "path", &f.path)?;
            out.extend_from_slice(&f.sha256);
        }
        Ok(out)
    }

    /// Decodes the header's bytes: every field within its bound, nothing left over.
    pub fn decode(bytes: &[u8]) -> Result<Self, RecordError> {
        let mut c = Cursor(bytes);
        let navtwin_version = c.text("version")?;
        let started_unix_ns = u64::from_le_bytes(c.array("start time")?);
        let count = usize::from(u16::from_le_bytes(c.array("file count")?));
        if count > MAX_HEADER_FILES {
            return Err(RecordError::BadHeader(format!(
                "{count} files above {MAX_HEADER_FILES}"
            )));
        }
        let mut files = Vec::with_capacity(count);
        for _ in 0..count {
            let role = c.text("role")?;
            let path = c.text("path")?;
            let sha256 = c.array("SHA-256")?;
            files.push(FileDigest { role, path, sha256 });
        }
        if !c.0.is_empty() {
            return Err(RecordError::BadHeader(format!(
                "{} bytes after the last field",
                c.0.len()
            )));
        }
        Ok(Self {
            navtwin_version,
            started_unix_ns,
            files,
        })
    }
}

/// The unread part of a header.
struct Cursor<'a>(&'a [u8]);

impl<'a> Cursor<'a> {
    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], RecordError> {
        if self.0.len() < n {
            return Err(RecordError::BadHeader(format!(
                "{what} runs past the header"
            )));
        }
        let (head, tail) = self.0.split_at(n);
        self.0 = tail;
        Ok(head)
    }

    fn array<const N: usize>(&mut self, what: &str) -> Result<[u8; N], RecordError> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N, what)?);
        Ok(a)
    }

    fn text(&mut self, what: &str) -> Result<String, RecordError> {
        let len = usize::from(u16::from_le_bytes(self.array(what)?));
        if len > MAX_HEADER_TEXT {
            return Err(RecordError::BadHeader(format!(
                "{what} of {len} bytes above {MAX_HEADER_TEXT}"
            )));
        }
        std::str::from_utf8(self.take(len, what)?)
            .map(str::to_owned)
            .map_err(|_| RecordError::BadHeader(format!("{what} is not UTF-8")))
    }
}

/// What a record holds: bytes received on one link, or a failed device call.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Channel {
    /// A datagram received on the NatNet data socket (frames, model definitions).
    NatNetData,
    /// A datagram from Motive received on the NatNet command socket (ping response, model
    /// definitions).
    NatNetCommand,
    /// A complete KukaVarProxy reply frame.
    KukaVarProxy,
    /// A complete OpenIGTLink message (header, extended header, body) as received.
    OpenIgtLink,
    /// A device call that failed, as [`Failure::encode`] writes it.
    Failure,
    /// A reading of the service's clock, as [`ClockReading::encode`] writes it (version 4).
    Clock,
}

impl Channel {
    const ALL: [Self; 6] = [
        Self::NatNetData,
        Self::NatNetCommand,
        Self::KukaVarProxy,
        Self::OpenIgtLink,
        Self::Failure,
        Self::Clock,
    ];

    /// The tag byte in the file (1–6).
    pub fn tag(self) -> u8 {
        match self {
            Self::NatNetData => 1,
            Self::NatNetCommand => 2,
            Self::KukaVarProxy => 3,
            Self::OpenIgtLink => 4,
            Self::Failure => 5,
            Self::Clock => 6,
        }
    }

    /// The channel of a tag byte, if it is one.
    pub fn from_tag(tag: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.tag() == tag)
    }
}

/// A receive tap: called with the channel, the receive time and the exact bytes received,
/// before they are decoded. Cloned into every link of a session; links without one pay
/// nothing.
pub type Tap = Arc<dyn Fn(Channel, Instant, &[u8]) + Send + Sync>;

/// The device whose call failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Device {
    /// The tracker (`next_frame`).
    Tracker,
    /// The robot (`state`, `command`, `stop`).
    Robot,
    /// The Slicer link (`poll`).
    Slicer,
}

/// A failed device call: the payload of a [`Channel::Failure`] record, `device: u8`
/// (1 tracker, 2 robot, 3 Slicer), `kind: u8` (the [`DeviceErrorKind`], 1–6 in
/// declaration order), then the error's context in UTF-8. The operating-system error kind
/// ([`DeviceError::io_kind`]) is not recorded: a replayed failure has none (the service
/// decides by the class alone).
#[derive(Debug, Clone, PartialEq)]
pub struct Failure {
    /// Which device.
    pub device: Device,
    /// What it returned.
    pub error: DeviceError,
}

impl Failure {
    /// The record payload.
    pub fn encode(&self) -> Vec<u8> {
        let device = match self.device {
            Device::Tracker => 1,
            Device::Robot => 2,
            Device::Slicer => 3,
        };
        let kind = match self.error.kind() {
            DeviceErrorKind::Timeout => 1,
            DeviceErrorKind::Disconnected => 2,
            DeviceErrorKind::Protocol => 3,
            DeviceErrorKind::Refused => 4,
            DeviceErrorKind::Stale => 5,
            DeviceErrorKind::Io => 6,
        };
        let text = self.error.context();
        let mut out = Vec::with_capacity(2 + text.len());
        out.extend_from_slice(&[device, kind]);
        out.extend_from_slice(text.as_bytes());
        out
    }

    /// Decodes a payload; `None` if it is not one.
    pub fn decode(bytes: &[u8]) -> Option<Self> {
        let (&[device, kind], text) = bytes.split_first_chunk::<2>()?;
        let device = match device {
            1 => Device::Tracker,
            2 => Device::Robot,
            3 => Device::Slicer,
            _ => return None,
        };
        let text = std::str::from_utf8(text).ok()?.to_owned();
        let kind = match kind {
            1 => DeviceErrorKind::Timeout,
            2 => DeviceErrorKind::Disconnected,
            3 => DeviceErrorKind::Protocol,
            4 => DeviceErrorKind::Refused,
            5 => DeviceErrorKind::Stale,
            6 => DeviceErrorKind::Io,
            _ => return None,
        };
        Some(Self {
            device,
            error: DeviceError::new(kind, text),
        })
    }
}

/// One reading of the service's clock (`navtwin_core::Clock`): the payload of a
/// [`Channel::Clock`] record, `kind: u8` (1 monotonic, 2 Unix), then the seconds read as an
/// `f64` (9 bytes).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ClockReading {
    /// `Clock::monotonic_s`.
    Monotonic(f64),
    /// `Clock::unix_s`.
    Unix(f64),
}

impl ClockReading {
    /// The record payload.
    pub fn encode(&self) -> [u8; 9] {
        let (kind, s) = match *self {
            Self::Monotonic(s) => (1, s),
            Self::Unix(s) => (2, s),
        };
        let mut out = [0u8; 9];
        out[0] = kind;
        out[1..].copy_from_slice(&s.to_le_bytes());
        out
    }

    /// Decodes a payload; `None` if it is not one (a non-finite reading is not one).
    pub fn decode(bytes: &[u8]) -> Option<Self> {
        let (&[kind], rest) = bytes.split_first_chunk::<1>()?;
        let s = f64::from_le_bytes(rest.try_into().ok()?);
        if !s.is_finite() {
            return None;
        }
        match kind {
            1 => Some(Self::Monotonic(s)),
            2 => Some(Self::Unix(s)),
            _ => None,
        }
    }
}

/// One recorded message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Record {
    /// What it is.
    pub channel: Channel,
    /// When it was received: ns since the recording started (monotonic clock).
    pub t_ns: u64,
    /// The bytes exactly as received (a [`Failure`] payload for [`Channel::Failure`]).
    pub bytes: Vec<u8>,
}

/// Why a recording could not be written or read.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum RecordError {
    /// An operating-system I/O error.
    #[error("i/o: {0}")]
    Io(String),
    /// Not a navtwin recording.
    #[error("not a navtwin recording (bad magic)")]
    BadMagic,
    /// A version this reader does not read (1 and 2 have no CRCs: record again).
    #[error("recording format version {0}, this reader reads versions {OLDEST_VERSION}-{VERSION}")]
    Version(u16),
    /// The header's CRC does not match: the file is damaged.
    #[error("damaged header (CRC mismatch)")]
    HeaderDamaged,
    /// A header field out of its bounds (read or written).
    #[error("bad header: {0}")]
    BadHeader(String),
    /// The file ends inside the header or a record: a torn end.
    #[error("truncated record at byte {offset}")]
    Truncated {
        /// File offset of the record (of the header: 10).
        offset: u64,
    },
    /// A record whose CRC does not match its bytes: the file is damaged.
    #[error("damaged record {index} at byte {offset} (CRC mismatch)")]
    Damaged {
        /// Index of the record (the first after the header is 0).
        index: u64,
        /// File offset of the record.
        offset: u64,
    },
    /// A field that no valid record has.
    #[error("corrupt record {index} at byte {offset}: {detail}")]
    Corrupt {
        /// Index of the record (the first after the header is 0).
        index: u64,
        /// File offset of the record.
        offset: u64,
        /// What is wrong.
        detail: String,
    },
    /// A payload the format does not allow (too long).
    #[error("record of {0} bytes exceeds the maximum {MAX_RECORD_BYTES}")]
    TooLong(usize),
}

impl From<std::io::Error> for RecordError {
    fn from(e: std::io::Error) -> Self {
        Self::Io(e.to_string())
    }
}

/// Makes what a writer holds durable (`fsync`).
type SyncFn<W> = fn(&mut W) -> std::io::Result<()>;

/// Writes a recording. Finishing or dropping it flushes, and `fsync`s a file.
pub struct Recorder<W: Write> {
    /// `None` only once finished.
    out: Option<W>,
    sync: Option<SyncFn<W>>,
    start: Instant,
}

impl Recorder<BufWriter<std::fs::File>> {
    /// Creates (truncates) a recording file with a header.
    pub fn create(path: &Path, header: &Header) -> Result<Self, RecordError> {
        let mut r = Self::with_header(BufWriter::new(std::fs::File::create(path)?), header)?;
        r.sync = Some(|w| w.get_ref().sync_all());
        Ok(r)
    }
}

impl<W: Write> Recorder<W> {
    /// Starts a recording on a writer with a header of this crate's version, no files and
    /// the wall clock now (tests, fuzzing); the session clock starts now.
    pub fn new(out: W) -> Result<Self, RecordError> {
        Self::with_header(out, &Header::new(env!("CARGO_PKG_VERSION"), Vec::new()))
    }

    /// Starts a recording on a writer (writes magic, version and header); the session clock
    /// starts now.
    pub fn with_header(mut out: W, header: &Header) -> Result<Self, RecordError> {
        let bytes = header.encode()?;
        let len = u32::try_from(bytes.len())
            .ok()
            .filter(|l| *l <= MAX_HEADER_BYTES)
            .ok_or_else(|| {
                RecordError::BadHeader(format!("{} bytes exceed {MAX_HEADER_BYTES}", bytes.len()))
            })?;
        let mut crc = CRC32.digest();
        crc.update(&len.to_le_bytes());
        crc.update(&bytes);
        out.write_all(&MAGIC)?;
        out.write_all(&VERSION.to_le_bytes())?;
        out.write_all(&len.to_le_bytes())?;
        out.write_all(&bytes)?;
        out.write_all(&crc.finalize().to_le_bytes())?;
        Ok(Self {
            out: Some(out),
            sync: None,
            start: Instant::now(),
        })
    }

    fn out(&mut self) -> Result<&mut W, RecordError> {
        self.out
            .as_mut()
            .ok_or_else(|| RecordError::Io("recording already finished".into()))
    }

    /// Records bytes received at `at` (an instant before the start counts as 0).
    pub fn record(
        &mut self,
        channel: Channel,
        at: Instant,
        bytes: &[u8],
    ) -> Result<(), RecordError> {
        let t =
            u64::try_from(at.saturating_duration_since(self.start).as_nanos()).unwrap_or(u64::MAX);
        self.record_at(channel, t, bytes)
    }

    /// Records bytes with an explicit timestamp (ns since the start).
    pub fn record_at(
        &mut self,
        channel: Channel,
        t_ns: u64,
        bytes: &[u8],
    ) -> Result<(), RecordError> {
        let len = u32::try_from(bytes.len())
            .ok()
            .filter(|l| *l <= MAX_RECORD_BYTES)
            .ok_or(RecordError::TooLong(bytes.len()))?;
        let mut head = [0u8; RECORD_HEAD_LEN as usize];
        head[0] = channel.tag();
        head[1..9].copy_from_slice(&t_ns.to_le_bytes());
        head[9..].copy_from_slice(&len.to_le_bytes());
        let mut crc = CRC32.digest();
        crc.update(&head);
        crc.update(bytes);
        let out = self.out()?;
        out.write_all(&head)?;
        out.write_all(bytes)?;
        out.write_all(&crc.finalize().to_le_bytes())?;
        Ok(())
    }

    /// Flushes buffered records (to the operating system; see [`Recorder::sync`]).
    pub fn flush(&mut self) -> Result<(), RecordError> {
        Ok(self.out()?.flush()?)
    }

    /// Flushes buffered records and, for a file, `fsync`s it.
    pub fn sync(&mut self) -> Result<(), RecordError> {
        let sync = self.sync;
        let out = self.out()?;
        out.flush()?;
        if let Some(sync) = sync {
            sync(out)?;
        }
        Ok(())
    }

    /// Flushes, `fsync`s a file, and returns the writer.
    pub fn finish(mut self) -> Result<W, RecordError> {
        self.sync()?;
        self.out
            .take()
            .ok_or_else(|| RecordError::Io("recording already finished".into()))
    }
}

impl<W: Write> Drop for Recorder<W> {
    fn drop(&mut self) {
        if self.out.is_some()
            && let Err(e) = self.sync()
        {
            tracing::warn!("recording not saved on close: {e}");
        }
    }
}

/// A recorder shared by the links of one session (each link gets a clone of
/// [`SharedRecorder::tap`]).
///
/// A failed write never disturbs the link that delivered the message: the recorder keeps
/// the first error for [`SharedRecorder::take_error`] and drops the message.
pub struct SharedRecorder<W: Write + Send> {
    inner: Arc<Mutex<(Recorder<W>, Option<RecordError>)>>,
}

impl<W: Write + Send> Clone for SharedRecorder<W> {
    fn clone(&self) -> Self {
        Self {
            inner: Arc::clone(&self.inner),
        }
    }
}

impl<W: Write + Send + 'static> SharedRecorder<W> {
    /// Shares a recorder.
    pub fn new(recorder: Recorder<W>) -> Self {
        Self {
            inner: Arc::new(Mutex::new((recorder, None))),
        }
    }

    fn lock(&self) -> MutexGuard<'_, (Recorder<W>, Option<RecordError>)> {
        navtwin_core::sync::lock(&self.inner)
    }

    /// Records bytes received at `at`.
    pub fn record(&self, channel: Channel, at: Instant, bytes: &[u8]) {
        let mut guard = self.lock();
        let (rec, error) = &mut *guard;
        if let Err(e) = rec.record(channel, at, bytes) {
            error.get_or_insert(e);
        }
    }

    /// A tap recording everything it is given.
    pub fn tap(&self) -> Tap {
        let shared = self.clone();
        Arc::new(move |channel, at, bytes| shared.record(channel, at, bytes))
    }

    /// The first error since the last call, if any.
    pub fn take_error(&self) -> Option<RecordError> {
        self.lock().1.take()
    }

    /// Flushes buffered records.
    pub fn flush(&self) -> Result<(), RecordError> {
        self.lock().0.flush()
    }

    /// Flushes buffered records and, for a file, `fsync`s it.
    pub fn sync(&self) -> Result<(), RecordError> {
        self.lock().0.sync()
    }

    /// The recorder back, once every other handle and tap is dropped (else `None`).
    pub fn into_recorder(self) -> Option<Recorder<W>> {
        let mutex = Arc::into_inner(self.inner)?;
        Some(navtwin_core::sync::into_inner(mutex).0)
    }
}

/// Iterates the records of a recording; stops after the first error.
pub struct RecordReader<R: Read> {
    input: R,
    header: Header,
    offset: u64,
    index: u64,
    done: bool,
}

impl RecordReader<BufReader<std::fs::File>> {
    /// Opens a recording file and reads its header.
    pub fn open(path: &Path) -> Result<Self, RecordError> {
        Self::new(BufReader::new(std::fs::File::open(path)?))
    }
}

/// Reads exactly `buf.len()` bytes; `Ok(false)` if the input ended before the first byte.
fn read_full<R: Read>(input: &mut R, buf: &mut [u8], offset: u64) -> Result<bool, RecordError> {
    let mut got = 0;
    while got < buf.len() {
        match input.read(&mut buf[got..]) {
            Ok(0) if got == 0 => return Ok(false),
            Ok(0) => return Err(RecordError::Truncated { offset }),
            Ok(n) => got += n,
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => return Err(e.into()),
        }
    }
    Ok(true)
}

/// Reads exactly `n` bytes, allocating only as they arrive (so a length cannot allocate).
fn read_exact_grown<R: Read>(input: &mut R, n: u32, offset: u64) -> Result<Vec<u8>, RecordError> {
    let mut bytes = Vec::new();
    input.take(u64::from(n)).read_to_end(&mut bytes)?;
    if bytes.len() as u64 != u64::from(n) {
        return Err(RecordError::Truncated { offset });
    }
    Ok(bytes)
}

impl<R: Read> RecordReader<R> {
    /// Reads and checks magic, version and header.
    pub fn new(mut input: R) -> Result<Self, RecordError> {
        let mut preamble = [0u8; PREAMBLE_LEN as usize];
        match read_full(&mut input, &mut preamble, 0) {
            Ok(true) if preamble[..8] == MAGIC => {}
            Ok(_) | Err(RecordError::Truncated { .. }) => return Err(RecordError::BadMagic),
            Err(e) => return Err(e),
        }
        let version = u16::from_le_bytes([preamble[8], preamble[9]]);
        if !(OLDEST_VERSION..=VERSION).contains(&version) {
            return Err(RecordError::Version(version));
        }
        let truncated = RecordError::Truncated {
            offset: PREAMBLE_LEN,
        };
        let mut len = [0u8; 4];
        if !read_full(&mut input, &mut len, PREAMBLE_LEN)? {
            return Err(truncated);
        }
        let n = u32::from_le_bytes(len);
        if n > MAX_HEADER_BYTES {
            return Err(RecordError::BadHeader(format!(
                "length {n} above {MAX_HEADER_BYTES}"
            )));
        }
        let bytes = read_exact_grown(&mut input, n, PREAMBLE_LEN)?;
        let mut crc = [0u8; 4];
        if !read_full(&mut input, &mut crc, PREAMBLE_LEN)? {
            return Err(truncated);
        }
        let mut digest = CRC32.digest();
        digest.update(&len);
        digest.update(&bytes);
        if digest.finalize() != u32::from_le_bytes(crc) {
            return Err(RecordError::HeaderDamaged);
        }
        let header = Header::decode(&bytes)?;
        Ok(Self {
            input,
            header,
            offset: PREAMBLE_LEN + 4 + u64::from(n) + 4,
            index: 0,
            done: false,
        })
    }

    /// The recording's header.
    pub fn header(&self) -> &Header {
        &self.header
    }

    fn next_record(&mut self) -> Result<Option<Record>, RecordError> {
        let (offset, index) = (self.offset, self.index);
        let mut head = [0u8; RECORD_HEAD_LEN as usize];
        if !read_full(&mut self.input, &mut head, offset)? {
            return Ok(None);
        }
        let corrupt = |detail: String| RecordError::Corrupt {
            index,
            offset,
            detail,
        };
        let [tag, rest @ ..] = head;
        let mut t = [0u8; 8];
        t.copy_from_slice(&rest[..8]);
        let mut l = [0u8; 4];
        l.copy_from_slice(&rest[8..]);
        let (t_ns, len) = (u64::from_le_bytes(t), u32::from_le_bytes(l));
        if len > MAX_RECORD_BYTES {
            return Err(corrupt(format!("length {len} above {MAX_RECORD_BYTES}")));
        }
        let bytes = read_exact_grown(&mut self.input, len, offset)?;
        let mut crc = [0u8; 4];
        if !read_full(&mut self.input, &mut crc, offset)? {
            return Err(RecordError::Truncated { offset });
        }
        let mut digest = CRC32.digest();
        digest.update(&head);
        digest.update(&bytes);
        if digest.finalize() != u32::from_le_bytes(crc) {
            return Err(RecordError::Damaged { index, offset });
        }
        let channel =
            Channel::from_tag(tag).ok_or_else(|| corrupt(format!("channel tag {tag}")))?;
        if channel == Channel::Failure && Failure::decode(&bytes).is_none() {
            return Err(corrupt("malformed failure record".into()));
        }
        if channel == Channel::Clock && ClockReading::decode(&bytes).is_none() {
            return Err(corrupt("malformed clock record".into()));
        }
        self.offset += RECORD_HEAD_LEN + u64::from(len) + RECORD_CRC_LEN;
        self.index += 1;
        Ok(Some(Record {
            channel,
            t_ns,
            bytes,
        }))
    }
}

impl<R: Read> Iterator for RecordReader<R> {
    type Item = Result<Record, RecordError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        let r = self.next_record().transpose();
        if !matches!(r, Some(Ok(_))) {
            self.done = true;
        }
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn failure() -> Vec<u8> {
        Failure {
            device: Device::Robot,
            error: DeviceError::refused("busy"),
        }
        .encode()
    }

    fn header() -> Header {
        Header {
            navtwin_version: "0.1.0".into(),
            started_unix_ns: 1_700_000_000_123_456_789,
            files: vec![
                FileDigest::of_bytes("config", "live.toml", b"[devices]\n"),
                FileDigest::of_bytes("stylus", "cal/stylus_calib_trans.csv", b"1,0,0,0\n"),
            ],
        }
    }

    const PAYLOADS: [usize; 4] = [3, 0, 70, 6];

    fn sample() -> Vec<u8> {
        let mut rec = Recorder::with_header(Vec::new(), &header()).unwrap();
        rec.record_at(Channel::NatNetData, 10, &[1, 2, 3]).unwrap();
        rec.record_at(Channel::KukaVarProxy, 20, b"").unwrap();
        rec.record_at(Channel::OpenIgtLink, 5, &[9; 70]).unwrap();
        rec.record_at(Channel::Failure, 30, &failure()).unwrap();
        rec.finish().unwrap()
    }

    /// Offsets of the record boundaries of `sample()` (the first is the end of the header).
    fn boundaries() -> Vec<usize> {
        let first = PREAMBLE_LEN as usize + 4 + header().encode().unwrap().len() + 4;
        let mut b = vec![first];
        for p in PAYLOADS {
            b.push(b[b.len() - 1] + 13 + p + 4);
        }
        b
    }

    #[test]
    fn round_trips_in_order_with_receive_times_and_the_header() {
        let file = sample();
        assert_eq!(boundaries().last(), Some(&file.len()));
        let reader = RecordReader::new(file.as_slice()).unwrap();
        assert_eq!(reader.header(), &header());
        let records: Vec<Record> = reader.collect::<Result<_, _>>().unwrap();
        assert_eq!(records.len(), 4);
        assert_eq!(records[0].bytes, [1, 2, 3]);
        assert_eq!(records[1].channel, Channel::KukaVarProxy);
        assert!(records[1].bytes.is_empty());
        // Consumption order is kept even when a receive time is earlier.
        assert_eq!(records[2].t_ns, 5);
        assert_eq!(records[2].bytes.len(), 70);
        assert_eq!(
            Failure::decode(&records[3].bytes),
            Some(Failure {
                device: Device::Robot,
                error: DeviceError::refused("busy"),
            })
        );
    }

    #[test]
    fn the_record_crc_is_crc32_iso_hdlc_of_channel_time_length_and_bytes() {
        let file = sample();
        let b = boundaries();
        let first = &file[b[0]..b[1]];
        assert_eq!(
            u32::from_le_bytes(first[first.len() - 4..].try_into().unwrap()),
            crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC).checksum(&first[..first.len() - 4])
        );
        // The zlib CRC-32 check value.
        assert_eq!(CRC32.checksum(b"123456789"), 0xCBF4_3926);
    }

    #[test]
    fn header_digests_hash_files_and_skip_missing_ones() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.csv");
        std::fs::write(&path, b"abc").unwrap();
        let d = FileDigest::of_file("reference", &path).unwrap().unwrap();
        assert_eq!(
            d.sha256_hex(),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
        assert_eq!(d, FileDigest::of_bytes("reference", &d.path, b"abc"));
        assert_eq!(
            FileDigest::of_file("stylus", &dir.path().join("none")).unwrap(),
            None
        );
        let h = Header::new("9.9.9", vec![d.clone()]);
        assert!(h.started_unix_ns > 1_600_000_000_000_000_000);
        assert_eq!(h.file("reference"), Some(&d));
        assert_eq!(Header::decode(&h.encode().unwrap()), Ok(h));
    }

    #[test]
    fn shared_taps_interleave_into_one_file_on_one_clock() {
        let shared = SharedRecorder::new(Recorder::new(Vec::new()).unwrap());
        let natnet = shared.tap();
        let kvp = shared.tap();
        let t = std::thread::spawn(move || {
            (0..50u8).for_each(|i| natnet(Channel::NatNetData, Instant::now(), &[i]));
        });
        (0..50u8).for_each(|i| kvp(Channel::KukaVarProxy, Instant::now(), &[i, i]));
        t.join().unwrap();
        assert!(shared.take_error().is_none());
        assert!(shared.sync().is_ok());
        assert!(
            shared.clone().into_recorder().is_none(),
            "a tap is still alive"
        );
        drop(kvp);
        let bytes = shared.into_recorder().unwrap().finish().unwrap();
        let reader = RecordReader::new(bytes.as_slice()).unwrap();
        assert_eq!(reader.header().navtwin_version, env!("CARGO_PKG_VERSION"));
        let records: Vec<Record> = reader.collect::<Result<_, _>>().unwrap();
        let count = |c: Channel| records.iter().filter(|r| r.channel == c).count();
        assert_eq!(
            (count(Channel::NatNetData), count(Channel::KukaVarProxy)),
            (50, 50)
        );
        // Each link's records are in its own receive order on the one clock.
        for c in [Channel::NatNetData, Channel::KukaVarProxy] {
            let times: Vec<u64> = records
                .iter()
                .filter(|r| r.channel == c)
                .map(|r| r.t_ns)
                .collect();
            assert!(times.windows(2).all(|w| w[0] <= w[1]), "{c:?}");
        }
    }

    #[test]
    fn every_truncation_is_truncated_and_every_flipped_bit_refused() {
        let full = sample();
        let cuts = boundaries();
        for cut in 0..full.len() {
            let reader = RecordReader::new(&full[..cut]);
            if cut < PREAMBLE_LEN as usize {
                assert_eq!(reader.err(), Some(RecordError::BadMagic), "cut {cut}");
                continue;
            }
            if cut < cuts[0] {
                assert_eq!(
                    reader.err(),
                    Some(RecordError::Truncated { offset: 10 }),
                    "cut {cut}"
                );
                continue;
            }
            let results: Vec<_> = reader.unwrap().collect();
            let whole = cuts.iter().filter(|&&b| b <= cut).count() - 1;
            assert!(results[..whole].iter().all(Result::is_ok), "cut {cut}");
            if cuts.contains(&cut) {
                assert_eq!(results.len(), whole, "cut {cut}");
            } else {
                let offset = cuts[whole] as u64;
                assert_eq!(
                    results[whole..],
                    [Err(RecordError::Truncated { offset })],
                    "cut {cut}"
                );
            }
        }
        // A flipped bit anywhere after the version refuses the header or a record; never
        // a torn end, never a record read differently.
        for byte in PREAMBLE_LEN as usize..full.len() {
            for bit in 0..8 {
                let mut v = full.clone();
                v[byte] ^= 1 << bit;
                let Ok(reader) = RecordReader::new(v.as_slice()) else {
                    assert!(byte < cuts[0], "byte {byte} bit {bit}");
                    continue;
                };
                let k = cuts.iter().rposition(|&b| b <= byte).unwrap();
                let results: Vec<_> = reader.collect();
                assert!(results[..k].iter().all(Result::is_ok));
                match &results[k] {
                    Err(RecordError::Damaged { index, offset }) => {
                        assert_eq!((*index, *offset), (k as u64, cuts[k] as u64));
                    }
                    // A length flipped above the limit, or far enough to end past the file.
                    Err(RecordError::Corrupt { index, .. }) => assert_eq!(*index, k as u64),
                    Err(RecordError::Truncated { offset }) => {
                        assert_eq!(*offset, cuts[k] as u64);
                        assert!((9..13).contains(&(byte - cuts[k])), "byte {byte}");
                    }
                    other => panic!("byte {byte} bit {bit}: {other:?}"),
                }
            }
        }
    }

    #[test]
    fn refuses_bad_headers_tags_lengths_and_failures() {
        let mut v = sample();
        v[8] = 2;
        assert_eq!(
            RecordReader::new(v.as_slice()).err(),
            Some(RecordError::Version(2))
        );
        let mut v = sample();
        v[20] ^= 0x40;
        assert_eq!(
            RecordReader::new(v.as_slice()).err(),
            Some(RecordError::HeaderDamaged)
        );
        let mut v = sample();
        v[10..14].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(matches!(
            RecordReader::new(v.as_slice()),
            Err(RecordError::BadHeader(_))
        ));
        let b = boundaries();
        // A CRC-valid record with an unknown tag (a newer writer) is corrupt, not damaged.
        let mut w = Recorder::with_header(Vec::new(), &header()).unwrap();
        w.record_at(Channel::NatNetData, 1, &[1]).unwrap();
        let mut v = w.finish().unwrap();
        v[b[0]] = 7;
        let crc = CRC32.checksum(&v[b[0]..v.len() - 4]);
        let n = v.len();
        v[n - 4..].copy_from_slice(&crc.to_le_bytes());
        let first = RecordReader::new(v.as_slice()).unwrap().next().unwrap();
        assert!(matches!(
            first,
            Err(RecordError::Corrupt { index: 0, offset, .. }) if offset == b[0] as u64
        ));
        let mut v = sample();
        v[b[1] + 9..b[1] + 13].copy_from_slice(&u32::MAX.to_le_bytes());
        let second = RecordReader::new(v.as_slice()).unwrap().nth(1).unwrap();
        assert!(matches!(second, Err(RecordError::Corrupt { index: 1, .. })));
        // A malformed failure payload written with a valid CRC.
        let mut w = Recorder::with_header(Vec::new(), &header()).unwrap();
        w.record_at(Channel::Failure, 1, &[2, 9]).unwrap();
        let v = w.finish().unwrap();
        assert!(matches!(
            RecordReader::new(v.as_slice()).unwrap().next(),
            Some(Err(RecordError::Corrupt { index: 0, .. }))
        ));
    }

    #[test]
    fn header_fields_out_of_bounds_are_refused_both_ways() {
        let mut h = header();
        h.navtwin_version = "x".repeat(MAX_HEADER_TEXT + 1);
        assert!(matches!(
            Recorder::with_header(Vec::new(), &h),
            Err(RecordError::BadHeader(_))
        ));
        let mut h = header();
        h.files = vec![h.files[0].clone(); MAX_HEADER_FILES + 1];
        assert!(matches!(h.encode(), Err(RecordError::BadHeader(_))));
        let bytes = header().encode().unwrap();
        for cut in 0..bytes.len() {
            assert!(Header::decode(&bytes[..cut]).is_err(), "cut {cut}");
        }
        let mut long = bytes.clone();
        long.push(0);
        assert!(Header::decode(&long).is_err());
        let mut not_utf8 = bytes;
        not_utf8[2] = 0xff;
        assert!(Header::decode(&not_utf8).is_err());
    }

    #[test]
    fn a_finished_file_recorder_is_on_disk() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.navtwrec");
        let mut w = Recorder::create(&path, &header()).unwrap();
        w.record_at(Channel::NatNetData, 1, &[1, 2]).unwrap();
        drop(w); // dropped, not finished: flushed and synced all the same
        let reader = RecordReader::open(&path).unwrap();
        assert_eq!(reader.header(), &header());
        assert_eq!(reader.count(), 1);
    }

    #[test]
    fn failures_of_every_kind_round_trip() {
        let errors = [
            DeviceError::timeout("a"),
            DeviceError::disconnected("b"),
            DeviceError::protocol("c"),
            DeviceError::refused("d"),
            DeviceError::stale("é"),
            DeviceError::new(DeviceErrorKind::Io, String::new()),
        ];
        for (device, error) in [Device::Tracker, Device::Robot, Device::Slicer]
            .into_iter()
            .zip(errors.iter().cycle().cloned())
            .chain(errors.iter().cloned().map(|e| (Device::Robot, e)))
        {
            let f = Failure { device, error };
            assert_eq!(Failure::decode(&f.encode()), Some(f));
        }
        assert_eq!(Failure::decode(&[1]), None);
        assert_eq!(Failure::decode(&[1, 1, 0xff]), None);
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

        #[test]
        fn arbitrary_bytes_never_panic(
            tail in proptest::collection::vec(any::<u8>(), 0..512),
            valid_header in any::<bool>(),
        ) {
            let mut file = if valid_header {
                Recorder::new(Vec::new()).unwrap().finish().unwrap()
            } else {
                let mut f = MAGIC.to_vec();
                f.extend_from_slice(&VERSION.to_le_bytes());
                f
            };
            file.extend_from_slice(&tail);
            let Ok(reader) = RecordReader::new(file.as_slice()) else {
                return Ok(());
            };
            let mut consumed = reader.offset;
            for r in reader {
                match r {
                    Ok(rec) => {
                        consumed += RECORD_HEAD_LEN + rec.bytes.len() as u64 + RECORD_CRC_LEN;
                    }
                    Err(_) => break,
                }
            }
            prop_assert!(consumed <= file.len() as u64);
        }

        #[test]
        fn arbitrary_records_round_trip(
            recs in proptest::collection::vec(
                (1u8..=4, any::<u64>(), proptest::collection::vec(any::<u8>(), 0..64)),
                0..20,
            )
        ) {
            let mut w = Recorder::new(Vec::new()).unwrap();
            for (tag, t, bytes) in &recs {
                w.record_at(Channel::from_tag(*tag).unwrap(), *t, bytes).unwrap();
            }
            let file = w.finish().unwrap();
            let back: Vec<Record> = RecordReader::new(file.as_slice())
                .unwrap()
                .collect::<Result<_, _>>()
                .unwrap();
            prop_assert_eq!(back.len(), recs.len());
            for (r, (tag, t, bytes)) in back.iter().zip(&recs) {
                prop_assert_eq!(r.channel.tag(), *tag);
                prop_assert_eq!(r.t_ns, *t);
                prop_assert_eq!(&r.bytes, bytes);
            }
        }
    }

    #[test]
    fn clock_readings_round_trip_malformed_ones_are_corrupt_and_version_3_is_read() {
        let readings = [
            ClockReading::Monotonic(0.25),
            ClockReading::Unix(1.8e9 + 0.5),
        ];
        let mut w = Recorder::with_header(Vec::new(), &header()).unwrap();
        for r in readings {
            w.record_at(Channel::Clock, 1, &r.encode()).unwrap();
        }
        let v = w.finish().unwrap();
        let back: Vec<ClockReading> = RecordReader::new(v.as_slice())
            .unwrap()
            .map(|r| ClockReading::decode(&r.unwrap().bytes).unwrap())
            .collect();
        assert_eq!(back, readings);
        for bad in [
            &[3u8, 0, 0, 0, 0, 0, 0, 0, 0][..],
            &[1, 0, 0],
            &ClockReading::Unix(f64::NAN).encode(),
        ] {
            let mut w = Recorder::with_header(Vec::new(), &header()).unwrap();
            w.record_at(Channel::Clock, 1, bad).unwrap();
            let v = w.finish().unwrap();
            assert!(matches!(
                RecordReader::new(v.as_slice()).unwrap().next(),
                Some(Err(RecordError::Corrupt { index: 0, .. }))
            ));
        }
        // A version 3 file (the same records, no clock) reads as before; 5 is refused.
        let mut v = sample();
        v[8] = 3;
        assert_eq!(
            RecordReader::new(v.as_slice()).unwrap().count(),
            PAYLOADS.len()
        );
        v[8] = 5;
        assert_eq!(
            RecordReader::new(v.as_slice()).err(),
            Some(RecordError::Version(5))
        );
    }
}
