//! A frame set as the tracker takes it (each camera's [`Frame`]: header, depth, and its
//! back-projected points), the results of fitting one ([`SetReport`]), and the pipeline's
//! flags from the command line, which the `dexrig.config` record keeps.

use dexrig_contract::FrameHeader;
use dexrig_fit::joint::ModelFit;
use dexrig_fit::math::{Pose, Vec3};

use crate::assembler::FrameSet;
use crate::budget::Work;
use crate::fusion::FusionStats;

/// A received frame: its header and a copy of its depth.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// The header as received.
    pub header: FrameHeader,
    /// Depth values (row-major, `header.stride_px` per row).
    pub depth: Vec<u16>,
    /// Its back-projected points inside the crop box (m, table frame).
    pub points: Vec<Vec3>,
}

/// A frame set of received frames.
pub type Set = FrameSet<Frame>;

/// Pipeline options from the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PipelineFlags {
    /// Start (and re-start after loss) hand and objects from the truth service.
    pub init_from_truth: bool,
    /// Subscribe to the truth service and record it (`/truth/poses`) without fitting from
    /// it, so the recording can be scored (`dexrig eval`). Implied by `init_from_truth`.
    pub record_truth: bool,
}

impl PipelineFlags {
    /// Whether the truth service is subscribed to (and its messages recorded).
    #[must_use]
    pub fn takes_truth(self) -> bool {
        self.init_from_truth || self.record_truth
    }

    /// The flags as the `dexrig.config` record writes them (`--init-from-truth`,
    /// `--record-truth`, space-separated; empty for none).
    #[must_use]
    pub fn to_args(self) -> String {
        let mut v = Vec::new();
        if self.init_from_truth {
            v.push("--init-from-truth");
        }
        if self.record_truth {
            v.push("--record-truth");
        }
        v.join(" ")
    }

    /// The flags of a `dexrig.config` record's flag string ([`Self::to_args`]).
    #[must_use]
    pub fn from_args(args: &str) -> Self {
        let has = |f: &str| args.split_whitespace().any(|a| a == f);
        Self {
            init_from_truth: has("--init-from-truth"),
            record_truth: has("--record-truth"),
        }
    }
}

/// The results of one set.
#[derive(Debug, Clone, Default)]
pub struct SetReport {
    /// Set sequence.
    pub sequence: u64,
    /// Its frame slot (the cameras' device frame counter).
    pub slot: u64,
    /// The work it was fitted with.
    pub work: Work,
    /// LM passes run.
    pub passes: usize,
    /// Points fitted.
    pub fusion: FusionStats,
    /// Per object: pose now (m, world), `None` while unposed.
    pub objects: Vec<Option<Pose>>,
    /// Per object: its fit.
    pub object_fits: Vec<ModelFit>,
    /// Per object: lost this set.
    pub objects_lost: Vec<bool>,
    /// Per object: confidence (0–1).
    pub object_conf: Vec<f64>,
    /// The hand's fit, when tracked.
    pub hand_fit: Option<ModelFit>,
    /// Hand lost this set.
    pub hand_lost: bool,
    /// Hand confidence (0–1).
    pub hand_conf: f64,
    /// The hand's 21 keypoints (m, world), when tracked.
    pub keypoints: Option<[Vec3; 21]>,
    /// The hand worker's result taken on this set: `find`, `check` or `shape`.
    pub worker_taken: Option<&'static str>,
    /// The object detector's result was taken on this set.
    pub detect_taken: bool,
    /// Re-initialisations this set.
    pub reinits: u64,
    /// The fit's own time (ms): the only field two runs of the same sets may differ in.
    pub fit_ms: f64,
}
