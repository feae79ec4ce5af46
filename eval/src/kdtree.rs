//! An exact 3-D kd-tree for nearest-neighbour distances (ADD-S).
//!
//! The tree returns the same minimum squared distance as a brute-force scan, bit for bit: both
//! evaluate [`dist2`] on the candidate points, and a subtree is skipped only when a lower bound
//! of the squared distance to its cell (per-axis offsets to the cell's splitting planes, as in
//! Arya & Mount's incremental search) is *strictly* larger than the best so far.
//! Floating-point subtraction, squaring and the addition of non-negative terms are monotone,
//! so every point in a skipped cell has a computed squared distance at least the bound;
//! skipping it can never lose a smaller (or an equal) value.

use crate::geom::{dist2, V3};

/// Points per leaf (scanned linearly).
const LEAF: usize = 8;

/// A balanced kd-tree over a point cloud, stored implicitly: the points are reordered so that
/// the median of every range is its node, with smaller coordinates on the left.
#[derive(Debug, Clone)]
pub struct KdTree {
    pts: Vec<V3>,
    axis: Vec<u8>,
}

impl KdTree {
    /// Builds the tree (O(n log n)). Non-finite points are kept but never win a query.
    pub fn new(points: &[V3]) -> Self {
        let mut pts = points.to_vec();
        let mut axis = vec![0u8; pts.len()];
        build(&mut pts, &mut axis);
        Self { pts, axis }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.pts.len()
    }

    /// Whether the tree has no points.
    pub fn is_empty(&self) -> bool {
        self.pts.is_empty()
    }

    /// The smallest squared distance from `q` to a point of the tree (`+∞` when empty).
    pub fn nearest_d2(&self, q: &V3) -> f64 {
        self.nearest_d2_below(q, f64::INFINITY)
    }

    /// `min(bound, nearest_d2(q))`. With `bound` the squared distance ([`dist2`]) from `q` to
    /// one of the tree's points — a good guess of the nearest — this *is* `nearest_d2(q)`,
    /// found faster (the search starts pruned).
    pub fn nearest_d2_below(&self, q: &V3, bound: f64) -> f64 {
        let mut best = bound;
        self.search(0, self.pts.len(), q, &mut [0.0; 3], &mut best);
        best
    }

    /// `off[k]` is `q[k]` minus the nearest face of the current cell on axis `k` (0 when `q` is
    /// within the cell's slab), so `off[0]² + off[1]² + off[2]²` — summed in [`dist2`]'s order —
    /// is a lower bound of the computed [`dist2`] of every point in the cell (each term is, and
    /// rounding is monotone). A cell is skipped only when that bound exceeds the best.
    fn search(&self, lo: usize, hi: usize, q: &V3, off: &mut V3, best: &mut f64) {
        if hi - lo <= LEAF {
            for p in &self.pts[lo..hi] {
                let d = dist2(q, p);
                if d < *best {
                    *best = d;
                }
            }
            return;
        }
        let mid = lo + (hi - lo) / 2;
        let a = usize::from(self.axis[mid]);
        let p = &self.pts[mid];
        let d = dist2(q, p);
        if d < *best {
            *best = d;
        }
        let diff = q[a] - p[a];
        let (near, far) = if diff < 0.0 {
            ((lo, mid), (mid + 1, hi))
        } else {
            ((mid + 1, hi), (lo, mid))
        };
        self.search(near.0, near.1, q, off, best);
        let old = off[a];
        off[a] = diff;
        let bound = off[0] * off[0] + off[1] * off[1] + off[2] * off[2];
        if bound <= *best {
            self.search(far.0, far.1, q, off, best);
        }
        off[a] = old;
    }
}

/// The smallest squared distance from `q` to any of `points`, by a linear scan.
pub fn brute_nearest_d2(points: &[V3], q: &V3) -> f64 {
    let mut best = f64::INFINITY;
    for p in points {
        let d = dist2(q, p);
        if d < best {
            best = d;
        }
    }
    best
}

fn build(pts: &mut [V3], axis: &mut [u8]) {
    let n = pts.len();
    if n <= LEAF {
        return;
    }
    // Split on the axis of largest extent.
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in pts.iter() {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let mut a = 0;
    for k in 1..3 {
        if hi[k] - lo[k] > hi[a] - lo[a] {
            a = k;
        }
    }
    let mid = n / 2;
    pts.select_nth_unstable_by(mid, |x, y| x[a].total_cmp(&y[a]));
    axis[mid] = a as u8;
    let (lp, rest) = pts.split_at_mut(mid);
    let (la, rest_a) = axis.split_at_mut(mid);
    build(lp, la);
    build(&mut rest[1..], &mut rest_a[1..]);
}

#[cfg(test)]
mod tests {
    use super::*;
    use dexrig_fit::rng::Rng;

    #[test]
    fn nearest_equals_brute_force_exactly() {
        let mut rng = Rng::new(17);
        for (n, spread) in [(1, 1.0), (7, 1.0), (9, 0.1), (100, 1.0), (3000, 0.2)] {
            // Some duplicated and some coplanar points too.
            let mut pts: Vec<V3> = (0..n)
                .map(|_| {
                    [
                        rng.range(-spread, spread),
                        rng.range(-spread, spread),
                        rng.range(-spread, spread),
                    ]
                })
                .collect();
            if n > 10 {
                pts[3] = pts[5];
                for p in pts.iter_mut().take(n / 4) {
                    p[2] = 0.25;
                }
            }
            let tree = KdTree::new(&pts);
            assert_eq!(tree.len(), n);
            for _ in 0..500 {
                let q = [
                    rng.range(-2.0 * spread, 2.0 * spread),
                    rng.range(-2.0 * spread, 2.0 * spread),
                    rng.range(-2.0 * spread, 2.0 * spread),
                ];
                assert_eq!(
                    tree.nearest_d2(&q).to_bits(),
                    brute_nearest_d2(&pts, &q).to_bits()
                );
            }
            // Queries on the points themselves: exactly zero.
            for p in pts.iter().take(50) {
                assert_eq!(tree.nearest_d2(p), 0.0);
            }
            // Seeded with the distance to some point of the cloud: still the exact minimum.
            for (i, p) in pts.iter().enumerate().take(200) {
                let q = [
                    p[0] + rng.range(-0.1, 0.1),
                    p[1] + rng.range(-0.1, 0.1),
                    p[2],
                ];
                let seed = dist2(&q, &pts[(i * 7) % n]);
                assert_eq!(
                    tree.nearest_d2_below(&q, seed).to_bits(),
                    brute_nearest_d2(&pts, &q).to_bits()
                );
            }
        }
        assert_eq!(KdTree::new(&[]).nearest_d2(&[0.0; 3]), f64::INFINITY);
    }
}
