#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Recovery of complete, cut, killed and corrupted recordings, checked against what the mcap
//! crate's own reader says about the original.

mod common;

use common::*;
use dexrig_salvage::{recover, SalvageError, Salvaged, Salvager};

#[test]
fn complete_files_recover_every_message() {
    let dir = tempfile::tempdir().unwrap();
    for comp in ALL {
        let file = recording(comp);
        let original = messages(&file);
        assert_eq!(original.len() as u64, 3 * PER_TOPIC);
        let chunks = chunks(&file);
        assert!(chunks.len() >= 30, "{comp:?}: only {} chunks", chunks.len());
        eprintln!("{comp:?}: {} bytes, {} chunks", file.len(), chunks.len());

        let (report, out) = recover_bytes(dir.path(), &format!("{comp:?}"), &file);
        assert!(report.is_clean(), "{comp:?}: {report:#?}");
        assert!(report.had_summary);
        assert_eq!(report.errors_total, 0, "{:?}", report.errors);
        assert!(!report.messages_lost_is_lower_bound);
        assert_eq!(report.messages_recovered, 3 * PER_TOPIC);
        assert_eq!(report.messages_unverified, 0, "every chunk has a CRC");
        assert_eq!(report.chunks_recovered, chunks.len() as u64);
        assert_eq!(report.bytes_total, file.len() as u64);
        assert_eq!(report.schemas, 2);
        assert_eq!(report.channels, 3);
        assert_eq!(report.metadata_recovered, 1);
        assert_eq!(report.attachments_recovered, 1);
        for t in TOPICS {
            assert_eq!(report.topics.get(t), Some(&PER_TOPIC), "{t}");
        }

        let got = check_valid_output(&out, &report);
        // Same messages, same order (the writer keeps file order).
        assert_eq!(got, original, "{comp:?}");

        // Schemas, channel metadata, profile, metadata and attachment survive.
        let summary = mcap::Summary::read(&out).unwrap().unwrap();
        let depth = summary
            .channels
            .values()
            .find(|c| c.topic == TOPICS[0])
            .unwrap();
        assert_eq!(
            depth.metadata.get("serial").map(String::as_str),
            Some("sim00")
        );
        let schema = depth.schema.as_ref().unwrap();
        assert_eq!(schema.name, "dexrig.Depth");
        assert_eq!(&schema.data[..], br#"{"type":"object"}"#);
        let stats_channel = summary
            .channels
            .values()
            .find(|c| c.topic == TOPICS[2])
            .unwrap();
        assert!(stats_channel.schema.is_none());
        assert_eq!(summary.metadata_indexes.len(), 1);
        let md = mcap::read::metadata(&out, &summary.metadata_indexes[0]).unwrap();
        assert_eq!(md.name, "calibration");
        assert_eq!(md.metadata.get("rig").map(String::as_str), Some("test"));
        assert_eq!(summary.attachment_indexes.len(), 1);
        let at = mcap::read::attachment(&out, &summary.attachment_indexes[0]).unwrap();
        assert_eq!(at.name, "notes.txt");
        assert_eq!(&at.data[..], b"a small attachment");
        let mut lr = mcap::read::LinearReader::new(&out).unwrap();
        match lr.next().unwrap().unwrap() {
            mcap::records::Record::Header(h) => assert_eq!(h.profile, "dexrig-test"),
            r => panic!("first record {r:?}"),
        }
    }
}

#[test]
fn report_serializes_to_json() {
    let dir = tempfile::tempdir().unwrap();
    let (report, _) = recover_bytes(dir.path(), "j", &recording(Comp::Lz4));
    let v = serde_json::to_value(&report).unwrap();
    for key in [
        "messages_recovered",
        "messages_lost",
        "chunks_recovered",
        "chunks_lost",
        "bytes_total",
        "bytes_lost",
        "had_summary",
        "topics",
        "errors",
    ] {
        assert!(v.get(key).is_some(), "{key} missing in {v}");
    }
    assert_eq!(v["topics"][TOPICS[1]], PER_TOPIC);
}

/// The 17-byte file that makes the mcap crate's reader abort ("memory allocation of
/// 1152921504606846993 bytes failed"): magic, then a record claiming 2^60 bytes.
#[test]
fn huge_first_record_length_is_a_clean_result() {
    let dir = tempfile::tempdir().unwrap();
    for opcode in [0x01u8, 0x03, 0x04, 0x05, 0x06, 0x09, 0x0c, 0x42, 0x99] {
        let mut file = mcap::MAGIC.to_vec();
        file.push(opcode);
        file.extend((1u64 << 60).to_le_bytes());
        assert_eq!(file.len(), 17);
        let (report, out) = recover_bytes(dir.path(), &format!("huge{opcode}"), &file);
        assert_eq!(report.messages_recovered, 0);
        assert_eq!(report.bytes_total, 17);
        assert_eq!(report.bytes_lost, 9, "{report:#?}");
        assert!(!report.had_summary);
        assert!(
            report.errors[0].starts_with("offset 8:"),
            "{:?}",
            report.errors
        );
        check_valid_output(&out, &report);
    }
}

/// Flipped bytes inside a compressed chunk (the mcap crate panics with "capacity overflow"
/// while decompressing it): that chunk is lost, every other chunk (those after it too) is
/// recovered.
#[test]
fn flipped_bytes_in_a_compressed_chunk_lose_that_chunk_only() {
    let dir = tempfile::tempdir().unwrap();
    for comp in [Comp::Zstd, Comp::Lz4, Comp::None] {
        let file = recording(comp);
        let chunks = chunks(&file);
        let victim = &chunks[chunks.len() / 3];
        let mut bad = file.clone();
        let mid = ((victim.start + victim.end) / 2) as usize;
        for b in &mut bad[mid - 10..mid + 10] {
            *b ^= 0xff;
        }
        let (report, out) = recover_bytes(dir.path(), &format!("flip{comp:?}"), &bad);
        let got = set(&check_valid_output(&out, &report));
        let mut expected = set(&messages(&file));
        for m in &victim.messages {
            expected.remove(m);
        }
        assert_eq!(got, expected, "{comp:?}: {report:#?}");
        assert_eq!(report.chunks_lost, 1);
        assert_eq!(report.chunks_recovered, chunks.len() as u64 - 1);
        assert_eq!(report.messages_lost, victim.messages.len() as u64);
        assert!(report.had_summary);
        assert!(!report.messages_lost_is_lower_bound);
        assert_eq!(report.bytes_lost, victim.end - victim.start);
        let want = format!("offset {}: chunk lost:", victim.start);
        assert!(
            report.errors.iter().any(|e| e.starts_with(&want)),
            "{:?}",
            report.errors
        );
    }
}

/// Without a summary, the message indexes after a lost chunk count its messages: once for a
/// chunk whose body is corrupt (header readable), once for one whose header is destroyed.
#[test]
fn lost_messages_are_counted_from_message_indexes_without_a_summary() {
    for comp in ALL {
        let file = recording(comp);
        let chunks = chunks(&file);
        let cut = summary_start(&file) as usize;
        let victim = &chunks[chunks.len() / 2];
        let n = victim.messages.len() as u64;
        assert!(n > 0);

        // Body corrupt.
        let mut a = file[..cut].to_vec();
        let mid = ((victim.start + victim.end) / 2) as usize;
        a[mid] ^= 0x55;
        a[mid + 1] ^= 0x55;
        let (verified, unverified, r) = salvage_in_memory(&a);
        assert!(!r.had_summary);
        assert_eq!(r.chunks_lost, 1, "{comp:?} {r:#?}");
        assert_eq!(r.messages_lost, n, "{comp:?} {r:#?}");
        assert!(!r.messages_lost_is_lower_bound, "{r:#?}");
        assert!(unverified.is_empty());
        assert_eq!(verified.len() as u64, 3 * PER_TOPIC - n);

        // Header destroyed (its opcode byte): the scanner resyncs at its message indexes.
        let mut b = file[..cut].to_vec();
        b[victim.start as usize] = 0x00;
        let (verified, unverified, r) = salvage_in_memory(&b);
        assert_eq!(r.chunks_lost, 1, "{comp:?} {r:#?}");
        assert!(r.messages_lost_is_lower_bound);
        let original = set(&messages(&file));
        for m in verified.iter().chain(&unverified) {
            assert!(original.contains(m));
        }
        // In a chunked file no record is taken from inside a lost chunk (not even from an
        // uncompressed one): the chunk and its messages are lost, and counted.
        assert!(unverified.is_empty(), "{comp:?}");
        assert_eq!(verified.len() as u64, 3 * PER_TOPIC - n);
        assert_eq!(r.messages_lost, n, "{comp:?} {r:#?}");
        assert_eq!(r.bytes_lost, victim.end - victim.start, "{comp:?} {r:#?}");
    }
}

/// A chunk whose length field alone is corrupt (it claims more than the file holds) is still
/// recovered whole: its records decompress to its declared size and match its CRC.
#[test]
fn chunk_with_a_corrupt_length_is_recovered_by_its_crc() {
    let dir = tempfile::tempdir().unwrap();
    for comp in ALL {
        let file = recording(comp);
        let chunks = chunks(&file);
        let victim = &chunks[chunks.len() / 2];
        let mut bad = file.clone();
        let at = victim.start as usize + 1;
        bad[at..at + 8].copy_from_slice(&(u64::MAX / 3).to_le_bytes());
        let (report, out) = recover_bytes(dir.path(), &format!("len{comp:?}"), &bad);
        let got = check_valid_output(&out, &report);
        assert_eq!(set(&got), set(&messages(&file)), "{comp:?}: {report:#?}");
        assert_eq!(report.messages_unverified, 0);
        assert_eq!(report.chunks_recovered, chunks.len() as u64);
        assert_eq!(report.chunks_lost, 0);
        assert_eq!(report.messages_lost, 0);
        assert_eq!(report.bytes_lost, 0, "{report:#?}");
        let want = format!("offset {}: ", victim.start);
        assert!(
            report.errors.iter().any(|e| e.starts_with(&want)),
            "{report:#?}"
        );
    }
}

/// A writer killed mid-chunk: no summary, and the last chunk's header is still the
/// placeholder `mcap::Writer` writes first (length, uncompressed size, CRC and records
/// length all `!0`, times 0). Every chunk before it is recovered.
#[test]
fn killed_writer_keeps_every_finished_chunk() {
    let dir = tempfile::tempdir().unwrap();
    for comp in ALL {
        let file = recording(comp);
        let chunks = chunks(&file);
        let open = &chunks[chunks.len() - 5];
        let cut = ((open.start + open.end) / 2) as usize;
        let mut killed = file[..cut].to_vec();
        let at = open.start as usize;
        let clen = u32::from_le_bytes(killed[at + 37..at + 41].try_into().unwrap()) as usize;
        killed[at + 1..at + 9].copy_from_slice(&[0xff; 8]); // record length
        killed[at + 9..at + 25].copy_from_slice(&[0; 16]); // start and end time
        killed[at + 25..at + 37].copy_from_slice(&[0xff; 12]); // uncompressed size, crc
        let records_len = at + 41 + clen;
        killed[records_len..records_len + 8].copy_from_slice(&[0xff; 8]);

        let (report, out) = recover_bytes(dir.path(), &format!("killed{comp:?}"), &killed);
        let got = set(&check_valid_output(&out, &report));
        assert!(!report.had_summary);
        assert!(report.messages_lost_is_lower_bound);
        assert_eq!(report.chunks_lost, 1, "{report:#?}");
        let before: Vec<&ChunkInfo> = chunks.iter().filter(|c| c.end <= open.start).collect();
        assert_eq!(report.chunks_recovered, before.len() as u64);
        for c in &before {
            for m in &c.messages {
                assert!(got.contains(m), "{comp:?}: lost {:?}", (&m.0, m.1));
            }
        }
        let original = set(&messages(&file));
        assert!(got.is_subset(&original));
        let in_before: usize = before.iter().map(|c| c.messages.len()).sum();
        // The open chunk is read as far as its bytes go (and, compressed, as far as its
        // complete blocks go: lz4 and zstd blocks are larger than these chunks, so none).
        assert_eq!(report.messages_unverified as usize, got.len() - in_before);
        if comp == Comp::None {
            assert!(got.len() > in_before, "{report:#?}");
        } else {
            assert_eq!(got.len(), in_before);
        }
    }
}

#[test]
fn not_mcap_and_unopenable_are_typed_errors_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, b"this is not an mcap file at all").unwrap();
    let out = dir.path().join("out.mcap");
    match recover(&junk, &out) {
        Err(e @ SalvageError::NotMcap { .. }) => {
            assert!(e.to_string().contains("junk.mcap"), "{e}");
        }
        other => panic!("{other:?}"),
    }
    assert!(!out.exists());
    let missing = dir.path().join("missing.mcap");
    match recover(&missing, &out) {
        Err(e @ SalvageError::Open { .. }) => assert!(e.to_string().contains("missing.mcap")),
        other => panic!("{other:?}"),
    }
    // Output onto the input.
    let good = dir.path().join("good.mcap");
    std::fs::write(&good, recording(Comp::Lz4)).unwrap();
    let before = std::fs::read(&good).unwrap();
    match recover(&good, &good) {
        Err(SalvageError::SameFile { .. }) => {}
        other => panic!("{other:?}"),
    }
    assert_eq!(std::fs::read(&good).unwrap(), before);
    // The temporary file `OUT.partial` would be the input.
    let tricky = dir.path().join("x.mcap.partial");
    std::fs::copy(&good, &tricky).unwrap();
    match recover(&tricky, &dir.path().join("x.mcap")) {
        Err(SalvageError::SameFile { .. }) => {}
        other => panic!("{other:?}"),
    }
    assert_eq!(std::fs::read(&tricky).unwrap(), before);
    // An output folder that does not exist.
    let nowhere = dir.path().join("no/such/dir/out.mcap");
    match recover(&good, &nowhere) {
        Err(e @ SalvageError::Create { .. }) => assert!(e.to_string().contains("out.mcap")),
        other => panic!("{other:?}"),
    }
}

/// A damaged magic is not the end: the file ends with the magic, or the Header follows.
#[test]
fn damaged_magic_still_recovers() {
    let dir = tempfile::tempdir().unwrap();
    let file = recording(Comp::Zstd);
    let mut bad = file.clone();
    bad[..8].copy_from_slice(b"garbage!");
    let (report, out) = recover_bytes(dir.path(), "magic", &bad);
    assert_eq!(
        set(&check_valid_output(&out, &report)),
        set(&messages(&file))
    );
    assert_eq!(report.bytes_lost, 8);
    assert!(
        report.errors[0].starts_with("offset 0:"),
        "{:?}",
        report.errors
    );
    // Neither the magic, nor a Header, nor the trailing magic: not MCAP.
    let mut worse = bad.clone();
    worse[8] = 0x42;
    let n = worse.len();
    worse[n - 8..].copy_from_slice(b"garbage!");
    let input = dir.path().join("worse.mcap");
    std::fs::write(&input, &worse).unwrap();
    assert!(matches!(
        recover(&input, &dir.path().join("worse.fixed.mcap")),
        Err(SalvageError::NotMcap { .. })
    ));
}

#[test]
fn empty_and_magic_only_files_recover_to_empty_mcaps() {
    let dir = tempfile::tempdir().unwrap();
    for (name, bytes) in [
        ("empty", &b""[..]),
        ("half-magic", &mcap::MAGIC[..5]),
        ("magic", mcap::MAGIC),
    ] {
        let (report, out) = recover_bytes(dir.path(), name, bytes);
        assert_eq!(report.messages_recovered, 0);
        assert_eq!(report.bytes_lost, if name == "half-magic" { 5 } else { 0 });
        check_valid_output(&out, &report);
    }
}

#[test]
fn iterator_yields_schemas_then_channels_then_messages_in_file_order() {
    let file = recording(Comp::Zstd);
    let mut s = Salvager::new(std::io::Cursor::new(&file), "<memory>").unwrap();
    assert_eq!(s.profile(), Some("dexrig-test"));
    let mut seen_schemas = std::collections::HashSet::new();
    let mut seen_channels = std::collections::HashSet::new();
    let mut last_offset = 0;
    let mut n = 0;
    for item in &mut s {
        let item = item.unwrap();
        assert!(item.offset >= last_offset);
        last_offset = item.offset;
        match &item.record {
            Salvaged::Schema(sc) => assert!(seen_schemas.insert(sc.id)),
            Salvaged::Channel(c) => {
                if let Some(sc) = &c.schema {
                    assert!(seen_schemas.contains(&sc.id));
                }
                assert!(seen_channels.insert(c.id));
            }
            Salvaged::Message(m) => {
                assert!(seen_channels.contains(&m.channel.id));
                assert!(item.verified);
                n += 1;
            }
            Salvaged::Metadata(_) | Salvaged::Attachment(_) => {}
        }
    }
    assert_eq!(n, 3 * PER_TOPIC);
    assert!(s.report().is_clean());
}

/// A damaged Header record (its length corrupted to 2^32, 2^34, 2^60 or cut to 3): no
/// panic, no allocation of what the length claims, and the report names the offset of the
/// damage (the mcap crate's reader said "Record parse failed" with no offset, panicked on
/// one length and allocated 4 GiB on another).
#[test]
fn a_damaged_header_is_named_by_its_offset() {
    let file = recording(Comp::Zstd);
    let all = messages(&file);
    for len in [1u64 << 32, 1 << 34, 1 << 60, u64::MAX, 3] {
        let mut bad = file.clone();
        bad[9..17].copy_from_slice(&len.to_le_bytes());
        let (got, _, report) = salvage_in_memory(&bad);
        let first = report.errors.first().cloned().unwrap_or_default();
        eprintln!("{len}: {first}");
        assert!(first.starts_with("offset 8:"), "{len}: {:?}", report.errors);
        let summary = report.damage_summary().unwrap();
        assert!(summary.contains("offset 8"), "{summary}");
        // Every chunk after the header is still read.
        assert_eq!(set(&got), set(&all), "{len}: {report:#?}");
    }
}

/// A FIFO, a character device (`/dev/urandom`, whose size reads as 0) and a directory are
/// refused at once by `Salvager::open`, naming the file and what it is (the scanner said
/// `/dev/urandom` "is empty" before, and a FIFO blocked).
#[test]
fn non_regular_inputs_are_refused_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("rec.fifo");
    let st = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap();
    assert!(st.success());
    for (p, needle) in [
        (fifo.as_path(), "a FIFO"),
        (std::path::Path::new("/dev/urandom"), "a character device"),
        (dir.path(), "a directory"),
    ] {
        match Salvager::open(p) {
            Err(e @ SalvageError::Open { .. }) => {
                let text = e.to_string();
                assert!(
                    text.contains(&p.display().to_string()) && text.contains(needle),
                    "{text}"
                );
                assert!(std::error::Error::source(&e).is_none(), "{text}");
            }
            Err(e) => panic!("{}: {e}", p.display()),
            Ok(_) => panic!("{}: opened", p.display()),
        }
    }
    // Random bytes in a regular file: not MCAP (no magic), not "empty".
    let junk = dir.path().join("random.bin");
    let mut x = 0x9e37_79b9_7f4a_7c15_u64;
    let bytes: Vec<u8> = (0..4096)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 24) as u8
        })
        .collect();
    std::fs::write(&junk, &bytes).unwrap();
    match Salvager::open(&junk) {
        Err(e @ SalvageError::NotMcap { .. }) => {
            assert!(e.to_string().contains("MCAP magic"), "{e}")
        }
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("random bytes opened as MCAP"),
    }
}

/// `Salvager::new` on an already opened device whose size reads as 0 (`/dev/urandom`): an
/// error saying it is not a regular file, not "the file is empty".
#[test]
fn a_device_given_to_new_is_not_called_empty() {
    let f = std::fs::File::open("/dev/urandom").unwrap();
    match Salvager::new(f, "/dev/urandom") {
        Err(e @ SalvageError::Read { .. }) => {
            let text = e.to_string();
            assert!(
                text.contains("/dev/urandom") && text.contains("not a regular file"),
                "{text}"
            );
        }
        Err(e) => panic!("{e}"),
        Ok(s) => panic!("opened: {:?}", s.report().errors),
    }
    // A truly empty input is still an MCAP file that holds nothing.
    let s = Salvager::new(std::io::Cursor::new(Vec::<u8>::new()), "empty.mcap").unwrap();
    assert_eq!(s.report().bytes_total, 0);
}
