//! Placeholder; the frame benchmarks follow.
fn main() {}
