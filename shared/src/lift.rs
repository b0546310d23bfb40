//! Lifting 2D skin positions to 3D (paper section 6, "Reconstructing 3D Geometry"): sample the baked skull
//! depth map at u and unproject with the modeling camera; the CPU reference of what the vertex shader does.

use glam::{Vec2, Vec3};

use crate::camera::ModelingCamera;
use crate::texture::TextureInfo;

/// A decoded single-channel 16-bit texture with its mapping.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthMap {
    /// Shape and value mapping.
    pub info: TextureInfo,
    /// Raw texels, row-major, row 0 at the top (largest domain y).
    pub texels: Vec<u16>,
}

impl DepthMap {
    /// A map from its metadata and texels; `None` when the sizes disagree or the texture has several channels.
    pub fn try_new(info: TextureInfo, texels: Vec<u16>) -> Option<DepthMap> {
        let n = info.width as usize * info.height as usize;
        (info.channels == 1 && n > 0 && texels.len() == n).then_some(DepthMap { info, texels })
    }

    /// The value at domain point `p`, bilinear between texel centres, clamped at the border (as a GPU
    /// sampler with clamp-to-edge and linear filtering does).
    pub fn sample(&self, p: Vec2) -> f32 {
        let i = &self.info;
        let (w, h) = (i.width as usize, i.height as usize);
        let fx = (p.x - i.domain_min[0]) / (i.domain_max[0] - i.domain_min[0]) * w as f32 - 0.5;
        // Row 0 is at the top (domain_max.y).
        let fy = (i.domain_max[1] - p.y) / (i.domain_max[1] - i.domain_min[1]) * h as f32 - 0.5;
        let fx = if fx.is_finite() { fx.clamp(0.0, (w - 1) as f32) } else { 0.0 };
        let fy = if fy.is_finite() { fy.clamp(0.0, (h - 1) as f32) } else { 0.0 };
        let (x0, y0) = (fx.floor() as usize, fy.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
        let (tx, ty) = (fx - x0 as f32, fy - y0 as f32);
        let v = |x: usize, y: usize| i.value_of(self.texels[y * w + x]);
        let top = v(x0, y0) * (1.0 - tx) + v(x1, y0) * tx;
        let bottom = v(x0, y1) * (1.0 - tx) + v(x1, y1) * tx;
        top * (1.0 - ty) + bottom * ty
    }

    /// The physical point (mm) of the surface at modeling-camera coordinates `u`.
    pub fn lift(&self, camera: &ModelingCamera, u: Vec2) -> Vec3 {
        camera.unproject(u, self.sample(u))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::texture::TextureKind;

    #[test]
    fn bilinear_sampling_reproduces_a_plane_and_lifts_onto_it() {
        let cam = ModelingCamera::facing_head(600.0);
        let (w, h) = (32u32, 16u32);
        let info = TextureInfo {
            kind: TextureKind::SkullDepth,
            width: w,
            height: h,
            channels: 1,
            domain_min: [-40.0, -20.0],
            domain_max: [40.0, 20.0],
            value_min: -30.0,
            value_max: 30.0,
            unit: "mm".into(),
        };
        // depth = 0.2 x - 0.1 y, a plane in (u, depth): bilinear interpolation reproduces it inside the texels.
        let mut texels = Vec::new();
        for j in 0..h {
            for i in 0..w {
                let [x, y] = info.texel_center(i, j);
                texels.push(info.raw_of(0.2 * x - 0.1 * y));
            }
        }
        let map = DepthMap::try_new(info.clone(), texels).unwrap();
        for p in [Vec2::new(0.3, 0.7), Vec2::new(-30.0, 15.0), Vec2::new(33.3, -12.1)] {
            let d = map.sample(p);
            // 16-bit quantization of a 60 mm range: half a step is 0.0005 mm.
            assert!((d - (0.2 * p.x - 0.1 * p.y)).abs() < 1e-3, "{p}: {d}");
            let x = map.lift(&cam, p);
            let (u, depth) = cam.project(x);
            assert!(u.abs_diff_eq(p, 1e-3) && (depth - d).abs() < 1e-3);
        }
        assert!(DepthMap::try_new(info, vec![0; 3]).is_none());
    }
}
