//! OBJ import: caps counted before parsing, the file's own vertex numbering kept (a pre-scan of positions and
//! face corners), tobj for the faces, texture coordinates and normals, cross-checked corner for corner.

use gazeskin_shared::error::excerpt;
use glam::{Vec2, Vec3};

use super::*;

/// Counts taken by a cheap scan before anything is allocated.
pub(crate) struct ObjCounts {
    n_vertices: usize,
    n_faces: usize,
    n_triangles: usize,
    first_face_before_vertex: Option<usize>,
}

pub(crate) fn count_obj(text: &str) -> ObjCounts {
    let mut counts = ObjCounts { n_vertices: 0, n_faces: 0, n_triangles: 0, first_face_before_vertex: None };
    for (line_idx, line) in text.split('\n').enumerate() {
        let mut words = line.split_whitespace();
        match words.next() {
            Some("v") => counts.n_vertices += 1,
            Some("f" | "l") => {
                counts.n_faces += 1;
                counts.n_triangles += words.count().saturating_sub(2);
                if counts.n_vertices == 0 && counts.first_face_before_vertex.is_none() {
                    counts.first_face_before_vertex = Some(line_idx + 1);
                }
            }
            _ => {}
        }
    }
    counts
}

/// The importer's own reading of the file's positions and faces (tobj parses the rest and is checked against it).
pub(crate) struct ObjScan {
    positions: Vec<Vec3>,
    /// Position index of each triangle corner, fan-triangulated exactly as tobj does.
    corners: Vec<u32>,
}

pub(crate) fn scan_obj(text: &str) -> Result<ObjScan, MeshError> {
    let mut scan = ObjScan { positions: Vec::new(), corners: Vec::new() };
    let (mut n_texcoords, mut n_normals) = (0usize, 0usize);
    let mut face = Vec::new();
    for (line_idx, line) in text.split('\n').enumerate() {
        let line_no = line_idx + 1;
        let mut words = line.split_whitespace();
        match words.next() {
            Some("v") => scan.positions.push(parse_vertex(words, line_no)?),
            Some("vt") => n_texcoords += 1,
            Some("vn") => n_normals += 1,
            Some("mtllib") => {
                // Never opened (see `refuse_mtl`); a name beside the mesh is what exporters write, a path out of
                // its folder is not, and says the file was not made to be shared.
                for name in words {
                    let outside = name.starts_with(['/', '\\', '~'])
                        || name.as_bytes().get(1) == Some(&b':')
                        || name.split(['/', '\\']).any(|c| c == "..");
                    if outside {
                        return fail(
                            MeshErrorKind::NotAMesh,
                            format!(
                                "line {line_no}: `mtllib {name}` names a material file outside the mesh's folder; \
                                 hint: materials are never read, so remove the line or name a file beside the mesh"
                            ),
                        );
                    }
                }
            }
            Some("f" | "l") => {
                face.clear();
                for corner in words {
                    let counts = [scan.positions.len(), n_texcoords, n_normals];
                    face.push(parse_corner(corner, counts, line_no)?);
                }
                // Points and lines are ignored (tobj's ignore_points / ignore_lines); polygons become fans.
                for i in 2..face.len() {
                    scan.corners.extend([face[0], face[i - 1], face[i]]);
                }
            }
            _ => {}
        }
    }
    Ok(scan)
}

/// `x y z`, `x y z w` (divided by w, as tobj does) or `x y z r g b`.
pub(crate) fn parse_vertex(mut words: std::str::SplitWhitespace<'_>, line_no: usize) -> Result<Vec3, MeshError> {
    let bad = |what: &str| {
        MeshError::new(
            MeshErrorKind::NotAMesh,
            format!("the vertex on line {line_no} {what}; hint: a `v` line is `v x y z`, optionally with w or r g b"),
        )
    };
    let mut xyz = [0f32; 3];
    for c in &mut xyz {
        *c = words.next().and_then(|w| w.parse().ok()).ok_or_else(|| bad("does not start with three numbers"))?;
    }
    let rest: Vec<&str> = words.take(4).collect();
    match rest.len() {
        0 | 3 => {}
        1 => {
            let w: f32 = rest[0].parse().map_err(|_| bad("has a w that is not a number"))?;
            if w == 0.0 {
                return Err(bad("has w = 0"));
            }
            for c in &mut xyz {
                *c /= w;
            }
        }
        n => return Err(bad(&format!("has {} numbers", 3 + n))),
    }
    Ok(Vec3::from_array(xyz))
}

/// Most characters of a corner or index an error quotes (an upload's face line can be megabytes long).
const MAX_QUOTED_CHARS: usize = 64;

/// One face corner `v`, `v/vt`, `v//vn` or `v/vt/vn`: returns the 0-based position index after checking that every
/// index refers to an element defined above the face (which also keeps tobj's index arithmetic from overflowing).
pub(crate) fn parse_corner(corner: &str, counts: [usize; 3], line_no: usize) -> Result<u32, MeshError> {
    const WHAT: [&str; 3] = ["vertex", "texture coordinate", "normal"];
    let mut position = None;
    for (slot, field) in corner.split('/').enumerate() {
        if field.is_empty() {
            continue;
        }
        let Some(&count) = counts.get(slot) else {
            return fail(
                MeshErrorKind::NotAMesh,
                format!(
                    "the face on line {line_no} has a corner '{}' with more than three indices; hint: a corner is v, v/vt, v//vn or v/vt/vn",
                    excerpt(corner, MAX_QUOTED_CHARS)
                ),
            );
        };
        let what = WHAT[slot];
        let Ok(index) = field.parse::<i64>() else {
            return fail(
                MeshErrorKind::BadIndex,
                format!(
                    "the face on line {line_no} has a {what} index '{}' that is not an integer; hint: re-export the mesh",
                    excerpt(field, MAX_QUOTED_CHARS)
                ),
            );
        };
        let resolved = if index > 0 {
            let i = (index - 1) as u64;
            (i < count as u64).then_some(i)
        } else if index < 0 {
            let back = index.unsigned_abs();
            (back <= count as u64).then(|| count as u64 - back)
        } else {
            return fail(
                MeshErrorKind::BadIndex,
                format!(
                    "the face on line {line_no} uses {what} index 0, but OBJ indices start at 1; hint: re-export the mesh"
                ),
            );
        };
        let Some(resolved) = resolved else {
            return fail(
                MeshErrorKind::BadIndex,
                format!(
                    "the face on line {line_no} refers to {what} {index}, but only {count} are defined above it; \
                     hint: OBJ indices start at 1 and negative ones count back from the last definition, re-export \
                     the mesh"
                ),
            );
        };
        if slot == 0 {
            position = Some(resolved as u32);
        }
    }
    position.ok_or_else(|| {
        MeshError::new(
            MeshErrorKind::BadIndex,
            format!(
                "the face on line {line_no} has a corner '{}' without a vertex index; hint: re-export the mesh",
                excerpt(corner, MAX_QUOTED_CHARS)
            ),
        )
    })
}

/// The material loader handed to tobj: refuses every `mtllib` without touching the file system (an upload's
/// `mtllib ../../x` must not read anything, and tobj's MTL parser panics on short `Kd` lines).
pub(crate) fn refuse_mtl(_path: &std::path::Path) -> tobj::MTLLoadResult {
    Err(tobj::LoadError::OpenFileFailed)
}

pub(crate) fn tobj_error(e: tobj::LoadError) -> MeshError {
    use tobj::LoadError as E;
    match e {
        E::FaceVertexOutOfBounds | E::FaceTexCoordOutOfBounds | E::FaceNormalOutOfBounds | E::FaceColorOutOfBounds => {
            MeshError::new(
                MeshErrorKind::BadIndex,
                format!("the OBJ has a face index that is out of range ({e}); hint: re-export the mesh"),
            )
        }
        _ => MeshError::new(
            MeshErrorKind::NotAMesh,
            format!("the OBJ could not be parsed ({e}); hint: re-export the mesh as plain OBJ"),
        ),
    }
}

pub(crate) fn tobj_mismatch(detail: &str) -> MeshError {
    MeshError::new(
        MeshErrorKind::NotAMesh,
        format!(
            "internal error: tobj's reading of the faces disagrees with the importer's own ({detail}); hint: this \
             is a bug in gazeskin, please report it with the file"
        ),
    )
}

/// The OBJ's faces and vertices, in the file's own vertex numbering, as one raw mesh (file units).
pub(crate) fn read_obj(bytes: &[u8], limits: &ImportLimits) -> Result<RawMesh, MeshError> {
    let text = obj_text(bytes)?;
    check_counts(text, limits)?;
    let scan = scan_obj(text)?;
    // `..Default::default()` in case feature unification turns on tobj's `merging`/`reordering` fields.
    #[allow(clippy::needless_update)]
    let options = tobj::LoadOptions {
        single_index: false,
        triangulate: true,
        ignore_points: true,
        ignore_lines: true,
        ..Default::default()
    };
    let mut reader = text.as_bytes();
    let (models, _refused_materials) = tobj::load_obj_buf(&mut reader, &options, refuse_mtl).map_err(tobj_error)?;

    merge_models(&models, scan)
}

/// The file as text without the NUL bytes and whitespace some exporters pad its end with, refused when it is
/// not UTF-8 or holds binary bytes elsewhere (not an OBJ).
fn obj_text(bytes: &[u8]) -> Result<&str, MeshError> {
    let bytes = without_end_padding(bytes);
    let text = std::str::from_utf8(bytes).map_err(|e| {
        MeshError::new(
            MeshErrorKind::NotAMesh,
            format!(
                "the file is not text (invalid UTF-8 at byte {}), so it is not an OBJ; hint: upload a .obj or .glb \
                 mesh, not an image or archive",
                e.valid_up_to()
            ),
        )
    })?;
    if let Some(offset) = text.bytes().position(is_binary_byte) {
        return fail(
            MeshErrorKind::NotAMesh,
            format!(
                "the file contains binary data (byte {:#04x} at offset {offset}), so it is not an OBJ; hint: upload \
                 a .obj or .glb mesh",
                bytes[offset]
            ),
        );
    }
    Ok(text)
}

/// `bytes` without trailing NUL bytes and ASCII whitespace.
pub(crate) fn without_end_padding(bytes: &[u8]) -> &[u8] {
    let end = bytes.iter().rposition(|&b| b != 0 && !b.is_ascii_whitespace()).map_or(0, |i| i + 1);
    &bytes[..end]
}

/// Vertex, face and triangle counts against the caps, and faces that come before any vertex, all counted
/// before anything is parsed.
fn check_counts(text: &str, limits: &ImportLimits) -> Result<(), MeshError> {
    let counts = count_obj(text);
    if counts.n_vertices > limits.max_vertices {
        return fail(
            MeshErrorKind::TooLarge,
            format!(
                "the OBJ has {} vertices, more than the limit of {}; hint: decimate the mesh before uploading",
                counts.n_vertices, limits.max_vertices
            ),
        );
    }
    if counts.n_faces > limits.max_faces || counts.n_triangles > limits.max_faces {
        return fail(
            MeshErrorKind::TooLarge,
            format!(
                "the OBJ has {} faces ({} triangles once triangulated), more than the limit of {}; hint: decimate \
                 the mesh before uploading",
                counts.n_faces, counts.n_triangles, limits.max_faces
            ),
        );
    }
    if let Some(line_no) = counts.first_face_before_vertex {
        return fail(
            MeshErrorKind::BadIndex,
            format!(
                "the face on line {line_no} comes before any vertex; hint: OBJ faces refer to `v` lines above \
                 them, re-export the mesh"
            ),
        );
    }
    Ok(())
}

/// tobj's models mapped back onto the file's own vertex numbering (`scan`), corner for corner, with the texture
/// coordinate and normal of the first corner that uses each vertex; a disagreement is an error.
fn merge_models(models: &[tobj::Model], scan: ObjScan) -> Result<RawMesh, MeshError> {
    let n_vertices = scan.positions.len();
    let mut file_normals = Vec::new();
    let mut uvs: Option<Vec<Vec2>> = None;
    let mut uv_set = Vec::new();
    let mut normal_set = Vec::new();
    let mut triangles = Vec::with_capacity(scan.corners.len() / 3);
    let mut triangle_part = Vec::with_capacity(scan.corners.len() / 3);
    let mut parts = Vec::new();
    let mut cursor = 0usize;
    for model in models {
        let mesh = &model.mesh;
        let n_corners = mesh.indices.len();
        if n_corners == 0 {
            continue;
        }
        let file_corners =
            scan.corners.get(cursor..cursor + n_corners).ok_or_else(|| tobj_mismatch("tobj has more corners"))?;
        let mut local_to_file = vec![u32::MAX; mesh.positions.len() / 3];
        let has_uvs = !mesh.texcoords.is_empty() && mesh.texcoord_indices.len() == n_corners;
        let has_normals = !mesh.normals.is_empty() && mesh.normal_indices.len() == n_corners;
        if has_uvs && uvs.is_none() {
            uvs = Some(vec![Vec2::ZERO; n_vertices]);
            uv_set = vec![false; n_vertices];
        }
        if has_normals && file_normals.is_empty() {
            file_normals = vec![Vec3::NAN; n_vertices];
            normal_set = vec![false; n_vertices];
        }
        for (k, (&local, &file)) in mesh.indices.iter().zip(file_corners).enumerate() {
            let local = local as usize;
            let slot = local_to_file.get_mut(local).ok_or_else(|| tobj_mismatch("vertex index"))?;
            if *slot == u32::MAX {
                let theirs = mesh.positions.get(3 * local..3 * local + 3).ok_or_else(|| tobj_mismatch("position"))?;
                let ours = scan.positions[file as usize].to_array();
                if theirs.iter().zip(ours).any(|(a, b)| a.to_bits() != b.to_bits()) {
                    return Err(tobj_mismatch(&format!("position of vertex {file}")));
                }
                *slot = file;
            } else if *slot != file {
                return Err(tobj_mismatch(&format!("corner {k} of model '{}'", model.name)));
            }
            let file = file as usize;
            if has_uvs
                && let Some(uvs) = uvs.as_mut()
                && !uv_set[file]
            {
                let t = mesh.texcoord_indices[k] as usize;
                let uv = mesh.texcoords.get(2 * t..2 * t + 2).ok_or_else(|| tobj_mismatch("texcoord"))?;
                uvs[file] = Vec2::new(uv[0], uv[1]);
                uv_set[file] = true;
            }
            if has_normals && !normal_set[file] {
                let n = mesh.normal_indices[k] as usize;
                let normal = mesh.normals.get(3 * n..3 * n + 3).ok_or_else(|| tobj_mismatch("normal"))?;
                file_normals[file] = Vec3::new(normal[0], normal[1], normal[2]);
                normal_set[file] = true;
            }
        }
        let part = parts.len() as u32;
        parts.push(RawPart { name: model.name.clone(), vertex_range: None });
        for t in file_corners.chunks_exact(3) {
            triangles.push([t[0], t[1], t[2]]);
            triangle_part.push(part);
        }
        cursor += n_corners;
    }
    if cursor != scan.corners.len() {
        return Err(tobj_mismatch("tobj has fewer corners"));
    }
    Ok(RawMesh {
        positions: scan.positions,
        file_normals,
        uvs,
        triangles,
        triangle_part,
        parts,
        n_skipped_primitives: 0,
    })
}
