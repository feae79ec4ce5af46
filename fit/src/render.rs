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
    for item in items {
        let t = cam_inv * item.pose;
        projected.clear();
        projected.extend(item.vertices.iter().map(|v| {
            let p = t.transform_point(&(*v).into());
            (k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy, p.z)
        }));
        for f in item.faces {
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
                    let iz = (l0 * iza + l1 * izb + l2 * izc) as f32;
                    let idx = (y * w + x) as usize;
                    if let Some(d) = out.data.get_mut(idx) {
                        if iz > *d {
                            *d = iz;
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
}
