//! Property tests of the KukaVarProxy decoders, value parsers and the emulator's framing,
//! over arbitrary bytes (bounded case counts).

use navtwin_core::DeviceError;
use navtwin_devices::kukavarproxy::codec::{
    MAX_FRAME_LEN, decode_reply, decode_request, encode_reply, encode_request, split_frame,
};
use navtwin_devices::kukavarproxy::{
    ClientConfig, E6Axis, E6Pos, EmulatorConfig, KrlFrame, KrlValue, KukaVarProxyClient,
    KukaVarProxyEmulator, Reply, Request, RequestKind,
};
use navtwin_testkit::FakeRobot;
use proptest::prelude::*;
use proptest::strategy::ValueTree;
use std::io::Write;
use std::net::TcpStream;

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn decoders_never_panic_and_frames_stay_in_bounds(
        bytes in proptest::collection::vec(any::<u8>(), 0..600)
    ) {
        let _ = decode_request(&bytes);
        let _ = decode_reply(&bytes);
        if let Some((_, frame, len)) = split_frame(&bytes) {
            prop_assert!(len <= bytes.len() && len <= MAX_FRAME_LEN);
            prop_assert_eq!(frame.len(), len);
            if let Ok(r) = decode_request(frame) {
                // Whatever decodes re-encodes to the same bytes.
                prop_assert_eq!(encode_request(&r).unwrap(), frame.to_vec());
            }
            if let Ok(r) = decode_reply(frame) {
                prop_assert_eq!(encode_reply(&r).unwrap(), frame.to_vec());
            }
        }
    }

    #[test]
    fn requests_and_replies_round_trip(
        id in any::<u16>(),
        name in "[$A-Z_\\[\\]0-9]{0,40}",
        value in proptest::option::of("\\PC{0,120}"),
        ok in any::<bool>(),
    ) {
        let kind = value.clone().map_or(RequestKind::Read, RequestKind::Write);
        let req = Request { id, name, kind };
        let bytes = encode_request(&req).unwrap();
        let (got_id, frame, len) = split_frame(&bytes).unwrap();
        prop_assert_eq!((got_id, len), (id, bytes.len()));
        prop_assert_eq!(decode_request(frame).unwrap(), req);
        let reply = Reply { id, mode: u8::from(value.is_some()), value: value.unwrap_or_default(), ok };
        prop_assert_eq!(decode_reply(&encode_reply(&reply).unwrap()).unwrap(), reply);
    }

    #[test]
    fn value_parsers_never_panic_and_what_parses_round_trips(
        text in "[{}:,. 0-9eE+\\-XYZABCSTE1-6a-z]{0,120}"
    ) {
        if let Ok(p) = E6Pos::parse_krl(&text) {
            prop_assert_eq!(E6Pos::parse_krl(&p.to_krl().unwrap()).is_ok(), true);
        }
        if let Ok(a) = E6Axis::parse_krl(&text) {
            prop_assert_eq!(E6Axis::parse_krl(&a.to_krl().unwrap()).is_ok(), true);
        }
        if let Ok(f) = KrlFrame::parse_krl(&text) {
            prop_assert_eq!(KrlFrame::parse_krl(&f.to_krl().unwrap()).is_ok(), true);
        }
        let _ = (bool::parse_krl(&text), i32::parse_krl(&text), f64::parse_krl(&text));
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn e6pos_text_round_trips_to_the_printed_precision(
        v in proptest::array::uniform6(-1e4..1e4f64),
        s in proptest::option::of(0u8..8),
        t in proptest::option::of(0u8..64),
    ) {
        let p = E6Pos {
            pose: navtwin_core::KukaPose { x: v[0], y: v[1], z: v[2], a: v[3], b: v[4], c: v[5] },
            s,
            t,
            e: [0.0; 6],
        };
        let text = p.to_krl().unwrap();
        // A whole reply (10 bytes of framing) fits py-openshowvar's single recv(256).
        prop_assert!(10 + text.len() <= 256, "{} bytes", 10 + text.len());
        let back = E6Pos::parse_krl(&text).unwrap();
        let got = [back.pose.x, back.pose.y, back.pose.z, back.pose.a, back.pose.b, back.pose.c];
        for (a, b) in got.iter().zip(&v) {
            // Six decimals on the wire.
            prop_assert!((a - b).abs() <= 5.000001e-7);
        }
        prop_assert_eq!((back.s, back.t), (s, t));
    }
}

#[test]
fn emulator_survives_garbage_and_keeps_serving() {
    let emu = KukaVarProxyEmulator::bind(
        // Room for every garbage connection still in the accept backlog: this test is
        // about framing, not the client limit.
        EmulatorConfig {
            port: 0,
            max_clients: 128,
            ..EmulatorConfig::default()
        },
        // A robot that never moves: this test is about framing, not motion.
        Box::new(FakeRobot::new().refusing(DeviceError::refused("parked"))),
    )
    .unwrap()
    .spawn()
    .unwrap();
    let addr = emu.local_addr();
    let mut runner = proptest::test_runner::TestRunner::deterministic();
    let strategy = proptest::collection::vec(any::<u8>(), 1..300);
    for _ in 0..64 {
        let garbage = strategy.new_tree(&mut runner).unwrap().current();
        let mut s = TcpStream::connect(addr).unwrap();
        // The peer may close on us mid-write; either way the emulator must carry on.
        let _ = s.write_all(&garbage);
    }
    let mut c = KukaVarProxyClient::new(ClientConfig {
        host: addr.ip().to_string(),
        port: addr.port(),
        ..ClientConfig::default()
    });
    assert_eq!(c.read("PING").unwrap(), "PONG");
    assert!(c.read("$POS_ACT").is_ok());
    // Every garbage connection was closed by its peer; the emulator lets go of each.
    let t0 = std::time::Instant::now();
    while emu.client_count() > 1 && t0.elapsed() < std::time::Duration::from_secs(5) {
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    assert_eq!(emu.client_count(), 1);
    emu.stop();
}
