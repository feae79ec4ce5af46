//! The replay source: publishes one camera's depth frames (and, if recorded, the truth) from a
//! dexrig MCAP recording of `dexrig-fitd`, as a live capture process would.
//!
//! Topics read (their names: `dexrig_ipc_schema::recording`; the writer: `track/src/record.rs`, `recording/src/logger.rs`, `recording/src/foxglove_msgs.rs`):
//!
//! | topic | what |
//! |---|---|
//! | `/cam/<serial>/depth` | `foxglove.RawImage`, `16UC1` (little-endian u16, `step = width·2`); `publish_time` = capture time (Unix ns), `timestamp` = the frame set's capture time |
//! | `/cam/<serial>/calibration` | `foxglove.CameraCalibration`: the frame size every depth frame must have |
//! | `/fit/poses` (or `/raw/sets` in a raw recording) | JSON; `frame_slot` of the frame set, matched by `publish_time` = the depth `timestamp` |
//! | `/truth/poses` | JSON `{frame_slot, hand_params[51], keypoints[21][3], objects[[x,y,z,w,tx,ty,tz]…]}`, matched the same way |
//!
//! **Reading.** The file is streamed twice with the sans-io [`LinearReader`] over a [`File`],
//! never loaded whole: [`ReplaySource::open`] scans it once for the serials, the calibration,
//! a small index of every depth frame (capture times; no pixels; the camera's frames decoded to
//! check encoding and size, other cameras' only by header when the serial is given), the frame
//! slots and (with truth) the truth messages; playback then streams the camera's depth
//! messages in file order. A recording cut short or corrupt (e.g. "Chunk ended in the middle of a record") is
//! replayed up to the last complete message, with a warning.
//!
//! **Pacing.** The source is always [`Source::device_paced`]: the capture loop takes each frame
//! when `next_frame` returns it. With [`Pacing::Speed`] `next_frame` sleeps until the frame's
//! due time [`due_ns`]: the start instant (the shared epoch when one is set through
//! [`ReplaySource::epoch_cell`], else the first `next_frame` call) plus the frame's recorded
//! capture time after the recording's first depth frame (of any camera, so cameras replayed
//! from one file keep their offsets), divided by the speed. [`Pacing::Fast`] never sleeps.
//!
//! **Frame counter.** The recorded frame slot (`/fit/poses`) when every frame of the camera has
//! one, else the frame's index in the recording (in a cut recording, the last frames whose
//! frame set lost its `/fit/poses` to the cut are dropped). Frames missing from the recording (decimation
//! by `logging.depth_every`, cameras missing from a set) are not invented: the counter jumps,
//! and the capture loop counts them as lost and sets `GAP_BEFORE`. Looping adds the recording's
//! span of slots per pass, so the counter keeps rising. The device timestamp is the recorded
//! capture time (Unix ns).

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

use dexrig_salvage::{SalvageError, Salvaged, Salvager};
use foxglove::schemas::{CameraCalibration, RawImage};
use foxglove::Decode;
use mcap::records::MessageHeader;

use dexrig_ipc_schema::TruthMessage;

use crate::clock::{monotonic_ns, sleep_unless_stopped};
use crate::source::{FrameMeta, Source, SourceError, SourceInfo};

/// The slowest replay speed factor (`--speed`): a hundredth of the recorded pace.
pub const MIN_SPEED: f64 = 0.01;
/// The fastest replay speed factor (`--speed`; faster: `--fast`).
pub const MAX_SPEED: f64 = 100.0;

/// How fast to replay.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pacing {
    /// The recorded capture times divided by this factor (1 = realtime, 2 = twice as fast).
    Speed(f64),
    /// As fast as the file reads and decodes: no sleeping, and nothing waits for subscribers.
    Fast,
}

/// Replay settings.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayConfig {
    /// The MCAP recording.
    pub recording: PathBuf,
    /// The camera to publish; `None`: the `camera`-th serial of the recording, sorted.
    pub serial: Option<String>,
    /// Index into the recording's sorted serials when `serial` is `None` (default 0).
    pub camera: Option<usize>,
    /// Timing.
    pub pacing: Pacing,
    /// Start again after the last frame instead of ending.
    pub looping: bool,
    /// Read `/truth/poses` and provide it as [`Source::truth`].
    pub truth: bool,
    /// How long the source waits after the last frame before reporting the end: the samples
    /// of an iceoryx2 publisher vanish with its process, so a subscriber must take the last
    /// frames (all of a short `--fast` burst) before the process exits.
    pub linger: std::time::Duration,
}

impl ReplayConfig {
    /// Realtime, camera 0, no loop, no truth.
    pub fn new(recording: impl Into<PathBuf>) -> Self {
        Self {
            recording: recording.into(),
            serial: None,
            camera: None,
            pacing: Pacing::Speed(1.0),
            looping: false,
            truth: false,
            linger: std::time::Duration::from_millis(500),
        }
    }
}

/// Replay errors; each names the file and the topic or serial.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The file cannot be opened or read.
    #[error("{path}: cannot read the recording: {cause}")]
    Io {
        /// File.
        path: String,
        /// Cause (in the message, not also a `source()`, so `{:#}` does not repeat it).
        cause: std::io::Error,
    },
    /// Not an MCAP file, or nothing in it could be read.
    #[error("{path}: not a readable MCAP recording: {message}")]
    NotMcap {
        /// File.
        path: String,
        /// The reader's message.
        message: String,
    },
    /// The recording has no depth topics.
    #[error("{path}: no /cam/<serial>/depth messages (recorded with [logging] depth = false?)")]
    NoDepth {
        /// File.
        path: String,
    },
    /// The serial (or camera index) is not in the recording.
    #[error("{path}: {what} is not in the recording; its cameras are {found}")]
    Serial {
        /// File.
        path: String,
        /// `serial X` or `camera N`.
        what: String,
        /// The serials with depth, sorted, comma-separated.
        found: String,
    },
    /// A message that cannot be used.
    #[error("{path}: {topic} message {index}: {message}")]
    Message {
        /// File.
        path: String,
        /// Topic.
        topic: String,
        /// Index of the message on its topic (0-based).
        index: usize,
        /// What is wrong.
        message: String,
    },
    /// A speed factor outside [`MIN_SPEED`]–[`MAX_SPEED`].
    #[error("--speed {0}: give a factor from {MIN_SPEED} to {MAX_SPEED} (1 = the recorded pace)")]
    Speed(f64),
}

impl From<ReplayError> for SourceError {
    fn from(e: ReplayError) -> Self {
        SourceError::Source(Box::new(e))
    }
}

use dexrig_ipc_schema::recording::{self as rec, Topic};

fn topic_kind(topic: &str) -> Topic {
    Topic::parse(topic)
}

/// What to do with a message on a topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Want {
    /// Skip it.
    Skip,
    /// Its header only (no copy of the data).
    Header,
    /// Header and data.
    Data,
}

/// A message read from the stream.
struct Msg {
    channel: u16,
    header: MessageHeader,
    /// Empty unless [`Want::Data`].
    data: Vec<u8>,
    /// `data` was read ([`Want::Data`]).
    full: bool,
}

/// Messages of an MCAP file in file order, streamed from a [`File`] by the salvaging scanner
/// ([`Salvager`]): damaged chunks and records are skipped (the scanner resyncs at the next
/// record that parses cleanly), and no header field can make it allocate more than the file
/// holds ([`dexrig_salvage::MAX_RECORD_LEN`], [`dexrig_salvage::MAX_CHUNK_UNCOMPRESSED`]).
struct Stream {
    salvager: Salvager<File>,
    topics: HashMap<u16, Topic>,
}

fn salvage_error(path: &Path, e: SalvageError) -> ReplayError {
    let name = path.display().to_string();
    match e {
        SalvageError::Open { cause, .. } | SalvageError::Read { cause, .. } => {
            ReplayError::Io { path: name, cause }
        }
        SalvageError::NotMcap { .. } => ReplayError::NotMcap {
            path: name,
            message: "it does not start with the MCAP magic".into(),
        },
        other => ReplayError::NotMcap {
            path: name,
            message: other.to_string(),
        },
    }
}

impl Stream {
    fn open(path: &Path) -> Result<Self, ReplayError> {
        let salvager = Salvager::open(path).map_err(|e| salvage_error(path, e))?;
        Ok(Self {
            salvager,
            topics: HashMap::new(),
        })
    }

    /// The next message on a channel `want` does not skip (the data kept only for
    /// [`Want::Data`]). `Err`: reading the file failed (damage in it is skipped, see
    /// [`Stream::damage`]).
    fn next(&mut self, want: &dyn Fn(&Topic) -> Want) -> Result<Option<Msg>, SalvageError> {
        for item in self.salvager.by_ref() {
            match item?.record {
                Salvaged::Channel(c) => {
                    self.topics.insert(c.id, topic_kind(&c.topic));
                }
                Salvaged::Message(m) => {
                    let id = m.channel.id;
                    let topic = self
                        .topics
                        .entry(id)
                        .or_insert_with(|| topic_kind(&m.channel.topic));
                    let w = want(topic);
                    if w != Want::Skip {
                        let full = w == Want::Data;
                        return Ok(Some(Msg {
                            channel: id,
                            header: MessageHeader {
                                channel_id: id,
                                sequence: m.sequence,
                                log_time: m.log_time,
                                publish_time: m.publish_time,
                            },
                            data: if full {
                                m.data.into_owned()
                            } else {
                                Vec::new()
                            },
                            full,
                        }));
                    }
                }
                _ => {}
            }
        }
        Ok(None)
    }

    /// What was skipped so far as unreadable, if anything: chunks, messages and bytes lost,
    /// and the first problems with their offsets.
    fn damage(&self) -> Option<String> {
        self.salvager.report().damage_summary()
    }
}

/// One depth frame of the index.
#[derive(Debug, Clone, Copy, PartialEq)]
struct FrameIndex {
    /// Index of the message among the camera's depth messages read from the file (0-based;
    /// playback matches frames by it, so frames dropped from the index are skipped there).
    ordinal: usize,
    /// Capture time (MCAP `publish_time`, Unix ns).
    capture_ns: u64,
    /// The frame set's capture time (`RawImage.timestamp`, Unix ns): key of slot and truth.
    set_ns: u64,
}

/// A camera's depth frames found by the scan.
#[derive(Debug, Default)]
struct Camera {
    frames: Vec<FrameIndex>,
    /// `(width, height)` of the calibration.
    calibration: Option<(u32, u32)>,
    /// The first depth frame's `(width, height)`.
    first_size: Option<(u32, u32)>,
    /// The first problem with a frame (checked against the calibration when the camera is
    /// chosen): (message index, what).
    problem: Option<(usize, String)>,
}

/// What the scan of a recording found.
#[derive(Debug, Default)]
struct Scan {
    cameras: BTreeMap<String, Camera>,
    /// Frame set capture time (Unix ns) → frame slot, from `/fit/poses`.
    slots: HashMap<u64, u64>,
    /// Frame set capture time (Unix ns) → truth, from `/truth/poses` (when asked for).
    truths: HashMap<u64, TruthMessage>,
    /// What the scan skipped as unreadable (damaged or cut off), if anything.
    truncated: Option<String>,
    /// Earliest depth capture time over every camera (Unix ns).
    first_capture_ns: Option<u64>,
    /// Latest depth capture time over every camera (Unix ns).
    last_capture_ns: u64,
}

#[derive(serde::Deserialize)]
struct FitJson {
    frame_slot: u64,
}

/// A `/truth/poses` JSON text as a [`TruthMessage`] ([`rec::parse_truth`]).
///
/// # Errors
/// Invalid JSON, a missing field, not 51 hand parameters, not 21 keypoints, or an object pose
/// that is not 7 numbers.
pub fn parse_truth(text: &[u8]) -> Result<TruthMessage, rec::TruthJsonError> {
    rec::parse_truth(text)
}

/// Checks a decoded depth image against the expected size; `Err` says what was found
/// ([`dexrig_recording::depth::check`]).
fn check_image(img: &RawImage, width: u32, height: u32) -> Result<(), String> {
    dexrig_recording::depth::check(img, Some((width, height))).map_err(|e| e.to_string())
}

/// Scans the recording; with `only`, the depth frames of other serials are indexed by their
/// headers only (not decoded or checked).
fn scan(path: &Path, truth: bool, only: Option<&str>) -> Result<Scan, ReplayError> {
    let name = path.display().to_string();
    let mut stream = Stream::open(path)?;
    let mut out = Scan::default();
    let mut counts: HashMap<u16, usize> = HashMap::new();
    let mut records = 0usize;
    let want = |t: &Topic| match t {
        Topic::Depth(s) if only.is_some_and(|o| o != s) => Want::Header,
        Topic::Depth(_) | Topic::Calibration(_) | Topic::FitPoses => Want::Data,
        Topic::TruthPoses if truth => Want::Data,
        _ => Want::Skip,
    };
    loop {
        let m = match stream.next(&want) {
            Ok(Some(m)) => m,
            Ok(None) => break,
            Err(e) => return Err(salvage_error(path, e)),
        };
        records += 1;
        let index = {
            let c = counts.entry(m.channel).or_insert(0);
            *c += 1;
            *c - 1
        };
        let Some(topic) = stream.topics.get(&m.channel).cloned() else {
            continue;
        };
        let bad = |topic: String, message: String| ReplayError::Message {
            path: name.clone(),
            topic,
            index,
            message,
        };
        match topic {
            Topic::Depth(serial) if !m.full => {
                let cam = out.cameras.entry(serial).or_default();
                cam.frames.push(FrameIndex {
                    ordinal: cam.frames.len(),
                    capture_ns: m.header.publish_time,
                    set_ns: m.header.publish_time,
                });
                out.last_capture_ns = out.last_capture_ns.max(m.header.publish_time);
                out.first_capture_ns = Some(
                    out.first_capture_ns
                        .map_or(m.header.publish_time, |f| f.min(m.header.publish_time)),
                );
            }
            Topic::Depth(serial) => {
                let t = rec::depth_topic(&serial);
                let img = dexrig_recording::depth::decode_header(&m.data[..])
                    .map_err(|e| bad(t.clone(), e.to_string()))?;
                let cam = out.cameras.entry(serial).or_default();
                let size = *cam.first_size.get_or_insert((img.width, img.height));
                if cam.problem.is_none() {
                    let (w, h) = cam.calibration.unwrap_or(size);
                    if let Err(e) = check_image(&img, w, h) {
                        cam.problem = Some((index, e));
                    }
                }
                let set_ns = img
                    .timestamp
                    .map_or(m.header.publish_time, |t| t.total_nanos());
                cam.frames.push(FrameIndex {
                    ordinal: cam.frames.len(),
                    capture_ns: m.header.publish_time,
                    set_ns,
                });
                out.last_capture_ns = out.last_capture_ns.max(m.header.publish_time);
                out.first_capture_ns = Some(
                    out.first_capture_ns
                        .map_or(m.header.publish_time, |f| f.min(m.header.publish_time)),
                );
            }
            Topic::Calibration(serial) => {
                let t = rec::calibration_topic(&serial);
                let c = <CameraCalibration as Decode>::decode(&m.data[..]).map_err(|e| {
                    bad(t.clone(), format!("not a foxglove.CameraCalibration: {e}"))
                })?;
                if c.width == 0 || c.height == 0 {
                    return Err(bad(t, format!("size {}x{}", c.width, c.height)));
                }
                let cam = out.cameras.entry(serial).or_default();
                if cam.calibration.is_none() {
                    cam.calibration = Some((c.width, c.height));
                }
            }
            Topic::FitPoses | Topic::RawSets => {
                // A fit (or raw set) message without a slot only costs the slot counter (see below).
                if let Ok(f) = serde_json::from_slice::<FitJson>(&m.data) {
                    out.slots.insert(m.header.publish_time, f.frame_slot);
                }
            }
            Topic::TruthPoses => {
                let t = parse_truth(&m.data)
                    .map_err(|e| bad(rec::TRUTH_POSES.into(), e.to_string()))?;
                out.truths.insert(m.header.publish_time, t);
            }
            Topic::DiagStats | Topic::FitState | Topic::Other => {}
        }
    }
    out.truncated = stream.damage();
    if records == 0 && stream.topics.is_empty() {
        // An empty file, one with nothing but the header, or nothing readable at all.
        let len = std::fs::metadata(path).map_or(0, |m| m.len());
        if len < 8 {
            return Err(ReplayError::NotMcap {
                path: name,
                message: format!("{len} bytes"),
            });
        }
        if let Some(why) = out.truncated.take() {
            return Err(ReplayError::NotMcap {
                path: name,
                message: format!("nothing in it could be read ({why})"),
            });
        }
    }
    Ok(out)
}

/// When (CLOCK_MONOTONIC ns) a frame is due: `start_ns` plus the frame's capture time
/// `capture_ns` after the recording's first capture `first_ns` (Unix ns), plus `pass` times the
/// recording's length `loop_ns` (ns, when looping), all divided by `speed`.
pub fn due_ns(
    start_ns: u64,
    first_ns: u64,
    capture_ns: u64,
    pass: u64,
    loop_ns: u64,
    speed: f64,
) -> u64 {
    let recorded = capture_ns.saturating_sub(first_ns) as f64 + pass as f64 * loop_ns as f64;
    start_ns.saturating_add((recorded / speed).round() as u64)
}

/// One camera of a dexrig MCAP recording.
pub struct ReplaySource {
    cfg: ReplayConfig,
    serial: String,
    camera_index: usize,
    width: u32,
    height: u32,
    fps: f64,
    frames: Vec<FrameIndex>,
    /// Per frame: the frame counter of the first pass.
    counters: Vec<u64>,
    /// Counter increase per pass.
    span: u64,
    truths: HashMap<u64, TruthMessage>,
    first_ns: u64,
    /// Recording length per pass (ns): last capture − first (of any camera, so cameras stay in
    /// step across passes) + one frame period.
    loop_ns: u64,
    epoch: Arc<AtomicU64>,
    start_ns: Option<u64>,
    stream: Option<Stream>,
    /// The camera's depth messages read from `stream` so far.
    read: usize,
    next: usize,
    pass: u64,
    /// (slot asked for, truth) of the last frame delivered.
    last_truth: Option<(u64, TruthMessage)>,
    warned_truncated: Option<String>,
    /// What the scan skipped as unreadable ([`ReplaySource::damage`]).
    damage: Option<String>,
    /// The end was reported (the linger is over).
    ended: bool,
    /// Set by the process's SIGINT/SIGTERM handler ([`ReplaySource::set_stop`]): every wait
    /// (a due time, the linger) ends early once it is set.
    stop: Arc<AtomicBool>,
}

/// The camera to replay, as `(serial, index)`: `cfg.serial`, or else the `cfg.camera`-th
/// (default 0) of the serials with depth frames in the scan `sc`, sorted; the index is the
/// serial's place among them. `name`: the recording, for the errors.
///
/// # Errors
/// [`ReplayError::NoDepth`] when no camera has depth frames, [`ReplayError::Serial`] for a
/// serial or camera index not in the recording (listing the serials found).
fn pick_camera(sc: &Scan, cfg: &ReplayConfig, name: &str) -> Result<(String, usize), ReplayError> {
    if sc.cameras.values().all(|c| c.frames.is_empty()) {
        return Err(ReplayError::NoDepth { path: name.into() });
    }
    let found = sc
        .cameras
        .iter()
        .filter(|(_, c)| !c.frames.is_empty())
        .map(|(s, _)| s.clone())
        .collect::<Vec<_>>();
    let serial = match &cfg.serial {
        Some(s) => s.clone(),
        None => {
            let n = cfg.camera.unwrap_or(0);
            found.get(n).cloned().ok_or_else(|| ReplayError::Serial {
                path: name.into(),
                what: format!("camera {n}"),
                found: found.join(", "),
            })?
        }
    };
    let Some(camera_index) = found.iter().position(|s| *s == serial) else {
        return Err(ReplayError::Serial {
            path: name.into(),
            what: format!("serial {serial}"),
            found: found.join(", "),
        });
    };
    Ok((serial, camera_index))
}

impl Camera {
    /// The frame size (`(width, height)`, px) of camera `serial` of recording `name`: its
    /// calibration's, else (with a warning) its first depth frame's. The first problem the
    /// scan found with a frame is taken out here and returned as the error.
    ///
    /// # Errors
    /// [`ReplayError::Message`] on the depth topic: a frame that did not check out, a first
    /// frame whose size is not the calibration's, a zero size, or more than `MAX_PIXELS`.
    fn frame_size(&mut self, name: &str, serial: &str) -> Result<(u32, u32), ReplayError> {
        let topic = rec::depth_topic(serial);
        let bad = |index: usize, message: String| ReplayError::Message {
            path: name.into(),
            topic: topic.clone(),
            index,
            message,
        };
        if let Some((index, message)) = self.problem.take() {
            return Err(bad(index, message));
        }
        if let (Some(c), Some(f)) = (self.calibration, self.first_size) {
            if c != f {
                return Err(bad(
                    0,
                    format!("{}x{}; the calibration is {}x{}", f.0, f.1, c.0, c.1),
                ));
            }
        }
        let (width, height) = match (self.calibration, self.first_size) {
            (Some(c), _) => c,
            (None, Some(f)) => {
                tracing::warn!(file = %name, camera = %serial, "no /cam/{serial}/calibration; using the depth frames' size {}x{}", f.0, f.1);
                f
            }
            (None, None) => (0, 0),
        };
        if width == 0 || height == 0 {
            return Err(bad(0, format!("size {width}x{height}")));
        }
        if u64::from(width) * u64::from(height) > dexrig_ipc_schema::MAX_PIXELS as u64 {
            return Err(bad(
                0,
                format!(
                    "size {width}x{height}: more than the {} pixels a frame may have",
                    dexrig_ipc_schema::MAX_PIXELS
                ),
            ));
        }
        Ok((width, height))
    }
}

/// The frames of camera `serial` (of recording `name`) that can be replayed: in a damaged or
/// cut recording with frame slots, those whose frame set still has its slot in the scan
/// `sc`; warns when the recording is damaged.
fn readable_frames(
    mut frames: Vec<FrameIndex>,
    sc: &Scan,
    name: &str,
    serial: &str,
) -> Vec<FrameIndex> {
    if sc.truncated.is_some() && frames.iter().any(|f| sc.slots.contains_key(&f.set_ns)) {
        // Frame sets whose /fit/poses (the slot) was lost with a damaged chunk or cut off
        // with the file (not written yet): drop them rather than give them made-up
        // counters.
        frames.retain(|f| sc.slots.contains_key(&f.set_ns));
    }
    if let Some(why) = &sc.truncated {
        tracing::warn!(file = %name, camera = %serial, frames = frames.len(), "the recording is damaged or cut short ({why}); replaying the {} readable frames", frames.len());
    }
    frames
}

/// The frame counters of one pass (see the module docs): the recorded frame slots of
/// `frames` (frame set capture time, Unix ns → slot) when every frame has one and they
/// rise, else the frames' indices.
fn frame_counters(frames: &[FrameIndex], slots: &HashMap<u64, u64>) -> Vec<u64> {
    let slots: Option<Vec<u64>> = frames
        .iter()
        .map(|f| slots.get(&f.set_ns).copied())
        .collect();
    match slots {
        Some(s) if s.windows(2).all(|w| w[1] > w[0]) => s,
        _ => (0..frames.len() as u64).collect(),
    }
}

/// The pace of a replayed camera, from its frames and their counters.
struct Timing {
    /// Counter increase per pass.
    span: u64,
    /// Frame rate (Hz, 0.1–1000): counters per second of capture time, else 30.
    fps: f64,
    /// The recording's first depth capture time, of any camera (Unix ns).
    first_ns: u64,
    /// Recording length per pass (ns): last capture − first (of any camera) + one frame
    /// period.
    loop_ns: u64,
}

impl Timing {
    /// The timing of `frames` (with their `counters`) in the recording scanned as `sc`.
    fn of(frames: &[FrameIndex], counters: &[u64], sc: &Scan) -> Self {
        let (c0, c1) = (
            counters.first().copied().unwrap_or(0),
            counters.last().copied().unwrap_or(0),
        );
        let span = c1.saturating_sub(c0).saturating_add(1);
        let (t0, t1) = (
            frames.first().map_or(0, |f| f.capture_ns),
            frames.last().map_or(0, |f| f.capture_ns),
        );
        let fps = if c1 > c0 && t1 > t0 {
            ((c1 - c0) as f64 / ((t1 - t0) as f64 * 1e-9)).clamp(0.1, 1000.0)
        } else {
            30.0
        };
        let first_ns = sc.first_capture_ns.unwrap_or(t0);
        let loop_ns = sc
            .last_capture_ns
            .max(t1)
            .saturating_sub(first_ns)
            .saturating_add((1e9 / fps).round() as u64);
        Self {
            span,
            fps,
            first_ns,
            loop_ns,
        }
    }
}

/// The truth messages of the scan `sc` (frame set capture time, Unix ns → truth) when
/// `truth` is asked for, with a warning naming recording `name` when it has none; else none.
fn take_truths(truth: bool, sc: &mut Scan, name: &str) -> HashMap<u64, TruthMessage> {
    if truth {
        let t = std::mem::take(&mut sc.truths);
        if t.is_empty() {
            tracing::warn!(file = %name, "no /truth/poses in the recording: no truth to publish");
        }
        t
    } else {
        HashMap::new()
    }
}

impl ReplaySource {
    /// Opens the recording and scans it (see the module docs): picks the camera, checks its
    /// calibration and every depth frame's encoding and size.
    ///
    /// # Errors
    /// Every [`ReplayError`]: a missing or unreadable file, not an MCAP, no depth topics, an
    /// unknown serial or camera index (listing the serials found), a frame that is not 16UC1
    /// or not width×height×2 bytes, undecodable messages, a bad speed.
    pub fn open(cfg: ReplayConfig) -> Result<Self, ReplayError> {
        if let Pacing::Speed(s) = cfg.pacing {
            if !(MIN_SPEED..=MAX_SPEED).contains(&s) {
                return Err(ReplayError::Speed(s));
            }
        }
        let name = cfg.recording.display().to_string();
        let mut sc = scan(&cfg.recording, cfg.truth, cfg.serial.as_deref())?;
        let (serial, camera_index) = pick_camera(&sc, &cfg, &name)?;
        let mut cam = sc.cameras.remove(&serial).unwrap_or_default();
        let (width, height) = cam.frame_size(&name, &serial)?;
        let frames = readable_frames(cam.frames, &sc, &name, &serial);
        let counters = frame_counters(&frames, &sc.slots);
        let Timing {
            span,
            fps,
            first_ns,
            loop_ns,
        } = Timing::of(&frames, &counters, &sc);
        let truths = take_truths(cfg.truth, &mut sc, &name);
        tracing::info!(file = %name, camera = %serial, frames = frames.len(), width, height, fps, "replaying");
        Ok(Self {
            serial,
            camera_index,
            width,
            height,
            fps,
            frames,
            counters,
            span,
            truths,
            first_ns,
            loop_ns,
            epoch: Arc::new(AtomicU64::new(0)),
            start_ns: None,
            stream: None,
            read: 0,
            next: 0,
            pass: 0,
            last_truth: None,
            damage: sc.truncated.clone(),
            warned_truncated: sc.truncated,
            ended: false,
            stop: Arc::new(AtomicBool::new(false)),
            cfg,
        })
    }

    /// The stop flag the waits look at (every [`crate::clock::STOP_POLL`]): once it is set, a
    /// frame waiting for its due time goes out at once and the linger at the end is cut
    /// short, so the capture loop sees the flag and the process exits.
    pub fn set_stop(&mut self, stop: Arc<AtomicBool>) {
        self.stop = stop;
    }

    /// What the scan skipped as unreadable, if anything (damaged or cut-off chunks and
    /// records: counts of chunks, messages and bytes, and the first problems with their
    /// file offsets). The replay warns with it when it opens and again at the end.
    pub fn damage(&self) -> Option<&str> {
        self.damage.as_deref()
    }

    /// The camera's index in the recording's sorted serials.
    pub fn camera_index(&self) -> usize {
        self.camera_index
    }

    /// Frames of the camera in the recording (one pass).
    pub fn frame_count(&self) -> usize {
        self.frames.len()
    }

    /// The frame counters of one pass (see the module docs).
    pub fn counters(&self) -> &[u64] {
        &self.counters
    }

    /// A cell for the shared slot clock epoch (CLOCK_MONOTONIC ns; 0 = none): set before the
    /// first frame, replay starts at the epoch instead of at the first `next_frame`, so
    /// cameras replayed by separate processes given one epoch stay in step.
    pub fn epoch_cell(&self) -> Arc<AtomicU64> {
        Arc::clone(&self.epoch)
    }

    /// When frame `index` of pass `pass` is due (CLOCK_MONOTONIC ns) for a start at
    /// `start_ns`; `None` for [`Pacing::Fast`] or an index out of range.
    pub fn due(&self, start_ns: u64, index: usize, pass: u64) -> Option<u64> {
        let Pacing::Speed(speed) = self.cfg.pacing else {
            return None;
        };
        let f = self.frames.get(index)?;
        Some(due_ns(
            start_ns,
            self.first_ns,
            f.capture_ns,
            pass,
            self.loop_ns,
            speed,
        ))
    }

    fn name(&self) -> String {
        self.cfg.recording.display().to_string()
    }

    /// Reads the next message of the camera's depth topic.
    fn read_next(&mut self) -> Result<Msg, ReplayError> {
        if self.stream.is_none() {
            self.stream = Some(Stream::open(&self.cfg.recording)?);
        }
        let serial = self.serial.clone();
        let want = move |t: &Topic| match t {
            Topic::Depth(s) if *s == serial => Want::Data,
            _ => Want::Skip,
        };
        let name = self.name();
        let index = self.next;
        let topic = rec::depth_topic(&self.serial);
        let ordinal = self.frames.get(index).map_or(usize::MAX, |f| f.ordinal);
        let stream = self.stream.as_mut().ok_or_else(|| ReplayError::NotMcap {
            path: name.clone(),
            message: "no stream".into(),
        })?;
        let missing = |message: &str| ReplayError::Message {
            path: name.clone(),
            topic: topic.clone(),
            index,
            message: message.into(),
        };
        loop {
            match stream.next(&want) {
                Ok(Some(m)) => {
                    // The camera's depth messages in file order; those the scan dropped from
                    // the index (their frame set's slot was lost) are skipped.
                    let k = self.read;
                    self.read += 1;
                    match k.cmp(&ordinal) {
                        std::cmp::Ordering::Less => continue,
                        std::cmp::Ordering::Equal => return Ok(m),
                        std::cmp::Ordering::Greater => {
                            return Err(missing("missing on the second read (the file changed?)"))
                        }
                    }
                }
                Ok(None) => return Err(missing("missing on the second read (the file changed?)")),
                Err(e) => return Err(salvage_error(&self.cfg.recording, e)),
            }
        }
    }
}

impl Source for ReplaySource {
    fn info(&self) -> SourceInfo {
        SourceInfo {
            serial: self.serial.clone(),
            width: self.width,
            height: self.height,
            depth_unit_m: 0.001,
            fps: self.fps,
            simulated: false,
            replayed: true,
        }
    }

    /// Always: the source paces itself (sleeping to the recorded times, or not at all).
    fn device_paced(&self) -> bool {
        true
    }

    fn next_frame(&mut self, slot: u64, out: &mut [u16]) -> Result<FrameMeta, SourceError> {
        let n = self.width as usize * self.height as usize;
        if out.len() != n {
            return Err(SourceError::Buffer {
                serial: self.serial.clone(),
                got: out.len(),
                want: n,
            });
        }
        if self.next >= self.frames.len() {
            if let Some(why) = self.warned_truncated.take() {
                tracing::warn!(file = %self.name(), camera = %self.serial, frames = self.frames.len(), "{}: the recording is damaged or cut short ({why}): replayed the {} readable frames", self.name(), self.frames.len());
            }
            if !self.cfg.looping || self.frames.is_empty() {
                if !self.ended {
                    self.ended = true;
                    sleep_unless_stopped(self.cfg.linger, &self.stop);
                }
                return Err(SourceError::End {
                    serial: self.serial.clone(),
                });
            }
            self.next = 0;
            self.pass += 1;
            self.stream = None;
            self.read = 0;
        }
        let k = self.next;
        let m = self.read_next()?;
        let name = self.name();
        let topic = rec::depth_topic(&self.serial);
        let bad = |message: String| ReplayError::Message {
            path: name.clone(),
            topic: topic.clone(),
            index: k,
            message,
        };
        let img =
            dexrig_recording::depth::decode_image(&m.data[..], Some((self.width, self.height)))
                .map_err(|e| bad(e.to_string()))?;
        dexrig_recording::depth::pixels_into(&img, out);
        // Read and decoded first, so the frame goes out on time.
        let mut host_capture_ns = None;
        if let Pacing::Speed(_) = self.cfg.pacing {
            let start =
                *self
                    .start_ns
                    .get_or_insert_with(|| match self.epoch.load(Ordering::Relaxed) {
                        0 => monotonic_ns(),
                        e => e,
                    });
            if let Some(due) = self.due(start, k, self.pass) {
                let now = monotonic_ns();
                if due > now {
                    sleep_unless_stopped(std::time::Duration::from_nanos(due - now), &self.stop);
                }
                host_capture_ns = Some(due);
            }
        }
        self.next += 1;
        let f = self.frames[k];
        let counter = self.counters[k] + self.pass * self.span;
        self.last_truth = self.truths.get(&f.set_ns).map(|t| {
            let mut t = *t;
            t.frame_slot = counter;
            (slot, t)
        });
        Ok(FrameMeta {
            device_frame_counter: counter,
            device_timestamp_ns: m.header.publish_time,
            host_capture_ns,
        })
    }

    fn stop(&mut self) {
        self.stream = None;
        self.read = 0;
    }

    /// The recorded `/truth/poses` of the frame set of the frame last delivered for `slot`,
    /// with `frame_slot` = that frame's counter.
    fn truth(&self, slot: u64) -> Option<TruthMessage> {
        self.last_truth
            .as_ref()
            .filter(|(s, _)| *s == slot)
            .map(|(_, t)| *t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn due_times_scale_with_the_speed() {
        let first = 1_000_000_000_000;
        assert_eq!(due_ns(5, first, first, 0, 0, 1.0), 5);
        assert_eq!(due_ns(5, first, first + 33_000_000, 0, 0, 1.0), 33_000_005);
        assert_eq!(due_ns(0, first, first + 33_000_000, 0, 0, 2.0), 16_500_000);
        assert_eq!(due_ns(0, first, first + 33_000_000, 0, 0, 0.5), 66_000_000);
        // Second pass of a 165 ms recording.
        assert_eq!(due_ns(0, first, first, 1, 165_000_000, 1.0), 165_000_000);
        // A frame before the first (another camera's earlier frame is the origin): no wrap.
        assert_eq!(due_ns(7, first, first - 1, 0, 0, 1.0), 7);
    }

    #[test]
    fn topics_by_name() {
        assert_eq!(topic_kind("/cam/A1/depth"), Topic::Depth("A1".into()));
        assert_eq!(
            topic_kind("/cam/A1/calibration"),
            Topic::Calibration("A1".into())
        );
        assert_eq!(topic_kind("/fit/poses"), Topic::FitPoses);
        assert_eq!(topic_kind("/truth/poses"), Topic::TruthPoses);
        assert_eq!(topic_kind("/cam/A1/color"), Topic::Other);
        assert_eq!(topic_kind("/tf"), Topic::Other);
    }

    #[test]
    fn truth_json_checked() {
        let kp: Vec<[f64; 3]> = (0..21).map(|k| [k as f64, 0.0, 0.0]).collect();
        let ok = serde_json::json!({"frame_slot": 9, "hand_params": vec![0.5; 51], "keypoints": kp, "objects": [[0.0, 0.0, 0.0, 1.0, 0.1, 0.2, 0.3]]});
        let t = parse_truth(ok.to_string().as_bytes()).unwrap();
        assert_eq!(t.frame_slot, 9);
        assert_eq!(t.object_count, 1);
        assert_eq!(t.object_poses[0][6], 0.3);
        assert_eq!(t.keypoints[20][0], 20.0);
        let short = serde_json::json!({"frame_slot": 9, "hand_params": vec![0.5; 50], "keypoints": kp, "objects": []});
        assert!(parse_truth(short.to_string().as_bytes())
            .unwrap_err()
            .to_string()
            .contains("hand_params: 50 values"));
        let obj = serde_json::json!({"frame_slot": 9, "hand_params": vec![0.5; 51], "keypoints": kp, "objects": [[1.0]]});
        assert!(parse_truth(obj.to_string().as_bytes())
            .unwrap_err()
            .to_string()
            .contains("objects[0]"));
        assert!(parse_truth(b"{").is_err());
    }
}
