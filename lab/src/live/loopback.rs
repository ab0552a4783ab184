//! The loopback wires of a recorded session on the simulated lab: the simulated tracker
//! streamed by a Motive emulator, the simulated KR6 served by a KukaVarProxy emulator, both
//! on 127.0.0.1, so that what a recording holds is what a wire delivered
//! (`docs/recording.md`).

use super::emulate::serve_paced;
use crate::world::{SimLab, WallClockRobot};
use navtwin_core::Tracker;
use navtwin_devices::device_set::{
    DeviceSections, KvpSection, NatNetSection, RobotConfig, TrackerConfig,
};
use navtwin_devices::kukavarproxy::{
    EmulatorConfig as KvpEmulatorConfig, EmulatorHandle, KrcVariables,
};
use navtwin_devices::natnet::{EmulatorConfig, MotiveEmulator};
use navtwin_nav::error::{LiveError, Result};
use std::net::{Ipv4Addr, SocketAddrV4, UdpSocket};

/// The emulators that carry a recorded session's simulated devices over 127.0.0.1: the
/// simulated tracker streamed by a Motive emulator (NatNet 2.7, unicast), the simulated KR6
/// (wall-clock time) served by a KukaVarProxy emulator. They stop when this is dropped.
pub struct LoopbackSim {
    _motive: Option<MotiveEmulator>,
    _kvp: Option<EmulatorHandle>,
}

impl LoopbackSim {
    /// Starts an emulator for each simulated device and returns the device set that reaches
    /// them (a wire device's configuration is returned unchanged) and, for a simulated
    /// tracker, the data socket its NatNet client must receive on: bound here, before the
    /// emulator sends to its port, and handed over bound (a port read and released could
    /// be taken by another process before the client bound it).
    pub fn start(
        devices: &DeviceSections,
        lab: &SimLab,
    ) -> Result<(Self, DeviceSections, Option<UdpSocket>)> {
        let (motive, tracker, data) = match &devices.tracker {
            TrackerConfig::Sim => {
                let data =
                    UdpSocket::bind((Ipv4Addr::LOCALHOST, 0)).map_err(LiveError::EmulatorSocket)?;
                let data_port = data.local_addr().map_err(LiveError::EmulatorSocket)?.port();
                let sim = lab.tracker()?;
                let frame_rate_hz = sim.frame_rate_hz();
                let motive = MotiveEmulator::start(
                    Box::new(sim),
                    lab.body_descriptions(),
                    EmulatorConfig {
                        local_address: Ipv4Addr::LOCALHOST,
                        command_port: 0,
                        destination: SocketAddrV4::new(Ipv4Addr::LOCALHOST, data_port),
                        ..EmulatorConfig::default()
                    },
                )?;
                let wire = TrackerConfig::Natnet(NatNetSection {
                    server: Ipv4Addr::LOCALHOST,
                    local_address: Ipv4Addr::LOCALHOST,
                    multicast: None,
                    command_port: motive.command_address().port(),
                    data_port,
                    frame_rate_hz,
                    timeout_ms: 500,
                    poll_window_us: 0,
                });
                (Some(motive), wire, Some(data))
            }
            wire => (None, wire.clone(), None),
        };
        let (kvp, robot) = match &devices.robot {
            RobotConfig::Sim => {
                let variables = KrcVariables::default();
                let cfg = KvpEmulatorConfig {
                    bind: "127.0.0.1".into(),
                    port: 0,
                    variables: variables.clone(),
                    ..KvpEmulatorConfig::default()
                };
                let sim = lab.robot()?;
                let speed = sim.speed_scale();
                let handle = serve_paced(cfg, WallClockRobot::new(sim), &speed)?;
                let wire = RobotConfig::Kukavarproxy(Box::new(KvpSection {
                    reply_timeout_ms: 1000,
                    variables,
                    ..KvpSection::at("127.0.0.1", handle.local_addr().port())
                }));
                (Some(handle), wire)
            }
            wire => (None, wire.clone()),
        };
        Ok((
            Self {
                _motive: motive,
                _kvp: kvp,
            },
            DeviceSections {
                tracker,
                robot,
                slicer: devices.slicer.clone(),
            },
            data,
        ))
    }
}
