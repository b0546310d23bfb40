//! Turning downloaded bytes into a scene: the target document, its baked PNG maps (16-bit; the skull normal map
//! 8-bit, widened to 16 as `gazeskin_shared::texture` says, or 16-bit in targets stored before) and its optional
//! albedo and skin detail map (JPEG, or PNG in targets stored before), decoded with limits (the bytes come from
//! the network).

use gazeskin_shared::pose::{PoseMaps, PoseMesh};
use gazeskin_shared::target::decode_target;
use gazeskin_shared::texture::{TextureInfo, TextureKind};

use crate::renderer::SceneAssets;

/// Largest texture side the client decodes (texels); the server bakes 1024 and 2048 at most.
pub const MAX_TEXTURE_SIDE: u32 = 4096;

/// Why downloaded bytes cannot be shown.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct AssetError(String);

fn decode_png(name: &str, png: &[u8]) -> Result<image::DynamicImage, AssetError> {
    decode_image(name, png, image::ImageFormat::Png)
}

/// An image of `format`, decoded under the client's size limits.
fn decode_image(name: &str, bytes: &[u8], format: image::ImageFormat) -> Result<image::DynamicImage, AssetError> {
    let mut reader = image::ImageReader::with_format(std::io::Cursor::new(bytes), format);
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_TEXTURE_SIDE);
    limits.max_image_height = Some(MAX_TEXTURE_SIDE);
    limits.max_alloc = Some(512 << 20);
    reader.limits(limits);
    let what = if format == image::ImageFormat::Jpeg { "JPEG" } else { "PNG" };
    reader.decode().map_err(|e| AssetError(format!("{name} is not a readable {what} ({e}); download it again")))
}

/// A colour or detail texture, JPEG or PNG by its first bytes (targets stored before the JPEG ones carry PNGs):
/// anything else is refused with its name.
fn decode_colour_image(name: &str, bytes: &[u8]) -> Result<image::DynamicImage, AssetError> {
    let format = match bytes {
        [0xFF, 0xD8, 0xFF, ..] => image::ImageFormat::Jpeg,
        [0x89, b'P', b'N', b'G', ..] => image::ImageFormat::Png,
        _ => return Err(AssetError(format!("{name} is neither a JPEG nor a PNG; download it again"))),
    };
    decode_image(name, bytes, format)
}

/// A baked map: its metadata (from the target's description) and its PNG bytes.
#[derive(Clone, Debug)]
pub struct MapFile {
    /// What the texels mean.
    pub info: TextureInfo,
    /// The PNG (16-bit, or 8-bit for the skull normal map).
    pub png: Vec<u8>,
}

/// Name of the albedo file among a target's files (JPEG; `albedo.png` in targets stored before).
pub const ALBEDO_FILE: &str = "albedo.jpg";

/// Name of the skin detail map among a target's files (`TextureKind::SkinDetail`; JPEG, `skin_detail.png` in
/// targets stored before).
pub const SKIN_DETAIL_FILE: &str = "skin_detail.jpg";

/// True when `name` is `kind`'s file, by its name now or its name in targets stored before.
fn is_file_of(kind: TextureKind, name: &str) -> bool {
    name == kind.file_name() || kind.legacy_file_name() == Some(name)
}

/// Decodes a scene from a target document, the texture infos of its description and its downloaded files
/// by name: maps are matched to their info by file name, `albedo.jpg` (or `albedo.png`) is the albedo,
/// `skin_detail.jpg` (or `skin_detail.png`) the skin detail map, other files are ignored.
pub fn decode_target_files(
    model: &[u8],
    infos: &[TextureInfo],
    files: &[(String, Vec<u8>)],
) -> Result<SceneAssets, AssetError> {
    let mut maps = Vec::new();
    let (mut albedo, mut detail) = (None, None);
    for (name, bytes) in files {
        if is_file_of(TextureKind::Albedo, name) {
            albedo = Some(bytes.as_slice());
        } else if is_file_of(TextureKind::SkinDetail, name) {
            detail = Some(bytes.as_slice());
        } else if let Some(info) = infos.iter().find(|i| i.kind.file_name() == name) {
            maps.push(MapFile { info: info.clone(), png: bytes.clone() });
        }
    }
    decode_scene_with_detail(model, &maps, albedo, detail)
}

/// Decodes a scene from a target document, its maps (skull depth and normal, both globe maps; others are
/// ignored) and an optional albedo (JPEG or PNG).
pub fn decode_scene(model: &[u8], maps: &[MapFile], albedo: Option<&[u8]>) -> Result<SceneAssets, AssetError> {
    decode_scene_with_detail(model, maps, albedo, None)
}

/// [`decode_scene`] with an optional skin detail map (8-bit RGB, linear; JPEG or PNG).
pub fn decode_scene_with_detail(
    model: &[u8],
    maps: &[MapFile],
    albedo: Option<&[u8]>,
    detail: Option<&[u8]>,
) -> Result<SceneAssets, AssetError> {
    let target = decode_target(model).map_err(|e| AssetError(format!("the target model: {e}")))?;
    let mut decoded = Vec::new();
    for m in maps {
        let name = m.info.kind.file_name();
        if m.info.kind.is_lossy() || !matches!(m.info.channels, 1 | 3) {
            continue;
        }
        let img = decode_png(name, &m.png)?;
        let raw: Vec<u16> =
            if m.info.channels == 3 { img.into_rgb16().into_raw() } else { img.into_luma16().into_raw() };
        decoded.push((m.info.clone(), raw));
    }
    let maps = PoseMaps::from_textures(decoded.iter().map(|(i, r)| (i, r.as_slice())))
        .map_err(|e| AssetError(format!("the target's maps: {e}")))?;
    let mesh = PoseMesh::new(&target, &maps).map_err(|e| AssetError(format!("the target model: {e}")))?;
    let rgba = |name: &str, bytes: Option<&[u8]>| -> Result<Option<(u32, u32, Vec<u8>)>, AssetError> {
        let Some(bytes) = bytes else { return Ok(None) };
        let img = decode_colour_image(name, bytes)?.into_rgba8();
        Ok(Some((img.width(), img.height(), img.into_raw())))
    };
    let albedo = rgba(ALBEDO_FILE, albedo)?;
    let detail = rgba(SKIN_DETAIL_FILE, detail)?;
    Ok(SceneAssets { mesh, maps, albedo, detail })
}
