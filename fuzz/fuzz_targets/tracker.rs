//! libFuzzer target: `parse_tracker` (eye-tracker CSV and TSV) with the default options.
#![no_main]

use gazeskin_shared::anim::{TrackerOptions, parse_tracker};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = parse_tracker(&String::from_utf8_lossy(data), &TrackerOptions::default());
});
