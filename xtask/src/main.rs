//! Project automation (matklad's xtask pattern), run as `cargo xtask <task>`:
//! - `test`: everything CI checks: the wasm32 builds, formatting, clippy, the whole test suite, and the
//!   browser end-to-end test in headless Chromium (WebGL2 and WebGPU). It installs what it lacks: the Debian
//!   packages (as root, with apt), the wasm32 target, wasm-bindgen-cli and the browser test's npm packages.
//!   Clippy, the tests and the browser build all use the release profile, so the build scripts and proc
//!   macros are compiled once for all three (`run` shares them and part of the dependencies);
//! - `run`: the main job: builds the browser client (wasm) and runs the model server with the built-in
//!   default subject and the page, on http://127.0.0.1:8080/ (extra arguments go to `gazeskin serve`);
//! - `wasm`: builds only the browser client into `static/pkg/`.

use std::path::PathBuf;
use std::process::{Command, ExitCode};

mod system;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).parent().map(PathBuf::from).unwrap_or_else(|| PathBuf::from("."))
}

fn cargo() -> Command {
    let mut c = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
    c.current_dir(root());
    c
}

/// Runs a command, echoing it; fails with its description when it fails.
fn run(what: &str, mut cmd: Command) -> Result<(), String> {
    eprintln!("xtask: {what}");
    let status = cmd.status().map_err(|e| format!("{what}: cannot start: {e}"))?;
    if status.success() { Ok(()) } else { Err(format!("{what}: failed ({status})")) }
}

fn ensure_wasm_target() -> Result<(), String> {
    let out = Command::new("rustup").args(["target", "list", "--installed"]).output();
    match out {
        Ok(o) if String::from_utf8_lossy(&o.stdout).lines().any(|l| l.trim() == "wasm32-unknown-unknown") => Ok(()),
        Ok(_) => {
            let mut c = Command::new("rustup");
            c.args(["target", "add", "wasm32-unknown-unknown"]);
            run("rustup target add wasm32-unknown-unknown", c)
        }
        Err(e) => Err(format!("rustup is needed to add the wasm32 target: {e}")),
    }
}

/// The wasm-bindgen version in Cargo.lock; the CLI must be exactly this version.
const WASM_BINDGEN_VERSION: &str = "0.2.130";

fn ensure_wasm_bindgen() -> Result<(), String> {
    let out = Command::new("wasm-bindgen").arg("--version").output();
    if out.is_ok_and(|o| String::from_utf8_lossy(&o.stdout).contains(WASM_BINDGEN_VERSION)) {
        return Ok(());
    }
    // PLATFORM.md: without --locked (a locked dependency is missing from the registry); 6 to 9 minutes cold.
    // In the workspace's target directory: its dependencies (serde, syn, ...) are then shared with the release
    // builds of the suite rather than compiled again in a temporary one.
    let mut c = cargo();
    c.args(["install", "wasm-bindgen-cli", "--version", WASM_BINDGEN_VERSION, "--no-default-features"])
        .arg("--target-dir")
        .arg(root().join("target"));
    run("cargo install wasm-bindgen-cli (once, several minutes)", c)
}

fn browser_dir() -> PathBuf {
    root().join("tests/browser")
}

/// playwright-core and binaryen (wasm-opt) from npm, pinned by tests/browser/package-lock.json.
fn ensure_node_modules() -> Result<(), String> {
    if browser_dir().join("node_modules/playwright-core").is_dir() {
        return Ok(());
    }
    let mut c = Command::new("npm");
    c.current_dir(browser_dir()).args(["ci", "--no-audit", "--no-fund"]);
    run("npm ci (tests/browser)", c)
}

/// Builds the browser client into static/pkg/ (wasm-bindgen, then wasm-opt -Oz when binaryen is there).
fn wasm() -> Result<(), String> {
    ensure_wasm_target()?;
    ensure_wasm_bindgen()?;
    let mut c = cargo();
    c.args(["build", "-p", "gazeskin-client", "--lib", "--target", "wasm32-unknown-unknown", "--release"]);
    run("client builds for wasm32", c)?;
    let out = root().join("static/pkg");
    let mut c = Command::new("wasm-bindgen");
    c.current_dir(root())
        .args(["--target", "web", "--no-typescript", "--out-dir"])
        .arg(&out)
        .arg(root().join("target/wasm32-unknown-unknown/release/gazeskin_client.wasm"));
    run("wasm-bindgen -> static/pkg", c)?;
    // PLATFORM.md: Debian's binaryen 108 breaks the output; npm's binaryen 132 works.
    let wasm_opt = browser_dir().join("node_modules/.bin/wasm-opt");
    if wasm_opt.exists() {
        let file = out.join("gazeskin_client_bg.wasm");
        let mut c = Command::new(wasm_opt);
        c.arg("-Oz")
            .args(["--enable-bulk-memory", "--enable-nontrapping-float-to-int", "--enable-sign-ext"])
            .args(["--enable-mutable-globals", "--enable-reference-types", "--enable-multivalue"])
            .arg(&file)
            .arg("-o")
            .arg(&file);
        run("wasm-opt -Oz", c)?;
    }
    // Precompressed copies for the server's ServeDir (it sends them by Accept-Encoding).
    for name in ["gazeskin_client_bg.wasm", "gazeskin_client.js"] {
        let file = out.join(name);
        let bytes = std::fs::read(&file).map_err(|e| format!("{}: {e}", file.display()))?;
        let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::best());
        std::io::Write::write_all(&mut gz, &bytes).map_err(|e| e.to_string())?;
        let gz = gz.finish().map_err(|e| e.to_string())?;
        let mut br = Vec::new();
        let params = brotli::enc::BrotliEncoderParams { quality: 11, lgwin: 22, ..Default::default() };
        brotli::BrotliCompress(&mut std::io::Cursor::new(&bytes), &mut br, &params).map_err(|e| e.to_string())?;
        for (ext, data) in [("gz", gz), ("br", br)] {
            let path = out.join(format!("{name}.{ext}"));
            std::fs::write(&path, &data).map_err(|e| format!("{}: {e}", path.display()))?;
            eprintln!("xtask: {} ({} of {} bytes)", path.display(), data.len(), bytes.len());
        }
    }
    Ok(())
}

/// A free loopback port (bound once and released).
fn free_port() -> Result<u16, String> {
    let l = std::net::TcpListener::bind("127.0.0.1:0").map_err(|e| format!("no free port: {e}"))?;
    l.local_addr().map(|a| a.port()).map_err(|e| e.to_string())
}

fn healthy(port: u16) -> bool {
    use std::io::{Read, Write};
    let Ok(mut s) = std::net::TcpStream::connect(("127.0.0.1", port)) else { return false };
    let _ = s.set_read_timeout(Some(std::time::Duration::from_secs(2)));
    if s.write_all(b"GET /api/health HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n").is_err() {
        return false;
    }
    let mut buf = [0u8; 12];
    s.read_exact(&mut buf).is_ok() && buf.starts_with(b"HTTP/1.1 200")
}

/// The browser end-to-end test: for WebGL2 and WebGPU, a fresh server on the same data directory (the
/// default subject and head are built on the first start) and tests/browser/e2e.mjs, which stops it.
/// Returns (passed, failed) checks.
fn e2e() -> Result<(u64, u64), String> {
    ensure_node_modules()?;
    // `cargo test --workspace --release` has just built target/release/gazeskin (the server's tests run that
    // binary); a separate `cargo build` would resolve other features and rebuild much of the dependency tree.
    if !root().join("target/release/gazeskin").exists() {
        let mut c = cargo();
        c.args(["build", "--release", "--bin", "gazeskin"]);
        run("build the server for the browser test", c)?;
    }
    // A first start, as on a fresh machine: the server builds the default subject and head into an empty
    // data directory (a directory left by an older build would serve its older documents).
    let data = root().join("target/e2e-data");
    if data.exists() {
        std::fs::remove_dir_all(&data).map_err(|e| format!("cannot empty {}: {e}", data.display()))?;
    }
    let artifacts = root().join("target/e2e-artifacts");
    let (mut passed, mut failed) = (0, 0);
    for backend in ["webgl2", "webgpu"] {
        let port = free_port()?;
        let mut server = Command::new(root().join("target/release/gazeskin"))
            .current_dir(root())
            .args(["serve", "--addr", &format!("127.0.0.1:{port}"), "--data-dir"])
            .arg(&data)
            .arg("--static-dir")
            .arg(root().join("static"))
            .spawn()
            .map_err(|e| format!("cannot start the server: {e}"))?;
        let start = std::time::Instant::now();
        while !healthy(port) {
            if start.elapsed().as_secs() > 120 {
                let _ = server.kill();
                return Err("the server did not answer /api/health within 120 s".into());
            }
            std::thread::sleep(std::time::Duration::from_millis(200));
        }
        eprintln!("xtask: browser test ({backend}) against http://127.0.0.1:{port}/");
        let out = Command::new("node")
            .current_dir(browser_dir())
            .arg("e2e.mjs")
            .env("BASE", format!("http://127.0.0.1:{port}"))
            .env("SERVER_PID", server.id().to_string())
            .env("BACKEND", backend)
            .env("ARTIFACTS", &artifacts)
            .output()
            .map_err(|e| format!("cannot run node: {e}"))?;
        let _ = server.kill();
        let _ = server.wait();
        let text = String::from_utf8_lossy(&out.stdout);
        print!("{text}");
        eprint!("{}", String::from_utf8_lossy(&out.stderr));
        passed += text.lines().filter(|l| l.starts_with("ok: ")).count() as u64;
        failed += text.lines().filter(|l| l.starts_with("FAILED: ")).count() as u64;
        if !out.status.success() && !text.lines().any(|l| l.starts_with("FAILED: ")) {
            failed += 1;
        }
    }
    eprintln!("xtask: browser screenshots in {}", artifacts.display());
    Ok((passed, failed))
}

fn test() -> Result<(), String> {
    system::ensure_packages()?;
    system::ensure_moto()?;
    ensure_wasm_target()?;
    let mut c = cargo();
    c.args(["build", "-p", "gazeskin-shared", "--target", "wasm32-unknown-unknown", "--release"]);
    run("shared builds for wasm32", c)?;
    let mut c = cargo();
    c.args(["fmt", "--all", "--", "--check"]);
    run("cargo fmt --check", c)?;
    let mut c = cargo();
    c.args(["clippy", "--workspace", "--all-targets", "--release", "--", "-D", "warnings"]);
    run("cargo clippy", c)?;
    ensure_node_modules()?;
    wasm()?;
    let mut c = cargo();
    c.args(["test", "--workspace", "--release"]);
    // lavapipe/llvmpipe want a private runtime directory (PLATFORM.md), else Mesa warns on every start.
    let xdg = root().join("target/xdg-runtime");
    let _ = std::fs::create_dir_all(&xdg);
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let _ = std::fs::set_permissions(&xdg, std::fs::Permissions::from_mode(0o700));
    }
    c.env("XDG_RUNTIME_DIR", &xdg);
    let (passed, failed, ignored, cargo_ok) = run_tests("cargo test --workspace --release", c)?;
    let (bp, bf) = e2e()?;
    println!("{} passed, {} failed, {ignored} skipped", passed + bp, failed + bf);
    if cargo_ok && bf == 0 { Ok(()) } else { Err(format!("{} tests failed", failed + bf)) }
}

/// Runs a `cargo test` command, streaming its output, and totals every test binary's `test result:` line
/// (passed, failed, ignored, whether cargo succeeded); `test` prints the suite's total as its last line, so
/// it speaks for the whole suite rather than for whichever binary (often an empty doc-test run) ran last.
fn run_tests(what: &str, mut cmd: Command) -> Result<(u64, u64, u64, bool), String> {
    use std::io::{BufRead, BufReader};
    eprintln!("xtask: {what}");
    cmd.stdout(std::process::Stdio::piped());
    let mut child = cmd.spawn().map_err(|e| format!("{what}: cannot start: {e}"))?;
    let (mut passed, mut failed, mut ignored) = (0u64, 0u64, 0u64);
    if let Some(out) = child.stdout.take() {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            println!("{line}");
            if let Some(rest) = line.strip_prefix("test result: ") {
                let count = |word: &str| -> u64 {
                    rest.split(';')
                        .find_map(|part| {
                            part.trim().strip_suffix(word).and_then(|n| n.trim().rsplit(' ').next()?.parse().ok())
                        })
                        .unwrap_or(0)
                };
                passed += count(" passed");
                failed += count(" failed");
                ignored += count(" ignored");
            }
        }
    }
    let status = child.wait().map_err(|e| format!("{what}: {e}"))?;
    eprintln!("xtask: {what}: {passed} passed, {failed} failed, {ignored} skipped");
    Ok((passed, failed, ignored, status.success()))
}

/// The options for `gazeskin serve` after `cargo xtask run`: as the README writes them, `cargo xtask run --
/// --addr ...`, they arrive after a `--` of their own, which clap would read as the end of the options.
fn serve_args(args: impl Iterator<Item = String>) -> Vec<String> {
    let mut args: Vec<String> = args.collect();
    if args.first().is_some_and(|a| a == "--") {
        args.remove(0);
    }
    args
}

fn main_job() -> Result<(), String> {
    if let Err(e) = ensure_node_modules() {
        eprintln!("xtask: {e}; the wasm file is served without wasm-opt");
    }
    wasm()?;
    // The server builds the default subject from the virtual actor on first start and keeps it in data/.
    let mut c = cargo();
    c.args(["run", "--release", "--bin", "gazeskin", "--", "serve"]);
    c.args(serve_args(std::env::args().skip(2)));
    run("gazeskin serve (http://127.0.0.1:8080/, data in ./data)", c)
}

fn main() -> ExitCode {
    let task = std::env::args().nth(1).unwrap_or_default();
    let result = match task.as_str() {
        "test" => test(),
        "run" => main_job(),
        "wasm" => wasm(),
        _ => Err("usage: cargo xtask test | cargo xtask run | cargo xtask wasm".to_string()),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("xtask: {e}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn serve_options_pass_with_or_without_the_readmes_separator() {
        let args = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let want = args(&["--addr", "0.0.0.0:9000"]);
        assert_eq!(serve_args(args(&["--", "--addr", "0.0.0.0:9000"]).into_iter()), want);
        assert_eq!(serve_args(want.clone().into_iter()), want);
        assert!(serve_args(std::iter::empty()).is_empty());
    }
}
