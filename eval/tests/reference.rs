#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The crate against `tests/py/eval_reference.py`, an independent numpy implementation of the
//! same upstream definitions: a seeded random rig (3 cameras, a box without symmetry and a can
//! with a continuous + discrete symmetry, 60 frames of noisy estimates with gross errors,
//! observed depth with a table, an occluder, noise and holes, 60 frames of hand keypoints) is
//! evaluated by both and every reported number compared (1e-6 mm absolute for lengths, 1e-6
//! relative otherwise).
//!
//! The interpreter is `$DEXRIG_PYTHON` (it needs numpy). Without it, or without numpy, the
//! test is skipped with a message — unless `CI=true`, where it fails. `DEXRIG_EVAL_KEEP=1`
//! keeps the written input (JSON + `.npy` depth) in the temporary directory it prints.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use dexrig_eval::npy;
use dexrig_eval::{
    evaluate_input, symmetry_transformations, CameraSpec, ContinuousSymmetry, DepthInput, DepthRef,
    DepthStore, EvalInput, HandFrame, HandInput, ObjectFrame, ObjectInput, OwnedDepth, Pose7,
    Symmetry,
};
use dexrig_fit::camera::{Camera, Intrinsics};
use dexrig_fit::math::{look_at, Pose, Vec3};
use dexrig_fit::mesh::shapes::{box_mesh, cylinder_mesh};
use dexrig_fit::mesh::Mesh;
use dexrig_fit::render::{render_depth, DepthImage, RenderItem};
use dexrig_fit::rng::Rng;
use nalgebra::{Translation3, UnitQuaternion};
use serde_json::Value;

const FRAMES: u64 = 60;

fn python() -> Option<PathBuf> {
    let ci = std::env::var("CI").is_ok_and(|v| v == "true");
    let skip = |why: String| {
        assert!(!ci, "CI=true and the Python reference cannot run: {why}");
        eprintln!("SKIPPED eval reference comparison: {why}");
        None
    };
    let Ok(py) = std::env::var("DEXRIG_PYTHON") else {
        return skip("DEXRIG_PYTHON is not set (an interpreter with numpy)".into());
    };
    match Command::new(&py)
        .args(["-c", "import numpy; print(numpy.__version__)"])
        .output()
    {
        Ok(o) if o.status.success() => {
            eprintln!(
                "python {py}, numpy {}",
                String::from_utf8_lossy(&o.stdout).trim()
            );
            Some(PathBuf::from(py))
        }
        Ok(o) => skip(format!(
            "{py} cannot import numpy: {}",
            String::from_utf8_lossy(&o.stderr).trim()
        )),
        Err(e) => skip(format!("{py} does not run: {e}")),
    }
}

fn pose7(p: &Pose) -> Pose7 {
    let q = p.rotation.quaternion().coords; // (i, j, k, w)
    let t = p.translation.vector;
    [q[0], q[1], q[2], q[3], t.x, t.y, t.z]
}

fn mesh_parts(m: &Mesh) -> (Vec<[f64; 3]>, Vec<[u32; 3]>) {
    (
        m.vertices().iter().map(|v| [v.x, v.y, v.z]).collect(),
        m.faces().to_vec(),
    )
}

fn random_rotation(rng: &mut Rng, max_angle: f64) -> UnitQuaternion<f64> {
    let axis = rng.unit_vector();
    UnitQuaternion::from_scaled_axis(axis * rng.range(0.0, max_angle))
}

/// Estimates: small noise, and gross errors on some frames.
fn estimate(rng: &mut Rng, gt: &Pose, i: u64) -> Pose {
    let mut t =
        gt.translation.vector + Vec3::new(rng.gaussian(), rng.gaussian(), rng.gaussian()) * 0.004;
    let mut r = random_rotation(rng, 0.06) * gt.rotation;
    if i % 9 == 4 {
        t += rng.unit_vector() * 0.06;
    }
    if i % 13 == 7 {
        r = UnitQuaternion::from_scaled_axis(rng.unit_vector() * std::f64::consts::FRAC_PI_2) * r;
    }
    if i == 31 {
        t += Vec3::new(0.5, 0.0, 0.0);
    }
    Pose::from_parts(Translation3::from(t), r)
}

struct Rig {
    input: EvalInput,
    depth: DepthStore,
    npy_files: Vec<(String, Vec<u8>)>,
}

fn build_rig() -> Rig {
    let mut rng = Rng::new(20240611);
    // Cameras on a ring around the workspace, two resolutions (MSPD's 640 / width scaling).
    let target = Vec3::new(0.0, 0.0, 0.05);
    let sizes = [(320u32, 240u32), (256, 192), (320, 240)];
    let mut cameras = Vec::new();
    let mut fit_cams = Vec::new();
    for (k, (w, h)) in sizes.iter().enumerate() {
        let a = k as f64 * 2.1 + 0.3;
        let eye = Vec3::new(0.75 * a.cos(), 0.75 * a.sin(), 0.45 + 0.05 * k as f64);
        let pose = look_at(&eye, &target, &Vec3::z());
        let intr = Intrinsics::d415_640x480().scaled_to(*w, *h);
        let spec = CameraSpec {
            serial: format!("cam{k}"),
            fx: intr.fx,
            fy: intr.fy,
            cx: intr.cx,
            cy: intr.cy,
            width: *w,
            height: *h,
            t_world_camera: pose7(&pose),
        };
        cameras.push(spec);
        fit_cams.push(Camera {
            serial: format!("cam{k}"),
            intrinsics: intr,
            pose,
        });
    }

    // A box without symmetry and a can with a continuous symmetry about z and a flip.
    let box_m = box_mesh(Vec3::new(0.16, 0.08, 0.05), 0.04);
    let can_m = cylinder_mesh(0.035, 0.10, 16, 1);
    let (box_pts, box_faces) = mesh_parts(&box_m);
    let (can_pts, can_faces) = mesh_parts(&can_m);
    let flip = Symmetry {
        r: [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]],
        t: [0.0; 3],
    };
    let can_syms = symmetry_transformations(
        &[flip],
        &[ContinuousSymmetry {
            axis: [0.0, 0.0, 1.0],
            offset: [0.0; 3],
        }],
        dexrig_eval::object::BOP_MAX_SYM_DISC_STEP,
    );
    assert_eq!(can_syms.len(), 630);

    // A table (gridded, so the renderer's near-plane rule drops only what is near a camera)
    // and a floating occluder, for the observed depth only.
    let table = box_mesh(Vec3::new(1.2, 1.2, 0.02), 0.1);
    let table_pose = Pose::translation(0.0, 0.0, -0.01);
    let occluder = box_mesh(Vec3::new(0.06, 0.04, 0.03), 0.02);

    let mut box_frames = Vec::new();
    let mut can_frames = Vec::new();
    let mut depth = DepthStore::new();
    let mut refs = Vec::new();
    let mut npy_files = Vec::new();
    for i in 0..FRAMES {
        let slot = 1000 + 3 * i;
        let box_gt = Pose::from_parts(
            Translation3::new(rng.range(-0.15, 0.0), rng.range(-0.1, 0.1), 0.025),
            UnitQuaternion::from_scaled_axis(Vec3::z() * rng.range(-3.1, 3.1)),
        );
        let can_gt = Pose::from_parts(
            Translation3::new(rng.range(0.03, 0.15), rng.range(-0.1, 0.1), 0.05),
            UnitQuaternion::from_scaled_axis(Vec3::z() * rng.range(-3.1, 3.1)),
        );
        let occ_pose = Pose::from_parts(
            Translation3::new(
                rng.range(-0.2, 0.2),
                rng.range(-0.2, 0.2),
                rng.range(0.1, 0.2),
            ),
            random_rotation(&mut rng, 3.0),
        );
        let box_est = estimate(&mut rng, &box_gt, i);
        let can_est = estimate(&mut rng, &can_gt, i + 5);
        box_frames.push(ObjectFrame {
            frame_slot: slot,
            est: pose7(&box_est),
            gt: pose7(&box_gt),
        });
        can_frames.push(ObjectFrame {
            frame_slot: slot,
            est: pose7(&can_est),
            gt: pose7(&can_gt),
        });
        for (k, cam) in fit_cams.iter().enumerate() {
            if (i + k as u64).is_multiple_of(11) {
                continue; // no depth for this (frame, camera)
            }
            let items = [
                RenderItem {
                    vertices: table.vertices(),
                    faces: table.faces(),
                    pose: table_pose,
                },
                RenderItem {
                    vertices: box_m.vertices(),
                    faces: box_m.faces(),
                    pose: box_gt,
                },
                RenderItem {
                    vertices: can_m.vertices(),
                    faces: can_m.faces(),
                    pose: can_gt,
                },
                RenderItem {
                    vertices: occluder.vertices(),
                    faces: occluder.faces(),
                    pose: occ_pose,
                },
            ];
            let (w, h) = (cam.intrinsics.width, cam.intrinsics.height);
            let mut img = DepthImage::empty(w, h);
            render_depth(cam, &items, &mut img);
            for d in &mut img.data {
                if *d > 0.0 {
                    *d += (rng.gaussian() * 0.0015) as f32;
                    if rng.uniform() < 0.03 {
                        *d = 0.0;
                    }
                }
            }
            let serial = cam.serial.clone();
            let file = format!("depth/{slot}_{serial}.npy");
            let (owned, bytes) = if k == 0 {
                let mm: Vec<u16> = img
                    .data
                    .iter()
                    .map(|d| (f64::from(*d) * 1000.0).round().clamp(0.0, 65535.0) as u16)
                    .collect();
                let bytes = npy::encode_u16(w, h, &mm);
                (
                    OwnedDepth::Millimetres {
                        width: w,
                        height: h,
                        data: mm,
                    },
                    bytes,
                )
            } else {
                let bytes = npy::encode_f32(w, h, &img.data);
                (
                    OwnedDepth::Metres {
                        width: w,
                        height: h,
                        data: img.data,
                    },
                    bytes,
                )
            };
            depth.insert(slot, &serial, owned);
            refs.push(DepthRef {
                frame_slot: slot,
                serial,
                path: file.clone(),
            });
            npy_files.push((file, bytes));
        }
    }

    // Hand: a fixed 21-keypoint shape moved around; noisy estimates, some scaled and rotated
    // (which Procrustes removes) and some with gross errors.
    let shape: Vec<Vec3> = (0..21)
        .map(|_| {
            Vec3::new(
                rng.range(-0.08, 0.08),
                rng.range(-0.05, 0.05),
                rng.range(0.0, 0.06),
            )
        })
        .collect();
    let mut hand_frames = Vec::new();
    for i in 0..FRAMES {
        let pose = Pose::from_parts(
            Translation3::new(
                rng.range(-0.1, 0.1),
                rng.range(-0.1, 0.1),
                rng.range(0.1, 0.3),
            ),
            random_rotation(&mut rng, 3.0),
        );
        let gt: Vec<Vec3> = shape
            .iter()
            .map(|p| pose.transform_point(&(*p).into()).coords)
            .collect();
        let mut est: Vec<Vec3> = gt
            .iter()
            .map(|p| p + Vec3::new(rng.gaussian(), rng.gaussian(), rng.gaussian()) * 0.008)
            .collect();
        if i % 10 == 3 {
            let c = est.iter().sum::<Vec3>() / 21.0;
            let r = random_rotation(&mut rng, 0.3);
            est = est
                .iter()
                .map(|p| c + r * ((p - c) * 1.1) + Vec3::new(0.02, 0.0, 0.0))
                .collect();
        }
        if i % 17 == 5 {
            for p in est.iter_mut().step_by(3) {
                *p += rng.unit_vector() * 0.08;
            }
        }
        hand_frames.push(HandFrame {
            frame_slot: 1000 + 3 * i,
            est: est.iter().map(|p| [p.x, p.y, p.z]).collect(),
            gt: gt.iter().map(|p| [p.x, p.y, p.z]).collect(),
        });
    }

    let input = EvalInput {
        objects: vec![
            ObjectInput {
                name: "box".into(),
                diameter_m: dexrig_eval::diameter_m(&box_pts),
                points: box_pts,
                faces: box_faces,
                symmetries: dexrig_eval::symmetries_none(),
                frames: box_frames,
            },
            ObjectInput {
                name: "can".into(),
                diameter_m: dexrig_eval::diameter_m(&can_pts),
                points: can_pts,
                faces: can_faces,
                symmetries: can_syms,
                frames: can_frames,
            },
        ],
        cameras,
        hand: Some(HandInput {
            frames: hand_frames,
        }),
        depth: Some(DepthInput { images: refs }),
    };
    Rig {
        input,
        depth,
        npy_files,
    }
}

/// The first difference between the two reports, as `path: rust vs python`.
fn first_difference(path: &str, a: &Value, b: &Value) -> Option<String> {
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let mut kx: Vec<&String> = x.keys().collect();
            let mut ky: Vec<&String> = y.keys().collect();
            kx.sort();
            ky.sort();
            if kx != ky {
                return Some(format!("{path}: keys {kx:?} vs {ky:?}"));
            }
            kx.iter()
                .find_map(|k| first_difference(&format!("{path}.{k}"), &x[*k], &y[*k]))
        }
        (Value::Array(x), Value::Array(y)) => {
            if x.len() != y.len() {
                return Some(format!("{path}: {} vs {} elements", x.len(), y.len()));
            }
            x.iter()
                .zip(y)
                .enumerate()
                .find_map(|(i, (p, q))| first_difference(&format!("{path}[{i}]"), p, q))
        }
        (Value::Number(x), Value::Number(y)) => {
            let (p, q) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            let ok = if path.ends_with(".frames") || path.contains("frame_slot") {
                x.as_u64().is_some() && x.as_u64() == y.as_u64()
            } else if path.contains("_mm") {
                (p - q).abs() <= 1e-6
            } else {
                p == q || (p - q).abs() <= 1e-6 * p.abs().max(q.abs())
            };
            (!ok).then(|| format!("{path}: rust {p} vs python {q} (diff {:e})", p - q))
        }
        _ if a == b => None,
        _ => Some(format!("{path}: rust {a} vs python {b}")),
    }
}

fn write_files(dir: &Path, rig: &Rig) -> PathBuf {
    std::fs::create_dir_all(dir.join("depth")).unwrap();
    for (name, bytes) in &rig.npy_files {
        std::fs::write(dir.join(name), bytes).unwrap();
    }
    let json = dir.join("input.json");
    std::fs::write(&json, serde_json::to_vec(&rig.input).unwrap()).unwrap();
    json
}

#[test]
fn reports_match_the_independent_python_reference() {
    let rig = build_rig();

    // The input document round-trips (the CLI's --dump-input writes exactly this).
    let text = serde_json::to_string(&rig.input).unwrap();
    let back: EvalInput = serde_json::from_str(&text).unwrap();
    assert_eq!(back, rig.input);

    let t0 = Instant::now();
    let ours = evaluate_input(&rig.input, &rig.depth).unwrap();
    eprintln!("rust evaluation: {:.2} s", t0.elapsed().as_secs_f64());

    // The data must exercise every metric: nothing trivially 0 or 1.
    for (name, r) in &ours.objects {
        eprintln!("rust {name}: {r:?}");
        let vsd = r.vsd_recall.expect("VSD computed");
        for (what, v) in [
            ("auc_add", r.auc_add),
            ("auc_add_s", r.auc_add_s),
            ("recall_add_10pct", r.recall_add_10pct),
            ("recall_add_s_10pct", r.recall_add_s_10pct),
            ("mssd_recall", r.mssd_recall),
            ("mspd_recall", r.mspd_recall),
            ("vsd_recall", vsd),
        ] {
            assert!(v > 0.02 && v < 0.98, "{name}.{what} = {v} is degenerate");
        }
        assert!(r.add_s_mm < r.add_mm, "{name}: ADD-S ≥ ADD");
        assert_eq!(r.frames, FRAMES as usize);
    }
    let hand = ours.hand.as_ref().unwrap();
    eprintln!("rust hand: {hand:?}");
    assert!(hand.pa_mpjpe_mm < hand.mpjpe_mm);
    assert!(hand.auc_50mm > 0.02 && hand.auc_50mm < 0.98);
    assert_eq!(hand.per_keypoint_mm.len(), 21);

    let Some(py) = python() else {
        return;
    };
    let dir = std::env::temp_dir().join(format!("dexrig-eval-reference-{}", std::process::id()));
    let json = write_files(&dir, &rig);
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/py/eval_reference.py");
    let t1 = Instant::now();
    let out = Command::new(&py)
        .arg(&script)
        .arg("--series")
        .arg(&json)
        .output()
        .unwrap();
    eprintln!("python reference: {:.2} s", t1.elapsed().as_secs_f64());
    assert!(
        out.status.success(),
        "the reference failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut theirs: Value = serde_json::from_slice(&out.stdout).unwrap();
    let their_series = theirs
        .as_object_mut()
        .unwrap()
        .remove("series")
        .expect("series");
    let ours_v = serde_json::to_value(&ours).unwrap();
    if std::env::var_os("DEXRIG_EVAL_KEEP").is_some() {
        eprintln!("kept the input in {}", dir.display());
    } else {
        std::fs::remove_dir_all(&dir).ok();
    }
    if let Some(d) = first_difference("", &ours_v, &theirs) {
        panic!("Rust and the Python reference differ at {d}\nrust: {ours_v}\npython: {theirs}");
    }
    // Per-frame errors too (every VSD error of every (frame, camera), every MSPD, ...).
    let our_series = series(&rig);
    if let Some(d) = first_difference("series", &our_series, &their_series) {
        panic!("Rust and the Python reference differ at {d}");
    }
    let vsd_count = our_series["can"]["vsd"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|f| f.as_array().unwrap())
        .filter(|v| !v.is_null())
        .count();
    eprintln!("per-frame series identical to 1e-6, incl. {vsd_count} VSD (frame, camera) pairs per object");
    for name in ["box", "can"] {
        for key in ["add_mm", "add_s_mm", "mssd_mm", "mspd_px", "vsd"] {
            eprintln!(
                "max |rust − python| {name}.{key}: {:e}",
                max_abs_diff(&our_series[name][key], &their_series[name][key])
            );
        }
    }
    for key in [
        "mpjpe_mm",
        "pa_mpjpe_mm",
        "auc_50mm",
        "pa_auc_50mm",
        "per_keypoint_mm",
    ] {
        eprintln!(
            "max |rust − python| hand.{key}: {:e}",
            max_abs_diff(&ours_v["hand"][key], &theirs["hand"][key])
        );
    }
}

/// The largest absolute difference between corresponding numbers (0 when none).
fn max_abs_diff(a: &Value, b: &Value) -> f64 {
    match (a, b) {
        (Value::Array(x), Value::Array(y)) => x
            .iter()
            .zip(y)
            .map(|(p, q)| max_abs_diff(p, q))
            .fold(0.0, f64::max),
        (Value::Number(x), Value::Number(y)) => (x.as_f64().unwrap() - y.as_f64().unwrap()).abs(),
        _ => 0.0,
    }
}

/// The per-frame errors of each object in the layout of the reference's `--series`.
fn series(rig: &Rig) -> Value {
    let mut out = serde_json::Map::new();
    for o in &rig.input.objects {
        let e = dexrig_eval::evaluate_object(&o.model(), &rig.input.cameras, &o.frames, &rig.depth)
            .unwrap();
        let col = |f: &dyn Fn(&dexrig_eval::ObjectFrameErrors) -> Value| {
            Value::Array(e.frames.iter().map(f).collect())
        };
        out.insert(
            o.name.clone(),
            serde_json::json!({
                "frame_slot": col(&|f| f.frame_slot.into()),
                "add_mm": col(&|f| serde_json::to_value(f.add_mm).unwrap()),
                "add_s_mm": col(&|f| serde_json::to_value(f.add_s_mm).unwrap()),
                "mssd_mm": col(&|f| serde_json::to_value(f.mssd_mm).unwrap()),
                "mspd_px": col(&|f| serde_json::to_value(&f.mspd_px).unwrap()),
                "vsd": col(&|f| serde_json::to_value(&f.vsd).unwrap()),
            }),
        );
    }
    Value::Object(out)
}

#[test]
fn without_depth_or_hand_vsd_and_the_hand_are_null_in_both() {
    let mut rig = build_rig();
    rig.input.depth = None;
    rig.input.hand = None;
    for o in &mut rig.input.objects {
        o.frames.truncate(12);
    }
    let ours = evaluate_input(&rig.input, &dexrig_eval::NoDepth).unwrap();
    let ours_v = serde_json::to_value(&ours).unwrap();
    for r in ours.objects.values() {
        assert!(r.vsd_recall.is_none() && r.bop_ar.is_none());
        assert_eq!(r.frames, 12);
    }
    assert!(ours_v["hand"].is_null());
    let Some(py) = python() else {
        return;
    };
    let dir = std::env::temp_dir().join(format!("dexrig-eval-reference-nd-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let json = dir.join("input.json");
    std::fs::write(&json, serde_json::to_vec(&rig.input).unwrap()).unwrap();
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/py/eval_reference.py");
    let out = Command::new(&py).arg(&script).arg(&json).output().unwrap();
    std::fs::remove_dir_all(&dir).ok();
    assert!(
        out.status.success(),
        "the reference failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let theirs: Value = serde_json::from_slice(&out.stdout).unwrap();
    if let Some(d) = first_difference("", &ours_v, &theirs) {
        panic!("Rust and the Python reference differ at {d}");
    }
}
