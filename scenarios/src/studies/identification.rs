//! The identification of the lenses' residual field, rerun from nothing (issue 17,
//! point 2): the scan table of docs/fidelity.md, the fitted RMS and the lens-set selection.
//!
//! * **Scan** — for each row (RMS, ℓ, lens sets 1..n) the whole thesis suite runs on every
//!   lens set with the suite's member seeds (`stage_seed(seed, member)`, as `navtwin run`),
//!   and the medians over lens sets of FRE₃₆, TRE₁₈, K_T_R FRE, compensated FRE and pivot
//!   residual are tabled.
//! * **Fit** — at the fit's field (ℓ fixed, RMS `fit.rms_px`), the medians of FRE₃₆ and the
//!   robot FRE over the fit's lens sets are pooled; assuming both figures proportional to the
//!   RMS there, the RMS is scaled by the factor that minimises the sum of squared log
//!   misfits to the thesis' 0.219 and 0.350 mm: exp(mean of log(thesis / median)). This is
//!   our reading of docs/fidelity.md's "least squares in the logarithms of the two medians …
//!   pooled …, scaled".
//! * **Medoid** — over the medoid's lens sets at the medoid's field, the lens set whose
//!   thesis figures lie closest, summed squared log distance, to the ensemble's medians
//!   (every figure of [`crate::thesis::FIGURES`] the suite gives with a positive value).

use super::lens_sets::{LensField, on_lenses};
use super::suite::members_of;
use crate::error::{Result, ScenarioError};
use crate::outcome::{Outcome, num};
use crate::stats::quantile_sorted;
use crate::study::{Context, Scenario, Study};
use crate::thesis::FIGURES;
use navtwin_lab::seeds::stage_seed;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// A field and how many lens sets (1..=n) it runs on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScanRow {
    /// RMS (px).
    pub rms_px: f64,
    /// Correlation length (px).
    pub correlation_px: f64,
    /// Lens sets 1..=n.
    pub sets: u64,
}

/// A field and the lens sets it runs on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pool {
    /// RMS (px).
    pub rms_px: f64,
    /// Correlation length (px).
    pub correlation_px: f64,
    /// The lens sets.
    pub lens_sets: Vec<u64>,
}

/// `kind = "identification"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Identification {
    /// The thesis suite (e.g. `thesis.toml`), relative to this file.
    pub suite: String,
    /// The scan at full size.
    pub scan: Vec<ScanRow>,
    /// The scan at CI size.
    pub scan_ci: Vec<ScanRow>,
    /// The pooled fit at full size.
    pub fit: Pool,
    /// The pooled fit at CI size.
    pub fit_ci: Pool,
    /// The medoid's ensemble at full size.
    pub medoid: Pool,
    /// The medoid's ensemble at CI size.
    pub medoid_ci: Pool,
}

/// The thesis' values the fit aims at: FRE₃₆ (centre of Table 6.6's band), robot FRE (§7).
const TARGETS: [(&str, f64); 2] = [("fixed_fre36_mm", 0.219), ("robot_fre_mm", 0.350)];
/// The scan table's columns.
const COLUMNS: [&str; 5] = [
    "fixed_fre36_mm",
    "fixed_tre18_mm",
    "robot_fre_mm",
    "compensated_fre_mm",
    "pivot_rms_mm",
];

/// The thesis figures of one suite run (key, value), in [`FIGURES`] order.
type Figures = Vec<(&'static str, f64)>;

impl Identification {
    /// The suite's members on one lens set and field, each run as the suite runs it.
    fn thesis_run(
        ctx: &Context,
        members: &[Scenario],
        lens: u64,
        field: LensField,
    ) -> Result<Figures> {
        let mut out = Outcome::default();
        for m in members {
            let s = on_lenses(m, lens, Some(field))?;
            let sub = Context {
                scenario: &s,
                seed: stage_seed(ctx.seed, &m.file.name),
                size: ctx.size,
            };
            out.extend(s.file.study.run(&sub)?);
        }
        Ok(FIGURES
            .iter()
            .filter_map(|f| out.get(f.key).map(|v| (f.key, v)))
            .collect())
    }

    /// Every (field, lens set) job's figures, in parallel, in job order.
    fn runs(
        ctx: &Context,
        members: &[Scenario],
        jobs: &[(LensField, u64)],
    ) -> Result<Vec<Figures>> {
        jobs.par_iter()
            .map(|&(f, l)| Self::thesis_run(ctx, members, l, f))
            .collect()
    }
}

impl Study for Identification {
    /// Checks rows and pools.
    fn validate(&self) -> Result<()> {
        let field_ok = |r: f64, l: f64| {
            navtwin_core::finite::is_positive(r) && navtwin_core::finite::is_positive(l)
        };
        let rows_ok = |rows: &[ScanRow]| {
            !rows.is_empty()
                && rows
                    .iter()
                    .all(|r| field_ok(r.rms_px, r.correlation_px) && r.sets > 0)
        };
        let pool_ok = |p: &Pool| field_ok(p.rms_px, p.correlation_px) && !p.lens_sets.is_empty();
        if !(rows_ok(&self.scan) && rows_ok(&self.scan_ci)) {
            return Err(ScenarioError::invalid(
                "identification.scan",
                "rows with positive rms_px, correlation_px and sets",
            ));
        }
        if ![&self.fit, &self.fit_ci, &self.medoid, &self.medoid_ci]
            .iter()
            .all(|p| pool_ok(p))
        {
            return Err(ScenarioError::invalid(
                "identification.fit / medoid",
                "a positive field and at least one lens set",
            ));
        }
        Ok(())
    }

    /// One trial: scan, fit, medoid.
    fn run(&self, ctx: &Context) -> Result<Outcome> {
        let members = members_of(ctx, &self.suite, "identification.suite")?;
        let field = |r: f64, l: f64| LensField {
            rms_px: r,
            correlation_px: l,
        };
        let scan = ctx.size.pick(&self.scan, &self.scan_ci);
        let fit = ctx.size.pick(&self.fit, &self.fit_ci);
        let medoid = ctx.size.pick(&self.medoid, &self.medoid_ci);
        // All jobs at once; identical (field, lens set) pairs run once.
        let mut jobs: Vec<(LensField, u64)> = Vec::new();
        let add = |f: LensField, l: u64, jobs: &mut Vec<(LensField, u64)>| {
            if !jobs.iter().any(|j| j.0 == f && j.1 == l) {
                jobs.push((f, l));
            }
        };
        for r in scan {
            for l in 1..=r.sets {
                add(field(r.rms_px, r.correlation_px), l, &mut jobs);
            }
        }
        for p in [fit, medoid] {
            for &l in &p.lens_sets {
                add(field(p.rms_px, p.correlation_px), l, &mut jobs);
            }
        }
        let results = Self::runs(ctx, &members, &jobs)?;
        let figures_of = |f: LensField, l: u64| -> Option<&Figures> {
            jobs.iter()
                .position(|j| j.0 == f && j.1 == l)
                .map(|i| &results[i])
        };
        let median_of = |runs: &[&Figures], key: &str| {
            let mut v: Vec<f64> = runs
                .iter()
                .filter_map(|r| r.iter().find(|(k, _)| *k == key).map(|(_, v)| *v))
                .collect();
            v.sort_by(f64::total_cmp);
            quantile_sorted(&v, 0.5)
        };
        let mut out = Outcome::default();
        // The scan.
        let mut rows = Vec::new();
        for r in scan {
            let f = field(r.rms_px, r.correlation_px);
            let runs: Vec<&Figures> = (1..=r.sets).filter_map(|l| figures_of(f, l)).collect();
            let mut row = vec![num(r.rms_px), num(r.correlation_px), r.sets.to_string()];
            row.extend(COLUMNS.iter().map(|k| num(median_of(&runs, k))));
            rows.push(row);
        }
        let mut header = vec!["rms_px", "correlation_px", "sets"];
        header.extend(COLUMNS);
        out.table("identification_scan", &header, rows);
        // The fit.
        let ff = field(fit.rms_px, fit.correlation_px);
        let pooled: Vec<&Figures> = fit
            .lens_sets
            .iter()
            .filter_map(|&l| figures_of(ff, l))
            .collect();
        let logs: Vec<f64> = TARGETS
            .iter()
            .map(|(k, t)| (t / median_of(&pooled, k)).ln())
            .collect();
        let scale = (logs.iter().sum::<f64>() / logs.len() as f64).exp();
        let fitted = fit.rms_px * scale;
        out.metric("id_fit_fre36_median_mm", median_of(&pooled, TARGETS[0].0));
        out.metric(
            "id_fit_robot_fre_median_mm",
            median_of(&pooled, TARGETS[1].0),
        );
        out.metric("id_fitted_rms_px", fitted);
        out.metric("id_fitted_correlation_px", fit.correlation_px);
        // The medoid.
        let mf = field(medoid.rms_px, medoid.correlation_px);
        let ensemble: Vec<(u64, &Figures)> = medoid
            .lens_sets
            .iter()
            .filter_map(|&l| figures_of(mf, l).map(|f| (l, f)))
            .collect();
        let runs: Vec<&Figures> = ensemble.iter().map(|(_, f)| *f).collect();
        let medians: Vec<(&str, f64)> = FIGURES
            .iter()
            .map(|f| (f.key, median_of(&runs, f.key)))
            .filter(|(_, m)| m.is_finite() && *m > 0.0)
            .collect();
        let distance = |f: &Figures| {
            medians
                .iter()
                .filter_map(|(k, m)| {
                    f.iter()
                        .find(|(key, _)| key == k)
                        .filter(|(_, v)| *v > 0.0)
                        .map(|(_, v)| (v / m).ln().powi(2))
                })
                .sum::<f64>()
        };
        let mut distances: Vec<(u64, f64)> =
            ensemble.iter().map(|(l, f)| (*l, distance(f))).collect();
        distances.sort_by(|a, b| a.1.total_cmp(&b.1));
        let chosen = distances.first().map_or(f64::NAN, |d| d.0 as f64);
        out.metric("id_medoid_lens_set", chosen);
        out.table(
            "identification_medoid",
            &["lens_set", "log_distance_sq"],
            distances
                .iter()
                .map(|(l, d)| vec![l.to_string(), num(*d)])
                .collect(),
        );
        let mut header = vec!["lens_set"];
        header.extend(FIGURES.iter().map(|f| f.key));
        out.table(
            "identification_medoid_figures",
            &header,
            ensemble
                .iter()
                .map(|(l, f)| {
                    let mut row = vec![l.to_string()];
                    row.extend(FIGURES.iter().map(|g| {
                        num(f
                            .iter()
                            .find(|(k, _)| *k == g.key)
                            .map_or(f64::NAN, |(_, v)| *v))
                    }));
                    row
                })
                .collect(),
        );
        out.notes.push(format!(
            "identification: at ℓ = {} px, {} px over {} lens sets the medians are FRE36 {:.3} and robot FRE {:.3} mm; \
             scaled to the thesis' 0.219 and 0.350 mm: rms {:.3} px. Medoid of {} lens sets at {} px / {} px over {} \
             figures: lens set {} (then {}).",
            fit.correlation_px,
            fit.rms_px,
            pooled.len(),
            median_of(&pooled, TARGETS[0].0),
            median_of(&pooled, TARGETS[1].0),
            fitted,
            ensemble.len(),
            medoid.rms_px,
            medoid.correlation_px,
            medians.len(),
            chosen,
            distances
                .iter()
                .skip(1)
                .take(3)
                .map(|(l, d)| format!("{l}: {d:.3}"))
                .collect::<Vec<_>>()
                .join(", ")
        ));
        Ok(out)
    }
}
