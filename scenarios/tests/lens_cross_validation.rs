//! Cross-validation of the lens field (issue 17, point 3): the CI-size smoke test of the
//! scan that `scenarios/lens_cross_validation.toml` runs by hand at full size (its figures
//! are in docs/fidelity.md). It checks the mechanics — an RMS is solved per correlation
//! length from one figure, the other figure is predicted there, and running that point
//! reproduces the interpolated prediction — not where the prediction lands.

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

mod common;

#[test]
fn one_figure_identifies_the_rms_per_length_and_the_other_is_predicted() {
    let tmp = tempfile::tempdir().unwrap();
    let r = common::run_ci("lens_cross_validation.toml", tmp.path());
    let m = |k: &str| {
        r.trials
            .value(0, k)
            .unwrap_or_else(|| panic!("no {k} in {:?}", r.trials.names))
    };
    for l in [35, 55] {
        let rms = m(&format!("cv_l{l}_rms_from_fre36_px"));
        assert!((0.05..1.0).contains(&rms), "ℓ {l}: {rms}");
        // The verification runs at the solved RMS: the interpolation f² = a + b·rms² must
        // reproduce the identifying figure's median on the same lens sets.
        let (cal, cal_r) = (
            m(&format!("cv_l{l}_robot_fre_predicted_mm")),
            m(&format!("cv_l{l}_robot_fre_verified_mm")),
        );
        assert!((cal / cal_r - 1.0).abs() < 0.05, "ℓ {l}: {cal} vs {cal_r}");
        let (f, f_r) = (
            m(&format!("cv_l{l}_fre36_predicted_mm")),
            m(&format!("cv_l{l}_fre36_verified_mm")),
        );
        assert!((f / f_r - 1.0).abs() < 0.05, "ℓ {l}: {f} vs {f_r}");
    }
    assert!(m("cv_robot_fre_from_fre36_min_mm") <= m("cv_robot_fre_from_fre36_max_mm"));
    let d = tmp.path().join("trial0");
    for f in [
        "lens_cross_validation.csv",
        "lens_cross_validation_grid.csv",
        "cv_robot_fre_from_fre36.svg",
        "cv_fre36_from_robot.svg",
    ] {
        assert!(d.join(f).is_file(), "{f}");
    }
}
