//! The emulators of `navtwin emulate`: a Motive stand-in streaming the simulated lab's
//! tracker over NatNet (wall-clock paced by the devices' emulator), a KukaVarProxy
//! stand-in over the world's KR6 on wall-clock time, each from the one world of a live
//! configuration's `[sim]` section — and [`LabEmulator`], the whole lab in one process:
//! both servers and the stand-in operator over one world whose cameras see what the robot
//! and the operator do, with a ground-truth log for tests that speak only the protocols.

use crate::config::LiveConfig;
use crate::error::{LiveError, Result};
use nalgebra::Point3;
use navtwin_core::{DeviceError, Pose, Tracker, TrackerFrame};
use navtwin_devices::kukavarproxy::{
    EmulatorConfig as KvpEmulatorConfig, EmulatorHandle, KukaVarProxyEmulator,
};
use navtwin_devices::natnet::{EmulatorConfig, MotiveEmulator, run_motive_emulator};
use navtwin_lab::bench::Act;
use navtwin_lab::procedures::fiducials::MockupStation;
use navtwin_lab::stage::Stage;
use navtwin_lab::stand_in::StandInServer;
use navtwin_lab::world::{SimLab, WallClockRobot};
use navtwin_sim::tracker::SimTracker;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4};
use std::path::{Path, PathBuf};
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

/// Where `navtwin emulate lab` serves its devices (all on loopback by default).
#[derive(Debug, Clone)]
pub struct LabServers {
    /// The Motive stand-in: command socket, data destination (unicast or multicast).
    pub motive: EmulatorConfig,
    /// KukaVarProxy's address and port.
    pub kvp_bind: String,
    /// KukaVarProxy's port (7000; 0 picks a free one).
    pub kvp_port: u16,
    /// The stand-in operator's address ([`navtwin_lab::stand_in`]).
    pub operator: SocketAddr,
    /// The ground-truth log (JSON lines), if any.
    pub truth: Option<PathBuf>,
}

impl Default for LabServers {
    /// Motive's ports (command 1510, data unicast to 127.0.0.1:1511), KukaVarProxy's 7000 and
    /// the stand-in operator on 7001, all on 127.0.0.1.
    fn default() -> Self {
        Self {
            motive: EmulatorConfig {
                destination: SocketAddrV4::new(Ipv4Addr::LOCALHOST, 1511),
                ..EmulatorConfig::default()
            },
            kvp_bind: "127.0.0.1".into(),
            kvp_port: 7000,
            operator: SocketAddr::from((Ipv4Addr::LOCALHOST, 7001)),
            truth: None,
        }
    }
}

/// One line of the ground-truth log: what is really where at a tracker frame (mm, the
/// true mock-up frame M; transforms as row-major 4×4 matrices).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthLine {
    /// The tracker frame's timestamp (s, NatNet's).
    pub t_s: f64,
    /// Wall-clock time of the frame (s since the Unix epoch).
    pub unix_s: f64,
    /// The tool's tip (`tool_length_mm` along the physical flange's z) in M.
    pub tool_tip_m: [f64; 3],
    /// The tip of the pointer in the hand, in M (none when nothing is held).
    pub pointer_tip_m: Option<[f64; 3]>,
    /// The true `K_T_R`: the tracker's (wand-calibrated) frame from the robot base.
    pub k_t_r: [[f64; 4]; 4],
    /// The true `K_T_M`.
    pub k_t_m: [[f64; 4]; 4],
}

fn rows(p: &Pose) -> [[f64; 4]; 4] {
    let m = p.to_matrix4();
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

/// The emulated lab's tracker: films the stage and, with a truth log, writes one
/// [`TruthLine`] per frame.
struct FilmingTracker {
    tracker: SimTracker<Stage>,
    stage: Stage,
    truth: Option<(std::io::BufWriter<std::fs::File>, PathBuf)>,
    m_t_w: Pose,
    k_t_r: Pose,
    k_t_m: Pose,
    tool_length_mm: f64,
}

impl FilmingTracker {
    fn write_truth(&mut self, t_s: f64) {
        let Some((w, path)) = &mut self.truth else {
            return;
        };
        let truth = self.stage.truth(t_s);
        let tool = truth.w_t_f.map_or(Point3::origin(), |w_t_f| {
            w_t_f.transform_point(&Point3::new(0.0, 0.0, self.tool_length_mm))
        });
        let in_m = |p: Point3<f64>| self.m_t_w.transform_point(&p).coords.into();
        let line = TruthLine {
            t_s,
            unix_s: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0.0, |d| d.as_secs_f64()),
            tool_tip_m: in_m(tool),
            pointer_tip_m: truth.hand_tip_w.map(in_m),
            k_t_r: rows(&self.k_t_r),
            k_t_m: rows(&self.k_t_m),
        };
        let written = serde_json::to_writer(&mut *w, &line)
            .map_err(std::io::Error::other)
            .and_then(|()| w.write_all(b"\n"))
            .and_then(|()| w.flush());
        if let Err(e) = written {
            tracing::error!(
                "truth log {}: {e}; no more truth is written",
                path.display()
            );
            self.truth = None;
        }
    }
}

impl Tracker for FilmingTracker {
    fn next_frame(&mut self) -> std::result::Result<TrackerFrame, DeviceError> {
        let f = self.tracker.next_frame()?;
        self.write_truth(f.timestamp_s);
        Ok(f)
    }
    fn frame_rate_hz(&self) -> f64 {
        self.tracker.frame_rate_hz()
    }
}

/// `navtwin emulate lab`: one simulated world served at once over NatNet (the Motive
/// stand-in), KukaVarProxy (the world's KR6 on wall-clock time) and the stand-in operator's
/// socket. The cameras film one stage: the mock-up's marker standing on its mobile mount,
/// whatever the operator holds or mounts, and the flange where the robot the KukaVarProxy
/// client commands physically is. Everything stops when this is dropped.
pub struct LabEmulator {
    motive: MotiveEmulator,
    kvp: EmulatorHandle,
    operator: StandInServer,
    stage: Stage,
}

impl LabEmulator {
    /// Starts the lab of `config` (its `[sim]`, `[navigation] tool_length_mm` for the truth).
    pub fn start(config: &LiveConfig, seed: Option<u64>, servers: &LabServers) -> Result<Self> {
        let mut sim = config.sim.clone().ok_or_else(|| LiveError::Config {
            path: PathBuf::from("[sim]"),
            message: "no [sim] section to emulate".into(),
        })?;
        if let Some(s) = seed {
            sim.seed = s;
        }
        let lab = SimLab::new(&sim)?;
        let stage = Stage::new();
        stage.act(&Act::Stand(MockupStation::marker_scene(
            &lab.station.mockup,
            lab.station.mount,
        )))?;
        let robot = WallClockRobot::new(lab.robot()?);
        stage.set_flange(robot.flange_view(lab.cell.w_t_r));
        let truth = match &servers.truth {
            Some(path) => {
                if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                    std::fs::create_dir_all(dir)
                        .map_err(|e| LiveError::Lab(navtwin_lab::LabError::io(path, e)))?;
                }
                let file = std::fs::File::create(path)
                    .map_err(|e| LiveError::Lab(navtwin_lab::LabError::io(path, e)))?;
                Some((std::io::BufWriter::new(file), path.clone()))
            }
            None => None,
        };
        let w_t_m = lab.w_t_m();
        let k_t_w = lab.tracker.k_t_w;
        let filming = FilmingTracker {
            tracker: lab.tracker_over(stage.clone())?,
            stage: stage.clone(),
            truth,
            m_t_w: w_t_m.inverse(),
            k_t_r: k_t_w * lab.cell.w_t_r,
            k_t_m: k_t_w * w_t_m,
            tool_length_mm: config.navigation.tool_length_mm,
        };
        let kvp_cfg = KvpEmulatorConfig {
            bind: servers.kvp_bind.clone(),
            port: servers.kvp_port,
            ..KvpEmulatorConfig::default()
        };
        let kvp = KukaVarProxyEmulator::bind(kvp_cfg, Box::new(robot))
            .and_then(KukaVarProxyEmulator::spawn)
            .map_err(LiveError::EmulatorSocket)?;
        let operator = StandInServer::start(servers.operator, stage.clone())
            .map_err(LiveError::EmulatorSocket)?;
        let motive = MotiveEmulator::start(
            Box::new(filming),
            lab.body_descriptions(),
            servers.motive.clone(),
        )?;
        Ok(Self {
            motive,
            kvp,
            operator,
            stage,
        })
    }

    /// Motive's command socket.
    pub fn motive_command_address(&self) -> SocketAddr {
        self.motive.command_address()
    }

    /// KukaVarProxy's address.
    pub fn kvp_address(&self) -> SocketAddr {
        self.kvp.local_addr()
    }

    /// The stand-in operator's address.
    pub fn operator_address(&self) -> SocketAddr {
        self.operator.local_addr()
    }

    /// The stage the cameras film.
    pub fn stage(&self) -> &Stage {
        &self.stage
    }

    /// Stops the servers; returns the frames Motive sent.
    pub fn stop(self) -> u64 {
        self.kvp.stop();
        self.motive.stop()
    }
}
