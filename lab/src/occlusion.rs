//! The operator's hand and the pointer's shaft as opaque solids that hide marker spheres
//! from a camera, and how a hand-held trial differs from the last (issue 29.4): a new grip
//! on the shaft every trial and, when pivoting, a new cone. A rival model, off unless
//! `[hand.occlusion] enabled` (`scenarios/params.toml`). The model only (its parameters,
//! the hand, the hold, the [`Grip`]): a step's tool gets its grip from
//! [`crate::operator::Step::hold`], a pivot its cone from
//! [`crate::params::HandParams::pivot_of_trial`], and the tracker's occluders follow the hand
//! by [`crate::scenes::hold_for_next_frame`].
//!
//! Sizes are anthropometric, declared in `params.toml` before any run scored the mechanism:
//! the hand's breadth across the metacarpal heads of British adults aged 19–65 (Pheasant,
//! *Bodyspace*, as tabulated in A. Chan's "Online anthropometry", City University of Hong
//! Kong, dimension 29), its length from the wrist crease to the middle fingertip (Ibeachu,
//! Abu & Didia 2011, Asian J. Med. Sci. 3(8):146–150) and the middle finger's length
//! (Chatzıoglou, Pınar & Govsa 2024, Anat. Cell Biol. 57(2)); the palm's thickness, the
//! fingers' depth and the shaft's diameter are assumptions stated there. One operator did
//! the lab's procedures, so the hand's size is drawn once a seed (`operator/hand`); the
//! hold (where on the shaft, from which side, how steep) is drawn every trial.
//!
//! Geometry, in the tip frame U (z along the shaft from the tip to the marker, x the marker
//! plane's normal): the shaft a capsule of its radius from the tip to the marker's lowest
//! sphere; the fingers pinching it a capsule coaxial with the shaft, half the hand's breadth
//! long, centred on the grip point; the palm a rectangle swept by a sphere of half the
//! palm's thickness (outer size: the hand's breadth across, the palm's length — hand length
//! less the middle finger — outwards), leaving the fingers at the hold's azimuth about the
//! shaft and rising towards the marker by its elevation (a pen-like grip). The sim's tracker
//! takes opaque spheres as occluders (`SimTracker::set_occluders`): a sphere is hidden from a
//! camera when the segment from the camera's centre to the sphere's centre passes through
//! one. So each solid is a row (capsule) or a grid (swept rectangle) of spheres of its
//! radius spaced at half that radius; between neighbours the envelope dips by at most 7 % of
//! the radius (a grid cell's centre, 1 − √(1 − 1/8)).

use crate::error::{LabError, Result};
use crate::seeds::stage_rng;
use nalgebra::{Point3, Rotation3, Unit, Vector3};
use navtwin_core::Pose;
use navtwin_core::seeded::SeededRng;
use navtwin_sim::scene::Sphere;
use rand::RngExt;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

/// Holds drawn before a trial gives up finding one that keeps the hand clear of the marker.
const MAX_HOLD_DRAWS: usize = 100;

/// A hand measure's mean and standard deviation for men and for women (mm).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BySex {
    /// Men's mean (mm).
    pub men_mean_mm: f64,
    /// Men's standard deviation (mm).
    pub men_sd_mm: f64,
    /// Women's mean (mm).
    pub women_mean_mm: f64,
    /// Women's standard deviation (mm).
    pub women_sd_mm: f64,
}

impl BySex {
    fn at(&self, woman: bool, z: f64) -> f64 {
        if woman {
            self.women_mean_mm + z * self.women_sd_mm
        } else {
            self.men_mean_mm + z * self.men_sd_mm
        }
    }

    fn values(&self) -> [f64; 4] {
        [
            self.men_mean_mm,
            self.men_sd_mm,
            self.women_mean_mm,
            self.women_sd_mm,
        ]
    }
}

/// The hand and shaft as occluders, and the trial-to-trial variation (`[hand.occlusion]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OcclusionParams {
    /// The switch: off, no hand or shaft hides anything and every trial is held alike.
    pub enabled: bool,
    /// Probability that the operator is a woman.
    pub women_fraction: f64,
    /// Hand breadth across the metacarpal heads.
    pub hand_breadth_mm: BySex,
    /// Hand length, wrist crease to the middle fingertip.
    pub hand_length_mm: BySex,
    /// Middle finger length (mm): the palm's length is the hand's less this.
    pub middle_finger_mm: f64,
    /// Thickness of the palm (mm).
    pub palm_thickness_mm: f64,
    /// Depth of the fingers pinching the shaft, from the shaft's surface (mm).
    pub finger_depth_mm: f64,
    /// Diameter of the pointer's shaft (mm).
    pub shaft_diameter_mm: f64,
    /// Where on the free shaft the fingers hold it, as a fraction of the tip-to-marker
    /// length: drawn uniformly in this range each trial.
    pub grip_height_fraction: [f64; 2],
    /// How steeply the palm rises from the fingers towards the marker, from square to the
    /// shaft (rad): drawn uniformly in this range each trial.
    pub elevation_rad: [f64; 2],
    /// Pivoting: the cone's centre line tilted from the station's by up to this (rad,
    /// uniform, in a uniform direction) each trial.
    pub pivot_axis_tilt_rad: f64,
    /// Pivoting: the cone's half-angle drawn uniformly within ± this of
    /// `hand.pivot_cone_rad` each trial (rad).
    pub pivot_cone_spread_rad: f64,
}

/// The operator's hand: drawn once a seed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HandSize {
    /// Breadth across the metacarpal heads (mm).
    pub breadth_mm: f64,
    /// Palm length, wrist crease to the knuckles (mm).
    pub palm_length_mm: f64,
}

/// How the hand holds the shaft in one trial.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Hold {
    /// Height of the grip point above the tip (mm).
    pub grip_height_mm: f64,
    /// Side of the shaft the palm leaves from: azimuth about U's z from U's x (rad).
    pub azimuth_rad: f64,
    /// Rise of the palm towards the marker from square to the shaft (rad).
    pub elevation_rad: f64,
}

/// The hand and the shaft of one trial as opaque spheres in the tip frame U.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Grip {
    /// The occluding spheres in U: the hand's first, then the shaft's.
    pub solids_u: Vec<Sphere>,
}

/// A uniform draw in `[lo, hi]`.
fn uniform(rng: &mut SeededRng, [lo, hi]: [f64; 2]) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

/// Spheres of radius `r` from `a` to `b`, at most `r`/2 apart.
fn capsule(a: Point3<f64>, b: Point3<f64>, r: f64, out: &mut Vec<Sphere>) {
    let n = ((b - a).norm() / (0.5 * r)).ceil().max(1.0) as usize;
    out.extend((0..=n).map(|k| Sphere {
        center: a + (b - a) * (k as f64 / n as f64),
        radius_mm: r,
    }));
}

/// Spheres of radius `r` over the rectangle `corner + s·u + t·v` (s, t in 0..1), at most
/// `r`/2 apart along each side.
fn swept_rectangle(
    corner: Point3<f64>,
    u: Vector3<f64>,
    v: Vector3<f64>,
    r: f64,
    out: &mut Vec<Sphere>,
) {
    let steps = |side: &Vector3<f64>| (side.norm() / (0.5 * r)).ceil().max(1.0) as usize;
    let (nu, nv) = (steps(&u), steps(&v));
    for i in 0..=nu {
        for j in 0..=nv {
            out.push(Sphere {
                center: corner + u * (i as f64 / nu as f64) + v * (j as f64 / nv as f64),
                radius_mm: r,
            });
        }
    }
}

impl OcclusionParams {
    /// Refuses non-finite or negative sizes, a fraction outside [0, 1], empty ranges.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: &str| Err(LabError::invalid("hand.occlusion", m));
        let sizes = self
            .hand_breadth_mm
            .values()
            .into_iter()
            .chain(self.hand_length_mm.values())
            .chain([
                self.middle_finger_mm,
                self.palm_thickness_mm,
                self.finger_depth_mm,
                self.shaft_diameter_mm,
                self.pivot_axis_tilt_rad,
                self.pivot_cone_spread_rad,
            ]);
        if sizes
            .into_iter()
            .any(|v| !navtwin_core::finite::is_non_negative(v))
        {
            return bad("sizes, spreads and tilts must be finite and ≥ 0");
        }
        if !(0.0..=1.0).contains(&self.women_fraction) {
            return bad("women_fraction must lie in [0, 1]");
        }
        let [g0, g1] = self.grip_height_fraction;
        let [e0, e1] = self.elevation_rad;
        if !(0.0 <= g0 && g0 <= g1 && g1 <= 1.0 && e0.is_finite() && e1.is_finite() && e0 <= e1) {
            return bad("grip_height_fraction within [0, 1] and elevation_rad as [low, high]");
        }
        Ok(())
    }

    /// The operator's hand for `seed` (stream `operator/hand`): a woman with probability
    /// `women_fraction`, then one standard score for both measures (a hand scales as one),
    /// cut at ±3.
    pub fn operator_hand(&self, seed: u64) -> HandSize {
        let mut rng = stage_rng(seed, "operator/hand");
        let woman = rng.random::<f64>() < self.women_fraction;
        let z: f64 = StandardNormal.sample(&mut rng);
        let z = z.clamp(-3.0, 3.0);
        let length = self.hand_length_mm.at(woman, z);
        HandSize {
            breadth_mm: self.hand_breadth_mm.at(woman, z).max(0.0),
            palm_length_mm: (length - self.middle_finger_mm).max(0.0),
        }
    }

    /// The hand's solids (fingers, then palm) in U for a hold.
    fn hand_solids(&self, hand: &HandSize, hold: &Hold) -> Vec<Sphere> {
        let mut out = Vec::new();
        let grip = Point3::new(0.0, 0.0, hold.grip_height_mm);
        let r_fingers = 0.5 * self.shaft_diameter_mm + self.finger_depth_mm;
        let half = Vector3::new(0.0, 0.0, 0.25 * hand.breadth_mm);
        capsule(grip - half, grip + half, r_fingers, &mut out);
        let (s, c) = hold.azimuth_rad.sin_cos();
        let out_h = Vector3::new(c, s, 0.0);
        let (se, ce) = hold.elevation_rad.sin_cos();
        let along = out_h * ce + Vector3::z() * se;
        let across = Vector3::z().cross(&out_h);
        let r = 0.5 * self.palm_thickness_mm;
        let length = (hand.palm_length_mm - 2.0 * r).max(0.0);
        let breadth = (hand.breadth_mm - 2.0 * r).max(0.0);
        let corner = grip + along * (r_fingers + r) - across * (0.5 * breadth);
        swept_rectangle(corner, along * length, across * breadth, r, &mut out);
        out
    }

    /// The grip of `hold`: the hand's solids, then the shaft's from the tip to
    /// `shaft_top_mm`.
    pub fn grip(&self, hand: &HandSize, hold: &Hold, shaft_top_mm: f64) -> Grip {
        let mut solids_u = self.hand_solids(hand, hold);
        let r = 0.5 * self.shaft_diameter_mm;
        if r > 0.0 {
            let top = shaft_top_mm.max(r);
            capsule(
                Point3::new(0.0, 0.0, r),
                Point3::new(0.0, 0.0, top),
                r,
                &mut solids_u,
            );
        }
        Grip { solids_u }
    }

    /// The grip of one trial of the tool whose marker's spheres are `marker_u` (in U; none
    /// when switched off): the operator's hand, a hold drawn from `label`'s stream
    /// (`{label}/grip`), redrawn while the hand would pass through one of those spheres.
    pub fn grip_for(&self, marker_u: &[Sphere], seed: u64, label: &str) -> Result<Option<Grip>> {
        if !self.enabled {
            return Ok(None);
        }
        let shaft_top = marker_u
            .iter()
            .map(|s| s.center.z - s.radius_mm)
            .fold(f64::INFINITY, f64::min);
        if !navtwin_core::finite::is_positive(shaft_top) {
            return Err(LabError::procedure(
                label,
                "a grip needs a marker above the tip",
            ));
        }
        let hand = self.operator_hand(seed);
        let mut rng = stage_rng(seed, &format!("{label}/grip"));
        for _ in 0..MAX_HOLD_DRAWS {
            let hold = Hold {
                grip_height_mm: shaft_top * uniform(&mut rng, self.grip_height_fraction),
                azimuth_rad: TAU * rng.random::<f64>(),
                elevation_rad: uniform(&mut rng, self.elevation_rad),
            };
            let clear = self.hand_solids(&hand, &hold).iter().all(|h| {
                marker_u
                    .iter()
                    .all(|m| (h.center - m.center).norm() >= h.radius_mm + m.radius_mm)
            });
            if clear {
                return Ok(Some(self.grip(&hand, &hold, shaft_top)));
            }
        }
        Err(LabError::procedure(
            label,
            format!("no hold of {MAX_HOLD_DRAWS} keeps the hand clear of the marker"),
        ))
    }

    /// The pivot of one trial (stream `{label}/cone`): the station's tip frame with the
    /// cone's centre line tilted by up to `pivot_axis_tilt_rad`, and the half-angle
    /// `nominal_cone_rad` ± `pivot_cone_spread_rad`; the station and the nominal cone
    /// unchanged when switched off.
    pub fn pivot_cone(
        &self,
        station: Pose,
        nominal_cone_rad: f64,
        seed: u64,
        label: &str,
    ) -> (Pose, f64) {
        if !self.enabled {
            return (station, nominal_cone_rad);
        }
        let mut rng = stage_rng(seed, &format!("{label}/cone"));
        let tilt = self.pivot_axis_tilt_rad * rng.random::<f64>();
        let (s, c) = (TAU * rng.random::<f64>()).sin_cos();
        let axis = Unit::new_normalize(Vector3::new(c, s, 0.0));
        let cone =
            nominal_cone_rad + self.pivot_cone_spread_rad * (2.0 * rng.random::<f64>() - 1.0);
        let tilted =
            station * Pose::from_parts(Rotation3::from_axis_angle(&axis, tilt), Vector3::zeros());
        (tilted, cone.max(0.0))
    }
}

impl Grip {
    /// The occluders in W with the hand's frame at `w_t_u`.
    pub fn occluders_in(&self, w_t_u: &Pose) -> Vec<Sphere> {
        self.solids_u
            .iter()
            .map(|s| Sphere {
                center: w_t_u.transform_point(&s.center),
                radius_mm: s.radius_mm,
            })
            .collect()
    }

    /// True when every solid is finite with a radius ≥ 0.
    pub fn is_valid(&self) -> bool {
        self.solids_u.iter().all(|s| {
            s.center.iter().all(|v| v.is_finite())
                && navtwin_core::finite::is_non_negative(s.radius_mm)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::measure::{pointer_u_t_i, tool_scene};
    use crate::params::ErrorParams;
    use crate::scenes::{Motion, ToolScene, Tremor};
    use navtwin_model::tools::Pointer;
    use navtwin_sim::camera::SensorParams;
    use navtwin_sim::camera::{BlobDetector, SphereImages};
    use navtwin_sim::rig::Rig;

    /// The shipped `[hand.occlusion]`, switched on.
    fn params() -> OcclusionParams {
        let mut p = ErrorParams::builtin()
            .unwrap()
            .hand
            .occlusion
            .expect("params.toml declares [hand.occlusion]");
        p.enabled = true;
        p
    }

    fn pointer_scene() -> ToolScene {
        let pointer = Pointer::default();
        tool_scene(
            &pointer.marker,
            pointer_u_t_i(&pointer),
            Motion::Held {
                w_t_u: Pose::identity(),
                tremor: Tremor::none(),
            },
        )
    }

    #[test]
    fn a_sphere_behind_the_palm_is_hidden_from_that_camera_only() {
        let p = params();
        let hand = HandSize {
            breadth_mm: 85.0,
            palm_length_mm: 119.5,
        };
        // The palm square to the shaft, leaving along U's x: its centre in U.
        let hold = Hold {
            grip_height_mm: 40.0,
            azimuth_rad: 0.0,
            elevation_rad: 0.0,
        };
        let grip = p.grip(&hand, &hold, 70.0);
        let r_fingers = 0.5 * p.shaft_diameter_mm + p.finger_depth_mm;
        let palm_u = Point3::new(r_fingers + 0.5 * hand.palm_length_mm, 0.0, 40.0);
        let rig = Rig::lab_default().unwrap();
        let views = rig.views();
        let target = Sphere {
            center: Point3::origin(),
            radius_mm: 6.35,
        };
        // The palm's centre 300 mm from the sphere on the way to camera 0.
        let towards_0 = (views[0].centre - target.center).normalize();
        let palm_w = target.center + towards_0 * 300.0;
        let w_t_u = Pose::from_parts(Rotation3::identity(), palm_w - palm_u);
        let occluders = grip.occluders_in(&w_t_u);
        let detector = BlobDetector::new(&SensorParams::default()).unwrap();
        let seen = |view, occ: &[Sphere]| {
            let mut out = Vec::new();
            detector.grid_blobs(view, &[target], occ, &mut SphereImages::default(), &mut out);
            out.len()
        };
        assert_eq!(
            seen(&views[0], &[]),
            1,
            "camera 0 sees the sphere without a hand"
        );
        assert_eq!(
            seen(&views[0], &occluders),
            0,
            "the palm hides it from camera 0"
        );
        assert_eq!(
            seen(&views[2], &occluders),
            1,
            "camera 2 looks past the palm"
        );
    }

    #[test]
    fn the_hold_is_drawn_from_the_seed_and_keeps_the_hand_clear_of_the_marker() {
        let p = params();
        let marker = pointer_scene().spheres_u();
        let a = p.grip_for(&marker, 7, "try/0").unwrap().unwrap();
        assert_eq!(a, p.grip_for(&marker, 7, "try/0").unwrap().unwrap());
        assert_ne!(a, p.grip_for(&marker, 7, "try/1").unwrap().unwrap());
        assert_ne!(a, p.grip_for(&marker, 8, "try/0").unwrap().unwrap());
        // The operator's hand is one a seed; the hold changes by trial.
        assert_eq!(p.operator_hand(7), p.operator_hand(7));
        for t in 0..20 {
            let g = p
                .grip_for(&marker, 3, &format!("try/{t}"))
                .unwrap()
                .unwrap();
            assert!(g.is_valid());
            for s in &g.solids_u {
                for m in &marker {
                    // The shaft joins the marker below its lowest sphere; the hand stays out.
                    assert!((s.center - m.center).norm() >= s.radius_mm + m.radius_mm - 1e-9);
                }
            }
        }
        let mut off = p.clone();
        off.enabled = false;
        assert_eq!(off.grip_for(&marker, 7, "try/0").unwrap(), None);
        assert_eq!(
            off.pivot_cone(Pose::identity(), 0.5, 7, "pivot"),
            (Pose::identity(), 0.5)
        );
    }

    #[test]
    fn the_pivot_cone_varies_within_its_declared_range() {
        let p = params();
        let nominal = ErrorParams::builtin().unwrap().hand.pivot_cone_rad;
        for t in 0..50 {
            let (w_t_u, cone) = p.pivot_cone(Pose::identity(), nominal, 5, &format!("pivot/{t}"));
            assert!((cone - nominal).abs() <= p.pivot_cone_spread_rad + 1e-12);
            let axis = w_t_u.rotation_matrix() * Vector3::z();
            assert!(axis.z.clamp(-1.0, 1.0).acos() <= p.pivot_axis_tilt_rad + 1e-12);
            assert_eq!(w_t_u.translation(), Vector3::zeros(), "the divot stays put");
        }
        assert_ne!(
            p.pivot_cone(Pose::identity(), nominal, 5, "pivot/0"),
            p.pivot_cone(Pose::identity(), nominal, 5, "pivot/1")
        );
    }

    #[test]
    fn bad_parameters_are_refused() {
        let mut p = params();
        p.validate().unwrap();
        p.women_fraction = 1.5;
        assert!(p.validate().is_err());
        let mut p = params();
        p.shaft_diameter_mm = f64::NAN;
        assert!(p.validate().is_err());
        let mut p = params();
        p.grip_height_fraction = [0.8, 0.2];
        assert!(p.validate().is_err());
    }
}
