//! Going live (docs/live.md, "Going live in a day"): `navtwin calibrate robot` through the
//! service's guards. `--plan` on `config/live-lab.toml` as shipped lists the thesis' 1728
//! points and passes; a grid box that cuts the cuboid refuses the points outside it, naming
//! the key. On the lab in a box (processes, ports of its own), SIGTERM in the middle of a
//! grid motion stops the robot short of its target and exits non-zero saying so, and no
//! file is written. The checklist itself, walked on the lab in a box with
//! `config/live-lab.toml`'s shape (its FILL-IN values replaced by the emulators' addresses),
//! from the plan to the first corner in T1 at 10 % override.

// Test code: its helpers outside #[test] unwrap and print too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stderr)]

mod lab_support;

use lab_support::{
    LabPorts, LiveSession, Running, arrival, emulated_lab, lines_of, navtwin, over_corner, python,
    succeeds, tool_tip, wait_for, workspace,
};
use nalgebra::Rotation3;
use nalgebra::{Point3, Vector3};
use navtwin_core::{CartesianTarget, MotionCommand, Pose, Robot};
use navtwin_devices::kukavarproxy::{
    ClientConfig, E6Pos, KukaRobot, KukaRobotConfig, KukaVarProxyClient,
};
use std::process::Stdio;
use std::time::{Duration, Instant};

/// `config/live-lab.toml` with `edit` applied, written into `dir`.
fn live_lab(dir: &std::path::Path, edit: impl Fn(String) -> String) -> std::path::PathBuf {
    let text = std::fs::read_to_string(workspace().join("config/live-lab.toml")).unwrap();
    let path = dir.join("live-lab.toml");
    std::fs::write(&path, edit(text)).unwrap();
    path
}

#[test]
fn the_plan_lists_the_shipped_grid_and_refuses_points_outside_its_box_by_name() {
    let d = tempfile::tempdir().unwrap();
    let shipped = workspace().join("config/live-lab.toml");
    let said = succeeds(
        navtwin(&["calibrate", "robot", "--plan", "--config"]).arg(&shipped),
        "the plan",
    );
    assert!(said.contains("1728 points (12 × 12 × 12"), "{said}");
    assert!(said.contains("0 of 1728 points refused"), "{said}");
    assert!(
        said.contains("(S "),
        "each point carries its branch: {said}"
    );

    // The box's upper x at 700 mm: the cuboid reaches 709.6 mm, so its last layer in x
    // (144 points) lies outside.
    let cut = live_lab(d.path(), |t| {
        t.replace(
            "box_max_r_mm = [750.0, 150.0, 500.0]",
            "box_max_r_mm = [700.0, 150.0, 500.0]",
        )
    });
    let out = navtwin(&["calibrate", "robot", "--plan", "--config"])
        .arg(&cut)
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{said}");
    assert!(said.contains("144 of 1728 points refused"), "{said}");
    let refused = said
        .lines()
        .find(|l| l.contains("REFUSED"))
        .unwrap_or_else(|| panic!("no refused point: {said}"));
    assert!(
        refused.contains("x = 709.6 mm in R")
            && refused.contains("procedures.robot_grid.box_min_r_mm / box_max_r_mm"),
        "{refused}"
    );
    let why = String::from_utf8_lossy(&out.stderr);
    assert!(why.contains("before the first motion"), "{why}");
}

#[test]
fn sigterm_during_calibrate_robot_stops_the_robot_short_and_exits_saying_so() {
    let d = tempfile::tempdir().unwrap();
    let ports = LabPorts::free();
    let cfg = d.path().join("lab.toml");
    std::fs::write(&cfg, ports.config(d.path())).unwrap();
    let cfg = cfg.to_str().unwrap().to_owned();
    let _emulator = emulated_lab(ports.emulate(&cfg));

    let mut calibrate = navtwin(&["calibrate", "robot", "--config", &cfg])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let calibrate_err = lines_of(calibrate.stderr.take().unwrap());
    let mut calibrate = Running(calibrate);

    // A second client of the emulated controller watches for a grid motion under way.
    let mut watch = KukaVarProxyClient::new(ClientConfig {
        host: "127.0.0.1".into(),
        port: ports.kvp,
        ..ClientConfig::default()
    });
    let deadline = Instant::now() + Duration::from_secs(60);
    while watch.read_value::<i32>("COM_ACTION").unwrap() == 0 {
        assert!(Instant::now() < deadline, "no grid motion within 60 s");
        std::thread::sleep(Duration::from_millis(5));
    }
    std::thread::sleep(Duration::from_millis(50));
    let sent = std::process::Command::new("kill")
        .args(["-TERM", &calibrate.0.id().to_string()])
        .status()
        .unwrap();
    assert!(sent.success());
    let said = wait_for(
        &calibrate_err,
        "halted by a signal",
        Duration::from_secs(10),
    );
    assert!(said.contains("robot stop acknowledged"), "{said}");
    let deadline = Instant::now() + Duration::from_secs(10);
    let status = loop {
        if let Some(s) = calibrate.0.try_wait().unwrap() {
            break s;
        }
        assert!(Instant::now() < deadline, "calibrate did not exit");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert_eq!(status.code(), Some(1));

    // The program braked it (COM_STATUS 3, Stopped) and it stands short of its target.
    assert_eq!(watch.read_value::<i32>("COM_ACTION").unwrap(), 0);
    assert_eq!(watch.read_value::<i32>("COM_STATUS").unwrap(), 3);
    let xyz = |p: E6Pos| Vector3::new(p.pose.x, p.pose.y, p.pose.z);
    let at = xyz(watch.read_value("$POS_ACT").unwrap());
    let target = xyz(watch.read_value("COM_E6POS").unwrap());
    let short = (target - at).norm();
    eprintln!("stopped {short:.1} mm short of the grid point");
    assert!(short > 1.0, "the robot reached its target ({short:.3} mm)");
    std::thread::sleep(Duration::from_millis(300));
    assert!(
        (xyz(watch.read_value("$POS_ACT").unwrap()) - at).norm() < 0.01,
        "the robot moves on"
    );
    assert!(!d.path().join("environment_calib_trans.csv").exists());
}

/// The value of `DECL GLOBAL INT name = v` in `krl/navtwin_server.dat`.
fn dat_int(name: &str) -> i64 {
    let dat = std::fs::read_to_string(workspace().join("krl/navtwin_server.dat")).unwrap();
    dat.lines()
        .find_map(|l| {
            let rest = l.trim().strip_prefix("DECL GLOBAL INT ")?;
            let (n, v) = rest.split_once('=')?;
            (n.trim() == name).then(|| v.trim().parse().unwrap())
        })
        .unwrap_or_else(|| panic!("{name} not declared in navtwin_server.dat"))
}

#[test]
fn live_lab_toml_assumes_the_tool_base_heartbeat_and_override_the_krl_program_ships() {
    let cfg = navtwin_nav::LiveConfig::load(&workspace().join("config/live-lab.toml")).unwrap();
    let navtwin_lab::device_set::RobotConfig::Kukavarproxy(k) = &cfg.devices.robot else {
        panic!("live-lab.toml: not KukaVarProxy")
    };
    // A mismatch would be refused by the program on every command (COM_STATUS 12).
    assert_eq!(
        i64::from(k.tool_no),
        dat_int("NT_TOOL_NO"),
        "[robot] tool_no"
    );
    assert_eq!(
        i64::from(k.base_no),
        dat_int("NT_BASE_NO"),
        "[robot] base_no"
    );
    // The stop-distance bound is computed with the program's heartbeat timeout.
    assert_eq!(
        cfg.envelope.heartbeat_timeout_ms,
        dat_int("NT_HB_TIMEOUT_MS") as f64,
        "envelope.heartbeat_timeout_ms"
    );
    // navtwin refuses an override the program would still take, never the reverse.
    assert!(cfg.envelope.max_override_percent <= dat_int("NT_OV_PRO_MAX") as f64);
}

/// `config/live-lab.toml` as a lab fills it in, here with the emulated lab's addresses and
/// ports, its files in `dir`, the stand-in operator, and the emulated world's `[sim]`
/// section. The grid is cut to 3 × 3 × 4 points, one in each of the shipped 36 sub-volumes,
/// and 20 frames a point (the shipped 1728 points × 100 frames take an hour); its FILL-IN
/// centre, box and table stay.
fn filled_in(ports: &LabPorts, dir: &std::path::Path) -> String {
    let sim = std::fs::read_to_string(workspace().join("config/lab-in-a-box.toml"))
        .unwrap()
        .split("\n[sim]\n")
        .nth(1)
        .unwrap()
        .replace(
            "\"../scenarios/params.toml\"",
            &format!("{:?}", workspace().join("scenarios/params.toml")),
        );
    let text = std::fs::read_to_string(workspace().join("config/live-lab.toml")).unwrap();
    let text = text
        .replace("\"192.0.2.10\"", "\"127.0.0.1\"")
        .replace("\"192.0.2.20\"", "\"127.0.0.1\"")
        .replace("\"192.0.2.30\"", "\"127.0.0.1\"")
        .replace("\"192.0.2.21\"", "\"127.0.0.1\"")
        .replace("[\"192.0.2.40\"]", "[\"127.0.0.1\"]")
        .replace("multicast = \"239.255.42.99\"", "")
        .replace(
            "command_port = 1510",
            &format!("command_port = {}", ports.command),
        )
        .replace("data_port = 1511", &format!("data_port = {}", ports.data))
        .replace("port = 7000", &format!("port = {}", ports.kvp))
        .replace("port = 18944", &format!("port = {}", ports.slicer))
        .replace("points = [12, 12, 12]", "points = [3, 3, 4]")
        .replace("frames_per_point = 100", "frames_per_point = 20")
        .replace("dwell_s = 0.5", "dwell_s = 0.0");
    assert!(!text.contains("192.0.2."), "an address left unfilled");
    let _ = dir;
    format!(
        "{text}\n[operator]\nkind = \"scripted\"\nstand_in = \"127.0.0.1:{}\"\n\n[sim]\n{sim}",
        ports.operator
    )
}

/// The configuration with its `[robot]` (and `[robot.*]`) sections replaced by the
/// simulated robot: docs/live.md's dry run.
fn with_simulated_robot(config: &str) -> String {
    let mut out = String::new();
    let mut in_robot = false;
    for line in config.lines() {
        if line.starts_with('[') {
            in_robot = line.starts_with("[robot]") || line.starts_with("[robot.");
            if line.starts_with("[robot]") {
                out.push_str("[robot]\nkind = \"sim\"\n");
            }
        }
        if !in_robot {
            out.push_str(line);
            out.push('\n');
        }
    }
    out
}

/// The pendant's override, set through a fresh KukaVarProxy client (the proxy drops a
/// client idle for 30 s).
fn set_override(kvp: u16, percent: i32) {
    let mut pendant = KukaVarProxyClient::new(ClientConfig {
        host: "127.0.0.1".into(),
        port: kvp,
        ..ClientConfig::default()
    });
    pendant.write("$OV_PRO", &percent.to_string()).unwrap();
}

#[test]
fn the_going_live_checklist_on_the_lab_in_a_box_reaches_the_first_corner() {
    let Some(python) = python() else { return };
    let d = tempfile::tempdir().unwrap();
    let ports = LabPorts::free();
    let cfg_path = d.path().join("my-lab.toml");
    std::fs::write(&cfg_path, filled_in(&ports, d.path())).unwrap();
    let cfg = cfg_path.to_str().unwrap().to_owned();
    let truth = d.path().join("truth.jsonl");

    // 1. The configuration reads, and the grid passes its plan with nothing connected.
    let said = succeeds(
        &mut navtwin(&["calibrate", "robot", "--plan", "--config", &cfg]),
        "the plan",
    );
    assert!(said.contains("0 of 36 points refused"), "{said}");

    // 2–3. Motive and the KRC4: the emulated lab (unicast; the controller in T1).
    let mut emulate = ports.emulate(&cfg);
    emulate.args(["--truth", truth.to_str().unwrap()]);
    let _emulator = emulated_lab(emulate);
    // The pendant's override at 30 % for the calibrations, live-lab.toml's ceiling
    // (envelope.max_override_percent); 10 % for the first corner below.
    set_override(ports.kvp, 30);
    // The lab jogs the robot to the grid's centre first (the KR6 starts at its home pose,
    // ~700 mm from the grid: beyond envelope.max_step_mm, so the plan refuses the first leg).
    let mut jog = KukaRobot::new(KukaRobotConfig {
        client: ClientConfig {
            host: "127.0.0.1".into(),
            port: ports.kvp,
            ..ClientConfig::default()
        },
        ..KukaRobotConfig::default()
    });
    let down = Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI);
    jog.command(&MotionCommand::Ptp(CartesianTarget {
        r_t_f: Pose::from_parts(down, Vector3::new(600.0, 0.0, 300.0 + 56.156)),
        status: None,
        turn: None,
    }))
    .unwrap();
    jog.wait_idle(60.0).unwrap();
    drop(jog);

    // 4. The dry run: the real tracker (Motive's stream over the wire) with the simulated
    // robot in process, `[robot] kind = "sim"`. Slicer sees the tracked mock-up marker; a
    // Target is refused naming what is missing (no calibration yet: a dry run has no R_T_K of
    // its own).
    let dry_path = d.path().join("dry.toml");
    std::fs::write(
        &dry_path,
        with_simulated_robot(&filled_in(&ports, d.path())),
    )
    .unwrap();
    {
        let mut dry = LiveSession::start(
            &python,
            &["live", dry_path.to_str().unwrap(), "--duration", "60"],
            ports.slicer,
        );
        // The mock-up marker; the pointer is not in the emulated cameras' view at this
        // step (measured: ReferenceToTracker and Current stream, StylusToTracker does not).
        wait_for(
            &dry.peer_out,
            "transform ReferenceToTracker",
            Duration::from_secs(30),
        );
        dry.target_with_go(&over_corner(0));
        let refused = wait_for(
            &dry.peer_out,
            "calibration chain incomplete",
            Duration::from_secs(10),
        );
        assert!(refused.starts_with("status 13"), "{refused}");
        eprintln!("dry run: {refused}");
    }

    // 5. The calibrations, each a process, each writing its file.
    for (verb, file) in [
        ("pointer", "stylus_calib_trans.csv"),
        ("mockup", "reference_calib_trans.csv"),
        ("robot", "environment_calib_trans.csv"),
    ] {
        let said = succeeds(
            &mut navtwin(&["calibrate", verb, "--config", &cfg]),
            &format!("calibrate {verb}"),
        );
        eprintln!("{}", said.trim());
        assert!(
            d.path().join("calibration").join(file).exists(),
            "no {file}"
        );
    }

    // 6. The Slicer scene.
    let scene = d.path().join("scene");
    let out = navtwin(&[
        "slicer-scene",
        "--out",
        scene.to_str().unwrap(),
        "--config",
        &cfg,
    ])
    .output()
    .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(scene.join("navtwin.mrml").exists());

    // 7. The first corner in T1 at 10 %: a Target, pending until its go, then reached.
    set_override(ports.kvp, 10);
    let mut session =
        LiveSession::start(&python, &["live", &cfg, "--duration", "120"], ports.slicer);
    let target = over_corner(0);
    let from = tool_tip(&truth);
    session.target_with_go(&target);
    let tip = arrival(&truth, from, Duration::from_secs(90));
    let error = (tip - Point3::from(target.translation())).norm();
    eprintln!("first corner: tip {error:.3} mm from the target");
    // The twin's navigation band (docs/live.md: 0.4–0.6 mm measured on the lab in a box).
    assert!(error <= 1.0, "tip {error:.3} mm from the target");
}
