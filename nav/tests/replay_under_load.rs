//! Replay reproduces every decision under CPU load (issue 27): a session over loopback (the
//! simulated tracker and KR6 behind their emulators, a scripted Slicer peer sending a
//! Target) is recorded with a wall-clock rule tight enough to hold (`fresh_wall_ms`: a pose
//! used too late), and its replay, run while busy loops load every core, must decide every
//! step as the session did — holds, commands, refusals and statuses — because the service
//! takes its time from the recorded clock readings.

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

use nalgebra::{Rotation3, Vector3};
use navtwin_core::Pose;
use navtwin_devices::openigtlink::{Content, IgtlClient, Message, Transform};
use navtwin_devices::record::{Channel, ClockReading, RecordReader};
use navtwin_devices::replay::Feed;
use navtwin_lab::live::sections::LabSections;
use navtwin_lab::live::session::LabDevices;
use navtwin_lab::world::SimLab;
use navtwin_nav::LiveConfig;
use navtwin_nav::replay::replay;
use navtwin_nav::service::Hold;
use navtwin_nav::session::{Session, load_calibration, save_calibration, settings};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// Busy loops on every core until dropped.
struct Load {
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<u64>>,
}

impl Load {
    fn start() -> Self {
        let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
        let stop = Arc::new(AtomicBool::new(false));
        let threads = (0..cores.max(2))
            .map(|_| {
                let stop = Arc::clone(&stop);
                std::thread::spawn(move || {
                    let mut x = 0u64;
                    while !stop.load(Ordering::Relaxed) {
                        x = std::hint::black_box(
                            x.wrapping_mul(6364136223846793005).wrapping_add(1),
                        );
                    }
                    x
                })
            })
            .collect();
        Self { stop, threads }
    }
}

impl Drop for Load {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

#[test]
fn a_recorded_session_replays_every_decision_while_the_cpus_are_busy() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().display();
    let params = workspace().join("scenarios/params.toml");
    // fresh_wall_ms = 0.5: a pose used more than 0.5 ms after it arrived holds. Over loopback
    // the step's Slicer poll and three KukaVarProxy reads take about that long, so the
    // session holds on some steps and not on others: which ones, only the clock knows.
    let text = format!(
        r#"
[tracker]
kind = "sim"
[robot]
kind = "sim"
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
[safety]
fresh_wall_ms = 0.5
[navigation]
confirm = "none"
[envelope]
max_step_mm = 700.0   # the emulated KR6 starts at its home pose, 571 mm from the first stand-off
[sim]
params = "{params}"
seed = 1
calibration_state = "wand"
pace = true
"#,
        params = params.display()
    );
    let cfg = LiveConfig::parse(&text, dir.path()).unwrap();
    let lab = SimLab::new(&LabSections::of(&cfg).unwrap().sim.unwrap()).unwrap();
    save_calibration(&cfg, &lab.calibrate().unwrap().calibration).unwrap();
    let recording = dir.path().join("session.navtwrec");
    let mut session =
        Session::from_config(&cfg, Some(&recording), Some(&LabDevices::new(&lab))).unwrap();
    let peer = IgtlClient::connect(session.slicer_addr.unwrap(), Duration::from_secs(2)).unwrap();
    let corner = navtwin_lab::calibrated_tracker::mockup_fiducials_m()[35];
    let target = Pose::from_parts(
        Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI),
        corner.coords + Vector3::new(0.0, 0.0, 10.0),
    );
    let message = Message::new("Target", Content::Transform(Transform::from_pose(&target)));
    let mut reports = Vec::new();
    for step in 0..400 {
        reports.push(session.service.step());
        if step == 10 {
            peer.send(&message).unwrap();
        }
    }
    session.flush().unwrap();
    let live_commands = session.service.commands().to_vec();
    drop(session);

    let late = reports
        .iter()
        .filter(|r| matches!(r.hold, Some(Hold::TrackingLate(_))))
        .count();
    let commands = reports.iter().filter(|r| r.command.is_some()).count();
    let readings = RecordReader::open(&recording)
        .unwrap()
        .filter_map(|r| r.ok().filter(|r| r.channel == Channel::Clock))
        .filter_map(|r| ClockReading::decode(&r.bytes))
        .count();
    eprintln!(
        "recorded {} steps: {late} held as late, {commands} commands, {readings} clock readings",
        reports.len()
    );
    assert!(late > 0, "no step depended on the clock");
    assert!(late < reports.len(), "every step held");
    // Two monotonic readings and one Unix reading per step with a frame.
    let framed = reports.iter().filter(|r| r.frame_number.is_some()).count();
    assert!(
        readings >= 2 * framed,
        "{readings} readings for {framed} frames"
    );

    let replayed = {
        let _load = Load::start();
        replay(
            Feed::open(&recording).unwrap(),
            load_calibration(&cfg).unwrap(),
            settings(&cfg),
            100.0,
        )
        .unwrap()
    };
    assert_eq!(replayed.steps.len(), reports.len());
    for (i, (live, again)) in reports.iter().zip(&replayed.steps).enumerate() {
        assert_eq!(live, again, "step {i}");
    }
    assert_eq!(replayed.commands, live_commands);
}
