#![allow(clippy::unwrap_used, clippy::expect_used)]
//! `dexrig fit` on recordings it cannot fit: each gets its own error, naming the file and, where
//! there is one, the camera and set, and saying how to record for it. The recordings are
//! written by the daemon's own logger.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use dexrig_contract::recording as rec;
use dexrig_recording::foxglove_msgs as fg;
use dexrig_recording::logger::{LogItem, Logger, LoggerOptions, Payload};
use dexrig_track::offline::{fit_recording, FitOptions, OfflineError};

fn config(logging: &str) -> String {
    format!(
        "[cameras]\nsim = 1\nfps = 30\n\n[[object]]\nname = \"can\"\nbuiltin = \"cylinder\"\n\n\
         [hand]\nestimate_shape = false\n\n[logging]\n{logging}\n"
    )
}

fn item(topic: &str, payload: Payload) -> LogItem {
    LogItem {
        topic: topic.into(),
        log_ns: 1,
        publish_ns: 1,
        capture_mono_ns: None,
        payload,
    }
}

fn metadata(text: &str) -> LogItem {
    let mut m = BTreeMap::new();
    m.insert(rec::CONFIG_KEY_TOML.to_owned(), text.to_owned());
    m.insert(rec::CONFIG_KEY_BASE.to_owned(), ".".to_owned());
    item(
        "metadata",
        Payload::Metadata(mcap::records::Metadata {
            name: rec::CONFIG_METADATA.into(),
            metadata: m,
        }),
    )
}

fn poses(seq: u64, serial: &str) -> LogItem {
    item(
        rec::FIT_POSES,
        Payload::Json {
            schema_name: rec::POSES_SCHEMA_NAME,
            schema: dexrig_recording::poses_schema(),
            text: serde_json::json!({
                "sequence": seq,
                "frame_slot": seq,
                "capture_unix_ns": 1_000_000_000 + seq * 33_333_333,
                "cameras_present": [serial],
                "budget_points": 3000,
                "max_passes": 4,
                "worker_taken": null,
            })
            .to_string(),
        },
    )
}

fn depth(serial: &str, w: u32, h: u32) -> LogItem {
    item(
        &rec::depth_topic(serial),
        Payload::RawImage(fg::depth_image(
            serial,
            w,
            h,
            &vec![0u16; (w * h) as usize],
            1,
        )),
    )
}

fn write(dir: &Path, name: &str, items: Vec<LogItem>) -> PathBuf {
    let (logger, tx) = Logger::start(LoggerOptions {
        dir: dir.to_path_buf(),
        file: Some(name.into()),
        queue: 64,
        rotate_bytes: u64::MAX,
        rotate_after: Duration::from_secs(3600),
        compression: None,
        lossless: true,
    })
    .unwrap();
    for i in items {
        tx.send(i);
    }
    drop(tx);
    logger.finish();
    dir.join(name)
}

fn fit(path: &Path) -> Result<dexrig_track::offline::FitSummary, OfflineError> {
    fit_recording(
        &FitOptions {
            recording: path.to_path_buf(),
            out: path.with_extension("fit.mcap"),
            ..FitOptions::default()
        },
        &mut |_| {},
    )
}

#[test]
fn recordings_that_cannot_be_fitted_get_errors_that_say_why() {
    let dir = std::env::temp_dir().join(format!("dexrig-offline-errors-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let good = config("depth_every = 1");
    let cfg = dexrig_track::config::parse(&good, "test", Path::new(".")).unwrap();
    let serial = cfg.cameras[0].serial.clone();
    let (w, h) = (
        cfg.cameras[0].intrinsics.width,
        cfg.cameras[0].intrinsics.height,
    );

    // Not an MCAP file: the error names it.
    let junk = dir.join("junk.mcap");
    std::fs::write(&junk, b"not an mcap file at all").unwrap();
    let e = fit(&junk).unwrap_err();
    assert!(matches!(e, OfflineError::Read { .. }), "{e}");
    assert!(e.to_string().contains("junk.mcap"), "{e}");

    // No configuration recorded (an older daemon) and none given.
    let p = write(
        &dir,
        "noconfig.mcap",
        vec![depth(&serial, w, h), poses(0, &serial)],
    );
    let e = fit(&p).unwrap_err();
    assert!(matches!(e, OfflineError::NoConfig(_)), "{e}");
    assert!(e.to_string().contains("--config"), "{e}");

    // Depth decimated by the recording's configuration.
    let p = write(
        &dir,
        "decimated.mcap",
        vec![
            metadata(&config("depth_every = 3")),
            depth(&serial, w, h),
            poses(0, &serial),
        ],
    );
    let e = fit(&p).unwrap_err();
    assert!(matches!(e, OfflineError::Decimated { every: 3, .. }), "{e}");
    assert!(e.to_string().contains("depth_every = 1"), "{e}");

    // No depth recorded at all.
    let p = write(
        &dir,
        "nodepth.mcap",
        vec![metadata(&config("depth = false")), poses(0, &serial)],
    );
    let e = fit(&p).unwrap_err();
    assert!(matches!(e, OfflineError::NoDepth(_)), "{e}");
    let p = write(
        &dir,
        "nodepth2.mcap",
        vec![metadata(&good), poses(0, &serial)],
    );
    assert!(matches!(fit(&p).unwrap_err(), OfflineError::NoDepth(_)));

    // A set whose camera's depth is missing (the logger dropped it): set and camera named.
    let p = write(
        &dir,
        "gap.mcap",
        vec![
            metadata(&good),
            depth(&serial, w, h),
            poses(0, &serial),
            poses(1, &serial),
        ],
    );
    let e = fit(&p).unwrap_err();
    match &e {
        OfflineError::MissingDepth {
            sequence, camera, ..
        } => {
            assert_eq!((*sequence, camera.as_str()), (1, serial.as_str()));
        }
        other => panic!("{other}"),
    }

    // A frame of the wrong size: the camera named.
    let p = write(
        &dir,
        "size.mcap",
        vec![metadata(&good), depth(&serial, w / 2, h), poses(0, &serial)],
    );
    let e = fit(&p).unwrap_err();
    assert!(matches!(e, OfflineError::BadFrame { .. }), "{e}");
    assert!(e.to_string().contains(&serial), "{e}");

    // And a well-formed one (empty depth: nothing to fit, but nothing wrong) is fitted.
    let p = write(
        &dir,
        "ok.mcap",
        vec![
            metadata(&good),
            depth(&serial, w, h),
            poses(0, &serial),
            depth(&serial, w, h),
            poses(1, &serial),
        ],
    );
    let s = fit(&p).unwrap();
    assert_eq!(s.sets, 2);
    assert!(!s.truncated);
    let _ = std::fs::remove_dir_all(&dir);
}
