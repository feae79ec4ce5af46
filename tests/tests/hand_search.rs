#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The daemon's hand search on what the daemon sees: the scene `dexrig bench accuracy` renders
//! (the WebXR hand at 1.1×, the YCB scans, the 8 sim cameras with D415 noise), fused into the
//! daemon's 3,000-point search cloud (`dexrig::scene_cloud`), in-process.
//!
//! - The hand entering the workspace at the start of the grasp (slot 0): with 1 cm voxels the
//!   arm's clustering split the forearm from the hand at the wrist in three noise seeds of
//!   five, and the hand was placed on the forearm, 25 cm from the true one.
//! - A hand smaller than the model (the WebXR hand at 0.9×): at the model's size the search
//!   found it palm-for-back in 5 of 8 slots; the daemon's search tries several sizes while the
//!   subject's shape is unknown (`acquire_sized`, `hand_shape::SEARCH_SIZES`).

use dexrig::scene_cloud::SceneCloud;
use dexrig_capture::sim::{data_dir, SceneSpec, SimHand, SimObjects};
use dexrig_fit::acquire::{acquire_hand, acquire_sized, NoPace};
use dexrig_fit::hand::{HandPose, Side};
use dexrig_fit::joint::HandState;
use dexrig_track::hand_shape::SEARCH_SIZES;

fn mpjpe(hand: &HandState, truth: &[dexrig_fit::math::Vec3; 21]) -> f64 {
    dexrig_fit::metrics::mpjpe(&hand.keypoints(), truth)
}

fn have_data() -> bool {
    let ok = data_dir().is_some_and(|d| {
        d.join("hand/webxr_generic_hand_right.glb").is_file()
            && d.join("ycb/002_master_chef_can.obj").is_file()
    });
    if !ok {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "CI=true but the data folder (../shared/data or $DEXRIG_DATA) lacks the WebXR hand or the YCB scans"
        );
        eprintln!("skipped: no WebXR hand or YCB scans in the data folder (set DEXRIG_DATA)");
    }
    ok
}

#[test]
fn the_entering_hand_is_found_on_the_arm_not_the_forearm() {
    if !have_data() {
        return;
    }
    let spec = SceneSpec {
        hand: SimHand::Webxr,
        hand_scale: 1.1,
        side: Side::Right,
        objects: SimObjects::Ycb,
        hand_leaves: false,
    };
    for seed in 1..=5 {
        let mut sc = SceneCloud::new(&spec, seed).unwrap();
        let opts = sc.acquire_options();
        let (model, shape) = sc.tracker_hand();
        let mut hand = HandState::with_shape(model.clone(), shape, HandPose::default()).unwrap();
        let c = sc.observe(0);
        let table = sc.table();
        let got = acquire_hand(&mut hand, &c.points, &table, &c.explained, &opts, &NoPace)
            .unwrap_or_else(|e| panic!("seed {seed}: {e:?}"));
        let e = mpjpe(&hand, &c.truth);
        eprintln!(
            "seed {seed}: MPJPE {:.1} mm, score {:.3}",
            e * 1e3,
            got.score
        );
        assert!(e < 0.02, "seed {seed}: MPJPE {:.1} mm", e * 1e3);
    }
}

#[test]
fn a_small_hand_is_found_at_a_smaller_size_the_right_way_up() {
    if !have_data() {
        return;
    }
    let spec = SceneSpec {
        hand: SimHand::Webxr,
        hand_scale: 0.9,
        side: Side::Right,
        objects: SimObjects::Ycb,
        hand_leaves: false,
    };
    let mut sc = SceneCloud::new(&spec, 1).unwrap();
    let opts = sc.acquire_options();
    let table = sc.table();
    let (model, shape) = sc.tracker_hand();
    let mut hand = HandState::with_shape(model.clone(), shape, HandPose::default()).unwrap();
    let base = *hand.shape();
    for slot in [0u64, 12, 20] {
        let c = sc.observe(slot);
        hand.set_shape(&base);
        let (got, scale) = acquire_sized(
            &mut hand,
            &c.points,
            &table,
            &c.explained,
            &opts,
            &SEARCH_SIZES,
            &NoPace,
        )
        .unwrap_or_else(|e| panic!("slot {slot}: {e:?}"));
        let e = mpjpe(&hand, &c.truth);
        eprintln!(
            "slot {slot}: scale {scale:.2}, MPJPE {:.1} mm, score {:.3}",
            e * 1e3,
            got.score
        );
        assert!(e < 0.02, "slot {slot}: MPJPE {:.1} mm", e * 1e3);
        assert!(scale < 1.0, "slot {slot}: found at scale {scale}");
    }
}
