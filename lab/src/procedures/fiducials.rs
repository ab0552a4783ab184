//! Touching the mock-up's fiducials by hand (thesis §6.5): the calibrated pointer's tip is
//! seated in each fiducial's centre-drill mark and held still while the tracker records;
//! the tip is averaged in K (fixed mock-up) or in the mock-up marker's frame Mi (mobile).
//! A person re-holds the pointer when the tracker loses it or Mi (blobs merging in a
//! camera). The fiducial positions then go to core's registration and verification.

use super::pointer::CalibratedPointer;
use crate::bench::Optics;
use crate::error::{LabError, Result};
use crate::measure::{
    MOCKUP_BODY, MeasuredIn, POINTER_BODY, measure_tip, pointer_u_t_i, tool_scene,
};
use crate::operator::Step;
use crate::params::ErrorParams;
use crate::placement::{Mount, w_t_m};
use crate::scenes::{Motion, Tremor, touching};
use crate::seeds::stage_rng;
use nalgebra::{Point3, Rotation3, Vector3};
use navtwin_core::Pose;
use navtwin_model::tools::Pointer;
use navtwin_sim::mockup::Mockup;
use navtwin_sim::rigid_body::RigidBodyDef;
use navtwin_sim::scene::Sphere;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// Most holds a person tries on one fiducial before giving up.
pub const MAX_HOLDS: usize = 10;

/// How the hand holds the pointer on a fiducial.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TouchSettings {
    /// Lean of the pointer's shaft from vertical when touching (rad), sideways (+y), so that
    /// the marker stays clear of the mock-up's marker Mi at −x.
    pub lean_rad: f64,
    /// Spread of how the hand holds it from touch to touch, per axis (rad, 1σ).
    pub hold_spread_rad: f64,
}

impl Default for TouchSettings {
    /// The thesis' operator as the scenario files describe him: the shaft 20° from
    /// vertical, the hold varying by ~10° from touch to touch.
    fn default() -> Self {
        Self {
            lean_rad: 0.349066,
            hold_spread_rad: 0.1745,
        }
    }
}

impl TouchSettings {
    /// Refuses non-finite angles and a negative spread.
    pub fn validate(&self) -> Result<()> {
        if !(self.lean_rad.is_finite()
            && self.hold_spread_rad.is_finite()
            && self.hold_spread_rad >= 0.0)
        {
            return Err(LabError::invalid(
                "touch",
                "lean_rad and hold_spread_rad must be finite, the spread ≥ 0",
            ));
        }
        Ok(())
    }
}

/// The mock-up on its mount as the procedure meets it: the part as manufactured, where it
/// stands, the bodies defined in the tracker (pointer, and Mi when mobile) and Mi's spheres
/// standing in the cameras' view.
#[derive(Debug, Clone)]
pub struct MockupStation {
    /// The mock-up as manufactured.
    pub mockup: Mockup,
    /// Fixed or mobile.
    pub mount: Mount,
    /// Mi's body (mobile), as defined in the tracker.
    pub reference: Option<RigidBodyDef>,
    /// Mi's spheres in W (mobile), else empty.
    pub fixed: Vec<Sphere>,
}

impl MockupStation {
    /// Places `mockup` on `mount`; when mobile, defines its marker Mi ([`MOCKUP_BODY`], id 2)
    /// on `optics`.
    pub fn place(optics: Optics, mockup: Mockup, mount: Mount, seed: u64) -> Result<Self> {
        if mount == Mount::Fixed {
            return Ok(Self {
                mockup,
                mount,
                reference: None,
                fixed: vec![],
            });
        }
        let w_t_mi = w_t_m(mount) * mockup.nominal.m_t_mi;
        let fixed = mockup
            .nominal
            .marker
            .spheres_in(&w_t_mi)
            .map(|c| Sphere {
                center: c,
                radius_mm: mockup.nominal.marker.sphere_radius_mm,
            })
            .collect();
        let step = Step::stand(
            format!("Place the mobile mock-up with its marker ({MOCKUP_BODY}) in view"),
            Self::marker_scene(&mockup, mount),
        );
        let reference = optics.define_body(&step, &[], 2, MOCKUP_BODY, seed)?;
        Ok(Self {
            mockup,
            mount,
            reference: Some(reference),
            fixed,
        })
    }

    /// The mock-up's marker Mi standing on `mount`, as a scene.
    pub fn marker_scene(mockup: &Mockup, mount: Mount) -> crate::scenes::ToolScene {
        tool_scene(
            &mockup.nominal.marker,
            Pose::identity(),
            Motion::Keyframes {
                poses: vec![(0.0, w_t_m(mount) * mockup.nominal.m_t_mi)],
            },
        )
    }

    /// `W_T_Mi` (mobile) — where the tracked marker really stands.
    pub fn w_t_mi(&self) -> Pose {
        w_t_m(self.mount) * self.mockup.nominal.m_t_mi
    }

    /// The bodies a touch records: the pointer's, and Mi's when mobile.
    pub fn bodies(&self, pointer: &CalibratedPointer) -> Vec<RigidBodyDef> {
        std::iter::once(pointer.body.clone())
            .chain(self.reference.clone())
            .collect()
    }

    /// The scene of the pointer held on fiducial `i` by a hand whose hold and seat are drawn
    /// from `label`'s stream, with Mi's spheres standing by.
    pub fn touch_scene(
        &self,
        params: &ErrorParams,
        pointer: &Pointer,
        touch: &TouchSettings,
        i: usize,
        seed: u64,
        label: &str,
    ) -> crate::scenes::ToolScene {
        let mut rng = stage_rng(seed, label);
        let mut normal = |s: f64| -> f64 {
            let z: f64 = StandardNormal.sample(&mut rng);
            z * s
        };
        let seat = Vector3::new(
            normal(params.pointer.tip_seat_mm),
            normal(params.pointer.tip_seat_mm),
            0.0,
        );
        let tip_w = w_t_m(self.mount).transform_point(&self.mockup.fiducials[i]) + seat;
        let hold = Rotation3::new(Vector3::new(
            normal(touch.hold_spread_rad),
            normal(touch.hold_spread_rad),
            normal(touch.hold_spread_rad),
        ));
        let lean = Rotation3::from_axis_angle(&Vector3::x_axis(), -touch.lean_rad);
        let shaft = hold * lean * Vector3::z();
        let mut scene = tool_scene(
            &pointer.marker,
            pointer_u_t_i(pointer),
            Motion::Held {
                w_t_u: touching(tip_w, shaft, Vector3::x()),
                tremor: Tremor::of_hand(&params.hand, seed, &format!("{label}/tremor")),
            },
        );
        scene.fixed = self.fixed.clone();
        scene
    }
}

/// The fiducials of one round of touches, in mock-up order, and how many re-holds they took.
#[derive(Debug, Clone, PartialEq)]
pub struct Touches {
    /// The tip averaged per fiducial: in K (fixed mount) or in Mi (mobile).
    pub measured: Vec<Point3<f64>>,
    /// Holds repeated because the tracker lost the pointer or Mi.
    pub reholds: usize,
}

/// Touches the first `count` fiducials once (round `round`, labels
/// `try/{round}/fiducial/{i}/hold/{attempt}`), `frames` frames each: in parallel on the sim,
/// in order live. A fiducial counts when at least half its frames are usable.
#[allow(clippy::too_many_arguments)]
pub fn touch_fiducials(
    optics: Optics,
    params: &ErrorParams,
    station: &MockupStation,
    pointer: &Pointer,
    cal: &CalibratedPointer,
    touch: &TouchSettings,
    count: usize,
    frames: usize,
    seed: u64,
    round: usize,
) -> Result<Touches> {
    let frame = match station.mount {
        Mount::Fixed => MeasuredIn::Tracker,
        Mount::Mobile => MeasuredIn::Body(MOCKUP_BODY),
    };
    let bodies = station.bodies(cal);
    let count = count.min(station.mockup.fiducials.len());
    let measured = optics.for_each(count, |i| {
        let mut last = None;
        for attempt in 0..MAX_HOLDS {
            let label = format!("try/{round}/fiducial/{i}/hold/{attempt}");
            let scene = station.touch_scene(params, pointer, touch, i, seed, &label);
            // A try is held with one grip; a hold that failed is re-gripped.
            let grip_label = if attempt == 0 {
                format!("try/{round}")
            } else {
                label.clone()
            };
            let again = last
                .as_ref()
                .map_or(String::new(), |why| format!(" again ({why})"));
            let mut step = Step::hand(
                format!(
                    "Try {}: place the pointer's tip on fiducial {} (x rank {}, y rank {}) \
                     and hold it still{again}",
                    round + 1,
                    i + 1,
                    i / 6 + 1,
                    i % 6 + 1
                ),
                scene,
            );
            step.hold(&params.hand, seed, &grip_label)?;
            let rec = optics.record(&step, &bodies, frames, seed, &label)?;
            match measure_tip(&rec, POINTER_BODY, &cal.tip_in_marker, frame) {
                Ok(sample) if sample.n * 2 >= frames => return Ok((sample.mean, attempt)),
                Ok(sample) => last = Some(format!("only {} of {frames} frames usable", sample.n)),
                Err(e) => last = Some(e.to_string()),
            }
        }
        Err(LabError::procedure(
            format!("fiducial {i}"),
            format!(
                "no usable measurement in {MAX_HOLDS} holds ({})",
                last.unwrap_or_default()
            ),
        ))
    })?;
    Ok(Touches {
        reholds: measured.iter().map(|m| m.1).sum(),
        measured: measured.into_iter().map(|m| m.0).collect(),
    })
}
