//! The joint hand + objects solve: Levenberg–Marquardt over the hand's 51 pose parameters and
//! 6 per rigid object, warm-started from the previous frame.
//!
//! Energy (all weights are [`JointWeights`] fields with documented defaults):
//!
//! `E = 1/N Σ_i ρ(e_i)` (E_depth, each point associated with the nearest model surface within the
//! gate; points near nothing — table, forearm, clutter — are ignored)
//! `+ w_prior Σ θ²` (pose prior on the 45 joint rotations)
//! `+ w_limits Σ max(0, θ − hi, lo − θ)²` (soft joint-limit barrier)
//! `+ w_velocity ‖x − x₁‖² + w_acceleration ‖x − 2x₁ + x₂‖²` (temporal, hand parameters)
//! `+ w_penetration/M Σ_v min(0, sd_obj(v))²` (hand vertices inside an object).
//!
//! Hand parameters are updated additively (axis-angles, metres); objects by body twists
//! ([`crate::math`]). The hand's BVH is refitted (never rebuilt) at every linearisation.
//! Points whose nearest hand triangle is an open wrist face ([`HandModel::no_association`])
//! are ignored, so forearm points do not drag the wrist.

use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use crate::bone_grid::{BoneFrames, BoneGridError, BoneGridOptions, BoneGrids};
use crate::energy::Loss;
use crate::grid::DistanceField;
use crate::hand::{HandModel, HandPose, HandShape, Posed, ShapedHand, NUM_JOINTS, NUM_POSE_PARAMS};
use crate::math::{retract, Pose, Twist, Vec3};
use crate::mesh::Mesh;
use crate::sdf::{MeshSdf, SdfError};

/// Weights of the joint energy (units: per rad² for angles, per m² for lengths).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointWeights {
    /// Pose prior on the 45 joint rotations. Default 1e-7: a 1 rad bend costs as much as
    /// 0.3 mm of RMS depth residual.
    pub prior: f64,
    /// Joint-limit barrier. Default 1e-3.
    pub limits: f64,
    /// Velocity against the previous frame, on all 51 hand parameters. Default 1e-7.
    pub velocity: f64,
    /// Acceleration against the two previous frames. Default 1e-7.
    pub acceleration: f64,
    /// Interpenetration of hand vertices into objects (mean over hand vertices). Default 0.1.
    pub penetration: f64,
}

impl Default for JointWeights {
    fn default() -> Self {
        Self {
            prior: 1e-7,
            limits: 1e-3,
            velocity: 1e-7,
            acceleration: 1e-7,
            penetration: 0.1,
        }
    }
}

/// Solver options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointOptions {
    /// Association gate (m).
    pub gate: f64,
    /// Robust loss on point distances.
    pub loss: Loss,
    /// Energy weights.
    pub weights: JointWeights,
    /// Most linearisations per solve. Default 4: warm-started frames converge in 3–4 (see
    /// BENCHMARKS.md); far starts use [`solve_joint_coarse_to_fine`] with more.
    pub max_iterations: usize,
    /// Initial Marquardt damping.
    pub initial_lambda: f64,
    /// Stop when the relative cost decrease of an accepted step is below this.
    pub relative_cost_tolerance: f64,
    /// Test every `penetration_stride`-th hand vertex for interpenetration.
    pub penetration_stride: usize,
    /// Hold the 45 finger-joint parameters fixed (solve only the hand's global rotation and
    /// translation and the objects): the first stage of a solve from a far start.
    pub freeze_fingers: bool,
    /// Fit the hand's per-bone distance grids ([`crate::bone_grid`], built once per shape by
    /// [`HandState::build_bone_grids`]) for up to `max_iterations` linearisations, then the
    /// exact refitted mesh for [`JointOptions::hand_grid_exact_iterations`] more. Only when
    /// the gate is within the grids' padding; [`solve_joint_coarse_to_fine`] never uses them.
    /// Default off: on the scripted grasp of `dexrig bench fit` (20 k points, 2 threads) the
    /// grid passes cost about as much as exact ones once the hand BVH is the wide one (the
    /// per-point Jacobian and reduction, common to both, dominate), and the rigid bones
    /// (skinning blends the skin near the joints) leave the tracked hand slightly worse
    /// (MPJPE 0.48–0.49 mm against 0.45 mm exact) even with two exact steps after them.
    pub hand_grid: bool,
    /// Exact-mesh linearisations after the grid passes (at least 1; 2 = one exact step,
    /// verified). Default 2.
    pub hand_grid_exact_iterations: usize,
}

impl Default for JointOptions {
    fn default() -> Self {
        Self {
            gate: 0.015,
            loss: Loss::Huber { delta: 0.005 },
            weights: JointWeights::default(),
            max_iterations: 4,
            initial_lambda: 1e-3,
            relative_cost_tolerance: 1e-5,
            penetration_stride: 2,
            freeze_fingers: false,
            hand_grid: false,
            hand_grid_exact_iterations: 2,
        }
    }
}

/// The hand part of the scene: model, subject shape, refittable BVH, current pose.
pub struct HandState {
    /// The model.
    pub model: HandModel,
    /// Its subject's shape, applied ([`HandState::set_shape`] changes both).
    pub shaped: ShapedHand,
    shape: HandShape,
    /// Current pose.
    pub pose: HandPose,
    /// Posed geometry at `pose`.
    pub posed: Posed,
    bvh: MeshSdf,
    /// Per vertex: one face containing it and the corner index.
    vertex_face: Vec<(u32, u8)>,
    /// Per-bone grids of the shaped rest mesh (built on demand, dropped with the shape).
    bone_grids: Option<BoneGrids>,
    bone_grid_options: BoneGridOptions,
    /// The BVH lags `posed` (grid passes move the hand without refitting it).
    bvh_stale: bool,
}

impl std::fmt::Debug for HandState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HandState")
            .field("pose", &self.pose)
            .finish()
    }
}

impl HandState {
    /// Prepares a hand at `pose`.
    ///
    /// # Errors
    /// If the model's mesh is invalid.
    pub fn new(model: HandModel, betas: &[f64; 10], pose: HandPose) -> Result<Self, SdfError> {
        Self::with_shape(model, &HandShape::from_betas(betas), pose)
    }

    /// Prepares a hand of a subject's shape at `pose`.
    ///
    /// # Errors
    /// If the model's mesh is invalid.
    pub fn with_shape(
        model: HandModel,
        shape: &HandShape,
        pose: HandPose,
    ) -> Result<Self, SdfError> {
        let shaped = model.shaped_by(shape);
        let posed = model.pose(&shaped, &pose);
        let mesh = Mesh::new(posed.vertices.clone(), model.faces.clone(), "hand").map_err(|e| {
            SdfError::Build {
                name: "hand".into(),
                message: e.to_string(),
            }
        })?;
        let bvh = MeshSdf::new_deformable(&mesh, "hand")?;
        let mut vertex_face = vec![(u32::MAX, 0u8); model.v_template.len()];
        for (t, f) in model.faces.iter().enumerate() {
            for (c, &v) in f.iter().enumerate() {
                if let Some(slot) = vertex_face.get_mut(v as usize) {
                    if slot.0 == u32::MAX {
                        *slot = (t as u32, c as u8);
                    }
                }
            }
        }
        Ok(Self {
            model,
            shape: *shape,
            shaped,
            pose,
            posed,
            bvh,
            vertex_face,
            bone_grids: None,
            bone_grid_options: BoneGridOptions::default(),
            bvh_stale: false,
        })
    }

    /// Gives the hand a subject's shape (same pose) and refits the BVH.
    pub fn set_shape(&mut self, shape: &HandShape) {
        self.shape = *shape;
        self.shaped = self.model.shaped_by(shape);
        self.bone_grids = None;
        self.set_pose(self.pose);
    }

    /// The per-bone grids of the current shape, built now when missing (the joint solver
    /// calls this when [`JointOptions::hand_grid`] is set).
    ///
    /// # Errors
    /// When the grids cannot be built ([`BoneGridError`]); the solver then fits exactly.
    pub fn build_bone_grids(&mut self) -> Result<&BoneGrids, BoneGridError> {
        let grids = match self.bone_grids.take() {
            Some(g) => g,
            None => BoneGrids::build(&self.model, &self.shaped, &self.bone_grid_options)?,
        };
        Ok(self.bone_grids.insert(grids))
    }

    /// The per-bone grids, when built for the current shape.
    pub fn bone_grids(&self) -> Option<&BoneGrids> {
        self.bone_grids.as_ref()
    }

    /// Spacing and padding of the bone grids.
    pub fn bone_grid_options(&self) -> &BoneGridOptions {
        &self.bone_grid_options
    }

    /// Sets the bone grids' spacing and padding (the grids are rebuilt when next needed).
    pub fn set_bone_grid_options(&mut self, options: BoneGridOptions) {
        if options != self.bone_grid_options {
            self.bone_grid_options = options;
            self.bone_grids = None;
        }
    }

    /// Whether bone grids cover a gate (m): the gate is within their padding.
    fn grid_covers(&self, gate: f64) -> bool {
        gate <= self.bone_grid_options.padding_m * (1.0 + 1e-9)
    }

    /// The subject's shape the hand has.
    pub fn shape(&self) -> &HandShape {
        &self.shape
    }

    /// Re-poses and refits the BVH.
    pub fn set_pose(&mut self, pose: HandPose) {
        self.set_pose_unfitted(pose);
        self.refit();
    }

    /// Re-poses without refitting the BVH (the grid passes need only the bones); the next
    /// exact pass refits first ([`HandState::refit`]).
    fn set_pose_unfitted(&mut self, pose: HandPose) {
        self.pose = pose;
        self.model.pose_into(&self.shaped, &pose, &mut self.posed);
        self.bvh_stale = true;
    }

    /// Refits the BVH to `posed` when it lags.
    fn refit(&mut self) {
        if self.bvh_stale {
            // Same vertex count by construction.
            let _ = self.bvh.set_vertices(&self.posed.vertices);
            self.bvh_stale = false;
        }
    }

    /// The 21 keypoints (DexYCB order, m, world).
    pub fn keypoints(&self) -> [Vec3; 21] {
        self.posed.keypoints(&self.model)
    }

    /// The refitted BVH over the posed hand (world frame).
    pub fn sdf(&self) -> &MeshSdf {
        &self.bvh
    }
}

/// A rigid object of the scene.
pub struct ObjectState<'a> {
    /// Exact mesh queries (object frame).
    pub sdf: &'a MeshSdf,
    /// Optional distance grid for faster residuals (object frame).
    pub grid: Option<&'a crate::grid::SdfGrid>,
    /// `T_world_object`.
    pub pose: Pose,
}

/// Per-model fit statistics.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ModelFit {
    /// Points associated with this model.
    pub inliers: usize,
    /// RMS distance of those points (m).
    pub rms_m: f64,
}

/// Outcome of a joint solve.
#[derive(Debug, Clone, PartialEq)]
pub struct JointReport {
    /// Linearisations.
    pub iterations: usize,
    /// Final total energy.
    pub energy: f64,
    /// Hand statistics.
    pub hand: ModelFit,
    /// Per object statistics.
    pub objects: Vec<ModelFit>,
    /// Points given.
    pub points: usize,
}

/// Previous hand parameters for the temporal terms (most recent first).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HandHistory {
    /// Parameters one frame ago.
    pub prev: Option<[f64; NUM_POSE_PARAMS]>,
    /// Parameters two frames ago.
    pub prev2: Option<[f64; NUM_POSE_PARAMS]>,
}

/// A linearisation: cost, Gauss–Newton normal matrix (full, symmetric) and gradient/2.
#[derive(Debug, Clone)]
struct Lin {
    cost: f64,
    h: DMatrix<f64>,
    g: DVector<f64>,
    counts: Vec<(usize, f64)>, // per model: inliers, sum of e²
}

impl Default for Lin {
    fn default() -> Self {
        Self::zero(0, 0)
    }
}

impl Lin {
    fn zero(dim: usize, models: usize) -> Self {
        Self {
            cost: 0.0,
            h: DMatrix::zeros(dim, dim),
            g: DVector::zeros(dim),
            counts: vec![(0, 0.0); models],
        }
    }

    /// Zeroes in place (reallocating only when the sizes change).
    fn reset(&mut self, dim: usize, models: usize) {
        self.cost = 0.0;
        if self.h.nrows() != dim || self.h.ncols() != dim {
            self.h = DMatrix::zeros(dim, dim);
            self.g = DVector::zeros(dim);
        } else {
            self.h.fill(0.0);
            self.g.fill(0.0);
        }
        self.counts.clear();
        self.counts.resize(models, (0, 0.0));
    }
}

/// One chunk's share of the point terms: the upper triangle of H packed row by row
/// ([`packed`]), the gradient and the per-model counts.
#[derive(Debug, Clone)]
struct Partial {
    cost: f64,
    h: Vec<f64>,
    g: Vec<f64>,
    counts: Vec<(usize, f64)>,
    /// Per bone, the grid passes' points in twist form ([`HandModel::rigid_twist_rows`]):
    /// `Σ s u uᵀ` (packed upper 6 × 6, 21) then `−Σ s e u` (6), `u = [n; q × n]`.
    bones: [[f64; 27]; NUM_JOINTS],
}

impl Partial {
    fn reset(&mut self, dim: usize, models: usize) {
        self.bones = [[0.0; 27]; NUM_JOINTS];
        self.cost = 0.0;
        self.h.clear();
        self.h.resize(dim * (dim + 1) / 2, 0.0);
        self.g.clear();
        self.g.resize(dim, 0.0);
        self.counts.clear();
        self.counts.resize(models, (0, 0.0));
    }
}

impl Default for Partial {
    fn default() -> Self {
        Self {
            cost: 0.0,
            h: Vec::new(),
            g: Vec::new(),
            counts: Vec::new(),
            bones: [[0.0; 27]; NUM_JOINTS],
        }
    }
}

/// Adds the bones' twist-form sums to the hand block of `out` (upper triangle):
/// `H += R S Rᵀ`, `g += R G` with R the bone's [`HandModel::rigid_twist_rows`].
fn expand_bone_sums(out: &mut Lin, h: &HandState, bones: &[[f64; 27]; NUM_JOINTS]) {
    let mut rows = [(0usize, [0.0f64; 6]); 15];
    for (b, acc) in bones.iter().enumerate() {
        if acc.iter().all(|v| *v == 0.0) {
            continue;
        }
        let mut s = [[0.0f64; 6]; 6];
        let mut k = 0;
        for i in 0..6 {
            for j in i..6 {
                s[i][j] = acc[k];
                s[j][i] = acc[k];
                k += 1;
            }
        }
        let m = h.model.rigid_twist_rows(&h.posed, b, &mut rows);
        for (p, rp) in rows.iter().take(m) {
            let mut t = [0.0f64; 6]; // r_p S
            for j in 0..6 {
                t[j] = (0..6).map(|i| rp[i] * s[i][j]).sum();
            }
            out.g[*p] += (0..6).map(|i| rp[i] * acc[21 + i]).sum::<f64>();
            for (q, rq) in rows.iter().take(m) {
                if q >= p {
                    out.h[(*p, *q)] += (0..6).map(|j| t[j] * rq[j]).sum::<f64>();
                }
            }
        }
    }
}

/// Index of `(i, j)`, `i ≤ j < dim`, in a row-packed upper triangle.
#[inline(always)]
fn packed(dim: usize, i: usize, j: usize) -> usize {
    i * (2 * dim - i - 1) / 2 + j
}

/// Points per chunk of the linearisation's reduction. Fixed (not the thread count), so the
/// sums are bit-identical for any number of threads; larger than [`crate::par::CHUNK`]
/// because every chunk carries a packed 57 × 57 triangle.
const LIN_CHUNK: usize = 1024;

const NONE: u32 = u32::MAX;

/// One point's search state across the linearisations of a solve: the last closest hand
/// triangle (exact passes) and object triangle, the model it was associated with and the bone
/// (grid passes). The searches start from it; it never changes their answers.
#[derive(Debug, Clone, Copy)]
struct PointState {
    hand_tri: u32,
    object_tri: u32,
    model: u32,
    bone: u32,
}

impl Default for PointState {
    fn default() -> Self {
        Self {
            hand_tri: NONE,
            object_tri: NONE,
            model: NONE,
            bone: NONE,
        }
    }
}

/// Per-point search state and reduction buffers of the linearisations.
#[derive(Debug, Default)]
struct SearchBuffers {
    states: Vec<PointState>,
    partials: Vec<Partial>,
    inv: Vec<Pose>,
}

/// Buffers a solve reuses across its linearisations, and a [`JointTracker`] across frames:
/// per-point search state, the reduction's per-chunk partial sums, the current and candidate
/// linearisations. No linearisation allocates once these have grown to the point count.
#[derive(Debug, Default)]
pub struct JointWorkspace {
    search: SearchBuffers,
    cur: Lin,
    cand: Lin,
}

impl JointWorkspace {
    /// Forgets the per-point search state (a new point set; its order says nothing).
    fn new_points(&mut self, n: usize) {
        self.search.states.clear();
        self.search.states.resize(n, PointState::default());
    }
}

fn hand_offset(has_hand: bool) -> usize {
    if has_hand {
        NUM_POSE_PARAMS
    } else {
        0
    }
}

/// Which hand surface a linearisation fits to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Pass {
    /// The refitted BVH of the skinned mesh: exact closest points.
    Exact,
    /// The per-bone grids ([`crate::bone_grid`]): rigid bone surfaces, O(1) lookups.
    Grid,
}

/// How a point is associated.
#[derive(Debug, Clone, Copy)]
enum Kind {
    /// The skinned hand: its triangle and the barycentrics of the closest point.
    HandSkinned(u32, [f64; 3]),
    /// A bone's rigid surface (grid passes): the bone and the closest point (m, world).
    HandRigid(usize, Vec3),
    /// An object: the point in the object's frame.
    Object(Vec3),
}

/// A point's association with its nearest model surface within the gate.
#[derive(Debug, Clone, Copy)]
struct Association {
    /// Model index: 0 the hand when there is one, then the objects.
    model: usize,
    /// Distance e to the surface (m).
    e: f64,
    /// Unit direction from the surface to the point (object frame for objects, world for the
    /// hand).
    normal: Vec3,
    kind: Kind,
}

/// What one linearisation reads.
struct Scene<'s, 'o> {
    hand: Option<&'s HandState>,
    /// The hand's bone grids placed at its pose (grid passes only).
    bones: Option<(&'s BoneGrids, BoneFrames)>,
    objects: &'s [ObjectState<'o>],
    inv: &'s [Pose],
    opts: &'s JointOptions,
    pass: Pass,
}

impl Scene<'_, '_> {
    /// The hand's closest surface within `limit` (m), or `None` (none, or a wrist face).
    #[inline]
    fn hand_residual(&self, d: &Vec3, limit: f64, st: &mut PointState) -> Option<Association> {
        let h = self.hand?;
        if let (Pass::Grid, Some((grids, frames))) = (self.pass, &self.bones) {
            let first = (st.bone != NONE).then_some(st.bone as usize);
            let hit = grids.closest(frames, d, limit, first)?;
            st.bone = hit.bone as u32;
            if hit.blocked {
                return None;
            }
            return Some(Association {
                model: 0,
                e: hit.e,
                normal: hit.normal,
                kind: Kind::HandRigid(hit.bone, hit.point),
            });
        }
        let c =
            h.sdf()
                .closest_with_hint(d, limit, (st.hand_tri != NONE).then_some(st.hand_tri))?;
        st.hand_tri = c.triangle;
        if h.model
            .no_association
            .get(c.triangle as usize)
            .copied()
            .unwrap_or(false)
        {
            return None;
        }
        let nrm = if c.distance > 1e-12 {
            (d - c.point) / c.distance
        } else {
            h.sdf().face_normal(c.triangle)
        };
        Some(Association {
            model: 0,
            e: c.distance,
            normal: nrm,
            kind: Kind::HandSkinned(c.triangle, c.bary),
        })
    }

    /// Object `k`'s surface within `limit` (m).
    #[inline]
    fn object_residual(
        &self,
        k: usize,
        d: &Vec3,
        limit: f64,
        st: &mut PointState,
    ) -> Option<Association> {
        let (o, inv) = (self.objects.get(k)?, self.inv.get(k)?);
        let p = inv.transform_point(&(*d).into()).coords;
        let (e, nrm) = match o.grid {
            Some(g) => {
                if g.distance_lower_bound(&p) > limit {
                    return None;
                }
                g.residual(&p, limit, &mut st.object_tri)?
            }
            None => o.sdf.residual(&p, limit, &mut st.object_tri)?,
        };
        Some(Association {
            model: usize::from(self.hand.is_some()) + k,
            e,
            normal: nrm,
            kind: Kind::Object(p),
        })
    }

    /// The nearest model within the gate: the smallest distance, ties to the higher model
    /// index. The model the point had last is searched first, so the others are searched only
    /// within its distance (a BVH prunes most of its tree, a bone grid skips its bones); each
    /// model's answer is "its distance, when within the limit", so the order never changes the
    /// association.
    #[inline]
    fn associate(&self, d: &Vec3, st: &mut PointState) -> Option<Association> {
        let has_hand = usize::from(self.hand.is_some());
        let models = has_hand + self.objects.len();
        let mut best: Option<Association> = None;
        let visit = |m: usize, best: &mut Option<Association>, st: &mut PointState| {
            let limit = best.as_ref().map_or(self.opts.gate, |b| b.e);
            let found = if m < has_hand {
                self.hand_residual(d, limit, st)
            } else {
                self.object_residual(m - has_hand, d, limit, st)
            };
            if let Some(a) = found {
                let better = match best {
                    None => true,
                    Some(b) => a.e < b.e || (a.e == b.e && a.model > b.model),
                };
                if better {
                    *best = Some(a);
                }
            }
        };
        let first = st.model as usize;
        if st.model != NONE && first < models {
            visit(first, &mut best, st);
        }
        for m in 0..models {
            if st.model == NONE || m != first {
                visit(m, &mut best, st);
            }
        }
        st.model = best.as_ref().map_or(NONE, |b| b.model as u32);
        best
    }

    /// Adds one point's term to a chunk's sums.
    #[inline]
    fn add_point(&self, acc: &mut Partial, d: &Vec3, st: &mut PointState, dim: usize, n: f64) {
        let opts = self.opts;
        let Some(a) = self.associate(d, st) else {
            acc.cost += opts.loss.rho(opts.gate) / n;
            return;
        };
        let e = a.e;
        let w = opts.loss.weight(e);
        acc.cost += opts.loss.rho(e) / n;
        if let Some(c) = acc.counts.get_mut(a.model) {
            c.0 += 1;
            c.1 += e * e;
        }
        // Sparse Jacobian row of e.
        let mut idx: [usize; 64] = [0; 64];
        let mut val: [f64; 64] = [0.0; 64];
        let mut m = 0;
        let off = hand_offset(self.hand.is_some());
        let mut row = [0.0; NUM_POSE_PARAMS];
        match (self.hand, a.kind) {
            (Some(h), Kind::HandSkinned(t, bary)) => {
                h.model
                    .accumulate_point_jacobian(&h.posed, t, &bary, &a.normal, -1.0, &mut row);
            }
            (Some(_), Kind::HandRigid(bone, q)) => {
                // Twist form: e's row is −R_b u, summed per bone and expanded once.
                let nrm = a.normal;
                let mm = q.cross(&nrm);
                let u = [nrm.x, nrm.y, nrm.z, mm.x, mm.y, mm.z];
                let s = w / n;
                if let Some(acc) = acc.bones.get_mut(bone) {
                    let mut k = 0;
                    for i in 0..6 {
                        let si = s * u[i];
                        acc[21 + i] -= si * e;
                        for j in i..6 {
                            acc[k] += si * u[j];
                            k += 1;
                        }
                    }
                }
                return;
            }
            (_, Kind::Object(p)) => {
                let k = a.model - usize::from(self.hand.is_some());
                let nrm = a.normal;
                let mm = p.cross(&nrm);
                let j = [-nrm.x, -nrm.y, -nrm.z, -mm.x, -mm.y, -mm.z];
                for (c, v) in j.iter().enumerate() {
                    idx[m] = off + 6 * k + c;
                    val[m] = *v;
                    m += 1;
                }
            }
            _ => return,
        }
        if !matches!(a.kind, Kind::Object(_)) {
            for (i, v) in row.iter().enumerate() {
                if *v != 0.0 {
                    idx[m] = i;
                    val[m] = *v;
                    m += 1;
                }
            }
        }
        // Indices ascend, so this fills the upper triangle (row ≤ column).
        let s = w / n;
        for a in 0..m {
            let (ia, sa) = (idx[a], s * val[a]);
            if let Some(g) = acc.g.get_mut(ia) {
                *g += sa * e;
            }
            let row = packed(dim, ia, 0);
            for b in a..m {
                if let Some(h) = acc.h.get_mut(row + idx[b]) {
                    *h += sa * val[b];
                }
            }
        }
    }
}

/// Linearises the whole energy into `out`. Model index 0 is the hand (when present), then
/// the objects. The point terms are summed per fixed chunk of [`LIN_CHUNK`] points in parallel
/// and the chunks merged in order (bit-identical for any thread count).
#[allow(clippy::too_many_arguments)]
fn linearize(
    hand: Option<&HandState>,
    objects: &[ObjectState<'_>],
    points: &[Vec3],
    hist: &HandHistory,
    opts: &JointOptions,
    pass: Pass,
    ws: &mut SearchBuffers,
    out: &mut Lin,
) {
    let SearchBuffers {
        states,
        partials,
        inv,
    } = ws;
    if states.len() != points.len() {
        states.clear();
        states.resize(points.len(), PointState::default());
    }
    let off = hand_offset(hand.is_some());
    let dim = off + 6 * objects.len();
    let models = usize::from(hand.is_some()) + objects.len();
    inv.clear();
    inv.extend(objects.iter().map(|o| o.pose.inverse()));
    let bones = match (pass, hand) {
        (Pass::Grid, Some(h)) => h.bone_grids().map(|g| (g, g.frames(&h.shaped, &h.posed))),
        _ => None,
    };
    let scene = Scene {
        hand,
        bones,
        objects,
        inv: inv.as_slice(),
        opts,
        pass,
    };
    let n = points.len().max(1) as f64;
    let chunks = points.len().div_ceil(LIN_CHUNK);
    if partials.len() < chunks {
        partials.resize_with(chunks, Partial::default);
    }
    points
        .par_chunks(LIN_CHUNK)
        .zip(states.par_chunks_mut(LIN_CHUNK))
        .zip(partials.par_iter_mut())
        .for_each(|((pts, sts), acc)| {
            acc.reset(dim, models);
            for (d, st) in pts.iter().zip(sts.iter_mut()) {
                scene.add_point(acc, d, st, dim, n);
            }
        });
    out.reset(dim, models);
    let mut bone_sums = [[0.0f64; 27]; NUM_JOINTS];
    for p in partials.iter().take(chunks) {
        out.cost += p.cost;
        for (a, b) in bone_sums.iter_mut().zip(&p.bones) {
            for (x, y) in a.iter_mut().zip(b) {
                *x += y;
            }
        }
        for (a, b) in out.g.iter_mut().zip(&p.g) {
            *a += b;
        }
        for (a, b) in out.counts.iter_mut().zip(&p.counts) {
            a.0 += b.0;
            a.1 += b.1;
        }
        let mut k = 0;
        for i in 0..dim {
            for j in i..dim {
                out.h[(i, j)] += p.h[k];
                k += 1;
            }
        }
    }
    if let (Some(h), Pass::Grid) = (hand, pass) {
        expand_bone_sums(out, h, &bone_sums);
    }
    for i in 0..dim {
        for j in (i + 1)..dim {
            out.h[(j, i)] = out.h[(i, j)];
        }
    }
    if let Some(h) = hand {
        add_hand_priors(out, h, objects, scene.inv, hist, opts, pass);
    }
}

fn add_hand_priors(
    lin: &mut Lin,
    h: &HandState,
    objects: &[ObjectState<'_>],
    inv: &[Pose],
    hist: &HandHistory,
    opts: &JointOptions,
    pass: Pass,
) {
    let w = &opts.weights;
    let x = h.pose.to_params();
    // Quadratic terms r = a (x_i − c): cost a² (x−c)², gradient/2 = a² (x−c), H += a².
    let quad = |lin: &mut Lin, i: usize, weight: f64, diff: f64| {
        lin.cost += weight * diff * diff;
        lin.g[i] += weight * diff;
        lin.h[(i, i)] += weight;
    };
    for i in 3..48 {
        quad(lin, i, w.prior, x[i]);
        let (lo, hi) = h.model.limits[(i - 3) / 3][(i - 3) % 3];
        if x[i] > hi {
            quad(lin, i, w.limits, x[i] - hi);
        } else if x[i] < lo {
            quad(lin, i, w.limits, x[i] - lo);
        }
    }
    if let Some(p1) = hist.prev {
        for i in 0..NUM_POSE_PARAMS {
            quad(lin, i, w.velocity, x[i] - p1[i]);
        }
        if let Some(p2) = hist.prev2 {
            for i in 0..NUM_POSE_PARAMS {
                quad(lin, i, w.acceleration, x[i] - 2.0 * p1[i] + p2[i]);
            }
        }
    }
    // Interpenetration: hand vertices inside an object (by its signed distance).
    if w.penetration > 0.0 && !objects.is_empty() {
        let stride = opts.penetration_stride.max(1);
        let m = (h.posed.vertices.len() / stride).max(1) as f64;
        for (vi, v) in h.posed.vertices.iter().enumerate().step_by(stride) {
            for (k, o) in objects.iter().enumerate() {
                if !o.sdf.is_oriented() {
                    continue;
                }
                let p = inv[k].transform_point(&(*v).into()).coords;
                // r = −sd = depth inside; ∂r/∂P = −n_out · ∂v/∂P (n_out world, outward).
                // Grid passes read the object's signed grid when it has one (its gradient
                // points outward); exact passes its mesh.
                let (depth, n_obj) = match (pass, o.grid) {
                    (Pass::Grid, Some(g)) => {
                        let Some((sd, grad)) = g.sample(&p) else {
                            continue;
                        };
                        let len = grad.norm();
                        if sd >= 0.0 || len < 1e-12 {
                            continue;
                        }
                        (-sd, grad / len)
                    }
                    _ => {
                        let Some(c) = o.sdf.closest_within(&p, 0.02) else {
                            continue;
                        };
                        if !c.inside {
                            continue;
                        }
                        (c.distance, (c.point - p) / c.distance.max(1e-12))
                    }
                };
                let n_out = o.pose.rotation * n_obj;
                let mut row = [0.0; NUM_POSE_PARAMS];
                let (t, corner) = h.vertex_face.get(vi).copied().unwrap_or((u32::MAX, 0));
                if t == u32::MAX {
                    continue;
                }
                let mut bary = [0.0; 3];
                bary[corner as usize] = 1.0;
                h.model
                    .accumulate_point_jacobian(&h.posed, t, &bary, &n_out, -1.0, &mut row);
                let s = w.penetration / m;
                lin.cost += s * depth * depth;
                for a in 0..NUM_POSE_PARAMS {
                    if row[a] == 0.0 {
                        continue;
                    }
                    lin.g[a] += s * row[a] * depth;
                    for b in 0..NUM_POSE_PARAMS {
                        lin.h[(a, b)] += s * row[a] * row[b];
                    }
                }
            }
        }
    }
}

fn apply_step(
    hand: Option<&HandPose>,
    objects: &[Pose],
    delta: &DVector<f64>,
) -> (Option<HandPose>, Vec<Pose>) {
    let off = hand_offset(hand.is_some());
    let new_hand = hand.map(|h| {
        let mut x = h.to_params();
        for (i, v) in x.iter_mut().enumerate() {
            *v += delta[i];
        }
        HandPose::from_params(&x)
    });
    let new_objects = objects
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let s = off + 6 * k;
            retract(
                p,
                &Twist::new(
                    delta[s],
                    delta[s + 1],
                    delta[s + 2],
                    delta[s + 3],
                    delta[s + 4],
                    delta[s + 5],
                ),
            )
        })
        .collect();
    (new_hand, new_objects)
}

fn stats(
    lin: &Lin,
    has_hand: bool,
    objects: usize,
    points: usize,
    iterations: usize,
) -> JointReport {
    let fit = |c: (usize, f64)| ModelFit {
        inliers: c.0,
        rms_m: if c.0 > 0 {
            (c.1 / c.0 as f64).sqrt()
        } else {
            f64::INFINITY
        },
    };
    let o = usize::from(has_hand);
    JointReport {
        iterations,
        energy: lin.cost,
        hand: if has_hand {
            fit(lin.counts[0])
        } else {
            ModelFit::default()
        },
        objects: (0..objects).map(|k| fit(lin.counts[o + k])).collect(),
        points,
    }
}

/// From a far start: the hand's global pose first (fingers frozen) at coarse gates, then
/// everything at decreasing gates `gates_m` (m). Returns the last stage's report, with the
/// iterations of all stages. Far starts fit the exact hand mesh throughout (no bone grids:
/// they are for warm-started frames, and would be built for every shape tried).
pub fn solve_joint_coarse_to_fine(
    mut hand: Option<&mut HandState>,
    objects: &mut [ObjectState<'_>],
    points: &[Vec3],
    opts: &JointOptions,
    gates_m: &[f64],
) -> JointReport {
    let hist = HandHistory::default();
    let opts = &JointOptions {
        hand_grid: false,
        ..*opts
    };
    let mut total = 0;
    if let Some(&first) = gates_m.first() {
        let o = JointOptions {
            gate: first,
            freeze_fingers: true,
            ..*opts
        };
        total += solve_joint(hand.as_deref_mut(), objects, points, &hist, &o).iterations;
    }
    let mut last = None;
    for &g in gates_m {
        let o = JointOptions {
            gate: g,
            freeze_fingers: false,
            ..*opts
        };
        let r = solve_joint(hand.as_deref_mut(), objects, points, &hist, &o);
        total += r.iterations;
        last = Some(r);
    }
    let mut r = last.unwrap_or_else(|| solve_joint(hand, objects, points, &hist, opts));
    r.iterations += total;
    r
}

/// One joint LM solve from the current hand pose and object poses (updated in place).
pub fn solve_joint(
    hand: Option<&mut HandState>,
    objects: &mut [ObjectState<'_>],
    points: &[Vec3],
    hist: &HandHistory,
    opts: &JointOptions,
) -> JointReport {
    solve_joint_with(
        hand,
        objects,
        points,
        hist,
        opts,
        &mut JointWorkspace::default(),
    )
}

/// [`solve_joint`] with buffers kept by the caller (a tracker keeps one workspace for all its
/// frames). With [`JointOptions::hand_grid`] (and a gate within the grids' padding) the first
/// LM passes fit the hand's bone grids, built here when missing, and the last
/// [`JointOptions::hand_grid_exact_iterations`] linearisations the exact refitted mesh, so the
/// final pose is fitted to exact closest points; the report's iterations count both.
pub fn solve_joint_with(
    mut hand: Option<&mut HandState>,
    objects: &mut [ObjectState<'_>],
    points: &[Vec3],
    hist: &HandHistory,
    opts: &JointOptions,
    ws: &mut JointWorkspace,
) -> JointReport {
    let has_hand = hand.is_some();
    ws.new_points(points.len());
    let grid = opts.hand_grid
        && hand
            .as_deref_mut()
            .is_some_and(|h| h.grid_covers(opts.gate) && h.build_bone_grids().is_ok());
    let mut lambda = opts.initial_lambda;
    let mut iterations = 0;
    if grid {
        iterations += run_lm(
            &mut hand,
            objects,
            points,
            hist,
            opts,
            Pass::Grid,
            opts.max_iterations,
            &mut lambda,
            ws,
        );
    }
    let exact = if grid {
        opts.hand_grid_exact_iterations.max(1)
    } else {
        opts.max_iterations
    };
    iterations += run_lm(
        &mut hand,
        objects,
        points,
        hist,
        opts,
        Pass::Exact,
        exact,
        &mut lambda,
        ws,
    );
    stats(&ws.cur, has_hand, objects.len(), points.len(), iterations)
}

/// Levenberg–Marquardt on one kind of hand surface: at most `max_iterations` linearisations
/// (the first at the current state); the accepted state's linearisation ends in `ws.cur`.
#[allow(clippy::too_many_arguments)]
fn run_lm(
    hand: &mut Option<&mut HandState>,
    objects: &mut [ObjectState<'_>],
    points: &[Vec3],
    hist: &HandHistory,
    opts: &JointOptions,
    pass: Pass,
    max_iterations: usize,
    lambda: &mut f64,
    ws: &mut JointWorkspace,
) -> usize {
    let has_hand = hand.is_some();
    let move_hand = |h: &mut HandState, p: HandPose| match pass {
        Pass::Grid => h.set_pose_unfitted(p),
        Pass::Exact => h.set_pose(p),
    };
    if let (Pass::Exact, Some(h)) = (pass, hand.as_deref_mut()) {
        h.refit();
    }
    linearize(
        hand.as_deref(),
        objects,
        points,
        hist,
        opts,
        pass,
        &mut ws.search,
        &mut ws.cur,
    );
    let mut iterations = 1;
    while iterations < max_iterations {
        let lin = &ws.cur;
        let dim = lin.g.len();
        let mut a = lin.h.clone();
        for k in 0..dim {
            a[(k, k)] += *lambda * lin.h[(k, k)] + 1e-12;
        }
        if has_hand && opts.freeze_fingers {
            for k in 3..48 {
                for m in 0..dim {
                    a[(k, m)] = 0.0;
                    a[(m, k)] = 0.0;
                }
                a[(k, k)] = 1.0;
            }
        }
        let mut rhs = -&lin.g;
        if has_hand && opts.freeze_fingers {
            for k in 3..48 {
                rhs[k] = 0.0;
            }
        }
        let Some(chol) = a.cholesky() else {
            *lambda *= 10.0;
            if *lambda > 1e8 {
                break;
            }
            continue;
        };
        let delta = chol.solve(&rhs);
        let old_hand = hand.as_ref().map(|h| h.pose);
        let old_objects: Vec<Pose> = objects.iter().map(|o| o.pose).collect();
        let (nh, no) = apply_step(old_hand.as_ref(), &old_objects, &delta);
        if let (Some(h), Some(p)) = (hand.as_deref_mut(), nh) {
            move_hand(h, p);
        }
        for (o, p) in objects.iter_mut().zip(&no) {
            o.pose = *p;
        }
        linearize(
            hand.as_deref(),
            objects,
            points,
            hist,
            opts,
            pass,
            &mut ws.search,
            &mut ws.cand,
        );
        iterations += 1;
        if ws.cand.cost < ws.cur.cost {
            let rel = (ws.cur.cost - ws.cand.cost) / ws.cur.cost.max(1e-300);
            std::mem::swap(&mut ws.cur, &mut ws.cand);
            *lambda = (*lambda * 0.3).max(1e-9);
            if rel < opts.relative_cost_tolerance {
                break;
            }
        } else {
            // Reject: restore.
            if let (Some(h), Some(p)) = (hand.as_deref_mut(), old_hand) {
                move_hand(h, p);
            }
            for (o, p) in objects.iter_mut().zip(&old_objects) {
                o.pose = *p;
            }
            *lambda *= 10.0;
            if *lambda > 1e8 || delta.norm() < 1e-9 {
                break;
            }
        }
    }
    iterations
}

/// E (the full joint energy) and its gradient with respect to the 51 hand parameters, for
/// finite-difference checks. Objects stay where they are. Exact hand mesh.
pub fn hand_energy_and_gradient(
    hand: &HandState,
    objects: &[ObjectState<'_>],
    points: &[Vec3],
    hist: &HandHistory,
    opts: &JointOptions,
) -> (f64, [f64; NUM_POSE_PARAMS]) {
    let mut ws = JointWorkspace::default();
    let mut lin = Lin::default();
    linearize(
        Some(hand),
        objects,
        points,
        hist,
        opts,
        Pass::Exact,
        &mut ws.search,
        &mut lin,
    );
    let mut g = [0.0; NUM_POSE_PARAMS];
    for (i, out) in g.iter_mut().enumerate() {
        *out = 2.0 * lin.g[i];
    }
    (lin.cost, g)
}

/// Loss-of-track settings, per model. A model is declared lost on evidence that its fit is
/// wrong, judged against its *own* running statistics rather than thresholds tuned on a
/// simulator's complete depth ([`ModelHealth`]): an object whose depth is largely missing
/// (glossy, dark, occluded) fits few points, and keeps its track with a low confidence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LossThresholds {
    /// Fewer associated points than this is no evidence at all: lost at once.
    pub min_inliers: usize,
    /// An RMS residual above this (m) is bad whatever the model's history.
    pub max_rms_m: f64,
    /// Bad when the RMS exceeds `rise` × the model's running RMS, plus 1 mm.
    pub rise: f64,
    /// Bad when the inliers fall below `collapse` × the model's running inlier count.
    pub collapse: f64,
    /// Bad for this many sets in a row: lost.
    pub sustain: u32,
}

impl Default for LossThresholds {
    fn default() -> Self {
        Self {
            min_inliers: 12,
            max_rms_m: 0.010,
            rise: 2.0,
            collapse: 0.15,
            sustain: 3,
        }
    }
}

/// One model's running fit statistics and loss verdicts.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ModelHealth {
    /// Running (exponential, α = 0.1) inlier count over the sets judged good, at the
    /// running point budget `typical_points` when the solve's points are known
    /// ([`ModelHealth::judge_of`]).
    pub typical_inliers: f64,
    /// Running count of the points the solves judged good were given (0: not known).
    pub typical_points: f64,
    /// Running RMS residual (m) over the sets judged good.
    pub typical_rms_m: f64,
    /// Sets judged good so far.
    pub good_sets: u32,
    /// Bad sets in a row now.
    pub bad_run: u32,
}

/// A loss verdict.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Verdict {
    /// Lost: bad for [`LossThresholds::sustain`] sets in a row, or no evidence at all.
    pub lost: bool,
    /// This set's fit looked wrong (not yet sustained).
    pub bad: bool,
    /// 0–1: how much evidence the fit has against its own typical count, times how well it
    /// fits against its own typical RMS.
    pub confidence: f64,
}

impl ModelHealth {
    /// Judges this set's fit and updates the statistics (good sets only).
    pub fn judge(&mut self, fit: &ModelFit, th: &LossThresholds) -> Verdict {
        self.judge_of(fit, 0, th)
    }

    /// [`ModelHealth::judge`] for a solve given `points` points (0: not known): the inlier
    /// count is compared with the model's typical one at the same budget, so a tracker that
    /// cuts its points under load (the budget controller) does not see every model's
    /// inliers "collapse" and declare them lost.
    pub fn judge_of(&mut self, fit: &ModelFit, points: usize, th: &LossThresholds) -> Verdict {
        let raw = fit.inliers as f64;
        let inl = if points > 0 && self.typical_points > 0.0 {
            raw * self.typical_points / points as f64
        } else {
            raw
        };
        let warm = self.good_sets >= 5;
        let no_evidence = fit.inliers < th.min_inliers || !fit.rms_m.is_finite();
        let rms_bad =
            fit.rms_m > th.max_rms_m || (warm && fit.rms_m > th.rise * self.typical_rms_m + 0.001);
        let collapsed = warm && inl < th.collapse * self.typical_inliers;
        let bad = no_evidence || rms_bad || collapsed;
        if bad {
            self.bad_run += 1;
        } else {
            self.bad_run = 0;
            let a = if self.good_sets == 0 { 1.0 } else { 0.1 };
            self.typical_inliers += a * (inl - self.typical_inliers);
            self.typical_rms_m += a * (fit.rms_m - self.typical_rms_m);
            if points > 0 {
                let b = if self.typical_points > 0.0 { a } else { 1.0 };
                // The count stays at the budget it is compared at.
                let next = self.typical_points + b * (points as f64 - self.typical_points);
                if self.typical_points > 0.0 {
                    self.typical_inliers *= next / self.typical_points;
                }
                self.typical_points = next;
            }
            self.good_sets += 1;
        }
        let lost = no_evidence || self.bad_run >= th.sustain.max(1);
        let confidence = if no_evidence {
            0.0
        } else {
            let evidence = (inl / self.typical_inliers.max(1.0)).min(1.0);
            let fit_q = (self.typical_rms_m.max(0.0005) / fit.rms_m.max(1e-6)).min(1.0);
            evidence * fit_q
        };
        Verdict {
            lost,
            bad,
            confidence,
        }
    }

    /// Forgets the history (a model started again).
    pub fn reset(&mut self) {
        *self = Self::default();
    }
}

/// Per-frame result of the joint tracker.
#[derive(Debug, Clone, PartialEq)]
pub struct JointFrame {
    /// The solve's report.
    pub report: JointReport,
    /// Hand lost this frame.
    pub hand_lost: bool,
    /// Per object: lost this frame.
    pub objects_lost: Vec<bool>,
    /// The hand's verdict.
    pub hand_verdict: Verdict,
    /// Per object: its verdict.
    pub object_verdicts: Vec<Verdict>,
}

/// Frame-to-frame tracker of one hand and rigid objects: constant-velocity prediction on the
/// hand parameters and object poses, then [`solve_joint`].
pub struct JointTracker<'a> {
    /// The hand.
    pub hand: HandState,
    /// The objects.
    pub objects: Vec<ObjectState<'a>>,
    /// Options.
    pub opts: JointOptions,
    /// Loss thresholds.
    pub loss: LossThresholds,
    /// The hand's running fit statistics.
    pub hand_health: ModelHealth,
    /// Per object: running fit statistics.
    pub object_health: Vec<ModelHealth>,
    history: HandHistory,
    object_velocity: Vec<Option<Pose>>,
    workspace: JointWorkspace,
}

impl<'a> JointTracker<'a> {
    /// A tracker starting from the given hand state and object poses.
    pub fn new(hand: HandState, objects: Vec<ObjectState<'a>>, opts: JointOptions) -> Self {
        let n = objects.len();
        Self {
            hand,
            objects,
            opts,
            loss: LossThresholds::default(),
            hand_health: ModelHealth::default(),
            object_health: vec![ModelHealth::default(); n],
            history: HandHistory::default(),
            object_velocity: vec![None; n],
            workspace: JointWorkspace::default(),
        }
    }

    /// Fits one frame's fused points (world frame).
    pub fn update(&mut self, points: &[Vec3]) -> JointFrame {
        // Predict.
        let x = self.hand.pose.to_params();
        if let Some(p1) = self.history.prev {
            let mut pred = x;
            for i in 0..NUM_POSE_PARAMS {
                pred[i] = x[i] + (x[i] - p1[i]);
            }
            // Refitted by the solve's first exact pass.
            self.hand.set_pose_unfitted(HandPose::from_params(&pred));
        }
        let before: Vec<Pose> = self.objects.iter().map(|o| o.pose).collect();
        for (o, v) in self.objects.iter_mut().zip(&self.object_velocity) {
            if let Some(v) = v {
                o.pose = crate::math::renormalized(&(o.pose * v));
            }
        }
        let hist = HandHistory {
            prev: Some(x),
            prev2: self.history.prev,
        };
        let report = solve_joint_with(
            Some(&mut self.hand),
            &mut self.objects,
            points,
            &hist,
            &self.opts,
            &mut self.workspace,
        );
        let loss = self.loss;
        let hand_verdict = self
            .hand_health
            .judge_of(&report.hand, report.points, &loss);
        self.object_health
            .resize(self.objects.len(), ModelHealth::default());
        let object_verdicts: Vec<Verdict> = report
            .objects
            .iter()
            .zip(self.object_health.iter_mut())
            .map(|(f, h)| h.judge_of(f, report.points, &loss))
            .collect();
        let hand_lost = hand_verdict.lost;
        let objects_lost: Vec<bool> = object_verdicts.iter().map(|v| v.lost).collect();
        if hand_lost {
            self.hand.set_pose(HandPose::from_params(&x));
            self.history = HandHistory::default();
        } else if hand_verdict.bad {
            // Keep the fit, but do not extrapolate a doubtful motion.
            self.history = HandHistory::default();
        } else {
            self.history = hist;
        }
        for (k, o) in self.objects.iter_mut().enumerate() {
            if objects_lost[k] {
                o.pose = before[k];
                self.object_velocity[k] = None;
            } else if object_verdicts[k].bad {
                self.object_velocity[k] = None;
            } else {
                self.object_velocity[k] =
                    Some(crate::math::renormalized(&(before[k].inverse() * o.pose)));
            }
        }
        JointFrame {
            report,
            hand_lost,
            objects_lost,
            hand_verdict,
            object_verdicts,
        }
    }
}
