//! The motion envelope: the limits every robot motion of a live session or a procedure is
//! checked against before it is sent, one pure rule as [`crate::motion_follow`] is. A
//! command is refused with the [`Violation`] that names the limit and its setting.
//!
//! - **Workspace box** (in M): the tool's tip at the target and at the stand-off lies in it.
//! - **Model** ([`Cuboid`]s in M, the mock-up's nominal blocks): the tip at the target lies
//!   at most `max_depth_mm` inside the model, the approach (the tool's axis from the
//!   flange at the stand-off to the tip at the target) nowhere deeper, and every pose of
//!   the path to the stand-off keeps the tool's axis `clearance_mm` from every block.
//! - **Approach**: the tool reaches the target along its own z axis from a stand-off
//!   `standoff_mm` back (PTP to the stand-off, LIN in), its axis within `max_tilt_deg` of the
//!   model's inward normal.
//! - **Step**: a command moves the tool's tip at most `max_step_mm`; following the moving
//!   model moves it at most `follow_bound_mm` from where the confirmed target first put it.
//! - **Speed**: the distance the robot can travel before a lost heartbeat or a stop halts
//!   it, `v · (heartbeat timeout + braking time)`, stays below `max_stop_distance_mm` — the
//!   separation-distance form `S = K · T` of ISO 13855:2010 §5 (speed times the time to
//!   stop); `v` is the controller's top tool speed at its override, and in T1 at most
//!   250 mm/s (ISO 10218-1:2011 §5.7.3, the reduced speed of manual mode). The controller's
//!   mode and override are checked against the allowed ones; an in-process simulated robot
//!   (nobody beside it) is checked for its mode and override only.
//!
//! The envelope cannot be switched off: every limit is a finite, positive number, and
//! settings that are not are refused by [`Envelope::new`].

use crate::error::{CoreError, Result};
use crate::pose::Pose;
use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

/// The top tool speed ISO 10218-1:2011 §5.7.3 allows in reduced-speed (T1) mode (mm/s).
pub const T1_SPEED_LIMIT_MM_S: f64 = 250.0;

/// A solid axis-aligned box of the model (in M, mm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cuboid {
    /// Centre (mm).
    pub center: Point3<f64>,
    /// Half extents (mm, ≥ 0).
    pub half_extents: Vector3<f64>,
}

impl Cuboid {
    /// Signed distance of a point from the box (mm): positive outside, negative inside
    /// (minus the distance to the nearest face).
    pub fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        let d = (p - self.center).abs() - self.half_extents;
        let outside = d.map(|v| v.max(0.0)).norm();
        let inside = d.max().min(0.0);
        outside + inside
    }
}

/// A controller's operating mode (KUKA `$MODE_OP`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OperatingMode {
    /// Manual reduced velocity (≤ 250 mm/s at the tool).
    T1,
    /// Manual high velocity.
    T2,
    /// Automatic.
    Aut,
    /// Automatic external.
    Ext,
    /// A simulated robot (no controller).
    Simulated,
}

impl std::fmt::Display for OperatingMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::T1 => "T1",
            Self::T2 => "T2",
            Self::Aut => "AUT",
            Self::Ext => "EXT",
            Self::Simulated => "simulated",
        })
    }
}

/// What the controller reports about its speed: mode and override.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ControllerSpeed {
    /// `$MODE_OP`.
    pub mode: OperatingMode,
    /// `$OV_PRO` (%, 0–100).
    pub override_percent: f64,
}

/// The envelope's limits (`[envelope]` of a live configuration; lengths in mm, in M).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvelopeSettings {
    /// The workspace box's lower corner in M (mm).
    pub box_min_mm: [f64; 3],
    /// Its upper corner in M (mm).
    pub box_max_mm: [f64; 3],
    /// How deep the tool's tip may be inside the model at a target (mm; 0: touching).
    pub max_depth_mm: f64,
    /// Clearance of the tool's axis from every block on the way to the stand-off (mm).
    pub clearance_mm: f64,
    /// The stand-off: the approach starts this far back along the tool's axis (mm).
    pub standoff_mm: f64,
    /// Largest angle between the tool's axis and the model's inward normal (degrees).
    pub max_tilt_deg: f64,
    /// The model's outward normal in M (the side the tool comes from; unit length not needed).
    pub model_normal: [f64; 3],
    /// Largest move of the tool's tip in one command (mm).
    pub max_step_mm: f64,
    /// Largest move of the tip while following the model from the confirmed target (mm).
    pub follow_bound_mm: f64,
    /// Largest distance the robot may travel before a stop halts it (mm).
    pub max_stop_distance_mm: f64,
    /// The controller stops a motion when the heartbeat has been silent this long (ms).
    pub heartbeat_timeout_ms: f64,
    /// The controller's braking time from full speed (ms).
    pub braking_ms: f64,
    /// The robot's top tool speed at 100 % override (mm/s).
    pub full_speed_mm_s: f64,
    /// Largest override the session moves at (%).
    pub max_override_percent: f64,
    /// Operating modes the session moves in.
    pub allowed_modes: Vec<OperatingMode>,
}

impl Default for EnvelopeSettings {
    /// The mock-up's blocks (x, y ∈ [0, 100], z ∈ [−40, 30]) plus 100 mm on every side but
    /// below (the table: 10 mm); the tip touching the model at most; 5 mm clearance and a
    /// 10 mm stand-off (the hold distance of `motion_follow` is three stand-offs); 30° of
    /// tilt; 300 mm a command (the robot registration's cuboid is 219 × 145 × 232 mm); 5 mm
    /// of following; 100 mm to stop, with the 200 ms heartbeat of the KRL program, 100 ms
    /// of braking and the KR6's 2 m/s top speed (KUKA's data sheet, rounded) — so 33 % of
    /// override at most in T2 or AUT, any override in T1. Every mode, any override: the
    /// speed bound is what limits them; `config/live-lab.toml` sets T1 and 30 %.
    fn default() -> Self {
        Self {
            box_min_mm: [-100.0, -100.0, -50.0],
            box_max_mm: [200.0, 200.0, 130.0],
            max_depth_mm: 0.0,
            clearance_mm: 5.0,
            standoff_mm: 10.0,
            max_tilt_deg: 30.0,
            model_normal: [0.0, 0.0, 1.0],
            max_step_mm: 300.0,
            follow_bound_mm: 5.0,
            max_stop_distance_mm: 100.0,
            heartbeat_timeout_ms: 200.0,
            braking_ms: 100.0,
            full_speed_mm_s: 2000.0,
            max_override_percent: 100.0,
            allowed_modes: vec![
                OperatingMode::T1,
                OperatingMode::T2,
                OperatingMode::Aut,
                OperatingMode::Ext,
                OperatingMode::Simulated,
            ],
        }
    }
}

/// Why a motion is refused: the limit it breaks, with the numbers and the setting's name.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Violation {
    /// A pose that is not a number.
    #[error("envelope: the {what} is not a finite pose")]
    NotFinite {
        /// Which pose.
        what: &'static str,
    },
    /// A point outside the workspace box.
    #[error(
        "envelope: the tool's tip at the {what} is outside the workspace box: {axis} = {value_mm:.1} mm, allowed {min_mm:.1} to {max_mm:.1} (envelope.box_min_mm / box_max_mm)"
    )]
    OutsideBox {
        /// Which point (target, stand-off).
        what: &'static str,
        /// The axis of M (x, y, z).
        axis: char,
        /// Its coordinate (mm).
        value_mm: f64,
        /// The box's lower bound (mm).
        min_mm: f64,
        /// Its upper bound (mm).
        max_mm: f64,
    },
    /// The tool inside the model.
    #[error(
        "envelope: the tool's {what} would be {depth_mm:.1} mm inside the model (envelope.max_depth_mm = {max_mm})"
    )]
    InsideModel {
        /// Which part (the tip at the target, the approach).
        what: &'static str,
        /// How deep (mm).
        depth_mm: f64,
        /// The limit (mm).
        max_mm: f64,
    },
    /// The path to the stand-off passes too close to the model.
    #[error(
        "envelope: the path to the stand-off passes {distance_mm:.1} mm from the model (envelope.clearance_mm = {min_mm})"
    )]
    Clearance {
        /// The closest approach (mm; negative: through it).
        distance_mm: f64,
        /// The limit (mm).
        min_mm: f64,
    },
    /// The tool's axis too far from the model's normal.
    #[error(
        "envelope: the tool's axis is {tilt_deg:.1}° from the model's normal (envelope.max_tilt_deg = {max_deg})"
    )]
    Tilt {
        /// The angle (degrees).
        tilt_deg: f64,
        /// The limit (degrees).
        max_deg: f64,
    },
    /// One command moves the tip too far.
    #[error(
        "envelope: the command moves the tool's tip {distance_mm:.1} mm (envelope.max_step_mm = {max_mm})"
    )]
    Step {
        /// The move (mm).
        distance_mm: f64,
        /// The limit (mm).
        max_mm: f64,
    },
    /// Following the model moved the tip too far from the confirmed target.
    #[error(
        "envelope: following the model would move the tool's tip {distance_mm:.1} mm from the confirmed target (envelope.follow_bound_mm = {max_mm})"
    )]
    FollowBound {
        /// The move from the confirmed target (mm).
        distance_mm: f64,
        /// The limit (mm).
        max_mm: f64,
    },
    /// The controller's mode is not allowed.
    #[error("envelope: the controller is in {mode}, allowed: {allowed} (envelope.allowed_modes)")]
    Mode {
        /// `$MODE_OP`.
        mode: OperatingMode,
        /// The allowed modes, listed.
        allowed: String,
    },
    /// The controller's override is above the limit.
    #[error(
        "envelope: the override is {percent:.0} % (envelope.max_override_percent = {max_percent}): lower it on the pendant"
    )]
    Override {
        /// `$OV_PRO` (%).
        percent: f64,
        /// The limit (%).
        max_percent: f64,
    },
    /// The robot could travel too far before a stop halts it.
    #[error(
        "envelope: at {speed_mm_s:.0} mm/s the robot travels {distance_mm:.0} mm before a stop halts it (envelope.max_stop_distance_mm = {max_mm}): lower the override to {override_percent:.0} % or less"
    )]
    StopDistance {
        /// The top speed at this mode and override (mm/s).
        speed_mm_s: f64,
        /// The distance before a stop (mm).
        distance_mm: f64,
        /// The limit (mm).
        max_mm: f64,
        /// The largest override that keeps the limit (%).
        override_percent: f64,
    },
}

/// A tool pose as the envelope sees it: the flange point and the tip point (in M).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToolAxis {
    /// The flange's origin (mm).
    pub flange: Point3<f64>,
    /// The tool's tip (mm).
    pub tip: Point3<f64>,
}

impl ToolAxis {
    /// The axis of a tool `tool_length_mm` long whose tip pose in M is `m_t_tool` (the tool's
    /// z axis points from the flange to the tip).
    pub fn of(m_t_tool: &Pose, tool_length_mm: f64) -> Self {
        let tip = Point3::from(m_t_tool.translation());
        let z = m_t_tool.rotation_matrix().column(2).into_owned();
        Self {
            flange: tip - z * tool_length_mm,
            tip,
        }
    }
}

/// How a target is approached: the tool's pose at the stand-off, then at the target (M).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Approach {
    /// `M_T_tool` at the stand-off (PTP there).
    pub standoff: Pose,
    /// `M_T_tool` at the target (LIN in).
    pub target: Pose,
}

/// The envelope over a model: validated limits and the model's blocks.
#[derive(Debug, Clone, PartialEq)]
pub struct Envelope {
    settings: EnvelopeSettings,
    model: Vec<Cuboid>,
    tool_length_mm: f64,
    normal: Vector3<f64>,
}

/// Steps of the golden-section search along a segment: the bracket shrinks to 0.618⁴⁰ ≈
/// 4·10⁻⁹ of the segment, well under a micrometre for any segment in the box.
const SEARCH_STEPS: usize = 40;

impl Envelope {
    /// The envelope with these limits over these blocks for a tool `tool_length_mm` long.
    /// Refuses limits that are not finite and positive (≥ 0 for the depth), an empty box, a
    /// zero normal, an override outside 0–100 % and no allowed mode: the envelope cannot be
    /// switched off.
    pub fn new(
        settings: EnvelopeSettings,
        model: Vec<Cuboid>,
        tool_length_mm: f64,
    ) -> Result<Self> {
        let s = &settings;
        let positive = [
            ("clearance_mm", s.clearance_mm),
            ("standoff_mm", s.standoff_mm),
            ("max_tilt_deg", s.max_tilt_deg),
            ("max_step_mm", s.max_step_mm),
            ("follow_bound_mm", s.follow_bound_mm),
            ("max_stop_distance_mm", s.max_stop_distance_mm),
            ("heartbeat_timeout_ms", s.heartbeat_timeout_ms),
            ("braking_ms", s.braking_ms),
            ("full_speed_mm_s", s.full_speed_mm_s),
            ("max_override_percent", s.max_override_percent),
        ];
        if let Some((name, v)) = positive
            .iter()
            .find(|(_, v)| !crate::finite::is_positive(*v))
        {
            return Err(CoreError::InvalidSetting(format!(
                "envelope.{name} must be a finite number > 0 (the envelope cannot be switched off), got {v}"
            )));
        }
        if !crate::finite::is_non_negative(s.max_depth_mm) {
            return Err(CoreError::InvalidSetting(format!(
                "envelope.max_depth_mm must be a finite number ≥ 0, got {}",
                s.max_depth_mm
            )));
        }
        // The stand-off of a target as deep as allowed must keep the path's clearance.
        if s.standoff_mm < s.max_depth_mm + s.clearance_mm {
            return Err(CoreError::InvalidSetting(format!(
                "envelope.standoff_mm = {} must be at least max_depth_mm + clearance_mm = {}: the stand-off of a target that deep would be closer to the model than the clearance",
                s.standoff_mm,
                s.max_depth_mm + s.clearance_mm
            )));
        }
        if s.max_override_percent > 100.0 || s.max_tilt_deg > 90.0 {
            return Err(CoreError::InvalidSetting(format!(
                "envelope.max_override_percent must be at most 100 and envelope.max_tilt_deg at most 90, got {} and {}",
                s.max_override_percent, s.max_tilt_deg
            )));
        }
        let boxed = (0..3).all(|i| {
            s.box_min_mm[i].is_finite()
                && s.box_max_mm[i].is_finite()
                && s.box_min_mm[i] < s.box_max_mm[i]
        });
        if !boxed {
            return Err(CoreError::InvalidSetting(format!(
                "envelope.box_min_mm must lie below envelope.box_max_mm on every axis, finite, got {:?} and {:?}",
                s.box_min_mm, s.box_max_mm
            )));
        }
        let normal = Vector3::from(s.model_normal);
        if !(normal.iter().all(|v| v.is_finite()) && normal.norm() > 1e-9) {
            return Err(CoreError::InvalidSetting(format!(
                "envelope.model_normal must be a finite, non-zero vector, got {:?}",
                s.model_normal
            )));
        }
        if s.allowed_modes.is_empty() {
            return Err(CoreError::InvalidSetting(
                "envelope.allowed_modes must name at least one mode".into(),
            ));
        }
        let solid = model.iter().all(|c| {
            c.center
                .iter()
                .chain(c.half_extents.iter())
                .all(|v| v.is_finite())
                && c.half_extents.iter().all(|v| *v >= 0.0)
        });
        if !solid {
            return Err(CoreError::InvalidSetting(
                "envelope: a block of the model has a non-finite centre or a negative extent"
                    .into(),
            ));
        }
        crate::finite::positive("the tool's length (mm)", tool_length_mm)?;
        Ok(Self {
            normal: normal.normalize(),
            settings,
            model,
            tool_length_mm,
        })
    }

    /// The limits.
    pub fn settings(&self) -> &EnvelopeSettings {
        &self.settings
    }

    /// The model's blocks (M).
    pub fn model(&self) -> &[Cuboid] {
        &self.model
    }

    /// The tool's axis at a tool pose in M.
    pub fn axis(&self, m_t_tool: &Pose) -> ToolAxis {
        ToolAxis::of(m_t_tool, self.tool_length_mm)
    }

    /// The approach to a target (`M_T_tool` at the target): the box, the depth of the tip
    /// and of the approach, and the tilt, checked in that order.
    pub fn approach(&self, m_t_target: &Pose) -> std::result::Result<Approach, Violation> {
        if !finite_pose(m_t_target) {
            return Err(Violation::NotFinite { what: "target" });
        }
        let s = &self.settings;
        let z = m_t_target.rotation_matrix().column(2).into_owned();
        let standoff = Pose::from_translation(-z * s.standoff_mm) * *m_t_target;
        let target = self.axis(m_t_target);
        self.in_box("target", &target.tip)?;
        self.in_box("stand-off", &Point3::from(standoff.translation()))?;
        let tip_depth = -self.signed_distance(&target.tip);
        if tip_depth > s.max_depth_mm {
            return Err(Violation::InsideModel {
                what: "tip at the target",
                depth_mm: tip_depth,
                max_mm: s.max_depth_mm,
            });
        }
        // The approach sweeps the tool's axis from the flange at the stand-off to the tip
        // at the target: one segment, the tool moving along its own axis.
        let sweep = ToolAxis {
            flange: self.axis(&standoff).flange,
            tip: target.tip,
        };
        self.check_sweep(&sweep)?;
        let tilt = z.angle(&-self.normal).to_degrees();
        if tilt.is_nan() || tilt > s.max_tilt_deg {
            return Err(Violation::Tilt {
                tilt_deg: tilt,
                max_deg: s.max_tilt_deg,
            });
        }
        Ok(Approach {
            standoff,
            target: *m_t_target,
        })
    }

    /// A move along the tool's own axis (the way in, a back-out), as the segment its axis
    /// sweeps: nowhere deeper in the model than `max_depth_mm`.
    pub fn check_sweep(&self, sweep: &ToolAxis) -> std::result::Result<(), Violation> {
        let depth = -self.closest(sweep);
        if depth > self.settings.max_depth_mm + 1e-9 {
            return Err(Violation::InsideModel {
                what: "axis on the approach",
                depth_mm: depth,
                max_mm: self.settings.max_depth_mm,
            });
        }
        Ok(())
    }

    /// The path to the stand-off, as the tool's axis at poses along it (M; dense enough
    /// that the tip moves at most a clearance between two): each keeps `clearance_mm` from
    /// every block.
    pub fn check_path(&self, path: &[ToolAxis]) -> std::result::Result<(), Violation> {
        let s = &self.settings;
        for axis in path {
            if !axis
                .flange
                .iter()
                .chain(axis.tip.iter())
                .all(|v| v.is_finite())
            {
                return Err(Violation::NotFinite { what: "path" });
            }
            let d = self.closest(axis);
            if d < s.clearance_mm {
                return Err(Violation::Clearance {
                    distance_mm: d,
                    min_mm: s.clearance_mm,
                });
            }
        }
        Ok(())
    }

    /// One command's move of the tip, from `from` to `to` (mm, M or any frame).
    pub fn check_step(
        &self,
        from: &Point3<f64>,
        to: &Point3<f64>,
    ) -> std::result::Result<(), Violation> {
        let d = (to - from).norm();
        if d.is_nan() || d > self.settings.max_step_mm {
            return Err(Violation::Step {
                distance_mm: d,
                max_mm: self.settings.max_step_mm,
            });
        }
        Ok(())
    }

    /// A followed target's tip against where the confirmed target first put it (mm).
    pub fn check_follow(
        &self,
        confirmed: &Point3<f64>,
        now: &Point3<f64>,
    ) -> std::result::Result<(), Violation> {
        let d = (now - confirmed).norm();
        if d.is_nan() || d > self.settings.follow_bound_mm {
            return Err(Violation::FollowBound {
                distance_mm: d,
                max_mm: self.settings.follow_bound_mm,
            });
        }
        Ok(())
    }

    /// The controller's mode and override, and the stop distance at them.
    pub fn check_speed(&self, c: &ControllerSpeed) -> std::result::Result<(), Violation> {
        let s = &self.settings;
        if !s.allowed_modes.contains(&c.mode) {
            let allowed = s
                .allowed_modes
                .iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join(", ");
            return Err(Violation::Mode {
                mode: c.mode,
                allowed,
            });
        }
        if !(c.override_percent.is_finite() && c.override_percent <= s.max_override_percent) {
            return Err(Violation::Override {
                percent: c.override_percent,
                max_percent: s.max_override_percent,
            });
        }
        // An in-process simulation has nobody beside it and no heartbeat: its speed is not
        // bounded (the emulated controller of the lab in a box reports T1 and is).
        if c.mode == OperatingMode::Simulated {
            return Ok(());
        }
        let stop_s = (s.heartbeat_timeout_ms + s.braking_ms) / 1000.0;
        let speed = self.top_speed_mm_s(c);
        let distance = speed * stop_s;
        if distance > s.max_stop_distance_mm {
            let cap = s.max_stop_distance_mm / stop_s;
            return Err(Violation::StopDistance {
                speed_mm_s: speed,
                distance_mm: distance,
                max_mm: s.max_stop_distance_mm,
                override_percent: (100.0 * cap / s.full_speed_mm_s).floor(),
            });
        }
        Ok(())
    }

    /// The robot's top tool speed at a mode and override (mm/s): the full speed scaled by
    /// the override, at most [`T1_SPEED_LIMIT_MM_S`] in T1.
    pub fn top_speed_mm_s(&self, c: &ControllerSpeed) -> f64 {
        let v = self.settings.full_speed_mm_s * c.override_percent.clamp(0.0, 100.0) / 100.0;
        match c.mode {
            OperatingMode::T1 => v.min(T1_SPEED_LIMIT_MM_S),
            _ => v,
        }
    }

    fn in_box(&self, what: &'static str, p: &Point3<f64>) -> std::result::Result<(), Violation> {
        let s = &self.settings;
        for (i, axis) in ['x', 'y', 'z'].into_iter().enumerate() {
            if !(s.box_min_mm[i]..=s.box_max_mm[i]).contains(&p[i]) {
                return Err(Violation::OutsideBox {
                    what,
                    axis,
                    value_mm: p[i],
                    min_mm: s.box_min_mm[i],
                    max_mm: s.box_max_mm[i],
                });
            }
        }
        Ok(())
    }

    /// Signed distance of a point from the model (mm; infinite without blocks).
    pub fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        self.model
            .iter()
            .map(|c| c.signed_distance(p))
            .fold(f64::INFINITY, f64::min)
    }

    /// The least signed distance of a segment from the model (mm): per block, the signed
    /// distance of a box is convex, so along a segment it has one minimum, found by
    /// golden-section search ([`Cuboid::closest_on`]). The block nearest by a lower bound
    /// of its distance ([`Cuboid::bound_on`]) is searched first, and a block whose bound is
    /// not below the least distance found so far is not searched: it cannot lower it.
    /// Every value the search returns is a signed distance at a point of the segment, so it
    /// is at least the bound, and the minimum over the blocks is the same, to the last bit,
    /// as searching every block (the tests compare the two).
    fn closest(&self, axis: &ToolAxis) -> f64 {
        // A bound that is not a number (a segment or block beyond f64's range) never skips.
        let bound = |c: &Cuboid| {
            let b = c.bound_on(axis);
            if b.is_nan() { f64::NEG_INFINITY } else { b }
        };
        let nearest = self
            .model
            .iter()
            .enumerate()
            .map(|(i, c)| (bound(c), i))
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, i)| i);
        let Some(nearest) = nearest else {
            return f64::INFINITY;
        };
        let mut best = self.model[nearest].closest_on(axis);
        for (i, c) in self.model.iter().enumerate() {
            // The bound's rounding is < 10⁻¹² mm for blocks and segments in the robot's
            // reach; the margin is a thousand times that.
            if i != nearest && bound(c) - BOUND_MARGIN_MM < best {
                best = best.min(c.closest_on(axis));
            }
        }
        best
    }
}

/// What [`Envelope::closest`] keeps between a block's distance bound and the least distance
/// found, against the bound's rounding (mm).
const BOUND_MARGIN_MM: f64 = 1e-9;

impl Cuboid {
    /// The least signed distance of a segment from this box (mm), by golden-section search
    /// on the convex signed distance along it (Kiefer 1953), with its two ends.
    fn closest_on(&self, axis: &ToolAxis) -> f64 {
        let at = |t: f64| self.signed_distance(&(axis.flange + (axis.tip - axis.flange) * t));
        let (mut a, mut b) = (0.0, 1.0);
        let g = (5f64.sqrt() - 1.0) / 2.0;
        for _ in 0..SEARCH_STEPS {
            let (x1, x2) = (b - g * (b - a), a + g * (b - a));
            if at(x1) <= at(x2) {
                b = x2;
            } else {
                a = x1;
            }
        }
        at((a + b) / 2.0).min(at(0.0)).min(at(1.0))
    }

    /// A lower bound of the signed distance of every point of a segment from this box
    /// (mm): the segment's distance from the centre less the half diagonal. Outside, the
    /// box lies in the ball of that radius; inside, minus the depth −min(hᵢ − |qᵢ − cᵢ|) is
    /// at least |q − c| − |h|, since |a + d| − |a| ≥ min dᵢ for non-negative a and d.
    fn bound_on(&self, axis: &ToolAxis) -> f64 {
        let along = axis.tip - axis.flange;
        let to_centre = self.center - axis.flange;
        let len2 = along.norm_squared();
        let t = if len2 > 0.0 {
            (to_centre.dot(&along) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (to_centre - along * t).norm() - self.half_extents.norm()
    }
}

fn finite_pose(p: &Pose) -> bool {
    p.to_matrix4().iter().all(|v| v.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, Vector3};
    use proptest::prelude::*;
    use rand::RngExt;

    /// A 100 × 100 × 40 mm base under z = 0 and one 10 mm tower 20 mm high at (50, 50).
    fn model() -> Vec<Cuboid> {
        vec![
            Cuboid {
                center: Point3::new(50.0, 50.0, -20.0),
                half_extents: Vector3::new(50.0, 50.0, 20.0),
            },
            Cuboid {
                center: Point3::new(50.0, 50.0, 10.0),
                half_extents: Vector3::new(5.0, 5.0, 10.0),
            },
        ]
    }

    fn envelope() -> Envelope {
        Envelope::new(EnvelopeSettings::default(), model(), 100.0).unwrap()
    }

    /// The tool pointing down (its z along −z of M) with its tip at `p`.
    fn down_at(p: [f64; 3]) -> Pose {
        Pose::from_parts(
            Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI),
            Vector3::from(p),
        )
    }

    #[test]
    fn a_target_on_the_tower_top_is_approached_from_above() {
        let a = envelope().approach(&down_at([50.0, 50.0, 20.0])).unwrap();
        let s = a.standoff.translation();
        assert!((s - Vector3::new(50.0, 50.0, 30.0)).norm() < 1e-9, "{s}");
    }

    #[test]
    fn each_limit_refuses_with_its_name() {
        let e = envelope();
        let inside = e.approach(&down_at([50.0, 50.0, 15.0])).unwrap_err();
        assert!(
            matches!(inside, Violation::InsideModel { depth_mm, .. } if (depth_mm - 5.0).abs() < 1e-9)
        );
        assert!(inside.to_string().contains("envelope.max_depth_mm"));
        let far = e.approach(&down_at([50.0, 50.0, 520.0])).unwrap_err();
        assert!(
            matches!(far, Violation::OutsideBox { axis: 'z', .. }),
            "{far}"
        );
        assert!(far.to_string().contains("envelope.box_min_mm / box_max_mm"));
        // Pointing up, high enough that its axis stays out of the model: the tilt refuses.
        let up = Pose::from_translation(Vector3::new(20.0, 20.0, 120.0));
        let tilt = e.approach(&up).unwrap_err();
        assert!(
            matches!(tilt, Violation::Tilt { tilt_deg, .. } if (tilt_deg - 180.0).abs() < 1e-6),
            "{tilt}"
        );
        let side = e.approach(&down_at([250.0, 50.0, 5.0])).unwrap_err();
        assert!(matches!(side, Violation::OutsideBox { axis: 'x', .. }));
        // Tilted 25° (within the limit) on the floor beside the tower, coming from its
        // side: its axis on the approach runs through the tower.
        let tilted = Pose::from_parts(
            Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI + 0.436),
            Vector3::new(40.0, 50.0, 0.0),
        );
        let through = e.approach(&tilted).unwrap_err();
        assert!(
            matches!(
                through,
                Violation::InsideModel {
                    what: "axis on the approach",
                    ..
                }
            ),
            "{through}"
        );
    }

    #[test]
    fn the_path_keeps_its_clearance() {
        let e = envelope();
        let high = e.axis(&down_at([20.0, 20.0, 60.0]));
        let low = e.axis(&down_at([45.0, 50.0, 22.0]));
        assert_eq!(e.check_path(&[high]), Ok(()));
        let err = e.check_path(&[high, low]).unwrap_err();
        assert!(
            matches!(err, Violation::Clearance { distance_mm, .. } if (distance_mm - 2.0).abs() < 1e-6),
            "{err}"
        );
    }

    #[test]
    fn steps_and_following_are_bounded() {
        let e = envelope();
        let o = Point3::origin();
        assert!(e.check_step(&o, &Point3::new(0.0, 0.0, 299.0)).is_ok());
        assert!(matches!(
            e.check_step(&o, &Point3::new(0.0, 0.0, 500.0)),
            Err(Violation::Step { .. })
        ));
        assert!(e.check_follow(&o, &Point3::new(3.0, 4.0, 0.0)).is_ok());
        assert!(matches!(
            e.check_follow(&o, &Point3::new(3.0, 4.1, 0.0)),
            Err(Violation::FollowBound { .. })
        ));
        assert!(matches!(
            e.check_step(&o, &Point3::new(f64::NAN, 0.0, 0.0)),
            Err(Violation::Step { .. })
        ));
    }

    #[test]
    fn the_speed_bound_caps_the_override() {
        let e = envelope();
        // 2 m/s × 0.3 s = 600 mm at 100 %: too far; 100 mm needs ≤ 16 % of override.
        let full = ControllerSpeed {
            mode: OperatingMode::Aut,
            override_percent: 100.0,
        };
        let err = e.check_speed(&full).unwrap_err();
        assert!(
            matches!(err, Violation::StopDistance { override_percent, .. } if override_percent == 16.0),
            "{err}"
        );
        let slow = ControllerSpeed {
            override_percent: 16.0,
            ..full
        };
        assert_eq!(e.check_speed(&slow), Ok(()));
        // T1 caps the tool at 250 mm/s: 75 mm before a stop at any override.
        let t1 = ControllerSpeed {
            mode: OperatingMode::T1,
            override_percent: 100.0,
        };
        assert_eq!(e.check_speed(&t1), Ok(()));
        let live = Envelope::new(
            EnvelopeSettings {
                max_override_percent: 30.0,
                allowed_modes: vec![OperatingMode::T1],
                ..EnvelopeSettings::default()
            },
            model(),
            100.0,
        )
        .unwrap();
        assert!(matches!(
            live.check_speed(&t1),
            Err(Violation::Override { .. })
        ));
        assert!(matches!(
            live.check_speed(&slow),
            Err(Violation::Mode { .. })
        ));
    }

    #[test]
    fn the_envelope_cannot_be_switched_off() {
        for bad in [
            EnvelopeSettings {
                clearance_mm: 0.0,
                ..EnvelopeSettings::default()
            },
            EnvelopeSettings {
                max_step_mm: f64::INFINITY,
                ..EnvelopeSettings::default()
            },
            EnvelopeSettings {
                follow_bound_mm: f64::NAN,
                ..EnvelopeSettings::default()
            },
            EnvelopeSettings {
                box_min_mm: [0.0, 0.0, 10.0],
                box_max_mm: [1.0, 1.0, 5.0],
                ..EnvelopeSettings::default()
            },
            EnvelopeSettings {
                max_depth_mm: 6.0,
                ..EnvelopeSettings::default()
            },
            EnvelopeSettings {
                allowed_modes: vec![],
                ..EnvelopeSettings::default()
            },
            EnvelopeSettings {
                max_override_percent: 150.0,
                ..EnvelopeSettings::default()
            },
        ] {
            assert!(Envelope::new(bad, model(), 100.0).is_err());
        }
    }

    fn any_pose() -> impl Strategy<Value = Pose> {
        let coord = prop_oneof![
            -1e3..1e3f64,
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(1e300),
            -150.0..250.0f64,
        ];
        (
            [coord.clone(), coord.clone(), coord],
            [-4.0..4.0f64, -4.0..4.0f64, -4.0..4.0f64],
        )
            .prop_map(|(t, r)| Pose::from_parts(Rotation3::new(Vector3::from(r)), Vector3::from(t)))
    }

    /// The mock-up as the envelope meets it: a 170 × 170 × 20 mm base under z = 0 and a
    /// 10 × 10 mm tower under each of the 36 fiducials of Table 6.1, up to its top.
    fn mockup_model() -> Vec<Cuboid> {
        let mut blocks = vec![Cuboid {
            center: Point3::new(85.0, 85.0, -10.0),
            half_extents: Vector3::new(85.0, 85.0, 10.0),
        }];
        blocks.extend(crate::mockup::fiducials().iter().map(|f| Cuboid {
            center: Point3::new(f.x, f.y, f.z / 2.0),
            half_extents: Vector3::new(5.0, 5.0, f.z.abs() / 2.0),
        }));
        blocks
    }

    /// What `closest` computed before blocks were skipped: every block searched.
    fn closest_of_every_block(model: &[Cuboid], axis: &ToolAxis) -> f64 {
        model
            .iter()
            .map(|c| c.closest_on(axis))
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn skipping_blocks_by_their_bound_changes_no_bit() {
        let model = mockup_model();
        let env = Envelope::new(EnvelopeSettings::default(), model.clone(), 100.0).unwrap();
        let mut rng = crate::seeded::seeded(32);
        let point = |rng: &mut crate::seeded::SeededRng| {
            Point3::new(
                rng.random_range(-60.0..230.0),
                rng.random_range(-60.0..230.0),
                rng.random_range(-40.0..260.0),
            )
        };
        let mut skipped_some = 0;
        for i in 0..20_000 {
            let flange = point(&mut rng);
            // Long and short segments, some ending on a fiducial, one of no length.
            let tip = match i % 4 {
                0 => {
                    model[1 + i % 36].center
                        + Vector3::new(0.0, 0.0, model[1 + i % 36].half_extents.z)
                }
                1 => flange,
                _ => point(&mut rng),
            };
            let axis = ToolAxis { flange, tip };
            let want = closest_of_every_block(&model, &axis);
            assert_eq!(env.closest(&axis).to_bits(), want.to_bits(), "{axis:?}");
            for c in &model {
                assert!(
                    c.bound_on(&axis) <= c.closest_on(&axis) + 1e-12,
                    "{c:?} {axis:?}"
                );
            }
            skipped_some += usize::from(
                model
                    .iter()
                    .any(|c| c.bound_on(&axis) - BOUND_MARGIN_MM >= want),
            );
        }
        // The bound does skip blocks (else this test would compare a search with itself).
        assert!(skipped_some > 15_000, "{skipped_some}");
    }

    #[test]
    fn a_nan_bound_never_skips_a_block() {
        let mut model = mockup_model();
        model.push(Cuboid {
            center: Point3::new(f64::MAX, 0.0, 0.0),
            half_extents: Vector3::new(f64::MAX, 1.0, 1.0),
        });
        let env = Envelope {
            settings: EnvelopeSettings::default(),
            model: model.clone(),
            tool_length_mm: 100.0,
            normal: Vector3::z(),
        };
        let axis = ToolAxis {
            flange: Point3::new(50.0, 50.0, 100.0),
            tip: Point3::new(50.0, 50.0, 30.0),
        };
        assert!(model.last().unwrap().bound_on(&axis).is_nan());
        assert_eq!(
            env.closest(&axis).to_bits(),
            closest_of_every_block(&model, &axis).to_bits()
        );
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(20_000))]
        /// Whatever target is asked, an accepted approach ends in the box, at most touching
        /// the model, within the tilt, and its stand-off is in the box and clear of the model.
        #[test]
        fn an_accepted_approach_lies_in_the_envelope(target in any_pose()) {
            let e = envelope();
            if let Ok(a) = e.approach(&target) {
                let s = e.settings();
                let tip = Point3::from(a.target.translation());
                let off = Point3::from(a.standoff.translation());
                for p in [tip, off] {
                    for i in 0..3 {
                        prop_assert!(p[i] >= s.box_min_mm[i] && p[i] <= s.box_max_mm[i]);
                    }
                }
                prop_assert!(e.signed_distance(&tip) >= -s.max_depth_mm - 1e-9);
                let z = a.target.rotation_matrix().column(2).into_owned();
                prop_assert!(z.angle(&-Vector3::z()).to_degrees() <= s.max_tilt_deg + 1e-9);
                // Every point of the approach's sweep, sampled, is outside the model.
                let sweep = (e.axis(&a.standoff).flange, tip);
                for k in 0..=200 {
                    let p = sweep.0 + (sweep.1 - sweep.0) * (k as f64 / 200.0);
                    prop_assert!(e.signed_distance(&p) >= -s.max_depth_mm - 1e-6);
                }
            }
        }
    }
}
