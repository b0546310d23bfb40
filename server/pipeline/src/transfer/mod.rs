//! Target transfer (paper section 5): bind any character mesh to a subject model.
//!
//! 1. Alignment: a similarity transform from the target's eye corners to the subject's (landmarks when given;
//!    else found from the mesh's eye holes, or from its eyeball parts), into the subject's head frame (mm).
//! 2. Non-rigid ICP (`nicp`, Amberg et al. 2007) of the target's eye region onto the subject's skin mesh.
//! 3. Snap: each registered vertex on the subject's skin gets the barycentric weights of its nearest subject
//!    triangle, the rows of B.
//! 4. Movement extrapolation for the target's vertices near the eyes that the model does not cover (inner lid
//!    margins, canthi, lashes): inverse-distance weights over the 10 nearest covered vertices in the rest
//!    frame, a blend weight that fades to zero toward the still head (no seam), and the radial offset o to
//!    the globe.
//! 5. The target's own skull depth and normal maps, baked from its own surface, so its skin slides on its own
//!    head; globes from its own eyeballs when it has them, else the subject's (the target is aligned to it).
//!
//! The result folds B and the extrapolation into a reduced model of the target (`gazeskin_shared::target`).
//!
//! Failure modes of the automatic alignment (without landmarks): a mesh with neither separate eyeball parts
//! nor eye holes (for example a face whose eyes are covered by triangles) cannot be aligned and gets
//! [`TransferErrorKind::EyeRegionNotFound`], whose message says how to send landmarks.

use std::time::Instant;

use glam::{Mat3, Mat4, Vec2, Vec3};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use serde::Deserialize;

use gazeskin_shared::gaze::{Eye, Gaze};
use gazeskin_shared::model::{EyeGeometry, Lid, ReducedModel, SubjectModel, TriMesh};
use gazeskin_shared::target::{Extrapolation, SparseRows, TargetModel, TargetRestMesh, TransferReport, VertexRole};
use gazeskin_shared::{GlobeShape, Matrix};

use crate::bake::{
    BakeConfig, BakedTexture, MAX_NORMAL_RESOLUTION, PlaneTriangle, RawMap, bake_globe_depth,
    bake_skull_depth_and_normal, encode_png16, rasterize_surface_depth, skull_domain,
};
use crate::mesh::{TargetMesh, connected_components, detect_eyeballs, eyeball_attachments, lid_shells};
use crate::nicp::{Landmark, NicpConfig, Surface, SurfaceIndex, register};

/// Settings of a transfer.
#[derive(Clone, Debug)]
pub struct TransferConfig {
    /// Registration.
    pub nicp: NicpConfig,
    /// Baking of the target's own maps.
    pub bake: BakeConfig,
    /// Neighbours of an extrapolated vertex (the paper uses 10).
    pub n_neighbors: usize,
    /// Margin (mm) around the subject's skin in the modeling-camera plane that counts as eye region.
    pub region_margin_mm: f32,
    /// Distance (mm) over which extrapolated motion fades to zero away from covered skin.
    pub blend_mm: f32,
    /// A registered vertex within this distance (mm) of the subject's skin, off its boundary, is covered.
    pub cover_distance_mm: f32,
}

impl Default for TransferConfig {
    fn default() -> Self {
        TransferConfig {
            // The eye corners must land on the subject's (the target's canthi drive where its lids open): a
            // landmark weight that stays strong after Amberg's decay with stiffness (1000 * 0.5 / 100 = 5 at
            // the last step, against data weights of 1).
            nicp: NicpConfig { landmark_weight: 1000.0, ..NicpConfig::default() },
            bake: BakeConfig::default(),
            n_neighbors: 10,
            region_margin_mm: 12.0,
            blend_mm: 10.0,
            cover_distance_mm: 1.0,
        }
    }
}

/// What went wrong.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum TransferErrorKind {
    /// The landmarks file is malformed or names vertices that do not exist.
    BadLandmarks,
    /// No landmarks and no eyeballs or eye holes to find the eyes by.
    EyeRegionNotFound,
    /// The mesh does not reach the subject's eye region after alignment, or registration failed.
    RegistrationFailed,
    /// Stopped on request.
    Cancelled,
    /// The subject model lacks what a transfer needs (its full part).
    BadSubject,
    /// Baking the target's maps failed.
    Internal,
}

/// A failed transfer; the message says what to do.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct TransferError {
    /// What kind.
    pub kind: TransferErrorKind,
    /// Lower-case message with a hint.
    pub message: String,
}

fn err(kind: TransferErrorKind, message: impl Into<String>) -> TransferError {
    TransferError { kind, message: message.into() }
}

/// How to send landmarks, for error messages.
pub const LANDMARKS_HINT: &str = "send landmarks: a JSON file {\"eye_corners\": {\"left_outer\": V, \"left_inner\": V, \
     \"right_inner\": V, \"right_outer\": V}} where each V is a 0-based vertex index of the uploaded mesh or an \
     [x, y, z] point in its units; left is the character's own left eye (+X), e.g. curl -F mesh=@head.obj -F \
     landmarks=@landmarks.json";

/// One landmark: a vertex of the uploaded mesh or a point in its coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum LandmarkSpec {
    /// 0-based vertex index (OBJ `v` order).
    Vertex(u32),
    /// A point in the file's units.
    Point([f32; 3]),
}

/// The four eye corners of the character (its own left eye at +X).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EyeCorners {
    /// Lateral corner of the left eye.
    pub left_outer: LandmarkSpec,
    /// Medial corner of the left eye.
    pub left_inner: LandmarkSpec,
    /// Medial corner of the right eye.
    pub right_inner: LandmarkSpec,
    /// Lateral corner of the right eye.
    pub right_outer: LandmarkSpec,
}

/// The landmarks file.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Landmarks {
    /// The eye corners.
    pub eye_corners: EyeCorners,
    /// Optional: vertices on the lid margins, between the corners. Registration then places each of them on
    /// the subject's margin of the same lid (at the same fraction of the way from the inner to the outer
    /// corner), so the character's lids open and close with the subject's; without them the margins follow
    /// only as far as the corners and the skin carry them.
    #[serde(default)]
    pub lid_margins: Option<LidMargins>,
}

/// Most vertices one lid margin may list.
pub const MAX_MARGIN_VERTICES: usize = 2000;

/// Vertex indices (0-based) on each lid margin, in any order, corners excluded or not.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LidMargins {
    /// Upper lid of the left eye (+X).
    pub left_upper: Vec<u32>,
    /// Lower lid of the left eye.
    pub left_lower: Vec<u32>,
    /// Upper lid of the right eye.
    pub right_upper: Vec<u32>,
    /// Lower lid of the right eye.
    pub right_lower: Vec<u32>,
}

impl LidMargins {
    /// The four lists in [`Lid`] order, with their JSON names.
    pub fn lists(&self) -> [(&'static str, Lid, &[u32]); 4] {
        [
            ("left_upper", Lid::LeftUpper, &self.left_upper),
            ("left_lower", Lid::LeftLower, &self.left_lower),
            ("right_upper", Lid::RightUpper, &self.right_upper),
            ("right_lower", Lid::RightLower, &self.right_lower),
        ]
    }
}

impl Landmarks {
    /// Parses a landmarks JSON file and checks its vertex indices against the mesh.
    pub fn parse(json: &[u8], n_vertices: usize) -> Result<Landmarks, TransferError> {
        let l: Landmarks = serde_json::from_slice(json).map_err(|e| {
            err(
                TransferErrorKind::BadLandmarks,
                format!(
                    "landmarks JSON is not valid at line {} column {}: {e}; {LANDMARKS_HINT}",
                    e.line(),
                    e.column()
                ),
            )
        })?;
        for (name, spec) in l.named() {
            match spec {
                LandmarkSpec::Vertex(v) if v as usize >= n_vertices => {
                    return Err(err(
                        TransferErrorKind::BadLandmarks,
                        format!("landmark {name} is vertex {v}, but the mesh has {n_vertices} vertices (0-based)"),
                    ));
                }
                LandmarkSpec::Point(p) if p.iter().any(|c| !c.is_finite()) => {
                    return Err(err(TransferErrorKind::BadLandmarks, format!("landmark {name} is not a finite point")));
                }
                _ => {}
            }
        }
        if let Some(m) = &l.lid_margins {
            for (name, _, list) in m.lists() {
                if list.is_empty() {
                    return Err(err(
                        TransferErrorKind::BadLandmarks,
                        format!(
                            "lid_margins.{name} is empty; list the vertices along that lid's margin, or leave \
                             lid_margins out"
                        ),
                    ));
                }
                if list.len() > MAX_MARGIN_VERTICES {
                    return Err(err(
                        TransferErrorKind::BadLandmarks,
                        format!(
                            "lid_margins.{name} lists {} vertices; at most {MAX_MARGIN_VERTICES} per lid",
                            list.len()
                        ),
                    ));
                }
                if let Some(v) = list.iter().find(|&&v| v as usize >= n_vertices) {
                    return Err(err(
                        TransferErrorKind::BadLandmarks,
                        format!(
                            "lid_margins.{name} names vertex {v}, but the mesh has {n_vertices} vertices (0-based)"
                        ),
                    ));
                }
            }
        }
        Ok(l)
    }

    fn named(&self) -> [(&'static str, LandmarkSpec); 4] {
        let c = &self.eye_corners;
        [
            ("left_outer", c.left_outer),
            ("left_inner", c.left_inner),
            ("right_inner", c.right_inner),
            ("right_outer", c.right_outer),
        ]
    }
}

/// What a transfer produces: the target document's content and its baked maps.
#[derive(Clone, Debug)]
pub struct TransferOutput {
    /// The bound target.
    pub target: TargetModel,
    /// Its skull depth and normal maps and globe depth maps.
    pub textures: Vec<BakedTexture>,
    /// Per vertex, whether it took part in the registration (the eye region's skin; `report.n_registered` of
    /// them): what a peer registration must be given to solve the same problem.
    pub registered: Vec<bool>,
}

/// The neutral gaze of a subject: primary gaze, baseline apertures, no action units.
pub fn neutral_gaze(subject: &SubjectModel) -> Gaze {
    let mut g = Gaze::ZERO;
    subject.aperture.apply(&mut g, [1.0, 1.0]);
    g
}

/// The subject's eye corners in its head frame (left outer, left inner, right inner, right outer): the ends of
/// the upper-lid splines at neutral gaze, snapped to the nearest skin vertex.
pub fn subject_eye_corners(subject: &SubjectModel) -> Result<[Vec3; 4], TransferError> {
    let full = subject.full.as_ref().ok_or_else(|| {
        err(TransferErrorKind::BadSubject, "the subject model has no full part (lids, skull); rebuild the subject")
    })?;
    let g = neutral_gaze(subject);
    let n_l = full.lids.n_lid_coords();
    let mut l = vec![0.0f32; n_l];
    for (r, out) in l.iter_mut().enumerate() {
        *out = full.lids.l0[r] + (0..16).map(|c| full.lids.l.get(r, c) * g.0[c]).sum::<f32>();
    }
    let cps = full.lids.n_control_points as usize;
    let point = |lid: Lid, k: usize| {
        let base = (lid.idx() * cps + k) * 2;
        Vec2::new(l[base], l[base + 1])
    };
    let rest_u = &subject.skin.rest_u;
    let rest_x = &subject.skin.rest_x_mm;
    let nearest = |u: Vec2| -> Vec3 {
        let mut best = (f32::INFINITY, 0usize);
        for i in 0..subject.n_vertices() {
            let d = Vec2::new(rest_u[2 * i], rest_u[2 * i + 1]).distance_squared(u);
            if d < best.0 {
                best = (d, i);
            }
        }
        Vec3::new(rest_x[3 * best.1], rest_x[3 * best.1 + 1], rest_x[3 * best.1 + 2])
    };
    Ok([
        nearest(point(Lid::LeftUpper, cps - 1)),
        nearest(point(Lid::LeftUpper, 0)),
        nearest(point(Lid::RightUpper, 0)),
        nearest(point(Lid::RightUpper, cps - 1)),
    ])
}

/// The subject's four lid margins at neutral gaze (in [`Lid`] order), each as points in the modeling-camera
/// plane from the inner corner (first) to the outer one.
pub fn subject_lid_margins(subject: &SubjectModel) -> Result<[Vec<Vec2>; 4], TransferError> {
    const SAMPLES: usize = 64;
    let full = subject.full.as_ref().ok_or_else(|| {
        err(TransferErrorKind::BadSubject, "the subject model has no full part (lids, skull); rebuild the subject")
    })?;
    let g = neutral_gaze(subject);
    let n_l = full.lids.n_lid_coords();
    let l: Vec<f32> =
        (0..n_l).map(|r| full.lids.l0[r] + (0..16).map(|c| full.lids.l.get(r, c) * g.0[c]).sum::<f32>()).collect();
    let cps = full.lids.n_control_points as usize;
    Ok(Lid::ALL.map(|lid| {
        let ctrl: Vec<Vec2> =
            (0..cps).map(|k| Vec2::new(l[(lid.idx() * cps + k) * 2], l[(lid.idx() * cps + k) * 2 + 1])).collect();
        (0..=SAMPLES).map(|i| gazeskin_shared::spline::evaluate(&ctrl, i as f32 / SAMPLES as f32)).collect()
    }))
}

/// Where the target's lid margin vertices bind on the subject (`margins`; `inner_outer` = the target's
/// corners [left inner, left outer, right inner, right outer] in u, `tu` a vertex's rest u): each goes to the
/// point of the subject's skin boundary nearest, in u, to the subject's margin at the same fraction of the way
/// from the inner corner to the outer one (the margin curves at neutral gaze), lifted to 3D along that
/// boundary edge.
fn margin_bindings(
    subject: &SubjectModel,
    margins: &LidMargins,
    inner_outer: [Vec2; 4],
    tu: &dyn Fn(u32) -> Vec2,
) -> Result<Vec<Landmark>, TransferError> {
    let curves = subject_lid_margins(subject)?;
    let skin = &subject.skin;
    let n_s = skin.rest_u.len() / 2;
    let su = |v: u32| Vec2::new(skin.rest_u[2 * v as usize], skin.rest_u[2 * v as usize + 1]);
    let sx = |v: u32| Vec3::from_slice(&skin.rest_x_mm[3 * v as usize..3 * v as usize + 3]);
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
                    ((pi + f * ab).distance(q), sx(i).lerp(sx(j), f))
                })
                .min_by(|x, y| x.0.total_cmp(&y.0));
            if let Some((_, target)) = best {
                out.push(Landmark { vertex: v, target });
            }
        }
    }
    Ok(out)
}

/// How much to scale the subject's displacements at a target point `u` so the target's lids close: the
/// ratio of the target's eye opening to the subject's at the same fraction of the way between the corners
/// (from the target's margins, `margins`, and corners `inner_outer` = [left inner, left outer, right inner,
/// right outer] in u; the subject's from `curves`), clamped to [0.25, 4]. The ratio holds on the margins
/// and fades to 1 over 10 mm from them and 5 mm beyond the corners, so skin away from the eyes moves as the
/// subject's does.
fn aperture_scale<'a>(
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
        let smooth = |x: f32| {
            let x = x.clamp(0.0, 1.0);
            x * x * (3.0 - 2.0 * x)
        };
        let axis_len = axes[eye].0.distance(axes[eye].1);
        let beyond = ((-t).max(t - 1.0).max(0.0)) * axis_len;
        let w = smooth(1.0 - near_margin / FADE_MM) * smooth(1.0 - beyond / CORNER_FADE_MM);
        1.0 + w * (ratio - 1.0)
    }
}

/// Least-squares similarity `q = s R p + t` (Umeyama 1991) from point pairs; `None` when degenerate.
pub fn similarity(from: &[Vec3], to: &[Vec3]) -> Option<Mat4> {
    if from.len() != to.len() || from.len() < 3 {
        return None;
    }
    let n = from.len() as f64;
    let mean = |v: &[Vec3]| v.iter().fold(nalgebra::Vector3::<f64>::zeros(), |a, p| a + to_na(*p)) / n;
    let (mp, mq) = (mean(from), mean(to));
    let mut cov = nalgebra::Matrix3::<f64>::zeros();
    let mut var_p = 0.0;
    for (p, q) in from.iter().zip(to) {
        let (dp, dq) = (to_na(*p) - mp, to_na(*q) - mq);
        cov += dq * dp.transpose();
        var_p += dp.norm_squared();
    }
    cov /= n;
    var_p /= n;
    let svd = cov.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut d = nalgebra::Matrix3::<f64>::identity();
    if (u * vt).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = u * d * vt;
    let s = (svd.singular_values.component_mul(&d.diagonal())).sum() / var_p;
    if !(s.is_finite() && s > 0.0) {
        return None;
    }
    let t = mq - s * r * mp;
    let m = Mat3::from_cols_array(&[
        r[(0, 0)] as f32,
        r[(1, 0)] as f32,
        r[(2, 0)] as f32,
        r[(0, 1)] as f32,
        r[(1, 1)] as f32,
        r[(2, 1)] as f32,
        r[(0, 2)] as f32,
        r[(1, 2)] as f32,
        r[(2, 2)] as f32,
    ]) * s as f32;
    Some(Mat4::from_cols(
        m.x_axis.extend(0.0),
        m.y_axis.extend(0.0),
        m.z_axis.extend(0.0),
        Vec3::new(t[0] as f32, t[1] as f32, t[2] as f32).extend(1.0),
    ))
}

fn to_na(p: Vec3) -> nalgebra::Vector3<f64> {
    nalgebra::Vector3::new(p.x as f64, p.y as f64, p.z as f64)
}

/// Boundary loops of a triangle mesh (edges used by one triangle), as vertex cycles.
pub fn boundary_loops(n_vertices: usize, triangles: &[[u32; 3]]) -> Vec<Vec<u32>> {
    use std::collections::HashMap;
    let mut count: HashMap<(u32, u32), (u32, (u32, u32))> = HashMap::new();
    for t in triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            let key = (a.min(b), a.max(b));
            let e = count.entry(key).or_insert((0, (a, b)));
            e.0 += 1;
        }
    }
    let mut next: HashMap<u32, u32> = HashMap::new();
    for (_, (c, (a, b))) in count {
        if c == 1 && (a as usize) < n_vertices && (b as usize) < n_vertices {
            next.insert(a, b);
        }
    }
    let mut loops = Vec::new();
    let mut seen = std::collections::HashSet::new();
    let mut starts: Vec<u32> = next.keys().copied().collect();
    starts.sort_unstable();
    for start in starts {
        if seen.contains(&start) {
            continue;
        }
        let mut cycle = vec![start];
        seen.insert(start);
        let mut v = start;
        while let Some(&w) = next.get(&v) {
            if w == start || !seen.insert(w) || cycle.len() > n_vertices {
                break;
            }
            cycle.push(w);
            v = w;
        }
        if cycle.len() >= 3 {
            loops.push(cycle);
        }
    }
    loops
}

/// For every vertex, the number of vertices of its connected component.
fn component_sizes(mesh: &TargetMesh) -> Vec<usize> {
    let mut size_of = vec![0usize; mesh.positions_mm.len()];
    for c in connected_components(mesh.positions_mm.len(), &mesh.triangles) {
        for &v in &c {
            size_of[v as usize] = c.len();
        }
    }
    size_of
}

/// Eye corners from the mesh's eye holes: a symmetric pair of boundary loops the size of a palpebral fissure;
/// corners are each loop's extreme vertices along x. Optionally near known eyeball centres.
fn corners_from_eye_holes(mesh: &TargetMesh, near: Option<[Vec3; 2]>) -> Option<[u32; 4]> {
    let p = &mesh.positions_mm;
    // Only holes in the skin: the mesh's large components (a head's separate lashes, lacrimal or occlusion
    // meshes have fissure-sized holes of their own).
    let size_of = component_sizes(mesh);
    let large = p.len() / 5;
    let mut holes: Vec<(Vec3, f32, u32, u32)> = Vec::new(); // centroid, width, min-x vertex, max-x vertex
    for cycle in boundary_loops(p.len(), &mesh.triangles) {
        if size_of[cycle[0] as usize] < large.min(2000) {
            continue;
        }
        let c = cycle.iter().fold(Vec3::ZERO, |a, &v| a + p[v as usize]) / cycle.len() as f32;
        let (mut lo, mut hi) = (cycle[0], cycle[0]);
        let (mut y_lo, mut y_hi) = (f32::INFINITY, f32::NEG_INFINITY);
        for &v in &cycle {
            if p[v as usize].x < p[lo as usize].x {
                lo = v;
            }
            if p[v as usize].x > p[hi as usize].x {
                hi = v;
            }
            y_lo = y_lo.min(p[v as usize].y);
            y_hi = y_hi.max(p[v as usize].y);
        }
        let width = p[hi as usize].x - p[lo as usize].x;
        let height = y_hi - y_lo;
        // A palpebral fissure is 28 to 30 mm wide and about 10 mm high (FACTS.md); allow wide margins.
        if (18.0..=45.0).contains(&width) && (2.0..=25.0).contains(&height) {
            if let Some(eyes) = near
                && !eyes.iter().any(|e| Vec2::new(e.x - c.x, e.y - c.y).length() < 15.0)
            {
                continue;
            }
            holes.push((c, width, lo, hi));
        }
    }
    let mut best: Option<(f32, [u32; 4])> = None;
    for (i, a) in holes.iter().enumerate() {
        for b in &holes[i + 1..] {
            let (l, r) = if a.0.x > b.0.x { (a, b) } else { (b, a) };
            let dx = l.0.x - r.0.x;
            if !(40.0..=90.0).contains(&dx) || (l.0.y - r.0.y).abs() > 10.0 {
                continue;
            }
            let score = (l.1 - r.1).abs() + (l.0.y - r.0.y).abs() + (l.0.z - r.0.z).abs();
            // Left eye at +X: its outer corner is its max-x vertex, its inner corner the min-x one.
            let corners = [l.3, l.2, r.3, r.2];
            if best.is_none_or(|(s, _)| score < s) {
                best = Some((score, corners));
            }
        }
    }
    best.map(|(_, c)| c)
}

/// Eye corners from eyeball parts, found the way an artist picks them in a front view: each eyeball and the
/// skin of the mesh's large components around it are rasterized into a depth buffer looking down -z (cells
/// of about 0.2 mm over the eyeball's silhouette); the cells where the eyeball is the front-most surface,
/// connected to the one nearest its front pole, are the palpebral fissure, and the fissure's extreme cells
/// along x are the canthi. Each corner is the skin vertex nearest to the eyeball's surface point there. The
/// caruncle hides the eyeball over the last millimetres before the inner canthus, so where a lid-attached
/// shell ([`lid_shells`]: tear film, ICT-FaceKit's lacrimal fluid) runs along most of the fissure and on past
/// its inner end (by at most [`MAX_CARUNCLE_MM`]), the inner corner is the skin vertex nearest the shell's
/// medial end instead (on ICT 0.6 mm from the true corner; the fissure's own end lies 2.8 mm lateral of it).
/// Skin that wraps into the socket behind the lids (ICT-FaceKit models the socket) is hidden by the lids,
/// so it does not pull a corner inward. The fissure's top and bottom edges, in columns spread between the
/// canthi, give the lid margins: the skin vertex nearest to the skin seen just above (below) the fissure;
/// `None` for them when any lid gets fewer than [`MIN_FOUND_MARGIN_VERTICES`] (a lid known by its corners
/// alone would read as closed). `None` when a fissure shows fewer than 20 cells.
fn corners_from_eyeballs(
    mesh: &TargetMesh,
    eyeballs: &[crate::mesh::EyeballFit; 2],
) -> Option<([u32; 4], Option<LidMargins>)> {
    let p = &mesh.positions_mm;
    let size_of = component_sizes(mesh);
    let large = (p.len() / 5).min(2000);
    let mut eyeball = vec![false; p.len()];
    for e in eyeballs {
        let part = mesh.parts.get(e.part)?;
        for v in part.first_vertex..part.first_vertex + part.n_vertices {
            eyeball[v as usize] = true;
        }
    }
    let skin = |v: u32| !eyeball[v as usize] && size_of[v as usize] >= large;
    let mut out = [0u32; 4];
    let mut margins = LidMargins::default();
    for (k, e) in eyeballs.iter().enumerate() {
        let half = 1.6 * e.radius_mm;
        let n = ((2.0 * half / 0.2).ceil() as usize).clamp(16, 512);
        let cell = 2.0 * half / n as f32;
        let origin = Vec2::new(e.center_mm.x - half, e.center_mm.y - half);
        // Front-most depth (z) per cell and whether the eyeball is what is seen there.
        let mut front = vec![(f32::NEG_INFINITY, false); n * n];
        let mut raster = |t: &[u32; 3], is_eye: bool| {
            let Some(tri) = PlaneTriangle::new(t.map(|v| (p[v as usize].truncate(), p[v as usize].z))) else { return };
            let (lo, hi) = tri.bounds();
            let lo = ((lo - origin) / cell).floor().max(Vec2::ZERO);
            let hi = ((hi - origin) / cell).ceil().min(Vec2::splat(n as f32));
            for y in lo.y as usize..hi.y as usize {
                for x in lo.x as usize..hi.x as usize {
                    let q = origin + (Vec2::new(x as f32, y as f32) + 0.5) * cell;
                    if let Some(z) = tri.depth_at(q, 1e-4) {
                        let f = &mut front[y * n + x];
                        if z > f.0 {
                            *f = (z, is_eye);
                        }
                    }
                }
            }
        };
        for t in mesh.part_triangles(e.part) {
            raster(t, true);
        }
        let near = |v: u32| {
            let d = p[v as usize].truncate() - e.center_mm.truncate();
            d.x.abs() <= half + 5.0 && d.y.abs() <= half + 5.0
        };
        for t in &mesh.triangles {
            if t.iter().all(|&v| skin(v)) && t.iter().any(|&v| near(v)) {
                raster(t, false);
            }
        }
        // The fissure: visible eyeball cells connected to the one nearest the eyeball's front pole.
        let centre = (n / 2, n / 2);
        let seen = |x: usize, y: usize| front[y * n + x].1;
        let start = (0..n * n)
            .filter(|&i| front[i].1)
            .min_by_key(|&i| (i % n).abs_diff(centre.0).pow(2) + (i / n).abs_diff(centre.1).pow(2))?;
        let mut fissure = vec![false; n * n];
        let mut queue = std::collections::VecDeque::from([start]);
        fissure[start] = true;
        let mut cells = Vec::new();
        while let Some(i) = queue.pop_front() {
            cells.push(i);
            let (x, y) = (i % n, i / n);
            let mut visit = |x: usize, y: usize| {
                let j = y * n + x;
                if seen(x, y) && !fissure[j] {
                    fissure[j] = true;
                    queue.push_back(j);
                }
            };
            if x > 0 {
                visit(x - 1, y);
            }
            if x + 1 < n {
                visit(x + 1, y);
            }
            if y > 0 {
                visit(x, y - 1);
            }
            if y + 1 < n {
                visit(x, y + 1);
            }
        }
        if cells.len() < 20 {
            return None;
        }
        let nearest_skin = |target: Vec3| {
            (0..p.len() as u32).filter(|&v| skin(v)).min_by(|&a, &b| {
                p[a as usize].distance_squared(target).total_cmp(&p[b as usize].distance_squared(target))
            })
        };
        // The skin vertex nearest to the front-most surface seen in cell (x, y).
        let skin_at = |x: usize, y: usize| -> Option<u32> {
            let z = front[y * n + x].0;
            if !z.is_finite() {
                return None;
            }
            nearest_skin((origin + (Vec2::new(x as f32, y as f32) + 0.5) * cell).extend(z))
        };
        // The extreme columns; the corner is the middle of the fissure's cells in that column.
        let cols = cells.iter().map(|i| i % n);
        let (c0, c1) = (cols.clone().min()?, cols.max()?);
        let corner = |col: usize| -> Option<u32> {
            let mut rows: Vec<usize> = cells.iter().filter(|&&i| i % n == col).map(|i| i / n).collect();
            rows.sort_unstable();
            skin_at(col, rows[rows.len() / 2])
        };
        let (mut lo, mut hi) = (corner(c0)?, corner(c1)?);
        // Left eye (+X): inner = min x; right eye: inner = max x. The caruncle hides the eyeball over the
        // last millimetres before the inner canthus, so where a lid-attached shell runs along this fissure and
        // on past its inner end, the canthus is where the shell ends.
        let column_x = |c: usize| origin.x + (c as f32 + 0.5) * cell;
        let (x0, x1) = (column_x(c0), column_x(c1));
        let medial = if k == 0 { -1.0 } else { 1.0 };
        let inner_end = if k == 0 { x0 } else { x1 };
        let rows = cells.iter().map(|i| i / n);
        let (y0, y1) = (origin.y + rows.clone().min()? as f32 * cell, origin.y + (rows.max()? + 1) as f32 * cell);
        let past_caruncle = lid_shells(mesh, e)
            .iter()
            .filter(|shell| {
                let xs = shell.iter().map(|&v| p[v as usize].x);
                let (s0, s1) = (xs.clone().fold(f32::INFINITY, f32::min), xs.fold(f32::NEG_INFINITY, f32::max));
                s0 <= x0 + 0.25 * (x1 - x0) && s1 >= x1 - 0.25 * (x1 - x0)
            })
            .flat_map(|shell| shell.iter().map(|&v| p[v as usize]))
            .filter(|q| {
                (0.0..=MAX_CARUNCLE_MM).contains(&(medial * (q.x - inner_end))) && q.y >= y0 - 3.0 && q.y <= y1 + 3.0
            })
            .max_by(|a, b| (medial * a.x).total_cmp(&(medial * b.x)));
        if let Some(q) = past_caruncle.and_then(nearest_skin) {
            if k == 0 {
                lo = q;
            } else {
                hi = q;
            }
        }
        // Left eye (+X): outer = max x, inner = min x; right eye: inner = max x, outer = min x.
        if k == 0 {
            out[0] = hi;
            out[1] = lo;
        } else {
            out[2] = hi;
            out[3] = lo;
        }
        // The margins: in columns spread over the fissure, the skin seen just past its top and bottom cells.
        let mut upper = Vec::new();
        let mut lower = Vec::new();
        for j in 1..FISSURE_MARGIN_SAMPLES {
            let col = c0 + (c1 - c0) * j / FISSURE_MARGIN_SAMPLES;
            let rows = cells.iter().filter(|&&i| i % n == col).map(|i| i / n);
            let (Some(bottom), Some(top)) = (rows.clone().min(), rows.max()) else { continue };
            for (row, list) in [(top + 1, &mut upper), (bottom.wrapping_sub(1), &mut lower)] {
                if row < n
                    && let Some(v) = skin_at(col, row)
                    && !list.contains(&v)
                {
                    list.push(v);
                }
            }
        }
        if k == 0 {
            margins.left_upper = upper;
            margins.left_lower = lower;
        } else {
            margins.right_upper = upper;
            margins.right_lower = lower;
        }
    }
    let enough = margins.lists().iter().all(|(_, _, list)| list.len() >= MIN_FOUND_MARGIN_VERTICES);
    Some((out, enough.then_some(margins)))
}

/// How far past the inner end of the fissure seen in front of an eyeball [`corners_from_eyeballs`] looks for the
/// end of a lid-attached shell (the caruncle is about 3 mm wide).
const MAX_CARUNCLE_MM: f32 = 6.0;

/// Fewest margin vertices per lid that [`corners_from_eyeballs`] must find for its margins to be used.
const MIN_FOUND_MARGIN_VERTICES: usize = 4;

/// Columns between the canthi at which [`corners_from_eyeballs`] samples the lid margins (one fewer samples).
const FISSURE_MARGIN_SAMPLES: usize = 16;

fn transform_point(m: &Mat4, p: Vec3) -> Vec3 {
    m.transform_point3(p)
}

/// The eye corners named by `l` (positions in mm, and vertices: a point landmark gives its nearest vertex), in
/// the order left outer, left inner, right inner, right outer.
fn landmark_corners(mesh: &TargetMesh, l: &Landmarks) -> ([Vec3; 4], [u32; 4]) {
    let scale = mesh.source_units.to_mm();
    let mut pts = [Vec3::ZERO; 4];
    let mut verts = [u32::MAX; 4];
    for (k, (_, spec)) in l.named().iter().enumerate() {
        match *spec {
            LandmarkSpec::Vertex(v) => {
                pts[k] = mesh.positions_mm[v as usize];
                verts[k] = v;
            }
            LandmarkSpec::Point(p) => {
                pts[k] = Vec3::from_array(p) * scale;
                verts[k] = nearest_vertex(&mesh.positions_mm, pts[k]);
            }
        }
    }
    (pts, verts)
}

/// Four eye corners fix an alignment only when they are apart and off one line: two within 1 % of the span of
/// the four (about 1 mm on a face) are one point, and all four within 0.5 % of it (about 0.5 mm) from the line
/// through the two farthest apart leave the rotation about that line free.
fn check_corners(l: &Landmarks, pts: &[Vec3; 4]) -> Result<(), TransferError> {
    let names = l.named().map(|(name, _)| name);
    let mut far = (0, 1, 0.0f32);
    for a in 0..4 {
        for b in a + 1..4 {
            let d = pts[a].distance(pts[b]);
            if d > far.2 {
                far = (a, b, d);
            }
        }
    }
    let span = far.2;
    for a in 0..4 {
        for b in a + 1..4 {
            if pts[a].distance(pts[b]) <= 0.01 * span {
                return Err(err(
                    TransferErrorKind::BadLandmarks,
                    format!(
                        "eye_corners.{} and eye_corners.{} are the same point ({:.2} mm apart); each corner needs \
                         its own vertex",
                        names[a],
                        names[b],
                        pts[a].distance(pts[b])
                    ),
                ));
            }
        }
    }
    let axis = (pts[far.1] - pts[far.0]) / span.max(f32::MIN_POSITIVE);
    let off_line = pts.iter().map(|p| (*p - pts[far.0]).reject_from_normalized(axis).length()).fold(0.0, f32::max);
    if off_line <= 0.005 * span {
        return Err(err(
            TransferErrorKind::BadLandmarks,
            format!(
                "the four eye corners lie on one line (at most {off_line:.2} mm off it over {span:.1} mm), so they \
                 cannot fix the head's tilt; check that they are the outer and inner corners of both eyes"
            ),
        ));
    }
    Ok(())
}

/// Checks, cheaply and before any work, that `mesh` can be aligned: landmarks are given, or the mesh has eye
/// holes or eyeball parts to find the eyes by.
pub fn check_alignable(mesh: &TargetMesh, landmarks: Option<&Landmarks>) -> Result<(), TransferError> {
    if let Some(l) = landmarks {
        return check_corners(l, &landmark_corners(mesh, l).0);
    }
    let eyeballs = detect_eyeballs(mesh);
    if eyeballs.is_some() || corners_from_eye_holes(mesh, None).is_some() {
        return Ok(());
    }
    Err(err(
        TransferErrorKind::EyeRegionNotFound,
        format!(
            "cannot find the eye region: the mesh has no separate eyeball parts and no eye holes (its eyes are \
             covered by triangles); {LANDMARKS_HINT}"
        ),
    ))
}

/// Binds `mesh` to `subject`; `progress(stage, fraction)` returning false or `cancel()` returning true stops it.
#[allow(clippy::too_many_arguments)]
pub fn transfer(
    subject: &SubjectModel,
    subject_id: &str,
    name: &str,
    mesh: &TargetMesh,
    landmarks: Option<&Landmarks>,
    config: &TransferConfig,
    progress: &mut dyn FnMut(&str, f32) -> bool,
    cancel: &dyn Fn() -> bool,
) -> Result<TransferOutput, TransferError> {
    let started = Instant::now();
    let cancelled = || err(TransferErrorKind::Cancelled, "transfer cancelled");
    let mut step = |stage: &str, f: f32| if progress(stage, f) && !cancel() { Ok(()) } else { Err(cancelled()) };
    step("align", 0.0)?;
    let n = mesh.positions_mm.len();
    let subject_corners = subject_eye_corners(subject)?;
    let eyeballs = detect_eyeballs(mesh);
    // Lid shells (tear film, occlusion) over the mesh's eyeballs: served apart from the skin's triangles.
    let mut is_shell = vec![false; n];
    for e in eyeballs.iter().flatten() {
        for v in lid_shells(mesh, e).into_iter().flatten() {
            is_shell[v as usize] = true;
        }
    }
    // The fissures seen in front of the mesh's own eyeballs: corners when no landmarks are sent, lid margins
    // when none are.
    let fissures = if landmarks.is_some_and(|l| l.lid_margins.is_some()) {
        None
    } else {
        eyeballs.as_ref().and_then(|e| corners_from_eyeballs(mesh, e))
    };

    // 1. Alignment.
    let corner_vertices: Option<[u32; 4]>;
    let (file_to_head, alignment) = if let Some(l) = landmarks {
        let (pts, verts) = landmark_corners(mesh, l);
        check_corners(l, &pts)?;
        corner_vertices = Some(verts);
        let m = similarity(&pts, &subject_corners).ok_or_else(|| {
            err(TransferErrorKind::BadLandmarks, "the four eye corners are degenerate (coincident or collinear)")
        })?;
        (m, "landmarks")
    } else if let Some(c) = corners_from_eye_holes(mesh, eyeballs.as_ref().map(|e| [e[0].center_mm, e[1].center_mm]))
        .map(|c| (c, "eye holes"))
        .or_else(|| fissures.as_ref().map(|(c, _)| (*c, "eyeball rims")))
    {
        let (c, how) = c;
        corner_vertices = Some(c);
        let pts = c.map(|v| mesh.positions_mm[v as usize]);
        let m = similarity(&pts, &subject_corners).ok_or_else(|| {
            err(TransferErrorKind::EyeRegionNotFound, format!("eye corners found but degenerate; {LANDMARKS_HINT}"))
        })?;
        (m, how)
    } else if let Some(e) = &eyeballs {
        corner_vertices = None;
        // Two centres and the mesh's up axis (+Y, the convention of the meshes people export).
        let from = [e[0].center_mm, e[1].center_mm, e[0].center_mm + Vec3::Y * 10.0];
        let to_c = [Vec3::from_array(subject.eyes[0].center_mm), Vec3::from_array(subject.eyes[1].center_mm)];
        let s = to_c[0].distance(to_c[1]) / from[0].distance(from[1]).max(1e-3);
        let to = [to_c[0], to_c[1], to_c[0] + Vec3::Y * 10.0 * s];
        let m = similarity(&from, &to).ok_or_else(|| err(TransferErrorKind::EyeRegionNotFound, LANDMARKS_HINT))?;
        (m, "eyeballs")
    } else {
        return Err(err(
            TransferErrorKind::EyeRegionNotFound,
            format!(
                "cannot find the eye region: the mesh has no separate eyeball parts and no eye holes (its eyes are \
                 covered by triangles); {LANDMARKS_HINT}"
            ),
        ));
    };
    let scale = file_to_head.x_axis.truncate().length();
    if !(0.3..=3.0).contains(&scale) {
        return Err(err(
            TransferErrorKind::BadLandmarks,
            format!(
                "aligning the eye corners needs a scale of {scale:.2}; check that the landmarks are the eye corners"
            ),
        ));
    }
    let rot = Mat3::from_mat4(file_to_head) / scale;
    let aligned: Vec<Vec3> = mesh.positions_mm.iter().map(|p| transform_point(&file_to_head, *p)).collect();
    let normals: Vec<Vec3> = mesh.normals.iter().map(|nm| (rot * *nm).normalize_or_zero()).collect();
    step("align", 1.0)?;

    // 2. Region: the connected part(s) holding the eye corners (or the largest in the region), within the
    // subject's skin in the modeling-camera plane plus a margin; eyeball parts excluded.
    let camera = subject.camera;
    let (dmin, dmax) = skull_domain(subject);
    let inside = |p: Vec3| {
        let (u, _) = camera.project(p);
        u.x >= dmin[0] && u.x <= dmax[0] && u.y >= dmin[1] && u.y <= dmax[1]
    };
    let components = connected_components(n, &mesh.triangles);
    let mut component_of = vec![usize::MAX; n];
    for (c, verts) in components.iter().enumerate() {
        for &v in verts {
            component_of[v as usize] = c;
        }
    }
    let mut eyeball_vertices = [Vec::new(), Vec::new()];
    if let Some(e) = &eyeballs {
        for (k, fit) in e.iter().enumerate() {
            let part = &mesh.parts[fit.part];
            let mut list: Vec<u32> = (part.first_vertex..part.first_vertex + part.n_vertices).collect();
            list.extend(eyeball_attachments(mesh, fit));
            list.sort_unstable();
            list.dedup();
            eyeball_vertices[k] = list;
        }
    }
    let is_eyeball = {
        let mut v = vec![false; n];
        for list in &eyeball_vertices {
            for &i in list {
                v[i as usize] = true;
            }
        }
        v
    };
    let skin_components: Vec<usize> = match corner_vertices {
        Some(c) => {
            let mut s: Vec<usize> = c.iter().map(|&v| component_of[v as usize]).collect();
            s.sort_unstable();
            s.dedup();
            s
        }
        None => {
            let mut best = (0usize, usize::MAX);
            for (ci, verts) in components.iter().enumerate() {
                let count = verts.iter().filter(|&&v| !is_eyeball[v as usize] && inside(aligned[v as usize])).count();
                if count > best.0 {
                    best = (count, ci);
                }
            }
            vec![best.1]
        }
    };
    let active: Vec<bool> =
        (0..n).map(|i| !is_eyeball[i] && skin_components.contains(&component_of[i]) && inside(aligned[i])).collect();
    let n_active = active.iter().filter(|a| **a).count();
    if n_active < 10 {
        return Err(err(
            TransferErrorKind::RegistrationFailed,
            format!(
                "only {n_active} vertices of the mesh lie in the subject's eye region after alignment; check the \
                 landmarks (they must be the eye corners) or {LANDMARKS_HINT}"
            ),
        ));
    }

    // 3. Non-rigid ICP onto the subject's skin.
    step("register", 0.0)?;
    let subject_positions: Vec<Vec3> =
        subject.skin.rest_x_mm.chunks_exact(3).map(|p| Vec3::new(p[0], p[1], p[2])).collect();
    let subject_tris: Vec<[u32; 3]> = subject.skin.triangles.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect();
    let surface = Surface { positions: subject_positions.clone(), triangles: subject_tris.clone() };
    let index = SurfaceIndex::new(&surface).map_err(|e| err(TransferErrorKind::BadSubject, e.message))?;
    let nicp_landmarks: Vec<Landmark> = match corner_vertices {
        Some(c) => c
            .iter()
            .zip(subject_corners)
            .filter(|(v, _)| active[**v as usize])
            .map(|(&vertex, target)| Landmark { vertex, target })
            .collect(),
        None => Vec::new(),
    };
    // With the lid margins known, each margin vertex is bound to the subject's margin (the edge of its skin)
    // at the same fraction of the way between the corners, so B binds lid margin to lid margin and the
    // target's lids move as the subject's do rather than as the skin above or below them. Only B: made
    // registration landmarks, they would squeeze the target's lids onto the subject's and move the hidden skin
    // of its lid crease with them.
    let margins = landmarks.and_then(|l| l.lid_margins.as_ref()).or(fissures.as_ref().and_then(|(_, m)| m.as_ref()));
    let mut margin_binding: Vec<Option<Vec3>> = vec![None; n];
    if let (Some(m), Some(cv)) = (margins, corner_vertices) {
        let tu = |v: u32| camera.project(aligned[v as usize]).0;
        for lm in margin_bindings(subject, m, [tu(cv[1]), tu(cv[0]), tu(cv[2]), tu(cv[3])], &tu)? {
            let slot = &mut margin_binding[lm.vertex as usize];
            if active[lm.vertex as usize] && !cv.contains(&lm.vertex) && slot.is_none() {
                *slot = Some(lm.target);
            }
        }
    }
    let pinned: Vec<bool> = margin_binding.iter().map(Option::is_some).collect();
    let (registered, stats) =
        register(&aligned, &mesh.triangles, &active, &index, &nicp_landmarks, &config.nicp, cancel).map_err(
            |e| match e.kind {
                crate::nicp::NicpErrorKind::Cancelled => cancelled(),
                _ => err(TransferErrorKind::RegistrationFailed, format!("registration failed: {}", e.message)),
            },
        )?;
    tracing::debug!(?stats, "registration");
    step("register", 1.0)?;

    // 4. Snap and B.
    step("bind", 0.0)?;
    let mut roles = vec![VertexRole::Still as u8; n];
    let mut row_start = Vec::with_capacity(n + 1);
    let mut cols = Vec::new();
    let mut weights = Vec::new();
    let (mut reg_sum, mut reg_max, mut n_cov, mut n_snapped) = (0.0f64, 0.0f32, 0usize, 0usize);
    row_start.push(0u32);
    for i in 0..n {
        if active[i] {
            let c = index.closest(registered[i]);
            // The subject's boundary is where skin beyond its region lands; a margin vertex is bound there.
            let bound = margin_binding[i].map(|p| index.closest(p));
            if bound.is_some() || (!c.on_boundary && c.distance <= config.cover_distance_mm) {
                let b = bound.as_ref().unwrap_or(&c);
                for (&v, &w) in subject_tris[b.triangle as usize].iter().zip(&b.barycentric) {
                    cols.push(v);
                    weights.push(w);
                }
                roles[i] = VertexRole::Covered as u8;
                n_cov += 1;
                // The registration error is the snapped vertices'; a bound margin vertex may lie off the skin.
                if bound.is_none() {
                    reg_sum += c.distance as f64;
                    reg_max = reg_max.max(c.distance);
                    n_snapped += 1;
                }
            }
        }
        row_start.push(cols.len() as u32);
    }
    for (k, list) in eyeball_vertices.iter().enumerate() {
        for &v in list {
            roles[v as usize] = if k == 0 { VertexRole::LeftGlobe as u8 } else { VertexRole::RightGlobe as u8 };
        }
    }
    if n_cov == 0 {
        return Err(err(
            TransferErrorKind::RegistrationFailed,
            "no vertex of the mesh registered onto the subject's skin; check the landmarks".to_string(),
        ));
    }
    let eye_corner_error_mm: Vec<f32> = match corner_vertices {
        Some(c) => c.iter().zip(subject_corners).map(|(&v, q)| registered[v as usize].distance(q)).collect(),
        None => Vec::new(),
    };

    // 5. Globes: the mesh's eyeballs when present, else the subject's.
    let (eyes, globes) = match &eyeballs {
        Some(e) => {
            let g = |k: usize| {
                let r = e[k].radius_mm * scale;
                let f = r / GlobeShape::ADULT.sclera_radius_mm;
                EyeGeometry {
                    center_mm: transform_point(&file_to_head, e[k].center_mm).to_array(),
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
        None => (subject.eyes, "subject"),
    };

    // 6. Extrapolation: non-covered, non-globe vertices near covered skin.
    let covered: Vec<u32> = (0..n as u32).filter(|&i| roles[i as usize] == VertexRole::Covered as u8).collect();
    let covered_points: Vec<[f32; 3]> = covered.iter().map(|&v| aligned[v as usize].to_array()).collect();
    let tree = ImmutableKdTree::<f32, 3>::new_from_slice(&covered_points)
        .map_err(|e| err(TransferErrorKind::Internal, format!("kd-tree of covered vertices: {e:?}")))?;
    let k_nn = config.n_neighbors.max(1).min(covered.len());
    let k_nz = std::num::NonZeroUsize::new(k_nn).unwrap_or(std::num::NonZeroUsize::MIN);
    let mut ex = Extrapolation {
        n_neighbors: k_nn as u32,
        vertices: Vec::new(),
        neighbors: Vec::new(),
        weights: Vec::new(),
        blend: Vec::new(),
        globe_offset_mm: Vec::new(),
        globe: Vec::new(),
    };
    for i in 0..n {
        if roles[i] != VertexRole::Still as u8 {
            continue;
        }
        let p = aligned[i];
        let nn = tree.query(&p.to_array()).nearest_n::<SquaredEuclidean<f32>>(k_nz).execute();
        let d_min = nn.first().map(|x| x.distance.sqrt()).unwrap_or(f32::INFINITY);
        if d_min >= config.blend_mm {
            continue;
        }
        let t = (d_min / config.blend_mm).clamp(0.0, 1.0);
        let blend = 1.0 - t * t * (3.0 - 2.0 * t);
        let inv: Vec<f32> = nn.iter().map(|x| 1.0 / x.distance.sqrt().max(1e-3)).collect();
        let total: f32 = inv.iter().sum();
        ex.vertices.push(i as u32);
        for (x, w) in nn.iter().zip(&inv) {
            ex.neighbors.push(covered[x.item as usize]);
            ex.weights.push(w / total);
        }
        ex.blend.push(blend);
        let gk = if p.distance(Vec3::from_array(eyes[0].center_mm)) <= p.distance(Vec3::from_array(eyes[1].center_mm)) {
            0
        } else {
            1
        };
        let c = Vec3::from_array(eyes[gk].center_mm);
        let dir = (p - c).normalize_or(Vec3::Z);
        let r = eyes[gk].globe.radius_mm_at(dir.z.clamp(-1.0, 1.0).acos());
        ex.globe_offset_mm.push(p.distance(c) - r);
        ex.globe.push(gk as u8);
        roles[i] = VertexRole::Extrapolated as u8;
    }
    step("bind", 1.0)?;

    // 7. The target's reduced model: U~ rows from B U (covered) and the extrapolation (extrapolated).
    let k = subject.reduced.n_components();
    let u_sub = &subject.reduced.u;
    let mut u_t = Matrix::zeros(2 * n, k);
    for i in 0..n {
        let (a, b) = (row_start[i] as usize, row_start[i + 1] as usize);
        for c in 0..k {
            let (mut x, mut y) = (0.0f32, 0.0f32);
            for e in a..b {
                let j = cols[e] as usize;
                x += weights[e] * u_sub.get(2 * j, c);
                y += weights[e] * u_sub.get(2 * j + 1, c);
            }
            u_t.set(2 * i, c, x);
            u_t.set(2 * i + 1, c, y);
        }
    }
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
    // With the lid margins known, the lids' motion is scaled to the target's own eye opening: the subject's
    // displacements close the subject's opening, so on a narrower eye they would carry the lids past each
    // other and on a wider one leave it open.
    if let (Some(m), Some(cv)) = (margins, corner_vertices) {
        let curves = subject_lid_margins(subject)?;
        let tu = |v: u32| camera.project(aligned[v as usize]).0;
        let scale = aperture_scale(m, [tu(cv[1]), tu(cv[0]), tu(cv[2]), tu(cv[3])], &tu, &curves);
        for i in 0..n {
            if roles[i] == VertexRole::Covered as u8 || roles[i] == VertexRole::Extrapolated as u8 {
                let f = scale(camera.project(aligned[i]).0);
                for r in [2 * i, 2 * i + 1] {
                    for c in 0..k {
                        u_t.set(r, c, u_t.get(r, c) * f);
                    }
                }
            }
        }
    }
    let rest_u: Vec<f32> = aligned.iter().flat_map(|p| camera.project(*p).0.to_array()).collect();
    let g_rest = neutral_gaze(subject);
    let mut e_rest = vec![0.0f32; k];
    subject
        .reduced_evaluator()
        .weights_into(&g_rest, &mut e_rest)
        .map_err(|e| err(TransferErrorKind::BadSubject, e.to_string()))?;
    step("untangle", 0.0)?;
    let probes = probe_weights(subject, &e_rest)?;
    let moving: Vec<bool> =
        roles.iter().map(|&r| r == VertexRole::Covered as u8 || r == VertexRole::Extrapolated as u8).collect();
    let fold_skin = FoldSkin {
        positions: &aligned,
        rest_u: &rest_u,
        triangles: &mesh.triangles,
        moving: &moving,
        excluded: &is_eyeball,
        fixed: &pinned,
    };
    let untangled = untangle(&mut u_t, &fold_skin, &probes, UNTANGLE_PASSES);
    if untangled.folds_left > 0 {
        tracing::warn!(?untangled, "triangles still fold at the extremes of the model after untangling");
    } else {
        tracing::debug!(?untangled, "untangled");
    }
    step("untangle", 1.0)?;
    let u0: Vec<f32> = (0..2 * n).map(|r| rest_u[r] - (0..k).map(|c| u_t.get(r, c) * e_rest[c]).sum::<f32>()).collect();

    // 8. The target's own maps, from its skin in the eye region.
    step("bake", 0.0)?;
    // Only the skin the modeling camera sees: surfaces hidden behind others (the underside of a lid fold, the
    // sides of the nose, sockets) project onto the same u with other depths and would fold the depth map, and
    // surfaces that turn their back to it (the inside of the back of the head, seen through the eye openings)
    // would put the map over the fissures 170 mm behind the face, where closing lids would follow it. The
    // eyeballs hide the socket behind them (ICT's, 30 mm back), so that the map spans each fissure from its
    // margins.
    let skin: Vec<bool> = (0..n).map(|i| skin_components.contains(&component_of[i]) && !is_eyeball[i]).collect();
    let visible = visible_vertices(&camera, &aligned, &mesh.triangles, &skin, &is_eyeball, dmin, dmax);
    let keep: Vec<bool> = (0..n).map(|i| skin[i] && visible[i]).collect();
    let mut remap = vec![u32::MAX; n];
    let mut positions = Vec::new();
    for i in 0..n {
        if keep[i] {
            remap[i] = (positions.len() / 3) as u32;
            positions.extend(aligned[i].to_array());
        }
    }
    let tri: Vec<u32> = mesh
        .triangles
        .iter()
        .filter(|t| t.iter().all(|&v| keep[v as usize]) && faces_camera(&camera, &aligned, t))
        .flat_map(|t| t.map(|v| remap[v as usize]))
        .collect();
    let skull = TriMesh { positions_mm: positions, triangles: tri };
    let bake_err = |e: crate::bake::BakeError| err(TransferErrorKind::Internal, format!("bake: {e}"));
    let threads = config.bake.threads;
    // Natural-neighbour maps at the normal map's resolution: the normals (they only shade) and the depth's
    // extension over holes and beyond the mesh. The depth map itself is then rasterized from the target's
    // own triangles at the full resolution, so skin lifted from it stays on the target's surface.
    let coarse = config.bake.resolution.min(MAX_NORMAL_RESOLUTION);
    let (fill, (normal_info, normal)) =
        bake_skull_depth_and_normal(&camera, &skull, dmin, dmax, coarse, threads).map_err(bake_err)?;
    let (depth_info, depth) = rasterize_surface_depth(&camera, &skull, fill, config.bake.resolution);
    // Per-vertex depth offsets: what the map misses at each moving vertex's rest u (hidden vertices, the
    // interpolation between vertices, 16-bit steps), so every vertex sits exactly where it was at rest and
    // slides parallel to the map (the paper's offset o, for every moving vertex).
    let map = gazeskin_shared::lift::DepthMap::try_new(depth_info.clone(), depth.clone())
        .ok_or_else(|| err(TransferErrorKind::Internal, "baked depth map has the wrong size"))?;
    let depth_offset_mm: Vec<f32> = (0..n)
        .map(|i| {
            if roles[i] == VertexRole::Covered as u8 || roles[i] == VertexRole::Extrapolated as u8 {
                let (u, d) = camera.project(aligned[i]);
                d - map.sample(u)
            } else {
                0.0
            }
        })
        .collect();
    let mut maps = vec![(depth_info, depth), (normal_info, normal)];
    for (eye, geometry) in Eye::BOTH.iter().zip(&eyes) {
        maps.push(bake_globe_depth(*eye, &geometry.globe, config.bake.globe_resolution).map_err(bake_err)?);
    }
    // PNG at the best compression is most of the bake: the large depth map on a thread of its own, the three
    // small maps beside it.
    let encode = |(info, texels): &RawMap| {
        encode_png16(info.width, info.height, info.channels, texels)
            .map(|png| BakedTexture { info: info.clone(), png })
            .map_err(bake_err)
    };
    let (first, rest) = maps.split_at(1);
    let (depth_png, rest_png) = std::thread::scope(|scope| {
        let depth = scope.spawn(|| encode(&first[0]));
        let rest: Vec<_> = rest.iter().map(encode).collect();
        (depth.join(), rest)
    });
    let mut textures =
        vec![depth_png.map_err(|_| err(TransferErrorKind::Internal, "the depth map's encoder panicked"))??];
    for t in rest_png {
        textures.push(t?);
    }
    step("bake", 1.0)?;

    let report = TransferReport {
        n_registered: n_active as u32,
        n_covered: n_cov as u32,
        n_extrapolated: ex.vertices.len() as u32,
        registration_mean_mm: (reg_sum / n_snapped.max(1) as f64) as f32,
        registration_max_mm: reg_max,
        eye_corner_error_mm,
        eye_corner_vertices: corner_vertices.map(|c| c.to_vec()).unwrap_or_default(),
        lid_margin_vertices: (0..n as u32).filter(|&v| pinned[v as usize]).collect(),
        alignment: alignment.to_string(),
        globes: globes.to_string(),
        seconds: started.elapsed().as_secs_f32(),
        n_folding_before: untangled.folds_before as u32,
        n_untangled: untangled.vertices_smoothed as u32,
        n_folding: untangled.folds_left as u32,
    };
    // Lid shells come apart from the skin's triangles.
    let (shell_triangles, skin_triangles): (Vec<[u32; 3]>, Vec<[u32; 3]>) =
        mesh.triangles.iter().partition(|t| t.iter().all(|&v| is_shell[v as usize]));
    let target = TargetModel {
        name: name.to_string(),
        subject_id: subject_id.to_string(),
        gaze_layout_version: subject.gaze_layout_version,
        camera,
        mesh: TargetRestMesh {
            n_vertices: n as u32,
            positions_mm: aligned.iter().flat_map(|p| p.to_array()).collect(),
            normals: normals.iter().flat_map(|p| p.to_array()).collect(),
            uvs: mesh.uvs.as_ref().map(|uv| uv.iter().flat_map(|p| p.to_array()).collect()).unwrap_or_default(),
            triangles: skin_triangles.into_iter().flatten().collect(),
            shell_triangles: shell_triangles.into_iter().flatten().collect(),
            file_to_head: (file_to_head * Mat4::from_scale(Vec3::splat(mesh.source_units.to_mm()))).to_cols_array(),
        },
        roles,
        rest_u,
        depth_offset_mm,
        reduced: ReducedModel { u0, u: u_t, w: subject.reduced.w.clone() },
        binding: SparseRows { row_start, cols, weights },
        extrapolation: ex,
        eyes,
        report,
    };
    target
        .validate(Some(subject.n_vertices()))
        .map_err(|e| err(TransferErrorKind::Internal, e.message().to_string()))?;
    Ok(TransferOutput { target, textures, registered: active })
}

/// Extreme states of the model the target must animate without folding, as reduced weights relative to the
/// neutral ones (`e - e_rest`): primary gaze and gaze at 25 degrees each way (the four sides and the four
/// diagonals, inside the capture's gaze grid), each open and fully closed; wide open; each action unit at full
/// strength, looking ahead and 10 degrees up.
fn probe_weights(subject: &SubjectModel, e_rest: &[f32]) -> Result<Vec<Vec<f32>>, TransferError> {
    let ev = subject.reduced_evaluator();
    let mut gazes = Vec::new();
    let state = |h: f32, v: f32, c: f32, au: Option<gazeskin_shared::ActionUnit>| {
        let mut g = Gaze::ZERO;
        for eye in Eye::BOTH {
            g.set_fick_radians(eye, h.to_radians(), v.to_radians(), 0.0);
        }
        if let Some(au) = au {
            g.set_au(au, 1.0);
        }
        subject.aperture.apply(&mut g, [c, c]);
        g
    };
    let mut directions = vec![(0.0, 0.0)];
    for (h, v) in [(1.0, 0.0), (0.0, 1.0), (1.0, 1.0), (1.0, -1.0)] {
        directions.extend([(25.0 * h, 25.0 * v), (-25.0 * h, -25.0 * v)]);
    }
    for (h, v) in directions {
        gazes.push(state(h, v, 1.0, None));
        gazes.push(state(h, v, 0.0, None));
    }
    gazes.push(state(0.0, 0.0, 1.2, None));
    for au in gazeskin_shared::ActionUnit::ALL {
        gazes.push(state(0.0, 0.0, 1.0, Some(au)));
        gazes.push(state(0.0, 10.0, 1.0, Some(au)));
    }
    gazes
        .iter()
        .map(|g| {
            let mut e = vec![0.0f32; e_rest.len()];
            ev.weights_into(g, &mut e).map_err(|x| err(TransferErrorKind::BadSubject, x.to_string()))?;
            Ok(e.iter().zip(e_rest).map(|(a, b)| a - b).collect())
        })
        .collect()
}

/// What [`untangle`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Untangled {
    /// Triangles that folded in some probe state before.
    pub folds_before: usize,
    /// Vertices whose rows of U~ were smoothed or contracted.
    pub vertices_smoothed: usize,
    /// Smoothing and contraction passes run.
    pub passes: usize,
    /// Triangles that still fold in some probe state.
    pub folds_left: usize,
}

/// [`untangle`] looks at triangles whose camera-plane area is at least this fraction of their area (facing the
/// camera within about 80 degrees).
const FACING_COS: f32 = 0.15;

/// Most smoothing passes of [`untangle`] in a transfer.
const UNTANGLE_PASSES: usize = 150;

/// Rings of neighbours around the vertices of folded triangles that [`untangle`] smooths with them.
const UNTANGLE_RINGS: usize = 2;

/// Most passes of [`untangle`]'s contraction of the triangles smoothing leaves folded (each halves the
/// relative motion of their vertices).
const CONTRACT_PASSES: usize = 60;

/// Most passes of the contraction once fixed rows are drawn in too. ICT's head needs more than 60 (4
/// triangles were left after 60 with its corner landmarks, 42 with the corners it finds itself): its margin
/// rows, held first, have spread their motion to the skin about them, which then draws in slowly.
const RELEASED_PASSES: usize = 240;

/// The target's mesh as [`untangle`] sees it.
struct FoldSkin<'a> {
    /// Rest positions (mm, head frame).
    positions: &'a [Vec3],
    /// Rest positions in the modeling-camera plane, two per vertex.
    rest_u: &'a [f32],
    triangles: &'a [[u32; 3]],
    /// Vertices with rows in U~ (covered or extrapolated); the others stay still.
    moving: &'a [bool],
    /// Vertices whose triangles are not looked at (the globes').
    excluded: &'a [bool],
    /// Moving vertices whose rows stay as they are (the lid margins, bound to the subject's margins): their
    /// neighbours give way around them.
    fixed: &'a [bool],
}

/// Removes folds from a target's motion. B carries the subject's displacement field onto the target through
/// the registration's correspondence, and where the two heads differ that correspondence can map a small
/// target triangle across the tip of the subject's fissure (ICT's lateral canthi, which sit 4 mm in front of
/// the subject's) or span the target's lids over the subject's taller opening (MediaPipe's triangles across
/// its eyes): at the model's extremes the triangle turns over. Extrapolated shells along the lids (ICT's
/// lacrimal fluid) mix the lids' motions and fold the same way.
///
/// Each pass finds the triangles of moving skin whose orientation in the camera plane differs from rest in any
/// probe state (`probes`, reduced weights relative to rest; the field is linear in them). First, for at most
/// `smoothing_passes` passes, the U~ rows of their vertices and those vertices' moving neighbours move halfway
/// to the mean of their neighbours' rows (still neighbours count as zero motion): a discrete Laplacian
/// smoothing of the displacement there, which leaves a translation alone (and an affine motion, where a vertex
/// is the centroid of its neighbours) and the field away from folds untouched. That removes small folds; a wide
/// one (lids that cross by millimetres) or a tiny triangle at a canthus can outlast it. Then, for at most
/// [`CONTRACT_PASSES`] passes, the rows of each triangle still folded draw halfway to the triangle's mean,
/// which ends every fold at the cost of its vertices' relative motion. Rows marked fixed (the lid margins,
/// bound to the subject's) are left alone by the smoothing and the first contraction; only folds that outlast
/// both draw them in, for at most [`RELEASED_PASSES`] more. [`Untangled::folds_left`] counts what is left.
fn untangle(u_t: &mut Matrix, skin: &FoldSkin, probes: &[Vec<f32>], smoothing_passes: usize) -> Untangled {
    let FoldSkin { positions, rest_u, triangles, moving, excluded, fixed } = *skin;
    let n = moving.len();
    let k = u_t.n_cols();
    let area = |p: [Vec2; 3]| (p[1] - p[0]).perp_dot(p[2] - p[0]);
    let rest_at = |v: u32| Vec2::new(rest_u[2 * v as usize], rest_u[2 * v as usize + 1]);
    // Skin that faces the camera: the orientation of a triangle seen edge-on (a crease, the rolled edge of a
    // lid) or from behind (the underside of a fold) says nothing about a fold one could see.
    let facing = |t: &[u32; 3]| {
        let p = t.map(|v| positions[v as usize]);
        area(t.map(rest_at)) > FACING_COS * (p[1] - p[0]).cross(p[2] - p[0]).length()
    };
    let tris: Vec<[u32; 3]> = triangles
        .iter()
        .copied()
        .filter(|t| t.iter().any(|&v| moving[v as usize]) && t.iter().all(|&v| !excluded[v as usize]) && facing(t))
        .collect();
    let mut neighbours: Vec<Vec<u32>> = vec![Vec::new(); n];
    let mut incident: Vec<Vec<u32>> = vec![Vec::new(); n];
    for (ti, t) in tris.iter().enumerate() {
        for a in 0..3 {
            incident[t[a] as usize].push(ti as u32);
            for b in 0..3 {
                if a != b && !neighbours[t[a] as usize].contains(&t[b]) {
                    neighbours[t[a] as usize].push(t[b]);
                }
            }
        }
    }
    // Each vertex's position in each probe state, kept up to date as rows change.
    let n_p = probes.len();
    let place = |u_t: &Matrix, i: usize, out: &mut [Vec2]| {
        for (e, o) in probes.iter().zip(out.iter_mut()) {
            let (mut x, mut y) = (rest_u[2 * i], rest_u[2 * i + 1]);
            if moving[i] {
                for (c, w) in e.iter().enumerate() {
                    x += u_t.get(2 * i, c) * w;
                    y += u_t.get(2 * i + 1, c) * w;
                }
            }
            *o = Vec2::new(x, y);
        }
    };
    let mut at = vec![Vec2::ZERO; n * n_p];
    for (i, chunk) in at.chunks_exact_mut(n_p).enumerate() {
        place(u_t, i, chunk);
    }
    // Rest orientation is positive (`facing`).
    let folds_at = |at: &[Vec2], ti: usize| {
        let t = tris[ti].map(|v| v as usize * n_p);
        (0..n_p).any(|q| area([at[t[0] + q], at[t[1] + q], at[t[2] + q]]) <= 0.0)
    };
    let mut folded: Vec<bool> = (0..tris.len()).map(|ti| folds_at(&at, ti)).collect();
    let mut report = Untangled { folds_before: folded.iter().filter(|f| **f).count(), ..Untangled::default() };
    let mut smoothed = vec![false; n];
    let mut tri_stamp = vec![usize::MAX; tris.len()];
    let mut vertex_stamp = vec![usize::MAX; n];
    while folded.iter().any(|f| *f) && report.passes < smoothing_passes {
        let pass = report.passes;
        // The moving vertices of folded triangles and their moving neighbours, UNTANGLE_RINGS deep.
        let mut set: Vec<usize> = Vec::new();
        for (ti, _) in folded.iter().enumerate().filter(|(_, f)| **f) {
            for &v in &tris[ti] {
                let v = v as usize;
                if moving[v] && vertex_stamp[v] != pass {
                    vertex_stamp[v] = pass;
                    set.push(v);
                }
            }
        }
        let mut frontier = 0;
        for _ in 0..UNTANGLE_RINGS {
            let end = set.len();
            for s_i in frontier..end {
                for &nb in &neighbours[set[s_i]] {
                    let nb = nb as usize;
                    if moving[nb] && vertex_stamp[nb] != pass {
                        vertex_stamp[nb] = pass;
                        set.push(nb);
                    }
                }
            }
            frontier = end;
        }
        let mut updates = Vec::with_capacity(set.len());
        for &v in set.iter().filter(|&&v| !neighbours[v].is_empty() && !fixed[v]) {
            let inv = 1.0 / neighbours[v].len() as f32;
            let mut rows = vec![0.0f32; 2 * k];
            for (rc, x) in rows.iter_mut().enumerate() {
                let (r, c) = (rc / k, rc % k);
                let mean: f32 = neighbours[v]
                    .iter()
                    .filter(|&&nb| moving[nb as usize])
                    .map(|&nb| u_t.get(2 * nb as usize + r, c))
                    .sum::<f32>()
                    * inv;
                *x = 0.5 * u_t.get(2 * v + r, c) + 0.5 * mean;
            }
            updates.push((v, rows));
            smoothed[v] = true;
        }
        for (v, rows) in &updates {
            for (rc, x) in rows.iter().enumerate() {
                u_t.set(2 * v + rc / k, rc % k, *x);
            }
            place(u_t, *v, &mut at[v * n_p..(v + 1) * n_p]);
        }
        // Only triangles at the updated vertices can have changed.
        for (v, _) in &updates {
            for &ti in &incident[*v] {
                if tri_stamp[ti as usize] != pass {
                    tri_stamp[ti as usize] = pass;
                    folded[ti as usize] = folds_at(&at, ti as usize);
                }
            }
        }
        report.passes += 1;
    }
    // What smoothing leaves: each pass draws the rows of every still-folded triangle's moving vertices halfway
    // to a target (still vertices count as zero motion; a vertex of several such triangles goes halfway to the
    // mean of its targets). The target is the triangle's mean row: a triangle whose vertices share one row
    // translates and cannot turn over, so each fold goes, at the price of the relative motion of its vertices; a
    // fold this moves onto a neighbouring triangle is drawn in on the next pass. Fixed rows hold for the first
    // [`CONTRACT_PASSES`], and a vertex across from a fixed edge aims at the motion that carries the triangle
    // as the edge's own rotation and scaling would (linear in the rows, so it holds in every state); what still
    // folds then has its fixed rows drawn in as well, for at most [`RELEASED_PASSES`].
    let mut pull: Vec<(Vec<f32>, u32)> = vec![(Vec::new(), 0); n];
    let mut touched: Vec<usize> = Vec::new();
    for hold in [true, false] {
        let held = |v: u32| hold && fixed[v as usize];
        let mut contract_passes = 0;
        while folded.iter().any(|f| *f) && contract_passes < if hold { CONTRACT_PASSES } else { RELEASED_PASSES } {
            let pass = report.passes;
            touched.clear();
            for (ti, _) in folded.iter().enumerate().filter(|(_, f)| **f) {
                let t = tris[ti];
                let row =
                    |v: u32, rc: usize| if moving[v as usize] { u_t.get(2 * v as usize + rc / k, rc % k) } else { 0.0 };
                let mut mean = vec![0.0f32; 2 * k];
                for (rc, m) in mean.iter_mut().enumerate() {
                    *m = t.iter().map(|&v| row(v, rc)).sum::<f32>() / 3.0;
                }
                for (a, &v) in t.iter().enumerate().filter(|(_, v)| moving[**v as usize] && !held(**v)) {
                    let (e1, e2) = (t[(a + 1) % 3], t[(a + 2) % 3]);
                    let target: Vec<f32> = if held(e1) && held(e2) {
                        // v's rest offset from the edge e1 -> e2 in the edge's frame: (alpha, beta).
                        let (r1, r2) = (rest_at(e1), rest_at(e2));
                        let (e, w) = (r2 - r1, rest_at(v) - r1);
                        let l2 = e.length_squared().max(1e-12);
                        let (alpha, beta) = (w.dot(e) / l2, w.dot(e.perp()) / l2);
                        (0..2 * k)
                            .map(|rc| {
                                let (r, c) = (rc / k, rc % k);
                                let d = |x: u32, r: usize| row(x, r * k + c);
                                // perp of (dx, dy) is (-dy, dx).
                                let perp = if r == 0 { -(d(e2, 1) - d(e1, 1)) } else { d(e2, 0) - d(e1, 0) };
                                (1.0 - alpha) * d(e1, r) + alpha * d(e2, r) + beta * perp
                            })
                            .collect()
                    } else {
                        mean.clone()
                    };
                    let slot = &mut pull[v as usize];
                    if slot.1 == 0 {
                        slot.0 = vec![0.0; 2 * k];
                        touched.push(v as usize);
                    }
                    for (acc, m) in slot.0.iter_mut().zip(&target) {
                        *acc += m;
                    }
                    slot.1 += 1;
                }
            }
            for &v in &touched {
                let (sum, count) = std::mem::take(&mut pull[v]);
                for (rc, x) in sum.iter().enumerate() {
                    let (r, c) = (2 * v + rc / k, rc % k);
                    u_t.set(r, c, 0.5 * u_t.get(r, c) + 0.5 * x / count as f32);
                }
                place(u_t, v, &mut at[v * n_p..(v + 1) * n_p]);
                smoothed[v] = true;
            }
            for &v in &touched {
                for &ti in &incident[v] {
                    if tri_stamp[ti as usize] != pass {
                        tri_stamp[ti as usize] = pass;
                        folded[ti as usize] = folds_at(&at, ti as usize);
                    }
                }
            }
            report.passes += 1;
            contract_passes += 1;
        }
    }
    report.vertices_smoothed = smoothed.iter().filter(|s| **s).count();
    report.folds_left = folded.iter().filter(|f| **f).count();
    report
}

/// The `skin` vertices the modeling camera sees: a depth buffer over the u-plane domain (0.5 mm cells) into
/// which every `skin` triangle facing the camera ([`faces_camera`]) and every `occluder` triangle (the
/// eyeballs: the socket behind them is not skin one sees) is rasterized; a skin vertex of a facing triangle
/// more than 1 mm behind the front-most surface at its u is hidden.
fn visible_vertices(
    camera: &gazeskin_shared::ModelingCamera,
    positions: &[Vec3],
    triangles: &[[u32; 3]],
    skin: &[bool],
    occluder: &[bool],
    dmin: [f32; 2],
    dmax: [f32; 2],
) -> Vec<bool> {
    const CELL_MM: f32 = 0.5;
    let w = (((dmax[0] - dmin[0]) / CELL_MM).ceil() as usize).clamp(1, 4096);
    let h = (((dmax[1] - dmin[1]) / CELL_MM).ceil() as usize).clamp(1, 4096);
    let cell = |u: Vec2| -> Option<usize> {
        let x = ((u.x - dmin[0]) / CELL_MM).floor();
        let y = ((u.y - dmin[1]) / CELL_MM).floor();
        (x >= 0.0 && y >= 0.0 && (x as usize) < w && (y as usize) < h).then(|| y as usize * w + x as usize)
    };
    let mut front = vec![f32::NEG_INFINITY; w * h];
    let mut on_facing = vec![false; positions.len()];
    for t in triangles {
        let is_skin = t.iter().all(|&v| skin[v as usize]) && faces_camera(camera, positions, t);
        if is_skin {
            for &v in t {
                on_facing[v as usize] = true;
            }
        } else if !t.iter().all(|&v| occluder[v as usize]) {
            continue;
        }
        // Rasterize the triangle in the u-plane (cell centres inside it), depth interpolated linearly;
        // depth grows toward the camera (`ModelingCamera::facing_head`).
        let Some(tri) = PlaneTriangle::new(t.map(|v| camera.project(positions[v as usize]))) else { continue };
        let (lo, hi) = tri.bounds();
        let x0 = (((lo.x - dmin[0]) / CELL_MM).floor().max(0.0)) as usize;
        let y0 = (((lo.y - dmin[1]) / CELL_MM).floor().max(0.0)) as usize;
        let x1 = ((((hi.x - dmin[0]) / CELL_MM).ceil()).max(0.0) as usize).min(w);
        let y1 = ((((hi.y - dmin[1]) / CELL_MM).ceil()).max(0.0) as usize).min(h);
        for y in y0..y1 {
            for x in x0..x1 {
                let p = Vec2::new(dmin[0] + (x as f32 + 0.5) * CELL_MM, dmin[1] + (y as f32 + 0.5) * CELL_MM);
                if let Some(d) = tri.depth_at(p, 1e-4) {
                    let k = y * w + x;
                    front[k] = front[k].max(d);
                }
            }
        }
    }
    positions
        .iter()
        .enumerate()
        .map(|(i, p)| {
            if !skin[i] || !on_facing[i] {
                return false;
            }
            let (u, d) = camera.project(*p);
            cell(u).is_none_or(|k| d >= front[k] - 1.0)
        })
        .collect()
}

/// Whether a triangle turns its front (counter-clockwise in the modeling-camera plane, as skin wound
/// outward does) to the camera. Through an eye opening the camera sees the inside of the back of the head,
/// which turns its back.
fn faces_camera(camera: &gazeskin_shared::ModelingCamera, positions: &[Vec3], t: &[u32; 3]) -> bool {
    let p = t.map(|v| camera.project(positions[v as usize]).0);
    (p[1] - p[0]).perp_dot(p[2] - p[0]) > 0.0
}

fn nearest_vertex(positions: &[Vec3], p: Vec3) -> u32 {
    let mut best = (f32::INFINITY, 0u32);
    for (i, q) in positions.iter().enumerate() {
        let d = q.distance_squared(p);
        if d < best.0 {
            best = (d, i as u32);
        }
    }
    best.1
}

#[cfg(test)]
mod tests {
    use super::*;

    const CORNERS: &str = r#""eye_corners": {"left_outer": 0, "left_inner": 1, "right_inner": 2, "right_outer": 3}"#;

    /// A grid of `n` x `n` vertices 1 mm apart, all moving, facing the camera (rest_u = x, y), one component.
    struct Grid {
        positions: Vec<Vec3>,
        rest_u: Vec<f32>,
        tris: Vec<[u32; 3]>,
        moving: Vec<bool>,
        excluded: Vec<bool>,
        fixed: Vec<bool>,
    }

    impl Grid {
        fn new(n: usize) -> Grid {
            let mut positions = Vec::new();
            for y in 0..n {
                for x in 0..n {
                    positions.push(Vec3::new(x as f32, y as f32, 0.0));
                }
            }
            let rest_u = positions.iter().flat_map(|p| [p.x, p.y]).collect();
            let mut tris = Vec::new();
            for y in 0..n - 1 {
                for x in 0..n - 1 {
                    let i = (y * n + x) as u32;
                    let n = n as u32;
                    tris.push([i, i + 1, i + n + 1]);
                    tris.push([i, i + n + 1, i + n]);
                }
            }
            Grid {
                positions,
                rest_u,
                tris,
                moving: vec![true; n * n],
                excluded: vec![false; n * n],
                fixed: vec![false; n * n],
            }
        }

        fn skin(&self) -> FoldSkin<'_> {
            FoldSkin {
                positions: &self.positions,
                rest_u: &self.rest_u,
                triangles: &self.tris,
                moving: &self.moving,
                excluded: &self.excluded,
                fixed: &self.fixed,
            }
        }
    }

    #[test]
    fn untangle_removes_a_fold_and_leaves_smooth_motion_alone() {
        let n = 9;
        let grid = Grid::new(n);
        let (positions, skin) = (&grid.positions, grid.skin());
        let probes = vec![vec![1.0], vec![-1.0]];
        // A smooth (affine) field: a shear. Nothing folds, nothing changes.
        let mut shear = Matrix::zeros(2 * n * n, 1);
        for (i, p) in positions.iter().enumerate() {
            shear.set(2 * i, 0, 0.3 * p.y);
        }
        let before = shear.clone();
        let r = untangle(&mut shear, &skin, &probes, UNTANGLE_PASSES);
        assert_eq!((r.folds_before, r.vertices_smoothed, r.folds_left), (0, 0, 0));
        assert_eq!(shear, before);
        // One vertex in the middle jumps 1.5 mm (more than the spacing) to the right: its triangles fold.
        let mut spike = Matrix::zeros(2 * n * n, 1);
        let mid = n * n / 2;
        spike.set(2 * mid, 0, 1.5);
        let r = untangle(&mut spike, &skin, &probes, UNTANGLE_PASSES);
        assert!(r.folds_before > 0 && r.folds_left == 0, "{r:?}");
        assert!(r.vertices_smoothed <= 49, "smoothing stays local: {r:?}");
        // Far from the spike the field is untouched.
        assert_eq!(spike.get(0, 0), 0.0);
    }

    #[test]
    fn untangle_contracts_the_folds_smoothing_leaves() {
        let n = 13;
        let grid = Grid::new(n);
        let (positions, skin) = (&grid.positions, grid.skin());
        let probes = vec![vec![1.0], vec![-1.0]];
        // "Lids that cross": the upper half (rows 7 and up) moves 3 mm (three rows) down, the lower half
        // stays. A fold three triangles wide; with no smoothing passes the contraction alone must end it.
        let crossing = || {
            let mut m = Matrix::zeros(2 * n * n, 1);
            for (i, p) in positions.iter().enumerate() {
                if p.y >= 7.0 {
                    m.set(2 * i + 1, 0, -3.0);
                }
            }
            m
        };
        let mut u = crossing();
        let r = untangle(&mut u, &skin, &probes, 0);
        assert!(r.folds_before > 0 && r.folds_left == 0, "{r:?}");
        // Only the fold's band moves less: the top row keeps most of its motion.
        let top = (n - 1) * n + n / 2;
        assert!(u.get(2 * top + 1, 0) < -2.0, "top row moves {}", u.get(2 * top + 1, 0));
        // The spike, contracted without smoothing.
        let mut spike = Matrix::zeros(2 * n * n, 1);
        spike.set(2 * (n * n / 2), 0, 1.5);
        let r = untangle(&mut spike, &skin, &probes, 0);
        assert!(r.folds_before > 0 && r.folds_left == 0, "{r:?}");
        assert_eq!(spike.get(0, 0), 0.0);
        // With smoothing first, as a transfer runs it: no fold left either.
        let mut u = crossing();
        let r = untangle(&mut u, &skin, &probes, UNTANGLE_PASSES);
        assert!(r.folds_left == 0, "{r:?}");
    }

    #[test]
    fn untangle_gives_way_around_fixed_rows() {
        let n = 13;
        let mut grid = Grid::new(n);
        // A lid margin's edge, fixed, turning a quarter turn about its first vertex and back; the skin about
        // it stays still, so the triangles at its far end turn over.
        let (a, b) = (6 * n + 6, 6 * n + 7);
        grid.fixed[a] = true;
        grid.fixed[b] = true;
        let skin = grid.skin();
        let probes = vec![vec![1.0], vec![-1.0]];
        let mut u = Matrix::zeros(2 * n * n, 1);
        u.set(2 * b, 0, -1.0);
        u.set(2 * b + 1, 0, 1.0);
        let before = u.clone();
        let r = untangle(&mut u, &skin, &probes, UNTANGLE_PASSES);
        assert!(r.folds_before > 0 && r.folds_left == 0, "{r:?}");
        // The fixed rows are as they were; their neighbours moved.
        for v in [a, b] {
            assert_eq!((u.get(2 * v, 0), u.get(2 * v + 1, 0)), (before.get(2 * v, 0), before.get(2 * v + 1, 0)));
        }
        assert!(r.vertices_smoothed > 0, "{r:?}");
    }

    /// A face plate (z = 93 mm, `spacing` mm grid) with an almond fissure 20 mm wide and 8 mm tall cut in front
    /// of each of two 12 mm eyeballs at x = +-32, y = 35, z = 80, as OBJ text.
    fn plate_with_eyes(spacing: f32) -> String {
        let (nx, ny) = ((120.0 / spacing) as usize, (50.0 / spacing) as usize);
        let at = |i: usize, j: usize| Vec2::new(-60.0 + i as f32 * spacing, 10.0 + j as f32 * spacing);
        let mut text = String::from("o skin\n");
        for j in 0..=ny {
            for i in 0..=nx {
                let p = at(i, j);
                text += &format!("v {} {} 93\n", p.x, p.y);
            }
        }
        let in_fissure = |q: Vec2| {
            [-32.0f32, 32.0].iter().any(|cx| {
                let t = (q.x - cx) / 10.0;
                t.abs() < 1.0 && (q.y - 35.0).abs() < 4.0 * (1.0 - t * t)
            })
        };
        for j in 0..ny {
            for i in 0..nx {
                if in_fissure((at(i, j) + at(i + 1, j + 1)) * 0.5) {
                    continue;
                }
                let v = |i: usize, j: usize| j * (nx + 1) + i + 1;
                text += &format!("f {} {} {} {}\n", v(i, j), v(i + 1, j), v(i + 1, j + 1), v(i, j + 1));
            }
        }
        let n_plate = (nx + 1) * (ny + 1);
        text += &crate::mesh::tests::sphere(Vec3::new(32.0, 35.0, 80.0), 12.0, "eye_l", n_plate);
        text += &crate::mesh::tests::sphere(Vec3::new(-32.0, 35.0, 80.0), 12.0, "eye_r", n_plate + 86);
        text
    }

    #[test]
    fn the_fissures_in_front_of_the_eyeballs_give_corners_and_margins() {
        use crate::mesh::{ImportLimits, import_mesh};
        let mesh = import_mesh(plate_with_eyes(1.0).as_bytes(), None, &ImportLimits::default()).unwrap();
        let eyes = detect_eyeballs(&mesh).expect("two eyeballs");
        let (corners, margins) = corners_from_eyeballs(&mesh, &eyes).expect("fissures");
        let p = |v: u32| mesh.positions_mm[v as usize];
        // Left outer, left inner, right inner, right outer: the ends of the almonds, within a grid step.
        for (v, want) in corners.iter().zip([(42.0, 35.0), (22.0, 35.0), (-22.0, 35.0), (-42.0, 35.0)]) {
            assert!(p(*v).truncate().distance(Vec2::new(want.0, want.1)) <= 1.5, "{:?} for {want:?}", p(*v));
        }
        let margins = margins.expect("margins on a fine grid");
        for (name, _, list) in margins.lists() {
            assert!(list.len() >= MIN_FOUND_MARGIN_VERTICES, "{name}: {list:?}");
            let upper = name.ends_with("upper");
            for &v in list {
                // On the almond's edge (4 (1 - t^2) above or below the axis), within a grid step.
                let q = p(v);
                let cx = if q.x > 0.0 { 32.0 } else { -32.0 };
                let t = (q.x - cx) / 10.0;
                let edge = 35.0 + if upper { 1.0 } else { -1.0 } * 4.0 * (1.0 - t * t).max(0.0);
                assert!((q.y - edge).abs() <= 1.5, "{name}: vertex {v} at {q}, the edge at y = {edge}");
            }
        }
        // A tear strip along the left fissure (1 mm wide, 0.5 mm off the globe, from 75 degrees on the medial
        // side to 60 on the lateral) reaches 2 mm past the almond's inner end: that is taken as the inner
        // canthus (ICT-FaceKit's lacrimal fluid ends there, past the caruncle).
        let mut text = plate_with_eyes(1.0);
        let first = text.lines().filter(|l| l.starts_with("v ")).count() + 1;
        text += "o tear_l\n";
        let angles: Vec<f32> = (0..=9).map(|i| -75.0 + 15.0 * i as f32).collect();
        for deg in &angles {
            let (sin, cos) = deg.to_radians().sin_cos();
            for dy in [-0.5f32, 0.5] {
                text += &format!("v {} {} {}\n", 32.0 + 12.5 * sin, 35.0 + dy, 80.0 + 12.5 * cos);
            }
        }
        for k in 0..angles.len() - 1 {
            let (a, b, c, d) = (first + 2 * k, first + 2 * k + 2, first + 2 * k + 3, first + 2 * k + 1);
            text += &format!("f {a} {b} {c} {d}\n");
        }
        let teary = import_mesh(text.as_bytes(), None, &ImportLimits::default()).unwrap();
        let eyes = detect_eyeballs(&teary).expect("two eyeballs");
        let (with_tears, _) = corners_from_eyeballs(&teary, &eyes).expect("fissures");
        let q = teary.positions_mm[with_tears[1] as usize];
        let end = 32.0 - 12.5 * 75f32.to_radians().sin();
        assert!(
            q.truncate().distance(Vec2::new(end, 35.0)) <= 1.0,
            "left inner corner at {q}, the strip ends at {end}"
        );
        assert_eq!((with_tears[0], with_tears[2], with_tears[3]), (corners[0], corners[2], corners[3]));

        // On a 6.5 mm grid the almond is a few quads: each lid has 3 vertices, fewer than 4, and the margins
        // are not used (they would read as a closed eye); the corners still are.
        let coarse = import_mesh(plate_with_eyes(6.5).as_bytes(), None, &ImportLimits::default()).unwrap();
        let eyes = detect_eyeballs(&coarse).expect("two eyeballs");
        let (_, margins) = corners_from_eyeballs(&coarse, &eyes).expect("fissures");
        assert_eq!(margins, None);
    }

    #[test]
    fn lid_margins_are_optional_and_checked_against_the_mesh() {
        let l = Landmarks::parse(format!("{{{CORNERS}}}").as_bytes(), 10).unwrap();
        assert_eq!(l.lid_margins, None);
        let json = format!(
            r#"{{{CORNERS}, "lid_margins": {{"left_upper": [4], "left_lower": [5], "right_upper": [6], "right_lower": [7]}}}}"#
        );
        let l = Landmarks::parse(json.as_bytes(), 10).unwrap();
        assert_eq!(l.lid_margins.unwrap().right_lower, vec![7]);
        let bad = json.replace("[7]", "[70]");
        let e = Landmarks::parse(bad.as_bytes(), 10).unwrap_err();
        assert_eq!(e.kind, TransferErrorKind::BadLandmarks);
        assert!(
            e.message.contains("lid_margins.right_lower names vertex 70") && e.message.contains("10 vertices"),
            "{e}"
        );
        let many: Vec<String> = (0..=MAX_MARGIN_VERTICES).map(|_| "4".to_string()).collect();
        let big = json.replace("[4]", &format!("[{}]", many.join(",")));
        let e = Landmarks::parse(big.as_bytes(), 10).unwrap_err();
        assert!(e.message.contains("at most 2000"), "{e}");
        let e = Landmarks::parse(json.replace("[5]", "[]").as_bytes(), 10).unwrap_err();
        assert!(e.message.contains("lid_margins.left_lower is empty"), "{e}");
        let e = Landmarks::parse(json.replace("left_upper", "upper_left").as_bytes(), 10).unwrap_err();
        assert!(e.message.contains("upper_left"), "{e}");
    }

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
