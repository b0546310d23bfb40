//! The server's one error type: JSON bodies with a stable code, a message that says what was wrong and a hint.
//!
//! 4xx bodies explain the problem; 5xx bodies carry no internals (the log has them).

use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;

/// An error answer.
#[derive(Debug)]
pub enum AppError {
    /// 400: the request is malformed (`code` names the problem).
    BadRequest {
        /// Stable machine-readable code.
        code: &'static str,
        /// What was wrong.
        message: String,
        /// How to fix it.
        hint: String,
    },
    /// 404.
    NotFound {
        /// What was looked for.
        message: String,
    },
    /// 409: the resource exists already.
    Conflict {
        /// What conflicts.
        message: String,
    },
    /// 415.
    UnsupportedMediaType {
        /// The content type received.
        got: String,
    },
    /// 422: well-formed but unusable content (a capture set that cannot be fitted).
    Unprocessable {
        /// Stable code.
        code: &'static str,
        /// What was wrong.
        message: String,
        /// How to fix it.
        hint: String,
    },
    /// 408: the request body did not arrive within the body deadline.
    Timeout,
    /// 413: the body is larger than the route accepts.
    PayloadTooLarge,
    /// 503: no capacity for another job now.
    Busy {
        /// Seconds after which a retry makes sense.
        retry_after_s: u64,
    },
    /// 503: the bytes of the uploads in flight fill the server's upload budget.
    UploadsBusy {
        /// Seconds after which a retry makes sense.
        retry_after_s: u64,
    },
    /// 503 while shutting down.
    ShuttingDown,
    /// 500: logged in full, answered without details.
    Internal(String),
}

#[derive(Serialize)]
struct Body<'a> {
    error: Detail<'a>,
}

#[derive(Serialize)]
struct Detail<'a> {
    code: &'a str,
    message: &'a str,
    hint: &'a str,
}

/// A JSON error response with `status`, `code`, `message` and `hint`.
pub fn json_error(status: StatusCode, code: &str, message: &str, hint: &str) -> Response {
    let body = serde_json::to_vec(&Body { error: Detail { code, message, hint } }).unwrap_or_default();
    let mut resp = (status, body).into_response();
    resp.headers_mut().insert(header::CONTENT_TYPE, HeaderValue::from_static("application/json"));
    resp
}

/// 503 `busy` with Retry-After: `message` says which capacity is exhausted, `also` what else helps.
pub fn busy_response(message: &str, also: &str, retry_after_s: u64) -> Response {
    let hint = format!("retry after {retry_after_s} s{also}");
    let mut r = json_error(StatusCode::SERVICE_UNAVAILABLE, "busy", message, &hint);
    if let Ok(v) = HeaderValue::from_str(&retry_after_s.to_string()) {
        r.headers_mut().insert(header::RETRY_AFTER, v);
    }
    r
}

impl IntoResponse for AppError {
    fn into_response(self) -> Response {
        match self {
            AppError::BadRequest { code, message, hint } => json_error(StatusCode::BAD_REQUEST, code, &message, &hint),
            AppError::NotFound { message } => {
                json_error(StatusCode::NOT_FOUND, "not_found", &message, "list what exists with GET /api/subjects")
            }
            AppError::Conflict { message } => {
                json_error(StatusCode::CONFLICT, "conflict", &message, "choose another id or leave it out")
            }
            AppError::UnsupportedMediaType { got } => json_error(
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                "unsupported_media_type",
                &format!("content type {got:?} is not accepted here"),
                "send a capture set as application/msgpack (a .gzc file) or application/json",
            ),
            AppError::Unprocessable { code, message, hint } => {
                json_error(StatusCode::UNPROCESSABLE_ENTITY, code, &message, &hint)
            }
            AppError::Timeout => json_error(
                StatusCode::REQUEST_TIMEOUT,
                "timeout",
                "the request body did not arrive within the server's deadline",
                "send the body faster, or from closer to the server",
            ),
            AppError::PayloadTooLarge => json_error(
                StatusCode::PAYLOAD_TOO_LARGE,
                "payload_too_large",
                "the request body is larger than this route accepts",
                "capture sets may be up to the server's --max-upload-mib (64 MiB by default)",
            ),
            AppError::Busy { retry_after_s } => {
                busy_response("every job slot is taken", ", or wait for a running job (GET /api/jobs)", retry_after_s)
            }
            AppError::UploadsBusy { retry_after_s } => {
                let message = "the server is receiving as many upload bytes as it takes at once";
                busy_response(message, ", when the uploads in flight have arrived", retry_after_s)
            }
            AppError::ShuttingDown => json_error(
                StatusCode::SERVICE_UNAVAILABLE,
                "shutting_down",
                "the server is shutting down",
                "retry against the restarted server",
            ),
            AppError::Internal(detail) => {
                tracing::error!(%detail, "internal error");
                json_error(
                    StatusCode::INTERNAL_SERVER_ERROR,
                    "internal",
                    "the server failed to handle this request",
                    "retry later; the server log has the details",
                )
            }
        }
    }
}

impl From<crate::store::StorageError> for AppError {
    fn from(e: crate::store::StorageError) -> Self {
        use crate::store::StorageErrorKind;
        match e.kind {
            StorageErrorKind::InvalidId => AppError::BadRequest {
                code: "bad_id",
                message: e.message,
                hint: "ids are 1 to 64 characters of a-z, 0-9 and '-', starting with a letter or digit".into(),
            },
            StorageErrorKind::InvalidKey => AppError::BadRequest {
                code: "bad_name",
                message: e.message,
                hint: "names and hashes come from GET /api/subjects/{id}".into(),
            },
            StorageErrorKind::Exists => AppError::Conflict { message: e.message },
            _ => AppError::Internal(e.message),
        }
    }
}

impl From<crate::jobs::JobError> for AppError {
    fn from(e: crate::jobs::JobError) -> Self {
        use crate::jobs::JobError;
        match e {
            JobError::Busy { retry_after_s } => AppError::Busy { retry_after_s },
            JobError::ShuttingDown => AppError::ShuttingDown,
            JobError::Conflict { resource } => {
                AppError::Conflict { message: format!("{resource:?} is being built by another job") }
            }
            JobError::Storage(e) => e.into(),
        }
    }
}

impl From<gazeskin_pipeline::mesh::MeshError> for AppError {
    fn from(e: gazeskin_pipeline::mesh::MeshError) -> Self {
        let hint = if e.hint.is_empty() {
            "fix the file or export it again as OBJ or binary glTF".to_string()
        } else {
            e.hint
        };
        AppError::Unprocessable { code: "bad_mesh", message: e.message, hint }
    }
}
