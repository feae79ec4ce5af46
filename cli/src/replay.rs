//! `dexrig replay RECORDING.mcap [--speed X] [--out fit.mcap] [--json]`: a recording played
//! back through the rig as live. One `dexrig-capture --source replay` process per recorded
//! camera publishes that camera's depth at the recorded times (divided by `--speed`), all on
//! one shared slot-clock epoch, and `dexrig-fitd` fuses, tracks and records them into `--out`
//! exactly as it would a live rig's frames. At the end the daemon's summary is printed (sets
//! fitted, dropped, partial, latency) and, when the recording holds truth (`/truth/poses`),
//! `dexrig eval` scores the output against it.
//!
//! Unlike `dexrig fit` (one process, lockstep, as fast as the CPU allows, equal to live set for
//! set), this runs the real processes on the real clock: the daemon drops sets when it falls
//! behind, its control loop adapts, its latencies are measured — a live session, reproducible
//! from a file.
//!
//! **The recording** is read once, linearly, by the salvaging scanner of `dexrig-salvage`
//! (message counts per topic, the depth's time span, the `dexrig.config` metadata record):
//! every readable chunk, damaged ones skipped, no allocation larger than the file (a recording
//! cut short or corrupt replays what was readable, with a warning). Its cameras are the
//! serials of its `/cam/<serial>/depth` topics.
//!
//! **The daemon's configuration** is the recorded one (`dexrig.config`: the TOML text and the
//! folder it was resolved in, `base_dir`), or `--config FILE`. The daemon resolves relative
//! paths against its configuration file's folder, and the file written here lives in the work
//! folder, so the text is rewritten rather than copied: every path key the configuration
//! knows (`[cameras] rig_file`, `[cameras.inline.rig] intrinsics_dir` and `extrinsics`,
//! `[[object]] mesh`, `[hand] file` and `shape_file`) is made absolute against `base_dir`.
//! That is more robust than writing the file into `base_dir` (which may be read-only, or gone,
//! and would leave a stray file on a crash), and it makes the output's own recorded
//! configuration absolute too, so `dexrig eval` and `dexrig fit` can read the output after the
//! work folder is removed. The rewritten text is validated with the daemon's own parser against
//! the work folder before anything starts: a relative path missed by the rewrite, or a mesh that
//! moved, fails there, with the error and a pointer to `--config`. The rewrite also:
//! - sets `[cameras] fps` to the recorded frame rate times `--speed` (and divides
//!   `[ingest] deadline_ms`/`absent_after_ms` and `[logging] snapshot_s` by it): at twice the
//!   speed the frames come twice as often, and the assembler's half-period window, the set
//!   deadline and the control loop's period budget must follow, or sets of neighbouring slots
//!   would be merged or cut;
//! - forces `[logging] enabled` and turns rotation off, so `--out` is the whole output. The
//!   recording's folder and file are given to the daemon as `--log-dir`/`--log-file`.
//!
//! The daemon is started as recorded (`--init-from-truth` when the recording's `flags` say so,
//! with the first camera's process publishing the recorded `/truth/poses`), unless `--init`
//! says otherwise.
//!
//! **The processes** run under the rig id `replay<pid>`, so a replay never shares services with
//! a running rig or another replay. The capture processes start first (each scans the file);
//! once every one says it waits for the epoch, the daemon starts; once it is READY, the epoch
//! (CLOCK_MONOTONIC, a second ahead) is written to the epoch file they all wait on. A capture
//! process exits by itself at the end of its camera's frames. Then the daemon is given time to
//! fit what it still has — until it has been quiet for four times the longest gap between its
//! poses (3–30 s; twice, 0.5–30 s, once it has published as many sets as were recorded) — and
//! is stopped with SIGTERM, which finalises the output and writes its `--summary-json`.
//!
//! **Sets at speed.** A replayed frame is stamped with the time its process publishes it, so
//! the processes' scheduling jitter is the cameras' capture jitter: on a loaded machine at a
//! high `--speed` (a short frame period) a recorded set can arrive spread over more than half
//! a period and go out as two partial sets, both with the recorded frame slot.
//!
//! **The output** follows `dexrig_files`' rule: never the recording or `--config` (also
//! through a link), an existing file only with `--force`, never a device, FIFO or folder. The
//! daemon records into a temporary file beside `--out` (`.NAME.PID-N.partial`), renamed over
//! `--out` once the daemon has finalised it, so a failed replay leaves no partial file and an
//! old output intact. A `--work` folder that holds files is reused only with `--force`.
//!
//! **Exit status:** 0; 1 when the replay ran but its evaluation failed (`eval_error`); 2 on an
//! error; 130 when interrupted.
//!
//! **Stopping.** Every child is stopped when this command ends, however it ends (a guard:
//! SIGTERM, then SIGKILL after a grace period). SIGINT and SIGTERM to `dexrig replay` are
//! caught — the `dexrig` crate has no `ctrlc` dependency, so the handler is iceoryx2's own
//! (a node with [`SignalHandlingMode::HandleTerminationRequests`], polled with
//! `Node::wait`, which is also the loop's sleep): the rig is stopped, the daemon finalises what
//! it recorded, the summary is printed with `interrupted: true`, and the exit status is 130.
//! Against SIGKILL (no handler possible) the daemon also gets a `--seconds` guard of twice the
//! replay's length plus five minutes, so it stops itself; the capture processes end with their
//! recording anyway.

use crate::launch::{signal, wait_timeout};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use dexrig_recording::reader::{Item, Reader};
use dexrig_recording::ConfigMetadata;
use iceoryx2::node::NodeWaitFailure;
use iceoryx2::prelude::*;

use dexrig_ipc_schema::recording::{self as rec, Topic};
use dexrig_track::config::Resolved;
use dexrig_track::stats::Quantiles;
use dexrig_track::stats::Summary;

use crate::eval::{EvalArgs, EvalReport};

/// The command's arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct ReplayArgs {
    /// The recording: an MCAP file of dexrig-fitd (or `dexrig import-dexycb`) with the depth
    /// of the sets to replay (`logging.depth_every = 1` replays every set).
    pub recording: PathBuf,
    /// Speed against the recorded capture times (1 = realtime, 2 = twice as fast; 0.01–100);
    /// the daemon runs at the recorded frame rate times this.
    #[arg(long, default_value_t = 1.0, value_parser = speed_flag)]
    pub speed: f64,
    /// The output recording (default: `<recording stem>.replay.mcap` beside the recording).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The daemon configuration (default: the one recorded in the file).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// How hand and objects start: `recorded` (as the recording was made), `truth` (from the
    /// recorded /truth/poses) or `none` (found from depth alone).
    #[arg(long, default_value = "recorded", value_parser = ["recorded", "truth", "none"])]
    pub init: String,
    /// Working folder for the daemon's configuration, the summary and the process logs, kept
    /// (default: a temporary folder, removed after a run that did not fail).
    #[arg(long)]
    pub work: Option<PathBuf>,
    /// Do not score the output against the recorded truth.
    #[arg(long)]
    pub no_eval: bool,
    /// Replace an existing --out, and reuse a --work folder that holds files.
    #[arg(long)]
    pub force: bool,
    /// Print the summary as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// `--speed`: the capture processes' range (`dexrig-capture --speed`), so a speed they refuse
/// is refused at parse time, naming the flag.
fn speed_flag(s: &str) -> Result<f64, String> {
    use dexrig_capture::replay::{MAX_SPEED, MIN_SPEED};
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|e| format!("{s:?}: not a number ({e})"))?;
    if v.is_finite() && (MIN_SPEED..=MAX_SPEED).contains(&v) {
        Ok(v)
    } else {
        Err(format!("{v}: use a factor from {MIN_SPEED} to {MAX_SPEED}"))
    }
}

/// One camera of the replay.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CameraReplay {
    /// Depth frames of the camera in the recording.
    pub recorded: u64,
    /// Frames its capture process reported published (`None`: not found in its log).
    pub published: Option<u64>,
}

/// What `dexrig replay --json` prints.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ReplaySummary {
    /// The recording replayed.
    pub recording: String,
    /// The output recording.
    pub out: String,
    /// The recorded serials replayed, sorted (one capture process each).
    pub cameras: Vec<String>,
    /// Per serial: frames recorded and published.
    pub camera_frames: BTreeMap<String, CameraReplay>,
    /// Where the configuration came from: `recording`, or the `--config` path.
    pub config: String,
    /// The speed factor.
    pub speed: f64,
    /// The daemon's frame rate (the recorded one times the speed).
    pub fps: f64,
    /// How the models started: `truth` or `none`.
    pub init: String,
    /// The rig id the processes ran under.
    pub rig: String,
    /// Sets in the recording (`/fit/poses`, or `/raw/sets` of a raw recording).
    pub recorded_sets: u64,
    /// Recorded seconds replayed: first to last depth frame.
    pub recorded_seconds: f64,
    /// The recording ended mid-file: replayed up to its last readable frame.
    pub recording_truncated: bool,
    /// Sets the daemon fitted (one `/fit/poses` each).
    pub sets_fitted: u64,
    /// Sets the daemon dropped, its tracker being busy.
    pub sets_dropped: u64,
    /// Sets without every camera.
    pub sets_partial: u64,
    /// Frames the daemon received.
    pub frames_received: u64,
    /// Frames that arrived after their set went out.
    pub frames_stale: u64,
    /// Capture → pose published (ms).
    pub latency_ms: Quantiles,
    /// Pose messages this command saw on the rig's pose service (a lower bound of those
    /// published).
    pub poses_seen: u64,
    /// Wall time of the whole command (s).
    pub seconds: f64,
    /// Stopped early by SIGINT or SIGTERM.
    pub interrupted: bool,
    /// The daemon's own summary.
    pub daemon: Summary,
    /// `dexrig eval` of the output against the recording's truth; `null` without truth, with
    /// `--no-eval`, when interrupted, or when it failed (`eval_error`).
    pub eval: Option<EvalReport>,
    /// Why the evaluation failed.
    pub eval_error: Option<String>,
}

/// The lead from the epoch being written to slot 0: the capture processes open their
/// publishers and the daemon connects to them.
const LEAD: Duration = Duration::from_secs(1);

/// What one cheap read of the recording found.
#[derive(Debug, Default)]
struct Probe {
    /// The `dexrig.config` metadata record's keys and values.
    config: Option<ConfigMetadata>,
    /// Depth messages per serial.
    depth: BTreeMap<String, u64>,
    fit_poses: u64,
    raw_sets: u64,
    truth: u64,
    /// First and last depth message time (log time, ns).
    first_ns: Option<u64>,
    last_ns: u64,
    /// Why a linear read stopped before the end.
    truncated: Option<String>,
}

impl Probe {
    fn count(&mut self, topic: &Topic, n: u64) {
        match topic {
            Topic::Depth(s) => *self.depth.entry(s.clone()).or_insert(0) += n,
            Topic::FitPoses => self.fit_poses += n,
            Topic::RawSets => self.raw_sets += n,
            Topic::TruthPoses => self.truth += n,
            _ => {}
        }
    }

    fn time(&mut self, ns: u64) {
        self.first_ns = Some(self.first_ns.map_or(ns, |f| f.min(ns)));
        self.last_ns = self.last_ns.max(ns);
    }

    fn span_s(&self) -> f64 {
        self.first_ns
            .map_or(0.0, |f| self.last_ns.saturating_sub(f) as f64 * 1e-9)
    }

    /// `[logging] depth_every` of the recorded configuration (the daemon's default 3 when
    /// it does not say); `None` without a recorded configuration.
    fn recorded_depth_every(&self) -> Option<u32> {
        let text = self.config.as_ref()?.toml.as_ref()?;
        let t: toml::Table = text.parse().ok()?;
        let n = t
            .get("logging")
            .and_then(|l| l.get("depth_every"))
            .and_then(toml::Value::as_integer)
            .unwrap_or(3);
        u32::try_from(n).ok()
    }

    fn sets(&self) -> u64 {
        if self.fit_poses > 0 {
            self.fit_poses
        } else {
            self.raw_sets
        }
    }
}

/// The recording read linearly by the one reader of a recording
/// ([`dexrig_recording::reader`], on the salvaging scanner): every readable chunk (damaged
/// ones skipped and named in `truncated`), no allocation larger than the file, no payload
/// kept.
fn probe_linear(path: &Path) -> anyhow::Result<Probe> {
    let name = path.display();
    let bytes = std::fs::metadata(path).map_or(0, |m| m.len());
    let mut r = Reader::open(path)
        .map_err(|e| {
            anyhow::anyhow!(
                "{name}: not a readable MCAP recording ({bytes} bytes): {}",
                e.message
            )
        })?
        .keep_payload(|_| false);
    let mut p = Probe::default();
    for item in r.by_ref() {
        match item {
            Item::Metadata(m) => {
                if p.config.is_none() {
                    p.config = ConfigMetadata::from_record(&m);
                }
            }
            Item::Message { topic, log_ns, .. } => {
                p.count(&topic, 1);
                if matches!(topic, Topic::Depth(_)) {
                    p.time(log_ns);
                }
            }
        }
    }
    if let Some(f) = r.failure() {
        bail!("{name}: reading failed: {f}");
    }
    let damage = r.damage();
    if r.records() == 0 {
        bail!(
            "{name}: not a readable MCAP recording ({bytes} bytes): {}",
            damage.as_deref().unwrap_or("nothing in it")
        );
    }
    p.truncated = damage;
    Ok(p)
}

/// What the recording holds. Always a linear read: the mcap crate's summary reader can
/// abort on a corrupt summary section (an allocation a length field asks for), so the summary
/// is not trusted as a shortcut.
fn probe(path: &Path) -> anyhow::Result<Probe> {
    probe_linear(path)
}

fn as_f64(v: &toml::Value) -> Option<f64> {
    v.as_float().or_else(|| v.as_integer().map(|i| i as f64))
}

/// The configuration text for the replay's daemon: `text` (a daemon configuration whose
/// relative paths resolve against `base`) with every path key made absolute, `[cameras] fps`
/// set to `fps`, the ingest times and the snapshot interval divided by `speed`, the
/// recording on and never rotated. See the module docs.
///
/// # Errors
/// `text` is not TOML.
pub fn rewrite_config(text: &str, base: &Path, fps: f64, speed: f64) -> anyhow::Result<String> {
    use toml::{Table, Value};
    let mut t: Table = text
        .parse()
        .map_err(|e| anyhow::anyhow!("not a TOML table: {e}"))?;
    let abs = |v: &mut Value| {
        if let Value::String(s) = v {
            let p = Path::new(s.as_str());
            if p.is_relative() {
                *s = base.join(p).display().to_string();
            }
        }
    };
    let table = |t: &mut Table, k: &str| {
        if !t.get(k).is_some_and(Value::is_table) {
            t.insert(k.to_owned(), Value::Table(Table::new()));
        }
    };
    table(&mut t, "cameras");
    if let Some(c) = t.get_mut("cameras").and_then(Value::as_table_mut) {
        if let Some(v) = c.get_mut("rig_file") {
            abs(v);
        }
        if let Some(r) = c
            .get_mut("inline")
            .and_then(Value::as_table_mut)
            .and_then(|i| i.get_mut("rig"))
            .and_then(Value::as_table_mut)
        {
            for k in ["intrinsics_dir", "extrinsics"] {
                if let Some(v) = r.get_mut(k) {
                    abs(v);
                }
            }
        }
        c.insert("fps".into(), Value::Float(fps));
    }
    if let Some(objects) = t.get_mut("object").and_then(Value::as_array_mut) {
        for o in objects {
            if let Some(v) = o.as_table_mut().and_then(|o| o.get_mut("mesh")) {
                abs(v);
            }
        }
    }
    if let Some(h) = t.get_mut("hand").and_then(Value::as_table_mut) {
        for k in ["file", "shape_file"] {
            if let Some(v) = h.get_mut(k) {
                abs(v);
            }
        }
    }
    if let Some(i) = t.get_mut("ingest").and_then(Value::as_table_mut) {
        for k in ["deadline_ms", "absent_after_ms"] {
            if let Some(x) = i.get(k).and_then(as_f64) {
                i.insert(k.into(), Value::Float(x / speed));
            }
        }
    }
    table(&mut t, "logging");
    if let Some(l) = t.get_mut("logging").and_then(Value::as_table_mut) {
        let snapshot = l.get("snapshot_s").and_then(as_f64).unwrap_or(10.0);
        l.insert("snapshot_s".into(), Value::Float(snapshot / speed));
        l.insert("enabled".into(), Value::Boolean(true));
        // One file: 1 EiB, 100 years.
        l.insert("rotate_mb".into(), Value::Integer(1 << 40));
        l.insert("rotate_s".into(), Value::Integer(100 * 365 * 86_400));
        // The folder and file come as --log-dir/--log-file.
        l.remove("dir");
        l.remove("file");
    }
    Ok(toml::to_string(&t)?)
}

/// The daemon's configuration, written to `work/fitd.toml`, and where it came from.
struct DaemonConfig {
    path: PathBuf,
    resolved: Resolved,
    source: String,
    recorded_fps: f64,
}

fn no_config(rec_name: &str) -> anyhow::Error {
    anyhow::anyhow!(
        "{rec_name}: no recorded configuration (no {} metadata record with its toml: recorded by an older dexrig-fitd, or not by dexrig-fitd): give the daemon's configuration with --config FITD.toml",
        rec::CONFIG_METADATA
    )
}

fn daemon_config(
    a: &ReplayArgs,
    probe: &Probe,
    rec_name: &str,
    work: &Path,
) -> anyhow::Result<DaemonConfig> {
    let (text, base, source, name) = match &a.config {
        Some(p) => {
            let text = dexrig_files::read_to_string_capped(
                p,
                dexrig_track::config::MAX_CONFIG_BYTES,
                "--config",
            )?;
            let abs = std::path::absolute(p)?;
            let base = abs
                .parent()
                .map_or_else(|| PathBuf::from("/"), Path::to_path_buf);
            (text, base, p.display().to_string(), p.display().to_string())
        }
        None => {
            let m = probe.config.as_ref().ok_or_else(|| no_config(rec_name))?;
            let text = m.toml.clone().ok_or_else(|| no_config(rec_name))?;
            let base = std::path::absolute(
                m.base_dir
                    .as_deref()
                    .filter(|b| !b.is_empty())
                    .map_or_else(|| PathBuf::from("."), PathBuf::from),
            )?;
            let name = m.config_name(rec_name);
            (text, base, "recording".to_owned(), name)
        }
    };
    let hint = if a.config.is_some() {
        ""
    } else {
        " (give a configuration that loads here with --config)"
    };
    let original = dexrig_track::config::parse(&text, &name, &base)
        .with_context(|| format!("the daemon configuration does not load{hint}"))?;
    let speed_fps = original.fps * a.speed;
    let body = rewrite_config(&text, &base, speed_fps, a.speed)
        .with_context(|| format!("{name}: cannot rewrite for the replay"))?;
    let header = format!(
        "# dexrig replay of {} at {}x: {name}, its relative paths made absolute against {},\n\
         # [cameras] fps {} x {}, the recording on in one file.\n",
        rec_name.replace('\n', " "),
        a.speed,
        base.display().to_string().replace('\n', " "),
        original.fps,
        a.speed
    );
    let path = work.join("fitd.toml");
    let text = format!("{header}{body}");
    std::fs::write(&path, &text).with_context(|| format!("{}: cannot write", path.display()))?;
    let pname = path.display().to_string();
    let resolved = dexrig_track::config::parse(&text, &pname, work).with_context(|| {
        format!("the configuration rewritten for the replay does not load{hint}")
    })?;
    for (o, r) in original.objects.iter().zip(&resolved.objects) {
        if o.mesh_path != r.mesh_path {
            bail!(
                "{pname}: object {}: the mesh resolves to {:?}, the original to {:?}",
                o.name,
                r.mesh_path,
                o.mesh_path
            );
        }
    }
    // The meshes recorded with the configuration (`mesh/<object>` = `<path> sha256:<hex>`).
    if let Some(m) = &probe.config {
        for o in &resolved.objects {
            if let Some(recorded) = m.meshes.get(&o.name) {
                let now = dexrig_track::record::mesh_hash(o);
                if !recorded.ends_with(&now) {
                    eprintln!(
                        "warning: {rec_name}: object {}: the mesh is not the one recorded ({recorded}; now {now})",
                        o.name
                    );
                }
            }
        }
    }
    Ok(DaemonConfig {
        path,
        resolved,
        source,
        recorded_fps: original.fps,
    })
}

/// `text` without ANSI colour sequences (`ESC [ … letter`; dexrig-fitd colours its log).
fn strip_ansi(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut chars = text.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            if chars.next() == Some('[') {
                for d in chars.by_ref() {
                    if d.is_ascii_alphabetic() {
                        break;
                    }
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

/// The last `n` lines of a log file.
fn tail(path: &Path, n: usize) -> String {
    let text = strip_ansi(&std::fs::read_to_string(path).unwrap_or_default());
    let lines: Vec<&str> = text.lines().collect();
    let from = lines.len().saturating_sub(n);
    let mut out = lines[from..].join("\n");
    if out.is_empty() {
        out = format!("(nothing in {})", path.display());
    }
    out
}

/// The frames a capture process reported published when it stopped (`published=N` on its
/// `stopped` line).
pub fn published_in_log(text: &str) -> Option<u64> {
    let line = text
        .lines()
        .rev()
        .find(|l| l.contains("stopped") && l.contains("published="))?;
    let rest = &line[line.find("published=")? + "published=".len()..];
    let digits: String = rest.chars().take_while(char::is_ascii_digit).collect();
    digits.parse().ok()
}

/// A child process and its log.
struct Proc {
    what: String,
    child: Child,
    log: PathBuf,
    status: Option<ExitStatus>,
}

impl Proc {
    fn spawn(what: String, mut cmd: Command, log: PathBuf) -> anyhow::Result<Self> {
        let _ = std::fs::remove_file(&log);
        let file =
            File::create(&log).with_context(|| format!("{}: cannot create", log.display()))?;
        cmd.stdin(Stdio::null()).stdout(Stdio::null()).stderr(file);
        let program = cmd.get_program().to_string_lossy().into_owned();
        let child = cmd
            .spawn()
            .map_err(|e| anyhow::anyhow!("{what}: cannot start {program}: {e}"))?;
        Ok(Self {
            what,
            child,
            log,
            status: None,
        })
    }

    /// Its exit status once it has exited.
    fn poll(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            if let Ok(Some(s)) = self.child.try_wait() {
                self.status = Some(s);
            }
        }
        self.status
    }

    fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    fn tail(&self) -> String {
        tail(&self.log, 40)
    }

    /// SIGTERM, then SIGKILL after `grace`.
    fn stop(&mut self, grace: Duration) -> Option<ExitStatus> {
        if self.poll().is_none() {
            signal(&self.child, rustix::process::Signal::TERM);
            self.status = wait_timeout(&mut self.child, grace);
            if self.status.is_none() {
                let _ = self.child.kill();
                self.status = self.child.wait().ok();
            }
        }
        self.status
    }
}

/// The work folder, removed on drop when `remove`.
struct WorkDir {
    path: PathBuf,
    remove: bool,
}

impl Drop for WorkDir {
    fn drop(&mut self) {
        if self.remove {
            let _ = std::fs::remove_dir_all(&self.path);
        }
    }
}

/// The rig's processes; every one still running is stopped when this is dropped.
#[derive(Default)]
struct Children {
    cameras: Vec<Proc>,
    daemon: Option<Proc>,
}

impl Drop for Children {
    fn drop(&mut self) {
        for c in &mut self.cameras {
            if c.poll().is_none() {
                signal(&c.child, rustix::process::Signal::TERM);
            }
        }
        for c in &mut self.cameras {
            c.stop(Duration::from_secs(5));
        }
        // The daemon last, with time to finalise its recording.
        if let Some(d) = &mut self.daemon {
            d.stop(Duration::from_secs(30));
        }
    }
}

/// SIGINT/SIGTERM, caught by iceoryx2's signal handler, and the rig's pose service.
struct Watch {
    node: Node<ipc::Service>,
    sub: Option<
        iceoryx2::port::subscriber::Subscriber<ipc::Service, dexrig_ipc_schema::PoseMessage, ()>,
    >,
    /// Pose messages received.
    seen: u64,
    last: Option<Instant>,
    /// The longest time between two pose messages.
    max_gap: Duration,
    interrupted: bool,
}

impl Watch {
    /// Installs the handler (the first `wait` does).
    fn new() -> anyhow::Result<Self> {
        // iceoryx2's own notes are not the user's business here; IOX2_LOG_LEVEL still
        // overrides.
        set_log_level_from_env_or(LogLevel::Error);
        let node = dexrig_ipc_schema::create_node(
            "replay: create node",
            SignalHandlingMode::HandleTerminationRequests,
        )?;
        let mut w = Self {
            node,
            sub: None,
            seen: 0,
            last: None,
            max_gap: Duration::ZERO,
            interrupted: false,
        };
        w.pause(Duration::ZERO);
        Ok(w)
    }

    /// Sleeps for `d`; true once SIGINT or SIGTERM was received.
    fn pause(&mut self, d: Duration) -> bool {
        if !self.interrupted {
            self.interrupted = match self.node.wait(d) {
                Ok(()) => false,
                Err(NodeWaitFailure::TerminationRequest) => true,
                // The sleep was cut by some signal: was it one of the two?
                Err(NodeWaitFailure::Interrupt) => matches!(
                    self.node.wait(Duration::ZERO),
                    Err(NodeWaitFailure::TerminationRequest)
                ),
            };
        }
        self.interrupted
    }

    fn subscribe(&mut self, rig: &str) -> anyhow::Result<()> {
        let name = dexrig_ipc_schema::ServiceNames::new(rig).poses();
        let svc = dexrig_ipc_schema::open_pose_service(&self.node, &name)?;
        let sub = svc
            .subscriber_builder()
            .create()
            .map_err(dexrig_ipc_schema::iox(format!(
                "replay: subscribe to {name}"
            )))?;
        self.sub = Some(sub);
        Ok(())
    }

    fn drain(&mut self) -> anyhow::Result<()> {
        let Some(sub) = &self.sub else {
            return Ok(());
        };
        loop {
            match sub.receive() {
                Ok(Some(_)) => {
                    let now = Instant::now();
                    if let Some(l) = self.last {
                        self.max_gap = self.max_gap.max(now - l);
                    }
                    self.last = Some(now);
                    self.seen += 1;
                }
                Ok(None) => return Ok(()),
                Err(e) => bail!("pose watch: receive: {e:?}"),
            }
        }
    }
}

fn safe_name(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

fn progress_bar() -> Option<indicatif::ProgressBar> {
    std::io::stderr().is_terminal().then(|| {
        let b = indicatif::ProgressBar::new(0);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} [{elapsed_precise}] {wide_bar} {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    })
}

/// The error of a replay stopped by SIGINT or SIGTERM before it ran, naming the phase.
fn interrupted_before(what: &str) -> anyhow::Error {
    anyhow::anyhow!("interrupted (SIGINT or SIGTERM) {what}: the rig was stopped")
}

/// The daemon's progress in sets, out of `expected` when that is known.
fn sets_msg(expected: Option<u64>, seen: u64) -> String {
    match expected {
        Some(e) => format!("{seen}/{e} sets fitted"),
        None => format!("{seen} sets fitted"),
    }
}

/// The recording to replay, as one read found it.
struct Recorded {
    /// Its absolute path.
    path: PathBuf,
    /// That path as the messages name it.
    name: String,
    /// What it holds.
    probe: Probe,
    /// The serials with depth, sorted (one capture process each).
    cameras: Vec<String>,
}

/// What the replay runs, decided before any process starts (see [`plan`]).
struct Plan {
    /// The output recording (absolute).
    out: PathBuf,
    /// The daemon's temporary recording beside `out`, renamed over it at the end.
    tmp_out: PathBuf,
    /// Its folder and file name (the daemon's `--log-dir` and `--log-file`).
    out_dir: PathBuf,
    out_file: std::ffi::OsString,
    /// The folder holding `dexrig-capture` and `dexrig-fitd`.
    bin_dir: PathBuf,
    /// The work folder: the daemon's configuration, the summary, the epoch, the logs.
    work: PathBuf,
    /// The work folder is a temporary one (removed after a run that did not fail).
    temp_work: bool,
    /// Removes the work folder when it is dropped, when told to.
    work_guard: WorkDir,
    /// The daemon's configuration.
    cfg: DaemonConfig,
    /// The daemon starts hand and objects from the recorded truth.
    init_truth: bool,
    /// Sets the daemon is done after, when every recorded set has its depth.
    expected: Option<u64>,
    /// The rig id the processes run under.
    rig: String,
    /// The epoch file the capture processes wait on.
    epoch_file: PathBuf,
    /// The daemon's `--summary-json`.
    summary_path: PathBuf,
    /// Recorded seconds: first to last depth frame.
    span_s: f64,
}

/// Probe: the recording, checked and read once ([`probe`]): its cameras, and a warning when
/// it is damaged or cut short.
fn probe_recording(a: &ReplayArgs) -> anyhow::Result<Recorded> {
    let recording = std::path::absolute(&a.recording)?;
    let rec_name = recording.display().to_string();
    if !recording.is_file() {
        bail!("{rec_name}: no such recording");
    }
    let probe = probe(&recording)?;
    let cameras: Vec<String> = probe
        .depth
        .iter()
        .filter(|(_, n)| **n > 0)
        .map(|(s, _)| s.clone())
        .collect();
    if cameras.is_empty() {
        bail!("{rec_name}: no /cam/<serial>/depth messages: nothing to replay (recorded with [logging] depth = false?)");
    }
    if let Some(why) = &probe.truncated {
        eprintln!("warning: {rec_name}: the recording is damaged or cut short ({why}): replaying what was readable");
    }
    Ok(Recorded {
        path: recording,
        name: rec_name,
        probe,
        cameras,
    })
}

/// The output recording (`--out`, or `<recording stem>.replay.mcap` beside the recording)
/// and its temporary file by the output rule.
fn output_file(
    a: &ReplayArgs,
    recording: &Path,
) -> anyhow::Result<(PathBuf, dexrig_files::OutputFile)> {
    let out = match &a.out {
        Some(o) => std::path::absolute(o)?,
        None => {
            let stem = recording
                .file_stem()
                .map_or_else(|| "recording".into(), |s| s.to_string_lossy().into_owned());
            recording.with_file_name(format!("{stem}.replay.mcap"))
        }
    };
    // The output rule, before anything starts: never the recording or --config (also
    // through a link), an existing file only with --force, never a device, FIFO or folder.
    // The daemon records into a temporary file beside --out, renamed over it once the daemon
    // has finalised it.
    let mut inputs: Vec<&Path> = vec![recording];
    if let Some(c) = &a.config {
        inputs.push(c);
    }
    let output = crate::cmd::output(&out, a.force, &inputs)?;
    Ok((out, output))
}

/// The work folder (`--work`, refused when it holds files unless `--force`; else a fresh
/// temporary folder), created; whether it is temporary; and its guard, not yet told to
/// remove it.
fn work_dir(a: &ReplayArgs) -> anyhow::Result<(PathBuf, bool, WorkDir)> {
    let temp_work = a.work.is_none();
    let work = match &a.work {
        Some(w) => std::path::absolute(w)?,
        None => std::env::temp_dir().join(format!("dexrig-replay-{}", std::process::id())),
    };
    if !temp_work && !a.force {
        // Its fitd.toml, summary.json, epoch and logs would be replaced.
        if let Ok(mut entries) = std::fs::read_dir(&work) {
            if entries.next().is_some() {
                bail!(
                    "--work {}: the folder exists and holds files; give --force to reuse it (its fitd.toml, summary.json, epoch and process logs are replaced)",
                    work.display()
                );
            }
        }
    }
    if temp_work {
        let _ = std::fs::remove_dir_all(&work);
    }
    std::fs::create_dir_all(&work)
        .with_context(|| format!("{}: cannot create the work folder", work.display()))?;
    // A temporary work folder goes when this returns, unless the processes' logs in it are
    // evidence of a failure.
    let guard = WorkDir {
        path: work.clone(),
        remove: temp_work,
    };
    Ok((work, temp_work, guard))
}

/// Whether the daemon starts from the recorded truth: `--init`, or as the recording was
/// made; refused without truth to start from.
fn init_from_truth(a: &ReplayArgs, recorded: &Recorded) -> anyhow::Result<bool> {
    let recorded_truth = recorded
        .probe
        .config
        .as_ref()
        .and_then(|m| m.flags.as_deref())
        .is_some_and(|f| dexrig_track::set::PipelineFlags::from_args(f).init_from_truth);
    let init_truth = match a.init.as_str() {
        "truth" => true,
        "none" => false,
        _ => recorded_truth,
    };
    if init_truth && recorded.probe.truth == 0 {
        bail!(
            "{}: no /truth/poses to start from{}; use --init none",
            recorded.name,
            if a.init == "truth" {
                ""
            } else {
                " (the recording was made with --init-from-truth)"
            }
        );
    }
    Ok(init_truth)
}

/// The sets the daemon is done after, when every recorded set has its depth (a note when
/// only every N-th has).
fn expected_sets(recorded: &Recorded) -> Option<u64> {
    let probe = &recorded.probe;
    // The live daemon's `logging.depth_every` (the recorded configuration's, whatever runs now).
    let depth_every = probe.recorded_depth_every();
    if probe.fit_poses > 0 {
        if let Some(n) = depth_every.filter(|n| *n > 1) {
            eprintln!("note: {} holds the depth of every {n}-th set only (logging.depth_every = {n}): those sets are replayed", recorded.name);
        }
    }
    // Every recorded set has its depth: the daemon is done when it has fitted as many.
    if probe.fit_poses > 0 {
        (depth_every == Some(1) && probe.truncated.is_none()).then_some(probe.fit_poses)
    } else {
        (probe.raw_sets > 0 && probe.truncated.is_none()).then_some(probe.raw_sets)
    }
}

/// Plan: the binaries, the work folder, the daemon's configuration (checked against the
/// recorded cameras) and how it starts, and the files of the run, before anything starts.
fn plan(
    a: &ReplayArgs,
    recorded: &Recorded,
    out: PathBuf,
    output: &dexrig_files::OutputFile,
) -> anyhow::Result<Plan> {
    let tmp_out = output.temp_path().to_path_buf();
    let (Some(out_dir), Some(out_file)) = (tmp_out.parent(), tmp_out.file_name()) else {
        bail!("--out {}: not a file path", out.display());
    };
    let (out_dir, out_file) = (out_dir.to_path_buf(), out_file.to_os_string());
    let bin_dir = crate::launch::find_bin_dir()?;
    for b in ["dexrig-capture", "dexrig-fitd"] {
        if !bin_dir.join(b).is_file() {
            bail!(
                "{}: missing; build it with `cargo build --release --workspace --bins`",
                bin_dir.join(b).display()
            );
        }
    }
    let (work, temp_work, work_guard) = work_dir(a)?;
    let cfg = daemon_config(a, &recorded.probe, &recorded.name, &work)?;
    let configured: Vec<&str> = cfg
        .resolved
        .cameras
        .iter()
        .map(|c| c.serial.as_str())
        .collect();
    if let Some(s) = recorded
        .cameras
        .iter()
        .find(|s| !configured.contains(&s.as_str()))
    {
        bail!(
            "{}: camera {s} is recorded, but the configuration ({}) has only {}",
            recorded.name,
            cfg.source,
            configured.join(", ")
        );
    }
    let init_truth = init_from_truth(a, recorded)?;
    let expected = expected_sets(recorded);
    // The daemon creates its recording itself (never over an existing file): the temporary
    // file's name is freed for it.
    let _ = std::fs::remove_file(&tmp_out);
    let rig = format!("replay{}", std::process::id());
    let epoch_file = work.join("epoch");
    let summary_path = work.join("summary.json");
    let _ = std::fs::remove_file(&epoch_file);
    let _ = std::fs::remove_file(&summary_path);
    Ok(Plan {
        out,
        tmp_out,
        out_dir,
        out_file,
        bin_dir,
        work,
        temp_work,
        work_guard,
        cfg,
        init_truth,
        expected,
        rig,
        epoch_file,
        summary_path,
        span_s: recorded.probe.span_s(),
    })
}

/// A replay under way: what it runs and the processes running it. Its fields are dropped
/// in order: the processes stopped first, the work folder removed (when told to) last.
struct Replay<'a> {
    /// The rig's processes; every one still running is stopped when this is dropped.
    kids: Children,
    /// SIGINT/SIGTERM, and the rig's pose service.
    watch: Watch,
    /// The progress bar, on a terminal.
    bar: Option<indicatif::ProgressBar>,
    /// What runs.
    plan: Plan,
    /// The recording.
    rec: Recorded,
    /// The command's arguments.
    a: &'a ReplayArgs,
}

impl Replay<'_> {
    /// Shows `m` on the progress bar, when there is one.
    fn say(&self, m: String) {
        if let Some(b) = &self.bar {
            b.set_message(m);
            b.tick();
        }
    }

    /// Launch, 1: one capture process per camera; each scans the recording, then waits for the
    /// epoch. Returns once every one waits.
    fn start_cameras(&mut self) -> anyhow::Result<()> {
        self.say(format!(
            "{} capture processes scan the recording",
            self.rec.cameras.len()
        ));
        for (i, serial) in self.rec.cameras.iter().enumerate() {
            let mut cmd = Command::new(self.plan.bin_dir.join("dexrig-capture"));
            cmd.args(["--source", "replay", "--recording"])
                .arg(&self.rec.path)
                .args(["--serial", serial, "--rig", &self.plan.rig])
                .args(["--speed", &self.a.speed.to_string()])
                .arg("--epoch-file")
                .arg(&self.plan.epoch_file)
                // The cameras and the daemon stop on their own if this process dies (SIGKILL).
                .args(["--parent-pid", &std::process::id().to_string()]);
            if i == 0 && self.plan.init_truth {
                cmd.arg("--publish-truth");
            }
            let log = self
                .plan
                .work
                .join(format!("capture-{}.log", safe_name(serial)));
            self.kids
                .cameras
                .push(Proc::spawn(format!("camera {serial}"), cmd, log)?);
        }
        let scan_limit = Duration::from_secs(300)
            + Duration::from_secs(
                std::fs::metadata(&self.rec.path).map_or(0, |m| m.len()) / 5_000_000,
            );
        let t = Instant::now();
        loop {
            if self.watch.pause(Duration::ZERO) {
                return Err(interrupted_before("while the capture processes started"));
            }
            let mut ready = 0;
            for c in &mut self.kids.cameras {
                if let Some(s) = c.poll() {
                    bail!(
                        "dexrig-capture, {}, exited at start ({s}):\n{}",
                        c.what,
                        c.tail()
                    );
                }
                if c.log_text().contains("waiting for the epoch") {
                    ready += 1;
                }
            }
            if ready == self.kids.cameras.len() {
                return Ok(());
            }
            if t.elapsed() > scan_limit {
                bail!(
                    "only {ready} of {} capture processes ready after {:.0} s (logs in {})",
                    self.kids.cameras.len(),
                    scan_limit.as_secs_f64(),
                    self.plan.work.display()
                );
            }
            if self.watch.pause(Duration::from_millis(50)) {
                return Err(interrupted_before("while the capture processes started"));
            }
        }
    }

    /// Launch, 2: the daemon, with the replay's configuration and a `--seconds` guard of twice
    /// the replay's length plus five minutes. Returns once it is READY.
    fn start_daemon(&mut self) -> anyhow::Result<()> {
        self.say("starting dexrig-fitd".into());
        let guard_s = 2.0 * self.plan.span_s / self.a.speed + LEAD.as_secs_f64() + 300.0;
        let mut cmd = Command::new(self.plan.bin_dir.join("dexrig-fitd"));
        cmd.arg("--config")
            .arg(&self.plan.cfg.path)
            .args(["--rig", &self.plan.rig])
            .args(["--parent-pid", &std::process::id().to_string()])
            .arg("--log-dir")
            .arg(&self.plan.out_dir)
            .arg("--log-file")
            .arg(&self.plan.out_file)
            .arg("--summary-json")
            .arg(&self.plan.summary_path)
            .args(["--seconds", &format!("{guard_s:.0}")]);
        if self.plan.init_truth {
            cmd.arg("--init-from-truth");
        }
        self.kids.daemon = Some(Proc::spawn(
            "dexrig-fitd".into(),
            cmd,
            self.plan.work.join("fitd.log"),
        )?);
        let t = Instant::now();
        loop {
            if self.watch.pause(Duration::ZERO) {
                return Err(interrupted_before("while dexrig-fitd started"));
            }
            let Some(d) = &mut self.kids.daemon else {
                bail!("no daemon");
            };
            if d.log_text().contains("READY") {
                return Ok(());
            }
            if let Some(s) = d.poll() {
                bail!("dexrig-fitd exited at start ({s}):\n{}", d.tail());
            }
            if t.elapsed() > Duration::from_secs(120) {
                bail!("dexrig-fitd not ready after 120 s:\n{}", d.tail());
            }
            if self.watch.pause(Duration::from_millis(50)) {
                return Err(interrupted_before("while dexrig-fitd started"));
            }
        }
    }

    /// Launch: the capture processes ([`Replay::start_cameras`]), then the daemon
    /// ([`Replay::start_daemon`]), then the epoch (slot 0, the recording's first frame, a lead
    /// from now, for every camera) written to the epoch file they wait on; returns the epoch
    /// (CLOCK_MONOTONIC ns).
    fn launch(&mut self) -> anyhow::Result<u64> {
        self.start_cameras()?;
        self.start_daemon()?;
        self.watch.subscribe(&self.plan.rig)?;
        let epoch_ns = dexrig_capture::clock::monotonic_ns() + LEAD.as_nanos() as u64;
        let tmp = self.plan.work.join("epoch.tmp");
        std::fs::write(&tmp, format!("{epoch_ns}\n"))
            .and_then(|()| std::fs::rename(&tmp, &self.plan.epoch_file))
            .with_context(|| format!("{}: cannot write", self.plan.epoch_file.display()))?;
        if let Some(b) = &self.bar {
            b.set_length((self.plan.span_s * 1e3).round().max(1.0) as u64);
        }
        Ok(epoch_ns)
    }

    /// Watch, 1: until every capture process has reached the end of its frames (or SIGINT or
    /// SIGTERM came), the progress on the bar; a process that fails ends the replay.
    fn until_captures_end(&mut self, epoch_ns: u64) -> anyhow::Result<()> {
        let span_s = self.plan.span_s;
        loop {
            // Fresh before the exits are looked at: a terminal's Ctrl-C reaches the children too.
            if self.watch.pause(Duration::ZERO) {
                break;
            }
            self.watch.drain()?;
            let mut running = 0;
            let mut failure = None;
            for c in &mut self.kids.cameras {
                match c.poll() {
                    None => running += 1,
                    Some(s) if s.success() => {}
                    Some(s) => {
                        failure = Some(anyhow::anyhow!(
                            "dexrig-capture, {}, failed during the replay ({s}):\n{}",
                            c.what,
                            c.tail()
                        ));
                    }
                }
            }
            if let Some(d) = &mut self.kids.daemon {
                if let Some(s) = d.poll() {
                    failure = Some(anyhow::anyhow!(
                        "dexrig-fitd exited during the replay ({s}):\n{}",
                        d.tail()
                    ));
                }
            }
            if let Some(e) = failure {
                if self.watch.pause(Duration::ZERO) {
                    break;
                }
                return Err(e);
            }
            if running == 0 {
                if let Some(b) = &self.bar {
                    b.set_position(b.length().unwrap_or(0));
                }
                break;
            }
            if let Some(b) = &self.bar {
                let now = dexrig_capture::clock::monotonic_ns();
                let t = now.saturating_sub(epoch_ns) as f64 * 1e-9 * self.a.speed;
                b.set_position((t.min(span_s) * 1e3) as u64);
                b.set_message(format!(
                    "{:.1}/{span_s:.1} s replayed, {}",
                    t.min(span_s),
                    sets_msg(self.plan.expected, self.watch.seen)
                ));
            }
            if self.watch.pause(Duration::from_millis(20)) {
                break;
            }
        }
        Ok(())
    }

    /// Watch, 2: the daemon fits what it still holds (the set it is fitting, and the newest one
    /// waiting): until it has been quiet for 4× its longest gap between poses (3–30 s), or 2×
    /// (0.5–30 s) once it has published as many sets as were recorded. Not at once then: a
    /// recorded set whose frames arrive too far apart goes out as two partial sets. Nothing
    /// when interrupted.
    fn until_daemon_quiet(&mut self) -> anyhow::Result<()> {
        if self.watch.interrupted {
            return Ok(());
        }
        let ended = Instant::now();
        loop {
            self.watch.drain()?;
            let quiet = if self.watch.seen == 0 {
                Duration::from_secs(30)
            } else if self.plan.expected.is_some_and(|e| self.watch.seen >= e) {
                (self.watch.max_gap * 2).clamp(Duration::from_millis(500), Duration::from_secs(30))
            } else {
                (self.watch.max_gap * 4).clamp(Duration::from_secs(3), Duration::from_secs(30))
            };
            let since = self.watch.last.map_or(ended, |l| l.max(ended));
            if since.elapsed() >= quiet {
                break;
            }
            if self.watch.pause(Duration::ZERO) {
                break;
            }
            if let Some(d) = &mut self.kids.daemon {
                if let Some(s) = d.poll() {
                    bail!(
                        "dexrig-fitd exited before it was stopped ({s}):\n{}",
                        d.tail()
                    );
                }
            }
            self.say(format!(
                "dexrig-fitd finishing: {}",
                sets_msg(self.plan.expected, self.watch.seen)
            ));
            if self.watch.pause(Duration::from_millis(20)) {
                break;
            }
        }
        Ok(())
    }

    /// Stop: the cameras (when interrupted), then the daemon with SIGTERM, which finalises the
    /// output and writes its summary; returns the summary, once the daemon's recording is
    /// there and synced.
    fn stop(&mut self) -> anyhow::Result<Summary> {
        self.say("stopping dexrig-fitd".into());
        for c in &mut self.kids.cameras {
            c.stop(Duration::from_secs(10));
        }
        let Some(d) = &mut self.kids.daemon else {
            bail!("no daemon");
        };
        let status = if d.poll().is_some() {
            d.status
        } else {
            signal(&d.child, rustix::process::Signal::TERM);
            d.status = wait_timeout(&mut d.child, Duration::from_secs(120));
            d.status
        };
        match status {
            Some(s) if s.success() => {}
            Some(s) => bail!("dexrig-fitd failed ({s}):\n{}", d.tail()),
            None => bail!(
                "dexrig-fitd did not stop within 120 s of SIGTERM:\n{}",
                d.tail()
            ),
        }
        self.watch.drain()?;
        let summary_path = &self.plan.summary_path;
        let text = std::fs::read_to_string(summary_path).with_context(|| {
            format!(
                "{}: dexrig-fitd wrote no summary:\n{}",
                summary_path.display(),
                d.tail()
            )
        })?;
        let daemon: Summary = serde_json::from_str(&text)
            .with_context(|| format!("{}: not a dexrig-fitd summary", summary_path.display()))?;
        // Finalised by the daemon (also when interrupted): renamed over --out.
        let tmp_out = &self.plan.tmp_out;
        if !tmp_out.is_file() {
            bail!(
                "{}: dexrig-fitd wrote no recording ({} missing):\n{}",
                self.plan.out.display(),
                tmp_out.display(),
                d.tail()
            );
        }
        if let Ok(f) = File::open(tmp_out) {
            f.sync_all().with_context(|| {
                format!("{}: cannot write the recording", self.plan.out.display())
            })?;
        }
        Ok(daemon)
    }

    /// The daemon's summary made to name `--out` rather than its temporary file (a warning when
    /// it wrote more than one file), and each camera's frames recorded and published.
    fn account(&self, daemon: &mut Summary) -> BTreeMap<String, CameraReplay> {
        crate::launch::rename_recording(
            daemon,
            &self.plan.tmp_out.display().to_string(),
            &self.plan.out.display().to_string(),
        );
        if daemon.mcap_paths.len() > 1 {
            eprintln!(
                "warning: dexrig-fitd wrote {} files: {}",
                daemon.mcap_paths.len(),
                daemon.mcap_paths.join(", ")
            );
        }
        self.rec
            .cameras
            .iter()
            .zip(&self.kids.cameras)
            .map(|(s, c)| {
                (
                    s.clone(),
                    CameraReplay {
                        recorded: self.rec.probe.depth.get(s).copied().unwrap_or(0),
                        published: published_in_log(&c.log_text()),
                    },
                )
            })
            .collect()
    }

    /// Evaluate: the output scored against the recorded truth (`dexrig eval`, on a thread, so
    /// SIGINT and SIGTERM are still seen); nothing without truth, with `--no-eval` or when
    /// interrupted. The report, or why it failed.
    fn evaluate(&mut self) -> (Option<EvalReport>, Option<String>) {
        let (mut eval, mut eval_error) = (None, None);
        if self.rec.probe.truth > 0 && !self.a.no_eval && !self.watch.interrupted {
            self.say("dexrig eval".into());
            let args = EvalArgs {
                recording: self.plan.out.clone(),
                truth: Some(self.rec.path.clone()),
                json: false,
                plot: None,
                force: false,
                no_vsd: true,
                models_info: None,
            };
            let h =
                std::thread::spawn(move || crate::eval::run(&args).map_err(|e| format!("{e:#}")));
            loop {
                if h.is_finished() {
                    match h.join() {
                        Ok(Ok(r)) => eval = Some(r),
                        Ok(Err(e)) => eval_error = Some(e),
                        Err(_) => eval_error = Some("dexrig eval panicked".into()),
                    }
                    break;
                }
                if self.watch.pause(Duration::from_millis(50)) {
                    eval_error = Some("interrupted".into());
                    break;
                }
            }
        }
        (eval, eval_error)
    }
}

/// Runs the replay (see the module docs): probe the recording, plan the run, launch the
/// processes, watch them to the end of the recording and stop them, evaluate the output.
///
/// # Errors
/// A bad speed; a recording that cannot be read, has no depth or no configuration (and no
/// `--config`); a configuration that does not load; missing binaries; a process that fails
/// to start, or fails or exits during the replay (its log quoted); a daemon that does not
/// stop or writes no summary.
pub fn run(a: &ReplayArgs) -> anyhow::Result<ReplaySummary> {
    let t0 = Instant::now();
    {
        // The capture processes' range (dexrig-capture --speed).
        use dexrig_capture::replay::{MAX_SPEED, MIN_SPEED};
        if !(MIN_SPEED..=MAX_SPEED).contains(&a.speed) {
            bail!(
                "--speed {}: use a factor from {MIN_SPEED} to {MAX_SPEED}",
                a.speed
            );
        }
    }
    let rec = probe_recording(a)?;
    let (out, output) = output_file(a, &rec.path)?;
    let plan = plan(a, &rec, out, &output)?;
    let bar = progress_bar();
    let watch = Watch::new()?;
    let mut r = Replay {
        kids: Children::default(),
        watch,
        bar,
        plan,
        rec,
        a,
    };

    r.plan.work_guard.remove = false;
    let epoch_ns = r.launch()?;
    r.until_captures_end(epoch_ns)?;
    r.until_daemon_quiet()?;
    let mut daemon = r.stop()?;
    output.commit()?;
    let camera_frames = r.account(&mut daemon);
    let (eval, eval_error) = r.evaluate();
    if let Some(b) = &r.bar {
        b.finish_and_clear();
    }
    if let Some(e) = &eval_error {
        eprintln!("warning: dexrig eval of {}: {e}", r.plan.out.display());
    }
    let Replay {
        kids,
        watch,
        mut plan,
        rec,
        ..
    } = r;
    drop(kids);
    plan.work_guard.remove = plan.temp_work;
    Ok(ReplaySummary {
        recording: rec.name,
        out: plan.out.display().to_string(),
        cameras: rec.cameras,
        camera_frames,
        config: plan.cfg.source,
        speed: a.speed,
        fps: plan.cfg.recorded_fps * a.speed,
        init: if plan.init_truth { "truth" } else { "none" }.into(),
        rig: plan.rig,
        recorded_sets: rec.probe.sets(),
        recorded_seconds: plan.span_s,
        recording_truncated: rec.probe.truncated.is_some(),
        sets_fitted: daemon.frames,
        sets_dropped: daemon.framesets_dropped,
        sets_partial: daemon.framesets_partial,
        frames_received: daemon.frames_received,
        frames_stale: daemon.frames_stale,
        latency_ms: daemon.e2e_ms,
        poses_seen: watch.seen,
        seconds: t0.elapsed().as_secs_f64(),
        interrupted: watch.interrupted,
        daemon,
        eval,
        eval_error,
    })
}

/// The summary for a person (and the evaluation, when there is one).
pub fn print(s: &ReplaySummary) {
    println!(
        "dexrig replay: {} ({} cameras: {}) at {}x ({} fps) into {}{}",
        s.recording,
        s.cameras.len(),
        s.cameras.join(", "),
        s.speed,
        s.fps,
        s.out,
        if s.interrupted {
            " — interrupted, stopped early"
        } else {
            ""
        }
    );
    println!(
        "  {} of {} recorded sets fitted, {} dropped (tracker busy), {} partial; {} frames received, {} stale; latency p50 {:.1} ms p99 {:.1} ms; {:.1} s",
        s.sets_fitted,
        s.recorded_sets,
        s.sets_dropped,
        s.sets_partial,
        s.frames_received,
        s.frames_stale,
        s.latency_ms.p50,
        s.latency_ms.p99,
        s.seconds
    );
    for (serial, c) in &s.camera_frames {
        println!(
            "  {serial}: {} of {} recorded frames published",
            c.published.map_or_else(|| "?".into(), |n| n.to_string()),
            c.recorded
        );
    }
    println!("  started from {}; configuration: {}", s.init, s.config);
    if let Some(e) = &s.eval {
        crate::eval::print(e);
    } else if let Some(e) = &s.eval_error {
        println!("  dexrig eval failed: {e}");
    }
}

/// Runs `dexrig replay`: the summary, as JSON with `--json`; exit status 130 when
/// interrupted, 1 when the evaluation failed (see the module docs).
///
/// # Errors
/// As [`run`].
pub fn command(a: ReplayArgs) -> anyhow::Result<std::process::ExitCode> {
    let s = run(&a)?;
    crate::cmd::report(&s, a.json, print)?;
    if s.interrupted {
        return Ok(std::process::ExitCode::from(130));
    }
    if let Some(e) = &s.eval_error {
        eprintln!(
            "error: dexrig replay: the evaluation of {} failed: {e}",
            s.out
        );
        return Ok(std::process::ExitCode::from(1));
    }
    Ok(std::process::ExitCode::SUCCESS)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn relative_paths_become_absolute_and_the_rate_follows_the_speed() {
        let text = "[cameras]\nrig_file = \"rig.toml\"\n\n[ingest]\ndeadline_ms = 20\n\n\
                    [[object]]\nname = \"a\"\nmesh = \"meshes/a.obj\"\n\n[[object]]\nname = \"b\"\nmesh = \"/abs/b.obj\"\n\n\
                    [hand]\nmodel = \"gltf\"\nfile = \"hand.glb\"\nshape_file = \"/s.json\"\n\n\
                    [logging]\ndir = \"rec\"\nenabled = false\nrotate_mb = 10\n";
        let out = rewrite_config(text, Path::new("/cfg"), 60.0, 2.0).unwrap_or_default();
        let t: toml::Table = out.parse().unwrap_or_default();
        let s = |a: &str, b: &str| t[a][b].as_str().map(str::to_owned);
        assert_eq!(s("cameras", "rig_file").as_deref(), Some("/cfg/rig.toml"));
        assert_eq!(t["cameras"]["fps"].as_float(), Some(60.0));
        assert_eq!(t["ingest"]["deadline_ms"].as_float(), Some(10.0));
        let objects = t["object"].as_array().cloned().unwrap_or_default();
        assert_eq!(objects[0]["mesh"].as_str(), Some("/cfg/meshes/a.obj"));
        assert_eq!(objects[1]["mesh"].as_str(), Some("/abs/b.obj"));
        assert_eq!(s("hand", "file").as_deref(), Some("/cfg/hand.glb"));
        assert_eq!(s("hand", "shape_file").as_deref(), Some("/s.json"));
        assert_eq!(t["logging"]["enabled"].as_bool(), Some(true));
        assert_eq!(t["logging"]["snapshot_s"].as_float(), Some(5.0));
        assert!(t["logging"]["rotate_mb"].as_integer() > Some(1 << 30));
        assert!(t["logging"].get("dir").is_none());
    }

    #[test]
    fn inline_rig_paths_too_and_missing_sections_are_made() {
        let text = "[cameras.inline.rig]\nintrinsics_dir = \"calib/intrinsics\"\nextrinsics = \"/x/extr.yml\"\n";
        let out = rewrite_config(text, Path::new("/b"), 30.0, 1.0).unwrap_or_default();
        let t: toml::Table = out.parse().unwrap_or_default();
        let r = &t["cameras"]["inline"]["rig"];
        assert_eq!(r["intrinsics_dir"].as_str(), Some("/b/calib/intrinsics"));
        assert_eq!(r["extrinsics"].as_str(), Some("/x/extr.yml"));
        assert_eq!(t["logging"]["enabled"].as_bool(), Some(true));
        assert!(rewrite_config("[cameras", Path::new("/"), 30.0, 1.0).is_err());
    }

    #[test]
    fn log_tails_lose_their_colours() {
        assert_eq!(
            strip_ansi("\u{1b}[2m2026\u{1b}[0m \u{1b}[32m INFO\u{1b}[0m READY"),
            "2026  INFO READY"
        );
    }

    #[test]
    fn published_frames_from_the_stop_line() {
        let log = "2025 INFO dexrig_capture: publishing camera=sim00\n\
                   2025 INFO dexrig_capture: stopped camera=sim00 published=127 late=0 dropped=0 lost=3\n";
        assert_eq!(published_in_log(log), Some(127));
        assert_eq!(published_in_log("nothing here"), None);
    }
}
