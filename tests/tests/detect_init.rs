#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The object detector in the running daemon: the YCB scene (can, cracker box, drill; the
//! scans when the data folder has them, else the built-in stand-ins), no initial pose and no
//! truth for the tracker. The daemon must detect every object by itself (off its tracking
//! thread) and track it; the test scores the poses it publishes against the sim scene itself,
//! as a downstream consumer would.
//!
//! The scene is held at 1 s of the scripted grasp (`--hold-at`): the objects on the table and
//! the hand approaching, however many sets this machine takes to detect them.

use std::time::Duration;

use dexrig::launch::{truth_subscribers, RigRun, RigSpec};
use dexrig_capture::sim::{SceneSpec, SimObjects, SimScene};
use dexrig_fit::math::Pose;
use dexrig_fit::sdf::MeshSdf;

/// Sets in a row with every object within 10 mm of the truth.
const IN_A_ROW: u32 = 10;

#[test]
fn the_daemon_detects_every_object_by_itself() {
    let work = std::env::temp_dir().join(format!("dexrig-detectinit-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&work);
    let scene_spec = SceneSpec {
        objects: SimObjects::Ycb,
        ..SceneSpec::default()
    };
    let spec = RigSpec {
        init_from_truth: false,
        hold_at_s: Some(1.0),
        scene: scene_spec.clone(),
        ..RigSpec::sim("detinit", work.clone(), None).unwrap()
    };
    let scene = SimScene::with_spec(&scene_spec).unwrap();
    let truth = scene.object_poses(30); // --hold-at 1 s = slot 30
    let sdfs: Vec<MeshSdf> = scene
        .objects()
        .iter()
        .map(|o| MeshSdf::new(&o.mesh, &o.name).unwrap())
        .collect();
    assert_eq!(sdfs.len(), 3);
    let mut run = RigRun::start(spec, Duration::from_millis(500)).unwrap();
    let mut watch = run.watch_poses().unwrap();
    let mut row = 0;
    let mut last_add_s = Vec::new();
    run.wait_for_poses(
        &mut watch,
        "10 sets in a row with every object within 10 mm",
        Duration::from_secs(480),
        |p| {
            last_add_s = (0..3)
                .map(|k| {
                    let a = p.object_poses[k];
                    let q = nalgebra::Quaternion::new(a[3], a[0], a[1], a[2]);
                    if p.object_quality[k].inliers == 0 || q.norm() < 1e-9 {
                        return f64::INFINITY;
                    }
                    let est = Pose::from_parts(
                        nalgebra::Translation3::new(a[4], a[5], a[6]),
                        nalgebra::UnitQuaternion::from_quaternion(q),
                    );
                    dexrig_fit::metrics::add_s(&sdfs[k], &est, &truth[k]) * 1e3
                })
                .collect();
            row = if last_add_s.iter().all(|e| *e < 10.0) {
                row + 1
            } else {
                0
            };
            row >= IN_A_ROW
        },
    )
    .unwrap_or_else(|e| panic!("{e:#}; last ADD-S (mm) {last_add_s:?}"));
    assert_eq!(
        truth_subscribers(run.rig()).unwrap(),
        0,
        "the daemon subscribed to truth without --init-from-truth"
    );
    let s = run.stop().unwrap();
    eprintln!("{}", serde_json::to_string_pretty(&s).unwrap());
    assert_eq!(s.init, "none");
    assert!(s.object_detections >= 1, "no detection counted: {s:?}");
    assert!(s.object_detect_ms.max >= s.object_detect_ms.p50);
    assert!(s.object_detect_ms.p50 > 0.0, "{:?}", s.object_detect_ms);
    let _ = std::fs::remove_dir_all(&work);
}
