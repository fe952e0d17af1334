#![no_main]
//! Fuzz target: see riggs_fuzz::gaussian_ply.
libfuzzer_sys::fuzz_target!(|data: &[u8]| riggs_fuzz::gaussian_ply(data));
