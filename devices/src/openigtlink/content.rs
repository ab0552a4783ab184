//! Message bodies of the OpenIGTLink v2 specification (openigtlink.org, "Protocol v2"):
//! TRANSFORM, POSITION, POINT, STRING, STATUS, TDATA and the GET_/STT_/STP_/RTS_
//! requests.
//! Big-endian.

use super::error::IgtlError;
use nalgebra::{Matrix3, Vector3};
use navtwin_core::Pose;
use std::borrow::Cow;

/// Size of one POINT element on the wire.
pub const POINT_ELEMENT_SIZE: usize = 136;
/// Size of one TDATA element on the wire.
pub const TRACKING_ELEMENT_SIZE: usize = 70;
/// Tolerance on ‖RᵀR − I‖ for a received rotation: f32 on the wire loses ~1e-7 per entry.
const ROTATION_TOLERANCE: f64 = 1e-4;

/// A TRANSFORM body: the upper 3×4 of a 4×4 matrix, column by column
/// (R11 R21 R31 R12 R22 R32 R13 R23 R33 TX TY TZ), mm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transform(pub [f32; 12]);

impl Transform {
    /// From a pose (mm).
    pub fn from_pose(pose: &Pose) -> Self {
        let r = pose.rotation_matrix();
        let t = pose.translation();
        let mut m = [0f32; 12];
        for c in 0..3 {
            for row in 0..3 {
                m[c * 3 + row] = r[(row, c)] as f32;
            }
        }
        m[9..12].copy_from_slice(&[t.x as f32, t.y as f32, t.z as f32]);
        Self(m)
    }

    /// The pose, refused unless the 3×3 block is a rotation (within f32 rounding); the
    /// rotation is re-orthonormalised.
    pub fn to_pose(&self) -> Result<Pose, IgtlError> {
        let v = self.0.map(f64::from);
        if v.iter().any(|x| !x.is_finite()) {
            return Err(IgtlError::NotRigid("non-finite entry".into()));
        }
        let r = Matrix3::new(v[0], v[3], v[6], v[1], v[4], v[7], v[2], v[5], v[8]);
        let off = (r.transpose() * r - Matrix3::identity()).abs().max();
        if off > ROTATION_TOLERANCE || r.determinant() <= 0.0 {
            return Err(IgtlError::NotRigid(format!(
                "‖RᵀR − I‖ = {off:.3e}, det = {:.6}",
                r.determinant()
            )));
        }
        let rot = navtwin_core::pose::nearest_rotation(&r);
        Ok(Pose::from_parts(rot, Vector3::new(v[9], v[10], v[11])))
    }
}

/// The orientation part of a POSITION body, whose length tells which is present.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Orientation {
    /// Position only (12-byte body).
    None,
    /// Quaternion x, y, z with w implied (24-byte body).
    Xyz([f32; 3]),
    /// Quaternion x, y, z, w (28-byte body).
    Xyzw([f32; 4]),
}

/// A POSITION body: position (mm) and quaternion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Position {
    /// Position (mm).
    pub position: [f32; 3],
    /// Orientation.
    pub orientation: Orientation,
}

/// One POINT element.
#[derive(Debug, Clone, PartialEq)]
pub struct PointElement {
    /// Name (≤ 63 bytes).
    pub name: String,
    /// Group name, e.g. "Landmark" (≤ 31 bytes).
    pub group: String,
    /// Colour, RGBA.
    pub rgba: [u8; 4],
    /// Position (mm).
    pub position: [f32; 3],
    /// Diameter (mm).
    pub diameter: f32,
    /// Owner image's device name (≤ 19 bytes).
    pub owner: String,
}

/// TDATA instrument types.
pub mod tracking_type {
    /// A tracker.
    pub const TRACKER: u8 = 1;
    /// A 6-DOF instrument.
    pub const SIX_DOF: u8 = 2;
    /// A 3-DOF instrument (position only).
    pub const THREE_DOF: u8 = 3;
    /// A 5-DOF instrument.
    pub const FIVE_DOF: u8 = 4;
}

/// One TDATA element: a named instrument and its transform.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackingElement {
    /// Instrument name (≤ 20 bytes).
    pub name: String,
    /// Instrument type ([`tracking_type`]).
    pub kind: u8,
    /// Its transform.
    pub transform: Transform,
}

/// A STRING body.
#[derive(Debug, Clone, PartialEq)]
pub struct StringContent {
    /// IANA MIBenum of the character set (3 US-ASCII, 106 UTF-8).
    pub encoding: u16,
    /// The text.
    pub text: String,
}

/// STATUS codes of the specification.
pub mod status_code {
    /// Invalid packet.
    pub const INVALID: u16 = 0;
    /// OK.
    pub const OK: u16 = 1;
    /// Unknown error.
    pub const UNKNOWN_ERROR: u16 = 2;
    /// Not found.
    pub const NOT_FOUND: u16 = 4;
    /// Checksum error.
    pub const CHECKSUM_ERROR: u16 = 9;
    /// Unknown instruction.
    pub const UNKNOWN_INSTRUCTION: u16 = 12;
    /// Device disabled.
    pub const DISABLED: u16 = 15;
}

/// A STATUS body.
#[derive(Debug, Clone, PartialEq)]
pub struct Status {
    /// Status code (1 = OK).
    pub code: u16,
    /// Device-specific sub-code.
    pub subcode: i64,
    /// Error name (≤ 19 bytes).
    pub error_name: String,
    /// Message (sent NUL-terminated).
    pub message: String,
}

/// The four request prefixes of OpenIGTLink v2.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RequestKind {
    /// `GET_`: send me the current data.
    Get,
    /// `STT_`: start streaming.
    Start,
    /// `STP_`: stop streaming.
    Stop,
    /// `RTS_`: ready-to-send answer to a start/stop.
    ReadyToSend,
}

impl RequestKind {
    const ALL: [(RequestKind, &'static str); 4] = [
        (RequestKind::Get, "GET_"),
        (RequestKind::Start, "STT_"),
        (RequestKind::Stop, "STP_"),
        (RequestKind::ReadyToSend, "RTS_"),
    ];

    fn prefix(self) -> &'static str {
        Self::ALL
            .iter()
            .find(|(k, _)| *k == self)
            .map_or("", |(_, p)| p)
    }
}

/// A request or its answer, e.g. `GET_TRANS`, `STT_TDATA` (body kept as sent).
#[derive(Debug, Clone, PartialEq)]
pub struct Request {
    /// The prefix.
    pub kind: RequestKind,
    /// The data type asked for, e.g. "TRANS", "POINT", "TDATA".
    pub data_type: String,
    /// The body (empty for GET_/STP_; resolution and coordinate name for STT_TDATA…).
    pub payload: Vec<u8>,
}

/// A message body by type.
#[derive(Debug, Clone, PartialEq)]
pub enum Content {
    /// TRANSFORM.
    Transform(Transform),
    /// POSITION.
    Position(Position),
    /// POINT.
    Point(Vec<PointElement>),
    /// STRING.
    String(StringContent),
    /// STATUS.
    Status(Status),
    /// TDATA: several instruments' transforms in one message (streamed after STT_TDATA).
    TrackingData(Vec<TrackingElement>),
    /// GET_/STT_/STP_/RTS_ of any type.
    Request(Request),
    /// Any other type, body kept as sent.
    Other {
        /// Type name.
        type_name: String,
        /// Body bytes.
        body: Vec<u8>,
    },
}

/// Maps the short data-type names of requests to the message types they ask for.
pub fn requested_type(data_type: &str) -> &str {
    match data_type {
        "TRANS" => "TRANSFORM",
        other => other,
    }
}

fn be_f32(b: &[u8], at: usize) -> f32 {
    f32::from_be_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

fn be_vec<const N: usize>(b: &[u8], at: usize) -> [f32; N] {
    std::array::from_fn(|i| be_f32(b, at + 4 * i))
}

/// Reads a NUL-padded fixed field.
pub(crate) fn fixed_str(b: &[u8], field: &'static str) -> Result<String, IgtlError> {
    let len = b.iter().position(|&c| c == 0).unwrap_or(b.len());
    std::str::from_utf8(&b[..len])
        .map(str::to_owned)
        .map_err(|_| IgtlError::BadString(field))
}

/// Writes a NUL-padded fixed field; a name that fills it needs no terminator.
pub(crate) fn put_fixed(
    out: &mut Vec<u8>,
    s: &str,
    n: usize,
    field: &'static str,
) -> Result<(), IgtlError> {
    if s.len() > n || s.as_bytes().contains(&0) {
        return Err(IgtlError::TooLong(field));
    }
    out.extend_from_slice(s.as_bytes());
    out.resize(out.len() + n - s.len(), 0);
    Ok(())
}

fn put_f32s(out: &mut Vec<u8>, v: &[f32]) {
    v.iter()
        .for_each(|x| out.extend_from_slice(&x.to_be_bytes()));
}

impl Content {
    /// The type name on the wire.
    pub fn type_name(&self) -> Cow<'_, str> {
        match self {
            Content::Transform(_) => "TRANSFORM".into(),
            Content::Position(_) => "POSITION".into(),
            Content::Point(_) => "POINT".into(),
            Content::String(_) => "STRING".into(),
            Content::Status(_) => "STATUS".into(),
            Content::TrackingData(_) => "TDATA".into(),
            Content::Request(r) => format!("{}{}", r.kind.prefix(), r.data_type).into(),
            Content::Other { type_name, .. } => type_name.as_str().into(),
        }
    }

    /// Decodes a body of the named type.
    pub fn decode(type_name: &str, b: &[u8]) -> Result<Self, IgtlError> {
        let bad = || IgtlError::BadLength {
            type_name: type_name.to_owned(),
            len: b.len(),
        };
        Ok(match type_name {
            "TRANSFORM" if b.len() == 48 => Content::Transform(Transform(be_vec::<12>(b, 0))),
            "POSITION" => Content::Position(Position {
                position: {
                    if b.len() < 12 {
                        return Err(bad());
                    }
                    be_vec::<3>(b, 0)
                },
                orientation: match b.len() {
                    12 => Orientation::None,
                    24 => Orientation::Xyz(be_vec::<3>(b, 12)),
                    28 => Orientation::Xyzw(be_vec::<4>(b, 12)),
                    _ => return Err(bad()),
                },
            }),
            "POINT" if b.len().is_multiple_of(POINT_ELEMENT_SIZE) => Content::Point(
                b.chunks_exact(POINT_ELEMENT_SIZE)
                    .map(|e| {
                        Ok(PointElement {
                            name: fixed_str(&e[0..64], "point name")?,
                            group: fixed_str(&e[64..96], "point group")?,
                            rgba: [e[96], e[97], e[98], e[99]],
                            position: be_vec::<3>(e, 100),
                            diameter: be_f32(e, 112),
                            owner: fixed_str(&e[116..136], "point owner")?,
                        })
                    })
                    .collect::<Result<_, IgtlError>>()?,
            ),
            "STRING" if b.len() >= 4 => {
                let encoding = u16::from_be_bytes([b[0], b[1]]);
                let n = usize::from(u16::from_be_bytes([b[2], b[3]]));
                if b.len() != 4 + n {
                    return Err(bad());
                }
                let text = std::str::from_utf8(&b[4..])
                    .map_err(|_| IgtlError::BadString("string"))?
                    .to_owned();
                Content::String(StringContent { encoding, text })
            }
            "STATUS" if b.len() >= 30 => {
                let rest = &b[30..];
                let end = rest.iter().position(|&c| c == 0).unwrap_or(rest.len());
                if end + 1 < rest.len() {
                    return Err(bad());
                }
                Content::Status(Status {
                    code: u16::from_be_bytes([b[0], b[1]]),
                    subcode: i64::from_be_bytes(std::array::from_fn(|i| b[2 + i])),
                    error_name: fixed_str(&b[10..30], "status error name")?,
                    message: fixed_str(rest, "status message")?,
                })
            }
            "TDATA" if b.len().is_multiple_of(TRACKING_ELEMENT_SIZE) => Content::TrackingData(
                b.chunks_exact(TRACKING_ELEMENT_SIZE)
                    .map(|e| {
                        Ok(TrackingElement {
                            name: fixed_str(&e[0..20], "instrument name")?,
                            kind: e[20],
                            transform: Transform(be_vec::<12>(e, 22)),
                        })
                    })
                    .collect::<Result<_, IgtlError>>()?,
            ),
            "TRANSFORM" | "POINT" | "STRING" | "STATUS" | "TDATA" => return Err(bad()),
            t => match RequestKind::ALL.iter().find(|(_, p)| t.starts_with(p)) {
                Some((kind, p)) => Content::Request(Request {
                    kind: *kind,
                    data_type: t[p.len()..].to_owned(),
                    payload: b.to_vec(),
                }),
                None => Content::Other {
                    type_name: t.to_owned(),
                    body: b.to_vec(),
                },
            },
        })
    }

    /// Appends the body to `out`.
    pub fn encode(&self, out: &mut Vec<u8>) -> Result<(), IgtlError> {
        match self {
            Content::Transform(t) => put_f32s(out, &t.0),
            Content::Position(p) => {
                put_f32s(out, &p.position);
                match &p.orientation {
                    Orientation::None => {}
                    Orientation::Xyz(q) => put_f32s(out, q),
                    Orientation::Xyzw(q) => put_f32s(out, q),
                }
            }
            Content::Point(points) => {
                for e in points {
                    put_fixed(out, &e.name, 64, "point name")?;
                    put_fixed(out, &e.group, 32, "point group")?;
                    out.extend_from_slice(&e.rgba);
                    put_f32s(out, &e.position);
                    put_f32s(out, &[e.diameter]);
                    put_fixed(out, &e.owner, 20, "point owner")?;
                }
            }
            Content::String(s) => {
                let n = u16::try_from(s.text.len()).map_err(|_| IgtlError::TooLong("string"))?;
                out.extend_from_slice(&s.encoding.to_be_bytes());
                out.extend_from_slice(&n.to_be_bytes());
                out.extend_from_slice(s.text.as_bytes());
            }
            Content::Status(s) => {
                if s.message.as_bytes().contains(&0) {
                    return Err(IgtlError::TooLong("status message"));
                }
                out.extend_from_slice(&s.code.to_be_bytes());
                out.extend_from_slice(&s.subcode.to_be_bytes());
                put_fixed(out, &s.error_name, 20, "status error name")?;
                out.extend_from_slice(s.message.as_bytes());
                out.push(0);
            }
            Content::TrackingData(elements) => {
                for e in elements {
                    put_fixed(out, &e.name, 20, "instrument name")?;
                    out.extend_from_slice(&[e.kind, 0]);
                    put_f32s(out, &e.transform.0);
                }
            }
            Content::Request(r) => out.extend_from_slice(&r.payload),
            Content::Other { body, .. } => out.extend_from_slice(body),
        }
        Ok(())
    }
}
