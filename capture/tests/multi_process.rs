//! Eight real `dexrig-capture --source sim` processes and a subscriber in this test process,
//! over real iceoryx2 shared memory: ≥ 90 frames from every camera, in order, with consistent
//! headers; then SIGINT stops every process cleanly.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;

use dexrig_ipc_schema::{check_frame, flags, open_depth_service, ServiceNames};

/// Kills every child on drop, so a failing assertion leaves no process holding shared memory.
struct Children(Vec<Child>);

impl Drop for Children {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

#[test]
fn eight_sim_cameras_deliver_ordered_frames_and_stop_on_sigint() {
    let rig = format!("test-mp-{}", std::process::id());
    let names = ServiceNames::new(&rig);
    let node = dexrig_ipc_schema::create_node("test node", SignalHandlingMode::Disabled).unwrap();
    let serials: Vec<String> = (0..8).map(|i| format!("sim{i:02}")).collect();
    // The subscriber side opens (or creates) every service first, with the shared limits.
    let subscribers: Vec<_> = serials
        .iter()
        .map(|s| {
            let svc = open_depth_service(&node, &names.depth(s)).unwrap();
            svc.subscriber_builder().buffer_size(4).create().unwrap()
        })
        .collect();
    let truth_sub = dexrig_ipc_schema::open_truth_service(&node, &names.truth())
        .unwrap()
        .subscriber_builder()
        .buffer_size(4)
        .create()
        .unwrap();
    let model = dexrig_fit::hand::default_hand(dexrig_fit::hand::Side::Right);
    let shaped = model.shaped(&[0.0; 10]);
    let mut truths = 0usize;
    let mut last_truth_slot: Option<u64> = None;
    let exe = env!("CARGO_BIN_EXE_dexrig-capture");
    let mut children = Children(Vec::new());
    for i in 0..8 {
        let mut cmd = Command::new(exe);
        cmd.args([
            "--source",
            "sim",
            "--camera",
            &i.to_string(),
            "--rig",
            &rig,
            "--seed",
            "3",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null());
        if i == 0 {
            // One camera of the rig publishes the simulator's ground truth.
            cmd.arg("--publish-truth");
        }
        let child = cmd.spawn().unwrap();
        children.0.push(child);
    }
    let mut counts = [0usize; 8];
    let mut last_seq: [Option<u64>; 8] = [None; 8];
    let mut last_slot: [Option<u64>; 8] = [None; 8];
    let deadline = Instant::now() + Duration::from_secs(120);
    while counts.iter().any(|c| *c < 90) {
        assert!(
            Instant::now() < deadline,
            "timed out; frames per camera {counts:?}"
        );
        for (i, sub) in subscribers.iter().enumerate() {
            while let Some(sample) = sub.receive().unwrap() {
                let h = *sample.user_header();
                check_frame(&h, sample.payload().len()).unwrap();
                assert_eq!(h.serial_str(), serials[i]);
                assert_eq!(h.camera_index, i as u32);
                assert_eq!((h.width, h.height), (640, 480));
                assert!(h.flags & flags::SIMULATED != 0);
                assert!((h.depth_unit_m - 0.001).abs() < 1e-9);
                // In order: sequence numbers rise by one unless the subscriber's queue dropped
                // old samples; the device frame slot always rises.
                if let Some(prev) = last_seq[i] {
                    assert!(
                        h.sequence > prev,
                        "camera {i}: sequence {} after {prev}",
                        h.sequence
                    );
                }
                if let Some(prev) = last_slot[i] {
                    assert!(
                        h.device_frame_counter > prev,
                        "camera {i}: frame slot {} after {prev}",
                        h.device_frame_counter
                    );
                }
                last_seq[i] = Some(h.sequence);
                last_slot[i] = Some(h.device_frame_counter);
                let returns = sample.payload().iter().filter(|d| **d > 0).count();
                assert!(returns > 10_000, "camera {i}: only {returns} depth returns");
                counts[i] += 1;
            }
        }
        while let Some(t) = truth_sub.receive().unwrap() {
            let t = *t.payload();
            assert_eq!(
                (t.magic, t.version, t.object_count),
                (
                    dexrig_ipc_schema::SCHEMA_MAGIC,
                    dexrig_ipc_schema::SCHEMA_VERSION,
                    1
                )
            );
            if let Some(prev) = last_truth_slot {
                assert!(t.frame_slot > prev);
            }
            last_truth_slot = Some(t.frame_slot);
            // The keypoints are the default hand posed by the published parameters.
            let pose = dexrig_fit::hand::HandPose::from_params(&t.hand_params);
            let kp = model.pose(&shaped, &pose).keypoints(&model);
            for (a, b) in kp.iter().zip(&t.keypoints) {
                assert!((a - dexrig_fit::math::Vec3::new(b[0], b[1], b[2])).norm() < 1e-9);
            }
            truths += 1;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    assert!(truths >= 30, "only {truths} truth messages");
    // Clean shutdown on SIGINT.
    for c in &children.0 {
        rustix::process::kill_process(
            rustix::process::Pid::from_child(c),
            rustix::process::Signal::INT,
        )
        .unwrap();
    }
    for (i, c) in children.0.iter_mut().enumerate() {
        let t0 = Instant::now();
        let status = loop {
            if let Some(s) = c.try_wait().unwrap() {
                break s;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(20),
                "camera {i} did not stop on SIGINT"
            );
            std::thread::sleep(Duration::from_millis(20));
        };
        assert!(status.success(), "camera {i} exited with {status}");
    }
    eprintln!("frames received per camera: {counts:?}");
}
