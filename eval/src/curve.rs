//! Accuracy curves, their areas, and the threshold grids of the upstream evaluations.

use serde::{Deserialize, Serialize};

/// Upper end of the YCB-Video ADD / ADD-S accuracy curve (m): PoseCNN's `max_distance = 0.1`.
pub const YCB_AUC_MAX_M: f64 = 0.1;

/// A curve for plotting: `x[i]` ↦ `y[i]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Curve {
    /// Abscissae (units in the producing function's docs).
    pub x: Vec<f64>,
    /// Ordinates (fractions in [0, 1]).
    pub y: Vec<f64>,
}

/// Area under the ADD (or ADD-S) accuracy–threshold curve from 0 to 0.1 m, normalised to
/// [0, 1], exactly as the YCB-Video toolbox (`plot_accuracy_keyframe.m`, `VOCap`) computes it
/// for PoseCNN and as the YCB-Video results are reported:
///
/// ```text
/// D(D > 0.1) = inf; d = sort(D); accuracy = cumsum(ones(1, n)) / n;
/// rec = d(isfinite(d)); prec = accuracy(isfinite(d));
/// mrec = [0; rec; 0.1]; mpre = [0; prec; prec(end)];  mpre = running max of mpre;
/// i = find(mrec(2:end) ~= mrec(1:end-1)) + 1;
/// ap = sum((mrec(i) - mrec(i-1)) .* mpre(i)) * 10;
/// ```
///
/// `errors_m` are per-frame errors in metres. No error ≤ 0.1 m (or no frame) gives 0 (the
/// toolbox's `try … catch ap = 0` variant). Non-finite errors count as > 0.1 m.
pub fn ycb_auc(errors_m: &[f64]) -> f64 {
    let n = errors_m.len();
    if n == 0 {
        return 0.0;
    }
    let mut d: Vec<f64> = errors_m
        .iter()
        .map(|&e| {
            if e.is_nan() || e > YCB_AUC_MAX_M {
                f64::INFINITY
            } else {
                e
            }
        })
        .collect();
    d.sort_by(f64::total_cmp);
    let mut mrec = vec![0.0];
    let mut mpre = vec![0.0];
    for (k, &e) in d.iter().enumerate() {
        if e.is_finite() {
            mrec.push(e);
            mpre.push((k + 1) as f64 / n as f64);
        }
    }
    if mrec.len() == 1 {
        return 0.0;
    }
    let last = mpre[mpre.len() - 1];
    mrec.push(YCB_AUC_MAX_M);
    mpre.push(last);
    for i in 1..mpre.len() {
        mpre[i] = mpre[i].max(mpre[i - 1]);
    }
    let mut ap = 0.0;
    for i in 1..mrec.len() {
        if mrec[i] != mrec[i - 1] {
            ap += (mrec[i] - mrec[i - 1]) * mpre[i];
        }
    }
    ap * 10.0
}

/// The YCB-Video accuracy curve for plotting: x = sorted errors ≤ 0.1 m (in **mm**), y = the
/// fraction of frames with an error ≤ x; starts at (0, 0) and ends at (100 mm, last).
pub fn ycb_accuracy_curve(errors_m: &[f64]) -> Curve {
    let n = errors_m.len().max(1) as f64;
    let mut d: Vec<f64> = errors_m
        .iter()
        .copied()
        .filter(|e| *e <= YCB_AUC_MAX_M)
        .collect();
    d.sort_by(f64::total_cmp);
    let mut x = vec![0.0];
    let mut y = vec![0.0];
    for (k, e) in d.iter().enumerate() {
        x.push(e * 1000.0);
        y.push((k + 1) as f64 / n);
    }
    let last = y[y.len() - 1];
    x.push(YCB_AUC_MAX_M * 1000.0);
    y.push(last);
    Curve { x, y }
}

/// `numpy.linspace(start, stop, num)` (endpoint included): `i · ((stop − start) / (num − 1)) +
/// start`, the last value set to `stop`, as numpy computes it.
pub fn linspace(start: f64, stop: f64, num: usize) -> Vec<f64> {
    match num {
        0 => Vec::new(),
        1 => vec![start],
        _ => {
            let step = (stop - start) / (num - 1) as f64;
            let mut v: Vec<f64> = (0..num).map(|i| i as f64 * step + start).collect();
            v[num - 1] = stop;
            v
        }
    }
}

/// `numpy.arange(start, stop, step)` for floats: `ceil((stop − start) / step)` values
/// `start + i · δ` with `δ = (start + step) − start`, as numpy's fill computes them.
pub fn arange(start: f64, stop: f64, step: f64) -> Vec<f64> {
    let len = ((stop - start) / step).ceil().max(0.0) as usize;
    let delta = (start + step) - start;
    (0..len)
        .map(|i| match i {
            0 => start,
            1 => start + step,
            _ => start + i as f64 * delta,
        })
        .collect()
}

/// `numpy.trapz(y, x)`: `Σ (x[i+1] − x[i]) · (y[i+1] + y[i]) / 2`.
pub fn trapz(y: &[f64], x: &[f64]) -> f64 {
    x.windows(2)
        .zip(y.windows(2))
        .map(|(xs, ys)| (xs[1] - xs[0]) * (ys[1] + ys[0]) / 2.0)
        .sum()
}

/// Fraction of `data` that is `≤ threshold` (`np.mean((data <= t).astype(float))`).
pub fn fraction_le(data: &[f64], threshold: f64) -> f64 {
    if data.is_empty() {
        return f64::NAN;
    }
    data.iter().filter(|&&d| d <= threshold).count() as f64 / data.len() as f64
}

/// Fraction of `data` that is `< threshold` (BOP's correctness test `e < th`).
pub fn fraction_lt(data: &[f64], threshold: f64) -> f64 {
    if data.is_empty() {
        return f64::NAN;
    }
    data.iter().filter(|&&d| d < threshold).count() as f64 / data.len() as f64
}

/// Mean (`NaN` when empty).
pub fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.iter().sum::<f64>() / v.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ycb_auc_extremes_and_a_hand_computed_case() {
        assert_eq!(ycb_auc(&[0.0; 5]), 1.0);
        assert_eq!(ycb_auc(&[0.2, 0.11, f64::INFINITY]), 0.0);
        assert_eq!(ycb_auc(&[]), 0.0);
        // Errors 0.02 and 0.06 m of two frames: VOCap gives each interval (mrec[i-1], mrec[i]]
        // the accuracy at its right end: 1/2 on (0, 0.02], 1 on (0.02, 0.06] and (0.06, 0.1]:
        // area = 0.02·0.5 + 0.04·1 + 0.04·1 = 0.09, ×10 = 0.9.
        let a = ycb_auc(&[0.06, 0.02]);
        assert!((a - 0.9).abs() < 1e-12, "{a}");
        // A third frame beyond 0.1 m caps the curve at 2/3.
        let b = ycb_auc(&[0.06, 0.02, 0.5]);
        let want = (0.02 / 3.0 + 0.04 * 2.0 / 3.0 + 0.04 * 2.0 / 3.0) * 10.0;
        assert!((b - want).abs() < 1e-12, "{b} {want}");
        let c = ycb_accuracy_curve(&[0.06, 0.02, 0.5]);
        assert_eq!(c.x, vec![0.0, 20.0, 60.0, 100.0]);
        assert_eq!(c.y[3], 2.0 / 3.0);
    }

    #[test]
    fn numpy_grids() {
        let t = linspace(0.0, 50.0, 100);
        assert_eq!(t.len(), 100);
        assert_eq!(t[0], 0.0);
        assert_eq!(t[99], 50.0);
        assert!((t[1] - 50.0 / 99.0).abs() < 1e-15);
        let a = arange(0.05, 0.51, 0.05);
        assert_eq!(a.len(), 10);
        assert!((a[9] - 0.5).abs() < 1e-15 && a[0] == 0.05);
        assert_eq!(
            arange(5.0, 51.0, 5.0),
            vec![5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0, 45.0, 50.0]
        );
        assert!((trapz(&[1.0; 100], &t) - 50.0).abs() < 1e-12);
        assert!((trapz(&[0.0, 1.0], &[0.0, 2.0]) - 1.0).abs() < 1e-15);
    }
}
