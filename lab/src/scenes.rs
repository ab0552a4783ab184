//! What the cameras see during the hand and robot procedures: a tracked tool moving over
//! time (held on a fiducial with hand tremor, rocked about its tip, spun about its shaft)
//! plus static spheres (the mock-up's marker), as a [`SphereScene`] for the sim tracker.
//!
//! Hand tremor is physiological tremor: a sum of sinusoids near `tremor_hz` with random
//! phases and amplitudes scaled to `tremor_mm` RMS per axis at the marker. With the tip
//! seated in a mark the tremor rotates the tool about its tip (the tip cannot slide).

use crate::occlusion::Grip;
use crate::params::HandParams;
use crate::seeds::stage_rng;
use nalgebra::{Point3, Rotation3, Unit, Vector3};
use navtwin_core::Pose;
use navtwin_core::sincos::sin_cos;
use navtwin_sim::scene::{Sphere, SphereScene};
use navtwin_sim::tracker::SimTracker;
use rand::RngExt;
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

/// Band-limited tremor: x(t) = Σ aₖ·sin(2π fₖ t + φₖ) per axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Tremor {
    /// (frequency Hz, amplitude per axis mm, phase per axis rad).
    components: Vec<(f64, Vector3<f64>, Vector3<f64>)>,
}

impl Tremor {
    /// No tremor.
    pub fn none() -> Self {
        Self { components: vec![] }
    }

    /// The tremor of `hand`: eight components with frequencies uniform in ±30 % of its
    /// `tremor_hz`, scaled to its `tremor_mm` RMS per axis, drawn from `label`'s stream.
    pub fn of_hand(hand: &HandParams, seed: u64, label: &str) -> Self {
        let (rms_mm, hz) = (hand.tremor_mm, hand.tremor_hz);
        if rms_mm == 0.0 {
            return Self::none();
        }
        let mut rng = stage_rng(seed, label);
        let n = 8;
        // Each sinusoid of amplitude a has RMS a/√2: a = rms·√(2/n) gives the total rms.
        let a = rms_mm * (2.0 / n as f64).sqrt();
        let components = (0..n)
            .map(|_| {
                let f = hz * (0.7 + 0.6 * rng.random::<f64>());
                let phase = Vector3::from_fn(|_, _| TAU * rng.random::<f64>());
                (f, Vector3::repeat(a), phase)
            })
            .collect();
        Self { components }
    }

    /// The displacement at time `t_s` (mm), each component's three sines by core's
    /// [`sin_cos`] (2π f t + φ stays below its reduced range, 10⁶ rad, for 3.4 h of frames
    /// near 13 Hz; beyond it the sines are libm's).
    pub fn at(&self, t_s: f64) -> Vector3<f64> {
        self.components
            .iter()
            .fold(Vector3::zeros(), |acc, (f, a, p)| {
                let x = [0, 1, 2].map(|i| TAU * f * t_s + p[i]);
                let (mut sin, mut cos) = ([0.0; 3], [0.0; 3]);
                sin_cos(&x, &mut sin, &mut cos);
                acc + Vector3::from_fn(|i, _| a[i] * sin[i])
            })
    }
}

/// How the tool moves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Motion {
    /// Held still by hand with the tip in a mark: `W_T_U` with tremor about the tip.
    Held {
        /// The tip frame in W.
        w_t_u: Pose,
        /// Hand tremor at the marker.
        tremor: Tremor,
    },
    /// Rocked by hand about the fixed tip (pivot calibration): the shaft sweeps a cone of
    /// half-angle `cone_rad` about `w_t_u`'s z axis, one turn every `period_s`.
    Pivot {
        /// Tip frame at the cone's centre line.
        w_t_u: Pose,
        /// Cone half-angle (rad).
        cone_rad: f64,
        /// Seconds per turn.
        period_s: f64,
        /// Hand tremor at the marker.
        tremor: Tremor,
    },
    /// Spun about the shaft by hand: rotation about the tip frame's z axis, the axis
    /// wobbling by `wobble_rad` (two slow sinusoids) and hand tremor.
    HandSpin {
        /// Tip frame, z along the shaft.
        w_t_u: Pose,
        /// Seconds per turn.
        period_s: f64,
        /// Axis wobble (rad).
        wobble_rad: f64,
        /// Hand tremor at the marker.
        tremor: Tremor,
    },
    /// Carried by the robot: `W_T_I` at a list of instants, held between them.
    Keyframes {
        /// (start time s, `W_T_I`), sorted by time.
        poses: Vec<(f64, Pose)>,
    },
}

/// A tracked tool (its marker spheres in I and `U_T_I`) plus static spheres.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ToolScene {
    /// Marker sphere centres in I.
    pub spheres_i: Vec<Point3<f64>>,
    /// Sphere radius (mm).
    pub radius_mm: f64,
    /// `U_T_I`: the marker as seen from the tip frame.
    pub u_t_i: Pose,
    /// The motion.
    pub motion: Motion,
    /// Spheres that stand still (e.g. the mock-up's marker Mi), in W.
    pub fixed: Vec<Sphere>,
    /// The hand holding the tool and its shaft as occluders (issue 29.4's rival model,
    /// [`crate::occlusion`]); none: nothing hides a sphere.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grip: Option<Grip>,
}

/// The axis wobble of a spin by hand at `t_s`: two slow sinusoids of `wobble_rad` about the
/// tip frame's x and y.
fn spin_wobble(wobble_rad: f64, t_s: f64) -> Rotation3<f64> {
    Rotation3::new(Vector3::new(
        wobble_rad * (TAU * 0.37 * t_s).sin(),
        wobble_rad * (TAU * 0.23 * t_s + 1.0).cos(),
        0.0,
    ))
}

/// A small rotation about the tip that moves the point `lever` (from the tip) by about `d`.
fn tremor_rotation(lever: &Vector3<f64>, d: &Vector3<f64>) -> Rotation3<f64> {
    let l2 = lever.norm_squared().max(1e-9);
    Rotation3::new(lever.cross(d) / l2)
}

impl ToolScene {
    /// `W_T_I` at time `t_s`.
    pub fn w_t_i(&self, t_s: f64) -> Pose {
        let lever = self.u_t_i.translation();
        let with_tremor = |w_t_u: &Pose, tremor: &Tremor| {
            let r = tremor_rotation(&lever, &tremor.at(t_s));
            *w_t_u * Pose::from_parts(r, Vector3::zeros()) * self.u_t_i
        };
        match &self.motion {
            Motion::Held { w_t_u, tremor } => with_tremor(w_t_u, tremor),
            Motion::Pivot {
                w_t_u,
                cone_rad,
                period_s,
                tremor,
            } => {
                let phase = TAU * t_s / period_s;
                let axis = Unit::new_normalize(Vector3::new(phase.cos(), phase.sin(), 0.0));
                let tilt = Pose::from_parts(
                    Rotation3::from_axis_angle(&axis, *cone_rad),
                    Vector3::zeros(),
                );
                with_tremor(&(*w_t_u * tilt), tremor)
            }
            Motion::HandSpin {
                w_t_u,
                period_s,
                wobble_rad,
                tremor,
            } => {
                let spin = Rotation3::from_axis_angle(&Vector3::z_axis(), TAU * t_s / period_s);
                let wobble = spin_wobble(*wobble_rad, t_s);
                let w = *w_t_u * Pose::from_parts(wobble * spin, Vector3::zeros());
                with_tremor(&w, tremor)
            }
            Motion::Keyframes { poses } => {
                let i = poses.partition_point(|(t0, _)| *t0 <= t_s);
                poses
                    .get(i.saturating_sub(1))
                    .map_or_else(Pose::identity, |p| p.1)
            }
        }
    }

    /// The frame the hand holds at `t_s` (`W_T_U` of the tip frame): the tool's, except that
    /// a spin by hand turns the shaft in the fingers, so the hand keeps the wobble and not
    /// the turn (nor the tremor's hundredths of a millimetre).
    pub fn hand_frame(&self, t_s: f64) -> Pose {
        match &self.motion {
            Motion::HandSpin {
                w_t_u, wobble_rad, ..
            } => *w_t_u * Pose::from_parts(spin_wobble(*wobble_rad, t_s), Vector3::zeros()),
            _ => self.w_t_i(t_s) * self.u_t_i.inverse(),
        }
    }

    /// True when the scene can be shown: finite poses and sizes, a positive period, at
    /// least one keyframe (a scene from the wire is checked before it is acted).
    pub fn is_valid(&self) -> bool {
        let finite_pose = |p: &Pose| p.to_matrix4().iter().all(|v| v.is_finite());
        let motion = match &self.motion {
            Motion::Held { w_t_u, .. } => finite_pose(w_t_u),
            Motion::Pivot {
                w_t_u,
                cone_rad,
                period_s,
                ..
            } => finite_pose(w_t_u) && cone_rad.is_finite() && *period_s > 0.0,
            Motion::HandSpin {
                w_t_u,
                period_s,
                wobble_rad,
                ..
            } => finite_pose(w_t_u) && wobble_rad.is_finite() && *period_s > 0.0,
            Motion::Keyframes { poses } => {
                !poses.is_empty() && poses.iter().all(|(t, p)| t.is_finite() && finite_pose(p))
            }
        };
        motion
            && finite_pose(&self.u_t_i)
            && self.radius_mm.is_finite()
            && self.radius_mm > 0.0
            && self
                .spheres_i
                .iter()
                .all(|p| p.iter().all(|v| v.is_finite()))
            && self
                .fixed
                .iter()
                .all(|s| s.center.iter().all(|v| v.is_finite()) && s.radius_mm.is_finite())
            && self.grip.as_ref().is_none_or(Grip::is_valid)
    }

    /// The tool's own spheres at time `t_s` (without the static ones).
    pub fn tool_spheres_at(&self, t_s: f64, out: &mut Vec<Sphere>) {
        let w_t_i = self.w_t_i(t_s);
        out.extend(self.spheres_i.iter().map(|p| Sphere {
            center: w_t_i.transform_point(p),
            radius_mm: self.radius_mm,
        }));
    }

    /// The tool's tip (the origin of U) in W at time `t_s`.
    pub fn tip_w(&self, t_s: f64) -> Point3<f64> {
        Point3::from((self.w_t_i(t_s) * self.u_t_i.inverse()).translation())
    }

    /// The tool's marker spheres in the tip frame U (where a [`Grip`] is built).
    pub fn spheres_u(&self) -> Vec<Sphere> {
        self.spheres_i
            .iter()
            .map(|p| Sphere {
                center: self.u_t_i.transform_point(p),
                radius_mm: self.radius_mm,
            })
            .collect()
    }
}

/// Puts the scene's hand and shaft where they are at the tracker's next exposure (the
/// occluders of a scene without a grip are left as they are: none). A frame dropped on the
/// link shifts the next exposure by one frame (10 ms at 100 Hz), which the hand's pose then
/// lags by.
pub fn hold_for_next_frame(tracker: &mut SimTracker<ToolScene>) {
    let scene = tracker.scene();
    if let Some(grip) = &scene.grip {
        let occluders = grip.occluders_in(&scene.hand_frame(tracker.next_exposure_s()));
        tracker.set_occluders(occluders);
    }
}

impl SphereScene for ToolScene {
    fn spheres_at(&self, t_s: f64, out: &mut Vec<Sphere>) {
        self.tool_spheres_at(t_s, out);
        out.extend_from_slice(&self.fixed);
    }
}

/// The tip frame of a pointer touching `tip_w` with its shaft along `shaft_w` (from the
/// tip towards the marker) and the marker plane's normal as close to `face_w` as the shaft
/// allows: U's z is the shaft, U's x is the normal.
pub fn touching(tip_w: Point3<f64>, shaft_w: Vector3<f64>, face_w: Vector3<f64>) -> Pose {
    let z = shaft_w.normalize();
    let mut x = face_w - z * face_w.dot(&z);
    if x.norm() < 1e-9 {
        x = z.cross(&Vector3::x());
        if x.norm() < 1e-9 {
            x = z.cross(&Vector3::y());
        }
    }
    let x = x.normalize();
    let y = z.cross(&x);
    let r = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[x, y, z]));
    Pose::from_parts(r, tip_w.coords)
}

#[cfg(test)]
mod tests {
    use super::*;
    use navtwin_core::seeded::SeededRng;
    use rand::SeedableRng;

    /// The tremor as it was computed with libm's sine: the oracle of [`Tremor::at`] (not
    /// inlined, so that callgrind can count it alone).
    #[inline(never)]
    fn tremor_with_libm(tremor: &Tremor, t_s: f64) -> Vector3<f64> {
        tremor
            .components
            .iter()
            .fold(Vector3::zeros(), |acc, (f, a, p)| {
                acc + Vector3::from_fn(|i, _| a[i] * (TAU * f * t_s + p[i]).sin())
            })
    }

    /// The tremor's own sine before core's [`sin_cos`] served it and the lens: fdlibm's
    /// reduction in two parts, one kernel chosen by the quadrant.
    fn sin_before(x: f64) -> f64 {
        const PIO2_1: f64 = 1.5707963267341256;
        const PIO2_1T: f64 = 6.077100506506192e-11;
        const ROUND: f64 = 6755399441055744.0;
        const S: [f64; 6] = [
            -0.16666666666666632,
            0.00833333333332249,
            -0.0001984126982985795,
            2.7557313707070068e-6,
            -2.5050760253406863e-8,
            1.58969099521155e-10,
        ];
        const C: [f64; 6] = [
            0.0416666666666666,
            -0.001388888888887411,
            2.480158728947673e-5,
            -2.7557314351390663e-7,
            2.087572321298175e-9,
            -1.1359647557788195e-11,
        ];
        if x.is_nan() || x.abs() >= 1e6 {
            return x.sin();
        }
        let shifted = x * std::f64::consts::FRAC_2_PI + ROUND;
        let n = shifted - ROUND;
        let quadrant = shifted.to_bits() & 3;
        let r = (x - n * PIO2_1) - n * PIO2_1T;
        let z = r * r;
        let value = if quadrant & 1 == 0 {
            let tail = S[1] + z * (S[2] + z * (S[3] + z * (S[4] + z * S[5])));
            r + z * r * (S[0] + z * tail)
        } else {
            let tail = z * (C[0] + z * (C[1] + z * (C[2] + z * (C[3] + z * (C[4] + z * C[5])))));
            let half = 0.5 * z;
            let w = 1.0 - half;
            w + (((1.0 - w) - half) + z * tail)
        };
        if quadrant & 2 == 0 { value } else { -value }
    }

    #[test]
    fn tremor_through_cores_sine_moves_from_its_own_by_under_1e_16_mm() {
        // The shipped hand over 10⁴ s of frames: the tremor through core's sin_cos against
        // the tremor's own sine before it (fdlibm's reduction in two parts, k_cos.c's
        // compensated 1 − z/2), every axis.
        let hand = crate::params::ErrorParams::builtin().unwrap().hand;
        let tremor = Tremor::of_hand(&hand, 7, "test/tremor");
        let before = |t_s: f64| {
            tremor
                .components
                .iter()
                .fold(Vector3::zeros(), |acc, (f, a, p)| {
                    acc + Vector3::from_fn(|i, _| a[i] * sin_before(TAU * f * t_s + p[i]))
                })
        };
        let mut rng = SeededRng::seed_from_u64(8);
        let (mut worst, mut moved): (f64, usize) = (0.0, 0);
        for _ in 0..100_000 {
            let t_s = 1e4 * rng.random::<f64>();
            let delta = (tremor.at(t_s) - before(t_s)).amax();
            worst = worst.max(delta);
            moved += usize::from(delta > 0.0);
        }
        println!("moved at {moved} of 10⁵ times, by at most {worst:e} mm");
        assert!(worst <= 1e-16, "{worst:e} mm");
    }

    #[test]
    fn tremor_through_the_fdlibm_sine_moves_under_1e_15_mm() {
        // The shipped hand (0.05 mm RMS near 10 Hz, scenarios/params.toml) over 10⁴ s of
        // frames: the tremor through the fdlibm sine against libm's, every axis.
        let hand = crate::params::ErrorParams::builtin().unwrap().hand;
        let tremor = Tremor::of_hand(&hand, 7, "test/tremor");
        let mut rng = SeededRng::seed_from_u64(6);
        let mut worst: f64 = 0.0;
        for _ in 0..100_000 {
            let t_s = 1e4 * rng.random::<f64>();
            worst = worst.max((tremor.at(t_s) - tremor_with_libm(&tremor, t_s)).amax());
        }
        assert!(worst <= 1e-15, "{worst:e} mm");
    }
}
