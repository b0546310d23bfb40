//! What the baked textures hold and how their texels map to physical values (paper section 6).
//!
//! The server bakes these at model build time; the client samples them in the vertex shader. Every texture is
//! a 16-bit PNG (grey or RGB), row 0 at the top. A texel's raw value `p` in [0, 65535] stands for
//! `value_min + (value_max - value_min) * p / 65535` in [`TextureInfo::unit`]s, and texel centres sit at
//! `domain_min + (i + 0.5) / width * (domain_max - domain_min)` along x (rows likewise along y, from
//! `domain_max.y` at the top row down to `domain_min.y`).
//!
//! - [`TextureKind::SkullDepth`]: over the modeling-camera plane (u, mm), the modeling-camera depth of the
//!   skull surface; with P it lifts a skin vertex at u to 3D (`ModelingCamera::unproject(u, depth)`).
//! - [`TextureKind::SkullNormal`]: over the same plane, the skull's unit normal in physical space, three
//!   channels (x, y, z), each in [-1, 1].
//! - [`TextureKind::GlobeDepth`]: the globe depth map D(g1, g2): over Fick longitude and latitude in the
//!   globe's own frame (radians), the radius of the globe surface (mm) in that direction, cornea included.

use serde::{Deserialize, Serialize};

use crate::gaze::Eye;

/// Which baked texture.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum TextureKind {
    /// Skull depth over the modeling-camera plane.
    SkullDepth,
    /// Skull normal over the modeling-camera plane.
    SkullNormal,
    /// Globe radius over the globe's Fick longitude and latitude.
    GlobeDepth {
        /// Which eye's globe.
        eye: Eye,
    },
}

impl TextureKind {
    /// The texture's file name (without directory), also its name in the API.
    pub fn file_name(self) -> &'static str {
        match self {
            TextureKind::SkullDepth => "skull_depth.png",
            TextureKind::SkullNormal => "skull_normal.png",
            TextureKind::GlobeDepth { eye: Eye::Left } => "globe_depth_left.png",
            TextureKind::GlobeDepth { eye: Eye::Right } => "globe_depth_right.png",
        }
    }

    /// Channels per texel.
    pub fn channels(self) -> u8 {
        match self {
            TextureKind::SkullNormal => 3,
            _ => 1,
        }
    }
}

/// A baked texture's shape and value mapping.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TextureInfo {
    /// Which texture.
    pub kind: TextureKind,
    /// Width in texels.
    pub width: u32,
    /// Height in texels.
    pub height: u32,
    /// Channels per texel (1 grey, 3 RGB); always 16 bits each.
    pub channels: u8,
    /// Lower corner of the domain: u (mm) for skull maps, (longitude, latitude) in radians for globe maps.
    pub domain_min: [f32; 2],
    /// Upper corner of the domain.
    pub domain_max: [f32; 2],
    /// Physical value of raw 0.
    pub value_min: f32,
    /// Physical value of raw 65535.
    pub value_max: f32,
    /// Unit and meaning of the values, for people.
    pub unit: String,
}

impl TextureInfo {
    /// The physical value a raw 16-bit texel stands for.
    pub fn value_of(&self, raw: u16) -> f32 {
        self.value_min + (self.value_max - self.value_min) * raw as f32 / 65535.0
    }

    /// The raw 16-bit value nearest to a physical value (clamped to the range).
    pub fn raw_of(&self, value: f32) -> u16 {
        let span = self.value_max - self.value_min;
        if span <= 0.0 || !value.is_finite() {
            return 0;
        }
        (((value - self.value_min) / span).clamp(0.0, 1.0) * 65535.0).round() as u16
    }

    /// Largest error of the 16-bit quantization in value units (half a step).
    pub fn quantization_step(&self) -> f32 {
        (self.value_max - self.value_min) / 65535.0
    }

    /// The domain point of texel centre (column i, row j), row 0 at the top (largest y).
    pub fn texel_center(&self, i: u32, j: u32) -> [f32; 2] {
        let fx = (i as f32 + 0.5) / self.width as f32;
        let fy = (j as f32 + 0.5) / self.height as f32;
        [
            self.domain_min[0] + fx * (self.domain_max[0] - self.domain_min[0]),
            self.domain_max[1] - fy * (self.domain_max[1] - self.domain_min[1]),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raw_and_value_round_trip_within_half_a_step() {
        let t = TextureInfo {
            kind: TextureKind::SkullDepth,
            width: 4,
            height: 2,
            channels: 1,
            domain_min: [-60.0, -30.0],
            domain_max: [60.0, 40.0],
            value_min: -20.0,
            value_max: 15.0,
            unit: "mm".into(),
        };
        for v in [-20.0f32, -3.3, 0.0, 14.99, 15.0] {
            assert!((t.value_of(t.raw_of(v)) - v).abs() <= 0.5 * t.quantization_step() + 1e-6);
        }
        assert_eq!(t.raw_of(100.0), 65535);
        assert_eq!(t.texel_center(0, 0), [-45.0, 22.5]);
        assert_eq!(t.texel_center(3, 1), [45.0, -12.5]);
        assert_eq!(TextureKind::GlobeDepth { eye: Eye::Right }.file_name(), "globe_depth_right.png");
        let json = serde_json::to_string(&TextureKind::GlobeDepth { eye: Eye::Left }).unwrap();
        assert_eq!(json, r#"{"kind":"globe_depth","eye":"Left"}"#);
    }
}
