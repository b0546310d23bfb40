//! libFuzzer target: `decode_model` (MessagePack model documents, decoded and validated).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = gazeskin_shared::decode_model(data);
});
