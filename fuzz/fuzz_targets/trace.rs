//! Fuzz target `trace`: see `caaps_fuzz::trace` (fuzz/src/lib.rs).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = caaps_fuzz::trace(data);
});
