#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The automatic table initialiser in the running daemon: no initial pose and no truth for
//! the tracker, the can standing on the table while the hand approaches. The daemon must find
//! the can by itself and track it (scored against the sim's truth, which it only uses to
//! score). The hand has no starting pose, so it is not tracked.

use std::time::Duration;

use dexrig::rig::{sleep_until_monotonic, RigRun, RigSpec};

#[test]
fn the_daemon_finds_the_can_on_the_table_by_itself() {
    let work = std::env::temp_dir().join(format!("dexrig-autoinit-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&work);
    let spec = RigSpec {
        init_from_truth: false,
        ..RigSpec::sim("auto", work.clone(), None).unwrap()
    };
    let run = RigRun::start(spec, Duration::from_millis(500)).unwrap();
    // The first 3 s of the script are the approach: the hand is still away from the can.
    sleep_until_monotonic(run.epoch_ns() + 2_500_000_000);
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
