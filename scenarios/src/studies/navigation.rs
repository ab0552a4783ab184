//! Navigation to the mock-up's corner fiducials (thesis §8): the calibration chain of the
//! thesis — K_T_R from the robot registration with the effective apparatus length (§7.1),
//! Mi_T_M from registering the 36 fiducials measured in Mi (§6.5, mobile), the pointer's
//! calibration (§6.3) — turns a target set in M into a flange command (core's
//! `NavigationChain`); the robot drives there (a PTP through core's `Robot` trait: the
//! sim's controller on the as-built KR6, with its repeatability) and the tip of the
//! navigation end-effector is compared with the fiducial where it really is.
//!
//! With `[study.verification] broken = true` a camera is knocked (`[broken_calibration]`)
//! after the wanding, the pointer calibration and the robot registration: K_T_R stays the
//! intact tracker's, while Mi_T_M and the mock-up's pose are measured through the knocked
//! one — a camera bumped between calibrating and navigating, as the fault test's knock rule
//! (docs/fidelity.md) needs.

use super::apparatus_length::ApparatusLength;
use super::mockup_verification::{MockupVerification, Mount};
use crate::error::{Result, ScenarioError};
use crate::outcome::{Outcome, nums};
use crate::study::{Context, Study};
use nalgebra::{Point3, Rotation3, Vector3};
use navtwin_core::navigation::NavigationChain;
use navtwin_core::{Pose, register};
use navtwin_lab::LabError;
use navtwin_lab::bench::SimArm;
use navtwin_lab::measure::{MOCKUP_BODY, poses_of, record, tool_scene};
use navtwin_lab::placement::w_t_m;
use navtwin_lab::scenes::Motion;
use navtwin_lab::seeds::stage_seed;
use serde::{Deserialize, Serialize};

/// `kind = "navigation"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Navigation {
    /// Target fiducials by (x rank, y rank), 1-based as in Table 6.1.
    pub targets: Vec<[usize; 2]>,
    /// Flange face to the end-effector's point (mm), from its design.
    pub tool_length_mm: f64,
    /// How Mi_T_M is measured (must be the mobile mount).
    pub verification: MockupVerification,
    /// How K_T_R is found.
    pub registration: ApparatusLength,
}

impl Study for Navigation {
    /// Checks targets, tool and the two sub-procedures.
    fn validate(&self) -> Result<()> {
        if self.targets.is_empty()
            || self
                .targets
                .iter()
                .flatten()
                .any(|&r| !(1..=6).contains(&r))
        {
            return Err(ScenarioError::invalid(
                "navigation.targets",
                "ranks must be in 1..=6",
            ));
        }
        if !navtwin_core::finite::is_positive(self.tool_length_mm) {
            return Err(ScenarioError::invalid(
                "navigation.tool_length_mm",
                "must be > 0",
            ));
        }
        if self.verification.mount != Mount::Mobile {
            return Err(ScenarioError::invalid(
                "navigation.verification.mount",
                "must be mobile",
            ));
        }
        self.verification.validate()?;
        self.registration.validate()
    }

    /// One trial: calibrate the chain, then drive to every target.
    fn run(&self, ctx: &Context) -> Result<Outcome> {
        let p = &ctx.scenario.params;
        let bench = self.verification.bench(ctx)?;
        let measured_mi = self.verification.measure(ctx, &bench, 0)?;
        let mockup = &bench.station.mockup;
        let mi_t_m = register(&measured_mi, &mockup.nominal.fiducials)?.fixed_t_moving;
        // The robot registration was made before any knock.
        let (k_t_r, length) = self.registration.calibrate(ctx, &bench.intact)?;
        let w_t_m = w_t_m(Mount::Mobile);
        let w_t_mi = bench.station.w_t_mi();
        let scene = tool_scene(
            &mockup.nominal.marker,
            Pose::identity(),
            Motion::Keyframes {
                poses: vec![(0.0, w_t_mi)],
            },
        );
        let frames = ctx
            .size
            .pick(p.sampling.frames_per_point, p.sampling.frames_per_point_ci);
        let rec = record(
            &bench.lab,
            scene,
            &bench
                .station
                .reference
                .clone()
                .into_iter()
                .collect::<Vec<_>>(),
            frames,
            ctx.seed,
            "navigation/mi",
        )?;
        let k_t_mi = *poses_of(&rec, MOCKUP_BODY).first().ok_or_else(|| {
            LabError::procedure("navigation", "the mock-up marker is not tracked")
        })?;
        let f_t_tool = Pose::from_translation(Vector3::new(0.0, 0.0, self.tool_length_mm));
        let chain = NavigationChain::new(k_t_r, k_t_mi, mi_t_m, f_t_tool)?;
        let arm = SimArm::new(&p.robot, stage_seed(ctx.seed, "navigation/robot"))?;
        let w_t_r = arm.w_t_r();
        let down = Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI);
        let mut rows = Vec::new();
        let mut worst: f64 = 0.0;
        let mut errors = Vec::new();
        for &[xr, yr] in &self.targets {
            let i = (xr - 1) * 6 + (yr - 1);
            let m_t_target = Pose::from_parts(down, mockup.nominal.fiducials[i].coords);
            let r_t_f = chain.flange_command(&m_t_target)?;
            let (_, reached) = arm.reach(&r_t_f)?;
            let tip_w = w_t_r.transform_point(&reached.transform_point(&Point3::new(
                0.0,
                0.0,
                self.tool_length_mm,
            )));
            let truth_w = w_t_m.transform_point(&mockup.fiducials[i]);
            let e = tip_w - truth_w;
            worst = worst.max(e.norm());
            errors.push(e.norm());
            rows.push(nums(&[xr as f64, yr as f64, e.x, e.y, e.z, e.norm()]));
        }
        let mut out = Outcome::default();
        out.metric("navigation_tip_error_mm", worst);
        out.metric("navigation_tip_rms_mm", crate::stats::rms(&errors));
        out.metric("navigation_effective_length_mm", length);
        out.table(
            "navigation",
            &[
                "x_rank", "y_rank", "ex_w_mm", "ey_w_mm", "ez_w_mm", "error_mm",
            ],
            rows,
        );
        out.notes.push(format!(
            "navigation: worst tip error {worst:.4} mm over {} corner fiducials (K_T_R with the effective length {length:.3} mm).",
            self.targets.len()
        ));
        Ok(out)
    }
}
