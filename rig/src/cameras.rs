//! The built-in camera sets.

use dexrig_fit::camera::{ring_rig, Camera, Intrinsics};
use dexrig_fit::math::Vec3;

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
}
