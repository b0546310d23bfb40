//! Bottom-up visual saliency after Itti, Koch and Niebur 1998 (with the video channels of Itti et al. 2003)
//! and the fixation targets it implies: what the saliency demo turns into gaze.
//!
//! # Pipeline (FACTS "Saliency")
//!
//! 1. From an RGB(A) frame: intensity I = (r + g + b) / 3; r, g, b divided by I where I exceeds a tenth of
//!    the frame's maximum (else no hue); the broadly tuned R = r - (g + b) / 2, G = g - (r + b) / 2,
//!    B = b - (r + g) / 2, Y = (r + g) / 2 - |r - g| / 2 - b, negatives set to zero; the opponent planes
//!    R - G and B - Y (pyramids are linear, so their pyramids are the differences of the four).
//! 2. Dyadic Gaussian pyramids of I, R - G and B - Y, 9 levels (1:1 to 1:256) where the frame allows
//!    (`plane::reduce`: separable binomial blur, then decimation by 2).
//! 3. Orientation: complex Gabor filters at 0, 45, 90 and 135 degrees on the intensity levels 2 to 8
//!    (separable because the envelope is isotropic; the magnitude of the DC-free response).
//! 4. Centre-surround differences |F(c) - F(s)|, c in {2, 3, 4}, s = c + {3, 4}, the surround interpolated
//!    bilinearly up to the centre: 6 intensity, 12 colour, 24 orientation feature maps.
//! 5. N(.) on each feature map (scale to [0, M], multiply by (M - m)^2, m the mean of the other local
//!    maxima), across-scale addition at scale 4, N(.) per orientation, then the conspicuity maps I, C, O.
//! 6. S = (N(I) + N(C) + N(O)) / 3 at scale 4 (1:16).
//!
//! For video, [`SaliencyConfig::VIDEO`] adds flicker (|I_n - I_(n-1)| per level) and motion (Reichardt
//! detectors on the even Gabor responses shifted by one pixel, right, left, down and up), each through the
//! same centre-surround and N(.) stages, and S averages five conspicuity maps.
//!
//! # From a frame to a gaze target
//!
//! ```
//! use gazeskin_shared::saliency::{FixationPlanner, PixelFormat, PlannerConfig, SaliencyConfig, SaliencyEngine};
//!
//! let (width, height) = (360, 288);
//! let mut engine = SaliencyEngine::new(width, height, SaliencyConfig::VIDEO)?;
//! let mut planner = FixationPlanner::new(PlannerConfig::default());
//! let frame = vec![128u8; width * height * 4]; // RGBA, rows top to bottom
//! let map = engine.process(&frame, PixelFormat::Rgba8)?;
//! let target = planner.next_fixation(map, 0.0);
//! // Hand target.position_norm ([0, 1]^2, x right, y down) to the saccade model; ask again after
//! // target.dwell_s seconds (and the saccade's own duration), with the map of the frame then on screen.
//! assert!(target.dwell_s > 0.0);
//! # Ok::<(), gazeskin_shared::saliency::SaliencyError>(())
//! ```
//!
//! [`metrics`] scores a map against human fixations (AUC-Judd, shuffled AUC, NSS) and [`fixations`] finds
//! those fixations in raw eye-tracker samples (I-VT).

mod engine;
mod error;
pub mod fixations;
pub mod metrics;
mod normalize;
mod plane;
pub mod scanpath;
mod target;
mod wta;

#[cfg(test)]
mod tests;

pub use engine::{
    BORDER_FRAC, CHANNEL_WEIGHTS, Channel, MAP_LEVEL, MAX_LEVELS, PixelFormat, SaliencyConfig, SaliencyEngine,
    SaliencyMap,
};
pub use error::{SaliencyError, SaliencyErrorKind};
pub use fixations::{DetectedFixation, GazeSample, IvtConfig, detect_fixations_ivt};
pub use metrics::{MapView, auc_judd, auc_shuffled, nss};
pub use scanpath::{ScanPathStats, ViewingGeometry, mean_distance_deg};
pub use target::SaliencyTarget;
pub use wta::{Fixation, FixationPlanner, PlannerConfig};

/// Shortest frame side the engine takes, in pixels: scale 4 then holds 2 pixels and the pyramid 6 levels.
pub const MIN_SIDE_PX: usize = 32;
/// Longest frame side the engine takes, in pixels (8K video; beyond it the buffers pass 1 GB).
pub const MAX_SIDE_PX: usize = 8192;
