//! Building a target: a character mesh transferred onto a subject, its document and maps stored as blobs,
//! then its record committed (last), as [`super::subject`] does for subjects. Uploads and the built-in default
//! head take this same path; it knows nothing of HTTP.

use gazeskin_shared::target::{encode_client_target, encode_target};
use gazeskin_shared::texture::TextureInfo;
use gazeskin_shared::{FormatError, decode_model};

use gazeskin_pipeline::capture::actor::{ActorConfig, VirtualActor};
use gazeskin_pipeline::character::ict::{FaceConfig, ict_face};
use gazeskin_pipeline::character::{CharacterError, HeadConfig, default_head};
use gazeskin_pipeline::mesh::TargetMesh;
use gazeskin_pipeline::progress::{Cancelled, Progress};
use gazeskin_pipeline::transfer::{
    Landmarks, TransferConfig, TransferError, TransferErrorKind, TransferRequest, transfer,
};

use super::JobFailure;
use crate::store::{
    ArtifactRef, BlobRef, Encoding, Repository, StorageError, StorageErrorKind, TargetMeta, TargetRecord, now_unix_ms,
};

/// Artifact name of the target document (the full form, format version 1: B and the extrapolation too).
pub const TARGET_MODEL: &str = "target.gzt";

/// Artifact name of the target's client form (format version 3, 2 in targets stored before: what the client
/// reads, quantized), the one the page downloads.
pub const CLIENT_TARGET_MODEL: &str = "client.gzt";

/// Media type of a target document.
pub const TARGET_MEDIA_TYPE: &str = "application/vnd.gazeskin.target+msgpack";

/// Where a transfer job's character comes from.
#[derive(Debug)]
pub enum TargetSource {
    /// An upload, imported and checked before the job started.
    Upload {
        /// The imported mesh.
        mesh: TargetMesh,
        /// Its landmarks, if sent (boxed: with lid margins they are larger than the other variant).
        landmarks: Option<Box<Landmarks>>,
    },
    /// The built-in default head of the virtual actor (`gazeskin_pipeline::character`), generated inside the
    /// job; it brings its own landmarks and an albedo texture.
    DefaultHead(ActorConfig, HeadConfig),
    /// The built-in ICT-FaceKit face (`gazeskin_pipeline::character::ict`), generated inside the job with its
    /// landmarks and albedo.
    IctFace(FaceConfig),
}

/// One target build.
#[derive(Debug)]
pub struct TargetBuild {
    /// The subject it binds to.
    pub subject_id: String,
    /// The subject's full model document (the transfer needs its lids and skull).
    pub subject_model: BlobRef,
    /// The new target's id.
    pub target_id: String,
    /// Its display name.
    pub name: String,
    /// The character.
    pub source: TargetSource,
    /// Transfer settings.
    pub config: TransferConfig,
}

/// A failed target build; each case keeps the error it came from.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TargetBuildError {
    /// The transfer failed (for [`TransferErrorKind::Internal`] and `BadSubject` the server's fault, else the
    /// upload's).
    #[error("{0}")]
    Transfer(#[source] TransferError),
    /// Stopped by a cancel request or shutdown.
    #[error("transfer cancelled")]
    Cancelled,
    /// The subject's model blob is missing or does not decode.
    #[error("subject model: {0}")]
    SubjectModel(String),
    /// A model document did not decode or encode.
    #[error("document: {0}")]
    Format(#[from] FormatError),
    /// The default head could not be generated.
    #[error("default head: {0}")]
    Character(#[from] CharacterError),
    /// Writing blobs or the record failed.
    #[error("storage: {0}")]
    Storage(#[source] StorageError),
}

impl From<StorageError> for TargetBuildError {
    fn from(e: StorageError) -> Self {
        if e.kind == StorageErrorKind::Cancelled { TargetBuildError::Cancelled } else { TargetBuildError::Storage(e) }
    }
}

impl From<TransferError> for TargetBuildError {
    fn from(e: TransferError) -> Self {
        if e.kind == TransferErrorKind::Cancelled { TargetBuildError::Cancelled } else { TargetBuildError::Transfer(e) }
    }
}

impl From<Cancelled> for TargetBuildError {
    fn from(_: Cancelled) -> Self {
        TargetBuildError::Cancelled
    }
}

impl From<TargetBuildError> for JobFailure {
    fn from(e: TargetBuildError) -> JobFailure {
        match e {
            TargetBuildError::Cancelled => JobFailure::cancelled(),
            TargetBuildError::Transfer(t)
                if !matches!(t.kind, TransferErrorKind::Internal | TransferErrorKind::BadSubject) =>
            {
                JobFailure::client(t.message)
            }
            TargetBuildError::Storage(e) if e.kind == StorageErrorKind::Exists => JobFailure::client(e.message),
            TargetBuildError::Storage(e) if e.kind == StorageErrorKind::Io => JobFailure::internal(
                e.message,
                "the server failed to store the target (storage i/o failed); retry, the server log has the details"
                    .to_string(),
            ),
            other => {
                let reason =
                    format!("the server failed to build the target ({other}); retry, the server log has the details");
                JobFailure::internal(other.to_string(), reason)
            }
        }
    }
}

/// Transfers the character of `build` onto its subject and stores the result: blobs first (the document, the
/// target's own maps, the character's albedo and skin detail when it has them), then the target record. Reports load, generate,
/// the transfer's own stages and store to `progress`.
pub fn build_target(
    repo: &Repository,
    build: TargetBuild,
    progress: &mut Progress,
) -> Result<TargetRecord, TargetBuildError> {
    progress.report("load", 0.0);
    let bytes = repo
        .blob(&build.subject_model.hash, Encoding::Identity)?
        .ok_or_else(|| TargetBuildError::SubjectModel("the blob is missing".to_string()))?;
    let model = decode_model(&bytes)?;
    // The character's own textures (albedo, skin detail) ride along with the target's baked maps.
    let (mesh, landmarks, own_textures) = match build.source {
        TargetSource::Upload { mesh, landmarks } => (mesh, landmarks.map(|l| *l), Vec::new()),
        TargetSource::DefaultHead(actor_config, head_config) => {
            progress.step("generate", 0.02)?;
            let actor = VirtualActor::new(actor_config)
                .map_err(|e| TargetBuildError::SubjectModel(format!("virtual actor settings: {e}")))?;
            let head = default_head(&actor, &head_config)?;
            (head.mesh, Some(head.landmarks), vec![(head.albedo_jpeg, head.albedo_info)])
        }
        TargetSource::IctFace(face_config) => {
            progress.step("generate", 0.02)?;
            let face = ict_face(&face_config)?;
            let textures = vec![(face.albedo_jpeg, face.albedo_info), (face.detail_jpeg, face.detail_info)];
            (face.mesh, Some(face.landmarks), textures)
        }
    };
    let request = TransferRequest {
        subject: &model,
        subject_id: &build.subject_id,
        name: &build.name,
        mesh: &mesh,
        landmarks: landmarks.as_ref(),
        config: &build.config,
    };
    let out = transfer(&request, &mut progress.span(0.1, 0.95))?;
    progress.step("store", 0.96)?;
    let doc = encode_target(&out.target)?;
    // Dropped uncommitted (cancelled or failed below), the stage deletes the blobs it stored.
    let mut stage = repo.stage();
    // The document is compressed (gzip, brotli) as it is stored, which takes a second for a large mesh: the
    // compression checks for a cancel between pieces, and the stage between blobs.
    let mut put = |bytes: &[u8], media_type: &str, progress: &mut Progress| -> Result<_, TargetBuildError> {
        progress.check()?;
        Ok(stage.put_or_stop(bytes, media_type, &|| progress.is_cancelled())?)
    };
    let client_doc = encode_client_target(&out.target)?;
    let mut artifacts = vec![
        ArtifactRef { name: TARGET_MODEL.to_string(), blob: put(&doc, TARGET_MEDIA_TYPE, progress)? },
        ArtifactRef { name: CLIENT_TARGET_MODEL.to_string(), blob: put(&client_doc, TARGET_MEDIA_TYPE, progress)? },
    ];
    let mut textures: Vec<TextureInfo> = Vec::new();
    let own = own_textures.iter().map(|(bytes, info)| (bytes, info));
    for (bytes, info) in out.textures.iter().map(|t| (&t.png, &t.info)).chain(own) {
        let blob = put(bytes, info.kind.media_type(), progress)?;
        artifacts.push(ArtifactRef { name: info.kind.file_name().to_string(), blob });
        textures.push(info.clone());
    }
    let meta = TargetMeta {
        subject_id: build.subject_id,
        n_vertices: out.target.mesh.n_vertices,
        report: out.target.report.clone(),
        textures,
    };
    let record =
        TargetRecord { id: build.target_id, name: build.name, created_unix_ms: now_unix_ms(), artifacts, meta };
    progress.check()?;
    stage.commit_target(&record)?;
    progress.report("store", 1.0);
    Ok(record)
}
