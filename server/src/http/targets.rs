//! Target transfer over HTTP: upload a character mesh against a subject (multipart), follow the job, download
//! the target document and its own textures. The built-in default head takes the same job ([`start_transfer`],
//! which runs `jobs::target::build_target`).

use std::sync::Arc;

use axum::extract::multipart::MultipartError;
use axum::extract::{Multipart, Path, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{Json, Response};
use serde_json::json;

use gazeskin_pipeline::mesh::{ImportLimits, MeshFormat, TargetMesh, detect_format, import_mesh};
use gazeskin_pipeline::transfer::{LANDMARKS_HINT, Landmarks, TransferConfig, TransferErrorKind, check_alignable};

use super::artifacts::{Caching, serve_blob};
use super::error::AppError;
use super::upload::{Reservation, Staged, Uploads, collect, deadline_or_limit};
use super::views::TargetView;
use super::{AppState, blocking, checked_id, checked_name, load_subject};
use crate::jobs::JobContext;
use crate::jobs::subject::FULL_MODEL;
use crate::jobs::target::{TARGET_MODEL, TargetBuild, TargetSource, build_target};
use crate::store::{JobRecord, SubjectRecord, TargetRecord, new_id};

async fn load_target(state: &AppState, subject: &str, id: &str) -> Result<Arc<TargetRecord>, AppError> {
    checked_id(id, "target")?;
    let found = state.cache.target(id).await?;
    match found {
        Some(t) if t.meta.subject_id == subject => Ok(t),
        _ => {
            let message = if state.jobs.is_building(id) {
                format!("target {id:?} is still being transferred; follow its job under GET /api/jobs")
            } else {
                format!("subject {subject:?} has no target {id:?}")
            };
            Err(AppError::NotFound { message })
        }
    }
}

/// `GET /api/subjects/{id}/targets`.
pub(super) async fn list_targets(
    State(state): State<AppState>,
    Path(subject): Path<String>,
) -> Result<Json<serde_json::Value>, AppError> {
    load_subject(&state, &subject).await?;
    let all = state.cache.targets().await?;
    let list: Vec<_> = all.iter().filter(|t| t.meta.subject_id == subject).map(|t| TargetView::new(t)).collect();
    Ok(Json(json!({ "targets": list })))
}

/// `GET /api/subjects/{id}/targets/{target}`.
pub(super) async fn get_target(
    State(state): State<AppState>,
    Path((subject, id)): Path<(String, String)>,
) -> Result<Json<serde_json::Value>, AppError> {
    let record = load_target(&state, &subject, &id).await?;
    Ok(Json(json!(TargetView::new(&record))))
}

async fn serve_target_file(
    state: &AppState,
    subject: &str,
    id: &str,
    name: &str,
    headers: &HeaderMap,
) -> Result<Response, AppError> {
    let record = load_target(state, subject, id).await?;
    let Some(a) = record.artifacts.iter().find(|a| a.name == name) else {
        let names: Vec<_> = record.artifacts.iter().map(|a| a.name.as_str()).collect();
        return Err(AppError::NotFound { message: format!("target {id:?} has no file {name:?}; it has {names:?}") });
    };
    serve_blob(&state.cache, &a.blob, headers, Caching::Revalidate).await
}

/// `GET /api/subjects/{id}/targets/{target}/model`.
pub(super) async fn get_target_model(
    State(state): State<AppState>,
    Path((subject, id)): Path<(String, String)>,
    headers: HeaderMap,
) -> Result<Response, AppError> {
    serve_target_file(&state, &subject, &id, TARGET_MODEL, &headers).await
}

/// `GET /api/subjects/{id}/targets/{target}/files/{name}`.
pub(super) async fn get_target_file(
    State(state): State<AppState>,
    Path((subject, id, name)): Path<(String, String, String)>,
    headers: HeaderMap,
) -> Result<Response, AppError> {
    serve_target_file(&state, &subject, &id, &name, &headers).await
}

fn unprocessable(code: &'static str, message: String, hint: &str) -> AppError {
    AppError::Unprocessable { code, message, hint: hint.to_string() }
}

/// The fields of a target upload: the mesh staged on disk, the small fields in memory.
#[derive(Default)]
struct Upload {
    mesh: Option<Staged>,
    file_name: Option<String>,
    landmarks: Option<Vec<u8>>,
    name: Option<String>,
    id: Option<String>,
}

/// How reading `what` of a multipart body failed: the body deadline is 408, the size limit 413 (also when
/// they come wrapped in the multipart parser's error), anything else 400.
fn multipart_error(e: MultipartError, what: &str, hint: &str) -> AppError {
    if let Some(err) = deadline_or_limit(&e) {
        return err;
    }
    if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
        return AppError::PayloadTooLarge;
    }
    AppError::BadRequest {
        code: "bad_multipart",
        message: format!("{what} cannot be read: {}", e.body_text()),
        hint: hint.to_string(),
    }
}

/// 400 for a field that is not one of `mesh`, `landmarks`, `name` and `id`, or that came before.
fn check_new_field(upload: &Upload, field_name: &str) -> Result<(), AppError> {
    let seen = match field_name {
        "mesh" => upload.mesh.is_some(),
        "landmarks" => upload.landmarks.is_some(),
        "name" => upload.name.is_some(),
        "id" => upload.id.is_some(),
        other => {
            return Err(AppError::BadRequest {
                code: "bad_multipart",
                message: format!("unknown multipart field {other:?}"),
                hint: "fields are mesh (required), landmarks, name and id".to_string(),
            });
        }
    };
    if seen {
        return Err(AppError::BadRequest {
            code: "bad_multipart",
            message: format!("the multipart field {field_name:?} appears more than once"),
            hint: "send each of mesh, landmarks, name and id at most once".to_string(),
        });
    }
    Ok(())
}

/// Reads the multipart fields `mesh` (staged to disk as it arrives), `landmarks`, `name` and `id`, every
/// byte counted against `reservation`; any other field is refused.
async fn read_upload(
    mut multipart: Multipart,
    uploads: &Uploads,
    reservation: &mut Reservation,
) -> Result<Upload, AppError> {
    let mut upload = Upload::default();
    let body_hint = "send curl -F mesh=@head.obj [-F landmarks=@landmarks.json]";
    while let Some(field) =
        multipart.next_field().await.map_err(|e| multipart_error(e, "the multipart body", body_hint))?
    {
        let field_name = field.name().unwrap_or("").to_string();
        check_new_field(&upload, &field_name)?;
        let what = format!("the multipart field {field_name:?}");
        let on_error = |e| multipart_error(e, &what, "send the whole file");
        match field_name.as_str() {
            "mesh" => {
                upload.file_name = field.file_name().map(str::to_string);
                upload.mesh = Some(uploads.stage(field, reservation, on_error).await?);
            }
            "landmarks" => upload.landmarks = Some(collect(field, reservation, on_error).await?),
            _ => {
                let text = String::from_utf8_lossy(&collect(field, reservation, on_error).await?).trim().to_string();
                if field_name == "name" {
                    upload.name = Some(text);
                } else {
                    upload.id = Some(text);
                }
            }
        }
    }
    Ok(upload)
}

/// Imports the mesh and parses the landmarks, and checks that the mesh can be aligned: everything that can be
/// wrong with an upload is found here, before a job exists or anything is stored.
fn check_upload(
    mesh_bytes: &[u8],
    format: Option<MeshFormat>,
    landmarks: Option<&[u8]>,
    limits: &ImportLimits,
) -> Result<(TargetMesh, Option<Landmarks>), AppError> {
    if detect_format(mesh_bytes).is_none() && format.is_none() {
        return Err(unprocessable(
            "bad_mesh",
            "the mesh is neither OBJ text nor binary glTF".to_string(),
            "send a .obj or a .glb (embedded buffers) file",
        ));
    }
    let mesh = import_mesh(mesh_bytes, format, limits).map_err(AppError::from)?;
    let landmarks = match landmarks {
        Some(b) => Some(
            Landmarks::parse(b, mesh.positions_mm.len())
                .map_err(|e| unprocessable("bad_landmarks", e.message, LANDMARKS_HINT))?,
        ),
        None => None,
    };
    check_alignable(&mesh, landmarks.as_ref()).map_err(|e| match e.kind {
        TransferErrorKind::NoSkin => {
            unprocessable("no_skin", e.message, "upload the head or face mesh with its skin around the eyes")
        }
        TransferErrorKind::EyesClosed => {
            unprocessable("eyes_closed", e.message, "the model needs an open neutral pose: export the eyes open")
        }
        TransferErrorKind::EyeRegionNotFound => unprocessable("eye_region_not_found", e.message, LANDMARKS_HINT),
        _ => unprocessable("bad_landmarks", e.message, LANDMARKS_HINT),
    })?;
    Ok((mesh, landmarks))
}

/// The mesh format a file name's extension names.
fn format_of(file_name: Option<&str>) -> Option<MeshFormat> {
    match file_name.and_then(|f| f.rsplit('.').next()).map(str::to_ascii_lowercase).as_deref() {
        Some("glb") => Some(MeshFormat::Glb),
        Some("obj") => Some(MeshFormat::Obj),
        _ => None,
    }
}

/// `POST /api/subjects/{id}/targets`: multipart fields `mesh` (OBJ or binary glTF), optional `landmarks`
/// (JSON), `name` and `id`.
pub(super) async fn create_target(
    State(state): State<AppState>,
    Path(subject): Path<String>,
    headers: HeaderMap,
    multipart: Result<Multipart, axum::extract::multipart::MultipartRejection>,
) -> Result<Response, AppError> {
    let subject_record = load_subject(&state, &subject).await?;
    let multipart = multipart.map_err(|_| {
        let got = headers.get(header::CONTENT_TYPE).and_then(|v| v.to_str().ok()).unwrap_or("").to_string();
        AppError::UnsupportedMediaType { got }
    })?;
    state.jobs.check_capacity()?;
    let mut reservation = state.uploads.reserve(&headers)?;
    let upload = read_upload(multipart, &state.uploads, &mut reservation).await?;
    let Some(staged_mesh) = upload.mesh else {
        return Err(AppError::BadRequest {
            code: "missing_mesh",
            message: "the upload has no mesh field".to_string(),
            hint: "send curl -F mesh=@head.obj (OBJ or binary glTF .glb)".to_string(),
        });
    };
    let id = match upload.id {
        Some(id) => {
            checked_id(&id, "target")?;
            id
        }
        None => new_id("t-"),
    };
    if state.cache.target(&id).await?.is_some() || state.jobs.is_building(&id) {
        return Err(AppError::Conflict { message: format!("target {id:?} exists or is being transferred") });
    }
    let format = format_of(upload.file_name.as_deref());
    let limits = ImportLimits {
        max_bytes: state.limits.max_capture_bytes,
        max_vertices: state.limits.max_mesh_vertices,
        max_faces: state.limits.max_mesh_faces,
    };
    if let Some(n) = upload.name.as_deref().filter(|n| !n.is_empty()) {
        checked_name(n, "leave the name field out to use the mesh's file name")?;
    }
    let name = upload.name.filter(|n| !n.is_empty()).or(upload.file_name).unwrap_or_else(|| id.clone());
    let name = if checked_name(&name, "").is_ok() { name } else { id.clone() };
    let landmarks_bytes = upload.landmarks;
    let (mesh, landmarks) = blocking(move || {
        let mesh_bytes = staged_mesh.read()?;
        check_upload(&mesh_bytes, format, landmarks_bytes.as_deref(), &limits)
    })
    .await?;
    let source = TargetSource::Upload { mesh, landmarks: landmarks.map(Box::new) };
    let job = start_transfer(&state, &subject_record, id.clone(), name, source)?;
    drop(reservation);
    Ok(super::job_accepted(&job, "target", &format!("/api/subjects/{subject}/targets/{id}")))
}

/// Starts the job that transfers `source` onto the subject of `subject_record` and stores the result as
/// target `target_id` ([`build_target`]). Uploads and the default head take this same path.
pub(crate) fn start_transfer(
    state: &AppState,
    subject_record: &SubjectRecord,
    target_id: String,
    name: String,
    source: TargetSource,
) -> Result<JobRecord, AppError> {
    let subject_id = subject_record.id.clone();
    let Some(subject_model) = subject_record.artifacts.iter().find(|a| a.name == FULL_MODEL).map(|a| a.blob.clone())
    else {
        return Err(AppError::Internal(format!("subject {subject_id} has no {FULL_MODEL}")));
    };
    let repo = state.repo.clone();
    let config = TransferConfig { bake: state.bake, ..TransferConfig::default() };
    let build = TargetBuild { subject_id, subject_model, target_id: target_id.clone(), name, source, config };
    let work = move |ctx: &JobContext<'_>| {
        ctx.with_progress(|progress| build_target(&repo, build, progress)).map(|_| ()).map_err(Into::into)
    };
    Ok(state.jobs.start("transfer_target", target_id, Box::new(work))?)
}
