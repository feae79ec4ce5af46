//! Shared by the salvage tests: recordings made with `mcap::Writer`, and what the mcap
//! crate's own readers say about them.

#![allow(dead_code)]

use std::collections::{BTreeMap, BTreeSet};
use std::io::Cursor;
use std::path::Path;

use dexrig_salvage::{RecoverReport, Salvaged, Salvager};

/// A message as compared between files: topic, log time, publish time, sequence, data.
pub type Msg = (String, u64, u64, u32, Vec<u8>);

/// Topics of the test recordings.
pub const TOPICS: [&str; 3] = ["/cam/a/depth", "/fit/poses", "/diag/stats"];
/// Messages per topic.
pub const PER_TOPIC: u64 = 300;

/// Chunk compression of a test recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Comp {
    Zstd,
    Lz4,
    None,
}

pub const ALL: [Comp; 3] = [Comp::Zstd, Comp::Lz4, Comp::None];

fn lcg(state: &mut u64) -> u64 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    *state >> 33
}

/// A recording: 3 topics × 300 messages (32–287 bytes each, partly compressible), 4 KiB
/// chunks (40–60 of them), one metadata record and one attachment, written by
/// `mcap::Writer` with its summary.
pub fn recording(comp: Comp) -> Vec<u8> {
    let compression = match comp {
        Comp::Zstd => Some(mcap::Compression::Zstd),
        Comp::Lz4 => Some(mcap::Compression::Lz4),
        Comp::None => None,
    };
    let mut w = mcap::WriteOptions::new()
        .compression(compression)
        .chunk_size(Some(4 * 1024))
        .profile("dexrig-test")
        .create(Cursor::new(Vec::new()))
        .unwrap();
    let s1 = w
        .add_schema("dexrig.Depth", "jsonschema", br#"{"type":"object"}"#)
        .unwrap();
    let s2 = w
        .add_schema("dexrig.Poses", "jsonschema", br#"{"type":"array"}"#)
        .unwrap();
    let mut meta = BTreeMap::new();
    meta.insert("serial".to_string(), "sim00".to_string());
    let ids = [
        w.add_channel(s1, TOPICS[0], "json", &meta).unwrap(),
        w.add_channel(s2, TOPICS[1], "json", &BTreeMap::new())
            .unwrap(),
        w.add_channel(0, TOPICS[2], "json", &BTreeMap::new())
            .unwrap(),
    ];
    let mut rng = 0x5eed_u64;
    for i in 0..PER_TOPIC {
        for (k, &id) in ids.iter().enumerate() {
            let n = 32 + (lcg(&mut rng) % 256) as usize;
            let data: Vec<u8> = (0..n)
                .map(|j| {
                    if j % 3 == 0 {
                        (lcg(&mut rng) & 0xff) as u8
                    } else {
                        (j as u8).wrapping_add(k as u8)
                    }
                })
                .collect();
            let t = 1_000_000_000 + i * 33_000_000 + k as u64 * 1000;
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: id,
                    sequence: i as u32,
                    log_time: t,
                    publish_time: t - 500,
                },
                &data,
            )
            .unwrap();
        }
        if i == 100 {
            let mut m = BTreeMap::new();
            m.insert("rig".to_string(), "test".to_string());
            w.write_metadata(&mcap::records::Metadata {
                name: "calibration".to_string(),
                metadata: m,
            })
            .unwrap();
        }
        if i == 200 {
            w.attach(&mcap::Attachment {
                log_time: 7,
                create_time: 8,
                name: "notes.txt".to_string(),
                media_type: "text/plain".to_string(),
                data: std::borrow::Cow::Borrowed(b"a small attachment"),
            })
            .unwrap();
        }
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}

/// A chunk of a recording: its byte range and its messages, from the chunk index.
#[derive(Debug, Clone)]
pub struct ChunkInfo {
    pub start: u64,
    pub end: u64,
    pub messages: Vec<Msg>,
}

pub fn msg_of(m: &mcap::Message) -> Msg {
    (
        m.channel.topic.clone(),
        m.log_time,
        m.publish_time,
        m.sequence,
        m.data.to_vec(),
    )
}

/// The chunks of a complete file, in file order, read through its summary by the mcap crate.
pub fn chunks(file: &[u8]) -> Vec<ChunkInfo> {
    let summary = mcap::Summary::read(file).unwrap().expect("a summary");
    let mut out: Vec<ChunkInfo> = summary
        .chunk_indexes
        .iter()
        .map(|idx| ChunkInfo {
            start: idx.chunk_start_offset,
            end: idx.chunk_start_offset + idx.chunk_length,
            messages: summary
                .stream_chunk(file, idx)
                .unwrap()
                .map(|m| msg_of(&m.unwrap()))
                .collect(),
        })
        .collect();
    out.sort_by_key(|c| c.start);
    out
}

/// Where the summary section of a complete file starts.
pub fn summary_start(file: &[u8]) -> u64 {
    mcap::read::footer(file).unwrap().summary_start
}

/// All messages of a valid file, by the mcap crate's normal reader.
pub fn messages(file: &[u8]) -> Vec<Msg> {
    mcap::MessageStream::new(file)
        .unwrap()
        .map(|m| msg_of(&m.unwrap()))
        .collect()
}

/// Checks an output file with the mcap crate's normal readers: it has a summary whose
/// statistics agree with its messages. Returns its messages.
pub fn check_valid_output(out: &[u8], report: &RecoverReport) -> Vec<Msg> {
    let summary = mcap::Summary::read(out)
        .expect("output summary reads")
        .expect("output has a summary");
    let msgs = messages(out);
    let stats = summary.stats.expect("output has statistics");
    assert_eq!(stats.message_count, msgs.len() as u64);
    assert_eq!(report.messages_recovered, msgs.len() as u64);
    assert_eq!(
        summary.chunk_indexes.len() as u32,
        stats.chunk_count,
        "chunk indexes vs statistics"
    );
    // Per-topic counts match the report.
    let mut topics: BTreeMap<String, u64> = BTreeMap::new();
    for m in &msgs {
        *topics.entry(m.0.clone()).or_insert(0) += 1;
    }
    for (t, n) in &report.topics {
        assert_eq!(topics.get(t).copied().unwrap_or(0), *n, "topic {t}");
    }
    assert_eq!(
        topics.values().sum::<u64>(),
        report.topics.values().sum::<u64>()
    );
    msgs
}

/// Salvages `file` through the iterator: (verified messages, unverified messages, report).
pub fn salvage_in_memory(file: &[u8]) -> (Vec<Msg>, Vec<Msg>, RecoverReport) {
    let mut s = Salvager::new(Cursor::new(file), "<memory>").unwrap();
    let mut verified = Vec::new();
    let mut unverified = Vec::new();
    for item in &mut s {
        let item = item.unwrap();
        if let Salvaged::Message(m) = &item.record {
            if item.verified {
                verified.push(msg_of(m));
            } else {
                unverified.push(msg_of(m));
            }
        }
    }
    (verified, unverified, s.report().clone())
}

/// Runs `recover` on `file` written into `dir`; returns the report and the output bytes.
pub fn recover_bytes(dir: &Path, name: &str, file: &[u8]) -> (RecoverReport, Vec<u8>) {
    let input = dir.join(format!("{name}.mcap"));
    let output = dir.join(format!("{name}.fixed.mcap"));
    std::fs::write(&input, file).unwrap();
    let report = dexrig_salvage::recover(&input, &output).unwrap();
    let out = std::fs::read(&output).unwrap();
    (report, out)
}

pub fn set(msgs: &[Msg]) -> BTreeSet<Msg> {
    msgs.iter().cloned().collect()
}
