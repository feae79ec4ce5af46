//! The daemon's hand search, in-process, on the very scene `dexrig bench accuracy` renders
//! ([`dexrig::scene_cloud`]): for each slot, the search's MPJPE against the rendered hand's
//! joints, its score, how far its fingers' direction and palm normal are off, and with
//! `--check-after C` a check of that result C slots later against a fresh search
//! (`acquire::check_hand`) after following it there (`acquire::refine_hand`).
//!
//! `cargo run --release -p dexrig --example search_scene -- [--hand-model default|webxr]
//! [--hand-scale S] [--side left|right] [--slots 0,4,8] [--check-after C] [--seed N]
//! [--model-scale K] [--sizes 0.9,1.0,1.1]`: K scales the tracker's model (as a known
//! subject size would); the search tries each size (`acquire::acquire_sized`).
//! Needs the data folder (`$DEXRIG_DATA` or `../shared/data`) for the WebXR hand and the scans.
#![allow(clippy::print_stdout)]

use anyhow::{anyhow, Context};
use dexrig::scene_cloud::SceneCloud;
use dexrig_capture::sim::{SceneSpec, SimHand, SimObjects};
use dexrig_fit::acquire::{acquire_sized, check_hand, refine_hand, NoPace};
use dexrig_fit::hand::{HandPose, Side};
use dexrig_fit::joint::HandState;
use dexrig_fit::math::Vec3;

fn arg<'a>(args: &'a [String], name: &str) -> Option<&'a str> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .map(String::as_str)
}

fn mpjpe_mm(h: &HandState, truth: &[Vec3; 21]) -> f64 {
    dexrig_fit::metrics::mpjpe(&h.keypoints(), truth) * 1e3
}

/// Degrees between the fingers' directions (wrist to middle MCP) and between the palm normals.
fn frame_errors_deg(a: &[Vec3; 21], b: &[Vec3; 21]) -> (f64, f64) {
    let frame = |k: &[Vec3; 21]| {
        (
            (k[9] - k[0]).normalize(),
            (k[5] - k[0]).cross(&(k[17] - k[0])).normalize(),
        )
    };
    let deg = |x: Vec3, y: Vec3| x.dot(&y).clamp(-1.0, 1.0).acos().to_degrees();
    let ((fa, na), (fb, nb)) = (frame(a), frame(b));
    (deg(fa, fb), deg(na, nb))
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let spec = SceneSpec {
        hand: SimHand::parse(arg(&args, "--hand-model").unwrap_or("webxr"))
            .ok_or_else(|| anyhow!("--hand-model: default or webxr"))?,
        hand_scale: arg(&args, "--hand-scale").unwrap_or("1.1").parse()?,
        side: match arg(&args, "--side").unwrap_or("right") {
            "right" => Side::Right,
            "left" => Side::Left,
            s => return Err(anyhow!("--side {s}: left or right")),
        },
        objects: SimObjects::Ycb,
        hand_leaves: false,
    };
    let slots: Vec<u64> = match arg(&args, "--slots") {
        Some(s) => s
            .split(',')
            .map(str::parse)
            .collect::<Result<_, _>>()
            .context("--slots")?,
        None => (0..=60).step_by(4).collect(),
    };
    let check: u64 = arg(&args, "--check-after").unwrap_or("0").parse()?;
    let seed: u64 = arg(&args, "--seed").unwrap_or("1").parse()?;
    let mut sc = SceneCloud::new(&spec, seed)?;
    let opts = sc.acquire_options();
    let table = sc.table();
    let (model, shape) = sc.tracker_hand();
    // `--model-scale K`: the tracker's model scaled by K (what a known subject size would give).
    let k: f64 = arg(&args, "--model-scale").unwrap_or("1").parse()?;
    let mut opts = opts;
    opts.hand_length_m *= k;
    let mut hand = HandState::with_shape(model.scaled(k), shape, HandPose::default())?;
    let base = *hand.shape();
    // `--sizes 0.9,1.0,1.1`: the search tries these sizes (acquire::acquire_sized).
    let sizes: Vec<f64> = match arg(&args, "--sizes") {
        Some(s) => s
            .split(',')
            .map(str::parse)
            .collect::<Result<_, _>>()
            .context("--sizes")?,
        None => vec![1.0],
    };
    let mut wrong = 0;
    for &slot in &slots {
        let c = sc.observe(slot);
        let mut line = format!("slot {slot:3}: ");
        hand.set_shape(&base);
        let t0 = std::time::Instant::now();
        let r = acquire_sized(
            &mut hand,
            &c.points,
            &table,
            &c.explained,
            &opts,
            &sizes,
            &NoPace,
        );
        line += &format!("{:.0} ms, ", t0.elapsed().as_secs_f64() * 1e3);
        match r {
            Err(e) => line += &format!("{e:?}"),
            Ok((a, scale)) => {
                line += &format!("scale {scale:.2}, ");
                let e = mpjpe_mm(&hand, &c.truth);
                if e > 30.0 {
                    wrong += 1;
                }
                let (fingers, normal) = frame_errors_deg(&hand.keypoints(), &c.truth);
                line += &format!(
                    "MPJPE {e:5.1} mm, score {:.3}, share {:.2}, RMS {:.1} mm, fingers {fingers:.0}° and palm normal {normal:.0}° off",
                    a.score,
                    a.inlier_share,
                    a.rms_m * 1e3
                );
                if check > 0 {
                    let later = sc.observe(slot + check);
                    match refine_hand(
                        &mut hand,
                        &later.points,
                        &later.explained,
                        a.pose,
                        &opts,
                        &NoPace,
                    ) {
                        Err(e) => line += &format!("; refined at {}: {e:?}", slot + check),
                        Ok(r) => {
                            let et = mpjpe_mm(&hand, &later.truth);
                            match check_hand(
                                &mut hand,
                                &later.points,
                                &table,
                                &later.explained,
                                r.pose,
                                &opts,
                                &NoPace,
                            ) {
                                Err(e) => line += &format!("; check: {e:?}"),
                                Ok(k) => {
                                    let ef = mpjpe_mm(&hand, &later.truth);
                                    line += &format!(
                                        "; at {}: tracked {:.3} ({et:.0} mm), search {:.3} ({ef:.0} mm), {:.0} mm apart",
                                        slot + check,
                                        k.tracked_score,
                                        k.found.score,
                                        k.keypoint_gap_m * 1e3
                                    );
                                }
                            }
                        }
                    }
                }
            }
        }
        println!("{line}");
    }
    println!("{wrong} of {} searches wrong (MPJPE > 30 mm)", slots.len());
    Ok(())
}
