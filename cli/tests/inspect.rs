#![allow(clippy::unwrap_used, clippy::expect_used)]
//! `dexrig inspect` on a recording written by the daemon's own logger with known contents (one
//! camera at 30 Hz with 2 frames missing, `/diag/stats`, the configuration's metadata), on the
//! same file cut short, on a file that is not MCAP, and on the two rosbag2 files of the data
//! folder (foreign files: listed, no cameras).

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use dexrig::inspect::{inspect, InspectError};
use dexrig_ipc_schema::recording as rec;
use dexrig_recording::foxglove_msgs as fg;
use dexrig_recording::logger::{LogItem, Logger, LoggerOptions, Payload};

const PERIOD_NS: u64 = 33_333_333;

fn write(dir: &Path) -> std::path::PathBuf {
    let (logger, tx) = Logger::start(LoggerOptions {
        dir: dir.to_path_buf(),
        file: Some("known.mcap".into()),
        queue: 16,
        rotate_bytes: u64::MAX,
        rotate_after: Duration::from_secs(3600),
        compression: Some(mcap::Compression::Lz4),
        lossless: true,
    })
    .unwrap();
    let t0 = 1_700_000_000_000_000_000u64;
    let mut meta = BTreeMap::new();
    meta.insert(rec::CONFIG_KEY_TOML.to_owned(), String::new());
    tx.send(LogItem {
        topic: "metadata".into(),
        log_ns: t0,
        publish_ns: t0,
        capture_mono_ns: None,
        payload: Payload::Metadata(mcap::records::Metadata {
            name: rec::CONFIG_METADATA.into(),
            metadata: meta,
        }),
    });
    // 20 slots at 30 Hz; slots 7 and 8 missing: 18 frames, one gap of 3 periods.
    for k in (0..20u64).filter(|k| *k != 7 && *k != 8) {
        let t = t0 + k * PERIOD_NS;
        tx.send(LogItem {
            topic: rec::depth_topic("cam0"),
            log_ns: t,
            publish_ns: t,
            capture_mono_ns: None,
            payload: Payload::RawImage(fg::depth_image("cam0", 4, 2, &[1000; 8], t)),
        });
    }
    for (k, dropped) in [(0u64, 0u64), (1, 3)] {
        let t = t0 + k * 1_000_000_000;
        tx.send(LogItem {
            topic: rec::DIAG_STATS.into(),
            log_ns: t,
            publish_ns: t,
            capture_mono_ns: None,
            payload: Payload::Json {
                schema_name: rec::STATS_SCHEMA_NAME,
                schema: dexrig_recording::stats_schema(),
                text: serde_json::json!({"framesets": 20 + k, "framesets_dropped": dropped,
                    "framesets_partial": 1, "framesets_fitted": 17})
                .to_string(),
            },
        });
    }
    drop(tx);
    logger.finish();
    dir.join("known.mcap")
}

#[test]
fn inspect_reports_what_a_recording_holds_and_where_a_broken_one_breaks() {
    let dir = std::env::temp_dir().join(format!("dexrig-inspect-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let path = write(&dir);

    let r = inspect(&path).unwrap();
    assert!(
        r.complete && r.summary_present && r.error.is_none(),
        "{r:?}"
    );
    assert_eq!(r.library, "dexrig-fitd");
    assert_eq!(r.messages, 20, "{r:?}");
    let depth = &r.topics[&rec::depth_topic("cam0")];
    assert_eq!(
        (depth.messages, depth.schema.as_str()),
        (18, "foxglove.RawImage")
    );
    // 17 intervals over 19 periods.
    assert!(
        (depth.rate_hz - 17.0 / (19.0 * PERIOD_NS as f64 * 1e-9)).abs() < 1e-6,
        "{depth:?}"
    );
    let cam = &r.cameras["cam0"];
    assert_eq!((cam.frames, cam.gaps), (18, 1), "{cam:?}");
    assert!((cam.largest_gap_ms - 3.0 * PERIOD_NS as f64 * 1e-6).abs() < 1e-6);
    let d = r.diag.expect("the last /diag/stats");
    assert_eq!(
        (d.framesets, d.framesets_dropped, d.framesets_partial),
        (21, 3, 1)
    );
    assert_eq!(r.metadata, vec![rec::CONFIG_METADATA.to_owned()]);
    // From the first message to the last /diag/stats, 1 s later.
    assert!((r.duration_s - 1.0).abs() < 1e-9, "{r:?}");

    // Cut at two thirds: read up to the break, fewer messages, no summary, the break named.
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let c = inspect(&cut).unwrap();
    assert!(
        !c.complete && !c.summary_present && c.error.is_some(),
        "{c:?}"
    );
    assert!(c.messages <= r.messages, "{c:?}");

    // Not MCAP at all: an error naming the file.
    let junk = dir.join("junk.mcap");
    std::fs::write(&junk, b"definitely not mcap").unwrap();
    match inspect(&junk) {
        Err(e @ InspectError::NotMcap { .. }) => assert!(e.to_string().contains("junk.mcap")),
        other => panic!("{other:?}"),
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn inspect_lists_foreign_rosbag2_files() {
    let data = dexrig_sim::scene::data_dir().map(|d| d.join("mcap"));
    let Some(dir) = data.filter(|d| d.is_dir()) else {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "CI=true and no data folder with mcap/ ($DEXRIG_DATA or ../shared/data)"
        );
        eprintln!("skipping: no data folder with mcap/ ($DEXRIG_DATA or ../shared/data)");
        return;
    };
    for name in ["rosbag2_talker.mcap", "rosbag2_cdr_test_0.mcap"] {
        let r = inspect(&dir.join(name)).unwrap();
        assert!(r.messages > 0 && !r.topics.is_empty(), "{name}: {r:?}");
        assert!(r.cameras.is_empty() && r.diag.is_none(), "{name}: {r:?}");
        assert_eq!(
            r.topics.values().map(|t| t.messages).sum::<u64>(),
            r.messages,
            "{name}"
        );
    }
}

/// `dexrig recover` as a process, twice: the recording cut short with its metadata record's
/// bytes flipped (the data chunk survives: every message is kept, the metadata is lost), and
/// with its one data chunk's bytes flipped (the chunk is lost, and said so). Each output is
/// complete, with its summary, and `dexrig inspect` reads it to the end with the messages the
/// report says it kept. The input is refused as its own output.
#[test]
fn recover_rewrites_a_broken_recording_that_inspect_then_reads_whole() {
    let dir = std::env::temp_dir().join(format!("dexrig-recover-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let path = write(&dir);
    let whole = inspect(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let recover = |name: &str, damage: &dyn Fn(&mut Vec<u8>)| {
        let mut b = bytes.clone();
        damage(&mut b);
        let broken = dir.join(format!("{name}.mcap"));
        std::fs::write(&broken, &b).unwrap();
        let fixed = dir.join(format!("{name}-fixed.mcap"));
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_dexrig"))
            .args(["recover", "--json", "--out"])
            .arg(&fixed)
            .arg(&broken)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let r = inspect(&fixed).unwrap();
        assert!(
            r.complete && r.summary_present && r.error.is_none(),
            "{r:?}"
        );
        assert_eq!(
            Some(r.messages),
            report["messages_recovered"].as_u64(),
            "{report}"
        );
        assert!(report["bytes_lost"].as_u64().unwrap() > 0, "{report}");
        (report, r, broken)
    };
    // The metadata record comes first, right after the header.
    let (report, r, broken) = recover("meta", &|b| {
        b.truncate(b.len() * 3 / 4);
        for x in &mut b[40..48] {
            *x ^= 0x5a;
        }
    });
    assert_eq!(r.messages, whole.messages, "{report}");
    assert!(r.metadata.is_empty(), "{r:?}");
    assert_eq!(report["metadata_recovered"], 0, "{report}");
    assert_eq!(report["had_summary"], false, "{report}");
    // The middle of the file is inside the data chunk.
    let (report, r, _) = recover("chunk", &|b| {
        let m = b.len() / 3;
        for x in &mut b[m..m + 16] {
            *x ^= 0xa5;
        }
    });
    assert_eq!(report["chunks_lost"], 1, "{report}");
    assert_eq!(report["messages_lost"], whole.messages, "{report}");
    assert!(r.messages < whole.messages, "{report}");
    let again = std::process::Command::new(env!("CARGO_BIN_EXE_dexrig"))
        .args(["recover", "--out"])
        .arg(&broken)
        .arg(&broken)
        .output()
        .unwrap();
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("is the input"));
    let _ = std::fs::remove_dir_all(&dir);
}
