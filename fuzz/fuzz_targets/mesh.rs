//! libFuzzer target: `import_mesh` (OBJ and GLB uploads, format detected from the bytes) with the default
//! limits.
#![no_main]

use gazeskin_pipeline::mesh::{ImportLimits, import_mesh};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = import_mesh(data, None, &ImportLimits::default());
});
