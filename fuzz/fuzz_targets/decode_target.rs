//! libFuzzer target: `decode_target` (MessagePack target documents, decoded and validated).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = gazeskin_shared::target::decode_target(data);
});
