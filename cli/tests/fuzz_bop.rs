#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Fuzz tests of the BOP readers: the results CSV ([`parse_estimates`]), `scene_camera.json`
//! ([`parse_scene_camera`]) and the 16-bit depth PNG ([`decode_depth_png`]), with their caps
//! (file sizes, depth pixels, listed row errors).
//!
//! Inputs are byte-level mutations of the seeds in `tests/corpus/{results_csv,scene_camera,
//! depth_png}/` (written by [`write_seed_corpus`] with the module's own writers) and raw
//! bytes; see `fit/tests/fuzz_support/mod.rs`. Every case must return (no panic, within the
//! per-case time cap) and every error must name the file.
//!
//! Longer runs: `PROPTEST_CASES=100000 cargo test --release -p dexrig --test fuzz_bop`.
//!
//! Deterministic in CI: a fixed seed (`RngSeed::Fixed`, through `fuzz_support::seeded`) and a
//! fixed case count; `PROPTEST_SEED` and `PROPTEST_CASES` opt in to other cases.

#[path = "../../fit/tests/fuzz_support/mod.rs"]
mod fuzz_support;

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::Ordering;
use std::sync::Arc;

use dexrig::bop_io::{
    decode_depth_png, parse_estimates, parse_scene_camera, read_depth_png, read_estimates,
    read_scene_camera, write_depth_png, write_estimates, write_scene_camera, DepthImage, Estimate,
    SceneCamera, MAX_DEPTH_PIXELS, MAX_DEPTH_PNG_BYTES, MAX_LISTED_ROW_ERRORS,
    MAX_RESULTS_CSV_BYTES, MAX_SCENE_CAMERA_BYTES,
};
use fuzz_support::{config, corpus, input, run_case, Tally};

const CASES: u32 = 1024;
const DIR: &str = env!("CARGO_MANIFEST_DIR");
const REGRESSIONS: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fuzz_bop.proptest-regressions"
);

fn fuzz(reader: &'static str, check: fn(&[u8], &Tally)) {
    let tally = Arc::new(Tally::default());
    let t = tally.clone();
    let mut runner = proptest::test_runner::TestRunner::new(config(CASES, REGRESSIONS));
    runner
        .run(&input(corpus(DIR, reader)), move |bytes| {
            let t = t.clone();
            run_case(&bytes, move |b| check(&b, &t))
        })
        .unwrap();
    let ok = tally.ok.load(Ordering::Relaxed);
    let err = tally.err.load(Ordering::Relaxed);
    eprintln!("{reader}: {ok} read, {err} refused with an error, 0 panics, 0 hangs");
    assert!(err > 0 && ok > 0, "{reader}: {ok} read, {err} refused");
}

#[test]
fn seeds_read() {
    for s in corpus(DIR, "results_csv") {
        let p = parse_estimates(std::str::from_utf8(&s).unwrap(), "seed.csv");
        assert!(
            p.errors.is_empty() && !p.estimates.is_empty(),
            "{:?}",
            p.errors
        );
    }
    for s in corpus(DIR, "scene_camera") {
        assert!(
            !parse_scene_camera(std::str::from_utf8(&s).unwrap(), "seed.json")
                .unwrap()
                .is_empty()
        );
    }
    for s in corpus(DIR, "depth_png") {
        decode_depth_png(&s, "seed.png").unwrap();
    }
}

#[test]
fn fuzz_results_csv() {
    fuzz("results_csv", |b, t| {
        let text = String::from_utf8_lossy(b);
        let parsed = parse_estimates(&text, "fuzz_results.csv");
        // A file with no malformed row counts as read.
        let r: Result<(), ()> = if parsed.errors.is_empty() {
            Ok(())
        } else {
            Err(())
        };
        t.record(&r);
        for e in &parsed.errors {
            assert!(e.to_string().contains("fuzz_results.csv"), "{e}");
        }
        assert!(parsed.errors.len() <= MAX_LISTED_ROW_ERRORS + 1);
    });
}

#[test]
fn fuzz_scene_camera_json() {
    fuzz("scene_camera", |b, t| {
        let text = String::from_utf8_lossy(b);
        let r = parse_scene_camera(&text, "fuzz_scene_camera.json");
        t.record(&r);
        if let Err(e) = r {
            assert!(e.to_string().contains("fuzz_scene_camera.json"), "{e}");
        }
    });
}

#[test]
fn fuzz_depth_png() {
    fuzz("depth_png", |b, t| {
        let r = decode_depth_png(b, "fuzz_depth.png");
        t.record(&r);
        match r {
            Err(e) => assert!(e.to_string().contains("fuzz_depth.png"), "{e}"),
            Ok(img) => assert_eq!(
                img.data.len() as u64,
                u64::from(img.width) * u64::from(img.height)
            ),
        }
    });
}

/// Malformed rows past [`MAX_LISTED_ROW_ERRORS`] are counted in one last error, which names
/// the first unlisted line; the good rows among them are all kept.
#[test]
fn row_errors_are_capped_and_counted() {
    let mut text = String::from("scene_id,im_id,obj_id,score,R,t,time\n");
    let n_bad = MAX_LISTED_ROW_ERRORS + 500;
    for _ in 0..n_bad {
        text += "x\n";
    }
    text += "1,2,3,0.5,1 0 0 0 1 0 0 0 1,0 0 500,0.1\n";
    let p = parse_estimates(&text, "many.csv");
    assert_eq!(p.estimates.len(), 1);
    assert_eq!(p.errors.len(), MAX_LISTED_ROW_ERRORS + 1);
    let last = p.errors.last().unwrap().to_string();
    let first_unlisted = MAX_LISTED_ROW_ERRORS + 2; // header is line 1
    assert!(
        last.contains(&format!("many.csv:{first_unlisted}:")) && last.contains("500 more"),
        "{last}"
    );
}

/// Files over their cap are refused by their size, naming the file and the cap (sparse
/// files: no disk is used).
#[test]
fn oversized_files_are_refused() {
    let dir = fuzz_support::temp_dir("bop-cap");
    let cases: [(&str, u64, &str); 3] = [
        ("big.csv", MAX_RESULTS_CSV_BYTES, "MAX_RESULTS_CSV_BYTES"),
        ("big.json", MAX_SCENE_CAMERA_BYTES, "MAX_SCENE_CAMERA_BYTES"),
        ("big.png", MAX_DEPTH_PNG_BYTES, "MAX_DEPTH_PNG_BYTES"),
    ];
    for (name, cap, cap_name) in cases {
        let path = dir.join(name);
        let f = std::fs::File::create(&path).unwrap();
        f.set_len(cap + 1).unwrap();
        drop(f);
        let e = match name {
            "big.csv" => read_estimates(&path).unwrap_err().to_string(),
            "big.json" => read_scene_camera(&path).unwrap_err().to_string(),
            _ => read_depth_png(&path).unwrap_err().to_string(),
        };
        assert!(e.contains(name) && e.contains(cap_name), "{e}");
        std::fs::remove_file(&path).unwrap();
    }
}

/// A PNG header over [`MAX_DEPTH_PIXELS`] is refused from the header.
#[test]
fn png_dimensions_over_the_cap_are_refused() {
    let mut png = corpus(DIR, "depth_png").remove(0);
    png[16..20].copy_from_slice(&65535_u32.to_be_bytes());
    png[20..24].copy_from_slice(&65535_u32.to_be_bytes());
    let e = decode_depth_png(&png, "wide.png").unwrap_err().to_string();
    assert!(e.contains("wide.png"), "{e}");
    const { assert!(65535_u64 * 65535 > MAX_DEPTH_PIXELS) };
}

/// Writes the seed corpus with the module's writers (run by hand after a format change:
/// `cargo test --release -p dexrig --test fuzz_bop -- --ignored write_seed_corpus`).
#[test]
#[ignore = "writes the committed seed corpus"]
fn write_seed_corpus() {
    let root = Path::new(DIR).join("tests/corpus");
    for d in ["results_csv", "scene_camera", "depth_png"] {
        std::fs::create_dir_all(root.join(d)).unwrap();
    }
    let (s, c) = (0.3_f64.sin(), 0.3_f64.cos());
    let rows = vec![
        Estimate {
            scene_id: 48,
            im_id: 1,
            obj_id: 5,
            score: 0.875,
            r: [c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0],
            t_mm: [12.5, -40.1, 812.0],
            time_s: 0.1234,
            line: 0,
        },
        Estimate {
            scene_id: 48,
            im_id: 4294967295,
            obj_id: 21,
            score: -1.5e-7,
            r: [1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0],
            t_mm: [0.0, -0.0, 1e-300],
            time_s: -1.0,
            line: 0,
        },
    ];
    let mut out = Vec::new();
    write_estimates(&mut out, &rows).unwrap();
    std::fs::write(root.join("results_csv/results.csv"), out).unwrap();
    let mut cams = BTreeMap::new();
    for (id, fx) in [(1_u32, 1066.778), (2, 1077.836), (1000, 572.4114)] {
        cams.insert(
            id,
            SceneCamera {
                fx,
                fy: fx + 1.5,
                cx: 312.9869,
                cy: 241.3109,
                depth_scale_mm: 0.1,
            },
        );
    }
    let mut out = Vec::new();
    write_scene_camera(&mut out, &cams).unwrap();
    std::fs::write(root.join("scene_camera/scene_camera.json"), out).unwrap();
    // BOP's own layout: extra keys that the reader ignores.
    std::fs::write(
        root.join("scene_camera/with_extrinsics.json"),
        "{\n  \"0\": {\"cam_K\": [1066.778, 0.0, 312.9869, 0.0, 1067.487, 241.3109, 0.0, 0.0, \
         1.0], \"cam_R_w2c\": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], \"cam_t_w2c\": \
         [0.0, 0.0, 0.0], \"depth_scale\": 0.1, \"elev\": 45, \"mode\": 0}\n}\n",
    )
    .unwrap();
    let (w, h) = (40_u32, 30_u32);
    let img = DepthImage {
        width: w,
        height: h,
        data: (0..w * h)
            .map(|i| u16::try_from(700 + (i % w) * 3 + (i / w) * 2).unwrap())
            .collect(),
    };
    let mut out = Vec::new();
    write_depth_png(&mut out, &img).unwrap();
    std::fs::write(root.join("depth_png/depth.png"), out).unwrap();
}
