//! The Motive emulator over loopback: an independent decoder (optirx) reads what it sends,
//! our client maps it back to the frames it was fed, the client's stale flag and
//! reconnection work, it listens to Motive only (a second sender's stream is dropped and
//! counted) and a signal during its wait is not a socket failure.

// Test code: its helpers outside #[test] unwrap and print too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stderr)]

mod natnet_support;

use nalgebra::{Point3, Rotation3, Vector3};
use natnet_support::{finish, python, spawn_python_on};
use navtwin_core::{DeviceError, DeviceErrorKind, Pose, RigidBodyState, Tracker, TrackerFrame};
use navtwin_devices::clock::monotonic_ns;
use navtwin_devices::natnet::{
    EmulatorConfig, MotiveEmulator, NatNetConfig, NatNetError, NatNetTracker, Packet,
    RigidBodyDescription, Version, decode_packet,
};
use navtwin_devices::stamp_log::read_stamp_log;
use navtwin_testkit::ports::{port_of, udp_socket};
use socket2::{Domain, Protocol, Socket, Type};
use std::net::{Ipv4Addr, SocketAddrV4, UdpSocket};
use std::time::{Duration, Instant};

const RATE_HZ: f64 = 100.0;
const GROUP: Ipv4Addr = Ipv4Addr::new(239, 255, 42, 99);

/// A deterministic tracker: frame n has the pointer at (100 + n, 50, −1400) mm turned
/// n·0.01 rad about z, its four spheres around it, and one stray marker.
struct Scripted {
    n: u64,
}

fn scripted_frame(n: u64) -> TrackerFrame {
    let k_t_i = Pose::from_parts(
        Rotation3::from_axis_angle(&Vector3::z_axis(), n as f64 * 0.01),
        Vector3::new(100.0 + n as f64, 50.0, -1400.0),
    );
    let spheres = [
        Point3::new(0.0, 0.0, 0.0),
        Point3::new(50.0, 0.0, 0.0),
        Point3::new(0.0, 70.0, 0.0),
        Point3::new(0.0, 0.0, 90.0),
    ];
    TrackerFrame {
        frame_number: n,
        timestamp_s: n as f64 / RATE_HZ,
        latency_ms: 10.0,
        rigid_bodies: vec![RigidBodyState {
            id: 3,
            name: "Stylus".into(),
            pose: k_t_i,
            markers: spheres.iter().map(|p| k_t_i * *p).collect(),
            mean_error_mm: 0.05,
            tracking_valid: true,
        }],
        unlabelled: vec![Point3::new(-250.0, 55.0, -1432.0)],
    }
}

impl Tracker for Scripted {
    fn next_frame(&mut self) -> Result<TrackerFrame, DeviceError> {
        self.n += 1;
        Ok(scripted_frame(self.n))
    }
    fn frame_rate_hz(&self) -> f64 {
        RATE_HZ
    }
}

fn bodies() -> Vec<RigidBodyDescription> {
    vec![RigidBodyDescription {
        name: "Stylus".into(),
        id: 3,
        parent_id: -1,
        offset: [0.0; 3],
    }]
}

fn emulator(destination: SocketAddrV4) -> MotiveEmulator {
    let config = EmulatorConfig {
        local_address: Ipv4Addr::LOCALHOST,
        command_port: 0,
        destination,
        marker_size_m: 0.024,
        send_log: None,
    };
    MotiveEmulator::start(Box::new(Scripted { n: 0 }), bodies(), config).expect("emulator starts")
}

/// Receives one datagram on the data socket it is handed as its stdin (bound on 127.0.0.1,
/// or on the group joined on 127.0.0.1), pings the command port, and prints what optirx
/// makes of both as JSON.
const OPTIRX_PEER: &str = r#"
import json, socket, struct, sys, optirx
cmd_port = int(sys.argv[1])
s = socket.socket(fileno=0)
s.settimeout(5)
print("ready", flush=True, file=sys.stderr)
data = s.recv(65536)
f = optirx.unpack(data, version=(2, 7, 0, 0))
c = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
c.bind(("127.0.0.1", 0))
c.settimeout(5)
c.sendto(struct.pack("<HH", 0, 0), ("127.0.0.1", cmd_port))
pong = optirx.unpack(c.recv(65536))
rb = f.rigid_bodies[0]
print(json.dumps({
    "app": pong.appname.decode(), "natnet": list(pong.natnet_version),
    "frame": f.frameno, "sets": sorted(k.decode() for k in f.sets),
    "id": rb.id, "position": list(rb.position), "orientation": list(rb.orientation),
    "markers": [list(m) for m in rb.markers], "mrk_ids": list(rb.mrk_ids),
    "mrk_sizes": list(rb.mrk_sizes), "error": rb.mrk_mean_error, "valid": rb.tracking_valid,
    "other": [list(m) for m in f.other_markers], "labelled": len(f.labeled_markers),
    "timestamp": f.timestamp, "skeletons": len(f.skeletons),
}))
"#;

fn optirx_reads_emulator(mode: &str) {
    let Some(py) = python() else { return };
    // The peer's data socket, bound here and handed over bound (its stdin): no port is
    // free between choosing it and receiving on it.
    let group = (mode == "multicast").then_some(GROUP);
    let data = data_socket(group);
    let dest = SocketAddrV4::new(
        group.unwrap_or(Ipv4Addr::LOCALHOST),
        port_of(&data).unwrap(),
    );
    // The emulator binds its command port (any free one); it streams at 100 Hz, so the
    // peer reads whichever frame comes next.
    let config = EmulatorConfig {
        local_address: Ipv4Addr::LOCALHOST,
        command_port: 0,
        destination: dest,
        marker_size_m: 0.024,
        send_log: None,
    };
    let emu = MotiveEmulator::start(Box::new(Scripted { n: 0 }), bodies(), config).unwrap();
    let emu_port = emu.command_address().port();
    let child = spawn_python_on(&py, OPTIRX_PEER, &[emu_port.to_string()], data);
    let (ok, out, err) = finish(child, Duration::from_secs(10));
    emu.stop();
    assert!(ok, "optirx peer failed: {err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).expect("peer prints JSON");
    assert_eq!(v["app"], "NatNetLib");
    assert_eq!(v["natnet"], serde_json::json!([2, 7, 0, 0]));
    let n = v["frame"].as_u64().unwrap();
    let want = scripted_frame(n);
    let body = &want.rigid_bodies[0];
    assert_eq!(v["id"], 3);
    assert_eq!(v["sets"], serde_json::json!(["Stylus", "all"]));
    let t = body.pose.translation();
    // f32 metres on the wire: 1 µm is well above the rounding of a 1.4 m coordinate.
    for (i, c) in [t.x, t.y, t.z].iter().enumerate() {
        let got = v["position"][i].as_f64().unwrap() * 1000.0;
        assert!((got - c).abs() < 1e-3, "position[{i}] {got} vs {c}");
    }
    let q = body.pose.quaternion_xyzw();
    for (i, c) in q.iter().enumerate() {
        let got = v["orientation"][i].as_f64().unwrap();
        assert!((got - c).abs() < 1e-6, "q[{i}] {got} vs {c}");
    }
    assert_eq!(v["markers"].as_array().unwrap().len(), 4);
    for (m, want) in v["markers"].as_array().unwrap().iter().zip(&body.markers) {
        let got_x = m[0].as_f64().unwrap() * 1000.0;
        assert!((got_x - want.x).abs() < 1e-3);
    }
    assert_eq!(v["mrk_ids"], serde_json::json!([1, 2, 3, 4]));
    assert!((v["mrk_sizes"][0].as_f64().unwrap() - 0.024).abs() < 1e-7);
    assert!((v["error"].as_f64().unwrap() - 0.05e-3).abs() < 1e-9);
    assert_eq!(v["valid"], true);
    assert!((v["other"][0][0].as_f64().unwrap() + 0.250).abs() < 1e-6);
    assert_eq!(v["labelled"], 4);
    assert_eq!(v["skeletons"], 0);
    assert!((v["timestamp"].as_f64().unwrap() - want.timestamp_s).abs() < 1e-12);
}

#[test]
fn optirx_decodes_unicast_frames_and_ping() {
    optirx_reads_emulator("unicast");
}

#[test]
fn optirx_decodes_multicast_frames_on_loopback() {
    optirx_reads_emulator("multicast");
}

/// The client's data socket, bound now on a port the system picked, as the client binds
/// one: on 127.0.0.1, or on `group` joined on 127.0.0.1. The tracker is handed it bound,
/// so its port is never free for another process between the binding and the frames.
fn data_socket(group: Option<Ipv4Addr>) -> UdpSocket {
    let Some(group) = group else {
        return udp_socket().unwrap();
    };
    let socket = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP)).unwrap();
    socket.set_reuse_address(true).unwrap();
    socket.bind(&SocketAddrV4::new(group, 0).into()).unwrap();
    socket
        .join_multicast_v4(&group, &Ipv4Addr::LOCALHOST)
        .unwrap();
    socket.into()
}

fn client_config(command_port: u16, data_port: u16, group: Option<Ipv4Addr>) -> NatNetConfig {
    NatNetConfig {
        server_address: Ipv4Addr::LOCALHOST,
        command_port,
        data_port,
        local_address: Ipv4Addr::LOCALHOST,
        multicast_group: group,
        timeout: Duration::from_secs(1),
        stale_after: Duration::from_millis(100),
        initial_backoff: Duration::from_millis(20),
        max_backoff: Duration::from_millis(200),
        camera_latency_ms: 10.0,
        frame_rate_hz: RATE_HZ,
        poll_window: Duration::ZERO,
    }
}

#[test]
fn client_yields_the_frames_the_emulator_was_fed() {
    let data = data_socket(Some(GROUP));
    let data_port = port_of(&data).unwrap();
    let emu = emulator(SocketAddrV4::new(GROUP, data_port));
    let cfg = client_config(emu.command_address().port(), data_port, Some(GROUP));
    let mut tracker = NatNetTracker::connect_on(cfg, data).expect("client connects");
    let server = tracker.server().unwrap();
    assert_eq!(server.app_name, "NatNetLib");
    let mut previous = 0;
    for _ in 0..5 {
        let got = tracker.next_frame().expect("frame");
        assert!(got.frame_number > previous, "frames in order");
        previous = got.frame_number;
        let want = scripted_frame(got.frame_number);
        assert!((got.timestamp_s - want.timestamp_s).abs() < 1e-12);
        let (g, w) = (&got.rigid_bodies[0], &want.rigid_bodies[0]);
        assert_eq!(g.name, "Stylus", "name from the model definitions");
        assert_eq!(g.id, 3);
        let d = (g.pose.translation() - w.pose.translation()).norm();
        assert!(d < 1e-3, "position off by {d} mm");
        let angle = (g.pose.iso.rotation.inverse() * w.pose.iso.rotation).angle();
        assert!(angle < 1e-6, "orientation off by {angle} rad");
        assert_eq!(g.markers.len(), 4);
        assert!((g.markers[1] - w.markers[1]).norm() < 1e-3);
        assert!((g.mean_error_mm - 0.05).abs() < 1e-6);
        assert!(g.tracking_valid);
        assert_eq!(got.unlabelled.len(), 1);
        assert!((got.unlabelled[0] - want.unlabelled[0]).norm() < 1e-3);
        assert!(!tracker.is_stale());
    }
    assert!(emu.stop() >= 5);
}

/// A client that polls about the frame due (`poll_window`) reads the stream as one that
/// sleeps in the socket does: 30 frames in order, each with the kernel's arrival stamp, no
/// later than the frame's return and later than the frame's before.
#[cfg(target_os = "linux")]
#[test]
fn a_polling_client_reads_every_frame_with_its_arrival() {
    let data = data_socket(None);
    let data_port = port_of(&data).unwrap();
    let emu = emulator(SocketAddrV4::new(Ipv4Addr::LOCALHOST, data_port));
    let cfg = NatNetConfig {
        poll_window: Duration::from_millis(2),
        ..client_config(emu.command_address().port(), data_port, None)
    };
    let mut tracker = NatNetTracker::connect_on(cfg, data).expect("client connects");
    let (mut previous, mut previous_arrival) = (0, None);
    for _ in 0..30 {
        let got = tracker.next_frame().expect("frame");
        let returned = std::time::SystemTime::now();
        assert!(got.frame_number > previous, "frames in order");
        previous = got.frame_number;
        let arrived = tracker.arrival().expect("Linux stamps every datagram");
        assert!(arrived <= returned);
        assert!(previous_arrival.is_none_or(|p| p < arrived));
        previous_arrival = Some(arrived);
    }
    assert!(emu.stop() >= 30);
}

#[test]
fn client_reports_timeout_goes_stale_and_reconnects() {
    let data = data_socket(None);
    let data_port = port_of(&data).unwrap();
    // Motive's command port, bound now: silent until the emulator answers on it.
    let command = udp_socket().unwrap();
    let command_port = port_of(&command).unwrap();
    let mut tracker = NatNetTracker::on_socket(client_config(command_port, data_port, None), data);
    // Nobody there: a timeout, not a hang, and the tracker is stale and disconnected.
    assert!(matches!(tracker.next_frame(), Err(ref e) if e.kind() == DeviceErrorKind::Timeout));
    assert!(tracker.is_stale() && !tracker.is_connected());

    let config = EmulatorConfig {
        local_address: Ipv4Addr::LOCALHOST,
        command_port,
        destination: SocketAddrV4::new(Ipv4Addr::LOCALHOST, data_port),
        marker_size_m: 0.024,
        send_log: None,
    };
    let emu =
        MotiveEmulator::start_on(Box::new(Scripted { n: 0 }), bodies(), config, command).unwrap();
    let got = (0..20).find_map(|_| tracker.next_frame().ok());
    assert!(got.is_some(), "reconnected within 20 attempts");
    assert!(tracker.is_connected() && !tracker.is_stale());

    emu.stop();
    std::thread::sleep(Duration::from_millis(150));
    assert!(tracker.is_stale(), "stale once frames stop");
    // A frame the emulator sent after the one read and before it stopped (a loaded machine
    // can hold the test that long) may still be queued: one read takes all that are.
    let mut after = tracker.next_frame();
    if after.is_ok() {
        after = tracker.next_frame();
    }
    assert!(matches!(after, Err(ref e) if e.kind() == DeviceErrorKind::Timeout));
    assert!(
        !tracker.is_connected(),
        "silent server dropped for reconnection"
    );
}

#[test]
fn cli_addresses_parse_as_documented() {
    let c = EmulatorConfig::from_cli(None, None, None).unwrap();
    assert_eq!(c.destination, SocketAddrV4::new(GROUP, 1511));
    assert_eq!(c.command_port, 1510);
    let c = EmulatorConfig::from_cli(Some("127.0.0.1"), Some("239.1.2.3:4000"), None).unwrap();
    assert_eq!(c.destination, "239.1.2.3:4000".parse().unwrap());
    let c = EmulatorConfig::from_cli(None, None, Some("127.0.0.1")).unwrap();
    assert_eq!(c.destination, "127.0.0.1:1511".parse().unwrap());
    assert!(EmulatorConfig::from_cli(None, Some("10.0.0.1"), None).is_err());
    assert!(EmulatorConfig::from_cli(None, Some("239.1.2.3"), Some("127.0.0.1")).is_err());
    assert!(EmulatorConfig::from_cli(Some("localhost"), None, None).is_err());
}

/// A tracker that ends after a few frames, as a finite scenario does.
struct Finite(u64);

impl Tracker for Finite {
    fn next_frame(&mut self) -> Result<TrackerFrame, DeviceError> {
        if self.0 == 0 {
            return Err(DeviceError::disconnected("scenario over"));
        }
        self.0 -= 1;
        Ok(scripted_frame(self.0))
    }
    fn frame_rate_hz(&self) -> f64 {
        1000.0
    }
}

#[test]
fn run_ends_when_the_tracker_does() {
    let sink = udp_socket().unwrap();
    let config = EmulatorConfig {
        local_address: Ipv4Addr::LOCALHOST,
        command_port: 0,
        destination: SocketAddrV4::new(Ipv4Addr::LOCALHOST, port_of(&sink).unwrap()),
        marker_size_m: 0.024,
        send_log: None,
    };
    let stop = std::sync::atomic::AtomicBool::new(false);
    let sent =
        navtwin_devices::natnet::run_motive_emulator(Box::new(Finite(5)), bodies(), config, &stop)
            .unwrap();
    assert_eq!(sent, 5);
}

#[test]
fn a_tap_sees_every_datagram_before_the_frame_it_becomes() {
    use navtwin_devices::natnet::{Packet, Version, decode_packet};
    use navtwin_devices::record::{Channel, Tap};
    use std::sync::{Arc, Mutex};
    let data = data_socket(None);
    let data_port = port_of(&data).unwrap();
    let emu = emulator(SocketAddrV4::new(Ipv4Addr::LOCALHOST, data_port));
    let mut tracker = NatNetTracker::on_socket(
        client_config(emu.command_address().port(), data_port, None),
        data,
    );
    let seen = Arc::new(Mutex::new(Vec::new()));
    let tap: Tap = {
        let seen = seen.clone();
        Arc::new(move |c, at, b: &[u8]| seen.lock().unwrap().push((c, at, b.to_vec())))
    };
    tracker.set_tap(tap);
    let frames: Vec<u64> = (0..5)
        .map(|_| tracker.next_frame().expect("frame").frame_number)
        .collect();
    emu.stop();
    let seen = seen.lock().unwrap().clone();
    // The connection's ping response and model definitions, then one datagram per frame.
    let kinds: Vec<Channel> = seen.iter().map(|(c, _, _)| *c).collect();
    assert_eq!(kinds[..2], [Channel::NatNetCommand, Channel::NatNetCommand]);
    assert!(matches!(
        decode_packet(&seen[0].2, Version::V2_7),
        Ok(Packet::PingResponse(_))
    ));
    assert!(matches!(
        decode_packet(&seen[1].2, Version::V2_7),
        Ok(Packet::ModelDef(_))
    ));
    let recorded: Vec<i32> = seen[2..]
        .iter()
        .map(|(c, _, b)| {
            assert_eq!(*c, Channel::NatNetData);
            match decode_packet(b, Version::V2_7) {
                Ok(Packet::FrameOfData(f)) => f.frame_number,
                other => panic!("{other:?}"),
            }
        })
        .collect();
    let frames: Vec<i32> = frames.iter().map(|n| i32::try_from(*n).unwrap()).collect();
    assert_eq!(recorded, frames);
    assert!(
        seen.windows(2).all(|w| w[0].1 <= w[1].1),
        "receive times in order"
    );
}

/// Frames of [`Scripted`] numbered from here on come from the forger.
const FORGED_FROM: u64 = 1_000_000;

/// Another host's stream: [`Scripted`]'s frames numbered from [`FORGED_FROM`] (so that one
/// is always the newest queued) with the stylus 500 mm away from Motive's.
struct Forged(Scripted);

impl Tracker for Forged {
    fn next_frame(&mut self) -> Result<TrackerFrame, DeviceError> {
        let mut frame = self.0.next_frame()?;
        frame.frame_number += FORGED_FROM;
        for b in &mut frame.rigid_bodies {
            b.pose = Pose::from_parts(
                b.pose.iso.rotation.to_rotation_matrix(),
                b.pose.translation() + Vector3::new(500.0, 0.0, 0.0),
            );
        }
        Ok(frame)
    }
    fn frame_rate_hz(&self) -> f64 {
        RATE_HZ
    }
}

/// Asserts that a frame is Motive's: numbered as [`Scripted`] numbers and posed as it poses.
fn assert_from_motive(got: &TrackerFrame) {
    assert!(
        got.frame_number < FORGED_FROM,
        "forged frame {} used",
        got.frame_number
    );
    let want = scripted_frame(got.frame_number);
    let d =
        (got.rigid_bodies[0].pose.translation() - want.rigid_bodies[0].pose.translation()).norm();
    assert!(
        d < 1e-3,
        "frame {}: stylus {d} mm off Motive's",
        got.frame_number
    );
}

/// Motive on 127.0.0.1 and a forger on 127.0.0.2 stream to the same data port (or group):
/// the tracker yields Motive's frames only and counts every forged datagram.
fn a_second_senders_stream_is_dropped_and_counted(group: Option<Ipv4Addr>) {
    let data = data_socket(group);
    let data_port = port_of(&data).unwrap();
    let destination = SocketAddrV4::new(group.unwrap_or(Ipv4Addr::LOCALHOST), data_port);
    let motive = emulator(destination);
    let cfg = client_config(motive.command_address().port(), data_port, group);
    let mut tracker = NatNetTracker::connect_on(cfg, data).expect("client connects");
    let forger = MotiveEmulator::start(
        Box::new(Forged(Scripted { n: 0 })),
        bodies(),
        EmulatorConfig {
            local_address: Ipv4Addr::new(127, 0, 0, 2),
            command_port: 0,
            destination,
            marker_size_m: 0.024,
            send_log: None,
        },
    )
    .expect("a second sender on 127.0.0.2");
    let start = Instant::now();
    let mut used = 0;
    while forger.frames_sent() < 50 {
        assert!(start.elapsed() < Duration::from_secs(30), "forger too slow");
        assert_from_motive(&tracker.next_frame().expect("Motive's frame"));
        used += 1;
    }
    let forged = forger.stop();
    // The forged datagrams still queued are dropped by the next reads.
    while tracker.foreign_datagrams() < forged && start.elapsed() < Duration::from_secs(30) {
        assert_from_motive(&tracker.next_frame().expect("Motive's frame"));
    }
    assert_eq!(
        tracker.foreign_datagrams(),
        forged,
        "each forged datagram counted once"
    );
    assert!(used >= 10, "Motive's stream used meanwhile ({used} frames)");
    assert!(tracker.is_connected() && !tracker.is_stale());
    motive.stop();
}

#[test]
fn a_second_senders_unicast_stream_is_dropped_and_counted() {
    a_second_senders_stream_is_dropped_and_counted(None);
}

#[test]
fn a_second_senders_multicast_stream_is_dropped_and_counted() {
    a_second_senders_stream_is_dropped_and_counted(Some(GROUP));
}

/// A signal (SIGUSR1 here, SIGTERM for `navtwin live`, both registered by signal-hook with
/// SA_RESTART) interrupts a socket wait that has a timeout all the same (EINTR): the
/// client waits on and takes the frame that comes after it.
#[cfg(target_os = "linux")]
#[test]
fn a_signal_during_the_wait_is_not_a_socket_failure() {
    use navtwin_devices::natnet::{
        NatNetClient, Packet, Version, encode_packet, from_tracker_frame,
    };
    use std::os::unix::thread::{JoinHandleExt, RawPthread};
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};
    unsafe extern "C" {
        fn pthread_kill(thread: RawPthread, signal: std::ffi::c_int) -> std::ffi::c_int;
    }
    let caught = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGUSR1, caught.clone()).unwrap();
    // Motive answers commands; its frames go elsewhere, so the client waits.
    let elsewhere = udp_socket().unwrap();
    let motive = emulator(SocketAddrV4::new(
        Ipv4Addr::LOCALHOST,
        port_of(&elsewhere).unwrap(),
    ));
    let data = data_socket(None);
    let data_port = port_of(&data).unwrap();
    let mut client = NatNetClient::connect_on(
        &NatNetConfig {
            timeout: Duration::from_secs(20),
            ..client_config(motive.command_address().port(), data_port, None)
        },
        data,
        None,
    )
    .expect("client connects");
    let waiting = std::thread::spawn(move || client.receive_frame());
    for _ in 0..5 {
        std::thread::sleep(Duration::from_millis(50));
        assert!(!waiting.is_finished(), "the wait ended at a signal");
        // SAFETY: the thread is not joined yet, so its pthread_t is valid.
        assert_eq!(
            unsafe { pthread_kill(waiting.as_pthread_t(), signal_hook::consts::SIGUSR1) },
            0
        );
    }
    let frame = Packet::FrameOfData(from_tracker_frame(&scripted_frame(7), 0.024));
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .send_to(
            &encode_packet(&frame, Version::V2_7).unwrap(),
            ("127.0.0.1", data_port),
        )
        .unwrap();
    let got = waiting.join().unwrap();
    assert!(
        caught.load(Ordering::Relaxed),
        "the signal reached the waiting thread"
    );
    assert_eq!(got.map(|f| f.frame_number), Ok(7));
    motive.stop();
}

/// The send log has one line per datagram sent, in frame order, each stamped before the
/// datagram could be read: 30 datagrams read on loopback, the emulator stopped, then every
/// datagram read is a line of the log whose monotonic stamp precedes its receipt, and the
/// log has exactly as many lines as the emulator counted sends, frames 1, 2, 3, … (the
/// scripted tracker's numbers), with increasing stamps.
#[test]
fn the_send_log_has_one_line_per_datagram_in_frame_order() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("sends.log");
    let sink = udp_socket().unwrap();
    sink.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let config = EmulatorConfig {
        command_port: 0,
        destination: SocketAddrV4::new(Ipv4Addr::LOCALHOST, port_of(&sink).unwrap()),
        send_log: Some(path.clone()),
        ..EmulatorConfig::default()
    };
    let emu = MotiveEmulator::start(Box::new(Scripted { n: 0 }), bodies(), config).unwrap();
    let mut buf = vec![0u8; 65_536];
    let mut read = Vec::new();
    for _ in 0..30 {
        let n = sink.recv(&mut buf).expect("a datagram within 5 s");
        let at = monotonic_ns();
        let Ok(Packet::FrameOfData(f)) = decode_packet(&buf[..n], Version::V2_7) else {
            panic!("a frame of data")
        };
        read.push((u64::try_from(f.frame_number).unwrap(), at));
    }
    let sent = emu.stop();
    let log = read_stamp_log(&path).unwrap();
    assert_eq!(log.len() as u64, sent, "one line per datagram sent");
    for (i, line) in log.iter().enumerate() {
        assert_eq!(line.key, i as u64 + 1, "frames in order, none missing");
    }
    assert!(
        log.windows(2)
            .all(|w| w[1].monotonic_ns > w[0].monotonic_ns && w[1].unix_ns > w[0].unix_ns),
        "stamps increase"
    );
    for (frame, at) in read {
        let line = log[usize::try_from(frame).unwrap() - 1];
        assert_eq!(line.key, frame);
        assert!(
            line.monotonic_ns < at,
            "frame {frame} stamped after its receipt"
        );
    }
}

/// A send log that cannot be created stops the emulator from starting (a typed i/o error
/// naming the log), instead of streaming without it.
#[test]
fn an_uncreatable_send_log_is_refused_at_start() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("no such dir").join("sends.log");
    let config = EmulatorConfig {
        command_port: 0,
        destination: SocketAddrV4::new(Ipv4Addr::LOCALHOST, 9),
        send_log: Some(path),
        ..EmulatorConfig::default()
    };
    let e = MotiveEmulator::start(Box::new(Scripted { n: 0 }), bodies(), config).unwrap_err();
    assert!(
        matches!(&e, NatNetError::Io { kind: std::io::ErrorKind::NotFound, message } if message.contains("stamp log")),
        "{e:?}"
    );
}
