#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The systemd watchdog proves main-loop progress: `dexrig-fitd` under a notification socket
//! played by the test (`NOTIFY_SOCKET`, `WATCHDOG_USEC`) sends READY=1 and WATCHDOG=1 pings
//! while frames flow; once its main loop is wedged (the hidden test hook
//! `--test-stall-after-sets`), no WATCHDOG=1 (and no STATUS) arrives over a window of many
//! watchdog periods, so systemd would restart it. SIGTERM still stops it cleanly.

mod support;

use std::os::unix::net::UnixDatagram;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;

use dexrig_ipc_schema::{open_depth_event, open_depth_service, FrameHeader, ServiceNames};

/// The watchdog interval given to the daemon (µs): it pings every half of it.
const WATCHDOG_USEC: u64 = 400_000;
/// Sets before the main loop wedges.
const STALL_AFTER: u64 = 30;

struct Kill(std::process::Child);
impl Drop for Kill {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Every datagram waiting on `sock` (it has a short read timeout).
fn drain(sock: &UnixDatagram, into: &mut Vec<String>) {
    let mut buf = [0u8; 4096];
    while let Ok(n) = sock.recv(&mut buf) {
        into.push(String::from_utf8_lossy(&buf[..n]).into_owned());
    }
}

fn pings(notes: &[String]) -> usize {
    notes
        .iter()
        .filter(|n| n.lines().any(|l| l == "WATCHDOG=1"))
        .count()
}

#[test]
fn a_wedged_main_loop_sends_no_watchdog_ping() {
    let (dir, rig, cfg) = support::sim_daemon_dir("wd", 1);
    let log_path = dir.join("fitd.log");
    let log = std::fs::File::create(&log_path).unwrap();
    let notify_path = dir.join("notify.sock");
    let sock = UnixDatagram::bind(&notify_path).unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    let daemon = std::process::Command::new(env!("CARGO_BIN_EXE_dexrig-fitd"))
        .env("NOTIFY_SOCKET", &notify_path)
        .env("WATCHDOG_USEC", WATCHDOG_USEC.to_string())
        .env_remove("WATCHDOG_PID")
        .arg("--config")
        .arg(&cfg)
        .arg("--test-stall-after-sets")
        .arg(STALL_AFTER.to_string())
        .stderr(log)
        .spawn()
        .unwrap();
    let mut daemon = Kill(daemon);
    let text = || std::fs::read_to_string(&log_path).unwrap_or_default();
    let mut notes = Vec::new();
    let t = Instant::now();
    while !notes.iter().any(|n: &String| n.contains("READY=1")) {
        assert!(
            t.elapsed() < Duration::from_secs(120),
            "no READY=1: {notes:?}\n{}",
            text()
        );
        assert!(
            daemon.0.try_wait().unwrap().is_none(),
            "daemon exited:\n{}",
            text()
        );
        drain(&sock, &mut notes);
    }

    // One camera, published by the test at 30 Hz until told to stop: every frame is a set.
    let stop = Arc::new(AtomicBool::new(false));
    let publisher = {
        let stop = Arc::clone(&stop);
        let rig = rig.clone();
        std::thread::spawn(move || {
            let node =
                dexrig_ipc_schema::create_node("test node", SignalHandlingMode::Disabled).unwrap();
            let name = ServiceNames::new(&rig).depth("sim00");
            let svc = open_depth_service(&node, &name).unwrap();
            let ev = open_depth_event(&node, &name).unwrap();
            let p = svc
                .publisher_builder()
                .initial_max_slice_len(640 * 480)
                .create()
                .unwrap();
            let notifier = ev.notifier_builder().create().unwrap();
            let mut k = 0u64;
            while !stop.load(Ordering::Relaxed) {
                let mut header = FrameHeader::new("sim00", 0, 640, 480);
                header.sequence = k;
                header.depth_unit_m = 0.001;
                header.host_monotonic_ns = dexrig_capture::clock::monotonic_ns();
                let mut s = p.loan_slice(640 * 480).unwrap();
                s.payload_mut().fill(800);
                *s.user_header_mut() = header;
                s.send().unwrap();
                notifier.notify().unwrap();
                k += 1;
                std::thread::sleep(Duration::from_millis(33));
            }
            k
        })
    };

    // Until the main loop wedges: it logs the stall right after its last ping.
    let t = Instant::now();
    while !text().contains("test stall") {
        assert!(
            t.elapsed() < Duration::from_secs(120),
            "the daemon never reached {STALL_AFTER} sets:\n{}",
            text()
        );
        assert!(
            daemon.0.try_wait().unwrap().is_none(),
            "daemon exited:\n{}",
            text()
        );
        drain(&sock, &mut notes);
    }
    // A datagram sent before the log line is already queued: take it, then watch.
    drain(&sock, &mut notes);
    let before = pings(&notes);
    let statuses_before = notes.iter().filter(|n| n.contains("STATUS=")).count();
    // The fault-observation window: ten watchdog periods with the loop wedged.
    let mut during = Vec::new();
    let t = Instant::now();
    while t.elapsed() < Duration::from_micros(10 * WATCHDOG_USEC) {
        drain(&sock, &mut during);
    }
    stop.store(true, Ordering::Relaxed);
    let published = publisher.join().unwrap();
    eprintln!(
        "{before} WATCHDOG=1 and {statuses_before} STATUS before the stall, {} datagrams during it; {published} frames published",
        during.len()
    );
    assert!(
        before >= 2,
        "the daemon pinged only {before} times before the stall: {notes:?}"
    );
    assert_eq!(
        pings(&during),
        0,
        "WATCHDOG=1 sent while the main loop was wedged: {during:?}"
    );
    assert!(
        !during.iter().any(|n| n.contains("STATUS=")),
        "STATUS sent while the main loop was wedged: {during:?}"
    );

    // SIGTERM is still honoured.
    rustix::process::kill_process(
        rustix::process::Pid::from_child(&daemon.0),
        rustix::process::Signal::TERM,
    )
    .unwrap();
    let t = Instant::now();
    let status = loop {
        if let Some(s) = daemon.0.try_wait().unwrap() {
            break s;
        }
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "no exit after SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "{status}:\n{}", text());
    let _ = std::fs::remove_dir_all(&dir);
}
