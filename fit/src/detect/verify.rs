//! Refinement and verification of a hypothesis: Levenberg–Marquardt on the tracker's own
//! E_depth over the scene points near it (coarse to fine gates), then the evidence at the
//! refined pose, by rendering the model into every view:
//! - *supported*: the measured depth agrees with the model's surface (within `support_m`);
//! - *violated* (free space): the measured depth lies behind the model's surface, so the
//!   camera sees through where the model would be;
//! - *occluded*: something is measured in front (the hand, another object): neither for nor
//!   against;
//! - pixels on the supporting plane, or without depth, say nothing; model surface below the
//!   plane is a violation of its own.
//!
//! Support is counted against the surface the hypothesis predicts to be visible, not against
//! the whole model, so a thin object lying down or a concave one seen from one side is not
//! scored down for the surface it cannot show.

use super::model::PpfModel;
use super::scene::DetectScene;
use super::DetectParams;
use crate::math::{Pose, Vec3};
use crate::render::{render_depth, DepthImage, RenderItem};
use crate::sdf::MeshSdf;
use crate::solver::{solve_lm_schedule, LmOptions};

/// What the depth says about one pose.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Evidence {
    /// The pose the evidence is for (`T_world_object`).
    pub pose: Pose,
    /// Rendered model pixels with a measurement, off the plane (every `PIXEL_STEP`-th).
    pub rendered: usize,
    /// Of those, supported.
    pub supported: usize,
    /// Of those, violated (measured behind the model).
    pub violated: usize,
    /// Of those, occluded (measured in front).
    pub occluded: usize,
    /// Share of the model's surface samples more than `free_space_m` below the plane.
    pub below_plane: f64,
    /// E_depth over the inliers of the last gate used (m²), as the tracker computes it.
    pub energy: f64,
    /// Points within the finest gate.
    pub inliers: usize,
}

/// Rendered pixels are tested on a lattice of this step.
pub const PIXEL_STEP: usize = 2;

/// Refinement needs at least this many scene points near the hypothesis.
pub const MIN_POINTS: usize = 30;

impl Evidence {
    /// Rendered pixels not occluded.
    pub fn visible(&self) -> usize {
        self.rendered.saturating_sub(self.occluded)
    }

    /// Supported share of the visible pixels.
    pub fn support(&self) -> f64 {
        self.supported as f64 / self.visible().max(1) as f64
    }

    /// Violated share of the rendered pixels.
    pub fn violation(&self) -> f64 {
        self.violated as f64 / self.rendered.max(1) as f64
    }

    /// Score in [0, 1]: support less twice the violation.
    pub fn score(&self) -> f64 {
        (self.support() - 2.0 * self.violation() - self.below_plane).clamp(0.0, 1.0)
    }

    /// The ranking among hypotheses: supported pixels weighted by the supported share, less
    /// five times the violated ones, scaled down by the sunk share. A pose showing more
    /// agreeing surface wins, but not one that buys a larger silhouette with free-space
    /// violations (an object fitted onto part of a bigger one).
    pub fn rank(&self) -> f64 {
        (self.supported as f64 * self.support() - 5.0 * self.violated as f64)
            * (1.0 - self.below_plane)
    }

    /// Whether the evidence accepts the pose.
    pub fn accepted(&self, p: &DetectParams) -> bool {
        self.inliers >= MIN_POINTS && self.accepted_without_fit(p)
    }

    /// Whether the rendered evidence alone accepts the pose (for a pose that was not refined
    /// here, such as a tracked one: [`verify`]).
    pub fn accepted_without_fit(&self, p: &DetectParams) -> bool {
        self.visible() > 0
            && self.support() >= p.min_support
            && self.violation() <= p.max_violation
            && self.below_plane <= 0.05
    }
}

/// The scene points within `radius` (m) of `centre`, evenly thinned to at most `max`.
fn points_near(scene: &DetectScene<'_>, centre: &Vec3, radius: f64, max: usize) -> Vec<Vec3> {
    let r2 = radius * radius;
    let near: Vec<Vec3> = scene
        .points
        .iter()
        .filter(|p| (*p - centre).norm_squared() <= r2)
        .copied()
        .collect();
    let step = near.len().div_ceil(max.max(1)).max(1);
    near.into_iter().step_by(step).collect()
}

/// How hard [`refine_and_verify`] works.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Effort {
    /// The two coarse gates on a few hundred points: enough to rank hypotheses.
    Coarse,
    /// Every gate, then the two finest again on the points gathered around the result.
    Fine,
}

/// Refines `init` on E_depth and measures the evidence at the result; `None` when too few
/// scene points lie near the hypothesis.
pub fn refine_and_verify(
    model: &PpfModel,
    sdf: &MeshSdf,
    init: &Pose,
    scene: &DetectScene<'_>,
    params: &DetectParams,
    effort: Effort,
) -> Option<Evidence> {
    let radius = 0.6 * model.diameter();
    let mut pose = *init;
    let mut inliers = 0;
    let passes: &[(&[f64], usize)] = match effort {
        Effort::Coarse => &[(&params.gates_m[..2], 300)],
        // The second pass gathers the points again around the refined pose.
        Effort::Fine => &[(&params.gates_m[..], 1000), (&params.gates_m[1..], 1000)],
    };
    let mut pts = Vec::new();
    for (gates, max) in passes {
        let c = pose.transform_point(&model.centre().into()).coords;
        pts = points_near(scene, &c, radius, *max);
        if pts.len() < MIN_POINTS {
            return None;
        }
        let r = solve_lm_schedule(sdf, &pose, &pts, &LmOptions::default(), gates);
        pose = r.pose;
        inliers = r.inliers;
    }
    let gate = *passes
        .last()
        .map_or(&params.gates_m[..], |p| p.0)
        .last()
        .unwrap_or(&0.01);
    let inl: Vec<Vec3> = pts
        .iter()
        .filter(|p| {
            sdf.closest_world(&pose, p)
                .is_some_and(|c| c.signed_distance().abs() < gate)
        })
        .copied()
        .collect();
    let energy = if inl.is_empty() {
        f64::INFINITY
    } else {
        crate::energy::e_depth(sdf, &pose, &inl)
    };
    let mut ev = verify(model, sdf, &pose, scene, params);
    ev.energy = energy;
    ev.inliers = inliers;
    Some(ev)
}

/// The evidence at `pose` as it is (no refinement; `energy` and `inliers` left 0): for
/// checking a tracked pose against the depth.
pub fn verify(
    model: &PpfModel,
    sdf: &MeshSdf,
    pose: &Pose,
    scene: &DetectScene<'_>,
    params: &DetectParams,
) -> Evidence {
    let mut ev = Evidence {
        pose: *pose,
        ..Evidence::default()
    };
    let item = RenderItem {
        vertices: sdf.vertices(),
        faces: sdf.faces(),
        pose: *pose,
    };
    let mut img = DepthImage::empty(0, 0);
    for (vi, view) in scene.views.iter().enumerate() {
        render_depth(view.camera, &[item], &mut img);
        let k = view.camera.intrinsics;
        let w = k.width as usize;
        for v in (0..k.height as usize).step_by(PIXEL_STEP) {
            for u in (0..w).step_by(PIXEL_STEP) {
                let zr = f64::from(img.data[v * w + u]);
                if zr <= 0.0 {
                    continue;
                }
                let Some(&raw) = view.depth.get(v * view.stride_px + u) else {
                    continue;
                };
                if raw == 0 || scene.is_explained(vi, v * w + u) {
                    continue;
                }
                let zm = f64::from(raw) * view.unit_m;
                if let Some(pl) = &scene.plane {
                    let pc = k.back_project(u as f64, v as f64, zm);
                    let pw = view.camera.pose.transform_point(&pc.into()).coords;
                    if pl.distance(&pw).abs() <= scene.plane_m
                        && (zm - zr).abs() <= params.support_m
                    {
                        // The model's surface lies on the table here: says nothing.
                        continue;
                    }
                }
                ev.rendered += 1;
                if (zm - zr).abs() <= params.support_m {
                    ev.supported += 1;
                } else if zm > zr + params.free_space_m {
                    ev.violated += 1;
                } else if zm < zr - params.support_m {
                    ev.occluded += 1;
                }
            }
        }
    }
    if let Some(pl) = &scene.plane {
        let pts = model.points();
        let below = pts
            .iter()
            .filter(|p| {
                pl.distance(&pose.transform_point(&(**p).into()).coords) < -params.free_space_m
            })
            .count();
        ev.below_plane = below as f64 / pts.len().max(1) as f64;
    }
    ev
}
