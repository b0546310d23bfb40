//! Figures of the transfer report that tell a bad transfer from a good one, measured on the finished target
//! as the client poses it (the CPU reference of the vertex shader): how much of each globe the lids leave
//! visible at closure, seen from the front, and the gap left between the bound lid margins.

use glam::{Vec2, Vec3};

use gazeskin_shared::gaze::Eye;
use gazeskin_shared::model::SubjectModel;
use gazeskin_shared::pose::{PoseMaps, PoseMesh};
use gazeskin_shared::target::{TargetModel, VertexRole};

use super::landmarks::LidMargins;
use crate::fit::closure::{ClosedPose, Fissure, closed_poses, max_gap_mm};
use crate::geometry::{CellGrid, PlaneTriangle};

/// Cell size (mm) of the front view the visible globe area is counted in.
const VIEW_CELL_MM: f32 = 0.1;

/// What the closed pose leaves open.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ClosureFigures {
    /// Per eye (left first), the share of the globe's area visible from the front at rest that stays visible
    /// with the lids closed.
    pub visible_globe_fraction: Vec<f32>,
    /// The largest gap (mm) between the bound upper and lower margin vertices at closure.
    pub lid_gap_mm: Option<f32>,
}

/// The closure figures of `target` at the subject's primary closed pose (closing factor 0, fixating 600 mm
/// ahead), `margins` the target's lid margins and `bound` which of their vertices are bound margin to margin.
pub fn closure_figures(
    target: &TargetModel,
    maps: &PoseMaps,
    subject: &SubjectModel,
    (margins, bound): (Option<&LidMargins>, &[bool]),
) -> Result<ClosureFigures, gazeskin_shared::FormatError> {
    let mesh = PoseMesh::new(target, maps)?;
    let pose: ClosedPose = closed_poses()[0];
    let g_closed = pose.gaze(subject);
    let (mut rest, mut closed, mut normals) = (Vec::new(), Vec::new(), Vec::new());
    mesh.pose_into(maps, &pose.open_gaze(subject), &mut rest, &mut normals);
    mesh.pose_into(maps, &g_closed, &mut closed, &mut normals);
    let visible_globe_fraction = Eye::BOTH
        .iter()
        .filter_map(|&eye| {
            let at_rest = visible_globe_cells(&mesh, &rest, eye);
            (at_rest > 0).then(|| visible_globe_cells(&mesh, &closed, eye) as f32 / at_rest as f32)
        })
        .collect();
    let lid_gap_mm = margins.and_then(|m| {
        let u = gazeskin_shared::ReducedEvaluator::new(&target.reduced).positions(&g_closed);
        let lists = m.lists();
        let keep = |l: &[u32]| -> Vec<u32> { l.iter().copied().filter(|&v| bound[v as usize]).collect() };
        Eye::BOTH
            .iter()
            .map(|&eye| {
                let k = 2 * eye.idx();
                let f = Fissure { upper: keep(lists[k].2), lower: keep(lists[k + 1].2) };
                let scale = target.camera.mm_per_u_at(Vec3::from(target.eyes[eye.idx()].center_mm));
                max_gap_mm(&f, &u, scale)
            })
            .filter(|g| g.is_finite())
            .reduce(f32::max)
    });
    Ok(ClosureFigures { visible_globe_fraction, lid_gap_mm })
}

/// Cells of a front view (looking down -Z, orthographic) over `eye`'s globe silhouette where the globe is the
/// front-most surface, for posed `positions`.
fn visible_globe_cells(mesh: &PoseMesh, positions: &[Vec3], eye: Eye) -> usize {
    let c = mesh.globe_centers_mm[eye.idx()];
    let r = mesh.globe_shapes[eye.idx()].sclera_radius_mm + 1.0;
    let grid =
        CellGrid::with_cell_size(c.truncate() - Vec2::splat(r), c.truncate() + Vec2::splat(r), VIEW_CELL_MM, 1024);
    let mut depth = vec![f32::NEG_INFINITY; grid.width * grid.height];
    let mut globe = vec![false; grid.width * grid.height];
    let own = if eye == Eye::Left { VertexRole::LeftGlobe } else { VertexRole::RightGlobe };
    for t in mesh.triangles.chunks_exact(3) {
        let p = [t[0], t[1], t[2]].map(|v| positions[v as usize]);
        let Some(tri) = PlaneTriangle::new(p.map(|q| (q.truncate(), q.z))) else { continue };
        let is_globe = mesh.roles[t[0] as usize] == own;
        grid.rasterize(&tri, 1e-4, |cell, z| {
            if z > depth[cell] {
                depth[cell] = z;
                globe[cell] = is_globe;
            }
        });
    }
    globe.iter().filter(|&&g| g).count()
}
