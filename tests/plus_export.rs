//! PLUS sequence files end to end (docs/recording.md "PLUS sequence files"): a recorded
//! `navtwin live` session exported with `navtwin export --plus` as `.igs.mha` and as
//! `.igs.nrrd` and parsed by independent readers (`tests/peers/plus_sequence_read.py` and
//! `plus_nrrd_read.py`, standard-library Python) to the very transforms the replay decodes,
//! to 1e-9, the `.igs.nrrd` imported back by `navtwin import`; the PLUS-written file of devices/tests/data/plus
//! imported with `navtwin import` and pivoted (refused: its stylus was not pivoted); a
//! pivot written as a sequence file, imported and calibrated to its tip.

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

use nalgebra::{Rotation3, Vector3};
use navtwin_core::{Pose, RigidBodyState, TrackerFrame};
use navtwin_devices::plus_sequence::{recording_tracker_frames, write_sequence_file};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

fn navtwin(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_navtwin"))
        .current_dir(workspace())
        .args(args)
        .output()
        .unwrap()
}

fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The interpreter of the interop peers: `NAVTWIN_PYTHON`, else the workspace venv, else
/// `python3` (the readers need the standard library only).
fn python() -> PathBuf {
    std::env::var_os("NAVTWIN_PYTHON")
        .map(PathBuf::from)
        .or_else(|| Some(workspace().join(".venv/bin/python")).filter(|p| p.exists()))
        .unwrap_or_else(|| "python3".into())
}

/// `config/live-sim.toml` with its files in `d`, an ephemeral Slicer port and fewer frames
/// per point (the start-up calibration is not what is tested).
fn live_sim_config(d: &Path) -> PathBuf {
    let text = std::fs::read_to_string(workspace().join("config/live-sim.toml"))
        .unwrap()
        .replace("port = 18944", "port = 0")
        .replace("\"../target/live-sim/", &format!("\"{}/", d.display()))
        .replace(
            "\"../scenarios/params.toml\"",
            &format!("{:?}", workspace().join("scenarios/params.toml")),
        )
        .replace("frames_per_point = 20", "frames_per_point = 8")
        .replace("fiducials = 36", "fiducials = 12");
    let path = d.join("live.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn a_recording_exported_reads_back_in_python_to_the_replayed_transforms() {
    let d = tempfile::tempdir().unwrap();
    let cfg = live_sim_config(d.path());
    let rec = d.path().join("session.navtwrec");
    let (cfg_s, rec_s) = (cfg.to_str().unwrap(), rec.to_str().unwrap());
    ok(&navtwin(&[
        "live",
        cfg_s,
        "--duration",
        "2",
        "--record",
        rec_s,
    ]));
    let mha = d.path().join("session.igs.mha");
    let said = ok(&navtwin(&[
        "export",
        rec_s,
        "--plus",
        mha.to_str().unwrap(),
    ]));
    assert!(
        said.contains("Reference") && said.contains("Stylus"),
        "{said}"
    );

    let expected = recording_tracker_frames(&rec).unwrap();
    assert!(expected.len() > 50, "{} frames", expected.len());
    let parsed = read_in_python("plus_sequence_read.py", &mha);
    assert_eq!(parsed["header"]["ObjectType"], "Image");
    assert_eq!(parsed["header"]["Kinds"], "domain domain list");
    same_transforms(&parsed, &expected);

    // The same as NRRD, PLUS's other sequence format: the tracking-only header PlusLib
    // writes, read by a reader of the NRRD format, and by navtwin import.
    let nrrd = d.path().join("session.igs.nrrd");
    ok(&navtwin(&[
        "export",
        rec_s,
        "--plus",
        nrrd.to_str().unwrap(),
    ]));
    let head = std::fs::read_to_string(&nrrd).unwrap();
    assert!(head.starts_with("NRRD0004\n"), "{}", &head[..40]);
    let parsed = read_in_python("plus_nrrd_read.py", &nrrd);
    assert_eq!(parsed["header"]["kinds"], "domain domain list");
    assert_eq!(parsed["header"]["sizes"], format!("1 1 {}", expected.len()));
    same_transforms(&parsed, &expected);
    let said = ok(&navtwin(&[
        "import",
        nrrd.to_str().unwrap(),
        "--body",
        "Stylus",
        "--out",
        d.path().join("stylus.csv").to_str().unwrap(),
    ]));
    assert!(
        said.contains(&format!("{} frames", expected.len())),
        "{said}"
    );
}

/// What a Python reader in tests/peers makes of a sequence file (its JSON).
fn read_in_python(reader: &str, file: &Path) -> serde_json::Value {
    let out = Command::new(python())
        .arg(workspace().join("tests/peers").join(reader))
        .arg(file)
        .output()
        .unwrap();
    serde_json::from_str(&ok(&out)).unwrap()
}

/// The parsed frames hold every body of `expected` under `<Body>ToTracker`, its status and
/// its matrix to 1e-9 (the writer's shortest round-trip decimals, read as f64).
fn same_transforms(parsed: &serde_json::Value, expected: &[TrackerFrame]) {
    let frames = parsed["frames"].as_array().unwrap();
    assert_eq!(frames.len(), expected.len());
    let mut compared = 0;
    for (f, e) in frames.iter().zip(expected) {
        assert_eq!(f["timestamp"].as_f64().unwrap(), e.timestamp_s);
        for b in &e.rigid_bodies {
            let t = &f["transforms"][format!("{}ToTracker", b.name)];
            let status = if b.tracking_valid { "OK" } else { "INVALID" };
            assert_eq!(t["status"], status, "frame {}", f["index"]);
            let m = b.pose.to_matrix4();
            let got: Vec<f64> = t["matrix"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect();
            for r in 0..4 {
                for c in 0..4 {
                    assert!((got[4 * r + c] - m[(r, c)]).abs() <= 1e-9, "{}", b.name);
                }
            }
            compared += 1;
        }
    }
    assert!(
        compared >= 2 * expected.len(),
        "{compared} transforms compared"
    );
}

#[test]
fn the_plus_written_file_imports_and_its_unpivoted_stylus_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let poses = d.path().join("stylus.csv");
    let seq = workspace().join("devices/tests/data/plus/ReferenceToRASCalibration.igs.mha");
    let said = ok(&navtwin(&[
        "import",
        seq.to_str().unwrap(),
        "--body",
        "Stylus",
        "--relative-to",
        "Reference",
        "--out",
        poses.to_str().unwrap(),
    ]));
    assert!(
        said.contains("93 frames; Reference tracked in 93, Stylus tracked in 93"),
        "{said}"
    );
    assert!(said.contains("93 poses of Stylus"), "{said}");
    // The stylus touched points; it was not pivoted: the gate refuses the fit.
    let out = navtwin(&["pivot", poses.to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("navtwin:"),
        "{out:?}"
    );
    let out = navtwin(&[
        "import",
        seq.to_str().unwrap(),
        "--body",
        "Probe",
        "--out",
        poses.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
}

#[test]
fn a_pivot_in_a_sequence_file_calibrates_to_its_tip() {
    let d = tempfile::tempdir().unwrap();
    let tip = Vector3::new(-1.5, 3.0, -160.0);
    let pivot = Vector3::new(20.0, -40.0, -900.0);
    let frames: Vec<TrackerFrame> = (0..200)
        .map(|i| {
            let a = i as f64 * 0.05;
            let r = Rotation3::from_euler_angles(0.5 * a.sin(), 0.5 * a.cos(), 0.3 * a);
            let k_t_i = Pose::from_parts(r, pivot - r * tip);
            TrackerFrame {
                frame_number: i,
                timestamp_s: i as f64 * 0.01,
                latency_ms: 0.0,
                rigid_bodies: vec![RigidBodyState {
                    id: 1,
                    name: "Stylus".into(),
                    pose: k_t_i,
                    markers: vec![],
                    mean_error_mm: 0.0,
                    tracking_valid: i % 10 != 3,
                }],
                unlabelled: vec![],
            }
        })
        .collect();
    let seq = d.path().join("pivot.igs.mha");
    write_sequence_file(&seq, &frames).unwrap();
    let poses = d.path().join("poses.csv");
    let said = ok(&navtwin(&[
        "import",
        seq.to_str().unwrap(),
        "--body",
        "Stylus",
        "--out",
        poses.to_str().unwrap(),
    ]));
    assert!(said.contains("180 poses of Stylus"), "{said}");
    let out = ok(&navtwin(&["pivot", poses.to_str().unwrap(), "--json"]));
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let got: Vec<f64> = v["tip_in_marker"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    for k in 0..3 {
        assert!((got[k] - tip[k]).abs() < 1e-6, "{got:?}");
    }
}
