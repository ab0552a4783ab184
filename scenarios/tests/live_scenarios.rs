//! The live-capable studies (robot registration, pointer calibration, mock-up verification)
//! run on live devices over the wire, on 127.0.0.1 only: the Motive emulator streams a
//! simulated tracker of the same lab (same seed, so the same wand calibration K) over
//! NatNet, the KukaVarProxy emulator serves the simulated KR6 on wall-clock time, and a
//! stand-in operator acts each prompted step in front of the emulated cameras (it puts the
//! simulated hand's scene, or what is mounted on the flange, into the emulator's world).
//! The scenario's device sections alone select the live path; the robot registration
//! runs through `run_scenario` as `navtwin run FILE` does, with a timed operator. Each
//! live figure is
//! compared with the same trial run in process; the two differ only by their noise draws
//! (the emulator's tracker has one random stream for the whole session, the in-process
//! procedure one per step), so the tolerances are statistical, derived in each test.

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use nalgebra::Point3;
use navtwin_devices::kukavarproxy::{EmulatorConfig as KvpConfig, KukaVarProxyEmulator};
use navtwin_devices::natnet::{EmulatorConfig, MotiveEmulator, RigidBodyDescription};
use navtwin_lab::bench::{LiveDevices, Optics};
use navtwin_lab::calibrated_tracker::CalibratedTracker;
use navtwin_lab::operator::Act;
use navtwin_lab::procedures::pointer::define_pointer;
use navtwin_lab::robot_cell::{APPARATUS_SPHERE_RADIUS_MM, RobotCell};
use navtwin_lab::seeds::trial_seed;
use navtwin_lab::stage::{FlangeView, Stage, StandIn};
use navtwin_lab::world::WallClockRobot;
use navtwin_model::tools::Pointer;
use navtwin_scenarios::outcome::Outcome;
use navtwin_scenarios::runner::run_trial_live;
use navtwin_scenarios::{RunOptions, Scenario, Size, run_scenario, run_trial};
use std::net::{Ipv4Addr, SocketAddrV4};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

mod common;
use navtwin_testkit::ports::released_udp_port;

fn scenarios_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

/// The emulated lab of a trial: Motive streaming the trial's lab, optionally the robot.
struct EmulatedLab {
    motive: MotiveEmulator,
    data_port: u16,
    kvp: Option<navtwin_devices::kukavarproxy::EmulatorHandle>,
    world: Stage,
}

impl EmulatedLab {
    fn start(scenario: &Scenario, seed: u64, with_robot: bool) -> Self {
        let params = &scenario.params;
        let lab = CalibratedTracker::new(params, params.calibration, seed).unwrap();
        let world = Stage::new();
        let kvp = with_robot.then(|| {
            // The robot as the in-process study has it: the as-built KR6 of the parameters.
            let cell = RobotCell::lab_as_built(&params.robot.geometric, params.robot.as_built_seed)
                .unwrap();
            let (kr6, w_t_r) = (cell.as_built().clone(), cell.w_t_r);
            let robot = cell
                .controller(params.robot.repeatability_mm, seed)
                .unwrap();
            let trajectory = robot.trajectory();
            // The two clocks start together: the robot's follows the wall clock from here.
            let start = Instant::now();
            let robot = WallClockRobot::new(robot);
            world.set_flange(FlangeView {
                physical: Arc::new(kr6),
                trajectory,
                start,
                w_t_r,
            });
            let cfg = KvpConfig {
                bind: "127.0.0.1".into(),
                port: 0,
                ..KvpConfig::default()
            };
            KukaVarProxyEmulator::bind(cfg, Box::new(robot))
                .and_then(KukaVarProxyEmulator::spawn)
                .unwrap()
        });
        // Motive's user defines the pointer once, as the in-process procedure does.
        let body = define_pointer(Optics::Sim(&lab), &Pointer::default(), seed).unwrap();
        let mut tracker = lab.tracker(world.clone(), seed ^ 0x5eed).unwrap();
        tracker.define_rigid_body(body.clone()).unwrap();
        // Written into the `[tracker]` section the live trial's NatNet client binds (a
        // configuration carries a port, not a socket).
        let data_port = released_udp_port().unwrap();
        let motive = MotiveEmulator::start(
            Box::new(tracker),
            vec![RigidBodyDescription {
                name: body.name.clone(),
                id: body.id,
                parent_id: -1,
                offset: [0.0; 3],
            }],
            EmulatorConfig {
                local_address: Ipv4Addr::LOCALHOST,
                command_port: 0,
                destination: SocketAddrV4::new(Ipv4Addr::LOCALHOST, data_port),
                ..EmulatorConfig::default()
            },
        )
        .unwrap();
        Self {
            motive,
            data_port,
            kvp,
            world,
        }
    }

    /// The device sections pointing at the emulators.
    fn devices_toml(&self) -> String {
        let robot = self.kvp.as_ref().map_or("kind = \"sim\"".to_string(), |k| {
            format!(
                "kind = \"kukavarproxy\"\nhost = \"127.0.0.1\"\nport = {}",
                k.local_addr().port()
            )
        });
        format!(
            "[tracker]\nkind = \"natnet\"\nserver = \"127.0.0.1\"\nlocal_address = \"127.0.0.1\"\n\
             command_port = {}\ndata_port = {}\ntimeout_ms = 2000\n[robot]\n{robot}\n",
            self.motive.command_address().port(),
            self.data_port
        )
    }
}

/// The scenario `study` (a `[study]` table) with the shipped parameter file, sim or live.
fn scenario(dir: &Path, study: &str, devices: &str) -> Scenario {
    let text = format!("name = \"live_test\"\nseed = 1\n{devices}\n{study}");
    let path = dir.join("live_test.toml");
    let table: toml::Table = text.parse().unwrap();
    std::fs::copy(scenarios_dir().join("params.toml"), dir.join("params.toml")).unwrap();
    navtwin_scenarios::scenario::from_table(table, &path).unwrap()
}

/// Runs `study` in process and live against the emulators (the live devices opened from
/// the device sections, the stand-in operator given); returns both outcomes and the live
/// run's wall time.
fn both(study: &str, seed: u64, with_robot: bool) -> (Outcome, Outcome, f64) {
    let dir = tempfile::tempdir().unwrap();
    let sim = scenario(dir.path(), study, "");
    let in_process = run_trial(&sim, seed, Size::Ci).unwrap();
    let lab = EmulatedLab::start(&sim, seed, with_robot);
    let live_scenario = scenario(dir.path(), study, &lab.devices_toml());
    assert!(live_scenario.devices.tracker_is_live());
    let live = LiveDevices::open(&live_scenario.devices, Box::new(StandIn(lab.world.clone())))
        .unwrap()
        .expect("a natnet tracker opens live devices");
    let start = Instant::now();
    let outcome = run_trial_live(&live_scenario, seed, Size::Ci, &live).unwrap();
    let wall = start.elapsed().as_secs_f64();
    drop(live);
    if let Some(k) = lab.kvp {
        k.stop();
    }
    lab.motive.stop();
    (in_process, outcome, wall)
}

fn metric(o: &Outcome, key: &str) -> f64 {
    o.get(key).unwrap_or_else(|| panic!("no metric {key}"))
}

fn table_column(o: &Outcome, table: &str, column: &str) -> Vec<f64> {
    let t = o.tables.iter().find(|t| t.name == table).unwrap();
    let c = t.header.iter().position(|h| h == column).unwrap();
    t.rows.iter().map(|r| r[c].parse().unwrap()).collect()
}

/// A table's column, from a CSV the runner wrote.
fn csv_column(path: &Path, column: &str) -> Vec<f64> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let c = lines
        .next()
        .unwrap()
        .split(',')
        .position(|h| h == column)
        .unwrap();
    lines
        .map(|l| l.split(',').nth(c).unwrap().parse().unwrap())
        .collect()
}

#[test]
fn robot_registration_runs_live_from_the_scenario_file() {
    // 2×2×2 points 60 mm apart: each PTP takes well under a second at the KR6's speeds.
    // The robot's repeatability is switched off in both runs: the in-process cell draws it
    // Gaussian per axis, the emulated controller uniform in a ball, so with it on the two
    // FREs differ by design (0.066 against 0.038 mm at seed 2021); so are the as-built
    // geometric errors (the emulated controller moves the nominal KR6). Without them the
    // runs see the same sphere centres through the same calibration and differ by frame
    // noise only.
    let study = r#"
[params.robot]
repeatability_mm = 0.0
geometric = { joint_offset_rad = 0.0, joint_position_mm = 0.0, joint_tilt_rad = 0.0 }
[study]
kind = "robot_registration"
[study.grid]
counts = [2, 2, 2]
counts_ci = [2, 2, 2]
cuboid_mm = [60.0, 60.0, 60.0]
subvolumes = [1, 1, 1]
subvolumes_ci = [1, 1, 1]
angle_offset_rad = 0.0
"#;
    // This one goes through the runner as `navtwin run FILE` does: the file's device sections
    // opens the NatNet client and the KukaVarProxy adapter, a timed operator (no dwell)
    // takes the prompt, and the apparatus is on the emulated flange from the start.
    let run_seed = 2021;
    let seed = trial_seed(run_seed, 0);
    let dir = tempfile::tempdir().unwrap();
    let sim = scenario(dir.path(), study, "");
    let in_process = run_trial(&sim, seed, Size::Ci).unwrap();
    let lab = EmulatedLab::start(&sim, seed, true);
    lab.world
        .act(&Act::OnFlange {
            spheres_f: vec![Point3::new(0.0, 0.0, sim.params.robot.apparatus_true_mm)],
            radius_mm: APPARATUS_SPHERE_RADIUS_MM,
        })
        .unwrap();
    let live_file = dir.path().join("live_robot.toml");
    let devices = lab.devices_toml() + "[operator]\nkind = \"timed\"\ndwell_s = 0.0\n";
    std::fs::write(
        &live_file,
        format!("name = \"live_robot\"\nseed = {run_seed}\n{devices}\n{study}"),
    )
    .unwrap();
    let out = dir.path().join("out");
    let start = Instant::now();
    let report = run_scenario(
        &live_file,
        &RunOptions {
            out: Some(out.clone()),
            size: Size::Ci,
            ..RunOptions::default()
        },
    )
    .unwrap();
    let wall = start.elapsed().as_secs_f64();
    if let Some(k) = lab.kvp {
        k.stop();
    }
    lab.motive.stop();
    let live_metric = |key: &str| report.trials.value(0, key).unwrap();
    let (fre_sim, fre_live) = (
        metric(&in_process, "robot_fre_mm"),
        live_metric("robot_fre_mm"),
    );
    // Every frame shows the one apparatus sphere once the robot stands still.
    assert!(live_metric("robot_kept_fraction") > 0.99);
    // The same grid in the same order: each measured centre (K) agrees point by point.
    let mut worst: f64 = 0.0;
    for axis in ["x_k_mm", "y_k_mm", "z_k_mm"] {
        let a = table_column(&in_process, "robot_grid", axis);
        let b = csv_column(&out.join("trial0/robot_grid.csv"), axis);
        assert_eq!((a.len(), b.len()), (8, 8));
        worst = a
            .iter()
            .zip(&b)
            .fold(worst, |w, (x, y)| w.max((x - y).abs()));
    }
    // A centre is the mean of 10 frames. The frame noise of one sphere in the cuboid
    // (its centre, the W origin; 400 frames in process) gives the spread of such a mean;
    // two independent means differ by √2 of it. 5σ of that difference bounds each of the
    // 24 coordinates, while a frame taken as the robot still moved (mm between
    // set-points), a wrong rod length or a unit slip would be far beyond it.
    let lab = CalibratedTracker::new(&sim.params, sim.params.calibration, seed).unwrap();
    let noise = lab
        .measure_single_marker(
            Point3::origin(),
            APPARATUS_SPHERE_RADIUS_MM,
            400,
            seed,
            "noise",
        )
        .unwrap();
    let frames = sim.params.sampling.frames_per_point_ci as f64;
    let tolerance = 5.0 * std::f64::consts::SQRT_2 * noise.sd.max() / frames.sqrt();
    eprintln!(
        "robot registration: FRE in process {fre_sim:.4} mm, live {fre_live:.4} mm; \
         worst coordinate difference {worst:.4} mm (frame noise {:.4} mm, tolerance \
         {tolerance:.4} mm); live run {wall:.1} s",
        noise.sd.max()
    );
    assert!(worst < tolerance, "a measured centre differs by {worst} mm");
    // FRE is then the calibration's non-rigid error over the grid plus the frame noise
    // of the means: it cannot differ by more than the centres do.
    assert!(
        (fre_sim - fre_live).abs() < tolerance,
        "FRE {fre_sim} mm in process, {fre_live} mm live"
    );
}

#[test]
fn mockup_verification_runs_live_with_a_stand_in_operator() {
    let study = r#"
[study]
kind = "mockup_verification"
mount = "fixed"
prefix = "fixed"
tries = 1
tries_ci = 1
halves = 3
lean_rad = 0.349066
hold_spread_rad = 0.1745
"#;
    let (sim, live, wall) = both(study, 2021, false);
    let keys = ["fixed_fre36_mm", "fixed_tre18_mm", "fixed_pivot_mean_mm"];
    for k in keys {
        eprintln!(
            "mock-up verification: {k} in process {:.4}, live {:.4}",
            metric(&sim, k),
            metric(&live, k)
        );
    }
    eprintln!("mock-up verification: live run {wall:.1} s");
    // Live, nobody re-holds: the stand-in puts the pointer where the simulated hand would.
    assert_eq!(
        metric(&live, "fixed_reholds"),
        metric(&sim, "fixed_reholds")
    );
    let (a, b) = (
        metric(&sim, "fixed_fre36_mm"),
        metric(&live, "fixed_fre36_mm"),
    );
    // FRE₃₆ comes from the same fiducials touched with the same simulated holds and tip
    // seating, the pointer calibrated by its own pivot in each run; the runs differ by the
    // frame noise (10 frames a point) and the pivot's tip estimate. 36 points (102 degrees
    // of freedom) give FRE a relative spread of 1/√204 ≈ 7 % per run, ≈ 10 % for the
    // difference of two runs (3–13 % seen at seed 2021 across the sim's revisions): 35 %
    // is 3.5σ; a wrong tip, frames from a previous fiducial or a unit slip would be
    // millimetres.
    assert!(
        (a - b).abs() < 0.35 * a.max(b),
        "FRE36 {a} mm in process, {b} mm live"
    );
}

#[test]
fn pointer_calibration_runs_live_with_the_spin_on_a6() {
    // The emulated controller moves the nominal KR6: the in-process one too.
    let study = r#"
[params.robot]
geometric = { joint_offset_rad = 0.0, joint_position_mm = 0.0, joint_tilt_rad = 0.0 }
[study]
kind = "pointer_calibration"
trials = 1
trials_ci = 1
pivot_frames = 150
spin_frames = 150
frames_ci = 150
pivot_period_s = 2.5
spin_period_s = 4.0
"#;
    let (sim, live, wall) = both(study, 2021, true);
    for k in ["spin_rms_hand_mm", "spin_rms_robot_mm", "pivot_rms_mm"] {
        eprintln!(
            "pointer calibration: {k} in process {:.5}, live {:.5}",
            metric(&sim, k),
            metric(&live, k)
        );
    }
    eprintln!("pointer calibration: live run {wall:.1} s");
    // The tip length error needs the pointer's true length: the simulated lab's only.
    assert!(sim.get("pivot_tip_length_error_mm").is_some());
    assert!(live.get("pivot_tip_length_error_mm").is_none());
    // The pivot (a 1.5 s cone) and the spin by hand (1.5 s of turning) are the same hand
    // motions in both runs, 150 frames each, seen through different noise draws: the
    // emulator's tracker has one random stream for the session, so its draws depend on
    // how many frames it made before each step (whether its first frame already saw the
    // pointer, for one). The pivot's mean tip distance varies by a few per cent with them
    // (0.138–0.152 mm in process over 20 seeds, 0.135–0.151 mm live over runs): 35 % is a
    // wide margin. (Measured on the mean distance; `pivot_rms_mm` is SlicerIGT's PivotRMSE
    // since issue 29.1, about 0.65 times it, its seed-to-seed spread not re-measured.) The spin residual is heavier-tailed: at seed 2021 it is 0.0045 in
    // process and 0.0051 or 0.0079 live depending on that draw (0.0047–0.0062 in process
    // over 20 seeds); a factor of 2.5 still tells a recording of the wrong motion, stale
    // frames or the wrong body (off by orders of magnitude) from noise.
    let (a, b) = (metric(&sim, "pivot_rms_mm"), metric(&live, "pivot_rms_mm"));
    assert!(
        (a - b).abs() < 0.35 * a.max(b),
        "pivot {a} mm in process, {b} mm live"
    );
    let (a, b) = (
        metric(&sim, "spin_rms_hand_mm"),
        metric(&live, "spin_rms_hand_mm"),
    );
    assert!(
        b < 2.5 * a && a < 2.5 * b,
        "spin by hand residual {a} in process, {b} live"
    );
    // On A6 the live spin stands at 8 set-points instead of turning steadily: the
    // residual is frame noise about one axis in both, of the same order.
    let (a, b) = (
        metric(&sim, "spin_rms_robot_mm"),
        metric(&live, "spin_rms_robot_mm"),
    );
    assert!(b < 2.0 * a, "A6 spin residual {a} in process, {b} live");
}
