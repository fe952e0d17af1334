#![no_main]
//! Fuzz target: see riggs_fuzz::gltf.
libfuzzer_sys::fuzz_target!(|data: &[u8]| riggs_fuzz::gltf(data));
