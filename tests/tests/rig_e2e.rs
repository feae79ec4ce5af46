#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The full rig as processes: 8 simulated cameras and the daemon on the scripted grasp until
//! the daemon has published 90 pose sets (however long that takes on this machine); SIGTERM
//! to the daemon; the recording read back by the Python `mcap` reader. Every count is checked
//! against what the daemon and its logger report they did, never against a rate.

use std::time::Duration;

use dexrig::launch::{truth_subscribers, RigRun, RigSpec};

#[test]
fn eight_cameras_and_the_daemon_track_the_grasp_and_record_a_readable_mcap() {
    let work = std::env::temp_dir().join(format!("dexrig-e2e-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&work);
    let mcap = work.join("e2e.mcap");
    let spec = RigSpec::sim("e2e", work.clone(), Some(mcap.clone())).unwrap();
    let mut run = RigRun::start(spec, Duration::from_millis(500)).unwrap();
    let mut watch = run.watch_poses().unwrap();
    let mut n = 0;
    run.wait_for_poses(&mut watch, "90 pose sets", Duration::from_secs(240), |_| {
        n += 1;
        n >= 90
    })
    .unwrap();
    // With --init-from-truth the daemon is the truth service's one subscriber.
    assert_eq!(truth_subscribers(run.rig()).unwrap(), 1);
    let s = run.stop().unwrap();
    eprintln!("{}", serde_json::to_string_pretty(&s).unwrap());
    assert_eq!(s.init, "truth");

    // Ingest and tracking: the daemon fitted at least what the watch saw.
    assert_eq!(s.cameras_seen, 8);
    assert!(
        s.frames >= 90,
        "{} sets fitted, 90 pose messages seen",
        s.frames
    );
    assert_eq!(s.frames_bad, 0);
    assert_eq!(
        s.framesets,
        s.frames + s.framesets_dropped,
        "every set that went out was fitted or counted as dropped"
    );
    // The control loop reports the points it fitted, within its bounds.
    let [lo, hi] = s.budget_points_range;
    assert!(
        s.points.max <= hi as f64 && s.points.min > 0.0,
        "{:?}",
        s.points
    );
    assert!(s.points.p50 >= (lo as f64) * 0.8, "{:?}", s.points);
    assert!(s.budget_adapted_sets <= s.frames);
    // Accuracy against the simulator's truth (a quiet machine measures about 0.2 mm ADD-S
    // and 0.6 mm MPJPE; two busy loops beside it about 0.3 mm and 1.8 mm).
    assert!(s.object_add_s_mm.n >= 60, "{:?}", s.object_add_s_mm);
    assert!(
        s.object_add_s_mm.mean < 2.0 && s.object_add_s_mm.max < 10.0,
        "{:?}",
        s.object_add_s_mm
    );
    assert!(
        s.hand_mpjpe_mm.mean < 5.0 && s.hand_mpjpe_mm.max < 20.0,
        "{:?}",
        s.hand_mpjpe_mm
    );
    assert_eq!(s.mcap_path, mcap.display().to_string());

    // The recording, read by the Python mcap package (needs the summary: SIGTERM finalised it).
    let out = std::process::Command::new(dexrig_e2e::python_reader())
        .arg(dexrig_e2e::read_mcap_script())
        .arg(&mcap)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        r["summary"], true,
        "no summary section: the file was not finalised"
    );
    let topic = |t: &str| &r["topics"][t];
    let count = |t: &str| topic(t)["count"].as_u64().unwrap_or(0);
    let written = |t: &str| s.log_written_by_topic.get(t).copied().unwrap_or(0);
    let dropped = |t: &str| s.log_dropped_by_topic.get(t).copied().unwrap_or(0);
    let expect = [
        ("/fit/poses", "dexrig.FitPoses"),
        ("/fit/points", "foxglove.PointCloud"),
        ("/fit/scene", "foxglove.SceneUpdate"),
        ("/tf", "foxglove.FrameTransforms"),
        ("/truth/poses", "dexrig.TruthPoses"),
        ("/diag/stats", "dexrig.DiagStats"),
    ];
    for (t, schema) in expect {
        assert_eq!(topic(t)["schema"], schema, "{t}: {}", topic(t));
        // What the file holds is what the logger says it wrote.
        assert_eq!(count(t), written(t), "{t}");
        assert!(count(t) >= 1, "{t}");
    }
    // One /fit/poses and one /fit/points per fitted set, unless the logger's queue dropped it
    // (counted).
    for t in ["/fit/poses", "/fit/points"] {
        assert_eq!(count(t) + dropped(t), s.frames, "{t}");
    }
    assert!(count("/tf") >= count("/fit/poses"));
    // One truth message per set scored against truth (one object in the scene).
    assert_eq!(
        count("/truth/poses") + dropped("/truth/poses"),
        s.object_add_s_mm.n as u64
    );

    // Depth: every third set (by sequence) that the tracker fitted, of each camera in it.
    let poses = dexrig_e2e::fit_poses(&mcap);
    assert_eq!(poses.len() as u64, count("/fit/poses"));
    for i in 0..8 {
        let serial = format!("sim{i:02}");
        let d = format!("/cam/{serial}/depth");
        let c = format!("/cam/{serial}/calibration");
        assert_eq!(topic(&d)["schema"], "foxglove.RawImage", "{d}");
        assert_eq!(topic(&c)["schema"], "foxglove.CameraCalibration", "{c}");
        assert_eq!(count(&d), written(&d), "{d}");
        let expected = poses
            .iter()
            .filter(|p| p.sequence % 3 == 0 && p.cameras_present.contains(&serial))
            .count() as u64;
        if s.log_dropped_queue == 0 {
            assert_eq!(count(&d), expected, "{d}: {} fitted sets", s.frames);
        } else {
            assert!(count(&d) <= expected + dropped(&d), "{d}");
        }
        assert!(count(&d) >= 1, "{d}");
        assert!(count(&c) >= 1);
    }
    // The points recorded per set are those fitted, within the budget in force.
    for p in &poses {
        assert!(p.points <= p.budget_points, "{p:?}");
        assert!(p.budget_points >= lo && p.budget_points <= hi, "{p:?}");
    }
    let depth = &r["decoded"]["/cam/sim03/depth"];
    assert_eq!(depth["encoding"], "16UC1");
    assert_eq!(
        (depth["width"].as_u64(), depth["height"].as_u64()),
        (Some(640), Some(480))
    );
    assert_eq!(depth["data_len"].as_u64(), Some(640 * 480 * 2));
    assert!(
        depth["publish_time"].as_u64() <= depth["log_time"].as_u64(),
        "publish = capture ≤ log = receive"
    );
    let scene = &r["decoded"]["/fit/scene"];
    assert!(scene["triangles"].as_u64().unwrap_or(0) > 100, "{scene}");
    let last = &r["poses"][1];
    assert_eq!(last["objects"][0]["name"], "can");
    assert_eq!(last["hand"]["keypoints"].as_array().map(Vec::len), Some(21));
    let _ = std::fs::remove_dir_all(&work);
}
