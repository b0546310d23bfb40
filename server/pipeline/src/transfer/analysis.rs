//! What a transfer needs to know of an uploaded mesh, found once: its eyeball parts and the parts that ride
//! on them, the lid shells, its connected components, and the eye corners and lid margins it shows.

use glam::Vec3;

use gazeskin_shared::target::VertexRole;

use super::fissure::{corners_from_eye_holes, corners_from_eyeballs};
use super::landmarks::{Landmarks, LidMargins};
use crate::geometry::connected_components;
use crate::mesh::{EyeballFit, TargetMesh, detect_eyeballs, eyeball_attachments, lid_shells};

/// The analysis of a target mesh that every transfer stage reads.
#[derive(Clone, Debug)]
pub struct MeshAnalysis {
    /// The mesh's eyeball parts (left eye at +X first), when it has two.
    pub eyeballs: Option<[EyeballFit; 2]>,
    /// Per eye, the vertices that move with its globe: the eyeball part and the parts riding on it (a
    /// separate iris and cornea layer), ascending.
    pub eyeball_vertices: [Vec<u32>; 2],
    /// Per vertex, whether it is in `eyeball_vertices`.
    pub is_eyeball: Vec<bool>,
    /// Per vertex, whether it belongs to a lid shell (tear film, occlusion) over an eyeball: served apart from
    /// the skin.
    pub is_shell: Vec<bool>,
    /// The connected components, as vertex lists.
    pub components: Vec<Vec<u32>>,
    /// Per vertex, its index in `components`.
    pub component_of: Vec<usize>,
    /// Eye corners of a symmetric pair of eye holes (left outer, left inner, right inner, right outer), when
    /// no landmarks are sent and the mesh has such holes.
    pub eye_hole_corners: Option<[u32; 4]>,
    /// The fissures seen in front of the eyeballs: their corners, and the lid margins when every lid shows
    /// enough of them. Found when the landmarks do not list the lid margins.
    pub fissures: Option<([u32; 4], Option<LidMargins>)>,
}

impl MeshAnalysis {
    /// Analyses `mesh`; what `landmarks` already say (corners, margins) is not searched for.
    pub fn of(mesh: &TargetMesh, landmarks: Option<&Landmarks>) -> MeshAnalysis {
        let n = mesh.positions_mm.len();
        let eyeballs = detect_eyeballs(mesh);
        let mut is_shell = vec![false; n];
        for e in eyeballs.iter().flatten() {
            for v in lid_shells(mesh, e).into_iter().flatten() {
                is_shell[v as usize] = true;
            }
        }
        let eyeball_vertices = match &eyeballs {
            Some(e) => e.map(|fit| riding_on(mesh, &fit)),
            None => [Vec::new(), Vec::new()],
        };
        let mut is_eyeball = vec![false; n];
        for &v in eyeball_vertices.iter().flatten() {
            is_eyeball[v as usize] = true;
        }
        let components = connected_components(n, &mesh.triangles);
        let mut component_of = vec![usize::MAX; n];
        for (c, verts) in components.iter().enumerate() {
            for &v in verts {
                component_of[v as usize] = c;
            }
        }
        let eye_hole_corners = match landmarks {
            Some(_) => None,
            None => corners_from_eye_holes(mesh, eyeballs.as_ref().map(|e| [e[0].center_mm, e[1].center_mm])),
        };
        let fissures = if landmarks.is_some_and(|l| l.lid_margins.is_some()) {
            None
        } else {
            eyeballs.as_ref().and_then(|e| corners_from_eyeballs(mesh, e))
        };
        MeshAnalysis {
            eyeballs,
            eyeball_vertices,
            is_eyeball,
            is_shell,
            components,
            component_of,
            eye_hole_corners,
            fissures,
        }
    }

    /// Marks the lid shells (tear film, occlusion: [`lid_shells`]) over the globes placed where a mesh without
    /// eyeball parts has its eyes (`globes`: centre and sclera radius in the file's coordinates, mm), which the
    /// analysis could not look for before the alignment placed them.
    pub(crate) fn mark_shells_over(&mut self, mesh: &TargetMesh, globes: [(Vec3, f32); 2]) {
        for (center_mm, radius_mm) in globes {
            let globe = EyeballFit { part: usize::MAX, center_mm, radius_mm, rms_mm: 0.0 };
            for v in lid_shells(mesh, &globe).into_iter().flatten() {
                self.is_shell[v as usize] = true;
            }
        }
    }

    /// The role of an eyeball vertex of eye `k` (0 = left).
    pub fn globe_role(k: usize) -> VertexRole {
        if k == 0 { VertexRole::LeftGlobe } else { VertexRole::RightGlobe }
    }
}

/// The vertices of an eyeball part and of the parts that ride on it, ascending.
fn riding_on(mesh: &TargetMesh, fit: &EyeballFit) -> Vec<u32> {
    let part = &mesh.parts[fit.part];
    let mut list: Vec<u32> = (part.first_vertex..part.first_vertex + part.n_vertices).collect();
    list.extend(eyeball_attachments(mesh, fit));
    list.sort_unstable();
    list.dedup();
    list
}
