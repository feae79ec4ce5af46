//! One function per reader of outside bytes, shared by the cargo-fuzz targets
//! (`fuzz/fuzz_targets/*.rs`) and the workspace test that replays the committed crash
//! inputs (`tests/tests/fuzz_regressions.rs`, which includes this file with `#[path]`).
//!
//! Each function feeds `bytes` to the reader the way the program does (from bytes or text
//! where the reader has such an entry point, else through a temporary file) and checks that
//! an error names its input. A reader that panics, or an error that does not name the file,
//! panics here: that is the crash libFuzzer reports and the regression test fails on.

#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::OnceLock;

/// The targets, by name (`fuzz/fuzz_targets/<name>.rs`, `fuzz/regressions/<name>/`).
pub const TARGETS: &[&str] = &[
    "mcap",
    "obj",
    "ply",
    "gltf",
    "mano_json",
    "dexycb",
    "bop",
    "rig_toml",
    "daemon_config",
    "models_info",
];

/// Runs target `name` on `bytes`; panics on an unknown name.
pub fn run(name: &str, bytes: &[u8]) {
    match name {
        "mcap" => mcap(bytes),
        "obj" => obj(bytes),
        "ply" => ply(bytes),
        "gltf" => gltf(bytes),
        "mano_json" => mano_json(bytes),
        "dexycb" => dexycb(bytes),
        "bop" => bop(bytes),
        "rig_toml" => rig_toml(bytes),
        "daemon_config" => daemon_config(bytes),
        "models_info" => models_info(bytes),
        other => panic!("unknown fuzz target {other}"),
    }
}

/// Asserts that `r`'s error (if any) names `name`.
fn names<T, E: std::fmt::Display>(r: Result<T, E>, name: &str) -> Option<T> {
    match r {
        Ok(v) => Some(v),
        Err(e) => {
            let msg = e.to_string();
            assert!(msg.contains(name), "error does not name {name}: {msg}");
            None
        }
    }
}

/// A per-process scratch folder for the readers that take a path.
fn scratch_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("dexrig-cargo-fuzz-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    })
}

/// Writes `bytes` to a fresh file `name` in its own folder (so the error can be checked to
/// name it); the folder is removed when the guard drops.
struct CaseFile {
    dir: PathBuf,
    path: PathBuf,
}

impl CaseFile {
    fn new(bytes: &[u8], name: &str) -> Self {
        static N: AtomicUsize = AtomicUsize::new(0);
        let dir = scratch_dir().join(format!("case{}", N.fetch_add(1, Ordering::Relaxed)));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(name);
        std::fs::write(&path, bytes).unwrap();
        CaseFile { dir, path }
    }
}

impl Drop for CaseFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// An MCAP file through the salvage scanner (`dexrig recover`), read to its end.
pub fn mcap(bytes: &[u8]) {
    let name = "fuzz-input.mcap";
    let Some(s) = names(
        dexrig_salvage::Salvager::new(std::io::Cursor::new(bytes.to_vec()), name),
        name,
    ) else {
        return;
    };
    let mut items = 0_u64;
    for item in s {
        items += 1;
        let _ = names(item, name);
        // A small input cannot hold more records than bytes.
        assert!(items <= bytes.len() as u64 + 1, "more records than bytes");
    }
}

fn mesh(bytes: &[u8], format: dexrig_fit::mesh::MeshFormat, name: &str) {
    let r = dexrig_fit::mesh::load_mesh_from_bytes(
        bytes,
        format,
        dexrig_fit::mesh::MeshUnits::Millimetres,
        name,
    );
    let _ = names(r, name);
}

/// An OBJ mesh.
pub fn obj(bytes: &[u8]) {
    mesh(bytes, dexrig_fit::mesh::MeshFormat::Obj, "fuzz-input.obj");
}

/// A PLY mesh.
pub fn ply(bytes: &[u8]) {
    mesh(bytes, dexrig_fit::mesh::MeshFormat::Ply, "fuzz-input.ply");
}

/// A glTF/GLB hand.
pub fn gltf(bytes: &[u8]) {
    let name = "fuzz-input.glb";
    let r = dexrig_fit::hand::load_gltf_hand(bytes, dexrig_fit::hand::Side::Right, name);
    let _ = names(r, name);
}

/// A converted MANO JSON model.
pub fn mano_json(bytes: &[u8]) {
    let name = "fuzz-input.json";
    let _ = names(dexrig_fit::hand::load_mano_json(bytes, name), name);
}

/// The seed `meta.yml` the pose files are checked against (3 frames, 2 objects, 1 hand).
fn seed_meta() -> &'static dexrig_capture::dexycb::SequenceMeta {
    static META: OnceLock<dexrig_capture::dexycb::SequenceMeta> = OnceLock::new();
    META.get_or_init(|| {
        dexrig_capture::dexycb::parse_meta(
            include_str!("../../capture/tests/corpus/meta/meta.yml"),
            "meta.yml",
        )
        .unwrap()
    })
}

/// The DexYCB readers; the first byte picks one: 0 `meta.yml`, 1 a 64×48 depth PNG,
/// 2 `pose.npz`, 3 `labels_*.npz`, 4 intrinsics YAML, 5 extrinsics YAML (others: modulo 6).
pub fn dexycb(bytes: &[u8]) {
    use dexrig_capture::dexycb as d;
    let Some((&sel, rest)) = bytes.split_first() else {
        return;
    };
    match sel % 6 {
        0 => {
            let name = "fuzz_meta.yml";
            let _ = names(d::parse_meta(&String::from_utf8_lossy(rest), name), name);
        }
        1 => {
            let f = CaseFile::new(rest, "fuzz_depth.png");
            let (w, h) = (64, 48);
            let mut out = vec![0_u16; (w * h) as usize];
            let mut scratch = Vec::new();
            let _ = names(
                d::read_depth_png(&f.path, w, h, &mut out, &mut scratch),
                "fuzz_depth.png",
            );
        }
        2 => {
            let f = CaseFile::new(rest, "fuzz_pose.npz");
            let _ = names(d::load_poses(&f.path, seed_meta()), "fuzz_pose.npz");
        }
        3 => {
            let f = CaseFile::new(rest, "fuzz_labels.npz");
            let _ = names(
                d::frame_keypoints(&f.path, &dexrig_fit::math::Pose::identity()),
                "fuzz_labels.npz",
            );
        }
        4 => {
            let name = "fuzz_640x480.yml";
            let r = dexrig_rig::calibration::parse_intrinsics(
                &String::from_utf8_lossy(rest),
                name,
                640,
                480,
            );
            let _ = names(r, name);
        }
        _ => {
            let name = "fuzz_extrinsics.yml";
            let r = dexrig_rig::calibration::parse_extrinsics(&String::from_utf8_lossy(rest), name);
            let _ = names(r, name);
        }
    }
}

/// The BOP readers; the first byte picks one: 0 results CSV, 1 `scene_camera.json`, 2 a
/// depth PNG (others: modulo 3).
pub fn bop(bytes: &[u8]) {
    use dexrig::bop_io as b;
    let Some((&sel, rest)) = bytes.split_first() else {
        return;
    };
    match sel % 3 {
        0 => {
            let name = "fuzz_results.csv";
            let parsed = b::parse_estimates(&String::from_utf8_lossy(rest), name);
            for e in &parsed.errors {
                assert!(e.to_string().contains(name), "{e}");
            }
            assert!(parsed.errors.len() <= b::MAX_LISTED_ROW_ERRORS + 1);
        }
        1 => {
            let name = "fuzz_scene_camera.json";
            let _ = names(
                b::parse_scene_camera(&String::from_utf8_lossy(rest), name),
                name,
            );
        }
        _ => {
            let name = "fuzz_depth.png";
            if let Some(img) = names(b::decode_depth_png(rest, name), name) {
                assert_eq!(
                    img.data.len() as u64,
                    u64::from(img.width) * u64::from(img.height)
                );
            }
        }
    }
}

/// The calibration folder the rig seeds refer to (`intrinsics/`, `extrinsics.yml`).
fn rig_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        const EXT: &str = "extrinsics:\n  '836212060125': !!python/tuple [1.0, 0.0, 0.0, 0.1, 0.0, 1.0, 0.0, 0.2, 0.0, 0.0, 1.0, 0.3]\n  '840412060917': !!python/tuple [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]\nmaster: '840412060917'\n";
        const INTR: &str = "color:\n  fx: 616.3\n  fy: 616.2\n  ppx: 313.0\n  ppy: 238.0\n";
        let dir = scratch_dir().join("rig");
        std::fs::create_dir_all(dir.join("intrinsics")).unwrap();
        std::fs::write(dir.join("extrinsics.yml"), EXT).unwrap();
        for s in ["836212060125", "840412060917"] {
            for (w, h) in [(640, 480), (1280, 720), (320, 240)] {
                std::fs::write(dir.join(format!("intrinsics/{s}_{w}x{h}.yml")), INTR).unwrap();
            }
        }
        dir
    })
}

/// A rig TOML file (with the calibration it names), as `load_rig` reads it.
pub fn rig_toml(bytes: &[u8]) {
    static N: AtomicUsize = AtomicUsize::new(0);
    let name = format!("fuzz-rig{}.toml", N.fetch_add(1, Ordering::Relaxed));
    let path = rig_dir().join(&name);
    std::fs::write(&path, bytes).unwrap();
    let r = dexrig_rig::calibration::load_rig(&path);
    let _ = std::fs::remove_file(&path);
    match r {
        // A rig file without `[[camera]]` loads with no cameras (found by cargo-fuzz; the
        // loader does not refuse it, so neither does the target).
        Ok(_) => {}
        // The error names the rig file, or the calibration file it names that could not be
        // read (a path in the rig's folder).
        Err(e) => {
            let msg = e.to_string();
            let dir = rig_dir().display().to_string();
            assert!(
                msg.contains(&name) || msg.contains(&dir),
                "error names neither {name} nor a file in {dir}: {msg}"
            );
        }
    }
}

/// The daemon's TOML configuration, from text.
pub fn daemon_config(bytes: &[u8]) {
    let name = "fuzz-fitd.toml";
    let text = String::from_utf8_lossy(bytes);
    let _ = names(
        dexrig_track::config::parse(&text, name, &scratch_dir().join("daemon")),
        name,
    );
}

/// A BOP `models_info.json` as `dexrig eval --models-info` reads it
/// (`dexrig_eval::parse_models_info`: every object's symmetries checked, counted and made).
pub fn models_info(bytes: &[u8]) {
    let name = "fuzz_models_info.json";
    let text = String::from_utf8_lossy(bytes);
    if let Some(info) = names(dexrig_eval::parse_models_info(&text, name), name) {
        for id in 0..32 {
            assert!(!info.symmetries(Some(id)).is_empty());
        }
    }
}
