//! Rival explanations of the out-of-band figures (issue 17, point 4) at CI size: every
//! rival of the shipped scenario runs, its pattern is scored against the thesis' pattern
//! (the thesis' values come from its printed tables), and the summary table is produced;
//! the new switches are off by default and do what they say when on.

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

mod common;

use navtwin_lab::params::ErrorParams;
use navtwin_model::tools::Pointer;
use navtwin_scenarios::outcome::Outcome;
use navtwin_scenarios::studies::mockup_verification::MockupVerification;
use navtwin_scenarios::studies::rival_models::RivalModels;
use navtwin_scenarios::studies::rival_models::pattern::Pattern;
use navtwin_scenarios::{Context, Scenario, ScenarioError, Size, scenario};
use std::path::{Path, PathBuf};

fn dir() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn run(scenario: &Scenario, seed: u64) -> Result<Outcome, ScenarioError> {
    scenario.file.study.run(&Context {
        scenario,
        seed,
        size: Size::Ci,
    })
}

fn table<'a>(o: &'a Outcome, name: &str) -> &'a navtwin_scenarios::outcome::Table {
    o.tables
        .iter()
        .find(|t| t.name == name)
        .unwrap_or_else(|| panic!("no table {name}"))
}

fn col(t: &navtwin_scenarios::outcome::Table, name: &str) -> usize {
    t.header
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("{}: no column {name}", t.name))
}

/// The shipped scenario with `edit` applied to its text, written beside copies of the files
/// it reads.
fn edited(tmp: &Path, edit: impl Fn(String) -> String) -> PathBuf {
    for f in [
        "params.toml",
        "broken_calibration.toml",
        "pointer_calibration.toml",
        "fixed_mockup.toml",
        "mobile_mockup.toml",
        "robot_registration.toml",
        "apparatus_length.toml",
    ] {
        std::fs::copy(dir().join(f), tmp.join(f)).unwrap();
    }
    let text = std::fs::read_to_string(dir().join("rival_models.toml")).unwrap();
    let path = tmp.join("rival_models.toml");
    std::fs::write(&path, edit(text)).unwrap();
    path
}

#[test]
fn every_rival_runs_and_is_scored_against_the_thesis_pattern() {
    let tmp = tempfile::tempdir().unwrap();
    let report = common::run_ci("rival_models.toml", tmp.path());
    assert!(tmp.path().join("trial0/rival_models.csv").exists());
    let scenario = scenario::load(&dir().join("rival_models.toml")).unwrap();
    let Some(study) = scenario.file.study.downcast_ref::<RivalModels>() else {
        panic!("not a rival_models study");
    };
    let out = run(&scenario, 1704).unwrap();
    let summary = table(&out, "rival_models");
    let (rival, family, verdict, judged) = (
        col(summary, "rival"),
        col(summary, "family"),
        col(summary, "verdict"),
        col(summary, "best_judged"),
    );
    let rivals: usize = study.families.iter().map(|f| f.rivals.len()).sum();
    assert_eq!(summary.rows.len(), rivals, "one summary row a rival");
    for f in &study.families {
        let points = table(&out, &format!("rivals_{}", f.name));
        let thesis = f.pattern.thesis();
        for r in &f.rivals {
            let row = summary
                .rows
                .iter()
                .find(|row| row[family] == f.name && row[rival] == r.name)
                .unwrap_or_else(|| panic!("{}/{}: no summary row", f.name, r.name));
            // Two repeats at CI size: every element but the spreads over one try is judged.
            let n: usize = row[judged].parse().unwrap();
            assert!(n >= 1, "{}/{}: nothing judged", f.name, r.name);
            assert!(
                ["reproduces", "figure only", "misses"].contains(&row[verdict].as_str()),
                "{}/{}: verdict {}",
                f.name,
                r.name,
                row[verdict]
            );
            // Its points carry the thesis' value of every element, from the printed tables.
            let mine: Vec<&Vec<String>> = points.rows.iter().filter(|p| p[0] == r.name).collect();
            assert!(!mine.is_empty(), "{}/{}: no points", f.name, r.name);
            for (e, t) in f.pattern.elements().iter().zip(&thesis) {
                let c = col(points, &format!("{}_thesis", e.name));
                for p in &mine {
                    assert_eq!(p[c].parse::<f64>().ok(), *t, "{}: {}", f.name, e.name);
                }
            }
            assert!(
                report
                    .trials
                    .value(0, &format!("{}__{}__best_matched", f.name, r.name))
                    .is_some()
            );
        }
    }
}

#[test]
fn the_thesis_patterns_are_their_tables_and_one_broken_try_differs_from_the_fixed_level() {
    // Table 6.8 against 6.6: the break is ten times the fixed level, FRE36 ≈ TRE36.
    let broken = Pattern::BrokenVerification.thesis();
    let fixed_level = Pattern::RobotRegistration.thesis()[2].unwrap();
    assert!(broken[0].unwrap() > 10.0 * fixed_level);
    assert!((broken[2].unwrap() - 1.0).abs() < 0.05);
}

#[test]
fn the_new_switches_are_off_by_default() {
    let p = ErrorParams::load(&dir().join("params.toml"), &toml::Table::new()).unwrap();
    assert!(!p.broken_calibration.drifts());
    assert_eq!(p.robot.thermal.strain_per_motion, 0.0);
    assert_eq!(
        p.pointer.tip_distance_mm,
        Pointer::default().tip_distance_mm
    );
    assert_eq!(
        p.broken_calibration.at_try(4),
        p.broken_calibration.at_try(0)
    );
}

#[test]
fn a_drifting_extrinsic_moves_the_camera_from_try_to_try() {
    let mut table: toml::Table = std::fs::read_to_string(dir().join("broken_calibration.toml"))
        .unwrap()
        .parse()
        .unwrap();
    let over: toml::Table = r#"
        [params.broken_calibration]
        rotation_rad = [0.0, 0.0, 0.0]
        drift_rotation_rad_per_try = [0.0, 0.002, 0.0]
        [study]
        tries_ci = 3
    "#
    .parse()
    .unwrap();
    navtwin_lab::params::merge_tables(&mut table, &over);
    let s = scenario::from_table(table, &dir().join("broken_calibration.toml")).unwrap();
    let Some(v) = s.file.study.downcast_ref::<MockupVerification>() else {
        panic!("not a verification");
    };
    let ctx = Context {
        scenario: &s,
        seed: 5,
        size: Size::Ci,
    };
    let bench = v.bench(&ctx).unwrap();
    assert_eq!(bench.later.len(), 2, "one tracker a later try");
    let camera = |t: usize| match bench.optics(t) {
        navtwin_lab::bench::Optics::Sim(lab) => lab.truth.cameras[1].pose,
        navtwin_lab::bench::Optics::Live(_) => panic!("sim"),
    };
    // Try 1 is intact (no knock), tries 2 and 3 turned by one and two drifts.
    assert_eq!(camera(0), bench.intact.truth.cameras[1].pose);
    let turned = |t: usize| {
        let r = camera(t).inverse() * bench.intact.truth.cameras[1].pose;
        nalgebra::Rotation3::from_matrix_unchecked(r.rotation_matrix()).angle()
    };
    assert!((turned(1) - 0.002).abs() < 1e-9, "{}", turned(1));
    assert!((turned(2) - 0.004).abs() < 1e-9, "{}", turned(2));
}

#[test]
fn a_warming_arm_spoils_the_robot_registration() {
    let base = scenario::load(&dir().join("robot_registration.toml")).unwrap();
    let mut warm = base.clone();
    // 10⁻⁵ a motion over the CI grid's 64 visits: up to 6·10⁻⁴, ~0.4 mm at R's 0.7 m.
    warm.params.robot.thermal.strain_per_motion = 1e-5;
    let fre = |s: &Scenario| run(s, 9).unwrap().get("robot_fre_mm").unwrap();
    assert!(fre(&warm) > fre(&base), "{} vs {}", fre(&warm), fre(&base));
}

#[test]
fn a_wrong_key_or_figure_is_refused_before_anything_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let path = edited(tmp.path(), |t| {
        t.replace(
            "params.pointer.tip_distance_mm",
            "params.pointer.no_such_key",
        )
    });
    let err = scenario::load(&path)
        .and_then(|s| run(&s, 1).map(|_| ()))
        .unwrap_err();
    assert!(err.to_string().contains("no_such_key"), "{err}");
    let path = edited(tmp.path(), |t| {
        t.replace("figure = \"pivot_rms_mm\"", "figure = \"pivot\"")
    });
    assert!(scenario::load(&path).is_err());
    let path = edited(tmp.path(), |t| {
        t.replace(
            "key = \"params.broken_calibration.rotation_rad\", component = 1",
            "key = \"params.broken_calibration.rotation_rad\", component = 7",
        )
    });
    let err = scenario::load(&path)
        .and_then(|s| run(&s, 1).map(|_| ()))
        .unwrap_err();
    assert!(err.to_string().contains("element 7"), "{err}");
}
