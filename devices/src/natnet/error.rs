//! What goes wrong on the NatNet wire ([`NatNetError`]) and how each error reaches the
//! device traits as core's [`DeviceError`] (once, for the client and the emulator).

use super::protocol::Version;
use navtwin_core::{DeviceError, DeviceErrorKind};
use thiserror::Error;

/// What went wrong on the NatNet wire.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum NatNetError {
    /// The packet ended inside a field.
    #[error("truncated packet: {what} at byte {offset}")]
    Truncated {
        /// The field being read.
        what: &'static str,
        /// Its offset in the payload.
        offset: usize,
    },
    /// A count is negative or larger than the remaining bytes can hold.
    #[error("bad count {count} of {what} at byte {offset}")]
    BadCount {
        /// What was counted.
        what: &'static str,
        /// The count read.
        count: i64,
        /// Its offset in the payload.
        offset: usize,
    },
    /// A name without terminator within 256 bytes, or not UTF-8.
    #[error("bad string {what} at byte {offset}")]
    BadString {
        /// The field being read.
        what: &'static str,
        /// Its offset in the payload.
        offset: usize,
    },
    /// A NatNet version whose layout this codec does not know.
    #[error("unsupported NatNet version {0} (this codec knows 2.0 to 2.7)")]
    UnsupportedVersion(Version),
    /// A message id NatNet 2.7 does not define.
    #[error("unknown NatNet message id {0}")]
    UnknownMessage(u16),
    /// A model dataset type NatNet 2.7 does not define.
    #[error("unknown model dataset type {0}")]
    UnknownDataset(i32),
    /// The end-of-data tag of a frame is not 0.
    #[error("end-of-data tag is {0}, not 0")]
    BadEndOfData(i32),
    /// Bytes left after the message.
    #[error("{0} bytes after the end of the message")]
    TrailingBytes(usize),
    /// A value too large for its field (name over 255 bytes, packet over 65535 bytes…).
    #[error("too large for NatNet: {0}")]
    TooLarge(&'static str),
    /// A message that contradicts itself.
    #[error("inconsistent message: {0}")]
    Inconsistent(&'static str),
    /// No answer within the timeout.
    #[error("timeout: {0}")]
    Timeout(String),
    /// A configuration that cannot work.
    #[error("invalid configuration: {0}")]
    Config(String),
    /// A socket error.
    #[error("i/o: {message}")]
    Io {
        /// The error's text.
        message: String,
        /// Its kind.
        kind: std::io::ErrorKind,
    },
}

impl From<std::io::Error> for NatNetError {
    fn from(e: std::io::Error) -> Self {
        match e.kind() {
            std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock => {
                NatNetError::Timeout(e.to_string())
            }
            kind => NatNetError::Io {
                message: e.to_string(),
                kind,
            },
        }
    }
}

impl From<NatNetError> for DeviceError {
    fn from(e: NatNetError) -> Self {
        match e {
            NatNetError::Timeout(s) => DeviceError::timeout(s),
            NatNetError::Io { message, kind } => {
                DeviceError::new(DeviceErrorKind::Io, message).with_io_kind(kind)
            }
            NatNetError::Config(s) => DeviceError::refused(s),
            other => DeviceError::protocol(other.to_string()),
        }
    }
}
