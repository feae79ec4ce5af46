#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Foreign files: the two rosbag2 recordings (written by the Go mcap library) are salvaged
//! with the topics and message counts the mcap crate's normal reader reports, whole and cut.

mod common;

use std::collections::BTreeMap;
use std::path::PathBuf;

use common::*;

/// `$DEXRIG_DATA/mcap/NAME` or `../shared/data/mcap/NAME` from the workspace root; `None`
/// (skip) when absent, except under `CI=true`, where absence fails.
fn data_file(name: &str) -> Option<PathBuf> {
    let dir = std::env::var_os("DEXRIG_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data")
        });
    let path = dir.join("mcap").join(name);
    if !path.exists() {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "CI=true but {} is missing (../shared/data or $DEXRIG_DATA)",
            path.display()
        );
        eprintln!("skipping: {} not found (set DEXRIG_DATA)", path.display());
        return None;
    }
    Some(path)
}

fn topic_counts(msgs: &[Msg]) -> BTreeMap<String, u64> {
    let mut m = BTreeMap::new();
    for x in msgs {
        *m.entry(x.0.clone()).or_insert(0) += 1;
    }
    m
}

fn check_foreign(name: &str) {
    let Some(path) = data_file(name) else {
        return;
    };
    let file = std::fs::read(&path).unwrap();
    let original = messages(&file);
    assert!(!original.is_empty(), "{name} has messages");
    let want = topic_counts(&original);
    let channels = mcap::Summary::read(&file).unwrap().unwrap().channels.len();

    let dir = tempfile::tempdir().unwrap();
    let out_path = dir.path().join("out.mcap");
    let report = dexrig_salvage::recover(&path, &out_path).unwrap();
    let out = std::fs::read(&out_path).unwrap();
    let got = check_valid_output(&out, &report);
    assert!(report.is_clean(), "{name}: {report:#?}");
    assert!(report.had_summary);
    assert_eq!(report.channels as usize, channels);
    // Every channel's topic, with the counts the mcap crate reports.
    let mut report_topics = report.topics.clone();
    report_topics.retain(|_, n| *n > 0);
    assert_eq!(report_topics, want, "{name}");
    assert_eq!(topic_counts(&got), want, "{name}");
    assert_eq!(set(&got), set(&original), "{name}");
    // The profile is kept.
    let mut lr = mcap::read::LinearReader::new(&out).unwrap();
    let mcap::records::Record::Header(h) = lr.next().unwrap().unwrap() else {
        panic!("no header");
    };
    assert_eq!(h.profile, "ros2");

    // Cut at every 97th byte: never an error, messages a subset, chunks before the cut kept.
    let chunks = chunks(&file);
    let all = set(&original);
    for cut in (0..file.len()).step_by(97) {
        let (verified, unverified, r) = salvage_in_memory(&file[..cut]);
        let got = set(&[verified, unverified].concat());
        assert!(got.is_subset(&all), "{name} cut at {cut}");
        for c in chunks.iter().filter(|c| c.end <= cut as u64) {
            for m in &c.messages {
                assert!(got.contains(m), "{name} cut at {cut}: {r:#?}");
            }
        }
    }
}

#[test]
fn rosbag2_cdr_test() {
    check_foreign("rosbag2_cdr_test_0.mcap");
}

#[test]
fn rosbag2_talker() {
    check_foreign("rosbag2_talker.mcap");
}
