//! The curl commands of README.md ("REST API with curl"), run as written against a real server.

use std::process::Command;

use crate::support::{Scratch, TestServer, wait_default};

/// The shell block between the README's curl-test markers (`curl-test` or `curl-test:NAME`).
fn readme_block_named(marker: &str) -> String {
    let readme = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../README.md")).unwrap();
    let start = readme.find(&format!("<!-- {marker}:begin -->")).expect("README has the curl-test block");
    let end = readme.find(&format!("<!-- {marker}:end -->")).expect("README closes the curl-test block");
    let block = &readme[start..end];
    let code = block.split("```sh").nth(1).expect("a sh code block").split("```").next().unwrap();
    code.to_string()
}

fn readme_block() -> String {
    readme_block_named("curl-test")
}

/// Runs a README block with bash in `dir`, against `addr`.
async fn run_block(script: String, addr: std::net::SocketAddr, dir: std::path::PathBuf) -> std::process::Output {
    assert!(script.contains("G=http://127.0.0.1:8080"), "the block starts by naming the server");
    let script = script.replace("G=http://127.0.0.1:8080", &format!("G=http://{addr}"));
    tokio::task::spawn_blocking(move || {
        Command::new("bash").arg("-euo").arg("pipefail").arg("-c").arg(script).current_dir(dir).output()
    })
    .await
    .unwrap()
    .expect("bash runs")
}

#[tokio::test]
async fn readme_transfer_commands_work_as_written() {
    let obj = gazeskin_test_data::read("meshes/mediapipe/canonical_face_model.obj");
    let server = TestServer::start("readme-transfer", |_| {}).await;
    wait_default(&server).await;
    let work = Scratch::new("readme-transfer-work");
    std::fs::write(work.0.join("head.obj"), obj).unwrap();
    // The landmarks the README gives for this mesh.
    let landmarks = r#"{"eye_corners": {"left_outer": 263, "left_inner": 362, "right_inner": 133, "right_outer": 33}}"#;
    let readme = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../README.md")).unwrap();
    assert!(readme.contains(r#""left_outer": 263, "left_inner": 362, "right_inner": 133"#), "README names them");
    std::fs::write(work.0.join("landmarks.json"), landmarks).unwrap();
    let out = run_block(readme_block_named("curl-test:transfer"), server.addr, work.0.clone()).await;
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "README commands failed:\n{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("event: end"), "{stdout}");
    assert!(stdout.contains("\"eye_corner_error_mm\""), "{stdout}");
    let target = gazeskin_shared::target::decode_target(&std::fs::read(work.0.join("hero.gzt")).unwrap()).unwrap();
    assert_eq!(target.n_vertices(), 468);
    assert!(image::load_from_memory(&std::fs::read(work.0.join("hero-skull.png")).unwrap()).is_ok());
    server.stop().await;
}

#[tokio::test]
async fn readme_curl_commands_work_as_written() {
    let server = TestServer::start("readme", |_| {}).await;
    wait_default(&server).await;
    let work = Scratch::new("readme-work");
    // The capture set the README's upload sends (the README makes it with `gazeskin capture`).
    std::fs::write(work.0.join("me.gzc"), crate::support::small_capture_bytes(11)).unwrap();
    let script = readme_block();
    assert!(script.contains("G=http://127.0.0.1:8080"), "the block starts by naming the server");
    let script = script.replace("G=http://127.0.0.1:8080", &format!("G=http://{}", server.addr));
    let out = tokio::task::spawn_blocking({
        let dir = work.0.clone();
        move || Command::new("bash").arg("-euo").arg("pipefail").arg("-c").arg(script).current_dir(dir).output()
    })
    .await
    .unwrap()
    .expect("bash runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "README commands failed:\n{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    // What the commands fetched is real.
    let model = std::fs::read(work.0.join("model.gzm")).unwrap();
    assert!(gazeskin_shared::decode_model(&model).is_ok());
    let png = std::fs::read(work.0.join("skull_depth.png")).unwrap();
    assert!(image::load_from_memory(&png).is_ok());
    assert!(stdout.contains("event: end"), "{stdout}");
    assert!(stdout.contains("\"id\":\"me\""), "{stdout}");
    assert!(stdout.contains("\"openapi\":\"3.0.3\""));
    server.stop().await;
}
