//! Project automation (matklad's xtask pattern), run as `cargo xtask <task>`:
//! - `test`: everything CI checks: the wasm32 build of `shared`, formatting, clippy, the whole test suite;
//! - `run`: the main job: the model server with the built-in default subject and the browser page, on
//!   http://127.0.0.1:8080/ (extra arguments go to `gazeskin serve`).

use std::path::PathBuf;
use std::process::{Command, ExitCode};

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

fn test() -> Result<(), String> {
    ensure_wasm_target()?;
    let mut c = cargo();
    c.args(["build", "-p", "gazeskin-shared", "--target", "wasm32-unknown-unknown"]);
    run("shared builds for wasm32", c)?;
    let mut c = cargo();
    c.args(["fmt", "--all", "--", "--check"]);
    run("cargo fmt --check", c)?;
    let mut c = cargo();
    c.args(["clippy", "--workspace", "--all-targets", "--", "-D", "warnings"]);
    run("cargo clippy", c)?;
    let mut c = cargo();
    c.args(["test", "--workspace"]);
    run_tests("cargo test --workspace", c)
}

/// Runs a `cargo test` command, streaming its output, and closes with one line that totals every test
/// binary's `test result:` line ("N passed, N failed"), so the last line speaks for the whole suite rather
/// than for whichever binary (often an empty doc-test run) happened to run last.
fn run_tests(what: &str, mut cmd: Command) -> Result<(), String> {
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
    println!("{passed} passed, {failed} failed, {ignored} skipped");
    if status.success() { Ok(()) } else { Err(format!("{what}: failed ({status})")) }
}

fn main_job() -> Result<(), String> {
    // The server builds the default subject from the virtual actor on first start and keeps it in data/.
    let mut c = cargo();
    c.args(["run", "--release", "--bin", "gazeskin", "--", "serve"]);
    c.args(std::env::args().skip(2));
    run("gazeskin serve (http://127.0.0.1:8080/, data in ./data)", c)
}

fn main() -> ExitCode {
    let task = std::env::args().nth(1).unwrap_or_default();
    let result = match task.as_str() {
        "test" => test(),
        "run" => main_job(),
        _ => Err("usage: cargo xtask test | cargo xtask run".to_string()),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("xtask: {e}");
            ExitCode::FAILURE
        }
    }
}
