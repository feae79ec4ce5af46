//! The tracker thread: takes the newest frame set from the [`Mailbox`] (never a backlog),
//! fuses it, fits hand and objects warm-started from the last frame, publishes the poses on
//! `dexrig/fit/poses`, scores them against truth when a simulated source publishes it, and
//! queues the recording's messages for the logger.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Condvar, Mutex};

use iceoryx2::prelude::*;

use dexrig_ipc_schema::clock::Clock;
use dexrig_ipc_schema::{
    open_pose_service, open_truth_service, PoseMessage, ServiceNames, TruthMessage,
};

use dexrig_track::config::Resolved;
use dexrig_track::fusion::Fusion;
pub use dexrig_track::set::{Frame, PipelineFlags, Set};
use dexrig_track::tracker::{
    Models, TrackInput, TrackOutput, Tracker, TrackerError, TrackerSetup, WorkerMode,
};

use dexrig_recording::logger::LogSender;
use dexrig_track::stats::RunStats;

/// One-slot mailbox between ingest and the tracker: a new set replaces an untaken one.
#[derive(Default)]
pub struct Mailbox {
    slot: Mutex<Option<Set>>,
    cv: Condvar,
}

impl Mailbox {
    /// Whether no set is waiting.
    pub fn is_empty(&self) -> bool {
        match self.slot.lock() {
            Ok(g) => g.is_none(),
            Err(p) => p.into_inner().is_none(),
        }
    }

    /// Puts `set`; returns the set it replaced (dropped: the tracker was busy).
    pub fn put(&self, set: Set) -> Option<Set> {
        let old = match self.slot.lock() {
            Ok(mut g) => g.replace(set),
            Err(p) => p.into_inner().replace(set),
        };
        self.cv.notify_one();
        old
    }

    /// Takes the set, waiting up to `timeout`.
    pub fn take(&self, timeout: std::time::Duration) -> Option<Set> {
        let g = match self.slot.lock() {
            Ok(g) => g,
            Err(p) => p.into_inner(),
        };
        let mut g = match self.cv.wait_timeout_while(g, timeout, |s| s.is_none()) {
            Ok((g, _)) => g,
            Err(p) => p.into_inner().0,
        };
        g.take()
    }
}

/// Why the tracker thread stopped.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// Its pose publisher or truth subscriber (iceoryx2's error is the source).
    #[error(transparent)]
    Ipc(#[from] dexrig_ipc_schema::IpcError),
    /// Building the tracker (models, threads).
    #[error(transparent)]
    Tracker(#[from] TrackerError),
}

/// What the tracker thread is given: where sets come from, where results go, and its clock.
pub struct TrackerIo<'a> {
    /// Assembled frame sets.
    pub mailbox: &'a Mailbox,
    /// Counters and latencies, shared with the ingest thread.
    pub stats: &'a Mutex<RunStats>,
    /// The recording's queue, if recording.
    pub log: Option<LogSender>,
    /// Set to stop.
    pub stop: &'a AtomicBool,
    /// Where consumed depth buffers go back for reuse.
    pub pool: &'a crossbeam_channel::Sender<Vec<u16>>,
    /// Back-projection, crop and downsampling.
    pub fusion: &'a Fusion,
    /// Sent once the models are built.
    pub ready: &'a crossbeam_channel::Sender<()>,
    /// Every time the tracker reads (stage stamps, timings, the recording's wall time): the
    /// system clock in the daemon.
    pub clock: std::sync::Arc<dyn Clock>,
}

/// Where the tracker thread's truth comes from and where its poses go: iceoryx2 services in
/// the daemon ([`run`]); anything else in a test ([`run_with`]).
pub trait TrackerLinks {
    /// Appends the truth messages received since the last call (simulated sources, only with
    /// `--init-from-truth`).
    fn truth(&mut self, out: &mut Vec<TruthMessage>);
    /// Publishes one set's poses.
    fn publish(&mut self, msg: PoseMessage);
}

/// The daemon's links: the pose service's publisher and, with `--init-from-truth`, a
/// subscriber to the truth service.
struct ShmLinks {
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, PoseMessage, ()>,
    truth: Option<iceoryx2::port::subscriber::Subscriber<ipc::Service, TruthMessage, ()>>,
    poses_name: String,
}

impl TrackerLinks for ShmLinks {
    fn truth(&mut self, out: &mut Vec<TruthMessage>) {
        while let Some(Ok(Some(s))) = self.truth.as_ref().map(|t| t.receive()) {
            out.push(*s.payload());
        }
    }

    fn publish(&mut self, msg: PoseMessage) {
        match self.publisher.loan_uninit() {
            Ok(s) => {
                if let Err(e) = s.write_payload(msg).send() {
                    tracing::warn!("poses not sent on {}: {e:?}", self.poses_name);
                }
            }
            Err(e) => tracing::warn!("poses not loaned on {}: {e:?}", self.poses_name),
        }
    }
}

/// Runs the tracker thread until `stop`; returns when it is set and the mailbox is empty.
/// Creates the pose publisher (and, with `--init-from-truth` or `--record-truth`, the truth
/// subscriber) on
/// iceoryx2, then [`run_with`].
///
/// # Errors
/// Creating the services, or [`run_with`]'s.
pub fn run(cfg: &Resolved, flags: PipelineFlags, io: TrackerIo<'_>) -> Result<(), PipelineError> {
    let names = ServiceNames::new(&cfg.rig);
    let node = dexrig_ipc_schema::create_node("create tracker node", SignalHandlingMode::Disabled)?;
    let pose_service = open_pose_service(&node, &names.poses())?;
    let publisher = pose_service
        .publisher_builder()
        .create()
        .map_err(dexrig_ipc_schema::iox(format!(
            "create publisher on {}",
            names.poses()
        )))?;
    // Truth enters the daemon only with --init-from-truth (fitted from) or --record-truth
    // (recorded and scored, never fitted from): without them, nothing subscribes.
    let truth = if flags.takes_truth() {
        let t = open_truth_service(&node, &names.truth())?;
        Some(
            t.subscriber_builder()
                .create()
                .map_err(dexrig_ipc_schema::iox(format!(
                    "subscribe to {}",
                    names.truth()
                )))?,
        )
    } else {
        None
    };
    let mut links = ShmLinks {
        publisher,
        truth,
        poses_name: names.poses(),
    };
    Ok(run_with(cfg, flags, io, &mut links)?)
}

/// The tracker thread's loop, with its truth and pose links given: no IPC of its own, so it
/// runs in a test as in the daemon.
///
/// The models (object BVHs and distance grids) are built first, each build timed and logged;
/// then `ready` is sent, so the daemon says READY only once the tracker can fit the first
/// set. Each set's work (point budget, LM pass cap) comes from the control loop of
/// [`dexrig_track::budget`], which measures each set's cost on `io.clock`.
///
/// # Errors
/// Setting up the models.
pub fn run_with(
    cfg: &Resolved,
    flags: PipelineFlags,
    io: TrackerIo<'_>,
    links: &mut dyn TrackerLinks,
) -> Result<(), TrackerError> {
    let TrackerIo {
        mailbox,
        stats,
        log,
        stop,
        pool,
        fusion,
        ready,
        clock,
    } = io;
    // Models, before READY: a set must never wait (and be dropped) for a grid build.
    let models = Models::build(cfg, clock.as_ref())?;
    let mut tracker = Tracker::new(TrackerSetup {
        cfg,
        flags,
        models: &models,
        fusion,
        stats,
        clock,
        worker: WorkerMode::Thread,
        record: log.is_some(),
    })?;
    let _ = ready.send(());
    let mut out = TrackOutput::default();
    let mut truth_in: Vec<TruthMessage> = Vec::new();
    while !stop.load(Ordering::Relaxed) {
        let Some(set) = mailbox.take(std::time::Duration::from_millis(100)) else {
            continue;
        };
        truth_in.clear();
        links.truth(&mut truth_in);
        tracker.process(
            &TrackInput {
                set: &set,
                truth: &truth_in,
                replayed: None,
            },
            &mut out,
        );
        links.publish(out.pose);
        tracker.postprocess(&set, &mut out);
        if let Some(log) = &log {
            for item in out.log.drain(..) {
                log.send(item);
            }
        }
        // Buffers back to ingest.
        for a in set.frames.into_iter().flatten() {
            let _ = pool.try_send(a.frame.depth);
        }
    }
    tracker.stop();
    Ok(())
}
