//! Per-bone distance grids of the articulated hand (DART's per-part grids): one rigid grid per
//! bone, in the hand's *rest frame* (the shaped rest mesh, metres), over the triangles that
//! bone dominates, moved with the bone's rigid transform at query time.
//!
//! **What a node holds.** The hand's bone subsets are open surfaces (no inside), so there is no
//! sign. A scalar unsigned distance has a kink on the surface: its trilinear interpolant has a
//! vanishing gradient there, so the points that matter most (those within a voxel of the skin)
//! would get no usable direction. Each node therefore holds the exact *closest-point offset*
//! `v = x − q(x)` (m, rest frame) from the node `x` to its closest point `q(x)` on the bone's
//! triangles, plus a flag: 1 when that closest triangle is one the hand must not associate with
//! ([`crate::hand::HandModel::no_association`], the open wrist end). Trilinear interpolation of
//! `v` gives the distance `e = |v|` and the direction `n = v / e`; `v` is linear on each face,
//! edge and vertex region of the mesh, so the interpolant is exact on flat parts (both sides of
//! the surface) and its error grows with curvature over a voxel. Since trilinear weights are a
//! convex combination, `e(p) = |p − Σ wᵢ q(xᵢ)|` is never less than `p`'s distance to the
//! axis-aligned box of the bone's triangles: the box culling in [`BoneGrids::closest`] is exact.
//!
//! **Placement.** Bone `b`'s rigid transform (rest → posed) is `G_b: x ↦ R_b (x − J_b^rest) +
//! J_b^posed` (as [`crate::hand::HandModel::pose_into`] skins a vertex fully weighted to `b`).
//! A world point `p` is looked up at `G_b⁻¹ p`; the closest point `q_b = p_b − e n_b` maps back
//! to `q = p − e R_b n_b` in the world. Skinning blends bones near joints, so the rigid bone
//! surface is an approximation there: the solver runs its last passes on the exact mesh.
//!
//! **Size.** Default 2 mm nodes and 15 mm padding (the joint solver's default gate, so a grid
//! covers every point the gate admits); the default hand's 16 grids hold 0.64 M nodes (10 MB)
//! and build in about 0.2 s on 2 cores (`dexrig bench fit` reports it; the padding dominates
//! the node count). Built once per subject shape, lazily ([`crate::joint::HandState`]).

use nalgebra::Matrix3;
use rayon::prelude::*;

use crate::hand::{HandModel, Posed, ShapedHand, NUM_JOINTS};
use crate::math::Vec3;
use crate::mesh::Mesh;
use crate::sdf::{MeshSdf, SdfError};

/// Errors building bone grids.
#[derive(Debug, thiserror::Error)]
pub enum BoneGridError {
    /// Spacing or padding not positive and finite.
    #[error("bone grids: voxel {voxel_m} m and padding {padding_m} m must be positive and finite")]
    Options {
        /// Node spacing (m).
        voxel_m: f64,
        /// Padding (m).
        padding_m: f64,
    },
    /// A grid would be too large.
    #[error("bone grid of joint {bone}: {nodes} nodes exceed the limit of {limit}")]
    TooLarge {
        /// The bone (MANO joint index).
        bone: usize,
        /// Nodes it would have.
        nodes: usize,
        /// The most allowed.
        limit: usize,
    },
    /// The hand has no triangle at all, or a bone subset could not be prepared.
    #[error("bone grids: {0}")]
    Mesh(String),
    /// The exact query structure of a bone subset failed to build.
    #[error(transparent)]
    Sdf(#[from] SdfError),
}

/// Spacing and padding of the bone grids.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoneGridOptions {
    /// Node spacing (m). Default 2 mm.
    pub voxel_m: f64,
    /// Padding around each bone's triangles (m); points farther than this from a bone are
    /// never associated with it through its grid. Default 15 mm, the joint solver's gate.
    pub padding_m: f64,
}

impl Default for BoneGridOptions {
    fn default() -> Self {
        Self {
            voxel_m: 0.002,
            padding_m: 0.015,
        }
    }
}

/// Most nodes one bone grid may have.
const MAX_NODES: usize = 16 << 20;

/// One bone's grid (rest frame).
#[derive(Debug)]
pub struct BoneGrid {
    bone: usize,
    origin: Vec3,
    voxel: f64,
    dims: [usize; 3],
    /// Per node: offset `x − q` (m, rest frame) and the no-association flag.
    nodes: Vec<[f32; 4]>,
    /// Rest-frame bounds of the bone's triangles.
    tri_lo: Vec3,
    tri_hi: Vec3,
    /// Hand triangle indices of the subset.
    triangles: Vec<u32>,
    /// Exact queries on the subset (rest frame), for error checks.
    exact: MeshSdf,
}

impl BoneGrid {
    /// The bone (MANO joint index).
    pub fn bone(&self) -> usize {
        self.bone
    }

    /// Nodes per axis.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// Hand triangles the grid covers.
    pub fn triangles(&self) -> &[u32] {
        &self.triangles
    }

    /// Memory held by the nodes (bytes).
    pub fn memory_bytes(&self) -> usize {
        self.nodes.len() * std::mem::size_of::<[f32; 4]>()
    }

    /// Trilinear closest-point offset `v` (m, rest frame) and no-association weight (0–1) at
    /// a rest-frame point, or `None` outside the grid.
    #[inline]
    pub fn sample(&self, p: &Vec3) -> Option<(Vec3, f64)> {
        let ([i, j, k], [tx, ty, tz]) =
            crate::grid::grid_cell(p, &self.origin, self.voxel, self.dims)?;
        let [nx, ny, _] = self.dims;
        let base = (k * ny + j) * nx + i;
        let row = nx;
        let slab = nx * ny;
        let at = |o: usize| self.nodes.get(base + o).copied().unwrap_or([0.0; 4]);
        let c = [
            at(0),
            at(1),
            at(row),
            at(row + 1),
            at(slab),
            at(slab + 1),
            at(slab + row),
            at(slab + row + 1),
        ];
        let w = [
            (1.0 - tx) * (1.0 - ty) * (1.0 - tz),
            tx * (1.0 - ty) * (1.0 - tz),
            (1.0 - tx) * ty * (1.0 - tz),
            tx * ty * (1.0 - tz),
            (1.0 - tx) * (1.0 - ty) * tz,
            tx * (1.0 - ty) * tz,
            (1.0 - tx) * ty * tz,
            tx * ty * tz,
        ];
        let mut out = [0.0f64; 4];
        for (cn, wn) in c.iter().zip(&w) {
            for (o, v) in out.iter_mut().zip(cn) {
                *o += wn * f64::from(*v);
            }
        }
        Some((Vec3::new(out[0], out[1], out[2]), out[3]))
    }

    /// Absolute error `| |v(p)| − d(p) |` of the grid's distance against the exact distance
    /// `d` to the bone's triangles, on rest-frame points inside the grid: `(rms, max)` in m,
    /// and how many points were inside.
    pub fn error_against_exact(&self, points: &[Vec3]) -> (f64, f64, usize) {
        let mut sum = 0.0;
        let mut max = 0.0_f64;
        let mut n = 0;
        for p in points {
            let (Some((v, _)), Some(c)) = (self.sample(p), self.exact.closest(p)) else {
                continue;
            };
            let err = (v.norm() - c.distance).abs();
            sum += err * err;
            max = max.max(err);
            n += 1;
        }
        (if n > 0 { (sum / n as f64).sqrt() } else { 0.0 }, max, n)
    }

    /// Deterministic rest-frame test points near the bone's surface: `per_triangle` random
    /// points on each of its triangles, moved along the face normal by a uniform offset in
    /// `[−band_m, band_m]` (m).
    pub fn near_surface_points(
        &self,
        model: &HandModel,
        shaped: &ShapedHand,
        per_triangle: usize,
        band_m: f64,
        seed: u64,
    ) -> Vec<Vec3> {
        let mut rng = crate::rng::Rng::new(seed ^ (self.bone as u64).wrapping_mul(0x9e37));
        let mut out = Vec::with_capacity(self.triangles.len() * per_triangle);
        for &t in &self.triangles {
            let Some(f) = model.faces.get(t as usize) else {
                continue;
            };
            let v = |k: usize| {
                shaped
                    .vertices
                    .get(f[k] as usize)
                    .copied()
                    .unwrap_or_else(Vec3::zeros)
            };
            let (a, b, c) = (v(0), v(1), v(2));
            let n = crate::geometry::triangle_normal(&a, &b, &c);
            for _ in 0..per_triangle {
                let (mut u, mut w) = (rng.uniform(), rng.uniform());
                if u + w > 1.0 {
                    (u, w) = (1.0 - u, 1.0 - w);
                }
                let x = a + (b - a) * u + (c - a) * w;
                out.push(x + n * rng.range(-band_m, band_m));
            }
        }
        out
    }
}

/// The world placement of one bone's grid at a pose.
#[derive(Debug, Clone, Copy)]
struct BoneFrame {
    /// `R_b` (rest → world rotation).
    r: Matrix3<f64>,
    /// `R_bᵀ`.
    rt: Matrix3<f64>,
    /// `J_b^posed` (m, world).
    jp: Vec3,
    /// `J_b^rest` (m, rest frame).
    jr: Vec3,
    /// World box of the bone's moved triangle box (m, world).
    lo: Vec3,
    hi: Vec3,
}

impl Default for BoneFrame {
    fn default() -> Self {
        Self {
            r: Matrix3::identity(),
            rt: Matrix3::identity(),
            jp: Vec3::zeros(),
            jr: Vec3::zeros(),
            lo: Vec3::repeat(f64::INFINITY),
            hi: Vec3::repeat(f64::NEG_INFINITY),
        }
    }
}

/// The bone grids placed at one pose (computed per linearisation from a [`Posed`]; no heap).
#[derive(Debug, Clone, Copy)]
pub struct BoneFrames {
    frames: [BoneFrame; NUM_JOINTS],
    /// The same boxes per axis, for one vectorisable pass over the bones (empty boxes for
    /// bones without a grid).
    box_lo: [[f64; NUM_JOINTS]; 3],
    box_hi: [[f64; NUM_JOINTS]; 3],
    /// World box of all bones' triangle boxes.
    lo: Vec3,
    hi: Vec3,
}

/// One bone grid's answer for a world point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoneHit {
    /// The bone (MANO joint index) whose surface is closest.
    pub bone: usize,
    /// Distance to it (m).
    pub e: f64,
    /// Unit direction from the closest point to the query point (world); zero when `e` is 0.
    pub normal: Vec3,
    /// The closest point on the bone's rigidly moved surface (m, world).
    pub point: Vec3,
    /// The closest triangle is one the hand must not associate with (the open wrist end).
    pub blocked: bool,
}

#[inline]
fn box_dist2(p: &Vec3, lo: &Vec3, hi: &Vec3) -> f64 {
    let d = (lo - p).sup(&(p - hi)).sup(&Vec3::zeros());
    d.norm_squared()
}

/// The hand's bone grids (rest frame).
#[derive(Debug)]
pub struct BoneGrids {
    grids: Vec<BoneGrid>,
    /// Per bone: its grid's index in `grids` (`usize::MAX`: none).
    grid_of: [usize; NUM_JOINTS],
    options: BoneGridOptions,
}

impl BoneGrids {
    /// Builds one grid per bone that dominates at least one vertex (largest skinning weight):
    /// its triangles are those with at least one vertex it dominates (so neighbouring subsets
    /// overlap by a triangle and together cover the mesh). Node values are exact, computed on
    /// the shaped rest mesh (rest frame) in parallel (deterministic).
    ///
    /// # Errors
    /// Non-positive options, a grid over [`MAX_NODES`], an empty mesh.
    pub fn build(
        model: &HandModel,
        shaped: &ShapedHand,
        options: &BoneGridOptions,
    ) -> Result<Self, BoneGridError> {
        let (voxel, pad) = (options.voxel_m, options.padding_m);
        if !(voxel.is_finite() && voxel > 0.0 && pad.is_finite() && pad > 0.0) {
            return Err(BoneGridError::Options {
                voxel_m: voxel,
                padding_m: pad,
            });
        }
        let dominant: Vec<usize> = (0..shaped.vertices.len())
            .map(|i| {
                let Some(sw) = model.weights.get(i) else {
                    return 0;
                };
                let mut best = (0usize, f64::NEG_INFINITY);
                for s in 0..4 {
                    let j = sw.joints[s] as usize;
                    if j < NUM_JOINTS && sw.weights[s] > best.1 {
                        best = (j, sw.weights[s]);
                    }
                }
                best.0
            })
            .collect();
        let mut subsets: Vec<Vec<u32>> = vec![Vec::new(); NUM_JOINTS];
        for (t, f) in model.faces.iter().enumerate() {
            let mut seen = [false; NUM_JOINTS];
            for &v in f {
                let b = dominant.get(v as usize).copied().unwrap_or(0);
                if !seen[b] {
                    seen[b] = true;
                    subsets[b].push(t as u32);
                }
            }
        }
        if subsets.iter().all(Vec::is_empty) {
            return Err(BoneGridError::Mesh("the hand has no triangles".into()));
        }
        let grids = subsets
            .into_par_iter()
            .enumerate()
            .filter(|(_, tris)| !tris.is_empty())
            .map(|(bone, tris)| build_one(model, shaped, bone, tris, voxel, pad))
            .collect::<Result<Vec<_>, _>>()?;
        let mut grid_of = [usize::MAX; NUM_JOINTS];
        for (i, g) in grids.iter().enumerate() {
            if let Some(slot) = grid_of.get_mut(g.bone) {
                *slot = i;
            }
        }
        Ok(Self {
            grids,
            grid_of,
            options: *options,
        })
    }

    /// The options the grids were built with.
    pub fn options(&self) -> &BoneGridOptions {
        &self.options
    }

    /// The grids, in bone order.
    pub fn grids(&self) -> &[BoneGrid] {
        &self.grids
    }

    /// Nodes over all grids.
    pub fn node_count(&self) -> usize {
        self.grids.iter().map(|g| g.nodes.len()).sum()
    }

    /// Memory held by all nodes (bytes).
    pub fn memory_bytes(&self) -> usize {
        self.grids.iter().map(BoneGrid::memory_bytes).sum()
    }

    /// Places the grids at a pose: per bone, `G_b` from `posed` (world rotations and joints)
    /// and `shaped` (rest joints), and the world box of its moved triangle box.
    pub fn frames(&self, shaped: &ShapedHand, posed: &Posed) -> BoneFrames {
        let mut out = BoneFrames {
            frames: [BoneFrame::default(); NUM_JOINTS],
            box_lo: [[f64::INFINITY; NUM_JOINTS]; 3],
            box_hi: [[f64::NEG_INFINITY; NUM_JOINTS]; 3],
            lo: Vec3::repeat(f64::INFINITY),
            hi: Vec3::repeat(f64::NEG_INFINITY),
        };
        for g in &self.grids {
            let b = g.bone;
            let (Some(r), Some(jp), Some(jr)) = (
                posed.rotations.get(b),
                posed.joints.get(b),
                shaped.joints.get(b),
            ) else {
                continue;
            };
            let mut f = BoneFrame {
                r: *r,
                rt: r.transpose(),
                jp: *jp,
                jr: *jr,
                ..BoneFrame::default()
            };
            for c in 0..8 {
                let x = Vec3::new(
                    if c & 1 == 0 { g.tri_lo.x } else { g.tri_hi.x },
                    if c & 2 == 0 { g.tri_lo.y } else { g.tri_hi.y },
                    if c & 4 == 0 { g.tri_lo.z } else { g.tri_hi.z },
                );
                let w = r * (x - jr) + jp;
                f.lo = f.lo.inf(&w);
                f.hi = f.hi.sup(&w);
            }
            out.lo = out.lo.inf(&f.lo);
            out.hi = out.hi.sup(&f.hi);
            if let Some(slot) = out.frames.get_mut(b) {
                *slot = f;
                for k in 0..3 {
                    out.box_lo[k][b] = f.lo[k];
                    out.box_hi[k][b] = f.hi[k];
                }
            }
        }
        out
    }

    /// The closest bone surface to a world point `p` within `limit` (m, and never beyond the
    /// padding): the bone whose grid gives the smallest distance (ties: the lower bone index),
    /// with its distance, direction and closest point in the world. `first` is a bone to try
    /// first (the point's last answer); it only speeds the search up, the answer is the same.
    /// Bones whose moved triangle box is farther than the best distance so far are skipped,
    /// which is exact (see the module docs). A blocked answer (the open wrist end) is returned
    /// as such, for the caller to drop.
    #[inline]
    pub fn closest(
        &self,
        frames: &BoneFrames,
        p: &Vec3,
        limit: f64,
        first: Option<usize>,
    ) -> Option<BoneHit> {
        let limit = limit.min(self.options.padding_m);
        if limit.is_nan() || limit < 0.0 || box_dist2(p, &frames.lo, &frames.hi) > limit * limit {
            return None;
        }
        // Squared distances to every bone's moved triangle box, in one pass.
        let mut d2 = [0.0f64; NUM_JOINTS];
        for (b, out) in d2.iter_mut().enumerate() {
            let dx = (frames.box_lo[0][b] - p.x)
                .max(p.x - frames.box_hi[0][b])
                .max(0.0);
            let dy = (frames.box_lo[1][b] - p.y)
                .max(p.y - frames.box_hi[1][b])
                .max(0.0);
            let dz = (frames.box_lo[2][b] - p.z)
                .max(p.z - frames.box_hi[2][b])
                .max(0.0);
            *out = dx * dx + dy * dy + dz * dz;
        }
        // (bone, e, rest-frame v, blocked weight)
        let mut best: Option<(usize, f64, Vec3, f64)> = None;
        let mut bound = limit;
        let mut visit = |b: usize, best: &mut Option<(usize, f64, Vec3, f64)>| {
            // Exact cull: e ≥ the distance to the moved triangle box (+ f32 slack).
            let slack = bound + 1e-6;
            if d2[b] > slack * slack {
                return;
            }
            let (Some(f), Some(g)) = (
                frames.frames.get(b),
                self.grid_of.get(b).and_then(|&i| self.grids.get(i)),
            ) else {
                return;
            };
            let pb = f.rt * (p - f.jp) + f.jr;
            let Some((v, blocked)) = g.sample(&pb) else {
                return;
            };
            let e = v.norm();
            let better = match best {
                None => e <= bound,
                Some((bb, be, _, _)) => e < *be || (e == *be && b < *bb),
            };
            if better {
                *best = Some((b, e, v, blocked));
                bound = e;
            }
        };
        let first = first.filter(|b| *b < NUM_JOINTS);
        if let Some(b) = first {
            visit(b, &mut best);
        }
        for b in 0..NUM_JOINTS {
            if Some(b) != first {
                visit(b, &mut best);
            }
        }
        let (bone, e, v, blocked) = best?;
        let f = frames.frames.get(bone)?;
        let normal = if e > 1e-12 {
            f.r * (v / e)
        } else {
            Vec3::zeros()
        };
        Some(BoneHit {
            bone,
            e,
            normal,
            point: p - normal * e,
            blocked: blocked > 0.5,
        })
    }
}

fn build_one(
    model: &HandModel,
    shaped: &ShapedHand,
    bone: usize,
    triangles: Vec<u32>,
    voxel: f64,
    pad: f64,
) -> Result<BoneGrid, BoneGridError> {
    // The subset as its own mesh (vertices renumbered).
    let mut remap = vec![u32::MAX; shaped.vertices.len()];
    let mut verts = Vec::new();
    let mut faces = Vec::with_capacity(triangles.len());
    for &t in &triangles {
        let f = model
            .faces
            .get(t as usize)
            .ok_or_else(|| BoneGridError::Mesh(format!("triangle {t} out of range")))?;
        let mut out = [0u32; 3];
        for (o, &v) in out.iter_mut().zip(f) {
            let slot = remap
                .get_mut(v as usize)
                .ok_or_else(|| BoneGridError::Mesh(format!("vertex {v} out of range")))?;
            if *slot == u32::MAX {
                *slot = verts.len() as u32;
                verts.push(shaped.vertices[v as usize]);
            }
            *o = *slot;
        }
        faces.push(out);
    }
    let mut tri_lo = Vec3::repeat(f64::INFINITY);
    let mut tri_hi = Vec3::repeat(f64::NEG_INFINITY);
    for v in &verts {
        tri_lo = tri_lo.inf(v);
        tri_hi = tri_hi.sup(v);
    }
    let name = format!("hand bone {bone}");
    let mesh = Mesh::new(verts, faces, &name).map_err(|e| BoneGridError::Mesh(e.to_string()))?;
    let exact = MeshSdf::new_deformable(&mesh, &name)?;
    let origin = tri_lo - Vec3::repeat(pad);
    let span = tri_hi - tri_lo + Vec3::repeat(2.0 * pad);
    let dims = [0, 1, 2].map(|k| (span[k] / voxel).ceil() as usize + 2);
    let total = dims[0].saturating_mul(dims[1]).saturating_mul(dims[2]);
    if total > MAX_NODES {
        return Err(BoneGridError::TooLarge {
            bone,
            nodes: total,
            limit: MAX_NODES,
        });
    }
    let blocked_of = |sub: u32| -> f32 {
        let t = triangles.get(sub as usize).copied().unwrap_or(u32::MAX);
        if model
            .no_association
            .get(t as usize)
            .copied()
            .unwrap_or(false)
        {
            1.0
        } else {
            0.0
        }
    };
    let mut nodes = vec![[0f32; 4]; total];
    crate::grid::sample_nodes(&exact, &origin, voxel, dims, &mut nodes, |x, c| {
        let v = x - c.point;
        [v.x as f32, v.y as f32, v.z as f32, blocked_of(c.triangle)]
    });
    Ok(BoneGrid {
        bone,
        origin,
        voxel,
        dims,
        nodes,
        tri_lo,
        tri_hi,
        triangles,
        exact,
    })
}
