#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The tracker thread's loop (`pipeline::run_with`) without iceoryx2: frame sets of the sim
//! rig rendered in-process go into its mailbox one by one, truth comes from the sim source,
//! the published poses are kept by the test. With a mock clock the control loop sees every
//! set cost nothing, so the work per set is fixed and two runs, on two solver threads or one,
//! must publish identical poses.
//! The test waits for conditions (the set taken, the poses published), never a fixed time.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use dexrig_capture::sim::SimSource;
use dexrig_capture::Source;
use dexrig_fitd::pipeline::{run_with, Mailbox, PipelineFlags, Set, TrackerIo, TrackerLinks};
use dexrig_ipc_schema::clock::MockClock;
use dexrig_ipc_schema::{PoseMessage, TruthMessage};
use dexrig_track::fusion::fusion_for;
use dexrig_track::record::Snapshot;
use dexrig_track::stats::RunStats;
use dexrig_track::tracker::{Models, TrackInput, TrackOutput, Tracker, TrackerSetup, WorkerMode};

mod support;

use support::{sim_config, sim_set};

const SETS: u64 = 12;

#[derive(Clone, Default)]
struct Links {
    truth: Arc<Mutex<Vec<TruthMessage>>>,
    published: Arc<Mutex<Vec<PoseMessage>>>,
}

impl TrackerLinks for Links {
    fn truth(&mut self, out: &mut Vec<TruthMessage>) {
        out.append(&mut self.truth.lock().unwrap());
    }
    fn publish(&mut self, msg: PoseMessage) {
        self.published.lock().unwrap().push(msg);
    }
}

/// Waits until `cond` holds; fails, naming `what`, if the tracker thread ends first (an
/// error or a panic), however long the machine takes otherwise.
fn wait_for(what: &str, tracker_done: impl Fn() -> bool, cond: impl Fn() -> bool) {
    while !cond() {
        assert!(!tracker_done(), "the tracker loop ended before {what}");
        std::thread::yield_now();
    }
}

/// Runs the loop on `SETS` sets of the sim (objects and hand from truth) with `threads` solver
/// threads and returns what it published.
fn track(threads: usize) -> Vec<PoseMessage> {
    let cfg = sim_config(threads);
    let fusion = fusion_for(&cfg);
    let mut cams: Vec<SimSource> = (0..8)
        .map(|i| SimSource::new(i, 30.0, true, 7).unwrap())
        .collect();
    let mailbox = Mailbox::default();
    let stats = Mutex::new(RunStats::default());
    let stop = AtomicBool::new(false);
    let (pool_tx, _pool_rx) = crossbeam_channel::unbounded();
    let (ready_tx, ready_rx) = crossbeam_channel::bounded(1);
    let links = Links::default();
    let clock = MockClock::new(1_000_000_000, 0);
    let mut l = links.clone();
    std::thread::scope(|s| {
        let tracker = s.spawn(|| {
            run_with(
                &cfg,
                PipelineFlags {
                    init_from_truth: true,
                    ..PipelineFlags::default()
                },
                TrackerIo {
                    mailbox: &mailbox,
                    stats: &stats,
                    log: None,
                    stop: &stop,
                    pool: &pool_tx,
                    fusion: &fusion,
                    ready: &ready_tx,
                    clock: Arc::new(clock.clone()),
                },
                &mut l,
            )
        });
        ready_rx.recv().unwrap();
        for slot in 0..SETS {
            let (set, truth) = sim_set(&mut cams, &fusion, slot);
            links.truth.lock().unwrap().push(truth);
            mailbox.put(set);
            wait_for(
                "the set was taken",
                || tracker.is_finished(),
                || mailbox.is_empty(),
            );
        }
        wait_for(
            "every set's poses were published",
            || tracker.is_finished(),
            || links.published.lock().unwrap().len() as u64 == SETS,
        );
        stop.store(true, Ordering::Relaxed);
        tracker.join().unwrap().unwrap();
    });
    let out = links.published.lock().unwrap().clone();
    out
}

#[test]
fn the_loop_tracks_without_ipc_and_a_mock_clock_makes_it_repeat_exactly() {
    let a = track(2);
    assert_eq!(a.len() as u64, SETS);
    for (k, m) in a.iter().enumerate() {
        assert_eq!(m.sequence, k as u64, "sets published in order");
    }
    // Started from truth, the can stays within 5 mm of it (the sim's truth for the last set).
    let cam = SimSource::new(0, 30.0, true, 7).unwrap();
    let t = Source::truth(&cam, SETS - 1).unwrap();
    let last = a.last().unwrap();
    let got = &last.object_poses[0];
    let want = &t.object_poses[0];
    let d = ((got[4] - want[4]).powi(2) + (got[5] - want[5]).powi(2) + (got[6] - want[6]).powi(2))
        .sqrt();
    assert!(d < 0.005, "can {:.1} mm from truth", d * 1e3);
    // The same sets again, and on one solver thread: identical poses, hand parameters and
    // keypoints, set by set.
    for (run, b) in [("again", track(2)), ("on one thread", track(1))] {
        assert_eq!(b.len(), a.len(), "{run}");
        for (k, (x, y)) in a.iter().zip(&b).enumerate() {
            assert_eq!(
                x.object_poses, y.object_poses,
                "{run}, set {k}: object poses differ"
            );
            assert_eq!(
                x.hand_params, y.hand_params,
                "{run}, set {k}: hand parameters differ"
            );
            assert_eq!(x.keypoints, y.keypoints, "{run}, set {k}: keypoints differ");
        }
    }
}

/// The task API alone, no thread of its own: `new`, `process` and `postprocess` set by set with
/// caller-owned outputs. A snapshot taken mid-run (and sent through its JSON, as `/fit/state`
/// records it) restores into a fresh tracker that goes on where the first one was.
#[test]
fn the_tracker_task_runs_set_by_set_and_a_snapshot_restores_it() {
    let cfg = sim_config(2);
    let fusion = fusion_for(&cfg);
    let clock: Arc<dyn dexrig_ipc_schema::clock::Clock> = Arc::new(MockClock::new(1, 0));
    let models = Models::build(&cfg, clock.as_ref()).unwrap();
    let stats = Mutex::new(RunStats::new(8, 1));
    let setup = || TrackerSetup {
        cfg: &cfg,
        flags: PipelineFlags {
            init_from_truth: true,
            ..PipelineFlags::default()
        },
        models: &models,
        fusion: &fusion,
        stats: &stats,
        clock: Arc::clone(&clock),
        worker: WorkerMode::Lockstep,
        record: true,
    };
    let mut cams: Vec<SimSource> = (0..8)
        .map(|i| SimSource::new(i, 30.0, true, 7).unwrap())
        .collect();
    let sets: Vec<(Set, TruthMessage)> =
        (0..SETS).map(|s| sim_set(&mut cams, &fusion, s)).collect();
    let mut a = Tracker::new(setup()).unwrap();
    let mut out = TrackOutput::default();
    let mut first = Vec::new();
    let mut snap: Option<Snapshot> = None;
    for (set, truth) in &sets {
        let input = TrackInput {
            set,
            truth: std::slice::from_ref(truth),
            replayed: None,
        };
        a.process(&input, &mut out);
        a.postprocess(set, &mut out);
        assert!(
            out.log.iter().any(|i| i.topic == "/fit/poses"),
            "set {}: no /fit/poses recorded",
            set.sequence
        );
        out.log.clear();
        first.push(out.pose);
        if set.sequence == SETS / 2 {
            let s = a.snapshot(set.sequence, 0);
            let text = serde_json::to_string(&s).unwrap();
            snap = Some(serde_json::from_str(&text).unwrap());
        }
    }
    a.stop();
    assert_eq!(
        first.last().unwrap().hand_state,
        dexrig_ipc_schema::HAND_TRACKING
    );
    let snap = snap.unwrap();
    assert!(snap.hand.as_ref().is_some_and(|h| h.tracked), "{snap:?}");

    // A fresh tracker from the snapshot, on the sets after it (no truth: it must not need it).
    let mut b = Tracker::new(setup()).unwrap();
    b.restore(&snap).unwrap();
    for (set, _) in &sets[(SETS / 2 + 1) as usize..] {
        let input = TrackInput {
            set,
            truth: &[],
            replayed: None,
        };
        b.process(&input, &mut out);
        b.postprocess(set, &mut out);
        out.log.clear();
        let want = &first[set.sequence as usize];
        let got = &out.pose;
        assert_eq!(
            got.hand_state,
            dexrig_ipc_schema::HAND_TRACKING,
            "set {}",
            set.sequence
        );
        let d = (4..7)
            .map(|i| (got.object_poses[0][i] - want.object_poses[0][i]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(
            d < 0.003,
            "set {}: can {:.1} mm from the uninterrupted run",
            set.sequence,
            d * 1e3
        );
        let kp = got
            .keypoints
            .iter()
            .zip(&want.keypoints)
            .map(|(x, y)| {
                ((x[0] - y[0]).powi(2) + (x[1] - y[1]).powi(2) + (x[2] - y[2]).powi(2)).sqrt()
            })
            .sum::<f64>()
            / 21.0;
        assert!(
            kp < 0.005,
            "set {}: hand keypoints {:.1} mm from the uninterrupted run",
            set.sequence,
            kp * 1e3
        );
    }
    // A snapshot of another configuration is refused, not half-applied.
    let mut wrong = snap.clone();
    wrong.objects.push(None);
    assert!(b.restore(&wrong).is_err());
}
