//! Fuzz target `model_file`: see `caaps_fuzz::model_file` (fuzz/src/lib.rs).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = caaps_fuzz::model_file(data);
});
