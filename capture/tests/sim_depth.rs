//! With noise off, simulated depth of a known plane and a known box matches the analytic depth.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use dexrig_fit::camera::{Camera, Intrinsics};
use dexrig_fit::math::{look_at, Pose, Vec3};
use dexrig_fit::mesh::shapes::box_mesh;
use dexrig_fit::render::{render_depth, DepthImage, RenderItem};
use dexrig_sim::synth::{table_mesh, table_pose};

#[test]
fn plane_and_box_match_analytic_depth() {
    // A camera 0.8 m above the table looking straight down; a 0.1 m cube on the table.
    let k = Intrinsics::d415_640x480();
    let cam = Camera {
        serial: "t".into(),
        intrinsics: k,
        pose: look_at(&Vec3::new(0.0, 0.0, 0.8), &Vec3::zeros(), &Vec3::y()),
    };
    let table = table_mesh();
    let cube = box_mesh(Vec3::new(0.1, 0.1, 0.1), 0.02);
    let items = [
        RenderItem {
            vertices: table.vertices(),
            faces: table.faces(),
            pose: table_pose(),
        },
        RenderItem {
            vertices: cube.vertices(),
            faces: cube.faces(),
            pose: Pose::translation(0.0, 0.0, 0.05),
        },
    ];
    let mut img = DepthImage::empty(k.width, k.height);
    render_depth(&cam, &items, &mut img);
    let (mut on_box, mut on_table) = (0, 0);
    for v in 0..k.height {
        for u in 0..k.width {
            let z = f64::from(img.data[(v * k.width + u) as usize]);
            // Where does this pixel's ray hit? x, y at the cube's top (z = 0.7 from the camera).
            let ray = k.back_project(f64::from(u), f64::from(v), 1.0);
            let at_top = ray * 0.7;
            let inside_top = at_top.x.abs() < 0.0499 && at_top.y.abs() < 0.0499;
            let at_table = ray * 0.8;
            let outside_box = at_table.x.abs() > 0.0501 || at_table.y.abs() > 0.0501;
            if inside_top {
                assert!((z - 0.7).abs() < 1e-5, "pixel ({u},{v}) box top: {z}");
                on_box += 1;
            } else if outside_box && (at_top.x.abs() > 0.0501 || at_top.y.abs() > 0.0501) {
                assert!((z - 0.8).abs() < 1e-5, "pixel ({u},{v}) table: {z}");
                on_table += 1;
            }
        }
    }
    assert!(on_box > 5000 && on_table > 100_000, "{on_box} {on_table}");
}

/// The sim source's D415 noise: same seed → same frame; the holes it adds (beyond the exact
/// render's) lie within a shadow band of a depth discontinuity of the exact frame.
#[test]
fn sim_noise_is_seeded_and_its_holes_sit_at_depth_edges() {
    use dexrig_capture::sim::SimSource;
    use dexrig_capture::Source;
    let frame = |noise: bool, seed: u64| {
        let mut s = SimSource::new(2, 30.0, noise, seed).unwrap();
        let info = s.info();
        let mut out = vec![0u16; (info.width * info.height) as usize];
        s.next_frame(150, &mut out).unwrap();
        (info.width as usize, info.height as usize, out)
    };
    let (w, h, exact) = frame(false, 1);
    let (_, _, a) = frame(true, 1);
    assert_eq!(a, frame(true, 1).2, "same seed, different frame");
    assert_ne!(a, frame(true, 2).2, "the seed does nothing");
    // Pixels of the exact frame within 17 px (the widest shadow + 1) of a > 2 cm step.
    let mut near_edge = vec![false; w * h];
    for y in 0..h {
        for x in 0..w {
            let z = i32::from(exact[y * w + x]);
            let step = |j: usize| z > 0 && exact[j] > 0 && (i32::from(exact[j]) - z).abs() > 20;
            let edge = (x + 1 < w && step(y * w + x + 1)) || (y + 1 < h && step((y + 1) * w + x));
            if edge {
                for yy in y.saturating_sub(1)..(y + 2).min(h) {
                    for xx in x.saturating_sub(17)..(x + 18).min(w) {
                        near_edge[yy * w + xx] = true;
                    }
                }
            }
        }
    }
    let (mut new_holes, mut stray) = (0, 0);
    for i in 0..w * h {
        // Returns ≥ 0.3 m (the minimum range) that the noise turned into holes.
        if exact[i] >= 300 && a[i] == 0 {
            new_holes += 1;
            if !near_edge[i] {
                stray += 1;
            }
        }
    }
    assert!(
        new_holes > 100,
        "only {new_holes} holes from edge artefacts"
    );
    assert_eq!(
        stray, 0,
        "{stray} of {new_holes} holes away from any depth edge"
    );
}

/// `--hold-at`: a held sim shows one instant of the script in every frame (the truth and,
/// with noise off, the depth do not change from slot to slot), and a time outside the 10 s
/// loop, or the flag on another source, is refused with a message naming it.
#[test]
fn a_held_sim_scene_is_static_and_bad_hold_times_are_refused() {
    use dexrig_capture::sim::SimSource;
    use dexrig_capture::source::Source;
    let mut held = SimSource::new(2, 30.0, false, 7)
        .unwrap()
        .hold_at(1.0)
        .unwrap();
    let live = SimSource::new(2, 30.0, false, 7).unwrap();
    let (h0, o0) = held.truth(0);
    let (h1, o1) = held.truth(250);
    assert_eq!(h0.to_params(), h1.to_params());
    assert_eq!(o0, o1);
    // The held instant is slot 30 of the script (1 s at 30 fps).
    assert_eq!(h0.to_params(), live.truth(30).0.to_params());
    assert_ne!(live.truth(30).0.to_params(), live.truth(250).0.to_params());
    let n = 640 * 480;
    let (mut a, mut b) = (vec![0u16; n], vec![0u16; n]);
    held.next_frame(3, &mut a).unwrap();
    held.next_frame(200, &mut b).unwrap();
    assert!(a == b, "noise off: a held scene renders the same depth");
    for bad in [-1.0, 10.0, f64::NAN] {
        let e = SimSource::new(0, 30.0, false, 1)
            .unwrap()
            .hold_at(bad)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("--hold-at") && e.contains("sim00"), "{e}");
    }
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_dexrig-capture"))
        .args(["--source", "dexycb", "--hold-at", "1"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--hold-at") && err.contains("are for --source sim"),
        "{err}"
    );
}

/// The foreign-model scenes: the WebXR hand and DART's hand at several sizes and both sides
/// grasp the YCB can scan beside two more scans. Its truth keypoints are the rendered hand's own joints: at every
/// slot checked, each wrist/MCP keypoint a camera sees lies just behind the rendered surface
/// there (inside the hand, within 2.5 cm). Optional PNG dumps with `DEXRIG_SIM_PNG=dir`.
#[test]
fn the_webxr_hand_grasps_ycb_scans_and_its_keypoints_are_its_own() {
    use dexrig_capture::sim::{data_dir, SceneSpec, SimHand, SimObjects, SimScene};
    use dexrig_fit::hand::Side;
    if data_dir().is_none_or(|d| !d.join("hand/webxr_generic_hand_right.glb").is_file()) {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "CI=true but no data folder with hand/ and ycb/ ($DEXRIG_DATA or ../shared/data)"
        );
        eprintln!("skipping: no WebXR hand in the data folder");
        return;
    }
    for (hand, side, scale) in [
        (SimHand::Webxr, Side::Right, 1.1),
        (SimHand::Webxr, Side::Left, 0.9),
        (SimHand::Dart, Side::Right, 1.0),
        (SimHand::Dart, Side::Left, 1.1),
    ] {
        let spec = SceneSpec {
            hand,
            hand_scale: scale,
            side,
            objects: SimObjects::Ycb,
            hand_leaves: true,
        };
        let scene = SimScene::with_spec(&spec).unwrap();
        assert_eq!(scene.objects().len(), 3);
        // The hand leaves every view for the last second of the 11 s loop, the can back on
        // the table, and is back at the approach's start after it.
        assert_eq!(scene.frames(), 330);
        assert!(!scene.hand_present(310) && scene.hand_present(330) && scene.hand_present(299));
        assert!(scene.keypoints(310).iter().all(|k| k.z > 4.0));
        assert_eq!(scene.truth(330), scene.truth(0));
        assert_eq!(scene.object_poses(310)[0], scene.object_poses(0)[0]);
        for s in scene.object_sources() {
            assert!(s.ends_with(".obj"), "{s}");
        }
        let cam = scene.camera(0);
        let k = cam.intrinsics;
        let mut img = DepthImage::empty(k.width, k.height);
        let (mut checked, mut behind) = (0, 0);
        for slot in [0u64, 100, 150, 250] {
            for c in 0..8 {
                let cam = scene.camera(c);
                scene.render(c, slot, &mut img);
                if let Some(dir) = std::env::var_os("DEXRIG_SIM_PNG") {
                    let f = std::fs::File::create(
                        std::path::Path::new(&dir).join(format!("{side:?}_{slot}_{c}.png")),
                    )
                    .unwrap();
                    let mut enc = png::Encoder::new(f, k.width, k.height);
                    enc.set_color(png::ColorType::Grayscale);
                    enc.set_depth(png::BitDepth::Eight);
                    let px: Vec<u8> = img
                        .data
                        .iter()
                        .map(|d| {
                            ((1.0 - (f64::from(*d) - 0.3).clamp(0.0, 0.7) / 0.7) * 255.0) as u8
                        })
                        .collect();
                    enc.write_header().unwrap().write_image_data(&px).unwrap();
                }
                let kp = scene.keypoints(slot);
                for &i in &[0usize, 5, 9, 13, 17] {
                    let pc = cam.pose.inverse().transform_point(&kp[i].into()).coords;
                    let Some((u, v)) = cam.intrinsics.project(&pc) else {
                        continue;
                    };
                    if u < 0.0 || v < 0.0 || u >= f64::from(k.width) || v >= f64::from(k.height) {
                        continue;
                    }
                    let z = f64::from(img.data[v as usize * k.width as usize + u as usize]);
                    checked += 1;
                    if z > 0.0 && z < pc.z && z > pc.z - 0.025 {
                        behind += 1;
                    }
                }
            }
        }
        // Occluded keypoints (behind the can, the box, the other fingers) fail the check.
        assert!(checked > 100, "{checked}");
        // (The default hand scores about 40 % the same way.)
        assert!(
            behind * 4 > checked,
            "{side:?}: {behind} of {checked} keypoints just behind the surface"
        );
    }
}
