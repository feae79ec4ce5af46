//! End-to-end tests live in `tests/tests/`. They start `dexrig-fitd` and `dexrig-capture` from
//! the workspace's target directory as real processes (`scripts/test.sh` builds them first;
//! a test fails, not skips, when they are missing), each run under its own rig id so parallel
//! tests never share services, and read the recordings back with the Python `mcap` package
//! (`$DEXRIG_PYTHON`, set up by `scripts/setup-pyreader.sh`) and the Rust `mcap` crate.

use std::path::PathBuf;

/// The Python interpreter of the `mcap` reader venv: `$DEXRIG_PYTHON`, else
/// `target/py-mcap/bin/python`.
///
/// # Panics
/// When neither exists, with the command that creates it (a test must not skip silently).
pub fn python_reader() -> PathBuf {
    if let Ok(p) = std::env::var("DEXRIG_PYTHON") {
        return PathBuf::from(p);
    }
    let local = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/py-mcap/bin/python");
    assert!(
        local.is_file(),
        "the Python mcap reader is missing: run scripts/setup-pyreader.sh (scripts/test.sh does), or set DEXRIG_PYTHON"
    );
    local
}

/// `tests/py/read_mcap.py`, the independent reader.
pub fn read_mcap_script() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("py/read_mcap.py")
}
