//! The HTTP server: REST API over the repository and the job manager, the browser client at `/`.
//!
//! Every route is listed once in [`openapi::ROUTES`]; [`app`] builds the router from that table, so the
//! OpenAPI document at `/api/openapi.json` cannot miss a route.

pub mod artifacts;
mod bare_errors;
pub mod cache;
pub mod conn;
pub mod error;
pub mod openapi;
pub mod targets;
mod upload;
pub mod views;

use std::convert::Infallible;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use axum::Router;
use axum::extract::rejection::QueryRejection;
use axum::extract::{MatchedPath, Path, Query, Request, State};
use axum::http::{HeaderMap, Method, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Json, Response};
use axum::routing::{MethodRouter, delete, get, post};
use serde_json::json;
use tower_http::cors::{AllowOrigin, CorsLayer};
use tower_http::limit::RequestBodyLimitLayer;
use tower_http::services::ServeDir;
use tower_http::timeout::{RequestBodyDeadlineLayer, TimeoutLayer};
use tower_http::trace::TraceLayer;

use crate::jobs::subject::{BuildConfig, REDUCED_MODEL};
use crate::store::{Repository, StoreConfig, SubjectRecord, new_id, validate_id};
use gazeskin_pipeline::capture::actor::ActorConfig;
use gazeskin_pipeline::capture::decode_capture;

use crate::jobs::target::TargetSource;
use crate::jobs::{CaptureSource, JobManager};
use artifacts::{Caching, serve_blob};
use error::{AppError, json_error};
use openapi::{ROUTES, RouteId};

/// Id of the built-in default subject.
pub const DEFAULT_SUBJECT: &str = "default";

/// Id of the built-in default head, a target of the default subject (`character.rs`).
pub const DEFAULT_HEAD: &str = "head";

/// Id of the built-in ICT-FaceKit face, the character the page shows first.
pub const DEFAULT_FACE: &str = "face";

/// Limits and deadlines of the server.
#[derive(Clone, Debug)]
pub struct Limits {
    /// Largest upload (bytes): a capture set (the default subject's is about 5 MB) or a character mesh upload.
    pub max_capture_bytes: usize,
    /// Largest body of every other route.
    pub max_small_body_bytes: usize,
    /// Most vertices of an uploaded character mesh (checked before it is parsed).
    pub max_mesh_vertices: usize,
    /// Most faces of an uploaded character mesh, before and after triangulation.
    pub max_mesh_faces: usize,
    /// Build jobs that may run at once (each uses one core for about a second).
    pub max_concurrent_jobs: usize,
    /// Deadline of a whole request, except event streams.
    pub request_timeout: Duration,
    /// Deadline for receiving a request body.
    pub body_deadline: Duration,
    /// How long shutdown waits for cancelled jobs and open connections.
    pub shutdown_grace: Duration,
    /// Memory for caching artifact bytes (they are immutable).
    pub blob_cache_bytes: usize,
    /// Most bytes of upload bodies in flight across requests (staged in the data directory or being
    /// parsed; at least `max_capture_bytes`): a request that would exceed it gets 503 with Retry-After.
    pub max_upload_bytes_in_flight: usize,
    /// Deadline for a request head, from the moment a connection waits for one: new connections and idle
    /// keep-alive connections alike are closed when it passes.
    pub header_read_timeout: Duration,
    /// A connection with a request in progress that moves no bytes for this long is dropped (longer than
    /// the 15 s keep-alive of event streams).
    pub idle_timeout: Duration,
    /// Most connections served at once; beyond, a few more are answered 503 (the health check still
    /// answers) and the rest are closed at once.
    pub max_connections: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_capture_bytes: 64 << 20,
            max_small_body_bytes: 16 << 10,
            max_mesh_vertices: gazeskin_pipeline::mesh::ImportLimits::default().max_vertices,
            max_mesh_faces: gazeskin_pipeline::mesh::ImportLimits::default().max_faces,
            max_concurrent_jobs: 2,
            request_timeout: Duration::from_secs(30),
            body_deadline: Duration::from_secs(20),
            shutdown_grace: Duration::from_secs(10),
            blob_cache_bytes: 256 << 20,
            max_upload_bytes_in_flight: 256 << 20,
            header_read_timeout: Duration::from_secs(10),
            idle_timeout: Duration::from_secs(60),
            max_connections: 1024,
        }
    }
}

/// Everything `serve` needs.
#[derive(Clone, Debug)]
pub struct ServerConfig {
    /// Address to listen on.
    pub addr: SocketAddr,
    /// Data directory (created when missing): the store with [`StoreConfig::LocalDir`], and the staged
    /// uploads with any store.
    pub data_dir: PathBuf,
    /// Where subjects, targets, jobs and blobs are stored.
    pub store: StoreConfig,
    /// Directory of the browser client's static files.
    pub static_dir: PathBuf,
    /// Limits and deadlines.
    pub limits: Limits,
    /// Fitting and baking settings of builds.
    pub build: BuildConfig,
    /// Build the default subject from the virtual actor when it is missing.
    pub default_subject: bool,
    /// With `default_subject`: also bind the default head (target [`DEFAULT_HEAD`]) to it when missing.
    pub default_head: bool,
    /// Resolution and texture size of the default head.
    pub head: gazeskin_pipeline::character::HeadConfig,
    /// With `default_subject`: also bind the ICT-FaceKit face (target [`DEFAULT_FACE`]) to it when missing.
    pub default_face: bool,
    /// Texture size of the ICT-FaceKit face.
    pub face: gazeskin_pipeline::character::ict::FaceConfig,
}

impl ServerConfig {
    /// The defaults: 127.0.0.1:8080, `./data`, the workspace's `static/`.
    pub fn new() -> ServerConfig {
        ServerConfig {
            addr: SocketAddr::from(([127, 0, 0, 1], 8080)),
            data_dir: PathBuf::from("data"),
            store: StoreConfig::LocalDir,
            static_dir: PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../static")),
            limits: Limits::default(),
            build: BuildConfig::default(),
            default_subject: true,
            default_head: true,
            head: gazeskin_pipeline::character::HeadConfig::default(),
            default_face: true,
            face: gazeskin_pipeline::character::ict::FaceConfig::default(),
        }
    }
}

impl Default for ServerConfig {
    fn default() -> Self {
        ServerConfig::new()
    }
}

/// Shared state of all handlers.
#[derive(Clone, Debug)]
pub struct AppState {
    repo: Arc<Repository>,
    bake: gazeskin_pipeline::bake::BakeConfig,
    cache: Arc<cache::Cache>,
    jobs: Arc<JobManager>,
    uploads: Arc<upload::Uploads>,
    limits: Limits,
    static_dir: PathBuf,
}

impl AppState {
    /// State over an open repository.
    pub fn new(repo: Arc<Repository>, config: &ServerConfig) -> AppState {
        let jobs = Arc::new(JobManager::new(repo.clone(), config.build.clone(), config.limits.max_concurrent_jobs));
        let cache = Arc::new(cache::Cache::new(repo.clone(), config.limits.blob_cache_bytes));
        let limits = &config.limits;
        let uploads = Arc::new(upload::Uploads::new(
            &config.data_dir,
            limits.max_upload_bytes_in_flight,
            limits.max_capture_bytes,
        ));
        AppState {
            repo,
            bake: config.build.bake,
            cache,
            jobs,
            uploads,
            limits: config.limits.clone(),
            static_dir: config.static_dir.clone(),
        }
    }

    /// The job manager.
    pub fn jobs(&self) -> &Arc<JobManager> {
        &self.jobs
    }
}

/// The method router of one route of [`ROUTES`].
fn handler(id: RouteId) -> MethodRouter<AppState> {
    match id {
        RouteId::Health => get(health),
        RouteId::OpenApi => get(openapi_json),
        RouteId::ListSubjects => get(list_subjects),
        RouteId::CreateSubject => post(create_subject),
        RouteId::GetSubject => get(get_subject),
        RouteId::GetModel => get(get_model),
        RouteId::GetTexture => get(get_texture),
        RouteId::GetFile => get(get_file),
        RouteId::GetArtifact => get(get_artifact),
        RouteId::ListJobs => get(list_jobs),
        RouteId::GetJob => get(get_job),
        RouteId::CancelJob => delete(cancel_job),
        RouteId::JobEvents => get(job_events),
        RouteId::CreateTarget => post(targets::create_target),
        RouteId::ListTargets => get(targets::list_targets),
        RouteId::GetTarget => get(targets::get_target),
        RouteId::GetTargetModel => get(targets::get_target_model),
        RouteId::GetTargetFile => get(targets::get_target_file),
    }
}

/// The application: every route of [`ROUTES`] with its limits, the static client as the fallback.
///
/// Layer order: each `.layer()` wraps the ones before it, so the last added runs first on a request.
pub fn app(state: AppState) -> Router {
    let limits = state.limits.clone();
    let mut api = Router::new();
    let mut streams = Router::new();
    for route in ROUTES {
        let body_limit = if matches!(route.id, RouteId::CreateSubject | RouteId::CreateTarget) {
            limits.max_capture_bytes
        } else {
            limits.max_small_body_bytes
        };
        let r = handler(route.id)
            .layer::<_, Infallible>(RequestBodyLimitLayer::new(body_limit))
            .layer::<_, Infallible>(axum::extract::DefaultBodyLimit::disable());
        if route.id == RouteId::JobEvents {
            // Event streams stay open as long as their job runs: no request deadline.
            streams = streams.route(route.path, r);
        } else {
            api = api.route(route.path, r);
        }
    }
    let api = api
        .layer(RequestBodyDeadlineLayer::new(limits.body_deadline))
        .layer(TimeoutLayer::with_status_code(StatusCode::REQUEST_TIMEOUT, limits.request_timeout));
    // `cargo xtask wasm` writes `.br` and `.gz` beside the wasm and its JavaScript; ServeDir picks them by
    // Accept-Encoding (with their own ETags), so the browser client arrives compressed.
    let static_files =
        ServeDir::new(&state.static_dir).append_index_html_on_directories(true).precompressed_br().precompressed_gzip();
    Router::new()
        .merge(api)
        .merge(streams)
        .route("/api/{*rest}", axum::routing::any(no_such_route))
        .fallback_service(static_files)
        .with_state(state)
        .layer(middleware::from_fn(refuse_unservable_paths))
        // JSON bodies for errors produced by layers and extractors (413, 408, 405, ...).
        .layer(middleware::from_fn(json_errors))
        .layer(
            CorsLayer::new()
                .allow_origin(AllowOrigin::any())
                .allow_methods([Method::GET, Method::HEAD])
                .expose_headers([header::ETAG, header::CONTENT_LENGTH, header::CONTENT_RANGE]),
        )
        .layer(
            TraceLayer::new_for_http()
                .make_span_with(|req: &Request| {
                    let route =
                        req.extensions().get::<MatchedPath>().map(|m| m.as_str().to_string()).unwrap_or_default();
                    let uri = loggable_path(req.uri().path());
                    tracing::info_span!("request", method = %req.method(), route = %route, uri = %uri)
                })
                .on_failure(log_failure),
        )
        .layer(middleware::from_fn(log_requests))
}

/// Longest path (bytes) a log line carries; longer ones are cut, with their length: a client must not be
/// able to write megabytes into the log with one request.
const MAX_LOGGED_PATH_BYTES: usize = 200;

/// `path`, cut to [`MAX_LOGGED_PATH_BYTES`] on a character boundary with its full length appended.
fn loggable_path(path: &str) -> std::borrow::Cow<'_, str> {
    if path.len() <= MAX_LOGGED_PATH_BYTES {
        return std::borrow::Cow::Borrowed(path);
    }
    let mut end = MAX_LOGGED_PATH_BYTES;
    while !path.is_char_boundary(end) {
        end -= 1;
    }
    std::borrow::Cow::Owned(format!("{}... ({} bytes)", &path[..end], path.len()))
}

/// The trace layer's failure log: ERROR for server errors, except the expected refusals (503: a job slot,
/// the upload budget or a connection slot is taken; shutting down), which are logged at DEBUG.
fn log_failure(class: tower_http::classify::ServerErrorsFailureClass, latency: Duration, _span: &tracing::Span) {
    use tower_http::classify::ServerErrorsFailureClass;
    let latency_ms = latency.as_millis() as u64;
    match class {
        ServerErrorsFailureClass::StatusCode(s) if s == StatusCode::SERVICE_UNAVAILABLE => {
            tracing::debug!(latency_ms, "refused: no capacity (503)");
        }
        other => tracing::error!(classification = %other, latency_ms, "response failed"),
    }
}

/// Longest path segment (bytes, decoded) a static file can have: longer ones cannot name a file (NAME_MAX is
/// 255 bytes), and the filesystem's ENAMETOOLONG would reach the client as a 500 from ServeDir.
const MAX_PATH_SEGMENT_BYTES: usize = 255;

/// 404 for a static path that cannot name a file (a segment longer than [`MAX_PATH_SEGMENT_BYTES`]).
async fn refuse_unservable_paths(req: Request, next: Next) -> Response {
    let path = req.uri().path();
    // A percent-encoded byte is three characters of the path.
    let decoded_len = |segment: &str| segment.len() - 2 * segment.matches('%').count();
    if !path.starts_with("/api/") && path.split('/').any(|segment| decoded_len(segment) > MAX_PATH_SEGMENT_BYTES) {
        return json_error(
            StatusCode::NOT_FOUND,
            "not_found",
            &format!("no such file: a path segment is longer than {MAX_PATH_SEGMENT_BYTES} bytes"),
            "the client's files are at / (index.html, app.js, pkg/); the API is under /api/",
        );
    }
    next.run(req).await
}

/// One log line per request with method, matched route, status and latency.
async fn log_requests(req: Request, next: Next) -> Response {
    let start = Instant::now();
    let method = req.method().clone();
    let path = loggable_path(req.uri().path()).into_owned();
    let route = req.extensions().get::<MatchedPath>().map(|m| m.as_str().to_string());
    let resp = next.run(req).await;
    let route = route.or_else(|| resp.extensions().get::<MatchedPath>().map(|m| m.as_str().to_string()));
    tracing::info!(
        %method,
        route = route.as_deref().unwrap_or(&path),
        status = resp.status().as_u16(),
        latency_us = start.elapsed().as_micros() as u64,
        "request"
    );
    resp
}

/// Replaces non-JSON error bodies (from layers and extractors) with the JSON error format.
async fn json_errors(req: Request, next: Next) -> Response {
    let resp = next.run(req).await;
    let status = resp.status();
    let is_json = resp
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("application/json"));
    if !(status.is_client_error() || status.is_server_error()) || is_json {
        return resp;
    }
    let (code, message, hint) = match status {
        StatusCode::PAYLOAD_TOO_LARGE => {
            ("payload_too_large", "the request body is larger than this route accepts", "see the limits in README.md")
        }
        StatusCode::REQUEST_TIMEOUT => (
            "timeout",
            "the request did not complete within the server's deadline",
            "send the body faster or split the work",
        ),
        StatusCode::METHOD_NOT_ALLOWED => {
            ("method_not_allowed", "this route does not take that method", "see GET /api/openapi.json")
        }
        StatusCode::NOT_FOUND => ("not_found", "nothing is here", "see GET /api/openapi.json for the API"),
        s if s.is_server_error() => ("internal", "the server failed to handle this request", "retry later"),
        _ => ("bad_request", "the request could not be handled", "see GET /api/openapi.json"),
    };
    let mut out = json_error(status, code, message, hint);
    for (name, value) in resp.headers() {
        if name == header::RETRY_AFTER || name == header::ALLOW {
            out.headers_mut().insert(name.clone(), value.clone());
        }
    }
    out
}

async fn no_such_route(uri: axum::http::Uri) -> AppError {
    AppError::NotFound { message: format!("no API route {}", uri.path()) }
}

async fn health(State(state): State<AppState>) -> Json<serde_json::Value> {
    Json(json!({ "status": "ok", "max_concurrent_jobs": state.jobs.max_jobs() }))
}

async fn openapi_json() -> Json<serde_json::Value> {
    Json(openapi::document())
}

/// Runs a blocking repository call off the async threads.
pub(crate) async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> Result<T, AppError> + Send + 'static,
) -> Result<T, AppError> {
    tokio::task::spawn_blocking(f).await.map_err(|e| AppError::Internal(format!("blocking task failed: {e}")))?
}

fn checked_id(id: &str, what: &str) -> Result<(), AppError> {
    validate_id(id).map_err(|e| AppError::BadRequest {
        code: "bad_id",
        message: format!("{what} id {id:?} is not valid: {}", e.message),
        hint: "ids are 1 to 64 characters of a-z, 0-9 and '-', starting with a letter or digit".to_string(),
    })
}

async fn load_subject(state: &AppState, id: &str) -> Result<Arc<SubjectRecord>, AppError> {
    checked_id(id, "subject")?;
    state.cache.subject(id).await?.ok_or_else(|| {
        let message = if state.jobs.is_building(id) {
            format!("subject {id:?} is still being built; follow its job under GET /api/jobs")
        } else {
            format!("no subject {id:?}")
        };
        AppError::NotFound { message }
    })
}

async fn list_subjects(State(state): State<AppState>) -> Result<Json<serde_json::Value>, AppError> {
    let subjects = state.cache.subjects().await?;
    let list: Vec<_> = subjects.iter().map(|s| views::SubjectSummary::new(s)).collect();
    Ok(Json(json!({ "subjects": list })))
}

async fn get_subject(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<serde_json::Value>, AppError> {
    let record = load_subject(&state, &id).await?;
    Ok(Json(json!(views::SubjectView::new(&record))))
}

async fn serve_named(state: &AppState, id: &str, name: &str, headers: &HeaderMap) -> Result<Response, AppError> {
    let record = load_subject(state, id).await?;
    let Some(a) = record.artifacts.iter().find(|a| a.name == name) else {
        let names: Vec<_> = record.artifacts.iter().map(|a| a.name.as_str()).collect();
        return Err(AppError::NotFound { message: format!("subject {id:?} has no file {name:?}; it has {names:?}") });
    };
    serve_blob(&state.cache, &a.blob, headers, Caching::Revalidate).await
}

async fn get_model(
    State(state): State<AppState>,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<Response, AppError> {
    serve_named(&state, &id, REDUCED_MODEL, &headers).await
}

async fn get_texture(
    State(state): State<AppState>,
    Path((id, name)): Path<(String, String)>,
    headers: HeaderMap,
) -> Result<Response, AppError> {
    if !name.ends_with(".png") {
        return Err(AppError::NotFound { message: format!("textures are PNG files; {name:?} is not one") });
    }
    serve_named(&state, &id, &name, &headers).await
}

async fn get_file(
    State(state): State<AppState>,
    Path((id, name)): Path<(String, String)>,
    headers: HeaderMap,
) -> Result<Response, AppError> {
    serve_named(&state, &id, &name, &headers).await
}

async fn get_artifact(
    State(state): State<AppState>,
    Path((hash, name)): Path<(String, String)>,
    headers: HeaderMap,
) -> Result<Response, AppError> {
    if hash.len() != 64 || !hash.bytes().all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b)) {
        return Err(AppError::BadRequest {
            code: "bad_hash",
            message: format!("{hash:?} is not a content hash"),
            hint: "artifact URLs come from GET /api/subjects/{id}: 64 lowercase hex digits of SHA-256".to_string(),
        });
    }
    // The subject records say which media type a blob has.
    let blob = state
        .cache
        .artifact(&hash, &name)
        .await?
        .ok_or_else(|| AppError::NotFound { message: format!("no artifact {hash}/{name}") })?;
    serve_blob(&state.cache, &blob, &headers, Caching::Immutable).await
}

/// Query of `POST /api/subjects`: `id` and `name`, both optional.
#[derive(Debug, Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct CreateQuery {
    id: Option<String>,
    name: Option<String>,
}

/// The query's `id` and `name`, the name checked: 1 to 200 printable characters.
fn checked_create_query(
    query: Result<Query<CreateQuery>, QueryRejection>,
) -> Result<(Option<String>, Option<String>), AppError> {
    let Query(CreateQuery { id, name }) = query.map_err(|e| AppError::BadRequest {
        code: "bad_query",
        message: format!("the query cannot be read: {}", e.body_text()),
        hint: "POST /api/subjects takes ?id=...&name=... (both optional, percent-encoded)".to_string(),
    })?;
    if let Some(n) = &name {
        checked_name(n, "leave name out to use the capture set's subject name")?;
    }
    Ok((id, name))
}

/// Longest display name of a subject or target, in characters.
const MAX_NAME_CHARS: usize = 200;

/// A display name is 1 to [`MAX_NAME_CHARS`] characters with no control characters (no ESC, NUL or newline:
/// names end up in lists, logs and terminals); `hint` says how to do without one.
fn checked_name(name: &str, hint: &str) -> Result<(), AppError> {
    if name.is_empty() || name.chars().count() > MAX_NAME_CHARS || name.chars().any(char::is_control) {
        return Err(AppError::BadRequest {
            code: "bad_name",
            message: format!("name must be 1 to {MAX_NAME_CHARS} printable characters"),
            hint: hint.to_string(),
        });
    }
    Ok(())
}

/// The media types a capture upload may declare.
const CAPTURE_MEDIA_TYPES: [&str; 4] =
    ["application/msgpack", "application/x-msgpack", "application/vnd.gazeskin.capture+msgpack", "application/json"];

/// The upload's media type (lower case, without parameters); 415 when it is not a capture set's.
fn capture_media_type(headers: &HeaderMap) -> Result<String, AppError> {
    let content_type = headers.get(header::CONTENT_TYPE).and_then(|v| v.to_str().ok()).unwrap_or("").to_string();
    let media = content_type.split(';').next().unwrap_or("").trim().to_ascii_lowercase();
    if !CAPTURE_MEDIA_TYPES.contains(&media.as_str()) {
        return Err(AppError::UnsupportedMediaType { got: content_type });
    }
    Ok(media)
}

/// 409 when subject `id` exists or a job is building it.
async fn ensure_subject_free(state: &AppState, id: &str) -> Result<(), AppError> {
    let repo = state.repo.clone();
    let key = id.to_string();
    if blocking(move || Ok(repo.subject(&key)?)).await?.is_some() || state.jobs.is_building(id) {
        return Err(AppError::Conflict { message: format!("subject {id:?} exists or is being built") });
    }
    Ok(())
}

/// Reads the staged capture set back, decodes it and checks that a fit with `fit` can start on it
/// (blocking); `is_json` is what its Content-Type said.
fn decode_staged(
    staged: &upload::Staged,
    is_json: bool,
    fit: &gazeskin_pipeline::fit::FitConfig,
) -> Result<gazeskin_pipeline::capture::CaptureSet, AppError> {
    if staged.len() == 0 {
        return Err(AppError::BadRequest {
            code: "empty_body",
            message: "the request has no body".to_string(),
            hint: "send a capture set: curl --data-binary @subject.gzc -H 'Content-Type: application/msgpack'"
                .to_string(),
        });
    }
    let body = staged.read()?;
    let first = body.iter().find(|b| !b.is_ascii_whitespace()).copied();
    if is_json != (first == Some(b'{')) {
        return Err(AppError::BadRequest {
            code: "content_type_mismatch",
            message: "the body does not match its Content-Type".to_string(),
            hint: "use application/json for .json capture sets and application/msgpack for .gzc".to_string(),
        });
    }
    let capture = decode_capture(&body).map_err(|e| AppError::Unprocessable {
        code: "bad_capture",
        message: e.message,
        hint: "write capture sets with `gazeskin capture` or follow the format in server/pipeline/src/capture/mod.rs"
            .to_string(),
    })?;
    gazeskin_pipeline::fit::check_capture(&capture, fit).map_err(|e| AppError::Unprocessable {
        code: "bad_capture",
        message: e.message,
        hint: "record a longer session (gaze targets with open eyes, some blinks) and upload it again".to_string(),
    })?;
    Ok(capture)
}

/// `POST /api/subjects`: everything that can be checked without the body is checked first (media type,
/// query, id, a free job slot); the body is then staged to disk under the upload budget and decoded.
async fn create_subject(
    State(state): State<AppState>,
    query: Result<Query<CreateQuery>, QueryRejection>,
    headers: HeaderMap,
    body: axum::body::Body,
) -> Result<Response, AppError> {
    let media = capture_media_type(&headers)?;
    let (id, name) = checked_create_query(query)?;
    let id = match id {
        Some(id) => {
            checked_id(&id, "subject")?;
            id
        }
        None => new_id("s-"),
    };
    ensure_subject_free(&state, &id).await?;
    state.jobs.check_capacity()?;
    let mut reservation = state.uploads.reserve(&headers)?;
    let staged = state.uploads.stage(body.into_data_stream(), &mut reservation, body_error).await?;
    let is_json = media == "application/json";
    let fit = state.jobs.build_config().fit.clone();
    let capture = blocking(move || decode_staged(&staged, is_json, &fit)).await?;
    ensure_subject_free(&state, &id).await?;
    let name = name.unwrap_or_else(|| capture.subject.clone());
    let job = state.jobs.start_build(id.clone(), name, CaptureSource::Upload(Box::new(capture)))?;
    // The budget counts the body's bytes until they are parsed and handed to the job.
    drop(reservation);
    Ok(job_accepted(&job, "subject", &format!("/api/subjects/{id}")))
}

/// 202 for a started job: the job record, links to follow it and to what it will produce, Location = the job.
fn job_accepted(job: &crate::store::JobRecord, product: &str, product_url: &str) -> Response {
    let body = json!({
        "job": job,
        "links": {
            "job": format!("/api/jobs/{}", job.id),
            "events": format!("/api/jobs/{}/events", job.id),
            product: product_url,
        }
    });
    let mut resp = (StatusCode::ACCEPTED, Json(body)).into_response();
    if let Ok(v) = format!("/api/jobs/{}", job.id).parse() {
        resp.headers_mut().insert(header::LOCATION, v);
    }
    resp
}

/// A failed read of a request body: the body deadline and the size limit become 408 and 413.
fn body_error(e: axum::Error) -> AppError {
    upload::deadline_or_limit(&e).unwrap_or_else(|| AppError::BadRequest {
        code: "bad_body",
        message: format!("the request body could not be read: {e}"),
        hint: "send the whole body in one request".to_string(),
    })
}

async fn list_jobs(State(state): State<AppState>) -> Result<Json<serde_json::Value>, AppError> {
    let jobs = state.jobs.clone();
    let list = blocking(move || Ok(jobs.list()?)).await?;
    Ok(Json(json!({ "jobs": list })))
}

async fn find_job(state: &AppState, id: &str) -> Result<crate::store::JobRecord, AppError> {
    checked_id(id, "job")?;
    let jobs = state.jobs.clone();
    let key = id.to_string();
    blocking(move || Ok(jobs.get(&key)?)).await?.ok_or_else(|| AppError::NotFound { message: format!("no job {id:?}") })
}

async fn get_job(State(state): State<AppState>, Path(id): Path<String>) -> Result<Json<serde_json::Value>, AppError> {
    Ok(Json(json!(find_job(&state, &id).await?)))
}

async fn cancel_job(State(state): State<AppState>, Path(id): Path<String>) -> Result<Response, AppError> {
    let job = find_job(&state, &id).await?;
    let ended = |state: crate::store::JobState| AppError::Conflict {
        message: format!("job {id:?} has already ended ({state:?})"),
    };
    if job.state.is_terminal() {
        return Err(ended(job.state));
    }
    // Here, a flag; for a job another replica runs, a request in the store that its job polls.
    let (jobs, key) = (state.jobs.clone(), id.clone());
    if !blocking(move || Ok(jobs.cancel(&key)?)).await? {
        let now = find_job(&state, &id).await?;
        return Err(ended(now.state));
    }
    Ok((StatusCode::ACCEPTED, Json(json!({ "job": id, "cancel_requested": true }))).into_response())
}

async fn job_events(State(state): State<AppState>, Path(id): Path<String>) -> Result<Response, AppError> {
    let job = find_job(&state, &id).await?;
    let event = |r: crate::store::JobRecord| -> Result<Event, Infallible> {
        let name = if r.state.is_terminal() { "end" } else { "progress" };
        Ok(Event::default().event(name).json_data(&r).unwrap_or_else(|_| Event::default().event(name)))
    };
    // The current state, then every change (polled from the record when another replica runs the job),
    // ending right after the terminal one.
    let stream = futures_util::StreamExt::map(state.jobs.updates(job), event);
    Ok(Sse::new(stream).keep_alive(KeepAlive::default()).into_response())
}

/// Opens the store (`config.store`), recovers interrupted jobs, and starts the default subject's build if needed.
pub fn open_state(config: &ServerConfig) -> anyhow::Result<AppState> {
    use anyhow::Context;
    let place = config.store.describe(&config.data_dir);
    let store = config.store.open(&config.data_dir).with_context(|| format!("cannot open {place}"))?;
    let (repo, recovery) = Repository::open(store).with_context(|| format!("cannot read the {place}"))?;
    let repo = match Repository::fault_from_env() {
        Some((point, action)) => {
            tracing::warn!(?point, ?action, "fault injection enabled (GAZESKIN_FAULT; tests only)");
            repo.with_fault(point, action)
        }
        None => repo,
    };
    tracing::info!(
        subjects = recovery.subjects,
        interrupted_jobs = recovery.interrupted_jobs.len(),
        orphan_blobs_removed = recovery.orphan_blobs_removed,
        corrupt_records = recovery.corrupt_records.len(),
        "data directory opened"
    );
    let state = AppState::new(Arc::new(repo), config);
    let mut subject_job = None;
    if config.default_subject && state.repo.subject(DEFAULT_SUBJECT)?.is_none() {
        tracing::info!("building the default subject from the virtual actor");
        let job = state
            .jobs
            .start_build(
                DEFAULT_SUBJECT.to_string(),
                "virtual actor (default subject)".to_string(),
                CaptureSource::VirtualActor(ActorConfig::default()),
            )
            .map_err(|e| anyhow::anyhow!("cannot start the default subject's build: {e:?}"))?;
        subject_job = Some(job.id);
    }
    let mut builtins = Vec::new();
    // The face first: the page shows it first.
    if config.default_subject && config.default_face && state.repo.target(DEFAULT_FACE)?.is_none() {
        let name = gazeskin_pipeline::character::ict::ICT_FACE_NAME;
        builtins.push((DEFAULT_FACE, name, Builtin::Face(config.face.clone())));
    }
    if config.default_subject && config.default_head && state.repo.target(DEFAULT_HEAD)?.is_none() {
        let name = gazeskin_pipeline::character::DEFAULT_HEAD_NAME;
        builtins.push((DEFAULT_HEAD, name, Builtin::Head(config.head.clone())));
    }
    if !builtins.is_empty() {
        spawn_builtin_characters(state.clone(), subject_job, builtins);
    }
    Ok(state)
}

/// A built-in character, generated inside its transfer job.
#[derive(Clone, Debug)]
enum Builtin {
    /// The procedural head of the virtual actor.
    Head(gazeskin_pipeline::character::HeadConfig),
    /// The ICT-FaceKit face.
    Face(gazeskin_pipeline::character::ict::FaceConfig),
}

impl Builtin {
    fn source(&self) -> TargetSource {
        match self {
            Builtin::Head(head) => TargetSource::DefaultHead(ActorConfig::default(), head.clone()),
            Builtin::Face(face) => TargetSource::IctFace(face.clone()),
        }
    }
}

/// Binds the built-in characters to the default subject once the subject exists (after `after_job`, its build,
/// when this start runs one): transfer jobs like an upload's, each started when a job slot is free.
fn spawn_builtin_characters(
    state: AppState,
    after_job: Option<String>,
    characters: Vec<(&'static str, &'static str, Builtin)>,
) {
    tokio::spawn(async move {
        if let Some(id) = after_job
            && let Some(mut rx) = state.jobs.subscribe(&id)
            && rx.wait_for(|r| r.state.is_terminal()).await.is_err()
        {
            return;
        }
        let subject = match state.cache.subject(DEFAULT_SUBJECT).await {
            Ok(Some(s)) => s,
            Ok(None) => {
                tracing::warn!("the default subject was not built; the built-in characters are not bound");
                return;
            }
            Err(e) => {
                tracing::warn!(error = ?e, "cannot read the default subject; the built-in characters are not bound");
                return;
            }
        };
        for (id, name, character) in characters {
            start_builtin(&state, &subject, id, name, &character).await;
        }
    });
}

/// Starts the transfer of one built-in character, waiting for a free job slot.
async fn start_builtin(state: &AppState, subject: &SubjectRecord, id: &str, name: &str, character: &Builtin) {
    loop {
        match targets::start_transfer(state, subject, id.to_string(), name.to_string(), character.source()) {
            Ok(job) => {
                tracing::info!(job = %job.id, target = id, "binding a built-in character to the default subject");
                return;
            }
            Err(AppError::Busy { .. }) => tokio::time::sleep(Duration::from_millis(500)).await,
            Err(e) => {
                tracing::warn!(error = ?e, target = id, "cannot start a built-in character's transfer");
                return;
            }
        }
    }
}

/// Serves `state` on `listener` until `shutdown` resolves, then cancels jobs and drains within the grace.
pub async fn serve_on(
    listener: tokio::net::TcpListener,
    state: AppState,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    let grace = state.limits.shutdown_grace;
    let jobs = state.jobs.clone();
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let conn_limits = conn::ConnLimits {
        header_read_timeout: state.limits.header_read_timeout,
        idle_timeout: state.limits.idle_timeout,
        max_connections: state.limits.max_connections,
    };
    let app = app(state);
    let server = conn::serve_connections(listener, app, conn_limits, async move {
        shutdown.await;
        tracing::info!("shutting down: cancelling jobs, draining connections");
        let _ = stop_tx.send(true);
        jobs.shutdown(grace).await;
    });
    let mut stop_rx = stop_rx;
    tokio::select! {
        () = server => Ok(()),
        _ = async {
            let _ = stop_rx.wait_for(|s| *s).await;
            // Connections still open after the grace (and the jobs' own grace) are dropped.
            tokio::time::sleep(grace + Duration::from_secs(2)).await;
        } => {
            tracing::warn!("connections still open after the shutdown grace; closing them");
            Ok(())
        }
    }
}

/// Binds `config.addr` and serves until SIGINT or SIGTERM.
pub async fn serve(config: ServerConfig) -> anyhow::Result<()> {
    use anyhow::Context;
    let state = open_state(&config)?;
    let listener = tokio::net::TcpListener::bind(config.addr)
        .await
        .with_context(|| format!("cannot listen on {}", config.addr))?;
    tracing::info!(addr = %listener.local_addr()?, data_dir = %config.data_dir.display(), "gazeskin server listening");
    serve_on(listener, state, shutdown_signal()).await
}

async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! { _ = ctrl_c => {}, _ = term => {} }
}
