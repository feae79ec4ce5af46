//! The MCAP logger: its own thread behind a bounded queue. Producers never block: a full queue
//! drops the message and counts it. Messages use Foxglove's protobuf schemas (RawImage,
//! CameraCalibration, PointCloud, FrameTransforms, SceneUpdate) or JSON with a JSON schema
//! (`/fit/poses`, `/truth/poses`, `/diag/stats`), so a file opens in Foxglove as it is.
//!
//! The file is flushed (chunk closed, bytes on disk) at least once a second, so a crash loses
//! at most about a second. A write error (disk full, a file-size limit) is logged with the
//! file and the OS error (ENOSPC, EFBIG) and counted; the file is abandoned, later messages
//! are counted as dropped, and a new file is tried every 10 s ([`RETRY_AFTER`]) — tracking and
//! publishing never stop for it. A retry that fails before anything reached the disk removes
//! its empty file and tries the same name again, so a full disk leaves no litter of 0-byte
//! files; a file that failed after data was flushed is kept (it is readable up to its last
//! flush) and the next file takes the next name. Files rotate by size and age.
//!
//! Files are created with mode 0640 (owner read-write, group read; the process umask can only
//! narrow it): recordings are not world-readable. [`Logger::start_with`] with
//! [`StartOptions::keep_existing`] (the daemon) never truncates an existing file: a daemon
//! restarted after a crash writes its recording beside the crashed one, under the next free
//! name, instead of over it.
//!
//! The first logger installs a no-op SIGXFSZ handler, so a write past `RLIMIT_FSIZE` fails
//! with EFBIG (handled as above) instead of killing the process.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::os::unix::fs::OpenOptionsExt;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use foxglove::schemas::{CameraCalibration, FrameTransforms, PointCloud, RawImage, SceneUpdate};
use foxglove::Encode;

/// A message for the log.
#[derive(Debug, Clone)]
pub struct LogItem {
    /// Topic, e.g. `/cam/sim00/depth`.
    pub topic: String,
    /// MCAP log time: when the daemon received the frame (ns since the Unix epoch).
    pub log_ns: u64,
    /// MCAP publish time: the capture time (ns since the Unix epoch).
    pub publish_ns: u64,
    /// Capture time (CLOCK_MONOTONIC ns): when given, the logger records capture → written
    /// latency for it (the "logged" stage).
    pub capture_mono_ns: Option<u64>,
    /// The message.
    pub payload: Payload,
}

/// Message payloads.
#[derive(Debug, Clone)]
pub enum Payload {
    /// `foxglove.RawImage`.
    RawImage(RawImage),
    /// `foxglove.CameraCalibration`.
    Calibration(CameraCalibration),
    /// `foxglove.PointCloud`.
    PointCloud(PointCloud),
    /// `foxglove.FrameTransforms`.
    Transforms(FrameTransforms),
    /// `foxglove.SceneUpdate`.
    Scene(SceneUpdate),
    /// JSON text with the JSON schema `schema` named `schema_name`.
    Json {
        /// Schema name, e.g. `dexrig.FitPoses`.
        schema_name: &'static str,
        /// The JSON schema text.
        schema: &'static str,
        /// The message.
        text: String,
    },
    /// An MCAP metadata record (no channel; `topic` is ignored): written at the head of
    /// every file, like the calibration.
    Metadata(mcap::records::Metadata),
}

/// How long the logger waits after a failed file before it tries a new one.
pub const RETRY_AFTER: Duration = Duration::from_secs(10);

/// The mode recordings are created with (before the umask): owner rw, group r, others none.
pub const FILE_MODE: u32 = 0o640;

/// Logger behaviour beyond [`LoggerOptions`] ([`Logger::start_with`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StartOptions {
    /// Wait after a failed file before trying a new one.
    pub retry_after: Duration,
    /// Never truncate an existing file: take the next free name instead (the daemon). Off:
    /// an existing file of the configured name is replaced (an offline output, say).
    pub keep_existing: bool,
    /// A one-shot command's output (`dexrig fit`, `dexrig import-dexycb`): the file must
    /// exist already (the command's temporary output file, `dexrig_files::OutputFile`) and is
    /// never created, so a file removed by a signal handler is not made again; the first
    /// write error ends the recording for good (no retry, no other file: the error is
    /// reported once, without "retrying", and later messages are counted as dropped), and
    /// nothing is removed (the command discards its temporary file itself).
    pub one_shot: bool,
}

impl Default for StartOptions {
    fn default() -> Self {
        Self {
            retry_after: RETRY_AFTER,
            keep_existing: false,
            one_shot: false,
        }
    }
}

impl StartOptions {
    /// The options of a one-shot command's output ([`StartOptions::one_shot`]).
    pub fn one_shot() -> Self {
        Self {
            one_shot: true,
            ..Self::default()
        }
    }
}

/// Logger settings.
#[derive(Debug, Clone)]
pub struct LoggerOptions {
    /// Folder.
    pub dir: PathBuf,
    /// First file name (`None`: `dexrig-<unix s>.mcap`).
    pub file: Option<String>,
    /// Queue capacity (messages).
    pub queue: usize,
    /// Rotate after this many bytes.
    pub rotate_bytes: u64,
    /// Rotate after this long.
    pub rotate_after: Duration,
    /// Compression.
    pub compression: Option<mcap::Compression>,
    /// A full queue makes producers wait instead of dropping (offline fitting: nothing is
    /// lost, and nothing is live to keep up with).
    pub lossless: bool,
}

/// Counters, shared with the producers.
#[derive(Debug, Default)]
pub struct LoggerStats {
    /// Messages written.
    pub written: AtomicU64,
    /// Messages dropped because the queue was full.
    pub dropped_queue: AtomicU64,
    /// Messages lost to write errors (or while no file could be opened).
    pub dropped_error: AtomicU64,
    /// Write/open errors.
    pub errors: AtomicU64,
    /// Bytes of messages written.
    pub bytes: AtomicU64,
    /// Files finished.
    pub files_finished: AtomicU64,
    /// Per topic: messages dropped (queue full). Topic order is the BTreeMap's.
    pub dropped_by_topic: Mutex<BTreeMap<String, u64>>,
    /// Per topic: messages written (as `written`; calibration re-written at the head of a
    /// rotated file is not counted).
    pub written_by_topic: Mutex<BTreeMap<String, u64>>,
    /// Files this logger opened, in order.
    pub files: Mutex<Vec<PathBuf>>,
    /// The last error, for the status line.
    pub last_error: Mutex<Option<String>>,
    /// Capture → written (ms) of the items that carried a capture time.
    pub logged_ms: Mutex<Vec<f64>>,
}

impl LoggerStats {
    /// The last write error when there was one, without the `temp: ` prefix naming the file
    /// it was written to (a command writing to a temporary file names its real output).
    #[must_use]
    pub fn error_text(&self, temp: &std::path::Path) -> Option<String> {
        if self.errors.load(Ordering::Relaxed) == 0 {
            return None;
        }
        let message = self
            .last_error
            .lock()
            .ok()
            .and_then(|e| e.clone())
            .unwrap_or_default();
        let prefix = format!("{}: ", temp.display());
        Some(message.strip_prefix(&prefix).unwrap_or(&message).to_owned())
    }
}

/// The producer side.
#[derive(Clone)]
pub struct LogSender {
    tx: crossbeam_channel::Sender<LogItem>,
    stats: Arc<LoggerStats>,
    lossless: bool,
}

impl LogSender {
    /// Queues a message; a full queue drops it (counted) and never blocks, unless the logger
    /// is [`LoggerOptions::lossless`].
    pub fn send(&self, item: LogItem) {
        if self.lossless {
            if self.tx.send(item).is_err() {
                self.stats.dropped_error.fetch_add(1, Ordering::Relaxed);
            }
            return;
        }
        if let Err(e) = self.tx.try_send(item) {
            let item = e.into_inner();
            self.stats.dropped_queue.fetch_add(1, Ordering::Relaxed);
            if let Ok(mut m) = self.stats.dropped_by_topic.lock() {
                *m.entry(item.topic).or_insert(0) += 1;
            }
        }
    }

    /// The shared counters.
    pub fn stats(&self) -> &Arc<LoggerStats> {
        &self.stats
    }
}

/// The logger thread's handle: drop the senders, then [`Logger::finish`].
pub struct Logger {
    thread: Option<std::thread::JoinHandle<()>>,
    stats: Arc<LoggerStats>,
}

impl Logger {
    /// Starts the thread with the default [`StartOptions`]; returns it and the producer side.
    ///
    /// # Errors
    /// The folder cannot be created, or the thread cannot start.
    pub fn start(opts: LoggerOptions) -> std::io::Result<(Self, LogSender)> {
        Self::start_with(opts, StartOptions::default())
    }

    /// Starts the thread; returns it and the producer side.
    ///
    /// # Errors
    /// The folder cannot be created, or the thread cannot start.
    pub fn start_with(
        opts: LoggerOptions,
        start: StartOptions,
    ) -> std::io::Result<(Self, LogSender)> {
        ignore_sigxfsz();
        std::fs::create_dir_all(&opts.dir)
            .map_err(|e| std::io::Error::new(e.kind(), format!("{}: {e}", opts.dir.display())))?;
        let (tx, rx) = crossbeam_channel::bounded(opts.queue.max(1));
        let stats = Arc::new(LoggerStats::default());
        let s2 = Arc::clone(&stats);
        let lossless = opts.lossless;
        let thread = std::thread::Builder::new()
            .name("dexrig-mcap".into())
            .spawn(move || run(&opts, start, &rx, &s2))?;
        Ok((
            Self {
                thread: Some(thread),
                stats: Arc::clone(&stats),
            },
            LogSender {
                tx,
                stats,
                lossless,
            },
        ))
    }

    /// Waits for the thread to drain the queue and finalise the file (every [`LogSender`] must
    /// be dropped first).
    pub fn finish(mut self) -> Arc<LoggerStats> {
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        Arc::clone(&self.stats)
    }
}

/// A recording failure: the file is named.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// Creating the file.
    #[error("{path}: {source}")]
    Create {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// Writing an MCAP record (a full disk, say): the OS error's text is in the message.
    #[error("{path}: {}", mcap_text(source))]
    Mcap {
        /// The file.
        path: String,
        /// Why.
        source: mcap::McapError,
    },
    /// Writing a metadata record.
    #[error("{path}: metadata {name}: {}", mcap_text(source))]
    Metadata {
        /// The file.
        path: String,
        /// The record's name.
        name: String,
        /// Why.
        source: mcap::McapError,
    },
    /// Encoding a message.
    #[error("encoding {what}: {message}")]
    Encode {
        /// What was being encoded.
        what: &'static str,
        /// The encoder's message.
        message: String,
    },
}

struct Open {
    writer: mcap::Writer<BufWriter<File>>,
    path: PathBuf,
    schemas: BTreeMap<&'static str, u16>,
    channels: BTreeMap<String, u16>,
    sequence: u32,
    bytes: u64,
    opened: Instant,
    /// Its index in the file names ([`file_name`]).
    index: u32,
    /// Messages have reached the disk (a flush succeeded after one was written): a file that
    /// fails before is empty of data and is removed.
    flushed: bool,
}

/// Installs a no-op SIGXFSZ handler once per process: a write past `RLIMIT_FSIZE` then fails
/// with EFBIG (reported, the file abandoned) instead of killing the process.
fn ignore_sigxfsz() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let flag = Arc::new(std::sync::atomic::AtomicBool::new(false));
        if let Err(e) = signal_hook::flag::register(signal_hook::consts::SIGXFSZ, flag) {
            tracing::warn!("cannot handle SIGXFSZ (a file-size limit would kill the process): {e}");
        }
    });
}

/// An MCAP error's text with the OS error in it (mcap's own text for I/O errors hides it).
fn mcap_text(e: &mcap::McapError) -> String {
    match e {
        mcap::McapError::Io(io) => io.to_string(),
        e => e.to_string(),
    }
}

fn file_name(opts: &LoggerOptions, index: u32) -> PathBuf {
    let base = opts.file.clone().unwrap_or_else(|| {
        let secs = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        format!("dexrig-{secs}.mcap")
    });
    if index == 0 {
        return opts.dir.join(base);
    }
    let stem = base.strip_suffix(".mcap").unwrap_or(&base);
    opts.dir.join(format!("{stem}-{index:03}.mcap"))
}

/// Opens file `*index` (with `keep_existing`, the first free name from it on, `*index`
/// advanced to it).
fn open(
    opts: &LoggerOptions,
    index: &mut u32,
    start: StartOptions,
    stats: &LoggerStats,
) -> Result<Open, LogError> {
    let keep_existing = start.keep_existing;
    let (path, file) = loop {
        let path = file_name(opts, *index);
        let mut oo = std::fs::OpenOptions::new();
        oo.write(true).mode(FILE_MODE);
        if start.one_shot {
            // The command's own temporary file: opened, never created.
            oo.truncate(true);
        } else if keep_existing {
            oo.create_new(true);
        } else {
            oo.create(true).truncate(true);
        }
        match oo.open(&path) {
            Ok(f) => break (path, f),
            Err(e) if keep_existing && e.kind() == std::io::ErrorKind::AlreadyExists => {
                *index = index.saturating_add(1);
                if *index == u32::MAX {
                    return Err(LogError::Create {
                        path: path.display().to_string(),
                        source: e,
                    });
                }
            }
            Err(source) => {
                return Err(LogError::Create {
                    path: path.display().to_string(),
                    source,
                })
            }
        }
    };
    let writer = mcap::WriteOptions::new()
        .compression(opts.compression)
        .compression_level(1)
        .compression_threads(0)
        .chunk_size(Some(4 << 20))
        .profile("")
        .library("dexrig-fitd")
        .create(BufWriter::with_capacity(1 << 20, file))
        .map_err(|source| LogError::Mcap {
            path: path.display().to_string(),
            source,
        });
    let writer = match writer {
        Ok(w) => w,
        Err(e) => {
            // Nothing of it reached the disk: leave no empty file behind (a one-shot
            // command's temporary file is its own to remove).
            if !start.one_shot {
                let _ = std::fs::remove_file(&path);
            }
            return Err(e);
        }
    };
    if let Ok(mut f) = stats.files.lock() {
        f.push(path.clone());
    }
    tracing::info!("recording to {}", path.display());
    Ok(Open {
        writer,
        path,
        schemas: BTreeMap::new(),
        channels: BTreeMap::new(),
        sequence: 0,
        bytes: 0,
        opened: Instant::now(),
        index: *index,
        flushed: false,
    })
}

fn schema_of<T: Encode>() -> (String, String, Vec<u8>, String) {
    match T::get_schema() {
        Some(s) => (
            s.name,
            s.encoding,
            s.data.into_owned(),
            T::get_message_encoding(),
        ),
        None => (
            String::new(),
            String::new(),
            Vec::new(),
            T::get_message_encoding(),
        ),
    }
}

fn encode<T: Encode>(m: &T) -> Result<Vec<u8>, LogError> {
    let mut buf = Vec::with_capacity(m.encoded_len().unwrap_or(1024));
    m.encode(&mut buf).map_err(|e| LogError::Encode {
        what: std::any::type_name::<T>(),
        message: e.to_string(),
    })?;
    Ok(buf)
}

/// (schema key, name, encoding, data, message encoding, bytes)
type Encoded = (&'static str, String, String, Vec<u8>, String, Vec<u8>);

fn encode_payload(p: &Payload) -> Result<Encoded, LogError> {
    macro_rules! fg {
        ($t:ty, $key:literal, $m:expr) => {{
            let (n, e, d, me) = schema_of::<$t>();
            Ok(($key, n, e, d, me, encode($m)?))
        }};
    }
    match p {
        Payload::RawImage(m) => fg!(RawImage, "foxglove.RawImage", m),
        Payload::Calibration(m) => fg!(CameraCalibration, "foxglove.CameraCalibration", m),
        Payload::PointCloud(m) => fg!(PointCloud, "foxglove.PointCloud", m),
        Payload::Transforms(m) => fg!(FrameTransforms, "foxglove.FrameTransforms", m),
        Payload::Scene(m) => fg!(SceneUpdate, "foxglove.SceneUpdate", m),
        Payload::Metadata(_) => Err(LogError::Encode {
            what: "metadata",
            message: "a metadata record has no channel".into(),
        }),
        Payload::Json {
            schema_name,
            schema,
            text,
        } => Ok((
            schema_name,
            (*schema_name).to_owned(),
            "jsonschema".to_owned(),
            schema.as_bytes().to_vec(),
            "json".to_owned(),
            text.as_bytes().to_vec(),
        )),
    }
}

fn write(o: &mut Open, item: &LogItem) -> Result<u64, LogError> {
    if let Payload::Metadata(m) = &item.payload {
        o.writer
            .write_metadata(m)
            .map_err(|source| LogError::Metadata {
                path: o.path.display().to_string(),
                name: m.name.clone(),
                source,
            })?;
        return Ok(0);
    }
    let (key, name, enc, data, menc, bytes) = encode_payload(&item.payload)?;
    let ctx = |source: mcap::McapError| LogError::Mcap {
        path: o.path.display().to_string(),
        source,
    };
    let schema = match o.schemas.get(key) {
        Some(id) => *id,
        None => {
            let id = o.writer.add_schema(&name, &enc, &data).map_err(ctx)?;
            o.schemas.insert(key, id);
            id
        }
    };
    let ctx = |source: mcap::McapError| LogError::Mcap {
        path: o.path.display().to_string(),
        source,
    };
    let channel = match o.channels.get(&item.topic) {
        Some(id) => *id,
        None => {
            let id = o
                .writer
                .add_channel(schema, &item.topic, &menc, &BTreeMap::new())
                .map_err(ctx)?;
            o.channels.insert(item.topic.clone(), id);
            id
        }
    };
    let ctx = |source: mcap::McapError| LogError::Mcap {
        path: o.path.display().to_string(),
        source,
    };
    o.sequence = o.sequence.wrapping_add(1);
    o.writer
        .write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: channel,
                sequence: o.sequence,
                log_time: item.log_ns,
                publish_time: item.publish_ns,
            },
            &bytes,
        )
        .map_err(ctx)?;
    Ok(bytes.len() as u64)
}

fn fail(stats: &LoggerStats, msg: &str) {
    stats.errors.fetch_add(1, Ordering::Relaxed);
    tracing::error!("recording: {msg}");
    if let Ok(mut e) = stats.last_error.lock() {
        *e = Some(msg.to_owned());
    }
}

fn finish(o: Open, stats: &LoggerStats) {
    let path = o.path.clone();
    let mut w = o.writer;
    match w.finish() {
        Ok(_) => {
            stats.files_finished.fetch_add(1, Ordering::Relaxed);
            tracing::info!("recording finished: {}", path.display());
        }
        Err(e) => fail(
            stats,
            &format!("{}: finishing: {}", path.display(), mcap_text(&e)),
        ),
    }
}

/// Gives up on a failed file. One with data on disk is kept (readable to its last flush) and
/// the next file takes the next name; one without is removed, taken off the list of files, and
/// its name is tried again, so a full disk leaves no empty files behind.
fn abandon(o: Open, index: &mut u32, start: StartOptions, stats: &LoggerStats) {
    let (path, flushed, own) = (o.path.clone(), o.flushed, o.index);
    // Not finished: that would write again. Dropping the buffer may try once more; its error
    // is the one already reported.
    drop(o.writer.into_inner());
    if !flushed && !start.one_shot {
        match std::fs::remove_file(&path) {
            Ok(()) => {
                if let Ok(mut f) = stats.files.lock() {
                    f.retain(|p| p != &path);
                }
                *index = own;
            }
            Err(e) => tracing::warn!(
                "recording: {}: cannot remove the empty file: {e}",
                path.display()
            ),
        }
    }
}

fn run(
    opts: &LoggerOptions,
    start: StartOptions,
    rx: &crossbeam_channel::Receiver<LogItem>,
    stats: &LoggerStats,
) {
    let mut index = 0u32;
    let mut current: Option<Open> = None;
    let mut retry_at = Instant::now();
    let mut last_flush = Instant::now();
    let retry_s = start.retry_after.as_secs_f64();
    // How a failure message ends: what happens next (a one-shot output is not retried).
    let next = |abandoned: bool| {
        if start.one_shot {
            String::new()
        } else if abandoned {
            format!("; abandoning this file, retrying in {retry_s} s")
        } else {
            format!("; retrying in {retry_s} s")
        }
    };
    // A one-shot output failed: no other file is tried.
    let mut given_up = false;
    // Messages that every file must start with (calibration): re-sent after rotation.
    let mut sticky: BTreeMap<String, LogItem> = BTreeMap::new();
    loop {
        let item = match rx.recv_timeout(Duration::from_millis(200)) {
            Ok(i) => Some(i),
            Err(crossbeam_channel::RecvTimeoutError::Timeout) => None,
            Err(crossbeam_channel::RecvTimeoutError::Disconnected) => break,
        };
        if current.is_none() && !given_up && Instant::now() >= retry_at {
            match open(opts, &mut index, start, stats) {
                Ok(mut o) => {
                    index = o.index.saturating_add(1);
                    let mut failed = None;
                    for s in sticky.values() {
                        if let Err(e) = write(&mut o, s) {
                            failed = Some(e);
                            break;
                        }
                    }
                    match failed {
                        None => current = Some(o),
                        Some(e) => {
                            fail(stats, &format!("{e}{}", next(true)));
                            abandon(o, &mut index, start, stats);
                            retry_at = Instant::now() + start.retry_after;
                            given_up |= start.one_shot;
                        }
                    }
                }
                Err(e) => {
                    fail(stats, &format!("{e}{}", next(false)));
                    retry_at = Instant::now() + start.retry_after;
                    given_up |= start.one_shot;
                }
            }
        }
        if let Some(item) = item {
            if matches!(item.payload, Payload::Calibration(_) | Payload::Metadata(_)) {
                sticky.insert(item.topic.clone(), item.clone());
            }
            match &mut current {
                Some(o) => match write(o, &item) {
                    Ok(n) => {
                        if let (Some(c), Ok(mut l)) = (item.capture_mono_ns, stats.logged_ms.lock())
                        {
                            l.push(
                                dexrig_contract::clock::monotonic_ns().saturating_sub(c) as f64
                                    * 1e-6,
                            );
                        }
                        o.bytes += n;
                        stats.written.fetch_add(1, Ordering::Relaxed);
                        if let Ok(mut m) = stats.written_by_topic.lock() {
                            if let Some(c) = m.get_mut(&item.topic) {
                                *c += 1;
                            } else {
                                m.insert(item.topic.clone(), 1);
                            }
                        }
                        stats.bytes.fetch_add(n, Ordering::Relaxed);
                    }
                    Err(e) => {
                        fail(stats, &format!("{e}{}", next(true)));
                        stats.dropped_error.fetch_add(1, Ordering::Relaxed);
                        if let Some(o) = current.take() {
                            abandon(o, &mut index, start, stats);
                        }
                        retry_at = Instant::now() + start.retry_after;
                        given_up |= start.one_shot;
                    }
                },
                None => {
                    stats.dropped_error.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
        if last_flush.elapsed() >= Duration::from_secs(1) {
            last_flush = Instant::now();
            if let Some(o) = &mut current {
                match o.writer.flush() {
                    Ok(()) => o.flushed |= o.bytes > 0,
                    Err(e) => {
                        fail(
                            stats,
                            &format!(
                                "{}: flush: {}{}",
                                o.path.display(),
                                mcap_text(&e),
                                next(true)
                            ),
                        );
                        if let Some(o) = current.take() {
                            abandon(o, &mut index, start, stats);
                        }
                        retry_at = Instant::now() + start.retry_after;
                        given_up |= start.one_shot;
                    }
                }
            }
        }
        let rotate = current.as_ref().is_some_and(|o| {
            o.bytes >= opts.rotate_bytes || o.opened.elapsed() >= opts.rotate_after
        });
        if rotate {
            if let Some(o) = current.take() {
                finish(o, stats);
            }
        }
    }
    if let Some(o) = current.take() {
        finish(o, stats);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn item(topic: &str, t: u64) -> LogItem {
        LogItem {
            topic: topic.into(),
            log_ns: t,
            publish_ns: t,
            capture_mono_ns: None,
            payload: Payload::Json {
                schema_name: "dexrig.Test",
                schema: "{\"type\":\"object\"}",
                text: format!("{{\"t\":{t}}}"),
            },
        }
    }

    fn read_back(path: &std::path::Path) -> Vec<(String, u64)> {
        let bytes = std::fs::read(path).unwrap();
        mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| {
                let m = m.unwrap();
                (m.channel.topic.clone(), m.log_time)
            })
            .collect()
    }

    #[test]
    fn messages_round_trip_and_rotation_starts_new_files() {
        let dir = std::env::temp_dir().join(format!("dexrig-logger-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let (logger, tx) = Logger::start(LoggerOptions {
            dir: dir.clone(),
            file: Some("t.mcap".into()),
            queue: 1000,
            rotate_bytes: 200,
            rotate_after: Duration::from_secs(3600),
            compression: None,
            lossless: false,
        })
        .unwrap();
        tx.send(LogItem {
            topic: "/cam/A/calibration".into(),
            log_ns: 1,
            publish_ns: 1,
            capture_mono_ns: None,
            payload: Payload::Calibration(CameraCalibration {
                frame_id: "A".into(),
                width: 4,
                height: 2,
                ..Default::default()
            }),
        });
        // Rotation is checked after every write, so no pacing is needed.
        for t in 0..40 {
            tx.send(item("/x", 10 + t));
        }
        drop(tx);
        let stats = logger.finish();
        let files = stats.files.lock().unwrap().clone();
        assert!(files.len() >= 2, "rotation by size: {files:?}");
        assert_eq!(files[0], dir.join("t.mcap"));
        assert_eq!(files[1], dir.join("t-001.mcap"));
        let mut total = 0;
        for f in &files {
            let msgs = read_back(f);
            // Every file starts with the calibration.
            assert_eq!(msgs[0].0, "/cam/A/calibration", "{f:?}");
            total += msgs.iter().filter(|m| m.0 == "/x").count();
        }
        assert_eq!(total, 40);
        assert_eq!(stats.dropped_queue.load(Ordering::Relaxed), 0);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_full_queue_drops_and_counts() {
        let (tx, _rx) = crossbeam_channel::bounded(2);
        let s = LogSender {
            tx,
            stats: Arc::new(LoggerStats::default()),
            lossless: false,
        };
        for t in 0..5 {
            s.send(item("/y", t));
        }
        assert_eq!(s.stats.dropped_queue.load(Ordering::Relaxed), 3);
        assert_eq!(s.stats.dropped_by_topic.lock().unwrap().get("/y"), Some(&3));
    }

    #[test]
    fn a_full_disk_is_reported_and_not_fatal() {
        // The recording is a symlink to /dev/full: every write fails with ENOSPC.
        let dir = std::env::temp_dir().join(format!("dexrig-logger-full-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        std::os::unix::fs::symlink("/dev/full", dir.join("full.mcap")).unwrap();
        let (logger, tx) = Logger::start(LoggerOptions {
            dir: dir.clone(),
            file: Some("full.mcap".into()),
            queue: 10,
            rotate_bytes: 1 << 30,
            rotate_after: Duration::from_secs(3600),
            compression: None,
            lossless: false,
        })
        .unwrap();
        for t in 0..3 {
            tx.send(item("/z", t));
        }
        // The writer buffers: the error shows at a write or at the once-a-second flush. Wait
        // for it (a condition, with a generous bound), not for a fixed time.
        let t = Instant::now();
        while tx.stats().errors.load(Ordering::Relaxed) == 0 {
            assert!(
                t.elapsed() < Duration::from_secs(60),
                "no write error reported"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        tx.send(item("/z", 99));
        drop(tx);
        let stats = logger.finish();
        assert!(stats.errors.load(Ordering::Relaxed) >= 1);
        let e = stats.last_error.lock().unwrap().clone().unwrap();
        assert!(e.contains("full.mcap"), "{e}");
        // The OS error is named, not hidden behind mcap's generic I/O text.
        assert!(e.contains("No space left on device"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    fn opts(dir: &std::path::Path, file: &str) -> LoggerOptions {
        LoggerOptions {
            dir: dir.to_path_buf(),
            file: Some(file.into()),
            queue: 100,
            rotate_bytes: 1 << 30,
            rotate_after: Duration::from_secs(3600),
            compression: None,
            lossless: false,
        }
    }

    #[test]
    fn a_failed_empty_file_is_removed_and_its_name_retried() {
        // full.mcap is a link to /dev/full: the first file fails before any data reaches the
        // disk. The logger removes what it created (here: the link), so the retry opens the
        // same name as a real file and recording resumes; no other file is left behind.
        let dir = std::env::temp_dir().join(format!("dexrig-logger-retry-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        std::os::unix::fs::symlink("/dev/full", dir.join("full.mcap")).unwrap();
        let (logger, tx) = Logger::start_with(
            opts(&dir, "full.mcap"),
            StartOptions {
                retry_after: Duration::from_millis(50),
                keep_existing: false,
                one_shot: false,
            },
        )
        .unwrap();
        let t = Instant::now();
        let mut k = 0;
        while tx.stats().errors.load(Ordering::Relaxed) == 0 {
            assert!(t.elapsed() < Duration::from_secs(60), "no write error");
            tx.send(item("/z", k));
            k += 1;
            std::thread::sleep(Duration::from_millis(10));
        }
        let e = tx.stats().last_error.lock().unwrap().clone().unwrap();
        assert!(
            e.contains("full.mcap") && e.contains("No space left on device"),
            "{e}"
        );
        // Recording resumes: messages are written again.
        let written = tx.stats().written.load(Ordering::Relaxed);
        let t = Instant::now();
        let mut after = 0;
        while tx.stats().written.load(Ordering::Relaxed) < written + 5 {
            assert!(
                t.elapsed() < Duration::from_secs(60),
                "recording did not resume"
            );
            tx.send(item("/after", 1000 + after));
            after += 1;
            std::thread::sleep(Duration::from_millis(10));
        }
        drop(tx);
        let stats = logger.finish();
        let mut names: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(names, vec!["full.mcap".to_owned()], "litter left behind");
        assert_eq!(*stats.files.lock().unwrap(), vec![dir.join("full.mcap")]);
        let msgs = read_back(&dir.join("full.mcap"));
        assert!(
            msgs.iter().filter(|m| m.0 == "/after").count() >= 5,
            "{msgs:?}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_one_shot_output_fails_once_and_is_never_created() {
        // A one-shot output whose file is gone (a signal handler removed it) is not made again.
        let dir = std::env::temp_dir().join(format!("dexrig-logger-once-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let (logger, tx) =
            Logger::start_with(opts(&dir, "gone.mcap"), StartOptions::one_shot()).unwrap();
        tx.send(item("/g", 1));
        drop(tx);
        let stats = logger.finish();
        assert!(!dir.join("gone.mcap").exists());
        assert_eq!(stats.errors.load(Ordering::Relaxed), 1);
        // A full disk: one error, said once, no retry and no other file.
        std::os::unix::fs::symlink("/dev/full", dir.join("full.mcap")).unwrap();
        let (logger, tx) =
            Logger::start_with(opts(&dir, "full.mcap"), StartOptions::one_shot()).unwrap();
        let t = Instant::now();
        let mut k = 0;
        while tx.stats().errors.load(Ordering::Relaxed) == 0 {
            assert!(t.elapsed() < Duration::from_secs(60), "no write error");
            tx.send(item("/z", k));
            k += 1;
            std::thread::sleep(Duration::from_millis(10));
        }
        for j in 0..5 {
            tx.send(item("/z", 1000 + j));
        }
        drop(tx);
        let stats = logger.finish();
        assert_eq!(stats.errors.load(Ordering::Relaxed), 1);
        let e = stats.last_error.lock().unwrap().clone().unwrap();
        assert!(e.contains("full.mcap") && !e.contains("retrying"), "{e}");
        let mut names: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(names, vec!["full.mcap".to_owned()]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn keep_existing_never_truncates_and_files_are_0640() {
        use std::os::unix::fs::PermissionsExt;
        let dir = std::env::temp_dir().join(format!("dexrig-logger-keep-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("run.mcap"), b"the crashed recording").unwrap();
        let (logger, tx) = Logger::start_with(
            opts(&dir, "run.mcap"),
            StartOptions {
                keep_existing: true,
                ..StartOptions::default()
            },
        )
        .unwrap();
        tx.send(item("/k", 1));
        drop(tx);
        let stats = logger.finish();
        assert_eq!(
            std::fs::read(dir.join("run.mcap")).unwrap(),
            b"the crashed recording"
        );
        let files = stats.files.lock().unwrap().clone();
        assert_eq!(files, vec![dir.join("run-001.mcap")]);
        assert_eq!(read_back(&files[0]).len(), 1);
        // 0640 unless the umask takes more away; never readable by others.
        let mode = std::fs::metadata(&files[0]).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode & !FILE_MODE, 0, "{mode:o}");
        assert_eq!(mode & 0o007, 0, "{mode:o}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
