//! The `gazeskin` command as a user runs it: capture, fit and report through real files.

use std::path::PathBuf;
use std::process::Command;

fn gazeskin(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_gazeskin")).args(args).output().expect("the binary runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("gazeskin-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn capture_fit_and_report_through_files() {
    let dir = scratch("pipeline");
    let cap = dir.join("subject.json");
    let model = dir.join("subject.gzm");
    let reduced = dir.join("reduced.gzm");
    let (ok, out, err) = gazeskin(&["capture", "--out", cap.to_str().unwrap(), "--seed", "3"]);
    assert!(ok, "{err}");
    // 143 gaze grid + 120 random + 12 blinks and 12 winks x 7 + 72 AU poses + 24 expressions.
    assert!(out.contains("527 frames"), "{out}");
    assert!(std::fs::read_to_string(&cap).unwrap().contains("\"magic\": \"gazeskin-capture\""));
    let (ok, out, err) = gazeskin(&[
        "fit",
        "--capture",
        cap.to_str().unwrap(),
        "--out",
        model.to_str().unwrap(),
        "--reduced-out",
        reduced.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    for needle in ["| reduced path u0 + U W g |", "PCA: k = ", "4 components explain", "f16 storage would save"] {
        assert!(out.contains(needle), "missing {needle:?} in\n{out}");
    }
    let (ok, report, err) = gazeskin(&["report", model.to_str().unwrap()]);
    assert!(ok, "{err}");
    assert!(report.contains("| full path g -> l -> u |"));
    let (ok, report, _) = gazeskin(&["report", reduced.to_str().unwrap()]);
    assert!(ok && report.contains("reduced (client)"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_input_gets_a_message_that_says_what_to_do() {
    let dir = scratch("bad");
    let junk = dir.join("junk.gzc");
    std::fs::write(&junk, b"\x93\x01\x02").unwrap();
    let out = dir.join("m.gzm");
    let (ok, _, err) = gazeskin(&["fit", "--capture", junk.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(!ok);
    assert!(err.contains("is not a usable capture set") && err.contains("gazeskin capture"), "{err}");
    assert!(!out.exists(), "nothing is written for a rejected capture");
    let (ok, _, err) = gazeskin(&["report", junk.to_str().unwrap()]);
    assert!(!ok && err.contains("not a gazeskin model"), "{err}");
    let (ok, _, err) = gazeskin(&["capture", "--out", out.to_str().unwrap(), "--noise-mm=-1"]);
    assert!(!ok && err.contains("tracking_noise_mm"), "{err}");
    let (ok, _, err) = gazeskin(&["fit", "--capture", junk.to_str().unwrap(), "--out", "x", "--ridge", "lots"]);
    assert!(!ok && err.contains("--ridge"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
