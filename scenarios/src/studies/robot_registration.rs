//! Robot ↔ tracker registration K_T_R (thesis §7): the apparatus sphere visits a grid in
//! the head-sized cuboid, sub-volume by sub-volume in random order inside each; each point
//! is measured from 100 frames, keeping a frame only when exactly one unlabelled marker is
//! seen; K_T_R by SVD registration of the measured (K) onto the intended (R) centres.

use crate::error::{Result, ScenarioError};
use crate::outcome::{Outcome, num};
use crate::plots::Plot;
use crate::study::{Context, Size, Study};
use nalgebra::Point3;
use navtwin_lab::bench::{LiveDevices, Optics};
use navtwin_lab::calibrated_tracker::CalibratedTracker;
use navtwin_lab::grid::GridPoint;
use navtwin_lab::observe::notify;
use navtwin_lab::procedures::robot_grid::RobotGrid;
use navtwin_lab::procedures::robot_grid::register_k_r;
use navtwin_lab::robot_cell::CUBOID_CENTRE_R;
use serde::{Deserialize, Serialize};

pub use navtwin_lab::procedures::robot_grid::GridRun;

/// The grid of a robot-registration run (`[study.grid]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridSpec {
    /// Points per axis at full size.
    pub counts: [usize; 3],
    /// Points per axis at CI size.
    pub counts_ci: [usize; 3],
    /// Cuboid edge lengths (mm).
    pub cuboid_mm: [f64; 3],
    /// Sub-volumes per axis at full size.
    pub subvolumes: [usize; 3],
    /// Sub-volumes per axis at CI size.
    pub subvolumes_ci: [usize; 3],
    /// Orientation offset per Euler angle (rad), with a random sign per point and axis
    /// (0: the fixed orientation of §7).
    pub angle_offset_rad: f64,
}

impl GridSpec {
    /// Checks the grid (sizes divisible by the sub-volumes, finite angle).
    pub fn validate(&self) -> Result<()> {
        self.at_size(Size::Full).validate()?;
        self.at_size(Size::Ci).validate()?;
        if !navtwin_core::finite::is_non_negative(self.angle_offset_rad) {
            return Err(ScenarioError::invalid(
                "angle_offset_rad",
                "must be finite and ≥ 0",
            ));
        }
        Ok(())
    }

    /// The grid at a run's size, centred on the registration cuboid's centre.
    pub fn at_size(&self, size: Size) -> RobotGrid {
        RobotGrid {
            counts: size.pick(self.counts, self.counts_ci),
            cuboid_mm: self.cuboid_mm,
            subvolumes: size.pick(self.subvolumes, self.subvolumes_ci),
            angle_offset_rad: self.angle_offset_rad,
            centre_r: Point3::from(CUBOID_CENTRE_R),
        }
    }

    /// Drives the grid and measures every point on the simulated lab (points in
    /// parallel, each with its own random stream, so the result does not depend on the
    /// thread count).
    pub fn run(&self, ctx: &Context, lab: &CalibratedTracker) -> Result<GridRun> {
        self.run_on(ctx, Optics::Sim(lab))
    }

    /// Drives the grid and measures every point on `optics` (navtwin-lab's procedure),
    /// commanding with the caliper length `robot.apparatus_nominal_mm`.
    pub fn run_on(&self, ctx: &Context, optics: Optics) -> Result<GridRun> {
        let p = &ctx.scenario.params;
        let frames = ctx
            .size
            .pick(p.sampling.frames_per_point, p.sampling.frames_per_point_ci);
        Ok(self.at_size(ctx.size).drive(
            optics,
            &p.robot,
            p.robot.apparatus_nominal_mm,
            frames,
            ctx.seed,
        )?)
    }
}

/// The error heatmaps of a grid: the residual averaged over z (x × y) and over y (x × z).
pub fn heatmaps(name: &str, title: &str, points: &[GridPoint], errors: &[f64]) -> Vec<Plot> {
    let n = points.iter().fold([0usize; 3], |m, p| {
        [
            m[0].max(p.index[0] + 1),
            m[1].max(p.index[1] + 1),
            m[2].max(p.index[2] + 1),
        ]
    });
    // Each index's position along its axis: the grid offset from the cuboid's centre (mm).
    let mut at = [vec![0.0; n[0]], vec![0.0; n[1]], vec![0.0; n[2]]];
    for p in points {
        for (a, positions) in at.iter_mut().enumerate() {
            positions[p.index[a]] = p.offset[a];
        }
    }
    let mut maps = Vec::new();
    for (suffix, ax, label) in [
        ("xy", 1, "y from the cuboid's centre (mm)"),
        ("xz", 2, "z from the cuboid's centre (mm)"),
    ] {
        let mut sum = vec![0.0; n[0] * n[ax]];
        let mut cnt = vec![0usize; n[0] * n[ax]];
        for (p, e) in points.iter().zip(errors) {
            let c = p.index[ax] * n[0] + p.index[0];
            sum[c] += e;
            cnt[c] += 1;
        }
        maps.push(Plot::Heatmap {
            name: format!("{name}_heatmap_{suffix}"),
            title: format!("{title}: residual (mm), mean over the third axis"),
            x_label: "x from the cuboid's centre (mm)".into(),
            y_label: label.into(),
            xs: at[0].clone(),
            ys: at[ax].clone(),
            values: sum
                .iter()
                .zip(&cnt)
                .map(|(s, &c)| if c > 0 { s / c as f64 } else { f64::NAN })
                .collect(),
        });
    }
    maps
}

/// The per-point table of a grid run with its residuals.
pub fn grid_table(run: &GridRun, errors: &[f64]) -> Vec<Vec<String>> {
    run.points
        .iter()
        .zip(&run.visits)
        .zip(&run.measured_k)
        .zip(errors)
        .enumerate()
        .map(|(order, (((g, v), k), e))| {
            vec![
                order.to_string(),
                g.subvolume.to_string(),
                g.index[0].to_string(),
                g.index[1].to_string(),
                g.index[2].to_string(),
                num(v.intended_r.x),
                num(v.intended_r.y),
                num(v.intended_r.z),
                num(k.x),
                num(k.y),
                num(k.z),
                num(*e),
            ]
        })
        .collect()
}

/// Header of [`grid_table`].
pub const GRID_HEADER: [&str; 12] = [
    "visit",
    "subvolume",
    "i",
    "j",
    "k",
    "x_r_mm",
    "y_r_mm",
    "z_r_mm",
    "x_k_mm",
    "y_k_mm",
    "z_k_mm",
    "residual_mm",
];

/// `kind = "robot_registration"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotRegistration {
    /// The grid.
    pub grid: GridSpec,
}

impl RobotRegistration {
    /// One trial on `optics` (the simulated lab or the live tracker and robot).
    pub fn run_on(&self, ctx: &Context, optics: Optics) -> Result<Outcome> {
        let run = self.grid.run_on(ctx, optics)?;
        let assumed: Vec<Point3<f64>> = run.visits.iter().map(|v| v.intended_r).collect();
        let reg = register_k_r(&run.measured_k, &assumed)?;
        notify(|o| {
            o.registration_grid(&run.measured_k, &reg.residuals);
            o.scalar("robot/fre_mm", reg.fre_rms);
        });
        let mut out = Outcome::default();
        out.metric("robot_fre_mm", reg.fre_rms);
        out.metric(
            "robot_max_residual_mm",
            reg.residuals.iter().cloned().fold(0.0, f64::max),
        );
        out.metric("robot_kept_fraction", run.kept_fraction);
        out.table("robot_grid", &GRID_HEADER, grid_table(&run, &reg.residuals));
        out.plots.extend(heatmaps(
            "robot_grid",
            "K_T_R registration",
            &run.points,
            &reg.residuals,
        ));
        out.notes.push(format!(
            "robot_registration: {} points, FRE {:.4} mm, {:.1} % of frames kept by the one-marker rule.",
            run.points.len(),
            reg.fre_rms,
            100.0 * run.kept_fraction
        ));
        Ok(out)
    }
}

impl Study for RobotRegistration {
    /// Checks the grid.
    fn validate(&self) -> Result<()> {
        self.grid.validate()
    }

    /// One trial on the simulated lab: drive, measure, register.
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
