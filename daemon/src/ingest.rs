//! The daemon's main loop: subscribes to every configured camera, wakes on their event
//! services through one WaitSet, validates and copies each frame, assembles frame sets, and
//! hands the newest set to the tracker thread. It also sends systemd READY, WATCHDOG and
//! STATUS, and owns the logger and tracker threads.
//!
//! The WATCHDOG=1 ping is sent from this loop (so a wedged main loop sends none) and only
//! while the tracker keeps up: a ping is skipped when a set has waited in the mailbox since
//! the last ping with no set fitted meanwhile (a wedged tracker thread).
//!
//! Lost frames are counted from the cameras' header sequence numbers: a jump is frames the
//! camera published that this daemon never took (its subscriber buffer overflowed while the
//! daemon was stopped or slow); `frames_missed` in `/diag/stats` and the summary. A gap
//! between two sets going out longer than [`stall_after_ns`] counts as a stall (`stalls`,
//! `set_gap_max_ms`).
//!
//! Test hook: `RunOptions::test_stall_after_sets` (the hidden `--test-stall-after-sets N` of
//! `dexrig-fitd`) wedges this loop after N sets have gone out, as a hung main loop would be:
//! it then only waits for SIGTERM. Nothing sets it in production; it exists for the watchdog
//! test.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;

use dexrig_ipc_schema::clock::monotonic_ns;
use dexrig_ipc_schema::{check_frame, open_depth_event, open_depth_service, ServiceNames};

use crate::pipeline::{Frame, Mailbox, PipelineFlags};
use dexrig_recording::logger::{LogSender, Logger, LoggerOptions};
use dexrig_track::assembler::{Arrival, Assembler, Offered};
use dexrig_track::config::Resolved;
use dexrig_track::stats::{mean_max, quantiles, RunStats, Summary};

/// Why the daemon could not run (or stopped): each names the camera, service, file or thread.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// Shared memory: a node, service, port or waitset (iceoryx2's error is the source).
    #[error(transparent)]
    Ipc(#[from] dexrig_ipc_schema::IpcError),
    /// The recording's folder.
    #[error("{config}: logging.dir: {cause}")]
    Logging {
        /// The configuration file.
        config: String,
        /// Why (in the message only, not also a `source()`, so `{:#}` chains print it once).
        cause: std::io::Error,
    },
    /// The tracker thread could not start.
    #[error("tracker thread: {0}")]
    Spawn(std::io::Error),
    /// The tracker failed (its set-up, or its services).
    #[error("tracker: {0}")]
    Tracker(crate::pipeline::PipelineError),
    /// The tracker thread ended during set-up without an error.
    #[error("the tracker thread ended during set-up")]
    TrackerEnded,
    /// The tracker thread panicked.
    #[error("the tracker thread panicked")]
    TrackerPanicked,
    /// The counters' lock was poisoned (a thread panicked holding it).
    #[error("the run's counters are poisoned")]
    StatsPoisoned,
}

/// By hand instead of `#[from]`: the cause is in the message only, not also a `source()`.
impl From<crate::pipeline::PipelineError> for DaemonError {
    fn from(e: crate::pipeline::PipelineError) -> Self {
        Self::Tracker(e)
    }
}

/// Daemon run options (command line).
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Pipeline flags.
    pub flags: PipelineFlags,
    /// Stop after this long (`None`: until SIGINT/SIGTERM).
    pub duration: Option<Duration>,
    /// Disable recording regardless of the config.
    pub no_log: bool,
    /// Test only: wedge the main loop after this many sets went out (see the module doc).
    pub test_stall_after_sets: Option<u64>,
}

/// A gap between two consecutive sets going out longer than this counts as a stall (ns): ten
/// frame periods, at least 1 s.
pub fn stall_after_ns(fps: f64) -> u64 {
    ((10.0e9 / fps.max(1e-3)) as u64).max(1_000_000_000)
}

fn notify(states: &[sd_notify::NotifyState<'_>]) {
    // Not under systemd (no NOTIFY_SOCKET) is fine.
    let _ = sd_notify::notify(states);
}

/// One camera's subscription: its depth subscriber and the listener of its event service.
struct Cam {
    serial: String,
    sub:
        iceoryx2::port::subscriber::Subscriber<ipc::Service, [u16], dexrig_ipc_schema::FrameHeader>,
    listener: iceoryx2::port::listener::Listener<ipc::Service>,
    width: u32,
    height: u32,
}

/// Subscribes to every configured camera's depth and event services.
fn subscribe(
    cfg: &Resolved,
    names: &ServiceNames,
    node: &Node<ipc::Service>,
) -> Result<Vec<Cam>, DaemonError> {
    let mut cams = Vec::new();
    for c in &cfg.cameras {
        let name = names.depth(&c.serial);
        let svc = open_depth_service(node, &name)?;
        let ev = open_depth_event(node, &name)?;
        let sub = svc
            .subscriber_builder()
            .create()
            .map_err(dexrig_ipc_schema::iox(format!(
                "camera {}: subscribe to {name}",
                c.serial
            )))?;
        let listener = ev
            .listener_builder()
            .create()
            .map_err(dexrig_ipc_schema::iox(format!(
                "camera {}: listen on {name}",
                c.serial
            )))?;
        cams.push(Cam {
            serial: c.serial.clone(),
            sub,
            listener,
            width: c.intrinsics.width,
            height: c.intrinsics.height,
        });
    }
    Ok(cams)
}

/// The MCAP logger, when recording.
fn start_logger(
    cfg: &Resolved,
    opts: &RunOptions,
) -> Result<(Option<Logger>, Option<LogSender>), DaemonError> {
    if !cfg.logging.enabled || opts.no_log {
        return Ok((None, None));
    }
    let (l, tx) = Logger::start_with(
        LoggerOptions {
            dir: cfg.logging.dir.clone(),
            file: cfg.logging.file.clone(),
            queue: cfg.logging.queue,
            rotate_bytes: cfg.logging.rotate_mb.saturating_mul(1 << 20),
            rotate_after: Duration::from_secs(cfg.logging.rotate_s.max(1)),
            compression: match cfg.logging.compression.as_str() {
                "zstd" => Some(mcap::Compression::Zstd),
                "lz4" => Some(mcap::Compression::Lz4),
                _ => None,
            },
            lossless: false,
        },
        dexrig_recording::logger::StartOptions {
            // A daemon restarted after a crash must not truncate the crashed recording.
            keep_existing: true,
            ..dexrig_recording::logger::StartOptions::default()
        },
    )
    .map_err(|cause| DaemonError::Logging {
        config: cfg.path.clone(),
        cause,
    })?;
    Ok((Some(l), Some(tx)))
}

/// The tracker thread's handle.
type TrackerThread = std::thread::JoinHandle<Result<(), crate::pipeline::PipelineError>>;

/// What the main loop shares with the tracker thread.
struct Shared {
    stats: Arc<Mutex<RunStats>>,
    mailbox: Arc<Mailbox>,
    fusion: Arc<dexrig_track::fusion::Fusion>,
    tracker_stop: Arc<AtomicBool>,
    /// Depth buffers the tracker gives back for reuse.
    pool: crossbeam_channel::Receiver<Vec<u16>>,
}

/// Starts the tracker thread (`pipeline::run`, on the system clock); returns it and the
/// channel it signals READY on.
fn start_tracker(
    cfg: &Resolved,
    opts: &RunOptions,
    log: Option<LogSender>,
) -> Result<(Shared, TrackerThread, crossbeam_channel::Receiver<()>), DaemonError> {
    let stats = Arc::new(Mutex::new(RunStats::new(
        cfg.cameras.len(),
        cfg.objects.len(),
    )));
    let mailbox = Arc::new(Mailbox::default());
    let (pool_tx, pool_rx) = crossbeam_channel::bounded::<Vec<u16>>(4 * cfg.cameras.len() + 8);
    let tracker_stop = Arc::new(AtomicBool::new(false));
    let fusion = Arc::new(dexrig_track::fusion::fusion_for(cfg));
    let (ready_tx, ready_rx) = crossbeam_channel::bounded::<()>(1);
    let cfg = cfg.clone();
    let (fu, mb, st, ts) = (
        Arc::clone(&fusion),
        Arc::clone(&mailbox),
        Arc::clone(&stats),
        Arc::clone(&tracker_stop),
    );
    let flags = opts.flags;
    let thread = std::thread::Builder::new()
        .name("dexrig-track".into())
        .spawn(move || {
            crate::pipeline::run(
                &cfg,
                flags,
                crate::pipeline::TrackerIo {
                    mailbox: &mb,
                    stats: &st,
                    log,
                    stop: &ts,
                    pool: &pool_tx,
                    fusion: &fu,
                    ready: &ready_tx,
                    clock: Arc::new(dexrig_ipc_schema::clock::SystemClock),
                },
            )
        })
        .map_err(DaemonError::Spawn)?;
    Ok((
        Shared {
            stats,
            mailbox,
            fusion,
            tracker_stop,
            pool: pool_rx,
        },
        thread,
        ready_rx,
    ))
}

/// Waits for the tracker's READY (its models built): sets that arrived before would be
/// dropped for no reason the log shows. The tracker's error if it ended during set-up.
fn wait_ready(
    ready: &crossbeam_channel::Receiver<()>,
    stop: &AtomicBool,
    shared: &Shared,
    tracker: TrackerThread,
) -> Result<TrackerThread, DaemonError> {
    let t_models = Instant::now();
    loop {
        match ready.recv_timeout(Duration::from_millis(100)) {
            Ok(()) | Err(crossbeam_channel::RecvTimeoutError::Disconnected) => break,
            Err(crossbeam_channel::RecvTimeoutError::Timeout) if stop.load(Ordering::Relaxed) => {
                break
            }
            Err(crossbeam_channel::RecvTimeoutError::Timeout) => {}
        }
    }
    if tracker.is_finished() {
        shared.tracker_stop.store(true, Ordering::Relaxed);
        return match tracker.join() {
            Ok(Ok(())) => Err(DaemonError::TrackerEnded),
            Ok(Err(e)) => Err(e.into()),
            Err(_) => Err(DaemonError::TrackerPanicked),
        };
    }
    tracing::info!("models built in {:.1} s", t_models.elapsed().as_secs_f64());
    Ok(tracker)
}

/// The main loop's state between wake-ups.
struct Ingest {
    assembler: Assembler<Frame>,
    out: Vec<dexrig_track::assembler::FrameSet<Frame>>,
    /// Per camera: last frame received (ns).
    last_ns: Vec<u64>,
    /// Per camera and kind of fault: when it was last logged.
    last_error_log: Vec<[Option<Instant>; 3]>,
    last_tick: Instant,
    tick_sets: u64,
    ticks: u64,
    /// Per camera: the header sequence of the last frame taken.
    last_seq: Vec<Option<u64>>,
    /// When the last set went out (ns), for the stall counter.
    last_set_ns: Option<u64>,
    /// See [`stall_after_ns`].
    stall_after_ns: u64,
}

impl Ingest {
    /// Takes every frame waiting on camera `i`: checks it, copies it into a pooled buffer,
    /// back-projects it, and offers it to the assembler.
    fn drain(&mut self, i: usize, c: &Cam, shared: &Shared) {
        loop {
            let sample = match c.sub.receive() {
                Ok(Some(s)) => s,
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!("camera {}: receive: {e:?}", c.serial);
                    break;
                }
            };
            let now = monotonic_ns();
            let h = *sample.user_header();
            let payload = sample.payload();
            if let Some((kind, msg)) = frame_fault(c, &h, payload.len()) {
                if let Ok(mut st) = shared.stats.lock() {
                    st.frames_bad += 1;
                }
                // One line per camera and kind of fault every 5 s (they are counted).
                let last = &mut self.last_error_log[i][kind];
                if last.is_none_or(|t| t.elapsed() > Duration::from_secs(5)) {
                    tracing::error!("dropped frame: {msg}");
                    *last = Some(Instant::now());
                }
                continue;
            }
            // Frames published in between that this daemon never took (a restarted camera
            // counts from 0 again: not a loss).
            let missed = match self.last_seq[i] {
                Some(p) if h.sequence > p => h.sequence - p - 1,
                _ => 0,
            };
            self.last_seq[i] = Some(h.sequence);
            if missed > 0 {
                if let Ok(mut st) = shared.stats.lock() {
                    st.frames_missed += missed;
                    st.camera_frames_missed[i] += missed;
                }
            }
            let mut buf = shared.pool.try_recv().unwrap_or_default();
            buf.clear();
            buf.extend_from_slice(payload);
            drop(sample);
            let mut points = Vec::new();
            shared.fusion.project(i, &buf, h.depth_unit_m, &mut points);
            self.last_ns[i] = now;
            if let Ok(mut st) = shared.stats.lock() {
                st.frames += 1;
                st.camera_frames[i] += 1;
            }
            let a = Arrival {
                camera: i,
                capture_ns: h.host_monotonic_ns,
                receive_ns: now,
                frame: Frame {
                    header: h,
                    depth: buf,
                    points,
                },
            };
            if self.assembler.offer(a, &mut self.out) == Offered::Stale {
                if let Ok(mut st) = shared.stats.lock() {
                    st.frames_stale += 1;
                }
            }
        }
    }

    /// Hands the finished sets to the tracker's mailbox (a set it has not taken is dropped,
    /// counted).
    fn hand_out(&mut self, shared: &Shared) {
        let now = monotonic_ns();
        self.assembler.poll(now, &mut self.out);
        for set in self.out.drain(..) {
            self.tick_sets += 1;
            let gap = self.last_set_ns.map(|t| now.saturating_sub(t));
            self.last_set_ns = Some(now);
            if let Ok(mut st) = shared.stats.lock() {
                if let Some(g) = gap {
                    let ms = g as f64 * 1e-6;
                    if ms > st.set_gap_max_ms {
                        st.set_gap_max_ms = ms;
                    }
                    if g > self.stall_after_ns {
                        st.stalls += 1;
                        tracing::warn!(
                            "no set went out for {:.2} s (the daemon was stopped or starved); resuming with the newest frames",
                            g as f64 * 1e-9
                        );
                    }
                }
                st.framesets += 1;
                if !set.is_complete() {
                    st.framesets_partial += 1;
                    for m in set.missing() {
                        st.camera_missing[m] += 1;
                    }
                }
            }
            if shared.mailbox.put(set).is_some() {
                if let Ok(mut st) = shared.stats.lock() {
                    st.framesets_dropped += 1;
                }
            }
        }
    }

    /// Once a second: the systemd STATUS line, `/diag/stats`, and every 5 s the log line.
    fn tick(&mut self, cfg: &Resolved, cams: &[Cam], shared: &Shared, diag: Option<&LogSender>) {
        if self.last_tick.elapsed() < Duration::from_secs(1) {
            return;
        }
        let dt = self.last_tick.elapsed().as_secs_f64();
        self.last_tick = Instant::now();
        let now = monotonic_ns();
        let live = |i: usize| self.last_ns[i] > 0 && now - self.last_ns[i] < cfg.absent_after_ns;
        let present: Vec<&str> = (0..cams.len())
            .filter(|i| live(*i))
            .map(|i| cams[i].serial.as_str())
            .collect();
        let absent: Vec<&str> = (0..cams.len())
            .filter(|i| !live(*i))
            .map(|i| cams[i].serial.as_str())
            .collect();
        let (lat, partial, dropped, work, fitted) = match shared.stats.lock() {
            Ok(st) => (
                st.stages.get("pose_published").and_then(|v| {
                    let n = v.len().min(30);
                    (n > 0).then(|| quantiles(&v[v.len() - n..]).p50)
                }),
                st.framesets_partial,
                st.framesets_dropped,
                st.budget_now,
                st.framesets_fitted,
            ),
            Err(_) => (None, 0, 0, dexrig_track::budget::Work::default(), 0),
        };
        let sets_per_s = self.tick_sets as f64 / dt;
        let status = format!(
            "{sets_per_s:.1} sets/s, latency p50 {} ms, cameras {}/{}{}, fitted {fitted}, partial {partial}, dropped {dropped}, budget {} points × {} passes",
            lat.map_or("-".into(), |l| format!("{l:.1}")),
            present.len(),
            cams.len(),
            if absent.is_empty() {
                String::new()
            } else {
                format!(" (absent: {})", absent.join(" "))
            },
            work.points,
            work.passes,
        );
        if let (Some(tx), Ok(st)) = (diag, shared.stats.lock()) {
            diag_stats(tx, &st, now, sets_per_s, &present, &absent, lat);
        }
        self.tick_sets = 0;
        notify(&[sd_notify::NotifyState::Status(&status)]);
        self.ticks += 1;
        if self.ticks.is_multiple_of(5) {
            tracing::info!("{status}");
        }
    }
}

/// Why a frame is dropped (kind: 0 schema or size, 1 frame size, 2 serial), if it is.
fn frame_fault(c: &Cam, h: &dexrig_ipc_schema::FrameHeader, len: usize) -> Option<(usize, String)> {
    match check_frame(h, len) {
        Err(e) => Some((0, e.to_string())),
        Ok(()) if h.width != c.width || h.height != c.height => Some((
            1,
            format!(
                "camera {}: frame is {}×{}, the calibration says {}×{}",
                c.serial, h.width, h.height, c.width, c.height
            ),
        )),
        Ok(()) if h.serial_str() != c.serial => Some((
            2,
            format!(
                "camera {}: frame carries serial '{}'",
                c.serial,
                h.serial_str()
            ),
        )),
        Ok(()) => None,
    }
}

/// One `/diag/stats` message.
fn diag_stats(
    tx: &LogSender,
    st: &RunStats,
    now: u64,
    sets_per_s: f64,
    present: &[&str],
    absent: &[&str],
    lat: Option<f64>,
) {
    let unix =
        (now as i128 + i128::from(dexrig_ipc_schema::clock::realtime_offset_ns())).max(0) as u64;
    let j = dexrig_recording::DiagStats {
        sets_per_s,
        frames: st.frames,
        frames_bad: st.frames_bad,
        frames_stale: st.frames_stale,
        framesets: st.framesets,
        framesets_partial: st.framesets_partial,
        framesets_dropped: st.framesets_dropped,
        framesets_fitted: st.framesets_fitted,
        frames_missed: st.frames_missed,
        stalls: st.stalls,
        set_gap_max_ms: st.set_gap_max_ms,
        points_last: st.points.last().copied().unwrap_or(0.0),
        budget_points: st.budget_now.points,
        budget_passes: st.budget_now.passes,
        budget_adapted_sets: st.budget_adapted_sets,
        cameras_present: present.iter().map(|s| (*s).to_owned()).collect(),
        cameras_absent: absent.iter().map(|s| (*s).to_owned()).collect(),
        latency_p50_ms: lat,
        log_dropped_queue: tx.stats().dropped_queue.load(Ordering::Relaxed),
        log_errors: tx.stats().errors.load(Ordering::Relaxed),
    };
    tx.send(dexrig_recording::logger::LogItem {
        topic: dexrig_ipc_schema::recording::DIAG_STATS.into(),
        log_ns: unix,
        publish_ns: unix,
        capture_mono_ns: None,
        payload: dexrig_recording::logger::Payload::Json {
            schema_name: dexrig_ipc_schema::recording::STATS_SCHEMA_NAME,
            schema: dexrig_recording::stats_schema(),
            text: serde_json::to_string(&j).unwrap_or_default(),
        },
    });
}

/// Runs the daemon until `stop` (or the duration) and returns its summary.
///
/// # Errors
/// Shared-memory setup, the logger's folder, or the tracker's setup.
pub fn run(
    cfg: &Resolved,
    opts: &RunOptions,
    stop: &Arc<AtomicBool>,
) -> Result<Summary, DaemonError> {
    let names = ServiceNames::new(&cfg.rig);
    let node = dexrig_ipc_schema::create_node("create node", SignalHandlingMode::Disabled)?;
    // The resources of processes that died (a crashed daemon's own nodes among them).
    let cleanup = node.try_cleanup_dead_nodes();
    tracing::info!(
        "cleaned up {} dead iceoryx2 nodes ({} could not be cleaned)",
        cleanup.cleanups,
        cleanup.failed_cleanups
    );
    let cams = subscribe(cfg, &names, &node)?;
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(dexrig_ipc_schema::iox("create waitset"))?;
    let mut guards = Vec::new();
    for c in &cams {
        guards.push(
            waitset
                .attach_notification(&c.listener)
                .map_err(dexrig_ipc_schema::iox(format!(
                    "camera {}: attach to waitset",
                    c.serial
                )))?,
        );
    }
    let (logger, log_tx) = start_logger(cfg, opts)?;
    let log_stats = log_tx.as_ref().map(|t| Arc::clone(t.stats()));
    let (shared, tracker, ready) = start_tracker(cfg, opts, log_tx.clone())?;
    let diag_tx = log_tx;
    let tracker = wait_ready(&ready, stop, &shared, tracker)?;
    notify(&[
        sd_notify::NotifyState::Ready,
        sd_notify::NotifyState::Status(&format!(
            "waiting for {} cameras on {}",
            cfg.cameras.len(),
            names.depth("*")
        )),
    ]);
    tracing::info!(
        "dexrig-fitd: READY; {} cameras ({}), {} objects, poses on {}",
        cfg.cameras.len(),
        cams.iter()
            .map(|c| c.serial.as_str())
            .collect::<Vec<_>>()
            .join(" "),
        cfg.objects.len(),
        names.poses()
    );
    let watchdog = sd_notify::watchdog_enabled().map(|d| d / 2);
    let mut last_watchdog: Option<Instant> = None;
    let started = Instant::now();
    let mut ingest = Ingest {
        assembler: Assembler::new(cfg.cameras.len(), cfg.fps, cfg.deadline_ns),
        out: Vec::new(),
        last_ns: vec![0u64; cams.len()],
        last_error_log: vec![[None; 3]; cams.len()],
        last_tick: Instant::now(),
        tick_sets: 0,
        ticks: 0,
        last_seq: vec![None; cams.len()],
        last_set_ns: None,
        stall_after_ns: stall_after_ns(cfg.fps),
    };
    // The tracker's progress at the last ping (sets fitted).
    let mut fitted_at_ping = 0u64;
    while !stop.load(Ordering::Relaxed) && opts.duration.is_none_or(|d| started.elapsed() < d) {
        // Sleep until a camera notifies, or the set deadline / a 10 ms tick.
        let timeout = ingest
            .assembler
            .deadline()
            .map_or(Duration::from_millis(10), |d| {
                Duration::from_nanos(d.saturating_sub(monotonic_ns()).clamp(200_000, 10_000_000))
            });
        let r = waitset.wait_and_process_once_with_timeout(
            |id| {
                for (g, c) in guards.iter().zip(&cams) {
                    if id.has_event_from(g) {
                        let _ = c.listener.try_wait(|_| {});
                    }
                }
                CallbackProgression::Continue
            },
            timeout,
        );
        if let Err(e) = r {
            tracing::warn!("waitset: {e:?}");
            std::thread::sleep(Duration::from_millis(1));
        }
        // Drain every subscriber (a notification may cover several frames).
        for (i, c) in cams.iter().enumerate() {
            ingest.drain(i, c, &shared);
        }
        ingest.hand_out(&shared);
        if tracker.is_finished() {
            tracing::error!("the tracker thread stopped; see the error above");
            break;
        }
        ingest.tick(cfg, &cams, &shared, diag_tx.as_ref());
        if let Some(w) = watchdog {
            if last_watchdog.is_none_or(|t| t.elapsed() >= w) {
                // This loop is alive; the tracker too unless a set waits and none was fitted
                // since the last ping.
                let fitted = shared.stats.lock().map_or(0, |s| s.framesets_fitted);
                if fitted != fitted_at_ping || shared.mailbox.is_empty() {
                    notify(&[sd_notify::NotifyState::Watchdog]);
                } else {
                    tracing::warn!(
                        "the tracker fitted no set in {:.1} s with one waiting: no watchdog ping",
                        w.as_secs_f64()
                    );
                }
                fitted_at_ping = fitted;
                last_watchdog = Some(Instant::now());
            }
        }
        if opts
            .test_stall_after_sets
            .is_some_and(|n| shared.stats.lock().is_ok_and(|s| s.framesets >= n))
        {
            tracing::warn!(
                "test stall: the main loop is wedged from here on (--test-stall-after-sets)"
            );
            while !stop.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(50));
            }
        }
    }
    notify(&[sd_notify::NotifyState::Stopping]);
    let seconds = started.elapsed().as_secs_f64();
    shared.tracker_stop.store(true, Ordering::Relaxed);
    let tracker_result = tracker.join();
    drop(diag_tx);
    let log_final = logger.map(Logger::finish).or(log_stats);
    match tracker_result {
        Ok(Ok(())) => {}
        Ok(Err(e)) => return Err(e.into()),
        Err(_) => return Err(DaemonError::TrackerPanicked),
    }
    let st = shared
        .stats
        .lock()
        .map_err(|_| DaemonError::StatsPoisoned)?;
    Ok(summary(cfg, &st, seconds, log_final.as_deref()))
}

/// The exit summary of a run.
fn summary(
    cfg: &Resolved,
    st: &RunStats,
    seconds: f64,
    log: Option<&dexrig_recording::logger::LoggerStats>,
) -> Summary {
    let mut s = Summary {
        seconds,
        cameras: cfg.cameras.len(),
        cameras_seen: st.camera_frames.iter().filter(|n| **n > 0).count(),
        frames: st.framesets_fitted,
        frames_received: st.frames,
        frames_bad: st.frames_bad,
        frames_stale: st.frames_stale,
        frames_missed: st.frames_missed,
        camera_frames_missed: cfg
            .cameras
            .iter()
            .zip(&st.camera_frames_missed)
            .map(|(c, n)| (c.serial.clone(), *n))
            .collect(),
        stalls: st.stalls,
        set_gap_max_ms: st.set_gap_max_ms,
        framesets: st.framesets,
        framesets_partial: st.framesets_partial,
        framesets_dropped: st.framesets_dropped,
        camera_missing: cfg
            .cameras
            .iter()
            .zip(&st.camera_missing)
            .map(|(c, n)| (c.serial.clone(), *n))
            .collect(),
        e2e_ms: quantiles(st.stages.get("pose_published").map_or(&[][..], |v| &v[..])),
        fit_ms: quantiles(&st.fit_ms),
        fusion_ms: quantiles(&st.fusion_ms),
        tracker_ms: quantiles(&st.tracker_ms),
        points_p50: quantiles(&st.points).p50,
        points: dexrig_track::stats::median_range(&st.points),
        budget_adapted_sets: st.budget_adapted_sets,
        budget_points_range: [cfg.budget.min_points, cfg.budget.max_points],
        budget_final: st.budget_now,
        object_add_s_mm: mean_max(&st.object_add_s_mm.concat()),
        hand_mpjpe_mm: mean_max(&st.hand_mpjpe_mm),
        hand_lost: st.hand_lost,
        init: st.init.to_owned(),
        hand_state: st.hand_state.to_owned(),
        hand_state_sets: st
            .hand_state_sets
            .iter()
            .map(|(k, v)| ((*k).to_owned(), *v))
            .collect(),
        hand_acquisitions: st.hand_acquisitions,
        hand_acquisition_failures: st.hand_acquisition_failures,
        hand_switches: st.hand_switches,
        hand_shape: st.hand_shape.clone(),
        object_detections: st.object_detections,
        object_detect_ms: dexrig_track::stats::p50_max(&st.object_detect_ms),
        object_redetections: st.object_redetections,
        hand_searches: st.hand_searches,
        hand_search_ms: dexrig_track::stats::quantiles(&st.hand_search_ms),
        hand_search_candidates: st.hand_search_candidates,
        hand_search_paused_ms: st.hand_search_paused_ms,
        object_lost: st.object_lost.iter().sum(),
        reinits: st.reinits,
        cpu_s: cpu_seconds(),
        ..Summary::default()
    };
    s.latency_ms = s.e2e_ms;
    for (k, v) in &st.stages {
        s.stages.insert((*k).to_owned(), quantiles(v));
    }
    if let Some(l) = log {
        if let Ok(v) = l.logged_ms.lock() {
            s.stages.insert("logged".into(), quantiles(&v));
        }
        if let Ok(f) = l.files.lock() {
            s.mcap_paths = f.iter().map(|p| p.display().to_string()).collect();
        }
        s.mcap_path = s.mcap_paths.first().cloned().unwrap_or_default();
        s.log_written = l.written.load(Ordering::Relaxed);
        if let Ok(m) = l.written_by_topic.lock() {
            s.log_written_by_topic = m.clone();
        }
        if let Ok(m) = l.dropped_by_topic.lock() {
            s.log_dropped_by_topic = m.clone();
        }
        s.log_dropped_queue = l.dropped_queue.load(Ordering::Relaxed);
        s.log_dropped_error = l.dropped_error.load(Ordering::Relaxed);
        s.log_errors = l.errors.load(Ordering::Relaxed);
    }
    s
}

/// This process's CPU time (user + system, s).
pub fn cpu_seconds() -> f64 {
    dexrig_track::stats::process_cpu_seconds("self").unwrap_or(0.0)
}
