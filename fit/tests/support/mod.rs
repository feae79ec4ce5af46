//! Fixtures shared by the fitting core's tests: the data folder and what they load from it.

#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use dexrig_fit::hand::{load_gltf_hand_file, HandModel, Side};

/// `$DEXRIG_DATA`, else `../shared/data` beside the repository.
pub fn data_dir() -> PathBuf {
    std::env::var_os("DEXRIG_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data"))
}

/// `rel` in the data folder, or `None` with a message on stderr when it is absent. Under CI
/// (`CI=true`) the data folder is part of the set-up, and its absence is a failure.
pub fn data_file(rel: &str) -> Option<PathBuf> {
    let path = data_dir().join(rel);
    if path.exists() {
        return Some(path);
    }
    assert!(
        std::env::var("CI").as_deref() != Ok("true"),
        "CI=true but {} is missing (../shared/data or $DEXRIG_DATA)",
        path.display()
    );
    eprintln!(
        "{} not found (set DEXRIG_DATA): using a stand-in",
        path.display()
    );
    None
}

/// The WebXR generic hand of `side` from the data folder, if it is there.
pub fn webxr_hand(side: Side) -> Option<HandModel> {
    let name = if side == Side::Left { "left" } else { "right" };
    data_file(&format!("hand/webxr_generic_hand_{name}.glb"))
        .map(|p| load_gltf_hand_file(&p, side).unwrap().0)
}
