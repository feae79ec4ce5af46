#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Allocations per set of the tracker task (`Tracker::process`, `postprocess`; 8 sim cameras,
//! hand and can started from truth, not recording), counted on the calling thread by
//! `allocation-counter`'s global allocator. The solver's work on its own thread pool is not
//! counted (the counter is per thread, and the workspace forbids the `unsafe` a global counter
//! of our own would need). A measurement, not a test:
//!
//!     cargo run --release -p dexrig-fitd --example alloc_per_set

use std::sync::{Arc, Mutex};

use dexrig_capture::sim::SimSource;
use dexrig_fitd::pipeline::{PipelineFlags, Set};
use dexrig_ipc_schema::clock::MockClock;
use dexrig_ipc_schema::TruthMessage;
use dexrig_track::fusion::fusion_for;
use dexrig_track::stats::RunStats;
use dexrig_track::tracker::{Models, TrackInput, TrackOutput, Tracker, TrackerSetup, WorkerMode};

#[path = "../tests/support/mod.rs"]
mod support;

fn main() {
    let cfg = support::sim_config(1);
    let fusion = fusion_for(&cfg);
    let clock: Arc<dyn dexrig_ipc_schema::clock::Clock> = Arc::new(MockClock::new(1, 0));
    let models = Models::build(&cfg, clock.as_ref()).unwrap();
    let stats = Mutex::new(RunStats::new(8, 1));
    let mut t = Tracker::new(TrackerSetup {
        cfg: &cfg,
        flags: PipelineFlags {
            init_from_truth: true,
            ..PipelineFlags::default()
        },
        models: &models,
        fusion: &fusion,
        stats: &stats,
        clock,
        worker: WorkerMode::Lockstep,
        record: false,
    })
    .unwrap();
    let mut cams: Vec<SimSource> = (0..8)
        .map(|i| SimSource::new(i, 30.0, true, 7).unwrap())
        .collect();
    let sets: Vec<(Set, TruthMessage)> = (0..20u64)
        .map(|slot| support::sim_set(&mut cams, &fusion, slot))
        .collect();
    let mut out = TrackOutput::default();
    for (k, (set, truth)) in sets.iter().enumerate() {
        let p = allocation_counter::measure(|| {
            t.process(
                &TrackInput {
                    set,
                    truth: std::slice::from_ref(truth),
                    replayed: None,
                },
                &mut out,
            );
        });
        let q = allocation_counter::measure(|| {
            t.postprocess(set, &mut out);
        });
        eprintln!(
            "set {k}: process {} allocs {} kB, postprocess {} allocs {} kB",
            p.count_total,
            p.bytes_total / 1024,
            q.count_total,
            q.bytes_total / 1024
        );
    }
}
