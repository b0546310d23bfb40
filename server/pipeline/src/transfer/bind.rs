//! Binding: the registration of the eye region onto the subject's skin (non-rigid ICP) and the snap of each
//! registered vertex to a subject triangle, whose barycentric weights are its row of B. Lid-margin vertices are
//! bound margin to margin.

use glam::{Vec2, Vec3};

use gazeskin_shared::model::SubjectModel;
use gazeskin_shared::target::{SparseRows, VertexRole};

use super::analysis::MeshAnalysis;
use super::landmarks::LidMargins;
use super::region::Region;
use super::subject::subject_lid_margins;
use super::{TransferConfig, TransferError, TransferErrorKind, err};
use crate::geometry::boundary_loops;
use crate::nicp::{Landmark, NicpErrorKind, Surface, SurfaceIndex, register};
use crate::progress::Progress;

/// The subject's skin as the registration's template.
pub(crate) struct SubjectSkin {
    /// Its triangles.
    pub triangles: Vec<[u32; 3]>,
    /// Closest-point queries on it.
    pub index: SurfaceIndex,
    /// Per subject vertex, whether it lies on a lid margin (the fissure loop around an eye).
    pub on_margin: Vec<bool>,
}

impl SubjectSkin {
    /// The template of `subject`'s rest skin.
    pub(crate) fn of(subject: &SubjectModel) -> Result<SubjectSkin, TransferError> {
        let positions: Vec<Vec3> = subject.skin.rest_x_mm.chunks_exact(3).map(Vec3::from_slice).collect();
        let triangles: Vec<[u32; 3]> = subject.skin.triangles.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect();
        let surface = Surface { positions, triangles: triangles.clone() };
        let index = SurfaceIndex::new(&surface).map_err(|e| err(TransferErrorKind::BadSubject, e.message))?;
        let mut on_margin = vec![false; subject.n_vertices()];
        for f in crate::fit::closure::fissures(subject).iter().flatten() {
            for &v in f.upper.iter().chain(&f.lower) {
                on_margin[v as usize] = true;
            }
        }
        Ok(SubjectSkin { triangles, index, on_margin })
    }

    /// Whether a closest point on triangle `t`'s boundary edge lies on a lid margin rather than on the outer
    /// border of the subject's skin.
    fn margin_triangle(&self, t: u32) -> bool {
        self.triangles[t as usize].iter().any(|&v| self.on_margin[v as usize])
    }
}

/// The target corners in the camera plane in the order the margin stages use: [left inner, left outer, right
/// inner, right outer], from corner vertices [left outer, left inner, right inner, right outer].
pub(crate) fn inner_outer(corners: [u32; 4], tu: &dyn Fn(u32) -> Vec2) -> [Vec2; 4] {
    [tu(corners[1]), tu(corners[0]), tu(corners[2]), tu(corners[3])]
}

/// A point on an edge of the subject's lid margin: `(1 - f) a + f b`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct MarginPoint {
    /// The edge's subject vertices.
    pub a: u32,
    /// See `a`.
    pub b: u32,
    /// The fraction of the way from `a` to `b`.
    pub f: f32,
}

/// A target lid-margin vertex and where it binds on the subject's margin.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct MarginPin {
    /// The target vertex.
    pub vertex: u32,
    /// Its place on the subject's margin.
    pub at: MarginPoint,
}

/// Per vertex, where a lid-margin vertex of the target binds on the subject's margin (see
/// [`margin_bindings`]); `None` for every other vertex, the corners, and vertices outside the region.
pub(crate) fn margin_pins(
    subject: &SubjectModel,
    margins: Option<&LidMargins>,
    corners: Option<[u32; 4]>,
    region: &Region,
    tu: &dyn Fn(u32) -> Vec2,
) -> Result<Vec<Option<MarginPoint>>, TransferError> {
    let mut pins: Vec<Option<MarginPoint>> = vec![None; region.active.len()];
    let (Some(m), Some(cv)) = (margins, corners) else { return Ok(pins) };
    for pin in margin_bindings(subject, m, inner_outer(cv, tu), tu)? {
        let slot = &mut pins[pin.vertex as usize];
        if region.active[pin.vertex as usize] && !cv.contains(&pin.vertex) && slot.is_none() {
            *slot = Some(pin.at);
        }
    }
    Ok(pins)
}

/// Registers the eye region of the aligned mesh onto the subject's skin: the registered positions. The eye
/// corners in the region are landmarks onto the subject's (`subject_corners`).
pub(crate) fn register_region(
    aligned: &[Vec3],
    triangles: &[[u32; 3]],
    region: &Region,
    skin: &SubjectSkin,
    corners: Option<([u32; 4], [Vec3; 4])>,
    config: &TransferConfig,
    progress: &Progress,
) -> Result<Vec<Vec3>, TransferError> {
    let landmarks: Vec<Landmark> = match corners {
        Some((c, targets)) => c
            .iter()
            .zip(targets)
            .filter(|(v, _)| region.active[**v as usize])
            .map(|(&vertex, target)| Landmark { vertex, target })
            .collect(),
        None => Vec::new(),
    };
    let (registered, stats) =
        register(aligned, triangles, &region.active, &skin.index, &landmarks, &config.nicp, progress).map_err(|e| {
            match e.kind {
                NicpErrorKind::Cancelled => super::cancelled(),
                _ => err(TransferErrorKind::RegistrationFailed, format!("registration failed: {}", e.message)),
            }
        })?;
    tracing::debug!(?stats, "registration");
    Ok(registered)
}

/// B and the roles it gives: the registered vertices on the subject's skin, and the margin vertices.
#[derive(Clone, Debug)]
pub(crate) struct Binding {
    /// Per vertex: covered by B, on a globe, or still (extrapolation comes later).
    pub roles: Vec<VertexRole>,
    /// B: per target vertex, the subject vertices and weights it follows.
    pub b: SparseRows,
    /// Covered vertices.
    pub n_covered: usize,
    /// Mean distance of the snapped (not margin-bound) vertices from the subject's skin (mm).
    pub registration_mean_mm: f32,
    /// Their largest distance (mm).
    pub registration_max_mm: f32,
}

/// Snaps each registered vertex of the region within `config.cover_distance_mm` of the subject's skin to its
/// closest subject triangle, and each margin vertex to where `pins` binds it: the rows of B. A vertex whose
/// closest point is on the subject's outer border is left to the extrapolation (skin beyond the subject's
/// lands there); one whose closest point is on a lid margin of the subject is the target's lid margin and is
/// bound there, so a target whose margins nobody listed still closes its lids (unbound, those vertices lagged
/// behind their bound neighbours: a saw-toothed slit). Eyeball vertices get their globe's role.
pub(crate) fn snap(
    registered: &[Vec3],
    region: &Region,
    analysis: &MeshAnalysis,
    skin: &SubjectSkin,
    pins: &[Option<MarginPoint>],
    config: &TransferConfig,
) -> Result<Binding, TransferError> {
    let n = registered.len();
    let mut roles = vec![VertexRole::Still; n];
    let mut b = SparseRows { row_start: Vec::with_capacity(n + 1), cols: Vec::new(), weights: Vec::new() };
    let (mut reg_sum, mut reg_max, mut n_covered, mut n_snapped) = (0.0f64, 0.0f32, 0usize, 0usize);
    b.row_start.push(0u32);
    for i in 0..n {
        if region.active[i] {
            let c = skin.index.closest(registered[i]);
            let on_skin = !c.on_boundary || skin.margin_triangle(c.triangle);
            if let Some(at) = pins[i] {
                // Exactly on the subject's margin edge: the lid margins of both move as one.
                b.cols.extend([at.a, at.b]);
                b.weights.extend([1.0 - at.f, at.f]);
                roles[i] = VertexRole::Covered;
                n_covered += 1;
            } else if on_skin && c.distance <= config.cover_distance_mm {
                for (&v, &w) in skin.triangles[c.triangle as usize].iter().zip(&c.barycentric) {
                    b.cols.push(v);
                    b.weights.push(w);
                }
                roles[i] = VertexRole::Covered;
                n_covered += 1;
                // The registration error is the snapped vertices'; a bound margin vertex may lie off the skin.
                reg_sum += c.distance as f64;
                reg_max = reg_max.max(c.distance);
                n_snapped += 1;
            }
        }
        b.row_start.push(b.cols.len() as u32);
    }
    for (k, list) in analysis.eyeball_vertices.iter().enumerate() {
        for &v in list {
            roles[v as usize] = MeshAnalysis::globe_role(k);
        }
    }
    if n_covered == 0 {
        return Err(err(
            TransferErrorKind::RegistrationFailed,
            "no vertex of the mesh registered onto the subject's skin; check the landmarks".to_string(),
        ));
    }
    Ok(Binding {
        roles,
        b,
        n_covered,
        registration_mean_mm: (reg_sum / n_snapped.max(1) as f64) as f32,
        registration_max_mm: reg_max,
    })
}

/// Where the target's lid margin vertices bind on the subject (`margins`; `inner_outer` = the target's
/// corners [left inner, left outer, right inner, right outer] in u, `tu` a vertex's rest u): each goes to the
/// point of the subject's skin boundary nearest, in u, to the subject's margin at the same fraction of the way
/// from the inner corner to the outer one (the margin curves at neutral gaze).
pub(crate) fn margin_bindings(
    subject: &SubjectModel,
    margins: &LidMargins,
    inner_outer: [Vec2; 4],
    tu: &dyn Fn(u32) -> Vec2,
) -> Result<Vec<MarginPin>, TransferError> {
    let curves = subject_lid_margins(subject)?;
    let skin = &subject.skin;
    let n_s = skin.rest_u.len() / 2;
    let su = |v: u32| Vec2::new(skin.rest_u[2 * v as usize], skin.rest_u[2 * v as usize + 1]);
    let tris: Vec<[u32; 3]> = skin.triangles.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect();
    let edges: Vec<(u32, u32)> = boundary_loops(n_s, &tris)
        .iter()
        .flat_map(|l| (0..l.len()).map(move |i| (l[i], l[(i + 1) % l.len()])))
        .collect();
    let mut out = Vec::new();
    for (lid, (_, _, list)) in margins.lists().iter().enumerate() {
        let eye = lid / 2;
        let (a, b) = (inner_outer[2 * eye], inner_outer[2 * eye + 1]);
        let curve = &curves[lid];
        let (c0, c1) = (curve[0], curve[curve.len() - 1]);
        for &v in *list {
            let t = ((tu(v) - a).dot(b - a) / (b - a).length_squared().max(1e-6)).clamp(0.0, 1.0);
            // The subject's margin point at t (along its own corners' axis), then the boundary point nearest it.
            let param = |x: Vec2| (x - c0).dot(c1 - c0) / (c1 - c0).length_squared().max(1e-6);
            let on_curve = curve.windows(2).find_map(|w| {
                let (p0, p1) = (param(w[0]), param(w[1]));
                let (lo, hi) = (p0.min(p1), p0.max(p1));
                (lo <= t && t <= hi).then(|| w[0].lerp(w[1], if hi - lo > 1e-6 { (t - p0) / (p1 - p0) } else { 0.0 }))
            });
            let Some(q) = on_curve else { continue };
            let best = edges
                .iter()
                .map(|&(i, j)| {
                    let (pi, pj) = (su(i), su(j));
                    let ab = pj - pi;
                    let f = ((q - pi).dot(ab) / ab.length_squared().max(1e-9)).clamp(0.0, 1.0);
                    ((pi + f * ab).distance(q), MarginPoint { a: i, b: j, f })
                })
                .min_by(|x, y| x.0.total_cmp(&y.0));
            if let Some((_, at)) = best {
                out.push(MarginPin { vertex: v, at });
            }
        }
    }
    Ok(out)
}
