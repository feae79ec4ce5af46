//! Pinhole depth cameras (OpenCV convention: x right, y down, z forward; pixel (u, v) is column
//! u, row v, sampled at integer coordinates) and the built-in 8-camera ring rig.

use crate::math::{Pose, Vec3};

/// Pinhole intrinsics in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Focal length x (px).
    pub fx: f64,
    /// Focal length y (px).
    pub fy: f64,
    /// Principal point x (px).
    pub cx: f64,
    /// Principal point y (px).
    pub cy: f64,
}

impl Intrinsics {
    /// A D415-like depth camera: 640×480, fx = fy ≈ 613 px (≈ 55° horizontal field of view at
    /// the colour-aligned resolution DexYCB uses).
    pub fn d415_640x480() -> Self {
        Self {
            width: 640,
            height: 480,
            fx: 613.0,
            fy: 613.0,
            cx: 319.5,
            cy: 239.5,
        }
    }

    /// The same camera at a lower resolution (`width × height`), focal lengths scaled.
    pub fn scaled_to(&self, width: u32, height: u32) -> Self {
        let sx = f64::from(width) / f64::from(self.width);
        let sy = f64::from(height) / f64::from(self.height);
        Self {
            width,
            height,
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: (self.cx + 0.5) * sx - 0.5,
            cy: (self.cy + 0.5) * sy - 0.5,
        }
    }

    /// Projects a camera-frame point (m) to pixel coordinates; `None` behind the camera.
    pub fn project(&self, p: &Vec3) -> Option<(f64, f64)> {
        if p.z <= 1e-9 {
            return None;
        }
        Some((self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy))
    }

    /// Back-projects pixel (u, v) with depth z (m, along the optical axis) to the camera frame:
    /// `p = z·K⁻¹[u, v, 1]`.
    pub fn back_project(&self, u: f64, v: f64, z: f64) -> Vec3 {
        Vec3::new((u - self.cx) * z / self.fx, (v - self.cy) * z / self.fy, z)
    }

    /// Number of pixels.
    pub fn pixel_count(&self) -> usize {
        self.width as usize * self.height as usize
    }
}

/// A calibrated depth camera.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    /// Serial or name.
    pub serial: String,
    /// Intrinsics (px).
    pub intrinsics: Intrinsics,
    /// `T_world_camera` (camera → world).
    pub pose: Pose,
}

impl Camera {
    /// Appends the world-frame points of a depth image (row-major, metres, 0 or non-finite =
    /// no return) to `out`, taking every `stride`-th pixel in each direction. Depths outside
    /// `[min_m, max_m]` are dropped, and so are pixels on a depth step larger than
    /// `edge_step_m` ([`on_depth_edge`]; 0 keeps them).
    pub fn depth_to_world_points(
        &self,
        depth_m: &[f32],
        stride: usize,
        min_m: f64,
        max_m: f64,
        edge_step_m: f64,
        out: &mut Vec<Vec3>,
    ) {
        let w = self.intrinsics.width as usize;
        let h = self.intrinsics.height as usize;
        let stride = stride.max(1);
        for v in (0..h).step_by(stride) {
            for u in (0..w).step_by(stride) {
                let Some(&z) = depth_m.get(v * w + u) else {
                    return;
                };
                let z = f64::from(z);
                if !z.is_finite() || z <= 0.0 || z < min_m || z > max_m {
                    continue;
                }
                if edge_step_m > 0.0 && on_depth_edge(depth_m, w, h, u, v, edge_step_m) {
                    continue;
                }
                let pc = self.intrinsics.back_project(u as f64, v as f64, z);
                out.push(self.pose.transform_point(&pc.into()).coords);
            }
        }
    }
}

/// Whether pixel (`u`, `v`) of a row-major `width`×`height` depth image lies on a depth
/// discontinuity: one of its 4-neighbours has a return whose depth differs from its own by more
/// than `max_step` (in the image's units; pixels without a return, 0 or non-finite, are not
/// compared). Stereo depth puts "flying pixels" on such steps, at depths between the
/// foreground and the background (the D415 does, and so does `dexrig_sim::noise::EdgeArtifacts`);
/// they lie off every surface, and a fit pulls the model's silhouette towards them. Dropping
/// every pixel on a step of a centimetre removes them and costs a ring of one or two pixels
/// around each silhouette. A slanted surface steps by (pixel footprint) × tan(slant) per pixel:
/// at 0.8 m with a 600 px focal length 1 cm is a slant of about 82°.
pub fn on_depth_edge<T: Copy + Into<f64>>(
    depth: &[T],
    width: usize,
    height: usize,
    u: usize,
    v: usize,
    max_step: f64,
) -> bool {
    let at = |x: usize, y: usize| -> Option<f64> {
        let z: f64 = (*depth.get(y * width + x)?).into();
        (z.is_finite() && z > 0.0).then_some(z)
    };
    let Some(z) = at(u, v) else {
        return false;
    };
    let step = |x: usize, y: usize| at(x, y).is_some_and(|n| (n - z).abs() > max_step);
    (u > 0 && step(u - 1, v))
        || (u + 1 < width && step(u + 1, v))
        || (v > 0 && step(u, v - 1))
        || (v + 1 < height && step(u, v + 1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn project_back_project_round_trip() {
        let k = Intrinsics::d415_640x480();
        let p = Vec3::new(0.05, -0.02, 0.7);
        let (u, v) = k.project(&p).unwrap();
        assert!((k.back_project(u, v, p.z) - p).norm() < 1e-12);
    }
}
