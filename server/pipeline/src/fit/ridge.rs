//! Dense f64 least squares for the fitter: ridge regression on standardized inputs with an unpenalized
//! intercept, and k-fold cross-validation of the ridge weight from per-fold sufficient statistics.
//!
//! The problem, for inputs x (p per sample) and targets y (q per sample), is `y = c + B^T x` with
//!
//! ```text
//! minimize  (1/n) sum_i |yc_i - Bz^T z_i - cz|^2 + lambda |Bz|^2,   z = (x - mean_x) / std_x,  yc = y - mean_y
//! ```
//!
//! so lambda is measured against the correlation matrix of the inputs (whose diagonal is 1) and the
//! intercept is never penalized. Samples may carry weights `w_i > 0`: every sum (and mean, standard
//! deviation, correlation and held-out error) is then the weighted one, `(1/n)` becoming `1 / sum w`. Inputs whose standard deviation is zero (or at the rounding level of their
//! mean) carry no information; they are left out and get coefficient 0.
//!
//! Solves go through the symmetric eigendecomposition `C = V diag(d) V^T` of the centred correlation
//! matrix, so every lambda of a grid costs only a diagonal scaling: `Bz = V diag(1 / (d + lambda)) V^T R`.
//! Eigen-directions whose variance is at the f64 rounding level of C (below [`DROP_RELATIVE`] of the
//! largest) are dropped, which keeps a tiny lambda on rank-deficient inputs from amplifying rounding noise.

use nalgebra::{DMatrix, DVector, SymmetricEigen};

/// Relative size (to its mean) below which an input's standard deviation counts as zero: f32 data cannot
/// resolve variations that small, so such a column is constant.
const CONSTANT_RELATIVE: f64 = 1e-9;

/// Eigenvalues of the correlation matrix below this fraction of the largest are rounding noise of forming
/// C in f64 (about 1e-16 times the number of inputs) and are treated as exactly zero.
const DROP_RELATIVE: f64 = 1e-13;

/// How the ridge weight lambda is chosen.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Penalty<'a> {
    /// This lambda.
    Fixed(f64),
    /// The lambda of `grid` with the lowest total squared error over `n_folds` interleaved folds (sample i
    /// is in fold `i % n_folds`); ties go to the earlier grid entry.
    CrossValidated {
        /// Candidate weights.
        grid: &'a [f64],
        /// Number of folds.
        n_folds: usize,
    },
}

/// A fitted affine map `y = intercept + coef^T x`.
#[derive(Clone, Debug)]
pub(crate) struct RidgeFit {
    /// `p x q`: row j holds the coefficients of input j for every target.
    pub(crate) coef: DMatrix<f64>,
    /// `q`: the targets at x = 0.
    pub(crate) intercept: DVector<f64>,
    /// The lambda used for `coef` (the chosen one when cross-validated).
    pub(crate) lambda: f64,
}

/// The progress callback asked to stop.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Cancelled;

/// Sums over a set of samples of the standardized inputs z and centred targets yc.
#[derive(Clone)]
struct Stats {
    n: f64,
    /// `sum z`, pa.
    sz: DVector<f64>,
    /// `sum z z^T`, pa x pa.
    gzz: DMatrix<f64>,
    /// `sum z yc^T`, pa x q.
    hzy: DMatrix<f64>,
    /// `sum yc`, q.
    sy: DVector<f64>,
}

impl Stats {
    /// The weighted sums of samples `z`, `yc` with weights `w`.
    fn of(z: &DMatrix<f64>, yc: &DMatrix<f64>, w: &DVector<f64>) -> Stats {
        let root = w.map(f64::sqrt);
        let zw = scale_rows(z, &root);
        let yw = scale_rows(yc, &root);
        Stats { n: w.sum(), sz: z.tr_mul(w), gzz: zw.tr_mul(&zw), hzy: zw.tr_mul(&yw), sy: yc.tr_mul(w) }
    }

    fn plus(&self, other: &Stats) -> Stats {
        Stats {
            n: self.n + other.n,
            sz: &self.sz + &other.sz,
            gzz: &self.gzz + &other.gzz,
            hzy: &self.hzy + &other.hzy,
            sy: &self.sy + &other.sy,
        }
    }

    fn minus(&self, other: &Stats) -> Stats {
        Stats {
            n: self.n - other.n,
            sz: &self.sz - &other.sz,
            gzz: &self.gzz - &other.gzz,
            hzy: &self.hzy - &other.hzy,
            sy: &self.sy - &other.sy,
        }
    }
}

/// The training-set quantities every lambda shares: eigenvectors V and values d of the centred correlation
/// matrix, `T = V^T R` with R the input-target cross-covariance, `w = V^T mean_z` and `mean_yc`.
struct Spectral {
    v: DMatrix<f64>,
    d: Vec<f64>,
    d_max: f64,
    t: DMatrix<f64>,
    w: DVector<f64>,
    my: DVector<f64>,
}

impl Spectral {
    fn new(s: &Stats) -> Spectral {
        let n = s.n.max(1.0);
        let mz = &s.sz / n;
        let my = &s.sy / n;
        let mut c = (&s.gzz - &mz * mz.transpose() * n) / n;
        // Symmetrize so the eigen solver sees exactly the matrix both triangles describe.
        let c_t = c.transpose();
        c += c_t;
        c /= 2.0;
        let r = (&s.hzy - &mz * s.sy.transpose()) / n;
        let eig = SymmetricEigen::new(c);
        let d: Vec<f64> = eig.eigenvalues.iter().copied().collect();
        let d_max = d.iter().fold(0.0f64, |a, &b| a.max(b));
        let v = eig.eigenvectors;
        let t = v.tr_mul(&r);
        let w = v.tr_mul(&mz);
        Spectral { v, d, d_max, t, w, my }
    }

    /// The shrinkage factors `1 / (d_i + lambda)`, 0 for dropped directions.
    fn factors(&self, lambda: f64) -> DVector<f64> {
        DVector::from_iterator(
            self.d.len(),
            self.d
                .iter()
                .map(|&di| if di <= DROP_RELATIVE * self.d_max || di <= 0.0 { 0.0 } else { 1.0 / (di + lambda) }),
        )
    }

    /// `diag(s) T` and the standardized-space intercept `cz = my - T^T (s * w)`.
    fn scaled(&self, lambda: f64) -> (DMatrix<f64>, DVector<f64>) {
        let s = self.factors(lambda);
        let mut st = self.t.clone();
        for (i, si) in s.iter().enumerate() {
            st.row_mut(i).scale_mut(*si);
        }
        let cz = &self.my - st.tr_mul(&self.w);
        (st, cz)
    }
}

/// `diag(s) m`.
fn scale_rows(m: &DMatrix<f64>, s: &DVector<f64>) -> DMatrix<f64> {
    let mut out = m.clone();
    for (mut row, si) in out.row_iter_mut().zip(s.iter()) {
        row.scale_mut(*si);
    }
    out
}

/// Fits `y = intercept + coef^T x` by ridge regression on standardized inputs (see the module docs).
///
/// `x` is `n x p` and `y` is `n x q`, one sample per row, `n >= 1`; `weights` has one positive finite weight
/// per sample. `progress` gets fractions in [0, 1] and returns false to cancel.
pub(crate) fn ridge(
    x: &DMatrix<f64>,
    y: &DMatrix<f64>,
    weights: &DVector<f64>,
    penalty: Penalty<'_>,
    progress: &mut dyn FnMut(f32) -> bool,
) -> Result<RidgeFit, Cancelled> {
    let (n, p) = x.shape();
    let q = y.ncols();
    debug_assert_eq!(y.nrows(), n, "x and y must have one row per sample");
    debug_assert_eq!(weights.len(), n, "one weight per sample");
    let wsum = if weights.sum() > 0.0 { weights.sum() } else { 1.0 };
    let mean_x: Vec<f64> = x.column_iter().map(|c| c.dot(weights) / wsum).collect();
    let std_x: Vec<f64> = x
        .column_iter()
        .zip(&mean_x)
        .map(|(c, m)| (c.iter().zip(weights.iter()).map(|(v, w)| w * (v - m) * (v - m)).sum::<f64>() / wsum).sqrt())
        .collect();
    let active: Vec<usize> =
        (0..p).filter(|&j| std_x[j] > 0.0 && std_x[j] > CONSTANT_RELATIVE * mean_x[j].abs()).collect();
    let mean_y = y.tr_mul(weights) / wsum;
    let mut coef = DMatrix::zeros(p, q);
    if active.is_empty() || n == 0 {
        let lambda = match penalty {
            Penalty::Fixed(l) => l,
            Penalty::CrossValidated { grid, .. } => grid.first().copied().unwrap_or(0.0),
        };
        return Ok(RidgeFit { coef, intercept: mean_y, lambda });
    }
    let z = DMatrix::from_fn(n, active.len(), |i, j| (x[(i, active[j])] - mean_x[active[j]]) / std_x[active[j]]);
    let mut yc = y.clone();
    for (mut col, m) in yc.column_iter_mut().zip(mean_y.iter()) {
        col.add_scalar_mut(-m);
    }

    let (lambda, total) = match penalty {
        Penalty::Fixed(l) => (l, None),
        Penalty::CrossValidated { grid, n_folds } => {
            let n_folds = n_folds.clamp(1, n);
            if grid.len() <= 1 || n_folds < 2 {
                (grid.first().copied().unwrap_or(0.0), None)
            } else {
                let (lambda, total) = cross_validate(&z, &yc, weights, grid, n_folds, progress)?;
                (lambda, Some(total))
            }
        }
    };
    let spectral = Spectral::new(&total.unwrap_or_else(|| Stats::of(&z, &yc, weights)));
    let (st, cz) = spectral.scaled(lambda);
    let bz = &spectral.v * st;
    for (j, &col) in active.iter().enumerate() {
        let row = bz.row(j) / std_x[col];
        coef.set_row(col, &row);
    }
    let shift = coef.tr_mul(&DVector::from_column_slice(&mean_x));
    let intercept = mean_y + cz - shift;
    if !progress(1.0) {
        return Err(Cancelled);
    }
    Ok(RidgeFit { coef, intercept, lambda })
}

/// The grid lambda with the lowest total weighted held-out squared error over interleaved folds, and the
/// statistics of all samples (the sum of the folds').
fn cross_validate(
    z: &DMatrix<f64>,
    yc: &DMatrix<f64>,
    weights: &DVector<f64>,
    grid: &[f64],
    n_folds: usize,
    progress: &mut dyn FnMut(f32) -> bool,
) -> Result<(f64, Stats), Cancelled> {
    let n = z.nrows();
    let fold_rows: Vec<Vec<usize>> = (0..n_folds).map(|f| (f..n).step_by(n_folds).collect()).collect();
    let fold_data: Vec<(DMatrix<f64>, DMatrix<f64>, DVector<f64>)> = fold_rows
        .iter()
        .map(|rows| {
            (
                z.select_rows(rows),
                yc.select_rows(rows),
                DVector::from_iterator(rows.len(), rows.iter().map(|&i| weights[i])),
            )
        })
        .collect();
    let fold_stats: Vec<Stats> = fold_data.iter().map(|(zf, yf, wf)| Stats::of(zf, yf, wf)).collect();
    let total = fold_stats[1..].iter().fold(fold_stats[0].clone(), |a, s| a.plus(s));
    let steps = (n_folds * grid.len()) as f32;
    let mut errors = vec![0.0f64; grid.len()];
    for (f, ((zf, yf, wf), sf)) in fold_data.iter().zip(&fold_stats).enumerate() {
        let spectral = Spectral::new(&total.minus(sf));
        // The validation inputs in the eigenbasis, so each lambda is one product with diag(s) T.
        let pf = zf * &spectral.v;
        for (li, &lambda) in grid.iter().enumerate() {
            if !progress((f * grid.len() + li) as f32 / steps) {
                return Err(Cancelled);
            }
            let (st, cz) = spectral.scaled(lambda);
            let pred = &pf * st;
            let mut err = 0.0;
            for (j, (pc, yc)) in pred.column_iter().zip(yf.column_iter()).enumerate() {
                let c = cz[j];
                err += pc
                    .iter()
                    .zip(yc.iter())
                    .zip(wf.iter())
                    .map(|((a, b), w)| w * (b - a - c) * (b - a - c))
                    .sum::<f64>();
            }
            errors[li] += err;
        }
    }
    let mut best = 0;
    for (i, e) in errors.iter().enumerate() {
        if *e < errors[best] {
            best = i;
        }
    }
    Ok((grid[best], total))
}

#[cfg(test)]
mod tests {
    use super::*;
    use gazeskin_shared::synthetic::hash_unit;

    fn never_cancel(_: f32) -> bool {
        true
    }

    #[test]
    fn exact_affine_data_is_recovered_and_constant_columns_get_zero() {
        // 40 samples of 4 inputs, input 2 constant; y = c + B^T x exactly.
        let n = 40;
        let x = DMatrix::from_fn(n, 4, |i, j| if j == 2 { 7.0 } else { hash_unit(1, (i * 4 + j) as u64) as f64 });
        let b = DMatrix::from_fn(4, 3, |i, j| if i == 2 { 0.0 } else { hash_unit(2, (i * 3 + j) as u64) as f64 });
        let c = DVector::from_fn(3, |j, _| 5.0 + j as f64);
        let mut y = x.clone() * &b;
        for (mut col, cj) in y.column_iter_mut().zip(c.iter()) {
            col.add_scalar_mut(*cj);
        }
        let fit = ridge(&x, &y, &DVector::repeat(n, 1.0), Penalty::Fixed(1e-14), &mut never_cancel).unwrap();
        // 1e-10: a lambda of 1e-14 on a correlation matrix whose eigenvalues are O(0.1) biases by about 1e-13;
        // the rest is f64 rounding.
        assert!((&fit.coef - &b).amax() < 1e-10, "{}", (&fit.coef - &b).amax());
        assert!((&fit.intercept - &c).amax() < 1e-10);
        assert_eq!(fit.coef.row(2).amax(), 0.0);
    }

    #[test]
    fn cross_validation_prefers_strong_shrinkage_for_pure_noise() {
        // y independent of x: every coefficient is fitted noise, so the largest lambda predicts best.
        let n = 60;
        let x = DMatrix::from_fn(n, 10, |i, j| hash_unit(3, (i * 10 + j) as u64) as f64);
        let y = DMatrix::from_fn(n, 2, |i, j| hash_unit(4, (i * 2 + j) as u64) as f64);
        let grid = [1e-8, 1e-2, 1.0, 100.0];
        let ones = DVector::repeat(n, 1.0);
        let fit = ridge(&x, &y, &ones, Penalty::CrossValidated { grid: &grid, n_folds: 5 }, &mut never_cancel).unwrap();
        assert_eq!(fit.lambda, 100.0);
        let mut calls = 0;
        let r = ridge(&x, &y, &ones, Penalty::CrossValidated { grid: &grid, n_folds: 5 }, &mut |_| {
            calls += 1;
            calls < 3
        });
        assert_eq!(r.unwrap_err(), Cancelled);
    }

    #[test]
    fn an_integer_weight_is_the_same_as_repeating_the_sample() {
        // Noisy data: weighting sample 0 by 3 must give exactly the fit of the data with sample 0 three times.
        let n = 30;
        let x = DMatrix::from_fn(n, 3, |i, j| hash_unit(5, (i * 3 + j) as u64) as f64);
        let y = DMatrix::from_fn(n, 2, |i, j| x[(i, 0)] * (j as f64 + 1.0) + hash_unit(6, (i * 2 + j) as u64) as f64);
        let mut w = DVector::repeat(n, 1.0);
        w[0] = 3.0;
        let weighted = ridge(&x, &y, &w, Penalty::Fixed(0.1), &mut never_cancel).unwrap();
        let rows: Vec<usize> = [0, 0].into_iter().chain(0..n).collect();
        let (xr, yr) = (x.select_rows(&rows), y.select_rows(&rows));
        let repeated = ridge(&xr, &yr, &DVector::repeat(n + 2, 1.0), Penalty::Fixed(0.1), &mut never_cancel).unwrap();
        assert!((&weighted.coef - &repeated.coef).amax() < 1e-10);
        assert!((&weighted.intercept - &repeated.intercept).amax() < 1e-10);
    }
}
