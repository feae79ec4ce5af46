#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Bad frames reach a running daemon: wrong schema version and wrong size are dropped with a
//! counter and a log line naming the camera; a camera that never publishes gives partial sets.
//! The daemon keeps running and exits cleanly on SIGTERM, sent once it has reported (two
//! STATUS lines after the last frame) rather than after a fixed time.

mod support;

use std::time::{Duration, Instant};

use iceoryx2::prelude::*;

use dexrig_ipc_schema::{open_depth_event, open_depth_service, FrameHeader, ServiceNames};

#[test]
fn wrong_version_and_wrong_size_are_dropped_and_counted() {
    let (dir, rig, cfg) = support::sim_daemon_dir("bad", 2);
    let summary = dir.join("summary.json");
    let log = std::fs::File::create(dir.join("fitd.log")).unwrap();
    // systemd's notification socket, played by the test.
    let notify_path = dir.join("notify.sock");
    let _ = std::fs::remove_file(&notify_path);
    let notify = std::os::unix::net::UnixDatagram::bind(&notify_path).unwrap();
    notify
        .set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let mut daemon = std::process::Command::new(env!("CARGO_BIN_EXE_dexrig-fitd"))
        .env("NOTIFY_SOCKET", &notify_path)
        .arg("--config")
        .arg(&cfg)
        .arg("--summary-json")
        .arg(&summary)
        .stderr(log)
        .spawn()
        .unwrap();
    struct Kill(std::process::Child);
    impl Drop for Kill {
        fn drop(&mut self) {
            let _ = self.0.kill();
        }
    }
    let t = Instant::now();
    while !std::fs::read_to_string(dir.join("fitd.log"))
        .unwrap()
        .contains("READY")
    {
        assert!(t.elapsed() < Duration::from_secs(120), "daemon not ready");
        assert!(daemon.try_wait().unwrap().is_none(), "daemon exited");
        std::thread::sleep(Duration::from_millis(20));
    }
    let node = dexrig_ipc_schema::create_node("test node", SignalHandlingMode::Disabled).unwrap();
    let name = ServiceNames::new(&rig).depth("sim00");
    let svc = open_depth_service(&node, &name).unwrap();
    let ev = open_depth_event(&node, &name).unwrap();
    let publisher = svc
        .publisher_builder()
        .initial_max_slice_len(640 * 480)
        .create()
        .unwrap();
    let notifier = ev.notifier_builder().create().unwrap();
    let (mut good, mut bad) = (0u64, 0u64);
    for k in 0..30u64 {
        let (w, h, version) = match k % 3 {
            0 => (640, 480, dexrig_ipc_schema::SCHEMA_VERSION),
            1 => (640, 480, 99),
            _ => (320, 240, dexrig_ipc_schema::SCHEMA_VERSION),
        };
        let mut header = FrameHeader::new("sim00", 0, w, h);
        header.version = version;
        header.sequence = k;
        header.depth_unit_m = 0.001;
        header.host_monotonic_ns = dexrig_capture::clock::monotonic_ns();
        let n = (w * h) as usize;
        let mut s = publisher.loan_slice(n).unwrap();
        s.payload_mut().fill(800);
        *s.user_header_mut() = header;
        s.send().unwrap();
        notifier.notify().unwrap();
        if k % 3 == 0 {
            good += 1;
        } else {
            bad += 1;
        }
        std::thread::sleep(Duration::from_millis(33));
    }
    // The daemon drains its subscribers before each STATUS tick: two ticks after the last
    // frame went out, it has taken every frame it will take.
    let mut notes = String::new();
    let mut buf = [0u8; 4096];
    // What was sent while the test published is queued: take it first, uncounted.
    while let Ok(n) = notify.recv(&mut buf) {
        notes.push_str(&String::from_utf8_lossy(&buf[..n]));
        notes.push('\n');
    }
    let mut ticks_after = 0;
    let t = Instant::now();
    while ticks_after < 2 {
        assert!(
            t.elapsed() < Duration::from_secs(120),
            "no STATUS from the daemon: {notes}"
        );
        assert!(daemon.try_wait().unwrap().is_none(), "daemon exited");
        if let Ok(n) = notify.recv(&mut buf) {
            let note = String::from_utf8_lossy(&buf[..n]).into_owned();
            ticks_after += usize::from(note.contains("STATUS="));
            notes.push_str(&note);
            notes.push('\n');
        }
    }
    rustix::process::kill_process(
        rustix::process::Pid::from_child(&daemon),
        rustix::process::Signal::TERM,
    )
    .unwrap();
    let status = daemon.wait().unwrap();
    while let Ok(n) = notify.recv(&mut buf) {
        notes.push_str(&String::from_utf8_lossy(&buf[..n]));
        notes.push('\n');
    }
    assert!(notes.contains("READY=1"), "{notes}");
    assert!(
        notes.contains("STATUS=") && notes.contains("cameras 1/2"),
        "{notes}"
    );
    assert!(notes.contains("absent: sim01"), "{notes}");
    assert!(notes.contains("STOPPING=1"), "{notes}");
    let _guard = Kill(daemon);
    assert!(status.success(), "{status}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert_eq!(s["frames_bad"].as_u64(), Some(bad), "{s}");
    assert_eq!(s["frames_received"].as_u64(), Some(good), "{s}");
    assert_eq!(s["cameras_seen"].as_u64(), Some(1));
    // sim01 never published: every set is partial and names it.
    assert_eq!(s["framesets_partial"], s["framesets"]);
    assert!(
        s["camera_missing"]["sim01"].as_u64().unwrap() >= good - 1,
        "{s}"
    );
    let text = std::fs::read_to_string(dir.join("fitd.log")).unwrap();
    assert!(text.contains("version 99"), "{text}");
    assert!(text.contains("320×240"), "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Schema skew: three cameras, one of them (sim01) a capture process of another frame-schema
/// version. Its every frame is refused, counted and named in the log (serial and both
/// versions); the two good cameras' frames are all taken and fitted in sets of their own.
#[test]
fn a_camera_of_another_schema_version_is_refused_and_disturbs_no_other() {
    let (dir, rig, cfg) = support::sim_daemon_dir("skew", 3);
    let summary = dir.join("summary.json");
    let log_path = dir.join("fitd.log");
    let log = std::fs::File::create(&log_path).unwrap();
    let notify_path = dir.join("notify.sock");
    let notify = std::os::unix::net::UnixDatagram::bind(&notify_path).unwrap();
    notify
        .set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let daemon = std::process::Command::new(env!("CARGO_BIN_EXE_dexrig-fitd"))
        .env("NOTIFY_SOCKET", &notify_path)
        .arg("--config")
        .arg(&cfg)
        .arg("--summary-json")
        .arg(&summary)
        .stderr(log)
        .spawn()
        .unwrap();
    struct Kill(std::process::Child);
    impl Drop for Kill {
        fn drop(&mut self) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
    let mut daemon = Kill(daemon);
    let text = || std::fs::read_to_string(&log_path).unwrap_or_default();
    let t = Instant::now();
    while !text().contains("READY") {
        assert!(t.elapsed() < Duration::from_secs(120), "daemon not ready");
        assert!(daemon.0.try_wait().unwrap().is_none(), "daemon exited");
        std::thread::sleep(Duration::from_millis(20));
    }
    let node = dexrig_ipc_schema::create_node("test node", SignalHandlingMode::Disabled).unwrap();
    let other = dexrig_ipc_schema::SCHEMA_VERSION - 1;
    let cams: Vec<_> = ["sim00", "sim01", "sim02"]
        .iter()
        .map(|serial| {
            let name = ServiceNames::new(&rig).depth(serial);
            let svc = open_depth_service(&node, &name).unwrap();
            let ev = open_depth_event(&node, &name).unwrap();
            let p = svc
                .publisher_builder()
                .initial_max_slice_len(640 * 480)
                .create()
                .unwrap();
            (*serial, p, ev.notifier_builder().create().unwrap())
        })
        .collect();
    const SETS: u64 = 30;
    for k in 0..SETS {
        let now = dexrig_capture::clock::monotonic_ns();
        for (i, (serial, p, notifier)) in cams.iter().enumerate() {
            let mut header = FrameHeader::new(serial, i as u32, 640, 480);
            if *serial == "sim01" {
                header.version = other;
            }
            header.sequence = k;
            header.depth_unit_m = 0.001;
            header.host_monotonic_ns = now;
            let mut s = p.loan_slice(640 * 480).unwrap();
            s.payload_mut().fill(800);
            *s.user_header_mut() = header;
            s.send().unwrap();
            notifier.notify().unwrap();
        }
        std::thread::sleep(Duration::from_millis(33));
    }
    // Until the daemon reports (STATUS, once a second) every set fitted or dropped.
    let mut buf = [0u8; 4096];
    let t0 = Instant::now();
    let mut last = String::new();
    loop {
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "the daemon never accounted for {SETS} sets: {last}"
        );
        assert!(daemon.0.try_wait().unwrap().is_none(), "daemon exited");
        let Ok(n) = notify.recv(&mut buf) else {
            continue;
        };
        let note = String::from_utf8_lossy(&buf[..n]).into_owned();
        let num = |key: &str| -> u64 {
            note.split(key)
                .nth(1)
                .and_then(|r| r.split(|c: char| !c.is_ascii_digit()).next())
                .and_then(|v| v.parse().ok())
                .unwrap_or(0)
        };
        if note.contains("STATUS=") {
            if num("fitted ") + num("dropped ") >= SETS {
                break;
            }
            last = note;
        }
    }
    rustix::process::kill_process(
        rustix::process::Pid::from_child(&daemon.0),
        rustix::process::Signal::TERM,
    )
    .unwrap();
    let status = daemon.0.wait().unwrap();
    assert!(status.success(), "{status}:\n{}", text());
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    eprintln!("{s}");
    let log = text();
    // Refused, counted, named.
    assert_eq!(s["frames_bad"].as_u64(), Some(SETS), "{s}");
    assert!(
        log.contains("camera sim01")
            && log.contains(&format!("version {other}"))
            && log.contains(&format!("version {}", dexrig_ipc_schema::SCHEMA_VERSION)),
        "{log}"
    );
    // The others undisturbed: every good frame taken, none stale, never missing from a set,
    // every set that went out fitted or counted as dropped.
    assert_eq!(s["frames_received"].as_u64(), Some(2 * SETS), "{s}");
    assert_eq!(s["frames_stale"].as_u64(), Some(0), "{s}");
    assert_eq!(s["frames_missed"].as_u64(), Some(0), "{s}");
    assert_eq!(s["cameras_seen"].as_u64(), Some(2), "{s}");
    assert_eq!(s["camera_missing"]["sim00"].as_u64(), Some(0), "{s}");
    assert_eq!(s["camera_missing"]["sim02"].as_u64(), Some(0), "{s}");
    assert_eq!(s["framesets"].as_u64(), Some(SETS), "{s}");
    assert_eq!(
        s["framesets"].as_u64(),
        Some(s["frames"].as_u64().unwrap() + s["framesets_dropped"].as_u64().unwrap()),
        "{s}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
