//! Clamped uniform cubic B-splines: the eyelid margins of the eyelid shape model (paper section 4.2).
//!
//! A lid margin with `n` control points (`n >= 4`) is the curve `c(t) = sum_i N_i(t) p_i` for t in [0, 1],
//! with the clamped uniform knot vector `[0, 0, 0, 0, 1/(n-3), ..., (n-4)/(n-3), 1, 1, 1, 1]`, so the curve
//! starts at the first control point (the medial canthus) and ends at the last (the lateral canthus).

use glam::Vec2;

/// The B-spline degree of every lid margin.
pub const DEGREE: usize = 3;

/// The four non-zero basis weights at `t` and the index of the first control point they multiply.
/// `t` is clamped to [0, 1]; `n_control_points` must be at least 4.
pub fn basis(n_control_points: usize, t: f32) -> (usize, [f32; 4]) {
    let n = n_control_points.max(DEGREE + 1);
    let spans = n - DEGREE;
    let x = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 } * spans as f32;
    let span = (x.floor() as usize).min(spans - 1);
    // Knot k (0-based) of the clamped uniform vector, in units of one span.
    let knot = |k: isize| -> f32 { (k - DEGREE as isize).clamp(0, spans as isize) as f32 };
    let i = span as isize + DEGREE as isize; // knot index with knot(i) <= x < knot(i + 1)
    // Cox-de Boor, the triangular scheme of Piegl and Tiller's "The NURBS Book", algorithm A2.2.
    let mut n_out = [0.0f32; 4];
    let mut left = [0.0f32; 4];
    let mut right = [0.0f32; 4];
    n_out[0] = 1.0;
    for j in 1..=DEGREE {
        left[j] = x - knot(i + 1 - j as isize);
        right[j] = knot(i + j as isize) - x;
        let mut saved = 0.0;
        for r in 0..j {
            let denom = right[r + 1] + left[j - r];
            let temp = if denom != 0.0 { n_out[r] / denom } else { 0.0 };
            n_out[r] = saved + right[r + 1] * temp;
            saved = left[j - r] * temp;
        }
        n_out[j] = saved;
    }
    (span, n_out)
}

/// The point at `t` of the curve with `control` points (at least 4).
pub fn evaluate(control: &[Vec2], t: f32) -> Vec2 {
    if control.len() < DEGREE + 1 {
        return control.first().copied().unwrap_or(Vec2::ZERO);
    }
    let (first, w) = basis(control.len(), t);
    (0..4).map(|k| control[first + k] * w[k]).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn basis_is_a_partition_of_unity_and_non_negative() {
        for n in [4, 5, 17, 19, 22] {
            for i in 0..=200 {
                let t = i as f32 / 200.0;
                let (first, w) = basis(n, t);
                assert!(first + 3 < n);
                assert!((w.iter().sum::<f32>() - 1.0).abs() < 1e-5, "n {n} t {t}");
                assert!(w.iter().all(|v| *v >= -1e-6));
            }
        }
    }

    #[test]
    fn curve_is_clamped_to_end_points_and_reproduces_lines() {
        let pts: Vec<Vec2> = (0..19).map(|i| Vec2::new(i as f32, 2.0 * i as f32 + 1.0)).collect();
        assert!(evaluate(&pts, 0.0).abs_diff_eq(pts[0], 1e-5));
        assert!(evaluate(&pts, 1.0).abs_diff_eq(pts[18], 1e-5));
        // Collinear, evenly spaced control points of a clamped spline give a curve on the same line.
        for i in 0..=50 {
            let p = evaluate(&pts, i as f32 / 50.0);
            assert!((p.y - (2.0 * p.x + 1.0)).abs() < 1e-4);
        }
    }
}
