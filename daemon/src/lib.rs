//! dexrig-fitd, the fitting daemon: a thin shell around [`dexrig_track`]. It subscribes to
//! every camera's iceoryx2 service, assembles frame sets, hands the newest to the tracker
//! thread, publishes the poses on shared memory, records through
//! [`dexrig_recording::logger`], and talks to systemd.
//!
//! | module | what |
//! |---|---|
//! | [`ingest`] | the supervisor: subscribers, WaitSet, the assembler, threads, systemd notifications, `/diag/stats`, the exit summary |
//! | [`pipeline`] | the tracker thread: the newest set from the [`pipeline::Mailbox`], [`dexrig_track::tracker::Tracker`], publish on shm, record |
//!
//! Everything the daemon computes lives in `dexrig-track` (configuration, fusion, the
//! tracker, its workers, `dexrig fit`), so the same code runs live, offline and in tests.

pub mod ingest;
pub mod pipeline;

pub use dexrig_track::stats::Summary;
pub use ingest::{run, RunOptions};
