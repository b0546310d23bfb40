//! The CPU reference evaluator: the ground truth the GPU path is checked against.
//!
//! Two paths from g to skin positions u (modeling-camera coordinates, interleaved per vertex):
//! - reduced (what the client runs): `e = W g`, `u = u0 + U e`;
//! - full (unreduced): `l = l0 + L g`, `u = u_c + M [l; a]` with `a` the action units of g.
//!
//! Both have `*_into` forms that write into caller-provided buffers and allocate nothing; the evaluators copy
//! the matrices at construction into the layout their inner loops stream through (columns of U and M as
//! contiguous runs, so each step is an `axpy` the compiler vectorizes). Arithmetic is f32 with the same
//! operation order as the WGSL vertex shader will use for `u0 + U e` (sum over components in order).

use std::fmt;

use crate::gaze::{ActionUnit, Eye, GAZE_LEN, Gaze};
use crate::model::{APERTURE_INPUTS, ApertureModel, FullModel, ReducedModel, SubjectModel};

/// A buffer passed to an evaluator has the wrong length.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BufferLenError {
    /// Which buffer.
    pub what: &'static str,
    /// Its length.
    pub got: usize,
    /// The length it must have.
    pub expected: usize,
}

impl fmt::Display for BufferLenError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} buffer has {} values, the model needs {}", self.what, self.got, self.expected)
    }
}

impl std::error::Error for BufferLenError {}

fn check(what: &'static str, got: usize, expected: usize) -> Result<(), BufferLenError> {
    if got == expected { Ok(()) } else { Err(BufferLenError { what, got, expected }) }
}

/// `out = base + sum_j cols[j] * x[j]`, columns contiguous; the inner loop of both paths.
#[inline]
fn affine_combination(base: &[f32], cols: &[f32], x: &[f32], out: &mut [f32]) {
    let n = base.len();
    out.copy_from_slice(base);
    for (col, &xj) in cols.chunks_exact(n).zip(x) {
        if xj == 0.0 {
            continue;
        }
        for (o, c) in out.iter_mut().zip(col) {
            *o += c * xj;
        }
    }
}

/// Reduced path `e = W g`, `u = u0 + U e`.
#[derive(Clone, Debug)]
pub struct ReducedEvaluator {
    n_components: usize,
    u0: Vec<f32>,
    /// U column-major: component i is `u_cols[i * n_u..(i + 1) * n_u]`.
    u_cols: Vec<f32>,
    /// W row-major: one row of 16 per component.
    w_rows: Vec<[f32; GAZE_LEN]>,
}

impl ReducedEvaluator {
    /// An evaluator for a validated reduced model (as [`crate::decode_model`] returns).
    pub fn new(reduced: &ReducedModel) -> ReducedEvaluator {
        let k = reduced.n_components();
        let w_rows = (0..k)
            .map(|i| {
                let mut row = [0.0; GAZE_LEN];
                for (j, v) in row.iter_mut().enumerate() {
                    *v = reduced.w.get(i, j);
                }
                row
            })
            .collect();
        ReducedEvaluator { n_components: k, u0: reduced.u0.clone(), u_cols: reduced.u.data.clone(), w_rows }
    }

    /// Number of principal components k.
    pub fn n_components(&self) -> usize {
        self.n_components
    }

    /// Length of u (twice the number of vertices).
    pub fn n_u(&self) -> usize {
        self.u0.len()
    }

    /// `e = W g` into the first k entries of `e` (which must hold exactly k).
    pub fn weights_into(&self, g: &Gaze, e: &mut [f32]) -> Result<(), BufferLenError> {
        check("e", e.len(), self.n_components)?;
        for (ei, row) in e.iter_mut().zip(&self.w_rows) {
            let mut acc = 0.0f32;
            for (w, x) in row.iter().zip(g.as_array()) {
                acc += w * x;
            }
            *ei = acc;
        }
        Ok(())
    }

    /// `u = u0 + U e` into `u` (length 2 n_v); `e` holds k weights.
    pub fn positions_from_weights_into(&self, e: &[f32], u: &mut [f32]) -> Result<(), BufferLenError> {
        check("e", e.len(), self.n_components)?;
        check("u", u.len(), self.u0.len())?;
        affine_combination(&self.u0, &self.u_cols, e, u);
        Ok(())
    }

    /// The whole reduced path for one frame, into `u`; `e` is scratch of length k.
    pub fn positions_into(&self, g: &Gaze, e: &mut [f32], u: &mut [f32]) -> Result<(), BufferLenError> {
        self.weights_into(g, e)?;
        self.positions_from_weights_into(e, u)
    }

    /// The reduced path into new buffers (convenience; allocates).
    pub fn positions(&self, g: &Gaze) -> Vec<f32> {
        let mut e = vec![0.0; self.n_components];
        let mut u = vec![0.0; self.u0.len()];
        // Lengths are right by construction.
        let _ = self.positions_into(g, &mut e, &mut u);
        u
    }
}

/// Full path `l = l0 + L g`, `u = u_c + M [l; a]`.
///
/// Its scratch buffer is the skin model's input `[l; a]` ([`FullEvaluator::n_skin_inputs`] long): the lid
/// coordinates followed by the six action-unit strengths.
#[derive(Clone, Debug)]
pub struct FullEvaluator {
    l0: Vec<f32>,
    l_cols: Vec<f32>,
    u_c: Vec<f32>,
    m_cols: Vec<f32>,
}

impl FullEvaluator {
    /// An evaluator for a validated full model.
    pub fn new(full: &FullModel) -> FullEvaluator {
        FullEvaluator {
            l0: full.lids.l0.clone(),
            l_cols: full.lids.l.data.clone(),
            u_c: full.skin_motion.u_c.clone(),
            m_cols: full.skin_motion.m.data.clone(),
        }
    }

    /// Length of the stacked lid vector l.
    pub fn n_l(&self) -> usize {
        self.l0.len()
    }

    /// Length of the skin model's input `[l; a]`: n_l plus the six action units.
    pub fn n_skin_inputs(&self) -> usize {
        self.l0.len() + ActionUnit::COUNT
    }

    /// Length of u (twice the number of vertices).
    pub fn n_u(&self) -> usize {
        self.u_c.len()
    }

    /// `[l; a]` with `l = l0 + L g` and `a` the action units of g, into `l` (length [`Self::n_skin_inputs`]).
    pub fn lids_into(&self, g: &Gaze, l: &mut [f32]) -> Result<(), BufferLenError> {
        check("l", l.len(), self.n_skin_inputs())?;
        let (lids, aus) = l.split_at_mut(self.l0.len());
        affine_combination(&self.l0, &self.l_cols, g.as_array(), lids);
        aus.copy_from_slice(&g.action_units());
        Ok(())
    }

    /// `u = u_c + M [l; a]` into `u`; `l` is the skin model's input (length [`Self::n_skin_inputs`]).
    pub fn positions_from_lids_into(&self, l: &[f32], u: &mut [f32]) -> Result<(), BufferLenError> {
        check("l", l.len(), self.n_skin_inputs())?;
        check("u", u.len(), self.u_c.len())?;
        affine_combination(&self.u_c, &self.m_cols, l, u);
        Ok(())
    }

    /// The whole full path for one frame, into `u`; `l` is scratch of length [`Self::n_skin_inputs`].
    pub fn positions_into(&self, g: &Gaze, l: &mut [f32], u: &mut [f32]) -> Result<(), BufferLenError> {
        self.lids_into(g, l)?;
        self.positions_from_lids_into(l, u)
    }

    /// The full path into new buffers (convenience; allocates).
    pub fn positions(&self, g: &Gaze) -> Vec<f32> {
        let mut l = vec![0.0; self.n_skin_inputs()];
        let mut u = vec![0.0; self.u_c.len()];
        let _ = self.positions_into(g, &mut l, &mut u);
        u
    }
}

/// The inputs of one eye's aperture model: `[g1, g2, 1, AU1, AU2, AU4, AU5, AU43, AU44]`.
pub fn aperture_inputs(g: &Gaze, eye: Eye) -> [f32; APERTURE_INPUTS] {
    let mut a = [0.0; APERTURE_INPUTS];
    a[0] = g.horizontal_radians(eye);
    a[1] = g.vertical_radians(eye);
    a[2] = 1.0;
    for au in ActionUnit::ALL {
        a[3 + au.idx()] = g.au(au);
    }
    a
}

impl ApertureModel {
    /// `(g4, g5) = c * A_eye * a(g)` for one eye (mm); `closing` is the closing factor c (clamped at 0).
    pub fn apertures_mm(&self, g: &Gaze, eye: Eye, closing: f32) -> (f32, f32) {
        let a = aperture_inputs(g, eye);
        let m = &self.eyes[eye.idx()];
        let c = if closing.is_finite() { closing.max(0.0) } else { 1.0 };
        let mut out = [0.0f32; 2];
        for (r, o) in out.iter_mut().enumerate() {
            *o = c * (0..APERTURE_INPUTS).map(|j| m.get(r, j) * a[j]).sum::<f32>();
        }
        (out[0], out[1])
    }

    /// Writes both eyes' apertures into `g` from its gaze and action units, with closing factors
    /// `closing = [left, right]`.
    pub fn apply(&self, g: &mut Gaze, closing: [f32; 2]) {
        for eye in Eye::BOTH {
            let (upper, lower) = self.apertures_mm(g, eye, closing[eye.idx()]);
            g.set_apertures_mm(eye, upper, lower);
        }
    }
}

impl SubjectModel {
    /// The reduced evaluator of this model.
    pub fn reduced_evaluator(&self) -> ReducedEvaluator {
        ReducedEvaluator::new(&self.reduced)
    }

    /// The full evaluator, when the model carries the unreduced part.
    pub fn full_evaluator(&self) -> Option<FullEvaluator> {
        self.full.as_ref().map(FullEvaluator::new)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::{self, hash_unit};

    fn gaze(seed: u64) -> Gaze {
        let mut g = Gaze::ZERO;
        for (i, v) in g.0.iter_mut().enumerate() {
            *v = hash_unit(seed, i as u64) * if i < 10 { 0.5 } else { 1.0 };
        }
        g
    }

    /// Straightforward f64 evaluation of `base + A x` for a column-major A.
    fn naive(base: &[f32], a: &crate::Matrix, x: &[f32]) -> Vec<f64> {
        (0..a.n_rows())
            .map(|r| base[r] as f64 + (0..a.n_cols()).map(|c| a.get(r, c) as f64 * x[c] as f64).sum::<f64>())
            .collect()
    }

    fn max_diff(a: &[f32], b: &[f64]) -> f64 {
        a.iter().zip(b).map(|(x, y)| (*x as f64 - y).abs()).fold(0.0, f64::max)
    }

    #[test]
    fn reduced_path_matches_f64_reference() {
        let m = synthetic::model(1000, 6, 19, 3);
        let ev = m.reduced_evaluator();
        for s in 0..20 {
            let g = gaze(s);
            let mut e = [0.0; 6];
            let mut u = vec![0.0; ev.n_u()];
            ev.positions_into(&g, &mut e, &mut u).unwrap();
            let e_ref = naive(&[0.0; 6], &m.reduced.w, g.as_array());
            assert!(max_diff(&e, &e_ref) < 1e-5);
            let u_ref = naive(&m.reduced.u0, &m.reduced.u, &e);
            // f32 accumulation of 6 terms around magnitudes of 50 mm: a few ulps of 50.
            assert!(max_diff(&u, &u_ref) < 2e-5, "{}", max_diff(&u, &u_ref));
            assert_eq!(u, ev.positions(&g));
        }
    }

    #[test]
    fn full_path_matches_f64_reference() {
        let m = synthetic::model(500, 4, 19, 5);
        let full = m.full.as_ref().unwrap();
        let ev = m.full_evaluator().unwrap();
        for s in 0..10 {
            let g = gaze(100 + s);
            let mut l = vec![0.0; ev.n_skin_inputs()];
            let mut u = vec![0.0; ev.n_u()];
            ev.positions_into(&g, &mut l, &mut u).unwrap();
            let l_ref = naive(&full.lids.l0, &full.lids.l, g.as_array());
            assert!(max_diff(&l[..ev.n_l()], &l_ref) < 1e-5);
            assert_eq!(&l[ev.n_l()..], &g.action_units());
            let u_ref = naive(&full.skin_motion.u_c, &full.skin_motion.m, &l);
            assert!(max_diff(&u, &u_ref) < 1e-4, "{}", max_diff(&u, &u_ref));
        }
    }

    #[test]
    fn wrong_buffer_lengths_are_errors_not_panics() {
        let m = synthetic::model(100, 4, 19, 1);
        let ev = m.reduced_evaluator();
        let mut e = [0.0; 3];
        let mut u = vec![0.0; 200];
        let err = ev.positions_into(&Gaze::ZERO, &mut e, &mut u).unwrap_err();
        assert_eq!(err, BufferLenError { what: "e", got: 3, expected: 4 });
        let mut e = [0.0; 4];
        let err = ev.positions_into(&Gaze::ZERO, &mut e, &mut u[..199]).unwrap_err();
        assert_eq!(err.to_string(), "u buffer has 199 values, the model needs 200");
        let fe = m.full_evaluator().unwrap();
        assert!(fe.lids_into(&Gaze::ZERO, &mut [0.0; 5]).is_err());
    }

    #[test]
    fn aperture_model_scales_with_closing_factor() {
        let m = synthetic::model(10, 4, 19, 2);
        let g = gaze(9);
        let (u1, l1) = m.aperture.apertures_mm(&g, Eye::Left, 1.0);
        let (uh, lh) = m.aperture.apertures_mm(&g, Eye::Left, 0.5);
        assert!((uh - 0.5 * u1).abs() < 1e-6 && (lh - 0.5 * l1).abs() < 1e-6);
        assert_eq!(m.aperture.apertures_mm(&g, Eye::Left, 0.0), (0.0, 0.0));
        // Negative closing factors clamp to 0 (c >= 0).
        assert_eq!(m.aperture.apertures_mm(&g, Eye::Left, -2.0), (0.0, 0.0));
        let a = aperture_inputs(&g, Eye::Right);
        let m_r = &m.aperture.eyes[1];
        let expect: f32 = (0..APERTURE_INPUTS).map(|j| m_r.get(1, j) * a[j]).sum();
        let mut g2 = g;
        m.aperture.apply(&mut g2, [1.0, 1.0]);
        assert!((g2.lower_aperture_mm(Eye::Right) - expect).abs() < 1e-6);
        assert_eq!(g2.horizontal_radians(Eye::Right), g.horizontal_radians(Eye::Right));
    }
}
