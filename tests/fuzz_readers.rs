//! Bounded fuzzing (proptest) of the file readers the decoders' proptests in navtwin-devices
//! do not cover: core's point, pose-set and transform text formats, scenario files, the
//! shared parameter file and live configurations. Properties: no panic on arbitrary or
//! mutated input; what is accepted is finite (and rigid, for poses); what the writers write
//! reads back; the output never holds more values than the input has fields (no allocation
//! driven by a number read from the file). The NatNet, OpenIGTLink and KukaVarProxy
//! decoders and the calibration files are fuzzed in `devices/tests/*proptest*.rs` and
//! `devices/tests/calibration_files.rs`; the cargo-fuzz targets are in `fuzz/` and
//! `devices/fuzz/` (docs/fuzzing.md).

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

use nalgebra::{Matrix3, Point3, UnitQuaternion};
use navtwin_core::Pose;
use navtwin_core::formats::{
    parse_points, parse_poses, parse_transform, write_points_3xn, write_points_csv,
    write_poses_csv, write_transform,
};
use navtwin_lab::device_set::DeviceSet;
use navtwin_lab::params::ErrorParams;
use navtwin_nav::config::LiveConfig;
use navtwin_scenarios::scenario::ScenarioFile;
use navtwin_scenarios::studies::parameter_intervals::Priors;
use proptest::prelude::*;
use std::path::{Path, PathBuf};

fn workspace() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Number of fields (comma or whitespace separated) in a text: a bound on what a reader may
/// return.
fn fields(text: &str) -> usize {
    text.split(|c: char| c == ',' || c.is_whitespace())
        .filter(|f| !f.is_empty())
        .count()
}

fn is_rigid(p: &Pose) -> bool {
    let m = p.to_matrix4();
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into();
    m.iter().all(|v| v.is_finite())
        && (r.transpose() * r - Matrix3::identity()).amax() < 1e-6
        && (r.determinant() - 1.0).abs() < 1e-6
}

/// Text made of tokens the readers treat specially, so that arbitrary input reaches past
/// the tokenizer (numbers of every kind, separators, comments, headers, non-finite values).
fn numeric_text() -> impl Strategy<Value = String> {
    let token = prop::sample::select(vec![
        "0",
        "1",
        "-1",
        "1.5",
        "-0.0",
        "1e308",
        "1e309",
        "-1e-320",
        "nan",
        "NaN",
        "inf",
        "-inf",
        "0.70710678",
        "100",
        "x",
        "qw",
        "#",
        ",",
        ",,",
        " ",
        "\t",
        "\n",
        "\n\n",
        "\r\n",
        "1,2,3",
        "1 0 0 0",
        "0 1 0 0",
        "0 0 1 0",
        "0 0 0 1",
        "é",
        "\u{feff}",
    ]);
    prop::collection::vec(token, 0..80).prop_map(|t| t.concat())
}

fn finite_point() -> impl Strategy<Value = Point3<f64>> {
    (-1e6..1e6f64, -1e6..1e6f64, -1e6..1e6f64).prop_map(|(x, y, z)| Point3::new(x, y, z))
}

fn pose() -> impl Strategy<Value = Pose> {
    (finite_point(), -3.2..3.2f64, -3.2..3.2f64, -3.2..3.2f64).prop_map(|(t, a, b, c)| {
        Pose::from_parts(
            UnitQuaternion::from_euler_angles(a, b, c).to_rotation_matrix(),
            t.coords,
        )
    })
}

/// Checks a point reader's result: finite, and no more points than the text can hold.
fn check_points(text: &str) {
    if let Ok(points) = parse_points(text) {
        assert!(!points.is_empty());
        assert!(
            points
                .iter()
                .all(|p| p.coords.iter().all(|v| v.is_finite()))
        );
        assert!(
            3 * points.len() <= fields(text),
            "{} points from {text:?}",
            points.len()
        );
    }
}

/// Checks the pose readers' results: rigid and finite, bounded by the text.
fn check_poses(text: &str) {
    if let Ok(poses) = parse_poses(text) {
        assert!(poses.iter().all(is_rigid), "non-rigid pose from {text:?}");
        assert!(7 * poses.len() <= fields(text) || 16 * poses.len() <= fields(text));
    }
    if let Ok(p) = parse_transform(text) {
        assert!(is_rigid(&p));
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1024, ..ProptestConfig::default() })]

    #[test]
    fn point_and_pose_readers_never_panic_on_arbitrary_text(text in any::<String>()) {
        check_points(&text);
        check_poses(&text);
    }

    #[test]
    fn point_and_pose_readers_never_panic_on_numeric_looking_text(text in numeric_text()) {
        check_points(&text);
        check_poses(&text);
    }

    #[test]
    fn written_points_read_back_exactly(points in prop::collection::vec(finite_point(), 1..40)) {
        prop_assert_eq!(parse_points(&write_points_csv(&points)).unwrap(), points.clone());
        // 3×N is recognised when N ≠ 3 (a 3×3 block reads as three rows, documented).
        if points.len() != 3 {
            prop_assert_eq!(parse_points(&write_points_3xn(&points)).unwrap(), points);
        }
    }

    #[test]
    fn written_poses_read_back(poses in prop::collection::vec(pose(), 1..20)) {
        let back = parse_poses(&write_poses_csv(&poses)).unwrap();
        prop_assert_eq!(back.len(), poses.len());
        for (a, b) in back.iter().zip(&poses) {
            // Shortest round-trip decimals of x,y,z,q: the quaternion is renormalised.
            prop_assert!((a.to_matrix4() - b.to_matrix4()).amax() < 1e-9);
        }
        let one = parse_transform(&write_transform(&poses[0])).unwrap();
        prop_assert!((one.to_matrix4() - poses[0].to_matrix4()).amax() < 1e-9);
    }

    #[test]
    fn mutated_pose_text_is_refused_or_rigid(p in pose(), at in any::<prop::sample::Index>(), tok in numeric_text()) {
        let text = write_transform(&p);
        let i = at.index(text.len() + 1);
        let i = (0..=i).rev().find(|&k| text.is_char_boundary(k)).unwrap_or(0);
        let mutated = format!("{}{tok}{}", &text[..i], &text[i..]);
        check_poses(&mutated);
    }
}

/// The shipped scenario files, the parameter file and the live configurations.
fn shipped(dir: &str, ext: &str) -> Vec<(PathBuf, String)> {
    let mut out: Vec<(PathBuf, String)> = std::fs::read_dir(workspace().join(dir))
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == ext) && !p.ends_with("Cargo.toml"))
        .map(|p| {
            let text = std::fs::read_to_string(&p).unwrap();
            (p, text)
        })
        .collect();
    out.sort();
    out
}

/// TOML values a mutation puts in place of a value. Integer counts stay below 10⁴: a count
/// read from a grid is used to size the grid before any bound is checked (see
/// `absurd_grid_counts_are_refused_before_anything_is_allocated`).
fn toml_value() -> impl Strategy<Value = String> {
    prop_oneof![
        prop::sample::select(vec![
            "0",
            "-1",
            "1",
            "3",
            "9999",
            "0.0",
            "-0.0",
            "1e308",
            "-1e308",
            "nan",
            "inf",
            "-inf",
            "\"\"",
            "\"x\"",
            "[]",
            "[0]",
            "[1, 2]",
            "[0, 0, 0]",
            "[9999, 1, 1]",
            "[1.5, 2.5, 3.5]",
            "{}",
            "true",
            "false",
            "\"sim\"",
            "\"wand_then_bumped\"",
            "\"perfect\"",
            "\"openigtlink\"",
            "\"127.0.0.1\"",
            "\"255.255.255.255\"",
            "1979-05-27",
        ])
        .prop_map(str::to_owned),
        (-1e9..1e9f64).prop_map(|v| v.to_string()),
        (0u64..10_000).prop_map(|v| v.to_string()),
    ]
}

/// Replaces the value of one `key = value` line of `text` (or, when `line` falls on another
/// kind of line, inserts an arbitrary line there).
fn mutate(text: &str, line: prop::sample::Index, value: &str) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    let i = line.index(lines.len().max(1));
    match lines.get(i).and_then(|l| l.split_once('=')) {
        Some((key, _)) => lines[i] = format!("{key}= {value}"),
        None => lines.insert(i.min(lines.len()), format!("k{i} = {value}")),
    }
    lines.join("\n")
}

/// Reads a scenario text the way `Scenario::load` does (parse, then the study's own
/// checks), without the file system: never panics.
fn read_scenario(text: &str) {
    let Ok(mut table) = text.parse::<toml::Table>() else {
        return;
    };
    if DeviceSet::take_from(&mut table, Path::new("fuzz.toml")).is_err() {
        return;
    }
    if let Ok(file) = toml::Value::Table(table).try_into::<ScenarioFile>() {
        let _ = file.study.into_study().validate();
    }
}

fn read_params(text: &str) {
    if let Ok(p) = toml::from_str::<ErrorParams>(text) {
        let _ = p.validate();
    }
}

fn read_live(text: &str, base: &Path) {
    if let Ok(c) = LiveConfig::parse(text, base) {
        // Whatever is accepted is consistent by the configuration's own rules.
        assert!(c.safety.fresh_tracking_ms.is_finite() && c.safety.fresh_tracking_ms > 0.0);
        assert!(c.navigation.tool_length_mm.is_finite());
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn toml_readers_never_panic_on_arbitrary_text(text in any::<String>()) {
        read_scenario(&text);
        read_params(&text);
        read_live(&text, Path::new("."));
    }

    #[test]
    fn mutated_scenario_files_never_panic(
        which in any::<prop::sample::Index>(),
        edits in prop::collection::vec((any::<prop::sample::Index>(), toml_value()), 1..4),
    ) {
        let files = shipped("scenarios", "toml");
        let (path, text) = &files[which.index(files.len())];
        let mut text = text.clone();
        for (line, value) in &edits {
            text = mutate(&text, *line, value);
        }
        if path.file_name().is_some_and(|n| n == "params.toml") {
            read_params(&text);
        } else if path.file_name().is_some_and(|n| n == "priors.toml") {
            let _ = Priors::parse(&text, path);
        } else {
            read_scenario(&text);
        }
    }

    #[test]
    fn mutated_live_configurations_never_panic(
        which in any::<prop::sample::Index>(),
        edits in prop::collection::vec((any::<prop::sample::Index>(), toml_value()), 1..4),
    ) {
        let files = shipped("config", "toml");
        let (path, text) = &files[which.index(files.len())];
        let mut text = text.clone();
        for (line, value) in &edits {
            text = mutate(&text, *line, value);
        }
        read_live(&text, path.parent().unwrap());
    }
}

/// Every shipped file reads: the mutations above start from valid files.
#[test]
fn shipped_files_read() {
    for (path, text) in shipped("scenarios", "toml") {
        if path.file_name().is_some_and(|n| n == "params.toml") {
            let p: ErrorParams = toml::from_str(&text).unwrap();
            p.validate().unwrap();
        } else if path.file_name().is_some_and(|n| n == "priors.toml") {
            Priors::parse(&text, &path).unwrap_or_else(|e| panic!("{path:?}: {e}"));
        } else {
            let f: ScenarioFile = toml::from_str(&text).unwrap_or_else(|e| panic!("{path:?}: {e}"));
            f.study.into_study().validate().unwrap();
        }
    }
    for (path, text) in shipped("config", "toml") {
        LiveConfig::parse(&text, path.parent().unwrap())
            .unwrap_or_else(|e| panic!("{path:?}: {e}"));
    }
}

/// A robot-registration grid whose counts multiply beyond memory is refused by the study's
/// check, not allocated: `scenarios/src/grid.rs::visiting_order` sizes the grid from
/// `counts.iter().product()`, so without its bound (`MAX_GRID_POINTS`, checked with
/// overflow-safe arithmetic) such a file would panic ("capacity overflow") or abort.
#[test]
fn absurd_grid_counts_are_refused_before_anything_is_allocated() {
    let text = std::fs::read_to_string(workspace().join("scenarios/robot_registration.toml"))
        .unwrap()
        .replace(
            "counts = [12, 12, 12]",
            "counts = [18446744073709551615, 1, 1]",
        )
        .replace("subvolumes = [3, 3, 4]", "subvolumes = [1, 1, 1]");
    let file: ScenarioFile = toml::from_str(&text).unwrap();
    let checked = std::panic::catch_unwind(|| file.study.into_study().validate());
    assert!(
        matches!(checked, Ok(Err(_))),
        "validate must refuse, not panic or accept"
    );
}
