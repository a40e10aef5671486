//! Fuzz target `checkpoint`: see `caaps_fuzz::checkpoint` (fuzz/src/lib.rs).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = caaps_fuzz::checkpoint(data);
});
