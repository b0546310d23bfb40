//! libFuzzer target: `decode_capture` (capture sets as MessagePack or JSON, decoded and validated).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = gazeskin_pipeline::capture::decode_capture(data);
});
