//! A phantom in the configuration (docs/slicer.md, "The phantom in the configuration"):
//! `[calibration] phantom = FILE` makes `navtwin calibrate mockup` touch, register and
//! verify that markups file's fiducials without `--phantom` (a path relative to the
//! configuration file), on the simulated lab of `config/live-sim.toml`; a phantom file that cannot be read is refused naming the key.
//! `navtwin register --config` registers measured points onto the same phantom
//! (`--phantom` first, as for `calibrate mockup`).

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

use navtwin_devices::markups::Markups;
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

/// `config/live-sim.toml` with its files in `d`, the phantom given as `phantom`, fewer
/// fiducials touched (12 of the file's 26: the registration, not the count, is tested) and
/// the simulation unpaced. The verification band is the shipped 1 mm (measured here: FRE
/// 0.453 mm, TRE 0.640 mm).
fn config_with_phantom(d: &Path, phantom: &Path) -> PathBuf {
    let text = std::fs::read_to_string(workspace().join("config/live-sim.toml"))
        .unwrap()
        .replace("\"../target/live-sim/", &format!("\"{}/", d.display()))
        .replace(
            "\"../scenarios/params.toml\"",
            &format!("{:?}", workspace().join("scenarios/params.toml")),
        )
        .replace("fiducials = 36", "fiducials = 12")
        .replace("pace = true", "pace = false")
        .replace(
            "save = true\n",
            &format!("save = true\nphantom = {:?}\n", phantom),
        );
    assert!(text.contains("phantom = "));
    let path = d.join("live.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn calibrate_mockup_registers_the_configured_phantom() {
    let d = tempfile::tempdir().unwrap();
    // The phantom beside the configuration, named relative to it.
    let phantom = workspace().join("devices/tests/data/slicer/TrXFiducials.fcsv");
    std::fs::copy(&phantom, d.path().join("phantom.fcsv")).unwrap();
    let cfg = config_with_phantom(d.path(), Path::new("phantom.fcsv"));
    let cfg = cfg.to_str().unwrap();
    let out = navtwin(&["calibrate", "pointer", "--config", cfg]);
    assert!(out.status.success(), "{out:?}");
    let markups = d.path().join("markups");
    std::fs::create_dir(&markups).unwrap();
    let out = navtwin(&[
        "calibrate",
        "mockup",
        "--config",
        cfg,
        "--markups-out",
        markups.to_str().unwrap(),
    ]);
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{said}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!("{}", said.trim());
    // The registered design is the configured phantom's first 12 fiducials moved rigidly.
    let registered = Markups::read(&markups.join("registered.mrk.json"))
        .unwrap()
        .positions();
    let design = Markups::read(&phantom).unwrap().positions();
    assert_eq!(registered.len(), 12);
    for i in 0..12 {
        for j in i + 1..12 {
            let (a, b) = (
                (registered[i] - registered[j]).norm(),
                (design[i] - design[j]).norm(),
            );
            assert!((a - b).abs() < 1e-6, "{i}-{j}: {a} vs {b}");
        }
    }

    // `navtwin register` of the touched fiducials (measured.mrk.json, in Mi) onto the
    // configured phantom: calibrate's registration again — the same points and the same SVD
    // fit (core's `register`), the markups files holding the f64s in full, so 1e-9 mm is
    // rounding only.
    let again = d.path().join("register");
    std::fs::create_dir(&again).unwrap();
    let measured = markups.join("measured.mrk.json");
    let register = |args: &[&str]| {
        let fixed = measured.to_str().unwrap();
        navtwin(&[&["register", "--fixed", fixed], args].concat())
    };
    let refused = |out: Output, why: &str| {
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(why), "{why}: {err}");
    };
    let out = register(&[
        "--config",
        cfg,
        "--markups-out",
        again.to_str().unwrap(),
        "--json",
    ]);
    assert!(out.status.success(), "{out:?}");
    let fit: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(fit["fre_rms"].as_f64().unwrap() < 1.0, "{fit}");
    let registered_again = Markups::read(&again.join("registered.mrk.json"))
        .unwrap()
        .positions();
    assert_eq!(registered_again.len(), 12);
    for (a, b) in registered_again.iter().zip(&registered) {
        assert!((a - b).norm() < 1e-9, "{a} vs {b}");
    }
    assert_eq!(
        Markups::read(&again.join("measured.mrk.json")).unwrap(),
        Markups::read(&measured).unwrap()
    );
    // `--phantom` comes before the configuration's: a 5-point phantom cannot take 12 points.
    let small = d.path().join("small.mrk.json");
    Markups::from_positions("small", &design[..5])
        .write_mrk_json(&small)
        .unwrap();
    refused(
        register(&["--config", cfg, "--phantom", small.to_str().unwrap()]),
        "the phantom only 5 fiducials",
    );
    // A configuration without a phantom has no moving points to give.
    refused(
        register(&["--config", "config/live-sim.toml"]),
        "no [calibration] phantom",
    );

    // `navtwin slicer-scene` on the configured phantom: none without a stated margin (no
    // solid to show or to keep the tool out of), the grown box and the fiducials with one.
    let scene = d.path().join("scene");
    let scene_of = |cfg: &str| {
        navtwin(&[
            "slicer-scene",
            "--out",
            scene.to_str().unwrap(),
            "--config",
            cfg,
        ])
    };
    refused(scene_of(cfg), "phantom_margin_mm");
    let with_margin = d.path().join("live-margin.toml");
    let text = std::fs::read_to_string(cfg).unwrap();
    std::fs::write(
        &with_margin,
        text.replace("phantom = ", "phantom_margin_mm = 10\nphantom = "),
    )
    .unwrap();
    let out = scene_of(with_margin.to_str().unwrap());
    assert!(out.status.success(), "{out:?}");
    let shown = Markups::read(&scene.join("fiducials.mrk.json")).unwrap();
    assert_eq!(shown.positions(), design);
    assert!(scene.join("phantom.stl").exists());

    // A phantom file that is not there: refused, naming the key.
    let cfg = config_with_phantom(d.path(), &d.path().join("missing.mrk.json"));
    let out = navtwin(&["calibrate", "mockup", "--config", cfg.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("calibration.phantom"), "{err}");
}
