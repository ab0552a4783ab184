//! Measuring with the tracker, as Motive's user and the thesis' scripts do: defining a rigid
//! body from the markers in view, recording tool poses, and the tip of the calibrated
//! pointer averaged in K or in a reference body's frame. The simulated versions run a fresh
//! tracker over a scene (seeded by the step's label); the procedures ([`crate::procedures`])
//! reach them through the bench ([`crate::bench::Optics`]).

use crate::calibrated_tracker::CalibratedTracker;
use crate::error::{LabError, Result};
use crate::scenes::{Motion, ToolScene};
use crate::seeds::stage_seed;
use nalgebra::{Matrix3, Point3, Rotation3, Vector3};
use navtwin_core::sampling::{PointSample, summarize};
use navtwin_core::{Pose, TrackerFrame};
use navtwin_model::tools::{MarkerLayout, Pointer};
use navtwin_sim::rigid_body::RigidBodyDef;

/// `U_T_I` of the sim's pointer in the scenes' tip convention (U's z along the shaft from
/// the tip to the marker, U's x along the marker plane's normal): the sim's I has the
/// shaft along +Y_I and the marker in its XY plane, so x_U = Z_I, y_U = X_I, z_U = Y_I.
pub fn pointer_u_t_i(pointer: &Pointer) -> Pose {
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[
        Vector3::y(),
        Vector3::z(),
        Vector3::x(),
    ]));
    Pose::from_parts(r, Vector3::new(0.0, 0.0, pointer.tip_distance_mm))
}

/// A scene of one marker layout moving as `motion` (tip convention of [`pointer_u_t_i`]).
pub fn tool_scene(marker: &MarkerLayout, u_t_i: Pose, motion: Motion) -> ToolScene {
    ToolScene {
        spheres_i: marker.spheres.clone(),
        radius_mm: marker.sphere_radius_mm,
        u_t_i,
        motion,
        fixed: vec![],
        grip: None,
    }
}

/// Defines a rigid body from the first frame in which all of the scene's tool spheres are
/// reconstructed (origin at their centroid, axes = K), as Motive's "create from selected
/// markers" does. Other rigid bodies already defined are passed in `known`.
pub fn define_body(
    lab: &CalibratedTracker,
    scene: ToolScene,
    known: &[RigidBodyDef],
    id: i32,
    name: &str,
    seed: u64,
) -> Result<RigidBodyDef> {
    let n = scene.spheres_i.len();
    let mut tracker = lab.tracker(scene, stage_seed(seed, &format!("define/{name}")))?;
    for def in known {
        tracker.define_rigid_body(def.clone())?;
    }
    for _ in 0..100 {
        crate::scenes::hold_for_next_frame(&mut tracker);
        let f = tracker.frame()?;
        if f.unlabelled.len() == n {
            return Ok(RigidBodyDef::from_markers(id, name, &f.unlabelled)?.0);
        }
    }
    Err(LabError::procedure(
        name,
        format!("its {n} spheres were never all reconstructed at once"),
    ))
}

/// Records `frames` tracker frames of a scene with the given bodies defined.
pub fn record(
    lab: &CalibratedTracker,
    scene: ToolScene,
    bodies: &[RigidBodyDef],
    frames: usize,
    seed: u64,
    label: &str,
) -> Result<Vec<TrackerFrame>> {
    let mut tracker = lab.tracker(scene, stage_seed(seed, label))?;
    for def in bodies {
        tracker.define_rigid_body(def.clone())?;
    }
    let recorded = (0..frames)
        .map(|_| {
            crate::scenes::hold_for_next_frame(&mut tracker);
            tracker.frame().map_err(LabError::from)
        })
        .collect::<Result<Vec<_>>>()?;
    crate::observe::notify(|o| o.tracker_frames(&recorded));
    Ok(recorded)
}

/// The valid poses of body `name` in a recording (`K_T_body`).
pub fn poses_of(frames: &[TrackerFrame], name: &str) -> Vec<Pose> {
    frames
        .iter()
        .filter_map(|f| f.body(name))
        .filter(|b| b.tracking_valid)
        .map(|b| b.pose)
        .collect()
}

/// Where the measured point is expressed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MeasuredIn {
    /// The tracker frame K (fixed mock-up).
    Tracker,
    /// The frame of the reference body with this name (mobile mock-up: Mi).
    Body(&'static str),
}

/// Measures the pointer's tip from a recording: per frame `K_T_I · tip_I` (and, for
/// [`MeasuredIn::Body`], mapped into that body), frames where a needed body is not valid
/// are skipped; the points are averaged.
pub fn measure_tip(
    frames: &[TrackerFrame],
    pointer: &str,
    tip_in_marker: &Vector3<f64>,
    frame: MeasuredIn,
) -> Result<PointSample> {
    let tip = Point3::from(*tip_in_marker);
    let points: Vec<Point3<f64>> = frames
        .iter()
        .filter_map(|f| {
            let i = f.body(pointer).filter(|b| b.tracking_valid)?;
            let k = i.pose.transform_point(&tip);
            match frame {
                MeasuredIn::Tracker => Some(k),
                MeasuredIn::Body(name) => {
                    let r = f.body(name).filter(|b| b.tracking_valid)?;
                    Some(r.pose.inverse().transform_point(&k))
                }
            }
        })
        .collect();
    if points.is_empty() {
        let valid = |name: &str| {
            frames
                .iter()
                .filter(|f| f.body(name).is_some_and(|b| b.tracking_valid))
                .count()
        };
        let reference = match frame {
            MeasuredIn::Tracker => String::new(),
            MeasuredIn::Body(name) => format!(", {name} valid in {}", valid(name)),
        };
        return Err(LabError::procedure(
            pointer,
            format!(
                "no usable frame of {}: {pointer} valid in {}{reference}, markers seen {}",
                frames.len(),
                valid(pointer),
                frames.first().map_or(0, |f| f.unlabelled.len()
                    + f.rigid_bodies
                        .iter()
                        .map(|b| b.markers.len())
                        .sum::<usize>())
            ),
        ));
    }
    Ok(summarize(&points)?)
}

/// The pointer's rigid-body name in the tracker (Motive's, and the sim's).
pub const POINTER_BODY: &str = "Stylus";

/// The mock-up marker Mi's rigid-body name.
pub const MOCKUP_BODY: &str = "Reference";
