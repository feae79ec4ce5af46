//! `dexrig`: the dexrig command-line tool. See `dexrig --help`.
//!
//! A table of the commands and a dispatch: each command's module owns its arguments (a clap
//! `Args` struct) and its entry (`command`, returning the exit status).

use std::process::ExitCode;

use clap::{Parser, Subcommand};

use dexrig::{
    bench, bench_accuracy, bench_detect, bench_latency, bench_refine, bench_sim_render,
    bench_transport, demo, detect, eval, eval_plot, export, export_mesh, fit, import_dexycb,
    inspect, recover, refine, render, replay,
};

/// dexrig: capture-and-fit rig for recording people grasping objects (DexYCB-style).
///
/// Fits object meshes to fused multi-camera depth by minimising the DexYCB depth energy
/// E_depth = mean_i |SDF(d_i, M(P))|² with an analytic gradient through a BVH.
#[derive(Parser, Debug)]
#[command(name = "dexrig", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// The rig as real processes: 8 simulated dexrig-capture cameras render the WebXR hand
    /// grasping YCB scans, dexrig-fitd finds and tracks them from depth alone, records
    /// demo.mcap (open it in Foxglove); prints frames, partial and dropped sets, latency, and
    /// ADD-S and MPJPE scored against the sim outside the daemon. `--offline` runs the older
    /// single-process rigid demo instead.
    Demo(demo::DemoArgs),
    /// Fit a recording again, offline: its depth set by set through the daemon's tracker, in
    /// one process, as fast as the CPU allows; writes the daemon's topics to --out. A recording
    /// made with `logging.depth_every = 1` (e.g. `dexrig demo --depth-every 1`) is fitted to
    /// the live poses exactly.
    Fit(fit::FitArgs),
    /// Replay a recording through the rig as processes: one `dexrig-capture --source replay`
    /// per recorded camera on one epoch (at the recorded times / --speed) and `dexrig-fitd` with
    /// the recorded configuration, recording --out; prints the daemon's summary and, when the
    /// recording has truth, `dexrig eval` of the output.
    Replay(replay::ReplayArgs),
    /// What a recording holds: topics (schema, messages, bytes, rate), duration, each camera's
    /// depth frames and gaps, the sets the daemon dropped or fitted partial, metadata, and
    /// whether the file is complete with its summary. Any MCAP file, read linearly, up to where
    /// a broken one breaks.
    Inspect(inspect::InspectArgs),
    /// A DexYCB sequence folder as a raw recording (every serial's depth at 30 fps, the
    /// calibration, the truth of pose.npz and labels_*.npz, and a daemon configuration), for
    /// `dexrig fit` and `dexrig-capture --source replay`. Missing frames are reported, not
    /// invented.
    ImportDexycb(import_dexycb::ImportArgs),
    /// Score a fitted recording against its truth: ADD, ADD-S, their AUC (0-10 cm), recall at
    /// 10 % of the diameter, BOP's MSSD/MSPD/VSD recalls and AR per object; MPJPE, PA-MPJPE
    /// and the PCK AUC (0-50 mm) of the hand, per keypoint too; over time with --plot.
    Eval(eval::EvalArgs),
    /// Rescue a broken recording (cut short, corrupt bytes, no summary): every readable
    /// record, read linearly past damaged chunks, rewritten as a complete MCAP with summary and
    /// index; reports the messages and bytes lost. Any MCAP file.
    Recover(recover::RecoverArgs),
    /// A fitted recording's poses as a DexYCB pose.npz (`dexycb`), a BOP results CSV per
    /// camera (`bop`) or a dex-ycb-toolkit HPE result file (`hpe`).
    Export(export::ExportArgs),
    /// Refine 6D pose estimates (BOP results CSV) against depth images of a BOP scene.
    Refine(refine::RefineArgs),
    /// Find known objects in a BOP scene from depth alone (point-pair-feature voting, each
    /// pose refined and verified on the depth): a BOP results CSV that `refine --estimates`
    /// reads as it is.
    Detect(detect::DetectArgs),
    /// Benchmarks (closest-point throughput, solver convergence) and their input files.
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Write a built-in demo object as OBJ (metres), e.g. for peer benchmarks or a viewer.
    ExportMesh(export_mesh::ExportMeshArgs),
    /// Draw one set of a recording as a PNG: the fused cloud, the fitted meshes and hand
    /// coloured by their residual, and the truth as a wireframe when the recording has it,
    /// from a camera of the rig (--camera) or an orbit view (--orbit).
    Render(render::RenderArgs),
}

#[derive(Subcommand, Debug)]
enum BenchCommand {
    /// Closest point + gradient throughput of the BVH on a mesh and a point file.
    Sdf(bench::SdfBenchArgs),
    /// `dexrig refine`'s refinement on generated scenes with real YCB scans: small objects,
    /// glossy depth holes, a hand in front; starts 2 cm / 10° off the truth.
    Refine(bench_refine::RefineBenchArgs),
    /// The global detector (what `dexrig detect` runs) on the real YCB-Video frame and on
    /// generated table-top scenes of YCB scans lying, touching and leaning (the sim's resting
    /// and random placements): objects found, ADD-S detected and refined, refinement trials
    /// from 2 cm / 10° off, time per image.
    Detect(bench_detect::DetectBenchArgs),
    /// Iterations and time to converge: Levenberg–Marquardt vs gradient descent.
    Solve(bench::SolveBenchArgs),
    /// Per-frame time of the warm-started joint hand + object solve on the scripted grasp.
    Fit(bench::FitBenchArgs),
    /// Publish → receive latency of 640×480 depth frames from N camera processes: iceoryx2
    /// shared memory (zero-copy), then a copying Unix socket, each for SECONDS, same frames.
    Transport(bench_transport::TransportArgs),
    /// Per-frame per-camera time of the simulated D415 (render, noise before/after edge
    /// artefacts, quantisation), one thread.
    SimRender(bench_sim_render::SimRenderArgs),
    /// The pipeline as real processes (N capture processes + dexrig-fitd, recording on):
    /// per-stage latency from capture, dropped/partial frame sets, CPU per process.
    Latency(bench_latency::LatencyArgs),
    /// The tracker against a scene it was not built from: the sim renders the chosen hand
    /// (default: the WebXR hand) and the YCB scans as real processes, dexrig-fitd fits the
    /// default hand; every pose set is scored against the sim scene outside the daemon.
    Accuracy(bench_accuracy::AccuracyArgs),
    /// Internal: one publisher process of `bench transport` (frame and start time on stdin).
    #[command(hide = true)]
    TransportPublisher(bench_transport::PublisherArgs),
    /// Write N seeded points within about SHELL metres of a mesh's surface (f32 xyz).
    Points(bench::PointsArgs),
}

/// The command's entry: its exit status.
fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Demo(a) => demo::command(a),
        Command::Fit(a) => fit::command(a),
        Command::Replay(a) => replay::command(a),
        Command::Inspect(a) => inspect::command(a),
        Command::ImportDexycb(a) => import_dexycb::command(a),
        Command::Eval(a) => eval_plot::command(a),
        Command::Recover(a) => recover::command(a),
        Command::Export(a) => export::command(a),
        Command::Refine(a) => refine::command(a),
        Command::Detect(a) => detect::command(a),
        Command::Bench(b) => bench_command(b),
        Command::ExportMesh(a) => export_mesh::command(a),
        Command::Render(a) => render::command(a),
    }
}

/// `dexrig bench …`: the benchmark's entry.
fn bench_command(cmd: BenchCommand) -> anyhow::Result<ExitCode> {
    match cmd {
        BenchCommand::Sdf(a) => bench::sdf_command(a),
        BenchCommand::Refine(a) => bench_refine::command(a),
        BenchCommand::Detect(a) => bench_detect::command(a),
        BenchCommand::Solve(a) => bench::solve_command(a),
        BenchCommand::Fit(a) => bench::fit_command(a),
        BenchCommand::Transport(a) => bench_transport::command(a),
        BenchCommand::SimRender(a) => bench_sim_render::command(a),
        BenchCommand::Latency(a) => bench_latency::command(a),
        BenchCommand::Accuracy(a) => bench_accuracy::command(a),
        BenchCommand::TransportPublisher(a) => bench_transport::publisher_command(a),
        BenchCommand::Points(a) => bench::points_command(a),
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
