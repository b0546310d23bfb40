//! The landmarks a user sends with a mesh (the four eye corners, optionally the lid margins), their JSON
//! form, and the checks that they can fix an alignment.

use glam::Vec3;
use serde::Deserialize;

use gazeskin_shared::error::excerpt;
use gazeskin_shared::model::Lid;

use super::{TransferError, TransferErrorKind, err};
use crate::geometry::nearest_vertex;
use crate::mesh::TargetMesh;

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
                    "landmarks JSON is not valid at line {} column {}: {}; {LANDMARKS_HINT}",
                    e.line(),
                    e.column(),
                    // serde quotes unknown field names and wrong strings whole.
                    excerpt(&e.to_string(), 300)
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

    pub(crate) fn named(&self) -> [(&'static str, LandmarkSpec); 4] {
        let c = &self.eye_corners;
        [
            ("left_outer", c.left_outer),
            ("left_inner", c.left_inner),
            ("right_inner", c.right_inner),
            ("right_outer", c.right_outer),
        ]
    }
}

/// The eye corners named by `l` (positions in mm, and vertices: a point landmark gives its nearest vertex), in
/// the order left outer, left inner, right inner, right outer.
pub(crate) fn landmark_corners(mesh: &TargetMesh, l: &Landmarks) -> ([Vec3; 4], [u32; 4]) {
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
pub(crate) fn check_corners(l: &Landmarks, pts: &[Vec3; 4]) -> Result<(), TransferError> {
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

#[cfg(test)]
mod tests {
    use super::*;

    const CORNERS: &str = r#""eye_corners": {"left_outer": 0, "left_inner": 1, "right_inner": 2, "right_outer": 3}"#;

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
}
