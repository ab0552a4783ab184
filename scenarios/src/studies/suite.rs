//! A suite: several scenario files run as one trial (`thesis.toml` runs every experiment).
//! Each member runs with its own seed derived from the suite trial's seed and the member's
//! name, and members run in parallel (their outcomes are concatenated in file order).

use crate::error::{Result, ScenarioError};
use crate::outcome::Outcome;
use crate::study::{Context, Scenario, Setting, Study};
use navtwin_lab::seeds::stage_seed;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// `kind = "suite"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Suite {
    /// Member scenario files, relative to the suite's file.
    pub scenarios: Vec<String>,
}

impl Suite {
    /// Loads every member (members must not be suites themselves, to forbid cycles).
    pub fn members(&self, suite: &Setting) -> Result<Vec<Scenario>> {
        self.scenarios
            .iter()
            .map(|f| {
                let s = suite.load(f)?;
                if s.file.study.downcast_ref::<Suite>().is_some() {
                    return Err(ScenarioError::invalid(
                        format!("suite member {f}"),
                        "a suite cannot contain a suite",
                    ));
                }
                s.devices.require_sim()?;
                Ok(s)
            })
            .collect()
    }
}

/// The members of the suite `file` (relative to the scenario of `ctx`), for a study that
/// re-runs them; anything but a suite is refused, `what` naming the setting.
pub fn members_of(ctx: &Context, file: &str, what: &str) -> Result<Vec<Scenario>> {
    let suite = ctx.scenario.load(file)?;
    let Some(s) = suite.file.study.downcast_ref::<Suite>() else {
        return Err(ScenarioError::invalid(
            what,
            "must be a suite (e.g. thesis.toml)",
        ));
    };
    s.members(&suite)
}

impl Study for Suite {
    /// A suite needs members.
    fn validate(&self) -> Result<()> {
        if self.scenarios.is_empty() {
            return Err(ScenarioError::invalid("suite.scenarios", "empty"));
        }
        Ok(())
    }

    /// A suite runs its member files.
    fn is_single(&self) -> bool {
        false
    }

    /// Runs every member once.
    fn run(&self, ctx: &Context) -> Result<Outcome> {
        run_members(ctx, &self.members(ctx.scenario)?)
    }
}

/// Runs `members` as one suite trial of `ctx`: each with its own seed derived from the
/// trial's seed and the member's name, in parallel, outcomes concatenated in member order.
/// [`Suite::run`] runs its files so; a study that re-runs the suite's members with other
/// parameters (e.g. [`super::parameter_intervals`]) passes them here to get the same seeds.
pub fn run_members(ctx: &Context, members: &[Scenario]) -> Result<Outcome> {
    let outcomes: Vec<Result<Outcome>> = members
        .par_iter()
        .map(|m| {
            let sub = Context {
                scenario: m,
                seed: stage_seed(ctx.seed, &m.file.name),
                size: ctx.size,
            };
            m.file.study.run(&sub)
        })
        .collect();
    let mut all = Outcome::default();
    for o in outcomes {
        all.extend(o?);
    }
    Ok(all)
}
