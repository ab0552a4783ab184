//! Navigation to the corner fiducials while the mock-up moves (issue 19, point 4): the lab
//! calibrates its chain as at start-up (pointer pivot, Mi_T_M from the fiducials, K_T_R from
//! the robot grid: navtwin-lab's `startup`), then, per target, the KR6 approaches a point
//! `standoff_mm` above the fiducial while the mock-up — a rapier dynamic body on its table
//! (navtwin-sim's `physics`) — is nudged once, the slide drawn uniform in `nudge_mm`, the
//! moment uniform in `phase` (a fraction of the approach's planned duration), the
//! direction uniform; Monte Carlo over nudges. Navigation follows or holds by the navigation
//! service's own rule (core's `motion_follow`, default policy: every frame the command is
//! recomputed from the mean of the newest 10 K_T_Mi and the robot re-targeted beyond a 0.2
//! mm dead band; a hold while the mock-up moves faster than 20 mm/s within 30 mm of the tool,
//! until calm for 0.3 s, then the target sent again; navtwin-lab's `patient_motion`).
//! Reported: the tip error at arrival against the nudge's size and timing, next to the same
//! approaches without a nudge and to the error had the command not followed, and how often
//! and how long navigation held.

use crate::error::{Result, ScenarioError};
use crate::outcome::{Outcome, nums};
use crate::study::{Context, Study};
use nalgebra::{Rotation3, Vector3};
use navtwin_core::{Pose, VerificationThresholds};
use navtwin_lab::bench::Optics;
use navtwin_lab::patient_motion::{Chain, FollowSettings, NudgeSpec, approach};
use navtwin_lab::placement::Mount;
use navtwin_lab::procedures::fiducials::{MockupStation, TouchSettings};
use navtwin_lab::robot_cell::RobotCell;
use navtwin_lab::seeds::{stage_rng, stage_seed};
use navtwin_lab::startup;
use navtwin_lab::world::SimLabConfig;
use rand::RngExt;
use serde::{Deserialize, Serialize};

/// `kind = "patient_motion"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PatientMotion {
    /// Target fiducials by (x rank, y rank), 1-based as in Table 6.1.
    pub targets: Vec<[usize; 2]>,
    /// The point is sent this far above the fiducial, along M's z (mm).
    pub standoff_mm: f64,
    /// Flange face to the end-effector's point (mm).
    pub tool_length_mm: f64,
    /// Range of the nudge's slide (mm).
    pub nudge_mm: [f64; 2],
    /// Range of the nudge's moment, as a fraction of the approach's planned duration.
    pub phase: [f64; 2],
    /// Nudged approaches per target and trial.
    pub nudges: usize,
    /// The same at CI size.
    pub nudges_ci: usize,
    /// Robot registration grid, points per axis (n³), at full and CI size.
    pub robot_grid: [usize; 2],
}

fn bad(key: &str, why: &str) -> ScenarioError {
    ScenarioError::invalid(format!("patient_motion.{key}"), why)
}

impl Study for PatientMotion {
    /// Checks ranks, lengths and ranges.
    fn validate(&self) -> Result<()> {
        if self.targets.is_empty() || self.targets.iter().flatten().any(|r| !(1..=6).contains(r)) {
            return Err(bad("targets", "ranks must be in 1..=6"));
        }
        let pos = navtwin_core::finite::is_positive;
        if !(pos(self.tool_length_mm) && navtwin_core::finite::is_non_negative(self.standoff_mm)) {
            return Err(bad("tool_length_mm", "tool > 0 and standoff ≥ 0 mm"));
        }
        let range = |r: [f64; 2]| {
            r.iter().all(|v| navtwin_core::finite::is_non_negative(*v)) && r[0] <= r[1]
        };
        if !range(self.nudge_mm) || self.nudge_mm[1] > 50.0 {
            return Err(bad("nudge_mm", "[lo, hi] with 0 ≤ lo ≤ hi ≤ 50 mm"));
        }
        if !range(self.phase) || self.phase[1] > 5.0 {
            return Err(bad("phase", "[lo, hi] with 0 ≤ lo ≤ hi ≤ 5"));
        }
        if self.nudges == 0 || self.nudges_ci == 0 {
            return Err(bad("nudges", "at least one nudge per target"));
        }
        if self.robot_grid.iter().any(|&n| n < 2) {
            return Err(bad("robot_grid", "at least 2 points per axis"));
        }
        Ok(())
    }

    /// One trial: calibrate, then per target one approach without a nudge and `nudges`
    /// nudged ones.
    fn run(&self, ctx: &Context) -> Result<Outcome> {
        let p = &ctx.scenario.params;
        let tracker = ctx.lab()?;
        let optics = Optics::Sim(&tracker);
        let cfg = SimLabConfig {
            seed: ctx.seed,
            frames_per_point: ctx
                .size
                .pick(p.sampling.frames_per_point, p.sampling.frames_per_point_ci),
            robot_grid: ctx.size.pick(self.robot_grid[0], self.robot_grid[1]),
            pace: false,
            ..SimLabConfig::default()
        };
        let pointer = p.pointer_tool();
        let cal = startup::pointer(optics, p, &pointer, &cfg)?;
        let mockup = p.cnc_mockup(stage_seed(ctx.seed, "mockup"));
        let station = MockupStation::place(optics, mockup, Mount::Mobile, ctx.seed)?;
        let mc = startup::mockup(
            optics,
            p,
            &station,
            &pointer,
            &cal,
            &TouchSettings::default(),
            VerificationThresholds::default(),
            &cfg,
        )?;
        let rc = startup::robot(optics, p, &cfg)?;
        let cell = RobotCell::lab_as_built(&p.robot.geometric, p.robot.as_built_seed)?;
        let chain = Chain {
            k_t_r: rc.r_t_k.inverse(),
            mi_t_m: mc.mi_t_m,
        };
        let settings = FollowSettings {
            tool_length_mm: self.tool_length_mm,
            repeatability_mm: p.robot.repeatability_mm,
            ..FollowSettings::default()
        };
        let down = Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI);
        let mut rng = stage_rng(ctx.seed, "patient_motion/nudges");
        let n = ctx.size.pick(self.nudges, self.nudges_ci);
        let (mut rows, mut still, mut nudged) = (Vec::new(), Vec::new(), Vec::new());
        for &[xr, yr] in &self.targets {
            let i = (xr - 1) * 6 + (yr - 1);
            let f = station.mockup.nominal.fiducials[i];
            let m_t_target =
                Pose::from_parts(down, f.coords + Vector3::new(0.0, 0.0, self.standoff_mm));
            for k in 0..=n {
                let spec = if k == 0 {
                    NudgeSpec {
                        phase: 0.0,
                        distance_mm: 0.0,
                        direction_rad: 0.0,
                    }
                } else {
                    let u = |rng: &mut navtwin_core::seeded::SeededRng, r: [f64; 2]| {
                        r[0] + (r[1] - r[0]) * rng.random::<f64>()
                    };
                    NudgeSpec {
                        distance_mm: u(&mut rng, self.nudge_mm),
                        phase: u(&mut rng, self.phase),
                        direction_rad: u(&mut rng, [0.0, std::f64::consts::TAU]),
                    }
                };
                let seed = stage_seed(ctx.seed, &format!("patient_motion/{xr}{yr}/{k}"));
                let r = approach(
                    &tracker,
                    &station,
                    &cell,
                    &chain,
                    &m_t_target,
                    &spec,
                    &settings,
                    seed,
                )?;
                rows.push(nums(&[
                    xr as f64,
                    yr as f64,
                    spec.distance_mm,
                    r.target_moved_mm,
                    spec.phase,
                    r.nudge_s,
                    r.arrival_s,
                    r.commands as f64,
                    r.holds as f64,
                    r.held_s,
                    f64::from(u8::from(r.collided)),
                    r.tip_error_mm,
                    r.unfollowed_error_mm,
                ]));
                if k == 0 {
                    still.push(r);
                } else {
                    nudged.push((spec, r));
                }
            }
        }
        let max = |v: &mut dyn Iterator<Item = f64>| v.fold(0.0, f64::max);
        // A contact stop ends an approach where it stood: counted, not a tip error.
        let errors: Vec<f64> = nudged
            .iter()
            .filter(|(_, r)| !r.collided)
            .map(|(_, r)| r.tip_error_mm)
            .collect();
        let collisions = nudged.iter().filter(|(_, r)| r.collided).count()
            + still.iter().filter(|r| r.collided).count();
        let mut out = Outcome::default();
        out.metric(
            "patient_motion_tip_error_max_mm",
            max(&mut errors.iter().copied()),
        );
        out.metric(
            "patient_motion_tip_error_rms_mm",
            crate::stats::rms(&errors),
        );
        out.metric(
            "patient_motion_static_tip_error_max_mm",
            max(&mut still.iter().filter(|r| !r.collided).map(|r| r.tip_error_mm)),
        );
        out.metric(
            "patient_motion_target_moved_mean_mm",
            nudged.iter().map(|(_, r)| r.target_moved_mm).sum::<f64>() / nudged.len().max(1) as f64,
        );
        out.metric(
            "patient_motion_unfollowed_error_max_mm",
            max(&mut nudged.iter().map(|(_, r)| r.unfollowed_error_mm)),
        );
        out.metric(
            "patient_motion_arrival_after_nudge_max_s",
            max(&mut nudged.iter().map(|(_, r)| r.arrival_s - r.nudge_s)),
        );
        let held: Vec<f64> = nudged
            .iter()
            .filter(|(_, r)| r.holds > 0)
            .map(|(_, r)| r.held_s)
            .collect();
        let held_fraction = held.len() as f64 / nudged.len().max(1) as f64;
        out.metric("patient_motion_held_fraction", held_fraction);
        out.metric("patient_motion_held_max_s", max(&mut held.iter().copied()));
        out.metric(
            "patient_motion_held_mean_s",
            held.iter().sum::<f64>() / held.len().max(1) as f64,
        );
        out.metric("patient_motion_collisions", collisions as f64);
        out.metric(
            "patient_motion_static_holds",
            still.iter().map(|r| r.holds as f64).sum(),
        );
        out.table(
            "patient_motion",
            &[
                "x_rank",
                "y_rank",
                "nudge_mm",
                "target_moved_mm",
                "phase",
                "nudge_s",
                "arrival_s",
                "commands",
                "holds",
                "held_s",
                "collided",
                "tip_error_mm",
                "unfollowed_error_mm",
            ],
            rows,
        );
        let during: Vec<f64> = nudged
            .iter()
            .filter(|(s, _)| s.phase < 1.0)
            .map(|(_, r)| r.tip_error_mm)
            .collect();
        let after: Vec<f64> = nudged
            .iter()
            .filter(|(s, _)| s.phase >= 1.0)
            .map(|(_, r)| r.tip_error_mm)
            .collect();
        out.notes.push(format!(
            "patient motion (follow): {} nudged approaches, tip error at arrival max {:.3} mm, RMS {:.3} mm \
             (nudged during the approach: {} max {:.3} mm; after arrival: {} max {:.3} mm); without a nudge max {:.3} mm; \
             the target moved {:.2} mm on average, unfollowed the point would be up to {:.2} mm off; \
             navigation held in {:.0} % of the nudged approaches ({:.2} s on average, at most {:.2} s), \
             {} times without a nudge; {} contact stop(s).",
            errors.len(),
            max(&mut errors.iter().copied()),
            crate::stats::rms(&errors),
            during.len(),
            max(&mut during.iter().copied()),
            after.len(),
            max(&mut after.iter().copied()),
            max(&mut still.iter().filter(|r| !r.collided).map(|r| r.tip_error_mm)),
            nudged.iter().map(|(_, r)| r.target_moved_mm).sum::<f64>() / nudged.len().max(1) as f64,
            max(&mut nudged.iter().map(|(_, r)| r.unfollowed_error_mm)),
            100.0 * held_fraction,
            held.iter().sum::<f64>() / held.len().max(1) as f64,
            max(&mut held.iter().copied()),
            still.iter().map(|r| r.holds).sum::<usize>(),
            collisions,
        ));
        Ok(out)
    }
}
