//! Eyelashes: curved cards grown along a target's lid margins, and the card coordinates of the lash
//! material (`shaders/skin.wgsl`, `fs_lash`), for generated lashes and a mesh's own lash parts alike.
//!
//! A card is a ribbon rooted along one lid margin: one column of vertices per margin vertex, rows from the
//! root to the tip. Every vertex of a column rides on that margin vertex (role [`VertexRole::Lash`], the
//! anchor's pose inputs copied), so the lashes follow the lid through every pose (`crate::pose`). The
//! ribbon starts along the globe's outward direction and curls away from the fissure (up on the upper lid,
//! down on the lower); lengths follow the lid, longest a little outside its middle, and the upper lid gets
//! two layers. The material draws strands on the card from its coordinates (`uv`): x counts strands along
//! the margin (one unit per strand spacing), y runs from 0 at the root to 1 at the card's tip; each strand
//! ends at its own fraction of the card. Numbers: Thibaut et al. 2010, "Human eyelash characterization"
//! (Br. J. Dermatol. 162): 90 to 160 upper lashes 8 to 12 mm long in two to three rows, 75 to 80 lower ones
//! 6 to 8 mm long.

use glam::{Vec2, Vec3};

use crate::pose::PoseMesh;
use crate::target::{LidMarginLists, VertexRole};

/// The shape of one lid's lashes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LashStyle {
    /// Card length where the lid's lashes are longest (mm).
    pub length_mm: f32,
    /// Length at the corners, as a fraction of `length_mm`.
    pub corner_fraction: f32,
    /// Where along the lid (0 inner corner, 1 outer) the lashes are longest.
    pub peak_at: f32,
    /// Angle (degrees) of the root from the globe's outward direction toward the side away from the fissure.
    pub root_angle_deg: f32,
    /// How far the lash turns (degrees) from root to tip, away from the fissure.
    pub curl_deg: f32,
    /// Distance between neighbouring strands along the margin (mm).
    pub strand_spacing_mm: f32,
    /// Number of layers (rows of cards behind each other).
    pub layers: u32,
}

impl LashStyle {
    /// Upper lid: 90 to 160 lashes 8 to 12 mm long, in two to three rows (Thibaut et al. 2010).
    pub const UPPER: LashStyle = LashStyle {
        length_mm: 8.5,
        corner_fraction: 0.35,
        peak_at: 0.6,
        root_angle_deg: -5.0,
        curl_deg: 45.0,
        strand_spacing_mm: 0.42,
        layers: 2,
    };

    /// Lower lid: 75 to 80 lashes 6 to 8 mm long (Thibaut et al. 2010), in one row, turning down; drawn
    /// shorter (3.8 mm at most): at full length they hid the lower lid in frontal renders.
    pub const LOWER: LashStyle = LashStyle {
        length_mm: 3.8,
        corner_fraction: 0.3,
        peak_at: 0.6,
        root_angle_deg: 15.0,
        curl_deg: 20.0,
        strand_spacing_mm: 0.75,
        layers: 1,
    };

    /// Card length (mm) at fraction `f` of the way from the inner corner to the outer one.
    pub fn length_at(&self, f: f32) -> f32 {
        // f^p puts the peak of sin(pi f^p) at `peak_at`.
        let p = 0.5f32.ln() / self.peak_at.clamp(0.05, 0.95).ln();
        let bump = (std::f32::consts::PI * f.clamp(0.0, 1.0).powf(p)).sin().max(0.0).sqrt();
        self.length_mm * (self.corner_fraction + (1.0 - self.corner_fraction) * bump)
    }
}

/// Segments from the root to the tip of a card.
pub const CARD_ROWS: u32 = 5;

/// Strand spacing (mm) the card coordinates of a mesh's own lash part count in.
pub const OWN_LASH_SPACING_MM: f32 = 0.4;

/// Grows lashes on `mesh` along the covered margin vertices of `margins` (each list inner corner first) and
/// returns the triangles of the cards. Lids with fewer than three margin vertices get none.
pub fn grow(mesh: &mut PoseMesh, margins: &LidMarginLists) -> Vec<u32> {
    let mut triangles = Vec::new();
    for (lid, list) in margins.lids.iter().enumerate() {
        let upper = lid % 2 == 0;
        let style = if upper { LashStyle::UPPER } else { LashStyle::LOWER };
        let list: Vec<u32> =
            list.iter().copied().filter(|&v| mesh.roles.get(v as usize) == Some(&VertexRole::Covered)).collect();
        if list.len() < 3 {
            continue;
        }
        let frames = margin_frames(mesh, &list, upper);
        for layer in 0..style.layers {
            triangles.extend(card(mesh, (&list, &frames), &style, layer));
        }
    }
    triangles
}

/// Where a lash column stands: root, and the directions along the margin, out of the globe and away from
/// the fissure.
#[derive(Clone, Copy, Debug)]
struct MarginFrame {
    root: Vec3,
    along: Vec3,
    out: Vec3,
    away: Vec3,
    /// Arc length from the inner corner (mm).
    s_mm: f32,
}

fn margin_frames(mesh: &PoseMesh, list: &[u32], upper: bool) -> Vec<MarginFrame> {
    let p = |k: usize| mesh.positions[list[k] as usize];
    let n = list.len();
    let mut s_mm = 0.0;
    (0..n)
        .map(|k| {
            if k > 0 {
                s_mm += p(k).distance(p(k - 1));
            }
            let along = (p((k + 1).min(n - 1)) - p(k.saturating_sub(1))).normalize_or(Vec3::X);
            let c = mesh.globe_centers_mm[mesh.globe[list[k] as usize] as usize];
            let radial = (p(k) - c).normalize_or(Vec3::Z);
            // Out of the globe, square to the margin.
            let out = (radial - along * radial.dot(along)).normalize_or(Vec3::Z);
            let mut away = along.cross(out).normalize_or(Vec3::Y);
            if (away.y > 0.0) != upper {
                away = -away;
            }
            MarginFrame { root: p(k) + out * 0.5 + away * 0.1, along, out, away, s_mm }
        })
        .collect()
}

/// One layer of cards along a margin: appends its vertices to `mesh` and returns its triangles.
fn card(mesh: &mut PoseMesh, (list, frames): (&[u32], &[MarginFrame]), style: &LashStyle, layer: u32) -> Vec<u32> {
    let base = mesh.n_vertices() as u32;
    let total = frames.last().map_or(0.0, |f| f.s_mm).max(1e-3);
    let rows = CARD_ROWS;
    // A second layer stands a little behind the first, steeper and shorter, its strands between the first's.
    let (lift_deg, shorten, shift) = (10.0 * layer as f32, 1.0 - 0.2 * layer as f32, 0.5 * layer as f32);
    for (&anchor, f) in list.iter().zip(frames) {
        let fraction = f.s_mm / total;
        let length = style.length_at(fraction) * shorten;
        // The lashes fan out: the inner ones lean toward the nose, the outer ones outward.
        let sweep = 0.45 * (fraction - 0.45);
        let mut x = f.root - f.away * (0.25 * layer as f32);
        for j in 0..=rows {
            let t = j as f32 / rows as f32;
            let angle = (style.root_angle_deg + lift_deg + style.curl_deg * t).to_radians();
            let dir = (f.out * angle.cos() + f.away * angle.sin() + f.along * sweep).normalize();
            if j > 0 {
                x += dir * (length / rows as f32);
            }
            let normal = f.along.cross(dir).normalize_or(f.out);
            let normal = if normal.dot(f.out) < 0.0 { -normal } else { normal };
            let card_uv = Vec2::new(f.s_mm / style.strand_spacing_mm + shift, t);
            mesh.push_riding(anchor as usize, x, normal, card_uv);
        }
    }
    let column = rows + 1;
    let mut triangles = Vec::new();
    for k in 0..list.len() as u32 - 1 {
        for j in 0..rows {
            let a = base + k * column + j;
            let b = a + column;
            triangles.extend([a, b, b + 1, a, b + 1, a + 1]);
        }
    }
    triangles
}

/// Card coordinates for a mesh's own lash vertices (`lash`, riding on `anchor`), for a target whose lid
/// margins are unknown (with margins its lashes are grown instead, see [`PoseMesh::new`]): x its position
/// across the face in strand spacings, y its distance from its anchor over the longest such distance of the
/// lashes on the same globe and side of it.
pub fn own_card_coordinates(mesh: &PoseMesh, lash: &[u32], anchors: &[u32]) -> Vec<Vec2> {
    let key = |a: usize| {
        let c = mesh.globe_centers_mm[mesh.globe[a] as usize];
        2 * mesh.globe[a] as usize + usize::from(mesh.positions[a].y < c.y)
    };
    let dist = |v: u32, a: u32| mesh.positions[v as usize].distance(mesh.positions[a as usize]);
    let mut longest = [1e-3f32; 4];
    for (&v, &a) in lash.iter().zip(anchors) {
        let k = key(a as usize);
        longest[k] = longest[k].max(dist(v, a));
    }
    lash.iter()
        .zip(anchors)
        .map(|(&v, &a)| {
            let x = mesh.positions[v as usize].x / OWN_LASH_SPACING_MM;
            Vec2::new(x, (dist(v, a) / longest[key(a as usize)]).min(1.0))
        })
        .collect()
}

/// True when `margins` has a lid lashes can grow on (three or more vertices).
pub fn can_grow(margins: &LidMarginLists) -> bool {
    margins.lids.iter().any(|l| l.len() >= 3)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::transport;
    use crate::synthetic;

    #[test]
    fn lashes_grow_on_every_lid_pointing_away_from_the_fissure() {
        let (target, maps) = synthetic::target(25, 4);
        let mesh = PoseMesh::new(&target, &maps).unwrap();
        let n = target.n_vertices();
        let columns: usize =
            target.lid_margins.lids.iter().enumerate().map(|(l, m)| m.len() * if l % 2 == 0 { 2 } else { 1 }).sum();
        assert!(target.lid_margins.lids.iter().all(|m| m.len() >= 3), "{:?}", target.lid_margins);
        let grown = mesh.roles[n..].iter().filter(|&&r| r == VertexRole::Lash).count();
        assert_eq!(grown, columns * (CARD_ROWS as usize + 1));
        assert!(mesh.lash_triangles.iter().all(|&v| mesh.roles[v as usize] == VertexRole::Lash));
        assert!(mesh.triangles.iter().all(|&v| mesh.roles[v as usize] != VertexRole::Lash));
        // The first column of each lid: the tip stands above the root on an upper lid, below on a lower one,
        // and out from the globe.
        let mut first = n;
        for (lid, list) in target.lid_margins.lids.iter().enumerate() {
            let (root, tip) = (mesh.positions[first], mesh.positions[first + CARD_ROWS as usize]);
            let up = tip.y - root.y;
            assert!(if lid % 2 == 0 { up > 1.0 } else { up < -0.5 }, "lid {lid}: tip {up} mm above the root");
            let c = mesh.globe_centers_mm[lid / 2];
            assert!(tip.distance(c) > root.distance(c) + 0.4, "lid {lid}: the tip does not stand out from the globe");
            assert!(mesh.uvs[first].y == 0.0 && mesh.uvs[first + CARD_ROWS as usize].y == 1.0);
            first += list.len() * (CARD_ROWS as usize + 1) * if lid % 2 == 0 { 2 } else { 1 };
        }
    }

    #[test]
    fn a_lash_keeps_its_offset_from_its_anchor_turned_as_the_anchor_turns_about_the_globe() {
        let (target, maps) = synthetic::target(25, 4);
        let mesh = PoseMesh::new(&target, &maps).unwrap();
        let n = target.n_vertices();
        let anchor = target.lid_margins.lids[0][0] as usize;
        let mut g = synthetic::target_rest_gaze(&target);
        for (j, x) in g.0.iter_mut().enumerate() {
            *x += 0.4 * ((j as f32 * 1.7).sin());
        }
        let (mut p, mut normals) = (Vec::new(), Vec::new());
        mesh.pose_into(&maps, &g, &mut p, &mut normals);
        let c = mesh.globe_centers_mm[mesh.globe[anchor] as usize];
        let (rest, now) = (mesh.positions[anchor], p[anchor]);
        assert!(
            rest.distance(now) > 0.1,
            "the anchor did not move ({} mm): the test shows nothing",
            rest.distance(now)
        );
        for (k, (posed, at_rest)) in p.iter().zip(&mesh.positions).enumerate().skip(n).take(CARD_ROWS as usize + 1) {
            let expected = now + transport(rest - c, now - c, *at_rest - rest);
            assert!(posed.distance(expected) < 1e-3, "vertex {k}: {posed} against {expected}");
        }
    }

    #[test]
    fn lengths_peak_where_asked_and_stay_positive_at_the_corners() {
        for style in [LashStyle::UPPER, LashStyle::LOWER] {
            let (best, _) = (0..=100)
                .map(|i| (i as f32 / 100.0, style.length_at(i as f32 / 100.0)))
                .fold((0.0, 0.0), |acc, (f, l)| if l > acc.1 { (f, l) } else { acc });
            assert!((best - style.peak_at).abs() < 0.03, "peak at {best}, asked {}", style.peak_at);
            assert!((style.length_at(0.0) - style.length_mm * style.corner_fraction).abs() < 1e-4);
            assert!((style.length_at(best) - style.length_mm).abs() < 1e-3);
        }
    }
}
