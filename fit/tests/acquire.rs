#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Hand acquisition from no prior on a static hand: a hand the tracker was not built from (the
//! WebXR hand when the data folder has it, else the default hand at 1.1×), right and left, with
//! its forearm, at three instants of the grasp, seen by the 8-camera rig with D415 noise and
//! cropped to the workspace, is found from depth alone and fitted with the default hand.

mod support;

use dexrig_fit::acquire::{
    acquire_hand, check_hand, explained_by, refine_hand, AcquireOptions, NoPace, NotAcquired,
};
use dexrig_fit::hand::{default_hand, HandModel, HandPose, Side};
use dexrig_fit::joint::HandState;
use dexrig_fit::math::{Pose, Vec3};
use dexrig_fit::mesh::shapes::builtin;
use dexrig_fit::sdf::MeshSdf;
use dexrig_sim::grasp::{forearm_mesh, grasp_script, hand_with_forearm, GRASP_FRAMES};
use dexrig_sim::synth::SimRig;

fn rendered_hand(side: Side) -> HandModel {
    support::webxr_hand(side).unwrap_or_else(|| default_hand(side).scaled(1.1))
}

use dexrig_fit::metrics::mpjpe;

/// The scripted grasp of the built-in can by a hand the tracker was not built from, with its
/// forearm: what a rig sees of it at a frame, cropped to the daemon's workspace, with the can's
/// points explained (it is tracked), and the rendered hand's keypoints.
struct Grasp {
    model: HandModel,
    shaped: dexrig_fit::hand::ShapedHand,
    can: dexrig_fit::mesh::Mesh,
    can_sdf: MeshSdf,
    script: dexrig_sim::grasp::GraspScript,
    arm: dexrig_fit::mesh::Mesh,
}

impl Grasp {
    fn new(side: Side, scale: f64) -> Self {
        let model = rendered_hand(side).scaled(scale);
        let shaped = model.shaped(&[0.0; 10]);
        let can = builtin("cylinder").unwrap();
        let can_sdf = MeshSdf::new(&can, "can").unwrap();
        let script = grasp_script(&model, &shaped, &can_sdf, GRASP_FRAMES);
        Self {
            model,
            shaped,
            can,
            can_sdf,
            script,
            arm: forearm_mesh(),
        }
    }

    /// The cloud (world, m), its `explained` mask and the true keypoints at frame `k`.
    fn observe(&self, rig: &mut SimRig, k: usize) -> (Vec<Vec3>, Vec<bool>, [Vec3; 21]) {
        let pose = self.script.hand[k];
        let posed = self.model.pose(&self.shaped, &pose);
        let mut items =
            hand_with_forearm(&self.model, &self.shaped, &pose, &posed, &self.arm).to_vec();
        items.push(dexrig_fit::render::RenderItem {
            vertices: self.can.vertices(),
            faces: self.can.faces(),
            pose: self.script.object[k],
        });
        let mut points = rig.observe_items(&items);
        // The daemon's workspace crop: the forearm leaves it at the boundary.
        let o = AcquireOptions::default();
        dexrig_fit::cloud::crop_box(&mut points, &o.workspace_min, &o.workspace_max);
        let explained = explained_by(&points, &[(&self.can_sdf, self.script.object[k])], 0.012);
        (points, explained, posed.keypoints(&self.model))
    }
}

#[test]
fn a_static_foreign_hand_is_found_from_depth_alone() {
    for side in [Side::Right, Side::Left] {
        static_hand_is_found(side, 1.0);
    }
}

/// A hand smaller than the model: without the model-to-data term in the score, the default
/// hand rolled palm-for-back explained the 0.9× WebXR hand's points as well as the right pose
/// did, and won (MPJPE 62–67 mm at every instant, both sides).
#[test]
fn a_small_hand_is_not_found_upside_down() {
    for side in [Side::Right, Side::Left] {
        static_hand_is_found(side, 0.9);
    }
}

fn static_hand_is_found(side: Side, scale: f64) {
    let grasp = Grasp::new(side, scale);
    let mut rig = SimRig::dexycb_like(3);
    rig.budget = 6000;
    let tracker_model = default_hand(side);
    let mut worst: f64 = 0.0;
    // The approach (hand alone, open) and the moment before closing (beside the can).
    for k in [0usize, 60, 120] {
        let (points, explained, truth_kp) = grasp.observe(&mut rig, k);
        let mut hand =
            HandState::new(tracker_model.clone(), &[0.0; 10], HandPose::default()).unwrap();
        let got = acquire_hand(
            &mut hand,
            &points,
            &Pose::identity(),
            &explained,
            &AcquireOptions::default(),
            &NoPace,
        )
        .unwrap_or_else(|e| panic!("frame {k}: {e:?}"));
        let e = mpjpe(&hand.keypoints(), &truth_kp);
        eprintln!(
            "{side:?} {scale}× frame {k}: MPJPE {:.1} mm, inlier share {:.2}, RMS {:.1} mm, {} hypotheses",
            e * 1e3,
            got.inlier_share,
            got.rms_m * 1e3,
            got.hypotheses
        );
        worst = worst.max(e);
    }
    // A foreign hand: the wrist and fingers are found, not matched to the millimetre.
    assert!(
        worst < 0.02,
        "{side:?} {scale}×: MPJPE {:.1} mm",
        worst * 1e3
    );
}

/// The daemon's search runs off the tracker's path, so its pose is sets old when it lands and
/// is refined on a newer set. A hand entering the workspace moves several cm in 40 frames
/// (1.3 s, as at the daemon's start-up): without the follow stage of `refine_hand` the
/// refine either found too few points near the old pose or settled in a wrong hand
/// (72 mm MPJPE for the right hand found at frame 40).
#[test]
fn a_hand_found_sets_ago_is_followed_before_it_is_refined() {
    for side in [Side::Right, Side::Left] {
        let grasp = Grasp::new(side, 1.1);
        let mut rig = SimRig::dexycb_like(3);
        rig.noise = Some(dexrig_sim::noise::D415Noise::with_edge_artifacts());
        rig.edge_step_m = 0.01;
        rig.budget = 3000;
        let o = AcquireOptions::default();
        let mut observe = |k: usize| grasp.observe(&mut rig, k);
        for k in [20usize, 40] {
            let (points, explained, _) = observe(k);
            let mut hand =
                HandState::new(default_hand(side), &[0.0; 10], HandPose::default()).unwrap();
            let found = acquire_hand(
                &mut hand,
                &points,
                &Pose::identity(),
                &explained,
                &o,
                &NoPace,
            )
            .unwrap_or_else(|e| panic!("{side:?} frame {k}: {e:?}"));
            let (points, explained, truth) = observe(k + 40);
            let moved = mpjpe(&hand.keypoints(), &truth);
            let got = refine_hand(&mut hand, &points, &explained, found.pose, &o, &NoPace)
                .unwrap_or_else(|e| panic!("{side:?} refined at frame {}: {e:?}", k + 40));
            let e = mpjpe(&hand.keypoints(), &truth);
            eprintln!(
                "{side:?} found at frame {k}, {:.0} mm from frame {}'s hand; refined there: MPJPE {:.1} mm, inlier share {:.2}",
                moved * 1e3,
                k + 40,
                e * 1e3,
                got.inlier_share
            );
            assert!(
                e < 0.02,
                "{side:?} found at frame {k}, refined at {}: MPJPE {:.1} mm",
                k + 40,
                e * 1e3
            );
        }
    }
}

/// A track that started palm-for-back explains its points well enough that no loss test
/// fires; the daemon checks each new track against fresh searches (`check_hand`). The check
/// must keep a right track and prefer the search over one rolled palm-for-back.
#[test]
fn a_check_keeps_a_right_track_and_replaces_one_palm_for_back() {
    for side in [Side::Right, Side::Left] {
        let grasp = Grasp::new(side, 1.1);
        let mut rig = SimRig::dexycb_like(5);
        rig.budget = 3000;
        let o = AcquireOptions::default();
        let (points, explained, truth) = grasp.observe(&mut rig, 40);
        let mut hand = HandState::new(default_hand(side), &[0.0; 10], HandPose::default()).unwrap();
        let right = acquire_hand(
            &mut hand,
            &points,
            &Pose::identity(),
            &explained,
            &o,
            &NoPace,
        )
        .unwrap();
        assert!(mpjpe(&hand.keypoints(), &truth) < 0.02);
        // The right track: kept.
        let c = check_hand(
            &mut hand,
            &points,
            &Pose::identity(),
            &explained,
            right.pose,
            &o,
            &NoPace,
        )
        .unwrap();
        eprintln!(
            "{side:?} right track: scores {:.3}, search {:.3}, {:.0} mm apart",
            c.tracked_score,
            c.found.score,
            c.keypoint_gap_m * 1e3
        );
        assert!(
            c.keypoint_gap_m < 0.02 || c.tracked_score <= c.found.score + 0.02,
            "{side:?}: a right track would be replaced"
        );
        // The same hand rolled palm-for-back about its own fingers (wrist to middle MCP).
        hand.set_pose(right.pose);
        let kp = hand.keypoints();
        let axis = (kp[9] - kp[0]).normalize();
        let flip = nalgebra::UnitQuaternion::from_scaled_axis(axis * std::f64::consts::PI);
        let r = flip * nalgebra::UnitQuaternion::from_scaled_axis(right.pose.global);
        let centre = (kp[0] + kp[9]) * 0.5;
        let mut wrong = right.pose;
        wrong.global = r.scaled_axis();
        // The wrist stays put: the root's translation turns about the palm's middle.
        hand.set_pose(wrong);
        let moved = (hand.keypoints()[0] + hand.keypoints()[9]) * 0.5;
        wrong.trans += centre - moved;
        let c = check_hand(
            &mut hand,
            &points,
            &Pose::identity(),
            &explained,
            wrong,
            &o,
            &NoPace,
        )
        .unwrap();
        hand.set_pose(c.tracked);
        let tracked_err = mpjpe(&hand.keypoints(), &truth);
        eprintln!(
            "{side:?} palm-for-back track: scores {:.3} ({:.0} mm), search {:.3}, {:.0} mm apart",
            c.tracked_score,
            tracked_err * 1e3,
            c.found.score,
            c.keypoint_gap_m * 1e3
        );
        assert!(
            tracked_err > 0.03,
            "{side:?}: the rolled track fitted back to the right hand"
        );
        assert!(
            c.found.score + 0.02 < c.tracked_score && c.keypoint_gap_m > 0.02,
            "{side:?}: the check keeps a track palm-for-back"
        );
    }
}

#[test]
fn no_arm_means_no_hand() {
    let can = builtin("cylinder").unwrap();
    let mut rig = SimRig::dexycb_like(4);
    let points = rig.observe(&[(&can, Pose::translation(0.0, 0.0, 0.07))]);
    let mut hand =
        HandState::new(default_hand(Side::Right), &[0.0; 10], HandPose::default()).unwrap();
    // Nothing explains the can here, but it does not touch the workspace boundary.
    let r = acquire_hand(
        &mut hand,
        &points,
        &Pose::identity(),
        &[],
        &AcquireOptions::default(),
        &NoPace,
    );
    assert_eq!(r.err(), Some(NotAcquired::NoArm));
}

/// The search's cost is counted in candidates: every candidate pose it fits passes a
/// checkpoint first (where the daemon can hold the search back while its loop works), once
/// per first-stage hypothesis and once per pose the second stage fits whole.
#[test]
fn every_candidate_passes_a_checkpoint() {
    struct Count(std::cell::Cell<usize>);
    impl dexrig_fit::acquire::Pace for Count {
        fn checkpoint(&self) {
            self.0.set(self.0.get() + 1);
        }
    }
    let grasp = Grasp::new(Side::Right, 1.0);
    let mut rig = SimRig::dexycb_like(3);
    rig.budget = 6000;
    let (points, explained, _) = grasp.observe(&mut rig, 60);
    let mut hand =
        HandState::new(default_hand(Side::Right), &[0.0; 10], HandPose::default()).unwrap();
    let count = Count(std::cell::Cell::new(0));
    let got = acquire_hand(
        &mut hand,
        &points,
        &Pose::identity(),
        &explained,
        &AcquireOptions::default(),
        &count,
    )
    .unwrap();
    assert!(got.hypotheses > 4);
    assert_eq!(count.0.get(), got.hypotheses + 4);
    // A check fits the tracked pose too.
    let before = count.0.get();
    let c = check_hand(
        &mut hand,
        &points,
        &Pose::identity(),
        &explained,
        got.pose,
        &AcquireOptions::default(),
        &count,
    )
    .unwrap();
    assert_eq!(count.0.get() - before, c.found.hypotheses + 5);
}
