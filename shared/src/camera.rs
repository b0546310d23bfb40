//! The modeling camera P (paper section 3): an invertible 4x4 projective transform between physical space
//! (head coordinates, mm) and modeling-camera coordinates (u, depth).
//!
//! `P * (x, y, z, 1) = (X, Y, Z, W)`, `u = (X / W, Y / W)`, `depth = Z / W`. Because P is a full projective
//! transform and not a projection, `(u, depth)` determines the physical point again.

use glam::{Mat4, Vec2, Vec3, Vec4};
use serde::{Deserialize, Serialize};

/// The modeling camera: P as a column-major 4x4 matrix.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelingCamera {
    /// P, column-major (glam's `Mat4::to_cols_array` order).
    pub matrix: [f32; 16],
}

impl ModelingCamera {
    /// A pinhole camera on the +Z axis at `distance_mm` in front of the head-frame origin, looking back at
    /// the face, with the focal length equal to the distance: in the plane z = 0, one unit of u is one mm
    /// and u is aligned with head X and Y. Depth is `distance * z / (distance - z)`, which is z to first
    /// order near the face.
    pub fn facing_head(distance_mm: f32) -> ModelingCamera {
        let d = distance_mm;
        // Rows: u_x = d x / (d - z), u_y = d y / (d - z), depth = d z / (d - z); W = d - z.
        let m = Mat4::from_cols(
            Vec4::new(d, 0.0, 0.0, 0.0),
            Vec4::new(0.0, d, 0.0, 0.0),
            Vec4::new(0.0, 0.0, d, -1.0),
            Vec4::new(0.0, 0.0, 0.0, d),
        );
        ModelingCamera { matrix: m.to_cols_array() }
    }

    /// From a matrix; `None` when it has a non-finite entry or is not invertible.
    pub fn try_from_mat4(m: Mat4) -> Option<ModelingCamera> {
        let cam = ModelingCamera { matrix: m.to_cols_array() };
        cam.is_valid().then_some(cam)
    }

    /// P as a glam matrix.
    pub fn to_mat4(&self) -> Mat4 {
        Mat4::from_cols_array(&self.matrix)
    }

    /// True when P is finite and invertible (relative determinant above 1e-12).
    pub fn is_valid(&self) -> bool {
        if !self.matrix.iter().all(|v| v.is_finite()) {
            return false;
        }
        let m = self.to_mat4();
        let scale = self.matrix.iter().fold(0.0f32, |a, v| a.max(v.abs()));
        scale > 0.0 && (m.determinant() / scale.powi(4)).abs() > 1e-12
    }

    /// Projects a physical point (mm) to modeling-camera coordinates `(u, depth)`.
    pub fn project(&self, x: Vec3) -> (Vec2, f32) {
        let c = self.to_mat4() * x.extend(1.0);
        (Vec2::new(c.x / c.w, c.y / c.w), c.z / c.w)
    }

    /// The physical point (mm) at modeling-camera coordinates `(u, depth)`; the inverse of [`project`].
    ///
    /// [`project`]: ModelingCamera::project
    pub fn unproject(&self, u: Vec2, depth: f32) -> Vec3 {
        let h = self.to_mat4().inverse() * Vec4::new(u.x, u.y, depth, 1.0);
        h.truncate() / h.w
    }

    /// Physical length (mm) of one unit of u at the physical point `x`, holding depth fixed: the local
    /// scale that turns an error in u into mm (geometric mean of the two axes).
    pub fn mm_per_u_at(&self, x: Vec3) -> f32 {
        let (u, depth) = self.project(x);
        let eps = 1e-2;
        let dx = self.unproject(u + Vec2::new(eps, 0.0), depth) - self.unproject(u - Vec2::new(eps, 0.0), depth);
        let dy = self.unproject(u + Vec2::new(0.0, eps), depth) - self.unproject(u - Vec2::new(0.0, eps), depth);
        (dx.length() * dy.length()).sqrt() / (2.0 * eps)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn project_and_unproject_are_inverse() {
        let cam = ModelingCamera::facing_head(600.0);
        assert!(cam.is_valid());
        for x in [Vec3::new(31.5, 2.0, 12.0), Vec3::new(-50.0, 30.0, -20.0), Vec3::ZERO] {
            let (u, d) = cam.project(x);
            assert!(cam.unproject(u, d).abs_diff_eq(x, 1e-3), "{x}");
        }
    }

    #[test]
    fn facing_head_is_mm_in_the_face_plane() {
        let cam = ModelingCamera::facing_head(600.0);
        let (u, d) = cam.project(Vec3::new(10.0, -5.0, 0.0));
        assert!(u.abs_diff_eq(Vec2::new(10.0, -5.0), 1e-5) && d.abs() < 1e-6);
        assert!((cam.mm_per_u_at(Vec3::ZERO) - 1.0).abs() < 1e-3);
        // 20 mm closer to the camera, one unit of u covers (600 - 20) / 600 mm.
        assert!((cam.mm_per_u_at(Vec3::new(0.0, 0.0, 20.0)) - 580.0 / 600.0).abs() < 1e-3);
        // Depth grows toward the camera, about z near the face.
        assert!((cam.project(Vec3::new(0.0, 0.0, 1.0)).1 - 1.0).abs() < 0.01);
    }

    #[test]
    fn singular_or_non_finite_matrices_are_rejected() {
        assert!(ModelingCamera::try_from_mat4(Mat4::ZERO).is_none());
        let mut m = Mat4::IDENTITY;
        m.x_axis.x = f32::NAN;
        assert!(ModelingCamera::try_from_mat4(m).is_none());
        assert!(ModelingCamera::try_from_mat4(Mat4::IDENTITY).is_some());
    }
}
