//! Fixation targets from a saliency map, chosen as people choose them: saliency weighed by inhibition of
//! return at the last few places looked at, and by a preference for short saccades; in the form the saccade
//! model takes (a point in normalized image coordinates and how long to dwell there).
//!
//! # The choice
//!
//! Each cell gets the priority `S / max S * (1 - I) * exp(-A / amplitude_scale_deg) * C`, `C` a Gaussian
//! about the image's centre ([`PlannerConfig::centre_bias_sigma_deg`], the central bias of scene viewing):
//!
//! - `I` is inhibition of return: the largest over the last [`PlannerConfig::ior_memory`] fixations of
//!   `exp(-age / ior_time_constant_s) * exp(-d^2 / (2 ior_sigma_deg^2))`, `d` the cell's distance from the
//!   fixation in degrees. Several locations are inhibited at once, the most recent most (Snyder and Kingstone
//!   2000: up to about five, recalled), the inhibition falls off with distance as a gradient (Birmingham et
//!   al. 2007) and lasts a few seconds (Klein 2000, Trends Cogn Sci 4(4); Samuel and Kat 2003: at least 3 s,
//!   recalled).
//! - `A` is the saccade the cell would need, in degrees from the current fixation (the image's width spans
//!   [`PlannerConfig::frame_width_deg`]). Over a uniform map the number of cells at amplitude A grows with A,
//!   so the amplitudes come out gamma-like with shape 2, the short-saccade bias of scene viewing (Tatler and
//!   Vincent 2008, recalled): drawn with priority^k, median 1.68 scale / k before inhibition and saliency
//!   shape it (inhibition of the place just left lengthens them).
//! - [`PlannerConfig::greediness`] `None` takes the best cell (Itti et al. 1998's winner-take-all, refined
//!   between cells by a parabola); `Some(k)` draws a cell with probability proportional to priority^k (seeded):
//!   people do not always go to the most salient place, and a deterministic winner on a still image cycles
//!   through a handful of places.
//!
//! Dwell times are log-normal (fixation durations in scene viewing are right-skewed, FACTS: about 3 saccades
//! a second), drawn from the same seeded stream.

use glam::Vec2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, LogNormal};

use super::engine::SaliencyMap;

/// Fixation planner settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlannerConfig {
    /// The horizontal angle the image subtends at the viewer, in degrees (the app's screen: 480 mm at 600 mm,
    /// 43.6 degrees; the Lund recordings: 31.7).
    pub frame_width_deg: f32,
    /// Spatial sigma of the inhibition around a fixated place, in degrees (chosen: 2 degrees, a fovea's
    /// width, inhibits the place and its immediate surround but not the next object).
    pub ior_sigma_deg: f32,
    /// Inhibition decays as exp(-age / tau) with this tau in seconds: 3 s keeps about a third after 3 s, the
    /// "several seconds" IOR lasts (Klein 2000; Samuel and Kat 2003, recalled).
    pub ior_time_constant_s: f64,
    /// How many of the latest fixations are inhibited (Snyder and Kingstone 2000: about five, recalled).
    pub ior_memory: usize,
    /// Scale of the saccade-amplitude prior exp(-A / scale), degrees; 0 turns the prior off. Chosen so that
    /// the medians on the Lund 2013 stills land near the viewers' (BENCHMARKS.md).
    pub amplitude_scale_deg: f32,
    /// Standard deviation in degrees of a Gaussian about the image's centre the priority is multiplied by
    /// (the central bias of scene viewing, Tatler 2007, J Vision 7(14)); 0 turns it off. 12 degrees (chosen
    /// on the Lund stills: it brings the scan path nearer the viewers' without shrinking its spread below
    /// theirs).
    pub centre_bias_sigma_deg: f32,
    /// `None`: winner-take-all; `Some(k)`: draw cells with probability proportional to priority^k.
    pub greediness: Option<f32>,
    /// Median dwell in seconds (log-normal); the fixations last about 50 ms longer (the saccade allowance and
    /// the eyes' latency).
    pub dwell_median_s: f64,
    /// Log-normal shape of the dwell times.
    pub dwell_sigma: f64,
    /// Shortest and longest dwell, in seconds.
    pub dwell_range_s: [f64; 2],
    /// Seed of the draws (cells and dwell times).
    pub seed: u64,
}

impl Default for PlannerConfig {
    fn default() -> PlannerConfig {
        PlannerConfig {
            frame_width_deg: 43.6,
            ior_sigma_deg: 2.0,
            ior_time_constant_s: 3.0,
            ior_memory: 5,
            amplitude_scale_deg: 3.0,
            centre_bias_sigma_deg: 12.0,
            greediness: Some(3.0),
            // 3.2 fixations a second on the Lund stills, as the viewers' (FACTS: about 3 saccades a second).
            dwell_median_s: 0.2,
            dwell_sigma: 0.35,
            dwell_range_s: [0.1, 1.0],
            seed: 1,
        }
    }
}

impl PlannerConfig {
    /// Itti et al. 1998's planner: the best cell every time, inhibition of return on the last place only
    /// (sigma a tenth of the width), no amplitude prior, a fixed dwell.
    pub fn winner_take_all() -> PlannerConfig {
        PlannerConfig {
            ior_sigma_deg: 0.1 * 43.6,
            ior_time_constant_s: 1.0,
            ior_memory: 1,
            amplitude_scale_deg: 0.0,
            centre_bias_sigma_deg: 0.0,
            greediness: None,
            dwell_sigma: 0.0,
            ..PlannerConfig::default()
        }
    }
}

/// A fixation target.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fixation {
    /// Where to look, in normalized image coordinates ([0, 1]^2, x right, y down).
    pub position_norm: Vec2,
    /// When the target was chosen (the time given to [`FixationPlanner::next_fixation`]), in seconds.
    pub onset_s: f64,
    /// How long to stay before asking for the next target, in seconds.
    pub dwell_s: f64,
    /// The winner's saliency over the map's maximum, in [0, 1] (0 when the map is empty).
    pub relative_saliency: f32,
}

/// One inhibited place.
#[derive(Clone, Copy, Debug)]
struct Tag {
    position_norm: Vec2,
    onset_s: f64,
}

/// Chooses fixations on saliency maps (see the module documentation). Allocates only when the map size
/// changes; the same config and calls give the same fixations.
#[derive(Clone, Debug)]
pub struct FixationPlanner {
    config: PlannerConfig,
    rng: ChaCha8Rng,
    tags: Vec<Tag>,
    /// The priority of each cell of the last map.
    priority: Vec<f32>,
    width: usize,
    height: usize,
    last_s: f64,
}

impl FixationPlanner {
    /// A planner with no inhibition yet, its gaze at the image's centre.
    pub fn new(config: PlannerConfig) -> FixationPlanner {
        FixationPlanner {
            config,
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            tags: Vec::with_capacity(config.ior_memory),
            priority: Vec::new(),
            width: 0,
            height: 0,
            last_s: f64::NEG_INFINITY,
        }
    }

    /// The settings.
    pub fn config(&self) -> &PlannerConfig {
        &self.config
    }

    /// Forgets every inhibited place.
    pub fn reset(&mut self) {
        self.tags.clear();
        self.last_s = f64::NEG_INFINITY;
    }

    /// Moves the latest fixation's inhibition to `position_norm`, tagged at `now_s`: the eyes pursued the
    /// object there, and inhibition of return moves with an object (Tipper, Driver and Weaver 1991, recalled).
    pub fn move_latest(&mut self, position_norm: Vec2, now_s: f64) {
        if let Some(t) = self.tags.last_mut() {
            *t = Tag { position_norm, onset_s: now_s.max(t.onset_s) };
        }
    }

    /// Degrees per unit of normalized image coordinates, per axis, for `map`'s frame (square pixels).
    pub fn deg_per_norm(&self, map: &SaliencyMap) -> Vec2 {
        let aspect = map.frame_height() as f32 / map.frame_width().max(1) as f32;
        Vec2::new(self.config.frame_width_deg, self.config.frame_width_deg * aspect)
    }

    /// The inhibition at `p_norm` at time `now_s`, in [0, 1].
    pub fn inhibition_at(&self, p_norm: Vec2, now_s: f64, deg_per_norm: Vec2) -> f32 {
        inhibition(&self.tags, &self.config, p_norm, now_s, deg_per_norm)
    }

    /// The next fixation target at time `now_s` (seconds, non-decreasing across calls; an earlier time
    /// counts as no time passed). An empty or fully inhibited map gives the frame's centre.
    pub fn next_fixation(&mut self, map: &SaliencyMap, now_s: f64) -> Fixation {
        let now_s = now_s.max(self.last_s);
        self.last_s = now_s;
        let (w, h) = (map.width(), map.height());
        if (w, h) != (self.width, self.height) {
            self.priority.clear();
            self.priority.resize(w * h, 0.0);
            (self.width, self.height) = (w, h);
        }
        let s = map.values();
        let peak = s.iter().copied().fold(0.0f32, f32::max);
        if peak.is_nan() || peak <= 0.0 {
            return self.fixate(Vec2::splat(0.5), now_s, 0.0);
        }
        let deg_per_norm = self.deg_per_norm(map);
        let from = self.tags.last().map_or(Vec2::splat(0.5), |t| t.position_norm);
        let scale = self.config.amplitude_scale_deg;
        let centre_sigma = self.config.centre_bias_sigma_deg;
        for (i, p) in self.priority.iter_mut().enumerate() {
            let at = map.cell_center_norm((i % w) as f32, (i / w) as f32);
            let prior = if scale > 0.0 { (-((at - from) * deg_per_norm).length() / scale).exp() } else { 1.0 };
            let centre = if centre_sigma > 0.0 {
                (-((at - 0.5) * deg_per_norm).length_squared() / (2.0 * centre_sigma * centre_sigma)).exp()
            } else {
                1.0
            };
            *p = (s[i] / peak).max(0.0) * prior * centre;
        }
        for (i, p) in self.priority.iter_mut().enumerate() {
            if *p > 0.0 {
                let at = map.cell_center_norm((i % w) as f32, (i / w) as f32);
                *p *= 1.0 - inhibition(&self.tags, &self.config, at, now_s, deg_per_norm);
            }
        }
        let chosen = match self.config.greediness {
            None => self.best_cell(),
            Some(k) => self.draw_cell(k),
        };
        let Some(best) = chosen else {
            return self.fixate(Vec2::splat(0.5), now_s, 0.0);
        };
        let (bx, by) = (best % w, best / w);
        let offset = match self.config.greediness {
            None => self.refine(best),
            // Anywhere in the drawn cell: fixations do not snap to the map's grid.
            Some(_) => Vec2::new(self.rng.random_range(-0.5..0.5), self.rng.random_range(-0.5..0.5)),
        };
        let position_norm =
            map.cell_center_norm(bx as f32 + offset.x, by as f32 + offset.y).clamp(Vec2::ZERO, Vec2::ONE);
        self.fixate(position_norm, now_s, (s[best] / peak).clamp(0.0, 1.0))
    }

    /// The cell of highest priority, if any is above 0.
    fn best_cell(&self) -> Option<usize> {
        let mut best = None;
        for (i, &p) in self.priority.iter().enumerate() {
            if p > 0.0 && best.is_none_or(|b: usize| p > self.priority[b]) {
                best = Some(i);
            }
        }
        best
    }

    /// A cell drawn with probability proportional to priority^k, if any is above 0.
    fn draw_cell(&mut self, k: f32) -> Option<usize> {
        let top = self.priority.iter().copied().fold(0.0f32, f32::max);
        if top.is_nan() || top <= 0.0 {
            return None;
        }
        // Relative to the top so that priority^k neither underflows nor overflows.
        let weight = |p: f32| (p / top).max(0.0).powf(k.max(0.0)) as f64;
        let total: f64 = self.priority.iter().map(|&p| weight(p)).sum();
        let mut r = self.rng.random_range(0.0..total);
        for (i, &p) in self.priority.iter().enumerate() {
            r -= weight(p);
            if r < 0.0 {
                return Some(i);
            }
        }
        self.best_cell()
    }

    /// Sub-cell offset of the peak at cell `best`: a parabola through it and its neighbours along each axis.
    fn refine(&self, best: usize) -> Vec2 {
        let (w, h, p) = (self.width, self.height, &self.priority);
        let (bx, by) = (best % w, best / w);
        let parabola = |left: Option<usize>, right: Option<usize>| -> f32 {
            let (Some(l), Some(r)) = (left, right) else { return 0.0 };
            parabola_peak(p[l], p[best], p[r])
        };
        Vec2::new(
            parabola((bx > 0).then(|| best - 1), (bx + 1 < w).then(|| best + 1)),
            parabola((by > 0).then(|| best - w), (by + 1 < h).then(|| best + w)),
        )
    }

    /// Tags `position_norm` at `now_s` (dropping the oldest tag beyond the memory) and draws the dwell.
    fn fixate(&mut self, position_norm: Vec2, now_s: f64, relative_saliency: f32) -> Fixation {
        if self.config.ior_memory > 0 {
            if self.tags.len() >= self.config.ior_memory {
                self.tags.remove(0);
            }
            self.tags.push(Tag { position_norm, onset_s: now_s });
        }
        let c = &self.config;
        let dwell = if c.dwell_sigma > 0.0 {
            LogNormal::new(c.dwell_median_s.max(1e-3).ln(), c.dwell_sigma)
                .map(|d| d.sample(&mut self.rng))
                .unwrap_or(c.dwell_median_s)
        } else {
            c.dwell_median_s
        };
        Fixation {
            position_norm,
            onset_s: now_s,
            dwell_s: dwell.clamp(c.dwell_range_s[0], c.dwell_range_s[1].max(c.dwell_range_s[0])),
            relative_saliency,
        }
    }

    /// Where a salient target near `at_norm` has moved to on `map`: the most salient cell within
    /// `radius_deg` of it, refined between cells, when that cell is at least `min_relative` of the map's
    /// maximum; `None` otherwise (nothing salient there to follow). For smooth pursuit of a moving target
    /// between fixations.
    pub fn follow(&self, map: &SaliencyMap, at_norm: Vec2, radius_deg: f32, min_relative: f32) -> Option<Vec2> {
        let (w, h) = (map.width(), map.height());
        let s = map.values();
        let peak = s.iter().copied().fold(0.0f32, f32::max);
        if peak.is_nan() || peak <= 0.0 {
            return None;
        }
        let deg_per_norm = self.deg_per_norm(map);
        let mut best: Option<usize> = None;
        for (i, &v) in s.iter().enumerate() {
            let at = map.cell_center_norm((i % w) as f32, (i / w) as f32);
            if ((at - at_norm) * deg_per_norm).length() <= radius_deg && best.is_none_or(|b| v > s[b]) {
                best = Some(i);
            }
        }
        let best = best.filter(|&b| s[b] >= min_relative * peak)?;
        let (bx, by) = (best % w, best / w);
        let value = |x: usize, y: usize| s[y * w + x];
        let c = s[best];
        let dx = if bx > 0 && bx + 1 < w { parabola_peak(value(bx - 1, by), c, value(bx + 1, by)) } else { 0.0 };
        let dy = if by > 0 && by + 1 < h { parabola_peak(value(bx, by - 1), c, value(bx, by + 1)) } else { 0.0 };
        Some(map.cell_center_norm(bx as f32 + dx, by as f32 + dy).clamp(Vec2::ZERO, Vec2::ONE))
    }
}

/// The inhibition of `tags` at `p_norm` at `now_s` (see [`FixationPlanner::inhibition_at`]).
fn inhibition(tags: &[Tag], config: &PlannerConfig, p_norm: Vec2, now_s: f64, deg_per_norm: Vec2) -> f32 {
    let two_sigma2 = 2.0 * config.ior_sigma_deg.max(1e-3).powi(2);
    tags.iter()
        .map(|t| {
            let age = (now_s - t.onset_s).max(0.0);
            let d = (p_norm - t.position_norm) * deg_per_norm;
            (-age / config.ior_time_constant_s.max(1e-6)).exp() as f32 * (-d.length_squared() / two_sigma2).exp()
        })
        .fold(0.0, f32::max)
}

/// Offset in cells (within half a cell) of the peak of the parabola through `left`, `centre`, `right`; 0 where
/// it does not curve down.
fn parabola_peak(left: f32, centre: f32, right: f32) -> f32 {
    let curvature = left - 2.0 * centre + right;
    if curvature < 0.0 { (0.5 * (left - right) / curvature).clamp(-0.5, 0.5) } else { 0.0 }
}
