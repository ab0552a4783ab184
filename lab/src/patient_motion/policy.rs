//! What navigation does when the mock-up (a patient) moves: **follow** or **hold**, one pure
//! decision per tracker frame, for the navigation service to call (issue 19, point 3).
//!
//! The rule is issue 19's, point 3 (a dead-band follower with a speed gate; the thresholds
//! are the twin's choices, documented on [`MotionPolicy::default`]):
//! - **hold** when Mi moves faster than `hold_speed_mm_s` while the tool is within
//!   `hold_distance_mm` of the model: stop, send nothing, stay held until Mi has been slower
//!   than the limit for `settle_s`;
//! - otherwise **follow**: when the command computed from the newest `K_T_Mi` is more than
//!   `retarget_mm` (or `retarget_rad`) from the one the robot is executing, re-target;
//!   else keep going.
//!
//! Nothing here reads a clock or a device: the caller passes the frame's observation and
//! the state the previous call returned.

use navtwin_core::Pose;

/// The thresholds of the rule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionPolicy {
    /// Re-target when the new command moves the tool's point more than this (mm).
    pub retarget_mm: f64,
    /// … or turned more than this (rad).
    pub retarget_rad: f64,
    /// Hold when Mi moves faster than this (mm/s) …
    pub hold_speed_mm_s: f64,
    /// … while the tool's point is within this distance of the model (mm).
    pub hold_distance_mm: f64,
    /// Mi must have been slower than the limit this long before a hold ends (s).
    pub settle_s: f64,
}

impl Default for MotionPolicy {
    /// 0.2 mm / 1° dead band at the tool's point (above a frame's noise of K_T_Mi there,
    /// below the 1 mm navigation budget); hold above 20 mm/s within 30 mm of the model; settle 0.3 s.
    fn default() -> Self {
        Self {
            retarget_mm: 0.2,
            retarget_rad: 1f64.to_radians(),
            hold_speed_mm_s: 20.0,
            hold_distance_mm: 30.0,
            settle_s: 0.3,
        }
    }
}

impl MotionPolicy {
    /// Follow only: never hold (what the in-process study measures today).
    pub fn follow_only() -> Self {
        Self {
            hold_speed_mm_s: f64::INFINITY,
            ..Self::default()
        }
    }

    /// True when every threshold is a number ≥ 0 (the hold speed may be infinite).
    pub fn is_valid(&self) -> bool {
        [
            self.retarget_mm,
            self.retarget_rad,
            self.hold_distance_mm,
            self.settle_s,
        ]
        .iter()
        .all(|v| v.is_finite() && *v >= 0.0)
            && self.hold_speed_mm_s >= 0.0
            && !self.hold_speed_mm_s.is_nan()
    }
}

/// What one tracker frame showed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionObservation {
    /// The frame's time (s).
    pub t_s: f64,
    /// The flange command computed from this frame's `K_T_Mi` (`R_T_F`).
    pub command: Pose,
    /// The tool's point in F: the dead band is measured there (the flange itself swings
    /// by the tool's length times the orientation noise of `K_T_Mi`).
    pub tool_point_f: nalgebra::Point3<f64>,
    /// Mi's speed (mm/s), e.g. [`mi_speed_mm_s`] of this frame and the last.
    pub mi_speed_mm_s: f64,
    /// Distance of the tool's point from the model (mm).
    pub tool_to_model_mm: f64,
}

/// Where the rule stands between frames.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum MotionState {
    /// No command sent yet.
    #[default]
    Idle,
    /// Following: the command the robot is executing.
    Following {
        /// The command sent last.
        command: Pose,
    },
    /// Held since `since_s`; Mi slower than the limit since `calm_since_s`, if it is.
    Holding {
        /// When the hold began (s).
        since_s: f64,
        /// Since when Mi is slower than the limit (s).
        calm_since_s: Option<f64>,
    },
}

/// What to do this frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MotionDecision {
    /// Keep executing the current command.
    Keep,
    /// Send this command (stop the running motion first if there is one); STATUS OK.
    Retarget(Pose),
    /// Stop now and send nothing (STATUS: moving reference); the first frame of a hold.
    Hold,
    /// Stay held (nothing sent).
    Held,
}

/// The decision for one frame and the state to pass to the next call. Refuses nothing: a
/// non-finite observation (a lost Mi) holds, as does an invalid policy.
pub fn decide(
    policy: &MotionPolicy,
    state: MotionState,
    obs: &MotionObservation,
) -> (MotionState, MotionDecision) {
    let finite = obs.t_s.is_finite()
        && obs.mi_speed_mm_s.is_finite()
        && !obs.tool_to_model_mm.is_nan()
        && obs.command.translation().iter().all(|v| v.is_finite());
    let fast = !finite
        || !policy.is_valid()
        || (obs.mi_speed_mm_s > policy.hold_speed_mm_s
            && obs.tool_to_model_mm <= policy.hold_distance_mm);
    match state {
        MotionState::Holding {
            since_s,
            calm_since_s,
        } => {
            if fast {
                let s = MotionState::Holding {
                    since_s,
                    calm_since_s: None,
                };
                return (s, MotionDecision::Held);
            }
            let calm = calm_since_s.unwrap_or(obs.t_s);
            if obs.t_s - calm >= policy.settle_s {
                let s = MotionState::Following {
                    command: obs.command,
                };
                (s, MotionDecision::Retarget(obs.command))
            } else {
                let s = MotionState::Holding {
                    since_s,
                    calm_since_s: Some(calm),
                };
                (s, MotionDecision::Held)
            }
        }
        _ if fast => (
            MotionState::Holding {
                since_s: obs.t_s,
                calm_since_s: None,
            },
            MotionDecision::Hold,
        ),
        MotionState::Idle => (
            MotionState::Following {
                command: obs.command,
            },
            MotionDecision::Retarget(obs.command),
        ),
        MotionState::Following { command } => {
            let (angle, _) = command.distance(&obs.command);
            let dist = (command.transform_point(&obs.tool_point_f)
                - obs.command.transform_point(&obs.tool_point_f))
            .norm();
            if dist > policy.retarget_mm || dist.is_nan() || angle > policy.retarget_rad {
                let s = MotionState::Following {
                    command: obs.command,
                };
                (s, MotionDecision::Retarget(obs.command))
            } else {
                (state, MotionDecision::Keep)
            }
        }
    }
}

/// Speed (mm/s) of the point `p_m` (in the model, e.g. the target) between two frames'
/// `K_T_M`: the distance it moved in K over the time between them; 0 for no time elapsed.
pub fn mi_speed_mm_s(
    k_t_m_before: &Pose,
    t_before_s: f64,
    k_t_m_now: &Pose,
    t_now_s: f64,
    p_m: &nalgebra::Point3<f64>,
) -> f64 {
    let dt = t_now_s - t_before_s;
    if dt.is_nan() || dt <= 0.0 {
        return 0.0;
    }
    (k_t_m_now.transform_point(p_m) - k_t_m_before.transform_point(p_m)).norm() / dt
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn obs(t_s: f64, x_mm: f64, speed: f64, near_mm: f64) -> MotionObservation {
        MotionObservation {
            t_s,
            command: Pose::from_translation(Vector3::new(x_mm, 0.0, 0.0)),
            tool_point_f: nalgebra::Point3::origin(),
            mi_speed_mm_s: speed,
            tool_to_model_mm: near_mm,
        }
    }

    #[test]
    fn follows_beyond_the_dead_band_only() {
        let p = MotionPolicy::default();
        let (s, d) = decide(&p, MotionState::Idle, &obs(0.0, 0.0, 0.0, 100.0));
        assert!(matches!(d, MotionDecision::Retarget(_)));
        let (s, d) = decide(&p, s, &obs(0.01, 0.1, 5.0, 100.0));
        assert_eq!(d, MotionDecision::Keep);
        let (_, d) = decide(&p, s, &obs(0.02, 0.5, 5.0, 100.0));
        assert!(matches!(d, MotionDecision::Retarget(c) if c.translation().x == 0.5));
    }

    #[test]
    fn a_fast_reference_near_the_model_holds_until_it_settles() {
        let p = MotionPolicy::default();
        let s = MotionState::Following {
            command: Pose::identity(),
        };
        // Fast but far from the model: follow.
        let (s, d) = decide(&p, s, &obs(0.0, 3.0, 100.0, 50.0));
        assert!(matches!(d, MotionDecision::Retarget(_)));
        // Fast and near: hold, then held while fast, and for settle_s after it calmed.
        let (s, d) = decide(&p, s, &obs(0.01, 4.0, 100.0, 10.0));
        assert_eq!(d, MotionDecision::Hold);
        let (s, d) = decide(&p, s, &obs(0.02, 5.0, 100.0, 10.0));
        assert_eq!(d, MotionDecision::Held);
        let (s, d) = decide(&p, s, &obs(0.03, 5.0, 1.0, 10.0));
        assert_eq!(d, MotionDecision::Held);
        let (s, d) = decide(&p, s, &obs(0.2, 5.0, 1.0, 10.0));
        assert_eq!(d, MotionDecision::Held);
        let (_, d) = decide(&p, s, &obs(0.33, 5.0, 1.0, 10.0));
        assert!(matches!(d, MotionDecision::Retarget(c) if c.translation().x == 5.0));
    }

    #[test]
    fn a_lost_reference_or_a_bad_policy_holds() {
        let p = MotionPolicy::default();
        let s = MotionState::Idle;
        let (_, d) = decide(&p, s, &obs(0.0, 0.0, f64::NAN, 10.0));
        assert_eq!(d, MotionDecision::Hold);
        let bad = MotionPolicy {
            retarget_mm: -1.0,
            ..p
        };
        assert_eq!(
            decide(&bad, s, &obs(0.0, 0.0, 0.0, 100.0)).1,
            MotionDecision::Hold
        );
        assert!(MotionPolicy::follow_only().is_valid());
    }

    #[test]
    fn speed_of_the_target_point() {
        let a = Pose::identity();
        let b = Pose::from_translation(Vector3::new(0.0, 3.0, 4.0));
        let p = nalgebra::Point3::new(10.0, 0.0, 0.0);
        assert!((mi_speed_mm_s(&a, 0.0, &b, 0.01, &p) - 500.0).abs() < 1e-9);
        assert_eq!(mi_speed_mm_s(&a, 0.0, &b, 0.0, &p), 0.0);
    }
}
