//! Rendering a driver to a PNG sequence (native): the `render --driver` command's loop, frame by frame at a
//! fixed rate, with the same drivers as the browser.

use std::path::{Path, PathBuf};

use gazeskin_shared::model::ApertureModel;

use crate::controls::Controls;
use crate::drive::Drive;
use crate::headless::Headless;
use crate::renderer::{FrameInput, Framing, View};

/// Frames of a saliency input: one image, or the images of a directory in name order played at the
/// sequence's frame rate.
pub struct SaliencyFrames {
    frames: Vec<PathBuf>,
    width: u32,
    height: u32,
    current: Option<(usize, Vec<u8>)>,
}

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
    /// Frames from an image file or a directory of images, scaled to 360 pixels wide (the benchmarked size).
    pub fn open(path: &Path) -> Result<SaliencyFrames, SequenceError> {
        let frames = if path.is_dir() {
            let mut v: Vec<PathBuf> = std::fs::read_dir(path)
                .map_err(|e| SequenceError(format!("{}: {e}", path.display())))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| ["png", "PNG"].contains(&x.to_str().unwrap_or(""))))
                .collect();
            v.sort();
            v
        } else {
            vec![path.to_path_buf()]
        };
        let first = frames.first().ok_or_else(|| {
            SequenceError(format!("{}: no PNG frames; give an image or a directory of PNG frames", path.display()))
        })?;
        let (w, h, _) = load_rgba(first, None)?;
        let width = 360;
        let height = ((360.0 * h as f32 / w.max(1) as f32).round() as u32).max(32);
        Ok(SaliencyFrames { frames, width, height, current: None })
    }

    /// Width and height the frames are scaled to.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// The RGBA8 frame shown at `t_s` of a sequence played at `fps` (looping).
    pub fn frame_at(&mut self, t_s: f64, fps: f64) -> Result<&[u8], SequenceError> {
        let idx = ((t_s * fps) as usize) % self.frames.len();
        if self.current.as_ref().is_none_or(|(i, _)| *i != idx) {
            let (_, _, rgba) = load_rgba(&self.frames[idx], Some((self.width, self.height)))?;
            self.current = Some((idx, rgba));
        }
        Ok(self.current.as_ref().map(|(_, v)| v.as_slice()).unwrap_or_default())
    }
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
            let rgba = frames.frame_at(t, config.fps)?.to_vec();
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
