#![no_main]
//! Fuzz target: see riggs_fuzz::frame_image.
libfuzzer_sys::fuzz_target!(|data: &[u8]| riggs_fuzz::frame_image(data));
