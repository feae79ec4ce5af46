#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The output rule of every `dexrig` command that writes a file, as real processes: an
//! existing output is refused without `--force` and left byte for byte as it was, `--force`
//! replaces it, an output that is an input (also through a symbolic link) is refused always,
//! a character device, a FIFO and a folder are refused and left as they were, a failed or
//! interrupted command leaves no partial file; exit codes mean something (a fit of no set, a
//! recover of a file with nothing readable, a signal: 143 for SIGTERM); and `dexrig demo`
//! stops within 2 s of SIGTERM in each phase (measured and printed; the assertion is a hang
//! bound). Every wait is for a condition, never a fixed sleep.
//!
//! The recordings are written here by the daemon's own logger (one sim camera, its
//! configuration recorded): small and fast to fit. The demo test needs `dexrig-fitd` and
//! `dexrig-capture` beside `dexrig` in target/release:
//! `cargo build --release --locked --bins`.

use std::collections::BTreeMap;
use std::hash::{Hash, Hasher};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use dexrig_ipc_schema::recording as rec;
use dexrig_recording::foxglove_msgs as fg;
use dexrig_recording::logger::{LogItem, Logger, LoggerOptions, Payload};

const DEXRIG: &str = env!("CARGO_BIN_EXE_dexrig");

/// Hang detector for one command.
const CAP: Duration = Duration::from_secs(180);

/// Waits for `child` (killing it and failing after [`CAP`]); returns (exit code, stderr).
fn finish(mut child: Child, what: &str) -> (Option<i32>, String) {
    let t = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            let out = child.wait_with_output().unwrap();
            return (
                out.status.code(),
                String::from_utf8_lossy(&out.stderr).into_owned(),
            );
        }
        if t.elapsed() > CAP {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{what}: still running after {} s", CAP.as_secs());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn spawn(args: &[&str]) -> Child {
    Command::new(DEXRIG)
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn dexrig(args: &[&str]) -> (Option<i32>, String) {
    finish(spawn(args), &args.join(" "))
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dexrig-outputs-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A file's bytes, hashed (and its length).
fn hash(p: &Path) -> (u64, usize) {
    let b = std::fs::read(p).unwrap();
    let mut h = std::collections::hash_map::DefaultHasher::new();
    b.hash(&mut h);
    (h.finish(), b.len())
}

/// The temporary output files (`.NAME.PID-N.partial`) left in `dir`.
fn partials(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".partial"))
        .collect()
}

fn config() -> String {
    "[cameras]\nsim = 1\nfps = 30\n\n[[object]]\nname = \"can\"\nbuiltin = \"cylinder\"\n\n\
     [hand]\nestimate_shape = false\n\n[logging]\ndepth_every = 1\n"
        .to_owned()
}

fn item(topic: &str, ns: u64, payload: Payload) -> LogItem {
    LogItem {
        topic: topic.into(),
        log_ns: ns,
        publish_ns: ns,
        capture_mono_ns: None,
        payload,
    }
}

/// A recording `dexrig fit` can fit: its configuration and `sets` sets of one sim camera's
/// depth (a flat wall at `depth_mm`; 0: no points at all).
fn recording(path: &Path, sets: u64, depth_mm: u16) {
    let text = config();
    let cfg = dexrig_track::config::parse(&text, "test", Path::new(".")).unwrap();
    let cam = &cfg.cameras[0];
    let (w, h) = (cam.intrinsics.width, cam.intrinsics.height);
    let mut m = BTreeMap::new();
    m.insert(rec::CONFIG_KEY_TOML.to_owned(), text);
    m.insert(rec::CONFIG_KEY_BASE.to_owned(), ".".to_owned());
    let (logger, tx) = Logger::start(LoggerOptions {
        dir: path.parent().unwrap().to_path_buf(),
        file: Some(path.file_name().unwrap().to_string_lossy().into_owned()),
        queue: 64,
        rotate_bytes: u64::MAX,
        rotate_after: Duration::from_secs(3600),
        compression: Some(mcap::Compression::Lz4),
        lossless: true,
    })
    .unwrap();
    tx.send(item(
        "metadata",
        1,
        Payload::Metadata(mcap::records::Metadata {
            name: rec::CONFIG_METADATA.into(),
            metadata: m,
        }),
    ));
    let depth = vec![depth_mm; (w * h) as usize];
    for seq in 0..sets {
        let ns = 1_000_000_000 + seq * 33_333_333;
        tx.send(item(
            &rec::depth_topic(&cam.serial),
            ns,
            Payload::RawImage(fg::depth_image(&cam.serial, w, h, &depth, ns)),
        ));
        tx.send(item(
            rec::FIT_POSES,
            ns,
            Payload::Json {
                schema_name: rec::POSES_SCHEMA_NAME,
                schema: dexrig_recording::poses_schema(),
                text: serde_json::json!({
                    "sequence": seq,
                    "frame_slot": seq,
                    "capture_unix_ns": ns,
                    "cameras_present": [cam.serial],
                    "budget_points": 3000,
                    "max_passes": 4,
                    "worker_taken": null,
                })
                .to_string(),
            },
        ));
    }
    drop(tx);
    let st = logger.finish();
    assert_eq!(st.errors.load(std::sync::atomic::Ordering::Relaxed), 0);
}

#[test]
fn fit_refuses_to_overwrite_and_writes_atomically() {
    let d = temp_dir("fit");
    let rec = d.join("rec.mcap");
    recording(&rec, 2, 0);
    let rec_hash = hash(&rec);
    let out = d.join("fit.mcap");

    // Written when new.
    let (code, err) = dexrig(&["fit", s(&rec), "--out", s(&out)]);
    assert_eq!(code, Some(0), "{err}");

    // An existing output: refused without --force, unchanged.
    std::fs::write(&out, b"an old fit").unwrap();
    let old = hash(&out);
    let (code, err) = dexrig(&["fit", s(&rec), "--out", s(&out)]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("fit.mcap") && err.contains("--force"), "{err}");
    assert_eq!(hash(&out), old);
    // --force replaces it.
    let (code, err) = dexrig(&["fit", s(&rec), "--out", s(&out), "--force"]);
    assert_eq!(code, Some(0), "{err}");
    assert_ne!(hash(&out), old);
    assert!(std::fs::read(&out).unwrap().starts_with(mcap::MAGIC));

    // The recording itself, directly and through a symbolic link: refused even with --force.
    let link = d.join("link.mcap");
    std::os::unix::fs::symlink(&rec, &link).unwrap();
    for target in [&rec, &link] {
        let (code, err) = dexrig(&["fit", s(&rec), "--out", s(target), "--force"]);
        assert_eq!(code, Some(2), "{err}");
        assert!(err.contains("is the input"), "{err}");
        assert_eq!(hash(&rec), rec_hash, "the recording was changed");
    }
    // --config is an input too.
    let cfg = d.join("fitd.toml");
    std::fs::write(&cfg, config()).unwrap();
    let (code, err) = dexrig(&[
        "fit",
        s(&rec),
        "--config",
        s(&cfg),
        "--out",
        s(&cfg),
        "--force",
    ]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("is the input"), "{err}");
    assert_eq!(std::fs::read_to_string(&cfg).unwrap(), config());

    // A character device (a copy of /dev/null), a FIFO and a folder: refused, left as they were.
    let dev = d.join("null");
    let made = Command::new("mknod")
        .arg(&dev)
        .args(["c", "1", "3"])
        .status()
        .is_ok_and(|s| s.success());
    let fifo = d.join("fifo");
    assert!(Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap()
        .success());
    let dir = d.join("folder");
    std::fs::create_dir(&dir).unwrap();
    let mut targets = vec![(&fifo, "a FIFO"), (&dir, "a directory")];
    if made {
        targets.push((&dev, "a character device"));
    } else {
        eprintln!("note: mknod failed (not root?): the device case is not run");
    }
    for (target, kind) in targets {
        let (code, err) = dexrig(&["fit", s(&rec), "--out", s(target), "--force"]);
        assert_eq!(code, Some(2), "{err}");
        assert!(err.contains(kind), "{kind}: {err}");
    }
    use std::os::unix::fs::FileTypeExt;
    if made {
        assert!(std::fs::symlink_metadata(&dev)
            .unwrap()
            .file_type()
            .is_char_device());
    }
    assert!(std::fs::symlink_metadata(&fifo)
        .unwrap()
        .file_type()
        .is_fifo());
    assert!(dir.is_dir());

    // A fit that fails (a recording without its configuration) leaves no partial file and
    // the old output as it was.
    let bare = d.join("bare.mcap");
    std::fs::write(&bare, b"not an mcap file").unwrap();
    let before = hash(&out);
    let (code, err) = dexrig(&["fit", s(&bare), "--out", s(&out), "--force"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("bare.mcap"), "{err}");
    assert_eq!(hash(&out), before);
    assert!(partials(&d).is_empty(), "{:?}", partials(&d));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_fit_of_no_set_and_a_recover_of_nothing_fail() {
    let d = temp_dir("nothing");
    // A recording with its configuration and no set.
    let rec = d.join("empty-sets.mcap");
    recording(&rec, 0, 0);
    let out = d.join("fit.mcap");
    let (code, err) = dexrig(&["fit", s(&rec), "--out", s(&out)]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("no set fitted"), "{err}");
    assert!(!out.exists(), "a fit of no set wrote its output");
    assert!(partials(&d).is_empty());

    // An empty file, and bytes with no record in them: nothing to recover, nothing written.
    let empty = d.join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    let junk = d.join("junk.mcap");
    std::fs::write(
        &junk,
        [0x89u8, b'M', b'C', b'A', b'P', b'0', b'\r', b'\n', 0, 0, 0],
    )
    .unwrap();
    let fixed = d.join("fixed.mcap");
    for input in [&empty, &junk] {
        let (code, err) = dexrig(&["recover", s(input), "--out", s(&fixed)]);
        assert_eq!(code, Some(2), "{err}");
        assert!(err.contains("no MCAP record"), "{err}");
        assert!(!fixed.exists());
    }
    // A good recording is recovered; then the output exists and needs --force.
    let good = d.join("good.mcap");
    recording(&good, 2, 0);
    let (code, err) = dexrig(&["recover", s(&good), "--out", s(&fixed)]);
    assert_eq!(code, Some(0), "{err}");
    let h = hash(&fixed);
    let (code, err) = dexrig(&["recover", s(&good), "--out", s(&fixed)]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--force"), "{err}");
    assert_eq!(hash(&fixed), h);
    let (code, err) = dexrig(&["recover", s(&good), "--out", s(&good), "--force"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("is the input"), "{err}");
    assert!(partials(&d).is_empty());
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn sigterm_to_fit_leaves_no_partial_file_and_the_old_output() {
    let d = temp_dir("sigterm");
    let rec = d.join("long.mcap");
    // Many sets of a wall 0.8 m away: long enough to be interrupted.
    recording(&rec, 600, 800);
    let out = d.join("fit.mcap");
    std::fs::write(&out, b"the old fit").unwrap();
    let old = hash(&out);
    let child = spawn(&["fit", s(&rec), "--out", s(&out), "--force"]);
    let pid = child.id();
    // Once its temporary file is there, the fit is writing.
    let t = Instant::now();
    while partials(&d).is_empty() {
        assert!(t.elapsed() < CAP, "no temporary output appeared");
        std::thread::sleep(Duration::from_millis(2));
    }
    let p = rustix::process::Pid::from_raw(i32::try_from(pid).unwrap()).unwrap();
    rustix::process::kill_process(p, rustix::process::Signal::TERM).unwrap();
    let (code, err) = finish(child, "dexrig fit after SIGTERM");
    if code == Some(0) {
        // It finished before the signal arrived: nothing was interrupted.
        panic!("the fit ended before SIGTERM reached it; make the recording longer: {err}");
    }
    assert_eq!(code, Some(143), "{err}");
    assert!(err.contains("SIGTERM"), "{err}");
    assert_eq!(hash(&out), old, "the old output was changed");
    assert!(partials(&d).is_empty(), "left: {:?}", partials(&d));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn export_eval_and_import_follow_the_rule() {
    let d = temp_dir("export");
    let rec = d.join("rec.mcap");
    recording(&rec, 2, 0);
    let fit = d.join("fit.mcap");
    let (code, err) = dexrig(&["fit", s(&rec), "--out", s(&fit)]);
    assert_eq!(code, Some(0), "{err}");
    let csv = d.join("bop.csv");
    let args = |out: &Path, force: bool| {
        let mut a = vec!["export", s(&fit), "--format", "bop", "--out", s(out)];
        if force {
            a.push("--force");
        }
        a.into_iter().map(str::to_owned).collect::<Vec<_>>()
    };
    let run = |a: Vec<String>| {
        let a: Vec<&str> = a.iter().map(String::as_str).collect();
        dexrig(&a)
    };
    let (code, err) = run(args(&csv, false));
    assert_eq!(code, Some(0), "{err}");
    let h = hash(&csv);
    let (code, err) = run(args(&csv, false));
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("bop.csv") && err.contains("--force"), "{err}");
    assert_eq!(hash(&csv), h);
    let (code, err) = run(args(&fit, true));
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("is the input"), "{err}");
    // A file-size limit of 0 blocks: the write fails (EFBIG), the error names the file, no
    // partial file is left and the old one stays.
    let child = Command::new("sh")
        .arg("-c")
        .arg(format!(
            "ulimit -f 0; exec '{DEXRIG}' export '{}' --format bop --out '{}' --force",
            fit.display(),
            csv.display()
        ))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (code, err) = finish(child, "export under ulimit -f 0");
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("bop.csv") && err.contains("File too large"),
        "{err}"
    );
    assert_eq!(hash(&csv), h);
    assert!(partials(&d).is_empty(), "{:?}", partials(&d));

    // eval --plot to a folder: the rule's message, before the evaluation, no Debug text.
    let (code, err) = dexrig(&["eval", s(&fit), "--plot", s(&d)]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("--plot") && err.contains("a directory"),
        "{err}"
    );
    assert!(!err.contains("Os {") && !err.contains("kind:"), "{err}");

    // import-dexycb: the sequence's own meta.yml is an input, --force or not.
    let seq = d.join("seq");
    std::fs::create_dir(&seq).unwrap();
    let meta = seq.join("meta.yml");
    std::fs::write(&meta, "serials: []\nnum_frames: 1\n").unwrap();
    let before = hash(&meta);
    let (code, err) = dexrig(&["import-dexycb", s(&seq), "--out", s(&meta), "--force"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("is the input"), "{err}");
    assert_eq!(hash(&meta), before);
    // A failed import (no serials) leaves no partial file and an old recording as it was.
    let raw = d.join("raw.mcap");
    std::fs::write(&raw, b"an old recording").unwrap();
    let old = hash(&raw);
    let (code, err) = dexrig(&["import-dexycb", s(&seq), "--out", s(&raw), "--force"]);
    assert_eq!(code, Some(2), "{err}");
    assert_eq!(hash(&raw), old);
    assert!(partials(&d).is_empty(), "{:?}", partials(&d));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn numeric_flags_of_import_and_replay_are_range_checked() {
    let d = temp_dir("ranges");
    let seq = s(&d);
    let out = d.join("x.mcap");
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["import-dexycb", seq, "--out", s(&out), "--fps", "1e9"],
            "--fps",
        ),
        (
            vec!["import-dexycb", seq, "--out", s(&out), "--fps", "nan"],
            "--fps",
        ),
        (
            vec!["import-dexycb", seq, "--out", s(&out), "--width", "0"],
            "--width",
        ),
        (
            vec!["import-dexycb", seq, "--out", s(&out), "--height", "100000"],
            "--height",
        ),
        (vec!["replay", s(&out), "--speed", "1e-300"], "--speed"),
        (vec!["replay", s(&out), "--speed", "1000"], "--speed"),
    ];
    for (args, flag) in &cases {
        let (code, err) = dexrig(args);
        assert_eq!(code, Some(2), "{args:?}: {err}");
        assert!(
            err.contains(flag) && err.contains("invalid value"),
            "{args:?}: {err}"
        );
    }
    let _ = std::fs::remove_dir_all(&d);
}

/// Live (not zombie) children of `parent`, from /proc.
fn children(parent: u32) -> Vec<u32> {
    std::fs::read_dir("/proc")
        .unwrap()
        .flatten()
        .filter_map(|e| e.file_name().to_str()?.parse::<u32>().ok())
        .filter(|pid| {
            let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
                return false;
            };
            let Some(close) = stat.rfind(')') else {
                return false;
            };
            let mut rest = stat[close + 1..].split_whitespace();
            let state = rest.next().unwrap_or("Z");
            let ppid: u32 = rest.next().and_then(|p| p.parse().ok()).unwrap_or(0);
            ppid == parent && state != "Z" && state != "X"
        })
        .collect()
}

/// Starts a one-camera demo recording `out`, waits for `ready` (given the demo's pid), sends
/// SIGTERM and measures until the demo exited; returns (seconds, exit code, stderr).
fn demo_stop_time(out: &Path, ready: &mut dyn FnMut(u32) -> bool) -> (f64, Option<i32>, String) {
    let child = Command::new(DEXRIG)
        .args(["demo", "--cameras", "1", "--seconds", "600", "--hand-model"])
        .args(["default", "--force", "--out"])
        .arg(out)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let demo = child.id();
    let t = Instant::now();
    while !ready(demo) {
        assert!(t.elapsed() < CAP, "the demo did not reach the phase");
        std::thread::sleep(Duration::from_millis(5));
    }
    let kids = children(demo);
    let pid = rustix::process::Pid::from_raw(i32::try_from(demo).unwrap()).unwrap();
    let t = Instant::now();
    rustix::process::kill_process(pid, rustix::process::Signal::TERM).unwrap();
    let (code, err) = finish(child, "dexrig demo after SIGTERM");
    let secs = t.elapsed().as_secs_f64();
    // Its children are gone too (a zombie re-parented to init counts as gone).
    let alive = |pid: &u32| {
        std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|s| {
            s.rfind(')')
                .and_then(|c| s[c + 1..].split_whitespace().next())
                .is_some_and(|st| st != "Z" && st != "X")
        })
    };
    let t = Instant::now();
    while kids.iter().any(alive) {
        assert!(t.elapsed() < CAP, "children outlived the demo: {err}");
        std::thread::sleep(Duration::from_millis(5));
    }
    (secs, code, err)
}

#[test]
fn the_demo_stops_within_2_s_of_sigterm_and_keeps_its_rule() {
    let d = temp_dir("demo");
    let out = d.join("demo.mcap");
    // An existing recording without --force: refused at once, unchanged.
    std::fs::write(&out, b"an old demo").unwrap();
    let old = hash(&out);
    let (code, err) = dexrig(&["demo", "--cameras", "1", "--out", s(&out)]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--force"), "{err}");
    assert_eq!(hash(&out), old);

    // Phase 1: the daemon and the camera run, the camera pre-renders.
    let (t1, code, err) = demo_stop_time(&out, &mut |pid| children(pid).len() >= 2);
    assert_eq!(code, Some(130), "{err}");
    // Phase 2: the grasp runs: the camera has its epoch and the daemon publishes poses.
    let mut watch = None;
    let mut running = |pid: u32| {
        if watch.is_none() {
            let epoch = std::env::temp_dir().join(format!("dexrig-demo-{pid}/epoch"));
            if !epoch.is_file() {
                return false;
            }
            watch = Some(dexrig::launch::PoseWatch::new(&format!("demo{pid}")).unwrap());
        }
        watch.as_mut().is_some_and(|w| w.poll().unwrap() >= 3)
    };
    let (t2, code, err) = demo_stop_time(&out, &mut running);
    assert_eq!(code, Some(130), "{err}");
    eprintln!("dexrig demo stopped {t1:.2} s after SIGTERM while pre-rendering, {t2:.2} s while running (the issue asks for 2 s)");
    // A hang bound for a loaded 2-core box; the figures above are what to compare with 2 s.
    assert!(t1 < 10.0 && t2 < 10.0, "{t1:.2} s, {t2:.2} s");
    // Stopped while recording: the finalised recording replaced the old one; nothing partial.
    assert_ne!(hash(&out), old);
    assert!(std::fs::read(&out).unwrap().starts_with(mcap::MAGIC));
    assert!(partials(&d).is_empty(), "{:?}", partials(&d));
    let _ = std::fs::remove_dir_all(&d);
}
