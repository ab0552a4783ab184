//! The robot ↔ tracker registration grid (thesis §7): the apparatus sphere on the flange
//! visits a grid filling a cuboid, sub-volume by sub-volume in random order inside each;
//! each point is measured under the one-marker rule (core's `sampling::single_marker`); K_T_R then
//! comes from registering the measured (K) onto the commanded (R) centres.
//!
//! On the lab's robot the grid is the configuration's (`[procedures.robot_grid]`,
//! [`GridSettings`]), checked point by point before the first motion (navtwin-nav's
//! `calibrate`); the simulated cell's is `startup::sim_grid`.

use crate::bench::{Arm, Optics, Placed};
use crate::error::{LabError, Result};
use crate::grid::{GridPoint, at, visiting_order};
use crate::operator::{Act, Step};
use crate::params::RobotParams;
use crate::robot_cell::{APPARATUS_SPHERE_RADIUS_MM, RobotCell};
use crate::seeds::{stage_rng, stage_seed};
use nalgebra::{Point3, Rotation3};
use navtwin_core::CartesianTarget;
use navtwin_core::finite;
use rand::RngExt;
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// A fixed obstacle of the robot cell (an axis-aligned box in R, mm) the apparatus must
/// keep the envelope's clearance from: the table, the camera rig, the mock-up's mount.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Obstacle {
    /// The lower corner in R (mm).
    pub min_mm: [f64; 3],
    /// The upper corner in R (mm).
    pub max_mm: [f64; 3],
}

/// `[procedures.robot_grid]`: where the apparatus goes and how long it is measured, in the
/// robot base R as the thesis gives the grid (§7: 12×12×12 points over 219.2 × 144.8 ×
/// 232 mm, 36 sub-volumes, 100 frames a point).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridSettings {
    /// The cuboid's centre in R (mm).
    pub centre_r_mm: [f64; 3],
    /// Its edges along R's x, y, z (mm).
    pub size_mm: [f64; 3],
    /// Points per axis (the spacing is `size_mm / (points − 1)`).
    pub points: [usize; 3],
    /// Sub-volumes per axis, visited one after the other (each count divides `points`).
    #[serde(default = "one_each")]
    pub subvolumes: [usize; 3],
    /// Tracker frames per point, under the one-marker rule.
    pub frames_per_point: usize,
    /// How long the robot stands still at a point before its frames are recorded (s).
    #[serde(default)]
    pub dwell_s: f64,
    /// The apparatus length the grid is commanded with (mm; default §7.1's compensated
    /// 56.156 mm).
    #[serde(default = "compensated_length")]
    pub apparatus_length_mm: f64,
    /// The workspace box of the grid in R (mm): every point, the apparatus' flange end and
    /// its sphere inside it (the envelope's box for this procedure).
    pub box_min_r_mm: [f64; 3],
    /// Its upper corner in R (mm).
    pub box_max_r_mm: [f64; 3],
    /// The cell's fixed obstacles in R, kept `envelope.clearance_mm` from on every path.
    #[serde(default)]
    pub obstacles_r: Vec<Obstacle>,
}

fn one_each() -> [usize; 3] {
    [1; 3]
}

/// §7.1's compensated apparatus length (mm): the minimum of the polynomial fitted to
/// FRE(length).
pub const COMPENSATED_APPARATUS_MM: f64 = 56.156;

fn compensated_length() -> f64 {
    COMPENSATED_APPARATUS_MM
}

impl GridSettings {
    /// The grid as driven (flange down, no orientation offsets).
    pub fn grid(&self) -> RobotGrid {
        RobotGrid {
            counts: self.points,
            cuboid_mm: self.size_mm,
            subvolumes: self.subvolumes,
            angle_offset_rad: 0.0,
            centre_r: Point3::from(self.centre_r_mm),
        }
    }

    /// The spacing of the points along each axis (mm; 0 for an axis of one point).
    pub fn spacing_mm(&self) -> [f64; 3] {
        std::array::from_fn(|a| {
            if self.points[a] > 1 {
                self.size_mm[a] / (self.points[a] - 1) as f64
            } else {
                0.0
            }
        })
    }

    /// The dwell as a duration.
    pub fn dwell(&self) -> Duration {
        Duration::from_secs_f64(self.dwell_s)
    }

    /// Refuses a grid that cannot be driven (named by its key).
    pub fn validate(&self) -> Result<()> {
        self.grid().validate()?;
        if self.frames_per_point == 0 {
            return Err(LabError::invalid(
                "procedures.robot_grid.frames_per_point",
                "must be ≥ 1",
            ));
        }
        finite::non_negative("procedures.robot_grid.dwell_s", self.dwell_s)?;
        finite::positive(
            "procedures.robot_grid.apparatus_length_mm",
            self.apparatus_length_mm,
        )?;
        let finite = |v: &[f64; 3]| v.iter().all(|x| x.is_finite());
        if !finite(&self.centre_r_mm) {
            return Err(LabError::invalid(
                "procedures.robot_grid.centre_r_mm",
                "must be finite",
            ));
        }
        Ok(())
    }
}

/// One point of a grid as driven: the grid point, the sphere centre commanded (R) and the
/// flange's orientation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridPose {
    /// The grid point.
    pub point: GridPoint,
    /// Where the sphere's centre is commanded (R, mm).
    pub intended_r: Point3<f64>,
    /// The flange's orientation in R.
    pub rotation: Rotation3<f64>,
}

impl GridPose {
    /// The flange target that puts a rod of `nominal_mm` there (no Status/Turn).
    pub fn flange_target(&self, nominal_mm: f64) -> CartesianTarget {
        CartesianTarget {
            r_t_f: RobotCell::flange_for(&self.intended_r, &self.rotation, nominal_mm),
            status: None,
            turn: None,
        }
    }
}

/// One grid as driven: its points, sub-volumes, orientation offsets and centre.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotGrid {
    /// Points per axis.
    pub counts: [usize; 3],
    /// Cuboid edge lengths (mm).
    pub cuboid_mm: [f64; 3],
    /// Sub-volumes per axis.
    pub subvolumes: [usize; 3],
    /// Orientation offset per Euler angle (rad), with a random sign per point and axis
    /// (0: the fixed, flange-down orientation of §7).
    pub angle_offset_rad: f64,
    /// The cuboid's centre in R (mm).
    pub centre_r: Point3<f64>,
}

/// What a plan of the grid fixed before the first motion ([`RobotGrid::drive_planned`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Planned {
    /// The flange targets with the Status and Turn the reach check chose, in visiting
    /// order (none: no branch given).
    pub targets: Option<Vec<CartesianTarget>>,
    /// How long the robot stands still at each point before it is measured.
    pub dwell: Duration,
}

/// One grid run: where the robot went and what the tracker measured.
#[derive(Debug, Clone)]
pub struct GridRun {
    /// Grid points in visiting order.
    pub points: Vec<GridPoint>,
    /// The visits, in the same order.
    pub visits: Vec<Placed>,
    /// Measured sphere centres (K), in the same order.
    pub measured_k: Vec<Point3<f64>>,
    /// Mean fraction of frames kept by the one-marker rule.
    pub kept_fraction: f64,
}

impl RobotGrid {
    /// Checks the grid (sizes divisible by the sub-volumes).
    pub fn validate(&self) -> Result<()> {
        let mut rng = stage_rng(0, "validate");
        visiting_order(self.counts, self.cuboid_mm, self.subvolumes, &mut rng)?;
        Ok(())
    }

    /// The points in visiting order with their orientations, drawn from `seed` (label
    /// `grid/order`): what [`RobotGrid::drive`] commands.
    pub fn poses(&self, seed: u64) -> Result<Vec<GridPose>> {
        let mut rng = stage_rng(seed, "grid/order");
        let points = visiting_order(self.counts, self.cuboid_mm, self.subvolumes, &mut rng)?;
        let a = self.angle_offset_rad;
        let rotations: Vec<Rotation3<f64>> = points
            .iter()
            .map(|_| {
                let mut s = || if rng.random::<bool>() { a } else { -a };
                let (rz, ry, rx) = (s(), s(), s());
                RobotCell::base_orientation() * Rotation3::from_euler_angles(rx, ry, rz)
            })
            .collect();
        Ok(points
            .into_iter()
            .zip(rotations)
            .map(|(point, rotation)| GridPose {
                point,
                intended_r: at(&self.centre_r, &point),
                rotation,
            })
            .collect())
    }

    /// Drives the grid on `optics` and the robot that goes with them ([`Arm::of`]),
    /// commanding with an apparatus of `nominal_mm`: each point a set-point, a wait until
    /// the robot stands still, `frames` tracker frames under the one-marker rule. The sim
    /// reaches every point first (its noise drawn in visiting order), then measures them
    /// in parallel, each with its own stream (labels `grid/order`, `grid/robot`,
    /// `grid/point/{i}`).
    pub fn drive(
        &self,
        optics: Optics,
        robot: &RobotParams,
        nominal_mm: f64,
        frames: usize,
        seed: u64,
    ) -> Result<GridRun> {
        self.drive_planned(optics, robot, nominal_mm, frames, seed, &Planned::default())
    }

    /// [`RobotGrid::drive`] with what a plan checked: each point commanded with the
    /// Status and Turn of `planned.targets` (in visiting order; none: the controller's
    /// nearest branch), and the robot standing still `planned.dwell` at each point before
    /// it is measured (live).
    pub fn drive_planned(
        &self,
        optics: Optics,
        robot: &RobotParams,
        nominal_mm: f64,
        frames: usize,
        seed: u64,
        planned: &Planned,
    ) -> Result<GridRun> {
        let poses = self.poses(seed)?;
        if planned
            .targets
            .as_ref()
            .is_some_and(|t| t.len() != poses.len())
        {
            return Err(LabError::procedure(
                "grid",
                "the plan's targets are not the grid's points",
            ));
        }
        let points: Vec<GridPoint> = poses.iter().map(|p| p.point).collect();
        let arm = Arm::of(optics, robot, stage_seed(seed, "grid/robot"))?;
        optics.perform(&Step {
            instruction: "Mount the apparatus (one sphere on its rod) on the flange and clear \
                          the volume of every other marker"
                .into(),
            act: Act::OnFlange {
                spheres_f: vec![Point3::new(0.0, 0.0, robot.apparatus_true_mm)],
                radius_mm: APPARATUS_SPHERE_RADIUS_MM,
            },
        })?;
        let place = |i: usize| {
            let mut target = poses[i].flange_target(nominal_mm);
            if let Some(t) = planned.targets.as_ref().map(|t| t[i]) {
                (target.status, target.turn) = (t.status, t.turn);
            }
            let placed = arm.place_at(&poses[i].intended_r, &target)?;
            optics.settle(planned.dwell)?;
            Ok(placed)
        };
        let measure = |i: usize, v: &Placed| {
            optics.measure_single_marker(
                v,
                APPARATUS_SPHERE_RADIUS_MM,
                frames,
                seed,
                &format!("grid/point/{i}"),
            )
        };
        let (visits, samples): (Vec<Placed>, Vec<_>) = if optics.parallel() {
            let visits = (0..poses.len()).map(place).collect::<Result<Vec<_>>>()?;
            let samples = optics.for_each(visits.len(), |i| measure(i, &visits[i]))?;
            (visits, samples)
        } else {
            (0..poses.len())
                .map(|i| {
                    let v = place(i)?;
                    Ok((v, measure(i, &v)?))
                })
                .collect::<Result<Vec<_>>>()?
                .into_iter()
                .unzip()
        };
        let kept_fraction =
            samples.iter().map(|s| s.n as f64).sum::<f64>() / (samples.len() * frames) as f64;
        Ok(GridRun {
            points,
            visits,
            measured_k: samples.iter().map(|s| s.mean).collect(),
            kept_fraction,
        })
    }
}

/// `K_T_R` from measured (K) and assumed (R) sphere centres (§7: the measured centres are
/// registered onto the commanded ones).
pub fn register_k_r(
    measured_k: &[Point3<f64>],
    assumed_r: &[Point3<f64>],
) -> Result<navtwin_core::Registration> {
    Ok(navtwin_core::register(measured_k, assumed_r)?)
}
