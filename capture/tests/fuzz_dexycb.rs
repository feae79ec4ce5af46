#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Fuzz tests of the DexYCB sequence readers: `meta.yml` ([`parse_meta`]), the 16-bit depth
//! PNG ([`read_depth_png`]), `pose.npz` ([`load_poses`]) and `labels_*.npz`
//! ([`frame_keypoints`]), with their caps (file sizes, npy header length and nesting, array
//! values) checked before anything is allocated.
//!
//! Inputs are byte-level mutations of the seeds in `tests/corpus/{meta,depth_png,npz}/`
//! (written by [`write_seed_corpus`]: PNGs with the `png` encoder, npz archives with `npyz`'s
//! writer as `dexrig export` does and as stored zips built here) and raw bytes; see
//! `fit/tests/fuzz_support/mod.rs`. The path readers get each case as a temporary file.
//! Every case must return (no panic, within the per-case time cap) and every error must name
//! the file.
//!
//! Longer runs: `PROPTEST_CASES=100000 cargo test --release -p dexrig-capture --test fuzz_dexycb`.
//!
//! Deterministic in CI: a fixed seed (`RngSeed::Fixed`, through `fuzz_support::seeded`) and a
//! fixed case count; `PROPTEST_SEED` and `PROPTEST_CASES` opt in to other cases.

#[path = "../../fit/tests/fuzz_support/mod.rs"]
mod fuzz_support;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use dexrig_capture::dexycb::{
    frame_keypoints, load_poses, parse_meta, read_depth_png, SequenceMeta, MAX_DEPTH_PNG_BYTES,
    MAX_NPZ_VALUES,
};
use dexrig_fit::math::Pose;
use fuzz_support::{config, corpus, input, run_case, Tally};
use npyz::WriterBuilder;

const CASES: u32 = 1024;
const DIR: &str = env!("CARGO_MANIFEST_DIR");
const REGRESSIONS: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fuzz_dexycb.proptest-regressions"
);

/// Seed depth images are this size (px).
const W: u32 = 64;
const H: u32 = 48;

/// The `meta.yml` the seed `pose.npz` files match: 3 frames, 2 objects, 1 hand.
fn seed_meta() -> SequenceMeta {
    parse_meta(
        std::str::from_utf8(&corpus(DIR, "meta")[0]).unwrap(),
        "meta.yml",
    )
    .unwrap()
}

static CASE: AtomicUsize = AtomicUsize::new(0);

/// Writes `bytes` to a fresh temporary file named `name` (in its own folder, so the error
/// can be checked to name it).
fn case_file(bytes: &[u8], name: &str) -> PathBuf {
    let n = CASE.fetch_add(1, Ordering::Relaxed);
    let dir = fuzz_support::temp_dir("dexycb").join(format!("case{n}"));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    std::fs::write(&path, bytes).unwrap();
    path
}

fn finish(path: &Path) {
    if let Some(dir) = path.parent() {
        let _ = std::fs::remove_dir_all(dir);
    }
}

fn tally_report(reader: &str, tally: &Tally, need_ok: bool) {
    let ok = tally.ok.load(Ordering::Relaxed);
    let err = tally.err.load(Ordering::Relaxed);
    eprintln!("{reader}: {ok} read, {err} refused with an error, 0 panics, 0 hangs");
    assert!(
        err > 0,
        "{reader}: nothing was refused; is the fuzzing real?"
    );
    assert!(!need_ok || ok > 0, "{reader}: nothing was read");
}

fn fuzz(reader: &'static str, cases: u32, check: fn(Vec<u8>, &Tally)) {
    let tally = Arc::new(Tally::default());
    let t = tally.clone();
    let mut runner = proptest::test_runner::TestRunner::new(config(cases, REGRESSIONS));
    runner
        .run(&input(corpus(DIR, reader)), move |bytes| {
            let t = t.clone();
            run_case(&bytes, move |b| check(b, &t))
        })
        .unwrap();
    tally_report(reader, &tally, true);
}

#[test]
fn seeds_read() {
    seed_meta();
    let mut out = vec![0_u16; (W * H) as usize];
    let mut scratch = Vec::new();
    let mut read = 0;
    for (i, png) in corpus(DIR, "depth_png").iter().enumerate() {
        let p = case_file(png, "seed.png");
        // The 8-bit seed is there to be refused; the 16-bit ones must read.
        if read_depth_png(&p, W, H, &mut out, &mut scratch).is_ok() {
            read += 1;
        }
        finish(&p);
        assert!(i < 8);
    }
    assert!(read >= 2, "{read} seed PNGs read");
    let meta = seed_meta();
    let mut poses = 0;
    let mut labels = 0;
    for npz in corpus(DIR, "npz") {
        let p = case_file(&npz, "seed.npz");
        poses += usize::from(load_poses(&p, &meta).is_ok());
        labels += usize::from(matches!(
            frame_keypoints(&p, &Pose::identity()),
            Ok(Some(_))
        ));
        finish(&p);
    }
    assert!(
        poses >= 2 && labels >= 1,
        "{poses} pose.npz, {labels} labels read"
    );
}

#[test]
fn fuzz_meta_yaml() {
    fuzz("meta", CASES, |b, t| {
        let text = String::from_utf8_lossy(&b);
        let r = parse_meta(&text, "fuzz_meta.yml");
        t.record(&r);
        if let Err(e) = r {
            assert!(e.to_string().contains("fuzz_meta.yml"), "{e}");
        }
    });
}

#[test]
fn fuzz_depth_png() {
    fuzz("depth_png", CASES, |b, t| {
        let p = case_file(&b, "fuzz_depth.png");
        let mut out = vec![0_u16; (W * H) as usize];
        let mut scratch = Vec::new();
        let r = read_depth_png(&p, W, H, &mut out, &mut scratch);
        t.record(&r);
        if let Err(e) = r {
            assert!(e.to_string().contains("fuzz_depth.png"), "{e}");
        }
        finish(&p);
    });
}

#[test]
fn fuzz_npz() {
    let meta = Arc::new(seed_meta());
    let tally = Arc::new(Tally::default());
    let t = tally.clone();
    let mut runner = proptest::test_runner::TestRunner::new(config(CASES, REGRESSIONS));
    runner
        .run(&input(corpus(DIR, "npz")), move |bytes| {
            let t = t.clone();
            let meta = meta.clone();
            run_case(&bytes, move |b| {
                let p = case_file(&b, "fuzz_pose.npz");
                let r = load_poses(&p, &meta);
                t.record(&r);
                if let Err(e) = r {
                    assert!(e.to_string().contains("fuzz_pose.npz"), "{e}");
                }
                let r = frame_keypoints(&p, &Pose::identity());
                if let Err(e) = r {
                    assert!(e.to_string().contains("fuzz_pose.npz"), "{e}");
                }
                finish(&p);
            })
        })
        .unwrap();
    tally_report("npz", &tally, true);
}

// ------------------------------------------------------------------------------------------
// Caps
// ------------------------------------------------------------------------------------------

/// An npz whose array header claims a shape beyond [`MAX_NPZ_VALUES`] (or beyond u64) is
/// refused from the header, before any data is read; so is one whose shape differs from
/// meta.yml's, even if its data would be there.
#[test]
fn npz_shapes_are_checked_before_the_data() {
    let meta = seed_meta();
    for shape in ["(16777217,)", "(4294967296, 4294967296, 7)", "(3, 2, 7, 1)"] {
        let npy = npy_f32(shape, &[]);
        let zip = stored_zip(&[("pose_y.npy", npy)]);
        let p = case_file(&zip, "huge.npz");
        let e = load_poses(&p, &meta).unwrap_err().to_string();
        assert!(e.contains("huge.npz") && e.contains("pose_y"), "{e}");
        if shape != "(3, 2, 7, 1)" {
            assert!(e.contains("MAX_NPZ_VALUES"), "{e}");
        } else {
            assert!(e.contains("expected [3, 2, 7]"), "{e}");
        }
        finish(&p);
    }
    assert_eq!(MAX_NPZ_VALUES, 1 << 24);
}

/// A version-2 npy header claiming 4 GiB, and one nested 100 brackets deep, are refused
/// before `npyz` allocates or parses them.
#[test]
fn npy_headers_are_capped() {
    let meta = seed_meta();
    let mut v2 = b"\x93NUMPY\x02\x00".to_vec();
    v2.extend(u32::MAX.to_le_bytes());
    v2.extend(b"{'descr': '<f4'");
    let deep = format!(
        "{{'descr': '<f4', 'fortran_order': False, 'shape': {}3{}, }}",
        "(".repeat(100),
        ",)".repeat(100)
    );
    let mut v1 = b"\x93NUMPY\x01\x00".to_vec();
    v1.extend(u16::try_from(deep.len() + 1).unwrap().to_le_bytes());
    v1.extend(deep.as_bytes());
    v1.push(b'\n');
    for (npy, want) in [(v2, "header"), (v1, "nested")] {
        let zip = stored_zip(&[("pose_y.npy", npy)]);
        let p = case_file(&zip, "hdr.npz");
        let e = load_poses(&p, &meta).unwrap_err().to_string();
        assert!(e.contains("hdr.npz") && e.contains(want), "{e}");
        finish(&p);
    }
}

/// A depth PNG file over the size cap is refused by its size (a sparse file).
#[test]
fn oversized_png_is_refused() {
    let dir = fuzz_support::temp_dir("dexycb-cap");
    let path = dir.join("big.png");
    let f = std::fs::File::create(&path).unwrap();
    f.set_len(MAX_DEPTH_PNG_BYTES + 1).unwrap();
    drop(f);
    let mut out = vec![0_u16; (W * H) as usize];
    let e = read_depth_png(&path, W, H, &mut out, &mut Vec::new())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("big.png") && e.contains("MAX_DEPTH_PNG_BYTES"),
        "{e}"
    );
    std::fs::remove_file(&path).unwrap();
}

/// A PNG header claiming 65535 × 65535 pixels is refused from its header (the size the
/// intrinsics are for), before the image is decoded or its buffer allocated.
#[test]
fn png_header_dimensions_are_checked_first() {
    let mut png = corpus(DIR, "depth_png").remove(0);
    // IHDR data starts at byte 16: width, height (big endian). The CRC no longer matches;
    // either error is fine, neither may allocate 8 GiB.
    png[16..20].copy_from_slice(&65535_u32.to_be_bytes());
    png[20..24].copy_from_slice(&65535_u32.to_be_bytes());
    let p = case_file(&png, "wide.png");
    let mut out = vec![0_u16; (W * H) as usize];
    let e = read_depth_png(&p, W, H, &mut out, &mut Vec::new())
        .unwrap_err()
        .to_string();
    assert!(e.contains("wide.png"), "{e}");
    finish(&p);
}

// ------------------------------------------------------------------------------------------
// Seed corpus
// ------------------------------------------------------------------------------------------

fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = 0xffff_ffff_u32;
    for &b in bytes {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xedb8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

/// A zip archive of `files`, stored (not compressed), so mutations reach the npy bytes.
fn stored_zip(files: &[(&str, Vec<u8>)]) -> Vec<u8> {
    let mut out = Vec::new();
    let mut central = Vec::new();
    for (name, data) in files {
        let offset = u32::try_from(out.len()).unwrap();
        let crc = crc32(data);
        let len = u32::try_from(data.len()).unwrap();
        let name_len = u16::try_from(name.len()).unwrap();
        let common = |v: &mut Vec<u8>| {
            v.extend(20_u16.to_le_bytes()); // version needed
            v.extend(0_u16.to_le_bytes()); // flags
            v.extend(0_u16.to_le_bytes()); // stored
            v.extend(0_u16.to_le_bytes()); // time
            v.extend(0x21_u16.to_le_bytes()); // date
            v.extend(crc.to_le_bytes());
            v.extend(len.to_le_bytes());
            v.extend(len.to_le_bytes());
            v.extend(name_len.to_le_bytes());
            v.extend(0_u16.to_le_bytes()); // extra
        };
        out.extend(0x0403_4b50_u32.to_le_bytes());
        common(&mut out);
        out.extend(name.as_bytes());
        out.extend(data);
        central.extend(0x0201_4b50_u32.to_le_bytes());
        central.extend(20_u16.to_le_bytes()); // version made by
        common(&mut central);
        central.extend(0_u16.to_le_bytes()); // comment
        central.extend(0_u16.to_le_bytes()); // disk
        central.extend(0_u16.to_le_bytes()); // internal attributes
        central.extend(0_u32.to_le_bytes()); // external attributes
        central.extend(offset.to_le_bytes());
        central.extend(name.as_bytes());
    }
    let cd_offset = u32::try_from(out.len()).unwrap();
    let cd_len = u32::try_from(central.len()).unwrap();
    out.extend(central);
    let n = u16::try_from(files.len()).unwrap();
    out.extend(0x0605_4b50_u32.to_le_bytes());
    out.extend(0_u16.to_le_bytes());
    out.extend(0_u16.to_le_bytes());
    out.extend(n.to_le_bytes());
    out.extend(n.to_le_bytes());
    out.extend(cd_len.to_le_bytes());
    out.extend(cd_offset.to_le_bytes());
    out.extend(0_u16.to_le_bytes());
    out
}

/// A version-1 `.npy` of little-endian float32 `values` with the Python tuple `shape`.
fn npy_f32(shape: &str, values: &[f32]) -> Vec<u8> {
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape}, }}");
    while !(10 + header.len() + 1).is_multiple_of(64) {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend(u16::try_from(header.len()).unwrap().to_le_bytes());
    out.extend(header.as_bytes());
    for v in values {
        out.extend(v.to_le_bytes());
    }
    out
}

fn pose_arrays() -> (Vec<f32>, Vec<f32>) {
    let mut y = Vec::new();
    for f in 0..3 {
        for o in 0..2 {
            // quaternion x y z w, translation (m)
            y.extend([0.0, 0.0, 0.0, 1.0, 0.1 * f as f32, 0.05 * o as f32, 0.6]);
        }
    }
    let m: Vec<f32> = (0..3 * 51).map(|i| (i % 51) as f32 * 0.01).collect();
    (y, m)
}

fn depth_png(bits: png::BitDepth, text: bool) -> Vec<u8> {
    let mut out = Vec::new();
    {
        let mut e = png::Encoder::new(&mut out, W, H);
        e.set_color(png::ColorType::Grayscale);
        e.set_depth(bits);
        if text {
            e.add_text_chunk("Comment".into(), "dexrig fuzz seed".into())
                .unwrap();
        }
        let mut w = e.write_header().unwrap();
        let mut data = Vec::new();
        for y in 0..H {
            for x in 0..W {
                let mm = 600 + 3 * x + 2 * y;
                if bits == png::BitDepth::Sixteen {
                    data.extend(u16::try_from(mm).unwrap().to_be_bytes());
                } else {
                    data.push((mm % 256) as u8);
                }
            }
        }
        w.write_image_data(&data).unwrap();
        w.finish().unwrap();
    }
    out
}

/// Writes the seed corpus (run by hand after a format change:
/// `cargo test --release -p dexrig-capture --test fuzz_dexycb -- --ignored write_seed_corpus`).
#[test]
#[ignore = "writes the committed seed corpus"]
fn write_seed_corpus() {
    let root = Path::new(DIR).join("tests/corpus");
    for d in ["meta", "depth_png", "npz"] {
        std::fs::create_dir_all(root.join(d)).unwrap();
    }
    std::fs::write(
        root.join("meta/meta.yml"),
        "extrinsics: '20200702'\ngrasp_id: 2\nmano_calib:\n- '20200702'\nmano_sides:\n- right\n\
         num_frames: 3\npcd_id: 0\nserials:\n- '836212060125'\n- '839512060362'\n\
         ycb_grasp_ind: 1\nycb_ids:\n- 2\n- 14\n",
    )
    .unwrap();
    std::fs::write(
        root.join("depth_png/depth16.png"),
        depth_png(png::BitDepth::Sixteen, false),
    )
    .unwrap();
    std::fs::write(
        root.join("depth_png/depth16_text.png"),
        depth_png(png::BitDepth::Sixteen, true),
    )
    .unwrap();
    std::fs::write(
        root.join("depth_png/depth8.png"),
        depth_png(png::BitDepth::Eight, false),
    )
    .unwrap();
    let (y, m) = pose_arrays();
    std::fs::write(
        root.join("npz/pose_stored.npz"),
        stored_zip(&[
            ("pose_y.npy", npy_f32("(3, 2, 7)", &y)),
            ("pose_m.npy", npy_f32("(3, 1, 51)", &m)),
        ]),
    )
    .unwrap();
    let joints: Vec<f32> = (0..63).map(|i| 0.01 * i as f32).collect();
    let rt: Vec<f32> = (0..3 * 2 * 12)
        .map(|i| {
            if i % 12 == 0 || i % 12 == 5 || i % 12 == 10 {
                1.0
            } else {
                0.0
            }
        })
        .collect();
    std::fs::write(
        root.join("npz/labels_stored.npz"),
        stored_zip(&[
            ("joint_3d.npy", npy_f32("(1, 21, 3)", &joints)),
            ("pose_y.npy", npy_f32("(3, 2, 3, 4)", &rt)),
            ("pose_m.npy", npy_f32("(3, 1, 51)", &m)),
        ]),
    )
    .unwrap();
    // As `dexrig export` writes pose.npz: npyz's writer (deflated members), float64.
    let path = root.join("npz/pose_npyz.npz");
    let mut npz = npyz::npz::NpzWriter::create(&path).unwrap();
    for (name, shape, data) in [
        ("pose_y", vec![3, 2, 7], &y),
        ("pose_m", vec![3, 1, 51], &m),
    ] {
        let mut w = npz
            .array::<f64>(name, Default::default())
            .unwrap()
            .default_dtype()
            .shape(&shape)
            .begin_nd()
            .unwrap();
        w.extend(data.iter().map(|v| f64::from(*v))).unwrap();
        w.finish().unwrap();
    }
}
