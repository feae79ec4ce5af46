//! A timing probe of the joint solve's passes on one rendered grasp frame (ignored: run with
//! `cargo test --release -p dexrig-fit --test joint_timing -- --ignored --nocapture`).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::Instant;

use dexrig_fit::grid::SdfGrid;
use dexrig_fit::hand::{default_hand, Side};
use dexrig_fit::joint::{
    hand_energy_and_gradient, solve_joint, HandHistory, HandState, JointOptions, ObjectState,
};
use dexrig_fit::mesh::shapes::builtin;
use dexrig_fit::render::RenderItem;
use dexrig_fit::sdf::MeshSdf;
use dexrig_sim::grasp::{forearm_mesh, grasp_script, hand_with_forearm, GRASP_FRAMES};
use dexrig_sim::synth::SimRig;

#[test]
#[ignore]
fn time_the_passes() {
    let model = default_hand(Side::Right);
    let shaped = model.shaped(&[0.0; 10]);
    let can = builtin("cylinder").unwrap();
    let can_sdf = MeshSdf::new(&can, "can").unwrap();
    let grid = SdfGrid::new(&can_sdf, "can", 0.002, 0.02).unwrap();
    let script = grasp_script(&model, &shaped, &can_sdf, GRASP_FRAMES);
    let mut rig = SimRig::dexycb_like(5);
    rig.budget = 20000;
    rig.voxel_m = 0.0005;
    let arm = forearm_mesh();
    let k = GRASP_FRAMES * 6 / 10;
    let posed = model.pose(&shaped, &script.hand[k]);
    let [hand, forearm] = hand_with_forearm(&model, &shaped, &script.hand[k], &posed, &arm);
    let items = [
        hand,
        forearm,
        RenderItem {
            vertices: can.vertices(),
            faces: can.faces(),
            pose: script.object[k],
        },
    ];
    let cloud = rig.observe_items(&items);
    eprintln!("{} points", cloud.len());
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(
            std::env::var("THREADS")
                .ok()
                .and_then(|v| v.parse().ok())
                .unwrap_or(2),
        )
        .build()
        .unwrap();
    pool.install(|| {
        let mut hs = HandState::new(model.clone(), &[0.0; 10], script.hand[k - 1]).unwrap();
        hs.build_bone_grids().unwrap();
        let start = script.hand[k - 1];
        let time = |label: &str, opts: JointOptions, hs: &mut HandState| {
            let mut ts = Vec::new();
            let reps = std::env::var("REPS")
                .ok()
                .and_then(|v| v.parse().ok())
                .unwrap_or(15);
            for _ in 0..reps {
                hs.set_pose(start);
                let mut objs = [ObjectState {
                    sdf: &can_sdf,
                    grid: Some(&grid),
                    pose: script.object[k - 1],
                }];
                let t = Instant::now();
                let r = solve_joint(Some(hs), &mut objs, &cloud, &HandHistory::default(), &opts);
                ts.push(t.elapsed().as_secs_f64() * 1e3);
                std::hint::black_box(r);
            }
            ts.sort_by(f64::total_cmp);
            eprintln!("{label}: p50 {:.2} min {:.2} ms", ts[ts.len() / 2], ts[0]);
        };
        let base = JointOptions::default();
        {
            let grids = hs.bone_grids().unwrap();
            let frames = grids.frames(&hs.shaped, &hs.posed);
            let mut ts = Vec::new();
            let mut hits = 0;
            for _ in 0..15 {
                let t = Instant::now();
                hits = 0;
                for p in &cloud {
                    if grids.closest(&frames, p, 0.015, None).is_some() {
                        hits += 1;
                    }
                }
                ts.push(t.elapsed().as_secs_f64() * 1e3);
            }
            ts.sort_by(f64::total_cmp);
            eprintln!(
                "bone closest, 1 thread: {:.2} ms, {hits} hits",
                ts[ts.len() / 2]
            );
            let mut ts = Vec::new();
            for _ in 0..15 {
                let t = Instant::now();
                for p in &cloud {
                    std::hint::black_box(hs.sdf().closest_within(p, 0.015));
                }
                ts.push(t.elapsed().as_secs_f64() * 1e3);
            }
            ts.sort_by(f64::total_cmp);
            eprintln!(
                "hand BVH closest (cold), 1 thread: {:.2} ms",
                ts[ts.len() / 2]
            );
            let n = cloud
                .iter()
                .filter(|p| hs.sdf().closest_within(p, 0.015).is_some())
                .count();
            eprintln!("hand BVH hits {n}");
            let objs = [ObjectState {
                sdf: &can_sdf,
                grid: Some(&grid),
                pose: script.object[k - 1],
            }];
            for (label, pts, pen) in [
                ("no points", &cloud[..0], 0.1),
                ("no points, no penetration", &cloud[..0], 0.0),
                ("all points, no penetration", &cloud[..], 0.0),
            ] {
                let mut o = base;
                o.weights.penetration = pen;
                let mut ts = Vec::new();
                for _ in 0..15 {
                    let t = Instant::now();
                    std::hint::black_box(hand_energy_and_gradient(
                        &hs,
                        &objs,
                        pts,
                        &HandHistory::default(),
                        &o,
                    ));
                    ts.push(t.elapsed().as_secs_f64() * 1e3);
                }
                ts.sort_by(f64::total_cmp);
                eprintln!("exact linearisation, {label}: {:.2} ms", ts[ts.len() / 2]);
            }
        }
        for (label, grid_on, iters, exact) in [
            ("exact x1", false, 1, 0),
            ("exact x2", false, 2, 0),
            ("exact x4", false, 4, 0),
            ("grid x1 + exact x1", true, 1, 1),
            ("grid x2 + exact x1", true, 2, 1),
            ("grid x4 + exact x1", true, 4, 1),
            ("grid x4 + exact x2", true, 4, 2),
        ] {
            if let Ok(only) = std::env::var("ONLY") {
                if only != label {
                    continue;
                }
            }
            let o = JointOptions {
                hand_grid: grid_on,
                max_iterations: iters,
                hand_grid_exact_iterations: exact,
                ..base
            };
            time(label, o, &mut hs);
        }
        let mut ts = Vec::new();
        let objs = [ObjectState {
            sdf: &can_sdf,
            grid: Some(&grid),
            pose: script.object[k - 1],
        }];
        for _ in 0..15 {
            let t = Instant::now();
            std::hint::black_box(hand_energy_and_gradient(
                &hs,
                &objs,
                &cloud,
                &HandHistory::default(),
                &base,
            ));
            ts.push(t.elapsed().as_secs_f64() * 1e3);
        }
        ts.sort_by(f64::total_cmp);
        eprintln!("cold exact linearisation: {:.2} ms", ts[ts.len() / 2]);
    });
}
