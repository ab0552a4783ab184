//! A KRC4-like motion controller for the simulated KR6: PTP (synchronised joint
//! interpolation, trapezoidal speed profile) and LIN (straight line, slerped orientation)
//! set-points on a fixed interpolation cycle, within the URDF's speed limits; a simulated
//! clock; a shared, time-indexed trajectory the optical tracker can sample; repeatability
//! noise; refusals with the reason. Trapezoidal profile: Biagiotti & Melchiorri 2008,
//! "Trajectory Planning for Automatic Machines and Robots", §3.2.
//!
//! Branch choice as on the KRC4: PTP to a Cartesian target takes the target's Status (else
//! the current one) and its Turn (else the copy nearest in motion time); LIN ignores a
//! target's Status/Turn, keeps the start's Status and takes, every cycle, the solution
//! nearest the previous set-point — a LIN that would have to change branch (through a
//! singularity) or exceed an axis speed even when slowed down is refused before it starts.
//! Commands given while a motion runs are queued behind it.
//!
//! Clock: `wait_idle` jumps the clock to the end of the motion; `advance`/`advance_to` move
//! it while the robot rests (e.g. to follow the tracker's exposure times). The trajectory is
//! shared ([`TrajectoryHandle`]) so a scene can evaluate the robot at any time.
//! Not modelled: the KRC4's jerk limitation, approximate positioning (C_PTP/C_DIS), the
//! servo lag between set-point and encoder; `stop` halts at once (no braking ramp).

use nalgebra::{Point3, UnitQuaternion, Vector3};
use navtwin_core::seeded::SeededRng;
use navtwin_core::{CartesianTarget, DeviceError, Joints, MotionCommand, Pose, Robot, RobotState};
use navtwin_model::ik::{IkError, Kr6Ik};
use navtwin_model::kr6::Kr6;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};

/// A LIN whose set-points would need more than this multiple of an axis speed is refused
/// rather than slowed down: the path runs through (or next to) a singularity.
pub const MAX_LIN_SLOWDOWN: f64 = 10.0;

/// Controller parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerConfig {
    /// Interpolation cycle (s); the KRC4 interpolates at 12 ms.
    pub cycle_s: f64,
    /// Time to reach full speed on the leading axis (s): the profile's ramp (an assumption;
    /// KUKA does not publish axis accelerations).
    pub ramp_s: f64,
    /// Program override (0, 1]: fraction of the axis speeds used by PTP.
    pub override_fraction: f64,
    /// LIN path speed (mm/s).
    pub lin_speed_mm_s: f64,
    /// LIN orientation speed (rad/s).
    pub lin_ori_speed_rad_s: f64,
    /// Repeatability (mm, 1σ per axis): each motion ends off its target by a Gaussian draw
    /// of this spread per axis (the KR6 R900 sixx's ISO 9283 ±0.03 mm taken as 1σ, as
    /// `scenarios/params.toml` documents: an upper estimate, ISO 9283's figure being
    /// mean + 3σ of the distance).
    pub repeatability_mm: f64,
    /// Seed of the repeatability draws.
    pub seed: u64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            cycle_s: 0.012,
            ramp_s: 0.2,
            override_fraction: 1.0,
            lin_speed_mm_s: 250.0,
            lin_ori_speed_rad_s: 1.5,
            repeatability_mm: 0.03,
            seed: 0,
        }
    }
}

/// One interpolation set-point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Simulated time (s).
    pub t_s: f64,
    /// Commanded joints (rad).
    pub joints: Joints,
    /// Where the physical flange really is relative to the commanded one, in R (mm):
    /// the repeatability error.
    pub offset_mm: Vector3<f64>,
}

/// The robot's motion over time: set-points in time order; before the first one the
/// robot is at the first, after the last at the last.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// Every set-point before the last, in time order.
    earlier: VecDeque<Sample>,
    /// The last set-point: held apart, so a trajectory is never empty.
    end: Sample,
}

impl Trajectory {
    fn at_rest(q: Joints) -> Self {
        Self {
            earlier: VecDeque::new(),
            end: Sample {
                t_s: 0.0,
                joints: q,
                offset_mm: Vector3::zeros(),
            },
        }
    }

    /// The last set-point (the end of all planned motion).
    pub fn last(&self) -> Sample {
        self.end
    }

    /// The set-point at time `t_s`, interpolated linearly between cycles.
    pub fn at(&self, t_s: f64) -> Sample {
        let i = self.earlier.partition_point(|s| s.t_s <= t_s);
        // The first set-point after `t_s`, or the last one when none is after it.
        let next = *self.earlier.get(i).unwrap_or(&self.end);
        match i.checked_sub(1).and_then(|k| self.earlier.get(k)) {
            Some(&a) if next.t_s > t_s => {
                let f = (t_s - a.t_s) / (next.t_s - a.t_s);
                Sample {
                    t_s,
                    joints: std::array::from_fn(|k| {
                        a.joints[k] + f * (next.joints[k] - a.joints[k])
                    }),
                    offset_mm: a.offset_mm.lerp(&next.offset_mm, f),
                }
            }
            _ => Sample { t_s, ..next },
        }
    }

    /// The set-points with `t0 < t ≤ t1` (the joint-state stream of that interval).
    pub fn between(&self, t0: f64, t1: f64) -> Vec<Sample> {
        self.earlier
            .iter()
            .chain(std::iter::once(&self.end))
            .filter(|s| s.t_s > t0 && s.t_s <= t1)
            .copied()
            .collect()
    }

    /// Drops set-points older than `t_s`, keeping the one in force at `t_s`.
    pub fn forget_before(&mut self, t_s: f64) {
        while !self.earlier.is_empty() && self.earlier.get(1).unwrap_or(&self.end).t_s <= t_s {
            self.earlier.pop_front();
        }
    }

    /// Appends a set-point after the last.
    fn push(&mut self, s: Sample) {
        let previous = std::mem::replace(&mut self.end, s);
        self.earlier.push_back(previous);
    }

    fn truncate_after(&mut self, t_s: f64) {
        let keep = self.at(t_s);
        while self.end.t_s > t_s
            && let Some(previous) = self.earlier.pop_back()
        {
            self.end = previous;
        }
        if self.end.t_s < t_s {
            self.push(keep);
        }
    }
}

/// A shared, thread-safe handle on a trajectory: the controller writes it, the world
/// (and through it the optical tracker) reads it at any simulated time.
#[derive(Debug, Clone)]
pub struct TrajectoryHandle(Arc<Mutex<Trajectory>>);

impl TrajectoryHandle {
    /// A robot at rest at `q`.
    pub fn at_rest(q: Joints) -> Self {
        Self(Arc::new(Mutex::new(Trajectory::at_rest(q))))
    }

    /// Locks the trajectory (a poisoned lock is taken over: the data is plain values).
    pub fn lock(&self) -> MutexGuard<'_, Trajectory> {
        navtwin_core::sync::lock(&self.0)
    }

    /// The set-point at `t_s`.
    pub fn at(&self, t_s: f64) -> Sample {
        self.lock().at(t_s)
    }
}

/// What a contact during a motion did.
#[derive(Debug, Clone, PartialEq)]
pub struct ContactEvent {
    /// Simulated time (s).
    pub t_s: f64,
    /// Contact point in R (mm).
    pub point_r: Point3<f64>,
    /// Penetration depth (mm).
    pub depth_mm: f64,
    /// Reaction force (N) of the penalty model.
    pub force_n: f64,
    /// What touched what (e.g. "end-effector point against mock-up tower (3, 5)").
    pub what: String,
    /// True when the motion stopped at this set-point (breakaway or collision stop).
    pub stopped: bool,
    /// True when the force exceeded the end-effector's breakaway threshold: it broke off.
    pub breakaway: bool,
}

/// Watches the set-points of a planned motion for contacts (implemented by the world).
pub trait MotionGuard: Send {
    /// The contact at joint set-point `q` at time `t_s`, if any.
    fn contact(&self, q: &Joints, t_s: f64) -> Option<ContactEvent>;
}

/// A shared speed scale in (0, 1] (the KRC's program override) and an optional limit of the
/// flange's speed (the TCP of a program run with `$TOOL = $NULLFRAME`; T1's monitored
/// 250 mm/s): the motions planned after [`SpeedScale::set`] run at that fraction of their
/// speeds (PTP axis speeds, LIN path and orientation speeds), and after
/// [`SpeedScale::set_tcp_limit`] no faster at the flange than the limit (a PTP is slowed
/// down as a whole until its fastest cycle keeps it, a LIN's path speed is capped). A clone
/// handed to a KukaVarProxy emulator applies its `$OV_PRO`, program speeds and mode.
#[derive(Debug, Clone)]
pub struct SpeedScale {
    scale: Arc<AtomicU64>,
    /// The flange speed limit (mm/s), `f64::INFINITY` for none.
    tcp_limit: Arc<AtomicU64>,
}

impl Default for SpeedScale {
    fn default() -> Self {
        Self {
            scale: Arc::new(AtomicU64::new(1.0f64.to_bits())),
            tcp_limit: Arc::new(AtomicU64::new(f64::INFINITY.to_bits())),
        }
    }
}

impl SpeedScale {
    /// Sets the scale for the motions commanded from now on; refused outside (0, 1].
    pub fn set(&self, scale: f64) -> Result<(), DeviceError> {
        if !(scale > 0.0 && scale <= 1.0) {
            return Err(refused(format!("speed scale {scale} is outside (0, 1]")));
        }
        self.scale.store(scale.to_bits(), Ordering::Relaxed);
        Ok(())
    }

    /// The scale now.
    pub fn get(&self) -> f64 {
        f64::from_bits(self.scale.load(Ordering::Relaxed))
    }

    /// Limits the flange's speed (mm/s) of the motions commanded from now on (`None`: no
    /// limit); a limit that is not a positive number is refused.
    pub fn set_tcp_limit(&self, limit_mm_s: Option<f64>) -> Result<(), DeviceError> {
        let v = limit_mm_s.unwrap_or(f64::INFINITY);
        if v.is_nan() || v <= 0.0 {
            return Err(refused(format!("flange speed limit {v} mm/s is not > 0")));
        }
        self.tcp_limit.store(v.to_bits(), Ordering::Relaxed);
        Ok(())
    }

    /// The flange speed limit now (mm/s), if any.
    pub fn tcp_limit(&self) -> Option<f64> {
        Some(f64::from_bits(self.tcp_limit.load(Ordering::Relaxed))).filter(|v| v.is_finite())
    }
}

/// Most times a PTP is slowed down to keep the flange speed limit (each time its part at
/// speed by the ratio of its fastest cycle to the limit, plus 1 %: two or three suffice).
const MAX_PTP_SLOWDOWNS: usize = 16;

/// The simulated robot controller (implements [`navtwin_core::Robot`]).
pub struct SimRobot {
    kr6: Arc<Kr6>,
    physical: Arc<Kr6>,
    ik: Arc<Kr6Ik>,
    cfg: ControllerConfig,
    rng: SeededRng,
    now_s: f64,
    trajectory: TrajectoryHandle,
    guard: Option<Box<dyn MotionGuard>>,
    events: Vec<ContactEvent>,
    halted: bool,
    speed: SpeedScale,
}

fn refused(e: impl std::fmt::Display) -> DeviceError {
    DeviceError::refused(e.to_string())
}

/// Normalised trapezoidal profile s(τ), τ ∈ [0, 1], ramp fraction `f` ∈ (0, 0.5].
fn trapezoid(tau: f64, f: f64) -> f64 {
    let vp = 1.0 / (1.0 - f);
    if tau < f {
        0.5 * vp * tau * tau / f
    } else if tau <= 1.0 - f {
        vp * (tau - 0.5 * f)
    } else {
        1.0 - 0.5 * vp * (1.0 - tau) * (1.0 - tau) / f
    }
}

impl SimRobot {
    /// A controller at rest at `q0`, writing into `trajectory` (which it resets to `q0`).
    pub fn new(
        kr6: Arc<Kr6>,
        ik: Arc<Kr6Ik>,
        cfg: ControllerConfig,
        q0: Joints,
        trajectory: TrajectoryHandle,
    ) -> Result<Self, DeviceError> {
        kr6.check_limits(&q0).map_err(refused)?;
        if !(cfg.cycle_s > 0.0
            && cfg.ramp_s > 0.0
            && cfg.override_fraction > 0.0
            && cfg.override_fraction <= 1.0
            && cfg.lin_speed_mm_s > 0.0
            && cfg.lin_ori_speed_rad_s > 0.0
            && cfg.repeatability_mm >= 0.0)
        {
            return Err(refused(format!("invalid controller configuration {cfg:?}")));
        }
        *trajectory.lock() = Trajectory::at_rest(q0);
        Ok(Self {
            physical: Arc::clone(&kr6),
            kr6,
            ik,
            rng: SeededRng::seed_from_u64(cfg.seed),
            cfg,
            now_s: 0.0,
            trajectory,
            guard: None,
            events: Vec::new(),
            halted: false,
            speed: SpeedScale::default(),
        })
    }

    /// Installs the contact watcher (the world's collision model).
    pub fn set_guard(&mut self, guard: Box<dyn MotionGuard>) {
        self.guard = Some(guard);
    }

    /// The speed scale's handle (1 until set).
    pub fn speed_scale(&self) -> SpeedScale {
        self.speed.clone()
    }

    /// The shared trajectory handle.
    pub fn trajectory(&self) -> TrajectoryHandle {
        self.trajectory.clone()
    }

    /// The robot model.
    pub fn model(&self) -> &Kr6 {
        &self.kr6
    }

    /// The same controller driving a robot built as `physical` (its geometric errors: the
    /// flange goes where `physical`'s kinematics take it, the controller still plans and
    /// reports with its nominal model, as a KRC4 does).
    pub fn with_physical(mut self, physical: Arc<Kr6>) -> Self {
        self.physical = physical;
        self
    }

    /// The robot as built (the nominal model unless [`SimRobot::with_physical`] set one).
    pub fn physical(&self) -> &Kr6 {
        &self.physical
    }

    /// `R_T_F` of the physical flange now: the as-built kinematics of the set-point's
    /// joints plus the repeatability error.
    pub fn physical_r_t_f(&self) -> Pose {
        let s = self.trajectory.at(self.now_s);
        Pose::from_translation(s.offset_mm) * self.physical.fk(&s.joints)
    }

    /// The IK solver.
    pub fn ik(&self) -> &Kr6Ik {
        &self.ik
    }

    /// Current simulated time (s).
    pub fn now_s(&self) -> f64 {
        self.now_s
    }

    /// Advances the clock by `dt_s` (e.g. while the tracker samples a resting robot).
    pub fn advance(&mut self, dt_s: f64) {
        if dt_s > 0.0 {
            self.now_s += dt_s;
        }
    }

    /// Moves the clock forward to `t_s` (never backwards).
    pub fn advance_to(&mut self, t_s: f64) {
        self.now_s = self.now_s.max(t_s);
    }

    /// When all planned motion ends (s).
    pub fn motion_end_s(&self) -> f64 {
        self.trajectory.lock().last().t_s
    }

    /// Contacts met so far: per motion that touched, the hardest one or the one that stopped it.
    pub fn events(&self) -> &[ContactEvent] {
        &self.events
    }

    /// Takes the recorded contacts out.
    pub fn take_events(&mut self) -> Vec<ContactEvent> {
        std::mem::take(&mut self.events)
    }

    /// True after a contact stopped a motion: commands are refused until [`Self::acknowledge`].
    pub fn halted(&self) -> bool {
        self.halted
    }

    /// A contact stop (the KRC4's collision detection): the motion stops now and commands
    /// are refused until [`Self::acknowledge`], as for a contact the controller's own guard
    /// found.
    pub fn contact_stop(&mut self) {
        self.trajectory.lock().truncate_after(self.now_s);
        self.halted = true;
    }

    /// Acknowledges a contact stop (the operator's confirmation on the KRC4), re-enabling motion.
    pub fn acknowledge(&mut self) {
        self.halted = false;
    }

    /// The joint set-point stream in `(t0, t1]`.
    pub fn joint_stream(&self, t0: f64, t1: f64) -> Vec<Sample> {
        self.trajectory.lock().between(t0, t1)
    }

    /// Joints a Cartesian target resolves to from `current` (Status/Turn as the KRC4 uses them).
    pub fn resolve(&self, target: &CartesianTarget, current: &Joints) -> Result<Joints, IkError> {
        Ok(self.ik.choose(&self.kr6, target, current)?.joints)
    }

    fn plan_ptp(&self, start: &Joints, goal: &Joints) -> Vec<(f64, Joints)> {
        let speed_time =
            self.kr6.min_move_time(start, goal) / (self.cfg.override_fraction * self.speed.get());
        let ramp = self.cfg.ramp_s;
        let mut duration = if speed_time >= ramp {
            speed_time + ramp
        } else {
            2.0 * (speed_time * ramp).sqrt()
        };
        let lerp = |s: f64| Some(std::array::from_fn(|k| start[k] + s * (goal[k] - start[k])));
        let mut path = self
            .sample_profile(duration, ramp, lerp)
            .unwrap_or_default();
        let Some(limit) = self.speed.tcp_limit() else {
            return path;
        };
        for _ in 0..MAX_PTP_SLOWDOWNS {
            let peak = self.peak_flange_speed(start, &path);
            if peak <= limit {
                break;
            }
            // The peak falls as 1 / (duration − ramp): the part at speed is what stretches.
            let cruise = duration - ramp.min(duration / 2.0);
            duration = ramp + cruise * peak / limit * 1.01;
            path = self
                .sample_profile(duration, ramp, lerp)
                .unwrap_or_default();
        }
        path
    }

    /// The flange's fastest speed over a cycle of a planned path from `start` (mm/s).
    fn peak_flange_speed(&self, start: &Joints, path: &[(f64, Joints)]) -> f64 {
        let mut last = self.kr6.fk(start).translation();
        let mut peak: f64 = 0.0;
        for (_, q) in path {
            let p = self.kr6.fk(q).translation();
            peak = peak.max((p - last).norm() / self.cfg.cycle_s);
            last = p;
        }
        peak
    }

    /// Cycle-sampled profile of `duration` (rounded up to whole cycles): `(s, q)` pairs.
    fn sample_profile(
        &self,
        duration: f64,
        ramp: f64,
        mut q_of_s: impl FnMut(f64) -> Option<Joints>,
    ) -> Option<Vec<(f64, Joints)>> {
        if duration <= 0.0 {
            return Some(Vec::new());
        }
        let n = (duration / self.cfg.cycle_s).ceil().max(1.0) as usize;
        let total = n as f64 * self.cfg.cycle_s;
        let f = (ramp / total).min(0.5);
        (1..=n)
            .map(|k| {
                let s = trapezoid(k as f64 / n as f64, f);
                q_of_s(s).map(|q| (s, q))
            })
            .collect()
    }

    fn plan_lin(
        &self,
        start: &Joints,
        target: &CartesianTarget,
    ) -> Result<Vec<(f64, Joints)>, DeviceError> {
        let p0 = self.kr6.fk(start);
        let p1 = target.r_t_f;
        let (angle, dist) = p0.distance(&p1);
        if !(angle.is_finite() && dist.is_finite()) {
            return Err(refused("non-finite LIN target"));
        }
        let status = self.ik.status(&self.kr6, start);
        let (q0r, q1r) = (p0.iso.rotation, p1.iso.rotation);
        let (t0, t1) = (p0.translation(), p1.translation());
        let scale = self.speed.get();
        let path_speed =
            (self.cfg.lin_speed_mm_s * scale).min(self.speed.tcp_limit().unwrap_or(f64::INFINITY));
        let mut duration = (dist / path_speed).max(angle / (self.cfg.lin_ori_speed_rad_s * scale));
        let ramp = self.cfg.ramp_s;
        for _ in 0..4 {
            let base = duration.max(0.0);
            let total = base + if base >= ramp { ramp } else { base };
            let mut prev = *start;
            let mut failure = None;
            let path = self.sample_profile(total, ramp.min(total / 2.0), |s| {
                let rot: UnitQuaternion<f64> = q0r.slerp(&q1r, s);
                let pose = Pose {
                    iso: nalgebra::Isometry3::from_parts(t0.lerp(&t1, s).into(), rot),
                };
                match self.ik.solve(&pose, &prev) {
                    Ok(sols) => {
                        let best = sols.iter().filter(|x| x.status == status).min_by(|a, b| {
                            let ta = self.kr6.min_move_time(&prev, &a.joints);
                            let tb = self.kr6.min_move_time(&prev, &b.joints);
                            ta.total_cmp(&tb)
                        })?;
                        prev = best.joints;
                        Some(best.joints)
                    }
                    Err(e) => {
                        failure = Some(format!("LIN path leaves the workspace at s = {s:.3}: {e}"));
                        None
                    }
                }
            });
            let Some(path) = path else {
                return Err(refused(failure.unwrap_or_else(|| {
                    format!("LIN path cannot keep Status {status} (it crosses a singularity)")
                })));
            };
            // Joint speed needed per cycle, relative to the limits.
            let mut worst: f64 = 0.0;
            let mut last = *start;
            for (_, q) in &path {
                worst = worst.max(self.kr6.min_move_time(&last, q) / self.cfg.cycle_s);
                last = *q;
            }
            if worst <= 1.0 {
                return Ok(path);
            }
            if worst > MAX_LIN_SLOWDOWN {
                break;
            }
            duration = duration.max(self.cfg.cycle_s) * worst * 1.05;
        }
        Err(refused(
            "LIN path needs joint speeds beyond the limits (passes too close to a singularity)",
        ))
    }

    fn execute(&mut self, path: Vec<(f64, Joints)>) {
        let target = self.random_offset();
        let mut traj = self.trajectory.lock();
        let last = traj.last();
        let t_start = last.t_s.max(self.now_s);
        if last.t_s < t_start {
            traj.push(Sample {
                t_s: t_start,
                ..last
            });
        }
        let mut hardest: Option<ContactEvent> = None;
        for (k, (s, q)) in path.into_iter().enumerate() {
            let t_s = t_start + (k + 1) as f64 * self.cfg.cycle_s;
            let contact = self.guard.as_ref().and_then(|g| g.contact(&q, t_s));
            let broke = contact.as_ref().is_some_and(|c| c.stopped);
            if let Some(c) = contact
                && (broke || hardest.as_ref().is_none_or(|h| c.force_n > h.force_n))
            {
                hardest = Some(c);
            }
            traj.push(Sample {
                t_s,
                joints: q,
                offset_mm: last.offset_mm.lerp(&target, s),
            });
            if broke {
                self.halted = true;
                break;
            }
        }
        self.events.extend(hardest);
    }

    fn random_offset(&mut self) -> Vector3<f64> {
        let r = self.cfg.repeatability_mm;
        if r == 0.0 {
            return Vector3::zeros();
        }
        Vector3::from_fn(|_, _| {
            let z: f64 = StandardNormal.sample(&mut self.rng);
            z * r
        })
    }
}

impl Robot for SimRobot {
    fn command(&mut self, cmd: &MotionCommand) -> Result<(), DeviceError> {
        if self.halted {
            return Err(refused("halted by a contact stop: acknowledge first"));
        }
        let start = self.trajectory.lock().last().joints;
        let path = match cmd {
            MotionCommand::PtpJoints(q) => {
                self.kr6.check_limits(q).map_err(refused)?;
                self.plan_ptp(&start, q)
            }
            MotionCommand::Ptp(target) => {
                let q = self.resolve(target, &start).map_err(refused)?;
                self.plan_ptp(&start, &q)
            }
            MotionCommand::Lin(target) => self.plan_lin(&start, target)?,
        };
        self.execute(path);
        Ok(())
    }

    fn state(&mut self) -> Result<RobotState, DeviceError> {
        let traj = self.trajectory.lock();
        let s = traj.at(self.now_s);
        Ok(RobotState {
            joints: s.joints,
            r_t_f: self.kr6.fk(&s.joints),
            moving: traj.last().t_s > self.now_s,
            time_s: self.now_s,
        })
    }

    fn wait_idle(&mut self, timeout_s: f64) -> Result<RobotState, DeviceError> {
        let end = self.motion_end_s();
        if end - self.now_s > timeout_s {
            self.advance(timeout_s);
            return Err(DeviceError::timeout(format!(
                "motion still running at t = {:.3} s (ends at {end:.3} s)",
                self.now_s
            )));
        }
        self.advance_to(end);
        self.state()
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        self.trajectory.lock().truncate_after(self.now_s);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A KR6 at `q0` (degrees), exact (no repeatability draw).
    fn robot(q0: [f64; 6]) -> SimRobot {
        let kr6 = Arc::new(Kr6::load().unwrap());
        let ik = Arc::new(Kr6Ik::new(&kr6).unwrap());
        let home = q0.map(f64::to_radians);
        let cfg = ControllerConfig {
            repeatability_mm: 0.0,
            ..ControllerConfig::default()
        };
        SimRobot::new(kr6, ik, cfg, home, TrajectoryHandle::at_rest(home)).unwrap()
    }

    /// A long PTP from home (A1 by 90°, A2 and A3 by 20°, A5 by 30°) at a speed scale
    /// and flange limit: (peak flange speed over a cycle in mm/s, duration in s).
    fn long_ptp(scale: f64, limit: Option<f64>) -> (f64, f64) {
        let mut r = robot([0.0, -90.0, 90.0, 0.0, 0.0, 0.0]);
        r.speed_scale().set(scale).unwrap();
        r.speed_scale().set_tcp_limit(limit).unwrap();
        let start = r.state().unwrap().joints;
        let goal = [90.0, -70.0, 70.0, 0.0, 30.0, 0.0].map(f64::to_radians);
        r.command(&MotionCommand::PtpJoints(goal)).unwrap();
        let samples: Vec<(f64, Joints)> = r
            .joint_stream(0.0, f64::INFINITY)
            .iter()
            .map(|s| (s.t_s, s.joints))
            .collect();
        (r.peak_flange_speed(&start, &samples), r.motion_end_s())
    }

    #[test]
    fn a_flange_speed_limit_caps_ptp_and_scales_with_the_override() {
        let (free, free_s) = long_ptp(1.0, None);
        let (t1, t1_s) = long_ptp(1.0, Some(250.0));
        let (t1_30, _) = long_ptp(0.3, Some(0.3 * 250.0));
        eprintln!(
            "long PTP: {free:.0} mm/s in {free_s:.2} s unlimited, {t1:.1} mm/s in {t1_s:.2} s at 250, {t1_30:.1} mm/s at 30 %"
        );
        // Unlimited, the axis speeds take the flange far beyond T1's limit.
        assert!(free > 500.0, "{free}");
        // Each slow-down aims 1 % under the limit; the peak over a 12 ms cycle may not
        // exceed it (0.1 % for the profile's rounding to whole cycles).
        assert!(t1 <= 250.0 * 1.001 && t1 > 0.9 * 250.0, "{t1}");
        assert!(t1_s > free_s, "{t1_s} vs {free_s}");
        assert!((t1_30 / t1 - 0.3).abs() < 0.3 * 0.05, "{t1_30} vs {t1}");
        // No limit set: as before (the same plan as unlimited).
        assert_eq!(long_ptp(1.0, None), (free, free_s));
    }

    #[test]
    fn a_flange_speed_limit_caps_lin_and_bad_limits_are_refused() {
        // Away from the wrist singularity (A5 = 0) a straight line can pass.
        let mut r = robot([0.0, -80.0, 100.0, 0.0, 45.0, 0.0]);
        r.speed_scale().set_tcp_limit(Some(100.0)).unwrap();
        let start = r.state().unwrap();
        let goal = Pose::from_translation(Vector3::new(0.0, 200.0, 0.0)) * start.r_t_f;
        r.command(&MotionCommand::Lin(CartesianTarget {
            r_t_f: goal,
            status: None,
            turn: None,
        }))
        .unwrap();
        let samples: Vec<(f64, Joints)> = r
            .joint_stream(0.0, f64::INFINITY)
            .iter()
            .map(|s| (s.t_s, s.joints))
            .collect();
        let peak = r.peak_flange_speed(&start.joints, &samples);
        // 100 mm/s, not the controller's 250, to the profile's rounding to whole cycles.
        assert!(peak <= 100.0 * 1.01 && peak > 95.0, "{peak}");
        for bad in [0.0, -1.0, f64::NAN] {
            assert!(r.speed_scale().set_tcp_limit(Some(bad)).is_err());
        }
        assert_eq!(r.speed_scale().tcp_limit(), Some(100.0));
        r.speed_scale().set_tcp_limit(None).unwrap();
        assert_eq!(r.speed_scale().tcp_limit(), None);
    }
}
