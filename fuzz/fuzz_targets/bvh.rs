#![no_main]
//! Fuzz target: see riggs_fuzz::bvh.
libfuzzer_sys::fuzz_target!(|data: &[u8]| riggs_fuzz::bvh(data));
