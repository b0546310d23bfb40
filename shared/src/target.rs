//! A character mesh bound to a subject model (paper section 5): everything the client needs to animate a
//! target with the subject's reduced model, as one MessagePack document (`gazeskin-target`). Version 1 is the
//! full document the server keeps (f32 arrays, B and the extrapolation's neighbours: [`encode_target`]);
//! version 3 is the client form the browser downloads (`client.rs`: only what the client reads, 16-bit
//! quantized within a stated bound, positions in fixed point: [`encode_client_target`]). [`decode_target`] reads
//! all three (version 2, the client form stored before, has its positions as exact f32).
//!
//! Per target vertex i, in modeling-camera coordinates of the subject's camera P (the target is aligned into
//! the subject's head frame first):
//! - covered vertices (on the subject's skin after non-rigid registration): `u~_i = (B u)_i`, with B the
//!   barycentric matrix of the nearest subject triangle (three weights per row);
//! - extrapolated vertices (inner lid margins, canthi, lashes: near the eyes but not covered): the motion of
//!   the 10 nearest covered vertices in the rest frame, inverse-distance weighted, faded by a blend weight to
//!   zero toward the still part of the head, plus a radial offset `o` from the globe;
//! - still vertices: never move.
//!
//! Because B and the extrapolation are linear, the server folds them into a reduced model of the target's
//! own: `u~ = u~0 + U~ e` with the subject's `e = W g` (`U~ = B U` for covered rows, the weighted sums for
//! extrapolated ones, zero for still ones). The client lifts `u~` with the target's own skull depth map, so
//! the skin slides on the target's surface.

use serde::{Deserialize, Serialize};

use crate::camera::ModelingCamera;
use crate::error::{FormatError, FormatErrorKind};
use crate::format::{
    DocumentKind, decode_document, decode_document_version, document_version, encode_document, encode_document_version,
};
use crate::gaze::{GAZE_LAYOUT_VERSION, GAZE_LEN};
use crate::matrix::f32_bytes;
use crate::model::{EyeGeometry, ReducedModel};

mod client;

/// Format version of the client form ([`encode_client_target`]).
pub const CLIENT_FORM_VERSION: u32 = 3;

/// The client form's version before its positions were fixed point (exact f32): still read.
pub const CLIENT_FORM_F32_POSITIONS_VERSION: u32 = 2;

/// Target documents: version 1 the full document, version 3 ([`CLIENT_FORM_VERSION`]) the client form, version
/// 2 the client form stored before.
pub const TARGET_DOCUMENT: DocumentKind = DocumentKind {
    magic: "gazeskin-target",
    version: 1,
    also_reads: &[CLIENT_FORM_F32_POSITIONS_VERSION, CLIENT_FORM_VERSION],
    noun: "target",
    producer: "a target document from GET /api/subjects/{id}/targets/{target}/model",
};

/// How a target vertex moves.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[repr(u8)]
pub enum VertexRole {
    /// Never moves.
    Still = 0,
    /// Bound to the subject's skin by B.
    Covered = 1,
    /// Follows nearby covered vertices (inverse-distance weights) with a radial globe offset.
    Extrapolated = 2,
    /// Part of the left eyeball: rotates with the left globe's Fick angles about its centre.
    LeftGlobe = 3,
    /// Part of the right eyeball.
    RightGlobe = 4,
    /// Eyelashes: ride on a lid-margin vertex (its anchor in [`TargetModel::lashes`]): move with that vertex's
    /// pose and turn about the globe's centre as it does (`crate::pose`).
    Lash = 5,
}

/// Which covered lid-margin vertex each lash vertex rides on.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LashBinding {
    /// The lash vertices (role [`VertexRole::Lash`]), ascending.
    pub vertices: Vec<u32>,
    /// Per lash vertex, its anchor: a covered vertex.
    pub anchors: Vec<u32>,
}

/// The target's lid margins, each ordered from the inner (medial) to the outer corner: covered vertices the
/// client grows eyelashes on (`crate::lashes`). Empty lists where the transfer knew no margins.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LidMarginLists {
    /// Vertex lists in [`crate::Lid::ALL`] order: left upper, left lower, right upper, right lower.
    pub lids: [Vec<u32>; 4],
}

/// The target's rest mesh in the subject's head frame (mm).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TargetRestMesh {
    /// Vertices.
    pub n_vertices: u32,
    /// Positions, `3 n`, head frame, mm.
    #[serde(with = "f32_bytes")]
    pub positions_mm: Vec<f32>,
    /// Unit normals, `3 n`.
    #[serde(with = "f32_bytes")]
    pub normals: Vec<f32>,
    /// Texture coordinates, `2 n`, or empty when the mesh has none.
    #[serde(with = "f32_bytes")]
    pub uvs: Vec<f32>,
    /// Triangles, three indices each: the surface drawn as skin (and the globes).
    pub triangles: Vec<u32>,
    /// Triangles of lid shells, three indices each: the thin layers an artist lays along the lids over the eye
    /// (tear film, occlusion and blend meshes; ICT-FaceKit's LacrimalFluid, EyeBlend and EyeOcclusion). Their
    /// vertices move with the lids like the rest, but drawn as opaque skin they would cover the eye, so they
    /// are kept apart for a renderer with a transparent material for them; gazeskin's renderer leaves them out.
    #[serde(default)]
    pub shell_triangles: Vec<u32>,
    /// The similarity from the uploaded file's coordinates to the head frame (column-major 4x4).
    pub file_to_head: [f32; 16],
}

/// B as compressed rows: row i's entries are `cols[row_start[i]..row_start[i + 1]]` with their weights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SparseRows {
    /// Row starts, `n_rows + 1`.
    pub row_start: Vec<u32>,
    /// Column (subject vertex) of each entry.
    pub cols: Vec<u32>,
    /// Weight of each entry.
    #[serde(with = "f32_bytes")]
    pub weights: Vec<f32>,
}

/// Movement extrapolation data of the extrapolated vertices.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Extrapolation {
    /// Neighbours per extrapolated vertex (the paper uses 10).
    pub n_neighbors: u32,
    /// The extrapolated vertices, in increasing order.
    pub vertices: Vec<u32>,
    /// Their neighbours (covered target vertices), `n_neighbors` each.
    pub neighbors: Vec<u32>,
    /// Normalized inverse-distance weights, `n_neighbors` each.
    #[serde(with = "f32_bytes")]
    pub weights: Vec<f32>,
    /// Blend weight in [0, 1] per extrapolated vertex: 1 next to covered skin, 0 where the head is still.
    #[serde(with = "f32_bytes")]
    pub blend: Vec<f32>,
    /// Radial distance o (mm) from the globe surface at rest, per extrapolated vertex.
    #[serde(with = "f32_bytes")]
    pub globe_offset_mm: Vec<f32>,
    /// Which globe (0 left, 1 right) the offset refers to.
    pub globe: Vec<u8>,
}

impl Extrapolation {
    /// No extrapolated vertex, `n_neighbors` per vertex once some are added.
    pub fn empty(n_neighbors: u32) -> Extrapolation {
        Extrapolation {
            n_neighbors,
            vertices: Vec::new(),
            neighbors: Vec::new(),
            weights: Vec::new(),
            blend: Vec::new(),
            globe_offset_mm: Vec::new(),
            globe: Vec::new(),
        }
    }
}

/// Registration quality, measured at build time.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TransferReport {
    /// Vertices of the target that took part in the registration (the eye region).
    pub n_registered: u32,
    /// Covered vertices (bound by B).
    pub n_covered: u32,
    /// Extrapolated vertices.
    pub n_extrapolated: u32,
    /// Mean distance (mm) of covered vertices from the subject's surface after registration.
    pub registration_mean_mm: f32,
    /// Largest such distance (mm).
    pub registration_max_mm: f32,
    /// Distance (mm) of each eye corner (left outer, left inner, right inner, right outer) from the subject's
    /// after registration; empty when the corners are unknown.
    pub eye_corner_error_mm: Vec<f32>,
    /// The eye corners' vertices in the uploaded mesh (0-based, in the same order): the landmarks' (a point
    /// landmark gives its nearest vertex), or the ones the alignment found; empty when the corners are unknown.
    /// Send them back as `eye_corners` landmarks, corrected where needed.
    #[serde(default)]
    pub eye_corner_vertices: Vec<u32>,
    /// The lid-margin vertices registered onto the subject's lid margins (0-based, ascending): those of the
    /// `lid_margins` landmarks, else those read off the fissures in front of the mesh's eyeballs; empty when
    /// the margins are unknown.
    #[serde(default)]
    pub lid_margin_vertices: Vec<u32>,
    /// How the target was aligned ("landmarks", "eye holes", "eyeballs").
    pub alignment: String,
    /// Where the globes came from ("mesh eyeballs" or "subject").
    pub globes: String,
    /// Seconds the whole transfer took.
    pub seconds: f32,
    /// Triangles facing the camera that turned over at some extreme of the model (full closure, gaze at
    /// 25 degrees in eight directions, an action unit at full strength) before the fold repair.
    #[serde(default)]
    pub n_folding_before: u32,
    /// Vertices whose motion the fold repair smoothed or contracted.
    #[serde(default)]
    pub n_untangled: u32,
    /// Triangles that still turn over at some extreme after it. The repair keeps the blink, so a few can remain
    /// where looking up tucks a lid into its crease (ICT-FaceKit's head: 8). Lids that cross at full closure
    /// (the character's opening is smaller than the subject's) want `lid_margins` landmarks.
    #[serde(default)]
    pub n_folding: u32,
    /// Of `n_folding`, the triangles that turn over only with the lids shut, where the closed lids meet (the
    /// canthi): the fold repair leaves them rather than open a shut eye. The rest fold with the eyes open.
    #[serde(default)]
    pub n_folding_shut: u32,
    /// Vertices of the mesh's eyelash pieces, bound to ride on the lid margins.
    #[serde(default)]
    pub n_lash_vertices: u32,
    /// Per globe (left first), the share of its area seen from the front at rest that stays visible with the
    /// lids closed (closing factor 0, fixating 600 mm ahead), posed as the client poses it: about 0 for a
    /// transfer whose lids close, near 1 for one whose lids do not move. Empty when no globe shows at rest.
    #[serde(default)]
    pub closure_visible_globe_fraction: Vec<f32>,
    /// The largest gap (mm) between the bound upper and lower lid-margin vertices in that pose (negative: they
    /// overlap); `None` without bound margins.
    #[serde(default)]
    pub closure_lid_gap_mm: Option<f32>,
}

/// A target bound to a subject.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TargetModel {
    /// Target name.
    pub name: String,
    /// The subject whose model drives it.
    pub subject_id: String,
    /// Layout of g ([`GAZE_LAYOUT_VERSION`]).
    pub gaze_layout_version: u32,
    /// The subject's modeling camera P.
    pub camera: ModelingCamera,
    /// The rest mesh.
    pub mesh: TargetRestMesh,
    /// Role of each vertex ([`VertexRole`] as u8).
    pub roles: Vec<u8>,
    /// Rest positions in modeling-camera coordinates, `2 n`.
    #[serde(with = "f32_bytes")]
    pub rest_u: Vec<f32>,
    /// Per vertex, what to add to the depth sampled from the target's skull depth map: zero for skin the map
    /// reproduces, the depth below the visible surface for hidden skin (lid folds), so every moving vertex
    /// is where it was at rest and slides parallel to the map. Lifting: `unproject(u~, map(u~) + offset)`.
    #[serde(with = "f32_bytes")]
    pub depth_offset_mm: Vec<f32>,
    /// The target's reduced model: `u~ = u0 + U e` with `e = W g` (W is the subject's).
    pub reduced: ReducedModel,
    /// B: per target vertex, the subject vertices and barycentric weights (empty rows for non-covered).
    pub binding: SparseRows,
    /// Movement extrapolation.
    pub extrapolation: Extrapolation,
    /// The lash vertices and the lid-margin vertices they ride on (empty for a mesh without lashes).
    #[serde(default)]
    pub lashes: LashBinding,
    /// The lid margins (empty in documents written before they were stored, and where none were known).
    #[serde(default)]
    pub lid_margins: LidMarginLists,
    /// The target's globes (from its own eyeballs when it has them).
    pub eyes: [EyeGeometry; 2],
    /// Quality of the registration.
    pub report: TransferReport,
}

fn bad(kind: FormatErrorKind, what: String) -> FormatError {
    FormatError::new(kind, format!("target field {what}"))
}

impl TargetModel {
    /// Number of vertices.
    pub fn n_vertices(&self) -> usize {
        self.mesh.n_vertices as usize
    }

    /// Checks shapes, indices and numbers.
    pub fn validate(&self, n_subject_vertices: Option<usize>) -> Result<(), FormatError> {
        use FormatErrorKind::{NonFinite, OutOfRange, Shape};
        let n = self.n_vertices();
        if self.gaze_layout_version != GAZE_LAYOUT_VERSION {
            return Err(bad(FormatErrorKind::UnsupportedVersion, "gaze_layout_version: unknown layout".into()));
        }
        let m = &self.mesh;
        let lens = [
            ("mesh.positions_mm", m.positions_mm.len(), 3 * n),
            ("mesh.normals", m.normals.len(), 3 * n),
            ("rest_u", self.rest_u.len(), 2 * n),
            ("depth_offset_mm", self.depth_offset_mm.len(), n),
            ("roles", self.roles.len(), n),
            ("reduced.u0", self.reduced.u0.len(), 2 * n),
            ("binding.row_start", self.binding.row_start.len(), n + 1),
        ];
        for (what, got, expect) in lens {
            if got != expect {
                return Err(bad(Shape, format!("{what}: {got} values, expected {expect}")));
            }
        }
        if !(m.uvs.is_empty() || m.uvs.len() == 2 * n) {
            return Err(bad(Shape, "mesh.uvs: one pair per vertex or none".into()));
        }
        for (what, v) in [
            ("mesh.positions_mm", &m.positions_mm),
            ("mesh.normals", &m.normals),
            ("mesh.uvs", &m.uvs),
            ("rest_u", &self.rest_u),
            ("depth_offset_mm", &self.depth_offset_mm),
            ("reduced.u0", &self.reduced.u0),
            ("reduced.u", &self.reduced.u.data),
            ("reduced.w", &self.reduced.w.data),
            ("binding.weights", &self.binding.weights),
        ] {
            if v.iter().any(|x| !x.is_finite()) {
                return Err(bad(NonFinite, format!("{what}: non-finite value")));
            }
        }
        for (what, t) in [("mesh.triangles", &m.triangles), ("mesh.shell_triangles", &m.shell_triangles)] {
            if !t.len().is_multiple_of(3) || t.iter().any(|&i| i as usize >= n) {
                return Err(bad(OutOfRange, format!("{what}: index out of range")));
            }
        }
        let k = self.reduced.w.n_rows();
        if k == 0
            || k > GAZE_LEN
            || self.reduced.w.n_cols() != GAZE_LEN
            || !self.reduced.w.has_consistent_shape()
            || !self.reduced.u.has_consistent_shape()
            || self.reduced.u.n_rows() != 2 * n
            || self.reduced.u.n_cols() != k
        {
            return Err(bad(Shape, "reduced: U must be 2n x k and W k x 16".into()));
        }
        let b = &self.binding;
        let mut prev = 0u32;
        for &s in &b.row_start {
            if s < prev || s as usize > b.cols.len() {
                return Err(bad(OutOfRange, "binding.row_start: not increasing within the entries".into()));
            }
            prev = s;
        }
        if b.cols.len() != b.weights.len() || b.row_start.first() != Some(&0) || prev as usize != b.cols.len() {
            return Err(bad(Shape, "binding: cols, weights and row starts disagree".into()));
        }
        if let Some(ns) = n_subject_vertices
            && b.cols.iter().any(|&c| c as usize >= ns)
        {
            return Err(bad(OutOfRange, "binding.cols: subject vertex out of range".into()));
        }
        let e = &self.extrapolation;
        let ne = e.vertices.len();
        let nn = e.n_neighbors as usize;
        if e.neighbors.len() != ne * nn
            || e.weights.len() != ne * nn
            || e.blend.len() != ne
            || e.globe_offset_mm.len() != ne
            || e.globe.len() != ne
        {
            return Err(bad(Shape, "extrapolation: arrays disagree in length".into()));
        }
        if e.vertices.iter().chain(&e.neighbors).any(|&v| v as usize >= n) || e.globe.iter().any(|&g| g > 1) {
            return Err(bad(OutOfRange, "extrapolation: vertex or globe index out of range".into()));
        }
        if self.roles.iter().any(|&r| r > VertexRole::Lash as u8) {
            return Err(bad(OutOfRange, "roles: unknown role".into()));
        }
        self.validate_lashes()?;
        self.validate_lid_margins()
    }

    /// Every lash vertex listed once with a covered anchor, and no other vertex with the lash role.
    fn validate_lashes(&self) -> Result<(), FormatError> {
        let l = &self.lashes;
        let n = self.n_vertices();
        if l.vertices.len() != l.anchors.len() {
            return Err(bad(FormatErrorKind::Shape, "lashes: vertices and anchors disagree in length".into()));
        }
        let role = |v: u32| self.roles.get(v as usize).copied();
        let lash = VertexRole::Lash as u8;
        let listed_ok = l.vertices.windows(2).all(|w| w[0] < w[1])
            && l.vertices.iter().all(|&v| role(v) == Some(lash))
            && l.anchors.iter().all(|&a| (a as usize) < n && role(a) == Some(VertexRole::Covered as u8));
        if !listed_ok {
            return Err(bad(
                FormatErrorKind::OutOfRange,
                "lashes: a vertex is not a lash, repeats, or rides on a vertex that is not covered".into(),
            ));
        }
        if self.roles.iter().filter(|&&r| r == lash).count() != l.vertices.len() {
            return Err(bad(FormatErrorKind::Shape, "lashes: a lash vertex has no anchor".into()));
        }
        Ok(())
    }

    fn validate_lid_margins(&self) -> Result<(), FormatError> {
        let covered = VertexRole::Covered as u8;
        let ok = self.lid_margins.lids.iter().flatten().all(|&v| self.roles.get(v as usize) == Some(&covered));
        if !ok {
            return Err(bad(
                FormatErrorKind::OutOfRange,
                "lid_margins: a vertex is out of range or not covered".into(),
            ));
        }
        Ok(())
    }
}

/// Encodes a target document.
pub fn encode_target(target: &TargetModel) -> Result<Vec<u8>, FormatError> {
    encode_document(&TARGET_DOCUMENT, target)
}

/// Encodes the client form of a target (format version 3, `client.rs`): what the client reads, quantized; it
/// decodes to a target without B and without the extrapolation's neighbours, and poses within 0.01 mm of
/// `target`.
pub fn encode_client_target(target: &TargetModel) -> Result<Vec<u8>, FormatError> {
    target.validate(None)?;
    encode_document_version(&TARGET_DOCUMENT, CLIENT_FORM_VERSION, &client::ClientTarget::from_target(target)?)
}

/// Decodes and validates a target document of any version it reads; from the client form (versions 2 and 3) B
/// is empty and the extrapolation has no neighbours.
pub fn decode_target(bytes: &[u8]) -> Result<TargetModel, FormatError> {
    let version = document_version(&TARGET_DOCUMENT, bytes)?;
    let t: TargetModel = if version == CLIENT_FORM_VERSION || version == CLIENT_FORM_F32_POSITIONS_VERSION {
        decode_document_version::<client::ClientTarget>(&TARGET_DOCUMENT, version, bytes)?.try_into_target()?
    } else {
        decode_document(&TARGET_DOCUMENT, bytes)?
    };
    t.validate(None)?;
    Ok(t)
}

/// The largest distance (mm) between the posed vertices (positions from [`crate::pose::PoseMesh::vertex`]) of
/// `target` and of its client form decoded, over `gazes`: the quantization's error where it counts.
pub fn client_form_error_mm(
    target: &TargetModel,
    maps: &crate::pose::PoseMaps,
    gazes: &[crate::gaze::Gaze],
) -> Result<f32, FormatError> {
    use crate::pose::PoseMesh;
    let (exact, client) =
        (PoseMesh::new(target, maps)?, PoseMesh::new(&decode_target(&encode_client_target(target)?)?, maps)?);
    let mut worst = 0.0f32;
    for g in gazes {
        let (fa, fb) = (exact.frame(g), client.frame(g));
        for i in 0..exact.n_vertices() {
            worst = worst.max(exact.vertex(maps, &fa, i).0.distance(client.vertex(maps, &fb, i).0));
        }
    }
    Ok(worst)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic;

    fn check_rejected(bytes: &[u8], kind: FormatErrorKind, needle: &str) {
        let e = decode_target(bytes).expect_err(needle);
        assert_eq!(e.kind(), kind, "{e}");
        assert!(e.message().contains(needle), "message {:?} lacks {needle:?}", e.message());
    }

    #[test]
    fn the_client_form_poses_within_a_hundredth_of_a_millimetre() {
        let (target, maps) = synthetic::target(41, 6);
        let gazes = synthetic::gaze_sweep(&synthetic::target_rest_gaze(&target));
        // 0.01 mm: the bound the client form's documentation states.
        let err = client_form_error_mm(&target, &maps, &gazes).unwrap();
        assert!(err < 0.01, "{err} mm");
        let client = decode_target(&encode_client_target(&target).unwrap()).unwrap();
        assert!(client.binding.cols.is_empty() && client.extrapolation.neighbors.is_empty());
        assert!(client.mesh.triangles == target.mesh.triangles, "the triangles travel exactly");
        // Positions within half a 2^-10 mm step (and f32 rounding of the offset), the lid margins' exactly.
        for (a, b) in client.mesh.positions_mm.iter().zip(&target.mesh.positions_mm) {
            assert!((a - b).abs() <= 0.5 / 1024.0 + 1e-5, "{a} vs {b}");
        }
        for &v in target.lid_margins.lids.iter().flatten() {
            let v = 3 * v as usize;
            assert_eq!(client.mesh.positions_mm[v..v + 3], target.mesh.positions_mm[v..v + 3]);
        }
    }

    #[test]
    fn a_client_form_of_version_2_with_f32_positions_still_decodes() {
        let (target, _) = synthetic::target(9, 3);
        let old = client::tests::with_f32_positions(client::ClientTarget::from_target(&target).unwrap(), &target);
        let bytes = encode_document_version(&TARGET_DOCUMENT, CLIENT_FORM_F32_POSITIONS_VERSION, &old).unwrap();
        let decoded = decode_target(&bytes).unwrap();
        assert_eq!(decoded.mesh.positions_mm, target.mesh.positions_mm, "version 2 carries them exactly");
        let new = decode_target(&encode_client_target(&target).unwrap()).unwrap();
        assert_eq!(decoded.reduced.u.n_rows(), new.reduced.u.n_rows());
    }

    #[test]
    fn the_client_form_is_smaller_and_the_full_document_still_decodes() {
        let (target, _) = synthetic::target(41, 6);
        let full = encode_target(&target).unwrap();
        assert_eq!(decode_target(&full).unwrap(), target);
        let client = encode_client_target(&target).unwrap();
        assert!(client.len() < full.len() * 2 / 3, "{} vs {}", client.len(), full.len());
    }

    #[test]
    fn an_unknown_version_says_which_it_reads_and_how_to_rebuild() {
        let (target, _) = synthetic::target(5, 2);
        let future = encode_document_version(&TARGET_DOCUMENT, 4, &target).unwrap();
        check_rejected(&future, FormatErrorKind::UnsupportedVersion, "reads version 1 and 2 and 3; rebuild it");
        // A full body labelled as the client form is malformed, not accepted.
        let mislabelled = encode_document_version(&TARGET_DOCUMENT, CLIENT_FORM_VERSION, &target).unwrap();
        check_rejected(&mislabelled, FormatErrorKind::Malformed, "corrupt");
    }

    #[test]
    fn a_client_form_with_wrong_columns_is_refused_with_the_field_named() {
        let (target, _) = synthetic::target(9, 3);
        let good = client::ClientTarget::from_target(&target).unwrap();
        let encode =
            |t: &client::ClientTarget| encode_document_version(&TARGET_DOCUMENT, CLIENT_FORM_VERSION, t).unwrap();
        decode_target(&encode(&good)).unwrap();
        for (needle, kind, bad) in client::tests::corruptions(&good) {
            check_rejected(&encode(&bad), kind, needle);
        }
    }
}
