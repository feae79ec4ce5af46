//! The tracker as a task, copper-rs style: [`Tracker::new`] builds it (models, hand worker,
//! control loop), [`Tracker::process`] fits one frame set into a caller-owned
//! [`TrackOutput`], [`Tracker::postprocess`] scores, counts and records it after the caller has
//! published the poses, and [`Tracker::stop`] ends it. It has no IPC and reads time only
//! through the injected [`Clock`], so the daemon (`pipeline::run`, live) and `dexrig fit`
//! ([`crate::offline`], a recording) run the same code.
//!
//! **What makes a run repeatable.** Everything that feeds the poses is a function of the sets
//! given, except what a live run decides by the clock: the work per set (the control loop of
//! [`crate::budget`]) and the sets on which the hand worker's and the object detector's
//! results are taken (both run beside the tracker). All are recorded on `/fit/poses`
//! (`budget_points`, `max_passes`, `worker_taken`, `detect_taken`); [`Replayed`] hands them
//! back, and [`WorkerMode::Lockstep`] runs both workers' jobs on threads of their own
//! ([`crate::lockstep`]) and delivers each result on the recorded set, waiting for it there
//! (or, with no record, on the next set).

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};

use dexrig_contract::clock::Clock;
use dexrig_contract::{
    FitQuality, PoseMessage, TruthMessage, HAND_LOST, HAND_TRACKING, MAX_POSE_OBJECTS,
    SCHEMA_MAGIC, SCHEMA_VERSION,
};
use dexrig_fit::acquire::AcquireOptions;
use dexrig_fit::grid::SdfGrid;
use dexrig_fit::hand::HandPose;
use dexrig_fit::joint::{
    solve_joint, HandHistory, HandState, JointOptions, JointTracker, LossThresholds, ModelFit,
    ModelHealth, ObjectState,
};
use dexrig_fit::math::{Pose, Vec3};
use dexrig_fit::sdf::MeshSdf;

use crate::budget::{Budget, Work};
use crate::config::Resolved;
use crate::detect_worker::{DetectJob, DetectRunner, DetectWorker, OwnedDepth, Want};
use crate::fusion::Fusion;
use crate::hand_shape::{shape_accepted, Cost, Done, FindResult, Job, ShapeProgress};
pub use crate::lockstep::WorkerMode;
pub use crate::record::{from_xyzw_t, xyzw_t};
use crate::record::{Recorder, Snapshot, SnapshotHand, TrackerView};
pub use crate::set::SetReport;
use crate::set::{PipelineFlags, Set};
use crate::stats::RunStats;
use crate::worker_pace::{LoopGate, WorkerPace};
use dexrig_fit::detect::DetectParams;
use dexrig_recording::logger::LogItem;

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
/// A hand acquired while some object still has no pose waits for the joint tracker; after
/// this many sets its pose is refined again on a newer set, so the tracker does not start
/// from where the hand was seconds ago (and lose it at once).
const HAND_WAIT_REFRESH_SETS: u64 = 15;
/// A search replaces the tracked hand when its score is this much lower (better) and its
/// keypoints lie `CHECK_GAP_M` (m) or more from the track's on average. Measured: in-process
/// (`fit/examples/acquire_scales.rs --check-after 20`, 36 tracks) the three switches this
/// allowed each took a better hand (23 → 13, 21 → 9, 22 → 14 mm MPJPE) and none a worse one;
/// in the daemon (`bench accuracy --hand-scale 0.9`) the tracks started palm-for-back were
/// replaced by searches 62–72 mm away scoring 0.06–0.35 better.
const CHECK_MARGIN: f64 = 0.02;
/// The object detector checks the tracked poses every this many sets (off the tracking
/// thread: a check renders each model once per camera) ...
const DETECT_CHECK_EVERY_SETS: u64 = 5;
/// ... and detects an object whose pose failed this many checks in a row.
const DETECT_BAD_CHECKS: u32 = 3;
/// An object the detector did not find is tried again this many sets later (each try costs
/// the detector a second or more).
const DETECT_RETRY_SETS: u64 = 10;
const CHECK_GAP_M: f64 = 0.02;
/// Where an object waits in the joint tracker until it is detected (m, world): 10 m below
/// the table, beyond every gate, so it fits no points.
const PARKED: Pose = Pose::from_parts(
    nalgebra::Translation3::new(0.0, 0.0, -10.0),
    nalgebra::UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(1.0, 0.0, 0.0, 0.0)),
);

/// Errors building the tracker.
#[derive(Debug, thiserror::Error)]
pub enum TrackerError {
    /// An object's or the hand's model could not be built.
    #[error("model: {0}")]
    Model(dexrig_fit::sdf::SdfError),
    /// The solver's thread pool.
    #[error("solver threads: {0}")]
    Threads(rayon::ThreadPoolBuildError),
    /// The hand worker thread.
    #[error("hand worker thread: {0}")]
    Worker(std::io::Error),
    /// The object detector.
    #[error("{0}")]
    Detector(crate::detect_worker::DetectWorkerError),
    /// A snapshot that does not fit this configuration.
    #[error("snapshot: {0}")]
    Snapshot(String),
}

// The causes are in the messages only (in the message only, not also a `source()`, so `{:#}` chains print it once), hence
// these by hand instead of `#[from]`.
impl From<dexrig_fit::sdf::SdfError> for TrackerError {
    fn from(e: dexrig_fit::sdf::SdfError) -> Self {
        Self::Model(e)
    }
}
impl From<rayon::ThreadPoolBuildError> for TrackerError {
    fn from(e: rayon::ThreadPoolBuildError) -> Self {
        Self::Threads(e)
    }
}
impl From<std::io::Error> for TrackerError {
    fn from(e: std::io::Error) -> Self {
        Self::Worker(e)
    }
}

/// The objects' models, built once before the first set: BVHs, distance grids and the
/// surface samples of the free-space test (object frame).
pub struct Models {
    /// Per object (config order): the mesh's signed distance (m, object frame).
    pub sdfs: Vec<MeshSdf>,
    /// Per object: its distance grid (2 mm voxels).
    pub grids: Vec<SdfGrid>,
    /// Per object: about 400 surface points (m, object frame).
    free_samples: Vec<Vec<Vec3>>,
}

impl Models {
    /// Builds every object's BVH and distance grid, each build timed on `clock` and logged.
    ///
    /// # Errors
    /// A mesh with no usable triangles.
    pub fn build(cfg: &Resolved, clock: &dyn Clock) -> Result<Self, TrackerError> {
        let mut sdfs = Vec::with_capacity(cfg.objects.len());
        let mut grids = Vec::with_capacity(cfg.objects.len());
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
        let free_samples = cfg
            .objects
            .iter()
            .map(|o| {
                let v = o.mesh.vertices();
                v.iter().step_by((v.len() / 400).max(1)).copied().collect()
            })
            .collect();
        Ok(Self {
            sdfs,
            grids,
            free_samples,
        })
    }
}

/// What the tracker is built from.
pub struct TrackerSetup<'m> {
    /// The configuration.
    pub cfg: &'m Resolved,
    /// Command-line flags.
    pub flags: PipelineFlags,
    /// The objects' models.
    pub models: &'m Models,
    /// Back-projection, crop and downsampling.
    pub fusion: &'m Fusion,
    /// Counters and latencies (shared with the daemon's ingest thread).
    pub stats: &'m Mutex<RunStats>,
    /// Every time the tracker reads.
    pub clock: Arc<dyn Clock>,
    /// How the hand worker runs.
    pub worker: WorkerMode,
    /// Produce the recording's messages ([`TrackOutput::log`]).
    pub record: bool,
}

/// What a live run decided by the clock for one set, read back from its recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Replayed {
    /// The set's point budget and LM pass cap.
    pub work: Work,
    /// Whether the hand worker's result was taken on this set (`None`: not recorded; a
    /// result is taken on the set after its job).
    pub worker_taken: Option<bool>,
    /// Whether the object detector's result was taken on this set (`None`: not recorded).
    pub detect_taken: Option<bool>,
}

/// One set given to [`Tracker::process`].
pub struct TrackInput<'a> {
    /// The frames, each with its cropped points (m, table frame).
    pub set: &'a Set,
    /// Truth messages received since the last set (simulated sources, `--init-from-truth`).
    pub truth: &'a [TruthMessage],
    /// Offline: what the live run decided for this set.
    pub replayed: Option<Replayed>,
}

/// One set's fit, as [`Tracker::process`] leaves it (the caller owns it and reuses it).
#[derive(Default)]
pub struct TrackOutput {
    /// The poses to publish (`publish_monotonic_ns` stamped at the end of `process`).
    pub pose: PoseMessage,
    /// The recording's messages of the set (filled by [`Tracker::postprocess`]); the caller
    /// sends them to the logger and clears it.
    pub log: Vec<LogItem>,
    /// The set's results, in configuration order.
    pub report: SetReport,
}

/// Stage stamps of the set in flight (monotonic ns, the tracker's clock).
#[derive(Debug, Clone, Copy, Default)]
struct Stamps {
    start: u64,
    fused: u64,
    solve0: u64,
    solved: u64,
    shape_ms: f64,
}

/// The hand worker: a thread (live) or run in place (lockstep).
enum HandWorker {
    None,
    Thread {
        tx: crossbeam_channel::Sender<Job>,
        rx: crossbeam_channel::Receiver<Done>,
        /// Detached on stop: it ends by itself once its channels close (a shape estimate in
        /// flight must not hold up the daemon's shutdown).
        _thread: std::thread::JoinHandle<()>,
    },
    /// In lockstep ([`crate::lockstep`]): a thread of its own, each result taken on the set
    /// the recording names.
    Lockstep(crate::lockstep::Lockstep<Job, Done>),
}

/// What runs the worker's jobs: its own hand state (searches at several sizes, and the shape
/// once estimated), the search settings, the table.
struct JobRunner {
    hs: HandState,
    aopts: AcquireOptions,
    table: Pose,
    clock: Arc<dyn Clock>,
    /// Counts candidates; live, holds the search while the tracker fits a set.
    pace: WorkerPace,
}

impl JobRunner {
    fn cost(&self, t0: u64, search: bool) -> Cost {
        let p = self.pace.take();
        Cost {
            ms: (self.clock.ms_since(t0) - p.paused_ms).max(0.0),
            candidates: p.candidates,
            paused: p.paused,
            paused_ms: p.paused_ms,
            search,
        }
    }

    fn run(&mut self, job: Job) -> Done {
        let t0 = self.clock.monotonic_ns();
        match job {
            Job::Find {
                seq,
                points,
                explained,
                refine,
                base,
                sizes,
            } => {
                let search = refine.is_none();
                let r: FindResult = match refine {
                    Some(pose) => dexrig_fit::acquire::refine_hand(
                        &mut self.hs,
                        &points,
                        &explained,
                        pose,
                        &self.aopts,
                        &self.pace,
                    )
                    .map(|a| (a, true, self.hs.shape().scale)),
                    None => {
                        self.hs.set_shape(&base);
                        dexrig_fit::acquire::acquire_sized(
                            &mut self.hs,
                            &points,
                            &self.table,
                            &explained,
                            &self.aopts,
                            &sizes,
                            &self.pace,
                        )
                        .map(|(a, scale)| (a, false, scale))
                    }
                };
                Done::Find(seq, self.cost(t0, search), r)
            }
            Job::Check {
                seq,
                points,
                explained,
                tracked,
            } => {
                let r = dexrig_fit::acquire::check_hand(
                    &mut self.hs,
                    &points,
                    &self.table,
                    &explained,
                    tracked,
                    &self.aopts,
                    &self.pace,
                );
                Done::Check(seq, self.cost(t0, true), r)
            }
            Job::Shape { sets, start } => {
                let r = dexrig_fit::calibrate::estimate_shape(
                    &self.hs.model,
                    &start,
                    &sets,
                    &dexrig_fit::calibrate::ShapeOptions::default(),
                );
                if let Ok(e) = &r {
                    if shape_accepted(e) {
                        // Later searches use the subject's shape too.
                        self.hs.set_shape(&e.shape);
                    }
                }
                Done::Shape(self.clock.ms_since(t0), r)
            }
        }
    }
}

impl HandWorker {
    fn start(mode: WorkerMode, runner: JobRunner) -> Result<Self, TrackerError> {
        Ok(match mode {
            WorkerMode::Lockstep => {
                let mut runner = runner;
                Self::Lockstep(crate::lockstep::Lockstep::start(
                    "hand-acquire",
                    move |job| runner.run(job),
                )?)
            }
            WorkerMode::Thread => {
                let (tx, job_rx) = crossbeam_channel::bounded::<Job>(1);
                let (res_tx, rx) = crossbeam_channel::bounded::<Done>(1);
                let mut runner = runner;
                let thread = std::thread::Builder::new()
                    .name("hand-acquire".into())
                    .spawn(move || {
                        crate::worker_pace::lower_this_thread();
                        while let Ok(job) = job_rx.recv() {
                            if res_tx.send(runner.run(job)).is_err() {
                                break;
                            }
                        }
                    })?;
                Self::Thread {
                    tx,
                    rx,
                    _thread: thread,
                }
            }
        })
    }

    /// Hands the worker a job; false when it could not take it.
    fn send(&mut self, job: Job) -> bool {
        match self {
            Self::None => false,
            Self::Thread { tx, .. } => tx.try_send(job).is_ok(),
            Self::Lockstep(w) => w.send(job),
        }
    }

    /// The finished job's result, if there is one to take on this set.
    fn take(&mut self, replayed: Option<Replayed>) -> Option<Done> {
        match self {
            Self::None => None,
            Self::Thread { rx, .. } => rx.try_recv().ok(),
            Self::Lockstep(w) => w.take(replayed.and_then(|r| r.worker_taken)),
        }
    }

    /// Closes the channels (the thread's loop ends after its job in flight).
    fn stop(&mut self) {
        *self = Self::None;
    }
}

fn done_kind(d: &Done) -> &'static str {
    match d {
        Done::Find(..) => "find",
        Done::Check(..) => "check",
        Done::Shape(..) => "shape",
    }
}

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

/// The solver's thread count: `solver.threads`, or every core for 0.
fn solver_threads(cfg: &Resolved) -> usize {
    if cfg.solver.threads == 0 {
        std::thread::available_parallelism().map_or(1, std::num::NonZero::get)
    } else {
        cfg.solver.threads
    }
}

/// The object detector (none with `--init-from-truth`) and the order it takes the objects
/// in: cheapest (fewest model pairs) first.
fn start_detector(
    cfg: &Resolved,
    flags: PipelineFlags,
    worker: WorkerMode,
    clock: &Arc<dyn Clock>,
) -> Result<(DetectWorker, Vec<usize>), TrackerError> {
    if flags.init_from_truth {
        return Ok((DetectWorker::None, Vec::new()));
    }
    let solver_threads = solver_threads(cfg);
    // Live, beside the tracker on half the cores; in lockstep, on the solver's.
    let threads = match worker {
        WorkerMode::Thread => (solver_threads / 2).max(1),
        WorkerMode::Lockstep => solver_threads,
    };
    let runner = DetectRunner::new(
        cfg,
        threads,
        worker == WorkerMode::Thread,
        Arc::clone(clock),
    )
    .map_err(TrackerError::Detector)?;
    let costs = runner.costs();
    let mut det_order: Vec<usize> = (0..costs.len()).collect();
    det_order.sort_by_key(|&k| (costs[k], k));
    let detector = DetectWorker::start(worker, runner).map_err(TrackerError::Detector)?;
    Ok((detector, det_order))
}

/// The tracker: hand and objects, from set to set.
pub struct Tracker<'m> {
    cfg: &'m Resolved,
    flags: PipelineFlags,
    models: &'m Models,
    fusion: &'m Fusion,
    stats: &'m Mutex<RunStats>,
    clock: Arc<dyn Clock>,
    /// The recording's state, when recording.
    recorder: Option<Recorder>,
    opts: JointOptions,
    loss: LossThresholds,
    /// Objects' running fit statistics while they are tracked without the hand (the joint
    /// tracker takes them over when it is built, and hands them back when the hand is lost).
    object_health: Vec<ModelHealth>,
    object_poses: Vec<Option<Pose>>,
    hand_init: Option<HandPose>,
    /// The set `hand_init` was acquired on (`None`: configured, from truth or a snapshot).
    hand_init_seq: Option<u64>,
    /// `hand_init` is being refined again ([`HAND_WAIT_REFRESH_SETS`]): its next
    /// acquisition is not a new one.
    hand_refresh: bool,
    joint: Option<JointTracker<'m>>,
    /// Per object: in the joint tracker without a pose yet ([`PARKED`], fitting no points,
    /// published as unposed) until the detector poses it. The hand does not wait for every
    /// object: it is tracked from the set it is found.
    parked: Vec<bool>,
    /// The hand (built before the first set), while no joint tracker holds it.
    hand_built: Option<HandState>,
    lost_run_hand: u32,
    lost_run_obj: Vec<u32>,
    free_run_hand: u32,
    free_run_obj: Vec<u32>,
    free_world: Vec<Vec3>,
    threads: rayon::ThreadPool,
    truths: BTreeMap<u64, TruthMessage>,
    truth: Option<TruthMessage>,
    cloud: Vec<Vec3>,
    serials: Vec<String>,
    budget: Budget,
    last_waiting_log: Option<u64>,
    /// Hand acquisition from depth alone, off the critical path.
    acquire: bool,
    estimate_shape: bool,
    shape: ShapeProgress,
    worker: HandWorker,
    /// Closed while [`Tracker::process`] fits a set: the live hand search waits at it.
    gate: Arc<LoopGate>,
    acq_busy: bool,
    /// A found hand waiting to be refined on a newer set (search results are sets old).
    to_refine: Option<HandPose>,
    refines: u32,
    /// The search's inlier share for the hand now being refined.
    found_share: f64,
    /// The global scale of the shape it was found at.
    found_scale: f64,
    /// Checks of a new track against a fresh search still to run, and the set of the next.
    checks_left: u32,
    next_check: u64,
    stamps: Stamps,
    /// The object detector (none with `--init-from-truth`: truth, then the table initialiser).
    detector: DetectWorker,
    det_params: DetectParams,
    det_busy: bool,
    /// Per object: detect it on the next job (after loss).
    det_want: Vec<bool>,
    /// Per object: checks failed in a row.
    det_bad: Vec<u32>,
    /// Per object: it had a pose once (a later detection is a re-detection).
    det_posed: Vec<bool>,
    /// The set from which the next check is sent.
    det_next_check: u64,
    /// Per object: after a detection that found nothing, the set from which it is tried
    /// again.
    det_retry_at: Vec<u64>,
    /// The objects in the order the detector takes them, one per job: cheapest (fewest
    /// model pairs) first, so the first poses arrive after one object's detection, not all.
    det_order: Vec<usize>,
}

impl<'m> Tracker<'m> {
    /// Builds the tracker: the hand model (shaped and posed at rest), the solver's threads,
    /// the control loop and the hand worker.
    ///
    /// # Errors
    /// See [`TrackerError`].
    pub fn new(setup: TrackerSetup<'m>) -> Result<Self, TrackerError> {
        let TrackerSetup {
            cfg,
            flags,
            models,
            fusion,
            stats,
            clock,
            worker,
            record,
        } = setup;
        let t0 = clock.monotonic_ns();
        let hs =
            HandState::with_shape(cfg.hand.model.clone(), &cfg.hand.shape, HandPose::default())?;
        tracing::info!(
            "model hand: {} triangles; shaped, posed and BVH built in {:.0} ms",
            hs.model.faces.len(),
            clock.ms_since(t0)
        );
        let mut opts = JointOptions::default();
        opts.weights.prior = cfg.solver.prior;
        let loss = LossThresholds {
            min_inliers: cfg.solver.min_inliers,
            max_rms_m: cfg.solver.max_rms_mm * 1e-3,
            rise: cfg.solver.loss_rise,
            collapse: cfg.solver.loss_collapse,
            sustain: cfg.solver.loss_sustain,
        };
        let threads = rayon::ThreadPoolBuilder::new()
            .num_threads(solver_threads(cfg))
            .build()?;
        let acquire = !flags.init_from_truth && cfg.hand.initial_params.is_none();
        let estimate_shape = cfg.hand.estimate_shape;
        let gate = LoopGate::new();
        let hand_worker = if acquire || estimate_shape {
            let runner = JobRunner {
                hs: HandState::with_shape(
                    cfg.hand.model.clone(),
                    &cfg.hand.shape,
                    HandPose::default(),
                )?,
                aopts: AcquireOptions {
                    workspace_min: Vec3::from(cfg.workspace.min),
                    workspace_max: Vec3::from(cfg.workspace.max),
                    hand_length_m: hand_length(&cfg.hand.model),
                    ..Default::default()
                },
                table: cfg.table,
                clock: Arc::clone(&clock),
                pace: match worker {
                    WorkerMode::Thread => WorkerPace::gated(Arc::clone(&gate), Arc::clone(&clock)),
                    WorkerMode::Lockstep => WorkerPace::counting(),
                },
            };
            HandWorker::start(worker, runner)?
        } else {
            HandWorker::None
        };
        let (detector, det_order) = start_detector(cfg, flags, worker, &clock)?;
        let budget = Budget::new(cfg.budget);
        let shape = ShapeProgress::new(&cfg.hand);
        let offset_ns = clock.realtime_offset_ns();
        if let Ok(mut st) = stats.lock() {
            st.budget_now = budget.work();
            st.init = if flags.init_from_truth {
                "truth"
            } else {
                "none"
            };
            st.hand_state = "searching";
            st.hand_shape = shape.report().clone();
        }
        let n = cfg.objects.len();
        Ok(Self {
            cfg,
            flags,
            models,
            fusion,
            stats,
            clock,
            recorder: record.then(|| Recorder::new(offset_ns)),
            opts,
            loss,
            object_health: vec![ModelHealth::default(); n],
            object_poses: cfg.objects.iter().map(|o| o.initial).collect(),
            hand_init: cfg.hand.initial_params.map(|p| HandPose::from_params(&p)),
            hand_init_seq: None,
            hand_refresh: false,
            joint: None,
            parked: vec![false; n],
            hand_built: Some(hs),
            lost_run_hand: 0,
            lost_run_obj: vec![0; n],
            free_run_hand: 0,
            free_run_obj: vec![0; n],
            free_world: Vec::with_capacity(512),
            threads,
            truths: BTreeMap::new(),
            truth: None,
            cloud: Vec::new(),
            serials: cfg.cameras.iter().map(|c| c.serial.clone()).collect(),
            budget,
            last_waiting_log: None,
            acquire,
            estimate_shape,
            shape,
            worker: hand_worker,
            gate,
            acq_busy: false,
            to_refine: None,
            refines: 0,
            found_share: 0.0,
            found_scale: 1.0,
            checks_left: 0,
            next_check: 0,
            stamps: Stamps::default(),
            det_params: detector.params(),
            detector,
            det_busy: false,
            det_want: vec![false; n],
            det_bad: vec![0; n],
            det_posed: cfg.objects.iter().map(|o| o.initial.is_some()).collect(),
            det_next_check: 0,
            det_retry_at: vec![0; n],
            det_order,
        })
    }

    /// Every object's pose now (m, world): the joint tracker's while it runs (`None` for a
    /// parked object), else the objects' own.
    pub(crate) fn poses_now(&self) -> Vec<Option<Pose>> {
        match &self.joint {
            Some(t) => t
                .objects
                .iter()
                .enumerate()
                .map(|(k, o)| (!self.parked[k]).then_some(o.pose))
                .collect(),
            None => self.object_poses.clone(),
        }
    }

    /// Ends the hand worker (waits for a job in flight). The tracker fits nothing after it.
    pub fn stop(&mut self) {
        self.worker.stop();
        self.detector.stop();
    }

    /// Its flags.
    pub fn flags(&self) -> PipelineFlags {
        self.flags
    }

    /// Whether the object detector runs (not with `--init-from-truth`).
    pub fn detects(&self) -> bool {
        self.detector.enabled()
    }

    /// The objects' poses while no joint tracker holds them (m, world).
    pub fn object_poses(&self) -> &[Option<Pose>] {
        &self.object_poses
    }

    /// A hand pose found (or configured) that the joint tracker starts from once built.
    pub fn hand_init(&self) -> Option<HandPose> {
        self.hand_init
    }

    /// Restarts from given poses and shape (see `record::Snapshot`): the joint tracker gives
    /// the hand back, loss counters and the hand worker's work start afresh.
    pub(crate) fn restore_state(
        &mut self,
        objects: Vec<Option<Pose>>,
        hand: Option<HandPose>,
        shape: crate::stats::HandShapeReport,
    ) {
        self.drop_hand();
        for (p, o) in self.det_posed.iter_mut().zip(&objects) {
            *p |= o.is_some();
        }
        self.object_poses = objects;
        self.hand_init = hand;
        self.hand_init_seq = None;
        self.hand_refresh = false;
        for h in &mut self.object_health {
            h.reset();
        }
        self.lost_run_hand = 0;
        self.lost_run_obj.iter_mut().for_each(|r| *r = 0);
        self.free_run_hand = 0;
        self.free_run_obj.iter_mut().for_each(|r| *r = 0);
        self.to_refine = None;
        self.refines = 0;
        self.checks_left = 0;
        if let HandWorker::Lockstep(w) = &mut self.worker {
            w.forget();
        }
        self.acq_busy = false;
        self.detector.forget();
        self.det_busy = false;
        self.det_want.iter_mut().for_each(|w| *w = false);
        self.det_bad.iter_mut().for_each(|b| *b = 0);
        self.det_next_check = 0;
        self.det_retry_at.iter_mut().for_each(|r| *r = 0);
        self.shape.restore(shape);
        if let Ok(mut st) = self.stats.lock() {
            st.hand_shape = self.shape.report().clone();
        }
    }

    /// The truth of the set in flight (simulated sources, `--init-from-truth`).
    pub fn truth(&self) -> Option<&TruthMessage> {
        self.truth.as_ref()
    }

    /// Fits one set: fuses it, seeds and re-seeds models, takes or hands out the hand worker's
    /// work, fits hand and objects warm-started from the last set, judges loss, and leaves
    /// the poses in `out.pose` and the results in `out.report`.
    pub fn process(&mut self, input: &TrackInput<'_>, out: &mut TrackOutput) {
        let set = input.set;
        self.gate.close();
        let start = self.clock.monotonic_ns();
        self.stamps = Stamps {
            start,
            ..Stamps::default()
        };
        let work = match input.replayed {
            Some(r) => r.work,
            None => self.budget.work(),
        };
        let r = &mut out.report;
        r.sequence = set.sequence;
        r.work = work;
        r.reinits = 0;
        r.worker_taken = None;
        r.detect_taken = false;
        self.take_truth(input.truth, set);
        r.slot = set_slot(set);
        // Fuse: the ingest thread already back-projected and cropped each frame.
        let parts = set_parts(set);
        r.fusion = self.fusion.combine_to(&parts, work.points, &mut self.cloud);
        self.stamps.fused = self.clock.monotonic_ns();
        self.seed_from_truth();
        r.reinits += if self.detector.enabled() {
            self.detect_take(set.sequence, input.replayed, r)
        } else {
            self.seed_objects_on_table()
        };
        let acquired_now = self.hand_worker_step(set, &parts, input.replayed, r);
        if acquired_now {
            if let Ok(mut st) = self.stats.lock() {
                st.hand_acquisitions += 1;
            }
            self.checks_left = CHECKS;
            self.next_check = set.sequence + CHECK_EVERY_SETS;
        }
        self.refresh_waiting_hand(set.sequence);
        self.build_joint_tracker();
        self.log_waiting(set.sequence);
        self.stamps.solve0 = self.clock.monotonic_ns();
        self.fit(work, r);
        self.free_space(set, r);
        self.stamps.solved = self.clock.monotonic_ns();
        r.fit_ms = self.stamps.solved.saturating_sub(self.stamps.solve0) as f64 * 1e-6;
        r.objects = self.poses_now();
        r.reinits += self.handle_loss(set.sequence, r);
        self.detect_send(set);
        self.send_check(set, &parts);
        let t_shape0 = self.clock.monotonic_ns();
        self.shape_step(&parts, r);
        self.stamps.shape_ms = self.clock.ms_since(t_shape0);
        r.keypoints = self.joint.as_ref().map(|t| t.hand.keypoints());
        self.pose_message(set, &out.report, &mut out.pose);
        out.pose.publish_monotonic_ns = self.clock.monotonic_ns();
        self.gate.open();
    }

    fn take_truth(&mut self, truth_in: &[TruthMessage], set: &Set) {
        for t in truth_in {
            if t.magic == SCHEMA_MAGIC && t.version == SCHEMA_VERSION {
                self.truths.insert(t.frame_slot, *t);
            }
        }
        while self.truths.len() > 256 {
            self.truths.pop_first();
        }
        self.truth = self.truths.get(&set_slot(set)).copied();
    }

    /// Initialises from truth where asked.
    fn seed_from_truth(&mut self) {
        if !self.flags.init_from_truth {
            return;
        }
        let Some(t) = self
            .truth
            .or_else(|| self.truths.values().next_back().copied())
        else {
            return;
        };
        if self.joint.is_none() && self.hand_init.is_none() {
            self.hand_init = Some(HandPose::from_params(&t.hand_params));
        }
        for (k, p) in self.object_poses.iter_mut().enumerate() {
            if p.is_none() && k < usize::from(t.object_count) {
                *p = from_xyzw_t(&t.object_poses[k]);
            }
        }
    }

    /// The automatic table initialiser for objects still without a pose; returns how many it
    /// posed.
    fn seed_objects_on_table(&mut self) -> u64 {
        if self.object_poses.iter().all(Option::is_some) {
            return 0;
        }
        let cfg = self.cfg;
        let hand_sdf = self.joint.as_ref().map(|t| t.hand.sdf());
        let near_hand = |p: &Vec3| hand_sdf.is_some_and(|s| s.closest_within(p, 0.03).is_some());
        let mut clusters = crate::init::table_clusters(&self.cloud, &cfg.table, &near_hand, 60);
        crate::init::drop_boundary_clusters(
            &mut clusters,
            &cfg.table,
            &Vec3::from(cfg.workspace.min),
            &Vec3::from(cfg.workspace.max),
            0.04,
        );
        let mut taken = vec![false; clusters.len()];
        let mut posed = 0;
        for (k, p) in self.object_poses.iter_mut().enumerate() {
            if p.is_none() {
                if let Some((ci, pose)) =
                    crate::init::best_cluster(&self.models.sdfs[k], &cfg.table, &clusters, &taken)
                {
                    taken[ci] = true;
                    *p = Some(pose);
                    posed += 1;
                }
            }
        }
        posed
    }

    /// The object detector's result, on the set it is taken: poses objects that had none,
    /// replaces a tracked (or lost) pose by a better-supported detection, and counts the
    /// checks that failed. Returns the objects posed for the first time.
    fn detect_take(&mut self, seq: u64, replayed: Option<Replayed>, r: &mut SetReport) -> u64 {
        let taken = replayed.and_then(|p| p.detect_taken);
        let Some(done) = self.detector.take(taken) else {
            if taken == Some(true) {
                tracing::warn!(
                    "set {seq}: the recording took an object detector result here, and this run has none: the fit departs from the recording"
                );
            }
            return 0;
        };
        r.detect_taken = true;
        self.det_busy = false;
        self.det_next_check = seq + DETECT_CHECK_EVERY_SETS;
        let params = self.det_params;
        let mut posed = 0;
        let mut redetected = 0;
        let mut times = Vec::new();
        for (k, res) in done
            .objects
            .iter()
            .enumerate()
            .take(self.object_poses.len())
        {
            if let Some(e) = &res.checked {
                if res.bad(&params) {
                    self.det_bad[k] += 1;
                    tracing::debug!(
                        "set {}: {} fails its check ({} in a row): {:.0} % supported, {:.0} % seen through, {} visible",
                        done.seq,
                        self.cfg.objects[k].name,
                        self.det_bad[k],
                        e.support() * 100.0,
                        e.violation() * 100.0,
                        e.visible()
                    );
                } else if e.visible() >= crate::detect_worker::MIN_VISIBLE {
                    self.det_bad[k] = 0;
                }
            }
            let Some(ms) = res.detect_ms else { continue };
            times.push(ms);
            self.det_bad[k] = 0;
            let had = res.checked.map(|e| e.pose);
            match res.replacement(&self.models.sdfs[k], had) {
                Some(d) => {
                    tracing::info!(
                        "set {seq}: {} detected on set {} in {ms:.0} ms ({:.0} % of it supported, {} votes){}",
                        self.cfg.objects[k].name,
                        done.seq,
                        d.evidence.support() * 100.0,
                        d.votes,
                        match res.checked {
                            Some(e) => format!(
                                ": replaces its pose (rank {:.0} against {:.0})",
                                d.evidence.rank(),
                                e.rank()
                            ),
                            None => String::new(),
                        }
                    );
                    self.object_poses[k] = Some(d.pose);
                    self.object_health[k].reset();
                    if let Some(h) = self.joint.as_mut().and_then(|t| t.object_health.get_mut(k)) {
                        h.reset();
                    }
                    self.lost_run_obj[k] = 0;
                    self.free_run_obj[k] = 0;
                    if self.det_posed[k] {
                        redetected += 1;
                    } else {
                        posed += 1;
                    }
                    self.det_posed[k] = true;
                    self.det_want[k] = false;
                }
                None => {
                    if had.is_some() {
                        // The pose it has is the best supported: keep it.
                        self.det_want[k] = false;
                    } else if res.found.is_none() {
                        self.det_retry_at[k] = seq + DETECT_RETRY_SETS;
                    }
                    tracing::debug!(
                        "set {seq}: {} detection on set {} in {ms:.0} ms: {}",
                        self.cfg.objects[k].name,
                        done.seq,
                        if res.found.is_some() {
                            "no better pose than the tracked one"
                        } else {
                            "not found"
                        }
                    );
                }
            }
        }
        if let Ok(mut st) = self.stats.lock() {
            st.object_detections += times.len() as u64;
            st.object_detect_ms.extend(times);
            st.object_redetections += redetected;
        }
        posed
    }

    /// Hands the object detector a job when it is idle: objects without a pose (or lost) to
    /// detect, and every `DETECT_CHECK_EVERY_SETS` sets the tracked poses to check (an object
    /// that failed the checks before is detected at once if it fails this one too).
    fn detect_send(&mut self, set: &Set) {
        if !self.detector.enabled() || self.det_busy {
            return;
        }
        let poses = self.object_poses.clone();
        let mut want: Vec<Want> = (0..poses.len())
            .map(|k| {
                if (self.det_want[k] || poses[k].is_none()) && set.sequence >= self.det_retry_at[k]
                {
                    Want::Detect
                } else if self.det_bad[k] + 1 >= DETECT_BAD_CHECKS {
                    Want::DetectIfBad
                } else {
                    Want::Check
                }
            })
            .collect();
        // One object detected per job, so each pose arrives as soon as it is found; the
        // others wait for the next job.
        if let Some(&first) = self
            .det_order
            .iter()
            .find(|&&k| want.get(k) == Some(&Want::Detect))
        {
            for (k, w) in want.iter_mut().enumerate() {
                if k != first && *w == Want::Detect {
                    *w = Want::Check;
                }
            }
        }
        let check_now = set.sequence >= self.det_next_check && poses.iter().any(Option::is_some);
        if !(check_now || want.contains(&Want::Detect)) {
            return;
        }
        let depth = set
            .frames
            .iter()
            .enumerate()
            .filter_map(|(i, f)| {
                let f = f.as_ref()?;
                Some(OwnedDepth {
                    camera: i,
                    depth: f.frame.depth.clone(),
                    stride_px: f.frame.header.stride_px as usize,
                    unit_m: f64::from(f.frame.header.depth_unit_m),
                })
            })
            .collect();
        let hand = self
            .joint
            .as_ref()
            .map(|t| t.hand.posed.vertices.clone())
            .unwrap_or_default();
        let job = DetectJob {
            seq: set.sequence,
            depth,
            hand,
            poses,
            want,
        };
        if self.detector.send(job) {
            self.det_busy = true;
        }
    }

    /// Hand acquisition: takes the worker's result, or hands it this set's unexplained
    /// points. Returns whether the hand was acquired on this set.
    fn hand_worker_step(
        &mut self,
        set: &Set,
        parts: &[&[Vec3]],
        replayed: Option<Replayed>,
        r: &mut SetReport,
    ) -> bool {
        let mut found: Option<(u64, f64, FindResult)> = None;
        if let Some(done) = self.worker.take(replayed) {
            r.worker_taken = Some(done_kind(&done));
            self.acq_busy = false;
            if let Done::Find(_, c, _) | Done::Check(_, c, _) = &done {
                if let Ok(mut st) = self.stats.lock() {
                    st.hand_search_candidates += c.candidates;
                    st.hand_search_paused_ms += c.paused_ms;
                    // A look that found no arm fits nothing: it is not counted as a search.
                    if c.search && c.candidates > 0 {
                        st.hand_searches += 1;
                        st.hand_search_ms.push(c.ms);
                    }
                }
            }
            match done {
                Done::Find(seq, c, res) => found = Some((seq, c.ms, res)),
                Done::Check(seq, c, res) => self.checked(set.sequence, seq, c.ms, res),
                Done::Shape(ms, res) => {
                    let hand = match self.joint.as_mut() {
                        Some(t) => Some(&mut t.hand),
                        None => self.hand_built.as_mut(),
                    };
                    self.shape
                        .finish(set.sequence, ms, res, hand, &self.cfg.hand, self.stats);
                }
            }
        } else if replayed.is_some_and(|p| p.worker_taken == Some(true)) {
            tracing::warn!(
                "set {}: the recording took a hand worker result here, and this run has none: the fit departs from the recording",
                set.sequence
            );
        }
        if !(self.acquire && self.joint.is_none() && self.hand_init.is_none()) {
            return false;
        }
        let acquired = found.is_some_and(|(seq, ms, res)| self.found(set.sequence, seq, ms, res));
        if !self.acq_busy && self.hand_init.is_none() {
            self.send_search(set, parts);
        }
        acquired
    }

    /// A check's result: keep the track, or start again from the search's pose.
    fn checked(
        &mut self,
        now: u64,
        seq: u64,
        ms: f64,
        res: Result<dexrig_fit::acquire::Checked, dexrig_fit::acquire::NotAcquired>,
    ) {
        self.checks_left = self.checks_left.saturating_sub(1);
        self.next_check = now + CHECK_EVERY_SETS;
        match res {
            Ok(c)
                if self.joint.is_some()
                    && c.found.score + CHECK_MARGIN < c.tracked_score
                    && c.keypoint_gap_m > CHECK_GAP_M =>
            {
                // A search on a later view explains the points better than the track does:
                // the acquisition was wrong. Start again from the search's pose (refined on a
                // newer set, as any found hand).
                tracing::info!(
                    "set {seq}: a search scores {:.3} against the tracked hand's {:.3}, {:.0} mm apart ({ms:.0} ms): re-acquiring from it",
                    c.found.score,
                    c.tracked_score,
                    c.keypoint_gap_m * 1e3
                );
                self.drop_hand();
                self.to_refine = Some(c.found.pose);
                self.found_share = c.found.inlier_share;
                self.refines = 0;
                self.shape.discard_sets();
                if let Ok(mut st) = self.stats.lock() {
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

    /// The joint tracker gives the hand back; objects go on alone from their poses.
    fn drop_hand(&mut self) {
        if let Some(t) = self.joint.take() {
            self.object_health.clone_from(&t.object_health);
            for (k, h) in self.object_health.iter_mut().enumerate() {
                if self.parked[k] {
                    h.reset();
                }
            }
            self.hand_built = Some(t.hand);
        }
        self.parked.iter_mut().for_each(|p| *p = false);
        self.hand_init = None;
        self.hand_init_seq = None;
        self.hand_refresh = false;
    }

    /// A search's or refine's result; returns whether the hand is acquired.
    fn found(&mut self, now: u64, seq: u64, ms: f64, res: FindResult) -> bool {
        match res {
            Ok((a, false, scale)) => {
                tracing::info!(
                    "hand found in set {seq} in {ms:.0} ms at scale {scale:.2}: {:.0} % of the points near the hand end on it, RMS {:.1} mm, {} hypotheses; refining on set {now}",
                    a.inlier_share * 100.0,
                    a.rms_m * 1e3,
                    a.hypotheses,
                );
                self.found_scale = scale;
                self.to_refine = Some(a.pose);
                self.found_share = a.inlier_share;
                self.refines = 0;
                false
            }
            Ok((a, true, _)) if a.inlier_share < self.found_share - REFINE_SHARE_DROP => {
                // The refine explains the newer set much worse than the search did its own:
                // the hand moved out of the refine's reach. Search afresh.
                tracing::info!(
                    "refine on set {seq} kept {:.0} % of the points near the hand against the search's {:.0} %: searching again",
                    a.inlier_share * 100.0,
                    self.found_share * 100.0
                );
                self.refines = 0;
                self.hand_refresh = false;
                if let Ok(mut st) = self.stats.lock() {
                    st.hand_acquisition_failures += 1;
                }
                false
            }
            Ok((a, true, _)) if now > seq + 2 && self.refines < 3 => {
                // Still sets behind: refine again on a newer set.
                self.refines += 1;
                self.to_refine = Some(a.pose);
                false
            }
            Ok((a, true, _)) => {
                self.refines = 0;
                self.shape.sized(self.found_scale, self.stats);
                tracing::info!(
                    "hand acquired: refined on set {seq} in {ms:.0} ms, {:.0} % of the points near it on it, RMS {:.1} mm",
                    a.inlier_share * 100.0,
                    a.rms_m * 1e3
                );
                self.hand_init = Some(a.pose);
                self.hand_init_seq = Some(now);
                !std::mem::take(&mut self.hand_refresh)
            }
            Err(e) => {
                tracing::debug!("set {seq}: no hand acquired ({e:?}, {ms:.0} ms)");
                self.hand_refresh = false;
                if let Ok(mut st) = self.stats.lock() {
                    st.hand_acquisition_failures += 1;
                }
                false
            }
        }
    }

    /// The dense cloud the worker gets, and which of its points the tracked objects explain.
    fn worker_cloud(&self, parts: &[&[Vec3]], objects: &[Option<Pose>]) -> (Vec<Vec3>, Vec<bool>) {
        let tracked: Vec<(&MeshSdf, Pose)> = objects
            .iter()
            .enumerate()
            .filter_map(|(k, p)| p.map(|p| (&self.models.sdfs[k], p)))
            .collect();
        // The search gets its own cloud, at a fixed density: the tracker's budget goes down to
        // its floor on a slow machine, and at 1,500 points a set one search in six picked a
        // wrong hand in the sim (fit/examples/acquire_scales.rs).
        let dense = self.fusion.combine_fixed(parts, ACQUIRE_POINTS);
        let explained = dexrig_fit::acquire::explained_by(&dense, &tracked, 0.012);
        (dense, explained)
    }

    fn send_search(&mut self, set: &Set, parts: &[&[Vec3]]) {
        let (points, explained) = self.worker_cloud(parts, &self.object_poses);
        tracing::debug!(
            "set {}: hand search on {} cameras, {} points",
            set.sequence,
            set.present.count_ones(),
            parts.iter().map(|p| p.len()).sum::<usize>()
        );
        let job = Job::Find {
            seq: set.sequence,
            explained,
            points,
            refine: self.to_refine.take(),
            base: self.shape.search_base(),
            sizes: self.shape.search_sizes(),
        };
        if self.worker.send(job) {
            self.acq_busy = true;
        }
    }

    /// A new track is checked against fresh searches on later sets (off the critical path,
    /// as the search): a wrong acquisition fits its points well enough that no loss test
    /// fires.
    fn send_check(&mut self, set: &Set, parts: &[&[Vec3]]) {
        if !(self.acquire && !self.acq_busy && self.checks_left > 0)
            || set.sequence < self.next_check
        {
            return;
        }
        let objects = self.poses_now();
        let Some(t) = &self.joint else { return };
        let tracked = t.hand.pose;
        let (points, explained) = self.worker_cloud(parts, &objects);
        let job = Job::Check {
            seq: set.sequence,
            explained,
            points,
            tracked,
        };
        if self.worker.send(job) {
            self.acq_busy = true;
        }
    }

    /// A hand acquired [`HAND_WAIT_REFRESH_SETS`] ago that still waits for an object's pose
    /// goes back to the worker to be refined on a newer set.
    fn refresh_waiting_hand(&mut self, seq: u64) {
        if self.joint.is_some() || self.object_poses.iter().all(Option::is_some) {
            return;
        }
        let Some(at) = self.hand_init_seq else { return };
        if seq < at + HAND_WAIT_REFRESH_SETS || self.acq_busy {
            return;
        }
        if let Some(h) = self.hand_init.take() {
            self.hand_init_seq = None;
            self.to_refine = Some(h);
            self.refines = 0;
            self.hand_refresh = true;
        }
    }

    /// Builds the joint tracker once the hand has a starting pose; objects without one yet
    /// are parked in it until the detector poses them. Without a detector (objects from truth
    /// or the table initialiser) it waits for every object, as the objects' poses come at
    /// once there.
    fn build_joint_tracker(&mut self) {
        if self.joint.is_some()
            || (!self.detector.enabled() && !self.object_poses.iter().all(Option::is_some))
        {
            return;
        }
        let Some(h) = self.hand_init else { return };
        let shape = self.shape.report().shape;
        let hs = match self.hand_built.take() {
            Some(mut hs) => {
                hs.set_shape(&shape);
                hs.set_pose(h);
                hs
            }
            None => match HandState::with_shape(self.cfg.hand.model.clone(), &shape, h) {
                Ok(hs) => hs,
                Err(e) => {
                    tracing::error!("hand model: {e}");
                    return;
                }
            },
        };
        let models = self.models;
        for (k, p) in self.object_poses.iter().enumerate() {
            self.parked[k] = p.is_none();
        }
        let objs = self
            .object_poses
            .iter()
            .enumerate()
            .map(|(k, p)| ObjectState {
                sdf: &models.sdfs[k],
                grid: Some(&models.grids[k]),
                pose: p.unwrap_or(PARKED),
            })
            .collect();
        let mut t = JointTracker::new(hs, objs, self.opts);
        t.loss = self.loss;
        t.object_health.clone_from(&self.object_health);
        self.joint = Some(t);
    }

    /// Why sets are not (fully) fitted yet, once every 5 s while it lasts.
    fn log_waiting(&mut self, seq: u64) {
        if self.joint.is_some()
            || self
                .last_waiting_log
                .is_some_and(|t| self.clock.ms_since(t) < 5000.0)
        {
            return;
        }
        self.last_waiting_log = Some(self.clock.monotonic_ns());
        let unposed: Vec<&str> = self
            .cfg
            .objects
            .iter()
            .zip(&self.object_poses)
            .filter(|(_, p)| p.is_none())
            .map(|(o, _)| o.name.as_str())
            .collect();
        let hand_why = if self.hand_init.is_some() {
            "it starts once every object has a pose"
        } else if self.flags.init_from_truth {
            "no truth message received yet"
        } else {
            "searching: no arm entering the workspace fitted well yet"
        };
        let objects = if unposed.is_empty() {
            "objects tracked alone".to_owned()
        } else {
            format!(
                "objects without a pose yet ({}): {}",
                if self.flags.init_from_truth {
                    "no truth yet, and the table initialiser found no fitting cluster"
                } else {
                    "the detector is running or found none yet"
                },
                unposed.join(", ")
            )
        };
        tracing::info!("set {seq}: hand not tracked yet ({hand_why}); {objects}");
    }

    /// The joint solve (or objects alone while no hand is tracked).
    fn fit(&mut self, work: Work, r: &mut SetReport) {
        let n = self.cfg.objects.len();
        if let Some(t) = self.joint.as_mut() {
            // A re-initialised object pose (after loss) replaces the tracked one; a detected
            // one takes a parked object into the fit.
            for (k, o) in t.objects.iter_mut().enumerate() {
                if let Some(p) = self.object_poses[k] {
                    o.pose = p;
                    if std::mem::take(&mut self.parked[k]) {
                        if let Some(h) = t.object_health.get_mut(k) {
                            h.reset();
                        }
                    }
                }
            }
            t.opts.max_iterations = work.passes;
            let cloud = &self.cloud;
            let f = self.threads.install(|| t.update(cloud));
            r.hand_fit = Some(f.report.hand);
            r.object_fits = f.report.objects;
            r.hand_lost = f.hand_lost;
            r.objects_lost = f.objects_lost;
            r.passes = f.report.iterations;
            r.hand_conf = f.hand_verdict.confidence;
            r.object_conf = f.object_verdicts.iter().map(|v| v.confidence).collect();
            // A parked object has no pose to lose.
            for (k, parked) in self.parked.iter().enumerate() {
                if *parked {
                    if let Some(l) = r.objects_lost.get_mut(k) {
                        *l = false;
                    }
                    if let Some(c) = r.object_conf.get_mut(k) {
                        *c = 0.0;
                    }
                    if let Some(f) = r.object_fits.get_mut(k) {
                        *f = ModelFit::default();
                    }
                }
            }
            return;
        }
        // No hand yet: objects alone, warm-started from their last pose.
        let models = self.models;
        let mut objs: Vec<ObjectState<'_>> = self
            .object_poses
            .iter()
            .enumerate()
            .filter_map(|(k, p)| {
                p.map(|pose| ObjectState {
                    sdf: &models.sdfs[k],
                    grid: Some(&models.grids[k]),
                    pose,
                })
            })
            .collect();
        let o = JointOptions {
            max_iterations: work.passes,
            ..self.opts
        };
        let cloud = &self.cloud;
        let res = self
            .threads
            .install(|| solve_joint(None, &mut objs, cloud, &HandHistory::default(), &o));
        r.object_fits = vec![ModelFit::default(); n];
        r.objects_lost = vec![true; n];
        r.object_conf = vec![0.0; n];
        let mut it = objs.iter().zip(&res.objects);
        for k in 0..n {
            if self.object_poses[k].is_some() {
                if let Some((o, f)) = it.next() {
                    let v = self.object_health[k].judge_of(f, res.points, &self.loss);
                    if !v.lost {
                        self.object_poses[k] = Some(o.pose);
                    }
                    r.object_fits[k] = *f;
                    r.objects_lost[k] = v.lost;
                    r.object_conf[k] = v.confidence;
                }
            }
        }
        r.hand_fit = None;
        r.hand_lost = true;
        r.passes = res.iterations;
        r.hand_conf = 0.0;
    }

    /// Free space: a model that cameras see through, set after set, is lost whatever its
    /// residual says (depth measured more than 25 mm behind its surface).
    fn free_space(&mut self, set: &Set, r: &mut SetReport) {
        let cfg = self.cfg;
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
        if let Some(t) = &self.joint {
            let fs = dexrig_fit::freespace::free_space(&t.hand.posed.vertices, 4, &views, 0.025);
            self.free_run_hand = if seen_through(fs) {
                self.free_run_hand + 1
            } else {
                0
            };
            if self.free_run_hand >= cfg.solver.loss_sustain && !r.hand_lost {
                tracing::debug!(
                    "set {}: hand seen through ({:.0} % of {})",
                    set.sequence,
                    fs.share() * 100.0,
                    fs.checked
                );
                r.hand_lost = true;
            }
        }
        let poses_now = self.poses_now();
        for (k, pose) in poses_now.iter().enumerate() {
            let Some(pose) = pose else { continue };
            self.free_world.clear();
            self.free_world.extend(
                self.models.free_samples[k]
                    .iter()
                    .map(|v| pose.transform_point(&(*v).into()).coords),
            );
            let fs = dexrig_fit::freespace::free_space(&self.free_world, 1, &views, 0.025);
            self.free_run_obj[k] = if seen_through(fs) {
                self.free_run_obj[k] + 1
            } else {
                0
            };
            if self.free_run_obj[k] >= cfg.solver.loss_sustain {
                if let Some(l) = r.objects_lost.get_mut(k) {
                    *l = true;
                }
            }
        }
    }

    /// Loss handling: a model lost for `reinit_after` sets starts again. Returns the
    /// re-initialisations.
    fn handle_loss(&mut self, seq: u64, r: &SetReport) -> u64 {
        let cfg = self.cfg;
        let n = cfg.objects.len();
        let mut reinit = 0;
        for k in 0..n {
            if r.objects_lost.get(k).copied().unwrap_or(true) && r.objects[k].is_some() {
                self.lost_run_obj[k] += 1;
            } else {
                self.lost_run_obj[k] = 0;
            }
        }
        if self.joint.is_some() && r.hand_lost {
            self.lost_run_hand += 1;
        } else {
            self.lost_run_hand = 0;
        }
        self.object_poses.clone_from(&r.objects);
        for k in 0..n {
            if self.lost_run_obj[k] >= cfg.solver.reinit_after {
                self.lost_run_obj[k] = 0;
                tracing::info!(
                    "set {seq}: {} lost for {} sets in a row ({}); starting it again",
                    cfg.objects[k].name,
                    cfg.solver.reinit_after,
                    if self.free_run_obj[k] >= cfg.solver.loss_sustain {
                        "cameras see through it"
                    } else {
                        "its fit is bad or has no points"
                    }
                );
                // Back to the configured pose or truth (then the table initialiser), or none: the
                // detector poses it.
                self.object_health[k].reset();
                if let Some(t) = self.joint.as_mut() {
                    if let Some(h) = t.object_health.get_mut(k) {
                        h.reset();
                    }
                }
                self.object_poses[k] = if self.flags.init_from_truth {
                    None
                } else {
                    cfg.objects[k].initial
                };
                // The detector is asked (its pose replaces the lost one, or the configured one
                // when it explains the depth better).
                if self.detector.enabled() {
                    self.det_want[k] = true;
                }
                reinit += 1;
            }
        }
        if self.lost_run_hand >= cfg.solver.reinit_after && self.acquire {
            // No truth and no configured start: the hand is searched for again; objects go on
            // alone from their tracked poses.
            self.lost_run_hand = 0;
            if self.joint.is_some() {
                tracing::info!("set {seq}: hand lost; searching again");
                self.drop_hand();
                reinit += 1;
            }
        }
        if self.lost_run_hand >= cfg.solver.reinit_after {
            self.lost_run_hand = 0;
            let restart = if self.flags.init_from_truth {
                self.truth.map(|t| HandPose::from_params(&t.hand_params))
            } else {
                cfg.hand.initial_params.map(|p| HandPose::from_params(&p))
            };
            if let (Some(t), Some(h)) = (self.joint.as_mut(), restart) {
                t.hand.set_pose(h);
                t.hand_health.reset();
                reinit += 1;
            }
        }
        reinit
    }

    /// The subject's shape: collect this set if the hand is tracked well; estimate when
    /// enough are in and the worker is idle.
    fn shape_step(&mut self, parts: &[&[Vec3]], r: &SetReport) {
        if !self.estimate_shape {
            return;
        }
        let models = self.models;
        let objs: Vec<(&MeshSdf, Pose)> = r
            .objects
            .iter()
            .enumerate()
            .filter_map(|(k, p)| p.map(|p| (&models.sdfs[k], p)))
            .collect();
        let job = self.shape.observe(
            self.joint.as_ref().map(|t| crate::hand_shape::TrackedHand {
                state: &t.hand,
                lost: r.hand_lost,
                confidence: r.hand_conf,
                rms_m: r.hand_fit.map_or(f64::INFINITY, |f| f.rms_m),
            }),
            parts,
            &self.cfg.table,
            &objs,
            !self.acq_busy,
        );
        if let Some(job) = job {
            if self.worker.send(job) {
                self.acq_busy = true;
            } else {
                self.shape.not_sent();
            }
        }
    }

    fn pose_message(&self, set: &Set, r: &SetReport, msg: &mut PoseMessage) {
        let n = self.cfg.objects.len().min(MAX_POSE_OBJECTS);
        *msg = PoseMessage {
            object_count: n as u16,
            sequence: set.sequence,
            frame_slot: r.slot,
            capture_monotonic_ns: set.capture_ns,
            cameras_present: set.present,
            ..PoseMessage::default()
        };
        for k in 0..n {
            if let Some(p) = r.objects[k] {
                msg.object_poses[k] = xyzw_t(&p);
            }
            let lost = r.objects_lost.get(k).copied().unwrap_or(true);
            if let Some(f) = r.object_fits.get(k) {
                msg.object_quality[k] =
                    quality(f, lost, r.object_conf.get(k).copied().unwrap_or(0.0));
            }
        }
        if let (Some(t), Some(kp), Some(hf)) = (&self.joint, &r.keypoints, &r.hand_fit) {
            msg.hand_params = t.hand.pose.to_params();
            msg.keypoints = kp.map(|k| [k.x, k.y, k.z]);
            msg.hand_quality = quality(hf, r.hand_lost, r.hand_conf);
            msg.hand_state = if r.hand_lost {
                HAND_LOST
            } else {
                HAND_TRACKING
            };
        }
    }

    /// After the caller published `out.pose`: scores the set against truth, counts it,
    /// fills `out.log` with its recording's messages (when recording), and feeds its cost to
    /// the control loop.
    pub fn postprocess(&mut self, set: &Set, out: &mut TrackOutput) {
        let t_published = self.clock.monotonic_ns();
        // Scoring against truth: ADD-S over at most 500 vertices per object, timed apart so
        // the control loop does not charge it to the fit.
        let t_score0 = self.clock.monotonic_ns();
        let add_s_now = self.score(&out.report);
        let score_ms = self.clock.ms_since(t_score0);
        let received = set_received(set);
        self.count(
            set,
            &out.report,
            &out.pose,
            t_published,
            received,
            &add_s_now,
        );
        let snapshot = self
            .recorder
            .as_ref()
            .is_some_and(|r| r.snapshot_due(self.cfg, set))
            .then(|| {
                let unix = self
                    .recorder
                    .as_ref()
                    .map_or(0, |r| r.unix_ns(set.capture_ns));
                self.snapshot(set.sequence, unix)
            });
        if let Some(recorder) = &mut self.recorder {
            let view = TrackerView {
                cfg: self.cfg,
                flags: self.flags,
                serials: &self.serials,
                object_sdfs: &self.models.sdfs,
                cloud: &self.cloud,
                hand: self.joint.as_ref().map(|j| &j.hand),
                truth: self.truth.as_ref(),
                shape: self.shape.report(),
                detects: self.detector.enabled(),
                report: &out.report,
                pose: &out.pose,
                snapshot,
            };
            recorder.record(&view, set, received, &mut out.log);
        }
        // The control loop: this set's cost sets the next set's work. One-off work (the
        // table initialiser, building the tracker, collecting a set for the shape estimate)
        // and the scoring against truth are left out of it.
        let s = self.stamps;
        let t_end = self.clock.monotonic_ns();
        let ms = |a: u64, b: u64| b.saturating_sub(a) as f64 * 1e-6;
        let solve_ms = ms(s.solve0, s.solved);
        let init_ms = ms(s.fused, s.solve0);
        let overhead_ms =
            (ms(s.start, t_end) - solve_ms - init_ms - score_ms - s.shape_ms).max(0.0);
        // Capture → the newest frame's arrival, plus the set's wait in the mailbox: the time
        // before the tracker started, less the assembler's wait for a missing camera.
        let ingest_ms = ms(set.capture_ns, received) + ms(set.complete_ns, s.start);
        let r = &out.report;
        tracing::trace!(
            "set {}: solve {solve_ms:.2} ms, {} points × {} passes, overhead {overhead_ms:.2} ms, ingest {ingest_ms:.2} ms",
            set.sequence,
            r.fusion.points,
            r.passes
        );
        self.budget.observe(&crate::budget::Cost {
            solve_ms,
            points: r.fusion.points,
            passes: r.passes,
            overhead_ms,
            ingest_ms,
        });
    }

    fn score(&self, r: &SetReport) -> Vec<(usize, f64)> {
        let Some(t) = &self.truth else {
            return Vec::new();
        };
        (0..self.cfg.objects.len().min(usize::from(t.object_count)))
            .filter_map(|k| {
                let (est, tp) = (r.objects[k]?, from_xyzw_t(&t.object_poses[k])?);
                Some((
                    k,
                    dexrig_fit::metrics::add_s_sampled(&self.models.sdfs[k], &est, &tp, 500) * 1e3,
                ))
            })
            .collect()
    }

    fn count(
        &self,
        set: &Set,
        r: &SetReport,
        msg: &PoseMessage,
        t_published: u64,
        received: u64,
        add_s_now: &[(usize, f64)],
    ) {
        let s = self.stamps;
        let ms = |t: u64| t.saturating_sub(set.capture_ns) as f64 * 1e-6;
        let Ok(mut st) = self.stats.lock() else {
            return;
        };
        st.framesets_fitted += 1;
        st.stage("received", ms(received));
        st.stage("frameset_complete", ms(set.complete_ns));
        st.stage("fused", ms(s.fused));
        st.stage("solved", ms(s.solved));
        st.stage("pose_published", ms(t_published));
        st.fit_ms.push(r.fit_ms);
        st.fusion_ms
            .push(s.fused.saturating_sub(s.start) as f64 * 1e-6);
        st.tracker_ms
            .push(s.solved.saturating_sub(s.start) as f64 * 1e-6);
        st.points.push(r.fusion.points as f64);
        st.budget_now = r.work;
        if r.work.points < self.cfg.budget.max_points {
            st.budget_adapted_sets += 1;
        }
        st.reinits += r.reinits;
        let state = dexrig_contract::hand_state_name(msg.hand_state);
        st.hand_state = state;
        *st.hand_state_sets.entry(state).or_insert(0) += 1;
        if self.joint.is_some() && r.hand_lost {
            st.hand_lost += 1;
        }
        for (k, l) in r.objects_lost.iter().enumerate() {
            if *l {
                if let Some(c) = st.object_lost.get_mut(k) {
                    *c += 1;
                }
            }
        }
        if let Some(t) = &self.truth {
            for (k, e) in add_s_now {
                if let Some(v) = st.object_add_s_mm.get_mut(*k) {
                    v.push(*e);
                }
            }
            if let Some(kp) = &r.keypoints {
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
}

impl Tracker<'_> {
    /// The state to start again from after set `sequence`.
    pub fn snapshot(&self, sequence: u64, capture_unix_ns: u64) -> Snapshot {
        let objects = self
            .poses_now()
            .iter()
            .map(|p| p.map(|p| xyzw_t(&p)))
            .collect();
        let hand = match (&self.joint, self.hand_init()) {
            (Some(j), _) => Some(SnapshotHand {
                params: j.hand.pose.to_params().to_vec(),
                tracked: true,
            }),
            (None, Some(h)) => Some(SnapshotHand {
                params: h.to_params().to_vec(),
                tracked: false,
            }),
            (None, None) => None,
        };
        Snapshot {
            sequence,
            capture_unix_ns,
            objects,
            hand,
            hand_shape: self.shape.report().clone(),
        }
    }

    /// Starts from `s`: the objects at its poses, the hand (if it had one) at its pose with
    /// its shape; the joint tracker is built on the next set.
    ///
    /// # Errors
    /// A snapshot of another configuration (object count, hand parameters).
    pub fn restore(&mut self, s: &Snapshot) -> Result<(), TrackerError> {
        if s.objects.len() != self.cfg.objects.len() {
            return Err(TrackerError::Snapshot(format!(
                "{} objects, the configuration has {}",
                s.objects.len(),
                self.cfg.objects.len()
            )));
        }
        let hand = match &s.hand {
            Some(h) => {
                let p: [f64; 51] = h.params.as_slice().try_into().map_err(|_| {
                    TrackerError::Snapshot(format!(
                        "hand.params has {} values, not 51",
                        h.params.len()
                    ))
                })?;
                Some(HandPose::from_params(&p))
            }
            None => None,
        };
        let objects = s
            .objects
            .iter()
            .map(|p| p.as_ref().and_then(from_xyzw_t))
            .collect();
        self.restore_state(objects, hand, s.hand_shape.clone());
        Ok(())
    }
}

impl Drop for Tracker<'_> {
    fn drop(&mut self) {
        self.stop();
    }
}

/// The set's frame slot: the first present camera's device frame counter.
pub fn set_slot(set: &Set) -> u64 {
    set.frames
        .iter()
        .flatten()
        .map(|f| f.frame.header.device_frame_counter)
        .next()
        .unwrap_or(0)
}

/// The cameras' cropped points (m, table frame), present cameras only.
fn set_parts(set: &Set) -> Vec<&[Vec3]> {
    set.frames
        .iter()
        .flatten()
        .map(|a| a.frame.points.as_slice())
        .collect()
}

/// When the set's newest frame arrived (monotonic ns).
fn set_received(set: &Set) -> u64 {
    set.frames
        .iter()
        .flatten()
        .map(|f| f.receive_ns)
        .max()
        .unwrap_or(set.capture_ns)
}
