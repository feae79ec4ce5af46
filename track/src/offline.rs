//! Offline fitting of a recording (`dexrig fit`): one process, no shared memory. The
//! recording's depth is read set by set, in file order, and fitted by the same
//! [`Tracker`] the daemon runs, as fast as the CPU allows; the output has the daemon's topics.
//!
//! **Raw recordings** (`dexrig import-dexycb`) have no `/fit/poses`: their `/raw/sets`
//! message after each set's depth names the set's sequence, slot and cameras instead.
//!
//! **Equal to live.** A set is rebuilt from what the daemon recorded for it: each camera's
//! depth (`/cam/<serial>/depth`, back-projected by the same fusion), its `/fit/poses` (sequence,
//! frame slot, cameras, the work the control loop gave it, the set on which the hand worker's
//! result was taken) and its `/truth/poses`. The hand worker runs in lockstep
//! ([`WorkerMode::Lockstep`]), so a recording made with `logging.depth_every = 1` and no
//! logger drops is fitted to the live poses, number for number.
//!
//! **The configuration** is the recording's own (its `dexrig.config` metadata record: the
//! TOML text, the folder it was resolved in, the flags, the meshes by path and SHA-256) unless
//! one is given; a mesh whose hash differs from the recorded one is warned about.
//!
//! **`--from-s T`** restores the last `/fit/state` snapshot at or before `T` s after the first
//! set and fits from the set after it (the hand worker then delivers on the next set: that
//! part of a live run is not reproduced).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use dexrig_contract::clock::Clock;
use dexrig_contract::recording::{self as rec, Topic};
use dexrig_contract::{FrameHeader, TruthMessage};
use dexrig_fit::math::Vec3;
use dexrig_recording::reader::{Item, Reader};
use dexrig_recording::ConfigMetadata;

use crate::assembler::{Arrival, FrameSet};
use crate::budget::Work;
use crate::config::{ConfigError, Resolved};
use crate::fusion::fusion_for;
use crate::record::Snapshot;
use crate::set::{Frame, PipelineFlags, Set};
use crate::stats::{mean_max, p50_max, MeanMax, P50Max, RunStats};
use crate::tracker::{
    Models, Replayed, TrackInput, TrackOutput, Tracker, TrackerError, TrackerSetup, WorkerMode,
};
use dexrig_recording::logger::{LogSender, Logger, LoggerOptions, LoggerStats, StartOptions};

/// What to fit and how.
#[derive(Debug, Clone, Default)]
pub struct FitOptions {
    /// The recording (MCAP, written by `dexrig-fitd`).
    pub recording: PathBuf,
    /// The configuration; `None`: the recording's own.
    pub config: Option<PathBuf>,
    /// The output recording.
    pub out: PathBuf,
    /// Start at the snapshot at or before this many seconds after the first set.
    pub from_s: Option<f64>,
    /// Solver threads (`[solver] threads`); `None`: the configuration's.
    pub threads: Option<usize>,
    /// Start hand and objects from the recorded truth; `None`: as the recording was made.
    pub init_from_truth: Option<bool>,
    /// Replace an existing `out` (`--force`). Never an input (the recording, the
    /// configuration, a mesh): that is refused always, as is a device, FIFO or folder.
    pub force: bool,
}

/// Progress, after each fitted set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// Sets fitted.
    pub sets: u64,
    /// Bytes of the recording read.
    pub bytes_read: u64,
    /// Its size.
    pub bytes_total: u64,
}

/// What `dexrig fit --json` prints.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FitSummary {
    /// Sets fitted.
    pub sets: u64,
    /// Wall time (s).
    pub seconds: f64,
    /// Sets per second.
    pub sets_per_s: f64,
    /// The recording.
    pub recording: String,
    /// The output recording.
    pub out: String,
    /// Where the configuration came from: a path, or `recording`.
    pub config: String,
    /// The recording ended mid-file (cut or corrupt): fitted up to its last readable set.
    pub truncated: bool,
    /// With `--from-s`: the sequence of the snapshot restored.
    pub from_sequence: Option<u64>,
    /// ADD-S against the recorded truth (mm), when truth was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub object_add_s_mm: Option<MeanMax>,
    /// Hand MPJPE against the recorded truth (mm), when truth was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hand_mpjpe_mm: Option<MeanMax>,
    /// Sets in which the hand was lost.
    pub hand_lost: u64,
    /// Per object summed: sets in which it was lost.
    pub object_lost: u64,
    /// Re-initialisations (hand and objects).
    pub reinits: u64,
    /// Hands found by acquisition from depth alone.
    pub hand_acquisitions: u64,
    /// Tracks replaced after a check.
    pub hand_switches: u64,
    /// Object detections run (start-up, after loss, after failed checks).
    #[serde(default)]
    pub object_detections: u64,
    /// Their time (ms): median and maximum.
    #[serde(default)]
    pub object_detect_ms: P50Max,
    /// Detections that replaced a tracked or lost pose.
    #[serde(default)]
    pub object_redetections: u64,
    /// Whole hand searches run (from nothing, or a check's fresh search).
    #[serde(default)]
    pub hand_searches: u64,
    /// Their times (ms).
    #[serde(default)]
    pub hand_search_ms: crate::stats::Quantiles,
    /// Candidate hand poses fitted (searches, checks and refines).
    #[serde(default)]
    pub hand_search_candidates: u64,
}

/// Why a recording could not be fitted.
#[derive(Debug, thiserror::Error)]
pub enum OfflineError {
    /// The recording could not be opened or read from the start.
    #[error("{path}: {message}")]
    Read {
        /// The file.
        path: String,
        /// What failed.
        message: String,
    },
    /// No configuration given and none recorded.
    #[error("{0}: no dexrig.config metadata (recorded by an older dexrig-fitd?): give --config")]
    NoConfig(String),
    /// The configuration (given or recorded) is invalid.
    #[error("configuration: {0}")]
    Config(ConfigError),
    /// The recording holds no depth.
    #[error("{0}: no depth recorded: record with [logging] depth = true and depth_every = 1 (dexrig demo --depth-every 1)")]
    NoDepth(String),
    /// Depth was recorded for every n-th set only.
    #[error("{path}: depth recorded for every {every}th set only: offline fitting needs every set; record with [logging] depth_every = 1 (dexrig demo --depth-every 1)")]
    Decimated {
        /// The file.
        path: String,
        /// `logging.depth_every` of the recording.
        every: u32,
    },
    /// A set whose depth is missing for a camera it names.
    #[error("{path}: set {sequence} has no depth for camera {camera} (depth_every > 1, or the logger dropped it: see log_dropped_by_topic in the daemon's summary); record with [logging] depth_every = 1")]
    MissingDepth {
        /// The file.
        path: String,
        /// The set.
        sequence: u64,
        /// The camera's serial.
        camera: String,
    },
    /// Depth from a camera the configuration does not have.
    #[error("{path}: depth of camera {serial}, which the configuration has no camera for")]
    UnknownCamera {
        /// The file.
        path: String,
        /// The serial.
        serial: String,
    },
    /// A depth image that does not fit its camera.
    #[error("{path}: camera {serial}: {message}")]
    BadFrame {
        /// The file.
        path: String,
        /// The serial.
        serial: String,
        /// What is wrong.
        message: String,
    },
    /// A dexrig JSON message that does not parse.
    #[error("{path}: {topic}: {message}")]
    BadMessage {
        /// The file.
        path: String,
        /// The topic.
        topic: &'static str,
        /// What is wrong.
        message: String,
    },
    /// No snapshot to start from.
    #[error("{path}: no /fit/state at or before {from_s} s (snapshots every logging.snapshot_s; {found})")]
    NoSnapshot {
        /// The file.
        path: String,
        /// `--from-s`.
        from_s: f64,
        /// What was found.
        found: String,
    },
    /// The tracker.
    #[error("tracker: {0}")]
    Tracker(TrackerError),
    /// The output may not be written there (it exists and `force` is off, it is an input, a
    /// device, FIFO or folder, its folder is missing), or could not be renamed into place.
    #[error("{0}")]
    File(dexrig_files::FileError),
    /// Nothing was fitted: the output is not written.
    #[error("{path}: no set fitted ({why}); nothing written to {out}")]
    NoSets {
        /// The recording.
        path: String,
        /// Why there was none.
        why: String,
        /// The output not written.
        out: String,
    },
    /// The output.
    #[error("{path}: {cause}")]
    Output {
        /// The output file.
        path: String,
        /// Why (in the message only, not also a `source()`, so `{:#}` chains print it once).
        cause: std::io::Error,
    },
}

// By hand instead of `#[from]`: the causes are in the messages only, not also `source()`.
impl From<ConfigError> for OfflineError {
    fn from(e: ConfigError) -> Self {
        Self::Config(e)
    }
}
impl From<TrackerError> for OfflineError {
    fn from(e: TrackerError) -> Self {
        Self::Tracker(e)
    }
}

/// Timings on the monotonic clock; times of the recording are Unix ns already, so the
/// realtime offset is 0 (the output carries the recorded times).
struct OfflineClock;

impl Clock for OfflineClock {
    fn monotonic_ns(&self) -> u64 {
        dexrig_contract::clock::monotonic_ns()
    }
    fn realtime_offset_ns(&self) -> i64 {
        0
    }
}

/// Whether a message of `topic` matters to a fit at all (the others are passed over).
fn fitted_topic(topic: &Topic) -> bool {
    matches!(
        topic,
        Topic::Depth(_) | Topic::FitPoses | Topic::RawSets | Topic::TruthPoses | Topic::FitState
    )
}

/// The recording, streamed by [`dexrig_recording::reader`]; with `skip_depth` (the first pass
/// of `--from-s`), depth payloads are not kept.
fn open_stream(path: &Path, skip_depth: bool) -> Result<Reader, OfflineError> {
    let r = Reader::open(path).map_err(|e| OfflineError::Read {
        path: e.path,
        message: e.message,
    })?;
    Ok(if skip_depth {
        r.keep_payload(|t| !matches!(t, Topic::Depth(_)))
    } else {
        r
    })
}

/// The next item of `stream` that matters to a fit ([`fitted_topic`]).
fn next_item(stream: &mut Reader) -> Option<Item> {
    stream.find(|i| match i {
        Item::Metadata(_) => true,
        Item::Message { topic, .. } => fitted_topic(topic),
    })
}

/// The fields of `/fit/poses` a set is rebuilt from: the recording's own message type.
type PosesRecord = dexrig_recording::FitPoses;

/// One camera's recorded depth frame of the set being read.
struct Depth {
    width: u32,
    height: u32,
    depth: Vec<u16>,
    log_ns: u64,
    publish_ns: u64,
}

/// The configuration: given, or the recording's own (with the recorded mesh hashes checked).
fn configuration(
    opts: &FitOptions,
    meta: Option<&ConfigMetadata>,
    path: &str,
) -> Result<(Resolved, String), OfflineError> {
    if let Some(c) = &opts.config {
        return Ok((crate::config::load(c)?, c.display().to_string()));
    }
    let m = meta.ok_or_else(|| OfflineError::NoConfig(path.to_owned()))?;
    let text = m
        .toml
        .as_ref()
        .ok_or_else(|| OfflineError::NoConfig(path.to_owned()))?;
    let base = m.base();
    let name = m.config_name(path);
    let cfg = crate::config::parse(text, &name, &base)?;
    for o in &cfg.objects {
        if let Some(recorded) = m.meshes.get(&o.name) {
            let now = crate::record::mesh_hash(o);
            if !recorded.ends_with(&now) {
                tracing::warn!(
                    "{path}: object {}: the mesh is not the one recorded ({recorded}; now {now}): the fit will differ from the recording's",
                    o.name
                );
            }
        }
    }
    Ok((cfg, "recording".to_owned()))
}

/// The depth unit of each camera (m per count), as recorded; 1 mm when not.
fn depth_units(cfg: &Resolved, meta: Option<&ConfigMetadata>) -> Vec<f32> {
    cfg.cameras
        .iter()
        .map(|c| {
            meta.and_then(|m| m.depth_unit_m(&c.serial))
                .unwrap_or(0.001)
        })
        .collect()
}

fn decode_depth(
    path: &str,
    serial: &str,
    data: &[u8],
    log_ns: u64,
    publish_ns: u64,
) -> Result<Depth, OfflineError> {
    let bad = |message: String| OfflineError::BadFrame {
        path: path.to_owned(),
        serial: serial.to_owned(),
        message,
    };
    let img = dexrig_recording::depth::decode(data).map_err(|e| bad(e.to_string()))?;
    let depth = img.depth;
    Ok(Depth {
        width: img.width,
        height: img.height,
        depth,
        log_ns,
        publish_ns,
    })
}

/// The last snapshot at or before `from_s` after the first set (first pass, no depth).
fn find_snapshot(path: &Path, from_s: f64) -> Result<Snapshot, OfflineError> {
    let name = path.display().to_string();
    let mut s = open_stream(path, true)?;
    let mut first: Option<u64> = None;
    let mut best: Option<Snapshot> = None;
    let mut seen = 0usize;
    while let Some(item) = next_item(&mut s) {
        let Item::Message { topic, data, .. } = item else {
            continue;
        };
        match topic {
            Topic::FitPoses if first.is_none() => {
                let p: PosesRecord =
                    serde_json::from_slice(&data).map_err(|e| OfflineError::BadMessage {
                        path: name.clone(),
                        topic: rec::FIT_POSES,
                        message: e.to_string(),
                    })?;
                first = Some(p.capture_unix_ns);
            }
            Topic::FitState => {
                let snap: Snapshot =
                    serde_json::from_slice(&data).map_err(|e| OfflineError::BadMessage {
                        path: name.clone(),
                        topic: rec::FIT_STATE,
                        message: e.to_string(),
                    })?;
                seen += 1;
                let t0 = first.unwrap_or(snap.capture_unix_ns);
                let at_s = snap.capture_unix_ns.saturating_sub(t0) as f64 * 1e-9;
                if at_s <= from_s {
                    best = Some(snap);
                }
            }
            _ => {}
        }
    }
    best.ok_or(OfflineError::NoSnapshot {
        path: name,
        from_s,
        found: format!("{seen} snapshots in the recording"),
    })
}

/// One set as recorded: its `/fit/poses`, each camera's depth, and the truth recorded with it.
struct RecordedSet {
    poses: PosesRecord,
    depth: Vec<Option<Depth>>,
    truth: Vec<TruthMessage>,
}

/// Groups the recording's messages into sets: a set's depth comes before its `/fit/poses`,
/// its truth after, and the next set's depth (or poses) ends it.
struct SetReader {
    stream: Reader,
    /// Messages read while looking for the configuration, handed out first.
    lookahead: std::collections::VecDeque<Item>,
    serial_index: BTreeMap<String, usize>,
    pending: Vec<Option<Depth>>,
    ready: Option<RecordedSet>,
    any_depth: bool,
    truncated: bool,
}

impl SetReader {
    fn item(&mut self) -> Option<Item> {
        if let Some(i) = self.lookahead.pop_front() {
            return Some(i);
        }
        let item = next_item(&mut self.stream);
        if item.is_none() && !self.truncated {
            if let Some(d) = self.stream.damage() {
                tracing::warn!(
                    "{}: damaged or cut short: {d}; fitted every readable set",
                    self.stream.path()
                );
                self.truncated = true;
            }
        }
        item
    }

    /// The next complete set, `None` at the end of the readable file.
    fn next_set(&mut self) -> Result<Option<RecordedSet>, OfflineError> {
        let path = self.stream.path().to_owned();
        while let Some(item) = self.item() {
            let Item::Message {
                topic,
                log_ns,
                publish_ns,
                data,
            } = item
            else {
                continue;
            };
            match topic {
                Topic::Depth(serial) => {
                    let Some(&i) = self.serial_index.get(&serial) else {
                        return Err(OfflineError::UnknownCamera { path, serial });
                    };
                    self.any_depth = true;
                    self.pending[i] =
                        Some(decode_depth(&path, &serial, &data, log_ns, publish_ns)?);
                    if let Some(r) = self.ready.take() {
                        return Ok(Some(r));
                    }
                }
                Topic::FitPoses | Topic::RawSets => {
                    let bad = |e: serde_json::Error| OfflineError::BadMessage {
                        path: path.clone(),
                        topic: if topic == Topic::RawSets {
                            rec::RAW_SETS
                        } else {
                            rec::FIT_POSES
                        },
                        message: e.to_string(),
                    };
                    let poses: PosesRecord = if topic == Topic::RawSets {
                        serde_json::from_slice(&data)
                            .map(PosesRecord::from_raw_set)
                            .map_err(bad)?
                    } else {
                        serde_json::from_slice(&data).map_err(bad)?
                    };
                    if !self.any_depth && !poses.cameras_present.is_empty() {
                        return Err(OfflineError::NoDepth(path));
                    }
                    let depth = std::mem::replace(
                        &mut self.pending,
                        (0..self.serial_index.len()).map(|_| None).collect(),
                    );
                    let done = self.ready.replace(RecordedSet {
                        poses,
                        depth,
                        truth: Vec::new(),
                    });
                    if done.is_some() {
                        return Ok(done);
                    }
                }
                Topic::TruthPoses => {
                    let t = rec::parse_truth(&data).map_err(|e| OfflineError::BadMessage {
                        path: path.clone(),
                        topic: rec::TRUTH_POSES,
                        message: e.to_string(),
                    })?;
                    if let Some(r) = &mut self.ready {
                        r.truth.push(t);
                    }
                }
                _ => {}
            }
        }
        Ok(self.ready.take())
    }
}

/// Opens the recording and reads up to its configuration's metadata record (it comes first in
/// a dexrig recording; with `--config` given it is still read, for the depth units and flags).
fn open_recording(
    path: &Path,
) -> Result<(Reader, Option<ConfigMetadata>, Vec<Item>), OfflineError> {
    let mut stream = open_stream(path, false)?;
    let mut lookahead = Vec::new();
    loop {
        match next_item(&mut stream) {
            Some(Item::Metadata(m)) => {
                if let Some(c) = ConfigMetadata::from_record(&m) {
                    return Ok((stream, Some(c), lookahead));
                }
            }
            Some(item) => {
                let first_poses = matches!(
                    &item,
                    Item::Message {
                        topic: Topic::FitPoses | Topic::RawSets,
                        ..
                    }
                );
                lookahead.push(item);
                if first_poses {
                    return Ok((stream, None, lookahead));
                }
            }
            None => {
                // Nothing readable at all: say what broke it.
                if lookahead.is_empty() {
                    if let Some(d) = stream.damage() {
                        return Err(OfflineError::Read {
                            path: stream.path().to_owned(),
                            message: format!("nothing readable: {d}"),
                        });
                    }
                }
                return Ok((stream, None, lookahead));
            }
        }
    }
}

/// The output: the daemon's logger, lossless, one file, writing `out`'s temporary file (a
/// one-shot output: never created by the logger, no retry after an error).
fn start_output(
    out: &dexrig_files::OutputFile,
    cfg: &Resolved,
) -> Result<(Logger, LogSender), OfflineError> {
    let tmp = out.temp_path();
    let dir = tmp
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
    Logger::start_with(
        LoggerOptions {
            dir,
            file: tmp.file_name().map(|f| f.to_string_lossy().into_owned()),
            queue: cfg.logging.queue.max(64),
            rotate_bytes: u64::MAX,
            rotate_after: std::time::Duration::from_secs(u64::from(u32::MAX)),
            compression: match cfg.logging.compression.as_str() {
                "zstd" => Some(mcap::Compression::Zstd),
                "lz4" => Some(mcap::Compression::Lz4),
                _ => None,
            },
            lossless: true,
        },
        StartOptions::one_shot(),
    )
    .map_err(|cause| OfflineError::Output {
        path: out.path().display().to_string(),
        cause,
    })
}

/// The output's first write error, if there was one (named by the final path: the logger's
/// text names the temporary file, which is removed).
fn output_error(out: &dexrig_files::OutputFile, st: &LoggerStats) -> Option<OfflineError> {
    let message = st.error_text(out.temp_path())?;
    Some(OfflineError::Output {
        path: out.path().display().to_string(),
        cause: std::io::Error::other(message),
    })
}

/// Waits for the output to be written and renames it into place; its first write error, if
/// any (the temporary file is then removed and an old output stays as it was).
fn finish_output(out: dexrig_files::OutputFile, logger: Logger) -> Result<(), OfflineError> {
    let st = logger.finish();
    if let Some(e) = output_error(&out, &st) {
        return Err(e);
    }
    out.commit().map_err(OfflineError::File)?;
    Ok(())
}

/// The flags: given, or as recorded.
fn flags_of(opts: &FitOptions, meta: Option<&ConfigMetadata>) -> PipelineFlags {
    let recorded = PipelineFlags::from_args(meta.and_then(|m| m.flags.as_deref()).unwrap_or(""));
    PipelineFlags {
        init_from_truth: opts.init_from_truth.unwrap_or(recorded.init_from_truth),
        record_truth: recorded.record_truth,
    }
}

/// What the live run decided for the set (see [`Replayed`]); from a snapshot the worker's
/// recorded timing no longer applies.
fn replayed(p: &PosesRecord, cfg: &Resolved, from_snapshot: bool) -> Replayed {
    Replayed {
        work: Work {
            points: p.budget_points.unwrap_or(cfg.budget.max_points),
            passes: p.max_passes.unwrap_or(cfg.budget.max_passes),
        },
        worker_taken: if from_snapshot {
            None
        } else {
            p.worker_taken.as_ref().map(Option::is_some)
        },
        detect_taken: if from_snapshot { None } else { p.detect_taken },
    }
}

/// The configuration to fit with (the recording's own, or `opts.config`) and where it came
/// from, checked: the files it reads are inputs `--out` must not overwrite, `--threads`
/// applied, and a recording's own configuration must have recorded depth of every set.
fn fit_configuration(
    opts: &FitOptions,
    meta: Option<&ConfigMetadata>,
    path: &str,
) -> Result<(Resolved, String), OfflineError> {
    let (mut cfg, config_from) = configuration(opts, meta, path)?;
    // The files the configuration reads are inputs too.
    let read: Vec<&Path> = cfg
        .objects
        .iter()
        .filter_map(|o| o.mesh_path.as_deref())
        .chain(cfg.hand.shape_file.as_deref())
        .collect();
    dexrig_files::check_output(
        &opts.out,
        &dexrig_files::OutputRule {
            force: true,
            inputs: &read,
            what: "--out",
        },
    )
    .map_err(OfflineError::File)?;
    if let Some(n) = opts.threads {
        cfg.solver.threads = n;
    }
    if opts.config.is_none() && (!cfg.logging.depth || cfg.logging.depth_every > 1) {
        return Err(if cfg.logging.depth {
            OfflineError::Decimated {
                path: path.to_owned(),
                every: cfg.logging.depth_every,
            }
        } else {
            OfflineError::NoDepth(path.to_owned())
        });
    }
    Ok((cfg, config_from))
}

/// Why a fit produced no set: every set damaged, none after the snapshot, or none with depth.
fn no_sets(path: String, skip_to: Option<u64>, skipped: u64, opts: &FitOptions) -> OfflineError {
    let why = match (skip_to, skipped) {
        (_, n) if n > 0 => {
            format!("every set with depth was in a damaged part of the file ({n} skipped)")
        }
        (Some(s), _) => format!("no set after the snapshot of set {s}"),
        (None, _) => format!(
            "no {} or {} message with depth in it",
            rec::FIT_POSES,
            rec::RAW_SETS
        ),
    };
    OfflineError::NoSets {
        path,
        why,
        out: opts.out.display().to_string(),
    }
}

/// Fits `opts.recording` into `opts.out`; `progress` is called after each set.
///
/// # Errors
/// See [`OfflineError`]. A recording that ends mid-file is not an error: it is fitted up to
/// its last readable set, with a warning, and `truncated` is set.
pub fn fit_recording(
    opts: &FitOptions,
    progress: &mut dyn FnMut(Progress),
) -> Result<FitSummary, OfflineError> {
    let t_wall = std::time::Instant::now();
    let path = opts.recording.display().to_string();
    // The output rule first, before any work: never over an input, never over an existing
    // file without `force`; written to a temporary file renamed into place at the end.
    let mut inputs: Vec<&Path> = vec![&opts.recording];
    if let Some(c) = &opts.config {
        inputs.push(c);
    }
    let output = dexrig_files::OutputFile::create(
        &opts.out,
        &dexrig_files::OutputRule {
            force: opts.force,
            inputs: &inputs,
            what: "--out",
        },
    )
    .map_err(OfflineError::File)?;
    let snapshot = match opts.from_s {
        Some(t) => Some(find_snapshot(&opts.recording, t)?),
        None => None,
    };
    let (stream, meta, lookahead) = open_recording(&opts.recording)?;
    let (cfg, config_from) = fit_configuration(opts, meta.as_ref(), &path)?;
    let units = depth_units(&cfg, meta.as_ref());
    let mut reader = SetReader {
        stream,
        lookahead: lookahead.into(),
        serial_index: cfg
            .cameras
            .iter()
            .enumerate()
            .map(|(i, c)| (c.serial.clone(), i))
            .collect(),
        pending: (0..cfg.cameras.len()).map(|_| None).collect(),
        ready: None,
        any_depth: false,
        truncated: false,
    };
    let (logger, log) = start_output(&output, &cfg)?;
    let clock: Arc<dyn Clock> = Arc::new(OfflineClock);
    let stats = Mutex::new(RunStats::new(cfg.cameras.len(), cfg.objects.len()));
    let fusion = fusion_for(&cfg);
    let models = Models::build(&cfg, clock.as_ref())?;
    let mut tracker = Tracker::new(TrackerSetup {
        cfg: &cfg,
        flags: flags_of(opts, meta.as_ref()),
        models: &models,
        fusion: &fusion,
        stats: &stats,
        clock,
        worker: WorkerMode::Lockstep,
        record: true,
    })?;
    let skip_to = snapshot.as_ref().map(|s| s.sequence);
    if let Some(s) = &snapshot {
        tracker.restore(s)?;
        tracing::info!("{path}: starting after set {}", s.sequence);
    }
    let mut out = TrackOutput::default();
    let mut sets = 0u64;
    let mut skipped = 0u64;
    while let Some(r) = reader.next_set()? {
        if skip_to.is_some_and(|s| r.poses.sequence <= s) {
            continue;
        }
        let set = match rebuild_set(
            &path,
            &cfg,
            &fusion,
            &units,
            &reader.serial_index,
            &r.poses,
            r.depth,
        ) {
            Ok(s) => s,
            // A set whose depth was in a damaged chunk: skipped, not an error, once the read
            // has met damage (an intact recording without the depth is one that cannot be
            // fitted).
            Err(OfflineError::MissingDepth {
                sequence, camera, ..
            }) if reader.stream.problems() > 0 => {
                tracing::warn!(
                    "{path}: set {sequence}: the depth of camera {camera} was in a damaged part of the file: set skipped"
                );
                skipped += 1;
                reader.truncated = true;
                continue;
            }
            Err(e) => return Err(e),
        };
        let input = TrackInput {
            set: &set,
            truth: &r.truth,
            replayed: Some(replayed(&r.poses, &cfg, skip_to.is_some())),
        };
        tracker.process(&input, &mut out);
        tracker.postprocess(&set, &mut out);
        for item in out.log.drain(..) {
            log.send(item);
        }
        sets += 1;
        let (bytes_read, bytes_total) = reader.stream.progress();
        progress(Progress {
            sets,
            bytes_read,
            bytes_total,
        });
        // Stop fast: an output that cannot be written ends the fit.
        if let Some(e) = output_error(&output, log.stats()) {
            return Err(e);
        }
    }
    tracker.stop();
    drop(tracker);
    drop(log);
    if sets == 0 {
        logger.finish();
        return Err(no_sets(path, skip_to, skipped, opts));
    }
    finish_output(output, logger)?;
    let st = stats.lock().map_err(|_| OfflineError::Read {
        path: path.clone(),
        message: "stats poisoned".into(),
    })?;
    let seconds = t_wall.elapsed().as_secs_f64();
    Ok(FitSummary {
        sets,
        seconds,
        sets_per_s: if seconds > 0.0 {
            sets as f64 / seconds
        } else {
            0.0
        },
        recording: path,
        out: opts.out.display().to_string(),
        config: config_from,
        truncated: reader.truncated,
        from_sequence: skip_to,
        ..FitSummary::from_stats(&st)
    })
}

impl FitSummary {
    /// The counters of a run (the accuracy keys only when truth was scored).
    fn from_stats(st: &RunStats) -> Self {
        let truth =
            !st.hand_mpjpe_mm.is_empty() || st.object_add_s_mm.iter().any(|v| !v.is_empty());
        Self {
            sets: 0,
            seconds: 0.0,
            sets_per_s: 0.0,
            recording: String::new(),
            out: String::new(),
            config: String::new(),
            truncated: false,
            from_sequence: None,
            object_add_s_mm: truth.then(|| mean_max(&st.object_add_s_mm.concat())),
            hand_mpjpe_mm: truth.then(|| mean_max(&st.hand_mpjpe_mm)),
            hand_lost: st.hand_lost,
            object_lost: st.object_lost.iter().sum(),
            reinits: st.reinits,
            hand_acquisitions: st.hand_acquisitions,
            hand_switches: st.hand_switches,
            object_detections: st.object_detections,
            object_detect_ms: p50_max(&st.object_detect_ms),
            object_redetections: st.object_redetections,
            hand_searches: st.hand_searches,
            hand_search_ms: crate::stats::quantiles(&st.hand_search_ms),
            hand_search_candidates: st.hand_search_candidates,
        }
    }
}

/// A set as the daemon fitted it: its cameras' depth, back-projected and cropped by the
/// same fusion, with the recorded sequence, slot and times (Unix ns).
fn rebuild_set(
    path: &str,
    cfg: &Resolved,
    fusion: &crate::fusion::Fusion,
    units: &[f32],
    serial_index: &BTreeMap<String, usize>,
    p: &PosesRecord,
    mut depth: Vec<Option<Depth>>,
) -> Result<Set, OfflineError> {
    let mut present = 0u64;
    let mut frames: Vec<Option<Arrival<Frame>>> = (0..cfg.cameras.len()).map(|_| None).collect();
    for serial in &p.cameras_present {
        let Some(&i) = serial_index.get(serial) else {
            return Err(OfflineError::UnknownCamera {
                path: path.to_owned(),
                serial: serial.clone(),
            });
        };
        let Some(d) = depth[i].take() else {
            return Err(OfflineError::MissingDepth {
                path: path.to_owned(),
                sequence: p.sequence,
                camera: serial.clone(),
            });
        };
        let k = cfg.cameras[i].intrinsics;
        if d.width != k.width || d.height != k.height {
            return Err(OfflineError::BadFrame {
                path: path.to_owned(),
                serial: serial.clone(),
                message: format!(
                    "set {}: depth {}×{}, the configuration's camera is {}×{}",
                    p.sequence, d.width, d.height, k.width, k.height
                ),
            });
        }
        let mut header = FrameHeader::new(serial, i as u32, d.width, d.height);
        header.device_frame_counter = p.frame_slot;
        header.depth_unit_m = units[i];
        header.host_monotonic_ns = d.publish_ns;
        let mut points: Vec<Vec3> = Vec::new();
        fusion.project(i, &d.depth, units[i], &mut points);
        present |= 1 << i;
        frames[i] = Some(Arrival {
            camera: i,
            capture_ns: d.publish_ns,
            receive_ns: d.log_ns,
            frame: Frame {
                header,
                depth: d.depth,
                points,
            },
        });
    }
    let complete_ns = frames
        .iter()
        .flatten()
        .map(|a| a.receive_ns)
        .max()
        .unwrap_or(p.capture_unix_ns);
    Ok(FrameSet {
        sequence: p.sequence,
        frames,
        present,
        capture_ns: p.capture_unix_ns,
        complete_ns,
    })
}
