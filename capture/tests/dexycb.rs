//! The DexYCB source on small sequences the tests write (2 serials × 3 frames of 64×48, with
//! calibration and pose.npz): frames and truth as written, end or loop, and every bad input
//! named by file and field. Then a real `dexrig-capture --source dexycb` process publishing
//! a sequence over iceoryx2 and stopping at its end.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use dexrig_capture::dexycb::{DexYcbConfig, DexYcbSource, NO_POSE};
use dexrig_capture::{Source, SourceError};
use npyz::WriterBuilder;

const A: &str = "836212060125";
const B: &str = "840412060917";
const W: u32 = 64;
const H: u32 = 48;
const F: u32 = 3;
const OBJECTS: usize = 2;

/// Depth (mm) of camera `cam` at frame `f`, pixel (x, y).
fn depth(cam: usize, f: u32, x: u32, y: u32) -> u16 {
    (300 + 1000 * cam as u32 + 100 * f + (x * 7 + y * 13) % 97) as u16
}

/// Object `i`'s pose at frame `f`: quaternion x y z w (about z by 0.1·f rad), translation (m).
/// Object 1 is unannotated in frame 0.
fn object_pose(f: u32, i: usize) -> [f64; 7] {
    if i == 1 && f == 0 {
        return NO_POSE;
    }
    let a = 0.1 * f64::from(f) + i as f64;
    [
        0.0,
        0.0,
        (a / 2.0).sin(),
        (a / 2.0).cos(),
        0.1 * f64::from(f),
        0.2,
        0.3 + i as f64,
    ]
}

fn hand_param(f: u32, k: usize) -> f64 {
    0.01 * f64::from(f) + 0.001 * k as f64
}

static N: AtomicUsize = AtomicUsize::new(0);

struct Fixture {
    root: PathBuf,
}

const EXT: &str = "extrinsics:\n  '836212060125': !!python/tuple [1.0, 0.0, 0.0, 0.1, 0.0, 1.0, 0.0, 0.2, 0.0, 0.0, 1.0, 0.3]\n  '840412060917': !!python/tuple [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]\n  apriltag: !!python/tuple [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.9]\nmaster: '840412060917'\n";

fn meta_yml() -> String {
    format!(
        "serials:\n- '{A}'\n- '{B}'\nnum_frames: {F}\nycb_ids:\n- 1\n- 11\nycb_grasp_ind: 1\nmano_sides:\n- right\nmano_calib:\n- 20200709-subject-01\nextrinsics: 20200702_151821\n"
    )
}

fn intr(fx: f64) -> String {
    format!("color:\n  fx: {fx}\n  fy: 61.5\n  ppx: 32.0\n  ppy: 24.0\ndepth:\n  fx: 40.0\n  fy: 40.0\n  ppx: 32.0\n  ppy: 24.0\n")
}

fn write_png(
    path: &Path,
    w: u32,
    h: u32,
    bits: png::BitDepth,
    colour: png::ColorType,
    data: &[u8],
) {
    let file = std::fs::File::create(path).unwrap();
    let mut e = png::Encoder::new(std::io::BufWriter::new(file), w, h);
    e.set_color(colour);
    e.set_depth(bits);
    let mut wr = e.write_header().unwrap();
    wr.write_image_data(data).unwrap();
    wr.finish().unwrap();
}

fn write_depth(path: &Path, w: u32, h: u32, v: impl Fn(u32, u32) -> u16) {
    let mut data = Vec::new();
    for y in 0..h {
        for x in 0..w {
            data.extend_from_slice(&v(x, y).to_be_bytes());
        }
    }
    write_png(
        path,
        w,
        h,
        png::BitDepth::Sixteen,
        png::ColorType::Grayscale,
        &data,
    );
}

/// Writes `arrays` (name, shape, values) into an npz; `f32` selects float32 storage.
fn write_npz(path: &Path, arrays: &[(&str, Vec<u64>, Vec<f64>)], f32: bool) {
    let mut npz = npyz::npz::NpzWriter::create(path).unwrap();
    for (name, shape, data) in arrays {
        if f32 {
            let mut w = npz
                .array::<f32>(name, Default::default())
                .unwrap()
                .default_dtype()
                .shape(shape)
                .begin_nd()
                .unwrap();
            w.extend(data.iter().map(|v| *v as f32)).unwrap();
            w.finish().unwrap();
        } else {
            let mut w = npz
                .array::<f64>(name, Default::default())
                .unwrap()
                .default_dtype()
                .shape(shape)
                .begin_nd()
                .unwrap();
            w.extend(data.iter().copied()).unwrap();
            w.finish().unwrap();
        }
    }
}

fn pose_y_7() -> (Vec<u64>, Vec<f64>) {
    let mut v = Vec::new();
    for f in 0..F {
        for i in 0..OBJECTS {
            v.extend(object_pose(f, i));
        }
    }
    (vec![u64::from(F), OBJECTS as u64, 7], v)
}

fn pose_m() -> (Vec<u64>, Vec<f64>) {
    let mut v = Vec::new();
    for f in 0..F {
        for k in 0..51 {
            v.push(hand_param(f, k));
        }
    }
    (vec![u64::from(F), 1, 51], v)
}

impl Fixture {
    fn new() -> Self {
        let root = std::env::temp_dir().join(format!(
            "dexrig-dexycb-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&root);
        let fx = Self { root };
        std::fs::create_dir_all(fx.root.join("calibration/intrinsics")).unwrap();
        std::fs::create_dir_all(fx.root.join("calibration/extrinsics_20200702_151821")).unwrap();
        std::fs::write(
            fx.root
                .join("calibration/extrinsics_20200702_151821/extrinsics.yml"),
            EXT,
        )
        .unwrap();
        for (cam, s) in [A, B].iter().enumerate() {
            std::fs::write(
                fx.root
                    .join(format!("calibration/intrinsics/{s}_{W}x{H}.yml")),
                intr(60.0 + cam as f64),
            )
            .unwrap();
            std::fs::create_dir_all(fx.seq().join(s)).unwrap();
            for f in 0..F {
                write_depth(&fx.png(s, f), W, H, |x, y| depth(cam, f, x, y));
            }
        }
        std::fs::write(fx.seq().join("meta.yml"), meta_yml()).unwrap();
        let (ys, y) = pose_y_7();
        let (ms, m) = pose_m();
        write_npz(
            &fx.seq().join("pose.npz"),
            &[("pose_y", ys, y), ("pose_m", ms, m)],
            true,
        );
        fx
    }
    fn seq(&self) -> PathBuf {
        self.root.join("20200709-subject-01/20200709_141754")
    }
    fn png(&self, serial: &str, f: u32) -> PathBuf {
        self.seq()
            .join(serial)
            .join(format!("aligned_depth_to_color_{f:06}.png"))
    }
    fn cfg(&self, serial: &str) -> DexYcbConfig {
        let mut c = DexYcbConfig::new(self.seq(), serial);
        c.width = W;
        c.height = H;
        c.truth = true;
        c
    }
    /// The error opening (or, if opening works, reading every frame of) `serial`.
    fn error(&self, cfg: DexYcbConfig) -> String {
        match DexYcbSource::open(cfg) {
            Err(e) => e.to_string(),
            Ok(mut s) => {
                let mut out = vec![0u16; (W * H) as usize];
                for slot in 0..u64::from(F) {
                    if let Err(e) = s.next_frame(slot, &mut out) {
                        return e.to_string();
                    }
                }
                panic!("no error")
            }
        }
    }
}

impl Drop for Fixture {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.root);
    }
}

fn assert_frame(out: &[u16], cam: usize, f: u32) {
    for y in 0..H {
        for x in 0..W {
            assert_eq!(
                out[(y * W + x) as usize],
                depth(cam, f, x, y),
                "camera {cam} frame {f} at ({x},{y})"
            );
        }
    }
}

#[test]
fn frames_and_truth_as_written_then_end_or_loop() {
    let fx = Fixture::new();
    let mut s = DexYcbSource::open(fx.cfg(B)).unwrap();
    let info = s.info();
    assert_eq!((info.serial.as_str(), info.width, info.height), (B, W, H));
    assert!(info.replayed && !info.simulated);
    assert!((info.depth_unit_m - 0.001).abs() < 1e-12);
    assert_eq!(s.camera_index(), 1);
    assert_eq!(s.camera().intrinsics.fx, 61.0, "B's own intrinsics");
    assert_eq!(s.meta().ycb_ids, vec![1, 11]);
    let mut out = vec![0u16; (W * H) as usize];
    for slot in 0..u64::from(F) {
        let m = s.next_frame(slot, &mut out).unwrap();
        assert_eq!(m.device_frame_counter, slot);
        assert_frame(&out, 1, slot as u32);
        let t = s.truth(slot).unwrap();
        assert_eq!(t.frame_slot, slot);
        assert_eq!(usize::from(t.object_count), OBJECTS);
        for i in 0..OBJECTS {
            let want = object_pose(slot as u32, i);
            for (k, (got, want)) in t.object_poses[i].iter().zip(want).enumerate() {
                assert!(
                    (got - want).abs() < 1e-6,
                    "frame {slot} object {i}[{k}]: {got} vs {want}"
                );
            }
        }
        assert_eq!(t.object_poses[2], NO_POSE, "unused slots carry no pose");
        for k in 0..51 {
            assert!((t.hand_params[k] - hand_param(slot as u32, k)).abs() < 1e-6);
        }
        assert!(t.keypoints.iter().flatten().all(|v| *v == 0.0));
    }
    assert!(matches!(
        s.next_frame(u64::from(F), &mut out),
        Err(SourceError::End { .. })
    ));
    assert!(s.truth(u64::from(F)).is_none());

    let mut c = fx.cfg(A);
    c.looping = true;
    let mut s = DexYcbSource::open(c).unwrap();
    for slot in 0..2 * u64::from(F) + 1 {
        let m = s.next_frame(slot, &mut out).unwrap();
        assert_eq!(m.device_frame_counter, slot, "the counter keeps rising");
        assert_frame(&out, 0, (slot % u64::from(F)) as u32);
    }
}

#[test]
fn pose_y_as_3x4_matrices_in_float64() {
    let fx = Fixture::new();
    let mut y = Vec::new();
    for f in 0..F {
        for i in 0..OBJECTS {
            let p = object_pose(f, i);
            if p == NO_POSE {
                y.extend([0.0; 12]);
                continue;
            }
            let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                p[3], p[0], p[1], p[2],
            ));
            let r = q.to_rotation_matrix();
            for row in 0..3 {
                for col in 0..3 {
                    y.push(r[(row, col)]);
                }
                y.push(p[4 + row]);
            }
        }
    }
    let (ms, m) = pose_m();
    write_npz(
        &fx.seq().join("pose.npz"),
        &[
            ("pose_y", vec![u64::from(F), OBJECTS as u64, 3, 4], y),
            ("pose_m", ms, m),
        ],
        false,
    );
    let s = DexYcbSource::open(fx.cfg(A)).unwrap();
    for f in 0..F {
        let t = s.truth(u64::from(f)).unwrap();
        for i in 0..OBJECTS {
            let want = object_pose(f, i);
            let got = t.object_poses[i];
            // q and −q are the same rotation.
            let dot: f64 = (0..4).map(|k| got[k] * want[k]).sum();
            assert!(
                (dot.abs() - 1.0).abs() < 1e-9,
                "frame {f} object {i}: {got:?} vs {want:?}"
            );
            for k in 4..7 {
                assert!((got[k] - want[k]).abs() < 1e-12);
            }
        }
    }
    assert_eq!(
        s.truth(0).unwrap().object_poses[1],
        NO_POSE,
        "zero matrix = no pose"
    );
}

/// `err` contains every needle.
fn check(err: &str, needles: &[&str]) {
    for n in needles {
        assert!(err.contains(n), "'{n}' missing from: {err}");
    }
}

#[test]
fn bad_sequence_files_name_file_and_field() {
    // meta.yml
    let fx = Fixture::new();
    let meta = fx.seq().join("meta.yml");
    std::fs::remove_file(&meta).unwrap();
    check(&fx.error(fx.cfg(A)), &["meta.yml", "cannot read meta.yml"]);
    std::fs::write(&meta, "serials: [\n").unwrap();
    check(&fx.error(fx.cfg(A)), &["meta.yml"]);
    std::fs::write(&meta, meta_yml().replace("num_frames: 3\n", "")).unwrap();
    check(&fx.error(fx.cfg(A)), &["meta.yml", "num_frames"]);
    std::fs::write(&meta, meta_yml().replace("num_frames: 3", "num_frames: 0")).unwrap();
    check(&fx.error(fx.cfg(A)), &["meta.yml", "field 'num_frames'"]);
    std::fs::write(&meta, meta_yml().replace("- right", "- both")).unwrap();
    check(
        &fx.error(fx.cfg(A)),
        &["meta.yml", "field 'mano_sides'", "both"],
    );
    std::fs::write(
        &meta,
        meta_yml().replace("ycb_grasp_ind: 1", "ycb_grasp_ind: 2"),
    )
    .unwrap();
    check(&fx.error(fx.cfg(A)), &["field 'ycb_grasp_ind'"]);
    std::fs::write(&meta, meta_yml()).unwrap();
    // Serial not in meta.yml: the error lists the serials there.
    check(
        &fx.error(fx.cfg("999")),
        &["camera 999", "meta.yml", &format!("[{A}, {B}]")],
    );
}

#[test]
fn bad_calibration_names_file_and_serial() {
    let fx = Fixture::new();
    std::fs::remove_file(
        fx.root
            .join(format!("calibration/intrinsics/{B}_{W}x{H}.yml")),
    )
    .unwrap();
    check(
        &fx.error(fx.cfg(B)),
        &[
            &format!("camera {B}"),
            "no intrinsics file for 64x48",
            "intrinsics",
        ],
    );
    // Another size asks for another intrinsics file.
    let mut c = fx.cfg(A);
    c.width = 640;
    c.height = 480;
    check(&fx.error(c), &[&format!("{A}_640x480.yml")]);
    let ext = fx
        .root
        .join("calibration/extrinsics_20200702_151821/extrinsics.yml");
    std::fs::write(&ext, EXT.replace(&format!("  '{A}'"), "  '111'")).unwrap();
    check(
        &fx.error(fx.cfg(A)),
        &[&format!("camera {A}"), "no extrinsics", "extrinsics.yml"],
    );
    std::fs::remove_file(&ext).unwrap();
    check(
        &fx.error(fx.cfg(A)),
        &["extrinsics.yml", "cannot read extrinsics"],
    );
    std::fs::write(
        fx.root
            .join(format!("calibration/intrinsics/{A}_{W}x{H}.yml")),
        intr(-1.0),
    )
    .unwrap();
    std::fs::write(&ext, EXT).unwrap();
    check(
        &fx.error(fx.cfg(A)),
        &["color.fx", &format!("{A}_64x48.yml")],
    );
}

#[test]
fn bad_depth_pngs_name_the_file_and_what_was_found() {
    let fx = Fixture::new();
    let p0 = fx.png(A, 0);
    write_depth(&p0, 32, H, |_, _| 500);
    check(
        &fx.error(fx.cfg(A)),
        &["aligned_depth_to_color_000000.png", "32x48", "64x48"],
    );
    write_png(
        &p0,
        W,
        H,
        png::BitDepth::Eight,
        png::ColorType::Grayscale,
        &vec![7; (W * H) as usize],
    );
    check(
        &fx.error(fx.cfg(A)),
        &[
            "aligned_depth_to_color_000000.png",
            "8-bit",
            "16-bit greyscale",
        ],
    );
    write_png(
        &p0,
        W,
        H,
        png::BitDepth::Sixteen,
        png::ColorType::Rgb,
        &vec![7; (W * H * 6) as usize],
    );
    check(&fx.error(fx.cfg(A)), &["000000.png", "Rgb"]);
    std::fs::write(&p0, b"not a png").unwrap();
    check(&fx.error(fx.cfg(A)), &["000000.png", "not a readable PNG"]);
    write_depth(&p0, W, H, |x, y| depth(0, 0, x, y));
    // A missing frame is found when opening.
    std::fs::remove_file(fx.png(A, 2)).unwrap();
    check(
        &fx.error(fx.cfg(A)),
        &[&format!("{A}/aligned_depth_to_color_000002.png"), "frame 2"],
    );
    write_depth(&fx.png(A, 2), W, H, |x, y| depth(0, 2, x, y));
    // A frame broken after opening: the frame read fails, naming the file.
    let mut s = DexYcbSource::open(fx.cfg(A)).unwrap();
    write_png(
        &fx.png(A, 1),
        W,
        H,
        png::BitDepth::Eight,
        png::ColorType::Rgb,
        &vec![7; (W * H * 3) as usize],
    );
    let mut out = vec![0u16; (W * H) as usize];
    s.next_frame(0, &mut out).unwrap();
    let e = s.next_frame(1, &mut out).unwrap_err().to_string();
    check(&e, &["aligned_depth_to_color_000001.png", "8-bit Rgb"]);
    let e = s.next_frame(0, &mut out[..5]).unwrap_err().to_string();
    check(&e, &[A, "5 pixels"]);
}

#[test]
fn bad_pose_npz_names_the_array_and_shape() {
    let fx = Fixture::new();
    let npz = fx.seq().join("pose.npz");
    let (ys, y) = pose_y_7();
    let (ms, m) = pose_m();
    std::fs::remove_file(&npz).unwrap();
    check(&fx.error(fx.cfg(A)), &["pose.npz", "cannot read"]);
    // Without truth, pose.npz is not needed.
    let mut c = fx.cfg(A);
    c.truth = false;
    assert!(DexYcbSource::open(c).unwrap().truth(0).is_none());
    std::fs::write(&npz, b"PK nonsense").unwrap();
    check(&fx.error(fx.cfg(A)), &["pose.npz", "not an npz"]);
    write_npz(&npz, &[("pose_y", ys.clone(), y.clone())], true);
    check(
        &fx.error(fx.cfg(A)),
        &["pose.npz", "array 'pose_m'", "missing", "pose_y"],
    );
    write_npz(
        &npz,
        &[
            ("pose_y", vec![3, 2, 6], y[..36].to_vec()),
            ("pose_m", ms.clone(), m.clone()),
        ],
        true,
    );
    check(
        &fx.error(fx.cfg(A)),
        &["array 'pose_y'", "[3, 2, 6]", "[3, 2, 7]"],
    );
    write_npz(
        &npz,
        &[
            ("pose_y", ys.clone(), y.clone()),
            ("pose_m", vec![2, 1, 51], m[..102].to_vec()),
        ],
        true,
    );
    check(
        &fx.error(fx.cfg(A)),
        &["array 'pose_m'", "[2, 1, 51]", "num_frames 3"],
    );
    // An integer array.
    let mut w = npyz::npz::NpzWriter::create(&npz).unwrap();
    let mut a = w
        .array::<i32>("pose_y", Default::default())
        .unwrap()
        .default_dtype()
        .shape(&ys)
        .begin_nd()
        .unwrap();
    a.extend(vec![0i32; y.len()]).unwrap();
    a.finish().unwrap();
    drop(w);
    check(&fx.error(fx.cfg(A)), &["array 'pose_y'", "dtype", "<i4"]);
}

/// A real `dexrig-capture --source dexycb` process publishes camera B's three frames and
/// its truth over iceoryx2, then exits 0 at the end of the sequence.
#[test]
fn dexycb_process_publishes_the_sequence_and_stops_at_its_end() {
    use iceoryx2::prelude::*;
    let fx = Fixture::new();
    let rig = format!("test-dexycb-{}", std::process::id());
    let names = dexrig_ipc_schema::ServiceNames::new(&rig);
    let node = dexrig_ipc_schema::create_node("test node", SignalHandlingMode::Disabled).unwrap();
    let sub = dexrig_ipc_schema::open_depth_service(&node, &names.depth(B))
        .unwrap()
        .subscriber_builder()
        .buffer_size(4)
        .create()
        .unwrap();
    let truth = dexrig_ipc_schema::open_truth_service(&node, &names.truth())
        .unwrap()
        .subscriber_builder()
        .buffer_size(4)
        .create()
        .unwrap();
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_dexrig-capture"))
        .args([
            "--source",
            "dexycb",
            "--serial",
            B,
            "--rig",
            &rig,
            "--publish-truth",
        ])
        .arg("--sequence")
        .arg(fx.seq())
        .args(["--width", "64", "--height", "48"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    let mut frames = Vec::new();
    let mut truths = Vec::new();
    let status = loop {
        while let Some(s) = sub.receive().unwrap() {
            let h = *s.user_header();
            dexrig_ipc_schema::check_frame(&h, s.payload().len()).unwrap();
            frames.push((h, s.payload().to_vec()));
        }
        while let Some(t) = truth.receive().unwrap() {
            truths.push(*t.payload());
        }
        if let Some(st) = child.try_wait().unwrap() {
            // Drain what arrived just before the exit.
            while let Some(s) = sub.receive().unwrap() {
                frames.push((*s.user_header(), s.payload().to_vec()));
            }
            while let Some(t) = truth.receive().unwrap() {
                truths.push(*t.payload());
            }
            break st;
        }
        if t0.elapsed() > std::time::Duration::from_secs(60) {
            let _ = child.kill();
            panic!("the process did not stop at the end of the sequence");
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    };
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr).unwrap();
    assert!(status.success(), "exit {status}: {stderr}");
    assert!(stderr.contains("end of the recording"), "{stderr}");
    assert_eq!(frames.len(), F as usize, "{stderr}");
    for (k, (h, px)) in frames.iter().enumerate() {
        assert_eq!(h.serial_str(), B);
        assert_eq!(h.camera_index, 1, "B is meta.yml's camera 1");
        assert_eq!((h.width, h.height), (W, H));
        assert_eq!(h.sequence, k as u64);
        assert_eq!(h.device_frame_counter, k as u64);
        assert!(h.flags & dexrig_ipc_schema::flags::REPLAYED != 0);
        assert!(h.flags & dexrig_ipc_schema::flags::SIMULATED == 0);
        assert_frame(px, 1, k as u32);
    }
    assert_eq!(truths.len(), F as usize);
    for (k, t) in truths.iter().enumerate() {
        assert_eq!(t.frame_slot, k as u64);
        assert!((t.object_poses[0][4] - object_pose(k as u32, 0)[4]).abs() < 1e-6);
    }
}

/// `labels_%06d.npz` `joint_3d` (camera frame) becomes world-frame truth keypoints; a frame
/// without a labels file or with −1 (unannotated) gets zeros; a bad labels file is an error.
#[test]
fn keypoints_from_labels_move_to_the_world_frame() {
    let fx = Fixture::new();
    let joint = |f: u32, k: usize| [0.01 * k as f64, 0.02 * f64::from(f), 0.5];
    let labels = |f: u32| fx.seq().join(A).join(format!("labels_{f:06}.npz"));
    let kp: Vec<f64> = (0..21).flat_map(|k| joint(0, k)).collect();
    write_npz(&labels(0), &[("joint_3d", vec![1, 21, 3], kp)], true);
    write_npz(
        &labels(1),
        &[("joint_3d", vec![1, 21, 3], vec![-1.0; 63])],
        true,
    );
    let s = DexYcbSource::open(fx.cfg(A)).unwrap();
    // A's extrinsics: identity rotation, translation (0.1, 0.2, 0.3).
    let t = s.truth(0).unwrap();
    for (k, p) in t.keypoints.iter().enumerate() {
        let c = joint(0, k);
        let want = [c[0] + 0.1, c[1] + 0.2, c[2] + 0.3];
        for (g, w) in p.iter().zip(want) {
            assert!((g - w).abs() < 1e-6, "keypoint {k}: {p:?} vs {want:?}");
        }
    }
    for slot in [1, 2] {
        assert!(s
            .truth(slot)
            .unwrap()
            .keypoints
            .iter()
            .flatten()
            .all(|v| *v == 0.0));
    }
    write_npz(
        &labels(2),
        &[("joint_3d", vec![21, 3], vec![0.0; 63])],
        true,
    );
    check(
        &fx.error(fx.cfg(A)),
        &["labels_000002.npz", "array 'joint_3d'", "[21, 3]"],
    );
    write_npz(&labels(2), &[("seg", vec![2], vec![0.0; 2])], true);
    check(
        &fx.error(fx.cfg(A)),
        &["labels_000002.npz", "array 'joint_3d'", "missing"],
    );
}
