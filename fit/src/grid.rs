//! A precomputed signed-distance grid per rigid model (DART's choice): trilinear lookups in
//! O(1), for the early solver iterations; the exact BVH ([`crate::sdf::MeshSdf`]) does the last.
//!
//! Values are exact signed distances (m, negative inside) at the grid nodes, in the object
//! frame. Between nodes the field is trilinear, so its error grows with curvature and is largest
//! at sharp edges and thin parts; [`SdfGrid::error_against`] measures it on given points.

use rayon::prelude::*;

use crate::math::Vec3;
use crate::sdf::{MeshSdf, SdfError};

/// The trait the solver's residuals go through: the exact mesh or a grid.
pub trait DistanceField: Sync {
    /// For an object-frame point `p`: the unsigned distance `e` (m) to the surface and the unit
    /// direction `n` of `p − q` (q the closest surface point), or `None` when `e > gate` (m) or
    /// `p` is outside the field. `hint` carries per-point search state between calls (the
    /// last closest triangle for a mesh; `u32::MAX` = none); it never changes the answer.
    fn residual(&self, p: &Vec3, gate: f64, hint: &mut u32) -> Option<(f64, Vec3)>;
}

impl DistanceField for MeshSdf {
    fn residual(&self, p: &Vec3, gate: f64, hint: &mut u32) -> Option<(f64, Vec3)> {
        let h = (*hint != u32::MAX).then_some(*hint);
        let c = self.closest_with_hint(p, gate, h)?;
        *hint = c.triangle;
        let r = p - c.point;
        let n = if c.distance > 1e-12 {
            r / c.distance
        } else {
            self.face_normal(c.triangle)
        };
        Some((c.distance, n))
    }
}

/// The cell of a regular grid (`origin` m, `voxel` m, `dims` nodes per axis) holding `p`: its
/// lowest node's indices and `p`'s fractions (0–1) inside it, or `None` outside the grid (or
/// for a NaN point). Shared by the object grids and the hand's bone grids.
#[inline]
pub(crate) fn grid_cell(
    p: &Vec3,
    origin: &Vec3,
    voxel: f64,
    dims: [usize; 3],
) -> Option<([usize; 3], [f64; 3])> {
    let g = (p - origin) / voxel;
    // Non-negative (and not NaN) first, so truncation is the floor (and avoids a libm call).
    if !(g.x >= 0.0 && g.y >= 0.0 && g.z >= 0.0) {
        return None;
    }
    let (i, j, k) = (g.x as usize, g.y as usize, g.z as usize);
    let [nx, ny, nz] = dims;
    if i >= nx.saturating_sub(1) || j >= ny.saturating_sub(1) || k >= nz.saturating_sub(1) {
        return None;
    }
    Some(([i, j, k], [g.x - i as f64, g.y - j as f64, g.z - k as f64]))
}

/// Fills `out` (one value per node of the grid at `origin`, `voxel` m, `dims`, x fastest) with
/// `value(node, closest point)` from exact queries on `sdf`. One x-row per task; each node
/// warm-starts from its neighbour's closest triangle (parallel, deterministic). Nodes without
/// an answer keep their value. Shared by the object grids and the hand's bone grids.
pub(crate) fn sample_nodes<T: Send>(
    sdf: &MeshSdf,
    origin: &Vec3,
    voxel: f64,
    dims: [usize; 3],
    out: &mut [T],
    value: impl Fn(&Vec3, &crate::sdf::ClosestPoint) -> T + Sync,
) {
    out.par_chunks_mut(dims[0].max(1))
        .enumerate()
        .for_each(|(row, out)| {
            let (j, k) = (row % dims[1].max(1), row / dims[1].max(1));
            let mut hint = None;
            for (i, o) in out.iter_mut().enumerate() {
                let x = origin + Vec3::new(i as f64, j as f64, k as f64) * voxel;
                if let Some(c) = sdf.closest_with_hint(&x, f64::MAX, hint) {
                    hint = Some(c.triangle);
                    *o = value(&x, &c);
                }
            }
        });
}

/// Most nodes a distance grid may have: 64 M (256 MiB of f32 values).
pub const MAX_GRID_NODES: usize = 64 << 20;

/// Node counts per axis as integers, when each is finite and ≥ 1 and their product is at
/// most [`MAX_GRID_NODES`] (checked arithmetic); `None` otherwise.
pub(crate) fn grid_dims(per_axis: [f64; 3]) -> Option<[usize; 3]> {
    let mut dims = [0usize; 3];
    let mut total: usize = 1;
    for (d, n) in dims.iter_mut().zip(per_axis) {
        if !(n.is_finite() && n >= 1.0 && n <= MAX_GRID_NODES as f64) {
            return None;
        }
        *d = n as usize;
        total = total.checked_mul(*d)?;
    }
    (total <= MAX_GRID_NODES).then_some(dims)
}

/// A signed-distance grid over a model's bounding box plus padding.
#[derive(Debug, Clone)]
pub struct SdfGrid {
    origin: Vec3,
    voxel: f64,
    dims: [usize; 3],
    values: Vec<f32>,
    /// The mesh's bounds (m, object frame).
    lo: Vec3,
    hi: Vec3,
}

impl SdfGrid {
    /// Samples the exact signed distance of `sdf` on a grid of `voxel_m` spacing over the
    /// mesh's bounds grown by `padding_m` on every side. Each node is computed independently
    /// (parallel, deterministic).
    ///
    /// # Errors
    /// When the mesh is not closed and oriented (no sign), the voxel is not finite and
    /// positive or the padding not finite and non-negative, or the grid would exceed
    /// [`MAX_GRID_NODES`] (64 M) nodes.
    pub fn new(sdf: &MeshSdf, name: &str, voxel_m: f64, padding_m: f64) -> Result<Self, SdfError> {
        if !sdf.is_oriented() {
            return Err(SdfError::Build {
                name: name.to_owned(),
                message: "a distance grid needs a closed, consistently oriented mesh".into(),
            });
        }
        let mut lo = Vec3::repeat(f64::INFINITY);
        let mut hi = Vec3::repeat(f64::NEG_INFINITY);
        for v in sdf.vertices() {
            lo = lo.inf(v);
            hi = hi.sup(v);
        }
        let too_large = |what: String| SdfError::Build {
            name: name.to_owned(),
            message: what,
        };
        let sizes_ok =
            voxel_m.is_finite() && voxel_m > 0.0 && padding_m.is_finite() && padding_m >= 0.0;
        if !sizes_ok {
            return Err(too_large(format!(
                "a distance grid needs a finite voxel > 0 and padding >= 0 (got {voxel_m} m, \
                 {padding_m} m)"
            )));
        }
        let origin = lo - Vec3::repeat(padding_m);
        let span = hi - lo + Vec3::repeat(2.0 * padding_m);
        // Nodes per axis, counted in f64 and checked against the cap before any integer
        // arithmetic: a hostile mesh or voxel cannot overflow the product or allocate more
        // than MAX_GRID_NODES values.
        let per_axis = [0, 1, 2].map(|k| (span[k] / voxel_m).ceil() + 1.0);
        let dims = grid_dims(per_axis).ok_or_else(|| {
            too_large(format!(
                "grid of {per_axis:?} nodes at {voxel_m} m is too large (the cap is \
                 {MAX_GRID_NODES} nodes, MAX_GRID_NODES)"
            ))
        })?;
        let total = dims[0] * dims[1] * dims[2]; // checked by grid_dims
        let mut values = vec![0f32; total];
        sample_nodes(sdf, &origin, voxel_m, dims, &mut values, |_, c| {
            c.signed_distance() as f32
        });
        Ok(Self {
            origin,
            voxel: voxel_m,
            dims,
            values,
            lo,
            hi,
        })
    }

    /// A lower bound (m) on `|d|` for the grid's interpolated distance `d` at an object-frame
    /// point: its distance to the mesh's bounds less the cell diagonal `√3 h` (every node of
    /// its cell is then outside the mesh, at least that far from it; trilinear weights are a
    /// convex combination). Lets a caller skip a lookup that cannot be within its gate.
    #[inline]
    pub fn distance_lower_bound(&self, p: &Vec3) -> f64 {
        let d = (self.lo - p).sup(&(p - self.hi)).sup(&Vec3::zeros());
        (d.norm() - 3f64.sqrt() * self.voxel).max(0.0)
    }

    /// Node spacing (m).
    pub fn voxel(&self) -> f64 {
        self.voxel
    }

    /// Nodes per axis.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// Memory held by the values (bytes).
    pub fn memory_bytes(&self) -> usize {
        self.values.len() * std::mem::size_of::<f32>()
    }

    /// Trilinear signed distance (m) and its gradient at an object-frame point, or `None`
    /// outside the grid.
    #[inline]
    pub fn sample(&self, p: &Vec3) -> Option<(f64, Vec3)> {
        let ([i, j, k], [tx, ty, tz]) = grid_cell(p, &self.origin, self.voxel, self.dims)?;
        let [nx, ny, _] = self.dims;
        let idx = |a: usize, b: usize, c: usize| (c * ny + b) * nx + a;
        let v = |a, b, c| f64::from(self.values[idx(a, b, c)]);
        let (c000, c100, c010, c110) = (
            v(i, j, k),
            v(i + 1, j, k),
            v(i, j + 1, k),
            v(i + 1, j + 1, k),
        );
        let (c001, c101, c011, c111) = (
            v(i, j, k + 1),
            v(i + 1, j, k + 1),
            v(i, j + 1, k + 1),
            v(i + 1, j + 1, k + 1),
        );
        let c00 = c000 + (c100 - c000) * tx;
        let c10 = c010 + (c110 - c010) * tx;
        let c01 = c001 + (c101 - c001) * tx;
        let c11 = c011 + (c111 - c011) * tx;
        let c0 = c00 + (c10 - c00) * ty;
        let c1 = c01 + (c11 - c01) * ty;
        let d = c0 + (c1 - c0) * tz;
        let dx0 = (c100 - c000) + ((c110 - c010) - (c100 - c000)) * ty;
        let dx1 = (c101 - c001) + ((c111 - c011) - (c101 - c001)) * ty;
        let gx = dx0 + (dx1 - dx0) * tz;
        let gy = (c10 - c00) + ((c11 - c01) - (c10 - c00)) * tz;
        let gz = c1 - c0;
        Some((d, Vec3::new(gx, gy, gz) / self.voxel))
    }

    /// Absolute error of the grid's distance against the exact one on object-frame points inside
    /// the grid: `(rms, max)` in m, and how many points were inside.
    pub fn error_against(&self, sdf: &MeshSdf, points: &[Vec3]) -> (f64, f64, usize) {
        let mut sum = 0.0;
        let mut max = 0.0_f64;
        let mut n = 0;
        for p in points {
            let (Some((d, _)), Some(c)) = (self.sample(p), sdf.closest(p)) else {
                continue;
            };
            let err = (d.abs() - c.distance).abs();
            sum += err * err;
            max = max.max(err);
            n += 1;
        }
        (if n > 0 { (sum / n as f64).sqrt() } else { 0.0 }, max, n)
    }
}

impl DistanceField for SdfGrid {
    #[inline]
    fn residual(&self, p: &Vec3, gate: f64, _hint: &mut u32) -> Option<(f64, Vec3)> {
        let (d, g) = self.sample(p)?;
        let e = d.abs();
        if e > gate {
            return None;
        }
        let len = g.norm();
        if len < 1e-12 {
            return None;
        }
        Some((e, g * (d.signum() / len)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes::ellipsoid_mesh;

    #[test]
    fn grid_matches_a_sphere_and_its_gradient_is_consistent() {
        let m = ellipsoid_mesh(Vec3::new(0.05, 0.05, 0.05), 4);
        let sdf = MeshSdf::new(&m, "s").unwrap();
        let grid = SdfGrid::new(&sdf, "s", 0.002, 0.02).unwrap();
        let mut rng = crate::rng::Rng::new(1);
        for _ in 0..500 {
            let p = rng.unit_vector() * rng.range(0.04, 0.06);
            let (d, g) = grid.sample(&p).unwrap();
            assert!(
                (d - (p.norm() - 0.05)).abs() < 0.0006,
                "{d} vs {}",
                p.norm() - 0.05
            );
            assert!(g.normalize().dot(&p.normalize()) > 0.99);
            // gradient = derivative of the interpolant
            let h = 1e-7;
            for k in 0..3 {
                let mut e = Vec3::zeros();
                e[k] = h;
                let fd = (grid.sample(&(p + e)).unwrap().0 - grid.sample(&(p - e)).unwrap().0)
                    / (2.0 * h);
                assert!((fd - g[k]).abs() < 1e-4, "axis {k}: {fd} vs {}", g[k]);
            }
        }
        assert!(grid.sample(&Vec3::new(1.0, 0.0, 0.0)).is_none());
    }

    /// Hostile sizes are errors, never an overflow or an unbounded allocation: a tiny, NaN,
    /// infinite or negative voxel, a NaN or infinite padding, a mesh far larger than its
    /// voxel, and per-axis counts whose product overflows usize.
    #[test]
    fn hostile_grid_sizes_are_errors() {
        let m = ellipsoid_mesh(Vec3::new(0.05, 0.05, 0.05), 2);
        let sdf = MeshSdf::new(&m, "s").unwrap();
        for (voxel, padding) in [
            (1e-300, 0.0),
            (f64::MIN_POSITIVE, 0.01),
            (f64::NAN, 0.01),
            (f64::INFINITY, 0.01),
            (0.0, 0.01),
            (-0.002, 0.01),
            (0.002, f64::NAN),
            (0.002, f64::INFINITY),
            (0.002, -1.0),
            (0.002, 1e300),
            (1e-6, 0.0),
        ] {
            let e = SdfGrid::new(&sdf, "hostile", voxel, padding).unwrap_err();
            assert!(e.to_string().contains("hostile"), "{voxel} {padding}: {e}");
        }
        let huge = ellipsoid_mesh(Vec3::new(1e300, 1e300, 1e300), 2);
        if let Ok(sdf) = MeshSdf::new(&huge, "h") {
            assert!(SdfGrid::new(&sdf, "h", 0.002, 0.0).is_err());
        }
        // The product: each axis within the cap, all three together not.
        assert_eq!(grid_dims([1e6, 1e6, 1e6]), None);
        assert_eq!(grid_dims([4e9, 4e9, 4e9]), None);
        assert_eq!(grid_dims([f64::NAN, 1.0, 1.0]), None);
        assert_eq!(grid_dims([0.0, 1.0, 1.0]), None);
        assert_eq!(grid_dims([2.0, 3.0, 4.0]), Some([2, 3, 4]));
        assert_eq!(
            grid_dims([MAX_GRID_NODES as f64, 1.0, 1.0]),
            Some([MAX_GRID_NODES, 1, 1])
        );
    }
}
