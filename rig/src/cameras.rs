//! The built-in camera sets.

use dexrig_fit::camera::{Camera, Intrinsics};
use dexrig_fit::math::{look_at, Vec3};

/// Serial of simulated camera `i`.
pub fn sim_serial(i: usize) -> String {
    format!("sim{i:02}")
}

/// The built-in sim rig's cameras: 8 on a ring of 0.55 m radius about a point 0.1 m above
/// the table centre, D415 intrinsics at 640×480, poses `T_world_camera` (world frame, m).
pub fn sim_cameras() -> Vec<Camera> {
    ring_rig(
        8,
        0.55,
        &Vec3::new(0.0, 0.0, 0.1),
        Intrinsics::d415_640x480(),
    )
}

/// The built-in simulated rig, like DexYCB's: `n` cameras on a ring of `radius` (m) around the
/// vertical axis through `target`, at heights alternating between `target.z + 0.45` and
/// `target.z + 0.65` m, all looking at `target`. World z is up. Distances to the target are
/// about 0.6–0.9 m.
pub fn ring_rig(n: usize, radius: f64, target: &Vec3, intrinsics: Intrinsics) -> Vec<Camera> {
    (0..n)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / n.max(1) as f64;
            let height = if i % 2 == 0 { 0.45 } else { 0.65 };
            let eye = target + Vec3::new(radius * a.cos(), radius * a.sin(), height);
            Camera {
                serial: format!("sim{i:02}"),
                intrinsics,
                pose: look_at(&eye, target, &Vec3::z()),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sim_rig_has_eight_cameras_named_in_order() {
        let c = sim_cameras();
        assert_eq!(c.len(), 8);
        assert_eq!(
            (sim_serial(0), sim_serial(7)),
            ("sim00".into(), "sim07".into())
        );
    }

    #[test]
    fn ring_rig_looks_at_target_from_plausible_range() {
        let t = Vec3::new(0.0, 0.0, 0.0);
        for cam in ring_rig(8, 0.55, &t, Intrinsics::d415_640x480()) {
            let local = cam.pose.inverse_transform_point(&t.into());
            assert!(local.x.abs() < 1e-9 && local.y.abs() < 1e-9);
            assert!(local.z > 0.6 && local.z < 1.0, "{}", local.z);
        }
    }
}
