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

use crate::energy::Loss;
use crate::grid::DistanceField;
use crate::hand::{HandModel, HandPose, HandShape, Posed, ShapedHand, NUM_POSE_PARAMS};
use crate::math::{retract, Pose, Twist, Vec3};
use crate::mesh::Mesh;
use crate::par::map_reduce_with_state;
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
        })
    }

    /// Gives the hand a subject's shape (same pose) and refits the BVH.
    pub fn set_shape(&mut self, shape: &HandShape) {
        self.shape = *shape;
        self.shaped = self.model.shaped_by(shape);
        self.set_pose(self.pose);
    }

    /// The subject's shape the hand has.
    pub fn shape(&self) -> &HandShape {
        &self.shape
    }

    /// Re-poses and refits the BVH.
    pub fn set_pose(&mut self, pose: HandPose) {
        self.pose = pose;
        self.model.pose_into(&self.shaped, &pose, &mut self.posed);
        // Same vertex count by construction.
        let _ = self.bvh.set_vertices(&self.posed.vertices);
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

struct Lin {
    cost: f64,
    h: DMatrix<f64>,
    g: DVector<f64>,
    counts: Vec<(usize, f64)>, // per model: inliers, sum of e²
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
    fn merge(&mut self, o: Self) {
        self.cost += o.cost;
        self.h += o.h;
        self.g += o.g;
        for (a, b) in self.counts.iter_mut().zip(o.counts) {
            a.0 += b.0;
            a.1 += b.1;
        }
    }
}

fn hand_offset(has_hand: bool) -> usize {
    if has_hand {
        NUM_POSE_PARAMS
    } else {
        0
    }
}

/// A point's association with its nearest model surface within the gate.
#[derive(Debug, Clone, Copy)]
struct Association {
    /// Model index: 0 the hand when there is one, then the objects.
    model: usize,
    /// Distance e to the surface (m).
    e: f64,
    /// Unit direction from the surface to the point (model frame for objects, world for the
    /// hand).
    normal: Vec3,
    /// The hand's triangle and the barycentrics of the closest point on it (hand only).
    triangle: Option<(u32, [f64; 3])>,
    /// The point in the model's frame (object frame for objects; world for the hand).
    point: Vec3,
}

/// Linearises the whole energy. Model index 0 is the hand (when present), then the objects.
fn linearize(
    hand: Option<&HandState>,
    objects: &[ObjectState<'_>],
    points: &[Vec3],
    hist: &HandHistory,
    opts: &JointOptions,
    hints: &mut Vec<[u32; 2]>,
) -> Lin {
    if hints.len() != points.len() {
        hints.clear();
        hints.resize(points.len(), [u32::MAX; 2]);
    }
    let off = hand_offset(hand.is_some());
    let dim = off + 6 * objects.len();
    let models = usize::from(hand.is_some()) + objects.len();
    let inv: Vec<Pose> = objects.iter().map(|o| o.pose.inverse()).collect();
    let n = points.len().max(1) as f64;
    let outlier = opts.loss.rho(opts.gate);
    let mut lin = map_reduce_with_state(
        points,
        hints,
        || Lin::zero(dim, models),
        |acc, d, hint| {
            // Nearest model within the gate. The hints (last closest hand triangle, last closest
            // object triangle) only speed the searches up; answers are the same.
            let mut best: Option<Association> = None;
            if let Some(h) = hand {
                let found = h.sdf().closest_with_hint(
                    d,
                    opts.gate,
                    (hint[0] != u32::MAX).then_some(hint[0]),
                );
                if let Some(c) = &found {
                    hint[0] = c.triangle;
                }
                if let Some(c) = found {
                    let ok = !h
                        .model
                        .no_association
                        .get(c.triangle as usize)
                        .copied()
                        .unwrap_or(false);
                    if ok {
                        let r = d - c.point;
                        let nrm = if c.distance > 1e-12 {
                            r / c.distance
                        } else {
                            h.sdf().face_normal(c.triangle)
                        };
                        best = Some(Association {
                            model: 0,
                            e: c.distance,
                            normal: nrm,
                            triangle: Some((c.triangle, c.bary)),
                            point: *d,
                        });
                    }
                }
            }
            for (k, o) in objects.iter().enumerate() {
                let p = inv[k].transform_point(&(*d).into()).coords;
                let limit = best.as_ref().map_or(opts.gate, |b| b.e);
                let res = match o.grid {
                    Some(g) => g.residual(&p, limit, &mut hint[1]),
                    None => o.sdf.residual(&p, limit, &mut hint[1]),
                };
                if let Some((e, nrm)) = res {
                    best = Some(Association {
                        model: usize::from(hand.is_some()) + k,
                        e,
                        normal: nrm,
                        triangle: None,
                        point: p,
                    });
                }
            }
            let Some(Association {
                model,
                e,
                normal: nrm,
                triangle: tri,
                point: p,
            }) = best
            else {
                acc.cost += outlier / n;
                return;
            };
            let w = opts.loss.weight(e);
            acc.cost += opts.loss.rho(e) / n;
            acc.counts[model].0 += 1;
            acc.counts[model].1 += e * e;
            // Sparse Jacobian row of e.
            let mut idx: [usize; 64] = [0; 64];
            let mut val: [f64; 64] = [0.0; 64];
            let mut m = 0;
            match (hand, tri) {
                (Some(h), Some((t, bary))) => {
                    let mut row = [0.0; NUM_POSE_PARAMS];
                    h.model
                        .accumulate_point_jacobian(&h.posed, t, &bary, &nrm, -1.0, &mut row);
                    for (i, v) in row.iter().enumerate() {
                        if *v != 0.0 {
                            idx[m] = i;
                            val[m] = *v;
                            m += 1;
                        }
                    }
                }
                _ => {
                    let k = model - usize::from(hand.is_some());
                    let mm = p.cross(&nrm);
                    let j = [-nrm.x, -nrm.y, -nrm.z, -mm.x, -mm.y, -mm.z];
                    for (a, v) in j.iter().enumerate() {
                        idx[m] = off + 6 * k + a;
                        val[m] = *v;
                        m += 1;
                    }
                }
            }
            // Indices ascend, so this fills the upper triangle (row ≤ column); it is mirrored
            // once after the reduction.
            let s = w / n;
            for a in 0..m {
                let sa = s * val[a];
                acc.g[idx[a]] += sa * e;
                for b in a..m {
                    acc.h[(idx[a], idx[b])] += sa * val[b];
                }
            }
        },
        |acc, p| acc.merge(p),
    );
    for i in 0..dim {
        for j in (i + 1)..dim {
            lin.h[(j, i)] = lin.h[(i, j)];
        }
    }
    if let Some(h) = hand {
        add_hand_priors(&mut lin, h, objects, &inv, hist, opts);
    }
    lin
}

fn add_hand_priors(
    lin: &mut Lin,
    h: &HandState,
    objects: &[ObjectState<'_>],
    inv: &[Pose],
    hist: &HandHistory,
    opts: &JointOptions,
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
                let Some(c) = o.sdf.closest_within(&p, 0.02) else {
                    continue;
                };
                if !c.inside {
                    continue;
                }
                // r = −sd = depth inside; ∂r/∂P = −n_out · ∂v/∂P (n_out world, outward).
                let depth = c.distance;
                let n_out = o.pose.rotation * ((c.point - p) / depth.max(1e-12));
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
/// iterations of all stages.
pub fn solve_joint_coarse_to_fine(
    mut hand: Option<&mut HandState>,
    objects: &mut [ObjectState<'_>],
    points: &[Vec3],
    opts: &JointOptions,
    gates_m: &[f64],
) -> JointReport {
    let hist = HandHistory::default();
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
    mut hand: Option<&mut HandState>,
    objects: &mut [ObjectState<'_>],
    points: &[Vec3],
    hist: &HandHistory,
    opts: &JointOptions,
) -> JointReport {
    let has_hand = hand.is_some();
    let mut hints = Vec::new();
    let mut lin = linearize(hand.as_deref(), objects, points, hist, opts, &mut hints);
    let mut lambda = opts.initial_lambda;
    let mut iterations = 1;
    while iterations < opts.max_iterations {
        let dim = lin.g.len();
        let mut a = lin.h.clone();
        for k in 0..dim {
            a[(k, k)] += lambda * lin.h[(k, k)] + 1e-12;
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
            lambda *= 10.0;
            if lambda > 1e8 {
                break;
            }
            continue;
        };
        let delta = chol.solve(&rhs);
        let old_hand = hand.as_ref().map(|h| h.pose);
        let old_objects: Vec<Pose> = objects.iter().map(|o| o.pose).collect();
        let (nh, no) = apply_step(old_hand.as_ref(), &old_objects, &delta);
        if let (Some(h), Some(p)) = (hand.as_deref_mut(), nh) {
            h.set_pose(p);
        }
        for (o, p) in objects.iter_mut().zip(&no) {
            o.pose = *p;
        }
        let cand = linearize(hand.as_deref(), objects, points, hist, opts, &mut hints);
        iterations += 1;
        if cand.cost < lin.cost {
            let rel = (lin.cost - cand.cost) / lin.cost.max(1e-300);
            lin = cand;
            lambda = (lambda * 0.3).max(1e-9);
            if rel < opts.relative_cost_tolerance {
                break;
            }
        } else {
            // Reject: restore.
            if let (Some(h), Some(p)) = (hand.as_deref_mut(), old_hand) {
                h.set_pose(p);
            }
            for (o, p) in objects.iter_mut().zip(&old_objects) {
                o.pose = *p;
            }
            lambda *= 10.0;
            if lambda > 1e8 || delta.norm() < 1e-9 {
                break;
            }
        }
    }
    stats(&lin, has_hand, objects.len(), points.len(), iterations)
}

/// E (the full joint energy) and its gradient with respect to the 51 hand parameters, for
/// finite-difference checks. Objects stay where they are.
pub fn hand_energy_and_gradient(
    hand: &HandState,
    objects: &[ObjectState<'_>],
    points: &[Vec3],
    hist: &HandHistory,
    opts: &JointOptions,
) -> (f64, [f64; NUM_POSE_PARAMS]) {
    let lin = linearize(Some(hand), objects, points, hist, opts, &mut Vec::new());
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
    /// Running (exponential, α = 0.1) inlier count over the sets judged good.
    pub typical_inliers: f64,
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
        let inl = fit.inliers as f64;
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
            self.hand.set_pose(HandPose::from_params(&pred));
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
        let report = solve_joint(
            Some(&mut self.hand),
            &mut self.objects,
            points,
            &hist,
            &self.opts,
        );
        let loss = self.loss;
        let hand_verdict = self.hand_health.judge(&report.hand, &loss);
        self.object_health
            .resize(self.objects.len(), ModelHealth::default());
        let object_verdicts: Vec<Verdict> = report
            .objects
            .iter()
            .zip(self.object_health.iter_mut())
            .map(|(f, h)| h.judge(f, &loss))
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
