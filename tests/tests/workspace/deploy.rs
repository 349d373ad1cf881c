//! The deployment files under `deploy/` as the tools that read them do: the Kubernetes manifests
//! against the Kubernetes API's schemas (`kubernetes-validate --strict`, from PyPI; `cargo xtask
//! provision` installs it under `target/kubernetes-validate`), the systemd unit with
//! `systemd-analyze verify`, and what the image and the manifest must agree on. The image itself
//! is built and flown by `cargo xtask container` (docs/fleet.md).

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

use std::path::{Path, PathBuf};
use std::process::Command;

fn deploy() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy")
}

/// `kubernetes-validate`: `HILRIG_KUBERNETES_VALIDATE`, or where `cargo xtask provision` puts it.
fn kubernetes_validate() -> PathBuf {
    let exe = std::env::var_os("HILRIG_KUBERNETES_VALIDATE").map_or_else(
        || {
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../target/kubernetes-validate/bin/kubernetes-validate")
        },
        PathBuf::from,
    );
    assert!(
        exe.exists(),
        "kubernetes-validate is not installed at {} (run `cargo xtask provision`, or set \
         HILRIG_KUBERNETES_VALIDATE to it)",
        exe.display()
    );
    exe
}

#[test]
fn the_kubernetes_manifests_are_valid_resources_and_all_in_the_kustomization() {
    let dir = deploy().join("k8s");
    let kustomization = std::fs::read_to_string(dir.join("kustomization.yaml")).unwrap();
    let mut manifests: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "yaml"))
        .filter(|p| !p.ends_with("kustomization.yaml"))
        .collect();
    manifests.sort();
    assert!(manifests.len() >= 2, "{manifests:?}");
    for m in &manifests {
        let name = m.file_name().unwrap().to_string_lossy();
        assert!(
            kustomization.contains(&format!("- {name}")),
            "{name} is not among the kustomization's resources"
        );
    }
    // --strict: a field the API does not have (a misspelt key) is an error, not ignored.
    let out = Command::new(kubernetes_validate())
        .arg("--strict")
        .args(&manifests)
        .output()
        .unwrap();
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{text}");
    for m in &manifests {
        let name = m.file_name().unwrap().to_string_lossy();
        assert!(text.contains(&format!("{name} passed")), "{name}: {text}");
    }
}

/// The validator is strict: a manifest with a misspelt field fails it. Without this, a validator
/// that passed everything would pass the test above.
#[test]
fn a_manifest_with_a_misspelt_field_fails_the_validator() {
    let dir = tempfile::tempdir().unwrap();
    let worker = std::fs::read_to_string(deploy().join("k8s/worker.yaml")).unwrap();
    let bad = dir.path().join("worker.yaml");
    std::fs::write(
        &bad,
        worker.replacen("readOnlyRootFilesystem:", "readOnlyRootFileSystem:", 1),
    )
    .unwrap();
    let out = Command::new(kubernetes_validate())
        .arg("--strict")
        .arg(&bad)
        .output()
        .unwrap();
    assert!(
        !out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
}

#[test]
fn the_image_runs_as_the_user_the_manifest_names() {
    let containerfile = std::fs::read_to_string(deploy().join("Containerfile")).unwrap();
    let worker = std::fs::read_to_string(deploy().join("k8s/worker.yaml")).unwrap();
    assert!(containerfile.contains("--uid 999"), "the image's user");
    assert!(containerfile.contains("USER hilrig"));
    for field in ["runAsUser: 999", "fsGroup: 999", "runAsNonRoot: true"] {
        assert!(worker.contains(field), "worker.yaml: {field}");
    }
    // The root file system is read-only there: everything the worker writes is under its data
    // volume, which the image declares and the manifest mounts, or under /tmp (QEMU's control
    // socket: without it every QEMU trial aborted, "Read-only file system").
    assert!(containerfile.contains("VOLUME /var/lib/hilrig"));
    assert!(worker.contains("readOnlyRootFilesystem: true"));
    assert!(worker.contains("mountPath: /var/lib/hilrig"));
    assert!(worker.contains("mountPath: /tmp"));
}

#[test]
fn the_systemd_unit_verifies_without_a_warning() {
    let analyze = Path::new("/usr/bin/systemd-analyze");
    assert!(
        analyze.exists(),
        "systemd-analyze is missing (Debian's systemd package; `cargo xtask provision`)"
    );
    let unit = std::fs::read_to_string(deploy().join("systemd/hilrig-worker@.service")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    // As `systemctl enable hilrig-worker@bench-1` instantiates it; the program is one that is
    // there (verify checks that ExecStart's program exists and is executable).
    let path = dir.path().join("hilrig-worker@bench-1.service");
    std::fs::write(
        &path,
        unit.replace("/usr/local/bin/rig-server", "/bin/true"),
    )
    .unwrap();
    let out = Command::new(analyze)
        .arg("verify")
        .arg(&path)
        .output()
        .unwrap();
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{text}");
    // An unknown or misplaced directive is only a warning naming the file: none allowed.
    assert!(
        !text.contains("hilrig-worker@bench-1.service"),
        "systemd-analyze verify:\n{text}"
    );
}
