//! Hand keypoint errors as dex-ycb-toolkit's `hpe_eval.py` computes them: the FreiHAND
//! `EvalUtil` (per-keypoint mean error, PCK curves on `np.linspace(0, 50, 100)` mm, AUC by
//! `np.trapz` normalised by the threshold span, all averaged over keypoints) fed with
//! keypoints in **millimetres**, for the absolute, root-relative (keypoint 0 subtracted) and
//! Procrustes-aligned (`align_w_scale`) variants.

use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

use crate::curve::{fraction_le, linspace, mean, trapz, Curve};
use crate::geom::V3;
use crate::EvalError;

/// `_AUC_VAL_MIN` of `hpe_eval.py` (mm).
pub const PCK_MIN_MM: f64 = 0.0;
/// `_AUC_VAL_MAX` of `hpe_eval.py` (mm).
pub const PCK_MAX_MM: f64 = 50.0;
/// `_AUC_STEPS` of `hpe_eval.py`: the number of thresholds (`np.linspace(0, 50, 100)`).
pub const PCK_STEPS: usize = 100;

/// One frame of hand keypoints (world frame, metres), estimate and truth in the same order
/// (21 in the MANO/DexYCB order; any common count is accepted).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HandFrame {
    /// Frame slot of the recording.
    pub frame_slot: u64,
    /// Estimated keypoints (m).
    pub est: Vec<V3>,
    /// True keypoints (m).
    pub gt: Vec<V3>,
}

/// FreiHAND `eval.py` `align_w_scale(mtx1, mtx2)` as used by `hpe_eval.py`
/// (`align_w_scale(kpt_gt, kpt_pred)`): `pred` aligned to `gt` by a similarity transform.
/// Both are centred on their means and divided by their Frobenius norms (each `+ 1e-8`);
/// `R, s = scipy.linalg.orthogonal_procrustes(gt_n, pred_n)` (SVD `U Σ Vᵀ` of `gt_nᵀ pred_n`,
/// `R = U Vᵀ` — no reflection correction, as upstream — and `s = Σ σᵢ`); the result is
/// `pred_n Rᵀ · s · ‖gt_c‖ + mean(gt)`. Units are those of the input (`hpe_eval.py`: mm).
pub fn align_w_scale(gt: &[V3], pred: &[V3]) -> Vec<V3> {
    let n = gt.len().min(pred.len());
    if n == 0 {
        return Vec::new();
    }
    let centre = |m: &[V3]| {
        let mut c = [0.0; 3];
        for p in m {
            for k in 0..3 {
                c[k] += p[k];
            }
        }
        c.map(|v| v / n as f64)
    };
    let t1 = centre(&gt[..n]);
    let t2 = centre(&pred[..n]);
    let normalised = |m: &[V3], t: &V3| {
        let c: Vec<V3> = m
            .iter()
            .map(|p| [p[0] - t[0], p[1] - t[1], p[2] - t[2]])
            .collect();
        let s = c.iter().flatten().map(|v| v * v).sum::<f64>().sqrt() + 1e-8;
        (c.iter().map(|p| p.map(|v| v / s)).collect::<Vec<V3>>(), s)
    };
    let (a, s1) = normalised(&gt[..n], &t1);
    let (b, _s2) = normalised(&pred[..n], &t2);
    // M = Aᵀ B.
    let mut m = Matrix3::<f64>::zeros();
    for (pa, pb) in a.iter().zip(&b) {
        for i in 0..3 {
            for j in 0..3 {
                m[(i, j)] += pa[i] * pb[j];
            }
        }
    }
    let svd = m.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return vec![t1; n];
    };
    let r = u * v_t;
    let s: f64 = svd.singular_values.iter().sum();
    b.iter()
        .map(|p| {
            let mut q = [0.0; 3];
            for (j, qj) in q.iter_mut().enumerate() {
                // (B Rᵀ)_j = Σ_k B_k R_jk.
                let v = p[0] * r[(j, 0)] + p[1] * r[(j, 1)] + p[2] * r[(j, 2)];
                *qj = v * s * s1 + t1[j];
            }
            q
        })
        .collect()
}

/// FreiHAND `utils/eval_util.py` `EvalUtil`: per-keypoint error lists (mm).
#[derive(Debug, Clone, Default)]
pub struct EvalUtil {
    data: Vec<Vec<f64>>,
}

/// What `EvalUtil.get_measures` returns.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PckMeasures {
    /// Mean over keypoints of each keypoint's mean error (mm): MPJPE.
    pub epe_mean_mm: f64,
    /// Mean over keypoints of each keypoint's median error (mm).
    pub epe_median_mm: f64,
    /// Mean over keypoints of `trapz(pck, thresholds) / trapz(1, thresholds)`.
    pub auc: f64,
    /// The PCK curve: thresholds (mm) ↦ mean over keypoints of the fraction `≤` threshold.
    pub pck: Curve,
    /// Each keypoint's mean error (mm).
    pub per_keypoint_mm: Vec<f64>,
}

impl EvalUtil {
    /// `num_kp` empty lists.
    pub fn new(num_kp: usize) -> Self {
        Self {
            data: vec![Vec::new(); num_kp],
        }
    }

    /// `feed(gt, vis = 1, pred)`: appends each keypoint's Euclidean error.
    pub fn feed(&mut self, gt: &[V3], pred: &[V3]) {
        for (k, (g, p)) in gt.iter().zip(pred).enumerate() {
            let d = crate::geom::dist2(g, p).sqrt();
            if let Some(list) = self.data.get_mut(k) {
                list.push(d);
            }
        }
    }

    /// `get_measures(val_min, val_max, steps)`. Keypoints without data are skipped, as
    /// upstream.
    pub fn get_measures(&self, val_min: f64, val_max: f64, steps: usize) -> PckMeasures {
        let thresholds = linspace(val_min, val_max, steps);
        let norm = trapz(&vec![1.0; thresholds.len()], &thresholds);
        let mut means = Vec::new();
        let mut medians = Vec::new();
        let mut aucs = Vec::new();
        let mut curve = vec![0.0; thresholds.len()];
        let mut used = 0usize;
        for data in &self.data {
            if data.is_empty() {
                continue;
            }
            used += 1;
            means.push(mean(data));
            medians.push(median(data));
            let pck: Vec<f64> = thresholds.iter().map(|&t| fraction_le(data, t)).collect();
            aucs.push(trapz(&pck, &thresholds) / norm);
            for (c, p) in curve.iter_mut().zip(&pck) {
                *c += p;
            }
        }
        for c in &mut curve {
            *c /= used as f64;
        }
        PckMeasures {
            epe_mean_mm: mean(&means),
            epe_median_mm: mean(&medians),
            auc: mean(&aucs),
            pck: Curve {
                x: thresholds,
                y: curve,
            },
            per_keypoint_mm: self.data.iter().map(|d| mean(d)).collect(),
        }
    }
}

/// `np.median`.
pub fn median(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n % 2 == 1 {
        s[n / 2]
    } else {
        (s[n / 2 - 1] + s[n / 2]) / 2.0
    }
}

/// Per-frame hand errors (mm), for plotting over time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HandFrameErrors {
    /// Frame slot.
    pub frame_slot: u64,
    /// Mean keypoint error, absolute (mm).
    pub mpjpe_mm: f64,
    /// Mean keypoint error after `align_w_scale` (mm).
    pub pa_mpjpe_mm: f64,
    /// Mean keypoint error, root-relative (mm).
    pub rr_mpjpe_mm: f64,
}

/// The hand summary (`dexrig eval`'s `hand` object).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HandReport {
    /// MPJPE, absolute (mm): `hpe_eval.py` `absolute.mpjpe`.
    pub mpjpe_mm: f64,
    /// PA-MPJPE (mm): `hpe_eval.py` `procrustes.mpjpe`.
    pub pa_mpjpe_mm: f64,
    /// AUC of the absolute PCK curve on 0–50 mm: `absolute.auc`.
    pub auc_50mm: f64,
    /// AUC of the Procrustes-aligned PCK curve on 0–50 mm: `procrustes.auc`.
    pub pa_auc_50mm: f64,
    /// Absolute mean error of each keypoint (mm).
    pub per_keypoint_mm: Vec<f64>,
    /// Number of frames evaluated.
    pub frames: usize,
}

/// Everything the hand evaluation computes: the report, the root-relative variant, the PCK
/// curves and per-frame errors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HandEvaluation {
    /// The summary.
    pub report: HandReport,
    /// Root-relative measures (`hpe_eval.py` `root-relative`).
    pub root_relative: PckMeasures,
    /// Absolute measures (the report's source, with the PCK curve).
    pub absolute: PckMeasures,
    /// Procrustes-aligned measures.
    pub procrustes: PckMeasures,
    /// Per-frame errors.
    pub frames: Vec<HandFrameErrors>,
}

/// Just the [`HandReport`] of [`evaluate_hand`].
pub fn hand_report(frames: &[HandFrame]) -> Result<HandReport, EvalError> {
    evaluate_hand(frames).map(|e| e.report)
}

/// Evaluates hand keypoints as `hpe_eval.py` `HPEEvaluator.evaluate`: metres are converted to
/// millimetres (`joint_3d *= 1000`), every keypoint is visible.
pub fn evaluate_hand(frames: &[HandFrame]) -> Result<HandEvaluation, EvalError> {
    let num_kp = frames.first().map_or(21, |f| f.gt.len());
    let mut ab = EvalUtil::new(num_kp);
    let mut rr = EvalUtil::new(num_kp);
    let mut pa = EvalUtil::new(num_kp);
    let mut per_frame = Vec::with_capacity(frames.len());
    for f in frames {
        if f.gt.len() != num_kp || f.est.len() != num_kp || num_kp == 0 {
            return Err(EvalError::KeypointCount {
                frame_slot: f.frame_slot,
                expected: num_kp,
                est: f.est.len(),
                gt: f.gt.len(),
            });
        }
        if f.gt.iter().chain(&f.est).flatten().any(|v| !v.is_finite()) {
            return Err(EvalError::NonFinite(format!(
                "hand keypoints of frame {}",
                f.frame_slot
            )));
        }
        let to_mm = |v: &[V3]| v.iter().map(|p| p.map(|c| c * 1000.0)).collect::<Vec<V3>>();
        let gt = to_mm(&f.gt);
        let est = to_mm(&f.est);
        let root = |v: &[V3]| {
            let r = v[0];
            v.iter()
                .map(|p| [p[0] - r[0], p[1] - r[1], p[2] - r[2]])
                .collect::<Vec<V3>>()
        };
        let aligned = align_w_scale(&gt, &est);
        let (gt_rr, est_rr) = (root(&gt), root(&est));
        ab.feed(&gt, &est);
        rr.feed(&gt_rr, &est_rr);
        pa.feed(&gt, &aligned);
        let frame_mean = |a: &[V3], b: &[V3]| {
            a.iter()
                .zip(b)
                .map(|(x, y)| crate::geom::dist2(x, y).sqrt())
                .sum::<f64>()
                / num_kp as f64
        };
        per_frame.push(HandFrameErrors {
            frame_slot: f.frame_slot,
            mpjpe_mm: frame_mean(&gt, &est),
            pa_mpjpe_mm: frame_mean(&gt, &aligned),
            rr_mpjpe_mm: frame_mean(&gt_rr, &est_rr),
        });
    }
    let absolute = ab.get_measures(PCK_MIN_MM, PCK_MAX_MM, PCK_STEPS);
    let root_relative = rr.get_measures(PCK_MIN_MM, PCK_MAX_MM, PCK_STEPS);
    let procrustes = pa.get_measures(PCK_MIN_MM, PCK_MAX_MM, PCK_STEPS);
    Ok(HandEvaluation {
        report: HandReport {
            mpjpe_mm: absolute.epe_mean_mm,
            pa_mpjpe_mm: procrustes.epe_mean_mm,
            auc_50mm: absolute.auc,
            pa_auc_50mm: procrustes.auc,
            per_keypoint_mm: absolute.per_keypoint_mm.clone(),
            frames: frames.len(),
        },
        root_relative,
        absolute,
        procrustes,
        frames: per_frame,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::{Rigid, V3};
    use dexrig_fit::rng::Rng;

    fn random_hand(rng: &mut Rng) -> Vec<V3> {
        (0..21)
            .map(|_| {
                [
                    rng.range(-0.08, 0.08),
                    rng.range(-0.08, 0.08),
                    rng.range(0.4, 0.6),
                ]
            })
            .collect()
    }

    #[test]
    fn procrustes_of_a_scaled_rotated_translated_copy_is_zero() {
        let mut rng = Rng::new(5);
        // In mm, as hpe_eval.py aligns.
        let gt: Vec<V3> = random_hand(&mut rng)
            .iter()
            .map(|p| p.map(|v| v * 1000.0))
            .collect();
        let q = rng.unit_vector();
        let t = Rigid::from_pose7(&[q.x, q.y, q.z, 0.7, 300.0, -200.0, 100.0]).unwrap();
        let pred: Vec<V3> = gt.iter().map(|p| t.apply(&p.map(|v| v * 1.3))).collect();
        let aligned = align_w_scale(&gt, &pred);
        for (a, g) in aligned.iter().zip(&gt) {
            assert!(crate::geom::dist2(a, g).sqrt() < 1e-6, "{a:?} {g:?}");
        }
        // And the error of a noisy copy is below the unaligned one.
        let noisy: Vec<V3> = pred
            .iter()
            .map(|p| [p[0] + rng.range(-10.0, 10.0), p[1], p[2]])
            .collect();
        let mut pa = EvalUtil::new(21);
        pa.feed(&gt, &align_w_scale(&gt, &noisy));
        let mut ab = EvalUtil::new(21);
        ab.feed(&gt, &noisy);
        let (m_pa, m_ab) = (
            pa.get_measures(0.0, 50.0, 100),
            ab.get_measures(0.0, 50.0, 100),
        );
        assert!(m_pa.epe_mean_mm < m_ab.epe_mean_mm);
        assert!(m_pa.epe_mean_mm > 0.0);
    }

    #[test]
    fn auc_is_one_at_zero_error_and_zero_beyond_the_range() {
        let mut rng = Rng::new(6);
        let frames: Vec<HandFrame> = (0..5)
            .map(|i| {
                let gt = random_hand(&mut rng);
                HandFrame {
                    frame_slot: i,
                    est: gt.clone(),
                    gt,
                }
            })
            .collect();
        let e = evaluate_hand(&frames).unwrap();
        assert_eq!(e.report.auc_50mm, 1.0);
        // Upstream's first threshold is 0 mm and counts only exact zeros; the alignment
        // (its `+ 1e-8` in the norms) leaves ~1e-8 mm, so PCK(0) may be 0 and the first
        // trapezoid (half a grid cell, 1/198) lost.
        assert!(e.report.pa_auc_50mm >= 1.0 - 0.5 / 99.0 - 1e-12);
        assert_eq!(e.report.mpjpe_mm, 0.0);
        assert!(e.report.pa_mpjpe_mm < 1e-6);
        assert_eq!(e.report.per_keypoint_mm, vec![0.0; 21]);
        // Every keypoint 6 cm off (> 50 mm): PCK is 0 everywhere.
        let off: Vec<HandFrame> = frames
            .iter()
            .map(|f| HandFrame {
                frame_slot: f.frame_slot,
                est: f.gt.iter().map(|p| [p[0] + 0.06, p[1], p[2]]).collect(),
                gt: f.gt.clone(),
            })
            .collect();
        let e = evaluate_hand(&off).unwrap();
        assert_eq!(e.report.auc_50mm, 0.0);
        assert!((e.report.mpjpe_mm - 60.0).abs() < 1e-9);
        // A pure translation is removed by Procrustes (and by root-relative alignment).
        assert!(e.report.pa_mpjpe_mm < 1e-6 && e.root_relative.epe_mean_mm < 1e-9);
        assert_eq!(e.report.frames, 5);
    }

    #[test]
    fn auc_of_a_constant_error_is_the_fraction_of_the_range_above_it() {
        // Error exactly 25 mm everywhere → PCK 0 below 25 mm and 1 from the first threshold
        // ≥ 25 mm; the trapezoid area, normalised by 50 mm, is 0.5 up to one grid cell.
        let gt = vec![[0.0, 0.0, 0.5]; 21];
        let est = vec![[0.025, 0.0, 0.5]; 21];
        let e = evaluate_hand(&[HandFrame {
            frame_slot: 0,
            est,
            gt,
        }])
        .unwrap();
        let cell = 50.0 / 99.0 / 50.0;
        assert!(
            (e.report.auc_50mm - 0.5).abs() <= cell,
            "{}",
            e.report.auc_50mm
        );
        assert!((e.report.mpjpe_mm - 25.0).abs() < 1e-9);
    }

    #[test]
    fn mismatched_keypoints_are_an_error() {
        let f = HandFrame {
            frame_slot: 3,
            est: vec![[0.0; 3]; 20],
            gt: vec![[0.0; 3]; 21],
        };
        assert!(evaluate_hand(&[f]).is_err());
    }
}
