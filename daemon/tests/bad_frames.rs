#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Bad frames reach a running daemon: wrong schema version and wrong size are dropped with a
//! counter and a log line naming the camera; a camera that never publishes gives partial sets.
//! The daemon keeps running and exits cleanly on SIGTERM, sent once it has reported (two
//! STATUS lines after the last frame) rather than after a fixed time.

use std::time::{Duration, Instant};

use iceoryx2::prelude::*;

use dexrig_ipc_schema::{open_depth_event, open_depth_service, FrameHeader, ServiceNames};

#[test]
fn wrong_version_and_wrong_size_are_dropped_and_counted() {
    let dir = std::env::temp_dir().join(format!("dexrig-badframes-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rig = format!("bad{}", std::process::id());
    let cfg = dir.join("fitd.toml");
    std::fs::write(
        &cfg,
        format!("[services]\nrig = \"{rig}\"\n[cameras]\nsim = 2\n[logging]\nenabled = false\n"),
    )
    .unwrap();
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
    let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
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
