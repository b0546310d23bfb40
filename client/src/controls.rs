//! What a user sets (gaze mode, fixation point, closing factor, action units, an expression preset) turned
//! into the gaze vector g, the same for the browser's controls and the native `render` command; and the
//! model's action units and expressions as the page lists them, so its controls offer exactly those.

use gazeskin_shared::fick::{listing_torsion, try_direction_to_fick};
use gazeskin_shared::gaze::EXPRESSION_TABLE;
use gazeskin_shared::model::{ApertureModel, EyeGeometry};
use gazeskin_shared::{ActionUnit, Expression, Eye, Gaze};
use glam::{Quat, Vec3};

/// The user's controls.
#[derive(Clone, Debug, PartialEq)]
pub struct Controls {
    /// The point both eyes fixate (world frame, mm; the head frame at rest). Each eye turns towards it from
    /// its own centre (vergence), with Listing's torsion.
    pub fixation_mm: Vec3,
    /// Closing factor c per eye: 1 open (the baseline aperture model), 0 closed.
    pub closing: [f32; 2],
    /// Action-unit strengths in [0, 1] (AU1, AU2, AU4, AU5, AU43, AU44).
    pub action_units: [f32; ActionUnit::COUNT],
    /// An expression preset and its intensity in [0, 1], added to the action units.
    pub expression: Option<(Expression, f32)>,
    /// Head rotation (world frame); the eyes counter-rotate so the fixation holds (vestibulo-ocular reflex).
    pub head_rotation: Quat,
}

impl Default for Controls {
    fn default() -> Self {
        Controls {
            fixation_mm: Vec3::new(0.0, 0.0, 600.0),
            closing: [1.0, 1.0],
            action_units: [0.0; ActionUnit::COUNT],
            expression: None,
            head_rotation: Quat::IDENTITY,
        }
    }
}

/// Largest Fick angle (radians) the eyes turn to, about the oculomotor range of 45 degrees.
pub const MAX_GAZE_RADIANS: f32 = 0.78;

impl Controls {
    /// The fixation point `distance_mm` in front of the face in the direction of Fick angles (radians).
    pub fn look_at_angles(horizontal: f32, vertical: f32, distance_mm: f32) -> Vec3 {
        gazeskin_shared::fick::gaze_direction(horizontal, vertical) * distance_mm
    }

    /// The gaze vector for these controls: Fick angles of each eye towards the fixation point in the head
    /// frame (after the head's rotation and about its neck pivot), Listing's torsion, apertures from the
    /// aperture model and the closing factors, then the action units.
    pub fn gaze(&self, eyes: &[EyeGeometry; 2], aperture: &ApertureModel, neck_pivot_mm: Vec3) -> Gaze {
        let mut g = Gaze::ZERO;
        // Into the head frame: undo the head's rotation about the neck pivot.
        let target = neck_pivot_mm + self.head_rotation.inverse() * (self.fixation_mm - neck_pivot_mm);
        for eye in Eye::BOTH {
            let c = Vec3::from(eyes[eye.idx()].center_mm);
            let (h, v) = try_direction_to_fick(target - c).unwrap_or((0.0, 0.0));
            let (h, v) = (h.clamp(-MAX_GAZE_RADIANS, MAX_GAZE_RADIANS), v.clamp(-MAX_GAZE_RADIANS, MAX_GAZE_RADIANS));
            g.set_fick_radians(eye, h, v, listing_torsion(h, v));
        }
        let mut aus = self.action_units;
        if let Some((expr, intensity)) = self.expression {
            for au in expr.action_units() {
                aus[au.idx()] = (aus[au.idx()] + intensity).clamp(0.0, 1.0);
            }
        }
        for au in ActionUnit::ALL {
            g.set_au(au, aus[au.idx()].clamp(0.0, 1.0));
        }
        aperture.apply(&mut g, self.closing.map(|c| c.clamp(0.0, 1.0)));
        g
    }
}

/// The action units the controls take, as JSON for the page, in gaze-vector order: `[{"idx", "facs_number",
/// "name", "label"}, ...]`, with `idx` the index into [`Controls::action_units`], `name` "AU1" and so on,
/// `label` the FACS name ("inner brow raiser").
pub fn action_units_json() -> String {
    let aus: Vec<serde_json::Value> = ActionUnit::ALL
        .iter()
        .map(|au| {
            serde_json::json!({
                "idx": au.idx(),
                "facs_number": au.facs_number(),
                "name": format!("AU{}", au.facs_number()),
                "label": au.facs_name(),
            })
        })
        .collect();
    serde_json::Value::from(aus).to_string()
}

/// The expression presets, as JSON for the page, in the order of the paper's table: `[{"name",
/// "action_units": [FACS numbers]}, ...]`; `name` is what [`Expression::try_from_name`] takes.
pub fn expressions_json() -> String {
    let expressions: Vec<serde_json::Value> = EXPRESSION_TABLE
        .iter()
        .map(|(e, aus)| {
            let numbers: Vec<u32> = aus.iter().map(|au| au.facs_number()).collect();
            serde_json::json!({ "name": e.name(), "action_units": numbers })
        })
        .collect();
    serde_json::Value::from(expressions).to_string()
}

#[cfg(test)]
mod tests {
    use super::*;
    use gazeskin_shared::synthetic;

    fn parse_list(json: &str) -> Vec<serde_json::Value> {
        serde_json::from_str(json).unwrap_or_else(|e| panic!("not a JSON array ({e}): {json}"))
    }

    #[test]
    fn the_page_gets_every_action_unit_with_its_index() {
        let aus = parse_list(&action_units_json());
        assert_eq!(aus.len(), ActionUnit::COUNT);
        for (i, entry) in aus.iter().enumerate() {
            let number = entry["facs_number"].as_u64().unwrap() as u32;
            let au = ActionUnit::try_from_facs_number(number).unwrap();
            assert_eq!(entry["idx"], au.idx(), "{entry}");
            assert_eq!(au.idx(), i, "gaze-vector order: {entry}");
            assert_eq!(entry["name"], format!("AU{number}"));
            assert_eq!(entry["label"], au.facs_name());
        }
    }

    // Regression: the page hard-coded its expression menu, and two of its names ("suspicion", "tiredness")
    // were not expressions of the model, so choosing them did nothing. Every name it gets now resolves.
    #[test]
    fn every_expression_the_page_lists_is_one_the_model_applies() {
        let expressions = parse_list(&expressions_json());
        assert_eq!(expressions.len(), Expression::ALL.len());
        for (entry, expected) in expressions.iter().zip(Expression::ALL) {
            let e = Expression::try_from_name(entry["name"].as_str().unwrap()).unwrap();
            assert_eq!(e, expected);
            let numbers: Vec<u32> = e.action_units().iter().map(|au| au.facs_number()).collect();
            assert_eq!(entry["action_units"], serde_json::json!(numbers), "{entry}");
        }
    }

    #[test]
    fn eyes_converge_on_a_near_point_and_keep_fixation_when_the_head_turns() {
        let model = synthetic::model(100, 4, 7, 1);
        let eyes = model.eyes;
        let near = Controls { fixation_mm: Vec3::new(0.0, 0.0, 250.0), ..Default::default() };
        let g = near.gaze(&eyes, &model.aperture, Vec3::ZERO);
        let (hl, hr) = (g.horizontal_radians(Eye::Left), g.horizontal_radians(Eye::Right));
        // The eyes sit at +-x: converging, each turns towards the midline.
        let lx = eyes[0].center_mm[0];
        assert!(lx.signum() * hl < 0.0 && hl * hr < 0.0, "left {hl}, right {hr}");
        // Turning the head 20 degrees to one side turns the eyes by about as much the other way.
        let far = Controls::default();
        let turned = Controls { head_rotation: Quat::from_rotation_y(0.35), ..far.clone() };
        let g0 = far.gaze(&eyes, &model.aperture, Vec3::ZERO);
        let g1 = turned.gaze(&eyes, &model.aperture, Vec3::ZERO);
        let dh = g1.horizontal_radians(Eye::Left) - g0.horizontal_radians(Eye::Left);
        // 0.05 rad: the eye's offset from the pivot makes the counter-rotation differ from the head's a little.
        assert!((dh + 0.35).abs() < 0.05, "counter-rotation {dh}");
    }
}
