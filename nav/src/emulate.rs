//! The emulators of `navtwin emulate`: a Motive stand-in streaming the simulated lab's
//! tracker over NatNet (wall-clock paced by the devices' emulator), and a KukaVarProxy
//! stand-in over the world's KR6 on wall-clock time; both from the one world of a live
//! configuration's `[sim]` section.

use crate::config::LiveConfig;
use crate::error::{LiveError, Result};
use navtwin_devices::kukavarproxy::{
    EmulatorConfig as KvpEmulatorConfig, EmulatorHandle, KukaVarProxyEmulator,
};
use navtwin_devices::natnet::{EmulatorConfig, MotiveEmulator, run_motive_emulator};
use navtwin_lab::world::{SimLab, WallClockRobot};
use std::path::Path;
use std::sync::atomic::AtomicBool;

/// The simulated lab of a live configuration's `[sim]` section.
/// `seed`, when given, replaces the section's seed.
pub fn lab_of(config: &Path, seed: Option<u64>) -> Result<SimLab> {
    let cfg = LiveConfig::load(config)?;
    let mut sim = cfg.sim.clone().ok_or_else(|| LiveError::Config {
        path: config.to_owned(),
        message: "no [sim] section to emulate".into(),
    })?;
    if let Some(s) = seed {
        sim.seed = s;
    }
    Ok(SimLab::new(&sim)?)
}

/// Starts a Motive emulator streaming the lab's tracker (background threads).
pub fn start_motive(lab: &SimLab, config: EmulatorConfig) -> Result<MotiveEmulator> {
    MotiveEmulator::start(Box::new(lab.tracker()?), lab.body_descriptions(), config)
        .map_err(LiveError::from)
}

/// `navtwin emulate motive`: streams until `stop` is set; returns the frames sent.
pub fn run_motive(lab: &SimLab, config: EmulatorConfig, stop: &AtomicBool) -> Result<u64> {
    run_motive_emulator(
        Box::new(lab.tracker()?),
        lab.body_descriptions(),
        config,
        stop,
    )
    .map_err(LiveError::from)
}

/// `navtwin emulate kukavarproxy`: the world's KR6 (as built, its repeatability from the
/// parameter file) at home on wall-clock time, served on `bind:port`.
pub fn start_kukavarproxy(lab: &SimLab, bind: &str, port: u16) -> Result<EmulatorHandle> {
    let robot = WallClockRobot::new(lab.robot()?);
    let cfg = KvpEmulatorConfig {
        bind: bind.to_owned(),
        port,
        ..KvpEmulatorConfig::default()
    };
    KukaVarProxyEmulator::bind(cfg, Box::new(robot))
        .and_then(KukaVarProxyEmulator::spawn)
        .map_err(LiveError::EmulatorSocket)
}
