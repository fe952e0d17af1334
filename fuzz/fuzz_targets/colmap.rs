#![no_main]
//! Fuzz target: see riggs_fuzz::colmap. Errors are the reader doing its job; only panics, hangs
//! and allocations past the limits are findings.
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = riggs_fuzz::colmap(data);
});
