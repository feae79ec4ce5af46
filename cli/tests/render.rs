#![allow(clippy::unwrap_used, clippy::expect_used)]
//! `dexrig render` on a fresh demo recording, through the binary: a 2 s, 2-camera demo
//! started from truth with the project's default hand (real processes: `dexrig-fitd` and
//! `dexrig-capture` beside `dexrig` in target/release, `cargo build --release --locked
//! --bins`; no data folder needed), then
//! - the orbit view and the view of camera sim00: PNGs of the view's size, byte for byte the
//!   picture the library draws for the same arguments (`dexrig::render::render`), with model
//!   surface where each fitted object's pose projects, cloud pixels, and the truth's wireframe
//!   (the demo records truth);
//! - a camera the recording lacks, an `--at` past its end and an existing `--out`: exit
//!   status 2 and an error naming the camera, the time or the file, nothing written.

use std::path::{Path, PathBuf};
use std::process::Command;

use dexrig::render::{Picture, RenderArgs, BACKGROUND, TRUTH};

const DEXRIG: &str = env!("CARGO_BIN_EXE_dexrig");

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dexrig-render-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn dexrig(args: &[&str]) -> std::process::Output {
    Command::new(DEXRIG).args(args).output().unwrap()
}

fn read_png(p: &Path) -> Picture {
    Picture::read_png(p).unwrap()
}

fn is_cloud(c: [u8; 3]) -> bool {
    c[0] > 60 && i32::from(c[2]) > i32::from(c[0]) + 25 && c[2] > c[1] && c != TRUTH
}

/// A model's surface: neither background, nor cloud, nor the truth's wireframe.
fn is_model(c: [u8; 3]) -> bool {
    c != BACKGROUND && c != TRUTH && !is_cloud(c)
}

/// Renders `args` with the binary into `out` and checks it against the library's picture;
/// returns the library's summary.
fn render_both(rec: &Path, out: &Path, view: &[&str]) -> (Picture, dexrig::render::Rendered) {
    let mut argv = vec![
        "render",
        rec.to_str().unwrap(),
        "--at",
        "1",
        "--out",
        out.to_str().unwrap(),
    ];
    argv.extend_from_slice(view);
    let o = dexrig(&argv);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "dexrig {}: {}",
        argv.join(" "),
        String::from_utf8_lossy(&o.stderr)
    );
    let png = read_png(out);
    let a = RenderArgs {
        recording: rec.to_path_buf(),
        at: 1.0,
        out: out.to_path_buf(),
        camera: view
            .iter()
            .position(|v| *v == "--camera")
            .map(|i| view[i + 1].to_owned()),
        orbit: view
            .iter()
            .position(|v| *v == "--orbit")
            .map(|i| view[i + 1].parse().unwrap()),
        force: false,
    };
    let (pic, r) = dexrig::render::render(&a).unwrap();
    assert_eq!(
        png,
        pic,
        "{}: not the picture the library draws",
        out.display()
    );
    assert!(
        stdout.contains(&format!("set {}", r.sequence)) && stdout.contains("truth: drawn"),
        "{stdout}"
    );
    (png, r)
}

#[test]
fn render_draws_a_demo_recording_and_refuses_bad_arguments() {
    let help = dexrig(&["render", "--help"]);
    assert!(
        help.status.success(),
        "dexrig render --help: {}",
        String::from_utf8_lossy(&help.stderr)
    );
    let d = temp_dir("demo");
    let rec = d.join("demo.mcap");
    let demo = dexrig(&[
        "demo",
        "--cameras",
        "2",
        "--seconds",
        "2",
        "--hand-model",
        "default",
        "--init",
        "truth",
        "--out",
        rec.to_str().unwrap(),
        "--json",
    ]);
    assert!(
        demo.status.success(),
        "dexrig demo: {}",
        String::from_utf8_lossy(&demo.stderr)
    );
    let fitted = dexrig::fitted::read(&rec, None).unwrap();

    for (name, view) in [
        ("orbit.png", vec!["--orbit", "30"]),
        ("sim00.png", vec!["--camera", "sim00"]),
    ] {
        let out = d.join(name);
        let (png, r) = render_both(&rec, &out, &view);
        let k = r.camera.intrinsics;
        assert_eq!((png.width, png.height), (k.width, k.height), "{name}");
        assert!(r.points > 500 && r.truth, "{name}: {r:?}");
        let count = |ok: fn([u8; 3]) -> bool| {
            png.rgb
                .chunks_exact(3)
                .filter(|c| ok([c[0], c[1], c[2]]))
                .count()
        };
        assert!(count(is_cloud) > 500, "{name}: no cloud");
        assert!(count(|c| c == TRUTH) > 100, "{name}: no truth wireframe");
        // Where each fitted object's vertices project (at its /fit/poses pose), the picture
        // shows model surface: its own, or a nearer model's; at most a fifth of them
        // covered by cloud no model explains (the forearm) or off the surface colours.
        let set = fitted
            .sets
            .iter()
            .find(|s| s.sequence == r.sequence)
            .unwrap();
        let cam_inv = r.camera.pose.inverse();
        let mut seen = 0;
        for (spec, o) in fitted.config.objects.iter().zip(&set.objects) {
            let p = o.pose_xyzw_t.as_deref().unwrap();
            let q = nalgebra::Quaternion::new(p[3], p[0], p[1], p[2]);
            let pose = dexrig_fit::math::Pose::from_parts(
                nalgebra::Translation3::new(p[4], p[5], p[6]),
                nalgebra::UnitQuaternion::from_quaternion(q),
            );
            let (mut on_model, mut of) = (0usize, 0usize);
            for v in spec.mesh.vertices() {
                let pc = cam_inv
                    .transform_point(&(pose * nalgebra::Point3::from(*v)))
                    .coords;
                let Some((u, v)) = k.project(&pc) else {
                    continue;
                };
                let Some(c) = png.at(u.round() as u32, v.round() as u32) else {
                    continue;
                };
                // The truth's wireframe is drawn over everything: left out.
                if c != TRUTH {
                    of += 1;
                    on_model += usize::from(is_model(c));
                }
            }
            if of < 100 {
                continue;
            }
            assert!(
                on_model * 5 >= of * 4,
                "{name}: {}: {on_model} of {of} projected vertices on model surface",
                spec.name
            );
            seen += 1;
        }
        assert!(seen >= 1, "{name}: no fitted object in view");
    }

    let out = d.join("bad.png");
    let fails = |args: &[&str], needles: &[&str]| {
        let o = dexrig(args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "dexrig {}: {err}", args.join(" "));
        for n in needles {
            assert!(
                err.contains(n),
                "dexrig {}: no {n:?} in: {err}",
                args.join(" ")
            );
        }
    };
    let r = rec.to_str().unwrap();
    let o = out.to_str().unwrap();
    fails(
        &["render", r, "--at", "1", "--out", o, "--camera", "cam99"],
        &["--camera cam99", "sim00, sim01"],
    );
    fails(
        &["render", r, "--at", "999", "--out", o],
        &["--at 999 s", "beyond"],
    );
    assert!(!out.exists());
    std::fs::write(&out, b"mine").unwrap();
    fails(
        &["render", r, "--at", "1", "--out", o],
        &[o, "already exists"],
    );
    assert_eq!(std::fs::read(&out).unwrap(), b"mine");
    std::fs::remove_dir_all(&d).ok();
}
