//! The DexYCB depth energy (supplementary §A.1) and its analytic gradient.
//!
//! `E_depth(P) = 1/N Σ_i |SDF(d_i, M(P))|² = 1/N Σ_i ‖d_i − q_i‖²` (Eq. 1–3), where `q_i` is the
//! closest point on the mesh written in barycentric coordinates `q = u·a + v·b + w·c` (Eq. 2).
//! The gradient with respect to the vertices is Eq. 7: `∂‖d−q‖²/∂a = −2u(d−q)` (likewise b, c
//! with v, w). For a rigid object the vertices are `V = T·V_o`, and the chain rule through
//! [`crate::math`]'s body twist gives
//! `∂E/∂v = Σ_n Rᵀ g_n`, `∂E/∂ω = Σ_n V_o,n × (Rᵀ g_n)` for vertex gradients `g_n` (world).
//!
//! Points are moved into the object frame (`p_o = T⁻¹ d`); the BVH is never rebuilt.
//!
//! The robust variant replaces `e²` by a loss `ρ(e)` of the unsigned distance `e`, and points
//! farther than the association gate contribute the constant `ρ(gate)` (zero gradient), so the
//! objective stays continuous.

use crate::math::{Pose, Twist, Vec3};
use crate::par::map_reduce;
use crate::sdf::{ClosestPoint, MeshSdf};

/// Robust loss on the unsigned point-to-surface distance `e` (m), scaled so `ρ(e) = e²` near 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Loss {
    /// `ρ(e) = e²`: the paper's E_depth.
    L2,
    /// Huber: `e²` for `e ≤ δ`, `2δe − δ²` beyond (δ in m).
    Huber {
        /// Transition distance δ (m).
        delta: f64,
    },
    /// Truncated quadratic: `min(e², c²)` (c in m).
    Truncated {
        /// Truncation distance c (m).
        max: f64,
    },
}

impl Loss {
    /// `ρ(e)` (m²).
    pub fn rho(&self, e: f64) -> f64 {
        match *self {
            Loss::L2 => e * e,
            Loss::Huber { delta } => {
                if e <= delta {
                    e * e
                } else {
                    2.0 * delta * e - delta * delta
                }
            }
            Loss::Truncated { max } => (e * e).min(max * max),
        }
    }

    /// IRLS weight `ρ'(e) / (2e)`: 1 in the quadratic zone.
    pub fn weight(&self, e: f64) -> f64 {
        match *self {
            Loss::L2 => 1.0,
            Loss::Huber { delta } => {
                if e <= delta {
                    1.0
                } else {
                    delta / e
                }
            }
            Loss::Truncated { max } => {
                if e <= max {
                    1.0
                } else {
                    0.0
                }
            }
        }
    }
}

/// How points are associated and weighted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnergyOptions {
    /// Association gate (m): points farther from the surface are not associated. `None`
    /// associates every point (the exact E_depth).
    pub gate: Option<f64>,
    /// Robust loss.
    pub loss: Loss,
}

impl EnergyOptions {
    /// The paper's exact E_depth: no gate, squared distance.
    pub const EXACT: Self = Self {
        gate: None,
        loss: Loss::L2,
    };

    /// The default robust variant: Huber δ = 5 mm, gate 15 mm.
    pub const ROBUST: Self = Self {
        gate: Some(0.015),
        loss: Loss::Huber { delta: 0.005 },
    };
}

/// One point's association: the query in the object frame and its closest point.
#[derive(Debug, Clone, Copy)]
pub struct Association {
    /// The data point in the object frame (m).
    pub point: Vec3,
    /// Its closest point on the mesh (object frame).
    pub closest: ClosestPoint,
}

impl Association {
    /// Unit direction of the residual `p − q` (object frame); the face normal when the point
    /// lies on the surface.
    pub fn direction(&self, sdf: &MeshSdf) -> Vec3 {
        let r = self.point - self.closest.point;
        let n = r.norm();
        if n > 1e-12 {
            r / n
        } else {
            sdf.face_normal(self.closest.triangle)
        }
    }
}

/// Associates a world point with the mesh at `pose`, honouring the gate.
pub fn associate(
    sdf: &MeshSdf,
    pose_inv: &Pose,
    d_world: &Vec3,
    gate: Option<f64>,
) -> Option<Association> {
    let p = pose_inv.transform_point(&(*d_world).into()).coords;
    let closest = match gate {
        Some(g) => sdf.closest_within(&p, g)?,
        None => sdf.closest(&p)?,
    };
    Some(Association { point: p, closest })
}

/// Value and body-twist gradient of an energy, with association statistics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnergyGradient {
    /// `1/N Σ ρ(e_i)` (m²), N = all points given.
    pub energy: f64,
    /// `∂E/∂ξ` for the body twist ξ = (v, ω) of [`crate::math`].
    pub gradient: Twist,
    /// Points within the gate.
    pub inliers: usize,
    /// Points given.
    pub points: usize,
}

/// The exact E_depth (Eq. 1) of `points` (world frame) against the mesh at `pose`
/// (`T_world_object`). Points with non-finite coordinates are an error for the caller to
/// filter; here they are skipped.
pub fn e_depth(sdf: &MeshSdf, pose: &Pose, points: &[Vec3]) -> f64 {
    e_depth_and_gradient(sdf, pose, points, &EnergyOptions::EXACT).energy
}

/// E_depth (or its robust variant) and its gradient with respect to the body twist, computed
/// per point as `∂ρ/∂ξ` through the closest point (equal to chaining Eq. 7 through the
/// vertices, see [`e_depth_vertex_gradient`] and [`chain_vertex_gradient`]).
pub fn e_depth_and_gradient(
    sdf: &MeshSdf,
    pose: &Pose,
    points: &[Vec3],
    opts: &EnergyOptions,
) -> EnergyGradient {
    let inv = pose.inverse();
    let n = points.len().max(1) as f64;
    let outlier_cost = opts.gate.map_or(0.0, |g| opts.loss.rho(g));
    let (sum, grad, inliers) = map_reduce(
        points,
        || (0.0_f64, Twist::zeros(), 0_usize),
        |acc, d| match associate(sdf, &inv, d, opts.gate) {
            Some(a) => {
                let r = a.point - a.closest.point;
                let e = a.closest.distance;
                acc.0 += opts.loss.rho(e);
                // ∂ρ/∂p_o = 2 w r; ∂p_o/∂ξ = −[I | −[p_o]×] ⇒ ∂ρ/∂v = −2wr, ∂ρ/∂ω = −2w p_o × r.
                let w = opts.loss.weight(e);
                let gv = -2.0 * w * r;
                let gw = -2.0 * w * a.closest.point.cross(&r);
                acc.1 += Twist::new(gv.x, gv.y, gv.z, gw.x, gw.y, gw.z);
                acc.2 += 1;
            }
            None => acc.0 += outlier_cost,
        },
        |acc, p| {
            acc.0 += p.0;
            acc.1 += p.1;
            acc.2 += p.2;
        },
    );
    EnergyGradient {
        energy: sum / n,
        gradient: grad / n,
        inliers,
        points: points.len(),
    }
}

/// Eq. 7: E_depth and its gradient with respect to every vertex position in the **world**
/// frame (mesh at `pose`). Returns `(E, ∂E/∂V_n for each vertex n)`.
pub fn e_depth_vertex_gradient(sdf: &MeshSdf, pose: &Pose, points: &[Vec3]) -> (f64, Vec<Vec3>) {
    let inv = pose.inverse();
    let n = points.len().max(1) as f64;
    let mut grads = vec![Vec3::zeros(); sdf.vertices().len()];
    let mut sum = 0.0;
    for d in points {
        let Some(a) = associate(sdf, &inv, d, None) else {
            continue;
        };
        let q_world = pose.transform_point(&a.closest.point.into()).coords;
        let r = d - q_world;
        sum += r.norm_squared();
        let Some(f) = sdf.faces().get(a.closest.triangle as usize) else {
            continue;
        };
        for (k, &vi) in f.iter().enumerate() {
            grads[vi as usize] += -2.0 * a.closest.bary[k] * r / n;
        }
    }
    (sum / n, grads)
}

/// Chains vertex gradients (world frame, as from [`e_depth_vertex_gradient`]) to the body twist
/// of a rigid object at `pose` whose object-frame vertices are `vertices_object`.
pub fn chain_vertex_gradient(pose: &Pose, vertices_object: &[Vec3], grads_world: &[Vec3]) -> Twist {
    let mut out = Twist::zeros();
    for (v, g) in vertices_object.iter().zip(grads_world) {
        let gl = pose.rotation.inverse_transform_vector(g);
        let gw = v.cross(&gl);
        out += Twist::new(gl.x, gl.y, gl.z, gw.x, gw.y, gw.z);
    }
    out
}
