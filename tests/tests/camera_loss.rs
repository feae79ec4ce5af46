#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Camera loss: one capture process is killed mid-run. The daemon keeps tracking with the
//! other seven, marks the sets that lack it, and takes it back when it is restarted.

use std::time::Duration;

use dexrig::rig::{sleep_until_monotonic as wait_until, RigRun, RigSpec};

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
    let e = run.epoch_ns();
    wait_until(e + 2_000_000_000);
    run.kill_camera(3);
    wait_until(e + 5_000_000_000);
    run.start_camera(3).unwrap();
    // The restarted camera pre-renders its loop (a few seconds) before it publishes again.
    wait_until(e + 13_000_000_000);
    let s = run.stop().unwrap();
    eprintln!("{}", serde_json::to_string_pretty(&s).unwrap());

    // Sets without sim03 were marked, none were lost for the others.
    assert!(s.camera_missing["sim03"] >= 30, "{:?}", s.camera_missing);
    for (serial, n) in &s.camera_missing {
        if serial != "sim03" {
            assert!(*n <= 5, "{serial} missing from {n} sets");
        }
    }
    assert!(s.framesets_partial >= 30);
    // Tracking went on through the loss.
    assert!(s.object_add_s_mm.mean < 3.0, "{:?}", s.object_add_s_mm);
    assert!(s.hand_mpjpe_mm.mean < 6.0, "{:?}", s.hand_mpjpe_mm);

    // Per set, from the recording: sim03 present, then missing (with the others there), then
    // present again.
    let bytes = std::fs::read(&mcap).unwrap();
    let mut phases: Vec<bool> = Vec::new(); // per fitted set: sim03 present
    let mut seven_camera_sets = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic != "/fit/poses" {
            continue;
        }
        let j: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        let present: Vec<&str> = j["cameras_present"]
            .as_array()
            .unwrap()
            .iter()
            .filter_map(|v| v.as_str())
            .collect();
        let has3 = present.contains(&"sim03");
        if !has3 && present.len() == 7 {
            seven_camera_sets += 1;
            assert!(j["cameras_missing"]
                .as_array()
                .unwrap()
                .iter()
                .any(|v| v == "sim03"));
        }
        phases.push(has3);
    }
    let first_missing = phases.iter().position(|p| !p).expect("sim03 never missing");
    let back = phases[first_missing..]
        .iter()
        .position(|p| *p)
        .expect("sim03 never came back")
        + first_missing;
    assert!(
        first_missing >= 20,
        "sim03 missing from the start: {first_missing}"
    );
    assert!(
        back - first_missing >= 30,
        "loss lasted {} sets",
        back - first_missing
    );
    let after = phases[back..].iter().filter(|p| **p).count();
    assert!(
        after >= 30,
        "only {after} sets with sim03 after the restart"
    );
    assert!(
        seven_camera_sets >= 30,
        "{seven_camera_sets} sets tracked on the other seven"
    );
    let _ = std::fs::remove_dir_all(&work);
}
