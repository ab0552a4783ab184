//! 3-D reconstruction as Motive does it: undistort every blob with the *estimated*
//! calibration, match blobs across cameras by ray distance (no identities), triangulate from
//! ≥ 2 rays — linear least squares on the ray distances, then Gauss–Newton on the
//! reprojection error (Hartley & Zisserman, "Multiple View Geometry", 2nd ed., §12.2–12.5) —
//! and reject ghosts by giving each blob to one point only, best-supported points first.

use crate::camera::{Blob, CameraView};
use crate::rig::Rig;
use crate::tracking_error::{TrackingError, check_positive};
use nalgebra::{Point3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// Most cameras a rig may have (the OptiHub 2 takes six; a little headroom).
pub const MAX_CAMERAS: usize = 8;
const NONE: u16 = u16::MAX;
/// The refinement stops after a step shorter than this (mm). Gauss–Newton from the
/// linear point contracts linearly here: each step at most 1.4·10⁻³ of the one before
/// (measured over 4197 refinements of the tracker bench's scene, first steps up to
/// 0.11 mm, second up to 6·10⁻⁵ mm; over 6132 refinements of sim's `tracker_frames`
/// tests at most 1.3·10⁻³), so after a step below 0.1 mm the point is within
/// ~1.4·10⁻⁴ mm of the converged one, against ~0.03 mm of centroid noise per frame.
/// Measured against a stop at 10⁻² mm over 20 000 frames of the bench's scene on the
/// residual-field rig (172 470 points; 64 % of them refined twice at 10⁻² mm): largest
/// move 1.0·10⁻⁴ mm, 99.9 % below 6.3·10⁻⁵ mm, residuals within 8.3·10⁻⁶ mm, the same
/// blobs in the same points in the same order.
const REFINE_STEP_MM: f64 = 0.1;

/// Reconstruction settings (Motive's reconstruction pane).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReconstructionParams {
    /// Largest distance between a ray and the point it joins (mm): Motive's maximum
    /// residual. Default 5 mm: wide enough for a slightly off calibration, narrow enough
    /// that rays of different spheres (≥ 50 mm apart on a marker) never join.
    pub max_residual_mm: f64,
    /// Fewest rays a point needs (≥ 2). Default 2.
    pub min_rays: usize,
    /// Gauss–Newton steps of the reprojection refinement. Default 3.
    pub refine_iterations: usize,
}

impl Default for ReconstructionParams {
    fn default() -> Self {
        Self {
            max_residual_mm: 5.0,
            min_rays: 2,
            refine_iterations: 3,
        }
    }
}

/// One reconstructed 3-D marker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Marker3 {
    /// Position in the rig's frame (K for a calibrated rig, mm).
    pub position: Point3<f64>,
    /// Mean distance between the point and its rays (mm): Motive's residual.
    pub residual_mm: f64,
    /// How many cameras contributed a ray.
    pub rays: usize,
}

#[derive(Debug, Clone, Copy)]
struct Ray {
    origin: Point3<f64>,
    dir: Vector3<f64>,
    /// Undistorted normalised image coordinates of the blob.
    n: Vector2<f64>,
}

/// [`Candidate::rays`] of a re-find whose pair test is left until it can matter
/// ([`defer_refind`]).
const PENDING: usize = 0;
/// [`Candidate::rays`] of a pending re-find whose pair test found its triple again (a
/// copy, which the eager search never kept) or no point.
const DROPPED: usize = 1;

#[derive(Debug, Clone, Copy)]
struct Candidate {
    blob: [u16; MAX_CAMERAS],
    /// How many rays the set has; [`PENDING`] or [`DROPPED`] (below any level) for a
    /// re-find left pending.
    rays: usize,
    /// Mean ray distance of `linear` (set when the candidate is triangulated).
    residual_mm: f64,
    /// The linear least-squares point of the rays (the refinement's start; set when the
    /// candidate is triangulated).
    linear: Point3<f64>,
}

/// Reconstructs 3-D markers from the blobs of every camera of a (calibrated) rig.
/// Keeps its scratch buffers between frames, so a frame allocates nothing once warm.
#[derive(Debug, Clone)]
pub struct Reconstructor {
    views: Vec<CameraView>,
    /// Every camera pair (a < b, in the search's order) with its baseline
    /// `centre_a − centre_b` and [`apart_bound`] at twice the residual limit.
    pairs: Vec<CameraPair>,
    params: ReconstructionParams,
    rays: Vec<Vec<Ray>>,
    used: Vec<Vec<bool>>,
    candidates: Vec<Candidate>,
    order: Vec<u32>,
}

/// A camera pair of the pair search and what its tests need of the two cameras alone.
#[derive(Debug, Clone, Copy)]
struct CameraPair {
    a: usize,
    b: usize,
    /// `centre_a − centre_b` (mm).
    w: Vector3<f64>,
    /// [`apart_bound`] of twice the residual limit for this baseline.
    bound: ApartBound,
}

/// The closest approach of two rays: (distance, midpoint), or `None` if they are parallel
/// or meet behind either camera. `w` is `a.origin − b.origin` (one per camera pair).
fn closest_approach(a: &Ray, b: &Ray, w: &Vector3<f64>) -> Option<(f64, Point3<f64>)> {
    let (ab, ad, bd) = (a.dir.dot(&b.dir), a.dir.dot(w), b.dir.dot(w));
    let den = 1.0 - ab * ab;
    if den < 1e-12 {
        return None;
    }
    let s = (ab * bd - ad) / den;
    let t = (bd - ab * ad) / den;
    if s <= 0.0 || t <= 0.0 {
        return None;
    }
    let pa = a.origin + a.dir * s;
    let pb = b.origin + b.dir * t;
    Some((
        (pa - pb).norm(),
        Point3::from((pa.coords + pb.coords) * 0.5),
    ))
}

/// Smallest 1 − (da·db)² (plus 10⁻¹²) of two rays that [`lines_surely_apart`] tests;
/// nearer to parallel, pairs are never skipped.
const MIN_CROSS2: f64 = 1e-4;

/// The bounds [`lines_surely_apart`] tests a camera pair's ray pairs against.
#[derive(Debug, Clone, Copy)]
struct ApartBound {
    /// `(limit + margin)²`: the margin 10⁻¹²·(|w| + 1)/MIN_CROSS2² + 10⁻⁹ mm is over a
    /// thousand times the rounding of either distance for every pair the test takes
    /// (1 − (da·db)² ≥ MIN_CROSS2; the rounding grows as 1/(1 − (da·db)²)²), and at most
    /// ~0.15 mm at the rig's 1.5 m baselines, so the test still skips nearly every pair
    /// farther than `limit`.
    near: f64,
    /// `max(near·(1 + 10⁻¹²), 2·MIN_CROSS2·|w|²)`: a pair whose |e·db|² exceeds it is apart
    /// by the full test without 1 − (da·db)² being computed (see [`lines_surely_apart`]).
    far: f64,
}

/// [`ApartBound`] for a camera pair whose baseline is `w_norm` long.
fn apart_bound(limit: f64, w_norm: f64) -> ApartBound {
    let lim = limit + 1e-12 * (w_norm + 1.0) / (MIN_CROSS2 * MIN_CROSS2) + 1e-9;
    let near = lim * lim;
    ApartBound {
        near,
        far: (near * (1.0 + 1e-12)).max(2.0 * MIN_CROSS2 * w_norm * w_norm),
    }
}

/// True when the lines of two rays (unit directions; `e` = w × a.dir with w the baseline
/// a.origin − b.origin) are certainly farther apart than the limit `bound` was made for
/// ([`apart_bound`]): a test without division or square root,
/// |e·db|² > (limit + margin)²·|da × db|², that passes only pairs whose
/// [`closest_approach`] distance exceeds the limit too (or that it refuses), so skipping
/// them changes nothing. |da × db|² is bounded above by 1 − (da·db)² + 10⁻¹²; nearly
/// parallel pairs (below [`MIN_CROSS2`]) are never skipped.
///
/// Most pairs are decided by |e·db|² alone, the same decision as the full test's: when it
/// exceeds `bound.far`, (1) it exceeds `near`·(1 − (da·db)² + 10⁻¹²) as computed, which is
/// at most `near`·(1 + 10⁻¹²) (a rounded 1 − x² with x² ≥ 0 is at most 1, and rounding is
/// monotone); (2) the pair is not nearly parallel: e·db is w·(da × db) to within ~10⁻¹⁵·|w|,
/// so |da × db|² ≥ |e·db|²/|w|² − 10⁻¹⁵ > 2·MIN_CROSS2 − 10⁻¹⁵, and 1 − (da·db)² is |da × db|²
/// to a few 10⁻¹⁶ (unit vectors to 2 ulp); (3) it is not NaN, so neither direction is.
fn lines_surely_apart(e: &Vector3<f64>, a: &Ray, b: &Ray, bound: &ApartBound) -> bool {
    let num = e.dot(&b.dir);
    let num2 = num * num;
    if num2 > bound.far {
        return true;
    }
    let ab = a.dir.dot(&b.dir);
    let cross2 = 1.0 - ab * ab + 1e-12;
    if cross2.is_nan() || cross2 < MIN_CROSS2 {
        return false;
    }
    num2 > bound.near * cross2
}

/// Leaves the pair of rays of cameras a and b (a < b; one ray each, ray 0) [`PENDING`]
/// among the candidates, or skips it, when the two are rays of a three-ray candidate found
/// before whose other cameras have no ray but its third; true when it did. With at most
/// one ray in each camera (the caller's test), the pair's set is then that triple again (a
/// copy, never kept), the pair alone (its point beyond the limit from the third ray) or
/// nothing. The pair alone matters only at the two-ray level and only while both its blobs
/// are free, that is when the triple was not taken; so it is tested in its place among the
/// candidates only then ([`Reconstructor::resolve_pending`]), which gives the candidates,
/// their order and so the points of testing it now (with `min_rays` above 2 the pair alone
/// is never a set, and the pair is skipped). §7's single-marker frames test one camera
/// pair of three. Tested once a camera pair, not a ray pair: in the ray-pair loop the test
/// cost dense frames ~0.4 k instructions a frame (callgrind, `tracker_frames frame`).
fn defer_refind(
    candidates: &mut Vec<Candidate>,
    rays: &[Vec<Ray>],
    min_rays: usize,
    a: usize,
    b: usize,
) -> bool {
    let refind = candidates.iter().any(|x| {
        x.rays == 3
            && x.blob[a] == 0
            && x.blob[b] == 0
            && x.blob
                .iter()
                .zip(rays)
                .enumerate()
                .all(|(c, (&k, r))| c == a || c == b || k != NONE || r.is_empty())
    });
    if refind && min_rays <= 2 {
        let mut blob = [NONE; MAX_CAMERAS];
        blob[a] = 0;
        blob[b] = 0;
        candidates.push(Candidate {
            blob,
            rays: PENDING,
            residual_mm: f64::NAN,
            linear: Point3::origin(),
        });
    }
    refind
}

/// Distance of a point from a ray (infinite if the point is behind its camera).
fn ray_distance(ray: &Ray, p: &Point3<f64>) -> f64 {
    let v = p - ray.origin;
    let along = v.dot(&ray.dir);
    if along <= 0.0 {
        return f64::INFINITY;
    }
    (v - ray.dir * along).norm()
}

/// The point minimising the sum of squared distances to rays given as (origin, unit
/// direction): Σ(I − dᵢdᵢᵀ)·p = Σ(I − dᵢdᵢᵀ)·oᵢ (Hartley & Zisserman §12.2's linear
/// triangulation, on rays). `None` when the rays do not fix a point (fewer than two, or
/// all parallel). Reconstruction and wand calibration both triangulate with it.
///
/// The normal matrix is symmetric to the last bit (dᵢdₖ = dₖdᵢ), so only its upper
/// triangle is summed and [`solve_symmetric3`] solves it: the same bits as nalgebra's
/// `(I − d·dᵀ)` sums and `try_inverse() * rhs`.
pub fn triangulate_rays(
    rays: impl IntoIterator<Item = (Point3<f64>, Vector3<f64>)>,
) -> Option<Point3<f64>> {
    let (mut a, mut rhs) = ([0.0; 6], Vector3::zeros());
    for (origin, d) in rays {
        let m = [
            1.0 - d.x * d.x,
            0.0 - d.x * d.y,
            0.0 - d.x * d.z,
            1.0 - d.y * d.y,
            0.0 - d.y * d.z,
            1.0 - d.z * d.z,
        ];
        for (s, v) in a.iter_mut().zip(m) {
            *s += v;
        }
        let o = origin.coords;
        rhs += Vector3::new(
            m[0] * o.x + m[1] * o.y + m[2] * o.z,
            m[1] * o.x + m[3] * o.y + m[4] * o.z,
            m[2] * o.x + m[4] * o.y + m[5] * o.z,
        );
    }
    solve_symmetric3(&a, &rhs).map(Point3::from)
}

/// A⁻¹·b for the symmetric 3×3 matrix A given by its upper triangle
/// (a₀₀, a₀₁, a₀₂, a₁₁, a₁₂, a₂₂): nalgebra's `try_inverse` (cofactors over the
/// determinant, `None` when it is 0) and product, computed on the six distinct entries of
/// the inverse. For a symmetric A each entry below the diagonal is its mirror's numerator
/// (x − y against −(y − x), equal in IEEE arithmetic) over the same determinant, so the
/// result has the same bits (up to the sign of a zero entry, which an added non-zero
/// product erases).
fn solve_symmetric3(a: &[f64; 6], b: &Vector3<f64>) -> Option<Vector3<f64>> {
    let [a00, a01, a02, a11, a12, a22] = *a;
    let minor0 = a11 * a22 - a12 * a12;
    let minor1 = a01 * a22 - a02 * a12;
    let minor2 = a01 * a12 - a02 * a11;
    let det = a00 * minor0 - a01 * minor1 + a02 * minor2;
    if det == 0.0 {
        return None;
    }
    let i00 = minor0 / det;
    let i01 = (a02 * a12 - a22 * a01) / det;
    let i02 = (a01 * a12 - a11 * a02) / det;
    let i11 = (a00 * a22 - a02 * a02) / det;
    let i12 = (a02 * a01 - a12 * a00) / det;
    let i22 = (a00 * a11 - a01 * a01) / det;
    Some(Vector3::new(
        i00 * b.x + i01 * b.y + i02 * b.z,
        i01 * b.x + i11 * b.y + i12 * b.z,
        i02 * b.x + i12 * b.y + i22 * b.z,
    ))
}

/// The nearest of `rays` (one camera's, all from the camera centre; `v` is the point
/// minus that centre) to the point if it is within `limit`: (index, distance), the first
/// of equally near ones, as [`ray_distance`] and `min_by` pick it; `None` when no ray is
/// within `limit`. Compares squared distances and takes a square root only when two are
/// within rounding of each other (where the square roots might tie) and for the winner:
/// the same choice and the same distance.
///
/// A ray whose distance is surely beyond `limit` is skipped before its distance is
/// computed: by Pythagoras its squared distance is |v|² − (v·d)², which the skip test
/// takes with a margin of 10⁻⁹·(|v|² + limit²), over 10⁵ times the rounding of either
/// form (a few ulp of |v|², d a unit vector to 2 ulp). A skipped ray is farther than
/// `limit`, so when the nearest ray is within `limit` it is not skipped and no ray before
/// it is nearer or as near: the same ray as a scan of every ray.
fn nearest_ray(rays: &[Ray], v: &Vector3<f64>, limit: f64) -> Option<(usize, f64)> {
    let vv = v.norm_squared();
    let skip_above = limit * limit + 1e-9 * (vv + limit * limit);
    let mut best: Option<(usize, f64)> = None;
    for (k, r) in rays.iter().enumerate() {
        let along = v.dot(&r.dir);
        if along <= 0.0 || vv - along * along > skip_above {
            continue;
        }
        let q = (v - r.dir * along).norm_squared();
        let take = match best {
            None => true,
            Some((_, qb)) => {
                if qb > 1e-200 && q < qb * (1.0 - 1e-14) {
                    true
                } else if qb > 1e-200 && q > qb * (1.0 + 1e-14) {
                    false
                } else {
                    q.sqrt().total_cmp(&qb.sqrt()).is_lt()
                }
            }
        };
        if take {
            best = Some((k, q));
        }
    }
    best.map(|(k, q)| (k, q.sqrt()))
        .filter(|&(_, d)| d <= limit)
}

impl Reconstructor {
    /// A reconstructor for this (calibrated) rig.
    pub fn new(rig: &Rig, params: ReconstructionParams) -> Result<Self, TrackingError> {
        check_positive("max_residual_mm", params.max_residual_mm, true)?;
        if params.min_rays < 2 {
            return Err(TrackingError::InvalidParameter {
                name: "min_rays",
                reason: "a point needs at least two rays".into(),
            });
        }
        let n = rig.cameras.len();
        if !(2..=MAX_CAMERAS).contains(&n) {
            return Err(TrackingError::InvalidParameter {
                name: "cameras",
                reason: format!("{n} cameras; 2 to {MAX_CAMERAS} are supported"),
            });
        }
        for cam in &rig.cameras {
            cam.intrinsics.validate()?;
        }
        let views = rig.views();
        let pairs = (0..n)
            .flat_map(|a| (a + 1..n).map(move |b| (a, b)))
            .map(|(a, b)| {
                let w = views[a].centre - views[b].centre;
                CameraPair {
                    a,
                    b,
                    w,
                    bound: apart_bound(2.0 * params.max_residual_mm, w.norm()),
                }
            })
            .collect();
        Ok(Self {
            views,
            pairs,
            params,
            rays: vec![Vec::new(); n],
            used: vec![Vec::new(); n],
            candidates: Vec::new(),
            order: Vec::new(),
        })
    }

    /// The settings in use.
    pub fn params(&self) -> &ReconstructionParams {
        &self.params
    }

    /// Reconstructs the markers seen in `blobs` (one list per camera, in rig order) into
    /// `out` (cleared first). Cameras missing from `blobs` count as seeing nothing.
    pub fn reconstruct(&mut self, blobs: &[Vec<Blob>], out: &mut Vec<Marker3>) {
        out.clear();
        self.candidates.clear();
        let n = self.views.len();
        for (c, view) in self.views.iter().enumerate() {
            let rays = &mut self.rays[c];
            rays.clear();
            for b in blobs.get(c).map_or(&[][..], Vec::as_slice) {
                let n = view.normalized_of(b.centroid);
                let dir = (view.r_fc * Vector3::new(n.x, n.y, 1.0)).normalize();
                rays.push(Ray {
                    origin: view.centre,
                    dir,
                    n,
                });
            }
            self.used[c].clear();
            self.used[c].resize(rays.len(), false);
        }
        let tol = self.params.max_residual_mm;
        // At most one ray a camera (§7's single-marker frames): a pair of rays of a triple
        // found before can only find it again or no third ray ([`defer_refind`]).
        let single = self.rays.iter().all(|r| r.len() <= 1);
        let limit = 2.0 * tol;
        for pair in &self.pairs {
            let (a, b) = (pair.a, pair.b);
            if single
                && !self.rays[a].is_empty()
                && !self.rays[b].is_empty()
                && defer_refind(&mut self.candidates, &self.rays, self.params.min_rays, a, b)
            {
                continue;
            }
            for (i, ra) in self.rays[a].iter().enumerate() {
                // The epipolar plane of ray i: ray j's line passes at distance
                // |(w × da)·db| / |da × db| from ray i's line.
                let e = pair.w.cross(&ra.dir);
                for (j, rb) in self.rays[b].iter().enumerate() {
                    if lines_surely_apart(&e, ra, rb, &pair.bound) {
                        continue;
                    }
                    let Some((blob, rays)) = self.pair_set((a, i, ra), (b, j, rb), &pair.w, limit)
                    else {
                        continue;
                    };
                    // A set found again from another pair: the same rays give the same
                    // point and residual, and the unique-blob rule would reject the copy,
                    // so it is kept once. Only a pair of its cameras visited before (a, b)
                    // can have found it: none when a and b are its two lowest cameras.
                    let seen_before = (0..b).any(|c| c != a && blob[c] != NONE);
                    if !seen_before
                        || !self
                            .candidates
                            .iter()
                            .any(|x| x.blob[a] == blob[a] && x.blob == blob)
                    {
                        self.candidates.push(Candidate {
                            blob,
                            rays,
                            residual_mm: f64::NAN,
                            linear: Point3::origin(),
                        });
                    }
                }
            }
        }
        // Best-supported first, then smallest residual (ties keep the order found), each
        // blob given to one point only. Ray count by ray count: a set with a blob already
        // given to a better-supported point can never be taken, so only the others are
        // triangulated, then sorted by residual (a stable sort of indices) and taken in
        // order; the same points as sorting every set by (rays, residual) at once.
        let mut order = std::mem::take(&mut self.order);
        let mut candidates = std::mem::take(&mut self.candidates);
        for level in (self.params.min_rays..=n).rev() {
            order.clear();
            if level == 2 && single {
                // Before this level's first pass, with the blobs taken as that pass sees
                // them.
                for cand in candidates.iter_mut().filter(|c| c.rays == PENDING) {
                    if self.free(&cand.blob) {
                        cand.rays = self.resolve_pending(&cand.blob);
                    }
                }
            }
            for (i, cand) in candidates.iter_mut().enumerate() {
                if cand.rays != level || !self.free(&cand.blob) {
                    continue;
                }
                let p = self.triangulate_linear(&cand.blob);
                let residual_mm = self.mean_ray_distance(&cand.blob, &p);
                if residual_mm <= tol {
                    cand.residual_mm = residual_mm;
                    cand.linear = p;
                    order.push(i as u32);
                }
            }
            order.sort_by(|&i, &j| {
                candidates[i as usize]
                    .residual_mm
                    .total_cmp(&candidates[j as usize].residual_mm)
            });
            for cand in order.iter().map(|&i| &candidates[i as usize]) {
                if !self.free(&cand.blob) {
                    continue;
                }
                self.mark_used(&cand.blob);
                let position = self.refine(&cand.blob, cand.linear);
                let residual_mm = self.mean_ray_distance(&cand.blob, &position);
                if residual_mm <= tol {
                    out.push(Marker3 {
                        position,
                        residual_mm,
                        rays: cand.rays,
                    });
                }
            }
        }
        self.candidates = candidates;
        self.order = order;
    }

    /// The set a pair of rays not [`lines_surely_apart`] starts (ray i of camera a, ray j
    /// of camera b, `w` the baseline, `limit` twice the residual limit): its blobs and ray
    /// count, `None` when the rays pass farther apart than `limit` (or meet behind a
    /// camera) or the set has fewer rays than required. Inlined into the pair loop (its
    /// arguments as the loop holds them: taken from a [`CameraPair`] it cost that loop
    /// ~0.2 k instructions a dense frame).
    #[inline(always)]
    fn pair_set(
        &self,
        (a, i, ra): (usize, usize, &Ray),
        (b, j, rb): (usize, usize, &Ray),
        w: &Vector3<f64>,
        limit: f64,
    ) -> Option<([u16; MAX_CAMERAS], usize)> {
        let (d, mid) = closest_approach(ra, rb, w)?;
        if d > limit {
            return None;
        }
        let mut blob = [NONE; MAX_CAMERAS];
        blob[a] = i as u16;
        blob[b] = j as u16;
        let rays = self.extend(&mut blob, a, b, &mid)?;
        Some((blob, rays))
    }

    /// The pair test of a [`PENDING`] re-find (its two blobs the only ones set): 2 when the
    /// pair alone is a set, [`DROPPED`] when it finds its triple again or no point.
    fn resolve_pending(&self, blob: &[u16; MAX_CAMERAS]) -> usize {
        let mut set = blob
            .iter()
            .enumerate()
            .filter(|&(_, &k)| k != NONE)
            .map(|(c, &k)| (c, usize::from(k)));
        let (Some((a, i)), Some((b, j))) = (set.next(), set.next()) else {
            return DROPPED;
        };
        let Some(pair) = self.pairs.iter().find(|p| p.a == a && p.b == b) else {
            return DROPPED;
        };
        let (Some(ra), Some(rb)) = (self.rays[a].get(i), self.rays[b].get(j)) else {
            return DROPPED;
        };
        if lines_surely_apart(&pair.w.cross(&ra.dir), ra, rb, &pair.bound) {
            return DROPPED;
        }
        let limit = 2.0 * self.params.max_residual_mm;
        match self.pair_set((a, i, ra), (b, j, rb), &pair.w, limit) {
            Some((_, 2)) => 2,
            _ => DROPPED,
        }
    }

    /// Gives the set's blobs to a point.
    fn mark_used(&mut self, blob: &[u16; MAX_CAMERAS]) {
        for (used, &k) in self.used.iter_mut().zip(blob) {
            if k != NONE {
                used[usize::from(k)] = true;
            }
        }
    }

    /// True when no blob of the set has been given to a point yet.
    fn free(&self, blob: &[u16; MAX_CAMERAS]) -> bool {
        self.used
            .iter()
            .zip(blob)
            .all(|(used, &k)| k == NONE || !used[usize::from(k)])
    }

    /// Adds to a pair (cameras a, b) the nearest ray of every other camera within the
    /// tolerance; `None` if the set has fewer rays than required. A set found again from
    /// another pair is a duplicate that the unique-blob rule rejects later. Inlined: called
    /// from [`Reconstructor::pair_set`]'s two places, out of line it cost the pair loop
    /// ~1.4 k instructions a dense frame (callgrind, `tracker_frames frame`).
    #[inline(always)]
    fn extend(
        &self,
        blob: &mut [u16; MAX_CAMERAS],
        a: usize,
        b: usize,
        p: &Point3<f64>,
    ) -> Option<usize> {
        let mut count = 2;
        for c in (0..self.views.len()).filter(|&c| c != a && c != b) {
            let v = p - self.views[c].centre;
            if let Some((k, _)) = nearest_ray(&self.rays[c], &v, self.params.max_residual_mm) {
                blob[c] = k as u16;
                count += 1;
            }
        }
        (count >= self.params.min_rays).then_some(count)
    }

    fn rays_of<'a>(
        &'a self,
        blob: &'a [u16; MAX_CAMERAS],
    ) -> impl Iterator<Item = (usize, &'a Ray)> + 'a {
        self.rays
            .iter()
            .zip(blob)
            .enumerate()
            .filter(|&(_, (_, &k))| k != NONE)
            .filter_map(|(c, (rays, &k))| rays.get(usize::from(k)).map(|r| (c, r)))
    }

    /// The point minimising the sum of squared distances to the rays (linear least squares).
    /// The origin when the rays fix no point (its residual then rejects it).
    fn triangulate_linear(&self, blob: &[u16; MAX_CAMERAS]) -> Point3<f64> {
        triangulate_rays(self.rays_of(blob).map(|(_, r)| (r.origin, r.dir)))
            .unwrap_or(Point3::origin())
    }

    /// Gauss–Newton on the squared reprojection error in undistorted normalised coordinates.
    ///
    /// Each ray's Jacobian is J = D·R with D = [[1/z, 0, −x/z²], [0, 1/z, −y/z²]] (q = (x, y, z)
    /// the point in the camera, R = `r_cf`): its rows are computed without D's two zeros
    /// (a product 0·r adds ±0, which changes no non-zero sum), and JᵀJ, symmetric to the
    /// last bit, on its upper triangle for [`solve_symmetric3`]: the same bits as nalgebra's
    /// `D * R`, `Jᵀ * J`, `try_inverse` and product.
    fn refine(&self, blob: &[u16; MAX_CAMERAS], mut p: Point3<f64>) -> Point3<f64> {
        for _ in 0..self.params.refine_iterations {
            let (mut jtj, mut jtr) = ([0.0; 6], Vector3::zeros());
            for (c, r) in self.rays_of(blob) {
                let view = &self.views[c];
                let q = view.to_camera(&p);
                if q.z <= 1e-9 {
                    return p;
                }
                let iz = 1.0 / q.z;
                let (e0, e1) = (q.x * iz - r.n.x, q.y * iz - r.n.y);
                let (dx, dy) = (-q.x * iz * iz, -q.y * iz * iz);
                let m = &view.r_cf;
                let j0 = [
                    iz * m[(0, 0)] + dx * m[(2, 0)],
                    iz * m[(0, 1)] + dx * m[(2, 1)],
                    iz * m[(0, 2)] + dx * m[(2, 2)],
                ];
                let j1 = [
                    iz * m[(1, 0)] + dy * m[(2, 0)],
                    iz * m[(1, 1)] + dy * m[(2, 1)],
                    iz * m[(1, 2)] + dy * m[(2, 2)],
                ];
                let upper = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)];
                for (s, (i, k)) in jtj.iter_mut().zip(upper) {
                    *s += j0[i] * j0[k] + j1[i] * j1[k];
                }
                jtr += Vector3::new(
                    j0[0] * e0 + j1[0] * e1,
                    j0[1] * e0 + j1[1] * e1,
                    j0[2] * e0 + j1[2] * e1,
                );
            }
            let Some(step) = solve_symmetric3(&jtj, &jtr) else {
                return p;
            };
            p -= step;
            if step.norm_squared() < REFINE_STEP_MM * REFINE_STEP_MM {
                break;
            }
        }
        p
    }

    fn mean_ray_distance(&self, blob: &[u16; MAX_CAMERAS], p: &Point3<f64>) -> f64 {
        let (sum, n) = self.rays_of(blob).fold((0.0, 0usize), |(s, n), (_, r)| {
            (s + ray_distance(r, p), n + 1)
        });
        sum / n.max(1) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point2;
    use navtwin_core::Pose;
    use navtwin_core::seeded::SeededRng;
    use rand::{RngExt, SeedableRng};

    /// The nearest-ray scan before rays beyond the limit were skipped (every ray's
    /// distance computed), as the reference.
    fn nearest_ray_every_ray(rays: &[Ray], v: &Vector3<f64>) -> Option<(usize, f64)> {
        let mut best: Option<(usize, f64)> = None;
        for (k, r) in rays.iter().enumerate() {
            let along = v.dot(&r.dir);
            let q = if along <= 0.0 {
                f64::INFINITY
            } else {
                (v - r.dir * along).norm_squared()
            };
            let take = match best {
                None => true,
                Some((_, qb)) => {
                    if qb > 1e-200 && q < qb * (1.0 - 1e-14) {
                        true
                    } else if qb > 1e-200 && q > qb * (1.0 + 1e-14) {
                        false
                    } else {
                        q.sqrt().total_cmp(&qb.sqrt()).is_lt()
                    }
                }
            };
            if take {
                best = Some((k, q));
            }
        }
        best.map(|(k, q)| (k, q.sqrt()))
    }

    /// A ray from the origin whose line passes `d` mm from `p`, on a random side.
    fn ray_past(p: &Vector3<f64>, d: f64, rng: &mut SeededRng) -> Ray {
        let side =
            Vector3::new(rng.random::<f64>(), rng.random(), rng.random()) - Vector3::repeat(0.5);
        let off = side - p * (side.dot(p) / p.norm_squared());
        // Through p + off·s with off ⊥ p: the line passes |p|·s/√(|p|² + s²) = d from p.
        let s = d * p.norm() / (p.norm_squared() - d * d).sqrt();
        let dir = (p + off.normalize() * s).normalize();
        Ray {
            origin: Point3::origin(),
            dir,
            n: Vector2::zeros(),
        }
    }

    #[test]
    fn skipping_far_rays_picks_the_nearest_ray_of_the_full_scan() {
        let mut rng = SeededRng::seed_from_u64(5);
        let limit = 5.0;
        let (mut within, mut beyond) = (0, 0);
        for trial in 0..20_000 {
            let v = Vector3::new(
                rng.random::<f64>() * 1000.0 - 500.0,
                rng.random::<f64>() * 1000.0 - 500.0,
                300.0 + rng.random::<f64>() * 3700.0,
            );
            // Rays at the limit to within rounding, near it, far from it, behind the
            // camera, and exact copies (ties).
            let mut rays: Vec<Ray> = (0..1 + trial % 9)
                .map(|i| {
                    let d = match (trial + i) % 5 {
                        0 => limit * (1.0 + (rng.random::<f64>() - 0.5) * 1e-12),
                        1 => limit * (0.5 + rng.random::<f64>()),
                        2 => rng.random::<f64>() * 40.0,
                        _ => rng.random::<f64>() * limit,
                    };
                    ray_past(&v, d, &mut rng)
                })
                .collect();
            if trial % 7 == 0 {
                rays.push(rays[0]);
            }
            if trial % 11 == 0 {
                rays[0].dir = -rays[0].dir;
            }
            let want = nearest_ray_every_ray(&rays, &v).filter(|&(_, d)| d <= limit);
            let got = nearest_ray(&rays, &v, limit);
            assert_eq!(
                got.map(|(k, d)| (k, d.to_bits())),
                want.map(|(k, d)| (k, d.to_bits())),
                "trial {trial}"
            );
            if got.is_some() {
                within += 1;
            } else {
                beyond += 1;
            }
        }
        // Both outcomes were exercised.
        assert!(within > 1000 && beyond > 1000, "{within} {beyond}");
    }

    /// [`lines_surely_apart`] before the |e·db|² pre-test (its oracle).
    fn lines_surely_apart_full(e: &Vector3<f64>, a: &Ray, b: &Ray, bound: f64) -> bool {
        let ab = a.dir.dot(&b.dir);
        let cross2 = 1.0 - ab * ab + 1e-12;
        if cross2.is_nan() || cross2 < MIN_CROSS2 {
            return false;
        }
        let num = e.dot(&b.dir);
        num * num > bound * cross2
    }

    #[test]
    fn the_pre_tested_pair_test_decides_as_the_full_one() {
        // Pairs far apart, near the limit, and nearly parallel ones (0.05°–1°, where
        // |e·db| reaches 15–26 mm over the 1.5 m baseline, beyond the limit, and the
        // full test refuses to skip below MIN_CROSS2): the same decision for each.
        let mut rng = SeededRng::seed_from_u64(9);
        let (a_origin, b_origin) = (
            Point3::new(-800.0, 100.0, 0.0),
            Point3::new(700.0, -50.0, 30.0),
        );
        let w = a_origin - b_origin;
        let limit = 10.0;
        let bound = apart_bound(limit, w.norm());
        let mut unit =
            || Vector3::new(rng.random::<f64>(), rng.random(), rng.random()) - Vector3::repeat(0.5);
        let (mut parallel_far, mut skipped, mut kept) = (0, 0, 0);
        for trial in 0..200_000 {
            let p = Point3::from(unit() * 600.0 + Vector3::new(0.0, 0.0, 1500.0));
            let ray = |o: Point3<f64>, dir: Vector3<f64>| Ray {
                origin: o,
                dir,
                n: Vector2::zeros(),
            };
            let ra = ray(a_origin, (p - a_origin).normalize());
            let db = match trial % 4 {
                0 => (p + unit() * 4.0 * limit - b_origin).normalize(),
                1 => (p + unit() * 400.0 - b_origin).normalize(),
                _ => {
                    let angle = (0.05 + 0.95 * (trial % 1000) as f64 / 1000.0).to_radians();
                    let axis = unit().cross(&ra.dir).normalize();
                    nalgebra::Rotation3::new(axis * angle) * ra.dir
                }
            };
            let rb = ray(b_origin, db);
            let e = w.cross(&ra.dir);
            let want = lines_surely_apart_full(&e, &ra, &rb, bound.near);
            assert_eq!(
                lines_surely_apart(&e, &ra, &rb, &bound),
                want,
                "trial {trial}"
            );
            let cross2 = 1.0 - ra.dir.dot(&rb.dir).powi(2) + 1e-12;
            if cross2 < MIN_CROSS2 && e.dot(&rb.dir).powi(2) > bound.near {
                parallel_far += 1;
            }
            (skipped, kept) = if want {
                (skipped + 1, kept)
            } else {
                (skipped, kept + 1)
            };
        }
        assert!(
            parallel_far > 1000 && skipped > 50_000 && kept > 50_000,
            "{parallel_far} {skipped} {kept}"
        );
    }

    #[test]
    fn a_pair_surely_apart_is_one_closest_approach_refuses_or_finds_apart() {
        let mut rng = SeededRng::seed_from_u64(6);
        let limit = 10.0;
        let (a_origin, b_origin) = (
            Point3::new(-800.0, 100.0, 0.0),
            Point3::new(700.0, -50.0, 30.0),
        );
        let w = a_origin - b_origin;
        let bound = apart_bound(limit, w.norm());
        let (mut skipped, mut near) = (0, 0);
        for trial in 0..100_000 {
            let p = Point3::new(
                rng.random::<f64>() * 600.0 - 300.0,
                rng.random::<f64>() * 600.0 - 300.0,
                1200.0 + rng.random::<f64>() * 600.0,
            );
            let ray = |o: Point3<f64>, q: Point3<f64>| Ray {
                origin: o,
                dir: (q - o).normalize(),
                n: Vector2::zeros(),
            };
            let ra = ray(a_origin, p);
            // Every other pair misses by a random offset, the others by the limit ± 0.1 %
            // along the lines' common normal (their distance is then that to ~10⁻⁵).
            let miss = if trial % 2 == 0 {
                Vector3::new(rng.random::<f64>(), rng.random(), rng.random()) * 2.0 * limit
            } else {
                let normal = ra.dir.cross(&(p - b_origin)).normalize();
                normal * limit * (1.0 + (rng.random::<f64>() - 0.5) * 2e-3)
            };
            let rb = ray(b_origin, p + miss);
            let found = closest_approach(&ra, &rb, &w);
            if found.is_some_and(|(d, _)| (d - limit).abs() < 2e-3 * limit) {
                near += 1;
            }
            if lines_surely_apart(&w.cross(&ra.dir), &ra, &rb, &bound) {
                skipped += 1;
                assert!(found.is_none_or(|(d, _)| d > limit), "trial {trial}");
            }
        }
        assert!(skipped > 10_000 && near > 40_000, "{skipped} {near}");
    }
    /// The linear triangulation as nalgebra computed it before the symmetric solve (the
    /// reference).
    fn triangulate_rays_nalgebra(rays: &[(Point3<f64>, Vector3<f64>)]) -> Option<Point3<f64>> {
        let (mut a, mut rhs) = (nalgebra::Matrix3::zeros(), Vector3::zeros());
        for (origin, dir) in rays {
            let m = nalgebra::Matrix3::identity() - dir * dir.transpose();
            a += m;
            rhs += m * origin.coords;
        }
        a.try_inverse().map(|inv| Point3::from(inv * rhs))
    }

    /// The refinement as nalgebra computed it before the symmetric solve (the reference).
    fn refine_nalgebra(
        views: &[CameraView],
        rays: &[(usize, Ray)],
        iterations: usize,
        mut p: Point3<f64>,
    ) -> Point3<f64> {
        for _ in 0..iterations {
            let (mut jtj, mut jtr) = (nalgebra::Matrix3::zeros(), Vector3::zeros());
            for (c, r) in rays {
                let view = &views[*c];
                let q = view.to_camera(&p);
                if q.z <= 1e-9 {
                    return p;
                }
                let iz = 1.0 / q.z;
                let e = Vector2::new(q.x * iz, q.y * iz) - r.n;
                let dq = nalgebra::Matrix2x3::new(iz, 0.0, -q.x * iz * iz, 0.0, iz, -q.y * iz * iz);
                let j = dq * view.r_cf;
                jtj += j.transpose() * j;
                jtr += j.transpose() * e;
            }
            let Some(inv) = jtj.try_inverse() else {
                return p;
            };
            let step = inv * jtr;
            p -= step;
            if step.norm_squared() < REFINE_STEP_MM * REFINE_STEP_MM {
                break;
            }
        }
        p
    }

    fn bits(p: &Point3<f64>) -> [u64; 3] {
        [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()]
    }

    #[test]
    fn the_symmetric_triangulation_is_nalgebras_to_the_last_bit() {
        let mut rng = SeededRng::seed_from_u64(7);
        let unit = |rng: &mut SeededRng| {
            Vector3::new(rng.random::<f64>(), rng.random(), rng.random()) - Vector3::repeat(0.5)
        };
        let (mut found, mut none) = (0, 0);
        for trial in 0..50_000 {
            let target = unit(&mut rng) * 600.0;
            let rays: Vec<_> = (0..2 + trial % 4)
                .map(|_| {
                    let origin = Point3::from(unit(&mut rng) * 4000.0);
                    let miss = unit(&mut rng) * [0.0, 0.01, 3.0, 40.0][trial % 4];
                    let mut dir = (target + miss - origin.coords).normalize();
                    // Parallel and axis-aligned rays: singular or with exact zeros.
                    if trial % 13 == 0 {
                        dir = Vector3::new(0.0, 0.0, 1.0);
                    }
                    if trial % 17 == 0 {
                        dir.x = 0.0;
                        dir = dir.normalize();
                    }
                    (origin, dir)
                })
                .collect();
            let want = triangulate_rays_nalgebra(&rays);
            let got = triangulate_rays(rays.iter().copied());
            assert_eq!(
                got.map(|p| bits(&p)),
                want.map(|p| bits(&p)),
                "trial {trial}"
            );
            if want.is_some() {
                found += 1;
            } else {
                none += 1;
            }
        }
        // Both outcomes were exercised.
        assert!(found > 40_000 && none > 100, "{found} {none}");
    }

    #[test]
    fn the_free_test_and_the_marking_walk_the_cameras_as_indexing_did() {
        let rig = Rig::lab_default().unwrap();
        let mut rec = Reconstructor::new(&rig, ReconstructionParams::default()).unwrap();
        let n = rec.views.len();
        let mut rng = SeededRng::seed_from_u64(21);
        let (mut free, mut taken) = (0, 0);
        for trial in 0..20_000 {
            // 0 to 5 blobs a camera, some given to points already.
            for used in &mut rec.used {
                used.clear();
                used.extend((0..rng.random_range(0..6)).map(|_| rng.random::<f64>() < 0.2));
            }
            let mut blob = [NONE; MAX_CAMERAS];
            for (c, used) in rec.used.iter().enumerate() {
                if !used.is_empty() && rng.random::<f64>() < 0.8 {
                    blob[c] = rng.random_range(0..used.len()) as u16;
                }
            }
            // The indexing forms the loops replaced, as the reference.
            let want = (0..n).all(|c| blob[c] == NONE || !rec.used[c][blob[c] as usize]);
            assert_eq!(rec.free(&blob), want, "trial {trial}");
            (free, taken) = if want {
                (free + 1, taken)
            } else {
                (free, taken + 1)
            };
            let mut marked = rec.used.clone();
            for c in 0..n {
                if blob[c] != NONE {
                    marked[c][blob[c] as usize] = true;
                }
            }
            rec.mark_used(&blob);
            assert_eq!(rec.used, marked, "trial {trial}");
        }
        assert!(free > 5000 && taken > 5000, "{free} free, {taken} taken");
    }

    /// [`Reconstructor::reconstruct`] as it was before re-finds were left pending: every
    /// pair tested where it is met (the oracle).
    fn reconstruct_eagerly(rec: &mut Reconstructor, blobs: &[Vec<Blob>], out: &mut Vec<Marker3>) {
        out.clear();
        rec.candidates.clear();
        let n = rec.views.len();
        for (c, view) in rec.views.iter().enumerate() {
            let rays = &mut rec.rays[c];
            rays.clear();
            for b in blobs.get(c).map_or(&[][..], Vec::as_slice) {
                let n = view.normalized_of(b.centroid);
                let dir = (view.r_fc * Vector3::new(n.x, n.y, 1.0)).normalize();
                rays.push(Ray {
                    origin: view.centre,
                    dir,
                    n,
                });
            }
            rec.used[c].clear();
            rec.used[c].resize(rays.len(), false);
        }
        let tol = rec.params.max_residual_mm;
        for a in 0..n {
            for b in a + 1..n {
                let w = rec.views[a].centre - rec.views[b].centre;
                let bound = apart_bound(2.0 * tol, w.norm());
                for (i, ra) in rec.rays[a].iter().enumerate() {
                    let e = w.cross(&ra.dir);
                    for (j, rb) in rec.rays[b].iter().enumerate() {
                        if lines_surely_apart(&e, ra, rb, &bound) {
                            continue;
                        }
                        let Some((d, mid)) = closest_approach(ra, rb, &w) else {
                            continue;
                        };
                        if d > 2.0 * tol {
                            continue;
                        }
                        let mut blob = [NONE; MAX_CAMERAS];
                        blob[a] = i as u16;
                        blob[b] = j as u16;
                        if let Some(rays) = rec.extend(&mut blob, a, b, &mid) {
                            let seen_before = (0..b).any(|c| c != a && blob[c] != NONE);
                            if !seen_before
                                || !rec
                                    .candidates
                                    .iter()
                                    .any(|x| x.blob[a] == blob[a] && x.blob == blob)
                            {
                                rec.candidates.push(Candidate {
                                    blob,
                                    rays,
                                    residual_mm: f64::NAN,
                                    linear: Point3::origin(),
                                });
                            }
                        }
                    }
                }
            }
        }
        let mut order = std::mem::take(&mut rec.order);
        let mut candidates = std::mem::take(&mut rec.candidates);
        for level in (rec.params.min_rays..=n).rev() {
            order.clear();
            for (i, cand) in candidates.iter_mut().enumerate() {
                if cand.rays != level || !rec.free(&cand.blob) {
                    continue;
                }
                let p = rec.triangulate_linear(&cand.blob);
                let residual_mm = rec.mean_ray_distance(&cand.blob, &p);
                if residual_mm <= tol {
                    cand.residual_mm = residual_mm;
                    cand.linear = p;
                    order.push(i as u32);
                }
            }
            order.sort_by(|&i, &j| {
                candidates[i as usize]
                    .residual_mm
                    .total_cmp(&candidates[j as usize].residual_mm)
            });
            for cand in order.iter().map(|&i| &candidates[i as usize]) {
                if !rec.free(&cand.blob) {
                    continue;
                }
                rec.mark_used(&cand.blob);
                let position = rec.refine(&cand.blob, cand.linear);
                let residual_mm = rec.mean_ray_distance(&cand.blob, &position);
                if residual_mm <= tol {
                    out.push(Marker3 {
                        position,
                        residual_mm,
                        rays: cand.rays,
                    });
                }
            }
        }
        rec.candidates = candidates;
        rec.order = order;
    }

    #[test]
    fn pending_refinds_give_the_points_of_the_eager_pair_search() {
        // The lab's three cameras, and the same with a fourth beside camera 0.
        let three = Rig::lab_default().unwrap();
        let mut four = three.clone();
        let mut extra = three.cameras[0].clone();
        extra.pose = Pose::from_translation(Vector3::new(400.0, -150.0, 100.0)) * extra.pose;
        four.cameras.push(extra);
        let views = three.views();
        let axes = views
            .iter()
            .map(|v| (v.centre, v.r_fc * Vector3::new(0.0, 0.0, 1.0)));
        let middle = triangulate_rays(axes).unwrap();
        let mut rng = SeededRng::seed_from_u64(32);
        let (mut frames, mut single, mut deferred) = (0, 0, 0);
        for (r, rig) in [&three, &four].into_iter().enumerate() {
            for (tol, min_rays) in [(5.0, 2), (1.0, 2), (5.0, 3)] {
                let params = ReconstructionParams {
                    max_residual_mm: tol,
                    min_rays,
                    ..ReconstructionParams::default()
                };
                let mut rec = Reconstructor::new(rig, params).unwrap();
                let mut old = rec.clone();
                let views = rig.views();
                for trial in 0..4000 {
                    // One sphere, or two a few mm apart (seen as one blob by one camera:
                    // two triples share that ray, and the one not taken leaves its pair
                    // free), in view of each camera with a chance; centroids off by up to a
                    // few pixels (1 px is ~2 mm at 1.5 m), sometimes a stray blob.
                    let u = Vector3::new(rng.random(), rng.random(), rng.random());
                    let mut points = vec![middle + (u - Vector3::repeat(0.5)) * 500.0];
                    if trial % 3 == 0 {
                        let v = Vector3::new(rng.random(), rng.random(), rng.random());
                        points.push(points[0] + (v - Vector3::repeat(0.5)) * 12.0);
                    }
                    let merged = rng.random_range(0..views.len());
                    let sigma = [0.05, 0.5, 2.0, 6.0][trial % 4];
                    let blob = |centroid| Blob {
                        centroid,
                        radius_px: 3.0,
                        roundness: 1.0,
                    };
                    let mut blobs: Vec<Vec<Blob>> = Vec::new();
                    for (c, view) in views.iter().enumerate() {
                        let mut b = Vec::new();
                        for (k, p) in points.iter().enumerate() {
                            let seen = rng.random::<f64>() < 0.85 && !(k == 1 && c == merged);
                            if let Some(px) = view.project(p).filter(|_| seen) {
                                let off =
                                    Vector2::new(rng.random(), rng.random()) - Vector2::repeat(0.5);
                                b.push(blob(px + off * sigma));
                            }
                        }
                        if rng.random::<f64>() < 0.05 {
                            let (u, v): (f64, f64) = (rng.random(), rng.random());
                            b.push(blob(Point2::new(u * 640.0, v * 480.0)));
                        }
                        if trial % 7 == 0 {
                            b.reverse();
                        }
                        blobs.push(b);
                    }
                    let (mut got, mut want) = (Vec::new(), Vec::new());
                    rec.reconstruct(&blobs, &mut got);
                    reconstruct_eagerly(&mut old, &blobs, &mut want);
                    assert_eq!(
                        format!("{got:?}"),
                        format!("{want:?}"),
                        "rig {r}, tol {tol}, min_rays {min_rays}, trial {trial}"
                    );
                    frames += 1;
                    single += usize::from(blobs.iter().all(|b| b.len() == 1));
                    deferred += rec
                        .candidates
                        .iter()
                        .filter(|c| c.rays == PENDING || c.rays == DROPPED)
                        .count();
                }
            }
        }
        assert_eq!(frames, 24_000);
        assert!(
            single > 5000 && deferred > 5000,
            "{single} single, {deferred} deferred"
        );
    }

    #[test]
    fn a_pending_pair_tested_late_is_the_pair_test_of_the_search() {
        // Three cameras, one ray each, about a point: the pair test of cameras a and b and
        // the third ray's extension as the eager search runs them, against
        // `resolve_pending` on the pair left pending.
        let rig = Rig::lab_default().unwrap();
        let mut rec = Reconstructor::new(&rig, ReconstructionParams::default()).unwrap();
        let views = rig.views();
        let axes = views
            .iter()
            .map(|v| (v.centre, v.r_fc * Vector3::new(0.0, 0.0, 1.0)));
        let middle = triangulate_rays(axes).unwrap();
        let mut rng = SeededRng::seed_from_u64(33);
        let tol = rec.params.max_residual_mm;
        let mut outcomes = [0; 3];
        for trial in 0..30_000 {
            let u = Vector3::new(rng.random(), rng.random(), rng.random());
            let p = middle + (u - Vector3::repeat(0.5)) * 500.0;
            // Normalised coordinates off by up to ~6 mm at the point, some rays reversed.
            let noise = [1e-4, 3e-3, 8e-3][trial % 3];
            for (c, view) in views.iter().enumerate() {
                let q = view.to_camera(&p);
                let n = Vector2::new(q.x / q.z, q.y / q.z)
                    + (Vector2::new(rng.random(), rng.random()) - Vector2::repeat(0.5)) * noise;
                let sign = if trial % 97 == c { -1.0 } else { 1.0 };
                rec.rays[c].clear();
                rec.rays[c].push(Ray {
                    origin: view.centre,
                    dir: (view.r_fc * Vector3::new(n.x, n.y, 1.0)).normalize() * sign,
                    n,
                });
            }
            let (a, b) = [(0, 1), (0, 2), (1, 2)][trial % 3];
            let w = views[a].centre - views[b].centre;
            let (ra, rb) = (&rec.rays[a][0], &rec.rays[b][0]);
            let want =
                if lines_surely_apart(&w.cross(&ra.dir), ra, rb, &apart_bound(2.0 * tol, w.norm()))
                {
                    DROPPED
                } else {
                    match closest_approach(ra, rb, &w).filter(|&(d, _)| d <= 2.0 * tol) {
                        None => DROPPED,
                        Some((_, mid)) => {
                            let mut blob = [NONE; MAX_CAMERAS];
                            blob[a] = 0;
                            blob[b] = 0;
                            match rec.extend(&mut blob, a, b, &mid) {
                                Some(2) => 2,
                                _ => DROPPED,
                            }
                        }
                    }
                };
            let mut pending = [NONE; MAX_CAMERAS];
            pending[a] = 0;
            pending[b] = 0;
            let got = rec.resolve_pending(&pending);
            assert_eq!(got, want, "trial {trial}");
            let found_third = want == DROPPED
                && closest_approach(ra, rb, &w).is_some_and(|(d, _)| d <= 2.0 * tol);
            outcomes[usize::from(want == 2) + 2 * usize::from(found_third)] += 1;
        }
        // The pair alone, its triple again and no point, each many times.
        assert!(outcomes.iter().all(|&k| k > 500), "{outcomes:?}");
    }

    #[test]
    fn the_refinement_is_the_nalgebra_one_to_the_last_bit() {
        let rig = Rig::lab_default().unwrap();
        let mut rec = Reconstructor::new(&rig, ReconstructionParams::default()).unwrap();
        let views = rig.views();
        // Where the optical axes meet: the middle of the cameras' common view.
        let axes = views
            .iter()
            .map(|v| (v.centre, v.r_fc * Vector3::new(0.0, 0.0, 1.0)));
        let middle = triangulate_rays(axes).unwrap();
        let mut rng = SeededRng::seed_from_u64(8);
        let unit = |rng: &mut SeededRng| {
            Vector3::new(rng.random::<f64>(), rng.random(), rng.random()) - Vector3::repeat(0.5)
        };
        let (mut steps_cut, mut moved) = (0, 0);
        for trial in 0..20_000 {
            let p = middle + unit(&mut rng) * 600.0;
            let mut blob = [NONE; MAX_CAMERAS];
            let mut rays = Vec::new();
            for (c, view) in views.iter().enumerate() {
                rec.rays[c].clear();
                if trial % 3 == 0 && c == trial % views.len() {
                    continue;
                }
                let q = view.to_camera(&p);
                let noise = [1e-5, 1e-4, 1e-3][trial % 3];
                let n = Vector2::new(q.x / q.z, q.y / q.z)
                    + Vector2::new(rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5) * noise;
                let ray = Ray {
                    origin: view.centre,
                    dir: (view.r_fc * Vector3::new(n.x, n.y, 1.0)).normalize(),
                    n,
                };
                rec.rays[c].push(ray);
                blob[c] = 0;
                rays.push((c, ray));
            }
            rec.params.refine_iterations = 1 + trial % 4;
            let start = p + unit(&mut rng) * [0.01, 1.0, 10.0, 1e4][trial % 4];
            let want = refine_nalgebra(&views, &rays, rec.params.refine_iterations, start);
            let got = rec.refine(&blob, start);
            assert_eq!(bits(&got), bits(&want), "trial {trial}");
            if want != start {
                moved += 1;
            }
            if (want - p).norm() < 0.1 {
                steps_cut += 1;
            }
        }
        // Most refinements converged; some stopped early (behind a camera).
        assert!(moved > 15_000 && steps_cut > 5_000, "{moved} {steps_cut}");
    }
}
