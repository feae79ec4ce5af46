#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Fuzz tests of fit's file readers: the OBJ and PLY mesh loaders
//! ([`load_mesh_from_bytes`], [`load_mesh`]) and the glTF hand loader ([`load_gltf_hand`]).
//!
//! Inputs are byte-level mutations of the seed corpora in `tests/corpus/{obj,ply,gltf}/`
//! (written by [`write_seed_corpus`] with the project's own writers and by hand) and raw
//! bytes; see `tests/fuzz_support/mod.rs`. Every case must return (no panic, within the
//! per-case time cap), and every error must name the file it was given. The seeds themselves
//! must load, so the mutations start from inputs that reach the readers' deep paths.
//! Also here: the caps (file size) and the OBJ index 0 error.
//!
//! Longer runs: `PROPTEST_CASES=100000 cargo test --release -p dexrig-fit --test fuzz_mesh`.
//!
//! Deterministic in CI: a fixed seed (`RngSeed::Fixed`, through `fuzz_support::seeded`) and a
//! fixed case count; `PROPTEST_SEED` and `PROPTEST_CASES` opt in to other cases.

mod fuzz_support;

use std::path::Path;
use std::sync::Arc;

use dexrig_fit::hand::{load_gltf_hand, load_gltf_hand_file, Side, WEBXR_JOINTS};
use dexrig_fit::mesh::{
    load_mesh, load_mesh_from_bytes, shapes, write_obj, MeshError, MeshFormat, MeshUnits,
};
use fuzz_support::{config, corpus, input, run_case, Tally};
use nalgebra::Vector3;
use proptest::prelude::*;

const CASES: u32 = 2048;
const DIR: &str = env!("CARGO_MANIFEST_DIR");
const REGRESSIONS: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fuzz_mesh.proptest-regressions"
);

fn check_mesh(bytes: Vec<u8>, format: MeshFormat, tally: &Tally) {
    let name = match format {
        MeshFormat::Obj => "fuzz-input.obj",
        MeshFormat::Ply => "fuzz-input.ply",
    };
    let r = load_mesh_from_bytes(&bytes, format, MeshUnits::Millimetres, name);
    tally.record(&r);
    if let Err(e) = r {
        assert!(
            e.to_string().contains(name),
            "error does not name the file: {e}"
        );
    }
}

fn check_gltf(bytes: Vec<u8>, tally: &Tally) {
    let r = load_gltf_hand(&bytes, Side::Right, "fuzz-input.glb");
    tally.record(&r);
    if let Err(e) = r {
        assert!(
            e.to_string().contains("fuzz-input.glb"),
            "error does not name the file: {e}"
        );
    }
}

/// Runs the mesh readers' fuzz cases for one format; returns the tally.
fn fuzz_format(reader: &str, format: MeshFormat) -> Arc<Tally> {
    let seeds = corpus(DIR, reader);
    let tally = Arc::new(Tally::default());
    let t = tally.clone();
    let mut runner = proptest::test_runner::TestRunner::new(config(CASES, REGRESSIONS));
    runner
        .run(&input(seeds), move |bytes| {
            let t = t.clone();
            run_case(&bytes, move |b| check_mesh(b, format, &t))
        })
        .unwrap();
    tally
}

fn report(reader: &str, tally: &Tally) {
    let ok = tally.ok.load(std::sync::atomic::Ordering::Relaxed);
    let err = tally.err.load(std::sync::atomic::Ordering::Relaxed);
    eprintln!("{reader}: {ok} inputs loaded, {err} refused with an error, 0 panics, 0 hangs");
    assert!(
        err > 0,
        "{reader}: no mutated input was refused; is the fuzzing real?"
    );
}

#[test]
fn seeds_load() {
    for (reader, format) in [("obj", MeshFormat::Obj), ("ply", MeshFormat::Ply)] {
        for (i, seed) in corpus(DIR, reader).iter().enumerate() {
            load_mesh_from_bytes(seed, format, MeshUnits::Metres, "seed")
                .unwrap_or_else(|e| panic!("{reader} seed {i}: {e}"));
        }
    }
    for seed in corpus(DIR, "gltf") {
        let (model, report) = load_gltf_hand(&seed, Side::Right, "seed.glb").unwrap();
        assert!(!model.faces.is_empty() && report.file_vertices > 0);
    }
}

#[test]
fn fuzz_obj() {
    report("obj", &fuzz_format("obj", MeshFormat::Obj));
}

#[test]
fn fuzz_ply() {
    report("ply", &fuzz_format("ply", MeshFormat::Ply));
}

#[test]
fn fuzz_gltf() {
    let seeds = corpus(DIR, "gltf");
    let tally = Arc::new(Tally::default());
    let t = tally.clone();
    let mut runner = proptest::test_runner::TestRunner::new(config(CASES, REGRESSIONS));
    runner
        .run(&input(seeds), move |bytes| {
            let t = t.clone();
            run_case(&bytes, move |b| check_gltf(b, &t))
        })
        .unwrap();
    report("gltf", &tally);
}

proptest! {
    #![proptest_config(config(32, REGRESSIONS))]
    /// The path readers (`load_mesh`, `load_gltf_hand_file`) on a few mutated files: they
    /// return, and name the path.
    #[test]
    fn fuzz_mesh_files(bytes in input(corpus(DIR, "ply")), obj in any::<bool>()) {
        let dir = fuzz_support::temp_dir("mesh-file");
        let path = dir.join(if obj { "m.obj" } else { "m.ply" });
        std::fs::write(&path, &bytes).unwrap();
        run_case(&bytes, move |_| {
            if let Err(e) = load_mesh(&path, MeshUnits::Metres) {
                assert!(e.to_string().contains("m."), "{e}");
            }
            let _ = load_gltf_hand_file(&path, Side::Left);
        })?;
    }
}

/// Found by `fuzz_gltf`: a primitive whose POSITION accessor index is out of range made the
/// glTF validator (gltf-json 1.4.1) index out of bounds; it is an error naming the file.
#[test]
fn gltf_position_accessor_out_of_range_is_an_error() {
    let mut bad = corpus(DIR, "gltf").remove(0);
    let key = b"\"POSITION\":0";
    let at = bad
        .windows(key.len())
        .position(|w| w == key)
        .expect("the seed names its POSITION accessor");
    bad[at + key.len() - 1] = b'9'; // same length: the GLB chunk sizes still hold
    let e = load_gltf_hand(&bad, Side::Right, "oob.glb").unwrap_err();
    assert!(e.to_string().contains("oob.glb"), "{e}");
}

// ------------------------------------------------------------------------------------------
// glTF documents the loader must refuse (each an error naming the file, never a panic)
// ------------------------------------------------------------------------------------------

/// A GLB file's JSON document and binary chunk.
fn glb_split(glb: &[u8]) -> (serde_json::Value, Vec<u8>) {
    let word = |at: usize| u32::from_le_bytes(glb[at..at + 4].try_into().unwrap()) as usize;
    let jlen = word(12);
    let json = serde_json::from_slice(&glb[20..20 + jlen]).unwrap();
    let blen = word(20 + jlen);
    let bin = glb[28 + jlen..28 + jlen + blen].to_vec();
    (json, bin)
}

/// A GLB file of `json` and `bin` (padded as GLB requires).
fn glb_join(json: &serde_json::Value, bin: &[u8]) -> Vec<u8> {
    let mut js = serde_json::to_vec(json).unwrap();
    while !js.len().is_multiple_of(4) {
        js.push(b' ');
    }
    let mut bin = bin.to_vec();
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    let total = 12 + 8 + js.len() + 8 + bin.len();
    let mut out = Vec::new();
    out.extend(b"glTF");
    out.extend(2_u32.to_le_bytes());
    out.extend(u32::try_from(total).unwrap().to_le_bytes());
    out.extend(u32::try_from(js.len()).unwrap().to_le_bytes());
    out.extend(b"JSON");
    out.extend(js);
    out.extend(u32::try_from(bin.len()).unwrap().to_le_bytes());
    out.extend(b"BIN\0");
    out.extend(bin);
    out
}

/// The seed hand with its JSON edited by `edit` (and its binary chunk by `edit_bin`).
fn edited_seed(
    edit: impl FnOnce(&mut serde_json::Value),
    edit_bin: impl FnOnce(&mut Vec<u8>),
) -> Vec<u8> {
    let (mut json, mut bin) = glb_split(&seed_glb());
    edit(&mut json);
    edit_bin(&mut bin);
    json["buffers"][0]["byteLength"] = serde_json::json!(bin.len());
    glb_join(&json, &bin)
}

/// Loads `glb` as `name`: it must be refused, naming the file and containing `needle`.
fn refused(glb: &[u8], name: &str, needle: &str) -> String {
    let r = std::panic::catch_unwind(|| load_gltf_hand(glb, Side::Right, name));
    let msg = match r {
        Err(_) => panic!("{name}: the loader panicked"),
        Ok(Ok(_)) => panic!("{name}: loaded; expected an error containing {needle:?}"),
        Ok(Err(e)) => e.to_string(),
    };
    assert!(msg.contains(name) && msg.contains(needle), "{name}: {msg}");
    msg
}

#[test]
fn seed_helpers_round_trip() {
    let (json, bin) = glb_split(&seed_glb());
    assert_eq!(glb_join(&json, &bin), seed_glb());
    load_gltf_hand(&edited_seed(|_| {}, |_| {}), Side::Right, "same.glb").unwrap();
}

/// Found by fuzzing (cargo-fuzz and `PROPTEST_SEED=random` runs of `fuzz_gltf`): a JOINTS_0
/// accessor of componentType FLOAT (or any but unsigned byte/short) reached `unreachable!()`
/// in gltf 1.4.1's `Reader::read_joints` (src/mesh/mod.rs:413); WEIGHTS_0 likewise in
/// `read_weights`, and indices in `read_indices`. Every accessor's component type,
/// element type and normalized flag are checked before anything is read.
#[test]
fn accessors_of_the_wrong_component_type_are_errors() {
    // accessors: 0 POSITION, 1 JOINTS_0, 2 WEIGHTS_0, 3 indices, 4 inverse bind matrices.
    for (acc, field, value, name, needle) in [
        (
            1,
            "componentType",
            serde_json::json!(5126),
            "joints-float.glb",
            "JOINTS_0",
        ),
        (
            1,
            "componentType",
            serde_json::json!(5122),
            "joints-short.glb",
            "JOINTS_0",
        ),
        (
            1,
            "componentType",
            serde_json::json!(5125),
            "joints-uint.glb",
            "JOINTS_0",
        ),
        (
            1,
            "normalized",
            serde_json::json!(true),
            "joints-norm.glb",
            "JOINTS_0",
        ),
        (
            1,
            "type",
            serde_json::json!("VEC3"),
            "joints-vec3.glb",
            "JOINTS_0",
        ),
        (
            2,
            "componentType",
            serde_json::json!(5120),
            "weights-byte.glb",
            "WEIGHTS_0",
        ),
        (
            2,
            "componentType",
            serde_json::json!(5125),
            "weights-uint.glb",
            "WEIGHTS_0",
        ),
        (
            2,
            "componentType",
            serde_json::json!(5123),
            "weights-u16.glb",
            "normalized",
        ),
        (
            2,
            "type",
            serde_json::json!("MAT4"),
            "weights-mat4.glb",
            "WEIGHTS_0",
        ),
        (
            0,
            "componentType",
            serde_json::json!(5123),
            "pos-u16.glb",
            "POSITION",
        ),
        (
            0,
            "type",
            serde_json::json!("VEC2"),
            "pos-vec2.glb",
            "POSITION",
        ),
        (
            3,
            "componentType",
            serde_json::json!(5126),
            "idx-float.glb",
            "indices",
        ),
        (
            3,
            "componentType",
            serde_json::json!(5122),
            "idx-short.glb",
            "indices",
        ),
        (
            3,
            "type",
            serde_json::json!("VEC2"),
            "idx-vec2.glb",
            "indices",
        ),
        (
            4,
            "componentType",
            serde_json::json!(5123),
            "ibm-u16.glb",
            "inverse bind",
        ),
        (
            4,
            "type",
            serde_json::json!("MAT3"),
            "ibm-mat3.glb",
            "inverse bind",
        ),
    ] {
        let glb = edited_seed(|j| j["accessors"][acc][field] = value, |_| {});
        refused(&glb, name, needle);
    }
    // The kept regression input (fuzz/regressions/gltf/) is the seed with JOINTS_0 FLOAT.
    let raw = std::fs::read(
        Path::new(DIR).join("../fuzz/regressions/gltf/joints-componenttype-float.glb"),
    )
    .unwrap();
    refused(&raw, "joints-float-kept.glb", "JOINTS_0");
}

/// Normalized unsigned byte and short weights are valid glTF and load.
#[test]
fn normalized_integer_weights_load() {
    let glb = edited_seed(
        |j| {
            let n = j["accessors"][2]["count"].as_u64().unwrap();
            j["bufferViews"]
                .as_array_mut()
                .unwrap()
                .push(serde_json::json!({
                    "buffer": 0, "byteOffset": 8192, "byteLength": 4 * n
                }));
            let v = j["bufferViews"].as_array().unwrap().len() - 1;
            j["accessors"][2] = serde_json::json!({
                "bufferView": v, "componentType": 5121, "normalized": true,
                "count": n, "type": "VEC4"
            });
        },
        |bin| {
            bin.resize(8192, 0);
            for _ in 0..75 {
                bin.extend([255_u8, 0, 0, 0]);
            }
        },
    );
    load_gltf_hand(&glb, Side::Right, "u8-weights.glb").unwrap();
}

/// Byte ranges: a stride below the element size, an accessor past its view, a view past
/// its buffer, a count of inverse bind matrices other than the joints', a huge count.
#[test]
fn accessor_byte_ranges_are_checked() {
    let glb = edited_seed(
        |j| j["bufferViews"][0]["byteStride"] = serde_json::json!(4),
        |_| {},
    );
    refused(&glb, "stride.glb", "byteStride 4");
    let glb = edited_seed(
        |j| j["accessors"][0]["byteOffset"] = serde_json::json!(64),
        |_| {},
    );
    refused(&glb, "past-view.glb", "do not fit");
    let glb = edited_seed(
        |j| j["bufferViews"][1]["byteOffset"] = serde_json::json!(1 << 30),
        |_| {},
    );
    refused(&glb, "past-buffer.glb", "beyond buffer");
    let glb = edited_seed(
        |j| j["accessors"][4]["count"] = serde_json::json!(24),
        |_| {},
    );
    refused(&glb, "ibm-count.glb", "inverse bind matrices for 25 joints");
    let glb = edited_seed(
        |j| j["accessors"][1]["count"] = serde_json::json!(4_000_000_000_u64),
        |_| {},
    );
    refused(&glb, "huge-count.glb", "MAX_GLTF_ACCESSOR_COUNT");
    // A POSITION accessor with no buffer view reads as zeros: every vertex at one point.
    let glb = edited_seed(
        |j| {
            j["accessors"][0]
                .as_object_mut()
                .unwrap()
                .remove("bufferView");
        },
        |_| {},
    );
    let _ = std::panic::catch_unwind(|| load_gltf_hand(&glb, Side::Right, "zeros.glb"))
        .expect("no panic");
}

/// Sparse accessors: a valid one (one position moved) loads; counts, indices and views out
/// of range are errors.
#[test]
fn sparse_accessors_are_checked() {
    let sparse = |count: u64, indices: &[u16], values_at: u64| {
        let idx: Vec<u8> = indices.iter().flat_map(|i| i.to_le_bytes()).collect();
        let idx_len = idx.len() as u64;
        edited_seed(
            move |j| {
                let views = j["bufferViews"].as_array_mut().unwrap();
                views.push(
                    serde_json::json!({"buffer": 0, "byteOffset": 8192, "byteLength": idx_len}),
                );
                views.push(serde_json::json!({"buffer": 0, "byteOffset": values_at, "byteLength": 12 * count}));
                let n = views.len();
                j["accessors"][0]["sparse"] = serde_json::json!({
                    "count": count,
                    "indices": {"bufferView": n - 2, "componentType": 5123},
                    "values": {"bufferView": n - 1},
                });
            },
            move |bin| {
                bin.resize(8192, 0);
                bin.extend(&idx);
                bin.resize(8192 + 64, 0);
                for _ in 0..count {
                    for c in [0.0_f32, 0.001, 0.0] {
                        bin.extend(c.to_le_bytes());
                    }
                }
            },
        )
    };
    load_gltf_hand(&sparse(2, &[3, 7], 8192 + 64), Side::Right, "sparse.glb").unwrap();
    refused(
        &sparse(2, &[7, 3], 8192 + 64),
        "unsorted.glb",
        "increase strictly",
    );
    refused(
        &sparse(2, &[3, 3], 8192 + 64),
        "repeated.glb",
        "increase strictly",
    );
    refused(
        &sparse(1, &[75], 8192 + 64),
        "index-past.glb",
        "below the count",
    );
    refused(
        &sparse(76, &[0; 76], 8192 + 64),
        "count-past.glb",
        "sparse count 76",
    );
    refused(
        &sparse(2, &[3, 7], 1 << 20),
        "values-past.glb",
        "beyond buffer",
    );
}

/// glTF nodes form strict trees: a node that is its own child, a node with two parents, a
/// node listed twice by its parent and a cycle through two nodes are errors naming the file.
#[test]
fn node_graphs_that_are_not_trees_are_errors() {
    let glb = edited_seed(
        |j| j["nodes"][3]["children"] = serde_json::json!([3]),
        |_| {},
    );
    refused(&glb, "self-child.glb", "node 3 lists itself as its child");
    let glb = edited_seed(
        |j| j["nodes"][25]["children"] = serde_json::json!([7]),
        |_| {},
    );
    refused(&glb, "two-parents.glb", "node 7 is a child of node");
    let glb = edited_seed(
        |j| j["nodes"][4]["children"] = serde_json::json!([0]),
        |_| {},
    );
    refused(&glb, "cycle.glb", "cycle");
    let glb = edited_seed(
        |j| j["nodes"][1]["children"] = serde_json::json!([2, 2]),
        |_| {},
    );
    refused(
        &glb,
        "listed-twice.glb",
        "node 2 is a child of node 1 and again of node 1",
    );
    // The same in a .gltf (JSON) document without buffers.
    for (nodes, needle) in [
        ("[{\"children\":[0]}]", "node 0 lists itself"),
        (
            "[{\"children\":[2]},{\"children\":[2]},{}]",
            "node 2 is a child",
        ),
        (
            "[{\"children\":[1]},{\"children\":[2]},{\"children\":[0]}]",
            "cycle",
        ),
    ] {
        let doc = format!("{{\"asset\":{{\"version\":\"2.0\"}},\"nodes\":{nodes}}}");
        refused(doc.as_bytes(), "graph.gltf", needle);
    }
}

/// Writes the glTF regression inputs kept in `fuzz/regressions/gltf/` (run by hand:
/// `cargo test --release -p dexrig-fit --test fuzz_mesh -- --ignored write_gltf_regressions`).
#[test]
#[ignore = "writes committed regression inputs"]
fn write_gltf_regressions() {
    let dir = Path::new(DIR).join("../fuzz/regressions/gltf");
    std::fs::create_dir_all(&dir).unwrap();
    let set = |acc: usize, field: &'static str, v: serde_json::Value| {
        edited_seed(move |j| j["accessors"][acc][field] = v, |_| {})
    };
    for (name, glb) in [
        (
            "joints-componenttype-float.glb",
            set(1, "componentType", serde_json::json!(5126)),
        ),
        (
            "weights-componenttype-uint.glb",
            set(2, "componentType", serde_json::json!(5125)),
        ),
        (
            "indices-componenttype-float.glb",
            set(3, "componentType", serde_json::json!(5126)),
        ),
        (
            "position-stride-4.glb",
            edited_seed(
                |j| j["bufferViews"][0]["byteStride"] = serde_json::json!(4),
                |_| {},
            ),
        ),
        (
            "self-child.glb",
            edited_seed(
                |j| j["nodes"][3]["children"] = serde_json::json!([3]),
                |_| {},
            ),
        ),
    ] {
        std::fs::write(dir.join(name), glb).unwrap();
    }
}

/// A node chain 200 000 deep (each node the only child of the one before) is resolved
/// without recursion: the loader returns an error (no skinned mesh), it does not overflow
/// the test thread's stack. Likewise a parent cycle.
#[test]
fn deep_and_cyclic_node_chains_return() {
    let n = 200_000;
    let mut nodes = String::new();
    for i in 0..n {
        if i > 0 {
            nodes.push(',');
        }
        if i + 1 < n {
            nodes += &format!("{{\"children\":[{}],\"translation\":[0.001,0,0]}}", i + 1);
        } else {
            nodes += "{}";
        }
    }
    let json = format!(
        "{{\"asset\":{{\"version\":\"2.0\"}},\"scene\":0,\"scenes\":[{{\"nodes\":[0]}}],\"nodes\":[{nodes}]}}"
    );
    let e = load_gltf_hand(json.as_bytes(), Side::Right, "deep.gltf").unwrap_err();
    assert!(e.to_string().contains("deep.gltf"), "{e}");
    let cyclic =
        "{\"asset\":{\"version\":\"2.0\"},\"nodes\":[{\"children\":[1]},{\"children\":[0]}]}";
    let e = load_gltf_hand(cyclic.as_bytes(), Side::Right, "cycle.gltf").unwrap_err();
    assert!(e.to_string().contains("cycle.gltf"), "{e}");
}

/// OBJ indices start at 1: `f 0 1 2` is refused with a message that says so, naming the
/// file, the face and the line (it used to say "vertex 18446744073709551615").
#[test]
fn obj_index_zero_is_named_as_invalid() {
    let text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\n# comment\nf 0 1 2\n";
    let e = load_mesh_from_bytes(text.as_bytes(), MeshFormat::Obj, MeshUnits::Metres, "z.obj")
        .unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("z.obj")
            && msg.contains("line 7")
            && msg.contains("face 1")
            && msg.contains("vertex index 0 is invalid (OBJ indices start at 1)"),
        "{msg}"
    );
    assert!(!msg.contains("18446744073709551615"), "{msg}");
    // A relative index before the first vertex is named as written, too.
    let text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 -4\n";
    let msg = load_mesh_from_bytes(text.as_bytes(), MeshFormat::Obj, MeshUnits::Metres, "n.obj")
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("n.obj") && msg.contains("line 4") && msg.contains("-4"),
        "{msg}"
    );
    assert!(!msg.contains("18446744073709551615"), "{msg}");
    // Found by cargo-fuzz: index 0 in a texture-coordinate slot made tobj 4.0.5 compute
    // `usize::MAX * 2` (an overflow panic with overflow checks); it is refused first, naming
    // the line; so are normal indices beyond anything the file could hold.
    for (text, needle) in [
        (
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/0 3/1\n",
            "texture coordinate index 0 is invalid",
        ),
        (
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//9223372036854775807\n",
            "normal index 9223372036854775807 is out of range",
        ),
        (
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 -9223372036854775808\n",
            "n.obj",
        ),
        (
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nf 1/1 2/-1 3/-12\n",
            "texture coordinate index -12 reaches before the first (2 defined so far)",
        ),
    ] {
        let msg =
            load_mesh_from_bytes(text.as_bytes(), MeshFormat::Obj, MeshUnits::Metres, "n.obj")
                .unwrap_err()
                .to_string();
        assert!(msg.contains("n.obj") && msg.contains(needle), "{msg}");
    }
    for kept in [
        "crash-09ae2c4d-texcoord-index-0.obj",
        "crash-8b329266-texcoord-relative-before-first.obj",
    ] {
        let kept =
            std::fs::read(Path::new(DIR).join("../fuzz/regressions/obj").join(kept)).unwrap();
        let msg = load_mesh_from_bytes(&kept, MeshFormat::Obj, MeshUnits::Metres, "kept.obj")
            .unwrap_err()
            .to_string();
        assert!(msg.contains("kept.obj"), "{msg}");
    }
    // Past the last vertex stays a FaceIndexOutOfRange with the zero-based index.
    let text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n";
    let e = load_mesh_from_bytes(text.as_bytes(), MeshFormat::Obj, MeshUnits::Metres, "p.obj")
        .unwrap_err();
    assert!(
        matches!(
            e,
            MeshError::FaceIndexOutOfRange {
                face: 0,
                vertex: 8,
                vertex_count: 3,
                ..
            }
        ),
        "{e}"
    );
}

/// The larger of the two caps (mesh files 256 MiB, glTF 64 MiB), so a file over it is over
/// both.
const MESH_CAP: u64 =
    if dexrig_fit::mesh::MAX_MESH_FILE_BYTES > dexrig_fit::hand::MAX_GLTF_FILE_BYTES {
        dexrig_fit::mesh::MAX_MESH_FILE_BYTES
    } else {
        dexrig_fit::hand::MAX_GLTF_FILE_BYTES
    };

/// A mesh or glTF file larger than the cap is refused by its size, before it is read
/// (a sparse file: no disk is used).
#[test]
fn oversized_files_are_refused_before_reading() {
    let dir = fuzz_support::temp_dir("mesh-cap");
    for name in ["big.obj", "big.ply", "big.glb"] {
        let path = dir.join(name);
        let f = std::fs::File::create(&path).unwrap();
        f.set_len(MESH_CAP + 1).unwrap();
        drop(f);
        let msg = if name.ends_with(".glb") {
            load_gltf_hand_file(&path, Side::Right)
                .unwrap_err()
                .to_string()
        } else {
            load_mesh(&path, MeshUnits::Metres).unwrap_err().to_string()
        };
        assert!(msg.contains(name) && msg.contains("cap"), "{msg}");
        std::fs::remove_file(&path).unwrap();
    }
}

/// PLY: an ascii header whose counts promise more values than the bytes that follow is
/// refused before any element is read.
#[test]
fn ply_counts_beyond_the_file_are_refused() {
    let text = "ply\nformat ascii 1.0\nelement vertex 1000\nproperty float x\nproperty float y\n\
                property float z\nelement face 1\nproperty list uchar int vertex_indices\n\
                end_header\n0 0 0\n";
    let msg = load_mesh_from_bytes(text.as_bytes(), MeshFormat::Ply, MeshUnits::Metres, "c.ply")
        .unwrap_err()
        .to_string();
    assert!(msg.contains("c.ply") && msg.contains("truncated"), "{msg}");
}

// ------------------------------------------------------------------------------------------
// Seed corpus
// ------------------------------------------------------------------------------------------

/// The seed OBJ/PLY meshes: a coarse box (written with `write_obj`) and a tetrahedron.
fn tetra() -> (Vec<[f64; 3]>, Vec<[u32; 3]>) {
    (
        vec![
            [0.0, 0.0, 0.0],
            [0.0, 0.1, 0.0],
            [0.1, 0.0, 0.0],
            [0.0, 0.0, 0.1],
        ],
        vec![[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]],
    )
}

fn ply_header(encoding: &str, nv: usize, nf: usize) -> String {
    format!(
        "ply\nformat {encoding} 1.0\ncomment dexrig fuzz seed\nelement vertex {nv}\n\
         property float x\nproperty float y\nproperty float z\nproperty uchar red\n\
         element face {nf}\nproperty list uchar int vertex_indices\nend_header\n"
    )
}

fn ply_binary(big_endian: bool) -> Vec<u8> {
    let (v, f) = tetra();
    let mut out = ply_header(
        if big_endian {
            "binary_big_endian"
        } else {
            "binary_little_endian"
        },
        v.len(),
        f.len(),
    )
    .into_bytes();
    for p in &v {
        for c in p {
            let x = *c as f32;
            out.extend(if big_endian {
                x.to_be_bytes()
            } else {
                x.to_le_bytes()
            });
        }
        out.push(200);
    }
    for t in &f {
        out.push(3);
        for i in t {
            let i = *i as i32;
            out.extend(if big_endian {
                i.to_be_bytes()
            } else {
                i.to_le_bytes()
            });
        }
    }
    out
}

/// A GLB file of a WebXR-skeleton hand: 25 joints in chains from the wrist (local
/// translations), inverse bind matrices, and one small triangle skinned to each joint.
pub fn seed_glb() -> Vec<u8> {
    // Global rest positions (m): x along the fingers, y towards the thumb, z up from the back.
    let mut global: Vec<[f32; 3]> = vec![[0.0; 3]; 25];
    let mut parent: Vec<Option<usize>> = vec![None; 25];
    let thumb = [
        [0.02, 0.02, -0.01],
        [0.04, 0.04, -0.01],
        [0.05, 0.05, -0.01],
        [0.06, 0.06, -0.01],
    ];
    for (k, p) in thumb.iter().enumerate() {
        global[1 + k] = *p;
        parent[1 + k] = Some(k); // wrist (0) → metacarpal (1) → … → tip (4)
    }
    for (finger, y) in [0.02_f32, 0.0, -0.01, -0.02].iter().enumerate() {
        let base = 5 + 5 * finger;
        for (k, x) in [0.02_f32, 0.09, 0.13, 0.16, 0.18].iter().enumerate() {
            global[base + k] = [*x, *y, 0.0];
            parent[base + k] = Some(if k == 0 { 0 } else { base + k - 1 });
        }
    }
    let mut nodes = Vec::new();
    for j in 0..25 {
        let p = global[j];
        let q = parent[j].map_or([0.0; 3], |pa| global[pa]);
        let children: Vec<usize> = (0..25).filter(|c| parent[*c] == Some(j)).collect();
        let mut n = serde_json::json!({
            "name": WEBXR_JOINTS[j],
            "translation": [p[0] - q[0], p[1] - q[1], p[2] - q[2]],
        });
        if !children.is_empty() {
            n["children"] = serde_json::json!(children);
        }
        nodes.push(n);
    }
    nodes.push(serde_json::json!({"name": "hand", "mesh": 0, "skin": 0}));

    let mut bin: Vec<u8> = Vec::new();
    let mut views = Vec::new();
    let mut push_view = |bin: &mut Vec<u8>, bytes: Vec<u8>| -> usize {
        while !bin.len().is_multiple_of(4) {
            bin.push(0);
        }
        views.push(serde_json::json!({
            "buffer": 0, "byteOffset": bin.len(), "byteLength": bytes.len()
        }));
        bin.extend(bytes);
        views.len() - 1
    };
    let mut pos = Vec::new();
    let mut joints = Vec::new();
    let mut weights = Vec::new();
    let mut indices = Vec::new();
    for (j, p) in global.iter().enumerate() {
        for d in [[0.0_f32, 0.0, 0.0], [0.004, 0.0, 0.0], [0.0, 0.004, 0.001]] {
            indices.push(u16::try_from(pos.len()).unwrap());
            pos.push([p[0] + d[0], p[1] + d[1], p[2] + d[2]]);
            joints.push([u16::try_from(j).unwrap(), 0, 0, 0]);
            weights.push([1.0_f32, 0.0, 0.0, 0.0]);
        }
    }
    let mut lo = [f32::MAX; 3];
    let mut hi = [f32::MIN; 3];
    for p in &pos {
        for c in 0..3 {
            lo[c] = lo[c].min(p[c]);
            hi[c] = hi[c].max(p[c]);
        }
    }
    let f32s = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    let v_pos = push_view(&mut bin, f32s(&pos.concat()));
    let v_joints = push_view(
        &mut bin,
        joints
            .concat()
            .iter()
            .flat_map(|x| x.to_le_bytes())
            .collect(),
    );
    let v_weights = push_view(&mut bin, f32s(&weights.concat()));
    let v_idx = push_view(
        &mut bin,
        indices.iter().flat_map(|x| x.to_le_bytes()).collect(),
    );
    // Inverse bind matrices: the inverse of each joint's global (pure translation) transform,
    // column-major.
    let mut ibm = Vec::new();
    for p in &global {
        ibm.extend([1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
        ibm.extend([-p[0], -p[1], -p[2], 1.0]);
    }
    let v_ibm = push_view(&mut bin, f32s(&ibm));
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    let n = pos.len();
    let json = serde_json::json!({
        "asset": {"version": "2.0", "generator": "dexrig fuzz seed"},
        "scene": 0,
        "scenes": [{"nodes": [0, 25]}],
        "nodes": nodes,
        "skins": [{"name": "hand", "joints": (0..25).collect::<Vec<_>>(), "inverseBindMatrices": 4}],
        "meshes": [{"primitives": [{
            "attributes": {"POSITION": 0, "JOINTS_0": 1, "WEIGHTS_0": 2},
            "indices": 3, "mode": 4
        }]}],
        "buffers": [{"byteLength": bin.len()}],
        "bufferViews": views,
        "accessors": [
            {"bufferView": v_pos, "componentType": 5126, "count": n, "type": "VEC3",
             "min": lo, "max": hi},
            {"bufferView": v_joints, "componentType": 5123, "count": n, "type": "VEC4"},
            {"bufferView": v_weights, "componentType": 5126, "count": n, "type": "VEC4"},
            {"bufferView": v_idx, "componentType": 5123, "count": n, "type": "SCALAR"},
            {"bufferView": v_ibm, "componentType": 5126, "count": 25, "type": "MAT4"},
        ],
    });
    let mut js = serde_json::to_vec(&json).unwrap();
    while !js.len().is_multiple_of(4) {
        js.push(b' ');
    }
    let total = 12 + 8 + js.len() + 8 + bin.len();
    let mut out = Vec::new();
    out.extend(b"glTF");
    out.extend(2_u32.to_le_bytes());
    out.extend(u32::try_from(total).unwrap().to_le_bytes());
    out.extend(u32::try_from(js.len()).unwrap().to_le_bytes());
    out.extend(b"JSON");
    out.extend(js);
    out.extend(u32::try_from(bin.len()).unwrap().to_le_bytes());
    out.extend(b"BIN\0");
    out.extend(bin);
    out
}

/// Writes the seed corpus (run by hand after a format change:
/// `cargo test --release -p dexrig-fit --test fuzz_mesh -- --ignored write_seed_corpus`).
#[test]
#[ignore = "writes the committed seed corpus"]
fn write_seed_corpus() {
    let root = Path::new(DIR).join("tests/corpus");
    for d in ["obj", "ply", "gltf"] {
        std::fs::create_dir_all(root.join(d)).unwrap();
    }
    let mut out = Vec::new();
    let cube = shapes::box_mesh(Vector3::new(0.1, 0.06, 0.04), 0.05);
    write_obj(&cube, &mut out).unwrap();
    std::fs::write(root.join("obj/box_write_obj.obj"), &out).unwrap();
    // By hand: groups, materials, texture and normal indices, relative indices, a quad.
    std::fs::write(
        root.join("obj/features.obj"),
        "# dexrig fuzz seed\nmtllib none.mtl\no first\nv 0 0 0\nv 0.1 0 0\nv 0.1 0.1 0\n\
         v 0 0.1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvn 0 0 1\ng quad\nusemtl a\ns 1\n\
         f 1/1/1 2/2/1 3/3/1 4/1/1\no second\nv 0 0 0.1\nv 0.1 0 0.1\nv 0 0.1 0.1\n\
         f -3//1 -2//1 -1//1\nl 1 2\np 3\n",
    )
    .unwrap();
    let (v, f) = tetra();
    let mut ascii = ply_header("ascii", v.len(), f.len());
    for p in &v {
        ascii += &format!("{} {} {} 10\n", p[0], p[1], p[2]);
    }
    for t in &f {
        ascii += &format!("3 {} {} {}\n", t[0], t[1], t[2]);
    }
    std::fs::write(root.join("ply/tetra_ascii.ply"), ascii).unwrap();
    std::fs::write(root.join("ply/tetra_le.ply"), ply_binary(false)).unwrap();
    std::fs::write(root.join("ply/tetra_be.ply"), ply_binary(true)).unwrap();
    std::fs::write(root.join("gltf/webxr_skeleton.glb"), seed_glb()).unwrap();
}
