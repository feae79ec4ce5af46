#![allow(clippy::unwrap_used, clippy::expect_used)]
//! A bounded fuzz test of the daemon's TOML configuration reader (`config::parse`): byte-level
//! mutations (bit flips, byte replacements, insertions, deletions, repeated chunks, spliced
//! tokens such as `1e308`, `-1`, `nan`, `[[`) of the committed seed corpus in
//! `tests/corpus/`, a fixed number of cases, each run on its own thread under a time cap (a
//! hang detector, not a speed test). Every case must return Ok or an error: no panic, no hang.
//!
//! Deterministic in CI: a fixed seed (`RngSeed::Fixed`, through `fuzz_support::seeded`) and a
//! fixed case count; `PROPTEST_SEED` and `PROPTEST_CASES` opt in to other cases.

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Duration;

use proptest::prelude::*;

#[path = "../../fit/tests/fuzz_support/mod.rs"]
mod fuzz_support;

/// Cases per run (CI budget).
const CASES: u32 = 512;

/// One case's cap: a hang detector, far above a parse's time even on a loaded 2-core box.
const CASE_CAP: Duration = Duration::from_secs(20);

fn corpus_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/corpus")
}

/// The seeds: (name, text, parses).
fn seeds() -> Vec<(&'static str, &'static str, bool)> {
    vec![
        ("minimal.toml", include_str!("corpus/minimal.toml"), true),
        (
            "example-sim.toml",
            include_str!("corpus/example-sim.toml"),
            true,
        ),
        (
            "every-key.toml",
            include_str!("corpus/every-key.toml"),
            true,
        ),
        ("errors.toml", include_str!("corpus/errors.toml"), false),
        (
            "fitd.example.toml",
            include_str!("../../systemd/fitd.example.toml"),
            false,
        ),
    ]
}

/// Tokens spliced in: numbers at and past the ranges, TOML structure.
const TOKENS: &[&str] = &[
    "1e308",
    "-1",
    "0",
    "nan",
    "inf",
    "-inf",
    "100000",
    "18446744073709551615",
    "9223372036854775808",
    "1e-300",
    "\"",
    "'",
    "[",
    "]",
    "[[",
    "]]",
    "{",
    "}",
    "=",
    ",",
    "\n",
    "#",
    "[[object]]\n",
    "[solver]\n",
    "threads = ",
    "rotate_mb = ",
    "\u{0}",
    "\u{feff}",
    "é",
];

#[derive(Debug, Clone)]
enum Mutation {
    Flip(usize, u8),
    Set(usize, u8),
    Insert(usize, u8),
    Delete(usize, usize),
    Repeat(usize, usize, usize),
    Token(usize, usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<usize>(), 0u8..8).prop_map(|(p, b)| Mutation::Flip(p, b)),
        (any::<usize>(), any::<u8>()).prop_map(|(p, b)| Mutation::Set(p, b)),
        (any::<usize>(), any::<u8>()).prop_map(|(p, b)| Mutation::Insert(p, b)),
        (any::<usize>(), 1usize..64).prop_map(|(p, n)| Mutation::Delete(p, n)),
        (any::<usize>(), 1usize..64, 1usize..16).prop_map(|(p, n, k)| Mutation::Repeat(p, n, k)),
        (any::<usize>(), 0..TOKENS.len()).prop_map(|(p, t)| Mutation::Token(p, t)),
    ]
}

fn apply(seed: &[u8], muts: &[Mutation]) -> Vec<u8> {
    let mut b = seed.to_vec();
    for m in muts {
        let len = b.len().max(1);
        match *m {
            Mutation::Flip(p, bit) => {
                if !b.is_empty() {
                    b[p % len] ^= 1 << bit;
                }
            }
            Mutation::Set(p, v) => {
                if !b.is_empty() {
                    b[p % len] = v;
                }
            }
            Mutation::Insert(p, v) => b.insert(p % (b.len() + 1), v),
            Mutation::Delete(p, n) => {
                if !b.is_empty() {
                    let s = p % len;
                    let e = (s + n).min(b.len());
                    b.drain(s..e);
                }
            }
            Mutation::Repeat(p, n, k) => {
                if !b.is_empty() {
                    let s = p % len;
                    let e = (s + n).min(b.len());
                    let chunk: Vec<u8> = b[s..e].to_vec();
                    for _ in 0..k {
                        b.splice(e..e, chunk.iter().copied());
                    }
                }
            }
            Mutation::Token(p, t) => {
                let at = p % (b.len() + 1);
                b.splice(at..at, TOKENS[t].bytes());
            }
        }
    }
    b
}

/// Parses `text` on its own thread: `Ok(true)` accepted, `Ok(false)` refused with an error;
/// `Err` for a panic or a hang (no answer within [`CASE_CAP`]).
fn parse_capped(text: String) -> Result<bool, String> {
    let (tx, rx) = mpsc::channel();
    let base = corpus_dir();
    std::thread::Builder::new()
        .name("fuzz-case".into())
        .spawn(move || {
            let r = std::panic::catch_unwind(|| {
                match dexrig_track::config::parse(&text, "fuzz.toml", &base) {
                    Ok(_) => true,
                    Err(e) => {
                        // Errors name the file.
                        assert!(e.to_string().contains("fuzz.toml"), "{e}");
                        false
                    }
                }
            });
            let _ = tx.send(r.map_err(|p| {
                p.downcast_ref::<String>()
                    .cloned()
                    .or_else(|| p.downcast_ref::<&str>().map(|s| (*s).to_owned()))
                    .unwrap_or_default()
            }));
        })
        .expect("spawn");
    match rx.recv_timeout(CASE_CAP) {
        Ok(Ok(accepted)) => Ok(accepted),
        Ok(Err(panic)) => Err(format!("panicked: {panic}")),
        Err(_) => Err(format!("no answer within {} s", CASE_CAP.as_secs())),
    }
}

#[test]
fn the_seeds_parse_as_expected() {
    for (name, text, ok) in seeds() {
        let r = parse_capped(text.to_owned()).unwrap();
        assert_eq!(r, ok, "{name}");
    }
}

static ACCEPTED: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
static REFUSED: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);

proptest! {
    // The same cases every run (CI); `PROPTEST_SEED` / `PROPTEST_CASES` explore others
    // (see fit/tests/fuzz_support/mod.rs).
    #![proptest_config(ProptestConfig {
        failure_persistence: None,
        max_shrink_iters: 64,
        ..fuzz_support::seeded(CASES, 0x0dec_f17d)
    })]

    #[test]
    fn mutated_configs_never_panic_or_hang(
        seed in 0usize..5,
        muts in proptest::collection::vec(mutation(), 1..12),
    ) {
        let seeds = seeds();
        let (name, text, _) = seeds[seed % seeds.len()];
        let bytes = apply(text.as_bytes(), &muts);
        let mutated = String::from_utf8_lossy(&bytes).into_owned();
        match parse_capped(mutated.clone()) {
            Ok(true) => {
                ACCEPTED.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            }
            Ok(false) => {
                REFUSED.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            }
            Err(e) => {
                return Err(TestCaseError::fail(format!("{name} mutated ({muts:?}): {e}\n{mutated}")));
            }
        }
        let (a, r) = (
            ACCEPTED.load(std::sync::atomic::Ordering::Relaxed),
            REFUSED.load(std::sync::atomic::Ordering::Relaxed),
        );
        let cases = fuzz_support::cases_from_env(CASES);
        if a + r == cases {
            eprintln!("fuzz_config: {cases} cases, {a} accepted, {r} refused with an error, 0 panics, 0 hangs");
        }
    }
}
