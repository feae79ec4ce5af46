#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The fault matrix, with real processes (8 sim cameras and `dexrig-fitd` under a per-test rig
//! id). Every phase lasts until the daemon has published the sets it is about, however long
//! this machine takes; no time or rate is asserted (times are printed).
//!
//! - The daemon SIGKILLed, then started again: the new one cleans the dead nodes up and gets
//!   READY (the killed daemon's nodes are gone), the running capture processes (same PIDs, never restarted) reconnect and all 8
//!   cameras are seen, poses flow again; the crashed recording is readable up to its last
//!   flush and is not overwritten (the new daemon records beside it).
//! - The daemon SIGSTOPped for 2 s, then SIGCONT: the first set it fits afterwards is a recent
//!   one (slot numbers, not a replayed backlog); it counts the frames it missed (the cameras'
//!   sequence jumps) and the stall (`/diag/stats`, the summary); the cameras were never held
//!   up (their own `late` count stays below the frames the daemon missed).
//! - The daemon started under a file-size limit (RLIMIT_FSIZE, as a full disk): recording
//!   stops with an error naming the file and EFBIG, poses keep coming, and recording resumes
//!   in a new file at the next retry.

use std::time::{Duration, Instant};

use dexrig::launch::{RigRun, RigSpec, Signal};

const TIMEOUT: Duration = Duration::from_secs(240);
const ALL: u64 = (1 << 8) - 1;

#[test]
fn the_daemon_killed_restarted_and_stopped_loses_nothing_it_should_keep() {
    let work = std::env::temp_dir().join(format!("dexrig-faults-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&work);
    let mcap = work.join("faults.mcap");
    let spec = RigSpec::sim("faults", work.clone(), Some(mcap.clone())).unwrap();
    // The daemon first, then the cameras: they converge.
    let mut run = RigRun::start(spec, Duration::from_millis(500)).unwrap();
    let mut watch = run.watch_poses().unwrap();
    let mut n = 0;
    run.wait_for_poses(&mut watch, "60 sets with all 8 cameras", TIMEOUT, |p| {
        n += u32::from(p.cameras_present == ALL);
        n >= 60
    })
    .unwrap();

    // SIGKILL, then a new daemon.
    let (daemon_before, cams_before) = run.pids();
    // Its two nodes, alive.
    assert_eq!(dexrig::launch::nodes_of_pid(daemon_before).unwrap(), (2, 0));
    let killed = Instant::now();
    let seen_before_kill = watch.seen;
    run.kill_daemon();
    let log_len = run.daemon_log().len();
    let ready = run.spawn_daemon().unwrap();
    eprintln!(
        "restart: READY {:.2} s after the new daemon was started ({:.2} s after the kill)",
        ready.as_secs_f64(),
        killed.elapsed().as_secs_f64()
    );
    let new_log = dexrig_e2e::strip_ansi(&run.daemon_log()[log_len..]);
    let reported = new_log
        .lines()
        .find(|l| l.contains("dead iceoryx2 nodes"))
        .map(str::to_owned);
    eprintln!("restart: the new daemon: {reported:?}");
    assert!(reported.is_some(), "{new_log}");
    // The killed daemon's nodes (ingest, tracker) are gone once the new one is READY:
    // cleaned by it, or by any process of the host that started a node meanwhile.
    let (alive, dead) = dexrig::launch::nodes_of_pid(daemon_before).unwrap();
    assert_eq!(
        (alive, dead),
        (0, 0),
        "nodes of the killed daemon {daemon_before} left: {new_log}"
    );
    let mut watch = run.watch_poses().unwrap();
    let mut n = 0;
    let mut last_before = 0;
    run.wait_for_poses(
        &mut watch,
        "60 sets with all 8 cameras from the restarted daemon",
        TIMEOUT,
        |p| {
            last_before = last_before.max(p.frame_slot);
            n += u32::from(p.cameras_present == ALL);
            n >= 60
        },
    )
    .unwrap();
    let (_, cams_after) = run.pids();
    assert_eq!(cams_before, cams_after, "the cameras were restarted");
    for pid in &cams_after {
        assert!(
            std::path::Path::new(&format!("/proc/{pid}")).exists(),
            "camera process {pid} is gone"
        );
    }

    // SIGSTOP for 2 s (the fault), then SIGCONT.
    run.signal_daemon(Signal::STOP);
    std::thread::sleep(Duration::from_secs(2));
    // Everything the watch holds now was published before the stop.
    run.wait_for_poses(&mut watch, "nothing", Duration::ZERO, |p| {
        last_before = last_before.max(p.frame_slot);
        false
    })
    .ok();
    let cont_slot = run.slot_now();
    run.signal_daemon(Signal::CONT);
    // The sets in flight at the stop (the tracker's, the mailbox's) may come out first; then
    // the newest frames, not a backlog: within the subscriber buffer (4 frames) plus margin of
    // the slot due at SIGCONT (the stop lasted about 60 slots).
    let recent = cont_slot.saturating_sub(15);
    let mut old = Vec::new();
    let mut first_after = None;
    run.wait_for_poses(&mut watch, "a recent set after SIGCONT", TIMEOUT, |p| {
        if p.frame_slot >= recent {
            first_after = Some(p.frame_slot);
            return true;
        }
        old.push(p.frame_slot);
        false
    })
    .unwrap();
    let first_after = first_after.unwrap();
    eprintln!(
        "stop: last slot fitted before SIGSTOP {last_before}, slot due at SIGCONT {cont_slot}, in flight at the stop {old:?}, first recent slot fitted after {first_after}"
    );
    assert!(
        old.len() <= 2 && old.iter().all(|s| *s < last_before + 15),
        "after SIGCONT the daemon fitted old slots {old:?} (last before the stop: {last_before}, due at SIGCONT: {cont_slot})"
    );
    assert!(
        first_after > last_before + 30,
        "{first_after} {last_before}"
    );
    let mut n = 0;
    run.wait_for_poses(&mut watch, "90 sets after SIGCONT", TIMEOUT, |p| {
        n += u32::from(p.cameras_present == ALL);
        n >= 90
    })
    .unwrap();
    let s = run.stop().unwrap();
    eprintln!(
        "summary: frames {} received {} missed {} ({:?}) stalls {} set_gap_max_ms {:.0} cameras_seen {}",
        s.frames,
        s.frames_received,
        s.frames_missed,
        s.camera_frames_missed,
        s.stalls,
        s.set_gap_max_ms,
        s.cameras_seen
    );
    assert_eq!(s.cameras_seen, 8);
    assert!(s.stalls >= 1, "the stall was not counted: {s:?}");
    for i in 0..8 {
        let serial = format!("sim{i:02}");
        let missed = s.camera_frames_missed.get(&serial).copied().unwrap_or(0);
        let log = std::fs::read_to_string(work.join(format!("capture{i}.log"))).unwrap();
        let published = dexrig_e2e::log_field(&log, "stopped", "published").unwrap();
        let late = dexrig_e2e::log_field(&log, "stopped", "late").unwrap();
        eprintln!("{serial}: published {published}, late {late}, missed by the daemon {missed}");
        assert!(
            missed > 0,
            "{serial}: the daemon missed no frame while stopped"
        );
        // A camera held up by the stopped daemon would have skipped its slots afterwards.
        assert!(
            late < missed,
            "{serial}: {late} slots late, {missed} frames missed"
        );
    }

    // /diag/stats of the restarted daemon's recording shows the stall.
    let second = work.join("faults-001.mcap");
    assert_eq!(s.mcap_path, second.display().to_string());
    let diag = dexrig_e2e::json_messages(&second, "/diag/stats");
    let stalled = diag
        .iter()
        .find(|d| d["stalls"].as_u64().unwrap_or(0) >= 1)
        .unwrap_or_else(|| panic!("no /diag/stats shows the stall: {:?}", diag.last()));
    eprintln!("diag after the stall: {stalled}");
    assert!(
        stalled["frames_missed"].as_u64().unwrap_or(0) > 0,
        "{stalled}"
    );

    // The crashed recording: not overwritten by the new daemon, and readable (linearly, as
    // `dexrig recover` reads it) up to its last flush.
    let recovered = dexrig_e2e::fit_poses(&mcap).len();
    eprintln!(
        "crashed recording: {recovered} pose sets readable, {seen_before_kill} seen by the watch before the kill"
    );
    assert!(recovered > 0, "nothing readable in {}", mcap.display());
    let _ = std::fs::remove_dir_all(&work);
}

#[test]
fn a_file_size_limit_stops_recording_not_tracking_and_recording_resumes() {
    let work = std::env::temp_dir().join(format!("dexrig-fsize-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&work);
    let mcap = work.join("fsize.mcap");
    let spec = RigSpec {
        cameras: 4,
        // No depth: each file holds many sets before the limit.
        extra_config: "depth = false\n".into(),
        // 32 MiB per file (bash counts 1024-byte blocks), as a disk that fills.
        daemon_wrapper: vec![
            "bash".into(),
            "-c".into(),
            "ulimit -f 32768 && exec \"$0\" \"$@\"".into(),
        ],
        ..RigSpec::sim("fsize", work.clone(), Some(mcap.clone())).unwrap()
    };
    let mut run = RigRun::start(spec, Duration::from_millis(500)).unwrap();
    let mut watch = run.watch_poses().unwrap();
    let err_line = |log: &str| {
        dexrig_e2e::strip_ansi(log)
            .lines()
            .find(|l| l.contains("recording:") && l.contains("File too large"))
            .map(str::to_owned)
    };
    // Until the limit is hit (the daemon keeps publishing meanwhile).
    let mut k = 0u64;
    let mut error = None;
    let log_path = work.join("fitd.log");
    run.wait_for_poses(&mut watch, "the file-size error", TIMEOUT, |_| {
        k += 1;
        if k.is_multiple_of(15) {
            error = err_line(&std::fs::read_to_string(&log_path).unwrap_or_default());
        }
        error.is_some()
    })
    .unwrap();
    let error = error.unwrap();
    eprintln!("{error}");
    assert!(error.contains("fsize.mcap"), "{error}");
    // Poses go on while nothing is recorded, until the next file is open.
    let mut during = 0u64;
    let second = work.join("fsize-001.mcap");
    run.wait_for_poses(&mut watch, "the next file", TIMEOUT, |_| {
        during += 1;
        during.is_multiple_of(15) && second.exists()
    })
    .unwrap();
    let mut n = 0;
    run.wait_for_poses(&mut watch, "60 sets recorded again", TIMEOUT, |_| {
        n += 1;
        n >= 60
    })
    .unwrap();
    let s = run.stop().unwrap();
    eprintln!(
        "fsize: {during} sets fitted between the error and the next file; log_errors {} dropped_error {} files {:?}",
        s.log_errors, s.log_dropped_error, s.mcap_paths
    );
    assert!(during >= 15);
    assert!(s.log_errors >= 1 && s.log_dropped_error >= 1, "{s:?}");
    assert_eq!(s.cameras_seen, 4);
    // The first file was kept (readable to its last flush), and recording resumed in the next.
    assert!(s.mcap_paths.len() >= 2, "{:?}", s.mcap_paths);
    assert!(!dexrig_e2e::fit_poses(&mcap).is_empty());
    assert!(
        !dexrig_e2e::fit_poses(&second).is_empty(),
        "nothing recorded after the retry"
    );
    let _ = std::fs::remove_dir_all(&work);
}
