//! A z-buffer depth rasteriser: renders posed triangle meshes into a depth image (metres along
//! the optical axis, 0 = no return) for a [`Camera`]. Used by the simulator, the demo, tests
//! and the BOP refiner's region of interest. Pixel (u, v) is sampled at integer coordinates,
//! matching [`crate::camera::Intrinsics::back_project`].

use crate::camera::Camera;
use crate::math::{Pose, Vec3};

/// A depth image: row-major, metres, 0 = no return.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthImage {
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// Depth per pixel (m), row-major.
    pub data: Vec<f32>,
}

impl DepthImage {
    /// An image with no returns.
    pub fn empty(width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            data: vec![0.0; width as usize * height as usize],
        }
    }

    /// Clears to no returns, keeping the allocation.
    pub fn clear(&mut self) {
        self.data.iter_mut().for_each(|d| *d = 0.0);
    }
}

/// One thing to render: vertices (object frame, m), faces, and `T_world_object`.
#[derive(Debug, Clone, Copy)]
pub struct RenderItem<'a> {
    /// Vertices in the object frame (m).
    pub vertices: &'a [Vec3],
    /// Triangles.
    pub faces: &'a [[u32; 3]],
    /// `T_world_object`.
    pub pose: Pose,
}

/// Nearest plane (m): triangles with a vertex closer than this are skipped.
pub const NEAR_M: f64 = 0.05;

/// Renders `items` into `out` (which is cleared first and must match the camera's size).
/// Returns the number of pixels with a return.
pub fn render_depth(camera: &Camera, items: &[RenderItem<'_>], out: &mut DepthImage) -> usize {
    rasterise(camera, items, out, |_, _, _, _| {})
}

/// What is nearest the camera at one pixel of [`render_hits`]: which item, which of its faces,
/// and where on that face.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Index of the item in the `items` slice given to [`render_hits`].
    pub item: u32,
    /// Index of the triangle in that item's `faces`.
    pub face: u32,
    /// Perspective-correct barycentric coordinates of the pixel's surface point on the
    /// triangle's vertices (a, b, c): the point is `Σ bary_i · v_i` in any frame the vertices
    /// are given in (object, world or camera). They sum to 1.
    pub bary: [f32; 3],
}

/// An item and triangle index buffer: per pixel the nearest [`Hit`], `None` where no item
/// covers the pixel. Row-major, like [`DepthImage`].
#[derive(Debug, Clone, PartialEq)]
pub struct HitImage {
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// The nearest hit per pixel, row-major.
    pub hits: Vec<Option<Hit>>,
}

impl HitImage {
    /// An image with no hits.
    pub fn empty(width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            hits: vec![None; width as usize * height as usize],
        }
    }

    /// The hit at pixel (`u`, `v`) (column, row); `None` outside the image or on background.
    pub fn at(&self, u: u32, v: u32) -> Option<Hit> {
        if u >= self.width || v >= self.height {
            return None;
        }
        self.hits
            .get(v as usize * self.width as usize + u as usize)
            .copied()
            .flatten()
    }
}

/// [`render_depth`] that also records, per pixel, which item and triangle is nearest and the
/// pixel's barycentric coordinates on it (`hits`, resized to the camera's size and cleared
/// first). `depth` is exactly what [`render_depth`] gives for the same items; a pixel has a hit
/// if and only if it has a return. Of two triangles at the same depth the one drawn first
/// (earlier item, then earlier face) keeps the pixel, as in [`render_depth`].
/// Returns the number of pixels with a return.
pub fn render_hits(
    camera: &Camera,
    items: &[RenderItem<'_>],
    depth: &mut DepthImage,
    hits: &mut HitImage,
) -> usize {
    let k = &camera.intrinsics;
    if hits.width != k.width || hits.height != k.height {
        *hits = HitImage::empty(k.width, k.height);
    } else {
        hits.hits.iter_mut().for_each(|h| *h = None);
    }
    rasterise(camera, items, depth, |idx, item, face, bary| {
        if let Some(h) = hits.hits.get_mut(idx) {
            *h = Some(Hit { item, face, bary });
        }
    })
}

/// The z-buffer rasteriser behind [`render_depth`] and [`render_hits`]: `nearer(pixel index,
/// item, face, perspective-correct barycentrics)` is called every time a triangle's fragment
/// becomes the nearest at a pixel, so after the last call for a pixel its arguments describe
/// the nearest surface there.
fn rasterise(
    camera: &Camera,
    items: &[RenderItem<'_>],
    out: &mut DepthImage,
    mut nearer: impl FnMut(usize, u32, u32, [f32; 3]),
) -> usize {
    let k = &camera.intrinsics;
    if out.width != k.width || out.height != k.height {
        *out = DepthImage::empty(k.width, k.height);
    } else {
        out.clear();
    }
    let w = k.width as i64;
    let h = k.height as i64;
    let cam_inv = camera.pose.inverse();
    let mut projected: Vec<(f64, f64, f64)> = Vec::new();
    for (item_index, item) in items.iter().enumerate() {
        let t = cam_inv * item.pose;
        projected.clear();
        projected.extend(item.vertices.iter().map(|v| {
            let p = t.transform_point(&(*v).into());
            (k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy, p.z)
        }));
        for (face_index, f) in item.faces.iter().enumerate() {
            let (Some(&a), Some(&b), Some(&c)) = (
                projected.get(f[0] as usize),
                projected.get(f[1] as usize),
                projected.get(f[2] as usize),
            ) else {
                continue;
            };
            if a.2 < NEAR_M || b.2 < NEAR_M || c.2 < NEAR_M {
                continue;
            }
            let area = (b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0);
            if area.abs() < 1e-12 {
                continue;
            }
            let x0 = a.0.min(b.0).min(c.0).ceil().max(0.0) as i64;
            let x1 = a.0.max(b.0).max(c.0).floor().min((w - 1) as f64) as i64;
            let y0 = a.1.min(b.1).min(c.1).ceil().max(0.0) as i64;
            let y1 = a.1.max(b.1).max(c.1).floor().min((h - 1) as f64) as i64;
            if x0 > x1 || y0 > y1 {
                continue;
            }
            let inv_area = 1.0 / area;
            let (iza, izb, izc) = (1.0 / a.2, 1.0 / b.2, 1.0 / c.2);
            for y in y0..=y1 {
                let py = y as f64;
                // Wide triangles (the table): visit only the row's span, from the three edge
                // functions' zero crossings, widened by a pixel against rounding; the exact
                // per-pixel test below still decides.
                let (xa, xb) = if x1 - x0 > 16 {
                    match row_span(a, b, c, py, inv_area) {
                        Some((l, r)) => (x0.max(l.floor() as i64 - 1), x1.min(r.ceil() as i64 + 1)),
                        None => continue,
                    }
                } else {
                    (x0, x1)
                };
                for x in xa..=xb {
                    let px = x as f64;
                    let l0 = ((b.0 - px) * (c.1 - py) - (b.1 - py) * (c.0 - px)) * inv_area;
                    let l1 = ((c.0 - px) * (a.1 - py) - (c.1 - py) * (a.0 - px)) * inv_area;
                    let l2 = 1.0 - l0 - l1;
                    if l0 < 0.0 || l1 < 0.0 || l2 < 0.0 {
                        continue;
                    }
                    // The z-buffer holds 1/z while rasterising (nearer = larger, no division
                    // per pixel); converted to depth once at the end.
                    let izf = l0 * iza + l1 * izb + l2 * izc;
                    let iz = izf as f32;
                    let idx = (y * w + x) as usize;
                    if let Some(d) = out.data.get_mut(idx) {
                        if iz > *d {
                            *d = iz;
                            // Screen-space weights over 1/z: the surface point's own.
                            let bary = [
                                (l0 * iza / izf) as f32,
                                (l1 * izb / izf) as f32,
                                (l2 * izc / izf) as f32,
                            ];
                            nearer(idx, item_index as u32, face_index as u32, bary);
                        }
                    }
                }
            }
        }
    }
    let mut hits = 0;
    for d in &mut out.data {
        if *d > 0.0 {
            *d = 1.0 / *d;
            hits += 1;
        }
    }
    hits
}

/// The x interval (px, unclamped) of row `py` where all three barycentric coordinates of the
/// projected triangle (a, b, c) are ≥ 0, or `None` if there is none.
fn row_span(
    a: (f64, f64, f64),
    b: (f64, f64, f64),
    c: (f64, f64, f64),
    py: f64,
    inv_area: f64,
) -> Option<(f64, f64)> {
    // l0 = α0 + β0·x, l1 = α1 + β1·x (as in the raster loop), l2 = 1 − l0 − l1.
    let a0 = (b.0 * (c.1 - py) - c.0 * (b.1 - py)) * inv_area;
    let b0 = (b.1 - c.1) * inv_area;
    let a1 = (c.0 * (a.1 - py) - a.0 * (c.1 - py)) * inv_area;
    let b1 = (c.1 - a.1) * inv_area;
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
    for (alpha, beta) in [(a0, b0), (a1, b1), (1.0 - a0 - a1, -b0 - b1)] {
        if beta.abs() < 1e-300 {
            if alpha < -1e-9 {
                return None;
            }
        } else if beta > 0.0 {
            lo = lo.max(-alpha / beta);
        } else {
            hi = hi.min(-alpha / beta);
        }
    }
    (lo <= hi + 2.0).then_some((lo, hi))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Intrinsics;
    use crate::math::look_at;

    #[test]
    fn plane_depth_matches_analytic() {
        // A 2 m square at z = 0.8 in front of a camera looking down +z.
        let v = vec![
            Vec3::new(-1.0, -1.0, 0.0),
            Vec3::new(1.0, -1.0, 0.0),
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::new(-1.0, 1.0, 0.0),
        ];
        let f = vec![[0, 1, 2], [0, 2, 3]];
        let cam = Camera {
            serial: "t".into(),
            intrinsics: Intrinsics::d415_640x480().scaled_to(160, 120),
            pose: look_at(&Vec3::new(0.0, 0.0, 0.8), &Vec3::zeros(), &Vec3::y()),
        };
        let mut img = DepthImage::empty(160, 120);
        let n = render_depth(
            &cam,
            &[RenderItem {
                vertices: &v,
                faces: &f,
                pose: Pose::identity(),
            }],
            &mut img,
        );
        assert_eq!(n, 160 * 120);
        for d in &img.data {
            assert!((f64::from(*d) - 0.8).abs() < 1e-6, "{d}");
        }
    }

    #[test]
    fn row_span_covers_every_inside_pixel() {
        // Against the brute-force test over the bounding box, for many wide triangles.
        let mut rng = crate::rng::Rng::new(9);
        for _ in 0..200 {
            let mut p = || (rng.range(-50.0, 250.0), rng.range(-50.0, 250.0), 1.0);
            let (a, b, c) = (p(), p(), p());
            let area = (b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0);
            if area.abs() < 1e-6 {
                continue;
            }
            let inv = 1.0 / area;
            for y in -50..250 {
                let py = y as f64;
                let span = row_span(a, b, c, py, inv);
                for x in -50..250 {
                    let px = x as f64;
                    let l0 = ((b.0 - px) * (c.1 - py) - (b.1 - py) * (c.0 - px)) * inv;
                    let l1 = ((c.0 - px) * (a.1 - py) - (c.1 - py) * (a.0 - px)) * inv;
                    if l0 >= 0.0 && l1 >= 0.0 && 1.0 - l0 - l1 >= 0.0 {
                        let (l, r) = span.expect("inside pixel in an empty span");
                        assert!(x >= l.floor() as i64 - 1 && x <= r.ceil() as i64 + 1);
                    }
                }
            }
        }
    }

    /// Vertices and faces.
    type Tris = (Vec<Vec3>, Vec<[u32; 3]>);

    /// A box turned in front of the camera and a wall behind it: the camera, the box's mesh
    /// and pose, and the wall (world frame).
    fn scene() -> (Camera, Tris, Pose, Tris) {
        let cam = Camera {
            serial: "t".into(),
            intrinsics: Intrinsics::d415_640x480().scaled_to(160, 120),
            pose: look_at(&Vec3::new(0.0, -0.5, 0.6), &Vec3::zeros(), &Vec3::z()),
        };
        let b = crate::mesh::shapes::builtin("box").expect("built in");
        let box_pose = Pose::from_parts(
            nalgebra::Translation3::new(0.02, 0.0, 0.05),
            nalgebra::UnitQuaternion::from_euler_angles(0.3, -0.2, 0.7),
        );
        let wall = vec![
            Vec3::new(-1.0, 0.3, -1.0),
            Vec3::new(1.0, 0.3, -1.0),
            Vec3::new(1.0, 0.3, 1.0),
            Vec3::new(-1.0, 0.3, 1.0),
        ];
        let wall_faces = vec![[0, 1, 2], [0, 2, 3]];
        (
            cam,
            (b.vertices().to_vec(), b.faces().to_vec()),
            box_pose,
            (wall, wall_faces),
        )
    }

    /// The index buffer's depth is render_depth's, bit for bit; a pixel has a hit exactly
    /// where it has a return; the box (nearer) owns the pixels it covers whichever item is
    /// drawn first, and the wall the rest.
    #[test]
    fn hits_name_the_nearest_item_and_keep_render_depths_depth() {
        let (cam, (bv, bf), bp, (wv, wf)) = scene();
        let boxed = RenderItem {
            vertices: &bv,
            faces: &bf,
            pose: bp,
        };
        let wall = RenderItem {
            vertices: &wv,
            faces: &wf,
            pose: Pose::identity(),
        };
        let mut box_only = DepthImage::empty(1, 1);
        let n_box = render_depth(&cam, &[boxed], &mut box_only);
        assert!(n_box > 500, "{n_box} box pixels");
        for (order, box_index) in [([boxed, wall], 0u32), ([wall, boxed], 1u32)] {
            let mut reference = DepthImage::empty(1, 1);
            let n_ref = render_depth(&cam, &order, &mut reference);
            let (mut depth, mut hits) = (DepthImage::empty(1, 1), HitImage::empty(1, 1));
            let n = render_hits(&cam, &order, &mut depth, &mut hits);
            assert_eq!(n, n_ref);
            assert_eq!(depth, reference);
            assert_eq!((hits.width, hits.height), (160, 120));
            let mut on_box = 0;
            for (i, (h, d)) in hits.hits.iter().zip(&depth.data).enumerate() {
                assert_eq!(h.is_some(), *d > 0.0, "pixel {i}");
                let Some(h) = h else { continue };
                if box_only.data[i] > 0.0 {
                    assert_eq!(h.item, box_index, "pixel {i}: the box is nearer");
                    on_box += 1;
                } else {
                    assert_eq!(h.item, 1 - box_index, "pixel {i}: only the wall is there");
                    assert!(h.face < 2);
                }
            }
            assert_eq!(on_box, n_box);
        }
        // Cleared on reuse: an empty scene leaves no hit behind.
        let (mut depth, mut hits) = (DepthImage::empty(1, 1), HitImage::empty(1, 1));
        render_hits(&cam, &[boxed], &mut depth, &mut hits);
        assert_eq!(render_hits(&cam, &[], &mut depth, &mut hits), 0);
        assert!(hits.hits.iter().all(Option::is_none));
        assert_eq!(hits.at(500, 5), None);
    }

    /// Each hit's barycentric coordinates put its surface point on its own triangle, at the
    /// pixel's ray and the pixel's depth.
    #[test]
    fn hit_barycentrics_rebuild_the_pixels_surface_point() {
        let (cam, (bv, bf), bp, (wv, wf)) = scene();
        let items = [
            RenderItem {
                vertices: &wv,
                faces: &wf,
                pose: Pose::identity(),
            },
            RenderItem {
                vertices: &bv,
                faces: &bf,
                pose: bp,
            },
        ];
        let (mut depth, mut hits) = (DepthImage::empty(1, 1), HitImage::empty(1, 1));
        render_hits(&cam, &items, &mut depth, &mut hits);
        let k = cam.intrinsics;
        let cam_inv = cam.pose.inverse();
        let mut checked = 0;
        for v in 0..k.height {
            for u in 0..k.width {
                let Some(h) = hits.at(u, v) else { continue };
                let item = &items[h.item as usize];
                let f = item.faces[h.face as usize];
                let s: f32 = h.bary.iter().sum();
                assert!((s - 1.0).abs() < 1e-5, "{s}");
                assert!(h.bary.iter().all(|b| *b >= -1e-6 && *b <= 1.0 + 1e-6));
                let mut p = Vec3::zeros();
                for (c, b) in f.iter().zip(h.bary) {
                    p += item.vertices[*c as usize] * f64::from(b);
                }
                let pc = cam_inv * item.pose * nalgebra::Point3::from(p);
                let (pu, pv) = k.project(&pc.coords).expect("in front");
                assert!((pu - f64::from(u)).abs() < 1e-3 && (pv - f64::from(v)).abs() < 1e-3);
                let d = f64::from(depth.data[(v * k.width + u) as usize]);
                assert!((pc.z - d).abs() < 1e-5 * d, "{} vs {d}", pc.z);
                checked += 1;
            }
        }
        assert!(checked > 5000, "{checked}");
    }
}
