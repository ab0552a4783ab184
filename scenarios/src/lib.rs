//! navtwin-scenarios: every thesis experiment as a scenario file, one runner, Monte Carlo
//! trials with sharding and merge, and the reports (Markdown, CSV, SVG plots).
//!
//! Main type: [`Scenario`] — a TOML file naming its device set (navtwin-lab's `[tracker]`,
//! `[robot]`, `[slicer]`, `[operator]`), its seed, the shared parameter file
//! (`scenarios/params.toml`) with overrides, and its study. [`run_scenario`] runs it on the
//! lab navtwin-lab builds (simulated or live); [`merge`] joins shard outputs; [`cli`] holds
//! the `navtwin run` / `navtwin merge` verbs.

#![warn(missing_docs)]

pub mod cli;
pub mod error;
pub mod outcome;
pub mod output;
pub mod plots;
pub mod polyfit;
pub mod rerun_log;
pub mod runner;
pub mod schema;
pub mod stats;
pub mod studies;
pub mod thesis;

pub use cli::{MergeArgs, RunArgs, cli_merge, cli_run};
pub use error::{Result, ScenarioError};
pub use output::Shard;
pub use runner::{
    RunOptions, RunReport, merge, run_scenario, run_scenario_recorded, run_trial, run_trial_live,
};
pub use schema::Scenario;
pub use studies::Size;
pub use thesis::{Basis, Figure};
