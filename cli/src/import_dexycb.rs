//! `dexrig import-dexycb SEQDIR --out raw.mcap [--calibration DIR] [--models DIR]`: a DexYCB
//! sequence folder as a dexrig raw recording, the file `dexrig fit` and `dexrig-capture
//! --source replay` read.
//!
//! **Read** (the layout of dex-ycb-toolkit; `capture/src/dexycb.rs` parses each file):
//! `meta.yml` (`serials`, `num_frames`, `ycb_ids`, `mano_sides`, `extrinsics`; other keys
//! such as `pcnn_init` are ignored), `calibration/intrinsics/<serial>_640x480.yml` (the
//! `color` block; the `depth` block and the top-level `extrinsics: !!python/tuple` are
//! ignored), `calibration/extrinsics_<meta.extrinsics>/extrinsics.yml`, each serial's
//! `aligned_depth_to_color_%06d.png` (16-bit, mm), `pose.npz` (`pose_y` `[F,O,7]` or
//! `[F,O,3,4]`, `pose_m` `[F,1,51]`) and `labels_%06d.npz` (`joint_3d` in the camera's
//! frame; `seg`, `pose_y`, `pose_m` and `joint_2d` beside it are not needed). The object
//! meshes are `<models>/<ycb name>/textured_simple.obj` (DexYCB's `models` folder, metres)
//! or `<models>/<ycb name>.obj`.
//!
//! **Written** (topics: `dexrig_ipc_schema::recording`): the `dexrig.config` metadata record
//! (a daemon configuration naming the sequence's calibration inline, its objects and hand,
//! `logging.depth_every = 1`), `/cam/<serial>/calibration` and `/tf` (cameras and table, world
//! = the master camera), then per frame each serial's `/cam/<serial>/depth` (capture time =
//! frame × 1/30 s after 1 s past the Unix epoch), the set's `/raw/sets` and, with `pose.npz`,
//! its `/truth/poses` (every object of `pose_y`, `pose_m` verbatim, the keypoints of the first
//! serial with a `labels` file for the frame, in the world frame).
//!
//! **Missing frames** are reported (per serial: read, missing, the first missing indices) and
//! never invented: the set lists the camera under `cameras_missing`.
//!
//! **The output** follows `dexrig_files`' rule: an existing `--out` is replaced only with
//! `--force`; a file the import reads (`meta.yml`, `pose.npz`, the calibration files, the
//! meshes, a depth PNG or labels file) never, nor a device, FIFO or folder; the recording is
//! written to a temporary file beside `--out` and renamed once complete, so a failed import
//! leaves no partial file and an old recording intact. The first write error (a full disk)
//! ends the import, naming the file.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};

use dexrig_capture::dexycb::{
    frame_keypoints, load_poses, parse_meta, read_depth_png, SequenceMeta, SequencePoses,
};
use dexrig_ipc_schema::recording::{self as rec, RawSetJson, TruthJson};
use dexrig_recording::foxglove_msgs as fg;
use dexrig_recording::logger::{
    LogItem, LogSender, Logger, LoggerOptions, LoggerStats, Payload, StartOptions,
};
use dexrig_track::config::Resolved;

/// DexYCB's object classes, by YCB id (1–21): dex-ycb-toolkit `_YCB_CLASSES`.
pub const YCB_CLASSES: [&str; 21] = [
    "002_master_chef_can",
    "003_cracker_box",
    "004_sugar_box",
    "005_tomato_soup_can",
    "006_mustard_bottle",
    "007_tuna_fish_can",
    "008_pudding_box",
    "009_gelatin_box",
    "010_potted_meat_can",
    "011_banana",
    "019_pitcher_base",
    "021_bleach_cleanser",
    "024_bowl",
    "025_mug",
    "035_power_drill",
    "036_wood_block",
    "037_scissors",
    "040_large_marker",
    "051_large_clamp",
    "052_extra_large_clamp",
    "061_foam_brick",
];

/// Capture time of frame 0 (ns since the Unix epoch): DexYCB has no timestamps.
pub const FIRST_FRAME_UNIX_NS: u64 = 1_000_000_000;

/// The command's arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct ImportArgs {
    /// The sequence folder (holds meta.yml), e.g. DEXYCB/20200709-subject-01/20200709_141754.
    pub sequence: PathBuf,
    /// The raw recording to write.
    #[arg(long)]
    pub out: PathBuf,
    /// The calibration folder (default: SEQDIR/../../calibration).
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// The object models folder (default: SEQDIR/../../models).
    #[arg(long)]
    pub models: Option<PathBuf>,
    /// Frame rate of the sequence (Hz, 0.1–1000).
    #[arg(long, default_value_t = 30.0, value_parser = fps_flag)]
    pub fps: f64,
    /// Image size (px, 1–4096) of the depth PNGs and of the intrinsics file chosen.
    #[arg(long, default_value_t = 640, value_parser = clap::value_parser!(u32).range(1..=4096))]
    pub width: u32,
    /// Image height (px, 1–4096).
    #[arg(long, default_value_t = 480, value_parser = clap::value_parser!(u32).range(1..=4096))]
    pub height: u32,
    /// Replace an existing --out.
    #[arg(long)]
    pub force: bool,
    /// Print the summary as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// `--fps`: a finite rate from 0.1 to 1000 Hz (clap names the flag in the error).
fn fps_flag(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|e| format!("{s:?}: not a number ({e})"))?;
    if v.is_finite() && (0.1..=1000.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!("{v}: use 0.1 to 1000 Hz"))
    }
}

/// Frames of one serial.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct SerialCount {
    /// The camera.
    pub serial: String,
    /// Depth frames read.
    pub read: u32,
    /// Depth frames missing (no PNG).
    pub missing: u32,
    /// The first missing frame indices (at most 10).
    pub first_missing: Vec<u32>,
}

/// What was imported.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct ImportSummary {
    /// The sequence folder.
    pub sequence: String,
    /// The recording written.
    pub out: String,
    /// `meta.yml` `num_frames`.
    pub frames: u32,
    /// Sets written (one per frame with at least one camera's depth).
    pub sets: u32,
    /// Per serial, in `meta.yml` order.
    pub serials: Vec<SerialCount>,
    /// The objects (YCB names, `ycb_ids` order).
    pub objects: Vec<String>,
    /// `/truth/poses` messages written (0 without `pose.npz`).
    pub truth_frames: u32,
    /// Frames whose truth has hand keypoints (from `labels_*.npz`).
    pub keypoint_frames: u32,
}

/// A TOML string literal.
fn toml_str(s: &str) -> String {
    toml::Value::String(s.to_owned()).to_string()
}

fn mesh_of(models: &Path, name: &str) -> anyhow::Result<PathBuf> {
    let candidates = [
        models.join(name).join("textured_simple.obj"),
        models.join(format!("{name}.obj")),
    ];
    candidates
        .iter()
        .find(|p| p.is_file())
        .cloned()
        .with_context(|| {
            format!(
                "object {name}: no mesh at {} or {} (give --models DIR)",
                candidates[0].display(),
                candidates[1].display()
            )
        })
}

/// The daemon configuration of the sequence (paths absolute).
#[allow(clippy::too_many_arguments)]
fn config_text(
    seq: &Path,
    intrinsics_dir: &Path,
    extrinsics: &Path,
    serials: &[String],
    args: &ImportArgs,
    objects: &[(String, PathBuf, u32)],
    side: &str,
) -> String {
    let mut t = format!(
        "# written by dexrig import-dexycb from {}\n[cameras]\nfps = {:?}\n\n[cameras.inline.rig]\nintrinsics_dir = {}\nextrinsics = {}\nwidth = {}\nheight = {}\nfps = {:?}\n",
        seq.display(),
        args.fps,
        toml_str(&intrinsics_dir.display().to_string()),
        toml_str(&extrinsics.display().to_string()),
        args.width,
        args.height,
        args.fps,
    );
    for s in serials {
        t.push_str(&format!(
            "\n[[cameras.inline.camera]]\nserial = {}\n",
            toml_str(s)
        ));
    }
    for (name, mesh, id) in objects {
        t.push_str(&format!(
            "\n[[object]]\nname = {}\nmesh = {}\nunits = \"m\"\nycb_id = {id}\n",
            toml_str(name),
            toml_str(&mesh.display().to_string())
        ));
    }
    t.push_str(&format!(
        "\n[hand]\nside = {}\nmodel = \"builtin\"\n\n[logging]\ndir = \".\"\ndepth = true\ndepth_every = 1\n",
        toml_str(side)
    ));
    t
}

fn absolute(p: &Path) -> PathBuf {
    std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf())
}

/// A DexYCB sequence as read before its frames: `meta.yml`, the objects, the daemon
/// configuration made for it, and the truth (`pose.npz`).
struct Sequence {
    /// The sequence folder (absolute).
    dir: PathBuf,
    /// Its `meta.yml`.
    meta: SequenceMeta,
    /// (YCB name, mesh, YCB id) of each object, `ycb_ids` order.
    objects: Vec<(String, PathBuf, u32)>,
    /// The daemon configuration made for it, resolved (the cameras as the daemon sees them).
    cfg: Resolved,
    /// `pose.npz`; `None` when absent (no truth).
    poses: Option<SequencePoses>,
}

/// The objects of `meta` (`ycb_ids`) by YCB name, each with its mesh in `models`.
fn objects_of(
    meta: &SequenceMeta,
    meta_path: &Path,
    models: &Path,
) -> anyhow::Result<Vec<(String, PathBuf, u32)>> {
    let mut objects = Vec::new();
    for (k, &id) in meta.ycb_ids.iter().enumerate() {
        let name = usize::try_from(id)
            .ok()
            .and_then(|i| i.checked_sub(1))
            .and_then(|i| YCB_CLASSES.get(i))
            .with_context(|| {
                format!(
                    "{}: ycb_ids[{k}] = {id}: DexYCB's ids are 1–21",
                    meta_path.display()
                )
            })?;
        objects.push(((*name).to_owned(), mesh_of(models, name)?, id));
    }
    Ok(objects)
}

/// The sequence in `seq` read up to its frames: `meta.yml`, the calibration and the meshes
/// (made into the daemon configuration, which is loaded here), and `pose.npz`; and every file
/// read, checked against the output `args.out`.
fn read_sequence(
    args: &ImportArgs,
    seq: &Path,
    meta_path: &Path,
) -> anyhow::Result<(Sequence, Vec<PathBuf>)> {
    let meta_text = dexrig_files::read_to_string_capped(
        meta_path,
        dexrig_capture::dexycb::MAX_YAML_BYTES as u64,
        "the sequence's meta.yml",
    )?;
    let meta = parse_meta(&meta_text, &meta_path.display().to_string())?;
    if meta.serials.is_empty() {
        bail!("{}: serials: none listed", meta_path.display());
    }
    let calib = absolute(
        &args
            .calibration
            .clone()
            .unwrap_or_else(|| seq.join("..").join("..").join("calibration")),
    );
    let models = absolute(
        &args
            .models
            .clone()
            .unwrap_or_else(|| seq.join("..").join("..").join("models")),
    );
    let intrinsics_dir = calib.join("intrinsics");
    let ext_path = calib
        .join(format!("extrinsics_{}", meta.extrinsics))
        .join("extrinsics.yml");
    let objects = objects_of(&meta, meta_path, &models)?;
    let side = meta
        .mano_sides
        .first()
        .cloned()
        .unwrap_or_else(|| "right".to_owned());
    let text = config_text(
        seq,
        &intrinsics_dir,
        &ext_path,
        &meta.serials,
        args,
        &objects,
        &side,
    );
    let cfg_name = format!("{} (dexrig import-dexycb configuration)", seq.display());
    // The cameras as the daemon will see them: the inline rig resolved by the rig crate (each
    // intrinsics and extrinsics error names its file and serial).
    let cfg = dexrig_track::config::parse(&text, &cfg_name, seq)
        .context("the configuration import-dexycb made does not load")?;
    // Every file read is an input the output may not be (checked again before the rename,
    // with the depth PNGs and labels read).
    let mut read: Vec<PathBuf> = vec![meta_path.to_path_buf(), ext_path.clone()];
    read.extend(
        meta.serials
            .iter()
            .map(|s| intrinsics_dir.join(format!("{s}_{}x{}.yml", args.width, args.height))),
    );
    read.extend(objects.iter().map(|o| o.1.clone()));
    let pose_path = seq.join("pose.npz");
    read.push(pose_path.clone());
    check_inputs(&args.out, &read)?;
    // Absent means no truth; anything there (a FIFO, a device, a folder, a dangling link)
    // is read, and so refused by the reading rule with its name.
    let poses = if std::fs::symlink_metadata(&pose_path).is_ok() {
        Some(load_poses(&pose_path, &meta)?)
    } else {
        eprintln!(
            "dexrig import-dexycb: {}: absent; the recording has no truth",
            pose_path.display()
        );
        None
    };
    let src = Sequence {
        dir: seq.to_path_buf(),
        meta,
        objects,
        cfg,
        poses,
    };
    Ok((src, read))
}

/// The recording's writer, into the output's temporary file `tmp`: one file, LZ4, lossless.
fn start_logger(args: &ImportArgs, tmp: &Path) -> anyhow::Result<(Logger, LogSender)> {
    Logger::start_with(
        LoggerOptions {
            dir: tmp
                .parent()
                .filter(|p| !p.as_os_str().is_empty())
                .map_or_else(|| PathBuf::from("."), Path::to_path_buf),
            file: tmp.file_name().map(|f| f.to_string_lossy().into_owned()),
            queue: 256,
            rotate_bytes: u64::MAX,
            rotate_after: std::time::Duration::from_secs(u64::from(u32::MAX)),
            compression: Some(mcap::Compression::Lz4),
            lossless: true,
        },
        StartOptions::one_shot(),
    )
    .with_context(|| format!("{}: cannot write the recording", args.out.display()))
}

/// A message of the recording, logged and published at `ns`.
fn item(topic: String, ns: u64, payload: Payload) -> LogItem {
    LogItem {
        topic,
        log_ns: ns,
        publish_ns: ns,
        capture_mono_ns: None,
        payload,
    }
}

/// A JSON message of the recording: `v` under the schema `schema_name` (`schema`), on
/// `topic` at `ns`.
fn json_item(
    topic: &str,
    ns: u64,
    schema_name: &'static str,
    schema: &'static str,
    v: &impl serde::Serialize,
) -> anyhow::Result<LogItem> {
    Ok(item(
        topic.into(),
        ns,
        Payload::Json {
            schema_name,
            schema,
            text: serde_json::to_string(v)?,
        },
    ))
}

/// The recording's first messages, at `t0`: the configuration record (depth in mm) and the
/// calibration.
fn write_header(log: &LogSender, cfg: &Resolved, t0: u64) {
    let units: Vec<(String, f32)> = cfg
        .cameras
        .iter()
        .map(|c| (c.serial.clone(), 0.001))
        .collect();
    log.send(item(
        format!("metadata:{}", rec::CONFIG_METADATA),
        t0,
        Payload::Metadata(dexrig_track::record::config_record(
            cfg,
            dexrig_track::set::PipelineFlags::default(),
            &units,
        )),
    ));
    let mut first = Vec::new();
    dexrig_track::record::calibration_messages(
        cfg,
        t0,
        &|topic, payload| item(topic, t0, payload),
        &mut first,
    );
    for m in first {
        log.send(m);
    }
}

/// A progress bar of `frames` frames on stderr, when it is a terminal.
fn progress_bar(frames: u32) -> Option<indicatif::ProgressBar> {
    std::io::stderr().is_terminal().then(|| {
        let b = indicatif::ProgressBar::new(u64::from(frames));
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} [{elapsed_precise}] {wide_bar} {pos}/{len} frames {msg} (ETA {eta})",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    })
}

/// The frames of a sequence on their way into the recording.
struct Frames<'a> {
    args: &'a ImportArgs,
    src: &'a Sequence,
    log: &'a LogSender,
    /// What was imported so far.
    summary: ImportSummary,
    /// Every file read: inputs the output may not be.
    read: Vec<PathBuf>,
    /// One camera's depth image, and the PNG decoder's scratch.
    depth: Vec<u16>,
    scratch: Vec<u8>,
    /// The next set's sequence number.
    sequence: u64,
}

impl Frames<'_> {
    /// Frame `f` at `ns`: each camera's depth; then, when any camera has depth, its set and
    /// its truth. Whether a set was written.
    fn frame(&mut self, f: u32, ns: u64) -> anyhow::Result<bool> {
        let (present, missing) = self.depth_of(f, ns)?;
        if present.is_empty() {
            return Ok(false);
        }
        let set = RawSetJson {
            sequence: self.sequence,
            frame_slot: u64::from(f),
            capture_unix_ns: ns,
            cameras_present: present,
            cameras_missing: missing,
        };
        self.sequence += 1;
        self.summary.sets += 1;
        self.log.send(json_item(
            rec::RAW_SETS,
            ns,
            rec::RAW_SETS_SCHEMA_NAME,
            dexrig_recording::raw_sets_schema(),
            &set,
        )?);
        if let Some(p) = &self.src.poses {
            self.truth_of(f, ns, p)?;
        }
        Ok(true)
    }

    /// Each camera's depth PNG of frame `f`, sent at `ns` (a missing one counted); the
    /// cameras present and missing.
    fn depth_of(&mut self, f: u32, ns: u64) -> anyhow::Result<(Vec<String>, Vec<String>)> {
        let args = self.args;
        let mut present = Vec::new();
        let mut missing = Vec::new();
        for (c, count) in self.src.cfg.cameras.iter().zip(&mut self.summary.serials) {
            let png = self
                .src
                .dir
                .join(&c.serial)
                .join(format!("aligned_depth_to_color_{f:06}.png"));
            if std::fs::symlink_metadata(&png).is_err() {
                count.missing += 1;
                if count.first_missing.len() < 10 {
                    count.first_missing.push(f);
                }
                missing.push(c.serial.clone());
                continue;
            }
            read_depth_png(
                &png,
                args.width,
                args.height,
                &mut self.depth,
                &mut self.scratch,
            )?;
            self.read.push(png);
            count.read += 1;
            present.push(c.serial.clone());
            self.log.send(item(
                rec::depth_topic(&c.serial),
                ns,
                Payload::RawImage(fg::depth_image(
                    &c.serial,
                    args.width,
                    args.height,
                    &self.depth,
                    ns,
                )),
            ));
        }
        Ok((present, missing))
    }

    /// The truth of frame `f`, sent at `ns`: `pose.npz`'s poses and the hand's keypoints of
    /// the first camera whose `labels_*.npz` has them.
    fn truth_of(&mut self, f: u32, ns: u64, p: &SequencePoses) -> anyhow::Result<()> {
        let mut keypoints = None;
        for c in &self.src.cfg.cameras {
            let labels = self
                .src
                .dir
                .join(&c.serial)
                .join(format!("labels_{f:06}.npz"));
            let k = frame_keypoints(&labels, &c.pose)?;
            self.read.push(labels);
            if let Some(k) = k {
                keypoints = Some(k);
                break;
            }
        }
        self.summary.keypoint_frames += u32::from(keypoints.is_some());
        let fi = f as usize;
        let truth = TruthJson {
            frame_slot: u64::from(f),
            hand_params: p.hand.get(fi).map_or_else(|| vec![0.0; 51], |h| h.to_vec()),
            keypoints: keypoints.unwrap_or([[0.0; 3]; 21]).to_vec(),
            objects: p
                .all_objects
                .get(fi)
                .map(|a| a.iter().map(|q| q.to_vec()).collect())
                .unwrap_or_default(),
        };
        self.summary.truth_frames += 1;
        self.log.send(json_item(
            rec::TRUTH_POSES,
            ns,
            rec::TRUTH_SCHEMA_NAME,
            dexrig_recording::truth_schema(),
            &truth,
        )?);
        Ok(())
    }
}

/// Imports the sequence.
///
/// # Errors
/// A sequence, calibration or mesh file that is missing or malformed (each error names the
/// file and the field or serial), a depth PNG of another size, or an output that cannot be
/// written.
pub fn run(args: &ImportArgs) -> anyhow::Result<ImportSummary> {
    if !(args.fps.is_finite() && (0.1..=1000.0).contains(&args.fps)) {
        bail!("--fps {}: use 0.1 to 1000 Hz", args.fps);
    }
    let seq = absolute(&args.sequence);
    let meta_path = seq.join("meta.yml");
    // Refused before anything is read: an output that may not be written there.
    let out = dexrig_files::OutputFile::create(
        &args.out,
        &dexrig_files::OutputRule {
            force: args.force,
            inputs: &[&meta_path, &seq.join("pose.npz")],
            what: "--out",
        },
    )?;
    let (src, read) = read_sequence(args, &seq, &meta_path)?;
    let meta = &src.meta;
    let (logger, log) = start_logger(args, out.temp_path())?;
    let t0 = FIRST_FRAME_UNIX_NS;
    let period_ns = 1e9 / args.fps;
    write_header(&log, &src.cfg, t0);

    let summary = ImportSummary {
        sequence: seq.display().to_string(),
        out: args.out.display().to_string(),
        frames: meta.num_frames,
        serials: meta
            .serials
            .iter()
            .map(|s| SerialCount {
                serial: s.clone(),
                ..SerialCount::default()
            })
            .collect(),
        objects: src.objects.iter().map(|o| o.0.clone()).collect(),
        ..ImportSummary::default()
    };
    let bar = progress_bar(meta.num_frames);
    let mut frames = Frames {
        args,
        src: &src,
        log: &log,
        summary,
        read,
        depth: vec![0u16; args.width as usize * args.height as usize],
        scratch: Vec::new(),
        sequence: 0,
    };
    for f in 0..meta.num_frames {
        let ns = t0 + (f64::from(f) * period_ns).round() as u64;
        let wrote = frames.frame(f, ns)?;
        if let Some(b) = &bar {
            b.inc(1);
        }
        if wrote {
            // Stop fast: an output that cannot be written ends the import.
            write_error(&args.out, &out, log.stats())?;
        }
    }
    let Frames { summary, read, .. } = frames;
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    drop(log);
    let st = logger.finish();
    if summary.sets == 0 {
        bail!(
            "{}: no depth PNG (<serial>/aligned_depth_to_color_%06d.png) of any of its {} serials for any of its {} frames: nothing to import",
            seq.display(),
            summary.serials.len(),
            meta.num_frames
        );
    }
    write_error(&args.out, &out, &st)?;
    check_inputs(&args.out, &read)?;
    out.commit()?;
    Ok(summary)
}

fn check_inputs(out: &Path, read: &[PathBuf]) -> anyhow::Result<()> {
    let inputs: Vec<&Path> = read.iter().map(PathBuf::as_path).collect();
    dexrig_files::check_output(
        out,
        &dexrig_files::OutputRule {
            force: true,
            inputs: &inputs,
            what: "--out",
        },
    )?;
    Ok(())
}

/// The output's first write error, named by `--out` (the logger's text names the temporary
/// file, which is removed).
fn write_error(
    out: &Path,
    file: &dexrig_files::OutputFile,
    st: &LoggerStats,
) -> anyhow::Result<()> {
    match st.error_text(file.temp_path()) {
        None => Ok(()),
        Some(message) => bail!("{}: cannot write the recording: {message}", out.display()),
    }
}

/// The summary for a person.
pub fn print(s: &ImportSummary) {
    println!(
        "dexrig import-dexycb: {} frames of {} serials from {} into {}: {} sets, {} with truth ({} with hand keypoints); objects {}",
        s.frames,
        s.serials.len(),
        s.sequence,
        s.out,
        s.sets,
        s.truth_frames,
        s.keypoint_frames,
        s.objects.join(", ")
    );
    for c in &s.serials {
        if c.missing == 0 {
            println!("  {}: {} frames read", c.serial, c.read);
        } else {
            println!(
                "  {}: {} frames read, {} MISSING (first: {:?})",
                c.serial, c.read, c.missing, c.first_missing
            );
        }
    }
}

/// Runs `dexrig import-dexycb`: SIGINT, SIGTERM and SIGHUP remove the unfinished output; the
/// summary, as JSON with `--json`.
///
/// # Errors
/// As [`run`].
pub fn command(a: ImportArgs) -> anyhow::Result<std::process::ExitCode> {
    crate::cmd::remove_outputs_on_stop("import-dexycb")?;
    let s = run(&a)?;
    crate::cmd::report(&s, a.json, print)?;
    Ok(std::process::ExitCode::SUCCESS)
}
