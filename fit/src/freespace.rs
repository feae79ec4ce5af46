//! Free-space evidence against a fitted model (DART's and Tagliasacchi et al.'s model-to-data
//! idea, in its cheapest form): a camera that measures depth clearly *behind* a point of the
//! model's surface sees through where the model claims to be. Self-occlusion needs no test:
//! where the model's own front surface covers a point, the camera measures that front, which
//! is not behind it. Pixels without depth say nothing.

use crate::camera::Camera;
use crate::math::Vec3;

/// One camera's depth image.
#[derive(Debug, Clone, Copy)]
pub struct DepthView<'a> {
    /// The camera (`T_world_camera`, intrinsics of the image).
    pub camera: &'a Camera,
    /// Depth values, row-major, `stride_px` per row; 0 = no depth.
    pub depth: &'a [u16],
    /// Values per row.
    pub stride_px: usize,
    /// Metres per depth unit.
    pub unit_m: f64,
}

/// What the test saw.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FreeSpace {
    /// (point, camera) pairs with a depth measurement at the point's pixel.
    pub checked: usize,
    /// Of those, with the measured depth more than the margin behind the point.
    pub violated: usize,
}

impl FreeSpace {
    /// Share of the checked pairs that were violated (0 when none were checked).
    pub fn share(&self) -> f64 {
        if self.checked == 0 {
            0.0
        } else {
            self.violated as f64 / self.checked as f64
        }
    }
}

/// Tests every `step`-th point of `surface` (world frame, m) in every view: violated when the
/// view's depth at its pixel lies more than `margin_m` behind it.
pub fn free_space(
    surface: &[Vec3],
    step: usize,
    views: &[DepthView<'_>],
    margin_m: f64,
) -> FreeSpace {
    let mut r = FreeSpace::default();
    for view in views {
        let k = view.camera.intrinsics;
        let inv = view.camera.pose.inverse();
        let (w, h) = (k.width as usize, k.height as usize);
        for p in surface.iter().step_by(step.max(1)) {
            let pc = inv.transform_point(&(*p).into()).coords;
            let Some((u, v)) = k.project(&pc) else {
                continue;
            };
            if !(u >= 0.0 && v >= 0.0) {
                continue;
            }
            let (u, v) = (u as usize, v as usize);
            if u >= w || v >= h {
                continue;
            }
            let Some(&d) = view.depth.get(v * view.stride_px + u) else {
                continue;
            };
            if d == 0 {
                continue;
            }
            r.checked += 1;
            if f64::from(d) * view.unit_m > pc.z + margin_m {
                r.violated += 1;
            }
        }
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Intrinsics;
    use crate::math::look_at;

    #[test]
    fn depth_behind_a_point_violates_depth_in_front_does_not_and_holes_say_nothing() {
        let k = Intrinsics::d415_640x480();
        let cam = Camera {
            serial: "t".into(),
            intrinsics: k,
            pose: look_at(&Vec3::new(0.0, 0.0, 1.0), &Vec3::zeros(), &Vec3::y()),
        };
        // A flat wall 1 m away (z = 0 in the world), 1 mm units.
        let mut depth = vec![1000u16; (k.width * k.height) as usize];
        // A hole about the principal point.
        for v in (k.cy as usize - 3)..(k.cy as usize + 4) {
            for u in (k.cx as usize - 3)..(k.cx as usize + 4) {
                depth[v * k.width as usize + u] = 0;
            }
        }
        let view = DepthView {
            camera: &cam,
            depth: &depth,
            stride_px: k.width as usize,
            unit_m: 0.001,
        };
        // Points 10 cm in front of the wall: the camera sees the wall behind them.
        let floating = [Vec3::new(0.05, 0.02, 0.1), Vec3::new(-0.03, 0.04, 0.1)];
        let fs = free_space(&floating, 1, &[view], 0.025);
        assert_eq!((fs.checked, fs.violated), (2, 2));
        // Points on or behind the wall: not violated.
        let fine = [Vec3::new(0.05, 0.02, 0.0), Vec3::new(0.05, 0.02, -0.2)];
        let fs = free_space(&fine, 1, &[view], 0.025);
        assert_eq!((fs.checked, fs.violated), (2, 0));
        // The point straight ahead projects onto the hole: unchecked.
        let fs = free_space(&[Vec3::new(0.0, 0.0, 0.1)], 1, &[view], 0.025);
        assert_eq!(fs.checked, 0);
        assert_eq!(fs.share(), 0.0);
    }
}
