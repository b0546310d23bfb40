//! Animation drivers: everything that produces a gaze vector g per frame (the pure-model part; the app's drivers build on it).
//!
//! Every driver implements [`Animator`]: ask it for the frame at a time and turn the [`AnimFrame`] into a
//! [`Gaze`] with the subject's aperture model. A renderer does, per frame,
//!
//! ```
//! # use gazeskin_shared::anim::{Animator, DriverConfig, GazeDriver};
//! # let model = gazeskin_shared::synthetic::model(8, 2, 5, 1);
//! let mut driver = GazeDriver::new(DriverConfig::default(), 7); // seeded: the same seed, the same eyes
//! let mut g = gazeskin_shared::Gaze::ZERO;
//! for frame_idx in 0..3 {
//!     driver.step(1.0 / 60.0, &model.aperture, &mut g); // or driver.gaze_at(t_s, &model.aperture)
//! }
//! ```
//!
//! The drivers:
//!
//! - [`driver::GazeDriver`]: procedural eyes: saccades on the main sequence ([`saccade`]), fixation drift and
//!   microsaccades, smooth pursuit with catch-up saccades, lid saccades, blinks ([`blink`]), vergence on a 3D
//!   target, Listing torsion and the vestibulo-ocular reflex for a moving head ([`binocular`]);
//! - [`keyframes::KeyframeClip`]: keyframed curves from a JSON document (the format is documented there);
//! - [`tracker::GazeRecording`]: eye-tracker CSV/TSV recordings (screen pixels or degrees) played back;
//! - [`arkit::FaceRecording`]: Apple ARKit / Live Link Face CSV exports played back.
//!
//! Importers return [`ImportError`], whose message names the line and column that is wrong and how to fix it.
//!
//! Conventions: time in seconds as `f64` (an hour at 1 kHz stays exact), angles in the gaze vector in radians,
//! degrees where a name says `_deg`, lengths in mm; head coordinates as in [`crate::fick`]. "Left" and
//! "right" are the subject's (the character's) own.

pub mod arkit;
pub mod binocular;
pub mod blink;
mod csv;
pub mod driver;
mod error;
pub mod keyframes;
pub mod saccade;
pub mod tracker;

#[cfg(test)]
mod tests;

use glam::{Quat, Vec3};

use crate::fick::gaze_direction;
use crate::gaze::{ActionUnit, Eye, Gaze};
use crate::model::ApertureModel;

pub use arkit::{FacePlayer, FaceRecording, LiveLinkOptions, parse_live_link_csv};
pub use binocular::{EyeGeometry, Vor, VorConfig};
pub use blink::{BlinkConfig, BlinkContext, BlinkModel, BlinkShape};
pub use driver::{DriverConfig, DriverEvent, GazeDriver};
pub use error::{ImportError, ImportErrorKind, ImportWarning};
pub use keyframes::{KeyframeClip, KeyframePlayer, parse_keyframes};
pub use saccade::{MainSequence, SaccadeProfile};
pub use tracker::{GazeRecording, RecordingPlayer, TrackerOptions, parse_tracker};

/// What a driver produces for one moment; [`AnimFrame::to_gaze`] turns it into g.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AnimFrame {
    /// Time in seconds.
    pub t_s: f64,
    /// Per eye (left, right): Fick horizontal, vertical and torsion in radians, eye in head.
    pub fick_radians: [Vec3; 2],
    /// Per eye: the vertical angle (radians) the lids follow; the eye's own vertical angle except during and
    /// just after lid saccades (the lids lag and undershoot upward saccades).
    pub lid_vertical_radians: [f32; 2],
    /// Closing factor c per eye, 1 open, 0 closed.
    pub closing: [f32; 2],
    /// Medial shift of the lower lid per eye in [0, 1] (blinks); not part of g, for renderers that model it.
    pub lower_lid_medial: [f32; 2],
    /// Action-unit strengths in gaze-vector order (AU1, AU2, AU4, AU5, AU43, AU44).
    pub action_units: [f32; ActionUnit::COUNT],
    /// Per eye, upper and lower apertures in mm that replace the aperture model's (keyframed apertures).
    pub aperture_overrides_mm: [[Option<f32>; 2]; 2],
    /// Head rotation from rest (head frame to world); eye angles are already relative to the head.
    pub head_rotation: Quat,
}

impl Default for AnimFrame {
    fn default() -> Self {
        AnimFrame {
            t_s: 0.0,
            fick_radians: [Vec3::ZERO; 2],
            lid_vertical_radians: [0.0; 2],
            closing: [1.0; 2],
            lower_lid_medial: [0.0; 2],
            action_units: [0.0; ActionUnit::COUNT],
            aperture_overrides_mm: [[None; 2]; 2],
            head_rotation: Quat::IDENTITY,
        }
    }
}

impl AnimFrame {
    /// Writes this frame into `g`: Fick angles, action units (clamped to [0, 1]), then both apertures from
    /// `aperture` with the closing factors, evaluated at the lids' vertical angle (or the keyframed apertures).
    pub fn write_gaze(&self, aperture: &ApertureModel, g: &mut Gaze) {
        for eye in Eye::BOTH {
            let f = self.fick_radians[eye.idx()];
            g.set_fick_radians(eye, f.x, f.y, f.z);
        }
        for au in ActionUnit::ALL {
            g.set_au(au, self.action_units[au.idx()]);
        }
        g.clamp_action_units();
        let mut lids = *g;
        for eye in Eye::BOTH {
            lids.0[Gaze::vertical_idx(eye)] = self.lid_vertical_radians[eye.idx()];
        }
        aperture.apply(&mut lids, self.closing);
        for eye in Eye::BOTH {
            let [upper, lower] = self.aperture_overrides_mm[eye.idx()];
            let upper = upper.unwrap_or(lids.upper_aperture_mm(eye));
            let lower = lower.unwrap_or(lids.lower_aperture_mm(eye));
            g.set_apertures_mm(eye, upper, lower);
        }
    }

    /// This frame as g (see [`AnimFrame::write_gaze`]).
    pub fn to_gaze(&self, aperture: &ApertureModel) -> Gaze {
        let mut g = Gaze::ZERO;
        self.write_gaze(aperture, &mut g);
        g
    }

    /// `eye`'s line of sight in world coordinates (unit vector): the head rotation applied to the eye's.
    pub fn line_of_sight_world(&self, eye: Eye) -> Vec3 {
        let f = self.fick_radians[eye.idx()];
        self.head_rotation * gaze_direction(f.x, f.y)
    }

    /// Sets both eyes' lid angles to their eyes' vertical angles (lids follow the eyes 1:1).
    pub fn lids_follow_eyes(&mut self) {
        for eye in Eye::BOTH {
            self.lid_vertical_radians[eye.idx()] = self.fick_radians[eye.idx()].y;
        }
    }
}

/// Anything that gives an [`AnimFrame`] for a time: the procedural driver and the players.
pub trait Animator {
    /// The frame at `t_s` seconds. Procedural drivers advance their state, so they expect non-decreasing
    /// times; players of recordings and clips accept any time.
    fn frame_at(&mut self, t_s: f64) -> AnimFrame;

    /// The gaze vector at `t_s`: [`Animator::frame_at`] then [`AnimFrame::to_gaze`].
    fn gaze_at(&mut self, t_s: f64, aperture: &ApertureModel) -> Gaze {
        self.frame_at(t_s).to_gaze(aperture)
    }
}
