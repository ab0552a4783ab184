//! The OptiTrack V100:R2 as a pinhole camera with Brown–Conrady lens distortion
//! (Brown 1966, "Decentering distortion of lenses", Photogramm. Eng. 32(3)), and its blob
//! detector: a sphere images as the centre of its projected ellipse, plus centroid noise.
//! A true lens also displaces the image beyond its Brown–Conrady model
//! ([`crate::lens_residual`]); a calibrated camera has only the model.
//!
//! The pinhole comes from the pixel pitch and the focal length: 6 µm pixels and a 4.5 mm
//! lens give f = 4.5 / 0.006 = 750 px on a 640×480 sensor (3.84×2.88 mm, 46.2°×35.5° FOV).
//! The spec sheet's 64° horizontal FOV and 4.5 mm sensor width do not agree with
//! 640 px × 6 µm; only its vertical 35° and 2.88 mm do. We trust pitch and focal length.
//!
//! Camera frame C: x right, y down, z forward along the optical axis (the usual vision
//! convention). Pixels: (u, v) with (0, 0) the centre of the top-left pixel.

use crate::centroiding::{CentroidBias, PixelParams};
use crate::lens_residual::LensResidual;
use crate::scene::Sphere;
use crate::tracking_error::{TrackingError, check_positive};
use nalgebra::{Matrix2, Matrix3, Point2, Point3, Vector2, Vector3};
use navtwin_core::Pose;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Pixel pitch of the V100:R2 sensor (mm).
pub const V100R2_PIXEL_PITCH_MM: f64 = 0.006;
/// Focal length of the V100:R2's 4.5 mm F1.6 lens (mm).
pub const V100R2_FOCAL_MM: f64 = 4.5;

/// Intrinsic parameters: pinhole (square pixels, one focal length) and Brown–Conrady
/// distortion on normalised coordinates (OpenCV's k1, k2, p1, p2, k3 convention).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Image width (px).
    pub width_px: u32,
    /// Image height (px).
    pub height_px: u32,
    /// Focal length (px).
    pub f_px: f64,
    /// Principal point u (px).
    pub cx_px: f64,
    /// Principal point v (px).
    pub cy_px: f64,
    /// Radial coefficient of r².
    pub k1: f64,
    /// Radial coefficient of r⁴.
    pub k2: f64,
    /// Radial coefficient of r⁶.
    pub k3: f64,
    /// First tangential (decentering) coefficient.
    pub p1: f64,
    /// Second tangential (decentering) coefficient.
    pub p2: f64,
}

impl Intrinsics {
    /// The nominal V100:R2: 640×480, f = 750 px, principal point at the image centre, no distortion.
    pub fn v100r2() -> Self {
        Self {
            width_px: 640,
            height_px: 480,
            f_px: V100R2_FOCAL_MM / V100R2_PIXEL_PITCH_MM,
            cx_px: 319.5,
            cy_px: 239.5,
            k1: 0.0,
            k2: 0.0,
            k3: 0.0,
            p1: 0.0,
            p2: 0.0,
        }
    }

    /// Refuses non-finite values, a non-positive focal length or an empty image.
    pub fn validate(&self) -> Result<(), TrackingError> {
        check_positive("f_px", self.f_px, true)?;
        if self.width_px == 0 || self.height_px == 0 {
            return Err(TrackingError::InvalidParameter {
                name: "image size",
                reason: "zero width or height".into(),
            });
        }
        let all = [
            self.cx_px, self.cy_px, self.k1, self.k2, self.k3, self.p1, self.p2,
        ];
        if all.iter().any(|v| !v.is_finite()) {
            return Err(TrackingError::InvalidParameter {
                name: "intrinsics",
                reason: "not finite".into(),
            });
        }
        Ok(())
    }

    /// Distorts normalised coordinates (x/z, y/z).
    pub fn distort(&self, n: Vector2<f64>) -> Vector2<f64> {
        let (x, y) = (n.x, n.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        Vector2::new(
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }

    /// The Jacobian of [`Intrinsics::distort`] with respect to (x, y).
    pub fn distort_jacobian(&self, n: Vector2<f64>) -> Matrix2<f64> {
        let (x, y) = (n.x, n.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        let dr = self.k1 + r2 * (2.0 * self.k2 + 3.0 * self.k3 * r2);
        Matrix2::new(
            radial + 2.0 * x * x * dr + 2.0 * self.p1 * y + 6.0 * self.p2 * x,
            2.0 * x * y * dr + 2.0 * self.p1 * x + 2.0 * self.p2 * y,
            2.0 * x * y * dr + 2.0 * self.p1 * x + 2.0 * self.p2 * y,
            radial + 2.0 * y * y * dr + 6.0 * self.p1 * y + 2.0 * self.p2 * x,
        )
    }

    /// Normalised (undistorted) coordinates → pixel.
    pub fn normalized_to_pixel(&self, n: Vector2<f64>) -> Point2<f64> {
        let d = self.distort(n);
        Point2::new(self.f_px * d.x + self.cx_px, self.f_px * d.y + self.cy_px)
    }

    /// Pixel → normalised undistorted coordinates, by Newton iteration on the distortion
    /// (converges in a few steps for any lens whose distortion is invertible over the image),
    /// started from the first-order inverse `2t − distort(t)` of the distorted point t.
    pub fn pixel_to_normalized(&self, px: Point2<f64>) -> Vector2<f64> {
        let target = Vector2::new(
            (px.x - self.cx_px) / self.f_px,
            (px.y - self.cy_px) / self.f_px,
        );
        let mut n = target * 2.0 - self.distort(target);
        for _ in 0..20 {
            let err = target - self.distort(n);
            let step = self
                .distort_jacobian(n)
                .try_inverse()
                .map_or(err, |j_inv| j_inv * err);
            n += step;
            // Newton converges quadratically: after a step δ the error left is ~C·δ² with
            // C (the distortion's second derivative over its first) below 1 for these
            // lenses, so a step under 10⁻⁷ leaves < 10⁻¹⁴ (~10⁻¹¹ px). The first step is
            // ≤ 1.4·10⁻⁶ from the first-order start (measured on the tracker bench's blobs),
            // so one step suffices almost always.
            if step.norm_squared() < 1e-14 {
                break;
            }
        }
        n
    }

    /// True when the pixel lies inside the image, at least `margin_px` from its border.
    pub fn in_image(&self, px: Point2<f64>, margin_px: f64) -> bool {
        let lo = -0.5 + margin_px;
        px.x >= lo
            && px.y >= lo
            && px.x <= self.width_px as f64 - 0.5 - margin_px
            && px.y <= self.height_px as f64 - 0.5 - margin_px
    }
}

/// A camera: its intrinsics and its pose `frame_T_camera` in some frame (W for the true
/// rig, K for a calibrated one).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    /// Intrinsic parameters.
    pub intrinsics: Intrinsics,
    /// `frame_T_camera` (mm).
    pub pose: Pose,
    /// What the lens displaces beyond its Brown–Conrady model (a true lens; a calibrated
    /// camera has none). Not serialised: a written rig is its model.
    #[serde(skip)]
    pub lens_residual: LensResidual,
}

/// A camera prepared for the hot loop: rotations as matrices, the centre in the frame.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraView {
    /// Intrinsic parameters.
    pub intrinsics: Intrinsics,
    /// Rotation camera ← frame.
    pub r_cf: Matrix3<f64>,
    /// Translation camera ← frame (mm).
    pub t_cf: Vector3<f64>,
    /// Rotation frame ← camera.
    pub r_fc: Matrix3<f64>,
    /// The lens' residual distortion beyond the intrinsics.
    pub lens_residual: LensResidual,
    /// Projection centre in the frame (mm).
    pub centre: Point3<f64>,
}

impl Camera {
    /// The hot-loop form of this camera.
    pub fn view(&self) -> CameraView {
        let r_fc = self.pose.rotation_matrix();
        let r_cf = r_fc.transpose();
        let centre = Point3::from(self.pose.translation());
        CameraView {
            intrinsics: self.intrinsics,
            r_cf,
            t_cf: -(r_cf * centre.coords),
            r_fc,
            lens_residual: self.lens_residual.clone(),
            centre,
        }
    }
}

impl CameraView {
    /// A point of the frame in camera coordinates (mm).
    pub fn to_camera(&self, p: &Point3<f64>) -> Vector3<f64> {
        self.r_cf * p.coords + self.t_cf
    }

    /// Projects a point of the frame to a pixel; `None` behind the camera.
    pub fn project(&self, p: &Point3<f64>) -> Option<Point2<f64>> {
        let c = self.to_camera(p);
        (c.z > 1e-9).then(|| self.image_of(Vector2::new(c.x / c.z, c.y / c.z)))
    }

    /// Where a direction with normalised coordinates lands in the image: the intrinsics,
    /// then the lens' residual distortion.
    pub fn image_of(&self, normalized: Vector2<f64>) -> Point2<f64> {
        self.lens_residual
            .apply(self.intrinsics.normalized_to_pixel(normalized))
    }

    /// The normalised (undistorted) coordinates of a pixel: the lens' residual distortion
    /// undone, then the intrinsics' (the inverse of [`CameraView::image_of`]).
    pub fn normalized_of(&self, px: Point2<f64>) -> Vector2<f64> {
        self.intrinsics
            .pixel_to_normalized(self.lens_residual.remove(px))
    }

    /// The unit direction, in the frame, of the ray through a pixel (from [`CameraView::centre`]).
    pub fn ray_direction(&self, px: Point2<f64>) -> Vector3<f64> {
        let n = self.normalized_of(px);
        (self.r_fc * Vector3::new(n.x, n.y, 1.0)).normalize()
    }
}

/// One detected blob: its centroid and its radius in the image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Blob {
    /// Centroid (px).
    pub centroid: Point2<f64>,
    /// Radius of the blob (px).
    pub radius_px: f64,
    /// Ratio of the blob's narrowest to its widest extent: 1 for one sphere, less for
    /// spheres whose images merged.
    pub roundness: f64,
}

/// Physical parameters of the sensor and its blob detection.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorParams {
    /// Standard deviation of the blob centroid, per axis (px). Default 0.1 px: a sphere of
    /// 3–4 px radius with ~8-bit grey levels centroids to about a tenth of a pixel.
    pub centroid_noise_px: f64,
    /// Closest distance at which a sphere is seen (mm). Default 300 mm (defocus, LED cone).
    pub min_range_mm: f64,
    /// Farthest distance at which a sphere is seen (mm). Default 4000 mm: the 26 LEDs'
    /// return from a passive marker fades beyond a few metres.
    pub max_range_mm: f64,
    /// The pixel grid's centroiding (its systematic error; see [`crate::centroiding`]).
    pub pixels: PixelParams,
    /// The 2-D object filter's minimum roundness (narrowest over widest extent): merged
    /// images of two spheres are dropped unless they overlap almost entirely. Default 0.6
    /// (Motive's "Size and Roundness" filter; its default value is assumed, not checked).
    pub min_roundness: f64,
}

impl Default for SensorParams {
    fn default() -> Self {
        Self {
            centroid_noise_px: 0.1,
            min_range_mm: 300.0,
            max_range_mm: 4000.0,
            pixels: PixelParams::default(),
            min_roundness: 0.6,
        }
    }
}

impl SensorParams {
    /// Refuses negative noise and an empty or non-finite range.
    pub fn validate(&self) -> Result<(), TrackingError> {
        check_positive("centroid_noise_px", self.centroid_noise_px, false)?;
        check_positive("min_range_mm", self.min_range_mm, false)?;
        check_positive("max_range_mm", self.max_range_mm, true)?;
        if self.max_range_mm <= self.min_range_mm {
            return Err(TrackingError::InvalidParameter {
                name: "max_range_mm",
                reason: "not above min_range_mm".into(),
            });
        }
        if !(0.0..=1.0).contains(&self.min_roundness) {
            return Err(TrackingError::InvalidParameter {
                name: "min_roundness",
                reason: format!("{} is not in [0, 1]", self.min_roundness),
            });
        }
        self.pixels.validate()
    }
}

/// The noise-free image of a sphere: the centre of the ellipse its tangent cone cuts from
/// the image plane, distorted, and its apparent radius; `None` when it is behind the camera,
/// out of range or outside the image.
///
/// For a centre c (camera frame) and radius r the ellipse centre is (cx, cy)·cz/(cz² − r²)
/// in normalised coordinates: the perspective bias of a sphere's image centroid, which
/// grows with r² and with the distance from the optical axis and does not average out.
pub fn sphere_image(view: &CameraView, sphere: &Sphere, sensor: &SensorParams) -> Option<Blob> {
    let c = view.to_camera(&sphere.center);
    let r = sphere.radius_mm;
    let dist = c.norm();
    if dist < sensor.min_range_mm || dist > sensor.max_range_mm || c.z * c.z <= r * r * 4.0 {
        return None;
    }
    let s = c.z / (c.z * c.z - r * r);
    let px = view.image_of(Vector2::new(c.x * s, c.y * s));
    let radius_px = view.intrinsics.f_px * r / c.z;
    view.intrinsics.in_image(px, 0.0).then_some(Blob {
        centroid: px,
        radius_px,
        roundness: 1.0,
    })
}

/// True when an opaque sphere lies across the segment from `from` to `to`.
fn blocked(from: &Point3<f64>, to: &Point3<f64>, occluders: &[Sphere]) -> bool {
    let d = to - from;
    let len2 = d.norm_squared();
    occluders.iter().any(|o| {
        let t = ((o.center - from).dot(&d) / len2).clamp(0.0, 1.0);
        (from + d * t - o.center).norm_squared() < o.radius_mm * o.radius_mm
    })
}

/// The blob detector of one sensor: what a camera reports for the spheres it sees.
#[derive(Debug, Clone)]
pub struct BlobDetector {
    /// The sensor's settings.
    pub sensor: SensorParams,
    /// The pixel grid's centroid error, `None` when the grid is not modelled.
    bias: Option<Arc<CentroidBias>>,
}

impl BlobDetector {
    /// The detector of `sensor` (validated), sharing its centroid-error table.
    pub fn new(sensor: &SensorParams) -> Result<Self, TrackingError> {
        sensor.validate()?;
        Ok(Self {
            sensor: *sensor,
            bias: sensor
                .pixels
                .enabled
                .then(|| CentroidBias::shared(&sensor.pixels)),
        })
    }

    /// The pixel grid's centroid error for an ideal blob (zero when the grid is not
    /// modelled); `None` when the blob stays below the detection threshold.
    fn grid_error(&self, blob: &Blob) -> Option<Vector2<f64>> {
        match &self.bias {
            Some(b) => b.error(&blob.centroid, blob.radius_px),
            None => Some(Vector2::zeros()),
        }
    }

    /// `blob` moved by the grid's `error` and Gaussian noise (two draws). Inlined into
    /// [`BlobDetector::measure_grid`]'s loop: out of line, its call and returned blob cost
    /// 19–24 instructions a blob (callgrind, `tracker_frames` and `still_marker`).
    #[inline]
    fn noisy<R: Rng>(&self, blob: &Blob, error: Vector2<f64>, rng: &mut R) -> Blob {
        let nu: f64 = StandardNormal.sample(rng);
        let nv: f64 = StandardNormal.sample(rng);
        Blob {
            centroid: blob.centroid + error + Vector2::new(nu, nv) * self.sensor.centroid_noise_px,
            ..*blob
        }
    }

    /// The centroid this sensor measures for an ideal blob: the pixel grid's error, then
    /// Gaussian noise; `None` when the blob stays below the detection threshold.
    pub fn measure<R: Rng>(&self, blob: &Blob, rng: &mut R) -> Option<Point2<f64>> {
        let error = self.grid_error(blob)?;
        Some(self.noisy(blob, error, rng).centroid)
    }

    /// The noise-free half of detection: how reflective `spheres` image in one camera
    /// before the noise. Blobs that overlap merge into one (area-weighted centroid) and are
    /// dropped when not round enough, each gets the pixel grid's centroid error, spheres
    /// hidden behind an opaque `occluders` sphere are not seen, blobs below the threshold
    /// are dropped. A function of the view and the spheres alone, so a tracker keeps it
    /// while nothing moves ([`crate::tracker::SimTracker`]); `kept` holds each sphere's
    /// image and grid error from the last call for this view, so that only the spheres
    /// that moved are imaged anew (pass a fresh [`SphereImages`] for a new view). Appends
    /// to `out`.
    pub fn grid_blobs(
        &self,
        view: &CameraView,
        spheres: &[Sphere],
        occluders: &[Sphere],
        kept: &mut SphereImages,
        out: &mut Vec<GridBlob>,
    ) {
        let start = out.len();
        kept.images.resize(spheres.len(), SphereImage::default());
        let source = &mut kept.source;
        source.clear();
        for (i, (sphere, image)) in spheres.iter().zip(&mut kept.images).enumerate() {
            let bits = sphere_bits(sphere);
            if image.bits.is_none_or(|b| b != bits) {
                image.bits = Some(bits);
                image.blob = sphere_image(view, sphere, &self.sensor);
                image.error = None;
            }
            let Some(blob) = image.blob else {
                continue;
            };
            if !occluders.is_empty() && blocked(&view.centre, &sphere.center, occluders) {
                continue;
            }
            match merge_into(&mut out[start..], blob) {
                // A merged blob is no longer one sphere's image.
                Some(j) => source[j] = usize::MAX,
                None => {
                    out.push(GridBlob {
                        blob,
                        error: Vector2::zeros(),
                    });
                    source.push(i);
                }
            }
        }
        let grid = &mut out[start..];
        let mut n = 0;
        for (k, &i) in source.iter().enumerate() {
            let blob = grid[k].blob;
            if blob.roundness < self.sensor.min_roundness {
                continue;
            }
            let error = match kept.images.get_mut(i) {
                Some(image) => *image.error.get_or_insert_with(|| self.grid_error(&blob)),
                None => self.grid_error(&blob),
            };
            if let Some(error) = error {
                grid[n] = GridBlob { blob, error };
                n += 1;
            }
        }
        out.truncate(start + n);
    }

    /// The noisy half of detection: the blobs the camera reports for `grid` (from
    /// [`BlobDetector::grid_blobs`]), each centred with its grid error and Gaussian noise,
    /// two draws a blob in order. Appends to `out`.
    pub fn measure_grid<R: Rng>(&self, grid: &[GridBlob], rng: &mut R, out: &mut Vec<Blob>) {
        out.extend(grid.iter().map(|g| self.noisy(&g.blob, g.error, rng)));
    }
}

/// A blob as the pixel grid places it before the noise: the ideal (possibly merged) blob
/// and the grid's centroid error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridBlob {
    /// The ideal blob.
    pub blob: Blob,
    /// The pixel grid's centroid error (px).
    pub error: Vector2<f64>,
}

/// Each sphere's image in one camera as [`BlobDetector::grid_blobs`] last made it: a
/// function of the view, the sensor and the sphere's bits alone, so it is reused while a
/// sphere has not moved to the last bit (the other spheres of a frame may move).
#[derive(Debug, Clone, Default)]
pub struct SphereImages {
    /// Per sphere of the last call, in scene order.
    images: Vec<SphereImage>,
    /// Per blob of the last call: the sphere it is the image of (`usize::MAX`: merged).
    source: Vec<usize>,
}

/// One sphere's ideal blob and, once asked for, its grid error.
#[derive(Debug, Clone, Copy, Default)]
struct SphereImage {
    /// The sphere's centre and radius as bits; `None` before the first image.
    bits: Option<[u64; 4]>,
    blob: Option<Blob>,
    /// The grid error of `blob` alone (`Some(None)`: below the threshold).
    error: Option<Option<Vector2<f64>>>,
}

/// A sphere's centre and radius to the last bit.
pub(crate) fn sphere_bits(s: &Sphere) -> [u64; 4] {
    [s.center.x, s.center.y, s.center.z, s.radius_mm].map(f64::to_bits)
}

/// 1 − 2⁻⁵⁰: a gap along one axis at least the two radii once scaled by this is a distance
/// of at least the two radii as [`merge_into`] computes it. With u = 2⁻⁵³ the computed
/// distance sqrt(fl(fl(dx²) + fl(dy²))) is at least |dx|·(1 − 2u), and fl(|dx|·GAP_SCALE)
/// ≤ |dx|·(1 − 8u)(1 + u) is below that, so the axis test never skips a pair the distance
/// test would merge.
const GAP_SCALE: f64 = 1.0 - 1.0 / (1u64 << 50) as f64;

/// Merges `blob` into the first blob it overlaps (centroids closer than the two radii);
/// returns that blob's index, if any. A pair whose x or y gap alone exceeds the radii
/// ([`GAP_SCALE`]) is passed over before the distance: the same pairs merge (callgrind,
/// `tracker_frames touch`: 15 instructions a pair, 102 pairs a frame, before).
fn merge_into(blobs: &mut [GridBlob], blob: Blob) -> Option<usize> {
    let i = blobs.iter().position(|g| {
        let reach = g.blob.radius_px + blob.radius_px;
        let d = g.blob.centroid - blob.centroid;
        d.x.abs() * GAP_SCALE < reach && d.y.abs() * GAP_SCALE < reach && d.norm() < reach
    })?;
    absorb(&mut blobs[i].blob, &blob);
    Some(i)
}

/// Makes `b` the one blob of `b` and `blob` overlapping: area-weighted centroid, the radius
/// of the summed area, roundness the least of the two and of the pair's extent.
fn absorb(b: &mut Blob, blob: &Blob) {
    let d = (b.centroid - blob.centroid).norm();
    let widest = d + b.radius_px + blob.radius_px;
    let narrowest = 2.0 * b.radius_px.max(blob.radius_px);
    b.roundness = b.roundness.min(blob.roundness).min(narrowest / widest);
    let (a1, a2) = (b.radius_px * b.radius_px, blob.radius_px * blob.radius_px);
    b.centroid = Point2::from((b.centroid.coords * a1 + blob.centroid.coords * a2) / (a1 + a2));
    b.radius_px = (a1 + a2).sqrt();
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, UnitQuaternion};
    use navtwin_core::seeded::SeededRng;
    use rand::SeedableRng;

    fn lens() -> Intrinsics {
        Intrinsics {
            k1: -0.12,
            k2: 0.08,
            k3: -0.01,
            p1: 4e-4,
            p2: -3e-4,
            cx_px: 322.0,
            cy_px: 237.0,
            ..Intrinsics::v100r2()
        }
    }

    #[test]
    fn v100r2_focal_from_pitch() {
        assert!((Intrinsics::v100r2().f_px - 750.0).abs() < 1e-9);
    }

    #[test]
    fn pixel_round_trip_over_the_whole_image() {
        let k = lens();
        for u in (0..640).step_by(40) {
            for v in (0..480).step_by(40) {
                let px = Point2::new(u as f64, v as f64);
                let back = k.normalized_to_pixel(k.pixel_to_normalized(px));
                assert!((back - px).norm() < 1e-9, "{px} -> {back}");
            }
        }
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let k = lens();
        let n = Vector2::new(0.31, -0.22);
        let j = k.distort_jacobian(n);
        let h = 1e-7;
        for col in 0..2 {
            let mut e = Vector2::zeros();
            e[col] = h;
            let fd = (k.distort(n + e) - k.distort(n - e)) / (2.0 * h);
            assert!((fd - j.column(col)).norm() < 1e-7);
        }
    }

    #[test]
    fn project_then_unproject_gives_the_ray() {
        // A true lens: the residual field must be undone too.
        let residual = crate::lens_residual::LensResidualParams {
            rms_px: 0.3,
            correlation_px: 40.0,
        };
        let cam = Camera {
            intrinsics: lens(),
            pose: Pose::from(Isometry3::from_parts(
                Vector3::new(100.0, -50.0, 20.0).into(),
                UnitQuaternion::from_euler_angles(0.2, -0.3, 0.1),
            )),
            lens_residual: LensResidual::draw(&residual, &mut SeededRng::seed_from_u64(3)).unwrap(),
        };
        let view = cam.view();
        let p = cam.pose.transform_point(&Point3::new(150.0, -90.0, 1400.0));
        let px = view.project(&p).unwrap();
        let dir = view.ray_direction(px);
        let to_p = (p - view.centre).normalize();
        assert!((dir - to_p).norm() < 1e-10);
    }

    #[test]
    fn sphere_centroid_bias_points_outward_and_scales_with_r_squared() {
        let view = Camera {
            intrinsics: Intrinsics::v100r2(),
            pose: Pose::identity(),
            lens_residual: LensResidual::NONE,
        }
        .view();
        let sensor = SensorParams::default();
        let c = Point3::new(400.0, 0.0, 1000.0);
        let centre_px = view.project(&c).unwrap();
        let bias = |r: f64| {
            sphere_image(
                &view,
                &Sphere {
                    center: c,
                    radius_mm: r,
                },
                &sensor,
            )
            .unwrap()
            .centroid
            .x - centre_px.x
        };
        assert!(bias(6.0) > 0.0);
        assert!((bias(12.0) / bias(6.0) - 4.0).abs() < 0.01);
    }

    /// The merge test before the axis prefilter (the merge itself shared, [`absorb`]): the
    /// oracle of [`merge_into_merges_the_pairs_of_the_distance_test`].
    fn merge_into_by_distance(blobs: &mut [GridBlob], blob: Blob) -> Option<usize> {
        let i = blobs.iter().position(|g| {
            (g.blob.centroid - blob.centroid).norm() < g.blob.radius_px + blob.radius_px
        })?;
        absorb(&mut blobs[i].blob, &blob);
        Some(i)
    }

    #[test]
    fn merge_into_merges_the_pairs_of_the_distance_test() {
        use rand::RngExt;
        let mut rng = SeededRng::seed_from_u64(32);
        let (mut near_misses, mut merges) = (0, 0);
        for round in 0..20_000 {
            let r = |rng: &mut SeededRng| rng.random_range(0.5..8.0);
            let blob = |rng: &mut SeededRng| Blob {
                centroid: Point2::new(rng.random_range(0.0..640.0), rng.random_range(0.0..480.0)),
                radius_px: r(rng),
                roundness: 1.0,
            };
            let new = blob(&mut rng);
            let mut blobs: Vec<GridBlob> = (0..rng.random_range(0..12))
                .map(|_| {
                    let mut b = blob(&mut rng);
                    if round % 2 == 0 {
                        // Half the rounds put the blobs a hair from touching `new` along
                        // one axis or the other (within a few ulps of the two radii), where
                        // a prefilter without its margin would part them.
                        let reach = b.radius_px + new.radius_px;
                        let ulps = rng.random_range(-4i64..=4);
                        let gap = f64::from_bits((reach.to_bits() as i64 + ulps) as u64);
                        let side = if rng.random::<bool>() { 1.0 } else { -1.0 };
                        let off = rng.random_range(-1e-7..1e-7);
                        b.centroid = if rng.random::<bool>() {
                            Point2::new(new.centroid.x + side * gap, new.centroid.y + off)
                        } else {
                            Point2::new(new.centroid.x + off, new.centroid.y + side * gap)
                        };
                    }
                    GridBlob {
                        blob: b,
                        error: Vector2::zeros(),
                    }
                })
                .collect();
            near_misses += usize::from(round % 2 == 0 && !blobs.is_empty());
            let mut oracle = blobs.clone();
            let (got, want) = (
                merge_into(&mut blobs, new),
                merge_into_by_distance(&mut oracle, new),
            );
            assert_eq!(got, want, "round {round}");
            merges += usize::from(got.is_some());
            let bits = |v: &[GridBlob]| {
                v.iter()
                    .map(|g| {
                        [
                            g.blob.centroid.x,
                            g.blob.centroid.y,
                            g.blob.radius_px,
                            g.blob.roundness,
                        ]
                        .map(f64::to_bits)
                    })
                    .collect::<Vec<_>>()
            };
            assert_eq!(bits(&blobs), bits(&oracle), "round {round}");
        }
        assert!(
            near_misses > 9_000 && merges > 2_000,
            "{near_misses} {merges}"
        );
    }

    /// [`BlobDetector::grid_blobs`] as it was before its loops wrote the kept images in
    /// place and the merge test took the axis prefilter: the oracle of
    /// [`grid_blobs_gives_the_blobs_of_the_old_loops`].
    fn grid_blobs_before(
        detector: &BlobDetector,
        view: &CameraView,
        spheres: &[Sphere],
        occluders: &[Sphere],
        kept: &mut SphereImages,
        out: &mut Vec<GridBlob>,
    ) {
        let start = out.len();
        kept.images.resize(spheres.len(), SphereImage::default());
        kept.source.clear();
        for (i, sphere) in spheres.iter().enumerate() {
            let image = &mut kept.images[i];
            let bits = sphere_bits(sphere);
            if image.bits != Some(bits) {
                *image = SphereImage {
                    bits: Some(bits),
                    blob: sphere_image(view, sphere, &detector.sensor),
                    error: None,
                };
            }
            let Some(blob) = image.blob else {
                continue;
            };
            if !occluders.is_empty() && blocked(&view.centre, &sphere.center, occluders) {
                continue;
            }
            match merge_into_by_distance(&mut out[start..], blob) {
                Some(j) => kept.source[j] = usize::MAX,
                None => {
                    out.push(GridBlob {
                        blob,
                        error: Vector2::zeros(),
                    });
                    kept.source.push(i);
                }
            }
        }
        let mut n = start;
        for i in start..out.len() {
            let blob = out[i].blob;
            if blob.roundness < detector.sensor.min_roundness {
                continue;
            }
            let error = match kept.images.get_mut(kept.source[i - start]) {
                Some(image) => *image
                    .error
                    .get_or_insert_with(|| detector.grid_error(&blob)),
                None => detector.grid_error(&blob),
            };
            if let Some(error) = error {
                out[n] = GridBlob { blob, error };
                n += 1;
            }
        }
        out.truncate(n);
    }

    #[test]
    fn grid_blobs_gives_the_blobs_of_the_old_loops() {
        use rand::RngExt;
        let view = Camera {
            intrinsics: Intrinsics::v100r2(),
            pose: Pose::identity(),
            lens_residual: LensResidual::NONE,
        }
        .view();
        let detector = BlobDetector::new(&SensorParams::default()).unwrap();
        let mut rng = SeededRng::seed_from_u64(14);
        let (mut merged, mut blobs) = (0, 0);
        for scene in 0..40 {
            // Spheres in a cluster a few radii wide (merges), some behind the camera's range
            // or outside the image, an occluder in every other scene.
            let n = rng.random_range(1..14);
            let mut spheres: Vec<Sphere> = (0..n)
                .map(|_| Sphere {
                    center: Point3::new(
                        rng.random_range(-60.0..60.0),
                        rng.random_range(-40.0..40.0),
                        rng.random_range(200.0..1500.0),
                    ),
                    radius_mm: rng.random_range(3.0..8.0),
                })
                .collect();
            let occluders = if scene % 2 == 0 {
                vec![Sphere {
                    center: Point3::new(0.0, 0.0, 120.0),
                    radius_mm: 6.0,
                }]
            } else {
                Vec::new()
            };
            let (mut kept, mut kept_before) = (SphereImages::default(), SphereImages::default());
            for _ in 0..30 {
                // Some spheres move (by a little or by one ulp), the others stand still.
                for s in &mut spheres {
                    match rng.random_range(0..4) {
                        0 => s.center.x += rng.random_range(-3.0..3.0),
                        1 => s.center.y = f64::from_bits(s.center.y.to_bits() + 1),
                        _ => {}
                    }
                }
                let (mut got, mut want) = (Vec::new(), Vec::new());
                detector.grid_blobs(&view, &spheres, &occluders, &mut kept, &mut got);
                grid_blobs_before(
                    &detector,
                    &view,
                    &spheres,
                    &occluders,
                    &mut kept_before,
                    &mut want,
                );
                let bits = |v: &[GridBlob]| {
                    v.iter()
                        .map(|g| {
                            [
                                g.blob.centroid.x,
                                g.blob.centroid.y,
                                g.blob.radius_px,
                                g.blob.roundness,
                                g.error.x,
                                g.error.y,
                            ]
                            .map(f64::to_bits)
                        })
                        .collect::<Vec<_>>()
                };
                assert_eq!(bits(&got), bits(&want), "scene {scene}");
                assert_eq!(kept.source, kept_before.source, "scene {scene}");
                merged += kept.source.iter().filter(|&&i| i == usize::MAX).count();
                blobs += got.len();
            }
        }
        assert!(merged > 50 && blobs > 2_000, "{merged} merged of {blobs}");
    }

    #[test]
    fn touching_blobs_merge_and_noise_is_seeded() {
        let view = Camera {
            intrinsics: Intrinsics::v100r2(),
            pose: Pose::identity(),
            lens_residual: LensResidual::NONE,
        }
        .view();
        let detector = BlobDetector::new(&SensorParams::default()).unwrap();
        let s = |x: f64| Sphere {
            center: Point3::new(x, 0.0, 1000.0),
            radius_mm: 6.0,
        };
        let run = |gap: f64, seed| {
            let (mut grid, mut out) = (Vec::new(), Vec::new());
            let spheres = [s(0.0), s(gap), s(100.0)];
            detector.grid_blobs(
                &view,
                &spheres,
                &[],
                &mut SphereImages::default(),
                &mut grid,
            );
            detector.measure_grid(&grid, &mut SeededRng::seed_from_u64(seed), &mut out);
            out
        };
        // Radius 4.5 px: 4 mm apart (3 px) the merged blob is 9 px by 12 px, round enough
        // and reported as one; 10 mm apart (7.5 px) it is 9 by 16.5 px and the roundness
        // filter drops it, the far sphere alone remains.
        assert_eq!(run(4.0, 1).len(), 2);
        assert_eq!(run(10.0, 1).len(), 1);
        assert_eq!(run(4.0, 1), run(4.0, 1));
        assert_ne!(run(4.0, 1), run(4.0, 2));
    }
}
