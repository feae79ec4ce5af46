//! Fusion: back-projects each camera's depth with its intrinsics, moves the points to the
//! world frame, crops them to the workspace box (table frame), drops invalid depth (0, out of
//! range, a non-finite depth unit) and downsamples the union to the point budget.
//!
//! Each camera's per-pixel rays are precomputed in the table frame, so a pixel costs three
//! multiply-adds and a box test. Cameras are fused in configuration order, so the cloud (and
//! everything the tracker does with it) is the same on every run.

use dexrig_fit::camera::Camera;
use dexrig_fit::math::{Pose, Vec3};

/// Fusion settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FusionOptions {
    /// Crop box lower corner (m, table frame).
    pub min: Vec3,
    /// Crop box upper corner (m, table frame).
    pub max: Vec3,
    /// Nearest valid depth (m).
    pub min_depth_m: f64,
    /// Farthest valid depth (m).
    pub max_depth_m: f64,
    /// Every n-th pixel in each direction.
    pub pixel_stride: usize,
    /// Point budget of the fused cloud.
    pub budget: usize,
    /// Voxel size the budget search starts from on the first set (m); later sets start from
    /// the previous set's.
    pub voxel_m: f64,
    /// Drop pixels on a depth step larger than this (m; 0 keeps them): the flying pixels of
    /// stereo depth at silhouettes ([`dexrig_fit::camera::on_depth_edge`]).
    pub edge_step_m: f64,
}

struct CameraRays {
    /// Camera origin (m, table frame).
    origin: Vec3,
    /// Per sampled pixel: (pixel index, ray in the table frame scaled so that point = origin +
    /// z · ray for depth z along the optical axis).
    rays: Vec<(u32, [f32; 3])>,
    width: u32,
    height: u32,
}

/// Precomputed back-projection for a rig.
pub struct Fusion {
    voxel: std::sync::Mutex<f64>,
    /// The voxel size [`Fusion::combine_fixed`] needed last (its own warm start).
    voxel_fixed: std::sync::Mutex<f64>,
    cams: Vec<CameraRays>,
    table: Pose,
    opts: FusionOptions,
}

/// Counts of one fusion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FusionStats {
    /// Valid pixels back-projected.
    pub valid: usize,
    /// Points inside the crop box.
    pub cropped: usize,
    /// Points after downsampling.
    pub points: usize,
}

impl Fusion {
    /// Precomputes rays for `cameras` (`T_world_camera` poses), with the crop box in the frame
    /// of `table` (`T_world_table`).
    pub fn new(cameras: &[Camera], table: Pose, opts: FusionOptions) -> Self {
        let t_table_world = table.inverse();
        let stride = opts.pixel_stride.max(1);
        let cams = cameras
            .iter()
            .map(|c| {
                let t = t_table_world * c.pose;
                let k = c.intrinsics;
                let mut rays = Vec::new();
                for v in (0..k.height).step_by(stride) {
                    for u in (0..k.width).step_by(stride) {
                        let d = k.back_project(f64::from(u), f64::from(v), 1.0);
                        let r = t.rotation * d;
                        rays.push((v * k.width + u, [r.x as f32, r.y as f32, r.z as f32]));
                    }
                }
                CameraRays {
                    origin: t.translation.vector,
                    rays,
                    width: k.width,
                    height: k.height,
                }
            })
            .collect();
        Self {
            voxel: std::sync::Mutex::new(opts.voxel_m),
            voxel_fixed: std::sync::Mutex::new(opts.voxel_m),
            cams,
            table,
            opts,
        }
    }

    /// Frame size camera `i` must deliver, if it exists.
    pub fn frame_size(&self, i: usize) -> Option<(u32, u32)> {
        self.cams.get(i).map(|c| (c.width, c.height))
    }

    /// Back-projects one camera's depth (values in `unit` metres) and appends the points inside
    /// the crop box to `out` (m, **table** frame). Returns the valid pixels seen. A camera
    /// index out of range, a non-finite unit or a short frame contribute nothing. Runs in the
    /// ingest thread as each frame arrives, so the tracker only merges and downsamples.
    pub fn project(&self, camera: usize, depth: &[u16], unit: f32, out: &mut Vec<Vec3>) -> usize {
        let Some(cam) = self.cams.get(camera) else {
            return 0;
        };
        if !(unit.is_finite() && unit > 0.0) {
            return 0;
        }
        let n = cam.width as usize * cam.height as usize;
        if depth.len() < n {
            return 0;
        }
        let (lo32, hi32) = (
            self.opts.min.map(|x| x as f32),
            self.opts.max.map(|x| x as f32),
        );
        let (zmin, zmax) = (self.opts.min_depth_m as f32, self.opts.max_depth_m as f32);
        let o = cam.origin.map(|x| x as f32);
        let (w, h) = (cam.width as usize, cam.height as usize);
        // The step in the frame's own units.
        let edge_step = self.opts.edge_step_m / f64::from(unit);
        let mut valid = 0;
        for (idx, r) in &cam.rays {
            let raw = depth[*idx as usize];
            if raw == 0 {
                continue;
            }
            let z = f32::from(raw) * unit;
            if z < zmin || z > zmax {
                continue;
            }
            valid += 1;
            let p = [o.x + z * r[0], o.y + z * r[1], o.z + z * r[2]];
            if p[0] < lo32.x
                || p[0] > hi32.x
                || p[1] < lo32.y
                || p[1] > hi32.y
                || p[2] < lo32.z
                || p[2] > hi32.z
            {
                continue;
            }
            // After the crop: most pixels are table or background, and never tested.
            if edge_step > 0.0 {
                let i = *idx as usize;
                if dexrig_fit::camera::on_depth_edge(&depth[..n], w, h, i % w, i / w, edge_step) {
                    continue;
                }
            }
            out.push(Vec3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])));
        }
        valid
    }

    /// Merges per-camera cropped points (table frame, from [`Fusion::project`], in camera
    /// order) into `out` (world frame, m), downsampled to the configured budget.
    pub fn combine(&self, parts: &[&[Vec3]], out: &mut Vec<Vec3>) -> FusionStats {
        self.combine_to(parts, self.opts.budget, out)
    }

    /// [`Fusion::combine`] to a point budget of this set's (the tracker's control loop sets
    /// it per set; 0 = no budget).
    pub fn combine_to(&self, parts: &[&[Vec3]], budget: usize, out: &mut Vec<Vec3>) -> FusionStats {
        let mut pts: Vec<Vec3> = Vec::with_capacity(parts.iter().map(|p| p.len()).sum());
        for p in parts {
            pts.extend(
                p.iter()
                    .map(|q| self.table.transform_point(&(*q).into()).coords),
            );
        }
        let cropped = pts.len();
        *out = if budget > 0 && pts.len() > budget {
            // Warm-started from the voxel size the previous set needed.
            let guess = self.voxel.lock().map_or(self.opts.voxel_m, |g| *g);
            let (o, v) = dexrig_fit::cloud::downsample_to_budget_warm(&pts, budget, guess);
            if let Ok(mut g) = self.voxel.lock() {
                *g = v;
            }
            o
        } else {
            pts
        };
        FusionStats {
            valid: 0,
            cropped,
            points: out.len(),
        }
    }

    /// Like [`Fusion::combine_to`], to a fixed `budget`, returning the cloud (world frame, m):
    /// for work off the tracker's path that wants its own density whatever the control loop
    /// set (the hand search). Warm-started from the voxel size its own last call needed; the
    /// tracker's warm start is left alone.
    pub fn combine_fixed(&self, parts: &[&[Vec3]], budget: usize) -> Vec<Vec3> {
        let pts: Vec<Vec3> = parts
            .iter()
            .flat_map(|p| p.iter())
            .map(|q| self.table.transform_point(&(*q).into()).coords)
            .collect();
        if budget == 0 || pts.len() <= budget {
            return pts;
        }
        let guess = self.voxel_fixed.lock().map_or(self.opts.voxel_m, |g| *g);
        let (out, v) = dexrig_fit::cloud::downsample_to_budget_warm(&pts, budget, guess);
        if let Ok(mut g) = self.voxel_fixed.lock() {
            *g = v;
        }
        out
    }

    /// Fuses the given frames (per camera: depth values and metres per unit; `None` = the
    /// camera is missing from the set) into `out` (world frame, m), replacing its contents:
    /// [`Fusion::project`] for each camera, then [`Fusion::combine`].
    pub fn fuse(&self, frames: &[Option<(&[u16], f32)>], out: &mut Vec<Vec3>) -> FusionStats {
        let mut parts: Vec<Vec<Vec3>> = Vec::with_capacity(frames.len());
        let mut valid = 0;
        for (i, f) in frames.iter().enumerate() {
            let mut v = Vec::new();
            if let Some((depth, unit)) = f {
                valid += self.project(i, depth, *unit, &mut v);
            }
            parts.push(v);
        }
        let refs: Vec<&[Vec3]> = parts.iter().map(Vec::as_slice).collect();
        let mut s = self.combine(&refs, out);
        s.valid = valid;
        s
    }
}

/// The fusion settings of a configuration.
pub fn fusion_for(cfg: &crate::config::Resolved) -> Fusion {
    Fusion::new(
        &cfg.cameras,
        cfg.table,
        FusionOptions {
            min: Vec3::from(cfg.workspace.min),
            max: Vec3::from(cfg.workspace.max),
            min_depth_m: cfg.workspace.min_depth_m,
            max_depth_m: cfg.workspace.max_depth_m,
            pixel_stride: cfg.workspace.pixel_stride,
            budget: cfg.budget.max_points,
            voxel_m: cfg.solver.voxel_m,
            edge_step_m: cfg.workspace.edge_step_m,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use dexrig_fit::camera::Intrinsics;

    fn looking_down(height: f64) -> Camera {
        // Camera z (optical axis) pointing down −world z, camera x along world x.
        let r = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
            1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0,
        ));
        Camera {
            serial: "T1".into(),
            intrinsics: Intrinsics {
                width: 64,
                height: 48,
                fx: 50.0,
                fy: 50.0,
                cx: 31.5,
                cy: 23.5,
            },
            pose: Pose::from_parts(
                nalgebra::Translation3::new(0.0, 0.0, height),
                nalgebra::UnitQuaternion::from_rotation_matrix(&r),
            ),
        }
    }

    fn opts() -> FusionOptions {
        FusionOptions {
            min: Vec3::new(-1.0, -1.0, 0.05),
            max: Vec3::new(1.0, 1.0, 1.0),
            min_depth_m: 0.1,
            max_depth_m: 3.0,
            pixel_stride: 1,
            budget: 0,
            voxel_m: 0.002,
            edge_step_m: 0.0,
        }
    }

    #[test]
    fn a_flat_depth_lands_on_its_plane_and_the_crop_removes_the_table() {
        let cam = looking_down(1.0);
        let f = Fusion::new(std::slice::from_ref(&cam), Pose::identity(), opts());
        // 0.8 m depth → points at world z = 0.2; 1.0 m → z = 0 (below the crop's 5 cm).
        let mut depth = vec![800u16; 64 * 48];
        for d in depth.iter_mut().skip(64 * 24) {
            *d = 1000;
        }
        depth[5] = 0;
        let mut out = Vec::new();
        let s = f.fuse(&[Some((&depth, 0.001))], &mut out);
        assert_eq!(s.valid, 64 * 48 - 1);
        assert_eq!(out.len(), 64 * 24 - 1);
        for p in &out {
            assert!((p.z - 0.2).abs() < 1e-5, "{p:?}");
        }
        // Matches Camera::depth_to_world_points.
        let dm: Vec<f32> = depth.iter().map(|d| f32::from(*d) * 0.001).collect();
        let mut reference = Vec::new();
        cam.depth_to_world_points(&dm, 1, 0.1, 3.0, 0.0, &mut reference);
        reference.retain(|p| p.z >= 0.05);
        assert_eq!(reference.len(), out.len());
        for (a, b) in reference.iter().zip(&out) {
            assert!((a - b).norm() < 1e-5);
        }
    }

    #[test]
    fn flying_pixels_on_a_depth_step_are_dropped_and_both_sides_kept() {
        let cam = looking_down(1.0);
        // Near plane at 0.6 m (rows 0–23), far plane at 0.9 m (rows 25–47), and between them
        // row 24 of flying pixels at 0.75 m: what stereo depth puts on a silhouette.
        let mut depth = vec![600u16; 64 * 48];
        for d in depth.iter_mut().skip(64 * 24) {
            *d = 900;
        }
        for d in depth.iter_mut().skip(64 * 24).take(64) {
            *d = 750;
        }
        let flying = |out: &[Vec3]| out.iter().filter(|p| (p.z - 0.25).abs() < 0.01).count();
        let mut out = Vec::new();
        let keep = Fusion::new(std::slice::from_ref(&cam), Pose::identity(), opts());
        keep.fuse(&[Some((&depth, 0.001))], &mut out);
        assert_eq!(
            flying(&out),
            64,
            "without the filter the flying row is kept"
        );
        let mut o = opts();
        o.edge_step_m = 0.01;
        let filter = Fusion::new(std::slice::from_ref(&cam), Pose::identity(), o);
        let s = filter.fuse(&[Some((&depth, 0.001))], &mut out);
        assert_eq!(flying(&out), 0);
        // The rows either side of it go too (each steps to the flying row); the rest of both
        // planes stays.
        assert_eq!(out.len(), 64 * 45);
        assert_eq!(
            s.valid,
            64 * 48,
            "dropped pixels still count as valid returns"
        );
        // A smooth slope (1 mm a pixel) is not an edge.
        let slope: Vec<u16> = (0..64 * 48).map(|i| 600 + (i / 64) as u16).collect();
        filter.fuse(&[Some((&slope, 0.001))], &mut out);
        assert_eq!(out.len(), 64 * 48);
    }

    #[test]
    fn missing_cameras_bad_units_and_short_frames_contribute_nothing() {
        let cam = looking_down(1.0);
        let f = Fusion::new(&[cam.clone(), cam], Pose::identity(), opts());
        let depth = vec![800u16; 64 * 48];
        let short = vec![800u16; 10];
        let mut out = Vec::new();
        let s = f.fuse(&[None, Some((&depth, f32::NAN))], &mut out);
        assert_eq!((s.valid, out.len()), (0, 0));
        let s = f.fuse(&[Some((&short, 0.001)), Some((&depth, 0.001))], &mut out);
        assert_eq!(s.valid, 64 * 48);
    }

    #[test]
    fn the_budget_is_respected() {
        let cam = looking_down(1.0);
        let mut o = opts();
        o.budget = 500;
        let f = Fusion::new(&[cam], Pose::identity(), o);
        let depth = vec![800u16; 64 * 48];
        let mut out = Vec::new();
        let s = f.fuse(&[Some((&depth, 0.001))], &mut out);
        assert!(s.points <= 500 && s.points > 100, "{s:?}");
        // The search's own cloud: its budget, in the world frame, and the tracker's voxel
        // warm start untouched.
        let mut parts = Vec::new();
        f.project(0, &depth, 0.001, &mut parts);
        let before = *f.voxel.lock().unwrap();
        for _ in 0..3 {
            let dense = f.combine_fixed(&[&parts], 1200);
            assert!(dense.len() <= 1200 && dense.len() > 600, "{}", dense.len());
            assert!(dense.iter().all(|p| (p.z - 0.2).abs() < 0.01));
        }
        assert_eq!(*f.voxel.lock().unwrap(), before);
    }
}
