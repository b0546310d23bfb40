//! Target transfer over HTTP: upload a character mesh against a subject (multipart), follow the job, download
//! the target document and its own textures. The built-in default head takes the same job ([`start_transfer`]).

use std::sync::Arc;

use axum::extract::{Multipart, Path, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{Json, Response};
use serde_json::json;

use gazeskin_shared::decode_model;
use gazeskin_shared::target::{TransferReport, encode_target};
use gazeskin_shared::texture::TextureInfo;

use crate::actor::{ActorConfig, VirtualActor};
use crate::build::FULL_MODEL;
use crate::character::{HeadConfig, default_head};
use crate::mesh::{ImportLimits, MeshFormat, TargetMesh, detect_format, import_mesh};
use crate::storage::{ArtifactRef, Encoding, SubjectRecord, new_id, now_unix_ms};
use crate::transfer::{Landmarks, TransferConfig, TransferErrorKind, check_alignable, transfer};

use super::artifacts::{Caching, serve_blob};
use super::error::AppError;
use super::jobs::{JobContext, JobFailure};
use super::{AppState, blocking, checked_id, load_subject};

/// Artifact name of the target document.
pub const TARGET_MODEL: &str = "target.gzt";

/// Media type of a target document.
pub const TARGET_MEDIA_TYPE: &str = "application/vnd.gazeskin.target+msgpack";

/// What a target record's metadata holds.
#[derive(serde::Serialize, serde::Deserialize)]
struct TargetMeta {
    subject_id: String,
    n_vertices: u32,
    report: TransferReport,
    textures: Vec<TextureInfo>,
}

async fn load_target(state: &AppState, subject: &str, id: &str) -> Result<Arc<SubjectRecord>, AppError> {
    checked_id(id, "target")?;
    let found = state.cache.target(id).await?;
    match found {
        Some(t) if t.meta["subject_id"] == subject => Ok(t),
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

fn describe(record: &SubjectRecord) -> serde_json::Value {
    let subject = record.meta["subject_id"].as_str().unwrap_or_default();
    let base = format!("/api/subjects/{subject}/targets/{}", record.id);
    let artifacts: Vec<_> =
        record.artifacts.iter().map(|a| super::artifact_json(a, format!("{base}/files/{}", a.name))).collect();
    json!({
        "id": record.id,
        "name": record.name,
        "subject_id": subject,
        "created_unix_ms": record.created_unix_ms,
        "n_vertices": record.meta["n_vertices"],
        "report": record.meta["report"],
        "textures": record.meta["textures"],
        "artifacts": artifacts,
        "links": { "self": base, "model": format!("{base}/model") },
    })
}

/// `GET /api/subjects/{id}/targets`.
pub(super) async fn list_targets(
    State(state): State<AppState>,
    Path(subject): Path<String>,
) -> Result<Json<serde_json::Value>, AppError> {
    load_subject(&state, &subject).await?;
    let all = state.cache.targets().await?;
    let list: Vec<_> = all.iter().filter(|t| t.meta["subject_id"] == subject.as_str()).map(|t| describe(t)).collect();
    Ok(Json(json!({ "targets": list })))
}

/// `GET /api/subjects/{id}/targets/{target}`.
pub(super) async fn get_target(
    State(state): State<AppState>,
    Path((subject, id)): Path<(String, String)>,
) -> Result<Json<serde_json::Value>, AppError> {
    let record = load_target(&state, &subject, &id).await?;
    Ok(Json(describe(&record)))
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

/// `POST /api/subjects/{id}/targets`: multipart fields `mesh` (OBJ or binary glTF), optional `landmarks`
/// (JSON), `name` and `id`.
pub(super) async fn create_target(
    State(state): State<AppState>,
    Path(subject): Path<String>,
    headers: HeaderMap,
    multipart: Result<Multipart, axum::extract::multipart::MultipartRejection>,
) -> Result<Response, AppError> {
    let subject_record = load_subject(&state, &subject).await?;
    let mut multipart = multipart.map_err(|_| {
        let got = headers.get(header::CONTENT_TYPE).and_then(|v| v.to_str().ok()).unwrap_or("").to_string();
        AppError::UnsupportedMediaType { got }
    })?;
    let (mut mesh_bytes, mut file_name, mut landmarks_bytes, mut name, mut id) = (None, None, None, None, None);
    loop {
        let field = match multipart.next_field().await {
            Ok(Some(f)) => f,
            Ok(None) => break,
            Err(e) => {
                let status = e.status();
                return Err(if status == StatusCode::PAYLOAD_TOO_LARGE {
                    AppError::PayloadTooLarge
                } else {
                    AppError::BadRequest {
                        code: "bad_multipart",
                        message: format!("the multipart body cannot be read: {}", e.body_text()),
                        hint: "send curl -F mesh=@head.obj [-F landmarks=@landmarks.json]".to_string(),
                    }
                });
            }
        };
        let field_name = field.name().unwrap_or("").to_string();
        let fname = field.file_name().map(str::to_string);
        let data = field.bytes().await.map_err(|e| {
            if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
                AppError::PayloadTooLarge
            } else {
                AppError::BadRequest {
                    code: "bad_multipart",
                    message: format!("the multipart field {field_name:?} cannot be read: {}", e.body_text()),
                    hint: "send the whole file".to_string(),
                }
            }
        })?;
        match field_name.as_str() {
            "mesh" => {
                mesh_bytes = Some(data);
                file_name = fname;
            }
            "landmarks" => landmarks_bytes = Some(data),
            "name" => name = Some(String::from_utf8_lossy(&data).trim().to_string()),
            "id" => id = Some(String::from_utf8_lossy(&data).trim().to_string()),
            other => {
                return Err(AppError::BadRequest {
                    code: "bad_multipart",
                    message: format!("unknown multipart field {other:?}"),
                    hint: "fields are mesh (required), landmarks, name and id".to_string(),
                });
            }
        }
    }
    let Some(mesh_bytes) = mesh_bytes else {
        return Err(AppError::BadRequest {
            code: "missing_mesh",
            message: "the upload has no mesh field".to_string(),
            hint: "send curl -F mesh=@head.obj (OBJ or binary glTF .glb)".to_string(),
        });
    };
    let id = match id {
        Some(id) => {
            checked_id(&id, "target")?;
            id
        }
        None => new_id("t-"),
    };
    if state.cache.target(&id).await?.is_some() || state.jobs.is_building(&id) {
        return Err(AppError::Conflict { message: format!("target {id:?} exists or is being transferred") });
    }
    let hint = match file_name.as_deref().and_then(|f| f.rsplit('.').next()).map(str::to_ascii_lowercase).as_deref() {
        Some("glb") => Some(MeshFormat::Glb),
        Some("obj") => Some(MeshFormat::Obj),
        _ => None,
    };
    let limits = ImportLimits {
        max_bytes: state.limits.max_capture_bytes,
        max_vertices: state.limits.max_mesh_vertices,
        max_faces: state.limits.max_mesh_faces,
    };
    let name = name.filter(|n| !n.is_empty()).or(file_name).unwrap_or_else(|| id.clone());
    // Everything that can be wrong with the upload is found here, before a job exists or anything is stored.
    let (mesh, landmarks) = blocking(move || {
        if detect_format(&mesh_bytes).is_none() && hint.is_none() {
            return Err(unprocessable(
                "bad_mesh",
                "the mesh is neither OBJ text nor binary glTF".to_string(),
                "send a .obj or a .glb (embedded buffers) file",
            ));
        }
        let mesh = import_mesh(&mesh_bytes, hint, &limits).map_err(|e| {
            unprocessable("bad_mesh", e.message, "fix the file or export it again as OBJ or binary glTF")
        })?;
        let landmarks = match landmarks_bytes {
            Some(b) => Some(
                Landmarks::parse(&b, mesh.positions_mm.len())
                    .map_err(|e| unprocessable("bad_landmarks", e.message, crate::transfer::LANDMARKS_HINT))?,
            ),
            None => None,
        };
        check_alignable(&mesh, landmarks.as_ref()).map_err(|e| {
            let code =
                if e.kind == TransferErrorKind::EyeRegionNotFound { "eye_region_not_found" } else { "bad_landmarks" };
            unprocessable(code, e.message, crate::transfer::LANDMARKS_HINT)
        })?;
        Ok((mesh, landmarks))
    })
    .await?;
    let job = start_transfer(
        &state,
        &subject_record,
        id.clone(),
        name,
        TargetSource::Upload { mesh, landmarks: landmarks.map(Box::new) },
    )?;
    Ok(super::job_accepted(&job, "target", &format!("/api/subjects/{subject}/targets/{id}")))
}

/// Where a transfer job's character comes from.
pub(crate) enum TargetSource {
    /// An upload, imported and checked before the job started.
    Upload {
        /// The imported mesh.
        mesh: TargetMesh,
        /// Its landmarks, if sent (boxed: with lid margins they are larger than the other variant).
        landmarks: Option<Box<Landmarks>>,
    },
    /// The built-in default head of the virtual actor (`character.rs`), generated inside the job; it brings
    /// its own landmarks and an albedo texture.
    DefaultHead(ActorConfig, HeadConfig),
}

/// Starts the job that transfers `source` onto the subject of `subject_record` and stores the result as
/// target `target_id`: blobs first (the document, the target's own maps, an albedo when the character has
/// one), then the target record. Uploads and the default head take this same path.
pub(crate) fn start_transfer(
    state: &AppState,
    subject_record: &SubjectRecord,
    target_id: String,
    target_name: String,
    source: TargetSource,
) -> Result<crate::storage::JobRecord, AppError> {
    let subject_id = subject_record.id.clone();
    let Some(full_blob) = subject_record.artifacts.iter().find(|a| a.name == FULL_MODEL).map(|a| a.blob.clone()) else {
        return Err(AppError::Internal(format!("subject {subject_id} has no {FULL_MODEL}")));
    };
    let repo = state.repo.clone();
    let transfer_config = TransferConfig { bake: state.bake, ..TransferConfig::default() };
    state.jobs.start(
        "transfer_target",
        target_id.clone(),
        Box::new(move |ctx: &JobContext<'_>| {
            ctx.progress("load", 0.0);
            let bytes = repo
                .blob(&full_blob.hash, Encoding::Identity)
                .map_err(|e| JobFailure::internal(e.to_string()))?
                .ok_or_else(|| JobFailure::internal("subject model blob missing".to_string()))?;
            let model = decode_model(&bytes).map_err(|e| JobFailure::internal(e.to_string()))?;
            let (mesh, landmarks, albedo) = match source {
                TargetSource::Upload { mesh, landmarks } => (mesh, landmarks.map(|l| *l), None),
                TargetSource::DefaultHead(actor_config, head_config) => {
                    if !ctx.progress("generate", 0.02) {
                        return Err(JobFailure::cancelled());
                    }
                    let actor = VirtualActor::new(actor_config)
                        .map_err(|e| JobFailure::internal(format!("virtual actor settings: {e}")))?;
                    let head = default_head(&actor, &head_config).map_err(|e| JobFailure::internal(e.message))?;
                    (head.mesh, Some(head.landmarks), Some((head.albedo_png, head.albedo_info)))
                }
            };
            let out = transfer(
                &model,
                &subject_id,
                &target_name,
                &mesh,
                landmarks.as_ref(),
                &transfer_config,
                &mut |stage, f| ctx.progress(stage, 0.1 + 0.85 * f),
                &|| ctx.is_cancelled(),
            )
            .map_err(|e| match e.kind {
                TransferErrorKind::Cancelled => JobFailure::cancelled(),
                TransferErrorKind::Internal | TransferErrorKind::BadSubject => JobFailure::internal(e.message),
                _ => JobFailure::client(e.message),
            })?;
            if !ctx.progress("store", 0.96) {
                return Err(JobFailure::cancelled());
            }
            let internal = |e: crate::storage::StorageError| JobFailure::internal(e.to_string());
            let doc = encode_target(&out.target).map_err(|e| JobFailure::internal(e.to_string()))?;
            // Dropped uncommitted (cancelled or failed below), the stage deletes the blobs it stored.
            let mut stage = repo.stage();
            let mut artifacts = vec![ArtifactRef {
                name: TARGET_MODEL.to_string(),
                blob: stage.put(&doc, TARGET_MEDIA_TYPE).map_err(internal)?,
            }];
            let mut textures: Vec<TextureInfo> = Vec::new();
            for t in &out.textures {
                artifacts.push(ArtifactRef {
                    name: t.info.kind.file_name().to_string(),
                    blob: stage.put(&t.png, "image/png").map_err(internal)?,
                });
                textures.push(t.info.clone());
            }
            if let Some((png, info)) = &albedo {
                artifacts.push(ArtifactRef {
                    name: info.kind.file_name().to_string(),
                    blob: stage.put(png, "image/png").map_err(internal)?,
                });
                textures.push(info.clone());
            }
            let meta = TargetMeta {
                subject_id: subject_id.clone(),
                n_vertices: out.target.mesh.n_vertices,
                report: out.target.report.clone(),
                textures,
            };
            let record = SubjectRecord {
                id: target_id.clone(),
                name: target_name.clone(),
                created_unix_ms: now_unix_ms(),
                artifacts,
                meta: serde_json::to_value(&meta).map_err(|e| JobFailure::internal(e.to_string()))?,
            };
            if ctx.is_cancelled() {
                return Err(JobFailure::cancelled());
            }
            stage.commit_target(&record).map_err(internal)?;
            ctx.progress("store", 1.0);
            Ok(())
        }),
    )
}
