//! Rendering a driver to a PNG sequence (native): the `render --driver` command's loop, frame by frame at a
//! fixed rate, with the same drivers as the browser.

use std::path::{Path, PathBuf};

use gazeskin_shared::model::ApertureModel;

use crate::controls::Controls;
use crate::drive::Drive;
use crate::headless::Headless;
use crate::renderer::{FrameInput, Framing, View};

/// Frames of a saliency input: one image, or the images (PNG or JPEG) of a directory in name order played at
/// their own frame rate, whatever the rate the sequence renders at.
pub struct SaliencyFrames {
    frames: Vec<PathBuf>,
    fps: f64,
    width: u32,
    height: u32,
    current: Option<(usize, Vec<u8>)>,
}

/// Width video frames are scaled to, in pixels: the benchmarked size, well within a 30 fps frame on one core
/// (BENCHMARKS.md, "Saliency").
const VIDEO_WIDTH_PX: u32 = 360;

/// Widest a still is processed at, in pixels: on the Lund 2013 stills 720 px keeps the map's AUC-Judd of the
/// full 1024 px (0.762 against 0.758 mean; 360 px loses 0.03, BENCHMARKS.md), at 19 ms a frame.
const STILL_MAX_WIDTH_PX: u32 = 720;

/// File endings of the frames a directory holds (compared ignoring case).
const FRAME_EXTENSIONS: [&str; 3] = ["png", "jpg", "jpeg"];

/// Why a sequence cannot be rendered.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct SequenceError(String);

fn load_rgba(path: &Path, size: Option<(u32, u32)>) -> Result<(u32, u32, Vec<u8>), SequenceError> {
    let img =
        image::open(path).map_err(|e| SequenceError(format!("{}: not a readable image ({e})", path.display())))?;
    let img = match size {
        Some((w, h)) => img.resize_exact(w, h, image::imageops::FilterType::Triangle),
        None => img,
    };
    let rgba = img.into_rgba8();
    Ok((rgba.width(), rgba.height(), rgba.into_raw()))
}

impl SaliencyFrames {
    /// Frames from an image file or a directory of images (PNG or JPEG) that plays at `fps` frames per
    /// second. A directory's frames are scaled to 360 pixels wide; a still to its own width within 360 to
    /// 720 pixels.
    pub fn open(path: &Path, fps: f64) -> Result<SaliencyFrames, SequenceError> {
        let is_frame = |p: &Path| {
            p.extension()
                .and_then(|x| x.to_str())
                .is_some_and(|x| FRAME_EXTENSIONS.iter().any(|e| x.eq_ignore_ascii_case(e)))
        };
        let frames = if path.is_dir() {
            let mut v: Vec<PathBuf> = std::fs::read_dir(path)
                .map_err(|e| SequenceError(format!("{}: {e}", path.display())))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| is_frame(p))
                .collect();
            v.sort();
            v
        } else {
            vec![path.to_path_buf()]
        };
        let first = frames.first().ok_or_else(|| {
            SequenceError(format!(
                "{}: no PNG or JPEG frames; give an image or a directory of .png, .jpg or .jpeg frames",
                path.display()
            ))
        })?;
        let (w, h, _) = load_rgba(first, None)?;
        let width = if path.is_dir() { VIDEO_WIDTH_PX } else { w.clamp(VIDEO_WIDTH_PX, STILL_MAX_WIDTH_PX) };
        let height = ((width as f32 * h as f32 / w.max(1) as f32).round() as u32).max(32);
        Ok(SaliencyFrames { frames, fps, width, height, current: None })
    }

    /// Width and height the frames are scaled to.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// The RGBA8 frame on screen at `t_s`, the frames played at their own rate (looping).
    pub fn frame_at(&mut self, t_s: f64) -> Result<&[u8], SequenceError> {
        let idx = frame_index(t_s, self.fps, self.frames.len());
        if self.current.as_ref().is_none_or(|(i, _)| *i != idx) {
            let (_, _, rgba) = load_rgba(&self.frames[idx], Some((self.width, self.height)))?;
            self.current = Some((idx, rgba));
        }
        Ok(self.current.as_ref().map(|(_, v)| v.as_slice()).unwrap_or_default())
    }
}

/// The frame of `n_frames` played at `fps` (looping) on screen at `t_s`.
fn frame_index(t_s: f64, fps: f64, n_frames: usize) -> usize {
    // 1e-9 s: a render time that is a whole number of input frames lands on that frame, not the one before.
    ((t_s * fps + 1e-9).max(0.0) as usize) % n_frames.max(1)
}

/// A sequence to render.
pub struct SequenceConfig {
    /// Frames per second.
    pub fps: f64,
    /// Length in seconds.
    pub duration_s: f64,
    /// Image size.
    pub width: u32,
    /// Image size.
    pub height: u32,
    /// Skin deformation on.
    pub deformation: bool,
    /// How the camera frames the head.
    pub framing: Framing,
}

/// Renders `config.duration_s` of `drive` into `out_dir/frame_NNNN.png`; returns the number of frames.
pub fn render_sequence(
    headless: &mut Headless,
    drive: &mut Drive,
    mut saliency: Option<&mut SaliencyFrames>,
    controls: &Controls,
    aperture: &ApertureModel,
    config: &SequenceConfig,
    out_dir: &Path,
) -> Result<usize, SequenceError> {
    std::fs::create_dir_all(out_dir).map_err(|e| SequenceError(format!("cannot create {}: {e}", out_dir.display())))?;
    let n = (config.duration_s * config.fps).round().max(1.0) as usize;
    let mut view = View::framed(config.framing, config.width as f32 / config.height as f32);
    for f in 0..n {
        let t = f as f64 / config.fps;
        if let Some(frames) = saliency.as_deref_mut() {
            let rgba = frames.frame_at(t)?.to_vec();
            drive.saliency_frame(&rgba, t).map_err(|e| SequenceError(e.to_string()))?;
        }
        let (g, head) = drive.gaze(t, controls, aperture);
        view.head_rotation = head * controls.head_rotation;
        let png = headless
            .render_png(&FrameInput { gaze: &g, deformation: config.deformation, view }, config.width, config.height)
            .map_err(|e| SequenceError(e.to_string()))?;
        let path = out_dir.join(format!("frame_{f:04}.png"));
        std::fs::write(&path, png).map_err(|e| SequenceError(format!("cannot write {}: {e}", path.display())))?;
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_directory_plays_at_its_own_rate() {
        // At 10 fps input frame k is on screen from k / 10 s, whatever rate the sequence renders at.
        assert_eq!(frame_index(0.0, 10.0, 4), 0);
        assert_eq!(frame_index(0.099, 10.0, 4), 0);
        assert_eq!(frame_index(0.1, 10.0, 4), 1);
        assert_eq!(frame_index(3.0 / 10.0, 10.0, 4), 3);
        assert_eq!(frame_index(0.45, 10.0, 4), 0, "loops after the last");
    }

    #[test]
    fn jpeg_and_png_frames_are_read_in_name_order() {
        let dir = std::env::temp_dir().join(format!("gazeskin-frames-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // Three 64 x 48 frames: grey levels 40, 120, 200; a JPEG among PNGs, one ending in upper case.
        for (name, level) in [("a.png", 40u8), ("b.JPG", 120), ("c.jpeg", 200)] {
            let img = image::RgbImage::from_pixel(64, 48, image::Rgb([level; 3]));
            img.save(dir.join(name)).unwrap();
        }
        std::fs::write(dir.join("notes.txt"), "not a frame").unwrap();
        let mut frames = SaliencyFrames::open(&dir, 2.0).unwrap();
        assert_eq!(frames.size(), (360, 270));
        for (t_s, level) in [(0.0, 40), (0.5, 120), (1.0, 200), (1.5, 40)] {
            let px = frames.frame_at(t_s).unwrap()[0] as i32;
            // JPEG's quantization of a flat frame: a few levels at most.
            assert!((px - level).abs() <= 3, "{t_s} s: level {px}, want {level}");
        }
        // A still keeps its own width within 360 to 720 px (a wide one is scaled down, a small one up).
        for (w, h, want) in [(1024, 768, (720, 540)), (500, 250, (500, 250)), (128, 96, (360, 270))] {
            let still = dir.join(format!("still_{w}.jpg"));
            image::RgbImage::from_pixel(w, h, image::Rgb([90; 3])).save(&still).unwrap();
            assert_eq!(SaliencyFrames::open(&still, 30.0).unwrap().size(), want);
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
