//! SlicerIGT's names end to end (docs/slicer.md, "Device names"): the lab in a box
//! (`navtwin emulate lab`, the three calibrate verbs, `navtwin live`, each a process, on
//! ports of their own) with `[navigation] names = "slicerigt"`, and a Slicer stand-in on
//! pyigtl (`tests/peers/slicerigt_peer.py`) that speaks those names: the service streams
//! `ReferenceToTracker`, `MockupToRas` and `ToolTipToRas` and none of the thesis' names,
//! moves to a `TargetToMockup` after its go, takes `MockupToReference` as the reference
//! calibration (refused: calibrations from Slicer are off), ignores the thesis' `Target`,
//! and sends every STATUS again as the STRING `NavigationStatus` (`CODE: message`), the
//! text node Slicer shows — a refusal's reason included. The same exchange with the
//! simulated lab of `config/live-sim.toml` in the service's process (its OpenIGTLink server
//! still on the wire) checks the names without the emulated lab's calibrations.

// Test code: its helpers outside #[test] unwrap and print too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stderr)]

mod lab_support;

use lab_support::{
    LabPorts, Running, arrival, emulated_lab, lines_of, navtwin, over_corner, python, send_target,
    served_port, succeeds, tool_tip, wait_for, workspace,
};
use nalgebra::{Point3, Vector3};
use navtwin_core::Pose;
use navtwin_devices::openigtlink::{DeviceNames, NamePreset};
use std::io::Write;
use std::path::Path;
use std::process::{ChildStdin, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// Every line the peer printed within `wait`.
fn drain(rx: &mpsc::Receiver<String>, wait: Duration) -> Vec<String> {
    let end = Instant::now() + wait;
    let mut lines = vec![];
    while let Ok(l) = rx.recv_timeout(end.saturating_duration_since(Instant::now())) {
        lines.push(l);
    }
    lines
}

/// The pyigtl Slicer stand-in speaking SlicerIGT's names (tests/peers/slicerigt_peer.py).
struct Peer {
    _running: Running,
    input: ChildStdin,
    out: mpsc::Receiver<String>,
    names: DeviceNames,
}

impl Peer {
    /// The peer connected to the service's OpenIGTLink server on `port`.
    fn start(python: &Path, port: u16) -> Self {
        let names = NamePreset::Slicerigt.names();
        let mut child = Command::new(python)
            .arg(workspace().join("tests/peers/slicerigt_peer.py"))
            .args(["127.0.0.1", &port.to_string(), &names.target, &names.go])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .unwrap();
        let out = lines_of(child.stdout.take().unwrap());
        let input = child.stdin.take().unwrap();
        wait_for(&out, "connected", Duration::from_secs(30));
        Self {
            _running: Running(child),
            input,
            out,
            names,
        }
    }

    /// Out: the tracked reference, the model and the robot's tool under SlicerIGT's names,
    /// none under the thesis' (the stream runs at the tracker's 100 Hz: two seconds hold
    /// every name many times over).
    fn names_out(&mut self) {
        let streamed: Vec<String> = drain(&self.out, Duration::from_secs(2))
            .into_iter()
            .filter_map(|l| l.strip_prefix("transform ").map(str::to_owned))
            .collect();
        let n = &self.names;
        for name in [&n.reference_to_tracker, &n.reference, &n.current] {
            assert!(streamed.contains(name), "{name} not in {streamed:?}");
        }
        let thesis = NamePreset::Thesis.names();
        for name in [&thesis.reference, &thesis.current] {
            assert!(!streamed.contains(name), "{name} in {streamed:?}");
        }
    }

    /// A `TargetToMockup` is pending: the STATUS says so, and its STRING says the same.
    fn pending(&mut self, target: &Pose) {
        send_target(&mut self.input, target);
        let status = wait_for(
            &self.out,
            "pending: send the STRING Go",
            Duration::from_secs(10),
        );
        assert!(status.starts_with("status 1 "), "{status}");
        let message = status.split_once(": ").unwrap().1.to_owned();
        wait_for(
            &self.out,
            &format!("string {}: 1: {message}", self.names.status_text()),
            Duration::from_secs(5),
        );
    }

    /// A refusal's reason in the STRING too (10 mm inside the corner tower); the reference
    /// calibration under its SlicerIGT name is recognised (and refused: calibrations from
    /// Slicer are off); the thesis' `Target` is no target under this preset.
    fn refusals_and_foreign_names(&mut self) {
        let text = self.names.status_text();
        let mut inside = over_corner(0);
        inside.iso.translation.vector += Vector3::new(0.0, 0.0, -20.0);
        self.pending(&inside);
        writeln!(self.input, "go").unwrap();
        let refused = wait_for(
            &self.out,
            &format!("string {text}: 13:"),
            Duration::from_secs(10),
        );
        assert!(refused.contains("envelope.max_depth_mm"), "{refused}");
        let m = |p: &Pose| {
            let m = p.to_matrix4();
            (0..16)
                .map(|i| format!("{}", m[(i / 4, i % 4)]))
                .collect::<Vec<_>>()
                .join(" ")
        };
        writeln!(
            self.input,
            "send {} {}",
            self.names.ref_calib,
            m(&Pose::identity())
        )
        .unwrap();
        wait_for(
            &self.out,
            &format!("string {text}: 13: {} ignored", self.names.ref_calib),
            Duration::from_secs(10),
        );
        let thesis = NamePreset::Thesis.names();
        writeln!(self.input, "send {} {}", thesis.target, m(&over_corner(5))).unwrap();
        let after: Vec<String> = drain(&self.out, Duration::from_secs(2));
        assert!(
            after.iter().all(|l| !l.contains("pending")),
            "a thesis Target was taken: {after:?}"
        );
    }
}

#[test]
fn the_slicerigt_preset_names_what_goes_out_and_what_is_taken_in() {
    let Some(python) = python() else { return };
    let d = tempfile::tempdir().unwrap();
    let ports = LabPorts::free();
    let truth = d.path().join("truth.jsonl");
    let text = ports.config(d.path());
    let lab = d.path().join("lab.toml");
    std::fs::write(&lab, &text).unwrap();
    let lab = lab.to_str().unwrap();

    let mut emulate = ports.emulate(lab);
    emulate.args(["--truth", truth.to_str().unwrap()]);
    let _emulator = emulated_lab(emulate);
    for verb in ["pointer", "mockup", "robot"] {
        succeeds(
            &mut navtwin(&["calibrate", verb, "--config", lab]),
            &format!("calibrate {verb}"),
        );
    }

    // The session: SlicerIGT's names, and each target waits for its go.
    let live_text = text
        .replace(
            "status_name = \"Navigation\"",
            "status_name = \"Navigation\"\nnames = \"slicerigt\"",
        )
        .replace("confirm = \"none\"", "confirm = \"slicer\"");
    assert!(live_text.contains("names = \"slicerigt\""));
    let live_cfg = d.path().join("live.toml");
    std::fs::write(&live_cfg, live_text).unwrap();
    let mut live = navtwin(&["live", live_cfg.to_str().unwrap(), "--duration", "120"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let live_err = lines_of(live.stderr.take().unwrap());
    let live = Running(live);
    wait_for(&live_err, "OpenIGTLink server on", Duration::from_secs(60));
    let mut peer = Peer::start(&python, ports.slicer);
    peer.names_out();

    // In: a TargetToMockup waits for its go (STATUS and its STRING), then moves; the tip
    // within 1 mm of the target, the twin's navigation band (tests/lab_in_a_box.rs).
    let target = over_corner(0);
    let from = tool_tip(&truth);
    peer.pending(&target);
    writeln!(peer.input, "go").unwrap();
    let tip = arrival(&truth, from, Duration::from_secs(60));
    let error = (tip - Point3::from(target.translation())).norm();
    eprintln!("tip error at corner 0 (mm): {error:.3}");
    assert!(error <= 1.0, "tip {error:.3} mm from the target");
    let before = tool_tip(&truth);
    peer.refusals_and_foreign_names();
    assert!((tool_tip(&truth) - before).norm() < 0.05, "the robot moved");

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
}

#[test]
fn the_slicerigt_preset_on_the_simulated_lab_over_the_wire() {
    let Some(python) = python() else { return };
    let d = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(workspace().join("config/live-sim.toml"))
        .unwrap()
        .replace(
            "\"../target/live-sim/",
            &format!("\"{}/", d.path().display()),
        )
        .replace(
            "\"../scenarios/params.toml\"",
            &format!("{:?}", workspace().join("scenarios/params.toml")),
        )
        // The service binds any free port and says which (none is released before).
        .replace("port = 18944", "port = 0")
        .replace(
            "status_name = \"Navigation\"",
            "status_name = \"Navigation\"\nnames = \"slicerigt\"",
        )
        .replace("confirm = \"none\"", "confirm = \"slicer\"")
        .replace("frames_per_point = 20", "frames_per_point = 8");
    assert!(text.contains("names = \"slicerigt\"") && text.contains("confirm = \"slicer\""));
    let cfg = d.path().join("live.toml");
    std::fs::write(&cfg, text).unwrap();
    let mut live = navtwin(&["live", cfg.to_str().unwrap(), "--duration", "60"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let live_err = lines_of(live.stderr.take().unwrap());
    let _live = Running(live);
    let served = wait_for(&live_err, "OpenIGTLink server on", Duration::from_secs(120));
    let mut peer = Peer::start(&python, served_port(&served));
    peer.names_out();
    peer.pending(&over_corner(0));
    peer.refusals_and_foreign_names();
}
