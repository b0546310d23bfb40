//! Eyeball parts of a target mesh (sphere fits), the parts that ride on them (a separate iris and cornea
//! layer), and lid shells along the lids over them (tear film, occlusion).

use glam::{DMat4, DVec3, DVec4, Vec3};

use super::*;
use crate::geometry::topology::DisjointSets;

/// A part (or a connected component of it) that fits a sphere like an eyeball.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EyeballFit {
    /// Index of the part in [`TargetMesh::parts`] that holds the eyeball.
    pub part: usize,
    /// Centre of the fitted sphere, in millimetres.
    pub center_mm: Vec3,
    /// Radius of the fitted sphere, in millimetres.
    pub radius_mm: f32,
    /// Root-mean-square distance of the vertices from the sphere, in millimetres.
    pub rms_mm: f32,
}

/// Eyeball radius range, in millimetres (adult globes are about 12 mm; stylised characters vary).
const EYEBALL_RADIUS_MM: RangeInclusive<f64> = 9.0..=16.0;

/// Largest sphere-fit rms as a fraction of the radius.
const EYEBALL_MAX_RELATIVE_RMS: f64 = 0.05;

/// "Closed-ish": the mean unit direction from the centre to the vertices must be shorter than this. A full
/// sphere gives 0, a hemisphere 0.5, a small cap nearly 1; an eyeball missing its cornea stays near 0.
const EYEBALL_MAX_MEAN_DIRECTION: f64 = 0.5;

/// Fewest vertices worth a sphere fit.
const EYEBALL_MIN_VERTICES: usize = 16;

/// Separation of the two eye centres along x, in millimetres (adult interpupillary distance is about 55 to 75).
const EYE_SEPARATION_MM: RangeInclusive<f64> = 40.0..=80.0;

/// Largest difference between the two radii, in millimetres.
const EYE_MAX_RADIUS_DIFFERENCE_MM: f64 = 2.0;

/// Largest difference between the two centres' heights (y), in millimetres.
const EYE_MAX_HEIGHT_DIFFERENCE_MM: f64 = 5.0;

/// Finds the two eyeballs: parts, or connected components within parts, that fit a sphere of radius 9 to 16 mm
/// with an rms below 5 % of the radius and cover more than a hemisphere; of those, the most symmetric pair
/// (centres on opposite sides of x = 0, 40 to 80 mm apart, radii within 2 mm, heights within 5 mm), scored by
/// the fits' rms plus the differences in radius, height and depth. Returns `[subject's left (+X), right (-X)]`,
/// or `None` when no such pair exists.
pub fn detect_eyeballs(mesh: &TargetMesh) -> Option<[EyeballFit; 2]> {
    let mut candidates = Vec::new();
    for part_idx in 0..mesh.parts.len() {
        for vertices in local_components(mesh.part_triangles(part_idx)) {
            if vertices.len() < EYEBALL_MIN_VERTICES {
                continue;
            }
            let points: Vec<DVec3> = vertices.iter().map(|&v| mesh.positions_mm[v as usize].as_dvec3()).collect();
            let Some(fit) = fit_sphere(&points) else { continue };
            if EYEBALL_RADIUS_MM.contains(&fit.radius)
                && fit.rms < EYEBALL_MAX_RELATIVE_RMS * fit.radius
                && fit.mean_direction < EYEBALL_MAX_MEAN_DIRECTION
            {
                candidates.push(EyeballFit {
                    part: part_idx,
                    center_mm: fit.center.as_vec3(),
                    radius_mm: fit.radius as f32,
                    rms_mm: fit.rms as f32,
                });
            }
        }
    }
    let mut best: Option<(f64, [EyeballFit; 2])> = None;
    for left in candidates.iter().filter(|c| c.center_mm.x > 0.0) {
        for right in candidates.iter().filter(|c| c.center_mm.x < 0.0) {
            let (l, r) = (left.center_mm.as_dvec3(), right.center_mm.as_dvec3());
            let d_radius = f64::from((left.radius_mm - right.radius_mm).abs());
            let d_height = (l.y - r.y).abs();
            if !EYE_SEPARATION_MM.contains(&(l.x - r.x))
                || d_radius > EYE_MAX_RADIUS_DIFFERENCE_MM
                || d_height > EYE_MAX_HEIGHT_DIFFERENCE_MM
            {
                continue;
            }
            let score = f64::from(left.rms_mm + right.rms_mm) + d_radius + d_height + (l.z - r.z).abs();
            if best.as_ref().is_none_or(|(best_score, _)| score < *best_score) {
                best = Some((score, [*left, *right]));
            }
        }
    }
    best.map(|(_, pair)| pair)
}

/// Largest angle from the eyeball's front axis (+Z) of a vertex of an attached part, in degrees (an iris of
/// 6 mm on a 12 mm globe spans about 30).
const ATTACHED_MAX_ANGLE_DEG: f32 = 45.0;

/// A front cap riding on the globe has a vertex within this angle (degrees) of the front axis: it covers the
/// pupil.
const ATTACHED_AXIS_DEG: f32 = 10.0;

/// The vertices of the parts other than `eye.part` that ride on that eyeball: parts whose every vertex lies
/// between 0.6 of its radius and 4 mm beyond it from its centre, and which either wrap round behind the centre
/// (another layer of the globe: ICT-FaceKit models iris and cornea as a second, inner sphere) or stay within 45
/// degrees of its front axis +Z and cover the pupil (an iris disc; lash cards along the margins do not). They must rotate with the globe. Lid-attached shells over the
/// fissure (tear film, occlusion, ICT's lacrimal fluid) lie only in front and reach farther round, so they
/// stay with the lids.
pub fn eyeball_attachments(mesh: &TargetMesh, eye: &EyeballFit) -> Vec<u32> {
    let cos_max = ATTACHED_MAX_ANGLE_DEG.to_radians().cos();
    let cos_axis = ATTACHED_AXIS_DEG.to_radians().cos();
    let (r_min, r_max) = (0.6 * eye.radius_mm, eye.radius_mm + 4.0);
    let mut out = Vec::new();
    for part_idx in (0..mesh.parts.len()).filter(|&p| p != eye.part) {
        let mut vertices: Vec<u32> = mesh.part_triangles(part_idx).iter().flatten().copied().collect();
        vertices.sort_unstable();
        vertices.dedup();
        let offsets = || vertices.iter().map(|&v| mesh.positions_mm[v as usize] - eye.center_mm);
        let in_band = offsets().all(|d| (r_min..=r_max).contains(&d.length()));
        let wraps = offsets().any(|d| d.z < 0.0);
        // A cap over the pupil: lash cards along the lid margins stay as close but never cross the axis.
        let over_pupil = offsets().any(|d| d.z >= cos_axis * d.length());
        let front_cap = offsets().all(|d| d.z >= cos_max * d.length()) && over_pupil;
        let rides = !vertices.is_empty() && in_band && (wraps || front_cap);
        if rides {
            out.extend(vertices);
        }
    }
    out.sort_unstable();
    out.dedup();
    out
}

/// Lid-attached shells over an eyeball's fissure (tear film, occlusion, ICT-FaceKit's lacrimal fluid):
/// connected pieces of the parts other than `eye.part` whose every vertex lies between 0.6 of its radius and
/// 4 mm beyond it from its centre, all in front of the centre, and which do not ride on the globe (see
/// [`eyeball_attachments`]). Artists run them along the lid margins from canthus to canthus, past the
/// caruncle that hides the eyeball at the inner corner. Each shell as the list of its vertices.
pub fn lid_shells(mesh: &TargetMesh, eye: &EyeballFit) -> Vec<Vec<u32>> {
    let cos_max = ATTACHED_MAX_ANGLE_DEG.to_radians().cos();
    let (r_min, r_max) = (0.6 * eye.radius_mm, eye.radius_mm + 4.0);
    let mut out = Vec::new();
    for part_idx in (0..mesh.parts.len()).filter(|&p| p != eye.part) {
        for vertices in local_components(mesh.part_triangles(part_idx)) {
            let offsets = || vertices.iter().map(|&v| mesh.positions_mm[v as usize] - eye.center_mm);
            let in_band = offsets().all(|d| (r_min..=r_max).contains(&d.length()));
            let in_front = offsets().all(|d| d.z > 0.0);
            let front_cap = offsets().all(|d| d.z >= cos_max * d.length());
            if !vertices.is_empty() && in_band && in_front && !front_cap {
                out.push(vertices);
            }
        }
    }
    out
}

/// Connected components of a set of triangles, as lists of the (global) vertices they use.
fn local_components(triangles: &[[u32; 3]]) -> Vec<Vec<u32>> {
    let mut vertices: Vec<u32> = triangles.iter().flatten().copied().collect();
    vertices.sort_unstable();
    vertices.dedup();
    let local = |v: u32| vertices.binary_search(&v).unwrap_or(0);
    let mut forest = DisjointSets::new(vertices.len());
    for t in triangles {
        forest.union(local(t[0]), local(t[1]));
        forest.union(local(t[0]), local(t[2]));
    }
    let mut component_of_root = vec![usize::MAX; vertices.len()];
    let mut components: Vec<Vec<u32>> = Vec::new();
    for (i, &v) in vertices.iter().enumerate() {
        let root = forest.find(i);
        if component_of_root[root] == usize::MAX {
            component_of_root[root] = components.len();
            components.push(Vec::new());
        }
        components[component_of_root[root]].push(v);
    }
    components
}

struct SphereFit {
    center: DVec3,
    radius: f64,
    rms: f64,
    /// Length of the mean unit vector from the centre to the points.
    mean_direction: f64,
}

/// Least-squares sphere: the algebraic fit (|p|^2 = 2 c.p + d, linear in c and d) refined by Gauss-Newton on
/// the geometric distances; in coordinates centred on the points' mean for conditioning.
fn fit_sphere(points: &[DVec3]) -> Option<SphereFit> {
    let n = points.len() as f64;
    let mean = points.iter().copied().sum::<DVec3>() / n;
    let q: Vec<DVec3> = points.iter().map(|&p| p - mean).collect();

    let mut ata = DMat4::ZERO;
    let mut atb = DVec4::ZERO;
    for p in &q {
        let row = DVec4::new(2.0 * p.x, 2.0 * p.y, 2.0 * p.z, 1.0);
        ata += outer(row, row);
        atb += row * p.length_squared();
    }
    if ata.determinant().abs() < 1e-12 {
        return None;
    }
    let x = ata.inverse() * atb;
    let mut center = x.truncate();
    let mut radius = (x.w + center.length_squared()).max(0.0).sqrt();

    for _ in 0..10 {
        let mut jtj = DMat4::ZERO;
        let mut jtr = DVec4::ZERO;
        for p in &q {
            let d = *p - center;
            let dist = d.length();
            if dist < 1e-12 {
                continue;
            }
            let residual = dist - radius;
            let row = (-d / dist).extend(-1.0);
            jtj += outer(row, row);
            jtr += row * residual;
        }
        if jtj.determinant().abs() < 1e-12 {
            break;
        }
        let step = jtj.inverse() * jtr;
        center -= step.truncate();
        radius -= step.w;
        if step.length() < 1e-9 {
            break;
        }
    }
    if !(radius.is_finite() && radius > 0.0 && center.is_finite()) {
        return None;
    }
    let mut sum_squared = 0.0;
    let mut direction_sum = DVec3::ZERO;
    for p in &q {
        let d = *p - center;
        sum_squared += (d.length() - radius).powi(2);
        direction_sum += d.normalize_or_zero();
    }
    Some(SphereFit {
        center: center + mean,
        radius,
        rms: (sum_squared / n).sqrt(),
        mean_direction: (direction_sum / n).length(),
    })
}

fn outer(a: DVec4, b: DVec4) -> DMat4 {
    DMat4::from_cols(a * b.x, a * b.y, a * b.z, a * b.w)
}
