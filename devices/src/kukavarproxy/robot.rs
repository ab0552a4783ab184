//! `KukaRobot`: the core's [`Robot`] over KukaVarProxy, through the variables of a typical
//! KRC4 motion program (see `docs/kukavarproxy.md` for the KRL side).
//!
//! A motion is: write the target (`COM_E6POS` or `COM_E6AXIS`, idempotent), then write the
//! trigger `COM_ACTION` (1 PTP to `COM_E6POS`, 2 PTP to `COM_E6AXIS`, 3 LIN to `COM_E6POS`),
//! which the program resets to 0 when the motion has finished. The trigger is never resent
//! blindly: if its reply is lost, the robot's state decides whether it was applied.

use super::client::{ClientConfig, KukaVarProxyClient, KvpError};
use super::values::{E6Axis, E6Pos, KrlValue, ValueError};
use navtwin_core::{DeviceError, MotionCommand, Robot, RobotState};
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};

/// `COM_ACTION` value: PTP to `COM_E6POS`.
pub const ACTION_PTP_E6POS: i32 = 1;
/// `COM_ACTION` value: PTP to `COM_E6AXIS`.
pub const ACTION_PTP_E6AXIS: i32 = 2;
/// `COM_ACTION` value: LIN to `COM_E6POS`.
pub const ACTION_LIN_E6POS: i32 = 3;

/// The controller variables the adapter (and the emulator) use; names are configurable.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct KrcVariables {
    /// Actual Cartesian pose, E6POS (system variable `$POS_ACT`).
    pub pos_act: String,
    /// Actual axis angles, E6AXIS (system variable `$AXIS_ACT`).
    pub axis_act: String,
    /// Program override in percent, INT (system variable `$OV_PRO`).
    pub ov_pro: String,
    /// Cartesian target, E6POS global of the motion program.
    pub com_e6pos: String,
    /// Axis target, E6AXIS global of the motion program.
    pub com_e6axis: String,
    /// Motion trigger, INT: 1 PTP E6POS, 2 PTP E6AXIS, 3 LIN E6POS; 0 when finished.
    pub com_action: String,
    /// Stop request, BOOL: TRUE makes the program's interrupt brake and clear `com_action`.
    pub com_stop: String,
    /// Heartbeat, INT: a counter the adapter writes at every state read and command; the
    /// program stops a motion when it has not changed for its timeout (200 ms by default).
    pub heartbeat: String,
}

impl Default for KrcVariables {
    fn default() -> Self {
        Self {
            pos_act: "$POS_ACT".into(),
            axis_act: "$AXIS_ACT".into(),
            ov_pro: "$OV_PRO".into(),
            com_e6pos: "COM_E6POS".into(),
            com_e6axis: "COM_E6AXIS".into(),
            com_action: "COM_ACTION".into(),
            com_stop: "COM_STOP".into(),
            heartbeat: "COM_HEARTBEAT".into(),
        }
    }
}

/// Configuration of a [`KukaRobot`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct KukaRobotConfig {
    /// The proxy link.
    pub client: ClientConfig,
    /// The variable names.
    pub variables: KrcVariables,
    /// Polling period of `wait_idle` (ms).
    pub poll_interval_ms: u64,
    /// Position tolerance for "the robot is at the target" (mm) after a lost trigger reply.
    pub at_target_mm: f64,
    /// Angle tolerance for the same check (degrees, per axis or of the rotation).
    pub at_target_deg: f64,
}

impl Default for KukaRobotConfig {
    fn default() -> Self {
        Self {
            client: ClientConfig::default(),
            variables: KrcVariables::default(),
            poll_interval_ms: 20,
            at_target_mm: 0.1,
            at_target_deg: 0.05,
        }
    }
}

/// A KUKA robot behind KukaVarProxy, commanded through a motion program's variables.
pub struct KukaRobot {
    client: KukaVarProxyClient,
    config: KukaRobotConfig,
    started: Instant,
    /// The heartbeat's last value written.
    beat: i32,
}

fn value_error(name: &str) -> impl Fn(ValueError) -> DeviceError + '_ {
    move |e| DeviceError::Protocol(format!("{name}: {e}"))
}

impl KukaRobot {
    /// An adapter with this configuration; it connects at the first request.
    pub fn new(config: KukaRobotConfig) -> Self {
        Self {
            client: KukaVarProxyClient::new(config.client.clone()),
            config,
            started: Instant::now(),
            beat: 0,
        }
    }

    /// Writes the next heartbeat value (1, 2, …, wrapping past `i32::MAX` to 1). Its reply
    /// is not handed to the reply tap: it carries nothing a replay uses (a failure is the
    /// failure of the call that wrote it).
    fn heartbeat(&mut self) -> Result<(), DeviceError> {
        self.beat = self.beat.checked_add(1).unwrap_or(1);
        let name = self.config.variables.heartbeat.clone();
        self.client
            .write_untapped(&name, &self.beat.to_string())
            .map(|_| ())
            .map_err(Into::into)
    }

    /// The heartbeat's last value written (0 before the first).
    pub fn heartbeat_value(&self) -> i32 {
        self.beat
    }

    /// The proxy client (e.g. to install a reply tap or read other variables).
    pub fn client_mut(&mut self) -> &mut KukaVarProxyClient {
        &mut self.client
    }

    /// The program override `$OV_PRO` (percent).
    pub fn override_percent(&mut self) -> Result<i32, DeviceError> {
        Ok(self.client.read_value(&self.config.variables.ov_pro)?)
    }

    /// Sets the program override `$OV_PRO` (percent, 0–100).
    pub fn set_override_percent(&mut self, percent: i32) -> Result<(), DeviceError> {
        if !(0..=100).contains(&percent) {
            return Err(DeviceError::Refused(format!(
                "override {percent} % is outside 0–100"
            )));
        }
        let name = self.config.variables.ov_pro.clone();
        self.write_idempotent(&name, &percent.to_string())
    }

    fn action(&mut self) -> Result<i32, DeviceError> {
        Ok(self.client.read_value(&self.config.variables.com_action)?)
    }

    /// Writes a value that may safely be written twice: retried once if its reply was lost.
    fn write_idempotent(&mut self, name: &str, value: &str) -> Result<(), DeviceError> {
        match self.client.write(name, value) {
            Err(KvpError::Indeterminate { .. }) => {
                Ok(self.client.write(name, value).map(|_| ())?)
            }
            other => Ok(other.map(|_| ())?),
        }
    }

    /// Whether the robot stands at the commanded target, within the configured tolerances.
    fn at_target(&mut self, cmd: &MotionCommand) -> Result<bool, DeviceError> {
        let vars = self.config.variables.clone();
        match cmd {
            MotionCommand::PtpJoints(j) => {
                let actual: E6Axis = self.client.read_value(&vars.axis_act)?;
                Ok(actual
                    .joints()
                    .iter()
                    .zip(j)
                    .all(|(a, b)| (a - b).abs().to_degrees() <= self.config.at_target_deg))
            }
            MotionCommand::Ptp(t) | MotionCommand::Lin(t) => {
                let actual: E6Pos = self.client.read_value(&vars.pos_act)?;
                let actual = actual.to_target().map_err(value_error(&vars.pos_act))?;
                let (angle, dist) = actual.r_t_f.distance(&t.r_t_f);
                Ok(dist <= self.config.at_target_mm
                    && angle.to_degrees() <= self.config.at_target_deg)
            }
        }
    }

    /// Writes the trigger. If its reply is lost, the controller's state tells whether it was
    /// applied: `COM_ACTION` ≠ 0 means the motion runs; 0 with the robot at the target means
    /// it ran; 0 elsewhere means the write never arrived, and only then it is sent again.
    fn trigger(&mut self, action: i32, cmd: &MotionCommand) -> Result<(), DeviceError> {
        let name = self.config.variables.com_action.clone();
        let mut lost = None;
        for _ in 0..2 {
            match self.client.write(&name, &action.to_string()) {
                Ok(_) => return Ok(()),
                Err(KvpError::Indeterminate { reason, .. }) => {
                    if self.action()? != 0 || self.at_target(cmd)? {
                        return Ok(());
                    }
                    lost = Some(reason);
                }
                // A resend refused as busy: the lost write did arrive, only late.
                Err(KvpError::Refused { .. }) if lost.is_some() && self.action()? != 0 => {
                    return Ok(());
                }
                Err(e) => return Err(e.into()),
            }
        }
        Err(DeviceError::Disconnected(format!(
            "trigger {name} = {action} lost twice: {}",
            lost.unwrap_or_default()
        )))
    }
}

impl Robot for KukaRobot {
    fn command(&mut self, cmd: &MotionCommand) -> Result<(), DeviceError> {
        self.heartbeat()?;
        let vars = self.config.variables.clone();
        let busy = self.action()?;
        if busy != 0 {
            return Err(DeviceError::Refused(format!(
                "a motion is in progress ({} = {busy})",
                vars.com_action
            )));
        }
        let (name, value, action) = match cmd {
            MotionCommand::PtpJoints(j) => {
                let v = E6Axis::from_joints(j).and_then(|a| a.to_krl());
                (&vars.com_e6axis, v, ACTION_PTP_E6AXIS)
            }
            MotionCommand::Ptp(t) => {
                let v = E6Pos::from_target(t).and_then(|p| p.to_krl());
                (&vars.com_e6pos, v, ACTION_PTP_E6POS)
            }
            MotionCommand::Lin(t) => {
                let v = E6Pos::from_target(t).and_then(|p| p.to_krl());
                (&vars.com_e6pos, v, ACTION_LIN_E6POS)
            }
        };
        let value = value.map_err(|e| DeviceError::Refused(format!("{name}: {e}")))?;
        self.write_idempotent(name, &value)?;
        self.trigger(action, cmd)
    }

    /// Writes the heartbeat first (the service reads the state once per step, so the
    /// counter changes every step while the service runs).
    fn state(&mut self) -> Result<RobotState, DeviceError> {
        self.heartbeat()?;
        let vars = self.config.variables.clone();
        let axes: E6Axis = self.client.read_value(&vars.axis_act)?;
        let pos: E6Pos = self.client.read_value(&vars.pos_act)?;
        let r_t_f = pos.to_target().map_err(value_error(&vars.pos_act))?.r_t_f;
        let moving = self.action()? != 0;
        Ok(RobotState {
            joints: axes.joints(),
            r_t_f,
            moving,
            time_s: self.started.elapsed().as_secs_f64(),
        })
    }

    fn wait_idle(&mut self, timeout_s: f64) -> Result<RobotState, DeviceError> {
        let timeout = Duration::try_from_secs_f64(timeout_s.max(0.0))
            .map_err(|_| DeviceError::Refused(format!("timeout {timeout_s} s")))?;
        let deadline = Instant::now() + timeout;
        let period = Duration::from_millis(self.config.poll_interval_ms.max(1));
        loop {
            self.heartbeat()?;
            if self.action()? == 0 {
                return self.state();
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(DeviceError::Timeout(format!(
                    "motion still running after {timeout_s} s"
                )));
            }
            std::thread::sleep(period.min(deadline - now));
        }
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        let name = self.config.variables.com_stop.clone();
        self.write_idempotent(&name, "TRUE")
    }
}
