//! The replay source on small MCAP recordings the tests write as dexrig-fitd does (2 serials
//! × 5 frames of 64×48, 33 ms apart, with calibration, `/fit/poses` slots and `/truth/poses`):
//! frames, counters and truth as written, end or loop, due times for `--speed`, gaps not
//! invented, every bad input named, and a real `dexrig-capture --source replay --fast` process
//! publishing a recording over iceoryx2 and exiting 0 at its end.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use dexrig_capture::replay::{Pacing, ReplayConfig, ReplayError, ReplaySource};
use dexrig_capture::{Source, SourceError};

mod rec_support;
use rec_support::{depth, Rec, A, B, B_OFFSET, P, SLOT0, T0};

const W: u32 = 64;
const H: u32 = 48;

/// This file's recordings: 5 frame sets of two 64×48 cameras in one zstd chunk.
fn base() -> Rec {
    Rec {
        frames: 5,
        width: W,
        height: H,
        chunk: Some(u64::MAX),
        ..Rec::default()
    }
}

fn write_recording(path: &Path, r: &Rec) {
    rec_support::write(path, r);
}

static N: AtomicUsize = AtomicUsize::new(0);

struct Dir(PathBuf);

impl Dir {
    fn new() -> Self {
        let d = std::env::temp_dir().join(format!(
            "dexrig-replay-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        std::fs::create_dir_all(&d).unwrap();
        Self(d)
    }
    fn rec(&self, name: &str, r: &Rec) -> PathBuf {
        let p = self.0.join(name);
        write_recording(&p, r);
        p
    }
}

impl Drop for Dir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn cfg(path: &Path, serial: &str) -> ReplayConfig {
    let mut c = ReplayConfig::new(path);
    c.serial = Some(serial.into());
    c.pacing = Pacing::Fast;
    c.linger = std::time::Duration::ZERO;
    c
}

fn assert_frame(out: &[u16], cam: usize, f: u32) {
    for y in 0..H {
        for x in 0..W {
            assert_eq!(
                out[(y * W + x) as usize],
                depth(cam, f, x, y),
                "camera {cam} frame {f} pixel ({x}, {y})"
            );
        }
    }
}

fn error(c: ReplayConfig) -> String {
    match ReplaySource::open(c) {
        Ok(_) => panic!("opened"),
        Err(e) => e.to_string(),
    }
}

fn check(err: &str, needles: &[&str]) {
    for n in needles {
        assert!(err.contains(n), "'{n}' not in: {err}");
    }
}

/// Every frame of each camera, in order, with its pixels, the recorded slot as counter, the
/// capture time as device timestamp and the truth of its frame set; then the end.
#[test]
fn frames_counters_and_truth_as_recorded_then_end() {
    let d = Dir::new();
    let p = d.rec("r.mcap", &base());
    for (cam, serial) in [A, B].iter().enumerate() {
        let mut c = cfg(&p, serial);
        c.truth = true;
        let mut s = ReplaySource::open(c).unwrap();
        let info = s.info();
        assert_eq!((info.width, info.height), (W, H));
        assert!(info.replayed && !info.simulated);
        assert!((info.fps - 1e9 / P as f64).abs() < 1e-6, "fps {}", info.fps);
        assert!(s.device_paced());
        assert_eq!(s.camera_index(), cam, "serials sorted");
        s.start().unwrap();
        let mut out = vec![0u16; (W * H) as usize];
        for f in 0..5u32 {
            let slot = 40 + u64::from(f);
            let m = s.next_frame(slot, &mut out).unwrap();
            assert_frame(&out, cam, f);
            assert_eq!(m.device_frame_counter, SLOT0 + u64::from(f));
            assert_eq!(
                m.device_timestamp_ns,
                T0 + u64::from(f) * P + cam as u64 * B_OFFSET
            );
            let t = s.truth(slot).expect("truth of the frame set");
            assert_eq!(t.frame_slot, SLOT0 + u64::from(f));
            assert_eq!(t.object_count, 1);
            assert!((t.object_poses[0][4] - 0.1 * f64::from(f)).abs() < 1e-12);
            assert!((t.hand_params[50] - (0.01 * f64::from(f) + 0.05)).abs() < 1e-12);
            assert_eq!(t.keypoints[3], [f64::from(f), 3.0, 0.5]);
            assert!(
                s.truth(slot + 1).is_none(),
                "truth only for the slot just delivered"
            );
        }
        assert!(matches!(
            s.next_frame(45, &mut out),
            Err(SourceError::End { .. })
        ));
    }
}

/// Without truth asked for, none; without `--serial`, `--camera N` is the N-th sorted serial.
#[test]
fn camera_index_picks_sorted_serials_and_truth_is_opt_in() {
    let d = Dir::new();
    let p = d.rec("r.mcap", &base());
    let mut c = ReplayConfig::new(&p);
    c.linger = std::time::Duration::ZERO;
    c.camera = Some(1);
    c.pacing = Pacing::Fast;
    let mut s = ReplaySource::open(c.clone()).unwrap();
    assert_eq!(s.info().serial, B);
    let mut out = vec![0u16; (W * H) as usize];
    s.next_frame(0, &mut out).unwrap();
    assert_frame(&out, 1, 0);
    assert!(s.truth(0).is_none());
    c.camera = None;
    assert_eq!(ReplaySource::open(c.clone()).unwrap().info().serial, A);
    c.camera = Some(2);
    check(&error(c), &["r.mcap", "camera 2", A, B]);
}

/// With looping, the recording starts again and the counter keeps rising by its span.
#[test]
fn loop_starts_again_with_rising_counters() {
    let d = Dir::new();
    let p = d.rec("r.mcap", &base());
    let mut c = cfg(&p, A);
    c.looping = true;
    let mut s = ReplaySource::open(c).unwrap();
    let mut out = vec![0u16; (W * H) as usize];
    for k in 0..12u64 {
        let m = s.next_frame(k, &mut out).unwrap();
        assert_frame(&out, 0, (k % 5) as u32);
        assert_eq!(m.device_frame_counter, SLOT0 + k);
    }
}

/// The due times follow the recorded capture times divided by the speed, from the first
/// capture of any camera (B is 1 ms after A); `--fast` has none.
#[test]
fn due_times_follow_the_recording_and_the_speed() {
    let d = Dir::new();
    let p = d.rec("r.mcap", &base());
    let start = 1_000_000_000;
    for speed in [1.0, 2.0, 0.5] {
        for (cam, serial) in [A, B].iter().enumerate() {
            let mut c = cfg(&p, serial);
            c.pacing = Pacing::Speed(speed);
            let s = ReplaySource::open(c).unwrap();
            for k in 0..5u64 {
                let recorded = (k * P + cam as u64 * B_OFFSET) as f64;
                assert_eq!(
                    s.due(start, k as usize, 0),
                    Some(start + (recorded / speed).round() as u64)
                );
            }
            // The second pass starts one recording length (last capture + a period) later.
            let len = (4 * P + B_OFFSET + P) as f64;
            assert_eq!(
                s.due(start, 0, 1),
                Some(start + ((cam as u64 * B_OFFSET) as f64 / speed + len / speed).round() as u64)
            );
            assert_eq!(s.due(start, 5, 0), None);
        }
    }
    let s = ReplaySource::open(cfg(&p, A)).unwrap();
    assert_eq!(s.due(start, 0, 0), None, "--fast never waits");
    for bad in [0.0, -1.0, f64::NAN] {
        let mut c = cfg(&p, A);
        c.pacing = Pacing::Speed(bad);
        assert!(matches!(ReplaySource::open(c), Err(ReplayError::Speed(_))));
    }
}

/// Frames missing from the recording are skipped, not invented: the counter jumps over them
/// (the loop counts that as lost, GAP_BEFORE). Without `/fit/poses` the counter is the index.
#[test]
fn missing_frames_are_not_invented() {
    let d = Dir::new();
    let p = d.rec(
        "gap.mcap",
        &Rec {
            skip_a: vec![2],
            ..base()
        },
    );
    let mut s = ReplaySource::open(cfg(&p, A)).unwrap();
    assert_eq!(s.frame_count(), 4);
    let mut out = vec![0u16; (W * H) as usize];
    let mut counters = Vec::new();
    for (k, f) in [0u32, 1, 3, 4].iter().enumerate() {
        counters.push(
            s.next_frame(k as u64, &mut out)
                .unwrap()
                .device_frame_counter,
        );
        assert_frame(&out, 0, *f);
    }
    assert_eq!(counters, [100, 101, 103, 104]);
    assert!(matches!(
        s.next_frame(4, &mut out),
        Err(SourceError::End { .. })
    ));

    let p = d.rec(
        "nofit.mcap",
        &Rec {
            fit: false,
            truth: false,
            ..base()
        },
    );
    let mut c = cfg(&p, B);
    c.truth = true;
    let mut s = ReplaySource::open(c).unwrap();
    assert_eq!(s.counters(), [0, 1, 2, 3, 4]);
    s.next_frame(0, &mut out).unwrap();
    assert!(s.truth(0).is_none(), "no truth recorded");
}

/// Without calibration the frames' own size is used (still checked frame by frame); an
/// uncompressed recording reads the same.
#[test]
fn no_calibration_and_uncompressed() {
    let d = Dir::new();
    let p = d.rec(
        "r.mcap",
        &Rec {
            calibration: false,
            compression: None,
            ..base()
        },
    );
    let mut s = ReplaySource::open(cfg(&p, B)).unwrap();
    assert_eq!((s.info().width, s.info().height), (W, H));
    let mut out = vec![0u16; (W * H) as usize];
    for f in 0..5 {
        s.next_frame(u64::from(f), &mut out).unwrap();
        assert_frame(&out, 1, f);
    }
    let mut wrong = vec![0u16; 10];
    assert!(matches!(
        s.next_frame(5, &mut wrong),
        Err(SourceError::Buffer { .. })
    ));
}

/// Every bad input is an error naming the file and the topic or serial.
#[test]
fn bad_inputs_name_file_topic_and_serial() {
    let d = Dir::new();
    let missing = d.0.join("missing.mcap");
    check(&error(cfg(&missing, A)), &["missing.mcap", "cannot read"]);

    let text = d.0.join("notes.mcap");
    std::fs::write(&text, "these are not the frames you are looking for\n").unwrap();
    check(
        &error(cfg(&text, A)),
        &["notes.mcap", "not a readable MCAP"],
    );
    let empty = d.0.join("empty.mcap");
    std::fs::write(&empty, "").unwrap();
    check(
        &error(cfg(&empty, A)),
        &["empty.mcap", "not a readable MCAP"],
    );

    let p = d.rec("r.mcap", &base());
    check(
        &error(cfg(&p, "123")),
        &["r.mcap", "serial 123", &format!("{A}, {B}")],
    );

    let p = d.rec(
        "enc.mcap",
        &Rec {
            encoding: "8UC1",
            ..base()
        },
    );
    check(
        &error(cfg(&p, A)),
        &["enc.mcap", &format!("/cam/{A}/depth"), "'8UC1'", "16UC1"],
    );

    let p = d.rec(
        "len.mcap",
        &Rec {
            bad_len_a2: Some(100),
            ..base()
        },
    );
    check(
        &error(cfg(&p, A)),
        &[
            "len.mcap",
            &format!("/cam/{A}/depth message 2"),
            "100 bytes",
            "6144",
        ],
    );
    // Camera B of the same file is fine.
    assert!(ReplaySource::open(cfg(&p, B)).is_ok());

    let p = d.rec(
        "nodepth.mcap",
        &Rec {
            frames: 0,
            ..base()
        },
    );
    check(
        &error(cfg(&p, A)),
        &["nodepth.mcap", "no /cam/<serial>/depth"],
    );
}

/// A recording cut in the middle replays the frames before the cut, then ends.
#[test]
fn truncated_recording_replays_what_was_readable() {
    let d = Dir::new();
    let r = Rec {
        frames: 10,
        chunk: Some(8 << 10),
        ..base()
    };
    let p = d.rec("full.mcap", &r);
    let bytes = std::fs::read(&p).unwrap();
    let cut = d.0.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let mut s = ReplaySource::open(cfg(&cut, A)).unwrap();
    let n = s.frame_count();
    assert!(n > 0 && n < 10, "{n} frames before the cut");
    let mut out = vec![0u16; (W * H) as usize];
    for f in 0..n as u32 {
        let m = s.next_frame(u64::from(f), &mut out).unwrap();
        assert_frame(&out, 0, f);
        assert_eq!(m.device_frame_counter, SLOT0 + u64::from(f));
    }
    assert!(matches!(
        s.next_frame(n as u64, &mut out),
        Err(SourceError::End { .. })
    ));
}

/// A real `dexrig-capture --source replay --fast` process publishes camera A's frames and the
/// recorded truth over iceoryx2 with the REPLAYED flag, then exits 0 at the end of the
/// recording (after lingering, so the burst is taken before its samples vanish).
#[test]
fn replay_process_fast_publishes_the_recording_and_exits_at_its_end() {
    replay_process(&["--fast", "--publish-truth"], "fast", true);
}

/// The same at twice the recorded speed, without truth.
#[test]
fn replay_process_at_speed_publishes_the_frames() {
    replay_process(&["--speed", "2"], "speed", false);
}

/// Given an epoch 300 ms ahead, `--speed 2` publishes no frame before its due time, the epoch
/// plus its recorded offset halved (a lower bound only: sleeping never ends early), and stamps
/// each frame with that due time, not with when it went out: a frame published late on a
/// loaded machine keeps its place in its set.
#[test]
fn replay_process_waits_for_the_epoch_and_each_due_time() {
    let epoch = dexrig_capture::clock::monotonic_ns() + 300_000_000;
    let e = epoch.to_string();
    let got = replay_process_timed(&["--speed", "2", "--epoch-ns", &e], "epoch", false);
    for (k, (h, received)) in got.iter().enumerate() {
        let due = epoch + k as u64 * P / 2;
        assert!(
            *received >= due,
            "frame {k} received at {received}, before its due time {due}"
        );
        assert!(
            h.host_monotonic_ns.abs_diff(due) <= 1_000,
            "frame {k} stamped {}, not its due time {due}",
            h.host_monotonic_ns
        );
    }
}

/// Runs `dexrig-capture --source replay` on a 4-frame recording with `flags`, checks what camera
/// A published, and returns the frame headers.
fn replay_process(
    flags: &[&str],
    tag: &str,
    with_truth: bool,
) -> Vec<dexrig_ipc_schema::FrameHeader> {
    replay_process_timed(flags, tag, with_truth)
        .into_iter()
        .map(|(h, _)| h)
        .collect()
}

/// [`replay_process`], with the CLOCK_MONOTONIC instant each frame was received (ns).
fn replay_process_timed(
    flags: &[&str],
    tag: &str,
    with_truth: bool,
) -> Vec<(dexrig_ipc_schema::FrameHeader, u64)> {
    use iceoryx2::prelude::*;
    let d = Dir::new();
    // 4 frames: as many as a subscriber buffers, since --fast does not wait for readers.
    let frames = 4u32;
    let p = d.rec("r.mcap", &Rec { frames, ..base() });
    let rig = format!("test-replay-{tag}-{}", std::process::id());
    let names = dexrig_ipc_schema::ServiceNames::new(&rig);
    let node = dexrig_ipc_schema::create_node("test node", SignalHandlingMode::Disabled).unwrap();
    let sub = dexrig_ipc_schema::open_depth_service(&node, &names.depth(A))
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
        .args(["--source", "replay", "--serial", A, "--rig", &rig])
        .args(flags)
        .arg("--recording")
        .arg(&p)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    let mut got = Vec::new();
    let mut truths = Vec::new();
    let status = loop {
        let done = child.try_wait().unwrap();
        while let Some(s) = sub.receive().unwrap() {
            let received = dexrig_capture::clock::monotonic_ns();
            let h = *s.user_header();
            dexrig_ipc_schema::check_frame(&h, s.payload().len()).unwrap();
            got.push((h, s.payload().to_vec(), received));
        }
        while let Some(t) = truth.receive().unwrap() {
            truths.push(*t.payload());
        }
        if let Some(st) = done {
            break st;
        }
        if t0.elapsed() > std::time::Duration::from_secs(60) {
            let _ = child.kill();
            panic!("the process did not stop at the end of the recording");
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    };
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr).unwrap();
    assert!(status.success(), "exit {status}: {stderr}");
    assert!(stderr.contains("end of the recording"), "{stderr}");
    assert_eq!(got.len(), frames as usize, "{stderr}");
    for (k, (h, px, _)) in got.iter().enumerate() {
        assert_eq!(h.serial_str(), A);
        assert_eq!(h.camera_index, 0, "A is the first sorted serial");
        assert_eq!((h.width, h.height), (W, H));
        assert_eq!(h.sequence, k as u64);
        assert_eq!(h.device_frame_counter, SLOT0 + k as u64);
        assert_eq!(h.device_timestamp_ns, T0 + k as u64 * P);
        assert!(h.flags & dexrig_ipc_schema::flags::REPLAYED != 0);
        assert!(h.flags & dexrig_ipc_schema::flags::SIMULATED == 0);
        assert!(h.flags & dexrig_ipc_schema::flags::GAP_BEFORE == 0);
        assert_frame(px, 0, k as u32);
    }
    if with_truth {
        let slots: Vec<u64> = truths.iter().map(|t| t.frame_slot).collect();
        assert_eq!(
            slots,
            (0..u64::from(frames))
                .map(|k| SLOT0 + k)
                .collect::<Vec<_>>()
        );
        for (k, t) in truths.iter().enumerate() {
            assert!((t.object_poses[0][4] - 0.1 * k as f64).abs() < 1e-12);
        }
    } else {
        assert!(truths.is_empty(), "truth only with --publish-truth");
    }
    got.into_iter().map(|(h, _, t)| (h, t)).collect()
}

/// Bad command lines exit 2 with a message naming what is wrong.
#[test]
fn replay_cli_errors() {
    let d = Dir::new();
    let p = d.rec("r.mcap", &base());
    let run = |args: &[&std::ffi::OsStr]| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_dexrig-capture"))
            .args(args)
            .output()
            .unwrap();
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    let os = |s: &'static str| std::ffi::OsStr::new(s);
    let (code, err) = run(&[os("--source"), os("replay")]);
    assert_eq!(code, Some(2));
    check(&err, &["--recording"]);
    let (code, err) = run(&[
        os("--source"),
        os("replay"),
        os("--recording"),
        p.as_os_str(),
        os("--serial"),
        os("999"),
    ]);
    assert_eq!(code, Some(2));
    check(&err, &["r.mcap", "serial 999", A, B]);
    let (code, err) = run(&[os("--source"), os("sim"), os("--fast")]);
    assert_eq!(code, Some(2));
    check(&err, &["--source replay"]);
    let (code, _) = run(&[
        os("--source"),
        os("replay"),
        os("--recording"),
        p.as_os_str(),
        os("--fast"),
        os("--speed"),
        os("2"),
    ]);
    assert_eq!(code, Some(2), "--fast and --speed conflict");
}
