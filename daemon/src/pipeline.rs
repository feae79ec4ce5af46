//! The tracker thread: takes the newest frame set from the [`Mailbox`] (never a backlog),
//! fuses it, fits hand and objects warm-started from the last frame, publishes the poses on
//! `dexrig/fit/poses`, scores them against truth when a simulated source publishes it, and
//! queues the recording's messages for the logger.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Condvar, Mutex};

use iceoryx2::prelude::*;

use dexrig_fit::grid::SdfGrid;
use dexrig_fit::hand::HandPose;
use dexrig_fit::joint::{
    solve_joint, HandHistory, HandState, JointOptions, JointTracker, ModelFit, ObjectState,
};
use dexrig_fit::math::{Pose, Vec3};
use dexrig_fit::sdf::MeshSdf;
use dexrig_ipc_schema::clock::Clock;
use dexrig_ipc_schema::recording as rec;
use dexrig_ipc_schema::{
    open_pose_service, open_truth_service, FitQuality, FrameHeader, PoseMessage, ServiceNames,
    TruthMessage, HAND_LOST, HAND_SEARCHING, HAND_TRACKING, MAX_POSE_OBJECTS, SCHEMA_MAGIC,
    SCHEMA_VERSION,
};

use crate::assembler::FrameSet;
use crate::budget::Budget;
use crate::config::Resolved;
use crate::foxglove_msgs as fg;
use crate::fusion::{Fusion, FusionOptions};
use crate::hand_shape::{shape_accepted, Done, FindResult, Job, ShapeProgress};

/// The fusion settings of a configuration.
pub fn fusion_for(cfg: &Resolved) -> Fusion {
    Fusion::new(
        &cfg.cameras,
        cfg.table,
        FusionOptions {
            min: Vec3::from(cfg.workspace.min),
            max: Vec3::from(cfg.workspace.max),
            min_depth_m: cfg.workspace.min_depth_m,
            max_depth_m: cfg.workspace.max_depth_m,
            pixel_stride: cfg.workspace.pixel_stride,
            budget: cfg.budget.max_points,
            voxel_m: cfg.solver.voxel_m,
            edge_step_m: cfg.workspace.edge_step_m,
        },
    )
}
use crate::logger::{LogItem, LogSender, Payload};
use crate::stats::RunStats;

/// A received frame: its header and a copy of its depth.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// The header as received.
    pub header: FrameHeader,
    /// Depth values (row-major, `header.stride_px` per row).
    pub depth: Vec<u16>,
    /// Its back-projected points inside the crop box (m, table frame).
    pub points: Vec<Vec3>,
}

/// A frame set of received frames.
pub type Set = FrameSet<Frame>;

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

/// Pipeline options from the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PipelineFlags {
    /// Start (and re-start after loss) hand and objects from the truth service.
    pub init_from_truth: bool,
}

/// A model whose checked surface points are seen through more often than this share is
/// contradicted by free space (see [`dexrig_fit::freespace`]). Measured on the sim: the true
/// hand 4–7 % (silhouette pixels), the default hand posed where the WebXR hand is 24–33 %
/// (model mismatch), the true hand 5 cm off 55–63 %.
const FREE_SPACE_SHARE: f64 = 0.45;
/// Points of the cloud the hand search gets (world frame), whatever the tracker's budget.
const ACQUIRE_POINTS: usize = 3000;
/// A refine of a found hand whose inlier share falls this far below the search's is
/// refused and the hand searched for again. In the sim a right refine gains share (81 % →
/// 91–97 %); one that followed a hand 10 cm away into a wrong pose fell from 89 % to 68–71 %.
const REFINE_SHARE_DROP: f64 = 0.15;
/// Fresh searches a new track is checked against (`acquire::check_hand`), this many sets
/// apart, counted from the result of the last.
const CHECKS: u32 = 2;
const CHECK_EVERY_SETS: u64 = 10;
/// A search replaces the tracked hand when its score is this much lower (better) and its
/// keypoints lie `CHECK_GAP_M` (m) or more from the track's on average. Measured: in-process
/// (`fit/examples/acquire_scales.rs --check-after 20`, 36 tracks) the three switches this
/// allowed each took a better hand (23 → 13, 21 → 9, 22 → 14 mm MPJPE) and none a worse one;
/// in the daemon (`bench accuracy --hand-scale 0.9`) the tracks started palm-for-back were
/// replaced by searches 62–72 mm away scoring 0.06–0.35 better.
const CHECK_MARGIN: f64 = 0.02;
const CHECK_GAP_M: f64 = 0.02;

const HAND_COLOR: [f64; 4] = [0.95, 0.75, 0.6, 0.8];
const OBJECT_COLOR: [f64; 4] = [0.3, 0.6, 0.95, 0.8];

/// Wrist to the middle fingertip at rest (m): the model's own length, for acquisition.
fn hand_length(model: &dexrig_fit::hand::HandModel) -> f64 {
    let shaped = model.shaped(&[0.0; 10]);
    let kp = model.pose(&shaped, &HandPose::default()).keypoints(model);
    (kp[12] - kp[0]).norm().clamp(0.12, 0.26)
}

fn quality(m: &ModelFit, lost: bool, confidence: f64) -> FitQuality {
    FitQuality {
        inliers: u32::try_from(m.inliers).unwrap_or(u32::MAX),
        lost: u32::from(lost),
        rms_m: m.rms_m,
        confidence,
    }
}

fn xyzw_t(p: &Pose) -> [f64; 7] {
    let q = p.rotation.coords;
    let t = p.translation.vector;
    [q.x, q.y, q.z, q.w, t.x, t.y, t.z]
}

fn from_xyzw_t(a: &[f64; 7]) -> Option<Pose> {
    let q = nalgebra::Quaternion::new(a[3], a[0], a[1], a[2]);
    if !(q.norm().is_finite() && q.norm() > 1e-9) {
        return None;
    }
    Some(Pose::from_parts(
        nalgebra::Translation3::new(a[4], a[5], a[6]),
        nalgebra::UnitQuaternion::from_quaternion(q),
    ))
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
/// Creates the pose publisher (and, with `--init-from-truth`, the truth subscriber) on
/// iceoryx2, then [`run_with`].
///
/// # Errors
/// Creating the services, or [`run_with`]'s.
pub fn run(cfg: &Resolved, flags: PipelineFlags, io: TrackerIo<'_>) -> anyhow::Result<()> {
    let names = ServiceNames::new(&cfg.rig);
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| anyhow::anyhow!("create tracker node: {e:?}"))?;
    let pose_service = open_pose_service(&node, &names.poses())?;
    let publisher = pose_service
        .publisher_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("create publisher on {}: {e:?}", names.poses()))?;
    // Truth enters the daemon only with --init-from-truth: without it, nothing subscribes.
    let truth = if flags.init_from_truth {
        let t = open_truth_service(&node, &names.truth())?;
        Some(
            t.subscriber_builder()
                .create()
                .map_err(|e| anyhow::anyhow!("subscribe to {}: {e:?}", names.truth()))?,
        )
    } else {
        None
    };
    let mut links = ShmLinks {
        publisher,
        truth,
        poses_name: names.poses(),
    };
    run_with(cfg, flags, io, &mut links)
}

/// The tracker thread's loop, with its truth and pose links given: no IPC of its own, so it
/// runs in a test as in the daemon.
///
/// The models (object BVHs and distance grids) are built first, each build timed and logged;
/// then `ready` is sent, so the daemon says READY only once the tracker can fit the first
/// set. Each set's work (point budget, LM pass cap) comes from the control loop of
/// [`crate::budget`], which measures each set's cost on `io.clock`.
///
/// # Errors
/// Setting up the models.
#[allow(clippy::too_many_lines, clippy::needless_range_loop)]
pub fn run_with(
    cfg: &Resolved,
    flags: PipelineFlags,
    io: TrackerIo<'_>,
    links: &mut dyn TrackerLinks,
) -> anyhow::Result<()> {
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
    let mut sdfs: Vec<MeshSdf> = Vec::with_capacity(cfg.objects.len());
    let mut grids: Vec<SdfGrid> = Vec::with_capacity(cfg.objects.len());
    for o in &cfg.objects {
        let t0 = clock.monotonic_ns();
        let sdf = MeshSdf::new(&o.mesh, &o.name)?;
        let t1 = clock.monotonic_ns();
        let grid = SdfGrid::new(&sdf, &o.name, 0.002, 0.02)?;
        tracing::info!(
            "model {}: {} triangles; BVH built in {:.0} ms, distance grid in {:.0} ms",
            o.name,
            o.mesh.faces().len(),
            t1.saturating_sub(t0) as f64 * 1e-6,
            clock.ms_since(t1)
        );
        sdfs.push(sdf);
        grids.push(grid);
    }
    // The hand too: the tracker takes this state (posed at its start) when it is built.
    let mut hand_built = {
        let t0 = clock.monotonic_ns();
        let hs =
            HandState::with_shape(cfg.hand.model.clone(), &cfg.hand.shape, HandPose::default())?;
        tracing::info!(
            "model hand: {} triangles; shaped, posed and BVH built in {:.0} ms",
            hs.model.faces.len(),
            clock.ms_since(t0)
        );
        Some(hs)
    };
    let mut opts = JointOptions::default();
    opts.weights.prior = cfg.solver.prior;
    let loss = dexrig_fit::joint::LossThresholds {
        min_inliers: cfg.solver.min_inliers,
        max_rms_m: cfg.solver.max_rms_mm * 1e-3,
        rise: cfg.solver.loss_rise,
        collapse: cfg.solver.loss_collapse,
        sustain: cfg.solver.loss_sustain,
    };
    // Objects' running fit statistics while they are tracked without the hand (the tracker
    // takes them over when it is built, and hands them back when the hand is lost).
    let mut object_health = vec![dexrig_fit::joint::ModelHealth::default(); cfg.objects.len()];
    let mut object_poses: Vec<Option<Pose>> = cfg.objects.iter().map(|o| o.initial).collect();
    let mut hand_init: Option<HandPose> =
        cfg.hand.initial_params.map(|p| HandPose::from_params(&p));
    let mut tracker: Option<JointTracker<'_>> = None;
    let mut lost_run_hand = 0u32;
    let mut lost_run_obj = vec![0u32; cfg.objects.len()];
    let mut free_run_hand = 0u32;
    let mut free_run_obj = vec![0u32; cfg.objects.len()];
    // About 400 surface points per object (object frame) for the free-space test, and a
    // reused buffer for them in the world frame.
    let free_samples: Vec<Vec<Vec3>> = cfg
        .objects
        .iter()
        .map(|o| {
            let v = o.mesh.vertices();
            v.iter().step_by((v.len() / 400).max(1)).copied().collect()
        })
        .collect();
    let mut free_world: Vec<Vec3> = Vec::with_capacity(512);
    let threads = rayon::ThreadPoolBuilder::new()
        .num_threads(if cfg.solver.threads == 0 {
            std::thread::available_parallelism().map_or(1, std::num::NonZero::get)
        } else {
            cfg.solver.threads
        })
        .build()?;
    let mut truths: std::collections::BTreeMap<u64, TruthMessage> = Default::default();
    let mut truth_in: Vec<TruthMessage> = Vec::new();
    let mut cloud: Vec<Vec3> = Vec::new();
    let serials: Vec<String> = cfg.cameras.iter().map(|c| c.serial.clone()).collect();
    let mut last_static_log = 0u64;
    let offset = clock.realtime_offset_ns();
    let unix = |mono: u64| (mono as i128 + i128::from(offset)).max(0) as u64;
    let mut budget = Budget::new(cfg.budget);
    if let Ok(mut st) = stats.lock() {
        st.budget_now = budget.work();
    }
    let mut last_waiting_log: Option<u64> = None;
    // Hand acquisition from depth alone, off the critical path: a worker thread takes the
    // unexplained points of the newest set when it is idle; objects keep being tracked at the
    // full rate meanwhile.
    let acquire = !flags.init_from_truth && cfg.hand.initial_params.is_none();
    // The subject's shape: estimated once from tracked sets (in the same worker), then frozen.
    let estimate_shape = cfg.hand.estimate_shape;
    let mut shape = ShapeProgress::new(&cfg.hand);
    let (acq_tx, acq_rx) = crossbeam_channel::bounded::<Job>(1);
    let (res_tx, res_rx) = crossbeam_channel::bounded::<Done>(1);
    // A found hand waiting to be refined on a newer set (search results are sets old).
    let mut to_refine: Option<HandPose> = None;
    let mut refines = 0u32;
    // The search's inlier share for the hand now being refined.
    let mut found_share = 0.0f64;
    // The global scale of the shape it was found at.
    let mut found_scale = 1.0f64;
    // Checks of a new track against a fresh search still to run, and the set of the next.
    let mut checks_left = 0u32;
    let mut next_check = 0u64;
    let mut acq_busy = false;
    let _worker = if acquire || estimate_shape {
        let mut hs =
            HandState::with_shape(cfg.hand.model.clone(), &cfg.hand.shape, HandPose::default())?;
        let table = cfg.table;
        let worker_clock = std::sync::Arc::clone(&clock);
        let aopts = dexrig_fit::acquire::AcquireOptions {
            workspace_min: Vec3::from(cfg.workspace.min),
            workspace_max: Vec3::from(cfg.workspace.max),
            hand_length_m: hand_length(&cfg.hand.model),
            ..Default::default()
        };
        Some(
            std::thread::Builder::new()
                .name("hand-acquire".into())
                .spawn(move || {
                    while let Ok(job) = acq_rx.recv() {
                        let t0 = worker_clock.monotonic_ns();
                        let ms = || worker_clock.ms_since(t0);
                        let done = match job {
                            Job::Find {
                                seq,
                                points,
                                explained,
                                refine,
                                base,
                                sizes,
                            } => {
                                let r = match refine {
                                    Some(pose) => dexrig_fit::acquire::refine_hand(
                                        &mut hs, &points, &explained, pose, &aopts,
                                    )
                                    .map(|a| (a, true, hs.shape().scale)),
                                    None => {
                                        hs.set_shape(&base);
                                        dexrig_fit::acquire::acquire_sized(
                                            &mut hs, &points, &table, &explained, &aopts, &sizes,
                                        )
                                        .map(|(a, scale)| (a, false, scale))
                                    }
                                };
                                Done::Find(seq, ms(), r)
                            }
                            Job::Check {
                                seq,
                                points,
                                explained,
                                tracked,
                            } => {
                                let r = dexrig_fit::acquire::check_hand(
                                    &mut hs, &points, &table, &explained, tracked, &aopts,
                                );
                                Done::Check(seq, ms(), r)
                            }
                            Job::Shape { sets, start } => {
                                let r = dexrig_fit::calibrate::estimate_shape(
                                    &hs.model,
                                    &start,
                                    &sets,
                                    &dexrig_fit::calibrate::ShapeOptions::default(),
                                );
                                if let Ok(e) = &r {
                                    if shape_accepted(e) {
                                        // Later searches use the subject's shape too.
                                        hs.set_shape(&e.shape);
                                    }
                                }
                                Done::Shape(ms(), r.map_err(|e| e.to_string()))
                            }
                        };
                        if res_tx.send(done).is_err() {
                            break;
                        }
                    }
                })?,
        )
    } else {
        None
    };
    if let Ok(mut st) = stats.lock() {
        st.init = if flags.init_from_truth {
            "truth"
        } else {
            "none"
        };
        st.hand_state = "searching";
        st.hand_shape = shape.report().clone();
    }
    let _ = ready.send(());

    while !stop.load(Ordering::Relaxed) {
        let Some(set) = mailbox.take(std::time::Duration::from_millis(100)) else {
            continue;
        };
        let t_start = clock.monotonic_ns();
        let work = budget.work();
        // Truth (simulated sources).
        truth_in.clear();
        links.truth(&mut truth_in);
        for t in &truth_in {
            if t.magic == SCHEMA_MAGIC && t.version == SCHEMA_VERSION {
                truths.insert(t.frame_slot, *t);
            }
        }
        while truths.len() > 256 {
            truths.pop_first();
        }
        let slot = set
            .frames
            .iter()
            .flatten()
            .map(|f| f.frame.header.device_frame_counter)
            .next()
            .unwrap_or(0);
        let truth = truths.get(&slot).copied();
        // Fuse: the ingest thread already back-projected and cropped each frame.
        let parts: Vec<&[Vec3]> = set
            .frames
            .iter()
            .flatten()
            .map(|a| a.frame.points.as_slice())
            .collect();
        let fstats = fusion.combine_to(&parts, work.points, &mut cloud);
        let t_fused = clock.monotonic_ns();

        // Initialise from truth where asked.
        if flags.init_from_truth {
            if let Some(t) = truth.or_else(|| truths.values().next_back().copied()) {
                if tracker.is_none() && hand_init.is_none() {
                    hand_init = Some(HandPose::from_params(&t.hand_params));
                }
                for (k, p) in object_poses.iter_mut().enumerate() {
                    if p.is_none() && k < usize::from(t.object_count) {
                        *p = from_xyzw_t(&t.object_poses[k]);
                    }
                }
            }
        }
        // The automatic table initialiser for objects still without a pose.
        let hand_sdf = tracker.as_ref().map(|t| t.hand.sdf());
        let mut reinit = 0;
        if object_poses.iter().any(Option::is_none) {
            let near_hand =
                |p: &Vec3| hand_sdf.is_some_and(|s| s.closest_within(p, 0.03).is_some());
            let mut clusters = crate::init::table_clusters(&cloud, &cfg.table, &near_hand, 60);
            crate::init::drop_boundary_clusters(
                &mut clusters,
                &cfg.table,
                &Vec3::from(cfg.workspace.min),
                &Vec3::from(cfg.workspace.max),
                0.04,
            );
            let mut taken = vec![false; clusters.len()];
            for (k, p) in object_poses.iter_mut().enumerate() {
                if p.is_none() {
                    if let Some((ci, pose)) =
                        crate::init::best_cluster(&sdfs[k], &cfg.table, &clusters, &taken)
                    {
                        taken[ci] = true;
                        *p = Some(pose);
                        reinit += 1;
                    }
                }
            }
        }
        // Hand acquisition: collect a result, or hand the worker this set's unexplained points.
        let mut acquired_now = false;
        let mut found: Option<(u64, f64, FindResult)> = None;
        match res_rx.try_recv() {
            Ok(Done::Find(seq, ms, r)) => {
                acq_busy = false;
                found = Some((seq, ms, r));
            }
            Ok(Done::Check(seq, ms, r)) => {
                acq_busy = false;
                checks_left = checks_left.saturating_sub(1);
                next_check = set.sequence + CHECK_EVERY_SETS;
                match r {
                    Ok(c) if tracker.is_some()
                        && c.found.score + CHECK_MARGIN < c.tracked_score
                        && c.keypoint_gap_m > CHECK_GAP_M =>
                    {
                        // A search on a later view explains the points better than the
                        // track does: the acquisition was wrong. Start again from the
                        // search's pose (refined on a newer set, as any found hand).
                        tracing::info!(
                            "set {seq}: a search scores {:.3} against the tracked hand's {:.3}, {:.0} mm apart ({ms:.0} ms): re-acquiring from it",
                            c.found.score,
                            c.tracked_score,
                            c.keypoint_gap_m * 1e3
                        );
                        if let Some(t) = tracker.take() {
                            object_health.clone_from(&t.object_health);
                            hand_built = Some(t.hand);
                        }
                        hand_init = None;
                        to_refine = Some(c.found.pose);
                        found_share = c.found.inlier_share;
                        refines = 0;
                        shape.discard_sets();
                        if let Ok(mut st) = stats.lock() {
                            st.hand_switches += 1;
                        }
                    }
                    Ok(c) => tracing::debug!(
                        "set {seq}: hand check kept the track ({:.3} against a search's {:.3}, {:.0} mm apart, {ms:.0} ms)",
                        c.tracked_score,
                        c.found.score,
                        c.keypoint_gap_m * 1e3
                    ),
                    Err(e) => tracing::debug!("set {seq}: hand check found no hand ({e:?})"),
                }
            }
            Ok(Done::Shape(ms, r)) => {
                acq_busy = false;
                let hand = match tracker.as_mut() {
                    Some(t) => Some(&mut t.hand),
                    None => hand_built.as_mut(),
                };
                shape.finish(set.sequence, ms, r, hand, &cfg.hand, stats);
            }
            Err(_) => {}
        }
        if acquire && tracker.is_none() && hand_init.is_none() {
            if let Some((seq, ms, r)) = found {
                match r {
                    Ok((a, false, scale)) => {
                        tracing::info!(
                            "hand found in set {seq} in {ms:.0} ms at scale {scale:.2}: {:.0} % of the points near the hand end on it, RMS {:.1} mm, {} hypotheses; refining on set {}",
                            a.inlier_share * 100.0,
                            a.rms_m * 1e3,
                            a.hypotheses,
                            set.sequence
                        );
                        found_scale = scale;
                        to_refine = Some(a.pose);
                        found_share = a.inlier_share;
                        refines = 0;
                    }
                    Ok((a, true, _)) if a.inlier_share < found_share - REFINE_SHARE_DROP => {
                        // The refine explains the newer set much worse than the search did
                        // its own: the hand moved out of the refine's reach. Search afresh.
                        tracing::info!(
                            "refine on set {seq} kept {:.0} % of the points near the hand against the search's {:.0} %: searching again",
                            a.inlier_share * 100.0,
                            found_share * 100.0
                        );
                        refines = 0;
                        if let Ok(mut st) = stats.lock() {
                            st.hand_acquisition_failures += 1;
                        }
                    }
                    Ok((a, true, _)) if set.sequence > seq + 2 && refines < 3 => {
                        // Still sets behind: refine again on a newer set.
                        refines += 1;
                        to_refine = Some(a.pose);
                    }
                    Ok((a, true, _)) => {
                        refines = 0;
                        shape.sized(found_scale, stats);
                        tracing::info!(
                            "hand acquired: refined on set {seq} in {ms:.0} ms, {:.0} % of the points near it on it, RMS {:.1} mm",
                            a.inlier_share * 100.0,
                            a.rms_m * 1e3
                        );
                        hand_init = Some(a.pose);
                        acquired_now = true;
                    }
                    Err(e) => {
                        tracing::debug!("set {seq}: no hand acquired ({e:?}, {ms:.0} ms)");
                        if let Ok(mut st) = stats.lock() {
                            st.hand_acquisition_failures += 1;
                        }
                    }
                }
            }
            if !acq_busy && hand_init.is_none() {
                let tracked: Vec<(&MeshSdf, Pose)> = object_poses
                    .iter()
                    .enumerate()
                    .filter_map(|(k, p)| p.map(|p| (&sdfs[k], p)))
                    .collect();
                // The search gets its own cloud, at a fixed density: the tracker's budget goes
                // down to its floor on a slow machine, and at 1,500 points a set one search in
                // six picked a wrong hand in the sim (fit/examples/acquire_scales.rs).
                let dense = fusion.combine_fixed(&parts, ACQUIRE_POINTS);
                tracing::debug!(
                    "set {}: hand search on {} cameras, {} points",
                    set.sequence,
                    set.present.count_ones(),
                    parts.iter().map(|p| p.len()).sum::<usize>()
                );
                let job = Job::Find {
                    seq: set.sequence,
                    explained: dexrig_fit::acquire::explained_by(&dense, &tracked, 0.012),
                    points: dense,
                    refine: to_refine.take(),
                    base: shape.report().shape,
                    sizes: shape.search_sizes(),
                };
                if acq_tx.try_send(job).is_ok() {
                    acq_busy = true;
                }
            }
        }
        if acquired_now {
            if let Ok(mut st) = stats.lock() {
                st.hand_acquisitions += 1;
            }
            checks_left = CHECKS;
            next_check = set.sequence + CHECK_EVERY_SETS;
        }
        // Build the tracker once the hand and every object have a starting pose.
        if tracker.is_none() && object_poses.iter().all(Option::is_some) {
            if let Some(h) = hand_init {
                let hs = match hand_built.take() {
                    Some(mut hs) => {
                        hs.set_shape(&shape.report().shape);
                        hs.set_pose(h);
                        hs
                    }
                    None => {
                        HandState::with_shape(cfg.hand.model.clone(), &shape.report().shape, h)?
                    }
                };
                let objs = object_poses
                    .iter()
                    .enumerate()
                    .map(|(k, p)| ObjectState {
                        sdf: &sdfs[k],
                        grid: Some(&grids[k]),
                        pose: p.unwrap_or_else(Pose::identity),
                    })
                    .collect();
                let mut t = JointTracker::new(hs, objs, opts);
                t.loss = loss;
                t.object_health.clone_from(&object_health);
                tracker = Some(t);
            }
        }
        // Why sets are not (fully) fitted yet, once every 5 s while it lasts.
        if tracker.is_none() && last_waiting_log.is_none_or(|t| clock.ms_since(t) >= 5000.0) {
            last_waiting_log = Some(clock.monotonic_ns());
            let unposed: Vec<&str> = cfg
                .objects
                .iter()
                .zip(&object_poses)
                .filter(|(_, p)| p.is_none())
                .map(|(o, _)| o.name.as_str())
                .collect();
            let hand_why = if hand_init.is_some() {
                "it starts once every object has a pose"
            } else if flags.init_from_truth {
                "no truth message received yet"
            } else {
                "searching: no arm entering the workspace fitted well yet"
            };
            tracing::info!(
                "set {}: hand not tracked yet ({hand_why}); {}",
                set.sequence,
                if unposed.is_empty() {
                    "objects tracked alone".to_owned()
                } else {
                    format!(
                        "objects without a pose yet (the table initialiser found no fitting cluster{}): {}",
                        if flags.init_from_truth { ", or no truth yet" } else { "" },
                        unposed.join(", ")
                    )
                }
            );
        }
        // Fit.
        let t_solve0 = clock.monotonic_ns();
        let (
            hand_fit,
            object_fits,
            mut hand_lost,
            mut objects_lost,
            passes,
            hand_conf,
            object_conf,
        ) = if let Some(t) = tracker.as_mut() {
            // A re-initialised object pose (after loss) replaces the tracked one.
            for (k, o) in t.objects.iter_mut().enumerate() {
                if let Some(p) = object_poses[k] {
                    o.pose = p;
                }
            }
            t.opts.max_iterations = work.passes;
            let f = threads.install(|| t.update(&cloud));
            (
                Some(f.report.hand),
                f.report.objects,
                f.hand_lost,
                f.objects_lost,
                f.report.iterations,
                f.hand_verdict.confidence,
                f.object_verdicts.iter().map(|v| v.confidence).collect(),
            )
        } else {
            // No hand yet: objects alone, warm-started from their last pose.
            let mut objs: Vec<ObjectState<'_>> = object_poses
                .iter()
                .enumerate()
                .filter_map(|(k, p)| {
                    p.map(|pose| ObjectState {
                        sdf: &sdfs[k],
                        grid: Some(&grids[k]),
                        pose,
                    })
                })
                .collect();
            let o = JointOptions {
                max_iterations: work.passes,
                ..opts
            };
            let r = threads
                .install(|| solve_joint(None, &mut objs, &cloud, &HandHistory::default(), &o));
            let mut fits = vec![ModelFit::default(); cfg.objects.len()];
            let mut lost = vec![true; cfg.objects.len()];
            let mut conf = vec![0.0; cfg.objects.len()];
            let mut it = objs.iter().zip(&r.objects);
            for k in 0..cfg.objects.len() {
                if object_poses[k].is_some() {
                    if let Some((o, f)) = it.next() {
                        let v = object_health[k].judge(f, &loss);
                        if !v.lost {
                            object_poses[k] = Some(o.pose);
                        }
                        fits[k] = *f;
                        lost[k] = v.lost;
                        conf[k] = v.confidence;
                    }
                }
            }
            (None, fits, true, lost, r.iterations, 0.0, conf)
        };
        // Free space: a model that cameras see through, set after set, is lost whatever its
        // residual says (depth measured more than 25 mm behind its surface).
        {
            let views: Vec<dexrig_fit::freespace::DepthView<'_>> = set
                .frames
                .iter()
                .enumerate()
                .filter_map(|(i, f)| {
                    let f = f.as_ref()?;
                    Some(dexrig_fit::freespace::DepthView {
                        camera: cfg.cameras.get(i)?,
                        depth: &f.frame.depth,
                        stride_px: f.frame.header.stride_px as usize,
                        unit_m: f64::from(f.frame.header.depth_unit_m),
                    })
                })
                .collect();
            let seen_through = |fs: dexrig_fit::freespace::FreeSpace| {
                fs.checked >= 40 && fs.share() > FREE_SPACE_SHARE
            };
            if let Some(t) = &tracker {
                let fs =
                    dexrig_fit::freespace::free_space(&t.hand.posed.vertices, 4, &views, 0.025);
                free_run_hand = if seen_through(fs) {
                    free_run_hand + 1
                } else {
                    0
                };
                if free_run_hand >= cfg.solver.loss_sustain && !hand_lost {
                    tracing::debug!(
                        "set {}: hand seen through ({:.0} % of {})",
                        set.sequence,
                        fs.share() * 100.0,
                        fs.checked
                    );
                    hand_lost = true;
                }
            }
            let poses_now: Vec<Option<Pose>> = match &tracker {
                Some(t) => t.objects.iter().map(|o| Some(o.pose)).collect(),
                None => object_poses.clone(),
            };
            for (k, pose) in poses_now.iter().enumerate() {
                let Some(pose) = pose else { continue };
                free_world.clear();
                free_world.extend(
                    free_samples[k]
                        .iter()
                        .map(|v| pose.transform_point(&(*v).into()).coords),
                );
                let fs = dexrig_fit::freespace::free_space(&free_world, 1, &views, 0.025);
                free_run_obj[k] = if seen_through(fs) {
                    free_run_obj[k] + 1
                } else {
                    0
                };
                if free_run_obj[k] >= cfg.solver.loss_sustain {
                    if let Some(l) = objects_lost.get_mut(k) {
                        *l = true;
                    }
                }
            }
        }
        let t_solved = clock.monotonic_ns();
        // Poses now, and loss handling: a model lost for `reinit_after` sets starts again.
        let current: Vec<Option<Pose>> = match &tracker {
            Some(t) => t.objects.iter().map(|o| Some(o.pose)).collect(),
            None => object_poses.clone(),
        };
        for k in 0..cfg.objects.len() {
            if objects_lost.get(k).copied().unwrap_or(true) && current[k].is_some() {
                lost_run_obj[k] += 1;
            } else {
                lost_run_obj[k] = 0;
            }
        }
        if tracker.is_some() && hand_lost {
            lost_run_hand += 1;
        } else {
            lost_run_hand = 0;
        }
        object_poses.clone_from(&current);
        for k in 0..cfg.objects.len() {
            if lost_run_obj[k] >= cfg.solver.reinit_after {
                lost_run_obj[k] = 0;
                // Back to the configured pose, truth, or the table initialiser.
                object_health[k].reset();
                if let Some(t) = tracker.as_mut() {
                    if let Some(h) = t.object_health.get_mut(k) {
                        h.reset();
                    }
                }
                object_poses[k] = if flags.init_from_truth {
                    None
                } else {
                    cfg.objects[k].initial
                };
                reinit += 1;
            }
        }
        if lost_run_hand >= cfg.solver.reinit_after && acquire {
            // No truth and no configured start: the hand is searched for again; objects go
            // on alone from their tracked poses.
            lost_run_hand = 0;
            if let Some(t) = tracker.take() {
                tracing::info!("set {}: hand lost; searching again", set.sequence);
                object_health.clone_from(&t.object_health);
                hand_built = Some(t.hand);
                hand_init = None;
                reinit += 1;
            }
        }
        if lost_run_hand >= cfg.solver.reinit_after {
            lost_run_hand = 0;
            if let Some(t) = tracker.as_mut() {
                let restart = if flags.init_from_truth {
                    truth.map(|t| HandPose::from_params(&t.hand_params))
                } else {
                    cfg.hand.initial_params.map(|p| HandPose::from_params(&p))
                };
                if let Some(h) = restart {
                    t.hand.set_pose(h);
                    t.hand_health.reset();
                    reinit += 1;
                }
            }
        }
        // Objects sent back for re-initialisation (None) keep the tracker's pose until they
        // are re-seeded on a later set.
        // A new track is checked against fresh searches on later sets (off the critical
        // path, as the search): a wrong acquisition fits its points well enough that no loss
        // test fires.
        if acquire && !acq_busy && checks_left > 0 && set.sequence >= next_check {
            if let Some(t) = &tracker {
                let tracked: Vec<(&MeshSdf, Pose)> = t
                    .objects
                    .iter()
                    .enumerate()
                    .map(|(k, o)| (&sdfs[k], o.pose))
                    .collect();
                let dense = fusion.combine_fixed(&parts, ACQUIRE_POINTS);
                let job = Job::Check {
                    seq: set.sequence,
                    explained: dexrig_fit::acquire::explained_by(&dense, &tracked, 0.012),
                    points: dense,
                    tracked: t.hand.pose,
                };
                if acq_tx.try_send(job).is_ok() {
                    acq_busy = true;
                }
            }
        }
        // The subject's shape: collect this set if the hand is tracked well; estimate when
        // enough are in and the worker is idle. One-off work, timed apart from the fit.
        let t_shape0 = clock.monotonic_ns();
        if estimate_shape {
            let objs: Vec<(&MeshSdf, Pose)> = current
                .iter()
                .enumerate()
                .filter_map(|(k, p)| p.map(|p| (&sdfs[k], p)))
                .collect();
            let job = shape.observe(
                tracker.as_ref().map(|t| crate::hand_shape::TrackedHand {
                    state: &t.hand,
                    lost: hand_lost,
                    confidence: hand_conf,
                    rms_m: hand_fit.map_or(f64::INFINITY, |f| f.rms_m),
                }),
                &parts,
                &cfg.table,
                &objs,
                !acq_busy,
            );
            if let Some(job) = job {
                if acq_tx.try_send(job).is_ok() {
                    acq_busy = true;
                } else {
                    shape.not_sent();
                }
            }
        }
        let shape_ms = clock.monotonic_ns().saturating_sub(t_shape0) as f64 * 1e-6;

        // Publish.
        let mut msg = PoseMessage {
            magic: SCHEMA_MAGIC,
            version: SCHEMA_VERSION,
            object_count: cfg.objects.len().min(MAX_POSE_OBJECTS) as u16,
            sequence: set.sequence,
            frame_slot: slot,
            capture_monotonic_ns: set.capture_ns,
            publish_monotonic_ns: 0,
            cameras_present: set.present,
            object_poses: [[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]; MAX_POSE_OBJECTS],
            object_quality: [FitQuality::default(); MAX_POSE_OBJECTS],
            hand_params: [0.0; 51],
            keypoints: [[0.0; 3]; 21],
            hand_quality: FitQuality {
                lost: 1,
                ..FitQuality::default()
            },
            hand_state: HAND_SEARCHING,
            reserved: 0,
        };
        for k in 0..cfg.objects.len().min(MAX_POSE_OBJECTS) {
            if let Some(p) = current[k] {
                msg.object_poses[k] = xyzw_t(&p);
            }
            let lost = objects_lost.get(k).copied().unwrap_or(true);
            if let Some(f) = object_fits.get(k) {
                msg.object_quality[k] =
                    quality(f, lost, object_conf.get(k).copied().unwrap_or(0.0));
            }
        }
        let keypoints = tracker.as_ref().map(|t| t.hand.keypoints());
        if let (Some(t), Some(kp), Some(hf)) = (&tracker, &keypoints, &hand_fit) {
            msg.hand_params = t.hand.pose.to_params();
            msg.keypoints = kp.map(|k| [k.x, k.y, k.z]);
            msg.hand_quality = quality(hf, hand_lost, hand_conf);
            msg.hand_state = if hand_lost { HAND_LOST } else { HAND_TRACKING };
        }
        let t_pub = clock.monotonic_ns();
        msg.publish_monotonic_ns = t_pub;
        links.publish(msg);
        let t_published = clock.monotonic_ns();

        // Scoring against truth (sim sources with --init-from-truth): ADD-S over at most 500
        // vertices per object, timed apart so the control loop does not charge it to the fit.
        let t_score0 = clock.monotonic_ns();
        let add_s_now: Vec<(usize, f64)> = match &truth {
            Some(t) => (0..cfg.objects.len().min(usize::from(t.object_count)))
                .filter_map(|k| {
                    let (est, tp) = (current[k]?, from_xyzw_t(&t.object_poses[k])?);
                    Some((
                        k,
                        dexrig_fit::metrics::add_s_sampled(&sdfs[k], &est, &tp, 500) * 1e3,
                    ))
                })
                .collect(),
            None => Vec::new(),
        };
        let score_ms = clock.monotonic_ns().saturating_sub(t_score0) as f64 * 1e-6;
        // Stats.
        let ms = |t: u64| t.saturating_sub(set.capture_ns) as f64 * 1e-6;
        let received = set
            .frames
            .iter()
            .flatten()
            .map(|f| f.receive_ns)
            .max()
            .unwrap_or(set.capture_ns);
        if let Ok(mut st) = stats.lock() {
            st.framesets_fitted += 1;
            st.stage("received", ms(received));
            st.stage("frameset_complete", ms(set.complete_ns));
            st.stage("fused", ms(t_fused));
            st.stage("solved", ms(t_solved));
            st.stage("pose_published", ms(t_published));
            st.fit_ms.push((t_solved - t_solve0) as f64 * 1e-6);
            st.fusion_ms.push((t_fused - t_start) as f64 * 1e-6);
            st.tracker_ms.push((t_solved - t_start) as f64 * 1e-6);
            st.points.push(fstats.points as f64);
            st.budget_now = work;
            if work.points < cfg.budget.max_points {
                st.budget_adapted_sets += 1;
            }
            st.reinits += reinit;
            let state = dexrig_ipc_schema::hand_state_name(msg.hand_state);
            st.hand_state = state;
            *st.hand_state_sets.entry(state).or_insert(0) += 1;
            if tracker.is_some() && hand_lost {
                st.hand_lost += 1;
            }
            for (k, l) in objects_lost.iter().enumerate() {
                if *l {
                    if let Some(c) = st.object_lost.get_mut(k) {
                        *c += 1;
                    }
                }
            }
            if let Some(t) = &truth {
                for (k, e) in &add_s_now {
                    if let Some(v) = st.object_add_s_mm.get_mut(*k) {
                        v.push(*e);
                    }
                }
                if let Some(kp) = &keypoints {
                    let e = kp
                        .iter()
                        .zip(&t.keypoints)
                        .map(|(a, b)| (a - Vec3::from(*b)).norm())
                        .sum::<f64>()
                        / 21.0
                        * 1e3;
                    st.hand_mpjpe_mm.push(e);
                }
            }
        }

        // Record.
        if let Some(log) = &log {
            let capture_unix = unix(set.capture_ns);
            let log_unix = unix(received);
            let item = |topic: String, payload: Payload| LogItem {
                topic,
                log_ns: log_unix,
                publish_ns: capture_unix,
                capture_mono_ns: None,
                payload,
            };
            // Calibration and camera transforms: at start and once a second.
            if last_static_log == 0 || t_start.saturating_sub(last_static_log) > 1_000_000_000 {
                last_static_log = t_start;
                let mut tfs = Vec::new();
                for c in &cfg.cameras {
                    log.send(item(
                        rec::calibration_topic(&c.serial),
                        Payload::Calibration(fg::calibration(c, capture_unix)),
                    ));
                    tfs.push(fg::transform(
                        "world",
                        &format!("cam/{}", c.serial),
                        &c.pose,
                        capture_unix,
                    ));
                }
                tfs.push(fg::transform("world", "table", &cfg.table, capture_unix));
                log.send(item(
                    "/tf".into(),
                    Payload::Transforms(foxglove::schemas::FrameTransforms { transforms: tfs }),
                ));
                if cfg.logging.scene {
                    let entities = cfg
                        .objects
                        .iter()
                        .zip(&sdfs)
                        .map(|(o, s)| {
                            fg::mesh_entity(
                                &o.name,
                                &format!("object/{}", o.name),
                                s.vertices(),
                                o.mesh.faces(),
                                OBJECT_COLOR,
                                capture_unix,
                            )
                        })
                        .collect();
                    log.send(item(
                        rec::FIT_SCENE.into(),
                        Payload::Scene(foxglove::schemas::SceneUpdate {
                            deletions: Vec::new(),
                            entities,
                        }),
                    ));
                }
            }
            if cfg.logging.depth && set.sequence % u64::from(cfg.logging.depth_every) == 0 {
                for a in set.frames.iter().flatten() {
                    let h = &a.frame.header;
                    let serial = &serials[a.camera];
                    log.send(LogItem {
                        topic: rec::depth_topic(serial),
                        log_ns: unix(a.receive_ns),
                        publish_ns: (h.host_monotonic_ns as i128 + i128::from(h.realtime_offset_ns))
                            .max(0) as u64,
                        capture_mono_ns: None,
                        payload: Payload::RawImage(fg::depth_image(
                            serial,
                            h.width,
                            h.height,
                            &a.frame.depth,
                            capture_unix,
                        )),
                    });
                }
            }
            if cfg.logging.points {
                log.send(item(
                    rec::FIT_POINTS.into(),
                    Payload::PointCloud(fg::point_cloud(&cloud, capture_unix)),
                ));
            }
            let mut tfs: Vec<_> = cfg
                .objects
                .iter()
                .zip(&current)
                .filter_map(|(o, p)| {
                    p.map(|p| {
                        fg::transform("world", &format!("object/{}", o.name), &p, capture_unix)
                    })
                })
                .collect();
            if let Some(t) = &tracker {
                let root = dexrig_fit::grasp::hand_root_pose(&t.hand.shaped, &t.hand.pose);
                tfs.push(fg::transform("world", "hand", &root, capture_unix));
                if cfg.logging.scene {
                    log.send(item(
                        rec::FIT_SCENE.into(),
                        Payload::Scene(foxglove::schemas::SceneUpdate {
                            deletions: Vec::new(),
                            entities: vec![fg::mesh_entity(
                                "hand",
                                "world",
                                &t.hand.posed.vertices,
                                &t.hand.model.faces,
                                HAND_COLOR,
                                capture_unix,
                            )],
                        }),
                    ));
                }
            }
            log.send(item(
                "/tf".into(),
                Payload::Transforms(foxglove::schemas::FrameTransforms { transforms: tfs }),
            ));
            let present: Vec<&str> = (0..serials.len())
                .filter(|i| set.present >> i & 1 == 1)
                .map(|i| serials[i].as_str())
                .collect();
            let missing: Vec<&str> = set
                .missing()
                .into_iter()
                .map(|i| serials[i].as_str())
                .collect();
            let objects: Vec<serde_json::Value> = cfg
                .objects
                .iter()
                .enumerate()
                .map(|(k, o)| {
                    let f = object_fits.get(k).copied().unwrap_or_default();
                    serde_json::json!({
                        "name": o.name,
                        "pose_xyzw_t": current[k].map(|p| xyzw_t(&p).to_vec()),
                        "inliers": f.inliers,
                        "rms_mm": f.rms_m * 1e3,
                        "lost": objects_lost.get(k).copied().unwrap_or(true),
                        "confidence": object_conf.get(k).copied().unwrap_or(0.0),
                    })
                })
                .collect();
            let hand = match (&tracker, &keypoints, &hand_fit) {
                (Some(t), Some(kp), Some(hf)) => serde_json::json!({
                    "params": t.hand.pose.to_params().to_vec(),
                    "keypoints": kp.iter().map(|k| [k.x, k.y, k.z]).collect::<Vec<_>>(),
                    "inliers": hf.inliers,
                    "rms_mm": hf.rms_m * 1e3,
                    "lost": hand_lost,
                    "confidence": hand_conf,
                }),
                _ => serde_json::Value::Null,
            };
            let poses = serde_json::json!({
                "sequence": set.sequence,
                "frame_slot": slot,
                "capture_unix_ns": capture_unix,
                "cameras_present": present,
                "cameras_missing": missing,
                "objects": objects,
                "hand": hand,
                "hand_state": dexrig_ipc_schema::hand_state_name(msg.hand_state),
                "hand_shape": shape.report(),
                "fit_ms": (t_solved - t_solve0) as f64 * 1e-6,
                "points": fstats.points,
                "budget_points": work.points,
                "max_passes": work.passes,
                "passes": passes,
            });
            log.send(LogItem {
                topic: rec::FIT_POSES.into(),
                log_ns: log_unix,
                publish_ns: capture_unix,
                capture_mono_ns: Some(set.capture_ns),
                payload: Payload::Json {
                    schema_name: rec::POSES_SCHEMA_NAME,
                    schema: rec::POSES_SCHEMA,
                    text: poses.to_string(),
                },
            });
            if let Some(t) = &truth {
                let objs: Vec<Vec<f64>> = t.object_poses
                    [..usize::from(t.object_count).min(t.object_poses.len())]
                    .iter()
                    .map(|p| p.to_vec())
                    .collect();
                let tj = serde_json::json!({
                    "frame_slot": t.frame_slot,
                    "hand_params": t.hand_params.to_vec(),
                    "keypoints": t.keypoints.to_vec(),
                    "objects": objs,
                });
                log.send(item(
                    rec::TRUTH_POSES.into(),
                    Payload::Json {
                        schema_name: rec::TRUTH_SCHEMA_NAME,
                        schema: rec::TRUTH_SCHEMA,
                        text: tj.to_string(),
                    },
                ));
            }
        }
        // Buffers back to ingest.
        for a in set.frames.into_iter().flatten() {
            let _ = pool.try_send(a.frame.depth);
        }
        // The control loop: this set's cost sets the next set's work. One-off work (the
        // table initialiser, building the tracker, collecting a set for the shape estimate) and
        // the scoring against truth are left out of it.
        let t_end = clock.monotonic_ns();
        let ms = |a: u64, b: u64| b.saturating_sub(a) as f64 * 1e-6;
        let solve_ms = ms(t_solve0, t_solved);
        let init_ms = ms(t_fused, t_solve0);
        let overhead_ms = (ms(t_start, t_end) - solve_ms - init_ms - score_ms - shape_ms).max(0.0);
        // Capture → the newest frame's arrival, plus the set's wait in the mailbox: the time
        // before the tracker started, less the assembler's wait for a missing camera.
        let ingest_ms = ms(set.capture_ns, received) + ms(set.complete_ns, t_start);
        tracing::trace!(
            "set {}: solve {solve_ms:.2} ms, {} points × {passes} passes, overhead {overhead_ms:.2} ms, ingest {ingest_ms:.2} ms",
            set.sequence,
            fstats.points
        );
        budget.observe(&crate::budget::Cost {
            solve_ms,
            points: fstats.points,
            passes,
            overhead_ms,
            ingest_ms,
        });
    }
    Ok(())
}
