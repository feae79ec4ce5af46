//! The daemon's configuration (TOML), and its validation into a [`Resolved`] setup with every
//! mesh loaded and every camera calibrated. Errors name the file and the key or value.
//!
//! ```toml
//! [services]
//! rig = "lab1"                 # prefix of every service name ("" = none)
//!
//! [cameras]
//! rig_file = "rig.toml"        # dexrig rig file: serials + DexYCB calibration (see dexrig-capture)
//! # sim = 8                    # or: the built-in simulated ring rig (serials sim00 …)
//!
//! [workspace]                  # crop box, table frame (m)
//! min = [-0.35, -0.35, 0.005]
//! max = [0.35, 0.35, 0.5]
//!
//! [[object]]
//! name = "mustard"
//! mesh = "/data/ycb/006_mustard_bottle/textured_simple.obj"   # or builtin = "cylinder"
//! units = "m"
//! ycb_id = 5
//! initial = { translation = [0.0, 0.0, 0.0], rotation_xyzw = [0.0, 0.0, 0.0, 1.0] }
//!
//! [hand]
//! side = "right"
//! model = "builtin"            # builtin | mano (file = converted MANO JSON) | gltf (file = WebXR .glb)
//! betas = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
//! shape_file = "subject-07.json" # loaded if it exists (shape frozen), else written once estimated
//! estimate_shape = true         # estimate the subject's shape from the first tracked sets
//!
//! [solver]
//! max_points = 20000          # the control loop lowers it (to min_points) on a slow machine
//! min_points = 1500
//!
//! [logging]
//! dir = "/var/lib/dexrig"
//! depth_every = 3             # 1 to fit the recording again offline (`dexrig fit`)
//! snapshot_s = 10.0           # the tracker's state on /fit/state, for `dexrig fit --from-s`
//! ```

use std::path::{Path, PathBuf};

use dexrig_fit::camera::Camera;
use dexrig_fit::hand::{default_hand, HandModel, HandShape, Side};
use dexrig_fit::math::{Pose, Vec3};
use dexrig_fit::mesh::shapes::builtin;
use dexrig_fit::mesh::{load_mesh_repaired, Mesh, MeshUnits};

/// Configuration errors; each names the file and the key or value.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read. The cause is part of the message (and not also a
    /// `source()`, so `{:#}` chains do not print it twice).
    #[error("{path}: {cause}")]
    Io {
        /// File.
        path: String,
        /// Cause.
        cause: std::io::Error,
    },
    /// The file is not a regular file, is over [`MAX_CONFIG_BYTES`], or cannot be opened or
    /// read ([`dexrig_files`]'s rule; the message names the file, and there is no `source()`).
    #[error(transparent)]
    File(dexrig_files::FileError),
    /// TOML syntax, an unknown key, or a value of the wrong type.
    #[error("{path}: {message}")]
    Parse {
        /// File.
        path: String,
        /// toml's message (names the key and line).
        message: String,
    },
    /// A value that parses but is not usable.
    #[error("{path}: key '{key}': {message}")]
    Value {
        /// File.
        path: String,
        /// Key, e.g. `object[1].mesh`.
        key: String,
        /// What is wrong.
        message: String,
    },
    /// The cameras' rig file or calibration.
    #[error("{path}: [cameras]: {cause}")]
    Rig {
        /// Config file.
        path: String,
        /// The calibration error (names its own file and camera; in the message, not also a
        /// `source()`).
        cause: dexrig_rig::calibration::CalibrationError,
    },
}

/// The TOML file.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConfigFile {
    /// `[services]`.
    #[serde(default)]
    pub services: ServicesSection,
    /// `[cameras]`.
    pub cameras: CamerasSection,
    /// `[workspace]`.
    #[serde(default)]
    pub workspace: WorkspaceSection,
    /// `[[object]]`.
    #[serde(default, rename = "object")]
    pub objects: Vec<ObjectSection>,
    /// `[hand]`.
    #[serde(default)]
    pub hand: HandSection,
    /// `[solver]`.
    #[serde(default)]
    pub solver: SolverSection,
    /// `[ingest]`.
    #[serde(default)]
    pub ingest: IngestSection,
    /// `[logging]`.
    #[serde(default)]
    pub logging: LoggingSection,
}

/// `[services]`: service names.
#[derive(Debug, Clone, PartialEq, Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServicesSection {
    /// Rig id prefixed to every service name (overrides the rig file's `rig.id`).
    pub rig: Option<String>,
}

/// `[cameras]`: exactly one of `rig_file`, `inline` and `sim`.
#[derive(Debug, Clone, PartialEq, Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CamerasSection {
    /// A dexrig rig file (serials + DexYCB intrinsics/extrinsics), relative to this file.
    pub rig_file: Option<PathBuf>,
    /// A rig file's content inline (`[cameras.inline.rig]`, `[[cameras.inline.camera]]`;
    /// its paths relative to this file), as `dexrig import-dexycb` writes it into a
    /// recording's configuration.
    pub inline: Option<dexrig_rig::calibration::RigFile>,
    /// The first `sim` cameras of the built-in simulated ring rig (1–8).
    pub sim: Option<usize>,
    /// Frame rate (Hz); default: the rig file's, or 30 for sim.
    pub fps: Option<f64>,
}

/// `[workspace]`: the crop box in the table frame (m).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorkspaceSection {
    /// Lower corner (m, table frame).
    #[serde(default = "default_ws_min")]
    pub min: [f64; 3],
    /// Upper corner (m, table frame).
    #[serde(default = "default_ws_max")]
    pub max: [f64; 3],
    /// Nearest valid depth (m, camera frame).
    #[serde(default = "default_min_depth")]
    pub min_depth_m: f64,
    /// Farthest valid depth (m, camera frame).
    #[serde(default = "default_max_depth")]
    pub max_depth_m: f64,
    /// Take every n-th pixel in each direction when back-projecting.
    #[serde(default = "default_pixel_stride")]
    pub pixel_stride: usize,
    /// Drop pixels on a depth step larger than this (m) between 4-neighbours: the flying
    /// pixels stereo depth puts at silhouettes, between foreground and background. 0 keeps
    /// them. Default 0.01.
    #[serde(default = "default_edge_step")]
    pub edge_step_m: f64,
}

fn default_ws_min() -> [f64; 3] {
    [-0.35, -0.35, 0.008]
}
fn default_ws_max() -> [f64; 3] {
    [0.35, 0.35, 0.5]
}
fn default_min_depth() -> f64 {
    0.2
}
fn default_max_depth() -> f64 {
    2.0
}
fn default_pixel_stride() -> usize {
    2
}
fn default_edge_step() -> f64 {
    0.01
}

impl Default for WorkspaceSection {
    fn default() -> Self {
        Self {
            min: default_ws_min(),
            max: default_ws_max(),
            min_depth_m: default_min_depth(),
            max_depth_m: default_max_depth(),
            pixel_stride: default_pixel_stride(),
            edge_step_m: default_edge_step(),
        }
    }
}

/// A pose in the config: translation (m) and quaternion x, y, z, w.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseSection {
    /// Translation (m).
    pub translation: [f64; 3],
    /// Rotation quaternion x, y, z, w (normalised on load).
    #[serde(default = "identity_q")]
    pub rotation_xyzw: [f64; 4],
}

fn identity_q() -> [f64; 4] {
    [0.0, 0.0, 0.0, 1.0]
}

/// `[[object]]`.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectSection {
    /// Name (unique; used in topics and frames).
    pub name: String,
    /// Mesh file (OBJ/PLY), relative to the config file.
    pub mesh: Option<PathBuf>,
    /// Or a built-in shape: `box`, `cylinder`, `sphere`.
    pub builtin: Option<String>,
    /// Mesh units: `m` (YCB) or `mm` (BOP).
    #[serde(default = "default_units")]
    pub units: String,
    /// YCB id (1–21), informational.
    pub ycb_id: Option<u32>,
    /// Initial `T_world_object`; absent: the automatic table initialiser (or truth).
    pub initial: Option<PoseSection>,
}

fn default_units() -> String {
    "m".into()
}

/// `[hand]`.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HandSection {
    /// `right` or `left`.
    #[serde(default = "default_side")]
    pub side: String,
    /// `builtin` (the generated default hand), `mano` (a MANO JSON file from
    /// `scripts/mano_pkl_to_json.py`), or `gltf` (a WebXR skinned hand, `.glb`).
    #[serde(default = "default_model")]
    pub model: String,
    /// Model file for `mano` or `gltf`, relative to the config file.
    pub file: Option<PathBuf>,
    /// The subject's hand size: the model is scaled uniformly about the wrist (0.5–2).
    #[serde(default = "default_scale")]
    pub scale: f64,
    /// Shape coefficients.
    #[serde(default)]
    pub betas: [f64; 10],
    /// Initial 51 pose parameters; absent: the hand starts when truth arrives
    /// (`--init-from-truth`) and is not tracked otherwise.
    pub initial_params: Option<Vec<f64>>,
    /// The subject's hand shape (JSON, relative to the config file): loaded when it exists
    /// (the shape is then frozen and not estimated), else written once the shape is estimated.
    pub shape_file: Option<PathBuf>,
    /// Estimate the subject's shape from the first tracked sets (default true).
    #[serde(default = "default_true")]
    pub estimate_shape: bool,
}

fn default_true() -> bool {
    true
}

fn default_scale() -> f64 {
    1.0
}
fn default_side() -> String {
    "right".into()
}
fn default_model() -> String {
    "builtin".into()
}

impl Default for HandSection {
    fn default() -> Self {
        Self {
            side: default_side(),
            model: default_model(),
            file: None,
            scale: 1.0,
            betas: [0.0; 10],
            initial_params: None,
            shape_file: None,
            estimate_shape: true,
        }
    }
}

/// `[solver]`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SolverSection {
    /// The old name of `max_points` (kept; giving both with different values is an error).
    #[serde(default)]
    pub points: Option<usize>,
    /// Most points of the fused cloud (the budget on a machine that keeps up). Default 20,000.
    #[serde(default)]
    pub max_points: Option<usize>,
    /// Fewest points the control loop may lower the budget to. Default 1500.
    #[serde(default = "default_min_points")]
    pub min_points: usize,
    /// Most LM passes (linearisations) per set. Default 4.
    #[serde(default = "default_max_passes")]
    pub max_passes: usize,
    /// Fewest LM passes the control loop may lower the cap to. Default 2.
    #[serde(default = "default_min_passes")]
    pub min_passes: usize,
    /// Adapt points and passes to the machine's speed (the control loop of
    /// [`crate::budget`]). `false`: every set at `max_points` and `max_passes`.
    #[serde(default = "default_adaptive")]
    pub adaptive: bool,
    /// The share of the frame period the tracker aims to use per set (0.1–1). Default 0.8.
    #[serde(default = "default_target_load")]
    pub target_load: f64,
    /// Starting voxel size of the budget search (m).
    #[serde(default = "default_voxel")]
    pub voxel_m: f64,
    /// Solver threads; 0 = one per CPU (results do not depend on it).
    #[serde(default = "default_threads")]
    pub threads: usize,
    /// Pose-prior weight.
    #[serde(default = "default_prior")]
    pub prior: f64,
    /// Loss of track: fewer associated points than this is no evidence at all (lost at once).
    #[serde(default = "default_min_inliers")]
    pub min_inliers: usize,
    /// Loss of track: an RMS residual above this (mm) is bad whatever the model's history.
    #[serde(default = "default_max_rms_mm")]
    pub max_rms_mm: f64,
    /// Loss of track: bad when the RMS exceeds this × the model's own running RMS (+ 1 mm).
    #[serde(default = "default_loss_rise")]
    pub loss_rise: f64,
    /// Loss of track: bad when the inliers fall below this × the model's running count.
    #[serde(default = "default_loss_collapse")]
    pub loss_collapse: f64,
    /// Loss of track: bad this many sets in a row is lost.
    #[serde(default = "default_loss_sustain")]
    pub loss_sustain: u32,
    /// Re-initialise a model after this many consecutive lost frames.
    #[serde(default = "default_reinit")]
    pub reinit_after: u32,
}

/// Default `[solver] max_points`.
pub const DEFAULT_MAX_POINTS: usize = 20_000;

fn default_min_points() -> usize {
    1500
}
fn default_max_passes() -> usize {
    dexrig_fit::joint::JointOptions::default().max_iterations
}
fn default_min_passes() -> usize {
    2
}
fn default_adaptive() -> bool {
    true
}
fn default_target_load() -> f64 {
    0.8
}
fn default_voxel() -> f64 {
    0.002
}
fn default_threads() -> usize {
    0
}
fn default_prior() -> f64 {
    dexrig_fit::joint::JointWeights::default().prior
}
fn default_min_inliers() -> usize {
    dexrig_fit::joint::LossThresholds::default().min_inliers
}
fn default_max_rms_mm() -> f64 {
    dexrig_fit::joint::LossThresholds::default().max_rms_m * 1e3
}
fn default_loss_rise() -> f64 {
    dexrig_fit::joint::LossThresholds::default().rise
}
fn default_loss_collapse() -> f64 {
    dexrig_fit::joint::LossThresholds::default().collapse
}
fn default_loss_sustain() -> u32 {
    dexrig_fit::joint::LossThresholds::default().sustain
}
fn default_reinit() -> u32 {
    5
}

impl Default for SolverSection {
    fn default() -> Self {
        Self {
            points: None,
            max_points: None,
            min_points: default_min_points(),
            max_passes: default_max_passes(),
            min_passes: default_min_passes(),
            adaptive: default_adaptive(),
            target_load: default_target_load(),
            voxel_m: default_voxel(),
            threads: default_threads(),
            prior: default_prior(),
            min_inliers: default_min_inliers(),
            max_rms_mm: default_max_rms_mm(),
            loss_rise: default_loss_rise(),
            loss_collapse: default_loss_collapse(),
            loss_sustain: default_loss_sustain(),
            reinit_after: default_reinit(),
        }
    }
}

/// `[ingest]`: the frame-set assembler.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IngestSection {
    /// How long after its first frame arrives a set waits for the others (ms); default: 0.6 of
    /// a frame period.
    pub deadline_ms: Option<f64>,
    /// A camera silent for this long is reported absent (ms).
    #[serde(default)]
    pub absent_after_ms: Option<f64>,
}

/// `[logging]`: the MCAP recording.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoggingSection {
    /// Record at all.
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Folder of the recordings (relative to the working directory).
    #[serde(default = "default_dir")]
    pub dir: PathBuf,
    /// File name of the first file (later ones after rotation get `-001`, `-002`, …); default
    /// `dexrig-<unix seconds>.mcap`.
    pub file: Option<String>,
    /// Record raw depth (`/cam/<serial>/depth`).
    #[serde(default = "yes")]
    pub depth: bool,
    /// Record the depth of every n-th frame set.
    #[serde(default = "default_depth_every")]
    pub depth_every: u32,
    /// Record the fused cloud (`/fit/points`).
    #[serde(default = "yes")]
    pub points: bool,
    /// Record the meshes at their fitted poses (`/fit/scene`).
    #[serde(default = "yes")]
    pub scene: bool,
    /// Messages the logger queue holds before it drops (counted).
    #[serde(default = "default_queue")]
    pub queue: usize,
    /// Start a new file after this many MB.
    #[serde(default = "default_rotate_mb")]
    pub rotate_mb: u64,
    /// Start a new file after this many seconds.
    #[serde(default = "default_rotate_s")]
    pub rotate_s: u64,
    /// `zstd` (level 1), `lz4` or `none`.
    #[serde(default = "default_compression")]
    pub compression: String,
    /// Record the tracker's state (`/fit/state`) every this many seconds of capture time, so
    /// `dexrig fit --from-s` can start in the middle of the recording.
    #[serde(default = "default_snapshot_s")]
    pub snapshot_s: f64,
}

fn yes() -> bool {
    true
}
fn default_dir() -> PathBuf {
    PathBuf::from(".")
}
fn default_depth_every() -> u32 {
    3
}
fn default_queue() -> usize {
    256
}
fn default_rotate_mb() -> u64 {
    4096
}
fn default_rotate_s() -> u64 {
    3600
}
fn default_snapshot_s() -> f64 {
    10.0
}
fn default_compression() -> String {
    "lz4".into()
}

impl Default for LoggingSection {
    fn default() -> Self {
        Self {
            enabled: true,
            dir: default_dir(),
            file: None,
            depth: true,
            depth_every: default_depth_every(),
            points: true,
            scene: true,
            queue: default_queue(),
            rotate_mb: default_rotate_mb(),
            rotate_s: default_rotate_s(),
            compression: default_compression(),
            snapshot_s: default_snapshot_s(),
        }
    }
}

/// A configured object, mesh loaded.
#[derive(Debug, Clone)]
pub struct ObjectSpec {
    /// Name.
    pub name: String,
    /// Mesh (m, object frame).
    pub mesh: Mesh,
    /// The mesh file it was read from (`None`: built in).
    pub mesh_path: Option<PathBuf>,
    /// The units of the mesh file.
    pub units: MeshUnits,
    /// YCB id.
    pub ycb_id: Option<u32>,
    /// Initial `T_world_object`.
    pub initial: Option<Pose>,
}

/// The configured hand, model loaded.
#[derive(Debug, Clone)]
pub struct HandSpec {
    /// Model.
    pub model: HandModel,
    /// Shape.
    pub betas: [f64; 10],
    /// Initial 51 parameters.
    pub initial_params: Option<[f64; 51]>,
    /// The model name (`builtin`, `mano`, `gltf`).
    pub model_name: String,
    /// The subject's shape to start from: the shape file's when it was loaded, else the model's
    /// own size with `betas`.
    pub shape: HandShape,
    /// `[hand] shape_file`, resolved against the config file's folder.
    pub shape_file: Option<PathBuf>,
    /// The shape came from `shape_file` (and is frozen).
    pub shape_loaded: bool,
    /// Estimate the shape from the first tracked sets (false once loaded).
    pub estimate_shape: bool,
}

/// A validated configuration.
#[derive(Debug, Clone)]
pub struct Resolved {
    /// The file it came from.
    pub path: String,
    /// Its text, as read (recorded, so a recording can be fitted again with it).
    pub text: String,
    /// The folder relative paths in it were resolved against.
    pub base_dir: PathBuf,
    /// Service-name prefix.
    pub rig: String,
    /// Frame rate (Hz).
    pub fps: f64,
    /// Cameras in configuration order (camera i = bit i of set masks).
    pub cameras: Vec<Camera>,
    /// `T_world_table` (identity when the calibration has none).
    pub table: Pose,
    /// Workspace crop and depth range.
    pub workspace: WorkspaceSection,
    /// Objects.
    pub objects: Vec<ObjectSpec>,
    /// Hand.
    pub hand: HandSpec,
    /// Solver.
    pub solver: SolverSection,
    /// The tracker's control loop: point and pass bounds, frame period, target (from
    /// `[solver]`; `max_points` resolved from `points`/`max_points`).
    pub budget: crate::budget::BudgetOptions,
    /// Assembler deadline after a set's first frame (ns).
    pub deadline_ns: u64,
    /// A camera silent this long is absent (ns).
    pub absent_after_ns: u64,
    /// Logging.
    pub logging: LoggingSection,
}

/// Most cameras (bits of the set masks).
pub const MAX_CAMERAS: usize = 64;

/// Most `[solver] threads` (0 = one per CPU). More threads than this only cost memory and
/// start-up time (100,000 threads took the daemon 15 min to start and stop).
pub const MAX_SOLVER_THREADS: usize = 256;

/// Fewest MB per recording file (`[logging] rotate_mb`): below this the logger would start a
/// new file every few frame sets (0 once started one per message).
pub const MIN_ROTATE_MB: u64 = 16;

/// Fewest seconds per recording file (`[logging] rotate_s`).
pub const MIN_ROTATE_S: u64 = 10;

/// Most MB per file and seconds per file (`rotate_mb`, `rotate_s`): 2^40, i.e. never.
pub const MAX_ROTATE: u64 = 1 << 40;

/// Most messages the logger queue may hold (`[logging] queue`); each may be a depth frame.
pub const MAX_LOG_QUEUE: usize = 4096;

/// `[cameras] fps` range (Hz): a replay at 100x of a 90 Hz camera is 9000 Hz.
pub const FPS_RANGE: (f64, f64) = (0.1, 10_000.0);

/// The largest coordinate (m) of the workspace box, an object's initial translation and the
/// depth range.
pub const MAX_EXTENT_M: f64 = 100.0;

/// Largest configuration file read (bytes): 1 MiB, as the rig TOML
/// (`dexrig_rig::calibration::MAX_CALIBRATION_BYTES`). A configuration is a few KB, even with
/// the calibration of 8 cameras inline (`dexrig import-dexycb`'s is about 4 KB).
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;

/// Reads and validates `path` (`dexrig-fitd --config`, `dexrig fit --config`, `dexrig replay
/// --config`). It is read through the one file-reading rule ([`dexrig_files`]): a regular
/// file only (a FIFO, device or directory is refused without blocking), at most
/// [`MAX_CONFIG_BYTES`], capped while reading.
///
/// # Errors
/// See [`ConfigError`].
pub fn load(path: &Path) -> Result<Resolved, ConfigError> {
    let name = path.display().to_string();
    let text = dexrig_files::read_to_string_capped(path, MAX_CONFIG_BYTES, "the configuration")
        .map_err(ConfigError::File)?;
    let base = path.parent().unwrap_or_else(|| Path::new("."));
    parse(&text, &name, base)
}

/// Parses and validates config text; `base` resolves relative paths.
///
/// # Errors
/// See [`ConfigError`].
pub fn parse(text: &str, name: &str, base: &Path) -> Result<Resolved, ConfigError> {
    let file: ConfigFile = toml::from_str(text).map_err(|e| ConfigError::Parse {
        path: name.to_owned(),
        message: e.to_string(),
    })?;
    let (rig, fps, cameras, table) = cameras_of(&file, name, base)?;
    check_workspace(&file.workspace, name)?;
    let objects = objects_of(&file.objects, name, base)?;
    let hand = hand_of(&file.hand, name, base)?;
    let s = file.solver;
    let max_points = check_solver(&s, name)?;
    let (period_ms, deadline_ms, absent_ms) = ingest_of(&file.ingest, fps, name)?;
    check_logging(&file.logging, name)?;
    Ok(Resolved {
        path: name.to_owned(),
        text: text.to_owned(),
        base_dir: base.to_path_buf(),
        rig,
        fps,
        cameras,
        table,
        workspace: file.workspace,
        objects,
        hand,
        solver: s,
        budget: crate::budget::BudgetOptions {
            adaptive: s.adaptive,
            min_points: s.min_points,
            max_points,
            min_passes: s.min_passes,
            max_passes: s.max_passes,
            period_ms,
            target_fraction: s.target_load,
        },
        deadline_ns: (deadline_ms * 1e6) as u64,
        absent_after_ns: (absent_ms * 1e6) as u64,
        logging: file.logging,
    })
}

fn value_error(name: &str, key: &str, message: String) -> ConfigError {
    ConfigError::Value {
        path: name.to_owned(),
        key: key.to_owned(),
        message,
    }
}

/// `v` within `lo..=hi` (and finite), else an error naming `key`, the range and `unit`.
fn f64_in(name: &str, key: &str, v: f64, lo: f64, hi: f64, unit: &str) -> Result<(), ConfigError> {
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(value_error(
            name,
            key,
            format!("{v}: use {lo} to {hi}{unit}"),
        ))
    }
}

/// `v` within `lo..=hi`, else an error naming `key`, the range and `unit`.
fn u64_in(name: &str, key: &str, v: u64, lo: u64, hi: u64, unit: &str) -> Result<(), ConfigError> {
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(value_error(
            name,
            key,
            format!("{v}: use {lo} to {hi}{unit}"),
        ))
    }
}

/// `usize` as `u64` (saturating; usize is at most 64 bits on every supported target).
fn u64_of(v: usize) -> u64 {
    u64::try_from(v).unwrap_or(u64::MAX)
}

/// `[cameras]` and `[services]`: the rig id, frame rate, cameras and `T_world_table`.
fn cameras_of(
    file: &ConfigFile,
    name: &str,
    base: &Path,
) -> Result<(String, f64, Vec<Camera>, Pose), ConfigError> {
    let value = |key: &str, message: String| value_error(name, key, message);
    let c = &file.cameras;
    let given = usize::from(c.rig_file.is_some())
        + usize::from(c.inline.is_some())
        + usize::from(c.sim.is_some());
    if given != 1 {
        return Err(value(
            "cameras",
            format!(
                "give one of rig_file (a dexrig rig file), inline (a rig file's content) or sim (number of built-in sim cameras); {given} given"
            ),
        ));
    }
    let rig = match (&c.rig_file, &c.inline) {
        (Some(rf), _) => Some(dexrig_rig::calibration::load_rig(&base.join(rf))),
        (None, Some(r)) => Some(dexrig_rig::calibration::resolve_rig(
            r,
            base,
            &format!("{name} [cameras.inline]"),
        )),
        (None, None) => None,
    };
    let (mut rig_id, mut fps, cameras, table) = match (rig, c.sim) {
        (Some(rig), _) => {
            let rig = rig.map_err(|cause| ConfigError::Rig {
                path: name.to_owned(),
                cause,
            })?;
            (
                rig.id,
                rig.fps,
                rig.cameras,
                rig.table.unwrap_or_else(Pose::identity),
            )
        }
        (None, n) => {
            let n = n.unwrap_or(0);
            let all = dexrig_rig::cameras::sim_cameras();
            if n == 0 || n > all.len() {
                return Err(value(
                    "cameras.sim",
                    format!("{n}: the built-in sim rig has 1–{} cameras", all.len()),
                ));
            }
            let cams = all.into_iter().take(n).collect();
            (String::new(), 30.0, cams, Pose::identity())
        }
    };
    if cameras.is_empty() {
        return Err(value("cameras", "no cameras configured".into()));
    }
    if cameras.len() > MAX_CAMERAS {
        return Err(value(
            "cameras",
            format!("{} cameras; at most {MAX_CAMERAS}", cameras.len()),
        ));
    }
    if let Some(f) = file.cameras.fps {
        fps = f;
    }
    f64_in(name, "cameras.fps", fps, FPS_RANGE.0, FPS_RANGE.1, " Hz")?;
    if let Some(r) = &file.services.rig {
        rig_id.clone_from(r);
    }
    Ok((rig_id, fps, cameras, table))
}

/// `[workspace]`.
fn check_workspace(ws: &WorkspaceSection, name: &str) -> Result<(), ConfigError> {
    let value = |key: &str, message: String| value_error(name, key, message);
    for (key, c) in [("workspace.min", ws.min), ("workspace.max", ws.max)] {
        for v in c {
            f64_in(name, key, v, -MAX_EXTENT_M, MAX_EXTENT_M, " m")?;
        }
    }
    for i in 0..3 {
        if !(ws.min[i].is_finite() && ws.max[i].is_finite() && ws.min[i] < ws.max[i]) {
            return Err(value(
                "workspace",
                format!(
                    "min {:?} must be below max {:?} on every axis",
                    ws.min, ws.max
                ),
            ));
        }
    }
    f64_in(
        name,
        "workspace.min_depth_m",
        ws.min_depth_m,
        0.0,
        MAX_EXTENT_M,
        " m",
    )?;
    f64_in(
        name,
        "workspace.max_depth_m",
        ws.max_depth_m,
        0.0,
        MAX_EXTENT_M,
        " m",
    )?;
    if !(ws.min_depth_m >= 0.0 && ws.max_depth_m > ws.min_depth_m) {
        return Err(value(
            "workspace.max_depth_m",
            format!(
                "depth range [{}, {}] m is empty",
                ws.min_depth_m, ws.max_depth_m
            ),
        ));
    }
    f64_in(
        name,
        "workspace.edge_step_m",
        ws.edge_step_m,
        0.0,
        1.0,
        " m (0 keeps flying pixels)",
    )?;
    u64_in(
        name,
        "workspace.pixel_stride",
        u64_of(ws.pixel_stride),
        1,
        64,
        " pixels",
    )?;
    Ok(())
}

/// `[[object]]`: each mesh loaded (or built in), names unique.
fn objects_of(
    sections: &[ObjectSection],
    name: &str,
    base: &Path,
) -> Result<Vec<ObjectSpec>, ConfigError> {
    let value = |key: &str, message: String| value_error(name, key, message);
    let mut objects = Vec::new();
    let mut names = std::collections::BTreeSet::new();
    if sections.len() > dexrig_contract::MAX_POSE_OBJECTS {
        return Err(value(
            "object",
            format!(
                "{} objects; the pose message carries at most {}",
                sections.len(),
                dexrig_contract::MAX_POSE_OBJECTS
            ),
        ));
    }
    for (i, o) in sections.iter().enumerate() {
        let key = |k: &str| format!("object[{i}].{k}");
        if o.name.is_empty()
            || !o
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        {
            return Err(value(
                &key("name"),
                format!("'{}': use letters, digits, '_' or '-'", o.name),
            ));
        }
        if !names.insert(o.name.clone()) {
            return Err(value(&key("name"), format!("'{}' is listed twice", o.name)));
        }
        let units = match o.units.as_str() {
            "m" => MeshUnits::Metres,
            "mm" => MeshUnits::Millimetres,
            u => return Err(value(&key("units"), format!("'{u}': use \"m\" or \"mm\""))),
        };
        let mesh_path = o.mesh.as_ref().map(|p| base.join(p));
        let mesh = match (&o.mesh, &o.builtin) {
            (Some(_), Some(_)) => {
                return Err(value(&key("mesh"), "give mesh or builtin, not both".into()))
            }
            (None, None) => return Err(value(&key("mesh"), "give mesh or builtin".into())),
            (Some(p), None) => {
                let full = base.join(p);
                if !full.is_file() {
                    return Err(value(
                        &key("mesh"),
                        format!("{}: no such file", full.display()),
                    ));
                }
                load_mesh_repaired(&full, units)
                    .map_err(|e| value(&key("mesh"), e.to_string()))?
                    .0
            }
            (None, Some(b)) => builtin(b).ok_or_else(|| {
                value(
                    &key("builtin"),
                    format!("'{b}': built-in shapes are box, cylinder, sphere"),
                )
            })?,
        };
        if let Some(id) = o.ycb_id {
            u64_in(name, &key("ycb_id"), u64::from(id), 1, 65_535, "")?;
        }
        let initial = match &o.initial {
            Some(p) => {
                for t in p.translation {
                    f64_in(
                        name,
                        &key("initial.translation"),
                        t,
                        -MAX_EXTENT_M,
                        MAX_EXTENT_M,
                        " m",
                    )?;
                }
                Some(to_pose(p).map_err(|m| value(&key("initial"), m))?)
            }
            None => None,
        };
        objects.push(ObjectSpec {
            name: o.name.clone(),
            mesh,
            mesh_path,
            units,
            ycb_id: o.ycb_id,
            initial,
        });
    }
    Ok(objects)
}

/// `[hand]`: the model loaded and scaled, the start, the subject's shape.
fn hand_of(h: &HandSection, name: &str, base: &Path) -> Result<HandSpec, ConfigError> {
    let value = |key: &str, message: String| value_error(name, key, message);
    let side = match h.side.as_str() {
        "right" => Side::Right,
        "left" => Side::Left,
        s => {
            return Err(value(
                "hand.side",
                format!("'{s}': use \"right\" or \"left\""),
            ))
        }
    };
    let model = match h.model.as_str() {
        "builtin" => default_hand(side),
        "mano" => {
            let p = h.file.as_ref().ok_or_else(|| {
                value(
                    "hand.file",
                    "model = \"mano\" needs file = <MANO JSON>".into(),
                )
            })?;
            let full = base.join(p);
            let (m, _) = dexrig_fit::hand::load_mano_json_file(&full)
                .map_err(|e| value("hand.file", e.to_string()))?;
            m
        }
        "gltf" => {
            let p = h.file.as_ref().ok_or_else(|| {
                value(
                    "hand.file",
                    "model = \"gltf\" needs file = <WebXR hand .glb>".into(),
                )
            })?;
            let full = base.join(p);
            let (m, _) = dexrig_fit::hand::load_gltf_hand_file(&full, side)
                .map_err(|e| value("hand.file", e.to_string()))?;
            m
        }
        m => {
            return Err(value(
                "hand.model",
                format!("'{m}': use \"builtin\", \"mano\" or \"gltf\""),
            ))
        }
    };
    let scale = h.scale;
    if !(scale.is_finite() && (0.5..=2.0).contains(&scale)) {
        return Err(value(
            "hand.scale",
            format!("{scale}: use 0.5 to 2 (1 = the model's own size)"),
        ));
    }
    let model = if scale == 1.0 {
        model
    } else {
        model.scaled(scale)
    };
    for b in h.betas {
        f64_in(name, "hand.betas", b, -10.0, 10.0, " (shape coefficients)")?;
    }
    let initial_params = match &h.initial_params {
        None => None,
        Some(v) => {
            let a: [f64; 51] = v.as_slice().try_into().map_err(|_| {
                value(
                    "hand.initial_params",
                    format!("{} values; the hand has 51 pose parameters", v.len()),
                )
            })?;
            for x in a {
                f64_in(
                    name,
                    "hand.initial_params",
                    x,
                    -MAX_EXTENT_M,
                    MAX_EXTENT_M,
                    " (m or rad)",
                )?;
            }
            Some(a)
        }
    };
    // The subject's shape: a saved one, or the model's own size.
    let shape_file = h.shape_file.as_ref().map(|p| base.join(p));
    let (shape, shape_loaded) = match &shape_file {
        Some(p) if p.exists() => {
            let rec =
                crate::shape_file::load(p).map_err(|e| value("hand.shape_file", e.to_string()))?;
            let mut sh = rec.shape;
            if h.betas.iter().any(|b| *b != 0.0) && sh.betas.iter().all(|b| *b == 0.0) {
                sh.betas = h.betas;
            }
            (sh, true)
        }
        Some(p) => {
            let dir = p.parent().filter(|d| !d.as_os_str().is_empty());
            if dir.is_some_and(|d| !d.is_dir()) {
                return Err(value(
                    "hand.shape_file",
                    format!(
                        "{}: its folder does not exist, so the estimated shape could not be saved",
                        p.display()
                    ),
                ));
            }
            (HandShape::from_betas(&h.betas), false)
        }
        None => (HandShape::from_betas(&h.betas), false),
    };
    Ok(HandSpec {
        model,
        betas: h.betas,
        initial_params,
        model_name: h.model.clone(),
        shape,
        shape_file,
        shape_loaded,
        estimate_shape: h.estimate_shape && !shape_loaded,
    })
}

/// `[solver]`; returns the point budget (`max_points`, or its old name `points`).
fn check_solver(s: &SolverSection, name: &str) -> Result<usize, ConfigError> {
    let value = |key: &str, message: String| value_error(name, key, message);
    let max_points = match (s.points, s.max_points) {
        (Some(a), Some(b)) if a != b => {
            return Err(value(
                "solver.points",
                format!(
                "{a} and solver.max_points {b}: `points` is the old name of `max_points`; give one"
            ),
            ))
        }
        (Some(a), _) | (None, Some(a)) => a,
        (None, None) => DEFAULT_MAX_POINTS,
    };
    let points_key = if s.points.is_some() {
        "solver.points"
    } else {
        "solver.max_points"
    };
    if max_points < 100 {
        return Err(value(points_key, format!("{max_points}: use at least 100")));
    }
    if max_points > 2_000_000 {
        return Err(value(
            points_key,
            format!("{max_points}: use at most 2000000"),
        ));
    }
    if s.min_points < 100 || s.min_points > max_points {
        return Err(value(
            "solver.min_points",
            format!("{}: use 100 to {points_key} ({max_points})", s.min_points),
        ));
    }
    if !(1..=50).contains(&s.max_passes) {
        return Err(value(
            "solver.max_passes",
            format!("{}: use 1 to 50", s.max_passes),
        ));
    }
    if s.min_passes < 1 || s.min_passes > s.max_passes {
        return Err(value(
            "solver.min_passes",
            format!(
                "{}: use 1 to solver.max_passes ({})",
                s.min_passes, s.max_passes
            ),
        ));
    }
    if !(s.target_load.is_finite() && (0.1..=1.0).contains(&s.target_load)) {
        return Err(value(
            "solver.target_load",
            format!(
                "{}: use 0.1 to 1 (a share of the frame period)",
                s.target_load
            ),
        ));
    }
    f64_in(name, "solver.voxel_m", s.voxel_m, 1e-4, 0.1, " m")?;
    u64_in(
        name,
        "solver.threads",
        u64_of(s.threads),
        0,
        u64_of(MAX_SOLVER_THREADS),
        " (0 = one per CPU)",
    )?;
    u64_in(
        name,
        "solver.min_inliers",
        u64_of(s.min_inliers),
        0,
        u64_of(max_points),
        &format!(" points ({points_key})"),
    )?;
    f64_in(name, "solver.max_rms_mm", s.max_rms_mm, 0.01, 1000.0, " mm")?;
    f64_in(
        name,
        "solver.loss_rise",
        s.loss_rise,
        1.0,
        1000.0,
        " (a factor)",
    )?;
    if !(s.loss_collapse.is_finite() && (0.0..1.0).contains(&s.loss_collapse)) {
        return Err(value(
            "solver.loss_collapse",
            format!("{}: use 0 to below 1", s.loss_collapse),
        ));
    }
    u64_in(
        name,
        "solver.loss_sustain",
        u64::from(s.loss_sustain),
        1,
        100_000,
        " sets",
    )?;
    u64_in(
        name,
        "solver.reinit_after",
        u64::from(s.reinit_after),
        1,
        100_000,
        " sets",
    )?;
    f64_in(name, "solver.prior", s.prior, 0.0, 1e6, "")?;
    Ok(max_points)
}

/// `[ingest]`: the frame period, set deadline and absence time (ms).
fn ingest_of(i: &IngestSection, fps: f64, name: &str) -> Result<(f64, f64, f64), ConfigError> {
    let value = |key: &str, message: String| value_error(name, key, message);
    let period_ms = 1e3 / fps;
    let deadline_ms = i.deadline_ms.unwrap_or(0.6 * period_ms);
    if !(deadline_ms.is_finite() && deadline_ms > 0.0) {
        return Err(value(
            "ingest.deadline_ms",
            format!("{deadline_ms} is not positive"),
        ));
    }
    f64_in(
        name,
        "ingest.deadline_ms",
        deadline_ms,
        0.0,
        10_000.0,
        " ms",
    )?;
    let absent_ms = i.absent_after_ms.unwrap_or(10.0 * period_ms);
    if !(absent_ms.is_finite() && absent_ms > 0.0) {
        return Err(value(
            "ingest.absent_after_ms",
            format!("{absent_ms} is not positive"),
        ));
    }
    f64_in(
        name,
        "ingest.absent_after_ms",
        absent_ms,
        0.0,
        3_600_000.0,
        " ms",
    )?;
    Ok((period_ms, deadline_ms, absent_ms))
}

/// `[logging]`.
fn check_logging(l: &LoggingSection, name: &str) -> Result<(), ConfigError> {
    let value = |key: &str, message: String| value_error(name, key, message);
    if !matches!(l.compression.as_str(), "zstd" | "lz4" | "none") {
        return Err(value(
            "logging.compression",
            format!("'{}': use \"zstd\", \"lz4\" or \"none\"", l.compression),
        ));
    }
    u64_in(
        name,
        "logging.depth_every",
        u64::from(l.depth_every),
        1,
        1_000_000,
        " sets",
    )?;
    f64_in(
        name,
        "logging.snapshot_s",
        l.snapshot_s,
        1e-3,
        86_400.0,
        " s",
    )?;
    u64_in(
        name,
        "logging.queue",
        u64_of(l.queue),
        1,
        u64_of(MAX_LOG_QUEUE),
        " messages",
    )?;
    u64_in(
        name,
        "logging.rotate_mb",
        l.rotate_mb,
        MIN_ROTATE_MB,
        MAX_ROTATE,
        " MB",
    )?;
    u64_in(
        name,
        "logging.rotate_s",
        l.rotate_s,
        MIN_ROTATE_S,
        MAX_ROTATE,
        " s",
    )?;
    if let Some(f) = &l.file {
        if f.is_empty() || f.contains('/') {
            return Err(value(
                "logging.file",
                format!("'{f}': a file name without folders (the folder is logging.dir)"),
            ));
        }
    }
    Ok(())
}

fn to_pose(p: &PoseSection) -> Result<Pose, String> {
    let [x, y, z, w] = p.rotation_xyzw;
    let n = (x * x + y * y + z * z + w * w).sqrt();
    if !(n.is_finite() && n > 1e-9) || p.translation.iter().any(|t| !t.is_finite()) {
        return Err("translation must be finite and rotation_xyzw a non-zero quaternion".into());
    }
    let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
    Ok(Pose::from_parts(
        nalgebra::Translation3::from(Vec3::from(p.translation)),
        q,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> String {
        match parse(text, "fitd.toml", Path::new(".")) {
            Ok(_) => panic!("accepted:\n{text}"),
            Err(e) => e.to_string(),
        }
    }

    const OK: &str = "[cameras]\nsim = 8\n[[object]]\nname = \"can\"\nbuiltin = \"cylinder\"\n";

    #[test]
    fn a_minimal_sim_config_resolves() {
        let r = parse(OK, "fitd.toml", Path::new(".")).unwrap();
        assert_eq!(r.cameras.len(), 8);
        assert_eq!(r.objects.len(), 1);
        assert_eq!(r.objects[0].name, "can");
        assert!((r.fps - 30.0).abs() < 1e-12);
        assert_eq!(r.deadline_ns, 20_000_000);
    }

    #[test]
    fn the_control_loop_bounds_resolve_and_bad_ones_name_the_key() {
        let r = parse(OK, "fitd.toml", Path::new(".")).unwrap();
        let b = r.budget;
        assert!(b.adaptive);
        assert_eq!((b.min_points, b.max_points), (1500, DEFAULT_MAX_POINTS));
        assert_eq!((b.min_passes, b.max_passes), (2, 4));
        assert!((b.period_ms - 100.0 / 3.0).abs() < 1e-9);
        assert!((b.target_ms() - 0.8 * 100.0 / 3.0).abs() < 1e-9);
        // `points`, the old name, still sets the maximum.
        let r = parse(
            &format!("{OK}[solver]\npoints = 4000\nmin_points = 500\nadaptive = false\n"),
            "fitd.toml",
            Path::new("."),
        )
        .unwrap();
        assert_eq!((r.budget.min_points, r.budget.max_points), (500, 4000));
        assert!(!r.budget.adaptive);
        for (text, key) in [
            ("points = 4000\nmax_points = 5000", "solver.points"),
            ("max_points = 50", "solver.max_points"),
            ("min_points = 25000", "solver.min_points"),
            ("max_passes = 0", "solver.max_passes"),
            ("min_passes = 5", "solver.min_passes"),
            ("target_load = 1.5", "solver.target_load"),
            ("target_load = nan", "solver.target_load"),
        ] {
            let e = err(&format!("{OK}[solver]\n{text}\n"));
            assert!(e.contains(key) && e.contains("fitd.toml"), "{text}: {e}");
        }
    }

    #[test]
    fn bad_configs_name_the_key() {
        let e = err(&format!("{OK}[solver]\npointz = 3\n"));
        assert!(e.contains("fitd.toml") && e.contains("pointz"), "{e}");
        let e = err("[cameras]\nsim = 8\n[[object]]\nname = \"a\"\nmesh = \"nope/missing.obj\"\n");
        assert!(
            e.contains("object[0].mesh") && e.contains("missing.obj"),
            "{e}"
        );
        let e = err(&format!(
            "{OK}[[object]]\nname = \"can\"\nbuiltin = \"box\"\n"
        ));
        assert!(e.contains("object[1].name") && e.contains("twice"), "{e}");
        let e = err("[cameras]\nsim = 9\n");
        assert!(e.contains("cameras.sim"), "{e}");
        let e = err("[cameras]\n");
        assert!(e.contains("'cameras'"), "{e}");
        let e = err(&format!("{OK}[hand]\nmodel = \"gltf\"\n"));
        assert!(e.contains("hand.file") && e.contains(".glb"), "{e}");
        let e = err(&format!(
            "{OK}[hand]\nmodel = \"gltf\"\nfile = \"/nonexistent/hand.glb\"\n"
        ));
        assert!(
            e.contains("hand.file") && e.contains("/nonexistent/hand.glb"),
            "{e}"
        );
        let e = err(&format!("{OK}[hand]\nscale = 3.0\n"));
        assert!(e.contains("hand.scale"), "{e}");
        let e = err(&format!("{OK}[hand]\ninitial_params = [0.0, 1.0]\n"));
        assert!(e.contains("hand.initial_params") && e.contains("51"), "{e}");
        let e = err(&format!(
            "{OK}[hand]\nshape_file = \"/nonexistent/dir/subject.json\"\n"
        ));
        assert!(
            e.contains("hand.shape_file") && e.contains("/nonexistent/dir/subject.json"),
            "{e}"
        );
        let bad = std::env::temp_dir().join(format!("dexrig-badshape-{}.json", std::process::id()));
        std::fs::write(&bad, r#"{"shape": {"scale": "big"}}"#).unwrap();
        let e = err(&format!(
            "{OK}[hand]\nshape_file = {:?}\n",
            bad.display().to_string()
        ));
        assert!(
            e.contains("hand.shape_file") && e.contains("dexrig-badshape"),
            "{e}"
        );
        let _ = std::fs::remove_file(&bad);
        let e = err(&format!(
            "{OK}[workspace]\nmin = [0.0, 0.0, 1.0]\nmax = [1.0, 1.0, 0.5]\n"
        ));
        assert!(e.contains("workspace"), "{e}");
        let e = err(&format!("{OK}[logging]\ncompression = \"gzip\"\n"));
        assert!(e.contains("logging.compression"), "{e}");
    }

    #[test]
    fn rig_file_errors_name_the_camera() {
        let dir = std::env::temp_dir().join(format!("dexrig-fitd-cfg-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("intr")).unwrap();
        std::fs::write(
            dir.join("ext.yml"),
            "extrinsics:\n  'A1': !!python/tuple [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]\nmaster: 'A1'\n",
        )
        .unwrap();
        std::fs::write(
            dir.join("rig.toml"),
            "[rig]\nintrinsics_dir = \"intr\"\nextrinsics = \"ext.yml\"\n[[camera]]\nserial = \"A1\"\n[[camera]]\nserial = \"B2\"\n",
        )
        .unwrap();
        let e = parse("[cameras]\nrig_file = \"rig.toml\"\n", "fitd.toml", &dir)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("fitd.toml") && e.contains("A1"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_example_configs_use_only_known_keys() {
        let f: ConfigFile =
            toml::from_str(include_str!("../../systemd/fitd.example.toml")).unwrap();
        assert_eq!(f.objects.len(), 1);
        let r: dexrig_rig::calibration::RigFile =
            toml::from_str(include_str!("../../systemd/rig.example.toml")).unwrap();
        assert_eq!(r.camera.len(), 2);
    }

    /// `--config` (dexrig-fitd, dexrig fit, dexrig replay) and `[hand] shape_file` naming a
    /// FIFO, `/dev/zero`, a directory or an oversized file: refused at once, naming the file
    /// (`/dev/zero` grew to gigabytes before and a FIFO blocked for ever).
    #[test]
    fn non_regular_and_oversized_configs_are_refused() {
        let dir = std::env::temp_dir().join(format!("dexrig-fitd-cfg-io-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let fifo = dir.join("cfg.fifo");
        let st = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap();
        assert!(st.success());
        for (p, needle) in [
            (fifo.clone(), "a FIFO"),
            (PathBuf::from("/dev/zero"), "a character device"),
            (dir.clone(), "a directory"),
        ] {
            let e = load(&p).err().unwrap();
            let text = e.to_string();
            assert!(
                text.contains(&p.display().to_string()) && text.contains(needle),
                "{text}"
            );
            assert!(std::error::Error::source(&e).is_none(), "{text}");
        }
        let big = dir.join("big.toml");
        let mut text = OK.to_owned();
        text.push_str(&"#".repeat(MAX_CONFIG_BYTES as usize));
        std::fs::write(&big, text).unwrap();
        let e = load(&big).err().unwrap().to_string();
        assert!(e.contains("big.toml") && e.contains("cap"), "{e}");
        // [hand] shape_file = a FIFO or /dev/zero: it exists, so it is loaded, and refused.
        for shape in [fifo.display().to_string(), "/dev/zero".to_string()] {
            let e = err(&format!("{OK}[hand]\nshape_file = \"{shape}\"\n"));
            assert!(
                e.contains("hand.shape_file") && e.contains(&shape) && e.contains("regular"),
                "{e}"
            );
        }
        std::fs::remove_dir_all(&dir).ok();
    }
}
