//! Run statistics: counters, per-stage latencies (ms), accuracy against truth, and the
//! summary JSON the daemon writes at exit (`--summary-json`).

use std::collections::BTreeMap;

pub use dexrig_contract::stats::Quantiles;

/// [`Quantiles::of`]: nearest rank, all 0 with `n = 0` for an empty sample (the one
/// definition, `dexrig_contract::stats`).
pub fn quantiles(xs: &[f64]) -> Quantiles {
    Quantiles::of(xs)
}

/// Median, minimum and maximum of a count (points per set).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct MedianRange {
    /// Median (nearest rank).
    pub p50: f64,
    /// Minimum.
    pub min: f64,
    /// Maximum.
    pub max: f64,
}

/// Median, minimum and maximum (all 0 for an empty sample).
pub fn median_range(xs: &[f64]) -> MedianRange {
    if xs.is_empty() {
        return MedianRange::default();
    }
    MedianRange {
        p50: quantiles(xs).p50,
        min: xs.iter().copied().fold(f64::MAX, f64::min),
        max: xs.iter().copied().fold(f64::MIN, f64::max),
    }
}

/// Mean and max (mm).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct MeanMax {
    /// Mean.
    pub mean: f64,
    /// Maximum.
    pub max: f64,
    /// Samples.
    pub n: usize,
}

/// Mean and max of a sample.
pub fn mean_max(xs: &[f64]) -> MeanMax {
    if xs.is_empty() {
        return MeanMax::default();
    }
    MeanMax {
        mean: xs.iter().sum::<f64>() / xs.len() as f64,
        max: xs.iter().copied().fold(f64::MIN, f64::max),
        n: xs.len(),
    }
}

/// Median and maximum (ms), nearest rank (all 0 for an empty sample).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct P50Max {
    /// Median.
    pub p50: f64,
    /// Maximum.
    pub max: f64,
}

/// [`P50Max`] of a sample, by the one percentile definition ([`quantiles`]).
pub fn p50_max(xs: &[f64]) -> P50Max {
    let q = quantiles(xs);
    P50Max {
        p50: q.p50,
        max: q.max,
    }
}

/// The names of the latency stages, in pipeline order (each from the set's capture time).
pub const STAGES: [&str; 6] = [
    "received",
    "frameset_complete",
    "fused",
    "solved",
    "pose_published",
    "logged",
];

/// What the run collected.
#[derive(Debug, Default)]
pub struct RunStats {
    /// Frames received (valid).
    pub frames: u64,
    /// Frames dropped: wrong size, wrong schema version or magic.
    pub frames_bad: u64,
    /// Frames that arrived after their set had gone out.
    pub frames_stale: u64,
    /// Frames the cameras published that the daemon never took (jumps of the header
    /// sequence: its subscriber buffer overflowed while it was stopped or slow).
    pub frames_missed: u64,
    /// Per camera (config order): frames missed.
    pub camera_frames_missed: Vec<u64>,
    /// Gaps between consecutive sets going out longer than the stall threshold
    /// (`ingest::stall_after_ns`).
    pub stalls: u64,
    /// The longest gap between consecutive sets going out (ms).
    pub set_gap_max_ms: f64,
    /// Frame sets that went out.
    pub framesets: u64,
    /// Of those, without every camera.
    pub framesets_partial: u64,
    /// Frame sets replaced in the mailbox before the tracker took them.
    pub framesets_dropped: u64,
    /// Frame sets fitted.
    pub framesets_fitted: u64,
    /// Per camera (config order): frames received.
    pub camera_frames: Vec<u64>,
    /// Per camera: sets it was missing from.
    pub camera_missing: Vec<u64>,
    /// Stage name → latency from capture (ms).
    pub stages: BTreeMap<&'static str, Vec<f64>>,
    /// The joint hand + object solve per set (ms).
    pub fit_ms: Vec<f64>,
    /// Merging the cameras' cropped points and downsampling, per set (ms; back-projection
    /// happens in the ingest thread as frames arrive).
    pub fusion_ms: Vec<f64>,
    /// All of the tracker thread's work on a set before publishing (ms).
    pub tracker_ms: Vec<f64>,
    /// Points per fitted set.
    pub points: Vec<f64>,
    /// The work the control loop set for the last set fitted.
    pub budget_now: crate::budget::Work,
    /// Sets fitted with a point budget below `max_points`.
    pub budget_adapted_sets: u64,
    /// Per object (config order): ADD-S against truth (mm).
    pub object_add_s_mm: Vec<Vec<f64>>,
    /// Hand MPJPE against truth (mm).
    pub hand_mpjpe_mm: Vec<f64>,
    /// Sets in which the hand was lost.
    pub hand_lost: u64,
    /// Per object: sets in which it was lost.
    pub object_lost: Vec<u64>,
    /// Re-initialisations (hand and objects).
    pub reinits: u64,
    /// How the models start: `truth` (`--init-from-truth`) or `none`.
    pub init: &'static str,
    /// The hand's state in the last set fitted (`searching`, `tracking`, `lost`).
    pub hand_state: &'static str,
    /// Sets fitted per hand state.
    pub hand_state_sets: BTreeMap<&'static str, u64>,
    /// Hands found by acquisition from depth alone.
    pub hand_acquisitions: u64,
    /// Acquisition attempts that found no hand.
    pub hand_acquisition_failures: u64,
    /// Tracks replaced because a fresh search explained the points better.
    pub hand_switches: u64,
    /// The subject's hand shape and where it stands.
    pub hand_shape: HandShapeReport,
    /// Object detections run.
    pub object_detections: u64,
    /// Their times (ms).
    pub object_detect_ms: Vec<f64>,
    /// Whole hand searches the worker finished (from nothing, or a check's fresh search) that
    /// fitted at least one candidate.
    pub hand_searches: u64,
    /// Their working times (ms, less the pauses in which they waited for the tracker).
    pub hand_search_ms: Vec<f64>,
    /// Time the hand worker's jobs waited for the tracker to finish a set (ms, all jobs).
    pub hand_search_paused_ms: f64,
    /// Candidate hand poses the worker fitted (searches, checks and refines).
    pub hand_search_candidates: u64,
    /// Detections that replaced a tracked or lost pose.
    pub object_redetections: u64,
}

pub use dexrig_recording::{HandShapeReport, ShapeState};

impl RunStats {
    /// Empty stats for `cameras` cameras and `objects` objects.
    pub fn new(cameras: usize, objects: usize) -> Self {
        let mut stages = BTreeMap::new();
        for s in STAGES {
            stages.insert(s, Vec::new());
        }
        Self {
            camera_frames: vec![0; cameras],
            camera_missing: vec![0; cameras],
            camera_frames_missed: vec![0; cameras],
            object_add_s_mm: vec![Vec::new(); objects],
            object_lost: vec![0; objects],
            stages,
            ..Self::default()
        }
    }

    /// Records a stage latency (ms).
    pub fn stage(&mut self, name: &'static str, ms: f64) {
        self.stages.entry(name).or_default().push(ms);
    }
}

/// The exit summary (also the body of `dexrig demo --json` and `dexrig bench latency`).
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Summary {
    /// Seconds the daemon ran (from READY).
    pub seconds: f64,
    /// Cameras configured.
    pub cameras: usize,
    /// Cameras that delivered at least one frame.
    pub cameras_seen: usize,
    /// Frame sets fitted.
    pub frames: u64,
    /// Frames received (valid).
    pub frames_received: u64,
    /// Frames dropped: wrong size or schema.
    pub frames_bad: u64,
    /// Frames that arrived after their set went out.
    pub frames_stale: u64,
    /// Frames the cameras published that the daemon never took (header sequence jumps).
    #[serde(default)]
    pub frames_missed: u64,
    /// Per camera serial: frames missed.
    #[serde(default)]
    pub camera_frames_missed: BTreeMap<String, u64>,
    /// Gaps between consecutive sets longer than the stall threshold (10 frame periods, at
    /// least 1 s).
    #[serde(default)]
    pub stalls: u64,
    /// The longest gap between consecutive sets going out (ms).
    #[serde(default)]
    pub set_gap_max_ms: f64,
    /// Frame sets that went out.
    pub framesets: u64,
    /// Frame sets without every camera.
    pub framesets_partial: u64,
    /// Frame sets dropped because the tracker was busy (it always takes the newest).
    pub framesets_dropped: u64,
    /// Per camera serial: sets it was missing from.
    pub camera_missing: BTreeMap<String, u64>,
    /// Capture → pose published (ms).
    pub e2e_ms: Quantiles,
    /// Alias of `e2e_ms` p50/p99, as the demo reports it.
    pub latency_ms: Quantiles,
    /// The joint hand + object solve per set (ms).
    pub fit_ms: Quantiles,
    /// Merge + downsample per set in the tracker thread (ms).
    pub fusion_ms: Quantiles,
    /// All tracker work per set before publishing: fusion, initialisation, solve (ms).
    pub tracker_ms: Quantiles,
    /// Stage → latency from capture (ms).
    pub stages: BTreeMap<String, Quantiles>,
    /// Median fused points per set.
    pub points_p50: f64,
    /// Points fitted per set: median, min, max.
    pub points: MedianRange,
    /// Sets fitted with a point budget below `max_points` (the control loop lowered it).
    pub budget_adapted_sets: u64,
    /// The control loop's bounds: `[solver] min_points`, `max_points`.
    pub budget_points_range: [usize; 2],
    /// The work in force at the end of the run.
    pub budget_final: crate::budget::Work,
    /// ADD-S against truth over all objects and sets (mm).
    pub object_add_s_mm: MeanMax,
    /// Hand MPJPE against truth (mm).
    pub hand_mpjpe_mm: MeanMax,
    /// Sets in which the hand was lost.
    pub hand_lost: u64,
    /// Sets in which some object was lost.
    pub object_lost: u64,
    /// Re-initialisations.
    pub reinits: u64,
    /// How the models started: `truth` (`--init-from-truth`; truth enters the daemon only
    /// then) or `none`.
    #[serde(default)]
    pub init: String,
    /// The hand's state in the last set fitted: `searching`, `tracking` or `lost`.
    #[serde(default)]
    pub hand_state: String,
    /// Sets fitted per hand state.
    #[serde(default)]
    pub hand_state_sets: BTreeMap<String, u64>,
    /// Hands found by acquisition from depth alone.
    #[serde(default)]
    pub hand_acquisitions: u64,
    /// Acquisition attempts that found no hand.
    #[serde(default)]
    pub hand_acquisition_failures: u64,
    /// Tracks replaced because a fresh search explained the points better.
    #[serde(default)]
    pub hand_switches: u64,
    /// The subject's hand shape.
    #[serde(default)]
    pub hand_shape: HandShapeReport,
    /// Object detections run (start-up, after loss, after failed checks).
    #[serde(default)]
    pub object_detections: u64,
    /// Their time (ms): median and maximum.
    #[serde(default)]
    pub object_detect_ms: P50Max,
    /// Detections that replaced a tracked or lost pose (after loss, or a pose the depth
    /// contradicted).
    #[serde(default)]
    pub object_redetections: u64,
    /// Whole hand searches finished: a search from nothing, or a check's fresh search, that
    /// fitted at least one candidate (a look that found no arm entering the workspace fits
    /// none and takes a few ms; a refine of a found hand is not a search either).
    #[serde(default)]
    pub hand_searches: u64,
    /// Their working times (ms): from the job's start to its end, less the pauses in which
    /// the search waited at a checkpoint for the tracker to finish a set (those are in
    /// `hand_search_paused_ms`).
    #[serde(default)]
    pub hand_search_ms: Quantiles,
    /// Time the hand worker's jobs (searches, checks, refines) waited for the tracker (ms,
    /// summed; 0 offline, where the worker runs in the tracker's own thread).
    #[serde(default)]
    pub hand_search_paused_ms: f64,
    /// Candidate hand poses the worker fitted (searches, checks and refines): the search's
    /// cost in work rather than time.
    #[serde(default)]
    pub hand_search_candidates: u64,
    /// MCAP files written.
    pub mcap_paths: Vec<String>,
    /// The first MCAP file.
    pub mcap_path: String,
    /// Messages written to MCAP.
    pub log_written: u64,
    /// Per topic: messages written to MCAP (the logger's own count).
    pub log_written_by_topic: BTreeMap<String, u64>,
    /// Per topic: messages the logger dropped (queue full).
    pub log_dropped_by_topic: BTreeMap<String, u64>,
    /// Messages the logger dropped (queue full).
    pub log_dropped_queue: u64,
    /// Messages lost to write errors.
    pub log_dropped_error: u64,
    /// Write errors.
    pub log_errors: u64,
    /// The daemon's CPU time (s, user + system).
    pub cpu_s: f64,
}

/// CPU time (user + system, s) of process `pid` ("self" for this one) from `/proc/<pid>/stat`
/// (clock ticks of 1/100 s, Linux's USER_HZ).
pub fn process_cpu_seconds(pid: &str) -> Option<f64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = text.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let utime: f64 = f.get(11)?.parse().ok()?;
    let stime: f64 = f.get(12)?.parse().ok()?;
    Some((utime + stime) / 100.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_are_nearest_rank() {
        let xs: Vec<f64> = (1..=100).map(f64::from).collect();
        let q = quantiles(&xs);
        assert_eq!((q.p50, q.p90, q.p99, q.max), (50.0, 90.0, 99.0, 100.0));
        assert_eq!(quantiles(&[]).max, 0.0);
        let r = median_range(&[5.0, 1.0, 3.0]);
        assert_eq!((r.p50, r.min, r.max), (3.0, 1.0, 5.0));
        assert_eq!(median_range(&[]), MedianRange::default());
        let m = mean_max(&[1.0, 3.0]);
        assert_eq!((m.mean, m.max, m.n), (2.0, 3.0, 2));
    }
}
