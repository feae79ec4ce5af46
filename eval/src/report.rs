//! Per-object aggregation into [`ObjectReport`], the depth look-up VSD needs, and the
//! `EvalInput` / `EvalOutput` JSON documents shared with `tests/py/eval_reference.py`.

use std::collections::{BTreeMap, HashMap};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::curve::{arange, fraction_lt, mean, ycb_accuracy_curve, ycb_auc, Curve};
use crate::geom::{CameraSpec, Pose7, Rigid, V3};
use crate::hand::{evaluate_hand, HandFrame, HandReport};
use crate::object::{ObjectModel, PreparedModel, Symmetry};
use crate::vsd::{vsd_correct_ths, vsd_errors, DepthImage, OwnedDepth};
use crate::EvalError;

/// One frame of an object: estimated and true `T_world_object`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectFrame {
    /// Frame slot of the recording.
    pub frame_slot: u64,
    /// Estimate, [`Pose7`] layout.
    pub est: Pose7,
    /// Truth, [`Pose7`] layout.
    pub gt: Pose7,
}

/// Observed depth per (frame slot, camera serial), for VSD.
pub trait DepthLookup: Sync {
    /// The depth image of `serial` at `frame_slot`, if there is one.
    fn depth(&self, frame_slot: u64, serial: &str) -> Option<DepthImage<'_>>;
}

/// No depth at all: VSD is not computed (`vsd_recall` and `bop_ar` are `null`).
#[derive(Debug, Clone, Copy, Default)]
pub struct NoDepth;

impl DepthLookup for NoDepth {
    fn depth(&self, _: u64, _: &str) -> Option<DepthImage<'_>> {
        None
    }
}

/// Depth images held in memory, keyed by (frame slot, serial).
#[derive(Debug, Clone, Default)]
pub struct DepthStore {
    images: HashMap<(u64, String), OwnedDepth>,
}

impl DepthStore {
    /// An empty store.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds (or replaces) the image of `serial` at `frame_slot`.
    pub fn insert(&mut self, frame_slot: u64, serial: &str, image: OwnedDepth) {
        self.images.insert((frame_slot, serial.to_owned()), image);
    }

    /// Number of images.
    pub fn len(&self) -> usize {
        self.images.len()
    }

    /// Whether the store is empty.
    pub fn is_empty(&self) -> bool {
        self.images.is_empty()
    }
}

impl DepthLookup for DepthStore {
    fn depth(&self, frame_slot: u64, serial: &str) -> Option<DepthImage<'_>> {
        self.images
            .get(&(frame_slot, serial.to_owned()))
            .map(OwnedDepth::view)
    }
}

/// An object's errors in one frame (for plotting over time).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectFrameErrors {
    /// Frame slot.
    pub frame_slot: u64,
    /// ADD (mm).
    pub add_mm: f64,
    /// ADD-S (mm).
    pub add_s_mm: f64,
    /// MSSD (mm), `+∞` (JSON `null`) when BOP's sphere gate fails.
    pub mssd_mm: f64,
    /// MSPD (px, as measured, before the `640 / width` normalisation), one per camera.
    pub mspd_px: Vec<f64>,
    /// VSD errors (one per τ) per camera; `None` where there was no depth image.
    pub vsd: Vec<Option<Vec<f64>>>,
}

/// The per-object summary (`dexrig eval`'s `objects.<name>`). Fractions in [0, 1].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectReport {
    /// Mean ADD (mm).
    pub add_mm: f64,
    /// Mean ADD-S (mm).
    pub add_s_mm: f64,
    /// YCB-Video AUC of ADD, 0–10 cm.
    pub auc_add: f64,
    /// YCB-Video AUC of ADD-S, 0–10 cm.
    pub auc_add_s: f64,
    /// Fraction of frames with ADD < 0.1 · diameter.
    pub recall_add_10pct: f64,
    /// Fraction of frames with ADD-S < 0.1 · diameter.
    pub recall_add_s_10pct: f64,
    /// BOP AR_MSSD: mean over th ∈ 0.05…0.5 of the fraction with MSSD / diameter < th.
    pub mssd_recall: f64,
    /// BOP AR_MSPD: mean over th ∈ 5…50 of the fraction of (frame, camera) with
    /// MSPD · 640 / width < th.
    pub mspd_recall: f64,
    /// BOP AR_VSD: mean over τ and th ∈ 0.05…0.5 of the fraction of (frame, camera) with a
    /// depth image whose e_τ < th; `null` without depth.
    pub vsd_recall: Option<f64>,
    /// BOP AR = mean(AR_VSD, AR_MSSD, AR_MSPD); `null` without VSD.
    pub bop_ar: Option<f64>,
    /// Number of frames evaluated.
    pub frames: usize,
}

/// Everything the object evaluation computes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectEvaluation {
    /// The summary.
    pub report: ObjectReport,
    /// Per-frame errors.
    pub frames: Vec<ObjectFrameErrors>,
    /// The ADD accuracy curve (x in mm, y fraction), [`ycb_accuracy_curve`].
    pub add_curve: Curve,
    /// The ADD-S accuracy curve.
    pub add_s_curve: Curve,
}

/// MSSD correctness thresholds (fractions of the diameter): `np.arange(0.05, 0.51, 0.05)`.
pub fn mssd_correct_ths() -> Vec<f64> {
    arange(0.05, 0.51, 0.05)
}

/// MSPD correctness thresholds (px at a 640-px-wide image): `np.arange(5, 51, 5)`.
pub fn mspd_correct_ths() -> Vec<f64> {
    arange(5.0, 51.0, 5.0)
}

/// Per-frame errors of one object in one frame ([`evaluate_object`] maps this over frames).
pub fn object_frame_errors(
    model: &PreparedModel<'_>,
    cameras: &[CameraSpec],
    frame: &ObjectFrame,
    depth: &dyn DepthLookup,
) -> Result<ObjectFrameErrors, EvalError> {
    let est = Rigid::from_pose7(&frame.est)?;
    let gt = Rigid::from_pose7(&frame.gt)?;
    let mut mspd = Vec::with_capacity(cameras.len());
    let mut vsd = Vec::with_capacity(cameras.len());
    for cam in cameras {
        mspd.push(model.mspd_px(cam, &est, &gt)?);
        vsd.push(match depth.depth(frame.frame_slot, &cam.serial) {
            Some(img) => Some(vsd_errors(model, cam, &frame.est, &frame.gt, &img)?),
            None => None,
        });
    }
    Ok(ObjectFrameErrors {
        frame_slot: frame.frame_slot,
        add_mm: model.add_m(&est, &gt) * 1000.0,
        add_s_mm: model.add_s_m(&est, &gt) * 1000.0,
        mssd_mm: model.mssd_gated_m(&est, &gt) * 1000.0,
        mspd_px: mspd,
        vsd,
    })
}

/// Evaluates one object over its frames (in parallel over frames; results in frame order):
/// per-frame errors, then the [`ObjectReport`] (definitions in the crate docs).
pub fn evaluate_object(
    model: &ObjectModel,
    cameras: &[CameraSpec],
    frames: &[ObjectFrame],
    depth: &dyn DepthLookup,
) -> Result<ObjectEvaluation, EvalError> {
    let pm = PreparedModel::new(model)?;
    for c in cameras {
        c.validate()?;
    }
    let per_frame: Vec<ObjectFrameErrors> = frames
        .par_iter()
        .map(|f| object_frame_errors(&pm, cameras, f, depth))
        .collect::<Result<_, _>>()?;
    Ok(summarise_object(model.diameter_m, cameras, per_frame))
}

/// Just the [`ObjectReport`] of [`evaluate_object`].
pub fn object_report(
    model: &ObjectModel,
    cameras: &[CameraSpec],
    frames: &[ObjectFrame],
    depth: &dyn DepthLookup,
) -> Result<ObjectReport, EvalError> {
    evaluate_object(model, cameras, frames, depth).map(|e| e.report)
}

/// The [`ObjectEvaluation`] of precomputed per-frame errors.
pub fn summarise_object(
    diameter_m: f64,
    cameras: &[CameraSpec],
    per_frame: Vec<ObjectFrameErrors>,
) -> ObjectEvaluation {
    let add_m: Vec<f64> = per_frame.iter().map(|f| f.add_mm / 1000.0).collect();
    let add_s_m: Vec<f64> = per_frame.iter().map(|f| f.add_s_mm / 1000.0).collect();
    let add_mm: Vec<f64> = per_frame.iter().map(|f| f.add_mm).collect();
    let add_s_mm: Vec<f64> = per_frame.iter().map(|f| f.add_s_mm).collect();
    let mssd_norm: Vec<f64> = per_frame
        .iter()
        .map(|f| f.mssd_mm / 1000.0 / diameter_m)
        .collect();
    let mut mspd_norm = Vec::new();
    let mut vsd_by_tau: Vec<Vec<f64>> = Vec::new();
    for f in &per_frame {
        for (c, (px, vsd)) in cameras.iter().zip(f.mspd_px.iter().zip(&f.vsd)) {
            mspd_norm.push(640.0 / f64::from(c.width) * px);
            if let Some(v) = vsd {
                if vsd_by_tau.is_empty() {
                    vsd_by_tau = vec![Vec::new(); v.len()];
                }
                for (list, e) in vsd_by_tau.iter_mut().zip(v) {
                    list.push(*e);
                }
            }
        }
    }
    let recall_mean = |errors: &[f64], ths: &[f64]| {
        mean(&ths.iter().map(|&t| recall(errors, t)).collect::<Vec<f64>>())
    };
    let mssd_recall = recall_mean(&mssd_norm, &mssd_correct_ths());
    let mspd_recall = recall_mean(&mspd_norm, &mspd_correct_ths());
    let vsd_recall = (!vsd_by_tau.is_empty()).then(|| {
        let ths = vsd_correct_ths();
        let all: Vec<f64> = vsd_by_tau
            .iter()
            .flat_map(|errs| ths.iter().map(move |&t| recall(errs, t)))
            .collect();
        mean(&all)
    });
    let d10 = 0.1 * diameter_m;
    let report = ObjectReport {
        add_mm: mean(&add_mm),
        add_s_mm: mean(&add_s_mm),
        auc_add: ycb_auc(&add_m),
        auc_add_s: ycb_auc(&add_s_m),
        recall_add_10pct: recall(&add_m, d10),
        recall_add_s_10pct: recall(&add_s_m, d10),
        mssd_recall,
        mspd_recall,
        vsd_recall,
        bop_ar: vsd_recall.map(|v| (v + mssd_recall + mspd_recall) / 3.0),
        frames: per_frame.len(),
    };
    ObjectEvaluation {
        report,
        add_curve: ycb_accuracy_curve(&add_m),
        add_s_curve: ycb_accuracy_curve(&add_s_m),
        frames: per_frame,
    }
}

/// BOP's `calc_recall` over one target per entry: the fraction with error `< th` (0 when
/// there is no target).
fn recall(errors: &[f64], th: f64) -> f64 {
    if errors.is_empty() {
        0.0
    } else {
        fraction_lt(errors, th)
    }
}

/// One object of an [`EvalInput`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectInput {
    /// Name (the key of the output's `objects`).
    pub name: String,
    /// Model vertices (object frame, m).
    pub points: Vec<V3>,
    /// Model triangles.
    pub faces: Vec<[u32; 3]>,
    /// Diameter (m).
    pub diameter_m: f64,
    /// Symmetry transformations, identity included.
    pub symmetries: Vec<Symmetry>,
    /// Frames.
    pub frames: Vec<ObjectFrame>,
}

impl ObjectInput {
    /// The model part.
    pub fn model(&self) -> ObjectModel {
        ObjectModel {
            points: self.points.clone(),
            faces: self.faces.clone(),
            diameter_m: self.diameter_m,
            symmetries: self.symmetries.clone(),
        }
    }
}

/// The hand part of an [`EvalInput`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HandInput {
    /// Frames.
    pub frames: Vec<HandFrame>,
}

/// Where the observed depth image of one (frame, camera) is: a `.npy` file of shape
/// `(height, width)`, dtype `<u2` (mm) or `<f4` (m), C order; a relative path is relative
/// to the directory of the JSON file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DepthRef {
    /// Frame slot.
    pub frame_slot: u64,
    /// Camera serial.
    pub serial: String,
    /// Path of the `.npy` file.
    pub path: String,
}

/// The depth part of an [`EvalInput`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DepthInput {
    /// One entry per (frame, camera) with depth.
    pub images: Vec<DepthRef>,
}

/// The input document of `tests/py/eval_reference.py` (and `dexrig eval --dump-input`):
/// see that script's docstring for the JSON layout, which this struct serialises to.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalInput {
    /// Objects.
    pub objects: Vec<ObjectInput>,
    /// Cameras.
    pub cameras: Vec<CameraSpec>,
    /// Hand keypoints, or `null`.
    #[serde(default)]
    pub hand: Option<HandInput>,
    /// Observed depth for VSD, or `null` (then `vsd_recall` and `bop_ar` are `null`).
    #[serde(default)]
    pub depth: Option<DepthInput>,
}

/// The output document: `{"objects": {name: ObjectReport}, "hand": HandReport | null}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalOutput {
    /// Per-object reports by name.
    pub objects: BTreeMap<String, ObjectReport>,
    /// The hand report.
    pub hand: Option<HandReport>,
}

/// Evaluates a whole [`EvalInput`]; `depth` supplies the images its `depth` section names
/// (this crate does no IO; pass [`NoDepth`] to skip VSD).
pub fn evaluate_input(input: &EvalInput, depth: &dyn DepthLookup) -> Result<EvalOutput, EvalError> {
    let mut objects = BTreeMap::new();
    for o in &input.objects {
        let e = evaluate_object(&o.model(), &input.cameras, &o.frames, depth)?;
        objects.insert(o.name.clone(), e.report);
    }
    let hand = match &input.hand {
        Some(h) => Some(evaluate_hand(&h.frames)?.report),
        None => None,
    };
    Ok(EvalOutput { objects, hand })
}
