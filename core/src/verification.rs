//! The tracker-calibration verdict of the mock-up verification (thesis §6.5, Tables
//! 6.6–6.8): the calibrated pointer touches the fiducials, all of them are registered to
//! the model (FRE₃₆), then random halves are registered and tested on the other half
//! (TRE₁₈); the calibration passes when both lie in the accepted band. The navigation
//! service uses `Mi_T_M` only with a passed [`Verification`], held with the three
//! calibrations in a [`CalibrationSet`].

use crate::error::CoreError;
use crate::pose::Pose;
use crate::registration::{random_half_study, register};
use nalgebra::Point3;
use rand::Rng;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Random halves of the thesis' verification (experiments A, B and C).
pub const THESIS_HALVES: usize = 3;

/// Upper limits of the accepted band (mm).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VerificationThresholds {
    /// Largest accepted FRE of all fiducials registered (mm).
    pub fre_max_mm: f64,
    /// Largest accepted TRE of the random halves (mm).
    pub tre_max_mm: f64,
}

impl Default for VerificationThresholds {
    /// 1 mm each: the thesis' intact calibration gives FRE₃₆ 0.20–0.31 mm and TRE₁₈
    /// 0.20–0.30 mm (Tables 6.6–6.7), its broken one FRE₃₆ 2.18–2.85 mm (Table 6.8); 1 mm
    /// is three times the first and under half the second.
    fn default() -> Self {
        Self {
            fre_max_mm: 1.0,
            tre_max_mm: 1.0,
        }
    }
}

impl VerificationThresholds {
    /// True when both limits are finite and positive.
    pub fn is_valid(&self) -> bool {
        [self.fre_max_mm, self.tre_max_mm]
            .iter()
            .all(|v| crate::finite::is_positive(*v))
    }
}

/// One verification of the tracker calibration on the mock-up and its verdict.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Verification {
    /// Fiducials touched and registered (the mock-up has 36).
    pub fiducials: usize,
    /// FRE of all of them registered to the model (FRE₃₆ on the full mock-up, mm).
    pub fre_mm: f64,
    /// TRE of the random halves: held-out RMS error, mean over the halves (TRE₁₈, mm).
    pub tre_mm: f64,
    /// The band it was judged against.
    pub thresholds: VerificationThresholds,
    /// The verdict: both errors finite and within the band.
    pub passed: bool,
    /// When it was measured (seconds since the Unix epoch, UTC).
    pub when_unix_s: u64,
    /// SHA-256 of the reference calibration file (`reference_calib_trans.csv`, Mi_T_M) it
    /// was saved with; a service refuses it beside another file. `None`: not bound yet (a
    /// verification measured in process), written as 64 hex digits.
    #[serde(default, skip_serializing_if = "Option::is_none", with = "hex32")]
    pub reference_sha256: Option<[u8; 32]>,
}

/// `Option<[u8; 32]>` as a string of 64 hex digits.
mod hex32 {
    use serde::{Deserialize, Deserializer, Serializer, de::Error};

    pub fn serialize<S: Serializer>(v: &Option<[u8; 32]>, s: S) -> Result<S::Ok, S::Error> {
        match v {
            Some(b) => s.serialize_str(&b.iter().map(|x| format!("{x:02x}")).collect::<String>()),
            None => s.serialize_none(),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<[u8; 32]>, D::Error> {
        let text = String::deserialize(d)?;
        let digits = text.as_bytes();
        if digits.len() != 64 {
            return Err(D::Error::custom(format!(
                "reference_sha256: {} characters, not 64 hex digits",
                digits.len()
            )));
        }
        let mut out = [0u8; 32];
        for (i, pair) in digits.chunks(2).enumerate() {
            let pair = std::str::from_utf8(pair).map_err(D::Error::custom)?;
            out[i] = u8::from_str_radix(pair, 16)
                .map_err(|_| D::Error::custom(format!("reference_sha256: {pair:?} is not hex")))?;
        }
        Ok(Some(out))
    }
}

fn within(value: f64, max: f64) -> bool {
    crate::finite::is_non_negative(value) && value <= max
}

impl Verification {
    /// Judges measured errors against a band.
    pub fn judge(
        fiducials: usize,
        fre_mm: f64,
        tre_mm: f64,
        thresholds: VerificationThresholds,
        when_unix_s: u64,
    ) -> Self {
        let passed = thresholds.is_valid()
            && within(fre_mm, thresholds.fre_max_mm)
            && within(tre_mm, thresholds.tre_max_mm);
        Self {
            fiducials,
            fre_mm,
            tre_mm,
            thresholds,
            passed,
            when_unix_s,
            reference_sha256: None,
        }
    }

    /// The same verification bound to the reference file with this SHA-256.
    pub fn bound_to(self, reference_sha256: [u8; 32]) -> Self {
        Self {
            reference_sha256: Some(reference_sha256),
            ..self
        }
    }

    /// The verification of fiducials measured in the tracker (or in Mi) against the model's
    /// design: all registered, then `halves` seeded random halves (core's Arun registration
    /// and random-half study).
    pub fn measure<G: Rng + ?Sized>(
        measured: &[Point3<f64>],
        design_m: &[Point3<f64>],
        halves: usize,
        thresholds: VerificationThresholds,
        rng: &mut G,
        when_unix_s: u64,
    ) -> Result<Self, CoreError> {
        let all = register(measured, design_m)?;
        let mut tre = 0.0;
        for _ in 0..halves.max(1) {
            tre += random_half_study(measured, design_m, rng)?.tre_held_out_rms;
        }
        let tre = tre / halves.max(1) as f64;
        Ok(Self::judge(
            measured.len(),
            all.fre_rms,
            tre,
            thresholds,
            when_unix_s,
        ))
    }

    /// True when the stored verdict is the one its errors and band give (a file whose flag
    /// disagrees is corrupt or edited by hand).
    pub fn is_consistent(&self) -> bool {
        let judged = Self::judge(
            self.fiducials,
            self.fre_mm,
            self.tre_mm,
            self.thresholds,
            self.when_unix_s,
        );
        *self
            == Self {
                reference_sha256: self.reference_sha256,
                ..judged
            }
    }

    /// `Ok` when it passed and its errors are also within `limits` (the service's own);
    /// otherwise why `Mi_T_M` may not be used, with the values against the thresholds.
    pub fn check(&self, limits: &VerificationThresholds) -> Result<(), VerificationFailed> {
        let fre_max_mm = self.thresholds.fre_max_mm.min(limits.fre_max_mm);
        let tre_max_mm = self.thresholds.tre_max_mm.min(limits.tre_max_mm);
        if self.passed && within(self.fre_mm, fre_max_mm) && within(self.tre_mm, tre_max_mm) {
            return Ok(());
        }
        Err(VerificationFailed {
            fiducials: self.fiducials,
            fre_mm: self.fre_mm,
            fre_max_mm,
            tre_mm: self.tre_mm,
            tre_max_mm,
        })
    }
}

/// A verification whose errors are outside the band a check demands.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
#[error(
    "tracker calibration verification failed: FRE{fiducials} {fre_mm:.3} mm (max {fre_max_mm:.3} mm){}, TRE {tre_mm:.3} mm (max {tre_max_mm:.3} mm){}",
    mark(*fre_mm, *fre_max_mm),
    mark(*tre_mm, *tre_max_mm)
)]
pub struct VerificationFailed {
    /// Fiducials of the verification.
    pub fiducials: usize,
    /// Its FRE (mm).
    pub fre_mm: f64,
    /// The largest FRE accepted (mm).
    pub fre_max_mm: f64,
    /// Its TRE (mm).
    pub tre_mm: f64,
    /// The largest TRE accepted (mm).
    pub tre_max_mm: f64,
}

fn mark(v: f64, max: f64) -> &'static str {
    if within(v, max) { "" } else { " FAILED" }
}

/// The three calibrations of the thesis' navigation node and the verification `Mi_T_M`
/// rests on; `None` while unknown.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CalibrationSet {
    /// `R_T_K` (`environment_calib_trans.csv`).
    pub r_t_k: Option<Pose>,
    /// `Mi_T_M` (`reference_calib_trans.csv`, Slicer's `RefCalib`).
    pub mi_t_m: Option<Pose>,
    /// `I_T_U` (`stylus_calib_trans.csv`, Slicer's `StyCalib`).
    pub i_t_u: Option<Pose>,
    /// The tracker-calibration verification (`verification.toml`); without a passed one
    /// `Mi_T_M` is not used for motion.
    pub verification: Option<Verification>,
}

/// Why `Mi_T_M` may not drive the robot.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum Unverified {
    /// No verification is known.
    #[error(
        "Mi_T_M unverified: no tracker-calibration verification (mock-up FRE/TRE check, verification.toml)"
    )]
    Missing,
    /// The verification failed or lies outside the demanded band.
    #[error("Mi_T_M unverified: {0}")]
    Failed(#[from] VerificationFailed),
}

impl CalibrationSet {
    /// The missing links of the navigation chain, named with their files.
    pub fn missing(&self) -> Vec<&'static str> {
        let mut m = Vec::new();
        if self.r_t_k.is_none() {
            m.push("R_T_K (environment_calib_trans.csv)");
        }
        if self.mi_t_m.is_none() {
            m.push("Mi_T_M (RefCalib, reference_calib_trans.csv)");
        }
        m
    }

    /// `Ok` when `Mi_T_M` may drive the robot: a verification passed within `limits`.
    pub fn verified(&self, limits: &VerificationThresholds) -> Result<(), Unverified> {
        let v = self.verification.as_ref().ok_or(Unverified::Missing)?;
        Ok(v.check(limits)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mockup::fiducials;
    use crate::seeded::SeededRng;
    use nalgebra::Vector3;
    use rand::{RngExt, SeedableRng};

    #[test]
    fn the_verdict_needs_both_errors_in_the_band() {
        let band = VerificationThresholds::default();
        assert!(Verification::judge(36, 0.2, 0.25, band, 0).passed);
        // Table 6.8's broken calibration.
        assert!(!Verification::judge(36, 2.18, 0.25, band, 0).passed);
        assert!(!Verification::judge(36, 0.2, 2.0, band, 0).passed);
        assert!(!Verification::judge(36, f64::NAN, 0.2, band, 0).passed);
        let bad_band = VerificationThresholds {
            fre_max_mm: f64::INFINITY,
            ..band
        };
        assert!(!Verification::judge(36, 0.2, 0.2, bad_band, 0).passed);
    }

    #[test]
    fn a_check_names_the_failed_values_and_thresholds() {
        let band = VerificationThresholds::default();
        let failed = Verification::judge(36, 2.5, 0.3, band, 0);
        let why = failed.check(&band).unwrap_err().to_string();
        assert!(
            why.contains("FRE36 2.500 mm (max 1.000 mm) FAILED"),
            "{why}"
        );
        assert!(why.ends_with("TRE 0.300 mm (max 1.000 mm)"), "{why}");
        // A pass under a looser band is refused by a stricter service.
        let loose = VerificationThresholds {
            fre_max_mm: 3.0,
            tre_max_mm: 3.0,
        };
        let passed_loosely = Verification::judge(36, 2.5, 0.3, loose, 0);
        assert!(passed_loosely.passed);
        assert!(passed_loosely.check(&band).is_err());
        assert!(
            Verification::judge(36, 0.2, 0.3, band, 0)
                .check(&band)
                .is_ok()
        );
    }

    #[test]
    fn measured_fiducials_with_noise_pass_and_a_distortion_fails() {
        let design = fiducials();
        let k_t_m = Pose::from_translation(Vector3::new(10.0, -20.0, 30.0));
        let mut rng = SeededRng::seed_from_u64(7);
        // ±0.1 mm measurement noise: FRE and TRE of that order.
        let noisy: Vec<Point3<f64>> = design
            .iter()
            .map(|p| {
                let e = Vector3::new(rng.random::<f64>(), rng.random(), rng.random());
                k_t_m.transform_point(p) + (e - Vector3::repeat(0.5)) * 0.2
            })
            .collect();
        let band = VerificationThresholds::default();
        let v = Verification::measure(&noisy, &design, THESIS_HALVES, band, &mut rng, 0).unwrap();
        assert!(v.passed && v.fre_mm < 0.2 && v.tre_mm < 0.3, "{v:?}");
        assert!(v.is_consistent());
        // A 5 % scale error along x (a knocked camera's bias is not rigid): fails.
        let stretched: Vec<Point3<f64>> = noisy
            .iter()
            .map(|p| Point3::new(p.x * 1.05, p.y, p.z))
            .collect();
        let v =
            Verification::measure(&stretched, &design, THESIS_HALVES, band, &mut rng, 0).unwrap();
        assert!(!v.passed, "{v:?}");
        let tampered = Verification { passed: true, ..v };
        assert!(!tampered.is_consistent());
    }

    #[test]
    fn a_verification_bound_to_its_reference_file_keeps_its_verdict() {
        let band = VerificationThresholds::default();
        let digest: [u8; 32] = std::array::from_fn(|i| (i * 9) as u8);
        let v = Verification::judge(36, 0.2, 0.25, band, 1_797_156_000);
        assert_eq!(v.reference_sha256, None);
        let bound = v.bound_to(digest);
        assert_eq!(bound.reference_sha256, Some(digest));
        assert!(bound.is_consistent());
        assert!(
            !Verification {
                passed: false,
                ..bound
            }
            .is_consistent()
        );
    }
}
