//! The robot's kinematics as the service checks its commands with them: a [`Kinematics`]
//! (the configuration a flange pose takes, `R_T_F` at joints), the KR6 R900 sixx's model
//! behind it ([`Kr6Reach`], navtwin-model's URDF and analytic IK).

use crate::error::LiveError;
use navtwin_core::{CartesianTarget, Joints, Pose};
use navtwin_model::ik::IkError;

/// A joint configuration the robot takes for a flange pose, with the branch it takes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Solved {
    /// The joints (rad).
    pub joints: Joints,
    /// The target with KUKA's Status and Turn of that branch, so the controller takes it.
    pub target: CartesianTarget,
}

/// The robot's kinematics, as the service checks its commands with them.
pub trait Kinematics: Send {
    /// The configuration the robot takes for a flange pose from `current`, or why it
    /// cannot (out of reach, out of the joint limits).
    fn solve(&self, target: &CartesianTarget, current: &Joints) -> Result<Solved, IkError>;
    /// `R_T_F` at these joints.
    fn flange(&self, joints: &Joints) -> Pose;
}

/// The KR6 R900 sixx's kinematic model (navtwin-model's URDF and analytic IK).
pub struct Kr6Reach {
    kr6: navtwin_model::kr6::Kr6,
    ik: navtwin_model::ik::Kr6Ik,
}

impl Kr6Reach {
    /// Loads the model.
    pub fn load() -> Result<Self, LiveError> {
        let kr6 = navtwin_model::kr6::Kr6::load()?;
        let ik = navtwin_model::ik::Kr6Ik::new(&kr6)?;
        Ok(Self { kr6, ik })
    }
}

impl Kinematics for Kr6Reach {
    fn solve(&self, target: &CartesianTarget, current: &Joints) -> Result<Solved, IkError> {
        let s = self.ik.choose(&self.kr6, target, current)?;
        Ok(Solved {
            joints: s.joints,
            target: CartesianTarget {
                r_t_f: target.r_t_f,
                status: Some(s.status),
                turn: Some(s.turn),
            },
        })
    }
    fn flange(&self, joints: &Joints) -> Pose {
        self.kr6.fk(joints)
    }
}
