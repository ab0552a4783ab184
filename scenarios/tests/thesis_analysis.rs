//! The thesis script's analysis as an option (issue 17, point 6) at CI size: both ways run
//! on the same touches, the differences are reported, and the script's rules hold as
//! written (points2remove deletes columns first, best_sorted[:N] registers the N
//! best-fitting fiducials, the fixed half is the script's 18 columns).

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

use navtwin_scenarios::studies::thesis_analysis::SCRIPT_FIXED_HALF;
use navtwin_scenarios::{RunOptions, RunReport, Size, run_scenario};
use std::path::{Path, PathBuf};

fn dir() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn run(path: &Path, out: Option<PathBuf>) -> navtwin_scenarios::Result<RunReport> {
    run_scenario(
        path,
        &RunOptions {
            out,
            size: Size::Ci,
            ..RunOptions::default()
        },
    )
}

fn metric(r: &RunReport, k: &str) -> f64 {
    r.trials
        .value(0, k)
        .unwrap_or_else(|| panic!("no {k} in {:?}", r.trials.names))
}

/// A copy of thesis_analysis.toml (with its base scenario and parameters) edited by `edit`.
fn edited(tmp: &Path, edit: impl Fn(String) -> String) -> PathBuf {
    for f in ["fixed_mockup.toml", "params.toml"] {
        std::fs::copy(dir().join(f), tmp.join(f)).unwrap();
    }
    let text = std::fs::read_to_string(dir().join("thesis_analysis.toml")).unwrap();
    let path = tmp.join("thesis_analysis.toml");
    std::fs::write(&path, edit(text)).unwrap();
    path
}

#[test]
fn the_script_and_the_twin_analyse_the_same_touches_and_the_differences_are_reported() {
    let tmp = tempfile::tempdir().unwrap();
    let r = run(
        &dir().join("thesis_analysis.toml"),
        Some(tmp.path().to_owned()),
    )
    .unwrap();
    assert_eq!(SCRIPT_FIXED_HALF.len(), 18);
    // As the thesis prints it, points2remove is empty: nothing changes.
    assert_eq!(metric(&r, "ta_removed"), 0.0);
    assert_eq!(
        metric(&r, "ta_after_removal_fre_mm"),
        metric(&r, "ta_fre36_mm")
    );
    // best_sorted[:35] leaves out the worst-fitting fiducial: the 35 fit better than a
    // random 35 and the one left out is worse than a random one.
    assert!(metric(&r, "ta_best35_minus_random_fre_mm") < 0.0);
    assert!(metric(&r, "ta_best35_minus_random_tre_rest_mm") > 0.0);
    for k in [
        "ta_random_tre18_mm",
        "ta_fixed_tre18_mm",
        "ta_best35_tre_rest_mm",
        "ta_random35_tre_rest_mm",
    ] {
        assert!((0.02..2.0).contains(&metric(&r, k)), "{k}");
    }
    let d = tmp.path().join("trial0");
    for f in [
        "thesis_analysis.csv",
        "thesis_analysis_lens_sets.csv",
        "thesis_analysis.svg",
    ] {
        assert!(d.join(f).is_file(), "{f}");
    }
    let report = std::fs::read_to_string(tmp.path().join("report.md")).unwrap();
    assert!(report.contains("best_sorted[:35] FRE"));
}

#[test]
fn points2remove_deletes_columns_before_everything_else() {
    let tmp = tempfile::tempdir().unwrap();
    // The script's fixed half names column 35, so with a column deleted it no longer fits:
    // refused, not silently shifted.
    let refused = edited(tmp.path(), |t| {
        t.replace("points2remove = []", "points2remove = [5]")
    });
    assert!(run(&refused, None).is_err());
    let path = edited(tmp.path(), |t| {
        t.replace("best = 35", "best = 30").replace(
            "points2remove = []",
            "points2remove = [5, 30]\nfixed_half = [0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30, 32, 33]",
        )
    });
    let r = run(&path, None).unwrap();
    assert_eq!(metric(&r, "ta_removed"), 2.0);
    let (after, all) = (
        metric(&r, "ta_after_removal_fre_mm"),
        metric(&r, "ta_fre36_mm"),
    );
    assert!(after != all && after > 0.0, "{after} {all}");
}
