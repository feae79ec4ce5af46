//! cargo-fuzz target `models_info`: see `fuzz/src/readers.rs` (`readers::models_info`).
#![no_main]

#[path = "../src/readers.rs"]
mod readers;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    readers::models_info(data);
});
