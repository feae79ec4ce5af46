//! `dexrig demo`: the whole rig as real processes. Eight simulated `dexrig-capture` cameras
//! publish the scripted grasp over shared memory, `dexrig-fitd` fuses, tracks and records
//! `demo.mcap`, and the daemon's summary is printed: frames, partial and dropped sets, latency
//! (capture → pose published), and object ADD-S and hand MPJPE of the poses it published,
//! scored against the sim scene here, outside the daemon.
//!
//! **The recording** follows `dexrig_files`' output rule: an existing `--out` is replaced only
//! with `--force`, never a device, FIFO or folder. The daemon records into a temporary file
//! beside it (`.NAME.PID-N.partial`, one file: rotation off), renamed over `--out` once the
//! daemon has finalised it; a demo that fails leaves no partial file and an old recording
//! intact.
//!
//! **Stopping.** SIGINT, SIGTERM or SIGHUP to the demo, in any phase (pre-rendering, waiting
//! for the cameras, running): every child gets SIGTERM at once, the daemon first (it finalises
//! the recording, which is then renamed into place), the cameras right after it, so they stop
//! in parallel, not one after the other; a child still running [`STOP_GRACE`] after its
//! SIGTERM gets SIGKILL (and a recording whose daemon had to be killed is discarded). The demo
//! exits (status 130) once none of its children runs, which is well within 2 s of the signal
//! (`cli/tests/outputs.rs` measures it in each phase). When the demo itself is SIGKILLed (no
//! handler can run), the daemon and the cameras notice through `--parent-pid` (given by
//! [`RigRun`](crate::launch::RigRun): their parent pid changes) and stop as on SIGTERM.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use dexrig_track::stats::Summary;

use crate::launch::{RigRun, RigSpec};

/// Demo settings.
#[derive(Debug, Clone)]
pub struct RigDemoOptions {
    /// Seconds of the scripted grasp to run (30 fps).
    pub seconds: f64,
    /// Cameras (1–8).
    pub cameras: usize,
    /// The recording.
    pub mcap: PathBuf,
    /// Render live instead of pre-rendering the grasp loop.
    pub live: bool,
    /// The rendered hand (the WebXR hand falls back to the default hand when the data folder
    /// lacks it; `source` says so).
    pub hand: dexrig_capture::sim::SimHand,
    /// The rendered hand's size.
    pub hand_scale: f64,
    /// Its side (the tracker fits the default hand of the same side).
    pub side: dexrig_fit::hand::Side,
    /// Start from the truth service (`--init truth`) instead of from nothing.
    pub init_truth: bool,
    /// The daemon's `logging.depth_every` (1: the recording can be fitted again offline).
    pub depth_every: u32,
    /// Replace an existing recording.
    pub force: bool,
    /// How the sim places the table objects (`--objects-pose`).
    pub objects_pose: dexrig_capture::sim::ObjectsPose,
    /// The placement seed (`--seed`; unused when upright).
    pub seed: u64,
}

/// The demo's summary: the daemon's, plus how the frames were made.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RigDemoSummary {
    /// The daemon's summary.
    #[serde(flatten)]
    pub daemon: Summary,
    /// `sim-live` or `sim-prerendered`, then what the sim rendered: the hand model, and the
    /// YCB scans or the built-in shapes standing in for them.
    pub source: String,
    /// Frames the cameras reported late (rendering could not keep up).
    pub frames_late: u64,
    /// The poses the daemon published, scored against the sim scene outside the daemon
    /// (the keys of `dexrig bench accuracy`).
    pub accuracy: crate::bench_accuracy::AccuracyReport,
}

/// The lead before slot 0, once every camera is ready: they open their services.
fn lead() -> Duration {
    Duration::from_millis(500)
}

/// How long a child may take to stop after SIGTERM before SIGKILL (the daemon finalises the
/// recording in this time; it takes well under a second).
pub const STOP_GRACE: Duration = Duration::from_secs(5);

/// Set once a stop signal arrived: the handler thread stops the children and exits.
static STOPPING: AtomicBool = AtomicBool::new(false);

/// The recording being written (the daemon's temporary file), for the stop handler to rename
/// into place once the daemon has finalised it.
static RECORDING: Mutex<Option<dexrig_files::OutputFile>> = Mutex::new(None);

/// The live (not yet exited: zombies excluded) child processes of `parent`, with their
/// command names, from `/proc`.
fn live_children(parent: u32) -> Vec<(u32, String)> {
    let Ok(dir) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    dir.flatten()
        .filter_map(|e| e.file_name().to_str()?.parse::<u32>().ok())
        .filter_map(|pid| {
            let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
            // pid (comm) state ppid …; comm may hold spaces and parentheses.
            let open = stat.find('(')?;
            let close = stat.rfind(')')?;
            let comm = stat.get(open + 1..close)?.to_owned();
            let mut rest = stat.get(close + 1..)?.split_whitespace();
            let state = rest.next()?;
            let ppid: u32 = rest.next()?.parse().ok()?;
            (ppid == parent && state != "Z" && state != "X").then_some((pid, comm))
        })
        .collect()
}

fn send(pid: u32, sig: rustix::process::Signal) {
    if let Some(p) = i32::try_from(pid)
        .ok()
        .and_then(rustix::process::Pid::from_raw)
    {
        let _ = rustix::process::kill_process(p, sig);
    }
}

/// Stops every child: SIGTERM to each at once, the daemon first (new ones too, as they
/// appear), SIGKILL to any still running after [`STOP_GRACE`]; returns once none runs (or a
/// hard cap of twice the grace passed), and whether the daemon stopped on its SIGTERM (so
/// its recording is finalised).
fn stop_children(me: u32) -> bool {
    let start = Instant::now();
    let mut termed = std::collections::BTreeSet::new();
    let mut daemon_killed = false;
    loop {
        let mut live = live_children(me);
        if live.is_empty() || start.elapsed() > 2 * STOP_GRACE {
            return !daemon_killed && live.iter().all(|(_, c)| c != "dexrig-fitd");
        }
        // The daemon first: it finalises the recording while the cameras stop.
        live.sort_by_key(|(_, comm)| comm != "dexrig-fitd");
        let kill = start.elapsed() > STOP_GRACE;
        for (pid, comm) in live {
            if kill {
                daemon_killed |= comm == "dexrig-fitd";
                send(pid, rustix::process::Signal::KILL);
            } else if termed.insert(pid) {
                send(pid, rustix::process::Signal::TERM);
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// The stop handler: every child stopped at once (the daemon first: it finalises the
/// recording); the recording renamed into place if the daemon finalised it, else removed;
/// then the work folder is removed and the demo exits with status 130.
fn on_stop(work_dir: &Path) {
    if STOPPING.swap(true, Ordering::SeqCst) {
        return;
    }
    let t = Instant::now();
    let me = std::process::id();
    eprintln!(
        "dexrig demo: stopping: SIGTERM to the daemon and the cameras (SIGKILL after {} s)",
        STOP_GRACE.as_secs()
    );
    let finalised = stop_children(me);
    let recording = RECORDING.lock().ok().and_then(|mut r| r.take());
    if let Some(r) = recording {
        if finalised && r.temp_path().is_file() {
            match commit_recording(r) {
                Ok(p) => eprintln!("dexrig demo: the recording so far: {}", p.display()),
                Err(e) => eprintln!("dexrig demo: {e:#}"),
            }
        }
    }
    dexrig_files::cleanup_pending();
    let _ = std::fs::remove_dir_all(work_dir);
    eprintln!(
        "dexrig demo: stopped in {:.2} s; its processes are gone",
        t.elapsed().as_secs_f64()
    );
    std::process::exit(130);
}

/// Renames the daemon's finished recording over `--out` (flushed to disk first: the daemon
/// wrote it through its own handle).
fn commit_recording(r: dexrig_files::OutputFile) -> anyhow::Result<PathBuf> {
    let tmp = r.temp_path().to_path_buf();
    if let Ok(f) = std::fs::File::open(&tmp) {
        f.sync_all()
            .map_err(|e| anyhow::anyhow!("{}: cannot write the recording: {e}", tmp.display()))?;
    }
    Ok(r.commit()?)
}

/// Runs the demo. SIGINT, SIGTERM or SIGHUP stop it and its processes (see the module
/// documentation); the process then exits with status 130.
///
/// # Errors
/// Missing binaries, or a process that fails (its log is quoted).
pub fn run(opts: &RigDemoOptions) -> anyhow::Result<RigDemoSummary> {
    let r = run_rig(opts);
    if r.is_err() && !STOPPING.load(Ordering::SeqCst) {
        // A failed demo leaves no partial recording (an old one stays as it was).
        let recording = RECORDING.lock().ok().and_then(|mut r| r.take());
        drop(recording);
    }
    if STOPPING.load(Ordering::SeqCst) {
        // The handler thread is stopping the children and exits the process; what failed
        // here failed because of it.
        loop {
            std::thread::park();
        }
    }
    r
}

fn run_rig(opts: &RigDemoOptions) -> anyhow::Result<RigDemoSummary> {
    if !(opts.seconds.is_finite() && opts.seconds > 0.0) {
        anyhow::bail!("--seconds {}: not a positive duration", opts.seconds);
    }
    if !(1..=8).contains(&opts.cameras) {
        anyhow::bail!("--cameras {}: the sim rig has 1–8 cameras", opts.cameras);
    }
    let mcap = if opts.mcap.is_absolute() {
        opts.mcap.clone()
    } else {
        std::env::current_dir()?.join(&opts.mcap)
    };
    let work_dir = std::env::temp_dir().join(format!("dexrig-demo-{}", std::process::id()));
    let handler_dir = work_dir.clone();
    ctrlc::set_handler(move || on_stop(&handler_dir))
        .map_err(|e| anyhow::anyhow!("cannot install the SIGINT/SIGTERM/SIGHUP handler: {e}"))?;
    // The output rule before anything starts; the daemon records into the temporary file
    // (it creates it itself, never over an existing file, so its name is freed for it).
    let recording = dexrig_files::OutputFile::create(
        &mcap,
        &dexrig_files::OutputRule {
            force: opts.force,
            inputs: &[],
            what: "--out",
        },
    )?;
    let _ = std::fs::remove_file(recording.temp_path());
    let tmp = recording.temp_path().to_path_buf();
    if let Ok(mut r) = RECORDING.lock() {
        *r = Some(recording);
    }
    let mut notes = Vec::new();
    let hand = match opts.hand {
        dexrig_capture::sim::SimHand::Webxr
            if !dexrig_capture::sim::data_dir()
                .is_some_and(|d| d.join("hand/webxr_generic_hand_right.glb").is_file()) =>
        {
            notes.push("the WebXR hand is not in the data folder ($DEXRIG_DATA or ../shared/data): the default hand stands in".to_owned());
            dexrig_capture::sim::SimHand::Default
        }
        h => h,
    };
    let scene_spec = dexrig_capture::sim::SceneSpec {
        hand,
        hand_scale: opts.hand_scale,
        side: opts.side,
        objects: dexrig_capture::sim::SimObjects::Ycb,
        hand_leaves: false,
    };
    let placement = dexrig_capture::sim::Placement {
        mode: opts.objects_pose,
        seed: opts.seed,
    };
    let scene = dexrig_capture::sim::SimScene::with_placement(&scene_spec, placement)?;
    let sources = scene.object_sources();
    let side = if opts.side == dexrig_fit::hand::Side::Left {
        "left"
    } else {
        "right"
    };
    let spec = RigSpec {
        cameras: opts.cameras,
        prerender: !opts.live,
        init_from_truth: opts.init_truth,
        // The sim's truth goes into the recording (never into the fit without --init truth),
        // so `dexrig eval` scores the demo's file on its own.
        record_truth: true,
        depth_every: opts.depth_every,
        scene: scene_spec,
        objects_pose: opts.objects_pose,
        seed: opts.seed,
        tracker_hand: format!("side = {side:?}\nmodel = \"builtin\"\n"),
        // One file (renamed into place at the end): no rotation.
        extra_config: format!(
            "rotate_mb = {}\nrotate_s = {}\n",
            1u64 << 40,
            100u64 * 365 * 86_400
        ),
        ..RigSpec::sim("demo", work_dir.clone(), Some(tmp.clone()))?
    };
    let lead = lead();
    eprintln!(
        "dexrig demo: {} sim cameras + dexrig-fitd as processes (rig id {}); {}; the grasp runs {:.0} s once all cameras are ready",
        opts.cameras,
        spec.rig,
        if opts.live { "rendering live" } else { "cameras pre-render the grasp loop first" },
        opts.seconds
    );
    for n in &notes {
        eprintln!("dexrig demo: {n}");
    }
    let mut run = RigRun::start(spec, lead)?;
    let end = run.epoch_ns() + (opts.seconds * 1e9) as u64;
    let mut watch = run.watch_poses()?;
    let mut scorer = crate::bench_accuracy::Scorer::new(&scene)?;
    run.wait_for_poses(
        &mut watch,
        "the demo's seconds",
        Duration::from_secs_f64(opts.seconds + 240.0),
        |p| {
            scorer.observe(p);
            dexrig_capture::clock::monotonic_ns() >= end
        },
    )?;
    let mut daemon = run.stop()?;
    // The daemon finalised its recording: renamed over --out.
    let recording = RECORDING.lock().ok().and_then(|mut r| r.take());
    if let Some(r) = recording {
        let done = commit_recording(r)?;
        crate::launch::rename_recording(
            &mut daemon,
            &tmp.display().to_string(),
            &done.display().to_string(),
        );
    }
    let frames_late = (0..opts.cameras)
        .map(|i| {
            let text = std::fs::read_to_string(work_dir.join(format!("capture{i}.log")))
                .unwrap_or_default();
            last_counter(&text, "late")
        })
        .sum();
    let _ = std::fs::remove_dir_all(&work_dir);
    Ok(RigDemoSummary {
        daemon,
        source: source_line(opts.live, hand, &sources, placement),
        frames_late,
        accuracy: scorer.report(opts.init_truth),
    })
}

/// The summary's `source`: how the cameras render, the hand, the objects and their placement.
fn source_line(
    live: bool,
    hand: dexrig_capture::sim::SimHand,
    sources: &[String],
    placement: dexrig_capture::sim::Placement,
) -> String {
    let scans = sources.iter().all(|s| !s.starts_with("builtin:"));
    format!(
        "{}, hand {}, objects {}{}",
        if live { "sim-live" } else { "sim-prerendered" },
        hand.name(),
        if scans {
            "YCB scans".to_owned()
        } else {
            format!("with built-in stand-ins ({})", sources.join(", "))
        },
        if placement.mode == dexrig_capture::sim::ObjectsPose::Upright {
            String::new()
        } else {
            format!(", {} (seed {})", placement.mode.name(), placement.seed)
        }
    )
}

/// The last `<name> <n>` counter in a capture log.
fn last_counter(text: &str, name: &str) -> u64 {
    text.lines()
        .rev()
        .find_map(|l| {
            let mut it = l.split_whitespace();
            while let Some(w) = it.next() {
                if w.trim_end_matches(['=', ':']) == name {
                    return it.next().and_then(|v| v.trim_end_matches(',').parse().ok());
                }
                if let Some(v) = w.strip_prefix(&format!("{name}=")) {
                    return v.trim_end_matches(',').parse().ok();
                }
            }
            None
        })
        .unwrap_or(0)
}

/// Prints the summary for people.
pub fn print(s: &RigDemoSummary) {
    let d = &s.daemon;
    println!(
        "dexrig demo: {} cameras ({} seen), {:.1} s, frames {}",
        d.cameras, d.cameras_seen, d.seconds, s.source
    );
    println!("  frame sets fitted        {}", d.frames);
    println!(
        "  frame sets partial       {} of {} (dropped {}: tracker busy, it always takes the newest)",
        d.framesets_partial, d.framesets, d.framesets_dropped
    );
    println!("  frames late at capture   {}", s.frames_late);
    println!(
        "  latency capture → pose   p50 {:.1} ms, p99 {:.1} ms",
        d.latency_ms.p50, d.latency_ms.p99
    );
    println!(
        "  fit (joint solve)        p50 {:.1} ms, p99 {:.1} ms",
        d.fit_ms.p50, d.fit_ms.p99
    );
    println!(
        "  points per set           p50 {:.0}, min {:.0}, max {:.0}; {} of {} sets below max_points {} (the control loop kept up)",
        d.points.p50, d.points.min, d.points.max, d.budget_adapted_sets, d.frames, d.budget_points_range[1]
    );
    let a = &s.accuracy;
    println!(
        "  init                     {} (hand state at the end: {}; found from depth {} times)",
        d.init, d.hand_state, d.hand_acquisitions
    );
    for (name, e) in &a.object_add_s_mm {
        println!(
            "  ADD-S {:<18} mean {:.2} mm, max {:.2} mm ({} sets)",
            name, e.mean, e.max, e.n
        );
    }
    println!(
        "  hand MPJPE vs sim        mean {:.1} mm, p90 {:.1} mm ({} sets; tracked in {:.0} % of the sets, from set {})",
        a.hand_mpjpe_mm.mean,
        a.hand_mpjpe_mm.p90,
        a.hand_mpjpe_mm.n,
        a.hand_tracked_share * 100.0,
        a.hand_acquire_sets.map_or("-".into(), |x| x.to_string())
    );
    if a.sets_unseen > 0 {
        println!(
            "  scored sets              {} ({} published sets not seen by this watcher; `dexrig eval` of the recording scores them)",
            a.sets, a.sets_unseen
        );
    }
    println!(
        "  recording                {} ({} messages, {} dropped)",
        d.mcap_path, d.log_written, d.log_dropped_queue
    );
    println!("  open it in Foxglove: File → Open local file, then a 3D panel (/fit/scene, /fit/points, /tf)");
}

/// The command's arguments.
#[derive(clap::Args, Debug)]
pub struct DemoArgs {
    /// Seconds of the scripted grasp (30 fps), above 0, at most 86400.
    #[arg(long, default_value_t = 10.0, value_parser = crate::flag::seconds)]
    pub seconds: f64,
    /// Simulated cameras (1–8).
    #[arg(long, default_value_t = 8, value_parser = crate::flag::sim_cameras)]
    pub cameras: usize,
    /// The recording. Left out: `demo.mcap`, or the first free `demo-NNN.mcap` beside it
    /// when that exists (so running the demo again never replaces an earlier recording). Given
    /// and existing: refused unless `--force`.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Replace an existing --out.
    #[arg(long)]
    pub force: bool,
    /// Render the cameras live instead of pre-rendering the 10 s grasp loop at start (on a
    /// 2-core machine live rendering of 8 cameras takes most of the CPU, so frames run late).
    #[arg(long)]
    pub live: bool,
    /// The sim scene and start.
    #[command(flatten)]
    pub scene: crate::cmd::SceneArgs,
    /// Record the depth of every N-th frame set (the daemon's `logging.depth_every`); 1 makes
    /// a recording `dexrig fit` can fit again.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    pub depth_every: u32,
    /// The single-process offline rigid demo (the options below apply to it only).
    #[arg(long)]
    pub offline: bool,
    /// Offline: built-in object to track: box, cylinder or sphere.
    #[arg(long, default_value = "box")]
    pub object: String,
    /// Offline: frames to simulate (30 fps; 300 = 10 s), 1–100000.
    #[arg(long, default_value_t = 300, value_parser = crate::flag::frames)]
    pub frames: usize,
    /// Seed of the simulated depth noise (offline), and of the placement with --objects-pose
    /// resting or random (which then seeds the sim cameras' noise too).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Exact depth instead of D415-like noise.
    #[arg(long)]
    pub no_noise: bool,
    /// Fit with exact BVH closest points only (no precomputed distance grid).
    #[arg(long)]
    pub exact: bool,
    /// Print the summary as one JSON object.
    #[arg(long)]
    pub json: bool,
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

/// Runs `dexrig demo`: the rig as processes ([`run`]), or with `--offline` the single-process
/// rigid demo ([`crate::demo_offline::run`]); the summary, as JSON with `--json`.
///
/// # Errors
/// As [`run`] and [`crate::demo_offline::run`].
pub fn command(a: DemoArgs) -> anyhow::Result<std::process::ExitCode> {
    use crate::demo_offline;
    if !a.offline {
        let s = run(&RigDemoOptions {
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
        crate::cmd::report(&s, a.json, print)?;
    } else {
        let s = demo_offline::run(&demo_offline::DemoOptions {
            object: a.object,
            frames: a.frames,
            seed: a.seed,
            noise: !a.no_noise,
            grid_voxel_m: (!a.exact).then_some(0.002),
        })?;
        crate::cmd::report(&s, a.json, demo_offline::print_summary)?;
    }
    Ok(std::process::ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counters_are_read_from_either_log_format() {
        assert_eq!(
            last_counter(
                "dexrig-capture sim03: published 10 late 4 dropped 0",
                "late"
            ),
            4
        );
        assert_eq!(last_counter("x published=10 late=7 dropped=0\n", "late"), 7);
        assert_eq!(last_counter("nothing here", "late"), 0);
    }
}
