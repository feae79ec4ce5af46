//! The subject's hand shape, estimated once from several tracked sets and then frozen
//! (DexYCB fits MANO's β once per subject; dexrig does the same for its models).
//!
//! One Levenberg–Marquardt solve over the shape and every set's 51 pose parameters together,
//! `x = (shape, P_1, …, P_K)`:
//!
//! `E = Σ_k 1/N_k Σ_i ρ(e_ki)` (each set's mean E_depth, points associated with the hand within
//! the gate; open wrist faces ignored)
//! `+ Σ_k (w_prior Σ θ_k² + w_limits · limit violations²)` (the tracker's pose terms)
//! `+ w_shape Σ (s − 1)²` over the scale, palm, girth and finger scales (or `w_beta Σ β²`).
//!
//! Shape degrees of freedom: a global scale, a palm length, a girth and five per-finger
//! bone-length scales for models
//! without shape blend shapes ([`HandShape`]), the 10 β for MANO files. Pose columns of the
//! Jacobian are analytic ([`HandModel::accumulate_point_jacobian`]); shape columns are central
//! differences of the posed vertices, exact to second order since skinning is smooth in the
//! shape. Points are taken in input order and sums run serially: the result is bit-identical
//! for any thread count.

use nalgebra::{DMatrix, DVector};

use crate::energy::Loss;
use crate::hand::{HandModel, HandPose, HandShape, NUM_POSE_PARAMS};
use crate::joint::{HandState, JointWeights};
use crate::math::Vec3;
use crate::sdf::SdfError;

/// Settings of the shape estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShapeOptions {
    /// Association gates (m), coarse to fine; the solve runs at each in turn.
    pub gates_m: [f64; 2],
    /// Robust loss on point distances.
    pub loss: Loss,
    /// The tracker's pose prior and joint-limit weights (temporal and penetration terms are
    /// not used: the sets are far apart in time, and objects are not in the solve).
    pub weights: JointWeights,
    /// Prior pulling the scale and finger scales to 1 (per unit²). Default 1e-6: a finger 10 %
    /// off its model costs as much as 0.1 mm of RMS residual on one set.
    pub shape_prior: f64,
    /// Prior pulling β to 0 (per unit²). Default 1e-7.
    pub beta_prior: f64,
    /// Allowed global scale. Default 0.7–1.4.
    pub scale_bounds: (f64, f64),
    /// Allowed finger scales (on top of the global one). Default 0.8–1.25.
    pub finger_bounds: (f64, f64),
    /// Allowed palm-length scale (on top of the global one). Default 0.8–1.25.
    pub palm_bounds: (f64, f64),
    /// Allowed girth scale (on top of the global one). Default 0.8–1.25.
    pub girth_bounds: (f64, f64),
    /// Linearisations per gate. Default 15.
    pub iterations: usize,
}

impl Default for ShapeOptions {
    fn default() -> Self {
        Self {
            gates_m: [0.025, 0.015],
            loss: Loss::Huber { delta: 0.005 },
            weights: JointWeights::default(),
            shape_prior: 1e-6,
            beta_prior: 1e-7,
            scale_bounds: (0.7, 1.4),
            finger_bounds: (0.8, 1.25),
            palm_bounds: (0.8, 1.25),
            girth_bounds: (0.8, 1.25),
            iterations: 15,
        }
    }
}

/// How close to a bound counts as at it (relative to the bound).
const AT_BOUND: f64 = 1e-3;

impl ShapeOptions {
    /// The parameters of `shape` that sit at one of these bounds (`scale`, `palm`, `girth`,
    /// `thumb`, `index`, `middle`, `ring`, `pinky`), within 0.1 % of it. The solve clamps
    /// each parameter to its bounds, so one found there wanted to go beyond: the data did
    /// not fit the model at any allowed value, and the estimate says nothing reliable about
    /// it (a palm at 1.25 on a 1.1× hand in the sim).
    pub fn at_bounds(&self, shape: &HandShape) -> Vec<&'static str> {
        let at = |x: f64, (lo, hi): (f64, f64)| {
            (x - lo).abs() <= AT_BOUND * lo.abs() || (x - hi).abs() <= AT_BOUND * hi.abs()
        };
        let mut out = Vec::new();
        if at(shape.scale, self.scale_bounds) {
            out.push("scale");
        }
        if at(shape.palm, self.palm_bounds) {
            out.push("palm");
        }
        if at(shape.girth, self.girth_bounds) {
            out.push("girth");
        }
        for (name, &f) in ["thumb", "index", "middle", "ring", "pinky"]
            .iter()
            .zip(&shape.fingers)
        {
            if at(f, self.finger_bounds) {
                out.push(name);
            }
        }
        out
    }
}

/// One tracked set: its points (m, world; the hand's and nearby, objects' already taken out)
/// and the tracker's hand pose for it.
#[derive(Debug, Clone)]
pub struct ShapeSet {
    /// Points near the hand (m, world).
    pub points: Vec<Vec3>,
    /// The tracked pose (a starting point; refined with the shape).
    pub pose: HandPose,
}

/// The estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct ShapeEstimate {
    /// The subject's shape.
    pub shape: HandShape,
    /// Each set's pose, refined with it.
    pub poses: Vec<HandPose>,
    /// Energy at the start (the given shape and poses), at the finest gate.
    pub energy_before: f64,
    /// Energy at the estimate, at the finest gate.
    pub energy_after: f64,
    /// Share of the sets' points on the hand within the finest gate, at the start and the end.
    pub inlier_share: (f64, f64),
    /// Linearisations, all gates.
    pub iterations: usize,
    /// Points over all sets.
    pub points: usize,
}

/// Why no estimate was made.
#[derive(Debug, thiserror::Error)]
pub enum ShapeError {
    /// No sets, or no points in them.
    #[error("no points to estimate the hand's shape from ({sets} sets)")]
    NoPoints {
        /// Sets given.
        sets: usize,
    },
    /// The hand model's mesh is invalid.
    #[error(transparent)]
    Model(#[from] SdfError),
}

/// Number of shape degrees of freedom the model supports: 10 β with shape blend shapes, else
/// scale, palm length, girth and 5 finger scales.
pub fn shape_dofs(model: &HandModel) -> usize {
    if model.shapedirs.is_some() {
        10
    } else {
        8
    }
}

fn shape_get(shape: &HandShape, betas: bool, m: usize) -> f64 {
    if betas {
        shape.betas[m]
    } else if m == 0 {
        shape.scale
    } else if m == 1 {
        shape.palm
    } else if m == 2 {
        shape.girth
    } else {
        shape.fingers[m - 3]
    }
}

fn shape_set(shape: &mut HandShape, betas: bool, m: usize, v: f64) {
    if betas {
        shape.betas[m] = v;
    } else if m == 0 {
        shape.scale = v;
    } else if m == 1 {
        shape.palm = v;
    } else if m == 2 {
        shape.girth = v;
    } else {
        shape.fingers[m - 3] = v;
    }
}

fn clamp_shape(shape: &mut HandShape, opts: &ShapeOptions) {
    shape.scale = shape.scale.clamp(opts.scale_bounds.0, opts.scale_bounds.1);
    shape.palm = shape.palm.clamp(opts.palm_bounds.0, opts.palm_bounds.1);
    shape.girth = shape.girth.clamp(opts.girth_bounds.0, opts.girth_bounds.1);
    for f in &mut shape.fingers {
        *f = f.clamp(opts.finger_bounds.0, opts.finger_bounds.1);
    }
    for b in &mut shape.betas {
        *b = b.clamp(-3.0, 3.0);
    }
}

/// Longest Jacobian row: 10 shape columns (β) and one set's 51 pose parameters.
const MAX_ROW: usize = 10 + NUM_POSE_PARAMS;

struct System {
    cost: f64,
    h: DMatrix<f64>,
    g: DVector<f64>,
    inliers: usize,
}

/// Linearises the whole energy at `shape` and `poses` (`hs` is a scratch hand).
fn linearize(
    hs: &mut HandState,
    shape: &HandShape,
    poses: &[HandPose],
    sets: &[ShapeSet],
    gate: f64,
    opts: &ShapeOptions,
) -> System {
    let betas = hs.model.shapedirs.is_some();
    let ds = shape_dofs(&hs.model);
    let dim = ds + NUM_POSE_PARAMS * sets.len();
    let mut sys = System {
        cost: 0.0,
        h: DMatrix::zeros(dim, dim),
        g: DVector::zeros(dim),
        inliers: 0,
    };
    // Shape perturbations (central differences), shaped once per linearisation.
    let eps = if betas { 1e-3 } else { 1e-4 };
    let shaped_pm: Vec<_> = (0..ds)
        .map(|m| {
            let mut plus = *shape;
            let mut minus = *shape;
            shape_set(&mut plus, betas, m, shape_get(shape, betas, m) + eps);
            shape_set(&mut minus, betas, m, shape_get(shape, betas, m) - eps);
            (hs.model.shaped_by(&plus), hs.model.shaped_by(&minus))
        })
        .collect();
    hs.set_shape(shape);
    let outlier = opts.loss.rho(gate);
    let mut dverts: Vec<Vec<Vec3>> = vec![Vec::new(); ds];
    for (k, (set, pose)) in sets.iter().zip(poses).enumerate() {
        hs.set_pose(*pose);
        for (m, (plus, minus)) in shaped_pm.iter().enumerate() {
            let a = hs.model.pose(plus, pose).vertices;
            let b = hs.model.pose(minus, pose).vertices;
            dverts[m] = a
                .iter()
                .zip(&b)
                .map(|(p, q)| (p - q) / (2.0 * eps))
                .collect();
        }
        let n = set.points.len().max(1) as f64;
        let off = ds + NUM_POSE_PARAMS * k;
        let mut hint: Option<u32> = None;
        for d in &set.points {
            let Some(c) = hs.sdf().closest_with_hint(d, gate, hint) else {
                sys.cost += outlier / n;
                continue;
            };
            hint = Some(c.triangle);
            if hs
                .model
                .no_association
                .get(c.triangle as usize)
                .copied()
                .unwrap_or(false)
            {
                sys.cost += outlier / n;
                continue;
            }
            let e = c.distance;
            let nrm = if e > 1e-12 {
                (d - c.point) / e
            } else {
                hs.sdf().face_normal(c.triangle)
            };
            let mut row = [0.0; NUM_POSE_PARAMS];
            hs.model
                .accumulate_point_jacobian(&hs.posed, c.triangle, &c.bary, &nrm, -1.0, &mut row);
            let Some(face) = hs.model.faces.get(c.triangle as usize) else {
                continue;
            };
            // Sparse row over (shape, this set's pose): at most 10 + 51 entries, on the stack.
            let mut idx = [0usize; MAX_ROW];
            let mut val = [0.0f64; MAX_ROW];
            let mut len = 0;
            for (m, dv) in dverts.iter().enumerate() {
                let dx: Vec3 = face
                    .iter()
                    .zip(&c.bary)
                    .map(|(&v, b)| dv.get(v as usize).copied().unwrap_or_else(Vec3::zeros) * *b)
                    .sum();
                idx[len] = m;
                val[len] = -nrm.dot(&dx);
                len += 1;
            }
            for (i, v) in row.iter().enumerate() {
                if *v != 0.0 {
                    idx[len] = off + i;
                    val[len] = *v;
                    len += 1;
                }
            }
            let w = opts.loss.weight(e) / n;
            sys.cost += opts.loss.rho(e) / n;
            sys.inliers += 1;
            for a in 0..len {
                let sa = w * val[a];
                sys.g[idx[a]] += sa * e;
                for b in a..len {
                    sys.h[(idx[a], idx[b])] += sa * val[b];
                }
            }
        }
        // The tracker's pose terms, per set.
        let x = pose.to_params();
        let wts = &opts.weights;
        for i in 3..48 {
            let mut quad = |weight: f64, diff: f64| {
                sys.cost += weight * diff * diff;
                sys.g[off + i] += weight * diff;
                sys.h[(off + i, off + i)] += weight;
            };
            quad(wts.prior, x[i]);
            let (lo, hi) = hs.model.limits[(i - 3) / 3][(i - 3) % 3];
            if x[i] > hi {
                quad(wts.limits, x[i] - hi);
            } else if x[i] < lo {
                quad(wts.limits, x[i] - lo);
            }
        }
    }
    // Shape prior.
    for m in 0..ds {
        let (w, c) = if betas {
            (opts.beta_prior, 0.0)
        } else {
            (opts.shape_prior, 1.0)
        };
        let diff = shape_get(shape, betas, m) - c;
        sys.cost += w * diff * diff;
        sys.g[m] += w * diff;
        sys.h[(m, m)] += w;
    }
    for i in 0..dim {
        for j in (i + 1)..dim {
            sys.h[(j, i)] = sys.h[(i, j)];
        }
    }
    sys
}

fn apply(
    shape: &HandShape,
    poses: &[HandPose],
    delta: &DVector<f64>,
    betas: bool,
    ds: usize,
    opts: &ShapeOptions,
) -> (HandShape, Vec<HandPose>) {
    let mut s = *shape;
    for m in 0..ds {
        shape_set(&mut s, betas, m, shape_get(shape, betas, m) + delta[m]);
    }
    clamp_shape(&mut s, opts);
    let p = poses
        .iter()
        .enumerate()
        .map(|(k, pose)| {
            let mut x = pose.to_params();
            for (i, v) in x.iter_mut().enumerate() {
                *v += delta[ds + NUM_POSE_PARAMS * k + i];
            }
            HandPose::from_params(&x)
        })
        .collect();
    (s, p)
}

/// Estimates the subject's shape from `sets`, starting from `start` (usually the model's own
/// size) and the tracked poses.
///
/// # Errors
/// [`ShapeError::NoPoints`] without points; [`ShapeError::Model`] for an invalid hand mesh.
pub fn estimate_shape(
    model: &HandModel,
    start: &HandShape,
    sets: &[ShapeSet],
    opts: &ShapeOptions,
) -> Result<ShapeEstimate, ShapeError> {
    let points: usize = sets.iter().map(|s| s.points.len()).sum();
    if points == 0 {
        return Err(ShapeError::NoPoints { sets: sets.len() });
    }
    let mut hs = HandState::with_shape(model.clone(), start, HandPose::default())?;
    let betas = model.shapedirs.is_some();
    let ds = shape_dofs(model);
    let mut shape = *start;
    clamp_shape(&mut shape, opts);
    let mut poses: Vec<HandPose> = sets.iter().map(|s| s.pose).collect();
    let fine = opts.gates_m[opts.gates_m.len() - 1];
    let before = linearize(&mut hs, &shape, &poses, sets, fine, opts);
    let share = |n: usize| n as f64 / points as f64;
    let inliers_before = before.inliers;
    let mut iterations = 1;
    for &gate in &opts.gates_m {
        let mut sys = linearize(&mut hs, &shape, &poses, sets, gate, opts);
        iterations += 1;
        let mut lambda = 1e-3;
        let mut it = 0;
        while it < opts.iterations {
            let dim = sys.g.len();
            let mut a = sys.h.clone();
            for k in 0..dim {
                a[(k, k)] += lambda * sys.h[(k, k)] + 1e-12;
            }
            let Some(chol) = a.cholesky() else {
                lambda *= 10.0;
                if lambda > 1e8 {
                    break;
                }
                continue;
            };
            let delta = chol.solve(&(-&sys.g));
            let (s2, p2) = apply(&shape, &poses, &delta, betas, ds, opts);
            let cand = linearize(&mut hs, &s2, &p2, sets, gate, opts);
            it += 1;
            iterations += 1;
            if cand.cost < sys.cost {
                let rel = (sys.cost - cand.cost) / sys.cost.max(1e-300);
                shape = s2;
                poses = p2;
                sys = cand;
                lambda = (lambda * 0.3).max(1e-9);
                if rel < 1e-5 {
                    break;
                }
            } else {
                lambda *= 10.0;
                if lambda > 1e8 {
                    break;
                }
            }
        }
    }
    let after = linearize(&mut hs, &shape, &poses, sets, fine, opts);
    Ok(ShapeEstimate {
        shape,
        poses,
        energy_before: before.cost,
        energy_after: after.cost,
        inlier_share: (share(inliers_before), share(after.inliers)),
        iterations,
        points,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parameters_at_their_bounds_are_named() {
        let o = ShapeOptions::default();
        let mut s = HandShape::from_betas(&[0.0; 10]);
        assert!(
            o.at_bounds(&s).is_empty(),
            "the model's own shape is inside"
        );
        s.palm = 1.25;
        s.fingers[4] = 0.8;
        s.scale = 1.1;
        assert_eq!(o.at_bounds(&s), vec!["palm", "pinky"]);
        s.palm = 1.24;
        assert_eq!(o.at_bounds(&s), vec!["pinky"]);
        s.scale = 0.7;
        assert_eq!(o.at_bounds(&s), vec!["scale", "pinky"]);
    }
}
