//! Predictions conditioned on the lab (issue 29.3): the thesis suite over draws of the
//! unsourced parameters, with the fitted parameters re-identified in every draw instead of
//! held, and the predicted figures reported as a predictive distribution against the thesis.
//!
//! One trial runs every draw (`draws`, `draws_ci`), each from its own seed
//! (`stage_seed(trial seed, "draw I")`). A draw is:
//! 1. the priors file's draw ([`super::parameter_intervals`]), and from the same stream the
//!    parameters [`super::parameter_intervals`] holds although nothing identifies them: the
//!    lens field's correlation length ℓ (uniform in `correlation_px`) and Mi's position on its
//!    post in the mobile mock-up (uniform in `mi_position_mm`, per axis; its 20° tilt held).
//!    The lever (`pointer.tip_distance_mm`) is already one of the priors;
//! 2. the lens RMS re-identified at that ℓ: the fixed mock-up's FRE₃₆ and the robot FRE run
//!    at the two RMS values of `rms_px`, each interpolated by f² = a + b·RMS² (the
//!    interpolation of [`super::lens_cross_validation`]), and the RMS minimising the summed
//!    squared log misfits to the thesis' 0.219 and 0.350 mm (the criterion of `params.toml`,
//!    one parameter from two figures);
//! 3. the centroid noise re-identified at that lens field: the A6 spin residual run at the two
//!    values of `centroid_noise_px`, interpolated the same way, solved for the thesis' mean
//!    of Table 6.4's A6 column. A draw whose A6 spin cannot reach it (its floor from the pixel
//!    grid and the lenses is above it) is **not identifiable** and its suite is not run;
//! 4. the thesis suite run on the draw with both re-identified values, with the member seeds a
//!    suite trial of the draw's seed gives (the identification runs use the same seeds).
//!
//! A draw with which a procedure of the thesis cannot be done is drawn again, as in
//! [`super::parameter_intervals`]. The broken calibration's knock stays held (fitted on the
//! lab's lens set, docs/fidelity.md); its figure is reported, not conditioned on.
//!
//! Two sets of draws are reported: **identified** (every identifiable draw) and
//! **conditioned** (those whose fitted figures — A6 spin, fixed FRE₃₆, robot FRE — land in
//! their thesis bands after the re-identification: rejection on top of the identification,
//! since one RMS cannot hit two figures whose ratio the drawn ℓ gets wrong). For each
//! predicted figure and set: the thesis value's percentile in the draws, the 5th, 50th and
//! 95th percentiles, each with a seeded bootstrap 5–95 % interval (`bootstrap` resamples of
//! the draws), and the joint probability that all predicted figures lie in their bands at
//! once (with and without the angles FRE, which the thesis' own geometry contradicts).

use super::lens_cross_validation::{
    THESIS_FRE36_MM, THESIS_ROBOT_FRE_MM, eval, quadrature_fit, solve,
};
use super::mockup_verification::MockupVerification;
use super::parameter_intervals::{Drawn, Priors, draw_until, params_table, with_draws};
use super::suite::{members_of, run_members};
use crate::error::{Result, ScenarioError};
use crate::outcome::{Outcome, num};
use crate::printed::thesis_value;
use crate::stats::quantile_sorted;
use crate::study::{Context, Scenario, Study};
use crate::thesis::{FIGURES, ThesisFigure};
use navtwin_core::seeded::{SeededRng, seeded};
use navtwin_lab::seeds::stage_seed;
use rand::RngExt;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// `kind = "conditioned_intervals"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConditionedIntervals {
    /// The thesis suite (e.g. `thesis.toml`), relative to this file.
    pub suite: String,
    /// The priors file (e.g. `priors.toml`), relative to this file.
    pub priors: String,
    /// Draws at full size.
    pub draws: usize,
    /// Draws at CI size.
    pub draws_ci: usize,
    /// The range ℓ is drawn from, uniformly (px).
    pub correlation_px: [f64; 2],
    /// The ranges Mi's position in M is drawn from, uniformly per axis (mm).
    pub mi_position_mm: [[f64; 2]; 3],
    /// The two lens RMS values the interpolation runs (px).
    pub rms_px: [f64; 2],
    /// The two centroid noises the interpolation runs (px).
    pub centroid_noise_px: [f64; 2],
    /// Bootstrap resamples of the draws.
    pub bootstrap: usize,
}

/// The suite members the identification runs, by name, with the figure each gives.
const FIXED: (&str, &str) = ("fixed_mockup", "fixed_fre36_mm");
const ROBOT: (&str, &str) = ("robot_registration", "robot_fre_mm");
const POINTER: (&str, &str) = ("pointer_calibration", "spin_rms_robot_mm");
/// The member whose Mi is moved.
const MOBILE: &str = "mobile_mockup";

/// The figures a conditioned draw must have in their bands (the fitted ones but the broken
/// FRE₃₆, whose knock is held).
const CONDITIONS: [&str; 3] = ["spin_rms_robot_mm", "fixed_fre36_mm", "robot_fre_mm"];
/// The predicted figures, and those of them the joint probability without the angles uses.
const PREDICTED: [&str; 4] = [
    "spin_rms_hand_mm",
    "pivot_rms_mm",
    "mobile_fre36_mm",
    "robot_angles_fre_mm",
];
const PREDICTED_BUT_ANGLES: [&str; 3] = ["spin_rms_hand_mm", "pivot_rms_mm", "mobile_fre36_mm"];

/// What one draw gave.
#[derive(Debug, Clone, PartialEq)]
struct Draw {
    priors: Vec<Drawn>,
    rejected: usize,
    correlation_px: f64,
    mi_mm: [f64; 3],
    rms_px: f64,
    fre36_interpolated: f64,
    robot_interpolated: f64,
    centroid_noise_px: f64,
    /// The thesis figures of the suite (NaN where missing); empty when not identifiable.
    figures: Vec<f64>,
}

impl Draw {
    fn identified(&self) -> bool {
        !self.figures.is_empty()
    }
    fn figure(&self, key: &str) -> f64 {
        FIGURES
            .iter()
            .position(|f| f.key == key)
            .and_then(|i| self.figures.get(i).copied())
            .unwrap_or(f64::NAN)
    }
    fn in_band(&self, key: &str) -> bool {
        let v = self.figure(key);
        figure(key).is_some_and(|f| v >= f.band[0] && v <= f.band[1])
    }
    fn kept(&self) -> bool {
        self.identified() && CONDITIONS.iter().all(|k| self.in_band(k))
    }
}

fn figure(key: &str) -> Option<ThesisFigure> {
    FIGURES.iter().find(|f| f.key == key).cloned()
}

fn uniform(rng: &mut SeededRng, range: [f64; 2]) -> f64 {
    let u: f64 = rng.random();
    range[0] + (range[1] - range[0]) * u
}

fn member<'a>(members: &'a [Scenario], name: &str) -> Result<&'a Scenario> {
    members.iter().find(|m| m.file.name == name).ok_or_else(|| {
        ScenarioError::invalid(
            "conditioned_intervals.suite",
            format!("the suite has no member `{name}`"),
        )
    })
}

/// The member `name` of `members` changed by `set` (its parameters checked).
fn variant(
    members: &[Scenario],
    name: &str,
    set: &(dyn Fn(&mut Scenario) + Sync),
) -> Result<Scenario> {
    let mut s = member(members, name)?.clone();
    set(&mut s);
    s.params.validate()?;
    Ok(s)
}

/// `metric` of `member` run alone with the seed a suite trial of `ctx` gives it.
fn run_one(ctx: &Context, member: &Scenario, metric: &str) -> Result<f64> {
    run_members(ctx, std::slice::from_ref(member))?
        .get(metric)
        .ok_or_else(|| {
            ScenarioError::invalid(
                "conditioned_intervals",
                format!("{} gives no metric `{metric}`", member.file.name),
            )
        })
}

/// The RMS in [lo, hi] minimising the summed squared log misfits of both interpolations to
/// the thesis (a scan of 2000 steps, as [`super::lens_cross_validation`]'s joint fit).
fn joint_rms(fit_fre36: (f64, f64), fit_robot: (f64, f64), lo: f64, hi: f64) -> f64 {
    let cost = |r: f64| {
        (eval(fit_fre36, r) / THESIS_FRE36_MM).ln().powi(2)
            + (eval(fit_robot, r) / THESIS_ROBOT_FRE_MM).ln().powi(2)
    };
    (0..=2000)
        .map(|i| lo + (hi - lo) * f64::from(i) / 2000.0)
        .min_by(|a, b| cost(*a).total_cmp(&cost(*b)))
        .unwrap_or(f64::NAN)
}

/// The fraction of `values` below `x` (ties count half): `x`'s percentile among them.
fn percentile_of(values: &[f64], x: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    let below = values.iter().filter(|v| **v < x).count() as f64;
    let ties = values.iter().filter(|v| **v == x).count() as f64;
    (below + 0.5 * ties) / values.len() as f64
}

/// A statistic of a set of draws with its bootstrap 5–95 % interval.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Estimate {
    value: f64,
    lo: f64,
    hi: f64,
}

/// `stat` of `values` and its 5–95 % interval over `resamples` bootstrap resamples drawn from
/// `rng` (NaN throughout for no values).
fn bootstrap(
    values: &[f64],
    stat: &dyn Fn(&[f64]) -> f64,
    resamples: usize,
    rng: &mut SeededRng,
) -> Estimate {
    if values.is_empty() {
        return Estimate {
            value: f64::NAN,
            lo: f64::NAN,
            hi: f64::NAN,
        };
    }
    let mut stats: Vec<f64> = (0..resamples)
        .map(|_| {
            let sample: Vec<f64> = (0..values.len())
                .map(|_| values[rng.random_range(0..values.len())])
                .collect();
            stat(&sample)
        })
        .filter(|s| s.is_finite())
        .collect();
    stats.sort_by(f64::total_cmp);
    Estimate {
        value: stat(values),
        lo: quantile_sorted(&stats, 0.05),
        hi: quantile_sorted(&stats, 0.95),
    }
}

fn quantile(q: f64) -> impl Fn(&[f64]) -> f64 {
    move |v: &[f64]| {
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        quantile_sorted(&s, q)
    }
}

fn mean_of(v: &[f64]) -> f64 {
    crate::stats::mean(v)
}

impl ConditionedIntervals {
    /// One draw (module docs, steps 1–4).
    fn draw(
        &self,
        ctx: &Context,
        members: &[Scenario],
        priors: &Priors,
        base: &toml::Table,
        index: usize,
    ) -> Result<Draw> {
        let seed = stage_seed(ctx.seed, &format!("draw {index}"));
        let dctx = Context { seed, ..*ctx };
        let mut rng = seeded(stage_seed(seed, "priors"));
        let (draws, draw, rejected) = draw_until(
            priors,
            base,
            &mut rng,
            "conditioned_intervals",
            |draws, rng| {
                let correlation_px = uniform(rng, self.correlation_px);
                let mi_mm = self.mi_position_mm.map(|r| uniform(rng, r));
                let mut drawn = members
                    .iter()
                    .map(|m| {
                        let mut s = with_draws(m, draws)?;
                        s.params.lenses.residual.correlation_px = correlation_px;
                        if s.file.name == MOBILE
                            && let Some(v) = s.file.study.downcast_mut::<MockupVerification>()
                        {
                            v.mi_position_mm = Some(mi_mm);
                        }
                        Ok(s)
                    })
                    .collect::<Result<Vec<_>>>()?;
                // The lens RMS at this ℓ, from both figures.
                let lens_jobs = [
                    (FIXED, self.rms_px[0]),
                    (FIXED, self.rms_px[1]),
                    (ROBOT, self.rms_px[0]),
                    (ROBOT, self.rms_px[1]),
                ];
                let lens = lens_jobs
                    .par_iter()
                    .map(|((name, metric), r)| {
                        let s = variant(&drawn, name, &|s| s.params.lenses.residual.rms_px = *r)?;
                        run_one(&dctx, &s, metric)
                    })
                    .collect::<Result<Vec<f64>>>()?;
                let fit_fre36 =
                    quadrature_fit(&[(self.rms_px[0], lens[0]), (self.rms_px[1], lens[1])]);
                let fit_robot =
                    quadrature_fit(&[(self.rms_px[0], lens[2]), (self.rms_px[1], lens[3])]);
                let rms_px = joint_rms(
                    fit_fre36,
                    fit_robot,
                    0.5 * self.rms_px[0],
                    2.0 * self.rms_px[1],
                );
                for s in &mut drawn {
                    s.params.lenses.residual.rms_px = rms_px;
                }
                // The centroid noise at this lens field, from the A6 spin.
                let spins = self
                    .centroid_noise_px
                    .par_iter()
                    .map(|sigma| {
                        let s = variant(&drawn, POINTER.0, &|s| {
                            s.params.tracker.sensor.centroid_noise_px = *sigma;
                        })?;
                        run_one(&dctx, &s, POINTER.1)
                    })
                    .collect::<Result<Vec<f64>>>()?;
                let fit_spin = quadrature_fit(&[
                    (self.centroid_noise_px[0], spins[0]),
                    (self.centroid_noise_px[1], spins[1]),
                ]);
                let target = thesis_value(POINTER.1).unwrap_or(f64::NAN);
                let centroid_noise_px = solve(fit_spin, target);
                let figures = if centroid_noise_px.is_finite() {
                    for s in &mut drawn {
                        s.params.tracker.sensor.centroid_noise_px = centroid_noise_px;
                        s.params.validate()?;
                    }
                    let out = run_members(&dctx, &drawn)?;
                    FIGURES
                        .iter()
                        .map(|f| out.get(f.key).unwrap_or(f64::NAN))
                        .collect()
                } else {
                    Vec::new()
                };
                Ok(Draw {
                    priors: Vec::new(),
                    rejected: 0,
                    correlation_px,
                    mi_mm,
                    rms_px,
                    fre36_interpolated: eval(fit_fre36, rms_px),
                    robot_interpolated: eval(fit_robot, rms_px),
                    centroid_noise_px,
                    figures,
                })
            },
        )?;
        Ok(Draw {
            priors: draws,
            rejected: rejected.len(),
            ..draw
        })
    }

    /// The draws' table, the intervals and the joint probabilities.
    fn report(&self, ctx: &Context, draws: &[Draw], out: &mut Outcome) {
        let lever = |d: &Draw| {
            d.priors
                .iter()
                .find(|p| p.key == "pointer.tip_distance_mm")
                .map_or(f64::NAN, |p| p.metric)
        };
        let mut header: Vec<String> = [
            "draw",
            "redrawn",
            "correlation_px",
            "mi_x_mm",
            "mi_y_mm",
            "mi_z_mm",
            "lever_mm",
            "rms_px",
            "fre36_interpolated_mm",
            "robot_fre_interpolated_mm",
            "centroid_noise_px",
            "identified",
            "kept",
        ]
        .map(str::to_owned)
        .to_vec();
        header.extend(FIGURES.iter().map(|f| f.key.to_owned()));
        let rows = draws
            .iter()
            .enumerate()
            .map(|(i, d)| {
                let mut row = vec![i.to_string(), d.rejected.to_string()];
                row.extend(
                    [
                        d.correlation_px,
                        d.mi_mm[0],
                        d.mi_mm[1],
                        d.mi_mm[2],
                        lever(d),
                        d.rms_px,
                        d.fre36_interpolated,
                        d.robot_interpolated,
                        d.centroid_noise_px,
                    ]
                    .map(num),
                );
                row.push(u8::from(d.identified()).to_string());
                row.push(u8::from(d.kept()).to_string());
                row.extend(FIGURES.iter().map(|f| num(d.figure(f.key))));
                row
            })
            .collect();
        let h: Vec<&str> = header.iter().map(String::as_str).collect();
        out.table("conditioned_draws", &h, rows);

        let identified: Vec<&Draw> = draws.iter().filter(|d| d.identified()).collect();
        let kept: Vec<&Draw> = draws.iter().filter(|d| d.kept()).collect();
        out.metric("conditioned.draws", draws.len() as f64);
        out.metric("conditioned.identified", identified.len() as f64);
        out.metric("conditioned.kept", kept.len() as f64);
        let mut rng = seeded(stage_seed(ctx.seed, "bootstrap"));
        let b = self.bootstrap;
        let mut rows = Vec::new();
        let mut joint_rows = Vec::new();
        for (set, ds) in [("identified", &identified), ("conditioned", &kept)] {
            let keys = CONDITIONS.iter().chain(&PREDICTED);
            for key in keys {
                let Some(f) = figure(key) else { continue };
                let values: Vec<f64> = ds
                    .iter()
                    .map(|d| d.figure(key))
                    .filter(|v| v.is_finite())
                    .collect();
                let thesis = thesis_value(key).unwrap_or(f64::NAN);
                let est = [
                    bootstrap(&values, &|v| percentile_of(v, thesis), b, &mut rng),
                    bootstrap(&values, &quantile(0.05), b, &mut rng),
                    bootstrap(&values, &quantile(0.5), b, &mut rng),
                    bootstrap(&values, &quantile(0.95), b, &mut rng),
                ];
                let in_band = values
                    .iter()
                    .filter(|v| **v >= f.band[0] && **v <= f.band[1])
                    .count();
                if set == "conditioned" && PREDICTED.contains(key) {
                    out.metric(format!("conditioned.{key}.thesis_percentile"), est[0].value);
                    out.metric(format!("conditioned.{key}.p50"), est[2].value);
                }
                let mut row = vec![
                    set.to_owned(),
                    (*key).to_owned(),
                    f.basis.kind().to_owned(),
                    num(f.band[0]),
                    num(f.band[1]),
                    num(thesis),
                    values.len().to_string(),
                    in_band.to_string(),
                ];
                for e in est {
                    row.extend([num(e.value), num(e.lo), num(e.hi)]);
                }
                rows.push(row);
            }
            for (name, keys) in [
                ("spin_hand+pivot+mobile", &PREDICTED_BUT_ANGLES[..]),
                ("all four predicted", &PREDICTED[..]),
            ] {
                let hits: Vec<f64> = ds
                    .iter()
                    .map(|d| f64::from(u8::from(keys.iter().all(|k| d.in_band(k)))))
                    .collect();
                let e = bootstrap(&hits, &mean_of, b, &mut rng);
                if set == "conditioned" {
                    out.metric(format!("conditioned.joint.{}", keys.len()), e.value);
                }
                joint_rows.push(vec![
                    set.to_owned(),
                    name.to_owned(),
                    hits.len().to_string(),
                    hits.iter().filter(|h| **h > 0.5).count().to_string(),
                    num(e.value),
                    num(e.lo),
                    num(e.hi),
                ]);
            }
        }
        out.table(
            "conditioned_intervals",
            &[
                "set",
                "figure",
                "basis",
                "band_lo",
                "band_hi",
                "thesis",
                "n",
                "in_band",
                "thesis_percentile",
                "thesis_percentile_lo",
                "thesis_percentile_hi",
                "p5",
                "p5_lo",
                "p5_hi",
                "p50",
                "p50_lo",
                "p50_hi",
                "p95",
                "p95_lo",
                "p95_hi",
            ],
            rows,
        );
        out.table(
            "conditioned_joint",
            &[
                "set",
                "figures",
                "n",
                "all_in_band",
                "probability",
                "probability_lo",
                "probability_hi",
            ],
            joint_rows,
        );
        out.notes.push(format!(
            "conditioned_intervals: {} draws, {} identifiable (the A6 spin reaches the thesis' \
             mean), {} kept (A6 spin, FRE36 and robot FRE in their bands after the lens RMS and \
             the centroid noise were re-identified per draw; ℓ drawn in {:?} px, Mi in {:?} mm); \
             bootstrap intervals 5-95 % over {} resamples.",
            draws.len(),
            identified.len(),
            kept.len(),
            self.correlation_px,
            self.mi_position_mm,
            self.bootstrap
        ));
    }
}

impl Study for ConditionedIntervals {
    /// Files named, ranges ordered and finite, two distinct positive interpolation points.
    fn validate(&self) -> Result<()> {
        if self.suite.trim().is_empty() || self.priors.trim().is_empty() {
            return Err(ScenarioError::invalid(
                "conditioned_intervals",
                "needs `suite` and `priors` files",
            ));
        }
        let ordered = |r: &[f64; 2]| r.iter().all(|v| v.is_finite()) && r[0] <= r[1];
        if !ordered(&self.correlation_px)
            || self.correlation_px[0] <= 0.0
            || !self.mi_position_mm.iter().all(ordered)
        {
            return Err(ScenarioError::invalid(
                "conditioned_intervals",
                "correlation_px and mi_position_mm: finite [lo, hi] with lo ≤ hi (ℓ > 0)",
            ));
        }
        let two = |r: &[f64; 2]| ordered(r) && r[0] > 0.0 && r[0] < r[1];
        if !two(&self.rms_px) || !two(&self.centroid_noise_px) {
            return Err(ScenarioError::invalid(
                "conditioned_intervals",
                "rms_px and centroid_noise_px: two positive values, the first smaller",
            ));
        }
        if self.draws == 0 || self.draws_ci == 0 || self.bootstrap == 0 {
            return Err(ScenarioError::invalid(
                "conditioned_intervals",
                "draws, draws_ci and bootstrap must be positive",
            ));
        }
        Ok(())
    }

    /// One trial: every draw, then the predictive distributions (module docs).
    fn run(&self, ctx: &Context) -> Result<Outcome> {
        let members = members_of(ctx, &self.suite, "conditioned_intervals.suite")?;
        for name in [FIXED.0, ROBOT.0, POINTER.0, MOBILE] {
            member(&members, name)?;
        }
        let first = members
            .first()
            .ok_or_else(|| ScenarioError::invalid("conditioned_intervals.suite", "no members"))?;
        let priors = Priors::load(&ctx.scenario.dir().join(&self.priors))?;
        let base = params_table(&first.params)?;
        let n = ctx.size.pick(self.draws, self.draws_ci);
        let draws = (0..n)
            .into_par_iter()
            .map(|i| self.draw(ctx, &members, &priors, &base, i))
            .collect::<Result<Vec<Draw>>>()?;
        let mut out = Outcome::default();
        self.report(ctx, &draws, &mut out);
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_thesis_percentile_counts_ties_half() {
        let v = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(percentile_of(&v, 0.5), 0.0);
        assert_eq!(percentile_of(&v, 2.5), 0.5);
        assert_eq!(percentile_of(&v, 3.0), 0.625);
        assert_eq!(percentile_of(&v, 9.0), 1.0);
        assert!(percentile_of(&[], 1.0).is_nan());
    }

    #[test]
    fn the_bootstrap_interval_brackets_the_estimate_and_narrows_with_more_draws() {
        let mut rng = seeded(7);
        let few: Vec<f64> = (0..20).map(|i| f64::from(i) / 20.0).collect();
        let many: Vec<f64> = (0..400).map(|i| f64::from(i) / 400.0).collect();
        let median = quantile(0.5);
        let a = bootstrap(&few, &median, 500, &mut rng);
        let b = bootstrap(&many, &median, 500, &mut rng);
        for e in [a, b] {
            assert!(e.lo <= e.value && e.value <= e.hi, "{e:?}");
        }
        // The median of a uniform sample: its standard error shrinks as 1/√n.
        assert!(b.hi - b.lo < 0.5 * (a.hi - a.lo), "{a:?} {b:?}");
        let none = bootstrap(&[], &median, 10, &mut rng);
        assert!(none.value.is_nan() && none.lo.is_nan());
    }

    #[test]
    fn the_joint_rms_is_the_thesis_pair_when_both_interpolations_pass_through_it() {
        // f = 0.75·rms for FRE36 and 1.2·rms for the robot FRE give 0.219 and 0.350 mm
        // within 0.1 % at rms = 0.292 px.
        let (fre36, robot) = ((0.0, 0.75f64.powi(2)), (0.0, 1.2f64.powi(2)));
        let r = joint_rms(fre36, robot, 0.1, 0.8);
        let expected = ((THESIS_FRE36_MM / 0.75).ln() + (THESIS_ROBOT_FRE_MM / 1.2).ln()) / 2.0;
        assert!((r - expected.exp()).abs() < 1e-3, "{r}");
    }
}
