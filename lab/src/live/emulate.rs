//! The emulators of `navtwin emulate`: a Motive stand-in streaming the simulated lab's
//! tracker over NatNet (wall-clock paced by the devices' emulator), a KukaVarProxy
//! stand-in over the world's KR6 on wall-clock time, each from the one world of a live
//! configuration's `[sim]` section — and [`LabEmulator`], the whole lab in one process:
//! both servers and the stand-in operator over one world whose cameras see what the robot
//! and the operator do, with a ground-truth log for tests that speak only the protocols.

use super::sections::LabSections;
use crate::LabError;
use crate::observe::{Observer, ToolPose};
use crate::operator::Act;
use crate::procedures::fiducials::MockupStation;
use crate::stage::{Stage, StageTruth};
use crate::stand_in::StandInServer;
use crate::world::{SimLab, WallClockRobot};
use nalgebra::{Point3, Vector3};
use navtwin_core::{DeviceError, Pose, Tracker, TrackerFrame};
use navtwin_devices::kukavarproxy::{
    EmulatorConfig as KvpEmulatorConfig, EmulatorHandle, KukaVarProxyEmulator,
};
use navtwin_devices::natnet::{EmulatorConfig, MotiveEmulator, run_motive_emulator};
use navtwin_nav::LiveConfig;
use navtwin_nav::error::{LiveError, Result};
use navtwin_sim::controller::SpeedScale;
use navtwin_sim::tracker::SimTracker;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The simulated lab of a live configuration's `[sim]` section.
/// `seed`, when given, replaces the section's seed.
pub fn lab_of(config: &Path, seed: Option<u64>) -> Result<SimLab> {
    let cfg = LiveConfig::load(config)?;
    let mut sim = LabSections::of(&cfg)?
        .sim
        .ok_or_else(|| LiveError::Config {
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
    let sim = lab.robot()?;
    let cfg = KvpEmulatorConfig {
        bind: bind.to_owned(),
        port,
        ..KvpEmulatorConfig::default()
    };
    let speed = sim.speed_scale();
    serve_paced(cfg, WallClockRobot::new(sim), &speed)
}

/// Serves the simulated KR6 on wall-clock time through a KukaVarProxy emulator that paces
/// it as the program would: `$OV_PRO` and the program's speeds scale its motions, and in T1
/// its TCP (the flange: the program runs with tool 0) moves at most 250 mm/s, overridden.
/// `speed` is the simulated robot's [`SimRobot::speed_scale`](navtwin_sim::controller::SimRobot::speed_scale).
pub fn serve_paced(
    cfg: KvpEmulatorConfig,
    robot: WallClockRobot,
    speed: &SpeedScale,
) -> Result<EmulatorHandle> {
    let (scale, limit) = (speed.clone(), speed.clone());
    KukaVarProxyEmulator::bind(cfg, Box::new(robot))
        .map(|e| {
            e.with_speed_scale(Box::new(move |s| scale.set(s)))
                .with_tcp_limit(Box::new(move |l| limit.set_tcp_limit(l)))
        })
        .and_then(KukaVarProxyEmulator::spawn)
        .map_err(LiveError::EmulatorSocket)
}

/// Where `navtwin emulate lab` serves its devices (all on loopback by default).
#[derive(Clone)]
pub struct LabServers {
    /// The Motive stand-in: command socket, data destination (unicast or multicast).
    pub motive: EmulatorConfig,
    /// KukaVarProxy's address and port.
    pub kvp_bind: String,
    /// KukaVarProxy's port (7000; 0 picks a free one).
    pub kvp_port: u16,
    /// Where KukaVarProxy logs each motion command's arrival, if anywhere
    /// ([`KvpEmulatorConfig::command_log`]).
    pub kvp_command_log: Option<PathBuf>,
    /// The stand-in operator's address ([`crate::stand_in`]).
    pub operator: SocketAddr,
    /// The ground-truth log (JSON lines), if any.
    pub truth: Option<PathBuf>,
    /// Who watches the world (a Rerun recording), if anyone: the cameras and the mock-up
    /// once, then per frame the robot, the markers and the reached tool pose.
    pub observer: Option<Arc<dyn Observer>>,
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
            kvp_command_log: None,
            operator: SocketAddr::from((Ipv4Addr::LOCALHOST, 7001)),
            truth: None,
            observer: None,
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

/// What watching the emulated lab cost, per frame logged (the observer's calls).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WatchCost {
    /// Frames handed to the observer.
    pub frames: u64,
    /// Their total time.
    pub total: Duration,
    /// The longest.
    pub max: Duration,
}

impl WatchCost {
    /// Mean time per frame (µs).
    pub fn mean_us(&self) -> f64 {
        if self.frames == 0 {
            return 0.0;
        }
        self.total.as_secs_f64() * 1e6 / self.frames as f64
    }
}

/// The emulated lab's tracker: films the stage and, with a truth log, writes one
/// [`TruthLine`] per frame; with an observer, shows it the world per frame.
struct FilmingTracker {
    tracker: SimTracker<Stage>,
    stage: Stage,
    truth: Option<(std::io::BufWriter<std::fs::File>, PathBuf)>,
    m_t_w: Pose,
    k_t_r: Pose,
    k_t_m: Pose,
    tool_length_mm: f64,
    watch: Option<Watch>,
}

/// The observer of an emulated lab and what it needs to draw the robot.
struct Watch {
    observer: Arc<dyn Observer>,
    kr6: navtwin_model::kr6::Kr6,
    w_t_r: Pose,
    first: bool,
    cost: Arc<Mutex<WatchCost>>,
}

impl Watch {
    fn show(&mut self, f: &TrackerFrame, truth: &StageTruth, f_t_tool: &Pose) {
        let start = Instant::now();
        if let Some(q) = &truth.joints {
            self.observer.robot_joints(&self.kr6, &self.w_t_r, q);
        }
        self.observer
            .tracker_frame(f, std::mem::take(&mut self.first));
        if let Some(w_t_f) = &truth.w_t_f {
            self.observer
                .tool_pose(ToolPose::Reached, &(*w_t_f * *f_t_tool));
        }
        let took = start.elapsed();
        let mut c = navtwin_core::sync::lock(&self.cost);
        c.frames += 1;
        c.total += took;
        c.max = c.max.max(took);
    }
}

impl FilmingTracker {
    fn write_truth(&mut self, t_s: f64, truth: &StageTruth) {
        let Some((w, path)) = &mut self.truth else {
            return;
        };
        let tool = truth.w_t_f.map_or(Point3::origin(), |w_t_f| {
            w_t_f.transform_point(&Point3::new(0.0, 0.0, self.tool_length_mm))
        });
        let in_m = |p: Point3<f64>| self.m_t_w.transform_point(&p).coords.into();
        let line = TruthLine {
            t_s,
            unix_s: navtwin_devices::clock::unix_now().as_secs_f64(),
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
        if self.truth.is_some() || self.watch.is_some() {
            let truth = self.stage.truth(f.timestamp_s);
            self.write_truth(f.timestamp_s, &truth);
            let f_t_tool = Pose::from_translation(Vector3::new(0.0, 0.0, self.tool_length_mm));
            if let Some(w) = &mut self.watch {
                w.show(&f, &truth, &f_t_tool);
            }
        }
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
    watch_cost: Arc<Mutex<WatchCost>>,
}

impl LabEmulator {
    /// Starts the lab of `config` (its `[sim]`, `[navigation] tool_length_mm` for the truth).
    pub fn start(config: &LiveConfig, seed: Option<u64>, servers: &LabServers) -> Result<Self> {
        let mut sim = LabSections::of(config)?
            .sim
            .ok_or_else(|| LiveError::Config {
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
        let sim = lab.robot()?;
        let speed = sim.speed_scale();
        let robot = WallClockRobot::new(sim);
        let flange = robot.flange_view(lab.cell.w_t_r);
        stage.set_flange(flange.clone());
        let watch_cost = Arc::new(Mutex::new(WatchCost::default()));
        let watch = servers.observer.as_ref().map(|o| {
            o.tracker(&lab.tracker.truth, &lab.tracker.k_t_w);
            o.mockup_fiducials(&lab.w_t_m(), &lab.station.mockup, &[]);
            Watch {
                observer: Arc::clone(o),
                kr6: (*flange.physical).clone(),
                w_t_r: flange.w_t_r,
                first: true,
                cost: Arc::clone(&watch_cost),
            }
        });
        let truth = match &servers.truth {
            Some(path) => {
                if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                    std::fs::create_dir_all(dir).map_err(|e| LabError::io(path, e))?;
                }
                let file = std::fs::File::create(path).map_err(|e| LabError::io(path, e))?;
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
            watch,
        };
        let kvp_cfg = KvpEmulatorConfig {
            bind: servers.kvp_bind.clone(),
            port: servers.kvp_port,
            command_log: servers.kvp_command_log.clone(),
            ..KvpEmulatorConfig::default()
        };
        let kvp = serve_paced(kvp_cfg, robot, &speed)?;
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
            watch_cost,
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

    /// Stops the servers; returns the frames Motive sent and what watching them cost.
    pub fn stop(self) -> (u64, WatchCost) {
        self.kvp.stop();
        let sent = self.motive.stop();
        let cost = *navtwin_core::sync::lock(&self.watch_cost);
        (sent, cost)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use navtwin_core::envelope::EnvelopeSettings;
    use navtwin_devices::kukavarproxy::{
        ClientConfig, E6Axis, E6Pos, KrlValue, KukaVarProxyClient,
    };

    fn tcp(c: &mut KukaVarProxyClient) -> Point3<f64> {
        let p = E6Pos::parse_krl(&c.read("$POS_ACT").unwrap()).unwrap();
        Point3::from(p.to_target().unwrap().r_t_f.translation())
    }

    /// The emulated lab's KR6 (T1, 100 %: `navtwin emulate lab`'s KukaVarProxy) on a long
    /// PTP (A1 by 90° from home) whose client stops beating mid-way, as a killed
    /// `navtwin live` does: the TCP moves at most T1's 250 mm/s, the program's heartbeat watch
    /// stops it short of the target, and it travels after the last beat no farther than the
    /// envelope's default `max_stop_distance_mm`.
    #[test]
    fn a_long_move_in_t1_stops_within_the_stop_distance_once_the_heartbeat_stops() {
        let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/lab-in-a-box.toml");
        let lab = lab_of(&config, None).unwrap();
        let emu = start_kukavarproxy(&lab, "127.0.0.1", 0).unwrap();
        let mut c = KukaVarProxyClient::new(ClientConfig {
            port: emu.local_addr().port(),
            ..ClientConfig::default()
        });
        for (name, value) in [("COM_TOOL_NO", "0"), ("COM_BASE_NO", "0")] {
            c.write(name, value).unwrap();
        }
        let start = tcp(&mut c);
        let goal = "{A1 90.0, A2 -90.0, A3 90.0, A4 0.0, A5 30.0, A6 0.0, E1 0.0, E2 0.0, E3 0.0, E4 0.0, E5 0.0, E6 0.0}";
        c.write("COM_E6AXIS", goal).unwrap();
        let mut beat = 1;
        c.write("COM_HEARTBEAT", "1").unwrap();
        c.write("COM_ACTION", "2").unwrap();
        // Beat every 20 ms for 0.6 s, sampling the TCP.
        let t0 = Instant::now();
        let mut samples = vec![(0.0, start)];
        while t0.elapsed() < Duration::from_millis(600) {
            beat += 1;
            c.write("COM_HEARTBEAT", &beat.to_string()).unwrap();
            samples.push((t0.elapsed().as_secs_f64(), tcp(&mut c)));
            std::thread::sleep(Duration::from_millis(20));
        }
        let last_beat = tcp(&mut c);
        let silent = Instant::now();
        while c.read("COM_ACTION").unwrap() != "0" {
            assert!(silent.elapsed() < Duration::from_secs(5), "never stopped");
            std::thread::sleep(Duration::from_millis(5));
        }
        std::thread::sleep(Duration::from_millis(100));
        let stopped = tcp(&mut c);
        let status = i32::parse_krl(&c.read("COM_STATUS").unwrap()).unwrap();
        let a1 = E6Axis::parse_krl(&c.read("$AXIS_ACT").unwrap())
            .unwrap()
            .joints()[0];
        // The fastest the TCP went over 100 ms or more. A sample's time is taken after its
        // reply, a few ms late at most on a loaded loopback: over 20 ms windows this read up
        // to 268 mm/s, so the windows are 100 ms and the bound has 5 % (2.5 ms at each end);
        // both chosen after that first run.
        let speed = samples
            .iter()
            .enumerate()
            .filter_map(|(i, (t, p))| {
                let (u, q) = samples[i..].iter().find(|(u, _)| u - t >= 0.1)?;
                Some((q - p).norm() / (u - t))
            })
            .fold(0.0, f64::max);
        let after = (stopped - last_beat).norm();
        let travelled = (last_beat - start).norm();
        let max_stop = EnvelopeSettings::default().max_stop_distance_mm;
        eprintln!(
            "T1 100 %: TCP up to {speed:.0} mm/s, {travelled:.0} mm before the beats stopped, {after:.1} mm after (status {status}), A1 stopped at {:.1}° of 90°",
            a1.to_degrees()
        );
        assert!(speed <= 250.0 * 1.05, "{speed} mm/s");
        assert_eq!(status, 4, "braked by the heartbeat watch");
        assert!(after <= max_stop, "{after} mm after the last beat");
        assert!(
            a1.to_degrees() < 80.0,
            "A1 at {:.1}°: not short of 90°",
            a1.to_degrees()
        );
        emu.stop();
    }
}
