//! A small dexrig recording writer for the capture tests (`replay.rs`, `hostile.rs`,
//! `fuzz_replay.rs`),
//! laid out as `dexrig-fitd`'s logger writes one (`daemon/src/pipeline.rs`): per frame set, a
//! `/cam/<serial>/depth` `foxglove.RawImage` (16UC1) per camera, a `/fit/poses` JSON with the
//! frame slot and a `/truth/poses` JSON; the calibration once, before the first set.

#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::Path;

use foxglove::schemas::{CameraCalibration, RawImage, Timestamp};
use foxglove::Encode;

/// First camera's serial.
pub const A: &str = "836212060125";
/// Second camera's serial.
pub const B: &str = "840412060917";
/// First capture time (Unix ns).
pub const T0: u64 = 1_765_000_000_000_000_000;
/// Frame period (ns).
pub const P: u64 = 33_000_000;
/// The recorded slot of frame set 0.
pub const SLOT0: u64 = 100;
/// Camera B captures 1 ms after A (ns).
pub const B_OFFSET: u64 = 1_000_000;

/// Depth (mm) of camera `cam` at frame `f`, pixel (x, y): every frame differs.
pub fn depth(cam: usize, f: u32, x: u32, y: u32) -> u16 {
    (300 + 1000 * cam as u32 + 7 * f + (x * 7 + y * 13) % 97) as u16
}

/// How to write one.
#[derive(Clone, Debug)]
pub struct Rec {
    /// Frame sets.
    pub frames: u32,
    /// Image size (px).
    pub width: u32,
    /// Image size (px).
    pub height: u32,
    /// Cameras (1: A; 2: A and B).
    pub cameras: usize,
    /// Chunk compression.
    pub compression: Option<mcap::Compression>,
    /// Target chunk size (bytes; `None`: unchunked; `Some(u64::MAX)`: one chunk).
    pub chunk: Option<u64>,
    /// Frame sets whose camera-A depth is not recorded.
    pub skip_a: Vec<u32>,
    /// Write `/fit/poses`.
    pub fit: bool,
    /// Write `/truth/poses`.
    pub truth: bool,
    /// Write the calibration.
    pub calibration: bool,
    /// The depth images' encoding.
    pub encoding: &'static str,
    /// Bytes of camera A's data in frame set 2 (`None`: width × height × 2).
    pub bad_len_a2: Option<usize>,
}

impl Default for Rec {
    fn default() -> Self {
        Self {
            frames: 8,
            width: 64,
            height: 48,
            cameras: 2,
            compression: Some(mcap::Compression::Zstd),
            chunk: Some(4 << 10),
            skip_a: Vec::new(),
            fit: true,
            truth: true,
            calibration: true,
            encoding: "16UC1",
            bad_len_a2: None,
        }
    }
}

/// The `/truth/poses` JSON of frame set `f`.
pub fn truth_json(f: u32) -> String {
    let kp: Vec<[f64; 3]> = (0..21).map(|k| [f64::from(f), k as f64, 0.5]).collect();
    serde_json::json!({
        "frame_slot": SLOT0 + u64::from(f),
        "hand_params": (0..51).map(|k| 0.01 * f64::from(f) + 0.001 * k as f64).collect::<Vec<_>>(),
        "keypoints": kp,
        "objects": [[0.0, 0.0, 0.0, 1.0, 0.1 * f64::from(f), 0.2, 0.3]],
    })
    .to_string()
}

fn ts(ns: u64) -> Timestamp {
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

/// The recording's bytes.
pub fn recording(r: &Rec) -> Vec<u8> {
    let mut w = mcap::WriteOptions::new()
        .compression(r.compression)
        .chunk_size(r.chunk)
        .use_chunks(r.chunk.is_some())
        .create(std::io::Cursor::new(Vec::new()))
        .unwrap();
    let img_s = <RawImage as Encode>::get_schema().unwrap();
    let cal_s = <CameraCalibration as Encode>::get_schema().unwrap();
    let img_schema = w
        .add_schema(&img_s.name, &img_s.encoding, &img_s.data)
        .unwrap();
    let cal_schema = w
        .add_schema(&cal_s.name, &cal_s.encoding, &cal_s.data)
        .unwrap();
    let json_schema = w.add_schema("dexrig.Json", "jsonschema", b"{}").unwrap();
    let meta = BTreeMap::new();
    let serials = [A, B];
    let serials = &serials[..r.cameras.clamp(1, 2)];
    let mut depth_ch = Vec::new();
    let mut cal_ch = Vec::new();
    for s in serials {
        depth_ch.push(
            w.add_channel(img_schema, &format!("/cam/{s}/depth"), "protobuf", &meta)
                .unwrap(),
        );
        cal_ch.push(
            w.add_channel(
                cal_schema,
                &format!("/cam/{s}/calibration"),
                "protobuf",
                &meta,
            )
            .unwrap(),
        );
    }
    let fit_ch = w
        .add_channel(json_schema, "/fit/poses", "json", &meta)
        .unwrap();
    let truth_ch = w
        .add_channel(json_schema, "/truth/poses", "json", &meta)
        .unwrap();
    let mut seq = 0u32;
    let mut put = |w: &mut mcap::Writer<_>, ch: u16, t: u64, data: &[u8]| {
        seq += 1;
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: seq,
                log_time: t + 5_000_000,
                publish_time: t,
            },
            data,
        )
        .unwrap();
    };
    let (wd, ht) = (r.width, r.height);
    for f in 0..r.frames {
        let set = T0 + u64::from(f) * P;
        if f == 0 && r.calibration {
            for (c, s) in serials.iter().enumerate() {
                let cal = CameraCalibration {
                    timestamp: Some(ts(set)),
                    frame_id: format!("cam/{s}"),
                    width: wd,
                    height: ht,
                    distortion_model: "plumb_bob".into(),
                    d: vec![0.0; 5],
                    k: vec![60.0, 0.0, 32.0, 0.0, 60.0, 24.0, 0.0, 0.0, 1.0],
                    r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                    p: vec![0.0; 12],
                };
                let mut buf = Vec::new();
                cal.encode(&mut buf).unwrap();
                put(&mut w, cal_ch[c], set, &buf);
            }
        }
        for (c, s) in serials.iter().enumerate() {
            if c == 0 && r.skip_a.contains(&f) {
                continue;
            }
            let mut data = Vec::new();
            for y in 0..ht {
                for x in 0..wd {
                    data.extend_from_slice(&depth(c, f, x, y).to_le_bytes());
                }
            }
            if c == 0 && f == 2 {
                if let Some(n) = r.bad_len_a2 {
                    data.resize(n, 0);
                }
            }
            let img = RawImage {
                timestamp: Some(ts(set)),
                frame_id: format!("cam/{s}"),
                width: wd,
                height: ht,
                encoding: r.encoding.into(),
                step: wd * 2,
                data: data.into(),
            };
            let mut buf = Vec::new();
            img.encode(&mut buf).unwrap();
            put(&mut w, depth_ch[c], set + c as u64 * B_OFFSET, &buf);
        }
        if r.fit {
            let j = serde_json::json!({"sequence": f, "frame_slot": SLOT0 + u64::from(f), "capture_unix_ns": set});
            put(&mut w, fit_ch, set, j.to_string().as_bytes());
        }
        if r.truth {
            put(&mut w, truth_ch, set, truth_json(f).as_bytes());
        }
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}

/// Writes [`recording`] to `path`.
pub fn write(path: &Path, r: &Rec) {
    std::fs::write(path, recording(r)).unwrap();
}

/// The frame a pixel buffer holds: `Some(f)` when `out` is exactly camera `cam`'s frame `f`
/// of a recording with `frames` sets.
pub fn which_frame(out: &[u16], cam: usize, r: &Rec) -> Option<u32> {
    (0..r.frames).find(|&f| {
        (0..r.height)
            .all(|y| (0..r.width).all(|x| out[(y * r.width + x) as usize] == depth(cam, f, x, y)))
    })
}

/// The chunks of a recording with an intact summary: (offset, length) in file order.
pub fn chunks(bytes: &[u8]) -> Vec<(u64, u64)> {
    let s = mcap::Summary::read(bytes).unwrap().unwrap();
    let mut v: Vec<(u64, u64)> = s
        .chunk_indexes
        .iter()
        .map(|c| (c.chunk_start_offset, c.chunk_length))
        .collect();
    v.sort_unstable();
    v
}
