//! The navigation service over the wire, on 127.0.0.1 only: the Motive emulator streaming
//! the simulated tracker (NatNet 2.7, unicast), the KukaVarProxy emulator over the simulated
//! KR6 (wall-clock time), the service with the NatNet and KukaRobot adapters, and a
//! scripted Slicer peer (our OpenIGTLink client) sending a `Target`. The session is
//! recorded: the file must hold the bytes the links received (the emulator's datagrams
//! captured on their way, the proxy's replies, the peer's message), and its replay must
//! give the session's steps (commands, statuses, holds) exactly, twice.

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

use nalgebra::{Rotation3, Vector3};
use navtwin_core::Pose;
use navtwin_devices::kukavarproxy::codec::decode_reply;
use navtwin_devices::natnet::EmulatorConfig;
use navtwin_devices::natnet::{Packet, Version, decode_packet};
use navtwin_devices::openigtlink::{
    Content, IgtlClient, Message, StringContent, Transform, encode_message,
};
use navtwin_devices::record::{Channel, Record, RecordReader};
use navtwin_devices::replay::Feed;
use navtwin_lab::live::emulate::{start_kukavarproxy, start_motive};
use navtwin_lab::live::sections::LabSections;
use navtwin_lab::world::SimLab;
use navtwin_nav::LiveConfig;
use navtwin_nav::replay::replay;
use navtwin_nav::session::{Session, save_calibration, settings};
use std::net::{Ipv4Addr, SocketAddrV4, UdpSocket};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use navtwin_testkit::ports::released_udp_port;

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// A UDP relay on 127.0.0.1 that keeps a copy of every datagram it forwards to `to`.
struct Tee {
    addr: SocketAddrV4,
    seen: Arc<Mutex<Vec<Vec<u8>>>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Tee {
    fn start(to: SocketAddrV4) -> Self {
        let socket = UdpSocket::bind((Ipv4Addr::LOCALHOST, 0)).unwrap();
        socket
            .set_read_timeout(Some(Duration::from_millis(20)))
            .unwrap();
        let addr = match socket.local_addr().unwrap() {
            std::net::SocketAddr::V4(a) => a,
            other => panic!("{other}"),
        };
        let seen = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (seen, stop) = (seen.clone(), stop.clone());
            std::thread::spawn(move || {
                let mut buf = vec![0u8; 65_536];
                while !stop.load(Ordering::Relaxed) {
                    if let Ok(n) = socket.recv(&mut buf) {
                        seen.lock().unwrap().push(buf[..n].to_vec());
                        let _ = socket.send_to(&buf[..n], to);
                    }
                }
            })
        };
        Self {
            addr,
            seen,
            stop,
            thread: Some(thread),
        }
    }

    fn stop(mut self) -> Vec<Vec<u8>> {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.take().unwrap().join().unwrap();
        std::mem::take(&mut *self.seen.lock().unwrap())
    }
}

#[test]
fn emulated_lab_over_loopback_reaches_the_target_and_replays_identically() {
    let dir = tempfile::tempdir().unwrap();
    let sim_cfg = LiveConfig::load(&workspace().join("config/live-sim.toml")).unwrap();
    let lab = SimLab::new(&LabSections::of(&sim_cfg).unwrap().sim.unwrap()).unwrap();
    let calibration = lab.calibrate().unwrap().calibration;

    // Written into the `[tracker]` section, which the session's NatNet client binds: a
    // configuration carries a port, not a socket.
    let data_port = released_udp_port().unwrap();
    let tee = Tee::start(SocketAddrV4::new(Ipv4Addr::LOCALHOST, data_port));
    let motive = start_motive(
        &lab,
        EmulatorConfig {
            local_address: Ipv4Addr::LOCALHOST,
            command_port: 0,
            destination: tee.addr,
            ..EmulatorConfig::default()
        },
    )
    .unwrap();
    let kvp = start_kukavarproxy(&lab, "127.0.0.1", 0).unwrap();
    let d = dir.path().display();
    let text = format!(
        r#"
[tracker]
kind = "natnet"
server = "127.0.0.1"
local_address = "127.0.0.1"
command_port = {cmd}
data_port = {data_port}
timeout_ms = 2000
[robot]
kind = "kukavarproxy"
host = "127.0.0.1"
port = {kvp_port}
[slicer]
kind = "openigtlink"
bind = "127.0.0.1"
port = 0
[calibration]
startup = "files"
environment = "{d}/environment_calib_trans.csv"
reference = "{d}/reference_calib_trans.csv"
stylus = "{d}/stylus_calib_trans.csv"
save = false
[envelope]
max_step_mm = 700.0   # the emulated KR6 starts at its home pose, 571 mm from the first stand-off
"#,
        cmd = motive.command_address().port(),
        kvp_port = kvp.local_addr().port(),
    );
    let cfg = LiveConfig::parse(&text, dir.path()).unwrap();
    save_calibration(&cfg, &calibration).unwrap();
    let recording = dir.path().join("session.navtwrec");
    let mut session = Session::from_config(&cfg, Some(&recording), None).unwrap();
    let peer = IgtlClient::connect(session.slicer_addr.unwrap(), Duration::from_secs(2)).unwrap();

    let corner = navtwin_lab::calibrated_tracker::mockup_fiducials_m()[35];
    let target = Pose::from_parts(
        Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI),
        corner.coords + Vector3::new(0.0, 0.0, 10.0),
    );
    let target_message = Message::new("Target", Content::Transform(Transform::from_pose(&target)));
    // The configuration keeps the default `confirm = "slicer"`: the target moves on its go.
    let go = Message::new(
        "Go",
        Content::String(StringContent {
            encoding: 3,
            text: "go".into(),
        }),
    );
    let deadline = Instant::now() + Duration::from_secs(30);
    let (mut sent_target, mut sent_go, mut commands, mut reached) = (false, false, 0, false);
    let mut steps = 0;
    let mut reports = Vec::new();
    while Instant::now() < deadline && steps < 3000 {
        let r = session.service.step();
        reports.push(r.clone());
        steps += 1;
        if !sent_target && r.frame_number.is_some() && steps > 10 {
            peer.send(&target_message).unwrap();
            sent_target = true;
        } else if sent_target && !sent_go && steps > 60 {
            // Half a second later, and nothing moved without the go.
            assert_eq!(commands, 0, "a motion without a go");
            peer.send(&go).unwrap();
            sent_go = true;
        }
        // The approach's two legs: PTP to the stand-off, LIN in.
        if commands == 2 && session.service.robot_state().is_some_and(|s| !s.moving) {
            reached = true;
            break;
        }
        commands += usize::from(r.command.is_some());
    }
    let said: Vec<&(u16, String)> = reports.iter().flat_map(|r| &r.statuses).collect();
    assert!(reached, "{commands} commands after {steps} steps: {said:?}");
    let joints = session.service.robot_state().unwrap().joints;
    let err =
        (lab.tool_w_at(&joints, cfg.navigation.tool_length_mm) - lab.target_w(&target)).norm();
    eprintln!("loopback: tip error {err:.3} mm after {steps} steps");
    assert!(err < 1.0, "tip error {err} mm");
    // Slicer got the streams.
    let got: Vec<String> = peer.drain().into_iter().map(|m| m.device_name).collect();
    for name in ["ReferenceToTracker", "Reference", "Current"] {
        assert!(got.iter().any(|n| n == name), "{name} not streamed");
    }
    session.flush().unwrap();
    let live: Vec<_> = session
        .service
        .commands()
        .iter()
        .map(|c| (c.frame_number, c.m_t_target, c.command))
        .collect();
    drop(session);
    drop(motive);
    kvp.stop();
    let emitted = tee.stop();

    // The file holds the bytes as received.
    let records: Vec<Record> = RecordReader::open(&recording)
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    let on = |c: Channel| records.iter().filter(move |r| r.channel == c);
    let datagrams: Vec<&Record> = on(Channel::NatNetData).collect();
    assert!(!datagrams.is_empty());
    for d in &datagrams {
        assert!(
            emitted.contains(&d.bytes),
            "a recorded datagram of {} bytes the emulator never sent",
            d.bytes.len()
        );
    }
    let recorded_frames: Vec<u64> = datagrams
        .iter()
        .map(|d| match decode_packet(&d.bytes, Version::V2_7) {
            Ok(Packet::FrameOfData(f)) => u64::try_from(f.frame_number).unwrap(),
            other => panic!("not a frame: {other:?}"),
        })
        .collect();
    let seen_frames: Vec<u64> = reports.iter().filter_map(|r| r.frame_number).collect();
    assert_eq!(recorded_frames, seen_frames, "frames the service saw");
    assert!(
        on(Channel::NatNetCommand).count() >= 2,
        "ping and model definitions"
    );
    let replies: Vec<_> = on(Channel::KukaVarProxy)
        .map(|r| decode_reply(&r.bytes).unwrap())
        .collect();
    assert!(
        replies.len() >= 3 * seen_frames.len(),
        "{} replies",
        replies.len()
    );
    assert!(replies.iter().all(|r| r.ok));
    let sent_bytes = encode_message(&target_message).unwrap();
    assert_eq!(
        on(Channel::OpenIgtLink)
            .filter(|r| r.bytes == sent_bytes)
            .count(),
        1,
        "the peer's Target as sent"
    );

    // The replay is the session, step for step, and the same twice.
    let run = || {
        replay(
            Feed::open(&recording).unwrap(),
            calibration_from(&cfg),
            settings(&cfg),
            100.0,
        )
        .unwrap()
    };
    let first = run();
    let replayed: Vec<_> = first
        .commands
        .iter()
        .map(|c| (c.frame_number, c.m_t_target, c.command))
        .collect();
    assert!(!live.is_empty());
    assert_eq!(live, replayed);
    assert_eq!(first.steps, reports);
    assert_eq!(first, run());
}

fn calibration_from(cfg: &LiveConfig) -> navtwin_core::CalibrationSet {
    navtwin_nav::session::load_calibration(cfg).unwrap()
}
