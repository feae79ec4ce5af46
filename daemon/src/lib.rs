//! dexrig-fitd, the fitting daemon: frame sets from every camera → fusion → joint hand and
//! object tracking → poses on shared memory, and everything recorded to MCAP.
//!
//! | module | what |
//! |---|---|
//! | [`config`] | the TOML configuration and its validation (errors name key and value) |
//! | [`assembler`] | groups frames into sets by capture time, with a per-set deadline |
//! | [`fusion`] | back-projection, world frame, workspace crop, point budget |
//! | [`budget`] | the tracker's control loop: point budget and LM pass cap per set, to keep up |
//! | [`hand_shape`] | the subject's hand shape: collected, estimated in the hand worker, frozen |
//! | [`lockstep`] | `dexrig fit`'s workers: a thread each, results taken on the set the recording names |
//! | [`worker_pace`] | the workers' CPU share: lower thread priority, paused while the tracker fits a set |
//! | [`detect_worker`] | the object detector beside the tracker: start-up, re-detection, evidence checks |
//! | [`init`] | the automatic initialiser for objects standing on the table |
//! | [`tracker`] | the tracker as a task: `new`, `process` a set, `postprocess`, `stop`; no IPC, an injected clock |
//! | [`record`] | a set's recording messages, the configuration's metadata, `/fit/state` snapshots |
//! | [`pipeline`] | the tracker thread: newest set only, [`tracker::Tracker`], publish, record |
//! | [`shape_file`] | `[hand] shape_file`: a subject's hand shape, saved and loaded |
//! | [`offline`] | `dexrig fit`: a recording's depth fitted again by the same tracker, in lockstep |
//! | [`logger`] | the MCAP logger thread: bounded queue, drop counters, flush, rotation |
//! | [`foxglove_msgs`] | builders of the Foxglove messages the daemon records |
//! | [`stats`] | counters, stage latencies, the exit summary |
//! | [`ingest`] | the main loop: subscribers, WaitSet, systemd notifications |

pub mod assembler;
pub mod budget;
pub mod config;
pub mod detect_worker;
pub mod foxglove_msgs;
pub mod fusion;
pub mod hand_shape;
pub mod ingest;
pub mod init;
pub mod lockstep;
pub mod logger;
pub mod offline;
pub mod pipeline;
pub mod record;
pub mod shape_file;
pub mod stats;
pub mod tracker;
pub mod worker_pace;

pub use ingest::{run, RunOptions};
pub use stats::Summary;
