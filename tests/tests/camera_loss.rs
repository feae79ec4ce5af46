#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Camera loss: one capture process is killed mid-run. The daemon keeps tracking with the
//! other seven, marks the sets that lack it, and takes it back when it is restarted. Each
//! phase lasts until the daemon has published the sets it is about (waited for as pose
//! messages, however long this machine takes), not for a fixed time.

use std::time::Duration;

use dexrig::launch::{RigRun, RigSpec};

const TIMEOUT: Duration = Duration::from_secs(240);

#[test]
fn a_killed_camera_gives_marked_partial_sets_and_rejoins_when_restarted() {
    let work = std::env::temp_dir().join(format!("dexrig-loss-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&work);
    let mcap = work.join("loss.mcap");
    let spec = RigSpec {
        extra_config: "depth = false\n".into(),
        ..RigSpec::sim("loss", work.clone(), Some(mcap.clone())).unwrap()
    };
    let mut run = RigRun::start(spec, Duration::from_millis(500)).unwrap();
    let mut watch = run.watch_poses().unwrap();
    let sim03 = RigRun::camera_bit(3);
    let all = (1u64 << 8) - 1;
    let mut n = 0;
    run.wait_for_poses(&mut watch, "25 sets with all 8 cameras", TIMEOUT, |p| {
        n += u32::from(p.cameras_present == all);
        n >= 25
    })
    .unwrap();
    run.kill_camera(3);
    let mut n = 0;
    run.wait_for_poses(&mut watch, "35 sets of the other seven", TIMEOUT, |p| {
        n += u32::from(p.cameras_present == all & !sim03);
        n >= 35
    })
    .unwrap();
    // The restarted camera pre-renders its loop before it publishes again: wait for it.
    run.start_camera(3).unwrap();
    let mut n = 0;
    run.wait_for_poses(&mut watch, "35 sets with sim03 back", TIMEOUT, |p| {
        n += u32::from(p.cameras_present & sim03 != 0);
        n >= 35
    })
    .unwrap();
    let s = run.stop().unwrap();
    eprintln!("{}", serde_json::to_string_pretty(&s).unwrap());

    // Sets without sim03 were marked, and more than any other camera missed.
    let m3 = s.camera_missing["sim03"];
    assert!(m3 >= 35, "{:?}", s.camera_missing);
    for (serial, n) in &s.camera_missing {
        if serial != "sim03" {
            assert!(*n < m3, "{serial} missing from {n} sets, sim03 from {m3}");
        }
    }
    assert!(s.framesets_partial >= 35);
    // Tracking went on through the loss.
    assert!(s.object_add_s_mm.mean < 3.0, "{:?}", s.object_add_s_mm);
    assert!(s.hand_mpjpe_mm.mean < 6.0, "{:?}", s.hand_mpjpe_mm);

    // Per fitted set, from the recording: sim03 present, then missing (with the others
    // there), then present again; present and missing always split the eight cameras.
    let poses = dexrig_e2e::fit_poses(&mcap);
    assert_eq!(
        poses.len() as u64
            + s.log_dropped_by_topic
                .get("/fit/poses")
                .copied()
                .unwrap_or(0),
        s.frames
    );
    let mut phases: Vec<bool> = Vec::new(); // per fitted set: sim03 present
    let mut seven_camera_sets = 0;
    for p in &poses {
        let mut both: Vec<&String> = p.cameras_present.iter().chain(&p.cameras_missing).collect();
        both.sort();
        both.dedup();
        assert_eq!(both.len(), 8, "{p:?}");
        assert_eq!(
            p.cameras_present.len() + p.cameras_missing.len(),
            8,
            "{p:?}"
        );
        let has3 = p.cameras_present.iter().any(|c| c == "sim03");
        if !has3 && p.cameras_present.len() == 7 {
            seven_camera_sets += 1;
        }
        if !has3 {
            assert!(p.cameras_missing.iter().any(|c| c == "sim03"), "{p:?}");
        }
        phases.push(has3);
    }
    // The loss: the longest run of sets without sim03 (a frame late under load may make a
    // single set without it elsewhere).
    let (mut best, mut start, mut run_len) = ((0, 0), 0, 0);
    for (k, has3) in phases.iter().enumerate() {
        if *has3 {
            run_len = 0;
        } else {
            if run_len == 0 {
                start = k;
            }
            run_len += 1;
            if run_len > best.1 {
                best = (start, run_len);
            }
        }
    }
    let (loss_start, loss_len) = best;
    // The watch saw at least this many of each phase (its queue may have dropped some).
    assert!(loss_len >= 35, "loss lasted {loss_len} sets");
    let before = phases[..loss_start].iter().filter(|p| **p).count();
    assert!(before >= 25, "sim03 in only {before} sets before the kill");
    let after = phases[loss_start + loss_len..]
        .iter()
        .filter(|p| **p)
        .count();
    assert!(
        after >= 35,
        "only {after} sets with sim03 after the restart"
    );
    assert!(
        seven_camera_sets >= 35,
        "{seven_camera_sets} sets tracked on the other seven"
    );
    let _ = std::fs::remove_dir_all(&work);
}
