//! `dexrig`: the dexrig command-line tool. See `dexrig --help`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use clap::{Args, Parser, Subcommand};

use dexrig::flag;
use dexrig::{
    bench, bench_transport, demo_offline, eval, export, fit, import_dexycb, points_io, refine,
};
use dexrig_fit::mesh::shapes::{builtin, BUILTIN_OBJECTS};
use dexrig_fit::mesh::{load_mesh_repaired, write_obj, Mesh, MeshUnits};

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
    Demo(DemoArgs),
    /// Fit a recording again, offline: its depth set by set through the daemon's tracker, in
    /// one process, as fast as the CPU allows; writes the daemon's topics to --out. A recording
    /// made with `logging.depth_every = 1` (e.g. `dexrig demo --depth-every 1`) is fitted to
    /// the live poses exactly.
    Fit(FitArgs),
    /// Replay a recording through the rig as processes: one `dexrig-capture --source replay`
    /// per recorded camera on one epoch (at the recorded times / --speed) and `dexrig-fitd` with
    /// the recorded configuration, recording --out; prints the daemon's summary and, when the
    /// recording has truth, `dexrig eval` of the output.
    Replay(dexrig::replay::ReplayArgs),
    /// What a recording holds: topics (schema, messages, bytes, rate), duration, each camera's
    /// depth frames and gaps, the sets the daemon dropped or fitted partial, metadata, and
    /// whether the file is complete with its summary. Any MCAP file, read linearly, up to where
    /// a broken one breaks.
    Inspect {
        /// The MCAP file.
        file: PathBuf,
        /// Print the report as one JSON object.
        #[arg(long)]
        json: bool,
    },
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
    Recover(dexrig::recover::RecoverArgs),
    /// A fitted recording's poses as a DexYCB pose.npz (`dexycb`), a BOP results CSV per
    /// camera (`bop`) or a dex-ycb-toolkit HPE result file (`hpe`).
    Export(export::ExportArgs),
    /// Refine 6D pose estimates (BOP results CSV) against depth images of a BOP scene.
    Refine(RefineArgs),
    /// Find known objects in a BOP scene from depth alone (point-pair-feature voting, each
    /// pose refined and verified on the depth): a BOP results CSV that `refine --estimates`
    /// reads as it is.
    Detect(DetectArgs),
    /// Benchmarks (closest-point throughput, solver convergence) and their input files.
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Write a built-in demo object as OBJ (metres), e.g. for peer benchmarks or a viewer.
    ExportMesh {
        /// Built-in object: box (003_cracker_box size), cylinder (002_master_chef_can), sphere.
        #[arg(long, default_value = "box")]
        object: String,
        /// Output .obj path.
        #[arg(long)]
        out: PathBuf,
        /// Replace an existing --out.
        #[arg(long)]
        force: bool,
    },
}

/// The sim scene and start of `dexrig demo` and `dexrig bench accuracy`.
#[derive(Args, Debug)]
struct SceneArgs {
    /// The hand the sim renders: `webxr` (the WebXR generic hand from the data folder, not
    /// the model the tracker fits; the demo falls back to the default hand when the file is
    /// absent), `dart` (DART's hand model from the data folder, a third shape) or `default`
    /// (the tracker's own model).
    #[arg(long, default_value = "webxr", value_parser = ["default", "webxr", "dart"])]
    hand_model: String,
    /// The rendered hand's size (0.8–1.2).
    #[arg(long, default_value_t = 1.0, value_parser = flag::hand_scale)]
    hand_scale: f64,
    /// `right` or `left`.
    #[arg(long, default_value = "right", value_parser = ["right", "left"])]
    side: String,
    /// `none`: the daemon finds hand and objects from depth alone; `truth`: it starts (and
    /// restarts) them from the sim's truth service.
    #[arg(long, default_value = "none", value_parser = ["truth", "none"])]
    init: String,
    /// How the sim places its table objects (not the grasped can): `upright` (standing, as
    /// always), `resting` (each in one of its stable resting poses: a box on its side, the
    /// drill on its back; turned and shifted by --seed) or `random` (resting, plus one pair
    /// touching or one object leaning on another).
    #[arg(long, default_value = "upright", value_parser = ["upright", "resting", "random"])]
    objects_pose: String,
}

impl SceneArgs {
    fn objects_pose(&self) -> dexrig_capture::sim::ObjectsPose {
        dexrig_capture::sim::ObjectsPose::parse(&self.objects_pose).unwrap_or_default()
    }

    fn hand(&self) -> anyhow::Result<dexrig_capture::sim::SimHand> {
        dexrig_capture::sim::SimHand::parse(&self.hand_model)
            .ok_or_else(|| anyhow::anyhow!("--hand-model {}", self.hand_model))
    }

    fn side(&self) -> dexrig_fit::hand::Side {
        if self.side == "left" {
            dexrig_fit::hand::Side::Left
        } else {
            dexrig_fit::hand::Side::Right
        }
    }
}

#[derive(Args, Debug)]
struct DemoArgs {
    /// Seconds of the scripted grasp (30 fps), above 0, at most 86400.
    #[arg(long, default_value_t = 10.0, value_parser = flag::seconds)]
    seconds: f64,
    /// Simulated cameras (1–8).
    #[arg(long, default_value_t = 8, value_parser = flag::sim_cameras)]
    cameras: usize,
    /// The recording. Left out: `demo.mcap`, or the first free `demo-NNN.mcap` beside it
    /// when that exists (so running the demo again never replaces an earlier recording). Given
    /// and existing: refused unless `--force`.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Replace an existing --out.
    #[arg(long)]
    force: bool,
    /// Render the cameras live instead of pre-rendering the 10 s grasp loop at start (on a
    /// 2-core machine live rendering of 8 cameras takes most of the CPU, so frames run late).
    #[arg(long)]
    live: bool,
    #[command(flatten)]
    scene: SceneArgs,
    /// Record the depth of every N-th frame set (the daemon's `logging.depth_every`); 1 makes
    /// a recording `dexrig fit` can fit again.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    depth_every: u32,
    /// The single-process offline rigid demo (the options below apply to it only).
    #[arg(long)]
    offline: bool,
    /// Offline: built-in object to track: box, cylinder or sphere.
    #[arg(long, default_value = "box")]
    object: String,
    /// Offline: frames to simulate (30 fps; 300 = 10 s), 1–100000.
    #[arg(long, default_value_t = 300, value_parser = flag::frames)]
    frames: usize,
    /// Seed of the simulated depth noise (offline), and of the placement with --objects-pose
    /// resting or random (which then seeds the sim cameras' noise too).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Exact depth instead of D415-like noise.
    #[arg(long)]
    no_noise: bool,
    /// Fit with exact BVH closest points only (no precomputed distance grid).
    #[arg(long)]
    exact: bool,
    /// Print the summary as one JSON object.
    #[arg(long)]
    json: bool,
}

#[derive(Args, Debug)]
struct FitArgs {
    /// The recording (MCAP written by dexrig-fitd, with depth of every set).
    recording: PathBuf,
    /// The daemon configuration; default: the one recorded in the file.
    #[arg(long)]
    config: Option<PathBuf>,
    /// The output recording.
    #[arg(long)]
    out: PathBuf,
    /// Start from the tracker's snapshot (`/fit/state`) at or before this many seconds after
    /// the first set.
    #[arg(long, value_parser = flag::from_s)]
    from_s: Option<f64>,
    /// Solver threads, 1–256 (default: the configuration's).
    #[arg(long, value_parser = flag::threads)]
    threads: Option<usize>,
    /// Start hand and objects from the recorded truth (default: as the recording was made).
    #[arg(long)]
    init_from_truth: bool,
    /// Replace an existing --out.
    #[arg(long)]
    force: bool,
    /// Print the summary as one JSON object.
    #[arg(long)]
    json: bool,
}

#[derive(Args, Debug)]
struct RefineArgs {
    /// BOP scene folder: scene_camera.json and depth/{im_id:06d}.png.
    #[arg(long)]
    scene_dir: PathBuf,
    /// Folder with obj_{obj_id:06d}.ply or .obj models.
    #[arg(long)]
    models: PathBuf,
    /// Input estimates, BOP results CSV: scene_id,im_id,obj_id,score,R,t,time (t in mm).
    #[arg(long)]
    estimates: PathBuf,
    /// Output CSV, same format, refined R and t; time = estimator time + refinement time.
    #[arg(long)]
    out: PathBuf,
    /// Units of the model files: mm (BOP) or m.
    #[arg(long, default_value = "mm")]
    model_units: MeshUnits,
    /// Worker threads, 1–256 (results do not depend on it).
    #[arg(long, default_value_t = 2, value_parser = flag::threads)]
    threads: usize,
    /// Replace an existing --out.
    #[arg(long)]
    force: bool,
}

#[derive(Args, Debug)]
struct DetectArgs {
    /// BOP scene folder: scene_camera.json, depth/{im_id:06d}.png (and scene_gt.json for the
    /// default targets).
    #[arg(long)]
    scene_dir: PathBuf,
    /// Folder with obj_{obj_id:06d}.ply or .obj models (or the YCB scans by name).
    #[arg(long)]
    models: PathBuf,
    /// Units of the model files: mm (BOP) or m.
    #[arg(long, default_value = "mm")]
    model_units: MeshUnits,
    /// The objects to find, BOP test_targets JSON; default: the object ids (only) of the
    /// scene's scene_gt.json.
    #[arg(long)]
    targets: Option<PathBuf>,
    /// Output, BOP results CSV: scene_id,im_id,obj_id,score,R,t,time (t in mm, in the frame
    /// of the given meshes; time: the image's detection time, s).
    #[arg(long)]
    out: PathBuf,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
    /// Worker threads, 1–256 (results do not depend on it).
    #[arg(long, default_value_t = 2, value_parser = flag::threads)]
    threads: usize,
    /// Replace an existing --out.
    #[arg(long)]
    force: bool,
}

#[derive(Subcommand, Debug)]
enum BenchCommand {
    /// Closest point + gradient throughput of the BVH on a mesh and a point file.
    Sdf {
        /// Mesh (.obj/.ply, metres) or builtin:NAME.
        #[arg(long)]
        mesh: String,
        /// Points: raw little-endian f32 x,y,z triples (metres).
        #[arg(long)]
        points: PathBuf,
        /// Rayon threads, 1–256.
        #[arg(long, default_value_t = 1, value_parser = flag::threads)]
        threads: usize,
        /// Association gate (m, above 0, at most 10): only points within it are associated (and
        /// cheap to reject).
        #[arg(long, value_parser = flag::gate_m)]
        max_dist: Option<f64>,
        /// Timed passes over all points (the median is reported), 1–1000.
        #[arg(long, default_value_t = 15, value_parser = flag::passes)]
        passes: usize,
        /// Also build and time a precomputed distance grid of this node spacing (m, 0.0005–0.1),
        /// and report its error against the exact distance.
        #[arg(long, value_parser = flag::grid_m)]
        grid: Option<f64>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// `dexrig refine`'s refinement on generated scenes with real YCB scans: small objects,
    /// glossy depth holes, a hand in front; starts 2 cm / 10° off the truth.
    Refine {
        /// Trials per object and condition, 1–10000.
        #[arg(long, default_value_t = 8, value_parser = flag::trials)]
        trials: usize,
        /// Seed of the scenes and starts.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// The refinement without its multi-start and supporting-plane removal (one start, every
        /// point), for comparison.
        #[arg(long)]
        plain: bool,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// The global detector (what `dexrig detect` runs) on the real YCB-Video frame and on
    /// generated table-top scenes of YCB scans lying, touching and leaning (the sim's resting
    /// and random placements): objects found, ADD-S detected and refined, refinement trials
    /// from 2 cm / 10° off, time per image.
    Detect {
        /// Generated scenes per placement mode (resting, random), 0–1000.
        #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u64).range(0..=1000))]
        seeds: u64,
        /// Refinement trials per object and scene, 0–10000.
        #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u64).range(0..=10000))]
        trials: u64,
        /// Rayon threads, 1–256 (results do not depend on it).
        #[arg(long, default_value_t = 2, value_parser = flag::threads)]
        threads: usize,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Iterations and time to converge: Levenberg–Marquardt vs gradient descent.
    Solve {
        /// Mesh (.obj/.ply, metres) or builtin:NAME.
        #[arg(long, default_value = "builtin:box")]
        mesh: String,
        /// Perturbed starts, 1–10000.
        #[arg(long, default_value_t = 10, value_parser = flag::trials)]
        trials: usize,
        /// Initial translation error (mm, 0–1000).
        #[arg(long, default_value_t = 20.0, value_parser = flag::init_mm)]
        init_mm: f64,
        /// Initial rotation error (deg, 0–180).
        #[arg(long, default_value_t = 10.0, value_parser = flag::init_deg)]
        init_deg: f64,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Per-frame time of the warm-started joint hand + object solve on the scripted grasp.
    Fit {
        /// Point budget per frame (fused cloud voxel-downsampled to at most this), 100–2000000.
        #[arg(long, default_value_t = 20000, value_parser = flag::budget_points)]
        points: usize,
        /// Rayon threads, 1–256.
        #[arg(long, default_value_t = 2, value_parser = flag::threads)]
        threads: usize,
        /// Frames timed (from the start of the grasp's closing phase), 1–10000.
        #[arg(long, default_value_t = 60, value_parser = flag::bench_frames)]
        frames: usize,
        /// Exact BVH for the object instead of its 2 mm distance grid.
        #[arg(long)]
        exact_object: bool,
        /// Early LM passes on the hand's per-bone grids, then exact ones (default: exact only).
        #[arg(long)]
        hand_grid: bool,
        /// Exact-mesh linearisations after the hand's grid passes, 0–50.
        #[arg(long, default_value_t = dexrig_fit::joint::JointOptions::default().hand_grid_exact_iterations, value_parser = flag::iterations0)]
        hand_exact_iterations: usize,
        /// Most LM linearisations per frame, 1–50.
        #[arg(long, default_value_t = dexrig_fit::joint::JointOptions::default().max_iterations, value_parser = flag::iterations)]
        max_iterations: usize,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Publish → receive latency of 640×480 depth frames from N camera processes: iceoryx2
    /// shared memory (zero-copy), then a copying Unix socket, each for SECONDS, same frames.
    Transport {
        /// Camera (publisher) processes, 1–64.
        #[arg(long, default_value_t = 8, value_parser = flag::publishers)]
        cameras: usize,
        /// Frames per second per camera (Hz, 0.1–1000).
        #[arg(long, default_value_t = 30.0, value_parser = flag::fps)]
        fps: f64,
        /// Publishing time per transport (s, above 0, at most 3600).
        #[arg(long, default_value_t = 20.0, value_parser = flag::bench_seconds)]
        seconds: f64,
        /// Noise seed of the pre-rendered sim frames.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Spread the cameras' frame slots over the frame period (default: all cameras
        /// publish in the same slot, like hardware-synced cameras).
        #[arg(long)]
        stagger: bool,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Per-frame per-camera time of the simulated D415 (render, noise before/after edge
    /// artefacts, quantisation), one thread.
    SimRender {
        /// Cameras of the sim rig (1–8).
        #[arg(long, default_value_t = 8, value_parser = flag::sim_cameras)]
        cameras: usize,
        /// Grasp slots per camera, spread over the script, 1–10000.
        #[arg(long, default_value_t = 30, value_parser = flag::bench_frames)]
        frames: usize,
        /// Frame rate for the cores-needed figure (Hz, 0.1–1000).
        #[arg(long, default_value_t = 30.0, value_parser = flag::fps)]
        fps: f64,
        /// Noise seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// The pipeline as real processes (N capture processes + dexrig-fitd, recording on):
    /// per-stage latency from capture, dropped/partial frame sets, CPU per process.
    Latency {
        /// Camera processes (1–8).
        #[arg(long, default_value_t = 8, value_parser = flag::sim_cameras)]
        cameras: usize,
        /// Frames per second (Hz, 0.1–1000).
        #[arg(long, default_value_t = 30.0, value_parser = flag::fps)]
        fps: f64,
        /// Measured seconds (after every camera is ready), above 0, at most 86400.
        #[arg(long, default_value_t = 60.0, value_parser = flag::seconds)]
        seconds: f64,
        /// Render live instead of publishing pre-rendered frames.
        #[arg(long)]
        live: bool,
        /// Run N busy threads beside the rig for its whole length (the other work of a rig
        /// computer: a viewer, a copy job), 0–64. The JSON records it as `load`.
        #[arg(long, default_value_t = 0, value_parser = flag::load)]
        load: usize,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// The tracker against a scene it was not built from: the sim renders the chosen hand
    /// (default: the WebXR hand) and the YCB scans as real processes, dexrig-fitd fits the
    /// default hand; every pose set is scored against the sim scene outside the daemon.
    Accuracy {
        #[command(flatten)]
        scene: SceneArgs,
        /// Seconds of pose sets scored, above 0, at most 86400.
        #[arg(long, default_value_t = 20.0, value_parser = flag::seconds)]
        seconds: f64,
        /// Busy threads beside the rig for its whole length (a slower machine), 0–64.
        #[arg(long, default_value_t = 0, value_parser = flag::load)]
        load: usize,
        /// `estimate`: the daemon estimates the subject's hand shape from its first tracked
        /// sets, then freezes it; `fixed`: it keeps its model's own shape.
        #[arg(long, default_value = "estimate", value_parser = ["estimate", "fixed"])]
        shape: String,
        /// Seed of the placement with --objects-pose resting or random (which then seeds the
        /// sim cameras' noise too).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Internal: one publisher process of `bench transport` (frame and start time on stdin).
    #[command(hide = true)]
    TransportPublisher {
        /// Transport.
        #[arg(long)]
        transport: bench_transport::Transport,
        /// Camera index (0–63).
        #[arg(long, value_parser = flag::camera_index)]
        camera: usize,
        /// Rig prefix of the service names.
        #[arg(long)]
        rig: String,
        /// Socket path (uds).
        #[arg(long)]
        socket: Option<PathBuf>,
        /// Frames per second (Hz, 0.1–1000).
        #[arg(long, value_parser = flag::fps)]
        fps: f64,
        /// Publishing time (s, above 0, at most 3600).
        #[arg(long, value_parser = flag::bench_seconds)]
        seconds: f64,
        /// Frame width (px, 1–4096).
        #[arg(long, value_parser = clap::value_parser!(u32).range(1..=4096))]
        width: u32,
        /// Frame height (px, 1–4096).
        #[arg(long, value_parser = clap::value_parser!(u32).range(1..=4096))]
        height: u32,
        /// Offset of this camera's slots from the common start (ns).
        #[arg(long, default_value_t = 0)]
        phase_ns: u64,
    },
    /// Write N seeded points within about SHELL metres of a mesh's surface (f32 xyz).
    Points {
        /// Mesh (.obj/.ply, metres) or builtin:NAME.
        #[arg(long)]
        mesh: String,
        /// Number of points, 1–20000000 (what `bench sdf --points` reads).
        #[arg(long, value_parser = flag::point_count)]
        count: usize,
        /// RMS distance from the surface (m, 0–1).
        #[arg(long, default_value_t = 0.005, value_parser = flag::shell_m)]
        shell: f64,
        /// Seed.
        #[arg(long, default_value_t = 12345)]
        seed: u64,
        /// Output file.
        #[arg(long)]
        out: PathBuf,
        /// Replace an existing --out.
        #[arg(long)]
        force: bool,
    },
}

fn load_any_mesh(spec: &str) -> anyhow::Result<(String, Mesh)> {
    if let Some(name) = spec.strip_prefix("builtin:") {
        let mesh = builtin(name).with_context(|| {
            format!(
                "unknown built-in mesh '{name}': choose one of {}",
                BUILTIN_OBJECTS.map(|o| o.0).join(", ")
            )
        })?;
        return Ok((name.to_owned(), mesh));
    }
    let path = Path::new(spec);
    let (mesh, repair) = load_mesh_repaired(path, MeshUnits::Metres)?;
    if repair.dropped_faces > 0 {
        eprintln!(
            "note: {spec}: merged {} duplicated vertices and dropped {} zero-area faces",
            repair.welded_vertices, repair.dropped_faces
        );
    }
    let name = path
        .file_stem()
        .map_or_else(|| spec.to_owned(), |s| s.to_string_lossy().into_owned());
    Ok((name, mesh))
}

/// The temporary file of `out` by the output rule (`dexrig_files`): an existing file only with
/// `force`, never one of `inputs`, a device, FIFO or folder; [`dexrig_files::OutputFile::commit`]
/// renames it into place.
fn output(out: &Path, force: bool, inputs: &[&Path]) -> anyhow::Result<dexrig_files::OutputFile> {
    Ok(dexrig_files::OutputFile::create(
        out,
        &dexrig_files::OutputRule {
            force,
            inputs,
            what: "--out",
        },
    )?)
}

/// SIGINT, SIGTERM and SIGHUP to a one-shot command that writes a file: its temporary output
/// files are removed (an old output stays as it was; nothing partial is left) and it exits
/// with 128 + the signal: 130, 143, 129. SIGXFSZ is caught too, so a file-size limit gives a
/// write error naming the file. One handler per process: `dexrig demo` has its own
/// (ctrlc) and `dexrig replay` iceoryx2's, so neither calls this.
fn remove_outputs_on_stop(what: &'static str) -> anyhow::Result<()> {
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM, SIGXFSZ};
    // A file-size limit (RLIMIT_FSIZE) makes a write fail with EFBIG, reported with the
    // file's name, instead of killing the process with SIGXFSZ.
    signal_hook::flag::register(SIGXFSZ, std::sync::Arc::default())
        .context("cannot handle SIGXFSZ")?;
    let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM, SIGHUP])
        .context("cannot install the SIGINT/SIGTERM/SIGHUP handler")?;
    std::thread::Builder::new()
        .name("dexrig-stop".into())
        .spawn(move || {
            if let Some(sig) = signals.forever().next() {
                dexrig_files::cleanup_pending();
                let name = match sig {
                    SIGINT => "SIGINT",
                    SIGTERM => "SIGTERM",
                    _ => "SIGHUP",
                };
                eprintln!(
                    "dexrig {what}: interrupted by {name}: its unfinished output was removed"
                );
                std::process::exit(128 + sig);
            }
        })
        .context("cannot start the signal thread")?;
    Ok(())
}

/// `demo.mcap`, or the first of `demo-001.mcap` … `demo-999.mcap` that does not exist (the
/// daemon's own `-NNN` rule for a recording it would not overwrite); `demo.mcap` again when
/// all exist, which the output rule then refuses without `--force`.
fn default_demo_out() -> PathBuf {
    let first = PathBuf::from("demo.mcap");
    if std::fs::symlink_metadata(&first).is_err() {
        return first;
    }
    (1..=999)
        .map(|n| PathBuf::from(format!("demo-{n:03}.mcap")))
        .find(|p| std::fs::symlink_metadata(p).is_err())
        .unwrap_or(first)
}

fn print_json<T: serde::Serialize>(v: &T) -> anyhow::Result<()> {
    println!("{}", serde_json::to_string(v)?);
    Ok(())
}

fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Demo(a) => demo_cmd(a),
        Command::Inspect { file, json } => {
            let r = dexrig::inspect::inspect(&file)?;
            if json {
                print_json(&r)?;
            } else {
                dexrig::inspect::print(&r);
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::ImportDexycb(a) => import_dexycb_cmd(a),
        Command::Eval(a) => eval_cmd(a),
        Command::Recover(a) => recover_cmd(a),
        Command::Export(a) => export_cmd(a),
        Command::Fit(a) => fit_cmd(a),
        Command::Replay(a) => replay_cmd(a),
        Command::Detect(a) => detect_cmd(a),
        Command::Refine(a) => refine_cmd(a),
        Command::ExportMesh { object, out, force } => {
            remove_outputs_on_stop("export-mesh")?;
            let (_, m) = load_any_mesh(&format!("builtin:{object}"))?;
            let mut file = output(&out, force, &[])?;
            write_obj(&m, file.file())
                .with_context(|| format!("{}: cannot write", out.display()))?;
            file.commit()?;
            println!(
                "wrote {} ({} vertices, {} triangles)",
                out.display(),
                m.vertices().len(),
                m.faces().len()
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Bench(b) => bench_cmd(b),
    }
}

/// `dexrig demo`: the rig as processes, or `--offline` the single-process rigid demo.
fn demo_cmd(a: DemoArgs) -> anyhow::Result<ExitCode> {
    if !a.offline {
        let s = dexrig::demo::run(&dexrig::demo::RigDemoOptions {
            seconds: a.seconds,
            cameras: a.cameras,
            mcap: a.out.clone().unwrap_or_else(default_demo_out),
            live: a.live,
            hand: a.scene.hand()?,
            hand_scale: a.scene.hand_scale,
            side: a.scene.side(),
            init_truth: a.scene.init == "truth",
            depth_every: a.depth_every,
            force: a.force,
            objects_pose: a.scene.objects_pose(),
            seed: a.seed,
        })?;
        if a.json {
            print_json(&s)?;
        } else {
            dexrig::demo::print(&s);
        }
    } else {
        let s = demo_offline::run(&demo_offline::DemoOptions {
            object: a.object,
            frames: a.frames,
            seed: a.seed,
            noise: !a.no_noise,
            grid_voxel_m: (!a.exact).then_some(0.002),
        })?;
        if a.json {
            print_json(&s)?;
        } else {
            demo_offline::print_summary(&s);
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// `dexrig import-dexycb`.
fn import_dexycb_cmd(a: import_dexycb::ImportArgs) -> anyhow::Result<ExitCode> {
    remove_outputs_on_stop("import-dexycb")?;
    let s = import_dexycb::run(&a)?;
    if a.json {
        print_json(&s)?;
    } else {
        import_dexycb::print(&s);
    }
    Ok(ExitCode::SUCCESS)
}

/// `dexrig eval`.
fn eval_cmd(a: eval::EvalArgs) -> anyhow::Result<ExitCode> {
    if let Some(p) = &a.plot {
        // Refused before the evaluation, not after it.
        dexrig::eval_plot::check(p, &a)?;
        remove_outputs_on_stop("eval")?;
    }
    let r = eval::run(&a)?;
    if let Some(p) = &a.plot {
        dexrig::eval_plot::plot(&r, p, &a)?;
    }
    if a.json {
        print_json(&r)?;
    } else {
        eval::print(&r);
    }
    Ok(ExitCode::SUCCESS)
}

/// `dexrig recover`.
fn recover_cmd(a: dexrig::recover::RecoverArgs) -> anyhow::Result<ExitCode> {
    remove_outputs_on_stop("recover")?;
    dexrig::recover::run(&a)?;
    Ok(ExitCode::SUCCESS)
}

/// `dexrig export`.
fn export_cmd(a: export::ExportArgs) -> anyhow::Result<ExitCode> {
    remove_outputs_on_stop("export")?;
    let s = export::run(&a)?;
    println!(
        "dexrig export: {} sets into {} ({} rows)",
        s.sets, s.out, s.rows
    );
    Ok(ExitCode::SUCCESS)
}

/// `dexrig fit`.
fn fit_cmd(a: FitArgs) -> anyhow::Result<ExitCode> {
    remove_outputs_on_stop("fit")?;
    let s = fit::run(&fit::FitCmd {
        recording: a.recording,
        config: a.config,
        out: a.out,
        from_s: a.from_s,
        threads: a.threads,
        init_from_truth: a.init_from_truth,
        force: a.force,
    })?;
    if a.json {
        print_json(&s)?;
    } else {
        fit::print(&s);
    }
    Ok(ExitCode::SUCCESS)
}

/// `dexrig replay`.
fn replay_cmd(a: dexrig::replay::ReplayArgs) -> anyhow::Result<ExitCode> {
    let s = dexrig::replay::run(&a)?;
    if a.json {
        print_json(&s)?;
    } else {
        dexrig::replay::print(&s);
    }
    if s.interrupted {
        return Ok(ExitCode::from(130));
    }
    if let Some(e) = &s.eval_error {
        eprintln!(
            "error: dexrig replay: the evaluation of {} failed: {e}",
            s.out
        );
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}

/// `dexrig detect`.
fn detect_cmd(a: DetectArgs) -> anyhow::Result<ExitCode> {
    remove_outputs_on_stop("detect")?;
    let scene_camera = a.scene_dir.join("scene_camera.json");
    let scene_gt = a.scene_dir.join("scene_gt.json");
    let mut inputs: Vec<&Path> = vec![&scene_camera, &scene_gt];
    if let Some(t) = &a.targets {
        inputs.push(t);
    }
    let out = output(&a.out, a.force, &inputs)?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(a.threads.max(1))
        .build()?;
    let opts = dexrig::detect::DetectOptions {
        scene_dir: a.scene_dir.clone(),
        models: a.models.clone(),
        model_units: a.model_units,
        targets: a.targets.clone(),
        params: Default::default(),
    };
    let tmp = out.temp_path().to_path_buf();
    let mut s = pool.install(|| dexrig::detect::run(&opts, &tmp))?;
    out.commit()?;
    s.out = a.out.display().to_string();
    if a.json {
        print_json(&s)?;
    } else {
        for t in &s.per_target {
            match &t.error {
                Some(e) => eprintln!("warning: image {} object {}: {e}", t.im_id, t.obj_id),
                None => println!(
                    "image {} object {}: {} rows, best score {:.3}",
                    t.im_id, t.obj_id, t.rows, t.best_score
                ),
            }
        }
        println!(
            "found {} of {} targets in {} images ({} rows; {:.2} s per image, median) -> {}",
            s.found,
            s.targets,
            s.images,
            s.rows,
            s.image_s.p50,
            a.out.display()
        );
    }
    if s.found < s.targets {
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}

/// `dexrig refine`.
fn refine_cmd(a: RefineArgs) -> anyhow::Result<ExitCode> {
    remove_outputs_on_stop("refine")?;
    let scene_camera = a.scene_dir.join("scene_camera.json");
    let out = output(&a.out, a.force, &[&a.estimates, &scene_camera])?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(a.threads.max(1))
        .build()?;
    let opts = refine::RefineOptions {
        model_units: a.model_units,
        ..Default::default()
    };
    let tmp = out.temp_path().to_path_buf();
    let s = pool.install(|| refine::run(&a.scene_dir, &a.models, &a.estimates, &tmp, &opts))?;
    out.commit()?;
    for m in &s.malformed {
        eprintln!("error: {m} (row not written)");
    }
    for k in &s.skipped {
        eprintln!("warning: {} (written unrefined)", k.reason);
    }
    println!(
        "refined {} of {} estimates, {} written unrefined, {} malformed rows dropped -> {}",
        s.refined,
        s.refined + s.skipped.len(),
        s.skipped.len(),
        s.malformed.len(),
        a.out.display()
    );
    if !s.malformed.is_empty() || !s.skipped.is_empty() {
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}

/// `dexrig bench …`: the fitting core's benchmarks here, the rest in [`bench_rig_cmd`] and
/// [`bench_tools_cmd`].
fn bench_cmd(cmd: BenchCommand) -> anyhow::Result<ExitCode> {
    match cmd {
        BenchCommand::Sdf {
            mesh,
            points,
            threads,
            max_dist,
            passes,
            grid,
            json,
        } => {
            let (_, m) = load_any_mesh(&mesh)?;
            let pts = points_io::read_points(&points)?;
            let r = bench::bench_sdf(&m, &pts, threads, max_dist, passes, grid)?;
            if json {
                print_json(&r)?;
            } else {
                println!(
                    "{} triangles, {} points, {} threads, gate {:?}: {:.3} M queries/s (median of {} passes, {:.2} ms each); BVH build {:.2} ms",
                    r.triangles, r.points, r.threads, r.max_dist_m, r.queries_per_s / 1e6, r.passes, r.pass_ms_p50, r.build_ms
                );
                println!(
                    "  warm-started (previous pass's triangles as bounds): {:.3} M queries/s",
                    r.warm_queries_per_s / 1e6
                );
                if let Some(g) = &r.grid {
                    println!(
                        "  grid {} m: {:.3} M lookups/s, build {:.0} ms, {:.1} MB, error rms {:.3} mm max {:.3} mm",
                        g.voxel_m, g.queries_per_s / 1e6, g.build_ms, g.memory_mb, g.rms_error_m * 1e3, g.max_error_m * 1e3
                    );
                }
            }
        }
        BenchCommand::Refine {
            trials,
            seed,
            plain,
            json,
        } => {
            if trials == 0 {
                anyhow::bail!("--trials 0: use at least 1");
            }
            let mut refine = dexrig::refine::RefineOptions::default();
            if plain {
                refine.start_offset_m = 0.0;
                refine.plane_m = 0.0;
            }
            let r = dexrig::bench_refine::run(&dexrig::bench_refine::RefineBenchOptions {
                trials,
                seed,
                refine,
                ..Default::default()
            })?;
            if json {
                print_json(&r)?;
            } else {
                dexrig::bench_refine::print(&r);
            }
        }
        BenchCommand::Detect {
            seeds,
            trials,
            threads,
            json,
        } => {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads.max(1))
                .build()?;
            let r = pool.install(|| {
                dexrig::bench_detect::run(&dexrig::bench_detect::DetectBenchOptions {
                    seeds,
                    trials: trials as usize,
                    params: Default::default(),
                })
            })?;
            if json {
                print_json(&r)?;
            } else {
                dexrig::bench_detect::print(&r);
            }
        }
        BenchCommand::Solve {
            mesh,
            trials,
            init_mm,
            init_deg,
            json,
        } => {
            let (name, m) = load_any_mesh(&mesh)?;
            let r = bench::bench_solve(&name, &m, trials, init_mm, init_deg, 1)?;
            if json {
                print_json(&r)?;
            } else {
                println!(
                    "{}: {} points, start {} mm / {} deg, {} trials",
                    r.object, r.points, r.init_translation_mm, r.init_rotation_deg, r.trials
                );
                for (label, f) in [("LM", &r.lm), ("gradient descent", &r.gradient_descent)] {
                    println!(
                        "  {label:17} passes p50 {:6.0}  time p50 {:8.2} ms  error p50 {:.3} mm {:.3} deg  ADD-S max {:.3} mm",
                        f.iterations_p50, f.time_ms_p50, f.translation_error_mm_p50, f.rotation_error_deg_p50, f.add_s_mm_max
                    );
                }
            }
        }
        BenchCommand::Fit {
            points,
            threads,
            frames,
            exact_object,
            hand_grid,
            hand_exact_iterations,
            max_iterations,
            json,
        } => {
            let opts = dexrig_fit::joint::JointOptions {
                max_iterations,
                hand_grid,
                hand_grid_exact_iterations: hand_exact_iterations,
                ..Default::default()
            };
            let r = bench::bench_fit(points, threads, frames, !exact_object, opts)?;
            if json {
                print_json(&r)?;
            } else {
                println!(
                    "{} points, {} threads, {} frames: fit p50 {:.1} ms p99 {:.1} ms, {:.0} LM passes; FK+skin+refit {:.2} ms, one linearisation {:.2} ms; hand MPJPE {:.2} mm, object ADD-S {:.2} mm",
                    r.points, r.threads, r.frames, r.fit_ms.p50, r.fit_ms.p99, r.iterations.p50, r.fk_skin_refit_ms, r.linearize_ms, r.hand_mpjpe_mm, r.object_add_s_mm
                );
            }
        }
        other => return bench_rig_cmd(other),
    }
    Ok(ExitCode::SUCCESS)
}

/// `dexrig bench …`: the benchmarks of the rig as processes and of the transport (the rest:
/// [`bench_cmd`], [`bench_tools_cmd`]).
fn bench_rig_cmd(cmd: BenchCommand) -> anyhow::Result<ExitCode> {
    match cmd {
        BenchCommand::Transport {
            cameras,
            fps,
            seconds,
            seed,
            stagger,
            json,
        } => {
            let r = bench_transport::bench_transport(&bench_transport::TransportOptions {
                cameras,
                fps,
                seconds,
                seed,
                stagger,
            })?;
            if json {
                print_json(&r)?;
            } else {
                print!("{r}");
            }
        }
        BenchCommand::Accuracy {
            scene,
            seconds,
            load,
            shape,
            seed,
            json,
        } => {
            let r = dexrig::bench_accuracy::run(&dexrig::bench_accuracy::AccuracyOptions {
                hand: scene.hand()?,
                hand_scale: scene.hand_scale,
                side: scene.side(),
                init_truth: scene.init == "truth",
                seconds,
                load,
                estimate_shape: shape == "estimate",
                objects_pose: scene.objects_pose(),
                seed,
            })?;
            if json {
                print_json(&r)?;
            } else {
                println!("{}", serde_json::to_string_pretty(&r)?);
            }
        }
        BenchCommand::Latency {
            cameras,
            fps,
            seconds,
            live,
            load,
            json,
        } => {
            if load > 64 {
                anyhow::bail!("--load {load}: use 0 to 64 busy threads");
            }
            let r = dexrig::bench_latency::run(&dexrig::bench_latency::LatencyOptions {
                cameras,
                fps,
                seconds,
                live,
                load,
            })?;
            if json {
                print_json(&r)?;
            } else {
                dexrig::bench_latency::print(&r);
            }
        }
        other => return bench_tools_cmd(other),
    }
    Ok(ExitCode::SUCCESS)
}

/// `dexrig bench …`: the sim's render time, the transport benchmark's publisher process and
/// the point files (the rest: [`bench_cmd`], [`bench_rig_cmd`]).
fn bench_tools_cmd(cmd: BenchCommand) -> anyhow::Result<ExitCode> {
    match cmd {
        BenchCommand::SimRender {
            cameras,
            frames,
            fps,
            seed,
            json,
        } => {
            let r = dexrig::bench_sim_render::bench_sim_render(cameras, frames, fps, seed)?;
            if json {
                print_json(&r)?;
            } else {
                println!(
                    "sim {}x{}, {} cameras × {} frames, one thread, per frame per camera (p50 / p99 ms):",
                    r.width, r.height, r.cameras, r.frames
                );
                for (label, m) in [
                    ("render (pose+skin+raster)", r.render_ms),
                    ("noise before (Box–Muller)", r.noise_old_ms),
                    ("noise σ(z), table normals", r.noise_basic_ms),
                    ("noise with edge artefacts", r.noise_edges_ms),
                    ("quantise to mm", r.quantise_ms),
                    ("frame before (old noise)", r.frame_before_ms),
                    ("frame now", r.frame_ms),
                ] {
                    println!("  {label:26} {:7.2} / {:7.2}", m.p50, m.p99);
                }
                println!(
                    "  {} cameras at {} fps need {:.2} cores; holes {:.2}% flying {:.3}% of pixels",
                    r.cameras,
                    r.fps,
                    r.cores_needed,
                    100.0 * r.edge_hole_fraction,
                    100.0 * r.flying_fraction
                );
            }
        }
        BenchCommand::TransportPublisher {
            transport,
            camera,
            rig,
            socket,
            fps,
            seconds,
            width,
            height,
            phase_ns,
        } => {
            let (sent, late) =
                bench_transport::run_publisher(&bench_transport::PublisherOptions {
                    transport,
                    camera,
                    rig,
                    socket,
                    fps,
                    seconds,
                    width,
                    height,
                    phase_ns,
                })?;
            println!("sent {sent} late {late}");
        }
        BenchCommand::Points {
            mesh,
            count,
            shell,
            seed,
            out,
            force,
        } => {
            remove_outputs_on_stop("bench points")?;
            let file = output(&out, force, &[Path::new(&mesh)])?;
            let (_, m) = load_any_mesh(&mesh)?;
            let pts = points_io::near_surface_points(&m, count, shell, seed);
            points_io::write_points(file.temp_path(), &pts)?;
            file.commit()?;
            println!("wrote {} points to {}", pts.len(), out.display());
        }
        other => anyhow::bail!("dexrig bench: {other:?} is one of bench_cmd's or bench_rig_cmd's"),
    }
    Ok(ExitCode::SUCCESS)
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
