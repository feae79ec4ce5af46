#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Fuzz tests of the converted-MANO JSON loader ([`load_mano_json`], and
//! [`load_mano_json_file`] on a few files), the same harness as `fuzz_mesh.rs`
//! (`tests/fuzz_support/mod.rs`: byte-level mutations of the seeds in `tests/corpus/mano/`
//! and raw bytes, each case in a worker thread with a hang detector, a fixed seed and case
//! count). Every case must return, and every error must name the file it was given. The
//! seeds are synthetic models of MANO's layout (24 vertices) written by [`write_seed_corpus`];
//! they must load, so the mutations start from inputs that reach the loader's deep checks.
//! Also here: the file cap and the FIFO / device refusal of the path loader.
//!
//! Longer runs: `PROPTEST_CASES=100000 PROPTEST_SEED=random cargo test --release -p dexrig-fit
//! --test fuzz_mano`.

mod fuzz_support;

use std::path::Path;
use std::sync::Arc;

use dexrig_fit::hand::{load_mano_json, load_mano_json_file};
use fuzz_support::{config, corpus, input, run_case, Tally};
use proptest::prelude::*;
use serde_json::{json, Value};

const CASES: u32 = 1024;
const DIR: &str = env!("CARGO_MANIFEST_DIR");
const REGRESSIONS: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fuzz_mano.proptest-regressions"
);

fn check(bytes: Vec<u8>, tally: &Tally) {
    let r = load_mano_json(&bytes, "fuzz-mano.json");
    tally.record(&r);
    if let Err(e) = r {
        assert!(
            e.to_string().contains("fuzz-mano.json"),
            "error does not name the file: {e}"
        );
    }
}

#[test]
fn seeds_load() {
    let seeds = corpus(DIR, "mano");
    assert!(seeds.len() >= 2);
    for (i, s) in seeds.iter().enumerate() {
        let (model, _) = load_mano_json(s, "seed.json").unwrap_or_else(|e| panic!("seed {i}: {e}"));
        assert_eq!(model.v_template.len(), NV);
    }
}

#[test]
fn fuzz_mano_json() {
    let tally = Arc::new(Tally::default());
    let t = tally.clone();
    let mut runner = proptest::test_runner::TestRunner::new(config(CASES, REGRESSIONS));
    runner
        .run(&input(corpus(DIR, "mano")), move |bytes| {
            let t = t.clone();
            run_case(&bytes, move |b| check(b, &t))
        })
        .unwrap();
    let ok = tally.ok.load(std::sync::atomic::Ordering::Relaxed);
    let err = tally.err.load(std::sync::atomic::Ordering::Relaxed);
    eprintln!("mano: {ok} inputs loaded, {err} refused with an error, 0 panics, 0 hangs");
    assert!(
        err > 0,
        "mano: no mutated input was refused; is the fuzzing real?"
    );
}

proptest! {
    #![proptest_config(config(32, REGRESSIONS))]
    /// The path loader on a few mutated files: it returns, and names the path.
    #[test]
    fn fuzz_mano_files(bytes in input(corpus(DIR, "mano"))) {
        let dir = fuzz_support::temp_dir("mano-file");
        let path = dir.join("hand.json");
        std::fs::write(&path, &bytes).unwrap();
        run_case(&bytes, move |_| {
            if let Err(e) = load_mano_json_file(&path) {
                assert!(e.to_string().contains("hand.json"), "{e}");
            }
        })?;
    }
}

/// A FIFO and a device are refused at once (the loader neither blocks on the FIFO nor reads
/// /dev/zero without end), and a file over the cap by its size before it is read (a sparse
/// file: no disk is used). Each error names the file.
#[test]
fn fifo_device_and_oversized_files_are_refused() {
    let dir = fuzz_support::temp_dir("mano-cap");
    let fifo = dir.join("fifo.json");
    let _ = std::fs::remove_file(&fifo);
    let made = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .is_ok_and(|s| s.success());
    if made {
        let e = load_mano_json_file(&fifo).unwrap_err().to_string();
        assert!(e.contains("fifo.json") && e.contains("regular file"), "{e}");
        std::fs::remove_file(&fifo).unwrap();
    }
    let e = load_mano_json_file(Path::new("/dev/zero"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("/dev/zero") && e.contains("regular file"), "{e}");
    let big = dir.join("big.json");
    let f = std::fs::File::create(&big).unwrap();
    f.set_len((128 << 20) + 1).unwrap();
    drop(f);
    let e = load_mano_json_file(&big).unwrap_err().to_string();
    assert!(e.contains("big.json") && e.contains("cap"), "{e}");
    std::fs::remove_file(&big).unwrap();
    // The mesh and glTF path loaders follow the same rule.
    let e = dexrig_fit::mesh::load_mesh(
        Path::new("/dev/zero.obj"),
        dexrig_fit::mesh::MeshUnits::Metres,
    );
    assert!(e.is_err());
    if made {
        for name in ["fifo.obj", "fifo.glb"] {
            let p = dir.join(name);
            let _ = std::fs::remove_file(&p);
            std::process::Command::new("mkfifo")
                .arg(&p)
                .status()
                .unwrap();
            let e = if name.ends_with(".obj") {
                dexrig_fit::mesh::load_mesh(&p, dexrig_fit::mesh::MeshUnits::Metres)
                    .unwrap_err()
                    .to_string()
            } else {
                dexrig_fit::hand::load_gltf_hand_file(&p, dexrig_fit::hand::Side::Right)
                    .unwrap_err()
                    .to_string()
            };
            assert!(e.contains(name) && e.contains("regular file"), "{e}");
            std::fs::remove_file(&p).unwrap();
        }
    }
}

/// Arrays much longer than the model's sizes, and huge numbers where counts and indices go,
/// are errors naming the key, before memory proportional to them is spent.
#[test]
fn hostile_sizes_are_errors() {
    let mut doc = model_json();
    doc["kintree_table"][0][3] = json!(18446744073709551615_u64);
    let e = load_mano_json(&serde_json::to_vec(&doc).unwrap(), "k.json").unwrap_err();
    assert!(e.to_string().contains("k.json"), "{e}");
    let mut doc = model_json();
    doc["tips"] = json!([1e300, 3, 6, 12, 9]);
    let e = load_mano_json(&serde_json::to_vec(&doc).unwrap(), "t.json").unwrap_err();
    assert!(e.to_string().contains("t.json"), "{e}");
    // 200,000 vertices: over MAX_VERTICES; refused while parsing.
    let mut text = String::from("{\"v_template\":[");
    for i in 0..200_000 {
        if i > 0 {
            text.push(',');
        }
        text.push_str("[0,0,0]");
    }
    text.push_str("]}");
    let e = load_mano_json(text.as_bytes(), "v.json").unwrap_err();
    assert!(e.to_string().contains("v.json"), "{e}");
}

// ------------------------------------------------------------------------------------------
// Seed corpus: a synthetic model of MANO's layout (as fit/tests/mano.rs builds it)
// ------------------------------------------------------------------------------------------

const NV: usize = 24;

fn model_json() -> Value {
    let joint = |k: usize| {
        let k = k as f64;
        [0.01 + 0.03 * k, 0.02 - 0.002 * k, 0.001 * k]
    };
    let mut v: Vec<[f64; 3]> = (0..16).map(joint).collect();
    let add = |p: [f64; 3], d: [f64; 3]| [p[0] + d[0], p[1] + d[1], p[2] + d[2]];
    v.push(add(joint(1), [0.0, 0.02, 0.0]));
    v.push(add(joint(1), [0.01, -0.015, 0.004]));
    v.push([0.05, 0.05, 0.05]);
    v.push(add(joint(15), [0.004, 0.0, 0.0]));
    let v20 = add(joint(13), [0.0, 0.0, 0.008]);
    v.push(v20);
    v.push(add(v20, [0.0, 0.0, 0.03]));
    v.push(add(v20, [0.0, 0.03, 0.02]));
    v.push(add(v20, [0.02, -0.01, 0.03]));
    let tet = |a: u32, b: u32, c: u32, d: u32| [[a, b, c], [a, c, d], [a, d, b], [b, d, c]];
    let mut f = vec![[0, 1, 16], [12, 13, 14]];
    f.extend(tet(8, 9, 10, 11));
    f.extend(tet(20, 21, 22, 23));
    let mut w = vec![vec![0.0; 16]; NV];
    for (k, row) in w.iter_mut().enumerate().take(16) {
        row[k] = 1.0;
    }
    w[16][1] = 1.0;
    w[17][0] = 0.5;
    w[17][1] = 0.5;
    for (j, x) in [(4, 0.4), (2, 0.25), (9, 0.08), (0, 0.15), (1, 0.12)] {
        w[18][j] = x;
    }
    w[19][15] = 1.0;
    for row in w.iter_mut().skip(20) {
        row[0] = 1.0;
    }
    let mut j_reg = vec![vec![0.0; NV]; 16];
    for (k, row) in j_reg.iter_mut().enumerate().take(15) {
        row[k] = 1.0;
    }
    j_reg[15][15] = 0.5;
    j_reg[15][19] = 0.5;
    let mut shapedirs = vec![vec![vec![0.0; 10]; 3]; NV];
    shapedirs[3][0][0] = 0.01;
    shapedirs[19][2][1] = 0.005;
    let mut posedirs = vec![vec![vec![0.0; 135]; 3]; NV];
    posedirs[5][1][1] = 0.01;
    let comps: Vec<Vec<f64>> = (0..45)
        .map(|c| {
            (0..45)
                .map(|t| if t == (c + 1) % 45 { 2.0 } else { 0.0 })
                .collect()
        })
        .collect();
    json!({
        "v_template": v,
        "f": f,
        "weights": w,
        "J_regressor": j_reg,
        "kintree_table": [
            [4294967295u64, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14],
            (0..16).collect::<Vec<u32>>()
        ],
        "shapedirs": shapedirs,
        "posedirs": posedirs,
        "hands_components": comps,
        "hands_mean": (0..45).map(|t| 0.01 * (t as f64 + 1.0)).collect::<Vec<f64>>(),
        "side": "right",
        "tips": [15, 3, 6, 12, 9],
        "bs_style": "lbs"
    })
}

/// Writes the seed corpus (run by hand after a format change:
/// `cargo test --release -p dexrig-fit --test fuzz_mano -- --ignored write_seed_corpus`).
#[test]
#[ignore = "writes the committed seed corpus"]
fn write_seed_corpus() {
    let root = Path::new(DIR).join("tests/corpus/mano");
    std::fs::create_dir_all(&root).unwrap();
    let right = model_json();
    std::fs::write(
        root.join("synthetic_right.json"),
        serde_json::to_vec(&right).unwrap(),
    )
    .unwrap();
    // Left, the root's parent written as −1, no extra key.
    let mut left = model_json();
    left["side"] = json!("left");
    left["kintree_table"][0][0] = json!(-1);
    left.as_object_mut().unwrap().remove("bs_style");
    std::fs::write(
        root.join("synthetic_left.json"),
        serde_json::to_vec(&left).unwrap(),
    )
    .unwrap();
}
