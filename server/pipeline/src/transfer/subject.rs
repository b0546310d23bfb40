//! What a transfer reads off the subject model: its neutral gaze, eye corners and lid margins.

use glam::{Vec2, Vec3};

use gazeskin_shared::gaze::Gaze;
use gazeskin_shared::model::{Lid, SubjectModel};

use super::{TransferError, TransferErrorKind, err};

/// The neutral gaze of a subject: primary gaze, baseline apertures, no action units.
pub fn neutral_gaze(subject: &SubjectModel) -> Gaze {
    let mut g = Gaze::ZERO;
    subject.aperture.apply(&mut g, [1.0, 1.0]);
    g
}

/// The subject's eye corners in its head frame (left outer, left inner, right inner, right outer): the ends of
/// the upper-lid splines at neutral gaze, snapped to the nearest skin vertex.
pub fn subject_eye_corners(subject: &SubjectModel) -> Result<[Vec3; 4], TransferError> {
    let full = subject.full.as_ref().ok_or_else(|| {
        err(TransferErrorKind::BadSubject, "the subject model has no full part (lids, skull); rebuild the subject")
    })?;
    let g = neutral_gaze(subject);
    let n_l = full.lids.n_lid_coords();
    let mut l = vec![0.0f32; n_l];
    for (r, out) in l.iter_mut().enumerate() {
        *out = full.lids.l0[r] + (0..16).map(|c| full.lids.l.get(r, c) * g.0[c]).sum::<f32>();
    }
    let cps = full.lids.n_control_points as usize;
    let point = |lid: Lid, k: usize| {
        let base = (lid.idx() * cps + k) * 2;
        Vec2::new(l[base], l[base + 1])
    };
    let rest_u = &subject.skin.rest_u;
    let rest_x = &subject.skin.rest_x_mm;
    let nearest = |u: Vec2| -> Vec3 {
        let mut best = (f32::INFINITY, 0usize);
        for i in 0..subject.n_vertices() {
            let d = Vec2::new(rest_u[2 * i], rest_u[2 * i + 1]).distance_squared(u);
            if d < best.0 {
                best = (d, i);
            }
        }
        Vec3::new(rest_x[3 * best.1], rest_x[3 * best.1 + 1], rest_x[3 * best.1 + 2])
    };
    Ok([
        nearest(point(Lid::LeftUpper, cps - 1)),
        nearest(point(Lid::LeftUpper, 0)),
        nearest(point(Lid::RightUpper, 0)),
        nearest(point(Lid::RightUpper, cps - 1)),
    ])
}
/// The subject's four lid margins at neutral gaze (in [`Lid`] order), each as points in the modeling-camera
/// plane from the inner corner (first) to the outer one.
pub fn subject_lid_margins(subject: &SubjectModel) -> Result<[Vec<Vec2>; 4], TransferError> {
    const SAMPLES: usize = 64;
    let full = subject.full.as_ref().ok_or_else(|| {
        err(TransferErrorKind::BadSubject, "the subject model has no full part (lids, skull); rebuild the subject")
    })?;
    let g = neutral_gaze(subject);
    let n_l = full.lids.n_lid_coords();
    let l: Vec<f32> =
        (0..n_l).map(|r| full.lids.l0[r] + (0..16).map(|c| full.lids.l.get(r, c) * g.0[c]).sum::<f32>()).collect();
    let cps = full.lids.n_control_points as usize;
    Ok(Lid::ALL.map(|lid| {
        let ctrl: Vec<Vec2> =
            (0..cps).map(|k| Vec2::new(l[(lid.idx() * cps + k) * 2], l[(lid.idx() * cps + k) * 2 + 1])).collect();
        (0..=SAMPLES).map(|i| gazeskin_shared::spline::evaluate(&ctrl, i as f32 / SAMPLES as f32)).collect()
    }))
}
