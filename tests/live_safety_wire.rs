//! Issue 16 over the wire, with the shipped configurations as shipped (only their
//! placeholder addresses pointed at 127.0.0.1): the NatNet stall timeout of
//! `config/live-lab.toml` against a Motive emulator whose stream stalls.

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

use navtwin_core::{DeviceError, Tracker, TrackerFrame};
use navtwin_devices::natnet::{EmulatorConfig, MotiveEmulator};
use navtwin_lab::device_set::TrackerConfig;
use navtwin_nav::LiveConfig;
use navtwin_nav::config::stall_timeout_ms;
use navtwin_testkit::ports::{port_of, udp_socket};
use std::net::{Ipv4Addr, SocketAddrV4};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

fn shipped(name: &str) -> String {
    std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("config")
            .join(name),
    )
    .unwrap()
}

/// Frames at 100 fps until `stalled` is set; then none (the stream stalls).
struct Stallable {
    n: u64,
    stalled: Arc<AtomicBool>,
}

impl Tracker for Stallable {
    fn next_frame(&mut self) -> Result<TrackerFrame, DeviceError> {
        if self.stalled.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_secs(2));
            return Err(DeviceError::timeout("stalled"));
        }
        self.n += 1;
        Ok(TrackerFrame {
            frame_number: self.n,
            timestamp_s: self.n as f64 * 0.01,
            latency_ms: 0.0,
            rigid_bodies: vec![],
            unlabelled: vec![],
        })
    }
    fn frame_rate_hz(&self) -> f64 {
        100.0
    }
}

#[test]
fn the_shipped_lab_configuration_notices_a_stalled_stream_within_a_few_frames() {
    // The tracker's data socket, bound now and handed over bound (no port released).
    let data = udp_socket().unwrap();
    let data_port = port_of(&data).unwrap();
    let stalled = Arc::new(AtomicBool::new(false));
    let motive = MotiveEmulator::start(
        Box::new(Stallable {
            n: 0,
            stalled: stalled.clone(),
        }),
        vec![],
        EmulatorConfig {
            command_port: 0,
            destination: SocketAddrV4::new(Ipv4Addr::LOCALHOST, data_port),
            ..EmulatorConfig::default()
        },
    )
    .unwrap();
    // live-lab.toml as shipped, its Motive and this PC on loopback, unicast.
    let text = shipped("live-lab.toml")
        .replace("\"192.0.2.10\"", "\"127.0.0.1\"")
        .replace("\"192.0.2.20\"", "\"127.0.0.1\"")
        .replace("multicast = \"239.255.42.99\"", "")
        .replace(
            "command_port = 1510",
            &format!("command_port = {}", motive.command_address().port()),
        )
        .replace("data_port = 1511", &format!("data_port = {data_port}"));
    let cfg = LiveConfig::parse(&text, Path::new(env!("CARGO_MANIFEST_DIR"))).unwrap();
    let TrackerConfig::Natnet(n) = &cfg.devices.tracker else {
        panic!("live-lab.toml has no NatNet tracker");
    };
    assert_eq!(n.timeout_ms, stall_timeout_ms(n.frame_rate_hz));
    let mut tracker = n.open_on(data, None);
    let start = Instant::now();
    let mut frames = 0;
    let mut gaps = 0;
    while start.elapsed() < Duration::from_millis(500) {
        match tracker.next_frame() {
            Ok(_) => frames += 1,
            Err(_) => gaps += 1,
        }
    }
    assert!(frames > 10, "{frames} frames in 0.5 s");
    stalled.store(true, Ordering::Relaxed);
    let since = Instant::now();
    let noticed = loop {
        if tracker.next_frame().is_err() {
            break since.elapsed();
        }
        assert!(
            since.elapsed() < Duration::from_secs(2),
            "a stall never noticed"
        );
    };
    eprintln!(
        "live-lab.toml stall timeout {} ms: {frames} frames and {gaps} timeouts in 0.5 s of stream; stall noticed {:.1} ms after the last frame was due",
        n.timeout_ms,
        noticed.as_secs_f64() * 1e3
    );
    // Three frame periods for the frame, as long for the liveness ping, and a frame in
    // flight: within ten frame periods (the shipped 500 ms before issue 16 took 500–1000).
    let bound = Duration::from_secs_f64(10.0 / n.frame_rate_hz);
    assert!(noticed < bound, "stall noticed after {noticed:?}");
    motive.stop();
}
