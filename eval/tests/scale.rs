#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Cost at the scale of real recordings (8k-vertex model, thousands of frames); ignored by
//! default: `cargo test -p dexrig-eval --release --test scale -- --ignored --nocapture`.

use std::time::Instant;

use dexrig_eval::{
    diameter_m, evaluate_object, symmetries_continuous, symmetries_none, CameraSpec, NoDepth,
    ObjectFrame, ObjectModel,
};
use dexrig_fit::math::{look_at, Vec3};
use dexrig_fit::mesh::shapes::cylinder_mesh;
use dexrig_fit::rng::Rng;

#[test]
#[ignore = "timing"]
fn eight_thousand_vertices_three_thousand_frames() {
    let mesh = cylinder_mesh(0.04, 0.12, 200, 36);
    let points: Vec<[f64; 3]> = mesh.vertices().iter().map(|v| [v.x, v.y, v.z]).collect();
    eprintln!("{} vertices", points.len());
    let t = Instant::now();
    let d = diameter_m(&points);
    eprintln!("diameter {d:.4} m in {:.2} s", t.elapsed().as_secs_f64());
    let pose = look_at(&Vec3::new(0.7, 0.0, 0.4), &Vec3::zeros(), &Vec3::z());
    let q = pose.rotation.quaternion().coords;
    let cam = CameraSpec {
        serial: "c".into(),
        fx: 613.0,
        fy: 613.0,
        cx: 319.5,
        cy: 239.5,
        width: 640,
        height: 480,
        t_world_camera: [q[0], q[1], q[2], q[3], 0.7, 0.0, 0.4],
    };
    let mut rng = Rng::new(1);
    let frames: Vec<ObjectFrame> = (0..3000)
        .map(|i| {
            let (x, y) = (rng.range(-0.1, 0.1), rng.range(-0.1, 0.1));
            let a = rng.range(-0.05, 0.05);
            ObjectFrame {
                frame_slot: i,
                est: [
                    a.sin(),
                    0.0,
                    0.0,
                    a.cos(),
                    x + rng.gaussian() * 0.005,
                    y,
                    0.06,
                ],
                gt: [0.0, 0.0, 0.0, 1.0, x, y, 0.06],
            }
        })
        .collect();
    for (what, symmetries) in [
        ("no symmetry", symmetries_none()),
        (
            "continuous (315)",
            symmetries_continuous([0.0, 0.0, 1.0], [0.0; 3]),
        ),
    ] {
        let model = ObjectModel {
            points: points.clone(),
            faces: mesh.faces().to_vec(),
            diameter_m: d,
            symmetries,
        };
        let t = Instant::now();
        let e = evaluate_object(&model, std::slice::from_ref(&cam), &frames, &NoDepth).unwrap();
        eprintln!(
            "{what}: {} frames in {:.2} s (ADD-S {:.2} mm, AR_MSSD {:.3})",
            frames.len(),
            t.elapsed().as_secs_f64(),
            e.report.add_s_mm,
            e.report.mssd_recall
        );
    }
}

#[test]
#[ignore = "timing"]
fn per_metric_cost() {
    use dexrig_eval::{PreparedModel, Rigid};
    let mesh = cylinder_mesh(0.04, 0.12, 200, 36);
    let points: Vec<[f64; 3]> = mesh.vertices().iter().map(|v| [v.x, v.y, v.z]).collect();
    let model = ObjectModel {
        diameter_m: diameter_m(&points),
        points,
        faces: mesh.faces().to_vec(),
        symmetries: symmetries_continuous([0.0, 0.0, 1.0], [0.0; 3]),
    };
    let pm = PreparedModel::new(&model).unwrap();
    let gt = Rigid::from_pose7(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.06]).unwrap();
    let est = Rigid::from_pose7(&[0.025, 0.0, 0.0, 1.0, 0.005, 0.0, 0.06]).unwrap();
    let n = 100;
    let t = Instant::now();
    for _ in 0..n {
        std::hint::black_box(pm.add_s_m(&est, &gt));
    }
    eprintln!("add_s {:.2} ms", t.elapsed().as_secs_f64() * 1e3 / n as f64);
    let t = Instant::now();
    for _ in 0..n {
        std::hint::black_box(pm.add_m(&est, &gt));
    }
    eprintln!("add {:.3} ms", t.elapsed().as_secs_f64() * 1e3 / n as f64);
    let t = Instant::now();
    for _ in 0..n {
        std::hint::black_box(pm.mssd_m(&est, &gt));
    }
    eprintln!("mssd {:.2} ms", t.elapsed().as_secs_f64() * 1e3 / n as f64);
    let cam = CameraSpec {
        serial: "c".into(),
        fx: 613.0,
        fy: 613.0,
        cx: 319.5,
        cy: 239.5,
        width: 640,
        height: 480,
        t_world_camera: [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.7],
    };
    let t = Instant::now();
    for _ in 0..n {
        std::hint::black_box(pm.mspd_px(&cam, &est, &gt).unwrap());
    }
    eprintln!("mspd {:.2} ms", t.elapsed().as_secs_f64() * 1e3 / n as f64);
}
