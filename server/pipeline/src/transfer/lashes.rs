//! Eyelashes: small separate pieces of the mesh along the lid margins (ICT-FaceKit's lash cards, the lash
//! strips of game heads), recognised and bound to ride on the lid margin instead of being treated as skin.
//!
//! A piece is a lash piece when it is a connected component that is not the face's skin, not an eyeball or
//! a part riding on one, not a lid shell (tear film, occlusion), has at most [`MAX_PIECE_VERTICES`] vertices,
//! and lies along one eye's fissure: within [`NEAR_MARGIN_MM`] of its lid margins in the front view (head X,
//! Y), with at least [`OUTSIDE_SHARE`] of its vertices outside the fissure (lashes stand out over the lids;
//! shells lie inside the opening, behind them). Each lash vertex rides on the nearest bound vertex of the lid
//! its piece is nearer to.

use glam::{Vec2, Vec3};

use gazeskin_shared::target::{LashBinding, VertexRole};

use super::analysis::MeshAnalysis;
use super::bind::MarginPoint;
use super::landmarks::LidMargins;
use super::region::Region;
use crate::geometry::polygon_contains;

/// Most vertices of one lash piece (ICT-FaceKit's cards have 114).
const MAX_PIECE_VERTICES: usize = 2000;

/// How far (mm, front view) every vertex of a lash piece lies from its eye's lid margins at most: lashes
/// are up to 12 mm long (ICT-FaceKit's upper cards reach 11 mm beyond its margins).
const NEAR_MARGIN_MM: f32 = 15.0;

/// Least share of a lash piece's vertices outside the fissure in the front view.
const OUTSIDE_SHARE: f32 = 0.2;

/// One eye's lid margins in the front view: the upper and lower margin vertices from the inner corner out.
struct Fissure {
    upper: Vec<u32>,
    lower: Vec<u32>,
    /// The closed outline: upper margin out, lower margin back, in head X, Y.
    outline: Vec<Vec2>,
}

impl Fissure {
    fn new(upper: &[u32], lower: &[u32], corners: (u32, u32), xy: &dyn Fn(u32) -> Vec2) -> Fissure {
        let (inner, outer) = corners;
        let along = |v: &u32| (xy(*v) - xy(inner)).dot(xy(outer) - xy(inner));
        let (mut up, mut lo) = (upper.to_vec(), lower.to_vec());
        up.sort_by(|a, b| along(a).total_cmp(&along(b)));
        lo.sort_by(|a, b| along(b).total_cmp(&along(a)));
        let outline =
            std::iter::once(inner).chain(up.iter().copied()).chain([outer]).chain(lo.iter().copied()).map(xy).collect();
        Fissure { upper: up, lower: lo, outline }
    }

    fn contains(&self, p: Vec2) -> bool {
        polygon_contains(self.outline.len(), |i| self.outline[i], p)
    }

    /// Distance from `p` to the outline.
    fn distance(&self, p: Vec2) -> f32 {
        let n = self.outline.len();
        (0..n)
            .map(|i| {
                let (a, b) = (self.outline[i], self.outline[(i + 1) % n]);
                let ab = b - a;
                let f = ((p - a).dot(ab) / ab.length_squared().max(1e-9)).clamp(0.0, 1.0);
                p.distance(a + f * ab)
            })
            .fold(f32::INFINITY, f32::min)
    }
}

/// Finds the lash pieces of the aligned mesh (`aligned`, head frame) and binds each lash vertex to the
/// nearest pinned margin vertex of its piece's lid (`pins`: the margin vertices bound on the subject's
/// margin). Sets their role to [`VertexRole::Lash`]. Empty without margins or corners.
pub(crate) fn bind_lashes(
    aligned: &[Vec3],
    analysis: &MeshAnalysis,
    region: &Region,
    (margins, corners): (Option<&LidMargins>, Option<[u32; 4]>),
    pins: &[Option<MarginPoint>],
    roles: &mut [VertexRole],
) -> LashBinding {
    let (Some(m), Some(c)) = (margins, corners) else { return LashBinding::default() };
    let xy = |v: u32| aligned[v as usize].truncate();
    let pinned = |list: &[u32]| -> Vec<u32> { list.iter().copied().filter(|&v| pins[v as usize].is_some()).collect() };
    // Corners: left outer, left inner, right inner, right outer.
    let fissures = [
        Fissure::new(&pinned(&m.left_upper), &pinned(&m.left_lower), (c[1], c[0]), &xy),
        Fissure::new(&pinned(&m.right_upper), &pinned(&m.right_lower), (c[2], c[3]), &xy),
    ];
    let mut pairs: Vec<(u32, u32)> = Vec::new();
    for (k, piece) in analysis.components.iter().enumerate() {
        // A piece of fewer than three vertices draws nothing: vertices no triangle uses (a mesh's eyeballs
        // exported without their faces leave them).
        if region.skin_components.contains(&k) || piece.len() > MAX_PIECE_VERTICES || piece.len() < 3 {
            continue;
        }
        if piece.iter().any(|&v| analysis.is_eyeball[v as usize] || analysis.is_shell[v as usize]) {
            continue;
        }
        let Some(f) = fissures.iter().find(|f| is_lash_piece(piece, f, &xy)) else { continue };
        let centroid = piece.iter().map(|&v| aligned[v as usize]).sum::<Vec3>() / piece.len() as f32;
        let nearest = |list: &[u32], p: Vec3| {
            list.iter().copied().min_by(|&a, &b| {
                aligned[a as usize].distance_squared(p).total_cmp(&aligned[b as usize].distance_squared(p))
            })
        };
        let lid_distance =
            |list: &[u32]| nearest(list, centroid).map_or(f32::INFINITY, |v| aligned[v as usize].distance(centroid));
        let lid = if lid_distance(&f.upper) <= lid_distance(&f.lower) { &f.upper } else { &f.lower };
        for &v in piece {
            if let Some(a) = nearest(lid, aligned[v as usize]) {
                pairs.push((v, a));
            }
        }
    }
    pairs.sort_unstable();
    for &(v, _) in &pairs {
        roles[v as usize] = VertexRole::Lash;
    }
    LashBinding { vertices: pairs.iter().map(|p| p.0).collect(), anchors: pairs.iter().map(|p| p.1).collect() }
}

/// Whether `piece` runs along fissure `f` as lashes do (see the module docs).
fn is_lash_piece(piece: &[u32], f: &Fissure, xy: &dyn Fn(u32) -> Vec2) -> bool {
    if f.upper.is_empty() || f.lower.is_empty() {
        return false;
    }
    let near = piece.iter().all(|&v| f.contains(xy(v)) || f.distance(xy(v)) <= NEAR_MARGIN_MM);
    let outside = piece.iter().filter(|&&v| !f.contains(xy(v))).count();
    near && outside as f32 >= OUTSIDE_SHARE * piece.len() as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fissure_outline_contains_its_opening_and_measures_distance_to_its_margins() {
        // An almond from x = 0 to 30, upper margin at y = +5, lower at -4.
        let pts: Vec<Vec2> = vec![
            Vec2::new(0.0, 0.0),
            Vec2::new(30.0, 0.0),
            Vec2::new(10.0, 5.0),
            Vec2::new(20.0, 5.0),
            Vec2::new(10.0, -4.0),
            Vec2::new(20.0, -4.0),
        ];
        let xy = |v: u32| pts[v as usize];
        let f = Fissure::new(&[3, 2], &[4, 5], (0, 1), &xy);
        assert_eq!(f.upper, vec![2, 3]);
        assert_eq!(f.lower, vec![5, 4]);
        assert!(f.contains(Vec2::new(15.0, 0.0)));
        assert!(!f.contains(Vec2::new(15.0, 7.0)));
        assert!((f.distance(Vec2::new(15.0, 7.0)) - 2.0).abs() < 1e-5);
        // A card standing over the upper lid is a lash piece; one inside the opening (a tear film) is not.
        let card: Vec<Vec2> = (0..10).map(|i| Vec2::new(8.0 + 1.5 * i as f32, 4.5 + (i % 2) as f32 * 3.0)).collect();
        let film: Vec<Vec2> = (0..10).map(|i| Vec2::new(8.0 + 1.5 * i as f32, 0.5 * (i % 2) as f32)).collect();
        let all: Vec<Vec2> = pts.iter().chain(&card).chain(&film).copied().collect();
        let xy_all = |v: u32| all[v as usize];
        let card_ids: Vec<u32> = (6..16).collect();
        let film_ids: Vec<u32> = (16..26).collect();
        assert!(is_lash_piece(&card_ids, &f, &xy_all));
        assert!(!is_lash_piece(&film_ids, &f, &xy_all));
    }
}
