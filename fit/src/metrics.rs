//! Pose error metrics (BOP / DexYCB style).

use crate::math::{Pose, Vec3};
use crate::sdf::MeshSdf;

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
    let vertices = sdf.vertices();
    if vertices.is_empty() {
        return 0.0;
    }
    let rel = truth.inverse() * estimate;
    let sum: f64 = vertices
        .iter()
        .map(|v| {
            let p = rel.transform_point(&(*v).into()).coords;
            sdf.closest(&p).map_or(0.0, |c| c.distance)
        })
        .sum();
    sum / vertices.len() as f64
}
