//! Blinks after Trutoiu et al. 2011: an asymmetric closing-factor curve and a seeded blink scheduler.
//!
//! A blink is a closing-factor curve `c(t)` (1 open, 0 closed; [`crate::model::ApertureModel::apply`] scales
//! both apertures by it): a fast closing (80 to 100 ms), a closed hold, and a slower reopening (150 to 220 ms)
//! whose velocity peaks early and tails off, 250 to 400 ms in all (`FACTS.md`, "Blinks"). The upper lid does
//! the travel; the lower lid's medial shift (Trutoiu et al.: "the lower lid moves medially") is exposed as
//! [`BlinkSample::lower_lid_medial`] in [0, 1] for renderers that model it (g has no entry for it).
//!
//! [`BlinkModel`] schedules spontaneous blinks with log-normal (right-skewed) intervals, turns a share of them
//! into double blinks, and adds blinks at large gaze shifts (25 degrees or more, FACTS) with a probability.
//! The spontaneous rate depends on what the person is doing ([`BlinkContext`]): about 17 a minute at rest,
//! 26 in conversation and 4.5 while reading (Bentivoglio et al. 1997, 150 subjects, via FACTS).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, LogNormal};

/// The timing of one blink.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BlinkShape {
    /// Closing phase in seconds (FACTS: about 80 to 100 ms).
    pub closing_s: f32,
    /// Time fully closed in seconds.
    pub closed_s: f32,
    /// Reopening phase in seconds (FACTS: about 150 to 220 ms).
    pub opening_s: f32,
}

impl Default for BlinkShape {
    /// The middle of the FACTS ranges: 90 ms closing, 50 ms closed, 185 ms opening (325 ms).
    fn default() -> Self {
        BlinkShape { closing_s: 0.09, closed_s: 0.05, opening_s: 0.185 }
    }
}

impl BlinkShape {
    /// Whole blink in seconds.
    pub fn total_s(&self) -> f32 {
        self.closing_s + self.closed_s + self.opening_s
    }

    /// The default shape's proportions stretched to `total_s` (for blinks whose length a tracker measured).
    pub fn with_total_s(total_s: f32) -> BlinkShape {
        let d = BlinkShape::default();
        let k = total_s.max(0.0) / d.total_s();
        BlinkShape { closing_s: d.closing_s * k, closed_s: d.closed_s * k, opening_s: d.opening_s * k }
    }

    /// Closing factor `elapsed_s` after the blink started: 1 before and after, 0 while closed; always in [0, 1].
    pub fn closing_factor(&self, elapsed_s: f32) -> f32 {
        // Regression: f32 rounding at the end of the closing phase gave -1.2e-7.
        self.unclamped_closing_factor(elapsed_s).clamp(0.0, 1.0)
    }

    /// The closing-factor curve before clamping away f32 rounding.
    fn unclamped_closing_factor(&self, elapsed_s: f32) -> f32 {
        if elapsed_s.is_nan() || elapsed_s <= 0.0 {
            return 1.0;
        }
        if elapsed_s < self.closing_s {
            // Closing: smoothstep, peak velocity mid-way (1.5x the mean): the fast phase.
            let tau = elapsed_s / self.closing_s;
            return 1.0 - tau * tau * (3.0 - 2.0 * tau);
        }
        let e = elapsed_s - self.closing_s;
        if e < self.closed_s {
            return 0.0;
        }
        let e = e - self.closed_s;
        if e < self.opening_s {
            // Reopening: 1 - (1 - tau)^3 (1 + 3 tau); C1 at both ends, velocity peaks at tau = 1/3 and tails off.
            let tau = e / self.opening_s;
            let r = 1.0 - tau;
            return 1.0 - r * r * r * (1.0 + 3.0 * tau);
        }
        1.0
    }
}

/// Why a blink happened.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BlinkCause {
    /// Spontaneous (the interval process).
    Spontaneous,
    /// The second blink of a double blink.
    Double,
    /// Came with a large gaze shift.
    GazeShift,
    /// Asked for by the caller ([`BlinkModel::trigger`]), e.g. a tracker's blink label.
    External,
}

/// One blink as it happened.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BlinkEvent {
    /// Start time in seconds.
    pub start_s: f64,
    /// Its timing.
    pub shape: BlinkShape,
    /// Why it happened.
    pub cause: BlinkCause,
}

/// What the person is doing, which sets the spontaneous blink rate ([`BlinkContext::rate_per_min`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum BlinkContext {
    /// Looking around at rest, not talking (Bentivoglio et al. 1997: 17 a minute).
    #[default]
    Rest,
    /// Talking with someone (Bentivoglio et al. 1997: 26 a minute).
    Conversation,
    /// Reading a text (Bentivoglio et al. 1997: 4.5 a minute).
    Reading,
    /// Work at a computer screen (Tsubota and Nakamori 1993: about 7 a minute, recalled).
    ScreenWork,
}

impl BlinkContext {
    /// Every context, in the order above.
    pub const ALL: [BlinkContext; 4] =
        [BlinkContext::Rest, BlinkContext::Conversation, BlinkContext::Reading, BlinkContext::ScreenWork];

    /// Mean spontaneous blinks per minute in this context (FACTS "Blinks").
    pub fn rate_per_min(self) -> f32 {
        match self {
            BlinkContext::Rest => 17.0,
            BlinkContext::Conversation => 26.0,
            BlinkContext::Reading => 4.5,
            BlinkContext::ScreenWork => 7.0,
        }
    }

    /// The name a command line or page uses: `rest`, `conversation`, `reading`, `screen-work`.
    pub fn name(self) -> &'static str {
        match self {
            BlinkContext::Rest => "rest",
            BlinkContext::Conversation => "conversation",
            BlinkContext::Reading => "reading",
            BlinkContext::ScreenWork => "screen-work",
        }
    }

    /// The context named `name` ([`BlinkContext::name`]), if any.
    pub fn try_from_name(name: &str) -> Option<BlinkContext> {
        BlinkContext::ALL.into_iter().find(|c| c.name() == name)
    }
}

/// Parameters of [`BlinkModel`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BlinkConfig {
    /// Spontaneous blinks per minute, double blinks counted twice; [`BlinkContext::rate_per_min`] gives the
    /// measured rate of each context (the default is at rest, 17). Gaze-shift blinks come on top.
    pub rate_per_min: f32,
    /// Shape parameter sigma of the log-normal interval between blink episodes (0.6: skewness about 2.3;
    /// FACTS: intervals are right-skewed, log-normal or gamma).
    pub interval_sigma: f32,
    /// Shortest interval between the end of a blink and the next spontaneous or gaze-shift blink in seconds.
    pub min_interval_s: f32,
    /// Share of spontaneous blinks followed by a second one (FACTS, TalkingHead: 15 %).
    pub double_blink_share: f32,
    /// Gap between the end of the first and the start of the second blink of a double blink, range in seconds.
    pub double_blink_gap_s: [f32; 2],
    /// Gaze shifts at least this large may bring a blink (FACTS: 25 degrees or more "often").
    pub gaze_shift_threshold_deg: f32,
    /// Probability of a blink at such a gaze shift (chosen for "often"; not a measured figure).
    pub gaze_shift_probability: f32,
    /// Range of the closing phase in seconds (FACTS: about 80 to 100 ms).
    pub closing_s: [f32; 2],
    /// Range of the closed hold in seconds (chosen so that the total stays in FACTS' 250 to 400 ms).
    pub closed_s: [f32; 2],
    /// Range of the reopening in seconds (FACTS: about 150 to 220 ms).
    pub opening_s: [f32; 2],
}

impl Default for BlinkConfig {
    fn default() -> Self {
        BlinkConfig {
            rate_per_min: BlinkContext::Rest.rate_per_min(),
            interval_sigma: 0.6,
            min_interval_s: 0.5,
            double_blink_share: 0.15,
            double_blink_gap_s: [0.02, 0.1],
            gaze_shift_threshold_deg: 25.0,
            gaze_shift_probability: 0.6,
            closing_s: [0.08, 0.10],
            // 80 + 20 + 150 = 250 ms and 100 + 80 + 220 = 400 ms: every blink lies in FACTS' 250 to 400 ms.
            closed_s: [0.02, 0.08],
            opening_s: [0.15, 0.22],
        }
    }
}

impl BlinkConfig {
    /// The default blinks at the rate of `context`.
    pub fn for_context(context: BlinkContext) -> BlinkConfig {
        BlinkConfig { rate_per_min: context.rate_per_min(), ..BlinkConfig::default() }
    }
}

/// The log-normal of the intervals between blink episodes for `config`: mean `60 (1 + double share) / rate`
/// seconds (a share of episodes are two blinks, so episodes are rarer than blinks), shape `interval_sigma`.
fn episode_intervals(config: &BlinkConfig) -> LogNormal<f64> {
    let share = config.double_blink_share.clamp(0.0, 1.0) as f64;
    let rate = (config.rate_per_min.max(1e-3)) as f64;
    let mean_s = 60.0 * (1.0 + share) / rate;
    let sigma = config.interval_sigma.max(1e-3) as f64;
    LogNormal::new(mean_s.ln() - 0.5 * sigma * sigma, sigma).unwrap_or_else(|_| {
        // Unreachable for the clamped inputs above; a fixed interval keeps the model total.
        LogNormal::new(mean_s.ln(), 1e-3).expect("finite parameters")
    })
}

/// The closing factors at one moment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BlinkSample {
    /// Closing factor c per eye (left, right), 1 open, 0 closed.
    pub closing: [f32; 2],
    /// Medial shift of the lower lid per eye in [0, 1] (1 at full closure).
    pub lower_lid_medial: [f32; 2],
}

impl BlinkSample {
    /// Both eyes open.
    pub const OPEN: BlinkSample = BlinkSample { closing: [1.0; 2], lower_lid_medial: [0.0; 2] };

    /// Both eyes at closing factor `c`.
    pub fn both(c: f32) -> BlinkSample {
        BlinkSample { closing: [c; 2], lower_lid_medial: [1.0 - c; 2] }
    }
}

#[derive(Clone, Copy, Debug)]
struct ActiveBlink {
    start_s: f64,
    shape: BlinkShape,
}

/// A seeded blink scheduler; ask it for closing factors at non-decreasing times.
#[derive(Clone, Debug)]
pub struct BlinkModel {
    config: BlinkConfig,
    rng: ChaCha8Rng,
    intervals: LogNormal<f64>,
    next_spontaneous_s: f64,
    queued_double_s: Option<f64>,
    active: Option<ActiveBlink>,
    last_end_s: f64,
    now_s: f64,
    events: Vec<BlinkEvent>,
    record_events: bool,
}

impl BlinkModel {
    /// A scheduler starting at time 0; the same `config` and `seed` give the same blinks.
    pub fn new(config: BlinkConfig, seed: u64) -> BlinkModel {
        let intervals = episode_intervals(&config);
        let mut model = BlinkModel {
            config,
            rng: ChaCha8Rng::seed_from_u64(seed),
            intervals,
            next_spontaneous_s: 0.0,
            queued_double_s: None,
            active: None,
            last_end_s: f64::NEG_INFINITY,
            now_s: 0.0,
            events: Vec::new(),
            record_events: false,
        };
        model.next_spontaneous_s = model.draw_interval_s();
        model
    }

    /// The configuration.
    pub fn config(&self) -> &BlinkConfig {
        &self.config
    }

    /// Switches to the rate of `context` from now on: the next spontaneous blink is drawn anew from the
    /// model's current time (a change of activity starts a new interval).
    pub fn set_context(&mut self, context: BlinkContext) {
        self.config.rate_per_min = context.rate_per_min();
        self.intervals = episode_intervals(&self.config);
        let running_end_s = self.active.map_or(f64::NEG_INFINITY, |a| a.start_s + a.shape.total_s() as f64);
        let from = self.now_s.max(running_end_s);
        self.next_spontaneous_s = from + self.draw_interval_s();
    }

    /// Keep a log of blinks for [`BlinkModel::take_events`] (off by default).
    pub fn set_record_events(&mut self, on: bool) {
        self.record_events = on;
    }

    /// The blinks started since the last call (when recording).
    pub fn take_events(&mut self) -> Vec<BlinkEvent> {
        std::mem::take(&mut self.events)
    }

    fn draw_interval_s(&mut self) -> f64 {
        self.intervals.sample(&mut self.rng).max(self.config.min_interval_s as f64)
    }

    fn draw_range(&mut self, range: [f32; 2]) -> f32 {
        if range[1] > range[0] { self.rng.random_range(range[0]..range[1]) } else { range[0] }
    }

    fn draw_shape(&mut self) -> BlinkShape {
        BlinkShape {
            closing_s: self.draw_range(self.config.closing_s),
            closed_s: self.draw_range(self.config.closed_s),
            opening_s: self.draw_range(self.config.opening_s),
        }
    }

    fn start(&mut self, start_s: f64, shape: BlinkShape, cause: BlinkCause) {
        self.active = Some(ActiveBlink { start_s, shape });
        if self.record_events {
            self.events.push(BlinkEvent { start_s, shape, cause });
        }
    }

    /// Starts a blink of `shape` at `t_s` unless one is running; returns whether it started. The next
    /// spontaneous blink is drawn anew from this one (a renewal process).
    pub fn trigger_shape(&mut self, t_s: f64, shape: BlinkShape) -> bool {
        self.advance(t_s);
        if self.active.is_some() {
            return false;
        }
        self.start(t_s, shape, BlinkCause::External);
        self.next_spontaneous_s = t_s + shape.total_s() as f64 + self.draw_interval_s();
        true
    }

    /// Starts a blink with a drawn shape at `t_s` unless one is running; returns whether it started.
    pub fn trigger(&mut self, t_s: f64) -> bool {
        let shape = self.draw_shape();
        self.trigger_shape(t_s, shape)
    }

    /// Tells the model a gaze shift of `amplitude_deg` starts at `t_s`: at or above the threshold it blinks
    /// with the configured probability (not within `min_interval_s` of the last blink).
    pub fn notify_gaze_shift(&mut self, t_s: f64, amplitude_deg: f32) {
        self.advance(t_s);
        if amplitude_deg < self.config.gaze_shift_threshold_deg
            || self.active.is_some()
            || t_s - self.last_end_s < self.config.min_interval_s as f64
        {
            return;
        }
        if self.rng.random::<f32>() < self.config.gaze_shift_probability {
            let shape = self.draw_shape();
            self.start(t_s, shape, BlinkCause::GazeShift);
            self.queued_double_s = None;
            self.next_spontaneous_s = t_s + shape.total_s() as f64 + self.draw_interval_s();
        }
    }

    fn advance(&mut self, t_s: f64) {
        let t_s = t_s.max(self.now_s);
        self.now_s = t_s;
        loop {
            if let Some(a) = self.active {
                let end = a.start_s + a.shape.total_s() as f64;
                if t_s < end {
                    return;
                }
                self.active = None;
                self.last_end_s = end;
            }
            let (next, double) = match self.queued_double_s {
                Some(d) if d <= self.next_spontaneous_s => (d, true),
                _ => (self.next_spontaneous_s, false),
            };
            if t_s < next {
                return;
            }
            let shape = self.draw_shape();
            if double {
                self.queued_double_s = None;
                self.start(next, shape, BlinkCause::Double);
            } else {
                self.start(next, shape, BlinkCause::Spontaneous);
                let end = next + shape.total_s() as f64;
                let mut after = next + self.draw_interval_s();
                if self.rng.random::<f32>() < self.config.double_blink_share {
                    let gap = self.draw_range(self.config.double_blink_gap_s) as f64;
                    let second = end + gap;
                    self.queued_double_s = Some(second);
                    // The second blink's own length is drawn when it starts; 0.4 s is FACTS' upper bound.
                    after = after.max(second + 0.4 + self.config.min_interval_s as f64);
                }
                self.next_spontaneous_s = after.max(end + self.config.min_interval_s as f64);
            }
        }
    }

    /// Advances to `t_s` (earlier times are treated as the latest one) and returns the closing factors.
    pub fn sample_at(&mut self, t_s: f64) -> BlinkSample {
        self.advance(t_s);
        match self.active {
            Some(a) => BlinkSample::both(a.shape.closing_factor((self.now_s - a.start_s) as f32)),
            None => BlinkSample::OPEN,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blink_curve_is_fast_closing_and_slow_opening() {
        let s = BlinkShape::default();
        assert_eq!(s.closing_factor(-0.01), 1.0);
        assert_eq!(s.closing_factor(0.1), 0.0);
        assert_eq!(s.closing_factor(s.total_s() + 0.01), 1.0);
        // Half-way closed after half the closing phase (symmetric); the reopening's velocity peaks early, so
        // it is more than half open at the middle of the opening phase and the last few percent take longest.
        assert!((s.closing_factor(s.closing_s / 2.0) - 0.5).abs() < 1e-6);
        let open_start = s.closing_s + s.closed_s;
        assert!(s.closing_factor(open_start + 0.5 * s.opening_s) > 0.6);
        assert!(s.closing_factor(open_start + 0.8 * s.opening_s) < 0.99);
        let mut last = 1.0;
        for i in 0..=400 {
            let c = s.closing_factor(i as f32 * 0.001);
            assert!((0.0..=1.0).contains(&c));
            if (i as f32 * 0.001) < s.closing_s {
                assert!(c <= last + 1e-6);
            }
            last = c;
        }
    }

    #[test]
    fn same_seed_same_blinks() {
        let run = |seed| {
            let mut m = BlinkModel::new(BlinkConfig::default(), seed);
            (0..20_000).map(|i| m.sample_at(i as f64 * 0.01).closing[0]).collect::<Vec<_>>()
        };
        assert_eq!(run(3), run(3));
        assert_ne!(run(3), run(4));
    }
}
