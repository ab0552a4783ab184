//! TRE against the number and layout of fiducials, Monte Carlo next to the prediction of
//! Fitzpatrick, West & Maurer 1998 (IEEE TMI 17(5)), with synthetic isotropic FLE.
//!
//! The candidates are the mock-up's 36 fiducials (in M). For each layout rule and count n
//! the study picks n of them, then draws `inner_trials` FLE realisations (3-D Gaussian,
//! RMS `fle_rms_mm`), registers the perturbed fiducials onto the true ones and measures
//! FRE and the TRE at the target; the RMS over draws is compared with FWM's expectation.

use crate::error::{Result, ScenarioError};
use crate::outcome::{Outcome, num};
use crate::plots::{Plot, Series, Style};
use crate::stats::rms;
use crate::study::{Context, Study};
use nalgebra::{Point3, Vector3};
use navtwin_core::error_prediction::predict;
use navtwin_core::fit_rigid;
use navtwin_core::registration::residuals;
use navtwin_lab::calibrated_tracker::mockup_fiducials_m;
use navtwin_lab::seeds::stage_rng;
use rand::seq::SliceRandom;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// How n fiducials are chosen from the candidates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LayoutRule {
    /// Farthest-point order from the first candidate: as spread out as possible.
    Spread,
    /// A seeded random subset (new for every trial).
    Random,
    /// The n candidates nearest the first corner: clustered on one side of the block.
    Clustered,
}

impl LayoutRule {
    fn name(self) -> &'static str {
        match self {
            LayoutRule::Spread => "spread",
            LayoutRule::Random => "random",
            LayoutRule::Clustered => "clustered",
        }
    }
}

/// `kind = "fiducial_layout"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FiducialLayout {
    /// RMS of the 3-D fiducial localisation error (mm).
    pub fle_rms_mm: f64,
    /// Fiducial counts to compare (each ≥ 3, at most the 36 candidates).
    pub counts: Vec<usize>,
    /// Layout rules to compare.
    pub layouts: Vec<LayoutRule>,
    /// The target in M (mm).
    pub target_m: [f64; 3],
    /// FLE draws per (layout, count) at full size.
    pub inner_trials: usize,
    /// FLE draws per (layout, count) at CI size.
    pub inner_trials_ci: usize,
}

/// Farthest-point ordering of `points`, starting from index 0.
fn farthest_point_order(points: &[Point3<f64>]) -> Vec<usize> {
    let mut order = vec![0];
    let mut d: Vec<f64> = points.iter().map(|p| (p - points[0]).norm()).collect();
    while order.len() < points.len() {
        let next = (0..points.len())
            .filter(|i| !order.contains(i))
            .max_by(|&a, &b| d[a].total_cmp(&d[b]))
            .unwrap_or(0);
        order.push(next);
        for (i, p) in points.iter().enumerate() {
            d[i] = d[i].min((p - points[next]).norm());
        }
    }
    order
}

/// One (layout, count) cell of the study.
struct Cell {
    rule: LayoutRule,
    n: usize,
    fre_mc: f64,
    tre_mc: f64,
    fre_fwm: f64,
    tre_fwm: f64,
    tre_draws: Vec<f64>,
}

impl FiducialLayout {
    fn choose(
        &self,
        rule: LayoutRule,
        n: usize,
        all: &[Point3<f64>],
        seed: u64,
    ) -> Vec<Point3<f64>> {
        let idx: Vec<usize> = match rule {
            LayoutRule::Spread => farthest_point_order(all)[..n].to_vec(),
            LayoutRule::Random => {
                let mut i: Vec<usize> = (0..all.len()).collect();
                i.shuffle(&mut stage_rng(seed, &format!("layout/random/{n}")));
                i[..n].to_vec()
            }
            LayoutRule::Clustered => {
                let mut i: Vec<usize> = (0..all.len()).collect();
                i.sort_by(|&a, &b| {
                    (all[a] - all[0])
                        .norm()
                        .total_cmp(&(all[b] - all[0]).norm())
                });
                i[..n].to_vec()
            }
        };
        idx.into_iter().map(|i| all[i]).collect()
    }

    fn cell(
        &self,
        rule: LayoutRule,
        n: usize,
        draws: usize,
        all: &[Point3<f64>],
        seed: u64,
    ) -> Result<Cell> {
        let fiducials = self.choose(rule, n, all, seed);
        let target = Point3::from(Vector3::from(self.target_m));
        let fwm = predict(&fiducials, self.fle_rms_mm, &[target])?;
        let sigma = self.fle_rms_mm / 3f64.sqrt();
        let mut rng = stage_rng(seed, &format!("fle/{}/{n}", rule.name()));
        let mut fre_sq = 0.0;
        let mut tre_draws = Vec::with_capacity(draws);
        let mut measured = fiducials.clone();
        for _ in 0..draws {
            for (m, f) in measured.iter_mut().zip(&fiducials) {
                let e: Vector3<f64> = Vector3::from_fn(|_, _| StandardNormal.sample(&mut rng));
                *m = f + e * sigma;
            }
            let m_t_k = fit_rigid(&fiducials, &measured)?;
            fre_sq += rms(&residuals(&m_t_k, &fiducials, &measured)).powi(2);
            tre_draws.push((m_t_k.transform_point(&target) - target).norm());
        }
        Ok(Cell {
            rule,
            n,
            fre_mc: (fre_sq / draws as f64).sqrt(),
            tre_mc: rms(&tre_draws),
            fre_fwm: fwm.fre_rms,
            tre_fwm: fwm.tre_rms[0],
            tre_draws,
        })
    }
}

impl Study for FiducialLayout {
    /// Checks FLE, counts and draws.
    fn validate(&self) -> Result<()> {
        if !navtwin_core::finite::is_positive(self.fle_rms_mm) {
            return Err(ScenarioError::invalid("fle_rms_mm", "must be > 0"));
        }
        if self.counts.is_empty() || self.counts.iter().any(|&n| !(3..=36).contains(&n)) {
            return Err(ScenarioError::invalid("counts", "each must be in 3..=36"));
        }
        if self.layouts.is_empty() || self.inner_trials < 2 || self.inner_trials_ci < 2 {
            return Err(ScenarioError::invalid(
                "layouts / inner_trials",
                "need a layout and at least 2 draws",
            ));
        }
        Ok(())
    }

    /// One trial: every (layout, count) cell, in parallel.
    fn run(&self, ctx: &Context) -> Result<Outcome> {
        let all = mockup_fiducials_m();
        let draws = ctx.size.pick(self.inner_trials, self.inner_trials_ci);
        let jobs: Vec<(LayoutRule, usize)> = self
            .layouts
            .iter()
            .flat_map(|&r| self.counts.iter().map(move |&n| (r, n)))
            .collect();
        let cells = jobs
            .par_iter()
            .map(|&(r, n)| self.cell(r, n, draws, &all, ctx.seed))
            .collect::<Result<Vec<Cell>>>()?;
        let mut out = Outcome::default();
        let mut worst: f64 = 0.0;
        for c in &cells {
            let tag = format!("{}_n{}", c.rule.name(), c.n);
            out.metric(format!("tre_mc_{tag}_mm"), c.tre_mc);
            out.metric(format!("tre_fwm_{tag}_mm"), c.tre_fwm);
            worst = worst.max((c.tre_mc / c.tre_fwm - 1.0).abs());
        }
        out.metric("fwm_tre_max_rel_dev", worst);
        out.table(
            "fiducial_layout",
            &[
                "layout",
                "n",
                "fre_mc_mm",
                "fre_fwm_mm",
                "tre_mc_mm",
                "tre_fwm_mm",
            ],
            cells
                .iter()
                .map(|c| {
                    vec![
                        c.rule.name().to_string(),
                        c.n.to_string(),
                        num(c.fre_mc),
                        num(c.fre_fwm),
                        num(c.tre_mc),
                        num(c.tre_fwm),
                    ]
                })
                .collect(),
        );
        let mut series = Vec::new();
        for &rule in &self.layouts {
            let mine: Vec<&Cell> = cells.iter().filter(|c| c.rule == rule).collect();
            series.push(Series {
                label: format!("{} Monte Carlo", rule.name()),
                points: mine.iter().map(|c| (c.n as f64, c.tre_mc)).collect(),
                style: Style::Points,
            });
            series.push(Series {
                label: format!("{} FWM", rule.name()),
                points: mine.iter().map(|c| (c.n as f64, c.tre_fwm)).collect(),
                style: Style::Line,
            });
        }
        out.plots.push(Plot::Lines {
            name: "tre_vs_fiducials".into(),
            title: format!("RMS TRE at the target, FLE {} mm RMS", self.fle_rms_mm),
            x_label: "number of fiducials".into(),
            y_label: "TRE (mm)".into(),
            series,
            marks: vec![],
        });
        for c in cells
            .iter()
            .filter(|c| c.n == *self.counts.iter().max().unwrap_or(&36))
        {
            out.plots.push(Plot::Histogram {
                name: format!("tre_hist_{}_n{}", c.rule.name(), c.n),
                title: format!(
                    "TRE over {draws} FLE draws, {} layout, n = {}",
                    c.rule.name(),
                    c.n
                ),
                x_label: "TRE (mm)".into(),
                values: c.tre_draws.clone(),
                bins: 40,
                references: vec![
                    (c.tre_fwm, "FWM RMS TRE".into()),
                    (c.tre_mc, "Monte Carlo RMS TRE".into()),
                ],
            });
        }
        out.notes.push(format!(
            "fiducial_layout: FWM predicts the Monte Carlo RMS TRE within {:.1} % over all {} cells ({draws} draws each).",
            100.0 * worst,
            cells.len()
        ));
        Ok(out)
    }
}
