//! Between NatNet frames (metres, f32) and core's [`TrackerFrame`] (millimetres, f64).

use super::codec::{FrameOfData, LabelledMarker, MarkerSet, ModelDefs, RigidBody};
use super::error::NatNetError;
use nalgebra::Point3;
use navtwin_core::{Pose, RigidBodyState, TrackerFrame};
use std::collections::HashMap;

/// Millimetres per metre: NatNet speaks metres, navtwin millimetres.
pub const MM_PER_M: f64 = 1000.0;

/// Labelled-marker params bit 1: the position came from the point-cloud solver (what
/// Motive 1.7.2 sets on every labelled marker of a tracked body).
const POINT_CLOUD_SOLVED: u16 = 0x02;

fn to_mm(p: &[f32; 3]) -> Point3<f64> {
    Point3::new(
        f64::from(p[0]) * MM_PER_M,
        f64::from(p[1]) * MM_PER_M,
        f64::from(p[2]) * MM_PER_M,
    )
}

fn to_m(p: &Point3<f64>) -> [f32; 3] {
    [
        (p.x / MM_PER_M) as f32,
        (p.y / MM_PER_M) as f32,
        (p.z / MM_PER_M) as f32,
    ]
}

/// Rigid-body names by streaming id, from the model definitions.
pub fn body_names(defs: &ModelDefs) -> HashMap<i32, String> {
    defs.rigid_bodies()
        .map(|rb| (rb.id, rb.name.clone()))
        .collect()
}

/// Maps a decoded frame to core's tracker frame: metres → mm; names from `names` (an id
/// missing there is named by its number). `latency_ms` is given by the caller because
/// NatNet 2.7 carries no exposure-to-output latency (Motive 1.7.2 writes its timestamp
/// into the latency field). A body whose quaternion has no direction (Motive zeroes
/// untracked bodies) gets the identity orientation and `tracking_valid = false`.
pub fn to_tracker_frame(
    frame: &FrameOfData,
    names: &HashMap<i32, String>,
    latency_ms: f64,
) -> Result<TrackerFrame, NatNetError> {
    let frame_number = u64::try_from(frame.frame_number)
        .map_err(|_| NatNetError::Inconsistent("negative frame number"))?;
    let rigid_bodies = frame
        .rigid_bodies
        .iter()
        .map(|b| {
            let position = to_mm(&b.position);
            let q = b.orientation.map(f64::from);
            let (pose, usable) = match Pose::from_position_quaternion(position.coords.into(), q) {
                Ok(pose) => (pose, true),
                Err(_) if position.coords.iter().all(|c| c.is_finite()) => {
                    (Pose::from_translation(position.coords), false)
                }
                Err(_) => return Err(NatNetError::Inconsistent("non-finite rigid body pose")),
            };
            Ok(RigidBodyState {
                id: b.id,
                name: names
                    .get(&b.id)
                    .cloned()
                    .unwrap_or_else(|| b.id.to_string()),
                pose,
                markers: b.markers.iter().map(to_mm).collect(),
                mean_error_mm: f64::from(b.mean_error) * MM_PER_M,
                tracking_valid: usable && b.tracking_valid(),
            })
        })
        .collect::<Result<_, _>>()?;
    Ok(TrackerFrame {
        frame_number,
        timestamp_s: frame.timestamp,
        latency_ms,
        rigid_bodies,
        unlabelled: frame.unlabelled_markers.iter().map(to_mm).collect(),
    })
}

/// Builds the frame Motive 1.7.2 would stream for a tracker frame: one marker set per
/// rigid body (named after it) plus "all"; the bodies with marker ids 1, 2, … and the given
/// marker size (m); the labelled markers; the timestamp also in the latency field, as
/// Motive 1.7.2 does; timecode 0.
pub fn from_tracker_frame(frame: &TrackerFrame, marker_size_m: f32) -> FrameOfData {
    let body_markers =
        |b: &RigidBodyState| -> Vec<[f32; 3]> { b.markers.iter().map(to_m).collect() };
    let mut marker_sets: Vec<MarkerSet> = frame
        .rigid_bodies
        .iter()
        .map(|b| MarkerSet {
            name: b.name.clone(),
            markers: body_markers(b),
        })
        .collect();
    marker_sets.push(MarkerSet {
        name: "all".into(),
        markers: marker_sets.iter().flat_map(|s| s.markers.clone()).collect(),
    });
    // Marker ids run 1, 2, … over all bodies: unique in the frame, and for one body the
    // 1..n of the Motive 1.7.2 captures.
    let mut first_id = 1;
    let rigid_bodies = frame
        .rigid_bodies
        .iter()
        .map(|b| {
            let n = b.markers.len() as i32;
            let q = b.pose.quaternion_xyzw();
            let marker_ids = (first_id..first_id + n).collect();
            first_id += n;
            RigidBody {
                id: b.id,
                position: to_m(&Point3::from(b.pose.translation())),
                orientation: q.map(|c| c as f32),
                markers: body_markers(b),
                marker_ids,
                marker_sizes: vec![marker_size_m; b.markers.len()],
                mean_error: (b.mean_error_mm / MM_PER_M) as f32,
                params: u16::from(b.tracking_valid),
            }
        })
        .collect();
    let labelled_markers = frame
        .rigid_bodies
        .iter()
        .flat_map(|b| b.markers.iter())
        .enumerate()
        .map(|(i, p)| LabelledMarker {
            id: i as i32 + 1,
            position: to_m(p),
            size: marker_size_m,
            params: POINT_CLOUD_SOLVED,
        })
        .collect();
    FrameOfData {
        frame_number: frame.frame_number as i32,
        marker_sets,
        unlabelled_markers: frame.unlabelled.iter().map(to_m).collect(),
        rigid_bodies,
        skeletons: Vec::new(),
        labelled_markers,
        latency: frame.timestamp_s as f32,
        timecode: 0,
        timecode_sub: 0,
        timestamp: frame.timestamp_s,
        params: 0,
    }
}
