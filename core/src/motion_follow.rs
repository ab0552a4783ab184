//! What navigation does when the reference (the patient, here the mock-up and its marker
//! Mi) moves: **follow** or **hold**, one decision per tracker frame, over a short window of
//! the reference's newest poses. The rule is a dead-band follower with a speed gate, the
//! classic scheme of reference-marker motion compensation in navigated robotics (e.g.
//! Lavallée et al. 1996, "Image-guided operating robot: a clinical application in
//! stereotactic neurosurgery"; the thresholds are the twin's, on [`MotionPolicy::default`]):
//!
//! - **hold** when the model moves faster than `hold_speed_mm_s` at the tool's point while
//!   the tool is within `hold_distance_mm` of the model: stop, send nothing, stay held until
//!   the model has been slower than the limit for `settle_s` ([`MotionDecision::Settled`]);
//! - otherwise **follow**: when the command computed from the window's mean reference pose
//!   has moved from the one the robot is executing, re-target; else keep going. "Moved" is a
//!   test on the window's mean, not a fixed band: the tool's point moved more than
//!   `retarget_sigmas` standard errors of the difference of two window means (√2 times the
//!   standard error of one, [`ReferenceWindow::mean_error_at`], which grows with the
//!   target's lever from the reference), and more than `retarget_mm`; or the tool turned
//!   more than `retarget_rad`.
//!
//! The command and the speed come from the window ([`ReferenceWindow`]), not from one frame:
//! a frame's `K_T_Mi` moves the mock-up's corners by ~0.1 mm (1σ), so a frame-to-frame speed
//! at 100 Hz has ~14 mm/s of noise, as much as a slow nudge; the means of the window's two
//! halves bring that to ~1 mm/s. Nothing here reads a clock or a device: the navigation
//! service and the lab's patient-motion study call the same functions with their frames.

use crate::error::{CoreError, Result};
use crate::pose::Pose;
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use std::collections::VecDeque;

/// The rule's switches and thresholds (`[patient_motion]` of a live configuration).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MotionPolicy {
    /// Re-target a motion (and a reached target) when the reference moved.
    pub follow: bool,
    /// Hold when the model moves fast near the tool.
    pub hold: bool,
    /// Re-target only when the new command moves the tool's point more than this (mm) …
    pub retarget_mm: f64,
    /// … and more than this many standard errors of the difference of two window means.
    pub retarget_sigmas: f64,
    /// … or turns it more than this (rad).
    pub retarget_rad: f64,
    /// Hold when the model moves faster than this at the tool's point (mm/s) …
    pub hold_speed_mm_s: f64,
    /// … while the tool's point is within this distance of the model (mm).
    pub hold_distance_mm: f64,
    /// The model must have been slower than the limit this long before a hold ends (s).
    pub settle_s: f64,
    /// Reference poses averaged for the command and the speed (frames).
    pub average_frames: usize,
}

impl Default for MotionPolicy {
    /// Follow and hold. A 0.2 mm / 1° dead band at the tool's point (below the 1 mm navigation
    /// budget) and 6 standard errors: the noise is the median of five windows' scatters
    /// about their lines (8 degrees of freedom each; were they pooled, the ratio would be
    /// Student-t with 40 and P(|t₄₀| > 6) = 4.7·10⁻⁷ a frame even when all the noise lies
    /// along one axis — the median is somewhat less steady than the pool, so the
    /// five-minute still test of `tests/e2e_navigation.rs` is what shows it). The fixed 0.2 mm alone re-targeted a still mock-up 91 times in 10 s at 400 mm
    /// from the reference (issue 27's measurement). Hold above 20 mm/s (a
    /// bumped table or a patient's start moves the mock-up at 50–200 mm/s in
    /// `navtwin_sim::physics`, the window's speed noise is ~1 mm/s) within 30 mm of the model
    /// (three times the 10 mm stand-off of the approach); settle 0.3 s; a window of 10 frames
    /// (0.1 s at 100 Hz). Our choices, made before the hold was measured.
    fn default() -> Self {
        Self {
            follow: true,
            hold: true,
            retarget_mm: 0.2,
            retarget_sigmas: 6.0,
            retarget_rad: 1f64.to_radians(),
            hold_speed_mm_s: 20.0,
            hold_distance_mm: 30.0,
            settle_s: 0.3,
            average_frames: 10,
        }
    }
}

impl MotionPolicy {
    /// Follow only: never hold (what the lab's approach study measures).
    pub fn follow_only() -> Self {
        Self {
            hold: false,
            ..Self::default()
        }
    }

    /// Refuses thresholds that are not numbers ≥ 0 and an empty window.
    pub fn validate(&self) -> Result<()> {
        let usable = [
            self.retarget_mm,
            self.retarget_sigmas,
            self.retarget_rad,
            self.hold_speed_mm_s,
            self.hold_distance_mm,
            self.settle_s,
        ]
        .iter()
        .all(|v| crate::finite::is_non_negative(*v))
            && self.average_frames >= 1;
        if usable {
            Ok(())
        } else {
            Err(CoreError::InvalidSetting(format!(
                "patient motion: thresholds must be finite and ≥ 0 and average_frames ≥ 1, \
                 got {self:?}"
            )))
        }
    }
}

/// What one tracker frame showed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionObservation {
    /// The frame's time (s).
    pub t_s: f64,
    /// The flange command (`R_T_F`) for the target being followed, computed from the
    /// window's mean reference pose; `None` when no target is being followed.
    pub command: Option<Pose>,
    /// The tool's point in F: the dead band is measured there (the flange itself swings
    /// by the tool's length times the orientation noise of the reference).
    pub tool_point_f: Point3<f64>,
    /// The standard error of `command` at the tool's point (mm),
    /// [`ReferenceWindow::mean_error_at`]; 0 when unknown.
    pub command_error_mm: f64,
    /// The model's speed at the tool's point (mm/s), [`ReferenceWindow::speed_at`].
    pub speed_mm_s: f64,
    /// Distance of the tool's point from the model (mm; infinite when unknown and far).
    pub tool_to_model_mm: f64,
}

/// Where the rule stands between frames.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum MotionState {
    /// No command being followed.
    #[default]
    Idle,
    /// Following: the command the robot is executing (or has reached).
    Following {
        /// The command sent last.
        command: Pose,
    },
    /// Held since `since_s`; the model slower than the limit since `calm_since_s`, if it is.
    Holding {
        /// When the hold began (s).
        since_s: f64,
        /// Since when the model is slower than the limit (s).
        calm_since_s: Option<f64>,
    },
}

/// What to do this frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MotionDecision {
    /// Keep executing the current command (or stay idle).
    Keep,
    /// Send this command, stopping the running motion first if there is one.
    Retarget(Pose),
    /// Stop now and send nothing: the first frame of a hold.
    Hold,
    /// Stay held (nothing sent).
    Held,
    /// The hold is over: the model has been calm for `settle_s`. Nothing is being followed
    /// any more; the next target is a new one.
    Settled,
}

/// The decision for one frame and the state to pass to the next call. A non-finite
/// observation (a lost reference) or an invalid policy holds.
pub fn decide(
    policy: &MotionPolicy,
    state: MotionState,
    obs: &MotionObservation,
) -> (MotionState, MotionDecision) {
    let finite = obs.t_s.is_finite()
        && obs.speed_mm_s.is_finite()
        && obs.command_error_mm.is_finite()
        && obs.command_error_mm >= 0.0
        && !obs.tool_to_model_mm.is_nan()
        && obs
            .command
            .is_none_or(|c| c.translation().iter().all(|v| v.is_finite()));
    let fast = !finite
        || policy.validate().is_err()
        || (policy.hold
            && obs.speed_mm_s > policy.hold_speed_mm_s
            && obs.tool_to_model_mm <= policy.hold_distance_mm);
    match (state, obs.command) {
        (MotionState::Holding { since_s, .. }, _) if fast => (
            MotionState::Holding {
                since_s,
                calm_since_s: None,
            },
            MotionDecision::Held,
        ),
        (
            MotionState::Holding {
                since_s,
                calm_since_s,
            },
            _,
        ) => {
            let calm = calm_since_s.unwrap_or(obs.t_s);
            if obs.t_s - calm >= policy.settle_s {
                (MotionState::Idle, MotionDecision::Settled)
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
        (_, None) => (MotionState::Idle, MotionDecision::Keep),
        (MotionState::Idle, Some(new)) => (
            MotionState::Following { command: new },
            MotionDecision::Retarget(new),
        ),
        (MotionState::Following { command }, Some(new)) => {
            let (angle, _) = command.distance(&new);
            let dist = (command.transform_point(&obs.tool_point_f)
                - new.transform_point(&obs.tool_point_f))
            .norm();
            let band = policy
                .retarget_mm
                .max(policy.retarget_sigmas * std::f64::consts::SQRT_2 * obs.command_error_mm);
            let moved = dist > band || dist.is_nan() || angle > policy.retarget_rad;
            if policy.follow && moved {
                (
                    MotionState::Following { command: new },
                    MotionDecision::Retarget(new),
                )
            } else {
                (state, MotionDecision::Keep)
            }
        }
    }
}

/// The mean of nearby poses: translations averaged, unit quaternions summed on the first
/// one's hemisphere and normalised (Markley et al. 2007, "Averaging quaternions", the
/// chordal mean for nearby rotations). `None` for no pose.
pub fn mean_pose<'a>(poses: impl IntoIterator<Item = &'a Pose>) -> Option<Pose> {
    let mut poses = poses.into_iter();
    let first = poses.next()?;
    let q0 = first.iso.rotation.into_inner();
    let (mut t, mut q, mut n) = (first.translation(), q0, 1.0);
    for p in poses {
        t += p.translation();
        let qi = p.iso.rotation.into_inner();
        q += if qi.dot(&q0) < 0.0 { -qi } else { qi };
        n += 1.0;
    }
    let q = UnitQuaternion::try_new(Quaternion::from(q.coords), 1e-12)?;
    Some(Pose {
        iso: Isometry3::from_parts(Translation3::from(t / n), q),
    })
}

/// The per-frame scatter (mm²) of positions about their least-squares line in time: the sum
/// of squared residuals over n − 2 (at least three points).
fn line_scatter(points: &[(f64, Vector3<f64>)]) -> f64 {
    let nf = points.len() as f64;
    let t_mean = points.iter().map(|(t, _)| t).sum::<f64>() / nf;
    let x_mean = points.iter().fold(Vector3::zeros(), |a, (_, x)| a + x) / nf;
    let stt: f64 = points.iter().map(|(t, _)| (t - t_mean).powi(2)).sum();
    let stx = points.iter().fold(Vector3::zeros(), |a, (t, x)| {
        a + (x - x_mean) * (t - t_mean)
    });
    let slope = if stt > 0.0 {
        stx / stt
    } else {
        Vector3::zeros()
    };
    points
        .iter()
        .map(|(t, x)| (x - x_mean - slope * (t - t_mean)).norm_squared())
        .sum::<f64>()
        / (nf - 2.0)
}

/// The newest poses of the tracked reference (e.g. `K_T_Mi`): their mean and the speed of
/// a point fixed to the reference over the newest `capacity` frames, and the noise of that
/// mean from [`NOISE_WINDOWS`] windows' worth of frames. The caller empties it when the
/// reference goes stale ([`ReferenceWindow::clear`]); a clock that goes back starts it afresh.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceWindow {
    /// The newest frames, up to `NOISE_WINDOWS × capacity`.
    frames: VecDeque<(f64, Pose)>,
    capacity: usize,
}

/// How many windows of frames the noise of a window's mean is estimated from.
pub const NOISE_WINDOWS: usize = 5;

impl ReferenceWindow {
    /// An empty window of the newest `capacity` frames (at least one).
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Self {
            frames: VecDeque::with_capacity(capacity * NOISE_WINDOWS),
            capacity,
        }
    }

    /// The newest `capacity` frames, oldest first.
    fn recent(&self) -> impl Iterator<Item = &(f64, Pose)> {
        self.frames
            .iter()
            .skip(self.frames.len().saturating_sub(self.capacity))
    }

    /// Adds the reference's pose of a frame at `t_s`; a non-finite pose or time, or a time
    /// not after the newest, starts the window afresh from this frame (or empty).
    pub fn push(&mut self, t_s: f64, pose: Pose) {
        let finite = t_s.is_finite() && pose.translation().iter().all(|v| v.is_finite());
        if !finite || self.frames.back().is_some_and(|(t, _)| t_s <= *t) {
            self.frames.clear();
        }
        if !finite {
            return;
        }
        if self.frames.len() == self.capacity * NOISE_WINDOWS {
            self.frames.pop_front();
        }
        self.frames.push_back((t_s, pose));
    }

    /// Forgets every pose (the reference was not seen).
    pub fn clear(&mut self) {
        self.frames.clear();
    }

    /// Frames in the window (at most `capacity`).
    pub fn len(&self) -> usize {
        self.frames.len().min(self.capacity)
    }

    /// True when no frame is held.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// The mean pose of the window's frames (`None` when empty).
    pub fn mean(&self) -> Option<Pose> {
        mean_pose(self.recent().map(|(_, p)| p))
    }

    /// The standard error (mm) of the window's mean position of the point `p` (in the
    /// reference's own frame): √(S / m), m the window's frames and S the per-frame scatter
    /// of p's positions. S is the median over the frames held (up to [`NOISE_WINDOWS`]
    /// windows, newest first) cut into blocks of a window (at least three frames) of each
    /// block's scatter about its own straight line in time (n − 2 degrees of freedom, the
    /// least-squares line of e.g. Montgomery & Runger, "Applied Statistics and Probability
    /// for Engineers", §11.4): a steady slide is motion, not noise, and the median leaves out
    /// a block that held a nudge's start or stop. `None` with fewer than three frames.
    pub fn mean_error_at(&self, p: &Point3<f64>) -> Option<f64> {
        if self.frames.len() < 3 {
            return None;
        }
        let points: Vec<(f64, Vector3<f64>)> = self
            .frames
            .iter()
            .rev()
            .map(|(t, pose)| (*t, pose.transform_point(p).coords))
            .collect();
        let block = self.capacity.max(3);
        let mut scatters: Vec<f64> = points
            .chunks(block)
            .filter(|c| c.len() == block || c.len() == points.len())
            .map(line_scatter)
            .collect();
        scatters.sort_by(f64::total_cmp);
        let median = match scatters.len() {
            0 => return None,
            k if k % 2 == 1 => scatters[k / 2],
            k => 0.5 * (scatters[k / 2 - 1] + scatters[k / 2]),
        };
        Some((median / self.len() as f64).sqrt())
    }

    /// The speed (mm/s) of the point `p` (in the reference's own frame) over the window:
    /// the distance between its mean positions in the older and the newer half over the
    /// time between the halves' mean times. 0 with fewer than two frames.
    pub fn speed_at(&self, p: &Point3<f64>) -> f64 {
        let half = self.len() / 2;
        if half == 0 {
            return 0.0;
        }
        let mean = |part: &mut dyn Iterator<Item = &(f64, Pose)>| {
            let (mut t, mut x) = (0.0, Vector3::zeros());
            for (ti, pose) in part {
                t += ti;
                x += pose.transform_point(p).coords;
            }
            (t / half as f64, x / half as f64)
        };
        let (t0, x0) = mean(&mut self.recent().take(half));
        let (t1, x1) = mean(&mut self.frames.iter().rev().take(half));
        let dt = t1 - t0;
        if dt > 0.0 { (x1 - x0).norm() / dt } else { 0.0 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn turn(axis: nalgebra::Unit<Vector3<f64>>, angle: f64) -> Pose {
        Pose {
            iso: Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&axis, angle),
            ),
        }
    }

    fn obs(t_s: f64, x_mm: Option<f64>, speed: f64, near_mm: f64) -> MotionObservation {
        MotionObservation {
            t_s,
            command: x_mm.map(|x| Pose::from_translation(Vector3::new(x, 0.0, 0.0))),
            tool_point_f: Point3::origin(),
            command_error_mm: 0.0,
            speed_mm_s: speed,
            tool_to_model_mm: near_mm,
        }
    }

    #[test]
    fn follows_beyond_the_dead_band_only() {
        let p = MotionPolicy::default();
        let (s, d) = decide(&p, MotionState::Idle, &obs(0.0, Some(0.0), 0.0, 100.0));
        assert!(matches!(d, MotionDecision::Retarget(_)));
        let (s, d) = decide(&p, s, &obs(0.01, Some(0.1), 5.0, 100.0));
        assert_eq!(d, MotionDecision::Keep);
        let (s, d) = decide(&p, s, &obs(0.02, Some(0.5), 5.0, 100.0));
        assert!(matches!(d, MotionDecision::Retarget(c) if c.translation().x == 0.5));
        // Following off: the first command goes, a moved one does not.
        let off = MotionPolicy { follow: false, ..p };
        assert_eq!(
            decide(&off, s, &obs(0.03, Some(5.0), 0.0, 100.0)).1,
            MotionDecision::Keep
        );
        // Nothing followed: nothing to send.
        assert_eq!(
            decide(&p, s, &obs(0.04, None, 0.0, 100.0)),
            (MotionState::Idle, MotionDecision::Keep)
        );
    }

    #[test]
    fn the_band_grows_with_the_commands_standard_errors() {
        let p = MotionPolicy::default();
        let noisy = |t_s, x_mm, error_mm| MotionObservation {
            command_error_mm: error_mm,
            ..obs(t_s, Some(x_mm), 0.0, 100.0)
        };
        let (s, _) = decide(&p, MotionState::Idle, &noisy(0.0, 0.0, 0.1));
        // 6 σ of the difference of two means: 6 · √2 · 0.1 = 0.85 mm.
        assert_eq!(
            decide(&p, s, &noisy(0.01, 0.8, 0.1)).1,
            MotionDecision::Keep
        );
        assert!(matches!(
            decide(&p, s, &noisy(0.01, 0.9, 0.1)).1,
            MotionDecision::Retarget(_)
        ));
        // Precise commands: the 0.2 mm floor.
        let (s, _) = decide(&p, MotionState::Idle, &noisy(0.0, 0.0, 0.001));
        assert_eq!(
            decide(&p, s, &noisy(0.01, 0.15, 0.001)).1,
            MotionDecision::Keep
        );
        assert!(matches!(
            decide(&p, s, &noisy(0.01, 0.25, 0.001)).1,
            MotionDecision::Retarget(_)
        ));
        // An error that is not a number holds.
        assert_eq!(
            decide(&p, s, &noisy(0.02, 0.0, f64::NAN)).1,
            MotionDecision::Hold
        );
    }

    #[test]
    fn the_mean_error_is_the_scatter_about_a_line_over_root_n() {
        let mut w = ReferenceWindow::new(10);
        let at = |x: f64| Pose::from_translation(Vector3::new(x, 0.0, 0.0));
        w.push(0.0, at(0.0));
        w.push(0.01, at(0.0));
        assert_eq!(w.mean_error_at(&Point3::origin()), None);
        // A steady slide has no scatter about its line.
        let mut slide = ReferenceWindow::new(10);
        for i in 0..10 {
            slide.push(0.01 * i as f64, at(0.1 * i as f64));
        }
        assert!(slide.mean_error_at(&Point3::origin()).unwrap() < 1e-12);
        // ±0.1 mm alternating about a still point, 80 frames pushed: five blocks of ten
        // held, each with S = (0.1 − S_tx²/S_tt) / 8 about its line (S_tx = −0.005 mm·s,
        // S_tt = 0.00825 s²), the error of the 10-frame mean √(S / 10).
        let mut still = ReferenceWindow::new(10);
        let jitter = |i: usize| if i.is_multiple_of(2) { 0.1 } else { -0.1 };
        for i in 0..80 {
            still.push(0.01 * i as f64, at(jitter(i)));
        }
        assert_eq!(still.len(), 10);
        let e = still.mean_error_at(&Point3::origin()).unwrap();
        let expected = ((0.1f64 - 0.005f64.powi(2) / 0.00825) / 8.0 / 10.0).sqrt();
        assert!((e - expected).abs() / expected < 1e-9, "{e} vs {expected}");
        // A 5 mm nudge in one block (frames 50–59 of 80) is left out by the median.
        let mut nudged = ReferenceWindow::new(10);
        for i in 0..80 {
            let slide = if i < 55 { 0.0 } else { 5.0 };
            nudged.push(0.01 * i as f64, at(jitter(i) + slide));
        }
        let e_nudged = nudged.mean_error_at(&Point3::origin()).unwrap();
        assert!((e_nudged - e).abs() / e < 0.2, "{e_nudged} vs {e}");
    }

    #[test]
    fn a_fast_model_near_the_tool_holds_until_it_settles() {
        let p = MotionPolicy::default();
        let s = MotionState::Following {
            command: Pose::identity(),
        };
        // Fast but far from the model: follow.
        let (s, d) = decide(&p, s, &obs(0.0, Some(3.0), 100.0, 50.0));
        assert!(matches!(d, MotionDecision::Retarget(_)));
        // Fast and near: hold, then held while fast, and for settle_s after it calmed.
        let (s, d) = decide(&p, s, &obs(0.01, Some(4.0), 100.0, 10.0));
        assert_eq!(d, MotionDecision::Hold);
        let (s, d) = decide(&p, s, &obs(0.02, Some(5.0), 100.0, 10.0));
        assert_eq!(d, MotionDecision::Held);
        let (s, d) = decide(&p, s, &obs(0.03, Some(5.0), 1.0, 10.0));
        assert_eq!(d, MotionDecision::Held);
        let (s, d) = decide(&p, s, &obs(0.2, Some(5.0), 1.0, 10.0));
        assert_eq!(d, MotionDecision::Held);
        let (s, d) = decide(&p, s, &obs(0.33, Some(5.0), 1.0, 10.0));
        assert_eq!((s, d), (MotionState::Idle, MotionDecision::Settled));
        // Holding off: fast and near only follows.
        let no_hold = MotionPolicy { hold: false, ..p };
        let (_, d) = decide(&no_hold, s, &obs(0.4, Some(6.0), 100.0, 1.0));
        assert!(matches!(d, MotionDecision::Retarget(_)));
    }

    #[test]
    fn a_lost_reference_or_a_bad_policy_holds() {
        let p = MotionPolicy::default();
        let s = MotionState::Idle;
        let (_, d) = decide(&p, s, &obs(0.0, Some(0.0), f64::NAN, 10.0));
        assert_eq!(d, MotionDecision::Hold);
        let bad = MotionPolicy {
            retarget_mm: -1.0,
            ..p
        };
        assert!(bad.validate().is_err());
        assert_eq!(
            decide(&bad, s, &obs(0.0, Some(0.0), 0.0, 100.0)).1,
            MotionDecision::Hold
        );
        assert!(MotionPolicy::follow_only().validate().is_ok());
        let empty = MotionPolicy {
            average_frames: 0,
            ..p
        };
        assert!(empty.validate().is_err());
    }

    #[test]
    fn the_window_averages_and_measures_speed_between_its_halves() {
        let mut w = ReferenceWindow::new(4);
        assert_eq!(w.mean(), None);
        assert_eq!(w.speed_at(&Point3::origin()), 0.0);
        // A point 10 mm off the axis of a reference turning about z at 1 rad/s moves at 10 mm/s.
        for i in 0..6 {
            let t = 0.01 * i as f64;
            w.push(t, turn(Vector3::z_axis(), t));
        }
        assert_eq!(w.len(), 4);
        let v = w.speed_at(&Point3::new(10.0, 0.0, 0.0));
        assert!((v - 10.0).abs() < 1e-3, "{v}");
        let m = w.mean().unwrap();
        let (angle, _) = m.distance(&turn(Vector3::z_axis(), 0.035));
        assert!(angle < 1e-6, "{angle}");
        // A time going back starts afresh; a non-finite pose empties.
        w.push(0.0, Pose::identity());
        assert_eq!(w.len(), 1);
        w.push(
            1.0,
            Pose::from_translation(Vector3::new(f64::NAN, 0.0, 0.0)),
        );
        assert!(w.is_empty());
    }

    #[test]
    fn the_mean_of_opposite_quaternions_is_their_rotation() {
        let a = turn(Vector3::x_axis(), 0.2);
        let mut b = a;
        b.iso.rotation = UnitQuaternion::new_unchecked(-b.iso.rotation.into_inner());
        let m = mean_pose([&a, &b]).unwrap();
        assert!(m.distance(&a).0 < 1e-12);
        assert_eq!(mean_pose(std::iter::empty()), None);
    }
}
