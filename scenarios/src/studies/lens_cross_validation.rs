//! Cross-validation of the lens field's identification (issue 17, point 3): identify the
//! field from the mock-up FRE₃₆ alone and predict the robot FRE, and the reverse, then
//! compare each prediction with the thesis.
//!
//! `params.toml`'s `[lenses.residual]` came from both figures at once (two parameters, two
//! figures). One figure fixes one parameter: for each correlation length ℓ of a grid, the
//! RMS that puts the median over lens sets of FRE₃₆ on the thesis' value is solved for, and
//! the robot FRE predicted at that (RMS, ℓ) — a prediction curve over ℓ, since FRE₃₆ alone
//! says nothing of ℓ; the reverse likewise. Per ℓ the medians are interpolated in RMS by
//! f² = a + b·RMS² (independent error sources add in quadrature; least squares over the RMS
//! grid), and, with `verify`, every predicted point is then run itself, which gives the
//! prediction's median and its 10th–90th percentile over lens sets without interpolation.
//! The joint identification (least squares in the logs of both medians, the criterion of
//! docs/fidelity.md) is reported on the same grid for comparison.
//!
//! Each figure is its base scenario's metric, run with the seed a suite of this scenario's
//! seed would give that member (`stage_seed(seed, name)`), so with the thesis' seed 2021 the
//! lab's lens set reproduces `navtwin run`'s two figures.

use super::lens_sets::{LensField, load_base, on_lenses, pick_sets};
use crate::error::{Result, ScenarioError};
use crate::outcome::{Outcome, num};
use crate::plots::{Series, Style, curves_against_references};
use crate::stats::quantile_sorted;
use crate::study::{Context, Scenario, Study};
use navtwin_lab::seeds::stage_seed;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// The thesis' FRE₃₆ the identification aimed at: the centre of Table 6.6's band (mm).
pub const THESIS_FRE36_MM: f64 = 0.219;
/// The thesis' robot-grid FRE (§7, mm).
pub const THESIS_ROBOT_FRE_MM: f64 = 0.350;

/// `kind = "lens_cross_validation"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LensCrossValidation {
    /// The mock-up scenario (e.g. `fixed_mockup.toml`), relative to this file.
    pub mockup: String,
    /// Its FRE₃₆ metric (e.g. `fixed_fre36_mm`).
    pub mockup_metric: String,
    /// The robot-registration scenario (e.g. `robot_registration.toml`).
    pub robot: String,
    /// Its FRE metric (e.g. `robot_fre_mm`).
    pub robot_metric: String,
    /// Lens sets at full size.
    pub lens_sets: Vec<u64>,
    /// Lens sets at CI size.
    pub lens_sets_ci: Vec<u64>,
    /// Correlation lengths ℓ (px) at full size.
    pub correlation_px: Vec<f64>,
    /// ℓ at CI size.
    pub correlation_px_ci: Vec<f64>,
    /// The RMS grid (px) each ℓ is run at (≥ 2 values).
    pub rms_px: Vec<f64>,
    /// The RMS grid at CI size.
    pub rms_px_ci: Vec<f64>,
    /// Run every predicted point itself.
    pub verify: bool,
}

/// The two figures of one lens set at one field.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Pair {
    fre36: f64,
    robot: f64,
}

/// Medians over lens sets at one field, with the lens sets' values.
#[derive(Debug, Clone, PartialEq)]
struct Cell {
    field: LensField,
    pairs: Vec<Pair>,
}

impl Cell {
    fn sorted(&self, f: fn(&Pair) -> f64) -> Vec<f64> {
        let mut v: Vec<f64> = self.pairs.iter().map(f).collect();
        v.sort_by(f64::total_cmp);
        v
    }
    fn q(&self, f: fn(&Pair) -> f64, q: f64) -> f64 {
        quantile_sorted(&self.sorted(f), q)
    }
}

fn fre36(p: &Pair) -> f64 {
    p.fre36
}
fn robot(p: &Pair) -> f64 {
    p.robot
}

/// Least squares of f² = a + b·x² over (x, f): (a, b).
pub(crate) fn quadrature_fit(points: &[(f64, f64)]) -> (f64, f64) {
    let n = points.len() as f64;
    let (sx, sy, sxx, sxy) = points.iter().fold((0.0, 0.0, 0.0, 0.0), |acc, &(x, f)| {
        let (u, v) = (x * x, f * f);
        (acc.0 + u, acc.1 + v, acc.2 + u * u, acc.3 + u * v)
    });
    let b = (n * sxy - sx * sy) / (n * sxx - sx * sx);
    ((sy - b * sx) / n, b)
}

/// The RMS at which the fit f² = a + b·x² gives `target` (NaN when it cannot).
pub(crate) fn solve(fit: (f64, f64), target: f64) -> f64 {
    let x2 = (target * target - fit.0) / fit.1;
    if x2 > 0.0 && fit.1 > 0.0 {
        x2.sqrt()
    } else {
        f64::NAN
    }
}

/// The fit f² = a + b·x² at `x` (0 where it would be negative).
pub(crate) fn eval(fit: (f64, f64), x: f64) -> f64 {
    (fit.0 + fit.1 * x * x).max(0.0).sqrt()
}

/// What one ℓ gives.
#[derive(Debug, Clone, PartialEq)]
struct Curve {
    correlation_px: f64,
    fit_fre36: (f64, f64),
    fit_robot: (f64, f64),
    /// RMS from FRE₃₆ alone and the robot FRE predicted there (interpolated).
    rms_from_fre36: f64,
    robot_predicted: f64,
    /// RMS from the robot FRE alone and FRE₃₆ predicted there (interpolated).
    rms_from_robot: f64,
    fre36_predicted: f64,
    /// The verification runs at those points (medians and 10th–90th percentiles).
    robot_verified: Option<[f64; 3]>,
    fre36_verified: Option<[f64; 3]>,
}

impl LensCrossValidation {
    /// One figure of a base scenario on one lens set and field.
    fn figure(
        ctx: &Context,
        base: &Scenario,
        metric: &str,
        lens: u64,
        field: LensField,
    ) -> Result<f64> {
        let s = on_lenses(base, lens, Some(field))?;
        let sub = Context {
            scenario: &s,
            seed: stage_seed(ctx.seed, &base.file.name),
            size: ctx.size,
        };
        s.file.study.run(&sub)?.get(metric).ok_or_else(|| {
            ScenarioError::invalid(
                "lens_cross_validation",
                format!("{} gives no metric `{metric}`", base.file.name),
            )
        })
    }

    /// Both figures on every lens set for every field (all in parallel).
    fn cells(
        &self,
        ctx: &Context,
        bases: (&Scenario, &Scenario),
        fields: &[LensField],
        sets: &[u64],
    ) -> Result<Vec<Cell>> {
        let jobs: Vec<(usize, u64)> = (0..fields.len())
            .flat_map(|f| sets.iter().map(move |&l| (f, l)))
            .collect();
        let pairs = jobs
            .par_iter()
            .map(|&(f, l)| {
                Ok(Pair {
                    fre36: Self::figure(ctx, bases.0, &self.mockup_metric, l, fields[f])?,
                    robot: Self::figure(ctx, bases.1, &self.robot_metric, l, fields[f])?,
                })
            })
            .collect::<Result<Vec<Pair>>>()?;
        Ok(fields
            .iter()
            .enumerate()
            .map(|(f, &field)| Cell {
                field,
                pairs: pairs[f * sets.len()..(f + 1) * sets.len()].to_vec(),
            })
            .collect())
    }
}

impl Study for LensCrossValidation {
    /// Checks grids and lens sets.
    fn validate(&self) -> Result<()> {
        let positive =
            |v: &[f64]| !v.is_empty() && v.iter().all(|x| navtwin_core::finite::is_positive(*x));
        if !(positive(&self.correlation_px) && positive(&self.correlation_px_ci)) {
            return Err(ScenarioError::invalid(
                "lens_cross_validation.correlation_px",
                "positive lengths, at least one",
            ));
        }
        if !(positive(&self.rms_px) && positive(&self.rms_px_ci))
            || self.rms_px.len() < 2
            || self.rms_px_ci.len() < 2
        {
            return Err(ScenarioError::invalid(
                "lens_cross_validation.rms_px",
                "at least two positive RMS values (the interpolation needs two)",
            ));
        }
        if self.lens_sets.is_empty() || self.lens_sets_ci.is_empty() {
            return Err(ScenarioError::invalid(
                "lens_cross_validation.lens_sets",
                "empty",
            ));
        }
        Ok(())
    }

    /// One trial: the grid, the one-figure identifications, their verification.
    fn run(&self, ctx: &Context) -> Result<Outcome> {
        let mockup = load_base(ctx, &self.mockup, "lens_cross_validation.mockup")?;
        let robot_s = load_base(ctx, &self.robot, "lens_cross_validation.robot")?;
        let bases = (&mockup, &robot_s);
        let sets = pick_sets(
            ctx.size,
            &self.lens_sets,
            &self.lens_sets_ci,
            "lens_cross_validation.lens_sets",
        )?;
        let lengths = ctx.size.pick(&self.correlation_px, &self.correlation_px_ci);
        let rmss = ctx.size.pick(&self.rms_px, &self.rms_px_ci);
        let grid: Vec<LensField> = lengths
            .iter()
            .flat_map(|&l| {
                rmss.iter().map(move |&r| LensField {
                    rms_px: r,
                    correlation_px: l,
                })
            })
            .collect();
        let cells = self.cells(ctx, bases, &grid, sets)?;
        let mut curves: Vec<Curve> = lengths
            .iter()
            .map(|&l| {
                let mine: Vec<&Cell> = cells
                    .iter()
                    .filter(|c| c.field.correlation_px == l)
                    .collect();
                let fit = |f: fn(&Pair) -> f64| {
                    quadrature_fit(
                        &mine
                            .iter()
                            .map(|c| (c.field.rms_px, c.q(f, 0.5)))
                            .collect::<Vec<_>>(),
                    )
                };
                let (ff, fr) = (fit(fre36), fit(robot));
                let rms_from_fre36 = solve(ff, THESIS_FRE36_MM);
                let rms_from_robot = solve(fr, THESIS_ROBOT_FRE_MM);
                Curve {
                    correlation_px: l,
                    fit_fre36: ff,
                    fit_robot: fr,
                    rms_from_fre36,
                    robot_predicted: eval(fr, rms_from_fre36),
                    rms_from_robot,
                    fre36_predicted: eval(ff, rms_from_robot),
                    robot_verified: None,
                    fre36_verified: None,
                }
            })
            .collect();
        if self.verify {
            let points: Vec<LensField> = curves
                .iter()
                .flat_map(|c| {
                    [c.rms_from_fre36, c.rms_from_robot].map(|r| LensField {
                        rms_px: r,
                        correlation_px: c.correlation_px,
                    })
                })
                .filter(|f| f.rms_px.is_finite())
                .collect();
            let checked = self.cells(ctx, bases, &points, sets)?;
            let find = |r: f64, l: f64| {
                checked
                    .iter()
                    .find(|c| c.field.rms_px == r && c.field.correlation_px == l)
            };
            for c in &mut curves {
                let spread = |cell: &Cell, f: fn(&Pair) -> f64| {
                    [cell.q(f, 0.5), cell.q(f, 0.1), cell.q(f, 0.9)]
                };
                c.robot_verified =
                    find(c.rms_from_fre36, c.correlation_px).map(|cell| spread(cell, robot));
                c.fre36_verified =
                    find(c.rms_from_robot, c.correlation_px).map(|cell| spread(cell, fre36));
            }
        }
        // The joint identification on the same grid: per ℓ the RMS minimising the summed
        // squared log misfits of both interpolated medians (a fine scan), then the best ℓ.
        let joint = curves
            .iter()
            .map(|c| {
                let cost = |r: f64| {
                    (eval(c.fit_fre36, r) / THESIS_FRE36_MM).ln().powi(2)
                        + (eval(c.fit_robot, r) / THESIS_ROBOT_FRE_MM).ln().powi(2)
                };
                let (lo, hi) = (0.5 * rmss[0], 2.0 * rmss[rmss.len() - 1]);
                let best = (0..=2000)
                    .map(|i| lo + (hi - lo) * i as f64 / 2000.0)
                    .min_by(|a, b| cost(*a).total_cmp(&cost(*b)))
                    .unwrap_or(f64::NAN);
                (c.correlation_px, best, cost(best))
            })
            .min_by(|a, b| a.2.total_cmp(&b.2))
            .unwrap_or((f64::NAN, f64::NAN, f64::NAN));
        let mut out = Outcome::default();
        for c in &curves {
            let l = c.correlation_px;
            out.metric(format!("cv_l{l}_rms_from_fre36_px"), c.rms_from_fre36);
            out.metric(format!("cv_l{l}_robot_fre_predicted_mm"), c.robot_predicted);
            out.metric(format!("cv_l{l}_rms_from_robot_px"), c.rms_from_robot);
            out.metric(format!("cv_l{l}_fre36_predicted_mm"), c.fre36_predicted);
            if let Some(v) = c.robot_verified {
                out.metric(format!("cv_l{l}_robot_fre_verified_mm"), v[0]);
            }
            if let Some(v) = c.fre36_verified {
                out.metric(format!("cv_l{l}_fre36_verified_mm"), v[0]);
            }
        }
        let range = |f: &dyn Fn(&Curve) -> f64| {
            curves
                .iter()
                .map(f)
                .filter(|v| v.is_finite())
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                    (a.min(v), b.max(v))
                })
        };
        let best_of = |v: Option<[f64; 3]>, interp: f64| v.map_or(interp, |v| v[0]);
        let robot_range = range(&|c| best_of(c.robot_verified, c.robot_predicted));
        let fre36_range = range(&|c| best_of(c.fre36_verified, c.fre36_predicted));
        out.metric("cv_robot_fre_from_fre36_min_mm", robot_range.0);
        out.metric("cv_robot_fre_from_fre36_max_mm", robot_range.1);
        out.metric("cv_fre36_from_robot_min_mm", fre36_range.0);
        out.metric("cv_fre36_from_robot_max_mm", fre36_range.1);
        out.metric("cv_joint_rms_px", joint.1);
        out.metric("cv_joint_correlation_px", joint.0);
        let opt = |v: Option<[f64; 3]>, i: usize| v.map_or(f64::NAN, |v| v[i]);
        out.table(
            "lens_cross_validation",
            &[
                "correlation_px",
                "rms_from_fre36_px",
                "robot_fre_predicted_mm",
                "robot_fre_verified_median_mm",
                "robot_fre_verified_p10_mm",
                "robot_fre_verified_p90_mm",
                "rms_from_robot_px",
                "fre36_predicted_mm",
                "fre36_verified_median_mm",
                "fre36_verified_p10_mm",
                "fre36_verified_p90_mm",
            ],
            curves
                .iter()
                .map(|c| {
                    [
                        c.correlation_px,
                        c.rms_from_fre36,
                        c.robot_predicted,
                        opt(c.robot_verified, 0),
                        opt(c.robot_verified, 1),
                        opt(c.robot_verified, 2),
                        c.rms_from_robot,
                        c.fre36_predicted,
                        opt(c.fre36_verified, 0),
                        opt(c.fre36_verified, 1),
                        opt(c.fre36_verified, 2),
                    ]
                    .map(num)
                    .to_vec()
                })
                .collect(),
        );
        out.table(
            "lens_cross_validation_grid",
            &[
                "rms_px",
                "correlation_px",
                "lens_sets",
                "fre36_median_mm",
                "robot_fre_median_mm",
            ],
            cells
                .iter()
                .map(|c| {
                    vec![
                        num(c.field.rms_px),
                        num(c.field.correlation_px),
                        c.pairs.len().to_string(),
                        num(c.q(fre36, 0.5)),
                        num(c.q(robot, 0.5)),
                    ]
                })
                .collect(),
        );
        let curve = |label: &str, f: &dyn Fn(&Curve) -> f64, style: Style| Series {
            label: label.into(),
            points: curves.iter().map(|c| (c.correlation_px, f(c))).collect(),
            style,
        };
        out.plots.push(curves_against_references(
            "cv_robot_fre_from_fre36",
            "Robot FRE predicted from FRE36 alone, against ℓ",
            "correlation length ℓ (px)",
            "robot FRE (mm)",
            vec![
                curve("interpolated", &|c| c.robot_predicted, Style::Line),
                curve(
                    "run, median of lens sets",
                    &|c| opt(c.robot_verified, 0),
                    Style::Points,
                ),
                curve(
                    "run, 10th pct",
                    &|c| opt(c.robot_verified, 1),
                    Style::Points,
                ),
                curve(
                    "run, 90th pct",
                    &|c| opt(c.robot_verified, 2),
                    Style::Points,
                ),
            ],
            &[
                (THESIS_ROBOT_FRE_MM, "thesis 0.350 mm".into()),
                (0.85 * THESIS_ROBOT_FRE_MM, "band −15 %".into()),
                (1.15 * THESIS_ROBOT_FRE_MM, "band +15 %".into()),
            ],
        ));
        out.plots.push(curves_against_references(
            "cv_fre36_from_robot",
            "FRE36 predicted from the robot FRE alone, against ℓ",
            "correlation length ℓ (px)",
            "FRE36 (mm)",
            vec![
                curve("interpolated", &|c| c.fre36_predicted, Style::Line),
                curve(
                    "run, median of lens sets",
                    &|c| opt(c.fre36_verified, 0),
                    Style::Points,
                ),
                curve(
                    "run, 10th pct",
                    &|c| opt(c.fre36_verified, 1),
                    Style::Points,
                ),
                curve(
                    "run, 90th pct",
                    &|c| opt(c.fre36_verified, 2),
                    Style::Points,
                ),
            ],
            &[
                (THESIS_FRE36_MM, "thesis 0.219 mm".into()),
                (0.20063, "Table 6.6 lowest".into()),
                (0.23664, "Table 6.6 highest".into()),
            ],
        ));
        out.notes.push(format!(
            "lens_cross_validation over {} lens sets: from FRE36 alone (RMS solved per ℓ) the robot FRE is predicted \
             {:.3}–{:.3} mm over ℓ = {:?} px (thesis {THESIS_ROBOT_FRE_MM}); from the robot FRE alone FRE36 is \
             predicted {:.3}–{:.3} mm (thesis {THESIS_FRE36_MM}); the joint fit on this grid: {:.3} px, ℓ = {} px.",
            sets.len(),
            robot_range.0,
            robot_range.1,
            lengths,
            fre36_range.0,
            fre36_range.1,
            joint.1,
            joint.0
        ));
        Ok(out)
    }
}
