//! `cargo xtask container`: build the fleet's worker image from `deploy/Containerfile` with
//! podman and fly trials with it against a throwaway PostgreSQL (`rig-server/tests/fleet.rs`,
//! `a_worker_in_its_container_…`).
//!
//! Docker Hub is not needed: the two images the Containerfile starts from are made here. The
//! Debian one with `debootstrap` from Debian's mirror, the Rust one from it with rustup
//! (`xtask/containers/rust-bookworm.Containerfile`), and passed with `--build-arg`.

use std::path::Path;
use std::process::Command;

use crate::provision::apt_install;
use crate::{Result, cargo, root, run};

const BASE: &str = "localhost/hilrig-base:bookworm";
const RUST: &str = "localhost/hilrig-rust:bookworm";
/// The image the test flies.
pub const WORKER: &str = "localhost/hilrig-worker:latest";

pub fn container() -> Result {
    let root = root();
    apt_install(&[
        ("podman", "podman"),
        ("runc", "runc"),
        ("debootstrap", "debootstrap"),
    ])?;
    if !image_exists(BASE) {
        base_image(&root)?;
    }
    let opts = runtime_options()?;
    eprintln!("xtask: podman runs containers with [{}]", opts.join(" "));
    run(Command::new("podman")
        .arg("build")
        .args(&opts)
        .args(["--build-arg", &format!("BASE_IMAGE={BASE}")])
        .args(["-t", RUST, "-f"])
        .arg(root.join("xtask/containers/rust-bookworm.Containerfile"))
        .arg(root.join("xtask/containers")))?;
    run(Command::new("podman")
        .current_dir(&root)
        .arg("build")
        .args(&opts)
        .args(["--build-arg", &format!("RUST_IMAGE={RUST}")])
        .args(["--build-arg", &format!("BASE_IMAGE={BASE}")])
        .args(["-t", WORKER, "-f", "deploy/Containerfile", "."]))?;
    run(Command::new(cargo())
        .current_dir(&root)
        .args(["test", "--workspace", "--locked", "--test", "fleet"])
        .args(["container", "--", "--ignored", "--nocapture"])
        .env("HILRIG_WORKER_IMAGE", WORKER)
        .env("HILRIG_PODMAN_ARGS", opts.join(" ")))
}

fn image_exists(name: &str) -> bool {
    Command::new("podman")
        .args(["image", "exists", name])
        .status()
        .is_ok_and(|s| s.success())
}

/// Debian bookworm, minimal, from Debian's mirror, imported as [`BASE`].
fn base_image(root: &Path) -> Result {
    let rootfs = root.join("target/container/rootfs");
    if rootfs.exists() {
        std::fs::remove_dir_all(&rootfs)
            .map_err(|e| format!("removing {}: {e}", rootfs.display()))?;
    }
    run(Command::new("debootstrap")
        .args(["--variant=minbase", "bookworm"])
        .arg(&rootfs)
        .arg("http://deb.debian.org/debian"))?;
    // The machine's own certificate authorities (a lab's proxy or mirror), as its images would
    // carry them: `ca-certificates`, installed in the images built on this one, trusts them.
    let local_cas = Path::new("/usr/local/share/ca-certificates");
    if let Ok(cas) = std::fs::read_dir(local_cas) {
        let into = rootfs.join("usr/local/share/ca-certificates");
        std::fs::create_dir_all(&into).map_err(|e| format!("{}: {e}", into.display()))?;
        for ca in cas.flatten() {
            std::fs::copy(ca.path(), into.join(ca.file_name()))
                .map_err(|e| format!("{}: {e}", ca.path().display()))?;
        }
    }
    let script = format!(
        "tar -C '{}' -c . | podman import - {BASE}",
        rootfs.display()
    );
    run(Command::new("sh").args(["-c", &script]))?;
    std::fs::remove_dir_all(&rootfs).map_err(|e| format!("removing {}: {e}", rootfs.display()))
}

/// The options podman needs on this machine to start a container: none where its defaults
/// work. Under cgroups v1 (crun refuses those) and without the right to raise limits, runc with
/// the limits the machine already has.
fn runtime_options() -> Result<Vec<String>> {
    let hard = |flag: &str| -> Result<String> {
        // bash's ulimit: dash's has no -u.
        let out = Command::new("bash")
            .args(["-c", &format!("ulimit -H{flag}")])
            .output()
            .map_err(|e| format!("ulimit: {e}"))?;
        Ok(String::from_utf8_lossy(&out.stdout).trim().to_string())
    };
    // The process limit at the hard limit itself is refused here; a worker needs few.
    let procs = hard("u")?.parse::<u64>().map_or(4096, |h| h.min(4096));
    let files = hard("n")?;
    let candidates = [
        vec![],
        vec![
            "--runtime".to_string(),
            "runc".into(),
            "--ulimit".into(),
            format!("nofile={files}:{files}"),
            "--ulimit".into(),
            format!("nproc={procs}:{procs}"),
        ],
    ];
    let mut tried = Vec::new();
    for opts in candidates {
        let out = Command::new("podman")
            .args(["run", "--rm"])
            .args(&opts)
            .args([BASE, "true"])
            .output()
            .map_err(|e| format!("podman: {e}"))?;
        if out.status.success() {
            return Ok(opts);
        }
        tried.push(format!(
            "[{}]: {}",
            opts.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    Err(format!(
        "podman could not start a container: {}",
        tried.join("; ")
    ))
}
