//! The `caaps` command line.
fn main() {}
