//! dexrig-eval: pose-evaluation metrics with the community's definitions. Pure: poses, models,
//! cameras and depth images in, numbers out — no IO, no MCAP (`dexrig eval` reads the
//! recordings and calls [`evaluate_object`] / [`evaluate_hand`] or [`evaluate_input`]).
//!
//! | module | what |
//! |---|---|
//! | [`geom`] | [`Pose7`] `[qx, qy, qz, qw, tx, ty, tz]`, rigid transforms, [`CameraSpec`] |
//! | [`object`] | [`ObjectModel`], symmetry sets, ADD, ADD-S, MSSD, MSPD per pose |
//! | [`kdtree`] | exact kd-tree nearest neighbour (ADD-S), equal to brute force bit for bit |
//! | [`vsd`] | VSD per (frame, camera) with the observed depth, depth rendering |
//! | [`curve`] | YCB-Video AUC (VOCap), numpy grids, trapezoid areas, curves for plots |
//! | [`hand`] | MPJPE, PA-MPJPE (`align_w_scale`), PCK curves and AUC, per keypoint |
//! | [`report`] | per-object aggregation, [`ObjectReport`], [`EvalInput`] / [`EvalOutput`] |
//! | [`models_info`] | BOP's `models_info.json` symmetries, checked at load (rigid, counts capped) |
//! | [`npy`] | `.npy` bytes of depth images for an [`EvalInput`]'s depth files |
//!
//! # Conventions
//!
//! Metres, world frame. A pose is `T_world_object` as `[qx, qy, qz, qw, tx, ty, tz]`
//! (quaternion normalised here). A camera projects a world point `p` through
//! `T_world_camera⁻¹ · p` with the OpenCV optical frame and integer pixel centres. Reports
//! give lengths in mm and every AUC and recall as a fraction in [0, 1].
//!
//! # Definitions and where they come from
//!
//! | quantity | definition (upstream file · function) |
//! |---|---|
//! | ADD | mean over model vertices of `‖T_e p − T_g p‖` — bop_toolkit `bop_toolkit_lib/pose_error.py` · `add` |
//! | ADD-S | mean over vertices in the true pose of the distance to the nearest vertex in the estimated pose — `pose_error.py` · `adi` (scipy `cKDTree`; here [`kdtree::KdTree`]) |
//! | AUC of ADD / ADD-S | area under the accuracy–threshold curve on 0–0.1 m, ×10 — YCB-Video toolbox `plot_accuracy_keyframe.m` · `VOCap` (PoseCNN's, the YCB-Video convention) |
//! | recall at 10 % d | fraction with ADD(-S) `< 0.1 · diameter` — bop_toolkit `scripts/eval_calc_scores.py` (`normalized_by_diameter`, `correct_th` 0.1), `pose_matching.py` · `match_poses` (`e < th`) |
//! | MSSD | `min_S max_p ‖T_e p − T_g S p‖` — `pose_error.py` · `mssd`; `+∞` unless `‖t_e − t_g‖ < d` (`scripts/eval_calc_errors.py`, `spheres_overlap`) |
//! | MSPD | `min_S max_p ‖π(T_e p) − π(T_g S p)‖` per camera — `pose_error.py` · `mspd`, `misc.py` · `project_pts` |
//! | VSD | `pose_error.py` · `vsd` (`cost_type="step"`), `visibility.py` (`visib_mode="bop19"`), `misc.py` · `depth_im_to_dist_im_fast`, `overlapping_sphere_projections` (gate in `eval_calc_errors.py`); δ = 15 mm, τ = `np.arange(0.05, 0.51, 0.05)`, `vsd_normalized_by_diameter = True` — the BOP19+ defaults of `scripts/eval_bop19_pose.py` / `eval_calc_errors.py` |
//! | symmetries | `misc.py` · `get_symmetry_transformations` with `max_sym_disc_step = 0.01` (`eval_bop19_pose.py`): `ceil(π / 0.01) = 315` rotations per continuous symmetry (not 360), composed with each discrete one |
//! | AR_MSSD / AR_MSPD / AR_VSD | mean over `correct_th` of the recall (`score.py` · `calc_localization_scores`, `calc_recall`): MSSD th = `np.arange(0.05, 0.51, 0.05)` × diameter; MSPD th = `np.arange(5, 51, 5)` px with the error × `640 / width` (`eval_calc_scores.py` `normalized_by_im_width`); VSD over every (τ, th) pair — `scripts/eval_bop19_pose.py` |
//! | AR | `mean(AR_VSD, AR_MSSD, AR_MSPD)` — `eval_bop19_pose.py` `bop19_average_recall`; dex-ycb-toolkit `dex_ycb_toolkit/bop_eval.py` · `_derive_bop_results` |
//! | MPJPE, PA-MPJPE, AUC | dex-ycb-toolkit `dex_ycb_toolkit/hpe_eval.py` · `HPEEvaluator.evaluate`: keypoints in mm, FreiHAND `utils/eval_util.py` · `EvalUtil.feed` / `get_measures(0, 50, 100)` (per-keypoint mean, PCK `≤ t` on `np.linspace(0, 50, 100)`, AUC `np.trapz(pck, t) / np.trapz(1, t)`, averaged over keypoints); Procrustes = FreiHAND `eval.py` · `align_w_scale` (centre, divide by Frobenius norm + 1e-8, `scipy.linalg.orthogonal_procrustes`, scale = sum of singular values, no reflection fix) |
//!
//! # Deviations (all deliberate, all documented where they apply)
//!
//! * One target per (object, frame) — the rig has one instance of each object. ADD, ADD-S
//!   and MSSD are per frame (frame-independent); MSPD per (frame, camera); VSD per
//!   (frame, camera) that has a depth image. BOP's `n_top`, `visib_gt_min` and matching are
//!   trivial here (an estimate is correct iff its error `< th`).
//! * ADD / ADD-S are never gated (BOP gates them to `+∞` when the origins are further apart
//!   than the diameter; the YCB-Video toolbox does not, and the mean is reported here).
//! * A non-finite MSPD projection distance counts as `+∞` (bop_toolkit would produce NaN).
//! * VSD renders with `dexrig_fit::render` instead of OpenGL: integer pixel centres,
//!   inclusive edges, nearest surface, `f32` depth; triangles within 5 cm of the camera are
//!   skipped. δ and distances are in metres (BOP: mm), so the `f32` visibility test rounds at
//!   a different scale.
//! * Observed depth ≤ 0 or non-finite is "no measurement" (BOP depth is never negative).
//! * An empty set gives NaN means (JSON `null`) and 0 AUC / recalls.
//!
//! `dexrig_fit::metrics::add_s` (the tracker's surface-distance ADD-S) is a different, smaller
//! quantity; this crate's ADD-S is the vertex-to-vertex one everyone reports.

pub mod curve;
pub mod geom;
pub mod hand;
pub mod kdtree;
pub mod models_info;
pub mod npy;
pub mod object;
pub mod report;
pub mod vsd;

pub use curve::{ycb_auc, Curve};
pub use geom::{CameraSpec, Pose7, Rigid};
pub use hand::{
    align_w_scale, evaluate_hand, hand_report, HandEvaluation, HandFrame, HandFrameErrors,
    HandReport, PckMeasures,
};
pub use models_info::{parse_models_info, ModelsInfo, MAX_MODELS_INFO_BYTES};
pub use object::{
    add_m, add_s_m, checked_symmetry_transformations, diameter_m, mspd_px, mssd_m, not_rigid,
    symmetries_continuous, symmetries_discrete, symmetries_none, symmetry_transformations,
    ContinuousSymmetry, ObjectModel, PreparedModel, Symmetry, MAX_CONTINUOUS_SYMMETRIES,
    MAX_DISCRETE_SYMMETRIES, MAX_SYMMETRY_TRANSFORMATIONS,
};
pub use report::{
    evaluate_input, evaluate_object, object_report, DepthInput, DepthLookup, DepthRef, DepthStore,
    EvalInput, EvalOutput, HandInput, NoDepth, ObjectEvaluation, ObjectFrame, ObjectFrameErrors,
    ObjectInput, ObjectReport,
};
pub use vsd::{
    render_model_depth, vsd_errors, vsd_taus, DepthData, DepthImage, OwnedDepth, VSD_DELTA_M,
};

/// What can go wrong (bad input; the metrics themselves do not fail).
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A pose with a non-finite number or a zero quaternion.
    #[error("invalid pose: {0}")]
    InvalidPose(String),
    /// A camera with unusable intrinsics or pose.
    #[error("invalid camera {0}")]
    InvalidCamera(String),
    /// A model without points, with bad faces, diameter or symmetries.
    #[error("invalid object model: {0}")]
    InvalidModel(String),
    /// A depth image whose size does not match its camera.
    #[error(
        "depth image of camera {serial}: expected {expected:?} (w, h), got {got:?} (w, h, samples)"
    )]
    DepthSize {
        /// Camera serial.
        serial: String,
        /// (width, height) of the camera.
        expected: (u32, u32),
        /// (width, height, samples) of the image.
        got: (u32, u32, usize),
    },
    /// Estimated and true keypoints of a frame differ in count.
    #[error(
        "hand frame {frame_slot}: {est} estimated and {gt} true keypoints, expected {expected}"
    )]
    KeypointCount {
        /// Frame slot.
        frame_slot: u64,
        /// Expected count (the first frame's).
        expected: usize,
        /// Estimated count.
        est: usize,
        /// True count.
        gt: usize,
    },
    /// Non-finite input.
    #[error("non-finite {0}")]
    NonFinite(String),
    /// A `models_info.json` that is not usable ([`models_info::parse_models_info`]).
    #[error("{path}: object '{object}': {message}")]
    ModelsInfo {
        /// The file.
        path: String,
        /// The object's key (`*`: the file as a whole).
        object: String,
        /// What is wrong, naming the field (`symmetries_discrete[2]`).
        message: String,
    },
}
