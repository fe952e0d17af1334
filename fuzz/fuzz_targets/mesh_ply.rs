#![no_main]
//! Fuzz target: see riggs_fuzz::mesh_ply.
libfuzzer_sys::fuzz_target!(|data: &[u8]| riggs_fuzz::mesh_ply(data));
