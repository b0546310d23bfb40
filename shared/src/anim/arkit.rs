//! Apple ARKit face tracking as exported by Live Link Face (CSV), mapped to g.
//!
//! # Input
//!
//! `Timecode,BlendShapeCount,EyeBlinkLeft,...,HeadYaw,HeadPitch,HeadRoll,LeftEyeYaw,...,RightEyeRoll` (FACTS,
//! "Formats"): PascalCase blend-shape names with values in [0, 1], angles in radians, one line per frame,
//! timecode `HH:MM:SS:FF.fff` (FF the frame within the second, with a fraction; `;` before FF for drop-frame
//! is accepted). The frame rate of FF is [`LiveLinkOptions::fps`], or detected from the take: the smallest
//! common rate (24, 25, 30, 48, 50, 60, 100, 120, 240) above every FF in it, once the take crosses a second
//! (a 30 fps take read as 60 would play at half speed). A take that runs past midnight (23:59:59 to
//! 00:00:00) goes on into the next day. A UTF-8 byte-order mark is skipped, and a last line cut off mid-way
//! (fewer fields than the header, or no line break at the end of the file and a field that does not read)
//! is dropped with a warning in [`FaceRecording::warnings`] instead of refusing the take. The count column is `BlendShapeCount` or `BlendshapeCount` (exporters differ). Columns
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
//!   ([`EyeColumns::Crossed`], the default; [`EyeColumns::AsNamed`] takes the names at their word). Both
//!   eyes turn together most of the time, so that alone cannot tell the eyes apart; vergence can: in the
//!   sample `LeftEyeYaw - RightEyeYaw` correlates +0.98 with the sum of both eyes' `EyeLookOut - EyeLookIn`
//!   (both eyes turning out), which with + yaw toward the subject's right (the conjugate part, +0.9997) is
//!   what the crossed reading predicts and the opposite of the names'. One take from one studio; another
//!   studio's export may differ, which is what [`EyeColumns::AsNamed`] is for.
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

use super::csv::{self, excerpt};
use super::error::{ImportError, ImportErrorKind, ImportWarning};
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
    /// Frames per second of the timecode's frame field; `None` detects it from the take (see the module
    /// documentation; Live Link Face writes 60, or the project's rate, often 30).
    pub fps: Option<f64>,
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
            fps: None,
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
    /// The frame rate of the timecodes' frame field: the option's, or the one detected.
    pub fps: f64,
    /// What the importer put right (a dropped last line, an assumed frame rate).
    pub warnings: Vec<ImportWarning>,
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

    /// The frame at `t_s` for an output frame lasting `frame_s` seconds: [`FaceRecording::frame_at`], but
    /// each eye's closing factor is the smallest the recording reaches within `frame_s / 2` of `t_s`. ARKit
    /// blinks can last one or two frames at 60 fps (17 to 33 ms); sampled at 30 fps they would fall between
    /// output frames and be lost, while the minimum shows them as one closed frame.
    pub fn frame_over(&self, t_s: f64, frame_s: f64) -> AnimFrame {
        let mut out = self.frame_at(t_s);
        let half = 0.5 * frame_s.max(0.0);
        let f = &self.frames;
        let (lo, hi) = (f.partition_point(|x| x.t_s < t_s - half), f.partition_point(|x| x.t_s <= t_s + half));
        let edges = [self.frame_at(t_s - half), self.frame_at(t_s + half)];
        for e in 0..2 {
            let inside = f[lo..hi].iter().map(|x| x.closing[e]);
            let c = inside.chain(edges.iter().map(|x| x.closing[e])).fold(out.closing[e], f32::min);
            out.closing[e] = c;
            out.lower_lid_medial[e] = 1.0 - c;
        }
        out
    }

    /// A player of this recording.
    pub fn player(&self) -> FacePlayer {
        FacePlayer { recording: self.clone(), output_frame_s: 0.0 }
    }
}

/// Plays a [`FaceRecording`].
#[derive(Clone, Debug)]
pub struct FacePlayer {
    /// The recording.
    pub recording: FaceRecording,
    output_frame_s: f64,
}

impl FacePlayer {
    /// The length of the frames the player is sampled for, in seconds (0, the default: instants); see
    /// [`FaceRecording::frame_over`].
    pub fn set_output_frame_s(&mut self, frame_s: f64) {
        self.output_frame_s = if frame_s.is_finite() { frame_s.max(0.0) } else { 0.0 };
    }
}

impl Animator for FacePlayer {
    fn frame_at(&mut self, t_s: f64) -> AnimFrame {
        if self.output_frame_s > 0.0 {
            self.recording.frame_over(t_s, self.output_frame_s)
        } else {
            self.recording.frame_at(t_s)
        }
    }
}

/// A `HH:MM:SS:FF.fff` timecode as written: the frame field needs the frame rate to become seconds.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Timecode {
    /// Hours, minutes and seconds, as seconds of the day.
    second_of_day: u32,
    /// The frame within the second, with its fraction.
    frame: f64,
}

/// Seconds in a day: a take that crosses midnight wraps by this.
const DAY_S: f64 = 86_400.0;

/// Frame rates a timecode's frame field counts in (film, PAL, NTSC and their doubles, the phone's 120 and 240).
const COMMON_FPS: [f64; 9] = [24.0, 25.0, 30.0, 48.0, 50.0, 60.0, 100.0, 120.0, 240.0];

/// The rate assumed where the take cannot tell: Live Link Face's own (FACTS).
const DEFAULT_FPS: f64 = 60.0;

impl Timecode {
    /// Reads `HH:MM:SS:FF.fff` (or `;` before FF).
    fn parse(text: &str) -> Result<Timecode, (ImportErrorKind, String)> {
        let hint = "write the timecode as HH:MM:SS:FF.fff, e.g. 00:32:09:07.867";
        let shown = excerpt(text);
        let parts: Vec<&str> = text.split([':', ';']).collect();
        if parts.len() != 4 {
            return Err((
                ImportErrorKind::NotANumber,
                format!("timecode \"{shown}\" does not have four parts; {hint}"),
            ));
        }
        let int = |s: &str| {
            s.parse::<u32>().map_err(|_| {
                (
                    ImportErrorKind::NotANumber,
                    format!("timecode \"{shown}\" has \"{}\", not a number; {hint}", excerpt(s)),
                )
            })
        };
        let (h, m, s) = (int(parts[0])?, int(parts[1])?, int(parts[2])?);
        let frame: f64 = parts[3].parse().ok().filter(|f: &f64| f.is_finite() && *f >= 0.0).ok_or_else(|| {
            let f = excerpt(parts[3]);
            (ImportErrorKind::NotANumber, format!("timecode \"{shown}\" has frame \"{f}\", not a number; {hint}"))
        })?;
        if h >= 24 || m >= 60 || s >= 60 {
            return Err((
                ImportErrorKind::OutOfRange,
                format!("timecode \"{shown}\" is out of range (hours below 24, minutes and seconds below 60); {hint}"),
            ));
        }
        Ok(Timecode { second_of_day: h * 3600 + m * 60 + s, frame })
    }

    /// Seconds of the day at `fps` frames per second; the frame must be below `fps`.
    fn seconds(&self, text: &str, fps: f64) -> Result<f64, (ImportErrorKind, String)> {
        if self.frame >= fps {
            return Err((
                ImportErrorKind::OutOfRange,
                format!(
                    "timecode \"{}\" has frame {} at {fps} frames per second; set the take's frame rate \
                     (LiveLinkOptions::fps, or --timecode-fps on the command line)",
                    excerpt(text),
                    self.frame
                ),
            ));
        }
        Ok(self.second_of_day as f64 + self.frame / fps)
    }
}

/// The frame rate of a take's `timecodes` (in file order): the smallest of [`COMMON_FPS`] above every
/// frame number, once the take crosses a second boundary (before that, a short 60 fps take looks like 30);
/// otherwise [`DEFAULT_FPS`] with a warning on line `first_line_no`.
fn detect_fps(timecodes: &[Timecode], first_line_no: usize, warnings: &mut Vec<ImportWarning>) -> f64 {
    let max_frame = timecodes.iter().map(|t| t.frame.floor()).fold(0.0, f64::max);
    let crosses = timecodes.windows(2).any(|w| w[1].second_of_day != w[0].second_of_day);
    if !crosses {
        warnings.push(ImportWarning {
            line: first_line_no,
            message: format!(
                "the take does not cross a second, so its frame rate cannot be told from the timecodes; assumed \
                 {DEFAULT_FPS} (set LiveLinkOptions::fps, or --timecode-fps on the command line)"
            ),
        });
        return DEFAULT_FPS.max(max_frame + 1.0);
    }
    COMMON_FPS.into_iter().find(|&f| f > max_frame).unwrap_or(max_frame + 1.0)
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
                format!(
                    "the first column is \"{}\", not Timecode; export the CSV from Live Link Face",
                    excerpt(names[0])
                ),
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
                    format!("column {} appears twice; keep one", excerpt(f.text)),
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
                    self.names[self.count_idx],
                    excerpt(count.text)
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
                        names[i],
                        excerpt(field.text)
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

/// One frame line as read, before the frame rate is known.
struct Row {
    /// Its line number.
    line_no: usize,
    /// The timecode field's text and column, for messages.
    timecode_text: String,
    timecode_column: usize,
    /// The timecode.
    timecode: Timecode,
    /// The values by column ([`LiveLinkHeader::values`]).
    values: Vec<f32>,
}

impl LiveLinkHeader<'_> {
    /// Frame line `line` (number `line_no`): its fields, timecode, count and values checked.
    fn row(&self, line_no: usize, line: &str) -> Result<Row, ImportError> {
        let f = csv::split_checked(line_no, line, ',', self.fields.len())?;
        let timecode =
            Timecode::parse(f[0].text).map_err(|(kind, m)| ImportError::new(kind, line_no, f[0].column, m))?;
        self.check_count(line_no, &f)?;
        let values = self.values(line_no, &f)?;
        Ok(Row { line_no, timecode_text: f[0].text.to_owned(), timecode_column: f[0].column, timecode, values })
    }
}

/// The times of `rows` in seconds since the first at `fps`: strictly increasing, a wrap past midnight
/// carried into the next day.
fn row_times_s(rows: &[Row], fps: f64) -> Result<Vec<f64>, ImportError> {
    let mut out = Vec::with_capacity(rows.len());
    let (mut day_offset_s, mut last): (f64, Option<f64>) = (0.0, None);
    for r in rows {
        let at = |(kind, m)| ImportError::new(kind, r.line_no, r.timecode_column, m);
        let mut t = r.timecode.seconds(&r.timecode_text, fps).map_err(at)? + day_offset_s;
        if let Some(prev) = last {
            // Back by more than half a day: the take ran past midnight.
            if prev - t > 0.5 * DAY_S {
                day_offset_s += DAY_S;
                t += DAY_S;
            }
            if t <= prev {
                return Err(ImportError::new(
                    ImportErrorKind::NotIncreasing,
                    r.line_no,
                    r.timecode_column,
                    format!(
                        "timecode {} is not after the previous frame's; keep the frames in recording order",
                        excerpt(&r.timecode_text)
                    ),
                ));
            }
        }
        last = Some(t);
        out.push(t);
    }
    let t0 = out.first().copied().unwrap_or(0.0);
    out.iter_mut().for_each(|t| *t -= t0);
    Ok(out)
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
    let (open, closed) = (options.blink_open_at, options.blink_closed_at);
    if !(0.0 <= open && open < closed && closed <= 1.0) {
        return Err(ImportError::new(
            ImportErrorKind::OutOfRange,
            header.line_no,
            1,
            format!(
                "the blink thresholds are open at {open} and closed at {closed}; they need 0 <= open < closed <= 1 \
                 (LiveLinkOptions::blink_open_at and blink_closed_at, --blink-open-at and --blink-closed-at on the \
                 command line)"
            ),
        ));
    }
    let mut warnings = Vec::new();
    let mut rows = Vec::with_capacity(lines.len());
    for (k, &(line_no, line)) in lines.iter().enumerate().skip(1) {
        match header.row(line_no, line) {
            Ok(row) => rows.push(row),
            Err(e) if k + 1 == lines.len() && k > 1 && csv::is_cut_off(text, line, ',', header.fields.len()) => {
                warnings.push(ImportWarning {
                    line: line_no,
                    message: format!("the last line is cut off ({}); dropped it", e.message()),
                });
            }
            Err(e) => return Err(e),
        }
    }
    if rows.is_empty() {
        return Err(ImportError::new(
            ImportErrorKind::Empty,
            header.line_no + 1,
            1,
            "no frames after the header; the export needs at least one frame line",
        ));
    }
    let fps = match options.fps {
        Some(fps) if !(fps.is_finite() && fps > 0.0) => {
            return Err(ImportError::new(
                ImportErrorKind::OutOfRange,
                header.line_no,
                1,
                format!("the frame rate {fps} is not a positive number; give the take's frames per second, e.g. 30"),
            ));
        }
        Some(fps) => fps,
        None => {
            let timecodes: Vec<Timecode> = rows.iter().map(|r| r.timecode).collect();
            detect_fps(&timecodes, rows[0].line_no, &mut warnings)
        }
    };
    let times = row_times_s(&rows, fps)?;
    let frames = rows.iter().zip(times).map(|(r, t)| header.face_frame(t, &r.values, options)).collect();
    Ok(FaceRecording { frames, count_column: header.names[header.count_idx].to_owned(), fps, warnings })
}
