#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The automatic table initialiser in the running daemon: no initial pose and no truth for
//! the tracker, the can standing on the table while the hand is still away from it. The
//! daemon must find the can by itself and track it (scored against the sim's truth, which it
//! only uses to score). The hand has no starting pose, so it is not tracked.
//!
//! The scene is held at 1 s of the scripted grasp (`--hold-at`): the test's premise is that
//! instant of the approach, however many sets this machine takes to find the can.

use std::time::Duration;

use dexrig::rig::{RigRun, RigSpec};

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
    let mut tracked = 0;
    run.wait_for_poses(
        &mut watch,
        "40 sets with the can tracked",
        Duration::from_secs(240),
        |p| {
            let q = p.object_quality[0];
            tracked += u32::from(q.lost == 0 && q.inliers > 0);
            tracked >= 40
        },
    )
    .unwrap();
    let s = run.stop().unwrap();
    eprintln!("{}", serde_json::to_string_pretty(&s).unwrap());
    assert!(s.frames >= 40, "{} sets", s.frames);
    assert!(s.reinits >= 1, "the initialiser never ran");
    assert!(s.object_add_s_mm.n >= 40, "{:?}", s.object_add_s_mm);
    assert!(s.object_add_s_mm.mean < 3.0, "{:?}", s.object_add_s_mm);
    assert_eq!(
        s.hand_mpjpe_mm.n, 0,
        "the hand had no starting pose and must not be scored"
    );
    let _ = std::fs::remove_dir_all(&work);
}
