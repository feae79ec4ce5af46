//! Pose error metrics (BOP / DexYCB style).

use crate::math::{Pose, Vec3};
use crate::sdf::MeshSdf;

/// MPJPE: the mean distance between two sets of the 21 hand keypoints (m; DexYCB order, any
/// common frame).
pub fn mpjpe(estimate: &[Vec3; 21], truth: &[Vec3; 21]) -> f64 {
    estimate
        .iter()
        .zip(truth)
        .map(|(a, b)| (a - b).norm())
        .sum::<f64>()
        / 21.0
}

/// ADD (m): mean distance between model vertices under the estimated and true poses.
pub fn add(vertices: &[Vec3], estimate: &Pose, truth: &Pose) -> f64 {
    if vertices.is_empty() {
        return 0.0;
    }
    let sum: f64 = vertices
        .iter()
        .map(|v| {
            (estimate.transform_point(&(*v).into()) - truth.transform_point(&(*v).into())).norm()
        })
        .sum();
    sum / vertices.len() as f64
}

/// ADD-S (m), symmetric: mean over model vertices under the estimate of the distance to the
/// model **surface** under the truth (closest point through the BVH). This is ≤ the
/// vertex-to-vertex form and does not depend on the mesh's vertex density.
pub fn add_s(sdf: &MeshSdf, estimate: &Pose, truth: &Pose) -> f64 {
    add_s_sampled(sdf, estimate, truth, usize::MAX)
}

/// [`add_s`] over at most `max_vertices` of the model's vertices, evenly strided: an estimate
/// of it at a bounded cost (a 16k-triangle scan has about 8,000 vertices, each an ungated BVH
/// query).
pub fn add_s_sampled(sdf: &MeshSdf, estimate: &Pose, truth: &Pose, max_vertices: usize) -> f64 {
    let vertices = sdf.vertices();
    if vertices.is_empty() {
        return 0.0;
    }
    let step = vertices.len().div_ceil(max_vertices.max(1)).max(1);
    let rel = truth.inverse() * estimate;
    let (sum, n) = vertices
        .iter()
        .step_by(step)
        .map(|v| {
            let p = rel.transform_point(&(*v).into()).coords;
            sdf.closest(&p).map_or(0.0, |c| c.distance)
        })
        .fold((0.0, 0usize), |(s, n), d| (s + d, n + 1));
    sum / n.max(1) as f64
}
