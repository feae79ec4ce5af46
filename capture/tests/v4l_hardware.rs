//! The live v4l source on a real RealSense D4xx. Ignored by default: this needs a camera.
//!
//! Run on a rig (camera plugged in, looking at something 0.3–3 m away):
//!
//! ```text
//! DEXRIG_V4L_SERIAL=836212060125 cargo test -p dexrig-capture --release --locked -- --ignored v4l --nocapture
//! ```
//!
//! It prints the nodes found and the first frames' counters and timestamps, so the D4xx
//! metadata layout assumed in `d4xx.rs` can be checked against the hardware.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use dexrig_capture::discover::{find_camera, DiscoveryRoots};
use dexrig_capture::v4l_source::{V4lConfig, V4lSource};
use dexrig_capture::Source;

/// Finds the camera by serial, streams 90 frames of 640×480 Z16, and checks that frame
/// counters and device timestamps rise and that the camera sees depth.
#[test]
#[ignore = "needs a RealSense D4xx: DEXRIG_V4L_SERIAL=<serial> cargo test -p dexrig-capture --release -- --ignored v4l"]
fn v4l_real_camera_streams_z16_with_rising_counters() {
    let serial = std::env::var("DEXRIG_V4L_SERIAL")
        .expect("set DEXRIG_V4L_SERIAL to the camera's USB serial (cat /sys/class/video4linux/video*/device/../serial)");
    let nodes = find_camera(&DiscoveryRoots::default(), &serial).unwrap();
    eprintln!("nodes: {nodes:#?}");
    assert!(!nodes.pairs.is_empty());
    if nodes.pairs[0].metadata.is_none() {
        eprintln!("warning: no metadata node (kernel < 4.16?); host timestamps will be used");
    }
    let mut src = V4lSource::new(V4lConfig::new(&serial));
    src.start().unwrap();
    let info = src.info();
    let mut out = vec![0u16; info.width as usize * info.height as usize];
    let mut last: Option<(u64, u64)> = None;
    let mut returns = 0usize;
    for k in 0..90 {
        let m = src.next_frame(k, &mut out).unwrap();
        if k < 5 {
            eprintln!(
                "frame {k}: counter {} timestamp {} ns",
                m.device_frame_counter, m.device_timestamp_ns
            );
        }
        if let Some((c, t)) = last {
            assert!(
                m.device_frame_counter > c,
                "counter {} after {c}",
                m.device_frame_counter
            );
            assert!(
                m.device_timestamp_ns > t,
                "timestamp {} after {t}",
                m.device_timestamp_ns
            );
        }
        last = Some((m.device_frame_counter, m.device_timestamp_ns));
        returns = out.iter().filter(|d| **d > 0).count();
    }
    src.stop();
    assert!(
        returns > out.len() / 100,
        "only {returns} of {} pixels have depth: is the camera covered?",
        out.len()
    );
}
