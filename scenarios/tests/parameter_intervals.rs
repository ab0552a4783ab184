//! `scenarios/parameter_intervals.toml` at CI size (issue 17, point 5): the draws of
//! `priors.toml` run through the runner's Monte Carlo machinery like any study — shards merge
//! into the single run byte for byte — and the run reports each thesis figure's interval over
//! the draws next to its band, judging only the `predicted` ones. What the intervals say at
//! full size is asserted in `thesis_figures.rs` and documented in docs/fidelity.md.

use navtwin_scenarios::{RunOptions, Shard, Size, merge, run_scenario};
use std::path::{Path, PathBuf};

fn scenario() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("parameter_intervals.toml")
}

fn opts(out: &Path, shard: Option<Shard>) -> RunOptions {
    RunOptions {
        out: Some(out.to_owned()),
        trials: 4,
        shard,
        size: Size::Ci,
        ..RunOptions::default()
    }
}

fn read(dir: &Path, file: &str) -> String {
    std::fs::read_to_string(dir.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"))
}

#[test]
fn draws_are_trials_that_shard_and_merge_and_every_figure_gets_its_interval() {
    let tmp = tempfile::tempdir().unwrap();
    let whole = tmp.path().join("whole");
    let r = run_scenario(&scenario(), &opts(&whole, None)).unwrap();
    let shards: Vec<PathBuf> = (0..2)
        .map(|i| {
            let d = tmp.path().join(format!("shard{i}"));
            run_scenario(&scenario(), &opts(&d, Some(Shard { index: i, count: 2 }))).unwrap();
            d
        })
        .collect();
    let merged = tmp.path().join("merged");
    merge(&shards, &merged).unwrap();
    for file in [
        "trials.csv",
        "summary.json",
        "report.md",
        "trial0/parameter_draw.csv",
    ] {
        assert_eq!(read(&whole, file), read(&merged, file), "{file}");
    }

    // Every thesis figure, with its interval over the 4 draws.
    assert_eq!(r.figures.len(), 12);
    let summary: serde_json::Value = serde_json::from_str(&read(&whole, "summary.json")).unwrap();
    for f in summary["figures"].as_array().unwrap() {
        let i = &f["interval"];
        assert_eq!(i["n"], 4, "{f}");
        let (lo, hi) = (i["p5"].as_f64().unwrap(), i["p95"].as_f64().unwrap());
        assert!(i["min"].as_f64().unwrap() <= lo && lo <= hi, "{f}");
        assert!(hi <= i["max"].as_f64().unwrap(), "{f}");
    }
    // The report judges the predicted figures only.
    let report = read(&whole, "report.md");
    assert!(report.contains("## Intervals over the trials"), "{report}");
    for f in &r.figures {
        let row = report
            .lines()
            .filter(|l| l.starts_with(&format!("| `{}` |", f.key)))
            .find(|l| l.contains("reported") || l.contains("overlaps") || l.contains("misses"))
            .unwrap_or_else(|| panic!("no interval row for {}", f.key));
        if f.basis.kind() == "predicted" {
            assert!(row.contains("overlaps") || row.contains("misses"), "{row}");
        } else {
            assert!(
                row.ends_with(&format!("reported ({}) |", f.basis.kind())),
                "{row}"
            );
        }
    }

    // The draws differ from trial to trial, lie in their ranges and are in trial 0's table.
    let draw = |trial: usize, key: &str| {
        r.trials
            .value(trial, &format!("prior.{key}"))
            .unwrap_or_else(|| panic!("no prior.{key}"))
    };
    for t in 0..4 {
        assert!((1100.0..=1800.0).contains(&draw(t, "rig.cameras.1.distance_mm")));
        assert!((50.0..=130.0).contains(&draw(t, "pointer.tip_distance_mm")));
        assert!((1000.0..=1999.0).contains(&draw(t, "lenses.seed")));
        assert!([4.75, 5.75, 6.35, 7.95].contains(&draw(t, "markers.sphere_radius_mm")));
    }
    assert_ne!(
        draw(0, "pointer.tip_distance_mm"),
        draw(1, "pointer.tip_distance_mm")
    );
    let table = read(&whole, "trial0/parameter_draw.csv");
    assert!(
        table.starts_with("key,dist,drawn,nominal,lo,hi\n"),
        "{table}"
    );
    assert!(
        table.contains("\npointer.tip_distance_mm,uniform,"),
        "{table}"
    );
    assert!(
        table.contains("\nmarkers.pointer_layout_mm,layout,"),
        "{table}"
    );
}

#[test]
fn a_priors_file_with_an_unknown_key_or_an_empty_range_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    for entry in std::fs::read_dir(dir).unwrap() {
        let p = entry.unwrap().path();
        if p.extension().is_some_and(|e| e == "toml") {
            std::fs::copy(&p, tmp.path().join(p.file_name().unwrap())).unwrap();
        }
    }
    let run = |priors: &str| {
        std::fs::write(tmp.path().join("priors.toml"), priors).unwrap();
        run_scenario(
            &tmp.path().join("parameter_intervals.toml"),
            &RunOptions {
                size: Size::Ci,
                ..RunOptions::default()
            },
        )
        .unwrap_err()
        .to_string()
    };
    let e = run("[[prior]]\nkey = \"hand.tremor_mmm\"\nlo = 0.01\nhi = 0.1\nsource = \"x\"\n");
    assert!(
        e.contains("hand.tremor_mmm") && e.contains("no such parameter"),
        "{e}"
    );
    let e = run("[[prior]]\nkey = \"hand.tremor_mm\"\nlo = 0.1\nhi = 0.01\nsource = \"x\"\n");
    assert!(e.contains("lo 0.1 > hi 0.01"), "{e}");
    let e = run("[[prior]]\nkey = \"hand.tremor_mm\"\nlo = nan\nhi = 0.1\nsource = \"x\"\n");
    assert!(e.contains("not finite"), "{e}");
}
