//! Target-mesh import (paper section 5, "Target Transfer"): uploaded OBJ and binary glTF files read as untrusted
//! input, validated, converted to millimetres and split into parts, plus detection of the eyeballs.
//!
//! # Vertex numbering
//!
//! **Invariant:** nothing here reorders vertices. For OBJ, vertex `i` of a [`TargetMesh`] is the file's `i`-th
//! `v` line (0-based `v` order), including vertices that no face uses; landmark indices (the MANIFEST eye
//! corners of MediaPipe and ICT, the ICT eyeball ranges) refer to this order. For glTF, the vertices are the
//! vertices of each drawn primitive, concatenated in the order of the scene traversal (depth first, children in
//! file order).
//!
//! tobj 4.0.5 does not keep that order by itself: with and without `single_index` it numbers the vertices of
//! each model in the order in which the faces first use them (MediaPipe's vertex 0 comes out as file vertex 173,
//! ICT's as 873), and with `single_index: true` it also duplicates every position whose corners carry different
//! texture coordinates (ICT: 26,719 positions become 28,911 vertices). So the importer parses with
//! `single_index: false`, reads the file's own position indices in a pre-scan of its own, and checks corner for
//! corner that tobj's faces and positions map onto them; a disagreement is an error, never a silent renumbering.
//!
//! # Texture coordinates and normals
//!
//! A vertex takes the texture coordinate and the normal of the first face corner that uses it. Along UV seams,
//! where the corners of one position carry different texture coordinates, the other corners' coordinates are
//! lost, so UVs there are approximate; that is acceptable for the eye region, which is what the transfer uses
//! them for. UVs follow the OBJ convention (origin bottom left, v up); glTF's `TEXCOORD_0` is converted with
//! `v = 1 - v`. Normals come from the file when they are finite and non-zero, else they are the area-weighted
//! average of the adjacent face normals; a vertex no face uses gets +Z.
//!
//! # Untrusted input
//!
//! Sizes and counts are checked before anything is parsed ([`ImportLimits`]); the OBJ material loader refuses
//! every `mtllib` without opening a file (and one naming a path outside the mesh's folder is an error); only self-contained `.glb` files are read (no external or data URIs,
//! never `gltf::import`); every accessor is bounds- and type-checked before gltf's reader touches it (the reader
//! asserts or hits `unreachable!` on malformed ones); indices, coordinates and triangles are validated after
//! parsing. Every failure is a [`MeshError`] whose message says what was wrong and how to fix it.

use std::ops::RangeInclusive;

use glam::{Vec2, Vec3};
use serde::{Deserialize, Serialize};

mod eyeballs;
mod glb;
mod obj;

pub use eyeballs::{EyeballFit, detect_eyeballs, eyeball_attachments, lid_shells};
use glb::read_glb;
use obj::read_obj;

use crate::geometry::connected_components;

/// Caps on what an upload may contain, checked before the file is parsed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ImportLimits {
    /// Largest accepted file, in bytes (default 128 MiB).
    pub max_bytes: usize,
    /// Most vertices: OBJ `v` lines, or glTF `POSITION` elements over all drawn primitives (default 500,000).
    pub max_vertices: usize,
    /// Most faces: OBJ faces and triangles once triangulated, or glTF triangles (default 1,000,000).
    pub max_faces: usize,
}

impl Default for ImportLimits {
    fn default() -> Self {
        Self { max_bytes: 128 << 20, max_vertices: 500_000, max_faces: 1_000_000 }
    }
}

/// File formats the importer reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum MeshFormat {
    /// Wavefront OBJ text.
    Obj,
    /// Binary glTF 2.0 (`.glb`) with its buffers embedded in the binary chunk.
    Glb,
}

/// Length unit of the file's coordinates, inferred from the size of the head.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Units {
    /// Millimetres: the largest extent of the mesh is 100 to 600.
    Millimetres,
    /// Centimetres: the largest extent is 10 to 60 (MediaPipe's canonical face, ICT's head).
    Centimetres,
    /// Metres: the largest extent is 0.1 to 0.6 (glTF's native unit).
    Metres,
}

/// Largest extent of a human head (face only up to head with neck), in millimetres.
const HEAD_EXTENT_MM: RangeInclusive<f32> = 100.0..=600.0;

impl Units {
    /// Factor that converts a coordinate in these units to millimetres.
    pub fn to_mm(self) -> f32 {
        match self {
            Units::Millimetres => 1.0,
            Units::Centimetres => 10.0,
            Units::Metres => 1000.0,
        }
    }

    /// The units in which a head whose largest bounding-box extent is `extent` (in file units) is
    /// 100 to 600 mm large; `None` when no unit gives a head-sized mesh.
    pub fn try_from_extent(extent: f32) -> Option<Units> {
        [Units::Millimetres, Units::Centimetres, Units::Metres]
            .into_iter()
            .find(|units| HEAD_EXTENT_MM.contains(&(extent * units.to_mm())))
    }
}

/// A contiguous range of a [`TargetMesh`]'s vertices and triangles: an OBJ object or group (a tobj model), a glTF
/// primitive, or a connected component of a single-part file.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Part {
    /// OBJ object or group name, `"mesh-name/primitive-index"` for glTF, `"component-<i>"` for components.
    pub name: String,
    /// First vertex of the range.
    pub first_vertex: u32,
    /// Number of vertices in the range. For OBJ files with several objects or groups this is the span of the
    /// vertices the part's triangles use; objects that share or interleave vertices have overlapping spans.
    pub n_vertices: u32,
    /// First triangle of the range.
    pub first_triangle: u32,
    /// Number of triangles in the range.
    pub n_triangles: u32,
}

/// A validated target character mesh in millimetres, ready for registration and transfer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TargetMesh {
    /// Vertex positions in millimetres, in the file's vertex order (see the module docs).
    pub positions_mm: Vec<Vec3>,
    /// Unit normal per vertex: the file's where finite and non-zero, else area-weighted face normals.
    pub normals: Vec<Vec3>,
    /// One texture coordinate per vertex when the file has texture coordinates (OBJ convention, v up).
    pub uvs: Option<Vec<Vec2>>,
    /// Triangles with the file's winding; quads and n-gons are fan-triangulated from their first corner.
    pub triangles: Vec<[u32; 3]>,
    /// Contiguous parts in file order; at least one.
    pub parts: Vec<Part>,
    /// Units of the file's coordinates.
    pub source_units: Units,
}

impl TargetMesh {
    /// Number of vertices.
    pub fn n_vertices(&self) -> usize {
        self.positions_mm.len()
    }

    /// The triangles of part `part_idx` (empty for an unknown part).
    pub fn part_triangles(&self, part_idx: usize) -> &[[u32; 3]] {
        self.parts
            .get(part_idx)
            .and_then(|part| {
                let first = part.first_triangle as usize;
                self.triangles.get(first..first + part.n_triangles as usize)
            })
            .unwrap_or(&[])
    }

    /// The vertices used by the triangles of part `part_idx`, ascending.
    pub fn part_vertices(&self, part_idx: usize) -> Vec<u32> {
        let mut vertices: Vec<u32> = self.part_triangles(part_idx).iter().flatten().copied().collect();
        vertices.sort_unstable();
        vertices.dedup();
        vertices
    }
}

/// What the importer did besides producing the mesh.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ImportReport {
    /// Format that was parsed.
    pub format: MeshFormat,
    /// Degenerate triangles (zero area or a repeated vertex) that were dropped; at most 0.1 % of them.
    pub n_degenerate_dropped: usize,
    /// Vertices that no triangle uses (kept, so that the numbering stays the file's).
    pub n_unused_vertices: usize,
    /// glTF primitives skipped because they are not triangle lists (points, lines, strips, fans).
    pub n_skipped_primitives: usize,
    /// Vertices whose normal came from the file rather than from the faces.
    pub n_file_normals: usize,
}

/// What kind of problem an upload has.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum MeshErrorKind {
    /// The file is empty, or has no vertices or no faces.
    Empty,
    /// The file is not an OBJ or glTF mesh (binary data, bad syntax, invalid glTF).
    NotAMesh,
    /// The file is larger than [`ImportLimits`] allow.
    TooLarge,
    /// A face or accessor refers to data that is not there.
    BadIndex,
    /// A coordinate is NaN or infinite.
    NonFinite,
    /// Coordinates are absurdly large, or the mesh is not head-sized in mm, cm or m.
    OutOfRange,
    /// Too many triangles have zero area or a repeated vertex.
    Degenerate,
    /// A valid file that uses something the importer does not read (external buffers, compression).
    Unsupported,
}

/// An upload the importer rejects: a lower-case message that carries context, and a hint how to fix it (shown
/// after it: "message; hint: hint").
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MeshError {
    /// What kind of problem it is.
    pub kind: MeshErrorKind,
    /// What was wrong.
    pub message: String,
    /// How to fix it.
    pub hint: String,
}

impl MeshError {
    /// `text` is "what was wrong; hint: how to fix it".
    fn new(kind: MeshErrorKind, text: impl Into<String>) -> Self {
        let text = text.into();
        match text.split_once("; hint: ") {
            Some((message, hint)) => Self { kind, message: message.to_string(), hint: hint.to_string() },
            None => Self { kind, message: text, hint: String::new() },
        }
    }
}

impl std::fmt::Display for MeshError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.hint.is_empty() {
            write!(f, "{}", self.message)
        } else {
            write!(f, "{}; hint: {}", self.message, self.hint)
        }
    }
}

impl std::error::Error for MeshError {}

fn fail<T>(kind: MeshErrorKind, message: impl Into<String>) -> Result<T, MeshError> {
    Err(MeshError::new(kind, message))
}

/// Largest accepted coordinate magnitude in file units, before the unit check (1 km in mm).
const MAX_ABS_COORDINATE: f32 = 1e6;

/// Degenerate triangles allowed to be dropped, per thousand triangles (0.1 %).
const MAX_DEGENERATE_PER_MILLE: usize = 1;

/// A triangle whose height is below this fraction of its longest edge counts as zero-area (f32 coordinates
/// carry about 6e-8 relative rounding, so genuinely collinear corners land well below it).
const DEGENERATE_RELATIVE_HEIGHT: f64 = 1e-6;

/// Guesses the format: `glTF` magic is binary glTF; valid UTF-8 text whose first lines are OBJ statements
/// (`v`, `vt`, `vn`, `f`, `o`, `g`, `#`, `usemtl`, `mtllib`, `s`, ...) is OBJ; anything else is `None`.
pub fn detect_format(bytes: &[u8]) -> Option<MeshFormat> {
    if bytes.starts_with(b"glTF") {
        return Some(MeshFormat::Glb);
    }
    // Look at the first 8 KiB: a cut in the middle of a UTF-8 sequence at the end is fine. NUL padding at the
    // end of a file is not binary data.
    let bytes = obj::without_end_padding(bytes);
    let head = &bytes[..bytes.len().min(8 << 10)];
    let text = match std::str::from_utf8(head) {
        Ok(text) => text,
        Err(e) if e.error_len().is_none() => std::str::from_utf8(&head[..e.valid_up_to()]).ok()?,
        Err(_) => return None,
    };
    if text.bytes().any(is_binary_byte) {
        return None;
    }
    let (mut n_lines, mut n_obj, mut n_geometry) = (0usize, 0usize, 0usize);
    for line in text.lines().filter(|line| !line.trim().is_empty()).take(64) {
        n_lines += 1;
        let first = line.split_whitespace().next().unwrap_or("");
        if first.starts_with('#') {
            n_obj += 1;
        } else if matches!(first, "v" | "vt" | "vn" | "vp" | "f" | "l" | "p") {
            n_obj += 1;
            n_geometry += 1;
        } else if matches!(first, "o" | "g" | "s" | "usemtl" | "mtllib" | "cstype" | "deg" | "curv" | "surf") {
            n_obj += 1;
        }
    }
    // Comments alone are not a mesh; a few unknown statements among OBJ ones are tolerated.
    (n_geometry > 0 && 2 * n_obj > n_lines).then_some(MeshFormat::Obj)
}

/// Control bytes that do not occur in text files (everything below 0x20 except tab, LF, VT, FF and CR).
fn is_binary_byte(b: u8) -> bool {
    b < 0x20 && !matches!(b, b'\t' | b'\n' | 0x0b | 0x0c | b'\r')
}

/// Imports an uploaded mesh (see [`import_mesh_with_report`]).
pub fn import_mesh(
    bytes: &[u8],
    format_hint: Option<MeshFormat>,
    limits: &ImportLimits,
) -> Result<TargetMesh, MeshError> {
    import_mesh_with_report(bytes, format_hint, limits).map(|(mesh, _)| mesh)
}

/// Imports an uploaded OBJ or GLB (`format_hint`, else [`detect_format`]), validates it, converts it to
/// millimetres and splits it into parts; also says what was dropped or skipped.
pub fn import_mesh_with_report(
    bytes: &[u8],
    format_hint: Option<MeshFormat>,
    limits: &ImportLimits,
) -> Result<(TargetMesh, ImportReport), MeshError> {
    if bytes.len() > limits.max_bytes {
        return fail(
            MeshErrorKind::TooLarge,
            format!(
                "the file is {} bytes, more than the limit of {} bytes; hint: decimate the mesh or strip \
                 textures and animations before uploading",
                bytes.len(),
                limits.max_bytes
            ),
        );
    }
    if bytes.iter().all(u8::is_ascii_whitespace) {
        return fail(MeshErrorKind::Empty, "the file is empty; hint: upload a head mesh as .obj or .glb");
    }
    let Some(format) = format_hint.or_else(|| detect_format(bytes)) else {
        return fail(
            MeshErrorKind::NotAMesh,
            "the file is neither OBJ text nor binary glTF; hint: upload a head mesh as .obj or .glb",
        );
    };
    let raw = match format {
        MeshFormat::Obj => read_obj(bytes, limits)?,
        MeshFormat::Glb => read_glb(bytes, limits)?,
    };
    finish(raw, format)
}

// ---------------------------------------------------------------------------------------------------------------
// Common tail: validation, units, degenerate triangles, parts, normals.
// ---------------------------------------------------------------------------------------------------------------

/// What a format reader produces, in file units.
struct RawMesh {
    positions: Vec<Vec3>,
    /// Per vertex, NaN where the file gives none; empty when the file has no normals at all.
    file_normals: Vec<Vec3>,
    uvs: Option<Vec<Vec2>>,
    triangles: Vec<[u32; 3]>,
    /// Index into `parts` per triangle; non-decreasing.
    triangle_part: Vec<u32>,
    parts: Vec<RawPart>,
    n_skipped_primitives: usize,
}

struct RawPart {
    name: String,
    /// Exact `(first, n)` vertex range when the format knows it (glTF primitives).
    vertex_range: Option<(u32, u32)>,
}

fn finish(raw: RawMesh, format: MeshFormat) -> Result<(TargetMesh, ImportReport), MeshError> {
    let RawMesh { positions, file_normals, uvs, triangles, triangle_part, parts, n_skipped_primitives } = raw;
    check_numbers(&positions, uvs.as_deref(), triangles.len())?;
    let source_units =
        units_of(&positions).map_err(|e| eyeballs_only(&positions, &triangles, &triangle_part, &parts).unwrap_or(e))?;
    let keep = non_degenerate(&positions, &triangles)?;
    let n_degenerate = keep.iter().filter(|&&k| !k).count();
    let (triangles, triangle_part): (Vec<[u32; 3]>, Vec<u32>) =
        triangles.into_iter().zip(triangle_part).zip(&keep).filter(|(_, k)| **k).map(|(pair, _)| pair).unzip();

    let scale = source_units.to_mm();
    let positions_mm: Vec<Vec3> = positions.iter().map(|&p| p * scale).collect();
    let parts = build_parts(positions_mm.len(), &triangles, &triangle_part, &parts);
    let (normals, n_file_normals) = vertex_normals(&positions_mm, &triangles, &file_normals);

    let mut used = vec![false; positions_mm.len()];
    for &v in triangles.iter().flatten() {
        used[v as usize] = true;
    }
    let report = ImportReport {
        format,
        n_degenerate_dropped: n_degenerate,
        n_unused_vertices: used.iter().filter(|&&u| !u).count(),
        n_skipped_primitives,
        n_file_normals,
    };
    Ok((TargetMesh { positions_mm, normals, uvs, triangles, parts, source_units }, report))
}

/// Every coordinate finite and within [`MAX_ABS_COORDINATE`], every texture coordinate finite, and at least
/// one vertex and one face.
fn check_numbers(positions: &[Vec3], uvs: Option<&[Vec2]>, n_triangles: usize) -> Result<(), MeshError> {
    for (vertex_idx, p) in positions.iter().enumerate() {
        if !p.is_finite() {
            return fail(
                MeshErrorKind::NonFinite,
                format!(
                    "vertex {vertex_idx} has a non-finite coordinate ({}, {}, {}); hint: repair or re-export \
                     the mesh, every coordinate must be a finite number",
                    p.x, p.y, p.z
                ),
            );
        }
        if p.abs().max_element() > MAX_ABS_COORDINATE {
            return fail(
                MeshErrorKind::OutOfRange,
                format!(
                    "vertex {vertex_idx} has a coordinate beyond +-{MAX_ABS_COORDINATE:e} ({}, {}, {}); hint: \
                     the mesh must be a human head in mm, cm or m, centred near the origin",
                    p.x, p.y, p.z
                ),
            );
        }
    }
    if let Some(uvs) = uvs
        && let Some(vertex_idx) = uvs.iter().position(|uv| !uv.is_finite())
    {
        return fail(
            MeshErrorKind::NonFinite,
            format!(
                "the texture coordinate of vertex {vertex_idx} is not finite; hint: repair the UV layout or \
                 export without texture coordinates"
            ),
        );
    }
    if positions.is_empty() {
        return fail(MeshErrorKind::Empty, "the file has no vertices; hint: upload a head mesh with its faces");
    }
    if n_triangles == 0 {
        return fail(
            MeshErrorKind::Empty,
            format!(
                "the file has {} vertices but no faces; hint: a point cloud cannot be used, export the mesh \
                 with its faces",
                positions.len()
            ),
        );
    }

    Ok(())
}

/// The file's units, from the mesh's largest extent (a human head).
fn units_of(positions: &[Vec3]) -> Result<Units, MeshError> {
    let (min, max) = positions.iter().fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), &p| (lo.min(p), hi.max(p)));
    let extent = (max - min).max_element();
    Units::try_from_extent(extent).ok_or_else(|| {
        MeshError::new(
            MeshErrorKind::OutOfRange,
            format!(
                "the mesh must be a human head in mm, cm or m (largest extent 100 to 600 mm, 10 to 60 cm or \
                 0.1 to 0.6 m), but its largest extent is {extent} file units; hint: scale the mesh to one of \
                 these units before uploading"
            ),
        )
    })
}

/// The error for a mesh too small for a head because it is a pair of eyeballs and nothing else (in mm, cm or
/// m), if it is one.
fn eyeballs_only(
    positions: &[Vec3],
    triangles: &[[u32; 3]],
    triangle_part: &[u32],
    raw: &[RawPart],
) -> Option<MeshError> {
    let parts = build_parts(positions.len(), triangles, triangle_part, raw);
    [Units::Millimetres, Units::Centimetres, Units::Metres].into_iter().find_map(|units| {
        let scale = units.to_mm();
        let positions_mm: Vec<Vec3> = positions.iter().map(|&p| p * scale).collect();
        let mesh = TargetMesh {
            normals: vec![Vec3::Z; positions_mm.len()],
            positions_mm,
            uvs: None,
            triangles: triangles.to_vec(),
            parts: parts.clone(),
            source_units: units,
        };
        let eyes = detect_eyeballs(&mesh)?;
        let in_eyes = |v: u32| {
            eyes.iter().any(|e| {
                (parts[e.part].first_vertex..parts[e.part].first_vertex + parts[e.part].n_vertices).contains(&v)
            })
        };
        triangles.iter().all(|t| t.iter().all(|&v| in_eyes(v))).then(|| {
            MeshError::new(
                MeshErrorKind::OutOfRange,
                "the mesh is eyeballs only: two eyeball parts and no skin in front of them, so there are no lids to \
                 animate; hint: upload the whole head (or at least the face around the eyes) with its eyeballs"
                    .to_string(),
            )
        })
    })
}

/// Per triangle, whether it is kept: degenerate triangles are dropped when they are few
/// ([`MAX_DEGENERATE_PER_MILLE`]), else the mesh is refused.
fn non_degenerate(positions: &[Vec3], triangles: &[[u32; 3]]) -> Result<Vec<bool>, MeshError> {
    let mut first_degenerate = None;
    let mut keep = vec![true; triangles.len()];
    for (triangle_idx, t) in triangles.iter().enumerate() {
        if is_degenerate(positions, *t) {
            keep[triangle_idx] = false;
            first_degenerate.get_or_insert(triangle_idx);
        }
    }
    let n_degenerate = keep.iter().filter(|&&k| !k).count();
    if n_degenerate * 1000 > MAX_DEGENERATE_PER_MILLE * triangles.len() {
        return fail(
            MeshErrorKind::Degenerate,
            format!(
                "{n_degenerate} of {} triangles are degenerate (zero area or a repeated vertex), the first is \
                 triangle {}; at most 0.1 % may be; hint: clean the mesh (merge by distance, delete degenerate \
                 faces) before uploading",
                triangles.len(),
                first_degenerate.unwrap_or(0)
            ),
        );
    }
    Ok(keep)
}

fn is_degenerate(positions: &[Vec3], t: [u32; 3]) -> bool {
    if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
        return true;
    }
    let [a, b, c] = t.map(|v| positions[v as usize].as_dvec3());
    let longest_squared = (b - a).length_squared().max((c - a).length_squared()).max((c - b).length_squared());
    // |cross| = longest edge * height.
    let twice_area = (b - a).cross(c - a).length();
    twice_area <= DEGENERATE_RELATIVE_HEIGHT * longest_squared
}

/// Parts from the readers' parts (triangle runs); a single part is split into its connected components when
/// they are already contiguous in both vertices and triangles (the file's numbering is never changed).
fn build_parts(n_vertices: usize, triangles: &[[u32; 3]], triangle_part: &[u32], raw_parts: &[RawPart]) -> Vec<Part> {
    let mut runs: Vec<(u32, usize, usize)> = Vec::new(); // (raw part, first triangle, n triangles)
    for (triangle_idx, &part) in triangle_part.iter().enumerate() {
        match runs.last_mut() {
            Some(run) if run.0 == part => run.2 += 1,
            _ => runs.push((part, triangle_idx, 1)),
        }
    }
    let span = |tris: &[[u32; 3]]| {
        let (lo, hi) = tris.iter().flatten().fold((u32::MAX, 0), |(lo, hi), &v| (lo.min(v), hi.max(v)));
        (lo, hi - lo + 1)
    };
    let make = |(part, first, n): (u32, usize, usize)| {
        let raw = &raw_parts[part as usize];
        let (first_vertex, n_vertices) = raw.vertex_range.unwrap_or_else(|| span(&triangles[first..first + n]));
        Part { name: raw.name.clone(), first_vertex, n_vertices, first_triangle: first as u32, n_triangles: n as u32 }
    };
    if runs.len() == 1
        && let Some(components) = contiguous_components(n_vertices, triangles)
    {
        return components;
    }
    runs.into_iter().map(make).collect()
}

/// The connected components with triangles as parts named `component-<i>` (in vertex order), when there are at
/// least two and each is a contiguous range of vertices and of triangles; `None` otherwise.
fn contiguous_components(n_vertices: usize, triangles: &[[u32; 3]]) -> Option<Vec<Part>> {
    let components = connected_components(n_vertices, triangles);
    let mut component_of = vec![u32::MAX; n_vertices];
    for (component_idx, vertices) in components.iter().enumerate() {
        for &v in vertices {
            component_of[v as usize] = component_idx as u32;
        }
    }
    // Triangle runs per component: each component must occupy exactly one run.
    let mut runs: Vec<(u32, usize, usize)> = Vec::new();
    for (triangle_idx, t) in triangles.iter().enumerate() {
        let component = component_of[t[0] as usize];
        match runs.last_mut() {
            Some(run) if run.0 == component => run.2 += 1,
            _ => runs.push((component, triangle_idx, 1)),
        }
    }
    if runs.len() < 2 {
        return None;
    }
    let mut seen = vec![false; components.len()];
    for run in &runs {
        if std::mem::replace(&mut seen[run.0 as usize], true) {
            return None;
        }
        let vertices = &components[run.0 as usize];
        let (first, last) = (vertices[0], vertices[vertices.len() - 1]);
        if (last - first + 1) as usize != vertices.len() {
            return None;
        }
    }
    runs.sort_by_key(|run| components[run.0 as usize][0]);
    Some(
        runs.iter()
            .enumerate()
            .map(|(i, &(component, first, n))| {
                let vertices = &components[component as usize];
                Part {
                    name: format!("component-{i}"),
                    first_vertex: vertices[0],
                    n_vertices: vertices.len() as u32,
                    first_triangle: first as u32,
                    n_triangles: n as u32,
                }
            })
            .collect(),
    )
}

/// Unit normal per vertex and how many came from the file.
fn vertex_normals(positions_mm: &[Vec3], triangles: &[[u32; 3]], file_normals: &[Vec3]) -> (Vec<Vec3>, usize) {
    let summed = crate::geometry::face_normal_sums(positions_mm, triangles, None, |n| n);
    let mut n_file = 0;
    let normals = summed
        .iter()
        .enumerate()
        .map(|(v, face_sum)| match file_normals.get(v).and_then(|n| n.try_normalize()) {
            Some(n) => {
                n_file += 1;
                n
            }
            None => face_sum.try_normalize().unwrap_or(Vec3::Z),
        })
        .collect();
    (normals, n_file)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::obj::*;
    use super::*;
    use glam::DVec3;

    // -----------------------------------------------------------------------------------------------------------
    // Helpers
    // -----------------------------------------------------------------------------------------------------------

    fn obj(text: &str) -> Result<TargetMesh, MeshError> {
        import_mesh(text.as_bytes(), Some(MeshFormat::Obj), &ImportLimits::default())
    }

    /// Asserts the error kind and that the message contains every one of `needles` and a hint.
    fn check_err(result: Result<TargetMesh, MeshError>, kind: MeshErrorKind, needles: &[&str]) {
        let e = result.expect_err("the import should fail");
        assert_eq!(e.kind, kind, "message: {e}");
        for needle in needles {
            assert!(e.to_string().contains(needle), "'{e}' lacks '{needle}'");
        }
        assert!(!e.hint.is_empty(), "'{e}' has no hint");
        assert!(!e.message.starts_with(|c: char| c.is_uppercase()), "lower case: {}", e.message);
        assert!(!e.message.ends_with('.'), "no trailing period: {}", e.message);
    }

    /// A right triangle 200 x 150 file units: head-sized in mm.
    const TRIANGLE_MM: &str = "v 0 0 0\nv 200 0 0\nv 0 150 0\nf 1 2 3\n";

    /// A real mesh of the repository's test data (`tests/data/meshes`).
    fn real_mesh(relative: &str) -> Vec<u8> {
        gazeskin_test_data::read(&format!("meshes/{relative}"))
    }

    /// The file's own digits of 0-based vertex `vertex_idx`, for comparisons free of MANIFEST rounding.
    fn file_vertex(bytes: &[u8], vertex_idx: usize) -> DVec3 {
        let text = std::str::from_utf8(bytes).unwrap();
        let line = text.lines().filter(|l| l.starts_with("v ")).nth(vertex_idx).unwrap();
        let c: Vec<f64> = line.split_whitespace().skip(1).take(3).map(|w| w.parse().unwrap()).collect();
        DVec3::new(c[0], c[1], c[2])
    }

    /// Checks vertex positions against the MANIFEST (cm, 3 decimals) and against the file's own digits.
    fn check_landmarks(mesh: &TargetMesh, bytes: &[u8], landmarks: &[(usize, [f64; 3])]) {
        for &(vertex_idx, cm) in landmarks {
            let got = mesh.positions_mm[vertex_idx].as_dvec3();
            // 0.0051 mm: the MANIFEST rounds to 0.001 cm = 0.01 mm (half a step is 0.005 mm), plus f32 rounding.
            let manifest_mm = DVec3::from_array(cm) * 10.0;
            assert!((got - manifest_mm).abs().max_element() < 0.0051, "vertex {vertex_idx}: {got} vs {manifest_mm}");
            // 1e-3 mm: f32 keeps about 7 digits, 1e-5 mm at these magnitudes; 1e-3 mm leaves room to spare.
            let file_mm = file_vertex(bytes, vertex_idx) * 10.0;
            assert!((got - file_mm).abs().max_element() < 1e-3, "vertex {vertex_idx}: {got} vs {file_mm}");
        }
    }

    fn check_unit_normals(mesh: &TargetMesh) {
        assert_eq!(mesh.normals.len(), mesh.n_vertices());
        for (v, n) in mesh.normals.iter().enumerate() {
            // 1e-4: normalize() in f32 is good to a few ulps.
            assert!((n.length() - 1.0).abs() < 1e-4, "normal {v} = {n}");
        }
    }

    /// Builds a GLB from a JSON document and a binary chunk (both padded to 4 bytes as the spec requires).
    fn glb(json: &str, bin: &[u8]) -> Vec<u8> {
        let mut json = json.as_bytes().to_vec();
        while !json.len().is_multiple_of(4) {
            json.push(b' ');
        }
        let mut bin = bin.to_vec();
        while !bin.len().is_multiple_of(4) {
            bin.push(0);
        }
        let total = 12 + 8 + json.len() + if bin.is_empty() { 0 } else { 8 + bin.len() };
        let mut out = Vec::with_capacity(total);
        out.extend(b"glTF");
        out.extend(2u32.to_le_bytes());
        out.extend((total as u32).to_le_bytes());
        out.extend((json.len() as u32).to_le_bytes());
        out.extend(b"JSON");
        out.extend(&json);
        if !bin.is_empty() {
            out.extend((bin.len() as u32).to_le_bytes());
            out.extend(b"BIN\0");
            out.extend(&bin);
        }
        out
    }

    /// One triangle in metres (0.2 x 0.15 m, head-sized) with u16 indices: 36 bytes of positions, 6 of indices.
    fn triangle_bin() -> Vec<u8> {
        let mut bin = Vec::new();
        for p in [[0.0f32, 0.0, 0.0], [0.2, 0.0, 0.0], [0.0, 0.15, 0.0]] {
            for c in p {
                bin.extend(c.to_le_bytes());
            }
        }
        for i in [0u16, 1, 2] {
            bin.extend(i.to_le_bytes());
        }
        bin
    }

    /// glTF JSON for [`triangle_bin`]; `buffer_extra` goes into the buffer object, `node` is the node object,
    /// `position_count` the POSITION accessor's count.
    fn triangle_json(buffer_extra: &str, node: &str, position_count: usize) -> String {
        format!(
            r#"{{"asset":{{"version":"2.0"}},
            "buffers":[{{"byteLength":42{buffer_extra}}}],
            "bufferViews":[{{"buffer":0,"byteOffset":0,"byteLength":36}},{{"buffer":0,"byteOffset":36,"byteLength":6}}],
            "accessors":[
              {{"bufferView":0,"componentType":5126,"count":{position_count},"type":"VEC3","min":[0,0,0],"max":[0.2,0.15,0]}},
              {{"bufferView":1,"componentType":5123,"count":3,"type":"SCALAR"}}],
            "meshes":[{{"name":"head","primitives":[{{"attributes":{{"POSITION":0}},"indices":1}}]}}],
            "nodes":[{node}],
            "scenes":[{{"nodes":[0]}}],"scene":0}}"#
        )
    }

    fn import_glb(bytes: &[u8]) -> Result<TargetMesh, MeshError> {
        import_mesh(bytes, None, &ImportLimits::default())
    }

    // -----------------------------------------------------------------------------------------------------------
    // Real meshes
    // -----------------------------------------------------------------------------------------------------------

    #[test]
    fn mediapipe_canonical_face_keeps_file_numbering_in_cm() {
        let bytes = real_mesh("mediapipe/canonical_face_model.obj");
        let (mesh, report) = import_mesh_with_report(&bytes, None, &ImportLimits::default()).unwrap();
        // MANIFEST: 468 vertices, 898 triangles, one UV per vertex, units about cm.
        assert_eq!(mesh.n_vertices(), 468);
        assert_eq!(mesh.triangles.len(), 898);
        assert_eq!(report.n_degenerate_dropped, 0);
        assert_eq!(mesh.uvs.as_ref().map(Vec::len), Some(468));
        assert_eq!(mesh.source_units, Units::Centimetres);
        assert!(!mesh.parts.is_empty());
        check_landmarks(
            &mesh,
            &bytes,
            &[
                (33, [-4.446, 2.664, 3.173]),
                (133, [-1.856, 2.585, 3.758]),
                (362, [1.856, 2.585, 3.758]),
                (263, [4.446, 2.664, 3.173]),
            ],
        );
        check_unit_normals(&mesh);
        // The eyes are covered by skin triangles: there is no eyeball to find.
        assert_eq!(detect_eyeballs(&mesh), None);
    }

    #[test]
    fn ict_neutral_keeps_file_numbering_and_finds_eyeballs() {
        let bytes = real_mesh("ict-facekit/generic_neutral_mesh.obj");
        let (mesh, report) = import_mesh_with_report(&bytes, None, &ImportLimits::default()).unwrap();
        eprintln!(
            "ict: {} vertices, {} triangles, {} degenerate dropped, {} unused vertices, {} parts",
            mesh.n_vertices(),
            mesh.triangles.len(),
            report.n_degenerate_dropped,
            report.n_unused_vertices,
            mesh.parts.len()
        );
        // MANIFEST: 26,719 vertices; 25,836 quads and 548 triangles.
        assert_eq!(mesh.n_vertices(), 26_719);
        assert_eq!(mesh.triangles.len() + report.n_degenerate_dropped, 25_836 * 2 + 548);
        assert_eq!(mesh.source_units, Units::Centimetres);
        assert_eq!(mesh.uvs.as_ref().map(Vec::len), Some(26_719));
        assert!(!mesh.parts.is_empty());
        check_landmarks(
            &mesh,
            &bytes,
            &[
                (1507, [-4.459, 3.432, 8.603]),
                (1528, [-1.844, 3.252, 9.196]),
                (3742, [1.844, 3.252, 9.196]),
                (3721, [4.459, 3.432, 8.603]),
            ],
        );
        check_unit_normals(&mesh);

        let [left, right] = detect_eyeballs(&mesh).expect("ICT has separate eyeballs");
        eprintln!("ict eyeballs: left {left:?}, right {right:?}");
        // The fits are the scleras (ICT parts 21451-22220 and 23021-23790), which are separate components.
        assert_eq!(mesh.parts[left.part].first_vertex, 21_451, "{:?}", mesh.parts[left.part]);
        assert_eq!(mesh.parts[right.part].first_vertex, 23_021, "{:?}", mesh.parts[right.part]);
        for (fit, eyeball) in [(left, 21_451..=23_020), (right, 23_021..=24_590)] {
            let points: Vec<DVec3> = mesh.positions_mm[eyeball].iter().map(|p| p.as_dvec3()).collect();
            // The MANIFEST's centres (+-3.195, 3.616, 8.441) cm are the eyeballs' vertex means (0.06 mm: the
            // MANIFEST rounds to 0.05 mm). The vertices crowd the iris at the front, so the mean sits about
            // 4.6 mm in front of the globe's centre; it is not the centre of rotation.
            let mean = points.iter().copied().sum::<DVec3>() / points.len() as f64;
            let manifest = DVec3::new(31.95_f64.copysign(mean.x), 36.16, 84.41);
            assert!((mean - manifest).abs().max_element() < 0.06, "{mean}");
            // The globe itself: its bounding-box centre, within 1 mm (a twelfth of the radius; the sclera is
            // slightly longer front to back, 33 mm against 30 mm across, which moves the fit a few tenths).
            let (lo, hi) =
                points.iter().fold((DVec3::INFINITY, DVec3::NEG_INFINITY), |(lo, hi), &p| (lo.min(p), hi.max(p)));
            let box_centre = (lo + hi) / 2.0;
            assert!((fit.center_mm.as_dvec3() - box_centre).length() < 1.0, "{fit:?} vs {box_centre}");
            // Half the bounding box is 15.0 to 16.5 mm: ICT's globes are larger than an adult's 12 mm.
            assert!((14.5..=16.0).contains(&fit.radius_mm), "{fit:?}");
            // Under the 5 % acceptance threshold (0.79 mm at this radius).
            assert!(fit.rms_mm < 0.05 * fit.radius_mm, "{fit:?}");
        }
        // Mirror images: the two fits agree to 0.1 mm.
        assert!((left.center_mm * Vec3::new(-1.0, 1.0, 1.0) - right.center_mm).length() < 0.1);
        assert!((left.radius_mm - right.radius_mm).abs() < 0.1);
    }

    // -----------------------------------------------------------------------------------------------------------
    // Bad OBJ input
    // -----------------------------------------------------------------------------------------------------------

    #[test]
    fn nan_coordinate_is_non_finite() {
        check_err(obj("v NaN 0 0\nv 200 0 0\nv 0 150 0\nf 1 2 3\n"), MeshErrorKind::NonFinite, &["vertex 0"]);
    }

    #[test]
    fn overflowing_coordinate_is_non_finite() {
        // 1e39 is beyond f32::MAX (3.4e38) and parses as infinity.
        check_err(obj("v 0 0 0\nv 1e39 0 0\nv 0 150 0\nf 1 2 3\n"), MeshErrorKind::NonFinite, &["vertex 1", "inf"]);
    }

    #[test]
    fn huge_coordinate_is_out_of_range() {
        // 1e7 is above the 1e6 cap (1 km in mm).
        check_err(obj("v 0 0 0\nv 200 0 0\nv 0 1e7 0\nf 1 2 3\n"), MeshErrorKind::OutOfRange, &["vertex 2"]);
    }

    #[test]
    fn empty_input_is_empty() {
        check_err(import_mesh(b"", None, &ImportLimits::default()), MeshErrorKind::Empty, &["empty"]);
        check_err(obj(" \n\r\n\t"), MeshErrorKind::Empty, &["empty"]);
        check_err(obj("# just a comment\n"), MeshErrorKind::Empty, &["no vertices"]);
        check_err(obj("v 0 0 0\nv 200 0 0\n"), MeshErrorKind::Empty, &["no faces"]);
    }

    #[test]
    fn binary_input_is_not_a_mesh() {
        let png = b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR\0\0\0\x01\0\0\0\x01\x08\x06\0\0\0\x1f\x15\xc4\x89";
        check_err(import_mesh(png, None, &ImportLimits::default()), MeshErrorKind::NotAMesh, &["neither"]);
        check_err(
            import_mesh(png, Some(MeshFormat::Obj), &ImportLimits::default()),
            MeshErrorKind::NotAMesh,
            &["not text"],
        );
        // Valid UTF-8 with control bytes (tobj would accept it as an empty mesh).
        check_err(obj("v 0 0 0\n\x01\x02\x03\n"), MeshErrorKind::NotAMesh, &["binary data"]);
        // A NUL inside the text is binary data too.
        check_err(obj("v 0 0 0\nv 1 0 0\n\0v 0 1 0\nf 1 2 3\n"), MeshErrorKind::NotAMesh, &["binary data"]);
    }

    #[test]
    fn nul_padding_and_whitespace_at_the_end_of_an_obj_are_accepted() {
        // A mesh from a public repository ended in one NUL byte and was refused as binary.
        let mut bytes = real_mesh("mediapipe/canonical_face_model.obj");
        let plain = import_mesh(&bytes, None, &ImportLimits::default()).unwrap();
        bytes.extend_from_slice(b"\0");
        assert_eq!(import_mesh(&bytes, None, &ImportLimits::default()).unwrap(), plain);
        bytes.extend_from_slice(b"\n \t\0\0\r\n");
        assert_eq!(detect_format(&bytes), Some(MeshFormat::Obj));
        assert_eq!(import_mesh(&bytes, Some(MeshFormat::Obj), &ImportLimits::default()).unwrap(), plain);
    }

    #[test]
    fn faces_before_vertices_are_bad_indices() {
        check_err(obj("f 1 2 3\nv 0 0 0\nv 200 0 0\nv 0 150 0\n"), MeshErrorKind::BadIndex, &["line 1", "before"]);
        // Forward references past the vertices defined so far are refused too (tobj would resolve them later).
        check_err(obj("v 0 0 0\nv 200 0 0\nf 1 2 3\nv 0 150 0\n"), MeshErrorKind::BadIndex, &["line 3", "vertex 3"]);
    }

    #[test]
    fn out_of_range_indices_are_bad_indices() {
        check_err(obj("v 0 0 0\nv 200 0 0\nv 0 150 0\nf 1 2 4\n"), MeshErrorKind::BadIndex, &["vertex 4", "only 3"]);
        check_err(obj("v 0 0 0\nv 200 0 0\nv 0 150 0\nf 0 1 2\n"), MeshErrorKind::BadIndex, &["index 0"]);
        check_err(obj("v 0 0 0\nv 200 0 0\nv 0 150 0\nf -99999999 1 2\n"), MeshErrorKind::BadIndex, &["-99999999"]);
        check_err(
            obj("v 0 0 0\nv 200 0 0\nv 0 150 0\nf 99999999999999999999999 1 2\n"),
            MeshErrorKind::BadIndex,
            &["not an integer"],
        );
    }

    #[test]
    fn texture_index_zero_is_a_bad_index_not_an_overflow() {
        // Regression: tobj computes `vt * 2 + 1` on the index minus one; `vt` index 0 becomes usize::MAX and
        // overflows (a panic in debug builds). The pre-scan refuses it first.
        let text = "v 0 0 0\nv 200 0 0\nv 0 150 0\nvt 0 0\nvt 1 0\nvt 0 1\nf 1/0 2/2 3/3\n";
        check_err(obj(text), MeshErrorKind::BadIndex, &["texture coordinate index 0"]);
        let text = "v 0 0 0\nv 200 0 0\nv 0 150 0\nvn 0 0 1\nf 1//1 2//1 3//-5\n";
        check_err(obj(text), MeshErrorKind::BadIndex, &["normal -5"]);
    }

    #[test]
    fn mtllib_is_never_opened() {
        // An MTL whose `Kd` line would panic tobj's parser (parse_float3) if anything read it.
        let dir = std::env::temp_dir().join(format!("gazeskin-mesh-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let trap = dir.join("trap.mtl");
        std::fs::write(&trap, "newmtl x\nKd 1 2\n").unwrap();
        // A name beside the mesh (what exporters write) is ignored, even when a file of that name exists.
        let beside = format!("mtllib trap.mtl\nusemtl x\n{TRIANGLE_MM}");
        assert_eq!(obj(&beside).unwrap().triangles, vec![[0, 1, 2]]);
        // A path out of the mesh's folder is refused, naming the line.
        for mtllib in ["../../etc/passwd".to_owned(), trap.display().to_string(), "C:\\x\\a.mtl".to_owned()] {
            let text = format!("# exported\nmtllib {mtllib}\nusemtl x\n{TRIANGLE_MM}");
            check_err(obj(&text), MeshErrorKind::NotAMesh, &["line 2", "outside the mesh's folder", &mtllib]);
        }
        assert!(refuse_mtl(&trap).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn kd_line_in_the_obj_itself_is_ignored() {
        // Regression: `Kd 1 2` panics tobj's MTL parser; in an OBJ it is an unknown statement and must be harmless.
        let mesh = obj(&format!("Kd 1 2\n{TRIANGLE_MM}")).unwrap();
        assert_eq!(mesh.triangles.len(), 1);
    }

    #[test]
    fn caps_are_checked_before_parsing() {
        // The face line is garbage: a parse would report it, but the caps come first.
        let text = "v 0 0 0\nv 200 0 0\nv 0 150 0\nf x y z\n";
        let limits = ImportLimits { max_vertices: 2, ..ImportLimits::default() };
        let result = import_mesh(text.as_bytes(), Some(MeshFormat::Obj), &limits);
        check_err(result, MeshErrorKind::TooLarge, &["3 vertices", "limit of 2"]);

        let limits = ImportLimits { max_faces: 1, ..ImportLimits::default() };
        let result =
            import_mesh(b"v 0 0 0\nv 200 0 0\nv 0 150 0\nv 9 9 0\nf 1 2 3 4\n", Some(MeshFormat::Obj), &limits);
        check_err(result, MeshErrorKind::TooLarge, &["2 triangles", "limit of 1"]);

        let limits = ImportLimits { max_bytes: 10, ..ImportLimits::default() };
        let result = import_mesh(TRIANGLE_MM.as_bytes(), None, &limits);
        check_err(result, MeshErrorKind::TooLarge, &["limit of 10 bytes"]);
    }

    /// A `side` x `side` grid of quads 200 mm wide (2 side^2 triangles), as OBJ text.
    fn grid(side: usize) -> String {
        let mut text = String::new();
        for j in 0..=side {
            for i in 0..=side {
                text += &format!("v {} {} 0\n", i as f32 * 200.0 / side as f32, j as f32 * 200.0 / side as f32);
            }
        }
        for j in 0..side {
            for i in 0..side {
                let v = j * (side + 1) + i + 1;
                text += &format!("f {} {} {} {}\n", v, v + 1, v + side + 2, v + side + 1);
            }
        }
        text
    }

    #[test]
    fn all_degenerate_triangles_are_refused() {
        // Collinear corners (zero area) and a repeated index.
        check_err(obj("v 0 0 0\nv 100 0 0\nv 200 0 0\nf 1 2 3\n"), MeshErrorKind::Degenerate, &["triangle 0"]);
        check_err(obj("v 0 0 0\nv 200 0 0\nv 0 150 0\nf 1 2 2\n"), MeshErrorKind::Degenerate, &["1 of 1"]);
    }

    #[test]
    fn a_few_degenerate_triangles_are_dropped() {
        // 32 x 32 quads = 2048 triangles; 2 degenerate ones are within 0.1 % of 2050 (2.05), 3 of 2051 are not.
        let two = grid(32) + "f 1 1 2\nf 1 2 2\n";
        let (mesh, report) = import_mesh_with_report(two.as_bytes(), None, &ImportLimits::default()).unwrap();
        assert_eq!((mesh.triangles.len(), report.n_degenerate_dropped), (2048, 2));
        let three = grid(32) + "f 1 1 2\nf 1 2 2\nf 2 2 2\n";
        check_err(obj(&three), MeshErrorKind::Degenerate, &["3 of 2051", "triangle 2048"]);
    }

    #[test]
    fn quad_and_pentagon_are_fan_triangulated_with_the_file_winding() {
        // A counter-clockwise quad and pentagon seen from +Z: every triangle must face +Z.
        let mut text = String::from("v 0 0 0\nv 100 0 0\nv 100 100 0\nv 0 100 0\n");
        for k in 0..5 {
            let a = std::f32::consts::TAU * k as f32 / 5.0;
            text += &format!("v {} {} 0\n", 300.0 + 100.0 * a.cos(), 100.0 * a.sin());
        }
        text += "f 1 2 3 4\nf 5 6 7 8 9\n";
        let mesh = obj(&text).unwrap();
        assert_eq!(mesh.triangles, vec![[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7], [4, 7, 8]]);
        for t in &mesh.triangles {
            let [a, b, c] = t.map(|v| mesh.positions_mm[v as usize]);
            assert!((b - a).cross(c - a).z > 0.0, "{t:?}");
        }
        // Two separate polygons, contiguous in vertices and triangles: two components.
        assert_eq!(mesh.parts.iter().map(|p| p.name.as_str()).collect::<Vec<_>>(), ["component-0", "component-1"]);
        assert_eq!((mesh.parts[1].first_vertex, mesh.parts[1].n_vertices), (4, 5));
        assert_eq!((mesh.parts[1].first_triangle, mesh.parts[1].n_triangles), (2, 3));
        // Computed normals are +Z.
        for n in &mesh.normals {
            assert!((*n - Vec3::Z).length() < 1e-6, "{n}");
        }
    }

    #[test]
    fn units_follow_the_extent() {
        let mesh = obj("v 0 0 0\nv 0.2 0 0\nv 0 0.15 0\nf 1 2 3\n").unwrap();
        assert_eq!(mesh.source_units, Units::Metres);
        // 1e-3 mm: 0.2 m in f32 times 1000 is 200 mm to about 1e-5 mm.
        assert!((mesh.positions_mm[1] - Vec3::new(200.0, 0.0, 0.0)).length() < 1e-3);
        let mesh = obj(TRIANGLE_MM).unwrap();
        assert_eq!(mesh.source_units, Units::Millimetres);
        assert_eq!(mesh.positions_mm[2], Vec3::new(0.0, 150.0, 0.0));
        check_err(
            obj("v 0 0 0\nv 2 0 0\nv 0 1.5 0\nf 1 2 3\n"),
            MeshErrorKind::OutOfRange,
            &["human head in mm, cm or m", "largest extent is 2 "],
        );
    }

    #[test]
    fn file_order_is_kept_even_when_faces_use_vertices_out_of_order() {
        // tobj alone would number vertex 2 (first used) as 0; the file order must survive, unused vertex included.
        let text = "v 0 0 0\nv 200 0 0\nv 0 150 0\nv 5 5 5\nvt 0.1 0.2\nvt 0.3 0.4\nvt 0.5 0.6\n\
                    vn 0 0 2\nf 3/1/1 1/2/1 2/3/1\n";
        let (mesh, report) = import_mesh_with_report(text.as_bytes(), None, &ImportLimits::default()).unwrap();
        assert_eq!(mesh.positions_mm[2], Vec3::new(0.0, 150.0, 0.0));
        assert_eq!(mesh.triangles, vec![[2, 0, 1]]);
        assert_eq!(mesh.uvs.unwrap()[..3], [Vec2::new(0.3, 0.4), Vec2::new(0.5, 0.6), Vec2::new(0.1, 0.2)]);
        // The file's normal (0, 0, 2) is normalised; the unused vertex 3 gets +Z.
        assert_eq!(mesh.normals, vec![Vec3::Z; 4]);
        assert_eq!((report.n_unused_vertices, report.n_file_normals), (1, 3));
    }

    #[test]
    fn objects_become_parts_in_file_order() {
        let text = "o brow\nv 0 0 0\nv 200 0 0\nv 0 150 0\nf 1 2 3\ng eye\nv 0 0 10\nv 20 0 10\nv 0 15 10\nf 4 5 6\n";
        let mesh = obj(text).unwrap();
        let names: Vec<_> = mesh.parts.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(names, ["brow", "eye"]);
        assert_eq!((mesh.parts[1].first_vertex, mesh.parts[1].n_vertices, mesh.parts[1].first_triangle), (3, 3, 1));
    }

    // -----------------------------------------------------------------------------------------------------------
    // GLB
    // -----------------------------------------------------------------------------------------------------------

    #[test]
    fn minimal_glb_imports_in_metres() {
        let bytes = glb(&triangle_json("", r#"{"mesh":0}"#, 3), &triangle_bin());
        assert_eq!(detect_format(&bytes), Some(MeshFormat::Glb));
        let mesh = import_glb(&bytes).unwrap();
        assert_eq!(mesh.source_units, Units::Metres);
        assert_eq!(mesh.triangles, vec![[0, 1, 2]]);
        assert_eq!(mesh.parts.len(), 1);
        assert_eq!(mesh.parts[0].name, "head/0");
        // 1e-3 mm: f32 metres times 1000.
        assert!((mesh.positions_mm[1] - Vec3::new(200.0, 0.0, 0.0)).length() < 1e-3);
        assert!(mesh.uvs.is_none());
        check_unit_normals(&mesh);
    }

    #[test]
    fn glb_node_translation_is_applied() {
        let bytes = glb(&triangle_json("", r#"{"mesh":0,"translation":[0.01,0.02,0.03]}"#, 3), &triangle_bin());
        let mesh = import_glb(&bytes).unwrap();
        // 1e-3 mm: f32 metres times 1000.
        assert!((mesh.positions_mm[0] - Vec3::new(10.0, 20.0, 30.0)).length() < 1e-3, "{}", mesh.positions_mm[0]);
        assert!((mesh.positions_mm[1] - Vec3::new(210.0, 20.0, 30.0)).length() < 1e-3, "{}", mesh.positions_mm[1]);
    }

    #[test]
    fn glb_buffer_with_uri_is_unsupported() {
        let data_uri = r#","uri":"data:application/octet-stream;base64,AAAA""#;
        let bytes = glb(&triangle_json(data_uri, r#"{"mesh":0}"#, 3), &triangle_bin());
        check_err(import_glb(&bytes), MeshErrorKind::Unsupported, &["data URI", "embedded buffers"]);
        let external = r#","uri":"../../etc/passwd""#;
        let bytes = glb(&triangle_json(external, r#"{"mesh":0}"#, 3), &triangle_bin());
        check_err(import_glb(&bytes), MeshErrorKind::Unsupported, &["external file"]);
    }

    #[test]
    fn truncated_glb_is_not_a_mesh() {
        let bytes = glb(&triangle_json("", r#"{"mesh":0}"#, 3), &triangle_bin());
        check_err(import_glb(&bytes[..bytes.len() - 10]), MeshErrorKind::NotAMesh, &["truncated"]);
        check_err(import_glb(&bytes[..10]), MeshErrorKind::NotAMesh, &["truncated"]);
        // Regression: gltf 1.4.1 computes `length - 12` unchecked; a declared length of 4 must not underflow.
        let mut short = b"glTF\x02\0\0\0\x04\0\0\0".to_vec();
        short.extend([0u8; 16]);
        check_err(import_glb(&short), MeshErrorKind::NotAMesh, &["declares 4 bytes"]);
    }

    #[test]
    fn glb_accessor_past_the_buffer_is_an_error() {
        // 30 positions need 360 bytes; the view holds 36.
        let bytes = glb(&triangle_json("", r#"{"mesh":0}"#, 30), &triangle_bin());
        check_err(import_glb(&bytes), MeshErrorKind::BadIndex, &["accessor 0", "past the end"]);
    }

    #[test]
    fn glb_dangling_position_accessor_is_an_error() {
        // Regression (found by `mutated_inputs_never_panic`): gltf-json 1.4.1's validation indexes the POSITION
        // accessor unchecked and panicked on this file.
        let json = triangle_json("", r#"{"mesh":0}"#, 3).replace(r#""POSITION":0"#, r#""POSITION":7"#);
        check_err(import_glb(&glb(&json, &triangle_bin())), MeshErrorKind::BadIndex, &["accessor 7", "2 accessors"]);
    }

    #[test]
    fn glb_without_triangles_is_unsupported() {
        let json = triangle_json("", r#"{"mesh":0}"#, 3).replace(r#""indices":1"#, r#""indices":1,"mode":0"#);
        check_err(import_glb(&glb(&json, &triangle_bin())), MeshErrorKind::Unsupported, &["triangle list"]);
    }

    #[test]
    fn glb_mirror_transform_keeps_the_triangles_facing_out() {
        // A negative determinant flips the winding (glTF 2.0, 3.7.4); it is flipped back so faces keep facing out.
        let bytes = glb(&triangle_json("", r#"{"mesh":0,"scale":[-1,1,1]}"#, 3), &triangle_bin());
        let mesh = import_glb(&bytes).unwrap();
        assert_eq!(mesh.triangles, vec![[0, 2, 1]]);
        let [a, b, c] = mesh.triangles[0].map(|v| mesh.positions_mm[v as usize]);
        assert!((b - a).cross(c - a).z > 0.0, "the unmirrored triangle faces +Z, so must the mirrored one");
    }

    /// A deterministic generator for the mutation tests (Knuth's MMIX LCG, high bits).
    struct Lcg(u64);

    impl Lcg {
        fn below(&mut self, n: usize) -> usize {
            self.0 = self.0.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            ((self.0 >> 33) as usize) % n.max(1)
        }
    }

    #[test]
    fn mutated_inputs_never_panic() {
        // Byte and token mutations of a valid GLB and a valid OBJ: every one must come back as Ok or Err.
        // 3000 of each: enough to reach the header, chunk, accessor and face paths, cheap in a debug build.
        let mut rng = Lcg(0x5eed);
        let limits = ImportLimits::default();
        let glb_bytes = glb(&triangle_json("", r#"{"mesh":0}"#, 3), &triangle_bin());
        for _ in 0..3000 {
            let mut bytes = glb_bytes.clone();
            for _ in 0..1 + rng.below(4) {
                let at = rng.below(bytes.len());
                match rng.below(3) {
                    0 => bytes[at] = rng.below(256) as u8,
                    1 => bytes.truncate(at),
                    _ => {
                        const JSON_BYTES: &[u8] = b"0123456789-\"e,:{}[]";
                        bytes[at] = JSON_BYTES[rng.below(JSON_BYTES.len())];
                    }
                }
                if bytes.is_empty() {
                    break;
                }
            }
            let _ = import_mesh(&bytes, Some(MeshFormat::Glb), &limits);
        }
        const TOKENS: [&str; 18] = [
            "-1", "0", "/", "//", "nan", "1e39", "\n", "f ", "v ", "vt ", "vn ", "o x\n", "l ", "99", "-9999", " ",
            "1/1/1", "w",
        ];
        let obj_text = format!("vt 0 0\nvt 1 0\nvn 0 0 1\n{}", grid(2).replace("f ", "f 1/1/1 "));
        for _ in 0..3000 {
            let mut text = obj_text.clone();
            for _ in 0..1 + rng.below(4) {
                let at = rng.below(text.len());
                if text.is_char_boundary(at) {
                    text.insert_str(at, TOKENS[rng.below(TOKENS.len())]);
                }
            }
            let _ = import_mesh(text.as_bytes(), Some(MeshFormat::Obj), &limits);
        }
    }

    // -----------------------------------------------------------------------------------------------------------
    // Formats, components, eyeballs
    // -----------------------------------------------------------------------------------------------------------

    #[test]
    fn formats_are_detected() {
        assert_eq!(detect_format(b"glTF\x02\0\0\0"), Some(MeshFormat::Glb));
        assert_eq!(detect_format(TRIANGLE_MM.as_bytes()), Some(MeshFormat::Obj));
        assert_eq!(detect_format(b"# exported\nmtllib a.mtl\no head\nv 1 2 3\n"), Some(MeshFormat::Obj));
        assert_eq!(detect_format(b"# only a comment\n"), None);
        assert_eq!(detect_format(b"hello world\nthis is prose\nv 1 2 3\n"), None);
        assert_eq!(detect_format(b"\x89PNG\r\n\x1a\n"), None);
        assert_eq!(detect_format(br#"{"asset":{"version":"2.0"}}"#), None);
    }

    #[test]
    fn components_are_found() {
        let components = connected_components(7, &[[0, 1, 2], [4, 5, 6], [2, 3, 0]]);
        assert_eq!(components, vec![vec![0, 1, 2, 3], vec![4, 5, 6]]);
        // An unused vertex is a component of its own; out-of-range triangles are ignored.
        assert_eq!(connected_components(3, &[[0, 1, 9]]), vec![vec![0], vec![1], vec![2]]);
    }

    #[test]
    fn interleaved_components_stay_one_part() {
        // Triangles of two separate pieces alternate: splitting would need reordering, so one part stays.
        let text = "v 0 0 0\nv 200 0 0\nv 0 150 0\nv 0 0 50\nv 100 0 50\nv 0 100 50\nv 300 0 0\nv 300 100 0\n\
                    f 1 2 3\nf 4 5 6\nf 2 7 8\n";
        let mesh = obj(text).unwrap();
        assert_eq!(mesh.parts.len(), 1);
        assert_eq!((mesh.parts[0].n_vertices, mesh.parts[0].n_triangles), (8, 3));
    }

    /// A UV sphere as OBJ text (mm): `rings` x `segments` quads, poles as triangle fans.
    pub(crate) fn sphere(center: Vec3, radius: f32, name: &str, first_vertex: usize) -> String {
        let (rings, segments) = (8, 12);
        let mut text = format!("o {name}\n");
        let ring_vertex = |r: usize, s: usize| first_vertex + 2 + (r - 1) * segments + s % segments;
        text += &format!("v {} {} {}\n", center.x, center.y + radius, center.z);
        text += &format!("v {} {} {}\n", center.x, center.y - radius, center.z);
        for r in 1..rings {
            let polar = std::f32::consts::PI * r as f32 / rings as f32;
            for s in 0..segments {
                let azimuth = std::f32::consts::TAU * s as f32 / segments as f32;
                let p =
                    center + radius * Vec3::new(polar.sin() * azimuth.cos(), polar.cos(), polar.sin() * azimuth.sin());
                text += &format!("v {} {} {}\n", p.x, p.y, p.z);
            }
        }
        for s in 0..segments {
            text += &format!("f {} {} {}\n", first_vertex + 1, ring_vertex(1, s + 1) + 1, ring_vertex(1, s) + 1);
            text += &format!(
                "f {} {} {}\n",
                first_vertex + 2,
                ring_vertex(rings - 1, s) + 1,
                ring_vertex(rings - 1, s + 1) + 1
            );
            for r in 1..rings - 1 {
                let (a, b) = (ring_vertex(r, s) + 1, ring_vertex(r, s + 1) + 1);
                let (c, d) = (ring_vertex(r + 1, s + 1) + 1, ring_vertex(r + 1, s) + 1);
                text += &format!("f {a} {b} {c} {d}\n");
            }
        }
        text
    }

    #[test]
    fn synthetic_eyeballs_are_found_and_ordered() {
        // A face-sized plate plus two 12 mm spheres 64 mm apart (a typical interpupillary distance); the -X eye
        // comes first in the file, the result is still [+X, -X].
        let mut text = String::from("o skin\nv -100 -100 0\nv 100 -100 0\nv 100 100 0\nv -100 100 0\nf 1 2 3 4\n");
        text += &sphere(Vec3::new(-32.0, 35.0, 80.0), 12.0, "eye_r", 4);
        text += &sphere(Vec3::new(32.0, 35.0, 80.0), 12.0, "eye_l", 4 + 86);
        let mesh = obj(&text).unwrap();
        let [left, right] = detect_eyeballs(&mesh).expect("two spheres");
        assert_eq!((mesh.parts[left.part].name.as_str(), mesh.parts[right.part].name.as_str()), ("eye_l", "eye_r"));
        // 0.5 mm: a 12-segment polygonal sphere's vertices lie on the sphere; only f32 text rounding remains,
        // the slack is for the fit.
        assert!((left.center_mm - Vec3::new(32.0, 35.0, 80.0)).length() < 0.5, "{left:?}");
        assert!((left.radius_mm - 12.0).abs() < 0.5, "{left:?}");
        assert!(left.rms_mm < 0.1, "{left:?}");

        // A second layer inside the left globe (ICT-FaceKit's iris and cornea) rides on it; a strip over the
        // front that reaches 60 degrees round (a tear film along the lids) does not.
        let mut layered = text.clone();
        layered += &sphere(Vec3::new(32.0, 35.0, 80.0), 10.5, "iris_l", 4 + 2 * 86);
        layered += "o tear_l\n";
        for deg in [-60.0f32, -20.0, 20.0, 60.0] {
            let (sin, cos) = deg.to_radians().sin_cos();
            for dy in [-1.0f32, 1.0] {
                layered += &format!("v {} {} {}\n", 32.0 + 12.3 * sin, 35.0 + dy, 80.0 + 12.3 * cos);
            }
        }
        let t0 = 4 + 3 * 86 + 1;
        for k in 0..3 {
            let (a, b, c, d) = (t0 + 2 * k, t0 + 2 * k + 2, t0 + 2 * k + 3, t0 + 2 * k + 1);
            layered += &format!("f {a} {b} {c} {d}\n");
        }
        let mesh = obj(&layered).unwrap();
        let [left, right] = detect_eyeballs(&mesh).expect("two spheres");
        let riding = eyeball_attachments(&mesh, &left);
        let iris = mesh.parts.iter().position(|p| p.name == "iris_l").unwrap();
        let iris_first = mesh.parts[iris].first_vertex;
        assert_eq!(riding, (iris_first..iris_first + 86).collect::<Vec<u32>>());
        assert_eq!(eyeball_attachments(&mesh, &right), Vec::<u32>::new());
        // The strip is a lid-attached shell of the left eye; the inner layer is not.
        let tear = mesh.parts.iter().position(|p| p.name == "tear_l").unwrap();
        let tear_first = mesh.parts[tear].first_vertex;
        assert_eq!(lid_shells(&mesh, &left), vec![(tear_first..tear_first + 8).collect::<Vec<u32>>()]);
        assert!(lid_shells(&mesh, &right).is_empty());

        // One eye alone is no pair.
        let lonely = String::from("o skin\nv -100 -100 0\nv 100 -100 0\nv 100 100 0\nv -100 100 0\nf 1 2 3 4\n")
            + &sphere(Vec3::new(32.0, 35.0, 80.0), 12.0, "eye_l", 4);
        assert_eq!(detect_eyeballs(&obj(&lonely).unwrap()), None);
    }
}
