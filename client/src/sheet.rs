//! A contact sheet of the standard poses zoomed on the eyes (`gazeskin-client sheet`), with the figures a roles
//! render gives per pose: how much of each globe stays visible and whether the background shows through; and
//! from the CPU pose, how far the posed lid margins stray from a smooth curve.

use gazeskin_shared::model::{ApertureModel, EyeGeometry};
use gazeskin_shared::pose::{PoseMaps, PoseMesh};
use gazeskin_shared::{ActionUnit, Expression, Gaze};
use glam::{DMat3, DVec3, Vec2, Vec3};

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
    /// The lid edge's largest deviation from a smooth curve (mm, [`lid_edge_deviation_mm`]); `None` where
    /// the target's margins are unknown or not measured.
    pub lid_edge_mm: Option<f32>,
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
                lid_edge_mm: None,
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

/// The figures as a table: pose, visible globe per half, see-through pixels, lid edge deviation.
pub fn figures_table(figures: &[PoseFigures]) -> String {
    let fraction = |f: Option<f32>| f.map_or_else(|| "-".to_string(), |f| format!("{:.1} %", 100.0 * f));
    let mm = |f: Option<f32>| f.map_or_else(|| "-".to_string(), |f| format!("{f:.3}"));
    let mut out = String::from(
        "| pose | globe visible, image left | globe visible, image right | see-through px | lid edge, mm |\n",
    );
    out.push_str("| --- | --- | --- | --- | --- |\n");
    for f in figures {
        out.push_str(&format!(
            "| {} | {} | {} | {} | {} |\n",
            f.pose.name,
            fraction(f.visible_globe[0]),
            fraction(f.visible_globe[1]),
            f.see_through_pixels,
            mm(f.lid_edge_mm)
        ));
    }
    out
}

/// How far the lid margins of `mesh` posed at `g` (the CPU reference of the vertex shader) stray from a smooth
/// curve, seen from the front: for each margin vertex with two neighbours on each side, a parabola fitted by
/// least squares to those five in the frame of their end-to-end chord, and the vertex's distance from it; the
/// largest over every lid (mm). A lid of any smooth shape, arched, flattened shut or steep at a canthus,
/// reads a few hundredths; a saw-toothed or kinked edge reads about half its teeth. `None` where no lid has
/// [`EDGE_WINDOW`] vertices.
pub fn lid_edge_deviation_mm(mesh: &PoseMesh, maps: &PoseMaps, g: &Gaze) -> Option<f32> {
    let frame = mesh.frame(g);
    mesh.lid_margins
        .lids
        .iter()
        .filter(|lid| lid.len() >= EDGE_WINDOW)
        .map(|lid| {
            let points: Vec<Vec2> = lid.iter().map(|&v| mesh.vertex(maps, &frame, v as usize).0.truncate()).collect();
            edge_deviation(&points)
        })
        .reduce(f32::max)
}

/// Vertices of the window [`lid_edge_deviation_mm`] fits each parabola to.
pub const EDGE_WINDOW: usize = 5;

/// Over the points of a polyline with two neighbours each side, the largest distance from the parabola fitted
/// to the five (see [`lid_edge_deviation_mm`]).
fn edge_deviation(points: &[Vec2]) -> f32 {
    points.windows(EDGE_WINDOW).map(parabola_residual).fold(0.0, f32::max)
}

/// The middle point's distance from the least-squares parabola of `window`, in the frame of the chord from
/// its first point to its last.
fn parabola_residual(window: &[Vec2]) -> f32 {
    let (a, b) = (window[0], window[window.len() - 1]);
    let axis = (b - a).normalize_or(Vec2::X);
    let half = (0.5 * a.distance(b)).max(1e-4) as f64;
    let centre = 0.5 * (a + b);
    let local: Vec<(f64, f64)> = window
        .iter()
        .map(|p| {
            let q = *p - centre;
            (q.dot(axis) as f64 / half, axis.perp_dot(q) as f64)
        })
        .collect();
    // Normal equations of y = c0 + c1 t + c2 t^2: (B^T B) c = B^T y.
    let (mut normal, mut rhs) = (DMat3::ZERO, DVec3::ZERO);
    for &(t, y) in &local {
        let basis = DVec3::new(1.0, t, t * t);
        normal += DMat3::from_cols(basis * basis.x, basis * basis.y, basis * basis.z);
        rhs += basis * y;
    }
    if normal.determinant().abs() < 1e-12 {
        return 0.0;
    }
    let c = normal.inverse() * rhs;
    let (t, y) = local[window.len() / 2];
    (y - (c.x + t * (c.y + t * c.z))).abs() as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A lid margin 30 mm wide and `height` mm high, in 1 mm steps.
    fn lid(height: f32) -> Vec<Vec2> {
        (0..=30)
            .map(|i| {
                let x = i as f32 - 15.0;
                Vec2::new(x, height * (1.0 - (x / 15.0).powi(2)))
            })
            .collect()
    }

    #[test]
    fn edge_deviation_reads_smooth_lids_small_and_teeth_large() {
        // Arched open, nearly shut, and tilted: smooth, whatever the shape.
        for points in [lid(5.0), lid(0.3), lid(5.0).iter().map(|p| Vec2::new(p.x, p.y + 0.2 * p.x)).collect()] {
            let smooth = edge_deviation(&points);
            assert!(smooth < 0.05, "{smooth}");
        }
        // Every other vertex 0.3 mm off: the saw-tooth the default head's slit had.
        let teeth: Vec<Vec2> =
            lid(5.0).iter().enumerate().map(|(i, p)| *p + Vec2::new(0.0, if i % 2 == 0 { 0.3 } else { 0.0 })).collect();
        let rough = edge_deviation(&teeth);
        assert!(rough > 0.12, "{rough}");
        // One vertex kinked 1 mm out of line: about half of it (the parabola follows the rest).
        let mut kink = lid(5.0);
        kink[10].y += 1.0;
        let kinked = edge_deviation(&kink);
        assert!(kinked > 0.45, "{kinked}");
    }
}
