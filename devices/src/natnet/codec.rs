//! NatNet 2.x packets as Motive lays them out (NatNet SDK 2.7 `PacketClient.cpp`):
//! ping / ping response, model definitions and frame of data, version-aware.

use super::error::NatNetError;
use super::protocol::Version;
use super::wire::{MAX_NAME_LENGTH, Reader, Writer};
use serde::{Deserialize, Serialize};

/// NatNet message ids (`NAT_*` of the SDK).
pub mod message_id {
    /// Ping (client → server).
    pub const PING: u16 = 0;
    /// Ping response, carrying the server's [`super::Sender`].
    pub const PING_RESPONSE: u16 = 1;
    /// Text command request.
    pub const REQUEST: u16 = 2;
    /// Response to a text command.
    pub const RESPONSE: u16 = 3;
    /// Request of the model definitions.
    pub const REQUEST_MODEL_DEF: u16 = 4;
    /// Model definitions.
    pub const MODEL_DEF: u16 = 5;
    /// Request of one frame of data.
    pub const REQUEST_FRAME_OF_DATA: u16 = 6;
    /// Frame of data.
    pub const FRAME_OF_DATA: u16 = 7;
    /// Text message.
    pub const MESSAGE_STRING: u16 = 8;
    /// The server did not understand a request.
    pub const UNRECOGNIZED_REQUEST: u16 = 100;
}

impl Version {
    /// Refuses the versions whose frame layout this codec does not know (before 2.0, or
    /// 2.8 and later, which add force plates and other fields).
    pub fn check_supported(self) -> Result<(), NatNetError> {
        if self.0[0] == 2 && self.0[1] <= 7 {
            Ok(())
        } else {
            Err(NatNetError::UnsupportedVersion(self))
        }
    }
}

/// Who sent a ping or ping response (`sSender` of the SDK).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sender {
    /// Application name, e.g. "NatNetLib".
    pub app_name: String,
    /// Application version.
    pub app_version: Version,
    /// NatNet protocol version.
    pub natnet_version: Version,
}

/// A named set of markers in a frame (positions in metres).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MarkerSet {
    /// Set name ("all" holds every labelled marker).
    pub name: String,
    /// Marker positions (m).
    pub markers: Vec<[f32; 3]>,
}

/// One rigid body in a frame (`sRigidBodyData`), metres.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RigidBody {
    /// Streaming id.
    pub id: i32,
    /// Position (m).
    pub position: [f32; 3],
    /// Orientation quaternion (qx, qy, qz, qw).
    pub orientation: [f32; 4],
    /// The body's markers (m).
    pub markers: Vec<[f32; 3]>,
    /// The markers' ids (2.0+; same length as `markers`).
    pub marker_ids: Vec<i32>,
    /// The markers' sizes (m; 2.0+; same length as `markers`).
    pub marker_sizes: Vec<f32>,
    /// Mean marker error (m; 2.0+).
    pub mean_error: f32,
    /// Parameters (2.6+): bit 0 = tracking valid.
    pub params: u16,
}

impl RigidBody {
    /// Bit 0 of `params`: Motive tracked the body in this frame.
    pub fn tracking_valid(&self) -> bool {
        self.params & 1 != 0
    }
}

/// A skeleton: an id and its segments as rigid bodies (2.1+).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Skeleton {
    /// Skeleton id.
    pub id: i32,
    /// Its segments.
    pub rigid_bodies: Vec<RigidBody>,
}

/// A labelled marker (2.3+).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LabelledMarker {
    /// Marker id.
    pub id: i32,
    /// Position (m).
    pub position: [f32; 3],
    /// Size (m).
    pub size: f32,
    /// Parameters (2.6+): bit 0 occluded, bit 1 point-cloud solved, bit 2 model solved.
    pub params: u16,
}

/// One frame of data (`NAT_FRAMEOFDATA`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameOfData {
    /// Frame number.
    pub frame_number: i32,
    /// Marker sets.
    pub marker_sets: Vec<MarkerSet>,
    /// Markers that belong to no set ("other" / unidentified markers), m.
    pub unlabelled_markers: Vec<[f32; 3]>,
    /// Rigid bodies.
    pub rigid_bodies: Vec<RigidBody>,
    /// Skeletons (2.1+).
    pub skeletons: Vec<Skeleton>,
    /// Labelled markers (2.3+).
    pub labelled_markers: Vec<LabelledMarker>,
    /// The latency field (Motive 1.7.2 writes its timestamp here, in seconds).
    pub latency: f32,
    /// SMPTE timecode.
    pub timecode: u32,
    /// Timecode sub-frame.
    pub timecode_sub: u32,
    /// Timestamp (s; a double from 2.7, a float in 2.6, absent before).
    pub timestamp: f64,
    /// Frame parameters (2.6+): bit 0 recording, bit 1 tracked models changed.
    pub params: u16,
}

/// A rigid body's definition (`sRigidBodyDescription`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RigidBodyDescription {
    /// Name (2.0+).
    pub name: String,
    /// Streaming id.
    pub id: i32,
    /// Parent's id (−1 for none).
    pub parent_id: i32,
    /// Offset from the parent (m).
    pub offset: [f32; 3],
}

/// One dataset of the model definitions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum DataDescription {
    /// A marker set and its marker names.
    MarkerSet {
        /// Set name.
        name: String,
        /// Marker names.
        marker_names: Vec<String>,
    },
    /// A rigid body.
    RigidBody(RigidBodyDescription),
    /// A skeleton and its segments.
    Skeleton {
        /// Skeleton name.
        name: String,
        /// Skeleton id.
        id: i32,
        /// Its segments.
        rigid_bodies: Vec<RigidBodyDescription>,
    },
}

/// The model definitions (`NAT_MODELDEF`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ModelDefs {
    /// The datasets in the order Motive lists them.
    pub datasets: Vec<DataDescription>,
}

impl ModelDefs {
    /// The rigid-body definitions among the datasets.
    pub fn rigid_bodies(&self) -> impl Iterator<Item = &RigidBodyDescription> {
        self.datasets.iter().filter_map(|d| match d {
            DataDescription::RigidBody(rb) => Some(rb),
            _ => None,
        })
    }
}

/// One NatNet packet.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Packet {
    /// Ping; the SDK sample client sends no payload, NatNetLib sends its [`Sender`].
    Ping(Option<Sender>),
    /// Ping response.
    PingResponse(Sender),
    /// Text command.
    Request(String),
    /// Response to a text command (raw payload: a string or an int, per command).
    Response(Vec<u8>),
    /// Request of the model definitions.
    RequestModelDef,
    /// Model definitions.
    ModelDef(ModelDefs),
    /// Request of a frame of data.
    RequestFrameOfData,
    /// Frame of data.
    FrameOfData(FrameOfData),
    /// Text message.
    MessageString(String),
    /// The server did not recognise a request.
    UnrecognizedRequest,
}

const HEADER_BYTES: usize = 4;
const VEC3_BYTES: usize = 12;
/// Smallest rigid body on the wire: id, position, orientation, marker count.
const MIN_RIGID_BODY_BYTES: usize = 4 + 12 + 16 + 4;

/// Decodes one datagram. `version` is the server's NatNet version (from its ping
/// response); it decides the frame and model layouts and must be one this codec knows.
pub fn decode_packet(datagram: &[u8], version: Version) -> Result<Packet, NatNetError> {
    let mut head = Reader::new(datagram);
    let id = head.u16("message id")?;
    let n = usize::from(head.u16("payload size")?);
    let payload = head.take(n, "payload")?;
    let mut r = Reader::new(payload);
    let packet = match id {
        message_id::PING if n == 0 => Packet::Ping(None),
        message_id::PING => Packet::Ping(Some(read_sender(&mut r)?)),
        message_id::PING_RESPONSE => Packet::PingResponse(read_sender(&mut r)?),
        message_id::REQUEST => Packet::Request(r.cstring("request")?),
        message_id::RESPONSE => Packet::Response(r.take(n, "response")?.to_vec()),
        message_id::REQUEST_MODEL_DEF => Packet::RequestModelDef,
        message_id::MODEL_DEF => {
            version.check_supported()?;
            Packet::ModelDef(read_model_defs(&mut r, version)?)
        }
        message_id::REQUEST_FRAME_OF_DATA => Packet::RequestFrameOfData,
        message_id::FRAME_OF_DATA => {
            version.check_supported()?;
            Packet::FrameOfData(read_frame(&mut r, version)?)
        }
        message_id::MESSAGE_STRING => Packet::MessageString(r.cstring("message string")?),
        message_id::UNRECOGNIZED_REQUEST => Packet::UnrecognizedRequest,
        other => return Err(NatNetError::UnknownMessage(other)),
    };
    if r.remaining() != 0 {
        return Err(NatNetError::TrailingBytes(r.remaining()));
    }
    Ok(packet)
}

/// Encodes one packet for a server or client speaking `version`.
pub fn encode_packet(packet: &Packet, version: Version) -> Result<Vec<u8>, NatNetError> {
    let mut out = Vec::with_capacity(512);
    encode_packet_into(packet, version, &mut out)?;
    Ok(out)
}

/// Encodes one packet into `out` (cleared first), reusing its allocation on the hot path.
pub fn encode_packet_into(
    packet: &Packet,
    version: Version,
    out: &mut Vec<u8>,
) -> Result<(), NatNetError> {
    out.clear();
    out.extend_from_slice(&[0; HEADER_BYTES]);
    let mut w = Writer { out };
    let id = match packet {
        Packet::Ping(sender) => {
            if let Some(s) = sender {
                write_sender(&mut w, s)?;
            }
            message_id::PING
        }
        Packet::PingResponse(s) => {
            write_sender(&mut w, s)?;
            message_id::PING_RESPONSE
        }
        Packet::Request(s) => {
            w.cstring(s, "request")?;
            message_id::REQUEST
        }
        Packet::Response(bytes) => {
            w.out.extend_from_slice(bytes);
            message_id::RESPONSE
        }
        Packet::RequestModelDef => message_id::REQUEST_MODEL_DEF,
        Packet::ModelDef(defs) => {
            version.check_supported()?;
            write_model_defs(&mut w, defs, version)?;
            message_id::MODEL_DEF
        }
        Packet::RequestFrameOfData => message_id::REQUEST_FRAME_OF_DATA,
        Packet::FrameOfData(frame) => {
            version.check_supported()?;
            write_frame(&mut w, frame, version)?;
            message_id::FRAME_OF_DATA
        }
        Packet::MessageString(s) => {
            w.cstring(s, "message string")?;
            message_id::MESSAGE_STRING
        }
        Packet::UnrecognizedRequest => message_id::UNRECOGNIZED_REQUEST,
    };
    let n = u16::try_from(out.len() - HEADER_BYTES).map_err(|_| NatNetError::TooLarge("packet"))?;
    out[0..2].copy_from_slice(&id.to_le_bytes());
    out[2..4].copy_from_slice(&n.to_le_bytes());
    Ok(())
}

fn read_sender(r: &mut Reader<'_>) -> Result<Sender, NatNetError> {
    let app_name = r.fixed_string(MAX_NAME_LENGTH, "application name")?;
    let mut version = || -> Result<Version, NatNetError> {
        let b = r.take(4, "version")?;
        Ok(Version([b[0], b[1], b[2], b[3]]))
    };
    let app_version = version()?;
    let natnet_version = version()?;
    Ok(Sender {
        app_name,
        app_version,
        natnet_version,
    })
}

fn write_sender(w: &mut Writer<'_>, s: &Sender) -> Result<(), NatNetError> {
    w.fixed_string(&s.app_name, MAX_NAME_LENGTH, "application name")?;
    w.out.extend_from_slice(&s.app_version.0);
    w.out.extend_from_slice(&s.natnet_version.0);
    Ok(())
}

fn read_markers(r: &mut Reader<'_>, what: &'static str) -> Result<Vec<[f32; 3]>, NatNetError> {
    let n = r.count(what, VEC3_BYTES)?;
    (0..n).map(|_| r.vec3(what)).collect()
}

fn write_markers(
    w: &mut Writer<'_>,
    m: &[[f32; 3]],
    what: &'static str,
) -> Result<(), NatNetError> {
    w.count(m.len(), what)?;
    m.iter().for_each(|p| w.vec3(p));
    Ok(())
}

fn read_rigid_bodies(r: &mut Reader<'_>, v: Version) -> Result<Vec<RigidBody>, NatNetError> {
    let n = r.count("rigid bodies", MIN_RIGID_BODY_BYTES)?;
    (0..n)
        .map(|_| {
            let id = r.i32("rigid body id")?;
            let position = r.vec3("rigid body position")?;
            let orientation = [
                r.f32("quaternion")?,
                r.f32("quaternion")?,
                r.f32("quaternion")?,
                r.f32("quaternion")?,
            ];
            let markers = read_markers(r, "rigid body markers")?;
            let mut body = RigidBody {
                id,
                position,
                orientation,
                marker_ids: Vec::new(),
                marker_sizes: Vec::new(),
                mean_error: 0.0,
                params: 0,
                markers,
            };
            if v.at_least(2, 0) {
                let m = body.markers.len();
                body.marker_ids = (0..m)
                    .map(|_| r.i32("marker id"))
                    .collect::<Result<_, _>>()?;
                body.marker_sizes = (0..m)
                    .map(|_| r.f32("marker size"))
                    .collect::<Result<_, _>>()?;
                body.mean_error = r.f32("mean marker error")?;
            }
            if v.at_least(2, 6) {
                body.params = r.u16("rigid body params")?;
            }
            Ok(body)
        })
        .collect()
}

fn write_rigid_bodies(
    w: &mut Writer<'_>,
    bodies: &[RigidBody],
    v: Version,
) -> Result<(), NatNetError> {
    w.count(bodies.len(), "rigid bodies")?;
    for b in bodies {
        w.i32(b.id);
        w.vec3(&b.position);
        b.orientation.iter().for_each(|&q| w.f32(q));
        write_markers(w, &b.markers, "rigid body markers")?;
        if v.at_least(2, 0) {
            let m = b.markers.len();
            if b.marker_ids.len() != m || b.marker_sizes.len() != m {
                return Err(NatNetError::Inconsistent(
                    "rigid body marker ids and sizes must match its markers",
                ));
            }
            b.marker_ids.iter().for_each(|&i| w.i32(i));
            b.marker_sizes.iter().for_each(|&s| w.f32(s));
            w.f32(b.mean_error);
        }
        if v.at_least(2, 6) {
            w.u16(b.params);
        }
    }
    Ok(())
}

fn read_frame(r: &mut Reader<'_>, v: Version) -> Result<FrameOfData, NatNetError> {
    let frame_number = r.i32("frame number")?;
    let n_sets = r.count("marker sets", 1 + 4)?;
    let marker_sets = (0..n_sets)
        .map(|_| {
            Ok(MarkerSet {
                name: r.cstring("marker set name")?,
                markers: read_markers(r, "marker set markers")?,
            })
        })
        .collect::<Result<_, NatNetError>>()?;
    let unlabelled_markers = read_markers(r, "unlabelled markers")?;
    let rigid_bodies = read_rigid_bodies(r, v)?;
    let skeletons = if v.at_least(2, 1) {
        let n = r.count("skeletons", 8)?;
        (0..n)
            .map(|_| {
                Ok(Skeleton {
                    id: r.i32("skeleton id")?,
                    rigid_bodies: read_rigid_bodies(r, v)?,
                })
            })
            .collect::<Result<_, NatNetError>>()?
    } else {
        Vec::new()
    };
    let labelled_markers = if v.at_least(2, 3) {
        let with_params = v.at_least(2, 6);
        let n = r.count("labelled markers", if with_params { 22 } else { 20 })?;
        (0..n)
            .map(|_| {
                Ok(LabelledMarker {
                    id: r.i32("labelled marker id")?,
                    position: r.vec3("labelled marker position")?,
                    size: r.f32("labelled marker size")?,
                    params: if with_params {
                        r.u16("labelled marker params")?
                    } else {
                        0
                    },
                })
            })
            .collect::<Result<_, NatNetError>>()?
    } else {
        Vec::new()
    };
    let latency = r.f32("latency")?;
    let timecode = r.u32("timecode")?;
    let timecode_sub = r.u32("timecode sub-frame")?;
    let (timestamp, params) = if v.at_least(2, 7) {
        (r.f64("timestamp")?, r.u16("frame params")?)
    } else if v.at_least(2, 6) {
        (f64::from(r.f32("timestamp")?), r.u16("frame params")?)
    } else {
        (0.0, 0)
    };
    let eod = r.i32("end of data")?;
    if eod != 0 {
        return Err(NatNetError::BadEndOfData(eod));
    }
    Ok(FrameOfData {
        frame_number,
        marker_sets,
        unlabelled_markers,
        rigid_bodies,
        skeletons,
        labelled_markers,
        latency,
        timecode,
        timecode_sub,
        timestamp,
        params,
    })
}

fn write_frame(w: &mut Writer<'_>, f: &FrameOfData, v: Version) -> Result<(), NatNetError> {
    w.i32(f.frame_number);
    w.count(f.marker_sets.len(), "marker sets")?;
    for s in &f.marker_sets {
        w.cstring(&s.name, "marker set name")?;
        write_markers(w, &s.markers, "marker set markers")?;
    }
    write_markers(w, &f.unlabelled_markers, "unlabelled markers")?;
    write_rigid_bodies(w, &f.rigid_bodies, v)?;
    if v.at_least(2, 1) {
        w.count(f.skeletons.len(), "skeletons")?;
        for s in &f.skeletons {
            w.i32(s.id);
            write_rigid_bodies(w, &s.rigid_bodies, v)?;
        }
    }
    if v.at_least(2, 3) {
        w.count(f.labelled_markers.len(), "labelled markers")?;
        for m in &f.labelled_markers {
            w.i32(m.id);
            w.vec3(&m.position);
            w.f32(m.size);
            if v.at_least(2, 6) {
                w.u16(m.params);
            }
        }
    }
    w.f32(f.latency);
    w.u32(f.timecode);
    w.u32(f.timecode_sub);
    if v.at_least(2, 7) {
        w.f64(f.timestamp);
    } else if v.at_least(2, 6) {
        w.f32(f.timestamp as f32);
    }
    if v.at_least(2, 6) {
        w.u16(f.params);
    }
    w.i32(0);
    Ok(())
}

const DATASET_MARKER_SET: i32 = 0;
const DATASET_RIGID_BODY: i32 = 1;
const DATASET_SKELETON: i32 = 2;

fn read_rigid_body_description(
    r: &mut Reader<'_>,
    v: Version,
) -> Result<RigidBodyDescription, NatNetError> {
    let name = if v.at_least(2, 0) {
        r.cstring("rigid body name")?
    } else {
        String::new()
    };
    Ok(RigidBodyDescription {
        name,
        id: r.i32("rigid body id")?,
        parent_id: r.i32("parent id")?,
        offset: r.vec3("offset")?,
    })
}

fn write_rigid_body_description(
    w: &mut Writer<'_>,
    d: &RigidBodyDescription,
    v: Version,
) -> Result<(), NatNetError> {
    if v.at_least(2, 0) {
        w.cstring(&d.name, "rigid body name")?;
    }
    w.i32(d.id);
    w.i32(d.parent_id);
    w.vec3(&d.offset);
    Ok(())
}

fn read_model_defs(r: &mut Reader<'_>, v: Version) -> Result<ModelDefs, NatNetError> {
    let n = r.count("datasets", 4 + 1)?;
    let datasets = (0..n)
        .map(|_| match r.i32("dataset type")? {
            DATASET_MARKER_SET => {
                let name = r.cstring("marker set name")?;
                let m = r.count("marker names", 1)?;
                let marker_names = (0..m)
                    .map(|_| r.cstring("marker name"))
                    .collect::<Result<_, _>>()?;
                Ok(DataDescription::MarkerSet { name, marker_names })
            }
            DATASET_RIGID_BODY => Ok(DataDescription::RigidBody(read_rigid_body_description(
                r, v,
            )?)),
            DATASET_SKELETON => {
                let name = r.cstring("skeleton name")?;
                let id = r.i32("skeleton id")?;
                let m = r.count("skeleton segments", 20)?;
                let rigid_bodies = (0..m)
                    .map(|_| read_rigid_body_description(r, v))
                    .collect::<Result<_, _>>()?;
                Ok(DataDescription::Skeleton {
                    name,
                    id,
                    rigid_bodies,
                })
            }
            other => Err(NatNetError::UnknownDataset(other)),
        })
        .collect::<Result<_, NatNetError>>()?;
    Ok(ModelDefs { datasets })
}

fn write_model_defs(w: &mut Writer<'_>, defs: &ModelDefs, v: Version) -> Result<(), NatNetError> {
    w.count(defs.datasets.len(), "datasets")?;
    for d in &defs.datasets {
        match d {
            DataDescription::MarkerSet { name, marker_names } => {
                w.i32(DATASET_MARKER_SET);
                w.cstring(name, "marker set name")?;
                w.count(marker_names.len(), "marker names")?;
                for m in marker_names {
                    w.cstring(m, "marker name")?;
                }
            }
            DataDescription::RigidBody(rb) => {
                w.i32(DATASET_RIGID_BODY);
                write_rigid_body_description(w, rb, v)?;
            }
            DataDescription::Skeleton {
                name,
                id,
                rigid_bodies,
            } => {
                w.i32(DATASET_SKELETON);
                w.cstring(name, "skeleton name")?;
                w.i32(*id);
                w.count(rigid_bodies.len(), "skeleton segments")?;
                for rb in rigid_bodies {
                    write_rigid_body_description(w, rb, v)?;
                }
            }
        }
    }
    Ok(())
}
