//! The JSON the API answers with, as typed structs: what a subject, a target and an artifact look like to a
//! client. Records are what storage keeps; views are what a client reads.

use serde::Serialize;

use gazeskin_shared::model::FitReport;
use gazeskin_shared::target::TransferReport;
use gazeskin_shared::texture::TextureInfo;

use crate::jobs::subject::SubjectMeta;
use crate::store::{ArtifactRef, SubjectRecord, TargetRecord};

/// One artifact: where to fetch it (by name, and immutable by hash) and what it is.
#[derive(Debug, Serialize)]
pub struct ArtifactView<'a> {
    /// Artifact name (`model.gzm`, `skull_depth.png`, ...).
    pub name: &'a str,
    /// Where to fetch it.
    pub url: String,
    /// The content-addressed URL, cached for a year.
    pub immutable_url: String,
    /// SHA-256 of the bytes (its strong ETag).
    pub hash: &'a str,
    /// Size in bytes.
    pub bytes: u64,
    /// Media type.
    pub media_type: &'a str,
    /// Stored encodings besides identity (`gzip`, `br`).
    pub encodings: Vec<&'static str>,
}

impl<'a> ArtifactView<'a> {
    /// The view of `a`, fetched by name from `url`.
    pub fn new(a: &'a ArtifactRef, url: String) -> ArtifactView<'a> {
        ArtifactView {
            name: &a.name,
            url,
            immutable_url: immutable_url(&a.blob.hash, &a.name),
            hash: &a.blob.hash,
            bytes: a.blob.bytes,
            media_type: &a.blob.media_type,
            encodings: a.blob.encodings.iter().filter_map(|e| e.header_value()).collect(),
        }
    }
}

/// `/api/artifacts/{hash}/{name}`.
fn immutable_url(hash: &str, name: &str) -> String {
    format!("/api/artifacts/{hash}/{name}")
}

/// Links of a subject or a target.
#[derive(Debug, Serialize)]
pub struct Links {
    /// The resource itself.
    #[serde(rename = "self")]
    pub this: String,
    /// Its model document.
    pub model: String,
}

impl Links {
    fn of(base: String) -> Links {
        Links { model: format!("{base}/model"), this: base }
    }
}

/// A texture of a subject with its URLs.
#[derive(Debug, Serialize)]
pub struct TextureView<'a> {
    /// File name.
    pub name: &'static str,
    /// Where to fetch it by name.
    pub url: String,
    /// The content-addressed URL, when the artifact is stored.
    pub immutable_url: Option<String>,
    /// Its hash, when stored.
    pub hash: Option<&'a str>,
    /// Size, range and domain.
    pub info: TextureInfo,
}

/// `GET /api/subjects/{id}`.
#[derive(Debug, Serialize)]
pub struct SubjectView<'a> {
    /// Subject id.
    pub id: &'a str,
    /// Display name.
    pub name: &'a str,
    /// Creation time, ms since the Unix epoch.
    pub created_unix_ms: u64,
    /// Skin vertices of the model.
    pub n_vertices: Option<u32>,
    /// Principal components k.
    pub n_components: Option<u32>,
    /// Cumulative explained variance of the components.
    pub explained_variance: Option<Vec<f32>>,
    /// The fit report.
    pub report: Option<FitReport>,
    /// Baked textures.
    pub textures: Vec<TextureView<'a>>,
    /// Every artifact.
    pub artifacts: Vec<ArtifactView<'a>>,
    /// Links.
    pub links: Links,
}

impl<'a> SubjectView<'a> {
    /// The view of a subject record (metadata that does not read as [`SubjectMeta`] shows as absent).
    pub fn new(record: &'a SubjectRecord) -> SubjectView<'a> {
        let meta: Option<SubjectMeta> = serde_json::from_value(record.meta.clone()).ok();
        let base = format!("/api/subjects/{}", record.id);
        let artifacts =
            record.artifacts.iter().map(|a| ArtifactView::new(a, immutable_url(&a.blob.hash, &a.name))).collect();
        let textures = meta
            .iter()
            .flat_map(|m| &m.textures)
            .map(|t| {
                let name = t.kind.file_name();
                let blob = record.artifacts.iter().find(|a| a.name == name).map(|a| &a.blob);
                TextureView {
                    name,
                    url: format!("{base}/textures/{name}"),
                    immutable_url: blob.map(|b| immutable_url(&b.hash, name)),
                    hash: blob.map(|b| b.hash.as_str()),
                    info: t.clone(),
                }
            })
            .collect();
        SubjectView {
            id: &record.id,
            name: &record.name,
            created_unix_ms: record.created_unix_ms,
            n_vertices: meta.as_ref().map(|m| m.n_vertices),
            n_components: meta.as_ref().map(|m| m.n_components),
            explained_variance: meta.as_ref().map(|m| m.report.pca.cumulative_explained_variance.clone()),
            report: meta.map(|m| m.report),
            textures,
            artifacts,
            links: Links::of(base),
        }
    }
}

/// A subject in `GET /api/subjects`.
#[derive(Debug, Serialize)]
pub struct SubjectSummary<'a> {
    /// Subject id.
    pub id: &'a str,
    /// Display name.
    pub name: &'a str,
    /// Creation time, ms since the Unix epoch.
    pub created_unix_ms: u64,
    /// Skin vertices of the model.
    pub n_vertices: Option<u32>,
    /// Principal components k.
    pub n_components: Option<u32>,
    /// Its description.
    pub url: String,
}

impl<'a> SubjectSummary<'a> {
    /// The summary of a subject record.
    pub fn new(record: &'a SubjectRecord) -> SubjectSummary<'a> {
        let view = SubjectView::new(record);
        SubjectSummary {
            id: &record.id,
            name: &record.name,
            created_unix_ms: record.created_unix_ms,
            n_vertices: view.n_vertices,
            n_components: view.n_components,
            url: view.links.this,
        }
    }
}

/// `GET /api/subjects/{id}/targets/{target}`.
#[derive(Debug, Serialize)]
pub struct TargetView<'a> {
    /// Target id.
    pub id: &'a str,
    /// Display name.
    pub name: &'a str,
    /// The subject it is bound to.
    pub subject_id: &'a str,
    /// Creation time, ms since the Unix epoch.
    pub created_unix_ms: u64,
    /// Vertices of its mesh.
    pub n_vertices: u32,
    /// The transfer's report.
    pub report: &'a TransferReport,
    /// Its textures.
    pub textures: &'a [TextureInfo],
    /// Every artifact, fetched through the target's files route.
    pub artifacts: Vec<ArtifactView<'a>>,
    /// Links.
    pub links: Links,
}

impl<'a> TargetView<'a> {
    /// The view of a target record.
    pub fn new(record: &'a TargetRecord) -> TargetView<'a> {
        let base = format!("/api/subjects/{}/targets/{}", record.meta.subject_id, record.id);
        TargetView {
            id: &record.id,
            name: &record.name,
            subject_id: &record.meta.subject_id,
            created_unix_ms: record.created_unix_ms,
            n_vertices: record.meta.n_vertices,
            report: &record.meta.report,
            textures: &record.meta.textures,
            artifacts: record
                .artifacts
                .iter()
                .map(|a| ArtifactView::new(a, format!("{base}/files/{}", a.name)))
                .collect(),
            links: Links::of(base),
        }
    }
}
