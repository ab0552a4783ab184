//! Residual lens distortion: the part of a real lens' image displacement that the
//! Brown–Conrady model of [`crate::camera`] cannot represent, so that no calibration with
//! that model removes it (Tecklenburg, Luhmann & Hastedt 2001, "Camera modelling with
//! image-variant parameters and finite elements", Optical 3-D Measurement Techniques V:
//! the systematic image errors a self-calibration leaves, which correction grids remove).
//!
//! Small moulded lenses such as the V100:R2's 4.5 mm one carry surface-form errors at mid
//! spatial frequencies; each field point passes a different patch of the outer elements, so the
//! image displacement varies smoothly but irregularly across the image. The field here is a
//! Gaussian random field with RMS displacement `rms_px` and a Gaussian correlation of length
//! `correlation_px`, drawn once per lens by spectral synthesis (Shinozuka & Deodatis 1991,
//! "Simulation of stochastic processes by spectral representation", Appl. Mech. Rev.
//! 44(4)): a sum of plane waves whose wave vectors are drawn from the field's spectrum.
//! A still marker meets the same displacement in every frame: averaging does not remove it.

use crate::tracking_error::{TrackingError, check_positive};
use nalgebra::{Point2, Vector2};
use rand::{Rng, RngExt};
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// Plane waves a field is synthesised from.
pub const MODES: usize = 24;

/// The statistics of a lens' residual distortion field.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LensResidualParams {
    /// RMS length of the displacement over the image (px); 0 switches it off.
    pub rms_px: f64,
    /// Correlation length of the field (px): the Gaussian correlation falls to e^-½ there.
    pub correlation_px: f64,
}

impl LensResidualParams {
    /// No residual distortion: the lens is exactly Brown–Conrady.
    pub fn none() -> Self {
        Self {
            rms_px: 0.0,
            correlation_px: 1.0,
        }
    }

    /// Refuses a negative or non-finite RMS and a non-positive correlation length.
    pub fn validate(&self) -> Result<(), TrackingError> {
        check_positive("lens residual rms_px", self.rms_px, false)?;
        check_positive("lens residual correlation_px", self.correlation_px, true)
    }
}

impl Default for LensResidualParams {
    fn default() -> Self {
        Self::none()
    }
}

/// One lens' residual distortion field over its image (px → px): plane waves
/// `amplitude · cos(k · px + phase)`, stored per component so that the waves' cosines are
/// evaluated side by side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LensResidual {
    kx: [f64; MODES],
    ky: [f64; MODES],
    phase: [f64; MODES],
    ax: [f64; MODES],
    ay: [f64; MODES],
    active: bool,
}

impl LensResidual {
    /// No residual distortion.
    pub const NONE: Self = Self {
        kx: [0.0; MODES],
        ky: [0.0; MODES],
        phase: [0.0; MODES],
        ax: [0.0; MODES],
        ay: [0.0; MODES],
        active: false,
    };

    /// Draws one lens' field with the given statistics.
    pub fn draw<R: Rng + ?Sized>(
        params: &LensResidualParams,
        rng: &mut R,
    ) -> Result<Self, TrackingError> {
        params.validate()?;
        if params.rms_px == 0.0 {
            return Ok(Self::NONE);
        }
        // A Gaussian correlation exp(-r²/2ℓ²) has a Gaussian spectrum with σ = 1/ℓ per axis;
        // with a uniform phase each wave carries E|d|² = a²/2, so a = rms·√(2/N).
        let sigma_k = 1.0 / params.correlation_px;
        let a = params.rms_px * (2.0 / MODES as f64).sqrt();
        let mut gauss = || -> f64 { StandardNormal.sample(&mut *rng) };
        let mut field = Self {
            active: true,
            ..Self::NONE
        };
        for m in 0..MODES {
            let k = Vector2::new(gauss(), gauss()) * sigma_k;
            let direction = Vector2::new(gauss(), gauss());
            let amplitude = direction.try_normalize(1e-12).unwrap_or(Vector2::x()) * a;
            (field.kx[m], field.ky[m]) = (k.x, k.y);
            (field.ax[m], field.ay[m]) = (amplitude.x, amplitude.y);
        }
        for phase in &mut field.phase {
            *phase = rng.random::<f64>() * std::f64::consts::TAU;
        }
        Ok(field)
    }

    /// The field's displacement at a pixel (px).
    pub fn displacement(&self, px: Point2<f64>) -> Vector2<f64> {
        if !self.active {
            return Vector2::zeros();
        }
        let mut c = [0.0; MODES];
        for (m, c) in c.iter_mut().enumerate() {
            *c = cos(self.kx[m] * px.x + self.ky[m] * px.y + self.phase[m]);
        }
        let mut d = Vector2::zeros();
        for (m, c) in c.iter().enumerate() {
            d += Vector2::new(self.ax[m], self.ay[m]) * *c;
        }
        d
    }

    /// Where the lens really puts a pixel its Brown–Conrady model puts at `px`.
    pub fn apply(&self, px: Point2<f64>) -> Point2<f64> {
        px + self.displacement(px)
    }

    /// The inverse of [`LensResidual::apply`], by fixed-point iteration: each step shrinks
    /// the error by the field's slope (~rms/ℓ ≪ 1), so a few steps reach 10⁻¹² px.
    pub fn remove(&self, px: Point2<f64>) -> Point2<f64> {
        if !self.active {
            return px;
        }
        let mut q = px - self.displacement(px);
        for _ in 0..8 {
            let next = px - self.displacement(q);
            let step = (next - q).norm();
            q = next;
            if step < 1e-12 {
                break;
            }
        }
        q
    }
}

/// π/2 in three parts for Cody & Waite's argument reduction (fdlibm's `pio2_1`, `pio2_1t`
/// split once more): the first two have 33 significant bits, so `j · part` is exact.
const PIO2_1: f64 = 1.5707963267341256;
const PIO2_2: f64 = 6.077100506303966e-11;
const PIO2_3: f64 = 2.0222662487959506e-21;
/// 1.5 · 2⁵²: adding and subtracting it rounds to the nearest integer.
const ROUNDER: f64 = 6755399441055744.0;

/// cos x for |x| < 10⁵ (a field's phases reach a few hundred rad) without the library
/// call, so that a field's 24 cosines vectorise: Cody & Waite reduction by π/2, then
/// fdlibm's minimax kernels for sin and cos on [−π/4, π/4] (Cody & Waite 1980, "Software
/// Manual for the Elementary Functions"). Within 2 ulp of the correctly rounded value.
fn cos(x: f64) -> f64 {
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
    // cos(r + jπ/2) = cos r, −sin r, −cos r, sin r for j ≡ 0, 1, 2, 3 (mod 4), chosen
    // and signed on the bits (no branch, so that a loop of them vectorises).
    let odd = 0u64.wrapping_sub(quadrant & 1);
    let v = (sin_r.to_bits() & odd) | (cos_r.to_bits() & !odd);
    f64::from_bits(v ^ (((quadrant + 1) & 2) << 62))
}

impl Default for LensResidual {
    fn default() -> Self {
        Self::NONE
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use navtwin_core::seeded::SeededRng;
    use rand::SeedableRng;

    fn field(rms_px: f64, correlation_px: f64, seed: u64) -> LensResidual {
        let params = LensResidualParams {
            rms_px,
            correlation_px,
        };
        LensResidual::draw(&params, &mut SeededRng::seed_from_u64(seed)).unwrap()
    }

    /// Sample RMS and the correlation at one length, over the image and many lenses.
    fn statistics(rms_px: f64, ell: f64, lag: f64) -> (f64, f64) {
        let (mut sq, mut cross, mut n) = (0.0, 0.0, 0.0);
        for seed in 0..200 {
            let f = field(rms_px, ell, seed);
            for i in 0..16 {
                for j in 0..12 {
                    let p = Point2::new(20.0 + 40.0 * i as f64, 20.0 + 40.0 * j as f64);
                    let d = f.displacement(p);
                    sq += d.norm_squared();
                    cross += d.dot(&f.displacement(p + Vector2::new(lag, 0.0)));
                    n += 1.0;
                }
            }
        }
        ((sq / n).sqrt(), cross / sq)
    }

    #[test]
    fn the_field_has_the_rms_and_correlation_it_is_drawn_with() {
        let (rms, at_zero) = statistics(0.2, 30.0, 0.0);
        assert!((rms - 0.2).abs() < 0.01, "rms {rms}");
        assert!((at_zero - 1.0).abs() < 1e-12);
        // exp(-½) at one correlation length, exp(-2) at two.
        let (_, at_one) = statistics(0.2, 30.0, 30.0);
        assert!((at_one - (-0.5f64).exp()).abs() < 0.05, "ρ(ℓ) = {at_one}");
        let (_, at_two) = statistics(0.2, 30.0, 60.0);
        assert!((at_two - (-2.0f64).exp()).abs() < 0.05, "ρ(2ℓ) = {at_two}");
    }

    #[test]
    fn remove_inverts_apply_and_none_is_the_identity() {
        let f = field(0.3, 20.0, 7);
        for (u, v) in [(0.0, 0.0), (319.5, 239.5), (600.2, 17.9), (44.4, 470.0)] {
            let p = Point2::new(u, v);
            assert!((f.remove(f.apply(p)) - p).norm() < 1e-9);
            assert_eq!(LensResidual::NONE.apply(p), p);
        }
        assert_eq!(field(0.0, 20.0, 7), LensResidual::NONE);
    }

    #[test]
    fn cos_is_the_library_one_to_two_ulp() {
        let mut x = -700.0_f64;
        while x < 700.0 {
            let (fast, exact) = (cos(x), x.cos());
            assert!(
                (fast - exact).abs() <= 2.0 * f64::EPSILON * exact.abs().max(0.5),
                "{x}"
            );
            x += 0.000_987_654_321;
        }
        for k in -400..400 {
            let x = k as f64 * std::f64::consts::FRAC_PI_4;
            assert!((cos(x) - x.cos()).abs() < 1e-15, "{x}");
        }
    }

    #[test]
    fn bad_parameters_are_refused() {
        let mut rng = SeededRng::seed_from_u64(1);
        for (rms_px, correlation_px) in [
            (-0.1, 30.0),
            (f64::NAN, 30.0),
            (0.1, 0.0),
            (0.1, f64::INFINITY),
        ] {
            let p = LensResidualParams {
                rms_px,
                correlation_px,
            };
            assert!(LensResidual::draw(&p, &mut rng).is_err(), "{p:?}");
        }
    }
}
