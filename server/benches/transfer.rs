//! Transfer benchmark (in progress).
fn main() {}
