#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Fuzz test of the rig file reader ([`load_rig`]: the TOML, the ranges of `rig::limits`,
//! and the calibration files it refers to) on byte-level mutations of the rig files in
//! `tests/corpus/rig/` (as lossy UTF-8 text) and raw bytes; see
//! `fit/tests/fuzz_support/mod.rs` for the mutations. The calibration the seeds refer to is
//! written by the test beside each case's rig file.
//!
//! Every case must return within the per-case time cap without a panic; an error must name
//! a file; a rig that loads must be within the limits (fps, image size, serials).
//!
//! Longer runs: `PROPTEST_CASES=100000 cargo test --release -p dexrig-rig --test fuzz_rig`.
//!
//! Deterministic in CI: a fixed seed (`RngSeed::Fixed`, through `fuzz_support::seeded`) and a
//! fixed case count; `PROPTEST_SEED` and `PROPTEST_CASES` opt in to other cases.

#[path = "../../fit/tests/fuzz_support/mod.rs"]
mod fuzz_support;

use std::sync::atomic::Ordering;
use std::sync::Arc;

use dexrig_rig::calibration::load_rig;
use dexrig_rig::limits;
use fuzz_support::{config, corpus, input, run_case, temp_dir, Tally};

const CASES: u32 = 256;
const DIR: &str = env!("CARGO_MANIFEST_DIR");
const REGRESSIONS: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fuzz_rig.proptest-regressions"
);

const SERIALS: [&str; 2] = ["836212060125", "840412060917"];
const EXT: &str = "extrinsics:\n  '836212060125': !!python/tuple [1.0, 0.0, 0.0, 0.1, 0.0, 1.0, 0.0, 0.2, 0.0, 0.0, 1.0, 0.3]\n  '840412060917': !!python/tuple [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]\nmaster: '840412060917'\n";
const INTR: &str = "color:\n  fx: 616.3\n  fy: 616.2\n  ppx: 313.0\n  ppy: 238.0\n";

/// A folder with the calibration the seeds refer to.
fn calibration_dir(tag: &str) -> std::path::PathBuf {
    let dir = temp_dir(tag);
    std::fs::create_dir_all(dir.join("intrinsics")).unwrap();
    std::fs::write(dir.join("extrinsics.yml"), EXT).unwrap();
    for s in SERIALS {
        for (w, h) in [(640, 480), (1280, 720), (320, 240)] {
            std::fs::write(dir.join(format!("intrinsics/{s}_{w}x{h}.yml")), INTR).unwrap();
        }
    }
    dir
}

#[test]
fn seeds_load() {
    let dir = calibration_dir("rig-seeds");
    for (k, s) in corpus(DIR, "rig").iter().enumerate() {
        let p = dir.join(format!("seed{k}.toml"));
        std::fs::write(&p, s).unwrap();
        let rig = load_rig(&p).unwrap();
        assert!(!rig.cameras.is_empty());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn fuzz_rig_file() {
    let dir = Arc::new(calibration_dir("rig"));
    let tally = Arc::new(Tally::default());
    let case = Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let (t, d, c) = (tally.clone(), dir.clone(), case.clone());
    let mut runner = proptest::test_runner::TestRunner::new(config(CASES, REGRESSIONS));
    runner
        .run(&input(corpus(DIR, "rig")), move |bytes| {
            let t = t.clone();
            let d = d.clone();
            let p = d.join(format!("case{}.toml", c.fetch_add(1, Ordering::Relaxed)));
            run_case(&bytes, move |b| {
                std::fs::write(&p, String::from_utf8_lossy(&b).as_bytes()).unwrap();
                let r = load_rig(&p);
                let _ = std::fs::remove_file(&p);
                t.record(&r);
                match r {
                    Ok(rig) => {
                        assert!((limits::MIN_FPS..=limits::MAX_FPS).contains(&rig.fps));
                        for cam in &rig.cameras {
                            let k = &cam.intrinsics;
                            assert!(u64::from(k.width) * u64::from(k.height) <= limits::MAX_PIXELS);
                            assert!(limits::check_serial(&cam.serial, "x").is_ok());
                            assert!(k.fx > 0.0 && k.fy > 0.0 && k.fx.is_finite());
                        }
                    }
                    Err(e) => {
                        let m = e.to_string();
                        let d = d.display().to_string();
                        assert!(
                            m.contains(".toml")
                                || m.contains(".yml")
                                || m.contains(&d)
                                || m.starts_with('/'),
                            "error names no file: {m}"
                        );
                    }
                }
            })
        })
        .unwrap();
    let _ = std::fs::remove_dir_all(&*dir);
    let ok = tally.ok.load(Ordering::Relaxed);
    let err = tally.err.load(Ordering::Relaxed);
    eprintln!(
        "rig: {} cases: {ok} loaded, {err} refused with an error, 0 panics, 0 hangs",
        ok + err
    );
    assert!(ok > 0 && err > 0, "{ok} loaded, {err} refused");
}
