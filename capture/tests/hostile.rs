#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Hostile input to `dexrig-capture`, with input each test makes itself:
//!
//! * corrupt MCAP recordings for the replay source (a record claiming a huge length, flipped
//!   bytes near the head and the tail, one corrupt chunk in mid-file): no panic and no abort,
//!   every readable chunk replayed, the damage named in a warning;
//! * bad flags (`--fps`, `--speed`, `--epoch-ns`, `--width`, `--log-every`) and a rig file
//!   of 100000 × 100000 px refused with an error naming the flag or key, exit status 2;
//! * SIGTERM and SIGINT in every waiting state (a far epoch, a slow frame rate, a slow
//!   replay, pre-rendering): the process exits 0. The time
//!   from the signal to the exit is printed, never asserted (the deadline is a hang detector).

mod rec_support;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use dexrig_capture::replay::{Pacing, ReplayConfig, ReplaySource};
use dexrig_capture::{Source, SourceError};
use rec_support::{Rec, A, SLOT0};

static N: AtomicUsize = AtomicUsize::new(0);

struct Dir(PathBuf);

impl Dir {
    fn new() -> Self {
        let d = std::env::temp_dir().join(format!(
            "dexrig-hostile-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        std::fs::create_dir_all(&d).unwrap();
        Self(d)
    }
    fn file(&self, name: &str, bytes: &[u8]) -> PathBuf {
        let p = self.0.join(name);
        std::fs::write(&p, bytes).unwrap();
        p
    }
}

impl Drop for Dir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn cfg(path: &Path) -> ReplayConfig {
    let mut c = ReplayConfig::new(path);
    c.serial = Some(A.into());
    c.pacing = Pacing::Fast;
    c.linger = Duration::ZERO;
    c
}

/// Frames delivered: (frame counter, pixels).
type Frames = Vec<(u64, Vec<u16>)>;

/// Opens and plays the whole recording in-process: `Ok(frames delivered)` or the open error.
fn play(path: &Path) -> Result<(ReplaySource, Frames), String> {
    let mut s = ReplaySource::open(cfg(path)).map_err(|e| e.to_string())?;
    let info = s.info();
    let mut out = vec![0u16; info.width as usize * info.height as usize];
    let mut got = Vec::new();
    for slot in 0.. {
        match s.next_frame(slot, &mut out) {
            Ok(m) => got.push((m.device_frame_counter, out.clone())),
            Err(SourceError::End { .. }) => break,
            Err(e) => return Err(e.to_string()),
        }
    }
    Ok((s, got))
}

/// The 17-byte file of the probe: the magic, then a record whose length field claims
/// 2^60 bytes. The mcap crate's reader tried to allocate it ("memory allocation of
/// 1152921504606846993 bytes failed", an abort that would kill this test); now it is an
/// error naming the file.
#[test]
fn a_record_claiming_a_huge_length_is_an_error_not_an_abort() {
    let d = Dir::new();
    let mut b = mcap::MAGIC.to_vec();
    b.push(0x01);
    b.extend_from_slice(&(1u64 << 60).to_le_bytes());
    assert_eq!(b.len(), 17);
    let p = d.file("huge.mcap", &b);
    let e = play(&p).err().expect("17 bytes hold no frames");
    assert!(e.contains("huge.mcap"), "{e}");
    // Any other header-driven length: every record opcode, a few huge lengths.
    for op in 0u8..=0x10 {
        for len in [u64::MAX, u64::MAX - 8, 1 << 40, 1 << 31] {
            let mut b = mcap::MAGIC.to_vec();
            b.push(op);
            b.extend_from_slice(&len.to_le_bytes());
            b.extend_from_slice(&[0xff; 64]);
            let p = d.file("len.mcap", &b);
            assert!(play(&p).is_err(), "opcode {op:#x} length {len}");
        }
    }
}

/// One corrupt chunk in mid-file costs that chunk's frames only: every frame of every other
/// chunk is replayed, pixels and counters as recorded, and the damage is reported.
#[test]
fn a_corrupt_chunk_in_mid_file_skips_only_that_chunk() {
    let d = Dir::new();
    let r = Rec {
        frames: 30,
        cameras: 1,
        ..Rec::default()
    };
    let bytes = rec_support::recording(&r);
    let chunks = rec_support::chunks(&bytes);
    assert!(chunks.len() >= 6, "{} chunks", chunks.len());
    let clean = d.file("clean.mcap", &bytes);
    let (_, all) = play(&clean).unwrap();
    assert_eq!(all.len(), 30);

    let (off, len) = chunks[chunks.len() / 2];
    let mut bad = bytes.clone();
    for k in 0..8 {
        bad[(off + len / 2) as usize + k] ^= 0x5a;
    }
    let p = d.file("mid.mcap", &bad);
    let (s, got) = play(&p).unwrap();
    let damage = s.damage().expect("the damage is reported").to_string();
    eprintln!("{} of 30 frames replayed; damage: {damage}", got.len());
    assert!(damage.contains("chunk"), "{damage}");
    assert!(
        got.len() < 30 && got.len() >= 30 - 6,
        "{} frames replayed",
        got.len()
    );
    // The frames after the corrupt chunk are there, each as recorded.
    let last = got.last().unwrap();
    assert_eq!(last.0, SLOT0 + 29, "the last frame is replayed");
    for (counter, px) in &got {
        let f = rec_support::which_frame(px, 0, &r).expect("a recorded frame");
        assert_eq!(*counter, SLOT0 + u64::from(f));
    }
}

/// A small xorshift, so the flipped bytes are the same on every run.
fn flips(seed: u64, n: usize, lo: usize, hi: usize) -> Vec<(usize, u8)> {
    let mut x = seed | 1;
    (0..n)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (lo + (x as usize) % (hi - lo), (x >> 32) as u8 | 1)
        })
        .collect()
}

/// 20 flipped bytes near the head or the tail of a recording ("capacity overflow" in the
/// mcap crate's decompression before): never a panic, and what is readable is replayed.
#[test]
fn flipped_bytes_near_head_and_tail_never_panic() {
    let d = Dir::new();
    let r = Rec {
        frames: 20,
        ..Rec::default()
    };
    let bytes = rec_support::recording(&r);
    let n = bytes.len();
    let mut replayed = Vec::new();
    for seed in 1..=40u64 {
        let (lo, hi) = if seed % 2 == 0 {
            (0, 400)
        } else {
            (n - 400, n)
        };
        let mut b = bytes.clone();
        for (at, x) in flips(seed, 20, lo, hi) {
            b[at] ^= x;
        }
        let p = d.file("flip.mcap", &b);
        match play(&p) {
            Ok((_, got)) => replayed.push(got.len()),
            Err(e) => assert!(e.contains("flip.mcap"), "{e}"),
        }
    }
    eprintln!("frames replayed per flipped file: {replayed:?}");
    // A tail flip spares the data section: those replay in full.
    assert!(replayed.contains(&20), "{replayed:?}");
}

// ---- real processes ----

const BIN: &str = env!("CARGO_BIN_EXE_dexrig-capture");

fn rig_name(tag: &str) -> String {
    format!("test-hostile-{tag}-{}", std::process::id())
}

fn run_to_end(args: &[&std::ffi::OsStr]) -> (Option<i32>, String) {
    let mut child = Command::new(BIN)
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let status = wait_deadline(&mut child, Duration::from_secs(120))
        .unwrap_or_else(|| panic!("{args:?} did not exit within 120 s"));
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    (status.code(), err)
}

fn wait_deadline(child: &mut Child, deadline: Duration) -> Option<std::process::ExitStatus> {
    let t = Instant::now();
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return Some(s);
        }
        if t.elapsed() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            return None;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// `dexrig-capture --source replay --fast` on corrupt files: it exits 0 after replaying the
/// readable frames with a warning naming the file and what was skipped, or 2 with an error
/// naming the file; never the abort (134) or panic (101) of before.
#[test]
fn replay_process_on_corrupt_files_warns_or_refuses_never_crashes() {
    let d = Dir::new();
    let r = Rec {
        frames: 30,
        cameras: 1,
        ..Rec::default()
    };
    let bytes = rec_support::recording(&r);
    let chunks = rec_support::chunks(&bytes);
    let (off, len) = chunks[chunks.len() / 2];
    let mut mid = bytes.clone();
    for k in 0..8 {
        mid[(off + len / 2) as usize + k] ^= 0xa5;
    }
    let mid = d.file("mid.mcap", &mid);
    let mut huge = mcap::MAGIC.to_vec();
    huge.push(0x01);
    huge.extend_from_slice(&(1u64 << 60).to_le_bytes());
    let huge = d.file("huge.mcap", &huge);
    let os = std::ffi::OsStr::new;
    let rig = rig_name("corrupt");
    let (code, err) = run_to_end(&[
        os("--source"),
        os("replay"),
        os("--fast"),
        os("--rig"),
        os(&rig),
        os("--recording"),
        mid.as_os_str(),
    ]);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("mid.mcap") && err.contains("skipped"), "{err}");
    assert!(err.contains("replayed the"), "{err}");
    let (code, err) = run_to_end(&[
        os("--source"),
        os("replay"),
        os("--fast"),
        os("--rig"),
        os(&rig),
        os("--recording"),
        huge.as_os_str(),
    ]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("huge.mcap"), "{err}");
    // A missing file: named, and its cause said once (not "…(os error 2): …(os error 2)").
    let missing = d.0.join("missing.mcap");
    let (code, err) = run_to_end(&[
        os("--source"),
        os("replay"),
        os("--recording"),
        missing.as_os_str(),
    ]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("missing.mcap"), "{err}");
    assert_eq!(err.matches("No such file or directory").count(), 1, "{err}");
}

/// Each bad flag is refused before anything starts, naming the flag; exit status 2.
#[test]
fn bad_flags_are_refused_naming_the_flag() {
    let d = Dir::new();
    let rec = d.0.join("r.mcap");
    rec_support::write(&rec, &Rec::default());
    let rec = rec.to_str().unwrap().to_string();
    let now = dexrig_capture::clock::monotonic_ns();
    // A CLOCK_REALTIME stamp given by mistake.
    let realtime = (now + 1_765_000_000_000_000_000).to_string();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["--fps", "1e-5"], "--fps"),
        (vec!["--fps", "0"], "--fps"),
        (vec!["--fps", "nan"], "--fps"),
        (vec!["--fps", "100000"], "--fps"),
        (
            vec![
                "--source",
                "replay",
                "--recording",
                &rec,
                "--speed",
                "1e-300",
            ],
            "--speed",
        ),
        (
            vec![
                "--source",
                "replay",
                "--recording",
                &rec,
                "--speed",
                "1e300",
            ],
            "--speed",
        ),
        (vec!["--epoch-ns", &realtime], "--epoch-ns"),
        (
            vec!["--source", "dexycb", "--sequence", "x", "--width", "100000"],
            "--width",
        ),
        (
            vec![
                "--source",
                "dexycb",
                "--sequence",
                "x",
                "--width",
                "1280",
                "--height",
                "1280",
            ],
            "--width",
        ),
        (vec!["--log-every", "0"], "--log-every"),
    ];
    for (args, flag) in cases {
        let o = Command::new(BIN).args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(flag), "{args:?}: '{flag}' not in: {err}");
    }
    // An epoch file that never ends (read whole before: memory without bound, no exit), and
    // one holding a CLOCK_REALTIME stamp.
    let os = std::ffi::OsStr::new;
    let (code, err) = run_to_end(&[os("--epoch-file"), os("/dev/zero")]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("/dev/zero") && err.contains("not an epoch"),
        "{err}"
    );
    let f = d.0.join("epoch");
    std::fs::write(&f, format!("{realtime}\n")).unwrap();
    let (code, err) = run_to_end(&[os("--epoch-file"), f.as_os_str()]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("epoch") && err.contains("CLOCK_REALTIME"),
        "{err}"
    );
}

/// A rig file whose image is 100000 × 100000 px (4 GB RSS before, never READY) is refused at
/// once, naming the file and the key, and the message is printed once.
#[test]
fn a_huge_rig_image_is_refused_naming_file_and_key_once() {
    let d = Dir::new();
    let rig = d.file(
        "huge-rig.toml",
        b"[rig]\nintrinsics_dir = \"i\"\nextrinsics = \"e.yml\"\nwidth = 100000\nheight = 100000\n\n[[camera]]\nserial = \"836212060125\"\n",
    );
    let o = Command::new(BIN)
        .args(["--source", "v4l", "--camera", "0", "--rig-file"])
        .arg(&rig)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("huge-rig.toml") && err.contains("rig.width"),
        "{err}"
    );
    assert_eq!(err.matches("rig.width").count(), 1, "printed once: {err}");
    let missing = d.0.join("missing-rig.toml");
    let o = Command::new(BIN)
        .args(["--source", "v4l", "--camera", "0", "--rig-file"])
        .arg(&missing)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("missing-rig.toml"), "{err}");
    assert_eq!(
        err.matches("No such file or directory").count(),
        1,
        "the cause once: {err}"
    );
}

/// Starts `dexrig-capture` with `args`, waits until its stderr shows `ready` (a line the
/// waiting state logs), sends `signal`, and returns the seconds from the signal to the
/// exit. Fails if it does not exit 0 within the hang detector's 30 s.
fn signal_in_state(args: &[&str], ready: &str, signal: rustix::process::Signal, tag: &str) -> f64 {
    use std::io::BufRead;
    let rig = rig_name(tag);
    let mut child = Command::new(BIN)
        .args(args)
        .args(["--rig", &rig])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stderr).lines() {
            let Ok(line) = line else { break };
            let _ = tx.send(line);
        }
    });
    let mut log = Vec::new();
    let t = Instant::now();
    loop {
        match rx.recv_timeout(Duration::from_millis(100)) {
            Ok(l) => {
                let hit = l.contains(ready);
                log.push(l);
                if hit {
                    break;
                }
            }
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
            Err(_) => panic!("{args:?} exited before '{ready}': {log:#?}"),
        }
        if t.elapsed() > Duration::from_secs(120) {
            let _ = child.kill();
            panic!("{args:?}: no '{ready}' within 120 s: {log:#?}");
        }
    }
    // Into the wait proper.
    std::thread::sleep(Duration::from_millis(300));
    let pid = rustix::process::Pid::from_raw(child.id() as i32).unwrap();
    let sent = Instant::now();
    rustix::process::kill_process(pid, signal).unwrap();
    let status = wait_deadline(&mut child, Duration::from_secs(30));
    let secs = sent.elapsed().as_secs_f64();
    while let Ok(l) = rx.try_recv() {
        log.push(l);
    }
    let status =
        status.unwrap_or_else(|| panic!("{args:?}: still running 30 s after {signal:?}: {log:#?}"));
    assert!(
        status.success(),
        "{args:?}: {status} after {signal:?}: {log:#?}"
    );
    eprintln!("{tag}: exited {secs:.3} s after {signal:?} ({args:?})");
    secs
}

/// SIGTERM and SIGINT while waiting for an epoch 50 minutes ahead, for the next slot at
/// 1 fps, for a frame at --speed 0.01, for an epoch file never written, and while
/// pre-rendering: each exits 0 (times printed, not asserted).
#[test]
fn sigterm_and_sigint_are_honoured_in_every_waiting_state() {
    use rustix::process::Signal;
    let d = Dir::new();
    let rec = d.0.join("r.mcap");
    rec_support::write(
        &rec,
        &Rec {
            frames: 4,
            ..Rec::default()
        },
    );
    let rec = rec.to_str().unwrap().to_string();
    let far = (dexrig_capture::clock::monotonic_ns() + 3000 * 1_000_000_000).to_string();
    let never = d.0.join("never-written").to_str().unwrap().to_string();
    let mut times = Vec::new();
    for (sig, s) in [(Signal::TERM, "term"), (Signal::INT, "int")] {
        times.push(signal_in_state(
            &["--source", "sim", "--epoch-ns", &far],
            "waiting",
            sig,
            &format!("epoch-{s}"),
        ));
        times.push(signal_in_state(
            &["--source", "sim", "--fps", "1"],
            "publishing",
            sig,
            &format!("fps-{s}"),
        ));
        times.push(signal_in_state(
            &[
                "--source",
                "replay",
                "--recording",
                &rec,
                "--serial",
                A,
                "--speed",
                "0.01",
            ],
            "publishing",
            sig,
            &format!("speed-{s}"),
        ));
        times.push(signal_in_state(
            &["--source", "sim", "--epoch-file", &never],
            "waiting for the epoch",
            sig,
            &format!("epoch-file-{s}"),
        ));
        times.push(signal_in_state(
            &["--source", "sim", "--prerender"],
            "sim object",
            sig,
            &format!("prerender-{s}"),
        ));
    }
    eprintln!("seconds from the signal to the exit: {times:.3?}");
}
