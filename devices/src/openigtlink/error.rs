//! What goes wrong on the OpenIGTLink wire ([`IgtlError`]) and how each error reaches the
//! device traits as core's [`DeviceError`] (once, for the server, the client and the link).

use navtwin_core::{DeviceError, DeviceErrorKind};
use thiserror::Error;

/// What went wrong on the OpenIGTLink wire.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum IgtlError {
    /// The bytes end inside a part.
    #[error("truncated {0}")]
    Truncated(&'static str),
    /// A header version this implementation does not know.
    #[error("unsupported OpenIGTLink header version {0} (1 and 2 are known)")]
    UnsupportedVersion(u16),
    /// A body larger than [`MAX_BODY_SIZE`].
    #[error("body of {0} bytes is over the limit")]
    TooLarge(u64),
    /// The CRC in the header is not the body's.
    #[error("bad CRC on {device_name:?}: header {header:#018x}, body {computed:#018x}")]
    BadCrc {
        /// Device name of the rejected message.
        device_name: String,
        /// CRC in the header.
        header: u64,
        /// CRC of the body received.
        computed: u64,
    },
    /// A body whose length its type does not allow.
    #[error("{type_name} body of {len} bytes is malformed")]
    BadLength {
        /// Message type.
        type_name: String,
        /// Body length.
        len: usize,
    },
    /// A name or text that is not UTF-8.
    #[error("bad string in {0}")]
    BadString(&'static str),
    /// A value longer than its field.
    #[error("too long for its field: {0}")]
    TooLong(&'static str),
    /// A structurally inconsistent message.
    #[error("malformed message: {0}")]
    Malformed(&'static str),
    /// A transform that is not rigid.
    #[error("not a rigid transform: {0}")]
    NotRigid(String),
    /// No peer connected, or the peer went away.
    #[error("disconnected: {0}")]
    Disconnected(String),
    /// A socket error.
    #[error("i/o: {message}")]
    Io {
        /// The error's text.
        message: String,
        /// Its kind.
        kind: std::io::ErrorKind,
    },
}

impl From<std::io::Error> for IgtlError {
    fn from(e: std::io::Error) -> Self {
        IgtlError::Io {
            message: e.to_string(),
            kind: e.kind(),
        }
    }
}

impl From<IgtlError> for DeviceError {
    fn from(e: IgtlError) -> Self {
        match e {
            IgtlError::Disconnected(s) => DeviceError::disconnected(s),
            IgtlError::Io { message, kind } => {
                DeviceError::new(DeviceErrorKind::Io, message).with_io_kind(kind)
            }
            other => DeviceError::protocol(other.to_string()),
        }
    }
}
