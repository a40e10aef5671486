//! Fuzz target `study_config`: see `caaps_fuzz::study_config` (fuzz/src/lib.rs).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = caaps_fuzz::study_config(data);
});
