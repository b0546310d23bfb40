//! Geometry shared by the pipeline's stages: topology (components, boundary loops), vertex normals, the one
//! rasterizer, similarity transforms, and small scalar helpers.

pub mod normals;
pub mod raster;
pub mod similarity;
pub mod topology;

use glam::{Vec2, Vec3};

pub use normals::face_normal_sums;
pub use raster::{CellGrid, PlaneTriangle};
pub use similarity::similarity;
pub use topology::{boundary_loops, component_sizes, connected_components};

/// Hermite smoothstep: 0 below `e0`, 1 above `e1`, `3 t^2 - 2 t^3` between.
pub fn smoothstep(e0: f32, e1: f32, x: f32) -> f32 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Whether `p` lies inside the closed polygon of `n` corners `corner(0)..corner(n - 1)` (even-odd rule).
pub fn polygon_contains(n: usize, corner: impl Fn(usize) -> Vec2, p: Vec2) -> bool {
    let mut inside = false;
    for i in 0..n {
        let (a, b) = (corner(i), corner((i + 1) % n));
        if (a.y > p.y) != (b.y > p.y) && p.x < a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x) {
            inside = !inside;
        }
    }
    inside
}

/// An unnormalized Gaussian: `exp(-x^2 / (2 sigma^2))`.
pub fn gauss(x: f32, sigma: f32) -> f32 {
    (-(x * x) / (2.0 * sigma * sigma)).exp()
}

/// The index of the point of `positions` nearest to `p` (the first of equals; 0 when empty).
pub fn nearest_vertex(positions: &[Vec3], p: Vec3) -> u32 {
    let mut best = (f32::INFINITY, 0u32);
    for (i, q) in positions.iter().enumerate() {
        let d = q.distance_squared(p);
        if d < best.0 {
            best = (d, i as u32);
        }
    }
    best.1
}
