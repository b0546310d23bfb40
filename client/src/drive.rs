//! The animation drivers of the app, the same in the browser and in the native `render` command:
//! interactive (the pointer or the controls choose the fixation; saccades, blinks and the VOR are the
//! procedural eyes of `gazeskin_shared::anim`), a keyframed cut-scene, an eye-tracker recording, a Live Link
//! Face recording, and saliency of a video or image (winner-take-all fixations fed to the saccade model).

use gazeskin_shared::anim::tracker::ScreenGeometry;
use gazeskin_shared::anim::{
    AnimFrame, Animator, BlinkContext, DriverConfig, FacePlayer, FaceRecording, GazeDriver, ImportWarning,
    KeyframeClip, KeyframePlayer, LiveLinkOptions, RecordingPlayer, TrackerOptions, parse_keyframes,
    parse_live_link_csv, parse_tracker,
};
use gazeskin_shared::model::ApertureModel;
use gazeskin_shared::saliency::{PixelFormat, PlannerConfig, SaliencyConfig, SaliencyEngine, SaliencyTarget};
use gazeskin_shared::{ActionUnit, Gaze};
use glam::{Quat, Vec2, Vec3};

use crate::controls::Controls;
use crate::renderer::NECK_PIVOT_MM;

/// The screen a saliency video plays on, as the character sees it: in front of the face, 600 mm away and
/// 480 mm wide (a 22-inch monitor at arm's length), the image's right on the viewer's right (+X).
pub const SALIENCY_SCREEN_DISTANCE_MM: f32 = 600.0;
/// Width of that screen (mm).
pub const SALIENCY_SCREEN_WIDTH_MM: f32 = 480.0;

/// What drives the eyes.
#[allow(clippy::large_enum_variant)]
pub enum Source {
    /// The pointer or the controls choose the fixation; the procedural eyes move there.
    Interactive,
    /// A keyframed cut-scene.
    Cutscene(KeyframePlayer, KeyframeClip),
    /// An eye-tracker recording (with its screen geometry, for the overlay).
    Tracker(RecordingPlayer, gazeskin_shared::anim::GazeRecording),
    /// A Live Link Face / ARKit recording.
    LiveLink(FacePlayer, f64),
    /// Saliency of a video or image: frames come from [`Drive::saliency_frame`].
    Saliency(Box<SaliencyState>),
}

/// The saliency driver's engine and target (the planner's fixations, pursuit of moving targets on video).
pub struct SaliencyState {
    engine: SaliencyEngine,
    target: SaliencyTarget,
    aspect: f32,
}

/// The active driver and the procedural eyes.
pub struct Drive {
    source: Source,
    eyes: GazeDriver,
    last_t_s: Option<f64>,
    frame: AnimFrame,
}

/// Why a driver's input cannot be used.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct DriveError(String);

impl Drive {
    /// The interactive driver; `eye_centres_mm` are the character's globe centres (head frame).
    pub fn new(eye_centres_mm: [Vec3; 2], seed: u64) -> Drive {
        let mut config = DriverConfig::default();
        config.geometry.eye_centres_mm = eye_centres_mm;
        config.geometry.head_pivot_mm = NECK_PIVOT_MM;
        let eyes = GazeDriver::new(config, seed);
        let frame = *eyes.frame();
        Drive { source: Source::Interactive, eyes, last_t_s: None, frame }
    }

    /// The driver's name ("interactive", "cutscene", "tracker", "livelink", "saliency").
    pub fn name(&self) -> &'static str {
        match self.source {
            Source::Interactive => "interactive",
            Source::Cutscene(..) => "cutscene",
            Source::Tracker(..) => "tracker",
            Source::LiveLink(..) => "livelink",
            Source::Saliency(..) => "saliency",
        }
    }

    /// Back to the interactive driver.
    pub fn interactive(&mut self) {
        self.source = Source::Interactive;
    }

    /// A keyframe document (JSON, `gazeskin_shared::anim::keyframes`) played from `t_s`.
    pub fn cutscene(&mut self, json: &str) -> Result<(), DriveError> {
        let clip = parse_keyframes(json).map_err(|e| DriveError(format!("keyframes: {e}")))?;
        self.source = Source::Cutscene(KeyframePlayer::new(clip.clone()), clip);
        Ok(())
    }

    /// An eye-tracker recording (CSV/TSV); returns what the importer put right (a dropped last line).
    pub fn tracker(&mut self, text: &str) -> Result<Vec<ImportWarning>, DriveError> {
        self.tracker_on(text, None)
    }

    /// An eye-tracker recording made on `screen` (`None`: from the file's comment line, else degrees).
    pub fn tracker_on(&mut self, text: &str, screen: Option<ScreenGeometry>) -> Result<Vec<ImportWarning>, DriveError> {
        let options = TrackerOptions { geometry: screen, ..TrackerOptions::default() };
        let mut rec = parse_tracker(text, &options).map_err(|e| DriveError(format!("recording: {e}")))?;
        rec.eyes = self.eyes.config().geometry;
        let warnings = std::mem::take(&mut rec.warnings);
        self.source = Source::Tracker(rec.player(), rec);
        Ok(warnings)
    }

    /// A Live Link Face CSV recording, its frame rate detected from the timecodes.
    pub fn live_link(&mut self, text: &str) -> Result<Vec<ImportWarning>, DriveError> {
        self.live_link_with(text, &LiveLinkOptions::default())
    }

    /// A Live Link Face CSV recording read with `options` (timecode rate, blink thresholds); returns what the
    /// importer put right (an assumed rate, a dropped last line).
    pub fn live_link_with(&mut self, text: &str, options: &LiveLinkOptions) -> Result<Vec<ImportWarning>, DriveError> {
        let rec = parse_live_link_csv(text, options).map_err(|e| DriveError(format!("Live Link recording: {e}")))?;
        self.source = Source::LiveLink(rec.player(), rec.duration_s());
        Ok(rec.warnings)
    }

    /// The spontaneous blink rate of `context` for the procedural eyes (interactive and saliency drivers).
    pub fn set_blink_context(&mut self, context: BlinkContext) {
        self.eyes.set_blink_context(context);
    }

    /// The saliency driver for frames of `width x height` (video: with flicker and motion channels).
    pub fn saliency(&mut self, width: u32, height: u32, video: bool) -> Result<(), DriveError> {
        let config = if video { SaliencyConfig::VIDEO } else { SaliencyConfig::STILL };
        let engine = SaliencyEngine::new(width as usize, height as usize, config)
            .map_err(|e| DriveError(format!("saliency: {e}")))?;
        // The screen as the character sees it; on video a salient target that moves is pursued.
        let frame_width_deg = 2.0 * (0.5 * SALIENCY_SCREEN_WIDTH_MM / SALIENCY_SCREEN_DISTANCE_MM).atan().to_degrees();
        let planner = PlannerConfig { frame_width_deg, ..PlannerConfig::default() };
        self.source = Source::Saliency(Box::new(SaliencyState {
            engine,
            target: SaliencyTarget::new(planner, video),
            aspect: width as f32 / height.max(1) as f32,
        }));
        Ok(())
    }

    /// Feeds one RGBA8 frame to the saliency driver at time `t_s`; when the dwell on the current fixation is
    /// over, the next fixation (`SaliencyTarget`) becomes the eyes' target, and on video the target follows a
    /// salient spot that moves.
    pub fn saliency_frame(&mut self, rgba: &[u8], t_s: f64) -> Result<(), DriveError> {
        let Source::Saliency(s) = &mut self.source else {
            return Err(DriveError("the saliency driver is not active; choose a video or image first".into()));
        };
        let map = s.engine.process(rgba, PixelFormat::Rgba8).map_err(|e| DriveError(format!("saliency: {e}")))?;
        s.target.update(map, t_s);
        Ok(())
    }

    /// The saliency map (values in [0, 1], row-major) with its width and height, if the driver is active.
    pub fn saliency_map(&self) -> Option<(usize, usize, Vec<f32>)> {
        let Source::Saliency(s) = &self.source else { return None };
        let m = s.engine.map();
        let max = m.values().iter().fold(0.0f32, |a, v| a.max(*v));
        let scale = if max > 0.0 { 1.0 / max } else { 0.0 };
        Some((m.width(), m.height(), m.values().iter().map(|v| v * scale).collect()))
    }

    /// The current saliency fixation in normalized image coordinates (x right, y down).
    pub fn saliency_fixation(&self) -> Option<Vec2> {
        let Source::Saliency(s) = &self.source else { return None };
        Some(s.target.position_norm())
    }

    /// The keyframe clip, if a cut-scene plays.
    pub fn clip(&self) -> Option<&KeyframeClip> {
        let Source::Cutscene(_, clip) = &self.source else { return None };
        Some(clip)
    }

    /// The Live Link recording, if one plays.
    pub fn face_recording(&self) -> Option<&FaceRecording> {
        let Source::LiveLink(player, _) = &self.source else { return None };
        Some(&player.recording)
    }

    /// The eye-tracker gaze at `t_s` in screen pixels of the recording (x right, y down), if one plays and it
    /// has a screen geometry.
    pub fn tracker_pixel(&self, t_s: f64) -> Option<Vec2> {
        let Source::Tracker(_, rec) = &self.source else { return None };
        let geometry = rec.geometry?;
        let duration = rec.duration_s().max(1e-3);
        let target = rec.target_at(t_s.rem_euclid(duration));
        let offset = target - rec.eyes.cyclopean_mm();
        Some(0.5 * geometry.size_px + Vec2::new(-offset.x, -offset.y) * geometry.size_px / geometry.size_mm)
    }

    /// Length of the playing recording or clip (s); `None` for the interactive and saliency drivers.
    pub fn duration_s(&self) -> Option<f64> {
        match &self.source {
            Source::Cutscene(_, clip) => Some(clip.duration_s),
            Source::Tracker(_, rec) => Some(rec.duration_s()),
            Source::LiveLink(_, d) => Some(*d),
            _ => None,
        }
    }

    /// The last frame.
    pub fn frame(&self) -> &AnimFrame {
        &self.frame
    }

    /// The gaze vector and head rotation at `t_s` (seconds since the driver started; recordings loop).
    /// The controls add to every driver: their closing factors multiply the driver's, their action units and
    /// expression add, and for the interactive and saliency drivers their head rotation moves the head.
    pub fn gaze(&mut self, t_s: f64, controls: &Controls, aperture: &ApertureModel) -> (Gaze, Quat) {
        let dt = self.last_t_s.map_or(1.0 / 60.0, |last| (t_s - last).clamp(0.0, 0.1)) as f32;
        self.last_t_s = Some(t_s);
        let mut frame = match &mut self.source {
            Source::Interactive => {
                self.eyes.set_head_rotation(controls.head_rotation);
                self.eyes.look_at(controls.fixation_mm);
                *self.eyes.advance(dt)
            }
            Source::Saliency(s) => {
                let p = s.target.position_norm();
                let width = SALIENCY_SCREEN_WIDTH_MM;
                let height = width / s.aspect.max(0.1);
                let target = Vec3::new((p.x - 0.5) * width, (0.5 - p.y) * height, SALIENCY_SCREEN_DISTANCE_MM);
                self.eyes.set_head_rotation(controls.head_rotation);
                self.eyes.look_at(target);
                *self.eyes.advance(dt)
            }
            Source::Cutscene(player, _) => player.frame_at(t_s),
            Source::Tracker(player, rec) => player.frame_at(t_s.rem_euclid(rec.duration_s().max(1e-3))),
            Source::LiveLink(player, d) => {
                // Each rendered frame shows what the take did over its length (short blinks included).
                player.set_output_frame_s(dt as f64);
                player.frame_at(t_s.rem_euclid(d.max(1e-3)))
            }
        };
        for (c, u) in frame.closing.iter_mut().zip(controls.closing) {
            *c = (*c * u.clamp(0.0, 1.0)).clamp(0.0, 1.0);
        }
        let mut aus = controls.action_units;
        if let Some((expr, intensity)) = controls.expression {
            for au in expr.action_units() {
                aus[au.idx()] += intensity;
            }
        }
        for au in ActionUnit::ALL {
            let a = &mut frame.action_units[au.idx()];
            *a = (*a + aus[au.idx()]).clamp(0.0, 1.0);
        }
        self.frame = frame;
        (frame.to_gaze(aperture), frame.head_rotation)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gazeskin_shared::{Eye, synthetic};

    fn drive() -> Drive {
        Drive::new([Vec3::new(32.0, 0.0, 0.0), Vec3::new(-32.0, 0.0, 0.0)], 3)
    }

    #[test]
    fn interactive_eyes_saccade_to_the_fixation() {
        let model = synthetic::model(50, 3, 7, 1);
        let mut d = drive();
        let controls = Controls { fixation_mm: Vec3::new(300.0, 0.0, 600.0), ..Default::default() };
        let mut g = Gaze::ZERO;
        for f in 0..120 {
            g = d.gaze(f as f64 / 60.0, &controls, &model.aperture).0;
        }
        // Two seconds is far past the saccade latency (about 0.2 s) and duration (about 90 ms for 27 degrees).
        let expect = (300.0f32 - 32.0).atan2(600.0);
        assert!((g.horizontal_radians(Eye::Left) - expect).abs() < 0.05, "{}", g.horizontal_radians(Eye::Left));
    }

    #[test]
    fn a_cutscene_plays_its_curves_and_bad_files_say_where() {
        let model = synthetic::model(50, 3, 7, 1);
        let mut d = drive();
        let json = r#"{"format": "gazeskin-keyframes", "version": 1, "duration_s": 2,
            "channels": {"eyes.horizontal_deg": [{"t_s": 0, "value": -20, "interp": "linear"}, {"t_s": 2, "value": 20}]}}"#;
        d.cutscene(json).unwrap();
        d.cutscene(include_str!("../../static/samples/cutscene.json")).unwrap();
        d.cutscene(json).unwrap();
        assert_eq!(d.name(), "cutscene");
        let (g0, _) = d.gaze(0.0, &Controls::default(), &model.aperture);
        let (g1, _) = d.gaze(1.5, &Controls::default(), &model.aperture);
        // Linear from -20 to +20 degrees over 2 s: +10 degrees at 1.5 s.
        assert!((g0.horizontal_radians(Eye::Left).to_degrees() + 20.0).abs() < 1e-3);
        assert!((g1.horizontal_radians(Eye::Left).to_degrees() - 10.0).abs() < 1e-3, "{g1:?}");
        let err = d.cutscene("{\n  \"channels\": 3\n}").unwrap_err().to_string();
        assert!(err.contains("line"), "{err}");
    }
}
