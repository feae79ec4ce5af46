//! cargo-fuzz target `mano_json`: see `fuzz/src/readers.rs` (`readers::mano_json`).
#![no_main]

#[path = "../src/readers.rs"]
mod readers;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    readers::mano_json(data);
});
