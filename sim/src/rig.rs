//! The camera rig: three V100:R2 cameras converging on the working volume, all exposing at
//! the same instant (the OptiHub 2 synchronises them, so the rig has one clock: the
//! tracker's frame clock). Placement by look-at (camera z towards the target, x level).
//!
//! Default lab layout ([`RigLayout::default`]): the working volume's centre at the W origin
//! (W: z up); cameras 1.4 m from it at azimuths −50°, 0°, +50° about W z (measured from W +x),
//! elevations 35°, 25°, 35°, so the outer pair's optical axes meet at ~78° and every camera sees the
//! mock-up block (100×100×70 mm) and the robot-registration cuboid (219.2×144.8×232 mm)
//! around the origin with room to spare: at 1.4 m one camera images ±600×±450 mm.

use crate::camera::{Camera, CameraView, Intrinsics};
use crate::lens_residual::{LensResidual, LensResidualParams};
use crate::tracking_error::{TrackingError, check_positive};
use nalgebra::{Matrix3, Point3, Rotation3, Vector3};
use navtwin_core::Pose;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Where one camera stands, relative to the rig's target point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraPlacement {
    /// Azimuth about W z, from W +x (degrees: a layout is written by people).
    pub azimuth_deg: f64,
    /// Elevation above the target's horizontal plane (degrees).
    pub elevation_deg: f64,
    /// Distance from the target (mm).
    pub distance_mm: f64,
}

/// A rig layout: the point the cameras converge on (W, mm) and each camera's placement.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigLayout {
    /// The point every camera's optical axis passes through (W, mm).
    pub target_w: [f64; 3],
    /// One placement per camera.
    pub cameras: Vec<CameraPlacement>,
}

impl Default for RigLayout {
    fn default() -> Self {
        let place = |azimuth_deg, elevation_deg| CameraPlacement {
            azimuth_deg,
            elevation_deg,
            distance_mm: 1400.0,
        };
        Self {
            target_w: [0.0, 0.0, 0.0],
            cameras: vec![place(-50.0, 35.0), place(0.0, 25.0), place(50.0, 35.0)],
        }
    }
}

/// The lenses of the default lab rig: each V100:R2 differs a little from the nominal one
/// (focal length ±0.3 %, principal point a few px off centre, modest barrel distortion of
/// ~10 px at the image corners, slight decentering). Chosen values, documented here.
pub fn lab_lenses() -> [Intrinsics; 3] {
    let lens = |f_px, cx_px, cy_px, k1, k2, p1, p2| Intrinsics {
        f_px,
        cx_px,
        cy_px,
        k1,
        k2,
        k3: 0.0,
        p1,
        p2,
        ..Intrinsics::v100r2()
    };
    [
        lens(748.2, 321.3, 238.1, -0.105, 0.071, 2.0e-4, -1.5e-4),
        lens(751.6, 318.2, 241.7, -0.098, 0.064, -1.2e-4, 1.0e-4),
        lens(749.5, 320.8, 236.9, -0.112, 0.083, 1.5e-4, 2.5e-4),
    ]
}

/// A set of cameras with poses in one frame (W for the true rig, K for a calibrated one).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rig {
    /// The cameras, in OptiHub order.
    pub cameras: Vec<Camera>,
}

/// `frame_T_camera` for a camera at `centre` looking at `target`, its x axis level
/// (perpendicular to `up`), y pointing down in the image.
pub fn look_at(
    centre: &Point3<f64>,
    target: &Point3<f64>,
    up: &Vector3<f64>,
) -> Result<Pose, TrackingError> {
    let z = target - centre;
    let x = z.cross(up);
    if z.norm() < 1e-9 || x.norm() < 1e-9 * z.norm() {
        return Err(TrackingError::InvalidParameter {
            name: "look_at",
            reason: "camera on the target or looking straight along up".into(),
        });
    }
    let z = z.normalize();
    let x = x.normalize();
    let y = z.cross(&x);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    Ok(Pose::from_parts(r, centre.coords))
}

impl Rig {
    /// Places cameras with the given lenses (one per placement) by the layout, poses in W.
    pub fn from_layout(layout: &RigLayout, lenses: &[Intrinsics]) -> Result<Self, TrackingError> {
        if lenses.len() != layout.cameras.len() {
            return Err(TrackingError::InvalidParameter {
                name: "lenses",
                reason: format!(
                    "{} lenses for {} cameras",
                    lenses.len(),
                    layout.cameras.len()
                ),
            });
        }
        let target = Point3::from(layout.target_w);
        let cameras = layout
            .cameras
            .iter()
            .zip(lenses)
            .map(|(place, lens)| {
                lens.validate()?;
                check_positive("distance_mm", place.distance_mm, true)?;
                let (az, el) = (
                    place.azimuth_deg.to_radians(),
                    place.elevation_deg.to_radians(),
                );
                let dir = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
                let centre = target + dir * place.distance_mm;
                Ok(Camera {
                    intrinsics: *lens,
                    pose: look_at(&centre, &target, &Vector3::z())?,
                    lens_residual: LensResidual::NONE,
                })
            })
            .collect::<Result<Vec<_>, TrackingError>>()?;
        Ok(Self { cameras })
    }

    /// The default lab rig: [`RigLayout::default`] with [`lab_lenses`] (an error only if
    /// those defaults were edited into an invalid rig).
    pub fn lab_default() -> Result<Self, TrackingError> {
        Self::from_layout(&RigLayout::default(), &lab_lenses())
    }

    /// The same rig with each lens given its own residual distortion field, drawn in
    /// camera order from `rng` (`params.rms_px` 0: none).
    pub fn with_lens_residuals<R: Rng + ?Sized>(
        mut self,
        params: &LensResidualParams,
        rng: &mut R,
    ) -> Result<Self, TrackingError> {
        for cam in &mut self.cameras {
            cam.lens_residual = LensResidual::draw(params, rng)?;
        }
        Ok(self)
    }

    /// The hot-loop form of every camera.
    pub fn views(&self) -> Vec<CameraView> {
        self.cameras.iter().map(Camera::view).collect()
    }

    /// The same rig with one camera knocked after calibration: rotated by `rotation_rad`
    /// (axis-angle, in the camera's own frame) about its centre and shifted by
    /// `translation_mm` (camera frame). The calibration does not know.
    pub fn bumped(
        &self,
        index: usize,
        rotation_rad: Vector3<f64>,
        translation_mm: Vector3<f64>,
    ) -> Result<Self, TrackingError> {
        let count = self.cameras.len();
        let mut rig = self.clone();
        let cam = rig
            .cameras
            .get_mut(index)
            .ok_or(TrackingError::NoSuchCamera { index, count })?;
        if rotation_rad
            .iter()
            .chain(translation_mm.iter())
            .any(|v| !v.is_finite())
        {
            return Err(TrackingError::InvalidParameter {
                name: "bump",
                reason: "not finite".into(),
            });
        }
        let knock = Pose::from_parts(Rotation3::new(rotation_rad), translation_mm);
        cam.pose = cam.pose * knock;
        Ok(rig)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_camera_sees_the_registration_cuboid_and_the_mockup() {
        let rig = Rig::lab_default().unwrap();
        let half = Vector3::new(219.2, 144.8, 232.0) / 2.0;
        for view in rig.views() {
            for i in 0..8 {
                let sign = |b: usize| if i & b == 0 { -1.0 } else { 1.0 };
                let corner = Point3::new(sign(1) * half.x, sign(2) * half.y, sign(4) * half.z);
                let px = view.project(&corner).expect("in front");
                assert!(view.intrinsics.in_image(px, 20.0), "{corner} at {px}");
            }
        }
    }

    #[test]
    fn bump_moves_only_that_camera() {
        let rig = Rig::lab_default().unwrap();
        let b = rig
            .bumped(1, Vector3::new(0.0, 0.01, 0.0), Vector3::zeros())
            .unwrap();
        assert_eq!(rig.cameras[0], b.cameras[0]);
        assert_ne!(rig.cameras[1], b.cameras[1]);
        assert!(
            (rig.cameras[1].pose.translation() - b.cameras[1].pose.translation()).norm() < 1e-9
        );
        assert!(rig.bumped(3, Vector3::zeros(), Vector3::zeros()).is_err());
    }
}
