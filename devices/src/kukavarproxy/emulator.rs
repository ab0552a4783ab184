//! A KukaVarProxy emulator: serves the proxy protocol for any [`Robot`], with the system
//! variables `$POS_ACT`, `$AXIS_ACT`, `$OV_PRO`, `$MODE_OP` and the variables of
//! `krl/navtwin_server.dat` ([`VARIABLES`](super::robot::VARIABLES)), and runs the state
//! machine of `krl/navtwin_server.src` around the robot, so that clients written for the lab
//! (py-openshowvar, our client) drive a simulated robot unchanged and see the program's
//! outcomes.
//!
//! Threads: one accepts connections, one per connection serves requests, one polls the
//! robot's `state()` every `poll_interval_ms` (this is what advances a robot whose time
//! follows the wall clock, and what ends a motion). All share the robot behind one mutex,
//! so requests are served one at a time, as by the proxy.
//!
//! The program's states ([`ProgramState`]), each request accepted or refused by the state
//! as `navtwin_server.src` does:
//!
//! | state | `COM_ACTION` = a ≠ 0 | `COM_STOP` = TRUE | poll |
//! |---|---|---|---|
//! | `Idle` (at `WAIT FOR`) | `nt_check`: run → `Moving`, `COM_STATUS` 1; refused → `COM_STATUS` = the code, `COM_ACTION` 0 | cleared (nothing to brake) | — |
//! | `Moving` | stored, not acted on (the program clears it at the end) | robot stopped → `Braking` (stopped) | heartbeat silent → robot stopped → `Braking` (heartbeat lost); motion ended → the approach's LIN, or `COM_STATUS` 2, `COM_ACTION` 0 → `Idle` |
//! | `Braking` | stored, not acted on | — | after `brake_ms`: `COM_STOP` FALSE, `COM_STATUS` 3 or 4, `COM_ACTION` 0 → `Idle` |
//!
//! The heartbeat watch is armed from the start: until the first change of `COM_HEARTBEAT`,
//! and whenever it has not changed for the timeout, a trigger is refused with status 10.

use super::codec::{self, MODE_READ, MODE_WRITE, Reply, RequestKind};
use super::robot::{
    ACTION_APPROACH, ACTION_LIN_E6POS, ACTION_PTP_E6AXIS, ACTION_PTP_E6POS, KrcVariables, MM_PER_M,
    ProgramSettings, ProgramStatus, names,
};
use super::values::{E6Axis, E6Pos, KrlValue};
use crate::stamp_log::{Stamp, StampLog};
use navtwin_core::device::{kuka_turn, kuka_wrist_bit};
use navtwin_core::envelope::{OperatingMode, T1_SPEED_LIMIT_MM_S};
use navtwin_core::{DeviceError, Joints, MotionCommand, Robot, RobotState};
use serde::{Deserialize, Serialize};
use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How often blocked threads look at the stop flag.
const STOP_CHECK: Duration = Duration::from_millis(20);

/// Computes KUKA Status bits 0 and 1 (which need the kinematics) from the axis angles.
pub type StatusFn = Box<dyn Fn(&Joints) -> u8 + Send>;

/// Sets the wrapped robot's speed scale in (0, 1] for the motions it is commanded next
/// (e.g. `navtwin_sim::controller::SpeedScale::set`): how the emulator applies `$OV_PRO`
/// and the program's speeds.
pub type SpeedScaleFn = Box<dyn FnMut(f64) -> Result<(), DeviceError> + Send>;

/// Limits the wrapped robot's TCP speed (mm/s; `None`: no limit) for the motions it is
/// commanded next (e.g. `navtwin_sim::controller::SpeedScale::set_tcp_limit`): how the
/// emulator applies T1's reduced speed.
pub type TcpLimitFn = Box<dyn FnMut(Option<f64>) -> Result<(), DeviceError> + Send>;

/// Where the emulator listens and how it behaves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EmulatorConfig {
    /// Address to bind (loopback by default).
    pub bind: String,
    /// Port (KukaVarProxy's is 7000; 0 picks a free one).
    pub port: u16,
    /// The program's variable names.
    pub variables: KrcVariables,
    /// Robot polling period (ms).
    pub poll_interval_ms: u64,
    /// Connections served at once; further ones are closed at once (the proxy allows 10).
    pub max_clients: usize,
    /// A connection idle this long is closed (ms; the proxy uses 30 s).
    pub idle_timeout_ms: u64,
    /// The program's settings, served as the `NT_…` variables and applied to every motion
    /// (the heartbeat timeout among them).
    pub settings: ProgramSettings,
    /// The operating mode `$MODE_OP` reports.
    pub mode: OperatingMode,
    /// `$OV_PRO` at start (%).
    pub override_percent: i32,
    /// From `COM_STOP` (or the heartbeat's timeout) to the program's acknowledgement (ms):
    /// by default two 12 ms interpreter cycles, the interrupt's latency. The emulated robot
    /// stops at once; a KRC4 brakes along its ramp (measure it: krl/README.md, T1 step 6).
    pub brake_ms: u64,
    /// The wrapped robot's LIN speed at speed scale 1 (mm/s; navtwin-sim's controller
    /// default): a LIN runs at scale `override · min(1, NT_VEL_CP / this)`.
    pub robot_lin_speed_mm_s: f64,
    /// Where to log each motion command's trigger as it arrives (a write of a non-zero
    /// `COM_ACTION`, keyed by its value; [`crate::stamp_log`], the clocks read when the
    /// `read` that brought it returned); none by default.
    pub command_log: Option<PathBuf>,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        Self {
            bind: "127.0.0.1".into(),
            port: 7000,
            variables: KrcVariables::default(),
            poll_interval_ms: 10,
            max_clients: 10,
            idle_timeout_ms: 30_000,
            settings: ProgramSettings::default(),
            mode: OperatingMode::T1,
            override_percent: 100,
            brake_ms: 24,
            robot_lin_speed_mm_s: 250.0,
            command_log: None,
        }
    }
}

/// Where `navtwin_server` stands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ProgramState {
    /// Waiting for a command (`WAIT FOR COM_ACTION <> 0`).
    Idle,
    /// A command runs; for the approach, `to_standoff` while the PTP to the stand-off runs.
    Moving {
        /// The `COM_ACTION` taken.
        action: i32,
        /// True during the approach's first motion.
        to_standoff: bool,
    },
    /// An interrupt routine brakes: `COM_ACTION` stays ≠ 0 until `until`, then `outcome`.
    Braking {
        /// When the routine has run.
        until: Instant,
        /// [`ProgramStatus::Stopped`] or [`ProgramStatus::HeartbeatLost`].
        outcome: ProgramStatus,
    },
}

/// The emulated controller: the robot and the program's variables.
struct Controller {
    robot: Box<dyn Robot + Send>,
    vars: KrcVariables,
    settings: ProgramSettings,
    mode: OperatingMode,
    brake: Duration,
    robot_lin_speed_mm_s: f64,
    status_fn: Option<StatusFn>,
    speed_fn: Option<SpeedScaleFn>,
    /// The speed scale last applied to the robot (1 until a [`SpeedScaleFn`] set another).
    applied_scale: f64,
    limit_fn: Option<TcpLimitFn>,
    /// The TCP speed limit last applied to the robot (none until a [`TcpLimitFn`] set one).
    applied_limit: Option<f64>,
    last: Option<RobotState>,
    state: ProgramState,
    com_e6pos: E6Pos,
    com_standoff: E6Pos,
    com_e6axis: E6Axis,
    com_action: i32,
    com_stop: bool,
    com_status: ProgramStatus,
    com_tool_no: i32,
    com_base_no: i32,
    ov_pro: i32,
    /// The heartbeat's value (`NT_HB_LAST`) and when it last changed (`None`: not since start).
    heartbeat: (i32, Option<Instant>),
    /// Motions the heartbeat rule stopped.
    heartbeat_stops: u64,
}

fn is(name: &str, var: &str) -> bool {
    name.eq_ignore_ascii_case(var)
}

/// A value as KRL text (`None` if it has none: a non-finite number).
fn krl<T: KrlValue>(v: T) -> Option<String> {
    v.to_krl().ok()
}

impl Controller {
    /// True when the watch finds the heartbeat silent: never changed since start, or not
    /// for `NT_HB_TIMEOUT_MS` (`$TIMER_FLAG[16]`).
    fn heartbeat_silent(&self) -> bool {
        let limit =
            Duration::from_millis(u64::try_from(self.settings.heartbeat_timeout_ms).unwrap_or(0));
        self.heartbeat.1.is_none_or(|t| t.elapsed() > limit)
    }

    /// The command ends: the status first, then the trigger (as `nt_serve`).
    fn finish(&mut self, status: ProgramStatus) {
        self.com_status = status;
        self.com_action = 0;
        self.state = ProgramState::Idle;
    }

    /// Stops the robot for an interrupt routine, which acknowledges after `brake_ms`.
    fn brake(&mut self, outcome: ProgramStatus) {
        if let Err(e) = self.robot.stop() {
            tracing::warn!(%e, "KukaVarProxy emulator: the robot did not stop");
        }
        self.state = ProgramState::Braking {
            until: Instant::now() + self.brake,
            outcome,
        };
    }

    /// Polls the robot and advances the program: a silent heartbeat brakes a motion, a
    /// finished motion ends the command (or starts the approach's LIN), a braking routine
    /// acknowledges.
    fn refresh(&mut self) -> Option<RobotState> {
        if let Ok(s) = self.robot.state() {
            self.last = Some(s);
        }
        match self.state {
            ProgramState::Moving { .. } if self.heartbeat_silent() => {
                self.heartbeat_stops += 1;
                tracing::warn!("KukaVarProxy emulator: heartbeat lost, motion braked");
                self.brake(ProgramStatus::HeartbeatLost);
            }
            ProgramState::Moving {
                action,
                to_standoff,
            } if self.last.is_some_and(|s| !s.moving) => {
                if to_standoff {
                    let lin = self.com_e6pos.to_target().map(MotionCommand::Lin);
                    match lin.ok().map(|cmd| self.start(&cmd)) {
                        Some(Ok(())) => {
                            self.state = ProgramState::Moving {
                                action,
                                to_standoff: false,
                            };
                        }
                        Some(Err(code)) => self.finish(code),
                        None => self.finish(ProgramStatus::Unreachable),
                    }
                } else {
                    self.finish(ProgramStatus::Done);
                }
            }
            ProgramState::Braking { until, outcome } if Instant::now() >= until => {
                self.com_stop = false;
                self.finish(outcome);
            }
            _ => {}
        }
        self.last
    }

    fn pos_act(&mut self) -> Option<E6Pos> {
        let s = self.refresh()?;
        let bits01 = self.status_fn.as_ref().map_or(0, |f| f(&s.joints) & 0b11);
        Some(E6Pos {
            pose: s.r_t_f.to_kuka(),
            s: Some(bits01 | kuka_wrist_bit(s.joints[4])),
            t: Some(kuka_turn(&s.joints)),
            e: [0.0; 6],
        })
    }

    /// The value of a variable, `None` if it is unknown or cannot be read.
    fn read(&mut self, name: &str) -> Option<String> {
        let v = &self.vars;
        let p = &self.settings;
        if is(name, "PING") {
            Some("PONG".into())
        } else if is(name, &v.pos_act) {
            self.pos_act().and_then(krl)
        } else if is(name, &v.axis_act) {
            let s = self.refresh()?;
            E6Axis::from_joints(&s.joints).ok().and_then(krl)
        } else if is(name, &v.ov_pro) {
            krl(self.ov_pro)
        } else if is(name, &v.mode_op) {
            krl(self.mode)
        } else if is(name, &v.com_e6pos) {
            krl(self.com_e6pos)
        } else if is(name, &v.com_standoff) {
            krl(self.com_standoff)
        } else if is(name, &v.com_e6axis) {
            krl(self.com_e6axis)
        } else if is(name, &v.com_action) {
            self.refresh();
            krl(self.com_action)
        } else if is(name, &v.com_stop) {
            self.refresh();
            krl(self.com_stop)
        } else if is(name, &v.com_status) {
            self.refresh();
            krl(self.com_status.code())
        } else if is(name, &v.heartbeat) || is(name, names::NT_HB_LAST) {
            krl(self.heartbeat.0)
        } else if is(name, &v.com_tool_no) {
            krl(self.com_tool_no)
        } else if is(name, &v.com_base_no) {
            krl(self.com_base_no)
        } else if is(name, names::NT_TOOL_NO) {
            krl(p.tool_no)
        } else if is(name, names::NT_BASE_NO) {
            krl(p.base_no)
        } else if is(name, names::NT_VEL_CP) {
            krl(p.vel_cp_mm_s / MM_PER_M)
        } else if is(name, names::NT_ACC_CP) {
            krl(p.acc_cp_mm_s2 / MM_PER_M)
        } else if is(name, names::NT_VEL_AXIS) {
            krl(p.vel_axis_percent)
        } else if is(name, names::NT_ACC_AXIS) {
            krl(p.acc_axis_percent)
        } else if is(name, names::NT_OV_PRO_MAX) {
            krl(p.ov_pro_max_percent)
        } else if is(name, names::NT_HB_TIMEOUT_MS) {
            krl(p.heartbeat_timeout_ms)
        } else {
            None
        }
    }

    /// Applies a write; false if refused: an unknown variable, one only the controller
    /// writes (`$POS_ACT`, `$AXIS_ACT`, `$MODE_OP`, `COM_STATUS`, the `NT_…` settings — a
    /// real KRC accepts writes to the last two; the emulator is stricter), or a malformed
    /// value. Commands the program refuses are accepted writes: the refusal is `COM_STATUS`.
    fn write(&mut self, name: &str, value: &str) -> bool {
        let v = &self.vars;
        if is(name, &v.ov_pro) {
            match i32::parse_krl(value) {
                Ok(p) if (0..=100).contains(&p) => self.ov_pro = p,
                _ => return false,
            }
        } else if is(name, &v.com_e6pos) || is(name, &v.com_standoff) {
            let Ok(p) = E6Pos::parse_krl(value) else {
                return false;
            };
            let slot = if is(name, &v.com_e6pos) {
                &mut self.com_e6pos
            } else {
                &mut self.com_standoff
            };
            // KRL keeps the components an aggregate leaves out: an E6POS written without S
            // or T keeps the previous ones (krl/README.md, "Tool, base, Status and Turn").
            *slot = E6Pos {
                s: p.s.or(slot.s),
                t: p.t.or(slot.t),
                ..p
            };
        } else if is(name, &v.com_e6axis) {
            match E6Axis::parse_krl(value) {
                Ok(a) => self.com_e6axis = a,
                Err(_) => return false,
            }
        } else if is(name, &v.com_tool_no) || is(name, &v.com_base_no) {
            let Ok(n) = i32::parse_krl(value) else {
                return false;
            };
            if is(name, &v.com_tool_no) {
                self.com_tool_no = n;
            } else {
                self.com_base_no = n;
            }
        } else if is(name, &v.heartbeat) {
            match i32::parse_krl(value) {
                // The watch restarts its timer at a change only (navtwin_sps.src).
                Ok(b) if b != self.heartbeat.0 => self.heartbeat = (b, Some(Instant::now())),
                Ok(_) => {}
                Err(_) => return false,
            }
        } else if is(name, &v.com_action) {
            let Ok(a) = i32::parse_krl(value) else {
                return false;
            };
            self.trigger(a);
        } else if is(name, &v.com_stop) {
            let Ok(stop) = bool::parse_krl(value) else {
                return false;
            };
            self.stop_request(stop);
        } else {
            return false;
        }
        true
    }

    /// `COM_STOP` written: interrupt 20 fires on TRUE and its routine `BRAKE`s. During a
    /// motion the program acknowledges after `brake_ms`; while idle (at `WAIT FOR`, the
    /// interrupts on) the routine finds nothing to brake and clears the flag at once.
    fn stop_request(&mut self, stop: bool) {
        self.refresh();
        match self.state {
            ProgramState::Moving { .. } if stop => {
                self.com_stop = true;
                self.brake(ProgramStatus::Stopped);
            }
            ProgramState::Braking { .. } => self.com_stop = stop,
            ProgramState::Idle if stop => {
                if let Err(e) = self.robot.stop() {
                    tracing::warn!(%e, "KukaVarProxy emulator: the robot did not stop");
                }
                self.com_stop = false;
            }
            _ => self.com_stop = false,
        }
    }

    /// `COM_ACTION` written. Idle: the command is checked and started or refused; otherwise
    /// the value is only stored, as the running program does not look at it.
    fn trigger(&mut self, action: i32) {
        self.refresh();
        self.com_action = action;
        if self.state != ProgramState::Idle || action == 0 {
            return;
        }
        match self.check(action).and_then(|cmd| self.start(&cmd)) {
            Ok(()) => {
                self.com_status = ProgramStatus::Running;
                self.state = ProgramState::Moving {
                    action,
                    to_standoff: action == ACTION_APPROACH,
                };
            }
            Err(code) => self.finish(code),
        }
    }

    /// `nt_check`, in its order, and the first motion of the command.
    fn check(&self, action: i32) -> Result<MotionCommand, ProgramStatus> {
        if !(ACTION_PTP_E6POS..=ACTION_APPROACH).contains(&action) {
            return Err(ProgramStatus::UnknownAction);
        }
        if self.heartbeat_silent() {
            return Err(ProgramStatus::HeartbeatSilent);
        }
        let p = &self.settings;
        if self.com_tool_no != p.tool_no || self.com_base_no != p.base_no {
            return Err(ProgramStatus::ToolBaseMismatch);
        }
        if self.ov_pro > p.ov_pro_max_percent {
            return Err(ProgramStatus::OverrideTooHigh);
        }
        if let Some(why) = p.invalid() {
            tracing::warn!(why, "KukaVarProxy emulator: speed settings refused");
            return Err(ProgramStatus::SpeedSettingsInvalid);
        }
        if action == ACTION_APPROACH && self.com_standoff.s != self.com_e6pos.s {
            return Err(ProgramStatus::BranchMismatch);
        }
        let cartesian = |p: &E6Pos| p.to_target().map_err(|_| ProgramStatus::Unreachable);
        Ok(match action {
            ACTION_PTP_E6AXIS => MotionCommand::PtpJoints(self.com_e6axis.joints()),
            ACTION_LIN_E6POS => MotionCommand::Lin(cartesian(&self.com_e6pos)?),
            ACTION_APPROACH => MotionCommand::Ptp(cartesian(&self.com_standoff)?),
            _ => MotionCommand::Ptp(cartesian(&self.com_e6pos)?),
        })
    }

    /// The speed scale of a motion: `$OV_PRO` times the program's axis percentage (PTP) or
    /// its path speed relative to the robot's own LIN speed (LIN).
    fn speed_scale(&self, cmd: &MotionCommand) -> f64 {
        let ov = f64::from(self.ov_pro) / 100.0;
        match cmd {
            MotionCommand::Lin(_) => {
                ov * (self.settings.vel_cp_mm_s / self.robot_lin_speed_mm_s).min(1.0)
            }
            _ => ov * f64::from(self.settings.vel_axis_percent) / 100.0,
        }
    }

    /// The TCP speed limit of a motion (mm/s): in T1 the reduced speed, 250 mm/s, with
    /// `$OV_PRO` applied to it (as a KRC with `$RED_T1_OV_CP = TRUE`, KUKA's default: the
    /// programmed speed is first reduced to 250 mm/s, then overridden), for PTP and LIN
    /// alike; none in T2 and the automatic modes, which run at the programmed speeds.
    fn tcp_limit(&self) -> Option<f64> {
        (self.mode == OperatingMode::T1)
            .then(|| T1_SPEED_LIMIT_MM_S * f64::from(self.ov_pro) / 100.0)
    }

    /// Applies the speed scale and the TCP limit and commands the robot; a scale or limit it
    /// cannot apply is status 15, a motion it refuses status 14 (the KRC's `INVERSE` check,
    /// or a LIN it cannot make).
    fn start(&mut self, cmd: &MotionCommand) -> Result<(), ProgramStatus> {
        let scale = self.speed_scale(cmd);
        if scale != self.applied_scale {
            let applied = match self.speed_fn.as_mut() {
                Some(f) if scale > 0.0 => f(scale),
                _ => Err(DeviceError::refused(format!(
                    "speed scale {scale:.3}: the emulated robot has no speed control"
                ))),
            };
            if let Err(e) = applied {
                tracing::warn!(%e, "KukaVarProxy emulator: speed not applied, command refused");
                return Err(ProgramStatus::SpeedSettingsInvalid);
            }
            self.applied_scale = scale;
        }
        let limit = self.tcp_limit();
        if limit != self.applied_limit {
            if let Some(f) = self.limit_fn.as_mut()
                && let Err(e) = f(limit)
            {
                tracing::warn!(%e, "KukaVarProxy emulator: TCP speed limit not applied, command refused");
                return Err(ProgramStatus::SpeedSettingsInvalid);
            }
            self.applied_limit = limit;
        }
        self.robot.command(cmd).map_err(|e| {
            tracing::warn!(%e, "KukaVarProxy emulator: the robot refused the motion");
            ProgramStatus::Unreachable
        })
    }

    /// The reply to one request frame.
    fn answer(&mut self, id: u16, frame: &[u8]) -> Reply {
        let failed = |mode: u8, value: String| Reply {
            id,
            mode,
            value,
            ok: false,
        };
        match codec::decode_request(frame) {
            Ok(req) => match req.kind {
                RequestKind::Read => match self.read(&req.name) {
                    Some(value) => Reply {
                        id,
                        mode: MODE_READ,
                        value,
                        ok: true,
                    },
                    None => failed(MODE_READ, String::new()),
                },
                RequestKind::Write(value) => {
                    let ok = self.write(&req.name, &value);
                    Reply {
                        id,
                        mode: MODE_WRITE,
                        value,
                        ok,
                    }
                }
            },
            Err(_) => failed(frame.get(4).copied().unwrap_or(MODE_READ), String::new()),
        }
    }
}

struct Shared {
    controller: Mutex<Controller>,
    stop: AtomicBool,
    clients: AtomicUsize,
    config: EmulatorConfig,
    /// The command log, until the emulator stops.
    command_log: Mutex<Option<StampLog>>,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Controller> {
        // A robot that panicked leaves its last state; keep serving it rather than panic too.
        navtwin_core::sync::lock(&self.controller)
    }

    fn stopping(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// Logs the request if it is a motion command's trigger (a non-zero `COM_ACTION`).
    fn log_trigger(&self, frame: &[u8], stamp: Stamp) {
        let Ok(req) = codec::decode_request(frame) else {
            return;
        };
        if let RequestKind::Write(v) = &req.kind
            && req
                .name
                .eq_ignore_ascii_case(&self.config.variables.com_action)
            && let Ok(action) = v.trim().parse::<u64>()
            && action != 0
            && let Some(log) = navtwin_core::sync::lock(&self.command_log).as_mut()
        {
            log.record(action, stamp);
        }
    }
}

/// A KukaVarProxy emulator bound to its port, not yet serving.
pub struct KukaVarProxyEmulator {
    listener: TcpListener,
    shared: Arc<Shared>,
}

impl KukaVarProxyEmulator {
    /// Binds `config.bind:config.port` and wraps the robot. The targets `COM_E6POS` and
    /// `COM_E6AXIS` start at the robot's current pose, as a program's data list would, the
    /// E6POS without Status and Turn (none claimed until a client writes them).
    pub fn bind(config: EmulatorConfig, robot: Box<dyn Robot + Send>) -> std::io::Result<Self> {
        let listener = TcpListener::bind((config.bind.as_str(), config.port))?;
        listener.set_nonblocking(true)?;
        let command_log = config
            .command_log
            .as_deref()
            .map(StampLog::create)
            .transpose()?;
        let mut controller = Controller {
            robot,
            vars: config.variables.clone(),
            settings: config.settings,
            mode: config.mode,
            brake: Duration::from_millis(config.brake_ms),
            robot_lin_speed_mm_s: config.robot_lin_speed_mm_s,
            status_fn: None,
            speed_fn: None,
            applied_scale: 1.0,
            limit_fn: None,
            applied_limit: None,
            last: None,
            state: ProgramState::Idle,
            com_e6pos: E6Pos::default(),
            com_standoff: E6Pos::default(),
            com_e6axis: E6Axis::default(),
            com_action: 0,
            com_stop: false,
            com_status: ProgramStatus::Idle,
            // As the .dat: no command before the client has said which tool and base.
            com_tool_no: -1,
            com_base_no: -1,
            ov_pro: config.override_percent,
            heartbeat: (0, None),
            heartbeat_stops: 0,
        };
        if let Some(s) = controller.refresh() {
            controller.com_e6axis = E6Axis::from_joints(&s.joints).unwrap_or_default();
            // The pose without S/T: until a client writes them, a PTP takes the current
            // Status and the nearest Turn (Status bits 0 and 1 of `$POS_ACT` need
            // `with_status_bits`, installed after this).
            controller.com_e6pos = E6Pos {
                s: None,
                t: None,
                ..controller.pos_act().unwrap_or_default()
            };
            controller.com_standoff = controller.com_e6pos;
        }
        Ok(Self {
            listener,
            shared: Arc::new(Shared {
                controller: Mutex::new(controller),
                stop: AtomicBool::new(false),
                clients: AtomicUsize::new(0),
                config,
                command_log: Mutex::new(command_log),
            }),
        })
    }

    /// Uses the robot's kinematics for Status bits 0 and 1 of `$POS_ACT`; without it they
    /// read 0 (bit 2, A5 < 0, and the Turn bits come from the axis angles, by KUKA's rule
    /// at 0°: [`kuka_turn`], [`kuka_wrist_bit`]).
    pub fn with_status_bits(self, status: StatusFn) -> Self {
        self.shared.lock().status_fn = Some(status);
        self
    }

    /// Lets the emulator scale the wrapped robot's speed (`$OV_PRO` and the program's
    /// speeds, [`SpeedScaleFn`]). Without it, a command whose scale is not 1 is refused with
    /// status 15, rather than run at a speed the controller does not report.
    pub fn with_speed_scale(self, speed: SpeedScaleFn) -> Self {
        self.shared.lock().speed_fn = Some(speed);
        self
    }

    /// Lets the emulator limit the wrapped robot's TCP speed (T1's 250 mm/s,
    /// [`TcpLimitFn`]). Without it, a robot in T1 runs at its programmed speeds, and
    /// [`KukaVarProxyEmulator::spawn`] warns that T1 is not enforced.
    pub fn with_tcp_limit(self, limit: TcpLimitFn) -> Self {
        self.shared.lock().limit_fn = Some(limit);
        self
    }

    /// The bound address (useful with port 0).
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.listener.local_addr()
    }

    /// Starts serving in background threads.
    pub fn spawn(self) -> std::io::Result<EmulatorHandle> {
        let addr = self.listener.local_addr()?;
        {
            let c = self.shared.lock();
            if c.mode == OperatingMode::T1 && c.limit_fn.is_none() {
                tracing::warn!(
                    "KukaVarProxy emulator: $MODE_OP is T1 but the robot has no TCP speed limit: T1's 250 mm/s is not enforced"
                );
            }
        }
        let poller = {
            let shared = Arc::clone(&self.shared);
            std::thread::Builder::new()
                .name("kvp-emulator-poll".into())
                .spawn(move || poll_robot(&shared))?
        };
        let acceptor = {
            let shared = Arc::clone(&self.shared);
            let listener = self.listener;
            std::thread::Builder::new()
                .name("kvp-emulator-accept".into())
                .spawn(move || accept(&listener, &shared))?
        };
        Ok(EmulatorHandle {
            addr,
            shared: self.shared,
            threads: vec![poller, acceptor],
        })
    }
}

/// A running emulator; dropping it stops it.
pub struct EmulatorHandle {
    addr: SocketAddr,
    shared: Arc<Shared>,
    threads: Vec<JoinHandle<()>>,
}

impl EmulatorHandle {
    /// The address it serves.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Connections currently open.
    pub fn client_count(&self) -> usize {
        self.shared.clients.load(Ordering::Relaxed)
    }

    /// Motions stopped because the heartbeat stopped changing.
    pub fn heartbeat_stops(&self) -> u64 {
        self.shared.lock().heartbeat_stops
    }

    /// Blocks until the emulator stops (for a command-line `emulate` that runs until killed).
    pub fn wait(mut self) {
        self.join();
    }

    /// Stops serving, closes every connection and joins the threads.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        self.join();
        if let Some(log) = navtwin_core::sync::lock(&self.shared.command_log).take() {
            log.finish();
        }
    }

    fn join(&mut self) {
        for t in self.threads.drain(..) {
            // A thread that panicked has nothing left to clean up.
            let _ = t.join();
        }
    }
}

impl Drop for EmulatorHandle {
    fn drop(&mut self) {
        self.shutdown();
    }
}

fn poll_robot(shared: &Shared) {
    let period = Duration::from_millis(shared.config.poll_interval_ms.max(1));
    while !shared.stopping() {
        shared.lock().refresh();
        std::thread::sleep(period);
    }
}

fn accept(listener: &TcpListener, shared: &Arc<Shared>) {
    let mut connections: Vec<JoinHandle<()>> = Vec::new();
    while !shared.stopping() {
        match listener.accept() {
            Ok((stream, _)) => {
                connections.retain(|c| !c.is_finished());
                if shared.clients.load(Ordering::Relaxed) >= shared.config.max_clients {
                    continue; // dropped: the proxy disconnects clients beyond its maximum
                }
                shared.clients.fetch_add(1, Ordering::Relaxed);
                let s = Arc::clone(shared);
                let spawned = std::thread::Builder::new()
                    .name("kvp-emulator-conn".into())
                    .spawn(move || {
                        serve(stream, &s);
                        s.clients.fetch_sub(1, Ordering::Relaxed);
                    });
                match spawned {
                    Ok(handle) => connections.push(handle),
                    Err(_) => {
                        shared.clients.fetch_sub(1, Ordering::Relaxed);
                    }
                }
            }
            Err(e) if e.kind() == ErrorKind::WouldBlock => std::thread::sleep(STOP_CHECK),
            Err(_) => std::thread::sleep(STOP_CHECK),
        }
    }
    for c in connections {
        let _ = c.join();
    }
}

/// Serves one connection until the peer closes it, it idles out, or the emulator stops.
fn serve(mut stream: TcpStream, shared: &Shared) {
    if stream.set_nonblocking(false).is_err()
        || stream.set_read_timeout(Some(STOP_CHECK)).is_err()
        || stream.set_nodelay(true).is_err()
    {
        return;
    }
    let idle = Duration::from_millis(shared.config.idle_timeout_ms);
    let mut last_request = Instant::now();
    let mut buf: Vec<u8> = Vec::new();
    let mut chunk = [0u8; 4096];
    while !shared.stopping() && last_request.elapsed() < idle {
        match stream.read(&mut chunk) {
            Ok(0) => return,
            Ok(n) => buf.extend_from_slice(&chunk[..n]),
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => continue,
            Err(e) if e.kind() == ErrorKind::Interrupted => continue,
            Err(_) => return,
        }
        last_request = Instant::now();
        let stamp = shared.config.command_log.is_some().then(Stamp::now);
        while let Some((id, frame, len)) = codec::split_frame(&buf) {
            if let Some(s) = stamp {
                shared.log_trigger(frame, s);
            }
            let reply = shared.lock().answer(id, frame);
            buf.drain(..len);
            // An echo too long for the reply's u16 content length is refused without it.
            let bytes = codec::encode_reply(&reply).or_else(|_| {
                codec::encode_reply(&Reply {
                    value: String::new(),
                    ok: false,
                    ..reply
                })
            });
            // One write per reply: py-openshowvar takes a reply from a single recv(256).
            match bytes {
                Ok(bytes) if stream.write_all(&bytes).is_ok() => {}
                _ => return,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kukavarproxy::client::{ClientConfig, KukaVarProxyClient};
    use navtwin_core::Pose;
    use navtwin_testkit::{FakeRobot, Motion};

    /// A robot moving from a command until stopped (at joints the emulator's `$AXIS_ACT`
    /// and `$POS_ACT` can report), counting the stops.
    fn mover() -> FakeRobot {
        FakeRobot::new()
            .at([0.0, -1.5, 1.5, 0.0, 1.0, 0.0], Pose::identity())
            .moving(Motion::UntilStopped)
    }

    /// (moving, stops) of `robot`.
    fn moved(robot: &FakeRobot) -> (bool, usize) {
        (robot.is_moving(), robot.stops())
    }

    fn start(robot: &FakeRobot) -> (EmulatorHandle, KukaVarProxyClient) {
        let emu = KukaVarProxyEmulator::bind(
            EmulatorConfig {
                port: 0,
                ..EmulatorConfig::default()
            },
            Box::new(robot.clone()),
        )
        .and_then(KukaVarProxyEmulator::spawn)
        .unwrap();
        let mut client = KukaVarProxyClient::new(ClientConfig {
            port: emu.local_addr().port(),
            ..ClientConfig::default()
        });
        client.write("COM_TOOL_NO", "0").unwrap();
        client.write("COM_BASE_NO", "0").unwrap();
        (emu, client)
    }

    /// Beats once, then every 20 ms for `d`.
    fn beat_for(c: &mut KukaVarProxyClient, n: &mut i32, d: Duration) {
        let end = Instant::now() + d;
        loop {
            *n += 1;
            c.write("COM_HEARTBEAT", &n.to_string()).unwrap();
            if Instant::now() >= end {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn status(c: &mut KukaVarProxyClient) -> i32 {
        i32::parse_krl(&c.read("COM_STATUS").unwrap()).unwrap()
    }

    #[test]
    fn a_motion_stops_when_its_heartbeat_stops_and_waits_for_it_to_start() {
        let robot = mover();
        let (emu, mut c) = start(&robot);
        let mut n = 0;
        beat_for(&mut c, &mut n, Duration::ZERO);
        c.write("COM_ACTION", "2").unwrap();
        assert_eq!(status(&mut c), ProgramStatus::Running.code());
        // Beating: the motion goes on well past the timeout.
        beat_for(&mut c, &mut n, Duration::from_millis(400));
        assert_eq!(c.read("COM_ACTION").unwrap(), "2");
        assert_eq!(moved(&robot), (true, 0));
        // Silent from the last beat on: braked after the timeout and acknowledged `brake_ms`
        // later, within a few polls.
        beat_for(&mut c, &mut n, Duration::ZERO);
        let silent = Instant::now();
        while c.read("COM_ACTION").unwrap() != "0" {
            assert!(silent.elapsed() < Duration::from_secs(3), "never stopped");
            std::thread::sleep(Duration::from_millis(2));
        }
        let after = silent.elapsed();
        assert!(after >= Duration::from_millis(200), "{after:?}");
        assert_eq!(status(&mut c), ProgramStatus::HeartbeatLost.code());
        assert_eq!(moved(&robot), (false, 1));
        assert_eq!(emu.heartbeat_stops(), 1);
        // No new motion on a stale heartbeat: accepted write, refused command, reported.
        c.write("COM_ACTION", "2").unwrap();
        assert_eq!(c.read("COM_ACTION").unwrap(), "0");
        assert_eq!(status(&mut c), ProgramStatus::HeartbeatSilent.code());
        assert_eq!(moved(&robot), (false, 1));
        beat_for(&mut c, &mut n, Duration::ZERO);
        c.write("COM_ACTION", "2").unwrap();
        assert_eq!(status(&mut c), ProgramStatus::Running.code());
        emu.stop();
    }

    #[test]
    fn a_client_that_never_beats_cannot_move_the_robot() {
        let robot = mover();
        let (emu, mut c) = start(&robot);
        assert_eq!(status(&mut c), ProgramStatus::Idle.code());
        c.write("COM_ACTION", "2").unwrap();
        assert_eq!(c.read("COM_ACTION").unwrap(), "0");
        assert_eq!(status(&mut c), ProgramStatus::HeartbeatSilent.code());
        // The same value as at start is no beat either (the watch looks for a change).
        c.write("COM_HEARTBEAT", "0").unwrap();
        c.write("COM_ACTION", "2").unwrap();
        assert_eq!(status(&mut c), ProgramStatus::HeartbeatSilent.code());
        assert_eq!(moved(&robot), (false, 0));
        emu.stop();
    }

    /// The (speed scale, TCP limit) the emulator applies to a PTP in `mode` at `$OV_PRO`.
    fn pacing_of(mode: OperatingMode, ov_pro: i32) -> (f64, Option<f64>) {
        let robot = mover();
        let applied = Arc::new(Mutex::new((1.0, None)));
        let (scale, limit) = (Arc::clone(&applied), Arc::clone(&applied));
        let emu = KukaVarProxyEmulator::bind(
            EmulatorConfig {
                port: 0,
                mode,
                ..EmulatorConfig::default()
            },
            Box::new(robot.clone()),
        )
        .unwrap()
        .with_speed_scale(Box::new(move |s| {
            scale.lock().unwrap().0 = s;
            Ok(())
        }))
        .with_tcp_limit(Box::new(move |l| {
            limit.lock().unwrap().1 = l;
            Ok(())
        }))
        .spawn()
        .unwrap();
        let mut c = KukaVarProxyClient::new(ClientConfig {
            port: emu.local_addr().port(),
            ..ClientConfig::default()
        });
        for (name, value) in [
            ("COM_TOOL_NO", "0"),
            ("COM_BASE_NO", "0"),
            ("COM_HEARTBEAT", "1"),
        ] {
            c.write(name, value).unwrap();
        }
        c.write("$OV_PRO", &ov_pro.to_string()).unwrap();
        c.write("COM_ACTION", "2").unwrap();
        assert_eq!(status(&mut c), ProgramStatus::Running.code());
        emu.stop();
        *applied.lock().unwrap()
    }

    #[test]
    fn t1_limits_the_tcp_speed_to_250_mm_s_overridden_and_the_other_modes_do_not() {
        assert_eq!(pacing_of(OperatingMode::T1, 100), (1.0, Some(250.0)));
        assert_eq!(pacing_of(OperatingMode::T1, 30), (0.3, Some(75.0)));
        assert_eq!(pacing_of(OperatingMode::T2, 100), (1.0, None));
        assert_eq!(pacing_of(OperatingMode::Aut, 30), (0.3, None));
    }
}
