#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The subject's hand shape in the running daemon: the sim renders a hand 1.1× the size of the
//! tracker's model, the daemon estimates the shape from its first tracked sets, freezes it and
//! writes `[hand] shape_file`; a second run loads that file and does not estimate again.
//!
//! The rendered hand is the tracker's own model at another size (a known answer for the
//! mechanism; `dexrig bench accuracy` scores the WebXR hand). The test waits for the file to
//! appear, however many sets this machine takes, never for a fixed time.

use std::time::Duration;

use dexrig::launch::{RigRun, RigSpec};
use dexrig_capture::sim::{SceneSpec, SimHand};
use dexrig_track::stats::ShapeState;

fn spec(name: &str, work: &std::path::Path, shape_file: &std::path::Path) -> RigSpec {
    RigSpec {
        init_from_truth: true,
        scene: SceneSpec {
            hand: SimHand::Default,
            hand_scale: 1.1,
            ..SceneSpec::default()
        },
        tracker_hand: format!(
            "side = \"right\"\nmodel = \"builtin\"\nshape_file = {:?}\n",
            shape_file.display().to_string()
        ),
        ..RigSpec::sim(name, work.to_path_buf(), None).unwrap()
    }
}

#[test]
fn the_daemon_estimates_the_subjects_shape_once_and_reuses_it() {
    let work = std::env::temp_dir().join(format!("dexrig-shape-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&work);
    std::fs::create_dir_all(&work).unwrap();
    let shape_file = work.join("subject.json");

    // First run: estimated from tracked sets, then written.
    let mut run = RigRun::start(
        spec("shape", &work, &shape_file),
        Duration::from_millis(500),
    )
    .unwrap();
    let mut watch = run.watch_poses().unwrap();
    run.wait_for_poses(
        &mut watch,
        "the shape file written",
        Duration::from_secs(300),
        |_| shape_file.exists(),
    )
    .unwrap();
    let s = run.stop().unwrap();
    let r = &s.hand_shape;
    eprintln!("{}", serde_json::to_string_pretty(r).unwrap());
    assert_eq!(r.state, ShapeState::Estimated);
    assert_eq!(r.sets, dexrig_track::hand_shape::SHAPE_SETS);
    assert!(r.energy_after < r.energy_before, "{r:?}");
    // The hand is 1.1× the model: its length (scale × palm, scale × fingers) is found.
    let sh = r.shape;
    assert!(
        (sh.scale * sh.palm - 1.1).abs() < 0.06,
        "scale {} × palm {}",
        sh.scale,
        sh.palm
    );
    let mid = sh.scale * sh.fingers[2];
    assert!((mid - 1.1).abs() < 0.08, "middle finger {mid}");
    let saved = dexrig_track::shape_file::load(&shape_file).unwrap();
    assert_eq!(saved.shape, sh);
    assert_eq!(saved.model, "builtin");

    // Second run: loaded, frozen, not estimated again.
    let mut run = RigRun::start(
        spec("shape2", &work, &shape_file),
        Duration::from_millis(500),
    )
    .unwrap();
    let mut watch = run.watch_poses().unwrap();
    let mut n = 0;
    run.wait_for_poses(&mut watch, "20 pose sets", Duration::from_secs(240), |_| {
        n += 1;
        n >= 20
    })
    .unwrap();
    let s = run.stop().unwrap();
    assert_eq!(s.hand_shape.state, ShapeState::Loaded);
    assert_eq!(s.hand_shape.shape, sh);
    let _ = std::fs::remove_dir_all(&work);
}
