//! KukaVarProxy (IMTS, TCP 7000): the wire format, KRL value strings, a client, the
//! [`KukaRobot`] adapter of the core's `Robot` trait, and an emulator serving any `Robot`.
//!
//! Variables and the KRL program they assume: `docs/kukavarproxy.md`.

pub mod client;
pub mod codec;
pub mod emulator;
pub mod robot;
pub mod values;

pub use client::{ClientConfig, KukaVarProxyClient, KvpError};
pub use codec::{CodecError, Reply, Request, RequestKind};
pub use emulator::{
    DEFAULT_HEARTBEAT_TIMEOUT_MS, EmulatorConfig, EmulatorHandle, KukaVarProxyEmulator, StatusFn,
};
pub use robot::{KrcVariables, KukaRobot, KukaRobotConfig};
pub use values::{E6Axis, E6Pos, KrlFrame, KrlValue, ValueError};
