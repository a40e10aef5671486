//! MLP benchmarks.
fn main() {}
