#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Loss detection that holds on degraded depth: an object with 40 % of its pixels missing (in
//! 8×8-pixel patches, like a glossy surface) and its rim pixels at the background's depth (as
//! a D415 mixes edges into the background) keeps its track through the scripted grasp. The
//! same run with the object gone (its pose far off what the depth shows) is declared lost,
//! so the check can fail.

use dexrig_fit::camera::Camera;
use dexrig_fit::hand::{default_hand, Side};
use dexrig_fit::joint::{HandState, JointOptions, JointTracker, ObjectState};
use dexrig_fit::math::{Pose, Vec3};
use dexrig_fit::mesh::shapes::builtin;
use dexrig_fit::metrics::add_s;
use dexrig_fit::render::{render_depth, DepthImage, RenderItem};
use dexrig_fit::sdf::MeshSdf;
use dexrig_sim::grasp::{forearm_mesh, grasp_script, hand_with_forearm, GRASP_FRAMES};
use dexrig_sim::noise::{D415Noise, Rng};
use dexrig_sim::synth::{table_mesh, table_pose, SimRig};

/// Renders every camera, degrading the pixels of item `target` (index into `items`), and
/// returns the fused, downsampled world points above the table.
fn observe_degraded(
    cameras: &[Camera],
    items: &[RenderItem<'_>],
    target: usize,
    rng: &mut Rng,
    stats: &mut (usize, usize, usize),
) -> Vec<Vec3> {
    let noise = D415Noise::with_edge_artifacts();
    let without: Vec<RenderItem<'_>> = items
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != target)
        .map(|(_, it)| *it)
        .collect();
    let mut pts = Vec::new();
    for cam in cameras {
        let k = cam.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        let mut img = DepthImage::empty(k.width, k.height);
        let mut bg = DepthImage::empty(k.width, k.height);
        render_depth(cam, items, &mut img);
        render_depth(cam, &without, &mut bg);
        let mask: Vec<bool> = img
            .data
            .iter()
            .zip(&bg.data)
            .map(|(a, b)| *a > 0.0 && (*b == 0.0 || *a < *b - 1e-4))
            .collect();
        let mut out = img.data.clone();
        for v in 0..h {
            for u in 0..w {
                let i = v * w + u;
                if !mask[i] {
                    continue;
                }
                stats.0 += 1;
                // The rim: object pixels within 2 px of the background.
                let rim = (-2i64..=2).any(|du| {
                    (-2i64..=2).any(|dv| {
                        let (uu, vv) = (u as i64 + du, v as i64 + dv);
                        uu < 0
                            || vv < 0
                            || uu >= w as i64
                            || vv >= h as i64
                            || !mask[vv as usize * w + uu as usize]
                    })
                });
                // Glossy patches: 40 % of 8×8 blocks, fixed on the image.
                let block = ((u / 8) as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
                    ^ ((v / 8) as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
                let gloss = (block >> 33) % 100 < 40;
                if rim {
                    // Half at the background's depth, half mixed between the two (flying
                    // pixels), as a D415 blends a glossy rim into what lies behind it.
                    let b = if bg.data[i] > 0.0 {
                        bg.data[i]
                    } else {
                        img.data[i] + 0.3
                    };
                    let t = if rng.uniform() < 0.5 {
                        1.0
                    } else {
                        rng.uniform() as f32
                    };
                    out[i] = img.data[i] + (b - img.data[i]) * t;
                    stats.1 += 1;
                } else if gloss {
                    out[i] = 0.0;
                    stats.2 += 1;
                }
            }
        }
        img.data = out;
        noise.apply(&mut img, k.fx, rng);
        let start = pts.len();
        cam.depth_to_world_points(&img.data, 2, 0.1, 3.0, 0.0, &mut pts);
        let mut n = start;
        for i in start..pts.len() {
            if pts[i].z > 0.01 {
                pts[n] = pts[i];
                n += 1;
            }
        }
        pts.truncate(n);
    }
    dexrig_fit::cloud::downsample_to_budget(&pts, 6000, 0.002)
}

/// Tracks the grasp with the box degraded; returns (sets the box was lost, worst ADD-S m).
fn run_with(
    box_offset: Pose,
    frames: usize,
    loss: Option<dexrig_fit::joint::LossThresholds>,
) -> (usize, f64, (usize, usize, usize)) {
    let model = default_hand(Side::Right);
    let shaped = model.shaped(&[0.0; 10]);
    let can = builtin("cylinder").unwrap();
    let can_sdf = MeshSdf::new(&can, "can").unwrap();
    // A small can (6 cm across, 5 cm tall, like a tuna can on its side of the scale).
    let bx = dexrig_fit::mesh::shapes::cylinder_mesh(0.03, 0.05, 32, 4);
    let box_sdf = MeshSdf::new(&bx, "small can").unwrap();
    let (lo, _) = bx.bounds();
    let box_pose = Pose::translation(0.12, -0.15, -lo.z) * Pose::rotation(Vec3::z() * 0.4);
    let script = grasp_script(&model, &shaped, &can_sdf, GRASP_FRAMES);
    // Two of the ring's cameras: a real rig's object is often seen by few of them.
    let cameras: Vec<Camera> = SimRig::dexycb_like(1).cameras.into_iter().take(2).collect();
    let arm = forearm_mesh();
    let table = table_mesh();
    let mut rng = Rng::new(11);
    let hs = HandState::new(model.clone(), &[0.0; 10], script.hand[0]).unwrap();
    let objects = vec![
        ObjectState {
            sdf: &can_sdf,
            grid: None,
            pose: script.object[0],
        },
        ObjectState {
            sdf: &box_sdf,
            grid: None,
            pose: box_offset * box_pose,
        },
    ];
    let mut tracker = JointTracker::new(hs, objects, JointOptions::default());
    if let Some(l) = loss {
        tracker.loss = l;
    }
    let (mut lost, mut worst) = (0, 0.0_f64);
    let mut stats = (0, 0, 0);
    for k in 0..frames {
        let posed = model.pose(&shaped, &script.hand[k]);
        let mut items = hand_with_forearm(&model, &shaped, &script.hand[k], &posed, &arm).to_vec();
        items.push(RenderItem {
            vertices: can.vertices(),
            faces: can.faces(),
            pose: script.object[k],
        });
        items.push(RenderItem {
            vertices: bx.vertices(),
            faces: bx.faces(),
            pose: box_pose,
        });
        items.push(RenderItem {
            vertices: table.vertices(),
            faces: table.faces(),
            pose: table_pose(),
        });
        let pts = observe_degraded(&cameras, &items, 3, &mut rng, &mut stats);
        let f = tracker.update(&pts);
        lost += usize::from(f.objects_lost[1]);
        if std::env::var_os("DEXRIG_TRACE").is_some() {
            eprintln!(
                "{k}: small can {} inliers, RMS {:.1} mm, lost {}",
                f.report.objects[1].inliers,
                f.report.objects[1].rms_m * 1e3,
                f.objects_lost[1]
            );
        }
        worst = worst.max(add_s(&box_sdf, &tracker.objects[1].pose, &box_pose));
    }
    (lost, worst, stats)
}

fn run(box_offset: Pose, frames: usize) -> (usize, f64, (usize, usize, usize)) {
    run_with(box_offset, frames, None)
}

#[test]
fn an_object_with_largely_missing_depth_keeps_its_track() {
    let (lost, worst, (px, rim, gloss)) = run(Pose::identity(), 90);
    let removed = (rim + gloss) as f64 / px.max(1) as f64;
    eprintln!(
        "box: {px} pixels, {rim} rim pixels at the background, {gloss} missing ({:.0} % degraded); lost {lost} sets; worst ADD-S {:.1} mm",
        removed * 100.0,
        worst * 1e3
    );
    assert!(
        removed > 0.4,
        "only {:.0} % of the box's pixels degraded",
        removed * 100.0
    );
    assert_eq!(lost, 0, "the degraded box was declared lost");
    assert!(worst < 0.005, "ADD-S {:.1} mm", worst * 1e3);
}

#[test]
fn an_object_that_is_not_where_its_track_says_is_lost() {
    // The track starts 40 cm above the box: nothing there fits it.
    let (lost, _, _) = run(Pose::translation(0.0, 0.0, 0.4), 12);
    assert!(lost >= 5, "lost {lost} of 12 sets");
}

fn fit(inliers: usize, rms_mm: f64) -> dexrig_fit::joint::ModelFit {
    dexrig_fit::joint::ModelFit {
        inliers,
        rms_m: rms_mm * 1e-3,
    }
}

/// The verdicts against the model's own statistics, on numbers: a model that always fits few
/// points with a high residual (a glossy bowl: 20 inliers at 7 mm, which the thresholds tuned on
/// the sim, 40 inliers and 6 mm, declared lost every set) keeps its track; a one-set spike is
/// bad but not lost; a sustained rise above 2× its own residual, or a collapse of its inliers, is
/// lost after `sustain` sets; no evidence at all is lost at once.
#[test]
fn loss_is_judged_against_the_models_own_statistics() {
    use dexrig_fit::joint::{LossThresholds, ModelHealth};
    let th = LossThresholds {
        max_rms_m: 0.02,
        ..LossThresholds::default()
    };
    let mut h = ModelHealth::default();
    for _ in 0..20 {
        let v = h.judge(&fit(20, 7.0), &th);
        assert!(!v.lost && !v.bad, "{v:?}");
    }
    assert!((h.typical_rms_m - 0.007).abs() < 1e-9);
    // One bad set: doubtful, not lost; then good again.
    let v = h.judge(&fit(20, 16.0), &th);
    assert!(v.bad && !v.lost && v.confidence < 0.7, "{v:?}");
    assert!(!h.judge(&fit(21, 7.2), &th).bad);
    // A sustained rise: lost on the third set.
    let verdicts: Vec<bool> = (0..3).map(|_| h.judge(&fit(20, 16.0), &th).lost).collect();
    assert_eq!(verdicts, [false, false, true]);
    // The bad sets did not move the statistics.
    assert!((h.typical_rms_m - 0.007).abs() < 1e-4);
    // A collapse of the inliers against its own count (a large object that lost its points).
    let mut big = ModelHealth::default();
    for _ in 0..10 {
        big.judge(&fit(800, 2.0), &th);
    }
    let v = big.judge(&fit(100, 2.0), &th);
    assert!(v.bad && v.confidence < 0.2, "{v:?}");
    // No evidence at all: lost at once.
    let mut fresh = ModelHealth::default();
    assert!(fresh.judge(&fit(3, 1.0), &th).lost);
    // Whatever the history, an RMS above the absolute ceiling is bad.
    let mut any = ModelHealth::default();
    assert!(any.judge(&fit(500, 21.0), &th).bad);
}

#[test]
fn a_smaller_point_budget_is_not_a_collapse() {
    use dexrig_fit::joint::{LossThresholds, ModelHealth};
    let th = LossThresholds::default();
    let mut h = ModelHealth::default();
    for _ in 0..20 {
        assert!(!h.judge_of(&fit(8_000, 2.0), 20_000, &th).bad);
    }
    // The tracker cuts its budget 13× under load: the inliers fall with it, and that is not
    // a collapse (before, every model was declared lost here).
    for _ in 0..10 {
        let v = h.judge_of(&fit(600, 2.0), 1_500, &th);
        assert!(!v.bad && !v.lost && v.confidence > 0.9, "{v:?}");
    }
    // At the new budget, a real collapse is still one.
    let v = h.judge_of(&fit(60, 2.0), 1_500, &th);
    assert!(v.bad, "{v:?}");
    // Without the budget (judge), the same drop is judged a collapse, as it always was.
    let mut old = ModelHealth::default();
    for _ in 0..20 {
        old.judge(&fit(8_000, 2.0), &th);
    }
    assert!(old.judge(&fit(600, 2.0), &th).bad);
}
