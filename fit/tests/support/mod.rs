//! Fixtures shared by the fitting core's tests: the data folder and what they load from it.

#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use dexrig_fit::hand::{load_gltf_hand_file, HandModel, HandPose, Side};
use dexrig_fit::math::Vec3;
use dexrig_fit::rng::Rng;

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

/// A random hand pose for the Jacobian checks: any global rotation up to 2.5 rad, joint
/// angles within the model's usual range (rad), the wrist within 0.2 m of the origin.
pub fn random_pose(rng: &mut Rng) -> HandPose {
    let mut p = HandPose {
        global: rng.unit_vector() * rng.range(0.0, 2.5),
        ..HandPose::default()
    };
    for j in &mut p.joints {
        *j = Vec3::new(
            rng.range(-0.2, 0.2),
            rng.range(-0.1, 1.0),
            rng.range(-0.2, 0.2),
        );
    }
    p.trans = Vec3::new(
        rng.range(-0.2, 0.2),
        rng.range(-0.2, 0.2),
        rng.range(0.0, 0.3),
    );
    p
}
