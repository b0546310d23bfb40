//! libFuzzer target: `parse_keyframes` (the keyframe JSON); invalid UTF-8 is replaced as an HTTP layer would.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = gazeskin_shared::anim::parse_keyframes(&String::from_utf8_lossy(data));
});
