#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The hand search never costs the tracker a set: the daemon searches for the hand from depth
//! alone (no truth, no starting pose) in its worker beside the tracker, and every frame set
//! that goes out while it does is fitted. The worker runs at a lower priority and waits at
//! each candidate while the tracker fits a set (`dexrig_track::worker_pace`).
//!
//! The scene is held at 2 s of the scripted grasp (`--hold-at`), the hand open beside the can,
//! so a slow machine sees the same scene as a fast one however long its searches take. The
//! cameras run at 5 fps: the premise is that the tracker alone keeps up with the cameras (it
//! does at 30 fps on a free 2-core box, `dexrig bench latency`), so that any dropped set is the
//! worker's doing. The counts are the daemon's own (its summary), never a time or a rate.

use std::time::Duration;

use dexrig::launch::{RigRun, RigSpec};
use dexrig_ipc_schema::HAND_TRACKING;

/// Sets with the hand tracked before the run is stopped.
const TRACKED_SETS: u32 = 30;

#[test]
fn a_search_beside_the_tracker_leaves_every_set_fitted() {
    let work = std::env::temp_dir().join(format!("dexrig-searchbudget-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&work);
    let spec = RigSpec {
        init_from_truth: false,
        hold_at_s: Some(2.0),
        cameras: 4,
        fps: 5.0,
        ..RigSpec::sim("srchbudget", work.clone(), None).unwrap()
    };
    let mut run = RigRun::start(spec, Duration::from_millis(500)).unwrap();
    let mut watch = run.watch_poses().unwrap();
    let mut tracked = 0;
    let mut sets = 0u64;
    run.wait_for_poses(
        &mut watch,
        "30 sets with the hand found from depth and tracked",
        Duration::from_secs(600),
        |p| {
            sets += 1;
            if p.hand_state == HAND_TRACKING {
                tracked += 1;
            }
            tracked >= TRACKED_SETS
        },
    )
    .unwrap_or_else(|e| panic!("{e:#}; {tracked} tracked sets of {sets}"));
    let s = run.stop().unwrap();
    eprintln!(
        "{} sets out, {} fitted, {} dropped; {} hand searches ({} candidates, working time p50 {:.0} ms, {:.0} ms waiting for the tracker), {} acquisitions",
        s.framesets,
        s.frames,
        s.framesets_dropped,
        s.hand_searches,
        s.hand_search_candidates,
        s.hand_search_ms.p50,
        s.hand_search_paused_ms,
        s.hand_acquisitions
    );
    assert_eq!(s.init, "none");
    assert!(s.hand_acquisitions >= 1, "{s:?}");
    assert!(
        s.hand_searches >= 1 && s.hand_search_candidates > 0,
        "the worker searched: {s:?}"
    );
    assert_eq!(s.hand_search_ms.n as u64, s.hand_searches);
    assert_eq!(
        s.framesets_dropped, 0,
        "sets dropped while the worker searched"
    );
    assert_eq!(s.frames, s.framesets, "every set that went out was fitted");
    let _ = std::fs::remove_dir_all(&work);
}
