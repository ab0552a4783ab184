//! Every scenario file runs at CI size and yields what it promises (physical sanity, not
//! the thesis' ranges: the full-size figures are compared with the thesis by `navtwin run`).

use navtwin_lab::LabError;
use navtwin_scenarios::{RunOptions, RunReport, ScenarioError, Size, run_scenario};
use std::path::{Path, PathBuf};

fn scenario(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(name)
}

fn ci(name: &str) -> RunReport {
    run_scenario(
        &scenario(name),
        &RunOptions {
            size: Size::Ci,
            ..RunOptions::default()
        },
    )
    .unwrap_or_else(|e| panic!("{name}: {e}"))
}

fn metric(r: &RunReport, key: &str) -> f64 {
    r.trials
        .value(0, key)
        .unwrap_or_else(|| panic!("no metric {key} in {:?}", r.trials.names))
}

#[test]
fn fiducial_layout_matches_fwm() {
    let tmp = tempfile::tempdir().unwrap();
    let r = run_scenario(
        &scenario("fiducial_layout.toml"),
        &RunOptions {
            out: Some(tmp.path().to_owned()),
            size: Size::Ci,
            ..RunOptions::default()
        },
    )
    .unwrap();
    // 200 draws: the RMS TRE's relative standard error is ~5 %; 25 % over 21 cells is a
    // loose bound that still catches a wrong model (a factor √2 or a missing term).
    let dev = metric(&r, "fwm_tre_max_rel_dev");
    assert!(dev < 0.25, "FWM vs Monte Carlo deviate by {dev}");
    for f in [
        "summary.json",
        "trials.csv",
        "report.md",
        "trial0/fiducial_layout.csv",
        "trial0/tre_vs_fiducials.svg",
    ] {
        assert!(tmp.path().join(f).is_file(), "{f} missing");
    }
}

#[test]
fn wand_calibration_is_sub_pixel_and_sub_millimetre() {
    let r = ci("wand_calibration.toml");
    assert!(metric(&r, "wand_reprojection_rms_px") < 0.5);
    let v = metric(&r, "calibration_volume_rms_mm");
    assert!(v > 0.0 && v < 0.5, "{v}");
}

#[test]
fn pointer_calibration_on_the_robot_beats_the_hand() {
    let r = ci("pointer_calibration.toml");
    let (hand, robot) = (
        metric(&r, "spin_rms_hand_mm"),
        metric(&r, "spin_rms_robot_mm"),
    );
    assert!(robot > 0.0 && robot < hand, "robot {robot} hand {hand}");
    let pivot = metric(&r, "pivot_rms_mm");
    assert!(pivot > 0.0 && pivot < 1.0, "{pivot}");
}

#[test]
fn fixed_and_broken_mockup() {
    // The same seed: the same wanding, pointer calibration and noise draws, so the
    // difference is the knocked camera alone.
    let same_seed = |name: &str| {
        run_scenario(
            &scenario(name),
            &RunOptions {
                size: Size::Ci,
                seed: Some(3),
                ..RunOptions::default()
            },
        )
        .unwrap()
    };
    let fixed = same_seed("fixed_mockup.toml");
    let broken = same_seed("broken_calibration.toml");
    let (f, b) = (
        metric(&fixed, "fixed_fre36_mm"),
        metric(&broken, "broken_fre36_mm"),
    );
    assert!(f > 0.0 && f < 0.5, "fixed FRE36 {f}");
    // A knocked camera must show in the verification: that is what it is for.
    assert!(b > f, "broken {b} vs fixed {f}");
    assert!(metric(&fixed, "fixed_tre18_mm") > 0.0);
}

#[test]
fn mobile_mockup_runs_through_mi() {
    let r = ci("mobile_mockup.toml");
    let v = metric(&r, "mobile_fre36_mm");
    assert!(v > 0.0 && v < 3.0, "{v}");
}

#[test]
fn robot_registration_keeps_single_marker_frames() {
    let r = ci("robot_registration.toml");
    let fre = metric(&r, "robot_fre_mm");
    assert!(fre > 0.0 && fre < 0.5, "{fre}");
    assert!(metric(&r, "robot_kept_fraction") > 0.9);
}

#[test]
fn apparatus_length_is_found_and_compensated() {
    let r = ci("apparatus_length.toml");
    let nominal = metric(&r, "robot_angles_fre_mm");
    let compensated = metric(&r, "compensated_fre_mm");
    assert!(compensated < nominal, "{compensated} vs {nominal}");
    // CI sweep at 0.1 mm on a 4x4x4 grid: the length within 0.5 mm of the true 56.156.
    assert!(metric(&r, "effective_length_error_mm") < 0.5);
    assert!(metric(&r, "joint_offset_error_mm") < 1.0);
    // The length error alone at ±pi/36 gives ~0.5 mm (docs/lab.md's modelling notes).
    let g = metric(&r, "robot_angles_fre_geometric_mm");
    assert!((0.3..0.8).contains(&g), "{g}");
}

#[test]
fn navigation_reaches_the_corners() {
    let r = ci("navigation.toml");
    let e = metric(&r, "navigation_tip_error_mm");
    assert!(e > 0.0 && e < 2.0, "{e}");
}

#[test]
fn thesis_suite_yields_every_figure() {
    let r = ci("thesis.toml");
    let keys: Vec<&str> = r.figures.iter().map(|f| f.key.as_str()).collect();
    assert_eq!(keys.len(), 12, "{keys:?}");
    assert!(r.figures.iter().all(|f| f.twin.is_finite()));
}

#[test]
fn variant_studies_run() {
    for (file, variants, metrics) in [
        ("error_budget.toml", 12, 2),
        ("marker_design.toml", 5, 2),
        ("camera_layout.toml", 5, 2),
    ] {
        let r = ci(file);
        assert_eq!(r.trials.names.len(), variants * metrics, "{file}");
        assert!(
            r.trials.records[0]
                .values
                .iter()
                .all(|v| v.is_finite() && *v > 0.0),
            "{file}"
        );
    }
}

#[test]
fn live_devices_are_refused_with_a_typed_error() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::copy(scenario("params.toml"), tmp.path().join("params.toml")).unwrap();
    // A study that runs on the simulated lab only is refused before any device is opened
    // (the addresses are never contacted), and so is a live robot seen by the simulated
    // tracker.
    let refused = [
        (
            "apparatus_length.toml",
            "[tracker]\nkind = \"natnet\"\nserver = \"10.0.0.2\"\nlocal_address = \"10.0.0.1\"",
            ("tracker", "natnet"),
        ),
        (
            "robot_registration.toml",
            "[robot]\nkind = \"kukavarproxy\"\nhost = \"10.0.0.3\"",
            ("robot", "kukavarproxy"),
        ),
        (
            "fixed_mockup.toml",
            "[slicer]\nkind = \"openigtlink\"\nbind = \"10.0.0.4\"\nport = 18944",
            ("slicer", "openigtlink"),
        ),
    ];
    for (file, devices, (slot, kind)) in refused {
        let text = std::fs::read_to_string(scenario(file))
            .unwrap()
            .replace("[study]", &format!("{devices}\n\n[study]"));
        let path = tmp.path().join("live.toml");
        std::fs::write(&path, text).unwrap();
        let err = run_scenario(&path, &RunOptions::default()).unwrap_err();
        assert!(
            matches!(
                err,
                ScenarioError::Lab(LabError::LiveDeviceUnavailable { device, kind: k })
                    if device == slot && k == kind
            ),
            "{file}: {err}"
        );
    }
    // A timed operator needs a dwell that is a time.
    let text = std::fs::read_to_string(scenario("fixed_mockup.toml"))
        .unwrap()
        .replace(
            "[study]",
            "[operator]\nkind = \"timed\"\ndwell_s = -1.0\n\n[study]",
        );
    let path = tmp.path().join("dwell.toml");
    std::fs::write(&path, text).unwrap();
    // Refused as out of range, naming the key as the file spells it.
    assert!(matches!(
        run_scenario(&path, &RunOptions::default()),
        Err(ScenarioError::Lab(LabError::OutOfRange(e))) if e.name == "operator.dwell_s"
    ));
    // An unknown device key is refused with its name.
    let text = std::fs::read_to_string(scenario("fixed_mockup.toml"))
        .unwrap()
        .replace(
            "[study]",
            "[tracker]\nkind = \"sim\"\nserver = \"x\"\n\n[study]",
        );
    let path = tmp.path().join("unknown_key.toml");
    std::fs::write(&path, text).unwrap();
    let err = run_scenario(&path, &RunOptions::default()).unwrap_err();
    assert!(err.to_string().contains("server"), "{err}");
    // An unknown parameter key is refused, not ignored.
    let bad = std::fs::read_to_string(scenario("fixed_mockup.toml")).unwrap()
        + "\n[params.hand]\ntremmor_mm = 1.0\n";
    let bad = bad.replace("[study]", "[params.hand]\ntremmor_mm = 1.0\n\n[study]");
    let bad = bad
        .rsplit_once("\n[params.hand]\ntremmor_mm = 1.0\n")
        .map(|(a, _)| a.to_string())
        .unwrap();
    let path = tmp.path().join("bad.toml");
    std::fs::write(&path, bad).unwrap();
    assert!(matches!(
        run_scenario(&path, &RunOptions::default()),
        Err(ScenarioError::Lab(LabError::Parse { .. }))
    ));
}
