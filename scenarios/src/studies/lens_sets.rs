//! What the ensemble studies share: a base scenario read relative to the study's file, the
//! same scenario on another lens set or another lens field, and the fixed mock-up's 36
//! fiducials measured on one lens set.
//!
//! Every lens set of a trial runs with the trial's own seed, so two lens sets differ only
//! in their lenses (the hand, the wanding and the mock-up draw the same numbers), as in the
//! identification of `[lenses]` (docs/fidelity.md: "each a full thesis run, seed 2021").

use super::mockup_verification::MockupVerification;
use crate::error::{Result, ScenarioError};
use crate::study::{Context, Scenario, Size};
use nalgebra::Point3;

/// A lens field's two statistics (`[lenses.residual]` of `params.toml`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LensField {
    /// RMS image displacement (px).
    pub rms_px: f64,
    /// Gaussian correlation length (px).
    pub correlation_px: f64,
}

/// The single-study scenario `file`, relative to the scenario of `ctx`, on the simulated
/// lab (ensembles vary the simulated lenses).
pub fn load_base(ctx: &Context, file: &str, what: &str) -> Result<Scenario> {
    let s = ctx.scenario.load(file)?;
    if !s.file.study.is_single() {
        return Err(ScenarioError::invalid(what, "must name a single study"));
    }
    s.devices.require_sim()?;
    Ok(s)
}

/// `base` with lens set `seed` and, when given, another lens field.
pub fn on_lenses(base: &Scenario, seed: u64, field: Option<LensField>) -> Result<Scenario> {
    let mut s = base.clone();
    s.params.lenses.seed = seed;
    if let Some(f) = field {
        s.params.lenses.residual.rms_px = f.rms_px;
        s.params.lenses.residual.correlation_px = f.correlation_px;
    }
    s.params.validate()?;
    Ok(s)
}

/// The lens sets of a run's size, refused when empty.
pub fn pick_sets<'a>(size: Size, full: &'a [u64], ci: &'a [u64], what: &str) -> Result<&'a [u64]> {
    let sets = size.pick(full, ci);
    if sets.is_empty() {
        return Err(ScenarioError::invalid(what, "no lens sets"));
    }
    Ok(sets)
}

/// The mock-up verification study of a base scenario, refused for any other study.
pub fn mockup_study<'a>(base: &'a Scenario, what: &str) -> Result<&'a MockupVerification> {
    match base.file.study.downcast_ref::<MockupVerification>() {
        Some(m) if !m.broken => Ok(m),
        _ => Err(ScenarioError::invalid(
            what,
            "must be an intact mockup_verification scenario (e.g. fixed_mockup.toml)",
        )),
    }
}

/// The fiducials of one lens set: the model's (in M) and every try's measured ones (in K,
/// or in Mi when mobile), in CNC order (x rank major, then y rank).
#[derive(Debug, Clone, PartialEq)]
pub struct Touches {
    /// The fiducials as designed, in M.
    pub nominal: Vec<Point3<f64>>,
    /// One list of 36 measured fiducials per try.
    pub tries: Vec<Vec<Point3<f64>>>,
}

/// Calibrates the lab on `scenario` (one lens set) and touches the fiducials for every try
/// of the study at the run's size, with the trial's `seed`.
pub fn touch_tries(
    study: &MockupVerification,
    scenario: &Scenario,
    seed: u64,
    size: Size,
) -> Result<Touches> {
    let ctx = Context {
        scenario,
        seed,
        size,
    };
    let bench = study.bench(&ctx)?;
    let tries = size.pick(study.tries, study.tries_ci);
    let tries = (0..tries)
        .map(|t| study.measure(&ctx, &bench, t))
        .collect::<Result<Vec<_>>>()?;
    Ok(Touches {
        nominal: bench.station.mockup.nominal.fiducials.clone(),
        tries,
    })
}
