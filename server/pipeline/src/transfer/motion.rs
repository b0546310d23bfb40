//! Motion: how each target vertex moves. Globes (the mesh's own eyeballs, else the subject's), the movement
//! extrapolation of vertices near the covered skin, and the target's reduced model U~ (rows of B U for covered
//! vertices, the extrapolation's blend for the others), scaled to the target's own eye opening when its lid
//! margins are known.

use glam::{Vec2, Vec3};
use kiddo::{ImmutableKdTree, SquaredEuclidean};

use gazeskin_shared::model::{EyeGeometry, SubjectModel};
use gazeskin_shared::target::{Extrapolation, SparseRows, VertexRole};
use gazeskin_shared::{GlobeShape, Matrix, ModelingCamera};

use super::align::Alignment;
use super::analysis::MeshAnalysis;
use super::bind::inner_outer;
use super::landmarks::LidMargins;
use super::subject::{neutral_gaze, subject_lid_margins};
use super::{TransferConfig, TransferError, TransferErrorKind, err};
use crate::geometry::{CellGrid, PlaneTriangle, smoothstep};

/// The target's globes: its own eyeballs (moved by the alignment; a globe of the adult shape scaled to each
/// fitted radius) when it has them, else the subject's. With the name the report gives the choice.
pub(crate) fn target_globes(
    subject: &SubjectModel,
    analysis: &MeshAnalysis,
    alignment: &Alignment,
) -> ([EyeGeometry; 2], &'static str) {
    let Some(e) = &analysis.eyeballs else { return (subject.eyes, "subject") };
    let g = |k: usize| {
        let r = e[k].radius_mm * alignment.scale;
        let f = r / GlobeShape::ADULT.sclera_radius_mm;
        EyeGeometry {
            center_mm: alignment.file_to_head.transform_point3(e[k].center_mm).to_array(),
            globe: GlobeShape {
                sclera_radius_mm: r,
                cornea_radius_mm: GlobeShape::ADULT.cornea_radius_mm * f,
                limbus_radius_mm: GlobeShape::ADULT.limbus_radius_mm * f,
            },
            closed_plane_y_mm: subject.eyes[k].closed_plane_y_mm,
        }
    };
    ([g(0), g(1)], "mesh eyeballs")
}

/// How far (mm) a generated globe stays behind the skin around it.
const SEAT_CLEARANCE_MM: f32 = 0.5;

/// Largest factor by which [`seat_globes`] scales a generated globe to fill its fissure.
const MAX_GLOBE_SCALE: f32 = 1.45;

/// Seats generated globes (the subject's, for a mesh without eyeballs whose lid margins are known) in the
/// target's fissures: each grows
/// (by at most [`MAX_GLOBE_SCALE`]) until its silhouette covers its fissure's rim (`rims`: the corner and
/// margin vertices of each eye, left first) with [`SEAT_CLEARANCE_MM`] to spare, so no gap opens between globe
/// and corner, then moves back along -Z until every skin vertex in front of its silhouette (`skin`; the lid
/// margins included) lies at least [`SEAT_CLEARANCE_MM`] in front of its surface. The subject's globes, placed
/// by the alignment alone, stood out through a flatter face (MediaPipe's eye region lies behind the subject's
/// corneas). Returns how far each moved.
pub(crate) fn seat_globes(eyes: &mut [EyeGeometry; 2], aligned: &[Vec3], skin: &[bool], rims: [&[u32]; 2]) -> [f32; 2] {
    let mut moved = [0.0f32; 2];
    for (k, eye) in eyes.iter_mut().enumerate() {
        // Centred behind its fissure: the middle of the rim's extent in x and y.
        let (lo, hi) =
            rims[k].iter().fold((Vec2::splat(f32::INFINITY), Vec2::splat(f32::NEG_INFINITY)), |(lo, hi), &v| {
                (lo.min(aligned[v as usize].truncate()), hi.max(aligned[v as usize].truncate()))
            });
        if lo.x <= hi.x {
            let mid = 0.5 * (lo + hi);
            (eye.center_mm[0], eye.center_mm[1]) = (mid.x, mid.y);
        }
        let c = Vec3::from(eye.center_mm);
        let reach =
            rims[k].iter().map(|&v| (aligned[v as usize].truncate() - c.truncate()).length()).fold(0.0, f32::max);
        let f = ((reach + SEAT_CLEARANCE_MM) / eye.globe.sclera_radius_mm).clamp(1.0, MAX_GLOBE_SCALE);
        eye.globe = GlobeShape {
            sclera_radius_mm: eye.globe.sclera_radius_mm * f,
            cornea_radius_mm: eye.globe.cornea_radius_mm * f,
            limbus_radius_mm: eye.globe.limbus_radius_mm * f,
        };
        let r = eye.globe.sclera_radius_mm;
        let shift = aligned
            .iter()
            .zip(skin)
            .filter(|(p, s)| **s && p.z > c.z)
            .filter_map(|(p, _)| {
                let rho = (p.truncate() - c.truncate()).length();
                // The front of the globe (sclera sphere and corneal cap) at this distance from its axis.
                (rho < r).then(|| {
                    let angle = (rho / r).asin();
                    c.z + eye.globe.radius_mm_at(angle) * angle.cos() + SEAT_CLEARANCE_MM - p.z
                })
            })
            .fold(0.0f32, f32::max);
        eye.center_mm[2] -= shift;
        moved[k] = shift;
    }
    moved
}

/// How far (mm) behind the front-most skin at its place a skin vertex still counts as seen from the front: the
/// lid turns steeply at its margin, so a margin vertex can lie a little behind its neighbours' triangles at the
/// centre of its cell, while skin folding into a socket behind the lids lies millimetres behind them.
const SEEN_DEPTH_MM: f32 = 1.0;

/// Of the `skin` vertices (head frame, `aligned`), those seen from the front (looking down -Z) over each
/// globe's silhouette, or lying outside every silhouette: skin hidden behind the lids (a socket the skin folds
/// into, as ICT-FaceKit's face does behind its eyes) neither hides a globe nor pushes it back.
pub(crate) fn seen_from_front(
    eyes: &[EyeGeometry; 2],
    aligned: &[Vec3],
    triangles: &[[u32; 3]],
    skin: &[bool],
) -> Vec<bool> {
    let mut seen = skin.to_vec();
    for eye in eyes {
        let c = Vec2::new(eye.center_mm[0], eye.center_mm[1]);
        let half = Vec2::splat(MAX_GLOBE_SCALE * eye.globe.sclera_radius_mm + 1.0);
        let grid = CellGrid::with_cell_size(c - half, c + half, 0.25, 512);
        let mut front = vec![f32::NEG_INFINITY; grid.width * grid.height];
        for t in triangles.iter().filter(|t| t.iter().all(|&v| skin[v as usize])) {
            let tri = t.map(|v| (aligned[v as usize].truncate(), aligned[v as usize].z));
            if let Some(tri) = PlaneTriangle::new(tri) {
                grid.rasterize(&tri, 1e-4, |k, z| front[k] = front[k].max(z));
            }
        }
        for (v, p) in aligned.iter().enumerate() {
            if let Some(k) = grid.cell_of(p.truncate())
                && skin[v]
            {
                seen[v] &= p.z >= front[k] - SEEN_DEPTH_MM;
            }
        }
    }
    seen
}

/// The movement extrapolation (paper section 5): every still vertex within `config.blend_mm` of covered skin
/// follows its `config.n_neighbors` nearest covered vertices with inverse-distance weights, blended to zero
/// toward the still head, and keeps its radial offset o from the nearer globe. Marks them extrapolated in
/// `roles`.
pub(crate) fn extrapolate(
    aligned: &[Vec3],
    roles: &mut [VertexRole],
    eyes: &[EyeGeometry; 2],
    config: &TransferConfig,
) -> Result<Extrapolation, TransferError> {
    let covered: Vec<u32> = (0..aligned.len() as u32).filter(|&i| roles[i as usize] == VertexRole::Covered).collect();
    let covered_points: Vec<[f32; 3]> = covered.iter().map(|&v| aligned[v as usize].to_array()).collect();
    let tree = ImmutableKdTree::<f32, 3>::new_from_slice(&covered_points)
        .map_err(|e| err(TransferErrorKind::Internal, format!("kd-tree of covered vertices: {e:?}")))?;
    let k_nn = config.n_neighbors.max(1).min(covered.len());
    let k_nz = std::num::NonZeroUsize::new(k_nn).unwrap_or(std::num::NonZeroUsize::MIN);
    let mut ex = Extrapolation::empty(k_nn as u32);
    for (i, &p) in aligned.iter().enumerate() {
        if roles[i] != VertexRole::Still {
            continue;
        }
        let nn = tree.query(&p.to_array()).nearest_n::<SquaredEuclidean<f32>>(k_nz).execute();
        let d_min = nn.first().map(|x| x.distance.sqrt()).unwrap_or(f32::INFINITY);
        if d_min >= config.blend_mm {
            continue;
        }
        let inv: Vec<f32> = nn.iter().map(|x| 1.0 / x.distance.sqrt().max(1e-3)).collect();
        let total: f32 = inv.iter().sum();
        ex.vertices.push(i as u32);
        for (x, w) in nn.iter().zip(&inv) {
            ex.neighbors.push(covered[x.item as usize]);
            ex.weights.push(w / total);
        }
        ex.blend.push(1.0 - smoothstep(0.0, 1.0, d_min / config.blend_mm));
        let (offset, globe) = globe_offset(p, eyes);
        ex.globe_offset_mm.push(offset);
        ex.globe.push(globe);
        roles[i] = VertexRole::Extrapolated;
    }
    Ok(ex)
}

/// A point's radial distance o (mm) from the surface of the nearer globe, and which globe (0 left, 1 right).
fn globe_offset(p: Vec3, eyes: &[EyeGeometry; 2]) -> (f32, u8) {
    let centre = |k: usize| Vec3::from_array(eyes[k].center_mm);
    let k = if p.distance(centre(0)) <= p.distance(centre(1)) { 0 } else { 1 };
    let c = centre(k);
    let dir = (p - c).normalize_or(Vec3::Z);
    let r = eyes[k].globe.radius_mm_at(dir.z.clamp(-1.0, 1.0).acos());
    (p.distance(c) - r, k as u8)
}

/// The target's U~ (2 rows per vertex, a column per reduced component): B U for covered vertices, then for
/// each extrapolated vertex the blended, weighted mean of its neighbours' rows. Other rows are zero.
pub(crate) fn reduced_rows(subject: &SubjectModel, n: usize, b: &SparseRows, ex: &Extrapolation) -> Matrix {
    let k = subject.reduced.n_components();
    let u_sub = &subject.reduced.u;
    let mut u_t = Matrix::zeros(2 * n, k);
    for i in 0..n {
        let (a, z) = (b.row_start[i] as usize, b.row_start[i + 1] as usize);
        for c in 0..k {
            let (mut x, mut y) = (0.0f32, 0.0f32);
            for e in a..z {
                let j = b.cols[e] as usize;
                x += b.weights[e] * u_sub.get(2 * j, c);
                y += b.weights[e] * u_sub.get(2 * j + 1, c);
            }
            u_t.set(2 * i, c, x);
            u_t.set(2 * i + 1, c, y);
        }
    }
    let k_nn = ex.n_neighbors as usize;
    for (m, &v) in ex.vertices.iter().enumerate() {
        let v = v as usize;
        for c in 0..k {
            let (mut x, mut y) = (0.0f32, 0.0f32);
            for q in 0..k_nn {
                let nb = ex.neighbors[m * k_nn + q] as usize;
                let w = ex.weights[m * k_nn + q] * ex.blend[m];
                x += w * u_t.get(2 * nb, c);
                y += w * u_t.get(2 * nb + 1, c);
            }
            u_t.set(2 * v, c, x);
            u_t.set(2 * v + 1, c, y);
        }
    }
    u_t
}

/// Scales the moving rows of U~ to the target's own eye opening ([`aperture_scale`]): the subject's
/// displacements close the subject's opening, so on a narrower eye they would carry the lids past each other
/// and on a wider one leave it open.
pub(crate) fn scale_to_opening(
    u_t: &mut Matrix,
    subject: &SubjectModel,
    margins: &LidMargins,
    corners: [u32; 4],
    rest_u: &dyn Fn(u32) -> Vec2,
    roles: &[VertexRole],
) -> Result<(), TransferError> {
    let curves = subject_lid_margins(subject)?;
    let scale = aperture_scale(margins, inner_outer(corners, rest_u), rest_u, &curves);
    for (i, role) in roles.iter().enumerate() {
        if matches!(role, VertexRole::Covered | VertexRole::Extrapolated) {
            let f = scale(rest_u(i as u32));
            for r in [2 * i, 2 * i + 1] {
                for c in 0..u_t.n_cols() {
                    u_t.set(r, c, u_t.get(r, c) * f);
                }
            }
        }
    }
    Ok(())
}

/// The reduced weights of the subject's neutral gaze, e_rest = W g_rest.
pub(crate) fn rest_weights(subject: &SubjectModel) -> Result<Vec<f32>, TransferError> {
    let mut e_rest = vec![0.0f32; subject.reduced.n_components()];
    subject
        .reduced_evaluator()
        .weights_into(&neutral_gaze(subject), &mut e_rest)
        .map_err(|e| err(TransferErrorKind::BadSubject, e.to_string()))?;
    Ok(e_rest)
}

/// u~0 such that the target sits at its rest positions at the neutral gaze: `rest_u - U~ e_rest`.
pub(crate) fn rest_offset(rest_u: &[f32], u_t: &Matrix, e_rest: &[f32]) -> Vec<f32> {
    (0..rest_u.len()).map(|r| rest_u[r] - (0..e_rest.len()).map(|c| u_t.get(r, c) * e_rest[c]).sum::<f32>()).collect()
}

/// The rest positions of the aligned mesh in the modeling-camera plane, two per vertex.
pub(crate) fn project_rest(camera: &ModelingCamera, aligned: &[Vec3]) -> Vec<f32> {
    aligned.iter().flat_map(|p| camera.project(*p).0.to_array()).collect()
}

/// How much to scale the subject's displacements at a target point `u` so the target's lids close: the
/// ratio of the target's eye opening to the subject's at the same fraction of the way between the corners
/// (from the target's margins, `margins`, and corners `inner_outer` = [left inner, left outer, right inner,
/// right outer] in u; the subject's from `curves`), clamped to [0.25, 4]. The ratio holds on the margins
/// and fades to 1 over 10 mm from them and 5 mm beyond the corners, so skin away from the eyes moves as the
/// subject's does.
pub(crate) fn aperture_scale<'a>(
    margins: &'a LidMargins,
    inner_outer: [Vec2; 4],
    tu: &'a dyn Fn(u32) -> Vec2,
    curves: &'a [Vec<Vec2>; 4],
) -> impl Fn(Vec2) -> f32 + 'a {
    const FADE_MM: f32 = 10.0;
    const CORNER_FADE_MM: f32 = 5.0;
    let axes = [(inner_outer[0], inner_outer[1]), (inner_outer[2], inner_outer[3])];
    let param = move |eye: usize, u: Vec2| {
        let (a, b) = axes[eye];
        (u - a).dot(b - a) / (b - a).length_squared().max(1e-6)
    };
    // Each lid as (t, u) sorted by t, the corners at its ends: the target's and the subject's.
    let lists = margins.lists();
    let target: Vec<Vec<(f32, Vec2)>> = (0..4)
        .map(|lid| {
            let eye = lid / 2;
            let mut pts: Vec<(f32, Vec2)> = lists[lid].2.iter().map(|&v| (param(eye, tu(v)), tu(v))).collect();
            pts.push((0.0, axes[eye].0));
            pts.push((1.0, axes[eye].1));
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            pts
        })
        .collect();
    let subject: Vec<Vec<(f32, Vec2)>> = curves
        .iter()
        .map(|c| {
            let (a, b) = (c[0], c[c.len() - 1]);
            let mut pts: Vec<(f32, Vec2)> =
                c.iter().map(|u| ((*u - a).dot(b - a) / (b - a).length_squared().max(1e-6), *u)).collect();
            pts.sort_by(|x, y| x.0.total_cmp(&y.0));
            pts
        })
        .collect();
    let at = move |pts: &[(f32, Vec2)], t: f32| -> Vec2 {
        let t = t.clamp(0.0, 1.0);
        for w in pts.windows(2) {
            if w[0].0 <= t && t <= w[1].0 {
                let f = if w[1].0 - w[0].0 > 1e-6 { (t - w[0].0) / (w[1].0 - w[0].0) } else { 0.0 };
                return w[0].1.lerp(w[1].1, f);
            }
        }
        pts.last().map_or(Vec2::ZERO, |p| p.1)
    };
    move |u: Vec2| {
        // The eye on this side of the face (left eye at +X).
        let eye = if u.x >= 0.0 { 0 } else { 1 };
        let t = param(eye, u);
        let opening = |lids: &[Vec<(f32, Vec2)>]| at(&lids[2 * eye], t).distance(at(&lids[2 * eye + 1], t));
        let (a_t, a_s) = (opening(&target), opening(&subject));
        if a_s.is_nan() || a_s <= 0.5 {
            return 1.0;
        }
        let ratio = (a_t / a_s).clamp(0.25, 4.0);
        let near_margin = target[2 * eye..2 * eye + 2]
            .iter()
            .flat_map(|lid| lid.windows(2))
            .map(|w| {
                let ab = w[1].1 - w[0].1;
                let f = ((u - w[0].1).dot(ab) / ab.length_squared().max(1e-9)).clamp(0.0, 1.0);
                u.distance(w[0].1 + f * ab)
            })
            .fold(f32::INFINITY, f32::min);
        let smooth = |x: f32| smoothstep(0.0, 1.0, x);
        let axis_len = axes[eye].0.distance(axes[eye].1);
        let beyond = ((-t).max(t - 1.0).max(0.0)) * axis_len;
        let w = smooth(1.0 - near_margin / FADE_MM) * smooth(1.0 - beyond / CORNER_FADE_MM);
        1.0 + w * (ratio - 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lid_motion_scales_to_the_targets_opening_on_the_margins_and_not_far_away() {
        // Subject: each eye a 30 mm wide fissure, lids arcs 5 mm above and below its axis (10 mm open).
        let arc = |x0: f32, x1: f32, h: f32| -> Vec<Vec2> {
            (0..=32)
                .map(|i| {
                    let t = i as f32 / 32.0;
                    Vec2::new(x0 + (x1 - x0) * t, h * (std::f32::consts::PI * t).sin())
                })
                .collect()
        };
        let curves = [arc(15.0, 45.0, 5.0), arc(15.0, 45.0, -5.0), arc(-15.0, -45.0, 5.0), arc(-15.0, -45.0, -5.0)];
        // Target: the same corners, margins half as far from the axis (5 mm open), as vertices 0..28.
        let mut pts = Vec::new();
        let mut lists: [Vec<u32>; 4] = Default::default();
        for (lid, (x0, x1, h)) in
            [(15.0, 45.0, 2.5), (15.0, 45.0, -2.5), (-15.0, -45.0, 2.5), (-15.0, -45.0, -2.5)].into_iter().enumerate()
        {
            for i in 1..8 {
                let t = i as f32 / 8.0;
                lists[lid].push(pts.len() as u32);
                pts.push(Vec2::new(x0 + (x1 - x0) * t, h * (std::f32::consts::PI * t).sin()));
            }
        }
        let [left_upper, left_lower, right_upper, right_lower] = lists;
        let margins = LidMargins { left_upper, left_lower, right_upper, right_lower };
        let tu = |v: u32| pts[v as usize];
        let corners = [Vec2::new(15.0, 0.0), Vec2::new(45.0, 0.0), Vec2::new(-15.0, 0.0), Vec2::new(-45.0, 0.0)];
        let scale = aperture_scale(&margins, corners, &tu, &curves);
        for u in [Vec2::new(30.0, 2.5), Vec2::new(30.0, -2.5), Vec2::new(-30.0, 2.5), Vec2::new(-25.0, -2.0)] {
            assert!((scale(u) - 0.5).abs() < 0.03, "{u}: {}", scale(u));
        }
        // 10 mm from the margins, or 5 mm beyond a corner, the subject's motion is kept.
        for u in [Vec2::new(30.0, 13.0), Vec2::new(-30.0, -13.0), Vec2::new(51.0, 0.0), Vec2::new(0.0, 0.0)] {
            assert!((scale(u) - 1.0).abs() < 1e-4, "{u}: {}", scale(u));
        }
        // In between it changes monotonically.
        let s: Vec<f32> = (0..=10).map(|k| scale(Vec2::new(30.0, 2.5 + k as f32))).collect();
        assert!(s.windows(2).all(|w| w[1] >= w[0] - 1e-5), "{s:?}");
    }
}
