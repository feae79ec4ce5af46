//! Pose solvers on SE(3) for one rigid object: Levenberg–Marquardt (Gauss–Newton with
//! Marquardt damping and IRLS robust weights) and the plain first-order method (gradient
//! steps on E_depth with a backtracking step size).
//!
//! The residual of point i is its unsigned distance `e_i = n_iᵀ(p_o − q_o)` with `n_i` the unit
//! residual direction, so `e_i² = ‖d_i − q_i‖²` exactly and the Gauss–Newton model is the
//! point-to-plane one. Its body-twist Jacobian is `J_i = −[n_iᵀ | (p_o × n_i)ᵀ]`.

use nalgebra::{Matrix6, Vector6};

use crate::energy::{e_depth_and_gradient, EnergyOptions};
use crate::grid::{DistanceField, SdfGrid};
use crate::math::{retract, Pose, Twist, Vec3};
use crate::par::map_reduce_with_state;
use crate::sdf::MeshSdf;

/// Levenberg–Marquardt parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LmOptions {
    /// Association gate and robust loss.
    pub energy: EnergyOptions,
    /// Most linearisations (closest-point passes) per solve, the first included.
    pub max_iterations: usize,
    /// Initial Marquardt damping λ (relative to diag(JᵀWJ)).
    pub initial_lambda: f64,
    /// λ is multiplied by this after a rejected step.
    pub lambda_up: f64,
    /// λ is multiplied by this after an accepted step.
    pub lambda_down: f64,
    /// Stop when the step's translation (m) and rotation (rad) norms both fall below this.
    pub step_tolerance: f64,
    /// Stop when an accepted step lowers the energy by less than this fraction.
    pub relative_cost_tolerance: f64,
}

impl Default for LmOptions {
    fn default() -> Self {
        Self {
            energy: EnergyOptions::ROBUST,
            max_iterations: 12,
            initial_lambda: 1e-4,
            lambda_up: 10.0,
            lambda_down: 0.3,
            step_tolerance: 1e-6,
            relative_cost_tolerance: 1e-6,
        }
    }
}

/// First-order (gradient descent) parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GdOptions {
    /// Association gate and robust loss.
    pub energy: EnergyOptions,
    /// Most gradient evaluations.
    pub max_iterations: usize,
    /// Initial step size α (the step is −α∇E, in m per (m²/m) and rad per (m²/rad)).
    pub initial_step: f64,
    /// Stop when the step's translation (m) and rotation (rad) norms fall below this.
    pub step_tolerance: f64,
}

impl Default for GdOptions {
    fn default() -> Self {
        Self {
            energy: EnergyOptions::ROBUST,
            max_iterations: 500,
            initial_step: 1.0,
            step_tolerance: 1e-7,
        }
    }
}

/// Outcome of a solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveReport {
    /// Final pose `T_world_object`.
    pub pose: Pose,
    /// Closest-point passes over all points (each costs N queries).
    pub iterations: usize,
    /// Accepted steps.
    pub accepted: usize,
    /// Final robust energy `1/N Σ ρ(e_i)` (m²).
    pub energy: f64,
    /// RMS distance over inliers (m).
    pub rms: f64,
    /// Points within the gate at the final pose.
    pub inliers: usize,
    /// Points given.
    pub points: usize,
    /// Whether a stopping rule (rather than the iteration cap) ended the solve.
    pub converged: bool,
}

impl SolveReport {
    /// Inliers / points (0 when there are no points).
    pub fn inlier_ratio(&self) -> f64 {
        if self.points == 0 {
            0.0
        } else {
            self.inliers as f64 / self.points as f64
        }
    }
}

/// One linearisation: robust cost, Gauss–Newton normal equations, statistics.
#[derive(Debug, Clone, Copy)]
pub struct Linearization {
    /// `Σ ρ(e_i)` (not divided by N).
    pub cost: f64,
    /// `Σ w_i J_iᵀ J_i`.
    pub jtj: Matrix6<f64>,
    /// `Σ w_i J_iᵀ e_i` (half the gradient of the cost).
    pub jte: Vector6<f64>,
    /// `Σ e_i²` over inliers.
    pub sum_sq: f64,
    /// Inlier count.
    pub inliers: usize,
}

impl Linearization {
    fn zero() -> Self {
        Self {
            cost: 0.0,
            jtj: Matrix6::zeros(),
            jte: Vector6::zeros(),
            sum_sq: 0.0,
            inliers: 0,
        }
    }

    fn merge(&mut self, o: Self) {
        self.cost += o.cost;
        self.jtj += o.jtj;
        self.jte += o.jte;
        self.sum_sq += o.sum_sq;
        self.inliers += o.inliers;
    }
}

/// Linearises the robust energy at `pose` (deterministic, parallel over points). `hints`
/// holds one search hint per point, reused across iterations (resized and reset if its length
/// does not match).
pub fn linearize<F: DistanceField + ?Sized>(
    field: &F,
    pose: &Pose,
    points: &[Vec3],
    opts: &EnergyOptions,
    hints: &mut Vec<u32>,
) -> Linearization {
    if hints.len() != points.len() {
        hints.clear();
        hints.resize(points.len(), u32::MAX);
    }
    let inv = pose.inverse();
    let gate = opts.gate.unwrap_or(f64::MAX);
    let outlier_cost = opts.gate.map_or(0.0, |g| opts.loss.rho(g));
    map_reduce_with_state(
        points,
        hints,
        Linearization::zero,
        |acc, d, hint| {
            let p = inv.transform_point(&(*d).into()).coords;
            match field.residual(&p, gate, hint) {
                Some((e, n)) => {
                    let m = p.cross(&n);
                    let j = Vector6::new(-n.x, -n.y, -n.z, -m.x, -m.y, -m.z);
                    let w = opts.loss.weight(e);
                    acc.cost += opts.loss.rho(e);
                    acc.jtj += w * j * j.transpose();
                    acc.jte += w * e * j;
                    acc.sum_sq += e * e;
                    acc.inliers += 1;
                }
                None => acc.cost += outlier_cost,
            }
        },
        |acc, p| acc.merge(p),
    )
}

fn report(
    pose: Pose,
    lin: &Linearization,
    n: usize,
    iterations: usize,
    accepted: usize,
    converged: bool,
) -> SolveReport {
    SolveReport {
        pose,
        iterations,
        accepted,
        energy: lin.cost / n.max(1) as f64,
        rms: if lin.inliers > 0 {
            (lin.sum_sq / lin.inliers as f64).sqrt()
        } else {
            f64::INFINITY
        },
        inliers: lin.inliers,
        points: n,
        converged,
    }
}

fn small_step(delta: &Twist, tol: f64) -> bool {
    delta.fixed_rows::<3>(0).norm() < tol && delta.fixed_rows::<3>(3).norm() < tol
}

/// Levenberg–Marquardt from `init` (`T_world_object`) on `points` (world frame), against the
/// exact mesh or a grid.
pub fn solve_lm<F: DistanceField + ?Sized>(
    field: &F,
    init: &Pose,
    points: &[Vec3],
    opts: &LmOptions,
) -> SolveReport {
    let mut hints = Vec::new();
    solve_lm_hinted(field, init, points, opts, &mut hints)
}

fn solve_lm_hinted<F: DistanceField + ?Sized>(
    field: &F,
    init: &Pose,
    points: &[Vec3],
    opts: &LmOptions,
    hints: &mut Vec<u32>,
) -> SolveReport {
    let mut pose = *init;
    let mut lin = linearize(field, &pose, points, &opts.energy, hints);
    let mut iterations = 1;
    let mut accepted = 0;
    let mut lambda = opts.initial_lambda;
    let mut converged = false;
    while iterations < opts.max_iterations {
        if lin.inliers < 6 {
            break;
        }
        let mut a = lin.jtj;
        for k in 0..6 {
            a[(k, k)] += lambda * lin.jtj[(k, k)] + 1e-12;
        }
        let Some(chol) = a.cholesky() else {
            lambda *= opts.lambda_up;
            if lambda > 1e8 {
                break;
            }
            continue;
        };
        let delta: Twist = chol.solve(&(-lin.jte));
        let candidate = retract(&pose, &delta);
        let cand_lin = linearize(field, &candidate, points, &opts.energy, hints);
        iterations += 1;
        if cand_lin.cost < lin.cost {
            let rel = (lin.cost - cand_lin.cost) / lin.cost.max(1e-300);
            pose = candidate;
            lin = cand_lin;
            accepted += 1;
            lambda = (lambda * opts.lambda_down).max(1e-9);
            if small_step(&delta, opts.step_tolerance) || rel < opts.relative_cost_tolerance {
                converged = true;
                break;
            }
        } else {
            if small_step(&delta, opts.step_tolerance) {
                converged = true;
                break;
            }
            lambda *= opts.lambda_up;
            if lambda > 1e8 {
                converged = true;
                break;
            }
        }
    }
    report(pose, &lin, points.len(), iterations, accepted, converged)
}

/// Plain gradient descent on the (robust) E_depth, with a step size that grows by 1.5× after
/// an accepted step and halves after a rejected one.
pub fn solve_gradient_descent(
    sdf: &MeshSdf,
    init: &Pose,
    points: &[Vec3],
    opts: &GdOptions,
) -> SolveReport {
    let mut pose = *init;
    let mut eg = e_depth_and_gradient(sdf, &pose, points, &opts.energy);
    let mut iterations = 1;
    let mut accepted = 0;
    let mut alpha = opts.initial_step;
    let mut converged = false;
    while iterations < opts.max_iterations {
        let delta = -alpha * eg.gradient;
        if small_step(&delta, opts.step_tolerance) {
            converged = true;
            break;
        }
        let candidate = retract(&pose, &delta);
        let next = e_depth_and_gradient(sdf, &candidate, points, &opts.energy);
        iterations += 1;
        if next.energy < eg.energy {
            pose = candidate;
            eg = next;
            accepted += 1;
            alpha *= 1.5;
        } else {
            alpha *= 0.5;
        }
    }
    let lin = linearize(sdf, &pose, points, &opts.energy, &mut Vec::new());
    report(pose, &lin, points.len(), iterations, accepted, converged)
}

/// Coarse-to-fine LM: one solve per association gate in `gates_m` (m, typically decreasing,
/// e.g. `[0.05, 0.02, 0.01]`), each warm-started from the last. Converges from initial errors
/// larger than the final gate. The report's `iterations` add up over all stages.
pub fn solve_lm_schedule<F: DistanceField + ?Sized>(
    field: &F,
    init: &Pose,
    points: &[Vec3],
    opts: &LmOptions,
    gates_m: &[f64],
) -> SolveReport {
    let mut pose = *init;
    let mut hints = Vec::new();
    let mut total = 0;
    let mut accepted = 0;
    let mut last = None;
    for &g in gates_m {
        let mut o = *opts;
        o.energy.gate = Some(g);
        let r = solve_lm_hinted(field, &pose, points, &o, &mut hints);
        pose = r.pose;
        total += r.iterations;
        accepted += r.accepted;
        last = Some(r);
    }
    match last {
        Some(mut r) => {
            r.iterations = total;
            r.accepted = accepted;
            r
        }
        None => solve_lm(field, init, points, opts),
    }
}

/// DART-style: LM on the distance grid until it converges, then at most `exact_iterations`
/// linearisations on the exact mesh. The report's `iterations` counts both; `exact_iterations`
/// of them cost BVH queries.
pub fn solve_lm_grid_then_exact(
    grid: &SdfGrid,
    sdf: &MeshSdf,
    init: &Pose,
    points: &[Vec3],
    opts: &LmOptions,
    exact_iterations: usize,
) -> SolveReport {
    let coarse = solve_lm(grid, init, points, opts);
    let fine_opts = LmOptions {
        max_iterations: exact_iterations.max(1),
        ..*opts
    };
    let mut fine = solve_lm(sdf, &coarse.pose, points, &fine_opts);
    fine.iterations += coarse.iterations;
    fine.accepted += coarse.accepted;
    fine
}
