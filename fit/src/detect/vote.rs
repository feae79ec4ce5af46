//! Voting: each scene reference point pairs with the scene points within one model diameter,
//! looks the pairs' features up in the model's table (with spreading), and votes for
//! (model point, α) in its own accumulator, each scene pair at most once per cell (Vidal et
//! al.'s flag). The peak of each accumulator is one pose; the poses are clustered and the
//! clusters' votes summed.

use super::feature::{alpha, pose_from_alpha, ppf, to_canonical};
use super::model::{subsample_oriented, PpfModel};
use super::scene::DetectScene;
use super::DetectParams;
use crate::math::{Pose, Vec3};
use rayon::prelude::*;

/// A pose hypothesis and its votes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hypothesis {
    /// `T_world_object`.
    pub pose: Pose,
    /// Votes.
    pub votes: f64,
}

/// One (model point, α bin) cell of a reference point's accumulator.
#[derive(Clone, Copy)]
struct Cell {
    /// The sum of the α (rad) voted into it, for the peak's mean α.
    sum: f64,
    /// Votes.
    votes: u32,
    /// The last scene point that voted into it (one vote per scene pair and cell).
    flag: u32,
}

impl Cell {
    const EMPTY: Self = Self {
        sum: 0.0,
        votes: 0,
        flag: u32::MAX,
    };
}

/// A uniform grid over points, for the neighbours within one cell side.
struct Grid {
    cell: f64,
    /// (cell key, point index), sorted.
    keys: Vec<((i64, i64, i64), u32)>,
}

impl Grid {
    fn key(&self, p: &Vec3) -> (i64, i64, i64) {
        (
            (p.x / self.cell).floor() as i64,
            (p.y / self.cell).floor() as i64,
            (p.z / self.cell).floor() as i64,
        )
    }

    fn new(points: &[Vec3], cell: f64) -> Self {
        let mut g = Self {
            cell,
            keys: Vec::with_capacity(points.len()),
        };
        let keys: Vec<_> = points
            .iter()
            .enumerate()
            .map(|(i, p)| (g.key(p), i as u32))
            .collect();
        g.keys = keys;
        g.keys.sort_unstable();
        g
    }

    /// Indices of the points within `r` (≤ the cell side) of `p`, in index order per cell.
    fn within(&self, points: &[Vec3], p: &Vec3, r: f64, out: &mut Vec<u32>) {
        out.clear();
        let c = self.key(p);
        let r2 = r * r;
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let k = (c.0 + dx, c.1 + dy, c.2 + dz);
                    let start = self.keys.partition_point(|e| e.0 < k);
                    for e in self.keys[start..].iter().take_while(|e| e.0 == k) {
                        if (points[e.1 as usize] - p).norm_squared() <= r2 {
                            out.push(e.1);
                        }
                    }
                }
            }
        }
    }
}

/// Votes `model` into `scene` and returns the pose clusters, most votes first.
pub fn vote(model: &PpfModel, scene: &DetectScene<'_>, params: &DetectParams) -> Vec<Hypothesis> {
    let oriented: Vec<(Vec3, Vec3)> = scene
        .points
        .iter()
        .copied()
        .zip(scene.normals.iter().copied())
        .collect();
    let sub = subsample_oriented(&oriented, model.step(), 30f64.to_radians());
    if sub.len() < 3 {
        return Vec::new();
    }
    let pts: Vec<Vec3> = sub.iter().map(|s| s.0).collect();
    let nrm: Vec<Vec3> = sub.iter().map(|s| s.1).collect();
    let diameter = model.diameter();
    let grid = Grid::new(&pts, diameter);
    let refs: Vec<usize> = (0..pts.len()).step_by(params.ref_stride.max(1)).collect();
    let n_alpha = params.angle_bins as usize;
    let n_model = model.points().len();
    let two_pi = std::f64::consts::TAU;
    let bin_per_rad = n_alpha as f64 / two_pi;
    let peaks: Vec<Option<Hypothesis>> = refs
        .par_iter()
        .map_init(
            || {
                (
                    vec![Cell::EMPTY; n_model * n_alpha],
                    Vec::new(),
                    Vec::new(),
                    Vec::<u32>::new(),
                )
            },
            |(acc, near, keys, touched), &r| {
                // Only the cells this reference voted in are cleared afterwards (clearing the
                // whole accumulator per reference cost more than the voting).
                touched.clear();
                let (sr, nr) = (pts[r], nrm[r]);
                let canon = to_canonical(&sr, &nr);
                grid.within(&pts, &sr, diameter, near);
                for &i in near.iter() {
                    if i as usize == r {
                        continue;
                    }
                    let Some(f) = ppf(&sr, &nr, &pts[i as usize], &nrm[i as usize]) else {
                        continue;
                    };
                    let a_s = alpha(&canon, &pts[i as usize]);
                    model.quantiser().spread_keys(&f, keys);
                    for &key in keys.iter() {
                        for e in model.entries(key) {
                            let mut a = f64::from(e.alpha) - a_s;
                            if a < 0.0 {
                                a += two_pi;
                            }
                            let bin = ((a * bin_per_rad) as usize).min(n_alpha - 1);
                            let idx = e.point as usize * n_alpha + bin;
                            // One cache line per vote: count, flag and sum side by side.
                            let c = &mut acc[idx];
                            if c.flag != i {
                                if c.votes == 0 {
                                    touched.push(idx as u32);
                                }
                                c.flag = i;
                                c.votes += 1;
                                c.sum += a;
                            }
                        }
                    }
                }
                let mut best = (0usize, 0u32);
                for &t in touched.iter() {
                    let t = t as usize;
                    let v = acc[t].votes;
                    if v > best.1 || (v == best.1 && t < best.0) {
                        best = (t, v);
                    }
                }
                let (best, votes) = best;
                let mean_alpha = if votes > 0 {
                    acc[best].sum / f64::from(votes)
                } else {
                    0.0
                };
                for &t in touched.iter() {
                    acc[t as usize] = Cell::EMPTY;
                }
                if votes < 3 {
                    return None;
                }
                let mp = best / n_alpha;
                // The mean α of the peak's votes, not its bin's centre: exact for exact data.
                let a = mean_alpha;
                Some(Hypothesis {
                    pose: pose_from_alpha(&canon, model.canonical(mp), a),
                    votes: f64::from(votes),
                })
            },
        )
        .collect();
    let mut hyps: Vec<Hypothesis> = peaks.into_iter().flatten().collect();
    cluster(&mut hyps, model, params)
}

/// Greedy pose clustering (Drost et al.): best-voted first, each pose joins the first cluster
/// whose seed is within the translation (of the model centre) and rotation thresholds, or
/// seeds a new one. A cluster's pose is its seed; its votes are the sum of its members'.
pub fn cluster(
    hyps: &mut [Hypothesis],
    model: &PpfModel,
    params: &DetectParams,
) -> Vec<Hypothesis> {
    hyps.sort_by(|a, b| b.votes.total_cmp(&a.votes));
    let t_gate = params.cluster_t_rel * model.diameter();
    let c = model.centre();
    let mut out: Vec<(Hypothesis, Vec3)> = Vec::new();
    for h in hyps.iter() {
        let ch = h.pose.transform_point(&c.into()).coords;
        match out.iter_mut().find(|(s, cs)| {
            (cs - ch).norm() < t_gate
                && s.pose.rotation.angle_to(&h.pose.rotation) < params.cluster_r_rad
        }) {
            Some((s, _)) => s.votes += h.votes,
            None => out.push((*h, ch)),
        }
    }
    let mut out: Vec<Hypothesis> = out.into_iter().map(|(h, _)| h).collect();
    out.sort_by(|a, b| b.votes.total_cmp(&a.votes));
    out
}
