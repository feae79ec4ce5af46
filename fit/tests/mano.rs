//! Loading converted MANO models: a synthetic model of MANO's layout, worked by hand.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::f64::consts::FRAC_PI_2;

use dexrig_fit::hand::{
    load_mano_json, load_mano_json_file, HandPose, ManoError, Side, NUM_POSE_PARAMS,
};
use dexrig_fit::math::Vec3;
use serde_json::{json, Value};

const NV: usize = 24;
const TOL: f64 = 1e-12;

/// Rest joint k of the synthetic model (m): 30 mm apart, so the 10 mm wrist rule is testable.
fn joint(k: usize) -> Vec3 {
    let k = k as f64;
    Vec3::new(0.01 + 0.03 * k, 0.02 - 0.002 * k, 0.001 * k)
}

/// Synthetic vertices: 0–15 at the joints (one-hot), 16 fully on joint 1, 17 half joint 0 and
/// half joint 1, 18 with five influences, 19 beside vertex 15 (joint 15 regresses from both),
/// 20–23 a closed tetrahedron whose vertex 20 is 8 mm from vertex 13 (on an open triangle).
fn vertices() -> Vec<Vec3> {
    let mut v: Vec<Vec3> = (0..16).map(joint).collect();
    v.push(joint(1) + Vec3::new(0.0, 0.02, 0.0));
    v.push(joint(1) + Vec3::new(0.01, -0.015, 0.004));
    v.push(Vec3::new(0.05, 0.05, 0.05));
    v.push(joint(15) + Vec3::new(0.004, 0.0, 0.0));
    let v20 = joint(13) + Vec3::new(0.0, 0.0, 0.008);
    v.push(v20);
    v.push(v20 + Vec3::new(0.0, 0.0, 0.03));
    v.push(v20 + Vec3::new(0.0, 0.03, 0.02));
    v.push(v20 + Vec3::new(0.02, -0.01, 0.03));
    assert_eq!(v.len(), NV);
    v
}

fn tet(a: u32, b: u32, c: u32, d: u32) -> [[u32; 3]; 4] {
    [[a, b, c], [a, c, d], [a, d, b], [b, d, c]]
}

/// Faces: open triangle (0, 1, 16), open triangle (12, 13, 14), closed tetrahedron 8–11, closed
/// tetrahedron 20–23.
fn faces() -> Vec<[u32; 3]> {
    let mut f = vec![[0, 1, 16], [12, 13, 14]];
    f.extend(tet(8, 9, 10, 11));
    f.extend(tet(20, 21, 22, 23));
    f
}

/// Which faces take no association: the open triangles, and the three faces of the second
/// tetrahedron that use vertex 20.
const NO_ASSOCIATION: [bool; 10] = [
    true, true, false, false, false, false, true, true, true, false,
];

fn weight_rows() -> Vec<Vec<f64>> {
    let mut w = vec![vec![0.0; 16]; NV];
    for (k, row) in w.iter_mut().enumerate().take(16) {
        row[k] = 1.0;
    }
    w[16][1] = 1.0;
    w[17][0] = 0.5;
    w[17][1] = 0.5;
    w[18][4] = 0.4;
    w[18][2] = 0.25;
    w[18][9] = 0.08;
    w[18][0] = 0.15;
    w[18][1] = 0.12;
    w[19][15] = 1.0;
    for row in w.iter_mut().skip(20) {
        row[0] = 1.0;
    }
    w
}

/// PCA basis: component c is 2 e_{(c+1) mod 45}.
fn component(c: usize, t: usize) -> f64 {
    if t == (c + 1) % 45 {
        2.0
    } else {
        0.0
    }
}

fn mean(t: usize) -> f64 {
    0.01 * (t as f64 + 1.0)
}

fn model_json() -> Value {
    let v: Vec<[f64; 3]> = vertices().iter().map(|p| [p.x, p.y, p.z]).collect();
    let mut j_reg = vec![vec![0.0; NV]; 16];
    for (k, row) in j_reg.iter_mut().enumerate().take(15) {
        row[k] = 1.0;
    }
    j_reg[15][15] = 0.5;
    j_reg[15][19] = 0.5;
    let mut shapedirs = vec![vec![vec![0.0; 10]; 3]; NV];
    shapedirs[3][0][0] = 0.01;
    shapedirs[3][1][2] = -0.02;
    shapedirs[19][2][1] = 0.005;
    let mut posedirs = vec![vec![vec![0.0; 135]; 3]; NV];
    posedirs[5][1][1] = 0.01; // y of vertex 5 per unit (R_1 − I)[0][1]
    posedirs[5][2][0] = 0.003; // z of vertex 5 per unit (R_1 − I)[0][0]
    let comps: Vec<Vec<f64>> = (0..45)
        .map(|c| (0..45).map(|t| component(c, t)).collect())
        .collect();
    json!({
        "v_template": v,
        "f": faces(),
        "weights": weight_rows(),
        "J_regressor": j_reg,
        "kintree_table": [
            [4294967295u64, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14],
            (0..16).collect::<Vec<u32>>()
        ],
        "shapedirs": shapedirs,
        "posedirs": posedirs,
        "hands_components": comps,
        "hands_mean": (0..45).map(mean).collect::<Vec<f64>>(),
        "side": "right",
        "tips": [15, 3, 6, 12, 9],
        "bs_style": "lbs"
    })
}

fn load(
    doc: &Value,
) -> Result<
    (
        dexrig_fit::hand::HandModel,
        dexrig_fit::hand::ManoLoadReport,
    ),
    ManoError,
> {
    load_mano_json(&serde_json::to_vec(doc).unwrap(), "MANO_RIGHT.json")
}

fn err(doc: &Value) -> String {
    let e = load(doc).expect_err("the document should be rejected");
    let msg = e.to_string();
    assert!(msg.starts_with("MANO_RIGHT.json: "), "{msg}");
    msg
}

fn assert_close(a: &Vec3, b: &Vec3, what: &str) {
    assert!((a - b).norm() < TOL, "{what}: {a:?} vs {b:?}");
}

fn rz90(d: Vec3) -> Vec3 {
    Vec3::new(-d.y, d.x, d.z)
}

fn rx90(d: Vec3) -> Vec3 {
    Vec3::new(d.x, -d.z, d.y)
}

#[test]
fn synthetic_model_loads_with_converted_arrays() {
    let (m, report) = load(&model_json()).unwrap();
    assert_eq!(report.vertices, NV);
    assert_eq!(report.faces, 10);
    assert_eq!(m.side, Side::Right);
    assert_eq!(m.v_template, vertices());
    assert_eq!(m.faces, faces());
    assert_eq!(m.tips, [15, 3, 6, 12, 9]);
    for k in 0..15 {
        assert_close(&m.joints_template[k], &joint(k), &format!("joint {k}"));
    }
    assert_close(
        &m.joints_template[15],
        &(joint(15) + Vec3::new(0.002, 0.0, 0.0)),
        "joint 15",
    );
    let reg = m.j_regressor.as_ref().unwrap();
    assert_eq!(reg[3], vec![(3, 1.0)]);
    assert_eq!(reg[15], vec![(15, 0.5), (19, 0.5)]);
    assert_eq!(m.weights[7].joints, [7, 0, 0, 0]);
    assert_eq!(m.weights[7].weights, [1.0, 0.0, 0.0, 0.0]);
    assert_eq!(m.weights[17].joints[..2], [0, 1]);
    assert_eq!(m.weights[17].weights, [0.5, 0.5, 0.0, 0.0]);
    let sd = m.shapedirs.as_ref().unwrap();
    assert_eq!(sd.len(), NV);
    assert_eq!(sd[3][0], 0.01);
    assert_eq!(sd[3][12], -0.02);
    assert_eq!(sd[19][21], 0.005);
    let pd = m.posedirs.as_ref().unwrap();
    assert_eq!(pd.len(), NV * 3 * 135);
    assert_eq!(pd[(5 * 3 + 1) * 135 + 1], 0.01);
    assert_eq!(pd[(5 * 3 + 2) * 135], 0.003);
    assert_eq!(pd.iter().filter(|x| **x != 0.0).count(), 2);
    assert_eq!(m.hands_components.len(), 45 * 45);
    assert_eq!(m.hands_components[3 * 45 + 4], 2.0);
    assert_eq!(m.hands_mean[44], 0.45);
    for l in &m.limits {
        assert_eq!(*l, [(-FRAC_PI_2, FRAC_PI_2); 3]);
    }
    assert_eq!(m.no_association, NO_ASSOCIATION);
}

#[test]
fn shape_blend_shapes_move_vertices_and_regressed_joints() {
    let (m, _) = load(&model_json()).unwrap();
    let mut betas = [0.0; 10];
    betas[0] = 1.0;
    betas[1] = 2.0;
    betas[2] = 0.5;
    let s = m.shaped(&betas);
    let v = vertices();
    // Vertex 3: x += 0.01·β0, y += −0.02·β2. Vertex 19: z += 0.005·β1.
    let v3 = v[3] + Vec3::new(0.01, -0.01, 0.0);
    let v19 = v[19] + Vec3::new(0.0, 0.0, 0.01);
    for (i, p) in s.vertices.iter().enumerate() {
        let want = match i {
            3 => v3,
            19 => v19,
            _ => v[i],
        };
        assert_close(p, &want, &format!("vertex {i}"));
    }
    for k in 0..16 {
        let want = match k {
            3 => v3,
            15 => (v[15] + v19) * 0.5,
            _ => joint(k),
        };
        assert_close(&s.joints[k], &want, &format!("joint {k}"));
    }
    // The shaped joints carry into the pose: a translation moves everything rigidly.
    let t = Vec3::new(0.1, -0.2, 0.3);
    let posed = m.pose(
        &s,
        &HandPose {
            trans: t,
            ..HandPose::default()
        },
    );
    assert_close(&posed.vertices[3], &(v3 + t), "posed vertex 3");
    assert_close(
        &posed.joints[15],
        &((v[15] + v19) * 0.5 + t),
        "posed joint 15",
    );
}

#[test]
fn joint_rotation_poses_children_and_blends_weights() {
    let (m, _) = load(&model_json()).unwrap();
    let s = m.shaped(&[0.0; 10]);
    let t = Vec3::new(0.1, -0.2, 0.3);
    let mut pose = HandPose {
        trans: t,
        ..HandPose::default()
    };
    pose.joints[0] = Vec3::new(0.0, 0.0, FRAC_PI_2); // joint 1, 90° about z
    let posed = m.pose(&s, &pose);
    let v = vertices();
    let (j0, j1, j2, j3) = (joint(0), joint(1), joint(2), joint(3));
    // p0 = j0 + t; p1 = p0 + (j1 − j0) = j1 + t (global rotation zero).
    let p1 = j1 + t;
    let p2 = p1 + rz90(j2 - j1);
    let p3 = p2 + rz90(j3 - j2);
    assert_close(&posed.joints[0], &(j0 + t), "joint 0");
    assert_close(&posed.joints[1], &p1, "joint 1");
    assert_close(&posed.joints[2], &p2, "joint 2");
    assert_close(&posed.joints[3], &p3, "joint 3");
    // Vertex 16 is fully on joint 1: v = R(v̄ − j1) + p1.
    assert_close(&posed.vertices[16], &(rz90(v[16] - j1) + p1), "vertex 16");
    assert_close(
        &posed.vertices[16],
        &(j1 + t + Vec3::new(-0.02, 0.0, 0.0)),
        "vertex 16 by hand",
    );
    // Vertex 17 is half on joint 0 (unrotated) and half on joint 1: the average.
    let on0 = v[17] + t;
    let on1 = rz90(v[17] - j1) + p1;
    assert_close(&posed.vertices[17], &((on0 + on1) * 0.5), "vertex 17");
    // Children of joint 1 follow it; other chains only translate.
    assert_close(&posed.vertices[2], &p2, "vertex 2");
    assert_close(&posed.vertices[3], &p3, "vertex 3");
    assert_close(&posed.vertices[0], &(v[0] + t), "vertex 0");
    assert_close(&posed.vertices[4], &(v[4] + t), "vertex 4");
    assert_close(&posed.vertices[13], &(v[13] + t), "vertex 13");
}

#[test]
fn global_rotation_turns_about_the_rest_root_then_translates() {
    let (m, _) = load(&model_json()).unwrap();
    let s = m.shaped(&[0.0; 10]);
    let t = Vec3::new(-0.05, 0.4, 0.7);
    let pose = HandPose {
        global: Vec3::new(FRAC_PI_2, 0.0, 0.0),
        trans: t,
        ..HandPose::default()
    };
    let posed = m.pose(&s, &pose);
    let j0 = joint(0);
    for (i, v) in vertices().iter().enumerate() {
        assert_close(
            &posed.vertices[i],
            &(rx90(v - j0) + j0 + t),
            &format!("vertex {i}"),
        );
    }
    for k in 0..16 {
        let jk = m.joints_template[k];
        assert_close(
            &posed.joints[k],
            &(rx90(jk - j0) + j0 + t),
            &format!("joint {k}"),
        );
    }
}

#[test]
fn pose_blend_shapes_add_their_offset() {
    let (m, _) = load(&model_json()).unwrap();
    let s = m.shaped(&[0.0; 10]);
    let t = Vec3::new(0.1, -0.2, 0.3);
    let mut pose = HandPose {
        trans: t,
        ..HandPose::default()
    };
    pose.joints[0] = Vec3::new(0.0, 0.0, FRAC_PI_2);
    let posed = m.pose(&s, &pose);
    // R_1 − I for 90° about z is [[−1, −1, 0], [1, −1, 0], [0, 0, 0]]: features 0 and 1 are −1.
    // Vertex 5 is on joint 5 (not under joint 1): v = v̄ + offset + t.
    let offset = Vec3::new(0.0, -0.01, -0.003);
    assert_close(&posed.vertices[5], &(joint(5) + offset + t), "vertex 5");
    // At the zero pose the features vanish.
    let rest = m.pose(
        &s,
        &HandPose {
            trans: t,
            ..HandPose::default()
        },
    );
    assert_close(&rest.vertices[5], &(joint(5) + t), "vertex 5 at rest");
}

#[test]
fn pose_m_pca_gives_mean_plus_coefficients_times_components() {
    let (m, _) = load(&model_json()).unwrap();
    let mut pose_m = [0.0; NUM_POSE_PARAMS];
    pose_m[..3].copy_from_slice(&[0.1, -0.2, 0.3]);
    for c in 0..45 {
        pose_m[3 + c] = 0.03 * c as f64 - 0.5;
    }
    pose_m[48..].copy_from_slice(&[0.4, 0.5, 0.6]);
    let pose = HandPose::from_pose_m(&m, &pose_m);
    assert_eq!(pose.global, Vec3::new(0.1, -0.2, 0.3));
    assert_eq!(pose.trans, Vec3::new(0.4, 0.5, 0.6));
    for t in 0..45 {
        // θ_t = mean_t + Σ_c coef_c comp[c][t] = mean_t + 2 coef_{(t − 1) mod 45}.
        let c = (t + 44) % 45;
        let want = mean(t) + 2.0 * (0.03 * c as f64 - 0.5);
        let got = pose.joints[t / 3][t % 3];
        assert!((got - want).abs() < TOL, "θ[{t}] = {got}, want {want}");
    }
}

#[test]
fn five_influences_report_the_dropped_weight() {
    let (m, report) = load(&model_json()).unwrap();
    assert!(
        (report.max_dropped_weight - 0.08).abs() < 1e-15,
        "{report:?}"
    );
    let w = m.weights[18];
    assert_eq!(w.joints, [4, 2, 0, 1]);
    for (got, want) in w.weights.iter().zip([0.4, 0.25, 0.15, 0.12]) {
        assert!((got - want / 0.92).abs() < 1e-15);
    }
    assert!((w.weights.iter().sum::<f64>() - 1.0).abs() < 1e-15);
    // Without the fifth influence nothing is dropped.
    let mut doc = model_json();
    doc["weights"][18][9] = json!(0.0);
    doc["weights"][18][4] = json!(0.48);
    assert_eq!(load(&doc).unwrap().1.max_dropped_weight, 0.0);
}

#[test]
fn wrong_weight_row_length_names_weights() {
    let mut doc = model_json();
    doc["weights"][12].as_array_mut().unwrap().pop();
    let msg = err(&doc);
    assert!(
        msg.contains("key 'weights': row 12 has 15 values, expected 16"),
        "{msg}"
    );
    // Too long a row fails while parsing, naming the key and the element.
    let mut doc = model_json();
    doc["weights"][12].as_array_mut().unwrap().push(json!(0.0));
    let msg = err(&doc);
    assert!(
        msg.contains("key 'weights': element [12]: more than 16 values"),
        "{msg}"
    );
    // Too few rows.
    let mut doc = model_json();
    doc["weights"].as_array_mut().unwrap().pop();
    let msg = err(&doc);
    assert!(msg.contains("key 'weights': 23 rows, expected 24"), "{msg}");
}

#[test]
fn face_index_out_of_range_names_f() {
    let mut doc = model_json();
    doc["f"][1] = json!([12, 13, 40]);
    let msg = err(&doc);
    assert!(msg.contains("key 'f': face 1, corner 2 is 40"), "{msg}");
    doc["f"][1] = json!([12, 13, 1.5]);
    assert!(err(&doc).contains("key 'f'"));
    doc["f"][1] = json!([12, 13, 13]);
    assert!(err(&doc).contains("key 'f': face 1 repeats a vertex"));
}

#[test]
fn wrong_kintree_parent_names_the_joint() {
    let mut doc = model_json();
    doc["kintree_table"][0][5] = json!(3);
    let msg = err(&doc);
    assert!(
        msg.contains("key 'kintree_table': joint 5 has parent 3, expected 4"),
        "{msg}"
    );
    // The root's parent may be any value.
    let mut doc = model_json();
    doc["kintree_table"][0][0] = json!(-1);
    assert!(load(&doc).is_ok());
}

#[test]
fn nan_in_v_template_is_rejected() {
    let mut doc = model_json();
    doc["v_template"][7][0] = json!(0.123456789);
    let text = serde_json::to_string(&doc).unwrap();
    assert_eq!(text.matches("0.123456789").count(), 1);
    let text = text.replace("0.123456789", "NaN");
    let msg = load_mano_json(text.as_bytes(), "MANO_RIGHT.json")
        .unwrap_err()
        .to_string();
    assert!(
        msg.starts_with("MANO_RIGHT.json: ") && msg.contains("key 'v_template': element [7][0]"),
        "{msg}"
    );
    // null (what some writers put for NaN) is rejected the same way.
    doc["v_template"][7][0] = Value::Null;
    let msg = err(&doc);
    assert!(
        msg.contains("key 'v_template': element [7][0]: invalid type: null"),
        "{msg}"
    );
    // So is a number that overflows f64.
    doc["v_template"][7][0] = json!(0.123456789);
    let text = serde_json::to_string(&doc)
        .unwrap()
        .replace("0.123456789", "1e999");
    let msg = load_mano_json(text.as_bytes(), "MANO_RIGHT.json")
        .unwrap_err()
        .to_string();
    assert!(msg.contains("key 'v_template': element [7][0]"), "{msg}");
}

#[test]
fn non_json_bytes_are_rejected() {
    let e = load_mano_json(b"\x80\x02}q\x00(X\x0b\x00\x00\x00", "MANO_RIGHT.pkl").unwrap_err();
    assert!(matches!(e, ManoError::Json { .. }), "{e:?}");
    assert!(
        e.to_string()
            .starts_with("MANO_RIGHT.pkl: not a valid MANO JSON document"),
        "{e}"
    );
    let e = load_mano_json(b"[1, 2, 3]", "x.json").unwrap_err();
    assert!(matches!(e, ManoError::Json { .. }), "{e:?}");
}

#[test]
fn missing_key_is_named() {
    for key in [
        "v_template",
        "f",
        "weights",
        "J_regressor",
        "kintree_table",
        "shapedirs",
        "posedirs",
        "hands_components",
        "hands_mean",
    ] {
        let mut doc = model_json();
        doc.as_object_mut().unwrap().remove(key);
        let e = load(&doc).unwrap_err();
        assert!(
            matches!(e, ManoError::MissingKey { key: k, .. } if k == key),
            "{e:?}"
        );
        assert!(
            e.to_string().contains(&format!("key '{key}' is missing")),
            "{e}"
        );
    }
}

#[test]
fn other_sizes_and_values_are_checked() {
    let cases: Vec<(&str, Value, &str)> = vec![
        (
            "J_regressor",
            json!(vec![vec![0.0; NV]; 15]),
            "key 'J_regressor': 15 rows, expected 16",
        ),
        (
            "shapedirs",
            json!(vec![vec![vec![0.0; 9]; 3]; NV]),
            "key 'shapedirs': row 0, coordinate 0 has 9 values, expected 10",
        ),
        (
            "posedirs",
            json!(vec![vec![vec![0.0; 135]; 2]; NV]),
            "key 'posedirs': row 0 has 2 coordinates, expected 3",
        ),
        (
            "hands_components",
            json!(vec![vec![0.0; 45]; 44]),
            "key 'hands_components': 44 rows, expected 45",
        ),
        (
            "hands_mean",
            json!(vec![0.0; 44]),
            "key 'hands_mean': 44 values, expected 45",
        ),
        ("tips", json!([1, 2, 3, 4, 24]), "key 'tips': tip 4 is 24"),
        ("side", json!("both"), "key 'side'"),
        (
            "kintree_table",
            json!(vec![vec![0; 16]]),
            "key 'kintree_table': 1 rows, expected 2",
        ),
    ];
    for (key, value, want) in cases {
        let mut doc = model_json();
        doc[key] = value;
        let msg = err(&doc);
        assert!(msg.contains(want), "{key}: {msg}");
    }
    let mut doc = model_json();
    doc["weights"][3] = json!(vec![0.0; 16]);
    assert!(err(&doc).contains("key 'weights': row 3 has no positive weight"));
}

#[test]
fn side_and_default_tips() {
    let mut doc = model_json();
    doc["side"] = json!("LEFT");
    assert_eq!(load(&doc).unwrap().0.side, Side::Left);
    doc.as_object_mut().unwrap().remove("side");
    assert_eq!(load(&doc).unwrap().0.side, Side::Right);
    doc.as_object_mut().unwrap().remove("tips");
    let msg = err(&doc);
    assert!(
        msg.contains(
            "key 'tips': absent, and the default MANO fingertip vertex 745 is out of range"
        ),
        "{msg}"
    );
}

#[test]
fn too_many_vertices_are_rejected_while_parsing() {
    let mut text = String::from("{\"v_template\": [");
    for i in 0..100_001 {
        text.push_str(if i == 0 { "[0,0,0]" } else { ",[0,0,0]" });
    }
    text.push_str("]}");
    let msg = load_mano_json(text.as_bytes(), "big.json")
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("key 'v_template': more than 100000 values"),
        "{msg}"
    );
}

#[test]
fn file_loader_names_the_path() {
    let dir = std::env::temp_dir().join(format!("dexrig-mano-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("MANO_RIGHT.json");
    std::fs::write(&path, serde_json::to_vec(&model_json()).unwrap()).unwrap();
    let (m, report) = load_mano_json_file(&path).unwrap();
    assert_eq!((m.v_template.len(), report.faces), (NV, 10));
    let missing = dir.join("absent.json");
    let e = load_mano_json_file(&missing).unwrap_err();
    assert!(matches!(e, ManoError::Io { .. }), "{e:?}");
    assert!(e.to_string().contains("absent.json"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn real_mano_file_if_present() {
    let Some(path) = std::env::var_os("DEXRIG_MANO") else {
        println!("skipping: set DEXRIG_MANO to a converted MANO_RIGHT.json");
        return;
    };
    let (m, report) = load_mano_json_file(std::path::Path::new(&path)).unwrap();
    println!(
        "{report:?}; {} no-association faces",
        m.no_association.iter().filter(|b| **b).count()
    );
    assert_eq!(report.vertices, 778);
    assert_eq!(report.faces, 1538);
    assert!(report.max_dropped_weight < 0.5, "{report:?}");
    assert!(
        m.no_association.iter().any(|b| *b),
        "the open wrist has faces"
    );
    assert!(m.no_association.iter().filter(|b| **b).count() < m.faces.len() / 4);
    // Zero shape and zero axis-angle pose (not PCA coefficients): the template itself.
    let s = m.shaped(&[0.0; 10]);
    let posed = m.pose(&s, &HandPose::default());
    for (i, (p, v)) in posed.vertices.iter().zip(&m.v_template).enumerate() {
        assert!((p - v).norm() < TOL, "vertex {i}: {p:?} vs {v:?}");
    }
    for k in 0..16 {
        assert!(
            (posed.joints[k] - m.joints_template[k]).norm() < TOL,
            "joint {k}"
        );
    }
    // Hand-sized (m): the wrist to the middle fingertip is 0.1–0.3 m.
    let d = (m.v_template[m.tips[2] as usize] - m.joints_template[0]).norm();
    assert!(d > 0.1 && d < 0.3, "wrist to middle tip {d} m");
}
