//! Puts `memory.x` on the linker's search path and stamps the build hash into the image.

use std::{env, fs, path::PathBuf, process::Command};

fn main() {
    let out = PathBuf::from(env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    fs::write(out.join("memory.x"), include_bytes!("memory.x")).expect("writing memory.x");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");

    // `Hello.build_hash`: the first 32 bits of the git commit. xtask may pass it in (a build from
    // a tarball has no .git); 0 means unknown.
    println!("cargo:rerun-if-env-changed=HILRIG_BUILD_HASH");
    let hash = env::var("HILRIG_BUILD_HASH")
        .ok()
        .or_else(git_head)
        .unwrap_or_default();
    let hash = u32::from_str_radix(hash.get(..8).unwrap_or(""), 16).unwrap_or(0);
    println!("cargo:rustc-env=HILRIG_BUILD_HASH={hash}");
}

fn git_head() -> Option<String> {
    let manifest = PathBuf::from(env::var_os("CARGO_MANIFEST_DIR")?);
    let git_dir = manifest.join("../../.git");
    if git_dir.join("HEAD").exists() {
        println!("cargo:rerun-if-changed={}", git_dir.join("HEAD").display());
        println!(
            "cargo:rerun-if-changed={}",
            git_dir.join("refs/heads").display()
        );
    }
    let out = Command::new("git")
        .args(["rev-parse", "HEAD"])
        .current_dir(&manifest)
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_owned())
}
