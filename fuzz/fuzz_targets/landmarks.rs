//! libFuzzer target: `Landmarks::parse` (the landmarks JSON sent with a mesh), against a 500-vertex mesh.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = gazeskin_pipeline::transfer::Landmarks::parse(data, 500);
});
