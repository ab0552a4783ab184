//! Pointer calibration (thesis §6.3, Tables 6.4–6.5): spin by hand and robot-assisted on
//! A6 (the fixture puts the shaft on the A6 axis), pivot by hand, ten trials each; the
//! pointer body is defined in the tracker first, as Motive does.
//!
//! Residuals are computed as the lab's software did, SlicerIGT of 2016–2022 (before commit
//! caae757; the thesis' data are of 2020), ported in core's `slicerigt_2021`: the spin
//! figure is its `SpinRMSE` √(λ₀/N) (a rotation residual, not a length, whatever unit Table
//! 6.4 prints), the pivot figure its `PivotRMSE`, the RMS over the 3N components of
//! `A·x − b` (Table 6.5). The lab's own calibrations (core's `calibrate_spin` and
//! `calibrate_pivot`, whose refusals end a trial as before) run on the same poses; the
//! pivot's mean and RMS tip-to-pivot distances are kept as metrics of their own.

use crate::error::{Result, ScenarioError};
use crate::outcome::{Outcome, nums};
use crate::plots::{Plot, Series, Style, thesis_series};
use crate::stats::mean;
use crate::study::{Context, Study};
use nalgebra::{Point3, Rotation3, Vector3};
use navtwin_core::slicerigt_2021;
use navtwin_core::{
    CartesianTarget, MotionCommand, PivotCalibration, Pose, SpinSettings, calibrate_spin,
};
use navtwin_lab::bench::{LiveDevices, Optics};
use navtwin_lab::calibrated_tracker::CalibratedTracker;
use navtwin_lab::measure::{POINTER_BODY, poses_of, record, tool_scene};
use navtwin_lab::operator::{Act, Step};
use navtwin_lab::params::HandParams;
use navtwin_lab::placement::pointer_station as station;
use navtwin_lab::procedures::pointer::{
    CalibratedPointer, calibrate_pointer as calibrate_pointer_on, define_pointer, fit_pivot,
    pointer_step, record_pivot_by_hand, true_tip_in_body,
};
use navtwin_lab::robot_cell::RobotCell;
use navtwin_lab::scenes::{Motion, Tremor};
use navtwin_model::tools::{Pointer, SpinFixture};
use navtwin_sim::rigid_body::RigidBodyDef;
use serde::{Deserialize, Serialize};

/// Set-points of the live A6 spin.
pub const A6_STATIONS: usize = 8;

/// Widest A6 turn of the live spin (rad): 300°, turned towards A6's zero so that it stays
/// inside A6's ±350° from any start.
const A6_MAX_SPAN_RAD: f64 = 300.0 * std::f64::consts::PI / 180.0;

/// `kind = "pointer_calibration"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointerCalibration {
    /// Trials of each procedure (the thesis: 10).
    pub trials: usize,
    /// Trials at CI size.
    pub trials_ci: usize,
    /// Tracker frames a pivot recording lasts.
    pub pivot_frames: usize,
    /// Tracker frames a spin recording lasts.
    pub spin_frames: usize,
    /// Frames per recording at CI size.
    pub frames_ci: usize,
    /// Seconds per cone turn when pivoting.
    pub pivot_period_s: f64,
    /// Seconds per turn when spinning.
    pub spin_period_s: f64,
}

/// Calibrates the pointer for a study ([`calibrate_pointer_on`] at the run's size: 500
/// pivot frames, 100 at CI size). With `pointer.perfect_calibration` (simulated lab only)
/// the true tip replaces the pivot's.
pub fn calibrate_pointer(
    ctx: &Context,
    optics: Optics,
    pointer: &Pointer,
) -> Result<CalibratedPointer> {
    let frames = ctx.size.pick(500, 100);
    let mut cal =
        calibrate_pointer_on(optics, &ctx.scenario.params.hand, pointer, frames, ctx.seed)?;
    match (ctx.scenario.params.pointer.perfect_calibration, optics) {
        (false, _) => {}
        (true, Optics::Sim(lab)) => cal.tip_in_marker = true_tip_in_body(lab, pointer, &cal.body)?,
        (true, Optics::Live(_)) => {
            return Err(ScenarioError::invalid(
                "pointer.perfect_calibration",
                "needs the simulated lab's ground truth",
            ));
        }
    }
    Ok(cal)
}

impl PointerCalibration {
    fn spin_by_hand(
        &self,
        ctx: &Context,
        optics: Optics,
        pointer: &Pointer,
        body: &RigidBodyDef,
        frames: usize,
        label: &str,
    ) -> Result<f64> {
        let hand = &ctx.scenario.params.hand;
        let mut step = pointer_step(
            pointer,
            Motion::HandSpin {
                w_t_u: station(),
                period_s: self.spin_period_s,
                wobble_rad: hand.spin_wobble_rad,
                tremor: Tremor::of_hand(hand, ctx.seed, &format!("{label}/tremor")),
            },
            format!(
                "Spin: seat the pointer's tip in the divot and start turning it about its \
                 shaft (one turn every {} s) for {frames} frames",
                self.spin_period_s
            ),
        );
        step.hold(hand, ctx.seed, label)?;
        let rec = optics.record(&step, std::slice::from_ref(body), frames, ctx.seed, label)?;
        spin_rmse(&poses_of(&rec, POINTER_BODY))
    }

    /// The A6 fixture, the flange pose that puts the pointer's marker at the W origin with
    /// the flange z along +x of W (= R), and `F_T_I`.
    fn a6_fixture(pointer: &Pointer, cell: &RobotCell) -> (Pose, Pose) {
        let fixture = SpinFixture {
            pointer: pointer.clone(),
            ..SpinFixture::default()
        };
        let rot = Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2);
        let f_t_i = fixture.f_t_i();
        let r_t_w = cell.w_t_r.inverse();
        let r_t_f = Pose::from_parts(rot, Vector3::zeros());
        let i_in_r = r_t_f.transform_point(&Point3::from(f_t_i.translation()));
        let r_t_f =
            Pose::from_translation(r_t_w.transform_point(&Point3::origin()) - i_in_r) * r_t_f;
        (r_t_f, f_t_i)
    }

    /// Spin on A6: the fixture holds the shaft on the A6 axis, the flange pointing at the
    /// cameras (+x in W) with the pointer at the W origin; A6 turns, the rest stands still.
    /// Simulated, A6 turns steadily while the tracker records; live, A6 stops at
    /// [`A6_STATIONS`] set-points over the same angle and the tracker is sampled at each.
    fn spin_by_robot(
        &self,
        ctx: &Context,
        optics: Optics,
        pointer: &Pointer,
        body: &RigidBodyDef,
        frames: usize,
        label: &str,
    ) -> Result<f64> {
        let cell = RobotCell::lab()?;
        let (r_t_f, f_t_i) = Self::a6_fixture(pointer, &cell);
        let turn_rad = std::f64::consts::TAU * frames as f64
            / ctx.scenario.params.tracker.frame_rate_hz
            / self.spin_period_s;
        let poses = match optics {
            Optics::Sim(lab) => {
                let fixture = (&cell, r_t_f, f_t_i);
                self.spin_on_sim_a6(ctx, lab, pointer, body, fixture, frames, label)?
            }
            Optics::Live(live) => {
                optics.perform(&Step {
                    instruction: "Mount the pointer in the A6 spin fixture".into(),
                    act: Act::OnFlange {
                        spheres_f: pointer.marker.spheres_in(&f_t_i).collect(),
                        radius_mm: pointer.marker.sphere_radius_mm,
                    },
                })?;
                let q0 = live
                    .move_robot(&MotionCommand::Ptp(CartesianTarget {
                        r_t_f,
                        status: None,
                        turn: None,
                    }))?
                    .joints;
                let per_station = frames.div_ceil(A6_STATIONS);
                let span = turn_rad.min(A6_MAX_SPAN_RAD) * if q0[5] > 0.0 { -1.0 } else { 1.0 };
                let mut poses = Vec::with_capacity(per_station * A6_STATIONS);
                for k in 0..A6_STATIONS {
                    let mut q = q0;
                    q[5] += span * k as f64 / (A6_STATIONS - 1) as f64;
                    live.move_robot(&MotionCommand::PtpJoints(q))?;
                    let rec = live.record(per_station)?;
                    navtwin_lab::observe::notify(|o| o.tracker_frames(&rec));
                    poses.extend(poses_of(&rec, POINTER_BODY));
                }
                poses
            }
        };
        spin_rmse(&poses)
    }

    /// The simulated A6 spin: the flange's path from the kinematics with the robot's
    /// repeatability noise, the pointer recorded on it.
    #[allow(clippy::too_many_arguments)]
    fn spin_on_sim_a6(
        &self,
        ctx: &Context,
        lab: &CalibratedTracker,
        pointer: &Pointer,
        body: &RigidBodyDef,
        (cell, r_t_f, f_t_i): (&RobotCell, Pose, Pose),
        frames: usize,
        label: &str,
    ) -> Result<Vec<Pose>> {
        let mut rng = navtwin_lab::seeds::stage_rng(ctx.seed, &format!("{label}/robot"));
        let (q0, _) = cell.reach(&r_t_f, &cell.home, 0.0, &mut rng)?;
        let rate = ctx.scenario.params.tracker.frame_rate_hz;
        let poses = (0..frames)
            .map(|k| {
                let t = k as f64 / rate;
                let mut q = q0;
                q[5] += std::f64::consts::TAU * t / self.spin_period_s;
                let noise = Vector3::from_fn(|_, _| {
                    use rand_distr::{Distribution, StandardNormal};
                    let z: f64 = StandardNormal.sample(&mut rng);
                    z * ctx.scenario.params.robot.repeatability_mm
                });
                let w_t_f = cell.w_t_r * Pose::from_translation(noise) * cell.fk(&q);
                (t, w_t_f * f_t_i)
            })
            .collect();
        let scene = tool_scene(
            &pointer.marker,
            Pose::identity(),
            Motion::Keyframes { poses },
        );
        let rec = record(
            lab,
            scene,
            std::slice::from_ref(body),
            frames,
            ctx.seed,
            label,
        )?;
        Ok(poses_of(&rec, POINTER_BODY))
    }

    /// One trial on `optics`: `trials` spins by hand, spins on A6 and pivots by hand. The
    /// tip length error (against the pointer's true length) is the simulated lab's only.
    pub fn run_on(&self, ctx: &Context, optics: Optics) -> Result<Outcome> {
        let pointer = ctx.scenario.params.pointer_tool();
        let body = define_pointer(optics, &pointer, ctx.seed)?;
        let n = ctx.size.pick(self.trials, self.trials_ci);
        let (pf, sf) = ctx.size.pick(
            (self.pivot_frames, self.spin_frames),
            (self.frames_ci, self.frames_ci),
        );
        let mut rows = Vec::with_capacity(n);
        for t in 0..n {
            let hand =
                self.spin_by_hand(ctx, optics, &pointer, &body, sf, &format!("spin/hand/{t}"))?;
            let robot =
                self.spin_by_robot(ctx, optics, &pointer, &body, sf, &format!("spin/robot/{t}"))?;
            let (pivot, slicer) = pivot_trial(
                optics,
                &ctx.scenario.params.hand,
                &pointer,
                &body,
                pf,
                self.pivot_period_s,
                ctx.seed,
                &format!("pivot/{t}"),
            )?;
            let mut row = vec![
                t as f64 + 1.0,
                hand,
                robot,
                slicer.rmse_mm,
                pivot.mean_distance,
                pivot.rms_distance,
            ];
            if !optics.is_live() {
                row.push((pivot.tip_in_marker.norm() - pointer.tip_distance_mm).abs());
            }
            rows.push(row);
        }
        let col = |c: usize| rows.iter().map(|r| r[c]).collect::<Vec<f64>>();
        let mut out = Outcome::default();
        out.metric("spin_rms_hand_mm", mean(&col(1)));
        out.metric("spin_rms_robot_mm", mean(&col(2)));
        out.metric("pivot_rms_mm", mean(&col(3)));
        out.metric("pivot_mean_distance_mm", mean(&col(4)));
        out.metric("pivot_rms_distance_mm", mean(&col(5)));
        let header = [
            "trial",
            "spin_hand_residual",
            "spin_robot_residual",
            "pivot_slicerigt_rmse_mm",
            "pivot_mean_distance_mm",
            "pivot_rms_distance_mm",
            "tip_length_error_mm",
        ];
        let sim_only = !optics.is_live();
        if sim_only {
            out.metric("pivot_tip_length_error_mm", mean(&col(6)));
        }
        out.table(
            "pointer_calibration",
            &header[..if sim_only { 7 } else { 6 }],
            rows.iter().map(|r| nums(r)).collect(),
        );
        let series = |c: usize, label: &str| Series {
            label: label.into(),
            points: rows.iter().map(|r| (r[0], r[c])).collect(),
            style: Style::Points,
        };
        // The thesis' ten trials beside the twin's, whichever has more.
        let x1 = rows.len().max(10) as f64;
        out.plots.push(Plot::Lines {
            name: "spin_residuals".into(),
            title: "Spin calibration residual per trial (SlicerIGT 2016-2022 SpinRMSE, a rotation residual)".into(),
            x_label: "trial".into(),
            y_label: "residual".into(),
            series: [
                vec![series(1, "twin, by hand"), series(2, "twin, on A6")],
                thesis_series("spin_rms_hand_mm", "thesis, by hand (Table 6.4)", 1.0, x1),
                thesis_series("spin_rms_robot_mm", "thesis, on A6 (Table 6.4)", 1.0, x1),
            ]
            .concat(),
            marks: vec![],
        });
        out.plots.push(Plot::Lines {
            name: "pivot_residuals".into(),
            title: "Pivot calibration by hand per trial: SlicerIGT 2016-2022 PivotRMSE, mean and RMS tip-to-pivot distance".into(),
            x_label: "trial".into(),
            y_label: "mm".into(),
            series: [
                vec![
                    series(3, "twin, SlicerIGT PivotRMSE (Table 6.5's statistic)"),
                    series(4, "twin, mean distance"),
                    series(5, "twin, RMS distance"),
                ],
                thesis_series("pivot_rms_mm", "thesis, PivotRMSE (Table 6.5)", 1.0, x1),
            ]
            .concat(),
            marks: vec![],
        });
        let tip = if sim_only {
            format!(", tip length off by {:.4} mm on average", mean(&col(6)))
        } else {
            String::new()
        };
        out.notes.push(format!(
            "pointer_calibration: {n} trials; SlicerIGT 2016-2022 (before caae757) SpinRMSE by hand {:.5}, \
             on A6 {:.5} (rotation residuals); its PivotRMSE {:.4} mm (rms over the 3N components of A·x − b); \
             pivot mean distance {:.4} mm, RMS distance {:.4} mm{tip}.",
            mean(&col(1)), mean(&col(2)), mean(&col(3)), mean(&col(4)), mean(&col(5))
        ));
        Ok(out)
    }
}

impl Study for PointerCalibration {
    /// Checks counts and periods.
    fn validate(&self) -> Result<()> {
        let counts = [
            self.trials,
            self.trials_ci,
            self.pivot_frames,
            self.spin_frames,
            self.frames_ci,
        ];
        if counts.contains(&0) || !(self.pivot_period_s > 0.0 && self.spin_period_s > 0.0) {
            return Err(ScenarioError::invalid(
                "pointer_calibration",
                "counts and periods must be > 0",
            ));
        }
        Ok(())
    }

    /// One trial on the simulated lab.
    fn run(&self, ctx: &Context) -> Result<Outcome> {
        self.run_on(ctx, Optics::Sim(&ctx.lab()?))
    }

    fn runs_live(&self) -> bool {
        true
    }

    /// One trial on the live tracker (and robot).
    fn run_live(&self, ctx: &Context, live: &LiveDevices) -> Result<Outcome> {
        self.run_on(ctx, Optics::Live(live))
    }
}

/// One spin's figure: the lab's calibration (`calibrate_spin`, whose refusal ends the trial
/// as before) and, on the same poses, SlicerIGT's `SpinRMSE` (core's `slicerigt_2021`), the
/// statistic of the thesis' Table 6.4.
fn spin_rmse(poses: &[Pose]) -> Result<f64> {
    calibrate_spin(poses, &SpinSettings::default())?;
    Ok(slicerigt_2021::spin_calibration(poses)?.rmse)
}

/// One pivot calibration by hand, recorded by navtwin-lab's `record_pivot_by_hand` (the
/// poses its `pivot_by_hand` fits), fitted by the lab's `fit_pivot` (its refusal ends the
/// trial as before) and by SlicerIGT's pivot calibration (core's `slicerigt_2021`),
/// whose `PivotRMSE` is the statistic of the thesis' Table 6.5.
#[allow(clippy::too_many_arguments)]
fn pivot_trial(
    optics: Optics,
    hand: &HandParams,
    pointer: &Pointer,
    body: &RigidBodyDef,
    frames: usize,
    period_s: f64,
    seed: u64,
    label: &str,
) -> Result<(PivotCalibration, slicerigt_2021::SlicerIgtPivot)> {
    let poses = record_pivot_by_hand(optics, hand, pointer, body, frames, period_s, seed, label)?;
    // Refused as `pivot_by_hand` refuses: the lab's error, so a redrawn draw's reason reads
    // the same.
    let cal = fit_pivot(&poses)?;
    Ok((cal, slicerigt_2021::pivot_calibration(&poses)?))
}
