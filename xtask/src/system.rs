//! The Debian packages the suite needs (Chromium for the browser test, Mesa's lavapipe/llvmpipe for the GPU
//! tests, curl for the README's commands, Node.js and npm to drive the browser), installed with apt when they
//! are missing and this runs as root; otherwise a message says what to install. Also moto's S3 server (from
//! PyPI, with pip) for the tests of the S3 store.

use std::process::Command;

/// The packages `cargo xtask test` needs, each with what it is for.
pub(crate) const PACKAGES: &[(&str, &str)] = &[
    ("curl", "the README's curl commands (server/tests/readme.rs)"),
    ("chromium", "the browser end-to-end test (tests/browser/e2e.mjs)"),
    ("mesa-vulkan-drivers", "lavapipe, the Vulkan adapter of the rendering tests"),
    ("libvulkan1", "the Vulkan loader"),
    ("libegl1", "llvmpipe's EGL, the GL adapter"),
    ("libgl1-mesa-dri", "llvmpipe"),
];

/// Whether a Debian package is installed (`dpkg -s`); false where there is no dpkg.
fn installed(package: &str) -> bool {
    Command::new("dpkg").args(["-s", package]).output().is_ok_and(|o| {
        o.status.success() && String::from_utf8_lossy(&o.stdout).contains("Status: install ok installed")
    })
}

fn on_path(program: &str) -> bool {
    Command::new("sh").args(["-c", &format!("command -v {program}")]).output().is_ok_and(|o| o.status.success())
}

fn is_root() -> bool {
    Command::new("id").arg("-u").output().is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
}

/// The packages of [`PACKAGES`] that are missing, plus nodejs and npm when `node` or `npm` is not on the PATH.
pub(crate) fn missing() -> Vec<&'static str> {
    let mut missing: Vec<&'static str> = PACKAGES.iter().map(|(p, _)| *p).filter(|p| !installed(p)).collect();
    if !on_path("node") {
        missing.push("nodejs");
    }
    if !on_path("npm") {
        missing.push("npm");
    }
    missing
}

/// Installs what [`missing`] lists with apt when running as root on a machine with apt; else fails with the
/// command to run.
pub(crate) fn ensure_packages() -> Result<(), String> {
    let missing = missing();
    if missing.is_empty() {
        return Ok(());
    }
    let command = format!("apt-get update && apt-get install -y {}", missing.join(" "));
    if !is_root() || !on_path("apt-get") {
        return Err(format!(
            "the test suite needs the Debian packages {}; install them as root: {command}",
            missing.join(", ")
        ));
    }
    eprintln!("xtask: installing {} (apt-get, once)", missing.join(", "));
    let update = Command::new("apt-get").arg("update").arg("-qq").status();
    if !update.is_ok_and(|s| s.success()) {
        return Err(format!("apt-get update failed; run it by hand: {command}"));
    }
    let status = Command::new("apt-get")
        .env("DEBIAN_FRONTEND", "noninteractive")
        .args(["install", "-y", "-qq"])
        .args(&missing)
        .status()
        .map_err(|e| format!("cannot run apt-get: {e}"))?;
    if status.success() { Ok(()) } else { Err(format!("apt-get install failed ({status}); run: {command}")) }
}

/// What the S3 store's tests need: moto's S3 server (the tests start it; they fail without it).
const MOTO: &str = "moto[server]";

fn moto_installed() -> bool {
    Command::new("python3").args(["-c", "import moto.server"]).output().is_ok_and(|o| o.status.success())
}

/// Installs moto's S3 server with pip when `python3 -c "import moto.server"` fails; else fails with the
/// command to run. Debian's Python refuses pip outside a virtual environment (PEP 668) unless told
/// `--break-system-packages`, which is tried second.
pub(crate) fn ensure_moto() -> Result<(), String> {
    if moto_installed() {
        return Ok(());
    }
    let command = format!("python3 -m pip install \"{MOTO}\"");
    eprintln!("xtask: installing {MOTO} (pip, once) for the S3 store's tests");
    for extra in [&[][..], &["--break-system-packages"][..]] {
        let status = Command::new("python3").args(["-m", "pip", "install", "--quiet"]).args(extra).arg(MOTO).status();
        if status.is_ok_and(|s| s.success()) && moto_installed() {
            return Ok(());
        }
    }
    Err(format!(
        "the S3 store's tests need moto's S3 server and pip could not install it; run: {command} \
         (with pip from the Debian package python3-pip)"
    ))
}
