//! OpenIGTLink, the protocol of 3D Slicer's OpenIGTLinkIF and PLUS: codec, TCP server and
//! client, and [`IgtlSlicerLink`], the [`navtwin_core::SlicerLink`] of the live lab.

mod connection;
mod content;
mod device_names;
mod error;
mod link;
mod message;

pub use connection::{
    DEFAULT_MAX_PEERS, DEFAULT_MAX_QUEUED_BYTES, IgtlClient, IgtlServer, Peer, ServerLimits,
};
pub use content::{
    Content, Orientation, POINT_ELEMENT_SIZE, PointElement, Position, Request, RequestKind, Status,
    StringContent, TRACKING_ELEMENT_SIZE, TrackingElement, Transform, requested_type, status_code,
    tracking_type,
};
pub use device_names::{
    DeviceNames, IncomingTransform, MAX_DEVICE_NAME, NameOverrides, NamePreset, NamesError,
    STATUS_TEXT_SUFFIX, names, status_text_name,
};
pub use error::IgtlError;
pub use link::{IgtlSlicerLink, received_slicer_message, slicer_message};
pub use message::{
    EXTENDED_HEADER_SIZE, HEADER_SIZE, Header, MAX_BODY_SIZE, Message, MetaData, crc64,
    decode_message, encode_message, encode_message_into, timestamp_from_secs, timestamp_now,
    timestamp_to_secs,
};

/// Slicer's default OpenIGTLink port.
pub const DEFAULT_PORT: u16 = 18944;
