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
    /// process on the host, but the source then counts slots from its own start); an epoch
    /// in the future waits for it.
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
    /// Frames a live device counted but never delivered (jumps of its frame counter; only
    /// for [`Source::device_paced`] sources).
    pub lost: u64,
}

/// Frames missing between two device frame counters (0 for the first frame, consecutive
/// counters, or a counter that went backwards, e.g. after a device reset).
pub fn frames_lost(previous: Option<u64>, current: u64) -> u64 {
    match previous {
        Some(p) if current > p => current - p - 1,
        _ => 0,
    }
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
    #[error("camera {serial}: {source}")]
    Iceoryx {
        /// Camera.
        serial: String,
        /// What failed, with iceoryx2's typed error as its source.
        source: dexrig_ipc_schema::IpcError,
    },
}

/// `map_err` adapter: iceoryx2's error `E` as [`CaptureError::Iceoryx`] of camera `serial`.
fn iox_err<E: std::error::Error + Send + Sync + 'static>(
    serial: &str,
    what: &str,
) -> impl FnOnce(E) -> CaptureError {
    let serial = serial.to_owned();
    let what = what.to_owned();
    move |e| CaptureError::Iceoryx {
        serial,
        source: dexrig_ipc_schema::iox(what)(e),
    }
}

/// Publishes frames from `source` until `stop` is set, `max_frames` are out, or a recording
/// ends ([`SourceError::End`]).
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
    let node = dexrig_ipc_schema::create_node("create node", SignalHandlingMode::Disabled)
        .map_err(|source| CaptureError::Iceoryx {
            serial: serial.clone(),
            source,
        })?;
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
        .map_err(iox_err(&serial, "create publisher"))?;
    let notifier = event
        .notifier_builder()
        .create()
        .map_err(iox_err(&serial, "create notifier"))?;
    let truth_publisher = if opts.publish_truth {
        let t = open_truth_service(&node, &ServiceNames::new(&opts.rig).truth())?;
        Some(
            t.publisher_builder()
                .create()
                .map_err(iox_err(&serial, "create truth publisher"))?,
        )
    } else {
        None
    };
    source.start()?;
    let device_paced = source.device_paced();
    let period_ns = (1e9 / info.fps.max(0.1)).round() as u64;
    let mut counters = Counters::default();
    // The first slot due after now, on the shared slot clock.
    let mut slot: u64 = monotonic_ns().saturating_sub(opts.epoch_ns) / period_ns + 1;
    if monotonic_ns() < opts.epoch_ns {
        slot = 0;
    }
    // The slot the source sees: counted from the epoch when one was given (so processes
    // sharing it render, or read, the same frame in the same slot), else from this start.
    let base = if opts.epoch_ns == 0 { slot } else { 0 };
    let mut gap = false;
    let mut last_counter: Option<u64> = None;
    let mut last_log = Instant::now();
    let mut header = FrameHeader::new(&serial, opts.camera_index, info.width, info.height);
    header.depth_unit_m = info.depth_unit_m;
    tracing::info!(
        camera = %serial,
        service = %name,
        width = info.width,
        height = info.height,
        fps = info.fps,
        device_paced,
        "publishing"
    );
    while !stop.load(Ordering::Relaxed) && opts.max_frames.is_none_or(|m| counters.published < m) {
        // The slot's due time on the shared slot clock (device-paced sources: the frame
        // arrives when the device sends it).
        let due = opts.epoch_ns + slot * period_ns;
        if !device_paced {
            // Skip slots whose time has passed (never slow the clock).
            let now = monotonic_ns();
            if now > due + period_ns {
                let behind = (now - due) / period_ns;
                counters.late += behind;
                slot += behind;
                gap = true;
                continue;
            }
            if now < due
                && !crate::clock::sleep_unless_stopped(Duration::from_nanos(due - now), stop)
            {
                continue;
            }
        }
        match publisher.loan_slice(n) {
            Ok(mut sample) => {
                let meta = match source.next_frame(slot - base, sample.payload_mut()) {
                    Ok(m) => m,
                    Err(SourceError::End { .. }) => {
                        tracing::info!(camera = %serial, slot = slot - base, "end of the recording");
                        break;
                    }
                    Err(e) => {
                        source.stop();
                        return Err(e.into());
                    }
                };
                if device_paced {
                    let lost = frames_lost(last_counter, meta.device_frame_counter);
                    if lost > 0 {
                        counters.lost += lost;
                        gap = true;
                    }
                    last_counter = Some(meta.device_frame_counter);
                }
                header.sequence = counters.published;
                header.device_frame_counter = meta.device_frame_counter;
                header.device_timestamp_ns = meta.device_timestamp_ns;
                // A simulated camera exposes at its slot instant (so every camera of a slot
                // shares one capture time), a replayed frame at its due time; a real one is
                // stamped when the frame arrives.
                header.host_monotonic_ns = match meta.host_capture_ns {
                    Some(t) => t,
                    None if info.simulated && !device_paced => due,
                    None => monotonic_ns(),
                };
                header.realtime_offset_ns = realtime_offset_ns();
                header.flags = if info.simulated { flags::SIMULATED } else { 0 }
                    | if info.replayed { flags::REPLAYED } else { 0 }
                    | if gap { flags::GAP_BEFORE } else { 0 };
                *sample.user_header_mut() = header;
                // The truth of the slot goes out before its frame: a daemon that has the
                // frame then has its truth too (sent after, it could miss the set it
                // belongs to on a loaded machine, and that set would go unscored).
                if let (Some(tp), Some(t)) = (&truth_publisher, source.truth(slot - base)) {
                    match tp.loan_uninit() {
                        Ok(s) => {
                            if let Err(e) = s.write_payload(t).send() {
                                tracing::warn!(camera = %serial, error = ?e, "truth not sent");
                            }
                        }
                        Err(e) => {
                            tracing::warn!(camera = %serial, error = ?e, "truth not loaned");
                        }
                    }
                }
                match sample.send() {
                    Ok(_) => {
                        counters.published += 1;
                        gap = false;
                        if let Err(e) = notifier.notify() {
                            tracing::warn!(camera = %serial, error = ?e, "event not notified");
                        }
                    }
                    Err(e) => {
                        counters.dropped += 1;
                        gap = true;
                        tracing::warn!(camera = %serial, error = ?e, "frame not sent");
                    }
                }
            }
            Err(e) => {
                counters.dropped += 1;
                gap = true;
                tracing::warn!(camera = %serial, error = ?e, "no loan for a frame");
            }
        }
        slot += 1;
        if last_log.elapsed() >= opts.log_every {
            tracing::info!(
                camera = %serial,
                published = counters.published,
                late = counters.late,
                dropped = counters.dropped,
                lost = counters.lost,
                service = %name,
                "counters"
            );
            last_log = Instant::now();
        }
    }
    source.stop();
    Ok(counters)
}

#[cfg(test)]
mod tests {
    use super::frames_lost;

    #[test]
    fn lost_frames_from_counter_jumps() {
        assert_eq!(frames_lost(None, 17), 0);
        assert_eq!(frames_lost(Some(16), 17), 0);
        assert_eq!(frames_lost(Some(16), 20), 3);
        assert_eq!(frames_lost(Some(20), 3), 0, "a reset is not a loss");
        assert_eq!(frames_lost(Some(20), 20), 0);
    }
}
