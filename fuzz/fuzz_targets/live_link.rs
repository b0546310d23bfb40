//! libFuzzer target: `parse_live_link_csv` (ARKit Live Link Face CSV) with the default options.
#![no_main]

use gazeskin_shared::anim::{LiveLinkOptions, parse_live_link_csv};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = parse_live_link_csv(&String::from_utf8_lossy(data), &LiveLinkOptions::default());
});
