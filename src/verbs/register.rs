//! `navtwin register`: paired-point registration of two point files (CSV, numpy text, or
//! Slicer markups `.mrk.json` / `.fcsv`, read in RAS: docs/slicer.md "Markups");
//! `--markups-out DIR` writes the fixed points (`measured.mrk.json`) and the moving points
//! registered into the fixed frame (`registered.mrk.json`) for Slicer.
//!
//! The moving points are `--moving`, else a phantom's fiducials, resolved as `navtwin
//! calibrate mockup` resolves them: `--phantom FILE`, else `--config CFG`'s `[calibration]
//! phantom` — the first as many of them as `--fixed` has points (the touches of the first
//! fiducials, in file order).

use super::{CliError, VerbResult, mat3, print_json, vec3};
use crate::input;
use clap::ValueEnum;
use nalgebra::{Matrix3, Point3, Vector3};
use navtwin_core::{fit_affine, formats, register};
use navtwin_devices::markups::{Markups, read_phantom};
use serde_json::json;
use std::path::{Path, PathBuf};

/// Arguments of `navtwin register`.
#[derive(clap::Args)]
pub struct Args {
    /// Points in the fixed frame (CSV x,y,z, numpy 3×N / N×3 text, or a Slicer markups
    /// file .mrk.json / .fcsv).
    #[arg(long)]
    fixed: PathBuf,
    /// The same points, in the same order, in the moving frame.
    #[arg(long, conflicts_with_all = ["phantom", "config"], required_unless_present_any = ["phantom", "config"])]
    moving: Option<PathBuf>,
    /// The moving points are this phantom's fiducials (a Slicer markups file, .mrk.json or
    /// .fcsv, read in RAS), the first as many as --fixed has points.
    #[arg(long)]
    phantom: Option<PathBuf>,
    /// The moving points are this live configuration's `[calibration] phantom` (unless
    /// --phantom is given), as `navtwin calibrate mockup` reads it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// `svd`: rigid least squares (Arun et al., det = +1); `analytic`: the affine solve
    /// (12 unknowns, orthogonality not enforced, ≥ 4 points), reported with its distortion.
    #[arg(long, value_enum, default_value_t = Method::Svd)]
    method: Method,
    /// Also write the rigid transform fixed_T_moving as a 4×4 text matrix (numpy
    /// `loadtxt` reads it); `svd` only.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write measured.mrk.json (the fixed points) and registered.mrk.json (the moving
    /// points mapped into the fixed frame) into this folder; `svd` only.
    #[arg(long)]
    markups_out: Option<PathBuf>,
    /// Print one JSON object instead of a summary.
    #[arg(long)]
    json: bool,
}

/// A point file, as a Slicer markups file when it is named like one.
fn points(path: &Path) -> Result<Vec<Point3<f64>>, CliError> {
    let name = path.to_string_lossy().to_ascii_lowercase();
    if name.ends_with(".json") || name.ends_with(".fcsv") {
        Ok(Markups::read(path)?.positions())
    } else {
        input::points(path)
    }
}

/// The moving points: `--moving`, else the phantom's first `n` fiducials (`--phantom`, else
/// the configuration's `[calibration] phantom`).
fn moving_points(a: &Args, n: usize) -> Result<Vec<Point3<f64>>, CliError> {
    if let Some(path) = &a.moving {
        return points(path);
    }
    let phantom = match (&a.phantom, &a.config) {
        (Some(path), _) => read_phantom(path)?,
        (None, Some(cfg)) => match super::live_config(cfg)?.calibration.phantom {
            Some(path) => read_phantom(&path)?,
            None => {
                return Err(CliError::Check(format!(
                    "{}: no [calibration] phantom to register against (or give --moving / --phantom)",
                    cfg.display()
                )));
            }
        },
        (None, None) => {
            return Err(CliError::Check(
                "the moving points: give --moving, --phantom or --config".into(),
            ));
        }
    };
    let fiducials = phantom.fiducials();
    if fiducials.len() < n {
        return Err(CliError::Check(format!(
            "--fixed has {n} points, the phantom only {} fiducials",
            fiducials.len()
        )));
    }
    Ok(fiducials[..n].to_vec())
}

/// Registration method.
#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Method {
    /// Rigid least squares by SVD of the cross-covariance with the reflection guard.
    Svd,
    /// The analytic affine solve (shows why it is not used).
    Analytic,
}

/// Runs the verb.
pub fn run(a: Args) -> VerbResult {
    let fixed = points(&a.fixed)?;
    let moving = moving_points(&a, fixed.len())?;
    let (linear, translation, residuals, fre, extra): (
        Matrix3<f64>,
        Vector3<f64>,
        Vec<f64>,
        f64,
        _,
    ) = match a.method {
        Method::Svd => {
            let r = register(&fixed, &moving)?;
            if let Some(path) = &a.out {
                std::fs::write(path, formats::write_transform(&r.fixed_t_moving)).map_err(
                    |source| CliError::Write {
                        path: path.display().to_string(),
                        source,
                    },
                )?;
            }
            if let Some(dir) = &a.markups_out {
                let registered: Vec<Point3<f64>> = moving
                    .iter()
                    .map(|p| r.fixed_t_moving.transform_point(p))
                    .collect();
                Markups::from_positions("measured", &fixed)
                    .write_mrk_json(&dir.join("measured.mrk.json"))?;
                Markups::from_positions("registered", &registered)
                    .write_mrk_json(&dir.join("registered.mrk.json"))?;
            }
            (
                r.fixed_t_moving.rotation_matrix(),
                r.fixed_t_moving.translation(),
                r.residuals,
                r.fre_rms,
                None,
            )
        }
        Method::Analytic => {
            if a.out.is_some() || a.markups_out.is_some() {
                return Err(CliError::Check(
                    "--out and --markups-out write a rigid registration: use --method svd".into(),
                ));
            }
            let f = fit_affine(&fixed, &moving)?;
            (
                f.linear,
                f.translation,
                f.residuals,
                f.fre_rms,
                Some(f.distortion),
            )
        }
    };
    let det = linear.determinant();
    if a.json {
        let mut v = json!({
            "rotation": mat3(&linear),
            "translation": vec3(&translation),
            "fre_rms": fre,
            "residuals": residuals,
            "determinant": det,
        });
        if let Some(d) = extra {
            v["scales"] = json!(d.scales);
            v["shear_deg"] = json!(d.shear_rad.to_degrees());
        }
        print_json(&v);
        return Ok(());
    }
    let label = match a.method {
        Method::Svd => "rigid (SVD)",
        Method::Analytic => "affine (analytic, not a rotation)",
    };
    println!("registration: {label}, {} point pairs", fixed.len());
    for r in 0..3 {
        println!(
            "  [{:>10.6} {:>10.6} {:>10.6}]   t{} = {:.4} mm",
            linear[(r, 0)],
            linear[(r, 1)],
            linear[(r, 2)],
            ["x", "y", "z"][r],
            translation[r]
        );
    }
    println!("  determinant {det:.9}");
    if let Some(d) = extra {
        println!(
            "  stretches {:.6} / {:.6} / {:.6}, shear {:.4}°",
            d.scales[0],
            d.scales[1],
            d.scales[2],
            d.shear_rad.to_degrees()
        );
    }
    let max = residuals.iter().copied().fold(0.0, f64::max);
    println!("  FRE (RMS) {fre:.4} mm, largest residual {max:.4} mm");
    Ok(())
}
