#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Property tests: cut a recording at any byte, or overwrite random byte ranges with random
//! values, and recover it. Recovery never panics; the output is a valid MCAP with a summary
//! that the mcap crate's normal reader reads; every chunk that the damage left untouched has
//! all its messages recovered; verified messages are exactly original ones; the counts of
//! what was lost never exceed what really was.

mod common;

use std::sync::OnceLock;

use common::*;
use proptest::prelude::*;
use proptest::sample::Index;

#[path = "../../fit/tests/fuzz_support/mod.rs"]
mod fuzz_support;

struct Fixture {
    file: Vec<u8>,
    chunks: Vec<ChunkInfo>,
    summary_start: u64,
    all: std::collections::BTreeSet<Msg>,
}

fn fixture(comp: usize) -> &'static Fixture {
    static F: OnceLock<Vec<Fixture>> = OnceLock::new();
    &F.get_or_init(|| {
        ALL.iter()
            .map(|&c| {
                let file = recording(c);
                Fixture {
                    chunks: chunks(&file),
                    summary_start: summary_start(&file),
                    all: set(&messages(&file)),
                    file,
                }
            })
            .collect()
    })[comp]
}

/// Recovers `damaged` (both through `recover` into a file and through the iterator) and
/// checks everything that must hold whatever the damage; `intact` says which of the
/// original's chunks must be recovered in full; `exact_bytes`: the damage changed no byte
/// (a cut), so even unverified messages must be original ones.
fn check(
    f: &Fixture,
    damaged: &[u8],
    intact: &dyn Fn(&ChunkInfo) -> bool,
    exact_bytes: bool,
    magic_touched: bool,
) -> Result<(), TestCaseError> {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("case.mcap");
    let output = dir.path().join("case.fixed.mcap");
    std::fs::write(&input, damaged).unwrap();
    let report = match dexrig_salvage::recover(&input, &output) {
        Ok(r) => r,
        // Only a file whose magic (and its Header and trailing magic) were overwritten may
        // stop being MCAP at all.
        Err(dexrig_salvage::SalvageError::NotMcap { .. }) if magic_touched => return Ok(()),
        Err(e) => return Err(TestCaseError::fail(format!("recover failed: {e}"))),
    };
    let out = std::fs::read(&output).unwrap();
    let got = set(&check_valid_output(&out, &report));
    let (verified, unverified, report2) = salvage_in_memory(damaged);
    prop_assert_eq!(&report, &report2);
    prop_assert_eq!(verified.len() + unverified.len(), got.len());
    prop_assert_eq!(unverified.len() as u64, report.messages_unverified);

    // Every message of every untouched chunk is recovered.
    for (i, c) in f.chunks.iter().enumerate() {
        if intact(c) {
            for m in &c.messages {
                prop_assert!(
                    got.contains(m),
                    "chunk {} [{}, {}) untouched but message {:?} lost; {:#?}",
                    i,
                    c.start,
                    c.end,
                    (&m.0, m.1),
                    report
                );
            }
        }
    }
    // Verified messages are original messages, byte for byte.
    for m in &verified {
        prop_assert!(
            f.all.contains(m),
            "verified message not in the original: {:?}",
            (&m.0, m.1)
        );
    }
    // Unverified ones too when the bytes are not changed (a cut only).
    if exact_bytes {
        for m in &unverified {
            prop_assert!(f.all.contains(m));
        }
    }
    // Counts.
    let total = f.all.len() as u64;
    prop_assert_eq!(report.bytes_total, damaged.len() as u64);
    prop_assert!(report.bytes_lost <= report.bytes_total);
    prop_assert!(
        report.messages_recovered + report.messages_lost <= total || !f.all.is_superset(&got),
        "recovered {} + lost {} > {}: {:#?}",
        report.messages_recovered,
        report.messages_lost,
        total,
        report
    );
    if !report.messages_lost_is_lower_bound && f.all.is_superset(&got) {
        prop_assert_eq!(report.messages_recovered + report.messages_lost, total);
    }
    prop_assert!(
        report.chunks_recovered + report.chunks_lost <= f.chunks.len() as u64,
        "{:#?}",
        report
    );
    prop_assert!(report.errors.len() <= dexrig_salvage::MAX_REPORTED_ERRORS);
    prop_assert!(report.errors.len() as u64 <= report.errors_total);
    Ok(())
}

proptest! {
    // A fixed seed and case count (CI); `PROPTEST_SEED` / `PROPTEST_CASES` explore others.
    #![proptest_config(fuzz_support::seeded(64, 0x5a17_a9e0))]

    #[test]
    fn truncated_anywhere(comp in 0usize..3, cut in any::<Index>()) {
        let f = fixture(comp);
        let cut = cut.index(f.file.len() + 1);
        let damaged = &f.file[..cut];
        check(f, damaged, &|c| c.end <= cut as u64, true, false)?;
    }

    #[test]
    fn overwritten_ranges(
        comp in 0usize..3,
        ranges in prop::collection::vec(
            (any::<Index>(), prop::collection::vec(any::<u8>(), 1..=64)),
            1..=4,
        ),
    ) {
        let f = fixture(comp);
        let mut damaged = f.file.clone();
        let mut touched = Vec::new();
        for (at, bytes) in &ranges {
            let start = at.index(damaged.len());
            let end = (start + bytes.len()).min(damaged.len());
            damaged[start..end].copy_from_slice(&bytes[..end - start]);
            touched.push((start as u64, end as u64));
        }
        let untouched = |a: u64, b: u64| touched.iter().all(|&(s, e)| e <= a || s >= b);
        // Channels are defined in the first chunk, and repeated in the summary.
        let first = &f.chunks[0];
        let channels_known = untouched(first.start, first.end)
            || untouched(f.summary_start, f.file.len() as u64);
        let intact = |c: &ChunkInfo| channels_known && untouched(c.start, c.end);
        check(f, &damaged, &intact, false, !untouched(0, 8))?;
    }

    #[test]
    fn garbage_after_the_magic(body in prop::collection::vec(any::<u8>(), 0..4096)) {
        let mut file = mcap::MAGIC.to_vec();
        file.extend(&body);
        let dir = tempfile::tempdir().unwrap();
        let (report, out) = recover_bytes(dir.path(), "garbage", &file);
        check_valid_output(&out, &report);
        prop_assert_eq!(report.bytes_total, file.len() as u64);
    }

    /// Records with valid headers but random bodies: what a scanner meets most.
    #[test]
    fn plausible_records_with_random_bodies(
        recs in prop::collection::vec(
            (1u8..=0x0f, prop::collection::vec(any::<u8>(), 0..300)),
            1..20,
        ),
    ) {
        let mut file = mcap::MAGIC.to_vec();
        for (op, body) in &recs {
            file.push(*op);
            file.extend((body.len() as u64).to_le_bytes());
            file.extend(body);
        }
        let dir = tempfile::tempdir().unwrap();
        let (report, out) = recover_bytes(dir.path(), "plausible", &file);
        check_valid_output(&out, &report);
    }
}
