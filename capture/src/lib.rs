//! dexrig-capture: one process per depth camera. A [`Source`] fills caller-owned frames; the
//! capture loop ([`run`]) stamps a [`FrameHeader`] and publishes each frame into an iceoryx2
//! loan (zero-copy to subscribers), then notifies the camera's event service.
//!
//! | module | what |
//! |---|---|
//! | [`source`] | the [`Source`] trait |
//! | [`calibration`] | DexYCB intrinsics/extrinsics YAML, the rig TOML |
//! | [`prerender`] | renders a looping source once, then serves it from memory |
//! | [`sim`] | the simulated D415 source (scripted grasp, D415 noise) |
//! | [`clock`] | CLOCK_MONOTONIC / CLOCK_REALTIME |
//! | [`capture`] | the publish loop, pacing, counters |

pub mod calibration;
pub mod capture;
pub mod clock;
pub mod prerender;
pub mod sim;
pub mod source;

pub use capture::{run, CaptureOptions, Counters};
pub use dexrig_ipc_schema::FrameHeader;
pub use source::{FrameMeta, Source, SourceError, SourceInfo};
