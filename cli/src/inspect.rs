//! `dexrig inspect FILE.mcap`: what a recording holds, read linearly by the salvaging scanner
//! of `dexrig-salvage` (never loaded whole; in a cut or corrupt file every readable chunk is
//! read, damaged ones are skipped and named in `error`, and no header field can make it
//! allocate more than the file holds): per topic its schema, message count,
//! bytes and rate; the span of log times; each camera's depth frames and the gaps between them;
//! the sets the daemon dropped or fitted partial (its last `/diag/stats`); the metadata records;
//! and whether the file ends with its summary. Any MCAP file is listed, a dexrig one or not
//! (a rosbag2 file shows its topics; there are no cameras to report).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use dexrig_salvage::{SalvageError, Salvaged, Salvager};

use dexrig_ipc_schema::recording::{self as rec, Topic};

/// One topic of the file.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TopicStats {
    /// Its schema's name (empty: schemaless).
    pub schema: String,
    /// Its message encoding (`protobuf`, `json`, `cdr`, …).
    pub encoding: String,
    /// Messages read.
    pub messages: u64,
    /// Bytes of their payloads.
    pub bytes: u64,
    /// Messages per second between its first and last log time (0 with fewer than 2).
    pub rate_hz: f64,
}

/// One camera's depth (`/cam/<serial>/depth`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CameraStats {
    /// Depth frames recorded.
    pub frames: u64,
    /// Median interval between frames' capture times (ms).
    pub median_interval_ms: f64,
    /// Intervals longer than 1.5 median intervals: frames the camera or the recording lost
    /// (or decimation by `logging.depth_every` changing).
    pub gaps: u64,
    /// The longest interval (ms).
    pub largest_gap_ms: f64,
}

/// The daemon's own counts, from its last `/diag/stats`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DiagCounts {
    /// Frame sets that went out.
    pub framesets: u64,
    /// Of those, replaced in the mailbox before the tracker took them.
    pub framesets_dropped: u64,
    /// Of those, without every camera.
    pub framesets_partial: u64,
    /// Sets fitted.
    pub framesets_fitted: u64,
}

/// What `dexrig inspect` reports (`--json` prints it).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Inspection {
    /// The file.
    pub path: String,
    /// Its size (bytes).
    pub bytes: u64,
    /// The writer's library string (`dexrig-fitd`, `rosbag2`, …).
    pub library: String,
    /// The header's profile (`ros2`, or empty).
    pub profile: String,
    /// Messages read, over all topics.
    pub messages: u64,
    /// First and last log time (ns since the Unix epoch); 0 without messages.
    pub start_ns: u64,
    /// See `start_ns`.
    pub end_ns: u64,
    /// `end_ns − start_ns` (s).
    pub duration_s: f64,
    /// Per topic.
    pub topics: BTreeMap<String, TopicStats>,
    /// Per camera serial, for a dexrig recording.
    pub cameras: BTreeMap<String, CameraStats>,
    /// Names of the metadata records (`dexrig.config`, …).
    pub metadata: Vec<String>,
    /// The daemon's counts, when it recorded `/diag/stats`.
    pub diag: Option<DiagCounts>,
    /// The file ends with its summary section (written when the recording was finished).
    pub summary_present: bool,
    /// The whole file was read (nothing damaged, a valid footer reached).
    pub complete: bool,
    /// What could not be read (chunks, messages and bytes skipped, the first problems with
    /// their offsets), or that the file ends before its footer.
    pub error: Option<String>,
}

/// Why a file could not be inspected at all.
#[derive(Debug, thiserror::Error)]
pub enum InspectError {
    /// It could not be opened.
    #[error("{path}: {cause}")]
    Open {
        /// The file.
        path: String,
        /// Why (in the message, not also a `source()`, so `{:#}` does not repeat it).
        cause: std::io::Error,
    },
    /// Not a regular file (a FIFO, device such as `/dev/urandom`, or directory: refused at
    /// once, without blocking; the message names the file and what it is, no `source()`).
    #[error(transparent)]
    File(dexrig_files::FileError),
    /// Nothing in it reads as MCAP.
    #[error("{path}: not an MCAP file ({message})")]
    NotMcap {
        /// The file.
        path: String,
        /// The reader's message.
        message: String,
    },
}

#[derive(Default)]
struct Channel {
    topic: String,
    schema_id: u16,
    encoding: String,
}

#[derive(Default)]
struct Acc {
    stats: Option<TopicStats>,
    first_ns: u64,
    last_ns: u64,
    /// Depth topics: capture times (publish time, ns).
    times: Vec<u64>,
}

/// Reads `path` and reports what it holds.
///
/// # Errors
/// The file cannot be opened, is not a regular file, or nothing in it reads as MCAP (no
/// magic, or no record that parses). A file that breaks part way is not an error: what was read is reported, with `complete: false` and the `error`.
pub fn inspect(path: &Path) -> Result<Inspection, InspectError> {
    let name = path.display().to_string();
    let mut file = dexrig_files::open_regular(path, "the recording").map_err(|e| match e {
        dexrig_files::FileError::Io { cause, .. } => InspectError::Open {
            path: name.clone(),
            cause,
        },
        other => InspectError::File(other),
    })?;
    let bytes = file.metadata().map_or(0, |m| m.len());
    let mut out = Inspection {
        path: name.clone(),
        bytes,
        library: String::new(),
        profile: String::new(),
        messages: 0,
        start_ns: 0,
        end_ns: 0,
        duration_s: 0.0,
        topics: BTreeMap::new(),
        cameras: BTreeMap::new(),
        metadata: Vec::new(),
        diag: None,
        summary_present: false,
        complete: false,
        error: None,
    };
    let (library, profile) = read_header(&mut file);
    out.library = library;
    out.profile = profile;
    let footer_summary = read_footer(&mut file, bytes);
    let mut salvager = match Salvager::new(file, path) {
        Ok(s) => s,
        Err(SalvageError::NotMcap { .. }) => {
            return Err(InspectError::NotMcap {
                path: name,
                message: "it does not start with the MCAP magic".into(),
            })
        }
        Err(e) => {
            return Err(InspectError::NotMcap {
                path: name,
                message: e.to_string(),
            })
        }
    };
    let mut schemas: BTreeMap<u16, String> = BTreeMap::new();
    let mut channels: BTreeMap<u16, Channel> = BTreeMap::new();
    let mut acc: BTreeMap<String, Acc> = BTreeMap::new();
    let mut any = !out.library.is_empty() || !out.profile.is_empty();
    let mut read_error = None;
    for item in &mut salvager {
        let item = match item {
            Ok(i) => i,
            Err(e) => {
                read_error = Some(e.to_string());
                break;
            }
        };
        any = true;
        match item.record {
            Salvaged::Schema(sc) => {
                schemas.insert(sc.id, sc.name.clone());
            }
            Salvaged::Channel(c) => {
                channels.insert(
                    c.id,
                    Channel {
                        topic: c.topic.clone(),
                        schema_id: c.schema.as_ref().map_or(0, |s| s.id),
                        encoding: c.message_encoding.clone(),
                    },
                );
            }
            Salvaged::Message(m) => {
                let c = channels.entry(m.channel.id).or_insert_with(|| Channel {
                    topic: m.channel.topic.clone(),
                    schema_id: m.channel.schema.as_ref().map_or(0, |s| s.id),
                    encoding: m.channel.message_encoding.clone(),
                });
                let header = mcap::records::MessageHeader {
                    channel_id: m.channel.id,
                    sequence: m.sequence,
                    log_time: m.log_time,
                    publish_time: m.publish_time,
                };
                count(&mut out, &mut acc, c, &schemas, &header, &m.data);
            }
            Salvaged::Metadata(m) => out.metadata.push(m.name),
            Salvaged::Attachment(_) => {}
        }
    }
    let report = salvager.report();
    let damage = report.damage_summary();
    if !any {
        return Err(InspectError::NotMcap {
            path: name,
            message: damage.unwrap_or_else(|| "nothing in it could be read".into()),
        });
    }
    out.summary_present = report.had_summary && footer_summary == Some(true);
    out.complete = report.had_summary && damage.is_none() && read_error.is_none();
    out.error = match (read_error, damage) {
        (Some(e), _) => Some(format!("reading failed: {e}")),
        (None, Some(d)) => Some(d),
        (None, None) if !report.had_summary => {
            Some("the file ends before its footer (cut short)".into())
        }
        (None, None) => None,
    };
    finish(&mut out, acc);
    Ok(out)
}

/// The Header record's library and profile, read from the first 4 KiB (bounded; empty
/// strings where it is damaged).
fn read_header(file: &mut File) -> (String, String) {
    let mut head = Vec::new();
    if file.by_ref().take(4096).read_to_end(&mut head).is_err() {
        return (String::new(), String::new());
    }
    let _ = file.seek(SeekFrom::Start(0));
    let string = |b: &[u8], at: usize| -> Option<(String, usize)> {
        let n = u32::from_le_bytes(b.get(at..at + 4)?.try_into().ok()?) as usize;
        let s = std::str::from_utf8(b.get(at + 4..at.checked_add(4)?.checked_add(n)?)?).ok()?;
        Some((s.to_owned(), at + 4 + n))
    };
    let parse = || -> Option<(String, String)> {
        if head.get(..8)? != mcap::MAGIC || *head.get(8)? != 0x01 {
            return None;
        }
        let (profile, at) = string(&head, 17)?;
        let (library, _) = string(&head, at)?;
        Some((library, profile))
    };
    parse().unwrap_or_default()
}

/// Whether the footer (the last 37 bytes, when they are one) points to a summary section;
/// `None` without a footer.
fn read_footer(file: &mut File, len: u64) -> Option<bool> {
    if len < 8 + 37 {
        return None;
    }
    let mut tail = [0u8; 37];
    file.seek(SeekFrom::Start(len - 37)).ok()?;
    file.read_exact(&mut tail).ok()?;
    let _ = file.seek(SeekFrom::Start(0));
    if tail[0] != 0x02 || tail[29..] != mcap::MAGIC[..] {
        return None;
    }
    let summary_start = u64::from_le_bytes(tail.get(9..17)?.try_into().ok()?);
    Some(summary_start != 0)
}

fn count(
    out: &mut Inspection,
    acc: &mut BTreeMap<String, Acc>,
    c: &Channel,
    schemas: &BTreeMap<u16, String>,
    header: &mcap::records::MessageHeader,
    data: &[u8],
) {
    out.messages += 1;
    let t = header.log_time;
    out.start_ns = if out.start_ns == 0 {
        t
    } else {
        out.start_ns.min(t)
    };
    out.end_ns = out.end_ns.max(t);
    let a = acc.entry(c.topic.clone()).or_default();
    let s = a.stats.get_or_insert_with(|| TopicStats {
        schema: schemas.get(&c.schema_id).cloned().unwrap_or_default(),
        encoding: c.encoding.clone(),
        messages: 0,
        bytes: 0,
        rate_hz: 0.0,
    });
    s.messages += 1;
    s.bytes += data.len() as u64;
    if s.messages == 1 {
        a.first_ns = t;
    }
    a.first_ns = a.first_ns.min(t);
    a.last_ns = a.last_ns.max(t);
    match Topic::parse(&c.topic) {
        Topic::Depth(_) => a.times.push(header.publish_time),
        Topic::DiagStats => {
            if let Ok(j) = serde_json::from_slice::<serde_json::Value>(data) {
                let n = |k: &str| j[k].as_u64().unwrap_or(0);
                out.diag = Some(DiagCounts {
                    framesets: n("framesets"),
                    framesets_dropped: n("framesets_dropped"),
                    framesets_partial: n("framesets_partial"),
                    framesets_fitted: n("framesets_fitted"),
                });
            }
        }
        _ => {}
    }
}

fn finish(out: &mut Inspection, acc: BTreeMap<String, Acc>) {
    out.duration_s = out.end_ns.saturating_sub(out.start_ns) as f64 * 1e-9;
    for (topic, mut a) in acc {
        let Some(mut s) = a.stats.take() else {
            continue;
        };
        let span = a.last_ns.saturating_sub(a.first_ns) as f64 * 1e-9;
        if s.messages >= 2 && span > 0.0 {
            s.rate_hz = (s.messages - 1) as f64 / span;
        }
        if let Topic::Depth(serial) = Topic::parse(&topic) {
            out.cameras.insert(serial, camera_stats(&mut a.times));
        }
        out.topics.insert(topic, s);
    }
}

fn camera_stats(times: &mut [u64]) -> CameraStats {
    times.sort_unstable();
    let dt: Vec<f64> = times
        .windows(2)
        .map(|w| w[1].saturating_sub(w[0]) as f64 * 1e-6)
        .collect();
    let median = if dt.is_empty() {
        0.0
    } else {
        dexrig_ipc_schema::stats::median(&dt)
    };
    CameraStats {
        frames: times.len() as u64,
        median_interval_ms: median,
        gaps: dt.iter().filter(|d| **d > 1.5 * median).count() as u64,
        largest_gap_ms: dt.iter().copied().fold(0.0, f64::max),
    }
}

/// The report for a person.
pub fn print(r: &Inspection) {
    println!(
        "{}: {} bytes, written by {}{}; {} messages over {:.2} s; {}",
        r.path,
        r.bytes,
        if r.library.is_empty() {
            "?"
        } else {
            &r.library
        },
        if r.profile.is_empty() {
            String::new()
        } else {
            format!(" (profile {})", r.profile)
        },
        r.messages,
        r.duration_s,
        match (&r.error, r.summary_present) {
            (Some(e), _) => format!("read up to a break: {e} (dexrig recover rewrites it)"),
            (None, true) => "complete, with its summary".into(),
            (None, false) => "complete, without a summary section".into(),
        }
    );
    println!(
        "  {:<32} {:<28} {:>8} {:>12} {:>8}",
        "topic", "schema", "messages", "bytes", "Hz"
    );
    for (t, s) in &r.topics {
        println!(
            "  {t:<32} {:<28} {:>8} {:>12} {:>8.1}",
            s.schema, s.messages, s.bytes, s.rate_hz
        );
    }
    for (serial, c) in &r.cameras {
        println!(
            "  camera {serial}: {} depth frames, every {:.1} ms (median), {} gaps, longest {:.1} ms",
            c.frames, c.median_interval_ms, c.gaps, c.largest_gap_ms
        );
    }
    if let Some(d) = &r.diag {
        println!(
            "  daemon: {} sets out, {} fitted, {} dropped, {} partial (last {})",
            d.framesets,
            d.framesets_fitted,
            d.framesets_dropped,
            d.framesets_partial,
            rec::DIAG_STATS
        );
    }
    if !r.metadata.is_empty() {
        println!("  metadata: {}", r.metadata.join(", "));
    }
}

/// The command's arguments.
#[derive(clap::Args, Debug)]
pub struct InspectArgs {
    /// The MCAP file.
    pub file: PathBuf,
    /// Print the report as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Runs `dexrig inspect`: the report, as JSON with `--json`.
///
/// # Errors
/// As [`inspect`].
pub fn command(a: InspectArgs) -> anyhow::Result<std::process::ExitCode> {
    let r = inspect(&a.file)?;
    crate::cmd::report(&r, a.json, print)?;
    Ok(std::process::ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    /// A recording of `n` 1 KB messages on `/cam/A/depth`, in small zstd chunks.
    fn recording(n: u32) -> Vec<u8> {
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(2048))
            .library("test")
            .create(std::io::Cursor::new(Vec::new()))
            .unwrap();
        let ch = w
            .add_channel(0, "/cam/A/depth", "raw", &BTreeMap::new())
            .unwrap();
        for k in 0..n {
            let t = 1_000_000_000 + u64::from(k) * 33_000_000;
            let data: Vec<u8> = (0..1024u32).map(|i| (i * 31 + k * 7) as u8).collect();
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: ch,
                    sequence: k,
                    log_time: t,
                    publish_time: t,
                },
                &data,
            )
            .unwrap();
        }
        w.finish().unwrap();
        w.into_inner().into_inner()
    }

    fn file(name: &str, bytes: &[u8]) -> std::path::PathBuf {
        let p = std::env::temp_dir().join(format!("dexrig-inspect-{}-{name}", std::process::id()));
        std::fs::write(&p, bytes).unwrap();
        p
    }

    /// A record claiming 2^60 bytes (an abort in the mcap crate's reader before) and every
    /// opcode with huge lengths: an error naming the file or a report, never an abort.
    #[test]
    fn huge_lengths_are_not_allocated() {
        for op in 0u8..=0x10 {
            for len in [1u64 << 60, u64::MAX, 1 << 33] {
                let mut b = mcap::MAGIC.to_vec();
                b.push(op);
                b.extend_from_slice(&len.to_le_bytes());
                let p = file("huge.mcap", &b);
                match inspect(&p) {
                    Ok(r) => assert!(!r.complete && r.messages == 0, "{r:?}"),
                    Err(e) => assert!(e.to_string().contains("huge.mcap"), "{e}"),
                }
                let _ = std::fs::remove_file(&p);
            }
        }
    }

    /// A missing file: named, its cause said once under anyhow's `{:#}`.
    #[test]
    fn a_missing_file_says_its_cause_once() {
        let p = std::env::temp_dir().join("dexrig-inspect-missing-file.mcap");
        let e = anyhow::Error::new(inspect(&p).unwrap_err());
        let text = format!("{e:#}");
        assert!(text.contains("missing-file.mcap"), "{text}");
        assert_eq!(
            text.matches("No such file or directory").count(),
            1,
            "{text}"
        );
    }

    /// One corrupt chunk in mid-file: the messages of every other chunk are counted, and the
    /// damage is named.
    #[test]
    fn a_corrupt_chunk_costs_only_its_messages() {
        let bytes = recording(40);
        let whole = file("whole.mcap", &bytes);
        let r = inspect(&whole).unwrap();
        assert!(
            r.complete && r.summary_present && r.error.is_none(),
            "{r:?}"
        );
        assert_eq!((r.messages, r.library.as_str()), (40, "test"));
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
        let p = file("mid.mcap", &bad);
        let c = inspect(&p).unwrap();
        let e = c.error.clone().unwrap_or_default();
        assert!(!c.complete && e.contains("chunk"), "{c:?}");
        assert!(c.messages < 40 && c.messages >= 40 - 4, "{c:?}");
        // The last message (after the corrupt chunk) was read.
        assert_eq!(c.end_ns, r.end_ns, "{c:?}");
        let _ = std::fs::remove_file(&whole);
        let _ = std::fs::remove_file(&p);
    }

    /// `/dev/urandom` (its size reads as 0: "the file is empty" before), a FIFO (blocked
    /// before) and a directory are refused at once naming the file and what it is; random
    /// bytes in a regular file are not MCAP because they have no magic, not "empty".
    #[test]
    fn devices_fifos_and_random_bytes_are_named_for_what_they_are() {
        let dir = std::env::temp_dir().join(format!("dexrig-inspect-kinds-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let fifo = dir.join("rec.fifo");
        let st = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap();
        assert!(st.success());
        for (p, needle) in [
            (Path::new("/dev/urandom"), "a character device"),
            (fifo.as_path(), "a FIFO"),
            (dir.as_path(), "a directory"),
        ] {
            let e = inspect(p).unwrap_err();
            let text = e.to_string();
            assert!(
                text.contains(&p.display().to_string()) && text.contains(needle),
                "{text}"
            );
            assert!(!text.contains("empty"), "{text}");
            assert!(std::error::Error::source(&e).is_none(), "{text}");
        }
        let mut x = 0x853c_49e6_748f_ea9b_u64;
        let bytes: Vec<u8> = (0..65_536)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                (x >> 40) as u8
            })
            .collect();
        let p = file("urandom.bin", &bytes);
        let text = inspect(&p).unwrap_err().to_string();
        assert!(
            text.contains("urandom.bin")
                && text.contains("not an MCAP file")
                && text.contains("magic"),
            "{text}"
        );
        assert!(!text.contains("empty"), "{text}");
        let _ = std::fs::remove_file(&p);
        std::fs::remove_dir_all(&dir).ok();
    }
}
