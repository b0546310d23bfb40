//! Fuzz tests of the client's decoding of downloaded bytes (`assets::decode_scene`: the target document, its
//! 16-bit PNG maps and the albedo, JPEG or PNG), with no GPU: random bytes and mutations of a valid scene
//! (`shared/tests/fuzz_support`), for a fixed number of cases from a fixed seed, must give a scene or an
//! error with a bounded message, without panicking and without an allocation past the decoder's configured
//! limit. The long runs are the cargo-fuzz targets in `fuzz/`.

#[path = "../../shared/tests/fuzz_support/mod.rs"]
mod fuzz_support;

use std::io::Cursor;
use std::sync::OnceLock;

use fuzz_support::{check_parser, config, hostile, write_seed};
use gazeskin_client::assets::{ALBEDO_FILE, MAX_TEXTURE_SIDE, MapFile, decode_scene, decode_target_files};
use gazeskin_shared::pose::GridMap;
use gazeskin_shared::target::encode_target;
use gazeskin_shared::texture::{TextureInfo, TextureKind};
use gazeskin_shared::{Eye, synthetic};
use glam::Vec2;
use image::{DynamicImage, ImageBuffer, ImageFormat};
use proptest::prelude::*;

/// Cases per input and CI run (the whole file takes about 2 s in release on the project's 2-core machine).
const CASES: u32 = 5000;

/// The PNG decoder's own allocation limit (`assets.rs`: 512 MiB) plus room for the decoded scene.
const ALLOC_LIMIT: usize = (512 << 20) + (64 << 20);

/// A valid scene's files: the target document, its four maps, an albedo (PNG, as older targets store it) and
/// the same albedo as JPEG.
struct Scene {
    model: Vec<u8>,
    maps: Vec<MapFile>,
    albedo: Vec<u8>,
    albedo_jpeg: Vec<u8>,
}

fn png(image: DynamicImage) -> Vec<u8> {
    let mut out = Cursor::new(Vec::new());
    image.write_to(&mut out, ImageFormat::Png).expect("PNG encodes");
    out.into_inner()
}

/// `map` resampled at `width x height` texels and quantized as the baker does, as a 16-bit PNG.
fn map_file(kind: TextureKind, map: &GridMap, width: u32, height: u32) -> MapFile {
    let channels = kind.channels();
    let mut values = Vec::new();
    for y in 0..height {
        for x in 0..width {
            let t = Vec2::new((x as f32 + 0.5) / width as f32, 1.0 - (y as f32 + 0.5) / height as f32);
            let v = map.sample(map.domain_min + (map.domain_max - map.domain_min) * t);
            values.extend(&v.to_array()[..channels as usize]);
        }
    }
    let (lo, hi) = values.iter().fold((f32::MAX, f32::MIN), |(lo, hi), &v| (lo.min(v), hi.max(v)));
    let info = TextureInfo {
        kind,
        width,
        height,
        channels,
        domain_min: map.domain_min.to_array(),
        domain_max: map.domain_max.to_array(),
        value_min: lo,
        value_max: hi.max(lo + 1e-3),
        unit: "mm".into(),
    };
    let raw: Vec<u16> = values.iter().map(|&v| info.raw_of(v)).collect();
    let image = if channels == 3 {
        DynamicImage::ImageRgb16(ImageBuffer::from_raw(width, height, raw).expect("texel count"))
    } else {
        DynamicImage::ImageLuma16(ImageBuffer::from_raw(width, height, raw).expect("texel count"))
    };
    MapFile { info, png: png(image) }
}

/// The synthetic target with its maps at 12 x 8 texels (the globes 8 x 8) and a 16 x 16 albedo.
fn scene() -> &'static Scene {
    static CELL: OnceLock<Scene> = OnceLock::new();
    CELL.get_or_init(|| {
        let (target, maps) = synthetic::target(3, 2);
        let maps = vec![
            map_file(TextureKind::SkullDepth, &maps.skull_depth, 12, 8),
            map_file(TextureKind::SkullNormal, &maps.skull_normal, 12, 8),
            map_file(TextureKind::GlobeDepth { eye: Eye::Left }, &maps.globe_depth[0], 8, 8),
            map_file(TextureKind::GlobeDepth { eye: Eye::Right }, &maps.globe_depth[1], 8, 8),
        ];
        let albedo =
            DynamicImage::ImageRgb8(ImageBuffer::from_fn(16, 16, |x, y| image::Rgb([x as u8 * 15, y as u8 * 15, 128])));
        let mut albedo_jpeg = Cursor::new(Vec::new());
        albedo.write_to(&mut albedo_jpeg, ImageFormat::Jpeg).expect("JPEG encodes");
        let (albedo, albedo_jpeg) = (png(albedo), albedo_jpeg.into_inner());
        Scene { model: encode_target(&target).expect("the target encodes"), maps, albedo, albedo_jpeg }
    })
}

/// Decodes the scene with the one input `slot` replaced by `bytes` (0 the model, 1 to 4 a map, 5 the albedo;
/// 6 the albedo too, for the JPEG one's mutations).
fn check_scene(slot: usize, bytes: &[u8]) -> Option<String> {
    let s = scene();
    let mut maps = s.maps.clone();
    let (mut model, mut albedo) = (s.model.as_slice(), s.albedo.as_slice());
    match slot {
        0 => model = bytes,
        1..=4 => maps[slot - 1].png = bytes.to_vec(),
        _ => albedo = bytes,
    }
    check_parser("decode_scene", bytes, ALLOC_LIMIT, |_| decode_scene(model, &maps, Some(albedo)))
}

#[test]
fn the_seed_scene_decodes() {
    let s = scene();
    decode_scene(&s.model, &s.maps, Some(&s.albedo)).unwrap();
    // The cargo-fuzz target's input: a byte that picks the map, then its PNG.
    for (selector, map) in s.maps.iter().enumerate() {
        write_seed("client_assets", map.info.kind.file_name(), &[&[selector as u8], map.png.as_slice()].concat());
    }
    let infos: Vec<TextureInfo> = s.maps.iter().map(|m| m.info.clone()).collect();
    let mut files: Vec<(String, Vec<u8>)> =
        s.maps.iter().map(|m| (m.info.kind.file_name().to_string(), m.png.clone())).collect();
    files.push((ALBEDO_FILE.to_string(), s.albedo_jpeg.clone()));
    decode_target_files(&s.model, &infos, &files).unwrap();
}

/// The albedo as the server stores it now (`albedo.jpg`) and as older targets have it (`albedo.png`) decodes
/// to the same texels within the JPEG's loss; bytes of neither format are refused with the file's name.
#[test]
fn the_albedo_decodes_from_jpeg_and_from_a_png_under_its_old_name() {
    let s = scene();
    let infos: Vec<TextureInfo> = s.maps.iter().map(|m| m.info.clone()).collect();
    let with_albedo = |name: &str, bytes: &[u8]| {
        let mut files: Vec<(String, Vec<u8>)> =
            s.maps.iter().map(|m| (m.info.kind.file_name().to_string(), m.png.clone())).collect();
        files.push((name.to_string(), bytes.to_vec()));
        decode_target_files(&s.model, &infos, &files).map(|scene| scene.albedo)
    };
    assert_eq!(ALBEDO_FILE, "albedo.jpg");
    let (w, h, jpeg) = with_albedo(ALBEDO_FILE, &s.albedo_jpeg).unwrap().expect("an albedo");
    let (_, _, lossless) = with_albedo("albedo.png", &s.albedo).unwrap().expect("an albedo under its old name");
    assert_eq!((w, h, jpeg.len()), (16, 16, lossless.len()));
    // A smooth 16 x 16 ramp at the image crate's default quality (75): within 3 levels a channel on average.
    let mean = jpeg.iter().zip(&lossless).map(|(a, b)| a.abs_diff(*b) as f64).sum::<f64>() / jpeg.len() as f64;
    assert!(mean < 3.0, "the JPEG albedo is {mean} levels off on average");
    let err = with_albedo(ALBEDO_FILE, b"GIF89a not an albedo").unwrap_err().to_string();
    assert!(err.contains("albedo.jpg is neither a JPEG nor a PNG"), "{err}");
}

/// A PNG declaring the largest side the client decodes (4096 x 4096 16-bit texels, 32 MiB) cut after its
/// first kilobyte: refused once the data runs out, holding no more than the decoder's limit meanwhile.
#[test]
fn a_cut_png_of_the_largest_texture_holds_no_more_than_the_limit() {
    let big = png(DynamicImage::ImageLuma16(ImageBuffer::new(MAX_TEXTURE_SIDE, MAX_TEXTURE_SIDE)));
    let cut = &big[..1024.min(big.len() / 2)];
    for slot in [1, 5] {
        assert!(check_scene(slot, cut).is_some(), "a PNG without its rows is refused");
    }
}

proptest! {
    #![proptest_config(config(CASES))]

    #[test]
    fn target_document(bytes in hostile(scene().model.clone())) {
        check_scene(0, &bytes);
    }

    #[test]
    fn skull_depth_png(bytes in hostile(scene().maps[0].png.clone())) {
        check_scene(1, &bytes);
    }

    #[test]
    fn skull_normal_png(bytes in hostile(scene().maps[1].png.clone())) {
        check_scene(2, &bytes);
    }

    #[test]
    fn globe_depth_png(bytes in hostile(scene().maps[2].png.clone())) {
        check_scene(3, &bytes);
    }

    #[test]
    fn albedo_png(bytes in hostile(scene().albedo.clone())) {
        check_scene(5, &bytes);
    }

    #[test]
    fn albedo_jpeg(bytes in hostile(scene().albedo_jpeg.clone())) {
        check_scene(6, &bytes);
    }
}
