//! Issue 29.4's rival model, the hand and the pointer's shaft hiding spheres with a new
//! grip and cone every trial, at CI size: its rivals of the shipped `rival_models.toml` run
//! beside a control without it, on the same seed twice with the same outputs, and the
//! switch reaches the lab (the control's figures differ from theirs). Not a test of its
//! score (docs/fidelity.md, "Occlusion by the hand and the shaft").

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

mod common;

use navtwin_lab::params::ErrorParams;
use std::path::Path;

fn dir() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The shipped rival_models.toml cut to its `hand_occlusion` rivals and a `control` rival
/// without overrides in each of their families, written beside copies of the scenario files.
fn occlusion_only(tmp: &Path) -> std::path::PathBuf {
    for entry in std::fs::read_dir(dir()).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            std::fs::copy(&path, tmp.join(path.file_name().unwrap())).unwrap();
        }
    }
    let text = std::fs::read_to_string(dir().join("rival_models.toml")).unwrap();
    let mut table: toml::Table = text.parse().unwrap();
    let families = table["study"]["families"].as_array().unwrap().clone();
    let kept: Vec<toml::Value> = families
        .into_iter()
        .filter_map(|mut f| {
            let rivals = f["rivals"].as_array().unwrap();
            let mut mine: Vec<toml::Value> = rivals
                .iter()
                .filter(|r| r["name"].as_str() == Some("hand_occlusion"))
                .cloned()
                .collect();
            if mine.is_empty() {
                return None;
            }
            let control: toml::Value = r#"
                name = "control"
                description = "params.toml as shipped"
                source = "the twin without the rival"
            "#
            .parse::<toml::Table>()
            .unwrap()
            .into();
            mine.insert(0, control);
            f.as_table_mut()
                .unwrap()
                .insert("rivals".into(), toml::Value::Array(mine));
            Some(f)
        })
        .collect();
    assert_eq!(
        kept.len(),
        3,
        "the broken, pivot and mobile families have the rival"
    );
    table["study"]
        .as_table_mut()
        .unwrap()
        .insert("families".into(), toml::Value::Array(kept));
    let path = tmp.join("rival_models.toml");
    std::fs::write(&path, toml::to_string(&table).unwrap()).unwrap();
    path
}

fn run(path: &Path, out: &Path) {
    navtwin_scenarios::run_scenario(
        path,
        &navtwin_scenarios::RunOptions {
            out: Some(out.to_owned()),
            size: navtwin_scenarios::Size::Ci,
            ..navtwin_scenarios::RunOptions::default()
        },
    )
    .unwrap();
}

/// The rows of `trial0/rivals_{family}.csv` (header first).
fn rows(out: &Path, family: &str) -> Vec<Vec<String>> {
    std::fs::read_to_string(out.join(format!("trial0/rivals_{family}.csv")))
        .unwrap()
        .lines()
        .map(|l| l.split(',').map(str::to_owned).collect())
        .collect()
}

#[test]
fn the_occlusion_rivals_run_at_ci_size_reproducibly_and_change_what_the_lab_sees() {
    assert!(
        ErrorParams::builtin()
            .unwrap()
            .hand
            .occlusion
            .is_some_and(|o| !o.enabled),
        "declared in params.toml and off by default"
    );
    let tmp = tempfile::tempdir().unwrap();
    let path = occlusion_only(tmp.path());
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    run(&path, &a);
    run(&path, &b);
    for family in ["broken", "pivot", "mobile"] {
        let (ra, rb) = (rows(&a, family), rows(&b, family));
        assert_eq!(ra, rb, "{family}: the same seed gives the same table");
        let header = &ra[0];
        let ok = header.iter().position(|h| h == "repeats_ok").unwrap();
        let control = ra.iter().find(|r| r[0] == "control").unwrap();
        let occluded = ra.iter().find(|r| r[0] == "hand_occlusion").unwrap();
        assert_eq!(occluded[ok], "2", "{family}: both CI repeats complete");
        // The figure's mean over the repeats is the first element after the counts.
        let first = header.iter().position(|h| h.ends_with("_twin")).unwrap();
        assert_ne!(
            control[first], occluded[first],
            "{family}: the hand changes {}",
            header[first]
        );
    }
    assert_eq!(
        std::fs::read(a.join("trial0/rival_models.csv")).unwrap(),
        std::fs::read(b.join("trial0/rival_models.csv")).unwrap()
    );
}
