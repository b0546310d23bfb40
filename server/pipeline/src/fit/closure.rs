//! Whether a subject model's lids close: the gap left between the upper and the lower lid margin of the skin
//! mesh at closing factor 0, along the whole fissure, for the full and the reduced path.
//!
//! The margins are the skin mesh's own: each eye's fissure is a boundary loop of the skin, split at its
//! corners (the loop's extreme vertices along head X) into an upper and a lower chain. The gap at one upper
//! margin vertex is its height above the lower chain at the same X (positive: open, negative: the lids
//! overlap), in mm.

use glam::{Vec2, Vec3};

use gazeskin_shared::fick::{gaze_direction, listing_torsion, try_direction_to_fick};
use gazeskin_shared::gaze::{ActionUnit, Eye, Gaze};
use gazeskin_shared::model::{ClosureReport, SubjectModel};

use crate::geometry::topology::boundary_loops;

/// One eye's fissure as two chains of skin vertices from the inner to the outer corner (corners excluded).
#[derive(Clone, Debug, PartialEq)]
pub struct Fissure {
    /// Upper margin vertices.
    pub upper: Vec<u32>,
    /// Lower margin vertices.
    pub lower: Vec<u32>,
}

/// The share of each end of the fissure (by X) where the gap is not measured: the corners, where the margins
/// meet by construction and their X order is not monotone.
const CORNER_SHARE: f32 = 0.08;

/// The fissure of each eye ([`Eye::BOTH`] order) in the subject's skin: the boundary loop nearest the globe
/// centre, split at its X extremes. `None` when the skin has no loop around an eye.
pub fn fissures(model: &SubjectModel) -> Option<[Fissure; 2]> {
    let skin = &model.skin;
    let triangles: Vec<[u32; 3]> = skin.triangles.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect();
    let loops = boundary_loops(model.n_vertices(), &triangles);
    let x = |v: u32| {
        let i = v as usize * 3;
        Vec3::new(skin.rest_x_mm[i], skin.rest_x_mm[i + 1], skin.rest_x_mm[i + 2])
    };
    let fissure = |eye: Eye| -> Option<Fissure> {
        let c = Vec3::from(model.eyes[eye.idx()].center_mm);
        let centroid = |l: &Vec<u32>| l.iter().map(|&v| x(v)).sum::<Vec3>() / l.len() as f32;
        let around = loops.iter().filter(|l| l.len() >= 6).min_by(|a, b| {
            let da = (centroid(a) - c).truncate().length();
            let db = (centroid(b) - c).truncate().length();
            da.total_cmp(&db)
        })?;
        if (centroid(around) - c).truncate().length() > model.eyes[eye.idx()].globe.sclera_radius_mm {
            return None;
        }
        split_at_corners(around, |v| x(v).truncate())
    };
    Some([fissure(Eye::Left)?, fissure(Eye::Right)?])
}

/// Splits a closed loop at its two X extremes into the chain above and the chain below, each ordered by X
/// away from the corner nearer the head's midline (X = 0).
fn split_at_corners(ring: &[u32], xy: impl Fn(u32) -> Vec2) -> Option<Fissure> {
    let n = ring.len();
    let by_x = |a: &usize, b: &usize| xy(ring[*a]).x.total_cmp(&xy(ring[*b]).x);
    let lo = (0..n).min_by(by_x)?;
    let hi = (0..n).max_by(by_x)?;
    let walk = |from: usize, to: usize| -> Vec<u32> {
        let mut out = Vec::new();
        let mut i = (from + 1) % n;
        while i != to {
            out.push(ring[i]);
            i = (i + 1) % n;
        }
        out
    };
    let (a, b) = (walk(lo, hi), walk(hi, lo));
    let mean_y = |c: &[u32]| c.iter().map(|&v| xy(v).y).sum::<f32>() / c.len().max(1) as f32;
    if a.is_empty() || b.is_empty() {
        return None;
    }
    let (mut upper, mut lower) = if mean_y(&a) > mean_y(&b) { (a, b) } else { (b, a) };
    let inner_first = xy(ring[lo]).x.abs() < xy(ring[hi]).x.abs();
    let x_of = |v: &u32| xy(*v).x;
    upper.sort_by(|p, q| x_of(p).total_cmp(&x_of(q)));
    lower.sort_by(|p, q| x_of(p).total_cmp(&x_of(q)));
    if !inner_first {
        upper.reverse();
        lower.reverse();
    }
    Some(Fissure { upper, lower })
}

/// The largest gap (mm) between the margins of `fissure` in posed modeling-camera positions `u` (`2 n`),
/// measured at the upper vertices away from the corners; `mm_per_u` converts. Negative when the lids overlap
/// everywhere.
pub fn max_gap_mm(fissure: &Fissure, u: &[f32], mm_per_u: f32) -> f32 {
    let at = |v: u32| Vec2::new(u[2 * v as usize], u[2 * v as usize + 1]);
    let mut lower: Vec<Vec2> = fissure.lower.iter().map(|&v| at(v)).collect();
    lower.sort_by(|a, b| a.x.total_cmp(&b.x));
    let (Some(first), Some(last)) = (lower.first(), lower.last()) else { return f32::NAN };
    let (x0, x1) = (first.x, last.x);
    let margin = (x1 - x0) * CORNER_SHARE;
    let lower_y = |x: f32| -> f32 {
        let k = lower.partition_point(|p| p.x < x).clamp(1, lower.len().max(2) - 1);
        let (a, b) = (lower[k - 1], lower[k.min(lower.len() - 1)]);
        let t = if b.x > a.x { ((x - a.x) / (b.x - a.x)).clamp(0.0, 1.0) } else { 0.0 };
        a.y + (b.y - a.y) * t
    };
    fissure
        .upper
        .iter()
        .map(|&v| at(v))
        .filter(|p| p.x > x0 + margin && p.x < x1 - margin)
        .map(|p| (p.y - lower_y(p.x)) * mm_per_u)
        .fold(f32::NEG_INFINITY, f32::max)
}

/// A pose with the lids shut, as the client would ask for it: both eyes fixating a point, closing factor 0
/// (or AU43 at full strength with the baseline apertures).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClosedPose {
    /// Short name for reports.
    pub name: &'static str,
    /// The point both eyes fixate (head frame, mm).
    pub fixation_mm: Vec3,
    /// Closed by AU43 at closing factor 1 instead of closing factor 0.
    pub by_au43: bool,
}

impl ClosedPose {
    /// The gaze vector of this pose for `model`: Fick angles towards the fixation from each globe centre
    /// (vergence), Listing's torsion, the apertures from the aperture model.
    pub fn gaze(&self, model: &SubjectModel) -> Gaze {
        let mut g = self.open_gaze(model);
        if self.by_au43 {
            g.set_au(ActionUnit::EyesClosed, 1.0);
            model.aperture.apply(&mut g, [1.0, 1.0]);
        } else {
            model.aperture.apply(&mut g, [0.0, 0.0]);
        }
        g
    }

    /// The same fixation with the eyes open (closing factor 1, no action unit).
    pub fn open_gaze(&self, model: &SubjectModel) -> Gaze {
        let mut g = Gaze::ZERO;
        for eye in Eye::BOTH {
            let c = Vec3::from(model.eyes[eye.idx()].center_mm);
            let (h, v) = try_direction_to_fick(self.fixation_mm - c).unwrap_or((0.0, 0.0));
            g.set_fick_radians(eye, h, v, listing_torsion(h, v));
        }
        model.aperture.apply(&mut g, [1.0, 1.0]);
        g
    }
}

/// The closed poses the report measures, as (name, horizontal and vertical angle of the fixation point in
/// degrees, its distance in mm, closed by AU43): primary gaze at the client's default distance, at a near
/// point and far away (the eyes' vergence changes), 25 degrees down, 20 to either side, and AU43.
pub const CLOSED_POSES: [(&str, f32, f32, f32, bool); 7] = [
    ("closed", 0.0, 0.0, 600.0, false),
    ("closed, near 300 mm", 0.0, 0.0, 300.0, false),
    ("closed, far 10 m", 0.0, 0.0, 10_000.0, false),
    ("closed, down 25", 0.0, -25.0, 600.0, false),
    ("closed, left 20", 20.0, 0.0, 600.0, false),
    ("closed, right 20", -20.0, 0.0, 600.0, false),
    ("AU43", 0.0, 0.0, 600.0, true),
];

/// [`CLOSED_POSES`] as poses.
pub fn closed_poses() -> Vec<ClosedPose> {
    CLOSED_POSES
        .iter()
        .map(|&(name, h_deg, v_deg, distance_mm, by_au43)| ClosedPose {
            name,
            fixation_mm: gaze_direction(h_deg.to_radians(), v_deg.to_radians()) * distance_mm,
            by_au43,
        })
        .collect()
}

/// The closure report of a fitted model over [`closed_poses`].
pub fn closure_report(model: &SubjectModel) -> ClosureReport {
    let (Some(fissures), Some(full)) = (fissures(model), model.full_evaluator()) else {
        return ClosureReport::default();
    };
    let reduced = model.reduced_evaluator();
    let scale = |eye: Eye| model.camera.mm_per_u_at(Vec3::from(model.eyes[eye.idx()].center_mm));
    let gap = |u: &[f32]| {
        Eye::BOTH.iter().map(|&eye| max_gap_mm(&fissures[eye.idx()], u, scale(eye))).fold(f32::NEG_INFINITY, f32::max)
    };
    let mut report = ClosureReport::default();
    for pose in closed_poses() {
        let g = pose.gaze(model);
        let r = gap(&reduced.positions(&g));
        let f = gap(&full.positions(&g));
        if report.reduced_max_gap_mm.is_none_or(|m| r > m) {
            report.reduced_max_gap_mm = Some(r);
            report.worst_pose = pose.name.to_string();
        }
        report.full_max_gap_mm = Some(report.full_max_gap_mm.map_or(f, |m| m.max(f)));
    }
    report
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ring_splits_into_upper_and_lower_chains_ordered_from_the_inner_corner() {
        // An ellipse around x = 30 (a left eye), 12 vertices counter-clockwise from the outer corner.
        let pts: Vec<Vec2> = (0..12)
            .map(|k| {
                let a = k as f32 / 12.0 * std::f32::consts::TAU;
                Vec2::new(30.0 + 12.0 * a.cos(), 4.0 * a.sin())
            })
            .collect();
        let ring: Vec<u32> = (0..12).collect();
        let f = split_at_corners(&ring, |v| pts[v as usize]).unwrap();
        assert_eq!(f.upper, vec![5, 4, 3, 2, 1]);
        assert_eq!(f.lower, vec![7, 8, 9, 10, 11]);
    }

    #[test]
    fn the_gap_is_the_largest_height_of_the_upper_chain_over_the_lower() {
        let f = Fissure { upper: vec![0, 1, 2], lower: vec![3, 4, 5] };
        let mut u = vec![0.0f32; 12];
        // Upper at x = 1, 2, 3 with heights 0.5, 1.0, 0.2; lower flat at 0 from x = 0 to 4.
        for (i, (x, y)) in [(1.0, 0.5), (2.0, 1.0), (3.0, 0.2), (0.0, 0.0), (2.0, 0.0), (4.0, 0.0)].iter().enumerate() {
            u[2 * i] = *x;
            u[2 * i + 1] = *y;
        }
        assert!((max_gap_mm(&f, &u, 2.0) - 2.0).abs() < 1e-6);
        // Overlapping lids: a negative gap.
        for i in 0..3 {
            u[2 * i + 1] = -0.3;
        }
        assert!((max_gap_mm(&f, &u, 1.0) + 0.3).abs() < 1e-6);
    }
}
