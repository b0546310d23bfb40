//! The real test data kept in the repository (`tests/data`: meshes, eye-tracking recordings, a Live Link take;
//! `MANIFEST.md` there says where each file comes from and under which licence), for the tests and benchmarks of
//! every crate. A file that is missing is a failed test, never a skipped one.

#![deny(missing_docs)]

use std::path::{Path, PathBuf};

/// The folder that holds the data (`tests/data`).
pub fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The path of a data file, `rel` relative to `tests/data` (e.g. `meshes/mediapipe/canonical_face_model.obj`).
pub fn path(rel: &str) -> PathBuf {
    root().join(rel)
}

/// The bytes of a data file.
///
/// # Panics
/// When the file cannot be read: the data is part of the repository, so a missing file is a broken checkout
/// (the message names the file and how to restore it).
pub fn read(rel: &str) -> Vec<u8> {
    let p = path(rel);
    std::fs::read(&p).unwrap_or_else(|e| {
        panic!(
            "test data {} cannot be read ({e}); it is part of the repository: git checkout -- tests/data",
            p.display()
        )
    })
}

/// A data file as text (see [`read`] for when it panics).
pub fn read_to_string(rel: &str) -> String {
    let p = path(rel);
    String::from_utf8(read(rel)).unwrap_or_else(|e| panic!("test data {} is not UTF-8: {e}", p.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_file_the_manifest_names_is_here() {
        let manifest = read_to_string("MANIFEST.md");
        for line in
            manifest.lines().filter(|l| l.starts_with("| ") && !l.starts_with("| path") && !l.starts_with("| ---"))
        {
            let first = line.trim_start_matches("| ").split(" |").next().unwrap_or_default();
            // "a.csv, b.csv (+ the two stimulus PNGs)": the directory of the first, then each name in it.
            let names: Vec<&str> = first.split(" (").next().unwrap_or_default().split(", ").collect();
            let dir = Path::new(names[0]).parent().map(Path::to_path_buf).unwrap_or_default();
            for (i, name) in names.iter().enumerate() {
                let rel = if i == 0 { PathBuf::from(name) } else { dir.join(name) };
                assert!(
                    path(rel.to_str().unwrap()).is_file(),
                    "MANIFEST.md names {} but it is not in tests/data",
                    rel.display()
                );
            }
        }
    }

    #[test]
    fn a_missing_file_panics_with_its_path_and_how_to_restore_it() {
        let e = std::panic::catch_unwind(|| read("no/such/file.obj")).expect_err("a missing file panics");
        let message = e.downcast_ref::<String>().cloned().unwrap_or_default();
        assert!(message.contains("no/such/file.obj") && message.contains("git checkout"), "{message}");
    }
}
