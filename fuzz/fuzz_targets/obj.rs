#![no_main]
//! Fuzz target: see riggs_fuzz::obj.
libfuzzer_sys::fuzz_target!(|data: &[u8]| riggs_fuzz::obj(data));
