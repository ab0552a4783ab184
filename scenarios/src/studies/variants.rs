//! Variants of one scenario side by side: the same study re-run with parameter or study
//! overrides, each variant on the same seeds (common random numbers, so differences are
//! not drowned in trial noise). The error budget (each error source switched off in
//! turn), the marker study (3 vs 4 spheres, marker size) and the camera-layout study are
//! scenario files of this kind.

use crate::error::{Result, ScenarioError};
use crate::outcome::{Outcome, num};
use crate::plots::{Plot, Series, Style};
use crate::stats::Summary;
use crate::study::{Context, Scenario, Study};
use navtwin_lab::params::{merge_tables, read_table};
use navtwin_lab::seeds::stage_seed;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// One variant: a name and what it changes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Variant {
    /// Name (a metric-key fragment: letters, digits, `_`).
    pub name: String,
    /// What it means.
    #[serde(default)]
    pub description: String,
    /// Overrides of the parameter set.
    #[serde(default)]
    pub params: toml::Table,
    /// Overrides of the base scenario's `[study]`.
    #[serde(default)]
    pub study: toml::Table,
}

/// `kind = "variants"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Variants {
    /// The base scenario file, relative to this one.
    pub scenario: String,
    /// The metrics of the base study to compare.
    pub metrics: Vec<String>,
    /// Runs per variant (seeds shared by all variants).
    pub repeats: usize,
    /// Runs per variant at CI size.
    pub repeats_ci: usize,
    /// The variants (the first is the reference).
    pub variants: Vec<Variant>,
}

/// Whether `s` can be part of a metric key (letters, digits, `_`).
pub(crate) fn key_safe(s: &str) -> bool {
    !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// The single-study scenario `file` (relative to the scenario of `ctx`) on the simulated
/// lab, with `params` overriding its parameter set and `study` its `[study]`, key by key;
/// `what` names the setting in a refusal.
pub fn overridden(
    ctx: &Context,
    file: &str,
    params: &toml::Table,
    study: &toml::Table,
    what: &str,
) -> Result<Scenario> {
    let path = ctx.scenario.dir().join(file);
    let mut table = read_table(&path)?;
    let mut over = toml::Table::new();
    over.insert("params".into(), toml::Value::Table(params.clone()));
    over.insert("study".into(), toml::Value::Table(study.clone()));
    merge_tables(&mut table, &over);
    let s = Scenario::from_table(table, &path, ctx.scenario.read)?;
    if !s.file.study.is_single() {
        return Err(ScenarioError::invalid(what, "must be a single study"));
    }
    s.devices.require_sim()?;
    Ok(s)
}

impl Variants {
    /// The base scenario with a variant's overrides.
    fn scenario(&self, ctx: &Context, v: &Variant) -> Result<Scenario> {
        overridden(
            ctx,
            &self.scenario,
            &v.params,
            &v.study,
            "variants.scenario",
        )
    }
}

impl Study for Variants {
    /// Variants run their base file.
    fn is_single(&self) -> bool {
        false
    }

    /// Checks names, metrics and counts.
    fn validate(&self) -> Result<()> {
        if self.variants.is_empty()
            || self.metrics.is_empty()
            || self.repeats == 0
            || self.repeats_ci == 0
        {
            return Err(ScenarioError::invalid(
                "variants",
                "need variants, metrics and repeats ≥ 1",
            ));
        }
        if let Some(v) = self.variants.iter().find(|v| !key_safe(&v.name)) {
            return Err(ScenarioError::invalid(
                "variants.name",
                format!("`{}`: letters, digits, _", v.name),
            ));
        }
        Ok(())
    }

    /// One trial: every variant × repeat, in parallel.
    fn run(&self, ctx: &Context) -> Result<Outcome> {
        let scenarios = self
            .variants
            .iter()
            .map(|v| self.scenario(ctx, v))
            .collect::<Result<Vec<_>>>()?;
        let repeats = ctx.size.pick(self.repeats, self.repeats_ci);
        let jobs: Vec<(usize, usize)> = (0..scenarios.len())
            .flat_map(|v| (0..repeats).map(move |r| (v, r)))
            .collect();
        let results = jobs
            .par_iter()
            .map(|&(v, r)| {
                let sub = Context {
                    scenario: &scenarios[v],
                    seed: stage_seed(ctx.seed, &format!("repeat/{r}")),
                    size: ctx.size,
                };
                let o = scenarios[v].file.study.run(&sub)?;
                self.metrics
                    .iter()
                    .map(|m| {
                        o.get(m).ok_or_else(|| {
                            ScenarioError::invalid(
                                "variants.metrics",
                                format!("the base study has no metric `{m}`"),
                            )
                        })
                    })
                    .collect::<Result<Vec<f64>>>()
            })
            .collect::<Result<Vec<Vec<f64>>>>()?;
        let mut out = Outcome::default();
        let mut rows = Vec::new();
        let mut series: Vec<Series> = self
            .metrics
            .iter()
            .map(|m| Series {
                label: m.clone(),
                points: vec![],
                style: Style::Line,
            })
            .collect();
        for (vi, v) in self.variants.iter().enumerate() {
            let mine: Vec<&Vec<f64>> = results[vi * repeats..(vi + 1) * repeats].iter().collect();
            let mut row = vec![vi.to_string(), v.name.clone()];
            for (mi, m) in self.metrics.iter().enumerate() {
                let values: Vec<f64> = mine.iter().map(|r| r[mi]).collect();
                let s = Summary::of(&values)
                    .ok_or_else(|| ScenarioError::invalid("variants", "no runs"))?;
                out.metric(format!("{}__{m}", v.name), s.mean);
                row.push(num(s.mean));
                row.push(num(s.sd));
                series[mi].points.push((vi as f64, s.mean));
            }
            rows.push(row);
        }
        let mut header = vec!["index".to_string(), "variant".to_string()];
        for m in &self.metrics {
            header.push(format!("{m}_mean"));
            header.push(format!("{m}_sd"));
        }
        let header_refs: Vec<&str> = header.iter().map(String::as_str).collect();
        out.table(&ctx.scenario.name, &header_refs, rows);
        out.plots.push(Plot::Lines {
            name: ctx.scenario.name.clone(),
            title: format!(
                "{}: mean over {repeats} runs per variant",
                ctx.scenario.name
            ),
            x_label: "variant (index, see the CSV)".into(),
            y_label: "mm".into(),
            series,
            marks: vec![],
        });
        let reference = &self.variants[0].name;
        for m in &self.metrics {
            let base = out.get(&format!("{reference}__{m}")).unwrap_or(f64::NAN);
            let parts: Vec<String> = self
                .variants
                .iter()
                .map(|v| {
                    let val = out.get(&format!("{}__{m}", v.name)).unwrap_or(f64::NAN);
                    format!(
                        "{} {:.4} ({:+.0} %)",
                        v.name,
                        val,
                        100.0 * (val / base - 1.0)
                    )
                })
                .collect();
            out.notes
                .push(format!("{}: {m}: {}", ctx.scenario.name, parts.join("; ")));
        }
        Ok(out)
    }
}
