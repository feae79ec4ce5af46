//! dexrig-sim: the simulator, kept out of the fitting core. It renders the scripted grasp
//! (hand, forearm, can) and the demo objects with RealSense D415-like noise, for the sim
//! capture source, the benchmarks and the tests. Nothing here is used to fit: the daemon and
//! `dexrig-fit` do not depend on it.
//!
//! | module | what |
//! |---|---|
//! | [`grasp`] | the scripted grasp (hand, forearm, can) with ground truth |
//! | [`synth`] | synthetic multi-camera observations and trajectories ([`synth::SimRig`]) |
//! | [`noise`] | the D415 depth noise model and stereo edge artefacts |
//! | [`placement`] | the table objects' placement (`--objects-pose`): stable resting poses from the convex hull, seeded resting, touching and leaning placements |
//! | [`scene`] | the sim scene, defined once: hand, objects, grasp, cameras, truth, renders |
//!
//! Units: metres; poses `T_world_x`. Deterministic: the same seed gives the same depth on
//! every machine.

pub mod grasp;
pub mod noise;
pub mod placement;
pub mod scene;
pub mod synth;
