//! `dexrig detect` on a real YCB-Video depth frame (`../shared/data/real/ycbv-000629`, its
//! ground truth read only by this test), its output refined by `dexrig refine` as it is, and
//! the command's handling of bad targets and existing outputs.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

use dexrig::bop_io::read_estimates;
use dexrig_fit::math::{pose_from_rt, Pose, Vec3};
use dexrig_fit::mesh::{load_mesh_repaired, MeshUnits};
use dexrig_fit::metrics::add_s;
use dexrig_fit::sdf::MeshSdf;

fn data() -> Option<PathBuf> {
    let d = dexrig_sim::scene::data_dir()?;
    (d.join("real/ycbv-000629/scene_camera.json").is_file() && d.join("ycb").is_dir()).then_some(d)
}

fn need_data() -> Option<PathBuf> {
    let d = data();
    if d.is_none() {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "CI=true and no real/ycbv-000629 and ycb/ in the data folder ($DEXRIG_DATA or ../shared/data)"
        );
        eprintln!("skipping: no real/ycbv-000629 and ycb/ in $DEXRIG_DATA or ../shared/data");
    }
    d
}

fn work(name: &str) -> PathBuf {
    let w = std::env::temp_dir().join(format!("dexrig-detect-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&w);
    std::fs::create_dir_all(&w).unwrap();
    w
}

fn dexrig(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_dexrig"))
        .args(args)
        .output()
        .unwrap()
}

/// The ground truth: (obj_id, name, `T_camera_object`).
fn truth(scene: &Path) -> Vec<(u32, String, Pose)> {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(scene.join("scene_gt.json")).unwrap())
            .unwrap();
    v["629"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| {
            let r: Vec<f64> = o["cam_R_m2c"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect();
            let t: Vec<f64> = o["cam_t_m2c"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap() / 1000.0)
                .collect();
            (
                o["obj_id"].as_u64().unwrap() as u32,
                o["obj_name"].as_str().unwrap().to_string(),
                pose_from_rt(&r.try_into().unwrap(), &Vec3::new(t[0], t[1], t[2])),
            )
        })
        .collect()
}

/// The best-scored row of each object in a results file, scored by ADD-S against the truth
/// (m), with the object's diameter.
fn scored(data: &Path, results: &Path) -> Vec<(String, f64, f64)> {
    let scene = data.join("real/ycbv-000629");
    let rows = read_estimates(results).unwrap();
    assert!(rows.errors.is_empty(), "{:?}", rows.errors);
    truth(&scene)
        .into_iter()
        .map(|(id, name, gt)| {
            let (mesh, _) =
                load_mesh_repaired(&data.join(format!("ycb/{name}.obj")), MeshUnits::Metres)
                    .unwrap();
            let sdf = MeshSdf::new(&mesh, &name).unwrap();
            let best = rows
                .estimates
                .iter()
                .filter(|e| e.obj_id == id)
                .max_by(|a, b| a.score.total_cmp(&b.score))
                .unwrap_or_else(|| panic!("{name}: no row in {}", results.display()));
            let t = Vec3::from(best.t_mm) / 1000.0;
            let est = pose_from_rt(&best.r, &t);
            (name, add_s(&sdf, &est, &gt), mesh.diameter())
        })
        .collect()
}

#[test]
fn detect_finds_every_object_on_a_real_frame_and_refine_takes_its_output_as_it_is() {
    let Some(data) = need_data() else {
        return;
    };
    let w = work("real");
    let scene = data.join("real/ycbv-000629");
    let models = data.join("ycb");
    let results = w.join("detected.csv");
    let o = dexrig(&[
        "detect",
        "--scene-dir",
        scene.to_str().unwrap(),
        "--models",
        models.to_str().unwrap(),
        "--model-units",
        "m",
        "--out",
        results.to_str().unwrap(),
        "--json",
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "detect failed: {stderr}");
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(summary["targets"], 3, "{summary}");
    assert_eq!(summary["found"], 3, "{summary}");
    for (name, e, diameter) in scored(&data, &results) {
        assert!(
            e < 0.1 * diameter,
            "{name}: detected {:.1} mm ADD-S off, more than 10 % of its {:.0} mm diameter",
            e * 1e3,
            diameter * 1e3
        );
    }
    // Refined as it is: each object within 5 mm.
    let refined = w.join("refined.csv");
    let o = dexrig(&[
        "refine",
        "--scene-dir",
        scene.to_str().unwrap(),
        "--models",
        models.to_str().unwrap(),
        "--model-units",
        "m",
        "--estimates",
        results.to_str().unwrap(),
        "--out",
        refined.to_str().unwrap(),
    ]);
    assert!(
        o.status.success(),
        "refine of the detections failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    for (name, e, _) in scored(&data, &refined) {
        assert!(e < 0.005, "{name}: refined {:.1} mm ADD-S off", e * 1e3);
    }
    let _ = std::fs::remove_dir_all(&w);
}

#[test]
fn bad_targets_and_existing_outputs_are_refused_by_name() {
    let Some(data) = need_data() else {
        return;
    };
    let w = work("bad");
    let scene = data.join("real/ycbv-000629");
    let models = data.join("ycb");
    let out = w.join("out.csv");
    let run = |targets: &Path, extra: &[&str]| {
        let mut args = vec![
            "detect",
            "--scene-dir",
            scene.to_str().unwrap(),
            "--models",
            models.to_str().unwrap(),
            "--model-units",
            "m",
            "--targets",
            targets.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        dexrig(&args)
    };
    // A malformed targets file: exit 2, the file and the key named, nothing written.
    let bad = w.join("targets_bad.json");
    std::fs::write(&bad, r#"[{"scene_id": 0, "im_id": 629, "inst_count": 1}]"#).unwrap();
    let o = run(&bad, &[]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(
        e.contains("targets_bad.json") && e.contains("obj_id"),
        "{e}"
    );
    assert!(!out.exists());
    // A target whose model is not there (and one image that is not in the scene): the rest is
    // detected and written, exit 1, the object named.
    let some = w.join("targets.json");
    std::fs::write(
        &some,
        r#"[{"scene_id": 0, "im_id": 629, "obj_id": 5, "inst_count": 1},
            {"scene_id": 0, "im_id": 629, "obj_id": 77, "inst_count": 1},
            {"scene_id": 0, "im_id": 3, "obj_id": 5, "inst_count": 1}]"#,
    )
    .unwrap();
    let o = run(&some, &[]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(e.contains("object 77") && e.contains("image 3"), "{e}");
    let rows = read_estimates(&out).unwrap();
    assert!(
        !rows.estimates.is_empty() && rows.estimates.iter().all(|r| r.obj_id == 5),
        "{rows:?}"
    );
    // The output exists now: refused without --force, replaced with it.
    let before = std::fs::read(&out).unwrap();
    let o = run(&some, &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("out.csv"));
    assert_eq!(std::fs::read(&out).unwrap(), before);
    let o = run(&some, &["--force"]);
    assert_eq!(
        o.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let _ = std::fs::remove_dir_all(&w);
}
