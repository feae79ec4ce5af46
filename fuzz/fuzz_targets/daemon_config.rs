//! cargo-fuzz target `daemon_config`: see `fuzz/src/readers.rs` (`readers::daemon_config`).
#![no_main]

#[path = "../src/readers.rs"]
mod readers;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    readers::daemon_config(data);
});
