//! The model side of PPF voting, built once per mesh (before the daemon reports READY) and
//! kept: surface samples with outward normals, each one's canonical transform, and the hash
//! table from quantised feature to (model point, α_m), stored flat (CSR) so building and
//! lookup allocate nothing per key.

use super::feature::{alpha, ppf, to_canonical, Quantiser};
use super::{DetectError, DetectParams};
use crate::math::{Pose, Vec3};
use crate::mesh::Mesh;
use crate::rng::Rng;

/// One hash entry: the model reference point and its α_m (rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Entry {
    /// Index of the model reference point.
    pub point: u32,
    /// α_m of the pair (rad, in `(−π, π]`).
    pub alpha: f32,
}

/// The PPF model of a mesh.
#[derive(Debug, Clone)]
pub struct PpfModel {
    name: String,
    diameter: f64,
    centre: Vec3,
    step: f64,
    quant: Quantiser,
    points: Vec<Vec3>,
    normals: Vec<Vec3>,
    canon: Vec<Pose>,
    offsets: Vec<u32>,
    entries: Vec<Entry>,
}

/// Samples a mesh's surface evenly and deterministically (area-weighted, about `per_step²`
/// samples per `step²` of area, capped), each with its face's outward normal.
pub fn sample_surface(mesh: &Mesh, step: f64, per_step: f64, cap: usize) -> Vec<(Vec3, Vec3)> {
    let area = mesh.area();
    let density = (per_step / step).powi(2);
    let want = ((area * density).ceil() as usize).clamp(1, cap);
    let scale = want as f64 / area.max(1e-12);
    let mut rng = Rng::new(0xd05e_0001);
    let mut out = Vec::with_capacity(want + mesh.faces().len());
    let mut carry = 0.0;
    for f in 0..mesh.faces().len() {
        let Some([a, b, c]) = mesh.triangle(f) else {
            continue;
        };
        let cr = (b - a).cross(&(c - a));
        let twice = cr.norm();
        if twice.is_nan() || twice <= 1e-18 {
            continue;
        }
        let n = cr / twice;
        carry += 0.5 * twice * scale;
        while carry >= 1.0 {
            carry -= 1.0;
            let (mut u, mut v) = (rng.uniform(), rng.uniform());
            if u + v > 1.0 {
                u = 1.0 - u;
                v = 1.0 - v;
            }
            out.push((a + (b - a) * u + (c - a) * v, n));
        }
    }
    out
}

/// Voxel subsampling that keeps normal diversity (Vidal et al.): in each cube of side `step`,
/// a point is kept unless a kept point of the cube has a normal within `max_angle` (rad) of
/// its own. Input order decides ties, so the result is deterministic.
pub fn subsample_oriented(points: &[(Vec3, Vec3)], step: f64, max_angle: f64) -> Vec<(Vec3, Vec3)> {
    let cos = max_angle.cos();
    let mut cells: std::collections::BTreeMap<(i64, i64, i64), Vec<usize>> =
        std::collections::BTreeMap::new();
    let mut kept: Vec<(Vec3, Vec3)> = Vec::new();
    for (p, n) in points {
        let key = (
            (p.x / step).floor() as i64,
            (p.y / step).floor() as i64,
            (p.z / step).floor() as i64,
        );
        let cell = cells.entry(key).or_default();
        if cell.iter().any(|&k| kept[k].1.dot(n) > cos) {
            continue;
        }
        cell.push(kept.len());
        kept.push((*p, *n));
    }
    kept
}

/// Entries kept per key at most. A perfectly flat or round model (a box's faces, a
/// cylinder's side) puts thousands of equivalent pairs under one key, and every scene pair
/// that looks them up votes thousands of times: the cost of voting grows with the square of
/// a bucket's size. An evenly spaced subset keeps the vote's shape (every entry of such a
/// bucket stands for a pose equivalent under the model's own symmetry or flatness) at a
/// bounded cost. The YCB scans' buckets hold 17–210 entries on average per lookup; a
/// generated box's 2,500 and a sphere's 14,800.
pub const MAX_BUCKET: usize = 256;

/// The CSR table with every bucket longer than `max` cut to `max` evenly spaced entries.
fn cap_buckets(offsets: &[u32], entries: &[Entry], max: usize) -> (Vec<u32>, Vec<Entry>) {
    let mut o = Vec::with_capacity(offsets.len());
    let mut e = Vec::with_capacity(entries.len().min((offsets.len() - 1) * max));
    o.push(0u32);
    for w in offsets.windows(2) {
        let b = &entries[w[0] as usize..w[1] as usize];
        if b.len() <= max {
            e.extend_from_slice(b);
        } else {
            e.extend((0..max).map(|i| b[i * b.len() / max]));
        }
        o.push(e.len() as u32);
    }
    (o, e)
}

impl PpfModel {
    /// Samples `mesh` (object frame, m) at `sample_rel × diameter` and builds its hash table.
    ///
    /// # Errors
    /// [`DetectError::BadParameter`] for bad parameters, [`DetectError::TooFewSamples`] for a
    /// mesh too small for the step.
    pub fn build(mesh: &Mesh, name: &str, params: &DetectParams) -> Result<Self, DetectError> {
        params.validate()?;
        let diameter = mesh.diameter();
        let step = params.sample_rel * diameter;
        let dense = sample_surface(mesh, step, 4.0, 400_000);
        let kept = subsample_oriented(&dense, step, 30f64.to_radians());
        if kept.len() < 4 || kept.len() > u32::MAX as usize {
            return Err(DetectError::TooFewSamples {
                name: name.to_string(),
                samples: kept.len(),
                step_m: step,
            });
        }
        let (lo, hi) = mesh.bounds();
        let quant = Quantiser {
            dist_step: step,
            angle_bins: params.angle_bins,
            dist_bins: (diameter / step).ceil() as u32 + 1,
        };
        let points: Vec<Vec3> = kept.iter().map(|k| k.0).collect();
        let normals: Vec<Vec3> = kept.iter().map(|k| k.1).collect();
        let canon: Vec<Pose> = points
            .iter()
            .zip(&normals)
            .map(|(p, n)| to_canonical(p, n))
            .collect();
        // Two passes: count per key, then fill (CSR).
        let nk = quant.key_count();
        let mut counts = vec![0u32; nk + 1];
        let mut pairs: Vec<(u32, Entry)> = Vec::new();
        for i in 0..points.len() {
            for j in 0..points.len() {
                if i == j {
                    continue;
                }
                let Some(f) = ppf(&points[i], &normals[i], &points[j], &normals[j]) else {
                    continue;
                };
                let Some(key) = quant.key_of(&f) else {
                    continue;
                };
                counts[key as usize + 1] += 1;
                pairs.push((
                    key,
                    Entry {
                        point: i as u32,
                        alpha: alpha(&canon[i], &points[j]) as f32,
                    },
                ));
            }
        }
        for k in 0..nk {
            counts[k + 1] += counts[k];
        }
        let mut fill = counts.clone();
        let mut entries = vec![
            Entry {
                point: 0,
                alpha: 0.0
            };
            pairs.len()
        ];
        for (key, e) in pairs {
            let at = &mut fill[key as usize];
            entries[*at as usize] = e;
            *at += 1;
        }
        let (offsets, entries) = cap_buckets(&counts, &entries, MAX_BUCKET);
        Ok(Self {
            name: name.to_string(),
            diameter,
            centre: (lo + hi) * 0.5,
            step,
            quant,
            points,
            normals,
            canon,
            offsets,
            entries,
        })
    }

    /// The mesh's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The mesh's diameter (m).
    pub fn diameter(&self) -> f64 {
        self.diameter
    }

    /// The centre of the mesh's bounding box (object frame, m).
    pub fn centre(&self) -> Vec3 {
        self.centre
    }

    /// The sampling and distance step (m).
    pub fn step(&self) -> f64 {
        self.step
    }

    /// The feature quantiser.
    pub fn quantiser(&self) -> &Quantiser {
        &self.quant
    }

    /// The surface samples (object frame, m).
    pub fn points(&self) -> &[Vec3] {
        &self.points
    }

    /// Their outward normals.
    pub fn normals(&self) -> &[Vec3] {
        &self.normals
    }

    /// The canonical transform of model point `i` (point to origin, normal to +x).
    pub fn canonical(&self, i: usize) -> &Pose {
        &self.canon[i]
    }

    /// The entries of a key.
    pub fn entries(&self, key: u32) -> &[Entry] {
        let k = key as usize;
        match (self.offsets.get(k), self.offsets.get(k + 1)) {
            (Some(&a), Some(&b)) => &self.entries[a as usize..b as usize],
            _ => &[],
        }
    }

    /// Entries in the whole table (model point pairs that fit the distance range).
    pub fn entry_count(&self) -> usize {
        self.entries.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn box_mesh() -> Mesh {
        crate::mesh::shapes::box_mesh(Vec3::new(0.16, 0.06, 0.21), 0.02)
    }

    #[test]
    fn the_table_holds_every_pair_once_under_its_own_key() {
        let mesh = box_mesh();
        let m = PpfModel::build(&mesh, "box", &DetectParams::default()).unwrap();
        let n = m.points().len();
        assert!(n > 50, "{n} samples");
        // Every ordered pair of distinct samples fits the distance range (≤ diameter), and
        // is kept unless its bucket was cut to MAX_BUCKET.
        let mut kept = 0;
        let mut checked = 0;
        for i in 0..n {
            for j in 0..n {
                if i == j {
                    continue;
                }
                let f = ppf(&m.points[i], &m.normals[i], &m.points[j], &m.normals[j]).unwrap();
                let key = m.quantiser().key_of(&f).unwrap();
                let bucket = m.entries(key);
                assert!(bucket.len() <= MAX_BUCKET);
                if bucket.len() < MAX_BUCKET {
                    // Not cut: the pair's own entry is there.
                    let want = alpha(m.canonical(i), &m.points[j]) as f32;
                    assert!(
                        bucket
                            .iter()
                            .any(|e| e.point == i as u32 && e.alpha == want),
                        "pair ({i}, {j}) not under its key"
                    );
                    kept += 1;
                }
                checked += 1;
            }
        }
        assert_eq!(checked, n * (n - 1));
        assert!(
            kept > 0 && m.entry_count() < n * (n - 1),
            "{kept} {}",
            m.entry_count()
        );
        // Normals are outward: the box's centre lies behind every sample.
        for (p, nrm) in m.points().iter().zip(m.normals()) {
            assert!((p - m.centre()).dot(nrm) > 0.0);
        }
        assert!(m.entries(u32::MAX).is_empty());
    }

    #[test]
    fn subsampling_keeps_differing_normals_in_one_cell() {
        let p = Vec3::new(0.001, 0.001, 0.001);
        let pts = [
            (p, Vec3::x()),
            (p, Vec3::new(1.0, 0.05, 0.0).normalize()),
            (p, Vec3::y()),
            (Vec3::new(0.5, 0.0, 0.0), Vec3::x()),
        ];
        let kept = subsample_oriented(&pts, 0.01, 30f64.to_radians());
        assert_eq!(kept.len(), 3);
        assert_eq!(kept[1].1, Vec3::y());
    }

    #[test]
    fn a_too_coarse_step_is_refused_by_name() {
        let p = DetectParams {
            sample_rel: 0.0,
            ..DetectParams::default()
        };
        match PpfModel::build(&box_mesh(), "box", &p) {
            Err(DetectError::BadParameter { field, .. }) => assert_eq!(field, "sample_rel"),
            other => panic!("{other:?}"),
        }
    }
}
