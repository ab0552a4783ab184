//! The crate arrows of docs/architecture.md that a change could break unseen: the
//! navigation service, which drives a real robot, links no simulator (issue 30): neither
//! navtwin-sim nor navtwin-lab, nor the physics engine rapier3d nor parry3d, in its normal
//! dependencies, however deep (what `cargo tree -e normal -p navtwin-nav` shows).
//!
//! Read from the manifests and the lock file, as cargo resolves them: a workspace crate's
//! normal dependencies are its `[dependencies]` table (its dev-dependencies are not linked
//! into it), a registry crate's are its entry's `dependencies` in Cargo.lock (the lock file
//! holds no dev-dependencies of registry crates; it may hold a dependency of a feature the
//! service does not turn on, so the set read is at least the linked one). No network, no
//! subprocess: it holds on a fresh clone offline.

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::expect_used)]

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn workspace() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn table(path: &Path) -> toml::Table {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .parse()
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Every package's normal dependencies, by name: the workspace members' from their
/// manifests, the others' from Cargo.lock.
fn normal_dependencies() -> BTreeMap<String, BTreeSet<String>> {
    let root = workspace();
    let mut deps: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let lock = table(&root.join("Cargo.lock"));
    for package in lock["package"].as_array().expect("[[package]]") {
        let name = package["name"].as_str().expect("name").to_owned();
        let of = package
            .get("dependencies")
            .and_then(toml::Value::as_array)
            .into_iter()
            .flatten()
            .filter_map(toml::Value::as_str)
            // "name" or "name version" when two versions are locked.
            .map(|d| d.split(' ').next().unwrap_or(d).to_owned());
        deps.entry(name).or_default().extend(of);
    }
    let members = table(&root.join("Cargo.toml"))["workspace"]["members"]
        .as_array()
        .expect("workspace.members")
        .iter()
        .filter_map(toml::Value::as_str)
        .map(|m| root.join(m))
        .chain([root.clone()])
        .collect::<Vec<_>>();
    for dir in members {
        let manifest = table(&dir.join("Cargo.toml"));
        let name = manifest["package"]["name"].as_str().expect("package.name");
        let normal = manifest
            .get("dependencies")
            .and_then(toml::Value::as_table)
            .map(|t| t.keys().cloned().collect())
            .unwrap_or_default();
        deps.insert(name.to_owned(), normal);
    }
    deps
}

/// `root` and everything it links, by name.
fn linked(root: &str) -> BTreeSet<String> {
    let deps = normal_dependencies();
    let mut seen = BTreeSet::new();
    let mut todo = vec![root.to_owned()];
    while let Some(p) = todo.pop() {
        if seen.insert(p.clone()) {
            todo.extend(deps.get(&p).into_iter().flatten().cloned());
        }
    }
    seen
}

#[test]
fn the_navigation_service_links_no_simulator() {
    let tree = linked("navtwin-nav");
    // The walk reaches what the service does link (a check that it walks at all).
    for wanted in [
        "navtwin-core",
        "navtwin-model",
        "navtwin-devices",
        "nalgebra",
    ] {
        assert!(
            tree.contains(wanted),
            "navtwin-nav should link {wanted}: {tree:?}"
        );
    }
    let simulators: Vec<_> = ["navtwin-sim", "navtwin-lab", "rapier3d", "parry3d"]
        .into_iter()
        .filter(|s| tree.contains(*s))
        .collect();
    assert!(
        simulators.is_empty(),
        "navtwin-nav links {simulators:?} (cargo tree -e normal -p navtwin-nav -i <name> shows the way)"
    );
    // …while the lab, which provides the simulated devices, does link them.
    let lab = linked("navtwin-lab");
    assert!(
        lab.contains("navtwin-sim") && lab.contains("navtwin-nav"),
        "{lab:?}"
    );
}

#[test]
fn the_testkit_is_a_dev_dependency_only() {
    let deps = normal_dependencies();
    let users: Vec<_> = deps
        .iter()
        .filter(|(_, d)| d.contains("navtwin-testkit"))
        .map(|(name, _)| name.as_str())
        .collect();
    assert!(
        users.is_empty(),
        "{users:?} depend on navtwin-testkit in [dependencies]: it is test support, for [dev-dependencies]"
    );
    // Of the workspace it depends on core alone, so that the unit tests of devices and nav
    // can use it (a unit test's crate seen twice, through the testkit, has other types).
    let workspace: Vec<_> = deps["navtwin-testkit"]
        .iter()
        .filter(|d| d.starts_with("navtwin"))
        .collect();
    assert_eq!(workspace, ["navtwin-core"]);
}
