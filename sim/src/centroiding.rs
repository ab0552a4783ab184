//! Blob centroiding on the pixel grid, after Alexander & Ng 1991, "Elimination of systematic
//! error in subpixel accuracy centroid estimation", Opt. Eng. 30(9): a sphere's image — a
//! limb-darkened disc blurred by the lens — is sampled by the sensor's pixels and quantised
//! to 8 bits; the camera keeps the pixels at or above its threshold plus a halo around them,
//! and the host centres the blob on their grey levels. That is the V100:R2's tracking mode in
//! Motive, "Precision mode" (pixels over the threshold and a two-pixel halo sent to the PC,
//! which computes the centroid; OptiTrack's "Camera Video Types" documentation; the on-camera
//! "Object mode" is not available on the V100:R2).
//!
//! The estimate's error depends on where the blob falls between pixel centres (the "S-curve"
//! or pixel locking of subpixel centroiding). It is the same in every frame of a marker that
//! stands still, so averaging 100 frames does not remove it, and it changes whenever the
//! marker moves by a fraction of a pixel: a tool placed on two fiducials gets two different
//! errors on each of its spheres. Nothing here is fitted: the error follows from the pixel
//! pitch (through the blob's radius in px), the lens blur, the exposure, the threshold and
//! the halo.
//!
//! The error is tabulated once per parameter set over the blob radius and the subpixel
//! position (16 × 16, periodic), and interpolated; tables are shared across trackers.

use crate::tracking_error::{TrackingError, check_positive};
use nalgebra::{Point2, Vector2};
use serde::{Deserialize, Serialize};
use std::sync::{Arc, Mutex, OnceLock};

/// Sensor and detection settings that shape a blob on the pixel grid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PixelParams {
    /// Model the pixel grid at all (false: a blob's centroid is its ideal centre, the
    /// error-budget study's "off" switch).
    pub enabled: bool,
    /// RMS radius of the lens' point spread function (px). Default 0.5 px: diffraction of an
    /// F1.6 lens at 850 nm (≈0.1 px), the aberrations of an M12 board lens (a few µm) and the
    /// defocus of a fixed-focus lens over the working depth (≈1.5 px blur circle at 1.4 m for a
    /// lens focused at its hyperfocal distance).
    pub psf_sigma_px: f64,
    /// Detection threshold as a fraction of full scale. Default 200/255, Motive's default
    /// camera threshold.
    pub threshold: f64,
    /// Grey level of a blob's centre as a fraction of full scale (values above 1 saturate).
    /// Default 1.0: exposure and LED power set so that a marker in the working volume just
    /// reaches full scale, the usual setup rule.
    pub peak: f64,
    /// Pixels kept around the above-threshold ones (px, 8-connected). Default 2: Motive's
    /// Precision mode; 0 keeps the above-threshold pixels only.
    pub halo_px: u32,
}

impl Default for PixelParams {
    fn default() -> Self {
        Self {
            enabled: true,
            psf_sigma_px: 0.5,
            threshold: 200.0 / 255.0,
            peak: 1.0,
            halo_px: 2,
        }
    }
}

impl PixelParams {
    /// Refuses a negative blur, a threshold outside (0, 1) and a non-positive peak.
    pub fn validate(&self) -> Result<(), TrackingError> {
        check_positive("psf_sigma_px", self.psf_sigma_px, false)?;
        check_positive("peak", self.peak, true)?;
        if !(self.threshold > 0.0 && self.threshold < 1.0) {
            return Err(TrackingError::InvalidParameter {
                name: "threshold",
                reason: format!("{} is not inside (0, 1)", self.threshold),
            });
        }
        Ok(())
    }
}

/// Smallest tabulated blob radius (px): smaller blobs use this one's error.
const R_MIN_PX: f64 = 0.75;
/// Largest tabulated blob radius (px); beyond it the error decays as 1/r.
const R_MAX_PX: f64 = 8.0;
/// Radius step of the table (px).
const R_STEP_PX: f64 = 0.125;
/// Subpixel samples per axis (periodic over one pixel).
const N_SUB: usize = 16;

/// Nodes and weights of the 9-point Gauss–Hermite rule for a standard normal variable.
const GH_NODES: [f64; 9] = [
    -4.512_745_863_399_783,
    -3.205_429_002_856_47,
    -2.076_847_978_677_83,
    -1.023_255_663_789_13,
    0.0,
    1.023_255_663_789_13,
    2.076_847_978_677_83,
    3.205_429_002_856_47,
    4.512_745_863_399_783,
];
const GH_WEIGHTS: [f64; 9] = [
    2.234_584_400_774_66e-5,
    2.789_141_321_231_77e-3,
    4.991_640_676_521_79e-2,
    2.440_975_028_949_39e-1,
    4.063_492_063_492_06e-1,
    2.440_975_028_949_39e-1,
    4.991_640_676_521_79e-2,
    2.789_141_321_231_77e-3,
    2.234_584_400_774_66e-5,
];

/// Cells of one radius step of the table: (sub-v, sub-u).
const SLICE: usize = N_SUB * N_SUB;

/// The centroid error of a blob over radius and subpixel position, for one parameter set.
/// Each radius step is rendered when a blob of that size is first looked up (a rig sees a
/// narrow range of radii); a cell's value does not depend on when, or whether, the others
/// were rendered.
#[derive(Debug, Clone)]
pub struct CentroidBias {
    /// Per radius step, (du, dv) per (sub-v, sub-u); NaN where the blob stays below the
    /// threshold.
    slices: Vec<OnceLock<Box<[[f32; 2]; SLICE]>>>,
    params: PixelParams,
}

impl CentroidBias {
    /// The centroid error of the kept pixels (threshold plus halo) for `params`, tabulated
    /// as it is used.
    pub fn new(params: &PixelParams) -> Self {
        let n_r = ((R_MAX_PX - R_MIN_PX) / R_STEP_PX).round() as usize + 1;
        Self {
            slices: (0..n_r).map(|_| OnceLock::new()).collect(),
            params: *params,
        }
    }

    /// The table's radius step `ir`, tabulated on first use.
    fn slice(&self, ir: usize) -> &[[f32; 2]; SLICE] {
        self.slices[ir].get_or_init(|| {
            let r = R_MIN_PX + ir as f64 * R_STEP_PX;
            let mut cells = Box::new([[f32::NAN; 2]; SLICE]);
            for iv in 0..N_SUB {
                for iu in 0..N_SUB {
                    if let Some(e) = render_error(r, sub(iu), sub(iv), &self.params) {
                        cells[iv * N_SUB + iu] = [e.x as f32, e.y as f32];
                    }
                }
            }
            cells
        })
    }

    /// The shared table of `params`, built on first use.
    pub fn shared(params: &PixelParams) -> Arc<Self> {
        static CACHE: Mutex<Vec<(PixelParams, Arc<CentroidBias>)>> = Mutex::new(Vec::new());
        let mut cache = navtwin_core::sync::lock(&CACHE);
        if let Some((_, t)) = cache.iter().find(|(p, _)| p == params) {
            return t.clone();
        }
        let t = Arc::new(Self::new(params));
        cache.push((*params, t.clone()));
        t
    }

    /// The centroid error (px) of a blob centred at `centre` with `radius_px`; `None` when the
    /// blob stays below the detection threshold (too faint or too small to be detected).
    pub fn error(&self, centre: &Point2<f64>, radius_px: f64) -> Option<Vector2<f64>> {
        if !(centre.x.is_finite() && centre.y.is_finite() && radius_px.is_finite()) {
            return None;
        }
        let (r, decay) = if radius_px > R_MAX_PX {
            (R_MAX_PX, R_MAX_PX / radius_px)
        } else {
            (radius_px.max(R_MIN_PX), 1.0)
        };
        // fr ∈ [0, 58] (r ∈ [R_MIN_PX, R_MAX_PX]) and pu, pv ∈ [0, N_SUB] (x − round(x) ∈
        // [−0.5, 0.5], exactly): for these the truncating casts are the floors.
        let fr = (r - R_MIN_PX) / R_STEP_PX;
        let ir = (fr as u32 as usize).min(self.slices.len() - 2);
        let wr = fr - ir as f64;
        // Subpixel position in table steps: sample k sits at k / N_SUB − 0.5 px.
        let pos = |x: f64| (x - round(x) + 0.5) * N_SUB as f64;
        let (pu, pv) = (pos(centre.x), pos(centre.y));
        let (iu, iv) = (pu as u32 as usize, pv as u32 as usize);
        let (wu, wv) = (pu - iu as f64, pv - iv as f64);
        let slices = [self.slice(ir), self.slice(ir + 1)];
        let cell = |dr: usize, dv: usize, du: usize| {
            slices[dr][((iv + dv) % N_SUB) * N_SUB + (iu + du) % N_SUB]
        };
        let weights = |w: f64| [(0, 1.0 - w), (1, w)];
        // Every weight is ≥ 0 and every cell finite or NaN (the blob below the threshold),
        // so a cell of weight 0 adds ±0 to a sum that is never −0 (it starts at +0, and
        // x + (−x) is +0): the sum over all eight is the sum over those of positive weight
        // to the last bit unless some cell is NaN. Only then are the weights looked at.
        let mut acc = Vector2::zeros();
        for (dr, w_r) in weights(wr) {
            for (dv, w_v) in weights(wv) {
                for (du, w_u) in weights(wu) {
                    let [eu, ev] = cell(dr, dv, du);
                    acc += Vector2::new(eu as f64, ev as f64) * (w_r * w_v * w_u);
                }
            }
        }
        if acc.x.is_nan() {
            acc = Vector2::zeros();
            for (dr, w_r) in weights(wr) {
                for (dv, w_v) in weights(wv) {
                    for (du, w_u) in weights(wu) {
                        let [eu, ev] = cell(dr, dv, du);
                        let w = w_r * w_v * w_u;
                        if w > 0.0 {
                            if eu.is_nan() {
                                return None;
                            }
                            acc += Vector2::new(eu as f64, ev as f64) * w;
                        }
                    }
                }
            }
        }
        Some(acc * decay)
    }
}

/// Below this magnitude an f64 may have a fractional part and fits an i64.
const TWO_52: f64 = 4_503_599_627_370_496.0;

/// `x.round()` (half away from zero) without the library call the baseline x86-64 target
/// makes for it (no SSE4.1 `roundsd`): the same value for every finite x; x − trunc(x) is
/// exact below 2⁵².
fn round(x: f64) -> f64 {
    if x.is_nan() || x.abs() >= TWO_52 {
        return x.round();
    }
    let t = x as i64 as f64;
    let frac = x - t;
    if frac >= 0.5 {
        t + 1.0
    } else if frac <= -0.5 {
        t - 1.0
    } else {
        t
    }
}

/// Subpixel offset of table sample `k` (px, in [−0.5, 0.5)).
fn sub(k: usize) -> f64 {
    k as f64 / N_SUB as f64 - 0.5
}

/// Renders a blob of radius `r` centred at (`fu`, `fv`) from the centre of pixel (0, 0) and
/// returns the error of the grey-level centroid over the kept pixels (at or above the
/// threshold, plus the halo); `None` when no pixel reaches the threshold.
fn render_error(r: f64, fu: f64, fv: f64, p: &PixelParams) -> Option<Vector2<f64>> {
    // The pixel's own square aperture adds its variance (1/12 px²) to the lens blur.
    let sigma = (p.psf_sigma_px * p.psf_sigma_px + 1.0 / 12.0).sqrt();
    let halo = p.halo_px as i32;
    let reach = (r + 4.0 * sigma).ceil() as i32 + 1 + halo;
    let side = (2 * reach + 1) as usize;
    let full_scale = 255.0;
    let threshold = (p.threshold * full_scale).round();
    let idx = |i: i32, j: i32| (j + reach) as usize * side + (i + reach) as usize;
    // Beyond r + σ·(largest node) every node of the blur falls outside the disc, so the
    // profile is exactly 0 there (a margin covers the rounding of the test): not evaluated,
    // unless a zero grey level reaches the threshold.
    let dark2 = (r + sigma * GH_NODES[8] + 1e-9).powi(2);
    // A pixel more than √dark2 + 1 from the centre along either axis is dark (that axis'
    // square alone exceeds dark2 by far more than a rounding): only the band of rows and
    // columns within it is scanned, and the test decides inside.
    let band = |f: f64| -> (i32, i32) {
        if threshold > 0.0 {
            let half = dark2.sqrt() + 1.0;
            let lo = ((f - half).floor() as i32).max(-reach);
            (lo, ((f + half).ceil() as i32).min(reach))
        } else {
            (-reach, reach)
        }
    };
    let ((i0, i1), (j0, j1)) = (band(fu), band(fv));
    let mut level = vec![0.0; side * side];
    let mut above = Vec::new();
    for j in j0..j1 + 1 {
        for i in i0..i1 + 1 {
            let d2 = (i as f64 - fu).powi(2) + (j as f64 - fv).powi(2);
            if d2 > dark2 && threshold > 0.0 {
                continue;
            }
            let d = d2.sqrt();
            let l = round(p.peak * blurred_profile(d, r, sigma) * full_scale).min(full_scale);
            level[idx(i, j)] = l;
            if l >= threshold {
                above.push((i, j));
            }
        }
    }
    kept_centroid_error(&level, &above, reach, halo, fu, fv)
}

/// The grey-level centroid's error over the kept pixels of a rendered blob: those at or
/// above the threshold (`above`) plus `halo` pixels around them, on the (2·`reach` + 1)²
/// grid `level` (row-major from (−reach, −reach)); `None` when no pixel reached it.
fn kept_centroid_error(
    level: &[f64],
    above: &[(i32, i32)],
    reach: i32,
    halo: i32,
    fu: f64,
    fv: f64,
) -> Option<Vector2<f64>> {
    if above.is_empty() {
        return None;
    }
    let side = (2 * reach + 1) as usize;
    let idx = |i: i32, j: i32| (j + reach) as usize * side + (i + reach) as usize;
    // Each halo is a square clipped to the grid, so the halos of a run of pixels in a row
    // (`above` is in row-major order) cover a run of each of their rows.
    let mut kept = vec![false; side * side];
    let mut k = 0;
    while k < above.len() {
        let (i0, j) = above[k];
        let mut i1 = i0;
        while above.get(k + 1) == Some(&(i1 + 1, j)) {
            (k, i1) = (k + 1, i1 + 1);
        }
        k += 1;
        let (a0, a1) = ((i0 - halo).max(-reach), (i1 + halo).min(reach));
        for b in (j - halo).max(-reach)..(j + halo).min(reach) + 1 {
            kept[idx(a0, b)..idx(a1, b) + 1].fill(true);
        }
    }
    let (mut w_sum, mut m) = (0.0, Vector2::zeros());
    for ((kept, level), j) in kept
        .chunks_exact(side)
        .zip(level.chunks_exact(side))
        .zip(-reach..)
    {
        for ((&kept, &w), i) in kept.iter().zip(level).zip(-reach..) {
            if kept {
                w_sum += w;
                m += Vector2::new(i as f64, j as f64) * w;
            }
        }
    }
    Some(m / w_sum - Vector2::new(fu, fv))
}

/// Grey level (fraction of the centre's) at distance `d` from the centre of a sphere's image
/// of radius `r`: the retro-reflector's return falls with the entrance angle as √(1 − ρ²), and
/// the edge is blurred radially by a Gaussian of `sigma`.
fn blurred_profile(d: f64, r: f64, sigma: f64) -> f64 {
    GH_NODES
        .iter()
        .zip(GH_WEIGHTS)
        .map(|(x, w)| {
            let rho = (d - sigma * x) / r;
            w * (1.0 - rho * rho).max(0.0).sqrt()
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rms_error(t: &CentroidBias, r: f64) -> f64 {
        let mut s = 0.0;
        let n = 40;
        for a in 0..n {
            for b in 0..n {
                let c = Point2::new(100.0 + a as f64 / n as f64, 50.0 + b as f64 / n as f64);
                s += t.error(&c, r).unwrap().norm_squared();
            }
        }
        (s / (n * n) as f64).sqrt()
    }

    /// The kept pixels' centroid before the halos were marked a run at a time, as the
    /// reference.
    fn kept_centroid_error_marking_each_halo_pixel(
        level: &[f64],
        above: &[(i32, i32)],
        reach: i32,
        halo: i32,
        fu: f64,
        fv: f64,
    ) -> Option<Vector2<f64>> {
        if above.is_empty() {
            return None;
        }
        let side = (2 * reach + 1) as usize;
        let idx = |i: i32, j: i32| (j + reach) as usize * side + (i + reach) as usize;
        let mut kept = vec![false; side * side];
        for &(i, j) in above {
            for dj in -halo..=halo {
                for di in -halo..=halo {
                    let (a, b) = (i + di, j + dj);
                    if a.abs() <= reach && b.abs() <= reach {
                        kept[idx(a, b)] = true;
                    }
                }
            }
        }
        let (mut w_sum, mut m) = (0.0, Vector2::zeros());
        for j in -reach..=reach {
            for i in -reach..=reach {
                if kept[idx(i, j)] {
                    let w = level[idx(i, j)];
                    w_sum += w;
                    m += Vector2::new(i as f64, j as f64) * w;
                }
            }
        }
        Some(m / w_sum - Vector2::new(fu, fv))
    }

    /// The rendering before dark pixels were skipped and halos marked a run at a time (every
    /// pixel evaluated with libm's rounding, each halo pixel marked alone), as the reference.
    fn render_error_every_pixel(r: f64, fu: f64, fv: f64, p: &PixelParams) -> Option<Vector2<f64>> {
        let sigma = (p.psf_sigma_px * p.psf_sigma_px + 1.0 / 12.0).sqrt();
        let halo = p.halo_px as i32;
        let reach = (r + 4.0 * sigma).ceil() as i32 + 1 + halo;
        let side = (2 * reach + 1) as usize;
        let full_scale = 255.0;
        let threshold = (p.threshold * full_scale).round();
        let idx = |i: i32, j: i32| (j + reach) as usize * side + (i + reach) as usize;
        let mut level = vec![0.0; side * side];
        let mut above = Vec::new();
        for j in -reach..=reach {
            for i in -reach..=reach {
                let d = ((i as f64 - fu).powi(2) + (j as f64 - fv).powi(2)).sqrt();
                let l = (p.peak * blurred_profile(d, r, sigma) * full_scale)
                    .round()
                    .min(full_scale);
                level[idx(i, j)] = l;
                if l >= threshold {
                    above.push((i, j));
                }
            }
        }
        kept_centroid_error_marking_each_halo_pixel(&level, &above, reach, halo, fu, fv)
    }

    #[test]
    fn the_rendering_is_the_reference_one_to_the_last_bit() {
        for p in [
            PixelParams::default(),
            PixelParams {
                halo_px: 0,
                ..PixelParams::default()
            },
            PixelParams {
                halo_px: 4,
                ..PixelParams::default()
            },
            PixelParams {
                peak: 0.5,
                ..PixelParams::default()
            },
            PixelParams {
                psf_sigma_px: 1.3,
                threshold: 0.001,
                ..PixelParams::default()
            },
        ] {
            for k in 0..1000 {
                let r = 0.5 + k as f64 * 0.00933;
                let (fu, fv) = ((k % 37) as f64 / 37.0 - 0.5, (k % 23) as f64 / 23.0 - 0.5);
                let a = render_error(r, fu, fv, &p).map(|v| (v.x.to_bits(), v.y.to_bits()));
                let b =
                    render_error_every_pixel(r, fu, fv, &p).map(|v| (v.x.to_bits(), v.y.to_bits()));
                assert_eq!(a, b, "{r} {fu} {fv} {p:?}");
            }
        }
    }

    #[test]
    fn round_is_the_library_one() {
        let mut x = -1e6_f64;
        let mut values = vec![
            0.5,
            -0.5,
            1.5,
            -2.5,
            0.499_999_999_999_999_94,
            -0.499_999_999_999_999_94,
            4_503_599_627_370_495.5,
            -4_503_599_627_370_495.5,
            1e300,
            -1e300,
            f64::INFINITY,
        ];
        while x < 1e6 {
            values.push(x);
            x += 0.123_456_789 * (1.0 + x.abs().sqrt());
        }
        for v in values {
            assert_eq!(round(v), v.round(), "round {v}");
        }
        assert!(round(f64::NAN).is_nan());
    }

    /// The table lookup before its floors became truncating casts (the library's floor), as
    /// the reference.
    fn error_with_library_floor(
        t: &CentroidBias,
        centre: &Point2<f64>,
        radius_px: f64,
    ) -> Option<Vector2<f64>> {
        if !(centre.x.is_finite() && centre.y.is_finite() && radius_px.is_finite()) {
            return None;
        }
        let (r, decay) = if radius_px > R_MAX_PX {
            (R_MAX_PX, R_MAX_PX / radius_px)
        } else {
            (radius_px.max(R_MIN_PX), 1.0)
        };
        let fr = (r - R_MIN_PX) / R_STEP_PX;
        let ir = (fr.floor() as usize).min(t.slices.len() - 2);
        let wr = fr - ir as f64;
        let pos = |x: f64| (x - x.round() + 0.5) * N_SUB as f64;
        let (pu, pv) = (pos(centre.x), pos(centre.y));
        let (iu, iv) = (pu.floor(), pv.floor());
        let (wu, wv) = (pu - iu, pv - iv);
        let (iu, iv) = (iu as usize, iv as usize);
        let mut acc = Vector2::zeros();
        for (dr, w_r) in [(0, 1.0 - wr), (1, wr)] {
            let slice = t.slice(ir + dr);
            for (dv, w_v) in [(0, 1.0 - wv), (1, wv)] {
                for (du, w_u) in [(0, 1.0 - wu), (1, wu)] {
                    let [eu, ev] = slice[((iv + dv) % N_SUB) * N_SUB + (iu + du) % N_SUB];
                    let w = w_r * w_v * w_u;
                    if w > 0.0 {
                        if eu.is_nan() {
                            return None;
                        }
                        acc += Vector2::new(eu as f64, ev as f64) * w;
                    }
                }
            }
        }
        Some(acc * decay)
    }

    #[test]
    fn the_lookup_is_the_one_with_the_library_floor() {
        let bits = |e: Option<Vector2<f64>>| e.map(|v| (v.x.to_bits(), v.y.to_bits()));
        // Blobs bright enough everywhere, and blobs that reach the threshold at some radii
        // and subpixel positions only (cells of NaN beside finite ones).
        for p in [
            PixelParams::default(),
            PixelParams {
                peak: 0.8,
                ..PixelParams::default()
            },
            PixelParams {
                peak: 0.79,
                psf_sigma_px: 0.8,
                ..PixelParams::default()
            },
        ] {
            let t = CentroidBias::new(&p);
            let (mut some, mut none) = (0, 0);
            // Radii below, across and beyond the table (on its steps too), centres on and
            // between the subpixel samples, at half pixels, negative and large.
            for k in 0..3000 {
                let r = 0.3 + k as f64 * 0.003_125;
                let f = k as f64;
                for centre in [
                    Point2::new(100.0 + f / 37.0, 50.0 - f / 23.0),
                    Point2::new(-3.5 - f / 16.0, 2.0 * f + 0.5),
                    Point2::new(1e7 + f * 0.0625, -1e7 - f * 0.3),
                ] {
                    let e = t.error(&centre, r);
                    assert_eq!(
                        bits(e),
                        bits(error_with_library_floor(&t, &centre, r)),
                        "{centre} {r} {p:?}"
                    );
                    if e.is_some() {
                        some += 1;
                    } else {
                        none += 1;
                    }
                }
            }
            assert_eq!(some + none, 9000);
            if p != PixelParams::default() {
                assert!(
                    some > 100 && none > 100,
                    "{some} detected, {none} not: {p:?}"
                );
            }
        }
    }

    #[test]
    fn a_centred_blob_has_no_error_and_errors_are_odd_in_the_offset() {
        let p = PixelParams::default();
        let e0 = render_error(3.4, 0.0, 0.0, &p).unwrap();
        assert!(e0.norm() < 1e-12);
        let a = render_error(3.4, 0.2, -0.1, &p).unwrap();
        let b = render_error(3.4, -0.2, 0.1, &p).unwrap();
        assert!((a + b).norm() < 1e-12, "{a} vs {b}");
    }

    #[test]
    fn the_error_is_hundredths_of_a_pixel_and_the_halo_keeps_it_small() {
        let precision = CentroidBias::shared(&PixelParams::default());
        let no_halo = CentroidBias::new(&PixelParams {
            halo_px: 0,
            ..PixelParams::default()
        });
        let e = rms_error(&precision, 3.4);
        // Alexander & Ng's S-curve for spots of a few px: hundredths of a pixel.
        assert!(e > 0.002 && e < 0.1, "{e}");
        // Cutting the blob's skirt off at the threshold is what makes the error large.
        assert!(rms_error(&no_halo, 3.4) > 2.0 * e);
    }

    #[test]
    fn the_table_interpolates_the_rendering() {
        let p = PixelParams::default();
        let t = CentroidBias::shared(&p);
        for (r, fu, fv) in [(3.0, 0.125, -0.25), (5.5, -0.3125, 0.4375)] {
            let exact = render_error(r, fu, fv, &p).unwrap();
            let looked_up = t.error(&Point2::new(10.0 + fu, 20.0 + fv), r).unwrap();
            assert!((exact - looked_up).norm() < 1e-6, "{exact} vs {looked_up}");
        }
    }

    #[test]
    fn a_blob_below_the_threshold_is_not_detected_and_bad_input_is_none() {
        let faint = CentroidBias::new(&PixelParams {
            peak: 0.5,
            ..PixelParams::default()
        });
        assert!(faint.error(&Point2::new(10.0, 10.0), 3.0).is_none());
        let t = CentroidBias::shared(&PixelParams::default());
        assert!(t.error(&Point2::new(f64::NAN, 1.0), 3.0).is_none());
        assert!(t.error(&Point2::new(1.0, 1.0), 30.0).is_some());
    }
}
