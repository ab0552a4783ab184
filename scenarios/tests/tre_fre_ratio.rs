//! The TRE/FRE ratio study (issue 17, point 7) at CI size: it reports the twin, FWM, the
//! independent-error Monte Carlo, the shuffled twin and the thesis, writes its table and
//! plots, and its theory side agrees with itself. Where the twin lands against the thesis
//! is a reported result (docs/fidelity.md), not asserted.

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

use navtwin_scenarios::studies::tre_fre_ratio::thesis_ratios;

mod common;

#[test]
fn the_ratio_study_reports_twin_theory_and_thesis_side_by_side() {
    let tmp = tempfile::tempdir().unwrap();
    let r = common::run_ci("tre_fre_ratio.toml", tmp.path());
    let m = |k: &str| {
        r.trials
            .value(0, k)
            .unwrap_or_else(|| panic!("no {k} in {:?}", r.trials.names))
    };
    let (t36, t18) = thesis_ratios();
    // Table 6.6: mean TRE18 0.2463 mm over 15 halves, mean FRE36 0.2226, mean FRE18 0.2066.
    assert!((t36 - 1.1066).abs() < 1e-3, "{t36}");
    assert!((t18 - 1.1922).abs() < 1e-3, "{t18}");
    assert_eq!(m("ratio_tre18_fre36_thesis"), t36);
    for tag in ["tre18_fre36", "tre18_fre18"] {
        let fwm = m(&format!("ratio_{tag}_fwm"));
        let mc = m(&format!("ratio_{tag}_independent_mc"));
        // FWM with the held-out fiducial's own FLE against a Monte Carlo of exactly those
        // assumptions (400 draws at CI size: a few per cent of noise).
        assert!(
            (fwm / mc - 1.0).abs() < 0.04,
            "{tag}: FWM {fwm}, Monte Carlo {mc}"
        );
        assert!((1.0..1.3).contains(&fwm), "{tag}: {fwm}");
        for k in ["twin", "twin3_p10", "twin3_p90", "shuffled"] {
            let v = m(&format!("ratio_{tag}_{k}"));
            assert!((0.8..1.5).contains(&v), "{tag} {k}: {v}");
        }
        let q = m(&format!("ratio_{tag}_thesis_quantile"));
        assert!((0.0..=1.0).contains(&q));
    }
    let detail = tmp.path().join("trial0");
    for f in [
        "tre_fre_ratio.csv",
        "tre_fre_ratio_lens_sets.csv",
        "ratio_tre18_fre36.svg",
        "ratio_tre18_fre18.svg",
    ] {
        assert!(detail.join(f).is_file(), "{f}");
    }
    let rows = std::fs::read_to_string(detail.join("tre_fre_ratio_lens_sets.csv")).unwrap();
    assert_eq!(rows.lines().count(), 3, "header + the 2 CI lens sets");
    let report = std::fs::read_to_string(tmp.path().join("report.md")).unwrap();
    assert!(
        report.contains("tre_fre_ratio: TRE18/FRE36"),
        "the note is in the report"
    );
    assert!(
        report.contains("ratio_tre18_fre36.svg"),
        "the plot is in the report"
    );
}
