//! The subject model: the three linear models of the paper (section 4.2), their PCA-reduced form
//! (section 6), the geometry the client needs, and the fit report.
//!
//! With `g` the generalized gaze vector (`gaze`), `c` the closing factor of one eye and `a(g)` the aperture
//! inputs `[g1, g2, 1, AU1, AU2, AU4, AU5, AU43, AU44]` of that eye:
//!
//! - aperture model (eq. 1 with its affine and action-unit terms): `[g4, g5] = c * A_eye * a(g)`; the first
//!   two columns of `A_eye` are the paper's A; `c = 0` puts both lid margins on the closed-lid plane;
//! - eyelid shape model (eq. 2 with an intercept): `l = l0 + L g`;
//! - skin motion model (eq. 3 with an intercept and blend-shape terms): `u = u_c + M [l; a]`, where `a` are
//!   the six action-unit strengths of g. The paper's M acts on l alone; the six extra columns are what its
//!   section 4.1 describes ("AUs are used in a similar way as blend shapes"): brow motion of AU1, AU2 and AU4
//!   barely changes the lid margins, so no function of l alone can carry it;
//! - reduced form (eq. 4): `e = W g`, `u = u0 + U e`. With `L~ = [L; S]` (S selects the action units of g),
//!   U holds the leading principal directions of `M L~` under the capture's distribution of g,
//!   `W = U^T M L~`, and `u0 = u_c + M [l0; 0] + (I - U U^T) M L~ g_mean` absorbs every affine term, so that
//!   the client's `u = u0 + U W g` has exactly the paper's form.
//!
//! Layouts: u is interleaved per vertex `(u_x0, u_y0, u_x1, ...)` in modeling-camera coordinates; l is
//! lid-major in [`Lid::ALL`] order, then control point (medial canthus first), then (x, y), also in
//! modeling-camera coordinates. Matrices are column-major ([`Matrix`]).

use serde::{Deserialize, Serialize};

use crate::camera::ModelingCamera;
use crate::error::{FormatError, FormatErrorKind};
use crate::gaze::{ActionUnit, Eye, GAZE_LAYOUT_VERSION, GAZE_LEN};
use crate::globe::GlobeShape;
use crate::matrix::{Matrix, f32_bytes};

/// Number of inputs of one eye's aperture model: g1, g2, a constant 1, and the six action units.
pub const APERTURE_INPUTS: usize = 3 + ActionUnit::COUNT;

/// Fewest and most spline control points per lid (paper: 17 to 22 capture the margin faithfully).
pub const CONTROL_POINTS_RANGE: std::ops::RangeInclusive<u32> = 4..=64;

/// Most skin vertices a model may have (a cap against hostile documents, far above the 25k of a head).
pub const MAX_VERTICES: u32 = 1 << 20;

/// The four eyelids, in the order of the stacked lid vector l.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Lid {
    /// Upper lid of the left eye.
    LeftUpper,
    /// Lower lid of the left eye.
    LeftLower,
    /// Upper lid of the right eye.
    RightUpper,
    /// Lower lid of the right eye.
    RightLower,
}

impl Lid {
    /// All lids in l order.
    pub const ALL: [Lid; 4] = [Lid::LeftUpper, Lid::LeftLower, Lid::RightUpper, Lid::RightLower];

    /// Position in l order.
    pub fn idx(self) -> usize {
        self as usize
    }

    /// The eye this lid belongs to.
    pub fn eye(self) -> Eye {
        match self {
            Lid::LeftUpper | Lid::LeftLower => Eye::Left,
            Lid::RightUpper | Lid::RightLower => Eye::Right,
        }
    }

    /// True for the upper lids.
    pub fn is_upper(self) -> bool {
        matches!(self, Lid::LeftUpper | Lid::RightUpper)
    }
}

/// The skin mesh of the model (the captured subject mesh), at rest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SkinMesh {
    /// Number of vertices n_v.
    pub n_vertices: u32,
    /// Rest positions in modeling-camera coordinates, `2 n_v`, interleaved.
    #[serde(with = "f32_bytes")]
    pub rest_u: Vec<f32>,
    /// Rest positions in physical space (head coordinates, mm), `3 n_v`, interleaved.
    #[serde(with = "f32_bytes")]
    pub rest_x_mm: Vec<f32>,
    /// Skin-atlas coordinates in [0, 1]^2, `2 n_v`, interleaved.
    #[serde(with = "f32_bytes")]
    pub atlas_uv: Vec<f32>,
    /// Triangles as vertex indices, three per triangle, counter-clockwise seen from the front (+Z).
    pub triangles: Vec<u32>,
}

/// A triangle mesh in physical space (mm), such as the skull surface.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TriMesh {
    /// Vertex positions, `3 n`, interleaved.
    #[serde(with = "f32_bytes")]
    pub positions_mm: Vec<f32>,
    /// Triangles as vertex indices, three per triangle.
    pub triangles: Vec<u32>,
}

/// One eye's rigid geometry.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EyeGeometry {
    /// Centre of rotation of the globe (head coordinates, mm).
    pub center_mm: [f32; 3],
    /// Shape of the globe in its own frame.
    pub globe: GlobeShape,
    /// Height (head Y, mm) of the closed-lid reference plane that the apertures g4, g5 are measured from.
    pub closed_plane_y_mm: f32,
}

/// The baseline aperture model (eq. 1), one 2 x [`APERTURE_INPUTS`] matrix per eye (left, right).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ApertureModel {
    /// `A_eye` for the left and the right eye: rows (g4, g5), columns as [`APERTURE_INPUTS`] documents.
    pub eyes: [Matrix; 2],
}

/// The PCA-reduced skin motion model (eq. 4) that the client downloads.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReducedModel {
    /// u0, `2 n_v`: the skin at g = 0 with every affine term folded in (see the module docs).
    #[serde(with = "f32_bytes")]
    pub u0: Vec<f32>,
    /// U, `2 n_v x k`, orthonormal columns.
    pub u: Matrix,
    /// W, `k x 16`.
    pub w: Matrix,
}

impl ReducedModel {
    /// Number of principal components k.
    pub fn n_components(&self) -> usize {
        self.w.n_rows()
    }
}

/// The eyelid shape model (eq. 2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LidShapeModel {
    /// Control points per lid (the same for all four lids).
    pub n_control_points: u32,
    /// l0, `n_l = 4 * n_control_points * 2`.
    #[serde(with = "f32_bytes")]
    pub l0: Vec<f32>,
    /// L, `n_l x 16`.
    pub l: Matrix,
}

impl LidShapeModel {
    /// Length of the stacked lid vector l.
    pub fn n_lid_coords(&self) -> usize {
        4 * self.n_control_points as usize * 2
    }
}

/// Inputs of the skin motion model besides the lid coordinates: the action-unit strengths.
pub const SKIN_AU_INPUTS: usize = ActionUnit::COUNT;

/// The skin motion model (eq. 3).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SkinMotionModel {
    /// u_c, `2 n_v`.
    #[serde(with = "f32_bytes")]
    pub u_c: Vec<f32>,
    /// M, `2 n_v x (n_l + 6)`: columns for the lid coordinates l, then for AU1, AU2, AU4, AU5, AU43, AU44.
    pub m: Matrix,
}

/// The unreduced models and the skull, kept on the server (not needed by the browser client).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FullModel {
    /// Eyelid shape model L.
    pub lids: LidShapeModel,
    /// Skin motion model M.
    pub skin_motion: SkinMotionModel,
    /// The skull surface of the eye region with the sockets closed (physical space, mm).
    pub skull: TriMesh,
}

/// RMS and maximum of a per-point error, in mm.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ErrorStat {
    /// Root mean square over all points and frames (mm).
    pub rms_mm: f32,
    /// Largest single-point error (mm).
    pub max_mm: f32,
}

/// How the number of principal components was chosen, and what it costs.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PcaReport {
    /// Number of components kept, k.
    pub n_components: u32,
    /// Fraction of the variance of `M L g` that k had to explain at least.
    pub variance_threshold: f32,
    /// Cumulative explained-variance fraction for 1, 2, ... components (all of them, not only k).
    pub cumulative_explained_variance: Vec<f32>,
    /// RMS per-vertex truncation error of k components over the capture's distribution of g (mm).
    pub truncation_rms_mm: f32,
    /// The paper's case: explained fraction of 4 components when g holds gaze and aperture only (AUs 0).
    pub gaze_aperture_only_explained_at_4: f32,
}

/// Held-out errors of the frames of one kind (what the subject was asked to do).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct KindError {
    /// The frame kind as the capture set names it (`Gaze`, `Blink`, `Pose`).
    pub kind: String,
    /// Held-out frames of this kind.
    pub n_frames: u32,
    /// Reduced path `u0 + U W g` vs measured skin, over these frames.
    pub reduced_path: ErrorStat,
}

/// The fit report: how well the model predicts frames held out from the fit.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FitReport {
    /// Frames the models were fitted to.
    pub n_train_frames: u32,
    /// Frames held out and used only for the errors below.
    pub n_held_out_frames: u32,
    /// Tracking noise (standard deviation per coordinate, mm) that the capture set declares, 0 if unknown.
    pub declared_tracking_noise_mm: f32,
    /// Ridge weight chosen for the eyelid shape fit (on standardized inputs).
    pub ridge_lambda_lids: f32,
    /// Ridge weight chosen for the skin motion fit (on standardized inputs).
    pub ridge_lambda_skin: f32,
    /// Aperture model: predicted vs measured g4, g5 on held-out open-eye frames.
    pub aperture: ErrorStat,
    /// Eyelid shape model: `L g` vs measured control points.
    pub lid_shape: ErrorStat,
    /// Skin motion model alone: `M l` from measured l vs measured skin.
    pub skin_motion: ErrorStat,
    /// Full path `g -> l -> u` vs measured skin.
    pub full_path: ErrorStat,
    /// Reduced path `u0 + U W g` vs measured skin.
    pub reduced_path: ErrorStat,
    /// The reduced-path error split by frame kind.
    pub reduced_path_by_kind: Vec<KindError>,
    /// Principal components.
    pub pca: PcaReport,
    /// Whether the lids close: the gap left between the lid margins of the skin at closing factor 0.
    #[serde(default)]
    pub closure: ClosureReport,
}

/// The largest gap (mm) between the upper and the lower lid margin of the subject's skin over a set of
/// closed poses (closing factor 0 at several gazes and fixation distances, and AU43), measured at every
/// margin vertex away from the corners: positive is a slit, negative lids that press together. `None` when
/// the skin has no fissure loop around each eye (nothing to measure).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ClosureReport {
    /// The reduced path `u0 + U W g`, what the client draws.
    pub reduced_max_gap_mm: Option<f32>,
    /// The full path `g -> l -> u`.
    pub full_max_gap_mm: Option<f32>,
    /// The closed pose of the reduced path's largest gap.
    pub worst_pose: String,
}

/// Everything known about one subject: what the server stores and, without `full`, what the client gets.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SubjectModel {
    /// Human-readable subject name.
    pub name: String,
    /// The gaze-vector layout the matrices were fitted for ([`GAZE_LAYOUT_VERSION`]).
    pub gaze_layout_version: u32,
    /// The modeling camera P.
    pub camera: ModelingCamera,
    /// The captured subject's skin mesh.
    pub skin: SkinMesh,
    /// The two globes, left then right.
    pub eyes: [EyeGeometry; 2],
    /// Skin thickness over the globe (mm) for the eyelid push-out; `FACTS.md`: about 0.5 mm at the lid.
    pub lid_skin_thickness_mm: f32,
    /// Baseline aperture model A.
    pub aperture: ApertureModel,
    /// Reduced skin model U, W, u0.
    pub reduced: ReducedModel,
    /// Unreduced models and the skull; `None` in the client's download.
    pub full: Option<FullModel>,
    /// How the model was fitted and how good it is.
    pub report: FitReport,
}

impl SubjectModel {
    /// Number of skin vertices n_v.
    pub fn n_vertices(&self) -> usize {
        self.skin.n_vertices as usize
    }

    /// The same model without the unreduced part: what the browser client downloads.
    pub fn to_reduced(&self) -> SubjectModel {
        SubjectModel { full: None, ..self.clone() }
    }

    /// Checks every shape, range and number; the decoder runs this, so a decoded model is always valid.
    pub fn validate(&self) -> Result<(), FormatError> {
        if self.gaze_layout_version != GAZE_LAYOUT_VERSION {
            return Err(FormatError::new(
                FormatErrorKind::UnsupportedVersion,
                format!(
                    "gaze_layout_version is {}, this build knows only {GAZE_LAYOUT_VERSION}; refit the model \
                     from its capture set with this build",
                    self.gaze_layout_version
                ),
            ));
        }
        if !self.camera.is_valid() {
            return Err(bad(FormatErrorKind::OutOfRange, "camera.matrix", "P must be finite and invertible"));
        }
        let n = self.skin.n_vertices;
        if n == 0 || n > MAX_VERTICES {
            return Err(bad(
                FormatErrorKind::OutOfRange,
                "skin.n_vertices",
                &format!("{n} is outside 1..={MAX_VERTICES}"),
            ));
        }
        let n = n as usize;
        check_len("skin.rest_u", self.skin.rest_u.len(), 2 * n)?;
        check_len("skin.rest_x_mm", self.skin.rest_x_mm.len(), 3 * n)?;
        check_len("skin.atlas_uv", self.skin.atlas_uv.len(), 2 * n)?;
        check_finite("skin.rest_u", &self.skin.rest_u)?;
        check_finite("skin.rest_x_mm", &self.skin.rest_x_mm)?;
        check_finite("skin.atlas_uv", &self.skin.atlas_uv)?;
        check_triangles("skin.triangles", &self.skin.triangles, n)?;
        for (i, eye) in self.eyes.iter().enumerate() {
            let path = format!("eyes[{i}]");
            check_finite(&path, &eye.center_mm)?;
            check_finite(&path, &[eye.closed_plane_y_mm])?;
            if !eye.globe.is_valid() {
                return Err(bad(
                    FormatErrorKind::OutOfRange,
                    &format!("{path}.globe"),
                    "radii must be positive with limbus < cornea < sclera",
                ));
            }
        }
        if !(self.lid_skin_thickness_mm.is_finite() && (0.0..=10.0).contains(&self.lid_skin_thickness_mm)) {
            return Err(bad(FormatErrorKind::OutOfRange, "lid_skin_thickness_mm", "must be in [0, 10] mm"));
        }
        for (i, a) in self.aperture.eyes.iter().enumerate() {
            check_matrix(&format!("aperture.eyes[{i}]"), a, Some(2), Some(APERTURE_INPUTS))?;
        }
        let r = &self.reduced;
        check_len("reduced.u0", r.u0.len(), 2 * n)?;
        check_finite("reduced.u0", &r.u0)?;
        let k = r.w.n_rows();
        if k == 0 || k > GAZE_LEN {
            return Err(bad(
                FormatErrorKind::Shape,
                "reduced.w",
                &format!("has {k} rows (components); k must be in 1..={GAZE_LEN}"),
            ));
        }
        check_matrix("reduced.w", &r.w, Some(k), Some(GAZE_LEN))?;
        check_matrix("reduced.u", &r.u, Some(2 * n), Some(k))?;
        if let Some(full) = &self.full {
            let cps = full.lids.n_control_points;
            if !CONTROL_POINTS_RANGE.contains(&cps) {
                return Err(bad(
                    FormatErrorKind::OutOfRange,
                    "full.lids.n_control_points",
                    &format!("{cps} is outside {CONTROL_POINTS_RANGE:?}"),
                ));
            }
            let n_l = full.lids.n_lid_coords();
            check_len("full.lids.l0", full.lids.l0.len(), n_l)?;
            check_finite("full.lids.l0", &full.lids.l0)?;
            check_matrix("full.lids.l", &full.lids.l, Some(n_l), Some(GAZE_LEN))?;
            check_len("full.skin_motion.u_c", full.skin_motion.u_c.len(), 2 * n)?;
            check_finite("full.skin_motion.u_c", &full.skin_motion.u_c)?;
            check_matrix("full.skin_motion.m", &full.skin_motion.m, Some(2 * n), Some(n_l + SKIN_AU_INPUTS))?;
            let p = &full.skull.positions_mm;
            if !p.len().is_multiple_of(3) {
                return Err(bad(FormatErrorKind::Shape, "full.skull.positions_mm", "length is not a multiple of 3"));
            }
            check_finite("full.skull.positions_mm", p)?;
            check_triangles("full.skull.triangles", &full.skull.triangles, p.len() / 3)?;
        }
        Ok(())
    }
}

fn bad(kind: FormatErrorKind, path: &str, what: &str) -> FormatError {
    FormatError::new(kind, format!("model field {path}: {what}"))
}

fn check_len(path: &str, got: usize, expect: usize) -> Result<(), FormatError> {
    if got == expect {
        Ok(())
    } else {
        Err(bad(FormatErrorKind::Shape, path, &format!("has {got} values, the shapes around it need {expect}")))
    }
}

fn check_finite(path: &str, values: &[f32]) -> Result<(), FormatError> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(bad(
            FormatErrorKind::NonFinite,
            path,
            &format!("value {i} is {}; every number in a model must be finite", values[i]),
        )),
    }
}

fn check_matrix(path: &str, m: &Matrix, rows: Option<usize>, cols: Option<usize>) -> Result<(), FormatError> {
    if !m.has_consistent_shape() {
        return Err(bad(
            FormatErrorKind::Shape,
            path,
            &format!("{} x {} matrix holds {} values", m.rows, m.cols, m.data.len()),
        ));
    }
    if let Some(r) = rows.filter(|r| *r != m.n_rows()) {
        return Err(bad(FormatErrorKind::Shape, path, &format!("has {} rows, expected {r}", m.rows)));
    }
    if let Some(c) = cols.filter(|c| *c != m.n_cols()) {
        return Err(bad(FormatErrorKind::Shape, path, &format!("has {} columns, expected {c}", m.cols)));
    }
    check_finite(path, &m.data)
}

fn check_triangles(path: &str, triangles: &[u32], n_vertices: usize) -> Result<(), FormatError> {
    if !triangles.len().is_multiple_of(3) {
        return Err(bad(FormatErrorKind::Shape, path, "length is not a multiple of 3"));
    }
    match triangles.iter().position(|&i| i as usize >= n_vertices) {
        None => Ok(()),
        Some(i) => Err(bad(
            FormatErrorKind::OutOfRange,
            path,
            &format!("index {} at position {i} is out of range for {n_vertices} vertices", triangles[i]),
        )),
    }
}
