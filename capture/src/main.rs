//! `dexrig-capture`: one depth camera's capture process. See `dexrig-capture --help`.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::bail;
use clap::{Parser, ValueEnum};

use dexrig_capture::calibration::load_rig;
use dexrig_capture::dexycb::{load_meta, DexYcbConfig, DexYcbSource};
use dexrig_capture::discover::DiscoveryRoots;
use dexrig_capture::replay::{Pacing, ReplayConfig, ReplaySource};
use dexrig_capture::sim::{sim_serial, SimSource};
use dexrig_capture::v4l_source::{V4lConfig, V4lSource};
use dexrig_capture::{run, CaptureOptions, Source, SourceError};

/// Where frames come from. Add a source here and in [`build_source`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum SourceKind {
    /// Simulated D415 of the built-in 8-camera rig, scripted grasp (serials sim00–sim07).
    Sim,
    /// A live RealSense D4xx through V4L2 (Z16 depth), found by USB serial.
    V4l,
    /// One camera of a DexYCB sequence folder (depth PNGs), paced at --fps.
    Dexycb,
    /// One camera of a dexrig MCAP recording (--recording), at the recorded times, --speed X
    /// or --fast.
    Replay,
}

const EXAMPLES: &str = "\
Examples:
  Simulated rig, camera 3 of 8 (serial sim03):
    dexrig-capture --source sim --camera 3

  A RealSense on this host, by serial (640x480 @ 30 fps unless --width/--height/--fps):
    dexrig-capture --source v4l --serial 836212060125
  The serial is the USB serial: list them with
    cat /sys/class/video4linux/video*/device/../serial     (or ls /dev/v4l/by-id)
  With dexrig's udev rule (systemd/99-dexrig-realsense.rules) the camera's depth node is
  /dev/dexrig/<serial>-depth: used when present, or named outright with --device:
    dexrig-capture --source v4l --serial 836212060125 --device /dev/dexrig/836212060125-depth

  Camera 2 of a rig file (serial, rig id, fps and size come from the file):
    dexrig-capture --source v4l --rig-file /etc/dexrig/rig.toml --camera 2
    dexrig-capture --source v4l --rig-file /etc/dexrig/rig.toml --serial 836212060125

  Replay one camera of a DexYCB sequence at 30 fps, looping, with its annotation as truth:
    dexrig-capture --source dexycb --sequence DexYCB/20200709-subject-01/20200709_141754 \\
        --serial 836212060125 --loop --publish-truth
  (calibration is read from <sequence>/../../calibration unless --calibration DIR;
   without --serial, --camera N picks meta.yml's N-th serial)

  Replay camera 836212060125 of a dexrig-fitd recording at the recorded times, at half
  speed, or as fast as it reads (--fast waits for no subscriber; record with depth_every = 1
  in the daemon's [logging]; give all cameras one --epoch-ns to start them together):
    dexrig-capture --source replay --recording dexrig-1765690000.mcap --serial 836212060125
    dexrig-capture --source replay --recording rec.mcap --camera 2 --speed 0.5 --publish-truth
    dexrig-capture --source replay --recording rec.mcap --serial 836212060125 --fast --loop
  (without --serial, --camera N picks the N-th serial of the recording, sorted; the frame
   counter is the recorded frame slot, so frames not recorded show as lost, GAP_BEFORE)

Logging: counters (published, late, dropped, lost) every --log-every s on stderr; RUST_LOG=debug
(or e.g. RUST_LOG=dexrig_capture=warn) to change the level. Exit status 0 on SIGINT/SIGTERM
or the end of a recording, 2 on an error.";

/// dexrig-capture: publishes one depth camera's frames over iceoryx2 shared memory, on the
/// service `[<rig>/]dexrig/cam/<serial>/depth` (plus an event service of the same name).
///
/// Run one process per camera. SIGINT or SIGTERM stops it cleanly; counters (published,
/// late, dropped, lost) are logged to stderr every few seconds.
#[derive(Parser, Debug)]
#[command(name = "dexrig-capture", version, about, long_about, after_long_help = EXAMPLES)]
struct Args {
    /// Frame source.
    #[arg(long, value_enum, default_value = "sim")]
    source: SourceKind,
    /// Camera index: in the sim rig (0–7), in --rig-file, in the sequence's meta.yml
    /// serials (dexycb without --serial), or in the recording's sorted serials (replay
    /// without --serial). Default 0.
    #[arg(long)]
    camera: Option<u32>,
    /// Camera serial (v4l: the USB serial; dexycb: a serial of meta.yml; replay: a
    /// `/cam/<serial>/depth` topic of the recording; with --rig-file: selects the camera).
    #[arg(long)]
    serial: Option<String>,
    /// dexrig rig file (TOML: `[rig]` id, fps, width, height, intrinsics_dir, extrinsics;
    /// one `[[camera]]` serial = "…" per camera): with --camera N or --serial S, takes the
    /// serial, camera index, rig id, fps and image size from it (v4l, dexycb; replay: the
    /// serial, index and rig id). Flags given
    /// explicitly override the file.
    #[arg(long, value_name = "rig.toml")]
    rig_file: Option<PathBuf>,
    /// Rig id prefixed to every service name, so two rigs (or tests) can share a host
    /// (default: the rig file's id, else none).
    #[arg(long)]
    rig: Option<String>,
    /// Frames per second, 1–1000 (default: the rig file's, else 30; v4l: an integer mode of
    /// the camera, e.g. 6, 15, 30, 60, 90).
    #[arg(long, value_parser = parse_fps)]
    fps: Option<f64>,
    /// Image width, px, 1–4096 (v4l, dexycb; default: the rig file's, else 640); width ×
    /// height at most 1280 × 720 pixels.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=4096))]
    width: Option<u32>,
    /// Image height, px, 1–4096 (v4l, dexycb; default: the rig file's, else 480).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=4096))]
    height: Option<u32>,
    /// Stop after this many frames (default: run until SIGINT/SIGTERM or the recording's end).
    #[arg(long)]
    frames: Option<u64>,
    /// DexYCB sequence folder, the one holding meta.yml (dexycb).
    #[arg(long, value_name = "DIR")]
    sequence: Option<PathBuf>,
    /// DexYCB calibration folder (dexycb; default <sequence>/../../calibration).
    #[arg(long, value_name = "DIR")]
    calibration: Option<PathBuf>,
    /// dexrig MCAP recording of dexrig-fitd (replay): `/cam/<serial>/depth` (16UC1),
    /// `/cam/<serial>/calibration`, and `/fit/poses`, `/truth/poses` where recorded.
    #[arg(long, value_name = "FILE.mcap")]
    recording: Option<PathBuf>,
    /// Replay speed factor against the recorded capture times, 0.01–100 (replay; 1 =
    /// realtime, 0.5 = half speed, 2 = twice as fast).
    #[arg(long, conflicts_with = "fast", value_parser = parse_speed)]
    speed: Option<f64>,
    /// Replay as fast as the frames can be published, no sleeping (replay).
    #[arg(long)]
    fast: bool,
    /// Start the sequence or recording again after its last frame instead of exiting
    /// (dexycb, replay).
    #[arg(long = "loop")]
    looping: bool,
    /// Exact depth instead of D415-like noise (sim).
    #[arg(long)]
    no_noise: bool,
    /// Noise seed (sim), and the placement seed of --objects-pose resting and random.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Also publish ground truth on `[<rig>/]dexrig/sim/truth` (sim: hand parameters,
    /// keypoints, object poses; dexycb: pose.npz object poses, raw pose_m, labels_*.npz
    /// keypoints; replay: the recorded /truth/poses). Run it on one camera of the rig.
    #[arg(long)]
    publish_truth: bool,
    /// Slot clock epoch (CLOCK_MONOTONIC ns). Slot k is due at epoch + k/fps; processes given
    /// the same epoch share slots (the demo passes one epoch to all 8 cameras so the scripted
    /// grasp starts at slot 0). Default 0: slots on the clock's own origin. At most an hour
    /// ahead of CLOCK_MONOTONIC (a CLOCK_REALTIME stamp is refused).
    #[arg(long, default_value_t = 0)]
    epoch_ns: u64,
    /// Render the sim's 10 s grasp loop once at start (a few seconds), then publish it from
    /// memory: eight live sim cameras need about all of a 2-core machine.
    #[arg(long)]
    prerender: bool,
    /// Hold the sim's scripted grasp at this scene time (s, 0–10): every frame shows that
    /// instant, a static scene (the noise still changes). With --prerender only one second of
    /// frames is rendered.
    #[arg(long)]
    hold_at: Option<f64>,
    /// The hand the sim renders: `default` (the built-in hand the tracker fits by default),
    /// `webxr` (the WebXR generic hand from the data folder, another shape) or `dart` (DART's
    /// hand model from the data folder, a third).
    #[arg(long, value_parser = ["default", "webxr", "dart"])]
    hand_model: Option<String>,
    /// The rendered hand's size about its wrist (0.8–1.2): the subject's hand.
    #[arg(long)]
    hand_scale: Option<f64>,
    /// The rendered hand: `right` or `left` (the mirror image of the grasp).
    #[arg(long, value_parser = ["right", "left"])]
    side: Option<String>,
    /// The sim's objects: `builtin` (the built-in can alone) or `ycb` (the 002 can scan
    /// grasped, 003 cracker box and 035 drill on the table; built-in shapes stand in for
    /// scans missing from the data folder).
    #[arg(long, value_parser = ["builtin", "ycb"])]
    objects: Option<String>,
    /// How the sim places its table objects (not the grasped can): `upright` (standing as
    /// always, the default), `resting` (each in one of its mesh's stable resting poses, a box
    /// on its side, a drill on its back, turned and shifted by --seed) or `random` (resting,
    /// plus one pair touching or one object leaning on another).
    #[arg(long, value_parser = ["upright", "resting", "random"])]
    objects_pose: Option<String>,
    /// After the sim's handover the hand leaves every view for 1 s, then the grasp starts
    /// again (an 11 s loop): a tracker must find the hand again.
    #[arg(long)]
    hand_leaves: bool,
    /// Wait, once the source is ready (pre-rendered), for this file to hold the slot clock
    /// epoch (CLOCK_MONOTONIC ns, decimal), and use it instead of --epoch-ns. A launcher
    /// writes it once every camera says it is ready, so all start on the same slot.
    #[arg(long)]
    epoch_file: Option<std::path::PathBuf>,
    /// Ignore the D4xx metadata node: frame counter and timestamps from the kernel (v4l).
    #[arg(long)]
    no_metadata: bool,
    /// sysfs root for camera discovery (v4l; for tests and containers).
    #[arg(long, default_value = "/sys", value_name = "DIR")]
    sysfs_root: PathBuf,
    /// /dev root for device nodes and v4l/by-id (v4l; for tests and containers).
    #[arg(long, default_value = "/dev", value_name = "DIR")]
    dev_root: PathBuf,
    /// The depth node to open (v4l), e.g. the udev rule's stable `/dev/dexrig/<serial>-depth`
    /// (symlinks are followed; sysfs must give it --serial's serial, or none). Default: found
    /// by --serial: that link when present, else sysfs, else /dev/v4l/by-id.
    #[arg(long, value_name = "PATH")]
    device: Option<PathBuf>,
    /// Seconds between counter log lines (0.1–3600).
    #[arg(long, default_value_t = 5.0, value_parser = parse_log_every)]
    log_every: f64,
    /// Stop (as on SIGTERM) once process PID is no longer this process's parent, i.e. the
    /// launcher exited or was killed, even by SIGKILL. Checked every 0.2 s. For launchers such
    /// as `dexrig demo`; systemd needs none.
    #[arg(long, value_name = "PID")]
    parent_pid: Option<u32>,
}

/// The frame rates a capture process runs at (Hz, inclusive): a slot lasts at most 1 s, so
/// every wait between frames ends within a second of a SIGTERM.
const FPS_RANGE: std::ops::RangeInclusive<f64> =
    dexrig_rig::limits::MIN_FPS..=dexrig_rig::limits::MAX_FPS;

/// How far ahead of CLOCK_MONOTONIC `--epoch-ns` (or the epoch file) may be (1 h, in ns).
const MAX_EPOCH_AHEAD_NS: u64 = 3600 * 1_000_000_000;

fn parse_number(s: &str, range: &std::ops::RangeInclusive<f64>, what: &str) -> Result<f64, String> {
    let v: f64 = s.trim().parse().map_err(|e| format!("not a number: {e}"))?;
    if range.contains(&v) {
        Ok(v)
    } else {
        Err(format!(
            "{} is outside {}–{} {what}",
            s.trim(),
            range.start(),
            range.end()
        ))
    }
}

fn parse_fps(s: &str) -> Result<f64, String> {
    parse_number(s, &FPS_RANGE, "frames per second")
}

fn parse_speed(s: &str) -> Result<f64, String> {
    use dexrig_capture::replay::{MAX_SPEED, MIN_SPEED};
    parse_number(
        s,
        &(MIN_SPEED..=MAX_SPEED),
        "(the factor on the recorded pace)",
    )
}

fn parse_log_every(s: &str) -> Result<f64, String> {
    parse_number(s, &(0.1..=3600.0), "seconds")
}

/// Checks a slot clock epoch (CLOCK_MONOTONIC ns) from `what` (`--epoch-ns`, or the epoch
/// file) against now: at most [`MAX_EPOCH_AHEAD_NS`] ahead.
fn check_epoch(epoch_ns: u64, what: &str) -> anyhow::Result<()> {
    let now = dexrig_capture::clock::monotonic_ns();
    if epoch_ns > now.saturating_add(MAX_EPOCH_AHEAD_NS) {
        bail!(
            "{what} {epoch_ns}: {:.0} s after now on CLOCK_MONOTONIC ({now} ns); an epoch may be at most {} s ahead (a CLOCK_REALTIME stamp given by mistake?)",
            (epoch_ns - now) as f64 * 1e-9,
            MAX_EPOCH_AHEAD_NS / 1_000_000_000
        );
    }
    Ok(())
}

/// Waits, stop-aware, until about a second before `epoch_ns` (CLOCK_MONOTONIC ns), so the
/// capture loop's own wait for slot 0 is short. Returns `false` when stopped.
fn wait_for_epoch(epoch_ns: u64, stop: &AtomicBool) -> bool {
    let lead = 1_000_000_000;
    let now = dexrig_capture::clock::monotonic_ns();
    if epoch_ns > now + lead {
        tracing::info!(
            "waiting {:.1} s for the slot clock epoch",
            (epoch_ns - now) as f64 * 1e-9
        );
        return dexrig_capture::clock::sleep_unless_stopped(
            Duration::from_nanos(epoch_ns - now - lead),
            stop,
        );
    }
    !stop.load(Ordering::Relaxed)
}

/// What the rig file (or the flags) say about this camera.
struct Settings {
    serial: Option<String>,
    camera_index: Option<u32>,
    rig: String,
    fps: f64,
    width: u32,
    height: u32,
}

fn settings(args: &Args) -> anyhow::Result<Settings> {
    let Some(path) = &args.rig_file else {
        return Ok(Settings {
            serial: args.serial.clone(),
            camera_index: args.camera,
            rig: args.rig.clone().unwrap_or_default(),
            fps: args.fps.unwrap_or(30.0),
            width: args.width.unwrap_or(640),
            height: args.height.unwrap_or(480),
        });
    };
    if args.source == SourceKind::Sim {
        bail!("--rig-file is for the v4l, dexycb and replay sources; the sim source has its built-in 8-camera rig (use --camera)");
    }
    let rig = load_rig(path)?;
    let serials: Vec<&str> = rig.cameras.iter().map(|c| c.serial.as_str()).collect();
    let index = match (args.camera, &args.serial) {
        (None, None) => bail!(
            "{}: say which camera: --camera N (0–{}) or --serial S ({})",
            path.display(),
            serials.len().saturating_sub(1),
            serials.join(", ")
        ),
        (Some(n), _) if n as usize >= serials.len() => bail!(
            "{}: --camera {n}, but the rig has {} cameras ({})",
            path.display(),
            serials.len(),
            serials.join(", ")
        ),
        (Some(n), None) => n as usize,
        (c, Some(s)) => {
            let Some(i) = serials.iter().position(|x| x == s) else {
                bail!(
                    "{}: no camera '{s}'; its cameras are {}",
                    path.display(),
                    serials.join(", ")
                );
            };
            if let Some(n) = c.filter(|n| *n as usize != i) {
                bail!(
                    "{}: --camera {n} is {}, but --serial is {s} (camera {i})",
                    path.display(),
                    serials[n as usize]
                );
            }
            i
        }
    };
    let cam = &rig.cameras[index];
    Ok(Settings {
        serial: Some(cam.serial.clone()),
        camera_index: Some(u32::try_from(index)?),
        rig: args.rig.clone().unwrap_or(rig.id),
        fps: args.fps.unwrap_or(rig.fps),
        width: args.width.unwrap_or(cam.intrinsics.width),
        height: args.height.unwrap_or(cam.intrinsics.height),
    })
}

/// The source, the camera index it publishes as, and (replay) the cell for the slot epoch.
type Built = (Box<dyn Source>, u32, Option<Arc<AtomicU64>>);

/// Builds the source and the camera index it publishes as.
fn build_source(args: &Args, s: &Settings, stop: &Arc<AtomicBool>) -> anyhow::Result<Built> {
    check_frame_settings(s)?;
    check_source_flags(args)?;
    match args.source {
        SourceKind::Replay => build_replay(args, s, stop),
        SourceKind::Sim => build_sim(args, s, stop),
        SourceKind::V4l => build_v4l(args, s),
        SourceKind::Dexycb => build_dexycb(args, s),
    }
}

/// Checks the frame rate (Hz, within [`FPS_RANGE`]) and the frame size (px, at most
/// `MAX_PIXELS`) the settings ask for.
fn check_frame_settings(s: &Settings) -> anyhow::Result<()> {
    if !FPS_RANGE.contains(&s.fps) {
        bail!(
            "--fps {}: give a rate from {} to {} frames per second",
            s.fps,
            FPS_RANGE.start(),
            FPS_RANGE.end()
        );
    }
    if u64::from(s.width) * u64::from(s.height) > dexrig_ipc_schema::MAX_PIXELS as u64 {
        bail!(
            "--width {} --height {}: {} pixels, more than the {} a frame may have (1280 × 720)",
            s.width,
            s.height,
            u64::from(s.width) * u64::from(s.height),
            dexrig_ipc_schema::MAX_PIXELS
        );
    }
    Ok(())
}

/// Refuses flags that belong to another source than `--source`: the replay flags, the sim's
/// scene flags and `--device` (v4l).
fn check_source_flags(args: &Args) -> anyhow::Result<()> {
    if args.source != SourceKind::Replay
        && (args.recording.is_some() || args.speed.is_some() || args.fast)
    {
        bail!("--recording, --speed and --fast are for --source replay");
    }
    if args.source != SourceKind::Sim
        && (args.hold_at.is_some()
            || args.hand_model.is_some()
            || args.hand_scale.is_some()
            || args.side.is_some()
            || args.objects.is_some()
            || args.objects_pose.is_some()
            || args.hand_leaves)
    {
        bail!("--hold-at, --hand-model, --hand-scale, --side, --objects, --objects-pose and --hand-leaves are for --source sim");
    }
    if args.device.is_some() && !matches!(args.source, SourceKind::V4l) {
        bail!(
            "--device is for --source v4l (a V4L2 depth node such as /dev/dexrig/<serial>-depth)"
        );
    }
    Ok(())
}

/// `--source replay`: one camera of `--recording`, found by serial or by index in the
/// recording's sorted serials, with the cell for the slot epoch.
fn build_replay(args: &Args, s: &Settings, stop: &Arc<AtomicBool>) -> anyhow::Result<Built> {
    let Some(rec) = &args.recording else {
        bail!("--source replay needs --recording FILE.mcap (a dexrig-fitd recording)");
    };
    let mut cfg = ReplayConfig::new(rec);
    cfg.serial = s.serial.clone();
    cfg.camera = s.camera_index.map(|c| c as usize);
    cfg.pacing = if args.fast {
        Pacing::Fast
    } else {
        Pacing::Speed(args.speed.unwrap_or(1.0))
    };
    cfg.looping = args.looping;
    cfg.truth = args.publish_truth;
    let mut src = ReplaySource::open(cfg)?;
    src.set_stop(Arc::clone(stop));
    let index = if s.serial.is_some() {
        s.camera_index
    } else {
        None
    }
    .unwrap_or(u32::try_from(src.camera_index()).unwrap_or(0));
    let epoch = src.epoch_cell();
    Ok((Box::new(src), index, Some(epoch)))
}

/// `--source sim`: camera `--camera` of the sim rig (its serial must match `--serial`, if
/// given), rendering the scene of the sim flags, pre-rendered with `--prerender` (30 frames
/// when held with `--hold-at`, else the whole loop; stops early when `stop` is set).
fn build_sim(args: &Args, s: &Settings, stop: &Arc<AtomicBool>) -> anyhow::Result<Built> {
    let index = s.camera_index.unwrap_or(0);
    if let Some(serial) = &s.serial {
        if *serial != sim_serial(index as usize) {
            bail!("--source sim: serial {serial} is not camera {index} (sim cameras are sim00–sim07; use --camera)");
        }
    }
    let (spec, placement) = sim_scene(args);
    let mut src = SimSource::with_placement(
        index as usize,
        s.fps,
        !args.no_noise,
        args.seed,
        &spec,
        placement,
    )?;
    log_sim_objects(&src, placement);
    if let Some(t) = args.hold_at {
        src = src.hold_at(t)?;
    }
    if args.prerender {
        let frames = if args.hold_at.is_some() {
            30
        } else {
            src.scene().frames()
        };
        let p = dexrig_capture::prerender::Prerendered::new_unless_stopped(src, frames, stop)?;
        Ok((Box::new(p), index, None))
    } else {
        Ok((Box::new(src), index, None))
    }
}

/// The sim scene the flags ask for (`--hand-model`, `--hand-scale`, `--side`, `--objects`,
/// `--hand-leaves`), and the placement of its table objects (`--objects-pose`, `--seed`).
fn sim_scene(
    args: &Args,
) -> (
    dexrig_capture::sim::SceneSpec,
    dexrig_capture::sim::Placement,
) {
    let spec = dexrig_capture::sim::SceneSpec {
        hand: match args.hand_model.as_deref() {
            Some("webxr") => dexrig_capture::sim::SimHand::Webxr,
            Some("dart") => dexrig_capture::sim::SimHand::Dart,
            _ => dexrig_capture::sim::SimHand::Default,
        },
        hand_scale: args.hand_scale.unwrap_or(1.0),
        side: match args.side.as_deref() {
            Some("left") => dexrig_fit::hand::Side::Left,
            _ => dexrig_fit::hand::Side::Right,
        },
        objects: match args.objects.as_deref() {
            Some("ycb") => dexrig_capture::sim::SimObjects::Ycb,
            _ => dexrig_capture::sim::SimObjects::Builtin,
        },
        hand_leaves: args.hand_leaves,
    };
    let placement = dexrig_capture::sim::Placement {
        mode: args
            .objects_pose
            .as_deref()
            .and_then(dexrig_capture::sim::ObjectsPose::parse)
            .unwrap_or_default(),
        seed: args.seed,
    };
    (spec, placement)
}

/// Logs where each of the sim's objects comes from and, unless they stand upright, how
/// `placement` placed them.
fn log_sim_objects(src: &SimSource, placement: dexrig_capture::sim::Placement) {
    for (i, source) in src.scene().object_sources().iter().enumerate() {
        tracing::info!("sim object {i}: {}", source);
    }
    if placement.mode != dexrig_capture::sim::ObjectsPose::Upright {
        for (i, how) in src.scene().placed().iter().enumerate() {
            tracing::info!(
                "sim object {i} placed ({}, seed {}): {how:?}",
                placement.mode.name(),
                placement.seed
            );
        }
    }
}

/// `--source v4l`: the RealSense of `--serial`, at the settings' size and (integer) frame
/// rate, found under `--sysfs-root`/`--dev-root` or opened at `--device`.
fn build_v4l(args: &Args, s: &Settings) -> anyhow::Result<Built> {
    let Some(serial) = &s.serial else {
        bail!("--source v4l needs --serial S (or --rig-file with --camera N); see --help for listing serials");
    };
    let fps = s.fps.round();
    if (fps - s.fps).abs() > 1e-9 || fps > f64::from(u32::MAX) {
        bail!(
            "--source v4l: --fps {} must be an integer camera mode",
            s.fps
        );
    }
    let mut cfg = V4lConfig::new(serial);
    cfg.width = s.width;
    cfg.height = s.height;
    cfg.fps = fps as u32;
    cfg.metadata = !args.no_metadata;
    cfg.device = args.device.clone();
    cfg.roots = DiscoveryRoots {
        sysfs: args.sysfs_root.clone(),
        dev: args.dev_root.clone(),
    };
    Ok((
        Box::new(V4lSource::new(cfg)),
        s.camera_index.unwrap_or(0),
        None,
    ))
}

/// `--source dexycb`: one camera of `--sequence`, by serial or by index in its meta.yml's
/// serials.
fn build_dexycb(args: &Args, s: &Settings) -> anyhow::Result<Built> {
    let Some(seq) = &args.sequence else {
        bail!("--source dexycb needs --sequence DIR (the folder with meta.yml)");
    };
    let serial = match &s.serial {
        Some(x) => x.clone(),
        None => {
            let p = seq.join("meta.yml");
            let meta = load_meta(&p)?;
            let n = s.camera_index.unwrap_or(0) as usize;
            let Some(x) = meta.serials.get(n) else {
                bail!(
                    "{}: --camera {n}, but the sequence has {} cameras ({})",
                    p.display(),
                    meta.serials.len(),
                    meta.serials.join(", ")
                );
            };
            x.clone()
        }
    };
    let mut cfg = DexYcbConfig::new(seq, &serial);
    cfg.calibration = args.calibration.clone();
    cfg.width = s.width;
    cfg.height = s.height;
    cfg.fps = s.fps;
    cfg.looping = args.looping;
    cfg.truth = args.publish_truth;
    let src = DexYcbSource::open(cfg)?;
    let index = s
        .camera_index
        .unwrap_or(u32::try_from(src.camera_index()).unwrap_or(0));
    Ok((Box::new(src), index, None))
}

/// How long after SIGINT/SIGTERM the process may take to stop cleanly before it exits anyway
/// (1.5 s): every wait looks at the stop flag at least every 100 ms or once a frame slot (at
/// most 1 s); this is the backstop for a wait that cannot (a device read that blocks).
const STOP_GRACE: Duration = Duration::from_millis(1500);

/// A thread that, once `stop` is set, waits [`STOP_GRACE`] and then exits the process with
/// status 0, so a SIGTERM is honoured within 2 s in every state.
fn spawn_stop_backstop(stop: Arc<AtomicBool>) {
    let spawned = std::thread::Builder::new()
        .name("stop-backstop".into())
        .spawn(move || {
            while !stop.load(Ordering::Relaxed) {
                std::thread::sleep(dexrig_capture::clock::STOP_POLL);
            }
            std::thread::sleep(STOP_GRACE);
            tracing::warn!(
                "still running {:.1} s after SIGINT/SIGTERM: exiting without a clean shutdown",
                STOP_GRACE.as_secs_f64()
            );
            std::process::exit(0);
        });
    if let Err(e) = spawned {
        tracing::warn!("no stop backstop thread: {e}");
    }
}

/// Most bytes of the epoch file read (an epoch is at most 20 digits and a newline).
const MAX_EPOCH_FILE_BYTES: u64 = 64;

/// The epoch file's text, read through the one file-reading rule: it must be a regular file
/// (a FIFO, device such as `/dev/zero` or directory is an error at once, naming the file:
/// the wait must neither block nor read without end), and at most its first
/// [`MAX_EPOCH_FILE_BYTES`] bytes are read. `Ok(None)` while it does not exist yet or cannot
/// be read (the writer may not have made it).
fn read_epoch_file(path: &std::path::Path) -> Result<Option<String>, String> {
    use std::io::Read;
    let file = match dexrig_files::open_regular(path, "--epoch-file") {
        Ok(f) => f,
        Err(e @ dexrig_files::FileError::NotRegular { .. }) => {
            return Err(format!("{e}: not an epoch file"));
        }
        Err(_) => return Ok(None),
    };
    let mut bytes = Vec::new();
    if file
        .take(MAX_EPOCH_FILE_BYTES)
        .read_to_end(&mut bytes)
        .is_err()
    {
        return Ok(None);
    }
    Ok(Some(String::from_utf8_lossy(&bytes).into_owned()))
}

fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
}

fn main() -> ExitCode {
    let args = Args::parse();
    init_logging();
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    if let Err(e) = ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed)) {
        tracing::error!("cannot install the SIGINT/SIGTERM handler: {e}");
        return ExitCode::from(2);
    }
    spawn_stop_backstop(Arc::clone(&stop));
    if let Some(pid) = args.parent_pid {
        if let Err(e) = dexrig_ipc_schema::lifecycle::watch_parent(pid, Arc::clone(&stop)) {
            tracing::error!("{e}");
            return ExitCode::from(2);
        }
    }
    let built = check_epoch(args.epoch_ns, "--epoch-ns")
        .and_then(|()| settings(&args))
        .and_then(|s| Ok((build_source(&args, &s, &stop)?, s)));
    let ((mut source, camera_index, epoch_cell), s) = match built {
        Ok(b) => b,
        Err(e) if matches!(e.downcast_ref(), Some(SourceError::Stopped { .. })) => {
            tracing::info!("{e}");
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            tracing::error!("{e:#}");
            return ExitCode::from(2);
        }
    };
    let mut epoch_ns = args.epoch_ns;
    if let Some(f) = &args.epoch_file {
        // The launcher looks for "waiting for the epoch" in the log.
        tracing::info!(
            camera = camera_index,
            "ready, waiting for the epoch in {}",
            f.display()
        );
        loop {
            if stop.load(Ordering::Relaxed) {
                return ExitCode::SUCCESS;
            }
            let text = match read_epoch_file(f) {
                Ok(t) => t,
                Err(e) => {
                    tracing::error!("{e}");
                    return ExitCode::from(2);
                }
            };
            if let Some(text) = text {
                match text.trim().parse::<u64>() {
                    Ok(e) => {
                        if let Err(err) = check_epoch(e, &f.display().to_string()) {
                            tracing::error!("{err:#}");
                            return ExitCode::from(2);
                        }
                        epoch_ns = e;
                        break;
                    }
                    Err(e) if text.ends_with('\n') || text.len() as u64 >= MAX_EPOCH_FILE_BYTES => {
                        tracing::error!(
                            "{}: '{}' is not an epoch in ns: {e}",
                            f.display(),
                            text.trim().escape_debug()
                        );
                        return ExitCode::from(2);
                    }
                    Err(_) => {}
                }
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
    if let Some(cell) = &epoch_cell {
        cell.store(epoch_ns, Ordering::Relaxed);
    }
    if !wait_for_epoch(epoch_ns, &stop) {
        return ExitCode::SUCCESS;
    }
    let opts = CaptureOptions {
        rig: s.rig,
        camera_index,
        max_frames: args.frames,
        log_every: Duration::from_secs_f64(args.log_every),
        publish_truth: args.publish_truth,
        epoch_ns,
    };
    match run(source.as_mut(), &opts, &stop) {
        Ok(c) => {
            tracing::info!(
                camera = %source.info().serial,
                published = c.published,
                late = c.late,
                dropped = c.dropped,
                lost = c.lost,
                "stopped"
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            tracing::error!("{e:#}");
            ExitCode::from(2)
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    /// `--epoch-file`: a regular file is read (64 bytes at most), a missing one is waited for,
    /// and a FIFO, `/dev/zero` or a directory is an error at once naming the file (a FIFO
    /// blocked the wait for ever before).
    #[test]
    fn the_epoch_file_must_be_a_regular_file() {
        let dir = std::env::temp_dir().join(format!("dexrig-epoch-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("epoch");
        assert_eq!(read_epoch_file(&f), Ok(None));
        std::fs::write(&f, "123\n").unwrap();
        assert_eq!(read_epoch_file(&f), Ok(Some("123\n".into())));
        std::fs::write(&f, "9".repeat(1000)).unwrap();
        assert_eq!(read_epoch_file(&f).unwrap().unwrap().len(), 64);
        let fifo = dir.join("epoch.fifo");
        let st = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap();
        assert!(st.success());
        for (p, needle) in [
            (fifo.as_path(), "a FIFO"),
            (std::path::Path::new("/dev/zero"), "a character device"),
            (dir.as_path(), "a directory"),
        ] {
            let e = read_epoch_file(p).unwrap_err();
            assert!(
                e.contains(&p.display().to_string())
                    && e.contains(needle)
                    && e.contains("not an epoch"),
                "{e}"
            );
        }
        std::fs::remove_dir_all(&dir).ok();
    }
}
