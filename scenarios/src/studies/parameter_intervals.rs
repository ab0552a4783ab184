//! Intervals, not points (issue 17, point 5): every thesis figure as the interval over a
//! Monte Carlo of the twin's unsourced parameters.
//!
//! The plausible range of each unsourced parameter, and where it comes from, is written in a
//! priors file (`scenarios/priors.toml`), decided before any interval was run; every other key
//! of the parameter file is held there with its reason. One trial of this study is one draw:
//! each prior drawn from the trial's own stream (`stage_seed(trial seed, "priors")`), set in
//! the parameter set of every member of the thesis suite (`thesis.toml`), and the suite run as
//! `navtwin run` runs it ([`super::suite::run_members`]: the same member seeds, derived from
//! the trial's seed). The trial reports the thesis figures and the drawn values
//! (`prior.<key>`), so `navtwin run … --trials N [--shard I/N]` and `navtwin merge` spread and
//! join the draws like any Monte Carlo, and `summary.json` / `report.md` carry each figure's
//! interval over them ([`crate::thesis::Interval`]).
//!
//! Distributions: `uniform` in [lo, hi], `log_uniform` (uniform in log, lo > 0), `integer`
//! (lo..=hi: which lens set, which as-built robot), `choice` (one of `values`: stock sphere
//! sizes) and `layout`: a marker design (an array of sphere centres) with each sphere moved
//! uniformly by ±`jitter_mm` along the listed `axes`, redrawn until it obeys the thesis'
//! marker rules (Table 6.3, [`MarkerDesignRules::default`]) and stays distinguishable from
//! every other layout of the draw.

use super::suite::{members_of, run_members};
use crate::error::{PriorError, Result, ScenarioError};
use crate::outcome::{Outcome, num};
use crate::study::{Context, Scenario, Study};
use crate::thesis::FIGURES;
use nalgebra::Point3;
use navtwin_core::MarkerDesignRules;
use navtwin_core::seeded::{SeededRng, seeded};
use navtwin_lab::params::{ErrorParams, from_table, read_table};
use navtwin_lab::seeds::stage_seed;
use rand::RngExt;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// `kind = "parameter_intervals"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParameterIntervals {
    /// The thesis suite (e.g. `thesis.toml`), relative to this file.
    pub suite: String,
    /// The priors file (e.g. `priors.toml`), relative to this file.
    pub priors: String,
}

/// One entry of `[[prior]]` as written.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct PriorEntry {
    key: String,
    #[serde(default = "default_dist")]
    dist: String,
    lo: Option<toml::Value>,
    hi: Option<toml::Value>,
    values: Option<Vec<toml::Value>>,
    jitter_mm: Option<f64>,
    axes: Option<Vec<usize>>,
    #[serde(default)]
    source: String,
}

fn default_dist() -> String {
    "uniform".into()
}

/// One entry of `[[held]]` as written.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct HeldEntry {
    key: String,
    #[serde(default)]
    reason: String,
}

/// The file as written.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct PriorsFile {
    #[serde(default)]
    prior: Vec<PriorEntry>,
    #[serde(default)]
    held: Vec<HeldEntry>,
}

/// A prior's distribution.
#[derive(Debug, Clone, PartialEq)]
pub enum Range {
    /// Uniform in [lo, hi].
    Uniform {
        /// Lower bound.
        lo: f64,
        /// Upper bound.
        hi: f64,
    },
    /// Uniform in log between lo > 0 and hi.
    LogUniform {
        /// Lower bound.
        lo: f64,
        /// Upper bound.
        hi: f64,
    },
    /// An integer in lo..=hi, each equally likely.
    Integer {
        /// Lower bound.
        lo: i64,
        /// Upper bound (included).
        hi: i64,
    },
    /// One of the values, each equally likely.
    Choice(Vec<f64>),
    /// A marker design moved sphere by sphere (module docs).
    Layout {
        /// Largest move per axis (mm).
        jitter_mm: f64,
        /// The axes moved (0 = x, 1 = y, 2 = z of the design).
        axes: Vec<usize>,
    },
}

/// A parameter's plausible range and where it comes from.
#[derive(Debug, Clone, PartialEq)]
pub struct Prior {
    /// Dotted key of the parameter set (array elements by index).
    pub key: String,
    /// The distribution.
    pub range: Range,
    /// Where the range comes from.
    pub source: String,
}

/// A parameter held at its value, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Held {
    /// Dotted key (a table holds all its keys).
    pub key: String,
    /// Why it is not drawn.
    pub reason: String,
}

/// A priors file: what is drawn and what is held.
#[derive(Debug, Clone, PartialEq)]
pub struct Priors {
    /// The drawn parameters, in file order (the order of the draws).
    pub priors: Vec<Prior>,
    /// The held ones.
    pub held: Vec<Held>,
}

/// One drawn value.
#[derive(Debug, Clone, PartialEq)]
pub struct Drawn {
    /// The parameter's key.
    pub key: String,
    /// The value set in the parameter set.
    pub value: toml::Value,
    /// The value as a number for `trials.csv` (a layout: the RMS move of its spheres, mm).
    pub metric: f64,
}

/// The most draws of one layout before giving up.
const LAYOUT_ATTEMPTS: usize = 10_000;

fn number(v: &toml::Value) -> Option<f64> {
    match v {
        toml::Value::Float(f) => Some(*f),
        toml::Value::Integer(i) => Some(*i as f64),
        _ => None,
    }
}

fn range_error(key: &str, reason: impl Into<String>) -> PriorError {
    PriorError::Range {
        key: key.into(),
        reason: reason.into(),
    }
}

impl PriorEntry {
    fn bounds(&self) -> std::result::Result<(f64, f64), PriorError> {
        let get = |v: &Option<toml::Value>, name: &str| {
            v.as_ref()
                .and_then(number)
                .ok_or_else(|| range_error(&self.key, format!("needs a number `{name}`")))
        };
        let (lo, hi) = (get(&self.lo, "lo")?, get(&self.hi, "hi")?);
        if !(lo.is_finite() && hi.is_finite()) {
            return Err(range_error(
                &self.key,
                format!("[{lo}, {hi}] is not finite"),
            ));
        }
        if lo > hi {
            return Err(range_error(&self.key, format!("lo {lo} > hi {hi}")));
        }
        Ok((lo, hi))
    }

    fn prior(&self) -> std::result::Result<Prior, PriorError> {
        if self.source.trim().is_empty() {
            return Err(PriorError::NoSource {
                key: self.key.clone(),
            });
        }
        let range = match self.dist.as_str() {
            "uniform" => {
                let (lo, hi) = self.bounds()?;
                Range::Uniform { lo, hi }
            }
            "log_uniform" => {
                let (lo, hi) = self.bounds()?;
                if lo <= 0.0 {
                    return Err(range_error(&self.key, "log_uniform needs lo > 0"));
                }
                Range::LogUniform { lo, hi }
            }
            "integer" => {
                let int = |v: &Option<toml::Value>, name: &str| match v {
                    Some(toml::Value::Integer(i)) => Ok(*i),
                    _ => Err(range_error(&self.key, format!("needs an integer `{name}`"))),
                };
                let (lo, hi) = (int(&self.lo, "lo")?, int(&self.hi, "hi")?);
                if lo > hi {
                    return Err(range_error(&self.key, format!("lo {lo} > hi {hi}")));
                }
                Range::Integer { lo, hi }
            }
            "choice" => {
                let values = self
                    .values
                    .as_ref()
                    .map(|v| v.iter().map(number).collect::<Option<Vec<f64>>>())
                    .ok_or_else(|| range_error(&self.key, "choice needs `values`"))?
                    .ok_or_else(|| range_error(&self.key, "values must be numbers"))?;
                if values.is_empty() || values.iter().any(|v| !v.is_finite()) {
                    return Err(range_error(
                        &self.key,
                        "values must be finite, at least one",
                    ));
                }
                Range::Choice(values)
            }
            "layout" => {
                let jitter_mm = self
                    .jitter_mm
                    .ok_or_else(|| range_error(&self.key, "layout needs `jitter_mm`"))?;
                if !navtwin_core::finite::is_positive(jitter_mm) {
                    return Err(range_error(
                        &self.key,
                        format!("jitter_mm {jitter_mm} is not > 0"),
                    ));
                }
                let axes = self.axes.clone().unwrap_or_else(|| vec![0, 1, 2]);
                if axes.is_empty() || axes.iter().any(|a| *a > 2) {
                    return Err(range_error(&self.key, "axes must be some of 0, 1, 2"));
                }
                Range::Layout { jitter_mm, axes }
            }
            other => {
                return Err(PriorError::UnknownDist {
                    key: self.key.clone(),
                    dist: other.into(),
                });
            }
        };
        Ok(Prior {
            key: self.key.clone(),
            range,
            source: self.source.clone(),
        })
    }
}

/// The value at a dotted key (`rig.cameras.0.distance_mm`: tables by name, arrays by index).
fn slot<'a>(table: &'a mut toml::Table, key: &str) -> Option<&'a mut toml::Value> {
    let mut parts = key.split('.');
    let mut v = table.get_mut(parts.next()?)?;
    for p in parts {
        v = match v {
            toml::Value::Table(t) => t.get_mut(p)?,
            toml::Value::Array(a) => a.get_mut(p.parse::<usize>().ok()?)?,
            _ => return None,
        };
    }
    Some(v)
}

/// A marker design as points, if `v` is an array of [x, y, z].
fn points(v: &toml::Value) -> Option<Vec<Point3<f64>>> {
    v.as_array()?
        .iter()
        .map(|p| {
            let c = p.as_array()?;
            if c.len() != 3 {
                return None;
            }
            Some(Point3::new(number(&c[0])?, number(&c[1])?, number(&c[2])?))
        })
        .collect()
}

fn points_value(points: &[Point3<f64>]) -> toml::Value {
    toml::Value::Array(
        points
            .iter()
            .map(|p| toml::Value::Array(p.iter().map(|c| toml::Value::Float(*c)).collect()))
            .collect(),
    )
}

/// `params` as a table (every key, defaults included).
pub fn params_table(params: &ErrorParams) -> Result<toml::Table> {
    toml::Table::try_from(params)
        .map_err(|e| ScenarioError::invalid("parameter set", e.to_string()))
}

/// The leaves of a parameter file: tables by name, arrays of tables by index, any other
/// value (a number, a list of numbers) as one leaf.
pub fn leaves(table: &toml::Table) -> Vec<String> {
    fn walk(prefix: &str, v: &toml::Value, out: &mut Vec<String>) {
        match v {
            toml::Value::Table(t) => {
                for (k, v) in t {
                    walk(&format!("{prefix}.{k}"), v, out);
                }
            }
            toml::Value::Array(a) if a.iter().all(toml::Value::is_table) && !a.is_empty() => {
                for (i, v) in a.iter().enumerate() {
                    walk(&format!("{prefix}.{i}"), v, out);
                }
            }
            _ => out.push(prefix.to_owned()),
        }
    }
    let mut out = Vec::new();
    for (k, v) in table {
        walk(k, v, &mut out);
    }
    out
}

impl Priors {
    /// Reads and checks a priors file.
    pub fn load(path: &Path) -> Result<Self> {
        let table = read_table(path)?;
        let file: PriorsFile = from_table(table, path)?;
        Ok(Self::from_file(file)?)
    }

    /// Parses and checks the text of a priors file (`path` names it in errors).
    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        let table = text
            .parse::<toml::Table>()
            .map_err(|e| ScenarioError::parse(path, e.to_string()))?;
        let file: PriorsFile = from_table(table, path)?;
        Ok(Self::from_file(file)?)
    }

    fn from_file(file: PriorsFile) -> std::result::Result<Self, PriorError> {
        let priors = file
            .prior
            .iter()
            .map(PriorEntry::prior)
            .collect::<std::result::Result<Vec<_>, _>>()?;
        let held = file
            .held
            .into_iter()
            .map(|h| {
                if h.reason.trim().is_empty() {
                    Err(PriorError::NoSource { key: h.key })
                } else {
                    Ok(Held {
                        key: h.key,
                        reason: h.reason,
                    })
                }
            })
            .collect::<std::result::Result<Vec<_>, _>>()?;
        let mut keys: Vec<&str> = priors
            .iter()
            .map(|p| p.key.as_str())
            .chain(held.iter().map(|h| h.key.as_str()))
            .collect();
        keys.sort_unstable();
        if let Some(w) = keys.windows(2).find(|w| w[0] == w[1]) {
            return Err(PriorError::Duplicate { key: w[0].into() });
        }
        Ok(Self { priors, held })
    }

    /// Checks every key against a parameter set's table (see [`params_table`]): each prior
    /// names a value its distribution can set, each held key exists.
    pub fn check(&self, params: &toml::Table) -> std::result::Result<(), PriorError> {
        let mut t = params.clone();
        for h in &self.held {
            if slot(&mut t, &h.key).is_none() {
                return Err(PriorError::UnknownParameter { key: h.key.clone() });
            }
        }
        for p in &self.priors {
            let target = slot(&mut t, &p.key)
                .ok_or_else(|| PriorError::UnknownParameter { key: p.key.clone() })?;
            let bad = |reason: &str| PriorError::Target {
                key: p.key.clone(),
                reason: reason.into(),
            };
            match (&p.range, &*target) {
                (Range::Layout { .. }, v) => {
                    if points(v).is_none_or(|p| p.len() < 3) {
                        return Err(bad("a layout needs a list of at least 3 [x, y, z] points"));
                    }
                }
                (Range::Integer { .. }, toml::Value::Integer(_) | toml::Value::Float(_)) => {}
                (Range::Choice(values), toml::Value::Integer(_)) => {
                    if values.iter().any(|v| v.fract() != 0.0) {
                        return Err(bad("an integer parameter needs integer values"));
                    }
                }
                (_, toml::Value::Integer(_)) => {
                    return Err(bad("an integer parameter needs dist = integer or choice"));
                }
                (_, toml::Value::Float(_)) => {}
                _ => return Err(bad("not a number")),
            }
        }
        Ok(())
    }

    /// The leaves of a parameter file (see [`leaves`]) that no entry draws or holds.
    pub fn uncovered(&self, params_file: &toml::Table) -> Vec<String> {
        let keys: Vec<&str> = self
            .priors
            .iter()
            .map(|p| p.key.as_str())
            .chain(self.held.iter().map(|h| h.key.as_str()))
            .collect();
        leaves(params_file)
            .into_iter()
            .filter(|leaf| {
                !keys.iter().any(|k| {
                    k == leaf
                        || leaf.starts_with(&format!("{k}."))
                        || k.starts_with(&format!("{leaf}."))
                })
            })
            .collect()
    }

    /// One draw of every prior, in file order, against the parameter set `params` (its
    /// table, [`params_table`]): the nominal layouts and the values' types come from it.
    pub fn draw(
        &self,
        params: &toml::Table,
        rng: &mut SeededRng,
    ) -> std::result::Result<Vec<Drawn>, PriorError> {
        self.check(params)?;
        let mut t = params.clone();
        let layouts: Vec<&str> = self
            .priors
            .iter()
            .filter(|p| matches!(p.range, Range::Layout { .. }))
            .map(|p| p.key.as_str())
            .collect();
        let mut out = Vec::with_capacity(self.priors.len());
        for p in &self.priors {
            let unknown = || PriorError::UnknownParameter { key: p.key.clone() };
            let is_integer = matches!(slot(&mut t, &p.key), Some(toml::Value::Integer(_)));
            let u: f64 = rng.random();
            let (value, metric) = match &p.range {
                Range::Uniform { lo, hi } => {
                    let v = lo + (hi - lo) * u;
                    (toml::Value::Float(v), v)
                }
                Range::LogUniform { lo, hi } => {
                    let v = (lo.ln() + (hi.ln() - lo.ln()) * u).exp().clamp(*lo, *hi);
                    (toml::Value::Float(v), v)
                }
                Range::Integer { lo, hi } => {
                    let span = (*hi as f64 - *lo as f64) + 1.0;
                    let v = lo.saturating_add((u * span).floor() as i64).min(*hi);
                    if is_integer {
                        (toml::Value::Integer(v), v as f64)
                    } else {
                        (toml::Value::Float(v as f64), v as f64)
                    }
                }
                Range::Choice(values) => {
                    let i = ((u * values.len() as f64).floor() as usize).min(values.len() - 1);
                    let v = values[i];
                    if is_integer {
                        (toml::Value::Integer(v as i64), v)
                    } else {
                        (toml::Value::Float(v), v)
                    }
                }
                Range::Layout { jitter_mm, axes } => {
                    let others: Vec<Vec<Point3<f64>>> = layouts
                        .iter()
                        .filter(|k| **k != p.key)
                        .filter_map(|k| slot(&mut t, k).and_then(|v| points(v)))
                        .collect();
                    let nominal = slot(&mut t, &p.key)
                        .and_then(|v| points(v))
                        .ok_or_else(unknown)?;
                    let drawn = draw_layout(&p.key, &nominal, *jitter_mm, axes, &others, rng)?;
                    let moved = nominal
                        .iter()
                        .zip(&drawn)
                        .map(|(a, b)| (b - a).norm_squared())
                        .sum::<f64>();
                    let rms = (moved / nominal.len() as f64).sqrt();
                    (points_value(&drawn), rms)
                }
            };
            *slot(&mut t, &p.key).ok_or_else(unknown)? = value.clone();
            out.push(Drawn {
                key: p.key.clone(),
                value,
                metric,
            });
        }
        Ok(out)
    }
}

/// A design moved sphere by sphere until it obeys the marker rules and stays
/// distinguishable from `others`.
fn draw_layout(
    key: &str,
    nominal: &[Point3<f64>],
    jitter_mm: f64,
    axes: &[usize],
    others: &[Vec<Point3<f64>>],
    rng: &mut SeededRng,
) -> std::result::Result<Vec<Point3<f64>>, PriorError> {
    let rules = MarkerDesignRules::default();
    let target = |reason: String| PriorError::Target {
        key: key.into(),
        reason,
    };
    for _ in 0..LAYOUT_ATTEMPTS {
        let candidate: Vec<Point3<f64>> = nominal
            .iter()
            .map(|p| {
                let mut q = *p;
                for &a in axes {
                    q[a] += jitter_mm * (2.0 * rng.random::<f64>() - 1.0);
                }
                q
            })
            .collect();
        let valid = rules
            .check_marker(&candidate)
            .map_err(|e| target(e.to_string()))?
            .is_valid();
        if !valid {
            continue;
        }
        let mut apart = true;
        for o in others {
            if !rules
                .check_pair(&candidate, o)
                .map_err(|e| target(e.to_string()))?
                .distinguishable()
            {
                apart = false;
                break;
            }
        }
        if apart {
            return Ok(candidate);
        }
    }
    Err(PriorError::LayoutNotFound {
        key: key.into(),
        attempts: LAYOUT_ATTEMPTS,
    })
}

/// `scenario` with the drawn values set in its parameter set (checked for range).
pub fn with_draws(scenario: &Scenario, draws: &[Drawn]) -> Result<Scenario> {
    let mut t = params_table(&scenario.params)?;
    for d in draws {
        *slot(&mut t, &d.key)
            .ok_or_else(|| PriorError::UnknownParameter { key: d.key.clone() })? = d.value.clone();
    }
    let params: ErrorParams = from_table(t, &scenario.path)?;
    params.validate()?;
    let mut s = scenario.clone();
    s.params = params;
    Ok(s)
}

/// The most draws of one trial (all but the last failing a procedure) before giving up.
const MAX_DRAWS: usize = 20;

/// Draws the priors until `attempt` succeeds on the draw, at most [`MAX_DRAWS`] times: a draw
/// with which a procedure of the thesis cannot be done (a marker never seen whole, a sphere
/// lost) is drawn again, because the lab did all of them, so the draws are conditioned on
/// that. `attempt` gets the stream after the priors (a study drawing more from it). Returns
/// the draw, what `attempt` gave and why each earlier draw was rejected; `what` names the
/// study in the error when every draw failed.
pub fn draw_until<T>(
    priors: &Priors,
    base: &toml::Table,
    rng: &mut SeededRng,
    what: &str,
    mut attempt: impl FnMut(&[Drawn], &mut SeededRng) -> Result<T>,
) -> Result<(Vec<Drawn>, T, Vec<String>)> {
    let mut rejected: Vec<String> = Vec::new();
    loop {
        let draws = priors.draw(base, rng)?;
        match attempt(&draws, rng) {
            Ok(out) => return Ok((draws, out, rejected)),
            Err(e) if rejected.len() + 1 < MAX_DRAWS => rejected.push(format!(
                "{e} (at {})",
                draws
                    .iter()
                    .map(|d| format!("{}={}", d.key, num(d.metric)))
                    .collect::<Vec<_>>()
                    .join(" ")
            )),
            Err(e) => {
                return Err(ScenarioError::invalid(
                    what,
                    format!("{MAX_DRAWS} draws in a row failed a procedure, the last: {e}"),
                ));
            }
        }
    }
}

/// Extra metrics of the suite kept beside the thesis figures.
const KEPT: [&str; 1] = ["robot_angles_fre_geometric_mm"];

impl Study for ParameterIntervals {
    /// Both files must be named.
    fn validate(&self) -> Result<()> {
        if self.suite.trim().is_empty() || self.priors.trim().is_empty() {
            return Err(ScenarioError::invalid(
                "parameter_intervals",
                "needs `suite` and `priors` files",
            ));
        }
        Ok(())
    }

    /// One trial: one draw of the priors, the thesis suite run on it.
    fn run(&self, ctx: &Context) -> Result<Outcome> {
        let members = members_of(ctx, &self.suite, "parameter_intervals.suite")?;
        let first = members
            .first()
            .ok_or_else(|| ScenarioError::invalid("parameter_intervals.suite", "no members"))?;
        let priors_path = ctx.scenario.dir().join(&self.priors);
        let priors = Priors::load(&priors_path)?;
        let base = params_table(&first.params)?;
        let mut rng = seeded(stage_seed(ctx.seed, "priors"));
        let (draws, suite_out, rejected) = draw_until(
            &priors,
            &base,
            &mut rng,
            "parameter_intervals",
            |draws, _| {
                let drawn = members
                    .iter()
                    .map(|m| with_draws(m, draws))
                    .collect::<Result<Vec<_>>>()?;
                run_members(ctx, &drawn)
            },
        )?;
        let mut out = Outcome::default();
        for key in FIGURES.iter().map(|f| f.key).chain(KEPT) {
            if let Some(v) = suite_out.get(key) {
                out.metric(key, v);
            }
        }
        let mut rows = Vec::with_capacity(draws.len());
        let mut nominal = base.clone();
        for (p, d) in priors.priors.iter().zip(&draws) {
            out.metric(format!("prior.{}", d.key), d.metric);
            let (lo, hi, dist) = match &p.range {
                Range::Uniform { lo, hi } => (num(*lo), num(*hi), "uniform"),
                Range::LogUniform { lo, hi } => (num(*lo), num(*hi), "log_uniform"),
                Range::Integer { lo, hi } => (lo.to_string(), hi.to_string(), "integer"),
                Range::Choice(v) => (num(v[0]), num(v[v.len() - 1]), "choice"),
                Range::Layout { jitter_mm, .. } => (num(-jitter_mm), num(*jitter_mm), "layout"),
            };
            let was = match &p.range {
                Range::Layout { .. } => 0.0,
                _ => slot(&mut nominal, &p.key)
                    .and_then(|v| number(v))
                    .unwrap_or(f64::NAN),
            };
            rows.push(vec![
                d.key.clone(),
                dist.into(),
                num(d.metric),
                num(was),
                lo,
                hi,
            ]);
        }
        out.table(
            "parameter_draw",
            &["key", "dist", "drawn", "nominal", "lo", "hi"],
            rows,
        );
        out.metric("draws_rejected", rejected.len() as f64);
        if !rejected.is_empty() {
            out.notes.push(format!(
                "parameter_intervals: trial 0 drew {} time(s) again: {}",
                rejected.len(),
                rejected.join("; ")
            ));
        }
        let params_file = first.dir().join(&first.file.params_file);
        let uncovered = priors.uncovered(&read_table(&params_file)?);
        out.notes.push(format!(
            "parameter_intervals: {} priors drawn and {} keys held ({}), the suite `{}` run on \
             each draw; one trial is one draw (layouts: `prior.KEY` is the RMS move of their \
             spheres, mm){}.",
            priors.priors.len(),
            priors.held.len(),
            self.priors,
            self.suite,
            if uncovered.is_empty() {
                String::new()
            } else {
                format!(
                    "; keys of {} neither drawn nor held: {}",
                    first.file.params_file,
                    uncovered.join(", ")
                )
            }
        ));
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped_params() -> ErrorParams {
        ErrorParams::load(
            Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/params.toml")),
            &toml::Table::new(),
        )
        .unwrap()
    }

    fn parse(text: &str) -> Result<Priors> {
        Priors::parse(text, Path::new("test.toml"))
    }

    fn prior_error(text: &str) -> PriorError {
        match parse(text) {
            Err(ScenarioError::Prior(e)) => e,
            other => panic!("expected a prior error, got {other:?}"),
        }
    }

    #[test]
    fn bad_ranges_are_typed_errors() {
        let e =
            prior_error("[[prior]]\nkey = \"hand.tremor_mm\"\nlo = 0.2\nhi = 0.1\nsource = \"x\"");
        assert!(matches!(e, PriorError::Range { .. }), "{e}");
        let e =
            prior_error("[[prior]]\nkey = \"hand.tremor_mm\"\nlo = nan\nhi = 0.1\nsource = \"x\"");
        assert!(matches!(e, PriorError::Range { .. }), "{e}");
        let e = prior_error(
            "[[prior]]\nkey = \"hand.tremor_mm\"\ndist = \"log_uniform\"\nlo = 0.0\nhi = 0.1\nsource = \"x\"",
        );
        assert!(matches!(e, PriorError::Range { .. }), "{e}");
        let e = prior_error("[[prior]]\nkey = \"a\"\ndist = \"normal\"\nsource = \"x\"");
        assert!(matches!(e, PriorError::UnknownDist { .. }), "{e}");
        let e =
            prior_error("[[prior]]\nkey = \"a\"\ndist = \"choice\"\nvalues = []\nsource = \"x\"");
        assert!(matches!(e, PriorError::Range { .. }), "{e}");
        let e = prior_error("[[prior]]\nkey = \"a\"\nlo = 1.0\nhi = 2.0");
        assert!(matches!(e, PriorError::NoSource { .. }), "{e}");
        let e = prior_error(
            "[[prior]]\nkey = \"a\"\nlo = 1.0\nhi = 2.0\nsource = \"x\"\n[[held]]\nkey = \"a\"\nreason = \"y\"",
        );
        assert_eq!(e, PriorError::Duplicate { key: "a".into() });
        assert!(
            parse("[[prior]]\nkey = \"a\"\nlo = 1.0\nhi = 2.0\nsource = \"x\"\nextra = 1").is_err()
        );
    }

    #[test]
    fn unknown_and_unfit_parameters_are_refused_before_any_draw() {
        let table = params_table(&shipped_params()).unwrap();
        let mut rng = seeded(1);
        let check = |text: &str| {
            parse(text)
                .unwrap()
                .draw(&table, &mut seeded(1))
                .unwrap_err()
        };
        let e = check("[[prior]]\nkey = \"hand.no_such_key\"\nlo = 1.0\nhi = 2.0\nsource = \"x\"");
        assert_eq!(
            e,
            PriorError::UnknownParameter {
                key: "hand.no_such_key".into()
            }
        );
        let e = check(
            "[[prior]]\nkey = \"rig.cameras.7.distance_mm\"\nlo = 1.0\nhi = 2.0\nsource = \"x\"",
        );
        assert!(matches!(e, PriorError::UnknownParameter { .. }), "{e}");
        let e = check("[[prior]]\nkey = \"hand\"\nlo = 1.0\nhi = 2.0\nsource = \"x\"");
        assert!(matches!(e, PriorError::Target { .. }), "{e}");
        let e = check("[[prior]]\nkey = \"lenses.seed\"\nlo = 1.0\nhi = 2.0\nsource = \"x\"");
        assert!(matches!(e, PriorError::Target { .. }), "{e}");
        let e = check("[[held]]\nkey = \"nothing.here\"\nreason = \"x\"");
        assert!(matches!(e, PriorError::UnknownParameter { .. }), "{e}");
        // A good one draws inside its range, reproducibly.
        let p = parse("[[prior]]\nkey = \"rig.cameras.1.distance_mm\"\nlo = 1100.0\nhi = 1800.0\nsource = \"x\"")
            .unwrap();
        let a = p.draw(&table, &mut rng).unwrap();
        let b = p.draw(&table, &mut seeded(1)).unwrap();
        assert_eq!(a, b);
        assert!((1100.0..=1800.0).contains(&a[0].metric));
        // The widest integer range draws without overflow; the seed it gives a u64 key is
        // then refused by the parameter set, not wrapped.
        let p = parse(
            "[[prior]]\nkey = \"lenses.seed\"\ndist = \"integer\"\nlo = -9223372036854775808\nhi = 9223372036854775807\nsource = \"x\"",
        )
        .unwrap();
        let wide = p.draw(&table, &mut seeded(3)).unwrap();
        assert!(wide[0].metric.is_finite());
        let scenario =
            crate::scenario::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("fixed_mockup.toml"))
                .unwrap();
        let negative = [Drawn {
            key: "lenses.seed".into(),
            value: toml::Value::Integer(-1),
            metric: -1.0,
        }];
        assert!(with_draws(&scenario, &negative).is_err());
    }

    #[test]
    fn the_shipped_priors_cover_every_key_of_params_toml_and_draw_valid_parameter_sets() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
        let priors = Priors::load(&dir.join("priors.toml")).unwrap();
        let file = read_table(&dir.join("params.toml")).unwrap();
        assert_eq!(priors.uncovered(&file), Vec::<String>::new());
        let params = shipped_params();
        let table = params_table(&params).unwrap();
        let scenario = crate::scenario::load(&dir.join("fixed_mockup.toml")).unwrap();
        for seed in 0..20 {
            let draws = priors.draw(&table, &mut seeded(seed)).unwrap();
            assert_eq!(draws.len(), priors.priors.len());
            for (p, d) in priors.priors.iter().zip(&draws) {
                match &p.range {
                    Range::Uniform { lo, hi } | Range::LogUniform { lo, hi } => {
                        assert!((*lo..=*hi).contains(&d.metric), "{}: {}", p.key, d.metric);
                    }
                    Range::Integer { lo, hi } => {
                        assert!((*lo as f64..=*hi as f64).contains(&d.metric), "{}", p.key);
                    }
                    Range::Choice(v) => assert!(v.contains(&d.metric), "{}", p.key),
                    Range::Layout { jitter_mm, .. } => {
                        let pts = points(&d.value).unwrap();
                        let report = MarkerDesignRules::default().check_marker(&pts).unwrap();
                        assert!(report.is_valid(), "{}: {:?}", p.key, report.violations);
                        assert!(d.metric <= jitter_mm * 3f64.sqrt(), "{}", p.key);
                    }
                }
            }
            with_draws(&scenario, &draws).unwrap();
        }
    }
}
