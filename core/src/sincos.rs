//! Sine and cosine of many arguments at once, without the library's calls, so that the
//! loop over them vectorises (two lanes on the baseline x86-64 target): the lens residual
//! field's 24 plane waves at a pixel, the hand tremor's three axes of a component.
//!
//! fdlibm 5.3 (Sun Microsystems 1993): the reduction by π/2 of e_rem_pio2.c's medium case
//! (Cody & Waite 1980, "Software Manual for the Elementary Functions") in three parts,
//! `pio2_1`, `pio2_2`, `pio2_2t`, always and without its tail, then the minimax kernels of
//! k_sin.c and k_cos.c on [−π/4, π/4] for both, the quadrant chosen and signed on the bits.
//!
//! Below [`REDUCED_BELOW`] each value is within 2 ulp of libm's (the tests: 10⁶ arguments
//! uniform on ±700 rad, 10⁶ log-uniform from 10⁻⁸ to 10⁶ rad, both signs), so within
//! 2.2·10⁻¹⁶ of it absolutely; at and beyond it, and for NaN and ±∞, the values are libm's
//! (finite arguments give finite values).

/// Beyond this |x| (rad) [`sin_cos`] returns libm's values: below it the reduction's
/// multiple j of π/2 is below 2²⁰, so j times each of the first two parts of π/2 (at most
/// 33 significant bits) is exact.
pub const REDUCED_BELOW: f64 = 1e6;

/// π/2 in three parts (fdlibm's `pio2_1`, `pio2_2`, `pio2_2t`): the first two have at most
/// 33 significant bits.
const PIO2_1: f64 = 1.5707963267341256;
const PIO2_2: f64 = 6.077100506303966e-11;
const PIO2_3: f64 = 2.0222662487959506e-21;
/// 1.5 · 2⁵²: adding and subtracting it rounds to the nearest integer, kept in the sum's
/// low bits.
const ROUNDER: f64 = 6755399441055744.0;

/// The sines and the cosines of `x` (rad) into `sin` and `cos`, each within 2 ulp of
/// libm's below [`REDUCED_BELOW`], libm's beyond it and for NaN and ±∞ (the module doc).
#[inline(always)]
pub fn sin_cos<const N: usize>(x: &[f64; N], sin: &mut [f64; N], cos: &mut [f64; N]) {
    let mut reducible = true;
    for i in 0..N {
        (sin[i], cos[i]) = reduced(x[i]);
        reducible &= x[i].abs() < REDUCED_BELOW;
    }
    if !reducible {
        for i in 0..N {
            if x[i].is_nan() || x[i].abs() >= REDUCED_BELOW {
                (sin[i], cos[i]) = x[i].sin_cos();
            }
        }
    }
}

/// (sin x, cos x) for |x| < [`REDUCED_BELOW`], without a branch.
#[inline(always)]
fn reduced(x: f64) -> (f64, f64) {
    let t = x * std::f64::consts::FRAC_2_PI + ROUNDER;
    let quadrant = t.to_bits();
    let j = t - ROUNDER;
    let r = ((x - j * PIO2_1) - j * PIO2_2) - j * PIO2_3;
    let z = r * r;
    let sin_r = r + r
        * z
        * (-0.16666666666666632
            + z * (0.00833333333332249
                + z * (-0.0001984126982985795
                    + z * (2.7557313707070068e-06
                        + z * (-2.5050760253406863e-08 + z * 1.58969099521155e-10)))));
    let cos_r = 1.0 - 0.5 * z
        + z * z
            * (0.0416666666666666
                + z * (-0.001388888888887411
                    + z * (2.480158728947673e-05
                        + z * (-2.7557314351390663e-07
                            + z * (2.087572321298175e-09 + z * -1.1359647557788195e-11)))));
    // sin(r + jπ/2) = sin r, cos r, −sin r, −cos r and cos(r + jπ/2) = cos r, −sin r,
    // −cos r, sin r for j ≡ 0, 1, 2, 3 (mod 4).
    let odd = 0u64.wrapping_sub(quadrant & 1);
    let s = (cos_r.to_bits() & odd) | (sin_r.to_bits() & !odd);
    let c = (sin_r.to_bits() & odd) | (cos_r.to_bits() & !odd);
    (
        f64::from_bits(s ^ ((quadrant & 2) << 62)),
        f64::from_bits(c ^ (((quadrant + 1) & 2) << 62)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::seeded::SeededRng;
    use rand::{RngExt, SeedableRng};

    /// The distance of `a` from `b` in doubles (ulps), across zero as well.
    fn ulps(a: f64, b: f64) -> u64 {
        let ordered = |x: f64| {
            let bits = x.to_bits() as i64;
            if bits < 0 { i64::MIN - bits } else { bits }
        };
        ordered(a).abs_diff(ordered(b))
    }

    /// The largest distance (ulps) of [`sin_cos`] from libm's over `x`, 24 at a time.
    fn worst_ulps(x: &[f64]) -> u64 {
        let mut worst = 0;
        for chunk in x.chunks_exact(24) {
            let chunk: &[f64; 24] = chunk.try_into().unwrap();
            let (mut s, mut c) = ([0.0; 24], [0.0; 24]);
            sin_cos(chunk, &mut s, &mut c);
            for (i, x) in chunk.iter().enumerate() {
                worst = worst.max(ulps(s[i], x.sin())).max(ulps(c[i], x.cos()));
            }
        }
        worst
    }

    #[test]
    fn within_two_ulp_of_libm_over_the_callers_ranges() {
        let mut rng = SeededRng::seed_from_u64(2026);
        // The lens field's waves: |k·px + phase| stays below a few hundred rad on its grid.
        let lens: Vec<f64> = (0..1_000_008)
            .map(|_| 1400.0 * rng.random::<f64>() - 700.0)
            .collect();
        // The tremor's 2π f t + φ: up to 8·10⁵ rad after 10⁴ s near 13 Hz; log-uniform
        // over decades up to the limit, both signs.
        let tremor: Vec<f64> = (0..1_000_008)
            .map(|k| {
                let x = 10f64.powf(-8.0 + 14.0 * rng.random::<f64>());
                if k % 2 == 0 { x } else { -x }
            })
            .collect();
        let (lens, tremor) = (worst_ulps(&lens), worst_ulps(&tremor));
        println!("largest distance from libm: {lens} ulp on ±700 rad, {tremor} ulp to 1e6 rad");
        assert!(lens <= 2 && tremor <= 2, "{lens}, {tremor} ulp");
    }

    #[test]
    fn at_and_beyond_the_limit_and_for_nan_the_values_are_libms() {
        let x = [
            REDUCED_BELOW,
            -REDUCED_BELOW,
            REDUCED_BELOW.next_up(),
            1e15,
            -1e300,
            f64::MAX,
            f64::INFINITY,
            f64::NAN,
        ];
        let (mut s, mut c) = ([0.0; 8], [0.0; 8]);
        sin_cos(&x, &mut s, &mut c);
        for (i, x) in x.iter().enumerate() {
            assert_eq!(s[i].to_bits(), x.sin().to_bits(), "{x}");
            assert_eq!(c[i].to_bits(), x.cos().to_bits(), "{x}");
            assert_eq!(s[i].is_finite() && c[i].is_finite(), x.is_finite(), "{x}");
        }
        // Just below the limit: reduced, and still within 2 ulp.
        let below = REDUCED_BELOW.next_down();
        assert!(worst_ulps(&[below; 24]) <= 2);
    }

    #[test]
    fn the_first_two_parts_of_pi_over_2_times_a_multiple_below_the_limit_are_exact() {
        // 33 significant bits each: 20 trailing zeros of the 52-bit fraction at least.
        for part in [PIO2_1, PIO2_2] {
            assert!(
                (part.to_bits() & ((1 << 52) - 1)).trailing_zeros() >= 20,
                "{part}"
            );
        }
        let j_max = (REDUCED_BELOW * std::f64::consts::FRAC_2_PI).round();
        assert!(j_max < (1u64 << 20) as f64);
        // The three parts are π/2 to well within its last bit.
        assert_eq!(PIO2_1 + (PIO2_2 + PIO2_3), std::f64::consts::FRAC_PI_2);
    }
}
