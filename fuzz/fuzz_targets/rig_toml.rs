//! cargo-fuzz target `rig_toml`: see `fuzz/src/readers.rs` (`readers::rig_toml`).
#![no_main]

#[path = "../src/readers.rs"]
mod readers;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    readers::rig_toml(data);
});
