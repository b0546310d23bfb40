//! Eye-tracker recordings (CSV or TSV) turned into gaze: screen pixels or degrees plus the screen geometry.
//!
//! # Input
//!
//! A header line of column names, then one line per sample; `#` starts a comment line; the delimiter is a tab
//! when the header has one, a semicolon when it has one and no comma, else a comma (no quoted fields). The
//! columns are found by name (case-insensitive; others are ignored):
//!
//! - time, one of `t_us`/`time_us`/`timestamp_us` (microseconds), `t_ms`/`time_ms`/`timestamp_ms`,
//!   `t_s`/`time_s`/`timestamp_s` (the first found in that order); strictly increasing; the recording starts
//!   at its first sample;
//! - gaze in pixels `x_px`, `y_px` (origin top-left, y down), or in degrees `x_deg`, `y_deg` (atan of the
//!   offset from the screen centre over the viewing distance, + right and + down, the screen's axes);
//! - optionally `label`, an integer per sample; [`TrackerOptions::blink_label`] names the blink label.
//!
//! This is the format of the Lund 2013 files in `shared/data/gaze` (Larsson et al. 2013, Andersson et al.
//! 2017: SMI Hi-Speed at 500 Hz, `t_us,t_ms,pupil_w,pupil_h,x_px,y_px,x_deg,y_deg,label`, blink label 5).
//! Pixels need the screen geometry: from [`TrackerOptions::geometry`], or read from a comment line such as
//! `# screen 1024x768 px, 0.38x0.30 m, viewing distance 0.67 m` (as the Lund files have).
//!
//! # Gaze
//!
//! The subject sat with the cyclopean eye facing the screen centre. A screen point is a 3D target in head
//! coordinates: the screen's right is the subject's right (-X), the screen's down is -Y, the screen lies
//! `distance_mm` ahead (+Z). Both eyes of the character look at that point from their own centres
//! ([`EyeGeometry`]), which gives the vergence of the viewing distance and Listing torsion; the character
//! looks where the subject looked, to its own right for the subject's right (not mirrored).
//!
//! # Lost samples
//!
//! A sample is lost when a gaze field is empty, `nan` or `-`, when both pixel coordinates are 0 (how SMI and
//! the Lund files mark tracking loss), or when it carries the blink label. Gaps up to
//! [`TrackerOptions::max_interpolated_gap_s`] are interpolated linearly; longer ones are held at the last
//! valid gaze or blanked (primary gaze), see [`LongGapPolicy`]. Runs of blink labels become blinks.
//!
//! # Damaged ends
//!
//! A last line that does not read (a junk sample with time 0 after the recording, or a line cut off
//! mid-way) is dropped with a warning in [`GazeRecording::warnings`]; anywhere else it refuses the file.

use glam::{Vec2, Vec3};

use super::binocular::EyeGeometry;
use super::blink::{BlinkModel, BlinkShape};
use super::csv::{self, excerpt};
use super::error::{ImportError, ImportErrorKind, ImportWarning};
use super::{AnimFrame, Animator};
use crate::gaze::Eye;

/// The screen the recording was made on, and the viewing distance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScreenGeometry {
    /// Width and height in pixels.
    pub size_px: Vec2,
    /// Width and height in mm.
    pub size_mm: Vec2,
    /// Distance from the eyes to the screen centre in mm.
    pub distance_mm: f32,
}

impl ScreenGeometry {
    /// The target point in head coordinates (mm) of a screen pixel (origin top-left, y down), for eyes whose
    /// midpoint is `cyclopean_mm`.
    pub fn pixel_to_head_mm(&self, pixel: Vec2, cyclopean_mm: Vec3) -> Vec3 {
        let offset = (pixel - 0.5 * self.size_px) * self.size_mm / self.size_px;
        cyclopean_mm + Vec3::new(-offset.x, -offset.y, self.distance_mm)
    }

    /// The target point in head coordinates of screen angles in degrees (+ right, + down).
    pub fn degrees_to_head_mm(&self, angles_deg: Vec2, cyclopean_mm: Vec3) -> Vec3 {
        let d = self.distance_mm;
        cyclopean_mm + Vec3::new(-d * angles_deg.x.to_radians().tan(), -d * angles_deg.y.to_radians().tan(), d)
    }

    /// Reads `screen WxH px, AxB m, viewing distance D m` (units px; m, cm or mm) from a comment.
    pub fn try_from_comment(comment: &str) -> Option<ScreenGeometry> {
        let lower = comment.to_ascii_lowercase();
        if !lower.contains("screen") {
            return None;
        }
        let tokens: Vec<&str> =
            lower.split(|c: char| c.is_whitespace() || c == ',' || c == ';').filter(|t| !t.is_empty()).collect();
        let scale = |unit: &str| match unit {
            "m" => Some(1000.0),
            "cm" => Some(10.0),
            "mm" => Some(1.0),
            _ => None,
        };
        let pair = |t: &str| -> Option<Vec2> {
            let (a, b) = t.split_once('x')?;
            Some(Vec2::new(a.parse().ok()?, b.parse().ok()?))
        };
        let (mut px, mut mm, mut dist) = (None, None, None);
        for w in tokens.windows(2) {
            if let Some(p) = pair(w[0]) {
                if w[1] == "px" {
                    px = Some(p);
                } else if let Some(s) = scale(w[1]) {
                    mm = Some(p * s);
                }
            }
        }
        for w in tokens.windows(3) {
            if w[0] == "distance"
                && let (Ok(v), Some(s)) = (w[1].parse::<f32>(), scale(w[2]))
            {
                dist = Some(v * s);
            }
        }
        let g = ScreenGeometry { size_px: px?, size_mm: mm?, distance_mm: dist? };
        (g.size_px.min_element() > 0.0 && g.size_mm.min_element() > 0.0 && g.distance_mm > 0.0).then_some(g)
    }
}

/// What the gaze columns hold.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GazeUnits {
    /// Pixels when the file has pixel columns and the geometry is known, else degrees.
    Auto,
    /// The `x_px`, `y_px` columns (needs the geometry).
    Pixels,
    /// The `x_deg`, `y_deg` columns.
    Degrees,
}

/// What to do with gaps longer than the interpolation limit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LongGapPolicy {
    /// Keep the last valid gaze (the first valid one before it at the start).
    Hold,
    /// Primary gaze at the screen distance, marked [`SampleStatus::Blank`].
    Blank,
}

/// Options of [`parse_tracker`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackerOptions {
    /// The screen; `None` reads it from a comment line when the file has one.
    pub geometry: Option<ScreenGeometry>,
    /// Which gaze columns to use.
    pub units: GazeUnits,
    /// Longest gap (from the last valid sample to the next) that is interpolated, in seconds. 0.1 s: longer
    /// than a saccade (FACTS: at most 200 ms, mostly far less), shorter than a blink.
    pub max_interpolated_gap_s: f64,
    /// What longer gaps become.
    pub long_gaps: LongGapPolicy,
    /// The `label` value that marks blink samples (`None`: labels are not blinks). Lund: 5.
    pub blink_label: Option<i64>,
    /// Where the character's eyes are (for the 3D target and vergence).
    pub eyes: EyeGeometry,
}

impl Default for TrackerOptions {
    fn default() -> Self {
        TrackerOptions {
            geometry: None,
            units: GazeUnits::Auto,
            max_interpolated_gap_s: 0.1,
            long_gaps: LongGapPolicy::Hold,
            blink_label: Some(5),
            eyes: EyeGeometry::default(),
        }
    }
}

/// How a sample's gaze was obtained.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SampleStatus {
    /// Measured.
    Valid,
    /// Lost, interpolated across a short gap.
    Interpolated,
    /// Lost, held from a neighbour across a long gap.
    Held,
    /// Lost, set to primary gaze.
    Blank,
}

/// One sample of a recording.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GazeSample {
    /// Time since the first sample in seconds.
    pub t_s: f64,
    /// What the subject looked at, in head coordinates (mm).
    pub target_mm: Vec3,
    /// How the gaze was obtained.
    pub status: SampleStatus,
}

/// An imported eye-tracker recording.
#[derive(Clone, Debug, PartialEq)]
pub struct GazeRecording {
    /// The samples, times strictly increasing.
    pub samples: Vec<GazeSample>,
    /// Blinks from the labels: start and end time in seconds (end = the first sample after the run).
    pub blinks: Vec<[f64; 2]>,
    /// The screen, when known.
    pub geometry: Option<ScreenGeometry>,
    /// The character's eyes the targets were computed for.
    pub eyes: EyeGeometry,
    /// What the importer put right (a dropped last line).
    pub warnings: Vec<ImportWarning>,
}

impl GazeRecording {
    /// Length in seconds.
    pub fn duration_s(&self) -> f64 {
        self.samples.last().map_or(0.0, |s| s.t_s)
    }

    /// Median sample rate in Hz.
    pub fn sample_rate_hz(&self) -> f64 {
        let mut d: Vec<f64> = self.samples.windows(2).map(|w| w[1].t_s - w[0].t_s).collect();
        if d.is_empty() {
            return 0.0;
        }
        d.sort_by(f64::total_cmp);
        1.0 / d[d.len() / 2]
    }

    /// Number of samples with `status`.
    pub fn count(&self, status: SampleStatus) -> usize {
        self.samples.iter().filter(|s| s.status == status).count()
    }

    /// The target at `t_s`, linearly between samples (held before the first and after the last).
    pub fn target_at(&self, t_s: f64) -> Vec3 {
        let s = &self.samples;
        let i = s.partition_point(|x| x.t_s <= t_s);
        if i == 0 {
            return s[0].target_mm;
        }
        if i == s.len() {
            return s[s.len() - 1].target_mm;
        }
        let (a, b) = (&s[i - 1], &s[i]);
        let u = ((t_s - a.t_s) / (b.t_s - a.t_s)) as f32;
        a.target_mm.lerp(b.target_mm, u)
    }

    /// A player of this recording.
    pub fn player(&self) -> RecordingPlayer {
        RecordingPlayer { recording: self.clone(), spontaneous: None }
    }
}

/// Plays a [`GazeRecording`]: both eyes on the recorded target, blinks from the labels.
#[derive(Clone, Debug)]
pub struct RecordingPlayer {
    /// The recording.
    pub recording: GazeRecording,
    spontaneous: Option<BlinkModel>,
}

impl RecordingPlayer {
    /// Adds procedural blinks (for recordings without blink labels); times must then not decrease.
    pub fn with_blinks(mut self, blinks: BlinkModel) -> RecordingPlayer {
        self.spontaneous = Some(blinks);
        self
    }

    /// The closing factor from the labelled blinks at `t_s` (the default blink shape stretched to the run).
    pub fn labelled_closing(&self, t_s: f64) -> f32 {
        let b = &self.recording.blinks;
        let i = b.partition_point(|x| x[0] <= t_s);
        if i == 0 {
            return 1.0;
        }
        let [start, end] = b[i - 1];
        BlinkShape::with_total_s((end - start) as f32).closing_factor((t_s - start) as f32)
    }
}

impl Animator for RecordingPlayer {
    fn frame_at(&mut self, t_s: f64) -> AnimFrame {
        let target = self.recording.target_at(t_s);
        let eyes = self.recording.eyes;
        let mut frame = AnimFrame { t_s, ..AnimFrame::default() };
        for eye in Eye::BOTH {
            frame.fick_radians[eye.idx()] = eyes.fick_to_target(eye, target);
        }
        frame.lids_follow_eyes();
        let mut c = self.labelled_closing(t_s);
        if let Some(b) = &mut self.spontaneous {
            c *= b.sample_at(t_s).closing[0];
        }
        frame.closing = [c; 2];
        frame.lower_lid_medial = [1.0 - c; 2];
        frame
    }
}

/// The first of `candidates` among the (lower-case) column `names`.
fn find(names: &[String], candidates: &[&str]) -> Option<usize> {
    candidates.iter().find_map(|c| names.iter().position(|n| n == c))
}

/// Where a recording's columns are, found by name in its header: the first step of [`parse_tracker`].
struct TrackerColumns<'a> {
    /// Line number of the header.
    header_no: usize,
    /// The delimiter the header uses.
    delimiter: char,
    /// The header's fields: their names for messages, their count for every data line.
    fields: Vec<csv::Field<'a>>,
    /// The time column.
    time_idx: usize,
    /// The time column's unit in seconds.
    time_unit_s: f64,
    /// The pixel gaze columns (x, y), when the file has both.
    px: Option<(usize, usize)>,
    /// The degree gaze columns (x, y), when the file has both.
    deg: Option<(usize, usize)>,
    /// The label column, when the file has one.
    label_idx: Option<usize>,
}

impl<'a> TrackerColumns<'a> {
    /// Reads the header line `header` (line `header_no`); a header without a time column is refused.
    fn find(header_no: usize, header: &'a str) -> Result<TrackerColumns<'a>, ImportError> {
        let delimiter = csv::detect_delimiter(header);
        let fields = csv::split(header, delimiter);
        let names: Vec<String> = fields.iter().map(|f| f.text.to_ascii_lowercase()).collect();
        let time = [
            (&["t_us", "time_us", "timestamp_us"][..], 1e-6),
            (&["t_ms", "time_ms", "timestamp_ms"][..], 1e-3),
            (&["t_s", "time_s", "timestamp_s"][..], 1.0),
        ]
        .into_iter()
        .find_map(|(c, scale)| find(&names, c).map(|i| (i, scale)));
        let Some((time_idx, time_unit_s)) = time else {
            return Err(ImportError::new(
                ImportErrorKind::MissingColumn,
                header_no,
                1,
                "no time column; name one t_us, t_ms or t_s (or time_/timestamp_ with the unit)",
            ));
        };
        Ok(TrackerColumns {
            header_no,
            delimiter,
            time_idx,
            time_unit_s,
            px: find(&names, &["x_px", "gaze_x_px"]).zip(find(&names, &["y_px", "gaze_y_px"])),
            deg: find(&names, &["x_deg", "gaze_x_deg"]).zip(find(&names, &["y_deg", "gaze_y_deg"])),
            label_idx: find(&names, &["label"]),
            fields,
        })
    }
}

impl TrackerColumns<'_> {
    /// Whether data line `line` has the time 0 (a junk sample some recorders append after the last).
    fn has_time_zero(&self, line: &str) -> bool {
        let f = csv::split(line, self.delimiter);
        f.get(self.time_idx).and_then(|t| t.text.parse::<f64>().ok()) == Some(0.0)
    }
}

/// Which gaze columns are read and the screen that turns them into targets: the second step of
/// [`parse_tracker`].
struct GazeColumns {
    /// The x and y columns read.
    xy_idx: (usize, usize),
    /// Whether they hold pixels (else degrees).
    pixels: bool,
    /// The screen of the targets: the known one, or for degrees without one a stand-in at 650 mm.
    screen: ScreenGeometry,
    /// The screen when known (from the options or a comment line).
    geometry: Option<ScreenGeometry>,
}

impl GazeColumns {
    /// Chooses pixels or degrees by [`TrackerOptions::units`] and finds the screen; the chosen columns must
    /// be there, and pixels need a known screen.
    fn choose(
        columns: &TrackerColumns<'_>,
        comments: &[&str],
        options: &TrackerOptions,
    ) -> Result<GazeColumns, ImportError> {
        let header_no = columns.header_no;
        let geometry = options.geometry.or_else(|| comments.iter().find_map(|c| ScreenGeometry::try_from_comment(c)));
        let pixels = match options.units {
            GazeUnits::Pixels => true,
            GazeUnits::Degrees => false,
            GazeUnits::Auto => columns.px.is_some() && (geometry.is_some() || columns.deg.is_none()),
        };
        let Some(xy_idx) = (if pixels { columns.px } else { columns.deg }) else {
            let wanted = if pixels { "x_px and y_px" } else { "x_deg and y_deg" };
            return Err(ImportError::new(
                ImportErrorKind::MissingColumn,
                header_no,
                1,
                format!("no gaze columns {wanted}; name the gaze columns so"),
            ));
        };
        let screen = match (pixels, geometry) {
            (_, Some(g)) => g,
            (true, None) => {
                return Err(ImportError::new(
                    ImportErrorKind::MissingColumn,
                    header_no,
                    1,
                    "gaze in pixels needs the screen geometry; pass TrackerOptions::geometry (--screen-geometry on the \
                     command line) or add a comment line \
                     \"# screen 1024x768 px, 0.38x0.30 m, viewing distance 0.67 m\"",
                ));
            }
            // Degrees without a screen: targets at a typical desktop viewing distance (chosen).
            (false, None) => ScreenGeometry { size_px: Vec2::ONE, size_mm: Vec2::ONE, distance_mm: 650.0 },
        };
        Ok(GazeColumns { xy_idx, pixels, screen, geometry })
    }

    /// The target in head coordinates (mm) of gaze `xy` in the chosen columns' units.
    fn target_mm(&self, xy: Vec2, cyclopean_mm: Vec3) -> Vec3 {
        if self.pixels {
            self.screen.pixel_to_head_mm(xy, cyclopean_mm)
        } else {
            self.screen.degrees_to_head_mm(xy, cyclopean_mm)
        }
    }
}

/// A sample as read, before the gaps are filled.
struct RawSample {
    /// Time since the first sample in seconds.
    t_s: f64,
    /// The target in head coordinates (mm); `None` when the sample is lost.
    target_mm: Option<Vec3>,
    /// Whether the sample carries the blink label.
    blink: bool,
}

/// Reads the data lines in order into [`RawSample`]s: the third step of [`parse_tracker`].
struct SampleReader<'c, 'a> {
    /// The header's columns.
    columns: &'c TrackerColumns<'a>,
    /// The gaze columns read and their screen.
    gaze: &'c GazeColumns,
    /// The label of blink samples, if labels are blinks.
    blink_label: Option<i64>,
    /// The character's cyclopean eye in head coordinates (mm).
    cyclopean_mm: Vec3,
    /// Time of the first sample, in seconds of the file's clock.
    first_t_s: Option<f64>,
    /// Time of the last sample read, in seconds of the file's clock.
    last_t_s: Option<f64>,
}

impl<'c, 'a> SampleReader<'c, 'a> {
    /// A reader before the first data line.
    fn new(columns: &'c TrackerColumns<'a>, gaze: &'c GazeColumns, options: &TrackerOptions) -> Self {
        SampleReader {
            columns,
            gaze,
            blink_label: options.blink_label,
            cyclopean_mm: options.eyes.cyclopean_mm(),
            first_t_s: None,
            last_t_s: None,
        }
    }

    /// Data line `line` (number `line_no`) as a sample: its time, its target unless it is lost, its label.
    fn read(&mut self, line_no: usize, line: &str) -> Result<RawSample, ImportError> {
        let columns = self.columns;
        let f = csv::split_checked(line_no, line, columns.delimiter, columns.fields.len())?;
        let t_s = self.time_s(line_no, &f)?;
        let first_t_s = *self.first_t_s.get_or_insert(t_s);
        let (x_idx, y_idx) = self.gaze.xy_idx;
        let x = csv::optional_number(line_no, f[x_idx], columns.fields[x_idx].text)?;
        let y = csv::optional_number(line_no, f[y_idx], columns.fields[y_idx].text)?;
        let blink = self.is_blink(line_no, &f)?;
        let lost_px = self.lost_in_pixels(&f);
        let target_mm = match (x, y) {
            (Some(x), Some(y)) if !lost_px && !blink => {
                Some(self.gaze.target_mm(Vec2::new(x as f32, y as f32), self.cyclopean_mm))
            }
            _ => None,
        };
        Ok(RawSample { t_s: t_s - first_t_s, target_mm, blink })
    }

    /// The time of fields `f` in seconds of the file's clock; it must be after the previous sample's.
    fn time_s(&mut self, line_no: usize, f: &[csv::Field<'_>]) -> Result<f64, ImportError> {
        let i = self.columns.time_idx;
        let t_s = csv::number(line_no, f[i], self.columns.fields[i].text)? * self.columns.time_unit_s;
        if let Some(last) = self.last_t_s
            && t_s <= last
        {
            return Err(ImportError::new(
                ImportErrorKind::NotIncreasing,
                line_no,
                f[i].column,
                format!(
                    "time {} is not after the previous sample's; sort the samples by time and drop duplicates",
                    excerpt(f[i].text)
                ),
            ));
        }
        self.last_t_s = Some(t_s);
        Ok(t_s)
    }

    /// Whether fields `f` carry the blink label (never when the file has no labels or labels are not blinks).
    fn is_blink(&self, line_no: usize, f: &[csv::Field<'_>]) -> Result<bool, ImportError> {
        let (Some(i), Some(blink)) = (self.columns.label_idx, self.blink_label) else {
            return Ok(false);
        };
        let v: i64 = f[i].text.parse().map_err(|_| {
            ImportError::new(
                ImportErrorKind::NotANumber,
                line_no,
                f[i].column,
                format!("label is \"{}\", not an integer; write the label as a whole number", excerpt(f[i].text)),
            )
        })?;
        Ok(v == blink)
    }

    /// Whether both pixel coordinates of fields `f` are 0: SMI and the Lund files write 0, 0 (in pixels)
    /// for a lost eye, whichever columns are used.
    fn lost_in_pixels(&self, f: &[csv::Field<'_>]) -> bool {
        match self.columns.px {
            Some((xi, yi)) => {
                f[xi].text.parse::<f64>().ok() == Some(0.0) && f[yi].text.parse::<f64>().ok() == Some(0.0)
            }
            None => false,
        }
    }
}

/// Refuses a recording without samples, or whose samples are all lost (`last_line_no`: the file's last data
/// line, where the error points).
fn check_has_gaze(raw: &[RawSample], last_line_no: usize) -> Result<(), ImportError> {
    if raw.is_empty() || raw.iter().all(|r| r.target_mm.is_none()) {
        let what = if raw.is_empty() { "no samples after the header" } else { "no valid gaze sample" };
        return Err(ImportError::new(
            ImportErrorKind::Empty,
            last_line_no,
            1,
            format!("{what}; the recording needs at least one sample with gaze"),
        ));
    }
    Ok(())
}

/// The blinks: runs of blink labels, from the first labelled sample to the first one after the run (the
/// last sample for a run at the end).
fn blink_runs(raw: &[RawSample]) -> Vec<[f64; 2]> {
    let mut blinks = Vec::new();
    let mut i = 0;
    while i < raw.len() {
        if raw[i].blink {
            let start = raw[i].t_s;
            while i < raw.len() && raw[i].blink {
                i += 1;
            }
            let end = if i < raw.len() { raw[i].t_s } else { raw[raw.len() - 1].t_s };
            blinks.push([start, end]);
        } else {
            i += 1;
        }
    }
    blinks
}

/// The samples with every lost run filled: interpolated across short gaps, else held or blanked (at
/// `primary_mm`, primary gaze at the screen distance) as [`TrackerOptions::long_gaps`] says.
fn fill_gaps(raw: &[RawSample], primary_mm: Vec3, options: &TrackerOptions) -> Vec<GazeSample> {
    let mut samples: Vec<GazeSample> = Vec::with_capacity(raw.len());
    let mut i = 0;
    while i < raw.len() {
        if let Some(target) = raw[i].target_mm {
            samples.push(GazeSample { t_s: raw[i].t_s, target_mm: target, status: SampleStatus::Valid });
            i += 1;
            continue;
        }
        let start = i;
        while i < raw.len() && raw[i].target_mm.is_none() {
            i += 1;
        }
        let before = start.checked_sub(1).map(|b| (raw[b].t_s, raw[b].target_mm.expect("valid")));
        let after = raw.get(i).map(|a| (a.t_s, a.target_mm.expect("valid")));
        for r in &raw[start..i] {
            let (target, status) = match (before, after) {
                (Some((ta, a)), Some((tb, b))) if tb - ta <= options.max_interpolated_gap_s => {
                    (a.lerp(b, ((r.t_s - ta) / (tb - ta)) as f32), SampleStatus::Interpolated)
                }
                _ if options.long_gaps == LongGapPolicy::Blank => (primary_mm, SampleStatus::Blank),
                (Some((_, a)), _) => (a, SampleStatus::Held),
                (None, Some((_, b))) => (b, SampleStatus::Held),
                (None, None) => (primary_mm, SampleStatus::Blank),
            };
            samples.push(GazeSample { t_s: r.t_s, target_mm: target, status });
        }
    }
    samples
}

/// Parses an eye-tracker recording (see the module documentation).
pub fn parse_tracker(text: &str, options: &TrackerOptions) -> Result<GazeRecording, ImportError> {
    let (lines, comments) = csv::lines(text);
    let Some(&(header_no, header)) = lines.first() else {
        return Err(ImportError::new(
            ImportErrorKind::Empty,
            text.lines().count().max(1),
            1,
            "no header line; start the file with column names such as t_ms,x_px,y_px",
        ));
    };
    let columns = TrackerColumns::find(header_no, header)?;
    let gaze = GazeColumns::choose(&columns, &comments, options)?;
    let mut reader = SampleReader::new(&columns, &gaze, options);
    let mut raw: Vec<RawSample> = Vec::with_capacity(lines.len());
    let mut warnings = Vec::new();
    for (k, &(line_no, line)) in lines.iter().enumerate().skip(1) {
        match reader.read(line_no, line) {
            Ok(sample) => raw.push(sample),
            // The last line after at least one good one: a junk sample (time 0) or a cut-off line.
            Err(e)
                if k + 1 == lines.len()
                    && !raw.is_empty()
                    && (columns.has_time_zero(line)
                        || csv::is_cut_off(text, line, columns.delimiter, columns.fields.len())) =>
            {
                warnings.push(ImportWarning {
                    line: line_no,
                    message: format!("the last line does not read ({}); dropped it", e.message()),
                })
            }
            Err(e) => return Err(e),
        }
    }
    check_has_gaze(&raw, lines.last().map_or(1, |l| l.0))?;
    let blinks = blink_runs(&raw);
    let primary_mm = options.eyes.cyclopean_mm() + Vec3::new(0.0, 0.0, gaze.screen.distance_mm);
    let samples = fill_gaps(&raw, primary_mm, options);
    Ok(GazeRecording { samples, blinks, geometry: gaze.geometry, eyes: options.eyes, warnings })
}
