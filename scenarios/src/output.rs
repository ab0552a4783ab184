//! The files of a run directory, and reading them back for `merge`.
//!
//! * `run.json` — scenario, seed, trial count, size and shard (none for a whole run);
//! * `trials.csv` — one row a trial in trial order: `trial,seed,<metric>…`;
//! * `trials_summary.csv` — per metric: n, mean, sd, min, p5, p50, p95, max;
//! * `summary.json` — the thesis figures present in the run (twin = mean over trials), each
//!   with its band and its `"basis"` (see [`crate::thesis::Basis`]);
//! * `report.md` — the same in prose and tables, with the notes of the studies;
//! * `hist_<metric>.svg` — the distribution of each metric, for more than one trial;
//! * `trial0/` — trial 0's detail tables (CSV) and plots (SVG).
//!
//! A shard directory holds only `run.json` and `trials.csv`; `merge` writes the rest, so
//! merged shards equal the single run byte for byte. Numbers are written with Rust's
//! shortest round-trip formatting, so reading them back is exact.

use crate::error::{Result, ScenarioError};
use crate::plots::Plot;
use crate::stats::Summary;
use crate::thesis::{FIGURES, Figure};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::Path;

/// The sub-directory holding trial 0's tables, plots and notes.
pub const DETAIL_DIR: &str = "trial0";

/// A slice `index` of `count` of the trials (`--shard I/N`, I from 0).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// This shard, 0 ≤ index < count.
    pub index: usize,
    /// Number of shards.
    pub count: usize,
}

impl Shard {
    /// Parses `I/N`.
    pub fn parse(text: &str) -> Result<Self> {
        let bad = || ScenarioError::invalid("shard", format!("`{text}` is not I/N with 0 ≤ I < N"));
        let (i, n) = text.split_once('/').ok_or_else(bad)?;
        let index: usize = i.trim().parse().map_err(|_| bad())?;
        let count: usize = n.trim().parse().map_err(|_| bad())?;
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Self { index, count })
    }

    /// The trials of this shard: a contiguous block of `0..trials`.
    pub fn range(&self, trials: usize) -> std::ops::Range<usize> {
        (self.index * trials / self.count)..((self.index + 1) * trials / self.count)
    }
}

/// What `run.json` says about a run or shard.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RunMeta {
    /// Scenario name.
    pub scenario: String,
    /// Base seed of the trials.
    pub seed: u64,
    /// Total trials of the run (all shards together).
    pub trials: usize,
    /// `full` or `ci`.
    pub size: String,
    /// The shard, or none for a whole run.
    pub shard: Option<Shard>,
}

/// One trial's metrics.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialRecord {
    /// Trial index.
    pub index: usize,
    /// Trial seed.
    pub seed: u64,
    /// Metric values, in the order of the run's metric names.
    pub values: Vec<f64>,
}

/// All trials of a run (or shard) with their metric names.
#[derive(Debug, Clone, PartialEq)]
pub struct Trials {
    /// Metric names (the CSV columns after `trial,seed`).
    pub names: Vec<String>,
    /// Rows in trial order.
    pub records: Vec<TrialRecord>,
}

impl Trials {
    /// One trial's value of a metric, by trial position and metric name.
    pub fn value(&self, trial: usize, key: &str) -> Option<f64> {
        let column = self.names.iter().position(|n| n == key)?;
        self.records.get(trial)?.values.get(column).copied()
    }

    /// Per-metric summaries, in column order.
    pub fn summaries(&self) -> Vec<(String, Summary)> {
        self.names
            .iter()
            .enumerate()
            .filter_map(|(c, name)| {
                let v: Vec<f64> = self.records.iter().map(|r| r.values[c]).collect();
                Summary::of(&v).map(|s| (name.clone(), s))
            })
            .collect()
    }

    /// The thesis figures present among the metrics (twin = mean over trials; with the
    /// interval over trials for more than one).
    pub fn figures(&self) -> Vec<Figure> {
        let summaries = self.summaries();
        FIGURES
            .iter()
            .filter_map(|f| {
                summaries
                    .iter()
                    .find(|(n, _)| n == f.key)
                    .map(|(_, s)| f.over_trials(s))
            })
            .collect()
    }
}

fn write(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).map_err(|e| ScenarioError::io(path, e))
}

fn read(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| ScenarioError::io(path, e))
}

/// Writes `run.json`.
pub fn write_meta(dir: &Path, meta: &RunMeta) -> Result<()> {
    let text = serde_json::to_string_pretty(meta)
        .map_err(|e| ScenarioError::parse(dir.join("run.json"), e.to_string()))?;
    write(&dir.join("run.json"), &(text + "\n"))
}

/// Reads `run.json`.
pub fn read_meta(dir: &Path) -> Result<RunMeta> {
    let path = dir.join("run.json");
    serde_json::from_str(&read(&path)?).map_err(|e| ScenarioError::parse(path, e.to_string()))
}

/// Writes `trials.csv`.
pub fn write_trials(dir: &Path, trials: &Trials) -> Result<()> {
    let mut s = String::from("trial,seed");
    for n in &trials.names {
        s.push(',');
        s.push_str(n);
    }
    s.push('\n');
    for r in &trials.records {
        let _ = write!(s, "{},{}", r.index, r.seed);
        for v in &r.values {
            let _ = write!(s, ",{v}");
        }
        s.push('\n');
    }
    write(&dir.join("trials.csv"), &s)
}

/// Reads `trials.csv` back exactly.
pub fn read_trials(dir: &Path) -> Result<Trials> {
    let path = dir.join("trials.csv");
    let text = read(&path)?;
    let bad = |m: String| ScenarioError::parse(path.clone(), m);
    let mut lines = text.lines();
    let header: Vec<&str> = lines
        .next()
        .ok_or_else(|| bad("empty".into()))?
        .split(',')
        .collect();
    if header.len() < 2 || header[0] != "trial" || header[1] != "seed" {
        return Err(bad("header must start with trial,seed".into()));
    }
    let names: Vec<String> = header[2..].iter().map(|s| s.to_string()).collect();
    let mut records = Vec::new();
    for (no, line) in lines.enumerate() {
        let cells: Vec<&str> = line.split(',').collect();
        if cells.len() != header.len() {
            return Err(bad(format!(
                "row {} has {} cells, not {}",
                no + 1,
                cells.len(),
                header.len()
            )));
        }
        let index = cells[0]
            .parse()
            .map_err(|_| bad(format!("row {}: trial", no + 1)))?;
        let seed = cells[1]
            .parse()
            .map_err(|_| bad(format!("row {}: seed", no + 1)))?;
        let values = cells[2..]
            .iter()
            .map(|c| {
                c.parse::<f64>()
                    .map_err(|_| bad(format!("row {}: `{c}`", no + 1)))
            })
            .collect::<Result<Vec<f64>>>()?;
        records.push(TrialRecord {
            index,
            seed,
            values,
        });
    }
    Ok(Trials { names, records })
}

/// Writes a detail table as CSV.
pub fn write_table(dir: &Path, table: &crate::outcome::Table) -> Result<()> {
    let mut s = table.header.join(",");
    s.push('\n');
    for row in &table.rows {
        s.push_str(&row.join(","));
        s.push('\n');
    }
    write(&dir.join(format!("{}.csv", table.name)), &s)
}

fn figures_json(figures: &[Figure]) -> Result<String> {
    #[derive(Serialize)]
    struct SummaryJson<'a> {
        figures: &'a [Figure],
    }
    serde_json::to_string_pretty(&SummaryJson { figures })
        .map(|s| s + "\n")
        .map_err(|e| ScenarioError::invalid("summary.json", e.to_string()))
}

/// The figure table as fixed-width text (what `navtwin run` prints): per figure its
/// thesis band, the twin's value, whether it is inside, and its basis (`fitted: PARAMETER`,
/// `tied to FIGURE`, `predicted`, `twin band`; see [`crate::thesis::Basis`]).
pub fn figure_table(figures: &[Figure]) -> String {
    let mut s = format!(
        "{:<27} {:>21} {:>11}  {:<6}  {}\n",
        "figure", "thesis [lo, hi]", "twin", "within", "basis"
    );
    for f in figures {
        let _ = writeln!(
            s,
            "{:<27} [{:>8.5}, {:>8.5}] {:>11.5}  {:<6}  {}{}",
            f.key,
            f.thesis[0],
            f.thesis[1],
            f.twin,
            if f.within { "yes" } else { "NO" },
            f.basis,
            if f.note.is_some() { "  (see note)" } else { "" }
        );
    }
    s
}

/// Writes everything a whole run derives from its trials (see the module docs), after
/// the trials themselves and, when present, `trial0/`.
pub fn finalize(dir: &Path, meta: &RunMeta, trials: &Trials) -> Result<()> {
    let notes = read_notes(&dir.join(DETAIL_DIR))?;
    write_meta(dir, meta)?;
    write_trials(dir, trials)?;
    let summaries = trials.summaries();
    let mut s = String::from("metric,n,mean,sd,min,p5,p50,p95,max\n");
    for (name, m) in &summaries {
        let _ = writeln!(
            s,
            "{name},{},{},{},{},{},{},{},{}",
            m.n, m.mean, m.sd, m.min, m.p5, m.p50, m.p95, m.max
        );
    }
    write(&dir.join("trials_summary.csv"), &s)?;
    let figures = trials.figures();
    write(&dir.join("summary.json"), &figures_json(&figures)?)?;
    if trials.records.len() > 1 {
        for (c, name) in trials.names.iter().enumerate() {
            Plot::Histogram {
                name: format!("hist_{name}"),
                title: format!("{name} over {} trials", trials.records.len()),
                x_label: name.clone(),
                values: trials.records.iter().map(|r| r.values[c]).collect(),
                bins: 20,
                references: vec![],
            }
            .write(dir)?;
        }
    }
    write(
        &dir.join("report.md"),
        &report(dir, meta, &summaries, &figures, &notes)?,
    )
}

fn report(
    dir: &Path,
    meta: &RunMeta,
    summaries: &[(String, Summary)],
    figures: &[Figure],
    notes: &[String],
) -> Result<String> {
    let mut s = format!(
        "# {}\n\nSeed {}, {} trial(s), size `{}`. Every number traces to this seed and \
         `scenarios/params.toml` (with the scenario's overrides).\n\n",
        meta.scenario, meta.seed, meta.trials, meta.size
    );
    if !figures.is_empty() {
        s.push_str(
            "## Thesis figures\n\nBasis: `fitted` — a parameter of `params.toml` was identified \
             from the figure (named); `tied` — it follows from a fitted figure; `predicted` — no \
             parameter came from it; `twin band` — the thesis gives no range, the band is the \
             twin's own. Only a predicted figure inside its band tests the model.\n\n\
             | key | figure | thesis | twin | within | basis |\n|---|---|---|---|---|---|\n",
        );
        for f in figures {
            let _ = writeln!(
                s,
                "| `{}` | {} | {:.5}–{:.5} | {:.5} | {} | {} |",
                f.key,
                f.label,
                f.thesis[0],
                f.thesis[1],
                f.twin,
                if f.within { "yes" } else { "**no**" },
                f.basis
            );
        }
        for f in figures.iter().filter(|f| f.note.is_some()) {
            let _ = writeln!(
                s,
                "\nNote on `{}`: {}",
                f.key,
                f.note.as_deref().unwrap_or("")
            );
        }
        s.push('\n');
    }
    if figures.iter().any(|f| f.interval.is_some()) {
        s.push_str(&interval_table(figures));
    }
    s.push_str("## Metrics\n\n| metric | n | mean | sd | p5 | p50 | p95 |\n|---|---|---|---|---|---|---|\n");
    for (name, m) in summaries {
        let _ = writeln!(
            s,
            "| `{name}` | {} | {:.6} | {:.6} | {:.6} | {:.6} | {:.6} |",
            m.n, m.mean, m.sd, m.p5, m.p50, m.p95
        );
    }
    if !notes.is_empty() {
        s.push_str("\n## Notes\n\n");
        for n in notes {
            let _ = writeln!(s, "- {n}");
        }
    }
    let detail = dir.join(DETAIL_DIR);
    if detail.is_dir() {
        let mut files: Vec<String> = std::fs::read_dir(&detail)
            .map_err(|e| ScenarioError::io(&detail, e))?
            .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
            .collect();
        files.sort();
        s.push_str("\n## Trial 0 details\n\n");
        for f in files.iter().filter(|f| !f.ends_with(".svg")) {
            let _ = writeln!(s, "- [{f}]({DETAIL_DIR}/{f})");
        }
        for f in files.iter().filter(|f| f.ends_with(".svg")) {
            let _ = writeln!(s, "\n![{f}]({DETAIL_DIR}/{f})");
        }
    }
    Ok(s)
}

/// What a figure's interval over trials says, by basis: only a `predicted` figure's
/// interval is judged against the thesis' band ("overlaps" or "misses by GAP"); fitted,
/// tied and twin-band figures are reported.
pub fn interval_verdict(f: &Figure) -> String {
    match (&f.interval, &f.basis) {
        (None, _) => String::new(),
        (Some(i), crate::thesis::Basis::Predicted) if i.overlaps => "overlaps".into(),
        (Some(i), crate::thesis::Basis::Predicted) => format!(
            "**misses** ({} the band by {:.5})",
            if i.gap > 0.0 { "above" } else { "below" },
            i.gap.abs()
        ),
        (Some(_), b) => format!("reported ({})", b.kind()),
    }
}

/// The report's table of the figures' intervals over trials (5–95 %, extremes, median)
/// next to the thesis' bands and bases.
fn interval_table(figures: &[Figure]) -> String {
    let mut s = String::from(
        "## Intervals over the trials\n\nEach figure over the run's trials (for \
         `parameter_intervals.toml`, one draw of the unsourced parameters a trial): the \
         5–95 % interval, the extremes and the median, next to the thesis' band. Only a \
         `predicted` figure is judged (its 5–95 % interval overlaps the band or misses it); \
         fitted, tied and twin-band figures are reported.\n\n\
         | key | thesis | 5–95 % | min–max | median | n | basis | verdict |\n\
         |---|---|---|---|---|---|---|---|\n",
    );
    for f in figures {
        let Some(i) = &f.interval else { continue };
        let _ = writeln!(
            s,
            "| `{}` | {:.5}–{:.5} | {:.5}–{:.5} | {:.5}–{:.5} | {:.5} | {} | {} | {} |",
            f.key,
            f.thesis[0],
            f.thesis[1],
            i.p5,
            i.p95,
            i.min,
            i.max,
            i.p50,
            i.n,
            f.basis,
            interval_verdict(f)
        );
    }
    s.push('\n');
    s
}

/// Writes `notes.txt` (one note a line) into trial 0's detail directory.
pub fn write_notes(dir: &Path, notes: &[String]) -> Result<()> {
    let mut s = String::new();
    for n in notes {
        s.push_str(&n.replace('\n', " "));
        s.push('\n');
    }
    write(&dir.join("notes.txt"), &s)
}

/// Reads `notes.txt`, empty when absent.
pub fn read_notes(dir: &Path) -> Result<Vec<String>> {
    let path = dir.join("notes.txt");
    if !path.exists() {
        return Ok(vec![]);
    }
    Ok(read(&path)?.lines().map(str::to_owned).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A one-trial run whose metrics are all twelve thesis figures.
    fn all_figures() -> Trials {
        Trials {
            names: FIGURES.iter().map(|f| f.key.to_owned()).collect(),
            records: vec![TrialRecord {
                index: 0,
                seed: 1,
                values: FIGURES.iter().map(|f| f.band[0]).collect(),
            }],
        }
    }

    #[test]
    fn summary_json_and_the_report_carry_each_figures_basis() {
        let dir = tempfile::tempdir().unwrap();
        let meta = RunMeta {
            scenario: "basis".into(),
            seed: 1,
            trials: 1,
            size: "ci".into(),
            shard: None,
        };
        finalize(dir.path(), &meta, &all_figures()).unwrap();
        let summary: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.path().join("summary.json")).unwrap(),
        )
        .unwrap();
        let figures = summary["figures"].as_array().unwrap();
        assert_eq!(figures.len(), FIGURES.len());
        for (json, f) in figures.iter().zip(&FIGURES) {
            assert_eq!(json["key"], f.key);
            assert_eq!(json["basis"]["kind"], f.basis.kind(), "{json}");
            if f.basis.kind() == "fitted" {
                assert!(!json["basis"]["parameters"].as_array().unwrap().is_empty());
            }
        }
        let robot = figures.iter().find(|j| j["key"] == "robot_fre_mm").unwrap();
        assert_eq!(
            robot["basis"]["parameters"],
            serde_json::json!(["lenses.residual.rms_px", "lenses.residual.correlation_px"])
        );
        let report = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
        assert!(report.contains("| within | basis |"));
        for f in &FIGURES {
            let row = report
                .lines()
                .find(|l| l.starts_with(&format!("| `{}` |", f.key)))
                .unwrap_or_else(|| panic!("no row for {}", f.key));
            assert!(row.ends_with(&format!("| {} |", f.basis)), "{row}");
        }
    }

    #[test]
    fn the_console_table_has_a_basis_column() {
        let table = figure_table(&all_figures().figures());
        let mut lines = table.lines();
        assert!(lines.next().unwrap().ends_with("basis"));
        let rows: Vec<&str> = lines.collect();
        assert_eq!(rows.len(), FIGURES.len());
        for (row, f) in rows.iter().zip(&FIGURES) {
            assert!(row.starts_with(f.key), "{row}");
            assert!(row.contains(&format!("  {}", f.basis)), "{row}");
        }
        let row = |key: &str| *rows.iter().find(|r| r.starts_with(key)).unwrap();
        assert!(row("spin_rms_robot_mm").ends_with("fitted: tracker.sensor.centroid_noise_px"));
        assert!(row("fixed_tre18_mm").ends_with("tied to fixed_fre36_mm"));
        assert!(row("pivot_rms_mm").ends_with("predicted"));
        assert!(row("navigation_tip_error_mm").ends_with("twin band"));
    }
}
