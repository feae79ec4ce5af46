//! `--objects-pose`: stable resting poses, and the resting, random and upright placements of
//! the sim scene's table objects.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use dexrig_fit::math::{Pose, Vec3};
use dexrig_fit::mesh::shapes::builtin;
use dexrig_fit::mesh::Mesh;
use dexrig_fit::sdf::MeshSdf;
use dexrig_sim::placement::{mesh_gap, stable_poses, ObjectsPose, Placed, Placement};
use dexrig_sim::scene::{data_dir, SceneSpec, SimObjects, SimScene};

fn ycb_spec() -> SceneSpec {
    SceneSpec {
        objects: SimObjects::Ycb,
        ..SceneSpec::default()
    }
}

fn scene(mode: ObjectsPose, seed: u64) -> SimScene {
    SimScene::with_placement(&ycb_spec(), Placement { mode, seed }).unwrap()
}

/// Whether the YCB scans are in the data folder; without them the scene uses the built-in
/// stand-ins (the tests still run on those). Under CI=true the scans must be there.
fn have_scans() -> bool {
    let ok = data_dir().is_some_and(|d| {
        ["002_master_chef_can", "003_cracker_box", "035_power_drill"]
            .iter()
            .all(|n| d.join("ycb").join(format!("{n}.obj")).is_file())
    });
    if !ok {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "CI=true: the YCB scans (../shared/data/ycb) are missing"
        );
        eprintln!("skip: no YCB scans in the data folder (../shared/data/ycb): built-in stand-ins");
    }
    ok
}

fn world(mesh: &Mesh, pose: &Pose) -> Vec<Vec3> {
    mesh.vertices()
        .iter()
        .map(|v| (pose * nalgebra::Point3::from(*v)).coords)
        .collect()
}

fn lowest(mesh: &Mesh, pose: &Pose) -> f64 {
    world(mesh, pose)
        .iter()
        .map(|p| p.z)
        .fold(f64::MAX, f64::min)
}

/// Whether the object at `pose` stands on none of its stable poses (tilted by more than 2°).
fn tilted(mesh: &Mesh, pose: &Pose) -> bool {
    let cos = 2f64.to_radians().cos();
    stable_poses(mesh)
        .iter()
        .all(|s| (pose.rotation * s.normal).dot(&-Vec3::z()) < cos)
}

/// Whether the object's own z axis is no longer world z (within 10°).
fn not_upright(pose: &Pose) -> bool {
    (pose.rotation * Vec3::z()).z < 10f64.to_radians().cos()
}

/// The smallest signed distance between each pair of the scene's objects at rest (slot 0).
fn pair_gaps(s: &SimScene, sdfs: &[MeshSdf]) -> Vec<((usize, usize), f64)> {
    let poses = s.object_poses(0);
    let mut out = Vec::new();
    for i in 0..sdfs.len() {
        for j in i + 1..sdfs.len() {
            out.push((
                (i, j),
                mesh_gap(&sdfs[i], &poses[i], &sdfs[j], &poses[j], 0.05),
            ));
        }
    }
    out
}

fn sdfs(s: &SimScene) -> Vec<MeshSdf> {
    s.objects()
        .iter()
        .map(|o| MeshSdf::new(&o.mesh, &o.name).unwrap())
        .collect()
}

fn has_normal(poses: &[dexrig_sim::placement::StablePose], n: Vec3, deg: f64) -> bool {
    poses
        .iter()
        .any(|p| p.normal.dot(&n) > deg.to_radians().cos())
}

#[test]
fn a_box_rests_on_each_of_its_six_faces_and_a_can_lying_or_standing() {
    let b = builtin("box").unwrap();
    let s = stable_poses(&b);
    assert_eq!(s.len(), 6, "{s:?}");
    for n in [Vec3::x(), Vec3::y(), Vec3::z()] {
        assert!(
            has_normal(&s, n, 0.5) && has_normal(&s, -n, 0.5),
            "{n:?}: {s:?}"
        );
    }
    // Three distinct face-down orientations: support areas of the three face sizes.
    let mut areas: Vec<f64> = s.iter().map(|p| (p.support_area * 1e6).round()).collect();
    areas.sort_by(f64::total_cmp);
    areas.dedup();
    assert_eq!(areas.len(), 3, "{areas:?}");
    for p in &s {
        let down = p.rotation * p.normal;
        assert!((down + Vec3::z()).norm() < 1e-9, "{down:?}");
    }

    let mut cans = vec![("builtin cylinder", builtin("cylinder").unwrap())];
    if have_scans() {
        let path = data_dir()
            .unwrap()
            .join("ycb")
            .join("002_master_chef_can.obj");
        let (m, _) =
            dexrig_fit::mesh::load_mesh_repaired(&path, dexrig_fit::mesh::MeshUnits::Metres)
                .unwrap();
        cans.push(("002_master_chef_can", m));
    }
    for (name, m) in &cans {
        let s = stable_poses(m);
        let standing = has_normal(&s, -Vec3::z(), 5.0);
        let lying = s.iter().any(|p| p.normal.z.abs() < 5f64.to_radians().sin());
        assert!(
            standing && lying,
            "{name}: standing {standing}, lying {lying}: {s:?}"
        );
        // A sphere-like side-on-edge is not stable: nothing tilted between lying and standing.
        assert!(
            s.iter()
                .all(|p| p.normal.z.abs() < 0.2 || p.normal.z.abs() > 0.98),
            "{name}: a pose on the rim: {s:?}"
        );
    }
}

#[test]
fn resting_objects_lie_on_the_table_apart_and_some_not_upright() {
    have_scans();
    let mut some_not_upright = false;
    for seed in 0..20 {
        let s = scene(ObjectsPose::Resting, seed);
        let sd = sdfs(&s);
        for (k, (o, pose)) in s
            .objects()
            .iter()
            .zip(s.object_poses(0))
            .enumerate()
            .skip(1)
        {
            let z = lowest(&o.mesh, &pose);
            assert!(
                z.abs() < 0.001,
                "seed {seed}, {}: lowest vertex at {z} m",
                o.name
            );
            assert!(
                matches!(s.placed()[k], Placed::Resting { .. }),
                "seed {seed}, {}: {:?}",
                o.name,
                s.placed()[k]
            );
            assert!(!tilted(&o.mesh, &pose), "seed {seed}, {}: tilted", o.name);
            some_not_upright |= not_upright(&pose);
        }
        for ((i, j), g) in pair_gaps(&s, &sd) {
            assert!(
                g > 0.0,
                "seed {seed}: objects {i} and {j} interpenetrate ({g} m)"
            );
        }
    }
    assert!(some_not_upright, "no seed put an object on its side");
}

#[test]
fn random_objects_touch_and_lean_without_deep_penetration() {
    have_scans();
    let (mut touching, mut leaning) = (0, 0);
    for seed in 0..20 {
        let s = scene(ObjectsPose::Random, seed);
        let sd = sdfs(&s);
        for ((i, j), g) in pair_gaps(&s, &sd) {
            assert!(
                g >= -0.002,
                "seed {seed}: objects {i} and {j} penetrate {:.1} mm",
                -g * 1e3
            );
            if i > 0 && g <= 0.002 {
                touching += 1;
            }
        }
        for (o, pose) in s.objects().iter().zip(s.object_poses(0)).skip(1) {
            let z = lowest(&o.mesh, &pose);
            assert!(
                z.abs() < 0.001,
                "seed {seed}, {}: lowest vertex at {z} m",
                o.name
            );
            if tilted(&o.mesh, &pose) {
                leaning += 1;
                assert!(
                    s.placed()
                        .iter()
                        .any(|p| matches!(p, Placed::Leaning { .. })),
                    "seed {seed}: {} tilted but not leaning: {:?}",
                    o.name,
                    s.placed()
                );
            }
        }
    }
    assert!(touching > 0, "no touching pair in 20 seeds");
    assert!(leaning > 0, "no tilted object in 20 seeds");
}

#[test]
fn the_same_seed_places_the_same_and_other_seeds_differ() {
    for mode in [ObjectsPose::Resting, ObjectsPose::Random] {
        let a = scene(mode, 7).object_poses(0);
        assert_eq!(a, scene(mode, 7).object_poses(0), "{mode:?}");
        let b = scene(mode, 8).object_poses(0);
        assert_ne!(a, b, "{mode:?}: seeds 7 and 8 placed alike");
        // The grasped can never moves.
        assert_eq!(a[0], b[0]);
    }
}

/// The poses of today's scene, captured before `--objects-pose` existed.
#[test]
fn upright_is_todays_scene() {
    let q = |z: f64, w: f64| [0.0, 0.0, z, w];
    let (box_z, drill_z) = if have_scans() {
        (0.111497, 0.026552)
    } else {
        (0.035, 0.033)
    };
    let can_z = if have_scans() { 0.07369 } else { 0.07 };
    let want = [
        (q(0.0, 1.0), [0.0, 0.0, can_z]),
        (
            q(0.21643961393810288, 0.9762960071199334),
            [0.13, -0.17, box_z],
        ),
        (
            q(-0.3420201433256687, 0.9396926207859084),
            [0.15, 0.17, drill_z],
        ),
    ];
    for seed in [0, 3] {
        for s in [
            SimScene::with_spec(&ycb_spec()).unwrap(),
            scene(ObjectsPose::Upright, seed),
        ] {
            let got: Vec<_> = s
                .object_poses(0)
                .iter()
                .map(|p| {
                    let r = p.rotation.coords;
                    let t = p.translation.vector;
                    ([r.x, r.y, r.z, r.w], [t.x, t.y, t.z])
                })
                .collect();
            assert_eq!(got, want);
        }
    }
    let builtin = SimScene::new().unwrap();
    let p = builtin.object_poses(0)[0];
    assert_eq!(p, Pose::translation(0.0, 0.0, 0.07));
    let placed = SimScene::with_placement(
        &SceneSpec::default(),
        Placement {
            mode: ObjectsPose::Resting,
            seed: 1,
        },
    )
    .unwrap();
    assert_eq!(placed.object_poses(0)[0], p, "the grasped can moved");
}
