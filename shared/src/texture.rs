//! What the baked textures hold and how their texels map to physical values (paper section 6).
//!
//! The server bakes these at model build time; the client samples them in the vertex shader. Every baked map is
//! a 16-bit PNG (grey or RGB), row 0 at the top, but the skull normal map, an 8-bit RGB PNG (16-bit in targets
//! and subjects stored before): a decoder widens its 8-bit samples to 16 bits (`v * 257`, the image crate's
//! `into_rgb16`), which the raw mapping below reads as the same values; a character's colour and detail
//! textures are 8-bit JPEGs
//! ([`TextureKind::media_type`]; targets stored before that have them as PNGs, [`TextureKind::legacy_file_name`]). A texel's raw value `p` in [0, 65535] stands for
//! `value_min + (value_max - value_min) * p / 65535` in [`TextureInfo::unit`]s ([`TextureKind::max_raw`] is
//! 255 instead for the 8-bit albedo), and texel centres sit at
//! `domain_min + (i + 0.5) / width * (domain_max - domain_min)` along x (rows likewise along y, from
//! `domain_max.y` at the top row down to `domain_min.y`).
//!
//! - [`TextureKind::SkullDepth`]: over the modeling-camera plane (u, mm), the modeling-camera depth of the
//!   skull surface; with P it lifts a skin vertex at u to 3D (`ModelingCamera::unproject(u, depth)`).
//! - [`TextureKind::SkullNormal`]: over the same plane, the skull's unit normal in physical space, three
//!   channels (x, y, z), each in [-1, 1]. A target's skull maps cover only what its moving skin reaches
//!   (a sub-rectangle of the subject's, each map with its own domain and size; square over the subject's
//!   whole skull domain in targets stored before).
//! - [`TextureKind::GlobeDepth`]: the globe depth map D(g1, g2): over Fick longitude and latitude in the
//!   globe's own frame (radians), the radius of the globe surface (mm) in that direction, cornea included.
//! - [`TextureKind::Albedo`]: a character's colour texture (`albedo.jpg`, a baseline JPEG without chroma
//!   subsampling; `albedo.png` in older targets), 8 bits per channel, RGB (3) or RGBA (4, PNG only),
//!   sRGB-encoded, straight alpha; not baked but shipped with a target that has one (the built-in default
//!   head; uploaded meshes have none). Its domain is the mesh's texture coordinates, [0, 1]^2 with v up (OBJ
//!   convention), so row 0 is v = 1; values are reflectances 0..1 in sRGB (raw / 255). The fragment shader
//!   samples it with the mesh's UVs, not in the vertex shader.
//! - [`TextureKind::SkinDetail`]: the skin's surface detail over the same UVs (`skin_detail.jpg`, a baseline JPEG
//!   without chroma subsampling; `skin_detail.png` in older targets), 8-bit RGB, linear: red the height of pores and fine lines (0.5 the surface, 1 raised; the fragment shader bumps the
//!   normal by its screen-space gradient), green the specular roughness (0..1), blue the specular strength
//!   (cavities and pores hold less: 1 full, 0 none). Shipped with a built-in character that has one.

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
    /// Colour texture over the mesh's UVs (8-bit sRGB).
    Albedo,
    /// Pore height, roughness and specular strength over the mesh's UVs (8-bit linear RGB).
    SkinDetail,
}

impl TextureKind {
    /// The texture's file name (without directory), also its name in the API.
    pub fn file_name(self) -> &'static str {
        match self {
            TextureKind::SkullDepth => "skull_depth.png",
            TextureKind::SkullNormal => "skull_normal.png",
            TextureKind::GlobeDepth { eye: Eye::Left } => "globe_depth_left.png",
            TextureKind::GlobeDepth { eye: Eye::Right } => "globe_depth_right.png",
            TextureKind::Albedo => "albedo.jpg",
            TextureKind::SkinDetail => "skin_detail.jpg",
        }
    }

    /// The file's media type: `image/jpeg` for the colour and detail textures, `image/png` for the baked maps.
    pub fn media_type(self) -> &'static str {
        if self.is_lossy() { "image/jpeg" } else { "image/png" }
    }

    /// True for the textures stored as JPEG (lossy): the albedo and the skin detail map. The baked maps are
    /// physical values and stay lossless.
    pub fn is_lossy(self) -> bool {
        matches!(self, TextureKind::Albedo | TextureKind::SkinDetail)
    }

    /// The name the texture had before it was stored as JPEG (`albedo.png`, `skin_detail.png`), which targets
    /// stored then still carry; `None` for the baked maps, whose name did not change.
    pub fn legacy_file_name(self) -> Option<&'static str> {
        match self {
            TextureKind::Albedo => Some("albedo.png"),
            TextureKind::SkinDetail => Some("skin_detail.png"),
            _ => None,
        }
    }

    /// Channels per texel (the albedo's usual 3; it may also carry alpha, see [`TextureInfo::channels`]).
    pub fn channels(self) -> u8 {
        match self {
            TextureKind::SkullNormal | TextureKind::Albedo | TextureKind::SkinDetail => 3,
            TextureKind::SkullDepth | TextureKind::GlobeDepth { .. } => 1,
        }
    }

    /// Bits per channel: 16 for the baked maps, 8 for the albedo.
    pub fn bits_per_channel(self) -> u8 {
        match self {
            TextureKind::Albedo | TextureKind::SkinDetail => 8,
            TextureKind::SkullDepth | TextureKind::SkullNormal | TextureKind::GlobeDepth { .. } => 16,
        }
    }

    /// The largest raw texel value: 65535 for 16 bits, 255 for 8.
    pub fn max_raw(self) -> u16 {
        if self.bits_per_channel() == 8 { 255 } else { u16::MAX }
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
    /// Channels per texel (1 grey, 3 RGB, 4 RGBA for an albedo); 16 bits each, 8 for [`TextureKind::Albedo`].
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
    /// An albedo of `width` x `height` RGB texels: domain the UV square, values sRGB reflectances 0..1.
    pub fn albedo(width: u32, height: u32) -> TextureInfo {
        TextureInfo::over_uvs(
            TextureKind::Albedo,
            width,
            height,
            "sRGB reflectance over the mesh's UVs (8 bits a channel, v up)",
        )
    }

    /// A skin detail map of `width` x `height` RGB texels over the UV square (see the module docs).
    pub fn skin_detail(width: u32, height: u32) -> TextureInfo {
        TextureInfo::over_uvs(
            TextureKind::SkinDetail,
            width,
            height,
            "pore height (0.5 the surface), roughness, specular strength over the mesh's UVs (8 bits, linear)",
        )
    }

    /// An 8-bit texture of `kind` over the UV square, values 0..1.
    fn over_uvs(kind: TextureKind, width: u32, height: u32, unit: &str) -> TextureInfo {
        TextureInfo {
            kind,
            width,
            height,
            channels: kind.channels(),
            domain_min: [0.0, 0.0],
            domain_max: [1.0, 1.0],
            value_min: 0.0,
            value_max: 1.0,
            unit: unit.to_string(),
        }
    }

    /// The physical value a raw texel stands for (raw up to [`TextureKind::max_raw`]).
    pub fn value_of(&self, raw: u16) -> f32 {
        self.value_min + (self.value_max - self.value_min) * raw as f32 / self.kind.max_raw() as f32
    }

    /// The raw value nearest to a physical value (clamped to the range and to [`TextureKind::max_raw`]).
    pub fn raw_of(&self, value: f32) -> u16 {
        let span = self.value_max - self.value_min;
        if span <= 0.0 || !value.is_finite() {
            return 0;
        }
        let max = self.kind.max_raw() as f32;
        (((value - self.value_min) / span).clamp(0.0, 1.0) * max).round() as u16
    }

    /// One quantization step in value units (the largest rounding error is half of it).
    pub fn quantization_step(&self) -> f32 {
        (self.value_max - self.value_min) / self.kind.max_raw() as f32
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

    #[test]
    fn albedo_is_an_8_bit_colour_texture_over_the_uv_square() {
        let a = TextureInfo::albedo(2048, 1024);
        assert_eq!((a.kind.file_name(), a.channels, a.kind.bits_per_channel()), ("albedo.jpg", 3, 8));
        assert_eq!((a.kind.media_type(), a.kind.legacy_file_name()), ("image/jpeg", Some("albedo.png")));
        assert_eq!(
            (TextureKind::SkullNormal.media_type(), TextureKind::SkullNormal.legacy_file_name()),
            ("image/png", None)
        );
        assert_eq!((a.domain_min, a.domain_max), ([0.0, 0.0], [1.0, 1.0]));
        assert_eq!((a.raw_of(1.0), a.raw_of(0.5), a.value_of(255)), (255, 128, 1.0));
        // Row 0 is the top of the image: v near 1.
        assert!(a.texel_center(0, 0)[1] > 0.999);
        assert_eq!(serde_json::to_string(&TextureKind::Albedo).unwrap(), r#"{"kind":"albedo"}"#);
        assert_eq!(TextureKind::SkullDepth.max_raw(), 65535);
    }
}
