//! What the suite needs from outside the repository: the STM32 target, Debian's packages, and
//! the test programs from PyPI.

use std::path::PathBuf;
use std::process::Command;

use crate::{Result, TARGET, have, root, run};

/// Debian packages the suite needs and what each one provides: a program on `PATH`, or (an
/// absolute path) a file.
pub(crate) const DEBIAN_PACKAGES: &[(&str, &str)] = &[
    ("qemu-system-arm", "qemu-system-arm"),
    ("chromium", "chromium"),
    ("gcc-arm-none-eabi", "arm-none-eabi-gcc"),
    // The C library of the STM32 C board (`math.h`); only a Recommends of the compiler.
    (
        "libnewlib-arm-none-eabi",
        "/usr/lib/arm-none-eabi/include/math.h",
    ),
    ("make", "make"),
    ("gcc", "cc"),
    // The fleet's tests start a throwaway PostgreSQL (initdb, pg_ctl), which Debian keeps
    // under /usr/lib/postgresql/VERSION/bin rather than on PATH.
    ("postgresql", POSTGRES_SERVER),
    // `systemd-analyze verify` checks the bench worker's unit (tests/tests/workspace/deploy.rs).
    ("systemd", "/usr/bin/systemd-analyze"),
];

/// Stands for "PostgreSQL's initdb, on PATH or under /usr/lib/postgresql/*/bin" in
/// [`DEBIAN_PACKAGES`].
pub(crate) const POSTGRES_SERVER: &str = "@initdb";

pub(crate) fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
        .unwrap_or(false)
}

/// Install what the suite needs where we can; name what is missing where we cannot.
pub(crate) fn provision() -> Result {
    provision_system()?;
    python_tools()?;
    Ok(())
}

/// The STM32 target and the Debian packages.
pub(crate) fn provision_system() -> Result {
    let installed = Command::new("rustup")
        .args(["target", "list", "--installed"])
        .output()
        .map_err(|e| format!("rustup is needed to add the {TARGET} target: {e}"))?;
    if !String::from_utf8_lossy(&installed.stdout).contains(TARGET) {
        run(Command::new("rustup").args(["target", "add", TARGET])).map_err(|e| {
            format!("the Rust target {TARGET} is missing and could not be added: {e}")
        })?;
    }
    apt_install(DEBIAN_PACKAGES)
}

/// The test programs from PyPI, each in its virtual environment under `target/`.
pub(crate) struct PythonTools {
    pub(crate) schemathesis: PathBuf,
    pub(crate) moto_server: PathBuf,
    pub(crate) kubernetes_validate: PathBuf,
    pub(crate) mcap_python: PathBuf,
}

pub(crate) fn python_tools() -> Result<PythonTools> {
    Ok(PythonTools {
        schemathesis: schemathesis()?,
        moto_server: moto_server()?,
        kubernetes_validate: kubernetes_validate()?,
        mcap_python: mcap_python()?,
    })
}

/// Install, from Debian's packages, those of `packages` (package, the program that shows it is
/// there) that are missing; without root, name them.
pub(crate) fn apt_install(packages: &[(&str, &str)]) -> Result {
    let missing: Vec<&str> = packages
        .iter()
        .filter(|(_, program)| !have(program))
        .map(|(package, _)| *package)
        .collect();
    if missing.is_empty() {
        return Ok(());
    }
    if !is_root() || !have("apt-get") {
        return Err(format!(
            "missing programs from the Debian packages {}; install them (apt-get install {}) \
             or run as root so xtask can",
            missing.join(", "),
            missing.join(" ")
        ));
    }
    run(Command::new("apt-get").args(["update", "-qq"]))?;
    run(Command::new("apt-get")
        .args(["install", "-y", "-qq", "--no-install-recommends"])
        .args(&missing)
        .env("DEBIAN_FRONTEND", "noninteractive"))
    .map_err(|e| format!("could not install {}: {e}", missing.join(", ")))
}

/// The schemathesis version the API fuzz test runs (PyPI).
pub(crate) const SCHEMATHESIS: &str = "schemathesis==4.32.5";

/// schemathesis in a virtual environment of its own under `target/`: the API fuzz test
/// (`rig-server/tests/reliability/openapi_fuzz.rs`) runs its `st` on the served OpenAPI document.
pub(crate) fn schemathesis() -> Result<PathBuf> {
    python_tool("schemathesis", &[SCHEMATHESIS], "st")
}

/// The S3-compatible server the fleet's archive tests start (moto's server mode, PyPI).
pub(crate) const MOTO: &str = "moto[server]==5.1.22";

/// moto's S3-compatible server in a virtual environment of its own under `target/`: the fleet's
/// archive tests (`rig-server/tests/fleet.rs`) start its `moto_server` on a loopback port.
pub(crate) fn moto_server() -> Result<PathBuf> {
    python_tool("moto", &[MOTO], "moto_server")
}

/// The Kubernetes manifests' validator, with the API's schemas (PyPI).
pub(crate) const KUBERNETES_VALIDATE: &str = "kubernetes-validate==1.37.0";

/// kubernetes-validate in a virtual environment of its own under `target/`: the deployment test
/// (`tests/tests/workspace/deploy.rs`) runs it on `deploy/k8s/`.
pub(crate) fn kubernetes_validate() -> Result<PathBuf> {
    python_tool(
        "kubernetes-validate",
        &[KUBERNETES_VALIDATE],
        "kubernetes-validate",
    )
}

/// The official Python MCAP reader and its protobuf decoder (PyPI).
pub(crate) const MCAP_PYTHON: &[&str] = &["mcap==1.6.0", "mcap-protobuf-support==0.6.0"];

/// Python's MCAP stack in a virtual environment of its own under `target/`: the archive's
/// conformance test (`archive/tests/archive/python.rs`) reads the recorder's files with it,
/// checksums and indexes checked.
pub(crate) fn mcap_python() -> Result<PathBuf> {
    python_tool("mcap-python", MCAP_PYTHON, "python")
}

/// `specs` from PyPI in `target/NAME` (made again when a pin changes); the path of its `bin`.
pub(crate) fn python_tool(name: &str, specs: &[&str], bin: &str) -> Result<PathBuf> {
    let spec = specs.join(" ");
    let venv = root().join("target").join(name);
    let exe = venv.join("bin").join(bin);
    let pinned = venv.join("pinned");
    if exe.is_file() && std::fs::read_to_string(&pinned).is_ok_and(|p| p == spec) {
        return Ok(exe);
    }
    let python = python()?;
    // Without pip of its own: copying pip into each environment took seconds of CPU apiece,
    // beside the workspace's build; one pip (`pip()`) installs into all of them.
    run(Command::new(python)
        .args(["-m", "venv", "--clear", "--without-pip"])
        .arg(&venv))
    .map_err(|e| format!("could not make a Python virtual environment for {name}: {e}"))?;
    // `--no-compile`: this runs beside the workspace's build, and compiling every module of
    // every package to bytecode is CPU the build wants; Python compiles what a test imports.
    run(Command::new(pip(python)?)
        .arg("--python")
        .arg(venv.join("bin/python"))
        .args([
            "install",
            "--quiet",
            "--disable-pip-version-check",
            "--no-compile",
        ])
        .args(specs))
    .map_err(|e| format!("could not install {spec} from PyPI: {e}"))?;
    std::fs::write(&pinned, spec).map_err(|e| format!("{}: {e}", pinned.display()))?;
    Ok(exe)
}

/// Python 3 on PATH.
fn python() -> Result<&'static str> {
    ["python3", "python"]
        .into_iter()
        .find(|p| have(p))
        .ok_or_else(|| {
            "the test tools from PyPI need Python 3 (with its venv module) on PATH".into()
        })
}

/// The pip that installs the test tools (`pip --python ENV`, pip 22.3 or newer): in an
/// environment of its own, `target/python-pip`, made once.
fn pip(python: &str) -> Result<PathBuf> {
    let venv = root().join("target/python-pip");
    let pip = venv.join("bin/pip");
    if !pip.is_file() {
        run(Command::new(python)
            .args(["-m", "venv", "--clear"])
            .arg(&venv))
        .map_err(|e| format!("could not make the Python virtual environment for pip: {e}"))?;
    }
    Ok(pip)
}
