//! Fuzz target `rover_config`: see `caaps_fuzz::rover_config` (fuzz/src/lib.rs).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = caaps_fuzz::rover_config(data);
});
