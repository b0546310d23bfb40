//! Area-weighted vertex normals, the one implementation for every mesh of the pipeline (imported meshes, the
//! default character, skull maps, the registration's deformed template).

use glam::{DVec3, Vec3};

/// A 3D vector type the normals can be summed in (glam's `Vec3` and `DVec3`).
pub trait NormalVector: Copy + Default + std::ops::Sub<Output = Self> + std::ops::AddAssign {
    /// The cross product.
    fn cross(self, other: Self) -> Self;
}

impl NormalVector for Vec3 {
    fn cross(self, other: Self) -> Self {
        Vec3::cross(self, other)
    }
}

impl NormalVector for DVec3 {
    fn cross(self, other: Self) -> Self {
        DVec3::cross(self, other)
    }
}

/// Per vertex, the sum of the cross products `(b - a) x (c - a)` of the triangles around it (twice their
/// areas, so the sum is area-weighted), each first passed through `orient` (to turn faces one way), summed
/// at `canonical[v]` when given (vertices that are one point, such as the two sides of a UV seam). Not
/// normalized: the callers choose what a vertex without area gets.
pub fn face_normal_sums<V: NormalVector>(
    positions: &[V],
    triangles: &[[u32; 3]],
    canonical: Option<&[u32]>,
    orient: impl Fn(V) -> V,
) -> Vec<V> {
    let slot = |v: u32| canonical.map_or(v, |c| c[v as usize]) as usize;
    let mut sums = vec![V::default(); positions.len()];
    for t in triangles {
        let [a, b, c] = t.map(|v| positions[v as usize]);
        let n = orient((b - a).cross(c - a));
        for &v in t {
            sums[slot(v)] += n;
        }
    }
    sums
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_folded_square_gets_the_mean_of_its_two_faces_on_the_shared_edge() {
        // Two triangles on the edge (0, 1): one in the plane z = 0, one in x = 0.
        let p = [Vec3::ZERO, Vec3::Y, Vec3::X, Vec3::Z];
        let sums = face_normal_sums(&p, &[[0, 2, 1], [0, 1, 3]], None, |n| n);
        // (X - 0) x (Y - 0) = +Z and (Y - 0) x (Z - 0) = +X, each twice the triangle's area.
        assert_eq!(sums[2], Vec3::Z);
        assert_eq!(sums[3], Vec3::X);
        assert!((sums[0].normalize() - Vec3::new(1.0, 0.0, 1.0).normalize()).length() < 1e-6);
        // Welded: vertex 3 counts toward vertex 2's sum.
        let welded = face_normal_sums(&p, &[[0, 2, 1], [0, 1, 3]], Some(&[0, 1, 2, 2]), |n| n);
        assert_eq!(welded[2], Vec3::new(1.0, 0.0, 1.0));
        assert_eq!(welded[3], Vec3::ZERO);
        // Turned toward -Z: the +Z face flips, the +X face (z = 0) stays.
        let down = face_normal_sums(&p, &[[0, 2, 1], [0, 1, 3]], None, |n: Vec3| if n.z > 0.0 { -n } else { n });
        assert_eq!(down[0], Vec3::new(1.0, 0.0, -1.0));
    }
}
