//! `dexrig bench transport` end to end: 2 real publisher processes per run (floor, shm,
//! socket), JSON out. Checks the shape and sanity of the numbers only, never their speed.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::Command;

fn positive(v: &serde_json::Value, path: &str) -> f64 {
    let mut x = v;
    for k in path.split('.') {
        x = x
            .get(k)
            .unwrap_or_else(|| panic!("missing key {path} in {v}"));
    }
    let f = x
        .as_f64()
        .unwrap_or_else(|| panic!("{path} is not a number: {x}"));
    assert!(f.is_finite() && f > 0.0, "{path} = {f}");
    f
}

#[test]
fn transport_bench_reports_both_transports() {
    let out = Command::new(env!("CARGO_BIN_EXE_dexrig"))
        .args([
            "bench",
            "transport",
            "--cameras",
            "2",
            "--fps",
            "30",
            "--seconds",
            "2",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "exit {}: {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for t in ["shm_ms", "uds_ms"] {
        let p50 = positive(&v, &format!("{t}.p50"));
        let p99 = positive(&v, &format!("{t}.p99"));
        let max = positive(&v, &format!("{t}.max"));
        assert!(p50 <= p99 && p99 <= max, "{t}: {p50} {p99} {max}");
    }
    let ratio = positive(&v, "ratio_p50");
    let expected = v["uds_ms"]["p50"].as_f64().unwrap() / v["shm_ms"]["p50"].as_f64().unwrap();
    assert!(
        (ratio - expected).abs() < 1e-9 * expected,
        "{ratio} vs {expected}"
    );
    // The floor (empty payload, same shared-memory path), beside shm_ms.
    let fp50 = positive(&v, "floor_ms.p50");
    let fp99 = positive(&v, "floor_ms.p99");
    assert!(fp50 <= fp99, "floor_ms: {fp50} {fp99}");
    let over = positive(&v, "shm_over_floor_p50");
    let expected = v["shm_ms"]["p50"].as_f64().unwrap() / fp50;
    assert!(
        (over - expected).abs() < 1e-9 * expected,
        "{over} vs {expected}"
    );
    let frames = v["frames"].as_u64().unwrap();
    let lost = v["lost"].as_u64().unwrap();
    assert!(frames > 0);
    // Both transports delivered, and the counts add up.
    for t in ["shm", "uds"] {
        let c = &v[t];
        let (sent, received) = (c["sent"].as_u64().unwrap(), c["received"].as_u64().unwrap());
        assert!(received > 0 && received <= sent, "{t}: {c}");
        assert_eq!(c["lost"].as_u64().unwrap(), sent - received, "{t}");
        assert_eq!(
            c["corrupt"].as_u64().unwrap(),
            0,
            "{t}: payload checksums differ"
        );
    }
    // The floor run delivered header-only frames, and its counts add up.
    let c = &v["floor"];
    let (f_sent, f_received, f_lost) = (
        c["sent"].as_u64().unwrap(),
        c["received"].as_u64().unwrap(),
        c["lost"].as_u64().unwrap(),
    );
    assert!(f_received > 0, "floor: {c}");
    assert_eq!(f_received + f_lost, f_sent, "floor: {c}");
    assert_eq!(c["corrupt"].as_u64().unwrap(), 0, "floor: {c}");
    assert_eq!(
        frames,
        v["shm"]["received"].as_u64().unwrap() + v["uds"]["received"].as_u64().unwrap()
    );
    assert_eq!(
        lost,
        v["shm"]["lost"].as_u64().unwrap() + v["uds"]["lost"].as_u64().unwrap()
    );
    assert_eq!(v["cameras"].as_u64(), Some(2));
    assert!(v["source"].as_str().unwrap().starts_with("sim"));
}

#[test]
fn transport_bench_rejects_zero_cameras() {
    let out = Command::new(env!("CARGO_BIN_EXE_dexrig"))
        .args([
            "bench",
            "transport",
            "--cameras",
            "0",
            "--seconds",
            "1",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    // clap's range check names the flag and the value.
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--cameras") && err.contains("'0'"), "{err}");
}

#[test]
fn sim_render_bench_reports_before_and_after() {
    let out = Command::new(env!("CARGO_BIN_EXE_dexrig"))
        .args([
            "bench",
            "sim-render",
            "--cameras",
            "2",
            "--frames",
            "2",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for k in [
        "render_ms.p50",
        "noise_basic_ms.p50",
        "noise_edges_ms.p50",
        "frame_before_ms.p50",
        "frame_ms.p50",
        "frame_ms.p99",
        "cores_needed",
        // The sim scene has silhouettes, so the edge model makes holes and flying pixels.
        "edge_hole_fraction",
        "flying_fraction",
    ] {
        positive(&v, k);
    }
}
