//! Monte Carlo mechanics: shards merge into the single run byte for byte, and the result
//! does not depend on the number of threads.

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

use navtwin_scenarios::{RunOptions, Shard, Size, merge, run_scenario};
use std::path::{Path, PathBuf};

fn scenario(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(name)
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_owned()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().to_string_lossy().into_owned();
                out.push((rel, std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

fn opts(out: &Path, trials: usize, shard: Option<Shard>) -> RunOptions {
    RunOptions {
        out: Some(out.to_owned()),
        seed: Some(11),
        trials,
        shard,
        size: Size::Ci,
        progress: false,
    }
}

#[test]
fn merged_shards_equal_the_single_run_byte_for_byte() {
    let tmp = tempfile::tempdir().unwrap();
    let path = scenario("fiducial_layout.toml");
    let whole = tmp.path().join("whole");
    run_scenario(&path, &opts(&whole, 5, None)).unwrap();
    // 3 shards of 5 trials: blocks of 1, 2, 2; given to merge out of order.
    let shard_dirs: Vec<PathBuf> = (0..3).map(|i| tmp.path().join(format!("s{i}"))).collect();
    for (i, d) in shard_dirs.iter().enumerate() {
        run_scenario(&path, &opts(d, 5, Some(Shard { index: i, count: 3 }))).unwrap();
    }
    let merged = tmp.path().join("merged");
    let order = [
        shard_dirs[2].clone(),
        shard_dirs[0].clone(),
        shard_dirs[1].clone(),
    ];
    merge(&order, &merged).unwrap();
    let (a, b) = (files(&whole), files(&merged));
    assert_eq!(
        a.iter().map(|f| &f.0).collect::<Vec<_>>(),
        b.iter().map(|f| &f.0).collect::<Vec<_>>()
    );
    for (fa, fb) in a.iter().zip(&b) {
        assert!(fa.1 == fb.1, "{} differs", fa.0);
    }
    // A missing shard is refused.
    assert!(merge(&shard_dirs[..2], &tmp.path().join("bad")).is_err());
}

#[test]
fn result_does_not_depend_on_the_thread_count() {
    let path = scenario("fiducial_layout.toml");
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            run_scenario(
                &path,
                &RunOptions {
                    trials: 4,
                    size: Size::Ci,
                    ..RunOptions::default()
                },
            )
            .unwrap()
        })
    };
    let (one, two) = (run(1), run(2));
    assert_eq!(one.trials, two.trials);
    assert_eq!(one.trials.records.len(), 4);
    // Different trials draw differently.
    assert_ne!(one.trials.records[0].values, one.trials.records[1].values);
}
