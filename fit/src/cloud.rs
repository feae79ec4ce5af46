//! Point-cloud helpers for fusion: cropping, deterministic voxel-grid downsampling and
//! voxel-connected clustering.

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
    // Voxel indices packed into one u64 (21 bits per axis, offset) when they fit: the sort
    // then compares one integer. Order is the same as the (x, y, z) index order.
    const BITS: u32 = 21;
    const OFF: i64 = 1 << (BITS - 1);
    let index = |p: &Vec3| {
        [
            (p.x / voxel).floor() as i64,
            (p.y / voxel).floor() as i64,
            (p.z / voxel).floor() as i64,
        ]
    };
    let finite = |p: &Vec3| p.x.is_finite() && p.y.is_finite() && p.z.is_finite();
    let fits = points
        .iter()
        .filter(|p| finite(p))
        .all(|p| index(p).iter().all(|i| (-OFF..OFF).contains(i)));
    if fits {
        let keyed = points
            .iter()
            .enumerate()
            .filter(|(_, p)| finite(p))
            .map(|(i, p)| {
                let k = index(p);
                let key = (((k[0] + OFF) as u64) << (2 * BITS))
                    | (((k[1] + OFF) as u64) << BITS)
                    | ((k[2] + OFF) as u64);
                (key, i as u32)
            })
            .collect();
        return centroids(points, keyed);
    }
    let keyed = points
        .iter()
        .enumerate()
        .filter(|(_, p)| finite(p))
        .map(|(i, p)| (index(p), i as u32))
        .collect();
    centroids(points, keyed)
}

/// Sorts `(voxel key, point index)` pairs and returns one centroid per key, in key order.
fn centroids<K: Ord + Copy>(points: &[Vec3], mut keyed: Vec<(K, u32)>) -> Vec<Vec3> {
    keyed.sort_unstable();
    let mut out = Vec::new();
    let mut i = 0;
    while i < keyed.len() {
        let key = keyed[i].0;
        let mut sum = Vec3::zeros();
        let mut n = 0.0;
        while i < keyed.len() && keyed[i].0 == key {
            sum += points[keyed[i].1 as usize];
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
    let mut v = if guess.is_finite() && guess > 1e-4 {
        guess
    } else {
        0.002
    };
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

/// Clusters of `points`: connected components (26-neighbourhood) of the occupied cubes of side
/// `cell` (m) on a grid in the frame `to_grid` maps points into; returns the points themselves
/// (unmapped), largest cluster first. Deterministic: cells are visited in index order, points
/// keep their input order, and equal sizes keep discovery order.
pub fn voxel_clusters(
    points: &[Vec3],
    cell: f64,
    to_grid: &dyn Fn(&Vec3) -> Vec3,
) -> Vec<Vec<Vec3>> {
    use std::collections::BTreeMap;
    let mut cells: BTreeMap<(i32, i32, i32), Vec<usize>> = BTreeMap::new();
    for (i, p) in points.iter().enumerate() {
        let q = to_grid(p);
        let key = (
            (q.x / cell).floor() as i32,
            (q.y / cell).floor() as i32,
            (q.z / cell).floor() as i32,
        );
        cells.entry(key).or_default().push(i);
    }
    let keys: Vec<(i32, i32, i32)> = cells.keys().copied().collect();
    let mut seen: BTreeMap<(i32, i32, i32), ()> = BTreeMap::new();
    let mut clusters: Vec<Vec<Vec3>> = Vec::new();
    for k in keys {
        if seen.contains_key(&k) {
            continue;
        }
        seen.insert(k, ());
        let mut stack = vec![k];
        let mut pts = Vec::new();
        while let Some(c) = stack.pop() {
            if let Some(ix) = cells.get(&c) {
                pts.extend(ix.iter().map(|i| points[*i]));
            }
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        let n = (c.0 + dx, c.1 + dy, c.2 + dz);
                        if cells.contains_key(&n) && !seen.contains_key(&n) {
                            seen.insert(n, ());
                            stack.push(n);
                        }
                    }
                }
            }
        }
        clusters.push(pts);
    }
    clusters.sort_by_key(|c| std::cmp::Reverse(c.len()));
    clusters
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
            assert!(
                out.len() <= 5000 && out.len() >= 3000,
                "{guess}: {} points",
                out.len()
            );
            // Warm from the returned size: the same result in one pass.
            let (again, v2) = downsample_to_budget_warm(&pts, 5000, v);
            assert_eq!(again.len(), out.len());
            assert_eq!(v2, v);
        }
    }

    #[test]
    fn packed_and_general_voxel_keys_agree() {
        // Near the origin (packed keys) and the same cloud shifted far away (general keys):
        // the same voxel centroids, shifted.
        let pts: Vec<Vec3> = (0..5000)
            .map(|i| {
                let t = f64::from(i);
                Vec3::new(
                    (t * 0.37).sin() * 0.1,
                    (t * 0.11).cos() * 0.1,
                    (t * 0.05).sin() * 0.05,
                )
            })
            .collect();
        let shift = Vec3::new(4096.0, 0.0, 0.0); // 2^21 voxels of 2 mm: beyond 21-bit keys
        let far: Vec<Vec3> = pts.iter().map(|p| p + shift).collect();
        let a = voxel_downsample(&pts, 0.002);
        let b = voxel_downsample(&far, 0.002);
        assert_eq!(a.len(), b.len());
        for (p, q) in a.iter().zip(&b) {
            assert!((p + shift - q).norm() < 1e-6);
        }
    }
}
