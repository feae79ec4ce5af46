#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Replays every committed cargo-fuzz regression input (`fuzz/regressions/<target>/`: the
//! crash, timeout and OOM inputs the libFuzzer campaigns of `scripts/fuzz.sh` found) through
//! the same reader function the fuzz target calls (`fuzz/src/readers.rs`, included here), on
//! stable Rust and without libFuzzer. A reader that panics fails the test, naming the input;
//! so does an error that does not name its file. A target listed in [`FOUND_CRASHES`] must
//! keep a non-empty folder, so its regression inputs cannot be lost.

#[path = "../../fuzz/src/readers.rs"]
mod readers;

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Duration;

/// Targets whose campaigns found crashes (their inputs are committed).
const FOUND_CRASHES: &[&str] = &["gltf", "obj", "rig_toml", "models_info"];

/// A hang detector per input (the readers take milliseconds on these small files).
const INPUT_CAP: Duration = Duration::from_secs(60);

fn inputs(target: &str) -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../fuzz/regressions")
        .join(target);
    let mut files: Vec<PathBuf> = match std::fs::read_dir(&dir) {
        Ok(rd) => rd
            .map(|e| e.unwrap().path())
            .filter(|p| p.is_file())
            .collect(),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
        Err(e) => panic!("{}: {e}", dir.display()),
    };
    files.sort();
    if FOUND_CRASHES.contains(&target) {
        assert!(
            !files.is_empty(),
            "{}: no regression inputs, but the {target} campaign found crashes",
            dir.display()
        );
    }
    files
}

fn replay(target: &'static str) {
    for path in inputs(target) {
        let bytes = std::fs::read(&path).unwrap();
        let (tx, rx) = mpsc::channel();
        let shown = path.display().to_string();
        std::thread::Builder::new()
            .name(format!("replay-{target}"))
            .spawn(move || {
                let r = std::panic::catch_unwind(|| readers::run(target, &bytes));
                let _ = tx.send(r.is_ok());
            })
            .unwrap();
        match rx.recv_timeout(INPUT_CAP) {
            Ok(true) => {}
            Ok(false) => panic!("{target}: the reader panicked on {shown}"),
            Err(_) => panic!("{target}: the reader did not return within {INPUT_CAP:?} on {shown}"),
        }
    }
}

#[test]
fn every_target_is_listed() {
    for t in FOUND_CRASHES {
        assert!(readers::TARGETS.contains(t), "{t}");
    }
    // Every folder under fuzz/regressions/ is a target.
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz/regressions");
    for e in std::fs::read_dir(&root).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        assert!(
            readers::TARGETS.contains(&name.as_str()),
            "fuzz/regressions/{name}: no such target"
        );
    }
}

macro_rules! replay_tests {
    ($($name:ident),* $(,)?) => {
        $(
            #[test]
            fn $name() {
                replay(stringify!($name));
            }
        )*
    };
}

replay_tests!(
    mcap,
    obj,
    ply,
    gltf,
    mano_json,
    dexycb,
    bop,
    rig_toml,
    daemon_config,
    models_info
);
