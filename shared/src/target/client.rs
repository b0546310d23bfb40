//! The client form of a target document (format version 3; version 2, still read, had exact f32 positions):
//! what the client reads of a target and no more, its large arrays quantized.
//!
//! Left out of it: B and the extrapolation's neighbours and weights (the server folded them into U~ and u~0;
//! the client never reads them), and every per-vertex model array of the vertices that do not move by u~
//! (still skin and the globes; a lash vertex takes its anchor's). Kept for the moving vertices (covered and
//! extrapolated, in vertex order): u~0, U~ and the depth offsets as [`Quantized`] columns, 16 bits each with
//! its own offset and step. The rest u~ is not sent: it is the projection of the rest position (the transfer
//! computes it so), and only the residual, zero up to f32 rounding, travels; u~0 is sent against the rest u~
//! the client decodes, so the positions' steps move rest u~ by at most 0.0005 mm (where the skull normal is
//! transported from) and u~0 not at all. The mesh's normals and texture coordinates are quantized the same
//! way; positions are fixed point at 2^-10 mm, delta-coded in vertex order ([`FixedPositions`]), but for the lid
//! margins' vertices, which stay exact f32: lashes grown along the lid margins turn positions' errors into
//! errors over a lash's length (16-bit positions moved them 0.012 mm). Triangles (varint deltas) stay exact.
//!
//! Error bound, per value: half its column's step. For the face (U~ columns of a few mm per unit of e, u~0
//! within the eye region's 100 mm) that is under 0.002 mm per value; `shared/src/target.rs`'s tests hold the
//! posed positions of [`crate::pose::PoseMesh::vertex`] within 0.01 mm of the f32 document's over a sweep of g.

use glam::{Vec2, Vec3};
use serde::{Deserialize, Serialize};

use super::{Extrapolation, LashBinding, LidMarginLists, SparseRows, TargetModel, TargetRestMesh, TransferReport};
use crate::camera::ModelingCamera;
use crate::error::{FormatError, FormatErrorKind};
use crate::format::Quantized;
use crate::gaze::GAZE_LEN;
use crate::matrix::{Matrix, f32_bytes};
use crate::model::{EyeGeometry, ReducedModel};
use crate::target::VertexRole;

/// The rest mesh of the client form.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct ClientMesh {
    n_vertices: u32,
    /// Version 2: exact f32 (mm) as [`f32_planes`], the x, y and z columns; empty in version 3, which has
    /// `positions`.
    #[serde(with = "serde_bytes")]
    positions_mm: Vec<u8>,
    /// Version 3: the positions as [`FixedPositions`].
    #[serde(default)]
    positions: Option<FixedPositions>,
    /// x, y and z columns; renormalized when decoded.
    normals: Vec<Quantized>,
    /// u and v columns, or none.
    uvs: Vec<Quantized>,
    /// The indices as [`index_codes`].
    #[serde(with = "serde_bytes")]
    triangles: Vec<u8>,
    #[serde(with = "serde_bytes")]
    shell_triangles: Vec<u8>,
    file_to_head: [f32; 16],
}

/// f32 columns exactly, as bytes: column by column, each as four byte planes (every value's most
/// significant byte first, then the next, ...). Neighbouring values share sign, exponent and leading mantissa
/// bits, so the first planes compress well; the values are bit for bit those written.
mod f32_planes {
    /// `n_cols` columns of `n` values, `of(row, col)`.
    pub(super) fn encode(n: usize, n_cols: usize, of: impl Fn(usize, usize) -> f32) -> Vec<u8> {
        let mut out = Vec::with_capacity(4 * n * n_cols);
        for c in 0..n_cols {
            for b in 0..4 {
                out.extend((0..n).map(|i| of(i, c).to_be_bytes()[b]));
            }
        }
        out
    }

    /// The columns of `bytes`, or `None` when it is not `n_cols` columns of `n`.
    pub(super) fn decode(bytes: &[u8], n: usize, n_cols: usize) -> Option<Vec<Vec<f32>>> {
        if bytes.len() != 4 * n * n_cols {
            return None;
        }
        let plane = |c: usize, b: usize| &bytes[(4 * c + b) * n..(4 * c + b + 1) * n];
        let col = |c: usize| (0..n).map(|i| f32::from_be_bytes([0, 1, 2, 3].map(|b| plane(c, b)[i]))).collect();
        Some((0..n_cols).map(col).collect())
    }
}

/// Step (mm) of the fixed-point positions of version 3: 2^-10 mm, so a position is within 0.0005 mm of the
/// f32 it was made from (0.00085 mm in 3D), a twelfth of the client form's 0.01 mm bound.
const POSITION_STEP_MM: f32 = 1.0 / 1024.0;

/// Positions (version 3) as fixed-point codes: per column (x, y, z) `code = round((x - min) / step)`,
/// each code minus the one of the vertex before (mesh order keeps neighbours close, so most differences are a
/// few hundred steps), zigzag-coded (0, -1, 1, ... as 0, 1, 2, ...), as four byte planes per column, most
/// significant first (the upper planes are nearly all zero, which brotli removes). The vertices of
/// `exact_vertices` (the lid margins and the lash anchors: lashes are grown from the margins, which turns a
/// position's error into an error over a lash's length) then take their exact f32 from `exact_mm`
/// ([`f32_planes`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct FixedPositions {
    /// Per column, the value of code 0 (mm).
    min: [f32; 3],
    /// The value of one code step (mm), a power of two.
    step: f32,
    /// The zigzag-coded code differences, 3 columns of 4 byte planes.
    #[serde(with = "serde_bytes")]
    deltas: Vec<u8>,
    /// Vertices whose positions travel exactly, ascending.
    exact_vertices: Vec<u32>,
    /// Their x, y and z as [`f32_planes`].
    #[serde(with = "serde_bytes")]
    exact_mm: Vec<u8>,
}

impl FixedPositions {
    /// The positions of `n` vertices (`of(i)`), with `exact` travelling exactly.
    fn encode(n: usize, of: impl Fn(usize) -> Vec3, exact: &[u32]) -> FixedPositions {
        let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
        for i in 0..n {
            (lo, hi) = (lo.min(of(i)), hi.max(of(i)));
        }
        if n == 0 {
            (lo, hi) = (Vec3::ZERO, Vec3::ZERO);
        }
        // The step, doubled until every code difference fits 31 bits (a mesh 2,000 km across).
        let mut step = POSITION_STEP_MM;
        while ((hi - lo).max_element() / step) as f64 >= (1u64 << 30) as f64 {
            step *= 2.0;
        }
        let mut codes = vec![[0i64; 3]; n];
        for (i, c) in codes.iter_mut().enumerate() {
            let d = of(i) - lo;
            *c = [d.x, d.y, d.z].map(|v| (f64::from(v) / f64::from(step)).round() as i64);
        }
        let mut deltas = Vec::with_capacity(12 * n);
        for col in 0..3 {
            let mut prev = 0i64;
            let zigzag: Vec<u32> = codes
                .iter()
                .map(|c| {
                    let d = c[col] - prev;
                    prev = c[col];
                    ((d << 1) ^ (d >> 63)) as u32
                })
                .collect();
            for b in 0..4 {
                deltas.extend(zigzag.iter().map(|z| z.to_be_bytes()[b]));
            }
        }
        let exact_vertices: Vec<u32> = exact.to_vec();
        let exact_mm = f32_planes::encode(exact_vertices.len(), 3, |k, c| of(exact_vertices[k] as usize)[c]);
        FixedPositions { min: lo.to_array(), step, deltas, exact_vertices, exact_mm }
    }

    /// The positions of `n` vertices, or why they cannot be read.
    fn decode(&self, n: usize) -> Result<Vec<Vec3>, FormatError> {
        let shape =
            |what: String| FormatError::new(FormatErrorKind::Shape, format!("target field mesh.positions.{what}"));
        if !(self.step.is_finite() && self.step > 0.0 && self.min.iter().all(|v| v.is_finite())) {
            return Err(FormatError::new(
                FormatErrorKind::NonFinite,
                "target field mesh.positions: a non-finite or non-positive step or offset".to_string(),
            ));
        }
        if self.deltas.len() != 12 * n {
            return Err(shape(format!(
                "deltas: {} bytes, expected {} (3 columns of 4 planes)",
                self.deltas.len(),
                12 * n
            )));
        }
        let mut out = vec![Vec3::ZERO; n];
        for col in 0..3 {
            let plane = |b: usize| &self.deltas[(4 * col + b) * n..(4 * col + b + 1) * n];
            let mut code = 0i64;
            for (i, p) in out.iter_mut().enumerate() {
                let z = u32::from_be_bytes([0, 1, 2, 3].map(|b| plane(b)[i]));
                code += i64::from(z >> 1) ^ -i64::from(z & 1);
                p[col] = self.min[col] + code as f32 * self.step;
            }
        }
        let m = self.exact_vertices.len();
        let exact = f32_planes::decode(&self.exact_mm, m, 3)
            .ok_or_else(|| shape(format!("exact_mm: {} bytes for {m} vertices", self.exact_mm.len())))?;
        for (k, &v) in self.exact_vertices.iter().enumerate() {
            let p = out.get_mut(v as usize).ok_or_else(|| shape(format!("exact_vertices: vertex {v} of {n}")))?;
            *p = Vec3::new(exact[0][k], exact[1][k], exact[2][k]);
        }
        if out.iter().any(|p| !p.is_finite()) {
            return Err(FormatError::new(FormatErrorKind::NonFinite, "target field mesh.positions: non-finite value"));
        }
        Ok(out)
    }
}

/// Triangle indices as bytes: each index minus the one before it (the first minus 0), zigzag-coded (0, -1, 1,
/// -2, ... as 0, 1, 2, 3, ...), as an unsigned LEB128 varint. Neighbouring triangles share vertices, so most
/// deltas take one or two bytes, and brotli finds the rest.
mod index_codes {
    /// The bytes of `indices`.
    pub(super) fn encode(indices: &[u32]) -> Vec<u8> {
        let mut out = Vec::with_capacity(indices.len() * 2);
        let mut prev = 0i64;
        for &i in indices {
            let d = i64::from(i) - prev;
            prev = i64::from(i);
            let mut z = ((d << 1) ^ (d >> 63)) as u64;
            loop {
                let byte = (z & 0x7f) as u8;
                z >>= 7;
                if z == 0 {
                    out.push(byte);
                    break;
                }
                out.push(byte | 0x80);
            }
        }
        out
    }

    /// The indices of `bytes`, or what is wrong with them: a varint that runs off the end or past 35 bits,
    /// an index outside u32.
    pub(super) fn decode(bytes: &[u8]) -> Result<Vec<u32>, String> {
        let mut out = Vec::new();
        let (mut prev, mut z, mut shift) = (0i64, 0u64, 0u32);
        for (at, &b) in bytes.iter().enumerate() {
            if shift > 28 {
                return Err(format!("a varint longer than 5 bytes at byte {at}"));
            }
            z |= u64::from(b & 0x7f) << shift;
            shift += 7;
            if b & 0x80 == 0 {
                let d = (z >> 1) as i64 ^ -((z & 1) as i64);
                prev += d;
                let i = u32::try_from(prev).map_err(|_| format!("index {prev} out of range at byte {at}"))?;
                out.push(i);
                (z, shift) = (0, 0);
            }
        }
        if shift != 0 {
            return Err("the last varint runs off the end".to_string());
        }
        Ok(out)
    }
}

/// What the client reads of the extrapolation: per extrapolated vertex its blend, globe offset and globe.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct ClientExtrapolation {
    vertices: Vec<u32>,
    #[serde(with = "f32_bytes")]
    blend: Vec<f32>,
    #[serde(with = "f32_bytes")]
    globe_offset_mm: Vec<f32>,
    #[serde(with = "serde_bytes")]
    globe: Vec<u8>,
}

/// The client form's body.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(super) struct ClientTarget {
    name: String,
    subject_id: String,
    gaze_layout_version: u32,
    camera: ModelingCamera,
    mesh: ClientMesh,
    #[serde(with = "serde_bytes")]
    roles: Vec<u8>,
    /// Over the moving vertices, x and y: rest u~ minus the projection of the rest position.
    rest_u_residual: Vec<Quantized>,
    /// Over the moving vertices, x and y: u~0 minus rest u~.
    u0_from_rest: Vec<Quantized>,
    /// Per component of U~, its x and y columns over the moving vertices.
    basis: Vec<Quantized>,
    /// Over the moving vertices.
    depth_offset_mm: Quantized,
    w: Matrix,
    extrapolation: ClientExtrapolation,
    lashes: LashBinding,
    lid_margins: LidMarginLists,
    eyes: [EyeGeometry; 2],
    report: TransferReport,
}

/// Whether a vertex of `role` moves by u~ and so carries the model's per-vertex arrays.
fn moves(role: u8) -> bool {
    role == VertexRole::Covered as u8 || role == VertexRole::Extrapolated as u8
}

/// `stride` columns over `rows`, column `c` holding `of(row, c)`, quantized.
fn columns(stride: usize, rows: &[usize], of: impl Fn(usize, usize) -> f32) -> Vec<Quantized> {
    (0..stride).map(|c| Quantized::from_f32(&rows.iter().map(|&i| of(i, c)).collect::<Vec<_>>())).collect()
}

/// Where the transfer puts rest u~: the rest position projected by P.
fn camera_project(camera: &ModelingCamera, p: Vec3) -> Vec2 {
    camera.project(p).0
}

impl ClientTarget {
    /// The client form of a validated `t`, or why its numbers cannot be quantized (a range beyond f32).
    pub(super) fn from_target(t: &TargetModel) -> Result<ClientTarget, FormatError> {
        let n = t.n_vertices();
        let m = &t.mesh;
        let moving: Vec<usize> = (0..n).filter(|&i| moves(t.roles[i])).collect();
        let all: Vec<usize> = (0..n).collect();
        let mut exact: Vec<u32> = t.lid_margins.lids.iter().flatten().chain(&t.lashes.anchors).copied().collect();
        exact.sort_unstable();
        exact.dedup();
        let positions = FixedPositions::encode(n, |i| Vec3::from_slice(&m.positions_mm[3 * i..]), &exact);
        // Rest u~ travels as its residual against the projection of the exact position (all but zero); the
        // client adds it to the projection of the position it decodes, within 0.0005 mm of it, and u~0 travels
        // against that decoded rest u~, so u~0 itself is not moved by the positions' steps.
        let rest = |i: usize| camera_project(&t.camera, Vec3::from_slice(&m.positions_mm[3 * i..]));
        let rest_u_residual = columns(2, &moving, |i, c| t.rest_u[2 * i + c] - rest(i)[c]);
        let decoded = positions.decode(n)?;
        let residual = |c: usize| rest_u_residual[c].try_to_f32("rest_u_residual", moving.len());
        let (rx, ry) = (residual(0)?, residual(1)?);
        let mut decoded_rest = vec![Vec2::ZERO; n];
        for (j, &i) in moving.iter().enumerate() {
            decoded_rest[i] = camera_project(&t.camera, decoded[i]) + Vec2::new(rx[j], ry[j]);
        }
        let k = t.reduced.n_components();
        let basis = (0..k)
            .flat_map(|c| {
                let col = t.reduced.u.col(c);
                columns(2, &moving, move |i, xy| col[2 * i + xy])
            })
            .collect();
        let e = &t.extrapolation;
        Ok(ClientTarget {
            name: t.name.clone(),
            subject_id: t.subject_id.clone(),
            gaze_layout_version: t.gaze_layout_version,
            camera: t.camera,
            mesh: ClientMesh {
                n_vertices: m.n_vertices,
                positions_mm: Vec::new(),
                positions: Some(positions),
                normals: columns(3, &all, |i, c| m.normals[3 * i + c]),
                uvs: if m.uvs.is_empty() { Vec::new() } else { columns(2, &all, |i, c| m.uvs[2 * i + c]) },
                triangles: index_codes::encode(&m.triangles),
                shell_triangles: index_codes::encode(&m.shell_triangles),
                file_to_head: m.file_to_head,
            },
            roles: t.roles.clone(),
            rest_u_residual,
            u0_from_rest: columns(2, &moving, |i, c| t.reduced.u0[2 * i + c] - decoded_rest[i][c]),
            basis,
            depth_offset_mm: Quantized::from_f32(&moving.iter().map(|&i| t.depth_offset_mm[i]).collect::<Vec<_>>()),
            w: t.reduced.w.clone(),
            extrapolation: ClientExtrapolation {
                vertices: e.vertices.clone(),
                blend: e.blend.clone(),
                globe_offset_mm: e.globe_offset_mm.clone(),
                globe: e.globe.clone(),
            },
            lashes: t.lashes.clone(),
            lid_margins: t.lid_margins.clone(),
            eyes: t.eyes,
            report: t.report.clone(),
        })
    }

    /// The target this form stands for, with B empty and the extrapolation without neighbours (what the
    /// client does not read), or why the document is inconsistent. The caller validates the result.
    pub(super) fn try_into_target(self) -> Result<TargetModel, FormatError> {
        let shape = |what: String| FormatError::new(FormatErrorKind::Shape, format!("target field {what}"));
        let n = self.mesh.n_vertices as usize;
        let m = &self.mesh;
        if self.roles.len() != n {
            return Err(shape(format!("roles: {} values for {n} vertices", self.roles.len())));
        }
        let k = self.w.n_rows();
        if k == 0 || k > GAZE_LEN {
            return Err(shape(format!("w: {k} components, expected 1 to {GAZE_LEN}")));
        }
        let counts = [
            ("mesh.normals", m.normals.len(), 3),
            ("mesh.uvs", m.uvs.len(), if m.uvs.is_empty() { 0 } else { 2 }),
            ("rest_u_residual", self.rest_u_residual.len(), 2),
            ("u0_from_rest", self.u0_from_rest.len(), 2),
            ("basis", self.basis.len(), 2 * k),
        ];
        for (what, got, expect) in counts {
            if got != expect {
                return Err(shape(format!("{what}: {got} columns, expected {expect}")));
            }
        }
        let moving: Vec<usize> = (0..n).filter(|&i| moves(self.roles[i])).collect();
        let n_moving = moving.len();
        let read = |what: &str, cols: &[Quantized], len: usize| -> Result<Vec<Vec<f32>>, FormatError> {
            cols.iter().enumerate().map(|(c, q)| q.try_to_f32(&format!("target field {what}[{c}]"), len)).collect()
        };
        let positions: Vec<Vec<f32>> = match &m.positions {
            Some(fixed) => {
                let p = fixed.decode(n)?;
                (0..3).map(|c| p.iter().map(|v| v[c]).collect()).collect()
            }
            None => f32_planes::decode(&m.positions_mm, n, 3).ok_or_else(|| {
                shape(format!(
                    "mesh.positions_mm: {} bytes, expected {} (3 columns of 4-byte values)",
                    m.positions_mm.len(),
                    12 * n
                ))
            })?,
        };
        if positions.iter().flatten().any(|x| !x.is_finite()) {
            return Err(FormatError::new(
                FormatErrorKind::NonFinite,
                "target field mesh.positions_mm: non-finite value".to_string(),
            ));
        }
        let normals = read("mesh.normals", &m.normals, n)?;
        let uvs = read("mesh.uvs", &m.uvs, n)?;
        let residual = read("rest_u_residual", &self.rest_u_residual, n_moving)?;
        let from_rest = read("u0_from_rest", &self.u0_from_rest, n_moving)?;
        let basis = read("basis", &self.basis, n_moving)?;
        let offsets = self.depth_offset_mm.try_to_f32("target field depth_offset_mm", n_moving)?;

        let positions_mm: Vec<f32> = (0..n).flat_map(|i| [positions[0][i], positions[1][i], positions[2][i]]).collect();
        let indices = |what: &str, bytes: &[u8]| {
            index_codes::decode(bytes)
                .map_err(|e| FormatError::new(FormatErrorKind::Malformed, format!("target field mesh.{what}: {e}")))
        };
        let triangles = indices("triangles", &m.triangles)?;
        let shell_triangles = indices("shell_triangles", &m.shell_triangles)?;
        let normals: Vec<f32> = (0..n)
            .flat_map(|i| Vec3::new(normals[0][i], normals[1][i], normals[2][i]).normalize_or(Vec3::Z).to_array())
            .collect();
        let uvs: Vec<f32> =
            if uvs.is_empty() { Vec::new() } else { (0..n).flat_map(|i| [uvs[0][i], uvs[1][i]]).collect() };
        let mut rest_u: Vec<f32> = (0..n)
            .map(|i| camera_project(&self.camera, Vec3::from_slice(&positions_mm[3 * i..])))
            .flat_map(|u| u.to_array())
            .collect();
        let mut u0 = rest_u.clone();
        let mut u = Matrix::zeros(2 * n, k);
        let mut depth_offset_mm = vec![0.0; n];
        for (j, &i) in moving.iter().enumerate() {
            for xy in 0..2 {
                rest_u[2 * i + xy] += residual[xy][j];
                u0[2 * i + xy] = rest_u[2 * i + xy] + from_rest[xy][j];
                for c in 0..k {
                    u.data[c * 2 * n + 2 * i + xy] = basis[2 * c + xy][j];
                }
            }
            depth_offset_mm[i] = offsets[j];
        }
        let e = self.extrapolation;
        Ok(TargetModel {
            name: self.name,
            subject_id: self.subject_id,
            gaze_layout_version: self.gaze_layout_version,
            camera: self.camera,
            mesh: TargetRestMesh {
                n_vertices: self.mesh.n_vertices,
                positions_mm,
                normals,
                uvs,
                triangles,
                shell_triangles,
                file_to_head: self.mesh.file_to_head,
            },
            roles: self.roles,
            rest_u,
            depth_offset_mm,
            reduced: ReducedModel { u0, u, w: self.w },
            binding: SparseRows { row_start: vec![0; n + 1], cols: Vec::new(), weights: Vec::new() },
            extrapolation: Extrapolation {
                n_neighbors: 0,
                vertices: e.vertices,
                neighbors: Vec::new(),
                weights: Vec::new(),
                blend: e.blend,
                globe_offset_mm: e.globe_offset_mm,
                globe: e.globe,
            },
            lashes: self.lashes,
            lid_margins: self.lid_margins,
            eyes: self.eyes,
            report: self.report,
        })
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;

    /// Broken copies of `good`, each with the kind of error and a part of the message it must give.
    pub(crate) fn corruptions(good: &ClientTarget) -> Vec<(&'static str, FormatErrorKind, ClientTarget)> {
        let mut out = Vec::new();
        let mut b = good.clone();
        b.basis.pop();
        out.push(("basis: 5 columns", FormatErrorKind::Shape, b));
        let mut b = good.clone();
        b.depth_offset_mm.planes.truncate(4);
        out.push(("depth_offset_mm: 4 code bytes", FormatErrorKind::Shape, b));
        let mut b = good.clone();
        b.mesh.normals[1].step = f32::NAN;
        out.push(("mesh.normals[1]", FormatErrorKind::NonFinite, b));
        let mut b = good.clone();
        b.roles.pop();
        out.push(("roles", FormatErrorKind::Shape, b));
        let fixed = |f: &dyn Fn(&mut FixedPositions)| {
            let mut b = good.clone();
            f(b.mesh.positions.as_mut().expect("version 3 has fixed positions"));
            b
        };
        out.push(("mesh.positions.deltas: ", FormatErrorKind::Shape, fixed(&|p| _ = p.deltas.pop())));
        out.push(("mesh.positions: a non-finite", FormatErrorKind::NonFinite, fixed(&|p| p.step = f32::NAN)));
        out.push((
            "exact_vertices: vertex 4000000000",
            FormatErrorKind::Shape,
            fixed(&|p| p.exact_vertices[0] = 4e9 as u32),
        ));
        out.push(("mesh.positions.exact_mm", FormatErrorKind::Shape, fixed(&|p| _ = p.exact_mm.pop())));
        let mut b = good.clone();
        b.mesh.positions = None;
        out.push(("mesh.positions_mm: 0 bytes", FormatErrorKind::Shape, b));
        let mut b = with_f32_positions(good.clone(), &good.clone().try_into_target().expect("good"));
        b.mesh.positions_mm = {
            // The first x as +inf: its four bytes sit one plane apart.
            let n = good.mesh.n_vertices as usize;
            let mut p = b.mesh.positions_mm.clone();
            for (k, byte) in f32::INFINITY.to_be_bytes().into_iter().enumerate() {
                p[k * n] = byte;
            }
            p
        };
        out.push(("mesh.positions_mm: non-finite", FormatErrorKind::NonFinite, b));
        let mut b = good.clone();
        b.mesh.triangles.push(0x80);
        out.push(("mesh.triangles: the last varint runs off the end", FormatErrorKind::Malformed, b));
        let mut b = good.clone();
        b.mesh.triangles = vec![0xff; 6];
        out.push(("mesh.triangles: a varint longer than 5 bytes", FormatErrorKind::Malformed, b));
        let mut b = good.clone();
        b.mesh.triangles = vec![1];
        out.push(("mesh.triangles: index -1 out of range", FormatErrorKind::Malformed, b));
        let mut b = good.clone();
        b.extrapolation.globe.push(0);
        out.push(("extrapolation", FormatErrorKind::Shape, b));
        let mut b = good.clone();
        b.mesh.triangles = index_codes::encode(&[0, 1, 1 << 30]);
        out.push(("mesh.triangles", FormatErrorKind::OutOfRange, b));
        out
    }

    /// `form` as version 2 wrote it: `target`'s positions as exact f32 planes, rest u~ against them.
    pub(crate) fn with_f32_positions(mut form: ClientTarget, target: &TargetModel) -> ClientTarget {
        let n = target.n_vertices();
        let p = &target.mesh.positions_mm;
        form.mesh.positions = None;
        form.mesh.positions_mm = f32_planes::encode(n, 3, |i, c| p[3 * i + c]);
        let moving: Vec<usize> = (0..n).filter(|&i| moves(target.roles[i])).collect();
        let rest = |i: usize| camera_project(&target.camera, Vec3::from_slice(&p[3 * i..]));
        form.rest_u_residual = columns(2, &moving, |i, c| target.rest_u[2 * i + c] - rest(i)[c]);
        form
    }

    #[test]
    fn fixed_positions_round_trip_within_half_a_step_and_keep_the_exact_ones() {
        let p: Vec<Vec3> =
            (0..50).map(|i| Vec3::new(i as f32 * 0.37 - 9.0, (i * i) as f32 * 0.013, -80.123 + i as f32)).collect();
        let f = FixedPositions::encode(p.len(), |i| p[i], &[3, 17]);
        let q = f.decode(p.len()).unwrap();
        for (a, b) in p.iter().zip(&q) {
            assert!(a.abs_diff_eq(*b, 0.5 / 1024.0 + 1e-5), "{a} vs {b}");
        }
        assert_eq!((q[3], q[17]), (p[3], p[17]));
    }

    #[test]
    fn index_codes_round_trip() {
        let indices = [0, 5, 3, 3, u32::MAX, 0, 1 << 20, 17];
        assert_eq!(index_codes::decode(&index_codes::encode(&indices)).unwrap(), indices);
        assert_eq!(index_codes::encode(&[0, 1, 0]), vec![0, 2, 1]);
        let cols = f32_planes::decode(&f32_planes::encode(3, 2, |i, c| (i * 10 + c) as f32 - 0.5), 3, 2).unwrap();
        assert_eq!(cols, vec![vec![-0.5, 9.5, 19.5], vec![0.5, 10.5, 20.5]]);
    }
}
