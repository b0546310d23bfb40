//! The procedural gaze driver: saccades, fixation, pursuit, lid saccades, blinks, vergence and the VOR.
//!
//! The driver keeps the cyclopean line of sight as world azimuth and elevation (degrees, the Fick angles of
//! a world direction) plus a fixation distance, and moves it as the oculomotor system would:
//!
//! - a target further than `saccade_threshold_deg` from the line of sight gets a saccade after a latency
//!   (FACTS: 180 to 200 ms, range 100 to 300), sized and timed by the main sequence ([`MainSequence`]);
//! - a moving target is followed by smooth pursuit (gain near 1 up to about 30 deg/s, FACTS), and errors that
//!   build up get catch-up saccades aimed where the target will be when the saccade ends;
//! - during fixation the eye drifts (a random walk) and makes microsaccades (FACTS: 0.1 to 1 degree, 1 to 2
//!   per second) that mostly correct the drift;
//! - without a target ([`GazeDriver::look_around`]) the driver picks its own fixations around a point of
//!   interest, about 3 saccades a second (FACTS: free viewing), with occasional glances 25 to 35 degrees away;
//! - the upper lid follows vertical gaze, with lid saccades that start 5 ms after the eye's and peak with it;
//!   downward ones match the eye, upward ones are smaller and slower and the lid drifts after (Becker and
//!   Fuchs 1988 via FACTS);
//! - blinks come from [`BlinkModel`], which also hears about every gaze shift;
//! - both eyes look at the 3D fixation point from their own centres (vergence), torsion from Listing's law,
//!   and the [`Vor`] counter-rotates the eyes against head rotations set with
//!   [`GazeDriver::set_head_rotation`].
//!
//! Figures marked "chosen" are not in FACTS; they are typical values that give natural motion.

use glam::{Quat, Vec2, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, LogNormal, Normal, StandardNormal};

use super::binocular::{EyeGeometry, Vor, VorConfig};
use super::blink::{BlinkConfig, BlinkContext, BlinkEvent, BlinkModel};
use super::saccade::{MainSequence, SaccadeProfile};
use super::{AnimFrame, Animator};
use crate::fick::{gaze_direction, try_direction_to_fick};
use crate::gaze::{ActionUnit, Eye, Gaze};
use crate::model::ApertureModel;

/// Saccade latency to a new target.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LatencyConfig {
    /// Mean latency in seconds (FACTS: 180 to 200 ms).
    pub mean_s: f32,
    /// Standard deviation in seconds (chosen).
    pub sd_s: f32,
    /// Shortest and longest latency in seconds (FACTS: range 100 to 300 ms).
    pub range_s: [f32; 2],
}

impl Default for LatencyConfig {
    fn default() -> Self {
        LatencyConfig { mean_s: 0.19, sd_s: 0.03, range_s: [0.1, 0.3] }
    }
}

/// Fixational eye movements.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FixationConfig {
    /// Microsaccades per second during fixation (FACTS: 1 to 2).
    pub microsaccade_rate_hz: f32,
    /// Median microsaccade amplitude in degrees (FACTS: typically 0.5 or less).
    pub microsaccade_median_deg: f32,
    /// Smallest and largest microsaccade in degrees (FACTS: 0.1 to 1).
    pub microsaccade_range_deg: [f32; 2],
    /// Drift as a random walk: standard deviation in degrees after one second, per axis (chosen).
    pub drift_deg_per_sqrt_s: f32,
}

impl Default for FixationConfig {
    fn default() -> Self {
        FixationConfig {
            microsaccade_rate_hz: 1.5,
            microsaccade_median_deg: 0.35,
            microsaccade_range_deg: [0.1, 1.0],
            drift_deg_per_sqrt_s: 0.15,
        }
    }
}

impl FixationConfig {
    /// No drift and no microsaccades (a perfectly steady fixation, for tests and stills).
    pub fn steady() -> FixationConfig {
        FixationConfig { microsaccade_rate_hz: 0.0, drift_deg_per_sqrt_s: 0.0, ..FixationConfig::default() }
    }
}

/// Smooth pursuit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PursuitConfig {
    /// Eye over target velocity (FACTS: gain near 1).
    pub gain: f32,
    /// Fastest pursuit in deg/s (FACTS: up to about 30 deg/s); faster targets need catch-up saccades.
    pub max_velocity_deg_s: f32,
    /// Time constant in seconds with which the pursuit velocity follows the target's (chosen; pursuit starts
    /// about 100 ms after target motion).
    pub time_constant_s: f32,
    /// Latency of a catch-up saccade in seconds (chosen; shorter than to a new target).
    pub catch_up_latency_s: f32,
    /// Target speed in deg/s above which the driver counts as pursuing (chosen).
    pub pursuing_above_deg_s: f32,
}

impl Default for PursuitConfig {
    fn default() -> Self {
        PursuitConfig {
            gain: 1.0,
            max_velocity_deg_s: 30.0,
            time_constant_s: 0.1,
            catch_up_latency_s: 0.1,
            pursuing_above_deg_s: 2.0,
        }
    }
}

/// Lid saccades (Becker and Fuchs 1988 via FACTS).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LidConfig {
    /// Delay of the lid saccade after the eye saccade in seconds (FACTS: about 5 ms).
    pub delay_s: f32,
    /// Share of an upward eye saccade the lid saccade covers (FACTS: "often smaller"; 0.8 chosen).
    pub upward_gain: f32,
    /// Upward lid saccades last this many times the eye's (FACTS: "slower"; 1.3 chosen).
    pub upward_duration_factor: f32,
    /// Time constant in seconds of the lid's drift back to 1:1 after a lid saccade (chosen).
    pub drift_time_constant_s: f32,
}

impl Default for LidConfig {
    fn default() -> Self {
        LidConfig { delay_s: 0.005, upward_gain: 0.8, upward_duration_factor: 1.3, drift_time_constant_s: 0.25 }
    }
}

/// Self-paced looking around when there is no target.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IdleConfig {
    /// The point of interest in world coordinates (mm); fixations scatter around it.
    pub centre_mm: Vec3,
    /// Standard deviation of the fixations around it in degrees, per axis (chosen).
    pub spread_deg: f32,
    /// Mean fixation duration in seconds (FACTS: about 3 saccades a second in free viewing).
    pub fixation_mean_s: f32,
    /// Log-normal shape of the fixation durations (chosen).
    pub fixation_sigma: f32,
    /// Shortest fixation in seconds (chosen).
    pub fixation_min_s: f32,
    /// Share of fixations that glance away, 25 to 35 degrees from the centre (chosen).
    pub glance_share: f32,
}

impl Default for IdleConfig {
    fn default() -> Self {
        IdleConfig {
            // A viewer's face in front of the character at conversation distance.
            centre_mm: Vec3::new(0.0, 0.0, 650.0),
            spread_deg: 5.0,
            fixation_mean_s: 0.33,
            fixation_sigma: 0.5,
            fixation_min_s: 0.1,
            glance_share: 0.01,
        }
    }
}

/// Everything [`GazeDriver`] needs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DriverConfig {
    /// Saccade duration and peak velocity by amplitude.
    pub main_sequence: MainSequence,
    /// Latency of saccades to new targets.
    pub latency: LatencyConfig,
    /// A target further than this (degrees) from the line of sight gets a saccade (chosen).
    pub saccade_threshold_deg: f32,
    /// Drift and microsaccades.
    pub fixation: FixationConfig,
    /// Smooth pursuit.
    pub pursuit: PursuitConfig,
    /// Lid saccades.
    pub lids: LidConfig,
    /// Blinks; `None` for none.
    pub blink: Option<BlinkConfig>,
    /// The vestibulo-ocular reflex.
    pub vor: VorConfig,
    /// Eye centres, head pivot, oculomotor range.
    pub geometry: EyeGeometry,
    /// Looking around without a target.
    pub idle: IdleConfig,
    /// Time constant in seconds of vergence changes (chosen; vergence is slower than saccades).
    pub vergence_time_constant_s: f32,
    /// Largest internal step in seconds: longer steps are split (saccades are timed to within it).
    pub max_substep_s: f32,
}

impl Default for DriverConfig {
    fn default() -> Self {
        DriverConfig {
            main_sequence: MainSequence::default(),
            latency: LatencyConfig::default(),
            saccade_threshold_deg: 1.0,
            fixation: FixationConfig::default(),
            pursuit: PursuitConfig::default(),
            lids: LidConfig::default(),
            blink: Some(BlinkConfig::default()),
            vor: VorConfig::default(),
            geometry: EyeGeometry::default(),
            idle: IdleConfig::default(),
            vergence_time_constant_s: 0.15,
            max_substep_s: 0.005,
        }
    }
}

/// What made a saccade.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SaccadeKind {
    /// To a new target, after the latency.
    Targeted,
    /// Self-paced, while looking around.
    Idle,
    /// Catch-up during pursuit.
    CatchUp,
    /// A microsaccade during fixation.
    Micro,
}

/// One saccade as it was planned.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SaccadeEvent {
    /// Start time in seconds.
    pub start_s: f64,
    /// Amplitude in degrees (of the cyclopean line of sight).
    pub amplitude_deg: f32,
    /// Duration in seconds.
    pub duration_s: f32,
    /// Peak velocity in deg/s.
    pub peak_velocity_deg_s: f32,
    /// Vertical component in degrees (+ up).
    pub vertical_deg: f32,
    /// What made it.
    pub kind: SaccadeKind,
}

/// Something that happened in the driver (see [`GazeDriver::set_record_events`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DriverEvent {
    /// A saccade started.
    Saccade(SaccadeEvent),
    /// A blink started.
    Blink(BlinkEvent),
}

#[derive(Clone, Copy, Debug)]
struct ActiveSaccade {
    start_s: f64,
    from_deg: Vec2,
    to_deg: Vec2,
    profile: SaccadeProfile,
}

impl ActiveSaccade {
    fn position_deg(&self, t_s: f64) -> Vec2 {
        self.from_deg + (self.to_deg - self.from_deg) * self.profile.fraction_at((t_s - self.start_s) as f32)
    }

    fn end_s(&self) -> f64 {
        self.start_s + self.profile.duration_s as f64
    }
}

#[derive(Clone, Copy, Debug)]
struct LidSaccade {
    start_s: f64,
    from_deg: f32,
    amplitude_deg: f32,
    profile: SaccadeProfile,
}

impl LidSaccade {
    fn level_deg(&self, t_s: f64) -> f32 {
        self.from_deg + self.amplitude_deg * self.profile.fraction_at((t_s - self.start_s) as f32)
    }

    fn end_s(&self) -> f64 {
        self.start_s + self.profile.duration_s as f64
    }
}

/// The target as the eyes see it in one substep: what [`GazeDriver::substep`] moves the eyes toward.
#[derive(Clone, Copy, Debug)]
struct TargetSight {
    /// World azimuth and elevation of the target from the cyclopean eye in degrees.
    deg: Vec2,
    /// 1 / the target's distance from the cyclopean eye (at least 10 mm), per mm.
    inverse_distance_per_mm: f32,
    /// The target's angular velocity in deg/s (zero on a jump).
    velocity_deg_s: Vec2,
    /// Whether it moves fast enough to count as pursued ([`PursuitConfig::pursuing_above_deg_s`]).
    pursuing: bool,
}

/// The procedural gaze driver; see the module documentation. Deterministic: the same config, seed and
/// sequence of calls give the same frames.
#[derive(Clone, Debug)]
pub struct GazeDriver {
    config: DriverConfig,
    rng: ChaCha8Rng,
    blinks: Option<BlinkModel>,
    vor: Vor,
    t_s: f64,
    head: Quat,
    target_mm: Option<Vec3>,
    idle_target_mm: Vec3,
    next_idle_shift_s: f64,
    last_target_mm: Option<Vec3>,
    target_velocity_deg_s: Vec2,
    position_deg: Vec2,
    inverse_distance_per_mm: f32,
    pursuit_velocity_deg_s: Vec2,
    saccade: Option<ActiveSaccade>,
    pending: Option<(f64, SaccadeKind)>,
    lid_saccade: Option<LidSaccade>,
    lid_offset_deg: f32,
    last_cyclopean_mm: Vec3,
    action_units: [f32; ActionUnit::COUNT],
    frame: AnimFrame,
    record_events: bool,
    events: Vec<DriverEvent>,
}

/// World azimuth and elevation in degrees (Fick angles of a world direction) of `direction`.
fn angles_deg(direction: Vec3) -> Vec2 {
    let (h, v) = try_direction_to_fick(direction).unwrap_or((0.0, 0.0));
    Vec2::new(h.to_degrees(), v.to_degrees())
}

fn direction(angles_deg: Vec2) -> Vec3 {
    gaze_direction(angles_deg.x.to_radians(), angles_deg.y.to_radians())
}

impl GazeDriver {
    /// A driver at time 0, head at rest, looking around its idle centre.
    pub fn new(config: DriverConfig, seed: u64) -> GazeDriver {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        // The blink model draws from its own stream, so blink timing does not depend on the saccades.
        let blinks = config.blink.map(|b| BlinkModel::new(b, rng.random()));
        let cyc = config.geometry.cyclopean_mm();
        let to_centre = config.idle.centre_mm - cyc;
        let mut driver = GazeDriver {
            config,
            rng,
            blinks,
            vor: Vor::new(config.vor),
            t_s: 0.0,
            head: Quat::IDENTITY,
            target_mm: None,
            idle_target_mm: config.idle.centre_mm,
            next_idle_shift_s: 0.0,
            last_target_mm: None,
            target_velocity_deg_s: Vec2::ZERO,
            position_deg: angles_deg(to_centre),
            inverse_distance_per_mm: 1.0 / to_centre.length().max(1.0),
            pursuit_velocity_deg_s: Vec2::ZERO,
            saccade: None,
            pending: None,
            lid_saccade: None,
            lid_offset_deg: 0.0,
            last_cyclopean_mm: config.geometry.cyclopean_mm(),
            action_units: [0.0; ActionUnit::COUNT],
            frame: AnimFrame::default(),
            record_events: false,
            events: Vec::new(),
        };
        driver.next_idle_shift_s = driver.draw_fixation_s() as f64;
        driver.update_frame();
        driver
    }

    /// The configuration.
    pub fn config(&self) -> &DriverConfig {
        &self.config
    }

    /// The driver's time in seconds.
    pub fn time_s(&self) -> f64 {
        self.t_s
    }

    /// The latest frame.
    pub fn frame(&self) -> &AnimFrame {
        &self.frame
    }

    /// Keep a log of saccades and blinks for [`GazeDriver::take_events`] (off by default).
    pub fn set_record_events(&mut self, on: bool) {
        self.record_events = on;
        if let Some(b) = &mut self.blinks {
            b.set_record_events(on);
        }
    }

    /// The saccades and blinks started since the last call (when recording), saccades first.
    pub fn take_events(&mut self) -> Vec<DriverEvent> {
        let mut out = std::mem::take(&mut self.events);
        if let Some(b) = &mut self.blinks {
            out.extend(b.take_events().into_iter().map(DriverEvent::Blink));
        }
        out
    }

    /// Fixate `target_mm` (world coordinates). Call it every frame for a moving target: the driver pursues it.
    pub fn look_at(&mut self, target_mm: Vec3) {
        self.target_mm = Some(target_mm);
    }

    /// Drop the target and look around the idle centre.
    pub fn look_around(&mut self) {
        if self.target_mm.take().is_some() {
            self.next_idle_shift_s = self.t_s + self.draw_fixation_s() as f64;
        }
    }

    /// The head rotation (head frame to world) from the next step on; the VOR compensates for it.
    pub fn set_head_rotation(&mut self, head: Quat) {
        self.head = head.normalize();
    }

    /// The action-unit strengths written into every frame (gaze-vector order).
    pub fn set_action_units(&mut self, strengths: [f32; ActionUnit::COUNT]) {
        self.action_units = strengths;
    }

    /// The spontaneous blink rate of `context` from now on ([`BlinkContext`]; no effect without blinks).
    pub fn set_blink_context(&mut self, context: BlinkContext) {
        if let Some(b) = &mut self.blinks {
            b.set_context(context);
        }
        if let Some(b) = &mut self.config.blink {
            b.rate_per_min = context.rate_per_min();
        }
    }

    /// Blink now (unless a blink is running).
    pub fn trigger_blink(&mut self) {
        if let Some(b) = &mut self.blinks {
            b.trigger(self.t_s);
        }
    }

    /// Advances by `dt_s` (split into steps of at most `max_substep_s`) and writes the new frame into `out`
    /// (Fick angles, apertures from `aperture` with the blink's closing factors, action units).
    pub fn step(&mut self, dt_s: f32, aperture: &ApertureModel, out: &mut Gaze) {
        self.advance(dt_s);
        self.frame.write_gaze(aperture, out);
    }

    /// Advances by `dt_s` seconds (at most 10 s per call; longer calls are cut) and returns the new frame.
    pub fn advance(&mut self, dt_s: f32) -> &AnimFrame {
        let dt_s = if dt_s.is_finite() { dt_s.clamp(0.0, 10.0) } else { 0.0 };
        let max = self.config.max_substep_s.max(1e-4);
        let n = (dt_s / max).ceil().max(1.0) as usize;
        let h = dt_s / n as f32;
        for _ in 0..n {
            self.substep(h);
        }
        self.update_frame();
        &self.frame
    }

    fn draw_fixation_s(&mut self) -> f32 {
        let i = self.config.idle;
        let sigma = i.fixation_sigma.max(1e-3);
        let mu = i.fixation_mean_s.max(1e-3).ln() - 0.5 * sigma * sigma;
        let d = LogNormal::new(mu, sigma).map(|d| d.sample(&mut self.rng)).unwrap_or(i.fixation_mean_s);
        d.max(i.fixation_min_s)
    }

    fn draw_latency_s(&mut self) -> f32 {
        let l = self.config.latency;
        let n: f32 = StandardNormal.sample(&mut self.rng);
        (l.mean_s + l.sd_s * n).clamp(l.range_s[0], l.range_s[1])
    }

    fn cyclopean_world_mm(&self) -> Vec3 {
        self.config.geometry.head_to_world(self.head, self.config.geometry.cyclopean_mm())
    }

    fn pick_idle_target(&mut self) {
        let i = self.config.idle;
        let cyc = self.cyclopean_world_mm();
        let to_centre = i.centre_mm - cyc;
        let centre = angles_deg(to_centre);
        let offset = if self.rng.random::<f32>() < i.glance_share {
            let angle = self.rng.random_range(0.0..std::f32::consts::TAU);
            let r = self.rng.random_range(25.0..35.0);
            Vec2::new(angle.cos(), angle.sin()) * r
        } else {
            let n = Normal::new(0.0, i.spread_deg.max(0.0)).unwrap_or(Normal::new(0.0, 0.0).expect("zero sd"));
            Vec2::new(n.sample(&mut self.rng), n.sample(&mut self.rng))
        };
        let m = self.config.geometry.max_eccentricity_radians.to_degrees() - 5.0;
        let angles = (centre + offset).clamp(Vec2::splat(-m), Vec2::splat(m));
        self.idle_target_mm = cyc + to_centre.length().max(100.0) * direction(angles);
    }

    fn start_saccade(&mut self, to_deg: Vec2, kind: SaccadeKind) {
        let from_deg = self.position_deg;
        let amplitude = (to_deg - from_deg).length();
        if amplitude < 1e-3 {
            return;
        }
        let profile = self.config.main_sequence.profile(amplitude);
        let s = ActiveSaccade { start_s: self.t_s, from_deg, to_deg, profile };
        self.saccade = Some(s);
        self.pending = None;
        // The lid saccade: 5 ms late, peaks with the eye; downward ones match the eye, upward ones fall short.
        let lids = self.config.lids;
        let lid_from = from_deg.y + self.lid_offset_deg;
        let lid_to_match = to_deg.y - lid_from;
        let (lid_amplitude, lid_duration) = if to_deg.y < from_deg.y {
            (lid_to_match, (profile.duration_s - 2.0 * lids.delay_s).max(0.01))
        } else {
            (lid_to_match * lids.upward_gain, profile.duration_s * lids.upward_duration_factor)
        };
        let lid_profile = self.config.main_sequence.profile(lid_amplitude.abs());
        let lid_profile = SaccadeProfile::new(lid_amplitude.abs(), lid_duration, lid_profile.peak_velocity_deg_s);
        self.lid_saccade = Some(LidSaccade {
            start_s: self.t_s + lids.delay_s as f64,
            from_deg: lid_from,
            amplitude_deg: lid_amplitude,
            profile: lid_profile,
        });
        if let Some(b) = &mut self.blinks {
            b.notify_gaze_shift(self.t_s, amplitude);
        }
        if self.record_events {
            self.events.push(DriverEvent::Saccade(SaccadeEvent {
                start_s: self.t_s,
                amplitude_deg: amplitude,
                duration_s: profile.duration_s,
                peak_velocity_deg_s: profile.peak_velocity_deg_s,
                vertical_deg: to_deg.y - from_deg.y,
                kind,
            }));
        }
    }

    /// Advances by one substep of `dt_s` seconds: the VOR, the head's translation, the idle fixations, the
    /// target and pursuit, vergence, the eye (a running saccade or fixation), the lids.
    fn substep(&mut self, dt_s: f32) {
        self.t_s += dt_s as f64;
        let t = self.t_s;
        self.vor.update(t, dt_s, self.head);
        let cyc = self.cyclopean_world_mm();
        if cyc != self.last_cyclopean_mm {
            self.follow_head_translation(cyc);
        }
        if self.target_mm.is_none() && t >= self.next_idle_shift_s && self.saccade.is_none() {
            self.shift_idle_fixation(t, cyc);
        }
        let sight = self.sight_target(cyc, dt_s);
        self.pursue(sight.velocity_deg_s, dt_s);
        self.verge(sight.inverse_distance_per_mm, dt_s);
        match self.saccade {
            Some(s) => self.continue_saccade(s, t, dt_s),
            None => self.fixate(t, dt_s, sight),
        }
        self.move_lids(t, dt_s);
    }

    /// The head moved the eyes to `cyc` (world, mm): keeps the same fixation point (the translational
    /// reflex, taken as perfect), re-expressed from where the eyes are now, and shifts a running saccade
    /// with it.
    fn follow_head_translation(&mut self, cyc: Vec3) {
        let fixation = self.last_cyclopean_mm + direction(self.position_deg) / self.inverse_distance_per_mm;
        let shift = angles_deg(fixation - cyc) - self.position_deg;
        self.position_deg += shift;
        self.inverse_distance_per_mm = 1.0 / (fixation - cyc).length().max(10.0);
        if let Some(s) = &mut self.saccade {
            s.from_deg += shift;
            s.to_deg += shift;
        }
        self.last_cyclopean_mm = cyc;
    }

    /// A self-paced fixation when there is no target: picks the next idle target and when to pick the one
    /// after, and saccades to it from `cyc` unless it is within 0.05 degrees of the line of sight.
    fn shift_idle_fixation(&mut self, t: f64, cyc: Vec3) {
        self.pick_idle_target();
        self.next_idle_shift_s = t + self.draw_fixation_s() as f64;
        let to = angles_deg(self.idle_target_mm - cyc);
        if (to - self.position_deg).length() > 0.05 {
            self.start_saccade(to, SaccadeKind::Idle);
        }
    }

    /// The target (the idle one without a target) as seen from `cyc` in this substep of `dt_s` seconds. Its
    /// velocity is seen from where the eyes are now (so head translation is not target motion); a jump (more
    /// than 2 degrees in one step) is a new target, not motion.
    fn sight_target(&mut self, cyc: Vec3, dt_s: f32) -> TargetSight {
        let target_mm = self.target_mm.unwrap_or(self.idle_target_mm);
        let to_target = target_mm - cyc;
        let deg = angles_deg(to_target);
        let velocity_deg_s = match self.last_target_mm {
            Some(last) if dt_s > 0.0 => {
                let step = deg - angles_deg(last - cyc);
                if step.length() < 2.0 { step / dt_s } else { Vec2::ZERO }
            }
            _ => Vec2::ZERO,
        };
        self.last_target_mm = Some(target_mm);
        self.target_velocity_deg_s = velocity_deg_s;
        TargetSight {
            deg,
            inverse_distance_per_mm: 1.0 / to_target.length().max(10.0),
            velocity_deg_s,
            pursuing: velocity_deg_s.length() > self.config.pursuit.pursuing_above_deg_s,
        }
    }

    /// Smooth pursuit: the pursuit velocity follows the target's (times the gain, at most the fastest
    /// pursuit) with the pursuit time constant.
    fn pursue(&mut self, target_velocity_deg_s: Vec2, dt_s: f32) {
        let p = self.config.pursuit;
        let commanded = (target_velocity_deg_s * p.gain).clamp_length_max(p.max_velocity_deg_s);
        let k = 1.0 - (-dt_s / p.time_constant_s.max(1e-4)).exp();
        self.pursuit_velocity_deg_s += (commanded - self.pursuit_velocity_deg_s) * k;
    }

    /// Vergence: the fixation distance follows the target's with the vergence time constant.
    fn verge(&mut self, target_inverse_distance_per_mm: f32, dt_s: f32) {
        let kv = 1.0 - (-dt_s / self.config.vergence_time_constant_s.max(1e-4)).exp();
        self.inverse_distance_per_mm += (target_inverse_distance_per_mm - self.inverse_distance_per_mm) * kv;
    }

    /// The running saccade `s` moves the eye to its position at `t`; pursuit keeps moving its goal, and it
    /// ends at its end time.
    fn continue_saccade(&mut self, mut s: ActiveSaccade, t: f64, dt_s: f32) {
        s.to_deg += self.pursuit_velocity_deg_s * dt_s;
        self.position_deg = s.position_deg(t);
        self.saccade = if t >= s.end_s() { None } else { Some(s) };
    }

    /// Fixation: pursuit and drift move the eye; a target off the line of sight gets a saccade after a
    /// latency (aimed where it will be when the saccade ends), one on it a microsaccade now and then.
    fn fixate(&mut self, t: f64, dt_s: f32, sight: TargetSight) {
        self.position_deg += self.pursuit_velocity_deg_s * dt_s;
        self.drift(dt_s);
        let error = sight.deg - self.position_deg;
        match self.pending {
            Some((at, kind)) if t >= at => {
                self.pending = None;
                if error.length() > 0.5 * self.config.saccade_threshold_deg {
                    // Aim where the target will be at the end of the saccade.
                    let amplitude = error.length();
                    let lead = sight.velocity_deg_s - self.pursuit_velocity_deg_s;
                    let d = self.config.main_sequence.duration_s(amplitude);
                    self.start_saccade(sight.deg + lead * d, kind);
                }
            }
            Some(_) => {}
            None if error.length() > self.config.saccade_threshold_deg => {
                let (latency, kind) = if sight.pursuing {
                    (self.config.pursuit.catch_up_latency_s, SaccadeKind::CatchUp)
                } else {
                    (self.draw_latency_s(), SaccadeKind::Targeted)
                };
                self.pending = Some((t + latency as f64, kind));
            }
            None => {
                let rate = self.config.fixation.microsaccade_rate_hz.max(0.0);
                if !sight.pursuing && rate > 0.0 && self.rng.random::<f32>() < 1.0 - (-rate * dt_s).exp() {
                    self.microsaccade(error);
                }
            }
        }
    }

    /// Fixational drift over `dt_s` seconds: a random-walk step of the line of sight.
    fn drift(&mut self, dt_s: f32) {
        let f = self.config.fixation;
        if f.drift_deg_per_sqrt_s > 0.0 {
            let sd = f.drift_deg_per_sqrt_s * dt_s.sqrt();
            let (nx, ny): (f32, f32) = (StandardNormal.sample(&mut self.rng), StandardNormal.sample(&mut self.rng));
            self.position_deg += Vec2::new(nx, ny) * sd;
        }
    }

    /// The lids: during a lid saccade the lid follows its own profile; after it, it drifts back to 1:1.
    fn move_lids(&mut self, t: f64, dt_s: f32) {
        if let Some(l) = self.lid_saccade {
            self.lid_offset_deg = l.level_deg(t) - self.position_deg.y;
            if t >= l.end_s() {
                self.lid_saccade = None;
            }
        } else {
            let tau = self.config.lids.drift_time_constant_s.max(1e-4);
            self.lid_offset_deg *= (-dt_s / tau).exp();
        }
    }

    fn microsaccade(&mut self, error_deg: Vec2) {
        let f = self.config.fixation;
        let sigma = 0.5f32;
        let amplitude = LogNormal::new(f.microsaccade_median_deg.max(1e-3).ln(), sigma)
            .map(|d| d.sample(&mut self.rng))
            .unwrap_or(f.microsaccade_median_deg)
            .clamp(f.microsaccade_range_deg[0], f.microsaccade_range_deg[1]);
        // Mostly corrective: toward the target when the drift has carried the eye off it, else random.
        let towards = (error_deg.length() / 0.5).min(0.8);
        let dir = if self.rng.random::<f32>() < towards {
            error_deg.normalize_or_zero()
        } else {
            let a = self.rng.random_range(0.0..std::f32::consts::TAU);
            Vec2::new(a.cos(), a.sin())
        };
        if dir != Vec2::ZERO {
            self.start_saccade(self.position_deg + dir * amplitude, SaccadeKind::Micro);
        }
    }

    fn update_frame(&mut self) {
        let g = self.config.geometry;
        let fixation_mm = self.cyclopean_world_mm() + direction(self.position_deg) / self.inverse_distance_per_mm;
        let estimate_inverse = self.vor.estimate().inverse();
        let mut frame = AnimFrame { t_s: self.t_s, head_rotation: self.head, ..AnimFrame::default() };
        let lid = self.lid_offset_deg.to_radians();
        for eye in Eye::BOTH {
            let centre = g.head_to_world(self.head, g.eye_centres_mm[eye.idx()]);
            let f = g.fick_along(estimate_inverse * (fixation_mm - centre));
            frame.fick_radians[eye.idx()] = f;
            frame.lid_vertical_radians[eye.idx()] =
                (f.y + lid).clamp(-g.max_eccentricity_radians, g.max_eccentricity_radians);
        }
        if let Some(b) = &mut self.blinks {
            let s = b.sample_at(self.t_s);
            frame.closing = s.closing;
            frame.lower_lid_medial = s.lower_lid_medial;
        }
        frame.action_units = self.action_units;
        self.frame = frame;
    }

    /// The cyclopean line of sight as world azimuth and elevation in degrees (for tests and debugging).
    pub fn line_of_sight_deg(&self) -> Vec2 {
        self.position_deg
    }
}

impl Animator for GazeDriver {
    /// Advances to `t_s` (earlier times return the current frame).
    fn frame_at(&mut self, t_s: f64) -> AnimFrame {
        let dt = (t_s - self.t_s).max(0.0) as f32;
        if dt > 0.0 {
            self.advance(dt);
        }
        self.frame
    }
}
