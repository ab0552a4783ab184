//! `scenarios/conditioned_intervals.toml` at CI size (issue 29.3): three draws, each with the
//! lens RMS and the centroid noise re-identified and the thesis suite run on it, reported as
//! predictive distributions. What the full run (200 draws) says is in docs/fidelity.md; here,
//! that every draw is identified or said not to be, that the identification's interpolation
//! is what the suite then measures, and that every estimate carries a bootstrap interval
//! around it.

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

use navtwin_scenarios::{RunOptions, Size, run_scenario};
use std::path::{Path, PathBuf};

fn scenario() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("conditioned_intervals.toml")
}

fn csv(dir: &Path, file: &str) -> Vec<std::collections::HashMap<String, String>> {
    let text = std::fs::read_to_string(dir.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_owned)
        .collect();
    lines
        .map(|l| {
            header
                .iter()
                .cloned()
                .zip(l.split(',').map(str::to_owned))
                .collect()
        })
        .collect()
}

fn f(row: &std::collections::HashMap<String, String>, key: &str) -> f64 {
    row[key].parse().unwrap_or_else(|e| panic!("{key}: {e}"))
}

#[test]
fn every_draw_is_re_identified_and_every_estimate_has_its_bootstrap_interval() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let opts = RunOptions {
        out: Some(out.clone()),
        trials: 1,
        size: Size::Ci,
        ..RunOptions::default()
    };
    run_scenario(&scenario(), &opts).unwrap();
    let trial = out.join("trial0");

    let draws = csv(&trial, "conditioned_draws.csv");
    assert_eq!(draws.len(), 3);
    for d in &draws {
        let l = f(d, "correlation_px");
        assert!((25.0..=65.0).contains(&l), "ℓ drawn in its range: {l}");
        let x = f(d, "mi_x_mm");
        assert!((-150.0..=-40.0).contains(&x), "Mi drawn in its range: {x}");
        // The joint RMS is searched in [0.5·0.2, 2·0.4] px.
        let rms = f(d, "rms_px");
        assert!((0.1..=0.8).contains(&rms), "{rms}");
        if d["identified"] == "1" {
            let sigma = f(d, "centroid_noise_px");
            assert!(sigma > 0.0, "{sigma}");
            // The suite runs with the seeds the interpolation's runs had, so FRE36 at the
            // identified RMS is the interpolated one up to the interpolation's error (the
            // cross-validation's runs agreed within 1.1 %; at CI size, one try, 10 %).
            let (run, interp) = (f(d, "fixed_fre36_mm"), f(d, "fre36_interpolated_mm"));
            assert!((run / interp - 1.0).abs() < 0.10, "{run} vs {interp}");
        } else {
            assert_eq!(d["kept"], "0");
            assert_eq!(d["spin_rms_hand_mm"], "NaN");
        }
    }

    let rows = csv(&trial, "conditioned_intervals.csv");
    // Two sets × (three conditions + four predicted figures).
    assert_eq!(rows.len(), 14);
    for r in rows.iter().filter(|r| f(r, "n") > 0.0) {
        for stat in ["thesis_percentile", "p5", "p50", "p95"] {
            let (v, lo, hi) = (
                f(r, stat),
                f(r, &format!("{stat}_lo")),
                f(r, &format!("{stat}_hi")),
            );
            assert!(
                lo <= v + 1e-12 && v <= hi + 1e-12,
                "{stat}: {lo} {v} {hi} in {r:?}"
            );
        }
        let p = f(r, "thesis_percentile");
        assert!((0.0..=1.0).contains(&p), "{p}");
    }
    let joint = csv(&trial, "conditioned_joint.csv");
    assert_eq!(joint.len(), 4);
    for j in joint.iter().filter(|j| f(j, "n") > 0.0) {
        let p = f(j, "probability");
        assert!((0.0..=1.0).contains(&p), "{p}");
        assert_eq!(p, f(j, "all_in_band") / f(j, "n"));
    }
}
