//! The full thesis run (`thesis.toml`, full size, the main job's seed) against the thesis:
//! the figures the twin reproduces must stay in the thesis' bands, and where the thesis is
//! inconsistent (thesis §7.1, docs/lab.md) the twin must give the physically expected value. The
//! figures still outside their bands (docs/fidelity.md) are not asserted as points: those
//! gaps are open, not hidden; the last test judges the predicted ones as intervals over the
//! unsourced parameters, pinning each miss as measured.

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

fn metric(r: &RunReport, key: &str) -> f64 {
    r.trials
        .value(0, key)
        .unwrap_or_else(|| panic!("no metric {key}"))
}

#[test]
fn the_full_thesis_run_lands_where_the_twin_reproduces_the_lab() {
    let r = thesis();
    for f in &r.figures {
        eprintln!(
            "{:28} thesis [{:.5}, {:.5}] twin {:.5} {}",
            f.key,
            f.thesis[0],
            f.thesis[1],
            f.twin,
            if f.within { "in" } else { "OUT" }
        );
    }
    let figure = |key: &str| r.figure(key).unwrap_or_else(|| panic!("no figure {key}"));
    // Spin residuals (Table 6.4; the A6 one identified the centroid noise, the hand one is a
    // prediction), the mock-up verification (Table 6.6: FRE₃₆ took part in identifying the
    // lenses' residual distortion, TRE₁₈ is a prediction), the compensated robot FRE (§7.1, a
    // prediction), the effective apparatus length (§7.1) and the navigation to the four
    // corner fiducials (§8: within the few mm the breakable tip is designed for).
    for key in [
        "spin_rms_hand_mm",
        "spin_rms_robot_mm",
        "fixed_fre36_mm",
        "fixed_tre18_mm",
        "compensated_fre_mm",
        "effective_length_error_mm",
        "navigation_tip_error_mm",
    ] {
        let f = figure(key);
        assert!(f.within, "{key}: twin {} outside {:?}", f.twin, f.thesis);
    }
    // The thesis' 1.945 mm for the caliper length with ±π/36 angles is inconsistent with
    // its own procedure: the 3.844 mm length error alone gives the noise-free geometric FRE,
    // and the twin's other errors (those left after compensation) add in quadrature. Both
    // are computed on the same grid; 5 % covers their weak correlation through the angles.
    let angles = figure("robot_angles_fre_mm").twin;
    let geometric = metric(&r, "robot_angles_fre_geometric_mm");
    let rest = metric(&r, "compensated_fre_mm");
    let expected = (geometric * geometric + rest * rest).sqrt();
    assert!(
        (angles - expected).abs() < 0.05 * expected,
        "angles FRE {angles} mm, expected {expected} mm (geometric {geometric}, rest {rest})"
    );
    assert!((0.4..0.7).contains(&geometric), "{geometric}");
}

/// The lab is one draw of lenses, and the identification of their residual distortion
/// (params.toml `[lenses]`) rests on medians over 36 lens sets. On 12 lens sets the
/// identification never saw, the thesis' band of each accuracy figure — the two that
/// identified the field (fixed FRE₃₆, robot FRE), the ones it predicts (TRE₁₈, compensated
/// FRE) — and of the spin residuals must meet the middle half of the lens sets: the lab is
/// then a typical member of the twin's ensemble. (A median of 12 lens sets scatters by
/// ~10 %, as much as the thesis' bands are wide, so it is not held to the band itself.)
#[test]
fn on_other_lens_sets_the_thesis_lab_is_a_typical_twin_lab() {
    let runs: Vec<RunReport> = (201..213).map(thesis_with_lenses).collect();
    for key in [
        "fixed_fre36_mm",
        "robot_fre_mm",
        "fixed_tre18_mm",
        "compensated_fre_mm",
        "spin_rms_hand_mm",
        "spin_rms_robot_mm",
    ] {
        let mut v: Vec<f64> = runs.iter().map(|r| r.figure(key).unwrap().twin).collect();
        v.sort_by(f64::total_cmp);
        let band = runs[0]
            .figures
            .iter()
            .find(|f| f.key == key)
            .unwrap()
            .thesis;
        let (q1, q3) = (v[v.len() / 4], v[v.len() - 1 - v.len() / 4]);
        eprintln!(
            "{key:24} middle half [{q1:.4}, {q3:.4}] of {v:.3?}, thesis [{:.4}, {:.4}]",
            band[0], band[1]
        );
        assert!(
            q1 <= band[1] && band[0] <= q3,
            "{key}: middle half [{q1}, {q3}] misses {band:?}"
        );
    }
}

/// Intervals, not points (issue 17, point 5): the first 16 draws of
/// `parameter_intervals.toml` (the unsourced parameters drawn from `priors.toml`, the full
/// thesis suite on each, the documented run's seed and trial seeds, so these are its trials
/// 0–15). Only the `predicted` figures are judged, by whether their 5–95 % interval over the
/// draws meets the thesis' band; fitted and tied figures are reported, not validated. Where a
/// predicted figure's interval misses, the miss is asserted as measured (a gap, pinned: a
/// change of model or priors that closes it has to turn the assertion round; docs/fidelity.md,
/// "Intervals over unsourced parameters").
#[test]
fn the_predicted_figures_intervals_over_the_unsourced_parameters_against_the_thesis_bands() {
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
            "{key:24} 5-95 % [{:.5}, {:.5}] min-max [{:.5}, {:.5}] thesis {:?} {} gap {:+.5}",
            i.p5, i.p95, i.min, i.max, f.thesis, f.basis, i.gap
        );
        assert_eq!(i.n, 16);
        (f.basis.kind(), i)
    };
    for key in ["spin_rms_hand_mm", "mobile_fre36_mm"] {
        let (basis, i) = interval(key);
        assert_eq!(basis, "predicted");
        assert!(
            i.overlaps,
            "{key}: 5-95 % [{}, {}] misses the band",
            i.p5, i.p95
        );
    }
    // The pivot residual: even over levers of 50-130 mm and cones of 15-40°, the 5-95 %
    // interval starts above the band (measured: by 0.013 mm over these 16 draws; its lowest
    // draw, 0.090 mm, is inside).
    let (basis, pivot) = interval("pivot_rms_mm");
    assert_eq!(basis, "predicted");
    assert!(
        !pivot.overlaps && (0.0..0.03).contains(&pivot.gap),
        "{pivot:?}"
    );
    // The angles FRE: the thesis' 1.945 mm contradicts its own geometry (docs/lab.md); no
    // draw comes near it (measured: 0.98 mm below the band).
    let (basis, angles) = interval("robot_angles_fre_mm");
    assert_eq!(basis, "predicted");
    assert!(
        !angles.overlaps && (-1.1..-0.85).contains(&angles.gap),
        "{angles:?}"
    );
    // Fitted and tied figures carry intervals too, but are not judged here.
    for key in [
        "fixed_fre36_mm",
        "robot_fre_mm",
        "fixed_tre18_mm",
        "spin_rms_robot_mm",
    ] {
        let (basis, _) = interval(key);
        assert_ne!(basis, "predicted", "{key}");
    }
}
