//! The eye region: the vertices of the aligned target that the registration moves onto the subject's skin.

use glam::Vec3;

use gazeskin_shared::model::SubjectModel;

use super::align::Alignment;
use super::analysis::MeshAnalysis;
use super::landmarks::LANDMARKS_HINT;
use super::{TransferError, TransferErrorKind, err};
use crate::bake::skull_domain;

/// Fewest vertices an eye region may have for the registration to mean anything.
const MIN_REGION_VERTICES: usize = 10;

/// The target's eye region.
#[derive(Clone, Debug)]
pub(crate) struct Region {
    /// The connected components that are the face's skin: those holding the eye corners, else the one with
    /// the most vertices in the region.
    pub skin_components: Vec<usize>,
    /// Per vertex, whether the registration moves it: skin, not an eyeball, within the subject's skin in the
    /// modeling-camera plane.
    pub active: Vec<bool>,
    /// How many are.
    pub n_active: usize,
}

impl Region {
    /// Whether vertex `i` is skin (of the skin components, not an eyeball), in the region or not.
    pub(crate) fn is_skin(&self, analysis: &MeshAnalysis, i: usize) -> bool {
        self.skin_components.contains(&analysis.component_of[i]) && !analysis.is_eyeball[i]
    }
}

/// The eye region of the aligned mesh (`aligned`, head frame): the skin component(s) within the subject's
/// skin in the modeling-camera plane, eyeball parts excluded.
pub(crate) fn eye_region(
    subject: &SubjectModel,
    analysis: &MeshAnalysis,
    alignment: &Alignment,
    aligned: &[Vec3],
) -> Result<Region, TransferError> {
    let n = aligned.len();
    let camera = subject.camera;
    let (dmin, dmax) = skull_domain(subject);
    let inside = |p: Vec3| {
        let (u, _) = camera.project(p);
        u.x >= dmin[0] && u.x <= dmax[0] && u.y >= dmin[1] && u.y <= dmax[1]
    };
    let skin_components: Vec<usize> = match alignment.corner_vertices {
        Some(c) => {
            let mut s: Vec<usize> = c.iter().map(|&v| analysis.component_of[v as usize]).collect();
            s.sort_unstable();
            s.dedup();
            s
        }
        None => {
            let mut best = (0usize, usize::MAX);
            for (ci, verts) in analysis.components.iter().enumerate() {
                let count =
                    verts.iter().filter(|&&v| !analysis.is_eyeball[v as usize] && inside(aligned[v as usize])).count();
                if count > best.0 {
                    best = (count, ci);
                }
            }
            vec![best.1]
        }
    };
    let active: Vec<bool> = (0..n)
        .map(|i| !analysis.is_eyeball[i] && skin_components.contains(&analysis.component_of[i]) && inside(aligned[i]))
        .collect();
    let n_active = active.iter().filter(|a| **a).count();
    if n_active < MIN_REGION_VERTICES {
        return Err(err(
            TransferErrorKind::RegistrationFailed,
            format!(
                "only {n_active} vertices of the mesh lie in the subject's eye region after alignment; check the \
                 landmarks (they must be the eye corners) or {LANDMARKS_HINT}"
            ),
        ));
    }
    Ok(Region { skin_components, active, n_active })
}
