//! Servers on an S3 bucket: replicas sharing one bucket on moto's S3 server (loopback): a subject built on
//! one served by another, ids raced, a replica killed mid-job, a job cancelled and followed from a replica
//! that does not run it; and what `gazeskin serve --store` says when the bucket or its credentials are wrong.
//!
//! moto is required: without it these tests fail with the command that installs it, they never skip.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use gazeskin_server::http::ServerConfig;
use gazeskin_server::store::lease::STOPPED_MESSAGE;
use gazeskin_server::store::moto::Moto;
use gazeskin_server::store::s3::{S3Config, S3Store};
use gazeskin_server::store::{Key, ObjectStore, StoreConfig};
use reqwest::{StatusCode, header};
use sha2::{Digest, Sha256};

use crate::http::check_error;
use crate::support::{Scratch, TestServer, client, small_capture_bytes, wait_job};

fn moto() -> &'static Moto {
    Moto::shared().unwrap_or_else(|e| panic!("{e}"))
}

/// A fresh bucket on moto, under prefix `gazeskin`.
fn bucket(name: &str) -> S3Config {
    moto().new_bucket(name, "gazeskin").unwrap_or_else(|e| panic!("{e}"))
}

/// A replica on `s3`: its own scratch data directory (staged uploads), no built-in subject or characters.
async fn replica(name: &str, s3: &S3Config) -> TestServer {
    replica_with(name, s3, |_| {}).await
}

/// [`replica`] with its configuration adjusted.
async fn replica_with(name: &str, s3: &S3Config, adjust: impl FnOnce(&mut ServerConfig)) -> TestServer {
    let s3 = s3.clone();
    TestServer::start(name, move |c: &mut ServerConfig| {
        c.store = StoreConfig::S3(s3);
        c.default_subject = false;
        adjust(c);
    })
    .await
}

/// A replica whose builds bake full-size maps, as a real build does: a bake of seconds, long enough to be
/// reached, cancelled and followed from another replica.
async fn slow_replica(name: &str, s3: &S3Config) -> TestServer {
    replica_with(name, s3, |c| {
        c.build.bake.resolution = 1024;
        c.build.bake.globe_resolution = 256;
    })
    .await
}

/// Uploads subject `id` to `server` and returns its job's id.
async fn start_job(server: &TestServer, id: &str, seed: u64) -> String {
    let resp = upload_subject(server, id, seed).await;
    assert_eq!(resp.status(), StatusCode::ACCEPTED);
    let job: serde_json::Value = resp.json().await.unwrap();
    job["job"]["id"].as_str().unwrap().to_owned()
}

/// Replicas A (full-size bakes: [`slow_replica`]) and B on a fresh bucket `name`, and the id of a job that
/// builds subject `id` on A.
async fn job_on_a_seen_from_b(name: &str, id: &str, seed: u64) -> (S3Config, TestServer, TestServer, String) {
    let s3 = bucket(name);
    let a = slow_replica(&format!("s3-{name}-a"), &s3).await;
    let b = replica(&format!("s3-{name}-b"), &s3).await;
    let job_id = start_job(&a, id, seed).await;
    (s3, a, b, job_id)
}

async fn get_json(server: &TestServer, path: &str) -> serde_json::Value {
    let (status, body) = get_bytes(server, path).await;
    assert_eq!(status, StatusCode::OK, "{path}: {}", String::from_utf8_lossy(&body));
    serde_json::from_slice(&body).unwrap()
}

/// Polls job `job_id` on `server` until it reads `stage` while running.
async fn wait_stage(server: &TestServer, job_id: &str, stage: &str) {
    let t = Instant::now();
    loop {
        let j = get_json(server, &format!("/api/jobs/{job_id}")).await;
        assert!(!["succeeded", "failed", "cancelled"].contains(&j["state"].as_str().unwrap()), "ended first: {j}");
        if j["stage"] == stage {
            return;
        }
        assert!(t.elapsed() < Duration::from_secs(120), "never reached {stage}: {j}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// How long a cancel sent to a replica that does not run the job may take to show as cancelled on both: the
/// running job looks for cancel requests every 0.5 s (`jobs::REMOTE_CANCEL_POLL`) and stops within a
/// fraction of a second of finding one; ten times that leaves room for a loaded 2-core machine and moto.
const REMOTE_CANCEL_WITHIN: Duration = Duration::from_secs(10);

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_running_on_one_replica_is_cancelled_from_another() {
    let (s3, a, b, job_id) = job_on_a_seen_from_b("cancel", "doomed", 12).await;
    let job_url = format!("/api/jobs/{job_id}");
    // In the bake (seconds at 1024 texels), as B reads the record.
    wait_stage(&b, &job_id, "bake").await;
    let t = Instant::now();
    let resp = client().delete(b.url(&job_url)).send().await.unwrap();
    assert_eq!(resp.status(), StatusCode::ACCEPTED);
    let mut seen = Vec::new();
    'wait: loop {
        seen.clear();
        for server in [&a, &b] {
            let j = get_json(server, &job_url).await;
            assert_ne!(j["state"], "succeeded", "the cancel from the other replica did not stop the job: {j}");
            seen.push(j);
        }
        if seen.iter().all(|j| j["state"] == "cancelled") {
            break 'wait;
        }
        assert!(t.elapsed() < REMOTE_CANCEL_WITHIN, "not cancelled on both after {:?}: {seen:?}", t.elapsed());
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    println!(
        "cancelled from the other replica: read cancelled on both after {:.0} ms",
        t.elapsed().as_secs_f64() * 1e3
    );
    for j in &seen {
        assert_eq!(j["error"], "cancelled on request", "{j}");
    }
    // Ended: a second cancel from either replica is refused.
    for server in [&a, &b] {
        let again = client().delete(server.url(&job_url)).send().await.unwrap();
        check_error(again, StatusCode::CONFLICT, "conflict", "has already ended").await;
    }
    // Nothing half-written: no subject record on either replica or in the bucket, no lease or cancel request
    // left, and every blob that is there is whole (its bytes hash to its name).
    for server in [&a, &b] {
        assert_eq!(get_bytes(server, "/api/subjects/doomed").await.0, StatusCode::NOT_FOUND);
    }
    let store = S3Store::open(&s3).unwrap();
    let keys: Vec<String> = store.list("").unwrap().iter().map(|k| k.as_str().to_owned()).collect();
    for key in &keys {
        assert!(
            !key.starts_with("subjects/") && !key.starts_with("leases/") && !key.starts_with("cancels/"),
            "{keys:?}"
        );
        if let Some(hash) = key.strip_prefix("blobs/").filter(|h| !h.contains('.')) {
            let bytes = store.get(&Key::new(key).unwrap()).unwrap().unwrap();
            assert_eq!(hex::encode(Sha256::digest(&bytes)), hash, "{key} is not whole");
        }
    }
    // And the id is free again: built on the other replica.
    let again = start_job(&b, "doomed", 12).await;
    let done = wait_job(&b, &again, Duration::from_secs(120)).await;
    assert_eq!(done["state"], "succeeded", "{done}");
    a.stop().await;
    b.stop().await;
}

/// The events of a server-sent event stream read to its end: `(event, data)` pairs.
fn sse_events(body: &str) -> Vec<(String, serde_json::Value)> {
    body.split("\n\n")
        .filter_map(|block| {
            let field = |name: &str| block.lines().find_map(|l| l.strip_prefix(name)).map(|v| v.trim().to_owned());
            Some((field("event:")?, serde_json::from_str(&field("data:")?).unwrap()))
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_event_stream_on_another_replica_follows_the_job_to_its_end() {
    let (_, a, b, job_id) = job_on_a_seen_from_b("events", "followed", 13).await;
    let resp = client().get(b.url(&format!("/api/jobs/{job_id}/events"))).send().await.unwrap();
    assert_eq!(resp.status(), StatusCode::OK);
    let body = tokio::time::timeout(Duration::from_secs(120), resp.text()).await.expect("the stream ended").unwrap();
    let events = sse_events(&body);
    let names: Vec<&str> = events.iter().map(|(name, _)| name.as_str()).collect();
    let stages: Vec<&str> = events.iter().filter_map(|(_, j)| j["stage"].as_str()).collect();
    // Progress while it runs, in its stages (the record is written at each: at least the bake, which takes
    // seconds, is seen), then one end event with the final record.
    assert!(names.len() >= 3 && names[..names.len() - 1].iter().all(|n| *n == "progress"), "{names:?}");
    assert_eq!(names.last(), Some(&"end"), "{body}");
    assert!(stages.contains(&"bake"), "{stages:?}");
    let (_, last) = events.last().unwrap();
    assert_eq!(last["state"], "succeeded", "{last}");
    assert_eq!(last, &get_json(&a, &format!("/api/jobs/{job_id}")).await, "the end event is the final record");
    a.stop().await;
    b.stop().await;
}

/// Posts a small capture set as subject `id`.
async fn upload_subject(server: &TestServer, id: &str, seed: u64) -> reqwest::Response {
    client()
        .post(server.url(&format!("/api/subjects?id={id}")))
        .header(header::CONTENT_TYPE, "application/msgpack")
        .body(small_capture_bytes(seed))
        .send()
        .await
        .unwrap()
}

async fn get_bytes(server: &TestServer, path: &str) -> (StatusCode, Vec<u8>) {
    let resp = client().get(server.url(path)).send().await.unwrap();
    (resp.status(), resp.bytes().await.unwrap().to_vec())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_subject_built_on_one_replica_is_served_byte_identical_by_another() {
    let s3 = bucket("replicas");
    let a = replica("s3-replica-a", &s3).await;
    let b = replica("s3-replica-b", &s3).await;

    let resp = upload_subject(&a, "shared", 11).await;
    assert_eq!(resp.status(), StatusCode::ACCEPTED);
    let job: serde_json::Value = resp.json().await.unwrap();
    let job_id = job["job"]["id"].as_str().unwrap().to_owned();
    let done = wait_job(&a, &job_id, Duration::from_secs(120)).await;
    assert_eq!(done["state"], "succeeded", "{done}");
    // The job's final record is in the bucket: the other replica answers for it too.
    let (status, seen) = get_bytes(&b, &format!("/api/jobs/{job_id}")).await;
    assert_eq!(status, StatusCode::OK);
    let seen: serde_json::Value = serde_json::from_slice(&seen).unwrap();
    assert_eq!((seen["state"].as_str(), seen["fraction"].as_f64()), (Some("succeeded"), Some(1.0)), "{seen}");

    let (status, meta_a) = get_bytes(&a, "/api/subjects/shared").await;
    assert_eq!(status, StatusCode::OK);
    let (status, meta_b) = get_bytes(&b, "/api/subjects/shared").await;
    assert_eq!(status, StatusCode::OK);
    assert_eq!(meta_a, meta_b, "one record, read by both");
    let meta: serde_json::Value = serde_json::from_slice(&meta_b).unwrap();
    let artifacts = meta["artifacts"].as_array().unwrap();
    assert!(artifacts.len() >= 2, "a model and its maps: {meta}");
    for artifact in artifacts {
        let url = artifact["url"].as_str().unwrap();
        let (status_a, bytes_a) = get_bytes(&a, url).await;
        let (status_b, bytes_b) = get_bytes(&b, url).await;
        assert_eq!((status_a, status_b), (StatusCode::OK, StatusCode::OK), "{url}");
        assert!(!bytes_b.is_empty(), "{url}");
        assert!(
            bytes_a == bytes_b,
            "{url}: {} bytes from the builder, {} from the other",
            bytes_a.len(),
            bytes_b.len()
        );
    }
    // And the precompressed variant, from the replica that did not write it.
    let model =
        client().get(b.url("/api/subjects/shared/model")).header(header::ACCEPT_ENCODING, "br").send().await.unwrap();
    assert_eq!(model.status(), StatusCode::OK);
    assert_eq!(model.headers()[header::CONTENT_ENCODING], "br");
    a.stop().await;
    b.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_replicas_racing_on_one_id_give_one_202_and_one_409() {
    let s3 = bucket("race");
    let a = replica("s3-race-a", &s3).await;
    let b = replica("s3-race-b", &s3).await;
    let (ra, rb) = tokio::join!(upload_subject(&a, "twin", 3), upload_subject(&b, "twin", 4));
    let mut statuses = [ra.status(), rb.status()];
    statuses.sort();
    assert_eq!(statuses, [StatusCode::ACCEPTED, StatusCode::CONFLICT]);
    let (winner, won, lost) = if ra.status() == StatusCode::ACCEPTED { (&a, ra, rb) } else { (&b, rb, ra) };
    let job: serde_json::Value = won.json().await.unwrap();
    let job_id = job["job"]["id"].as_str().unwrap();
    // The loser learns which job holds the id, wherever it runs.
    check_error(lost, StatusCode::CONFLICT, "conflict", &format!("\"twin\" is being made by job {job_id}")).await;
    let done = wait_job(winner, job_id, Duration::from_secs(120)).await;
    assert_eq!(done["state"], "succeeded", "{done}");
    // Once committed, both replicas refuse the id.
    for server in [&a, &b] {
        assert_eq!(upload_subject(server, "twin", 5).await.status(), StatusCode::CONFLICT);
    }
    a.stop().await;
    b.stop().await;
}

/// `gazeskin serve --addr <addr> --store <store>` with only the given AWS variables, no default subject.
fn gazeskin_serve(addr: &str, store: &str, data: &std::path::Path, env: &[(String, String)]) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_gazeskin"));
    cmd.args(["serve", "--addr", addr, "--no-default-subject", "--store", store, "--data-dir"]).arg(data);
    for (key, _) in std::env::vars().filter(|(k, _)| k.starts_with("AWS_")) {
        cmd.env_remove(key);
    }
    cmd.envs(env.iter().map(|(k, v)| (k.as_str(), v.as_str())));
    cmd
}

/// The environment that points a `gazeskin serve` process at moto (its options, as AWS_* variables).
fn moto_env() -> Vec<(String, String)> {
    moto().options().into_iter().map(|(k, v)| (k.to_ascii_uppercase(), v)).collect()
}

/// A child process killed (SIGKILL) and reaped when dropped, so a failing test leaves none behind.
struct Killed(std::process::Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_replica_killed_mid_job_leaves_the_job_failed_as_seen_from_the_survivor() {
    let s3 = bucket("killed");
    let data = Scratch::new("s3-killed");
    let addr = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap();
    let mut env = moto_env();
    // A 1 s lease: the survivor sees the job stopped within about a second of the kill.
    env.push(("GAZESKIN_LEASE_MS".to_owned(), "1000".to_owned()));
    let mut cmd = gazeskin_serve(&addr.to_string(), &s3.url(), &data.0, &env);
    let mut doomed = Killed(cmd.stdout(Stdio::null()).stderr(Stdio::null()).spawn().expect("the binary runs"));
    let url = |path: &str| format!("http://{addr}{path}");
    let t = Instant::now();
    while client().get(url("/api/health")).send().await.is_err() {
        assert!(t.elapsed() < Duration::from_secs(30), "the replica did not start");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let resp = client()
        .post(url("/api/subjects?id=phoenix"))
        .header(header::CONTENT_TYPE, "application/msgpack")
        .body(small_capture_bytes(7))
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), StatusCode::ACCEPTED);
    let job: serde_json::Value = resp.json().await.unwrap();
    let job_id = job["job"]["id"].as_str().unwrap().to_owned();
    // Killed while it runs: the default 1024-texel bake takes seconds, a poll 20 ms.
    loop {
        let j: serde_json::Value =
            client().get(url(&format!("/api/jobs/{job_id}"))).send().await.unwrap().json().await.unwrap();
        match j["state"].as_str() {
            Some("running") => break,
            Some("queued") => tokio::time::sleep(Duration::from_millis(20)).await,
            _ => panic!("the job ended before it could be killed: {j}"),
        }
    }
    doomed.0.kill().unwrap();
    doomed.0.wait().unwrap();

    let survivor = replica("s3-survivor", &s3).await;
    let t = Instant::now();
    let seen = loop {
        let (_, body) = get_bytes(&survivor, &format!("/api/jobs/{job_id}")).await;
        let j: serde_json::Value = serde_json::from_slice(&body).unwrap();
        // Unfinished (its record may still say queued: the dead replica wrote its running state only in its
        // own memory before the first stage boundary) until the lease runs out.
        if !matches!(j["state"].as_str(), Some("running" | "queued")) {
            break j;
        }
        // The lease (1 s) plus a renewal, with room for a slow machine.
        assert!(t.elapsed() < Duration::from_secs(10), "still running 10 s after its replica died: {j}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    assert_eq!(seen["state"], "failed", "{seen}");
    assert_eq!(seen["error"], STOPPED_MESSAGE, "{seen}");
    // Nothing was committed, and the id is free again: submitted to the survivor, it builds.
    assert_eq!(get_bytes(&survivor, "/api/subjects/phoenix").await.0, StatusCode::NOT_FOUND);
    let again = upload_subject(&survivor, "phoenix", 7).await;
    assert_eq!(again.status(), StatusCode::ACCEPTED);
    let job: serde_json::Value = again.json().await.unwrap();
    let done = wait_job(&survivor, job["job"]["id"].as_str().unwrap(), Duration::from_secs(120)).await;
    assert_eq!(done["state"], "succeeded", "{done}");
    survivor.stop().await;
}

/// Runs `gazeskin serve --store <url>` with only the given AWS variables; its stderr once it exits.
fn serve_fails(store: &str, env: &[(&str, String)]) -> String {
    let data = Scratch::new("s3-cli");
    let env: Vec<(String, String)> = env.iter().map(|(k, v)| ((*k).to_owned(), v.clone())).collect();
    let out = gazeskin_serve("127.0.0.1:0", store, &data.0, &env).output().expect("the binary runs");
    assert!(!out.status.success(), "serve started on {store}");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn a_wrong_bucket_endpoint_or_credentials_stop_the_server_with_a_hint() {
    let moto = moto();
    let creds = || {
        vec![
            ("AWS_ACCESS_KEY_ID", "testing".to_owned()),
            ("AWS_SECRET_ACCESS_KEY", "testing".to_owned()),
            ("AWS_REGION", "us-east-1".to_owned()),
            ("AWS_ALLOW_HTTP", "true".to_owned()),
        ]
    };

    let mut env = creds();
    env.push(("AWS_ENDPOINT_URL", moto.endpoint()));
    let err = serve_fails("s3://no-such-bucket/p", &env);
    assert!(err.contains("bucket 'no-such-bucket' does not exist") && err.contains("create it first"), "{err}");

    // A port nothing listens on: bound, then closed.
    let closed = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap();
    let mut env = creds();
    env.push(("AWS_ENDPOINT_URL", format!("http://{closed}")));
    let err = serve_fails("s3://gazeskin/p", &env);
    assert!(err.contains(&format!("cannot reach http://{closed}")) && err.contains("AWS_ENDPOINT_URL"), "{err}");

    let err = serve_fails("s3://gazeskin/p", &[("AWS_ENDPOINT_URL", moto.endpoint())]);
    assert!(err.contains("no usable S3 credentials") && err.contains("AWS_SECRET_ACCESS_KEY"), "{err}");

    let err = serve_fails("gs://gazeskin", &creds());
    assert!(err.contains("does not begin with s3://"), "{err}");
}
