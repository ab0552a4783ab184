//! The robot cell of the lab: the simulated KR6 R900 sixx (navtwin-sim's URDF, FK and IK)
//! standing beside the tracked volume, carrying the one-sphere apparatus of thesis §7.
//!
//! Placement (chosen, documented): the registration cuboid's centre is the W origin (where
//! the cameras converge) and sits at (600, 0, 300) mm in R, R's axes parallel to W's, so
//! the robot base stands on the far side of the volume from the cameras. The apparatus rod
//! runs along the flange's z axis; at the base orientation the flange points straight down.

use crate::error::{LabError, Result};
use nalgebra::{Point3, Rotation3, Vector3};
use navtwin_core::{CartesianTarget, Joints, Pose};
use navtwin_sim::geometric_errors::GeometricErrorParams;
use navtwin_sim::ik::Kr6Ik;
use navtwin_sim::kr6::Kr6;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

/// Radius of the apparatus sphere (mm): a 12.7 mm (½″) passive marker.
pub const APPARATUS_SPHERE_RADIUS_MM: f64 = 6.35;

/// The cuboid's centre in R (mm).
pub const CUBOID_CENTRE_R: [f64; 3] = [600.0, 0.0, 300.0];

/// The robot and where it stands.
#[derive(Debug, Clone)]
pub struct RobotCell {
    /// The nominal model the controller plans with (its `$POS_ACT`).
    kr6: Kr6,
    /// The robot as built: where the flange really goes for given joints.
    as_built: Kr6,
    ik: Kr6Ik,
    /// `W_T_R`: the robot base in the lab (the truth K_T_R is estimated against).
    pub w_t_r: Pose,
    /// Joint configuration the robot starts from.
    pub home: Joints,
}

/// A visited point: what was commanded and where the sphere really was.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Visit {
    /// The commanded flange pose `R_T_F` (computed with the nominal apparatus length).
    pub r_t_f: Pose,
    /// The sphere centre the script intended, in R (what the registration assumes).
    pub intended_r: Point3<f64>,
    /// The sphere centre as it really was, in W.
    pub actual_w: Point3<f64>,
}

impl RobotCell {
    /// The lab's cell (see the module docs).
    pub fn lab() -> Result<Self> {
        let kr6 = Kr6::load()?;
        let ik = Kr6Ik::new(&kr6)?;
        let c = Vector3::from(CUBOID_CENTRE_R);
        Ok(Self {
            as_built: kr6.clone(),
            kr6,
            ik,
            w_t_r: Pose::from_translation(-c),
            home: [
                0.0,
                -std::f64::consts::FRAC_PI_2,
                std::f64::consts::FRAC_PI_2,
                0.0,
                0.0,
                0.0,
            ],
        })
    }

    /// The lab's cell with the as-built robot whose geometric errors are drawn from `seed`.
    pub fn lab_as_built(geometric: &GeometricErrorParams, seed: u64) -> Result<Self> {
        let mut cell = Self::lab()?;
        let mut rng = crate::seeds::stage_rng(seed, "robot/as_built");
        cell.as_built = geometric.as_built(&cell.kr6, &mut rng)?;
        Ok(cell)
    }

    /// The robot as built: where the flange really goes for given joints.
    pub fn as_built(&self) -> &Kr6 {
        &self.as_built
    }

    /// Forward kinematics `R_T_F` of the model.
    pub fn fk(&self, q: &Joints) -> Pose {
        self.kr6.fk(q)
    }

    /// The base orientation of the flange: z pointing down in R.
    pub fn base_orientation() -> Rotation3<f64> {
        Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI)
    }

    /// Drives the flange to `r_t_f` from `current`: IK (the branch nearest in time, as the
    /// KRC4 picks for a PTP without Status), FK of the reached joints, and the
    /// repeatability noise (`repeatability_mm` per axis, 1σ) on the reached position.
    /// Returns the joints and the flange pose really reached (the as-built robot's).
    pub fn reach<R: Rng>(
        &self,
        r_t_f: &Pose,
        current: &Joints,
        repeatability_mm: f64,
        rng: &mut R,
    ) -> Result<(Joints, Pose)> {
        let target = CartesianTarget {
            r_t_f: *r_t_f,
            status: None,
            turn: None,
        };
        let sol = self
            .ik
            .choose(&self.kr6, &target, current)
            .map_err(|source| LabError::Unreachable {
                target: format!("{r_t_f:?}"),
                source,
            })?;
        let reached = self.as_built.fk(&sol.joints);
        let noise = Vector3::from_fn(|_, _| {
            let z: f64 = StandardNormal.sample(rng);
            z * repeatability_mm
        });
        Ok((sol.joints, Pose::from_translation(noise) * reached))
    }

    /// The flange pose that puts a rod of `rod_mm` along flange z with its end at
    /// `point_r`, the flange at `rotation`.
    pub fn flange_for(point_r: &Point3<f64>, rotation: &Rotation3<f64>, rod_mm: f64) -> Pose {
        Pose::from_parts(
            *rotation,
            point_r.coords - rotation * Vector3::new(0.0, 0.0, rod_mm),
        )
    }

    /// Visits one intended sphere centre `point_r` from the joints `q` (updated to where
    /// the robot ends), commanding with `nominal_mm` and carrying a rod of `true_mm`.
    #[allow(clippy::too_many_arguments)]
    pub fn visit_one<R: Rng>(
        &self,
        point_r: &Point3<f64>,
        rotation: &Rotation3<f64>,
        nominal_mm: f64,
        true_mm: f64,
        repeatability_mm: f64,
        q: &mut Joints,
        rng: &mut R,
    ) -> Result<Visit> {
        let r_t_f = Self::flange_for(point_r, rotation, nominal_mm);
        let (joints, reached) = self.reach(&r_t_f, q, repeatability_mm, rng)?;
        crate::rerun_log::robot_joints(&self.kr6, &self.w_t_r, &joints);
        *q = joints;
        let actual_r = reached.transform_point(&Point3::new(0.0, 0.0, true_mm));
        Ok(Visit {
            r_t_f,
            intended_r: *point_r,
            actual_w: self.w_t_r.transform_point(&actual_r),
        })
    }

    /// Visits `points_r` (intended sphere centres in R) with flange orientations
    /// `orientations`, commanding with `nominal_mm` and carrying a rod of `true_mm`.
    pub fn visit<R: Rng>(
        &self,
        points_r: &[Point3<f64>],
        orientations: &[Rotation3<f64>],
        nominal_mm: f64,
        true_mm: f64,
        repeatability_mm: f64,
        rng: &mut R,
    ) -> Result<Vec<Visit>> {
        let mut q = self.home;
        points_r
            .iter()
            .zip(orientations)
            .map(|(p, rot)| {
                self.visit_one(p, rot, nominal_mm, true_mm, repeatability_mm, &mut q, rng)
            })
            .collect()
    }
}
