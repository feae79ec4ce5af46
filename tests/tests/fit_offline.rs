#![allow(clippy::unwrap_used, clippy::expect_used)]
//! `dexrig fit` against a live run: the sim rig as processes (4 cameras, the hand found from
//! depth alone) records every set's depth; the recording is fitted again offline by the same
//! tracker, and its `/fit/poses` must equal the live ones set for set, field for field (all
//! but the measured `fit_ms`), on one solver thread and on two. Then: `--from-s` starts from a
//! recorded snapshot, and a recording cut short is fitted up to its last readable set.
//!
//! The live run is stopped once the hand has been tracked for a number of sets, however long
//! this machine takes; the comparison covers exactly the sets the daemon fitted (a set the
//! daemon dropped, being busy, is in neither).

use std::path::{Path, PathBuf};
use std::time::Duration;

use dexrig::launch::{RigRun, RigSpec};
use dexrig_ipc_schema::HAND_TRACKING;
use dexrig_track::offline::{fit_recording, FitOptions, FitSummary, OfflineError};
use dexrig_track::stats::Summary;

/// Every `/fit/poses` message of `path`, in file order, as JSON.
fn poses(path: &Path) -> Vec<serde_json::Value> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut out = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let Ok(m) = m else { break };
        if m.channel.topic == "/fit/poses" {
            out.push(serde_json::from_slice(&m.data).unwrap());
        }
    }
    out
}

/// The first set and field in which `b` differs from `a` (`fit_ms`, a measured time, is the
/// only field allowed to).
fn first_difference(a: &[serde_json::Value], b: &[serde_json::Value]) -> Option<String> {
    if a.len() != b.len() {
        return Some(format!("{} sets against {}", a.len(), b.len()));
    }
    for (x, y) in a.iter().zip(b) {
        let (Some(xo), Some(yo)) = (x.as_object(), y.as_object()) else {
            return Some("a /fit/poses message is not an object".into());
        };
        for (k, v) in xo {
            if k == "fit_ms" {
                continue;
            }
            if yo.get(k) != Some(v) {
                return Some(format!(
                    "set {}: field {k}: {v} against {}",
                    x["sequence"],
                    yo.get(k).map_or("nothing".into(), ToString::to_string)
                ));
            }
        }
        if let Some(k) = yo.keys().find(|k| !xo.contains_key(*k)) {
            return Some(format!("set {}: field {k} only offline", x["sequence"]));
        }
    }
    None
}

fn fit(rec: &Path, out: &Path, threads: Option<usize>, from_s: Option<f64>) -> FitSummary {
    fit_recording(
        &FitOptions {
            recording: rec.to_path_buf(),
            out: out.to_path_buf(),
            threads,
            from_s,
            ..FitOptions::default()
        },
        &mut |_| {},
    )
    .unwrap_or_else(|e| panic!("dexrig fit {}: {e}", rec.display()))
}

/// A live run of the sim rig recording every set's depth, stopped once the hand has been
/// tracked for 25 sets; with `truth`, hand and objects start from the sim's truth (recorded
/// on `/truth/poses`), else the hand is found from depth alone.
fn record_live(work: &Path, truth: bool) -> (PathBuf, Summary) {
    let rec = work.join(if truth {
        "live-truth.mcap"
    } else {
        "live.mcap"
    });
    let spec = RigSpec {
        cameras: 4,
        init_from_truth: truth,
        depth_every: 1,
        // Appended to [logging]: a snapshot every second, and a queue deep enough that a
        // loaded machine's logger falls behind without dropping (checked below).
        extra_config: "snapshot_s = 1.0\nqueue = 4096\ncompression = \"none\"\n".into(),
        // Each test's rig has its own service names (the tests of a file share a pid).
        ..RigSpec::sim(
            if truth { "fitofft" } else { "fitoff" },
            work.to_path_buf(),
            Some(rec.clone()),
        )
        .unwrap()
    };
    let mut run = RigRun::start(spec, Duration::from_millis(500)).unwrap();
    let mut watch = run.watch_poses().unwrap();
    let mut tracked = 0;
    run.wait_for_poses(
        &mut watch,
        "25 sets with the hand tracked",
        Duration::from_secs(600),
        |m| {
            if m.hand_state == HAND_TRACKING {
                tracked += 1;
            }
            tracked >= 25
        },
    )
    .unwrap();
    let s = run.stop().unwrap();
    assert_eq!(
        s.log_dropped_queue, 0,
        "the live run's logger dropped messages ({:?}): the recording is not complete",
        s.log_dropped_by_topic
    );
    if !truth {
        assert!(s.hand_acquisitions >= 1, "no hand acquired live: {s:?}");
    }
    (rec, s)
}

#[test]
fn an_offline_fit_of_a_live_recording_reproduces_its_poses_exactly() {
    let work = std::env::temp_dir().join(format!("dexrig-fitoff-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&work);
    std::fs::create_dir_all(&work).unwrap();
    let (rec, _) = record_live(&work, false);
    let live = poses(&rec);
    assert!(live.len() >= 25, "{} sets recorded", live.len());
    assert!(
        live.iter().any(|p| p["worker_taken"] == "find"),
        "the live run took no hand search result"
    );

    // Offline, with the recording's own configuration, on 2 solver threads and on 1.
    for threads in [2, 1] {
        let out = work.join(format!("fit{threads}.mcap"));
        let s = fit(&rec, &out, Some(threads), None);
        assert_eq!(s.sets as usize, live.len(), "{s:?}");
        assert_eq!(s.config, "recording");
        assert!(!s.truncated);
        let offline = poses(&out);
        if let Some(d) = first_difference(&live, &offline) {
            panic!("offline on {threads} threads differs from live: {d}");
        }
    }

    // --from-s: the last snapshot at or before 1.5 s, then every later set.
    let out = work.join("from.mcap");
    let s = fit(&rec, &out, None, Some(1.5));
    let from = s.from_sequence.expect("a snapshot restored");
    let resumed = poses(&out);
    // The first set the live run fitted after the snapshot's (on a loaded machine the live
    // daemon may have skipped sets, so not necessarily `from + 1`).
    let next = live
        .iter()
        .filter_map(|p| p["sequence"].as_u64())
        .find(|s| *s > from)
        .expect("live sets after the snapshot");
    assert_eq!(
        resumed.first().map(|p| p["sequence"].as_u64()),
        Some(Some(next))
    );
    assert_eq!(
        resumed.len(),
        live.iter()
            .filter(|p| p["sequence"].as_u64().unwrap() > from)
            .count()
    );
    // Objects restored where the live run had them: the first resumed set within 5 mm.
    let live_next = live
        .iter()
        .find(|p| p["sequence"].as_u64() == Some(next))
        .unwrap();
    for (a, b) in live_next["objects"]
        .as_array()
        .unwrap()
        .iter()
        .zip(resumed[0]["objects"].as_array().unwrap())
    {
        let (Some(a), Some(b)) = (a["pose_xyzw_t"].as_array(), b["pose_xyzw_t"].as_array()) else {
            continue;
        };
        let d: f64 = (4..7)
            .map(|i| (a[i].as_f64().unwrap() - b[i].as_f64().unwrap()).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(d < 0.005, "object {} {:.1} mm from live", a.len(), d * 1e3);
    }

    // A recording cut at 60 %: fitted up to its last readable set, with the flag set.
    let bytes = std::fs::read(&rec).unwrap();
    let cut = work.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let s = fit(&cut, &work.join("cut-fit.mcap"), None, None);
    assert!(s.truncated, "{s:?}");
    assert!(s.sets > 0 && (s.sets as usize) < live.len(), "{s:?}");
    let part = poses(&work.join("cut-fit.mcap"));
    if let Some(d) = first_difference(&live[..part.len()], &part) {
        panic!("the cut recording's fit differs from live: {d}");
    }

    // Asked to start before any snapshot exists: a clear error.
    match fit_recording(
        &FitOptions {
            recording: rec.clone(),
            out: work.join("never.mcap"),
            from_s: Some(-1.0),
            ..FitOptions::default()
        },
        &mut |_| {},
    ) {
        Err(OfflineError::NoSnapshot { .. }) => {}
        other => panic!("--from-s -1: {other:?}"),
    }
    let _ = std::fs::remove_dir_all(&work);
}

/// Started from truth, the recording carries `/truth/poses`: the offline fit equals live and
/// its summary scores the poses against that truth, as the daemon's does.
#[test]
fn an_offline_fit_started_from_recorded_truth_equals_live_and_is_scored() {
    let work = std::env::temp_dir().join(format!("dexrig-fitoff-truth-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&work);
    std::fs::create_dir_all(&work).unwrap();
    let (rec, live_summary) = record_live(&work, true);
    let live = poses(&rec);
    let out = work.join("fit.mcap");
    let s = fit(&rec, &out, None, None);
    if let Some(d) = first_difference(&live, &poses(&out)) {
        panic!("offline from truth differs from live: {d}");
    }
    let mpjpe = s
        .hand_mpjpe_mm
        .expect("hand MPJPE scored against the recorded truth");
    let add_s = s
        .object_add_s_mm
        .expect("object ADD-S scored against the recorded truth");
    // Scored on the same sets as live, to the same figure. (Not every set need have truth: a
    // set closed at its deadline without camera 0, the one that publishes truth, has none.)
    let live_mpjpe = &live_summary.hand_mpjpe_mm;
    assert_eq!(
        mpjpe.n, live_mpjpe.n,
        "offline {s:?}\nlive {live_summary:?}"
    );
    assert!(
        (mpjpe.mean - live_mpjpe.mean).abs() < 1e-6,
        "offline {s:?}\nlive {live_summary:?}"
    );
    assert!(mpjpe.n > 0, "{s:?}");
    assert!(
        add_s.n > 0 && add_s.mean.is_finite() && mpjpe.mean.is_finite(),
        "{s:?}"
    );
    // Truth was the start: the hand is the sim's own model, so it stays close.
    assert!(mpjpe.mean < 20.0, "{s:?}");
    let _ = std::fs::remove_dir_all(&work);
}
