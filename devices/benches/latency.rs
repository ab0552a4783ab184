//! Hot-path latency: a NatNet 2.7 frame in → an OpenIGTLink TRANSFORM out. In process
//! (decode, map to mm, encode) and over loopback (UDP datagram → our decoder → our
//! OpenIGTLink server → our client's reader), with p50/p99 of the loopback path printed.

// A bench: its setup unwraps and prints (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]

use criterion::{Criterion, criterion_group, criterion_main};
use navtwin_devices::natnet::{Packet, Version, decode_packet, to_tracker_frame};
use navtwin_devices::openigtlink::{
    Content, IgtlClient, IgtlServer, Message, Transform, encode_message_into,
};
use std::collections::HashMap;
use std::hint::black_box;
use std::net::UdpSocket;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// The real Motive 1.7.2 frame of `devices/tests/data/natnet` (see its README.md).
fn capture() -> Vec<u8> {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/natnet/m172_001.bin");
    std::fs::read(&path).unwrap_or_else(|e| panic!("Motive capture {}: {e}", path.display()))
}

fn names() -> HashMap<i32, String> {
    HashMap::from([(1, "Rigid Body 1".to_string())])
}

/// One datagram to one TRANSFORM message: what the bridge does per frame.
fn frame_to_transform(datagram: &[u8], names: &HashMap<i32, String>, out: &mut Vec<u8>) {
    let Ok(Packet::FrameOfData(f)) = decode_packet(datagram, Version::V2_7) else {
        panic!("capture is a frame")
    };
    let frame = to_tracker_frame(&f, names, 10.0).expect("maps");
    let body = &frame.rigid_bodies[0];
    let m = Message::new(
        "StylusToTracker",
        Content::Transform(Transform::from_pose(&body.pose)),
    );
    encode_message_into(&m, out).expect("encodes");
}

fn in_process(c: &mut Criterion) {
    let bytes = capture();
    let names = names();
    let mut out = Vec::with_capacity(128);
    c.bench_function("natnet_frame_to_igtl_transform", |b| {
        b.iter(|| frame_to_transform(black_box(&bytes), &names, &mut out))
    });
}

/// A bridge thread: UDP in, TRANSFORM out through an [`IgtlServer`].
struct Loopback {
    udp_in: UdpSocket,
    target: std::net::SocketAddr,
    client: IgtlClient,
    stop: Arc<AtomicBool>,
    bridge: Option<std::thread::JoinHandle<()>>,
}

impl Loopback {
    fn new() -> Self {
        let bridge_socket = UdpSocket::bind("127.0.0.1:0").unwrap();
        bridge_socket
            .set_read_timeout(Some(Duration::from_millis(20)))
            .unwrap();
        let target = bridge_socket.local_addr().unwrap();
        let server = IgtlServer::bind("127.0.0.1:0".parse().unwrap()).unwrap();
        let client = IgtlClient::connect(server.local_addr(), Duration::from_secs(1)).unwrap();
        let start = Instant::now();
        while server.peer_count() == 0 {
            assert!(
                start.elapsed() < Duration::from_secs(5),
                "client never connected"
            );
            std::thread::sleep(Duration::from_millis(1));
        }
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let bridge = std::thread::spawn(move || {
            let names = names();
            let mut buf = vec![0u8; 65_536];
            while !flag.load(Ordering::Relaxed) {
                let Ok(n) = bridge_socket.recv(&mut buf) else {
                    continue;
                };
                let Ok(Packet::FrameOfData(f)) = decode_packet(&buf[..n], Version::V2_7) else {
                    continue;
                };
                let frame = to_tracker_frame(&f, &names, 10.0).expect("maps");
                let pose = frame.rigid_bodies[0].pose;
                let m = Message::new(
                    "StylusToTracker",
                    Content::Transform(Transform::from_pose(&pose)),
                );
                server.send(&m).expect("sent");
            }
        });
        Self {
            udp_in: UdpSocket::bind("127.0.0.1:0").unwrap(),
            target,
            client,
            stop,
            bridge: Some(bridge),
        }
    }

    fn round_trip(&self, datagram: &[u8]) -> Duration {
        let t0 = Instant::now();
        self.udp_in.send_to(datagram, self.target).unwrap();
        self.client
            .recv_timeout(Duration::from_secs(1))
            .expect("transform came back");
        t0.elapsed()
    }
}

impl Drop for Loopback {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(b) = self.bridge.take() {
            let _ = b.join();
        }
    }
}

fn loopback(c: &mut Criterion) {
    let bytes = capture();
    let lb = Loopback::new();
    c.bench_function("natnet_udp_to_igtl_tcp_loopback", |b| {
        b.iter(|| lb.round_trip(black_box(&bytes)))
    });
    let mut samples: Vec<Duration> = (0..2000).map(|_| lb.round_trip(&bytes)).collect();
    samples.sort();
    let q = |p: f64| samples[((samples.len() - 1) as f64 * p) as usize];
    println!(
        "loopback NatNet frame in -> OpenIGTLink TRANSFORM out, 2000 samples: p50 {:?}, p99 {:?}, max {:?}",
        q(0.50),
        q(0.99),
        q(1.0)
    );
}

criterion_group!(benches, in_process, loopback);
criterion_main!(benches);
