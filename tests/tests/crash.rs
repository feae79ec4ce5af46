#![allow(clippy::unwrap_used, clippy::expect_used)]
//! A daemon killed with SIGKILL mid-run leaves a recording without summary or footer. The
//! logger flushes at least once a second, so an independent linear reader (the Python `mcap`
//! package's NonSeekingReader) recovers all but about the last second: every set published
//! more than 3 s (a flush, plus room for a loaded machine) before the kill is in the file.

use std::time::{Duration, Instant};

use dexrig::launch::{RigRun, RigSpec};

#[test]
fn a_killed_daemon_loses_at_most_about_a_second_of_recording() {
    let work = std::env::temp_dir().join(format!("dexrig-crash-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&work);
    let mcap = work.join("crash.mcap");
    let spec = RigSpec::sim("crash", work.clone(), Some(mcap.clone())).unwrap();
    let mut run = RigRun::start(spec, Duration::from_millis(500)).unwrap();
    let mut watch = run.watch_poses().unwrap();
    // (when, pose messages seen by then)
    let mut seen: Vec<(Instant, u64)> = Vec::new();
    let mut n = 0u64;
    run.wait_for_poses(
        &mut watch,
        "180 pose sets",
        Duration::from_secs(240),
        |_| {
            n += 1;
            seen.push((Instant::now(), n));
            n >= 180
        },
    )
    .unwrap();
    let killed = Instant::now();
    run.kill_daemon();
    drop(run);
    let before = seen
        .iter()
        .rev()
        .find(|(t, _)| killed.duration_since(*t) >= Duration::from_secs(3))
        .map_or(0, |(_, k)| *k);
    let out = std::process::Command::new(dexrig_e2e::python_reader())
        .arg(dexrig_e2e::read_mcap_script())
        .arg("--recover")
        .arg(&mcap)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    eprintln!("{}", r["counts"]);
    let poses = r["counts"]["/fit/poses"].as_u64().unwrap_or(0);
    assert!(
        before > 0,
        "no set was published 3 s before the kill: {n} seen"
    );
    assert!(
        poses >= before,
        "{poses} pose messages recovered; {before} were published 3 s or more before the kill"
    );
    // The depth of a set is queued before its poses, so every recovered set whose depth was
    // recorded (every third by sequence, sim00 in it) has it in the file.
    let expected = r["poses"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| {
            p[0].as_u64().unwrap() % 3 == 0 && p[1].as_array().unwrap().iter().any(|c| c == "sim00")
        })
        .count() as u64;
    let depth = r["counts"]["/cam/sim00/depth"].as_u64().unwrap_or(0);
    assert!(
        expected >= 1 && depth >= expected,
        "{depth} sim00 depth, {expected} expected"
    );
    let _ = std::fs::remove_dir_all(&work);
}
