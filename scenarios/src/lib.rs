//! navtwin-scenarios: every thesis experiment as a scenario file, one runner, Monte Carlo
//! trials with sharding and merge, and the reports (Markdown, CSV, SVG plots).
//!
//! Main type: [`Scenario`] — a TOML file naming its device set (navtwin-lab's `[tracker]`,
//! `[robot]`, `[slicer]`, `[operator]`), its seed, the shared parameter file
//! (`scenarios/params.toml`) with overrides, and its study ([`scenario::load`] reads one).
//! [`run_scenario`] runs it on the
//! lab navtwin-lab builds (simulated or live); [`merge`] joins shard outputs. Each study is
//! one module of [`studies`] implementing [`study::Study`] and one variant of
//! [`AnyStudy`]. The library prints nothing: the `navtwin run` and `navtwin merge` verbs
//! (the root binary) print its [`RunReport`]s.

#![warn(missing_docs)]

pub mod error;
pub mod outcome;
pub mod output;
pub mod plots;
pub mod polyfit;
pub mod printed;
pub mod rerun_log;
pub mod runner;
pub mod scenario;
pub mod stats;
pub mod studies;
pub mod study;
pub mod thesis;

pub use error::{Result, ScenarioError};
pub use output::Shard;
pub use runner::{
    RunOptions, RunReport, merge, run_scenario, run_scenario_recorded, run_trial, run_trial_live,
};
pub use scenario::AnyStudy;
pub use study::{Context, Scenario, Setting, Size, Study};
pub use thesis::{Basis, Figure};
