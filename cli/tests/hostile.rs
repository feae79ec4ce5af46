#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Hostile input to the `dexrig` command line, as real processes: numeric flags outside their
//! ranges are refused naming the flag (`refine --threads 10000` once ran for minutes), a point
//! file from a device without a size (`bench sdf --points /dev/zero` once grew to 22 GB) or over
//! the cap is refused naming the file, errors do not repeat their text, and SIGTERM, SIGINT or
//! SIGHUP to `dexrig demo` stops its daemon and camera processes before it exits (they were
//! left running, re-parented to init). Every wait is a hang detector, not a speed test.
//!
//! The demo test needs `dexrig-fitd` and `dexrig-capture` beside `dexrig` in target/release:
//! `cargo build --release -p dexrig-fitd -p dexrig-capture --bins`.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const DEXRIG: &str = env!("CARGO_BIN_EXE_dexrig");

/// Hang detector for one command.
const CAP: Duration = Duration::from_secs(120);

/// Waits for `child` (killing it and failing after [`CAP`]); returns (exit code, stderr).
fn finish(mut child: Child, what: &str) -> (Option<i32>, String) {
    let t = Instant::now();
    loop {
        if let Some(_status) = child.try_wait().unwrap() {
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
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn dexrig(args: &[&str]) -> (Option<i32>, String) {
    let child = Command::new(DEXRIG)
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    finish(child, &args.join(" "))
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("dexrig-hostile-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn numeric_flags_out_of_range_are_refused_naming_the_flag() {
    let d = temp_dir("flags");
    let p = |f: &str| d.join(f).display().to_string();
    let (scene, models, est, out) = (p("scene"), p("models"), p("est.csv"), p("out.csv"));
    let refine = |threads: &str| {
        vec![
            "refine".to_owned(),
            "--scene-dir".into(),
            scene.clone(),
            "--models".into(),
            models.clone(),
            "--estimates".into(),
            est.clone(),
            "--out".into(),
            out.clone(),
            format!("--threads={threads}"),
        ]
    };
    let pts = p("pts.bin");
    let v = |a: &[&str]| a.iter().map(|s| (*s).to_owned()).collect::<Vec<_>>();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (refine("10000"), "--threads"),
        (refine("0"), "--threads"),
        (
            v(&[
                "bench",
                "sdf",
                "--mesh",
                "builtin:box",
                "--points",
                &pts,
                "--threads",
                "100000",
            ]),
            "--threads",
        ),
        (
            v(&[
                "bench",
                "sdf",
                "--mesh",
                "builtin:box",
                "--points",
                &pts,
                "--passes",
                "1000000000",
            ]),
            "--passes",
        ),
        (
            v(&[
                "bench",
                "sdf",
                "--mesh",
                "builtin:box",
                "--points",
                &pts,
                "--grid",
                "1e-9",
            ]),
            "--grid",
        ),
        (
            v(&[
                "bench",
                "sdf",
                "--mesh",
                "builtin:box",
                "--points",
                &pts,
                "--max-dist",
                "nan",
            ]),
            "--max-dist",
        ),
        (
            v(&[
                "bench",
                "points",
                "--mesh",
                "builtin:box",
                "--count",
                "100000000000",
                "--out",
                &pts,
            ]),
            "--count",
        ),
        (
            v(&[
                "bench",
                "points",
                "--mesh",
                "builtin:box",
                "--count",
                "10",
                "--shell",
                "inf",
                "--out",
                &pts,
            ]),
            "--shell",
        ),
        (v(&["bench", "fit", "--threads", "10000"]), "--threads"),
        (v(&["bench", "fit", "--points", "1000000000"]), "--points"),
        (v(&["bench", "fit", "--frames", "100000000"]), "--frames"),
        (
            v(&["bench", "fit", "--max-iterations", "100000"]),
            "--max-iterations",
        ),
        (v(&["bench", "solve", "--trials", "1000000000"]), "--trials"),
        (v(&["bench", "solve", "--init-deg", "1e9"]), "--init-deg"),
        (v(&["bench", "refine", "--trials", "0"]), "--trials"),
        (v(&["bench", "transport", "--fps", "1e-300"]), "--fps"),
        (v(&["bench", "transport", "--seconds", "1e30"]), "--seconds"),
        (
            v(&["bench", "transport", "--cameras", "100000"]),
            "--cameras",
        ),
        (
            v(&["bench", "sim-render", "--frames", "100000000"]),
            "--frames",
        ),
        (v(&["bench", "latency", "--seconds=-1"]), "--seconds"),
        (v(&["bench", "latency", "--fps", "1e9"]), "--fps"),
        (v(&["bench", "accuracy", "--load", "100000"]), "--load"),
        (
            v(&["bench", "accuracy", "--hand-scale", "50"]),
            "--hand-scale",
        ),
        (v(&["demo", "--seconds", "1e30"]), "--seconds"),
        (v(&["demo", "--cameras", "100"]), "--cameras"),
        (
            v(&["demo", "--offline", "--frames", "1000000000"]),
            "--frames",
        ),
        (v(&["demo", "--depth-every", "0"]), "--depth-every"),
        (
            v(&["fit", &p("rec.mcap"), "--out", &out, "--threads", "10000"]),
            "--threads",
        ),
        (
            v(&["fit", &p("rec.mcap"), "--out", &out, "--from-s", "inf"]),
            "--from-s",
        ),
    ];
    for (args, flag) in &cases {
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        let (code, err) = dexrig(&a);
        assert_eq!(code, Some(2), "{a:?}: {err}");
        assert!(
            err.contains(flag) && !err.contains("panicked"),
            "{a:?}: the error does not name {flag}: {err}"
        );
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_point_file_without_a_size_or_over_the_cap_is_refused_naming_it() {
    // /dev/zero has no size: the reader must stop at its cap, not read until memory runs out.
    // The shell's address-space limit (4 GB) makes an unbounded read fail here instead of
    // taking the machine's memory.
    let run = |points: &str| {
        let child = Command::new("sh")
            .arg("-c")
            .arg(format!(
                "ulimit -v 4000000; exec '{DEXRIG}' bench sdf --mesh builtin:box --points '{points}'"
            ))
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        finish(child, points)
    };
    let (code, err) = run("/dev/zero");
    assert_eq!(code, Some(2), "{err}");
    // Refused as a device (dexrig-files: regular files only), before a byte is read.
    assert!(
        err.contains("/dev/zero") && err.contains("must be a regular file"),
        "{err}"
    );
    // A (sparse) regular file one point over the cap is refused from its size.
    let d = temp_dir("points");
    let big = d.join("big.bin");
    let f = std::fs::File::create(&big).unwrap();
    f.set_len((dexrig::points_io::MAX_POINTS as u64 + 1) * 12)
        .unwrap();
    drop(f);
    let e = dexrig::points_io::read_points(&big)
        .unwrap_err()
        .to_string();
    assert!(e.contains("big.bin") && e.contains("more than"), "{e}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_missing_file_error_does_not_repeat_itself() {
    let path = "/nonexistent/dexrig/points.bin";
    let (code, err) = dexrig(&["bench", "sdf", "--mesh", "builtin:box", "--points", path]);
    assert_eq!(code, Some(2), "{err}");
    let os = std::fs::read(path).unwrap_err().to_string();
    assert_eq!(err.matches(path).count(), 1, "{err}");
    assert_eq!(err.matches(&os).count(), 1, "{err}");
}

/// The live (not exited) children of `parent`, from /proc.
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

/// Running and not a zombie (an exited child the demo has not reaped, or init will).
fn alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|s| {
        s.rfind(')')
            .and_then(|c| s[c + 1..].split_whitespace().next())
            .is_some_and(|st| st != "Z" && st != "X")
    })
}

/// Starts a one-camera demo, waits until its daemon and camera run (and, with `settle`, a
/// while longer, into the run), sends `sig`, and waits until the demo and both children are
/// gone. Returns the demo's exit code and stderr.
fn stop_demo(sig: rustix::process::Signal, settle: Duration) -> (Option<i32>, String) {
    let d = temp_dir("demo");
    let mcap = d.join("demo.mcap");
    let child = Command::new(DEXRIG)
        .args(["demo", "--cameras", "1", "--seconds", "600", "--hand-model"])
        .args(["default", "--out"])
        .arg(&mcap)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let demo = child.id();
    let t = Instant::now();
    let kids = loop {
        let k = children(demo);
        if k.len() >= 2 {
            break k;
        }
        assert!(
            t.elapsed() < CAP,
            "the demo's daemon and camera did not start"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    std::thread::sleep(settle);
    let kids: Vec<u32> = kids.into_iter().chain(children(demo)).collect();
    let pid = rustix::process::Pid::from_raw(i32::try_from(demo).unwrap()).unwrap();
    rustix::process::kill_process(pid, sig).unwrap();
    let (code, err) = finish(child, "dexrig demo after the signal");
    let t = Instant::now();
    while kids.iter().any(|k| alive(*k)) {
        assert!(
            t.elapsed() < CAP,
            "children {:?} still running after the demo exited: {err}",
            kids.iter().filter(|k| alive(**k)).collect::<Vec<_>>()
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = std::fs::remove_dir_all(&d);
    (code, err)
}

#[test]
fn a_stopped_demo_leaves_no_processes_behind() {
    use rustix::process::Signal;
    // While the cameras pre-render, and once the grasp runs.
    for (sig, settle) in [
        (Signal::TERM, Duration::ZERO),
        (Signal::TERM, Duration::from_secs(6)),
        (Signal::INT, Duration::from_secs(3)),
        (Signal::HUP, Duration::ZERO),
    ] {
        let (code, err) = stop_demo(sig, settle);
        assert_eq!(code, Some(130), "{sig:?}: {err}");
        assert!(err.contains("its processes are gone"), "{sig:?}: {err}");
    }
}

#[test]
fn a_killed_demo_leaves_no_processes_behind() {
    // No handler runs on SIGKILL: the daemon and the camera notice through --parent-pid that
    // their launcher is gone and stop on their own (stop_demo waits until both are gone).
    let (code, err) = stop_demo(rustix::process::Signal::KILL, Duration::from_secs(3));
    assert_eq!(code, None, "the demo was SIGKILLed: {err}");
}
