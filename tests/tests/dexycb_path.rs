#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The dataset path: a DexYCB-layout sequence (8 serials, 60 frames, with the real files'
//! quirks) goes through `dexrig import-dexycb`, then `dexrig fit`, then `dexrig eval` (checked
//! against the independent numpy reference, `tests/py/eval_reference.py`) and `dexrig export`
//! (each format read back; the `pose.npz` in numpy).
//!
//! The sequence is written by this test: the sim scene renders the WebXR hand (not the model
//! the tracker fits) grasping YCB scans for the 8 ring cameras, and the files are laid out as
//! dex-ycb-toolkit lays them out: `meta.yml` with `pcnn_init`, intrinsics with `depth:` and a
//! top-level `extrinsics: !!python/tuple`, `labels_*.npz` with `seg` (uint8, YCB ids, 255 the
//! hand), `pose_y` `(O,3,4)` in the camera frame, `pose_m`, `joint_3d` and `joint_2d`;
//! `pose.npz` with `pose_y` `[F,O,7]` float32 and `pose_m` `[F,1,51]`. Two depth PNGs of one
//! serial are deleted: they must be reported missing, not invented.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use dexrig_fit::camera::Camera;
use dexrig_fit::math::Pose;
use dexrig_fit::render::DepthImage;
use dexrig_sim::scene::{data_dir, quantise_mm, SceneSpec, SimHand, SimObjects, SimScene};
use npyz::WriterBuilder;

/// DexYCB serials (the real rig's), one per ring camera.
pub const SERIALS: [&str; 8] = [
    "836212060125",
    "839512060362",
    "840412060917",
    "841412060263",
    "932122060857",
    "932122060861",
    "932122061900",
    "932122062010",
];
/// Frames of the sequence.
pub const FRAMES: u32 = 60;
/// The first sim slot shown (the hand approaching the can).
const FIRST_SLOT: u64 = 60;
/// The serial whose two PNGs are deleted, and which frames.
const GAP_SERIAL: usize = 5;
const GAP_FRAMES: [u32; 2] = [20, 21];
/// DexYCB ids of the sim's YCB objects (can, cracker box, drill).
const YCB_IDS: [u32; 3] = [1, 2, 15];

fn tuple12(p: &Pose) -> String {
    let m = p.to_homogeneous();
    let mut v = Vec::new();
    for r in 0..3 {
        for c in 0..4 {
            v.push(format!("{:?}", m[(r, c)]));
        }
    }
    format!("!!python/tuple [{}]", v.join(", "))
}

fn write_png16(path: &Path, w: u32, h: u32, depth: &[u16]) {
    let file = std::fs::File::create(path).unwrap();
    let mut e = png::Encoder::new(std::io::BufWriter::new(file), w, h);
    e.set_color(png::ColorType::Grayscale);
    e.set_depth(png::BitDepth::Sixteen);
    let mut wr = e.write_header().unwrap();
    let bytes: Vec<u8> = depth.iter().flat_map(|d| d.to_be_bytes()).collect();
    wr.write_image_data(&bytes).unwrap();
    wr.finish().unwrap();
}

enum Arr {
    F32(Vec<u64>, Vec<f64>),
    F64(Vec<u64>, Vec<f64>),
    U8(Vec<u64>, Vec<u8>),
}

fn write_npz(path: &Path, arrays: &[(&str, Arr)]) {
    let mut npz = npyz::npz::NpzWriter::create(path).unwrap();
    for (name, a) in arrays {
        match a {
            Arr::F32(shape, v) => {
                let mut w = npz
                    .array::<f32>(name, Default::default())
                    .unwrap()
                    .default_dtype()
                    .shape(shape)
                    .begin_nd()
                    .unwrap();
                w.extend(v.iter().map(|x| *x as f32)).unwrap();
                w.finish().unwrap();
            }
            Arr::F64(shape, v) => {
                let mut w = npz
                    .array::<f64>(name, Default::default())
                    .unwrap()
                    .default_dtype()
                    .shape(shape)
                    .begin_nd()
                    .unwrap();
                w.extend(v.iter().copied()).unwrap();
                w.finish().unwrap();
            }
            Arr::U8(shape, v) => {
                let mut w = npz
                    .array::<u8>(name, Default::default())
                    .unwrap()
                    .default_dtype()
                    .shape(shape)
                    .begin_nd()
                    .unwrap();
                w.extend(v.iter().copied()).unwrap();
                w.finish().unwrap();
            }
        }
    }
    drop(npz);
}

fn xyzw_t(p: &Pose) -> [f64; 7] {
    let q = p.rotation.coords;
    let t = p.translation.vector;
    [q.x, q.y, q.z, q.w, t.x, t.y, t.z]
}

/// The sequence's folders.
pub struct Sequence {
    /// The dataset root (calibration/, models/, the subject folder).
    pub root: PathBuf,
    /// The sequence folder.
    pub seq: PathBuf,
    /// The YCB names of the objects, `ycb_ids` order.
    pub objects: Vec<String>,
}

/// Writes the DexYCB-layout sequence under `root`; `None` without the data folder.
pub fn write_sequence(root: &Path) -> Option<Sequence> {
    let data = data_dir()?;
    let scene = SimScene::with_spec(&SceneSpec {
        hand: SimHand::Webxr,
        objects: SimObjects::Ycb,
        ..SceneSpec::default()
    })
    .unwrap();
    let cams: Vec<Camera> = (0..SERIALS.len())
        .map(|i| scene.camera(i).clone())
        .collect();
    let k = cams[0].intrinsics;
    let (w, h) = (k.width, k.height);
    assert_eq!((w, h), (640, 480), "the sim cameras are DexYCB-sized");
    let calib = root.join("calibration");
    let ext_name = "20200702_151821";
    std::fs::create_dir_all(calib.join("intrinsics")).unwrap();
    std::fs::create_dir_all(calib.join(format!("extrinsics_{ext_name}"))).unwrap();
    let mut ext = String::from("extrinsics:\n");
    for (s, c) in SERIALS.iter().zip(&cams) {
        let i = c.intrinsics;
        std::fs::write(
            calib.join("intrinsics").join(format!("{s}_640x480.yml")),
            format!(
                "color:\n  fx: {:?}\n  fy: {:?}\n  ppx: {:?}\n  ppy: {:?}\ndepth:\n  fx: 385.0\n  fy: 385.0\n  ppx: 320.5\n  ppy: 240.5\nextrinsics: !!python/tuple [0.99, 0.01, 0.0, 0.015, -0.01, 0.99, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]\n",
                i.fx, i.fy, i.cx, i.cy
            ),
        )
        .unwrap();
        writeln!(ext, "  '{s}': {}", tuple12(&c.pose)).unwrap();
    }
    writeln!(ext, "  apriltag: {}", tuple12(&Pose::identity())).unwrap();
    writeln!(ext, "master: '{}'", SERIALS[0]).unwrap();
    std::fs::write(
        calib
            .join(format!("extrinsics_{ext_name}"))
            .join("extrinsics.yml"),
        ext,
    )
    .unwrap();
    let names: Vec<String> = scene.objects().iter().map(|o| o.name.clone()).collect();
    for n in &names {
        let d = root.join("models").join(n);
        std::fs::create_dir_all(&d).unwrap();
        std::fs::copy(
            data.join("ycb").join(format!("{n}.obj")),
            d.join("textured_simple.obj"),
        )
        .unwrap();
    }
    let seq = root.join("20200709-subject-01").join("20200709_141754");
    std::fs::create_dir_all(&seq).unwrap();
    let mut meta = String::from("serials:\n");
    for s in SERIALS {
        writeln!(meta, "- '{s}'").unwrap();
    }
    write!(
        meta,
        "num_frames: {FRAMES}\nycb_ids:\n- {}\n- {}\n- {}\nycb_grasp_ind: 0\nmano_sides:\n- right\nmano_calib:\n- 20200709-subject-01\nextrinsics: {ext_name}\npcnn_init:\n- - 0.0\n  - 0.0\n",
        YCB_IDS[0], YCB_IDS[1], YCB_IDS[2]
    )
    .unwrap();
    std::fs::write(seq.join("meta.yml"), meta).unwrap();

    let mut img = DepthImage::empty(w, h);
    let mut mm = vec![0u16; (w * h) as usize];
    let mut pose_y = Vec::new();
    let mut pose_m = Vec::new();
    for f in 0..FRAMES {
        let slot = FIRST_SLOT + u64::from(f);
        let objects = scene.object_poses(slot);
        let (hand, _) = scene.truth(slot);
        let keypoints = scene.keypoints(slot);
        for p in &objects {
            pose_y.extend(xyzw_t(p));
        }
        pose_m.extend(hand.to_params());
        for (i, (s, c)) in SERIALS.iter().zip(&cams).enumerate() {
            let dir = seq.join(s);
            std::fs::create_dir_all(&dir).unwrap();
            img.clear();
            scene.render(i, slot, &mut img);
            quantise_mm(&img, &mut mm);
            if !(i == GAP_SERIAL && GAP_FRAMES.contains(&f)) {
                write_png16(
                    &dir.join(format!("aligned_depth_to_color_{f:06}.png")),
                    w,
                    h,
                    &mm,
                );
            }
            // labels: seg (the can's id where the can is nearest, 255 elsewhere that is not
            // background: the test only needs the array's type and shape), poses in this
            // camera's frame.
            let seg: Vec<u8> = mm.iter().map(|d| if *d > 0 { 255 } else { 0 }).collect();
            let inv = c.pose.inverse();
            let mut y34 = Vec::new();
            for p in &objects {
                let m = (inv * p).to_homogeneous();
                for r in 0..3 {
                    for col in 0..4 {
                        y34.push(m[(r, col)]);
                    }
                }
            }
            let mut j3 = Vec::new();
            let mut j2 = Vec::new();
            for kp in &keypoints {
                let pc = inv * nalgebra::Point3::from(*kp);
                j3.extend([pc.x, pc.y, pc.z]);
                let ki = c.intrinsics;
                j2.extend([ki.fx * pc.x / pc.z + ki.cx, ki.fy * pc.y / pc.z + ki.cy]);
            }
            write_npz(
                &dir.join(format!("labels_{f:06}.npz")),
                &[
                    ("seg", Arr::U8(vec![u64::from(h), u64::from(w)], seg)),
                    ("pose_y", Arr::F32(vec![objects.len() as u64, 3, 4], y34)),
                    ("pose_m", Arr::F32(vec![1, 51], hand.to_params().to_vec())),
                    ("joint_3d", Arr::F32(vec![1, 21, 3], j3)),
                    ("joint_2d", Arr::F32(vec![1, 21, 2], j2)),
                ],
            );
        }
    }
    write_npz(
        &seq.join("pose.npz"),
        &[
            (
                "pose_y",
                Arr::F32(vec![u64::from(FRAMES), names.len() as u64, 7], pose_y),
            ),
            ("pose_m", Arr::F64(vec![u64::from(FRAMES), 1, 51], pose_m)),
        ],
    );
    Some(Sequence {
        root: root.to_path_buf(),
        seq,
        objects: names,
    })
}

fn work_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dexrig-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn no_data() {
    assert!(
        std::env::var("CI").as_deref() != Ok("true"),
        "the data folder (../shared/data or $DEXRIG_DATA) is missing; under CI=true that is a failure"
    );
    eprintln!("skipped: no data folder (../shared/data or $DEXRIG_DATA): the YCB scans and the WebXR hand are needed");
}

#[test]
fn dexycb_sequence_imports_fits_evaluates_and_exports() {
    let work = work_dir("dexycb-path");
    let t0 = std::time::Instant::now();
    let Some(s) = write_sequence(&work.join("DEX_YCB")) else {
        no_data();
        return;
    };
    eprintln!("sequence written: {:.1} s", t0.elapsed().as_secs_f64());
    let raw = work.join("raw.mcap");
    let summary = dexrig::import_dexycb::run(&dexrig::import_dexycb::ImportArgs {
        sequence: s.seq.clone(),
        out: raw.clone(),
        calibration: None,
        models: None,
        fps: 30.0,
        width: 640,
        height: 480,
        json: false,
        force: false,
    })
    .unwrap();
    assert_eq!(summary.frames, FRAMES);
    assert_eq!(summary.sets, FRAMES, "every frame has some camera's depth");
    assert_eq!(summary.truth_frames, FRAMES);
    assert_eq!(summary.keypoint_frames, FRAMES);
    assert_eq!(summary.objects, s.objects);
    for (i, c) in summary.serials.iter().enumerate() {
        assert_eq!(c.serial, SERIALS[i]);
        if i == GAP_SERIAL {
            assert_eq!((c.read, c.missing), (FRAMES - 2, 2), "{c:?}");
            assert_eq!(c.first_missing, GAP_FRAMES.to_vec());
        } else {
            assert_eq!((c.read, c.missing), (FRAMES, 0), "{c:?}");
        }
    }

    // The raw recording: each serial's depth, and the gap not filled.
    let r = dexrig::inspect::inspect(&raw).unwrap();
    assert!(r.complete, "{r:?}");
    for (i, s) in SERIALS.iter().enumerate() {
        let cam = r
            .cameras
            .get(*s)
            .unwrap_or_else(|| panic!("camera {s} not in the raw recording: {r:?}"));
        let want = if i == GAP_SERIAL { FRAMES - 2 } else { FRAMES };
        assert_eq!(cam.frames, u64::from(want), "{s}: {cam:?}");
        assert_eq!(cam.gaps, u64::from(i == GAP_SERIAL), "{s}: {cam:?}");
    }

    eprintln!("imported: {:.1} s", t0.elapsed().as_secs_f64());
    // Fitted offline, started from the recorded truth: this test checks the path and the
    // metrics, not the tracker's accuracy (`dexrig bench accuracy` does, from depth alone);
    // from truth, the hand is tracked in every set, so the hand metrics are compared too.
    let fit = work.join("fit.mcap");
    fit_all_sets(&raw, &fit, true);
    let poses = dexrig_e2e::fit_poses(&fit);
    assert_eq!(poses.len(), FRAMES as usize);
    for p in &poses {
        let gap = GAP_FRAMES.contains(&(p.frame_slot as u32));
        assert_eq!(p.cameras_present.len(), if gap { 7 } else { 8 }, "{p:?}");
        assert_eq!(
            p.cameras_missing.contains(&SERIALS[GAP_SERIAL].to_owned()),
            gap,
            "{p:?}"
        );
    }
    eprintln!("fitted: {:.1} s", t0.elapsed().as_secs_f64());
    evaluate(&work, &fit, &raw, &s);
    eprintln!("evaluated: {:.1} s", t0.elapsed().as_secs_f64());
    export_round_trip(&work, &fit, &cams_of(&s));
    from_depth_alone(&work, &raw, &s);
    let _ = std::fs::remove_dir_all(&work);
}

/// `dexrig fit` of `raw` into `out`, from the recorded truth or from depth alone; every set
/// is fitted.
fn fit_all_sets(raw: &Path, out: &Path, from_truth: bool) -> dexrig_track::offline::FitSummary {
    let fs = dexrig_track::offline::fit_recording(
        &dexrig_track::offline::FitOptions {
            recording: raw.to_path_buf(),
            out: out.to_path_buf(),
            init_from_truth: Some(from_truth),
            ..Default::default()
        },
        &mut |_| {},
    )
    .unwrap();
    assert_eq!(fs.sets, u64::from(FRAMES), "{fs:?}");
    fs
}

/// The same sequence fitted from depth alone, as a lab starting from a dataset would: no
/// truth, no configured pose. Every object must be found by the detector and scored by `dexrig
/// eval` against the recorded truth (before, the can was lost in all 60 sets).
fn from_depth_alone(work: &Path, raw: &Path, s: &Sequence) {
    let fit = work.join("fit-depth.mcap");
    let fs = fit_all_sets(raw, &fit, false);
    assert!(
        fs.object_detections >= s.objects.len() as u64,
        "every object needs a detection: {fs:?}"
    );
    let r = dexrig::eval::run(&dexrig::eval::EvalArgs {
        recording: fit.clone(),
        truth: Some(raw.to_path_buf()),
        json: true,
        plot: None,
        no_vsd: true,
        models_info: None,
        force: false,
    })
    .unwrap();
    eprintln!(
        "from depth alone: {}",
        serde_json::to_value(&r).unwrap()["objects"]
    );
    assert_eq!(r.objects.len(), s.objects.len(), "{:?}", r.objects.keys());
    for (name, o) in &r.objects {
        // Found within the first sets (one detection per job, each on the set after it) and
        // held: scored in nearly every frame, and right (ADD-S under 10 % of the diameter)
        // in nearly all of those.
        assert!(
            o.report.frames + 10 >= FRAMES as usize,
            "{name}: posed in only {} of {FRAMES} frames ({} missed)",
            o.report.frames,
            o.missed
        );
        assert!(
            o.report.recall_add_s_10pct >= 0.9,
            "{name}: only {:.0} % of its frames within 10 % of its diameter (ADD-S mean {:.1} mm)",
            o.report.recall_add_s_10pct * 100.0,
            o.report.add_s_mm
        );
    }
}

/// The first key (path) where two JSON reports differ by more than 1e-6 (relative above 1).
fn first_mismatch(path: &str, a: &serde_json::Value, b: &serde_json::Value) -> Option<String> {
    use serde_json::Value;
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            for (k, v) in x {
                let Some(w) = y.get(k) else {
                    return Some(format!("{path}.{k}: missing in the reference"));
                };
                if let Some(m) = first_mismatch(&format!("{path}.{k}"), v, w) {
                    return Some(m);
                }
            }
            None
        }
        (Value::Array(x), Value::Array(y)) => {
            if x.len() != y.len() {
                return Some(format!("{path}: {} values against {}", x.len(), y.len()));
            }
            x.iter()
                .zip(y)
                .enumerate()
                .find_map(|(i, (v, w))| first_mismatch(&format!("{path}[{i}]"), v, w))
        }
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            ((x - y).abs() > 1e-6 * x.abs().max(y.abs()).max(1.0))
                .then(|| format!("{path}: {x} against the reference's {y}"))
        }
        _ => (a != b).then(|| format!("{path}: {a} against the reference's {b}")),
    }
}

/// `dexrig eval` on the fitted recording, against the numpy reference reading the same files
/// itself (`tests/py/eval_recording.py`); the plot is written.
fn evaluate(work: &Path, fit: &Path, raw: &Path, s: &Sequence) {
    let plot = work.join("eval.png");
    // BOP's models_info.json: the cracker box (ycb id 2) symmetric under a half turn about its
    // z axis (a discrete symmetry; 4×4 row-major, mm). (Continuous ones, 315 rotations each,
    // are compared with the reference in eval/tests/reference.rs.)
    let info = work.join("models_info.json");
    std::fs::write(
        &info,
        r#"{"2": {"diameter": 0.0, "symmetries_discrete": [[-1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]]}}"#,
    )
    .unwrap();
    let args = dexrig::eval::EvalArgs {
        recording: fit.to_path_buf(),
        truth: Some(raw.to_path_buf()),
        json: true,
        plot: Some(plot.clone()),
        no_vsd: false,
        models_info: Some(info.clone()),
        force: false,
    };
    let r = dexrig::eval::run(&args).unwrap();
    dexrig::eval_plot::plot(&r, &plot, &args).unwrap();
    assert_eq!(r.sets, FRAMES as usize);
    assert_eq!(r.objects.keys().cloned().collect::<Vec<_>>(), {
        let mut n = s.objects.clone();
        n.sort();
        n
    });
    for (name, o) in &r.objects {
        assert_eq!(o.report.frames + o.missed, FRAMES as usize, "{name}: {o:?}");
        assert!(
            o.report.vsd_recall.is_some(),
            "{name}: no VSD though the fit has depth"
        );
    }
    let png = std::fs::read(&plot).unwrap();
    assert!(
        png.starts_with(b"\x89PNG"),
        "{} is not a PNG",
        plot.display()
    );
    let ours = serde_json::to_value(&r).unwrap();
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("py/eval_recording.py");
    let out = std::process::Command::new(dexrig_e2e::python_reader())
        .arg(&script)
        .arg(fit)
        .arg("--truth")
        .arg(raw)
        .arg("--models-info")
        .arg(&info)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}: {}",
        script.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let reference: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for key in ["objects", "hand"] {
        if let Some(m) = first_mismatch(key, &ours[key], &reference[key]) {
            panic!(
                "dexrig eval and the numpy reference differ at {m}\nours: {}\nreference: {}",
                ours[key], reference[key]
            );
        }
    }
    eprintln!("dexrig eval: {}", ours["objects"]);
    eprintln!("hand: {}", ours["hand"]);
    let hand = r
        .hand
        .as_ref()
        .expect("the hand, started from truth, is scored");
    assert!(hand.report.frames > 0, "{hand:?}");
}

/// `T_world_camera` of each serial, as the test wrote them.
fn cams_of(_s: &Sequence) -> Vec<Pose> {
    let scene = SimScene::with_spec(&SceneSpec {
        hand: SimHand::Webxr,
        objects: SimObjects::Ycb,
        ..SceneSpec::default()
    })
    .unwrap();
    (0..SERIALS.len()).map(|i| scene.camera(i).pose).collect()
}

fn pose7(v: &serde_json::Value) -> Option<Pose> {
    let a: Vec<f64> = v
        .as_array()?
        .iter()
        .filter_map(serde_json::Value::as_f64)
        .collect();
    dexrig::export::pose_of(&a)
}

/// Each format written and read back against the fitted `/fit/poses`.
fn export_round_trip(work: &Path, fit: &Path, cams: &[Pose]) {
    use dexrig::export::{run, ExportArgs, Format};
    let sets = all_poses(fit);
    let n_obj = sets[0]["objects"].as_array().unwrap().len();
    // dexycb: pose.npz, read back in numpy (shapes) and here (values).
    let npz = work.join("pose.npz");
    let s = run(&ExportArgs {
        recording: fit.to_path_buf(),
        format: Format::Dexycb,
        out: npz.clone(),
        force: false,
    })
    .unwrap();
    assert_eq!(s.rows, sets.len());
    let py = std::process::Command::new(dexrig_e2e::python_reader())
        .arg("-c")
        .arg("import sys, json, numpy as np; d = np.load(sys.argv[1]); print(json.dumps({k: [list(d[k].shape), str(d[k].dtype)] for k in d.files}))")
        .arg(&npz)
        .output()
        .unwrap();
    assert!(
        py.status.success(),
        "numpy: {}",
        String::from_utf8_lossy(&py.stderr)
    );
    let shapes: serde_json::Value = serde_json::from_slice(&py.stdout).unwrap();
    let f = sets.len();
    assert_eq!(
        shapes["pose_y"],
        serde_json::json!([[f, n_obj, 7], "float64"]),
        "{shapes}"
    );
    assert_eq!(
        shapes["pose_m"],
        serde_json::json!([[f, 1, 51], "float64"]),
        "{shapes}"
    );
    assert_eq!(
        shapes["frame_slot"],
        serde_json::json!([[f], "int64"]),
        "{shapes}"
    );
    let file = std::io::BufReader::new(std::fs::File::open(&npz).unwrap());
    let mut arch = npyz::npz::NpzArchive::new(file).unwrap();
    let y: Vec<f64> = arch.by_name("pose_y").unwrap().unwrap().into_vec().unwrap();
    let m: Vec<f64> = arch.by_name("pose_m").unwrap().unwrap().into_vec().unwrap();
    for (i, set) in sets.iter().enumerate() {
        for k in 0..n_obj {
            let want: Vec<f64> = set["objects"][k]["pose_xyzw_t"]
                .as_array()
                .map_or(vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], |a| {
                    a.iter().map(|v| v.as_f64().unwrap()).collect()
                });
            assert_eq!(
                &y[(i * n_obj + k) * 7..(i * n_obj + k + 1) * 7],
                &want[..],
                "set {i} object {k}"
            );
        }
        let hp: Vec<f64> = set["hand"]["params"].as_array().map_or(vec![0.0; 51], |a| {
            a.iter().map(|v| v.as_f64().unwrap()).collect()
        });
        assert_eq!(&m[i * 51..(i + 1) * 51], &hp[..], "set {i} hand");
    }
    // bop: every found object in every camera; T_world_camera · (R, t) is the fitted pose.
    let csv = work.join("bop.csv");
    let s = run(&ExportArgs {
        recording: fit.to_path_buf(),
        format: Format::Bop,
        out: csv.clone(),
        force: false,
    })
    .unwrap();
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("scene_id,im_id,obj_id,score,R,t,time"));
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), s.rows);
    let found: usize = sets
        .iter()
        .map(|x| {
            x["objects"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|o| !o["pose_xyzw_t"].is_null())
                .count()
        })
        .sum();
    assert_eq!(rows.len(), found * cams.len());
    for row in rows {
        let c: Vec<&str> = row.split(',').collect();
        assert_eq!(c.len(), 7, "{row}");
        let cam: usize = c[0].parse().unwrap();
        let slot: u64 = c[1].parse().unwrap();
        let obj_id: u32 = c[2].parse().unwrap();
        let k = YCB_IDS.iter().position(|i| *i == obj_id).unwrap();
        let r: Vec<f64> = c[4].split(' ').map(|v| v.parse().unwrap()).collect();
        let t: Vec<f64> = c[5].split(' ').map(|v| v.parse().unwrap()).collect();
        let rot = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_row_slice(&r));
        let t_co = Pose::from_parts(
            nalgebra::Translation3::new(t[0] / 1000.0, t[1] / 1000.0, t[2] / 1000.0),
            nalgebra::UnitQuaternion::from_rotation_matrix(&rot),
        );
        let set = sets.iter().find(|x| x["frame_slot"] == slot).unwrap();
        let want = pose7(&set["objects"][k]["pose_xyzw_t"]).unwrap();
        let got = cams[cam - 1] * t_co;
        let (dt, da) = (
            (got.translation.vector - want.translation.vector).norm(),
            got.rotation.angle_to(&want.rotation),
        );
        assert!(
            dt < 1e-9 && da < 1e-6,
            "{row}: {dt} m, {da} rad from the fitted pose"
        );
    }
    // hpe: 64 numbers per line; the keypoints back in the world are the fitted ones.
    let txt = work.join("hpe.txt");
    let s = run(&ExportArgs {
        recording: fit.to_path_buf(),
        format: Format::Hpe,
        out: txt.clone(),
        force: false,
    })
    .unwrap();
    let tracked: Vec<&serde_json::Value> = sets.iter().filter(|x| x["hand"].is_object()).collect();
    assert_eq!(s.rows, tracked.len() * cams.len());
    let frames = sets
        .iter()
        .map(|x| x["frame_slot"].as_u64().unwrap())
        .max()
        .unwrap()
        + 1;
    for line in std::fs::read_to_string(&txt).unwrap().lines() {
        let v: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
        assert_eq!(v.len(), 64, "{line}");
        let index = v[0] as u64;
        let (cam, slot) = ((index / frames) as usize, index % frames);
        let set = sets.iter().find(|x| x["frame_slot"] == slot).unwrap();
        for j in 0..21 {
            let p = cams[cam]
                * (nalgebra::Point3::new(v[1 + 3 * j], v[2 + 3 * j], v[3 + 3 * j]) / 1000.0);
            let want = &set["hand"]["keypoints"][j];
            for (a, b) in [p.x, p.y, p.z].iter().zip(want.as_array().unwrap()) {
                let d = (a - b.as_f64().unwrap()).abs();
                assert!(d < 1e-9, "keypoint {j} {d} m from the fitted one: {line}");
            }
        }
    }
}

/// Every `/fit/poses` message, as JSON.
fn all_poses(path: &Path) -> Vec<serde_json::Value> {
    let bytes = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .filter_map(Result::ok)
        .filter(|m| m.channel.topic == "/fit/poses")
        .map(|m| serde_json::from_slice(&m.data).unwrap())
        .collect()
}
