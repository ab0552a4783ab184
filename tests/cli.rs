//! End-to-end tests of the CLI verbs: the built binary on small files in a temp dir.

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use nalgebra::{Isometry3, Point3, Rotation3, UnitQuaternion, Vector3};
use navtwin_core::{Pose, formats};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A fresh directory for one test.
fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("navtwin-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn write(d: &Path, name: &str, text: &str) -> String {
    let p = d.join(name);
    std::fs::write(&p, text).unwrap();
    p.display().to_string()
}

fn navtwin(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_navtwin"))
        .args(args)
        .output()
        .unwrap()
}

fn json_of(out: &Output) -> Value {
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("stdout is one JSON object")
}

/// A failure: exit status 1 and exactly one line on stderr containing `needle`.
fn fails_with(out: &Output, needle: &str) {
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    assert!(err.contains(needle), "{err:?} should contain {needle:?}");
}

fn f64s(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn layout() -> Vec<Point3<f64>> {
    vec![
        Point3::new(0.0, 0.0, 0.0),
        Point3::new(60.0, 0.0, 5.0),
        Point3::new(0.0, 80.0, -3.0),
        Point3::new(30.0, 30.0, 40.0),
        Point3::new(-20.0, 10.0, 15.0),
    ]
}

#[test]
fn register_recovers_a_rigid_motion() {
    let d = dir("register");
    let t = Isometry3::new(
        Vector3::new(10.0, -20.0, 30.0),
        Vector3::new(0.3, -0.2, 1.1),
    );
    let moving = layout();
    let fixed: Vec<_> = moving.iter().map(|p| t * p).collect();
    let f = write(&d, "fixed.csv", &formats::write_points_csv(&fixed));
    let m = write(&d, "moving.txt", &formats::write_points_3xn(&moving));
    let v = json_of(&navtwin(&[
        "register", "--fixed", &f, "--moving", &m, "--json",
    ]));
    let r = t.rotation.to_rotation_matrix();
    for (i, row) in v["rotation"].as_array().unwrap().iter().enumerate() {
        for (j, x) in f64s(row).iter().enumerate() {
            assert!((x - r[(i, j)]).abs() < 1e-9);
        }
    }
    let tr = f64s(&v["translation"]);
    assert!((Vector3::new(tr[0], tr[1], tr[2]) - t.translation.vector).norm() < 1e-9);
    assert!(v["fre_rms"].as_f64().unwrap() < 1e-9);
    assert_eq!(v["residuals"].as_array().unwrap().len(), 5);
    assert!((v["determinant"].as_f64().unwrap() - 1.0).abs() < 1e-12);
    // --out writes the transform as a 4×4 text matrix.
    let out = d.join("fixed_T_moving.txt");
    let o = out.display().to_string();
    assert!(
        navtwin(&["register", "--fixed", &f, "--moving", &m, "--out", &o])
            .status
            .success()
    );
    let written = formats::parse_transform(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert!((written.to_matrix4() - t.to_homogeneous()).amax() < 1e-9);
    // The readable summary works too.
    let out = navtwin(&["register", "--fixed", &f, "--moving", &m]);
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("FRE"));
}

#[test]
fn analytic_register_shows_its_distortion() {
    let d = dir("analytic");
    let moving = layout()[..4].to_vec();
    let noise = [0.3, -0.2, 0.25, -0.3];
    let fixed: Vec<_> = moving
        .iter()
        .zip(noise)
        .map(|(p, e)| p + Vector3::new(e, -e, e))
        .collect();
    let f = write(&d, "fixed.csv", &formats::write_points_csv(&fixed));
    let m = write(&d, "moving.csv", &formats::write_points_csv(&moving));
    let v = json_of(&navtwin(&[
        "register", "--fixed", &f, "--moving", &m, "--method", "analytic", "--json",
    ]));
    assert!(
        v["fre_rms"].as_f64().unwrap() < 1e-9,
        "4 points fit exactly"
    );
    assert!((v["determinant"].as_f64().unwrap() - 1.0).abs() > 1e-4);
    let out = navtwin(&[
        "register", "--fixed", &f, "--moving", &m, "--method", "svd", "--json",
    ]);
    assert!((json_of(&out)["determinant"].as_f64().unwrap() - 1.0).abs() < 1e-12);
}

#[test]
fn register_errors_are_one_line_and_exit_1() {
    let d = dir("register-errors");
    let p = layout();
    let five = write(&d, "five.csv", &formats::write_points_csv(&p));
    let four = write(&d, "four.csv", &formats::write_points_csv(&p[..4]));
    fails_with(
        &navtwin(&["register", "--fixed", &five, "--moving", &four]),
        "point counts differ",
    );
    let bad = write(&d, "bad.csv", "x,y,z\n1,2,3\n4,5\n");
    fails_with(
        &navtwin(&["register", "--fixed", &bad, "--moving", &four]),
        "line 3",
    );
    let missing = d.join("missing.csv").display().to_string();
    fails_with(
        &navtwin(&["register", "--fixed", &missing, "--moving", &four]),
        "cannot read",
    );
    let line = write(&d, "line.csv", "0,0,0\n1,1,1\n2,2,2\n3,3,3\n");
    fails_with(
        &navtwin(&["register", "--fixed", &line, "--moving", &line]),
        "collinear",
    );
    let two = write(&d, "two.csv", "0,0,0\n1,0,0\n");
    fails_with(
        &navtwin(&["register", "--fixed", &two, "--moving", &two]),
        "need at least 3",
    );
    // A usage error is clap's: exit status 2.
    assert_eq!(
        navtwin(&["register", "--fixed", &five]).status.code(),
        Some(2)
    );
}

/// K_T_I poses rocked about a tip at `tip` (in I) resting at `pivot` (in K).
fn pivot_poses(tip: Vector3<f64>, pivot: Vector3<f64>) -> Vec<Pose> {
    (0..30)
        .map(|i| {
            let phi = i as f64 * 0.7;
            let rot = Rotation3::new(
                Vector3::new(phi.cos(), phi.sin(), 0.2) * (0.25 + 0.02 * (i % 5) as f64),
            );
            let t = pivot - rot * tip;
            Pose::from(Isometry3::from_parts(
                t.into(),
                UnitQuaternion::from_rotation_matrix(&rot),
            ))
        })
        .collect()
}

#[test]
fn pivot_from_a_directory_of_matrices_and_from_csv() {
    let d = dir("pivot");
    let tip = Vector3::new(1.0, -2.0, 130.0);
    let pivot = Vector3::new(50.0, 60.0, -900.0);
    let mut poses = pivot_poses(tip, pivot);
    poses[7] = Pose::from_translation(Vector3::new(0.0, 15.0, 0.0)) * poses[7]; // a gross outlier
    let mats = d.join("matrices");
    std::fs::create_dir_all(&mats).unwrap();
    for (i, p) in poses.iter().enumerate() {
        std::fs::write(
            mats.join(format!("pose_{i:03}.txt")),
            formats::write_transform(p),
        )
        .unwrap();
    }
    let v = json_of(&navtwin(&["pivot", mats.to_str().unwrap(), "--json"]));
    let t = f64s(&v["tip_in_marker"]);
    assert!((Vector3::new(t[0], t[1], t[2]) - tip).norm() < 1e-6);
    let p = f64s(&v["pivot_in_tracker"]);
    assert!((Vector3::new(p[0], p[1], p[2]) - pivot).norm() < 1e-6);
    assert_eq!(v["n_poses"], 30);
    assert_eq!(v["n_outliers"], 1);
    assert!(v["rms"].as_f64().unwrap() < 1e-6);
    let csv = write(&d, "poses.csv", &formats::write_poses_csv(&poses));
    let w = json_of(&navtwin(&["pivot", &csv, "--json"]));
    assert!((w["tip_in_marker"][2].as_f64().unwrap() - tip.z).abs() < 1e-6);
    // Too little rocking is refused with the reason.
    let still: Vec<Pose> = (0..10)
        .map(|i| {
            let a = i as f64;
            Pose::from(Isometry3::new(
                Vector3::zeros(),
                Vector3::new(a.cos(), a.sin(), 0.0) * 0.05,
            ))
        })
        .collect();
    let s = write(&d, "still.csv", &formats::write_poses_csv(&still));
    fails_with(&navtwin(&["pivot", &s]), "spread");
}

#[test]
fn spin_finds_the_shaft_axis() {
    let d = dir("spin");
    let axis = Vector3::new(0.1, 0.2, 1.0).normalize();
    let start = Isometry3::new(Vector3::new(1.0, 2.0, 3.0), Vector3::new(0.4, 0.1, -0.3));
    let poses: Vec<Pose> = (0..20)
        .map(|i| {
            let q = UnitQuaternion::from_axis_angle(
                &nalgebra::Unit::new_normalize(axis),
                0.3 * i as f64,
            );
            Pose::from(start * Isometry3::from_parts(Vector3::zeros().into(), q))
        })
        .collect();
    let text: String = poses
        .iter()
        .map(formats::write_transform)
        .collect::<Vec<_>>()
        .join("\n");
    let f = write(&d, "spin.txt", &text);
    let v = json_of(&navtwin(&["spin", &f, "--json"]));
    let a = f64s(&v["axis_in_marker"]);
    assert!(Vector3::new(a[0], a[1], a[2]).dot(&axis).abs() > 1.0 - 1e-9);
    assert!(v["rms"].as_f64().unwrap() < 1e-6);
}

#[test]
fn tre_matches_the_hand_derived_value() {
    let d = dir("tre");
    let f = write(
        &d,
        "fid.csv",
        "x,y,z\n10,10,0\n-10,10,0\n-10,-10,0\n10,-10,0\n",
    );
    let t = write(&d, "targets.csv", "0,0,50\n0,0,0\n");
    let v = json_of(&navtwin(&[
        "tre",
        "--fiducials",
        &f,
        "--targets",
        &t,
        "--fle-rms",
        "1",
        "--json",
    ]));
    assert!((v["fre_rms_expected"].as_f64().unwrap() - 0.5f64.sqrt()).abs() < 1e-12);
    let targets = v["targets"].as_array().unwrap();
    assert_eq!(f64s(&targets[0]["point"]), vec![0.0, 0.0, 50.0]);
    let expect = (0.25f64 * (1.0 + 50.0 / 3.0)).sqrt();
    assert!((targets[0]["tre_rms"].as_f64().unwrap() - expect).abs() < 1e-12);
    assert!((targets[1]["tre_rms"].as_f64().unwrap() - 0.5).abs() < 1e-12);
    fails_with(
        &navtwin(&["tre", "--fiducials", &f, "--targets", &t, "--fle-rms=-1"]),
        "negative",
    );
}

#[test]
fn marker_design_then_check_round_trip() {
    let d = dir("marker");
    let v = json_of(&navtwin(&[
        "marker", "design", "--count", "3", "--seed", "5", "--json",
    ]));
    let markers = v["markers"].as_array().unwrap();
    assert_eq!(markers.len(), 3);
    let files: Vec<String> = markers
        .iter()
        .enumerate()
        .map(|(k, m)| {
            let pts: Vec<Point3<f64>> = m
                .as_array()
                .unwrap()
                .iter()
                .map(|p| {
                    let c = f64s(p);
                    Point3::new(c[0], c[1], c[2])
                })
                .collect();
            write(&d, &format!("m{k}.csv"), &formats::write_points_csv(&pts))
        })
        .collect();
    let mut args = vec!["marker", "check"];
    args.extend(files.iter().map(String::as_str));
    args.push("--json");
    let c = json_of(&navtwin(&args));
    assert!(
        c["markers"]
            .as_array()
            .unwrap()
            .iter()
            .all(|m| m["valid"] == true)
    );
    assert_eq!(c["markers"][0]["segments"].as_array().unwrap().len(), 6);
    assert!(
        c["pairs"]
            .as_array()
            .unwrap()
            .iter()
            .all(|p| p["distinguishable"] == true)
    );
    // A marker checked against a copy of itself cannot be told apart: exit 1.
    fails_with(
        &navtwin(&["marker", "check", &files[0], &files[0]]),
        "confused",
    );
    let small = write(&d, "small.csv", "0,0,0\n20,0,0\n0,30,0\n10,10,25\n");
    fails_with(&navtwin(&["marker", "check", &small]), "outside");
}

#[test]
fn demo_runs_on_built_in_data() {
    let v = json_of(&navtwin(&["demo", "--json", "--seed", "3"]));
    let fre = v["fre_36"].as_f64().unwrap();
    let expected = v["fre_36_expected"].as_f64().unwrap();
    assert!((expected - (34.0f64 / 36.0).sqrt() * 0.3).abs() < 1e-12);
    // One trial: FRE² of 36 points has ~102 degrees of freedom, so it lands within ±30 %.
    assert!((fre / expected - 1.0).abs() < 0.3, "{fre} vs {expected}");
    assert_eq!(v["half"]["registered"].as_array().unwrap().len(), 18);
}
