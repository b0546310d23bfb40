//! The REST API over real HTTP: every route, caching and conditional requests, uploads and jobs, bad input,
//! the job limit, CORS and graceful shutdown.

use std::collections::BTreeSet;
use std::time::Duration;

use gazeskin_server::http::openapi::ROUTES;
use gazeskin_shared::decode_model;
use reqwest::StatusCode;
use reqwest::header::{self, HeaderValue};

use crate::support::{
    TestServer, cancel_at_once, client, files_under, small_capture, small_capture_bytes, wait_default, wait_job,
};

/// Asserts a JSON error response: status, stable code, and a message containing `needle`; returns the body.
/// Two UV spheres of radius 12 mm, 64 mm apart, each its own object and material: eyeballs without a face.
fn eyeballs_obj() -> String {
    let (n_lat, n_lon) = (12usize, 24usize);
    let mut out = String::new();
    for (k, x) in [32.0f32, -32.0].iter().enumerate() {
        out.push_str(&format!("o eye{k}\nusemtl eye{k}\n"));
        let base = 1 + k * (n_lat + 1) * n_lon;
        for a in 0..=n_lat {
            let theta = std::f32::consts::PI * a as f32 / n_lat as f32;
            for b in 0..n_lon {
                let phi = std::f32::consts::TAU * b as f32 / n_lon as f32;
                let (px, py, pz) = (theta.sin() * phi.cos(), theta.cos(), theta.sin() * phi.sin());
                out.push_str(&format!("v {} {} {}\n", x + 12.0 * px, 12.0 * py, 12.0 * pz));
            }
        }
        for a in 0..n_lat {
            for b in 0..n_lon {
                let i = base + a * n_lon + b;
                let j = base + a * n_lon + (b + 1) % n_lon;
                // The pole rings are one point each: leave out the triangles that would have no area.
                if a > 0 {
                    out.push_str(&format!("f {} {} {}\n", i, j, j + n_lon));
                }
                if a + 1 < n_lat {
                    out.push_str(&format!("f {} {} {}\n", i, j + n_lon, i + n_lon));
                }
            }
        }
    }
    out
}

pub(crate) async fn check_error(
    resp: reqwest::Response,
    status: StatusCode,
    code: &str,
    needle: &str,
) -> serde_json::Value {
    assert_eq!(resp.status(), status, "{:?}", resp.headers());
    let ct = resp.headers().get(header::CONTENT_TYPE).cloned();
    assert_eq!(ct.as_ref().and_then(|v| v.to_str().ok()), Some("application/json"));
    let body: serde_json::Value = resp.json().await.unwrap();
    assert_eq!(body["error"]["code"], code, "{body}");
    let message = body["error"]["message"].as_str().unwrap_or("");
    assert!(message.contains(needle), "message {message:?} lacks {needle:?}");
    assert!(!body["error"]["hint"].as_str().unwrap_or("").is_empty(), "no hint in {body}");
    body
}

fn msgpack() -> HeaderValue {
    HeaderValue::from_static("application/msgpack")
}

#[tokio::test]
async fn default_subject_is_built_and_served_with_caching() {
    let server = TestServer::start("default", |_| {}).await;
    wait_default(&server).await;
    let c = client();

    let list: serde_json::Value = c.get(server.url("/api/subjects")).send().await.unwrap().json().await.unwrap();
    assert_eq!(list["subjects"][0]["id"], "default");

    let meta: serde_json::Value =
        c.get(server.url("/api/subjects/default")).send().await.unwrap().json().await.unwrap();
    let k = meta["n_components"].as_u64().unwrap();
    assert!((1..=16).contains(&k));
    assert!(meta["report"]["reduced_path"]["rms_mm"].as_f64().unwrap() > 0.0);
    assert_eq!(meta["explained_variance"].as_array().unwrap().len(), 16);
    let textures = meta["textures"].as_array().unwrap();
    assert_eq!(textures.len(), 4, "{meta}");
    for a in meta["artifacts"].as_array().unwrap() {
        assert_eq!(a["hash"].as_str().unwrap().len(), 64);
        assert!(a["url"].as_str().unwrap().starts_with("/api/artifacts/"));
    }

    // The reduced model: decodes, carries no full part, strong ETag, revalidated cheaply.
    let resp = c.get(server.url("/api/subjects/default/model")).send().await.unwrap();
    assert_eq!(resp.status(), StatusCode::OK);
    let etag = resp.headers()[header::ETAG].to_str().unwrap().to_string();
    assert!(etag.starts_with('"') && !etag.starts_with("W/"), "{etag}");
    assert_eq!(resp.headers()[header::CACHE_CONTROL], "no-cache");
    let bytes = resp.bytes().await.unwrap();
    let model = decode_model(&bytes).unwrap();
    assert!(model.full.is_none());
    assert_eq!(model.reduced.n_components() as u64, k);
    let resp =
        c.get(server.url("/api/subjects/default/model")).header(header::IF_NONE_MATCH, &etag).send().await.unwrap();
    assert_eq!(resp.status(), StatusCode::NOT_MODIFIED);
    assert!(resp.bytes().await.unwrap().is_empty());

    // Precompressed variants: brotli preferred, gzip next, each with its own strong ETag.
    let br = c
        .get(server.url("/api/subjects/default/model"))
        .header(header::ACCEPT_ENCODING, "gzip, br")
        .send()
        .await
        .unwrap();
    assert_eq!(br.headers()[header::CONTENT_ENCODING], "br");
    assert_ne!(br.headers()[header::ETAG].to_str().unwrap(), etag);
    let compressed = br.bytes().await.unwrap();
    assert!(compressed.len() < bytes.len());
    let mut plain = Vec::new();
    brotli::BrotliDecompress(&mut compressed.as_ref(), &mut plain).unwrap();
    assert_eq!(plain, bytes);
    let gz =
        c.get(server.url("/api/subjects/default/model")).header(header::ACCEPT_ENCODING, "gzip").send().await.unwrap();
    assert_eq!(gz.headers()[header::CONTENT_ENCODING], "gzip");

    // Ranges.
    let part =
        c.get(server.url("/api/subjects/default/model")).header(header::RANGE, "bytes=0-99").send().await.unwrap();
    assert_eq!(part.status(), StatusCode::PARTIAL_CONTENT);
    assert_eq!(part.headers()[header::CONTENT_RANGE], format!("bytes 0-99/{}", bytes.len()));
    assert_eq!(part.bytes().await.unwrap(), bytes.slice(0..100));
    let tail =
        c.get(server.url("/api/subjects/default/model")).header(header::RANGE, "bytes=-10").send().await.unwrap();
    assert_eq!(tail.bytes().await.unwrap(), bytes.slice(bytes.len() - 10..));
    let bad = c
        .get(server.url("/api/subjects/default/model"))
        .header(header::RANGE, "bytes=999999999-")
        .send()
        .await
        .unwrap();
    check_error(bad, StatusCode::RANGE_NOT_SATISFIABLE, "range_not_satisfiable", "outside").await;

    // Textures are 16-bit PNGs of the advertised size (the skull normal map 8-bit); the immutable URL caches for
    // a year.
    for t in textures {
        let name = t["name"].as_str().unwrap();
        let resp = c.get(server.url(&format!("/api/subjects/default/textures/{name}"))).send().await.unwrap();
        assert_eq!(resp.headers()[header::CONTENT_TYPE], "image/png");
        let png = resp.bytes().await.unwrap();
        let img = image::load_from_memory(&png).unwrap();
        assert_eq!(img.width() as u64, t["info"]["width"].as_u64().unwrap());
        let bits = if name == "skull_normal.png" { image::ColorType::Rgb8 } else { image::ColorType::L16 };
        assert_eq!(img.color(), bits, "{name}");
        let imm = c.get(server.url(t["immutable_url"].as_str().unwrap())).send().await.unwrap();
        assert_eq!(imm.headers()[header::CACHE_CONTROL], "public, max-age=31536000, immutable");
        let tag = imm.headers()[header::ETAG].clone();
        assert_eq!(imm.bytes().await.unwrap(), png);
        let again = c
            .get(server.url(t["immutable_url"].as_str().unwrap()))
            .header(header::IF_NONE_MATCH, tag)
            .send()
            .await
            .unwrap();
        assert_eq!(again.status(), StatusCode::NOT_MODIFIED);
    }
    let full = c.get(server.url("/api/subjects/default/files/model-full.gzm")).send().await.unwrap();
    assert!(decode_model(&full.bytes().await.unwrap()).unwrap().full.is_some());
    server.stop().await;
}

#[tokio::test]
async fn every_route_is_documented_and_answers() {
    let server = TestServer::start("routes", |_| {}).await;
    wait_default(&server).await;
    let c = client();
    let doc: serde_json::Value = c.get(server.url("/api/openapi.json")).send().await.unwrap().json().await.unwrap();
    assert_eq!(doc["openapi"], "3.0.3");
    let documented: BTreeSet<(String, String)> = doc["paths"]
        .as_object()
        .unwrap()
        .iter()
        .flat_map(|(p, ops)| ops.as_object().unwrap().keys().map(move |m| (m.clone(), p.clone())))
        .collect();
    let routed: BTreeSet<(String, String)> =
        ROUTES.iter().map(|r| (r.method.to_string(), r.path.to_string())).collect();
    assert_eq!(documented, routed);
    let meta: serde_json::Value =
        c.get(server.url("/api/subjects/default")).send().await.unwrap().json().await.unwrap();
    let hash = meta["artifacts"][0]["hash"].as_str().unwrap().to_string();
    let jobs: serde_json::Value = c.get(server.url("/api/jobs")).send().await.unwrap().json().await.unwrap();
    let job = jobs["jobs"][0]["id"].as_str().unwrap().to_string();
    for r in ROUTES {
        let path = r
            .path
            .replace("{hash}", &hash)
            .replace("{name}", if r.path.contains("artifacts") { "model.gzm" } else { "skull_depth.png" })
            .replace("{id}", if r.path.starts_with("/api/jobs") { &job } else { "default" })
            .replace("{target}", "nobody");
        let resp = match r.method {
            "get" => c.get(server.url(&path)).send().await.unwrap(),
            // A POST without a body and a DELETE of a finished job answer with their own errors, not 404.
            "post" => c.post(server.url(&path)).header(header::CONTENT_TYPE, msgpack()).send().await.unwrap(),
            "delete" => c.delete(server.url(&path)).send().await.unwrap(),
            m => panic!("method {m}"),
        };
        let status = resp.status();
        let expected = match r.method {
            // No target exists on this server: its routes answer with their own 404 ("has no target").
            "get" if r.path.contains("{target}") => status == StatusCode::NOT_FOUND,
            "get" => status.is_success(),
            // A POST without a body answers with its own error, not 404: 400 for capture sets, 415 for the
            // multipart target upload.
            "post" => status == StatusCode::BAD_REQUEST || status == StatusCode::UNSUPPORTED_MEDIA_TYPE,
            _ => status == StatusCode::CONFLICT,
        };
        assert!(expected, "{} {path}: {status} {}", r.method, resp.text().await.unwrap());
    }
    // An unknown API path is a JSON 404, and a known path with the wrong method a JSON 405.
    check_error(
        c.get(server.url("/api/nothing")).send().await.unwrap(),
        StatusCode::NOT_FOUND,
        "not_found",
        "no API route",
    )
    .await;
    check_error(
        c.put(server.url("/api/subjects")).send().await.unwrap(),
        StatusCode::METHOD_NOT_ALLOWED,
        "method_not_allowed",
        "method",
    )
    .await;
    // CORS for GETs from any origin.
    let resp = c.get(server.url("/api/subjects")).header(header::ORIGIN, "http://example.test").send().await.unwrap();
    assert_eq!(resp.headers()[header::ACCESS_CONTROL_ALLOW_ORIGIN], "*");
    // The browser page is served at /.
    let page = c.get(server.url("/")).send().await.unwrap();
    assert_eq!(page.status(), StatusCode::OK);
    assert!(page.text().await.unwrap().contains("gazeskin"));
    server.stop().await;
}

#[tokio::test]
async fn upload_builds_a_subject_with_progress_events() {
    let server = TestServer::start("upload", |c| c.default_subject = false).await;
    let c = client();
    let resp = c
        .post(server.url("/api/subjects?id=alice&name=Alice%20A."))
        .header(header::CONTENT_TYPE, msgpack())
        .body(small_capture_bytes(5))
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), StatusCode::ACCEPTED);
    let location = resp.headers()[header::LOCATION].to_str().unwrap().to_string();
    let body: serde_json::Value = resp.json().await.unwrap();
    let job = body["job"]["id"].as_str().unwrap().to_string();
    assert_eq!(location, format!("/api/jobs/{job}"));
    // Server-sent events: progress events with stage and fraction, then one end event.
    let events = c.get(server.url(&format!("/api/jobs/{job}/events"))).send().await.unwrap();
    assert_eq!(events.headers()[header::CONTENT_TYPE], "text/event-stream");
    let text = tokio::time::timeout(Duration::from_secs(120), events.text()).await.expect("stream ends").unwrap();
    let datas: Vec<serde_json::Value> =
        text.lines().filter_map(|l| l.strip_prefix("data: ")).map(|d| serde_json::from_str(d).unwrap()).collect();
    let last = datas.last().expect("at least one event");
    assert_eq!(last["state"], "succeeded", "{text}");
    assert!(text.contains("event: end"));
    assert!(datas.iter().all(|d| (0.0..=1.0).contains(&d["fraction"].as_f64().unwrap())));
    let meta: serde_json::Value = c.get(server.url("/api/subjects/alice")).send().await.unwrap().json().await.unwrap();
    assert_eq!(meta["name"], "Alice A.");
    // The same id again is a conflict; an ended job's event stream is one end event.
    let again = c
        .post(server.url("/api/subjects?id=alice"))
        .header(header::CONTENT_TYPE, msgpack())
        .body(small_capture_bytes(5))
        .send()
        .await
        .unwrap();
    check_error(again, StatusCode::CONFLICT, "conflict", "alice").await;
    let replay = c.get(server.url(&format!("/api/jobs/{job}/events"))).send().await.unwrap().text().await.unwrap();
    assert_eq!(replay.matches("data: ").count(), 1);
    // JSON capture sets are accepted too.
    let json = gazeskin_pipeline::capture::encode_capture_json(&small_capture(6)).unwrap();
    let resp = c
        .post(server.url("/api/subjects"))
        .header(header::CONTENT_TYPE, "application/json")
        .body(json)
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), StatusCode::ACCEPTED);
    let job: serde_json::Value = resp.json().await.unwrap();
    let done = wait_job(&server, job["job"]["id"].as_str().unwrap(), Duration::from_secs(120)).await;
    assert_eq!(done["state"], "succeeded", "{done}");
    server.stop().await;
}

#[tokio::test]
async fn bad_input_is_rejected_with_a_hint_and_nothing_is_stored() {
    let server = TestServer::start("bad", |c| {
        c.default_subject = false;
        c.limits.max_capture_bytes = 4 << 20;
    })
    .await;
    let c = client();
    let before = files_under(&server.data.0);
    let post = |body: Vec<u8>, ct: &'static str| {
        c.post(server.url("/api/subjects")).header(header::CONTENT_TYPE, ct).body(body).send()
    };
    // Oversize with a Content-Length.
    check_error(
        post(vec![0x80; 5 << 20], "application/msgpack").await.unwrap(),
        StatusCode::PAYLOAD_TOO_LARGE,
        "payload_too_large",
        "larger",
    )
    .await;
    // Oversize and chunked (no Content-Length).
    let chunks: Vec<Result<Vec<u8>, std::io::Error>> = (0..80).map(|_| Ok(vec![0u8; 64 << 10])).collect();
    let body = reqwest::Body::wrap_stream(futures_util::stream::iter(chunks));
    let resp =
        c.post(server.url("/api/subjects")).header(header::CONTENT_TYPE, msgpack()).body(body).send().await.unwrap();
    check_error(resp, StatusCode::PAYLOAD_TOO_LARGE, "payload_too_large", "larger").await;
    // Truncated MessagePack.
    let bytes = small_capture_bytes(2);
    assert!(bytes.len() < 4 << 20, "the small capture fits the limit: {} bytes", bytes.len());
    check_error(
        post(bytes[..bytes.len() / 2].to_vec(), "application/msgpack").await.unwrap(),
        StatusCode::UNPROCESSABLE_ENTITY,
        "bad_capture",
        "truncated",
    )
    .await;
    // Wrong version.
    let mut set = small_capture(2);
    set.format_version = 7;
    let wrong = gazeskin_pipeline::capture::encode_capture(&set).unwrap();
    check_error(
        post(wrong, "application/msgpack").await.unwrap(),
        StatusCode::UNPROCESSABLE_ENTITY,
        "bad_capture",
        "version 7",
    )
    .await;
    // Non-finite numbers in a frame.
    let mut set = small_capture(2);
    set.frames[3].skin_u[10] = f32::NAN;
    let nan = gazeskin_pipeline::capture::encode_capture(&set).unwrap();
    check_error(
        post(nan, "application/msgpack").await.unwrap(),
        StatusCode::UNPROCESSABLE_ENTITY,
        "bad_capture",
        "frame 3",
    )
    .await;
    // Wrong content type, empty body, body not matching its type.
    check_error(
        post(bytes.clone(), "application/x-www-form-urlencoded").await.unwrap(),
        StatusCode::UNSUPPORTED_MEDIA_TYPE,
        "unsupported_media_type",
        "x-www-form-urlencoded",
    )
    .await;
    check_error(
        post(Vec::new(), "application/msgpack").await.unwrap(),
        StatusCode::BAD_REQUEST,
        "empty_body",
        "no body",
    )
    .await;
    check_error(
        post(bytes.clone(), "application/json").await.unwrap(),
        StatusCode::BAD_REQUEST,
        "content_type_mismatch",
        "Content-Type",
    )
    .await;
    // Bad ids, traversal, unknown query parameters, bad hashes.
    // ("..": clients normalize it away before sending; "..." and an encoded traversal reach the server.)
    for id in ["Bad_Id", "...", "a%2F..%2F..%2Fetc", "-x"] {
        let resp = c.get(server.url(&format!("/api/subjects/{id}"))).send().await.unwrap();
        check_error(resp, StatusCode::BAD_REQUEST, "bad_id", "not valid").await;
    }
    let resp = c
        .post(server.url("/api/subjects?id=../../x"))
        .header(header::CONTENT_TYPE, msgpack())
        .body(bytes.clone())
        .send()
        .await
        .unwrap();
    check_error(resp, StatusCode::BAD_REQUEST, "bad_id", "not valid").await;
    let resp = c
        .post(server.url("/api/subjects?colour=red"))
        .header(header::CONTENT_TYPE, msgpack())
        .body(bytes.clone())
        .send()
        .await
        .unwrap();
    check_error(resp, StatusCode::BAD_REQUEST, "bad_query", "colour").await;
    let resp = c.get(server.url("/api/artifacts/xyz/model.gzm")).send().await.unwrap();
    check_error(resp, StatusCode::BAD_REQUEST, "bad_hash", "not a content hash").await;
    let resp = c.get(server.url("/api/subjects/nobody")).send().await.unwrap();
    check_error(resp, StatusCode::NOT_FOUND, "not_found", "no subject").await;
    // Nothing was stored by any of these requests.
    assert_eq!(files_under(&server.data.0), before);
    server.stop().await;
}

#[tokio::test]
async fn uploads_beyond_the_job_limit_get_503_with_retry_after() {
    let server = TestServer::start("busy", |c| {
        c.default_subject = false;
        c.limits.max_concurrent_jobs = 1;
    })
    .await;
    let c = client();
    let bytes = small_capture_bytes(3);
    let sends: Vec<_> = (0..4)
        .map(|i| {
            c.post(server.url(&format!("/api/subjects?id=busy-{i}")))
                .header(header::CONTENT_TYPE, msgpack())
                .body(bytes.clone())
                .send()
        })
        .collect();
    let responses = futures_util::future::join_all(sends).await;
    let mut accepted = Vec::new();
    let mut busy = 0;
    for r in responses {
        let r = r.unwrap();
        match r.status() {
            StatusCode::ACCEPTED => accepted.push(r.json::<serde_json::Value>().await.unwrap()),
            StatusCode::SERVICE_UNAVAILABLE => {
                assert!(r.headers().contains_key(header::RETRY_AFTER));
                check_error(r, StatusCode::SERVICE_UNAVAILABLE, "busy", "job slot").await;
                busy += 1;
            }
            s => panic!("unexpected {s}"),
        }
    }
    // One slot: the first accepted job holds it for its whole build (about a second).
    assert!(!accepted.is_empty() && busy >= 1, "{} accepted, {busy} busy", accepted.len());
    for a in &accepted {
        wait_job(&server, a["job"]["id"].as_str().unwrap(), Duration::from_secs(120)).await;
    }
    server.stop().await;
}

#[tokio::test]
async fn cancelled_jobs_and_shutdown_leave_no_subject() {
    let server = TestServer::start("cancel", |c| {
        c.default_subject = false;
        // Full-size bake so the job runs long enough to be cancelled mid-way.
        c.build.bake.resolution = 1024;
    })
    .await;
    let c = client();
    let resp = c
        .post(server.url("/api/subjects?id=gone"))
        .header(header::CONTENT_TYPE, msgpack())
        .body(small_capture_bytes(4))
        .send()
        .await
        .unwrap();
    cancel_at_once(&server, resp).await;
    check_error(
        c.get(server.url("/api/subjects/gone")).send().await.unwrap(),
        StatusCode::NOT_FOUND,
        "not_found",
        "gone",
    )
    .await;
    // A job running at shutdown is cancelled, and the server stops within its grace period.
    let resp = c
        .post(server.url("/api/subjects?id=late"))
        .header(header::CONTENT_TYPE, msgpack())
        .body(small_capture_bytes(4))
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), StatusCode::ACCEPTED);
    let (data, took) = server.stop().await;
    // 10 s grace plus 2 s for connections (Limits::default).
    assert!(took < Duration::from_secs(13), "shutdown took {took:?}");
    let mut config = crate::support::test_config(&data.0);
    config.default_subject = false;
    let restarted = TestServer::start_in(data, config).await;
    let c = client();
    check_error(
        c.get(restarted.url("/api/subjects/late")).send().await.unwrap(),
        StatusCode::NOT_FOUND,
        "not_found",
        "late",
    )
    .await;
    let jobs: serde_json::Value = c.get(restarted.url("/api/jobs")).send().await.unwrap().json().await.unwrap();
    for j in jobs["jobs"].as_array().unwrap() {
        assert!(["cancelled", "failed", "succeeded"].contains(&j["state"].as_str().unwrap()), "{j}");
    }
    restarted.stop().await;
}

#[tokio::test]
async fn a_body_that_trickles_in_hits_the_body_deadline() {
    let server = TestServer::start("slow", |c| {
        c.default_subject = false;
        c.limits.body_deadline = Duration::from_millis(500);
    })
    .await;
    let chunks = futures_util::stream::unfold(0, |i| async move {
        if i >= 20 {
            return None;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
        Some((Ok::<_, std::io::Error>(vec![0x80u8; 16]), i + 1))
    });
    let resp = client()
        .post(server.url("/api/subjects"))
        .header(header::CONTENT_TYPE, msgpack())
        .body(reqwest::Body::wrap_stream(chunks))
        .send()
        .await
        .unwrap();
    check_error(resp, StatusCode::REQUEST_TIMEOUT, "timeout", "deadline").await;
    server.stop().await;
}

/// The real mesh at `rel` under the repository's test data (`tests/data/meshes`).
fn real_mesh(rel: &str) -> Vec<u8> {
    gazeskin_test_data::read(&format!("meshes/{rel}"))
}

#[tokio::test]
async fn a_character_mesh_is_transferred_over_multipart_and_bad_meshes_are_refused() {
    let obj = real_mesh("mediapipe/canonical_face_model.obj");
    let server = TestServer::start("target", |c| {
        c.limits.max_mesh_vertices = 1000;
        c.limits.max_mesh_faces = 2000;
    })
    .await;
    wait_default(&server).await;
    let c = client();
    let url = server.url("/api/subjects/default/targets");
    let landmarks = r#"{"eye_corners": {"left_outer": 263, "left_inner": 362, "right_inner": 133, "right_outer": 33}}"#;
    let form = reqwest::multipart::Form::new()
        .part("mesh", reqwest::multipart::Part::bytes(obj.clone()).file_name("face.obj"))
        .part("landmarks", reqwest::multipart::Part::text(landmarks))
        .text("id", "mp");
    let resp = c.post(&url).multipart(form).send().await.unwrap();
    assert_eq!(resp.status(), StatusCode::ACCEPTED);
    let job: serde_json::Value = resp.json().await.unwrap();
    let done = wait_job(&server, job["job"]["id"].as_str().unwrap(), Duration::from_secs(120)).await;
    assert_eq!(done["state"], "succeeded", "{done}");
    let meta: serde_json::Value =
        c.get(server.url("/api/subjects/default/targets/mp")).send().await.unwrap().json().await.unwrap();
    assert!(
        meta["report"]["eye_corner_error_mm"].as_array().unwrap().iter().all(|e| e.as_f64().unwrap() < 1.0),
        "{meta}"
    );
    let doc = c.get(server.url("/api/subjects/default/targets/mp/model")).send().await.unwrap().bytes().await.unwrap();
    let target = gazeskin_shared::target::decode_target(&doc).unwrap();
    assert_eq!(target.n_vertices(), 468);
    let png = c.get(server.url("/api/subjects/default/targets/mp/files/skull_depth.png")).send().await.unwrap();
    assert_eq!(png.status(), StatusCode::OK);
    let before = files_under(&server.data.0);
    // Without landmarks a face whose eyes are covered by triangles cannot be aligned: the error says how.
    let form = reqwest::multipart::Form::new()
        .part("mesh", reqwest::multipart::Part::bytes(obj.clone()).file_name("face.obj"));
    let resp = c.post(&url).multipart(form).send().await.unwrap();
    check_error(resp, StatusCode::UNPROCESSABLE_ENTITY, "eye_region_not_found", "landmarks").await;
    // Two eyeballs and nothing else: no lids to animate, refused before a job. Alone they are too small for a
    // head, and the importer says why; with an unused vertex 200 mm away (a head's extent) the check before the
    // job does, with landmarks or without.
    let eyes_only = eyeballs_obj();
    let eyes_far = format!("{eyes_only}v 0 200 0\n");
    let corners = r#"{"eye_corners": {"left_outer": 0, "left_inner": 1, "right_inner": 300, "right_outer": 301}}"#;
    for (mesh, landmarks, code) in
        [(&eyes_only, None, "bad_mesh"), (&eyes_far, None, "no_skin"), (&eyes_far, Some(corners), "no_skin")]
    {
        let mut form = reqwest::multipart::Form::new()
            .part("mesh", reqwest::multipart::Part::bytes(mesh.clone().into_bytes()).file_name("eyes.obj"));
        if let Some(l) = landmarks {
            form = form.part("landmarks", reqwest::multipart::Part::text(l));
        }
        let resp = c.post(&url).multipart(form).send().await.unwrap();
        check_error(resp, StatusCode::UNPROCESSABLE_ENTITY, code, "eyeballs only").await;
    }
    // Bad coordinates, a landmark out of range, a missing mesh field, not multipart.
    let form = reqwest::multipart::Form::new().part(
        "mesh",
        reqwest::multipart::Part::bytes(b"v NaN 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n".to_vec()).file_name("x.obj"),
    );
    check_error(c.post(&url).multipart(form).send().await.unwrap(), StatusCode::UNPROCESSABLE_ENTITY, "bad_mesh", "")
        .await;
    let form = reqwest::multipart::Form::new()
        .part("mesh", reqwest::multipart::Part::bytes(obj.clone()).file_name("face.obj"))
        .part(
            "landmarks",
            reqwest::multipart::Part::text(
                r#"{"eye_corners": {"left_outer": 99999, "left_inner": 362, "right_inner": 133, "right_outer": 33}}"#,
            ),
        );
    check_error(
        c.post(&url).multipart(form).send().await.unwrap(),
        StatusCode::UNPROCESSABLE_ENTITY,
        "bad_landmarks",
        "99999",
    )
    .await;
    // Bad meshes seen in the wild, each refused with the importer's message and a hint.
    let tri = "v 0 0 0\nv 200 0 0\nv 0 150 0\n";
    let many: String = (0..1001).map(|i| format!("v {i} 0 0\n")).collect::<String>() + "f 1 2 3\n";
    let outside = [b"mtllib ../../etc/passwd\n".as_slice(), &obj].concat();
    let cases: [(Vec<u8>, &str); 12] = [
        (format!("{tri}f 1 2 4\n").into_bytes(), "only 3 are defined"),
        (format!("{tri}f 0 1 2\n").into_bytes(), "index 0"),
        (format!("{tri}f -99999999 1 2\n").into_bytes(), "-99999999"),
        (b"v 0 0 0\nv inf 0 0\nv 0 150 0\nf 1 2 3\n".to_vec(), "vertex 1"),
        (b"v 0 0 0\nv 1e39 0 0\nv 0 150 0\nf 1 2 3\n".to_vec(), "vertex 1"),
        (Vec::new(), "empty"),
        (b"v 0 0 0\n\x01\x02\x03\n".to_vec(), "binary data"),
        (format!("f 1 2 3\n{tri}").into_bytes(), "before any vertex"),
        (outside, "outside the mesh's folder"),
        (many.into_bytes(), "limit of 1000"),
        (b"v 0 0 0\nv 100 0 0\nv 200 0 0\nf 1 2 3\n".to_vec(), "degenerate"),
        (b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR".to_vec(), "not text"),
    ];
    for (bytes, needle) in cases {
        let form = reqwest::multipart::Form::new()
            .part("mesh", reqwest::multipart::Part::bytes(bytes).file_name("head.obj"))
            .part("landmarks", reqwest::multipart::Part::text(landmarks));
        check_error(
            c.post(&url).multipart(form).send().await.unwrap(),
            StatusCode::UNPROCESSABLE_ENTITY,
            "bad_mesh",
            needle,
        )
        .await;
    }
    let form = reqwest::multipart::Form::new().text("name", "nothing");
    check_error(c.post(&url).multipart(form).send().await.unwrap(), StatusCode::BAD_REQUEST, "missing_mesh", "no mesh")
        .await;
    let resp = c.post(&url).header(header::CONTENT_TYPE, "application/json").body("{}").send().await.unwrap();
    check_error(resp, StatusCode::UNSUPPORTED_MEDIA_TYPE, "unsupported_media_type", "application/json").await;
    assert_eq!(files_under(&server.data.0), before, "rejected uploads store nothing");
    // Two uploads of one id at the same moment: one job, one 409; the first target stays as it was.
    let twin = |_| {
        let form = reqwest::multipart::Form::new()
            .part("mesh", reqwest::multipart::Part::bytes(obj.clone()).file_name("face.obj"))
            .part("landmarks", reqwest::multipart::Part::text(landmarks))
            .text("id", "mp-twin");
        c.post(&url).multipart(form).send()
    };
    let statuses = futures_util::future::join_all((0..2).map(twin)).await;
    let mut statuses: Vec<StatusCode> = statuses.into_iter().map(|r| r.unwrap().status()).collect();
    statuses.sort();
    assert_eq!(statuses, [StatusCode::ACCEPTED, StatusCode::CONFLICT]);
    server.stop().await;
}

#[tokio::test]
async fn uploads_of_one_id_at_the_same_moment_start_one_job() {
    let server = TestServer::start("same-id", |c| {
        c.default_subject = false;
        c.limits.max_concurrent_jobs = 8;
    })
    .await;
    let c = client();
    let bytes = small_capture_bytes(3);
    let send = || {
        c.post(server.url("/api/subjects?id=twin")).header(header::CONTENT_TYPE, msgpack()).body(bytes.clone()).send()
    };
    let responses = futures_util::future::join_all((0..6).map(|_| send())).await;
    let mut accepted = Vec::new();
    for r in responses {
        let r = r.unwrap();
        match r.status() {
            StatusCode::ACCEPTED => accepted.push(r.json::<serde_json::Value>().await.unwrap()),
            StatusCode::CONFLICT => {
                check_error(r, StatusCode::CONFLICT, "conflict", "twin").await;
            }
            s => panic!("unexpected {s}"),
        }
    }
    assert_eq!(accepted.len(), 1, "{accepted:?}");
    let done = wait_job(&server, accepted[0]["job"]["id"].as_str().unwrap(), Duration::from_secs(120)).await;
    assert_eq!(done["state"], "succeeded", "{done}");
    let created = c.get(server.url("/api/subjects/twin")).send().await.unwrap().text().await.unwrap();
    // Once stored, the id stays taken, and the record is the one the job wrote.
    check_error(send().await.unwrap(), StatusCode::CONFLICT, "conflict", "twin").await;
    assert_eq!(c.get(server.url("/api/subjects/twin")).send().await.unwrap().text().await.unwrap(), created);
    server.stop().await;
}

#[tokio::test]
async fn cancelled_and_failed_transfers_leave_no_artifacts() {
    let ict = real_mesh("ict-facekit/generic_neutral_mesh.obj");
    let face = real_mesh("mediapipe/canonical_face_model.obj");
    let server = TestServer::start("target-cancel", |_| {}).await;
    wait_default(&server).await;
    let c = client();
    let url = server.url("/api/subjects/default/targets");
    // Job records are kept (they say what happened); artifacts and target records must not be.
    let stored = || files_under(&server.data.0).into_iter().filter(|f| !f.starts_with("jobs")).collect::<Vec<_>>();
    let before = stored();
    // The ICT head takes seconds (registration of 6000 vertices): cancelled at once, it stops mid-way.
    let landmarks =
        r#"{"eye_corners": {"left_outer": 3721, "left_inner": 3742, "right_inner": 1528, "right_outer": 1507}}"#;
    let form = reqwest::multipart::Form::new()
        .part("mesh", reqwest::multipart::Part::bytes(ict).file_name("ict.obj"))
        .part("landmarks", reqwest::multipart::Part::text(landmarks))
        .text("id", "ict");
    cancel_at_once(&server, c.post(&url).multipart(form).send().await.unwrap()).await;
    let resp = c.get(server.url("/api/subjects/default/targets/ict")).send().await.unwrap();
    check_error(resp, StatusCode::NOT_FOUND, "not_found", "ict").await;
    assert_eq!(stored(), before, "a cancelled transfer leaves nothing");
    // Corners that cannot fix an alignment are refused at once: one vertex twice, four points on a line.
    let post = |landmarks: &'static str| {
        let form = reqwest::multipart::Form::new()
            .part("mesh", reqwest::multipart::Part::bytes(face.clone()).file_name("face.obj"))
            .part("landmarks", reqwest::multipart::Part::text(landmarks))
            .text("id", "flat");
        c.post(&url).multipart(form).send()
    };
    let twice = r#"{"eye_corners": {"left_outer": 263, "left_inner": 362, "right_inner": 362, "right_outer": 33}}"#;
    let resp = post(twice).await.unwrap();
    check_error(resp, StatusCode::UNPROCESSABLE_ENTITY, "bad_landmarks", "left_inner and eye_corners.right_inner")
        .await;
    let line = r#"{"eye_corners": {"left_outer": [4, 2.6, 3], "left_inner": [2, 2.6, 3], "right_inner": [-2, 2.6, 3],
        "right_outer": [-4, 2.6, 3]}}"#;
    check_error(post(line).await.unwrap(), StatusCode::UNPROCESSABLE_ENTITY, "bad_landmarks", "one line").await;
    // Corners that pass those checks and fail in the job: four points round one eye (8 mm across) would scale
    // the face up 11 times.
    let small = r#"{"eye_corners": {"left_outer": 386, "left_inner": 374, "right_inner": 385, "right_outer": 380}}"#;
    let resp = post(small).await.unwrap();
    assert_eq!(resp.status(), StatusCode::ACCEPTED);
    let job: serde_json::Value = resp.json().await.unwrap();
    let done = wait_job(&server, job["job"]["id"].as_str().unwrap(), Duration::from_secs(120)).await;
    assert_eq!(done["state"], "failed", "{done}");
    assert!(done.to_string().contains("needs a scale of"), "{done}");
    assert_eq!(stored(), before, "a failed transfer leaves nothing");
    server.stop().await;
}

/// Regressions of an attack run against the server: a static path with a segment of 256+ bytes answered 500
/// (the filesystem's ENAMETOOLONG through ServeDir); two `mesh`, `landmarks`, `name` or `id` parts were
/// accepted with the last one winning; target names with ESC, NUL or newlines, or of 1 MB, were stored.
#[tokio::test]
async fn unservable_paths_repeated_fields_and_bad_target_names_are_refused() {
    let server = TestServer::start("hardening-upload", |_| {}).await;
    wait_default(&server).await;
    let c = client();
    let before = files_under(&server.data.0);
    for path in
        [format!("/{}", "a".repeat(256)), format!("/pkg/{}.js", "b".repeat(300)), format!("/{}", "%41".repeat(256))]
    {
        let resp = c.get(server.url(&path)).send().await.unwrap();
        check_error(resp, StatusCode::NOT_FOUND, "not_found", "longer than 255 bytes").await;
    }
    // 255 bytes can name a file: looked up, and not there.
    let resp = c.get(server.url(&format!("/{}", "c".repeat(255)))).send().await.unwrap();
    assert_eq!(resp.status(), StatusCode::NOT_FOUND);
    // The client's page is still served.
    assert_eq!(c.get(server.url("/")).send().await.unwrap().status(), StatusCode::OK);

    let url = server.url("/api/subjects/default/targets");
    let mesh =
        || reqwest::multipart::Part::bytes(b"v 0 0 0\nv 200 0 0\nv 0 150 0\nf 1 2 3\n".to_vec()).file_name("head.obj");
    let corners = r#"{"eye_corners": {"left_outer": 0, "left_inner": 1, "right_inner": 2, "right_outer": 0}}"#;
    let twice: [(&str, reqwest::multipart::Form); 4] = [
        ("mesh", reqwest::multipart::Form::new().part("mesh", mesh()).part("mesh", mesh())),
        (
            "landmarks",
            reqwest::multipart::Form::new().part("mesh", mesh()).text("landmarks", corners).text("landmarks", corners),
        ),
        ("name", reqwest::multipart::Form::new().part("mesh", mesh()).text("name", "a").text("name", "b")),
        ("id", reqwest::multipart::Form::new().part("mesh", mesh()).text("id", "t-a").text("id", "t-b")),
    ];
    for (field, form) in twice {
        let resp = c.post(&url).multipart(form).send().await.unwrap();
        check_error(resp, StatusCode::BAD_REQUEST, "bad_multipart", &format!("\"{field}\" appears more than once"))
            .await;
    }
    for name in ["\u{1b}[31mred".to_string(), "a\0b".to_string(), "two\nlines".to_string(), "n".repeat(1 << 20)] {
        let form = reqwest::multipart::Form::new().part("mesh", mesh()).text("name", name);
        let resp = c.post(&url).multipart(form).send().await.unwrap();
        check_error(resp, StatusCode::BAD_REQUEST, "bad_name", "1 to 200 printable characters").await;
    }
    assert_eq!(files_under(&server.data.0), before, "refused requests store nothing");
    server.stop().await;
}

/// Regression: one ~100 KB capture declaring 1e9 skin vertices (no frames) aborted the whole process: the
/// capture's check allocated by the declared count before comparing it with the limit.
#[tokio::test]
async fn a_capture_declaring_a_billion_vertices_is_refused_and_the_server_keeps_answering() {
    let server = TestServer::start("hardening-capture", |_| {}).await;
    let c = client();
    let mut set = small_capture(3);
    set.skin.n_vertices = 1_000_000_000;
    set.frames.clear();
    let bytes = gazeskin_pipeline::capture::encode_capture(&set).unwrap();
    let resp = c
        .post(server.url("/api/subjects?id=huge"))
        .header(header::CONTENT_TYPE, msgpack())
        .body(bytes)
        .send()
        .await
        .unwrap();
    check_error(resp, StatusCode::UNPROCESSABLE_ENTITY, "bad_capture", "more than the limit").await;
    assert_eq!(c.get(server.url("/api/health")).send().await.unwrap().status(), StatusCode::OK);
    server.stop().await;
}
