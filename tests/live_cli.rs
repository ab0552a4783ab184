//! End-to-end tests of `navtwin live`, `navtwin replay` and `navtwin emulate kukavarproxy`:
//! the built binary on 127.0.0.1 with ephemeral ports and bounded time.

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use nalgebra::{Rotation3, Vector3};
use navtwin_core::Pose;
use navtwin_devices::kukavarproxy::{ClientConfig, E6Pos, KukaVarProxyClient};
use navtwin_devices::openigtlink::{Content, IgtlClient, Message, Transform};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("navtwin-live-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Spawns the binary; its stderr lines arrive on the channel.
fn spawn(args: &[&str], stdout: Stdio) -> (Child, mpsc::Receiver<String>) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_navtwin"))
        .args(args)
        .stdout(stdout)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let err = child.stderr.take().unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(err).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    (child, rx)
}

/// Waits (bounded) for a stderr line containing `needle` and returns the text after it.
fn wait_for(rx: &mpsc::Receiver<String>, needle: &str, timeout: Duration) -> String {
    let deadline = std::time::Instant::now() + timeout;
    loop {
        let left = deadline.saturating_duration_since(std::time::Instant::now());
        let line = rx
            .recv_timeout(left)
            .unwrap_or_else(|_| panic!("no `{needle}` on stderr within {timeout:?}"));
        if let Some((_, rest)) = line.split_once(needle) {
            return rest.trim().to_owned();
        }
    }
}

/// The shipped live-sim configuration with its files in `d`, the Slicer server on a free
/// port and a small start-up calibration.
fn live_sim_text(d: &Path) -> String {
    std::fs::read_to_string(workspace().join("config/live-sim.toml"))
        .unwrap()
        .replace("port = 18944", "port = 0")
        .replace("\"../target/live-sim/", &format!("\"{}/", d.display()))
        .replace(
            "\"../scenarios/params.toml\"",
            &format!("{:?}", workspace().join("scenarios/params.toml")),
        )
        .replace("frames_per_point = 20", "frames_per_point = 8")
        .replace("fiducials = 36", "fiducials = 12")
}

/// The tool 10 mm over corner fiducial `i`, pointing down: a `Target` as Slicer sends it.
fn over_corner(i: usize) -> Message {
    let corner = navtwin_core::mockup::fiducials()[i];
    let target = Pose::from_parts(
        Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI),
        corner.coords + Vector3::new(0.0, 0.0, 10.0),
    );
    Message::new("Target", Content::Transform(Transform::from_pose(&target)))
}

#[test]
fn live_session_with_a_slicer_peer_then_replay_gives_the_same_commands() {
    let d = dir("replay");
    let text = live_sim_text(&d);
    let cfg = d.join("live.toml");
    std::fs::write(&cfg, text).unwrap();
    let rec = d.join("session.navtwrec");
    let commands = d.join("commands.jsonl");
    let out = std::fs::File::create(&commands).unwrap();
    let (mut child, rx) = spawn(
        &[
            "live",
            cfg.to_str().unwrap(),
            "--duration",
            "4",
            "--record",
            rec.to_str().unwrap(),
        ],
        Stdio::from(out),
    );
    // live-sim.toml keeps the thesis' node: the guards it switches off are named first.
    wait_for(
        &rx,
        "warning: guard off: navigation.confirm = \"none\"",
        Duration::from_secs(300),
    );
    let addr = wait_for(&rx, "OpenIGTLink server on", Duration::from_secs(300));
    let peer = IgtlClient::connect(addr.parse().unwrap(), Duration::from_secs(2)).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    peer.send(&over_corner(0)).unwrap();
    let status = child.wait().unwrap();
    assert!(status.success());
    // The session's end stopped the robot and said so.
    wait_for(
        &rx,
        "session over: robot stop acknowledged",
        Duration::from_secs(10),
    );
    let live = std::fs::read_to_string(&commands).unwrap();
    assert_eq!(
        live.lines().count(),
        2,
        "one target, one approach (PTP to the stand-off, LIN in): {live}"
    );
    // `navtwin replay` of the recording, checked against the commands file.
    let replay_expecting = || {
        Command::new(env!("CARGO_BIN_EXE_navtwin"))
            .args([
                "replay",
                rec.to_str().unwrap(),
                "--config",
                cfg.to_str().unwrap(),
            ])
            .args(["--expect", commands.to_str().unwrap()])
            .output()
            .unwrap()
    };
    let replay = replay_expecting();
    let said = String::from_utf8_lossy(&replay.stderr).into_owned();
    assert!(replay.status.success(), "{said}");
    assert!(!said.contains("is not the one"), "{said}");
    assert_eq!(String::from_utf8_lossy(&replay.stdout), live);
    // The recording's header knows the files the session ran with: an edited configuration
    // is named.
    std::fs::write(
        &cfg,
        std::fs::read_to_string(&cfg).unwrap() + "\n# edited\n",
    )
    .unwrap();
    let edited = replay_expecting();
    let said = String::from_utf8_lossy(&edited.stderr).into_owned();
    assert!(said.contains("the config file"), "{said}");
    // A corrupted expectation is caught.
    std::fs::write(&commands, live.replace("\"ptp\"", "\"lin\"")).unwrap();
    let bad = replay_expecting();
    assert_eq!(bad.status.code(), Some(1));
}

/// Where the emulated robot's flange stands (KUKA X, Y, Z in mm).
fn flange_xyz(client: &mut KukaVarProxyClient) -> Vector3<f64> {
    let pos: E6Pos = client.read_value("$POS_ACT").unwrap();
    Vector3::new(pos.pose.x, pos.pose.y, pos.pose.z)
}

/// `navtwin live` driving the world's KR6 behind `navtwin emulate kukavarproxy` (heartbeat
/// watched, 200 ms), a Slicer peer connected, a motion under way to corner 35 (~500 mm).
struct WireSession {
    child: Child,
    rx: mpsc::Receiver<String>,
    peer: Option<IgtlClient>,
    slicer_addr: std::net::SocketAddr,
    robot: KukaVarProxyClient,
    kvp: Child,
    home: Vector3<f64>,
    goal: Vector3<f64>,
}

impl WireSession {
    fn start(name: &str) -> Self {
        let d = dir(name);
        let text = live_sim_text(&d);
        // A short simulated session writes the calibration files of the world.
        let sim = d.join("sim.toml");
        std::fs::write(&sim, &text).unwrap();
        let (mut first, _rx) = spawn(
            &["live", sim.to_str().unwrap(), "--duration", "0.1"],
            Stdio::null(),
        );
        assert!(first.wait().unwrap().success());
        // The same world's KR6 behind the KukaVarProxy emulator, the service on it.
        let (kvp, kvp_rx) = spawn(
            &[
                "emulate",
                "kukavarproxy",
                "--config",
                sim.to_str().unwrap(),
                "--port",
                "0",
                "--duration",
                "120",
            ],
            Stdio::null(),
        );
        let kvp_addr: std::net::SocketAddr =
            wait_for(&kvp_rx, "serving on", Duration::from_secs(60))
                .parse()
                .unwrap();
        let wire = text
            .replace(
                "[robot]\nkind = \"sim\"",
                &format!(
                    "[robot]\nkind = \"kukavarproxy\"\nhost = \"127.0.0.1\"\nport = {}",
                    kvp_addr.port()
                ),
            )
            .replace("startup = \"sim\"", "startup = \"files\"");
        assert_ne!(wire, text, "the robot section was replaced");
        let cfg = d.join("wire.toml");
        std::fs::write(&cfg, wire).unwrap();
        let mut child = Command::new(env!("CARGO_BIN_EXE_navtwin"))
            .args(["live", cfg.to_str().unwrap()])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let (tx, rx) = mpsc::channel();
        let err = child.stderr.take().unwrap();
        std::thread::spawn(move || {
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                let _ = tx.send(line);
            }
        });
        let (out_tx, out_rx) = mpsc::channel();
        let out = child.stdout.take().unwrap();
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                let _ = out_tx.send(line);
            }
        });
        let slicer_addr: std::net::SocketAddr =
            wait_for(&rx, "OpenIGTLink server on", Duration::from_secs(60))
                .parse()
                .unwrap();
        let peer = IgtlClient::connect(slicer_addr, Duration::from_secs(2)).unwrap();
        let mut robot = KukaVarProxyClient::new(ClientConfig {
            host: "127.0.0.1".into(),
            port: kvp_addr.port(),
            ..ClientConfig::default()
        });
        let home = flange_xyz(&mut robot);
        std::thread::sleep(Duration::from_millis(300));
        peer.send(&over_corner(35)).unwrap();
        let command: serde_json::Value = serde_json::from_str(
            &out_rx
                .recv_timeout(Duration::from_secs(30))
                .expect("a command to the robot"),
        )
        .unwrap();
        let goal = Vector3::new(
            command["x"].as_f64().unwrap(),
            command["y"].as_f64().unwrap(),
            command["z"].as_f64().unwrap(),
        );
        Self {
            child,
            rx,
            peer: Some(peer),
            slicer_addr,
            robot,
            kvp,
            home,
            goal,
        }
    }

    /// How long after `since` the emulated controller's `COM_ACTION` read 0 (the motion
    /// over: stopped, or arrived), polled every 2 ms for at most 3 s.
    fn motion_over(&mut self, since: std::time::Instant) -> Duration {
        loop {
            if self.robot.read("COM_ACTION").unwrap() == "0" {
                return since.elapsed();
            }
            assert!(
                since.elapsed() < Duration::from_secs(3),
                "the motion goes on"
            );
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// The robot stands still (over 0.5 s) short of the goal; returns (from home, to goal) mm.
    fn standing_short(&mut self) -> (f64, f64) {
        let stopped = flange_xyz(&mut self.robot);
        std::thread::sleep(Duration::from_millis(500));
        let later = flange_xyz(&mut self.robot);
        assert!(
            (later - stopped).norm() < 1e-6,
            "still moving: {stopped} → {later}"
        );
        let short = (self.goal - stopped).norm();
        assert!(
            short > 1.0,
            "the robot reached its goal: the stop came too late"
        );
        ((stopped - self.home).norm(), short)
    }

    fn signal(&self, which: &str) {
        let sent = Command::new("kill")
            .args([which, &self.child.id().to_string()])
            .status()
            .unwrap();
        assert!(sent.success());
    }
}

impl Drop for WireSession {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = self.kvp.kill();
        let _ = self.kvp.wait();
    }
}

#[test]
fn sigterm_mid_motion_stops_the_robot_short_of_its_target() {
    let mut s = WireSession::start("sigterm");
    let sent = std::time::Instant::now();
    s.signal("-TERM");
    let stopped = s.motion_over(sent);
    let said = wait_for(
        &s.rx,
        "signal received: robot stop",
        Duration::from_secs(10),
    );
    assert!(said.starts_with("acknowledged"), "{said}");
    assert!(s.child.wait().unwrap().success());
    let exited = sent.elapsed();
    let (from_home, short) = s.standing_short();
    eprintln!(
        "SIGTERM: motion stopped {:.0} ms after the signal, process exited after {:.0} ms ({said}); flange {from_home:.1} mm from home, {short:.1} mm short of the goal ({:.1} mm away)",
        stopped.as_secs_f64() * 1e3,
        exited.as_secs_f64() * 1e3,
        (s.goal - s.home).norm()
    );
}

#[test]
fn sigkill_mid_motion_the_heartbeat_stops_the_robot_within_its_timeout() {
    let mut s = WireSession::start("sigkill");
    // SIGKILL: no handler runs, no stop is sent; only the heartbeat's silence stops it.
    let killed = std::time::Instant::now();
    s.signal("-KILL");
    let stopped = s.motion_over(killed);
    s.child.wait().unwrap();
    let (from_home, short) = s.standing_short();
    eprintln!(
        "SIGKILL: the heartbeat (200 ms) stopped the motion {:.0} ms after the kill; flange {from_home:.1} mm from home, {short:.1} mm short of the goal",
        stopped.as_secs_f64() * 1e3
    );
    // The last beat left at most a step (10 ms) before the kill; the emulator looks every
    // 10 ms: 200 ms and two polls, with some room for a loaded machine.
    assert!(
        stopped >= Duration::from_millis(150) && stopped < Duration::from_millis(320),
        "stopped {stopped:?} after the kill"
    );
}

#[test]
fn a_lost_slicer_mid_motion_stops_the_robot_and_is_told_when_back() {
    let mut s = WireSession::start("slicer-lost");
    let lost = std::time::Instant::now();
    drop(s.peer.take());
    let stopped = s.motion_over(lost);
    wait_for(
        &s.rx,
        "STATUS 15: navigation on hold: Slicer link lost",
        Duration::from_secs(5),
    );
    let (from_home, short) = s.standing_short();
    eprintln!(
        "Slicer lost: motion stopped {:.0} ms after the peer closed; flange {from_home:.1} mm from home, {short:.1} mm short of the goal",
        stopped.as_secs_f64() * 1e3
    );
    assert!(stopped < Duration::from_secs(1), "{stopped:?}");
    // Slicer back: it hears that navigation is ready again, and the target is not resumed.
    let back = IgtlClient::connect(s.slicer_addr, Duration::from_secs(2)).unwrap();
    let deadline = std::time::Instant::now() + Duration::from_secs(5);
    let told = loop {
        let left = deadline.saturating_duration_since(std::time::Instant::now());
        let Some(m) = back.recv_timeout(left) else {
            break None;
        };
        if let Content::Status(st) = m.content
            && st.message.contains("was: Slicer link lost")
        {
            break Some(st.code);
        }
    };
    assert_eq!(told, Some(1), "no STATUS 1 to the Slicer that came back");
    assert_eq!(
        s.robot.read("COM_ACTION").unwrap(),
        "0",
        "the target was resumed"
    );
    s.signal("-TERM");
    assert!(s.child.wait().unwrap().success());
}

#[test]
fn emulated_kukavarproxy_answers_pos_act() {
    let (mut child, rx) = spawn(
        &["emulate", "kukavarproxy", "--port", "0", "--duration", "3"],
        Stdio::null(),
    );
    let addr: std::net::SocketAddr = wait_for(&rx, "serving on", Duration::from_secs(30))
        .parse()
        .unwrap();
    assert!(addr.ip().is_loopback());
    let mut client = KukaVarProxyClient::new(ClientConfig {
        host: "127.0.0.1".into(),
        port: addr.port(),
        ..ClientConfig::default()
    });
    let pos: E6Pos = client.read_value("$POS_ACT").unwrap();
    assert!(pos.pose.x.is_finite() && pos.pose.z > 0.0, "{pos:?}");
    assert!(client.read("NO_SUCH_VARIABLE").is_err());
    assert!(child.wait().unwrap().success());
}

#[test]
fn emulated_motive_streams_the_sim_lab_over_unicast() {
    use navtwin_devices::natnet::{Packet, Version, decode_packet};
    let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    socket
        .set_read_timeout(Some(Duration::from_secs(120)))
        .unwrap();
    let dest = socket.local_addr().unwrap().to_string();
    let config = workspace().join("config/live-sim.toml");
    let (mut child, _rx) = spawn(
        &[
            "emulate",
            "motive",
            "--scenario",
            config.to_str().unwrap(),
            "--unicast",
            &dest,
            "--command-port",
            "0",
            "--duration",
            "150",
        ],
        Stdio::null(),
    );
    let mut frames = Vec::new();
    let mut buf = vec![0u8; 65_536];
    while frames.len() < 2 {
        let n = socket
            .recv(&mut buf)
            .expect("no NatNet frame from the emulator");
        if let Ok(Packet::FrameOfData(f)) = decode_packet(&buf[..n], Version::V2_7) {
            frames.push(f);
        }
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let ids: Vec<i32> = frames[0].rigid_bodies.iter().map(|b| b.id).collect();
    assert_eq!(ids, [1, 2], "Reference and Stylus");
    assert!(frames[1].frame_number > frames[0].frame_number);
}
