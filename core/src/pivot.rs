//! Pivot calibration: the least-squares solution of [Rᵢ | −I]·[tip_I; pivot_K] = −tᵢ over
//! poses K_T_I rocked about a fixed tip (as in SlicerIGT / PLUS; Ungi, Lasso, Fichtinger
//! 2016; the algebraic one-step method of Yaniv 2015, SPIE 9415), with iterated rejection
//! of gross outliers and quality gates. The 3N × 6 system is never formed: its 6×6 normal
//! equations are accumulated (three sums over the poses) and solved by eliminating the
//! pivot, so an outlier's removal is a subtraction.

use crate::error::{CoreError, Result};
use crate::pose::Pose;
use nalgebra::{Matrix3, Point3, Vector3, Vector4};

/// Quality gates and outlier rejection of [`calibrate_pivot`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PivotSettings {
    /// Fewest poses (after outlier rejection) that are accepted.
    pub min_poses: usize,
    /// Refused below this orientation spread: the largest rotation angle between the first
    /// kept pose and any other kept pose (SlicerIGT's "maximum orientation difference"), rad.
    /// Turning about the shaft counts too, although it does not help to find the tip; the
    /// `Degenerate` check catches data that rotates about one axis only.
    pub min_spread_rad: f64,
    /// Refused above this RMS pivot distance (mm).
    pub max_rms_mm: f64,
    /// A pose is an outlier when its distance exceeds max(`outlier_floor_mm`,
    /// `outlier_factor` × median distance of the kept poses).
    pub outlier_factor: f64,
    /// Lower bound of the outlier threshold (mm), so noise-free data keeps every pose.
    pub outlier_floor_mm: f64,
    /// Refused when more than this fraction of the poses would be rejected.
    pub max_outlier_fraction: f64,
}

impl Default for PivotSettings {
    fn default() -> Self {
        Self {
            min_poses: 6,
            min_spread_rad: 15f64.to_radians(),
            max_rms_mm: 1.0,
            outlier_factor: 3.0,
            outlier_floor_mm: 0.5,
            max_outlier_fraction: 0.3,
        }
    }
}

/// The result of a pivot calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct PivotCalibration {
    /// The tip in the marker frame I (the translation of I_T_U), mm.
    pub tip_in_marker: Vector3<f64>,
    /// The pivot point in the tracker frame K, mm.
    pub pivot_in_tracker: Point3<f64>,
    /// Per pose, ‖K_T_Iᵢ·tip − pivot‖ (mm), in input order (outliers included).
    pub distances: Vec<f64>,
    /// RMS of the distances over the kept poses (mm): √(mean d²).
    pub rms_distance: f64,
    /// Mean of the distances over the kept poses (mm): navtwin's own metric. It is not the
    /// "RMSE" SlicerIGT reported before its commit caae757 (2022-04-14), the statistic of the
    /// thesis' Table 6.5: that one is [`crate::slicerigt_2021::pivot_calibration`]'s
    /// `rmse_mm`, the RMS over the 3N residual components (≈ the RMS distance / √3).
    pub mean_distance: f64,
    /// Indices of the rejected poses, ascending.
    pub outliers: Vec<usize>,
    /// Orientation spread of the kept poses (rad), as gated by `min_spread_rad`.
    pub spread_rad: f64,
}

/// The accumulated normal equations of the kept poses.
///
/// Each pose K_T_Iᵢ = (Rᵢ, tᵢ) gives three rows [Rᵢ | −I]·[x; p] = −tᵢ (x the tip in I, p
/// the pivot in K); the 6×6 normal equations AᵀA·[x; p] = Aᵀb of the 3N rows are
///
/// ```text
/// ⎡ ΣRᵢᵀRᵢ  −ΣRᵢᵀ ⎤ ⎡x⎤   ⎡ −ΣRᵢᵀtᵢ ⎤
/// ⎣ −ΣRᵢ     n·I  ⎦ ⎣p⎦ = ⎣   Σtᵢ   ⎦        (1)
/// ```
///
/// so the sums ΣRᵢ, Σtᵢ and ΣRᵢᵀtᵢ (RᵢᵀRᵢ = I) are the whole system: adding or dropping a
/// pose is O(1), and a refit after an outlier costs no pass over the poses. Eliminating p
/// (the Schur complement of the n·I block) leaves the 3×3 system
///
/// ```text
/// M·x = c,  M = n·(I − R̄ᵀR̄),  c = −(ΣRᵢᵀtᵢ − n·R̄ᵀt̄),  p = R̄·x + t̄    (2)
/// ```
///
/// with R̄, t̄ the means: the same as Σ(Rᵢ − R̄)ᵀ(Rᵢ − R̄)·x = −Σ(Rᵢ − R̄)ᵀ(tᵢ − t̄).
/// Translations are taken relative to a reference `t0` (one of the poses) so that the
/// sums carry the spread of the poses, not their distance from the tracker (1 m and more),
/// which keeps M and c free of cancellation.
#[derive(Debug, Clone, Copy)]
struct Normal {
    n: f64,
    t0: Vector3<f64>,
    sum_r: Matrix3<f64>,
    sum_t: Vector3<f64>,
    sum_rt_t: Vector3<f64>,
}

impl Normal {
    fn new(t0: Vector3<f64>) -> Self {
        Self {
            n: 0.0,
            t0,
            sum_r: Matrix3::zeros(),
            sum_t: Vector3::zeros(),
            sum_rt_t: Vector3::zeros(),
        }
    }

    /// Adds one pose's rows.
    #[cfg(test)]
    fn add(&mut self, r: &Matrix3<f64>, t: &Vector3<f64>) {
        let t = t - self.t0;
        self.add_terms(r, &t, &r.tr_mul(&t));
    }

    /// Adds one pose's rows from Rᵢ, tᵢ − t0 and Rᵢᵀ(tᵢ − t0).
    #[inline(always)]
    fn add_terms(&mut self, r: &Matrix3<f64>, t: &Vector3<f64>, rt_t: &Vector3<f64>) {
        self.n += 1.0;
        self.sum_r += r;
        self.sum_t += t;
        self.sum_rt_t += rt_t;
    }

    /// Removes one pose's rows: the same roundings as adding them times −1 (negation is
    /// exact), so a refit after a rejection is the accumulation without that pose up to
    /// the sums' rounding.
    fn remove(&mut self, r: &Matrix3<f64>, t: &Vector3<f64>) {
        let t = t - self.t0;
        self.n -= 1.0;
        self.sum_r -= r;
        self.sum_t -= t;
        self.sum_rt_t -= r.tr_mul(&t);
    }

    /// Whether every sum is finite (a non-finite pose makes some sum non-finite).
    fn is_finite(&self) -> bool {
        self.sum_r
            .iter()
            .chain(self.sum_t.iter())
            .chain(self.sum_rt_t.iter())
            .all(|v| v.is_finite())
    }

    /// Solves (2): the tip in I and the pivot in K.
    fn solve(&self) -> Result<(Vector3<f64>, Point3<f64>)> {
        let n = self.n;
        let r_mean = self.sum_r / n;
        let t_mean = self.sum_t / n;
        let m = (Matrix3::identity() - r_mean.tr_mul(&r_mean)) * n;
        // Symmetrise the rounding away: M is symmetric by construction.
        let m = (m + m.transpose()) * 0.5;
        let c = -(self.sum_rt_t - r_mean.tr_mul(&t_mean) * n);
        let eig = m.symmetric_eigen();
        let (min, max) = (eig.eigenvalues.min(), eig.eigenvalues.max());
        if max.is_nan() || max <= 0.0 || min < 1e-9 * max {
            return Err(CoreError::Degenerate(
                "pivot poses do not determine the tip: rotations about one axis only (or none)"
                    .into(),
            ));
        }
        let v = eig.eigenvectors;
        let x = v * (v.tr_mul(&c)).component_div(&eig.eigenvalues);
        let p = r_mean * x + t_mean + self.t0;
        Ok((x, Point3::from(p)))
    }
}

fn median(v: &mut [f64]) -> f64 {
    let n = v.len();
    let (below, mid, _) = v.select_nth_unstable_by(n / 2, f64::total_cmp);
    let upper = *mid;
    if n % 2 == 1 {
        upper
    } else {
        0.5 * (below.iter().copied().fold(f64::NEG_INFINITY, f64::max) + upper)
    }
}

/// Largest rotation angle (rad) between the first pose and any other (SlicerIGT's
/// "maximum orientation difference"): the angle between unit quaternions is 2·acos|q₀·qᵢ|,
/// so only the smallest |q₀·qᵢ| needs an acos. 0 for no poses.
pub fn orientation_spread<'a>(mut poses: impl Iterator<Item = &'a Pose>) -> f64 {
    let Some(first) = poses.next() else {
        return 0.0;
    };
    let q0 = first.iso.rotation.coords;
    // The minimum in four running lanes (min is exact, so the order does not matter):
    // one dependent chain of `minsd` would bound the loop by its latency.
    let mut lanes = [1.0f64; 4];
    for (k, p) in poses.enumerate() {
        let d = q0.dot(&p.iso.rotation.coords).abs();
        lanes[k % 4] = lanes[k % 4].min(d);
    }
    let min_dot = lanes.iter().copied().fold(1.0, f64::min);
    2.0 * min_dot.clamp(0.0, 1.0).acos()
}

/// Refuses a tool-calibration pose set with fewer than `needed` poses or a non-finite value.
pub(crate) fn check_pose_set(k_t_i: &[Pose], needed: usize) -> Result<()> {
    if k_t_i.len() < needed {
        return Err(CoreError::TooFew {
            what: "poses",
            needed,
            got: k_t_i.len(),
        });
    }
    // v·0 is 0 for a finite v and NaN otherwise: one sum per pose tells them apart, where
    // a chained iterator over its seven values costs a quarter of a calibration.
    let finite = k_t_i.iter().all(|p| {
        let (q, t) = (&p.iso.rotation.coords, &p.iso.translation.vector);
        let zero =
            (q.x * 0.0 + q.y * 0.0) + (q.z * 0.0 + q.w * 0.0) + (t.x * 0.0 + t.y * 0.0 + t.z * 0.0);
        zero == 0.0
    });
    if finite {
        Ok(())
    } else {
        Err(CoreError::NonFinite { what: "poses" })
    }
}

/// Four poses, one a lane (a last block of fewer poses padded with copies of its last):
/// the rotation matrix's entries row by row, each as nalgebra's
/// `UnitQuaternion::to_rotation_matrix` forms it, and the translation. The passes over the
/// poses then compute four of them a step, one a vector lane.
#[derive(Debug, Clone, Copy)]
struct Block {
    r: [[f64; 4]; 9],
    t: [[f64; 4]; 3],
}

impl Block {
    /// The block of four poses, and |q₀·qᵢ| of each as `Vector4::dot` forms it.
    #[inline(always)]
    fn new(poses: &[Pose; 4], q0: &Vector4<f64>) -> (Self, [f64; 4]) {
        let q = |c: usize| {
            let q = |l: usize| poses[l].iso.rotation.coords[c];
            [q(0), q(1), q(2), q(3)]
        };
        let t = |c: usize| {
            let t = |l: usize| poses[l].iso.translation.vector[c];
            [t(0), t(1), t(2), t(3)]
        };
        let (qi, qj, qk, qw) = (q(0), q(1), q(2), q(3));
        let (mut r, mut dots) = ([[0.0; 4]; 9], [0.0; 4]);
        for l in 0..4 {
            let (i, j, k, w) = (qi[l], qj[l], qk[l], qw[l]);
            let (ww, ii, jj, kk) = (w * w, i * i, j * j, k * k);
            let (ij, wk, wj) = (i * j * 2.0, w * k * 2.0, w * j * 2.0);
            let (ik, jk, wi) = (i * k * 2.0, j * k * 2.0, w * i * 2.0);
            r[0][l] = ww + ii - jj - kk;
            r[1][l] = ij - wk;
            r[2][l] = wj + ik;
            r[3][l] = wk + ij;
            r[4][l] = ww - ii + jj - kk;
            r[5][l] = jk - wi;
            r[6][l] = ik - wj;
            r[7][l] = wi + jk;
            r[8][l] = ww - ii - jj + kk;
            dots[l] = ((q0[0] * i + q0[2] * k) + (q0[1] * j + q0[3] * w)).abs();
        }
        (
            Self {
                r,
                t: [t(0), t(1), t(2)],
            },
            dots,
        )
    }

    /// Lane `l`'s rotation matrix and translation.
    #[inline(always)]
    fn pose(&self, l: usize) -> (Matrix3<f64>, Vector3<f64>) {
        let r = |e: usize| self.r[e][l];
        (
            Matrix3::new(r(0), r(1), r(2), r(3), r(4), r(5), r(6), r(7), r(8)),
            Vector3::new(self.t[0][l], self.t[1][l], self.t[2][l]),
        )
    }

    /// Each lane's tᵢ − t0 and Rᵢᵀ(tᵢ − t0), as `Normal::add` forms them (`tr_mul`: the
    /// dot of column i with the vector, (a₀b₀ + a₁b₁) + a₂b₂).
    #[inline(always)]
    fn normal_terms(&self, t0: &Vector3<f64>) -> ([[f64; 4]; 3], [[f64; 4]; 3]) {
        let (mut tt, mut rt) = ([[0.0; 4]; 3], [[0.0; 4]; 3]);
        for l in 0..4 {
            let d = [
                self.t[0][l] - t0[0],
                self.t[1][l] - t0[1],
                self.t[2][l] - t0[2],
            ];
            for c in 0..3 {
                tt[c][l] = d[c];
                rt[c][l] = self.r[c][l] * d[0] + self.r[3 + c][l] * d[1] + self.r[6 + c][l] * d[2];
            }
        }
        (tt, rt)
    }

    /// Each lane's squared distance ‖Rᵢ·x + tᵢ − p‖², as nalgebra forms
    /// `(r * x + t - p).norm_squared()` (R·x column by column, as gemv does).
    #[inline(always)]
    fn squared_distances(&self, x: &Vector3<f64>, p: &Point3<f64>) -> [f64; 4] {
        let mut d = [0.0; 4];
        for (l, d) in d.iter_mut().enumerate() {
            let v = |i: usize| {
                let rx = self.r[3 * i][l] * x[0]
                    + self.r[3 * i + 1][l] * x[1]
                    + self.r[3 * i + 2][l] * x[2];
                rx + self.t[i][l] - p[i]
            };
            let v = [v(0), v(1), v(2)];
            *d = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
        }
        d
    }
}

/// [`Block::new`] for AVX2 by hand: the four quaternions and translations loaded pose by
/// pose and transposed (a lane a pose), then every entry and dot one vector operation in
/// the order [`Block::new`] forms it for one pose; no fused multiply–add.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
fn block_avx2(poses: &[Pose; 4], q0: &Vector4<f64>) -> (Block, [f64; 4]) {
    use std::arch::x86_64::{
        __m256d, _mm_cvtsd_f64, _mm_unpackhi_pd, _mm256_add_pd, _mm256_andnot_pd,
        _mm256_castpd256_pd128, _mm256_extractf128_pd, _mm256_mul_pd, _mm256_permute2f128_pd,
        _mm256_set1_pd, _mm256_setr_pd, _mm256_sub_pd, _mm256_unpackhi_pd, _mm256_unpacklo_pd,
    };
    // Four rows (a pose each) into four columns (a coordinate each).
    let transpose = |a: [__m256d; 4]| {
        let (t0, t1) = (
            _mm256_unpacklo_pd(a[0], a[1]),
            _mm256_unpackhi_pd(a[0], a[1]),
        );
        let (t2, t3) = (
            _mm256_unpacklo_pd(a[2], a[3]),
            _mm256_unpackhi_pd(a[2], a[3]),
        );
        [
            _mm256_permute2f128_pd::<0x20>(t0, t2),
            _mm256_permute2f128_pd::<0x20>(t1, t3),
            _mm256_permute2f128_pd::<0x31>(t0, t2),
            _mm256_permute2f128_pd::<0x31>(t1, t3),
        ]
    };
    let lanes = |v: __m256d| {
        let (lo, hi) = (_mm256_castpd256_pd128(v), _mm256_extractf128_pd::<1>(v));
        [
            _mm_cvtsd_f64(lo),
            _mm_cvtsd_f64(_mm_unpackhi_pd(lo, lo)),
            _mm_cvtsd_f64(hi),
            _mm_cvtsd_f64(_mm_unpackhi_pd(hi, hi)),
        ]
    };
    let q = |l: usize| {
        let c = &poses[l].iso.rotation.coords;
        _mm256_setr_pd(c[0], c[1], c[2], c[3])
    };
    let t = |l: usize| {
        let v = &poses[l].iso.translation.vector;
        _mm256_setr_pd(v[0], v[1], v[2], v[2])
    };
    let [i, j, k, w] = transpose([q(0), q(1), q(2), q(3)]);
    let [tx, ty, tz, _] = transpose([t(0), t(1), t(2), t(3)]);
    let two = _mm256_set1_pd(2.0);
    let (mul, add, sub) = (_mm256_mul_pd, _mm256_add_pd, _mm256_sub_pd);
    let (ww, ii, jj, kk) = (mul(w, w), mul(i, i), mul(j, j), mul(k, k));
    let (ij, wk, wj) = (
        mul(mul(i, j), two),
        mul(mul(w, k), two),
        mul(mul(w, j), two),
    );
    let (ik, jk, wi) = (
        mul(mul(i, k), two),
        mul(mul(j, k), two),
        mul(mul(w, i), two),
    );
    let r = [
        sub(sub(add(ww, ii), jj), kk),
        sub(ij, wk),
        add(wj, ik),
        add(wk, ij),
        sub(add(sub(ww, ii), jj), kk),
        sub(jk, wi),
        sub(ik, wj),
        add(wi, jk),
        add(sub(sub(ww, ii), jj), kk),
    ];
    let b = |c: usize| _mm256_set1_pd(q0[c]);
    let dot = add(
        add(mul(b(0), i), mul(b(2), k)),
        add(mul(b(1), j), mul(b(3), w)),
    );
    let dots = _mm256_andnot_pd(_mm256_set1_pd(-0.0), dot);
    (
        Block {
            r: r.map(lanes),
            t: [lanes(tx), lanes(ty), lanes(tz)],
        },
        lanes(dots),
    )
}

/// What one pass over the distances finds: the worst kept pose, and the sums of the kept
/// distances and of their squares (in input order).
struct DistancePass {
    /// Index and distance of the kept pose farthest from the pivot (the last of equals).
    worst: Option<(usize, f64)>,
    sum: f64,
    sum_sq: f64,
}

/// ‖Rᵢ·x + tᵢ − p‖ for every pose into `out` (cleared first), a [`Block`] at a time so that
/// the square roots are taken two (AVX2: four) to a vector instruction; then, over the kept
/// poses (`rejected`: ascending indices of the others), the worst one and the two sums.
#[inline(always)]
fn distance_pass(
    blocks: &[Block],
    count: usize,
    x: &Vector3<f64>,
    p: &Point3<f64>,
    rejected: &[usize],
    out: &mut Vec<f64>,
) -> DistancePass {
    out.clear();
    for (b, block) in blocks.iter().enumerate() {
        let mut d = block.squared_distances(x, p);
        for d in &mut d {
            *d = d.sqrt();
        }
        out.extend_from_slice(&d[..(count - 4 * b).min(4)]);
    }
    let mut pass = DistancePass {
        worst: None,
        sum: 0.0,
        sum_sq: 0.0,
    };
    let mut next_rejected = rejected.iter().copied().peekable();
    for (i, &d) in out.iter().enumerate() {
        if next_rejected.next_if_eq(&i).is_some() {
            continue;
        }
        if pass.worst.is_none_or(|(_, w)| d.total_cmp(&w).is_ge()) {
            pass.worst = Some((i, d));
        }
        pass.sum += d;
        pass.sum_sq += d * d;
    }
    pass
}

avx2_kernel!(
    /// Pivot calibration from tracked marker poses K_T_I with the tip resting in one divot,
    /// solved from the accumulated 6×6 normal equations ((1), (2) at `Normal`; Yaniv 2015's
    /// algebraic one-step method). One pass over the poses builds the rotation matrices in
    /// blocks of four poses (a vector lane a pose) with the orientation spread, one over the
    /// blocks the normal equations (their sums' finiteness is the input check), one more the
    /// distances with the worst pose and the kept RMS and mean; a rejected pose is subtracted
    /// in O(1), the spread recomputed only then. Every result is bit for bit that of the
    /// solver with separate passes (kept in the tests).
    ///
    /// Outliers: fit all poses, then repeatedly drop the single worst pose while its distance
    /// exceeds max(floor, factor × median distance) and refit (one at a time, so one gross
    /// outlier cannot mask the rest). Gates, in order: too few poses → `TooFew`; no rotation
    /// about two axes → `Degenerate`; too many outliers, too little spread or too large an
    /// RMS → `Refused` with the reason.
    ///
    /// Where the CPU has AVX2 the body runs compiled for it, the blocks built by hand
    /// (`block_avx2`).
    pub fn calibrate_pivot = calibrate_pivot_portable or calibrate_pivot_avx2(
        k_t_i: &[Pose],
        settings: &PivotSettings,
    ) -> Result<PivotCalibration>
);

/// [`calibrate_pivot`] as built for the target.
fn calibrate_pivot_portable(k_t_i: &[Pose], settings: &PivotSettings) -> Result<PivotCalibration> {
    calibrate_pivot_with(k_t_i, settings, Block::new)
}

/// [`calibrate_pivot`] compiled for AVX2, its blocks built by [`block_avx2`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn calibrate_pivot_avx2(k_t_i: &[Pose], settings: &PivotSettings) -> Result<PivotCalibration> {
    calibrate_pivot_with(k_t_i, settings, |poses, q0| block_avx2(poses, q0))
}

/// [`calibrate_pivot`]'s body, its blocks built by `block`.
#[inline(always)]
fn calibrate_pivot_with(
    k_t_i: &[Pose],
    settings: &PivotSettings,
    block: impl Fn(&[Pose; 4], &Vector4<f64>) -> (Block, [f64; 4]),
) -> Result<PivotCalibration> {
    let needed = settings.min_poses.max(2);
    let Some(first) = k_t_i.first().filter(|_| k_t_i.len() >= needed) else {
        return Err(CoreError::TooFew {
            what: "poses",
            needed,
            got: k_t_i.len(),
        });
    };
    let q0 = first.iso.rotation.coords;
    let mut normal = Normal::new(first.translation());
    // |q₀·qᵢ| for the spread of all poses but the first, the minimum in four running lanes
    // (min is exact, so the order does not matter), as in `orientation_spread`.
    let mut lanes = [1.0f64; 4];
    let count = k_t_i.len();
    let mut blocks = Vec::with_capacity(count.div_ceil(4));
    let (chunks, tail) = k_t_i.as_chunks::<4>();
    // The last poses padded with copies of the last (whose dot is then counted again).
    let padded = tail
        .last()
        .map(|last| [0, 1, 2, 3].map(|l| *tail.get(l).unwrap_or(last)));
    for (b, chunk) in chunks.iter().chain(&padded).enumerate() {
        let (block, mut dots) = block(chunk, &q0);
        if b == 0 {
            // The first pose is the reference (1 is the lanes' start: it changes no minimum).
            dots[0] = 1.0;
        }
        for (lane, dot) in lanes.iter_mut().zip(dots) {
            // As f64::min, which keeps the lane on NaN (the sums below catch a NaN).
            if dot < *lane {
                *lane = dot;
            }
        }
        blocks.push(block);
    }
    // The sums in a loop of their own: beside the rotation's construction they were kept
    // in memory (too few vector registers), a store-to-load chain per pose. Each block's
    // tᵢ − t0 and Rᵢᵀ(tᵢ − t0) a lane each, then the poses' terms added in input order.
    for (b, block) in blocks.iter().enumerate() {
        let (tt, rt) = block.normal_terms(&normal.t0);
        for l in 0..(count - 4 * b).min(4) {
            let (r, _) = block.pose(l);
            let t = Vector3::new(tt[0][l], tt[1][l], tt[2][l]);
            normal.add_terms(&r, &t, &Vector3::new(rt[0][l], rt[1][l], rt[2][l]));
        }
    }
    // Every value of every pose enters a sum: finite sums mean finite poses (if not, the
    // check says which error, as it would have before the pass).
    if !normal.is_finite() {
        check_pose_set(k_t_i, needed)?;
    }
    let max_rejected = (settings.max_outlier_fraction * k_t_i.len() as f64).floor() as usize;
    let (mut x, mut p) = normal.solve()?;
    let mut d = Vec::with_capacity(count);
    let mut rejected: Vec<usize> = Vec::new();
    let mut kept = Vec::new();
    let pass = loop {
        let pass = distance_pass(&blocks, count, &x, &p, &rejected, &mut d);
        // The threshold is never below the floor: below it no pose is an outlier, and
        // the median is not needed.
        let Some((i, dist)) = pass.worst.filter(|w| w.1 > settings.outlier_floor_mm) else {
            break pass;
        };
        kept.clear();
        let mut next_rejected = rejected.iter().copied().peekable();
        kept.extend(
            d.iter()
                .enumerate()
                .filter(|(j, _)| next_rejected.next_if_eq(j).is_none())
                .map(|(_, &v)| v),
        );
        let threshold =
            (settings.outlier_factor * median(&mut kept)).max(settings.outlier_floor_mm);
        if dist <= threshold {
            break pass;
        }
        if rejected.len() + 1 > max_rejected {
            return Err(CoreError::Refused(format!(
                "more than {:.0} % of the pivot poses are outliers (> {threshold:.3} mm)",
                settings.max_outlier_fraction * 100.0
            )));
        }
        let at = rejected.partition_point(|&j| j < i);
        rejected.insert(at, i);
        let keep = k_t_i.len() - rejected.len();
        if keep < needed {
            return Err(CoreError::TooFew {
                what: "poses after outlier rejection",
                needed,
                got: keep,
            });
        }
        let (r, t) = blocks[i / 4].pose(i % 4);
        normal.remove(&r, &t);
        (x, p) = normal.solve()?;
    };
    let n = (k_t_i.len() - rejected.len()) as f64;
    let rms_distance = (pass.sum_sq / n).sqrt();
    let mean_distance = pass.sum / n;
    let spread_rad = if rejected.is_empty() {
        let min_dot = lanes.iter().copied().fold(1.0, f64::min);
        2.0 * min_dot.clamp(0.0, 1.0).acos()
    } else {
        let mut next_rejected = rejected.iter().copied().peekable();
        orientation_spread(
            k_t_i
                .iter()
                .enumerate()
                .filter(|(i, _)| next_rejected.next_if_eq(i).is_none())
                .map(|(_, pose)| pose),
        )
    };
    gate(spread_rad, rms_distance, settings)?;
    Ok(PivotCalibration {
        tip_in_marker: x,
        pivot_in_tracker: p,
        distances: d,
        rms_distance,
        mean_distance,
        outliers: rejected,
        spread_rad,
    })
}

/// The calibration's acceptance: enough orientation spread, a small enough RMS.
fn gate(spread_rad: f64, rms_distance: f64, settings: &PivotSettings) -> Result<()> {
    if spread_rad < settings.min_spread_rad {
        return Err(CoreError::Refused(format!(
            "orientation spread {:.1}° is below {:.1}°: rock the tool further",
            spread_rad.to_degrees(),
            settings.min_spread_rad.to_degrees()
        )));
    }
    if rms_distance > settings.max_rms_mm {
        return Err(CoreError::Refused(format!(
            "pivot RMS {rms_distance:.3} mm exceeds {:.3} mm",
            settings.max_rms_mm
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Rotation3, UnitQuaternion};

    /// Poses K_T_I of a tool whose tip (in I) rests at `pivot` (in K), rocked on a cone.
    fn rocking(
        tip: Vector3<f64>,
        pivot: Vector3<f64>,
        n: usize,
        tilt_deg: f64,
        spin_step: f64,
    ) -> Vec<Pose> {
        (0..n)
            .map(|i| {
                let phi = i as f64 / n as f64 * std::f64::consts::TAU;
                let axis = Vector3::new(phi.cos(), phi.sin(), 0.0);
                let spin = Rotation3::from_axis_angle(&Vector3::z_axis(), spin_step * i as f64);
                let rot =
                    Rotation3::new(axis * tilt_deg.to_radians() * (0.5 + (i % 3) as f64 / 4.0))
                        * spin;
                let t = pivot - rot * tip;
                Pose::from(Isometry3::from_parts(
                    t.into(),
                    UnitQuaternion::from_rotation_matrix(&rot),
                ))
            })
            .collect()
    }

    /// `calibrate_pivot` before the fused passes (kept to check the new one against, bit
    /// for bit): a pass each for the rotation matrices, the distances, the kept sums and
    /// the orientation spread.
    fn reference_calibrate_pivot(
        k_t_i: &[Pose],
        settings: &PivotSettings,
    ) -> Result<PivotCalibration> {
        let needed = settings.min_poses.max(2);
        check_pose_set(k_t_i, needed)?;
        let poses: Vec<(Matrix3<f64>, Vector3<f64>)> = k_t_i
            .iter()
            .map(|p| (p.rotation_matrix(), p.translation()))
            .collect();
        let mut normal = Normal::new(poses[0].1);
        for (r, t) in &poses {
            normal.add(r, t);
        }
        let mut keep: Vec<usize> = (0..k_t_i.len()).collect();
        let max_rejected = (settings.max_outlier_fraction * k_t_i.len() as f64).floor() as usize;
        let (mut x, mut p) = normal.solve()?;
        let mut d = Vec::with_capacity(poses.len());
        let mut kept = Vec::with_capacity(poses.len());
        loop {
            distances_into(&poses, &x, &p, &mut d);
            let worst = keep
                .iter()
                .enumerate()
                .max_by(|a, b| d[*a.1].total_cmp(&d[*b.1]))
                .map(|(k, &i)| (k, i, d[i]));
            // The threshold is never below the floor: below it no pose is an outlier, and
            // the median is not needed.
            let Some((k, i, dist)) = worst.filter(|w| w.2 > settings.outlier_floor_mm) else {
                break;
            };
            kept.clear();
            kept.extend(keep.iter().map(|&j| d[j]));
            let threshold =
                (settings.outlier_factor * median(&mut kept)).max(settings.outlier_floor_mm);
            if dist <= threshold {
                break;
            }
            if k_t_i.len() - keep.len() + 1 > max_rejected {
                return Err(CoreError::Refused(format!(
                    "more than {:.0} % of the pivot poses are outliers (> {threshold:.3} mm)",
                    settings.max_outlier_fraction * 100.0
                )));
            }
            keep.remove(k);
            if keep.len() < needed {
                return Err(CoreError::TooFew {
                    what: "poses after outlier rejection",
                    needed,
                    got: keep.len(),
                });
            }
            let (r, t) = &poses[i];
            normal.remove(r, t);
            (x, p) = normal.solve()?;
        }
        let n = keep.len() as f64;
        let rms_distance = (keep.iter().map(|&i| d[i] * d[i]).sum::<f64>() / n).sqrt();
        let mean_distance = keep.iter().map(|&i| d[i]).sum::<f64>() / n;
        let spread_rad = orientation_spread(keep.iter().map(|&i| &k_t_i[i]));
        gate(spread_rad, rms_distance, settings)?;
        let mut kept_mask = vec![false; k_t_i.len()];
        for &i in &keep {
            kept_mask[i] = true;
        }
        let outliers: Vec<usize> = (0..k_t_i.len()).filter(|&i| !kept_mask[i]).collect();
        Ok(PivotCalibration {
            tip_in_marker: x,
            pivot_in_tracker: p,
            distances: d,
            rms_distance,
            mean_distance,
            outliers,
            spread_rad,
        })
    }

    /// ‖Rᵢ·x + tᵢ − p‖ for every pose, into `out` (cleared first).
    fn distances_into(
        poses: &[(Matrix3<f64>, Vector3<f64>)],
        x: &Vector3<f64>,
        p: &Point3<f64>,
        out: &mut Vec<f64>,
    ) {
        out.clear();
        out.extend(poses.iter().map(|(r, t)| (r * x + t - p.coords).norm()));
    }

    /// The solver before the normal equations: Schur complement by a second pass over
    /// centred rotations and translations (kept to check the new one against).
    fn reference_solve(poses: &[Pose], keep: &[usize]) -> (Vector3<f64>, Point3<f64>) {
        let rs: Vec<Matrix3<f64>> = poses.iter().map(Pose::rotation_matrix).collect();
        let ts: Vec<Vector3<f64>> = poses.iter().map(Pose::translation).collect();
        let n = keep.len() as f64;
        let r_mean = keep.iter().fold(Matrix3::zeros(), |a, &i| a + rs[i]) / n;
        let t_mean = keep.iter().fold(Vector3::zeros(), |a, &i| a + ts[i]) / n;
        let mut m = Matrix3::zeros();
        let mut b = Vector3::zeros();
        for &i in keep {
            let dr = rs[i] - r_mean;
            m += dr.transpose() * dr;
            b -= dr.transpose() * (ts[i] - t_mean);
        }
        let x = m.try_inverse().unwrap() * b;
        (x, Point3::from(r_mean * x + t_mean))
    }

    /// The bench's 1000 poses: tip (2, −3, 140), pivot 1.2 m away, 0.05 mm wobble.
    fn bench_poses() -> Vec<Pose> {
        let tip = Vector3::new(2.0, -3.0, 140.0);
        let pivot = Vector3::new(100.0, 50.0, -1200.0);
        (0..1000)
            .map(|i| {
                let phi = i as f64 * 0.37;
                let axis = Vector3::new(phi.cos(), phi.sin(), 0.0);
                let rot = Rotation3::new(axis * (0.2 + 0.3 * ((i % 7) as f64 / 7.0)));
                let t = pivot - rot * tip
                    + Vector3::new((i as f64).sin(), (i as f64 * 1.3).cos(), 0.0) * 0.05;
                Pose::from(Isometry3::from_parts(
                    t.into(),
                    UnitQuaternion::from_rotation_matrix(&rot),
                ))
            })
            .collect()
    }

    #[test]
    fn normal_equations_agree_with_the_two_pass_solver() {
        let mut with_outliers = rocking(
            Vector3::new(0.0, 10.0, 120.0),
            Vector3::new(10.0, 20.0, 30.0),
            40,
            25.0,
            0.3,
        );
        for i in [3, 17, 29] {
            with_outliers[i] =
                Pose::from_translation(Vector3::new(20.0, 0.0, 0.0)) * with_outliers[i];
        }
        let sets = [
            rocking(
                Vector3::new(5.0, -3.0, 150.0),
                Vector3::new(100.0, 200.0, -1500.0),
                40,
                30.0,
                0.3,
            ),
            with_outliers,
            bench_poses(),
        ];
        for poses in &sets {
            let cal = calibrate_pivot(poses, &PivotSettings::default()).unwrap();
            let keep: Vec<usize> = (0..poses.len())
                .filter(|i| !cal.outliers.contains(i))
                .collect();
            let (x, p) = reference_solve(poses, &keep);
            assert!(
                (cal.tip_in_marker - x).norm() < 1e-9,
                "{}",
                (cal.tip_in_marker - x).norm()
            );
            assert!((cal.pivot_in_tracker - p).norm() < 1e-9);
            // Downdating after removals agrees with a fresh accumulation too.
            let mut fresh = Normal::new(poses[keep[0]].translation());
            for &i in &keep {
                fresh.add(&poses[i].rotation_matrix(), &poses[i].translation());
            }
            let (x2, p2) = fresh.solve().unwrap();
            assert!((x2 - x).norm() < 1e-9 && (p2 - p).norm() < 1e-9);
        }
    }

    #[test]
    fn avx2_blocks_are_the_portable_blocks_bit_for_bit() {
        use rand::{RngExt, SeedableRng};
        assert!(
            crate::simd::has_avx2(),
            "this machine runs the baseline build only: the test compares nothing"
        );
        let mut rng = crate::seeded::SeededRng::seed_from_u64(8);
        let bits = |(b, d): (Block, [f64; 4])| {
            b.r.iter()
                .chain(&b.t)
                .chain([&d])
                .flatten()
                .map(|v| v.to_bits())
                .collect::<Vec<_>>()
        };
        for _ in 0..20_000 {
            let mut pose = || {
                let axis =
                    Vector3::new(rng.random(), rng.random(), rng.random()) - Vector3::repeat(0.5);
                let t = Vector3::new(rng.random(), rng.random(), rng.random()) * 3000.0;
                Pose::from(Isometry3::new(t, axis * 6.0))
            };
            let poses = [pose(), pose(), pose(), pose()];
            let q0 = pose().iso.rotation.coords;
            // SAFETY: the CPU has AVX2, asserted above.
            let avx2 = unsafe { block_avx2(&poses, &q0) };
            assert_eq!(bits(avx2), bits(Block::new(&poses, &q0)));
        }
    }

    #[test]
    fn fused_passes_agree_bit_for_bit_with_the_reference() {
        use rand::{RngExt, SeedableRng};
        // `calibrate_pivot` runs its AVX2 build here (the hand-written blocks); it is
        // compared with the reference and with the baseline build.
        assert!(
            crate::simd::has_avx2(),
            "this machine runs the baseline build only: the test compares nothing"
        );
        let mut rng = crate::seeded::SeededRng::seed_from_u64(21);
        let mut sets = vec![bench_poses(), Vec::new()];
        for trial in 0..60 {
            let n = 4 + trial * 7 % 90;
            let tip = Vector3::new(
                rng.random(),
                rng.random(),
                100.0 + rng.random::<f64>() * 50.0,
            );
            let pivot = Vector3::new(rng.random(), rng.random(), rng.random()) * 1500.0;
            let tilt = [3.0, 10.0, 20.0, 35.0][trial % 4];
            let mut poses = rocking(tip, pivot, n, tilt, 0.1 * (trial % 5) as f64);
            // Noise on every pose, gross outliers (the first pose among them) on some.
            for p in poses.iter_mut() {
                let e =
                    Vector3::new(rng.random(), rng.random(), rng.random()) - Vector3::repeat(0.5);
                *p = Pose::from_translation(e * [0.01, 0.2, 1.0][trial % 3]) * *p;
            }
            for _ in 0..trial % 6 {
                let i = if trial % 4 == 0 {
                    0
                } else {
                    rng.random_range(0..n)
                };
                poses[i] = Pose::from_translation(Vector3::new(
                    5.0 + 20.0 * rng.random::<f64>(),
                    0.0,
                    3.0,
                )) * poses[i];
            }
            sets.push(poses);
        }
        let mut nan = bench_poses();
        nan[500].iso.translation.vector.y = f64::NAN;
        sets.push(nan);
        sets.push(
            (0..10)
                .map(|i| {
                    Pose::from(Isometry3::new(
                        Vector3::zeros(),
                        Vector3::x() * 0.1 * i as f64,
                    ))
                })
                .collect(),
        );
        let (mut ok, mut refused) = (0, 0);
        for (k, poses) in sets.iter().enumerate() {
            for settings in [
                PivotSettings::default(),
                PivotSettings {
                    outlier_factor: 1.5,
                    max_outlier_fraction: 0.5,
                    ..PivotSettings::default()
                },
            ] {
                let a = format!("{:?}", calibrate_pivot(poses, &settings));
                let b = format!("{:?}", reference_calibrate_pivot(poses, &settings));
                assert_eq!(a, b, "set {k}");
                // The baseline build.
                let c = format!("{:?}", calibrate_pivot_portable(poses, &settings));
                assert_eq!(a, c, "set {k}");
                if a.starts_with("Ok") {
                    ok += 1;
                } else {
                    refused += 1;
                }
            }
        }
        assert!(ok > 20 && refused > 20, "{ok} {refused}");
    }

    #[test]
    fn recovers_tip_and_pivot() {
        let tip = Vector3::new(5.0, -3.0, 150.0);
        let pivot = Vector3::new(100.0, 200.0, -1500.0);
        let cal = calibrate_pivot(
            &rocking(tip, pivot, 40, 30.0, 0.3),
            &PivotSettings::default(),
        )
        .unwrap();
        assert!((cal.tip_in_marker - tip).norm() < 1e-8);
        assert!((cal.pivot_in_tracker.coords - pivot).norm() < 1e-8);
        assert!(cal.rms_distance < 1e-8 && cal.outliers.is_empty());
    }

    #[test]
    fn rejects_gross_outliers() {
        let tip = Vector3::new(0.0, 10.0, 120.0);
        let pivot = Vector3::new(10.0, 20.0, 30.0);
        let mut poses = rocking(tip, pivot, 40, 25.0, 0.3);
        for i in [3, 17, 29] {
            poses[i] = Pose::from_translation(Vector3::new(20.0, 0.0, 0.0)) * poses[i];
        }
        let cal = calibrate_pivot(&poses, &PivotSettings::default()).unwrap();
        assert_eq!(cal.outliers, vec![3, 17, 29]);
        assert!((cal.tip_in_marker - tip).norm() < 1e-8);
        assert!(cal.mean_distance <= cal.rms_distance + 1e-15);
    }

    #[test]
    fn gates() {
        let tip = Vector3::new(0.0, 0.0, 100.0);
        let narrow = rocking(tip, Vector3::zeros(), 20, 5.0, 0.0);
        assert!(matches!(
            calibrate_pivot(&narrow, &PivotSettings::default()),
            Err(CoreError::Refused(m)) if m.contains("spread")
        ));
        // Rotations about a single axis leave the tip's position along it undetermined.
        let one_axis: Vec<Pose> = (0..10)
            .map(|i| {
                Pose::from(Isometry3::new(
                    Vector3::zeros(),
                    Vector3::x() * 0.1 * i as f64,
                ))
            })
            .collect();
        assert!(matches!(
            calibrate_pivot(&one_axis, &PivotSettings::default()),
            Err(CoreError::Degenerate(_))
        ));
        assert!(matches!(
            calibrate_pivot(&narrow[..3], &PivotSettings::default()),
            Err(CoreError::TooFew { .. })
        ));
        // Large random-like errors on every pose: refused on RMS.
        let mut noisy = rocking(tip, Vector3::zeros(), 30, 30.0, 0.3);
        for (i, p) in noisy.iter_mut().enumerate() {
            let e = Vector3::new(
                (i as f64 * 1.7).sin(),
                (i as f64 * 2.3).cos(),
                (i as f64 * 0.9).sin(),
            );
            *p = Pose::from_translation(e * 3.0) * *p;
        }
        let strict = PivotSettings {
            outlier_factor: 100.0,
            ..PivotSettings::default()
        };
        assert!(matches!(
            calibrate_pivot(&noisy, &strict),
            Err(CoreError::Refused(m)) if m.contains("RMS")
        ));
    }
}
