//! [`SaliencyTarget`]: where the eyes should look over time, given the saliency maps of what is on screen:
//! the planner's fixations at their dwell times and, on video, pursuit of a salient target that moves.

use glam::Vec2;

use super::engine::SaliencyMap;
use super::wta::{FixationPlanner, PlannerConfig};

/// Time allowed for the saccade to a new target, added to each dwell (FACTS: 20 to 200 ms, most saccades of
/// scene viewing 30 to 50 ms). The saccade model adds its own latency after the target changes, which
/// shifts the whole scan path but not the fixations' lengths.
const SACCADE_ALLOWANCE_S: f64 = 0.05;

/// How far a followed target may move between two frames, in degrees: 2 degrees a frame is 60 deg/s at 30
/// fps, twice the fastest smooth pursuit (FACTS: about 30 deg/s), so a target pursuit can follow stays in
/// reach while a jump to another object does not.
const FOLLOW_RADIUS_DEG: f32 = 2.0;

/// A followed place must stay at least this share of the map's maximum (chosen: half; below it the target
/// has stopped being what stands out, and the dwell's end picks anew).
const FOLLOW_MIN_RELATIVE: f32 = 0.5;

/// A followed target that moves at least this far in a frame, in degrees, is being pursued: 0.1 degree a
/// frame is 3 deg/s at 30 fps, above fixational drift (FACTS: under about 5 deg/s is fixation, but the map's
/// peak does not drift) and below any pursuit worth the name.
const PURSUIT_MIN_STEP_DEG: f32 = 0.1;

/// Longest pursuit of one target before a new fixation is chosen, in seconds (chosen: viewers follow a
/// moving athlete for seconds; the next choice may well be the same target again).
const MAX_PURSUIT_S: f64 = 3.0;

/// The saliency driver's target: feed it each frame's map, hand its answer to the saccade model.
#[derive(Clone, Debug)]
pub struct SaliencyTarget {
    planner: FixationPlanner,
    follow: bool,
    next_fixation_s: f64,
    fixation_onset_s: f64,
    position_norm: Vec2,
}

impl SaliencyTarget {
    /// A target at the image's centre until the first map. `follow_motion`: pursue salient targets that move
    /// (for video; on a still the map does not move and following would only snap fixations to its grid).
    pub fn new(config: PlannerConfig, follow_motion: bool) -> SaliencyTarget {
        SaliencyTarget {
            planner: FixationPlanner::new(config),
            follow: follow_motion,
            next_fixation_s: f64::NEG_INFINITY,
            fixation_onset_s: f64::NEG_INFINITY,
            position_norm: Vec2::splat(0.5),
        }
    }

    /// The planner.
    pub fn planner(&self) -> &FixationPlanner {
        &self.planner
    }

    /// The current target in normalized image coordinates ([0, 1]^2, x right, y down).
    pub fn position_norm(&self) -> Vec2 {
        self.position_norm
    }

    /// Updates the target with `map`, the saliency of the frame on screen at `t_s` (non-decreasing): a new
    /// fixation when the dwell on the current one is over; else, when following, the current target moves
    /// with the salient spot under it, its inhibition with it, and while the spot moves the dwell lasts (up
    /// to [`MAX_PURSUIT_S`]): smooth pursuit of a salient moving target. Returns the target.
    pub fn update(&mut self, map: &SaliencyMap, t_s: f64) -> Vec2 {
        if t_s >= self.next_fixation_s {
            let f = self.planner.next_fixation(map, t_s);
            self.position_norm = f.position_norm;
            self.fixation_onset_s = t_s;
            self.next_fixation_s = t_s + f.dwell_s + SACCADE_ALLOWANCE_S;
        } else if self.follow
            && let Some(p) = self.planner.follow(map, self.position_norm, FOLLOW_RADIUS_DEG, FOLLOW_MIN_RELATIVE)
        {
            let step_deg = ((p - self.position_norm) * self.planner.deg_per_norm(map)).length();
            self.position_norm = p;
            self.planner.move_latest(p, t_s);
            if step_deg >= PURSUIT_MIN_STEP_DEG {
                let until = (t_s + SACCADE_ALLOWANCE_S).min(self.fixation_onset_s + MAX_PURSUIT_S);
                self.next_fixation_s = self.next_fixation_s.max(until);
            }
        }
        self.position_norm
    }
}
