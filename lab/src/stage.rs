//! What the cameras of an emulated lab look at: the tool in the operator's hand, the tools
//! standing in view (the mobile mock-up's marker Mi), and the spheres mounted on the robot's
//! flange, carried where the emulated KR6 really is. The operator's steps
//! ([`crate::operator::Act`]) change it: in process through [`StandIn`], from another process
//! through [`crate::stand_in`]'s wire.
//!
//! The flange follows the trajectory the robot's controller plans, on the wall clock the
//! KukaVarProxy emulator's robot ([`crate::world::WallClockRobot`]) runs on, with the
//! repeatability offset of each set-point and the as-built kinematics: the cameras see the
//! flange where the robot physically is, not where it reports itself.

use crate::error::{LabError, Result};
use crate::operator::{Act, Operator, Step};
use crate::scenes::ToolScene;
use nalgebra::Point3;
use navtwin_core::{Joints, Pose};
use navtwin_model::kr6::Kr6;
use navtwin_sim::controller::TrajectoryHandle;
use navtwin_sim::scene::{Sphere, SphereScene};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Instant;

/// The robot as the cameras see it: the controller's trajectory on the robot's wall clock.
#[derive(Debug, Clone)]
pub struct FlangeView {
    /// The robot as built (the flange goes where its kinematics take it).
    pub physical: Arc<Kr6>,
    /// The controller's planned set-points.
    pub trajectory: TrajectoryHandle,
    /// The instant the robot's clock reads 0.
    pub start: Instant,
    /// `W_T_R`: where the robot stands.
    pub w_t_r: Pose,
}

impl FlangeView {
    /// The joints now and `W_T_F`: the set-point's joints through the as-built kinematics,
    /// plus the set-point's repeatability offset.
    pub fn now(&self) -> (Joints, Pose) {
        let s = self.trajectory.at(self.start.elapsed().as_secs_f64());
        let w_t_f = self.w_t_r * Pose::from_translation(s.offset_mm) * self.physical.fk(&s.joints);
        (s.joints, w_t_f)
    }

    /// `W_T_F` now ([`FlangeView::now`]).
    pub fn w_t_f(&self) -> Pose {
        self.now().1
    }
}

#[derive(Debug, Default)]
struct StageState {
    /// The tool in the hand and the tracker time its motion started at (set by the first
    /// frame after the step was given).
    hand: Option<(ToolScene, Option<f64>)>,
    /// Tools standing still in view.
    standing: Option<ToolScene>,
    /// Spheres mounted on the flange (F) and their radius.
    mounted: Vec<Point3<f64>>,
    radius_mm: f64,
    flange: Option<FlangeView>,
}

/// The truth of the stage at one instant (W, mm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StageTruth {
    /// The tip of the tool in the hand, if one is held.
    pub hand_tip_w: Option<Point3<f64>>,
    /// `W_T_F`, if a robot stands on the stage.
    pub w_t_f: Option<Pose>,
    /// The robot's joints, if a robot stands on the stage.
    pub joints: Option<Joints>,
}

/// The emulated lab's stage, shared between the tracker that films it and the operator
/// who changes it (cloning shares it).
#[derive(Debug, Clone, Default)]
pub struct Stage(Arc<Mutex<StageState>>);

impl Stage {
    /// An empty stage: nothing in the hand, nothing standing, no robot.
    pub fn new() -> Self {
        Self::default()
    }

    fn lock(&self) -> MutexGuard<'_, StageState> {
        // Poisoning ignored: the state is plain values, each field set whole.
        navtwin_core::sync::lock(&self.0)
    }

    /// Puts the robot on the stage.
    pub fn set_flange(&self, flange: FlangeView) {
        self.lock().flange = Some(flange);
    }

    /// Acts a step's act: a tool taken in the hand (what was on the flange taken off, as
    /// the procedures clear the volume), a tool set down to stand (it replaces what stood),
    /// spheres mounted on the flange (the volume cleared of everything else), or hand and
    /// flange cleared.
    pub fn act(&self, act: &Act) -> Result<()> {
        let valid = match act {
            Act::Hand(scene) | Act::Stand(scene) => scene.is_valid(),
            Act::OnFlange {
                spheres_f,
                radius_mm,
            } => {
                radius_mm.is_finite()
                    && *radius_mm > 0.0
                    && spheres_f.iter().all(|p| p.iter().all(|v| v.is_finite()))
            }
            Act::Clear => true,
        };
        if !valid {
            return Err(LabError::Operator(
                "a step with non-finite or empty geometry cannot be acted".into(),
            ));
        }
        let mut s = self.lock();
        match act {
            Act::Hand(scene) => {
                s.hand = Some((scene.clone(), None));
                s.mounted.clear();
            }
            Act::Stand(scene) => s.standing = Some(scene.clone()),
            Act::OnFlange {
                spheres_f,
                radius_mm,
            } => {
                s.hand = None;
                s.standing = None;
                s.mounted = spheres_f.clone();
                s.radius_mm = *radius_mm;
            }
            Act::Clear => {
                s.hand = None;
                s.mounted.clear();
            }
        }
        Ok(())
    }

    /// What is true on the stage at tracker time `t_s`.
    pub fn truth(&self, t_s: f64) -> StageTruth {
        let s = self.lock();
        let robot = s.flange.as_ref().map(FlangeView::now);
        StageTruth {
            hand_tip_w: s
                .hand
                .as_ref()
                .map(|(scene, since)| scene.tip_w(t_s - since.unwrap_or(t_s))),
            w_t_f: robot.map(|r| r.1),
            joints: robot.map(|r| r.0),
        }
    }
}

impl SphereScene for Stage {
    fn spheres_at(&self, t_s: f64, out: &mut Vec<Sphere>) {
        let mut guard = self.lock();
        let s = &mut *guard;
        if let Some((scene, since)) = &mut s.hand {
            // The hand starts the step's motion when the first frame after the step is taken.
            let t0 = *since.get_or_insert(t_s);
            scene.tool_spheres_at(t_s - t0, out);
        }
        if let Some(scene) = &s.standing {
            scene.tool_spheres_at(t_s, out);
        }
        if let Some(f) = s.flange.as_ref().filter(|_| !s.mounted.is_empty()) {
            let w_t_f = f.w_t_f();
            out.extend(s.mounted.iter().map(|p| Sphere {
                center: w_t_f.transform_point(p),
                radius_mm: s.radius_mm,
            }));
        }
    }
}

/// The stand-in operator in process: acts each step on the stage at once, as the
/// simulated hand would.
#[derive(Debug, Clone)]
pub struct StandIn(pub Stage);

impl Operator for StandIn {
    fn perform(&mut self, step: &Step) -> Result<()> {
        tracing::info!(instruction = %step.instruction, "stand-in operator");
        self.0.act(&step.act)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenes::{Motion, Tremor};
    use nalgebra::Vector3;

    fn held_at(x: f64) -> ToolScene {
        ToolScene {
            spheres_i: vec![Point3::new(0.0, 0.0, 100.0), Point3::new(30.0, 0.0, 100.0)],
            radius_mm: 4.0,
            u_t_i: Pose::from_translation(Vector3::new(0.0, 0.0, 100.0)),
            motion: Motion::Held {
                w_t_u: Pose::from_translation(Vector3::new(x, 0.0, 0.0)),
                tremor: Tremor::none(),
            },
            fixed: vec![Sphere {
                center: Point3::new(-500.0, 0.0, 0.0),
                radius_mm: 5.0,
            }],
            grip: None,
        }
    }

    #[test]
    fn the_hand_shows_its_tool_without_the_procedures_own_static_spheres() {
        let stage = Stage::new();
        let mut out = vec![];
        stage.spheres_at(0.0, &mut out);
        assert!(out.is_empty());
        stage.act(&Act::Hand(held_at(10.0))).unwrap();
        stage.spheres_at(0.5, &mut out);
        assert_eq!(out.len(), 2, "{out:?}");
        assert!((out[0].center - Point3::new(10.0, 0.0, 200.0)).norm() < 1e-9);
        let tip = stage.truth(0.6).hand_tip_w.unwrap();
        assert!((tip - Point3::new(10.0, 0.0, 0.0)).norm() < 1e-9, "{tip}");
        stage.act(&Act::Stand(held_at(-100.0))).unwrap();
        out.clear();
        stage.spheres_at(1.0, &mut out);
        assert_eq!(out.len(), 4);
        stage.act(&Act::Clear).unwrap();
        out.clear();
        stage.spheres_at(1.5, &mut out);
        assert_eq!(out.len(), 2, "the standing tool stays");
        assert!(stage.truth(1.5).hand_tip_w.is_none());
    }

    #[test]
    fn a_scene_that_cannot_be_shown_is_refused_and_changes_nothing() {
        let stage = Stage::new();
        let mut bad = held_at(0.0);
        bad.motion = Motion::Keyframes { poses: vec![] };
        assert!(stage.act(&Act::Hand(bad)).is_err());
        let mut bad = held_at(0.0);
        bad.radius_mm = f64::NAN;
        assert!(stage.act(&Act::Stand(bad)).is_err());
        assert!(
            stage
                .act(&Act::OnFlange {
                    spheres_f: vec![Point3::new(f64::INFINITY, 0.0, 0.0)],
                    radius_mm: 5.0
                })
                .is_err()
        );
        let mut out = vec![];
        stage.spheres_at(0.0, &mut out);
        assert!(out.is_empty());
    }
}
