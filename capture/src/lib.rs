//! dexrig-capture: one process per depth camera. A [`Source`] fills caller-owned frames; the
//! capture loop ([`run`]) stamps a [`FrameHeader`] and publishes each frame into an iceoryx2
//! loan (zero-copy to subscribers), then notifies the camera's event service.
//!
//! | module | what |
//! |---|---|
//! | [`source`] | the [`Source`] trait |
//! | [`calibration`] | DexYCB intrinsics/extrinsics YAML, the rig TOML (re-exported from `dexrig_rig`) |
//! | [`prerender`] | renders a looping source once, then serves it from memory |
//! | [`sim`] | the simulated D415 source (scripted grasp, D415 noise) |
//! | [`v4l_source`] | the live RealSense D4xx source over V4L2 (Z16, mmap, metadata node) |
//! | [`dexycb`] | one camera of a DexYCB sequence folder (depth PNGs, `pose.npz` as truth) |
//! | [`replay`] | one camera of a dexrig MCAP recording (depth, truth), realtime, `--speed` or `--fast` |
//! | [`discover`] | finding a camera's video and metadata nodes by serial (sysfs, `/dev/v4l/by-id`) |
//! | [`d4xx`] | parsing UVC / D4xx frame metadata (frame counter, sensor timestamp) |
//! | [`clock`] | CLOCK_MONOTONIC / CLOCK_REALTIME |
//! | [`capture`] | the publish loop, pacing, counters |

pub use dexrig_rig::calibration;
pub mod capture;
pub mod clock;
pub mod d4xx;
pub mod dexycb;
pub mod discover;
pub mod prerender;
pub mod replay;
pub mod sim;
pub mod source;
pub mod v4l_source;

pub use capture::{run, CaptureOptions, Counters};
pub use dexrig_ipc_schema::FrameHeader;
pub use source::{FrameMeta, Source, SourceError, SourceInfo};
