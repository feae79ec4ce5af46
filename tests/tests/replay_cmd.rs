#![allow(clippy::unwrap_used, clippy::expect_used)]
//! `dexrig replay` end to end: a live recording of the sim rig (3 cameras, every set's depth,
//! models started from the sim's truth) is replayed through the rig as processes —
//! `target/release/dexrig replay REC --speed 2 --out OUT --json`, which starts one
//! `dexrig-capture --source replay` per recorded camera and `dexrig-fitd` — and its output is
//! checked against what the program reports and against the recording, read here
//! independently (the Rust `mcap` crate and the Python `mcap` reader): OUT is a complete MCAP,
//! holds one `/fit/poses` per set the daemon says it fitted, every recorded camera took part,
//! every camera published every recorded frame, the sets are recorded sets (their frame
//! slots), and the evaluation against the recorded truth is there. Then SIGTERM to a running
//! `dexrig replay` must stop every process it started and still finalise the output.
//!
//! No time or rate is asserted: the live run stops after a number of fitted sets, the replay
//! is waited on until it exits, and timeouts only guard against hangs.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

use dexrig::launch::{RigRun, RigSpec};

/// Cameras of the live recording.
const CAMERAS: usize = 3;

/// The live recording both tests replay, made once; holding the lock, the tests take turns.
static RECORDING: Mutex<Option<PathBuf>> = Mutex::new(None);

/// Tests of this file that passed: the second removes the shared recording.
static PASSED: AtomicUsize = AtomicUsize::new(0);

fn passed() {
    if PASSED.fetch_add(1, Ordering::SeqCst) + 1 == 2 {
        let _ = std::fs::remove_dir_all(work_dir());
    }
}

fn work_dir() -> PathBuf {
    std::env::temp_dir().join(format!("dexrig-replaycmd-{}", std::process::id()))
}

/// A live run of the sim rig recording every set's depth and the truth, stopped once the
/// daemon has published 45 pose sets.
fn record_live() -> PathBuf {
    let work = work_dir();
    let _ = std::fs::remove_dir_all(&work);
    std::fs::create_dir_all(&work).unwrap();
    let rec = work.join("live.mcap");
    let spec = RigSpec {
        cameras: CAMERAS,
        depth_every: 1,
        // Appended to [logging]: a queue deep enough that a loaded machine's logger falls
        // behind without dropping (checked below), so every fitted set has its depth.
        extra_config: "queue = 4096\n".into(),
        ..RigSpec::sim("replaycmd", work.join("live"), Some(rec.clone())).unwrap()
    };
    let mut run = RigRun::start(spec, Duration::from_millis(500)).unwrap();
    let mut watch = run.watch_poses().unwrap();
    let mut n = 0;
    run.wait_for_poses(&mut watch, "45 pose sets", Duration::from_secs(600), |_| {
        n += 1;
        n >= 45
    })
    .unwrap();
    let s = run.stop().unwrap();
    assert_eq!(
        s.log_dropped_queue, 0,
        "the live run's logger dropped messages ({:?}): the recording is not complete",
        s.log_dropped_by_topic
    );
    assert_eq!(s.init, "truth");
    rec
}

fn recording() -> (MutexGuard<'static, Option<PathBuf>>, PathBuf) {
    let mut g = RECORDING.lock().unwrap_or_else(|e| e.into_inner());
    if g.is_none() {
        *g = Some(record_live());
    }
    let p = g.clone().unwrap();
    (g, p)
}

/// `target/release/dexrig`, next to the capture and daemon binaries.
fn dexrig_bin() -> PathBuf {
    let p = dexrig::launch::find_bin_dir().unwrap().join("dexrig");
    assert!(
        p.is_file(),
        "{} is missing: build it with `cargo build --release --workspace --bins`",
        p.display()
    );
    p
}

/// The Python `mcap` reader's view of a file: whether it has its summary, and per topic the
/// message count.
fn python_view(path: &Path) -> (bool, BTreeMap<String, u64>) {
    let out = Command::new(dexrig_e2e::python_reader())
        .arg(dexrig_e2e::read_mcap_script())
        .arg(path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}: {}",
        path.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let counts = r["topics"]
        .as_object()
        .map(|t| {
            t.iter()
                .map(|(k, v)| (k.clone(), v["count"].as_u64().unwrap_or(0)))
                .collect()
        })
        .unwrap_or_default();
    (r["summary"] == true, counts)
}

/// The serials with depth in a topic count.
fn depth_serials(counts: &BTreeMap<String, u64>) -> Vec<String> {
    counts
        .iter()
        .filter(|(_, n)| **n > 0)
        .filter_map(|(t, _)| {
            t.strip_prefix("/cam/")
                .and_then(|r| r.strip_suffix("/depth"))
                .map(str::to_owned)
        })
        .collect()
}

fn wait_until(what: &str, timeout: Duration, mut cond: impl FnMut() -> bool) {
    let t = Instant::now();
    while !cond() {
        assert!(
            t.elapsed() < timeout,
            "{what}: not reached after {} s",
            timeout.as_secs()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Processes whose parent is `pid` (from /proc).
fn children_of(pid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(p) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(e.path().join("stat")) else {
            continue;
        };
        // "pid (comm) state ppid …": comm may hold spaces, so split after its ')'.
        let Some(rest) = stat.rfind(')').map(|i| &stat[i + 1..]) else {
            continue;
        };
        let ppid = rest.split_whitespace().nth(1).and_then(|x| x.parse().ok());
        if ppid == Some(pid) {
            out.push(p);
        }
    }
    out
}

/// Running (not gone, not a zombie).
fn alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|s| {
        s.rfind(')')
            .and_then(|i| s[i + 1..].split_whitespace().next())
            .is_some_and(|st| st != "Z")
    })
}

#[test]
fn a_live_recording_replayed_through_the_rig_is_fitted_recorded_and_scored() {
    let (_turn, rec) = recording();
    let out = work_dir().join("replayed.mcap");
    let _ = std::fs::remove_file(&out);
    let run = Command::new(dexrig_bin())
        .arg("replay")
        .arg(&rec)
        .args(["--speed", "2", "--out"])
        .arg(&out)
        .arg("--json")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "dexrig replay failed:\n{stderr}");
    let j: serde_json::Value = serde_json::from_slice(&run.stdout)
        .unwrap_or_else(|e| panic!("not JSON ({e}): {}", String::from_utf8_lossy(&run.stdout)));
    eprintln!(
        "replay: {} of {} sets fitted, {} dropped, {} partial",
        j["sets_fitted"], j["recorded_sets"], j["sets_dropped"], j["sets_partial"]
    );

    // The recording, read here.
    let (rec_complete, rec_counts) = python_view(&rec);
    assert!(rec_complete);
    let serials = depth_serials(&rec_counts);
    assert_eq!(serials.len(), CAMERAS, "{rec_counts:?}");
    let rec_poses = dexrig_e2e::fit_poses(&rec);
    let rec_slots: BTreeSet<u64> = rec_poses.iter().map(|p| p.frame_slot).collect();
    let rec_truth = rec_counts.get("/truth/poses").copied().unwrap_or(0);
    assert!(rec_truth > 0, "the live run recorded no truth");

    // What the program says.
    assert_eq!(j["recording"], rec.display().to_string());
    assert_eq!(j["out"], out.display().to_string());
    assert_eq!(j["cameras"], serde_json::json!(serials));
    assert_eq!(j["interrupted"], false);
    assert_eq!(j["config"], "recording");
    assert_eq!(j["init"], "truth", "recorded with --init-from-truth");
    assert_eq!(j["recorded_sets"], rec_poses.len() as u64);
    let fitted = j["sets_fitted"].as_u64().unwrap();
    let dropped = j["sets_dropped"].as_u64().unwrap();
    let daemon = &j["daemon"];
    assert_eq!(daemon["frames"], fitted);
    assert_eq!(daemon["framesets_dropped"], dropped);
    assert_eq!(daemon["framesets_partial"], j["sets_partial"]);
    assert_eq!(
        daemon["framesets"].as_u64(),
        Some(fitted + dropped),
        "every set that went out was fitted or counted as dropped"
    );
    assert_eq!(daemon["cameras_seen"], CAMERAS);
    assert_eq!(daemon["mcap_path"], out.display().to_string());
    assert!(fitted >= 1);
    // Each camera's process published every frame of it the recording holds.
    for s in &serials {
        let recorded = rec_counts[&format!("/cam/{s}/depth")];
        let c = &j["camera_frames"][s];
        assert_eq!(c["recorded"], recorded, "{s}");
        assert_eq!(c["published"], recorded, "{s}: {c}");
    }

    // The output: complete, one /fit/poses per set fitted (unless the logger dropped it,
    // counted), every recorded camera present in some set, and only recorded sets.
    let (complete, counts) = python_view(&out);
    assert!(
        complete,
        "{}: no summary section: not finalised",
        out.display()
    );
    let poses = dexrig_e2e::fit_poses(&out);
    let written = counts.get("/fit/poses").copied().unwrap_or(0);
    assert_eq!(poses.len() as u64, written);
    let logger_dropped = daemon["log_dropped_by_topic"]["/fit/poses"]
        .as_u64()
        .unwrap_or(0);
    assert_eq!(written + logger_dropped, fitted);
    assert_eq!(daemon["log_written_by_topic"]["/fit/poses"], written);
    for s in &serials {
        assert!(
            poses.iter().any(|p| p.cameras_present.contains(s)),
            "camera {s} is in no replayed set"
        );
    }
    // Only recorded sets (a recorded set may go out split in two partial sets, its frames
    // too far apart on a loaded machine, each with the recorded slot; not a count to check).
    for p in &poses {
        assert!(
            rec_slots.contains(&p.frame_slot),
            "set {} has frame slot {}, which the recording does not have",
            p.sequence,
            p.frame_slot
        );
    }

    // Scored against the recording's truth.
    let e = &j["eval"];
    assert!(
        e.is_object(),
        "no evaluation although the recording has truth: {}",
        j["eval_error"]
    );
    assert!(j["eval_error"].is_null());
    assert_eq!(e["recording"], out.display().to_string());
    assert_eq!(e["sets"], poses.len() as u64);
    assert!(
        e["objects"].as_object().is_some_and(|o| !o.is_empty()),
        "{e}"
    );
    assert!(e["hand"].is_object(), "no hand scored: {e}");
    let _ = std::fs::remove_file(&out);
    passed();
}

#[test]
fn sigterm_to_a_replay_stops_every_process_it_started_and_finalises_the_output() {
    let (_turn, rec) = recording();
    let work = work_dir().join("interrupted");
    let out = work_dir().join("interrupted.mcap");
    let _ = std::fs::remove_dir_all(&work);
    let _ = std::fs::remove_file(&out);
    // Slow, so the signal lands mid-replay.
    let mut child = Command::new(dexrig_bin())
        .arg("replay")
        .arg(&rec)
        .args(["--speed", "0.1", "--out"])
        .arg(&out)
        .arg("--work")
        .arg(&work)
        .arg("--json")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Replaying: the epoch is written and every capture process publishes.
    wait_until("the replay running", Duration::from_secs(600), || {
        if let Ok(Some(s)) = child.try_wait() {
            panic!("dexrig replay exited early ({s})");
        }
        work.join("epoch").is_file()
            && (0..CAMERAS).all(|i| {
                std::fs::read_to_string(work.join(format!("capture-sim{i:02}.log")))
                    .is_ok_and(|t| t.contains("publishing"))
            })
    });
    let kids = children_of(child.id());
    assert_eq!(
        kids.len(),
        CAMERAS + 1,
        "the daemon and a process per camera"
    );
    let killed = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let t = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(
            t.elapsed() < Duration::from_secs(300),
            "dexrig replay did not stop after SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    let o = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(status.code(), Some(130), "{stderr}");
    for k in &kids {
        assert!(!alive(*k), "process {k} outlived dexrig replay");
    }
    let j: serde_json::Value =
        serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("not JSON ({e}): {stderr}"));
    assert_eq!(j["interrupted"], true);
    assert!(j["eval"].is_null());
    // The daemon was stopped cleanly: its output is finalised and holds what it fitted.
    let (complete, counts) = python_view(&out);
    assert!(complete, "{}: not finalised", out.display());
    let written = counts.get("/fit/poses").copied().unwrap_or(0);
    let logger_dropped = j["daemon"]["log_dropped_by_topic"]["/fit/poses"]
        .as_u64()
        .unwrap_or(0);
    assert_eq!(written + logger_dropped, j["sets_fitted"].as_u64().unwrap());
    assert!(j["sets_fitted"].as_u64().unwrap() <= j["recorded_sets"].as_u64().unwrap());
    let _ = std::fs::remove_dir_all(&work);
    let _ = std::fs::remove_file(&out);
    passed();
}
