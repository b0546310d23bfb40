//! Deterministic synthetic models of any size, for tests and benchmarks (not fitted to anything).
//!
//! The numbers come from a fixed integer hash, so the same arguments give the same model on every platform.

use crate::camera::ModelingCamera;
use crate::gaze::{GAZE_LAYOUT_VERSION, GAZE_LEN};
use crate::globe::GlobeShape;
use crate::matrix::Matrix;
use crate::model::{
    APERTURE_INPUTS, ApertureModel, EyeGeometry, FitReport, FullModel, LidShapeModel, ReducedModel, SkinMesh,
    SkinMotionModel, SubjectModel, TriMesh,
};

/// A value in [-1, 1) from a 64-bit hash of `(seed, i)` (splitmix64).
pub fn hash_unit(seed: u64, i: u64) -> f32 {
    let mut z = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(i.wrapping_mul(0xBF58_476D_1CE4_E5B9));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    ((z >> 40) as f32 / (1u64 << 23) as f32) - 1.0
}

/// A valid model with `n_vertices` skin vertices on a grid, `n_components` principal components (U with
/// orthonormal columns), `n_control_points` per lid, and random small matrices.
pub fn model(n_vertices: usize, n_components: usize, n_control_points: usize, seed: u64) -> SubjectModel {
    let n = n_vertices.max(3);
    let side = (n as f32).sqrt().ceil() as usize;
    let mut rest_u = Vec::with_capacity(2 * n);
    let mut rest_x = Vec::with_capacity(3 * n);
    let mut uv = Vec::with_capacity(2 * n);
    for i in 0..n {
        let (x, y) = ((i % side) as f32, (i / side) as f32);
        let s = 100.0 / side as f32;
        rest_u.extend([x * s - 50.0, y * s - 30.0]);
        rest_x.extend([x * s - 50.0, y * s - 30.0, 0.0]);
        uv.extend([x / side as f32, y / side as f32]);
    }
    let mut triangles = Vec::new();
    for i in 0..n {
        let (x, y) = (i % side, i / side);
        let (r, d, rd) = (i + 1, i + side, i + side + 1);
        if x + 1 < side && rd < n {
            triangles.extend([i as u32, r as u32, rd as u32, i as u32, rd as u32, d as u32]);
        }
        let _ = y;
    }
    let n_u = 2 * n;
    let k = n_components.clamp(1, GAZE_LEN);
    let u = orthonormal_columns(n_u, k, seed);
    let w = Matrix::from_fn(k, GAZE_LEN, |r, c| 3.0 * hash_unit(seed ^ 0x57, (r * GAZE_LEN + c) as u64));
    let u0: Vec<f32> = rest_u.clone();
    let n_l = 4 * n_control_points * 2;
    let l = Matrix::from_fn(n_l, GAZE_LEN, |r, c| hash_unit(seed ^ 0x11, (r * GAZE_LEN + c) as u64));
    let l0 = (0..n_l).map(|i| 10.0 * hash_unit(seed ^ 0x12, i as u64)).collect();
    let n_in = n_l + crate::model::SKIN_AU_INPUTS;
    let m = Matrix::from_fn(n_u, n_in, |r, c| 0.1 * hash_unit(seed ^ 0x13, (r * n_in + c) as u64));
    let u_c = (0..n_u).map(|i| rest_u[i] + hash_unit(seed ^ 0x14, i as u64)).collect();
    let aperture = ApertureModel {
        eyes: [0, 1].map(|e| {
            Matrix::from_fn(2, APERTURE_INPUTS, |r, c| hash_unit(seed ^ 0x21 ^ e, (r * APERTURE_INPUTS + c) as u64))
        }),
    };
    let eye = |x: f32| EyeGeometry { center_mm: [x, 0.0, -2.0], globe: GlobeShape::ADULT, closed_plane_y_mm: -1.5 };
    SubjectModel {
        name: format!("synthetic-{n}"),
        gaze_layout_version: GAZE_LAYOUT_VERSION,
        camera: ModelingCamera::facing_head(600.0),
        skin: SkinMesh { n_vertices: n as u32, rest_u, rest_x_mm: rest_x, atlas_uv: uv, triangles },
        eyes: [eye(31.5), eye(-31.5)],
        lid_skin_thickness_mm: 0.5,
        aperture,
        reduced: ReducedModel { u0, u, w },
        full: Some(FullModel {
            lids: LidShapeModel { n_control_points: n_control_points as u32, l0, l },
            skin_motion: SkinMotionModel { u_c, m },
            skull: TriMesh {
                positions_mm: vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
                triangles: vec![0, 1, 2],
            },
        }),
        report: FitReport::default(),
    }
}

/// `k` orthonormal columns of length `n` (Gram-Schmidt on hashed vectors, in f64).
fn orthonormal_columns(n: usize, k: usize, seed: u64) -> Matrix {
    let mut cols: Vec<Vec<f64>> = Vec::with_capacity(k);
    for c in 0..k {
        let mut v: Vec<f64> = (0..n).map(|r| hash_unit(seed ^ 0x33, (c * n + r) as u64) as f64).collect();
        for prev in &cols {
            let d: f64 = v.iter().zip(prev).map(|(a, b)| a * b).sum();
            v.iter_mut().zip(prev).for_each(|(a, b)| *a -= d * b);
        }
        let norm = v.iter().map(|a| a * a).sum::<f64>().sqrt();
        v.iter_mut().for_each(|a| *a /= norm);
        cols.push(v);
    }
    Matrix::from_fn(n, k, |r, c| cols[c][r] as f32)
}
