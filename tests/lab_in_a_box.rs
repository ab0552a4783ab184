//! The README's "The whole lab on one machine", run as written: `navtwin emulate lab`,
//! `navtwin calibrate pointer|mockup|robot` and `navtwin live` on the shipped
//! `config/lab-in-a-box.toml`, each a separate process, and a Slicer stand-in built on
//! pyigtl (an independent OpenIGTLink implementation, `tests/peers/slicer_peer.py`) sending
//! the targets. Only the protocols connect them; the tip errors are measured from the
//! emulator's ground-truth log (the true tool tip in the true mock-up frame M).
//!
//! The ports are the configuration's fixed ones (Motive 1510/1511, KukaVarProxy 7000, the
//! stand-in operator 7001, Slicer 18944): this test binary holds this one test, and cargo
//! runs test binaries one after another.

// Test code: its helpers outside #[test] unwrap and print too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stderr)]

mod lab_support;

use lab_support::{
    LiveSession, Running, arrival, emulated_lab, lines_of, navtwin, over_corner, python,
    send_target, succeeds, tool_tip, wait_for, workspace,
};
use nalgebra::{Point3, Vector3};
use navtwin_testkit::ports::{port_of, udp_socket};
use std::io::Write;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[test]
fn the_readme_lab_in_a_box_navigates_to_the_corners_over_the_wire() {
    let Some(python) = python() else { return };
    let config = "config/lab-in-a-box.toml";
    let files = workspace().join("target/lab-in-a-box");
    let _ = std::fs::remove_dir_all(&files);
    let truth = std::env::temp_dir().join(format!("navtwin-truth-{}.jsonl", std::process::id()));

    // 1. The lab.
    let _emulator = emulated_lab(navtwin(&[
        "emulate",
        "lab",
        config,
        "--truth",
        truth.to_str().unwrap(),
    ]));

    // 2–4. The three calibrations, each a process of its own, each writing its file.
    for (verb, file) in [
        ("pointer", "stylus_calib_trans.csv"),
        ("mockup", "reference_calib_trans.csv"),
        ("robot", "environment_calib_trans.csv"),
    ] {
        let start = Instant::now();
        let said = succeeds(
            &mut navtwin(&["calibrate", verb, "--config", config]),
            &format!("calibrate {verb}"),
        );
        eprintln!("{} ({:.1} s)", said.trim(), start.elapsed().as_secs_f64());
        assert!(
            files.join(file).exists(),
            "calibrate {verb} wrote no {file}"
        );
    }
    assert!(files.join("verification.toml").exists());

    // 5. Live (recorded for Rerun), and a Slicer peer. The lab-in-a-box file keeps the
    // thesis' node (a Target moves at once); this session waits for Slicer's go, as
    // config/live-lab.toml does: the same file with `confirm = "slicer"`, its paths made
    // absolute.
    let text = std::fs::read_to_string(workspace().join(config)).unwrap();
    let confirmed = text
        .replace("confirm = \"none\"", "confirm = \"slicer\"")
        .replace("\"../", &format!("\"{}/", workspace().display()));
    assert!(confirmed.contains("confirm = \"slicer\""));
    let live_config = files.join("live-go.toml");
    std::fs::write(&live_config, confirmed).unwrap();
    let rrd = std::env::temp_dir().join(format!("navtwin-live-{}.rrd", std::process::id()));
    let mut live = navtwin(&[
        "live",
        live_config.to_str().unwrap(),
        "--duration",
        "120",
        "--rrd",
        rrd.to_str().unwrap(),
    ])
    .stdout(Stdio::null())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    let live_err = lines_of(live.stderr.take().unwrap());
    let mut live = Running(live);
    wait_for(&live_err, "OpenIGTLink server on", Duration::from_secs(60));
    let mut peer = Command::new(&python)
        .arg(workspace().join("tests/peers/slicer_peer.py"))
        .args(["127.0.0.1", "18944"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let peer_out = lines_of(peer.stdout.take().unwrap());
    let mut peer_in = peer.stdin.take().unwrap();
    let _peer = Running(peer);
    wait_for(&peer_out, "connected", Duration::from_secs(30));

    // The tool tip at each corner, 10 mm over it: within 1 mm of the target (the twin's
    // navigation band; measured 0.4–0.6 mm, README). Each target waits for its go: half a
    // second after it, the robot has not moved.
    let mut errors = vec![];
    for i in [0, 5, 30, 35] {
        let target = over_corner(i);
        let from = tool_tip(&truth);
        send_target(&mut peer_in, &target);
        wait_for(
            &peer_out,
            "pending: send the STRING Go",
            Duration::from_secs(10),
        );
        std::thread::sleep(Duration::from_millis(500));
        assert!(
            (tool_tip(&truth) - from).norm() < 0.05,
            "moved without a go"
        );
        writeln!(peer_in, "go").unwrap();
        let tip = arrival(&truth, from, Duration::from_secs(60));
        let error = (tip - Point3::from(target.translation())).norm();
        errors.push(error);
        assert!(
            error <= 1.0,
            "corner {i}: tip {error:.3} mm from the target"
        );
    }
    eprintln!("tip errors at the corners (mm): {errors:.3?}");

    // Targets outside the envelope, each with its go: refused with STATUS 13 naming the
    // limit, and the robot does not move — the tool pointing up out of the model (its axis
    // through the model), 10 mm inside the corner tower, 500 mm above the mock-up, 300 mm
    // beside it.
    let mut up = over_corner(0);
    up.iso.rotation = nalgebra::UnitQuaternion::identity();
    let shifted = |d: Vector3<f64>| {
        let mut p = over_corner(0);
        p.iso.translation.vector += d;
        p
    };
    for (target, limit) in [
        (up, "envelope.max_depth_mm"),
        (
            shifted(Vector3::new(0.0, 0.0, -20.0)),
            "envelope.max_depth_mm",
        ),
        (
            shifted(Vector3::new(0.0, 0.0, 500.0)),
            "envelope.box_min_mm / box_max_mm",
        ),
        (
            shifted(Vector3::new(-300.0, 0.0, 0.0)),
            "envelope.box_min_mm / box_max_mm",
        ),
    ] {
        let before = tool_tip(&truth);
        send_target(&mut peer_in, &target);
        wait_for(
            &peer_out,
            "pending: send the STRING Go",
            Duration::from_secs(10),
        );
        writeln!(peer_in, "go").unwrap();
        let status = wait_for(&peer_out, "status 13", Duration::from_secs(10));
        assert!(status.contains(limit), "{limit}: {status}");
        std::thread::sleep(Duration::from_millis(500));
        assert!((tool_tip(&truth) - before).norm() < 0.05, "the robot moved");
    }

    // The session ends on SIGTERM (the robot stopped, the recording closed): it holds the
    // tracked bodies, the targets, the commands, the reached poses and the STATUS events.
    let sent = Command::new("kill")
        .args(["-TERM", &live.0.id().to_string()])
        .status()
        .unwrap();
    assert!(sent.success());
    wait_for(
        &live_err,
        "robot stop acknowledged",
        Duration::from_secs(10),
    );
    let deadline = Instant::now() + Duration::from_secs(10);
    while live.0.try_wait().unwrap().is_none() {
        assert!(Instant::now() < deadline, "navtwin live did not exit");
        std::thread::sleep(Duration::from_millis(50));
    }
    let chunks = navtwin_viz::readback::read_chunks(&rrd).unwrap();
    for entity in [
        "world/tracker/bodies/Reference",
        "world/navigation/target",
        "world/navigation/commanded",
        "world/navigation/reached",
        "events/status",
    ] {
        assert!(
            navtwin_viz::readback::has_data(&chunks, entity),
            "{entity} not in the live recording"
        );
    }
    let _ = std::fs::remove_file(&rrd);

    // SIGKILL during a long move: nothing stops the robot but the program's heartbeat
    // watch. A new session, a target across the mock-up (corner 35 to corner 0) with its
    // go; once the tip is on its way, `navtwin live` is killed. The emulated KR6 runs in T1
    // at 100 % (lab-in-a-box's emulator), so its TCP moves at most 250 mm/s and the move is
    // long enough to be killed mid-way; the envelope lets it through because
    // 250 mm/s × (200 ms heartbeat + 100 ms braking) = 75 mm ≤ max_stop_distance_mm (100,
    // the default). From the truth: the tip stops short of the target, and travels after the
    // kill no farther than that bound.
    let max_stop_distance_mm = 100.0;
    let mut session = LiveSession::start(
        &python,
        &["live", live_config.to_str().unwrap(), "--duration", "120"],
        18944,
    );
    let target = over_corner(0);
    let from = tool_tip(&truth);
    session.target_with_go(&target);
    let deadline = Instant::now() + Duration::from_secs(30);
    while (tool_tip(&truth) - from).norm() < 20.0 {
        assert!(Instant::now() < deadline, "the long move never started");
        std::thread::sleep(Duration::from_millis(5));
    }
    session.live.0.kill().unwrap();
    let killed_unix_s = navtwin_devices::clock::unix_now().as_secs_f64();
    session.live.0.wait().unwrap();
    // Where it stands once it has stood still for 0.5 s.
    let stopped = arrival(&truth, from, Duration::from_secs(30));
    let lines: Vec<navtwin_lab::live::emulate::TruthLine> = std::fs::read_to_string(&truth)
        .unwrap()
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    let tip = |l: &navtwin_lab::live::emulate::TruthLine| Point3::from(l.tool_tip_m);
    let (before, after): (Vec<_>, Vec<_>) = lines.iter().partition(|l| l.unix_s < killed_unix_s);
    let at_kill = tip(before.last().unwrap());
    let travelled: f64 = after
        .iter()
        .scan(at_kill, |last, l| {
            let d = (tip(l) - *last).norm();
            *last = tip(l);
            Some(d)
        })
        .sum();
    // The tip's speed over the 100 ms before the kill.
    let recent: Vec<_> = before
        .iter()
        .rev()
        .take_while(|l| l.unix_s > killed_unix_s - 0.1)
        .collect();
    let speed = match (recent.first(), recent.last()) {
        (Some(a), Some(b)) if a.unix_s > b.unix_s => {
            (tip(a) - tip(b)).norm() / (a.unix_s - b.unix_s)
        }
        _ => f64::NAN,
    };
    let short = (stopped - Point3::from(target.translation())).norm();
    let whole = (Point3::from(target.translation()) - from).norm();
    eprintln!(
        "SIGKILL mid-move: tip at {speed:.0} mm/s, {travelled:.1} mm travelled after the kill, stopped {short:.1} mm short of a target {whole:.1} mm away"
    );
    assert!(short > 1.0, "the robot reached the target after the kill");
    assert!(
        travelled <= max_stop_distance_mm,
        "{travelled:.1} mm after the kill"
    );
}

#[test]
fn the_emulated_lab_records_its_world_for_rerun() {
    let rrd = std::env::temp_dir().join(format!("navtwin-lab-{}.rrd", std::process::id()));
    // Nobody reads the stream: it goes to a socket bound here for the test's length.
    let sink = udp_socket().unwrap();
    let data = format!("127.0.0.1:{}", port_of(&sink).unwrap());
    let out = navtwin(&[
        "emulate",
        "lab",
        "config/lab-in-a-box.toml",
        "--rrd",
        rrd.to_str().unwrap(),
        "--duration",
        "2",
        "--command-port",
        "0",
        "--unicast",
        &data,
        "--kvp-port",
        "0",
        "--operator",
        "127.0.0.1:0",
    ])
    .output()
    .unwrap();
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{said}");
    assert!(
        said.contains("µs per frame"),
        "the cost is reported: {said}"
    );
    let chunks = navtwin_viz::readback::read_chunks(&rrd).unwrap();
    for entity in [
        "world/cameras/cam0",
        "world/mockup",
        "world/robot",
        "world/tracker/bodies/Reference",
        "world/navigation/reached",
    ] {
        assert!(
            navtwin_viz::readback::has_data(&chunks, entity),
            "{entity} not in the recording"
        );
    }
    let _ = std::fs::remove_file(&rrd);
}
