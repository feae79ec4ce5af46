#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Hostile input to the dataset commands, as real processes: `dexrig import-dexycb`, `fit`,
//! `eval`, `export`, `recover`, `replay`, `inspect` and `dexrig-fitd --config`.
//!
//! Every case runs one process in a folder of its own and checks:
//! - no panic: not exit 101, not killed by a signal (SIGABRT 134 included), no `panicked at`;
//! - an end within [`BOUND`] (a hang detector that kills the process group and fails, not a
//!   timing assertion);
//! - a refusal is a non-zero exit (2 for `dexrig`: the README's exit codes) whose error names
//!   the file, in Display text (no `Os {`, `Error {`, or any `Name { field:` Debug dump);
//! - the case folder afterwards is byte for byte what it was: every input and every existing
//!   output unchanged, every device node (a `mknod` copy of /dev/null) and FIFO still there,
//!   no partial or temporary file left (a case that succeeds may change only its own output);
//! - peak RSS of the process (and the children it waited for) at most [`MAX_RSS_KB`]: the
//!   runner (`python3`) reads `getrusage(RUSAGE_CHILDREN)`. It also kills a process whose
//!   RSS passes 1.5 GiB (so an unbounded read cannot take the machine) and runs it under a
//!   6 GiB address-space limit (an allocation far beyond the file then aborts: a failure).
//!
//! The fixtures are made once per test binary with the project's own tools: a DexYCB-layout
//! sequence (2 serials × 5 frames of 64×48, a 6 cm box as the object, `pose.npz` and
//! `labels_*.npz`), `dexrig import-dexycb` of it (raw.mcap), `dexrig fit` of that (fit.mcap),
//! a daemon configuration naming the same calibration, and the committed WebXR skeleton glTF
//! (`fit/tests/corpus/gltf/`). No data folder is needed.
//!
//! Each case prints one line (`CASE name | exit | wall | MAXRSS | result | command`); every
//! group runs all its cases and then fails listing each case that did not hold, with what the
//! process did.
//!
//! Needs `dexrig-fitd` and `dexrig-capture` beside `dexrig`:
//! `cargo build --release --locked --bins`.

use std::collections::BTreeMap;
use std::ffi::OsString;
use std::fmt::Write as _;
use std::io::Read as _;
use std::os::unix::fs::{FileTypeExt, MetadataExt};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use npyz::WriterBuilder;

const DEXRIG: &str = env!("CARGO_BIN_EXE_dexrig");

/// Hang detector of one case: the process group is killed after this and the case fails.
const BOUND: Duration = Duration::from_secs(60);
/// Hang detector of a case that starts the rig's processes (`replay`, the daemon).
const BOUND_RIG: Duration = Duration::from_secs(120);
/// Hang detector of a case whose input or output is a FIFO nothing else opens (it must be
/// refused without blocking, before any work).
const BOUND_FIFO: Duration = Duration::from_secs(30);
/// Peak RSS allowed per case (KiB): 1 GiB.
const MAX_RSS_KB: u64 = 1 << 20;
/// The runner kills a process whose RSS passes this (KiB): 1.5 GiB.
const KILL_RSS_KB: u64 = 3 << 19;
/// Address-space limit of every case (bytes): 6 GiB.
const LIMIT_AS: u64 = 6 << 30;

/// Serials of the fixture sequence (two of DexYCB's).
const SA: &str = "836212060125";
const SB: &str = "840412060917";
const W: u32 = 64;
const H: u32 = 48;
/// Frames of the fixture sequence.
const FRAMES: u32 = 5;
/// The object's DexYCB id (1: 002_master_chef_can) and its folder name.
const YCB_ID: u32 = 1;
const YCB_NAME: &str = "002_master_chef_can";
const EXT_NAME: &str = "20200702_151821";

// ---------------------------------------------------------------------------------------
// The runner: one process, measured.

/// Runs argv[5:] with stdin closed, under RLIMIT_AS, in a process group of its own; kills
/// the group on timeout or when the child's RSS passes the kill limit; prints one marker line
/// on stderr with what happened and the peak RSS of the children (KiB).
const RUNNER: &str = r#"
import os, resource, signal, subprocess, sys, time
limit_as, timeout, kill_kb = int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
cmd = sys.argv[4:]
def pre():
    os.setsid()
    resource.setrlimit(resource.RLIMIT_AS, (limit_as, limit_as))
t0 = time.monotonic()
p = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, preexec_fn=pre)
status, peak = "exit", 0
while True:
    try:
        rc = p.wait(timeout=0.02)
        break
    except subprocess.TimeoutExpired:
        pass
    try:
        with open("/proc/%d/status" % p.pid) as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    peak = max(peak, int(line.split()[1]))
    except OSError:
        pass
    over = peak > kill_kb
    if over or time.monotonic() - t0 > timeout:
        status = "rss" if over else "timeout"
        try:
            os.killpg(p.pid, signal.SIGKILL)
        except OSError:
            pass
        rc = p.wait()
        break
wall = time.monotonic() - t0
maxrss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
sys.stderr.write("\n@@HOSTILE status=%s rc=%d wall=%.3f maxrss_kb=%d\n" % (status, rc, wall, max(maxrss, peak)))
sys.exit(0)
"#;

/// What one process did.
#[derive(Debug, Clone)]
struct Outcome {
    /// `exit`, `timeout` (killed by the hang detector) or `rss` (killed over the RSS limit).
    status: String,
    /// Exit code, or minus the signal that ended it.
    rc: i32,
    wall: f64,
    maxrss_kb: u64,
    /// The process's stderr (the runner's marker line removed).
    stderr: String,
}

impl Outcome {
    fn exit_text(&self) -> String {
        match self.status.as_str() {
            "timeout" => format!("HUNG (killed after {} s)", self.wall.round()),
            "rss" => format!("KILLED over {} MiB RSS", KILL_RSS_KB >> 10),
            _ if self.rc < 0 => format!("signal {}", -self.rc),
            _ => format!("exit {}", self.rc),
        }
    }
}

fn run_measured(prog: &Path, args: &[OsString], bound: Duration) -> Outcome {
    let mut child = Command::new("python3")
        .arg("-c")
        .arg(RUNNER)
        .arg(LIMIT_AS.to_string())
        .arg(bound.as_secs_f64().to_string())
        .arg(KILL_RSS_KB.to_string())
        .arg(prog)
        .args(args)
        .env("NO_COLOR", "1")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3 runs the cases (it measures their peak RSS)");
    let mut pipe = child.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut b = Vec::new();
        let _ = pipe.read_to_end(&mut b);
        b
    });
    // The runner has its own hang detector; this one is for the runner.
    let t = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        if t.elapsed() > bound + Duration::from_secs(60) {
            let _ = child.kill();
            let _ = child.wait();
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let bytes = reader.join().unwrap();
    let text = String::from_utf8_lossy(&bytes).into_owned();
    let (stderr, marker) = match text.rfind("\n@@HOSTILE ") {
        Some(i) => (text[..i].to_owned(), text[i + 1..].trim().to_owned()),
        None => (text.clone(), String::new()),
    };
    let field = |k: &str| {
        marker
            .split_whitespace()
            .find_map(|kv| kv.strip_prefix(&format!("{k}=")).map(str::to_owned))
    };
    Outcome {
        status: field("status").unwrap_or_else(|| "runner-lost".into()),
        rc: field("rc").and_then(|v| v.parse().ok()).unwrap_or(-9),
        wall: field("wall").and_then(|v| v.parse().ok()).unwrap_or(0.0),
        maxrss_kb: field("maxrss_kb").and_then(|v| v.parse().ok()).unwrap_or(0),
        stderr,
    }
}

// ---------------------------------------------------------------------------------------
// Folder snapshots: every entry, by kind; regular files by their bytes.

#[derive(Debug, Clone, PartialEq, Eq)]
enum Entry {
    File(Vec<u8>),
    Dir,
    Symlink(PathBuf),
    Fifo,
    Char(u64),
    Block(u64),
    Socket,
}

impl Entry {
    fn kind(&self) -> String {
        match self {
            Entry::File(b) => format!("a regular file of {} bytes", b.len()),
            Entry::Dir => "a directory".into(),
            Entry::Symlink(t) => format!("a symlink to {}", t.display()),
            Entry::Fifo => "a FIFO".into(),
            Entry::Char(r) => format!("a char device {}:{}", r >> 8, r & 0xff),
            Entry::Block(_) => "a block device".into(),
            Entry::Socket => "a socket".into(),
        }
    }
}

fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Entry> {
    fn walk(root: &Path, dir: &Path, out: &mut BTreeMap<PathBuf, Entry>) {
        let Ok(rd) = std::fs::read_dir(dir) else {
            return;
        };
        for e in rd.flatten() {
            let p = e.path();
            let rel = p.strip_prefix(root).unwrap().to_path_buf();
            let Ok(m) = std::fs::symlink_metadata(&p) else {
                continue;
            };
            let ft = m.file_type();
            let entry = if ft.is_symlink() {
                Entry::Symlink(std::fs::read_link(&p).unwrap_or_default())
            } else if ft.is_dir() {
                walk(root, &p, out);
                Entry::Dir
            } else if ft.is_fifo() {
                Entry::Fifo
            } else if ft.is_char_device() {
                Entry::Char(m.rdev())
            } else if ft.is_block_device() {
                Entry::Block(m.rdev())
            } else if ft.is_socket() {
                Entry::Socket
            } else {
                Entry::File(std::fs::read(&p).unwrap_or_default())
            };
            out.insert(rel, entry);
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, dir, &mut out);
    out
}

/// How `after` differs from `before`, ignoring the paths in `allowed` (relative).
fn differences(
    before: &BTreeMap<PathBuf, Entry>,
    after: &BTreeMap<PathBuf, Entry>,
    allowed: &[PathBuf],
) -> Vec<String> {
    let mut d = Vec::new();
    for (p, e) in before {
        if allowed.contains(p) {
            continue;
        }
        match after.get(p) {
            None => d.push(format!("{} ({}) was removed", p.display(), e.kind())),
            Some(a) if a != e => d.push(format!(
                "{} changed: {} before, {} after",
                p.display(),
                e.kind(),
                a.kind()
            )),
            Some(_) => {}
        }
    }
    for (p, e) in after {
        if !before.contains_key(p) && !allowed.contains(p) {
            d.push(format!("{} ({}) was left behind", p.display(), e.kind()));
        }
    }
    d
}

// ---------------------------------------------------------------------------------------
// Cases.

/// What a case must do.
#[derive(Debug, Clone)]
enum Expect {
    /// A non-zero exit; the error names the file (any of `names`), and each group of
    /// `also` is matched by one of its strings; the folder is unchanged.
    Refused,
    /// Exit 0; only the `outputs` change (and each of them does), nothing else is left.
    Succeeds,
    /// A documented bounded behaviour: exit 0 (only `outputs` may change or appear), or a
    /// refusal as above.
    Either,
}

struct Case {
    name: String,
    prog: PathBuf,
    args: Vec<OsString>,
    /// The case's folder (snapshotted before and after).
    dir: PathBuf,
    expect: Expect,
    /// For a refusal: the error must contain one of these (the file, as given or resolved).
    names: Vec<String>,
    /// For a refusal: each inner list must have one of its strings in the error too.
    also: Vec<Vec<String>>,
    /// Paths (relative to `dir`) a successful run may write.
    outputs: Vec<PathBuf>,
    bound: Duration,
    /// Paths (relative to `dir`) that must still be char devices afterwards.
    devices: Vec<PathBuf>,
}

static CASE_N: AtomicUsize = AtomicUsize::new(0);

/// This binary's folder in the temp dir (folders of earlier runs whose process is gone are
/// removed the first time). A failing case's folder is kept there for a look.
fn work_root() -> PathBuf {
    static CLEANED: OnceLock<()> = OnceLock::new();
    CLEANED.get_or_init(|| {
        let Ok(rd) = std::fs::read_dir(std::env::temp_dir()) else {
            return;
        };
        for e in rd.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            let Some(pid) = name.strip_prefix("dexrig-hostile-datasets-") else {
                continue;
            };
            if pid.parse::<u32>().is_ok() && !Path::new("/proc").join(pid).exists() {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
    });
    let r = std::env::temp_dir().join(format!("dexrig-hostile-datasets-{}", std::process::id()));
    std::fs::create_dir_all(&r).unwrap();
    std::fs::canonicalize(&r).unwrap()
}

/// A fresh folder for one case.
fn case_dir(name: &str) -> PathBuf {
    let n = CASE_N.fetch_add(1, Ordering::Relaxed);
    let safe: String = name
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .take(60)
        .collect();
    let d = work_root().join("cases").join(format!("{n:03}-{safe}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

impl Case {
    fn new(name: &str, prog: &Path, dir: &Path, expect: Expect) -> Self {
        Self {
            name: name.to_owned(),
            prog: prog.to_path_buf(),
            args: Vec::new(),
            dir: dir.to_path_buf(),
            expect,
            names: Vec::new(),
            also: Vec::new(),
            outputs: Vec::new(),
            bound: BOUND,
            devices: Vec::new(),
        }
    }
    fn args<I, A>(mut self, a: I) -> Self
    where
        I: IntoIterator<Item = A>,
        A: Into<OsString>,
    {
        self.args.extend(a.into_iter().map(Into::into));
        self
    }
    /// The error must name `p` (as given, or its canonical form).
    fn names(mut self, p: &Path) -> Self {
        self.names.push(s(p));
        if let Ok(c) = std::fs::canonicalize(p) {
            if c != p {
                self.names.push(s(&c));
            }
        }
        self
    }
    fn also(mut self, any_of: &[&str]) -> Self {
        self.also
            .push(any_of.iter().map(|x| (*x).to_owned()).collect());
        self
    }
    fn output(mut self, rel: &str) -> Self {
        self.outputs.push(PathBuf::from(rel));
        self
    }
    fn bound(mut self, b: Duration) -> Self {
        self.bound = b;
        self
    }
    fn device(mut self, rel: &str) -> Self {
        self.devices.push(PathBuf::from(rel));
        self
    }
    fn command_line(&self) -> String {
        let prog = self
            .prog
            .file_name()
            .map_or_else(String::new, |f| f.to_string_lossy().into_owned());
        let mut t = prog;
        for a in &self.args {
            let a = a.to_string_lossy();
            let a = a.replace(&s(&self.dir), "$CASE");
            let a = a.replace(&s(&fixture().root), "$FIX");
            t.push(' ');
            t.push_str(&a);
        }
        t
    }
}

/// Debug dumps that must not be an error's text.
const DEBUG_DUMPS: [&str; 5] = ["Os {", "Error {", "Custom {", "{ kind:", "{ code:"];

/// The first `Name { field: ` in `text` (a struct's Debug form), if any.
fn struct_debug(text: &str) -> Option<String> {
    let b = text.as_bytes();
    let mut from = 0;
    while let Some(i) = text[from..].find(" { ").map(|i| i + from) {
        from = i + 3;
        let name_start = text[..i]
            .rfind(|c: char| !c.is_ascii_alphanumeric() && c != '_')
            .map_or(0, |j| j + 1);
        let name = &text[name_start..i];
        let rest = &text[i + 3..];
        let field_len = rest
            .find(|c: char| !(c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_'))
            .unwrap_or(0);
        let capital = name.chars().next().is_some_and(|c| c.is_ascii_uppercase());
        if capital && field_len > 0 && b.get(i + 3 + field_len) == Some(&b':') {
            let end = (i + 3 + field_len + 1).min(text.len());
            return Some(text[name_start..end].to_owned());
        }
    }
    None
}

/// Runs `case` and returns why it failed (empty: it held). Prints its line.
fn check(case: &Case) -> Vec<String> {
    let before = snapshot(&case.dir);
    let bound = if before.values().any(|e| *e == Entry::Fifo) {
        case.bound.min(BOUND_FIFO)
    } else {
        case.bound
    };
    let out = run_measured(&case.prog, &case.args, bound);
    let after = snapshot(&case.dir);
    let mut why = Vec::new();
    let err = &out.stderr;
    match out.status.as_str() {
        "timeout" => why.push(format!(
            "did not end within {} s (hang detector)",
            bound.as_secs()
        )),
        "rss" => why.push(format!(
            "killed: RSS passed {} MiB (unbounded allocation)",
            KILL_RSS_KB >> 10
        )),
        "exit" => {}
        other => why.push(format!("the runner lost the process ({other})")),
    }
    if out.status == "exit" && out.rc < 0 {
        why.push(format!("killed by signal {}", -out.rc));
    }
    if out.rc == 101 || out.rc == 134 {
        why.push(format!("exit {} (a panic or an abort)", out.rc));
    }
    if err.contains("panicked at") {
        why.push("\"panicked at\" in stderr".into());
    }
    if err.contains("memory allocation of") {
        why.push("an allocation failed (far beyond what the file holds)".into());
    }
    if out.maxrss_kb > MAX_RSS_KB {
        why.push(format!(
            "peak RSS {} MiB, over {} MiB",
            out.maxrss_kb >> 10,
            MAX_RSS_KB >> 10
        ));
    }
    let ended = out.status == "exit" && out.rc >= 0;
    let refused_ok = |why: &mut Vec<String>| {
        if !case.names.is_empty() && !case.names.iter().any(|n| err.contains(n.as_str())) {
            why.push(format!(
                "the error does not name {}",
                case.names.join(" or ")
            ));
        }
        for group in &case.also {
            if !group.iter().any(|g| err.contains(g.as_str())) {
                why.push(format!("the error does not say {}", group.join(" or ")));
            }
        }
        if let Some(d) = DEBUG_DUMPS.iter().find(|d| err.contains(**d)) {
            why.push(format!("the error is a Debug dump ({d:?})"));
        } else if let Some(d) = struct_debug(err) {
            why.push(format!("the error holds a Debug dump ({d:?})"));
        }
        if err.trim().is_empty() {
            why.push("no error message at all".into());
        }
    };
    // README "Exit codes": 0 done; 1 done but incomplete (replay: its eval of the output
    // failed, the output kept); 2 an error, nothing written. The daemon: any non-zero.
    let prog = case
        .prog
        .file_name()
        .map_or_else(String::new, |f| f.to_string_lossy().into_owned());
    let is_replay = prog == "dexrig" && case.args.first().is_some_and(|a| a == "replay");
    let success = ended && (out.rc == 0 || (is_replay && out.rc == 1));
    if ended && out.rc != 0 && !success && prog == "dexrig" && out.rc != 2 {
        why.push(format!(
            "exit {}: an error is exit 2 (README, Exit codes)",
            out.rc
        ));
    }
    match case.expect {
        Expect::Refused => {
            if success {
                why.push(format!("exit {}: it was expected to refuse", out.rc));
            }
            if ended && !success {
                refused_ok(&mut why);
            }
            why.extend(differences(&before, &after, &[]));
        }
        Expect::Succeeds => {
            if ended && out.rc != 0 {
                why.push(format!("exit {}: it was expected to succeed", out.rc));
            }
            let success = success && out.rc == 0;
            if success {
                for o in &case.outputs {
                    if before.get(o) == after.get(o) {
                        why.push(format!("{} was not written", o.display()));
                    }
                    if !matches!(after.get(o), Some(Entry::File(_))) {
                        why.push(format!("{} is not a regular file afterwards", o.display()));
                    }
                }
                why.extend(differences(&before, &after, &case.outputs));
            } else {
                why.extend(differences(&before, &after, &[]));
            }
        }
        Expect::Either => {
            if success {
                why.extend(differences(&before, &after, &case.outputs));
            } else {
                if ended {
                    refused_ok(&mut why);
                }
                why.extend(differences(&before, &after, &[]));
            }
        }
    }
    for d in &case.devices {
        let p = case.dir.join(d);
        let ok = std::fs::symlink_metadata(&p).is_ok_and(|m| m.file_type().is_char_device());
        if !ok {
            why.push(format!("{} is no longer a char device", d.display()));
        }
    }
    let verdict = if why.is_empty() { "ok" } else { "FAIL" };
    let first_err = err
        .lines()
        .rev()
        .find(|l| l.contains("error") || l.contains("Error"))
        .or_else(|| err.lines().rev().find(|l| !l.trim().is_empty()))
        .unwrap_or("")
        .trim()
        .replace(&s(&case.dir), "$CASE")
        .replace(&s(&fixture().root), "$FIX");
    let first_err: String = first_err.chars().take(220).collect();
    eprintln!(
        "CASE {:<44} | {:<26} | {:>7.2} s | MAXRSS {:>5} MiB | {:<4} | {} | stderr: {}",
        case.name,
        out.exit_text(),
        out.wall,
        out.maxrss_kb >> 10,
        verdict,
        case.command_line(),
        first_err
    );
    if why.is_empty() {
        let _ = std::fs::remove_dir_all(&case.dir);
        // replay's --work folder (kept by replay).
        let root = work_root();
        for a in &case.args {
            let p = Path::new(a);
            let replay_work = p.parent() == Some(root.as_path())
                && p.file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with("replay-work-"));
            if replay_work && p.is_dir() {
                let _ = std::fs::remove_dir_all(p);
            }
        }
        Vec::new()
    } else {
        let tail: String = {
            let t = err.trim();
            let start = t.len().saturating_sub(1500);
            let start = (start..t.len())
                .find(|i| t.is_char_boundary(*i))
                .unwrap_or(0);
            t[start..].to_owned()
        };
        vec![format!(
            "{}: `{}`: {}: {}\n    stderr: {}",
            case.name,
            case.command_line(),
            out.exit_text(),
            why.join("; "),
            tail.replace('\n', "\n    ")
        )]
    }
}

/// Runs every case of a group and fails listing those that did not hold.
fn run_group(group: &str, cases: Vec<Case>) {
    let t = Instant::now();
    let n = cases.len();
    let mut fails = Vec::new();
    for c in &cases {
        fails.extend(check(c));
    }
    eprintln!(
        "GROUP {group}: {} of {n} cases held, {:.1} s",
        n - fails.len(),
        t.elapsed().as_secs_f64()
    );
    assert!(
        fails.is_empty(),
        "{group}: {} of {n} cases failed:\n{}",
        fails.len(),
        fails.join("\n")
    );
}

// ---------------------------------------------------------------------------------------
// Fixtures, made once per test binary with the project's tools.

struct Fixture {
    root: PathBuf,
    /// The DEX_YCB-layout root (calibration/, models/, the subject folder).
    dex: PathBuf,
    /// The sequence folder.
    seq: PathBuf,
    /// `dexrig import-dexycb` of the sequence.
    raw: PathBuf,
    /// `dexrig fit` of raw.mcap.
    fit: PathBuf,
    /// A daemon configuration for the sequence's cameras (paths absolute).
    config_text: String,
    /// The committed WebXR skeleton glTF.
    glb: Vec<u8>,
    /// `mknod` works here.
    mknod: bool,
}

fn write_png16(path: &Path, w: u32, h: u32, v: impl Fn(u32, u32) -> u16) {
    let file = std::fs::File::create(path).unwrap();
    let mut e = png::Encoder::new(std::io::BufWriter::new(file), w, h);
    e.set_color(png::ColorType::Grayscale);
    e.set_depth(png::BitDepth::Sixteen);
    let mut wr = e.write_header().unwrap();
    let mut data = Vec::new();
    for y in 0..h {
        for x in 0..w {
            data.extend_from_slice(&v(x, y).to_be_bytes());
        }
    }
    wr.write_image_data(&data).unwrap();
    wr.finish().unwrap();
}

/// Writes an npz of float64 arrays (name, shape, values).
fn write_npz(path: &Path, arrays: &[(&str, Vec<u64>, Vec<f64>)]) {
    let mut npz = npyz::npz::NpzWriter::create(path).unwrap();
    for (name, shape, data) in arrays {
        let mut w = npz
            .array::<f64>(name, Default::default())
            .unwrap()
            .default_dtype()
            .shape(shape)
            .begin_nd()
            .unwrap();
        w.extend(data.iter().copied()).unwrap();
        w.finish().unwrap();
    }
}

/// A 6 cm cube (OBJ, metres).
fn box_obj() -> String {
    let h = 0.03;
    let mut t = String::from("# 6 cm cube\n");
    for z in [-h, h] {
        for y in [-h, h] {
            for x in [-h, h] {
                writeln!(t, "v {x} {y} {z}").unwrap();
            }
        }
    }
    for f in [
        [1, 3, 4, 2],
        [5, 6, 8, 7],
        [1, 2, 6, 5],
        [3, 7, 8, 4],
        [1, 5, 7, 3],
        [2, 4, 8, 6],
    ] {
        writeln!(t, "f {} {} {}", f[0], f[1], f[2]).unwrap();
        writeln!(t, "f {} {} {}", f[0], f[2], f[3]).unwrap();
    }
    t
}

/// `pose_y` `[F,1,7]`: the box 0.6 m in front of the master camera, turning slowly.
fn pose_y_values() -> Vec<f64> {
    (0..FRAMES)
        .flat_map(|f| {
            let a = 0.05 * f64::from(f);
            [
                0.0,
                0.0,
                (a / 2.0).sin(),
                (a / 2.0).cos(),
                0.01 * f64::from(f),
                0.0,
                0.6,
            ]
        })
        .collect()
}

fn pose_m_values() -> Vec<f64> {
    (0..FRAMES)
        .flat_map(|f| (0..51).map(move |k| 0.001 * f64::from(f) + 0.0001 * k as f64))
        .collect()
}

fn joint3d_values() -> Vec<f64> {
    (0..21)
        .flat_map(|k| [0.01 * k as f64, 0.005 * k as f64, 0.55])
        .collect()
}

const EXTRINSICS: &str = "extrinsics:\n  '836212060125': !!python/tuple [1.0, 0.0, 0.0, 0.1, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]\n  '840412060917': !!python/tuple [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]\n  apriltag: !!python/tuple [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.9]\nmaster: '840412060917'\n";

fn meta_yml() -> String {
    format!(
        "serials:\n- '{SA}'\n- '{SB}'\nnum_frames: {FRAMES}\nycb_ids:\n- {YCB_ID}\nycb_grasp_ind: 0\nmano_sides:\n- right\nmano_calib:\n- 20200709-subject-01\nextrinsics: {EXT_NAME}\npcnn_init:\n- - 0.0\n  - 0.0\n"
    )
}

fn intrinsics_yml(fx: f64) -> String {
    format!("color:\n  fx: {fx}\n  fy: 60.0\n  ppx: 32.0\n  ppy: 24.0\ndepth:\n  fx: 40.0\n  fy: 40.0\n  ppx: 32.0\n  ppy: 24.0\n")
}

/// Writes the DexYCB-layout dataset under `dex`; returns the sequence folder.
fn write_dataset(dex: &Path) -> PathBuf {
    let calib = dex.join("calibration");
    std::fs::create_dir_all(calib.join("intrinsics")).unwrap();
    std::fs::create_dir_all(calib.join(format!("extrinsics_{EXT_NAME}"))).unwrap();
    std::fs::write(
        calib
            .join(format!("extrinsics_{EXT_NAME}"))
            .join("extrinsics.yml"),
        EXTRINSICS,
    )
    .unwrap();
    let models = dex.join("models").join(YCB_NAME);
    std::fs::create_dir_all(&models).unwrap();
    std::fs::write(models.join("textured_simple.obj"), box_obj()).unwrap();
    let seq = dex.join("20200709-subject-01").join("20200709_141754");
    std::fs::create_dir_all(&seq).unwrap();
    std::fs::write(seq.join("meta.yml"), meta_yml()).unwrap();
    for (cam, serial) in [SA, SB].iter().enumerate() {
        std::fs::write(
            calib
                .join("intrinsics")
                .join(format!("{serial}_{W}x{H}.yml")),
            intrinsics_yml(60.0 + cam as f64),
        )
        .unwrap();
        let d = seq.join(serial);
        std::fs::create_dir_all(&d).unwrap();
        for f in 0..FRAMES {
            // A plane at 0.7 m with a 6 cm box 0.6 m away in the middle.
            write_png16(
                &d.join(format!("aligned_depth_to_color_{f:06}.png")),
                W,
                H,
                |x, y| {
                    let cx = 32 + f as i64 + cam as i64 * 3;
                    if (x as i64 - cx).abs() < 4 && (y as i64 - 24).abs() < 4 {
                        600
                    } else {
                        700 + ((x + y) % 3) as u16
                    }
                },
            );
            write_npz(
                &d.join(format!("labels_{f:06}.npz")),
                &[("joint_3d", vec![1, 21, 3], joint3d_values())],
            );
        }
    }
    write_npz(
        &seq.join("pose.npz"),
        &[
            ("pose_y", vec![u64::from(FRAMES), 1, 7], pose_y_values()),
            ("pose_m", vec![u64::from(FRAMES), 1, 51], pose_m_values()),
        ],
    );
    seq
}

/// Copies a folder tree (regular files, folders and symlinks).
fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        let ft = e.file_type().unwrap();
        let dst = to.join(e.file_name());
        if ft.is_dir() {
            copy_tree(&e.path(), &dst);
        } else if ft.is_symlink() {
            std::os::unix::fs::symlink(std::fs::read_link(e.path()).unwrap(), &dst).unwrap();
        } else {
            std::fs::copy(e.path(), &dst).unwrap();
        }
    }
}

fn fitd_bin() -> PathBuf {
    let p = Path::new(DEXRIG).with_file_name("dexrig-fitd");
    assert!(
        p.is_file(),
        "{} is missing: cargo build --release --locked --bins",
        p.display()
    );
    p
}

fn config_for(dex: &Path, work: &Path) -> String {
    let calib = dex.join("calibration");
    format!(
        "[services]\nrig = \"hdsfix\"\n\n[cameras]\nfps = 30.0\n\n[cameras.inline.rig]\nintrinsics_dir = {:?}\nextrinsics = {:?}\nwidth = {W}\nheight = {H}\nfps = 30.0\n\n[[cameras.inline.camera]]\nserial = \"{SA}\"\n\n[[cameras.inline.camera]]\nserial = \"{SB}\"\n\n[[object]]\nname = \"{YCB_NAME}\"\nmesh = {:?}\nunits = \"m\"\nycb_id = {YCB_ID}\n\n[logging]\ndir = {:?}\ndepth = true\ndepth_every = 1\n",
        s(&calib.join("intrinsics")),
        s(&calib.join(format!("extrinsics_{EXT_NAME}")).join("extrinsics.yml")),
        s(&dex.join("models").join(YCB_NAME).join("textured_simple.obj")),
        s(work),
    )
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let t = Instant::now();
        let root = work_root().join("fixture");
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).unwrap();
        let dex = root.join("DEX_YCB");
        let seq = write_dataset(&dex);
        let raw = root.join("raw.mcap");
        let fit = root.join("fit.mcap");
        let dexrig = PathBuf::from(DEXRIG);
        let made = |what: &str, args: Vec<OsString>| {
            let o = run_measured(&dexrig, &args, Duration::from_secs(300));
            assert!(
                o.status == "exit" && o.rc == 0,
                "fixture: {what} failed ({}): {}",
                o.exit_text(),
                o.stderr
            );
            eprintln!(
                "FIXTURE {what}: {:.2} s, MAXRSS {} MiB",
                o.wall,
                o.maxrss_kb >> 10
            );
        };
        made(
            "dexrig import-dexycb",
            vec![
                "import-dexycb".into(),
                seq.clone().into(),
                "--out".into(),
                raw.clone().into(),
                "--width".into(),
                W.to_string().into(),
                "--height".into(),
                H.to_string().into(),
            ],
        );
        made(
            "dexrig fit",
            vec![
                "fit".into(),
                raw.clone().into(),
                "--out".into(),
                fit.clone().into(),
                "--threads".into(),
                "1".into(),
            ],
        );
        let glb = std::fs::read(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../fit/tests/corpus/gltf/webxr_skeleton.glb"),
        )
        .unwrap();
        let probe = root.join("mknod-probe");
        let mknod = Command::new("mknod")
            .arg(&probe)
            .args(["c", "1", "3"])
            .status()
            .is_ok_and(|s| s.success());
        let _ = std::fs::remove_file(&probe);
        if !mknod {
            eprintln!("mknod c 1 3 failed here (not root?): the char-device cases are skipped");
        }
        let config_text = config_for(&dex, &root);
        eprintln!(
            "FIXTURE ready in {:.1} s: raw.mcap {} bytes, fit.mcap {} bytes",
            t.elapsed().as_secs_f64(),
            std::fs::metadata(&raw).unwrap().len(),
            std::fs::metadata(&fit).unwrap().len()
        );
        Fixture {
            root,
            dex,
            seq,
            raw,
            fit,
            config_text,
            glb,
            mknod,
        }
    })
}

/// Top-level records of an MCAP file: (offset, opcode, length of the body).
fn records(bytes: &[u8]) -> Vec<(usize, u8, u64)> {
    let mut out = Vec::new();
    let mut at = 8;
    while at + 9 <= bytes.len() {
        let op = bytes[at];
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap());
        out.push((at, op, len));
        if op == 0x02 {
            break;
        }
        let Some(next) = usize::try_from(len)
            .ok()
            .and_then(|l| (at + 9).checked_add(l))
        else {
            break;
        };
        at = next;
    }
    out
}

/// `bytes` with the u64 at `at` set to `v`.
fn with_u64(bytes: &[u8], at: usize, v: u64) -> Vec<u8> {
    let mut b = bytes.to_vec();
    b[at..at + 8].copy_from_slice(&v.to_le_bytes());
    b
}

/// The (offset, length) of the `n`-th chunk record (opcode 0x06); `usize::MAX`: the last.
fn chunk(bytes: &[u8], n: usize) -> (usize, u64) {
    let c: Vec<(usize, u64)> = records(bytes)
        .into_iter()
        .filter(|r| r.1 == 0x06)
        .map(|r| (r.0, r.2))
        .collect();
    assert!(!c.is_empty(), "the fixture has no chunk");
    c[n.min(c.len() - 1)]
}

/// Seeded random bytes (xorshift).
fn random_bytes(n: usize, seed: u64) -> Vec<u8> {
    let mut x = seed | 1;
    (0..n)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 24) as u8
        })
        .collect()
}

const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// The damaged variants of a recording: (name, bytes, nothing readable in it).
fn damaged(bytes: &[u8]) -> Vec<(&'static str, Vec<u8>, bool)> {
    let (c0, _) = chunk(bytes, 0);
    let (cl, _) = chunk(bytes, usize::MAX);
    // Chunk body: start u64, end u64, uncompressed_size u64, crc u32, compression (u32
    // length + text), records (u64 length + bytes).
    let comp_len = u32::from_le_bytes(bytes[c0 + 9 + 28..c0 + 9 + 32].try_into().unwrap()) as usize;
    let records_len_at = c0 + 9 + 32 + comp_len;
    let footer = records(bytes)
        .into_iter()
        .find(|r| r.1 == 0x02)
        .map(|r| r.0);
    let mut v = vec![
        ("header-length-2^32", with_u64(bytes, 9, 1 << 32), false),
        ("header-length-2^34", with_u64(bytes, 9, 1 << 34), false),
        ("header-length-u64max", with_u64(bytes, 9, u64::MAX), false),
        (
            "chunk0-length-2^32",
            with_u64(bytes, c0 + 1, 1 << 32),
            false,
        ),
        (
            "chunk0-length-2^34",
            with_u64(bytes, c0 + 1, 1 << 34),
            false,
        ),
        (
            "chunk0-uncompressed-2^34",
            with_u64(bytes, c0 + 9 + 16, 1 << 34),
            false,
        ),
        (
            "chunk0-records-length-2^34",
            with_u64(bytes, records_len_at, 1 << 34),
            false,
        ),
        (
            "last-chunk-length-2^34",
            with_u64(bytes, cl + 1, 1 << 34),
            false,
        ),
        ("cut-at-half", bytes[..bytes.len() / 2].to_vec(), false),
        ("cut-in-header", bytes[..17].to_vec(), true),
        ("magic-only", MAGIC.to_vec(), true),
        ("empty", Vec::new(), true),
        ("random-64KiB", random_bytes(64 << 10, 7), true),
        (
            "magic-then-random",
            [&MAGIC[..], &random_bytes(64 << 10, 11)].concat(),
            true,
        ),
    ];
    if let Some(f) = footer {
        // Footer: summary_start u64, summary_offset_start u64, crc u32.
        v.push((
            "footer-summary-start-2^34",
            with_u64(bytes, f + 9, 1 << 34),
            false,
        ));
        v.push((
            "footer-summary-offset-start-u64max",
            with_u64(bytes, f + 17, u64::MAX),
            false,
        ));
    }
    v
}

/// `bytes` rewritten by the mcap crate: every message whose topic `keep` accepts, in file
/// order, and the metadata records; in chunks of `chunk` bytes (lz4), or the writer's
/// default.
fn rewrite(bytes: &[u8], chunk: Option<u64>, keep: impl Fn(&str) -> bool) -> Vec<u8> {
    let mut opts = mcap::WriteOptions::new().compression(Some(mcap::Compression::Lz4));
    if let Some(c) = chunk {
        opts = opts.chunk_size(Some(c));
    }
    let mut w = opts.create(std::io::Cursor::new(Vec::new())).unwrap();
    for r in mcap::read::LinearReader::new(bytes).unwrap().flatten() {
        if let mcap::records::Record::Metadata(meta) = r {
            w.write_metadata(&meta).unwrap();
        }
    }
    let mut chans: BTreeMap<String, u16> = BTreeMap::new();
    for m in mcap::MessageStream::new(bytes).unwrap().flatten() {
        let t = &m.channel.topic;
        if !keep(t) {
            continue;
        }
        let id = match chans.get(t) {
            Some(id) => *id,
            None => {
                let schema = m
                    .channel
                    .schema
                    .as_ref()
                    .map(|sc| w.add_schema(&sc.name, &sc.encoding, &sc.data).unwrap())
                    .unwrap_or(0);
                let id = w
                    .add_channel(schema, t, &m.channel.message_encoding, &BTreeMap::new())
                    .unwrap();
                chans.insert(t.clone(), id);
                id
            }
        };
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: id,
                sequence: m.sequence,
                log_time: m.log_time,
                publish_time: m.publish_time,
            },
            &m.data,
        )
        .unwrap();
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}

/// The damaged variants of a recording in many small chunks: the first, a middle and the
/// last chunk's lengths and sizes, a flipped byte inside a chunk, cuts part way.
fn damaged_chunks(bytes: &[u8]) -> Vec<(&'static str, Vec<u8>, bool)> {
    let n = records(bytes).iter().filter(|r| r.1 == 0x06).count();
    assert!(n >= 4, "the rechunked fixture has {n} chunks");
    let (c0, _) = chunk(bytes, 0);
    let (cm, lm) = chunk(bytes, n / 2);
    let (cl, _) = chunk(bytes, usize::MAX);
    let mut flipped = bytes.to_vec();
    let at = cm + 9 + usize::try_from(lm).unwrap() - 3;
    flipped[at] ^= 0x5a;
    vec![
        (
            "chunked: chunk0-length-2^32",
            with_u64(bytes, c0 + 1, 1 << 32),
            false,
        ),
        (
            "chunked: chunk0-length-2^34",
            with_u64(bytes, c0 + 1, 1 << 34),
            false,
        ),
        (
            "chunked: chunk0-uncompressed-2^34",
            with_u64(bytes, c0 + 9 + 16, 1 << 34),
            false,
        ),
        (
            "chunked: middle-chunk-length-2^34",
            with_u64(bytes, cm + 1, 1 << 34),
            false,
        ),
        (
            "chunked: middle-chunk-uncompressed-2^32",
            with_u64(bytes, cm + 9 + 16, 1 << 32),
            false,
        ),
        (
            "chunked: last-chunk-length-2^34",
            with_u64(bytes, cl + 1, 1 << 34),
            false,
        ),
        ("chunked: a byte flipped in a middle chunk", flipped, false),
        (
            "chunked: cut in a middle chunk",
            bytes[..cm + 40].to_vec(),
            false,
        ),
        (
            "chunked: cut at two thirds",
            bytes[..bytes.len() * 2 / 3].to_vec(),
            false,
        ),
    ]
}

/// CRC-32 (IEEE), for the hand-made PNG and zip files.
fn crc32(bytes: &[u8]) -> u32 {
    let mut c = 0xffff_ffff_u32;
    for b in bytes {
        c ^= u32::from(*b);
        for _ in 0..8 {
            c = if c & 1 == 1 {
                (c >> 1) ^ 0xedb8_8320
            } else {
                c >> 1
            };
        }
    }
    !c
}

/// A PNG with only a header (IHDR: `w` × `h`, 16-bit grey) and an empty IDAT and IEND.
fn png_header_only(w: u32, h: u32) -> Vec<u8> {
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut chunk = |kind: &[u8], data: &[u8]| {
        out.extend((data.len() as u32).to_be_bytes());
        let mut body = kind.to_vec();
        body.extend_from_slice(data);
        out.extend_from_slice(&body);
        out.extend(crc32(&body).to_be_bytes());
    };
    let mut ihdr = Vec::new();
    ihdr.extend(w.to_be_bytes());
    ihdr.extend(h.to_be_bytes());
    ihdr.extend([16, 0, 0, 0, 0]);
    chunk(b"IHDR", &ihdr);
    chunk(b"IDAT", &[0x78, 0x9c, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01]);
    chunk(b"IEND", &[]);
    out
}

/// A zip of stored (uncompressed) files.
fn stored_zip(files: &[(&str, Vec<u8>)]) -> Vec<u8> {
    let mut out = Vec::new();
    let mut central = Vec::new();
    for (name, data) in files {
        let offset = u32::try_from(out.len()).unwrap();
        let crc = crc32(data);
        let len = u32::try_from(data.len()).unwrap();
        let name_len = u16::try_from(name.len()).unwrap();
        let common = |v: &mut Vec<u8>| {
            v.extend(20_u16.to_le_bytes());
            v.extend(0_u16.to_le_bytes());
            v.extend(0_u16.to_le_bytes());
            v.extend(0_u16.to_le_bytes());
            v.extend(0x21_u16.to_le_bytes());
            v.extend(crc.to_le_bytes());
            v.extend(len.to_le_bytes());
            v.extend(len.to_le_bytes());
            v.extend(name_len.to_le_bytes());
            v.extend(0_u16.to_le_bytes());
        };
        out.extend(0x0403_4b50_u32.to_le_bytes());
        common(&mut out);
        out.extend(name.as_bytes());
        out.extend(data);
        central.extend(0x0201_4b50_u32.to_le_bytes());
        central.extend(20_u16.to_le_bytes());
        common(&mut central);
        central.extend(0_u16.to_le_bytes());
        central.extend(0_u16.to_le_bytes());
        central.extend(0_u16.to_le_bytes());
        central.extend(0_u32.to_le_bytes());
        central.extend(offset.to_le_bytes());
        central.extend(name.as_bytes());
    }
    let cd_offset = u32::try_from(out.len()).unwrap();
    let cd_len = u32::try_from(central.len()).unwrap();
    out.extend(central);
    let n = u16::try_from(files.len()).unwrap();
    out.extend(0x0605_4b50_u32.to_le_bytes());
    out.extend(0_u16.to_le_bytes());
    out.extend(0_u16.to_le_bytes());
    out.extend(n.to_le_bytes());
    out.extend(n.to_le_bytes());
    out.extend(cd_len.to_le_bytes());
    out.extend(cd_offset.to_le_bytes());
    out.extend(0_u16.to_le_bytes());
    out
}

/// A version-1 `.npy` header of little-endian float64 with the Python tuple `shape`,
/// followed by `data` bytes (however few).
fn npy_f64_header(shape: &str, data: &[u8]) -> Vec<u8> {
    let mut header = format!("{{'descr': '<f8', 'fortran_order': False, 'shape': {shape}, }}");
    while !(10 + header.len() + 1).is_multiple_of(64) {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend(u16::try_from(header.len()).unwrap().to_le_bytes());
    out.extend(header.as_bytes());
    out.extend_from_slice(data);
    out
}

/// `depth` levels of `open` then `close`.
fn nested(open: &str, close: &str, depth: usize) -> String {
    format!("{}{}", open.repeat(depth), close.repeat(depth))
}

/// A YAML alias bomb (9 levels of 9 references: 9^9 strings if expanded).
fn yaml_alias_bomb() -> String {
    let mut t = String::from(
        "a0: &a0 [\"lol\",\"lol\",\"lol\",\"lol\",\"lol\",\"lol\",\"lol\",\"lol\",\"lol\"]\n",
    );
    for i in 1..10 {
        let r = format!("*a{}", i - 1);
        t.push_str(&format!("a{i}: &a{i} [{}]\n", vec![r; 9].join(",")));
    }
    t
}

fn dexrig() -> PathBuf {
    PathBuf::from(DEXRIG)
}

fn put(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

fn fifo(dir: &Path, name: &str) -> PathBuf {
    let p = dir.join(name);
    let ok = Command::new("mkfifo")
        .arg(&p)
        .status()
        .is_ok_and(|s| s.success());
    assert!(ok, "mkfifo {}", p.display());
    p
}

fn subdir(dir: &Path, name: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::create_dir_all(&p).unwrap();
    p
}

/// A char device like /dev/null (`mknod NAME c 1 3`); `None` where mknod is not allowed.
fn chardev(dir: &Path, name: &str) -> Option<PathBuf> {
    if !fixture().mknod {
        return None;
    }
    let p = dir.join(name);
    let ok = Command::new("mknod")
        .arg(&p)
        .args(["c", "1", "3"])
        .status()
        .is_ok_and(|s| s.success());
    ok.then_some(p)
}

fn symlink(dir: &Path, name: &str, target: &Path) -> PathBuf {
    let p = dir.join(name);
    std::os::unix::fs::symlink(target, &p).unwrap();
    p
}

/// The special files an input can be.
const KINDS: [&str; 5] = [
    "/dev/zero",
    "a symlink to /dev/zero",
    "a FIFO",
    "a directory",
    "a char device",
];

/// The special file `kind` as `name` in `dir` (`/dev/zero` itself for the first);
/// `None`: a char device where mknod is not allowed.
fn special(dir: &Path, kind: &str, name: &str) -> Option<PathBuf> {
    Some(match kind {
        "/dev/zero" => PathBuf::from("/dev/zero"),
        "a symlink to /dev/zero" => symlink(dir, name, Path::new("/dev/zero")),
        "a FIFO" => fifo(dir, name),
        "a directory" => subdir(dir, name),
        "a char device" => chardev(dir, name)?,
        other => panic!("no special file {other}"),
    })
}

fn skip(name: &str, why: &str) {
    eprintln!("SKIP {name}: {why}");
}

/// A distinct rig id per daemon case (its iceoryx2 services).
fn rig_id() -> String {
    format!(
        "hds{}x{}",
        std::process::id(),
        CASE_N.fetch_add(1, Ordering::Relaxed)
    )
}

/// The fixture's daemon configuration with `extra` appended (a `[hand]` table, …) and
/// its `[[object]]` mesh replaced by `mesh` when given.
fn config_with(extra: &str, mesh: Option<&Path>) -> String {
    let f = fixture();
    let mut t = f.config_text.clone();
    if let Some(m) = mesh {
        let orig = s(&f
            .dex
            .join("models")
            .join(YCB_NAME)
            .join("textured_simple.obj"));
        t = t.replace(&format!("{orig:?}"), &format!("{:?}", s(m)));
    }
    t.push('\n');
    t.push_str(extra);
    t
}

/// The fixture's WebXR skeleton with node `child` added to node `parent`'s children.
fn glb_with_child(glb: &[u8], parent: usize, child: usize) -> Vec<u8> {
    assert_eq!(&glb[..4], b"glTF");
    let json_len = u32::from_le_bytes(glb[12..16].try_into().unwrap()) as usize;
    assert_eq!(&glb[16..20], b"JSON");
    let mut json: serde_json::Value = serde_json::from_slice(&glb[20..20 + json_len]).unwrap();
    let rest = &glb[20 + json_len..];
    let nodes = json["nodes"].as_array_mut().unwrap();
    let node = &mut nodes[parent];
    let mut children: Vec<serde_json::Value> =
        node["children"].as_array().cloned().unwrap_or_default();
    children.push(serde_json::json!(child));
    node["children"] = serde_json::Value::Array(children);
    let mut j = serde_json::to_vec(&json).unwrap();
    while !j.len().is_multiple_of(4) {
        j.push(b' ');
    }
    let total = 12 + 8 + j.len() + rest.len();
    let mut out = Vec::new();
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(j.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&j);
    out.extend_from_slice(rest);
    out
}

/// The index of the skeleton's node called `name`.
fn node_named(glb: &[u8], name: &str) -> usize {
    let json_len = u32::from_le_bytes(glb[12..16].try_into().unwrap()) as usize;
    let json: serde_json::Value = serde_json::from_slice(&glb[20..20 + json_len]).unwrap();
    json["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .position(|n| n["name"].as_str() == Some(name))
        .unwrap_or_else(|| panic!("the skeleton glTF has no node {name}"))
}

// ---------------------------------------------------------------------------------------
// The groups.

/// The fixtures work: each command succeeds on good input (so a refusal below is the
/// hostile input's, not a broken fixture's).
#[test]
fn baseline_good_input_succeeds() {
    let f = fixture();
    let x = dexrig();
    let mut cases = Vec::new();
    let d = case_dir("import good");
    cases.push(
        Case::new("import-dexycb good sequence", &x, &d, Expect::Succeeds)
            .args([OsString::from("import-dexycb"), f.seq.clone().into()])
            .args(["--width", "64", "--height", "48", "--out"])
            .args([d.join("raw.mcap")])
            .output("raw.mcap"),
    );
    let d = case_dir("fit good");
    cases.push(
        Case::new("fit good recording", &x, &d, Expect::Succeeds)
            .args([OsString::from("fit"), f.raw.clone().into(), "--out".into()])
            .args([d.join("fit.mcap")])
            .output("fit.mcap"),
    );
    let d = case_dir("fit good config");
    let cfg = put(&d, "fitd.toml", config_with("", None).as_bytes());
    cases.push(
        Case::new("fit --config good", &x, &d, Expect::Succeeds)
            .args([
                OsString::from("fit"),
                f.raw.clone().into(),
                "--config".into(),
            ])
            .args([cfg, "--out".into(), d.join("fit.mcap")].map(OsString::from))
            .output("fit.mcap"),
    );
    let d = case_dir("fit good gltf");
    let glb = put(&d, "hand.glb", &f.glb);
    let cfg = put(
        &d,
        "fitd.toml",
        config_with(
            &format!("[hand]\nmodel = \"gltf\"\nfile = {:?}\n", s(&glb)),
            None,
        )
        .as_bytes(),
    );
    cases.push(
        Case::new(
            "fit --config with the skeleton glTF hand",
            &x,
            &d,
            Expect::Succeeds,
        )
        .args([
            OsString::from("fit"),
            f.raw.clone().into(),
            "--config".into(),
        ])
        .args([cfg, "--out".into(), d.join("fit.mcap")].map(OsString::from))
        .output("fit.mcap"),
    );
    let d = case_dir("eval good");
    let info = put(
        &d,
        "models_info.json",
        br#"{"1": {"diameter": 100.0, "symmetries_discrete": [[-1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]], "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]}}"#,
    );
    cases.push(
        Case::new(
            "eval good (--truth, --models-info, --plot)",
            &x,
            &d,
            Expect::Succeeds,
        )
        .args([
            OsString::from("eval"),
            f.fit.clone().into(),
            "--truth".into(),
        ])
        .args([f.raw.clone(), "--models-info".into(), info])
        .args([OsString::from("--plot"), d.join("eval.png").into()])
        .output("eval.png"),
    );
    for fmt in ["dexycb", "bop", "hpe"] {
        let d = case_dir(&format!("export good {fmt}"));
        cases.push(
            Case::new(
                &format!("export --format {fmt} good"),
                &x,
                &d,
                Expect::Succeeds,
            )
            .args([OsString::from("export"), f.fit.clone().into()])
            .args(["--format", fmt, "--out"])
            .args([d.join("out")])
            .output("out"),
        );
    }
    let d = case_dir("fit good rechunked");
    let rec = put(
        &d,
        "raw.mcap",
        &rewrite(&std::fs::read(&f.raw).unwrap(), Some(4096), |_| true),
    );
    cases.push(
        Case::new(
            "fit good recording rewritten in 4 KiB chunks",
            &x,
            &d,
            Expect::Succeeds,
        )
        .args([OsString::from("fit"), rec.into(), "--out".into()])
        .args([d.join("fit.mcap")])
        .output("fit.mcap"),
    );
    let d = case_dir("eval good rechunked");
    let rec = put(
        &d,
        "fit.mcap",
        &rewrite(&std::fs::read(&f.fit).unwrap(), Some(4096), |_| true),
    );
    cases.push(
        Case::new(
            "eval good fit rewritten in 4 KiB chunks",
            &x,
            &d,
            Expect::Succeeds,
        )
        .args([OsString::from("eval"), rec.into(), "--plot".into()])
        .args([d.join("eval.png")])
        .output("eval.png"),
    );
    let d = case_dir("inspect good");
    cases.push(
        Case::new("inspect good", &x, &d, Expect::Succeeds)
            .args([OsString::from("inspect"), f.raw.clone().into()]),
    );
    let d = case_dir("recover good");
    cases.push(
        Case::new("recover good", &x, &d, Expect::Succeeds)
            .args([
                OsString::from("recover"),
                f.fit.clone().into(),
                "--out".into(),
            ])
            .args([d.join("fixed.mcap")])
            .output("fixed.mcap"),
    );
    let d = case_dir("replay good");
    let work = work_root().join(format!("replay-work-{}", CASE_N.load(Ordering::Relaxed)));
    cases.push(
        Case::new("replay good", &x, &d, Expect::Succeeds)
            .args([
                OsString::from("replay"),
                f.raw.clone().into(),
                "--speed".into(),
            ])
            .args(["4", "--out"])
            .args([d.join("replayed.mcap"), "--work".into(), work])
            .output("replayed.mcap")
            .bound(BOUND_RIG),
    );
    run_group("baseline", cases);
}

/// Damaged recordings (lengths of 2^32 and 2^34 in the header and the chunks, cut, empty,
/// random bytes) through every command that reads a recording.
#[test]
fn damaged_recordings() {
    let f = fixture();
    let x = dexrig();
    let raw = std::fs::read(&f.raw).unwrap();
    let fit = std::fs::read(&f.fit).unwrap();
    let mut cases = Vec::new();
    // As the tools wrote them (one chunk each), and rewritten in 4 KiB chunks.
    let raw_chunked = rewrite(&raw, Some(4096), |_| true);
    let fit_chunked = rewrite(&fit, Some(4096), |_| true);
    let mut raw_variants = damaged(&raw);
    raw_variants.extend(damaged_chunks(&raw_chunked));
    let mut fit_variants = damaged(&fit);
    fit_variants.extend(damaged_chunks(&fit_chunked));
    for (variant, bytes, nothing) in raw_variants {
        // A recording with nothing readable is refused by every command; otherwise each
        // command either does what the readable part allows (fit: up to the last readable
        // set; recover and inspect: report the damage) or refuses naming the file.
        let expect = if nothing {
            Expect::Refused
        } else {
            Expect::Either
        };
        let d = case_dir(&format!("fit {variant}"));
        let rec = put(&d, "raw.mcap", &bytes);
        cases.push(
            Case::new(&format!("fit raw {variant}"), &x, &d, expect.clone())
                .args([OsString::from("fit"), rec.clone().into(), "--out".into()])
                .args([d.join("fit.mcap")])
                .output("fit.mcap")
                .names(&rec),
        );
        let d = case_dir(&format!("inspect {variant}"));
        let rec = put(&d, "raw.mcap", &bytes);
        // inspect reports damage; only a file that is no MCAP at all is an error.
        let inspect_expect = if variant == "empty" || variant.starts_with("random") {
            Expect::Refused
        } else {
            Expect::Either
        };
        cases.push(
            Case::new(&format!("inspect raw {variant}"), &x, &d, inspect_expect)
                .args([OsString::from("inspect"), rec.clone().into()])
                .names(&rec),
        );
        let d = case_dir(&format!("recover {variant}"));
        let rec = put(&d, "raw.mcap", &bytes);
        let recover_expect = if variant == "empty" || variant.starts_with("random") {
            Expect::Refused
        } else {
            Expect::Either
        };
        cases.push(
            Case::new(&format!("recover raw {variant}"), &x, &d, recover_expect)
                .args([
                    OsString::from("recover"),
                    rec.clone().into(),
                    "--out".into(),
                ])
                .args([d.join("fixed.mcap")])
                .output("fixed.mcap")
                .names(&rec),
        );
        let d = case_dir(&format!("eval truth {variant}"));
        let rec = put(&d, "raw.mcap", &bytes);
        cases.push(
            Case::new(
                &format!("eval --truth raw {variant}"),
                &x,
                &d,
                expect.clone(),
            )
            .args([
                OsString::from("eval"),
                f.fit.clone().into(),
                "--truth".into(),
            ])
            .args([rec.clone()])
            .names(&rec),
        );
    }
    for (variant, bytes, nothing) in fit_variants {
        let expect = if nothing {
            Expect::Refused
        } else {
            Expect::Either
        };
        let d = case_dir(&format!("eval {variant}"));
        let rec = put(&d, "fit.mcap", &bytes);
        cases.push(
            Case::new(&format!("eval fit {variant}"), &x, &d, expect.clone())
                .args([OsString::from("eval"), rec.clone().into(), "--plot".into()])
                .args([d.join("eval.png")])
                .output("eval.png")
                .names(&rec),
        );
        let d = case_dir(&format!("export {variant}"));
        let rec = put(&d, "fit.mcap", &bytes);
        cases.push(
            Case::new(&format!("export fit {variant}"), &x, &d, expect.clone())
                .args([OsString::from("export"), rec.clone().into()])
                .args(["--format", "bop", "--out"])
                .args([d.join("bop.csv")])
                .output("bop.csv")
                .names(&rec),
        );
        let d = case_dir(&format!("recover fit {variant}"));
        let rec = put(&d, "fit.mcap", &bytes);
        let recover_expect = if variant == "empty" || variant.starts_with("random") {
            Expect::Refused
        } else {
            Expect::Either
        };
        cases.push(
            Case::new(&format!("recover fit {variant}"), &x, &d, recover_expect)
                .args([
                    OsString::from("recover"),
                    rec.clone().into(),
                    "--out".into(),
                ])
                .args([d.join("fixed.mcap")])
                .output("fixed.mcap")
                .names(&rec),
        );
    }
    run_group("damaged recordings", cases);
}

/// `dexrig replay` of damaged recordings (each starts the rig's processes when anything is
/// readable, so fewer variants).
#[test]
fn damaged_recordings_replayed() {
    let f = fixture();
    let x = dexrig();
    let raw = std::fs::read(&f.raw).unwrap();
    let mut cases = Vec::new();
    let mut variants = damaged(&raw);
    variants.extend(damaged_chunks(&rewrite(&raw, Some(4096), |_| true)));
    for (variant, bytes, nothing) in variants {
        if !matches!(
            variant,
            "chunked: chunk0-length-2^34"
                | "chunked: a byte flipped in a middle chunk"
                | "header-length-2^34"
                | "chunk0-length-2^34"
                | "chunk0-records-length-2^34"
                | "cut-at-half"
                | "empty"
                | "random-64KiB"
                | "magic-then-random"
        ) {
            continue;
        }
        let d = case_dir(&format!("replay {variant}"));
        let rec = put(&d, "raw.mcap", &bytes);
        let work = work_root().join(format!("replay-work-{}", CASE_N.load(Ordering::Relaxed)));
        cases.push(
            Case::new(
                &format!("replay raw {variant}"),
                &x,
                &d,
                if nothing {
                    Expect::Refused
                } else {
                    Expect::Either
                },
            )
            .args([
                OsString::from("replay"),
                rec.clone().into(),
                "--speed".into(),
            ])
            .args(["4", "--out"])
            .args([d.join("replayed.mcap"), "--work".into(), work])
            .output("replayed.mcap")
            .names(&rec)
            .bound(BOUND_RIG),
        );
    }
    run_group("damaged recordings replayed", cases);
}

/// A recording with nothing to fit: `dexrig fit` must fail, not write an empty fit.
#[test]
fn a_fit_of_no_sets_fails() {
    let f = fixture();
    let x = dexrig();
    let raw = std::fs::read(&f.raw).unwrap();
    let mut cases = Vec::new();
    // Cut just before the first chunk: the header (and whatever the writer put before the
    // data) only.
    let (c0, _) = chunk(&raw, 0);
    let d = case_dir("fit no sets cut");
    let rec = put(&d, "raw.mcap", &raw[..c0]);
    cases.push(
        Case::new(
            "fit raw cut before its first chunk (0 sets)",
            &x,
            &d,
            Expect::Refused,
        )
        .args([OsString::from("fit"), rec.clone().into(), "--out".into()])
        .args([d.join("fit.mcap")])
        .names(&rec),
    );
    // The recording rewritten without depth and without /raw/sets.
    let d = case_dir("fit no sets rewritten");
    let rec = put(
        &d,
        "raw.mcap",
        &rewrite(&raw, None, |topic| {
            !topic.contains("/depth") && topic != "/raw/sets"
        }),
    );
    cases.push(
        Case::new(
            "fit raw without depth or sets (0 sets)",
            &x,
            &d,
            Expect::Refused,
        )
        .args([OsString::from("fit"), rec.clone().into(), "--out".into()])
        .args([d.join("fit.mcap")])
        .names(&rec),
    );
    let d = case_dir("fit from-s past the end");
    let rec = put(&d, "raw.mcap", &raw);
    cases.push(
        Case::new(
            "fit --from-s 100000 (past the end: 0 sets)",
            &x,
            &d,
            Expect::Refused,
        )
        .args([OsString::from("fit"), rec.clone().into(), "--from-s".into()])
        .args(["100000", "--out"])
        .args([d.join("fit.mcap")])
        .names(&rec),
    );
    let d = case_dir("recover empty");
    let rec = put(&d, "empty.mcap", b"");
    cases.push(
        Case::new("recover of an empty file", &x, &d, Expect::Refused)
            .args([
                OsString::from("recover"),
                rec.clone().into(),
                "--out".into(),
            ])
            .args([d.join("fixed.mcap")])
            .names(&rec),
    );
    run_group("no sets", cases);
}

/// Makes a command's arguments from (case folder, the hostile input): (program, arguments,
/// outputs it may write).
type InputMaker = dyn Fn(&Path, &Path) -> (PathBuf, Vec<OsString>, Vec<&'static str>);

fn bx(
    f: impl Fn(&Path, &Path) -> (PathBuf, Vec<OsString>, Vec<&'static str>) + 'static,
) -> Box<InputMaker> {
    Box::new(f)
}

/// Makes a configuration variant in a case folder: (text appended, the object mesh, the
/// file the error must name); `None` where it cannot be made here.
type ConfigMaker = dyn Fn(&Path) -> Option<(String, Option<PathBuf>, PathBuf)>;

fn bc(
    f: impl Fn(&Path) -> Option<(String, Option<PathBuf>, PathBuf)> + 'static,
) -> Box<ConfigMaker> {
    Box::new(f)
}

/// /dev/zero, a symlink to it, a FIFO, a directory and a char device as every input of every
/// command: refused naming the file, without blocking or reading without end.
#[test]
fn special_files_as_inputs() {
    let mut cases = Vec::new();
    // (command, how its arguments are made from (case dir, the hostile path), the outputs
    // it may write).
    let out = |d: &Path, n: &str| OsString::from(d.join(n));
    let makers: Vec<(&str, Box<InputMaker>)> = vec![
        (
            "fit RECORDING",
            bx(move |d, p| {
                (
                    dexrig(),
                    vec!["fit".into(), p.into(), "--out".into(), out(d, "fit.mcap")],
                    vec![],
                )
            }),
        ),
        (
            "fit --config",
            bx(move |d, p| {
                let f = fixture();
                (
                    dexrig(),
                    vec![
                        "fit".into(),
                        f.raw.clone().into(),
                        "--config".into(),
                        p.into(),
                        "--out".into(),
                        out(d, "fit.mcap"),
                    ],
                    vec![],
                )
            }),
        ),
        (
            "eval RECORDING",
            bx(move |_d, p| (dexrig(), vec!["eval".into(), p.into()], vec![])),
        ),
        (
            "eval --truth",
            bx(move |_d, p| {
                (
                    dexrig(),
                    vec![
                        "eval".into(),
                        fixture().fit.clone().into(),
                        "--truth".into(),
                        p.into(),
                    ],
                    vec![],
                )
            }),
        ),
        (
            "eval --models-info",
            bx(move |_d, p| {
                (
                    dexrig(),
                    vec![
                        "eval".into(),
                        fixture().fit.clone().into(),
                        "--models-info".into(),
                        p.into(),
                    ],
                    vec![],
                )
            }),
        ),
        (
            "export RECORDING",
            bx(move |d, p| {
                (
                    dexrig(),
                    vec![
                        "export".into(),
                        p.into(),
                        "--format".into(),
                        "dexycb".into(),
                        "--out".into(),
                        out(d, "pose.npz"),
                    ],
                    vec![],
                )
            }),
        ),
        (
            "recover BROKEN",
            bx(move |d, p| {
                (
                    dexrig(),
                    vec![
                        "recover".into(),
                        p.into(),
                        "--out".into(),
                        out(d, "fixed.mcap"),
                    ],
                    vec![],
                )
            }),
        ),
        (
            "inspect FILE",
            bx(move |_d, p| (dexrig(), vec!["inspect".into(), p.into()], vec![])),
        ),
        (
            "replay RECORDING",
            bx(move |d, p| {
                (
                    dexrig(),
                    vec![
                        "replay".into(),
                        p.into(),
                        "--out".into(),
                        out(d, "replayed.mcap"),
                        "--work".into(),
                        work_root()
                            .join(format!("replay-work-{}", CASE_N.load(Ordering::Relaxed)))
                            .into(),
                    ],
                    vec![],
                )
            }),
        ),
        (
            "replay --config",
            bx(move |d, p| {
                (
                    dexrig(),
                    vec![
                        "replay".into(),
                        fixture().raw.clone().into(),
                        "--config".into(),
                        p.into(),
                        "--out".into(),
                        out(d, "replayed.mcap"),
                        "--work".into(),
                        work_root()
                            .join(format!("replay-work-{}", CASE_N.load(Ordering::Relaxed)))
                            .into(),
                    ],
                    vec![],
                )
            }),
        ),
        (
            "import-dexycb SEQDIR",
            bx(move |d, p| {
                (
                    dexrig(),
                    vec![
                        "import-dexycb".into(),
                        p.into(),
                        "--out".into(),
                        out(d, "raw.mcap"),
                    ],
                    vec![],
                )
            }),
        ),
        (
            "import-dexycb --calibration",
            bx(move |d, p| {
                (
                    dexrig(),
                    vec![
                        "import-dexycb".into(),
                        fixture().seq.clone().into(),
                        "--width".into(),
                        "64".into(),
                        "--height".into(),
                        "48".into(),
                        "--calibration".into(),
                        p.into(),
                        "--out".into(),
                        out(d, "raw.mcap"),
                    ],
                    vec![],
                )
            }),
        ),
        (
            "import-dexycb --models",
            bx(move |d, p| {
                (
                    dexrig(),
                    vec![
                        "import-dexycb".into(),
                        fixture().seq.clone().into(),
                        "--width".into(),
                        "64".into(),
                        "--height".into(),
                        "48".into(),
                        "--models".into(),
                        p.into(),
                        "--out".into(),
                        out(d, "raw.mcap"),
                    ],
                    vec![],
                )
            }),
        ),
        (
            "dexrig-fitd --config",
            bx(move |_d, p| {
                (
                    fitd_bin(),
                    vec![
                        "--config".into(),
                        p.into(),
                        "--seconds".into(),
                        "3".into(),
                        "--no-log".into(),
                        "--rig".into(),
                        rig_id().into(),
                    ],
                    vec![],
                )
            }),
        ),
    ];
    for (what, make) in &makers {
        for kind in KINDS {
            // A directory is a valid SEQDIR, calibration and models folder.
            if kind == "a directory" && what.starts_with("import-dexycb") {
                continue;
            }
            let d = case_dir(&format!("{what} {kind}"));
            let Some(p) = special(&d, kind, "in") else {
                continue;
            };
            let (prog, args, outs) = make(&d, &p);
            let mut c = Case::new(&format!("{what} = {kind}"), &prog, &d, Expect::Refused)
                .args(args)
                .names(&p);
            for o in outs {
                c = c.output(o);
            }
            if what.starts_with("replay") || what.starts_with("dexrig-fitd") {
                c = c.bound(BOUND_RIG);
            }
            if kind == "a char device" {
                c = c.device("in");
            }
            cases.push(c);
        }
    }
    if !fixture().mknod {
        skip("char-device inputs", "mknod is not allowed here");
    }
    run_group("special files as inputs", cases);
}

/// One writing command in a case folder: its program and arguments for an output `out`
/// (and `--force`), the input it reads (in the case folder), and its bound.
struct Writer {
    name: &'static str,
    /// Makes the command's inputs in the case folder; returns the input an output must
    /// never be.
    setup: fn(&Path) -> PathBuf,
    /// (program, arguments) writing `out`, reading `input`.
    args: fn(&Path, &Path, &Path) -> (PathBuf, Vec<OsString>),
    bound: Duration,
}

fn os<const N: usize>(a: [&dyn AsRef<std::ffi::OsStr>; N]) -> Vec<OsString> {
    a.iter().map(|x| x.as_ref().to_os_string()).collect()
}

fn setup_raw(d: &Path) -> PathBuf {
    put(d, "in.mcap", &std::fs::read(&fixture().raw).unwrap())
}

fn setup_fit(d: &Path) -> PathBuf {
    put(d, "in.mcap", &std::fs::read(&fixture().fit).unwrap())
}

/// A copy of the dataset in the case folder; returns its meta.yml.
fn setup_dataset(d: &Path) -> PathBuf {
    copy_tree(&fixture().dex, &d.join("DEX_YCB"));
    sequence_in(d).join("meta.yml")
}

fn sequence_in(d: &Path) -> PathBuf {
    d.join("DEX_YCB")
        .join(fixture().seq.strip_prefix(&fixture().dex).unwrap())
}

const WRITERS: &[Writer] = &[
    Writer {
        name: "fit --out",
        setup: setup_raw,
        args: |_d, input, out| (dexrig(), os([&"fit", &input, &"--out", &out])),
        bound: BOUND,
    },
    Writer {
        name: "export --format dexycb --out",
        setup: setup_fit,
        args: |_d, input, out| {
            (
                dexrig(),
                os([&"export", &input, &"--format", &"dexycb", &"--out", &out]),
            )
        },
        bound: BOUND,
    },
    Writer {
        name: "export --format bop --out",
        setup: setup_fit,
        args: |_d, input, out| {
            (
                dexrig(),
                os([&"export", &input, &"--format", &"bop", &"--out", &out]),
            )
        },
        bound: BOUND,
    },
    Writer {
        name: "export --format hpe --out",
        setup: setup_fit,
        args: |_d, input, out| {
            (
                dexrig(),
                os([&"export", &input, &"--format", &"hpe", &"--out", &out]),
            )
        },
        bound: BOUND,
    },
    Writer {
        name: "recover --out",
        setup: setup_fit,
        args: |_d, input, out| (dexrig(), os([&"recover", &input, &"--out", &out])),
        bound: BOUND,
    },
    Writer {
        name: "eval --plot",
        setup: setup_fit,
        args: |_d, input, out| (dexrig(), os([&"eval", &input, &"--plot", &out])),
        bound: BOUND,
    },
    Writer {
        name: "import-dexycb --out",
        setup: setup_dataset,
        args: |d, _input, out| {
            (
                dexrig(),
                os([
                    &"import-dexycb",
                    &sequence_in(d),
                    &"--width",
                    &"64",
                    &"--height",
                    &"48",
                    &"--out",
                    &out,
                ]),
            )
        },
        bound: BOUND,
    },
    Writer {
        name: "replay --out",
        setup: setup_raw,
        args: |_d, input, out| {
            let work = work_root().join(format!("replay-work-{}", CASE_N.load(Ordering::Relaxed)));
            (
                dexrig(),
                os([
                    &"replay", &input, &"--speed", &"4", &"--out", &out, &"--work", &work,
                ]),
            )
        },
        bound: BOUND_RIG,
    },
];

/// The cases of one writing command's output.
fn writer_cases(w: &Writer) -> Vec<Case> {
    let mut cases = Vec::new();
    {
        for force in [false, true] {
            let fl = if force { " --force" } else { "" };
            let mk = |target: &str, d: &Path, out: &Path, input: &Path, expect: Expect| {
                let (prog, mut args) = (w.args)(d, input, out);
                if force {
                    args.push("--force".into());
                }
                Case::new(&format!("{}{fl} = {target}", w.name), &prog, d, expect)
                    .args(args)
                    .bound(w.bound)
            };
            // The input itself.
            let d = case_dir(&format!("{} input{fl}", w.name));
            let input = (w.setup)(&d);
            cases.push(mk("the input", &d, &input, &input, Expect::Refused).names(&input));
            // A symlink to the input.
            let d = case_dir(&format!("{} symlink input{fl}", w.name));
            let input = (w.setup)(&d);
            let link = symlink(&d, "out-link", &input);
            cases.push(
                mk("a symlink to the input", &d, &link, &input, Expect::Refused)
                    .names(&link)
                    .names(&input),
            );
            // A hard link to the input (same device and inode).
            let d = case_dir(&format!("{} hard link input{fl}", w.name));
            let input = (w.setup)(&d);
            let hard = d.join("out-hard");
            std::fs::hard_link(&input, &hard).unwrap();
            cases.push(
                mk(
                    "a hard link to the input",
                    &d,
                    &hard,
                    &input,
                    Expect::Refused,
                )
                .names(&hard)
                .names(&input),
            );
            // A char device, and a symlink to one.
            let d = case_dir(&format!("{} chardev{fl}", w.name));
            let input = (w.setup)(&d);
            match chardev(&d, "null") {
                Some(dev) => cases.push(
                    mk("a char device", &d, &dev, &input, Expect::Refused)
                        .names(&dev)
                        .device("null"),
                ),
                None => skip(
                    &format!("{}{fl} = a char device", w.name),
                    "mknod not allowed",
                ),
            }
            let d = case_dir(&format!("{} symlink chardev{fl}", w.name));
            let input = (w.setup)(&d);
            if let Some(dev) = chardev(&d, "null") {
                let link = symlink(&d, "out-link", &dev);
                cases.push(
                    mk(
                        "a symlink to a char device",
                        &d,
                        &link,
                        &input,
                        Expect::Refused,
                    )
                    .names(&link)
                    .names(&dev)
                    .device("null"),
                );
            }
            // A FIFO (must not block: nothing reads it).
            let d = case_dir(&format!("{} fifo{fl}", w.name));
            let input = (w.setup)(&d);
            let p = fifo(&d, "out-fifo");
            cases.push(mk("a FIFO", &d, &p, &input, Expect::Refused).names(&p));
            // A directory.
            let d = case_dir(&format!("{} dir{fl}", w.name));
            let input = (w.setup)(&d);
            let p = subdir(&d, "out-dir");
            cases.push(mk("a directory", &d, &p, &input, Expect::Refused).names(&p));
            // An existing file: refused and unchanged without --force, replaced with it.
            let d = case_dir(&format!("{} existing{fl}", w.name));
            let input = (w.setup)(&d);
            let p = put(
                &d,
                "existing.out",
                b"an existing output the command must not touch\n",
            );
            cases.push(if force {
                mk("an existing file", &d, &p, &input, Expect::Succeeds).output("existing.out")
            } else {
                mk("an existing file", &d, &p, &input, Expect::Refused)
                    .names(&p)
                    .also(&["--force"])
            });
            // A path in a folder that does not exist, and a dangling symlink: refused (the
            // README's output rule), nothing made.
            let d = case_dir(&format!("{} missing folder{fl}", w.name));
            let input = (w.setup)(&d);
            let p = d.join("no-such-folder").join("out");
            cases.push(
                mk(
                    "a path in a missing folder",
                    &d,
                    &p,
                    &input,
                    Expect::Refused,
                )
                .names(&d.join("no-such-folder")),
            );
            let d = case_dir(&format!("{} dangling symlink{fl}", w.name));
            let input = (w.setup)(&d);
            let link = symlink(&d, "out-link", &d.join("nothing-here"));
            cases.push(mk("a dangling symlink", &d, &link, &input, Expect::Refused).names(&link));
        }
    }
    cases
}

/// Each writing command but `replay` (below): its output as the input, a symlink or hard
/// link to it, a char device, a symlink to one, a FIFO, a directory, an existing file and a
/// path in a missing folder; with and without `--force`. And import-dexycb's, eval's and
/// fit's other inputs as their output.
#[test]
fn outputs() {
    let mut cases = Vec::new();
    for w in WRITERS.iter().filter(|w| !w.name.starts_with("replay")) {
        cases.extend(writer_cases(w));
    }
    // import-dexycb's own inputs as its output.
    for force in [false, true] {
        let fl = if force { " --force" } else { "" };
        for (label, rel) in [
            ("SEQ/meta.yml", "meta.yml"),
            ("SEQ/pose.npz", "pose.npz"),
            (
                "a depth PNG of SEQ",
                "840412060917/aligned_depth_to_color_000002.png",
            ),
            ("SEQ itself", ""),
        ] {
            let d = case_dir(&format!("import out {label}{fl}"));
            setup_dataset(&d);
            let seq = sequence_in(&d);
            let out = if rel.is_empty() {
                seq.clone()
            } else {
                seq.join(rel)
            };
            let mut c = Case::new(
                &format!("import-dexycb --out {label}{fl}"),
                &dexrig(),
                &d,
                Expect::Refused,
            )
            .args(os([
                &"import-dexycb",
                &seq,
                &"--width",
                &"64",
                &"--height",
                &"48",
                &"--out",
                &out,
            ]))
            .names(&out);
            if force {
                c = c.args(["--force"]);
            }
            cases.push(c);
        }
        // eval's --truth as its --plot.
        let d = case_dir(&format!("eval plot truth{fl}"));
        let input = setup_fit(&d);
        let truth = put(&d, "truth.mcap", &std::fs::read(&fixture().raw).unwrap());
        let mut c = Case::new(
            &format!("eval --plot = its --truth{fl}"),
            &dexrig(),
            &d,
            Expect::Refused,
        )
        .args(os([&"eval", &input, &"--truth", &truth, &"--plot", &truth]))
        .names(&truth);
        if force {
            c = c.args(["--force"]);
        }
        cases.push(c);
        // fit's --config as its --out.
        let d = case_dir(&format!("fit out config{fl}"));
        let input = setup_raw(&d);
        let cfg = put(&d, "fitd.toml", config_with("", None).as_bytes());
        let mut c = Case::new(
            &format!("fit --out = its --config{fl}"),
            &dexrig(),
            &d,
            Expect::Refused,
        )
        .args(os([&"fit", &input, &"--config", &cfg, &"--out", &cfg]))
        .names(&cfg);
        if force {
            c = c.args(["--force"]);
        }
        cases.push(c);
    }
    run_group("outputs", cases);
}

/// `dexrig replay --out`: the same cases as [`outputs`] (a replay that is not refused runs
/// the rig's processes, so they have a group of their own).
#[test]
fn outputs_replay() {
    let mut cases = Vec::new();
    for w in WRITERS.iter().filter(|w| w.name.starts_with("replay")) {
        cases.extend(writer_cases(w));
    }
    run_group("outputs of replay", cases);
}

/// Replaces the file `rel` (relative to the sequence, or to the dataset root when it starts
/// with `/`) in the case's copy of the dataset by `how`; returns its path.
fn replace_in_dataset(d: &Path, rel: &str, how: &Replace) -> PathBuf {
    let p = match rel.strip_prefix('/') {
        Some(r) => d.join("DEX_YCB").join(r),
        None => sequence_in(d).join(rel),
    };
    if p.is_dir() {
        std::fs::remove_dir_all(&p).unwrap();
    } else {
        let _ = std::fs::remove_file(&p);
    }
    match how {
        Replace::Special(kind) => {
            let (dir, name) = (
                p.parent().unwrap(),
                p.file_name().unwrap().to_str().unwrap(),
            );
            special(dir, kind, name).expect("a special file");
        }
        Replace::Bytes(b) => std::fs::write(&p, b).unwrap(),
    }
    p
}

enum Replace {
    Special(&'static str),
    Bytes(Vec<u8>),
}

fn npz_bytes(arrays: &[(&str, Vec<u64>, Vec<f64>)]) -> Vec<u8> {
    let tmp = work_root().join(format!(
        "npz-{}.npz",
        CASE_N.fetch_add(1, Ordering::Relaxed)
    ));
    write_npz(&tmp, arrays);
    let b = std::fs::read(&tmp).unwrap();
    let _ = std::fs::remove_file(&tmp);
    b
}

/// `dexrig import-dexycb` of sequences whose files are hostile: meta.yml, pose.npz, a labels
/// npz, the calibration and the mesh as /dev/zero, a FIFO or a directory; NaN and inf in
/// the poses; 1e300 and non-rigid extrinsics; a meta.yml over its cap; a huge num_frames.
#[test]
fn import_dexycb_hostile_sequences() {
    let mut cases = Vec::new();
    let ext_rel = format!("/calibration/extrinsics_{EXT_NAME}/extrinsics.yml");
    let intr_rel = format!("/calibration/intrinsics/{SA}_{W}x{H}.yml");
    let mesh_rel = format!("/models/{YCB_NAME}/textured_simple.obj");
    let png_rel = format!("{SB}/aligned_depth_to_color_000002.png");
    let labels_rel = format!("{SA}/labels_000002.npz");
    let import = |d: &Path| {
        os([
            &"import-dexycb",
            &sequence_in(d),
            &"--width",
            &"64",
            &"--height",
            &"48",
            &"--out",
            &d.join("raw.mcap"),
        ])
    };
    let mut late = Vec::new();
    let mut push = |name: String, rel: &str, how: Replace, expect: Expect, also: &[&[&str]]| {
        let d = case_dir(&name);
        setup_dataset(&d);
        let p = replace_in_dataset(&d, rel, &how);
        let mut c = Case::new(&name, &dexrig(), &d, expect)
            .args(import(&d))
            .names(&p)
            .output("raw.mcap");
        for a in also {
            c = c.also(a);
        }
        cases.push(c);
    };
    // Every file the import reads, as each special file.
    for kind in KINDS {
        // In a folder /dev/zero can only be a symlink to it: that kind is the next one.
        if kind == "/dev/zero" || (kind == "a char device" && !fixture().mknod) {
            continue;
        }
        for (label, rel) in [
            ("meta.yml", "meta.yml"),
            ("pose.npz", "pose.npz"),
            ("a labels npz", labels_rel.as_str()),
            ("the extrinsics", ext_rel.as_str()),
            ("an intrinsics file", intr_rel.as_str()),
            ("the mesh", mesh_rel.as_str()),
        ] {
            push(
                format!("import-dexycb {label} = {kind}"),
                rel,
                Replace::Special(kind),
                Expect::Refused,
                &[],
            );
        }
        // A depth PNG that is not a regular file: counted missing (never invented) or
        // refused; either way without blocking.
        push(
            format!("import-dexycb a depth PNG = {kind}"),
            &png_rel,
            Replace::Special(kind),
            Expect::Either,
            &[],
        );
    }
    // NaN / inf in the poses: refused naming the file, the frame and the field.
    let f = u64::from(FRAMES);
    for (label, field, value, frame) in [
        ("NaN in pose_y", "pose_y", f64::NAN, 3usize),
        ("inf in pose_y", "pose_y", f64::INFINITY, 1),
        ("NaN in pose_m", "pose_m", f64::NAN, 4),
        ("-inf in pose_m", "pose_m", f64::NEG_INFINITY, 2),
    ] {
        let mut y = pose_y_values();
        let mut m = pose_m_values();
        if field == "pose_y" {
            y[frame * 7 + 4] = value;
        } else {
            m[frame * 51 + 7] = value;
        }
        let bytes = npz_bytes(&[("pose_y", vec![f, 1, 7], y), ("pose_m", vec![f, 1, 51], m)]);
        let fr = [
            format!("frame {frame}"),
            format!("[{frame}"),
            format!("frame: {frame}"),
            format!("frame={frame}"),
        ];
        let fr: Vec<&str> = fr.iter().map(String::as_str).collect();
        push(
            format!("import-dexycb pose.npz {label} (frame {frame})"),
            "pose.npz",
            Replace::Bytes(bytes),
            Expect::Refused,
            &[&[field][..], &fr[..]],
        );
    }
    let mut j = joint3d_values();
    j[5] = f64::NAN;
    push(
        "import-dexycb labels joint_3d NaN".into(),
        &labels_rel,
        Replace::Bytes(npz_bytes(&[("joint_3d", vec![1, 21, 3], j)])),
        Expect::Refused,
        &[&["joint_3d"]],
    );
    // pose.npz as random bytes, and as a zip whose array claims a huge shape.
    push(
        "import-dexycb pose.npz random bytes".into(),
        "pose.npz",
        Replace::Bytes(random_bytes(4096, 3)),
        Expect::Refused,
        &[],
    );
    // Extrinsics: 1e300, NaN, 2·I and a reflection.
    for (label, master_row) in [
        (
            "1e300 translation",
            "1.0, 0.0, 0.0, 1e300, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0",
        ),
        (
            "1e300 rotation",
            "1e300, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0",
        ),
        (
            "NaN",
            "1.0, 0.0, 0.0, .nan, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0",
        ),
        (
            "2·I (non-rigid)",
            "2.0, 0.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 2.0, 0.0",
        ),
        (
            "a reflection",
            "-1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0",
        ),
    ] {
        let text = EXTRINSICS.replacen(
            "1.0, 0.0, 0.0, 0.1, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0",
            master_row,
            1,
        );
        push(
            format!("import-dexycb extrinsics {label}"),
            &ext_rel,
            Replace::Bytes(text.into_bytes()),
            Expect::Refused,
            &[&[SA]],
        );
    }
    for (label, fx) in [("fx 1e300", "1e300"), ("fx NaN", ".nan"), ("fx 0", "0.0")] {
        push(
            format!("import-dexycb intrinsics {label}"),
            &intr_rel,
            Replace::Bytes(
                intrinsics_yml(60.0)
                    .replacen("fx: 60", &format!("fx: {fx} #"), 1)
                    .into_bytes(),
            ),
            Expect::Refused,
            &[&["fx"]],
        );
    }
    // Depth PNGs: a header claiming 65535 × 65535 (nothing behind it), the wrong size,
    // 8-bit colour, random bytes.
    for (label, bytes) in [
        ("header 65535x65535", png_header_only(65535, 65535)),
        ("header 0x0", png_header_only(0, 0)),
        ("random bytes", random_bytes(4096, 13)),
    ] {
        push(
            format!("import-dexycb a depth PNG: {label}"),
            &png_rel,
            Replace::Bytes(bytes),
            Expect::Refused,
            &[],
        );
    }
    {
        let name = "import-dexycb a depth PNG of 32x24".to_owned();
        let d = case_dir(&name);
        setup_dataset(&d);
        let p = sequence_in(&d).join(&png_rel);
        write_png16(&p, 32, 24, |_, _| 500);
        late.push(
            Case::new(&name, &dexrig(), &d, Expect::Refused)
                .args(import(&d))
                .names(&p),
        );
    }
    // pose.npz whose arrays claim shapes far beyond the file (and meta.yml).
    for (label, shape) in [
        ("pose_y shape (1000000000, 1, 7)", "(1000000000, 1, 7)"),
        ("pose_y shape (5, 4294967295, 7)", "(5, 4294967295, 7)"),
        ("pose_y shape of 100 levels", "((((((((((((((((((((((((((((((((((((((((((((((((((((((((((((((((((((((((((((((((((((((((((((((((((((5,),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),),)"),
    ] {
        let m: Vec<u8> = pose_m_values().iter().flat_map(|v| v.to_le_bytes()).collect();
        let zip = stored_zip(&[
            ("pose_y.npy", npy_f64_header(shape, &[0u8; 280])),
            ("pose_m.npy", npy_f64_header(&format!("({FRAMES}, 1, 51)"), &m)),
        ]);
        push(
            format!("import-dexycb pose.npz {label}"),
            "pose.npz",
            Replace::Bytes(zip),
            Expect::Refused,
            &[&["pose_y"]],
        );
    }
    // meta.yml: an alias bomb, 100,000 levels of brackets.
    push(
        "import-dexycb meta.yml alias bomb".into(),
        "meta.yml",
        Replace::Bytes(format!("{}{}", yaml_alias_bomb(), meta_yml()).into_bytes()),
        Expect::Refused,
        &[],
    );
    push(
        "import-dexycb meta.yml 100,000 levels of [".into(),
        "meta.yml",
        Replace::Bytes(
            meta_yml()
                .replace(
                    "pcnn_init:\n- - 0.0\n  - 0.0\n",
                    &format!("pcnn_init: {}\n", nested("[", "]", 100_000)),
                )
                .into_bytes(),
        ),
        Expect::Refused,
        &[],
    );
    push(
        "import-dexycb extrinsics 100,000 levels of {".into(),
        &ext_rel,
        Replace::Bytes(
            format!("{EXTRINSICS}deep: {}\n", nested("{a: ", "}", 100_000)).into_bytes(),
        ),
        Expect::Refused,
        &[],
    );
    // meta.yml over its 1 MiB cap (a long comment), and with a num_frames no sequence has
    // (and no pose.npz to check it against: the import must not walk 4 billion frames).
    let mut big = meta_yml();
    big.push('#');
    big.push_str(&"x".repeat(2 << 20));
    big.push('\n');
    push(
        "import-dexycb meta.yml over 1 MiB".into(),
        "meta.yml",
        Replace::Bytes(big.into_bytes()),
        Expect::Refused,
        &[],
    );
    {
        let name = "import-dexycb num_frames 4294967295, no pose.npz".to_owned();
        let d = case_dir(&name);
        setup_dataset(&d);
        std::fs::remove_file(sequence_in(&d).join("pose.npz")).unwrap();
        let p = replace_in_dataset(
            &d,
            "meta.yml",
            &Replace::Bytes(
                meta_yml()
                    .replace(&format!("num_frames: {FRAMES}"), "num_frames: 4294967295")
                    .into_bytes(),
            ),
        );
        cases.push(
            Case::new(&name, &dexrig(), &d, Expect::Refused)
                .args(import(&d))
                .names(&p)
                .also(&["num_frames"]),
        );
    }
    // A sequence folder whose meta.yml is a symlink to /dev/zero, given as SEQDIR directly
    // (the brief's own case) — covered above as "meta.yml = a symlink to /dev/zero"; and
    // SEQDIR a symlink to /dev/zero.
    let d = case_dir("import seqdir symlink zero");
    let p = symlink(&d, "seq", Path::new("/dev/zero"));
    cases.push(
        Case::new(
            "import-dexycb SEQDIR = a symlink to /dev/zero",
            &dexrig(),
            &d,
            Expect::Refused,
        )
        .args(os([&"import-dexycb", &p, &"--out", &d.join("raw.mcap")]))
        .names(&p),
    );
    cases.extend(late);
    run_group("import-dexycb", cases);
}

/// Daemon configurations whose files are hostile (`[hand] shape_file`, the glTF hand, the
/// object mesh, the calibration as /dev/zero, a FIFO or a directory; a glTF hand whose
/// node is its own child; 1e300 extrinsics), through `dexrig fit --config` and
/// `dexrig-fitd --config`; and the daemon's `--summary-json` as a device, FIFO or folder.
#[test]
fn hostile_configurations() {
    let mut cases = Vec::new();
    let f = fixture();
    // (label, the config's extra text or mesh, the file it names) made in a case folder.
    let mut variants: Vec<(String, Box<ConfigMaker>)> = Vec::new();
    for kind in KINDS {
        variants.push((
            format!("[hand] shape_file = {kind}"),
            bc(move |d| {
                let p = special(d, kind, "shape.json")?;
                Some((format!("[hand]\nshape_file = {:?}\n", s(&p)), None, p))
            }),
        ));
        variants.push((
            format!("[hand] gltf file = {kind}"),
            bc(move |d| {
                let p = special(d, kind, "hand.glb")?;
                Some((
                    format!("[hand]\nmodel = \"gltf\"\nfile = {:?}\n", s(&p)),
                    None,
                    p,
                ))
            }),
        ));
        variants.push((
            format!("[[object]] mesh = {kind}"),
            bc(move |d| {
                let p = special(d, kind, "mesh.obj")?;
                Some((String::new(), Some(p.clone()), p))
            }),
        ));
    }
    variants.push((
        "[hand] shape_file = random bytes".into(),
        bc(|d| {
            let p = put(d, "shape.json", &random_bytes(4096, 5));
            Some((format!("[hand]\nshape_file = {:?}\n", s(&p)), None, p))
        }),
    ));
    variants.push((
        "[hand] shape_file = 2 MiB of JSON".into(),
        bc(|d| {
            let mut t = String::from("{\"shape\": {\"scale\": 1.0}, \"pad\": \"");
            t.push_str(&"x".repeat(2 << 20));
            t.push_str("\"}");
            let p = put(d, "shape.json", t.as_bytes());
            Some((format!("[hand]\nshape_file = {:?}\n", s(&p)), None, p))
        }),
    ));
    let node = |n: &str| node_named(&f.glb, n);
    for (label, parent, child) in [
        (
            "its wrist node is its own child",
            node("wrist"),
            node("wrist"),
        ),
        (
            "a fingertip node is its own child",
            node("index-finger-tip"),
            node("index-finger-tip"),
        ),
        (
            "two joints are each other's child",
            node("index-finger-phalanx-distal"),
            node("index-finger-phalanx-intermediate"),
        ),
        ("its mesh node is its own child", node("hand"), node("hand")),
        (
            "a joint has two parents",
            node("middle-finger-metacarpal"),
            node("index-finger-phalanx-proximal"),
        ),
    ] {
        variants.push((
            format!("[hand] gltf: {label}"),
            bc(move |d| {
                let p = put(
                    d,
                    "hand.glb",
                    &glb_with_child(&fixture().glb, parent, child),
                );
                Some((
                    format!("[hand]\nmodel = \"gltf\"\nfile = {:?}\n", s(&p)),
                    None,
                    p,
                ))
            }),
        ));
    }
    variants.push((
        "[hand] gltf = random bytes".into(),
        bc(|d| {
            let p = put(d, "hand.glb", &random_bytes(8192, 9));
            Some((
                format!("[hand]\nmodel = \"gltf\"\nfile = {:?}\n", s(&p)),
                None,
                p,
            ))
        }),
    ));
    for (label, row) in [
        (
            "1e300",
            "1.0, 0.0, 0.0, 1e300, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0",
        ),
        (
            "2·I",
            "2.0, 0.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 2.0, 0.0",
        ),
    ] {
        variants.push((
            format!("inline extrinsics {label}"),
            bc(move |d| {
                let p = put(
                    d,
                    "extrinsics.yml",
                    EXTRINSICS
                        .replacen(
                            "1.0, 0.0, 0.0, 0.1, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0",
                            row,
                            1,
                        )
                        .as_bytes(),
                );
                Some((String::new(), None, p))
            }),
        ));
    }
    variants.push((
        "100,000 levels of [ in the TOML".into(),
        bc(|d| {
            Some((
                format!("deep = {}\n", nested("[", "]", 100_000)),
                None,
                d.join("fitd.toml"),
            ))
        }),
    ));
    variants.push((
        "100,000 levels of { in the TOML".into(),
        bc(|d| {
            Some((
                format!("deep = {}\n", nested("{a = ", "}", 100_000)),
                None,
                d.join("fitd.toml"),
            ))
        }),
    ));
    variants.push((
        "[hand] shape_file = 100,000 levels of [".into(),
        bc(|d| {
            let p = put(d, "shape.json", nested("[", "]", 100_000).as_bytes());
            Some((format!("[hand]\nshape_file = {:?}\n", s(&p)), None, p))
        }),
    ));
    variants.push((
        "inline rig width = height = 100000".into(),
        bc(|d| Some((String::new(), None, d.join("fitd.toml")))),
    ));
    for kind in ["a FIFO", "a symlink to /dev/zero", "a directory"] {
        variants.push((
            format!("inline extrinsics = {kind}"),
            bc(move |d| {
                let p = special(d, kind, "extrinsics.yml")?;
                Some((String::new(), None, p))
            }),
        ));
    }
    let orig_ext = s(&f
        .dex
        .join("calibration")
        .join(format!("extrinsics_{EXT_NAME}"))
        .join("extrinsics.yml"));
    for (label, make) in &variants {
        for daemon in [false, true] {
            let who = if daemon { "dexrig-fitd" } else { "dexrig fit" };
            let name = format!("{who} --config: {label}");
            let d = case_dir(&name);
            let Some((extra, mesh, named)) = make(&d) else {
                continue;
            };
            let mut text = config_with(&extra, mesh.as_deref());
            if label.starts_with("inline rig width") {
                text = text.replace(
                    &format!("width = {W}\nheight = {H}\n"),
                    "width = 100000\nheight = 100000\n",
                );
                assert!(text.contains("width = 100000"));
            }
            if label.starts_with("inline extrinsics") {
                text = text.replace(&format!("{orig_ext:?}"), &format!("{:?}", s(&named)));
            }
            let cfg = put(&d, "fitd.toml", text.as_bytes());
            let mut c = if daemon {
                Case::new(&name, &fitd_bin(), &d, Expect::Refused)
                    .args(os([&"--config", &cfg, &"--seconds", &"3", &"--no-log"]))
                    .args(["--rig".to_owned(), rig_id()])
                    .bound(BOUND_RIG)
            } else {
                Case::new(&name, &dexrig(), &d, Expect::Refused).args(os([
                    &"fit",
                    &f.raw,
                    &"--config",
                    &cfg,
                    &"--out",
                    &d.join("fit.mcap"),
                ]))
            };
            c = c.names(&named);
            if label.contains("char device") {
                c = c.device(named.file_name().unwrap().to_str().unwrap());
            }
            cases.push(c);
        }
    }
    // The daemon's --summary-json (written at exit) as a char device, a FIFO, a directory.
    for kind in ["a char device", "a FIFO", "a directory"] {
        let name = format!("dexrig-fitd --summary-json = {kind}");
        let d = case_dir(&name);
        let Some(p) = special(&d, kind, "summary.json") else {
            skip(&name, "mknod not allowed");
            continue;
        };
        let cfg = put(&d, "fitd.toml", config_with("", None).as_bytes());
        let mut c = Case::new(&name, &fitd_bin(), &d, Expect::Refused)
            .args(os([
                &"--config",
                &cfg,
                &"--seconds",
                &"2",
                &"--no-log",
                &"--summary-json",
                &p,
            ]))
            .args(["--rig".to_owned(), rig_id()])
            .names(&p)
            .bound(BOUND_RIG);
        if kind == "a char device" {
            c = c.device("summary.json");
        }
        cases.push(c);
    }
    run_group("configurations", cases);
}

/// `dexrig eval --models-info` with hostile symmetries: 100,000 continuous ones, 100,000
/// discrete ones, a non-rigid (2·I) one, a reflection, a zero axis, NaN; and `--plot` into
/// a folder.
#[test]
fn eval_hostile_models_info() {
    let f = fixture();
    let mut cases = Vec::new();
    let id = YCB_ID;
    let mut variants: Vec<(&str, String, Expect, Vec<&str>)> = Vec::new();
    let many_cont: Vec<String> = (0..100_000)
        .map(|i| {
            let a = f64::from(i) * 0.001;
            format!(
                "{{\"axis\": [{:.6}, {:.6}, 1.0], \"offset\": [0, 0, 0]}}",
                a.sin(),
                a.cos()
            )
        })
        .collect();
    variants.push((
        "100,000 symmetries_continuous",
        format!(
            "{{\"{id}\": {{\"symmetries_continuous\": [{}]}}}}",
            many_cont.join(",")
        ),
        Expect::Either,
        vec![],
    ));
    let many_disc: Vec<String> = (0..100_000)
        .map(|i| {
            let a = f64::from(i) * 2.0 * std::f64::consts::PI / 100_000.0;
            let (c, sn) = (a.cos(), a.sin());
            format!(
                "[{c}, {}, 0, 0, {sn}, {c}, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]",
                -sn
            )
        })
        .collect();
    variants.push((
        "100,000 symmetries_discrete",
        format!(
            "{{\"{id}\": {{\"symmetries_discrete\": [{}]}}}}",
            many_disc.join(",")
        ),
        Expect::Either,
        vec![],
    ));
    for (label, m) in [
        (
            "a 2·I (non-rigid) symmetry",
            "[2, 0, 0, 0, 0, 2, 0, 0, 0, 0, 2, 0, 0, 0, 0, 1]",
        ),
        (
            "a reflection symmetry",
            "[-1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]",
        ),
        (
            "a 1e300 symmetry",
            "[1e300, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]",
        ),
        (
            "a 15-value symmetry",
            "[1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0]",
        ),
    ] {
        variants.push((
            label,
            format!("{{\"{id}\": {{\"symmetries_discrete\": [{m}]}}}}"),
            Expect::Refused,
            vec!["symmetries_discrete"],
        ));
    }
    variants.push((
        "a continuous symmetry with a zero axis",
        format!("{{\"{id}\": {{\"symmetries_continuous\": [{{\"axis\": [0, 0, 0], \"offset\": [0, 0, 0]}}]}}}}"),
        Expect::Refused,
        vec!["symmetries_continuous"],
    ));
    variants.push((
        "a continuous symmetry with a 1e300 offset",
        format!("{{\"{id}\": {{\"symmetries_continuous\": [{{\"axis\": [0, 0, 1], \"offset\": [1e300, 0, 0]}}]}}}}"),
        Expect::Either,
        vec![],
    ));
    variants.push(("not JSON", "{\"1\": [".into(), Expect::Refused, vec![]));
    variants.push((
        "100,000 levels of [",
        nested("[", "]", 100_000),
        Expect::Refused,
        vec![],
    ));
    for (label, text, expect, also) in variants {
        let name = format!("eval --models-info {label}");
        let d = case_dir(&name);
        let info = put(&d, "models_info.json", text.as_bytes());
        let mut c = Case::new(&name, &dexrig(), &d, expect)
            .args(os([
                &"eval",
                &f.fit,
                &"--truth",
                &f.raw,
                &"--models-info",
                &info,
            ]))
            .names(&info);
        for a in also {
            c = c.also(&[a]);
        }
        cases.push(c);
    }
    let d = case_dir("eval plot dir");
    let p = subdir(&d, "plots");
    cases.push(
        Case::new("eval --plot = a directory", &dexrig(), &d, Expect::Refused)
            .args(os([&"eval", &f.fit, &"--plot", &p]))
            .names(&p),
    );
    run_group("eval --models-info", cases);
}

#[test]
fn struct_debug_finds_debug_dumps() {
    assert_eq!(
        struct_debug("budget breached: Nodes { nodes: 250001 } at line 1").as_deref(),
        Some("Nodes { nodes:")
    );
    assert_eq!(
        struct_debug("x: Os { code: 2, kind: NotFound }").as_deref(),
        Some("Os { code:")
    );
    assert_eq!(struct_debug("the file {a: {a: } is bad"), None);
    assert_eq!(struct_debug("error: /tmp/x: no such file"), None);
}
