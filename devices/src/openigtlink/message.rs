//! The OpenIGTLink message: 58-byte header, v2 extended header and metadata, CRC-64
//! (ECMA-182) over the body (OpenIGTLink protocol v2/v3 specification).

use super::content::{Content, fixed_str, put_fixed};
use super::error::IgtlError;

/// Size of the header.
pub const HEADER_SIZE: usize = 58;
/// Size of the v2 extended header.
pub const EXTENDED_HEADER_SIZE: usize = 12;
/// Largest body this implementation accepts (larger ones are refused unread).
pub const MAX_BODY_SIZE: u64 = 16 << 20;

const CRC64: crc::Crc<u64> = crc::Crc::<u64>::new(&crc::CRC_64_ECMA_182);

/// CRC-64/ECMA-182 of a body, as the header carries it.
pub fn crc64(body: &[u8]) -> u64 {
    CRC64.checksum(body)
}

/// One metadata entry (header v2).
#[derive(Debug, Clone, PartialEq)]
pub struct MetaData {
    /// Key.
    pub key: String,
    /// IANA MIBenum of the value's character set (3 US-ASCII, 106 UTF-8).
    pub encoding: u16,
    /// Value bytes.
    pub value: Vec<u8>,
}

/// A whole message.
#[derive(Debug, Clone, PartialEq)]
pub struct Message {
    /// Header version: 1, or 2 with extended header and metadata.
    pub header_version: u16,
    /// Device name (≤ 20 bytes), e.g. "StylusToTracker".
    pub device_name: String,
    /// Timestamp: seconds since 1970 in the high 32 bits, fraction of a second in the low 32.
    pub timestamp: u64,
    /// Message id (header v2).
    pub message_id: u32,
    /// Metadata (header v2); `None` when the message has no metadata header at all.
    pub metadata: Option<Vec<MetaData>>,
    /// The body.
    pub content: Content,
}

/// An OpenIGTLink timestamp for seconds since 1970.
pub fn timestamp_from_secs(secs: f64) -> u64 {
    if !navtwin_core::finite::is_non_negative(secs) {
        return 0;
    }
    let whole = secs.trunc().min(f64::from(u32::MAX));
    let frac = ((secs - whole) * 4_294_967_296.0).min(f64::from(u32::MAX));
    ((whole as u64) << 32) | frac as u64
}

/// Seconds since 1970 of an OpenIGTLink timestamp.
pub fn timestamp_to_secs(t: u64) -> f64 {
    (t >> 32) as f64 + (t & 0xffff_ffff) as f64 / 4_294_967_296.0
}

/// The OpenIGTLink timestamp of now.
pub fn timestamp_now() -> u64 {
    timestamp_from_secs(crate::clock::unix_now().as_secs_f64())
}

impl Message {
    /// A header-v1 message stamped now.
    pub fn new(device_name: &str, content: Content) -> Self {
        Self {
            header_version: 1,
            device_name: device_name.to_owned(),
            timestamp: timestamp_now(),
            message_id: 0,
            metadata: None,
            content,
        }
    }
}

/// The header fields needed to frame a stream.
#[derive(Debug, Clone, PartialEq)]
pub struct Header {
    /// Header version.
    pub version: u16,
    /// Type name.
    pub type_name: String,
    /// Device name.
    pub device_name: String,
    /// Timestamp.
    pub timestamp: u64,
    /// Body size.
    pub body_size: u64,
    /// CRC-64 of the body.
    pub crc: u64,
}

fn be_u16(b: &[u8], at: usize) -> u16 {
    u16::from_be_bytes([b[at], b[at + 1]])
}
fn be_u32(b: &[u8], at: usize) -> u32 {
    u32::from_be_bytes(std::array::from_fn(|i| b[at + i]))
}
fn be_u64(b: &[u8], at: usize) -> u64 {
    u64::from_be_bytes(std::array::from_fn(|i| b[at + i]))
}

impl Header {
    /// Decodes the first 58 bytes; refuses unknown header versions and oversized bodies.
    pub fn decode(b: &[u8]) -> Result<Self, IgtlError> {
        if b.len() < HEADER_SIZE {
            return Err(IgtlError::Truncated("header"));
        }
        let h = Self {
            version: be_u16(b, 0),
            type_name: fixed_str(&b[2..14], "type name")?,
            device_name: fixed_str(&b[14..34], "device name")?,
            timestamp: be_u64(b, 34),
            body_size: be_u64(b, 42),
            crc: be_u64(b, 50),
        };
        if !(1..=2).contains(&h.version) {
            return Err(IgtlError::UnsupportedVersion(h.version));
        }
        if h.body_size > MAX_BODY_SIZE {
            return Err(IgtlError::TooLarge(h.body_size));
        }
        Ok(h)
    }
}

/// Decodes exactly one message (header and body), checking its CRC.
pub fn decode_message(b: &[u8]) -> Result<Message, IgtlError> {
    let h = Header::decode(b)?;
    let body = &b[HEADER_SIZE..];
    if body.len() as u64 != h.body_size {
        return Err(IgtlError::Truncated("body"));
    }
    let computed = crc64(body);
    if computed != h.crc {
        return Err(IgtlError::BadCrc {
            device_name: h.device_name,
            header: h.crc,
            computed,
        });
    }
    let (content, message_id, metadata) = if h.version >= 2 {
        split_v2(body)?
    } else {
        (body, 0, None)
    };
    Ok(Message {
        header_version: h.version,
        device_name: h.device_name,
        timestamp: h.timestamp,
        message_id,
        metadata,
        content: Content::decode(&h.type_name, content)?,
    })
}

type V2Parts<'a> = (&'a [u8], u32, Option<Vec<MetaData>>);

/// Splits a v2 body into content, message id and metadata.
fn split_v2(body: &[u8]) -> Result<V2Parts<'_>, IgtlError> {
    if body.len() < EXTENDED_HEADER_SIZE {
        return Err(IgtlError::Truncated("extended header"));
    }
    let ext = usize::from(be_u16(body, 0));
    let meta_header = usize::from(be_u16(body, 2));
    let meta_size = be_u32(body, 4) as usize;
    let message_id = be_u32(body, 8);
    let meta_total = meta_header.saturating_add(meta_size);
    if ext < EXTENDED_HEADER_SIZE || ext.saturating_add(meta_total) > body.len() {
        return Err(IgtlError::Malformed(
            "extended header sizes exceed the body",
        ));
    }
    let content = &body[ext..body.len() - meta_total];
    if meta_header == 0 {
        return if meta_size == 0 {
            Ok((content, message_id, None))
        } else {
            Err(IgtlError::Malformed("metadata without metadata header"))
        };
    }
    if meta_header < 2 {
        return Err(IgtlError::Malformed(
            "metadata header shorter than its count",
        ));
    }
    let meta = &body[body.len() - meta_total..];
    let count = usize::from(be_u16(meta, 0));
    if meta_header != 2 + 8 * count {
        return Err(IgtlError::Malformed(
            "metadata header size disagrees with its count",
        ));
    }
    let mut at = meta_header;
    let mut entries = Vec::with_capacity(count);
    for i in 0..count {
        let e = 2 + 8 * i;
        let key_size = usize::from(be_u16(meta, e));
        let encoding = be_u16(meta, e + 2);
        let value_size = be_u32(meta, e + 4) as usize;
        let end = at.saturating_add(key_size).saturating_add(value_size);
        if end > meta.len() {
            return Err(IgtlError::Malformed("metadata entry beyond the body"));
        }
        let key = std::str::from_utf8(&meta[at..at + key_size])
            .map_err(|_| IgtlError::BadString("metadata key"))?
            .to_owned();
        entries.push(MetaData {
            key,
            encoding,
            value: meta[at + key_size..end].to_vec(),
        });
        at = end;
    }
    if at != meta.len() {
        return Err(IgtlError::Malformed(
            "metadata size disagrees with its entries",
        ));
    }
    Ok((content, message_id, Some(entries)))
}

/// Encodes a message.
pub fn encode_message(m: &Message) -> Result<Vec<u8>, IgtlError> {
    let mut out = Vec::with_capacity(HEADER_SIZE + 64);
    encode_message_into(m, &mut out)?;
    Ok(out)
}

/// Encodes a message into `out` (cleared first), reusing its allocation.
pub fn encode_message_into(m: &Message, out: &mut Vec<u8>) -> Result<(), IgtlError> {
    if !(1..=2).contains(&m.header_version) {
        return Err(IgtlError::UnsupportedVersion(m.header_version));
    }
    out.clear();
    out.extend_from_slice(&m.header_version.to_be_bytes());
    put_fixed(out, &m.content.type_name(), 12, "type name")?;
    put_fixed(out, &m.device_name, 20, "device name")?;
    out.extend_from_slice(&m.timestamp.to_be_bytes());
    out.resize(HEADER_SIZE, 0);
    if m.header_version >= 2 {
        let entries = m.metadata.as_deref().unwrap_or_default();
        let meta_header = if m.metadata.is_some() {
            2 + 8 * entries.len()
        } else {
            0
        };
        let meta_size: usize = entries.iter().map(|e| e.key.len() + e.value.len()).sum();
        let meta_header =
            u16::try_from(meta_header).map_err(|_| IgtlError::TooLong("metadata header"))?;
        let meta_size = u32::try_from(meta_size).map_err(|_| IgtlError::TooLong("metadata"))?;
        out.extend_from_slice(&(EXTENDED_HEADER_SIZE as u16).to_be_bytes());
        out.extend_from_slice(&meta_header.to_be_bytes());
        out.extend_from_slice(&meta_size.to_be_bytes());
        out.extend_from_slice(&m.message_id.to_be_bytes());
        m.content.encode(out)?;
        if m.metadata.is_some() {
            out.extend_from_slice(&(entries.len() as u16).to_be_bytes());
            for e in entries {
                let k =
                    u16::try_from(e.key.len()).map_err(|_| IgtlError::TooLong("metadata key"))?;
                out.extend_from_slice(&k.to_be_bytes());
                out.extend_from_slice(&e.encoding.to_be_bytes());
                out.extend_from_slice(&(e.value.len() as u32).to_be_bytes());
            }
            for e in entries {
                out.extend_from_slice(e.key.as_bytes());
                out.extend_from_slice(&e.value);
            }
        }
    } else {
        m.content.encode(out)?;
    }
    let body = &out[HEADER_SIZE..];
    let (size, crc) = (body.len() as u64, crc64(body));
    out[42..50].copy_from_slice(&size.to_be_bytes());
    out[50..58].copy_from_slice(&crc.to_be_bytes());
    Ok(())
}
