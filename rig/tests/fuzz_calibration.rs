#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Fuzz tests of the DexYCB calibration YAML readers ([`parse_intrinsics`],
//! [`parse_extrinsics`]; `!!python/tuple` matrices) and their file size cap.
//!
//! Inputs are byte-level mutations of the seeds in `tests/corpus/{intrinsics,extrinsics}/`
//! (written by hand in DexYCB's layout) and raw bytes, as lossy UTF-8 text; see
//! `fit/tests/fuzz_support/mod.rs`. Every case must return (no panic, within the per-case
//! time cap) and every error must name the file.
//!
//! Longer runs: `PROPTEST_CASES=100000 cargo test --release -p dexrig-rig --test fuzz_calibration`.
//!
//! Deterministic in CI: a fixed seed (`RngSeed::Fixed`, through `fuzz_support::seeded`) and a
//! fixed case count; `PROPTEST_SEED` and `PROPTEST_CASES` opt in to other cases.

#[path = "../../fit/tests/fuzz_support/mod.rs"]
mod fuzz_support;

use std::sync::Arc;

use dexrig_rig::calibration::{parse_extrinsics, parse_intrinsics, MAX_CALIBRATION_BYTES};
use fuzz_support::{config, corpus, input, run_case, Tally};

const CASES: u32 = 1024;
const DIR: &str = env!("CARGO_MANIFEST_DIR");
const REGRESSIONS: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fuzz_calibration.proptest-regressions"
);

fn fuzz(reader: &'static str) {
    let tally = Arc::new(Tally::default());
    let t = tally.clone();
    let mut runner = proptest::test_runner::TestRunner::new(config(CASES, REGRESSIONS));
    runner
        .run(&input(corpus(DIR, reader)), move |bytes| {
            let t = t.clone();
            run_case(&bytes, move |b| {
                let text = String::from_utf8_lossy(&b);
                let msg = if reader == "intrinsics" {
                    let r = parse_intrinsics(&text, "fuzz_640x480.yml", 640, 480);
                    t.record(&r);
                    r.err().map(|e| e.to_string())
                } else {
                    let r = parse_extrinsics(&text, "fuzz_extrinsics.yml");
                    t.record(&r);
                    r.err().map(|e| e.to_string())
                };
                if let Some(m) = msg {
                    assert!(m.contains("fuzz_"), "error does not name the file: {m}");
                }
            })
        })
        .unwrap();
    let ok = tally.ok.load(std::sync::atomic::Ordering::Relaxed);
    let err = tally.err.load(std::sync::atomic::Ordering::Relaxed);
    eprintln!("{reader}: {ok} parsed, {err} refused with an error, 0 panics, 0 hangs");
    assert!(err > 0 && ok > 0, "{reader}: {ok} parsed, {err} refused");
}

#[test]
fn seeds_parse() {
    for s in corpus(DIR, "intrinsics") {
        parse_intrinsics(std::str::from_utf8(&s).unwrap(), "seed", 640, 480).unwrap();
    }
    for s in corpus(DIR, "extrinsics") {
        parse_extrinsics(std::str::from_utf8(&s).unwrap(), "seed").unwrap();
    }
}

#[test]
fn fuzz_intrinsics_yaml() {
    fuzz("intrinsics");
}

#[test]
fn fuzz_extrinsics_yaml() {
    fuzz("extrinsics");
}

/// Alias expansion ("billion laughs") and deep nesting are refused, not expanded.
#[test]
fn yaml_bombs_are_refused() {
    let mut bomb = String::from("a: &a [x, x, x, x, x, x, x, x, x, x]\n");
    for i in 0..12 {
        let prev = if i == 0 {
            "a".to_owned()
        } else {
            format!("b{}", i - 1)
        };
        bomb += &format!("b{i}: &b{i} [*{prev}, *{prev}, *{prev}, *{prev}, *{prev}, *{prev}, *{prev}, *{prev}, *{prev}, *{prev}]\n");
    }
    bomb += "extrinsics: {}\nmaster: '1'\n";
    let e = parse_extrinsics(&bomb, "bomb.yml").unwrap_err().to_string();
    assert!(e.contains("bomb.yml"), "{e}");
    let deep = format!("color: {}{}\n", "[".repeat(100_000), "]".repeat(100_000));
    let e = parse_intrinsics(&deep, "deep.yml", 640, 480)
        .unwrap_err()
        .to_string();
    assert!(e.contains("deep.yml"), "{e}");
}

/// Text over the cap is refused before it is parsed, naming the file and the cap.
#[test]
fn oversized_text_is_refused() {
    let seed = String::from_utf8(corpus(DIR, "intrinsics").remove(0)).unwrap();
    let big = format!("{seed}#{}\n", "x".repeat(MAX_CALIBRATION_BYTES));
    let e = parse_intrinsics(&big, "big.yml", 640, 480)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("big.yml") && e.contains("MAX_CALIBRATION_BYTES"),
        "{e}"
    );
    // The same file just under the cap parses.
    let ok = format!(
        "{seed}#{}\n",
        "x".repeat(MAX_CALIBRATION_BYTES - seed.len() - 2)
    );
    assert_eq!(ok.len(), MAX_CALIBRATION_BYTES);
    parse_intrinsics(&ok, "ok.yml", 640, 480).unwrap();
}
