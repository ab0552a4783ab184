//! The full thesis run (`thesis.toml`, full size, the main job's seed) against the thesis:
//! the figures the twin reproduces must stay in the thesis' bands, and where the thesis is
//! inconsistent (thesis §7.1, docs/lab.md) the twin must give the physically expected value. The
//! figures still outside their bands (docs/fidelity.md) are not asserted here: those gaps
//! are open, not hidden.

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
