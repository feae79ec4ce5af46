//! The articulated hand: a MANO-compatible model (16 joints in MANO order, 21 keypoints in
//! DexYCB order, linear blend skinning, optional shape and pose blend shapes, 51 pose
//! parameters as DexYCB's `pose_m`), the built-in generated default hand, and the analytic
//! Jacobian of posed points with respect to the pose.
//!
//! Frames: the model is defined in its own *hand frame* (metres). A pose maps it to the world:
//! the global rotation turns the hand about the rest-shape root joint `j0`, then the translation
//! is added (DexYCB convention, dex-ycb-toolkit issue #23).

mod dart_hand;
mod default_hand;
mod gltf_hand;
mod mano;
mod model;
mod surface_nets;

pub use dart_hand::{
    load_dart_hand, load_dart_hand_file, DartHandError, DartHandReport, MAX_DART_FILE_BYTES,
};
pub use default_hand::{default_hand, DEFAULT_HAND_CELL_M};
pub use gltf_hand::{
    load_gltf_hand, load_gltf_hand_file, GltfHandError, GltfHandReport, MANO_FROM_WEBXR,
    MAX_GLTF_ACCESSOR_COUNT, MAX_GLTF_FILE_BYTES, WEBXR_JOINTS, WEBXR_TIPS,
};
pub use mano::{
    load_mano_json, load_mano_json_file, ManoError, ManoLoadReport, MAX_MANO_JSON_BYTES,
};
pub use model::{
    closed_joints, identity_pca, joint_parent, HandModel, HandPose, HandShape, JointLimits, Posed,
    ShapedHand, Side, SkinWeights, DEXYCB_KEYPOINTS, FINGER_OF_JOINT, NUM_JOINTS, NUM_KEYPOINTS,
    NUM_POSE_PARAMS, TIP_JOINTS,
};
pub use surface_nets::surface_nets;

use crate::math::Pose;

/// The rigid transform the hand pose applies to its root: `x ↦ R_g (x − j0) + j0 + t`.
pub fn hand_root_pose(shaped: &ShapedHand, pose: &HandPose) -> Pose {
    let r = nalgebra::UnitQuaternion::from_scaled_axis(pose.global);
    let j0 = shaped.joints[0];
    Pose::from_parts((j0 + pose.trans - r * j0).into(), r)
}
