//! Pointer calibration by hand (thesis §6.3): the pointer body defined in the tracker as
//! Motive does, then rocked about its seated tip; the tip offset in I by core's pivot least
//! squares (the algebraic pivot fit of SlicerIGT's pivot calibration).

use crate::bench::Optics;
use crate::calibrated_tracker::CalibratedTracker;
use crate::error::Result;
use crate::measure::{POINTER_BODY, pointer_u_t_i, poses_of, tool_scene};
use crate::operator::Step;
use crate::params::HandParams;
use crate::placement::pointer_station;
use crate::scenes::{Motion, Tremor};
use nalgebra::{Point3, Vector3};
use navtwin_core::{PivotCalibration, PivotSettings, calibrate_pivot};
use navtwin_model::tools::Pointer;
use navtwin_sim::rigid_body::RigidBodyDef;

/// Seconds per cone turn when pivoting for a calibration.
pub const PIVOT_PERIOD_S: f64 = 2.5;

/// The pointer's definition and calibration as the verification and navigation use it.
#[derive(Debug, Clone)]
pub struct CalibratedPointer {
    /// The rigid body as defined in the tracker.
    pub body: RigidBodyDef,
    /// The tip in the body frame, from the pivot calibration.
    pub tip_in_marker: Vector3<f64>,
    /// The pivot calibration's mean distance (mm).
    pub pivot_mean_mm: f64,
}

/// The pointer moving as `motion` (tip convention of [`pointer_u_t_i`]), as a step.
pub fn pointer_step(pointer: &Pointer, motion: Motion, instruction: impl Into<String>) -> Step {
    Step::hand(
        instruction,
        tool_scene(&pointer.marker, pointer_u_t_i(pointer), motion),
    )
}

/// Defines the pointer body (id 1, [`POINTER_BODY`]; live: the body Motive streams).
pub fn define_pointer(optics: Optics, pointer: &Pointer, seed: u64) -> Result<RigidBodyDef> {
    let step = pointer_step(
        pointer,
        Motion::Held {
            w_t_u: pointer_station(),
            tremor: Tremor::none(),
        },
        format!("Hold the pointer ({POINTER_BODY}) still in view of the cameras"),
    );
    optics.define_body(&step, &[], 1, POINTER_BODY, seed)
}

/// The poses of one pivot by hand at the pointer station: `frames` frames of the hand
/// rocking the pointer on a cone of `hand.pivot_cone_rad`, one turn every `period_s`.
#[allow(clippy::too_many_arguments)]
pub fn record_pivot_by_hand(
    optics: Optics,
    hand: &HandParams,
    pointer: &Pointer,
    body: &RigidBodyDef,
    frames: usize,
    period_s: f64,
    seed: u64,
    label: &str,
) -> Result<Vec<navtwin_core::Pose>> {
    let (w_t_u, cone_rad) = hand.pivot_of_trial(pointer_station(), seed, label);
    let mut step = pointer_step(
        pointer,
        Motion::Pivot {
            w_t_u,
            cone_rad,
            period_s,
            tremor: Tremor::of_hand(hand, seed, &format!("{label}/tremor")),
        },
        format!(
            "Pivot: seat the pointer's tip in the divot and start rocking it about the tip \
             (a cone, one turn every {period_s} s) for {frames} frames"
        ),
    );
    step.hold(hand, seed, label)?;
    let rec = optics.record(&step, std::slice::from_ref(body), frames, seed, label)?;
    Ok(poses_of(&rec, POINTER_BODY))
}

/// The lab's pivot calibration of recorded poses (core's `calibrate_pivot`), shown to the
/// observer.
pub fn fit_pivot(poses: &[navtwin_core::Pose]) -> Result<PivotCalibration> {
    let cal = calibrate_pivot(poses, &PivotSettings::default());
    crate::observe::notify(|o| o.pivot_result(poses, &cal));
    Ok(cal?)
}

/// One pivot calibration by hand at the pointer station ([`record_pivot_by_hand`], then
/// [`fit_pivot`]).
#[allow(clippy::too_many_arguments)]
pub fn pivot_by_hand(
    optics: Optics,
    hand: &HandParams,
    pointer: &Pointer,
    body: &RigidBodyDef,
    frames: usize,
    period_s: f64,
    seed: u64,
    label: &str,
) -> Result<PivotCalibration> {
    fit_pivot(&record_pivot_by_hand(
        optics, hand, pointer, body, frames, period_s, seed, label,
    )?)
}

/// Calibrates the pointer: defines it, then one pivot by hand of `frames` frames
/// (label `pointer/pivot`).
pub fn calibrate_pointer(
    optics: Optics,
    hand: &HandParams,
    pointer: &Pointer,
    frames: usize,
    seed: u64,
) -> Result<CalibratedPointer> {
    let body = define_pointer(optics, pointer, seed)?;
    let pivot = pivot_by_hand(
        optics,
        hand,
        pointer,
        &body,
        frames,
        PIVOT_PERIOD_S,
        seed,
        "pointer/pivot",
    )?;
    Ok(CalibratedPointer {
        body,
        tip_in_marker: pivot.tip_in_marker,
        pivot_mean_mm: pivot.mean_distance,
    })
}

/// The pointer's true tip in the tracker's body frame (the simulated lab's ground truth,
/// for the error budget's perfect pointer calibration): the body's spheres as defined are
/// fitted to the true spheres mapped into K.
pub fn true_tip_in_body(
    lab: &CalibratedTracker,
    pointer: &Pointer,
    body: &RigidBodyDef,
) -> Result<Vector3<f64>> {
    let k_t_i = lab.k_t_w * pointer_station() * pointer_u_t_i(pointer);
    let true_k: Vec<Point3<f64>> = pointer.marker.spheres_in(&k_t_i).collect();
    // The definition's sphere order is the reconstruction's: pair each with the nearest.
    let c = navtwin_core::registration::centroid(&true_k);
    let paired: Vec<Point3<f64>> = body
        .markers_b
        .iter()
        .map(|b| {
            let target = c + b.coords;
            *true_k
                .iter()
                .min_by(|x, y| (*x - target).norm().total_cmp(&(*y - target).norm()))
                .unwrap_or(&target)
        })
        .collect();
    let k_t_body = navtwin_core::fit_rigid(&paired, &body.markers_b)?;
    let tip_k = k_t_i.transform_point(&Point3::from(pointer.i_t_u().translation()));
    Ok(k_t_body.inverse().transform_point(&tip_k).coords)
}
