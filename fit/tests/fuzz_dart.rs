#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Fuzz tests of the DART hand-model reader ([`load_dart_hand`]), the same harness as
//! `fuzz_mano.rs` (`tests/fuzz_support/mod.rs`: byte-level mutations of the seeds in
//! `tests/corpus/dart/` and raw bytes, each case in a worker thread with a hang detector, a
//! fixed seed and case count, so CI runs the same cases every time). Every case must return,
//! and every error must name the file it was given. The seed is a synthetic model in DART's
//! layout (five fingers of spheres and cylinders on a box palm), not DART's own file.
//!
//! Longer runs: `PROPTEST_CASES=100000 PROPTEST_SEED=random cargo test --release -p dexrig-fit
//! --test fuzz_dart`; a crash found there joins `fuzz_dart.proptest-regressions`.

mod fuzz_support;

use std::sync::Arc;

use dexrig_fit::hand::{load_dart_hand, Side};
use fuzz_support::{config, corpus, input, run_case, Tally};

const CASES: u32 = 1024;
const DIR: &str = env!("CARGO_MANIFEST_DIR");
const REGRESSIONS: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fuzz_dart.proptest-regressions"
);

fn check(bytes: Vec<u8>, tally: &Tally) {
    // The file reader refuses text that is not UTF-8 before parsing (named, as here).
    let Ok(text) = std::str::from_utf8(&bytes) else {
        tally.record(&Err::<(), ()>(()));
        return;
    };
    for side in [Side::Left, Side::Right] {
        let r = load_dart_hand(text, None, side, "fuzz-dart.xml");
        tally.record(&r);
        match r {
            Err(e) => assert!(
                e.to_string().contains("fuzz-dart.xml"),
                "error does not name the file: {e}"
            ),
            Ok((model, _)) => assert!(
                model
                    .v_template
                    .iter()
                    .chain(&model.joints_template)
                    .all(|v| v.iter().all(|x| x.is_finite())),
                "a model that loads is finite"
            ),
        }
    }
}

#[test]
fn seeds_load() {
    for (i, s) in corpus(DIR, "dart").iter().enumerate() {
        let text = std::str::from_utf8(s).unwrap();
        load_dart_hand(text, None, Side::Left, "seed.xml")
            .unwrap_or_else(|e| panic!("seed {i}: {e}"));
    }
}

#[test]
fn fuzz_dart_xml() {
    let tally = Arc::new(Tally::default());
    let t = tally.clone();
    let mut runner = proptest::test_runner::TestRunner::new(config(CASES, REGRESSIONS));
    runner
        .run(&input(corpus(DIR, "dart")), move |bytes| {
            let t = t.clone();
            run_case(&bytes, move |b| check(b, &t))
        })
        .unwrap();
    let ok = tally.ok.load(std::sync::atomic::Ordering::Relaxed);
    let err = tally.err.load(std::sync::atomic::Ordering::Relaxed);
    eprintln!("dart: {ok} loads, {err} refused with an error, 0 panics, 0 hangs");
    assert!(
        err > 0,
        "dart: no mutated input was refused; is the fuzzing real?"
    );
    assert!(
        ok > 0,
        "dart: no mutated input loaded; do the mutations reach the deep checks?"
    );
}
