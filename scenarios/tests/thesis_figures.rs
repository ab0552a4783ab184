//! The full thesis run (`thesis.toml`, full size, the main job's seed) against the thesis
//! (issue 29.7: tests that can fail). Only the figures the twin *claims* are asserted against
//! the thesis' bands: the `predicted` ones (docs/fidelity.md, "Which parameter came from which
//! figure"). A fitted or tied figure lands where the fit put it, so its point is not a test
//! and is not asserted; the fitted figures are tested on lens sets no choice ever saw (the
//! held-out check). Every miss is pinned as a measured gap with its sign (`gap`): a change of
//! model that closes or widens it has to turn the assertion round. Where the thesis is
//! inconsistent (thesis §7.1, docs/lab.md) the twin must give the physically expected value.
//! The pivot and spin figures are SlicerIGT's statistics of 2016–2022 (core's
//! `slicerigt_2021`), as Tables 6.4–6.5 print them.

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

use navtwin_scenarios::{RunOptions, RunReport, run_scenario};
use std::path::Path;

fn scenarios_dir() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn thesis() -> RunReport {
    run_scenario(&scenarios_dir().join("thesis.toml"), &RunOptions::default()).unwrap()
}

/// The full thesis run on a copy of the scenario files whose parameter set draws lens set
/// `seed` instead of the lab's.
fn thesis_with_lenses(seed: u64) -> RunReport {
    let dir = tempfile::tempdir().unwrap();
    for entry in std::fs::read_dir(scenarios_dir()).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml")
            && path.file_name() != Some("Cargo.toml".as_ref())
        {
            std::fs::copy(&path, dir.path().join(path.file_name().unwrap())).unwrap();
        }
    }
    let file = dir.path().join("params.toml");
    let mut params: toml::Table = std::fs::read_to_string(&file).unwrap().parse().unwrap();
    params["lenses"].as_table_mut().unwrap()["seed"] = toml::Value::Integer(seed as i64);
    std::fs::write(&file, toml::to_string(&params).unwrap()).unwrap();
    run_scenario(&dir.path().join("thesis.toml"), &RunOptions::default()).unwrap()
}

use std::ops::Range;

/// The nominal run's predicted misses, pinned as measured on 2026-12-21 (seed 2021, full
/// size): the pivot (SlicerIGT's PivotRMSE 0.15233 mm) +0.0580 mm above its band, the mobile
/// mock-up +0.3518 mm above, the angles FRE −0.9994 mm below. The ranges allow about ten
/// times the pivot's MC error over its ten trials (0.0009 mm), not a change of sign.
const PIVOT_PIN: Range<f64> = 0.050..0.066;
const MOBILE_PIN: Range<f64> = 0.32..0.39;
const ANGLES_PIN: Range<f64> = -1.05..-0.95;

/// The held-out figures whose median is in the thesis' band (measured on 2026-12-21, the first
/// run on these lens sets: all six are — FRE₃₆ 0.2220, robot FRE 0.3664, TRE₁₈ 0.2376,
/// compensated 0.3802 mm, spin by hand 4.42·10⁻³, on A6 2.61·10⁻³), and the misses, pinned
/// (none).
const HELD_OUT_IN: [&str; 6] = [
    "fixed_fre36_mm",
    "robot_fre_mm",
    "fixed_tre18_mm",
    "compensated_fre_mm",
    "spin_rms_hand_mm",
    "spin_rms_robot_mm",
];
const HELD_OUT_MISSES: [(&str, Range<f64>); 0] = [];

/// The predicted figures whose median over the 16 draws misses the band, pinned as measured
/// on 2026-12-21: the pivot (SlicerIGT's PivotRMSE; median 0.1009 mm) +0.0066 mm above, the
/// mobile mock-up (0.399 mm) +0.091 mm above, the angles FRE (0.623 mm) −1.030 mm below. (The
/// spin by hand's median, 3.32·10⁻³, is in its band.)
const INTERVAL_MISSES: [(&str, Range<f64>); 3] = [
    ("pivot_rms_mm", 0.004..0.010),
    ("mobile_fre36_mm", 0.07..0.11),
    ("robot_angles_fre_mm", -1.10..-0.95),
];

fn metric(r: &RunReport, key: &str) -> f64 {
    r.trials
        .value(0, key)
        .unwrap_or_else(|| panic!("no metric {key}"))
}

/// The signed distance of `v` from `band`: 0 inside, `v − hi` (> 0) above, `v − lo` (< 0)
/// below.
fn gap(v: f64, band: [f64; 2]) -> f64 {
    if v > band[1] {
        v - band[1]
    } else if v < band[0] {
        v - band[0]
    } else {
        0.0
    }
}

/// Asserts a measured miss: the gap of `v` from `band` lies in `pinned` (a range of one sign).
fn assert_pinned_miss(key: &str, v: f64, band: [f64; 2], pinned: std::ops::Range<f64>) {
    let g = gap(v, band);
    assert!(
        pinned.start < pinned.end && (pinned.start >= 0.0 || pinned.end <= 0.0),
        "{key}: a pin is a range of one sign"
    );
    assert!(
        g != 0.0 && pinned.contains(&g),
        "{key}: {v} against {band:?}, gap {g:+} outside the pinned {pinned:?}"
    );
}

#[test]
fn the_full_thesis_run_against_the_thesis_where_the_twin_claims_a_figure() {
    let r = thesis();
    for f in &r.figures {
        eprintln!(
            "{:28} thesis [{:.5}, {:.5}] twin {:.5} {:5} gap {:+.5} {}",
            f.key,
            f.thesis[0],
            f.thesis[1],
            f.twin,
            if f.within { "in" } else { "OUT" },
            gap(f.twin, f.thesis),
            f.basis
        );
    }
    let figure = |key: &str| r.figure(key).unwrap_or_else(|| panic!("no figure {key}"));
    // Predicted, and in its band: the spin by hand (SlicerIGT's SpinRMSE, Table 6.4).
    let f = figure("spin_rms_hand_mm");
    assert_eq!(f.basis.kind(), "predicted");
    assert!(
        f.within,
        "spin by hand: twin {} outside {:?}",
        f.twin, f.thesis
    );
    // Predicted, and missed: pinned as measured (seed 2021, full size).
    for (key, pinned) in [
        // SlicerIGT's PivotRMSE (Table 6.5): measured 0.058 mm above the band.
        ("pivot_rms_mm", PIVOT_PIN),
        // Blob merges between the pointer and Mi (docs/fidelity.md): measured 0.352 mm above.
        ("mobile_fre36_mm", MOBILE_PIN),
    ] {
        let f = figure(key);
        assert_eq!(f.basis.kind(), "predicted", "{key}");
        assert_pinned_miss(key, f.twin, f.thesis, pinned);
    }
    // The thesis' 1.945 mm for the caliper length with ±π/36 angles is inconsistent with
    // its own procedure: the 3.844 mm length error alone gives the noise-free geometric FRE,
    // and the twin's other errors (those left after compensation) add in quadrature. Both
    // are computed on the same grid; 5 % covers their weak correlation through the angles.
    // The miss is pinned too (measured 0.999 mm below the band).
    let f = figure("robot_angles_fre_mm");
    assert_eq!(f.basis.kind(), "predicted");
    assert_pinned_miss("robot_angles_fre_mm", f.twin, f.thesis, ANGLES_PIN);
    let angles = f.twin;
    let geometric = metric(&r, "robot_angles_fre_geometric_mm");
    let rest = metric(&r, "compensated_fre_mm");
    let expected = (geometric * geometric + rest * rest).sqrt();
    assert!(
        (angles - expected).abs() < 0.05 * expected,
        "angles FRE {angles} mm, expected {expected} mm (geometric {geometric}, rest {rest})"
    );
    assert!((0.4..0.7).contains(&geometric), "{geometric}");
    // The twin's own bands (the thesis gives none): the apparatus-length compensation finds
    // the true length within 0.1 mm (§7.1), navigation to the four corner fiducials errs by
    // less than the breakable tip's 2 mm (§8).
    for key in ["effective_length_error_mm", "navigation_tip_error_mm"] {
        let f = figure(key);
        assert_eq!(f.basis.kind(), "twin band", "{key}");
        assert!(f.within, "{key}: twin {} outside {:?}", f.twin, f.thesis);
    }
    // The pivot figure is SlicerIGT's statistic, and navtwin's mean distance stays beside it.
    let (rmse, mean_d, rms_d) = (
        metric(&r, "pivot_rms_mm"),
        metric(&r, "pivot_mean_distance_mm"),
        metric(&r, "pivot_rms_distance_mm"),
    );
    assert!(rmse < mean_d && mean_d <= rms_d, "{rmse} {mean_d} {rms_d}");
    // Fitted and tied figures are printed above, not asserted: they are where the fit put
    // them (the held-out check below tests the fit on lens sets it never saw).
}

/// Lens sets for the held-out check, **chosen on 2026-12-21 (issue 29.2) before any run with
/// them**: no identification, choice or test of the twin has used them (the identification
/// used 1–24 and 101–112, the medoid 1–24, the former held-out check 201–212, the priors of
/// `parameter_intervals` 1000–1999, the rival models 1–12).
const HELD_OUT_LENS_SETS: std::ops::Range<u64> = 4001..4013;

/// The lab is one draw of lenses, and the identification of their residual distortion
/// (params.toml `[lenses]`) rests on medians over 36 lens sets. Strict form (issue 29.2; the
/// check's first form, before d2f1dc7 weakened it to "the band meets the middle half" in the
/// minute its lens sets changed, asked this of the two identifying figures): on the 12
/// held-out lens sets, the **median** of each figure the lens field decides — the two that
/// identified it (fixed FRE₃₆, robot FRE), the two tied to them (TRE₁₈, compensated FRE) —
/// and of the spin residuals (A6 fitted on the lab's set, by hand predicted) must lie in the
/// thesis' band. Its result is reported in docs/fidelity.md whatever it is; a miss is pinned as
/// measured, with its sign, not weakened.
#[test]
fn on_lens_sets_no_choice_saw_the_medians_lie_in_the_thesis_bands() {
    let runs: Vec<RunReport> = HELD_OUT_LENS_SETS.map(thesis_with_lenses).collect();
    let median = |key: &str| {
        let mut v: Vec<f64> = runs.iter().map(|r| r.figure(key).unwrap().twin).collect();
        v.sort_by(f64::total_cmp);
        let m = 0.5 * (v[v.len() / 2 - 1] + v[v.len() / 2]);
        let band = runs[0].figure(key).unwrap().thesis;
        eprintln!(
            "{key:24} median {m:.5} (gap {:+.5}) of {v:.4?}, thesis [{:.5}, {:.5}]",
            gap(m, band),
            band[0],
            band[1]
        );
        (m, band)
    };
    let inside: Vec<_> = HELD_OUT_IN.iter().map(|&k| (k, median(k))).collect();
    let misses: Vec<_> = HELD_OUT_MISSES
        .iter()
        .map(|(k, pinned)| (*k, median(k), pinned.clone()))
        .collect();
    for (key, (m, band)) in inside {
        assert!(
            (band[0]..=band[1]).contains(&m),
            "{key}: held-out median {m} outside {band:?}"
        );
    }
    for (key, (m, band), pinned) in misses {
        assert_pinned_miss(key, m, band, pinned);
    }
}

/// Intervals, not points (issue 17, point 5): the first 16 draws of
/// `parameter_intervals.toml` (the unsourced parameters drawn from `priors.toml`, the full
/// thesis suite on each, the documented run's seed and trial seeds, so these are its trials
/// 0–15). Only the `predicted` figures are judged. Issue 29.7: "the 5–95 % interval overlaps
/// the band" is dropped — over broad priors it is hard to fail — and each predicted figure's
/// **median over the draws** is held to the band instead: in it where the twin claims the
/// figure, a miss pinned as measured with its sign (docs/fidelity.md, "Intervals over
/// unsourced parameters").
#[test]
fn the_predicted_figures_over_the_unsourced_parameters_against_the_thesis_bands() {
    let r = run_scenario(
        &scenarios_dir().join("parameter_intervals.toml"),
        &RunOptions {
            trials: 16,
            ..RunOptions::default()
        },
    )
    .unwrap();
    let interval = |key: &str| {
        let f = r.figure(key).unwrap_or_else(|| panic!("no figure {key}"));
        let i = f
            .interval
            .clone()
            .unwrap_or_else(|| panic!("{key}: no interval"));
        eprintln!(
            "{key:24} median {:.5} (gap {:+.5}) 5-95 % [{:.5}, {:.5}] min-max [{:.5}, {:.5}] thesis {:?} {}",
            i.p50,
            gap(i.p50, f.thesis),
            i.p5,
            i.p95,
            i.min,
            i.max,
            f.thesis,
            f.basis
        );
        assert_eq!(i.n, 16);
        assert_eq!(f.basis.kind(), "predicted", "{key}");
        (f.thesis, i)
    };
    let (band, spin) = interval("spin_rms_hand_mm");
    let misses: Vec<_> = INTERVAL_MISSES
        .iter()
        .map(|(k, pinned)| (*k, interval(k), pinned.clone()))
        .collect();
    // The spin by hand: the median draw is in the band.
    assert!(
        (band[0]..=band[1]).contains(&spin.p50),
        "spin by hand: median {} outside {band:?}",
        spin.p50
    );
    for (key, (band, i), pinned) in misses {
        assert_pinned_miss(key, i.p50, band, pinned);
    }
}
