//! Model fitting: from a capture set to a [`SubjectModel`], the paper's three linear models (section 4.2),
//! their PCA reduction (section 6, eq. 4) and a report on frames held out from the fit.
//!
//! The steps, all regressions in f64 with the results stored as f32:
//!
//! 1. validate the capture and split its frames: frame i is held out when `i % n == 2 % n` with
//!    `n = held_out_every` (the third frame of every n; nothing is held out for n < 2, which fit rejects);
//! 2. aperture model per eye, `[g4, g5] = A_eye a(g)`, over the training frames that are not blinks, by ridge
//!    regression with the small fixed weight [`APERTURE_RIDGE`];
//! 3. eyelid shape model `l = l0 + L g` over all training frames;
//! 4. skin motion model `u = u_c + M l` over all training frames, from the measured lids;
//! 5. PCA of `M L` under the covariance `Sigma_g` of g over the training frames: the left singular vectors of
//!    `M L S` with `S S^T = Sigma_g` are the directions U; `W = U^T M L` and
//!    `u0 = u_c + M l0 + (I - U U^T) M L g_mean` (see `gazeskin_shared::model`);
//! 6. errors of every model on the held-out frames.
//!
//! Every regression is a ridge regression on standardized inputs with an unpenalized intercept (the
//! objective is `(1/n) |residual|^2 + lambda |coefficients|^2` in standardized units, so lambda is relative
//! to the inputs' correlation matrix); inputs that do not vary over the frames get coefficient 0. With
//! [`Ridge::Auto`], lambda is chosen from [`RIDGE_GRID`] by [`CV_FOLDS`]-fold cross-validation over the
//! training frames, training frame j (in capture order) falling in fold `j % CV_FOLDS`.

use gazeskin_shared::eval::aperture_inputs;
use gazeskin_shared::gaze::{AU_OFFSET, Eye, GAZE_LEN, Gaze};
use gazeskin_shared::model::{
    APERTURE_INPUTS, ApertureModel, ErrorStat, FitReport, FullModel, KindError, LidShapeModel, PcaReport, ReducedModel,
    SKIN_AU_INPUTS, SkinMotionModel,
};
use gazeskin_shared::{Matrix, SubjectModel};
use glam::Vec3;
use nalgebra::{DMatrix, DVector, SVD, SymmetricEigen};

use crate::capture::{CaptureFrame, CaptureSet, FrameKind};
pub mod closure;
pub mod ridge;

use ridge::{Penalty, RidgeFit};

use crate::progress::Progress;

/// The ridge weights [`Ridge::Auto`] chooses from (on standardized inputs).
pub const RIDGE_GRID: [f64; 13] = [1e-8, 1e-6, 1e-4, 1e-3, 1e-2, 3e-2, 1e-1, 3e-1, 1.0, 3.0, 10.0, 30.0, 100.0];

/// Number of cross-validation folds for [`Ridge::Auto`].
pub const CV_FOLDS: usize = 5;

/// Fewest training frames a fit accepts.
pub const MIN_TRAIN_FRAMES: usize = 20;

/// Ridge weight of the aperture model (on standardized inputs): just enough to keep the solve well posed
/// when some action unit never varies.
pub const APERTURE_RIDGE: f64 = 1e-6;

/// How the ridge weight of the eyelid shape and skin motion fits is chosen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Ridge {
    /// By cross-validation over the training frames on [`RIDGE_GRID`], lowest error wins.
    Auto,
    /// This weight (finite, >= 0), relative to the correlation matrix of the standardized inputs.
    Fixed(f64),
}

/// Settings of a fit.
#[derive(Clone, Debug, PartialEq)]
pub struct FitConfig {
    /// Frame i is held out for the report when `i % held_out_every == 2 % held_out_every`; must be >= 2.
    pub held_out_every: usize,
    /// Fraction of the variance of `M L g` the principal components must explain, in (0, 1]. The default,
    /// 0.999, keeps each eye's own closing: one eye's closure apart from the other's (a wink) carries about
    /// a thousandth of the default subject's variance, and at 0.995 a wink came out with the shut eye
    /// 1.2 mm open and the open one 1 mm narrower.
    pub variance_threshold: f64,
    /// Ridge weight of the eyelid shape and skin motion fits.
    pub ridge: Ridge,
    /// Most principal components to keep (capped at 16, at least 1).
    pub max_components: usize,
}

impl Default for FitConfig {
    fn default() -> Self {
        FitConfig { held_out_every: 5, variance_threshold: 0.999, ridge: Ridge::Auto, max_components: 16 }
    }
}

/// The stages of a fit, in the order they run, as reported to the progress callback.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum FitStage {
    /// Checking the capture set and splitting its frames.
    Validate,
    /// Fitting the aperture model.
    Aperture,
    /// Fitting the eyelid shape model.
    LidShape,
    /// Fitting the skin motion model.
    SkinMotion,
    /// Reducing `M L` to principal components.
    Pca,
    /// Measuring the models on the held-out frames.
    Report,
}

impl FitStage {
    /// Every stage, in the order a fit runs them.
    pub const ALL: [FitStage; 6] = [
        FitStage::Validate,
        FitStage::Aperture,
        FitStage::LidShape,
        FitStage::SkinMotion,
        FitStage::Pca,
        FitStage::Report,
    ];

    /// Lower-case name for messages and progress displays.
    pub fn name(self) -> &'static str {
        match self {
            FitStage::Validate => "validation",
            FitStage::Aperture => "aperture fit",
            FitStage::LidShape => "eyelid shape fit",
            FitStage::SkinMotion => "skin motion fit",
            FitStage::Pca => "principal components",
            FitStage::Report => "report",
        }
    }
}

/// What went wrong in a fit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum FitErrorKind {
    /// The capture set failed validation.
    InvalidCapture,
    /// Too few frames to fit or to report on.
    TooFewFrames,
    /// The data gave a model that is not valid (non-finite numbers).
    Degenerate,
    /// The progress callback asked to stop.
    Cancelled,
    /// A [`FitConfig`] value outside its range.
    InvalidConfig,
}

/// An error from [`fit`]; the message says what was wrong and what to do.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct FitError {
    /// What kind of problem.
    pub kind: FitErrorKind,
    /// Lower-case message with a hint.
    pub message: String,
}

impl FitError {
    fn new(kind: FitErrorKind, message: String) -> FitError {
        FitError { kind, message }
    }

    fn cancelled(stage: FitStage) -> FitError {
        FitError::new(
            FitErrorKind::Cancelled,
            format!(
                "fit cancelled during the {}: the progress callback asked to stop; no model was made",
                stage.name()
            ),
        )
    }
}

/// Fits a subject model to a capture set; see the module docs for the steps.
pub fn fit(capture: &CaptureSet, config: &FitConfig) -> Result<SubjectModel, FitError> {
    fit_with_progress(capture, config, &mut Progress::silent())
}

/// [`fit`], reporting each stage by its [`FitStage::name`] with fractions in [0, 1] of that stage, at least once
/// per stage and inside the cross-validation loops; once `progress` is cancelled the fit stops with
/// [`FitErrorKind::Cancelled`].
pub fn fit_with_progress(
    capture: &CaptureSet,
    config: &FitConfig,
    progress: &mut Progress,
) -> Result<SubjectModel, FitError> {
    let mut progress = FitProgress { progress };
    progress.at(FitStage::Validate, 0.0)?;
    check_config(config)?;
    capture.validate().map_err(|e| FitError::new(FitErrorKind::InvalidCapture, e.message))?;
    let (train, held_out) = split(capture, config.held_out_every)?;
    progress.at(FitStage::Validate, 1.0)?;

    let aperture = fit_aperture(&train, &mut progress)?;

    let penalty = match config.ridge {
        Ridge::Auto => Penalty::CrossValidated { grid: &RIDGE_GRID, n_folds: CV_FOLDS },
        Ridge::Fixed(lambda) => Penalty::Fixed(lambda),
    };
    let g = DMatrix::from_fn(train.len(), GAZE_LEN, |i, j| train[i].g[j] as f64);
    let lids_in = DMatrix::from_fn(train.len(), capture.n_lid_coords(), |i, j| train[i].lids[j] as f64);
    let (lids, lambda_lids) = fit_lid_shape(capture.n_control_points, (&g, &lids_in, &train), penalty, &mut progress)?;

    progress.at(FitStage::SkinMotion, 0.0)?;
    let skin_out = DMatrix::from_fn(train.len(), 2 * capture.n_vertices(), |i, j| train[i].skin_u[j] as f64);
    // The skin model's input is [l; a]: the measured lids and the action units (blend-shape terms).
    let n_l = capture.n_lid_coords();
    let skin_in = DMatrix::from_fn(train.len(), n_l + SKIN_AU_INPUTS, |i, j| {
        if j < n_l { lids_in[(i, j)] } else { train[i].g[AU_OFFSET + j - n_l] as f64 }
    });
    let weights = frame_weights(&train, &Eye::BOTH);
    let skin_fit = progress.ridge(FitStage::SkinMotion, (0.0, 1.0), (&skin_in, &skin_out, &weights), penalty)?;
    check_finite(&skin_fit, "skin motion")?;
    let skin_motion = SkinMotionModel { u_c: to_f32(&skin_fit.intercept), m: transposed(&skin_fit.coef) };
    drop((lids_in, skin_in, skin_out));

    let scales = vertex_scales(capture);
    let mean_scale = scales.iter().map(|&s| s as f64).sum::<f64>() / scales.len().max(1) as f64;
    let (reduced, pca) = reduce(&g, &lids, &skin_motion, config, mean_scale, &mut progress)?;

    let mut model = capture.geometry_shell();
    model.aperture = aperture;
    model.reduced = reduced;
    model.full = Some(FullModel { lids, skin_motion, skull: capture.skull.clone() });
    let mut report = measure(&model, &held_out, &scales, mean_scale, &mut progress)?;
    report.n_train_frames = train.len() as u32;
    report.n_held_out_frames = held_out.len() as u32;
    report.declared_tracking_noise_mm = capture.tracking_noise_mm;
    report.ridge_lambda_lids = lambda_lids as f32;
    report.ridge_lambda_skin = skin_fit.lambda as f32;
    report.pca = pca;
    model.report = report;
    model.report.closure = closure::closure_report(&model);
    model.validate().map_err(|e| {
        FitError::new(
            FitErrorKind::Degenerate,
            format!(
                "fitted model is not valid ({}); the capture set is degenerate: check that its frames vary",
                e.message()
            ),
        )
    })?;
    progress.at(FitStage::Report, 1.0)?;
    Ok(model)
}

/// Weight of a closed frame in the eyelid shape and skin motion fits, against 1 for every other frame.
/// A linear model cannot follow the lids exactly everywhere (they close multiplicatively, along the
/// globe); without this weight the fit spreads its miss evenly and a closed eye kept a slit of a few tenths
/// of a millimetre at eccentric gaze. A closed eye is the pose a viewer checks most closely. 32 rather than
/// 8 since the capture has winks: at 8 the full model left 0.39 mm open at some closed poses (with every
/// component kept, the reduced path as much), at 32 about 0.1 mm, for 0.03 mm more eyelid error over all
/// frames (BENCHMARKS.md, "Winks").
const CLOSED_FRAME_WEIGHT: f64 = 32.0;

/// Both apertures of an eye under this sum (mm) make its frame a closed one.
const CLOSED_APERTURE_MM: f32 = 1.0;

/// The weight of each frame: [`CLOSED_FRAME_WEIGHT`] where one of `eyes` is closed, else 1. Each eye's lid
/// fit weighs the frames its own eye is closed in (a wink's shut eye as a blink's); the skin fit, whose
/// vertices belong to either eye, those where either is.
fn frame_weights(frames: &[&CaptureFrame], eyes: &[Eye]) -> DVector<f64> {
    DVector::from_iterator(
        frames.len(),
        frames.iter().map(|f| {
            let g = gaze_of(f);
            let closed = eyes
                .iter()
                .any(|&eye| g.upper_aperture_mm(eye).abs() + g.lower_aperture_mm(eye).abs() < CLOSED_APERTURE_MM);
            if closed { CLOSED_FRAME_WEIGHT } else { 1.0 }
        }),
    )
}

/// The inputs of one eye's lids: its own Fick angles and apertures, and the action units. A lid does not
/// depend on the other eye's angles; leaving them out keeps the fit from reading the capture's nearly
/// constant vergence (both eyes turn together) as a direction that moves the lids, which opened closed lids
/// by millimetres as soon as the client's fixation distance differed from the capture's.
fn lid_inputs(eye: Eye) -> Vec<usize> {
    let mut cols = vec![
        Gaze::horizontal_idx(eye),
        Gaze::vertical_idx(eye),
        Gaze::torsion_idx(eye),
        Gaze::upper_aperture_idx(eye),
        Gaze::lower_aperture_idx(eye),
    ];
    cols.extend(AU_OFFSET..GAZE_LEN);
    cols
}

/// The eyelid shape model `l = l0 + L g`, fitted per eye on [`lid_inputs`] with [`frame_weights`] of that eye
/// (L is zero in the other eye's columns); returns it with the larger of the two eyes' ridge weights.
fn fit_lid_shape(
    n_control_points: u32,
    (g, lids, frames): (&DMatrix<f64>, &DMatrix<f64>, &[&CaptureFrame]),
    penalty: Penalty<'_>,
    progress: &mut FitProgress<'_, '_>,
) -> Result<(LidShapeModel, f64), FitError> {
    progress.at(FitStage::LidShape, 0.0)?;
    let n_l = lids.ncols();
    let per_eye = n_l / 2;
    let mut l = DMatrix::<f64>::zeros(n_l, GAZE_LEN);
    let mut l0 = DVector::<f64>::zeros(n_l);
    let mut lambda = 0.0f64;
    for eye in Eye::BOTH {
        // Lid::ALL puts the left eye's two lids first.
        let rows = eye.idx() * per_eye..(eye.idx() + 1) * per_eye;
        let cols = lid_inputs(eye);
        let x = DMatrix::from_fn(g.nrows(), cols.len(), |i, j| g[(i, cols[j])]);
        let y = lids.columns(rows.start, per_eye).into_owned();
        let weights = frame_weights(frames, &[eye]);
        let range = (eye.idx() as f32 * 0.5, eye.idx() as f32 * 0.5 + 0.5);
        let fit = progress.ridge(FitStage::LidShape, range, (&x, &y, &weights), penalty)?;
        check_finite(&fit, "eyelid shape")?;
        for (j, &c) in cols.iter().enumerate() {
            for (k, r) in rows.clone().enumerate() {
                l[(r, c)] = fit.coef[(j, k)];
            }
        }
        l0.rows_mut(rows.start, per_eye).copy_from(&fit.intercept);
        lambda = lambda.max(fit.lambda);
    }
    Ok((LidShapeModel { n_control_points, l0: to_f32(&l0), l: transposed(&l.transpose()) }, lambda))
}

/// The fit's view of its [`Progress`]: stages by name, cancellation as a [`FitError`].
struct FitProgress<'p, 'a> {
    progress: &'p mut Progress<'a>,
}

impl FitProgress<'_, '_> {
    fn at(&mut self, stage: FitStage, fraction: f32) -> Result<(), FitError> {
        self.progress.step(stage.name(), fraction).map_err(|_| FitError::cancelled(stage))
    }

    /// A ridge fit whose progress covers `range` of `stage`.
    /// `samples` are the inputs, targets and weights, one row (entry) per frame.
    fn ridge(
        &mut self,
        stage: FitStage,
        (lo, hi): (f32, f32),
        (x, y, w): (&DMatrix<f64>, &DMatrix<f64>, &DVector<f64>),
        penalty: Penalty<'_>,
    ) -> Result<RidgeFit, FitError> {
        let progress = &mut *self.progress;
        ridge::ridge(x, y, w, penalty, &mut |f| progress.step(stage.name(), lo + (hi - lo) * f).is_ok())
            .map_err(|_| FitError::cancelled(stage))
    }
}

fn check_config(config: &FitConfig) -> Result<(), FitError> {
    let t = config.variance_threshold;
    if !(t.is_finite() && t > 0.0 && t <= 1.0) {
        return Err(FitError::new(
            FitErrorKind::InvalidConfig,
            format!("variance_threshold is {t}, it must be in (0, 1]; the default is 0.999"),
        ));
    }
    if let Ridge::Fixed(lambda) = config.ridge
        && !(lambda.is_finite() && lambda >= 0.0)
    {
        return Err(FitError::new(
            FitErrorKind::InvalidConfig,
            format!("ridge weight is {lambda}, it must be finite and >= 0; use Ridge::Auto to choose it"),
        ));
    }
    Ok(())
}

/// Checks, without fitting, that `capture` (already validated) has the frames a fit with `config` needs:
/// at least [`MIN_TRAIN_FRAMES`] training frames, one held out, and an open-eye training frame. What a
/// server runs before it accepts a capture set, so that a fit that cannot start is refused up front.
pub fn check_capture(capture: &CaptureSet, config: &FitConfig) -> Result<(), FitError> {
    check_config(config)?;
    let (train, _) = split(capture, config.held_out_every)?;
    open_frames(&train).map(|_| ())
}

/// The gaze of the training frames that are not blinks; an error when there are none.
fn open_frames(train: &[&CaptureFrame]) -> Result<Vec<Gaze>, FitError> {
    let open: Vec<Gaze> = train.iter().filter(|f| f.kind != FrameKind::Blink).map(|f| gaze_of(f)).collect();
    if open.is_empty() {
        return Err(FitError::new(
            FitErrorKind::TooFewFrames,
            "every training frame is a blink, the aperture model needs open-eye frames: capture gaze targets"
                .to_string(),
        ));
    }
    Ok(open)
}

/// Training and held-out frames, in capture order.
fn split(capture: &CaptureSet, every: usize) -> Result<(Vec<&CaptureFrame>, Vec<&CaptureFrame>), FitError> {
    let held = |i: usize| every >= 2 && i % every == 2 % every;
    let (mut train, mut held_out) = (Vec::new(), Vec::new());
    for (i, f) in capture.frames.iter().enumerate() {
        if held(i) { held_out.push(f) } else { train.push(f) }
    }
    if train.len() < MIN_TRAIN_FRAMES || held_out.is_empty() {
        let hint = if every < 2 {
            format!("held_out_every is {every}, so no frame is held out; set it to 2 or more (5 is the default)")
        } else {
            "capture more frames".to_string()
        };
        return Err(FitError::new(
            FitErrorKind::TooFewFrames,
            format!(
                "capture set has {} frames, {} for training and {} held out; a fit needs at least \
                 {MIN_TRAIN_FRAMES} training frames and 1 held-out frame: {hint}",
                capture.frames.len(),
                train.len(),
                held_out.len()
            ),
        ));
    }
    Ok((train, held_out))
}

fn gaze_of(frame: &CaptureFrame) -> Gaze {
    let mut g = [0.0; GAZE_LEN];
    g.copy_from_slice(&frame.g[..GAZE_LEN]);
    Gaze(g)
}

/// The aperture model over the training frames that are not blinks.
fn fit_aperture(train: &[&CaptureFrame], progress: &mut FitProgress<'_, '_>) -> Result<ApertureModel, FitError> {
    progress.at(FitStage::Aperture, 0.0)?;
    let open = open_frames(train)?;
    // Column 2 of a(g) is the constant 1: the regression's intercept takes its place.
    const VARYING: [usize; APERTURE_INPUTS - 1] = [0, 1, 3, 4, 5, 6, 7, 8];
    let mut eyes = [Matrix::zeros(2, APERTURE_INPUTS), Matrix::zeros(2, APERTURE_INPUTS)];
    let ones = DVector::repeat(open.len(), 1.0);
    for eye in Eye::BOTH {
        let inputs: Vec<[f32; APERTURE_INPUTS]> = open.iter().map(|g| aperture_inputs(g, eye)).collect();
        let x = DMatrix::from_fn(open.len(), VARYING.len(), |i, j| inputs[i][VARYING[j]] as f64);
        let targets = [Gaze::upper_aperture_idx(eye), Gaze::lower_aperture_idx(eye)];
        let y = DMatrix::from_fn(open.len(), 2, |i, j| open[i].0[targets[j]] as f64);
        let e = eye.idx() as f32;
        let fit = progress.ridge(
            FitStage::Aperture,
            (e / 2.0, (e + 1.0) / 2.0),
            (&x, &y, &ones),
            Penalty::Fixed(APERTURE_RIDGE),
        )?;
        check_finite(&fit, "aperture")?;
        let a = &mut eyes[eye.idx()];
        for r in 0..2 {
            for (j, &c) in VARYING.iter().enumerate() {
                a.set(r, c, fit.coef[(j, r)] as f32);
            }
            a.set(r, 2, fit.intercept[r] as f32);
        }
    }
    progress.at(FitStage::Aperture, 1.0)?;
    Ok(ApertureModel { eyes })
}

fn check_finite(fit: &RidgeFit, what: &str) -> Result<(), FitError> {
    if fit.coef.iter().chain(fit.intercept.iter()).all(|v| v.is_finite() && v.abs() < f32::MAX as f64) {
        Ok(())
    } else {
        Err(FitError::new(
            FitErrorKind::Degenerate,
            format!("the {what} regression gave non-finite coefficients; check the capture for extreme values"),
        ))
    }
}

fn to_f32(v: &DVector<f64>) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

/// The model matrix (outputs x inputs) of a ridge fit's `coef` (inputs x outputs).
fn transposed(coef: &DMatrix<f64>) -> Matrix {
    Matrix::from_fn(coef.ncols(), coef.nrows(), |r, c| coef[(c, r)] as f32)
}

fn to_dmatrix(m: &Matrix) -> DMatrix<f64> {
    DMatrix::from_iterator(m.n_rows(), m.n_cols(), m.data.iter().map(|&v| v as f64))
}

fn to_dvector(v: &[f32]) -> DVector<f64> {
    DVector::from_iterator(v.len(), v.iter().map(|&x| x as f64))
}

/// mm per unit of u at each skin vertex's rest position.
fn vertex_scales(capture: &CaptureSet) -> Vec<f32> {
    capture.skin.rest_x_mm.chunks_exact(3).map(|p| capture.camera.mm_per_u_at(Vec3::new(p[0], p[1], p[2]))).collect()
}

/// Singular values (descending) and left singular vectors of `ml S`, with `S S^T = sigma`.
fn principal_directions(ml: &DMatrix<f64>, sigma: &DMatrix<f64>) -> (DVector<f64>, DMatrix<f64>) {
    let eig = SymmetricEigen::new(sigma.clone());
    let mut s = eig.eigenvectors;
    for (mut col, d) in s.column_iter_mut().zip(eig.eigenvalues.iter()) {
        col.scale_mut(d.max(0.0).sqrt());
    }
    let svd = SVD::new(ml * s, true, false);
    let u = svd.u.unwrap_or_else(|| DMatrix::zeros(ml.nrows(), 0));
    (svd.singular_values, u)
}

/// Cumulative explained-variance fractions; all 1 when there is no variance to explain.
fn cumulative(singular: &DVector<f64>) -> Vec<f64> {
    let total: f64 = singular.iter().map(|s| s * s).sum();
    let mut acc = 0.0;
    singular
        .iter()
        .map(|s| {
            acc += s * s;
            if total > 0.0 && total.is_finite() { (acc / total).min(1.0) } else { 1.0 }
        })
        .collect()
}

/// The PCA reduction of `M L` (paper eq. 4) under the training distribution of g (rows of `g`).
fn reduce(
    g: &DMatrix<f64>,
    lids: &LidShapeModel,
    skin: &SkinMotionModel,
    config: &FitConfig,
    mm_per_u: f64,
    progress: &mut FitProgress<'_, '_>,
) -> Result<(ReducedModel, PcaReport), FitError> {
    progress.at(FitStage::Pca, 0.0)?;
    // From the stored f32 matrices, so the reduced path is the projection of exactly the full model saved.
    let m = to_dmatrix(&skin.m);
    // L~ = [L; S]: the skin model's input [l; a] as a function of g (S selects the action units).
    let n_l = lids.l.n_rows();
    let l_ext = DMatrix::from_fn(n_l + SKIN_AU_INPUTS, GAZE_LEN, |r, c| {
        if r < n_l {
            lids.l.get(r, c) as f64
        } else if c == AU_OFFSET + r - n_l {
            1.0
        } else {
            0.0
        }
    });
    let l0_ext = DVector::from_fn(n_l + SKIN_AU_INPUTS, |r, _| if r < n_l { lids.l0[r] as f64 } else { 0.0 });
    let ml = &m * l_ext;
    let n = g.nrows().max(1) as f64;
    let g_mean = DVector::from_iterator(GAZE_LEN, g.column_iter().map(|c| c.sum() / n));
    let mut gc = g.clone();
    for (mut col, mean) in gc.column_iter_mut().zip(g_mean.iter()) {
        col.add_scalar_mut(-mean);
    }
    let sigma = gc.tr_mul(&gc) / n;
    let (singular, u) = principal_directions(&ml, &sigma);
    let cum = cumulative(&singular);
    progress.at(FitStage::Pca, 0.5)?;

    let cap = config.max_components.clamp(1, GAZE_LEN).min(singular.len()).max(1);
    let k = cum.iter().position(|&c| c >= config.variance_threshold).map_or(cap, |i| (i + 1).min(cap));
    let u_k = u.columns(0, k).into_owned();
    let w = u_k.tr_mul(&ml);
    let drift = &ml * &g_mean;
    let u0 = to_dvector(&skin.u_c) + &m * l0_ext + &drift - &u_k * u_k.tr_mul(&drift);

    let n_v = (ml.nrows() / 2).max(1) as f64;
    let tail: f64 = singular.iter().skip(k).map(|s| s * s).sum();
    let mut restricted = sigma;
    for i in 0..GAZE_LEN {
        for j in 0..GAZE_LEN {
            if i >= AU_OFFSET || j >= AU_OFFSET {
                restricted[(i, j)] = 0.0;
            }
        }
    }
    let (singular_r, _) = principal_directions(&ml, &restricted);
    let cum_r = cumulative(&singular_r);
    let at_4 = cum_r.get(3).or(cum_r.last()).copied().unwrap_or(1.0);
    let report = PcaReport {
        n_components: k as u32,
        variance_threshold: config.variance_threshold as f32,
        cumulative_explained_variance: cum.iter().map(|&c| c as f32).collect(),
        truncation_rms_mm: ((tail / n_v).sqrt() * mm_per_u) as f32,
        gaze_aperture_only_explained_at_4: at_4 as f32,
    };
    let reduced = ReducedModel {
        u0: to_f32(&u0),
        u: Matrix::from_fn(u_k.nrows(), k, |r, c| u_k[(r, c)] as f32),
        w: Matrix::from_fn(k, GAZE_LEN, |r, c| w[(r, c)] as f32),
    };
    progress.at(FitStage::Pca, 1.0)?;
    Ok((reduced, report))
}

/// Root mean square and maximum of per-point distances.
#[derive(Default)]
struct ErrorAcc {
    sum_sq: f64,
    count: usize,
    max: f64,
}

impl ErrorAcc {
    fn add(&mut self, d: f64) {
        self.sum_sq += d * d;
        self.count += 1;
        self.max = self.max.max(d);
    }

    /// Distances between 2D points of interleaved `pred` and `meas`, scaled by `scale(point)`.
    fn add_points(&mut self, pred: &[f32], meas: &[f32], scale: impl Fn(usize) -> f64) {
        for (i, (p, m)) in pred.chunks_exact(2).zip(meas.chunks_exact(2)).enumerate() {
            let (dx, dy) = ((p[0] - m[0]) as f64, (p[1] - m[1]) as f64);
            self.add((dx * dx + dy * dy).sqrt() * scale(i));
        }
    }

    fn stat(&self) -> ErrorStat {
        if self.count == 0 {
            return ErrorStat::default();
        }
        ErrorStat { rms_mm: (self.sum_sq / self.count as f64).sqrt() as f32, max_mm: self.max as f32 }
    }
}

/// The held-out errors of every model (the counts and weights of the report are filled in by the caller).
fn measure(
    model: &SubjectModel,
    held_out: &[&CaptureFrame],
    scales: &[f32],
    mm_per_u: f64,
    progress: &mut FitProgress<'_, '_>,
) -> Result<FitReport, FitError> {
    progress.at(FitStage::Report, 0.0)?;
    let reduced = model.reduced_evaluator();
    let Some(full) = model.full_evaluator() else {
        return Err(FitError::new(FitErrorKind::Degenerate, "fitted model lost its full part".to_string()));
    };
    let (mut aperture, mut lid_shape, mut skin_motion, mut full_path, mut reduced_path) =
        (ErrorAcc::default(), ErrorAcc::default(), ErrorAcc::default(), ErrorAcc::default(), ErrorAcc::default());
    let mut l = vec![0.0; full.n_skin_inputs()];
    let mut measured = vec![0.0; full.n_skin_inputs()];
    let mut u = vec![0.0; full.n_u()];
    let mut e = vec![0.0; reduced.n_components()];
    let kinds = [FrameKind::Gaze, FrameKind::Blink, FrameKind::Pose];
    let mut by_kind: Vec<(usize, ErrorAcc)> = kinds.iter().map(|_| (0, ErrorAcc::default())).collect();
    let skin_scale = |i: usize| scales.get(i).copied().unwrap_or(1.0) as f64;
    // The evaluators were built from this model, so every buffer length below is right.
    let len_ok = |r: Result<(), gazeskin_shared::BufferLenError>| {
        r.map_err(|e| FitError::new(FitErrorKind::Degenerate, format!("fitted model has inconsistent shapes: {e}")))
    };
    for (i, frame) in held_out.iter().enumerate() {
        let g = gaze_of(frame);
        if frame.kind != FrameKind::Blink {
            for eye in Eye::BOTH {
                let (upper, lower) = model.aperture.apertures_mm(&g, eye, 1.0);
                aperture.add((upper - g.upper_aperture_mm(eye)).abs() as f64);
                aperture.add((lower - g.lower_aperture_mm(eye)).abs() as f64);
            }
        }
        len_ok(full.lids_into(&g, &mut l))?;
        lid_shape.add_points(&l[..full.n_l()], &frame.lids, |_| mm_per_u);
        len_ok(full.positions_from_lids_into(&l, &mut u))?;
        full_path.add_points(&u, &frame.skin_u, skin_scale);
        let n_l = frame.lids.len();
        measured[..n_l].copy_from_slice(&frame.lids);
        measured[n_l..].copy_from_slice(&g.action_units());
        len_ok(full.positions_from_lids_into(&measured, &mut u))?;
        skin_motion.add_points(&u, &frame.skin_u, skin_scale);
        len_ok(reduced.positions_into(&g, &mut e, &mut u))?;
        reduced_path.add_points(&u, &frame.skin_u, skin_scale);
        if let Some(k) = kinds.iter().position(|k| *k == frame.kind) {
            by_kind[k].0 += 1;
            by_kind[k].1.add_points(&u, &frame.skin_u, skin_scale);
        }
        progress.at(FitStage::Report, i as f32 / held_out.len() as f32)?;
    }
    Ok(FitReport {
        aperture: aperture.stat(),
        lid_shape: lid_shape.stat(),
        skin_motion: skin_motion.stat(),
        full_path: full_path.stat(),
        reduced_path: reduced_path.stat(),
        reduced_path_by_kind: kinds
            .iter()
            .zip(&by_kind)
            .filter(|(_, (n, _))| *n > 0)
            .map(|(kind, (n, acc))| KindError {
                kind: format!("{kind:?}"),
                n_frames: *n as u32,
                reduced_path: acc.stat(),
            })
            .collect(),
        ..FitReport::default()
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::capture::{CAPTURE_FORMAT_VERSION, CAPTURE_MAGIC};
    use gazeskin_shared::gaze::GAZE_LAYOUT_VERSION;
    use gazeskin_shared::synthetic::{self, hash_unit};

    /// What the synthetic frames look like.
    #[derive(Clone, Copy)]
    struct Spec {
        n_vertices: usize,
        n_control_points: usize,
        n_frames: usize,
        seed: u64,
        /// Rank of L (16 = full).
        lid_rank: usize,
        /// Column j of L is scaled by `lid_decay^j`, so the spectrum of `M L` falls off.
        lid_decay: f64,
        /// Standard deviation (mm) of the lid motion that g does not explain (keeps the lids full rank).
        lid_perturbation_mm: f64,
        /// Standard deviation (mm, per coordinate) of tracking noise added to the skin.
        skin_noise_mm: f64,
        /// Whether the frames vary the action units (else they are all 0).
        action_units: bool,
    }

    const SPEC: Spec = Spec {
        n_vertices: 60,
        n_control_points: 4,
        n_frames: 200,
        seed: 1,
        lid_rank: GAZE_LEN,
        lid_decay: 1.0,
        lid_perturbation_mm: 0.5,
        skin_noise_mm: 0.0,
        action_units: true,
    };

    /// The linear models the frames are generated from, in f64.
    struct Truth {
        a: [DMatrix<f64>; 2],
        l0: DVector<f64>,
        l: DMatrix<f64>,
        u_c: DVector<f64>,
        m: DMatrix<f64>,
    }

    /// Approximately standard normal: the sum of four uniforms on [-1, 1) (variance 4/3), rescaled.
    fn normal(seed: u64, i: u64) -> f64 {
        let s: f64 = (0..4).map(|k| hash_unit(seed, 4 * i + k) as f64).sum();
        s * (3.0f64 / 4.0).sqrt()
    }

    fn truth(spec: &Spec, rest_u: &[f32]) -> Truth {
        let s = spec.seed;
        let h = |salt: u64, i: usize| hash_unit(s.wrapping_mul(1000) + salt, i as u64) as f64;
        let a = [0, 1].map(|e| {
            DMatrix::from_fn(2, APERTURE_INPUTS, |r, c| match c {
                // Constant column: about 9 mm upper, 3 mm lower aperture.
                2 => [9.0, 3.0][r] + h(10 + e, r),
                _ => 3.0 * h(20 + e, r * APERTURE_INPUTS + c),
            })
        });
        let n_l = 8 * spec.n_control_points;
        let decay = |j: usize| spec.lid_decay.powi(j as i32);
        // Each eye's lids depend on its own angles and apertures and on the action units (`lid_inputs`), as
        // the fit assumes: L is block structured. Of a rank below full, the left eye's block gets the larger half.
        let r = spec.lid_rank;
        let per_eye = n_l / 2;
        let mut l = DMatrix::zeros(n_l, GAZE_LEN);
        for eye in Eye::BOTH {
            let own = lid_inputs(eye);
            let mask = DMatrix::from_fn(1, GAZE_LEN, |_, j| if own.contains(&j) { decay(j) } else { 0.0 });
            let salt = 40 * eye.idx() as u64;
            let block = if r >= GAZE_LEN {
                // A tall random matrix: its smallest singular value is far from 0.
                DMatrix::from_fn(per_eye, GAZE_LEN, |i, j| h(30 + salt, i * GAZE_LEN + j) * mask[(0, j)])
            } else {
                let r_e = if eye == Eye::Left { r.div_ceil(2) } else { r / 2 };
                let p = DMatrix::from_fn(per_eye, r_e, |i, j| h(30 + salt, i * r_e + j));
                let q = DMatrix::from_fn(r_e, GAZE_LEN, |i, j| h(31 + salt, i * GAZE_LEN + j) * mask[(0, j)]);
                p * q / (r_e.max(1) as f64).sqrt()
            };
            l.rows_mut(eye.idx() * per_eye, per_eye).copy_from(&block);
        }
        let l0 = DVector::from_fn(n_l, |i, _| 10.0 * h(32, i));
        let n_u = rest_u.len();
        let u_c = DVector::from_fn(n_u, |i, _| rest_u[i] as f64 + h(33, i));
        let n_in = n_l + SKIN_AU_INPUTS;
        let m = DMatrix::from_fn(n_u, n_in, |i, j| 0.2 * h(34, i * n_in + j));
        Truth { a, l0, l, u_c, m }
    }

    /// A capture set of frames generated from `truth`: apertures exactly `A a(g)` (scaled by closing
    /// factors in blinks), lids `l0 + L g` plus a perturbation that is orthogonal to `[1, g]` within every
    /// cross-validation fold of the training frames (so it leaves the lid fit exact while giving the skin
    /// fit full-rank lids), skin `u_c + M l` plus noise.
    fn capture(spec: &Spec) -> (CaptureSet, Truth) {
        let geometry = synthetic::model(spec.n_vertices, 4, spec.n_control_points, spec.seed);
        let full = geometry.full.clone().unwrap();
        let t = truth(spec, &geometry.skin.rest_u);
        let s = spec.seed.wrapping_mul(1000);
        let n_l = t.l0.len();
        let mut gazes = Vec::new();
        let mut kinds = Vec::new();
        for i in 0..spec.n_frames {
            let h = |salt: u64, j: usize| hash_unit(s + salt, (i * GAZE_LEN + j) as u64);
            let kind = match i % 7 {
                3 => FrameKind::Blink,
                5 => FrameKind::Pose,
                _ => FrameKind::Gaze,
            };
            let mut g = Gaze::ZERO;
            for eye in Eye::BOTH {
                let e = eye.idx() * 5;
                g.set_fick_radians(eye, 0.4 * h(40, e), 0.3 * h(40, e + 1), 0.2 * h(40, e + 2));
            }
            if spec.action_units {
                for j in AU_OFFSET..GAZE_LEN {
                    g.0[j] = 0.5 + 0.5 * h(41, j);
                }
            }
            for eye in Eye::BOTH {
                // Blinks close each lid by its own factor in [0, 1), so all four apertures vary independently.
                let closing = |lid: usize| {
                    if kind == FrameKind::Blink { 0.5 + 0.5 * h(42, 2 * eye.idx() + lid) as f64 } else { 1.0 }
                };
                let a = aperture_inputs(&g, eye);
                let a = DVector::from_iterator(APERTURE_INPUTS, a.iter().map(|&v| v as f64));
                let ap = &t.a[eye.idx()] * a;
                g.set_apertures_mm(eye, (ap[0] * closing(0)) as f32, (ap[1] * closing(1)) as f32);
            }
            gazes.push(g);
            kinds.push(kind);
        }
        // Perturbation, orthogonalized against [1, g] within each fold of the training frames.
        let mut pert = DMatrix::from_fn(spec.n_frames, n_l, |i, j| {
            spec.lid_perturbation_mm * normal(s + 50, (i * n_l + j) as u64)
        });
        let train: Vec<usize> = (0..spec.n_frames).filter(|i| i % 5 != 2).collect();
        for fold in 0..CV_FOLDS {
            let rows: Vec<usize> = train.iter().copied().skip(fold).step_by(CV_FOLDS).collect();
            let d =
                DMatrix::from_fn(
                    rows.len(),
                    GAZE_LEN + 1,
                    |r, c| {
                        if c == 0 { 1.0 } else { gazes[rows[r]].0[c - 1] as f64 }
                    },
                );
            let qr = d.qr();
            let q = qr.q();
            let e = pert.select_rows(&rows);
            let e_perp = &e - &q * q.tr_mul(&e);
            for (r, &row) in rows.iter().enumerate() {
                pert.set_row(row, &e_perp.row(r));
            }
        }
        let mut frames = Vec::new();
        for (i, (g, kind)) in gazes.iter().zip(kinds).enumerate() {
            let gv = DVector::from_iterator(GAZE_LEN, g.0.iter().map(|&v| v as f64));
            let l = &t.l0 + &t.l * gv + pert.row(i).transpose();
            let lids: Vec<f32> = l.iter().map(|&v| v as f32).collect();
            let mut skin_in = lids.clone();
            skin_in.extend(g.action_units());
            let u = &t.u_c + &t.m * to_dvector(&skin_in);
            let skin_u = u
                .iter()
                .enumerate()
                .map(|(j, &v)| (v + spec.skin_noise_mm * normal(s + 60, (i * u.len() + j) as u64)) as f32)
                .collect();
            frames.push(CaptureFrame { kind, g: g.0.to_vec(), lids, skin_u });
        }
        let set = CaptureSet {
            magic: CAPTURE_MAGIC.to_string(),
            format_version: CAPTURE_FORMAT_VERSION,
            subject: "synthetic".to_string(),
            gaze_layout_version: GAZE_LAYOUT_VERSION,
            camera: geometry.camera,
            skull: full.skull,
            eyes: geometry.eyes,
            lid_skin_thickness_mm: geometry.lid_skin_thickness_mm,
            skin: geometry.skin,
            n_control_points: spec.n_control_points as u32,
            tracking_noise_mm: spec.skin_noise_mm as f32,
            frames,
        };
        (set, t)
    }

    /// Largest |stored - true| over all entries, relative to the largest |true|.
    fn rel_err(stored: &[f32], truth: &[f64]) -> f64 {
        assert_eq!(stored.len(), truth.len());
        let scale = truth.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        stored.iter().zip(truth).map(|(s, t)| (*s as f64 - t).abs()).fold(0.0, f64::max) / scale
    }

    fn config(ridge: Ridge) -> FitConfig {
        FitConfig { ridge, ..FitConfig::default() }
    }

    /// Asserts that the fitted matrices match the truth, relative to each matrix's largest entry.
    ///
    /// Tolerances: M is the least determined. Its targets are f32 coordinates up to about 55 (rounding error
    /// about 1e-6) and its weakest input direction is the 0.5 mm lid perturbation over 160 frames, so each
    /// entry is off by about 1e-6 / (0.5 * sqrt(160)) = 2e-7, up to 4 times that over its 3840 entries:
    /// 1e-6 absolute, 5e-6 relative to its largest entry (0.2). 3e-5 leaves a factor of 6 for that and is
    /// ample for L, l0 and u_c (f32 inputs, f32 storage: 6e-8 each). A carries the aperture fit's fixed
    /// ridge of 1e-6 on standardized inputs, a relative bias of about 1e-6 / (smallest eigenvalue of the
    /// inputs' correlation, about 0.3); 3e-5 covers that tenfold.
    fn check_recovery(model: &SubjectModel, t: &Truth) -> [f64; 5] {
        let (tol, tol_aperture) = (3e-5, 3e-5);
        let full = model.full.as_ref().unwrap();
        let errs = [
            rel_err(&model.aperture.eyes[0].data, t.a[0].as_slice())
                .max(rel_err(&model.aperture.eyes[1].data, t.a[1].as_slice())),
            rel_err(&full.lids.l.data, t.l.as_slice()),
            rel_err(&full.lids.l0, t.l0.as_slice()),
            rel_err(&full.skin_motion.m.data, t.m.as_slice()),
            rel_err(&full.skin_motion.u_c, t.u_c.as_slice()),
        ];
        eprintln!("relative errors A, L, l0, M, u_c: {errs:?}");
        assert!(errs[0] < tol_aperture, "A: {}", errs[0]);
        for (name, e) in ["L", "l0", "M", "u_c"].iter().zip(&errs[1..]) {
            assert!(*e < tol, "{name}: {e}");
        }
        errs
    }

    #[test]
    fn recovers_known_linear_models_from_noise_free_frames() {
        let (set, t) = capture(&SPEC);
        let model = fit(&set, &config(Ridge::Fixed(1e-12))).unwrap();
        check_recovery(&model, &t);
        let r = &model.report;
        assert_eq!((r.n_train_frames, r.n_held_out_frames), (160, 40));
        assert_eq!((r.ridge_lambda_lids, r.ridge_lambda_skin), (1e-12, 1e-12));
        // The held-out skin error of the skin model alone is f32 rounding of coordinates up to 50 (4e-6).
        assert!(r.skin_motion.rms_mm < 1e-4, "{:?}", r.skin_motion);
        // Apertures are about 10 mm; f32 rounding and the 1e-5 recovery above.
        assert!(r.aperture.max_mm < 1e-3, "{:?}", r.aperture);
        // Held-out lids carry the perturbation g does not explain: sqrt(2) * 0.5 mm per control point.
        assert!((r.lid_shape.rms_mm / (0.5 * 2f32.sqrt()) - 1.0).abs() < 0.1, "{:?}", r.lid_shape);

        let auto = fit(&set, &config(Ridge::Auto)).unwrap();
        // Noise-free data: any shrinkage only adds bias, so cross-validation must pick the smallest weight.
        assert_eq!(auto.report.ridge_lambda_lids, RIDGE_GRID[0] as f32);
        assert_eq!(auto.report.ridge_lambda_skin, RIDGE_GRID[0] as f32);
        // The same tolerances: a weight of 1e-8 adds a relative bias of only about 1e-8 / 0.3.
        check_recovery(&auto, &t);
    }

    /// Gaze vectors spread wider than the training frames', for comparing paths.
    fn sample_gaze(seed: u64) -> Gaze {
        let mut g = Gaze::ZERO;
        for (j, v) in g.0.iter_mut().enumerate() {
            let h = hash_unit(seed, j as u64);
            *v = match j % 5 {
                _ if j >= AU_OFFSET => 0.5 + 0.5 * h,
                3 | 4 => 8.0 * h,
                _ => 0.6 * h,
            };
        }
        g
    }

    /// Largest |reduced - full| over the positions of many gaze vectors.
    fn max_path_difference(model: &SubjectModel) -> f32 {
        let (reduced, full) = (model.reduced_evaluator(), model.full_evaluator().unwrap());
        let mut worst = 0.0f32;
        for s in 0..50 {
            let g = sample_gaze(900 + s);
            let (r, f) = (reduced.positions(&g), full.positions(&g));
            worst = r.iter().zip(&f).map(|(a, b)| (a - b).abs()).fold(worst, f32::max);
        }
        worst
    }

    #[test]
    fn reduced_path_reproduces_full_path_when_every_component_is_kept() {
        let (set, _) = capture(&SPEC);
        let cfg = FitConfig { variance_threshold: 1.0 - 1e-9, ..config(Ridge::Fixed(1e-12)) };
        let model = fit(&set, &cfg).unwrap();
        // L and M have full rank and g varies in all 16 entries, so M L has rank 16.
        assert_eq!(model.reduced.n_components(), 16);
        let pca = &model.report.pca;
        assert_eq!(pca.cumulative_explained_variance.len(), 16);
        // 1e-6: the fractions are f64 sums rounded to f32.
        assert!((pca.cumulative_explained_variance[15] - 1.0).abs() < 1e-6);
        assert!(pca.cumulative_explained_variance.windows(2).all(|w| w[0] <= w[1]));
        assert!(pca.truncation_rms_mm < 1e-5, "{}", pca.truncation_rms_mm);
        // 2e-4 mm: both paths sum 16 to 32 f32 terms of up to about 30 into coordinates of about 50, each
        // rounding at about 4e-6.
        let d = max_path_difference(&model);
        assert!(d < 2e-4, "{d}");
    }

    #[test]
    fn rank_deficient_lid_model_gives_as_many_components_as_its_rank() {
        // L of rank 5 and no action units: M L g spans 5 directions of u.
        let spec = Spec { lid_rank: 5, action_units: false, seed: 2, ..SPEC };
        let (set, _) = capture(&spec);
        let cfg = FitConfig { variance_threshold: 1.0 - 1e-9, ..config(Ridge::Fixed(1e-12)) };
        let model = fit(&set, &cfg).unwrap();
        assert_eq!(model.reduced.n_components(), 5);
        // 2e-4 mm as in the full-rank case.
        let d = max_path_difference(&model);
        assert!(d < 2e-4, "{d}");
        let pca = &model.report.pca;
        // With the action units constant, restricting Sigma_g to gaze and aperture changes nothing.
        assert_eq!(pca.gaze_aperture_only_explained_at_4, pca.cumulative_explained_variance[3]);
        // 1e-6: f32 rounding of the fraction; rank 5 leaves nothing after 5 components.
        assert!((pca.cumulative_explained_variance[4] - 1.0).abs() < 1e-6);
    }

    #[test]
    fn reported_truncation_error_matches_the_reduced_path() {
        // L's columns fall off by half each, so a few components explain 90 percent.
        let spec = Spec { lid_decay: 0.5, seed: 3, ..SPEC };
        let (set, _) = capture(&spec);
        let cfg = FitConfig { variance_threshold: 0.9, ..config(Ridge::Auto) };
        let model = fit(&set, &cfg).unwrap();
        let pca = &model.report.pca;
        let k = model.reduced.n_components();
        assert!((2..16).contains(&k), "k = {k}");
        assert_eq!(pca.n_components as usize, k);
        assert!(pca.cumulative_explained_variance[k - 1] >= 0.9 && pca.cumulative_explained_variance[k - 2] < 0.9);
        let (reduced, full) = (model.reduced_evaluator(), model.full_evaluator().unwrap());
        let rms = |frames: &mut dyn Iterator<Item = &CaptureFrame>| {
            let (mut sum, mut count) = (0.0f64, 0usize);
            for f in frames {
                let g = gaze_of(f);
                let (r, u) = (reduced.positions(&g), full.positions(&g));
                sum += r.iter().zip(&u).map(|(a, b)| ((a - b) as f64).powi(2)).sum::<f64>();
                count += set.n_vertices();
            }
            // The synthetic camera faces the head with the skin in the plane z = 0: 1 mm per unit of u.
            (sum / count as f64).sqrt() as f32
        };
        let train = rms(&mut set.frames.iter().enumerate().filter(|(i, _)| i % 5 != 2).map(|(_, f)| f));
        let held = rms(&mut set.frames.iter().skip(2).step_by(5));
        eprintln!("truncation reported {} mm, training {train} mm, held out {held} mm", pca.truncation_rms_mm);
        // Over the training frames the two are the same number (Sigma_g is their covariance); 2 percent
        // allows for f32 evaluation and the camera's finite-difference mm-per-u scale.
        assert!((train / pca.truncation_rms_mm - 1.0).abs() < 0.02);
        // 40 held-out frames estimate the same expectation with a sampling error of roughly 1 / sqrt(40) of
        // the squared error per dimension of the tail; a factor of 1.5 is several of those.
        assert!(held / pca.truncation_rms_mm < 1.5 && pca.truncation_rms_mm / held < 1.5);
    }

    #[test]
    fn held_out_skin_error_matches_the_tracking_noise() {
        let sigma = 0.05;
        let spec = Spec { n_vertices: 100, n_frames: 500, skin_noise_mm: sigma, seed: 4, ..SPEC };
        let (set, _) = capture(&spec);
        let model = fit(&set, &config(Ridge::Auto)).unwrap();
        let r = &model.report;
        assert_eq!((r.n_train_frames, r.n_held_out_frames), (400, 100));
        assert_eq!(r.declared_tracking_noise_mm, sigma as f32);
        // Independent noise of sigma per coordinate is sigma * sqrt(2) per 2D point. The fit adds its own
        // estimation error: about a factor sqrt(1 + 33 / 366) = 1.045 for 33 coefficients per coordinate
        // fitted to 400 frames, a little more because the held-out lids vary more than the training lids
        // (whose perturbation lost its part along [1, g]), so about 1.05. 100 frames of 100 points estimate
        // the RMS to about 0.4 percent. So: at most 3 percent below (about 8 of those sampling errors) and at
        // most 10 percent above.
        let expect = (sigma * 2f64.sqrt()) as f32;
        let ratio = r.skin_motion.rms_mm / expect;
        eprintln!("skin motion rms {} mm, ratio {ratio}, lambda {}", r.skin_motion.rms_mm, r.ridge_lambda_skin);
        assert!((0.97..1.10).contains(&ratio), "{ratio}");
        assert!(r.skin_motion.max_mm > r.skin_motion.rms_mm);
        // The full and reduced paths also carry the lid motion g does not explain, so they can only be worse.
        assert!(r.full_path.rms_mm > r.skin_motion.rms_mm && r.reduced_path.rms_mm >= r.full_path.rms_mm * 0.99);
    }

    fn stages_of(
        set: &CaptureSet,
        mut stop: impl FnMut(FitStage, usize) -> bool,
    ) -> (Vec<(FitStage, f32)>, Result<SubjectModel, FitError>) {
        let mut calls = Vec::new();
        let stop_now = std::cell::Cell::new(false);
        let result = {
            let mut report = |name: &str, fraction: f32| {
                let stage = FitStage::ALL.into_iter().find(|s| s.name() == name).expect("a fit stage's name");
                calls.push((stage, fraction));
                let n = calls.iter().filter(|(s, _)| *s == stage).count();
                stop_now.set(stop(stage, n));
            };
            let cancel = || stop_now.get();
            fit_with_progress(set, &FitConfig::default(), &mut Progress::new(&mut report, &cancel))
        };
        (calls, result)
    }

    /// Regression: a capture declaring 1e9 skin vertices (and no frames, about 100 KB on the wire) made
    /// `validate` allocate a geometry shell sized by the declaration (about 1.26 TB) before checking it, and the
    /// allocation failure aborted the server.
    #[test]
    fn a_declared_vertex_count_beyond_the_limit_is_refused_before_anything_is_allocated() {
        let (mut set, _) = capture(&SPEC);
        set.skin.n_vertices = 1_000_000_000;
        set.frames.clear();
        let e = set.validate().unwrap_err();
        assert_eq!(e.kind, crate::capture::CaptureErrorKind::OutOfRange);
        assert!(e.message.contains("1000000000") && e.message.contains("skin vertices"), "{e}");
    }

    #[test]
    fn progress_visits_every_stage_in_order_and_can_cancel() {
        let (set, _) = capture(&SPEC);
        let (calls, result) = stages_of(&set, |_, _| false);
        assert!(result.is_ok());
        let order = FitStage::ALL;
        let idx = |s: FitStage| order.iter().position(|o| *o == s).unwrap();
        assert!(calls.windows(2).all(|w| idx(w[0].0) <= idx(w[1].0)), "{calls:?}");
        assert!(calls.iter().all(|(_, f)| (0.0..=1.0).contains(f)));
        for stage in order {
            assert!(calls.iter().any(|(s, _)| *s == stage), "{stage:?} never reported");
        }
        // Cross-validation reports every fold and grid weight.
        let n_lid = calls.iter().filter(|(s, _)| *s == FitStage::LidShape).count();
        assert!(n_lid >= CV_FOLDS * RIDGE_GRID.len(), "{n_lid}");

        let (_, result) = stages_of(&set, |stage, _| stage == FitStage::SkinMotion);
        let err = result.unwrap_err();
        assert_eq!(err.kind, FitErrorKind::Cancelled);
        assert!(err.to_string().contains("skin motion fit"), "{err}");
        // Inside the cross-validation loop of the lid fit (its 10th report).
        let (calls, result) = stages_of(&set, |stage, n| stage == FitStage::LidShape && n == 10);
        assert_eq!(result.unwrap_err().kind, FitErrorKind::Cancelled);
        assert_eq!(calls.last().unwrap().0, FitStage::LidShape);
    }

    #[test]
    fn too_few_frames_is_an_error_that_counts_them() {
        // 24 frames hold out 2, 7, 12, 17 and 22, leaving 19 for training, one short of 20.
        let (set, _) = capture(&Spec { n_frames: 24, ..SPEC });
        let err = fit(&set, &FitConfig::default()).unwrap_err();
        assert_eq!(err.kind, FitErrorKind::TooFewFrames);
        assert!(err.message.contains("24 frames, 19 for training and 5 held out"), "{err}");
        assert!(err.message.contains("at least 20 training frames"), "{err}");
        // With 25 frames the fit goes through.
        let (set, _) = capture(&Spec { n_frames: 25, ..SPEC });
        assert!(fit(&set, &FitConfig::default()).is_ok());

        let (set, _) = capture(&SPEC);
        let err = fit(&set, &FitConfig { held_out_every: 1, ..FitConfig::default() }).unwrap_err();
        assert_eq!(err.kind, FitErrorKind::TooFewFrames);
        assert!(err.message.contains("held_out_every is 1"), "{err}");
    }

    #[test]
    fn invalid_capture_and_config_are_errors() {
        let (mut set, _) = capture(&SPEC);
        set.frames[7].skin_u[3] = f32::NAN;
        let err = fit(&set, &FitConfig::default()).unwrap_err();
        assert_eq!(err.kind, FitErrorKind::InvalidCapture);
        assert!(err.message.contains("frame 7"), "{err}");

        let (set, _) = capture(&SPEC);
        for cfg in [
            FitConfig { variance_threshold: 0.0, ..FitConfig::default() },
            FitConfig { variance_threshold: f64::NAN, ..FitConfig::default() },
            FitConfig { ridge: Ridge::Fixed(-1.0), ..FitConfig::default() },
        ] {
            let err = fit(&set, &cfg).unwrap_err();
            assert_eq!(err.kind, FitErrorKind::InvalidConfig, "{cfg:?}");
        }
    }
}
