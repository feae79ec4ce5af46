//! dexrig-rig: what a capture rig is, for every process that needs to know (the capture
//! processes, the daemon, the tools), with no device, IPC or simulator code in it.
//!
//! | module | what |
//! |---|---|
//! | [`calibration`] | DexYCB intrinsics / extrinsics YAML, the rig TOML (`[[camera]]` serial, intrinsics, `T_world_camera`) |
//! | [`cameras`] | the built-in camera sets: the sim rig's 8 cameras and their serials |
//! | [`error`] | [`error::CalibrationError`], naming the file and the key or camera (re-exported by [`calibration`]) |
//! | [`limits`] | the ranges a rig file's values must lie in (fps, image size, serial, intrinsics) |

pub mod calibration;
pub mod cameras;
pub mod error;
pub mod limits;
