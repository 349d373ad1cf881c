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
    ("hilrig-plant-model", 0),
    ("hilrig-archive", 0),
    ("hilrig-stats", 0),
    ("hilrig-flash", 0),
    ("xtask", 0),
    ("hilrig-firmware-core", 1),
    ("hilrig-calibrate", 1),
    ("hilrig-firmware-virtual", 2),
    ("hilrig-autopilot", 2),
    ("hilrig-board-sdk", 2),
    ("hilrig-core", 3),
    ("hilrig-host", 4),
    ("hilrig-controller-template", 4),
    ("hilrig-catalog", 5),
    ("hilrig-fleet", 6),
    ("hilrig-server", 7),
    ("hilrig-tests", 8),
];

/// External crates only these workspace crates may depend on directly.
const ONLY: &[(&str, &[&str])] = &[
    ("probe-rs", &["hilrig-flash"]),
    ("rusqlite", &["hilrig-catalog"]),
    // The catalog runs on either backend; the fleet holds its own connections (TLS, leases).
    ("postgres", &["hilrig-catalog", "hilrig-fleet"]),
    ("axum", &["hilrig-server"]),
    ("tokio", &["hilrig-server", "hilrig-fleet"]),
    ("object_store", &["hilrig-fleet"]),
    ("foxglove", &["hilrig-archive", "hilrig-server"]),
];

/// Library crates of the rig, which return typed errors (thiserror); `anyhow` is for binaries.
const TYPED_ERRORS: &[&str] = &[
    "hilrig-core",
    "hilrig-host",
    "hilrig-catalog",
    "hilrig-fleet",
    "hilrig-flash",
    "hilrig-firmware-virtual",
    "hilrig-autopilot",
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
        .find(|p| p.name == "hilrig-core")
        .expect("hilrig-core in the workspace");
    for dep in linked(core) {
        if CORE_FORBIDS.contains(&dep) {
            wrong.push(format!(
                "hilrig-core depends on {dep}: the trial core opens no device"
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
        .find(|p| p.name == "hilrig-host")
        .expect("hilrig-host");
    assert!(linked(host).any(|d| d == "hilrig-core"));
    let flash = packages
        .iter()
        .find(|p| p.name == "hilrig-flash")
        .expect("hilrig-flash");
    assert!(linked(flash).any(|d| d == "probe-rs"));
}

/// The dashboard server's modules (`rig-server/src/server/`), in the order of their imports:
/// each may use only modules before it. Every module its `mod.rs` declares is here.
const SERVER_MODULES: &[&str] = &[
    "sync",
    "reader",
    "error",
    "guard",
    "message",
    "desk",
    "board_watch",
    "foxglove_live",
    "state",
    "worker",
    "estop",
    "auth",
    "api",
    "series",
    "batches",
    "fleet",
    "presets",
    "assets",
    "door",
    "ws",
    "openapi",
    "run",
];

/// The modules `text` names through `prefix` (`super::x`, `super::{x, y::z}`).
fn named_after(text: &str, prefix: &str) -> Vec<String> {
    let mut out = Vec::new();
    let ident = |s: &str| -> String {
        s.chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect()
    };
    for (i, _) in text.match_indices(prefix) {
        // `super::super::` is matched by its own prefix, not as a `super::` here.
        if prefix == "super::" && text[..i].ends_with("super::") {
            continue;
        }
        let rest = &text[i + prefix.len()..];
        if rest.starts_with("super::") {
            continue;
        }
        if let Some(group) = rest.strip_prefix('{') {
            let inner = &group[..group.find('}').unwrap_or(group.len())];
            out.extend(inner.split(',').map(|p| ident(p.trim())));
        } else {
            out.push(ident(rest));
        }
    }
    out.retain(|m| !m.is_empty() && m != "*");
    out
}

/// Arrows that break the order: `(module, what it uses)` for each module's source, test
/// modules left out. A name that is not a module is an item of the server's root, which only
/// `run` (the root's `serve`) may use.
fn back_arrows(sources: &[(String, bool, String)]) -> Vec<(String, String)> {
    let place = |m: &str| SERVER_MODULES.iter().position(|x| *x == m);
    let mut back = Vec::new();
    for (module, nested, text) in sources {
        // Comments name modules without using them (a doc's link is not an import).
        let code: String = text
            .split("#[cfg(test)]")
            .next()
            .unwrap_or(text)
            .lines()
            .filter(|l| !l.trim_start().starts_with("//"))
            .collect::<Vec<_>>()
            .join("\n");
        let code = code.as_str();
        let mut used = named_after(code, "crate::server::");
        used.extend(named_after(
            code,
            if *nested { "super::super::" } else { "super::" },
        ));
        let Some(here) = place(module) else {
            back.push((module.clone(), "(not in SERVER_MODULES)".into()));
            continue;
        };
        for u in used {
            let fine = match place(&u) {
                Some(there) => there <= here,
                None => module == "run",
            };
            if !fine {
                back.push((module.clone(), u));
            }
        }
    }
    back.sort();
    back.dedup();
    back
}

fn server_sources() -> Vec<(String, bool, String)> {
    let dir = std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../rig-server/src/server"
    ));
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).expect("reading rig-server/src/server") {
        let path = e.expect("a directory entry").path();
        let name = path
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("")
            .to_string();
        if path.is_dir() {
            for f in std::fs::read_dir(&path).expect("reading a module directory") {
                let f = f.expect("a directory entry").path();
                // A directory's `mod.rs` is the module itself; its other files are inside it.
                let nested = f.file_name().is_some_and(|n| n != "mod.rs");
                let text = std::fs::read_to_string(&f).expect("reading a source file");
                out.push((name.clone(), nested, text));
            }
        } else if name != "mod" && path.extension().is_some_and(|x| x == "rs") {
            let text = std::fs::read_to_string(&path).expect("reading a source file");
            out.push((name, false, text));
        }
    }
    out
}

#[test]
fn the_server_modules_import_one_way() {
    let sources = server_sources();
    assert!(
        sources.len() >= SERVER_MODULES.len(),
        "too few sources read"
    );
    let back = back_arrows(&sources);
    assert!(
        back.is_empty(),
        "server modules that use one after them in SERVER_MODULES (module, what it uses): \
         {back:?}"
    );
    let root = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../rig-server/src/server/mod.rs"
    ))
    .expect("reading the server's mod.rs");
    let declared: Vec<&str> = root
        .lines()
        .filter_map(|l| {
            l.trim()
                .strip_prefix("pub mod ")
                .or(l.trim().strip_prefix("mod "))
        })
        .map(|l| l.trim_end_matches(';'))
        .collect();
    let mut listed = SERVER_MODULES.to_vec();
    listed.sort_unstable();
    let mut declared = declared;
    declared.sort_unstable();
    assert_eq!(
        declared, listed,
        "the modules mod.rs declares are those SERVER_MODULES orders"
    );
}

#[test]
fn the_server_check_sees_a_back_arrow() {
    let src = |m: &str, nested: bool, t: &str| (m.to_string(), nested, t.to_string());
    let sources = vec![
        src(
            "state",
            false,
            "use super::worker::X; use super::{sync, guard::Y};",
        ),
        src(
            "state",
            true,
            "use super::queue::Z; use super::super::api::W;",
        ),
        src(
            "worker",
            false,
            "use crate::server::state::S;\n#[cfg(test)] use super::door::T;",
        ),
        src("api", false, "fn f() { super::AppState::new() }"),
    ];
    assert_eq!(
        back_arrows(&sources),
        vec![
            ("api".to_string(), "AppState".to_string()),
            ("state".to_string(), "api".to_string()),
            ("state".to_string(), "worker".to_string()),
        ]
    );
}
