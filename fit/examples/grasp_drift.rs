//! The default hand tracked frame to frame (`JointTracker`) on the scripted grasp of a WebXR
//! hand at 1.1× with its forearm and the built-in can, 8 D415-like cameras, 5,000 points a
//! frame, started from the rendered pose at frame 40: the in-process reference for the daemon's
//! `bench accuracy` (BENCHMARKS.md). Prints every 10th frame's MPJPE and the wrist's error in
//! the hand frame (x: wrist → middle MCP), then the mean.
//!
//! `cargo run --release -p dexrig-fit --example grasp_drift -- [--no-penetration]
//! [--penetration W] [--shape scale,palm,girth,f1,f2,f3,f4,f5] [--points N] [--no-forearm]
//! [--edges] [--edge-step M]`. `--edges` renders the capture sim's edge artefacts (flying
//! pixels, stereo shadows) and turns on the daemon's flying-pixel filter (1 cm;
//! `--edge-step 0` turns it off again). Prints the mean error per keypoint group (wrist, MCP,
//! PIP/DIP, tips) at the end. Needs the WebXR hand (`$DEXRIG_DATA/hand` or
//! `../shared/data/hand`).

use dexrig_fit::hand::{default_hand, load_gltf_hand_file, HandShape, Side};
use dexrig_fit::joint::{HandState, JointOptions, JointTracker, ObjectState};
use dexrig_fit::math::Vec3;
use dexrig_fit::mesh::shapes::builtin;
use dexrig_fit::sdf::MeshSdf;
use dexrig_sim::grasp::{forearm_mesh, grasp_script, hand_with_forearm, GRASP_FRAMES};
use dexrig_sim::synth::SimRig;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let dir = std::env::var_os("DEXRIG_DATA")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| std::path::PathBuf::from("../shared/data"));
    let path = dir.join("hand/webxr_generic_hand_right.glb");
    let m = load_gltf_hand_file(&path, Side::Right)?.0.scaled(1.1);
    let shaped = m.shaped(&[0.0; 10]);
    let can = builtin("cylinder").ok_or("no builtin cylinder")?;
    let can_sdf = MeshSdf::new(&can, "can")?;
    let grid = dexrig_fit::grid::SdfGrid::new(&can_sdf, "can", 0.002, 0.02)?;
    let script = grasp_script(&m, &shaped, &can_sdf, GRASP_FRAMES);
    let arm = forearm_mesh();
    let no_arm = args.iter().any(|a| a == "--no-forearm");
    let mut shape = HandShape::default();
    if let Some(i) = args.iter().position(|a| a == "--shape") {
        let x: Vec<f64> = args
            .get(i + 1)
            .ok_or("--shape needs 8 values")?
            .split(',')
            .map(str::parse)
            .collect::<Result<_, _>>()?;
        if x.len() != 8 {
            return Err(
                "--shape needs 8 values: scale,palm,girth,thumb,index,middle,ring,pinky".into(),
            );
        }
        shape.scale = x[0];
        shape.palm = x[1];
        shape.girth = x[2];
        shape.fingers.copy_from_slice(&x[3..8]);
    }
    let mut opts = JointOptions::default();
    if args.iter().any(|a| a == "--no-penetration") {
        opts.weights.penetration = 0.0;
    }
    if let Some(i) = args.iter().position(|a| a == "--penetration") {
        opts.weights.penetration = args
            .get(i + 1)
            .ok_or("--penetration needs a weight")?
            .parse()?;
    }
    let mut rig = SimRig::dexycb_like(7);
    rig.budget = match args.iter().position(|a| a == "--points") {
        Some(i) => args.get(i + 1).ok_or("--points needs a count")?.parse()?,
        None => 5000,
    };
    if args.iter().any(|a| a == "--edges") {
        // The capture sim's noise, and the daemon's flying-pixel filter.
        rig.noise = Some(dexrig_sim::noise::D415Noise::with_edge_artifacts());
        rig.edge_step_m = 0.01;
    }
    if let Some(i) = args.iter().position(|a| a == "--edge-step") {
        rig.edge_step_m = args.get(i + 1).ok_or("--edge-step needs metres")?.parse()?;
    }
    let start = 40;
    let hs = HandState::with_shape(default_hand(Side::Right), &shape, script.hand[start])?;
    let objs = vec![ObjectState {
        sdf: &can_sdf,
        grid: Some(&grid),
        pose: script.object[start],
    }];
    let mut t = JointTracker::new(hs, objs, opts);
    let mut sum = 0.0;
    let mut n = 0.0;
    let mut deepest = 0.0_f64;
    let mut groups = [0.0_f64; 4];
    let mut counts = [0.0_f64; 4];
    for k in start..200 {
        let pose = script.hand[k];
        let posed = m.pose(&shaped, &pose);
        let mut items = hand_with_forearm(&m, &shaped, &pose, &posed, &arm).to_vec();
        if no_arm {
            items.truncate(1);
        }
        items.push(dexrig_fit::render::RenderItem {
            vertices: can.vertices(),
            faces: can.faces(),
            pose: script.object[k],
        });
        let mut points = rig.observe_items(&items);
        dexrig_fit::cloud::crop_box(
            &mut points,
            &Vec3::new(-0.35, -0.35, 0.005),
            &Vec3::new(0.35, 0.35, 0.5),
        );
        t.update(&points);
        // The deepest hand vertex inside the can (m).
        let inv = t.objects[0].pose.inverse();
        let depth = t
            .hand
            .posed
            .vertices
            .iter()
            .filter_map(|v| {
                let q = inv.transform_point(&(*v).into()).coords;
                can_sdf
                    .closest_within(&q, 0.03)
                    .filter(|c| c.inside)
                    .map(|c| c.distance)
            })
            .fold(0.0_f64, f64::max);
        deepest = deepest.max(depth);
        let truth = posed.keypoints(&m);
        let est = t.hand.keypoints();
        let mpjpe = est
            .iter()
            .zip(&truth)
            .map(|(a, b)| (a - b).norm())
            .sum::<f64>()
            / 21.0;
        sum += mpjpe;
        n += 1.0;
        // Per group: wrist, MCP (incl. thumb CMC), PIP/DIP, tips (DexYCB order).
        for (j, (a, b)) in est.iter().zip(&truth).enumerate() {
            let g = match j {
                0 => 0,
                _ if (j - 1) % 4 == 0 => 1,
                _ if (j - 1) % 4 == 3 => 3,
                _ => 2,
            };
            groups[g] += (a - b).norm();
            counts[g] += 1.0;
        }
        if k % 10 == 0 {
            let w = posed.rotations[0].transpose() * (est[0] - truth[0]) * 1e3;
            println!(
                "frame {k}: MPJPE {:.1} mm, wrist off by [{:.0} {:.0} {:.0}] mm (hand frame)",
                mpjpe * 1e3,
                w.x,
                w.y,
                w.z
            );
        }
    }
    println!(
        "mean MPJPE over frames {start}–199: {:.1} mm; deepest hand vertex inside the can: {:.1} mm",
        sum / n * 1e3,
        deepest * 1e3
    );
    println!(
        "mean error by group: wrist {:.1}, MCP {:.1}, PIP/DIP {:.1}, tips {:.1} mm",
        groups[0] / counts[0] * 1e3,
        groups[1] / counts[1] * 1e3,
        groups[2] / counts[2] * 1e3,
        groups[3] / counts[3] * 1e3
    );
    Ok(())
}
