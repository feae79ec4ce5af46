//! `dexrig inspect FILE.mcap`: what a recording holds, read linearly (never loaded whole, and
//! a cut or corrupt file is read up to where it breaks): per topic its schema, message count,
//! bytes and rate; the span of log times; each camera's depth frames and the gaps between them;
//! the sets the daemon dropped or fitted partial (its last `/diag/stats`); the metadata records;
//! and whether the file ends with its summary. Any MCAP file is listed, a dexrig one or not
//! (a rosbag2 file shows its topics; there are no cameras to report).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::Read;
use std::path::Path;

use mcap::records::Record;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader};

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
    /// The whole file was read (no error, footer reached).
    pub complete: bool,
    /// Where reading stopped, when it did not reach the end.
    pub error: Option<String>,
}

/// Why a file could not be inspected at all.
#[derive(Debug, thiserror::Error)]
pub enum InspectError {
    /// It could not be opened.
    #[error("{path}: {source}")]
    Open {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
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
/// The file cannot be opened, or nothing in it reads as MCAP. A file that breaks part way is
/// not an error: what was read is reported, with `complete: false` and the `error`.
pub fn inspect(path: &Path) -> Result<Inspection, InspectError> {
    let name = path.display().to_string();
    let mut file = File::open(path).map_err(|source| InspectError::Open {
        path: name.clone(),
        source,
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
    let mut schemas: BTreeMap<u16, String> = BTreeMap::new();
    let mut channels: BTreeMap<u16, Channel> = BTreeMap::new();
    let mut acc: BTreeMap<String, Acc> = BTreeMap::new();
    let mut reader = LinearReader::new();
    let mut any = false;
    let result: Result<(), String> = (|| {
        while let Some(event) = reader.next_event() {
            match event.map_err(|e| e.to_string())? {
                LinearReadEvent::ReadRequest(need) => {
                    let n = file.read(reader.insert(need)).map_err(|e| e.to_string())?;
                    reader.notify_read(n);
                }
                LinearReadEvent::Record { opcode, data } => {
                    any = true;
                    match mcap::parse_record(opcode, data).map_err(|e| e.to_string())? {
                        Record::Header(h) => {
                            out.library = h.library;
                            out.profile = h.profile;
                        }
                        Record::Schema { header, .. } => {
                            schemas.insert(header.id, header.name);
                        }
                        Record::Channel(c) => {
                            channels.insert(
                                c.id,
                                Channel {
                                    topic: c.topic,
                                    schema_id: c.schema_id,
                                    encoding: c.message_encoding,
                                },
                            );
                        }
                        Record::Message { header, data } => {
                            let Some(c) = channels.get(&header.channel_id) else {
                                continue;
                            };
                            count(&mut out, &mut acc, c, &schemas, &header, &data);
                        }
                        Record::Metadata(m) => out.metadata.push(m.name),
                        Record::Footer(f) => {
                            out.summary_present = f.summary_start != 0;
                            out.complete = true;
                        }
                        _ => {}
                    }
                }
            }
        }
        Ok(())
    })();
    if let Err(e) = result {
        if !any {
            return Err(InspectError::NotMcap {
                path: name,
                message: e,
            });
        }
        out.complete = false;
        out.error = Some(e);
    } else if !out.complete {
        out.error = Some("the file ends before its footer (cut short)".into());
    }
    finish(&mut out, acc);
    Ok(out)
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
