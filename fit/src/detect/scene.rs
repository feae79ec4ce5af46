//! The scene side: world-frame points with normals (local plane fits, oriented towards the
//! camera that saw them, as Vidal et al. do), from one or more depth views, and the dominant
//! supporting plane (the table), whose points take no part in voting and say nothing for or
//! against a hypothesis.

use crate::freespace::DepthView;
use crate::math::Vec3;
use crate::rng::Rng;

/// How the scene is built from depth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneOptions {
    /// Depths outside `[min_depth_m, max_depth_m]` are dropped (m).
    pub min_depth_m: f64,
    /// See `min_depth_m`.
    pub max_depth_m: f64,
    /// Every this-many-th pixel in each direction becomes a point.
    pub pixel_stride: usize,
    /// Half width (px) of the window a point's normal is fitted over.
    pub normal_radius_px: usize,
    /// Window pixels farther than this (m) from the centre's depth are left out of the fit.
    pub normal_max_step_m: f64,
    /// Find the dominant plane and set its points apart (a table top).
    pub remove_plane: bool,
    /// Points within this (m) of the plane belong to it.
    pub plane_m: f64,
    /// The plane is kept only when at least this share of the points lies on it.
    pub plane_min_share: f64,
}

impl Default for SceneOptions {
    fn default() -> Self {
        Self {
            min_depth_m: 0.1,
            max_depth_m: 3.0,
            pixel_stride: 2,
            normal_radius_px: 4,
            normal_max_step_m: 0.02,
            remove_plane: true,
            plane_m: 0.008,
            plane_min_share: 0.15,
        }
    }
}

/// A plane `n·p = d` (world frame, unit `n` pointing towards the cameras).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    /// Unit normal, on the cameras' side.
    pub normal: Vec3,
    /// Offset (m).
    pub offset: f64,
}

impl Plane {
    /// Signed distance of `p` (m, positive on the cameras' side).
    pub fn distance(&self, p: &Vec3) -> f64 {
        self.normal.dot(p) - self.offset
    }
}

/// A scene to detect in: the views (for verification and free space) and the points that vote.
#[derive(Debug, Clone)]
pub struct DetectScene<'a> {
    /// The depth views (camera poses are `T_world_camera`).
    pub views: Vec<DepthView<'a>>,
    /// World-frame points (m) that vote and are fitted: off the plane, not removed.
    pub points: Vec<Vec3>,
    /// Their unit normals, each towards the camera that saw it.
    pub normals: Vec<Vec3>,
    /// The supporting plane, when one was found.
    pub plane: Option<Plane>,
    /// Points within this (m) of `plane` belong to it.
    pub plane_m: f64,
    /// Per view, per pixel (row-major): explained by an object already accepted, so it says
    /// nothing for or against another ([`DetectScene::explain`]); empty: nothing explained.
    pub explained: Vec<Vec<bool>>,
}

/// Depth (m) of pixel (u, v), `None` without a return.
fn depth_at(view: &DepthView<'_>, u: usize, v: usize) -> Option<f64> {
    let d = *view.depth.get(v * view.stride_px + u)?;
    (d != 0).then(|| f64::from(d) * view.unit_m)
}

impl<'a> DetectScene<'a> {
    /// Back-projects every view, fits normals and sets the dominant plane apart.
    pub fn from_views(views: &[DepthView<'a>], opts: &SceneOptions) -> Self {
        Self::from_views_where(views, opts, |_| true)
    }

    /// [`DetectScene::from_views`] keeping only the points (world frame) for which `keep`
    /// holds, tested before their normals are fitted: a rig's workspace crop costs nothing
    /// for the pixels outside it. With a crop that leaves the table out, set
    /// [`SceneOptions::remove_plane`] false and give the plane ([`DetectScene::plane`]).
    pub fn from_views_where(
        views: &[DepthView<'a>],
        opts: &SceneOptions,
        keep: impl Fn(&Vec3) -> bool,
    ) -> Self {
        let mut points = Vec::new();
        let mut normals = Vec::new();
        for view in views {
            let k = view.camera.intrinsics;
            let (w, h) = (k.width as usize, k.height as usize);
            let r = opts.normal_radius_px.max(1);
            let s = opts.pixel_stride.max(1);
            let eye = view.camera.pose.translation.vector;
            let mut window: Vec<Vec3> = Vec::with_capacity(25);
            for v in (r..h.saturating_sub(r)).step_by(s) {
                for u in (r..w.saturating_sub(r)).step_by(s) {
                    let Some(z) = depth_at(view, u, v) else {
                        continue;
                    };
                    if !(z >= opts.min_depth_m && z <= opts.max_depth_m) {
                        continue;
                    }
                    let pc = k.back_project(u as f64, v as f64, z);
                    let pw = view.camera.pose.transform_point(&pc.into()).coords;
                    if !keep(&pw) {
                        continue;
                    }
                    window.clear();
                    // A 5×5 lattice over the window.
                    let step = (r / 2).max(1);
                    let mut dv = -(r as i64);
                    while dv <= r as i64 {
                        let mut du = -(r as i64);
                        while du <= r as i64 {
                            let (uu, vv) = ((u as i64 + du) as usize, (v as i64 + dv) as usize);
                            if let Some(zz) = depth_at(view, uu, vv) {
                                if (zz - z).abs() <= opts.normal_max_step_m {
                                    window.push(k.back_project(uu as f64, vv as f64, zz));
                                }
                            }
                            du += step as i64;
                        }
                        dv += step as i64;
                    }
                    if window.len() < 8 {
                        continue;
                    }
                    let Some(mut n) = plane_normal(&window) else {
                        continue;
                    };
                    if n.dot(&pc) > 0.0 {
                        n = -n;
                    }
                    let nw = view.camera.pose.rotation * n;
                    debug_assert!(nw.dot(&(eye - pw)) >= -1e-9);
                    points.push(pw);
                    normals.push(nw);
                }
            }
        }
        let mut scene = Self {
            views: views.to_vec(),
            points,
            normals,
            plane: None,
            plane_m: opts.plane_m,
            explained: Vec::new(),
        };
        if opts.remove_plane {
            scene.plane = dominant_plane(&scene.points, opts.plane_m, opts.plane_min_share)
                .map(|p| orient_plane(p, views));
            if let Some(pl) = scene.plane {
                let m = opts.plane_m;
                scene.retain(|p| pl.distance(p).abs() > m);
            }
        }
        scene
    }

    /// Keeps only the points for which `keep` holds (e.g. drops those a tracked hand explains).
    pub fn retain(&mut self, keep: impl Fn(&Vec3) -> bool) {
        let mut j = 0;
        for i in 0..self.points.len() {
            if keep(&self.points[i]) {
                self.points[j] = self.points[i];
                self.normals[j] = self.normals[i];
                j += 1;
            }
        }
        self.points.truncate(j);
        self.normals.truncate(j);
    }

    /// Whether pixel `px` of view `view` is explained by an accepted object.
    pub fn is_explained(&self, view: usize, px: usize) -> bool {
        self.explained
            .get(view)
            .and_then(|m| m.get(px))
            .copied()
            .unwrap_or(false)
    }

    /// Marks what `mesh` (its `vertices` and `faces`, object frame) at `pose` explains: the
    /// pixels whose depth lies within `tol` (m) of its rendered surface, and the voting points
    /// within `tol` of that surface (dropped).
    pub fn explain(&mut self, sdf: &crate::sdf::MeshSdf, pose: &crate::math::Pose, tol: f64) {
        let item = crate::render::RenderItem {
            vertices: sdf.vertices(),
            faces: sdf.faces(),
            pose: *pose,
        };
        let mut img = crate::render::DepthImage::empty(0, 0);
        if self.explained.len() != self.views.len() {
            self.explained = self
                .views
                .iter()
                .map(|v| vec![false; v.camera.intrinsics.pixel_count()])
                .collect();
        }
        for (vi, view) in self.views.iter().enumerate() {
            crate::render::render_depth(view.camera, &[item], &mut img);
            let w = view.camera.intrinsics.width as usize;
            for (i, z) in img.data.iter().enumerate() {
                if *z <= 0.0 {
                    continue;
                }
                let (u, v) = (i % w, i / w);
                if let Some(zm) = depth_at(view, u, v) {
                    if (zm - f64::from(*z)).abs() <= tol {
                        self.explained[vi][i] = true;
                    }
                }
            }
        }
        let inv = pose.inverse();
        self.retain(|p| {
            let q = inv.transform_point(&(*p).into()).coords;
            sdf.closest_within(&q, tol).is_none()
        });
    }

    /// Number of points that vote.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether no point votes.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

/// The normal of the least-squares plane through `pts` (smallest eigenvector of the scatter).
fn plane_normal(pts: &[Vec3]) -> Option<Vec3> {
    let n = pts.len() as f64;
    let c = pts.iter().sum::<Vec3>() / n;
    let mut cov = nalgebra::Matrix3::<f64>::zeros();
    for p in pts {
        let d = p - c;
        cov += d * d.transpose();
    }
    let e = nalgebra::SymmetricEigen::new(cov);
    let (mut best, mut val) = (0, f64::INFINITY);
    for i in 0..3 {
        if e.eigenvalues[i] < val {
            val = e.eigenvalues[i];
            best = i;
        }
    }
    let v: Vec3 = e.eigenvectors.column(best).into_owned();
    v.try_normalize(1e-12)
}

/// The plane that most points lie within `tol` of (deterministic RANSAC, 300 draws over an
/// even sample), refitted to its inliers; `None` when fewer than `min_share` lie on it.
pub fn dominant_plane(points: &[Vec3], tol: f64, min_share: f64) -> Option<Plane> {
    if points.len() < 100 {
        return None;
    }
    let step = points.len().div_ceil(3000).max(1);
    let sample: Vec<Vec3> = points.iter().step_by(step).copied().collect();
    let mut rng = Rng::new(0x91a7e);
    let mut best: Option<(usize, Plane)> = None;
    for _ in 0..300 {
        let mut pick = || sample[(rng.next_u64() % sample.len() as u64) as usize];
        let (a, b, c) = (pick(), pick(), pick());
        let Some(n) = (b - a).cross(&(c - a)).try_normalize(1e-12) else {
            continue;
        };
        let pl = Plane {
            normal: n,
            offset: n.dot(&a),
        };
        let count = sample.iter().filter(|p| pl.distance(p).abs() < tol).count();
        if best.as_ref().is_none_or(|(k, _)| count > *k) {
            best = Some((count, pl));
        }
    }
    let (count, pl) = best?;
    if (count as f64) < min_share * sample.len() as f64 {
        return None;
    }
    let inl: Vec<Vec3> = sample
        .iter()
        .filter(|p| pl.distance(p).abs() < tol)
        .copied()
        .collect();
    let c = inl.iter().sum::<Vec3>() / inl.len() as f64;
    let mut n = plane_normal(&inl).unwrap_or(pl.normal);
    if n.dot(&pl.normal) < 0.0 {
        n = -n;
    }
    Some(Plane {
        normal: n,
        offset: n.dot(&c),
    })
}

/// Turns the plane's normal towards the first camera.
fn orient_plane(p: Plane, views: &[DepthView<'_>]) -> Plane {
    let eye = views
        .first()
        .map(|v| v.camera.pose.translation.vector)
        .unwrap_or_default();
    if p.distance(&eye) < 0.0 {
        Plane {
            normal: -p.normal,
            offset: -p.offset,
        }
    } else {
        p
    }
}
