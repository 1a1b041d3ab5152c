//! The workspace's dependency rules, read from `cargo metadata`:
//!
//! - the process crates (`coordinator`, `worker`, `bench-agent`) depend on none of one
//!   another: they talk only over gRPC, and what they share lives in shared crates;
//! - `wing`, the domain, and `transferability`, the guided campaigns' model, depend on
//!   no crate of ours;
//! - only the CLI crate, which builds the one `flapfarm` binary, depends on all three
//!   process crates;
//! - the `dashboard` is a shared library: it depends on no process crate (it reads the
//!   store and calls bench-agents over gRPC), and no process crate depends on it (the
//!   CLI merges it into the coordinator's metrics port);
//! - `flapfarm-proto` holds wire types and conversions only: it depends on no process,
//!   store or transport crate;
//! - `rapier3d` is the crates.io package, not a patched copy (read from `Cargo.lock`).

use std::collections::{BTreeMap, BTreeSet};
use std::process::Command;

use serde_json::Value;

const PROCESSES: [&str; 3] = ["coordinator", "worker", "bench-agent"];

struct Workspace {
    /// Our crates and, for each, the crates of ours it depends on (normal and build
    /// dependencies: what its library and binaries are built from).
    deps: BTreeMap<String, BTreeSet<String>>,
}

/// `cargo metadata --no-deps`: the workspace's own packages and their declared
/// dependencies (no resolution, so no download).
fn metadata() -> Value {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args([
            "metadata",
            "--format-version",
            "1",
            "--no-deps",
            "--offline",
        ])
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .output()
        .expect("cargo metadata runs");
    assert!(
        out.status.success(),
        "cargo metadata failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("cargo metadata prints JSON")
}

fn workspace() -> Workspace {
    let m = metadata();
    let ours: BTreeSet<String> = m["packages"]
        .as_array()
        .expect("packages")
        .iter()
        .map(|p| p["name"].as_str().expect("name").to_string())
        .collect();
    let deps = m["packages"]
        .as_array()
        .expect("packages")
        .iter()
        .map(|p| {
            let name = p["name"].as_str().expect("name").to_string();
            let of_ours = p["dependencies"]
                .as_array()
                .expect("dependencies")
                .iter()
                .filter(|d| d["kind"].as_str() != Some("dev"))
                .filter_map(|d| d["name"].as_str())
                .filter(|d| ours.contains(*d))
                .map(str::to_string)
                .collect();
            (name, of_ours)
        })
        .collect();
    Workspace { deps }
}

/// Every crate of ours that `name` depends on, directly or not.
fn closure(ws: &Workspace, name: &str) -> BTreeSet<String> {
    let mut seen = BTreeSet::new();
    let mut todo = vec![name.to_string()];
    while let Some(n) = todo.pop() {
        for d in ws.deps.get(&n).into_iter().flatten() {
            if seen.insert(d.clone()) {
                todo.push(d.clone());
            }
        }
    }
    seen
}

#[test]
fn process_crates_depend_on_none_of_one_another() {
    let ws = workspace();
    for p in PROCESSES {
        assert!(ws.deps.contains_key(p), "no crate {p} in the workspace");
        let reaches = closure(&ws, p);
        for other in PROCESSES.iter().filter(|o| **o != p) {
            assert!(
                !reaches.contains(*other),
                "{p} depends on {other}: process crates talk only over gRPC"
            );
        }
    }
}

#[test]
fn the_domain_depends_on_no_crate_of_ours() {
    let ws = workspace();
    assert_eq!(ws.deps["wing"], BTreeSet::new(), "wing's dependencies");
    // The transferability model is numerics only, shared by the coordinator (which runs
    // the rounds) and the analysis (which reports them).
    assert_eq!(
        ws.deps["transferability"],
        BTreeSet::new(),
        "transferability's dependencies"
    );
}

#[test]
fn only_the_cli_depends_on_every_process_crate() {
    let ws = workspace();
    let bundlers: Vec<&String> = ws
        .deps
        .keys()
        .filter(|c| PROCESSES.iter().all(|p| ws.deps[*c].contains(*p)))
        .collect();
    assert_eq!(bundlers, vec!["flapfarm-cli"]);
}

#[test]
fn the_dashboard_is_shared_and_no_process_depends_on_it() {
    let ws = workspace();
    let reaches = closure(&ws, "dashboard");
    for p in PROCESSES {
        assert!(!reaches.contains(p), "dashboard depends on {p}");
        assert!(
            !closure(&ws, p).contains("dashboard"),
            "{p} depends on the dashboard: the CLI composes them"
        );
    }
}

#[test]
fn the_wire_crate_holds_no_process_store_or_transport_code() {
    let ws = workspace();
    let reaches = closure(&ws, "flapfarm-proto");
    assert_eq!(
        reaches,
        BTreeSet::from(["wing".to_string()]),
        "flapfarm-proto's crates"
    );
}

#[test]
fn rapier3d_is_the_published_crate() {
    let lock: toml::Table = toml::from_str(
        &std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../Cargo.lock"))
            .expect("Cargo.lock"),
    )
    .expect("Cargo.lock is TOML");
    let rapier: Vec<&toml::Value> = lock["package"]
        .as_array()
        .expect("packages")
        .iter()
        .filter(|p| p["name"].as_str() == Some("rapier3d"))
        .collect();
    assert!(!rapier.is_empty(), "rapier3d is not in Cargo.lock");
    for p in rapier {
        let source = p.get("source").and_then(toml::Value::as_str);
        assert_eq!(
            source,
            Some("registry+https://github.com/rust-lang/crates.io-index"),
            "rapier3d {} comes from {source:?}, not crates.io",
            p["version"]
        );
    }
}
