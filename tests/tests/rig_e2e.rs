#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The full rig as processes: 8 simulated cameras and the daemon for 6 s of the scripted
//! grasp; SIGTERM to the daemon; the recording read back by the Python `mcap` reader.

use std::time::Duration;

use dexrig::rig::{sleep_until_monotonic as wait_until, RigRun, RigSpec};

#[test]
fn eight_cameras_and_the_daemon_track_the_grasp_and_record_a_readable_mcap() {
    let work = std::env::temp_dir().join(format!("dexrig-e2e-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&work);
    let mcap = work.join("e2e.mcap");
    let spec = RigSpec::sim("e2e", work.clone(), Some(mcap.clone())).unwrap();
    let run = RigRun::start(spec, Duration::from_millis(500)).unwrap();
    wait_until(run.epoch_ns() + 6_000_000_000);
    let s = run.stop().unwrap();
    eprintln!("{}", serde_json::to_string_pretty(&s).unwrap());

    // Ingest and tracking.
    assert_eq!(s.cameras_seen, 8);
    assert!(s.frames >= 90, "{} sets fitted in 6 s", s.frames);
    assert_eq!(s.frames_bad, 0);
    // Accuracy against the simulator's truth (this run measured about 0.2 mm ADD-S and
    // 0.5 mm MPJPE on a quiet machine; the thresholds leave room for a loaded CI box).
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
    }
    for i in 0..8 {
        let d = format!("/cam/sim{i:02}/depth");
        let c = format!("/cam/sim{i:02}/calibration");
        assert_eq!(topic(&d)["schema"], "foxglove.RawImage", "{d}");
        assert_eq!(topic(&c)["schema"], "foxglove.CameraCalibration", "{c}");
        // Depth of every third set that reached the tracker.
        let n = count(&d);
        assert!(
            n >= s.frames / 3 - 2 && n <= s.frames / 3 + 2,
            "{d}: {n} of {} sets",
            s.frames
        );
        assert!(count(&c) >= 1);
    }
    assert_eq!(count("/fit/poses"), s.frames);
    assert_eq!(count("/fit/points"), s.frames);
    assert!(count("/tf") >= s.frames);
    assert!(count("/truth/poses") >= s.frames * 9 / 10);
    assert!(count("/diag/stats") >= 3);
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
