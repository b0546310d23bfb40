//! The tracking side of a capture pipeline: turning tracked lid-margin points into spline control points.
//!
//! A real tracker (Appendix A of the paper) and the virtual actor both produce sampled lid margins in
//! modeling-camera coordinates; this least-squares fit of the clamped cubic B-spline of `gazeskin_shared::spline`
//! is what turns them into the control points of the eyelid shape model.

use gazeskin_shared::spline;
use glam::Vec2;
use nalgebra::DMatrix;

/// Least-squares fit of a clamped uniform cubic B-spline to points sampled at fixed curve parameters.
///
/// The parameters are fixed across frames (for a lid: evenly spaced from the medial to the lateral canthus),
/// so the fit is one precomputed linear map from the samples to the control points.
#[derive(Clone, Debug)]
pub struct SplineFitter {
    n_control_points: usize,
    n_samples: usize,
    /// Pseudo-inverse of the basis matrix, `n_control_points x n_samples`, row-major.
    pinv: Vec<f64>,
}

impl SplineFitter {
    /// A fitter for `n_control_points` (at least 4) from samples at the parameters `ts` (at least as many as
    /// control points, spread over [0, 1]); `None` when the basis matrix has deficient rank.
    pub fn new(n_control_points: usize, ts: &[f32]) -> Option<SplineFitter> {
        if n_control_points < spline::DEGREE + 1 || ts.len() < n_control_points {
            return None;
        }
        let mut b = DMatrix::<f64>::zeros(ts.len(), n_control_points);
        for (row, &t) in ts.iter().enumerate() {
            let (first, w) = spline::basis(n_control_points, t);
            for k in 0..4 {
                b[(row, first + k)] = w[k] as f64;
            }
        }
        // Normal equations: B^T B is banded and well conditioned for samples that cover every span.
        let btb = b.transpose() * &b;
        let chol = btb.cholesky()?;
        let pinv = chol.solve(&b.transpose());
        let mut flat = Vec::with_capacity(n_control_points * ts.len());
        for r in 0..n_control_points {
            for c in 0..ts.len() {
                flat.push(pinv[(r, c)]);
            }
        }
        Some(SplineFitter { n_control_points, n_samples: ts.len(), pinv: flat })
    }

    /// A fitter for `n_samples` evenly spaced parameters from 0 to 1.
    pub fn evenly_spaced(n_control_points: usize, n_samples: usize) -> Option<SplineFitter> {
        let ts: Vec<f32> = (0..n_samples).map(|i| i as f32 / (n_samples.max(2) - 1) as f32).collect();
        SplineFitter::new(n_control_points, &ts)
    }

    /// Number of control points it produces.
    pub fn n_control_points(&self) -> usize {
        self.n_control_points
    }

    /// Number of samples it expects.
    pub fn n_samples(&self) -> usize {
        self.n_samples
    }

    /// Control points fitted to `samples` (exactly `n_samples` of them), appended to `out` as (x, y) pairs.
    pub fn fit_into(&self, samples: &[Vec2], out: &mut Vec<f32>) {
        debug_assert_eq!(samples.len(), self.n_samples);
        for r in 0..self.n_control_points {
            let row = &self.pinv[r * self.n_samples..(r + 1) * self.n_samples];
            let (mut x, mut y) = (0.0f64, 0.0f64);
            for (w, p) in row.iter().zip(samples) {
                x += w * p.x as f64;
                y += w * p.y as f64;
            }
            out.extend([x as f32, y as f32]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_reproduces_a_spline_sampled_without_noise() {
        let n = 19;
        let control: Vec<Vec2> = (0..n).map(|i| Vec2::new(i as f32 * 1.5, (i as f32 * 0.7).sin() * 4.0)).collect();
        let fitter = SplineFitter::evenly_spaced(n, 61).unwrap();
        let samples: Vec<Vec2> = (0..61).map(|i| spline::evaluate(&control, i as f32 / 60.0)).collect();
        let mut out = Vec::new();
        fitter.fit_into(&samples, &mut out);
        for (i, c) in control.iter().enumerate() {
            // f32 samples of a curve spanning 27 mm: a few ulps, amplified by the pseudo-inverse.
            assert!((out[2 * i] - c.x).abs() < 1e-3 && (out[2 * i + 1] - c.y).abs() < 1e-3, "{i}");
        }
    }

    #[test]
    fn too_few_samples_are_refused() {
        assert!(SplineFitter::evenly_spaced(19, 10).is_none());
        assert!(SplineFitter::evenly_spaced(3, 10).is_none());
    }
}
