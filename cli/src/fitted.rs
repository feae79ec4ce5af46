//! A fitted recording as `dexrig eval` and `dexrig export` read it: the `/fit/poses` of each
//! set, the `/truth/poses` (of the same file or of `--truth RAW.mcap`), and the recorded
//! configuration (`dexrig.config`: cameras, objects and their meshes). Streamed with the
//! sans-io linear reader, never loaded whole; a file cut short is read up to where it breaks,
//! with a warning.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use mcap::records::Record;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader};

use dexrig_fitd::config::Resolved;
use dexrig_ipc_schema::recording::{self as rec, Topic, TruthJson};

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

/// One object's fitted pose in a set.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
pub struct FitObject {
    /// The object's name (the configuration's).
    pub name: String,
    /// `T_world_object` `[qx, qy, qz, qw, tx, ty, tz]` (m); `None` before it was found.
    pub pose_xyzw_t: Option<Vec<f64>>,
    /// Declared lost in this set.
    #[serde(default)]
    pub lost: bool,
    /// The tracker's confidence (0–1).
    #[serde(default)]
    pub confidence: f64,
}

/// The fitted hand of a set.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
pub struct FitHand {
    /// The 51 pose parameters (the tracker's hand model).
    pub params: Vec<f64>,
    /// The 21 keypoints (m, world).
    pub keypoints: Vec<[f64; 3]>,
    /// Declared lost in this set.
    #[serde(default)]
    pub lost: bool,
    /// The tracker's confidence (0–1).
    #[serde(default)]
    pub confidence: f64,
}

/// One set's `/fit/poses`: the fields read here.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
pub struct FitSet {
    /// Set number.
    pub sequence: u64,
    /// Frame slot (the frame index of an imported sequence).
    pub frame_slot: u64,
    /// Capture time (ns since the Unix epoch).
    pub capture_unix_ns: u64,
    /// The objects, in configuration order.
    pub objects: Vec<FitObject>,
    /// The hand, while tracked.
    #[serde(default)]
    pub hand: Option<FitHand>,
    /// Fit time of the set (ms).
    #[serde(default)]
    pub fit_ms: f64,
}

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
    /// The file broke before its end (read up to there).
    pub truncated: Option<String>,
}

/// Streams `path`'s messages on the topics `want` accepts (and its metadata records) to
/// `on`; returns where reading broke, if it did before the end.
///
/// # Errors
/// The file cannot be opened, or `on` fails.
pub fn stream(
    path: &Path,
    want: &dyn Fn(&Topic) -> bool,
    on: &mut dyn FnMut(Item<'_>) -> Result<(), FittedError>,
) -> Result<Option<String>, FittedError> {
    let name = path.display().to_string();
    let mut file = File::open(path).map_err(|e| FittedError::Read {
        path: name.clone(),
        message: e.to_string(),
    })?;
    let mut reader = LinearReader::new();
    let mut topics: BTreeMap<u16, Topic> = BTreeMap::new();
    while let Some(event) = reader.next_event() {
        let event = match event {
            Ok(e) => e,
            Err(e) => return Ok(Some(e.to_string())),
        };
        match event {
            LinearReadEvent::ReadRequest(need) => {
                let n = file
                    .read(reader.insert(need))
                    .map_err(|e| FittedError::Read {
                        path: name.clone(),
                        message: e.to_string(),
                    })?;
                reader.notify_read(n);
            }
            LinearReadEvent::Record { opcode, data } => {
                let record = match mcap::parse_record(opcode, data) {
                    Ok(r) => r,
                    Err(e) => return Ok(Some(e.to_string())),
                };
                match record {
                    Record::Channel(c) => {
                        topics.insert(c.id, Topic::parse(&c.topic));
                    }
                    Record::Metadata(m) => on(Item::Metadata(&m))?,
                    Record::Message { header, data } => {
                        if let Some(t) = topics.get(&header.channel_id) {
                            if want(t) {
                                on(Item::Message {
                                    topic: t,
                                    publish_ns: header.publish_time,
                                    data: &data,
                                })?;
                            }
                        }
                    }
                    _ => {}
                }
            }
        }
    }
    Ok(None)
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
    let text = m
        .metadata
        .get(rec::CONFIG_KEY_TOML)
        .ok_or_else(|| FittedError::Config {
            path: path.to_owned(),
            message: format!("the {} record has no toml", rec::CONFIG_METADATA),
        })?;
    let base = m
        .metadata
        .get(rec::CONFIG_KEY_BASE)
        .map_or_else(|| PathBuf::from("."), PathBuf::from);
    dexrig_fitd::config::parse(text, &format!("{path} (recorded configuration)"), &base).map_err(
        |e| FittedError::Config {
            path: path.to_owned(),
            message: e.to_string(),
        },
    )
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
        eprintln!("{name}: {c}: read up to there");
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
                eprintln!("{}: {c}: read up to there", t.display());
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
