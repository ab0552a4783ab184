//! `KukaRobot`: the core's [`Robot`] over KukaVarProxy, through the variables of navtwin's
//! KRL program `krl/navtwin_server.src` (krl/README.md).
//!
//! A motion is: write the tool and base numbers and the target (`COM_E6POS` with S and T,
//! `COM_STANDOFF` or `COM_E6AXIS`, all idempotent), then the trigger `COM_ACTION` (1 PTP
//! `COM_E6POS`, 2 PTP `COM_E6AXIS`, 3 LIN `COM_E6POS`, 4 PTP `COM_STANDOFF` then LIN
//! `COM_E6POS`), then wait until the program has taken it: `COM_STATUS` says it runs, or
//! why it was refused. The program resets `COM_ACTION` to 0 when the command has ended. The
//! trigger is never resent blindly: if its reply is lost, the robot's state decides whether
//! it was applied.
//!
//! [`VARIABLES`] is the one list of the variables the client, the emulator and
//! `krl/navtwin_server.dat` share (a test compares it with the `.dat`).

use super::client::{ClientConfig, KukaVarProxyClient, KvpError};
use super::values::{E6Axis, E6Pos, KrlValue, ValueError};
use navtwin_core::envelope::{ControllerSpeed, OperatingMode};
use navtwin_core::{CartesianTarget, DeviceError, MotionCommand, Robot, RobotState};
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};

/// `COM_ACTION` value: PTP to `COM_E6POS`.
pub const ACTION_PTP_E6POS: i32 = 1;
/// `COM_ACTION` value: PTP to `COM_E6AXIS`.
pub const ACTION_PTP_E6AXIS: i32 = 2;
/// `COM_ACTION` value: LIN to `COM_E6POS`.
pub const ACTION_LIN_E6POS: i32 = 3;
/// `COM_ACTION` value: PTP to `COM_STANDOFF`, then LIN to `COM_E6POS` (the approach).
pub const ACTION_APPROACH: i32 = 4;

/// The default names of the variables (the `.dat`'s, and KSS's system variables).
pub mod names {
    /// Actual flange pose (system variable).
    pub const POS_ACT: &str = "$POS_ACT";
    /// Actual axis angles (system variable).
    pub const AXIS_ACT: &str = "$AXIS_ACT";
    /// Program override (system variable).
    pub const OV_PRO: &str = "$OV_PRO";
    /// Operating mode (system variable).
    pub const MODE_OP: &str = "$MODE_OP";
    /// The trigger.
    pub const COM_ACTION: &str = "COM_ACTION";
    /// The Cartesian target.
    pub const COM_E6POS: &str = "COM_E6POS";
    /// The approach's stand-off.
    pub const COM_STANDOFF: &str = "COM_STANDOFF";
    /// The axis target.
    pub const COM_E6AXIS: &str = "COM_E6AXIS";
    /// The stop request.
    pub const COM_STOP: &str = "COM_STOP";
    /// The heartbeat counter.
    pub const COM_HEARTBEAT: &str = "COM_HEARTBEAT";
    /// The tool number navtwin assumes.
    pub const COM_TOOL_NO: &str = "COM_TOOL_NO";
    /// The base number navtwin assumes.
    pub const COM_BASE_NO: &str = "COM_BASE_NO";
    /// The program's outcome code.
    pub const COM_STATUS: &str = "COM_STATUS";
    /// The tool the program selects.
    pub const NT_TOOL_NO: &str = "NT_TOOL_NO";
    /// The base the program selects.
    pub const NT_BASE_NO: &str = "NT_BASE_NO";
    /// `$VEL.CP` of every motion (m/s).
    pub const NT_VEL_CP: &str = "NT_VEL_CP";
    /// `$ACC.CP` of every motion (m/s²).
    pub const NT_ACC_CP: &str = "NT_ACC_CP";
    /// `$VEL_AXIS[1..6]` of every motion (%).
    pub const NT_VEL_AXIS: &str = "NT_VEL_AXIS";
    /// `$ACC_AXIS[1..6]` of every motion (%).
    pub const NT_ACC_AXIS: &str = "NT_ACC_AXIS";
    /// The override ceiling (%).
    pub const NT_OV_PRO_MAX: &str = "NT_OV_PRO_MAX";
    /// The heartbeat timeout (ms).
    pub const NT_HB_TIMEOUT_MS: &str = "NT_HB_TIMEOUT_MS";
    /// The last heartbeat value the submit interpreter's watch saw.
    pub const NT_HB_LAST: &str = "NT_HB_LAST";
}

/// The KRL type of a variable.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KrlType {
    /// `INT`.
    Int,
    /// `REAL`.
    Real,
    /// `BOOL`.
    Bool,
    /// `E6POS`.
    E6Pos,
    /// `E6AXIS`.
    E6Axis,
    /// The system ENUM `MODE_OP`.
    ModeOp,
}

impl KrlType {
    /// The type's name in a KRL declaration.
    pub fn krl_name(self) -> &'static str {
        match self {
            Self::Int => "INT",
            Self::Real => "REAL",
            Self::Bool => "BOOL",
            Self::E6Pos => "E6POS",
            Self::E6Axis => "E6AXIS",
            Self::ModeOp => "MODE_OP",
        }
    }
}

/// Who writes a variable.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Writer {
    /// KSS itself (a system variable, not in the `.dat`; `$OV_PRO` also the pendant).
    System,
    /// navtwin, through KukaVarProxy (the program may reset it: `COM_ACTION`, `COM_STOP`).
    Navtwin,
    /// The program.
    Program,
    /// The lab, in the `.dat` (the program's settings; navtwin only reads them).
    Lab,
    /// The submit interpreter's heartbeat watch (`navtwin_sps.src`).
    Submit,
}

/// One variable of the interface.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Variable {
    /// Its default name (KRL names are not case-sensitive).
    pub name: &'static str,
    /// Its KRL type.
    pub krl_type: KrlType,
    /// Who writes it.
    pub writer: Writer,
}

impl Variable {
    /// True when `krl/navtwin_server.dat` declares it (every variable but KSS's own).
    pub fn in_dat(&self) -> bool {
        self.writer != Writer::System
    }
}

const fn var(name: &'static str, krl_type: KrlType, writer: Writer) -> Variable {
    Variable {
        name,
        krl_type,
        writer,
    }
}

/// Every variable of the interface: the system variables navtwin reads and every
/// declaration of `krl/navtwin_server.dat`, with its default name.
pub const VARIABLES: [Variable; 22] = [
    var(names::POS_ACT, KrlType::E6Pos, Writer::System),
    var(names::AXIS_ACT, KrlType::E6Axis, Writer::System),
    var(names::OV_PRO, KrlType::Int, Writer::System),
    var(names::MODE_OP, KrlType::ModeOp, Writer::System),
    var(names::COM_ACTION, KrlType::Int, Writer::Navtwin),
    var(names::COM_E6POS, KrlType::E6Pos, Writer::Navtwin),
    var(names::COM_STANDOFF, KrlType::E6Pos, Writer::Navtwin),
    var(names::COM_E6AXIS, KrlType::E6Axis, Writer::Navtwin),
    var(names::COM_STOP, KrlType::Bool, Writer::Navtwin),
    var(names::COM_HEARTBEAT, KrlType::Int, Writer::Navtwin),
    var(names::COM_TOOL_NO, KrlType::Int, Writer::Navtwin),
    var(names::COM_BASE_NO, KrlType::Int, Writer::Navtwin),
    var(names::COM_STATUS, KrlType::Int, Writer::Program),
    var(names::NT_TOOL_NO, KrlType::Int, Writer::Lab),
    var(names::NT_BASE_NO, KrlType::Int, Writer::Lab),
    var(names::NT_VEL_CP, KrlType::Real, Writer::Lab),
    var(names::NT_ACC_CP, KrlType::Real, Writer::Lab),
    var(names::NT_VEL_AXIS, KrlType::Int, Writer::Lab),
    var(names::NT_ACC_AXIS, KrlType::Int, Writer::Lab),
    var(names::NT_OV_PRO_MAX, KrlType::Int, Writer::Lab),
    var(names::NT_HB_TIMEOUT_MS, KrlType::Int, Writer::Lab),
    var(names::NT_HB_LAST, KrlType::Int, Writer::Submit),
];

/// `COM_STATUS`: the outcome of the program's last command (krl/README.md's table).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ProgramStatus {
    /// 0: the program started; no command yet.
    Idle,
    /// 1: the command was accepted; the motion runs.
    Running,
    /// 2: the motion ended at its target.
    Done,
    /// 3: `COM_STOP` braked the motion.
    Stopped,
    /// 4: the heartbeat went silent during the motion; braked.
    HeartbeatLost,
    /// 10: refused, no heartbeat within the timeout (or none since the program started).
    HeartbeatSilent,
    /// 11: refused, `COM_ACTION` is not 1–4.
    UnknownAction,
    /// 12: refused, `COM_TOOL_NO`/`COM_BASE_NO` differ from the program's.
    ToolBaseMismatch,
    /// 13: refused, `$OV_PRO` is above `NT_OV_PRO_MAX`.
    OverrideTooHigh,
    /// 14: refused, the target or the stand-off is not reachable with its Status/Turn.
    Unreachable,
    /// 15: refused, a speed setting is out of range (or cannot be applied).
    SpeedSettingsInvalid,
    /// 16: refused, the stand-off's Status differs from the target's.
    BranchMismatch,
}

impl ProgramStatus {
    /// Every status, in code order.
    pub const ALL: [Self; 12] = [
        Self::Idle,
        Self::Running,
        Self::Done,
        Self::Stopped,
        Self::HeartbeatLost,
        Self::HeartbeatSilent,
        Self::UnknownAction,
        Self::ToolBaseMismatch,
        Self::OverrideTooHigh,
        Self::Unreachable,
        Self::SpeedSettingsInvalid,
        Self::BranchMismatch,
    ];

    /// The `COM_STATUS` value.
    pub fn code(self) -> i32 {
        match self {
            Self::Idle => 0,
            Self::Running => 1,
            Self::Done => 2,
            Self::Stopped => 3,
            Self::HeartbeatLost => 4,
            Self::HeartbeatSilent => 10,
            Self::UnknownAction => 11,
            Self::ToolBaseMismatch => 12,
            Self::OverrideTooHigh => 13,
            Self::Unreachable => 14,
            Self::SpeedSettingsInvalid => 15,
            Self::BranchMismatch => 16,
        }
    }

    /// The status of a `COM_STATUS` value, if it is one.
    pub fn from_code(code: i32) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.code() == code)
    }

    /// What it means, for messages.
    pub fn meaning(self) -> &'static str {
        match self {
            Self::Idle => "the program started and has no command",
            Self::Running => "the motion runs",
            Self::Done => "the motion ended at its target",
            Self::Stopped => "COM_STOP braked the motion",
            Self::HeartbeatLost => "the heartbeat went silent during the motion: braked",
            Self::HeartbeatSilent => {
                "no heartbeat within NT_HB_TIMEOUT_MS (or none since the program started)"
            }
            Self::UnknownAction => "COM_ACTION is not 1-4",
            Self::ToolBaseMismatch => {
                "COM_TOOL_NO/COM_BASE_NO differ from the program's NT_TOOL_NO/NT_BASE_NO"
            }
            Self::OverrideTooHigh => "$OV_PRO is above NT_OV_PRO_MAX",
            Self::Unreachable => "the target or the stand-off is not reachable with its S/T",
            Self::SpeedSettingsInvalid => "a speed setting NT_VEL_*/NT_ACC_* is out of range",
            Self::BranchMismatch => "the stand-off's Status differs from the target's",
        }
    }
}

/// The program's settings (the `NT_…` variables of the `.dat`), in navtwin's units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ProgramSettings {
    /// `NT_TOOL_NO` (0: the flange).
    pub tool_no: i32,
    /// `NT_BASE_NO` (0: the robot base).
    pub base_no: i32,
    /// `NT_VEL_CP`: the LIN path speed (mm/s; m/s on the controller).
    pub vel_cp_mm_s: f64,
    /// `NT_ACC_CP`: the LIN path acceleration (mm/s²; m/s² on the controller).
    pub acc_cp_mm_s2: f64,
    /// `NT_VEL_AXIS`: the PTP axis speed (% of each axis' maximum).
    pub vel_axis_percent: i32,
    /// `NT_ACC_AXIS`: the PTP axis acceleration (%).
    pub acc_axis_percent: i32,
    /// `NT_OV_PRO_MAX`: no motion starts while `$OV_PRO` is above it (%).
    pub ov_pro_max_percent: i32,
    /// `NT_HB_TIMEOUT_MS`: the heartbeat timeout (ms).
    pub heartbeat_timeout_ms: i32,
}

/// Default heartbeat timeout (ms), `NT_HB_TIMEOUT_MS` of `krl/navtwin_server.dat`.
pub const DEFAULT_HEARTBEAT_TIMEOUT_MS: i32 = 200;

/// Millimetres per metre: the controller's `$VEL.CP` is in m/s, navtwin's speeds in mm/s.
pub const MM_PER_M: f64 = 1000.0;

impl Default for ProgramSettings {
    /// The lab in a box's: full speed (the emulated robot's own), override up to 100 %, the
    /// 200 ms heartbeat. `krl/navtwin_server.dat` ships slower ones for the first T1 session.
    fn default() -> Self {
        Self {
            tool_no: 0,
            base_no: 0,
            vel_cp_mm_s: 250.0,
            acc_cp_mm_s2: 2000.0,
            vel_axis_percent: 100,
            acc_axis_percent: 100,
            ov_pro_max_percent: 100,
            heartbeat_timeout_ms: DEFAULT_HEARTBEAT_TIMEOUT_MS,
        }
    }
}

impl ProgramSettings {
    /// Why the program refuses these settings (status 15), if it does: the ranges
    /// `nt_check` tests (the controller also caps `NT_VEL_CP` by `$VEL_MA.CP`).
    pub fn invalid(&self) -> Option<&'static str> {
        let percent = 1..=100;
        if !navtwin_core::finite::is_positive(self.vel_cp_mm_s) {
            Some("NT_VEL_CP must be > 0")
        } else if !navtwin_core::finite::is_positive(self.acc_cp_mm_s2) {
            Some("NT_ACC_CP must be > 0")
        } else if !percent.contains(&self.vel_axis_percent)
            || !percent.contains(&self.acc_axis_percent)
        {
            Some("NT_VEL_AXIS and NT_ACC_AXIS must be 1-100")
        } else {
            None
        }
    }
}

/// What [`KukaRobot::controller_mode`] reads: the operating mode, the override and the
/// program's settings, which bound how far the robot travels before a stop halts it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ControllerMode {
    /// `$MODE_OP`.
    pub mode: OperatingMode,
    /// `$OV_PRO` (%).
    pub override_percent: i32,
    /// The `NT_…` settings.
    pub settings: ProgramSettings,
    /// `NT_HB_LAST`: the last heartbeat value the watch saw. After a beat it equals
    /// [`KukaRobot::heartbeat_value`] within a submit-interpreter cycle when the watch runs.
    pub watch_last_beat: i32,
}

/// The controller variables the adapter (and the emulator) use; names are configurable,
/// their defaults are [`VARIABLES`]'s. The program's settings (`NT_…`) keep their names.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct KrcVariables {
    /// Actual Cartesian pose, E6POS (system variable `$POS_ACT`).
    pub pos_act: String,
    /// Actual axis angles, E6AXIS (system variable `$AXIS_ACT`).
    pub axis_act: String,
    /// Program override in percent, INT (system variable `$OV_PRO`).
    pub ov_pro: String,
    /// Operating mode, ENUM (system variable `$MODE_OP`).
    pub mode_op: String,
    /// Cartesian target, E6POS (actions 1, 3 and 4), written with S and T.
    pub com_e6pos: String,
    /// The approach's stand-off, E6POS (action 4).
    pub com_standoff: String,
    /// Axis target, E6AXIS (action 2).
    pub com_e6axis: String,
    /// Motion trigger, INT: 1 PTP E6POS, 2 PTP E6AXIS, 3 LIN E6POS, 4 approach; 0 when ended.
    pub com_action: String,
    /// Stop request, BOOL: TRUE makes the program's interrupt brake; it resets it to FALSE.
    pub com_stop: String,
    /// Heartbeat, INT: a counter the adapter writes at every state read and command; the
    /// program stops a motion when it has not changed for its timeout (200 ms by default).
    pub heartbeat: String,
    /// The tool number navtwin assumes, INT, written with every command.
    pub com_tool_no: String,
    /// The base number navtwin assumes, INT, written with every command.
    pub com_base_no: String,
    /// The program's outcome code, INT ([`ProgramStatus`]).
    pub com_status: String,
}

impl Default for KrcVariables {
    fn default() -> Self {
        Self {
            pos_act: names::POS_ACT.into(),
            axis_act: names::AXIS_ACT.into(),
            ov_pro: names::OV_PRO.into(),
            mode_op: names::MODE_OP.into(),
            com_e6pos: names::COM_E6POS.into(),
            com_standoff: names::COM_STANDOFF.into(),
            com_e6axis: names::COM_E6AXIS.into(),
            com_action: names::COM_ACTION.into(),
            com_stop: names::COM_STOP.into(),
            heartbeat: names::COM_HEARTBEAT.into(),
            com_tool_no: names::COM_TOOL_NO.into(),
            com_base_no: names::COM_BASE_NO.into(),
            com_status: names::COM_STATUS.into(),
        }
    }
}

impl KrcVariables {
    /// Every configured name.
    pub fn names(&self) -> [&str; 13] {
        [
            self.pos_act.as_str(),
            self.axis_act.as_str(),
            self.ov_pro.as_str(),
            self.mode_op.as_str(),
            self.com_e6pos.as_str(),
            self.com_standoff.as_str(),
            self.com_e6axis.as_str(),
            self.com_action.as_str(),
            self.com_stop.as_str(),
            self.heartbeat.as_str(),
            self.com_tool_no.as_str(),
            self.com_base_no.as_str(),
            self.com_status.as_str(),
        ]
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
    /// Polling period of `wait_idle`, of the wait for a command to be taken and of the wait
    /// for a stop to be acknowledged (ms).
    pub poll_interval_ms: u64,
    /// Position tolerance for "the robot is at the target" (mm) after a lost trigger reply.
    pub at_target_mm: f64,
    /// Angle tolerance for the same check (degrees, per axis or of the rotation).
    pub at_target_deg: f64,
    /// The tool number navtwin's targets assume (`NT_TOOL_NO` must equal it; 0: the flange).
    pub tool_no: i32,
    /// The base number navtwin's targets assume (`NT_BASE_NO` must equal it; 0: robot base).
    pub base_no: i32,
    /// How long the program may take to take a command (ms): the interpreter picks it up
    /// within a cycle or two when it runs; in T1/T2 it runs only while the keys are held.
    pub accept_timeout_ms: u64,
    /// How long the program may take to brake and acknowledge a stop (ms).
    pub stop_timeout_ms: u64,
}

impl Default for KukaRobotConfig {
    fn default() -> Self {
        Self {
            client: ClientConfig::default(),
            variables: KrcVariables::default(),
            poll_interval_ms: 20,
            at_target_mm: 0.1,
            at_target_deg: 0.05,
            tool_no: 0,
            base_no: 0,
            accept_timeout_ms: 1000,
            stop_timeout_ms: 2000,
        }
    }
}

/// A KUKA robot behind KukaVarProxy, commanded through `navtwin_server`'s variables.
pub struct KukaRobot {
    client: KukaVarProxyClient,
    config: KukaRobotConfig,
    started: Instant,
    /// The heartbeat's last value written.
    beat: i32,
    /// Whether a target without Status/Turn was already reported.
    warned_branch: bool,
}

fn value_error(name: &str) -> impl Fn(ValueError) -> DeviceError + '_ {
    move |e| DeviceError::protocol(format!("{name}: {e}"))
}

/// How a trigger write ended.
enum Triggered {
    /// The controller has it: wait for the program to take it.
    Sent,
    /// Its reply was lost, and the robot already stands at the target: it ran.
    AlreadyThere,
}

impl KukaRobot {
    /// An adapter with this configuration; it connects at the first request.
    pub fn new(config: KukaRobotConfig) -> Self {
        Self {
            client: KukaVarProxyClient::new(config.client.clone()),
            config,
            started: Instant::now(),
            beat: 0,
            warned_branch: false,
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
            return Err(DeviceError::refused(format!(
                "override {percent} % is outside 0–100"
            )));
        }
        let name = self.config.variables.ov_pro.clone();
        self.write_idempotent(&name, &percent.to_string())
    }

    /// Reads the operating mode `$MODE_OP`, the override `$OV_PRO`, the program's settings
    /// (`NT_…`, speeds converted to mm/s) and the watch's last beat (`NT_HB_LAST`), after a
    /// heartbeat. A caller checks these against its envelope before the first motion.
    pub fn controller_mode(&mut self) -> Result<ControllerMode, DeviceError> {
        self.heartbeat()?;
        let vars = self.config.variables.clone();
        let c = &mut self.client;
        let settings = ProgramSettings {
            tool_no: c.read_value(names::NT_TOOL_NO)?,
            base_no: c.read_value(names::NT_BASE_NO)?,
            vel_cp_mm_s: c.read_value::<f64>(names::NT_VEL_CP)? * MM_PER_M,
            acc_cp_mm_s2: c.read_value::<f64>(names::NT_ACC_CP)? * MM_PER_M,
            vel_axis_percent: c.read_value(names::NT_VEL_AXIS)?,
            acc_axis_percent: c.read_value(names::NT_ACC_AXIS)?,
            ov_pro_max_percent: c.read_value(names::NT_OV_PRO_MAX)?,
            heartbeat_timeout_ms: c.read_value(names::NT_HB_TIMEOUT_MS)?,
        };
        Ok(ControllerMode {
            mode: c.read_value(&vars.mode_op)?,
            override_percent: c.read_value(&vars.ov_pro)?,
            settings,
            watch_last_beat: c.read_value(names::NT_HB_LAST)?,
        })
    }

    /// The approach: a PTP to `standoff`, then a LIN to `target` at the program's `$VEL.CP`
    /// (`COM_ACTION` 4). Both must carry Status and Turn, with the same Status (the LIN keeps
    /// the branch the PTP chose); otherwise it is refused before anything is written.
    pub fn approach(
        &mut self,
        standoff: &CartesianTarget,
        target: &CartesianTarget,
    ) -> Result<(), DeviceError> {
        let (Some(s), Some(_), Some(ts), Some(_)) =
            (standoff.status, standoff.turn, target.status, target.turn)
        else {
            return Err(DeviceError::refused(
                "an approach needs Status and Turn on the stand-off and the target",
            ));
        };
        if s != ts {
            return Err(DeviceError::refused(format!(
                "the stand-off's Status {s} differs from the target's {ts}"
            )));
        }
        let vars = self.config.variables.clone();
        let writes = [
            (vars.com_standoff, cartesian_value(standoff)?),
            (vars.com_e6pos, cartesian_value(target)?),
        ];
        self.run(ACTION_APPROACH, &writes, &MotionCommand::Lin(*target))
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
    /// applied: `COM_ACTION` ≠ 0 means the controller has it; 0 with the robot at the target
    /// means it ran; 0 elsewhere means the write never arrived, and only then it is sent again.
    fn trigger(&mut self, action: i32, cmd: &MotionCommand) -> Result<Triggered, DeviceError> {
        let name = self.config.variables.com_action.clone();
        let mut lost = None;
        for _ in 0..2 {
            match self.client.write(&name, &action.to_string()) {
                Ok(_) => return Ok(Triggered::Sent),
                Err(KvpError::Indeterminate { reason, .. }) => {
                    if self.action()? != 0 {
                        return Ok(Triggered::Sent);
                    }
                    if self.at_target(cmd)? {
                        return Ok(Triggered::AlreadyThere);
                    }
                    lost = Some(reason);
                }
                Err(e) => return Err(e.into()),
            }
        }
        Err(DeviceError::disconnected(format!(
            "trigger {name} = {action} lost twice: {}",
            lost.unwrap_or_default()
        )))
    }

    /// Waits until the program has taken the trigger: `COM_STATUS` 1 (running) with
    /// `COM_ACTION` ≠ 0, or `COM_ACTION` back at 0 with the outcome in `COM_STATUS` (a status
    /// read while `COM_ACTION` ≠ 0 and not 1 is the previous command's). Beats meanwhile.
    fn await_taken(&mut self) -> Result<(), DeviceError> {
        let status_name = self.config.variables.com_status.clone();
        let deadline = Instant::now() + Duration::from_millis(self.config.accept_timeout_ms);
        let period = Duration::from_millis(self.config.poll_interval_ms.clamp(1, 10));
        loop {
            let action = self.action()?;
            let code: i32 = self.client.read_value(&status_name)?;
            let status = ProgramStatus::from_code(code).ok_or_else(|| {
                DeviceError::protocol(format!("{status_name} = {code} is no status code"))
            })?;
            match (action, status) {
                (0, ProgramStatus::Done) | (1.., ProgramStatus::Running) => return Ok(()),
                (0, other) => {
                    return Err(DeviceError::refused(format!(
                        "{status_name} = {code}: {}",
                        other.meaning()
                    )));
                }
                _ => {}
            }
            if Instant::now() >= deadline {
                return Err(DeviceError::timeout(format!(
                    "navtwin_server did not take the command within {} ms (is it running? \
                     in T1/T2 the enabling switch and the start key must be held)",
                    self.config.accept_timeout_ms
                )));
            }
            std::thread::sleep(period);
            self.heartbeat()?;
        }
    }

    /// One command: heartbeat, busy check, the tool and base numbers and the targets
    /// (idempotent writes), the trigger, and the wait for the program to take it.
    fn run(
        &mut self,
        action: i32,
        writes: &[(String, String)],
        check: &MotionCommand,
    ) -> Result<(), DeviceError> {
        self.heartbeat()?;
        let vars = self.config.variables.clone();
        let busy = self.action()?;
        if busy != 0 {
            return Err(DeviceError::refused(format!(
                "a motion is in progress ({} = {busy})",
                vars.com_action
            )));
        }
        self.write_idempotent(&vars.com_tool_no, &self.config.tool_no.to_string())?;
        self.write_idempotent(&vars.com_base_no, &self.config.base_no.to_string())?;
        for (name, value) in writes {
            self.write_idempotent(name, value)?;
        }
        match self.trigger(action, check)? {
            Triggered::Sent => self.await_taken(),
            Triggered::AlreadyThere => Ok(()),
        }
    }
}

/// The KRL text of a Cartesian target, with its S and T when it has them.
fn cartesian_value(target: &CartesianTarget) -> Result<String, DeviceError> {
    E6Pos::from_target(target)
        .and_then(|p| p.to_krl())
        .map_err(|e| DeviceError::refused(format!("target: {e}")))
}

impl Robot for KukaRobot {
    /// A target without Status and Turn is written without them (logged once): on a KRC4
    /// the variable then keeps the previous S/T, so callers should give them (the branch
    /// they checked); [`KukaRobot::approach`] requires them.
    fn command(&mut self, cmd: &MotionCommand) -> Result<(), DeviceError> {
        let vars = self.config.variables.clone();
        let (name, value, action) = match cmd {
            MotionCommand::PtpJoints(j) => {
                let v = E6Axis::from_joints(j)
                    .and_then(|a| a.to_krl())
                    .map_err(|e| DeviceError::refused(format!("{}: {e}", vars.com_e6axis)))?;
                (vars.com_e6axis, v, ACTION_PTP_E6AXIS)
            }
            MotionCommand::Ptp(t) | MotionCommand::Lin(t) => {
                if (t.status.is_none() || t.turn.is_none()) && !self.warned_branch {
                    self.warned_branch = true;
                    tracing::warn!(
                        "KukaRobot: a Cartesian target without Status/Turn: the KRC4 keeps \
                         the previous S/T of {}; give the branch you checked",
                        vars.com_e6pos
                    );
                }
                let action = match cmd {
                    MotionCommand::Lin(_) => ACTION_LIN_E6POS,
                    _ => ACTION_PTP_E6POS,
                };
                (vars.com_e6pos, cartesian_value(t)?, action)
            }
        };
        self.run(action, &[(name, value)], cmd)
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
            .map_err(|_| DeviceError::refused(format!("timeout {timeout_s} s")))?;
        let deadline = Instant::now() + timeout;
        let period = Duration::from_millis(self.config.poll_interval_ms.max(1));
        loop {
            self.heartbeat()?;
            if self.action()? == 0 {
                return self.state();
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(DeviceError::timeout(format!(
                    "motion still running after {timeout_s} s"
                )));
            }
            std::thread::sleep(period.min(deadline - now));
        }
    }

    /// Writes `COM_STOP = TRUE` and waits until the program has braked and acknowledged it
    /// (`COM_STOP` back at FALSE, `COM_ACTION` at 0), so that the next command is neither
    /// refused as busy nor cleared by the program's stop routine.
    fn stop(&mut self) -> Result<(), DeviceError> {
        let vars = self.config.variables.clone();
        self.write_idempotent(&vars.com_stop, "TRUE")?;
        let deadline = Instant::now() + Duration::from_millis(self.config.stop_timeout_ms);
        let period = Duration::from_millis(self.config.poll_interval_ms.clamp(1, 10));
        loop {
            let stop: bool = self.client.read_value(&vars.com_stop)?;
            if !stop && self.action()? == 0 {
                return Ok(());
            }
            if Instant::now() >= deadline {
                return Err(DeviceError::timeout(format!(
                    "{} not acknowledged within {} ms (is navtwin_server running?)",
                    vars.com_stop, self.config.stop_timeout_ms
                )));
            }
            std::thread::sleep(period);
            self.heartbeat()?;
        }
    }

    /// Reads `$MODE_OP` and `$OV_PRO` (after a heartbeat; both replies reach the reply tap,
    /// in that order), for the envelope's speed bound.
    fn controller_speed(&mut self) -> Result<ControllerSpeed, DeviceError> {
        self.heartbeat()?;
        let vars = self.config.variables.clone();
        let mode: OperatingMode = self.client.read_value(&vars.mode_op)?;
        let percent: i32 = self.client.read_value(&vars.ov_pro)?;
        Ok(ControllerSpeed {
            mode,
            override_percent: f64::from(percent),
        })
    }
}
