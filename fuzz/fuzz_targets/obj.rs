//! cargo-fuzz target `obj`: see `fuzz/src/readers.rs` (`readers::obj`).
#![no_main]

#[path = "../src/readers.rs"]
mod readers;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    readers::obj(data);
});
