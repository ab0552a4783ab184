//! `scenarios/knock_detection.toml` at CI size: the mean-error watch raises no alarm on
//! intact sessions (its settings predict one false alarm in ~5·10⁵ frames per side, so
//! P(any in 6 × 500 frames) ≈ 1 %), and it does react to the largest knock, which moves Mi's
//! mean error by several of its standard deviations (0.12 → 0.26 mm on average at full
//! size, σ ≈ 0.035 mm). The closed loop (issue 27.4) raises no alarm on intact sessions
//! either (its change rule: P(|t₁₈| > 8) = 2.5·10⁻⁷ a frame; its 1 mm band against a chain
//! error of 0.35 mm 3-D RMS, 0.20 mm per axis: 1 mm is 4.9 σ, P ≈ 10⁻⁵ a session) and sees
//! a 0.2° knock, which moves the tool's mean residual from 0.35 to 1.76 mm on average at full
//! size against its 0.2 mm change rule. The detection curves themselves are measurements (docs/live.md), not pass marks.

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

mod common;

#[test]
fn the_watch_stays_quiet_when_intact_and_sees_a_large_knock() {
    let tmp = tempfile::tempdir().unwrap();
    let r = common::run_ci("knock_detection.toml", tmp.path());
    let metric = |k: &str| r.trials.value(0, k).unwrap_or_else(|| panic!("no {k}"));
    assert_eq!(metric("knock_0_false_alarm_pct"), 0.0);
    assert!(metric("knock_0p5_detected_pct") > 0.0);
    assert_eq!(metric("closed_loop_knock_0_false_alarm_pct"), 0.0);
    assert!(metric("closed_loop_knock_0p2_detected_pct") > 0.0);
    let table = std::fs::read_to_string(tmp.path().join("trial0/knock_detection.csv")).unwrap();
    assert_eq!(table.lines().count(), 11, "{table}");
    assert!(tmp.path().join("trial0/knock_detection.svg").exists());
}
