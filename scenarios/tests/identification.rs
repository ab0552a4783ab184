//! The identification rerun (issue 17, point 2) at CI size: the scan table, the pooled fit
//! and the medoid come out of `scenarios/identification.toml` from nothing, and the fit is
//! the stated rule applied to the medians it reports. The full-size figures are in
//! docs/fidelity.md (`scripts/identify.sh`).

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

mod common;

#[test]
fn the_identification_reruns_its_scan_fit_and_medoid() {
    let tmp = tempfile::tempdir().unwrap();
    let r = common::run_ci("identification.toml", tmp.path());
    let m = |k: &str| {
        r.trials
            .value(0, k)
            .unwrap_or_else(|| panic!("no {k} in {:?}", r.trials.names))
    };
    // The rule: scale the fit's 0.28 px by exp(mean log(thesis / median)) over both figures.
    let (fre, robot) = (m("id_fit_fre36_median_mm"), m("id_fit_robot_fre_median_mm"));
    let scale = (((0.219 / fre).ln() + (0.350 / robot).ln()) / 2.0).exp();
    assert!((m("id_fitted_rms_px") - 0.28 * scale).abs() < 1e-12);
    assert_eq!(m("id_fitted_correlation_px"), 45.0);
    assert!([1.0, 2.0].contains(&m("id_medoid_lens_set")));
    let scan = std::fs::read_to_string(tmp.path().join("trial0/identification_scan.csv")).unwrap();
    let mut lines = scan.lines();
    assert_eq!(
        lines.next().unwrap(),
        "rms_px,correlation_px,sets,fixed_fre36_mm,fixed_tre18_mm,robot_fre_mm,compensated_fre_mm,pivot_rms_mm"
    );
    assert_eq!(lines.count(), 2, "the two CI rows");
    assert!(
        tmp.path()
            .join("trial0/identification_medoid.csv")
            .is_file()
    );
}
