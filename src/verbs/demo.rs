//! `navtwin demo`: the built-in example on bundled data. The mock-up's 36 fiducials
//! (docs/lab.md, Mock-up) are moved by a seeded rigid transform K_T_M and perturbed by isotropic
//! Gaussian FLE; they are registered back, all 36 and as one random half, and the
//! measured FRE and TRE are printed next to the Fitzpatrick–West–Maurer prediction.

use super::{VerbResult, print_json};
use nalgebra::{Isometry3, Point3, Vector3};
use navtwin_core::registration::{residuals, rms};
use navtwin_core::seeded::SeededRng;
use navtwin_core::{CoreError, mockup, predict, random_half_study, register};
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal};
use serde_json::json;

/// Arguments of `navtwin demo`.
#[derive(clap::Args)]
pub struct Args {
    /// Seed of the rigid motion, the FLE and the random half.
    #[arg(long, default_value_t = 2021)]
    seed: u64,
    /// RMS of the 3-D FLE vector (mm); each axis gets FLE/√3.
    #[arg(long, default_value_t = 0.3)]
    fle_rms: f64,
    /// Print one JSON object instead of a summary.
    #[arg(long)]
    json: bool,
}

/// Runs the verb.
pub fn run(a: Args) -> VerbResult {
    if !a.fle_rms.is_finite() || a.fle_rms < 0.0 {
        return Err(
            CoreError::Degenerate(format!("FLE RMS must be ≥ 0, got {}", a.fle_rms)).into(),
        );
    }
    let mut rng = SeededRng::seed_from_u64(a.seed);
    let m = mockup::fiducials();
    let axis_angle = Vector3::from_fn(|_, _| rng.random_range(-1.5..1.5));
    let shift = Vector3::new(
        rng.random_range(-300.0..300.0),
        rng.random_range(-300.0..300.0),
        rng.random_range(-1800.0..-1200.0),
    );
    let k_t_m = Isometry3::new(shift, axis_angle);
    let truth: Vec<Point3<f64>> = m.iter().map(|p| k_t_m * p).collect();
    let per_axis = Normal::new(0.0, a.fle_rms / 3f64.sqrt())
        .map_err(|e| CoreError::Degenerate(e.to_string()))?;
    let measured: Vec<Point3<f64>> = truth
        .iter()
        .map(|p| p + Vector3::from_fn(|_, _| per_axis.sample(&mut rng)))
        .collect();

    let all = register(&measured, &m)?;
    let half = random_half_study(&measured, &m, &mut rng)?;
    let held: Vec<Point3<f64>> = half.held_out.iter().map(|&i| m[i]).collect();
    let held_truth: Vec<Point3<f64>> = half.held_out.iter().map(|&i| truth[i]).collect();
    // True TRE: the registered model points against where they really are.
    let tre_true = rms(&residuals(
        &half.registration.fixed_t_moving,
        &held_truth,
        &held,
    ));
    let registered: Vec<Point3<f64>> = half.registered.iter().map(|&i| m[i]).collect();
    let pred_all = predict(&m, a.fle_rms, &[])?;
    let pred_half = predict(&registered, a.fle_rms, &held)?;
    let tre_expected = rms(&pred_half.tre_rms);
    // A held-out fiducial's measured error also carries its own FLE.
    let held_expected = (tre_expected * tre_expected + a.fle_rms * a.fle_rms).sqrt();

    if a.json {
        print_json(&json!({
            "seed": a.seed,
            "fle_rms": a.fle_rms,
            "fre_36": all.fre_rms,
            "fre_36_expected": pred_all.fre_rms,
            "half": {
                "registered": half.registered,
                "fre": half.registration.fre_rms,
                "fre_expected": pred_half.fre_rms,
                "tre_true": tre_true,
                "tre_expected": tre_expected,
                "held_out_error": half.tre_held_out_rms,
                "held_out_error_expected": held_expected,
                "error_all": half.error_all_rms,
            }
        }));
        return Ok(());
    }
    println!(
        "navtwin demo: the mock-up's 36 fiducials, seed {}, FLE RMS {} mm",
        a.seed, a.fle_rms
    );
    println!(
        "  all 36 registered:       FRE {:.4} mm   (FWM expects {:.4})",
        all.fre_rms, pred_all.fre_rms
    );
    println!(
        "  random half of 18:       FRE {:.4} mm   (FWM expects {:.4})",
        half.registration.fre_rms, pred_half.fre_rms
    );
    println!(
        "  TRE at the other 18:     {:.4} mm       (FWM expects {:.4}; true positions)",
        tre_true, tre_expected
    );
    println!(
        "  held-out fiducial error: {:.4} mm       (expects √(TRE²+FLE²) = {:.4}; as the thesis measures it)",
        half.tre_held_out_rms, held_expected
    );
    println!("  error over all 36:       {:.4} mm", half.error_all_rms);
    Ok(())
}
