//! Building a subject: capture set -> fitted model -> baked textures -> durable artifacts and metadata.
//!
//! This is the job the server runs for an uploaded capture set and for the built-in default subject; it knows
//! nothing of HTTP. Blobs are written first, the subject's metadata last ([`Repository::commit_subject`]), so
//! a crash anywhere leaves the old set of subjects or the new one.

use serde::{Deserialize, Serialize};

use gazeskin_shared::model::FitReport;
use gazeskin_shared::texture::TextureInfo;
use gazeskin_shared::{FormatError, SubjectModel, encode_model};

use gazeskin_pipeline::bake::{BakeConfig, BakeError, BakeErrorKind, bake_textures_with_progress};
use gazeskin_pipeline::capture::CaptureSet;
use gazeskin_pipeline::fit::{FitConfig, FitError, FitErrorKind, fit_with_progress};
use gazeskin_pipeline::progress::{Cancelled, Progress};

use crate::store::{ArtifactRef, Repository, StorageError, StorageErrorKind, SubjectRecord, now_unix_ms};

/// Media type of a model document.
pub const MODEL_MEDIA_TYPE: &str = "application/vnd.gazeskin.model+msgpack";

/// Artifact name of the reduced model (what the client downloads).
pub const REDUCED_MODEL: &str = "model.gzm";

/// Artifact name of the full model (with L, M and the skull).
pub const FULL_MODEL: &str = "model-full.gzm";

/// What the subject's metadata says beside its artifacts (kept in [`SubjectRecord::meta`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SubjectMeta {
    /// Skin vertices of the model.
    pub n_vertices: u32,
    /// Principal components k.
    pub n_components: u32,
    /// Frames of the capture set.
    pub n_capture_frames: u32,
    /// The fit report (held-out errors, PCA variance).
    pub report: FitReport,
    /// The baked textures, in the order of the artifacts that hold them.
    pub textures: Vec<TextureInfo>,
}

/// Settings of a build.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BuildConfig {
    /// Fitting.
    pub fit: FitConfig,
    /// Texture baking.
    pub bake: BakeConfig,
}

/// Stages a build reports progress for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BuildStage {
    /// Checking the capture set.
    Validate,
    /// Fitting the models (the largest part).
    Fit,
    /// Baking the skull, normal and globe maps.
    Bake,
    /// Writing artifacts and committing the metadata.
    Store,
}

impl BuildStage {
    /// Lower-case name, as job records show it.
    pub fn name(self) -> &'static str {
        match self {
            BuildStage::Validate => "validate",
            BuildStage::Fit => "fit",
            BuildStage::Bake => "bake",
            BuildStage::Store => "store",
        }
    }
}

/// Why a build failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum BuildErrorKind {
    /// The capture set cannot be fitted (the message says why); the client's fault.
    BadCapture,
    /// Stopped by a cancel request or by shutdown.
    Cancelled,
    /// Another upload with the same id was stored first; the client's to resolve.
    Exists,
    /// Storage or baking failed; the server's fault.
    Internal,
}

/// A failed build; each case keeps the error it came from as its `source()`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BuildError {
    /// The fit refused the capture set (its message is for the client).
    #[error("{0}")]
    Fit(#[source] FitError),
    /// Stopped by a cancel request or by shutdown.
    #[error("build cancelled")]
    Cancelled,
    /// Baking the subject's maps failed.
    #[error("bake: {0}")]
    Bake(#[source] BakeError),
    /// Encoding the model document failed.
    #[error("encode: {0}")]
    Encode(#[source] FormatError),
    /// Writing blobs or the record failed.
    #[error("storage: {0}")]
    Storage(#[source] StorageError),
    /// The metadata did not serialize.
    #[error("metadata: {0}")]
    Metadata(#[from] serde_json::Error),
}

impl BuildError {
    /// Whose fault it is, as job records tell it.
    pub fn kind(&self) -> BuildErrorKind {
        match self {
            BuildError::Fit(_) => BuildErrorKind::BadCapture,
            BuildError::Cancelled => BuildErrorKind::Cancelled,
            BuildError::Storage(e) if e.kind == StorageErrorKind::Exists => BuildErrorKind::Exists,
            // A skull or rest shape the maps cannot be baked from is the capture's, and its message says so.
            BuildError::Bake(e) if matches!(e.kind, BakeErrorKind::MissingSkull | BakeErrorKind::BadMesh) => {
                BuildErrorKind::BadCapture
            }
            _ => BuildErrorKind::Internal,
        }
    }

    /// What a job record may say about a server-side failure: the reason without internals (storage
    /// messages name paths and OS errors, which only the log gets).
    pub fn public_reason(&self) -> String {
        let detail = match self {
            BuildError::Storage(e) if e.kind == StorageErrorKind::Io => "storage i/o failed".to_string(),
            BuildError::Storage(e) => format!("storage: {}", e.message),
            BuildError::Metadata(_) => "the subject's metadata did not serialize".to_string(),
            other => other.to_string(),
        };
        format!("the server failed to build the subject ({detail}); retry, the server log has the details")
    }
}

impl From<FitError> for BuildError {
    fn from(e: FitError) -> Self {
        if e.kind == FitErrorKind::Cancelled { BuildError::Cancelled } else { BuildError::Fit(e) }
    }
}

impl From<BakeError> for BuildError {
    fn from(e: BakeError) -> Self {
        if e.kind == BakeErrorKind::Cancelled { BuildError::Cancelled } else { BuildError::Bake(e) }
    }
}

impl From<StorageError> for BuildError {
    fn from(e: StorageError) -> Self {
        if e.kind == StorageErrorKind::Cancelled { BuildError::Cancelled } else { BuildError::Storage(e) }
    }
}

impl From<Cancelled> for BuildError {
    fn from(_: Cancelled) -> Self {
        BuildError::Cancelled
    }
}

/// Fits, bakes and stores a subject with id `id`; reports the stages of [`BuildStage`] by name to `progress`
/// (fractions of the whole build) and stops when it is cancelled (nothing is committed then).
pub fn build_subject(
    repo: &Repository,
    id: &str,
    name: &str,
    capture: &CaptureSet,
    config: &BuildConfig,
    progress: &mut Progress,
) -> Result<SubjectRecord, BuildError> {
    progress.step(BuildStage::Validate.name(), 0.0)?;
    // Fitting is about 60 % of the time, baking 35 %, storing the rest.
    let mut model = fit_with_progress(capture, &config.fit, &mut progress.span(0.0, 0.6))?;
    model.name = name.to_string();
    progress.step(BuildStage::Bake.name(), 0.6)?;
    let textures = bake_textures_with_progress(&model, &config.bake, &mut progress.span(0.6, 0.95))?;
    progress.step(BuildStage::Store.name(), 0.95)?;
    let encode = |m: &SubjectModel| encode_model(m).map_err(BuildError::Encode);
    let mut stage = repo.stage();
    // Each blob is compressed (gzip -9, brotli q9) as it is stored, which takes seconds for the full model:
    // the compression checks for a cancel between pieces, and the stage between blobs.
    let mut put = |bytes: &[u8], media_type: &str, progress: &mut Progress| -> Result<_, BuildError> {
        progress.check()?;
        Ok(stage.put_or_stop(bytes, media_type, &|| progress.is_cancelled())?)
    };
    let mut artifacts = vec![
        ArtifactRef {
            name: REDUCED_MODEL.to_string(),
            blob: put(&encode(&model.to_reduced())?, MODEL_MEDIA_TYPE, progress)?,
        },
        ArtifactRef { name: FULL_MODEL.to_string(), blob: put(&encode(&model)?, MODEL_MEDIA_TYPE, progress)? },
    ];
    for t in &textures {
        let blob = put(&t.png, "image/png", progress)?;
        artifacts.push(ArtifactRef { name: t.info.kind.file_name().to_string(), blob });
    }
    let meta = SubjectMeta {
        n_vertices: model.skin.n_vertices,
        n_components: model.reduced.n_components() as u32,
        n_capture_frames: capture.frames.len() as u32,
        report: model.report.clone(),
        textures: textures.iter().map(|t| t.info.clone()).collect(),
    };
    let record = SubjectRecord {
        id: id.to_string(),
        name: name.to_string(),
        created_unix_ms: now_unix_ms(),
        artifacts,
        meta: serde_json::to_value(&meta)?,
    };
    progress.step(BuildStage::Store.name(), 0.99)?;
    stage.commit_subject(&record)?;
    progress.report(BuildStage::Store.name(), 1.0);
    Ok(record)
}
