//! The capture loop: paced by frame slots on CLOCK_MONOTONIC, never slowed silently. A slot
//! whose deadline has already passed by more than a frame is skipped and counted as late; the
//! next published frame carries the gap flag.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;

use dexrig_ipc_schema::{
    flags, open_depth_event, open_depth_service, open_truth_service, DepthService, EventService,
    FrameHeader, ServiceNames, TruthMessage, LIMITS,
};

use crate::clock::{monotonic_ns, realtime_offset_ns};
use crate::source::{FrameMeta, Source, SourceError, SourceInfo};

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

/// The iceoryx2 side of one camera: the node, its depth and event services and the ports the
/// loop publishes through. Fields drop in declaration order: the ports first, then the
/// services, then the node.
struct Ports {
    /// Publishes the slot's ground truth (with [`CaptureOptions::publish_truth`]).
    truth: Option<Publisher<ipc::Service, TruthMessage, ()>>,
    /// Wakes the subscribers after each frame.
    notifier: Notifier<ipc::Service>,
    /// Publishes the frames: a [`FrameHeader`], then `slice_len` depth values.
    publisher: Publisher<ipc::Service, [u16], FrameHeader>,
    /// The event service, open as long as its notifier.
    _event: EventService,
    /// The depth service, open as long as its publisher.
    _service: DepthService,
    /// The node the services belong to.
    _node: Node<ipc::Service>,
    /// The depth service's name (`[<rig>/]dexrig/cam/<serial>/depth`).
    name: String,
    /// Depth values per frame (width × height).
    slice_len: usize,
}

impl Ports {
    /// Creates the node (after cleaning up the resources of crashed processes), opens the
    /// camera's depth and event services of rig `opts.rig` and, with `opts.publish_truth`,
    /// the truth service, and creates their ports for frames of `info`'s size.
    ///
    /// # Errors
    /// Shared-memory setup failures, and a frame of more than `LIMITS.max_slice_len` pixels
    /// ([`SourceError::Buffer`]); each names the camera or service.
    fn open(info: &SourceInfo, opts: &CaptureOptions) -> Result<Self, CaptureError> {
        let serial = &info.serial;
        let node = dexrig_ipc_schema::create_node("create node", SignalHandlingMode::Disabled)
            .map_err(|source| CaptureError::Iceoryx {
                serial: serial.clone(),
                source,
            })?;
        // Stale shared-memory resources of crashed processes.
        let _ = node.try_cleanup_dead_nodes();
        let name = ServiceNames::new(&opts.rig).depth(serial);
        let service = open_depth_service(&node, &name)?;
        let event = open_depth_event(&node, &name)?;
        let n = info.width as usize * info.height as usize;
        if n > LIMITS.max_slice_len {
            return Err(SourceError::Buffer {
                serial: serial.clone(),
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
            .map_err(iox_err(serial, "create publisher"))?;
        let notifier = event
            .notifier_builder()
            .create()
            .map_err(iox_err(serial, "create notifier"))?;
        let truth = if opts.publish_truth {
            let t = open_truth_service(&node, &ServiceNames::new(&opts.rig).truth())?;
            Some(
                t.publisher_builder()
                    .create()
                    .map_err(iox_err(serial, "create truth publisher"))?,
            )
        } else {
            None
        };
        Ok(Self {
            truth,
            notifier,
            publisher,
            _event: event,
            _service: service,
            _node: node,
            name,
            slice_len: n,
        })
    }
}

/// The capture loop's state from slot to slot.
struct LoopState {
    /// What the loop did so far.
    counters: Counters,
    /// Slot length (ns): one frame period.
    period_ns: u64,
    /// The current slot, counted on the shared slot clock.
    slot: u64,
    /// The slot the source counts from: it is asked for slot `slot - base`.
    base: u64,
    /// A slot was skipped or a frame lost since the last frame published: the next one
    /// carries the gap flag.
    gap: bool,
    /// The device frame counter of the last frame (device-paced sources).
    last_counter: Option<u64>,
    /// When the counters were last logged.
    last_log: Instant,
    /// The next frame's header (its per-frame fields are filled in for each frame).
    header: FrameHeader,
}

impl LoopState {
    /// The state before the first slot: the first slot due after now on the slot clock of
    /// `opts.epoch_ns` (CLOCK_MONOTONIC ns), for a source delivering `info`.
    fn new(info: &SourceInfo, opts: &CaptureOptions) -> Self {
        let period_ns = (1e9 / info.fps.max(0.1)).round() as u64;
        // The first slot due after now, on the shared slot clock.
        let mut slot: u64 = monotonic_ns().saturating_sub(opts.epoch_ns) / period_ns + 1;
        if monotonic_ns() < opts.epoch_ns {
            slot = 0;
        }
        // The slot the source sees: counted from the epoch when one was given (so processes
        // sharing it render, or read, the same frame in the same slot), else from this start.
        let base = if opts.epoch_ns == 0 { slot } else { 0 };
        let last_log = Instant::now();
        let mut header = FrameHeader::new(&info.serial, opts.camera_index, info.width, info.height);
        header.depth_unit_m = info.depth_unit_m;
        Self {
            counters: Counters::default(),
            period_ns,
            slot,
            base,
            gap: false,
            last_counter: None,
            last_log,
            header,
        }
    }

    /// The current slot's due time (CLOCK_MONOTONIC ns, on the slot clock of `epoch_ns`),
    /// once it has come. A slot-paced source (not `device_paced`) sleeps until then, unless
    /// `stop` is set; slots whose time has passed by more than a period are skipped and
    /// counted as late (never slow the clock). `None`: slots were skipped or the sleep was
    /// stopped, and the loop looks again.
    fn due(&mut self, epoch_ns: u64, device_paced: bool, stop: &AtomicBool) -> Option<u64> {
        // The slot's due time on the shared slot clock (device-paced sources: the frame
        // arrives when the device sends it).
        let due = epoch_ns + self.slot * self.period_ns;
        if !device_paced {
            // Skip slots whose time has passed (never slow the clock).
            let now = monotonic_ns();
            if now > due + self.period_ns {
                let behind = (now - due) / self.period_ns;
                self.counters.late += behind;
                self.slot += behind;
                self.gap = true;
                return None;
            }
            if now < due
                && !crate::clock::sleep_unless_stopped(Duration::from_nanos(due - now), stop)
            {
                return None;
            }
        }
        Some(due)
    }

    /// Publishes the current slot's frame from `source` (delivering `info`) into a loan of
    /// `ports`, with the slot's truth first, and notifies the subscribers; `due` is the
    /// slot's due time (CLOCK_MONOTONIC ns). A failed loan or send is counted as dropped.
    /// `Ok(false)`: the recording ended.
    ///
    /// # Errors
    /// A source failure (the source is stopped first).
    fn publish(
        &mut self,
        source: &mut dyn Source,
        ports: &Ports,
        info: &SourceInfo,
        device_paced: bool,
        due: u64,
    ) -> Result<bool, CaptureError> {
        let serial = &info.serial;
        let slot = self.slot - self.base;
        match ports.publisher.loan_slice(ports.slice_len) {
            Ok(mut sample) => {
                let meta = match source.next_frame(slot, sample.payload_mut()) {
                    Ok(m) => m,
                    Err(SourceError::End { .. }) => {
                        tracing::info!(camera = %serial, slot, "end of the recording");
                        return Ok(false);
                    }
                    Err(e) => {
                        source.stop();
                        return Err(e.into());
                    }
                };
                self.stamp(&meta, info, device_paced, due);
                *sample.user_header_mut() = self.header;
                // The truth of the slot goes out before its frame: a daemon that has the
                // frame then has its truth too (sent after, it could miss the set it
                // belongs to on a loaded machine, and that set would go unscored).
                if let (Some(tp), Some(t)) = (&ports.truth, source.truth(slot)) {
                    send_truth(tp, t, serial);
                }
                match sample.send() {
                    Ok(_) => {
                        self.counters.published += 1;
                        self.gap = false;
                        if let Err(e) = ports.notifier.notify() {
                            tracing::warn!(camera = %serial, error = ?e, "event not notified");
                        }
                    }
                    Err(e) => {
                        self.counters.dropped += 1;
                        self.gap = true;
                        tracing::warn!(camera = %serial, error = ?e, "frame not sent");
                    }
                }
            }
            Err(e) => {
                self.counters.dropped += 1;
                self.gap = true;
                tracing::warn!(camera = %serial, error = ?e, "no loan for a frame");
            }
        }
        Ok(true)
    }

    /// Fills the per-frame fields of the header from the frame's `meta` (of a source
    /// delivering `info`; `due`: the slot's due time, CLOCK_MONOTONIC ns), first counting
    /// the frames a device-paced source lost (jumps of its frame counter).
    fn stamp(&mut self, meta: &FrameMeta, info: &SourceInfo, device_paced: bool, due: u64) {
        if device_paced {
            let lost = frames_lost(self.last_counter, meta.device_frame_counter);
            if lost > 0 {
                self.counters.lost += lost;
                self.gap = true;
            }
            self.last_counter = Some(meta.device_frame_counter);
        }
        let header = &mut self.header;
        header.sequence = self.counters.published;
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
            | if self.gap { flags::GAP_BEFORE } else { 0 };
    }

    /// Logs the counters of camera `serial` (service `name`) once `log_every` has passed
    /// since the last time.
    fn log_counters(&mut self, serial: &str, name: &str, log_every: Duration) {
        if self.last_log.elapsed() >= log_every {
            tracing::info!(
                camera = %serial,
                published = self.counters.published,
                late = self.counters.late,
                dropped = self.counters.dropped,
                lost = self.counters.lost,
                service = %name,
                "counters"
            );
            self.last_log = Instant::now();
        }
    }
}

/// Publishes the truth `t` of camera `serial`'s slot through `tp`; a failed loan or send is
/// only logged.
fn send_truth(tp: &Publisher<ipc::Service, TruthMessage, ()>, t: TruthMessage, serial: &str) {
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
    let ports = Ports::open(&info, opts)?;
    source.start()?;
    let device_paced = source.device_paced();
    let mut state = LoopState::new(&info, opts);
    tracing::info!(
        camera = %info.serial,
        service = %ports.name,
        width = info.width,
        height = info.height,
        fps = info.fps,
        device_paced,
        "publishing"
    );
    while !stop.load(Ordering::Relaxed)
        && opts.max_frames.is_none_or(|m| state.counters.published < m)
    {
        let Some(due) = state.due(opts.epoch_ns, device_paced, stop) else {
            continue;
        };
        if !state.publish(source, &ports, &info, device_paced, due)? {
            break;
        }
        state.slot += 1;
        state.log_counters(&info.serial, &ports.name, opts.log_every);
    }
    source.stop();
    Ok(state.counters)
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
