//! cargo-fuzz target `gltf`: see `fuzz/src/readers.rs` (`readers::gltf`).
#![no_main]

#[path = "../src/readers.rs"]
mod readers;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    readers::gltf(data);
});
