//! The `dexrig` command-line tool's library: everything `main.rs` dispatches to, kept here so
//! integration tests can call it.
//!
//! | module | what |
//! |---|---|
//! | [`bop_io`] | BOP files: results CSV, `scene_camera.json`, 16-bit depth PNG |
//! | [`detect`] | `dexrig detect`: objects found from depth alone on a BOP scene, as BOP results |
//! | [`refine`] | `dexrig refine`: depth refinement of BOP pose estimates |
//! | [`demo`] | `dexrig demo`: the rig as real processes (8 sim cameras + the daemon) |
//! | [`fit`] | `dexrig fit`: a recording fitted again offline by the tracker (`dexrig-track`) |
//! | [`inspect`] | `dexrig inspect`: what a recording holds, read linearly |
//! | [`replay`] | `dexrig replay`: a recording through the rig as processes (capture replay + daemon) |
//! | [`flag`] | the range-checked values of the flags, from one table |
//! | [`cmd`] | what the commands' entries share: output rule, stop handler, `--json`, mesh flag, sim scene flags |
//! | [`fitted`] | a fitted recording read for `eval` and `export`: poses, truth, configuration |
//! | [`eval`] | `dexrig eval`: a fitted recording scored with ADD(-S), BOP AR, MPJPE, PCK AUC |
//! | [`eval_plot`] | `dexrig eval --plot`: error over time and the PCK curve, as PNG |
//! | [`export`] | `dexrig export`: poses as DexYCB `pose.npz`, BOP CSV, dex-ycb-toolkit HPE |
//! | [`recover`] | `dexrig recover`: a broken recording's readable records, rewritten whole |
//! | [`import_dexycb`] | `dexrig import-dexycb`: a DexYCB sequence as a raw recording |
//! | [`export_mesh`] | `dexrig export-mesh`: a built-in object as OBJ |
//! | [`render`] | `dexrig render`: one set of a recording drawn as a PNG (cloud, fitted meshes by residual, truth) |
//! | [`demo_offline`] | `dexrig demo --offline`: single-process rigid tracking demo |
//! | [`launch`] | launches a rig as processes (the capture processes and the daemon; `RigSpec`, `RigRun`) |
//! | [`bench`] | `dexrig bench …` |
//! | [`bench_accuracy`] | `dexrig bench accuracy`: the tracker against a foreign hand and YCB scans |
//! | [`bench_detect`] | `dexrig bench detect`: the detector on the real frame and on lying / touching scenes |
//! | [`bench_latency`] | `dexrig bench latency`: the pipeline as processes, per-stage latency |
//! | [`bench_refine`] | `dexrig bench refine`: refinement on generated scenes (small, glossy, occluded) |
//! | [`bench_transport`] | `dexrig bench transport`: shared memory vs a Unix socket |
//! | [`bench_sim_render`] | `dexrig bench sim-render`: the sim's render and noise time |
//! | [`points_io`] | raw f32 xyz point files |
//! | [`scene_cloud`] | the daemon's hand-search cloud of the sim scene, in-process |

pub mod bench;
pub mod bench_accuracy;
pub mod bench_detect;
pub mod bench_latency;
pub mod bench_refine;
pub mod bench_sim_render;
pub mod bench_transport;
pub mod bop_io;
pub mod cmd;
pub mod demo;
pub mod demo_offline;
pub mod detect;
pub mod eval;
pub mod eval_plot;
pub mod export;
pub mod export_mesh;
pub mod fit;
pub mod fitted;
pub mod flag;
pub mod import_dexycb;
pub mod inspect;
pub mod launch;
pub mod points_io;
pub mod recover;
pub mod refine;
pub mod render;
pub mod replay;
pub mod scene_cloud;
