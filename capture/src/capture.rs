//! The capture loop: paced by frame slots on CLOCK_MONOTONIC, never slowed silently. A slot
//! whose deadline has already passed by more than a frame is skipped and counted as late; the
//! next published frame carries the gap flag.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;

use dexrig_ipc_schema::{
    flags, open_depth_event, open_depth_service, open_truth_service, FrameHeader, ServiceNames,
    LIMITS,
};

use crate::clock::{monotonic_ns, realtime_offset_ns};
use crate::source::{Source, SourceError};

/// Capture settings.
#[derive(Debug, Clone)]
pub struct CaptureOptions {
    /// Rig id prefixed to service names ("" = none).
    pub rig: String,
    /// The camera's index in the rig.
    pub camera_index: u32,
    /// Stop after this many published frames (`None` = until SIGINT/SIGTERM).
    pub max_frames: Option<u64>,
    /// Interval of the counter log line.
    pub log_every: Duration,
    /// Publish the source's ground truth (simulated sources) on the truth service.
    pub publish_truth: bool,
    /// Slot clock epoch (CLOCK_MONOTONIC ns): slot `k` is due at `epoch_ns + k · period`.
    /// Processes given the same epoch (and rate) share slots, so simulated cameras render the
    /// same scene instant in the same slot. 0 = the clock's own origin (still shared by every
    /// process on the host); an epoch in the future waits for it.
    pub epoch_ns: u64,
}

/// What the loop did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Counters {
    /// Frames published.
    pub published: u64,
    /// Slots skipped because the source could not keep up.
    pub late: u64,
    /// Frames lost to a failed loan or send.
    pub dropped: u64,
}

/// Capture errors (each names the camera or service).
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    /// The source failed.
    #[error(transparent)]
    Source(#[from] SourceError),
    /// Shared-memory setup failed.
    #[error(transparent)]
    Ipc(#[from] dexrig_ipc_schema::IpcError),
    /// Another iceoryx2 failure.
    #[error("camera {serial}: {what}: {message}")]
    Iceoryx {
        /// Camera.
        serial: String,
        /// What.
        what: String,
        /// iceoryx2's message.
        message: String,
    },
}

/// Publishes frames from `source` until `stop` is set or `max_frames` are out.
///
/// # Errors
/// Source start failures and shared-memory setup failures; per-frame loan/send failures are
/// counted, not fatal.
pub fn run(
    source: &mut dyn Source,
    opts: &CaptureOptions,
    stop: &AtomicBool,
) -> Result<Counters, CaptureError> {
    let info = source.info();
    let serial = info.serial.clone();
    let err = |what: &str| {
        let serial = serial.clone();
        let what = what.to_owned();
        move |e: &dyn std::fmt::Debug| CaptureError::Iceoryx {
            serial,
            what,
            message: format!("{e:?}"),
        }
    };
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| err("create node")(&e))?;
    // Stale shared-memory resources of crashed processes.
    let _ = node.try_cleanup_dead_nodes();
    let name = ServiceNames::new(&opts.rig).depth(&serial);
    let service = open_depth_service(&node, &name)?;
    let event = open_depth_event(&node, &name)?;
    let n = info.width as usize * info.height as usize;
    if n > LIMITS.max_slice_len {
        return Err(SourceError::Buffer {
            serial,
            got: n,
            want: LIMITS.max_slice_len,
        }
        .into());
    }
    let publisher = service
        .publisher_builder()
        .initial_max_slice_len(n)
        .allocation_strategy(AllocationStrategy::Static)
        .create()
        .map_err(|e| err("create publisher")(&e))?;
    let notifier = event
        .notifier_builder()
        .create()
        .map_err(|e| err("create notifier")(&e))?;
    let truth_publisher = if opts.publish_truth {
        let t = open_truth_service(&node, &ServiceNames::new(&opts.rig).truth())?;
        Some(
            t.publisher_builder()
                .create()
                .map_err(|e| err("create truth publisher")(&e))?,
        )
    } else {
        None
    };
    source.start()?;
    let period_ns = (1e9 / info.fps.max(0.1)).round() as u64;
    let mut counters = Counters::default();
    // The first slot due after now, on the shared slot clock.
    let mut slot: u64 = monotonic_ns().saturating_sub(opts.epoch_ns) / period_ns + 1;
    if monotonic_ns() < opts.epoch_ns {
        slot = 0;
    }
    let mut gap = false;
    let mut last_log = Instant::now();
    let mut header = FrameHeader::new(&serial, opts.camera_index, info.width, info.height);
    header.depth_unit_m = info.depth_unit_m;
    while !stop.load(Ordering::Relaxed) && opts.max_frames.is_none_or(|m| counters.published < m) {
        // Skip slots whose time has passed (never slow the clock).
        let due = opts.epoch_ns + slot * period_ns;
        let now = monotonic_ns();
        if now > due + period_ns {
            let behind = (now - due) / period_ns;
            counters.late += behind;
            slot += behind;
            gap = true;
            continue;
        }
        if now < due {
            std::thread::sleep(Duration::from_nanos(due - now));
        }
        match publisher.loan_slice(n) {
            Ok(mut sample) => {
                let meta = source.next_frame(slot, sample.payload_mut())?;
                header.sequence = counters.published;
                header.device_frame_counter = meta.device_frame_counter;
                header.device_timestamp_ns = meta.device_timestamp_ns;
                // A simulated camera exposes at its slot instant (so every camera of a slot
                // shares one capture time); a real one is stamped when the frame arrives.
                header.host_monotonic_ns = if info.simulated { due } else { monotonic_ns() };
                header.realtime_offset_ns = realtime_offset_ns();
                header.flags = if info.simulated { flags::SIMULATED } else { 0 }
                    | if gap { flags::GAP_BEFORE } else { 0 };
                *sample.user_header_mut() = header;
                if sample.send().is_ok() {
                    counters.published += 1;
                    gap = false;
                    let _ = notifier.notify();
                    if let (Some(tp), Some(t)) = (&truth_publisher, source.truth(slot)) {
                        match tp.loan_uninit() {
                            Ok(s) => {
                                if let Err(e) = s.write_payload(t).send() {
                                    eprintln!("dexrig-capture {serial}: truth not sent: {e:?}");
                                }
                            }
                            Err(e) => eprintln!("dexrig-capture {serial}: truth not loaned: {e:?}"),
                        }
                    }
                } else {
                    counters.dropped += 1;
                    gap = true;
                }
            }
            Err(_) => {
                counters.dropped += 1;
                gap = true;
            }
        }
        slot += 1;
        if last_log.elapsed() >= opts.log_every {
            eprintln!(
                "dexrig-capture {serial}: published {} late {} dropped {} (service {name})",
                counters.published, counters.late, counters.dropped
            );
            last_log = Instant::now();
        }
    }
    source.stop();
    Ok(counters)
}
