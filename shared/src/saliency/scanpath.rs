//! Scoring a scan path against a person's: fixation rate, durations, saccade amplitudes, spread and the
//! distance between two gaze paths over time, all in degrees of visual angle at a viewing geometry.

use glam::Vec2;

use super::fixations::{DetectedFixation, GazeSample};

/// Where the viewer sat: the screen's size and distance, to turn normalized image coordinates into degrees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViewingGeometry {
    /// Width and height of the image on the screen, in mm.
    pub size_mm: Vec2,
    /// Distance from the eyes to the screen centre, in mm.
    pub distance_mm: f32,
}

impl ViewingGeometry {
    /// The Lund 2013 recordings: a 1024 x 768 image filling a 0.38 x 0.30 m screen at 0.67 m (MANIFEST).
    pub const LUND_2013: ViewingGeometry = ViewingGeometry { size_mm: Vec2::new(380.0, 300.0), distance_mm: 670.0 };

    /// Visual angles (horizontal, vertical; + right, + down) in degrees of a point in normalized image
    /// coordinates: atan of the offset from the screen centre over the distance, as the Lund files give.
    pub fn norm_to_deg(&self, p_norm: Vec2) -> Vec2 {
        let offset = (p_norm - 0.5) * self.size_mm / self.distance_mm;
        Vec2::new(offset.x.atan().to_degrees(), offset.y.atan().to_degrees())
    }

    /// The horizontal angle the whole image subtends, in degrees.
    pub fn width_deg(&self) -> f32 {
        2.0 * (0.5 * self.size_mm.x / self.distance_mm).atan().to_degrees()
    }
}

/// Summary statistics of one scan path (fixations in time order).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScanPathStats {
    /// Number of fixations.
    pub n_fixations: usize,
    /// Fixations per second over the recording's length.
    pub fixations_per_s: f64,
    /// Distinct places: fixations further than [`PLACE_RADIUS_DEG`] from every earlier one.
    pub n_places: usize,
    /// Median and interquartile range of the fixation durations, in ms.
    pub duration_median_ms: f64,
    /// Quartiles of the durations, in ms.
    pub duration_quartiles_ms: [f64; 2],
    /// Median saccade amplitude (between successive fixation centres), in degrees.
    pub amplitude_median_deg: f64,
    /// Quartiles of the amplitudes, in degrees.
    pub amplitude_quartiles_deg: [f64; 2],
    /// Standard deviation of the fixation positions, horizontal and vertical, in degrees.
    pub spread_deg: Vec2,
}

/// Two fixations closer than this are at the same place: 2 degrees, about the fovea's diameter.
pub const PLACE_RADIUS_DEG: f32 = 2.0;

/// The `q`-quantile (0 to 1) of `values` by linear interpolation between order statistics (0 when empty).
fn quantile(values: &[f64], q: f64) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let x = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let (lo, hi) = (x.floor() as usize, x.ceil() as usize);
    v[lo] + (v[hi] - v[lo]) * (x - lo as f64)
}

impl ScanPathStats {
    /// The statistics of `fixations` from a recording `duration_s` long, seen at `geometry`.
    pub fn new(fixations: &[DetectedFixation], duration_s: f64, geometry: &ViewingGeometry) -> ScanPathStats {
        let deg: Vec<Vec2> = fixations.iter().map(|f| geometry.norm_to_deg(f.position_norm)).collect();
        let mut places: Vec<Vec2> = Vec::new();
        for &p in &deg {
            if places.iter().all(|q| q.distance(p) > PLACE_RADIUS_DEG) {
                places.push(p);
            }
        }
        let durations: Vec<f64> = fixations.iter().map(|f| 1000.0 * f.duration_s).collect();
        let amplitudes: Vec<f64> = deg.windows(2).map(|w| w[0].distance(w[1]) as f64).collect();
        let n = deg.len().max(1) as f32;
        let mean = deg.iter().copied().sum::<Vec2>() / n;
        let var = deg.iter().map(|p| (*p - mean) * (*p - mean)).sum::<Vec2>() / n;
        ScanPathStats {
            n_fixations: fixations.len(),
            fixations_per_s: fixations.len() as f64 / duration_s.max(1e-9),
            n_places: places.len(),
            duration_median_ms: quantile(&durations, 0.5),
            duration_quartiles_ms: [quantile(&durations, 0.25), quantile(&durations, 0.75)],
            amplitude_median_deg: quantile(&amplitudes, 0.5),
            amplitude_quartiles_deg: [quantile(&amplitudes, 0.25), quantile(&amplitudes, 0.75)],
            spread_deg: Vec2::new(var.x.sqrt(), var.y.sqrt()),
        }
    }
}

/// Mean distance in degrees between two gaze paths over time: at every `step_s` from `0` to `duration_s`,
/// the distance between the last valid sample of each at or before that time (`position_deg`), over the
/// moments where both have one. `None` when they never do.
pub fn mean_distance_deg(a: &[GazeSample], b: &[GazeSample], duration_s: f64, step_s: f64) -> Option<f64> {
    let at = |s: &[GazeSample], t: f64| -> Option<Vec2> {
        let i = s.partition_point(|x| x.t_s <= t);
        s[..i].iter().rev().find(|x| x.valid).map(|x| x.position_deg)
    };
    let (mut sum, mut n) = (0.0f64, 0usize);
    let steps = (duration_s / step_s.max(1e-6)).floor() as usize;
    for k in 0..=steps {
        let t = k as f64 * step_s;
        if let (Some(p), Some(q)) = (at(a, t), at(b, t)) {
            sum += p.distance(q) as f64;
            n += 1;
        }
    }
    (n > 0).then(|| sum / n as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fixation(onset_s: f64, duration_s: f64, x: f32, y: f32) -> DetectedFixation {
        DetectedFixation { onset_s, duration_s, position_norm: Vec2::new(x, y), n_samples: 1 }
    }

    #[test]
    fn stats_of_a_known_path() {
        let g = ViewingGeometry::LUND_2013;
        // About 0.032 deg per px at the centre (MANIFEST): 0.1 of the width is about 3.25 degrees.
        let step = g.norm_to_deg(Vec2::new(0.6, 0.5)).x;
        assert!((step - 3.25).abs() < 0.05, "{step}");
        let f = [
            fixation(0.0, 0.2, 0.5, 0.5),
            fixation(0.3, 0.3, 0.6, 0.5),
            fixation(0.7, 0.4, 0.5, 0.5), // back to the first place
        ];
        let s = ScanPathStats::new(&f, 1.5, &g);
        assert_eq!((s.n_fixations, s.n_places), (3, 2));
        assert!((s.fixations_per_s - 2.0).abs() < 1e-9);
        assert!((s.duration_median_ms - 300.0).abs() < 1e-6);
        assert!((s.amplitude_median_deg - step as f64).abs() < 1e-4);
        assert_eq!(s.spread_deg.y, 0.0);
        assert!(s.spread_deg.x > 1.0);
    }

    #[test]
    fn distance_between_paths_over_time() {
        let path = |x: f32| -> Vec<GazeSample> {
            (0..100)
                .map(|i| GazeSample {
                    t_s: i as f64 * 0.01,
                    position_deg: Vec2::new(x, 0.0),
                    position_norm: Vec2::ZERO,
                    valid: i != 50,
                })
                .collect()
        };
        let d = mean_distance_deg(&path(0.0), &path(3.0), 0.99, 0.01).unwrap();
        assert!((d - 3.0).abs() < 1e-6, "{d}");
        assert_eq!(mean_distance_deg(&path(0.0), &[], 1.0, 0.01), None);
    }
}
