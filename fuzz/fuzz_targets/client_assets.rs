//! libFuzzer target: the client's decoding of downloaded map PNGs (`assets::decode_scene` with a valid target
//! document and one fuzzed 16-bit map; the first byte picks which map). The PNG decoder runs with the
//! client's limits; the albedo goes through the same decoder. The target document has its own target,
//! `decode_target`.
#![no_main]

use std::sync::OnceLock;

use gazeskin_client::assets::{MapFile, decode_scene};
use gazeskin_shared::texture::{TextureInfo, TextureKind};
use gazeskin_shared::{Eye, synthetic};
use libfuzzer_sys::fuzz_target;

/// The synthetic target's document, encoded once.
fn target() -> &'static [u8] {
    static CELL: OnceLock<Vec<u8>> = OnceLock::new();
    CELL.get_or_init(|| gazeskin_shared::target::encode_target(&synthetic::target(3, 2).0).unwrap())
}

/// A map's description as the server's target description gives it (its values do not matter here), with
/// the sizes of the seeds `client/tests/fuzz_assets.rs` writes: 12 x 8 skull maps, 8 x 8 globe maps.
fn info(kind: TextureKind) -> TextureInfo {
    let width = if matches!(kind, TextureKind::GlobeDepth { .. }) { 8 } else { 12 };
    TextureInfo {
        kind,
        width,
        height: 8,
        channels: kind.channels(),
        domain_min: [-1.0, -1.0],
        domain_max: [1.0, 1.0],
        value_min: 0.0,
        value_max: 1.0,
        unit: "mm".into(),
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&selector, png)) = data.split_first() else { return };
    let kinds = [
        TextureKind::SkullDepth,
        TextureKind::SkullNormal,
        TextureKind::GlobeDepth { eye: Eye::Left },
        TextureKind::GlobeDepth { eye: Eye::Right },
    ];
    let kind = kinds[selector as usize % kinds.len()];
    let _ = decode_scene(target(), &[MapFile { info: info(kind), png: png.to_vec() }], None);
});
