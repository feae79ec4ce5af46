//! dexrig-track: everything the fitting daemon computes, with no IPC of its own. Frame sets in,
//! poses and the recording's messages out; the clock is injected. The daemon (`dexrig-fitd`)
//! runs it live behind iceoryx2; `dexrig fit` runs it on a recording ([`offline`]), in
//! lockstep, so offline equals live field for field.
//!
//! | module | what |
//! |---|---|
//! | [`config`] | the TOML configuration and its validation (errors name key and value) |
//! | [`assembler`] | groups frames into sets by capture time, with a per-set deadline |
//! | [`set`] | a set of received frames ([`set::Frame`]: header, depth, points) and the pipeline's flags |
//! | [`fusion`] | back-projection, world frame, workspace crop, point budget |
//! | [`budget`] | the tracker's control loop: point budget and LM pass cap per set, to keep up |
//! | [`hand_shape`] | the subject's hand shape: collected, estimated in the hand worker, frozen |
//! | [`lockstep`] | how workers run ([`lockstep::WorkerMode`]): a thread each, or results taken on the set the recording names |
//! | [`worker_pace`] | the workers' CPU share: lower thread priority, paused while the tracker fits a set |
//! | [`detect_worker`] | the object detector beside the tracker: start-up, re-detection, evidence checks |
//! | [`init`] | the automatic initialiser for objects standing on the table |
//! | [`tracker`] | the tracker as a task: `new`, `process` a set, `postprocess`, `stop` |
//! | [`record`] | the [`record::Recorder`]: a set's recording messages, the configuration's metadata, `/fit/state` snapshots |
//! | [`shape_file`] | `[hand] shape_file`: a subject's hand shape, saved and loaded |
//! | [`offline`] | `dexrig fit`: a recording's depth fitted again by the same tracker, in lockstep |
//! | [`stats`] | counters, stage latencies, the exit summary, a process's CPU time |
//!
//! Dependencies: the fitting core (`dexrig-fit`), the contract (`dexrig-contract`, no
//! iceoryx2), the recording's messages, reader and logger (`dexrig-recording`), the rig's
//! calibration and the file rules; never iceoryx2, the simulator or the cli.

pub mod assembler;
pub mod budget;
pub mod config;
pub mod detect_worker;
pub mod fusion;
pub mod hand_shape;
pub mod init;
pub mod lockstep;
pub mod offline;
pub mod record;
pub mod set;
pub mod shape_file;
pub mod stats;
pub mod tracker;
pub mod worker_pace;
