//! The object detector beside the tracker (issue [2/6]): global 6D detection
//! ([`dexrig_fit::detect`]) for objects without a pose (start-up, after loss) and the evidence
//! checks of tracked poses (render-and-compare, [`dexrig_fit::detect::verify`]), off the
//! tracking thread.
//!
//! A job carries one set's depth (copied), the tracked hand's vertices and the objects' poses
//! at that set; the worker builds the detection scene (world points with normals, the table
//! plane set apart, cropped to the workspace, points near the tracked hand removed), checks
//! every posed object's pose and detects the objects asked for (an object whose pose fails its
//! check on this job, when the tracker says it failed the checks before, is detected at once).
//! Objects are detected in configuration order, each on the points the other objects' poses
//! (tracked or just found) do not explain.
//!
//! Like the hand worker, it runs in a thread of its own (live) or in the tracker's thread when
//! the job is sent, its result delivered on the set the recording names (offline,
//! [`crate::tracker::WorkerMode::Lockstep`]), so `dexrig fit` reproduces a live run exactly.

use std::collections::HashMap;
use std::sync::Arc;

use dexrig_contract::clock::Clock;
use dexrig_fit::camera::Camera;
use dexrig_fit::detect::scene::{Plane, SceneOptions};
use dexrig_fit::detect::{
    detect, verify, DetectParams, DetectScene, Detection, Evidence, PpfModel,
};
use dexrig_fit::freespace::DepthView;
use dexrig_fit::math::{Pose, Vec3};
use dexrig_fit::sdf::MeshSdf;

use crate::config::Resolved;
use crate::lockstep::WorkerMode;

/// Scene points this close (m) to a tracked hand vertex are the hand's, not an object's.
/// Tighter than the table initialiser's 3 cm: a held object's surface lies within 1–2 cm of
/// the fingers, and the vertices of the hand mesh are a few mm apart.
const HAND_M: f64 = 0.015;
/// Scene points this close (m) to another object's surface are that object's.
const OTHER_OBJECT_M: f64 = 0.01;
/// A check says nothing with fewer visible (rendered, unoccluded) pixels than this: a pose
/// hidden by the hand or out of view is neither confirmed nor refused.
pub const MIN_VISIBLE: usize = 40;
/// A detection replaces a posed object only when its rank beats the pose's own by this share
/// (of the pose's rank, at least 20 pixels' worth) and it lies this far (ADD, m) from it.
const RANK_MARGIN: f64 = 0.1;
const REPLACE_GAP_M: f64 = 0.01;

/// What to do with an object in a job.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Want {
    /// Check its pose (if it has one) only.
    Check,
    /// Check it, and detect it if this check fails too.
    DetectIfBad,
    /// Detect it.
    Detect,
}

/// One camera's depth of the job's set (copied off the set).
pub struct OwnedDepth {
    /// Camera index (configuration order).
    pub camera: usize,
    /// Depth values, row-major.
    pub depth: Vec<u16>,
    /// Values per row.
    pub stride_px: usize,
    /// Metres per unit.
    pub unit_m: f64,
}

/// A detector job.
pub struct DetectJob {
    /// The set it was made from.
    pub seq: u64,
    /// The present cameras' depth.
    pub depth: Vec<OwnedDepth>,
    /// The tracked hand's vertices (m, world); empty without a tracked hand.
    pub hand: Vec<Vec3>,
    /// Per object: its pose at the set.
    pub poses: Vec<Option<Pose>>,
    /// Per object: what to do.
    pub want: Vec<Want>,
}

/// One object's result.
#[derive(Debug, Clone, Copy, Default)]
pub struct ObjectResult {
    /// The evidence for the pose the job carried (on the scene detection used, when it ran).
    pub checked: Option<Evidence>,
    /// The detection ran, in this many ms.
    pub detect_ms: Option<f64>,
    /// Its best detection.
    pub found: Option<Detection>,
}

impl ObjectResult {
    /// Whether the pose's check failed: enough of it visible, and free space violated or
    /// too little of the visible surface supported.
    pub fn bad(&self, p: &DetectParams) -> bool {
        self.checked.is_some_and(|e| check_failed(&e, p))
    }

    /// The detection, if it should replace the pose the job carried (`None`: no pose then,
    /// any detection is taken).
    pub fn replacement(&self, sdf: &MeshSdf, had_pose: Option<Pose>) -> Option<Detection> {
        let d = self.found?;
        let (Some(pose), Some(ev)) = (had_pose, self.checked) else {
            return Some(d);
        };
        let own = ev.rank();
        let better = d.evidence.rank() > own + (RANK_MARGIN * own.abs()).max(20.0);
        // ADD, not ADD-S: a box a quarter turn off is only a few mm off by ADD-S. A pose
        // onto a symmetry of the tracked one is apart, and it ranks no better.
        let v = sdf.vertices();
        let sample: Vec<Vec3> = v.iter().step_by((v.len() / 300).max(1)).copied().collect();
        let apart = dexrig_fit::metrics::add(&sample, &d.pose, &pose) > REPLACE_GAP_M;
        (better && apart).then_some(d)
    }
}

/// The check's verdict on `e` (see [`ObjectResult::bad`]).
pub fn check_failed(e: &Evidence, p: &DetectParams) -> bool {
    e.visible() >= MIN_VISIBLE
        && (e.violation() > p.max_violation || e.support() < p.min_support || e.below_plane > 0.05)
}

/// A finished job.
pub struct DetectDone {
    /// The set the job was made from.
    pub seq: u64,
    /// Per object (configuration order).
    pub objects: Vec<ObjectResult>,
    /// The whole job (ms).
    pub ms: f64,
}

/// What runs the jobs: every object's PPF model and distance, the cameras, the workspace.
pub struct DetectRunner {
    objects: Vec<(PpfModel, MeshSdf)>,
    cameras: Vec<Camera>,
    table_inv: Pose,
    /// The table top (the configured table frame's z = 0 plane, normal along its +z).
    table_plane: Plane,
    ws_min: Vec3,
    ws_max: Vec3,
    scene: SceneOptions,
    /// The detector's parameters.
    pub params: DetectParams,
    pool: rayon::ThreadPool,
    clock: Arc<dyn Clock>,
}

/// Why the detector could not be built.
#[derive(Debug, thiserror::Error)]
pub enum DetectWorkerError {
    /// An object's model.
    #[error("object {0}: {1}")]
    Model(String, String),
    /// Its thread or pool.
    #[error("detector thread: {0}")]
    Thread(String),
}

impl DetectRunner {
    /// Builds every object's PPF model (about 0.2 s for a 20 cm object) and distance, and a
    /// pool of `threads` threads; `background`: they run at the workers' lower priority
    /// ([`crate::worker_pace::WORKER_NICE`]), beside a live tracker.
    ///
    /// # Errors
    /// A mesh the detector cannot sample.
    pub fn new(
        cfg: &Resolved,
        threads: usize,
        background: bool,
        clock: Arc<dyn Clock>,
    ) -> Result<Self, DetectWorkerError> {
        let params = DetectParams::default();
        let mut objects = Vec::with_capacity(cfg.objects.len());
        for o in &cfg.objects {
            let t0 = clock.monotonic_ns();
            let m = PpfModel::build(&o.mesh, &o.name, &params)
                .map_err(|e| DetectWorkerError::Model(o.name.clone(), e.to_string()))?;
            let sdf = MeshSdf::new(&o.mesh, &o.name)
                .map_err(|e| DetectWorkerError::Model(o.name.clone(), e.to_string()))?;
            tracing::info!(
                "detector {}: {} samples, {} pairs, built in {:.0} ms",
                o.name,
                m.points().len(),
                m.entry_count(),
                clock.ms_since(t0)
            );
            objects.push((m, sdf));
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads.max(1))
            .thread_name(|i| format!("detect-{i}"))
            .start_handler(move |_| {
                if background {
                    crate::worker_pace::lower_this_thread();
                }
            })
            .build()
            .map_err(|e| DetectWorkerError::Thread(e.to_string()))?;
        Ok(Self {
            objects,
            cameras: cfg.cameras.clone(),
            table_inv: cfg.table.inverse(),
            table_plane: {
                let n = cfg.table.rotation * Vec3::z();
                Plane {
                    normal: n,
                    offset: n.dot(&cfg.table.translation.vector),
                }
            },
            ws_min: Vec3::from(cfg.workspace.min),
            ws_max: Vec3::from(cfg.workspace.max),
            scene: SceneOptions {
                min_depth_m: cfg.workspace.min_depth_m,
                max_depth_m: cfg.workspace.max_depth_m,
                ..SceneOptions::default()
            },
            params,
            pool,
            clock,
        })
    }

    /// Per object (configuration order): the size of its PPF table (entries), which its
    /// detection's cost grows with.
    pub fn costs(&self) -> Vec<usize> {
        self.objects.iter().map(|(m, _)| m.entry_count()).collect()
    }

    /// Runs a job.
    pub fn run(&self, job: &DetectJob) -> DetectDone {
        let t0 = self.clock.monotonic_ns();
        let objects = self.pool.install(|| self.run_job(job));
        DetectDone {
            seq: job.seq,
            objects,
            ms: self.clock.ms_since(t0),
        }
    }

    fn run_job(&self, job: &DetectJob) -> Vec<ObjectResult> {
        let n = self.objects.len();
        let views: Vec<DepthView<'_>> = job
            .depth
            .iter()
            .filter_map(|d| {
                Some(DepthView {
                    camera: self.cameras.get(d.camera)?,
                    depth: &d.depth,
                    stride_px: d.stride_px,
                    unit_m: d.unit_m,
                })
            })
            .collect();
        let mut out = vec![ObjectResult::default(); n];
        if views.is_empty() {
            return out;
        }
        // The checks: the views and the configured table only (no points are needed).
        let mut coarse = DetectScene::from_views_where(
            &views,
            &SceneOptions {
                remove_plane: false,
                ..self.scene
            },
            |_| false,
        );
        coarse.plane = Some(self.table_plane);
        let mut detect_k = vec![false; n];
        for k in 0..n.min(job.poses.len()) {
            let want = job.want.get(k).copied().unwrap_or(Want::Check);
            if let Some(p) = job.poses[k] {
                let (m, sdf) = &self.objects[k];
                out[k].checked = Some(verify(m, sdf, &p, &coarse, &self.params));
            }
            detect_k[k] = match want {
                Want::Detect => true,
                Want::DetectIfBad => out[k].bad(&self.params),
                Want::Check => false,
            };
        }
        if !detect_k.contains(&true) {
            return out;
        }
        drop(coarse);
        // The detection scene: more points with several views, fewer per view.
        let stride = if views.len() > 2 { 4 } else { 2 };
        // Cropped to the workspace (and off the tracked hand) before the normals are
        // fitted; the table is the configured one, not searched for (the crop leaves it out).
        let (inv, lo, hi) = (self.table_inv, self.ws_min, self.ws_max);
        let hand = PointGrid::new(&job.hand, HAND_M);
        let mut scene = DetectScene::from_views_where(
            &views,
            &SceneOptions {
                pixel_stride: stride,
                remove_plane: false,
                ..self.scene
            },
            |p| {
                let q = inv.transform_point(&(*p).into()).coords;
                q.x >= lo.x
                    && q.y >= lo.y
                    && q.z >= lo.z
                    && q.x <= hi.x
                    && q.y <= hi.y
                    && q.z <= hi.z
                    && !hand.near(p)
            },
        );
        scene.plane = Some(self.table_plane);
        // Poses that explain points: the job's, less those being detected; then each found.
        let mut explained: Vec<Option<Pose>> = (0..n)
            .map(|k| {
                if detect_k[k] {
                    None
                } else {
                    job.poses.get(k).copied().flatten()
                }
            })
            .collect();
        for k in 0..n {
            if !detect_k[k] {
                continue;
            }
            let t0 = self.clock.monotonic_ns();
            let mut sk = scene.clone();
            let others: Vec<(usize, Pose)> = explained
                .iter()
                .enumerate()
                .filter(|(j, p)| *j != k && p.is_some())
                .filter_map(|(j, p)| p.map(|p| (j, p)))
                .collect();
            if !others.is_empty() {
                sk.retain(|p| {
                    !others.iter().any(|(j, pose)| {
                        let q = pose.inverse_transform_point(&(*p).into()).coords;
                        self.objects[*j]
                            .1
                            .closest_within(&q, OTHER_OBJECT_M)
                            .is_some()
                    })
                });
            }
            let (m, sdf) = &self.objects[k];
            let found = detect(m, sdf, &sk, &self.params).into_iter().next();
            if let Some(p) = job.poses.get(k).copied().flatten() {
                // The pose's own evidence on the same scene as the detection's.
                out[k].checked = Some(verify(m, sdf, &p, &sk, &self.params));
            }
            out[k].found = found;
            out[k].detect_ms = Some(self.clock.ms_since(t0));
            if let Some(d) = found {
                explained[k] = Some(d.pose);
            }
        }
        out
    }
}

/// Points hashed on a grid of `r` (m): which query lies within `r` of one of them.
struct PointGrid {
    r: f64,
    cells: HashMap<(i64, i64, i64), Vec<Vec3>>,
}

impl PointGrid {
    fn new(points: &[Vec3], r: f64) -> Self {
        let mut cells: HashMap<(i64, i64, i64), Vec<Vec3>> = HashMap::new();
        for p in points {
            cells.entry(Self::cell(p, r)).or_default().push(*p);
        }
        Self { r, cells }
    }

    fn cell(p: &Vec3, r: f64) -> (i64, i64, i64) {
        (
            (p.x / r).floor() as i64,
            (p.y / r).floor() as i64,
            (p.z / r).floor() as i64,
        )
    }

    fn near(&self, p: &Vec3) -> bool {
        if self.cells.is_empty() {
            return false;
        }
        let (x, y, z) = Self::cell(p, self.r);
        let r2 = self.r * self.r;
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    if let Some(c) = self.cells.get(&(x + dx, y + dy, z + dz)) {
                        if c.iter().any(|q| (q - p).norm_squared() <= r2) {
                            return true;
                        }
                    }
                }
            }
        }
        false
    }
}

/// The detector: a thread (live) or run in place (lockstep).
pub enum DetectWorker {
    /// No detector (`--init-from-truth`).
    None,
    /// A thread of its own.
    Thread {
        /// Jobs.
        tx: crossbeam_channel::Sender<DetectJob>,
        /// Results.
        rx: crossbeam_channel::Receiver<DetectDone>,
        /// Detached on stop: it ends by itself once its channels close.
        _thread: std::thread::JoinHandle<()>,
    },
    /// In lockstep with the tracker ([`crate::lockstep`]): on a thread of its own, each result
    /// taken on the set the recording names.
    Lockstep {
        /// The thread.
        worker: crate::lockstep::Lockstep<DetectJob, DetectDone>,
        /// The runner's parameters.
        params: DetectParams,
    },
}

impl DetectWorker {
    /// Starts the worker on `runner`.
    ///
    /// # Errors
    /// The thread could not be spawned.
    pub fn start(mode: WorkerMode, runner: DetectRunner) -> Result<Self, DetectWorkerError> {
        Ok(match mode {
            WorkerMode::Lockstep => Self::Lockstep {
                params: runner.params,
                worker: crate::lockstep::Lockstep::start("object-detect", move |job: DetectJob| {
                    runner.run(&job)
                })
                .map_err(|e| DetectWorkerError::Thread(e.to_string()))?,
            },
            WorkerMode::Thread => {
                let (tx, job_rx) = crossbeam_channel::bounded::<DetectJob>(1);
                let (res_tx, rx) = crossbeam_channel::bounded::<DetectDone>(1);
                let thread = std::thread::Builder::new()
                    .name("object-detect".into())
                    .spawn(move || {
                        crate::worker_pace::lower_this_thread();
                        while let Ok(job) = job_rx.recv() {
                            if res_tx.send(runner.run(&job)).is_err() {
                                break;
                            }
                        }
                    })
                    .map_err(|e| DetectWorkerError::Thread(e.to_string()))?;
                Self::Thread {
                    tx,
                    rx,
                    _thread: thread,
                }
            }
        })
    }

    /// Whether there is a detector.
    pub fn enabled(&self) -> bool {
        !matches!(self, Self::None)
    }

    /// The detector's parameters.
    pub fn params(&self) -> DetectParams {
        match self {
            Self::Lockstep { params, .. } => *params,
            _ => DetectParams::default(),
        }
    }

    /// Hands the worker a job; false when it could not take it.
    pub fn send(&mut self, job: DetectJob) -> bool {
        match self {
            Self::None => false,
            Self::Thread { tx, .. } => tx.try_send(job).is_ok(),
            Self::Lockstep { worker, .. } => worker.send(job),
        }
    }

    /// The finished job's result, if there is one to take on this set (`taken`: what the
    /// recording says of this set; `None`: not recorded, take it on the set after the job).
    pub fn take(&mut self, taken: Option<bool>) -> Option<DetectDone> {
        match self {
            Self::None => None,
            Self::Thread { rx, .. } => rx.try_recv().ok(),
            Self::Lockstep { worker, .. } => worker.take(taken),
        }
    }

    /// Forgets a lockstep result not yet taken (a snapshot restored).
    pub fn forget(&mut self) {
        if let Self::Lockstep { worker, .. } = self {
            worker.forget();
        }
    }

    /// Closes the channels (the thread's loop ends after its job in flight).
    pub fn stop(&mut self) {
        *self = Self::None;
    }
}
