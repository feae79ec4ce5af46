//! The articulated hand: Jacobians against finite differences, convergence from perturbed
//! poses, and tracking a scripted grasp (accuracy bounds only).

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;

use dexrig_fit::hand::{default_hand, HandPose, Side, NUM_POSE_PARAMS};
use dexrig_fit::joint::{
    hand_energy_and_gradient, solve_joint_coarse_to_fine, HandHistory, HandState, JointOptions,
    JointTracker, ObjectState,
};
use dexrig_fit::math::{Pose, Vec3};
use dexrig_fit::mesh::shapes::builtin;
use dexrig_fit::metrics::add_s;
use dexrig_fit::render::RenderItem;
use dexrig_fit::rng::Rng;
use dexrig_fit::sdf::MeshSdf;
use dexrig_sim::grasp::{
    forearm_mesh, grasp_script, hand_root_pose, hand_with_forearm, GRASP_FRAMES,
};
use dexrig_sim::synth::SimRig;

#[test]
fn point_jacobian_matches_central_differences() {
    let model = default_hand(Side::Right);
    let shaped = model.shaped(&[0.0; 10]);
    let mut rng = Rng::new(4);
    for _ in 0..20 {
        let pose = support::random_pose(&mut rng);
        let posed = model.pose(&shaped, &pose);
        for _ in 0..10 {
            let t = (rng.next_u64() % model.faces.len() as u64) as u32;
            let (u, v) = (rng.range(0.0, 0.6), rng.range(0.0, 0.4));
            let bary = [1.0 - u - v, u, v];
            let n = rng.unit_vector();
            let mut analytic = [0.0; NUM_POSE_PARAMS];
            model.accumulate_point_jacobian(&posed, t, &bary, &n, 1.0, &mut analytic);
            let x0 = pose.to_params();
            let point = |x: &[f64; NUM_POSE_PARAMS]| {
                let p = model.pose(&shaped, &HandPose::from_params(x));
                let f = model.faces[t as usize];
                (p.vertices[f[0] as usize] * bary[0]
                    + p.vertices[f[1] as usize] * bary[1]
                    + p.vertices[f[2] as usize] * bary[2])
                    .dot(&n)
            };
            let h = 1e-6;
            let mut numeric = [0.0; NUM_POSE_PARAMS];
            for i in 0..NUM_POSE_PARAMS {
                let (mut a, mut b) = (x0, x0);
                a[i] += h;
                b[i] -= h;
                numeric[i] = (point(&a) - point(&b)) / (2.0 * h);
            }
            let diff: f64 = analytic
                .iter()
                .zip(&numeric)
                .map(|(a, b)| (a - b).powi(2))
                .sum::<f64>()
                .sqrt();
            let norm: f64 = numeric.iter().map(|b| b * b).sum::<f64>().sqrt();
            assert!(diff <= 1e-4 * norm, "relative error {:e}", diff / norm);
        }
    }
}

/// Renders the hand (with a forearm) and optional objects for the 8-camera rig.
fn observe_hand(
    rig: &mut SimRig,
    model: &dexrig_fit::hand::HandModel,
    shaped: &dexrig_fit::hand::ShapedHand,
    pose: &HandPose,
    objects: &[(&dexrig_fit::mesh::Mesh, Pose)],
) -> Vec<Vec3> {
    let posed = model.pose(shaped, pose);
    let arm = forearm_mesh();
    let mut items = hand_with_forearm(model, shaped, pose, &posed, &arm).to_vec();
    for (m, p) in objects {
        items.push(RenderItem {
            vertices: m.vertices(),
            faces: m.faces(),
            pose: *p,
        });
    }
    rig.observe_items(&items)
}

use dexrig_fit::metrics::mpjpe;

fn above_table(global: Vec3) -> HandPose {
    HandPose {
        global,
        joints: [Vec3::zeros(); 15],
        trans: Vec3::new(-0.05, 0.0, 0.15),
    }
}

#[test]
fn energy_gradient_matches_central_differences() {
    let model = default_hand(Side::Right);
    let mut rig = SimRig::dexycb_like(2);
    rig.noise = None;
    let mut truth = above_table(Vec3::new(0.0, 0.0, 0.4));
    truth.joints[1] = Vec3::new(0.0, 0.5, 0.0);
    let shaped = model.shaped(&[0.0; 10]);
    let all = observe_hand(&mut rig, &model, &shaped, &truth, &[]);
    // Keep points well away from the open wrist end: a point that switches between a wrist face
    // (not associated) and a hand face makes the energy jump, which no gradient can match.
    let root_inv = hand_root_pose(&shaped, &truth).inverse();
    let pts: Vec<Vec3> = all
        .into_iter()
        .filter(|p| root_inv.transform_point(&(*p).into()).x > 0.03)
        .collect();
    let mut rng = Rng::new(1);
    let mut start = truth;
    start.trans += rng.unit_vector() * 0.003;
    for j in &mut start.joints {
        *j += rng.unit_vector() * 0.05;
    }
    let mut hs = HandState::new(model, &[0.0; 10], start).unwrap();
    let opts = JointOptions {
        gate: 0.03,
        ..Default::default()
    };
    let hist = HandHistory::default();
    let (_, g) = hand_energy_and_gradient(&hs, &[], &pts, &hist, &opts);
    let x0 = start.to_params();
    let h = 1e-7;
    let mut numeric = [0.0; NUM_POSE_PARAMS];
    for i in 0..NUM_POSE_PARAMS {
        let (mut a, mut b) = (x0, x0);
        a[i] += h;
        b[i] -= h;
        hs.set_pose(HandPose::from_params(&a));
        let ea = hand_energy_and_gradient(&hs, &[], &pts, &hist, &opts).0;
        hs.set_pose(HandPose::from_params(&b));
        let eb = hand_energy_and_gradient(&hs, &[], &pts, &hist, &opts).0;
        numeric[i] = (ea - eb) / (2.0 * h);
    }
    let diff: f64 = g
        .iter()
        .zip(&numeric)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt();
    let norm: f64 = numeric.iter().map(|b| b * b).sum::<f64>().sqrt();
    assert!(
        diff <= 1e-3 * norm,
        "relative error {:e}\n analytic {g:?}\n numeric {numeric:?}",
        diff / norm
    );
}

#[test]
fn hand_converges_from_10deg_per_joint_and_1cm() {
    let model = default_hand(Side::Right);
    let shaped = model.shaped(&[0.0; 10]);
    let mut rig = SimRig::dexycb_like(3);
    rig.noise = None;
    rig.budget = 8000;
    let mut rng = Rng::new(8);
    for trial in 0..6 {
        let mut truth = above_table(Vec3::new(
            rng.range(-0.3, 0.3),
            rng.range(-0.3, 0.3),
            rng.range(-1.0, 1.0),
        ));
        for f in 0..5 {
            truth.joints[3 * f] = Vec3::new(0.0, rng.range(0.0, 0.5), 0.0);
            truth.joints[3 * f + 1] = Vec3::new(0.0, rng.range(0.0, 0.6), 0.0);
        }
        let pts = observe_hand(&mut rig, &model, &shaped, &truth, &[]);
        let mut start = truth;
        start.trans += rng.unit_vector() * 0.01;
        start.global += rng.unit_vector() * 10f64.to_radians();
        for j in &mut start.joints {
            *j += rng.unit_vector() * 10f64.to_radians();
        }
        let mut hs = HandState::new(model.clone(), &[0.0; 10], start).unwrap();
        let truth_kp = model.pose(&shaped, &truth).keypoints(&model);
        let before = mpjpe(&hs.keypoints(), &truth_kp);
        let opts = JointOptions {
            max_iterations: 30,
            ..Default::default()
        };
        solve_joint_coarse_to_fine(Some(&mut hs), &mut [], &pts, &opts, &[0.04, 0.02, 0.01]);
        let after = mpjpe(&hs.keypoints(), &truth_kp);
        let per: Vec<String> = hs
            .keypoints()
            .iter()
            .zip(&truth_kp)
            .map(|(a, b)| format!("{:.1}", (a - b).norm() * 1e3))
            .collect();
        eprintln!(
            "trial {trial}: {:.2} -> {:.2} mm; per keypoint {}",
            before * 1e3,
            after * 1e3,
            per.join(" ")
        );
        assert!(
            after < 0.002,
            "trial {trial}: MPJPE {:.2} mm -> {:.2} mm",
            before * 1e3,
            after * 1e3
        );
    }
}

#[test]
fn tracks_the_scripted_grasp_with_noise() {
    let model = default_hand(Side::Right);
    let shaped = model.shaped(&[0.0; 10]);
    let can = builtin("cylinder").unwrap();
    let can_sdf = MeshSdf::new(&can, "can").unwrap();
    let script = grasp_script(&model, &shaped, &can_sdf, GRASP_FRAMES);
    let mut rig = SimRig::dexycb_like(21);
    rig.budget = 8000;
    let hs = HandState::new(model.clone(), &[0.0; 10], script.hand[0]).unwrap();
    let objects = vec![ObjectState {
        sdf: &can_sdf,
        grid: None,
        pose: script.object[0],
    }];
    let mut tracker = JointTracker::new(hs, objects, JointOptions::default());
    let (mut worst_hand, mut worst_obj, mut sum_hand) = (0.0_f64, 0.0_f64, 0.0);
    for k in 0..GRASP_FRAMES {
        let pts = observe_hand(
            &mut rig,
            &model,
            &shaped,
            &script.hand[k],
            &[(&can, script.object[k])],
        );
        let frame = tracker.update(&pts);
        let truth_kp = model.pose(&shaped, &script.hand[k]).keypoints(&model);
        let e_hand = mpjpe(&tracker.hand.keypoints(), &truth_kp);
        let e_obj = add_s(&can_sdf, &tracker.objects[0].pose, &script.object[k]);
        if std::env::var_os("DEXRIG_TRACE").is_some() {
            eprintln!(
                "{k} hand {:.2} mm obj {:.2} mm {:?}",
                e_hand * 1e3,
                e_obj * 1e3,
                frame.report
            );
        }
        assert!(
            !frame.hand_lost && !frame.objects_lost[0],
            "frame {k}: lost {frame:?}"
        );
        worst_hand = worst_hand.max(e_hand);
        worst_obj = worst_obj.max(e_obj);
        sum_hand += e_hand;
    }
    eprintln!(
        "grasp: hand MPJPE mean {:.2} max {:.2} mm, object ADD-S max {:.2} mm",
        sum_hand / GRASP_FRAMES as f64 * 1e3,
        worst_hand * 1e3,
        worst_obj * 1e3
    );
    assert!(
        worst_hand < 0.005,
        "hand MPJPE max {:.2} mm",
        worst_hand * 1e3
    );
    assert!(
        worst_obj < 0.002,
        "object ADD-S max {:.2} mm",
        worst_obj * 1e3
    );
}
