#![allow(clippy::unwrap_used, clippy::expect_used)]
//! DART's hand model (`hand/dart_leftHand/leftHand.xml` in the data folder) as a
//! [`HandModel`]: its joints are the file's own frame origins, checked against numbers read
//! from the file here (the finger bases are children of the root, so their positions are
//! the file's literal numbers; the bone lengths are the file's own `<param>`s, which the
//! loader does not read); the right hand is the left one's mirror image; it poses and
//! renders like any other hand. Without the data folder the file tests skip (a failure under
//! `CI=true`); the synthetic model of `tests/corpus/dart/` runs everywhere.

mod support;

use dexrig_fit::hand::{load_dart_hand, load_dart_hand_file, HandPose, Side};
use dexrig_fit::math::Vec3;

fn param(xml: &str, name: &str) -> f64 {
    let key = format!("<param name=\"{name}\" value=\"");
    let at = xml.find(&key).unwrap_or_else(|| panic!("no param {name}")) + key.len();
    xml[at..].split('"').next().unwrap().parse().unwrap()
}

/// The position of a root-level frame, as the file writes it.
fn literal_position(xml: &str, frame: &str) -> Vec3 {
    let at = xml.find(&format!("jointName=\"{frame}\"")).unwrap();
    let pos = &xml[at..][xml[at..].find("<position").unwrap()..];
    let get = |k: &str| -> f64 {
        let key = format!("{k}=\"");
        let i = pos.find(&key).unwrap() + key.len();
        pos[i..].split('"').next().unwrap().parse().unwrap()
    };
    Vec3::new(get("x"), get("y"), get("z"))
}

#[test]
fn the_dart_hand_has_the_files_joints_and_bone_lengths() {
    let Some(path) = support::data_file("hand/dart_leftHand/leftHand.xml") else {
        return;
    };
    let xml = std::fs::read_to_string(&path).unwrap();
    for side in [Side::Left, Side::Right] {
        let (model, report) = load_dart_hand_file(&path, side).unwrap();
        eprintln!(
            "{side:?}: {} geoms, {} vertices, {} triangles",
            report.geoms, report.vertices, report.faces
        );
        assert_eq!(
            report.geoms,
            xml.matches("<geom").count(),
            "every geometry read"
        );
        // The finger bases are children of the root: their origins are the file's numbers.
        for (frame, joint) in [
            ("Index A/A", 1),
            ("Middle A/A", 4),
            ("Pinky A/A", 7),
            ("Ring A/A", 10),
            ("Thumb A/A", 13),
        ] {
            let lit = literal_position(&xml, frame);
            assert!((report.file_joints[frame] - lit).norm() < 1e-12, "{frame}");
            let h = report.hand_from_file;
            let in_hand = (h * lit.push(1.0)).xyz();
            assert!(
                (model.joints_template[joint] - in_hand).norm() < 1e-12,
                "{side:?} {frame}: {:?} against {in_hand:?}",
                model.joints_template[joint]
            );
        }
        // Bone lengths: the file's own params (not read by the loader), joint to joint, and
        // the last bone to the skin at the tip (its length plus the tip sphere's radius).
        let shaped = model.shaped(&[0.0; 10]);
        let kp = model.pose(&shaped, &HandPose::default()).keypoints(&model);
        // DexYCB keypoint order: 0 wrist; thumb 1–4, index 5–8, middle 9–12, ring 13–16,
        // pinky 17–20 (MCP, PIP, DIP, tip).
        for (f, finger) in ["thumb", "index", "middle", "ring", "pinky"]
            .iter()
            .enumerate()
        {
            let k = 1 + 4 * f;
            let l1 = param(&xml, &format!("{finger}Length1"));
            let l2 = param(&xml, &format!("{finger}Length2"));
            let l3 = param(&xml, &format!("{finger}Length3"));
            let r3 = param(&xml, &format!("{finger}Radius3"));
            let d = |a: usize, b: usize| (kp[a] - kp[b]).norm();
            assert!((d(k, k + 1) - l1).abs() < 1e-9, "{finger} bone 1");
            assert!((d(k + 1, k + 2) - l2).abs() < 1e-9, "{finger} bone 2");
            assert!(
                (d(k + 2, k + 3) - (l3 + r3)).abs() < 2e-3,
                "{finger} tip: {:.4} against {:.4}",
                d(k + 2, k + 3),
                l3 + r3
            );
        }
        // The hand frame: wrist at the origin, the middle MCP on +x, the thumb on +y for a
        // right hand and on −y for a left one, the back of the hand (the palm mesh's flat
        // side away from the flexing fingers) towards +z.
        assert!(kp[0].norm() < 1e-12);
        assert!(kp[9].y.abs() < 1e-9 && kp[9].z.abs() < 1e-9 && kp[9].x > 0.08);
        let thumb_y = kp[4].y;
        match side {
            Side::Right => assert!(thumb_y > 0.02, "{thumb_y}"),
            Side::Left => assert!(thumb_y < -0.02, "{thumb_y}"),
        }
        let closed = HandPose {
            joints: dexrig_fit::hand::closed_joints(side, 0.9),
            ..HandPose::default()
        };
        let kc = model.pose(&shaped, &closed).keypoints(&model);
        assert!(
            kc[12].z < kp[12].z - 0.02,
            "fingers close towards the palm (−z)"
        );
    }
    // The right hand is the left hand mirrored: the same points with y negated.
    let (l, _) = load_dart_hand_file(&path, Side::Left).unwrap();
    let (r, _) = load_dart_hand_file(&path, Side::Right).unwrap();
    for (a, b) in l.v_template.iter().zip(&r.v_template) {
        assert!((a - Vec3::new(b.x, -b.y, b.z)).norm() < 1e-12);
    }
}

#[test]
fn the_synthetic_dart_model_loads_and_bad_ones_name_the_file() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/corpus/dart");
    let seed = std::fs::read_to_string(dir.join("hand.xml")).unwrap();
    let (model, report) = load_dart_hand(&seed, None, Side::Right, "seed.xml").unwrap();
    assert_eq!(report.file_joints.len(), 20);
    assert!(model
        .v_template
        .iter()
        .all(|v| v.iter().all(|x| x.is_finite())));
    for (bad, says) in [
        (seed.replace("Index F/E 2", "Index F/E 9"), "Index F/E 2"),
        (
            seed.replacen("x=\"0.035\"", "x=\"nan\"", 1),
            "not a finite number",
        ),
        (
            seed.replacen("type=\"sphere\"", "type=\"torus\"", 1),
            "torus",
        ),
        (seed.replacen("</model>", "", 1), "XML"),
        (
            seed.replacen("<model", "<modle", 1)
                .replacen("</model>", "</modle>", 1),
            "<modle>",
        ),
    ] {
        let e = load_dart_hand(&bad, None, Side::Left, "bad.xml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad.xml") && e.contains(says), "{e}");
    }
    let e = load_dart_hand_file(&dir.join("absent.xml"), Side::Left)
        .unwrap_err()
        .to_string();
    assert!(e.contains("absent.xml"), "{e}");
}
