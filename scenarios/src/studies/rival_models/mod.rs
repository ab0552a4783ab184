//! Rival explanations of the out-of-band thesis figures (issue 17, point 4): each rival is a
//! switchable model — overrides of the parameter set and of the existing studies' knobs —
//! with a range of its parameters stated before the runs, and each point of that range is
//! scored on the thesis' whole pattern ([`pattern`]), not on one number.
//!
//! A family names the out-of-band figure, the thesis pattern it is scored on and the base
//! scenarios whose studies produce it (e.g. `fixed_mockup.toml` and `mobile_mockup.toml`
//! for the mobile mock-up); a rival adds fixed overrides and the axes of its range (their
//! Cartesian product is the grid of points). Every point runs every base scenario
//! `repeats` times on the seeds `repeat/{r}` of the trial's seed, the same for every rival
//! and point (common random numbers, as in the `variants` study, whose scenario loading
//! this study shares).
//!
//! The score, decided before the first run: for each element of the pattern the twin's
//! repeats give a mean m and a sample sd s over n successful repeats, and the thesis' value
//! t is *matched* when it lies in the 95 % prediction interval of one more repeat,
//! |t − m| ≤ q·s·√(1 + 1/n) with q Student's 0.975 quantile for n − 1 degrees of freedom
//! (so a model that is right misses a given element one time in twenty). An element needs
//! n ≥ 2 to be judged. A point's misfit is Σ z² with z = (t − m)/(s·√(1 + 1/n)), each term
//! capped at 100. A rival's best point has the most matched elements, then the smallest
//! misfit — chosen on results, and labelled so. Its verdict: **reproduces** when at some
//! point every element is matched; **figure only** when the out-of-band figure (the
//! pattern's first element) is matched somewhere but never the whole pattern; **misses**
//! when the figure is matched nowhere in the range; **not judged** below two repeats (CI
//! size). A repeat whose procedure fails (the pointer lost, a registration refused) counts
//! as failed; the thesis completed every trial.
//!
//! Added after the first full run, and reported beside the verdict rather than changing it:
//! for each point the number of repeats whose figure lies in the thesis' band
//! (`crate::thesis::FIGURES`), and per rival the point with the most such repeats. A rival
//! on a knife edge (a knock where the knocked camera's rays are kept for some spheres and
//! dropped for others) scatters so widely from repeat to repeat that its prediction
//! interval covers the thesis while most of its repeats are far from it; this column shows
//! that.

pub mod pattern;

use super::variants::{key_safe, overridden};
use crate::error::{Result, ScenarioError};
use crate::outcome::{Outcome, num};
use crate::study::{Context, Scenario, Study};
use crate::thesis::FIGURES;
use navtwin_lab::seeds::stage_seed;
use pattern::Pattern;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Each term of a point's misfit is capped at this (|z| = 10).
const MISFIT_CAP: f64 = 100.0;

/// `kind = "rival_models"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RivalModels {
    /// Repeats per point (seeds shared by every rival and point).
    pub repeats: usize,
    /// Repeats per point at CI size.
    pub repeats_ci: usize,
    /// Points of each rival's range run at CI size (the first ones of its grid).
    pub points_ci: usize,
    /// The families, one per out-of-band figure.
    pub families: Vec<Family>,
}

/// The rivals of one out-of-band figure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Family {
    /// Name (a metric-key fragment).
    pub name: String,
    /// The thesis figure it explains (a key of the thesis table).
    pub figure: String,
    /// The thesis pattern it is scored on.
    pub pattern: Pattern,
    /// The base scenario files (relative to this one), each run at every point.
    pub scenarios: Vec<String>,
    /// The rivals.
    pub rivals: Vec<Rival>,
}

/// One rival explanation: a switchable model and its range.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rival {
    /// Name (a metric-key fragment).
    pub name: String,
    /// What the model is.
    pub description: String,
    /// Where its range comes from (a source, or the physics).
    pub source: String,
    /// Whether the range was chosen after seeing results (reported with it).
    #[serde(default)]
    pub chosen_after_results: bool,
    /// Fixed overrides of the parameter set.
    #[serde(default)]
    pub params: toml::Table,
    /// Fixed overrides of every base scenario's `[study]`.
    #[serde(default)]
    pub study: toml::Table,
    /// The axes of its range; none: one point.
    #[serde(default)]
    pub axes: Vec<Axis>,
}

/// One axis of a rival's range: values, each setting one or more keys.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Axis {
    /// What it is (shown with the point).
    pub label: String,
    /// The unit its values are shown in.
    pub unit: String,
    /// The values.
    pub values: Vec<f64>,
    /// The keys a value sets (each to `factor × value`).
    pub set: Vec<Setting>,
}

/// A key an axis sets.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Setting {
    /// Dotted key: `params.…` (the parameter set) or `study.…` (the base studies).
    pub key: String,
    /// The element of an array value (e.g. 1 for the y of `rotation_rad`); absent: the
    /// value itself.
    #[serde(default)]
    pub component: Option<usize>,
    /// The value set is `factor × value` (e.g. π/180 for an axis shown in degrees).
    #[serde(default = "one")]
    pub factor: f64,
}

fn one() -> f64 {
    1.0
}

/// Text as a CSV cell of the study's tables (which are not quoted): no commas, one line.
fn cell(text: &str) -> String {
    text.replace(',', ";").replace('\n', " ")
}

/// A point of a rival's range: its axis values and the scenarios they give.
struct Point {
    family: usize,
    rival: usize,
    label: String,
    scenarios: Vec<Scenario>,
}

/// One element of a point, over its repeats.
#[derive(Debug, Clone, Copy)]
struct Scored {
    n: usize,
    mean: f64,
    sd: f64,
    /// (matched, capped z²) when judged.
    judged: Option<(bool, f64)>,
}

/// A point's score.
struct PointScore {
    elements: Vec<Scored>,
    /// Repeats whose out-of-band figure (the first element) lies in the thesis' band.
    in_band: usize,
    ok: usize,
    failure: Option<String>,
    matched: usize,
    judged: usize,
    misfit: f64,
}

/// Student's t 0.975 quantile for `df` degrees of freedom (df ≥ 1; tables to 30, then the
/// normal value's neighbourhood).
fn t975(df: usize) -> f64 {
    const T: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
        2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
        2.052, 2.048, 2.045, 2.042,
    ];
    match df {
        0 => f64::INFINITY,
        d if d <= 30 => T[d - 1],
        d if d <= 60 => 2.0,
        _ => 1.96,
    }
}

/// Scores one element's repeats against the thesis' value.
fn score(values: &[f64], thesis: Option<f64>) -> Scored {
    let n = values.len();
    let s = crate::stats::Summary::of(values);
    let (mean, sd) = s.map_or((f64::NAN, 0.0), |s| (s.mean, s.sd));
    let judged = match (thesis, n >= 2) {
        (Some(t), true) => {
            let spread = sd * (1.0 + 1.0 / n as f64).sqrt();
            let d = (t - mean).abs();
            let z2 = if spread > 0.0 {
                (d / spread).powi(2).min(MISFIT_CAP)
            } else if d == 0.0 {
                0.0
            } else {
                MISFIT_CAP
            };
            Some((d <= t975(n - 1) * spread, z2))
        }
        _ => None,
    };
    Scored {
        n,
        mean,
        sd,
        judged,
    }
}

/// `table` with `value` at the dotted `path` (tables created on the way).
fn insert_dotted(table: &mut toml::Table, path: &[&str], value: toml::Value) -> Result<()> {
    match path {
        [] => Err(ScenarioError::invalid("rival_models.set.key", "empty key")),
        [last] => {
            table.insert((*last).to_owned(), value);
            Ok(())
        }
        [head, rest @ ..] => {
            let entry = table
                .entry((*head).to_owned())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            match entry {
                toml::Value::Table(t) => insert_dotted(t, rest, value),
                _ => Err(ScenarioError::invalid(
                    "rival_models.set.key",
                    format!("`{head}` is not a table"),
                )),
            }
        }
    }
}

/// The value at the dotted `path` of `value`.
fn lookup<'a>(value: &'a toml::Value, path: &[&str]) -> Option<&'a toml::Value> {
    match path {
        [] => Some(value),
        [head, rest @ ..] => lookup(value.as_table()?.get(*head)?, rest),
    }
}

impl Setting {
    /// Adds `factor × v` at this key to the overrides of `base` (a scenario with the
    /// rival's fixed overrides; an array's other elements come from it).
    fn apply(
        &self,
        v: f64,
        base: &Scenario,
        params: &mut toml::Table,
        study: &mut toml::Table,
    ) -> Result<()> {
        let bad = |m: String| ScenarioError::invalid("rival_models.set", m);
        let path: Vec<&str> = self.key.split('.').collect();
        let (section, rest) = path.split_first().ok_or_else(|| bad("empty key".into()))?;
        let x = self.factor * v;
        if !x.is_finite() {
            return Err(bad(format!("{}: {x} is not finite", self.key)));
        }
        let (target, current) = match *section {
            "params" => (params, toml::Value::try_from(&base.params)),
            "study" => (study, base.file.study.to_toml()),
            _ => return Err(bad(format!("{}: starts with params. or study.", self.key))),
        };
        let current = current.map_err(|e| bad(format!("{}: {e}", self.key)))?;
        let value = match self.component {
            // An integer key (a lens set's seed) takes an integral value as an integer.
            None => match lookup(&current, rest) {
                Some(toml::Value::Integer(_)) => {
                    if x.fract() != 0.0 || x < 0.0 || x > i64::MAX as f64 {
                        return Err(bad(format!("{}: {x} is not a whole number ≥ 0", self.key)));
                    }
                    toml::Value::Integer(x as i64)
                }
                _ => toml::Value::Float(x),
            },
            Some(i) => {
                let mut array = lookup(&current, rest)
                    .and_then(toml::Value::as_array)
                    .cloned()
                    .ok_or_else(|| bad(format!("{} is not an array", self.key)))?;
                let cell = array
                    .get_mut(i)
                    .ok_or_else(|| bad(format!("{} has no element {i}", self.key)))?;
                *cell = toml::Value::Float(x);
                toml::Value::Array(array)
            }
        };
        insert_dotted(target, rest, value)
    }
}

impl Rival {
    /// The points of its range: the axes' values, the first axis slowest.
    fn grid(&self) -> Vec<Vec<f64>> {
        self.axes.iter().fold(vec![vec![]], |acc, axis| {
            acc.iter()
                .flat_map(|p| {
                    axis.values.iter().map(move |v| {
                        let mut q = p.clone();
                        q.push(*v);
                        q
                    })
                })
                .collect()
        })
    }

    fn label(&self, point: &[f64]) -> String {
        if point.is_empty() {
            return "as given".into();
        }
        self.axes
            .iter()
            .zip(point)
            .map(|(a, v)| format!("{} {v} {}", a.label, a.unit).trim().to_owned())
            .collect::<Vec<_>>()
            .join("; ")
    }
}

impl RivalModels {
    /// Every point's scenarios, loaded (a wrong key is refused here, before any run).
    fn points(&self, ctx: &Context) -> Result<Vec<Point>> {
        let mut points = Vec::new();
        for (fi, f) in self.families.iter().enumerate() {
            for (ri, r) in f.rivals.iter().enumerate() {
                let grid = r.grid();
                let n = ctx.size.pick(grid.len(), self.points_ci.min(grid.len()));
                for p in &grid[..n] {
                    let scenarios = f
                        .scenarios
                        .iter()
                        .map(|file| {
                            let what = "rival_models.scenarios";
                            let base = overridden(ctx, file, &r.params, &r.study, what)?;
                            let (mut params, mut study) = (r.params.clone(), r.study.clone());
                            for (axis, v) in r.axes.iter().zip(p) {
                                for s in &axis.set {
                                    s.apply(*v, &base, &mut params, &mut study)?;
                                }
                            }
                            overridden(ctx, file, &params, &study, what)
                        })
                        .collect::<Result<Vec<_>>>()?;
                    points.push(Point {
                        family: fi,
                        rival: ri,
                        label: r.label(p),
                        scenarios,
                    });
                }
            }
        }
        Ok(points)
    }

    /// The tables, metrics and notes.
    fn report(&self, points: &[Point], scores: &[PointScore], repeats: usize) -> Outcome {
        let mut out = Outcome::default();
        let mut summary = Vec::new();
        for (fi, f) in self.families.iter().enumerate() {
            let elements = f.pattern.elements();
            let thesis = f.pattern.thesis();
            let mut header = vec!["rival".to_string(), "point".into(), "repeats_ok".into()];
            for e in elements {
                for suffix in ["twin", "sd", "thesis", "matched"] {
                    header.push(format!("{}_{suffix}", e.name));
                }
            }
            header.extend(
                ["matched", "judged", "misfit", "figure_in_band", "failure"].map(String::from),
            );
            let mut rows = Vec::new();
            for (ri, r) in f.rivals.iter().enumerate() {
                let mine: Vec<(&Point, &PointScore)> = points
                    .iter()
                    .zip(scores)
                    .filter(|(p, _)| p.family == fi && p.rival == ri)
                    .collect();
                for (p, s) in &mine {
                    let mut row = vec![r.name.clone(), cell(&p.label), s.ok.to_string()];
                    for (e, t) in s.elements.iter().zip(&thesis) {
                        row.push(if e.n > 0 { num(e.mean) } else { String::new() });
                        row.push(if e.n > 1 { num(e.sd) } else { String::new() });
                        row.push(t.map(num).unwrap_or_default());
                        row.push(match e.judged {
                            Some((true, _)) => "yes".into(),
                            Some((false, _)) => "no".into(),
                            None => "n/a".into(),
                        });
                    }
                    row.extend([
                        s.matched.to_string(),
                        s.judged.to_string(),
                        num(s.misfit),
                        s.in_band.to_string(),
                        s.failure.as_deref().map(cell).unwrap_or_default(),
                    ]);
                    rows.push(row);
                }
                summary.push(self.verdict(f, r, &mine, &mut out));
            }
            let header_refs: Vec<&str> = header.iter().map(String::as_str).collect();
            out.table(format!("rivals_{}", f.name), &header_refs, rows);
        }
        out.table(
            "rival_models",
            &[
                "family",
                "figure",
                "rival",
                "range_source",
                "range_chosen_after_results",
                "points",
                "best_point",
                "best_matched",
                "best_judged",
                "figure_twin",
                "figure_thesis",
                "verdict",
                "band_point",
                "band_repeats",
            ],
            summary,
        );
        out.notes.push(format!(
            "rival_models: {} points × {repeats} repeats; an element is matched when the thesis' \
             value lies in the 95 % prediction interval of one more repeat; the best point of \
             a range is chosen on these results.",
            points.len()
        ));
        out
    }

    /// A rival's summary row, metrics and note.
    fn verdict(
        &self,
        f: &Family,
        r: &Rival,
        mine: &[(&Point, &PointScore)],
        out: &mut Outcome,
    ) -> Vec<String> {
        let n_elements = f.pattern.elements().len();
        let thesis_figure = f.pattern.thesis().first().copied().flatten();
        let best = mine.iter().min_by(|a, b| {
            b.1.matched
                .cmp(&a.1.matched)
                .then(a.1.misfit.total_cmp(&b.1.misfit))
        });
        let figure_matched = mine.iter().any(|(_, s)| {
            s.elements
                .first()
                .and_then(|e| e.judged)
                .is_some_and(|j| j.0)
        });
        let all = mine
            .iter()
            .any(|(_, s)| s.judged == n_elements && s.matched == n_elements);
        let judged_any = mine.iter().any(|(_, s)| s.judged > 0);
        let verdict = if !judged_any {
            "not judged"
        } else if all {
            "reproduces"
        } else if figure_matched {
            "figure only"
        } else {
            "misses"
        };
        let (label, matched, judged, figure) =
            best.map_or((String::new(), 0, 0, f64::NAN), |(p, s)| {
                (
                    p.label.clone(),
                    s.matched,
                    s.judged,
                    s.elements.first().map_or(f64::NAN, |e| e.mean),
                )
            });
        // Added after the first full run (a knife-edge rival's wide prediction interval
        // matches the thesis while most of its repeats are far from it): the point with the
        // most repeats whose figure lies in the thesis' band.
        let band = mine.iter().min_by(|a, b| {
            b.1.in_band
                .cmp(&a.1.in_band)
                .then(b.1.ok.cmp(&a.1.ok))
                .then(a.1.misfit.total_cmp(&b.1.misfit))
        });
        let (band_label, band_repeats) = band.map_or((String::new(), String::new()), |(p, s)| {
            (p.label.clone(), format!("{} of {}", s.in_band, s.ok))
        });
        let key = format!("{}__{}", f.name, r.name);
        if let Some((_, s)) = band {
            out.metric(format!("{key}__band_repeats"), s.in_band as f64);
        }
        out.metric(format!("{key}__best_matched"), matched as f64);
        if figure.is_finite() {
            out.metric(format!("{key}__best_figure"), figure);
        }
        out.notes.push(format!(
            "{} / {}: {verdict} — best point ({label}; chosen on results) matches {matched} of \
             {judged} judged elements; {} {:.4} against the thesis' {:.4}; most repeats in the \
             thesis' band: {band_repeats} at {band_label}; range: {}{}.",
            f.name,
            r.name,
            f.figure,
            figure,
            thesis_figure.unwrap_or(f64::NAN),
            r.source,
            if r.chosen_after_results {
                " (chosen after seeing results)"
            } else {
                ""
            }
        ));
        vec![
            f.name.clone(),
            f.figure.clone(),
            r.name.clone(),
            cell(&r.source),
            r.chosen_after_results.to_string(),
            mine.len().to_string(),
            cell(&label),
            matched.to_string(),
            judged.to_string(),
            if figure.is_finite() {
                num(figure)
            } else {
                String::new()
            },
            thesis_figure.map(num).unwrap_or_default(),
            verdict.into(),
            cell(&band_label),
            band_repeats,
        ]
    }
}

impl Study for RivalModels {
    /// Checks counts, names, figures and axes.
    fn validate(&self) -> Result<()> {
        let bad = |what: &str, m: &str| Err(ScenarioError::invalid(what, m));
        if self.repeats == 0 || self.repeats_ci == 0 || self.points_ci == 0 {
            return bad(
                "rival_models",
                "repeats, repeats_ci and points_ci must be ≥ 1",
            );
        }
        if self.families.is_empty() {
            return bad("rival_models.families", "none");
        }
        for f in &self.families {
            if !key_safe(&f.name) || f.rivals.iter().any(|r| !key_safe(&r.name)) {
                return bad("rival_models.name", "letters, digits, _");
            }
            if !FIGURES.iter().any(|g| g.key == f.figure) {
                return bad("rival_models.figure", "not a thesis figure's key");
            }
            if f.scenarios.is_empty() || f.rivals.is_empty() {
                return bad("rival_models.families", "need scenarios and rivals");
            }
            for a in f.rivals.iter().flat_map(|r| &r.axes) {
                if a.values.is_empty() || a.set.is_empty() {
                    return bad("rival_models.axes", "need values and keys to set");
                }
                if a.values.iter().any(|v| !v.is_finite()) {
                    return bad("rival_models.axes.values", "not finite");
                }
            }
        }
        Ok(())
    }

    /// One trial: every point × repeat in parallel, then the scores and tables.
    fn run(&self, ctx: &Context) -> Result<Outcome> {
        let points = self.points(ctx)?;
        let repeats = ctx.size.pick(self.repeats, self.repeats_ci);
        let jobs: Vec<(usize, usize)> = (0..points.len())
            .flat_map(|p| (0..repeats).map(move |r| (p, r)))
            .collect();
        let runs: Vec<std::result::Result<Vec<Option<f64>>, String>> = jobs
            .par_iter()
            .map(|&(p, r)| {
                let point = &points[p];
                let seed = stage_seed(ctx.seed, &format!("repeat/{r}"));
                let outcomes = point
                    .scenarios
                    .iter()
                    .map(|s| {
                        s.file.study.run(&Context {
                            scenario: s,
                            seed,
                            size: ctx.size,
                        })
                    })
                    .collect::<Result<Vec<Outcome>>>()
                    .map_err(|e| e.to_string())?;
                self.families[point.family]
                    .pattern
                    .measure(&outcomes)
                    .map_err(|e| e.to_string())
            })
            .collect();
        let scores: Vec<PointScore> = points
            .iter()
            .enumerate()
            .map(|(p, point)| {
                let pattern = self.families[point.family].pattern;
                let mine = &runs[p * repeats..(p + 1) * repeats];
                let ok: Vec<&Vec<Option<f64>>> =
                    mine.iter().filter_map(|r| r.as_ref().ok()).collect();
                let failure = mine.iter().find_map(|r| r.as_ref().err().cloned());
                let elements: Vec<Scored> = pattern
                    .thesis()
                    .into_iter()
                    .enumerate()
                    .map(|(e, t)| {
                        let values: Vec<f64> = ok
                            .iter()
                            .filter_map(|v| v.get(e).copied().flatten())
                            .collect();
                        score(&values, t)
                    })
                    .collect();
                let judged: Vec<(bool, f64)> = elements.iter().filter_map(|e| e.judged).collect();
                let band = FIGURES
                    .iter()
                    .find(|g| g.key == self.families[point.family].figure)
                    .map_or([f64::NAN; 2], |g| g.band);
                let in_band = ok
                    .iter()
                    .filter_map(|v| v.first().copied().flatten())
                    .filter(|v| (band[0]..=band[1]).contains(v))
                    .count();
                PointScore {
                    in_band,
                    ok: ok.len(),
                    failure,
                    matched: judged.iter().filter(|(m, _)| *m).count(),
                    judged: judged.len(),
                    misfit: judged.iter().map(|(_, z2)| z2).sum(),
                    elements,
                }
            })
            .collect();
        Ok(self.report(&points, &scores, repeats))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_prediction_interval_matches_a_value_inside_and_not_one_far_outside() {
        let values = [1.0, 1.1, 0.9, 1.05, 0.95];
        assert!(score(&values, Some(1.2)).judged.unwrap().0);
        let far = score(&values, Some(3.0)).judged.unwrap();
        assert!(!far.0);
        assert_eq!(far.1, MISFIT_CAP);
        assert!(score(&[1.0], Some(1.0)).judged.is_none());
        let exact = score(&[2.0, 2.0], Some(2.0)).judged.unwrap();
        assert_eq!(exact, (true, 0.0));
        assert_eq!(
            score(&[2.0, 2.0], Some(2.5)).judged.unwrap(),
            (false, MISFIT_CAP)
        );
    }

    #[test]
    fn a_component_key_keeps_the_array_s_other_elements() {
        let mut t = toml::Table::new();
        insert_dotted(&mut t, &["a", "b"], toml::Value::Float(1.0)).unwrap();
        assert_eq!(
            lookup(&toml::Value::Table(t.clone()), &["a", "b"]),
            Some(&toml::Value::Float(1.0))
        );
        assert!(insert_dotted(&mut t, &["a", "b", "c"], toml::Value::Float(1.0)).is_err());
        assert!(insert_dotted(&mut t, &[], toml::Value::Float(1.0)).is_err());
        let r = Rival {
            name: "r".into(),
            description: String::new(),
            source: String::new(),
            chosen_after_results: false,
            params: toml::Table::new(),
            study: toml::Table::new(),
            axes: vec![
                Axis {
                    label: "x".into(),
                    unit: "mm".into(),
                    values: vec![1.0, 2.0],
                    set: vec![],
                },
                Axis {
                    label: "y".into(),
                    unit: "°".into(),
                    values: vec![3.0, 4.0, 5.0],
                    set: vec![],
                },
            ],
        };
        let grid = r.grid();
        assert_eq!(grid.len(), 6);
        assert_eq!(grid[0], vec![1.0, 3.0]);
        assert_eq!(grid[5], vec![2.0, 5.0]);
        assert_eq!(r.label(&grid[1]), "x 1 mm; y 4 °");
        assert_eq!(cell("a, b\nc"), "a; b c");
        assert!(t975(0).is_infinite() && (t975(4) - 2.776).abs() < 1e-9 && t975(100) == 1.96);
    }
}
