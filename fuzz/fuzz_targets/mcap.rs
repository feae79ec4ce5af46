//! cargo-fuzz target `mcap`: see `fuzz/src/readers.rs` (`readers::mcap`).
#![no_main]

#[path = "../src/readers.rs"]
mod readers;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    readers::mcap(data);
});
