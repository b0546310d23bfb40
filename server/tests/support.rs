//! Shared helpers: a real server on an ephemeral loopback port, an HTTP client, small capture sets.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use gazeskin_pipeline::capture::actor::{ActorConfig, VirtualActor};
use gazeskin_pipeline::capture::{CaptureSet, encode_capture};
use gazeskin_server::http::{ServerConfig, open_state, serve_on};

/// A fresh scratch directory under the system temp dir, removed on drop.
pub(crate) struct Scratch(pub(crate) PathBuf);

impl Scratch {
    pub(crate) fn new(name: &str) -> Scratch {
        static COUNTER: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let n = COUNTER.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        let dir = std::env::temp_dir().join(format!("gazeskin-test-{name}-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Scratch(dir)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A server running in this process on 127.0.0.1:0 with its own data directory.
pub(crate) struct TestServer {
    pub(crate) addr: SocketAddr,
    pub(crate) data: Scratch,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    task: Option<tokio::task::JoinHandle<anyhow::Result<()>>>,
}

/// Texture resolution for tests: small, so a build takes well under a second; the bake itself is tested at
/// full size in its own module and benchmark.
pub(crate) const TEST_TEXTURES: u32 = 64;

pub(crate) fn test_config(data: &std::path::Path) -> ServerConfig {
    let mut config = ServerConfig::new();
    config.data_dir = data.to_path_buf();
    config.build.bake.resolution = TEST_TEXTURES;
    config.build.bake.globe_resolution = TEST_TEXTURES;
    // The default head's transfer adds seconds to every start with the default subject; the tests that want
    // it (`character.rs`) turn it on.
    config.default_head = false;
    config.default_face = false;
    config
}

impl TestServer {
    pub(crate) async fn start(name: &str, adjust: impl FnOnce(&mut ServerConfig)) -> TestServer {
        let data = Scratch::new(name);
        let mut config = test_config(&data.0);
        adjust(&mut config);
        TestServer::start_in(data, config).await
    }

    pub(crate) async fn start_in(data: Scratch, config: ServerConfig) -> TestServer {
        let state = open_state(&config).expect("data directory opens");
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let task = tokio::spawn(serve_on(listener, state, async move {
            let _ = rx.await;
        }));
        TestServer { addr, data, stop: Some(tx), task: Some(task) }
    }

    pub(crate) fn url(&self, path: &str) -> String {
        format!("http://{}{}", self.addr, path)
    }

    /// Signals shutdown and waits for the server to return; the time it took.
    pub(crate) async fn stop(mut self) -> (Scratch, Duration) {
        let t = Instant::now();
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        if let Some(task) = self.task.take() {
            task.await.expect("server task").expect("server ran");
        }
        let data = std::mem::replace(&mut self.data, Scratch(PathBuf::new()));
        (data, t.elapsed())
    }
}

pub(crate) fn client() -> reqwest::Client {
    reqwest::Client::builder().no_gzip().no_brotli().build().unwrap()
}

/// Polls a job until it ends; panics after `limit`.
pub(crate) async fn wait_job(server: &TestServer, job_id: &str, limit: Duration) -> serde_json::Value {
    let t = Instant::now();
    loop {
        let j: serde_json::Value =
            client().get(server.url(&format!("/api/jobs/{job_id}"))).send().await.unwrap().json().await.unwrap();
        let state = j["state"].as_str().unwrap_or("").to_string();
        if ["succeeded", "failed", "cancelled"].contains(&state.as_str()) {
            return j;
        }
        assert!(t.elapsed() < limit, "job {job_id} still {state} after {limit:?}: {j}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Waits for the default subject's build job to succeed.
pub(crate) async fn wait_default(server: &TestServer) {
    let jobs: serde_json::Value = client().get(server.url("/api/jobs")).send().await.unwrap().json().await.unwrap();
    for j in jobs["jobs"].as_array().unwrap() {
        if j["subject_id"] == "default" {
            let done = wait_job(server, j["id"].as_str().unwrap(), Duration::from_secs(120)).await;
            assert_eq!(done["state"], "succeeded", "{done}");
        }
    }
}

/// Takes the 202 answer that started a job, cancels the job at once and waits for it to end cancelled.
pub(crate) async fn cancel_at_once(server: &TestServer, started: reqwest::Response) {
    assert_eq!(started.status(), reqwest::StatusCode::ACCEPTED);
    let job: serde_json::Value = started.json().await.unwrap();
    let id = job["job"]["id"].as_str().unwrap().to_string();
    let resp = client().delete(server.url(&format!("/api/jobs/{id}"))).send().await.unwrap();
    assert_eq!(resp.status(), reqwest::StatusCode::ACCEPTED);
    let done = wait_job(server, &id, Duration::from_secs(120)).await;
    assert_eq!(done["state"], "cancelled", "{done}");
}

/// A small capture set (fewer random frames and blinks than the default session).
pub(crate) fn small_capture(seed: u64) -> CaptureSet {
    let config =
        ActorConfig { seed, n_random_gaze_frames: 10, n_blinks: 2, skin_spacing_mm: 6.0, ..ActorConfig::default() };
    VirtualActor::new(config).unwrap().capture()
}

pub(crate) fn small_capture_bytes(seed: u64) -> Vec<u8> {
    encode_capture(&small_capture(seed)).unwrap()
}

/// Every file under a directory (relative paths), for "nothing was stored" checks.
pub(crate) fn files_under(dir: &std::path::Path) -> Vec<String> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        if let Ok(rd) = std::fs::read_dir(&d) {
            for e in rd.flatten() {
                let p = e.path();
                if p.is_dir() {
                    stack.push(p);
                } else {
                    out.push(p.strip_prefix(dir).unwrap().to_string_lossy().into_owned());
                }
            }
        }
    }
    out.sort();
    out
}

/// The id of the first job for `resource` (a subject or target id) that the server lists, waiting for it to
/// appear (the built-in characters' jobs start once the default subject exists).
pub(crate) async fn job_for(server: &TestServer, resource: &str) -> String {
    let t = std::time::Instant::now();
    loop {
        let jobs: serde_json::Value = client().get(server.url("/api/jobs")).send().await.unwrap().json().await.unwrap();
        if let Some(j) = jobs["jobs"].as_array().unwrap().iter().find(|j| j["subject_id"] == resource) {
            return j["id"].as_str().unwrap().to_string();
        }
        assert!(t.elapsed() < Duration::from_secs(300), "no job for {resource} appeared");
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
}
