//! Frame-to-frame rigid tracking: constant-velocity prediction, a warm-started LM solve, and
//! per-frame fit quality with loss-of-track detection.

use crate::grid::SdfGrid;
use crate::math::Vec3;
use crate::math::{renormalized, Pose};
use crate::sdf::MeshSdf;
use crate::solver::{solve_lm, solve_lm_grid_then_exact, LmOptions};

/// Tracker parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowOptions {
    /// The per-frame solve.
    pub lm: LmOptions,
    /// Predict with the last inter-frame motion (constant velocity) instead of the last pose.
    pub constant_velocity: bool,
    /// Below this inlier ratio (points within the gate / points given) the track is lost.
    pub min_inlier_ratio: f64,
    /// Above this RMS residual over inliers (m) the track is lost.
    pub max_rms_m: f64,
    /// Fewer inliers than this and the track is lost.
    pub min_inliers: usize,
    /// With a distance grid: exact (BVH) linearisations after the grid solve converges.
    pub exact_iterations: usize,
}

impl Default for FollowOptions {
    fn default() -> Self {
        Self {
            lm: LmOptions::default(),
            constant_velocity: true,
            min_inlier_ratio: 0.3,
            max_rms_m: 0.006,
            min_inliers: 30,
            exact_iterations: 2,
        }
    }
}

/// Per-frame fit quality.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitQuality {
    /// Points within the association gate / points given.
    pub inlier_ratio: f64,
    /// RMS point-to-surface distance over inliers (m).
    pub rms_residual_m: f64,
    /// Closest-point passes the solve used.
    pub iterations: usize,
    /// Final robust energy (m²).
    pub energy: f64,
    /// Whether the track is considered lost this frame.
    pub lost: bool,
}

/// A warm-started tracker for one rigid object.
#[derive(Debug, Clone)]
pub struct RigidFollower {
    opts: FollowOptions,
    last: Pose,
    velocity: Option<Pose>,
}

impl RigidFollower {
    /// A tracker starting from `initial` (`T_world_object`).
    pub fn new(initial: Pose, opts: FollowOptions) -> Self {
        Self {
            opts,
            last: initial,
            velocity: None,
        }
    }

    /// The last accepted pose.
    pub fn pose(&self) -> Pose {
        self.last
    }

    /// Re-initialises at `pose` and forgets the velocity.
    pub fn reset(&mut self, pose: Pose) {
        self.last = pose;
        self.velocity = None;
    }

    /// The prediction for the next frame: `T_k · (T_{k-1}⁻¹ T_k)` (body-frame constant
    /// velocity), or the last pose.
    pub fn predict(&self) -> Pose {
        match (self.opts.constant_velocity, self.velocity) {
            (true, Some(v)) => renormalized(&(self.last * v)),
            _ => self.last,
        }
    }

    /// Fits the next frame's points (world frame) against the exact mesh. On loss of track the
    /// pose is not accepted: the tracker keeps its last pose and forgets its velocity.
    pub fn update(&mut self, sdf: &MeshSdf, points: &[Vec3]) -> (Pose, FitQuality) {
        self.update_with(sdf, None, points)
    }

    /// Like [`RigidFollower::update`]; with a grid, the solve runs on the grid and finishes with
    /// [`FollowOptions::exact_iterations`] exact linearisations.
    pub fn update_with(
        &mut self,
        sdf: &MeshSdf,
        grid: Option<&SdfGrid>,
        points: &[Vec3],
    ) -> (Pose, FitQuality) {
        let init = self.predict();
        let r = match grid {
            Some(g) => solve_lm_grid_then_exact(
                g,
                sdf,
                &init,
                points,
                &self.opts.lm,
                self.opts.exact_iterations,
            ),
            None => solve_lm(sdf, &init, points, &self.opts.lm),
        };
        let quality = FitQuality {
            inlier_ratio: r.inlier_ratio(),
            rms_residual_m: r.rms,
            iterations: r.iterations,
            energy: r.energy,
            lost: r.inlier_ratio() < self.opts.min_inlier_ratio
                || r.rms > self.opts.max_rms_m
                || r.inliers < self.opts.min_inliers,
        };
        if quality.lost {
            self.velocity = None;
        } else {
            self.velocity = Some(renormalized(&(self.last.inverse() * r.pose)));
            self.last = r.pose;
        }
        (r.pose, quality)
    }
}
