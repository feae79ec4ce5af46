//! Accuracy on generated depth from 8 virtual cameras (accuracy bounds only; no time bounds).

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;

use dexrig_fit::follow::{FollowOptions, RigidFollower};
use dexrig_fit::grid::SdfGrid;
use dexrig_fit::math::{rotation_angle_between, translation_distance, Pose, Vec3};
use dexrig_fit::mesh::shapes::builtin;
use dexrig_fit::mesh::{load_mesh_repaired, Mesh, MeshUnits};
use dexrig_fit::metrics::add_s;
use dexrig_fit::rng::Rng;
use dexrig_fit::sdf::MeshSdf;
use dexrig_fit::solver::{
    solve_gradient_descent, solve_lm_grid_then_exact, solve_lm_schedule, GdOptions, LmOptions,
};
use dexrig_sim::synth::{demo_trajectory, SimRig};

const GATES: [f64; 3] = [0.05, 0.02, 0.01];

/// A pose error of exactly `t_m` metres and `deg` degrees in random directions.
fn perturb(pose: &Pose, rng: &mut Rng, t_m: f64, deg: f64) -> Pose {
    let dt = rng.unit_vector() * t_m;
    let dr = rng.unit_vector() * deg.to_radians();
    Pose::new(pose.translation.vector + dt, Vec3::zeros())
        * Pose::rotation(dr)
        * Pose::from_parts(Default::default(), pose.rotation)
}

fn truth_pose() -> Pose {
    Pose::new(Vec3::new(0.02, -0.03, 0.14), Vec3::new(0.3, -0.2, 0.8))
}

fn ycb(name: &str) -> Option<Mesh> {
    let path = support::data_file(&format!("ycb/{name}.obj"))?;
    Some(load_mesh_repaired(&path, MeshUnits::Metres).unwrap().0)
}

#[test]
fn noise_free_converges_from_2cm_10deg() {
    let mut meshes = vec![("box".to_string(), builtin("box").unwrap())];
    if let Some(m) = ycb("035_power_drill") {
        meshes.push(("035_power_drill".into(), m));
    }
    for (name, mesh) in &meshes {
        let sdf = MeshSdf::new(mesh, name).unwrap();
        let grid = SdfGrid::new(&sdf, name, 0.002, 0.03).unwrap();
        let mut rig = SimRig::dexycb_like(1);
        rig.noise = None;
        let truth = truth_pose();
        let pts = rig.observe(&[(mesh, truth)]);
        assert!(pts.len() > 1000, "{name}: only {} points", pts.len());
        let mut rng = Rng::new(42);
        for trial in 0..6 {
            let init = perturb(&truth, &mut rng, 0.02, 10.0);
            assert!((translation_distance(&init, &truth) - 0.02).abs() < 1e-9);
            let r = solve_lm_schedule(&sdf, &init, &pts, &LmOptions::default(), &GATES);
            // The grid (DART) route: coarse solve on the grid, last iterations exact.
            let coarse = solve_lm_schedule(&grid, &init, &pts, &LmOptions::default(), &GATES);
            let g =
                solve_lm_grid_then_exact(&grid, &sdf, &coarse.pose, &pts, &LmOptions::default(), 3);
            let (gdt, gdr) = (
                translation_distance(&g.pose, &truth),
                rotation_angle_between(&g.pose, &truth).to_degrees(),
            );
            assert!(
                gdt < 0.001 && gdr < 0.5,
                "{name} trial {trial} (grid): {:.3} mm {gdr:.3} deg",
                gdt * 1e3
            );
            let dt = translation_distance(&r.pose, &truth);
            let dr = rotation_angle_between(&r.pose, &truth).to_degrees();
            assert!(
                dt < 0.001 && dr < 0.5,
                "{name} trial {trial}: {:.3} mm {dr:.3} deg after {} iterations",
                dt * 1e3,
                r.iterations
            );
        }
    }
}

#[test]
fn noisy_depth_add_s_under_2mm() {
    let mut meshes = vec![
        ("box".to_string(), builtin("box").unwrap()),
        ("cylinder".to_string(), builtin("cylinder").unwrap()),
    ];
    if let Some(m) = ycb("006_mustard_bottle") {
        meshes.push(("006_mustard_bottle".into(), m));
    }
    for (name, mesh) in &meshes {
        let sdf = MeshSdf::new(mesh, name).unwrap();
        let mut rig = SimRig::dexycb_like(7);
        let truth = truth_pose();
        let mut rng = Rng::new(3);
        for trial in 0..4 {
            let pts = rig.observe(&[(mesh, truth)]);
            let init = perturb(&truth, &mut rng, 0.02, 10.0);
            let r = solve_lm_schedule(&sdf, &init, &pts, &LmOptions::default(), &GATES);
            let e = add_s(&sdf, &r.pose, &truth);
            assert!(e < 0.002, "{name} trial {trial}: ADD-S {:.3} mm", e * 1e3);
        }
    }
}

#[test]
fn gradient_descent_also_converges_but_needs_more_iterations() {
    let mesh = builtin("box").unwrap();
    let sdf = MeshSdf::new(&mesh, "box").unwrap();
    let mut rig = SimRig::dexycb_like(2);
    rig.noise = None;
    let truth = truth_pose();
    let pts = rig.observe(&[(&mesh, truth)]);
    let init = perturb(&truth, &mut Rng::new(8), 0.005, 3.0);
    let opts = GdOptions::default();
    let gd = solve_gradient_descent(&sdf, &init, &pts, &opts);
    let lm = solve_lm_schedule(&sdf, &init, &pts, &LmOptions::default(), &[0.02]);
    let e_gd = add_s(&sdf, &gd.pose, &truth);
    let e_lm = add_s(&sdf, &lm.pose, &truth);
    assert!(
        e_gd < 0.001,
        "gradient descent ADD-S {:.3} mm after {} iterations",
        e_gd * 1e3,
        gd.iterations
    );
    assert!(e_lm < 0.001);
    assert!(
        gd.iterations > lm.iterations,
        "gd {} lm {}",
        gd.iterations,
        lm.iterations
    );
}

#[test]
fn tracks_300_frames_without_loss() {
    track_300(false);
}

#[test]
fn tracks_300_frames_without_loss_on_the_distance_grid() {
    track_300(true);
}

fn track_300(use_grid: bool) {
    let mesh = builtin("box").unwrap();
    let sdf = MeshSdf::new(&mesh, "box").unwrap();
    let grid = use_grid.then(|| SdfGrid::new(&sdf, "box", 0.002, 0.02).unwrap());
    let mut rig = SimRig::dexycb_like(11);
    let n = 300;
    let mut tracker = RigidFollower::new(demo_trajectory(0, n), FollowOptions::default());
    let mut worst = 0.0_f64;
    for k in 0..n {
        let truth = demo_trajectory(k, n);
        let pts = rig.observe(&[(&mesh, truth)]);
        let (pose, q) = tracker.update_with(&sdf, grid.as_ref(), &pts);
        let e = add_s(&sdf, &pose, &truth);
        worst = worst.max(e);
        assert!(!q.lost, "frame {k}: lost ({q:?})");
        if std::env::var_os("DEXRIG_TRACE").is_some() {
            eprintln!("{k} {:.3} {:?}", e * 1e3, q);
        }
        assert!(e < 0.003, "frame {k}: ADD-S {:.3} mm", e * 1e3);
    }
    eprintln!(
        "300 frames (grid: {use_grid}), worst ADD-S {:.3} mm",
        worst * 1e3
    );
}

#[test]
fn tracking_is_bit_identical_across_thread_counts() {
    let mesh = builtin("cylinder").unwrap();
    let sdf = MeshSdf::new(&mesh, "cylinder").unwrap();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut rig = SimRig::dexycb_like(5);
            let mut tracker = RigidFollower::new(demo_trajectory(0, 60), FollowOptions::default());
            (0..20)
                .map(|k| {
                    let pts = rig.observe(&[(&mesh, demo_trajectory(k, 60))]);
                    let p = tracker.update(&sdf, &pts).0;
                    let mut bits: Vec<u64> =
                        p.translation.vector.iter().map(|x| x.to_bits()).collect();
                    bits.extend(p.rotation.coords.iter().map(|x| x.to_bits()));
                    bits
                })
                .collect::<Vec<_>>()
        })
    };
    let one = run(1);
    assert_eq!(one, run(2));
    assert_eq!(one, run(4));
}

#[test]
fn loss_of_track_is_detected_when_the_object_vanishes() {
    let mesh = builtin("box").unwrap();
    let sdf = MeshSdf::new(&mesh, "box").unwrap();
    let mut rig = SimRig::dexycb_like(3);
    let truth = truth_pose();
    let mut tracker = RigidFollower::new(truth, FollowOptions::default());
    let pts = rig.observe(&[(&mesh, truth)]);
    assert!(!tracker.update(&sdf, &pts).1.lost);
    let before = tracker.pose();
    // The object jumps 20 cm away: nothing is near the predicted pose any more.
    let far = Pose::new(
        truth.translation.vector + Vec3::new(0.2, 0.0, 0.0),
        truth.rotation.scaled_axis(),
    );
    let pts = rig.observe(&[(&mesh, far)]);
    let (_, q) = tracker.update(&sdf, &pts);
    assert!(q.lost, "{q:?}");
    assert_eq!(
        tracker.pose(),
        before,
        "a lost frame must not move the track"
    );
}
