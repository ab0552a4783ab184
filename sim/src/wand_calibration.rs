//! Wand calibration ("wanding"): a CW-500-like wand is waved through the volume, every
//! camera records its three blobs, and a bundle adjustment estimates each camera's pose,
//! focal length, principal point and Brown–Conrady distortion — Levenberg–Marquardt with
//! the Schur complement on the wand parameters (Triggs et al. 2000, "Bundle adjustment —
//! a modern synthesis", §6.1; Lourakis & Argyros 2009, "SBA", ACM TOMS 36(1)).
//!
//! Choices (documented, not measured in the lab):
//! - Gauge: K is camera 0's frame (x right, y down, z along its optical axis), as Motive's
//!   frame is arbitrary until a ground plane is set; the scale comes from the wand.
//! - Wand: the CW-500 in its 250 mm configuration, spheres at 0, 80 and 250 mm along the
//!   shaft (an asymmetric middle sphere tells the ends apart), 12.7 mm spheres. The thesis
//!   gives no spacing; these are our values.
//! - In each image the three collinear blobs are told apart by the wand's asymmetric
//!   spacing; the simulation takes their true order. A camera drops a sample when any of
//!   the three blobs is missing or two of them merge.
//! - Initialisation: the rig as the lab set it up, known roughly (true poses perturbed by
//!   [`WandingParams::initial_rotation_deg`] and [`WandingParams::initial_translation_mm`],
//!   nominal V100:R2 intrinsics, no distortion); the wand samples are triangulated from it.
//!   The dense `levenberg-marquardt` crate does not fit (nalgebra 0.34, and a dense
//!   Jacobian of thousands of columns), hence the compact Schur-complement LM here.
//! - Analytic Jacobians (the chain rule through the rotation vector, the pinhole and the
//!   distortion); the normal equations are built once per accepted state and damped per try.
//!   In the slow tail the factored equations of one step are reused for the next ones with
//!   fresh gradients (a chord iteration, see `FREEZE_BELOW`).

use crate::camera::{BlobDetector, Camera, CameraView, Intrinsics, SensorParams, sphere_image};
use crate::lens_residual::LensResidual;
use crate::reconstruction::triangulate_rays;
use crate::rig::Rig;
use crate::scene::Sphere;
use crate::tracking_error::{TrackingError, check_positive};
use nalgebra::{
    Cholesky, DMatrix, DVector, Dyn, Matrix3, Matrix5, Point2, Point3, Rotation3, SMatrix, SVector,
    U5, Vector2, Vector3, Vector5,
};
use navtwin_core::Pose;
use navtwin_core::seeded::SeededRng;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, StandardNormal, UnitSphere};
use serde::{Deserialize, Serialize};

/// Parameters per camera in the adjustment: rotation vector and translation of `C_T_K`
/// (6), then f, cx, cy, k1, k2, k3, p1, p2 (8).
const CAM_PARAMS: usize = 14;
/// The camera whose pose is the gauge (K is its frame), held fixed in the adjustment.
const GAUGE_CAMERA: usize = 0;
/// Its fixed parameters: the first six, the rotation vector and translation of `C_T_K`.
const GAUGE_PARAMS: usize = 6;
/// Parameters per wand sample: position of sphere 0 (3) and a tangent step of the direction (2).
const WAND_PARAMS: usize = 5;
/// The adjustment stops when an accepted step lowers the cost by less than this fraction.
/// With the lab's residual lens field (a residual the model cannot fit) the tail converges
/// linearly, the relative decrease falling 3–10× an iteration (measured on the thesis
/// run's eight calibrations: 16–20 iterations at 10⁻¹²). Stopping at 10⁻¹⁰ saves ~20 % of
/// the iterations and moves the cameras by ~10⁻⁴ of their seed-to-seed spread (camera
/// translations ~5·10⁻⁴ mm against 2–3 mm, measured on eight wandings); 10⁻⁸ moved one
/// trial's pivot figure by 0.08 of its Monte Carlo error and was not taken
/// (docs/performance.md, fourth round). Measured against the adjustment run on to 10⁻¹⁶ on
/// the thesis run's wandings (examples/lab_wanding 0 2, 16 calibrations) and on
/// examples/wanding lab 1 12: it stops 2–3 (lab-like 2–4) chord steps after every camera
/// parameter, the reprojection RMS and the wand errors are within 10⁻³ of their
/// seed-to-seed SD of the minimum, at ≤ 1.7·10⁻⁴ (lab-like ≤ 4·10⁻⁴) of it; 10⁻⁹ would save
/// 1.4 chord steps a thesis calibration (≈ 0.45 % of the run) for ≤ 4.7·10⁻⁴ of the SD
/// (docs/performance.md, eighth round).
const STOP_REL_DECREASE: f64 = 1e-10;
/// A full step that lowers the cost by less than this fraction starts the tail: the
/// following steps reuse its factored normal equations (the Schur complement and both
/// Cholesky factors) with the gradient of each new state, a chord (simplified Gauss–Newton)
/// iteration with the same fixed point, Jᵀr = 0 (Dennis & Schnabel 1996, "Numerical
/// Methods for Unconstrained Optimization", §5.4; Kelley 1995, "Iterative Methods for
/// Linear and Nonlinear Equations", §5.4, Shamanskii). In the tail Gauss–Newton itself
/// converges only linearly (above), and near the minimum the frozen matrix contracts about
/// as fast (0.3–0.6 an iteration in the cost's decrease) at about a sixth of the cost a
/// step (2.9 M instructions: gradient 1.5 M, solve 0.85 M, cost 0.5 M; a full step 15.6 M).
/// Measured on eight thesis-like wandings (600 samples, the lab's lens field;
/// examples/wanding.rs): 10⁻⁴ and 10⁻³ cost within 1 % of each other, 10⁻² three times as
/// many failed chord steps (docs/performance.md, sixth round). On the thesis run's
/// wandings (examples/lab_wanding 0 2) every pair of 10⁻⁴, 10⁻³, 10⁻² and `REFRESH_RATIO`
/// 0.7, 0.4, 0.25 costs −0.7 to +2.2 % of this one (estimated from the counts of full steps,
/// damped tries and chord steps; docs/performance.md, eighth round).
const FREEZE_BELOW: f64 = 1e-4;
/// A chord step whose relative decrease exceeds this fraction of the previous step's
/// (contracting slower than 0.7 an iteration) sends the next iteration back to a full step
/// on fresh normal equations; so does a chord step that does not lower the cost.
const REFRESH_RATIO: f64 = 0.7;
/// Fewest wand samples a calibration accepts.
pub const MIN_WAND_SAMPLES: usize = 20;

/// A calibration wand: three collinear spheres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Wand {
    /// Positions of the three sphere centres along the shaft (mm), the first at 0.
    pub positions_mm: [f64; 3],
    /// Sphere radius (mm).
    pub radius_mm: f64,
}

impl Wand {
    /// The CW-500 in its 250 mm configuration (spheres at 0, 80, 250 mm; 12.7 mm spheres).
    pub fn cw500() -> Self {
        Self {
            positions_mm: [0.0, 80.0, 250.0],
            radius_mm: 6.35,
        }
    }

    /// Distance between the end spheres (mm).
    pub fn length_mm(&self) -> f64 {
        self.positions_mm[2] - self.positions_mm[0]
    }

    /// The same wand, declared `length_mm` long (all spacings scaled): a wrong wand setting.
    pub fn declared_as(&self, length_mm: f64) -> Self {
        let s = length_mm / self.length_mm();
        Self {
            positions_mm: self.positions_mm.map(|p| p * s),
            ..*self
        }
    }

    fn points(&self, x0: &Point3<f64>, d: &Vector3<f64>) -> [Point3<f64>; 3] {
        self.positions_mm.map(|s| x0 + d * s)
    }
}

/// How the wanding is done and how the solver starts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WandingParams {
    /// The physical wand.
    pub wand: Wand,
    /// The wand length the software is told (mm); `None`: the true one. A wrong value is
    /// one of the "broken calibration" events.
    pub declared_length_mm: Option<f64>,
    /// Wand samples to collect (frames in which ≥ 2 cameras see all three spheres). Default 1500 (Motive asks for a few thousand).
    pub samples: usize,
    /// Centre of the box the wand's middle is waved through (W, mm).
    pub volume_centre_w: [f64; 3],
    /// Size of that box (mm). Default 500×500×400 mm around the working volume.
    pub volume_size_mm: [f64; 3],
    /// Sensor model while wanding (centroid noise, range).
    pub sensor: SensorParams,
    /// Standard deviation of the initial guess's camera rotation, per axis (degrees). Default 2°.
    pub initial_rotation_deg: f64,
    /// Standard deviation of the initial guess's camera position, per axis (mm). Default 30 mm.
    pub initial_translation_mm: f64,
    /// Levenberg–Marquardt iteration limit. Default 100.
    pub max_iterations: usize,
}

impl Default for WandingParams {
    fn default() -> Self {
        Self {
            wand: Wand::cw500(),
            declared_length_mm: None,
            samples: 1500,
            volume_centre_w: [0.0, 0.0, 0.0],
            volume_size_mm: [500.0, 500.0, 400.0],
            sensor: SensorParams::default(),
            initial_rotation_deg: 2.0,
            initial_translation_mm: 30.0,
            max_iterations: 100,
        }
    }
}

/// The three blob centroids of the wand in one camera at one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WandObservation {
    /// Index of the wand sample.
    pub sample: usize,
    /// Index of the camera.
    pub camera: usize,
    /// Centroids of spheres 0, 1, 2 (px).
    pub px: [Point2<f64>; 3],
}

/// Everything the cameras recorded while wanding.
#[derive(Debug, Clone, PartialEq)]
pub struct WandRecording {
    /// Samples collected.
    pub samples: usize,
    /// Observations, grouped by sample.
    pub observations: Vec<WandObservation>,
}

/// Motive's per-camera calibration result.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CameraReport {
    /// Wand samples this camera saw.
    pub samples: usize,
    /// RMS reprojection error of its blobs (px).
    pub reprojection_rms_px: f64,
    /// Mean |reconstructed − declared| wand length over the samples it saw (mm).
    pub wand_error_mm: f64,
}

/// The result of a wand calibration: the rig as the software now believes it (K).
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// Estimated cameras, poses in K (camera 0 at the identity).
    pub rig: Rig,
    /// Per-camera quality, in rig order.
    pub reports: Vec<CameraReport>,
    /// Overall RMS reprojection error (px).
    pub reprojection_rms_px: f64,
    /// Levenberg–Marquardt iterations used.
    pub iterations: usize,
    /// Of those, the iterations on fresh normal equations; the others were chord steps on
    /// an earlier factorization (see `FREEZE_BELOW` in this module's source).
    pub full_steps: usize,
}

impl Calibration {
    /// `K_T_W` implied by the gauge: K is where the calibration believes camera 0 is, so
    /// `K_T_W = K_T_C0(est) · C0_T_W(true)`. Ground truth for studies, never for the tracker.
    pub fn k_t_w(&self, truth: &Rig) -> Pose {
        self.rig.cameras[0].pose * truth.cameras[0].pose.inverse()
    }
}

/// Waves the wand through the volume in front of the true rig and records the blobs.
pub fn simulate_wanding<R: RngExt>(
    truth: &Rig,
    params: &WandingParams,
    rng: &mut R,
) -> Result<WandRecording, TrackingError> {
    let detector = BlobDetector::new(&params.sensor)?;
    for (name, v) in [
        ("volume_size_mm", params.volume_size_mm[0]),
        ("volume_size_mm", params.volume_size_mm[1]),
        ("volume_size_mm", params.volume_size_mm[2]),
        ("wand radius", params.wand.radius_mm),
        ("wand length", params.wand.length_mm()),
    ] {
        check_positive(name, v, true)?;
    }
    let views = truth.views();
    let wand = params.wand;
    let centre = Vector3::from(params.volume_centre_w);
    let size = Vector3::from(params.volume_size_mm);
    let mut observations = Vec::new();
    let mut samples = 0;
    let max_attempts = params.samples.saturating_mul(50).max(1000);
    for _ in 0..max_attempts {
        if samples == params.samples {
            break;
        }
        let u = Vector3::new(
            rng.random::<f64>(),
            rng.random::<f64>(),
            rng.random::<f64>(),
        );
        let mid = centre + (u - Vector3::repeat(0.5)).component_mul(&size);
        let d = Vector3::from(UnitSphere.sample(rng));
        let x0 = Point3::from(mid) - d * (wand.length_mm() / 2.0);
        let spheres = wand.points(&x0, &d).map(|center| Sphere {
            center,
            radius_mm: wand.radius_mm,
        });
        let mut seen = Vec::with_capacity(views.len());
        for (camera, view) in views.iter().enumerate() {
            let blobs = spheres.map(|s| sphere_image(view, &s, &params.sensor));
            let [Some(a), Some(b), Some(c)] = blobs else {
                continue;
            };
            let apart = |p: &crate::camera::Blob, q: &crate::camera::Blob| {
                (p.centroid - q.centroid).norm() > p.radius_px + q.radius_px
            };
            if !(apart(&a, &b) && apart(&b, &c) && apart(&a, &c)) {
                continue;
            }
            let [Some(pa), Some(pb), Some(pc)] = [a, b, c].map(|blob| detector.measure(&blob, rng))
            else {
                continue;
            };
            let px = [pa, pb, pc];
            seen.push(WandObservation {
                sample: samples,
                camera,
                px,
            });
        }
        if seen.len() >= 2 {
            observations.extend(seen);
            samples += 1;
        }
    }
    Ok(WandRecording {
        samples,
        observations,
    })
}

/// The rough starting rig: true poses re-expressed relative to camera 0 (the gauge) and
/// perturbed, nominal V100:R2 intrinsics.
pub fn initial_guess<R: RngExt>(truth: &Rig, params: &WandingParams, rng: &mut R) -> Rig {
    let c0_t_w = truth.cameras[0].pose.inverse();
    let mut gauss = || -> f64 { StandardNormal.sample(rng) };
    let cameras = truth
        .cameras
        .iter()
        .enumerate()
        .map(|(i, cam)| {
            let mut pose = c0_t_w * cam.pose;
            if i > 0 {
                let rot = Vector3::new(gauss(), gauss(), gauss())
                    * params.initial_rotation_deg.to_radians();
                let shift = Vector3::new(gauss(), gauss(), gauss()) * params.initial_translation_mm;
                pose = Pose::from_translation(shift)
                    * pose
                    * Pose::from_parts(Rotation3::new(rot), Vector3::zeros());
            }
            Camera {
                intrinsics: Intrinsics::v100r2(),
                pose,
                lens_residual: LensResidual::NONE,
            }
        })
        .collect();
    Rig { cameras }
}

/// The whole procedure, seeded: wave the wand, guess the rig, adjust.
pub fn wand_calibrate(
    truth: &Rig,
    params: &WandingParams,
    seed: u64,
) -> Result<Calibration, TrackingError> {
    let mut rng = SeededRng::seed_from_u64(seed);
    let recording = simulate_wanding(truth, params, &mut rng)?;
    let initial = initial_guess(truth, params, &mut rng);
    let declared = params.declared_length_mm.unwrap_or(params.wand.length_mm());
    check_positive("declared_length_mm", declared, true)?;
    calibrate(
        &recording,
        &initial,
        &params.wand.declared_as(declared),
        params.max_iterations,
    )
}

/// One camera's parameter block.
type CamParams = [f64; CAM_PARAMS];

fn to_params(cam: &Camera) -> CamParams {
    let c_t_k = cam.pose.inverse();
    let rv = c_t_k.iso.rotation.scaled_axis();
    let t = c_t_k.translation();
    let k = &cam.intrinsics;
    [
        rv.x, rv.y, rv.z, t.x, t.y, t.z, k.f_px, k.cx_px, k.cy_px, k.k1, k.k2, k.k3, k.p1, k.p2,
    ]
}

fn to_camera(p: &CamParams, template: &Intrinsics) -> Camera {
    let c_t_k = Pose::from_parts(
        Rotation3::new(Vector3::new(p[0], p[1], p[2])),
        Vector3::new(p[3], p[4], p[5]),
    );
    Camera {
        intrinsics: intrinsics_of(p, template),
        pose: c_t_k.inverse(),
        lens_residual: LensResidual::NONE,
    }
}

/// `base` with the focal length, principal point and distortion of `p`.
fn intrinsics_of(p: &CamParams, base: &Intrinsics) -> Intrinsics {
    Intrinsics {
        f_px: p[6],
        cx_px: p[7],
        cy_px: p[8],
        k1: p[9],
        k2: p[10],
        k3: p[11],
        p1: p[12],
        p2: p[13],
        ..*base
    }
}

/// One camera's parameters in the form the projection uses: `C_T_K`'s rotation and
/// translation, the intrinsics, and the left Jacobian of the rotation vector (for the
/// analytic Jacobian of the residuals). Building it costs a Rodrigues rotation (a sine and
/// a cosine), so the adjustment builds it once per camera and state, not per observation.
#[derive(Debug, Clone, Copy)]
struct CamModel {
    r: Rotation3<f64>,
    t: Vector3<f64>,
    k: Intrinsics,
    /// `J_l(ω)`: ∂(R(ω) x)/∂ω = −[R x]× J_l(ω).
    jl: Matrix3<f64>,
}

impl CamModel {
    fn of(p: &CamParams) -> Self {
        let w = Vector3::new(p[0], p[1], p[2]);
        Self {
            r: Rotation3::new(w),
            t: Vector3::new(p[3], p[4], p[5]),
            k: intrinsics_of(p, &Intrinsics::v100r2()),
            jl: left_jacobian(&w),
        }
    }
}

/// The left Jacobian of SO(3) at the rotation vector `w`,
/// `I + (1 − cos θ)/θ² [w]× + (θ − sin θ)/θ³ [w]×²` (Barfoot 2017, "State Estimation for
/// Robotics", §7.1.3), by its Taylor series near θ = 0.
fn left_jacobian(w: &Vector3<f64>) -> Matrix3<f64> {
    let t2 = w.norm_squared();
    let (a, b) = if t2 < 1e-8 {
        (0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0)
    } else {
        let t = t2.sqrt();
        ((1.0 - t.cos()) / t2, (t - t.sin()) / (t2 * t))
    };
    let wx = w.cross_matrix();
    Matrix3::identity() + wx * a + wx * wx * b
}

/// Reprojection residuals (px) of the wand's three spheres in one camera.
fn residual(
    p: &CamParams,
    wand: &Wand,
    x0: &Point3<f64>,
    d: &Vector3<f64>,
    obs: &[Point2<f64>; 3],
) -> SMatrix<f64, 6, 1> {
    residual_of(&CamModel::of(p), wand, x0, d, obs)
}

/// [`residual`] for a camera already in projection form.
#[inline(always)]
fn residual_of(
    cam: &CamModel,
    wand: &Wand,
    x0: &Point3<f64>,
    d: &Vector3<f64>,
    obs: &[Point2<f64>; 3],
) -> SMatrix<f64, 6, 1> {
    let mut out = SMatrix::<f64, 6, 1>::zeros();
    for (i, s) in wand.positions_mm.iter().enumerate() {
        let e = project(cam, &(x0.coords + d * *s), &obs[i]).e;
        out[2 * i] = e.x;
        out[2 * i + 1] = e.y;
    }
    out
}

/// A wand sphere's centre seen by a camera: the quantities the residual and its
/// derivatives are built from.
struct Projection {
    /// `R x`, the centre rotated into the camera (before the translation).
    rx: Vector3<f64>,
    /// Its depth, clamped at 10⁻⁶ mm.
    z: f64,
    /// ∂z/∂q_z: 1, or 0 where the depth is clamped.
    dz: f64,
    /// The pinhole's normalised point.
    n: Vector2<f64>,
    /// That point distorted (Brown–Conrady), normalised.
    dist: Vector2<f64>,
    /// The residual against the blob (px).
    e: Vector2<f64>,
}

/// The sphere centre `x` (K) projected by `cam` and its residual against the blob `obs`.
#[inline(always)]
fn project(cam: &CamModel, x: &Vector3<f64>, obs: &Point2<f64>) -> Projection {
    let k = &cam.k;
    let rx = cam.r.matrix() * x;
    let q = rx + cam.t;
    let z = q.z.max(1e-6);
    let n = Vector2::new(q.x / z, q.y / z);
    let dist = k.distort(n);
    Projection {
        rx,
        z,
        dz: if q.z > 1e-6 { 1.0 } else { 0.0 },
        n,
        dist,
        e: Vector2::new(
            k.f_px * dist.x + k.cx_px - obs.x,
            k.f_px * dist.y + k.cy_px - obs.y,
        ),
    }
}

/// The tangent basis a wand direction is stepped in (see [`step_direction`]).
fn tangent_basis(d: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let helper = if d.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = d.cross(&helper).normalize();
    (e1, d.cross(&e1))
}

/// A unit direction stepped in its tangent plane.
fn step_direction(d: &Vector3<f64>, a: f64, b: f64) -> Vector3<f64> {
    let (e1, e2) = tangent_basis(d);
    (d + e1 * a + e2 * b).normalize()
}

/// Wand sample parameters stepped by `delta` (position, direction tangent).
fn step_wand(
    x0: &Point3<f64>,
    d: &Vector3<f64>,
    delta: &Vector5<f64>,
) -> (Point3<f64>, Vector3<f64>) {
    (
        x0 + Vector3::new(delta[0], delta[1], delta[2]),
        step_direction(d, delta[3], delta[4]),
    )
}

/// Residuals of one observation and their analytic Jacobians with respect to the camera's
/// 14 parameters (transposed: the normal equations' products read its rows as columns) and
/// the wand sample's 5 (the chain rule through the rotation vector's left Jacobian, the
/// pinhole and Brown–Conrady distortion).
struct Linearized {
    r: SMatrix<f64, 6, 1>,
    jct: SMatrix<f64, CAM_PARAMS, 6>,
    js: SMatrix<f64, 6, WAND_PARAMS>,
}

#[inline(always)]
fn linearize(
    cam: &CamModel,
    wand: &Wand,
    x0: &Point3<f64>,
    d: &Vector3<f64>,
    obs: &[Point2<f64>; 3],
) -> Linearized {
    let (rot, k) = (cam.r.matrix(), &cam.k);
    let (e1, e2) = tangent_basis(d);
    let (re1, re2) = (rot * e1, rot * e2);
    let mut out = Linearized {
        r: SMatrix::zeros(),
        jct: SMatrix::zeros(),
        js: SMatrix::zeros(),
    };
    for (i, s) in wand.positions_mm.iter().enumerate() {
        let Projection {
            rx,
            z,
            dz,
            n,
            dist,
            e,
        } = project(cam, &(x0.coords + d * *s), &obs[i]);
        let (x, y) = (n.x, n.y);
        let r2 = x * x + y * y;
        out.r[2 * i] = e.x;
        out.r[2 * i + 1] = e.y;
        // ∂px/∂q = f · ∂distort/∂n · ∂n/∂q (z clamped: no dependence on q.z).
        let dn_dq = SMatrix::<f64, 2, 3>::new(1.0 / z, 0.0, -x / z * dz, 0.0, 1.0 / z, -y / z * dz);
        let a = k.distort_jacobian(n) * dn_dq * k.f_px;
        let a_rot = a * (-rx.cross_matrix() * cam.jl);
        let ar = a * rot;
        let f = k.f_px;
        let (r4, xy) = (r2 * r2, x * y);
        let cols: [[f64; 2]; CAM_PARAMS] = [
            [a_rot[(0, 0)], a_rot[(1, 0)]],
            [a_rot[(0, 1)], a_rot[(1, 1)]],
            [a_rot[(0, 2)], a_rot[(1, 2)]],
            [a[(0, 0)], a[(1, 0)]],
            [a[(0, 1)], a[(1, 1)]],
            [a[(0, 2)], a[(1, 2)]],
            [dist.x, dist.y],
            [1.0, 0.0],
            [0.0, 1.0],
            [f * x * r2, f * y * r2],
            [f * x * r4, f * y * r4],
            [f * x * r4 * r2, f * y * r4 * r2],
            [f * 2.0 * xy, f * (r2 + 2.0 * y * y)],
            [f * (r2 + 2.0 * x * x), f * 2.0 * xy],
        ];
        for (c, [u, v]) in cols.iter().enumerate() {
            out.jct[(c, 2 * i)] = *u;
            out.jct[(c, 2 * i + 1)] = *v;
        }
        let (da, db) = (a * re1 * *s, a * re2 * *s);
        for c in 0..3 {
            out.js[(2 * i, c)] = ar[(0, c)];
            out.js[(2 * i + 1, c)] = ar[(1, c)];
        }
        out.js[(2 * i, 3)] = da.x;
        out.js[(2 * i + 1, 3)] = da.y;
        out.js[(2 * i, 4)] = db.x;
        out.js[(2 * i + 1, 4)] = db.y;
    }
    out
}

/// Triangulates one point from pixels in several cameras of a rig whose views are
/// `views` (linear, on undistorted rays: the reconstruction's [`triangulate_rays`]).
fn triangulate(
    views: &[CameraView],
    rays: impl Iterator<Item = (usize, Point2<f64>)>,
) -> Option<Point3<f64>> {
    triangulate_rays(rays.map(|(c, px)| (views[c].centre, views[c].ray_direction(px))))
}

/// One camera block of the normal equations.
type CamBlock = SMatrix<f64, CAM_PARAMS, CAM_PARAMS>;
/// A camera–wand-sample block of the normal equations.
type CrossBlock = SMatrix<f64, CAM_PARAMS, WAND_PARAMS>;

struct Problem<'a> {
    recording: &'a WandRecording,
    wand: Wand,
    template: Vec<Intrinsics>,
    /// Index of each camera parameter among the free ones (`None`: held fixed).
    free: Vec<[Option<usize>; CAM_PARAMS]>,
    n_free: usize,
    /// The observations of each wand sample (indices into the recording).
    by_sample: Vec<Vec<usize>>,
}

struct State {
    cams: Vec<CamParams>,
    wands: Vec<(Point3<f64>, Vector3<f64>)>,
}

/// A step of the adjustment: per camera (zero on the fixed parameters) and per wand sample.
struct Step {
    cams: Vec<SVector<f64, CAM_PARAMS>>,
    wands: Vec<Vector5<f64>>,
}

impl Step {
    /// `s` moved by this step (the fixed parameters left as they are).
    fn apply(&self, s: &State, problem: &Problem) -> State {
        let mut cams = s.cams.clone();
        for ((p, d), free) in cams.iter_mut().zip(&self.cams).zip(&problem.free) {
            for (k, slot) in free.iter().enumerate() {
                if slot.is_some() {
                    p[k] += d[k];
                }
            }
        }
        State {
            cams,
            wands: s
                .wands
                .iter()
                .zip(&self.wands)
                .map(|((x0, d), delta)| step_wand(x0, d, delta))
                .collect(),
        }
    }
}

/// The undamped normal equations JᵀJ, Jᵀr of a state, in blocks: per camera pair (U), per
/// observation (W, camera × its sample) and per wand sample (V).
struct Normal {
    u: Vec<CamBlock>,
    w: Vec<CrossBlock>,
    v: Vec<Matrix5<f64>>,
    g: Gradient,
}

/// A camera–wand-sample block of the Schur complement's factor, `Yₐᵀ = Wₐ L⁻ᵀ`.
type CrossFactor = SMatrix<f64, CAM_PARAMS, WAND_PARAMS>;

/// The gradient Jᵀr in blocks: per camera and per wand sample.
struct Gradient {
    gc: Vec<SVector<f64, CAM_PARAMS>>,
    gs: Vec<Vector5<f64>>,
}

impl Gradient {
    fn zeros(n_cam: usize, samples: usize) -> Self {
        Self {
            gc: vec![SVector::zeros(); n_cam],
            gs: vec![Vector5::zeros(); samples],
        }
    }

    /// Adds one observation's `Jᵀr`.
    #[inline(always)]
    fn add(&mut self, o: &WandObservation, l: &Linearized) {
        self.gc[o.camera] += l.jct * l.r;
        self.gs[o.sample] += l.js.transpose() * l.r;
    }
}

/// Damped normal equations factored by the Schur complement on the wand samples: each
/// sample's `V = L Lᵀ`, each observation's `Yₐᵀ = Wₐ L⁻ᵀ` (in recording order, grouped by
/// sample), and the reduced camera system's Cholesky factor.
struct Factored {
    v_chol: Vec<Cholesky<f64, U5>>,
    y: Vec<CrossFactor>,
    reduced: Cholesky<f64, Dyn>,
}

/// `s += sign · a bᵀ` (`sign` ±1; `s` a camera block, `a` and `b` of K columns) on column
/// `j` and rows `R0..N` (the others are left as they are), as K scaled additions of `a`'s
/// columns: in place, and a loop of fixed length the baseline target runs two lanes wide.
/// Each entry adds the same K products in the same order as its transposed twin of `b aᵀ`,
/// so a Gram block (`a` = `b`) comes out exactly symmetric.
#[inline(always)]
fn add_outer_column<const K: usize, const R0: usize, const N: usize>(
    s: &mut CamBlock,
    a: &SMatrix<f64, CAM_PARAMS, K>,
    b: &SMatrix<f64, CAM_PARAMS, K>,
    sign: f64,
    j: usize,
) {
    let mut col: [f64; CAM_PARAMS] = s.column(j).into();
    for k in 0..K {
        let c = sign * b[(j, k)];
        let ak = &a.as_slice()[k * CAM_PARAMS..(k + 1) * CAM_PARAMS];
        for (x, y) in col[R0..N].iter_mut().zip(&ak[R0..N]) {
            *x += y * c;
        }
    }
    s.set_column(j, &col.into());
}

/// [`add_outer_column`] on all rows from R0 of every column from C0.
#[inline(always)]
fn add_outer_from<const K: usize, const R0: usize, const C0: usize>(
    s: &mut CamBlock,
    a: &SMatrix<f64, CAM_PARAMS, K>,
    b: &SMatrix<f64, CAM_PARAMS, K>,
    sign: f64,
) {
    for j in C0..CAM_PARAMS {
        add_outer_column::<K, R0, CAM_PARAMS>(s, a, b, sign, j);
    }
}

/// [`add_outer_from`] on the entries the adjustment solves for: a block's rows (columns)
/// of the gauge camera's pose, held fixed, are skipped when `a` (`b`) is that camera's.
#[inline(always)]
fn add_outer<const K: usize>(
    s: &mut CamBlock,
    (a, a_gauge): (&SMatrix<f64, CAM_PARAMS, K>, bool),
    (b, b_gauge): (&SMatrix<f64, CAM_PARAMS, K>, bool),
    sign: f64,
) {
    match (a_gauge, b_gauge) {
        (false, false) => add_outer_from::<K, 0, 0>(s, a, b, sign),
        (true, false) => add_outer_from::<K, GAUGE_PARAMS, 0>(s, a, b, sign),
        (false, true) => add_outer_from::<K, 0, GAUGE_PARAMS>(s, a, b, sign),
        (true, true) => add_outer_from::<K, GAUGE_PARAMS, GAUGE_PARAMS>(s, a, b, sign),
    }
}

/// `s += sign · a aᵀ` (a Gram block) on the entries on and above the diagonal that the
/// adjustment solves for, column pair by column pair with rows up to the pair's diagonal
/// (112 of the 196 entries, a few below the diagonal included; of the gauge camera's,
/// whose pose rows and columns are skipped as in [`add_outer`], 40 of 64); the others are
/// left as they are, for [`mirror_upper`] to fill. Each entry computed is the one
/// [`add_outer`] computes, to the bit.
#[inline(always)]
fn add_gram_upper<const K: usize>(
    s: &mut CamBlock,
    (a, gauge): (&SMatrix<f64, CAM_PARAMS, K>, bool),
    sign: f64,
) {
    /// Columns `j` and `j + 1`, rows `R0..N`.
    #[inline(always)]
    fn pair<const K: usize, const R0: usize, const N: usize>(
        s: &mut CamBlock,
        a: &SMatrix<f64, CAM_PARAMS, K>,
        sign: f64,
        j: usize,
    ) {
        add_outer_column::<K, R0, N>(s, a, a, sign, j);
        add_outer_column::<K, R0, N>(s, a, a, sign, j + 1);
    }
    const G: usize = GAUGE_PARAMS;
    if gauge {
        pair::<K, G, { G + 2 }>(s, a, sign, G);
        pair::<K, G, { G + 4 }>(s, a, sign, G + 2);
        pair::<K, G, { G + 6 }>(s, a, sign, G + 4);
        pair::<K, G, { G + 8 }>(s, a, sign, G + 6);
        return;
    }
    pair::<K, 0, 2>(s, a, sign, 0);
    pair::<K, 0, 4>(s, a, sign, 2);
    pair::<K, 0, 6>(s, a, sign, 4);
    pair::<K, 0, 8>(s, a, sign, 6);
    pair::<K, 0, 10>(s, a, sign, 8);
    pair::<K, 0, 12>(s, a, sign, 10);
    pair::<K, 0, 14>(s, a, sign, 12);
}

/// Fills the entries below the diagonal of `s` with their transposed twins above it.
#[inline(always)]
fn mirror_upper(s: &mut CamBlock) {
    for j in 0..CAM_PARAMS {
        for i in j + 1..CAM_PARAMS {
            s[(i, j)] = s[(j, i)];
        }
    }
}

/// `W L⁻ᵀ` (the transpose of `L⁻¹ Wᵀ`) for a lower-triangular `L` with a nonzero diagonal
/// (a Cholesky factor; its strict upper triangle is never read), in place of `W`, by forward
/// substitution on W's 14-long columns: per entry the same operations in the same order as
/// nalgebra's `solve_lower_triangular` of `Wᵀ` (divide by the pivot, then subtract its
/// multiples from the rows below), so the same bits, without the transposed copies. The
/// pivot column is copied out before the columns after it are updated, so those updates run
/// two lanes wide on the baseline target (740 instructions a call against 1135 with both
/// borrowed from the one array; callgrind, examples/wanding lab 1 8); in place, the block
/// is not copied in, out and into the factor's `Vec` (three 560-byte `memcpy`s a call).
#[inline(always)]
fn solve_lower_right(l: &Matrix5<f64>, y: &mut CrossFactor) {
    let cols = y.as_mut_slice();
    for i in 0..WAND_PARAMS {
        let pivot = l[(i, i)];
        let (done, rest) = cols.split_at_mut((i + 1) * CAM_PARAMS);
        let mut yi = [0.0; CAM_PARAMS];
        yi.copy_from_slice(&done[i * CAM_PARAMS..]);
        for x in yi.iter_mut() {
            *x /= pivot;
        }
        done[i * CAM_PARAMS..].copy_from_slice(&yi);
        for (k, yk) in rest.chunks_exact_mut(CAM_PARAMS).enumerate() {
            let lki = l[(i + 1 + k, i)];
            for (x, c) in yk.iter_mut().zip(&yi) {
                *x -= lki * c;
            }
        }
    }
}

impl Problem<'_> {
    // The adjustment's five kernels as it calls them: each `*_with` below, compiled for AVX2
    // where the CPU has it (`navtwin_core::avx2_kernel`). The block kernels they call
    // (`add_outer_column` and its callers, `solve_lower_right`, `linearize`, `project`,
    // `residual_of`, `Gradient::add`) are `#[inline(always)]` so that they are compiled into
    // the AVX2 copies: the block products then run four lanes wide in three-operand form.
    // Measured (callgrind, examples/lab_wanding 0 1, the thesis run's eight wandings):
    // `wand_calibrate` 1.458 → 1.105 G instructions, user time 0.66–0.73 → 0.48–0.56 s for
    // `lab_wanding 0 3`. Valgrind 3.19 does not decode every AVX encoding (the register form
    // of `vmovq`, `c5 79 d6`, which a variant with `W = J_cᵀJ_s` written out emitted, stops it
    // with SIGILL); this build runs under it.
    navtwin_core::avx2_kernel!(fn cost = cost_with(&self: Problem<'_>, s: &State) -> f64);
    navtwin_core::avx2_kernel!(fn normal = normal_with(&self: Problem<'_>, s: &State) -> Normal);
    navtwin_core::avx2_kernel!(fn gradient = gradient_with(&self: Problem<'_>, s: &State) -> Gradient);
    navtwin_core::avx2_kernel!(
        fn factor = factor_with(&self: Problem<'_>, n: &Normal, lambda: f64) -> Option<Factored>
    );
    navtwin_core::avx2_kernel!(
        fn solve = solve_with(
            &self: Problem<'_>,
            w: &[CrossBlock],
            f: &Factored,
            g: &Gradient,
        ) -> Option<Step>
    );

    /// The cost: the sum of the squared reprojection residuals (px²).
    #[inline(always)]
    fn cost_with(&self, s: &State) -> f64 {
        let models: Vec<CamModel> = s.cams.iter().map(CamModel::of).collect();
        self.recording
            .observations
            .iter()
            .map(|o| {
                let (x0, d) = &s.wands[o.sample];
                residual_of(&models[o.camera], &self.wand, x0, d, &o.px).norm_squared()
            })
            .sum()
    }

    /// The normal equations at `s` (analytic Jacobians, [`linearize`]).
    #[inline(always)]
    fn normal_with(&self, s: &State) -> Normal {
        let n_cam = s.cams.len();
        let ns = self.recording.samples;
        let mut n = Normal {
            u: vec![CamBlock::zeros(); n_cam],
            w: Vec::with_capacity(self.recording.observations.len()),
            v: vec![Matrix5::zeros(); ns],
            g: Gradient::zeros(n_cam, ns),
        };
        let models: Vec<CamModel> = s.cams.iter().map(CamModel::of).collect();
        for o in &self.recording.observations {
            let (x0, d) = &s.wands[o.sample];
            let l = linearize(&models[o.camera], &self.wand, x0, d, &o.px);
            let gauge = o.camera == GAUGE_CAMERA;
            add_gram_upper(&mut n.u[o.camera], (&l.jct, gauge), 1.0);
            n.w.push(l.jct * l.js);
            n.v[o.sample] += l.js.transpose() * l.js;
            n.g.add(o, &l);
        }
        n.u.iter_mut().for_each(mirror_upper);
        n
    }

    /// The gradient Jᵀr at `s` alone (camera blocks, wand-sample blocks), what a step on
    /// an earlier state's factored normal equations needs ([`Problem::solve`]), without
    /// forming J: [`linearize`]'s chain rule applied transposed (reverse mode, as in the
    /// adjoint of Griewank & Walther 2008, "Evaluating Derivatives", §3.2). Per sphere
    /// `t = aᵀe` with `a = ∂px/∂q` (2×3); from it the translation's share `t`, the
    /// rotation's `J_lᵀ (R x × t)` (`J_lᵀ` once per camera, on the sum), the wand position's
    /// `Rᵀ t` and its direction's `(R eₖ)·t s`, each summed before the last product. The
    /// same gradient as `linearize`'s `Jᵀr` but for rounding (a test bounds the difference).
    #[inline(always)]
    fn gradient_with(&self, s: &State) -> Gradient {
        let n_cam = s.cams.len();
        let models: Vec<CamModel> = s.cams.iter().map(CamModel::of).collect();
        let mut g = Gradient::zeros(n_cam, self.recording.samples);
        // Σ R x × t per camera: the rotation vector's gradient is J_lᵀ of it.
        let mut turn = vec![Vector3::zeros(); n_cam];
        for o in &self.recording.observations {
            let cam = &models[o.camera];
            let (k, f) = (&cam.k, cam.k.f_px);
            let (x0, d) = &s.wands[o.sample];
            let gc = &mut g.gc[o.camera];
            let (mut t_sum, mut st_sum) = (Vector3::zeros(), Vector3::zeros());
            for (i, s) in self.wand.positions_mm.iter().enumerate() {
                let p = project(cam, &(x0.coords + d * *s), &o.px[i]);
                let (x, y, e) = (p.n.x, p.n.y, p.e);
                // t = aᵀe = ∂n/∂qᵀ (f ∂distort/∂nᵀ e).
                let h = k.distort_jacobian(p.n).tr_mul(&e) * f;
                let t = Vector3::new(h.x, h.y, -(x * h.x + y * h.y) * p.dz) / p.z;
                turn[o.camera] += p.rx.cross(&t);
                t_sum += t;
                st_sum += t * *s;
                // The intrinsics' columns of `linearize`, each dotted with e.
                let r2 = x * x + y * y;
                let w = f * (x * e.x + y * e.y);
                let xy2 = 2.0 * x * y;
                gc[6] += p.dist.dot(&e);
                gc[7] += e.x;
                gc[8] += e.y;
                gc[9] += w * r2;
                gc[10] += w * r2 * r2;
                gc[11] += w * r2 * r2 * r2;
                gc[12] += f * (xy2 * e.x + (r2 + 2.0 * y * y) * e.y);
                gc[13] += f * ((r2 + 2.0 * x * x) * e.x + xy2 * e.y);
            }
            for (c, v) in t_sum.iter().enumerate() {
                gc[3 + c] += v;
            }
            let rot = cam.r.matrix();
            let (along, tilt) = (rot.tr_mul(&t_sum), rot.tr_mul(&st_sum));
            let (e1, e2) = tangent_basis(d);
            g.gs[o.sample] += Vector5::new(along.x, along.y, along.z, e1.dot(&tilt), e2.dot(&tilt));
        }
        for ((gc, cam), turn) in g.gc.iter_mut().zip(&models).zip(&turn) {
            let r = cam.jl.tr_mul(turn);
            for (c, v) in r.iter().enumerate() {
                gc[c] = *v;
            }
        }
        g
    }

    /// The normal equations damped by `lambda` (Marquardt's diagonal scaling) and factored
    /// for the Schur complement on the wand samples; `None` if singular.
    #[inline(always)]
    fn factor_with(&self, n: &Normal, lambda: f64) -> Option<Factored> {
        let n_cam = n.u.len();
        // The reduced camera system in full camera blocks (fixed parameters dropped below).
        let mut schur = vec![CamBlock::zeros(); n_cam * n_cam];
        for (c, u) in n.u.iter().enumerate() {
            let mut u = *u;
            for i in 0..CAM_PARAMS {
                u[(i, i)] += lambda * u[(i, i)] + 1e-12;
            }
            schur[c * n_cam + c] = u;
        }
        // Per wand sample, with V = L Lᵀ and Yₐ = L⁻¹ Wₐᵀ: S_ab −= Yₐᵀ Y_b on the blocks
        // with a ≤ b only, the diagonal ones on and above their diagonal (the others are
        // their transposes, filled once afterwards, so S stays exactly symmetric; a sample
        // has one observation per camera, see `set_up`).
        let obs = &self.recording.observations;
        let mut v_chol = Vec::with_capacity(n.v.len());
        let mut y = Vec::with_capacity(obs.len());
        for (vi, members) in n.v.iter().zip(&self.by_sample) {
            let mut vi = *vi;
            for k in 0..WAND_PARAMS {
                vi[(k, k)] += lambda * vi[(k, k)] + 1e-12;
            }
            let chol = vi.cholesky()?;
            let l = chol.l_dirty();
            let first = y.len();
            for &a in members {
                y.push(n.w[a]);
                if let Some(ya) = y.last_mut() {
                    solve_lower_right(l, ya);
                }
            }
            for (ia, &a) in members.iter().enumerate() {
                let (ca, ya) = (obs[a].camera, &y[first + ia]);
                let ga = ca == GAUGE_CAMERA;
                add_gram_upper(&mut schur[ca * n_cam + ca], (ya, ga), -1.0);
                for (ib, &b) in members.iter().enumerate().skip(ia + 1) {
                    let (cb, yb) = (obs[b].camera, &y[first + ib]);
                    let gb = cb == GAUGE_CAMERA;
                    if ca < cb {
                        add_outer(&mut schur[ca * n_cam + cb], (ya, ga), (yb, gb), -1.0);
                    } else {
                        add_outer(&mut schur[cb * n_cam + ca], (yb, gb), (ya, ga), -1.0);
                    }
                }
            }
            v_chol.push(chol);
        }
        for ca in 0..n_cam {
            mirror_upper(&mut schur[ca * n_cam + ca]);
            for cb in 0..ca {
                schur[ca * n_cam + cb] = schur[cb * n_cam + ca].transpose();
            }
        }
        let p = self.n_free;
        let mut reduced = DMatrix::<f64>::zeros(p, p);
        for (ca, fa) in self.free.iter().enumerate() {
            for (ka, ia) in fa.iter().enumerate() {
                let Some(ia) = *ia else { continue };
                for (cb, fb) in self.free.iter().enumerate() {
                    let block = &schur[ca * n_cam + cb];
                    for (kb, ib) in fb.iter().enumerate() {
                        if let Some(ib) = *ib {
                            reduced[(ia, ib)] = block[(ka, kb)];
                        }
                    }
                }
            }
        }
        Some(Factored {
            v_chol,
            y,
            reduced: reduced.cholesky()?,
        })
    }

    /// The step on factored normal equations `f` (whose cross blocks are `w`) for the
    /// gradient `g`: the reduced camera system, then each wand sample by back-substitution;
    /// `None` if singular.
    #[inline(always)]
    fn solve_with(&self, w: &[CrossBlock], f: &Factored, g: &Gradient) -> Option<Step> {
        let n_cam = g.gc.len();
        let obs = &self.recording.observations;
        // rhsₐ = −gₐ + Yₐᵀ L⁻¹ g_s over the samples camera a saw.
        let mut rhs: Vec<SVector<f64, CAM_PARAMS>> = g.gc.iter().map(|g| -g).collect();
        let mut members_y = f.y.iter();
        for ((chol, gi), members) in f.v_chol.iter().zip(&g.gs).zip(&self.by_sample) {
            let lg = chol.l_dirty().solve_lower_triangular(gi)?;
            for (&a, ya) in members.iter().zip(members_y.by_ref()) {
                rhs[obs[a].camera] += ya * lg;
            }
        }
        let mut reduced_rhs = DVector::<f64>::zeros(self.n_free);
        for (ca, fa) in self.free.iter().enumerate() {
            for (ka, ia) in fa.iter().enumerate() {
                if let Some(ia) = *ia {
                    reduced_rhs[ia] = rhs[ca][ka];
                }
            }
        }
        let dc = f.reduced.solve(&reduced_rhs);
        let mut cams = vec![SVector::<f64, CAM_PARAMS>::zeros(); n_cam];
        for (c, free) in self.free.iter().enumerate() {
            for (k, slot) in free.iter().enumerate() {
                if let Some(i) = *slot {
                    cams[c][k] = dc[i];
                }
            }
        }
        let mut wands = Vec::with_capacity(g.gs.len());
        for ((chol, gi), members) in f.v_chol.iter().zip(&g.gs).zip(&self.by_sample) {
            let mut b = -gi;
            for &a in members {
                b -= w[a].tr_mul(&cams[obs[a].camera]);
            }
            wands.push(chol.solve(&b));
        }
        Some(Step { cams, wands })
    }
}

/// The result of [`adjust`].
struct Adjusted {
    state: State,
    cost: f64,
    /// Iterations, full and chord.
    iterations: usize,
    /// Iterations on fresh normal equations.
    full_steps: usize,
}

/// Levenberg–Marquardt from `state` (Marquardt's diagonal damping, λ ÷10 on success and
/// ×10 on failure) until an accepted step lowers the cost by less than
/// [`STOP_REL_DECREASE`], no damping gives a lower cost, or `max_iterations`; in the tail
/// chord steps on frozen factored equations once a full step gains less than
/// `freeze_below` ([`FREEZE_BELOW`]; 0: full steps only), [`REFRESH_RATIO`].
fn adjust(
    problem: &Problem,
    mut state: State,
    max_iterations: usize,
    freeze_below: f64,
) -> Adjusted {
    let mut cost = problem.cost(&state);
    let mut lambda = 1e-3;
    let mut iterations = 0;
    let mut full_steps = 0;
    // The factored normal equations of the last full step, reused while they contract.
    let mut frozen: Option<(Normal, Factored)> = None;
    let mut last_rel = f64::INFINITY;
    while iterations < max_iterations {
        iterations += 1;
        if let Some((normal, f)) = &frozen {
            // A step on the frozen equations with the gradient at the current state.
            let next = problem
                .solve(&normal.w, f, &problem.gradient(&state))
                .map(|step| step.apply(&state, problem));
            if let Some((next, c)) = next.map(|n| {
                let c = problem.cost(&n);
                (n, c)
            }) && c.is_finite()
                && c < cost
            {
                let rel = (cost - c) / cost.max(f64::MIN_POSITIVE);
                state = next;
                cost = c;
                if rel <= STOP_REL_DECREASE {
                    break;
                }
                if rel > REFRESH_RATIO * last_rel {
                    frozen = None;
                }
                last_rel = rel;
                continue;
            }
            // No decrease: this iteration is a full one.
            frozen = None;
        }
        let mut improved = false;
        full_steps += 1;
        let normal = problem.normal(&state);
        while lambda < 1e12 {
            let step = problem.factor(&normal, lambda).and_then(|f| {
                let step = problem.solve(&normal.w, &f, &normal.g)?;
                Some((f, step.apply(&state, problem)))
            });
            match step {
                Some((f, next)) => {
                    let c = problem.cost(&next);
                    if c.is_finite() && c < cost {
                        let rel = (cost - c) / cost.max(f64::MIN_POSITIVE);
                        state = next;
                        cost = c;
                        lambda = (lambda / 10.0).max(1e-12);
                        improved = rel > STOP_REL_DECREASE;
                        if rel < freeze_below {
                            frozen = Some((normal, f));
                            last_rel = rel;
                        }
                        break;
                    }
                    lambda *= 10.0;
                }
                None => lambda *= 10.0,
            }
        }
        if !improved {
            break;
        }
    }
    Adjusted {
        state,
        cost,
        iterations,
        full_steps,
    }
}

/// The adjustment's problem and its starting state: the recording checked, camera 0's pose
/// held fixed (the gauge), each wand sample triangulated from `initial`.
fn set_up<'a>(
    recording: &'a WandRecording,
    initial: &Rig,
    wand: &Wand,
) -> Result<(Problem<'a>, State), TrackingError> {
    let n_cam = initial.cameras.len();
    if n_cam < 2 {
        return Err(TrackingError::TooFew {
            what: "cameras",
            needed: 2,
            got: n_cam,
        });
    }
    if recording.samples < MIN_WAND_SAMPLES {
        return Err(TrackingError::TooFew {
            what: "wand samples",
            needed: MIN_WAND_SAMPLES,
            got: recording.samples,
        });
    }
    if recording
        .observations
        .iter()
        .any(|o| o.camera >= n_cam || o.sample >= recording.samples)
    {
        return Err(TrackingError::InvalidParameter {
            name: "recording",
            reason: "an observation names a camera or sample that does not exist".into(),
        });
    }
    let mut seen = vec![false; n_cam * recording.samples];
    for o in &recording.observations {
        let slot = &mut seen[o.sample * n_cam + o.camera];
        if *slot {
            return Err(TrackingError::InvalidParameter {
                name: "recording",
                reason: "a camera observes one wand sample twice".into(),
            });
        }
        *slot = true;
    }
    let mut n_free = 0;
    let free = (0..n_cam)
        .map(|c| {
            let mut f = [None; CAM_PARAMS];
            for (k, slot) in f.iter_mut().enumerate() {
                if c != GAUGE_CAMERA || k >= GAUGE_PARAMS {
                    *slot = Some(n_free);
                    n_free += 1;
                }
            }
            f
        })
        .collect();
    let problem = Problem {
        recording,
        wand: *wand,
        template: initial.cameras.iter().map(|c| c.intrinsics).collect(),
        free,
        n_free,
        by_sample: {
            let mut by_sample = vec![Vec::new(); recording.samples];
            for (i, o) in recording.observations.iter().enumerate() {
                by_sample[o.sample].push(i);
            }
            by_sample
        },
    };
    let mut wands = Vec::with_capacity(recording.samples);
    let views = initial.views();
    for members in &problem.by_sample {
        let end = |i: usize| {
            triangulate(
                &views,
                members.iter().map(|&o| {
                    let o = &recording.observations[o];
                    (o.camera, o.px[i])
                }),
            )
        };
        let (Some(a), Some(b)) = (end(0), end(2)) else {
            return Err(TrackingError::Numerical(
                "a wand sample could not be triangulated".into(),
            ));
        };
        let d = (b - a)
            .try_normalize(1e-9)
            .ok_or_else(|| TrackingError::Numerical("wand ends coincide".into()))?;
        wands.push((a, d));
    }
    let state = State {
        cams: initial.cameras.iter().map(to_params).collect(),
        wands,
    };
    Ok((problem, state))
}

/// Bundle-adjusts the rig to the recording, starting from `initial` (poses in K, camera 0
/// at the gauge), with the wand as the software declares it.
pub fn calibrate(
    recording: &WandRecording,
    initial: &Rig,
    wand: &Wand,
    max_iterations: usize,
) -> Result<Calibration, TrackingError> {
    let (problem, state) = set_up(recording, initial, wand)?;
    let Adjusted {
        state,
        cost,
        iterations,
        full_steps,
    } = adjust(&problem, state, max_iterations, FREEZE_BELOW);
    let cameras: Vec<Camera> = state
        .cams
        .iter()
        .zip(&problem.template)
        .map(|(p, t)| to_camera(p, t))
        .collect();
    let rig = Rig { cameras };
    let reports = report(&rig, recording, wand, &state, &problem);
    let n_res = recording.observations.len() * 3;
    Ok(Calibration {
        rig,
        reports,
        reprojection_rms_px: (cost / n_res.max(1) as f64).sqrt(),
        iterations,
        full_steps,
    })
}

/// Motive's result screen: per camera, reprojection RMS and mean wand-length error of the
/// samples it saw (wand ends triangulated with the final calibration from every camera).
fn report(
    rig: &Rig,
    recording: &WandRecording,
    wand: &Wand,
    state: &State,
    problem: &Problem,
) -> Vec<CameraReport> {
    let n_cam = rig.cameras.len();
    let mut sq = vec![0.0; n_cam];
    let mut count = vec![0usize; n_cam];
    let mut wand_err = vec![0.0; n_cam];
    let mut by_sample: Vec<Vec<&WandObservation>> = vec![Vec::new(); recording.samples];
    for o in &recording.observations {
        let (x0, d) = &state.wands[o.sample];
        sq[o.camera] += residual(&state.cams[o.camera], &problem.wand, x0, d, &o.px).norm_squared();
        count[o.camera] += 1;
        by_sample[o.sample].push(o);
    }
    let views = rig.views();
    for obs in &by_sample {
        let end = |i: usize| triangulate(&views, obs.iter().map(|o| (o.camera, o.px[i])));
        if let (Some(a), Some(b)) = (end(0), end(2)) {
            let err = ((b - a).norm() - wand.length_mm()).abs();
            for o in obs {
                wand_err[o.camera] += err;
            }
        }
    }
    (0..n_cam)
        .map(|c| CameraReport {
            samples: count[c],
            reprojection_rms_px: (sq[c] / (3 * count[c]).max(1) as f64).sqrt(),
            wand_error_mm: wand_err[c] / count[c].max(1) as f64,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The finite-difference Jacobians the adjustment used before the analytic ones
    /// (central differences, steps per parameter type), as the reference.
    fn central_differences(
        p: &CamParams,
        wand: &Wand,
        x0: &Point3<f64>,
        d: &Vector3<f64>,
        obs: &[Point2<f64>; 3],
    ) -> (SMatrix<f64, 6, CAM_PARAMS>, SMatrix<f64, 6, WAND_PARAMS>) {
        const STEPS: CamParams = [
            1e-7, 1e-7, 1e-7, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-7, 1e-7, 1e-7, 1e-8, 1e-8,
        ];
        let mut jc = SMatrix::<f64, 6, CAM_PARAMS>::zeros();
        for (k, h) in STEPS.iter().enumerate() {
            let (mut plus, mut minus) = (*p, *p);
            plus[k] += h;
            minus[k] -= h;
            let col = (residual(&plus, wand, x0, d, obs) - residual(&minus, wand, x0, d, obs))
                / (2.0 * h);
            jc.set_column(k, &col);
        }
        let mut js = SMatrix::<f64, 6, WAND_PARAMS>::zeros();
        for k in 0..WAND_PARAMS {
            let h = if k < 3 { 1e-4 } else { 1e-7 };
            let mut delta = Vector5::zeros();
            delta[k] = h;
            let (xp, dp) = step_wand(x0, d, &delta);
            let (xm, dm) = step_wand(x0, d, &(-delta));
            let col =
                (residual(p, wand, &xp, &dp, obs) - residual(p, wand, &xm, &dm, obs)) / (2.0 * h);
            js.set_column(k, &col);
        }
        (jc, js)
    }

    /// Nalgebra's triangular solve of `Wᵀ`, transposed: what [`solve_lower_right`] replaces.
    /// Every f64 of a sequence of matrices, as bits.
    fn bits<'a, const R: usize, const C: usize>(
        ms: impl IntoIterator<Item = &'a SMatrix<f64, R, C>>,
    ) -> Vec<u64> {
        ms.into_iter()
            .flat_map(|m| m.iter().map(|x| x.to_bits()))
            .collect()
    }

    #[test]
    fn avx2_builds_compute_the_baselines_bits() {
        // The `*_with` methods called here are inlined into this test, compiled for the
        // baseline target: the computation as it was before the AVX2 builds, the oracle.
        assert!(
            navtwin_core::simd::has_avx2(),
            "this machine runs the baseline build only: the test compares nothing"
        );
        for seed in 1..=3 {
            let (recording, initial, wand) = lab_like_problem(seed);
            let (problem, mut state) = set_up(&recording, &initial, &wand).unwrap();
            for _ in 0..4 {
                assert_eq!(
                    problem.cost(&state).to_bits(),
                    problem.cost_with(&state).to_bits()
                );
                let (n, oracle) = (problem.normal(&state), problem.normal_with(&state));
                assert_eq!(bits(&n.u), bits(&oracle.u));
                assert_eq!(bits(&n.w), bits(&oracle.w));
                assert_eq!(bits(&n.v), bits(&oracle.v));
                assert_eq!(bits(&n.g.gc), bits(&oracle.g.gc));
                assert_eq!(bits(&n.g.gs), bits(&oracle.g.gs));
                let (g, oracle) = (problem.gradient(&state), problem.gradient_with(&state));
                assert_eq!(bits(&g.gc), bits(&oracle.gc));
                assert_eq!(bits(&g.gs), bits(&oracle.gs));
                let mut next = None;
                for lambda in [1e-3, 1e-9] {
                    let f = problem.factor(&n, lambda).unwrap();
                    let oracle = problem.factor_with(&n, lambda).unwrap();
                    let l =
                        |f: &Factored| f.v_chol.iter().map(|c| *c.l_dirty()).collect::<Vec<_>>();
                    assert_eq!(bits(&l(&f)), bits(&l(&oracle)));
                    assert_eq!(bits(&f.y), bits(&oracle.y));
                    let reduced = |f: &Factored| {
                        f.reduced
                            .l_dirty()
                            .iter()
                            .map(|x| x.to_bits())
                            .collect::<Vec<_>>()
                    };
                    assert_eq!(reduced(&f), reduced(&oracle));
                    let step = problem.solve(&n.w, &f, &g).unwrap();
                    let oracle = problem.solve_with(&n.w, &f, &g).unwrap();
                    assert_eq!(bits(&step.cams), bits(&oracle.cams));
                    assert_eq!(bits(&step.wands), bits(&oracle.wands));
                    next = Some(step.apply(&state, &problem));
                }
                state = next.unwrap();
            }
        }
    }

    #[test]
    fn solve_lower_right_is_nalgebras_solve_bit_for_bit() {
        let mut rng = SeededRng::seed_from_u64(5);
        let mut gauss = || -> f64 { StandardNormal.sample(&mut rng) };
        for _ in 0..50 {
            let a = SMatrix::<f64, 8, WAND_PARAMS>::from_fn(|_, _| gauss());
            let v = a.transpose() * a + Matrix5::identity() * 1e-3;
            let w = CrossBlock::from_fn(|_, _| gauss() * 1e3);
            let l = v.cholesky().unwrap().l();
            let reference = l
                .solve_lower_triangular(&w.transpose())
                .unwrap()
                .transpose();
            let mut y = w;
            solve_lower_right(&l, &mut y);
            assert_eq!(y, reference);
        }
    }

    /// The gauge variants of the block product compute the entries the adjustment reads
    /// bit for bit as the full product does (the others they leave as they were).
    #[test]
    fn gauge_block_products_equal_the_full_ones_where_read() {
        let mut rng = SeededRng::seed_from_u64(6);
        let mut gauss = || -> f64 { StandardNormal.sample(&mut rng) };
        for _ in 0..20 {
            let a = CrossFactor::from_fn(|_, _| gauss());
            let b = CrossFactor::from_fn(|_, _| gauss());
            let start = CamBlock::from_fn(|_, _| gauss());
            let mut full = start;
            add_outer(&mut full, (&a, false), (&b, false), -1.0);
            for (ga, gb) in [(true, false), (false, true), (true, true)] {
                let mut part = start;
                add_outer(&mut part, (&a, ga), (&b, gb), -1.0);
                for i in 0..CAM_PARAMS {
                    for j in 0..CAM_PARAMS {
                        let read = (!ga || i >= GAUGE_PARAMS) && (!gb || j >= GAUGE_PARAMS);
                        let expected = if read { full[(i, j)] } else { start[(i, j)] };
                        assert_eq!(part[(i, j)].to_bits(), expected.to_bits(), "({i}, {j})");
                    }
                }
            }
        }
    }

    /// The Gram products on and above the diagonal, mirrored, equal the full products
    /// ([`add_outer`], the oracle) bit for bit on every entry the adjustment reads, for the
    /// normal equations' `U` (six rows a factor) and the Schur complement's diagonal (five).
    #[test]
    fn upper_gram_products_mirrored_equal_the_full_ones() {
        fn check<const K: usize>(gauss: &mut impl FnMut() -> f64) {
            let a = SMatrix::<f64, CAM_PARAMS, K>::from_fn(|_, _| gauss());
            let half = CamBlock::from_fn(|_, _| gauss());
            let start = half + half.transpose();
            for (gauge, sign) in [(false, 1.0), (false, -1.0), (true, 1.0), (true, -1.0)] {
                let mut full = start;
                add_outer(&mut full, (&a, gauge), (&a, gauge), sign);
                let mut upper = start;
                add_gram_upper(&mut upper, (&a, gauge), sign);
                mirror_upper(&mut upper);
                for i in 0..CAM_PARAMS {
                    for j in 0..CAM_PARAMS {
                        if !gauge || (i >= GAUGE_PARAMS && j >= GAUGE_PARAMS) {
                            assert_eq!(
                                upper[(i, j)].to_bits(),
                                full[(i, j)].to_bits(),
                                "({i}, {j})"
                            );
                        }
                    }
                }
            }
        }
        let mut rng = SeededRng::seed_from_u64(7);
        let mut gauss = || -> f64 { StandardNormal.sample(&mut rng) };
        for _ in 0..200 {
            check::<6>(&mut gauss);
            check::<WAND_PARAMS>(&mut gauss);
        }
    }

    /// A recording in which one camera observes one sample twice is refused.
    #[test]
    fn a_camera_seeing_a_sample_twice_is_refused() {
        let (mut recording, initial, wand) = lab_like_problem(1);
        let twice = recording.observations[0];
        recording.observations.insert(1, twice);
        assert!(matches!(
            set_up(&recording, &initial, &wand),
            Err(TrackingError::InvalidParameter { .. })
        ));
    }

    /// The reverse-mode gradient equals `linearize`'s `Jᵀr` (the oracle: the normal
    /// equations' gradient) but for rounding, block by block, at the start and at states
    /// stepped randomly from it, on a lab-like wanding (measured: camera entries within
    /// 6.6·10⁻¹⁵ of their value, wand blocks within 1.2·10⁻¹⁵ of the largest block).
    #[test]
    fn gradient_without_the_jacobian_is_linearizes() {
        let (recording, initial, wand) = lab_like_problem(3);
        let (problem, start) = set_up(&recording, &initial, &wand).unwrap();
        let mut rng = SeededRng::seed_from_u64(8);
        let mut gauss = || -> f64 { StandardNormal.sample(&mut rng) };
        let mut states = vec![start];
        for _ in 0..3 {
            let step = Step {
                cams: (0..initial.cameras.len())
                    .map(|_| {
                        SVector::<f64, CAM_PARAMS>::from_fn(|k, _| {
                            gauss()
                                * [
                                    1e-3, 1e-3, 1e-3, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1e-3, 1e-3,
                                    1e-3, 1e-4, 1e-4,
                                ][k]
                        })
                    })
                    .collect(),
                wands: (0..recording.samples)
                    .map(|_| Vector5::from_fn(|k, _| gauss() * if k < 3 { 1.0 } else { 1e-3 }))
                    .collect(),
            };
            let next = step.apply(&states[0], &problem);
            states.push(next);
        }
        for s in &states {
            let oracle = problem.normal(s).g;
            let g = problem.gradient(s);
            for (c, (a, b)) in g.gc.iter().zip(&oracle.gc).enumerate() {
                let first = if c == GAUGE_CAMERA { GAUGE_PARAMS } else { 0 };
                for k in first..CAM_PARAMS {
                    assert!(
                        (a[k] - b[k]).abs() <= 1e-11 * b[k].abs(),
                        "camera {c} parameter {k}: {} vs {}",
                        a[k],
                        b[k]
                    );
                }
            }
            let scale = oracle.gs.iter().map(|b| b.norm()).fold(0.0, f64::max);
            for (a, b) in g.gs.iter().zip(&oracle.gs) {
                assert!((a - b).norm() <= 1e-12 * scale, "{a} vs {b}");
            }
        }
    }

    /// A wanding like the thesis' (scenarios/params.toml: 600 samples; the lab's residual
    /// lens field on the true cameras), whose tail converges linearly.
    fn lab_like_problem(seed: u64) -> (WandRecording, Rig, Wand) {
        let lab = crate::lens_residual::LensResidualParams {
            rms_px: 0.29,
            correlation_px: 45.0,
        };
        let truth = Rig::lab_default()
            .unwrap()
            .with_lens_residuals(&lab, &mut SeededRng::seed_from_u64(11))
            .unwrap();
        let params = WandingParams {
            samples: 600,
            ..WandingParams::default()
        };
        let mut rng = SeededRng::seed_from_u64(seed);
        let recording = simulate_wanding(&truth, &params, &mut rng).unwrap();
        let initial = initial_guess(&truth, &params, &mut rng);
        (recording, initial, params.wand)
    }

    /// The chord tail stops where full steps would: one more undamped Gauss–Newton step on
    /// fresh normal equations gains less than the stopping rule's fraction (measured
    /// 2.9–4.9·10⁻¹¹ on seeds 1–4), and the cameras lie as near the full-step adjustment's
    /// as the two stopping points allow: measured ≤ 6.1·10⁻⁴ mm in `C_T_K`'s translation and
    /// ≤ 0.76 µrad in its rotation vector on these seeds; the bounds are what the stopping
    /// rule leaves (the full-step adjustment's cameras are up to 4·10⁻³ mm from the minimum
    /// converged to a relative decrease of 10⁻¹⁵, examples/wanding.rs on seeds 1–8).
    #[test]
    fn chord_tail_stops_at_the_full_steps_minimum() {
        for seed in 1..=4 {
            let (recording, initial, wand) = lab_like_problem(seed);
            let (problem, start) = set_up(&recording, &initial, &wand).unwrap();
            let full = adjust(&problem, start, 100, 0.0);
            let (_, start) = set_up(&recording, &initial, &wand).unwrap();
            let end = adjust(&problem, start, 100, FREEZE_BELOW);
            assert_eq!(full.full_steps, full.iterations);
            assert!(
                end.full_steps < end.iterations / 2,
                "{} of {}",
                end.full_steps,
                end.iterations
            );
            let normal = problem.normal(&end.state);
            let f = problem.factor(&normal, 0.0).unwrap();
            let step = problem.solve(&normal.w, &f, &normal.g).unwrap();
            let gain = (end.cost - problem.cost(&step.apply(&end.state, &problem))) / end.cost;
            assert!(gain < STOP_REL_DECREASE, "seed {seed}: {gain:e}");
            for (a, b) in full.state.cams.iter().zip(&end.state.cams) {
                let (ra, rb) = (
                    Vector3::new(a[0], a[1], a[2]),
                    Vector3::new(b[0], b[1], b[2]),
                );
                let (ta, tb) = (
                    Vector3::new(a[3], a[4], a[5]),
                    Vector3::new(b[3], b[4], b[5]),
                );
                assert!((ta - tb).norm() < 5e-3, "seed {seed}: {}", (ta - tb).norm());
                assert!((ra - rb).norm() < 3e-6, "seed {seed}: {}", (ra - rb).norm());
            }
        }
    }

    #[test]
    fn analytic_jacobians_match_central_differences() {
        let wand = Wand::cw500();
        let obs = [Point2::new(300.0, 200.0); 3];
        for (w, x0, d) in [
            (
                Vector3::new(0.1, -0.3, 0.2),
                Point3::new(-80.0, 40.0, 1500.0),
                Vector3::new(0.6, 0.3, 0.2),
            ),
            (
                Vector3::new(1e-6, 0.0, -2e-6),
                Point3::new(30.0, -60.0, 1200.0),
                Vector3::new(0.95, -0.1, 0.3),
            ),
            (
                Vector3::zeros(),
                Point3::new(0.0, 0.0, 900.0),
                Vector3::new(0.0, 1.0, 0.0),
            ),
        ] {
            let d = d.normalize();
            let p: CamParams = [
                w.x, w.y, w.z, 12.0, -7.0, 30.0, 752.0, 321.0, 238.0, -0.12, 0.08, -0.01, 4e-4,
                -3e-4,
            ];
            let lin = linearize(&CamModel::of(&p), &wand, &x0, &d, &obs);
            assert!((lin.r - residual(&p, &wand, &x0, &d, &obs)).norm() < 1e-9);
            let (jc, js) = central_differences(&p, &wand, &x0, &d, &obs);
            for (a, b) in [
                (lin.jct.transpose().as_slice(), jc.as_slice()),
                (lin.js.as_slice(), js.as_slice()),
            ] {
                for (x, y) in a.iter().zip(b) {
                    assert!((x - y).abs() < 1e-5 * (1.0 + y.abs()), "{x} vs {y}");
                }
            }
        }
    }
}
