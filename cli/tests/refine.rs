//! `dexrig refine` end to end on synthetic BOP scenes the test writes itself: known poses,
//! perturbed estimates, an occluder, a missing model and a malformed row.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

use dexrig::bop_io::{
    read_estimates, write_depth_png, write_estimates, write_scene_camera, DepthImage, Estimate,
    SceneCamera,
};
use dexrig_fit::camera::{Camera, Intrinsics};
use dexrig_fit::math::{
    rotation_angle_between, rotation_row_major, translation_distance, Pose, Vec3,
};
use dexrig_fit::mesh::shapes::{box_mesh, builtin};
use dexrig_fit::mesh::{write_obj, Mesh};
use dexrig_fit::render::{render_depth, DepthImage as Rendered, RenderItem};
use dexrig_sim::noise::{D415Noise, Rng};

const DEPTH_SCALE_MM: f64 = 0.1;

fn write_ply_mm(path: &Path, mesh: &Mesh) {
    let mut s = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n",
        mesh.vertices().len(),
        mesh.faces().len()
    );
    for v in mesh.vertices() {
        s += &format!("{} {} {}\n", v.x * 1000.0, v.y * 1000.0, v.z * 1000.0);
    }
    for f in mesh.faces() {
        s += &format!("3 {} {} {}\n", f[0], f[1], f[2]);
    }
    std::fs::write(path, s).unwrap();
}

struct Scene {
    dir: std::path::PathBuf,
    truth: BTreeMap<(u32, u32), Pose>, // (im_id, obj_id) -> T_cam_obj
}

fn make_scene(root: &Path) -> Scene {
    let scene = root.join("000001");
    let models = root.join("models");
    std::fs::create_dir_all(scene.join("depth")).unwrap();
    std::fs::create_dir_all(&models).unwrap();
    let cracker = builtin("box").unwrap();
    let can = builtin("cylinder").unwrap();
    // Model 1 as OBJ in mm, model 2 as ASCII PLY in mm.
    write_obj(
        &cracker.scaled(1000.0, "mm").unwrap(),
        std::fs::File::create(models.join("obj_000001.obj")).unwrap(),
    )
    .unwrap();
    write_ply_mm(&models.join("obj_000002.ply"), &can);
    let k = Intrinsics::d415_640x480();
    let cam = Camera {
        serial: "bop".into(),
        intrinsics: k,
        pose: Pose::identity(),
    };
    let table_like = box_mesh(Vec3::new(1.5, 1.5, 0.01), 0.5); // a wall behind the objects
    let occluder = box_mesh(Vec3::new(0.03, 0.12, 0.03), 0.01); // a "finger" in front
    let mut truth = BTreeMap::new();
    let mut cams = BTreeMap::new();
    let mut rng = Rng::new(77);
    for im_id in 0..2u32 {
        let p1 = Pose::new(
            Vec3::new(-0.09, 0.02 * im_id as f64, 0.75),
            Vec3::new(0.4, 0.5 + 0.3 * im_id as f64, 0.1),
        );
        let p2 = Pose::new(
            Vec3::new(0.11, -0.03, 0.8),
            Vec3::new(1.2, 0.1, 0.2 * im_id as f64),
        );
        let wall = Pose::new(Vec3::new(0.0, 0.0, 0.95), Vec3::zeros());
        let finger = Pose::new(Vec3::new(-0.09, 0.0, 0.62), Vec3::new(0.0, 0.0, 0.3));
        let items = [
            RenderItem {
                vertices: cracker.vertices(),
                faces: cracker.faces(),
                pose: p1,
            },
            RenderItem {
                vertices: can.vertices(),
                faces: can.faces(),
                pose: p2,
            },
            RenderItem {
                vertices: table_like.vertices(),
                faces: table_like.faces(),
                pose: wall,
            },
            RenderItem {
                vertices: occluder.vertices(),
                faces: occluder.faces(),
                pose: finger,
            },
        ];
        let mut img = Rendered::empty(k.width, k.height);
        render_depth(&cam, &items, &mut img);
        D415Noise {
            quantum_m: 0.0,
            ..Default::default()
        }
        .apply(&mut img, k.fx, &mut rng);
        let data = img
            .data
            .iter()
            .map(|z| (f64::from(*z) * 1000.0 / DEPTH_SCALE_MM).round() as u16)
            .collect();
        let png = std::fs::File::create(scene.join(format!("depth/{im_id:06}.png"))).unwrap();
        write_depth_png(
            png,
            &DepthImage {
                width: k.width,
                height: k.height,
                data,
            },
        )
        .unwrap();
        cams.insert(
            im_id,
            SceneCamera {
                fx: k.fx,
                fy: k.fy,
                cx: k.cx,
                cy: k.cy,
                depth_scale_mm: DEPTH_SCALE_MM,
            },
        );
        truth.insert((im_id, 1), p1);
        truth.insert((im_id, 2), p2);
    }
    // Image 5 is listed but its depth file is missing.
    let k5 = cams[&0];
    cams.insert(5, k5);
    write_scene_camera(
        std::fs::File::create(scene.join("scene_camera.json")).unwrap(),
        &cams,
    )
    .unwrap();
    Scene { dir: scene, truth }
}

fn estimate(im_id: u32, obj_id: u32, pose: &Pose) -> Estimate {
    let t = pose.translation.vector * 1000.0;
    Estimate {
        scene_id: 1,
        im_id,
        obj_id,
        score: 0.9,
        r: rotation_row_major(pose),
        t_mm: [t.x, t.y, t.z],
        time_s: 0.05,
        line: 0,
    }
}

#[test]
fn refines_perturbed_estimates_and_reports_bad_rows() {
    let root = std::env::temp_dir().join(format!("dexrig-refine-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let scene = make_scene(&root);
    let mut rng = Rng::new(5);
    let mut rows = Vec::new();
    for (&(im_id, obj_id), truth) in &scene.truth {
        // 1 cm and 5° off, in random directions.
        let init = Pose::new(
            truth.translation.vector + rng.unit_vector() * 0.01,
            Vec3::zeros(),
        ) * Pose::rotation(rng.unit_vector() * 5f64.to_radians())
            * Pose::from_parts(Default::default(), truth.rotation);
        rows.push(estimate(im_id, obj_id, &init));
    }
    rows.push(estimate(0, 7, &Pose::identity())); // no such model
    rows.push(estimate(5, 1, &Pose::identity())); // no depth image
    rows.push(estimate(9, 1, &Pose::identity())); // not in scene_camera.json
    let input = root.join("in.csv");
    write_estimates(std::fs::File::create(&input).unwrap(), &rows).unwrap();
    // A malformed row: R with 8 values.
    let mut text = std::fs::read_to_string(&input).unwrap();
    text += "1,0,1,0.5,1 0 0 0 1 0 0 0,0 0 700,0.1\n";
    std::fs::write(&input, text).unwrap();

    let out = root.join("out.csv");
    let run = Command::new(env!("CARGO_BIN_EXE_dexrig"))
        .args(["refine", "--scene-dir"])
        .arg(&scene.dir)
        .arg("--models")
        .arg(root.join("models"))
        .arg("--estimates")
        .arg(&input)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert_eq!(
        run.status.code(),
        Some(1),
        "stdout {stdout}\nstderr {stderr}"
    );
    assert!(
        stderr.contains("obj_000007"),
        "missing model not named: {stderr}"
    );
    assert!(
        stderr.contains("000005.png"),
        "missing image not named: {stderr}"
    );
    assert!(
        stderr.contains("in.csv:8: field 'im_id': image 9 has no entry"),
        "{stderr}"
    );
    assert!(
        stderr.contains("in.csv:9: field 'R'"),
        "malformed row not named: {stderr}"
    );
    assert!(stdout.contains("refined 4 of 7"), "{stdout}");

    let refined = read_estimates(&out).unwrap();
    assert!(refined.errors.is_empty());
    assert_eq!(refined.estimates.len(), 7);
    for (row, input_row) in refined.estimates.iter().zip(&rows) {
        let pose = dexrig_fit::math::pose_from_rt(
            &row.r,
            &(Vec3::new(row.t_mm[0], row.t_mm[1], row.t_mm[2]) / 1000.0),
        );
        match scene.truth.get(&(row.im_id, row.obj_id)) {
            Some(truth) => {
                let dt = translation_distance(&pose, truth) * 1e3;
                let dr = rotation_angle_between(&pose, truth).to_degrees();
                // The cylinder's rotation about its axis is unobservable: check its axis only.
                let dr = if row.obj_id == 2 {
                    (pose.rotation * Vec3::z())
                        .angle(&(truth.rotation * Vec3::z()))
                        .to_degrees()
                } else {
                    dr
                };
                assert!(
                    dt < 2.0 && dr < 1.0,
                    "im {} obj {}: {dt:.2} mm {dr:.2} deg",
                    row.im_id,
                    row.obj_id
                );
                // The estimator's time plus the refinement's (never less; how much more
                // depends on the machine, so it is not asserted).
                assert!(row.time_s >= 0.05, "time must include the estimator's");
            }
            None => {
                assert_eq!(row.r, input_row.r, "unrefinable rows are written unchanged");
                assert_eq!(row.t_mm, input_row.t_mm);
            }
        }
    }
    // BOP wants one time per image.
    for a in &refined.estimates {
        for b in &refined.estimates {
            if a.im_id == b.im_id {
                assert_eq!(a.time_s, b.time_s);
            }
        }
    }
    std::fs::remove_dir_all(&root).ok();
}

#[test]
fn unreadable_inputs_fail_with_the_file_named() {
    let root = std::env::temp_dir().join(format!("dexrig-refine-bad-{}", std::process::id()));
    std::fs::create_dir_all(&root).unwrap();
    std::fs::write(
        root.join("in.csv"),
        "scene_id,im_id,obj_id,score,R,t,time\n",
    )
    .unwrap();
    let run = Command::new(env!("CARGO_BIN_EXE_dexrig"))
        .args(["refine", "--scene-dir"])
        .arg(root.join("nope"))
        .arg("--models")
        .arg(&root)
        .arg("--estimates")
        .arg(root.join("in.csv"))
        .arg("--out")
        .arg(root.join("out.csv"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(2));
    assert!(stderr.contains("scene_camera.json"), "{stderr}");
    std::fs::remove_dir_all(&root).ok();
}

/// The failure modes of real frames, reproduced in generated scenes (`dexrig bench refine`):
/// small and thin YCB objects on a table, glossy holes with the rim at the table's depth,
/// starts 2 cm / 10° off. Clean and glossy scenes end within 5 mm ADD-S in at least 95 % of the
/// trials, and nothing diverges; with a hand in front, the trials that still show half the
/// object do too.
#[test]
fn small_glossy_and_occluded_objects_refine_from_2cm_10deg() {
    let r = dexrig::bench_refine::run(&dexrig::bench_refine::RefineBenchOptions {
        trials: 2,
        seed: 7,
        ..Default::default()
    })
    .unwrap();
    eprintln!("{}", serde_json::to_string_pretty(&r.by_condition).unwrap());
    for c in ["clean", "glossy"] {
        let g = &r.by_condition[c];
        assert!(g.within_5mm_share >= 0.95, "{c}: {g:?}");
        assert_eq!(g.diverged, 0, "{c}: {g:?}");
    }
    let h = &r.by_condition["hand"];
    assert!(h.visible_half_within_5mm_share >= 0.9, "hand: {h:?}");
}
