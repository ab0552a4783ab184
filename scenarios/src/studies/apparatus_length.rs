//! Apparatus-length compensation (thesis §7.1): a grid whose points also carry Euler
//! offsets of ±π/36 rad per axis, measured as in §7 and registered with the caliper length;
//! then the thesis' sweep of emulated lengths with a 6th-order polynomial fit of FRE(length)
//! and its minimum; and, as a direct alternative, a joint least-squares estimate of the
//! tool-offset vector together with K_T_R (alternating exact minimisation over K_T_R by SVD
//! and over the offset in closed form, which decreases the squared error at every step).

use super::robot_registration::{GRID_HEADER, GridSpec, grid_table, heatmaps};
use crate::error::{Result, ScenarioError};
use crate::outcome::{Outcome, nums};
use crate::plots::{Plot, Series, Style};
use crate::polyfit::Polynomial;
use crate::printed::thesis_value;
use crate::study::{Context, Study};
use nalgebra::{Point3, Rotation3, Vector3};
use navtwin_core::registration::{residuals, rms};
use navtwin_core::{Pose, fit_rigid, register};
use navtwin_lab::calibrated_tracker::CalibratedTracker;
use navtwin_lab::robot_cell::RobotCell;
use navtwin_lab::seeds::stage_rng;
use rand::RngExt;
use serde::{Deserialize, Serialize};

/// `kind = "apparatus_length"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ApparatusLength {
    /// The grid (with its orientation offsets).
    pub grid: GridSpec,
    /// Emulated lengths from…to (mm).
    pub sweep_mm: [f64; 2],
    /// Sweep step at full size (mm).
    pub step_mm: f64,
    /// Sweep step at CI size (mm).
    pub step_mm_ci: f64,
    /// Degree of the fitted polynomial.
    pub poly_order: usize,
    /// Orientation offsets (rad) of the noise-free study of how FRE grows with the spread.
    pub angle_spreads_rad: Vec<f64>,
}

/// Sphere centres in R for an emulated rod of `length_mm` on the commanded flange poses.
fn assumed(r_t_f: &[Pose], offset_f: &Vector3<f64>) -> Vec<Point3<f64>> {
    r_t_f
        .iter()
        .map(|t| t.transform_point(&Point3::from(*offset_f)))
        .collect()
}

fn rod(length_mm: f64) -> Vector3<f64> {
    Vector3::new(0.0, 0.0, length_mm)
}

/// Joint least squares of `K_T_R` and the tool offset in F: returns (K_T_R, offset, FRE).
pub fn joint_offset_fit(
    measured_k: &[Point3<f64>],
    r_t_f: &[Pose],
    start: Vector3<f64>,
) -> Result<(Pose, Vector3<f64>, f64)> {
    let mut offset = start;
    let mut k_t_r = fit_rigid(measured_k, &assumed(r_t_f, &offset))?;
    for _ in 0..10_000 {
        let r_t_k = k_t_r.inverse();
        let sum = measured_k
            .iter()
            .zip(r_t_f)
            .fold(Vector3::zeros(), |acc, (k, t)| {
                acc + t
                    .inverse()
                    .transform_point(&r_t_k.transform_point(k))
                    .coords
            });
        let next = sum / measured_k.len() as f64;
        let step = (next - offset).norm();
        offset = next;
        k_t_r = fit_rigid(measured_k, &assumed(r_t_f, &offset))?;
        if step < 1e-10 {
            break;
        }
    }
    let fre = rms(&residuals(&k_t_r, measured_k, &assumed(r_t_f, &offset)));
    Ok((k_t_r, offset, fre))
}

/// The thesis' sweep of emulated lengths and its polynomial fit.
#[derive(Debug, Clone)]
pub struct Sweep {
    /// Emulated lengths (mm).
    pub lengths: Vec<f64>,
    /// FRE at each (mm).
    pub fres: Vec<f64>,
    /// The fitted polynomial.
    pub poly: Polynomial,
    /// The fit's minimum: the effective length (mm).
    pub length_mm: f64,
    /// The fitted FRE there (mm).
    pub fit_fre_mm: f64,
}

impl ApparatusLength {
    /// Sweeps the emulated length over the measured grid and fits the polynomial.
    pub fn sweep(
        &self,
        ctx: &Context,
        measured_k: &[Point3<f64>],
        flanges: &[Pose],
    ) -> Result<Sweep> {
        let [lo, hi] = self.sweep_mm;
        let step = ctx.size.pick(self.step_mm, self.step_mm_ci);
        let n = ((hi - lo) / step).round() as usize;
        let lengths: Vec<f64> = (0..=n).map(|i| lo + step * i as f64).collect();
        let fres = lengths
            .iter()
            .map(|&l| Ok(register(measured_k, &assumed(flanges, &rod(l)))?.fre_rms))
            .collect::<Result<Vec<f64>>>()?;
        let poly = Polynomial::fit(&lengths, &fres, self.poly_order)?;
        let (length_mm, fit_fre_mm) = poly.minimum(lo, hi);
        Ok(Sweep {
            lengths,
            fres,
            poly,
            length_mm,
            fit_fre_mm,
        })
    }

    /// K_T_R with the effective length: drives and measures the grid on `lab`, sweeps,
    /// and registers with the fit's minimum. Returns (K_T_R, effective length).
    pub fn calibrate(&self, ctx: &Context, lab: &CalibratedTracker) -> Result<(Pose, f64)> {
        let run = self.grid.run(ctx, lab)?;
        let flanges: Vec<Pose> = run.visits.iter().map(|v| v.r_t_f).collect();
        let sweep = self.sweep(ctx, &run.measured_k, &flanges)?;
        let reg = register(&run.measured_k, &assumed(&flanges, &rod(sweep.length_mm)))?;
        Ok((reg.fixed_t_moving, sweep.length_mm))
    }

    /// Noise-free FRE of the caliper length against the true one, for orientation
    /// offsets of ±`spread` on the same grid (what the length error alone produces).
    fn geometric_fre(&self, ctx: &Context, targets: &[Point3<f64>], spread: f64) -> Result<f64> {
        let r = &ctx.scenario.params.robot;
        let mut rng = stage_rng(ctx.seed, &format!("apparatus/spread/{spread}"));
        let (nominal, truth): (Vec<Point3<f64>>, Vec<Point3<f64>>) = targets
            .iter()
            .map(|p| {
                let mut s = || {
                    if rng.random::<bool>() {
                        spread
                    } else {
                        -spread
                    }
                };
                let (rz, ry, rx) = (s(), s(), s());
                let rot = RobotCell::base_orientation() * Rotation3::from_euler_angles(rx, ry, rz);
                let flange = Pose::from_parts(rot, p.coords - rot * rod(r.apparatus_nominal_mm));
                (
                    flange.transform_point(&Point3::from(rod(r.apparatus_nominal_mm))),
                    flange.transform_point(&Point3::from(rod(r.apparatus_true_mm))),
                )
            })
            .unzip();
        Ok(register(&truth, &nominal)?.fre_rms)
    }
}

impl Study for ApparatusLength {
    /// Checks grid, sweep and fit.
    fn validate(&self) -> Result<()> {
        self.grid.validate()?;
        let [lo, hi] = self.sweep_mm;
        let ok = lo.is_finite() && hi.is_finite() && lo > 0.0 && hi > lo;
        let steps_ok = [self.step_mm, self.step_mm_ci].iter().all(|s| {
            navtwin_core::finite::is_positive(*s) && (hi - lo) / s > (self.poly_order + 1) as f64
        });
        if !ok || !steps_ok || self.poly_order == 0 {
            return Err(ScenarioError::invalid(
                "apparatus_length sweep",
                "need 0 < from < to and more steps than polynomial coefficients",
            ));
        }
        if self
            .angle_spreads_rad
            .iter()
            .any(|a| !navtwin_core::finite::is_non_negative(*a))
        {
            return Err(ScenarioError::invalid(
                "angle_spreads_rad",
                "must be finite and ≥ 0",
            ));
        }
        Ok(())
    }

    /// One trial.
    fn run(&self, ctx: &Context) -> Result<Outcome> {
        let params = &ctx.scenario.params;
        let lab = ctx.lab()?;
        let run = self.grid.run(ctx, &lab)?;
        let flanges: Vec<Pose> = run.visits.iter().map(|v| v.r_t_f).collect();
        let nominal = params.robot.apparatus_nominal_mm;
        let truth = params.robot.apparatus_true_mm;
        let mut out = Outcome::default();
        let at_nominal = register(&run.measured_k, &assumed(&flanges, &rod(nominal)))?;
        out.metric("robot_angles_fre_mm", at_nominal.fre_rms);
        let targets: Vec<Point3<f64>> = run.visits.iter().map(|v| v.intended_r).collect();
        out.metric(
            "robot_angles_fre_geometric_mm",
            self.geometric_fre(ctx, &targets, self.grid.angle_offset_rad)?,
        );
        // The thesis' sweep and fit.
        let Sweep {
            lengths,
            fres,
            poly,
            length_mm: l_est,
            fit_fre_mm: fre_fit,
        } = self.sweep(ctx, &run.measured_k, &flanges)?;
        let compensated = register(&run.measured_k, &assumed(&flanges, &rod(l_est)))?;
        out.metric("effective_length_mm", l_est);
        out.metric("effective_length_error_mm", (l_est - truth).abs());
        out.metric("compensated_fre_mm", compensated.fre_rms);
        out.metric("fit_minimum_fre_mm", fre_fit);
        // The direct joint estimate.
        let (_, offset, joint_fre) = joint_offset_fit(&run.measured_k, &flanges, rod(nominal))?;
        out.metric("joint_offset_x_mm", offset.x);
        out.metric("joint_offset_y_mm", offset.y);
        out.metric("joint_offset_z_mm", offset.z);
        out.metric("joint_offset_error_mm", (offset - rod(truth)).norm());
        out.metric("joint_fre_mm", joint_fre);
        // Reports.
        out.table(
            "apparatus_sweep",
            &["length_mm", "fre_mm", "fit_mm"],
            lengths
                .iter()
                .zip(&fres)
                .map(|(&l, &f)| nums(&[l, f, poly.eval(l)]))
                .collect(),
        );
        // The thesis' two figures of this sweep (§7.1), at the lengths it gives them.
        let angles_thesis = thesis_value("robot_angles_fre_mm").unwrap_or(f64::NAN);
        let compensated_thesis = thesis_value("compensated_fre_mm").unwrap_or(f64::NAN);
        out.plots.push(Plot::Lines {
            name: "fre_vs_apparatus_length".into(),
            title: "FRE of K_T_R against the emulated apparatus length".into(),
            x_label: "apparatus length (mm)".into(),
            y_label: "FRE (mm)".into(),
            series: vec![
                Series {
                    label: "registration".into(),
                    points: lengths.iter().copied().zip(fres.iter().copied()).collect(),
                    style: Style::Points,
                },
                Series {
                    label: format!("order-{} polynomial fit", self.poly_order),
                    points: lengths.iter().map(|&l| (l, poly.eval(l))).collect(),
                    style: Style::Line,
                },
            ],
            marks: [
                (
                    l_est,
                    fre_fit,
                    format!("twin's minimum {l_est:.3} mm, {fre_fit:.3} mm"),
                ),
                (
                    nominal,
                    angles_thesis,
                    format!("thesis §7.1: {angles_thesis} mm at the {nominal} mm caliper length"),
                ),
                (
                    truth,
                    compensated_thesis,
                    format!("thesis §7.1: {compensated_thesis} mm at its effective {truth} mm"),
                ),
            ]
            .into_iter()
            .filter(|m| m.1.is_finite())
            .collect(),
        });
        let spreads = self
            .angle_spreads_rad
            .iter()
            .map(|&a| self.geometric_fre(ctx, &targets, a).map(|f| (a, f)))
            .collect::<Result<Vec<_>>>()?;
        out.table(
            "fre_vs_angle_spread",
            &["angle_offset_rad", "angle_offset_deg", "fre_geometric_mm"],
            spreads
                .iter()
                .map(|&(a, f)| nums(&[a, a.to_degrees(), f]))
                .collect(),
        );
        out.plots.push(Plot::Lines {
            name: "fre_vs_angle_spread".into(),
            title: format!(
                "Noise-free FRE of a {:.3} mm length error against the orientation offsets",
                (nominal - truth).abs()
            ),
            x_label: "orientation offset per Euler angle (deg)".into(),
            y_label: "FRE (mm)".into(),
            series: vec![Series {
                label: "length error alone".into(),
                points: spreads.iter().map(|&(a, f)| (a.to_degrees(), f)).collect(),
                style: Style::Line,
            }],
            marks: vec![],
        });
        out.table(
            "apparatus_grid_nominal",
            &GRID_HEADER,
            grid_table(&run, &at_nominal.residuals),
        );
        out.plots.extend(heatmaps(
            "apparatus_nominal",
            "K_T_R with the caliper length",
            &run.points,
            &at_nominal.residuals,
        ));
        out.plots.extend(heatmaps(
            "apparatus_compensated",
            "K_T_R with the effective length",
            &run.points,
            &compensated.residuals,
        ));
        out.notes.push(format!(
            "apparatus_length: caliper {nominal} mm gives FRE {:.3} mm (thesis 1.945 mm; the length error alone \
             gives {:.3} mm noise-free); the fit's minimum is at {l_est:.3} mm (true {truth} mm), FRE {:.3} mm; \
             the joint fit finds the offset ({:.3}, {:.3}, {:.3}) mm with FRE {joint_fre:.3} mm.",
            at_nominal.fre_rms,
            out.get("robot_angles_fre_geometric_mm").unwrap_or(f64::NAN),
            compensated.fre_rms,
            offset.x,
            offset.y,
            offset.z,
        ));
        Ok(out)
    }
}
