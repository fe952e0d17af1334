#![no_main]
//! Fuzz target: see riggs_fuzz::rig_folder.
libfuzzer_sys::fuzz_target!(|data: &[u8]| riggs_fuzz::rig_folder(data));
