//! The hand's per-bone grids: accuracy against the exact distance to each bone's triangles,
//! exact culling, the rigid-point Jacobian against finite differences, and the joint solve on
//! them (thread-count independence, accuracy against the exact solve).

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;

use dexrig_fit::bone_grid::{BoneGridOptions, BoneGrids};
use dexrig_fit::hand::{default_hand, joint_parent, HandPose, Side, NUM_JOINTS, NUM_POSE_PARAMS};
use dexrig_fit::joint::{solve_joint, HandHistory, HandState, JointOptions};
use dexrig_fit::math::Vec3;
use dexrig_fit::rng::Rng;

#[test]
fn rigid_point_jacobian_matches_central_differences() {
    let model = default_hand(Side::Right);
    let shaped = model.shaped(&[0.0; 10]);
    let mut rng = Rng::new(11);
    for _ in 0..20 {
        let pose = support::random_pose(&mut rng);
        let posed = model.pose(&shaped, &pose);
        for bone in 0..NUM_JOINTS {
            // A rest point near the bone, carried rigidly: q = R_b (x − J_b) + p_b.
            let x = shaped.joints[bone] + rng.unit_vector() * 0.01;
            let q_of = |x0: &[f64; NUM_POSE_PARAMS]| {
                let p = model.pose(&shaped, &HandPose::from_params(x0));
                p.rotations[bone] * (x - shaped.joints[bone]) + p.joints[bone]
            };
            let n = rng.unit_vector();
            let q = q_of(&pose.to_params());
            let mut analytic = [0.0; NUM_POSE_PARAMS];
            model.accumulate_rigid_point_jacobian(&posed, bone, &q, &n, 1.0, &mut analytic);
            let x0 = pose.to_params();
            let h = 1e-6;
            let mut numeric = [0.0; NUM_POSE_PARAMS];
            for i in 0..NUM_POSE_PARAMS {
                let (mut a, mut b) = (x0, x0);
                a[i] += h;
                b[i] -= h;
                numeric[i] = (q_of(&a) - q_of(&b)).dot(&n) / (2.0 * h);
            }
            let diff: f64 = analytic
                .iter()
                .zip(&numeric)
                .map(|(a, b)| (a - b).powi(2))
                .sum::<f64>()
                .sqrt();
            let norm: f64 = numeric.iter().map(|b| b * b).sum::<f64>().sqrt();
            assert!(
                diff <= 1e-6 * norm.max(1e-3),
                "bone {bone}: {diff:e} of {norm:e}\n{analytic:?}\n{numeric:?}"
            );
            // The twist form gives the same row.
            let mut rows = [(0usize, [0.0; 6]); 15];
            let m = model.rigid_twist_rows(&posed, bone, &mut rows);
            let qn = q.cross(&n);
            let u = [n.x, n.y, n.z, qn.x, qn.y, qn.z];
            let mut twist = [0.0; NUM_POSE_PARAMS];
            for (p, r) in rows.iter().take(m) {
                twist[*p] = r.iter().zip(&u).map(|(a, b)| a * b).sum();
            }
            for (a, b) in analytic.iter().zip(&twist) {
                assert!((a - b).abs() <= 1e-12 * norm.max(1.0), "twist {a} vs {b}");
            }
            // Only the chain from the bone to the root (and the translation) moves it.
            let mut chain = [false; NUM_JOINTS];
            let mut k = Some(bone);
            while let Some(j) = k {
                chain[j] = true;
                k = joint_parent(j);
            }
            for j in 0..NUM_JOINTS {
                if !chain[j] {
                    assert!(analytic[3 * j..3 * j + 3].iter().all(|v| *v == 0.0));
                }
            }
        }
    }
}

#[test]
fn bone_grid_error_is_within_the_voxel_bound() {
    let model = default_hand(Side::Right);
    let shaped = model.shaped(&[0.0; 10]);
    let opts = BoneGridOptions::default();
    let t = std::time::Instant::now();
    let grids = BoneGrids::build(&model, &shaped, &opts).unwrap();
    eprintln!(
        "{} grids, {} nodes, {:.1} MB, built in {:.0} ms",
        grids.grids().len(),
        grids.node_count(),
        grids.memory_bytes() as f64 / 1e6,
        t.elapsed().as_secs_f64() * 1e3
    );
    // Every triangle is in some bone's subset.
    let mut covered = vec![false; model.faces.len()];
    for g in grids.grids() {
        for &t in g.triangles() {
            covered[t as usize] = true;
        }
    }
    assert!(covered.iter().all(|c| *c));
    // Trilinear interpolation of the closest-point offset v = x − q(x): |v_interp(p) − v(p)|
    // = |q(p) − Σ wᵢ q(xᵢ)| ≤ Σ wᵢ |q(xᵢ) − q(p)|, and the closest-point map of a surface
    // patch is nonexpansive where it is locally convex, so within a cell the error is at most
    // the largest corner distance √3 h. Near the surface (±3 mm) the mesh is smooth at the
    // voxel's scale, so the RMS is far below that.
    let h = opts.voxel_m;
    let bound = 3f64.sqrt() * h;
    let mut worst_rms = 0.0_f64;
    for g in grids.grids() {
        let pts = g.near_surface_points(&model, &shaped, 4, 0.003, 7);
        let (rms, max, n) = g.error_against_exact(&pts);
        eprintln!(
            "bone {:2}: {:4} triangles, {:?} nodes, err rms {:.3} max {:.3} mm over {n} points",
            g.bone(),
            g.triangles().len(),
            g.dims(),
            rms * 1e3,
            max * 1e3
        );
        assert_eq!(n, pts.len(), "bone {}: points outside its grid", g.bone());
        assert!(
            max <= bound,
            "bone {}: max error {:.3} mm over √3 h = {:.3} mm",
            g.bone(),
            max * 1e3,
            bound * 1e3
        );
        worst_rms = worst_rms.max(rms);
    }
    assert!(
        worst_rms <= 0.125 * h,
        "rms {:.3} mm over h/8",
        worst_rms * 1e3
    );
}

#[test]
fn bone_culling_and_search_order_do_not_change_the_answer() {
    let model = default_hand(Side::Right);
    let shaped = model.shaped(&[0.0; 10]);
    let grids = BoneGrids::build(&model, &shaped, &BoneGridOptions::default()).unwrap();
    let mut rng = Rng::new(3);
    let pose = HandPose {
        joints: dexrig_fit::hand::closed_joints(Side::Right, 0.6),
        ..support::random_pose(&mut rng)
    };
    let posed = model.pose(&shaped, &pose);
    let frames = grids.frames(&shaped, &posed);
    let mut hits = 0;
    for i in 0..4000 {
        let v = posed.vertices[(i * 7) % posed.vertices.len()];
        let p = v + rng.unit_vector() * rng.range(0.0, 0.02);
        let limit = 0.015;
        let a = grids.closest(&frames, &p, limit, None);
        // Brute force: every bone's grid, no culling.
        let mut brute: Option<(usize, f64)> = None;
        for g in grids.grids() {
            let b = g.bone();
            let pb = posed.rotations[b].transpose() * (p - posed.joints[b]) + shaped.joints[b];
            if let Some((v, _)) = g.sample(&pb) {
                let e = v.norm();
                if e <= limit && brute.is_none_or(|(_, be)| e < be) {
                    brute = Some((b, e));
                }
            }
        }
        assert_eq!(a.map(|h| (h.bone, h.e)), brute, "point {i}");
        for first in [0, 5, 15] {
            let b = grids.closest(&frames, &p, limit, Some(first));
            assert_eq!(a, b, "point {i}, first bone {first}");
        }
        hits += usize::from(a.is_some());
    }
    assert!(hits > 3000, "{hits} hits");
}

#[test]
fn grid_solve_is_thread_count_independent() {
    let model = default_hand(Side::Right);
    let shaped = model.shaped(&[0.0; 10]);
    let truth = HandPose {
        joints: dexrig_fit::hand::closed_joints(Side::Right, 0.4),
        trans: Vec3::new(0.0, 0.0, 0.3),
        ..HandPose::default()
    };
    let posed = model.pose(&shaped, &truth);
    let mut rng = Rng::new(5);
    let pts: Vec<Vec3> = (0..6000)
        .map(|i| posed.vertices[(i * 13) % posed.vertices.len()] + rng.unit_vector() * 0.0005)
        .collect();
    let mut start = truth;
    start.trans += Vec3::new(0.002, -0.001, 0.002);
    let run = |threads: usize, hand_grid: bool| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                let mut hs = HandState::new(model.clone(), &[0.0; 10], start).unwrap();
                let r = solve_joint(
                    Some(&mut hs),
                    &mut [],
                    &pts,
                    &HandHistory::default(),
                    &JointOptions {
                        hand_grid,
                        ..JointOptions::default()
                    },
                );
                (hs.pose.to_params(), r.energy, r.iterations)
            })
    };
    for hand_grid in [true, false] {
        let (p1, e1, i1) = run(1, hand_grid);
        let (p3, e3, i3) = run(3, hand_grid);
        assert_eq!(e1.to_bits(), e3.to_bits(), "hand_grid {hand_grid}");
        assert_eq!(i1, i3);
        for (a, b) in p1.iter().zip(&p3) {
            assert_eq!(a.to_bits(), b.to_bits(), "hand_grid {hand_grid}");
        }
        // Back near the truth (keypoints within 1 mm) either way.
        let mut hs = HandState::new(model.clone(), &[0.0; 10], truth).unwrap();
        let truth_kp = hs.keypoints();
        hs.set_pose(HandPose::from_params(&p1));
        let err = dexrig_fit::metrics::mpjpe(&hs.keypoints(), &truth_kp);
        assert!(
            err < 0.001,
            "hand_grid {hand_grid}: MPJPE {:.3} mm",
            err * 1e3
        );
    }
}
