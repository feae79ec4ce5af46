#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The glTF (WebXR) hand loader, checked against the file's own joint positions: the JSON
//! chunk of the GLB is parsed here independently (serde_json, node TRS composed by hand) and
//! every MANO joint and keypoint of the loaded model must sit where the file puts its joint.

use std::path::PathBuf;

use dexrig_fit::hand::{
    load_gltf_hand, load_gltf_hand_file, HandPose, Side, DEXYCB_KEYPOINTS, MANO_FROM_WEBXR,
    WEBXR_TIPS,
};
use dexrig_fit::math::Vec3;
use dexrig_fit::mesh::Mesh;
use nalgebra::{Matrix4, Quaternion, UnitQuaternion};

fn hand_file(side: &str) -> Option<PathBuf> {
    let dir = std::env::var_os("DEXRIG_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data")
        });
    let path = dir
        .join("hand")
        .join(format!("webxr_generic_hand_{side}.glb"));
    if !path.exists() {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "CI=true but the WebXR hand is not at {} (../shared/data or $DEXRIG_DATA)",
            path.display()
        );
        eprintln!("skipping: WebXR hand not found at {}", path.display());
        return None;
    }
    Some(path)
}

/// Node name → global rest position (m, scene frame), from the GLB's JSON chunk alone.
fn file_joint_positions(bytes: &[u8]) -> std::collections::BTreeMap<String, Vec3> {
    assert_eq!(&bytes[..4], b"glTF");
    let len = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
    assert_eq!(&bytes[16..20], b"JSON");
    let json: serde_json::Value = serde_json::from_slice(&bytes[20..20 + len]).unwrap();
    let nodes = json["nodes"].as_array().unwrap();
    let local: Vec<Matrix4<f64>> = nodes
        .iter()
        .map(|n| {
            let f = |k: &str, d: &[f64]| -> Vec<f64> {
                n.get(k)
                    .and_then(|v| v.as_array())
                    .map(|a| a.iter().map(|x| x.as_f64().unwrap()).collect())
                    .unwrap_or_else(|| d.to_vec())
            };
            let t = f("translation", &[0.0; 3]);
            let r = f("rotation", &[0.0, 0.0, 0.0, 1.0]);
            let s = f("scale", &[1.0; 3]);
            let q = UnitQuaternion::from_quaternion(Quaternion::new(r[3], r[0], r[1], r[2]));
            let mut m = q.to_homogeneous();
            for c in 0..3 {
                for row in 0..3 {
                    m[(row, c)] *= s[c];
                }
            }
            m[(0, 3)] = t[0];
            m[(1, 3)] = t[1];
            m[(2, 3)] = t[2];
            m
        })
        .collect();
    let mut parent = vec![None; nodes.len()];
    for (i, n) in nodes.iter().enumerate() {
        for c in n
            .get("children")
            .and_then(|c| c.as_array())
            .into_iter()
            .flatten()
        {
            parent[c.as_u64().unwrap() as usize] = Some(i);
        }
    }
    let mut out = std::collections::BTreeMap::new();
    for (i, n) in nodes.iter().enumerate() {
        let mut m = local[i];
        let mut p = parent[i];
        while let Some(k) = p {
            m = local[k] * m;
            p = parent[k];
        }
        if let Some(name) = n.get("name").and_then(|v| v.as_str()) {
            out.insert(name.to_owned(), Vec3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]));
        }
    }
    out
}

#[test]
fn webxr_hands_put_every_joint_and_keypoint_where_the_file_does() {
    for (name, side) in [("right", Side::Right), ("left", Side::Left)] {
        let Some(path) = hand_file(name) else { return };
        let bytes = std::fs::read(&path).unwrap();
        let file = file_joint_positions(&bytes);
        let (model, report) = load_gltf_hand_file(&path, side).unwrap();
        let t = report.hand_from_file;
        let to_hand = |p: &Vec3| t.transform_point(&(*p).into()).coords;
        // The hand frame is rigid: a rotation and a translation.
        let r = t.fixed_view::<3, 3>(0, 0).into_owned();
        assert!((r.transpose() * r - nalgebra::Matrix3::identity()).norm() < 1e-12);
        assert!((r.determinant() - 1.0).abs() < 1e-12);

        // Rest joints: MANO joint j is the WebXR joint of the mapping table.
        for (j, webxr) in MANO_FROM_WEBXR.iter().enumerate() {
            let want = to_hand(&file[*webxr]);
            let got = model.joints_template[j];
            assert!(
                (got - want).norm() < 1e-9,
                "{name} joint {j} ({webxr}): {got:?} vs {want:?}"
            );
        }
        // At the zero pose the 21 keypoints (DexYCB order) are the file's joints, tips included.
        let shaped = model.shaped(&[0.0; 10]);
        let kp = model.pose(&shaped, &HandPose::default()).keypoints(&model);
        for (k, &slot) in DEXYCB_KEYPOINTS.iter().enumerate() {
            let webxr = if slot < 16 {
                MANO_FROM_WEBXR[slot]
            } else {
                WEBXR_TIPS[slot - 16]
            };
            let want = to_hand(&file[webxr]);
            assert!(
                (kp[k] - want).norm() < 1e-9,
                "{name} keypoint {k} ({webxr})"
            );
        }
        // The frame convention: wrist at 0, middle MCP on +x, the thumb on +y for a right hand
        // and on −y for a left one, the thumb opposing towards the palm (−z).
        assert!(model.joints_template[0].norm() < 1e-12);
        let m = model.joints_template[4];
        assert!(m.y.abs() < 1e-9 && m.z.abs() < 1e-9 && m.x > 0.07, "{m:?}");
        let thumb_tip = kp[4];
        let want_sign = if side == Side::Right { 1.0 } else { -1.0 };
        assert!(thumb_tip.y * want_sign > 0.04, "{name} thumb {thumb_tip:?}");
        assert!(thumb_tip.z < 0.0, "{name} thumb {thumb_tip:?}");

        // The mesh: seams merged, every triangle valid, weights a partition of unity, and the
        // vertices as the file's scene shows them (within the file's f32 precision).
        assert_eq!(report.file_vertices, 1360);
        assert!(report.vertices < report.file_vertices, "{report:?}");
        assert!(Mesh::new(model.v_template.clone(), model.faces.clone(), "webxr").is_ok());
        for w in &model.weights {
            assert!((w.weights.iter().sum::<f64>() - 1.0).abs() < 1e-9);
        }
        let (lo, hi) = model.v_template.iter().fold(
            (Vec3::repeat(f64::MAX), Vec3::repeat(f64::MIN)),
            |(lo, hi), v| (lo.inf(v), hi.sup(v)),
        );
        let size = hi - lo;
        assert!(size.x > 0.17 && size.x < 0.23, "{name} length {}", size.x);
        assert!(size.y > 0.07 && size.y < 0.16, "{name} width {}", size.y);
        assert!(
            model.no_association.iter().any(|b| *b),
            "faces behind the wrist"
        );

        // Flexing the index MCP by +90° about +y curls the index towards the palm (−z).
        let mut pose = HandPose::default();
        pose.joints[0] = Vec3::new(0.0, std::f64::consts::FRAC_PI_2, 0.0);
        let bent = model.pose(&shaped, &pose).keypoints(&model);
        assert!(
            bent[8].z < kp[8].z - 0.03,
            "{name} index tip {:?} vs {:?}",
            bent[8],
            kp[8]
        );
        // … and leaves the other fingers where they were.
        assert!((bent[12] - kp[12]).norm() < 1e-12);

        // Scaling the subject's hand scales every keypoint about the wrist.
        let big = model.scaled(1.1);
        let kb = big
            .pose(&big.shaped(&[0.0; 10]), &HandPose::default())
            .keypoints(&big);
        for k in 0..21 {
            assert!((kb[k] - kp[k] * 1.1).norm() < 1e-12);
        }
    }
}

#[test]
fn bad_glb_files_are_refused_by_name() {
    let Some(path) = hand_file("right") else {
        return;
    };
    let bytes = std::fs::read(&path).unwrap();
    // Cut short.
    let e = load_gltf_hand(&bytes[..bytes.len() / 2], Side::Right, "cut.glb").unwrap_err();
    assert!(e.to_string().starts_with("cut.glb: "), "{e}");
    // Not glTF at all.
    let e = load_gltf_hand(b"solid cube", Side::Right, "cube.stl").unwrap_err();
    assert!(e.to_string().contains("cube.stl"), "{e}");
    // The right hand's file loaded as a left hand: the thumb is on its back.
    let e = load_gltf_hand(&bytes, Side::Left, "right.glb").unwrap_err();
    assert!(e.to_string().contains("right hand"), "{e}");
    // A missing file names itself.
    let e = load_gltf_hand_file(std::path::Path::new("/nonexistent/hand.glb"), Side::Right)
        .unwrap_err();
    assert!(e.to_string().contains("/nonexistent/hand.glb"), "{e}");
}
