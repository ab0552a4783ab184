//! The runner: a scenario file → trials (in parallel, rayon) → run directory; and `merge`
//! of shard directories into the run directory the single run would have written.
//!
//! Trial `i` always runs with [`trial_seed`]`(seed, i)` and results are collected in trial
//! order, so the output does not depend on the number of threads (`RAYON_NUM_THREADS`)
//! nor on how the trials are sharded.

use crate::error::{Result, ScenarioError};
use crate::outcome::Outcome;
use crate::output::{
    DETAIL_DIR, RunMeta, Shard, TrialRecord, Trials, finalize, read_meta, read_trials, write_meta,
    write_notes, write_table, write_trials,
};
use crate::rerun_log::Recording;
use crate::scenario;
use crate::study::{Scenario, Size};
use crate::thesis::Figure;
use indicatif::{ProgressBar, ProgressStyle};
use navtwin_lab::LabError;
use navtwin_lab::bench::{LiveDevices, operator_of};
use navtwin_lab::seeds::trial_seed;
use navtwin_viz::VizOptions;
use rayon::prelude::*;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

/// How to run a scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct RunOptions {
    /// Directory for the outputs; nothing is written without it.
    pub out: Option<PathBuf>,
    /// Replaces the scenario's seed.
    pub seed: Option<u64>,
    /// Number of Monte Carlo trials (1 = a single run).
    pub trials: usize,
    /// Run only this slice of the trials.
    pub shard: Option<Shard>,
    /// Full or CI size.
    pub size: Size,
    /// Show a progress bar (only ever drawn when stderr is a terminal).
    pub progress: bool,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            out: None,
            seed: None,
            trials: 1,
            shard: None,
            size: Size::Full,
            progress: false,
        }
    }
}

/// What a run produced.
#[derive(Debug, Clone, PartialEq)]
pub struct RunReport {
    /// Scenario, seed, trials, size, shard.
    pub meta: RunMeta,
    /// The trials' metrics.
    pub trials: Trials,
    /// The thesis figures among the metrics (mean over this run's trials).
    pub figures: Vec<Figure>,
    /// Trial 0's notes (empty when trial 0 is in another shard).
    pub notes: Vec<String>,
}

impl RunReport {
    /// The thesis figure with this key, if the run has it.
    pub fn figure(&self, key: &str) -> Option<&Figure> {
        self.figures.iter().find(|f| f.key == key)
    }
}

fn progress_bar(n: usize, wanted: bool) -> ProgressBar {
    if !wanted || !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(n as u64);
    if let Ok(style) =
        ProgressStyle::with_template("{bar:40} {pos}/{len} trials {elapsed} (eta {eta})")
    {
        bar.set_style(style);
    }
    bar
}

/// Writes trial 0's tables, plots and notes into `dir/trial0/`.
fn write_detail(dir: &Path, outcome: &Outcome) -> Result<()> {
    let detail = dir.join(DETAIL_DIR);
    std::fs::create_dir_all(&detail).map_err(|e| ScenarioError::io(&detail, e))?;
    for t in &outcome.tables {
        write_table(&detail, t)?;
    }
    for p in &outcome.plots {
        p.write(&detail)?;
    }
    write_notes(&detail, &outcome.notes)
}

/// Runs one trial of a loaded scenario with an explicit seed (tests and benches use it);
/// a scenario with a live tracker opens its devices ([`LiveDevices::open`]) for the trial.
pub fn run_trial(scenario: &Scenario, seed: u64, size: Size) -> Result<Outcome> {
    match open_live(scenario)? {
        Some(live) => run_trial_live(scenario, seed, size, &live),
        None => scenario.file.study.run(&scenario.context(seed, size)),
    }
}

/// Runs one trial of a study that can run live (pointer calibration, mock-up
/// verification, robot registration) on live devices; other studies are refused with
/// [`LabError::LiveDeviceUnavailable`] ([`crate::study::Study::run_live`]).
pub fn run_trial_live(
    scenario: &Scenario,
    seed: u64,
    size: Size,
    live: &LiveDevices,
) -> Result<Outcome> {
    scenario
        .file
        .study
        .run_live(&scenario.context(seed, size), live)
}

/// The scenario's live devices with the operator it names, or `None` when its tracker is
/// simulated; a study that cannot run live is refused before anything is opened.
fn open_live(scenario: &Scenario) -> Result<Option<LiveDevices>> {
    let devices = &scenario.devices;
    if !devices.tracker_is_live() {
        devices.refuse_live_robot_with_sim_tracker()?;
        return Ok(None);
    }
    if !scenario.file.study.runs_live() {
        return Err(LabError::LiveDeviceUnavailable {
            device: "tracker",
            kind: devices.tracker.kind(),
        }
        .into());
    }
    Ok(LiveDevices::open(devices, operator_of(&devices.operator))?)
}

/// Runs a scenario file: its trials (or its shard's), then writes the run directory.
pub fn run_scenario(path: &Path, opts: &RunOptions) -> Result<RunReport> {
    run_scenario_recorded(path, opts, &VizOptions::default())
}

/// [`run_scenario`], recording trial 0 (if it is in this shard) as `viz` asks
/// ([`crate::rerun_log`]); the outputs are the same with or without a recording. With a
/// live tracker the devices are opened once and the trials run one after another.
pub fn run_scenario_recorded(
    path: &Path,
    opts: &RunOptions,
    viz: &VizOptions,
) -> Result<RunReport> {
    let scenario = scenario::load(path)?;
    let live = open_live(&scenario)?;
    if opts.trials == 0 {
        return Err(ScenarioError::invalid("trials", "must be at least 1"));
    }
    let seed = opts.seed.unwrap_or(scenario.file.seed);
    let range = opts.shard.map_or(0..opts.trials, |s| s.range(opts.trials));
    let bar = progress_bar(range.len(), opts.progress);
    let trial = |i: usize| -> Result<(usize, u64, Outcome)> {
        let s = trial_seed(seed, i as u64);
        let mut outcome = match &live {
            Some(l) => run_trial_live(&scenario, s, opts.size, l)?,
            None => scenario.file.study.run(&scenario.context(s, opts.size))?,
        };
        if i != 0 {
            outcome.tables.clear();
            outcome.plots.clear();
        }
        bar.inc(1);
        Ok((i, s, outcome))
    };
    let recording = Recording::open(&scenario.file.name, viz)?;
    // Trial 0 runs inside the recording (if any) on its own; the others in parallel on
    // the sim, one after another on live devices.
    let recorded = recording
        .as_ref()
        .filter(|_| range.start == 0 && !range.is_empty());
    let rest = if recorded.is_some() {
        1..range.end
    } else {
        range.clone()
    };
    let head = recorded.map(|rec| rec.run(|| trial(0)));
    let tail: Vec<Result<(usize, u64, Outcome)>> = if live.is_some() {
        rest.map(trial).collect()
    } else {
        rest.into_par_iter().map(trial).collect()
    };
    let results: Vec<Result<(usize, u64, Outcome)>> = head.into_iter().chain(tail).collect();
    bar.finish_and_clear();
    let mut names: Option<Vec<String>> = None;
    let mut records = Vec::with_capacity(results.len());
    let mut first = None;
    for r in results {
        let (index, seed, outcome) = r?;
        let these: Vec<String> = outcome.metrics.iter().map(|m| m.key.clone()).collect();
        match &names {
            None => names = Some(these),
            Some(n) if *n != these => {
                return Err(ScenarioError::Merge(format!(
                    "trial {index} produced metrics {these:?}, trial {} produced {n:?}",
                    range.start
                )));
            }
            Some(_) => {}
        }
        records.push(TrialRecord {
            index,
            seed,
            values: outcome.metrics.iter().map(|m| m.value).collect(),
        });
        if index == 0 {
            first = Some(outcome);
        }
    }
    let trials = Trials {
        names: names.unwrap_or_default(),
        records,
    };
    let meta = RunMeta {
        scenario: scenario.file.name.clone(),
        seed,
        trials: opts.trials,
        size: opts.size.as_str().into(),
        shard: opts.shard,
    };
    if let Some(dir) = &opts.out {
        std::fs::create_dir_all(dir).map_err(|e| ScenarioError::io(dir, e))?;
        if let Some(o) = &first {
            write_detail(dir, o)?;
        }
        if opts.shard.is_some() {
            write_meta(dir, &meta)?;
            write_trials(dir, &trials)?;
        } else {
            finalize(dir, &meta, &trials)?;
        }
    }
    Ok(RunReport {
        figures: trials.figures(),
        meta,
        trials,
        notes: first.map(|o| o.notes).unwrap_or_default(),
    })
}

/// Copies the files of `from` into `to` (one level: the detail directory is flat).
fn copy_flat(from: &Path, to: &Path) -> Result<()> {
    std::fs::create_dir_all(to).map_err(|e| ScenarioError::io(to, e))?;
    for entry in std::fs::read_dir(from).map_err(|e| ScenarioError::io(from, e))? {
        let entry = entry.map_err(|e| ScenarioError::io(from, e))?;
        let target = to.join(entry.file_name());
        std::fs::copy(entry.path(), &target).map_err(|e| ScenarioError::io(&target, e))?;
    }
    Ok(())
}

/// Joins the shard directories of one run into `out`, as the single run would have
/// written it. Refuses shards of different runs, missing or repeated shards.
pub fn merge(dirs: &[PathBuf], out: &Path) -> Result<RunReport> {
    let mut shards: Vec<(RunMeta, &PathBuf)> = dirs
        .iter()
        .map(|d| read_meta(d).map(|m| (m, d)))
        .collect::<Result<_>>()?;
    let Some((first, _)) = shards.first().cloned() else {
        return Err(ScenarioError::Merge("no shard directories given".into()));
    };
    let count = first
        .shard
        .ok_or_else(|| {
            ScenarioError::Merge(format!("{} is a whole run, not a shard", dirs[0].display()))
        })?
        .count;
    for (m, d) in &shards {
        let same = m.scenario == first.scenario
            && m.seed == first.seed
            && m.trials == first.trials
            && m.size == first.size
            && m.shard.is_some_and(|s| s.count == count);
        if !same {
            return Err(ScenarioError::Merge(format!(
                "{} belongs to another run ({} seed {} trials {} size {} shard {:?})",
                d.display(),
                m.scenario,
                m.seed,
                m.trials,
                m.size,
                m.shard
            )));
        }
    }
    shards.sort_by_key(|(m, _)| m.shard.map_or(0, |s| s.index));
    let indices: Vec<usize> = shards
        .iter()
        .map(|(m, _)| m.shard.map_or(0, |s| s.index))
        .collect();
    if indices != (0..count).collect::<Vec<_>>() {
        return Err(ScenarioError::Merge(format!(
            "need shards 0..{count} exactly once, got {indices:?}"
        )));
    }
    let mut names: Option<Vec<String>> = None;
    let mut records = Vec::with_capacity(first.trials);
    for (_, d) in &shards {
        let t = read_trials(d)?;
        if !t.records.is_empty() {
            match &names {
                None => names = Some(t.names.clone()),
                Some(n) if *n != t.names => {
                    return Err(ScenarioError::Merge(format!(
                        "{} has other metric columns",
                        d.display()
                    )));
                }
                Some(_) => {}
            }
        }
        records.extend(t.records);
    }
    if records.iter().map(|r| r.index).ne(0..first.trials) {
        return Err(ScenarioError::Merge("trials are not 0..N in order".into()));
    }
    let trials = Trials {
        names: names.unwrap_or_default(),
        records,
    };
    let meta = RunMeta {
        shard: None,
        ..first
    };
    std::fs::create_dir_all(out).map_err(|e| ScenarioError::io(out, e))?;
    if let Some((_, d)) = shards.iter().find(|(_, d)| d.join(DETAIL_DIR).is_dir()) {
        copy_flat(&d.join(DETAIL_DIR), &out.join(DETAIL_DIR))?;
    }
    finalize(out, &meta, &trials)?;
    let notes = crate::output::read_notes(&out.join(DETAIL_DIR))?;
    Ok(RunReport {
        figures: trials.figures(),
        meta,
        trials,
        notes,
    })
}
