#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Fuzz test of the MCAP replay reader ([`ReplaySource`]: the scan in `open`, then playback
//! of every frame), in-process, on byte-level mutations of the seed recordings in
//! `tests/corpus/replay/` (written by this file's ignored `write_corpus` test with the
//! recording layout of `dexrig-fitd`'s logger: zstd, lz4 and unchunked, one and two cameras,
//! one cut short) and raw bytes; see `fit/tests/fuzz_support/mod.rs` for the mutations.
//!
//! Every case must return within the per-case time cap (a hang detector) without a panic or
//! an abort (an abort would kill this test), a frame size may never exceed `MAX_PIXELS`, and
//! the process's peak RSS over all cases must stay under 1 GiB (no header-driven allocation).
//!
//! Longer runs: `PROPTEST_CASES=100000 cargo test --release -p dexrig-capture --test fuzz_replay`.
//!
//! Deterministic in CI: a fixed seed (`RngSeed::Fixed`, through `fuzz_support::seeded`) and a
//! fixed case count; `PROPTEST_SEED` and `PROPTEST_CASES` opt in to other cases.

#[path = "../../fit/tests/fuzz_support/mod.rs"]
mod fuzz_support;
mod rec_support;

use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

use dexrig_capture::replay::{Pacing, ReplayConfig, ReplaySource};
use dexrig_capture::{Source, SourceError};
use fuzz_support::{config, corpus, input, run_case, temp_dir, Tally};
use rec_support::Rec;

const CASES: u32 = 256;
const DIR: &str = env!("CARGO_MANIFEST_DIR");
const REGRESSIONS: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fuzz_replay.proptest-regressions"
);

/// Opens `path` and plays every frame; `Ok(frames)` or the first error's text.
fn replay(path: &Path) -> Result<usize, String> {
    let mut c = ReplayConfig::new(path);
    c.pacing = Pacing::Fast;
    c.linger = Duration::ZERO;
    c.truth = true;
    let mut s = ReplaySource::open(c).map_err(|e| e.to_string())?;
    let info = s.info();
    let n = info.width as usize * info.height as usize;
    assert!(
        n > 0 && n <= dexrig_ipc_schema::MAX_PIXELS,
        "frame size {}x{}",
        info.width,
        info.height
    );
    let mut out = vec![0u16; n];
    for slot in 0..100_000u64 {
        match s.next_frame(slot, &mut out) {
            Ok(_) => {
                let _ = s.truth(slot);
            }
            Err(SourceError::End { .. }) => return Ok(slot as usize),
            Err(e) => return Err(e.to_string()),
        }
    }
    Err("more than 100000 frames from a small file".into())
}

/// Peak resident set of this process (bytes), from /proc/self/status.
fn peak_rss() -> u64 {
    let s = std::fs::read_to_string("/proc/self/status").unwrap();
    s.lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .map_or(0, |kb| kb * 1024)
}

#[test]
fn seeds_replay() {
    let dir = temp_dir("replay-seeds");
    let mut played = 0;
    for (k, s) in corpus(DIR, "replay").iter().enumerate() {
        let p = dir.join(format!("seed{k}.mcap"));
        std::fs::write(&p, s).unwrap();
        played += replay(&p).unwrap();
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert!(played > 0);
}

#[test]
fn fuzz_replay_reader() {
    let dir = Arc::new(temp_dir("replay"));
    let tally = Arc::new(Tally::default());
    let frames = Arc::new(AtomicUsize::new(0));
    let case = Arc::new(AtomicUsize::new(0));
    let (t, f, d, c) = (tally.clone(), frames.clone(), dir.clone(), case.clone());
    let mut runner = proptest::test_runner::TestRunner::new(config(CASES, REGRESSIONS));
    runner
        .run(&input(corpus(DIR, "replay")), move |bytes| {
            let (t, f) = (t.clone(), f.clone());
            let p = d.join(format!("case{}.mcap", c.fetch_add(1, Ordering::Relaxed)));
            run_case(&bytes, move |b| {
                std::fs::write(&p, &b).unwrap();
                let r = replay(&p);
                let _ = std::fs::remove_file(&p);
                t.record(&r);
                match r {
                    Ok(n) => {
                        f.fetch_add(n, Ordering::Relaxed);
                    }
                    Err(m) => assert!(m.contains(".mcap"), "error does not name the file: {m}"),
                }
            })
        })
        .unwrap();
    let _ = std::fs::remove_dir_all(&*dir);
    let ok = tally.ok.load(Ordering::Relaxed);
    let err = tally.err.load(Ordering::Relaxed);
    let rss = peak_rss();
    eprintln!(
        "replay: {} cases: {ok} replayed ({} frames), {err} refused with an error, 0 panics, 0 hangs; peak RSS {:.0} MiB",
        ok + err,
        frames.load(Ordering::Relaxed),
        rss as f64 / (1 << 20) as f64
    );
    assert!(ok > 0 && err > 0, "{ok} replayed, {err} refused");
    assert!(rss < 1 << 30, "peak RSS {rss} bytes");
}

/// Regenerates `tests/corpus/replay/` (run by hand: `cargo test --release -p dexrig-capture
/// --test fuzz_replay -- --ignored write_corpus`).
#[test]
#[ignore]
fn write_corpus() {
    let dir = Path::new(DIR).join("tests/corpus/replay");
    std::fs::create_dir_all(&dir).unwrap();
    let small = |frames, cameras, compression, chunk| Rec {
        frames,
        width: 16,
        height: 12,
        cameras,
        compression,
        chunk,
        ..Rec::default()
    };
    let zstd = rec_support::recording(&small(4, 2, Some(mcap::Compression::Zstd), Some(1024)));
    std::fs::write(dir.join("two-cameras-zstd.mcap"), &zstd).unwrap();
    std::fs::write(dir.join("cut-zstd.mcap"), &zstd[..zstd.len() * 6 / 10]).unwrap();
    let lz4 = rec_support::recording(&small(3, 1, Some(mcap::Compression::Lz4), Some(2048)));
    std::fs::write(dir.join("one-camera-lz4.mcap"), lz4).unwrap();
    let plain = rec_support::recording(&small(2, 1, None, Some(4096)));
    std::fs::write(dir.join("one-camera-uncompressed.mcap"), plain).unwrap();
    let unchunked = rec_support::recording(&small(2, 1, None, None));
    std::fs::write(dir.join("one-camera-unchunked.mcap"), unchunked).unwrap();
}
