//! Apple ARKit face tracking as exported by Live Link Face (CSV), mapped to g.
//!
//! # Input
//!
//! `Timecode,BlendShapeCount,EyeBlinkLeft,...,HeadYaw,HeadPitch,HeadRoll,LeftEyeYaw,...,RightEyeRoll` (FACTS,
//! "Formats"): PascalCase blend-shape names with values in [0, 1], angles in radians, one line per frame,
//! timecode `HH:MM:SS:FF.fff` (FF the frame within the second, with a fraction; `;` before FF for drop-frame
//! is accepted). The count column is `BlendShapeCount` or `BlendshapeCount` (exporters differ). Columns
//! the mapping does not use (mouth, jaw, cheeks...) are checked for being numbers and otherwise ignored; the
//! eye columns `EyeBlinkLeft/Right`, `LeftEyeYaw/Pitch`, `RightEyeYaw/Pitch` are required, the others default
//! to 0.
//!
//! # Mapping
//!
//! Left and right are the character's own (the subject's, not the camera's):
//!
//! - Blend-shape suffixes `Left`/`Right` are the face's own side (ARKit's convention): `EyeBlinkLeft` is the
//!   left eye ([`Eye::Left`], +X).
//! - The eye-rotation columns are crossed: in Live Link Face exports `LeftEye*` move with the `*Right`
//!   blend shapes (in the sample `LeftEyeYaw` correlates -0.9997 with `EyeLookInRight - EyeLookOutRight` and
//!   0.98 with the left eye's), so `LeftEye*` drive the right eye and `RightEye*` the left
//!   ([`EyeColumns::Crossed`], the default; [`EyeColumns::AsNamed`] takes the names at their word).
//! - Signs: + yaw turns the eye toward the subject's right and + pitch looks down (FACTS), so the Fick angles
//!   are `horizontal = -yaw`, `vertical = -pitch`. Torsion comes from Listing's law: ARKit's eye roll is the
//!   false torsion of its own Euler order (in the sample roll = sin(yaw) tan(pitch) to six digits), not a torsion
//!   about the line of sight.
//! - Head: `HeadYaw`, `HeadPitch` with the eyes' signs and `HeadRoll` + toward the subject's right shoulder
//!   (assumed; the sample's head columns are all 0): rotation `R_y(-yaw) R_x(pitch) R_z(roll)`.
//! - Lids: closing factor `c = 1 - (EyeBlink - open) / (closed - open)` clamped to [0, 1] per eye
//!   ([`LiveLinkOptions::blink_open_at`], [`LiveLinkOptions::blink_closed_at`]): ARKit rarely reports 1 for a
//!   closed eye (the sample's blink peaks at 0.89) and about 0.05 for an open one.
//! - Action units (FACTS' common FACS mapping, left and right averaged since g has one set): AU1
//!   `BrowInnerUp`, AU2 `BrowOuterUp*`, AU4 `BrowDown*`, AU5 `EyeWide*`, AU44 `EyeSquint*`; AU43 stays 0
//!   because the blink already drives c (set [`LiveLinkOptions::blink_to_au43`] to also write `EyeBlink*`).

use glam::{Quat, Vec2, Vec3};

use super::csv;
use super::error::{ImportError, ImportErrorKind};
use super::{AnimFrame, Animator};
use crate::fick::listing_torsion;
use crate::gaze::{ActionUnit, Eye};

/// Which eye the `LeftEye*` / `RightEye*` rotation columns belong to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EyeColumns {
    /// `LeftEye*` is the right eye (what Live Link Face writes; see the module documentation).
    Crossed,
    /// `LeftEye*` is the left eye.
    AsNamed,
}

/// Options of [`parse_live_link_csv`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LiveLinkOptions {
    /// Frames per second of the timecode's frame field (Live Link Face: 60).
    pub fps: f64,
    /// `EyeBlink` value of an open eye (c = 1 at and below it).
    pub blink_open_at: f32,
    /// `EyeBlink` value of a closed eye (c = 0 at and above it).
    pub blink_closed_at: f32,
    /// Also write the mean `EyeBlink` into AU43.
    pub blink_to_au43: bool,
    /// Which eye the rotation columns belong to.
    pub eye_columns: EyeColumns,
}

impl Default for LiveLinkOptions {
    fn default() -> Self {
        LiveLinkOptions {
            fps: 60.0,
            blink_open_at: 0.1,
            blink_closed_at: 0.8,
            blink_to_au43: false,
            eye_columns: EyeColumns::Crossed,
        }
    }
}

/// One frame of a face recording, already in g's terms.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FaceFrame {
    /// Time since the first frame in seconds.
    pub t_s: f64,
    /// Per eye (left, right): Fick horizontal and vertical in radians.
    pub fick_radians: [Vec2; 2],
    /// Closing factor per eye.
    pub closing: [f32; 2],
    /// Action-unit strengths in gaze-vector order.
    pub action_units: [f32; ActionUnit::COUNT],
    /// Head rotation from rest.
    pub head_rotation: Quat,
}

/// An imported face recording.
#[derive(Clone, Debug, PartialEq)]
pub struct FaceRecording {
    /// The frames, times strictly increasing.
    pub frames: Vec<FaceFrame>,
    /// The header's spelling of the count column.
    pub count_column: String,
}

impl FaceRecording {
    /// Length in seconds.
    pub fn duration_s(&self) -> f64 {
        self.frames.last().map_or(0.0, |f| f.t_s)
    }

    /// The frame at `t_s`, linearly between frames (held outside).
    pub fn frame_at(&self, t_s: f64) -> AnimFrame {
        let f = &self.frames;
        let i = f.partition_point(|x| x.t_s <= t_s);
        let (a, b, u) = if i == 0 {
            (&f[0], &f[0], 0.0)
        } else if i == f.len() {
            (&f[i - 1], &f[i - 1], 0.0)
        } else {
            (&f[i - 1], &f[i], ((t_s - f[i - 1].t_s) / (f[i].t_s - f[i - 1].t_s)) as f32)
        };
        let mut out = AnimFrame { t_s, ..AnimFrame::default() };
        for eye in Eye::BOTH {
            let e = eye.idx();
            let hv = a.fick_radians[e].lerp(b.fick_radians[e], u);
            out.fick_radians[e] = Vec3::new(hv.x, hv.y, listing_torsion(hv.x, hv.y));
            out.closing[e] = a.closing[e] + (b.closing[e] - a.closing[e]) * u;
            out.lower_lid_medial[e] = 1.0 - out.closing[e];
        }
        out.lids_follow_eyes();
        for k in 0..ActionUnit::COUNT {
            out.action_units[k] = a.action_units[k] + (b.action_units[k] - a.action_units[k]) * u;
        }
        out.head_rotation = a.head_rotation.slerp(b.head_rotation, u);
        out
    }

    /// A player of this recording.
    pub fn player(&self) -> FacePlayer {
        FacePlayer { recording: self.clone() }
    }
}

/// Plays a [`FaceRecording`].
#[derive(Clone, Debug)]
pub struct FacePlayer {
    /// The recording.
    pub recording: FaceRecording,
}

impl Animator for FacePlayer {
    fn frame_at(&mut self, t_s: f64) -> AnimFrame {
        self.recording.frame_at(t_s)
    }
}

/// Seconds of a `HH:MM:SS:FF.fff` timecode.
fn timecode_s(text: &str, fps: f64) -> Result<f64, (ImportErrorKind, String)> {
    let hint = "write the timecode as HH:MM:SS:FF.fff, e.g. 00:32:09:07.867";
    let parts: Vec<&str> = text.split([':', ';']).collect();
    if parts.len() != 4 {
        return Err((ImportErrorKind::NotANumber, format!("timecode \"{text}\" does not have four parts; {hint}")));
    }
    let int = |s: &str| {
        s.parse::<u32>().map_err(|_| {
            (ImportErrorKind::NotANumber, format!("timecode \"{text}\" has \"{s}\", not a number; {hint}"))
        })
    };
    let (h, m, s) = (int(parts[0])?, int(parts[1])?, int(parts[2])?);
    let frame: f64 = parts[3].parse().ok().filter(|f: &f64| f.is_finite() && *f >= 0.0).ok_or_else(|| {
        (ImportErrorKind::NotANumber, format!("timecode \"{text}\" has frame \"{}\", not a number; {hint}", parts[3]))
    })?;
    if m >= 60 || s >= 60 || frame >= fps {
        return Err((
            ImportErrorKind::OutOfRange,
            format!(
                "timecode \"{text}\" is out of range (minutes and seconds below 60, frames below {fps}); {hint}, \
                 or set LiveLinkOptions::fps to the recording's frame rate"
            ),
        ));
    }
    Ok(h as f64 * 3600.0 + m as f64 * 60.0 + s as f64 + frame / fps)
}

const REQUIRED: [&str; 6] =
    ["EyeBlinkLeft", "EyeBlinkRight", "LeftEyeYaw", "LeftEyePitch", "RightEyeYaw", "RightEyePitch"];
const ANGLES: [&str; 9] = [
    "HeadYaw",
    "HeadPitch",
    "HeadRoll",
    "LeftEyeYaw",
    "LeftEyePitch",
    "LeftEyeRoll",
    "RightEyeYaw",
    "RightEyePitch",
    "RightEyeRoll",
];

/// The columns of a Live Link Face header, checked: the first step of [`parse_live_link_csv`].
struct LiveLinkHeader<'a> {
    /// Line number of the header.
    line_no: usize,
    /// The header's fields.
    fields: Vec<csv::Field<'a>>,
    /// The column names as written.
    names: Vec<&'a str>,
    /// The blend-shape count column.
    count_idx: usize,
}

impl<'a> LiveLinkHeader<'a> {
    /// Checks header line `header` (number `line_no`): Timecode first, then a count column somewhere, no name
    /// twice, and the required eye columns.
    fn read(line_no: usize, header: &'a str) -> Result<LiveLinkHeader<'a>, ImportError> {
        let fields = csv::split(header, ',');
        let names: Vec<&str> = fields.iter().map(|f| f.text).collect();
        let col = |name: &str| names.iter().position(|n| *n == name);
        if names.first() != Some(&"Timecode") {
            return Err(ImportError::new(
                ImportErrorKind::MissingColumn,
                line_no,
                1,
                format!("the first column is \"{}\", not Timecode; export the CSV from Live Link Face", names[0]),
            ));
        }
        let Some(count_idx) = col("BlendShapeCount").or_else(|| col("BlendshapeCount")) else {
            return Err(ImportError::new(
                ImportErrorKind::MissingColumn,
                line_no,
                fields.get(1).map_or(1, |f| f.column),
                "no BlendShapeCount (or BlendshapeCount) column; it follows Timecode in Live Link Face exports",
            ));
        };
        for (i, f) in fields.iter().enumerate() {
            if names[..i].contains(&f.text) {
                return Err(ImportError::new(
                    ImportErrorKind::Duplicate,
                    line_no,
                    f.column,
                    format!("column {} appears twice; keep one", f.text),
                ));
            }
        }
        for r in REQUIRED {
            if col(r).is_none() {
                return Err(ImportError::new(
                    ImportErrorKind::MissingColumn,
                    line_no,
                    header.chars().count() + 1,
                    format!(
                        "no {r} column; the eye columns EyeBlinkLeft/Right and Left/RightEyeYaw/Pitch are required"
                    ),
                ));
            }
        }
        Ok(LiveLinkHeader { line_no, fields, names, count_idx })
    }

    /// The column named `name`.
    fn column(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| *n == name)
    }

    /// Checks that the count field of frame line `line_no` (fields `f`) is a whole number.
    fn check_count(&self, line_no: usize, f: &[csv::Field<'_>]) -> Result<(), ImportError> {
        let count = f[self.count_idx];
        if count.text.parse::<u32>().is_err() {
            return Err(ImportError::new(
                ImportErrorKind::NotANumber,
                line_no,
                count.column,
                format!(
                    "{} is \"{}\", not a whole number; write the number of blend shapes",
                    self.names[self.count_idx], count.text
                ),
            ));
        }
        Ok(())
    }

    /// The values of frame line `line_no` (fields `f`) by column, 0 for the timecode and the count: angles
    /// (radians) within [-pi/2, pi/2], blend-shape weights within [0, 1] give or take 0.01, clamped to it.
    fn values(&self, line_no: usize, f: &[csv::Field<'_>]) -> Result<Vec<f32>, ImportError> {
        let names = &self.names;
        let mut values = vec![0.0f32; names.len()];
        for (i, field) in f.iter().enumerate().skip(1) {
            if i == self.count_idx {
                continue;
            }
            let v = csv::number(line_no, *field, names[i])?;
            let angle = ANGLES.contains(&names[i]);
            let ok = if angle { v.abs() <= std::f64::consts::FRAC_PI_2 } else { (-0.01..=1.01).contains(&v) };
            if !ok {
                let range =
                    if angle { "an angle in radians within [-pi/2, pi/2]" } else { "a blend-shape weight in [0, 1]" };
                return Err(ImportError::new(
                    ImportErrorKind::OutOfRange,
                    line_no,
                    field.column,
                    format!(
                        "{} is {}, not {range}; check the export (angles in radians, weights 0 to 1)",
                        names[i], field.text
                    ),
                ));
            }
            values[i] = if angle { v as f32 } else { v.clamp(0.0, 1.0) as f32 };
        }
        Ok(values)
    }

    /// A frame at `t_s` from its `values` by column, mapped to g (see the module documentation; columns the
    /// header lacks count as 0).
    fn face_frame(&self, t_s: f64, values: &[f32], options: &LiveLinkOptions) -> FaceFrame {
        let get = |name: &str| self.column(name).map_or(0.0, |i| values[i]);
        let mean = |a: &str, b: &str| 0.5 * (get(a) + get(b));
        let (left_cols, right_cols) = match options.eye_columns {
            EyeColumns::Crossed => ("RightEye", "LeftEye"),
            EyeColumns::AsNamed => ("LeftEye", "RightEye"),
        };
        let eye_angles = |prefix: &str| Vec2::new(-get(&format!("{prefix}Yaw")), -get(&format!("{prefix}Pitch")));
        let span = (options.blink_closed_at - options.blink_open_at).max(1e-3);
        let closing = |name: &str| 1.0 - ((get(name) - options.blink_open_at) / span).clamp(0.0, 1.0);
        let mut aus = [0.0; ActionUnit::COUNT];
        aus[ActionUnit::InnerBrowRaiser.idx()] = get("BrowInnerUp");
        aus[ActionUnit::OuterBrowRaiser.idx()] = mean("BrowOuterUpLeft", "BrowOuterUpRight");
        aus[ActionUnit::BrowLowerer.idx()] = mean("BrowDownLeft", "BrowDownRight");
        aus[ActionUnit::UpperLidRaiser.idx()] = mean("EyeWideLeft", "EyeWideRight");
        aus[ActionUnit::Squint.idx()] = mean("EyeSquintLeft", "EyeSquintRight");
        if options.blink_to_au43 {
            aus[ActionUnit::EyesClosed.idx()] = mean("EyeBlinkLeft", "EyeBlinkRight");
        }
        let head = Quat::from_rotation_y(-get("HeadYaw"))
            * Quat::from_rotation_x(get("HeadPitch"))
            * Quat::from_rotation_z(get("HeadRoll"));
        FaceFrame {
            t_s,
            fick_radians: [eye_angles(left_cols), eye_angles(right_cols)],
            closing: [closing("EyeBlinkLeft"), closing("EyeBlinkRight")],
            action_units: aus,
            head_rotation: head,
        }
    }
}

/// The time in seconds of a frame line's timecode `field` (line `line_no`), which must be after
/// `last_t_s`, the previous frame's.
fn frame_time_s(line_no: usize, field: csv::Field<'_>, fps: f64, last_t_s: Option<f64>) -> Result<f64, ImportError> {
    let t_s = timecode_s(field.text, fps).map_err(|(kind, m)| ImportError::new(kind, line_no, field.column, m))?;
    if let Some(last) = last_t_s
        && t_s <= last
    {
        return Err(ImportError::new(
            ImportErrorKind::NotIncreasing,
            line_no,
            field.column,
            format!("timecode {} is not after the previous frame's; keep the frames in recording order", field.text),
        ));
    }
    Ok(t_s)
}

/// Parses a Live Link Face CSV export (see the module documentation).
pub fn parse_live_link_csv(text: &str, options: &LiveLinkOptions) -> Result<FaceRecording, ImportError> {
    let (lines, _) = csv::lines(text);
    let Some(&(header_no, header)) = lines.first() else {
        return Err(ImportError::new(
            ImportErrorKind::Empty,
            1,
            1,
            "no header line; a Live Link Face export starts with Timecode,BlendShapeCount,EyeBlinkLeft,...",
        ));
    };
    let header = LiveLinkHeader::read(header_no, header)?;
    let mut frames = Vec::with_capacity(lines.len());
    let mut t0 = None;
    let mut last_t: Option<f64> = None;
    for &(line_no, line) in &lines[1..] {
        let f = csv::split_checked(line_no, line, ',', header.fields.len())?;
        let t = frame_time_s(line_no, f[0], options.fps, last_t)?;
        last_t = Some(t);
        let t0 = *t0.get_or_insert(t);
        header.check_count(line_no, &f)?;
        let values = header.values(line_no, &f)?;
        frames.push(header.face_frame(t - t0, &values, options));
    }
    if frames.is_empty() {
        return Err(ImportError::new(
            ImportErrorKind::Empty,
            header.line_no + 1,
            1,
            "no frames after the header; the export needs at least one frame line",
        ));
    }
    Ok(FaceRecording { frames, count_column: header.names[header.count_idx].to_owned() })
}
