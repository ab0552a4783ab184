//! The poses a tool passes through on a motion, as the envelope checks them
//! ([`Envelope::check_path`]): a synchronous PTP is a straight line in joint space (KUKA's
//! PTP moves all axes on one profile), sampled so that the tip moves at most about a
//! millimetre between two poses.

use crate::kinematics::Kinematics;
use navtwin_core::envelope::{Envelope, ToolAxis};
use navtwin_core::{Joints, Pose};

/// How far the tip can move when a joint turns by one radian (mm): the KR6 R900 sixx's
/// reach and a tool, rounded up.
const REACH_MM: f64 = 1100.0;

/// Most poses a path is sampled at.
const MAX_POSES: usize = 2048;

/// The tool's axis in the envelope's frame along a synchronous PTP from joints `a` to `b`,
/// `e_t_r` mapping the robot base into the envelope's frame and `f_t_tool` the tool on the
/// flange; at steps that move the tip at most a millimetre (at most 2048 poses).
pub fn joint_path(
    kinematics: &dyn Kinematics,
    envelope: &Envelope,
    e_t_r: &Pose,
    f_t_tool: &Pose,
    a: &Joints,
    b: &Joints,
) -> Vec<ToolAxis> {
    let at = |s: f64| {
        let q: Joints = std::array::from_fn(|i| a[i] + (b[i] - a[i]) * s);
        envelope.axis(&(*e_t_r * kinematics.flange(&q) * *f_t_tool))
    };
    let span = a
        .iter()
        .zip(b)
        .map(|(x, y)| (y - x).abs())
        .fold(0.0, f64::max);
    // A joint turning by δ moves the tip at most δ × (the arm's reach).
    let n = ((span * REACH_MM).ceil() as usize).clamp(1, MAX_POSES);
    (0..=n).map(|k| at(k as f64 / n as f64)).collect()
}
