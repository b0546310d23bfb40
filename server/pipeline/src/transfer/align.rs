//! Alignment: the similarity transform that brings a target mesh into the subject's head frame (mm), from the
//! landmarks' eye corners, else the corners found in the mesh (eye holes, fissures in front of its eyeballs),
//! else its eyeball centres.

use glam::{Mat3, Mat4, Vec3};

use gazeskin_shared::model::SubjectModel;

use super::analysis::MeshAnalysis;
use super::fissure::{corners_from_eye_holes, eyes_shut};
use super::landmarks::{LANDMARKS_HINT, Landmarks, check_corners, landmark_corners};
use super::{TransferError, TransferErrorKind, err};
use crate::geometry::similarity;
use crate::mesh::{EyeballFit, TargetMesh, detect_eyeballs, eyeball_attachments, lid_shells};

/// Scales of the alignment a transfer accepts: beyond them the "eye corners" are not a face's.
const SCALE_RANGE: std::ops::RangeInclusive<f32> = 0.3..=3.0;

/// How a target mesh was aligned to the subject.
#[derive(Clone, Debug)]
pub struct Alignment {
    /// From the file's coordinates (mm) to the subject's head frame.
    pub file_to_head: Mat4,
    /// Its uniform scale.
    pub scale: f32,
    /// What fixed it: "landmarks", "eye holes", "eyeball rims" or "eyeballs".
    pub how: &'static str,
    /// The eye-corner vertices it used (left outer, left inner, right inner, right outer), if any.
    pub corner_vertices: Option<[u32; 4]>,
}

/// The mesh in the subject's head frame.
#[derive(Clone, Debug)]
pub struct AlignedMesh {
    /// Positions (mm, head frame).
    pub positions: Vec<Vec3>,
    /// Unit normals, rotated with them.
    pub normals: Vec<Vec3>,
}

impl Alignment {
    /// `mesh` moved by this alignment.
    pub fn apply(&self, mesh: &TargetMesh) -> AlignedMesh {
        let rot = Mat3::from_mat4(self.file_to_head) / self.scale;
        AlignedMesh {
            positions: mesh.positions_mm.iter().map(|p| self.file_to_head.transform_point3(*p)).collect(),
            normals: mesh.normals.iter().map(|nm| (rot * *nm).normalize_or_zero()).collect(),
        }
    }
}

/// Aligns `mesh` to the subject whose eye corners are `subject_corners` (see the module docs for the order of
/// the sources tried).
pub(crate) fn align(
    subject: &SubjectModel,
    subject_corners: &[Vec3; 4],
    mesh: &TargetMesh,
    analysis: &MeshAnalysis,
    landmarks: Option<&Landmarks>,
) -> Result<Alignment, TransferError> {
    let found = analysis
        .eye_hole_corners
        .map(|c| (c, "eye holes"))
        .or_else(|| analysis.fissures.as_ref().map(|(c, _)| (*c, "eyeball rims")));
    let alignment = if let Some(l) = landmarks {
        from_landmarks(mesh, l, subject_corners)?
    } else if let Some((c, how)) = found {
        from_found_corners(mesh, c, how, subject_corners)?
    } else if let Some(e) = &analysis.eyeballs {
        from_eyeball_centres(subject, [e[0].center_mm, e[1].center_mm])?
    } else {
        return Err(eye_region_not_found());
    };
    if !SCALE_RANGE.contains(&alignment.scale) {
        return Err(err(
            TransferErrorKind::BadLandmarks,
            format!(
                "aligning the eye corners needs a scale of {:.2}; check that the landmarks are the eye corners",
                alignment.scale
            ),
        ));
    }
    Ok(alignment)
}

fn with_scale(file_to_head: Mat4, how: &'static str, corner_vertices: Option<[u32; 4]>) -> Alignment {
    Alignment { file_to_head, scale: file_to_head.x_axis.truncate().length(), how, corner_vertices }
}

/// From the landmarks' eye corners (checked to fix an alignment).
fn from_landmarks(mesh: &TargetMesh, l: &Landmarks, subject_corners: &[Vec3; 4]) -> Result<Alignment, TransferError> {
    let (pts, verts) = landmark_corners(mesh, l);
    check_corners(l, &pts)?;
    let m = similarity(&pts, subject_corners).ok_or_else(|| {
        err(TransferErrorKind::BadLandmarks, "the four eye corners are degenerate (coincident or collinear)")
    })?;
    Ok(with_scale(m, "landmarks", Some(verts)))
}

/// From eye-corner vertices found in the mesh.
fn from_found_corners(
    mesh: &TargetMesh,
    corners: [u32; 4],
    how: &'static str,
    subject_corners: &[Vec3; 4],
) -> Result<Alignment, TransferError> {
    let pts = corners.map(|v| mesh.positions_mm[v as usize]);
    let m = similarity(&pts, subject_corners).ok_or_else(|| {
        err(TransferErrorKind::EyeRegionNotFound, format!("eye corners found but degenerate; {LANDMARKS_HINT}"))
    })?;
    Ok(with_scale(m, how, Some(corners)))
}

/// From the two eyeball centres and the mesh's up axis (+Y, the convention of the meshes people export).
fn from_eyeball_centres(subject: &SubjectModel, centres: [Vec3; 2]) -> Result<Alignment, TransferError> {
    let from = [centres[0], centres[1], centres[0] + Vec3::Y * 10.0];
    let to_c = [Vec3::from_array(subject.eyes[0].center_mm), Vec3::from_array(subject.eyes[1].center_mm)];
    let s = to_c[0].distance(to_c[1]) / from[0].distance(from[1]).max(1e-3);
    let to = [to_c[0], to_c[1], to_c[0] + Vec3::Y * 10.0 * s];
    let m = similarity(&from, &to).ok_or_else(|| err(TransferErrorKind::EyeRegionNotFound, LANDMARKS_HINT))?;
    Ok(with_scale(m, "eyeballs", None))
}

fn eye_region_not_found() -> TransferError {
    err(
        TransferErrorKind::EyeRegionNotFound,
        format!(
            "cannot find the eye region: the mesh has no separate eyeball parts and no eye holes (its eyes are \
             covered by triangles); {LANDMARKS_HINT}"
        ),
    )
}

/// Whether `mesh` has any triangle that is not part of its eyeballs (`e`), of the parts riding on them or of a
/// lid shell over them.
fn has_skin(mesh: &TargetMesh, e: &[EyeballFit; 2]) -> bool {
    let mut not_skin = vec![false; mesh.positions_mm.len()];
    for fit in e {
        let part = &mesh.parts[fit.part];
        for v in part.first_vertex..part.first_vertex + part.n_vertices {
            not_skin[v as usize] = true;
        }
        for v in eyeball_attachments(mesh, fit).into_iter().chain(lid_shells(mesh, fit).into_iter().flatten()) {
            not_skin[v as usize] = true;
        }
    }
    mesh.triangles.iter().any(|t| t.iter().any(|&v| !not_skin[v as usize]))
}

/// Checks, cheaply and before any work, that `mesh` can be aligned: landmarks are given, or the mesh has eye
/// holes or eyeball parts to find the eyes by.
pub fn check_alignable(mesh: &TargetMesh, landmarks: Option<&Landmarks>) -> Result<(), TransferError> {
    let eyeballs = detect_eyeballs(mesh);
    if let Some(e) = &eyeballs
        && !has_skin(mesh, e)
    {
        return Err(err(
            TransferErrorKind::NoSkin,
            "the mesh is eyeballs only: it has two eyeball parts and no skin in front of them, so there are no lids \
             to animate; upload the whole head (or at least the face around the eyes) with its eyeballs",
        ));
    }
    if let Some(e) = &eyeballs
        && eyes_shut(mesh, e)
    {
        return Err(err(
            TransferErrorKind::EyesClosed,
            "the mesh's eyes are closed: no opening shows in front of one of its eyeballs, and the model needs the \
             character's open neutral pose to animate its lids from; export the mesh with its eyes open",
        ));
    }
    if let Some(l) = landmarks {
        return check_corners(l, &landmark_corners(mesh, l).0);
    }
    if eyeballs.is_some() || corners_from_eye_holes(mesh, None).is_some() {
        return Ok(());
    }
    Err(eye_region_not_found())
}
