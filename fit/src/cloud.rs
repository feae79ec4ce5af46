//! Point-cloud helpers for fusion: cropping and deterministic voxel-grid downsampling.

use crate::math::Vec3;

/// Keeps the points inside the axis-aligned box `[lo, hi]` (m, same frame as the points).
pub fn crop_box(points: &mut Vec<Vec3>, lo: &Vec3, hi: &Vec3) {
    points.retain(|p| {
        p.x >= lo.x && p.y >= lo.y && p.z >= lo.z && p.x <= hi.x && p.y <= hi.y && p.z <= hi.z
    });
}

/// Voxel-grid downsampling: one point (the centroid) per occupied cube of side `voxel` (m).
/// Output order is sorted by voxel index, so it does not depend on input order or threads.
pub fn voxel_downsample(points: &[Vec3], voxel: f64) -> Vec<Vec3> {
    if voxel <= 0.0 || points.is_empty() {
        return points.to_vec();
    }
    let mut keyed: Vec<([i64; 3], usize)> = points
        .iter()
        .enumerate()
        .filter(|(_, p)| p.x.is_finite() && p.y.is_finite() && p.z.is_finite())
        .map(|(i, p)| {
            (
                [
                    (p.x / voxel).floor() as i64,
                    (p.y / voxel).floor() as i64,
                    (p.z / voxel).floor() as i64,
                ],
                i,
            )
        })
        .collect();
    keyed.sort_unstable();
    let mut out = Vec::new();
    let mut i = 0;
    while i < keyed.len() {
        let key = keyed[i].0;
        let mut sum = Vec3::zeros();
        let mut n = 0.0;
        while i < keyed.len() && keyed[i].0 == key {
            sum += points[keyed[i].1];
            n += 1.0;
            i += 1;
        }
        out.push(sum / n);
    }
    out
}

/// Downsamples to at most `budget` points with a voxel grid: the voxel size (≥ `start`, m)
/// grows ×1.5 until the budget is met, then 6 bisection steps bring the count close to it.
pub fn downsample_to_budget(points: &[Vec3], budget: usize, start: f64) -> Vec<Vec3> {
    if points.len() <= budget {
        return points.to_vec();
    }
    let mut lo = start.max(1e-4);
    let mut out = voxel_downsample(points, lo);
    if out.len() <= budget {
        return out;
    }
    let mut hi = lo;
    loop {
        hi *= 1.5;
        out = voxel_downsample(points, hi);
        if out.len() <= budget || hi > 1.0 {
            break;
        }
        lo = hi;
    }
    for _ in 0..6 {
        let mid = 0.5 * (lo + hi);
        let m = voxel_downsample(points, mid);
        if m.len() <= budget {
            hi = mid;
            out = m;
        } else {
            lo = mid;
        }
    }
    out
}

/// Downsamples to at most `budget` points, starting from the voxel size `guess` (m; e.g. the
/// size the previous frame needed) and correcting it by the surface-sampling law (count ∝
/// voxel⁻²). Usually one or two voxel passes instead of [`downsample_to_budget`]'s ten, which
/// is what a tracker running every frame wants. Returns the cloud and the voxel size used
/// (pass it back as the next `guess`). Deterministic for given inputs.
pub fn downsample_to_budget_warm(points: &[Vec3], budget: usize, guess: f64) -> (Vec<Vec3>, f64) {
    if points.len() <= budget || budget == 0 {
        return (points.to_vec(), guess);
    }
    let mut v = if guess.is_finite() && guess > 1e-4 { guess } else { 0.002 };
    let mut best: Option<(Vec<Vec3>, f64)> = None;
    for _ in 0..6 {
        let out = voxel_downsample(points, v);
        let n = out.len().max(1) as f64;
        let ratio = n / budget as f64;
        if out.len() <= budget {
            let good = ratio >= 0.8;
            best = Some((out, v));
            if good {
                break;
            }
        }
        // Aim a little under the budget.
        v = (v * (ratio / 0.92).sqrt()).clamp(1e-4, 1.0);
    }
    best.unwrap_or_else(|| {
        let out = downsample_to_budget(points, budget, v);
        (out, v)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn voxel_downsample_is_order_independent() {
        let pts: Vec<Vec3> = (0..1000)
            .map(|i| {
                Vec3::new(
                    (i % 10) as f64 * 0.001,
                    ((i / 10) % 10) as f64 * 0.001,
                    (i / 100) as f64 * 0.001,
                )
            })
            .collect();
        let mut rev = pts.clone();
        rev.reverse();
        let a = voxel_downsample(&pts, 0.0025);
        let b = voxel_downsample(&rev, 0.0025);
        assert_eq!(a.len(), b.len());
        for (p, q) in a.iter().zip(&b) {
            assert!((p - q).norm() < 1e-15);
        }
        assert!(downsample_to_budget(&pts, 100, 0.001).len() <= 100);
    }

    #[test]
    fn warm_budget_downsampling_meets_the_budget_from_any_guess() {
        // A 30 cm × 30 cm plane sampled every 0.5 mm.
        let pts: Vec<Vec3> = (0..600 * 600)
            .map(|i| Vec3::new(f64::from(i % 600) * 5e-4, f64::from(i / 600) * 5e-4, 0.0))
            .collect();
        for guess in [1e-3, 0.002, 0.01, 0.05] {
            let (out, v) = downsample_to_budget_warm(&pts, 5000, guess);
            assert!(out.len() <= 5000 && out.len() >= 3000, "{guess}: {} points", out.len());
            // Warm from the returned size: the same result in one pass.
            let (again, v2) = downsample_to_budget_warm(&pts, 5000, v);
            assert_eq!(again.len(), out.len());
            assert_eq!(v2, v);
        }
    }
}
