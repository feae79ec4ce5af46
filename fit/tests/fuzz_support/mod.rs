//! Shared harness of the file-reader fuzz tests (`fit/tests/fuzz_mesh.rs`,
//! `fit/tests/fuzz_mano.rs`, `rig/tests/fuzz_{calibration,rig}.rs`,
//! `capture/tests/fuzz_{dexycb,replay}.rs`, `cli/tests/fuzz_bop.rs`; those outside `fit`
//! include this file with `#[path]`), and the one place that says how every proptest test of
//! the workspace is seeded ([`seeded`], also used by `fit/tests/{sdf_energy,wbvh}.rs`,
//! `salvage/tests/damage_proptest.rs` and `track/tests/fuzz_config.rs`).
//!
//! Inputs are byte-level mutations of a committed seed corpus (bit flips, byte replacements,
//! truncation, insertion of huge numbers and lengths as text and as little/big-endian
//! integers, duplication and deletion of chunks) and raw random bytes. Each case runs in a
//! worker thread: a panic is a failure (proptest shrinks it), and so is a case that does not
//! return within [`CASE_TIME_CAP`], a hang detector generous enough for a loaded 2-core box.
//!
//! **Deterministic by default.** Every test runs a fixed number of cases from a fixed RNG
//! seed, so CI runs the same inputs every time and a failure there reproduces. Exploring
//! other inputs is opt-in, from the environment:
//! - `PROPTEST_SEED=<u64>` (decimal or `0x…` hex): another fixed seed;
//!   `PROPTEST_SEED=random`: a fresh seed, printed to stderr so the run can be repeated;
//! - `PROPTEST_CASES=<n>`: another case count.
//!
//! proptest's own environment variables (`PROPTEST_RNG_SEED`, `PROPTEST_RNG_ALGORITHM`,
//! `PROPTEST_MAX_*`, …, which `Config::default()` reads) do not change which cases run:
//! [`seeded`] sets those fields itself.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Duration;

use proptest::prelude::*;
use proptest::sample::Index;
use proptest::test_runner::{Config, FileFailurePersistence, RngAlgorithm, RngSeed};

/// Wall-clock cap on one case (a hang detector, not a timing assertion).
pub const CASE_TIME_CAP: Duration = Duration::from_secs(20);

/// The RNG seed of every proptest test that does not name its own.
pub const DEFAULT_SEED: u64 = 0x0dec_5eed;

/// The seed to run from: `PROPTEST_SEED` if set (a u64, decimal or `0x` hex; `random` for
/// a fresh one, which is printed), else `default_seed`. An unreadable value panics (a
/// mistyped seed must not silently run the CI cases).
pub fn seed_from_env(default_seed: u64) -> u64 {
    let Ok(v) = std::env::var("PROPTEST_SEED") else {
        if std::env::var_os("PROPTEST_RNG_SEED").is_some() {
            eprintln!(
                "note: PROPTEST_RNG_SEED is ignored by dexrig's tests; set PROPTEST_SEED instead"
            );
        }
        return default_seed;
    };
    let v = v.trim();
    if v.eq_ignore_ascii_case("random") {
        let seed = fresh_seed();
        eprintln!("PROPTEST_SEED=random: running from seed PROPTEST_SEED={seed}");
        return seed;
    }
    let parsed = match v.strip_prefix("0x").or_else(|| v.strip_prefix("0X")) {
        Some(hex) => u64::from_str_radix(hex, 16),
        None => v.parse(),
    };
    parsed.unwrap_or_else(|e| panic!("PROPTEST_SEED={v:?}: not a u64 or \"random\" ({e})"))
}

/// A seed nobody chose: the OS-seeded `RandomState` hasher, mixed with the time and pid.
fn fresh_seed() -> u64 {
    use std::hash::{BuildHasher, Hasher};
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    h.write_u128(
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos()),
    );
    h.write_u32(std::process::id());
    h.finish()
}

/// The case count: `PROPTEST_CASES` if set (a positive u32), else `default_cases`.
pub fn cases_from_env(default_cases: u32) -> u32 {
    match std::env::var("PROPTEST_CASES") {
        Err(_) => default_cases,
        Ok(v) => match v.trim().parse::<u32>() {
            Ok(n) if n > 0 => n,
            _ => panic!("PROPTEST_CASES={v:?}: not a positive number of cases"),
        },
    }
}

/// A proptest configuration that runs `default_cases` cases from RNG seed `default_seed`
/// (ChaCha), unless `PROPTEST_CASES` / `PROPTEST_SEED` say otherwise. Everything else that
/// decides which cases run is set here, not taken from proptest's environment; failure
/// persistence is proptest's default (the test's `.proptest-regressions` file beside it).
pub fn seeded(default_cases: u32, default_seed: u64) -> Config {
    let base = Config::default();
    Config {
        cases: cases_from_env(default_cases),
        rng_seed: RngSeed::Fixed(seed_from_env(default_seed)),
        rng_algorithm: RngAlgorithm::ChaCha,
        max_local_rejects: 65_536,
        max_global_rejects: 1024,
        max_flat_map_regens: 1_000_000,
        max_default_size_range: 100,
        max_shrink_iters: u32::MAX,
        // Shrinking a slow case must end too.
        max_shrink_time: 120_000,
        fork: false,
        timeout: 0,
        ..base
    }
}

/// The fuzz tests' configuration: [`seeded`] with [`DEFAULT_SEED`]; failures are kept in
/// `regressions` (the test file's `<name>.proptest-regressions`, an absolute path) and
/// re-run first.
pub fn config(default_cases: u32, regressions: &'static str) -> Config {
    Config {
        failure_persistence: Some(Box::new(FileFailurePersistence::Direct(regressions))),
        ..seeded(default_cases, DEFAULT_SEED)
    }
}

/// The files of `<crate>/tests/corpus/<reader>/`, sorted by name; panics (failing the test)
/// if there are none, so a lost corpus cannot make the fuzz test vacuous.
pub fn corpus(manifest_dir: &str, reader: &str) -> Vec<Vec<u8>> {
    let dir = Path::new(manifest_dir)
        .join("tests")
        .join("corpus")
        .join(reader);
    let mut paths: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .collect();
    paths.sort();
    assert!(!paths.is_empty(), "{}: empty seed corpus", dir.display());
    paths.iter().map(|p| std::fs::read(p).unwrap()).collect()
}

/// Byte strings worth inserting: huge and boundary numbers as text, and as little- and
/// big-endian integers (lengths, counts, offsets).
fn interesting() -> Vec<Vec<u8>> {
    let mut v: Vec<Vec<u8>> = [
        "0",
        "-1",
        "1",
        "255",
        "65535",
        "65536",
        "2147483647",
        "2147483648",
        "4294967295",
        "4294967296",
        "18446744073709551615",
        "18446744073709551616",
        "-9223372036854775808",
        "99999999999999999999999999",
        "1e308",
        "1e309",
        "-1e308",
        "nan",
        "inf",
        ".nan",
        ".inf",
        "null",
        "[",
        "]",
        "{",
        "}",
        "\"",
        "'",
        ",",
        "\n",
        "\r\n",
        "\0",
        "&a ",
        "*a",
        "!!python/tuple",
    ]
    .iter()
    .map(|s| s.as_bytes().to_vec())
    .collect();
    for n in [
        0_u64,
        1,
        0x7f,
        0x80,
        0xff,
        0x7fff,
        0xffff,
        0x7fff_ffff,
        0x8000_0000,
        0xffff_ffff,
        u64::MAX,
    ] {
        v.push(n.to_le_bytes()[..4].to_vec());
        v.push(n.to_be_bytes()[4..].to_vec());
        v.push(n.to_le_bytes().to_vec());
        v.push(n.to_be_bytes().to_vec());
    }
    v
}

/// One byte-level edit.
#[derive(Debug, Clone)]
pub enum Mutation {
    /// Flip bit `bit` of the byte at `at`.
    FlipBit { at: Index, bit: u8 },
    /// Replace the byte at `at`.
    SetByte { at: Index, value: u8 },
    /// Cut the input at `at`.
    Truncate { at: Index },
    /// Insert an interesting byte string at `at`.
    Insert { at: Index, what: Index },
    /// Overwrite bytes at `at` with an interesting byte string.
    Overwrite { at: Index, what: Index },
    /// Copy `len` bytes from `from` and insert them `times` times at `to`.
    Duplicate {
        from: Index,
        len: usize,
        to: Index,
        times: usize,
    },
    /// Delete `len` bytes at `at`.
    Delete { at: Index, len: usize },
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        3 => (any::<Index>(), 0_u8..8).prop_map(|(at, bit)| Mutation::FlipBit { at, bit }),
        2 => (any::<Index>(), any::<u8>()).prop_map(|(at, value)| Mutation::SetByte { at, value }),
        1 => any::<Index>().prop_map(|at| Mutation::Truncate { at }),
        2 => (any::<Index>(), any::<Index>()).prop_map(|(at, what)| Mutation::Insert { at, what }),
        2 => (any::<Index>(), any::<Index>())
            .prop_map(|(at, what)| Mutation::Overwrite { at, what }),
        1 => (any::<Index>(), 1_usize..512, any::<Index>(), 1_usize..16).prop_map(
            |(from, len, to, times)| Mutation::Duplicate {
                from,
                len,
                to,
                times
            }
        ),
        1 => (any::<Index>(), 1_usize..256).prop_map(|(at, len)| Mutation::Delete { at, len }),
    ]
}

/// Applies `mutations` to a copy of `seed`.
pub fn apply(seed: &[u8], mutations: &[Mutation]) -> Vec<u8> {
    let table = interesting();
    let mut b = seed.to_vec();
    for m in mutations {
        let n = b.len();
        match m {
            Mutation::FlipBit { at, bit } if n > 0 => b[at.index(n)] ^= 1 << bit,
            Mutation::SetByte { at, value } if n > 0 => b[at.index(n)] = *value,
            Mutation::Truncate { at } => b.truncate(at.index(n + 1)),
            Mutation::Insert { at, what } => {
                let s = &table[what.index(table.len())];
                let at = at.index(n + 1);
                b.splice(at..at, s.iter().copied());
            }
            Mutation::Overwrite { at, what } if n > 0 => {
                let s = &table[what.index(table.len())];
                let at = at.index(n);
                for (i, &c) in s.iter().enumerate() {
                    if let Some(slot) = b.get_mut(at + i) {
                        *slot = c;
                    }
                }
            }
            Mutation::Duplicate {
                from,
                len,
                to,
                times,
            } if n > 0 => {
                let from = from.index(n);
                let chunk = b[from..(from + len).min(n)].to_vec();
                let to = to.index(n + 1);
                let rep: Vec<u8> = chunk
                    .iter()
                    .copied()
                    .cycle()
                    .take(chunk.len() * times)
                    .collect();
                b.splice(to..to, rep);
            }
            Mutation::Delete { at, len } if n > 0 => {
                let at = at.index(n);
                b.drain(at..(at + len).min(n));
            }
            _ => {}
        }
    }
    b
}

/// Fuzz inputs: a seed of `seeds` with 1–8 mutations (5 in 6 cases), or up to 4 KiB of raw
/// random bytes (1 in 6).
pub fn input(seeds: Vec<Vec<u8>>) -> impl Strategy<Value = Vec<u8>> {
    let n = seeds.len();
    let mutated = (0..n, prop::collection::vec(mutation(), 1..8))
        .prop_map(move |(i, ms)| apply(&seeds[i], &ms));
    prop_oneof![
        5 => mutated,
        1 => prop::collection::vec(any::<u8>(), 0..4096),
    ]
}

/// Runs `reader` on `bytes` in a worker thread. `Err` (a proptest failure, which shrinks)
/// if it panics or does not return within [`CASE_TIME_CAP`]; a hung worker is left behind.
pub fn run_case<F>(bytes: &[u8], reader: F) -> Result<(), TestCaseError>
where
    F: FnOnce(Vec<u8>) + Send + 'static,
{
    let (tx, rx) = mpsc::channel();
    let owned = bytes.to_vec();
    std::thread::Builder::new()
        .name("fuzz-case".into())
        .spawn(move || {
            reader(owned);
            let _ = tx.send(());
        })
        .map_err(|e| TestCaseError::fail(format!("cannot spawn the worker: {e}")))?;
    match rx.recv_timeout(CASE_TIME_CAP) {
        Ok(()) => Ok(()),
        Err(mpsc::RecvTimeoutError::Disconnected) => Err(TestCaseError::fail(format!(
            "the reader panicked on {} bytes",
            bytes.len()
        ))),
        Err(mpsc::RecvTimeoutError::Timeout) => Err(TestCaseError::fail(format!(
            "the reader did not return within {CASE_TIME_CAP:?} on {} bytes (hang?)",
            bytes.len()
        ))),
    }
}

/// A fresh temporary folder for one test (`<tmp>/dexrig-fuzz-<tag>-<pid>`).
pub fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dexrig-fuzz-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Counts, shared between cases, of what the readers returned (checked at the end so a
/// test whose reader refuses everything, or accepts everything, shows it).
#[derive(Debug, Default)]
pub struct Tally {
    pub ok: std::sync::atomic::AtomicUsize,
    pub err: std::sync::atomic::AtomicUsize,
}

impl Tally {
    pub fn record<T, E>(&self, r: &Result<T, E>) {
        let c = if r.is_ok() { &self.ok } else { &self.err };
        c.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    }
}
