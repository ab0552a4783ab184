//! A phantom of one's own, given as a markups file Slicer saved — a `.mrk.json`
//! (tests/data/slicer/001_T1_CB.mrk.json, 7 landmarks, Slicer 5.1) and a legacy `.fcsv`
//! (devices/tests/data/slicer/TrXFiducials.fcsv, 26 landmarks, Slicer 4.5) — registered by
//! `navtwin calibrate mockup --phantom` on the lab in a box (`navtwin emulate lab`, the
//! stand-in operator touching the phantom's fiducials over the wire), and its measured and
//! registered fiducials written as `.mrk.json` read back by an independent reader
//! (`tests/peers/markups_read.py`, standard-library Python). `navtwin register` writes the
//! same pair from two point files.

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

use nalgebra::Point3;
use navtwin_devices::markups::Markups;
use navtwin_testkit::ports::{released_tcp_port, released_udp_port};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

fn navtwin(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_navtwin"));
    c.current_dir(workspace()).args(args);
    c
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
/// `python3` (the reader needs the standard library only).
fn python() -> PathBuf {
    std::env::var_os("NAVTWIN_PYTHON")
        .map(PathBuf::from)
        .or_else(|| Some(workspace().join(".venv/bin/python")).filter(|p| p.exists()))
        .unwrap_or_else(|| "python3".into())
}

/// What the Python reader makes of markups files: per file its labels and RAS points.
fn read_in_python(files: &[&Path]) -> Vec<(Vec<String>, Vec<Point3<f64>>)> {
    let out = Command::new(python())
        .arg(workspace().join("tests/peers/markups_read.py"))
        .args(files)
        .output()
        .unwrap();
    ok(&out)
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            let labels = v["labels"]
                .as_array()
                .unwrap()
                .iter()
                .map(|s| s.as_str().unwrap().to_owned())
                .collect();
            let ras = v["ras"]
                .as_array()
                .unwrap()
                .iter()
                .map(|p| {
                    let c: Vec<f64> = p
                        .as_array()
                        .unwrap()
                        .iter()
                        .map(|x| x.as_f64().unwrap())
                        .collect();
                    Point3::new(c[0], c[1], c[2])
                })
                .collect();
            (labels, ras)
        })
        .collect()
}

fn phantom_file() -> PathBuf {
    workspace().join("devices/tests/data/slicer/TrXFiducials.fcsv")
}

/// The `.mrk.json` a Slicer session saved (tests/data/slicer/README.md).
fn slicer_mrk_json() -> PathBuf {
    workspace().join("tests/data/slicer/001_T1_CB.mrk.json")
}

/// The rigid part of two point sets' agreement: every pairwise distance the same.
fn same_shape(a: &[Point3<f64>], b: &[Point3<f64>], tol: f64) {
    assert_eq!(a.len(), b.len());
    for i in 0..a.len() {
        for j in i + 1..a.len() {
            let (da, db) = ((a[i] - a[j]).norm(), (b[i] - b[j]).norm());
            assert!((da - db).abs() < tol, "{i}-{j}: {da} vs {db}");
        }
    }
}

fn rms(a: &[Point3<f64>], b: &[Point3<f64>]) -> f64 {
    (a.iter()
        .zip(b)
        .map(|(p, q)| (p - q).norm_squared())
        .sum::<f64>()
        / a.len() as f64)
        .sqrt()
}

/// A child process killed when dropped.
struct Running(Child);

impl Drop for Running {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn calibrate_mockup_registers_slicer_phantoms_on_the_lab_in_a_box() {
    let d = tempfile::tempdir().unwrap();
    // config/lab-in-a-box.toml with its files in d and ports of its own, the emulated lab
    // serving on them (released for the two processes' configuration and arguments).
    let (udp, tcp) = (
        || released_udp_port().unwrap(),
        || released_tcp_port().unwrap(),
    );
    let (command, data) = (udp(), udp());
    let (kvp, operator, slicer) = (tcp(), tcp(), tcp());
    let text = std::fs::read_to_string(workspace().join("config/lab-in-a-box.toml"))
        .unwrap()
        .replace(
            "\"../target/lab-in-a-box/",
            &format!("\"{}/", d.path().display()),
        )
        .replace(
            "\"../scenarios/params.toml\"",
            &format!("{:?}", workspace().join("scenarios/params.toml")),
        )
        .replace("command_port = 1510", &format!("command_port = {command}"))
        .replace("data_port = 1511", &format!("data_port = {data}"))
        .replace("port = 7000", &format!("port = {kvp}"))
        .replace("127.0.0.1:7001", &format!("127.0.0.1:{operator}"))
        .replace("port = 18944", &format!("port = {slicer}"))
        .replace("frames_per_point = 20", "frames_per_point = 8")
        // The verification band widened: the phantom is what is tested, not the tracker's
        // calibration (measured here: FRE 0.68 mm, TRE 0.97 mm against the default 1 mm).
        .replace(
            "verification_tre_max_mm = 1.0",
            "verification_tre_max_mm = 2.0",
        )
        .replace(
            "verification_fre_max_mm = 1.0",
            "verification_fre_max_mm = 2.0",
        );
    let cfg = d.path().join("lab.toml");
    std::fs::write(&cfg, text).unwrap();
    let cfg = cfg.to_str().unwrap();

    let mut emulator = navtwin(&[
        "emulate",
        "lab",
        cfg,
        "--command-port",
        &command.to_string(),
        "--unicast",
        &format!("127.0.0.1:{data}"),
        "--kvp-port",
        &kvp.to_string(),
        "--operator",
        &format!("127.0.0.1:{operator}"),
    ])
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    let (tx, rx) = mpsc::channel();
    let err = emulator.stderr.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(err).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let _emulator = Running(emulator);
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let line = rx
            .recv_timeout(deadline.saturating_duration_since(Instant::now()))
            .expect("the emulated lab did not come up");
        if line.contains("stand-in operator on") {
            break;
        }
    }

    ok(&navtwin(&["calibrate", "pointer", "--config", cfg])
        .output()
        .unwrap());
    // The Slicer-saved `.mrk.json`, then the Slicer-saved `.fcsv`, on the same lab. The
    // FRE bounds: the skull's 7 landmarks sit within the mock-up's mount, so the thesis'
    // acceptance band (1 mm) holds (measured on this lab, seven runs over seeds 1–6: FRE
    // 0.27–0.55 mm, TRE 0.37–0.89 mm); the spine's 26 reach far beyond it (four runs: FRE
    // 0.65–0.68 mm, TRE 0.92–0.97 mm). The TRE is held to the widened band above either way.
    for (phantom, fiducials, fre_max) in [(slicer_mrk_json(), 7, 1.0), (phantom_file(), 26, 1.5)] {
        let name = phantom.file_stem().unwrap().to_str().unwrap().to_owned();
        let out_dir = d.path().join(&name);
        std::fs::create_dir(&out_dir).unwrap();
        let said = ok(&navtwin(&[
            "calibrate",
            "mockup",
            "--config",
            cfg,
            "--phantom",
            phantom.to_str().unwrap(),
            "--markups-out",
            out_dir.to_str().unwrap(),
        ])
        .output()
        .unwrap());
        eprintln!("{name}: {}", said.trim());
        assert!(d.path().join("reference_calib_trans.csv").exists());
        assert!(d.path().join("verification.toml").exists());
        let figure = |what: &str| -> f64 {
            said.split(&format!("{what} "))
                .nth(1)
                .and_then(|s| s.split([' ', ',']).next())
                .and_then(|s| s.parse().ok())
                .unwrap_or_else(|| panic!("no {what} in {said}"))
        };
        let (fre, tre) = (figure("mock-up FRE"), figure("verification TRE"));

        let (measured, registered) = (
            out_dir.join("measured.mrk.json"),
            out_dir.join("registered.mrk.json"),
        );
        let read = read_in_python(&[&measured, &registered]);
        let [(m_labels, m), (r_labels, r)] = read.as_slice() else {
            panic!("{read:?}")
        };
        assert_eq!(m.len(), fiducials);
        assert_eq!(m_labels[0], "measured-1");
        assert_eq!(r_labels[fiducials - 1], format!("registered-{fiducials}"));
        // The registered design is the phantom moved rigidly; the touches sit on it within
        // the FRE the verb printed (rounded to 3 decimals).
        same_shape(r, &Markups::read(&phantom).unwrap().positions(), 1e-6);
        assert!((rms(m, r) - fre).abs() < 6e-4, "{} vs {fre}", rms(m, r));
        assert!(fre < fre_max, "{name}: FRE {fre} mm");
        assert!(tre < 2.0, "{name}: TRE {tre} mm");
    }
}

#[test]
fn register_reads_markups_and_writes_the_pair_python_reads_back() {
    let d = tempfile::tempdir().unwrap();
    let design = Markups::read(&phantom_file()).unwrap().positions();
    // The design moved: a quarter turn about z and a shift, written as CSV.
    let moved: String = design
        .iter()
        .map(|p| format!("{},{},{}\n", -p.y + 10.0, p.x - 20.0, p.z + 30.0))
        .collect();
    let fixed = d.path().join("fixed.csv");
    std::fs::write(&fixed, moved).unwrap();
    let said = ok(&navtwin(&[
        "register",
        "--fixed",
        fixed.to_str().unwrap(),
        "--moving",
        phantom_file().to_str().unwrap(),
        "--markups-out",
        d.path().to_str().unwrap(),
        "--json",
    ])
    .output()
    .unwrap());
    let v: serde_json::Value = serde_json::from_str(&said).unwrap();
    assert!(v["fre_rms"].as_f64().unwrap() < 1e-9);
    let read = read_in_python(&[
        &d.path().join("measured.mrk.json"),
        &d.path().join("registered.mrk.json"),
    ]);
    let (m, r) = (&read[0].1, &read[1].1);
    assert!(rms(m, r) < 1e-9);
    assert!((m[0] - Point3::new(27.1338 + 10.0, -38.4044 - 20.0, -39.4813 + 30.0)).norm() < 1e-9);
}

/// Slicer's own example `.mrk.json` (tests/data/slicer/README.md: the developer guide's
/// three-point file, LPS): read to the file's numbers with x and y negated into RAS, and
/// registered from synthetic touches by `navtwin register --phantom` (the lab cannot host
/// it: three fiducials, fewer than the verification's 6, on a 103 × 148 mm plane wider than
/// the mock-up's mount).
#[test]
fn slicers_example_mrk_json_reads_in_ras_and_registers_synthetic_touches() {
    let file = workspace().join("tests/data/slicer/myexample.mrk.json");
    let m = Markups::read(&file).unwrap();
    // The numbers as the file writes them (LPS).
    let lps = [
        [-53.388409961685827, -73.33572796934868, 0.0],
        [49.8682950191571, -88.58955938697324, 0.0],
        [-25.22749042145594, 59.255268199233729, 0.0],
    ];
    let labels: Vec<&str> = m.points.iter().map(|p| p.label.as_str()).collect();
    assert_eq!(labels, ["F-1", "F-2", "F-3"]);
    assert_eq!(m.points.len(), lps.len());
    for (p, q) in m.positions().iter().zip(lps) {
        // 1e-9 mm: the reader's only arithmetic is the sign flip (exact).
        assert!((p - Point3::new(-q[0], -q[1], q[2])).norm() < 1e-9, "{p}");
    }
    // Touches: the phantom's points moved rigidly (35° about an oblique axis, then
    // (120, -40, 250) mm), no noise — the fit must give that motion back to rounding.
    let axis = nalgebra::Unit::new_normalize(nalgebra::Vector3::new(1.0, 2.0, 3.0));
    let rotation = nalgebra::Rotation3::from_axis_angle(&axis, 35f64.to_radians());
    let shift = nalgebra::Vector3::new(120.0, -40.0, 250.0);
    let touches: Vec<Point3<f64>> = m.positions().iter().map(|p| rotation * p + shift).collect();
    let d = tempfile::tempdir().unwrap();
    let fixed = d.path().join("touches.mrk.json");
    Markups::from_positions("touches", &touches)
        .write_mrk_json(&fixed)
        .unwrap();
    let out = navtwin(&[
        "register",
        "--fixed",
        fixed.to_str().unwrap(),
        "--phantom",
        file.to_str().unwrap(),
        "--json",
    ])
    .output()
    .unwrap();
    let fit: serde_json::Value = serde_json::from_str(&ok(&out)).unwrap();
    // 1e-9: noise-free points of 100 mm scale, f64 SVD.
    for r in 0..3 {
        for c in 0..3 {
            let got = fit["rotation"][r][c].as_f64().unwrap();
            assert!((got - rotation[(r, c)]).abs() < 1e-9, "R[{r}][{c}] {got}");
        }
        let got = fit["translation"][r].as_f64().unwrap();
        assert!((got - shift[r]).abs() < 1e-9, "t[{r}] {got}");
    }
    assert!(fit["fre_rms"].as_f64().unwrap() < 1e-9, "{fit}");
}

/// The `.mrk.json` a Slicer session saved (tests/data/slicer/README.md: Q3DC's cranial-base
/// landmarks, LPS, Slicer 5.1's schema URL) reads the same in navtwin and in the independent
/// Python reader: seven labelled points, x and y negated into RAS.
#[test]
fn a_slicer_saved_mrk_json_reads_the_same_in_navtwin_and_python() {
    let file = slicer_mrk_json();
    let m = Markups::read(&file).unwrap();
    let read = read_in_python(&[&file]);
    let [(labels, ras)] = read.as_slice() else {
        panic!("{read:?}")
    };
    let ours: Vec<&str> = m.points.iter().map(|p| p.label.as_str()).collect();
    assert_eq!(ours, ["Ba", "S", "N", "RPo", "LPo", "RFZyg", "LFZyg"]);
    assert_eq!(labels, &ours);
    // 1e-12 mm: both readers only negate what they parse, but serde_json's default float
    // parser is not correctly rounded (its `float_roundtrip` feature is off): measured, 5 of
    // the 21 numbers land 1 ulp (≤ 1.5e-14 mm) from Python's nearest f64.
    assert_eq!(m.positions().len(), ras.len());
    for (p, q) in m.positions().iter().zip(ras) {
        assert!((p - q).norm() < 1e-12, "{p} vs {q}");
    }
    // The first point: the file's LPS (-2.7511976152836459, 11.548120707313825,
    // 2.631440281340156) with x and y negated (the literals are those numbers' nearest f64s).
    let ba = Point3::new(2.7511976152836457, -11.548120707313824, 2.631440281340156);
    assert!((m.positions()[0] - ba).norm() < 1e-12);
}
