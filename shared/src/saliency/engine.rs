//! [`SaliencyEngine`]: frames in, saliency maps at scale 4 out, every buffer owned and reused.

use glam::Vec2;

use super::error::{SaliencyError, SaliencyErrorKind};
use super::metrics::MapView;
use super::normalize::normalize;
use super::plane::{GaborBank, Plane, bilinear_taps, center_surround, reduce};
use super::{MAX_SIDE_PX, MIN_SIDE_PX};

/// Number of dyadic pyramid levels, 1:1 to 1:256 (FACTS "Saliency").
pub const MAX_LEVELS: usize = 9;
/// The scale of the saliency map (1:16) and of the conspicuity maps.
pub const MAP_LEVEL: usize = 4;
/// Centre scales c (FACTS "Saliency").
const CENTER_LEVELS: [usize; 3] = [2, 3, 4];
/// Surround offsets: s = c + delta (FACTS "Saliency").
const SURROUND_DELTAS: [usize; 2] = [3, 4];
/// Intensities at or below this fraction of the frame's maximum carry no hue (Itti et al. 1998: "hue
/// variations are not perceivable at very low luminance").
const HUE_MIN_INTENSITY: f32 = 0.1;

/// Weights of the conspicuity maps in S, indexed by [`Channel`] (intensity, colour, orientation, flicker,
/// motion). The static three are fitted on the Lund 2013 stills: the best mean AUC-Judd of a 0.1 grid over
/// their simplex is 0.2 intensity, 0.8 colour, 0 orientation (`cargo test -p gazeskin-shared --test saliency
/// -- --nocapture`, BENCHMARKS.md; each image's own fit also beats equal weights on the other image), scaled
/// here to sum to 3 so that on video the static channels keep the 3 : 2 share against flicker and motion of
/// Itti et al. 2003's equal weights. Flicker and motion are not fitted: there are no video recordings to fit
/// them on (on one video colour was found to work against prediction; these weights are for stills).
pub const CHANNEL_WEIGHTS: [f32; 5] = [0.6, 2.4, 0.0, 1.0, 1.0];

/// Width of the border over which S is faded to zero, as a fraction of each side: the pyramid's surrounds
/// wrap and clamp there, which put winners on the frame's edge, and viewers rarely look at the outer tenth of
/// an image (the central bias of scene viewing, Tatler 2007, J Vision 7(14)).
pub const BORDER_FRAC: f32 = 0.1;

/// How the bytes of a frame are laid out (8-bit sRGB values, rows top to bottom, no padding).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PixelFormat {
    /// Three bytes per pixel: red, green, blue.
    Rgb8,
    /// Four bytes per pixel: red, green, blue, alpha (alpha is ignored).
    Rgba8,
}

impl PixelFormat {
    /// Bytes per pixel.
    pub fn bytes_per_pixel(self) -> usize {
        match self {
            PixelFormat::Rgb8 => 3,
            PixelFormat::Rgba8 => 4,
        }
    }
}

/// Which channels feed the saliency map. The static channels (intensity, colour, orientation) are always
/// on; the video channels compare each frame with the one before (Itti et al. 2003).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct SaliencyConfig {
    /// Flicker: centre-surround of the absolute intensity change between frames.
    pub flicker: bool,
    /// Motion: Reichardt detectors on the even Gabor pyramids, in four directions (right, left, down, up).
    pub motion: bool,
}

impl SaliencyConfig {
    /// Still images: intensity, colour and orientation (Itti et al. 1998).
    pub const STILL: SaliencyConfig = SaliencyConfig { flicker: false, motion: false };
    /// Video: the still channels plus flicker and motion (Itti et al. 2003).
    pub const VIDEO: SaliencyConfig = SaliencyConfig { flicker: true, motion: true };
}

/// A conspicuity map, one per channel, each at scale 4 after N(.).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Channel {
    /// Intensity contrast (6 feature maps).
    Intensity,
    /// Red-green and blue-yellow double opponency (12 feature maps).
    Colour,
    /// Gabor orientation contrast at 0, 45, 90 and 135 degrees (24 feature maps).
    Orientation,
    /// Temporal change of intensity (6 feature maps; video only).
    Flicker,
    /// Motion in four directions (24 feature maps; video only).
    Motion,
}

impl Channel {
    fn idx(self) -> usize {
        self as usize
    }
}

/// A saliency map at scale 4 of a frame: cell (x, y) summarizes frame pixels `[x 2^4, (x + 1) 2^4) x
/// [y 2^4, (y + 1) 2^4)`. Values are non-negative; only their ratios mean anything.
///
/// Normalized image coordinates run over [0, 1]^2 from the frame's top-left corner, x right and y down:
/// frame pixel (i, j) covers `[i / width, (i + 1) / width) x [j / height, (j + 1) / height)`.
#[derive(Clone, Debug)]
pub struct SaliencyMap {
    plane: Plane,
    frame_width: usize,
    frame_height: usize,
    level: usize,
}

impl SaliencyMap {
    /// A map from values the caller computed (another model's, or a test's): `width * height` values,
    /// row-major, each cell covering `2^level` frame pixels a side.
    pub fn try_from_values(
        values: Vec<f32>,
        width: usize,
        height: usize,
        level: usize,
    ) -> Result<SaliencyMap, SaliencyError> {
        check_map_len(values.len(), width, height)?;
        if level > 16 {
            return Err(SaliencyError::new(
                SaliencyErrorKind::FrameTooLarge,
                format!("map level {level} is beyond 16 (hint: the level is log2 of the cell size in frame pixels)"),
            ));
        }
        Ok(SaliencyMap {
            plane: Plane { width, height, data: values },
            frame_width: width << level,
            frame_height: height << level,
            level,
        })
    }

    /// Map width in cells.
    pub fn width(&self) -> usize {
        self.plane.width
    }

    /// Map height in cells.
    pub fn height(&self) -> usize {
        self.plane.height
    }

    /// The values, row-major.
    pub fn values(&self) -> &[f32] {
        &self.plane.data
    }

    /// The map as a borrowed view, what the metrics take.
    pub fn view(&self) -> MapView<'_> {
        MapView::from_parts(&self.plane.data, self.plane.width, self.plane.height)
    }

    /// Width in pixels of the frame the map was computed from.
    pub fn frame_width(&self) -> usize {
        self.frame_width
    }

    /// Height in pixels of the frame the map was computed from.
    pub fn frame_height(&self) -> usize {
        self.frame_height
    }

    /// log2 of the cell size in frame pixels (4 for the engine's maps).
    pub fn level(&self) -> usize {
        self.level
    }

    /// The centre of cell (x, y) in normalized image coordinates.
    pub fn cell_center_norm(&self, x: f32, y: f32) -> Vec2 {
        let cell_px = (1usize << self.level) as f32;
        Vec2::new((x + 0.5) * cell_px / self.frame_width as f32, (y + 0.5) * cell_px / self.frame_height as f32)
    }

    /// Continuous cell coordinates (cell centres at integers) of a point in normalized image coordinates.
    pub fn norm_to_cell(&self, p_norm: Vec2) -> Vec2 {
        let cell_px = (1usize << self.level) as f32;
        Vec2::new(
            p_norm.x * self.frame_width as f32 / cell_px - 0.5,
            p_norm.y * self.frame_height as f32 / cell_px - 0.5,
        )
    }

    /// The map sampled bilinearly at a point in normalized image coordinates (clamped to the map's edges).
    pub fn sample_norm(&self, p_norm: Vec2) -> f32 {
        let u = self.norm_to_cell(p_norm);
        let (w, d) = (self.plane.width, &self.plane.data);
        let (x0, x1, fx) = bilinear_taps(u.x, w);
        let (y0, y1, fy) = bilinear_taps(u.y, self.plane.height);
        let top = d[y0 * w + x0] + fx * (d[y0 * w + x1] - d[y0 * w + x0]);
        let bottom = d[y1 * w + x0] + fx * (d[y1 * w + x1] - d[y1 * w + x0]);
        top + fy * (bottom - top)
    }

    /// The cell (x, y) holding the largest value (the first in row-major order on ties).
    pub fn argmax(&self) -> (usize, usize) {
        let mut best = 0;
        for (i, &v) in self.plane.data.iter().enumerate() {
            if v > self.plane.data[best] {
                best = i;
            }
        }
        (best % self.plane.width, best / self.plane.width)
    }

    /// The map resampled bilinearly to `width x height` pixels (for example the frame's size, for the
    /// metrics) into `out`, which must hold `width * height` values.
    pub fn upsample_into(&self, width: usize, height: usize, out: &mut [f32]) -> Result<(), SaliencyError> {
        check_map_len(out.len(), width, height)?;
        for (j, row) in out.chunks_exact_mut(width).enumerate() {
            let y = (j as f32 + 0.5) / height as f32;
            for (i, o) in row.iter_mut().enumerate() {
                *o = self.sample_norm(Vec2::new((i as f32 + 0.5) / width as f32, y));
            }
        }
        Ok(())
    }
}

pub(crate) fn check_map_len(len: usize, width: usize, height: usize) -> Result<(), SaliencyError> {
    if width == 0 || height == 0 {
        return Err(SaliencyError::new(
            SaliencyErrorKind::FrameTooSmall,
            format!("map of {width} x {height} cells has no cells (hint: both sides must be at least 1)"),
        ));
    }
    if width.checked_mul(height) != Some(len) {
        return Err(SaliencyError::new(
            SaliencyErrorKind::BufferLength,
            format!(
                "buffer holds {len} values, a {width} x {height} map needs {} (hint: row-major, no padding)",
                width.saturating_mul(height)
            ),
        ));
    }
    Ok(())
}

/// Scratch shared by every channel's centre-surround stage.
#[derive(Clone, Debug)]
struct Scratch {
    /// One centre-surround map per centre level 2, 3, 4.
    cs: [Plane; 3],
    down3: Plane,
    down4: Plane,
    /// Room for the vertical pass of a reduction (`width * height / 2` of level 0).
    tmp: Vec<f32>,
}

/// Itti-Koch-Niebur saliency of a fixed frame size, with all its pyramids and maps allocated once.
///
/// [`SaliencyEngine::process`] allocates nothing. The video channels keep the previous frame's intensity and
/// even Gabor pyramids; [`SaliencyEngine::reset_history`] forgets them (at a scene cut).
#[derive(Clone, Debug)]
pub struct SaliencyEngine {
    config: SaliencyConfig,
    width: usize,
    height: usize,
    n_levels: usize,
    /// Pyramids indexed by level; orientation, even and feature planes are empty below level 2.
    intensity: Vec<Plane>,
    prev_intensity: Vec<Plane>,
    red_green: Vec<Plane>,
    blue_yellow: Vec<Plane>,
    orientation: [Vec<Plane>; 4],
    /// Even Gabor responses of orientations 0 (wave vector along x) and 90 (along y), for motion.
    even: [Vec<Plane>; 2],
    prev_even: [Vec<Plane>; 2],
    /// Per-level feature pyramids of the video channels (flicker; motion's two opposite directions).
    feature_a: Vec<Plane>,
    feature_b: Vec<Plane>,
    gabor: GaborBank,
    scratch: Scratch,
    /// Level-4 accumulator of one orientation or direction before its own N(.).
    partial: Plane,
    /// Conspicuity maps after N(.), indexed by [`Channel`].
    conspicuity: [Plane; 5],
    /// Weight of each conspicuity map in S, by [`Channel`].
    weights: [f32; 5],
    /// Per map cell, the border fade S is multiplied by.
    border: Vec<f32>,
    map: SaliencyMap,
    has_previous: bool,
}

impl SaliencyEngine {
    /// An engine for frames of `width x height` pixels (each side from [`MIN_SIDE_PX`] to [`MAX_SIDE_PX`]).
    /// The pyramid has 9 levels where the frame allows, else as many as halving the shorter side leaves
    /// at least one pixel; a surround level beyond the last is clamped to the last.
    pub fn new(width: usize, height: usize, config: SaliencyConfig) -> Result<SaliencyEngine, SaliencyError> {
        if width < MIN_SIDE_PX || height < MIN_SIDE_PX {
            return Err(SaliencyError::new(
                SaliencyErrorKind::FrameTooSmall,
                format!(
                    "frame of {width} x {height} px is too small for the saliency pyramid (hint: both sides must \
                     be at least {MIN_SIDE_PX} px; upscale the frame)"
                ),
            ));
        }
        if width > MAX_SIDE_PX || height > MAX_SIDE_PX {
            return Err(SaliencyError::new(
                SaliencyErrorKind::FrameTooLarge,
                format!(
                    "frame of {width} x {height} px is too large (hint: both sides must be at most {MAX_SIDE_PX} \
                     px; saliency needs no more than video resolution, downscale the frame)"
                ),
            ));
        }
        let n_levels = (0..MAX_LEVELS).take_while(|&l| (width.min(height) >> l) >= 1).count();
        let sizes: Vec<(usize, usize)> = (0..n_levels).map(|l| (width >> l, height >> l)).collect();
        let pyramid = |from: usize| -> Vec<Plane> {
            sizes
                .iter()
                .enumerate()
                .map(|(l, &(w, h))| if l >= from { Plane::new(w, h) } else { Plane::default() })
                .collect()
        };
        let video = config.flicker || config.motion;
        let (w2, h2) = sizes[2];
        let (w4, h4) = sizes[MAP_LEVEL];
        Ok(SaliencyEngine {
            config,
            width,
            height,
            n_levels,
            intensity: pyramid(0),
            prev_intensity: if config.flicker { pyramid(2) } else { Vec::new() },
            red_green: pyramid(0),
            blue_yellow: pyramid(0),
            orientation: std::array::from_fn(|_| pyramid(2)),
            even: std::array::from_fn(|_| if config.motion { pyramid(2) } else { Vec::new() }),
            prev_even: std::array::from_fn(|_| if config.motion { pyramid(2) } else { Vec::new() }),
            feature_a: if video { pyramid(2) } else { Vec::new() },
            feature_b: if config.motion { pyramid(2) } else { Vec::new() },
            gabor: GaborBank::new(w2 * h2),
            scratch: Scratch {
                cs: [
                    Plane::new(sizes[2].0, sizes[2].1),
                    Plane::new(sizes[3].0, sizes[3].1),
                    Plane::new(sizes[4].0, sizes[4].1),
                ],
                down3: Plane::new(sizes[3].0, sizes[3].1),
                down4: Plane::new(w4, h4),
                tmp: vec![0.0; width * (height / 2)],
            },
            partial: Plane::new(w4, h4),
            conspicuity: std::array::from_fn(|_| Plane::new(w4, h4)),
            weights: CHANNEL_WEIGHTS,
            border: border_fade(w4, h4, width, height, BORDER_FRAC),
            map: SaliencyMap { plane: Plane::new(w4, h4), frame_width: width, frame_height: height, level: MAP_LEVEL },
            has_previous: false,
        })
    }

    /// Frame width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Frame height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Pyramid levels this frame size allows (9 from 256 px on the shorter side).
    pub fn n_levels(&self) -> usize {
        self.n_levels
    }

    /// The channels in use.
    pub fn config(&self) -> SaliencyConfig {
        self.config
    }

    /// The last map [`SaliencyEngine::process`] produced (zeros before the first frame).
    pub fn map(&self) -> &SaliencyMap {
        &self.map
    }

    /// A channel's conspicuity map of the last frame, after N(.) (None for a video channel that is off).
    pub fn conspicuity(&self, channel: Channel) -> Option<MapView<'_>> {
        let on = match channel {
            Channel::Flicker => self.config.flicker,
            Channel::Motion => self.config.motion,
            _ => true,
        };
        on.then(|| {
            let p = &self.conspicuity[channel.idx()];
            MapView::from_parts(&p.data, p.width, p.height)
        })
    }

    /// The weight of each channel in S, indexed by [`Channel`] ([`CHANNEL_WEIGHTS`] unless set).
    pub fn channel_weights(&self) -> [f32; 5] {
        self.weights
    }

    /// Sets the weight of each channel in S (non-negative; indexed by [`Channel`]); from the next frame on.
    pub fn set_channel_weights(&mut self, weights: [f32; 5]) {
        self.weights = weights.map(|w| if w.is_finite() { w.max(0.0) } else { 0.0 });
    }

    /// Sets the width of the border fade as a fraction of each side (0 for none; [`BORDER_FRAC`] unless set).
    pub fn set_border_frac(&mut self, frac: f32) {
        let (w, h) = (self.map.width(), self.map.height());
        self.border = border_fade(w, h, self.width, self.height, if frac.is_finite() { frac } else { 0.0 });
    }

    /// Forgets the previous frame: the next frame's flicker and motion are zero (use at a scene cut).
    pub fn reset_history(&mut self) {
        self.has_previous = false;
    }

    /// The saliency map of one frame: `pixels` holds `width * height` pixels in `format`.
    ///
    /// S = (N(I) + N(C) + N(O)) / 3 for stills, with N(F) and N(M) added (and / 5) for video; the first
    /// frame's flicker and motion are zero. Allocates nothing.
    pub fn process(&mut self, pixels: &[u8], format: PixelFormat) -> Result<&SaliencyMap, SaliencyError> {
        self.check_frame_len(pixels.len(), format)?;
        match format {
            PixelFormat::Rgb8 => self.convert::<3>(pixels),
            PixelFormat::Rgba8 => self.convert::<4>(pixels),
        }
        self.build_pyramids();
        self.static_conspicuity();
        if self.config.flicker {
            self.flicker_conspicuity();
        }
        if self.config.motion {
            self.motion_conspicuity();
        }
        self.has_previous = self.config.flicker || self.config.motion;
        self.combine_channels();
        Ok(&self.map)
    }

    /// Refuses a frame buffer of `len` bytes that is not `width * height` pixels in `format`.
    fn check_frame_len(&self, len: usize, format: PixelFormat) -> Result<(), SaliencyError> {
        let expected = self.width * self.height * format.bytes_per_pixel();
        if len != expected {
            return Err(SaliencyError::new(
                SaliencyErrorKind::BufferLength,
                format!(
                    "frame buffer holds {len} bytes, a {} x {} {format:?} frame needs {expected} (hint: rows top to \
                     bottom with no padding; the engine's size is fixed when it is made)",
                    self.width, self.height
                ),
            ));
        }
        Ok(())
    }

    /// The levels above 0 of the intensity and colour-opponency pyramids, and from level 2 on the Gabor
    /// orientation pyramids (and the even responses motion needs).
    fn build_pyramids(&mut self) {
        for l in 1..self.n_levels {
            for pyr in [&mut self.intensity, &mut self.red_green, &mut self.blue_yellow] {
                let (lower, upper) = pyr.split_at_mut(l);
                reduce(&lower[l - 1], &mut self.scratch.tmp, &mut upper[0]);
            }
        }
        let motion = self.config.motion;
        for l in 2..self.n_levels {
            let [o0, o1, o2, o3] = &mut self.orientation;
            let [e0, e1] = &mut self.even;
            let even = if motion { [Some(&mut e0[l]), None, Some(&mut e1[l]), None] } else { [None, None, None, None] };
            self.gabor.filter(&self.intensity[l], [&mut o0[l], &mut o1[l], &mut o2[l], &mut o3[l]], even);
        }
    }

    /// The conspicuity maps of the static channels (intensity, colour, orientation), before their own N(.).
    fn static_conspicuity(&mut self) {
        let n = self.n_levels;
        let [c_int, c_col, c_ori, ..] = &mut self.conspicuity;
        // Intensity: I = sum over (c, s) of N(|I(c) - I(s)|), at scale 4.
        c_int.fill(0.0);
        accumulate_center_surround(&self.intensity, n, &mut self.scratch, c_int);
        // Colour: RG(c, s) = |(R - G)(c) - (R - G)(s)|, the double-opponent reading of the paper's
        // |(R(c) - G(c)) (-) (G(s) - R(s))| that the authors' iLab toolkit computes; same for BY.
        c_col.fill(0.0);
        accumulate_center_surround(&self.red_green, n, &mut self.scratch, c_col);
        accumulate_center_surround(&self.blue_yellow, n, &mut self.scratch, c_col);
        // Orientation: O = sum over theta of N(sum over (c, s) of N(O(c, s, theta))).
        c_ori.fill(0.0);
        for pyr in &self.orientation {
            self.partial.fill(0.0);
            accumulate_center_surround(pyr, n, &mut self.scratch, &mut self.partial);
            add_normalized(&mut self.partial, c_ori);
        }
    }

    /// The flicker conspicuity map, before its own N(.): centre-surround of |I - I_prev| (zero without a
    /// previous frame); this frame's intensity becomes the previous.
    fn flicker_conspicuity(&mut self) {
        let n = self.n_levels;
        let c_fli = &mut self.conspicuity[Channel::Flicker.idx()];
        c_fli.fill(0.0);
        if self.has_previous {
            for l in 2..n {
                let (cur, prev, out) = (&self.intensity[l], &self.prev_intensity[l], &mut self.feature_a[l]);
                for ((o, a), b) in out.data.iter_mut().zip(&cur.data).zip(&prev.data) {
                    *o = (a - b).abs();
                }
            }
            accumulate_center_surround(&self.feature_a, n, &mut self.scratch, c_fli);
        }
        for l in 2..n {
            self.prev_intensity[l].data.copy_from_slice(&self.intensity[l].data);
        }
    }

    /// The motion conspicuity map, before its own N(.): the sum over the four directions of N(sum over (c, s)
    /// of N(Reichardt response)) (zero without a previous frame); this frame's even Gabor responses become
    /// the previous.
    fn motion_conspicuity(&mut self) {
        let n = self.n_levels;
        let c_mot = &mut self.conspicuity[Channel::Motion.idx()];
        c_mot.fill(0.0);
        if self.has_previous {
            for axis in 0..2 {
                for l in 2..n {
                    reichardt(
                        &self.even[axis][l],
                        &self.prev_even[axis][l],
                        axis,
                        &mut self.feature_a[l],
                        &mut self.feature_b[l],
                    );
                }
                for pyr in [&self.feature_a, &self.feature_b] {
                    self.partial.fill(0.0);
                    accumulate_center_surround(pyr, n, &mut self.scratch, &mut self.partial);
                    add_normalized(&mut self.partial, c_mot);
                }
            }
        }
        std::mem::swap(&mut self.even, &mut self.prev_even);
    }

    /// The saliency map: N(.) of each channel in use, their weighted mean, faded at the border.
    fn combine_channels(&mut self) {
        let mut total_weight = 0.0;
        let s = &mut self.map.plane.data;
        s.fill(0.0);
        for (idx, c) in self.conspicuity.iter_mut().enumerate() {
            let on = match idx {
                3 => self.config.flicker,
                4 => self.config.motion,
                _ => true,
            };
            if !on {
                continue;
            }
            normalize(c);
            let w = self.weights[idx];
            total_weight += w;
            s.iter_mut().zip(&c.data).for_each(|(s, v)| *s += w * v);
        }
        let inv = if total_weight > 0.0 { 1.0 / total_weight } else { 0.0 };
        s.iter_mut().zip(&self.border).for_each(|(v, b)| *v *= inv * b);
    }

    /// Level 0 of the intensity and colour-opponency pyramids from the frame (Itti et al. 1998, section 2.1).
    fn convert<const BPP: usize>(&mut self, pixels: &[u8]) {
        let i0 = &mut self.intensity[0].data;
        let mut max_i = 0.0f32;
        for (px, i) in pixels.chunks_exact(BPP).zip(i0.iter_mut()) {
            *i = (px[0] as f32 + px[1] as f32 + px[2] as f32) * (1.0 / 3.0);
            max_i = max_i.max(*i);
        }
        let min_i = (HUE_MIN_INTENSITY * max_i).max(f32::MIN_POSITIVE);
        let (rg0, by0) = (&mut self.red_green[0].data, &mut self.blue_yellow[0].data);
        for (((px, &i), rg), by) in pixels.chunks_exact(BPP).zip(i0.iter()).zip(rg0.iter_mut()).zip(by0.iter_mut()) {
            if i <= min_i {
                *rg = 0.0;
                *by = 0.0;
                continue;
            }
            // r, g, b normalized by intensity (they sum to 3) to decouple hue from intensity.
            let inv = 1.0 / i;
            let (r, g, b) = (px[0] as f32 * inv, px[1] as f32 * inv, px[2] as f32 * inv);
            // Broadly tuned channels, negative values set to zero.
            let red = (r - 0.5 * (g + b)).max(0.0);
            let green = (g - 0.5 * (r + b)).max(0.0);
            let blue = (b - 0.5 * (r + g)).max(0.0);
            let yellow = (0.5 * (r + g) - 0.5 * (r - g).abs() - b).max(0.0);
            *rg = red - green;
            *by = blue - yellow;
        }
    }
}

/// Per cell of a `w x h` map of a `frame_w x frame_h` frame, the border fade: along each axis a smoothstep
/// from 0 at the frame's edge to 1 at `frac` of the side in, the two axes multiplied (1 everywhere for
/// `frac` 0).
fn border_fade(w: usize, h: usize, frame_w: usize, frame_h: usize, frac: f32) -> Vec<f32> {
    let ramp = |cell: usize, frame: usize| -> f32 {
        if frac <= 0.0 {
            return 1.0;
        }
        // The cell's centre in normalized coordinates, as `SaliencyMap::cell_center_norm` puts it.
        let x = (cell as f32 + 0.5) * (1usize << MAP_LEVEL) as f32 / frame.max(1) as f32;
        let t = (x.min(1.0 - x) / frac).clamp(0.0, 1.0);
        t * t * (3.0 - 2.0 * t)
    };
    (0..w * h).map(|i| ramp(i % w, frame_w) * ramp(i / w, frame_h)).collect()
}

/// Adds N(cs) at scale 4 for the six (c, s) pairs of one feature pyramid into `acc` (the across-scale
/// addition: maps at scales 2 and 3 are reduced to scale 4 by the pyramid's own filter).
fn accumulate_center_surround(pyr: &[Plane], n_levels: usize, scratch: &mut Scratch, acc: &mut Plane) {
    let Scratch { cs, down3, down4, tmp } = scratch;
    for (ci, &c) in CENTER_LEVELS.iter().enumerate() {
        for &delta in &SURROUND_DELTAS {
            let s = (c + delta).min(n_levels - 1);
            let map = &mut cs[ci];
            center_surround(&pyr[c], &pyr[s], 1 << (s - c), map);
            normalize(map);
            let at4: &Plane = match c {
                2 => {
                    reduce(map, tmp, down3);
                    reduce(down3, tmp, down4);
                    down4
                }
                3 => {
                    reduce(map, tmp, down4);
                    down4
                }
                _ => map,
            };
            acc.data.iter_mut().zip(&at4.data).for_each(|(a, v)| *a += v);
        }
    }
}

/// `acc += N(map)`.
fn add_normalized(map: &mut Plane, acc: &mut Plane) {
    normalize(map);
    acc.data.iter_mut().zip(&map.data).for_each(|(a, v)| *a += v);
}

/// Reichardt motion detector at one level (Itti et al. 2003): R = E_prev(p) E_cur(p + d) - E_cur(p)
/// E_prev(p + d), d one pixel along `axis` (0: +x, 1: +y), on the even Gabor response whose wave vector
/// points along d. For a carrier of 4 px the shift is a quarter period, so R does not depend on phase and
/// is positive for motion toward +d. `pos` gets max(R, 0) (right or down), `neg` max(-R, 0) (left or up).
fn reichardt(cur: &Plane, prev: &Plane, axis: usize, pos: &mut Plane, neg: &mut Plane) {
    let (w, h) = (cur.width, cur.height);
    for y in 0..h {
        for x in 0..w {
            let q = if axis == 0 { y * w + (x + 1).min(w - 1) } else { (y + 1).min(h - 1) * w + x };
            let p = y * w + x;
            let r = prev.data[p] * cur.data[q] - cur.data[p] * prev.data[q];
            pos.data[p] = r.max(0.0);
            neg.data[p] = (-r).max(0.0);
        }
    }
}
