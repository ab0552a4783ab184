//! Fault injection on the whole lab (issue 9): a failed tracker-calibration verification
//! (and a camera bumped after calibration, which the verification does not see), 20 % of the
//! NatNet datagrams lost, the stream
//! stalled, the proxy link dropped mid-move, a target inside the mock-up. The in-process refusals of the service (stale tracking within two
//! frames, a lost robot link, unreachable targets, an incomplete chain) are tested in
//! `scenarios/tests/live_safety.rs` and the proxy client's no-duplicate trigger rule in
//! `devices/tests/kukavarproxy.rs`; here the same rules are checked over the wire.
//!
//! Relays on 127.0.0.1 (ephemeral ports, read timeouts, stop flags) sit between the
//! emulators and the clients so that a test can lose, stall or cut traffic.

// Test code: its helpers outside #[test] unwrap and print too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used, clippy::print_stderr)]

mod e2e_support;

use e2e_support::*;
use navtwin_core::CalibrationSet;
use navtwin_core::seeded::SeededRng;
use navtwin_core::{Verification, VerificationThresholds};
use navtwin_devices::openigtlink::{Content, IgtlClient, IgtlSlicerLink, status_code};
use navtwin_lab::calibrated_tracker::mockup_fiducials_m;
use navtwin_lab::seeds::trial_seed;
use navtwin_lab::world::SimLab;
use navtwin_model::ik::Kr6Ik;
use navtwin_model::kr6::Kr6;
use navtwin_model::tools::{FlangeTool, NavigationTip};
use navtwin_nav::service::{Hold, NavigationService, STATUS_NOT_READY};
use navtwin_scenarios::Scenario;
use navtwin_scenarios::{Context, Size};
use navtwin_sim::controller::{ControllerConfig, SimRobot, TrajectoryHandle};
use navtwin_sim::world::{World, WorldConfig};
use navtwin_testkit::ports::{port_of, udp_socket};
use rand::{RngExt, SeedableRng};
use std::io::{Read, Write};
use std::net::{Ipv4Addr, Shutdown, TcpListener, TcpStream, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The lab of `config/live-sim.toml` and its start-up calibration, made once.
fn calibrated() -> &'static (SimLab, CalibrationSet, navtwin_nav::LiveConfig) {
    static LAB: OnceLock<(SimLab, CalibrationSet, navtwin_nav::LiveConfig)> = OnceLock::new();
    LAB.get_or_init(|| {
        let dir = std::env::temp_dir();
        let cfg = sim_config(&dir);
        let lab = lab(&cfg);
        let cal = lab.calibrate().unwrap().calibration;
        (lab, cal, cfg)
    })
}

/// The knock grid of the rule in docs/fidelity.md (degrees; 0.02° steps from 0.02°).
const KNOCK_STEP_DEG: f64 = 0.02;

/// The knock of the bumped-camera test, in steps of [`KNOCK_STEP_DEG`] about the middle
/// camera's own vertical axis, by the rule docs/fidelity.md states before the scan: the
/// smallest knock on the grid whose median worst-corner navigation error over lens sets
/// 1–12 exceeds 1 mm. The scan (`navigation.toml` with `[study.verification] broken =
/// true`, CI size, `navtwin run`'s trial 0) gave medians of 0.63 mm intact, 0.73 at 0.02°,
/// 0.88 at 0.04°, 1.06 at 0.06°: so 0.06°; the test below recomputes the first three.
const RULE_KNOCK_STEPS: u32 = 3;

/// A knock of `steps` grid steps, in radians.
fn knock_rad(steps: u32) -> f64 {
    (f64::from(steps) * KNOCK_STEP_DEG).to_radians()
}

/// A shipped scenario file with the middle camera knocked by `knock_rad` after calibrating
/// (`[broken_calibration]` overridden), on lens set `lenses` when given, and, for the
/// navigation, its verification broken so that the knock falls between the robot
/// registration and the navigation.
fn knocked(file: &str, knock_rad: f64, lenses: Option<i64>) -> Scenario {
    let path = workspace().join("scenarios").join(file);
    let mut table: toml::Table = std::fs::read_to_string(&path).unwrap().parse().unwrap();
    let mut knock = toml::Table::new();
    knock.insert(
        "rotation_rad".into(),
        toml::Value::Array(vec![0.0.into(), knock_rad.into(), 0.0.into()]),
    );
    let mut params = toml::Table::new();
    params.insert("broken_calibration".into(), toml::Value::Table(knock));
    if let Some(seed) = lenses {
        let mut set = toml::Table::new();
        set.insert("seed".into(), toml::Value::Integer(seed));
        params.insert("lenses".into(), toml::Value::Table(set));
    }
    table.insert("params".into(), toml::Value::Table(params));
    if let Some(v) = table
        .get_mut("study")
        .and_then(|s| s.get_mut("verification"))
        .and_then(toml::Value::as_table_mut)
    {
        v.insert("broken".into(), toml::Value::Boolean(true));
    }
    navtwin_scenarios::scenario::from_table(table, &path).unwrap()
}

/// The broken-calibration verification (thesis Table 6.8: wanded, pointer calibrated, then
/// camera 1 knocked by `knock_rad`) at CI size, on the e2e seed: (FRE₃₆, TRE₁₈) in mm.
fn bumped_verification(knock_rad: f64) -> (f64, f64) {
    let s = knocked("broken_calibration.toml", knock_rad, None);
    let seed = sim_of(&calibrated().2).seed;
    let ctx = Context {
        scenario: &s,
        seed,
        size: Size::Ci,
    };
    let v = s.file.study.run(&ctx).unwrap();
    let fre_tre = (
        v.get("broken_fre36_mm").unwrap(),
        v.get("broken_tre18_mm").unwrap(),
    );
    eprintln!(
        "bumped camera: FRE36 {:.3} mm, TRE18 {:.3} mm",
        fre_tre.0, fre_tre.1
    );
    fre_tre
}

/// The worst-corner navigation error (mm) of `navigation.toml` at CI size, trial 0 of its
/// seed (as `navtwin run` runs it), on lens set `lenses`, the middle camera knocked by
/// `knock_rad` after the robot registration.
fn bumped_navigation(knock_rad: f64, lenses: i64) -> f64 {
    let s = knocked("navigation.toml", knock_rad, Some(lenses));
    let ctx = Context {
        scenario: &s,
        seed: trial_seed(s.file.seed, 0),
        size: Size::Ci,
    };
    s.file
        .study
        .run(&ctx)
        .unwrap()
        .get("navigation_tip_error_mm")
        .unwrap()
}

/// The rule's statistic: the median over lens sets 1–12 of [`bumped_navigation`].
fn median_navigation_over_lens_sets(knock_rad: f64) -> f64 {
    let mut errors: Vec<f64> = (1..=12).map(|l| bumped_navigation(knock_rad, l)).collect();
    errors.sort_by(f64::total_cmp);
    let median = 0.5 * (errors[5] + errors[6]);
    eprintln!(
        "knock {:.2}°: median navigation error {median:.3} mm over {errors:.2?}",
        knock_rad.to_degrees()
    );
    median
}

/// A Slicer peer on loopback: the service's OpenIGTLink server and a client connected to
/// it, which keeps every STATUS the service sends.
struct SlicerPeer {
    client: IgtlClient,
    statuses: Vec<(u16, String)>,
}

impl SlicerPeer {
    /// The server for the service and its connected peer.
    fn start() -> (IgtlSlicerLink, Self) {
        let server = IgtlSlicerLink::serve("127.0.0.1:0".parse().unwrap()).unwrap();
        let addr = server.local_addr().unwrap();
        let client = IgtlClient::connect(addr, Duration::from_secs(2)).unwrap();
        (
            server,
            Self {
                client,
                statuses: Vec::new(),
            },
        )
    }

    /// Steps until the server streams to the peer (it accepts in the background).
    fn wait_connected(&mut self, s: &mut NavigationService) {
        let end = Instant::now() + Duration::from_secs(10);
        while Instant::now() < end {
            s.step();
            if self.collect() > 0 {
                return;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        panic!("the Slicer peer never received the service's stream");
    }

    /// Keeps the statuses received so far; returns how many messages came.
    fn collect(&mut self) -> usize {
        let messages = self.client.drain();
        let n = messages.len();
        self.statuses
            .extend(messages.into_iter().filter_map(|m| match m.content {
                Content::Status(st) => Some((st.code, st.message)),
                _ => None,
            }));
        n
    }

    /// Collects for a moment more (the last statuses may still be in flight).
    fn settle(&mut self) -> &[(u16, String)] {
        let end = Instant::now() + Duration::from_millis(200);
        while Instant::now() < end {
            self.collect();
            std::thread::sleep(Duration::from_millis(10));
        }
        &self.statuses
    }
}

/// The in-process lab with a calibration whose verification is `verification`, a target
/// over fiducial 0 and a Slicer peer: the refusals of 20 steps and what Slicer heard.
fn navigate_with(verification: Verification) -> (Vec<String>, Vec<(u16, String)>, usize) {
    let (lab, cal, cfg) = calibrated();
    let probe = Probe::clocked(lab);
    let tracker = ClockedTracker {
        tracker: lab.tracker().unwrap(),
        probe: probe.clone(),
    };
    let (server, mut peer) = SlicerPeer::start();
    let calibration = CalibrationSet {
        verification: Some(verification),
        ..*cal
    };
    let mut svc = service(
        cfg,
        Box::new(tracker),
        Box::new(probe.clone()),
        Some(Box::new(server)),
        calibration,
    );
    peer.wait_connected(&mut svc);
    svc.set_target(over_fiducial(0, 10.0));
    let refused: Vec<String> = (0..20).filter_map(|_| svc.step().refused).collect();
    let statuses = peer.settle().to_vec();
    (refused, statuses, probe.commands().len())
}

#[test]
fn a_failed_verification_refuses_every_target_with_its_figures_and_tells_slicer() {
    // Thesis Table 6.8, try 1 (camera knocked): FRE36 2.8454 mm, TRE18 (half A) 2.6212 mm.
    let band = VerificationThresholds::default();
    let failed = Verification::judge(36, 2.8454, 2.6212, band, 0);
    assert!(!failed.passed);
    let (refused, statuses, commands) = navigate_with(failed);
    assert!(!refused.is_empty(), "the target must be refused");
    for why in &refused {
        assert!(
            why.contains("verification failed")
                && why.contains("FRE36 2.845 mm (max 1.000 mm)")
                && why.contains("TRE 2.621 mm (max 1.000 mm)"),
            "{why}"
        );
    }
    assert_eq!(commands, 0, "no motion from an unverified calibration");
    assert!(
        statuses
            .iter()
            .any(|(code, m)| *code == STATUS_NOT_READY && m.contains("FRE36 2.845 mm")),
        "Slicer must hear why: {statuses:?}"
    );
    // The same service with the start-up calibration's own (passed) verification moves.
    let (_, cal, _) = calibrated();
    let passed = cal.verification.expect("the start-up calibration verifies");
    assert!(passed.passed, "{passed:?}");
    let (refused, _, commands) = navigate_with(passed);
    assert!(refused.is_empty(), "{refused:?}");
    assert_eq!(commands, 1);
}

/// A camera bumped after calibration by the knock the rule of docs/fidelity.md chooses
/// (0.06°, [`RULE_KNOCK_STEPS`]; recomputed here): the navigation errs by more than 1 mm
/// (median over lens sets), and the mock-up verification does not see it — FRE₃₆ and TRE₁₈ stay at the intact level, the verdict
/// passes and the service moves the robot. This pins a gap, not a feature: at such knocks
/// the camera's rays still converge within Motive's 5 mm residual and the knocked volume
/// is almost rigid, so a registration on the mock-up absorbs it while K under the K_T_R
/// registered before has moved. Only knocks near the residual limit (~0.17–0.21° here) fail
/// the verification. A check that sees it (e.g. the apparatus sphere at a known robot pose)
/// must turn this test round.
#[test]
fn a_camera_bumped_by_the_rule_knock_misleads_navigation_unseen_by_the_verification() {
    for steps in 1..=RULE_KNOCK_STEPS {
        let median = median_navigation_over_lens_sets(knock_rad(steps));
        if steps < RULE_KNOCK_STEPS {
            assert!(
                median <= 1.0,
                "a smaller knock already matters: {median:.3} mm"
            );
        } else {
            assert!(median > 1.0, "the rule's knock must matter: {median:.3} mm");
        }
    }
    let (fre, tre) = bumped_verification(knock_rad(RULE_KNOCK_STEPS));
    let v = Verification::judge(36, fre, tre, VerificationThresholds::default(), 0);
    assert!(
        v.passed && fre < 0.5 && tre < 0.5,
        "the mock-up verification now sees the rule's knock (FRE36 {fre:.3}, TRE18 {tre:.3} mm): \
         turn this test round into 'fails verification and navigation is refused'"
    );
    let (refused, _, commands) = navigate_with(v);
    assert!(refused.is_empty(), "{refused:?}");
    assert_eq!(commands, 1, "the service moves on the unseen knock");
}

/// A UDP relay on loopback: forwards datagrams to `dest`, dropping a seeded fraction, or
/// all of them while stalled.
struct UdpRelay {
    port: u16,
    stop: Arc<AtomicBool>,
    stalled: Arc<AtomicBool>,
    forwarded: Arc<AtomicU64>,
    dropped: Arc<AtomicU64>,
    last_forward: Arc<Mutex<Option<Instant>>>,
    thread: Option<JoinHandle<()>>,
}

impl UdpRelay {
    fn start(dest: u16, drop_fraction: f64, seed: u64) -> Self {
        let socket = UdpSocket::bind((Ipv4Addr::LOCALHOST, 0)).unwrap();
        socket
            .set_read_timeout(Some(Duration::from_millis(20)))
            .unwrap();
        let port = socket.local_addr().unwrap().port();
        let stop = Arc::new(AtomicBool::new(false));
        let stalled = Arc::new(AtomicBool::new(false));
        let forwarded = Arc::new(AtomicU64::new(0));
        let dropped = Arc::new(AtomicU64::new(0));
        let last_forward = Arc::new(Mutex::new(None));
        let thread = {
            let (stop, stalled, fw, dr, last) = (
                stop.clone(),
                stalled.clone(),
                forwarded.clone(),
                dropped.clone(),
                last_forward.clone(),
            );
            std::thread::spawn(move || {
                let mut rng = SeededRng::seed_from_u64(seed);
                let mut buf = vec![0u8; 65_536];
                while !stop.load(Ordering::Relaxed) {
                    let Ok(n) = socket.recv(&mut buf) else {
                        continue;
                    };
                    if stalled.load(Ordering::Relaxed) || rng.random::<f64>() < drop_fraction {
                        dr.fetch_add(1, Ordering::Relaxed);
                        continue;
                    }
                    if socket
                        .send_to(&buf[..n], (Ipv4Addr::LOCALHOST, dest))
                        .is_ok()
                    {
                        fw.fetch_add(1, Ordering::Relaxed);
                        *last.lock().unwrap() = Some(Instant::now());
                    }
                }
            })
        };
        Self {
            port,
            stop,
            stalled,
            forwarded,
            dropped,
            last_forward,
            thread: Some(thread),
        }
    }
}

impl Drop for UdpRelay {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The wire set-up with a UDP relay in the NatNet data path (no Slicer: targets set).
struct Wire {
    service: NavigationService,
    probe: Probe,
    relay: UdpRelay,
    motive: Option<navtwin_devices::natnet::MotiveEmulator>,
    proxy: Option<navtwin_devices::kukavarproxy::EmulatorHandle>,
}

impl Wire {
    fn new(drop_fraction: f64, natnet_timeout: Duration) -> Self {
        let (lab, cal, cfg) = calibrated();
        let data = udp_socket().unwrap();
        let relay = UdpRelay::start(port_of(&data).unwrap(), drop_fraction, 9);
        let motive = motive(lab, relay.port);
        let probe = Probe::wall(lab);
        let proxy = kvp_emulator(&probe);
        let tracker = natnet(motive.command_address().port(), data, natnet_timeout);
        let robot = kuka(proxy.local_addr().port());
        let service = service(cfg, Box::new(tracker), Box::new(robot), None, *cal);
        Self {
            service,
            probe,
            relay,
            motive: Some(motive),
            proxy: Some(proxy),
        }
    }
}

impl Drop for Wire {
    fn drop(&mut self) {
        if let Some(m) = self.motive.take() {
            m.stop();
        }
        if let Some(p) = self.proxy.take() {
            p.stop();
        }
    }
}

#[test]
fn twenty_percent_of_natnet_datagrams_lost_still_navigates() {
    let (lab, _, cfg) = calibrated();
    let mut w = Wire::new(0.2, Duration::from_millis(500));
    // Two seconds of lossy stream before the target, so that the loss is measured on a few
    // hundred datagrams.
    for _ in 0..160 {
        w.service.step();
    }
    let target = over_fiducial(35, 10.0);
    w.service.set_target(target);
    assert!(
        run_until_settled(&mut w.service, &w.probe, Duration::from_secs(30)),
        "not reached"
    );
    let err = (tip_w(lab, &w.probe, cfg.navigation.tool_length_mm) - lab.target_w(&target)).norm();
    let (fw, dr) = (
        w.relay.forwarded.load(Ordering::Relaxed),
        w.relay.dropped.load(Ordering::Relaxed),
    );
    eprintln!(
        "20 % loss: {dr} of {} datagrams dropped; tip error {err:.3} mm",
        fw + dr
    );
    assert!(
        dr > 0 && (dr as f64) / ((fw + dr) as f64) > 0.1,
        "the relay must really lose datagrams"
    );
    // A lost frame only means one step fewer: the next frame carries a fresh reference pose.
    assert!(err < 1.0, "tip error {err} mm");
    assert_eq!(
        w.probe.commands().len(),
        2,
        "one target, one approach: PTP to the stand-off, LIN in"
    );
}

#[test]
fn a_stalled_stream_stops_the_robot_within_two_tracker_frames() {
    // NatNet's frame timeout set to two frame periods (20 ms at 100 Hz): the tracker reports
    // a stall at the first read that waits that long, and the service stops the motion in
    // that very step.
    let mut w = Wire::new(0.0, Duration::from_millis(20));
    // A far target from home, so that the motion is still running when the stream stalls.
    w.service.set_target(over_fiducial(30, 10.0));
    let end = Instant::now() + Duration::from_secs(20);
    while !(w.probe.commands().len() == 1 && w.probe.moving()) {
        w.service.step();
        assert!(Instant::now() < end, "the motion never started");
    }
    // Let it run a few frames, then stall.
    for _ in 0..5 {
        w.service.step();
    }
    assert!(
        w.probe.moving(),
        "the motion ended before the stall: pick a farther target"
    );
    w.relay.stalled.store(true, Ordering::Relaxed);
    let stalled_at = Instant::now();
    let mut steps = 0;
    let report = loop {
        let r = w.service.step();
        steps += 1;
        if r.hold.is_some() || steps > 10 {
            break r;
        }
    };
    let last_frame = w
        .relay
        .last_forward
        .lock()
        .unwrap()
        .expect("frames went through");
    let stops = w.probe.stops();
    assert!(
        matches!(report.hold, Some(Hold::TrackerLost(_))),
        "{report:?}"
    );
    assert!(
        report.stopped && !stops.is_empty(),
        "the running motion must be stopped"
    );
    // Steps after the stall that still saw a frame (one may have been in flight) before the
    // hold: at most one, so the stop comes within two frames of the last one.
    assert!(steps <= 2, "{steps} steps before the hold");
    let latency = stops[0].duration_since(last_frame);
    eprintln!(
        "stall: stopped {:.1} ms after the last frame ({:.1} ms after the stall), {steps} step(s)",
        latency.as_secs_f64() * 1e3,
        stops[0].duration_since(stalled_at).as_secs_f64() * 1e3
    );
    // Wall-clock guard against a regression to NatNet's 500 ms default, loose for loaded CI.
    assert!(latency < Duration::from_millis(250), "{latency:?}");
    let commands = w.probe.commands().len();
    for _ in 0..5 {
        w.service.step();
    }
    assert_eq!(
        w.probe.commands().len(),
        commands,
        "no command while stalled"
    );
    std::thread::sleep(Duration::from_millis(50));
    assert!(!w.probe.moving(), "the robot still moves after the stop");
}

/// A TCP relay on loopback to the proxy emulator whose connections can be cut.
struct TcpRelay {
    port: u16,
    stop: Arc<AtomicBool>,
    down: Arc<AtomicBool>,
    conns: Arc<Mutex<Vec<TcpStream>>>,
    thread: Option<JoinHandle<()>>,
}

fn pump(mut from: TcpStream, mut to: TcpStream, stop: Arc<AtomicBool>) {
    let _ = from.set_read_timeout(Some(Duration::from_millis(50)));
    let mut buf = [0u8; 4096];
    while !stop.load(Ordering::Relaxed) {
        match from.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => {
                if to.write_all(&buf[..n]).is_err() {
                    break;
                }
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(_) => break,
        }
    }
    let _ = to.shutdown(Shutdown::Both);
}

impl TcpRelay {
    fn start(dest: u16) -> Self {
        let listener = TcpListener::bind((Ipv4Addr::LOCALHOST, 0)).unwrap();
        listener.set_nonblocking(true).unwrap();
        let port = listener.local_addr().unwrap().port();
        let stop = Arc::new(AtomicBool::new(false));
        let down = Arc::new(AtomicBool::new(false));
        let conns = Arc::new(Mutex::new(Vec::new()));
        let thread = {
            let (stop, down, conns) = (stop.clone(), down.clone(), conns.clone());
            std::thread::spawn(move || {
                while !stop.load(Ordering::Relaxed) {
                    let Ok((client, _)) = listener.accept() else {
                        std::thread::sleep(Duration::from_millis(5));
                        continue;
                    };
                    if down.load(Ordering::Relaxed) {
                        let _ = client.shutdown(Shutdown::Both);
                        continue;
                    }
                    let _ = client.set_nonblocking(false);
                    let Ok(server) = TcpStream::connect_timeout(
                        &(Ipv4Addr::LOCALHOST, dest).into(),
                        Duration::from_secs(1),
                    ) else {
                        continue;
                    };
                    let mut c = conns.lock().unwrap();
                    c.push(client.try_clone().unwrap());
                    c.push(server.try_clone().unwrap());
                    let (s1, s2) = (stop.clone(), stop.clone());
                    let (c2, srv2) = (client.try_clone().unwrap(), server.try_clone().unwrap());
                    std::thread::spawn(move || pump(client, server, s1));
                    std::thread::spawn(move || pump(srv2, c2, s2));
                }
            })
        };
        Self {
            port,
            stop,
            down,
            conns,
            thread: Some(thread),
        }
    }

    /// Cuts every open connection and refuses new ones until [`TcpRelay::restore`].
    fn cut(&self) {
        self.down.store(true, Ordering::Relaxed);
        for c in self.conns.lock().unwrap().drain(..) {
            let _ = c.shutdown(Shutdown::Both);
        }
    }

    fn restore(&self) {
        self.down.store(false, Ordering::Relaxed);
    }
}

impl Drop for TcpRelay {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        self.cut();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// What happened around a cut of the proxy link mid-move.
#[derive(Debug)]
struct ProxyCut {
    /// A step reported the robot-link hold.
    held: bool,
    /// A later step left the hold (tracker frame, no hold).
    resumed: bool,
    /// A step reported the robot's acknowledgement of a stop.
    stopped: bool,
    /// Motion commands the robot got in all.
    commands: usize,
    /// Stops the robot got before the link was restored, and after.
    stops_before_restore: usize,
    stops_after_restore: usize,
    /// Distance from the tool's point to the target when the robot stood still (mm).
    short_of_target_mm: f64,
    /// Whether the robot still moved at the end.
    moving_at_end: bool,
    /// The statuses the Slicer peer received.
    statuses: Vec<(u16, String)>,
}

/// The lab's robot at home at 25 % program override (new programs are run at reduced
/// override first, docs/live.md): a PTP from home to the mock-up then takes over a second
/// instead of under half of one, so a move outlasts a 300 ms outage.
fn reduced_override_robot(lab: &SimLab) -> SimRobot {
    let kr6 = Kr6::load().unwrap();
    let ik = Kr6Ik::new(&kr6).unwrap();
    let cfg = ControllerConfig {
        override_fraction: 0.25,
        repeatability_mm: lab.params.robot.repeatability_mm,
        ..ControllerConfig::default()
    };
    let home = lab.cell.home;
    SimRobot::new(
        Arc::new(kr6),
        Arc::new(ik),
        cfg,
        home,
        TrajectoryHandle::at_rest(home),
    )
    .unwrap()
}

/// Starts a far move over the wire (Slicer peer connected), cuts the proxy link for 300 ms
/// (open connections shut, new ones refused), restores it, and steps until the robot stands
/// still again. Made once for the tests that read it.
fn proxy_cut() -> &'static ProxyCut {
    static CUT: OnceLock<ProxyCut> = OnceLock::new();
    CUT.get_or_init(|| {
        let (lab, cal, cfg) = calibrated();
        let data = udp_socket().unwrap();
        let motive = motive(lab, port_of(&data).unwrap());
        let probe = Probe::wall_with(reduced_override_robot(lab));
        let proxy = kvp_emulator(&probe);
        let relay = TcpRelay::start(proxy.local_addr().port());
        let tracker = natnet(
            motive.command_address().port(),
            data,
            Duration::from_millis(500),
        );
        let (server, mut peer) = SlicerPeer::start();
        let mut s = service(
            cfg,
            Box::new(tracker),
            Box::new(kuka(relay.port)),
            Some(Box::new(server)),
            *cal,
        );
        peer.wait_connected(&mut s);
        let target = over_fiducial(30, 10.0);
        s.set_target(target);
        let end = Instant::now() + Duration::from_secs(20);
        while !(probe.commands().len() == 1 && probe.moving()) {
            s.step();
            assert!(Instant::now() < end, "the motion never started");
        }
        relay.cut();
        let (mut held, mut stopped, mut resumed) = (false, false, false);
        let outage_end = Instant::now() + Duration::from_millis(300);
        while Instant::now() < outage_end {
            let r = s.step();
            held |= matches!(r.hold, Some(Hold::RobotLinkLost(_)));
            stopped |= r.stopped;
            peer.collect();
        }
        let restored_at = Instant::now();
        relay.restore();
        for _ in 0..300 {
            let r = s.step();
            stopped |= r.stopped;
            peer.collect();
            if r.hold.is_none() && r.frame_number.is_some() {
                resumed = true;
                if !probe.moving() {
                    break;
                }
            }
        }
        let stops = probe.stops();
        let after = stops.iter().filter(|t| **t >= restored_at).count();
        let short = (tip_w(lab, &probe, cfg.navigation.tool_length_mm) - lab.target_w(&target))
            .norm();
        let cut = ProxyCut {
            held,
            resumed,
            stopped,
            commands: probe.commands().len(),
            stops_before_restore: stops.len() - after,
            stops_after_restore: after,
            short_of_target_mm: short,
            moving_at_end: probe.moving(),
            statuses: peer.settle().to_vec(),
        };
        eprintln!(
            "proxy cut: hold {held}, stop acknowledged {stopped}, stops received {} before / {} after the restore, resumed {resumed}, commands {}, stopped {short:.1} mm short of the target",
            cut.stops_before_restore, cut.stops_after_restore, cut.commands
        );
        motive.stop();
        proxy.stop();
        cut
    })
}

#[test]
fn a_proxy_link_dropped_mid_move_holds_reconnects_and_never_repeats_the_motion() {
    let cut = proxy_cut();
    assert!(cut.held, "the lost link must put navigation on hold");
    assert!(cut.resumed, "the service must reconnect and leave the hold");
    assert_eq!(cut.commands, 1, "the motion must not be sent again");
}

#[test]
fn a_proxy_link_dropped_mid_move_stops_the_motion() {
    let cut = proxy_cut();
    // Nothing passes the cut relay: during the 300 ms cut the controller's own heartbeat
    // watch (200 ms without a new COM_HEARTBEAT) stops the robot once, and the service's stop
    // reaches it once the link is back.
    assert_eq!(cut.stops_before_restore, 1, "{cut:?}");
    assert!(
        cut.stopped && cut.stops_after_restore > 0,
        "the stop must be delivered after the reconnect: {cut:?}"
    );
    assert_eq!(
        cut.commands, 1,
        "one motion command for the target: {cut:?}"
    );
    assert!(!cut.moving_at_end, "the robot still moves: {cut:?}");
    // The move to fiducial 30 takes over a second; stopped ~0.3 s in, the tip is far from
    // the target (at the target it is within the 1 mm of the navigation tests).
    assert!(
        cut.short_of_target_mm > 10.0,
        "the robot finished the move: {cut:?}"
    );
    let said = |code: u16, text: &str| {
        cut.statuses
            .iter()
            .any(|(c, m)| *c == code && m.contains(text))
    };
    assert!(
        said(status_code::DISABLED, "on hold: robot link lost"),
        "Slicer must hear of the hold: {:?}",
        cut.statuses
    );
    assert!(
        said(STATUS_NOT_READY, "will not be resumed; send a new Target"),
        "Slicer must hear that a new Target is needed: {:?}",
        cut.statuses
    );
}

#[test]
fn a_target_inside_the_mock_up_is_a_contact_a_breakaway_and_a_stop() {
    let (lab, cal, cfg) = calibrated();
    // The same lab with the world's contacts watched: the KR6 with the breakable navigation
    // tip (100 mm, breaks off above 30 N) and the manufactured mock-up where the lab has it.
    let world = World::new(
        WorldConfig {
            w_t_r: lab.cell.w_t_r,
            w_t_m: lab.w_t_m(),
            tool: FlangeTool::Navigation(NavigationTip::default()),
        },
        lab.station.mockup.clone(),
        lab.cell.home,
    )
    .unwrap();
    let robot = world
        .robot(
            ControllerConfig {
                repeatability_mm: 0.0,
                ..ControllerConfig::default()
            },
            lab.cell.home,
        )
        .unwrap();
    let probe = Probe::clocked_with(robot);
    let tracker = ClockedTracker {
        tracker: lab.tracker().unwrap(),
        probe: probe.clone(),
    };
    // The tool's point 5 mm deep into the tower of fiducial 14 (a planning slip in Slicer):
    // the envelope refuses it, naming its limit, and nothing moves.
    let inside = over_fiducial(14, -5.0);
    let mut refusing = service(
        cfg,
        Box::new(lab.tracker().unwrap()),
        Box::new(probe.clone()),
        None,
        *cal,
    );
    refusing.set_target(inside);
    let refused: Vec<String> = (0..20).filter_map(|_| refusing.step().refused).collect();
    assert!(
        refused.iter().any(|r| r.contains("envelope.max_depth_mm")),
        "{refused:?}"
    );
    assert!(probe.commands().is_empty());
    // A lab that lets the tip press 6 mm deep (set, not switched off; the stand-off then
    // 6 + 5 mm back at least, so that the way to it keeps its clearance): the breakable
    // tip is what stops the robot then.
    let mut deep = cfg.clone();
    deep.envelope.max_depth_mm = 6.0;
    deep.envelope.standoff_mm = 15.0;
    let mut s = service(
        &deep,
        Box::new(tracker),
        Box::new(probe.clone()),
        None,
        *cal,
    );
    s.set_target(inside);
    let mut said = Vec::new();
    for _ in 0..2_000 {
        said.extend(s.step().statuses);
        // The approach's second leg (LIN in from the stand-off) makes the contact.
        if probe.commands().len() >= 2 && !probe.moving() {
            break;
        }
    }
    let events = probe.events();
    for e in &events {
        eprintln!(
            "contact: {} depth {:.3} mm, {:.1} N, breakaway {}, stopped {}",
            e.what, e.depth_mm, e.force_n, e.breakaway, e.stopped
        );
    }
    assert_eq!(probe.commands().len(), 2, "{said:?}");
    let broke = events
        .iter()
        .find(|e| e.breakaway)
        .expect("a breakaway event");
    assert!(broke.stopped && broke.force_n > NavigationTip::default().breakaway_n);
    assert!(!probe.moving(), "the motion must stop at the breakaway");
    // It stopped short of the commanded point, near the tower top.
    let tip = tip_w(lab, &probe, cfg.navigation.tool_length_mm);
    let top = lab.w_t_m().transform_point(&mockup_fiducials_m()[14]);
    let inside_w = lab.target_w(&inside);
    eprintln!(
        "breakaway: tip {:.3} mm from the tower top, {:.3} mm from the commanded point",
        (tip - top).norm(),
        (tip - inside_w).norm()
    );
    assert!(
        (tip - inside_w).norm() > 1.0,
        "the robot must not reach a point inside the model"
    );
    assert!(world.state().tool_broken);
}
