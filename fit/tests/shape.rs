#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The subject's hand shape: a hand the tracker was not built from (the WebXR hand at 1.1× when
//! the data folder has it, else the default hand with other bone lengths), with its forearm, at
//! six instants of the grasp, seen by the 8-camera rig with D415 noise. The default hand is
//! tracked on each set at its own size, then the shape is estimated over the six sets jointly;
//! the estimated hand's keypoints must be closer to the rendered hand's own joints.

mod support;

use dexrig_fit::calibrate::{estimate_shape, ShapeOptions, ShapeSet};
use dexrig_fit::hand::{default_hand, HandModel, HandPose, HandShape, Side};
use dexrig_fit::joint::{solve_joint_coarse_to_fine, HandState, JointOptions};
use dexrig_fit::math::Vec3;
use dexrig_fit::mesh::shapes::builtin;
use dexrig_fit::sdf::MeshSdf;
use dexrig_sim::grasp::{forearm_mesh, grasp_script, hand_with_forearm, GRASP_FRAMES};
use dexrig_sim::synth::SimRig;

/// The rendered subject, and whether it is the WebXR hand.
fn rendered_hand(side: Side) -> (HandModel, HandShape, bool) {
    match support::webxr_hand(side) {
        Some(m) => (m.scaled(1.1), HandShape::default(), true),
        None => {
            let shape = HandShape {
                scale: 1.1,
                palm: 0.95,
                girth: 1.05,
                fingers: [1.0, 1.08, 0.95, 1.0, 1.05],
                betas: [0.0; 10],
            };
            (default_hand(side), shape, false)
        }
    }
}

use dexrig_fit::metrics::mpjpe;

#[test]
fn uniform_bone_scales_are_a_scale_about_the_wrist() {
    let m = default_hand(Side::Right);
    let s = 1.13;
    let by = m.shaped_by(&HandShape {
        scale: s,
        ..HandShape::default()
    });
    let plain = m.shaped(&[0.0; 10]);
    let j0 = plain.joints[0];
    for (a, b) in by.joints.iter().zip(&plain.joints) {
        assert!((a - (j0 + (b - j0) * s)).norm() < 1e-12);
    }
    for (a, b) in by.vertices.iter().zip(&plain.vertices) {
        assert!((a - (j0 + (b - j0) * s)).norm() < 1e-9);
    }
    // A longer index finger moves only the index finger's joints beyond its MCP.
    let mut f = HandShape::default();
    f.fingers[1] = 1.2;
    let long = m.shaped_by(&f);
    for k in 0..16 {
        let moved = (long.joints[k] - plain.joints[k]).norm() > 1e-9;
        assert_eq!(moved, k == 2 || k == 3, "joint {k}");
    }
}

#[test]
fn the_shape_estimate_brings_the_keypoints_to_the_subject() {
    let side = Side::Right;
    let (truth_model, truth_shape, webxr) = rendered_hand(side);
    let shaped = truth_model.shaped_by(&truth_shape);
    let can = builtin("cylinder").unwrap();
    let can_sdf = MeshSdf::new(&can, "can").unwrap();
    let script = grasp_script(&truth_model, &shaped, &can_sdf, GRASP_FRAMES);
    let arm = forearm_mesh();
    let mut rig = SimRig::dexycb_like(7);
    rig.budget = 4000;
    let tracker_model = default_hand(side);
    let opts = JointOptions::default();
    let mut sets = Vec::new();
    let mut truth = Vec::new();
    let mut before = 0.0;
    for k in [0usize, 40, 80, 120, 160, 200] {
        let pose = script.hand[k];
        let posed = truth_model.pose(&shaped, &pose);
        let items = hand_with_forearm(&truth_model, &shaped, &pose, &posed, &arm);
        let mut points = rig.observe_items(&items);
        dexrig_fit::cloud::crop_box(
            &mut points,
            &Vec3::new(-0.35, -0.35, -0.05),
            &Vec3::new(0.35, 0.35, 0.45),
        );
        // Tracked at the model's own size, from the rendered pose.
        let mut hs = HandState::new(tracker_model.clone(), &[0.0; 10], pose).unwrap();
        solve_joint_coarse_to_fine(Some(&mut hs), &mut [], &points, &opts, &[0.03, 0.015]);
        let kp = posed.keypoints(&truth_model);
        before += mpjpe(&hs.keypoints(), &kp) / 6.0;
        // What the daemon hands the estimate: the points near the tracked hand.
        let near: Vec<Vec3> = points
            .iter()
            .filter(|p| hs.sdf().closest_within(p, 0.025).is_some())
            .copied()
            .collect();
        sets.push(ShapeSet {
            points: near,
            pose: hs.pose,
        });
        truth.push(kp);
    }
    let est = estimate_shape(
        &tracker_model,
        &HandShape::default(),
        &sets,
        &ShapeOptions::default(),
    )
    .unwrap();
    let mut after = 0.0;
    let mut hs = HandState::with_shape(tracker_model, &est.shape, HandPose::default()).unwrap();
    for (p, kp) in est.poses.iter().zip(&truth) {
        hs.set_pose(*p);
        after += mpjpe(&hs.keypoints(), kp) / 6.0;
    }
    eprintln!(
        "shape {:?}: MPJPE {:.1} → {:.1} mm; energy {:.3e} → {:.3e}; inliers {:.2} → {:.2}; {} iterations",
        est.shape,
        before * 1e3,
        after * 1e3,
        est.energy_before,
        est.energy_after,
        est.inlier_share.0,
        est.inlier_share.1,
        est.iterations
    );
    assert!(est.energy_after < est.energy_before);
    assert!(
        after < 0.8 * before,
        "MPJPE {:.1} → {:.1} mm",
        before * 1e3,
        after * 1e3
    );
    if !webxr {
        // The model itself with other bone lengths: the shape is recovered.
        assert!((est.shape.scale - 1.1).abs() < 0.03, "{:?}", est.shape);
        assert!(
            (est.shape.fingers[1] - 1.08).abs() < 0.03,
            "{:?}",
            est.shape
        );
        assert!(after < 0.002, "MPJPE {:.1} mm", after * 1e3);
    }
}
