#![no_main]
//! Fuzz target: see riggs_fuzz::dnerf.
libfuzzer_sys::fuzz_target!(|data: &[u8]| riggs_fuzz::dnerf(data));
