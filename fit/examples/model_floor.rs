//! The model-mismatch floor of hand MPJPE: how close the default hand's 21 keypoints can come
//! to the WebXR hand's own joints when the default hand is fitted, shape and pose, to the WebXR
//! hand's complete, noise-free surface (every vertex, no camera, no occlusion, no forearm).
//! Eight poses from the scripted grasp (`grasp::grasp_script`), each started from the rendered
//! pose; `calibrate::estimate_shape` solves the shape and the eight poses jointly. Whatever
//! error is left is the two skeletons' conventions (where each puts a joint inside the skin),
//! which no depth tracker can see. BENCHMARKS.md quotes it next to `bench accuracy`.
//!
//! `cargo run --release -p dexrig-fit --example model_floor -- [--scale S] [--fixed]
//! [--model-scale K] [--scale-and-fingers]`. `--scale S`: the WebXR hand's size (default 1.1,
//! the benchmark's subject). `--fixed`: no shape estimate (the default shape, poses refined
//! alone); `--model-scale K`: the default hand at scale K, nothing else estimated;
//! `--scale-and-fingers`: the estimate without its palm-length and girth parameters. Prints
//! the two skeletons' bone lengths first. Needs the WebXR hand (`$DEXRIG_DATA/hand` or
//! `../shared/data/hand`).

use dexrig_fit::calibrate::{estimate_shape, ShapeOptions, ShapeSet};
use dexrig_fit::hand::{default_hand, load_gltf_hand_file, HandShape, Side};
use dexrig_fit::joint::HandState;
use dexrig_fit::mesh::shapes::builtin;
use dexrig_fit::sdf::MeshSdf;
use dexrig_sim::grasp::{grasp_script, GRASP_FRAMES};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let scale: f64 = match args.iter().position(|a| a == "--scale") {
        Some(i) => args.get(i + 1).ok_or("--scale needs a value")?.parse()?,
        None => 1.1,
    };
    let fixed = args.iter().any(|a| a == "--fixed");
    let model_scale: Option<f64> = match args.iter().position(|a| a == "--model-scale") {
        Some(i) => Some(
            args.get(i + 1)
                .ok_or("--model-scale needs a value")?
                .parse()?,
        ),
        None => None,
    };
    let dir = std::env::var_os("DEXRIG_DATA")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| std::path::PathBuf::from("../shared/data"));
    let path = dir.join("hand/webxr_generic_hand_right.glb");
    let m = load_gltf_hand_file(&path, Side::Right)?.0.scaled(scale);
    let shaped = m.shaped(&[0.0; 10]);
    let can = builtin("cylinder").ok_or("no builtin cylinder")?;
    let can_sdf = MeshSdf::new(&can, "can")?;
    let script = grasp_script(&m, &shaped, &can_sdf, GRASP_FRAMES);
    let frames: Vec<usize> = (0..8).map(|k| 40 + k * 20).collect();
    let sets: Vec<ShapeSet> = frames
        .iter()
        .map(|&k| ShapeSet {
            points: m.pose(&shaped, &script.hand[k]).vertices,
            pose: script.hand[k],
        })
        .collect();
    let model = default_hand(Side::Right);
    // The two skeletons side by side at the first set's pose (the default hand unshaped).
    {
        let truth = m.pose(&shaped, &script.hand[frames[0]]).keypoints(&m);
        let kp =
            HandState::with_shape(model.clone(), &HandShape::default(), sets[0].pose)?.keypoints();
        for (name, a, b) in [
            ("wrist–thumb CMC", 0, 1),
            ("wrist–index MCP", 0, 5),
            ("wrist–middle MCP", 0, 9),
            ("wrist–pinky MCP", 0, 17),
            ("index MCP–pinky MCP", 5, 17),
            ("thumb CMC–MCP", 1, 2),
            ("thumb MCP–IP", 2, 3),
            ("thumb IP–tip", 3, 4),
            ("middle MCP–PIP", 9, 10),
            ("middle PIP–DIP", 10, 11),
            ("middle DIP–tip", 11, 12),
        ] {
            println!(
                "{name}: WebXR {:.1} mm, default {:.1} mm",
                (truth[a] - truth[b]).norm() * 1e3,
                (kp[a] - kp[b]).norm() * 1e3
            );
        }
    }
    let mut opts = ShapeOptions::default();
    if fixed {
        opts.scale_bounds = (1.0, 1.0);
        opts.finger_bounds = (1.0, 1.0);
        opts.palm_bounds = (1.0, 1.0);
        opts.girth_bounds = (1.0, 1.0);
    }
    let mut start = HandShape::default();
    if let Some(k) = model_scale {
        opts.scale_bounds = (k, k);
        opts.finger_bounds = (1.0, 1.0);
        opts.palm_bounds = (1.0, 1.0);
        opts.girth_bounds = (1.0, 1.0);
        start.scale = k;
    }
    if args.iter().any(|a| a == "--scale-and-fingers") {
        opts.palm_bounds = (1.0, 1.0);
        opts.girth_bounds = (1.0, 1.0);
    }
    let est = estimate_shape(&model, &start, &sets, &opts)?;
    let s = &est.shape;
    println!(
        "shape: scale {:.3}, palm {:.3}, girth {:.3}, fingers {:.3?}; energy {:.2e} -> {:.2e} m²",
        s.scale, s.palm, s.girth, s.fingers, est.energy_before, est.energy_after
    );
    let mut groups = [0.0_f64; 4];
    let mut counts = [0.0_f64; 4];
    let mut total = 0.0;
    for (set, (&k, pose)) in frames.iter().zip(&est.poses).enumerate() {
        let truth = m.pose(&shaped, &script.hand[k]).keypoints(&m);
        let hs = HandState::with_shape(model.clone(), s, *pose)?;
        let kp = hs.keypoints();
        let mut sum = 0.0;
        for (j, (a, b)) in kp.iter().zip(&truth).enumerate() {
            let g = match j {
                0 => 0,
                _ if (j - 1) % 4 == 0 => 1,
                _ if (j - 1) % 4 == 3 => 3,
                _ => 2,
            };
            let e = (a - b).norm();
            groups[g] += e;
            counts[g] += 1.0;
            sum += e;
        }
        total += sum / 21.0;
        println!("set {set} (frame {k}): MPJPE {:.1} mm", sum / 21.0 * 1e3);
    }
    println!(
        "floor: MPJPE {:.1} mm; by group: wrist {:.1}, MCP {:.1}, PIP/DIP {:.1}, tips {:.1} mm",
        total / frames.len() as f64 * 1e3,
        groups[0] / counts[0] * 1e3,
        groups[1] / counts[1] * 1e3,
        groups[2] / counts[2] * 1e3,
        groups[3] / counts[3] * 1e3
    );
    Ok(())
}
