//! NatNet 2.7, the protocol of OptiTrack Motive 1.7: codec, client (a live
//! [`navtwin_core::Tracker`]) and a Motive emulator that streams any tracker.
//!
//! Layout after the NatNet SDK 2.7 sample `PacketClient.cpp` (NaturalPoint), checked
//! against captures of Motive 1.7.2.

mod client;
mod codec;
mod emulator;
mod mapping;
pub mod section;
mod wire;

pub use client::{MODELS_CHANGED, NatNetClient, NatNetConfig, NatNetTracker};
pub use codec::{
    DataDescription, FrameOfData, LabelledMarker, MarkerSet, ModelDefs, Packet, RigidBody,
    RigidBodyDescription, Sender, Skeleton, Version, decode_packet, encode_packet,
    encode_packet_into, message_id,
};
pub use emulator::{EmulatorConfig, MotiveEmulator, run_motive_emulator};
pub use mapping::{MM_PER_M, body_names, from_tracker_frame, to_tracker_frame};
pub use wire::MAX_NAME_LENGTH;

use navtwin_core::{DeviceError, DeviceErrorKind};
use std::net::Ipv4Addr;
use thiserror::Error;

/// Motive's command port (ping, model definitions, commands).
pub const COMMAND_PORT: u16 = 1510;
/// Motive's data port (frames).
pub const DATA_PORT: u16 = 1511;
/// Motive's default multicast group.
pub const MULTICAST_GROUP: Ipv4Addr = Ipv4Addr::new(239, 255, 42, 99);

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
