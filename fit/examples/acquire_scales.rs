//! Hand acquisition from no prior across subjects' sizes: the WebXR hand at 0.9, 1.0 and 1.1×,
//! right and left, with its forearm and the built-in can, at several instants of the scripted
//! grasp, seen by the 8-camera rig with the capture sim's noise (edge artefacts) and the
//! daemon's flying-pixel filter, cropped to the workspace; `acquire::acquire_hand` fits the
//! default hand. Prints each acquisition's MPJPE against the rendered hand's joints; over
//! 30 mm counts as a wrong acquisition.
//!
//! `cargo run --release -p dexrig-fit --example acquire_scales -- [--points N]
//! [--refine-after F]`: the search's cloud of N points (default 3,000, the daemon's); with F,
//! each result is refined on the cloud F frames later (`acquire::refine_hand`), as the daemon
//! does with a search that lands some sets late. `--check-after C`: then, C frames later, the
//! result (followed there by `refine_hand`) is checked against a fresh search on that cloud
//! (`acquire::check_hand`), as the daemon does after each acquisition, and the better one
//! kept; the line shows the MPJPE kept and, in brackets, the tracked and found scores and the
//! MPJPE each had. Needs the WebXR hand (`$DEXRIG_DATA/hand` or `../shared/data/hand`).

use dexrig_fit::acquire::{
    acquire_hand, check_hand, explained_by, refine_hand, AcquireOptions, NoPace,
};
use dexrig_fit::hand::{default_hand, load_gltf_hand_file, HandPose, Side};
use dexrig_fit::joint::HandState;
use dexrig_fit::math::Pose;
use dexrig_fit::mesh::shapes::builtin;
use dexrig_fit::sdf::MeshSdf;
use dexrig_sim::grasp::{forearm_mesh, grasp_script, hand_with_forearm, GRASP_FRAMES};
use dexrig_sim::synth::SimRig;

/// A search must score this much better than the tracked hand to replace it (the daemon's).
const CHECK_MARGIN: f64 = 0.02;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::env::var_os("DEXRIG_DATA")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| std::path::PathBuf::from("../shared/data"));
    let can = builtin("cylinder").ok_or("no builtin cylinder")?;
    let can_sdf = MeshSdf::new(&can, "can")?;
    let arm = forearm_mesh();
    let args: Vec<String> = std::env::args().collect();
    // Refine on the cloud this many frames later, as the daemon does (its search runs off
    // the tracker's path and is some sets old when it lands).
    let later: usize = match args.iter().position(|a| a == "--refine-after") {
        Some(i) => args
            .get(i + 1)
            .ok_or("--refine-after needs frames")?
            .parse()?,
        None => 0,
    };
    let check: usize = match args.iter().position(|a| a == "--check-after") {
        Some(i) => args
            .get(i + 1)
            .ok_or("--check-after needs frames")?
            .parse()?,
        None => 0,
    };
    // Points of the search's cloud (the daemon's: 3,000).
    let cloud_points: usize = match args.iter().position(|a| a == "--points") {
        Some(i) => args.get(i + 1).ok_or("--points needs a count")?.parse()?,
        None => 3000,
    };
    let mut wrong = 0;
    let mut search_ms: Vec<f64> = Vec::new();
    let mut total = 0;
    for side in [Side::Right, Side::Left] {
        let file = match side {
            Side::Right => "hand/webxr_generic_hand_right.glb",
            Side::Left => "hand/webxr_generic_hand_left.glb",
        };
        let base = load_gltf_hand_file(&dir.join(file), side)?.0;
        for scale in [0.9, 1.0, 1.1] {
            let m = base.scaled(scale);
            let shaped = m.shaped(&[0.0; 10]);
            let script = grasp_script(&m, &shaped, &can_sdf, GRASP_FRAMES);
            let mut rig = SimRig::dexycb_like(3);
            rig.noise = Some(dexrig_sim::noise::D415Noise::with_edge_artifacts());
            rig.edge_step_m = 0.01;
            rig.budget = cloud_points;
            let mut line = format!("{side:?} {scale:.1}:");
            let o = AcquireOptions::default();
            let mut observe = |k: usize| {
                let pose = script.hand[k];
                let posed = m.pose(&shaped, &pose);
                let mut items = hand_with_forearm(&m, &shaped, &pose, &posed, &arm).to_vec();
                items.push(dexrig_fit::render::RenderItem {
                    vertices: can.vertices(),
                    faces: can.faces(),
                    pose: script.object[k],
                });
                let mut points = rig.observe_items(&items);
                dexrig_fit::cloud::crop_box(&mut points, &o.workspace_min, &o.workspace_max);
                let explained = explained_by(&points, &[(&can_sdf, script.object[k])], 0.012);
                (points, explained, posed.keypoints(&m))
            };
            for k0 in [0usize, 20, 40, 60, 90, 120] {
                let (points, explained, mut truth) = observe(k0);
                let mut hand = HandState::new(default_hand(side), &[0.0; 10], HandPose::default())?;
                let t0 = std::time::Instant::now();
                let mut got = acquire_hand(
                    &mut hand,
                    &points,
                    &Pose::identity(),
                    &explained,
                    &o,
                    &NoPace,
                );
                search_ms.push(t0.elapsed().as_secs_f64() * 1e3);
                let k = k0 + later;
                if later > 0 {
                    if let Ok(a) = got {
                        let (points, explained, t) = observe(k);
                        got = refine_hand(&mut hand, &points, &explained, a.pose, &o, &NoPace);
                        truth = t;
                    }
                }
                let mpjpe = |hand: &HandState, truth: &[dexrig_fit::math::Vec3; 21]| {
                    dexrig_fit::metrics::mpjpe(&hand.keypoints(), truth)
                };
                let mut k = k;
                let mut note = String::new();
                if check > 0 {
                    if let Ok(a) = got {
                        k += check;
                        let (points, explained, t) = observe(k);
                        truth = t;
                        if let Ok(r) =
                            refine_hand(&mut hand, &points, &explained, a.pose, &o, &NoPace)
                        {
                            let c = check_hand(
                                &mut hand,
                                &points,
                                &Pose::identity(),
                                &explained,
                                r.pose,
                                &o,
                                &NoPace,
                            );
                            if let Ok(c) = c {
                                hand.set_pose(c.tracked);
                                let et = mpjpe(&hand, &truth);
                                hand.set_pose(c.found.pose);
                                let ef = mpjpe(&hand, &truth);
                                let keep_found = c.found.score + CHECK_MARGIN < c.tracked_score
                                    && c.keypoint_gap_m > 0.02;
                                hand.set_pose(if keep_found { c.found.pose } else { c.tracked });
                                note = format!(
                                    " [tracked {:.3} {:.0} mm, found {:.3} {:.0} mm{}]",
                                    c.tracked_score,
                                    et * 1e3,
                                    c.found.score,
                                    ef * 1e3,
                                    if keep_found { ", switched" } else { "" }
                                );
                            }
                        }
                    }
                }
                let e = mpjpe(&hand, &truth);
                total += 1;
                match got {
                    Ok(_) => {
                        if e > 0.03 {
                            wrong += 1;
                        }
                        line += &format!(" f{k} {:.0}{note}", e * 1e3);
                    }
                    Err(err) => line += &format!(" f{k} ({err:?})"),
                }
            }
            println!("{line} (MPJPE mm)");
        }
    }
    search_ms.sort_by(f64::total_cmp);
    println!(
        "{wrong} of {total} acquisitions wrong (MPJPE > 30 mm); search {:.0} ms median",
        search_ms.get(search_ms.len() / 2).copied().unwrap_or(0.0)
    );
    Ok(())
}
