//! Synthetic observations: render posed meshes for a set of cameras, add D415-like noise, and
//! fuse the returns into one world-frame point cloud. Used by tests, the demo and benchmarks.

use crate::noise::{D415Noise, Rng};
use dexrig_fit::camera::Camera;
use dexrig_fit::math::{Pose, Vec3};
use dexrig_fit::mesh::Mesh;
use dexrig_fit::render::{render_depth, DepthImage, RenderItem};

/// A table: a 2 m × 2 m slab, 2 mm thick, centred on its origin. [`SimRig`] renders it at
/// [`table_pose`], so its top is the world z = 0 plane (world z is up).
pub fn table_mesh() -> Mesh {
    dexrig_fit::mesh::shapes::box_mesh(Vec3::new(2.0, 2.0, 0.002), 1.0)
}

/// Where [`SimRig`] puts [`table_mesh`]: top face at world z = 0.
pub fn table_pose() -> Pose {
    Pose::translation(0.0, 0.0, -0.001)
}

/// Renders `items` for every camera (reusing `buffers`), adds noise when given, and appends the
/// world points (pixel stride `stride`) above `min_world_z` (m) to `out`, dropping pixels on
/// depth steps over `edge_step_m` (m; 0 keeps them; [`dexrig_fit::camera::on_depth_edge`]).
#[allow(clippy::too_many_arguments)]
pub fn observe(
    cameras: &[Camera],
    items: &[RenderItem<'_>],
    noise: Option<&D415Noise>,
    rng: &mut Rng,
    stride: usize,
    min_world_z: f64,
    edge_step_m: f64,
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
        cam.depth_to_world_points(&img.data, stride, 0.1, 3.0, edge_step_m, out);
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
    let t = Vec3::new(
        0.12 * a.cos(),
        0.12 * a.sin(),
        0.15 + 0.03 * (2.0 * a).sin(),
    );
    let yaw = 1.5 * a;
    let tilt = 25f64.to_radians() * (3.0 * a).sin();
    let r = nalgebra::UnitQuaternion::from_euler_angles(tilt, 0.5 * tilt, yaw);
    Pose::from_parts(t.into(), r)
}

/// A simulated multi-camera rig: cameras, reusable render buffers, optional noise, and the
/// fusion settings (pixel stride, crop above the table, voxel downsampling to a point budget).
#[derive(Debug, Clone)]
pub struct SimRig {
    /// The cameras (`T_world_camera` each).
    pub cameras: Vec<Camera>,
    /// Depth noise, or `None` for exact depth.
    pub noise: Option<D415Noise>,
    /// Render a table plane at world z = 0.
    pub with_table: bool,
    /// Keep only points above this world height (m): crops the table.
    pub min_world_z: f64,
    /// Take every `stride`-th pixel in each direction.
    pub stride: usize,
    /// Downsample the fused cloud to at most this many points (0 = keep all).
    pub budget: usize,
    /// Smallest voxel (m) tried when downsampling.
    pub voxel_m: f64,
    /// Drop pixels on depth steps larger than this (m; 0 keeps them): the flying-pixel filter
    /// of the daemon's fusion ([`dexrig_fit::camera::on_depth_edge`]). Off in
    /// [`SimRig::dexycb_like`], whose noise has no edge artefacts.
    pub edge_step_m: f64,
    rng: Rng,
    table: Mesh,
    buffers: Vec<DepthImage>,
}

impl SimRig {
    /// DexYCB-like: 8 D415-like cameras (640×480) on a 0.55 m ring around a point 0.1 m above
    /// the table centre, 0.7–0.85 m away; D415 noise on; table rendered and cropped at 1 cm;
    /// fused cloud downsampled to 6,000 points.
    pub fn dexycb_like(seed: u64) -> Self {
        Self {
            cameras: dexrig_rig::cameras::ring_rig(
                8,
                0.55,
                &Vec3::new(0.0, 0.0, 0.1),
                dexrig_fit::camera::Intrinsics::d415_640x480(),
            ),
            noise: Some(D415Noise::default()),
            with_table: true,
            min_world_z: 0.01,
            stride: 1,
            budget: 6000,
            voxel_m: 0.002,
            edge_step_m: 0.0,
            rng: Rng::new(seed),
            table: table_mesh(),
            buffers: Vec::new(),
        }
    }

    /// Renders the objects (mesh, `T_world_object`) for every camera and returns the fused,
    /// cropped, downsampled world-frame cloud.
    pub fn observe(&mut self, objects: &[(&Mesh, Pose)]) -> Vec<Vec3> {
        let items: Vec<RenderItem<'_>> = objects
            .iter()
            .map(|(m, p)| RenderItem {
                vertices: m.vertices(),
                faces: m.faces(),
                pose: *p,
            })
            .collect();
        self.observe_items(&items)
    }

    /// Like [`SimRig::observe`] for arbitrary render items (e.g. a posed hand's vertices).
    pub fn observe_items(&mut self, scene: &[RenderItem<'_>]) -> Vec<Vec3> {
        let mut items = scene.to_vec();
        if self.with_table {
            items.push(RenderItem {
                vertices: self.table.vertices(),
                faces: self.table.faces(),
                pose: table_pose(),
            });
        }
        let mut pts = Vec::new();
        observe(
            &self.cameras,
            &items,
            self.noise.as_ref(),
            &mut self.rng,
            self.stride,
            self.min_world_z,
            self.edge_step_m,
            &mut self.buffers,
            &mut pts,
        );
        if self.budget > 0 {
            dexrig_fit::cloud::downsample_to_budget(&pts, self.budget, self.voxel_m)
        } else {
            pts
        }
    }
}
