//! cargo-fuzz target `dexycb`: see `fuzz/src/readers.rs` (`readers::dexycb`).
#![no_main]

#[path = "../src/readers.rs"]
mod readers;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    readers::dexycb(data);
});
