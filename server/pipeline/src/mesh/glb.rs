//! Binary glTF import: embedded buffers only, every accessor checked before gltf's reader touches it, the scene's
//! mesh instances with their transforms.

use glam::{Mat3, Mat4, Vec2, Vec3};

use super::*;

/// Deepest node hierarchy followed (glTF does not forbid cycles syntactically).
pub(crate) const MAX_NODE_DEPTH: usize = 64;

/// Most mesh instances (node references) followed.
pub(crate) const MAX_MESH_INSTANCES: usize = 4096;

/// Longest part name kept from the file.
pub(crate) const MAX_NAME_CHARS: usize = 128;

/// The GLB's triangle primitives, drawn by its scene, as one raw mesh (file units).
pub(crate) fn read_glb(bytes: &[u8], limits: &ImportLimits) -> Result<RawMesh, MeshError> {
    check_header(bytes)?;
    let gltf = parse(bytes)?;
    let blob = gltf.blob.as_deref();
    check_buffers(&gltf, blob)?;
    let instances = mesh_instances(&gltf)?;
    let (n_vertices_total, n_triangles_total) = check_caps(&instances, limits)?;
    append_instances(&instances, blob, (n_vertices_total, n_triangles_total))
}

const TRUNCATED_HINT: &str = "hint: upload the whole file, or re-export it as binary glTF (.glb)";

/// gltf 1.4.1 subtracts 12 from the declared length without checking: keep short headers from it.
fn check_header(bytes: &[u8]) -> Result<(), MeshError> {
    if bytes.starts_with(b"glTF") {
        // gltf 1.4.1 subtracts 12 from the declared length without checking: keep short headers from it.
        let Some(declared) = bytes.get(8..12).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize) else {
            return fail(
                MeshErrorKind::NotAMesh,
                format!(
                    "the GLB is truncated: {} bytes, shorter than its 12-byte header; {TRUNCATED_HINT}",
                    bytes.len()
                ),
            );
        };
        if declared < 20 {
            return fail(
                MeshErrorKind::NotAMesh,
                format!("the GLB header declares {declared} bytes, too short for a JSON chunk; {TRUNCATED_HINT}"),
            );
        }
        if declared > bytes.len() {
            return fail(
                MeshErrorKind::NotAMesh,
                format!(
                    "the GLB is truncated: its header declares {declared} bytes but the file has {}; {TRUNCATED_HINT}",
                    bytes.len()
                ),
            );
        }
    }
    Ok(())
}

/// Parses and validates the document. `Gltf::from_slice` parses and validates in one go, but gltf-json 1.4.1's
/// primitive validation indexes `accessors[POSITION]` unchecked (a panic on a dangling index): those indices are
/// checked first, then the document is validated.
fn parse(bytes: &[u8]) -> Result<gltf::Gltf, MeshError> {
    let not_gltf = |e: gltf::Error| {
        let mut detail = e.to_string();
        truncate_chars(&mut detail, 400);
        MeshError::new(MeshErrorKind::NotAMesh, format!("the file is not a valid glTF ({detail}); {TRUNCATED_HINT}"))
    };
    let gltf::Gltf { document, blob } = gltf::Gltf::from_slice_without_validation(bytes).map_err(not_gltf)?;
    let root = document.into_json();
    let positions = gltf::json::validation::Checked::Valid(gltf::json::mesh::Semantic::Positions);
    for (mesh_idx, mesh) in root.meshes.iter().enumerate() {
        for (prim_idx, prim) in mesh.primitives.iter().enumerate() {
            let accessor_idx = prim.attributes.get(&positions).map_or(0, |index| index.value());
            if prim.attributes.contains_key(&positions) && accessor_idx >= root.accessors.len() {
                return fail(
                    MeshErrorKind::BadIndex,
                    format!(
                        "primitive {prim_idx} of mesh {mesh_idx} takes its POSITION from accessor {accessor_idx}, \
                         but the file has {} accessors; hint: the file is damaged, re-export it",
                        root.accessors.len()
                    ),
                );
            }
        }
    }
    let gltf = gltf::Gltf { document: gltf::Document::from_json(root).map_err(not_gltf)?, blob };

    Ok(gltf)
}

/// Only buffer 0 may hold data, and only in the GLB's binary chunk, of at least its declared length.
fn check_buffers(gltf: &gltf::Gltf, blob: Option<&[u8]>) -> Result<(), MeshError> {
    for buffer in gltf.buffers() {
        match buffer.source() {
            gltf::buffer::Source::Uri(uri) => {
                let what = if uri.starts_with("data:") {
                    "an embedded data URI".to_owned()
                } else {
                    let mut uri = uri.to_owned();
                    truncate_chars(&mut uri, 64);
                    format!("the external file '{uri}'")
                };
                return fail(
                    MeshErrorKind::Unsupported,
                    format!(
                        "buffer {} is stored in {what}, not in the GLB's binary chunk; hint: export as binary glTF \
                         (.glb) with embedded buffers",
                        buffer.index()
                    ),
                );
            }
            gltf::buffer::Source::Bin => {
                let Some(data) = blob.filter(|_| buffer.index() == 0) else {
                    return fail(
                        MeshErrorKind::BadIndex,
                        format!(
                            "buffer {} has no data: only buffer 0 may use the GLB's binary chunk and the file \
                             must have one; hint: re-export the file as .glb",
                            buffer.index()
                        ),
                    );
                };
                if buffer.length() > data.len() {
                    return fail(
                        MeshErrorKind::BadIndex,
                        format!(
                            "buffer 0 declares {} bytes but the binary chunk has {}; hint: the file is damaged, \
                             re-export it",
                            buffer.length(),
                            data.len()
                        ),
                    );
                }
            }
        }
    }
    Ok(())
}

/// Vertices and triangles the scene draws, from the accessor counts, checked against the caps before anything
/// is read.
fn check_caps(instances: &[(gltf::Mesh<'_>, Mat4)], limits: &ImportLimits) -> Result<(usize, usize), MeshError> {
    let (mut n_vertices_total, mut n_triangles_total) = (0usize, 0usize);
    for (mesh, _) in instances {
        for prim in mesh.primitives().filter(|p| p.mode() == gltf::mesh::Mode::Triangles) {
            let n_positions = prim.get(&gltf::Semantic::Positions).map_or(0, |a| a.count());
            n_vertices_total = n_vertices_total.saturating_add(n_positions);
            let n_corners = prim.indices().map_or(n_positions, |a| a.count());
            n_triangles_total = n_triangles_total.saturating_add(n_corners / 3);
        }
    }
    if n_vertices_total > limits.max_vertices || n_triangles_total > limits.max_faces {
        return fail(
            MeshErrorKind::TooLarge,
            format!(
                "the GLB draws {n_vertices_total} vertices and {n_triangles_total} triangles, more than the limits \
                 of {} vertices and {} triangles; hint: decimate the mesh before uploading",
                limits.max_vertices, limits.max_faces
            ),
        );
    }
    Ok((n_vertices_total, n_triangles_total))
}

/// Reads every triangle primitive of every instance into one raw mesh, in world coordinates (mirrored
/// instances' triangles turned back outward).
fn append_instances(
    instances: &[(gltf::Mesh<'_>, Mat4)],
    blob: Option<&[u8]>,
    (n_vertices_total, n_triangles_total): (usize, usize),
) -> Result<RawMesh, MeshError> {
    let mut raw = RawMesh {
        positions: Vec::with_capacity(n_vertices_total),
        file_normals: Vec::new(),
        uvs: None,
        triangles: Vec::with_capacity(n_triangles_total),
        triangle_part: Vec::with_capacity(n_triangles_total),
        parts: Vec::new(),
        n_skipped_primitives: 0,
    };
    let mut normals: Vec<Vec3> = Vec::with_capacity(n_vertices_total);
    let mut uvs: Vec<Vec2> = Vec::with_capacity(n_vertices_total);
    let (mut any_normals, mut any_uvs) = (false, false);
    for (mesh, world) in instances {
        let mesh_name = mesh_name(mesh);
        for prim in mesh.primitives() {
            if prim.mode() != gltf::mesh::Mode::Triangles {
                raw.n_skipped_primitives += 1;
                continue;
            }
            let name = format!("{mesh_name}/{}", prim.index());
            let read = read_primitive(&prim, blob, &name)?;
            let base = raw.positions.len() as u32;
            let n = read.positions.len() as u32;
            let normal_matrix = Mat3::from_mat4(*world).inverse().transpose();
            let mirrored = world.determinant() < 0.0;
            raw.positions.extend(read.positions.iter().map(|&p| world.transform_point3(Vec3::from_array(p))));
            match &read.normals {
                Some(file) if normal_matrix.is_finite() => {
                    any_normals = true;
                    normals.extend(file.iter().map(|&n| normal_matrix * Vec3::from_array(n)));
                }
                _ => normals.extend(std::iter::repeat_n(Vec3::NAN, n as usize)),
            }
            match &read.uvs {
                Some(file) => {
                    any_uvs = true;
                    uvs.extend(file.iter().map(|&[u, v]| Vec2::new(u, 1.0 - v)));
                }
                None => uvs.extend(std::iter::repeat_n(Vec2::ZERO, n as usize)),
            }
            let part = raw.parts.len() as u32;
            raw.parts.push(RawPart { name, vertex_range: Some((base, n)) });
            for t in read.indices.chunks_exact(3) {
                let t = if mirrored { [t[0], t[2], t[1]] } else { [t[0], t[1], t[2]] };
                raw.triangles.push(t.map(|v| base + v));
                raw.triangle_part.push(part);
            }
        }
    }
    if raw.triangles.is_empty() && raw.n_skipped_primitives > 0 {
        return fail(
            MeshErrorKind::Unsupported,
            format!(
                "the GLB has {} primitives but none is a triangle list (points, lines, strips and fans are not \
                 read); hint: export the head as triangles",
                raw.n_skipped_primitives
            ),
        );
    }
    if any_normals {
        raw.file_normals = normals;
    }
    if any_uvs {
        raw.uvs = Some(uvs);
    }
    Ok(raw)
}

/// Meshes to draw with their world transforms: the default scene (or the first), else every mesh untransformed.
pub(crate) fn mesh_instances(gltf: &gltf::Gltf) -> Result<Vec<(gltf::Mesh<'_>, Mat4)>, MeshError> {
    let Some(scene) = gltf.default_scene().or_else(|| gltf.scenes().next()) else {
        return Ok(gltf.meshes().map(|mesh| (mesh, Mat4::IDENTITY)).collect());
    };
    let mut instances = Vec::new();
    let mut stack: Vec<(gltf::Node<'_>, Mat4, usize)> =
        scene.nodes().map(|node| (node, Mat4::IDENTITY, 1)).collect::<Vec<_>>().into_iter().rev().collect();
    let mut n_visited = 0usize;
    while let Some((node, parent, depth)) = stack.pop() {
        n_visited += 1;
        if depth > MAX_NODE_DEPTH || n_visited > MAX_MESH_INSTANCES * 16 {
            return fail(
                MeshErrorKind::BadIndex,
                format!(
                    "the node hierarchy is deeper than {MAX_NODE_DEPTH} levels or has too many nodes (is there a \
                     cycle?); hint: flatten the scene before exporting"
                ),
            );
        }
        let world = parent * Mat4::from_cols_array_2d(&node.transform().matrix());
        if let Some(mesh) = node.mesh() {
            if instances.len() == MAX_MESH_INSTANCES {
                return fail(
                    MeshErrorKind::TooLarge,
                    format!("the scene draws more than {MAX_MESH_INSTANCES} meshes; hint: merge or flatten them"),
                );
            }
            instances.push((mesh, world));
        }
        let children: Vec<_> = node.children().collect();
        stack.extend(children.into_iter().rev().map(|child| (child, world, depth + 1)));
    }
    Ok(instances)
}

/// A mesh's name (at most [`MAX_NAME_CHARS`]), or `mesh-N` for one without.
fn mesh_name(mesh: &gltf::Mesh<'_>) -> String {
    match mesh.name().filter(|n| !n.is_empty()) {
        Some(n) => {
            let mut name = n.to_owned();
            truncate_chars(&mut name, MAX_NAME_CHARS);
            name
        }
        None => format!("mesh-{}", mesh.index()),
    }
}

pub(crate) fn truncate_chars(s: &mut String, max_chars: usize) {
    if let Some((byte_idx, _)) = s.char_indices().nth(max_chars) {
        s.truncate(byte_idx);
    }
}

pub(crate) struct PrimitiveData {
    positions: Vec<[f32; 3]>,
    normals: Option<Vec<[f32; 3]>>,
    uvs: Option<Vec<[f32; 2]>>,
    /// Triangle corners, local to the primitive.
    indices: Vec<u32>,
}

pub(crate) fn read_primitive(
    prim: &gltf::Primitive<'_>,
    blob: Option<&[u8]>,
    name: &str,
) -> Result<PrimitiveData, MeshError> {
    use gltf::accessor::{DataType, Dimensions};
    let get_data = move |buffer: gltf::Buffer<'_>| match buffer.source() {
        gltf::buffer::Source::Bin => blob,
        gltf::buffer::Source::Uri(_) => None,
    };
    let reader = prim.reader(get_data);
    let unreadable = |what: &str| {
        MeshError::new(
            MeshErrorKind::BadIndex,
            format!("the {what} of primitive '{name}' could not be read from the buffer; hint: re-export the file"),
        )
    };

    let Some(position_accessor) = prim.get(&gltf::Semantic::Positions) else {
        return fail(
            MeshErrorKind::BadIndex,
            format!("primitive '{name}' has no POSITION attribute; hint: re-export the file"),
        );
    };
    if (position_accessor.data_type(), position_accessor.dimensions()) != (DataType::F32, Dimensions::Vec3) {
        return fail(
            MeshErrorKind::Unsupported,
            format!(
                "the POSITION of primitive '{name}' is {:?} {:?}, only float VEC3 is read; hint: export without \
                 mesh quantization",
                position_accessor.data_type(),
                position_accessor.dimensions()
            ),
        );
    }
    check_accessor(&position_accessor, name, "POSITION")?;
    let n_positions = position_accessor.count();
    let positions: Vec<[f32; 3]> = reader.read_positions().ok_or_else(|| unreadable("POSITION"))?.collect();
    if positions.len() != n_positions {
        return Err(unreadable("POSITION"));
    }

    // Optional attributes of an unexpected type or count are ignored; out-of-bounds ones are errors.
    let normals = match prim.get(&gltf::Semantic::Normals) {
        Some(a) if (a.data_type(), a.dimensions()) == (DataType::F32, Dimensions::Vec3) && a.count() == n_positions => {
            check_accessor(&a, name, "NORMAL")?;
            let normals: Vec<[f32; 3]> = reader.read_normals().ok_or_else(|| unreadable("NORMAL"))?.collect();
            (normals.len() == n_positions).then_some(normals)
        }
        _ => None,
    };
    let uvs = match prim.get(&gltf::Semantic::TexCoords(0)) {
        Some(a)
            if a.dimensions() == Dimensions::Vec2
                && a.count() == n_positions
                && (a.data_type() == DataType::F32
                    || (a.normalized() && matches!(a.data_type(), DataType::U8 | DataType::U16))) =>
        {
            check_accessor(&a, name, "TEXCOORD_0")?;
            let uvs: Vec<[f32; 2]> =
                reader.read_tex_coords(0).ok_or_else(|| unreadable("TEXCOORD_0"))?.into_f32().collect();
            (uvs.len() == n_positions).then_some(uvs)
        }
        _ => None,
    };

    let indices: Vec<u32> = match prim.indices() {
        Some(a) => {
            if a.dimensions() != Dimensions::Scalar
                || !matches!(a.data_type(), DataType::U8 | DataType::U16 | DataType::U32)
            {
                return fail(
                    MeshErrorKind::BadIndex,
                    format!(
                        "the indices of primitive '{name}' are {:?} {:?}, not unsigned integer scalars; hint: \
                         re-export the file",
                        a.data_type(),
                        a.dimensions()
                    ),
                );
            }
            check_accessor(&a, name, "indices")?;
            let indices: Vec<u32> = reader.read_indices().ok_or_else(|| unreadable("indices"))?.into_u32().collect();
            if indices.len() != a.count() {
                return Err(unreadable("indices"));
            }
            indices
        }
        None => (0..n_positions as u32).collect(),
    };
    if !indices.len().is_multiple_of(3) {
        return fail(
            MeshErrorKind::BadIndex,
            format!(
                "primitive '{name}' has {} triangle corners, not a multiple of 3; hint: re-export the file",
                indices.len()
            ),
        );
    }
    if let Some((k, &v)) = indices.iter().enumerate().find(|&(_, &v)| v as usize >= n_positions) {
        return fail(
            MeshErrorKind::BadIndex,
            format!(
                "index {k} of primitive '{name}' refers to vertex {v}, but the primitive has {n_positions} vertices; \
                 hint: re-export the file"
            ),
        );
    }
    Ok(PrimitiveData { positions, normals, uvs, indices })
}

/// Checks that an accessor can be read without tripping gltf's reader (which subtracts 1 from the count and
/// slices by the declared offsets): dense, non-empty, stride at least the element size, and inside its view and
/// its view inside its buffer (buffer lengths were checked against the binary chunk already).
pub(crate) fn check_accessor(accessor: &gltf::Accessor<'_>, name: &str, what: &str) -> Result<(), MeshError> {
    let index = accessor.index();
    let bad = |detail: String| {
        MeshError::new(
            MeshErrorKind::BadIndex,
            format!(
                "accessor {index} ({what} of primitive '{name}') {detail}; hint: the file is damaged, re-export it"
            ),
        )
    };
    if accessor.sparse().is_some() {
        return fail(
            MeshErrorKind::Unsupported,
            format!("accessor {index} ({what} of primitive '{name}') is sparse; hint: export without sparse accessors"),
        );
    }
    let Some(view) = accessor.view() else {
        return fail(
            MeshErrorKind::Unsupported,
            format!(
                "accessor {index} ({what} of primitive '{name}') has no buffer view (compressed?); hint: export \
                 without mesh compression such as Draco"
            ),
        );
    };
    let count = accessor.count();
    if count == 0 {
        return Err(bad("is empty".to_owned()));
    }
    let element = accessor.size();
    let stride = view.stride().unwrap_or(element);
    if stride < element {
        return Err(bad(format!("has a stride of {stride} bytes, less than its {element}-byte elements")));
    }
    let end = stride
        .checked_mul(count - 1)
        .and_then(|n| n.checked_add(element))
        .and_then(|n| n.checked_add(accessor.offset()));
    match end {
        Some(end) if end <= view.length() => {}
        _ => {
            return Err(bad(format!(
                "reads {count} elements from offset {}, past the end of its {}-byte buffer view",
                accessor.offset(),
                view.length()
            )));
        }
    }
    match view.offset().checked_add(view.length()) {
        Some(end) if end <= view.buffer().length() => Ok(()),
        _ => {
            Err(bad(format!("uses a buffer view that ends past the end of its {}-byte buffer", view.buffer().length())))
        }
    }
}
