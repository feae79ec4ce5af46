//! dexrig-fit: the pure fitting core of dexrig.
//!
//! No IPC, no MCAP, no clock, no simulator (that is `dexrig-sim`): geometry in, poses out. Every reduction that feeds a result runs
//! in a fixed order ([`par`]), so the same input gives bit-identical poses for any thread count.
//!
//! Units: metres, radians; frames are named in each item's docs (object, camera, world).
//!
//! | module | what |
//! |---|---|
//! | [`acquire`] | hand acquisition from depth alone (no starting pose, no truth) |
//! | [`detect`] | global 6D detection of a known mesh from depth alone (PPF voting, verified on E_depth and free space) |
//! | [`calibrate`] | the subject's hand shape, estimated jointly over several sets, then frozen |
//! | [`math`] | pose and twist types, the SE(3) update convention |
//! | [`freespace`] | free-space evidence: depth measured behind a fitted model's surface |
//! | [`geometry`] | exact point–triangle closest point |
//! | [`mesh`] | validated meshes, OBJ/PLY loading, generated demo objects |
//! | [`wbvh`] | the 4-wide SAH BVH under [`sdf`]: SoA boxes, packed triangles, refit |
//! | [`sdf`] | BVH closest-point / signed-distance queries |
//! | [`grid`] | precomputed signed-distance grids (DART) and the [`grid::DistanceField`] trait |
//! | [`energy`] | E_depth (DexYCB §A.1), Eq. 7 gradients, robust variant |
//! | [`solver`] | Levenberg–Marquardt and gradient descent on SE(3) |
//! | [`follow`] | [`follow::RigidFollower`]: one rigid object followed frame to frame from a known start (the offline `dexrig demo --offline`; the rig's tracker is `dexrig_track::tracker`) |
//! | [`hand`] | MANO-compatible articulated hand, default hand, pose Jacobian |
//! | [`joint`] | joint hand + objects LM solve with priors, limits, temporal and penetration terms |
//! | [`camera`] | pinhole cameras, back-projection, depth-step tests |
//! | [`render`] | z-buffer depth rasteriser |
//! | [`rng`] | a deterministic random source (SplitMix64) |
//! | [`cloud`] | crop and voxel downsampling |
//! | [`metrics`] | ADD, ADD-S |
//! | [`par`] | deterministic parallel reduction |

// Joint and parameter loops index several parallel fixed-size arrays at once; an index reads
// clearer there than zipped iterators.
#![allow(clippy::needless_range_loop)]

pub mod acquire;
/// Per-bone closest-point grids of the hand (DART), rest frame, for the joint solver's early passes.
pub mod bone_grid;
pub mod calibrate;
pub mod camera;
pub mod cloud;
pub mod detect;
pub mod energy;
pub mod follow;
pub mod freespace;
pub mod geometry;
pub mod grid;
pub mod hand;
pub mod joint;
pub mod math;
pub mod mesh;
pub mod metrics;
pub mod par;
pub mod render;
pub mod rng;
pub mod sdf;
pub mod solver;
pub mod wbvh;
