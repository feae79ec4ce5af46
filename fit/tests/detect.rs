//! The global detector on scenes with known truth: the model's own samples (the pose must come
//! back exactly), rendered table-top scenes with objects lying on their sides and touching, a
//! symmetric object, evidence against wrong poses, and thread-count independence.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use dexrig_fit::camera::{Camera, Intrinsics};
use dexrig_fit::detect::scene::SceneOptions;
use dexrig_fit::detect::{
    detect, detect_objects, verify, vote, DetectParams, DetectScene, PpfModel, Target,
};
use dexrig_fit::freespace::DepthView;
use dexrig_fit::math::{Pose, Vec3};
use dexrig_fit::mesh::{shapes, Mesh};
use dexrig_fit::metrics::add_s;
use dexrig_fit::render::{render_depth, DepthImage, RenderItem};
use dexrig_fit::rng::Rng;
use dexrig_fit::sdf::MeshSdf;
use dexrig_fit::solver::{solve_lm_schedule, LmOptions};
use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion};

fn pose(t: [f64; 3], roll: f64, pitch: f64, yaw: f64) -> Pose {
    Pose::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_euler_angles(roll, pitch, yaw),
    )
}

/// A camera 0.85 m from the table's centre, looking down at 45° (world z up, table top z = 0).
fn camera() -> Camera {
    let eye = Vec3::new(0.0, -0.6, 0.6);
    let z = (-eye).normalize();
    let x = z.cross(&Vec3::z()).normalize();
    let y = z.cross(&x);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    Camera {
        serial: "test".into(),
        intrinsics: Intrinsics::d415_640x480(),
        pose: Pose::from_parts(Translation3::from(eye), UnitQuaternion::from(r)),
    }
}

fn table() -> Mesh {
    shapes::box_mesh(Vec3::new(1.2, 1.2, 0.02), 0.1)
}

/// Renders the table and `objects` and returns the depth in mm (with Gaussian noise of
/// `noise_m` standard deviation).
fn render(cam: &Camera, objects: &[(&Mesh, Pose)], noise_m: f64, seed: u64) -> Vec<u16> {
    let t = table();
    let mut items = vec![RenderItem {
        vertices: t.vertices(),
        faces: t.faces(),
        pose: pose([0.0, 0.0, -0.01], 0.0, 0.0, 0.0),
    }];
    for (m, p) in objects {
        items.push(RenderItem {
            vertices: m.vertices(),
            faces: m.faces(),
            pose: *p,
        });
    }
    let mut img = DepthImage::empty(cam.intrinsics.width, cam.intrinsics.height);
    render_depth(cam, &items, &mut img);
    let mut rng = Rng::new(seed);
    img.data
        .iter()
        .map(|&z| {
            if z > 0.0 {
                ((f64::from(z) + noise_m * rng.gaussian()) * 1000.0).round() as u16
            } else {
                0
            }
        })
        .collect()
}

fn view<'a>(cam: &'a Camera, depth: &'a [u16]) -> DepthView<'a> {
    DepthView {
        camera: cam,
        depth,
        stride_px: cam.intrinsics.width as usize,
        unit_m: 0.001,
    }
}

/// The cracker-box-sized box and the can-sized cylinder.
fn box_and_can() -> (Mesh, Mesh) {
    (
        shapes::builtin("box").unwrap(),
        shapes::builtin("cylinder").unwrap(),
    )
}

#[test]
fn voting_on_the_models_own_samples_finds_the_pose_exactly() {
    let (bx, _) = box_and_can();
    let params = DetectParams::default();
    let model = PpfModel::build(&bx, "box", &params).unwrap();
    let sdf = MeshSdf::new(&bx, "box").unwrap();
    for truth in [
        pose([0.1, -0.05, 0.6], 0.3, -0.7, 2.1),
        pose([-0.2, 0.3, 1.0], 2.9, 0.1, -1.0),
    ] {
        let scene = DetectScene {
            views: Vec::new(),
            points: model
                .points()
                .iter()
                .map(|p| truth.transform_point(&(*p).into()).coords)
                .collect(),
            normals: model.normals().iter().map(|n| truth.rotation * n).collect(),
            plane: None,
            plane_m: 0.0,
            explained: Vec::new(),
        };
        let clusters = vote::vote(&model, &scene, &params);
        let top = clusters.first().expect("a hypothesis");
        // The box has four rotations onto itself: ADD-S, and the angle to the nearest of them.
        // The vote itself (α the mean of the peak cell's votes, which can hold a stray pair
        // of like features) is within a millimetre; refined on the points, it is exact.
        let e = add_s(&sdf, &top.pose, &truth);
        assert!(e < 1e-3, "voted: ADD-S {:.3} mm from the truth", e * 1e3);
        let refined = solve_lm_schedule(
            &sdf,
            &top.pose,
            &scene.points,
            &LmOptions::default(),
            &params.gates_m,
        );
        let top = vote::Hypothesis {
            pose: refined.pose,
            ..*top
        };
        let e = add_s(&sdf, &top.pose, &truth);
        assert!(e < 1e-6, "refined: ADD-S {:.6} mm from the truth", e * 1e3);
        let nearest = [Vec3::x(), Vec3::y(), Vec3::z()]
            .iter()
            .map(|a| {
                truth.rotation
                    * UnitQuaternion::from_axis_angle(
                        &nalgebra::Unit::new_normalize(*a),
                        std::f64::consts::PI,
                    )
            })
            .chain([truth.rotation])
            .map(|r| r.angle_to(&top.pose.rotation))
            .fold(f64::INFINITY, f64::min);
        assert!(
            nearest < 1e-6,
            "{nearest} rad from the nearest symmetric pose"
        );
        // The peak stands out: the runner-up cluster has far fewer votes.
        if let Some(second) = clusters.get(1) {
            assert!(second.votes < 0.5 * top.votes, "{top:?} vs {second:?}");
        }
    }
}

#[test]
fn objects_lying_on_their_sides_and_touching_are_found_on_rendered_depth() {
    let (bx, can) = box_and_can();
    let cam = camera();
    // The box lies on its wide face, turned; the can lies on its side against it.
    let box_pose = pose([0.05, 0.02, 0.035], 0.0, 0.0, 0.5);
    let can_pose = pose([-0.07, -0.13, 0.051], std::f64::consts::FRAC_PI_2, 0.0, 0.4);
    let depth = render(&cam, &[(&bx, box_pose), (&can, can_pose)], 0.0015, 7);
    let views = [view(&cam, &depth)];
    let scene = DetectScene::from_views(&views, &SceneOptions::default());
    let plane = scene.plane.expect("the table found");
    assert!(plane.distance(&Vec3::zeros()).abs() < 0.003, "{plane:?}");
    assert!(plane.normal.z > 0.99, "{plane:?}");
    let params = DetectParams::default();
    for (mesh, truth, name) in [(&bx, box_pose, "box"), (&can, can_pose, "can")] {
        let model = PpfModel::build(mesh, name, &params).unwrap();
        let sdf = MeshSdf::new(mesh, name).unwrap();
        let found = detect(&model, &sdf, &scene, &params);
        let best = found
            .first()
            .unwrap_or_else(|| panic!("{name}: nothing detected"));
        let e = add_s(&sdf, &best.pose, &truth);
        assert!(
            e < 0.003,
            "{name}: ADD-S {:.1} mm (diameter {:.0} mm): {best:?}",
            e * 1e3,
            model.diameter() * 1e3
        );
        assert!(best.score > 0.5, "{name}: {best:?}");
    }
}

#[test]
fn a_wrong_pose_shows_in_the_evidence() {
    let (bx, _) = box_and_can();
    let cam = camera();
    let truth = pose([0.0, 0.0, 0.035], 0.0, 0.0, 0.3);
    let depth = render(&cam, &[(&bx, truth)], 0.0, 1);
    let views = [view(&cam, &depth)];
    let scene = DetectScene::from_views(&views, &SceneOptions::default());
    let params = DetectParams::default();
    let model = PpfModel::build(&bx, "box", &params).unwrap();
    let sdf = MeshSdf::new(&bx, "box").unwrap();
    let right = verify(&model, &sdf, &truth, &scene, &params);
    assert!(right.accepted_without_fit(&params), "{right:?}");
    // 40 mm off along the table, and stood on its end (tilted 90°, sunk into the table).
    let shifted = pose([0.04, 0.0, 0.035], 0.0, 0.0, 0.3);
    let stood = truth * pose([0.0, 0.0, 0.0], std::f64::consts::FRAC_PI_2, 0.0, 0.0);
    for wrong in [shifted, stood] {
        let ev = verify(&model, &sdf, &wrong, &scene, &params);
        assert!(
            ev.rank() < 0.7 * right.rank() && !ev.accepted_without_fit(&params),
            "wrong {ev:?}\nright {right:?}"
        );
    }
}

#[test]
fn detection_is_the_same_for_any_thread_count() {
    let (bx, _) = box_and_can();
    let cam = camera();
    let truth = pose([0.03, -0.02, 0.105], std::f64::consts::FRAC_PI_2, 0.0, -0.6);
    let depth = render(&cam, &[(&bx, truth)], 0.002, 3);
    let views = [view(&cam, &depth)];
    let params = DetectParams::default();
    let model = PpfModel::build(&bx, "box", &params).unwrap();
    let sdf = MeshSdf::new(&bx, "box").unwrap();
    let run = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                let scene = DetectScene::from_views(&views, &SceneOptions::default());
                detect(&model, &sdf, &scene, &params)
            })
    };
    let (a, b) = (run(1), run(3));
    assert!(!a.is_empty());
    assert_eq!(a, b);
}

#[test]
fn objects_detected_together_do_not_share_depth() {
    // A thin marker-like rod lies beside the can: alone, the rod fits as well onto a strip of
    // the can's side as onto itself; detected together, the can takes its own depth first and
    // the rod is found where it lies.
    let (_, can) = box_and_can();
    let rod = shapes::cylinder_mesh(0.009, 0.12, 24, 4);
    let cam = camera();
    let can_pose = pose([0.1, 0.05, 0.07], 0.0, 0.0, 0.0);
    let rod_pose = pose([-0.08, -0.05, 0.009], std::f64::consts::FRAC_PI_2, 0.0, 0.7);
    let depth = render(&cam, &[(&can, can_pose), (&rod, rod_pose)], 0.001, 5);
    let views = [view(&cam, &depth)];
    let params = DetectParams::default();
    let can_model = PpfModel::build(&can, "can", &params).unwrap();
    let can_sdf = MeshSdf::new(&can, "can").unwrap();
    let rod_model = PpfModel::build(&rod, "rod", &params).unwrap();
    let rod_sdf = MeshSdf::new(&rod, "rod").unwrap();
    let mut scene = DetectScene::from_views(&views, &SceneOptions::default());
    let targets = [
        Target {
            model: &rod_model,
            sdf: &rod_sdf,
            instances: 1,
        },
        Target {
            model: &can_model,
            sdf: &can_sdf,
            instances: 1,
        },
    ];
    let found = detect_objects(&targets, &mut scene, &params);
    for ((d, truth), name) in found.iter().zip([rod_pose, can_pose]).zip(["rod", "can"]) {
        let sdf = if name == "rod" { &rod_sdf } else { &can_sdf };
        let best = d.first().unwrap_or_else(|| panic!("{name}: not found"));
        let e = add_s(sdf, &best.pose, &truth);
        assert!(e < 0.003, "{name}: ADD-S {:.1} mm: {best:?}", e * 1e3);
    }
    // What the can explains is set apart: its pixels, and no voting point left on it.
    assert!(scene.explained.iter().flatten().any(|e| *e));
    let inv = can_pose.inverse();
    assert!(scene.points.iter().all(|p| {
        can_sdf
            .closest_within(&inv.transform_point(&(*p).into()).coords, 0.005)
            .is_none()
    }));
}
