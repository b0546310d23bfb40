//! The capture-set format: what a capture pipeline (the virtual actor, or a real one) hands to the fitter.
//!
//! One document, MessagePack (`.gzc`, compact: f32 arrays as little-endian `bin`) or JSON (`.json`, for
//! people: f32 arrays as number arrays); both carry the same fields:
//!
//! ```text
//! {
//!   "magic": "gazeskin-capture", "format_version": 1,
//!   "subject": "name", "gaze_layout_version": 1,
//!   "camera": { "matrix": [16 numbers, column-major P] },
//!   "skull": { "positions_mm": [...], "triangles": [...] },        // eye-region skull, sockets closed
//!   "eyes": [ { "center_mm": [x, y, z], "globe": {...}, "closed_plane_y_mm": y }, {right} ],
//!   "lid_skin_thickness_mm": 0.5,
//!   "skin": { "n_vertices": n, "rest_u": [...], "rest_x_mm": [...], "atlas_uv": [...], "triangles": [...] },
//!   "n_control_points": 19,                                          // per lid, cubic B-spline
//!   "tracking_noise_mm": 0.05,                                       // declared, 0 when unknown
//!   "frames": [ { "kind": "Gaze" | "Blink" | "Pose", "g": [16], "lids": [4*n_cp*2], "skin_u": [2n] }, ... ]
//! }
//! ```
//!
//! Units and layouts are those of `gazeskin_shared::model`: g as `gazeskin_shared::gaze` documents it, lids
//! and skin in modeling-camera coordinates. Frame kinds say what the subject was asked to do, which is what
//! a real capture knows: `Gaze` (look at a screen target, eyes open, neutral face), `Blink` (a blink in
//! progress; not used for the baseline aperture model), `Pose` (an action-unit sample pose or expression).

pub mod actor;
pub mod tracking;

use serde::{Deserialize, Serialize};

use gazeskin_shared::error::excerpt;
use gazeskin_shared::gaze::{GAZE_LAYOUT_VERSION, GAZE_LEN};
use gazeskin_shared::model::{CONTROL_POINTS_RANGE, EyeGeometry, MAX_VERTICES, SkinMesh, TriMesh};
use gazeskin_shared::{ModelingCamera, SubjectModel};

/// The magic value at the top of every capture set.
pub const CAPTURE_MAGIC: &str = "gazeskin-capture";

/// The capture-set format version this build writes and reads.
pub const CAPTURE_FORMAT_VERSION: u32 = 1;

/// Most frames a capture set may hold.
pub const MAX_FRAMES: usize = 100_000;

/// Largest magnitude of any coordinate or gaze entry a capture set may carry (mm for positions): 10 m, fifty
/// times a head's width and far beyond the modeling camera's 600 mm. A finite but absurd value (1e30 mm)
/// would be fitted and baked into a model no renderer can show; it is refused up front instead.
pub const MAX_COORD_MM: f32 = 1.0e4;

/// Most characters of untrusted text (a wrong magic, the decoder's own message, which quotes wrong strings
/// whole) an error quotes.
const MAX_QUOTED_CHARS: usize = 300;

/// What the subject was asked to do in a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum FrameKind {
    /// Looking at a screen target with open eyes and a neutral face.
    Gaze,
    /// During a blink.
    Blink,
    /// Holding an action-unit sample pose or an expression.
    Pose,
}

/// One tracked frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CaptureFrame {
    /// What the subject was asked to do.
    pub kind: FrameKind,
    /// The generalized gaze vector (16 entries).
    pub g: Vec<f32>,
    /// Tracked lid-margin control points, `4 * n_control_points * 2`, in modeling-camera coordinates.
    pub lids: Vec<f32>,
    /// Tracked skin vertices, `2 n_v`, in modeling-camera coordinates.
    pub skin_u: Vec<f32>,
}

/// A whole capture session of one subject.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CaptureSet {
    /// Always [`CAPTURE_MAGIC`].
    pub magic: String,
    /// [`CAPTURE_FORMAT_VERSION`].
    pub format_version: u32,
    /// Subject name.
    pub subject: String,
    /// Layout of g ([`GAZE_LAYOUT_VERSION`]).
    pub gaze_layout_version: u32,
    /// The modeling camera P (the calibrated capture camera).
    pub camera: ModelingCamera,
    /// The skull surface of the eye region with the sockets closed (physical space, mm).
    pub skull: TriMesh,
    /// Left and right globes.
    pub eyes: [EyeGeometry; 2],
    /// Skin thickness over the globe (mm).
    pub lid_skin_thickness_mm: f32,
    /// The tracked skin mesh at rest.
    pub skin: SkinMesh,
    /// Spline control points per lid.
    pub n_control_points: u32,
    /// Declared tracking noise (standard deviation per coordinate, mm); 0 when unknown.
    pub tracking_noise_mm: f32,
    /// The frames.
    pub frames: Vec<CaptureFrame>,
}

/// What was wrong with a capture set.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum CaptureErrorKind {
    /// Not a capture set at all (or unreadable bytes).
    NotACapture,
    /// A format or layout version this build does not read.
    UnsupportedVersion,
    /// Lengths that do not fit together.
    Shape,
    /// A NaN or infinite number.
    NonFinite,
    /// A count or value outside its range (including too few frames to fit).
    OutOfRange,
}

/// An error reading or checking a capture set; the message says what was wrong and what to do.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct CaptureError {
    /// What kind of problem.
    pub kind: CaptureErrorKind,
    /// Lower-case message with a hint.
    pub message: String,
}

fn err(kind: CaptureErrorKind, message: String) -> CaptureError {
    CaptureError { kind, message }
}

impl CaptureSet {
    /// Length of the stacked lid vector of each frame.
    pub fn n_lid_coords(&self) -> usize {
        4 * self.n_control_points as usize * 2
    }

    /// Number of skin vertices.
    pub fn n_vertices(&self) -> usize {
        self.skin.n_vertices as usize
    }

    /// Checks versions, shapes and numbers of the whole set.
    pub fn validate(&self) -> Result<(), CaptureError> {
        self.check_versions()?;
        // Declared counts first: the shell below allocates by them (2 n_vertices rows of its matrices), so a
        // declared count beyond the limit must be refused before anything is allocated for it.
        if self.skin.n_vertices > MAX_VERTICES {
            return Err(err(
                CaptureErrorKind::OutOfRange,
                format!(
                    "skin.n_vertices is {}, more than the limit of {MAX_VERTICES} skin vertices",
                    self.skin.n_vertices
                ),
            ));
        }
        self.check_skin_shapes()?;
        // Reuse the model's checks for the shared geometry by building a throw-away shell around it: without
        // the full model, whose zero matrices (2 n_vertices x (8 n_control_points + 6)) would cost 150 times
        // the skin's own arrays; the skull it would carry is checked by `check_skull`.
        let shell = self.reduced_shell();
        shell.validate().map_err(|e| {
            let kind = match e.kind() {
                gazeskin_shared::FormatErrorKind::NonFinite => CaptureErrorKind::NonFinite,
                gazeskin_shared::FormatErrorKind::Shape => CaptureErrorKind::Shape,
                _ => CaptureErrorKind::OutOfRange,
            };
            err(kind, format!("capture set {}", e.message().trim_start_matches("model ")))
        })?;
        self.check_skull()?;
        if !CONTROL_POINTS_RANGE.contains(&self.n_control_points) {
            return Err(err(
                CaptureErrorKind::OutOfRange,
                format!(
                    "n_control_points is {}, it must be in {CONTROL_POINTS_RANGE:?} (the paper uses 17 to 22)",
                    self.n_control_points
                ),
            ));
        }
        if !(self.tracking_noise_mm.is_finite() && self.tracking_noise_mm >= 0.0) {
            return Err(err(CaptureErrorKind::OutOfRange, "tracking_noise_mm must be finite and >= 0".into()));
        }
        if self.frames.len() > MAX_FRAMES {
            return Err(err(
                CaptureErrorKind::OutOfRange,
                format!("{} frames is more than the limit of {MAX_FRAMES}", self.frames.len()),
            ));
        }
        let (n_l, n_u) = (self.n_lid_coords(), 2 * self.n_vertices());
        for (i, f) in self.frames.iter().enumerate() {
            for (what, got, expect) in
                [("g", f.g.len(), GAZE_LEN), ("lids", f.lids.len(), n_l), ("skin_u", f.skin_u.len(), n_u)]
            {
                if got != expect {
                    return Err(err(
                        CaptureErrorKind::Shape,
                        format!("frame {i}: {what} has {got} values, expected {expect}"),
                    ));
                }
            }
            for (what, values) in [("g", &f.g), ("lids", &f.lids), ("skin_u", &f.skin_u)] {
                if let Some(j) = values.iter().position(|v| !v.is_finite()) {
                    return Err(err(
                        CaptureErrorKind::NonFinite,
                        format!("frame {i}: {what}[{j}] is {}; drop or repair frames the tracker lost", values[j]),
                    ));
                }
            }
        }
        self.check_bounded()
    }

    /// The magic value and the format and gaze-layout versions.
    fn check_versions(&self) -> Result<(), CaptureError> {
        if self.magic != CAPTURE_MAGIC {
            return Err(err(
                CaptureErrorKind::NotACapture,
                format!(
                    "not a capture set: magic is {:?}, expected {CAPTURE_MAGIC:?}",
                    excerpt(&self.magic, MAX_QUOTED_CHARS)
                ),
            ));
        }
        if self.format_version != CAPTURE_FORMAT_VERSION {
            return Err(err(
                CaptureErrorKind::UnsupportedVersion,
                format!(
                    "capture format version {} is not supported: this build reads version {CAPTURE_FORMAT_VERSION}",
                    self.format_version
                ),
            ));
        }
        if self.gaze_layout_version != GAZE_LAYOUT_VERSION {
            return Err(err(
                CaptureErrorKind::UnsupportedVersion,
                format!(
                    "gaze_layout_version {} is not supported: this build uses layout {GAZE_LAYOUT_VERSION} \
                     (see gazeskin_shared::gaze)",
                    self.gaze_layout_version
                ),
            ));
        }
        Ok(())
    }

    /// The skin's arrays against its declared vertex count, before anything is allocated for that count.
    fn check_skin_shapes(&self) -> Result<(), CaptureError> {
        let (s, n) = (&self.skin, self.n_vertices());
        for (what, got, per_vertex) in
            [("rest_u", s.rest_u.len(), 2), ("rest_x_mm", s.rest_x_mm.len(), 3), ("atlas_uv", s.atlas_uv.len(), 2)]
        {
            if got != per_vertex * n {
                return Err(err(
                    CaptureErrorKind::Shape,
                    format!(
                        "capture set field skin.{what}: has {got} values, skin.n_vertices = {n} needs {}; \
                         n_vertices must be the number of tracked skin vertices",
                        per_vertex * n
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The skull maps need a surface: at least three vertices and one triangle, whole vertices and triangles,
    /// finite positions and indices in range.
    fn check_skull(&self) -> Result<(), CaptureError> {
        let (p, t) = (&self.skull.positions_mm, &self.skull.triangles);
        if !p.len().is_multiple_of(3) || !t.len().is_multiple_of(3) {
            return Err(err(
                CaptureErrorKind::Shape,
                format!(
                    "capture set skull has {} position values and {} triangle indices; both must be multiples of 3 \
                     (x, y, z per vertex, three vertex indices per triangle)",
                    p.len(),
                    t.len()
                ),
            ));
        }
        if let Some(j) = p.iter().position(|v| !v.is_finite()) {
            return Err(err(
                CaptureErrorKind::NonFinite,
                format!("capture set skull.positions_mm[{j}] is {}; every position must be finite", p[j]),
            ));
        }
        let (n_v, n_t) = (p.len() / 3, t.len() / 3);
        if let Some(j) = t.iter().position(|&i| i as usize >= n_v) {
            return Err(err(
                CaptureErrorKind::OutOfRange,
                format!("capture set skull.triangles[{j}] is {}, out of range for {n_v} skull vertices", t[j]),
            ));
        }
        if n_v < 3 || n_t == 0 {
            return Err(err(
                CaptureErrorKind::Shape,
                format!(
                    "capture set skull has {n_v} vertices and {n_t} triangles; the skull maps need the skull \
                     surface of the eye region (at least 3 vertices and 1 triangle): export the skull with the capture"
                ),
            ));
        }
        Ok(())
    }

    /// Every position and gaze entry within [`MAX_COORD_MM`] in magnitude (finiteness is checked elsewhere).
    fn check_bounded(&self) -> Result<(), CaptureError> {
        let eyes = self.eyes.map(|e| [e.center_mm[0], e.center_mm[1], e.center_mm[2], e.closed_plane_y_mm]);
        let geometry: [(&str, &[f32]); 5] = [
            ("skull.positions_mm", &self.skull.positions_mm),
            ("skin.rest_u", &self.skin.rest_u),
            ("skin.rest_x_mm", &self.skin.rest_x_mm),
            ("eyes[0]", &eyes[0]),
            ("eyes[1]", &eyes[1]),
        ];
        let beyond = |what: &dyn Fn() -> String, values: &[f32]| match values
            .iter()
            .position(|v| v.abs() > MAX_COORD_MM)
        {
            None => Ok(()),
            Some(j) => Err(err(
                CaptureErrorKind::OutOfRange,
                format!(
                    "{}[{j}] is {:e}, beyond the limit of {MAX_COORD_MM:e} in magnitude; positions are in mm (a head \
                     is about 200 mm across): check the capture's units and drop frames the tracker lost",
                    what(),
                    values[j]
                ),
            )),
        };
        for (what, values) in geometry {
            beyond(&|| what.to_string(), values)?;
        }
        for (i, f) in self.frames.iter().enumerate() {
            for (what, values) in [("g", &f.g), ("lids", &f.lids), ("skin_u", &f.skin_u)] {
                beyond(&|| format!("frame {i}: {what}"), values)?;
            }
        }
        Ok(())
    }

    /// A model with this capture's geometry and empty (zero) linear models, the starting point of a fit.
    pub(crate) fn geometry_shell(&self) -> SubjectModel {
        use gazeskin_shared::Matrix;
        use gazeskin_shared::model::{FullModel, LidShapeModel, SkinMotionModel};
        let n_u = 2 * self.n_vertices();
        // Out-of-range counts are reported by `validate`; the shell stays well-formed regardless.
        let n_cp = self.n_control_points.clamp(*CONTROL_POINTS_RANGE.start(), *CONTROL_POINTS_RANGE.end());
        let n_l = 4 * n_cp as usize * 2;
        SubjectModel {
            full: Some(FullModel {
                lids: LidShapeModel { n_control_points: n_cp, l0: vec![0.0; n_l], l: Matrix::zeros(n_l, GAZE_LEN) },
                skin_motion: SkinMotionModel {
                    u_c: vec![0.0; n_u],
                    m: Matrix::zeros(n_u, n_l + gazeskin_shared::model::SKIN_AU_INPUTS),
                },
                skull: self.skull.clone(),
            }),
            ..self.reduced_shell()
        }
    }

    /// [`Self::geometry_shell`] without the full model: what `validate` checks the geometry with.
    fn reduced_shell(&self) -> SubjectModel {
        use gazeskin_shared::Matrix;
        use gazeskin_shared::model::{APERTURE_INPUTS, ApertureModel, FitReport, ReducedModel};
        let n_u = 2 * self.n_vertices();
        SubjectModel {
            name: self.subject.clone(),
            gaze_layout_version: self.gaze_layout_version,
            camera: self.camera,
            skin: self.skin.clone(),
            eyes: self.eyes,
            lid_skin_thickness_mm: self.lid_skin_thickness_mm,
            aperture: ApertureModel { eyes: [Matrix::zeros(2, APERTURE_INPUTS), Matrix::zeros(2, APERTURE_INPUTS)] },
            reduced: ReducedModel { u0: vec![0.0; n_u], u: Matrix::zeros(n_u, 1), w: Matrix::zeros(1, GAZE_LEN) },
            full: None,
            report: FitReport::default(),
        }
    }
}

/// Encodes a capture set as MessagePack (named fields, f32 arrays as bytes).
pub fn encode_capture(set: &CaptureSet) -> Result<Vec<u8>, CaptureError> {
    rmp_serde::to_vec_named(set)
        .map_err(|e| err(CaptureErrorKind::NotACapture, format!("cannot encode capture set: {e}")))
}

/// Encodes a capture set as pretty JSON (f32 arrays as numbers).
pub fn encode_capture_json(set: &CaptureSet) -> Result<Vec<u8>, CaptureError> {
    serde_json::to_vec_pretty(set)
        .map_err(|e| err(CaptureErrorKind::NotACapture, format!("cannot encode capture set: {e}")))
}

/// Decodes and validates a capture set from MessagePack, or from JSON when the first non-blank byte is `{`.
pub fn decode_capture(bytes: &[u8]) -> Result<CaptureSet, CaptureError> {
    let first = bytes.iter().find(|b| !b.is_ascii_whitespace()).copied();
    let set: CaptureSet = match first {
        None => {
            return Err(err(
                CaptureErrorKind::NotACapture,
                "capture set is empty; send a .gzc (MessagePack) or .json file written by `gazeskin capture`".into(),
            ));
        }
        Some(b'{') => serde_json::from_slice(bytes).map_err(|e| {
            err(
                CaptureErrorKind::NotACapture,
                format!(
                    "capture set JSON is not valid at line {} column {}: {}",
                    e.line(),
                    e.column(),
                    excerpt(&e.to_string(), MAX_QUOTED_CHARS)
                ),
            )
        })?,
        Some(_) => {
            let mut de = rmp_serde::Deserializer::new(std::io::Cursor::new(bytes));
            de.set_max_depth(32);
            let set = CaptureSet::deserialize(&mut de).map_err(|e| {
                err(
                    CaptureErrorKind::NotACapture,
                    format!(
                        "capture set MessagePack is truncated or corrupt ({}); send the whole .gzc file written \
                         by `gazeskin capture`",
                        excerpt(&e.to_string(), MAX_QUOTED_CHARS)
                    ),
                )
            })?;
            if de.position() != bytes.len() as u64 {
                return Err(err(
                    CaptureErrorKind::NotACapture,
                    format!("capture set has {} bytes after its end", bytes.len() as u64 - de.position()),
                ));
            }
            set
        }
    };
    set.validate()?;
    Ok(set)
}
