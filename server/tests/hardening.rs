//! Slow and greedy clients against a real server: the header-read and idle timeouts, the connection cap, the
//! upload budget and staging, and the smaller refusals (408 for trickled multipart bodies, weight-0 codings).
//! Each test replays a finding of the attack run; the slow-client ones use timeouts of 1 to 2 s.

use std::time::{Duration, Instant};

use reqwest::StatusCode;
use reqwest::header;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

use crate::http::check_error;
use crate::support::{
    TestServer, cancel_at_once, client, files_under, small_capture, small_capture_bytes, wait_default, wait_job,
};

/// Longest wait for the server to close a connection in these tests: several times the 1 s timeouts they
/// configure, so a loaded machine does not fail them, and far below the minutes the attack run saw.
const CLOSE_WITHIN: Duration = Duration::from_secs(8);

/// What a raw connection saw: the bytes of the answer (empty when closed without one) and when it closed.
struct Closed {
    answer: String,
    after: Duration,
}

/// Reads `stream` until the server closes it (or [`CLOSE_WITHIN`] passes: then it panics).
async fn read_until_closed(stream: &mut TcpStream) -> Closed {
    let start = Instant::now();
    let mut answer = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        let left = CLOSE_WITHIN.saturating_sub(start.elapsed());
        match tokio::time::timeout(left, stream.read(&mut buf)).await {
            Ok(Ok(0)) | Ok(Err(_)) => break,
            Ok(Ok(n)) => answer.extend_from_slice(&buf[..n]),
            Err(_) => panic!("the server kept the connection open for {CLOSE_WITHIN:?}"),
        }
    }
    Closed { answer: String::from_utf8_lossy(&answer).into_owned(), after: start.elapsed() }
}

/// Sends one complete request head (and no body) on a new connection and returns the connection.
async fn send_head(server: &TestServer, head: &str) -> TcpStream {
    let mut stream = TcpStream::connect(server.addr).await.unwrap();
    stream.write_all(head.as_bytes()).await.unwrap();
    stream
}

/// The status code of a raw HTTP/1.1 answer.
fn status_of(answer: &str) -> u16 {
    answer.split(' ').nth(1).and_then(|s| s.parse().ok()).unwrap_or_else(|| panic!("no status line in {answer:?}"))
}

/// One keep-alive request on `stream`, its answer read by Content-Length; the connection stays open.
async fn keep_alive_get(stream: &mut TcpStream, path: &str) -> String {
    stream.write_all(format!("GET {path} HTTP/1.1\r\nHost: t\r\n\r\n").as_bytes()).await.unwrap();
    let mut answer = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        let n = tokio::time::timeout(CLOSE_WITHIN, stream.read(&mut buf)).await.expect("an answer").unwrap();
        assert!(n > 0, "closed before answering");
        answer.extend_from_slice(&buf[..n]);
        let text = String::from_utf8_lossy(&answer).into_owned();
        if let Some(end) = text.find("\r\n\r\n") {
            let length: usize = text[..end]
                .lines()
                .find_map(|l| l.to_ascii_lowercase().strip_prefix("content-length:").map(|v| v.trim().to_string()))
                .and_then(|v| v.parse().ok())
                .unwrap_or(0);
            if answer.len() >= end + 4 + length {
                return text;
            }
        }
    }
}

/// A server without the default subject, with `adjust` applied to its limits.
async fn bare_server(name: &str, adjust: impl FnOnce(&mut gazeskin_server::http::Limits)) -> TestServer {
    TestServer::start(name, |c| {
        c.default_subject = false;
        adjust(&mut c.limits);
    })
    .await
}

/// `POST url` with a MessagePack capture body.
async fn post_capture(url: &str, body: impl Into<reqwest::Body>) -> reqwest::Response {
    client().post(url).header(header::CONTENT_TYPE, "application/msgpack").body(body).send().await.unwrap()
}

async fn health_answers(server: &TestServer) {
    let resp = client().get(server.url("/api/health")).send().await.unwrap();
    assert_eq!(resp.status(), StatusCode::OK);
}

// Regression (issue 17, item 2): a client sending a byte of header a second kept its connection past 120 s.
#[tokio::test]
async fn a_slowloris_head_is_cut_off_at_the_header_timeout() {
    let server = bare_server("slowloris", |l| l.header_read_timeout = Duration::from_secs(1)).await;
    let mut stream = send_head(&server, "GET /api/health HTTP/1.1\r\nHost: t\r\n").await;
    let start = Instant::now();
    let mut cut_off = false;
    while start.elapsed() < CLOSE_WITHIN {
        tokio::time::sleep(Duration::from_millis(200)).await;
        if stream.write_all(b"X-Slow: a\r\n").await.is_err() {
            cut_off = true;
            break;
        }
        let mut buf = [0u8; 256];
        if let Ok(Ok(0) | Err(_)) = tokio::time::timeout(Duration::from_millis(1), stream.read(&mut buf)).await {
            cut_off = true;
            break;
        }
    }
    assert!(cut_off, "a head trickling in for {:?} was not cut off", start.elapsed());
    health_answers(&server).await;
    server.stop().await;
}

// Regression (issue 17, item 2): 500 idle connections all stayed open, also keep-alive ones between requests.
#[tokio::test]
async fn idle_and_keep_alive_connections_are_closed_after_the_header_timeout() {
    let server = bare_server("idle", |l| l.header_read_timeout = Duration::from_secs(1)).await;
    let mut idle = Vec::new();
    for _ in 0..50 {
        idle.push(TcpStream::connect(server.addr).await.unwrap());
    }
    let mut kept = TcpStream::connect(server.addr).await.unwrap();
    assert_eq!(status_of(&keep_alive_get(&mut kept, "/api/health").await), 200);
    let closed = read_until_closed(&mut kept).await;
    assert!(closed.answer.is_empty(), "{}", closed.answer);
    for stream in &mut idle {
        read_until_closed(stream).await;
    }
    health_answers(&server).await;
    server.stop().await;
}

// A request in progress that moves no bytes (here: a body that never comes) is dropped at the idle timeout,
// before the 30 s body deadline this test configures.
#[tokio::test]
async fn a_stalled_request_is_dropped_at_the_idle_timeout() {
    let server = bare_server("stalled", |l| {
        l.idle_timeout = Duration::from_secs(1);
        l.body_deadline = Duration::from_secs(30);
        l.request_timeout = Duration::from_secs(30);
    })
    .await;
    let head =
        "POST /api/subjects HTTP/1.1\r\nHost: t\r\nContent-Type: application/msgpack\r\nContent-Length: 1000\r\n\r\n";
    let mut stream = send_head(&server, head).await;
    let closed = read_until_closed(&mut stream).await;
    assert!(closed.answer.is_empty(), "{}", closed.answer);
    assert!(closed.after < Duration::from_secs(20), "dropped after {:?}", closed.after);
    server.stop().await;
}

// Regression (issue 17, item 2): 20,000 idle sockets exhausted the file descriptors and /api/health stopped
// answering. Beyond the cap a few connections are answered 503 (the health check still answers), silent
// ones make room for new ones; when the flood's connections time out, the server answers as before.
#[tokio::test]
async fn beyond_the_connection_cap_connections_are_shed_and_health_answers() {
    let overflow = gazeskin_server::http::conn::OVERFLOW_CONNECTIONS;
    let server = bare_server("cap", |l| {
        l.max_connections = 4;
        // Regular connections keep their slots for 5 s; overflow ones are closed after 2 s.
        l.header_read_timeout = Duration::from_secs(5);
    })
    .await;
    // Four keep-alive connections hold the four slots.
    let mut held = Vec::new();
    for _ in 0..4 {
        let mut s = TcpStream::connect(server.addr).await.unwrap();
        assert_eq!(status_of(&keep_alive_get(&mut s, "/api/health").await), 200);
        held.push(s);
    }
    let mut shed = send_head(&server, "GET /api/jobs HTTP/1.1\r\nHost: t\r\n\r\n").await;
    let answer = read_until_closed(&mut shed).await.answer;
    assert_eq!(status_of(&answer), 503, "{answer}");
    assert!(answer.to_ascii_lowercase().contains("retry-after: 1"), "{answer}");
    assert!(answer.contains("\"code\":\"busy\"") && answer.contains("too many open connections"), "{answer}");
    let mut health = send_head(&server, "GET /api/health HTTP/1.1\r\nHost: t\r\n\r\n").await;
    let answer = read_until_closed(&mut health).await.answer;
    assert_eq!(status_of(&answer), 200, "{answer}");
    // Idle connections fill the overflow places; a health check still gets through (the oldest silent
    // connection is closed for it), and so do as many again.
    let mut flood = Vec::new();
    for _ in 0..overflow {
        flood.push(TcpStream::connect(server.addr).await.unwrap());
    }
    for _ in 0..overflow {
        let mut health = send_head(&server, "GET /api/health HTTP/1.1\r\nHost: t\r\n\r\n").await;
        let answer = read_until_closed(&mut health).await.answer;
        assert_eq!(status_of(&answer), 200, "{answer}");
    }
    let evicted = read_until_closed(&mut flood[0]).await;
    assert!(evicted.answer.is_empty() && evicted.after < Duration::from_secs(1), "{:?}", evicted.after);
    // Once the flood and the held connections time out, every route answers again.
    for s in flood.iter_mut().chain(held.iter_mut()) {
        read_until_closed(s).await;
    }
    health_answers(&server).await;
    let resp = client().get(server.url("/api/jobs")).send().await.unwrap();
    assert_eq!(resp.status(), StatusCode::OK);
    server.stop().await;
}

/// Files under the data directory's upload staging directory.
fn staged_files(server: &TestServer) -> Vec<(String, u64)> {
    let Ok(entries) = std::fs::read_dir(server.data.0.join("uploads")) else { return Vec::new() };
    entries
        .flatten()
        .map(|e| (e.file_name().to_string_lossy().into_owned(), e.metadata().map(|m| m.len()).unwrap_or(0)))
        .collect()
}

/// Waits until `check` holds for the staged files, for up to [`CLOSE_WITHIN`].
async fn wait_staged(server: &TestServer, what: &str, check: impl Fn(&[(String, u64)]) -> bool) {
    let start = Instant::now();
    while !check(&staged_files(server)) {
        assert!(start.elapsed() < CLOSE_WITHIN, "{what}: staged files {:?}", staged_files(server));
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

// Regression (issue 17, item 4): upload bodies were buffered whole in memory with no bound on how many at
// once (16 uploads of 64 MiB peaked at 980 MiB). A body is now staged on disk as it arrives, the bytes in
// flight across requests are capped (503 with Retry-After beyond), and a staged file goes with its request.
#[tokio::test]
async fn uploads_are_staged_on_disk_under_a_byte_budget_and_removed_with_their_request() {
    let capture = small_capture_bytes(5);
    // 2 MiB: room for the small capture set alone, not beside the stalled upload.
    let budget = 2 << 20;
    assert!(capture.len() < budget);
    let server = bare_server("budget", |l| {
        l.max_upload_bytes_in_flight = budget;
        l.max_capture_bytes = budget;
    })
    .await;
    // An upload that declares most of the budget and sends a first part of its body, then stalls.
    let mut stalled = stalled_upload(&server, budget - 16).await;
    stalled.write_all(&vec![0x80u8; 1 << 20]).await.unwrap();
    // On disk, less at most the staging's 256 KiB write buffer.
    wait_staged(&server, "the first part is staged on disk", |f| f.len() == 1 && f[0].1 >= 768 << 10).await;
    let url = server.url("/api/subjects?id=waits");
    let upload = || post_capture(&url, capture.clone());
    let resp = upload().await;
    assert_eq!(resp.status(), StatusCode::SERVICE_UNAVAILABLE);
    assert_eq!(resp.headers().get(header::RETRY_AFTER).and_then(|v| v.to_str().ok()), Some("2"));
    let body: serde_json::Value = resp.json().await.unwrap();
    assert_eq!(body["error"]["code"], "busy", "{body}");
    assert!(body["error"]["message"].as_str().unwrap().contains("upload bytes"), "{body}");
    // The client goes away: its staged file and its share of the budget go with it.
    drop(stalled);
    wait_staged(&server, "the stalled upload's file is removed", |f| f.is_empty()).await;
    let resp = upload().await;
    assert_eq!(resp.status(), StatusCode::ACCEPTED);
    let job: serde_json::Value = resp.json().await.unwrap();
    let done = wait_job(&server, job["job"]["id"].as_str().unwrap(), Duration::from_secs(120)).await;
    assert_eq!(done["state"], "succeeded", "{done}");
    assert!(staged_files(&server).is_empty(), "{:?}", staged_files(&server));
    server.stop().await;
}

/// Starts an upload that declares `declared` bytes and sends none; returns once it is staging.
async fn stalled_upload(server: &TestServer, declared: usize) -> TcpStream {
    let head = format!(
        "POST /api/subjects HTTP/1.1\r\nHost: t\r\nContent-Type: application/msgpack\r\nContent-Length: {declared}\r\n\r\n"
    );
    let stream = send_head(server, &head).await;
    wait_staged(server, "the stalled upload is staging", |f| f.len() == 1).await;
    stream
}

// A chunked body (no Content-Length) is counted as its chunks arrive: past the budget it gets 503.
#[tokio::test]
async fn a_chunked_upload_past_the_byte_budget_gets_503() {
    let server = bare_server("budget-chunked", |l| {
        l.max_upload_bytes_in_flight = 1 << 20;
        l.max_capture_bytes = 1 << 20;
    })
    .await;
    let stalled = stalled_upload(&server, 768 << 10).await;
    let chunks = futures_util::stream::iter((0..16).map(|_| Ok::<_, std::io::Error>(vec![0x80u8; 32 << 10])));
    let resp = post_capture(&server.url("/api/subjects"), reqwest::Body::wrap_stream(chunks)).await;
    assert_eq!(resp.status(), StatusCode::SERVICE_UNAVAILABLE);
    assert!(resp.headers().contains_key(header::RETRY_AFTER));
    wait_staged(&server, "the refused upload's file is removed", |f| f.len() == 1).await;
    drop(stalled);
    wait_staged(&server, "the stalled upload's file is removed", |f| f.is_empty()).await;
    server.stop().await;
}

// Regression (issue 17, item 4): the job limit applied only after the whole body was read. With every job
// slot taken, an upload is refused from its head alone (this one never sends its 10 MiB body).
#[tokio::test]
async fn an_upload_beyond_the_job_limit_is_refused_before_its_body() {
    let server = TestServer::start("busy-early", |c| {
        c.default_subject = false;
        c.limits.max_concurrent_jobs = 1;
        // Full-size bake so the job holds its slot long enough.
        c.build.bake.resolution = 1024;
    })
    .await;
    let running = post_capture(&server.url("/api/subjects?id=runs"), small_capture_bytes(6)).await;
    let head = "POST /api/subjects?id=later HTTP/1.1\r\nHost: t\r\nContent-Type: application/msgpack\r\nContent-Length: 10485760\r\n\r\n";
    let mut stream = send_head(&server, head).await;
    let closed = read_until_closed(&mut stream).await;
    assert_eq!(status_of(&closed.answer), 503, "{}", closed.answer);
    assert!(closed.answer.contains("job slot"), "{}", closed.answer);
    assert!(staged_files(&server).is_empty(), "{:?}", staged_files(&server));
    cancel_at_once(&server, running).await;
    server.stop().await;
}

/// A multipart body whose mesh part trickles in: a few bytes every 100 ms, for 2 s.
fn trickled_multipart() -> reqwest::Body {
    let chunks = futures_util::stream::unfold(0, |i| async move {
        let chunk = match i {
            0 => b"--XyZ\r\nContent-Disposition: form-data; name=\"mesh\"; filename=\"a.obj\"\r\n\r\n".to_vec(),
            20.. => return None,
            _ => {
                tokio::time::sleep(Duration::from_millis(100)).await;
                b"v 0 0 0\n".to_vec()
            }
        };
        Some((Ok::<_, std::io::Error>(chunk), i + 1))
    });
    reqwest::Body::wrap_stream(chunks)
}

// Regressions (issue 17, item 9): a trickled multipart body got 400 instead of 408; `br;Q=0` and `br;q=0.`
// were taken as accepting brotli.
#[tokio::test]
async fn a_trickled_multipart_body_gets_408_and_weight_zero_codings_are_refused() {
    let server = TestServer::start("multipart-slow", |c| c.limits.body_deadline = Duration::from_millis(500)).await;
    wait_default(&server).await;
    let c = client();
    let resp = c
        .post(server.url("/api/subjects/default/targets"))
        .header(header::CONTENT_TYPE, "multipart/form-data; boundary=XyZ")
        .body(trickled_multipart())
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), StatusCode::REQUEST_TIMEOUT);
    let body: serde_json::Value = resp.json().await.unwrap();
    assert_eq!(body["error"]["code"], "timeout", "{body}");
    wait_staged(&server, "the timed-out upload's file is removed", |f| f.is_empty()).await;
    let encoding = |accept: &'static str| {
        let get = c.get(server.url("/api/subjects/default/model")).header(header::ACCEPT_ENCODING, accept).send();
        async move {
            let resp = get.await.unwrap();
            assert_eq!(resp.status(), StatusCode::OK);
            resp.headers().get(header::CONTENT_ENCODING).map(|v| v.to_str().unwrap().to_string())
        }
    };
    assert_eq!(encoding("br;q=0.5").await.as_deref(), Some("br"), "the model has a brotli variant");
    for refused in ["br;Q=0", "br;q=0.", "br; q=0.000", "br;q=-1", "br;q=x"] {
        assert_eq!(encoding(refused).await, None, "{refused}");
    }
    assert_eq!(encoding("br;Q=0, gzip;q=0.").await, None);
    assert_eq!(encoding("br;q=0, gzip").await.as_deref(), Some("gzip"));
    server.stop().await;
}

/// A `gazeskin serve` child process on an ephemeral port, its log lines collected by a thread.
struct ServeProcess {
    child: std::process::Child,
    addr: std::net::SocketAddr,
    lines: std::sync::mpsc::Receiver<String>,
}

impl ServeProcess {
    /// Starts `gazeskin serve` with `args`, under bash's `ulimit -n max_fds` when given.
    fn start(data: &std::path::Path, args: &[&str], max_fds: Option<u32>) -> ServeProcess {
        use std::io::BufRead;
        let limit = max_fds.map_or(String::new(), |n| format!("ulimit -n {n} && "));
        let mut child = std::process::Command::new("bash")
            .arg("-c")
            .arg(format!("{limit}exec \"$0\" \"$@\""))
            .arg(env!("CARGO_BIN_EXE_gazeskin"))
            .args(["serve", "--addr", "127.0.0.1:0", "--data-dir", data.to_str().unwrap(), "--no-default-subject"])
            .args(args)
            .env("NO_COLOR", "1")
            .env("RUST_LOG", "info")
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::inherit())
            .spawn()
            .expect("the binary runs");
        let (tx, lines) = std::sync::mpsc::channel();
        let stdout = child.stdout.take().unwrap();
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(stdout).lines().map_while(Result::ok) {
                let _ = tx.send(line);
            }
        });
        let listening =
            lines.iter().find(|l| l.contains("gazeskin server listening")).expect("the server says where it listens");
        let addr = listening.split("addr=").nth(1).and_then(|a| a.split_whitespace().next()).unwrap();
        ServeProcess { child, addr: addr.parse().unwrap(), lines }
    }

    fn url(&self, path: &str) -> String {
        format!("http://{}{}", self.addr, path)
    }

    /// CPU time the process has used (user and system), from `/proc/PID/stat` in clock ticks of 10 ms.
    fn cpu_time(&self) -> Duration {
        let stat = std::fs::read_to_string(format!("/proc/{}/stat", self.child.id())).unwrap();
        // The fields after the command name (which is in parentheses): utime and stime are the 12th and 13th.
        let fields: Vec<u64> =
            stat.rsplit(')').next().unwrap().split_whitespace().skip(11).take(2).map(|f| f.parse().unwrap()).collect();
        Duration::from_millis(10 * fields.iter().sum::<u64>())
    }

    /// Stops the process and returns the log lines it wrote after "listening".
    fn stop(mut self) -> Vec<String> {
        let _ = self.child.kill();
        let _ = self.child.wait();
        self.lines.iter().collect()
    }
}

// Regressions (issue 17, item 9): expected 503 refusals were logged at ERROR, and request log lines carried
// whole paths (a 1 MB path made a 1 MB log line).
#[tokio::test]
async fn refusals_are_not_logged_as_errors_and_logged_paths_are_cut() {
    let data = crate::support::Scratch::new("logs");
    // One job slot and a full-size bake: the second upload finds the slot taken.
    let server = ServeProcess::start(&data.0, &["--max-jobs", "1", "--texture-resolution", "1024"], None);
    let c = client();
    // A static path (API paths are logged by their route): the log line would carry it whole.
    let long_path = format!("/{}", "a".repeat(5000));
    let resp = c.get(server.url(&long_path)).send().await.unwrap();
    assert_eq!(resp.status(), StatusCode::NOT_FOUND);
    let mut statuses = Vec::new();
    for id in ["first", "second"] {
        let resp = post_capture(&server.url(&format!("/api/subjects?id={id}")), small_capture_bytes(7)).await;
        statuses.push(resp.status());
    }
    assert_eq!(statuses, [StatusCode::ACCEPTED, StatusCode::SERVICE_UNAVAILABLE]);
    let lines = server.stop();
    assert!(lines.iter().any(|l| l.contains("status=503")), "the refusal is logged: {lines:#?}");
    assert!(!lines.iter().any(|l| l.contains("ERROR")), "{lines:#?}");
    let longest = lines.iter().map(String::len).max().unwrap_or(0);
    assert!(longest < 1000, "a log line of {longest} bytes");
    assert!(lines.iter().any(|l| l.contains(&format!("({} bytes)", long_path.len()))), "{lines:#?}");
}

// Regression (issue 17, item 9): the errors hyper answers by itself (a request it cannot parse, a URI over
// 64 KiB, too many headers) came with no body; they carry the JSON error format like every other error.
#[tokio::test]
async fn the_errors_hyper_answers_itself_have_json_bodies() {
    let server = bare_server("bare-errors", |_| {}).await;
    let many_headers: String = (0..200).map(|i| format!("X-H{i}: v\r\n")).collect();
    let cases = [
        ("GARBAGE\r\n\r\n".to_string(), 400, "bad_request"),
        (format!("GET /{} HTTP/1.1\r\nHost: t\r\n\r\n", "a".repeat(70_000)), 414, "uri_too_long"),
        (format!("GET / HTTP/1.1\r\nHost: t\r\n{many_headers}\r\n"), 431, "headers_too_large"),
    ];
    for (request, status, code) in cases {
        let mut stream = send_head(&server, &request).await;
        let answer = read_until_closed(&mut stream).await.answer;
        assert_eq!(status_of(&answer), status, "{answer}");
        let (head, body) = answer.split_once("\r\n\r\n").unwrap();
        assert!(head.contains("content-type: application/json"), "{answer}");
        assert!(head.contains(&format!("content-length: {}", body.len())), "{answer}");
        let body: serde_json::Value = serde_json::from_str(body).unwrap();
        assert_eq!(body["error"]["code"], code, "{body}");
        assert!(!body["error"]["hint"].as_str().unwrap_or("").is_empty(), "{body}");
    }
    health_answers(&server).await;
    server.stop().await;
}

// Regression (issue 17, item 2): out of file descriptors, every accept fails at once. The server pauses
// between tries instead of spinning a core on them, and answers again once descriptors are free.
#[tokio::test]
async fn out_of_file_descriptors_the_accept_loop_backs_off_and_recovers() {
    let data = crate::support::Scratch::new("emfile");
    // 64 descriptors, and a connection cap far above them: accept itself fails.
    let server = ServeProcess::start(&data.0, &["--max-connections", "1000"], Some(64));
    let mut idle = Vec::new();
    for _ in 0..100 {
        idle.push(TcpStream::connect(server.addr).await.unwrap());
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let (cpu, start) = (server.cpu_time(), Instant::now());
    tokio::time::sleep(Duration::from_secs(2)).await;
    let (used, took) = (server.cpu_time() - cpu, start.elapsed());
    // A loop retrying at once would use a whole core for the whole wait.
    assert!(used < took / 2, "{used:?} of CPU in {took:?} out of descriptors");
    drop(idle);
    let start = Instant::now();
    loop {
        let resp = client().get(server.url("/api/health")).timeout(Duration::from_secs(1)).send().await;
        if resp.is_ok_and(|r| r.status() == StatusCode::OK) {
            break;
        }
        assert!(start.elapsed() < CLOSE_WITHIN, "no answer once the descriptors are free");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let lines = server.stop();
    assert!(lines.iter().any(|l| l.contains("accepting a connection failed")), "{lines:#?}");
}

/// A capture set bent by `bend` (from the small capture), as MessagePack.
fn bent_capture(bend: impl FnOnce(&mut gazeskin_pipeline::capture::CaptureSet)) -> Vec<u8> {
    let mut set = small_capture(6);
    bend(&mut set);
    gazeskin_pipeline::capture::encode_capture(&set).unwrap()
}

// Regression (issue 17, item 8): an empty skull, zero or one frames and a finite but absurd vertex (1e30 mm)
// got 202; the first three jobs ended with "internal error", the last was built. Each is now 422 before a job
// exists, and nothing is stored.
#[tokio::test]
async fn captures_a_fit_cannot_use_are_refused_before_the_job() {
    let server = bare_server("bad-captures", |_| {}).await;
    let before = files_under(&server.data.0);
    let n_frames = small_capture(6).frames.len();
    // 25 frames with the default held_out_every of 5: 20 for training (MIN_TRAIN_FRAMES) and 5 held out.
    assert!(n_frames > 25, "the small capture has {n_frames} frames");
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        (
            "empty skull",
            bent_capture(|s| {
                s.skull.positions_mm.clear();
                s.skull.triangles.clear();
            }),
            "skull has 0 vertices",
        ),
        ("no skull triangles", bent_capture(|s| s.skull.triangles.clear()), "0 triangles"),
        ("no frames", bent_capture(|s| s.frames.clear()), "has 0 frames"),
        ("one frame", bent_capture(|s| s.frames.truncate(1)), "has 1 frames"),
        ("one frame short", bent_capture(|s| s.frames.truncate(24)), "at least 20 training frames"),
        ("absurd skull vertex", bent_capture(|s| s.skull.positions_mm[4] = 1e30), "skull.positions_mm[4] is 1e30"),
        ("absurd rest vertex", bent_capture(|s| s.skin.rest_x_mm[0] = -2e4), "skin.rest_x_mm[0] is -2e4"),
        ("absurd tracked vertex", bent_capture(|s| s.frames[7].skin_u[3] = 1e30), "frame 7: skin_u[3]"),
        ("absurd eye", bent_capture(|s| s.eyes[1].center_mm[2] = 5e5), "eyes[1][2]"),
    ];
    for (what, body, needle) in cases {
        let resp = post_capture(&server.url("/api/subjects?id=bad"), body).await;
        let body = check_error(resp, StatusCode::UNPROCESSABLE_ENTITY, "bad_capture", needle).await;
        println!("{what}: {}", body["error"]["message"]);
    }
    // One at the minimum is accepted (and then cancelled: only the refusals are under test here).
    let resp = post_capture(&server.url("/api/subjects?id=min"), bent_capture(|s| s.frames.truncate(25))).await;
    cancel_at_once(&server, resp).await;
    let after: Vec<String> = files_under(&server.data.0).into_iter().filter(|f| !f.starts_with("jobs/")).collect();
    assert_eq!(after, before.into_iter().filter(|f| !f.starts_with("jobs/")).collect::<Vec<_>>());
    server.stop().await;
}

// Regression (issue 17, item 8): a job that failed said "internal error" while the log had the reason. A
// skull whose vertices all project to one point passes the up-front checks and fails in the bake: the job
// record carries the bake's own message.
#[tokio::test]
async fn a_failed_job_carries_its_real_reason() {
    let server = bare_server("real-reason", |_| {}).await;
    let body = bent_capture(|s| {
        let first: Vec<f32> = s.skull.positions_mm[..3].to_vec();
        for p in s.skull.positions_mm.chunks_exact_mut(3) {
            p.copy_from_slice(&first);
        }
    });
    let resp = post_capture(&server.url("/api/subjects?id=flat"), body).await;
    assert_eq!(resp.status(), StatusCode::ACCEPTED);
    let job: serde_json::Value = resp.json().await.unwrap();
    let done = wait_job(&server, job["job"]["id"].as_str().unwrap(), Duration::from_secs(120)).await;
    assert_eq!(done["state"], "failed", "{done}");
    let error = done["error"].as_str().unwrap_or("");
    assert!(error.contains("span no area"), "the job's error is not the bake's reason: {error:?}");
    assert!(!error.contains("internal error"), "{error:?}");
    server.stop().await;
}

/// Longest a cancel may take to end a job in these tests: the server checks every 20 ms and between rows of
/// the bake and pieces of the store's compression (well under 1 s); twice that second leaves room for a
/// loaded 2-core machine.
const CANCEL_WITHIN: Duration = Duration::from_secs(2);

/// Uploads a capture set, waits for its job to reach `stage`, cancels it there and returns how long the
/// cancel took to end the job (the DELETE sent to the cancelled record seen, polled every 5 ms).
async fn cancel_in_stage(server: &TestServer, stage: &str) -> Duration {
    let resp = post_capture(&server.url(&format!("/api/subjects?id=cancel-{stage}")), small_capture_bytes(8)).await;
    assert_eq!(resp.status(), StatusCode::ACCEPTED);
    let job: serde_json::Value = resp.json().await.unwrap();
    cancel_job_in_stage(server, job["job"]["id"].as_str().unwrap(), stage).await
}

/// Waits for job `id` to reach `stage`, cancels it there and returns how long the cancel took to end it.
async fn cancel_job_in_stage(server: &TestServer, id: &str, stage: &str) -> Duration {
    let url = server.url(&format!("/api/jobs/{id}"));
    let poll = || async { client().get(&url).send().await.unwrap().json::<serde_json::Value>().await.unwrap() };
    let t = Instant::now();
    loop {
        let j = poll().await;
        assert!(!["succeeded", "failed", "cancelled"].contains(&j["state"].as_str().unwrap()), "ended first: {j}");
        if j["stage"] == stage {
            break;
        }
        assert!(t.elapsed() < Duration::from_secs(120), "never reached {stage}: {j}");
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    let t = Instant::now();
    assert_eq!(client().delete(&url).send().await.unwrap().status(), StatusCode::ACCEPTED);
    loop {
        let j = poll().await;
        if j["state"] == "cancelled" {
            return t.elapsed();
        }
        assert_ne!(j["state"], "succeeded", "the cancel did not stop the job: {j}");
        assert!(t.elapsed() < CANCEL_WITHIN, "still {} in {} after {:?}", j["state"], j["stage"], t.elapsed());
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
}

// Regression (issue 17, item 9): a cancel took 6 to 7 s to end a job in the bake and the store stages (the
// texel scan, the PNG encoding and the blobs' compression ran to their end first).
#[tokio::test]
async fn a_cancel_during_the_bake_or_the_store_ends_the_job_at_once() {
    let server = TestServer::start("cancel-latency", |c| {
        c.default_subject = false;
        // Full-size maps, as a real build bakes them: the slowest bake and the largest PNGs to store.
        c.build.bake.resolution = 1024;
        c.build.bake.globe_resolution = 256;
    })
    .await;
    for stage in ["bake", "store"] {
        let took = cancel_in_stage(&server, stage).await;
        println!("cancel during {stage}: cancelled after {:.0} ms", took.as_secs_f64() * 1e3);
    }
    server.stop().await;
}

// Issue 17, item 9, for transfers: the target's store stage compresses its document (3.7 MB for the
// ICT-FaceKit face) with the same cancel checks between pieces as a subject's.
#[tokio::test]
async fn a_cancel_while_a_target_is_stored_ends_its_job_at_once() {
    let server = TestServer::start("cancel-target-store", |c| {
        c.default_face = true;
        c.face = gazeskin_pipeline::character::ict::FaceConfig { albedo_size: 256, seed: 1 };
    })
    .await;
    crate::support::wait_default(&server).await;
    let id = crate::support::job_for(&server, "face").await;
    let took = cancel_job_in_stage(&server, &id, "store").await;
    println!("cancel while the face is stored: cancelled after {:.0} ms", took.as_secs_f64() * 1e3);
    // 8 ms measured; 706 ms when the store compressed the whole document before looking (within
    // CANCEL_WITHIN, so this bound is the one that tells them apart).
    assert!(took < Duration::from_millis(350), "the cancel took {took:?} while the target was stored");
    let target = client().get(server.url("/api/subjects/default/targets/face")).send().await.unwrap();
    assert_eq!(target.status(), StatusCode::NOT_FOUND, "a cancelled transfer left its target");
    server.stop().await;
}

// Issue 17, item 9: a chunk-size line declaring a huge chunk waited the whole body deadline. hyper keeps
// the declared size to itself (no size hint, no limit on chunks), so the server cannot answer 413 on it; what
// it does bound: the chunk reserves nothing of the upload budget (only bytes that arrive count), other
// uploads and the health check go on, and the request ends at the body deadline with 408.
#[tokio::test]
async fn a_huge_declared_chunk_holds_nothing_and_ends_at_the_body_deadline() {
    let server = TestServer::start("huge-chunk", |c| {
        c.default_subject = false;
        c.limits.body_deadline = Duration::from_secs(1);
        c.limits.max_upload_bytes_in_flight = 1 << 20;
        c.limits.max_capture_bytes = 1 << 20;
    })
    .await;
    let head = "POST /api/subjects HTTP/1.1\r\nHost: t\r\nContent-Type: application/msgpack\r\n\
                Transfer-Encoding: chunked\r\n\r\nffffffffffff\r\nab";
    let mut stream = send_head(&server, head).await;
    wait_staged(&server, "the huge chunk is staging", |f| f.len() == 1).await;
    // Its 2 bytes are all it holds: a 768 KiB upload beside it (of a 1 MiB budget) is read whole (422).
    let resp = post_capture(&server.url("/api/subjects"), vec![0x80u8; 768 << 10]).await;
    assert_eq!(resp.status(), StatusCode::UNPROCESSABLE_ENTITY);
    health_answers(&server).await;
    let closed = read_until_closed(&mut stream).await;
    assert_eq!(status_of(&closed.answer), 408, "{}", closed.answer);
    println!("huge chunk answered 408 after {:?} (body deadline 1 s)", closed.after);
    server.stop().await;
}
