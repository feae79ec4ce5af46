//! Synthetic observations: render posed meshes for a set of cameras, add D415-like noise, and
//! fuse the returns into one world-frame point cloud. Used by tests, the demo and benchmarks.

use crate::camera::Camera;
use crate::math::{Pose, Vec3};
use crate::mesh::Mesh;
use crate::noise::{D415Noise, Rng};
use crate::render::{render_depth, DepthImage, RenderItem};

/// A flat table: a 2 m × 2 m square in the world z = 0 plane (world z is up).
pub fn table_mesh() -> Mesh {
    let v = vec![
        Vec3::new(-1.0, -1.0, 0.0),
        Vec3::new(1.0, -1.0, 0.0),
        Vec3::new(1.0, 1.0, 0.0),
        Vec3::new(-1.0, 1.0, 0.0),
    ];
    // Two CCW triangles seen from above; valid by construction.
    Mesh::new(v, vec![[0, 1, 2], [0, 2, 3]], "builtin:table").unwrap_or_else(|_| unreachable_mesh())
}

fn unreachable_mesh() -> Mesh {
    // Only reached if the constant table above stopped validating.
    crate::mesh::shapes::box_mesh(Vec3::new(2.0, 2.0, 0.001), 1.0)
}

/// Renders `items` for every camera (reusing `buffers`), adds noise when given, and appends the
/// world points (pixel stride `stride`) above `min_world_z` (m) to `out`.
#[allow(clippy::too_many_arguments)]
pub fn observe(
    cameras: &[Camera],
    items: &[RenderItem<'_>],
    noise: Option<&D415Noise>,
    rng: &mut Rng,
    stride: usize,
    min_world_z: f64,
    buffers: &mut Vec<DepthImage>,
    out: &mut Vec<Vec3>,
) {
    buffers.resize_with(cameras.len(), || DepthImage::empty(1, 1));
    for (cam, img) in cameras.iter().zip(buffers.iter_mut()) {
        render_depth(cam, items, img);
        if let Some(n) = noise {
            n.apply(img, cam.intrinsics.fx, rng);
        }
        let start = out.len();
        cam.depth_to_world_points(&img.data, stride, 0.1, 3.0, out);
        let mut k = start;
        for i in start..out.len() {
            if out[i].z > min_world_z {
                out[k] = out[i];
                k += 1;
            }
        }
        out.truncate(k);
    }
}

/// A smooth demo trajectory for an object over a table: frame `k` of `n`, a loop of 0.12 m
/// radius at 0.12–0.18 m above the table, turning 1.5 turns about z and tilting ±25°.
pub fn demo_trajectory(k: usize, n: usize) -> Pose {
    let s = k as f64 / n.max(1) as f64;
    let a = std::f64::consts::TAU * s;
    let t = Vec3::new(0.12 * a.cos(), 0.12 * a.sin(), 0.15 + 0.03 * (2.0 * a).sin());
    let yaw = 1.5 * a;
    let tilt = 25f64.to_radians() * (3.0 * a).sin();
    let r = nalgebra::UnitQuaternion::from_euler_angles(tilt, 0.5 * tilt, yaw);
    Pose::from_parts(t.into(), r)
}
