//! The dependency arrows of ARCHITECTURE.md, checked against `cargo metadata`: every crate of the
//! workspace sits on a layer, and each of its (normal and build) dependencies on another crate of
//! the workspace must sit on a lower one. A new crate, or an arrow that points back up, fails
//! here with the crates named. Also the rooms' walls: the trial core opens no device, probe-rs is
//! linked by the flashing crate alone, SQLite by the catalog alone, the web stack by the server.

use std::collections::{BTreeMap, BTreeSet};
use std::process::Command;

use serde_json::Value;

/// (crate, layer). Keep in step with the table in ARCHITECTURE.md.
const LAYERS: &[(&str, u8)] = &[
    ("hilrig-protocol", 0),
    ("plant-model", 0),
    ("hilrig-archive", 0),
    ("hilrig-stats", 0),
    ("rig-flash", 0),
    ("xtask", 0),
    ("hilrig-firmware-core", 1),
    ("hilrig-betaflight", 1),
    ("hilrig-calibrate", 1),
    ("firmware-virtual", 2),
    ("hilrig-board-sdk", 2),
    ("rig-core", 3),
    ("rig-host", 4),
    ("controller-template", 4),
    ("rig-catalog", 5),
    ("rig-fleet", 6),
    ("rig-server", 7),
    ("hilrig-tests", 8),
];

/// External crates only these workspace crates may depend on directly.
const ONLY: &[(&str, &[&str])] = &[
    ("probe-rs", &["rig-flash"]),
    ("rusqlite", &["rig-catalog"]),
    // The catalog runs on either backend; the fleet holds its own connections (TLS, leases).
    ("postgres", &["rig-catalog", "rig-fleet"]),
    ("axum", &["rig-server"]),
    ("tokio", &["rig-server", "rig-fleet"]),
    ("object_store", &["rig-fleet"]),
    ("foxglove", &["hilrig-archive", "rig-server"]),
];

/// Library crates of the rig, which return typed errors (thiserror); `anyhow` is for binaries.
const TYPED_ERRORS: &[&str] = &[
    "rig-core",
    "rig-host",
    "rig-catalog",
    "rig-fleet",
    "rig-flash",
    "firmware-virtual",
    "hilrig-betaflight",
];

/// What the I/O-free trial core must not depend on (devices, processes, sockets, async).
const CORE_FORBIDS: &[&str] = &[
    "serialport",
    "tokio-serial",
    "nix",
    "libc",
    "tokio",
    "axum",
    "rusqlite",
    "postgres",
    "probe-rs",
    "tempfile",
];

struct Package {
    name: String,
    /// (dependency, kind): kind is None for a normal dependency, "dev" or "build".
    deps: Vec<(String, Option<String>)>,
}

fn workspace() -> Vec<Package> {
    let out = Command::new(env!("CARGO"))
        .args([
            "metadata",
            "--format-version",
            "1",
            "--no-deps",
            "--offline",
        ])
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .output()
        .expect("running cargo metadata");
    assert!(
        out.status.success(),
        "cargo metadata failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).expect("cargo metadata's JSON");
    v["packages"]
        .as_array()
        .expect("packages")
        .iter()
        .map(|p| Package {
            name: p["name"].as_str().expect("name").to_string(),
            deps: p["dependencies"]
                .as_array()
                .expect("dependencies")
                .iter()
                .map(|d| {
                    (
                        d["name"].as_str().expect("dependency name").to_string(),
                        d["kind"].as_str().map(str::to_string),
                    )
                })
                .collect(),
        })
        .collect()
}

fn linked(p: &Package) -> impl Iterator<Item = &str> {
    p.deps
        .iter()
        .filter(|(_, kind)| kind.as_deref() != Some("dev"))
        .map(|(n, _)| n.as_str())
}

#[test]
fn every_dependency_arrow_points_down_a_layer() {
    let layer: BTreeMap<&str, u8> = LAYERS.iter().copied().collect();
    let packages = workspace();
    let ours: BTreeSet<&str> = packages.iter().map(|p| p.name.as_str()).collect();
    let unplaced: Vec<&str> = ours
        .iter()
        .copied()
        .filter(|n| !layer.contains_key(n))
        .collect();
    assert!(
        unplaced.is_empty(),
        "crates on no layer (add them to ARCHITECTURE.md and LAYERS): {unplaced:?}"
    );
    let mut back = Vec::new();
    for p in &packages {
        for dep in linked(p).filter(|d| ours.contains(d)) {
            if layer[dep] >= layer[p.name.as_str()] {
                back.push(format!(
                    "{} (layer {}) -> {dep} (layer {})",
                    p.name,
                    layer[p.name.as_str()],
                    layer[dep]
                ));
            }
        }
    }
    assert!(back.is_empty(), "arrows that point back up: {back:#?}");
}

#[test]
fn each_room_keeps_its_heavy_dependencies_to_itself() {
    let packages = workspace();
    let mut wrong = Vec::new();
    for (dep, allowed) in ONLY {
        for p in &packages {
            if linked(p).any(|d| d == *dep) && !allowed.contains(&p.name.as_str()) {
                wrong.push(format!(
                    "{} depends on {dep} (only {allowed:?} may)",
                    p.name
                ));
            }
        }
    }
    let core = packages
        .iter()
        .find(|p| p.name == "rig-core")
        .expect("rig-core in the workspace");
    for dep in linked(core) {
        if CORE_FORBIDS.contains(&dep) {
            wrong.push(format!(
                "rig-core depends on {dep}: the trial core opens no device"
            ));
        }
    }
    for p in packages
        .iter()
        .filter(|p| TYPED_ERRORS.contains(&p.name.as_str()))
    {
        if linked(p).any(|d| d == "anyhow") {
            wrong.push(format!(
                "{} depends on anyhow: a library returns typed errors",
                p.name
            ));
        }
    }
    assert!(wrong.is_empty(), "{wrong:#?}");
}

#[test]
fn the_check_sees_the_arrows_it_is_meant_to_see() {
    // The workspace really has the arrows the layers rule on, so an empty list above means
    // they point down and not that nothing was read.
    let packages = workspace();
    let host = packages
        .iter()
        .find(|p| p.name == "rig-host")
        .expect("rig-host");
    assert!(linked(host).any(|d| d == "rig-core"));
    let flash = packages
        .iter()
        .find(|p| p.name == "rig-flash")
        .expect("rig-flash");
    assert!(linked(flash).any(|d| d == "probe-rs"));
}
