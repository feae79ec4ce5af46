//! A fitted recording as `dexrig eval` and `dexrig export` read it: the `/fit/poses` of each
//! set, the `/truth/poses` (of the same file or of `--truth RAW.mcap`), and the recorded
//! configuration (`dexrig.config`: cameras, objects and their meshes). Streamed by the one
//! reader of a recording ([`dexrig_recording::reader`], on the salvaging scanner of
//! `dexrig-salvage`), never loaded whole: the file must be
//! a regular file; a file cut short is read up to where it breaks and one with damaged chunks
//! or records past them (the scanner resyncs at the next record that parses), with a warning
//! naming what was skipped and where ([`dexrig_salvage::RecoverReport::damage_summary`]). No
//! length field can make it allocate more than the file holds
//! ([`dexrig_salvage::MAX_RECORD_LEN`], [`dexrig_salvage::MAX_CHUNK_UNCOMPRESSED`]), and no
//! input makes it panic (the mcap crate's linear reader panicked on one corrupted header
//! length and allocated what a record length claimed).

use std::collections::BTreeMap;
use std::path::Path;

use dexrig_recording::reader::{self, Reader};

use dexrig_ipc_schema::recording::{self as rec, Topic, TruthJson};
use dexrig_recording::ConfigMetadata;
use dexrig_track::config::Resolved;

/// Why a recording cannot be read for evaluation or export.
#[derive(Debug, thiserror::Error)]
pub enum FittedError {
    /// The file could not be opened or read at all.
    #[error("{path}: {message}")]
    Read {
        /// File.
        path: String,
        /// Cause.
        message: String,
    },
    /// A `/fit/poses` or `/truth/poses` message that is not dexrig's JSON.
    #[error("{path}: {topic} message {index}: {message}")]
    Message {
        /// File.
        path: String,
        /// Topic.
        topic: &'static str,
        /// Its index among the topic's messages.
        index: usize,
        /// Cause.
        message: String,
    },
    /// No `dexrig.config` metadata record, or one that does not load.
    #[error("{path}: {message}")]
    Config {
        /// File.
        path: String,
        /// Cause.
        message: String,
    },
    /// No `/fit/poses` at all: not a fitted recording.
    #[error("{0}: no /fit/poses: not a fitted recording (fit it with `dexrig fit`)")]
    NotFitted(String),
}

/// One set's `/fit/poses`, one object of it and its hand: the recording's own message types
/// ([`dexrig_recording`]), read whole.
pub use dexrig_recording::{FitHand, FitObject, FitPoses as FitSet};

/// What was read.
#[derive(Debug, Clone)]
pub struct Fitted {
    /// The fitted recording.
    pub path: String,
    /// The sets, in file order.
    pub sets: Vec<FitSet>,
    /// The truth by frame slot (from `truth_path`).
    pub truth: BTreeMap<u64, TruthJson>,
    /// Where the truth was read from.
    pub truth_path: String,
    /// The recorded configuration.
    pub config: Resolved,
    /// What was skipped as unreadable (the file cut short, damaged chunks or records; see
    /// [`stream`]), if anything.
    pub truncated: Option<String>,
}

/// Streams `path`'s messages on the topics `want` accepts (and its metadata records) to
/// `on`, in file order; returns what was skipped as unreadable, if anything was (chunks,
/// messages and bytes lost, the first problems with their offsets).
///
/// # Errors
/// The file cannot be opened, is not a regular file, is not MCAP (no magic) or holds no
/// record at all, a read error, or `on` fails.
pub fn stream(
    path: &Path,
    want: &dyn Fn(&Topic) -> bool,
    on: &mut dyn FnMut(Item<'_>) -> Result<(), FittedError>,
) -> Result<Option<String>, FittedError> {
    let name = path.display().to_string();
    let read_error = |message: String| FittedError::Read {
        path: name.clone(),
        message,
    };
    let mut reader = Reader::open(path).map_err(|e| read_error(e.message))?;
    for item in reader.by_ref() {
        match item {
            reader::Item::Metadata(m) => on(Item::Metadata(&m))?,
            reader::Item::Message {
                topic,
                publish_ns,
                data,
                ..
            } => {
                if want(&topic) {
                    on(Item::Message {
                        topic: &topic,
                        publish_ns,
                        data: &data,
                    })?;
                }
            }
        }
    }
    if let Some(f) = reader.failure() {
        return Err(read_error(format!("reading failed: {f}")));
    }
    let damage = reader.damage();
    if reader.records() == 0 {
        return Err(read_error(format!(
            "not a readable MCAP recording: {}",
            damage.as_deref().unwrap_or("no record in it")
        )));
    }
    Ok(damage)
}

/// One item of [`stream`].
pub enum Item<'a> {
    /// A metadata record.
    Metadata(&'a mcap::records::Metadata),
    /// A message.
    Message {
        /// Its topic.
        topic: &'a Topic,
        /// Its publish time (ns since the Unix epoch).
        publish_ns: u64,
        /// Its payload.
        data: &'a [u8],
    },
}

/// The recorded configuration of a `dexrig.config` metadata record.
///
/// # Errors
/// Without the TOML text, or when it does not load (a mesh moved, say).
pub fn recorded_config(path: &str, m: &mcap::records::Metadata) -> Result<Resolved, FittedError> {
    let config_error = |message: String| FittedError::Config {
        path: path.to_owned(),
        message,
    };
    let meta = ConfigMetadata::from_record(m).ok_or_else(|| {
        config_error(format!(
            "{} is not the {} record",
            m.name,
            rec::CONFIG_METADATA
        ))
    })?;
    let text = meta
        .toml
        .as_deref()
        .ok_or_else(|| config_error(format!("the {} record has no toml", rec::CONFIG_METADATA)))?;
    dexrig_track::config::parse(text, &meta.config_name(path), &meta.base())
        .map_err(|e| config_error(e.to_string()))
}

/// The truth messages of `path`, by frame slot (the last one of a slot wins).
///
/// # Errors
/// A truth message that is not dexrig's JSON, or a file that cannot be opened.
pub fn read_truth(path: &Path) -> Result<(BTreeMap<u64, TruthJson>, Option<String>), FittedError> {
    let name = path.display().to_string();
    let mut truth = BTreeMap::new();
    let mut index = 0usize;
    let cut = stream(path, &|t| *t == Topic::TruthPoses, &mut |item| {
        if let Item::Message { data, .. } = item {
            let t: TruthJson = serde_json::from_slice(data).map_err(|e| FittedError::Message {
                path: name.clone(),
                topic: rec::TRUTH_POSES,
                index,
                message: e.to_string(),
            })?;
            index += 1;
            truth.insert(t.frame_slot, t);
        }
        Ok(())
    })?;
    Ok((truth, cut))
}

/// Reads the fitted recording `path`, with the truth of `truth` (default: `path` itself).
///
/// # Errors
/// See [`FittedError`].
pub fn read(path: &Path, truth: Option<&Path>) -> Result<Fitted, FittedError> {
    let name = path.display().to_string();
    let mut sets = Vec::new();
    let mut own_truth = BTreeMap::new();
    let mut config = None;
    let mut config_error = None;
    let (mut n_poses, mut n_truth) = (0usize, 0usize);
    let cut = stream(
        path,
        &|t| matches!(t, Topic::FitPoses | Topic::TruthPoses),
        &mut |item| {
            match item {
                Item::Metadata(m) if m.name == rec::CONFIG_METADATA && config.is_none() => {
                    match recorded_config(&name, m) {
                        Ok(c) => config = Some(c),
                        Err(e) => config_error = Some(e),
                    }
                }
                Item::Metadata(_) => {}
                Item::Message { topic, data, .. } => {
                    if *topic == Topic::FitPoses {
                        let s: FitSet =
                            serde_json::from_slice(data).map_err(|e| FittedError::Message {
                                path: name.clone(),
                                topic: rec::FIT_POSES,
                                index: n_poses,
                                message: e.to_string(),
                            })?;
                        n_poses += 1;
                        sets.push(s);
                    } else if truth.is_none() {
                        let t: TruthJson =
                            serde_json::from_slice(data).map_err(|e| FittedError::Message {
                                path: name.clone(),
                                topic: rec::TRUTH_POSES,
                                index: n_truth,
                                message: e.to_string(),
                            })?;
                        n_truth += 1;
                        own_truth.insert(t.frame_slot, t);
                    }
                }
            }
            Ok(())
        },
    )?;
    if let Some(c) = &cut {
        eprintln!("{name}: warning: {c}; the rest was read");
    }
    if sets.is_empty() {
        return Err(FittedError::NotFitted(name));
    }
    let config = match (config, config_error) {
        (Some(c), _) => c,
        (None, Some(e)) => return Err(e),
        (None, None) => {
            return Err(FittedError::Config {
                path: name,
                message: format!(
                    "no {} metadata record: the cameras and meshes are unknown",
                    rec::CONFIG_METADATA
                ),
            })
        }
    };
    let (truth, truth_path) = match truth {
        Some(t) => {
            let (map, tcut) = read_truth(t)?;
            if let Some(c) = tcut {
                eprintln!("{}: warning: {c}; the rest was read", t.display());
            }
            (map, t.display().to_string())
        }
        None => (own_truth, name.clone()),
    };
    Ok(Fitted {
        path: name,
        sets,
        truth,
        truth_path,
        config,
        truncated: cut,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use std::path::PathBuf;

    const CONFIG: &str = "[cameras]\nsim = 8\n[[object]]\nname = \"can\"\nbuiltin = \"cylinder\"\n";

    /// A fitted recording: the configuration, then `n` `/fit/poses` sets in small zstd
    /// chunks (several sets per chunk).
    fn recording(n: u64) -> Vec<u8> {
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(1024))
            .library("test")
            .create(std::io::Cursor::new(Vec::new()))
            .unwrap();
        let mut md = BTreeMap::new();
        md.insert(rec::CONFIG_KEY_TOML.to_owned(), CONFIG.to_owned());
        w.write_metadata(&mcap::records::Metadata {
            name: rec::CONFIG_METADATA.to_owned(),
            metadata: md,
        })
        .unwrap();
        let ch = w
            .add_channel(0, rec::FIT_POSES, "json", &BTreeMap::new())
            .unwrap();
        for k in 0..n {
            let t = 1_000_000_000 + k * 33_000_000;
            let pad: String = (0..64)
                .map(|i| char::from(b'a' + ((i * 7 + k) % 26) as u8))
                .collect();
            let json = format!(
                r#"{{"sequence":{k},"frame_slot":{k},"capture_unix_ns":{t},"objects":[{{"name":"can","pose_xyzw_t":[0,0,0,1,0,0,0.{k}]}}],"pad":"{pad}"}}"#
            );
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: ch,
                    sequence: k as u32,
                    log_time: t,
                    publish_time: t,
                },
                json.as_bytes(),
            )
            .unwrap();
        }
        w.finish().unwrap();
        w.into_inner().into_inner()
    }

    fn temp_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("dexrig-fitted-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_whole_recording_reads_every_set_without_warning() {
        let dir = temp_dir("whole");
        let p = dir.join("fit.mcap");
        std::fs::write(&p, recording(40)).unwrap();
        let f = read(&p, None).unwrap();
        assert_eq!(f.sets.len(), 40);
        assert_eq!(f.config.objects.len(), 1);
        assert!(f.truncated.is_none(), "{:?}", f.truncated);
        std::fs::remove_dir_all(&dir).ok();
    }

    /// One corrupt chunk in mid-file: read past it (every other chunk's sets), with a
    /// warning naming the offset of the damage.
    #[test]
    fn a_damaged_chunk_is_skipped_and_reported() {
        let bytes = recording(60);
        let s = mcap::Summary::read(&bytes).unwrap().unwrap();
        let mut chunks: Vec<_> = s
            .chunk_indexes
            .iter()
            .map(|c| (c.chunk_start_offset, c.chunk_length))
            .collect();
        chunks.sort_unstable();
        assert!(chunks.len() >= 6, "{} chunks", chunks.len());
        let (off, len) = chunks[chunks.len() / 2];
        let mut bad = bytes.clone();
        for k in 0..8 {
            bad[(off + len / 2) as usize + k] ^= 0x5a;
        }
        let dir = temp_dir("mid");
        let p = dir.join("mid.mcap");
        std::fs::write(&p, &bad).unwrap();
        let f = read(&p, None).unwrap();
        assert!(f.sets.len() < 60 && f.sets.len() >= 50, "{}", f.sets.len());
        // The last set (after the damaged chunk) was read.
        assert_eq!(f.sets.last().unwrap().frame_slot, 59);
        let w = f.truncated.unwrap();
        assert!(
            w.contains("chunk") && w.contains(&format!("offset {off}")),
            "{w}"
        );
        std::fs::remove_dir_all(&dir).ok();
    }

    /// A Header record whose length says 2^32, 2^34, 2^60 or u64::MAX (the mcap crate's
    /// reader allocated 4 GiB, aborted, or panicked at linear_reader.rs:543), in a whole
    /// recording and alone after the magic: no panic, nothing allocated for it; the sets
    /// after it are read with a warning naming offset 8, or an error naming the file.
    #[test]
    fn huge_header_lengths_are_neither_allocated_nor_a_panic() {
        let dir = temp_dir("huge");
        let whole = recording(20);
        for len in [1u64 << 32, 1 << 34, 1 << 60, u64::MAX] {
            let mut bad = whole.clone();
            bad[9..17].copy_from_slice(&len.to_le_bytes());
            let p = dir.join("hdr.mcap");
            std::fs::write(&p, &bad).unwrap();
            let f = read(&p, None).unwrap();
            assert_eq!(f.sets.len(), 20);
            let w = f.truncated.unwrap();
            assert!(w.contains("offset 8"), "{w}");
            for op in 0u8..=0x10 {
                let mut b = mcap::MAGIC.to_vec();
                b.push(op);
                b.extend_from_slice(&len.to_le_bytes());
                b.extend_from_slice(&[0u8; 64]);
                let p = dir.join("alone.mcap");
                std::fs::write(&p, &b).unwrap();
                let e = read(&p, None).unwrap_err().to_string();
                assert!(e.contains("alone.mcap"), "{e}");
            }
        }
        std::fs::remove_dir_all(&dir).ok();
    }

    /// A FIFO, /dev/zero and a directory are refused at once; random bytes and an empty file
    /// are not MCAP recordings; each error names the file.
    #[test]
    fn non_recordings_are_clear_errors_naming_the_file() {
        let dir = temp_dir("bad");
        let fifo = dir.join("rec.fifo");
        let st = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap();
        assert!(st.success());
        let junk = dir.join("random.mcap");
        let mut x = 0x2545_f491_4f6c_dd1d_u64;
        let bytes: Vec<u8> = (0..10_000)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                (x >> 32) as u8
            })
            .collect();
        std::fs::write(&junk, bytes).unwrap();
        let empty = dir.join("empty.mcap");
        std::fs::write(&empty, b"").unwrap();
        for (p, needle) in [
            (fifo.clone(), "a FIFO"),
            (PathBuf::from("/dev/zero"), "a character device"),
            (dir.clone(), "a directory"),
            (junk, "MCAP magic"),
            (empty, "not a readable MCAP recording"),
        ] {
            let e = read(&p, None).unwrap_err();
            let text = e.to_string();
            assert!(
                text.contains(&p.display().to_string()) && text.contains(needle),
                "{text}"
            );
            assert!(std::error::Error::source(&e).is_none(), "{text}");
        }
        // --truth naming a FIFO.
        let good = dir.join("fit.mcap");
        std::fs::write(&good, recording(3)).unwrap();
        let e = read(&good, Some(&fifo)).unwrap_err().to_string();
        assert!(e.contains("rec.fifo") && e.contains("a FIFO"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
