//! Calibration files: numpy `savetxt` 4×4 matrices and ITK/Slicer `.tfm`, round trips,
//! numpy interop, known-value conventions and refusals.

// Test code: its helpers outside #[test] unwrap and print too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used, clippy::print_stderr)]

use nalgebra::{Rotation3, Vector3};
use navtwin_core::{KukaPose, Pose};
use navtwin_devices::calibration_files::{
    CalibrationFileError, ThesisCalibration, format_savetxt_matrix, format_tfm,
    parse_savetxt_matrix, parse_tfm, read_calibration, read_savetxt_matrix, read_tfm,
    write_calibration, write_savetxt_matrix,
};
use proptest::prelude::*;
use std::path::PathBuf;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("navtwin-calib-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn sample_pose() -> Pose {
    Pose::from_kuka(&KukaPose {
        x: 512.25,
        y: -103.5,
        z: 61.0,
        a: 35.0,
        b: -12.5,
        c: 170.0,
    })
    .unwrap()
}

fn close(a: &Pose, b: &Pose, tol: f64) -> bool {
    (a.to_matrix4() - b.to_matrix4()).amax() < tol
}

#[test]
fn savetxt_round_trips_through_the_thesis_file_names() {
    let dir = scratch("savetxt");
    for kind in [
        ThesisCalibration::Environment,
        ThesisCalibration::Reference,
        ThesisCalibration::Stylus,
    ] {
        let path = dir.join(kind.file_name());
        write_calibration(&path, &sample_pose()).unwrap();
        let back = read_calibration(&path).unwrap();
        // %.18e keeps every bit of the text; the pose's quaternion costs a few ulps.
        assert!(close(&back, &sample_pose(), 1e-14), "{}", kind.transform());
        let mut tmp = path.clone().into_os_string();
        tmp.push(".tmp");
        assert!(
            !PathBuf::from(tmp).exists(),
            "no temporary file left behind"
        );
    }
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn savetxt_text_is_numpys_default_layout() {
    let text = format_savetxt_matrix(&Pose::from_translation(Vector3::new(1.5, -2.0, 0.0)));
    assert_eq!(
        text.lines().next().unwrap(),
        "1.000000000000000000e+00 0.000000000000000000e+00 0.000000000000000000e+00 \
         1.500000000000000000e+00"
    );
    assert_eq!(text.lines().count(), 4);
}

#[test]
fn tfm_known_values_follow_slicers_lps_from_parent_convention() {
    // Slicer saves a RAS "to parent" translation (10, 20, 30) as its inverse in LPS.
    let text = "#Insight Transform File V1.0\n#Transform 0\n\
                Transform: AffineTransform_double_3_3\n\
                Parameters: 1 0 0 0 1 0 0 0 1 10 20 -30\nFixedParameters: 0 0 0\n";
    let p = parse_tfm(text).unwrap();
    assert!((p.translation() - Vector3::new(10.0, 20.0, 30.0)).norm() < 1e-12);
    // A rotation about the superior axis keeps its axis; the inverse flips its sense.
    let rz = Pose::from_parts(
        Rotation3::from_axis_angle(&Vector3::z_axis(), 0.3),
        Vector3::zeros(),
    );
    let rx = Pose::from_parts(
        Rotation3::from_axis_angle(&Vector3::x_axis(), 0.3),
        Vector3::zeros(),
    );
    let file = format_tfm(&rz);
    let params: Vec<f64> = file
        .lines()
        .find_map(|l| l.strip_prefix("Parameters: "))
        .unwrap()
        .split_whitespace()
        .map(|v| v.parse().unwrap())
        .collect();
    assert!(
        (params[1] - 0.3_f64.sin()).abs() < 1e-12,
        "R⁻¹ has +sin at (0,1)"
    );
    // About the left-right axis the LPS flip also reverses the sense: F·Rx(θ)⁻¹·F = Rx(θ).
    let params: Vec<f64> = format_tfm(&rx)
        .lines()
        .find_map(|l| l.strip_prefix("Parameters: "))
        .unwrap()
        .split_whitespace()
        .map(|v| v.parse().unwrap())
        .collect();
    assert!((params[5] + 0.3_f64.sin()).abs() < 1e-12);
    assert!(close(&parse_tfm(&file).unwrap(), &rz, 1e-12));
}

#[test]
fn tfm_centre_of_rotation_is_folded_into_the_offset() {
    // The same rotation about centre c with translation t equals offset t + c − A·c.
    let a = Rotation3::from_euler_angles(0.1, -0.2, 0.4);
    let m = a.matrix();
    let c = Vector3::new(5.0, -7.0, 11.0);
    let t = Vector3::new(1.0, 2.0, 3.0);
    let o = t + c - m * c;
    let entry = |t: Vector3<f64>, c: Vector3<f64>| {
        let mut p: Vec<String> = m.transpose().iter().map(f64::to_string).collect();
        p.extend(t.iter().map(f64::to_string));
        format!(
            "#Insight Transform File V1.0\nTransform: AffineTransform_double_3_3\n\
             Parameters: {}\nFixedParameters: {} {} {}\n",
            p.join(" "),
            c.x,
            c.y,
            c.z
        )
    };
    let centred = parse_tfm(&entry(t, c)).unwrap();
    let plain = parse_tfm(&entry(o, Vector3::zeros())).unwrap();
    assert!(close(&centred, &plain, 1e-12));
}

#[test]
fn tfm_file_round_trip() {
    let dir = scratch("tfm");
    let path = dir.join("StyCalib.tfm");
    write_calibration(&path, &sample_pose()).unwrap();
    let back = read_tfm(&path).unwrap();
    assert!(close(&back, &sample_pose(), 1e-9));
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn corrupt_and_non_rigid_files_are_refused_with_the_reason() {
    let ok = format_savetxt_matrix(&sample_pose());
    let rows: Vec<&str> = ok.lines().collect();
    let cases = [
        (rows[..3].join("\n"), "3 rows"),
        (format!("{ok}{}\n", rows[3]), "5 rows"),
        (ok.replacen(" 0.000", " 0.000 0.0", 1), "extra column"),
        (ok.replacen("e+00", "e+0x", 1), "garbage"),
        ("nan 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n".to_string(), "NaN"),
        ("1 0 0 0\n0 2 0 0\n0 0 1 0\n0 0 0 1\n".to_string(), "scaled"),
        (
            "-1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n".to_string(),
            "reflection",
        ),
        (
            "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 1 1\n".to_string(),
            "last row",
        ),
        (String::new(), "empty"),
    ];
    for (text, what) in &cases {
        let e = parse_savetxt_matrix(text);
        assert!(e.is_err(), "{what} accepted");
        assert!(!e.unwrap_err().to_string().is_empty());
    }
    let scaled = parse_savetxt_matrix(&cases[5].0).unwrap_err().to_string();
    assert!(scaled.contains("rigid"), "{scaled}");

    let good = format_tfm(&sample_pose());
    let tfm_cases = [
        good.replace(
            "#Insight Transform File V1.0",
            "#Insight Transform File V2.0",
        ),
        good.replace("AffineTransform_double_3_3", "BSplineTransform_double_3_3"),
        good.replace("FixedParameters: 0 0 0", "FixedParameters: 0 0"),
        format!("{good}Transform: AffineTransform_double_3_3\n"),
        good.replace("Parameters: ", "Parameters: 1 "),
        good.replace("Transform: AffineTransform_double_3_3\n", ""),
        "#Insight Transform File V1.0\nTransform: AffineTransform_double_3_3\n\
         Parameters: 2 0 0 0 1 0 0 0 1 0 0 0\n"
            .to_string(),
    ];
    for text in &tfm_cases {
        assert!(parse_tfm(text).is_err(), "accepted:\n{text}");
    }

    // A file on disk names itself in the error; a missing file is an I/O error.
    let dir = scratch("refuse");
    let path = dir.join(ThesisCalibration::Stylus.file_name());
    std::fs::write(&path, &cases[5].0).unwrap();
    let e = read_savetxt_matrix(&path).unwrap_err();
    assert!(matches!(e, CalibrationFileError::InFile { .. }));
    assert!(e.to_string().contains("stylus_calib_trans.csv"), "{e}");
    let missing = read_calibration(&dir.join("nothing.tfm")).unwrap_err();
    assert!(matches!(missing, CalibrationFileError::Io { .. }));
    std::fs::remove_dir_all(dir).unwrap();
}

/// The interpreter of the interop tests: `NAVTWIN_PYTHON`, else the workspace venv.
fn python() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("NAVTWIN_PYTHON") {
        return Some(p.into());
    }
    let venv = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python");
    if venv.exists() {
        return Some(venv);
    }
    assert!(
        std::env::var_os("CI").is_none(),
        "no Python for the interop test (set NAVTWIN_PYTHON)"
    );
    eprintln!("skipping: no Python interpreter (set NAVTWIN_PYTHON or create .venv)");
    None
}

#[test]
fn numpy_reads_ours_and_writes_what_we_write() {
    let Some(py) = python() else { return };
    let dir = scratch("numpy");
    let ours = dir.join("ours.csv");
    let theirs = dir.join("theirs.csv");
    write_savetxt_matrix(&ours, &sample_pose()).unwrap();
    // numpy (a dependency of pyigtl in the test venv) loads ours and saves it back.
    let script = "import sys, numpy as np\n\
                  T = np.loadtxt(sys.argv[1])\n\
                  assert T.shape == (4, 4)\n\
                  np.savetxt(sys.argv[2], T)\n";
    let out = std::process::Command::new(py)
        .arg("-c")
        .arg(script)
        .arg(&ours)
        .arg(&theirs)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let a = std::fs::read_to_string(&ours).unwrap();
    let b = std::fs::read_to_string(&theirs).unwrap();
    assert_eq!(a, b, "byte for byte what np.savetxt writes");
    std::fs::remove_dir_all(dir).unwrap();
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_text_never_panics_and_never_yields_a_non_rigid_pose(
        text in "[0-9eE+\\-. \n#:a-zA-Z_]{0,300}"
    ) {
        for p in [parse_savetxt_matrix(&text), parse_tfm(&text)].into_iter().flatten() {
            prop_assert!(Pose::from_matrix4(&p.to_matrix4()).is_ok());
        }
    }

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
        let text = String::from_utf8_lossy(&bytes);
        let _ = parse_savetxt_matrix(&text);
        let _ = parse_tfm(&text);
        let prefixed = format!("#Insight Transform File V1.0\n{text}");
        let _ = parse_tfm(&prefixed);
    }

    #[test]
    fn rigid_poses_round_trip_both_formats(
        x in -1e3..1e3f64, y in -1e3..1e3f64, z in -1e3..1e3f64,
        a in -180.0..180.0f64, b in -89.0..89.0f64, c in -180.0..180.0f64,
    ) {
        let p = Pose::from_kuka(&KukaPose { x, y, z, a, b, c }).unwrap();
        let s = parse_savetxt_matrix(&format_savetxt_matrix(&p)).unwrap();
        prop_assert!(close(&s, &p, 1e-12));
        let t = parse_tfm(&format_tfm(&p)).unwrap();
        prop_assert!(close(&t, &p, 1e-9));
    }
}
