#![allow(clippy::unwrap_used, clippy::expect_used)]
//! A daemon killed with SIGKILL mid-run leaves a recording without summary or footer. The
//! logger flushes at least once a second, so an independent linear reader (the Python `mcap`
//! package's NonSeekingReader) recovers all but about the last second.

use std::time::Duration;

use dexrig::rig::{sleep_until_monotonic, RigRun, RigSpec};

#[test]
fn a_killed_daemon_loses_at_most_about_a_second_of_recording() {
    let work = std::env::temp_dir().join(format!("dexrig-crash-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&work);
    let mcap = work.join("crash.mcap");
    let spec = RigSpec::sim("crash", work.clone(), Some(mcap.clone())).unwrap();
    let mut run = RigRun::start(spec, Duration::from_millis(500)).unwrap();
    let e = run.epoch_ns();
    sleep_until_monotonic(e + 5_000_000_000);
    run.kill_daemon();
    drop(run);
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
    eprintln!("{r}");
    let poses = r["counts"]["/fit/poses"].as_u64().unwrap_or(0);
    // 5 s at 30 sets/s is 150 sets; a flush a second (plus the set the tracker was on, and
    // a loaded CI box) must leave well over 3 s of them.
    assert!(poses >= 90, "only {poses} pose messages recovered: {r}");
    assert!(
        r["counts"]["/cam/sim00/depth"].as_u64().unwrap_or(0) >= 30,
        "{r}"
    );
    let _ = std::fs::remove_dir_all(&work);
}
