//! cargo-fuzz target `bop`: see `fuzz/src/readers.rs` (`readers::bop`).
#![no_main]

#[path = "../src/readers.rs"]
mod readers;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    readers::bop(data);
});
