//! Similarity transforms between point sets (Umeyama 1991).

use glam::{Mat3, Mat4, Vec3};

/// Least-squares similarity `q = s R p + t` (Umeyama 1991) from point pairs; `None` when degenerate.
pub fn similarity(from: &[Vec3], to: &[Vec3]) -> Option<Mat4> {
    if from.len() != to.len() || from.len() < 3 {
        return None;
    }
    let n = from.len() as f64;
    let mean = |v: &[Vec3]| v.iter().fold(nalgebra::Vector3::<f64>::zeros(), |a, p| a + to_na(*p)) / n;
    let (mp, mq) = (mean(from), mean(to));
    let mut cov = nalgebra::Matrix3::<f64>::zeros();
    let mut var_p = 0.0;
    for (p, q) in from.iter().zip(to) {
        let (dp, dq) = (to_na(*p) - mp, to_na(*q) - mq);
        cov += dq * dp.transpose();
        var_p += dp.norm_squared();
    }
    cov /= n;
    var_p /= n;
    let svd = cov.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut d = nalgebra::Matrix3::<f64>::identity();
    if (u * vt).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = u * d * vt;
    let s = (svd.singular_values.component_mul(&d.diagonal())).sum() / var_p;
    if !(s.is_finite() && s > 0.0) {
        return None;
    }
    let t = mq - s * r * mp;
    let m = Mat3::from_cols_array(&[
        r[(0, 0)] as f32,
        r[(1, 0)] as f32,
        r[(2, 0)] as f32,
        r[(0, 1)] as f32,
        r[(1, 1)] as f32,
        r[(2, 1)] as f32,
        r[(0, 2)] as f32,
        r[(1, 2)] as f32,
        r[(2, 2)] as f32,
    ]) * s as f32;
    Some(Mat4::from_cols(
        m.x_axis.extend(0.0),
        m.y_axis.extend(0.0),
        m.z_axis.extend(0.0),
        Vec3::new(t[0] as f32, t[1] as f32, t[2] as f32).extend(1.0),
    ))
}

fn to_na(p: Vec3) -> nalgebra::Vector3<f64> {
    nalgebra::Vector3::new(p.x as f64, p.y as f64, p.z as f64)
}
