#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The automatic table initialiser in the running daemon: no initial pose and no truth for
//! the tracker, the can standing on the table while the hand is still away from it. The
//! daemon must find the can by itself and track it. Truth never enters the daemon without
//! `--init-from-truth`: nothing subscribes to the truth service, and the test scores the
//! poses it receives (as a downstream consumer would) against the sim scene itself.
//!
//! The scene is held at 1 s of the scripted grasp (`--hold-at`): the test's premise is that
//! instant of the approach, however many sets this machine takes to find the can.

use std::time::Duration;

use dexrig::launch::{truth_subscribers, RigRun, RigSpec};
use dexrig_capture::sim::SimScene;

#[test]
fn the_daemon_finds_the_can_on_the_table_by_itself() {
    let work = std::env::temp_dir().join(format!("dexrig-autoinit-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&work);
    let spec = RigSpec {
        init_from_truth: false,
        hold_at_s: Some(1.0),
        ..RigSpec::sim("auto", work.clone(), None).unwrap()
    };
    let mut run = RigRun::start(spec, Duration::from_millis(500)).unwrap();
    let mut watch = run.watch_poses().unwrap();
    let scene = SimScene::new().unwrap();
    let truth = scene.object_poses(30)[0]; // --hold-at 1 s = slot 30
    let can = dexrig_fit::mesh::shapes::builtin("cylinder").unwrap();
    let can_sdf = dexrig_fit::sdf::MeshSdf::new(&can, "can").unwrap();
    let mut tracked = 0;
    let mut add_s_mm = Vec::new();
    run.wait_for_poses(
        &mut watch,
        "40 sets with the can tracked",
        Duration::from_secs(240),
        |p| {
            let q = p.object_quality[0];
            if q.lost == 0 && q.inliers > 0 {
                tracked += 1;
                let a = p.object_poses[0];
                let est = dexrig_fit::math::Pose::from_parts(
                    nalgebra::Translation3::new(a[4], a[5], a[6]),
                    nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                        a[3], a[0], a[1], a[2],
                    )),
                );
                add_s_mm.push(dexrig_fit::metrics::add_s(&can_sdf, &est, &truth) * 1e3);
            }
            tracked >= 40
        },
    )
    .unwrap();
    assert_eq!(
        truth_subscribers(run.rig()).unwrap(),
        0,
        "the daemon subscribed to truth without --init-from-truth"
    );
    let s = run.stop().unwrap();
    eprintln!("{}", serde_json::to_string_pretty(&s).unwrap());
    assert!(s.frames >= 40, "{} sets", s.frames);
    assert!(s.reinits >= 1, "the initialiser never ran");
    assert_eq!(s.init, "none");
    // Scored by the daemon only against truth it has; it had none.
    assert_eq!(s.object_add_s_mm.n, 0, "{:?}", s.object_add_s_mm);
    let mean = add_s_mm.iter().sum::<f64>() / add_s_mm.len() as f64;
    assert!(add_s_mm.len() >= 40 && mean < 3.0, "ADD-S {add_s_mm:?}");
    // Every set says what the hand was doing.
    assert_eq!(s.hand_state_sets.values().sum::<u64>(), s.frames);
    let _ = std::fs::remove_dir_all(&work);
}
