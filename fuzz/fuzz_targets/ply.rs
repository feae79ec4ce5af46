//! cargo-fuzz target `ply`: see `fuzz/src/readers.rs` (`readers::ply`).
#![no_main]

#[path = "../src/readers.rs"]
mod readers;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    readers::ply(data);
});
