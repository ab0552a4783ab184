//! `navtwin slicer-scene`: the built binary writes the three files, says where, and refuses
//! a bad configuration with one line on stderr (the files themselves are checked in
//! nav/tests/slicer_scene.rs).

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

use navtwin_nav::slicer_scene::{END_EFFECTOR_STL, MOCKUP_STL, SCENE_MRML};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_owned()
}

fn navtwin(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_navtwin"))
        .args(args)
        .current_dir(workspace())
        .output()
        .unwrap()
}

#[test]
fn writes_the_scene_and_the_models() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("slicer");
    let out = navtwin(&["slicer-scene", "--out", out_dir.to_str().unwrap()]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in [SCENE_MRML, MOCKUP_STL, END_EFFECTOR_STL] {
        let p = out_dir.join(f);
        assert!(p.is_file(), "{} written", p.display());
        assert!(stdout.contains(&p.display().to_string()), "{stdout}");
    }
    assert!(stdout.contains("127.0.0.1:18944"), "{stdout}");
}

#[test]
fn refuses_a_bad_configuration() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("slicer");
    let missing = dir.path().join("missing.toml");
    let out = navtwin(&[
        "slicer-scene",
        "--out",
        out_dir.to_str().unwrap(),
        "--config",
        missing.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(stderr.contains("missing.toml"), "{stderr}");

    // A tool too short to model: refused naming the configuration, nothing written.
    let text = std::fs::read_to_string(workspace().join("config/live-sim.toml")).unwrap();
    assert!(text.contains("tool_length_mm = 100.0"));
    // The configuration's relative paths made absolute, so it can live in the temp dir.
    let root = format!("\"{}/", workspace().display());
    let short = dir.path().join("short.toml");
    std::fs::write(
        &short,
        text.replace("tool_length_mm = 100.0", "tool_length_mm = 2.0")
            .replace("\"../", &root),
    )
    .unwrap();
    let out = navtwin(&[
        "slicer-scene",
        "--out",
        out_dir.to_str().unwrap(),
        "--config",
        short.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(stderr.contains("tool length 2 mm"), "{stderr}");
    assert!(!out_dir.join(SCENE_MRML).exists());
}

#[test]
fn refuses_a_broken_lab_section() {
    // nav hands [sim], [operator] and [procedures] on unread; the verbs that do not use
    // them still refuse a configuration lab would refuse, as `navtwin live` does: naming
    // the section's rule, or the file and the unknown key.
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("slicer");
    let text = std::fs::read_to_string(workspace().join("config/live-sim.toml")).unwrap();
    assert!(!text.contains("[procedures]"));
    let root = format!("\"{}/", workspace().display());
    let text = text.replace("\"../", &root);
    for (name, section, needle) in [
        ("few.toml", "[procedures]\nfiducials = 3\n", "fiducials ≥ 6"),
        (
            "typo.toml",
            "[procedures]\nfidcials = 8\n",
            "typo.toml: unknown field `fidcials`",
        ),
    ] {
        let broken = dir.path().join(name);
        std::fs::write(&broken, format!("{text}\n{section}")).unwrap();
        let broken = broken.to_str().unwrap();
        for args in [
            &[
                "slicer-scene",
                "--out",
                out_dir.to_str().unwrap(),
                "--config",
                broken,
            ][..],
            &["replay", "never-read.bin", "--config", broken][..],
        ] {
            let out = navtwin(args);
            assert_eq!(out.status.code(), Some(1), "{args:?}");
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert!(stderr.contains(needle), "{args:?}: {stderr}");
        }
        assert!(!out_dir.join(SCENE_MRML).exists());
    }
}
