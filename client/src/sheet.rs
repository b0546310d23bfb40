//! A contact sheet of the standard poses zoomed on the eyes (`gazeskin-client sheet`), with the figures a roles
//! render gives per pose: how much of each globe stays visible and whether the background shows through.

use gazeskin_shared::model::{ApertureModel, EyeGeometry};
use gazeskin_shared::{ActionUnit, Expression};
use glam::Vec3;

use crate::controls::Controls;
use crate::headless::{Headless, HeadlessError};
use crate::renderer::{FrameInput, NECK_PIVOT_MM, Shading, View};
use crate::roles::{RoleImage, visible_globe_fraction};

/// One pose of the sheet.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Short name, printed in the sheet's table.
    pub name: &'static str,
    /// Horizontal gaze (degrees, positive to the character's left).
    pub horizontal_deg: f32,
    /// Vertical gaze (degrees, positive up).
    pub vertical_deg: f32,
    /// Closing factor c.
    pub closing: f32,
    /// An expression at full intensity.
    pub expression: Option<Expression>,
    /// One action unit at full strength.
    pub action_unit: Option<ActionUnit>,
}

const REST: Pose =
    Pose { name: "rest", horizontal_deg: 0.0, vertical_deg: 0.0, closing: 1.0, expression: None, action_unit: None };

/// The standard poses, in the sheet's reading order (rows of [`COLUMNS`]).
pub const STANDARD_POSES: [Pose; 9] = [
    REST,
    Pose { name: "left 25", horizontal_deg: 25.0, ..REST },
    Pose { name: "right 25", horizontal_deg: -25.0, ..REST },
    Pose { name: "up 20", vertical_deg: 20.0, ..REST },
    Pose { name: "down 20", vertical_deg: -20.0, ..REST },
    Pose { name: "closing 0.5", closing: 0.5, ..REST },
    Pose { name: "closing 0", closing: 0.0, ..REST },
    Pose { name: "surprise", expression: Some(Expression::Surprise), ..REST },
    Pose { name: "AU4", action_unit: Some(ActionUnit::BrowLowerer), ..REST },
];

/// Cells per row of the sheet.
pub const COLUMNS: usize = 3;

/// Pixels between cells.
const GAP: u32 = 4;

impl Pose {
    /// The gaze vector of this pose for the target's eyes and the subject's aperture model.
    pub fn gaze(&self, eyes: &[EyeGeometry; 2], aperture: &ApertureModel) -> gazeskin_shared::Gaze {
        let mut controls = Controls {
            fixation_mm: Controls::look_at_angles(
                self.horizontal_deg.to_radians(),
                self.vertical_deg.to_radians(),
                600.0,
            ),
            closing: [self.closing; 2],
            expression: self.expression.map(|e| (e, 1.0)),
            ..Default::default()
        };
        if let Some(au) = self.action_unit {
            controls.action_units[au.idx()] = 1.0;
        }
        controls.gaze(eyes, aperture, NECK_PIVOT_MM)
    }
}

/// The figures of one pose, from its roles render.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseFigures {
    /// The pose.
    pub pose: Pose,
    /// Share of each globe's pixels at rest still visible (the image's left half first: the character's
    /// right eye), `None` where no globe shows at rest.
    pub visible_globe: [Option<f32>; 2],
    /// Background pixels enclosed by the face (see-through).
    pub see_through_pixels: usize,
}

/// A rendered sheet: RGBA8 pixels and the figures per pose.
#[derive(Clone, Debug)]
pub struct Sheet {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// RGBA8 pixels, row 0 at the top.
    pub rgba: Vec<u8>,
    /// One entry per pose of [`STANDARD_POSES`].
    pub figures: Vec<PoseFigures>,
}

/// What the sheet is rendered from: the uploaded target's eyes and the subject's aperture model.
pub struct SheetScene<'a> {
    /// The target's eyes (centres and globe shapes).
    pub eyes: &'a [EyeGeometry; 2],
    /// The subject's aperture model.
    pub aperture: &'a ApertureModel,
}

/// One frame of `pose` at `shading`, `width x height`, framed on the eyes.
fn render_pose(
    headless: &mut Headless,
    scene: &SheetScene<'_>,
    pose: &Pose,
    shading: Shading,
    (width, height): (u32, u32),
) -> Result<Vec<u8>, HeadlessError> {
    let g = pose.gaze(scene.eyes, scene.aperture);
    let centres = scene.eyes.map(|e| Vec3::from(e.center_mm));
    let view = View::eyes(centres, width as f32 / height as f32);
    headless.renderer().set_shading(shading);
    let rgba = headless.render(&FrameInput { gaze: &g, deformation: true, view }, width, height);
    headless.renderer().set_shading(Shading::Lit);
    rgba
}

/// The roles figures of every standard pose, against the rest pose.
pub fn pose_figures(
    headless: &mut Headless,
    scene: &SheetScene<'_>,
    cell: (u32, u32),
) -> Result<Vec<PoseFigures>, HeadlessError> {
    let roles = |headless: &mut Headless, pose: &Pose| -> Result<RoleImage, HeadlessError> {
        Ok(RoleImage::from_rgba(cell.0, cell.1, &render_pose(headless, scene, pose, Shading::Roles, cell)?))
    };
    let rest = roles(headless, &REST)?;
    STANDARD_POSES
        .iter()
        .map(|pose| {
            let image = roles(headless, pose)?;
            Ok(PoseFigures {
                pose: *pose,
                visible_globe: visible_globe_fraction(&rest, &image),
                see_through_pixels: image.see_through_pixels(),
            })
        })
        .collect()
}

/// Renders the standard poses into one sheet of [`COLUMNS`] cells per row, each `cell` pixels, at `shading`.
pub fn render_sheet(
    headless: &mut Headless,
    scene: &SheetScene<'_>,
    cell: (u32, u32),
    shading: Shading,
) -> Result<Sheet, HeadlessError> {
    let rows = STANDARD_POSES.len().div_ceil(COLUMNS) as u32;
    let width = COLUMNS as u32 * cell.0 + (COLUMNS as u32 - 1) * GAP;
    let height = rows * cell.1 + (rows - 1) * GAP;
    let mut rgba = [128u8, 128, 128, 255].repeat((width * height) as usize);
    for (i, pose) in STANDARD_POSES.iter().enumerate() {
        let frame = render_pose(headless, scene, pose, shading, cell)?;
        let x0 = (i % COLUMNS) as u32 * (cell.0 + GAP);
        let y0 = (i / COLUMNS) as u32 * (cell.1 + GAP);
        for y in 0..cell.1 {
            let src = (y * cell.0 * 4) as usize;
            let dst = (((y0 + y) * width + x0) * 4) as usize;
            rgba[dst..dst + (cell.0 * 4) as usize].copy_from_slice(&frame[src..src + (cell.0 * 4) as usize]);
        }
    }
    let figures = pose_figures(headless, scene, cell)?;
    Ok(Sheet { width, height, rgba, figures })
}

/// The figures as a table: pose, visible globe per half, see-through pixels.
pub fn figures_table(figures: &[PoseFigures]) -> String {
    let fraction = |f: Option<f32>| f.map_or_else(|| "-".to_string(), |f| format!("{:.1} %", 100.0 * f));
    let mut out = String::from("| pose | globe visible, image left | globe visible, image right | see-through px |\n");
    out.push_str("| --- | --- | --- | --- |\n");
    for f in figures {
        out.push_str(&format!(
            "| {} | {} | {} | {} |\n",
            f.pose.name,
            fraction(f.visible_globe[0]),
            fraction(f.visible_globe[1]),
            f.see_through_pixels
        ));
    }
    out
}
