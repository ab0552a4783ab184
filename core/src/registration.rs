//! Paired-point rigid registration: the least-squares rotation and translation of Arun,
//! Huang, Blostein 1987 (IEEE PAMI 9(5)), always a proper rotation (the reflection guard
//! of Umeyama 1991 is implicit in a unit quaternion). [`fit_rigid`] solves it by Horn's
//! quaternion method (Horn 1987, JOSA A 4(4): the optimal rotation is the eigenvector of
//! the largest eigenvalue of the symmetric 4×4 matrix N built from the cross-covariance)
//! with the largest eigenvalue found as Theobald's quaternion characteristic polynomial
//! (QCP) does it (Theobald 2005, Acta Cryst. A61:478–480: Newton's method on
//! det(N − λI) = λ⁴ + c₂λ² + c₁λ + c₀, with c₂ = −2‖H‖², c₁ = −8 det H, c₀ = det N,
//! started at the upper bound (G_A + G_B)/2), and the eigenvector from the adjugate of
//! N − λI; nearly repeated top eigenvalues go to a full 4×4 symmetric eigensolver.
//! [`fit_rigid_svd`] keeps the SVD solution for comparison.

use crate::error::{CoreError, Result, ensure_finite};
use crate::pose::Pose;
use nalgebra::{
    Isometry3, Matrix3, Matrix4, Point3, Quaternion, Rotation3, Translation3, UnitQuaternion,
    Vector3,
};
use rand::Rng;
use rand::seq::SliceRandom;

/// A fitted rigid registration `fixed_T_moving` with its fiducial registration error.
#[derive(Debug, Clone, PartialEq)]
pub struct Registration {
    /// Maps moving-set coordinates into the fixed set: fixed ≈ R·moving + t.
    pub fixed_t_moving: Pose,
    /// Per-point 3-D residual distances ‖fixed − T·moving‖ (mm), in input order.
    pub residuals: Vec<f64>,
    /// FRE: root mean square of the residuals (mm).
    pub fre_rms: f64,
}

/// Centroid of a non-empty point set.
pub fn centroid(points: &[Point3<f64>]) -> Point3<f64> {
    let sum = points
        .iter()
        .fold(Vector3::zeros(), |acc, p| acc + p.coords);
    Point3::from(sum / points.len() as f64)
}

/// Checks a paired set: equal counts, at least `needed`, finite values.
pub fn check_pairs(fixed: &[Point3<f64>], moving: &[Point3<f64>], needed: usize) -> Result<()> {
    if fixed.len() != moving.len() {
        return Err(CoreError::CountMismatch {
            fixed: fixed.len(),
            moving: moving.len(),
        });
    }
    if fixed.len() < needed {
        return Err(CoreError::TooFew {
            what: "points",
            needed,
            got: fixed.len(),
        });
    }
    ensure_finite("fixed points", fixed.iter().flat_map(|p| p.coords.iter()))?;
    ensure_finite("moving points", moving.iter().flat_map(|p| p.coords.iter()))?;
    Ok(())
}

/// Refuses a point set whose spread does not fix a rotation: all points coincident, or
/// all on one line. With λ₀ ≥ λ₁ ≥ λ₂ the scatter's eigenvalues, the test uses the
/// invariants tr = Σλ and m₂ = λ₀λ₁ + λ₀λ₂ + λ₁λ₂ (sum of principal 2×2 minors):
/// m₂ / tr² lies within a factor 9 of λ₁/λ₀, and the set is called collinear below 1e-10.
fn check_spread(what: &str, s: &Matrix3<f64>) -> Result<()> {
    let tr = s.trace();
    if tr < 1e-18 {
        return Err(CoreError::Degenerate(format!(
            "{what} points are coincident"
        )));
    }
    let m2 = s[(0, 0)] * s[(1, 1)] - s[(0, 1)] * s[(1, 0)] + s[(0, 0)] * s[(2, 2)]
        - s[(0, 2)] * s[(2, 0)]
        + s[(1, 1)] * s[(2, 2)]
        - s[(1, 2)] * s[(2, 1)];
    if m2 / (tr * tr) < 1e-10 {
        return Err(CoreError::Degenerate(format!(
            "{what} points are collinear"
        )));
    }
    Ok(())
}

/// Centroids, the two scatters' traces and the cross-covariance H = Σ m̃ f̃ᵀ of a checked pair.
struct Moments {
    cf: Point3<f64>,
    cm: Point3<f64>,
    h: Matrix3<f64>,
    /// (Σ‖m̃‖² + Σ‖f̃‖²) / 2: an upper bound of the largest eigenvalue of Horn's matrix.
    e0: f64,
}

/// Both centroids in one pass (each sum in input order, as [`centroid`] forms it).
fn centroids(fixed: &[Point3<f64>], moving: &[Point3<f64>]) -> (Point3<f64>, Point3<f64>) {
    let mut sum = [0.0; 6];
    for (f, m) in fixed.iter().zip(moving) {
        let p = [f.x, f.y, f.z, m.x, m.y, m.z];
        for (s, v) in sum.iter_mut().zip(p) {
            *s += v;
        }
    }
    let count = fixed.len() as f64;
    (
        Point3::new(sum[0] / count, sum[1] / count, sum[2] / count),
        Point3::new(sum[3] / count, sum[4] / count, sum[5] / count),
    )
}

/// The centred scatters Σ m̃ m̃ᵀ and Σ f̃ f̃ᵀ (a second pass, for [`check_spread`]).
fn scatters(
    fixed: &[Point3<f64>],
    moving: &[Point3<f64>],
    cf: &Point3<f64>,
    cm: &Point3<f64>,
) -> (Matrix3<f64>, Matrix3<f64>) {
    let mut acc = [0.0; 12];
    for (f, m) in fixed.iter().zip(moving) {
        let (mx, my, mz) = (m.x - cm.x, m.y - cm.y, m.z - cm.z);
        let (fx, fy, fz) = (f.x - cf.x, f.y - cf.y, f.z - cf.z);
        let a = [mx, my, mz, mx, mx, my, fx, fy, fz, fx, fx, fy];
        let b = [mx, my, mz, my, mz, mz, fx, fy, fz, fy, fz, fz];
        for ((s, x), y) in acc.iter_mut().zip(a).zip(b) {
            *s += x * y;
        }
    }
    let sym = |s: &[f64]| Matrix3::new(s[0], s[3], s[4], s[3], s[1], s[5], s[4], s[5], s[2]);
    (sym(&acc[..6]), sym(&acc[6..]))
}

/// Whether [`check_spread`] may refuse either set, judged from H and the scatters' traces
/// alone (so the hot pass need not form the scatters' six off-diagonal sums).
///
/// With σ₀ ≥ σ₁ ≥ σ₂ the singular values of H = M̃ᵀF̃ and λ₀ ≥ λ₁ the eigenvalues of
/// M̃ᵀM̃ (trace t_m; F̃ᵀF̃ likewise, t_f): σ₀² ≤ t_m·t_f, and σ₁ ≤ σ₁(M̃)·σ₀(F̃) (Horn &
/// Johnson, Topics in Matrix Analysis, Thm 3.3.16), so σ₁² ≤ λ₁·t_f. A moving set that
/// [`check_spread`] calls collinear has λ₀λ₁ < 1e-10·t_m² with λ₀ ≥ t_m/3, so λ₁ < 3e-10·t_m
/// and the sum of the squared 2×2 minors of H (Cauchy–Binet: Σ_{i<j} σᵢ²σⱼ² ≤ 3σ₀²σ₁²) is below
/// 9e-10·(t_m·t_f)²; the same for a collinear fixed set. Above 4e-9 (margin for rounding)
/// neither set can be refused; at or below it (or on a tiny trace) the exact check runs.
fn may_be_degenerate(h: &[f64; 9], tm: f64, tf: f64) -> bool {
    if tm < 1e-18 || tf < 1e-18 {
        return true;
    }
    let minor = |a: usize, b: usize, c: usize, d: usize| h[a] * h[d] - h[b] * h[c];
    // Rows (i, j) × columns (k, l) of the row-major H.
    let minors = [
        minor(0, 1, 3, 4),
        minor(0, 2, 3, 5),
        minor(1, 2, 4, 5),
        minor(0, 1, 6, 7),
        minor(0, 2, 6, 8),
        minor(1, 2, 7, 8),
        minor(3, 4, 6, 7),
        minor(3, 5, 6, 8),
        minor(4, 5, 7, 8),
    ];
    let m2: f64 = minors.iter().map(|v| v * v).sum();
    let scale = tm * tf;
    // An overflowed scale (inf, or NaN with a zero trace) takes the exact check too.
    m2.partial_cmp(&(4e-9 * scale * scale)) != Some(std::cmp::Ordering::Greater)
}

avx2_kernel!(
    /// The moments pass: H = Σ m̃ f̃ᵀ (row-major) and the scatters' diagonals (Σm̃ₓ², Σm̃ᵧ²,
    /// Σm̃_z², Σf̃ₓ², Σf̃ᵧ², Σf̃_z²), each a sum of products in input order: with AVX2 by
    /// [`moment_sums_avx2`], else by [`moment_sums_sse2`]; the same bits either way.
    fn moment_sums = moment_sums_sse2 or moment_sums_avx2(
        fixed: &[Point3<f64>],
        moving: &[Point3<f64>],
        cf: &Point3<f64>,
        cm: &Point3<f64>,
    ) -> ([f64; 9], [f64; 6])
);

/// [`moment_sums`] in 15 sums of products added lane by lane in pairs the SSE2 units take
/// whole ((m̃x, m̃y), (f̃x, f̃y), (m̃z, f̃z)).
fn moment_sums_sse2(
    fixed: &[Point3<f64>],
    moving: &[Point3<f64>],
    cf: &Point3<f64>,
    cm: &Point3<f64>,
) -> ([f64; 9], [f64; 6]) {
    let mut acc = [0.0; 16];
    for (f, m) in fixed.iter().zip(moving) {
        let (mx, my, mz) = (m.x - cm.x, m.y - cm.y, m.z - cm.z);
        let (fx, fy, fz) = (f.x - cf.x, f.y - cf.y, f.z - cf.z);
        let a = [
            mx, mx, my, my, mz, mz, mx, my, mx, my, fx, fy, mz, fz, mz, 0.0,
        ];
        let b = [
            fx, fy, fx, fy, fx, fy, fz, fz, mx, my, fx, fy, mz, fz, fz, 0.0,
        ];
        for ((s, x), y) in acc.iter_mut().zip(a).zip(b) {
            *s += x * y;
        }
    }
    (
        [
            acc[0], acc[1], acc[6], acc[2], acc[3], acc[7], acc[4], acc[5], acc[14],
        ],
        [acc[8], acc[9], acc[12], acc[10], acc[11], acc[13]],
    )
}

/// [`moment_sums`] in five 4-lane sums, m̃ and f̃ as (x, y, z, z): m̃·f̃ⱼ (lane i the sum
/// of m̃ᵢ f̃ⱼ, one vector per column j of H), m̃·m̃ and f̃·f̃. Each lane adds its products in
/// input order, as [`moment_sums_sse2`] does; no fused multiply–add.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn moment_sums_avx2(
    fixed: &[Point3<f64>],
    moving: &[Point3<f64>],
    cf: &Point3<f64>,
    cm: &Point3<f64>,
) -> ([f64; 9], [f64; 6]) {
    use std::arch::x86_64::{
        __m256d, _mm_cvtsd_f64, _mm_unpackhi_pd, _mm256_add_pd, _mm256_castpd256_pd128,
        _mm256_extractf128_pd, _mm256_mul_pd, _mm256_set1_pd, _mm256_setr_pd, _mm256_setzero_pd,
        _mm256_sub_pd,
    };
    // Lane 3 repeats lane 2 (one blend fewer a load than a zero there); its sums are unused.
    let cmv = _mm256_setr_pd(cm.x, cm.y, cm.z, cm.z);
    let cfv = _mm256_setr_pd(cf.x, cf.y, cf.z, cf.z);
    let (cfx, cfy, cfz) = (
        _mm256_set1_pd(cf.x),
        _mm256_set1_pd(cf.y),
        _mm256_set1_pd(cf.z),
    );
    let [mut h0, mut h1, mut h2, mut mm, mut ff] = [_mm256_setzero_pd(); 5];
    for (f, m) in fixed.iter().zip(moving) {
        let mv = _mm256_sub_pd(_mm256_setr_pd(m.x, m.y, m.z, m.z), cmv);
        let fv = _mm256_sub_pd(_mm256_setr_pd(f.x, f.y, f.z, f.z), cfv);
        let fx = _mm256_sub_pd(_mm256_set1_pd(f.x), cfx);
        let fy = _mm256_sub_pd(_mm256_set1_pd(f.y), cfy);
        let fz = _mm256_sub_pd(_mm256_set1_pd(f.z), cfz);
        h0 = _mm256_add_pd(h0, _mm256_mul_pd(mv, fx));
        h1 = _mm256_add_pd(h1, _mm256_mul_pd(mv, fy));
        h2 = _mm256_add_pd(h2, _mm256_mul_pd(mv, fz));
        mm = _mm256_add_pd(mm, _mm256_mul_pd(mv, mv));
        ff = _mm256_add_pd(ff, _mm256_mul_pd(fv, fv));
    }
    let lanes = |v: __m256d| {
        let (lo, hi) = (_mm256_castpd256_pd128(v), _mm256_extractf128_pd::<1>(v));
        [
            _mm_cvtsd_f64(lo),
            _mm_cvtsd_f64(_mm_unpackhi_pd(lo, lo)),
            _mm_cvtsd_f64(hi),
        ]
    };
    let (h0, h1, h2, mm, ff) = (lanes(h0), lanes(h1), lanes(h2), lanes(mm), lanes(ff));
    (
        [
            h0[0], h1[0], h2[0], h0[1], h1[1], h2[1], h0[2], h1[2], h2[2],
        ],
        [mm[0], mm[1], mm[2], ff[0], ff[1], ff[2]],
    )
}

fn moments(fixed: &[Point3<f64>], moving: &[Point3<f64>]) -> Result<Moments> {
    if fixed.len() != moving.len() || fixed.len() < 3 {
        check_pairs(fixed, moving, 3)?;
    }
    let (cf, cm) = centroids(fixed, moving);
    let (h, acc) = moment_sums(fixed, moving, &cf, &cm);
    // The traces as Matrix3::trace forms them: (xx + yy) + zz.
    let tm = acc[0] + acc[1] + acc[2];
    let tf = acc[3] + acc[4] + acc[5];
    // Every coordinate enters a sum of squares: a finite sum means finite input.
    if !acc.iter().chain(&h).all(|v| v.is_finite()) {
        check_pairs(fixed, moving, 3)?;
        return Err(CoreError::NonFinite {
            what: "point moments (values too large)",
        });
    }
    if may_be_degenerate(&h, tm, tf) {
        let (sm, sf) = scatters(fixed, moving, &cf, &cm);
        if !sm.iter().chain(sf.iter()).all(|v| v.is_finite()) {
            return Err(CoreError::NonFinite {
                what: "point moments (values too large)",
            });
        }
        check_spread("moving", &sm)?;
        check_spread("fixed", &sf)?;
    }
    Ok(Moments {
        cf,
        cm,
        h: Matrix3::from_row_slice(&h),
        e0: 0.5 * (tm + tf),
    })
}

/// The 2×2 minors of rows (0, 1) and of rows (2, 3) of a 4×4 matrix (Laplace expansion).
fn minors4(a: &[[f64; 4]; 4]) -> ([f64; 6], [f64; 6]) {
    let s = [
        a[0][0] * a[1][1] - a[1][0] * a[0][1],
        a[0][0] * a[1][2] - a[1][0] * a[0][2],
        a[0][0] * a[1][3] - a[1][0] * a[0][3],
        a[0][1] * a[1][2] - a[1][1] * a[0][2],
        a[0][1] * a[1][3] - a[1][1] * a[0][3],
        a[0][2] * a[1][3] - a[1][2] * a[0][3],
    ];
    let c = [
        a[2][0] * a[3][1] - a[3][0] * a[2][1],
        a[2][0] * a[3][2] - a[3][0] * a[2][2],
        a[2][0] * a[3][3] - a[3][0] * a[2][3],
        a[2][1] * a[3][2] - a[3][1] * a[2][2],
        a[2][1] * a[3][3] - a[3][1] * a[2][3],
        a[2][2] * a[3][3] - a[3][2] * a[2][3],
    ];
    (s, c)
}

/// Determinant of a 4×4 matrix.
fn det4(a: &[[f64; 4]; 4]) -> f64 {
    let (s, c) = minors4(a);
    s[0] * c[5] - s[1] * c[4] + s[2] * c[3] + s[3] * c[2] - s[4] * c[1] + s[5] * c[0]
}

/// Adjugate of a 4×4 matrix (adj(A)·A = det(A)·I), from the 2×2 minors.
fn adjugate4(a: &[[f64; 4]; 4]) -> [[f64; 4]; 4] {
    let (s, c) = minors4(a);
    [
        [
            a[1][1] * c[5] - a[1][2] * c[4] + a[1][3] * c[3],
            -a[0][1] * c[5] + a[0][2] * c[4] - a[0][3] * c[3],
            a[3][1] * s[5] - a[3][2] * s[4] + a[3][3] * s[3],
            -a[2][1] * s[5] + a[2][2] * s[4] - a[2][3] * s[3],
        ],
        [
            -a[1][0] * c[5] + a[1][2] * c[2] - a[1][3] * c[1],
            a[0][0] * c[5] - a[0][2] * c[2] + a[0][3] * c[1],
            -a[3][0] * s[5] + a[3][2] * s[2] - a[3][3] * s[1],
            a[2][0] * s[5] - a[2][2] * s[2] + a[2][3] * s[1],
        ],
        [
            a[1][0] * c[4] - a[1][1] * c[2] + a[1][3] * c[0],
            -a[0][0] * c[4] + a[0][1] * c[2] - a[0][3] * c[0],
            a[3][0] * s[4] - a[3][1] * s[2] + a[3][3] * s[0],
            -a[2][0] * s[4] + a[2][1] * s[2] - a[2][3] * s[0],
        ],
        [
            -a[1][0] * c[3] + a[1][1] * c[1] - a[1][2] * c[0],
            a[0][0] * c[3] - a[0][1] * c[1] + a[0][2] * c[0],
            -a[3][0] * s[3] + a[3][1] * s[1] - a[3][2] * s[0],
            a[2][0] * s[3] - a[2][1] * s[1] + a[2][2] * s[0],
        ],
    ]
}

/// Horn's symmetric 4×4 matrix N of the cross-covariance H = Σ m̃ f̃ᵀ: its eigenvector of
/// the largest eigenvalue is the unit quaternion (w, x, y, z) of the optimal rotation.
fn horn_matrix(h: &Matrix3<f64>) -> [[f64; 4]; 4] {
    let (sxx, sxy, sxz) = (h[(0, 0)], h[(0, 1)], h[(0, 2)]);
    let (syx, syy, syz) = (h[(1, 0)], h[(1, 1)], h[(1, 2)]);
    let (szx, szy, szz) = (h[(2, 0)], h[(2, 1)], h[(2, 2)]);
    [
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ]
}

fn unit_quaternion(q: [f64; 4]) -> Option<UnitQuaternion<f64>> {
    let quat = Quaternion::new(q[0], q[1], q[2], q[3]);
    let norm = quat.norm();
    if !norm.is_finite() || norm == 0.0 {
        return None;
    }
    Some(UnitQuaternion::new_unchecked(quat / norm))
}

/// The rotation maximising tr(R·H) over proper rotations, by Horn's unit quaternion method
/// (Horn 1987, JOSA A 4(4)), with the largest eigenvalue found by Newton's method on the
/// characteristic polynomial (Theobald 2005, Acta Cryst. A61) and the eigenvector taken
/// from the adjugate. `None` when the largest eigenvalue is (nearly) repeated, where the
/// adjugate loses precision: the caller then uses [`horn_rotation_eigen`].
fn horn_rotation(h: &Matrix3<f64>, e0: f64) -> Option<UnitQuaternion<f64>> {
    let n = horn_matrix(h);
    // det(N − λI) = λ⁴ + c2·λ² + c1·λ + c0 (N is traceless).
    let c2 = -2.0 * h.norm_squared();
    let c1 = -8.0 * h.determinant();
    let c0 = det4(&n);
    let mut lambda = e0;
    for _ in 0..50 {
        let p = ((lambda * lambda + c2) * lambda + c1) * lambda + c0;
        let dp = (4.0 * lambda * lambda + 2.0 * c2) * lambda + c1;
        if dp.abs() < f64::MIN_POSITIVE {
            break;
        }
        let next = lambda - p / dp;
        let done = (next - lambda).abs() <= 1e-13 * e0;
        lambda = next;
        if done {
            break;
        }
    }
    let mut a = n;
    for (k, row) in a.iter_mut().enumerate() {
        row[k] -= lambda;
    }
    // adj(A) = Π(λₖ − λ)·q qᵀ: take the column with the largest diagonal entry. Its
    // relative error is about ε·e0³/|Π(λₖ − λ)|, so below 1e-4·e0³ the eigen solver decides.
    let adj = adjugate4(&a);
    let j = (0..4).max_by(|&x, &y| adj[x][x].abs().total_cmp(&adj[y][y].abs()))?;
    if adj[j][j].is_nan() || adj[j][j].abs() <= 1e-4 * e0 * e0 * e0 {
        return None;
    }
    unit_quaternion([adj[0][j], adj[1][j], adj[2][j], adj[3][j]])
}

/// Horn's method with a full symmetric eigendecomposition of N: the robust path for nearly
/// repeated eigenvalues (thin, nearly collinear sets).
fn horn_rotation_eigen(h: &Matrix3<f64>) -> Result<UnitQuaternion<f64>> {
    let n = horn_matrix(h);
    let eig = Matrix4::from_fn(|i, j| n[i][j]).symmetric_eigen();
    let q = eig.eigenvectors.column(eig.eigenvalues.imax());
    unit_quaternion([q[0], q[1], q[2], q[3]])
        .ok_or_else(|| CoreError::Degenerate("no rotation fits these points".into()))
}

/// The rotation maximising tr(R·H) over proper rotations by SVD of H with the reflection
/// guard (Arun et al. 1987; Umeyama 1991).
fn svd_rotation(h: &Matrix3<f64>) -> Result<Rotation3<f64>> {
    let svd = h.svd(true, true);
    let (u, v_t) = match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => (u, v_t),
        _ => return Err(CoreError::Degenerate("SVD did not converge".into())),
    };
    let v = v_t.transpose();
    let d = (v * u.transpose()).determinant().signum();
    let r = v * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * u.transpose();
    Ok(Rotation3::from_matrix_unchecked(r))
}

fn pose_from(rotation: UnitQuaternion<f64>, mo: &Moments) -> Pose {
    let t = mo.cf.coords - rotation * mo.cm.coords;
    Pose::from(Isometry3::from_parts(Translation3::from(t), rotation))
}

/// The least-squares rigid transform `fixed_T_moving` (no residuals): the hot path.
///
/// It minimises Σ‖fixed − (R·moving + t)‖² over proper rotations, the problem Arun et al.
/// solve by SVD with the reflection guard; here by Horn's quaternion method (same
/// minimiser, always det R = +1): a closed-form fast path, and a full 4×4 symmetric
/// eigendecomposition when the largest eigenvalue is nearly repeated (thin sets, where
/// nalgebra's 3×3 SVD also loses accuracy).
pub fn fit_rigid(fixed: &[Point3<f64>], moving: &[Point3<f64>]) -> Result<Pose> {
    let mo = moments(fixed, moving)?;
    let q = match horn_rotation(&mo.h, mo.e0) {
        Some(q) => q,
        None => horn_rotation_eigen(&mo.h)?,
    };
    Ok(pose_from(q, &mo))
}

/// The same least-squares rigid transform as [`fit_rigid`], always by SVD of the
/// cross-covariance with the reflection guard (Arun, Huang, Blostein 1987). Kept for
/// comparison: nalgebra's 3×3 SVD loses accuracy on thin, nearly collinear sets (e.g. 6
/// points spread 0.01 mm across 100 mm fit exact data only to ~3e-3 mm), which
/// [`fit_rigid`] does not.
pub fn fit_rigid_svd(fixed: &[Point3<f64>], moving: &[Point3<f64>]) -> Result<Pose> {
    let mo = moments(fixed, moving)?;
    let r = svd_rotation(&mo.h)?;
    Ok(pose_from(UnitQuaternion::from_rotation_matrix(&r), &mo))
}

/// Per-point residual distances ‖fixed − T·moving‖ (mm).
pub fn residuals(fixed_t_moving: &Pose, fixed: &[Point3<f64>], moving: &[Point3<f64>]) -> Vec<f64> {
    let mut out = Vec::with_capacity(fixed.len());
    residuals_into(fixed_t_moving, fixed, moving, &mut out);
    out
}

/// [`residuals`] into `out` (cleared first) in one pass over the rotated points, returning
/// the sum of the squared distances as [`rms`] forms it (Σ d·d in input order). The
/// points go four at a time so that the square roots are taken two (AVX2: four) to a
/// vector instruction; each distance is bit for bit nalgebra's `(f − (R·m + t)).norm()`.
#[inline(always)]
fn residuals_into_with(
    fixed_t_moving: &Pose,
    fixed: &[Point3<f64>],
    moving: &[Point3<f64>],
    out: &mut Vec<f64>,
) -> f64 {
    let r = fixed_t_moving.rotation_matrix();
    let t = fixed_t_moving.translation();
    // ‖f − (R·m + t)‖², R·m formed column by column as nalgebra's gemv does.
    let squared = |f: &Point3<f64>, m: &Point3<f64>| {
        let row = |i: usize| {
            let rm = r[(i, 0)] * m.x + r[(i, 1)] * m.y + r[(i, 2)] * m.z;
            f[i] - (rm + t[i])
        };
        let (x, y, z) = (row(0), row(1), row(2));
        x * x + y * y + z * z
    };
    out.clear();
    let mut sum_sq = 0.0;
    let (fixed4, moving4) = (fixed.chunks_exact(4), moving.chunks_exact(4));
    let (fixed_rest, moving_rest) = (fixed4.remainder(), moving4.remainder());
    for (f, m) in fixed4.zip(moving4) {
        let mut d = [0.0; 4];
        for ((d, f), m) in d.iter_mut().zip(f).zip(m) {
            *d = squared(f, m);
        }
        for d in &mut d {
            *d = d.sqrt();
        }
        for v in d {
            sum_sq += v * v;
        }
        out.extend_from_slice(&d);
    }
    for (f, m) in fixed_rest.iter().zip(moving_rest) {
        let d = squared(f, m).sqrt();
        sum_sq += d * d;
        out.push(d);
    }
    sum_sq
}

avx2_kernel!(
    /// [`residuals_into_with`] compiled for AVX2 where the CPU has it: the four points'
    /// distances are then one vector each step (measured on `register`'s 36 points: 142–148
    /// → 90–96 ns a call).
    fn residuals_into = residuals_into_with(
        fixed_t_moving: &Pose,
        fixed: &[Point3<f64>],
        moving: &[Point3<f64>],
        out: &mut Vec<f64>,
    ) -> f64
);

/// Root mean square of a list of distances (0 for an empty list).
pub fn rms(distances: &[f64]) -> f64 {
    if distances.is_empty() {
        return 0.0;
    }
    (distances.iter().map(|d| d * d).sum::<f64>() / distances.len() as f64).sqrt()
}

/// Registers `moving` onto `fixed` (fixed ≈ R·moving + t) and reports FRE and residuals:
/// [`fit_rigid`] (Horn 1987 with Theobald's QCP), then one pass over the rotated points
/// for the residuals and their RMS.
pub fn register(fixed: &[Point3<f64>], moving: &[Point3<f64>]) -> Result<Registration> {
    let fixed_t_moving = fit_rigid(fixed, moving)?;
    let mut residuals = Vec::with_capacity(fixed.len());
    let sum_sq = residuals_into(&fixed_t_moving, fixed, moving, &mut residuals);
    let fre_rms = (sum_sq / residuals.len() as f64).sqrt();
    Ok(Registration {
        fixed_t_moving,
        residuals,
        fre_rms,
    })
}

/// Target registration errors ‖targets_fixed − T·targets_moving‖ (mm) of held-out target
/// pairs, in input order (the TRE of Fitzpatrick, West, Maurer 1998, measured).
pub fn tre(
    fixed_t_moving: &Pose,
    targets_fixed: &[Point3<f64>],
    targets_moving: &[Point3<f64>],
) -> Result<Vec<f64>> {
    check_pairs(targets_fixed, targets_moving, 1)?;
    Ok(residuals(fixed_t_moving, targets_fixed, targets_moving))
}

/// One trial of the thesis' random-half verification (§6, Tables 6.6–6.8): register a
/// random half of the pairs, then measure on the other half and on all of them.
#[derive(Debug, Clone, PartialEq)]
pub struct HalfStudy {
    /// Indices (into the input) of the registered half, in the order drawn.
    pub registered: Vec<usize>,
    /// Indices of the held-out half, ascending.
    pub held_out: Vec<usize>,
    /// The registration of the chosen half (its `fre_rms` is the half's FRE).
    pub registration: Registration,
    /// RMS TRE over the held-out half (mm).
    pub tre_held_out_rms: f64,
    /// RMS 3-D error over all points, registered and held out (mm).
    pub error_all_rms: f64,
}

/// Registers a seeded random half (⌊n/2⌋ pairs) and reports FRE on it, TRE on the other
/// half and the RMS error over all pairs. Needs at least 6 pairs (3 to register).
pub fn random_half_study<G: Rng + ?Sized>(
    fixed: &[Point3<f64>],
    moving: &[Point3<f64>],
    rng: &mut G,
) -> Result<HalfStudy> {
    check_pairs(fixed, moving, 6)?;
    let n = fixed.len();
    let mut order: Vec<usize> = (0..n).collect();
    order.shuffle(rng);
    let registered = order[..n / 2].to_vec();
    let mut held_out = order[n / 2..].to_vec();
    held_out.sort_unstable();
    let pick = |set: &[Point3<f64>], idx: &[usize]| -> Vec<Point3<f64>> {
        idx.iter().map(|&i| set[i]).collect()
    };
    let registration = register(&pick(fixed, &registered), &pick(moving, &registered))?;
    let t = &registration.fixed_t_moving;
    let tre_held_out_rms = rms(&tre(t, &pick(fixed, &held_out), &pick(moving, &held_out))?);
    let error_all_rms = rms(&residuals(t, fixed, moving));
    Ok(HalfStudy {
        registered,
        held_out,
        registration,
        tre_held_out_rms,
        error_all_rms,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Isometry3;

    fn layout() -> Vec<Point3<f64>> {
        vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(50.0, 0.0, 3.0),
            Point3::new(0.0, 70.0, -2.0),
            Point3::new(20.0, 30.0, 40.0),
            Point3::new(-10.0, 5.0, 12.0),
        ]
    }

    /// The moments pass before the trace screen: both full scatters and H in one pass of 21
    /// sums (kept to check the new one against, bit for bit).
    fn reference_moments(fixed: &[Point3<f64>], moving: &[Point3<f64>]) -> Result<Moments> {
        check_pairs(fixed, moving, 3)?;
        let (cf, cm) = centroids(fixed, moving);
        let mut acc = [0.0; 21];
        for (f, m) in fixed.iter().zip(moving) {
            let (mx, my, mz) = (m.x - cm.x, m.y - cm.y, m.z - cm.z);
            let (fx, fy, fz) = (f.x - cf.x, f.y - cf.y, f.z - cf.z);
            let a = [
                mx, my, mz, mx, mx, my, fx, fy, fz, fx, fx, fy, mx, mx, mx, my, my, my, mz, mz, mz,
            ];
            let b = [
                mx, my, mz, my, mz, mz, fx, fy, fz, fy, fz, fz, fx, fy, fz, fx, fy, fz, fx, fy, fz,
            ];
            for ((s, x), y) in acc.iter_mut().zip(a).zip(b) {
                *s += x * y;
            }
        }
        if !acc.iter().all(|v| v.is_finite()) {
            return Err(CoreError::NonFinite {
                what: "point moments (values too large)",
            });
        }
        let sym = |s: &[f64]| Matrix3::new(s[0], s[3], s[4], s[3], s[1], s[5], s[4], s[5], s[2]);
        let (sm, sf) = (sym(&acc[..6]), sym(&acc[6..12]));
        check_spread("moving", &sm)?;
        check_spread("fixed", &sf)?;
        Ok(Moments {
            cf,
            cm,
            h: Matrix3::from_row_slice(&acc[12..]),
            e0: 0.5 * (sm.trace() + sf.trace()),
        })
    }

    #[test]
    fn moments_agree_bit_for_bit_with_the_full_scatter_pass() {
        use rand::{RngExt, SeedableRng};
        assert!(
            crate::simd::has_avx2(),
            "this machine runs the baseline build only: the test compares nothing"
        );
        let mut rng = crate::seeded::SeededRng::seed_from_u64(21);
        let t = Isometry3::new(
            Vector3::new(300.0, -20.0, 1500.0),
            Vector3::new(0.3, -0.2, 1.1),
        );
        let mut refused = 0;
        for trial in 0..4000i32 {
            let n = 3 + trial as usize % 40;
            // Thicknesses across the collinearity threshold (and far from it), at several
            // scales; every fourth set is noise, not a rigid copy.
            let thin = 10f64.powf(-(trial % 13) as f64);
            let scale = 10f64.powi(trial % 5 - 2);
            let moving: Vec<_> = (0..n)
                .map(|_| {
                    let a: f64 = rng.random_range(-50.0..50.0);
                    let b: f64 = rng.random_range(-1.0..1.0) * thin;
                    let c: f64 = rng.random_range(-1.0..1.0) * thin * (trial % 3) as f64;
                    Point3::new(a, 0.5 * a + b, c - 0.2 * a) * scale
                })
                .collect();
            let fixed: Vec<_> = if trial % 4 == 3 {
                (0..n)
                    .map(|_| Point3::new(rng.random(), rng.random(), rng.random()) * 100.0)
                    .collect()
            } else {
                moving.iter().map(|p| t * p).collect()
            };
            // The hand-written AVX2 sums against the SSE2 ones, bit for bit.
            let (cf, cm) = centroids(&fixed, &moving);
            let bits = |(h, d): ([f64; 9], [f64; 6])| {
                h.iter().chain(&d).map(|v| v.to_bits()).collect::<Vec<_>>()
            };
            assert_eq!(
                bits(moment_sums(&fixed, &moving, &cf, &cm)),
                bits(moment_sums_sse2(&fixed, &moving, &cf, &cm)),
                "trial {trial}"
            );
            let (a, b) = (moments(&fixed, &moving), reference_moments(&fixed, &moving));
            match (a, b) {
                (Ok(a), Ok(b)) => {
                    assert_eq!((a.cf, a.cm, a.h), (b.cf, b.cm, b.h));
                    assert_eq!(a.e0.to_bits(), b.e0.to_bits());
                }
                (Err(a), Err(b)) => {
                    assert_eq!(a, b);
                    refused += 1;
                }
                (a, b) => panic!("trial {trial}: {:?} vs {:?}", a.err(), b.err()),
            }
        }
        assert!(refused > 100 && refused < 3000, "{refused}");
    }

    #[test]
    fn residuals_agree_bit_for_bit_with_nalgebra() {
        use rand::{RngExt, SeedableRng};
        // The AVX2 build is compared with nalgebra and with the baseline build of the same
        // body (`residuals_into_with`, inlined into this test).
        assert!(
            crate::simd::has_avx2(),
            "this machine runs the baseline build only: the test compares nothing"
        );
        let mut rng = crate::seeded::SeededRng::seed_from_u64(5);
        for n in (1..40).chain((0..400).map(|k| 1 + k % 97)) {
            let t = Pose::from(Isometry3::new(
                Vector3::new(rng.random(), rng.random(), rng.random()) * 2000.0,
                Vector3::new(rng.random(), rng.random(), rng.random()) * 3.0,
            ));
            let mut point = || Point3::new(rng.random(), rng.random(), rng.random()) * 500.0;
            let fixed: Vec<_> = (0..n).map(|_| point()).collect();
            let moving: Vec<_> = (0..n).map(|_| point()).collect();
            let (r, tr) = (t.rotation_matrix(), t.translation());
            let expected: Vec<f64> = fixed
                .iter()
                .zip(&moving)
                .map(|(f, m)| (f.coords - (r * m.coords + tr)).norm())
                .collect();
            let mut got = vec![1.0; 3];
            let sum_sq = residuals_into(&t, &fixed, &moving, &mut got);
            assert_eq!(got, expected);
            let rms_sq = expected.iter().map(|d| d * d).sum::<f64>();
            assert_eq!(sum_sq.to_bits(), rms_sq.to_bits());
            let mut baseline = Vec::new();
            let baseline_sq = residuals_into_with(&t, &fixed, &moving, &mut baseline);
            let bits = |v: &[f64]| v.iter().map(|d| d.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&got), bits(&baseline));
            assert_eq!(sum_sq.to_bits(), baseline_sq.to_bits());
        }
    }

    #[test]
    fn recovers_a_known_transform() {
        let t = Isometry3::new(
            Vector3::new(10.0, -20.0, 30.0),
            Vector3::new(0.3, -0.2, 1.1),
        );
        let moving = layout();
        let fixed: Vec<_> = moving.iter().map(|p| t * p).collect();
        let reg = register(&fixed, &moving).unwrap();
        assert!((reg.fixed_t_moving.to_matrix4() - t.to_homogeneous()).amax() < 1e-9);
        assert!(reg.fre_rms < 1e-9);
    }

    #[test]
    fn planar_mirror_gives_proper_rotation() {
        // A planar set and its mirror image: the best proper rotation, never a reflection.
        let moving = [[0.0, 0.0], [40.0, 0.0], [0.0, 30.0], [25.0, 25.0]]
            .map(|[x, y]| Point3::new(x, y, 0.0));
        let fixed = moving.map(|p| Point3::new(-p.x, p.y, p.z));
        let t = fit_rigid(&fixed, &moving).unwrap();
        assert!((t.rotation_matrix().determinant() - 1.0).abs() < 1e-12);
        // A 3-D mirror cannot be fitted exactly: FRE must be clearly non-zero.
        let moving = layout();
        let fixed: Vec<_> = moving.iter().map(|p| Point3::new(-p.x, p.y, p.z)).collect();
        let reg = register(&fixed, &moving).unwrap();
        assert!((reg.fixed_t_moving.rotation_matrix().determinant() - 1.0).abs() < 1e-12);
        assert!(reg.fre_rms > 1.0);
    }

    #[test]
    fn refuses_bad_input() {
        let p = layout();
        assert!(matches!(
            register(&p[..2], &p[..2]),
            Err(CoreError::TooFew { .. })
        ));
        assert!(matches!(
            register(&p, &p[..4]),
            Err(CoreError::CountMismatch { .. })
        ));
        let line: Vec<_> = (0..5)
            .map(|i| Point3::new(i as f64, 2.0 * i as f64, 0.0))
            .collect();
        assert!(matches!(
            register(&line, &line),
            Err(CoreError::Degenerate(_))
        ));
        let same = vec![Point3::new(1.0, 1.0, 1.0); 4];
        assert!(matches!(
            register(&same, &same),
            Err(CoreError::Degenerate(_))
        ));
        let mut bad = layout();
        bad[2].y = f64::NAN;
        assert!(matches!(
            register(&bad, &p),
            Err(CoreError::NonFinite { .. })
        ));
    }

    #[test]
    fn horn_agrees_with_svd_on_noisy_and_planar_sets() {
        let t = Isometry3::new(Vector3::new(5.0, 6.0, -7.0), Vector3::new(-0.4, 0.9, 2.5));
        let moving = layout();
        let noise = [0.3, -0.2, 0.1, 0.25, -0.15];
        let fixed: Vec<_> = moving
            .iter()
            .zip(noise)
            .map(|(p, e)| t * p + Vector3::new(e, -e, 0.5 * e))
            .collect();
        let a = fit_rigid(&fixed, &moving).unwrap();
        let b = fit_rigid_svd(&fixed, &moving).unwrap();
        assert!((a.to_matrix4() - b.to_matrix4()).amax() < 1e-9);
        let planar: Vec<_> = moving.iter().map(|p| Point3::new(p.x, p.y, 0.0)).collect();
        let fixed: Vec<_> = planar.iter().map(|p| t * p).collect();
        let a = fit_rigid(&fixed, &planar).unwrap();
        assert!((a.to_matrix4() - t.to_homogeneous()).amax() < 1e-9);
    }

    #[test]
    fn half_rotation_is_recovered() {
        // 180° rotations: the quaternion's scalar part is 0.
        for axis in [
            Vector3::x(),
            Vector3::y(),
            Vector3::new(1.0, 1.0, 0.0).normalize(),
        ] {
            let t = Isometry3::new(Vector3::new(1.0, 2.0, 3.0), axis * std::f64::consts::PI);
            let moving = layout();
            let fixed: Vec<_> = moving.iter().map(|p| t * p).collect();
            let a = fit_rigid(&fixed, &moving).unwrap();
            assert!((a.to_matrix4() - t.to_homogeneous()).amax() < 1e-9);
        }
    }

    #[test]
    fn tre_and_random_half_study() {
        use rand::SeedableRng;
        let moving: Vec<_> = (0..10)
            .map(|i| {
                let f = i as f64;
                Point3::new((f * 37.0) % 100.0, (f * 53.0) % 90.0, (f * 17.0) % 40.0)
            })
            .collect();
        let mut fixed = moving.clone();
        fixed[9].x += 1.0; // one displaced point: exact fit elsewhere
        let reg = register(&fixed[..9], &moving[..9]).unwrap();
        let e = tre(&reg.fixed_t_moving, &fixed[9..], &moving[9..]).unwrap();
        assert!((e[0] - 1.0).abs() < 1e-9);
        assert!(matches!(
            tre(&reg.fixed_t_moving, &fixed, &moving[..3]),
            Err(CoreError::CountMismatch { .. })
        ));
        let mut rng = crate::seeded::SeededRng::seed_from_u64(7);
        let h = random_half_study(&moving, &moving, &mut rng).unwrap();
        assert_eq!(h.registered.len(), 5);
        assert_eq!(h.held_out.len(), 5);
        let mut all: Vec<_> = h.registered.iter().chain(&h.held_out).copied().collect();
        all.sort_unstable();
        assert_eq!(all, (0..10).collect::<Vec<_>>());
        assert!(h.registration.fre_rms < 1e-9 && h.tre_held_out_rms < 1e-9);
        let mut rng = crate::seeded::SeededRng::seed_from_u64(7);
        let again = random_half_study(&moving, &moving, &mut rng).unwrap();
        assert_eq!(again.registered, h.registered);
        assert!(matches!(
            random_half_study(&moving[..5], &moving[..5], &mut rng),
            Err(CoreError::TooFew { needed: 6, .. })
        ));
    }

    #[test]
    fn nearly_collinear_sets_take_the_eigen_path() {
        // Thin but not collinear (spread 1e-2 mm across 100 mm): Horn's top eigenvalue is
        // nearly repeated, so the adjugate is refused and the eigensolver decides.
        let moving: Vec<_> = (0..6)
            .map(|i| {
                let f = i as f64;
                Point3::new(20.0 * f, 1e-2 * (f * 1.3).sin(), 1e-2 * (f * 0.7).cos())
            })
            .collect();
        let mo = moments(&moving, &moving).unwrap();
        assert!(horn_rotation(&mo.h, mo.e0).is_none());
        let t = Isometry3::new(Vector3::new(1.0, 2.0, 3.0), Vector3::new(0.2, 0.1, 0.3));
        let fixed: Vec<_> = moving.iter().map(|p| t * p).collect();
        let a = fit_rigid(&fixed, &moving).unwrap();
        let fre = rms(&residuals(&a, &fixed, &moving));
        assert!(fre < 1e-9, "{fre}");
        assert!((a.to_matrix4() - t.to_homogeneous()).amax() < 1e-6);
    }

    #[test]
    fn adjugate_and_determinant_of_a_4x4() {
        let a = [
            [2.0, -1.0, 0.5, 3.0],
            [0.0, 1.5, -2.0, 1.0],
            [4.0, 0.25, 1.0, -1.0],
            [1.0, 2.0, 3.0, 0.5],
        ];
        let m = Matrix4::from_fn(|i, j| a[i][j]);
        assert!((det4(&a) - m.determinant()).abs() < 1e-12);
        let adj = Matrix4::from_fn(|i, j| adjugate4(&a)[i][j]);
        assert!((adj * m - Matrix4::identity() * m.determinant()).amax() < 1e-12);
    }

    #[test]
    fn three_points_suffice() {
        // An equilateral triangle (two equal principal moments) turned half about an
        // in-plane axis: the quaternion matrix has a repeated, but not top, eigenvalue.
        let h = 3f64.sqrt() / 2.0;
        let moving = [
            Point3::new(40.0, 0.0, 0.0),
            Point3::new(-20.0, 40.0 * h, 0.0),
            Point3::new(-20.0, -40.0 * h, 0.0),
        ];
        for r in [
            Vector3::x() * std::f64::consts::PI,
            Vector3::new(0.3, -0.4, 2.0),
        ] {
            let t = Isometry3::new(Vector3::new(-5.0, 7.0, 100.0), r);
            let fixed = moving.map(|p| t * p);
            let a = fit_rigid(&fixed, &moving).unwrap();
            assert!((a.to_matrix4() - t.to_homogeneous()).amax() < 1e-9);
        }
    }
}
