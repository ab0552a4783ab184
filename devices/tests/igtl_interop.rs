//! OpenIGTLink against pyigtl over loopback, in both roles and both directions, and our
//! server with several clients, bad messages and GET_/STT_/STP_ requests, and Slicer served
//! when idle or half-open connections have taken every place.

// Test code: its helpers outside #[test] unwrap and print too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stderr)]

mod natnet_support;

use nalgebra::{Point3, Rotation3, Vector3};
use natnet_support::{finish, python, spawn_python};
use navtwin_core::{Pose, SlicerLink, SlicerMessage};
use navtwin_devices::openigtlink::{
    Content, DEFAULT_MAX_PEERS, IgtlClient, IgtlServer, IgtlSlicerLink, Message, Request,
    RequestKind, ServerLimits, encode_message, names, status_code,
};
use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::time::{Duration, Instant};

fn localhost() -> SocketAddr {
    "127.0.0.1:0".parse().unwrap()
}

fn stylus_pose() -> Pose {
    Pose::from_parts(
        Rotation3::from_euler_angles(0.1, 0.2, -0.3),
        Vector3::new(12.5, -40.0, -1395.25),
    )
}

/// Polls a link until `want` messages came or 10 s passed.
fn poll_until(link: &mut IgtlSlicerLink, want: usize) -> Vec<SlicerMessage> {
    let start = Instant::now();
    let mut got = Vec::new();
    while got.len() < want && start.elapsed() < Duration::from_secs(10) {
        got.extend(link.poll().unwrap());
        std::thread::sleep(Duration::from_millis(10));
    }
    got
}

fn assert_close_pose(matrix: &serde_json::Value, pose: &Pose) {
    let m = pose.to_matrix4();
    for r in 0..4 {
        for c in 0..4 {
            let got = matrix[r][c].as_f64().unwrap();
            let tol = if c == 3 { 1e-3 } else { 1e-6 };
            assert!(
                (got - m[(r, c)]).abs() < tol,
                "[{r}][{c}] {got} vs {}",
                m[(r, c)]
            );
        }
    }
}

/// The Target transform a Slicer peer sends, encoded.
fn encoded_target() -> Vec<u8> {
    encode_message(&Message::new(
        "Target",
        Content::Transform(navtwin_devices::openigtlink::Transform::from_pose(
            &target_pose(),
        )),
    ))
    .unwrap()
}

fn target_pose() -> Pose {
    Pose::from_parts(
        Rotation3::from_axis_angle(&Vector3::x_axis(), 0.5),
        Vector3::new(1.0, 2.0, 3.0),
    )
}

/// pyigtl as Slicer: connects, waits for StylusToTracker, sends Target, fiducials and text.
const PY_CLIENT: &str = r#"
import json, sys, time, numpy as np, pyigtl
c = pyigtl.OpenIGTLinkClient(host="127.0.0.1", port=int(sys.argv[1]))
m = c.wait_for_message("StylusToTracker", timeout=8)
t = np.array([[1,0,0,1],[0,np.cos(.5),-np.sin(.5),2],[0,np.sin(.5),np.cos(.5),3],[0,0,0,1]])
c.send_message(pyigtl.TransformMessage(t, device_name="Target"))
c.send_message(pyigtl.PointMessage([[1,2,3],[4,5,6.5]], device_name="Fiducials"))
c.send_message(pyigtl.StringMessage("hello", device_name="Note"))
time.sleep(0.3)
c.stop()
print(json.dumps({"matrix": m.matrix.tolist() if m else None}))
"#;

#[test]
fn our_server_and_a_pyigtl_client() {
    let Some(py) = python() else { return };
    let mut link = IgtlSlicerLink::serve(localhost()).unwrap();
    let port = link.local_addr().unwrap().port();
    let child = spawn_python(&py, PY_CLIENT, &[port.to_string()]);
    // Stream until the peer has taken a message (pyigtl keeps the latest per name).
    let start = Instant::now();
    let mut received = Vec::new();
    while received.len() < 3 && start.elapsed() < Duration::from_secs(10) {
        link.send_transform(names::STYLUS_TO_TRACKER, &stylus_pose())
            .unwrap();
        received.extend(link.poll().unwrap());
        std::thread::sleep(Duration::from_millis(20));
    }
    let (ok, out, err) = finish(child, Duration::from_secs(10));
    assert!(ok, "pyigtl client failed: {err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_close_pose(&v["matrix"], &stylus_pose());
    assert_eq!(received.len(), 3, "{received:?}");
    let SlicerMessage::Transform { name, pose } = &received[0] else {
        panic!()
    };
    assert_eq!(name, "Target");
    assert!((pose.translation() - target_pose().translation()).norm() < 1e-5);
    assert!((pose.iso.rotation.inverse() * target_pose().iso.rotation).angle() < 1e-6);
    let SlicerMessage::Points { name, points } = &received[1] else {
        panic!()
    };
    assert_eq!(name, "Fiducials");
    assert_eq!(
        points,
        &[Point3::new(1.0, 2.0, 3.0), Point3::new(4.0, 5.0, 6.5)]
    );
    assert_eq!(
        received[2],
        SlicerMessage::Text {
            name: "Note".into(),
            text: "hello".into()
        }
    );
}

/// pyigtl as a server: sends RefCalib until it has our Current, then prints it.
const PY_SERVER: &str = r#"
import json, sys, time, numpy as np, pyigtl
s = pyigtl.OpenIGTLinkServer(port=int(sys.argv[1]), local_server=True)
t = np.eye(4); t[:3, 3] = [5, 6, 7]
m, sent = None, 0
end = time.time() + 8
while (m is None or sent < 3) and time.time() < end:
    if s.is_connected():
        s.send_message(pyigtl.TransformMessage(t, device_name="RefCalib"))
        sent += 1
    if m is None:
        m = s.wait_for_message("Current", timeout=0.05)
    else:
        time.sleep(0.05)
time.sleep(0.2)
print(json.dumps({"matrix": m.matrix.tolist() if m else None}))
s.stop()
"#;

#[test]
fn a_pyigtl_server_and_our_client() {
    let Some(py) = python() else { return };
    let port = TcpListener::bind(localhost())
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let child = spawn_python(&py, PY_SERVER, &[port.to_string()]);
    let addr: SocketAddr = format!("127.0.0.1:{port}").parse().unwrap();
    let start = Instant::now();
    let mut link = loop {
        match IgtlSlicerLink::connect(addr, Duration::from_millis(200)) {
            Ok(l) => break l,
            Err(_) if start.elapsed() < Duration::from_secs(8) => {
                std::thread::sleep(Duration::from_millis(50))
            }
            Err(e) => panic!("no pyigtl server: {e}"),
        }
    };
    let current = stylus_pose();
    let mut received = Vec::new();
    let mut sent = 0;
    while received.is_empty() && start.elapsed() < Duration::from_secs(10) {
        // The peer may close once it has our message: later sends may fail.
        sent += usize::from(link.send_transform(names::CURRENT, &current).is_ok());
        received.extend(link.poll().unwrap_or_default());
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(sent > 0);
    let (ok, out, err) = finish(child, Duration::from_secs(10));
    assert!(ok, "pyigtl server failed: {err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_close_pose(&v["matrix"], &current);
    let SlicerMessage::Transform { name, pose } = &received[0] else {
        panic!("{received:?}")
    };
    assert_eq!(name, names::REF_CALIB);
    assert!((pose.translation() - Vector3::new(5.0, 6.0, 7.0)).norm() < 1e-6);
}

fn read_message(s: &mut TcpStream) -> Message {
    let mut head = [0u8; 58];
    s.read_exact(&mut head).unwrap();
    let n = u64::from_be_bytes(head[42..50].try_into().unwrap()) as usize;
    let mut all = head.to_vec();
    all.resize(58 + n, 0);
    s.read_exact(&mut all[58..]).unwrap();
    navtwin_devices::openigtlink::decode_message(&all).unwrap()
}

fn raw_client(server: &IgtlServer, expected_peers: usize) -> TcpStream {
    let s = TcpStream::connect(server.local_addr()).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let start = Instant::now();
    while server.peer_count() < expected_peers && start.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(5));
    }
    assert_eq!(server.peer_count(), expected_peers);
    s
}

#[test]
fn bad_messages_are_dropped_and_the_connection_survives() {
    let mut link = IgtlSlicerLink::serve(localhost()).unwrap();
    let addr = link.local_addr().unwrap();
    let mut raw = TcpStream::connect(addr).unwrap();
    let good = encoded_target();
    let mut bad_crc = good.clone();
    bad_crc[60] ^= 0x40;
    let mut bad_length = encode_message(&Message::new(
        "Target",
        Content::Other {
            type_name: "TRANSFORM".into(),
            body: vec![0; 47],
        },
    ))
    .unwrap();
    bad_length[14] = b'X';
    for bytes in [&bad_crc, &bad_length, &good] {
        raw.write_all(bytes).unwrap();
    }
    let got = poll_until(&mut link, 1);
    assert_eq!(got.len(), 1, "only the good message: {got:?}");
    assert!(matches!(&got[0], SlicerMessage::Transform { name, .. } if name == "Target"));
    assert_eq!(link.peer_count(), 1, "the connection survived");
    // Non-rigid transforms are rejected (logged), not turned into poses.
    let sheared = navtwin_devices::openigtlink::Transform([
        2.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0,
    ]);
    raw.write_all(&encode_message(&Message::new("Target", Content::Transform(sheared))).unwrap())
        .unwrap();
    raw.write_all(&good).unwrap();
    let got = poll_until(&mut link, 1);
    assert_eq!(got.len(), 1);
}

#[test]
fn several_clients_get_the_stream() {
    let mut link = IgtlSlicerLink::serve(localhost()).unwrap();
    let addr = link.local_addr().unwrap();
    let clients: Vec<IgtlClient> = (0..3)
        .map(|_| IgtlClient::connect(addr, Duration::from_secs(2)).unwrap())
        .collect();
    let start = Instant::now();
    while link.peer_count() < 3 && start.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(5));
    }
    link.send_transform(names::REFERENCE_TO_TRACKER, &stylus_pose())
        .unwrap();
    for c in &clients {
        let m = c
            .recv_timeout(Duration::from_secs(5))
            .expect("each client gets it");
        assert_eq!(m.device_name, names::REFERENCE_TO_TRACKER);
    }
    drop(clients);
    let start = Instant::now();
    while link.peer_count() > 0 && start.elapsed() < Duration::from_secs(5) {
        let _ = link.send_transform(names::REFERENCE_TO_TRACKER, &stylus_pose());
        std::thread::sleep(Duration::from_millis(10));
    }
    assert_eq!(link.peer_count(), 0, "closed clients are dropped");
}

#[test]
fn a_frames_transforms_go_out_together_in_order() {
    let mut link = IgtlSlicerLink::serve(localhost()).unwrap();
    let client = IgtlClient::connect(link.local_addr().unwrap(), Duration::from_secs(2)).unwrap();
    until_peers(&link, 1);
    let (a, b) = (stylus_pose(), target_pose());
    link.send_transforms(&[(names::REFERENCE_TO_TRACKER, a), (names::REFERENCE, b)])
        .unwrap();
    for (name, pose) in [(names::REFERENCE_TO_TRACKER, a), (names::REFERENCE, b)] {
        let m = client
            .recv_timeout(Duration::from_secs(5))
            .expect("both arrive");
        assert_eq!(m.device_name, name);
        let Content::Transform(t) = m.content else {
            panic!("{m:?}")
        };
        assert!((t.to_pose().unwrap().translation() - pose.translation()).norm() < 1e-4);
    }
}

fn request(kind: RequestKind, data_type: &str, device: &str) -> Vec<u8> {
    encode_message(&Message::new(
        device,
        Content::Request(Request {
            kind,
            data_type: data_type.into(),
            payload: Vec::new(),
        }),
    ))
    .unwrap()
}

#[test]
fn get_stt_stp_requests() {
    let server = IgtlServer::bind(localhost()).unwrap();
    let pose = stylus_pose();
    let tf = |name: &str| {
        Message::new(
            name,
            Content::Transform(navtwin_devices::openigtlink::Transform::from_pose(&pose)),
        )
    };
    server.send(&tf(names::STYLUS_TO_TRACKER)).unwrap();
    server.send(&tf(names::REFERENCE_TO_TRACKER)).unwrap();
    let mut raw = raw_client(&server, 1);
    // GET_TRANS for one device answers with its last transform.
    raw.write_all(&request(
        RequestKind::Get,
        "TRANS",
        names::STYLUS_TO_TRACKER,
    ))
    .unwrap();
    let m = read_message(&mut raw);
    assert_eq!(m.device_name, names::STYLUS_TO_TRACKER);
    assert!(matches!(m.content, Content::Transform(_)));
    // Nothing under that name: STATUS NOT_FOUND.
    raw.write_all(&request(RequestKind::Get, "POINT", "Fiducials"))
        .unwrap();
    let m = read_message(&mut raw);
    assert!(
        matches!(m.content, Content::Status(ref s) if s.code == status_code::NOT_FOUND),
        "{m:?}"
    );
    // STP_ stops the type for this client (answered by RTS_); STT_ resumes it.
    raw.write_all(&request(RequestKind::Stop, "TRANS", ""))
        .unwrap();
    let m = read_message(&mut raw);
    assert_eq!(m.content.type_name(), "RTS_TRANS");
    server.send(&tf(names::STYLUS)).unwrap();
    server
        .send(&Message::new(
            "Note",
            Content::Other {
                type_name: "STRING".into(),
                body: vec![0, 3, 0, 1, b'x'],
            },
        ))
        .unwrap();
    let m = read_message(&mut raw);
    assert_eq!(m.device_name, "Note", "the stopped transform was not sent");
    raw.write_all(&request(RequestKind::Start, "TRANS", ""))
        .unwrap();
    assert_eq!(read_message(&mut raw).content.type_name(), "RTS_TRANS");
    server.send(&tf(names::STYLUS)).unwrap();
    assert_eq!(read_message(&mut raw).device_name, names::STYLUS);
    assert!(
        server.drain().is_empty(),
        "requests are answered, not delivered"
    );
}

fn frame_with(bodies: &[(&str, bool)]) -> navtwin_core::TrackerFrame {
    navtwin_core::TrackerFrame {
        frame_number: 1,
        timestamp_s: 0.01,
        latency_ms: 10.0,
        rigid_bodies: bodies
            .iter()
            .enumerate()
            .map(|(i, (name, valid))| navtwin_core::RigidBodyState {
                id: i as i32 + 1,
                name: (*name).into(),
                pose: stylus_pose(),
                markers: Vec::new(),
                mean_error_mm: 0.0,
                tracking_valid: *valid,
            })
            .collect(),
        unlabelled: Vec::new(),
    }
}

#[test]
fn tracker_frames_stream_as_transforms_and_tdata_after_stt() {
    let mut link = IgtlSlicerLink::serve(localhost()).unwrap();
    let mut raw = TcpStream::connect(link.local_addr().unwrap()).unwrap();
    raw.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let start = Instant::now();
    while link.peer_count() == 0 && start.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(5));
    }
    let frame = frame_with(&[("Reference", true), ("Stylus", true), ("Hidden", false)]);
    let map = [
        ("Reference", names::REFERENCE_TO_TRACKER),
        ("Stylus", names::STYLUS_TO_TRACKER),
        ("Hidden", "HiddenToTracker"),
    ];
    let send =
        |link: &mut IgtlSlicerLink| link.send_tracker_frame(&frame, "Tracker", &map).unwrap();
    assert_eq!(send(&mut link), 2, "the untracked body is not sent");
    let names_of = |raw: &mut TcpStream, n: usize| -> Vec<String> {
        (0..n).map(|_| read_message(raw).device_name).collect()
    };
    assert_eq!(
        names_of(&mut raw, 2),
        [names::REFERENCE_TO_TRACKER, names::STYLUS_TO_TRACKER]
    );
    raw.write_all(&request(RequestKind::Start, "TDATA", ""))
        .unwrap();
    assert_eq!(read_message(&mut raw).content.type_name(), "RTS_TDATA");
    send(&mut link);
    assert_eq!(
        names_of(&mut raw, 2),
        [names::REFERENCE_TO_TRACKER, names::STYLUS_TO_TRACKER]
    );
    let m = read_message(&mut raw);
    assert_eq!(m.device_name, "Tracker");
    let Content::TrackingData(elements) = m.content else {
        panic!("{m:?}")
    };
    let got: Vec<_> = elements.iter().map(|e| e.name.as_str()).collect();
    assert_eq!(got, [names::REFERENCE_TO_TRACKER, names::STYLUS_TO_TRACKER]);
    let pose = elements[1].transform.to_pose().unwrap();
    assert!((pose.translation() - stylus_pose().translation()).norm() < 1e-3);
    raw.write_all(&request(RequestKind::Stop, "TDATA", ""))
        .unwrap();
    assert_eq!(read_message(&mut raw).content.type_name(), "RTS_TDATA");
    send(&mut link);
    link.send_transform(names::CURRENT, &stylus_pose()).unwrap();
    assert_eq!(
        names_of(&mut raw, 3),
        [
            names::REFERENCE_TO_TRACKER,
            names::STYLUS_TO_TRACKER,
            names::CURRENT
        ],
        "no TDATA after STP_TDATA"
    );
}

#[test]
fn a_tap_sees_every_message_as_received_when_the_poll_takes_it() {
    use navtwin_devices::openigtlink::received_slicer_message;
    use navtwin_devices::record::{Channel, Tap};
    use std::sync::{Arc, Mutex};
    let mut link = IgtlSlicerLink::serve(localhost()).unwrap();
    let seen = Arc::new(Mutex::new(Vec::new()));
    let tap: Tap = {
        let seen = seen.clone();
        Arc::new(move |c, _, b: &[u8]| seen.lock().unwrap().push((c, b.to_vec())))
    };
    link.set_tap(tap);
    let mut raw = TcpStream::connect(link.local_addr().unwrap()).unwrap();
    let good = encoded_target();
    let mut bad_crc = good.clone();
    bad_crc[60] ^= 0x40;
    let get = request(RequestKind::Get, "TRANS", names::CURRENT);
    for bytes in [&bad_crc, &get, &good] {
        raw.write_all(bytes).unwrap();
    }
    let got = poll_until(&mut link, 1);
    // Rejected, answered and delivered: all three, byte for byte, in the order received.
    let seen = seen.lock().unwrap().clone();
    assert_eq!(
        seen,
        vec![
            (Channel::OpenIgtLink, bad_crc.clone()),
            (Channel::OpenIgtLink, get.clone()),
            (Channel::OpenIgtLink, good.clone()),
        ]
    );
    // What a replay decodes from the bytes is what the poll delivered.
    let decoded: Vec<SlicerMessage> = seen
        .iter()
        .filter_map(|(_, b)| received_slicer_message(b))
        .collect();
    assert_eq!(decoded, got);
}

/// Slicer connecting to a server whose places are taken: it sends a Target, which the link
/// delivers (the link never reporting its Slicer lost meanwhile), and gets the transforms
/// the link streams next.
fn slicer_is_served(link: &mut IgtlSlicerLink) {
    let mut slicer = TcpStream::connect(link.local_addr().unwrap()).unwrap();
    slicer
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    slicer.write_all(&encoded_target()).unwrap();
    let got = poll_until(link, 1);
    assert!(
        matches!(&got[..], [SlicerMessage::Transform { name, .. }] if name == names::TARGET),
        "the Target is delivered: {got:?}"
    );
    link.send_transform(names::REFERENCE_TO_TRACKER, &stylus_pose())
        .unwrap();
    link.send_transform(names::STYLUS_TO_TRACKER, &stylus_pose())
        .unwrap();
    assert_eq!(
        read_message(&mut slicer).device_name,
        names::REFERENCE_TO_TRACKER
    );
    assert_eq!(
        read_message(&mut slicer).device_name,
        names::STYLUS_TO_TRACKER
    );
}

/// Waits (10 s at most) until the link has `n` peers.
fn until_peers(link: &IgtlSlicerLink, n: usize) {
    let start = Instant::now();
    while link.peer_count() != n && start.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(5));
    }
    assert_eq!(link.peer_count(), n);
}

#[test]
fn sixty_four_idle_connections_do_not_lock_slicer_out() {
    let mut link = IgtlSlicerLink::serve(localhost()).unwrap();
    let addr = link.local_addr().unwrap();
    let crowd: Vec<TcpStream> = (0..64).map(|_| TcpStream::connect(addr).unwrap()).collect();
    slicer_is_served(&mut link);
    // Slicer and the three latest of the crowd (the default max_peers = 4).
    until_peers(&link, DEFAULT_MAX_PEERS);
    assert_eq!(link.refused_count(), 0, "replaced, not refused");
    drop(crowd);
}

#[test]
fn with_max_peers_1_a_half_open_connection_is_replaced_by_the_restarted_slicer() {
    let limits = ServerLimits {
        max_peers: 1,
        ..ServerLimits::default()
    };
    let mut link = IgtlSlicerLink::serve_with(localhost(), limits).unwrap();
    // The crashed Slicer's connection: open, silent, never reading.
    let mut half_open = TcpStream::connect(link.local_addr().unwrap()).unwrap();
    until_peers(&link, 1);
    assert_eq!(link.poll(), Ok(vec![]), "a Slicer is connected");
    slicer_is_served(&mut link);
    until_peers(&link, 1);
    half_open
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    // What the link streamed before the replacement, then the end of the stream.
    let end = half_open.read_to_end(&mut Vec::new());
    assert!(
        end.as_ref()
            .map_or_else(|e| e.kind() == ErrorKind::ConnectionReset, |_| true),
        "the half-open connection is closed by the server: {end:?}"
    );
    assert_eq!(link.refused_count(), 0);
}
