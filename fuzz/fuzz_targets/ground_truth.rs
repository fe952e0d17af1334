#![no_main]
//! Fuzz target: see riggs_fuzz::ground_truth.
libfuzzer_sys::fuzz_target!(|data: &[u8]| riggs_fuzz::ground_truth(data));
